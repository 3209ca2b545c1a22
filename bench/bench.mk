# bench/bench.mk: the paper's benchmark (make bench-paper): bench/paper/run.sh renders the
# warehouse in every mode and prints the paper's Tables 1 and 2 and Figure 4's sweep; see
# docs/results.md. Not part of `make bench` (it takes many minutes at 800x600x9).
#   make bench-paper                      800x600, 9 rays per pixel
#   make bench-paper BENCH_SIZE=200x150   a quick run

BENCH_PAPER_TOOL := $(BUILD)/bench/paper/sidebyside
$(BENCH_PAPER_TOOL): bench/paper/sidebyside.c $(BUILD)/sdray/rel/libsdr.a $(SDRAY_LIBSD_rel) $(SDRAY_HDR)
	@mkdir -p $(@D)
	$(CC) $(SDRAY_CFLAGS) $(SDRAY_VFLAGS_rel) $< $(BUILD)/sdray/rel/libsdr.a $(SDRAY_LIBSD_rel) \
	  $(SDRAY_LIBS) -o $@

.PHONY: bench-paper
bench-paper: $(SDRAY) $(BENCH_PAPER_TOOL)
	SDRAY=$(SDRAY) SIDEBYSIDE=$(BENCH_PAPER_TOOL) BENCH_SIZE=$(BENCH_SIZE) sh bench/paper/run.sh
