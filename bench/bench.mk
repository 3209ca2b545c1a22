# bench/bench.mk: the paper's benchmark (make bench-paper): bench/paper/run.sh renders the
# warehouse in every mode and prints the paper's Tables 1 and 2 and Figure 4's sweep; see
# docs/results.md. Not part of `make bench` (it takes many minutes at 800x600x9).
#   make bench-paper                      800x600, 9 rays per pixel
#   make bench-paper BENCH_SIZE=200x150   a quick run

# bench/common/label writes the labels into the side-by-side pictures of both (docs/img).
BENCH_LABEL_TOOL := $(BUILD)/bench/common/label
$(BENCH_LABEL_TOOL): bench/common/label.c $(SDRAY_ARCHIVES_rel) $(SDRAY_LIBSD_rel)
	@mkdir -p $(@D)
	$(CC) $(SDRAY_CFLAGS) $(SDRAY_VFLAGS_rel) $(DEPFLAGS) -Ibench/common $< \
	  $(SDRAY_ARCHIVES_rel) $(SDRAY_LIBSD_rel) $(SDRAY_LIBS) -o $@

BENCH_PAPER_TOOL := $(BUILD)/bench/paper/sidebyside
$(BENCH_PAPER_TOOL): bench/paper/sidebyside.c $(SDRAY_ARCHIVES_rel) $(SDRAY_LIBSD_rel)
	@mkdir -p $(@D)
	$(CC) $(SDRAY_CFLAGS) $(SDRAY_VFLAGS_rel) $(DEPFLAGS) $< $(SDRAY_ARCHIVES_rel) $(SDRAY_LIBSD_rel) \
	  $(SDRAY_LIBS) -o $@

.PHONY: bench-paper
bench-paper: $(SDRAY) $(BENCH_PAPER_TOOL) $(BENCH_LABEL_TOOL)
	SDRAY=$(SDRAY) SIDEBYSIDE=$(BENCH_PAPER_TOOL) LABEL=$(BENCH_LABEL_TOOL) BENCH_SIZE=$(BENCH_SIZE) sh bench/paper/run.sh

# make bench-fig2: the paper's Figure 2 argument (bench/fig2/run.sh): the warehouse and the
# cathedral with the kd-tree (--index kdtree) against the sd-tree at equal samples and at equal
# CPU time, errors against the march, crack-affected rays, enlarged details (docs/img/fig2-*.png);
# see docs/results.md, "Figure 2". A few minutes at the default 400x300x4.
#   make bench-fig2                                  400x300, 4 rays per pixel
#   make bench-fig2 BENCH_SIZE=800x600 BENCH_RAYS=9  the paper's size
BENCH_FIG2_TOOL := $(BUILD)/bench/fig2/detail
$(BENCH_FIG2_TOOL): bench/fig2/detail.c $(SDRAY_ARCHIVES_rel) $(SDRAY_LIBSD_rel)
	@mkdir -p $(@D)
	$(CC) $(SDRAY_CFLAGS) $(SDRAY_VFLAGS_rel) $(DEPFLAGS) $< $(SDRAY_ARCHIVES_rel) $(SDRAY_LIBSD_rel) \
	  $(SDRAY_LIBS) -o $@

.PHONY: bench-fig2
bench-fig2: $(SDRAY) $(BENCH_FIG2_TOOL) $(BENCH_LABEL_TOOL)
	SDRAY=$(SDRAY) DETAIL=$(BENCH_FIG2_TOOL) LABEL=$(BENCH_LABEL_TOOL) BENCH_SIZE=$(BENCH_SIZE) sh bench/fig2/run.sh

# make bench-scenes: scenes nobody tuned the method for (scenes/bench/*.sds), each rendered by
# the march and by interpolation with the default settings, one thread, CPU time in the same run,
# errors in 8-bit sRGB steps (bench/scenes/compare.c), image strips (docs/img/scenes-*.png); see
# docs/results.md, "Scenes nobody tuned for".
#   make bench-scenes                                 400x300, 4 rays per pixel
#   make bench-scenes BENCH_SIZE=800x600 BENCH_RAYS=9 the paper's size
BENCH_COMPARE_TOOL := $(BUILD)/bench/scenes/compare
$(BENCH_COMPARE_TOOL): bench/scenes/compare.c $(SDRAY_ARCHIVES_rel) $(SDRAY_LIBSD_rel)
	@mkdir -p $(@D)
	$(CC) $(SDRAY_CFLAGS) $(SDRAY_VFLAGS_rel) $(DEPFLAGS) $< $(SDRAY_ARCHIVES_rel) \
	  $(SDRAY_LIBSD_rel) $(SDRAY_LIBS) -o $@

.PHONY: bench-scenes
bench-scenes: $(SDRAY) $(BENCH_COMPARE_TOOL)
	SDRAY=$(SDRAY) COMPARE=$(BENCH_COMPARE_TOOL) BENCH_SIZE=$(BENCH_SIZE) BENCH_RAYS=$(BENCH_RAYS) \
	  sh bench/scenes/run.sh
# make bench-heldout: the same on scenes/heldout/*.sds, written after the defaults were chosen
# and never used to choose them (docs/results.md, "Held-out scenes")
.PHONY: bench-heldout
bench-heldout: $(SDRAY) $(BENCH_COMPARE_TOOL)
	SDRAY=$(SDRAY) COMPARE=$(BENCH_COMPARE_TOOL) BENCH_SIZE=$(BENCH_SIZE) BENCH_RAYS=$(BENCH_RAYS) \
	  SCENES="$(wildcard scenes/heldout/*.sds)" OUT=$(BUILD)/bench/heldout sh bench/scenes/run.sh
# the benchmark itself on a tiny image: its table is whole and every ray is accounted for
.PHONY: check-bench-scenes
check-bench-scenes: $(SDRAY) $(BENCH_COMPARE_TOOL)
	@mkdir -p $(BUILD)/tmp
	@SDRAY=$(SDRAY) COMPARE=$(BENCH_COMPARE_TOOL) TMPDIR=$(BUILD)/tmp \
	  $(RUNTEST) bench/scenes sh tests/bench/test_bench_scenes.sh
CHECK_TARGETS += check-bench-scenes

# make bench-threads: the interpolating renderer from 1 to 2 (or more) threads, every mode
# rendered TRIALS times, interleaved, with medians of the per-trial ratios (bench/threads/run.sh;
# docs/results.md, "Threads: repeated, interleaved"). About 8 minutes on 2 cores at 800x600x9.
#   make bench-threads                                   warehouse 800x600x9, 1 and 2 threads
#   make bench-threads THREADS="1 2 4 8 16" TRIALS=5     a larger machine
.PHONY: bench-threads
bench-threads: $(SDRAY)
	SDRAY=$(SDRAY) BENCH_SIZE=$(BENCH_SIZE) BENCH_RAYS=$(BENCH_RAYS) sh bench/threads/run.sh
# the benchmark itself on a tiny image, 1-3 threads: its table is whole, and the march's and
# compatible mode's images are the same files for every thread count
.PHONY: check-bench-threads
check-bench-threads: $(SDRAY)
	@mkdir -p $(BUILD)/tmp
	@SDRAY=$(SDRAY) TMPDIR=$(BUILD)/tmp $(RUNTEST) bench/threads sh tests/bench/test_bench_threads.sh
CHECK_TARGETS += check-bench-threads

# make bench-pov: sdray's POV-Ray media against POV-Ray 3.7 (bench/pov/run.sh): per scene of
# scenes/pov/, bench/pov/df3.pov and the peer warehouse, the mean absolute difference per
# channel in 8-bit sRGB, the PSNR and both renderers' CPU time; see docs/results.md, "POV-Ray
# media".
#   make bench-pov                      200x150
#   make bench-pov BENCH_SIZE=400x300
#   make bench-pov PEER=                without the peer warehouse (the slowest POV-Ray render)
BENCH_IMGDIFF := $(BUILD)/tests/sdray/rel/imgdiff
.PHONY: bench-pov
bench-pov: $(SDRAY) $(BENCH_IMGDIFF) $(GEN_GRIDS) | $(BUILD)/.deps-peer
	SDRAY=$(SDRAY) IMGDIFF=$(BENCH_IMGDIFF) GEN_GRIDS=$(GEN_GRIDS) BENCH_SIZE=$(BENCH_SIZE) \
	  $(if $(filter command line,$(origin PEER)),PEER=$(PEER)) sh bench/pov/run.sh

# make bench-farm: crops, ranks and frame ranges (bench/farm/run.sh): sdray-mpi with 1 and 2
# ranks, the price of one tree per tile (1, 4, 16, 64 tiles, and 16 tiles after a shared coarse
# pass), frame ranges of a 24-frame pan and dolly against the whole sequence; see
# docs/results.md, "Beyond one machine". The march alone is ~100 s of CPU at the default size.
#   make bench-farm                                       800x600x9, frames 160x120x1 (48x36)
#   make bench-farm FARM_SIZE=400x300 FARM_RAYS=4         a quicker run
#   make bench-farm FRAME_SIZE=96x72 SKIP=1,2             the frame table alone, smaller
.PHONY: bench-farm
bench-farm: $(SDRAY) $(SDRAY_MERGE) $(SDRAY_MPI) $(BUILD)/tests/sdray/rel/tools/cropdiff
	SDRAY=$(SDRAY) SDRAY_MPI=$(SDRAY_MPI) SDRAY_MERGE=$(SDRAY_MERGE) \
	  CROPDIFF=$(BUILD)/tests/sdray/rel/tools/cropdiff FARM_SIZE=$(FARM_SIZE) FARM_RAYS=$(FARM_RAYS) \
	  FRAME_SIZE=$(FRAME_SIZE) CFRAME_SIZE=$(CFRAME_SIZE) SKIP=$(SKIP) sh bench/farm/run.sh
