# tests/fuzz/fuzz.mk: coverage-guided fuzzing with libFuzzer (clang; tools/deps.sh group "fuzz").
#
#   make fuzz [FUZZ_SECONDS=60]   run each target for FUZZ_SECONDS, one after the other, at nice 19
#   make check-fuzz               (part of make check) replay the seed corpus and the regression
#                                 inputs, then a few thousand fixed-seed mutations of each target
#
# Targets are tests/fuzz/fuzz_<name>.c; seeds tests/fuzz/corpus/<name>/ (committed, small);
# inputs that once crashed, hung or leaked are tests/fuzz/regress/<name>-* and replayed always.
# Each target is linked with only the sources it exercises, built with ASan+UBSan+libFuzzer.
# New inputs a run finds go to build/fuzz/work/<name>/, crashes to build/fuzz/artifacts/.

FUZZ_CC      ?= clang
FUZZ_SECONDS ?= 60
FUZZ_CHECK_RUNS ?= 30000
FUZZ_SAN     := -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer
FUZZ_CFLAGS  := $(CSTD) $(CPPFLAGS_COMMON) -O1 -g $(FUZZ_SAN) -fsanitize=fuzzer-no-link \
                -Ilibsd/include -Ilibsd/src -Isdray/src -DSD_DIM=4 \
                -DSD_VERSION_STRING='"$(SD_VERSION)"' -DSD_ENABLE_ASSERT
FUZZ_NAMES   := $(patsubst tests/fuzz/fuzz_%.c,%,$(wildcard tests/fuzz/fuzz_*.c))
FUZZ_BINS    := $(addprefix $(BUILD)/fuzz/fuzz_,$(FUZZ_NAMES))
# libFuzzer options shared by every run: a hang is an input over 10 s, memory is bounded
FUZZ_OPTS    := -timeout=10 -rss_limit_mb=1536 -malloc_limit_mb=1024 -print_final_stats=1

# what each target links (object stems under sdray/src and libsd/src)
# the parser: parser.c and its layers parse_*.c (parse_impl.h), scene_print.c
FUZZ_OBJS_parser := $(addprefix sdray/,fileio lexer parser $(basename $(notdir $(wildcard sdray/src/parse_*.c))) \
                      scene_print scene geometry pattern noise) fuzz/vdb_none
# the command line: cli.c, the image names and formats, libsd's base.c (the SD_DIM tag)
FUZZ_OBJS_cli    := $(addprefix sdray/,cli fileio image image_exr image_png scene) libsd/base
FUZZ_OBJS_dump   := $(addprefix libsd/,$(basename $(notdir $(LIBSD_SRC))))
FUZZ_LIBS_cli    := -lOpenEXRCore -lpng16 -lz
FUZZ_MAXLEN_parser := 4096
FUZZ_MAXLEN_cli    := 512
FUZZ_MAXLEN_dump   := 65536

# the parser's work limits (parse_impl.h), 100x lower, in every file of the parser: an input that
# reaches one (a #while making a sphere per turn) then costs the instrumented fuzzer milliseconds
# instead of 10-30 s; the limit checks run the same code either way
FUZZ_PARSER_LIMITS := -DMAX_OBJECTS=1000 -DMAX_WHILE_ITERATIONS=1000L -DMAX_TOTAL_ITERATIONS=10000L \
                      -DMAX_INCLUDES=100L
$(BUILD)/fuzz/obj/sdray/%.o: sdray/src/%.c tests/fuzz/fuzz.mk | $(BUILD)/.deps-fuzz $(BUILD)/.deps-image
	@mkdir -p $(@D)
	$(FUZZ_CC) $(FUZZ_CFLAGS) $(DEPFLAGS) $(if $(filter parser parse_%,$*),$(FUZZ_PARSER_LIMITS)) -c $< -o $@
$(BUILD)/fuzz/obj/libsd/%.o: libsd/src/%.c | $(BUILD)/.deps-fuzz
	@mkdir -p $(@D)
	$(FUZZ_CC) $(FUZZ_CFLAGS) $(DEPFLAGS) -c $< -o $@
$(BUILD)/fuzz/obj/fuzz/%.o: tests/fuzz/%.c | $(BUILD)/.deps-fuzz
	@mkdir -p $(@D)
	$(FUZZ_CC) $(FUZZ_CFLAGS) $(DEPFLAGS) -c $< -o $@
$(BUILD)/fuzz/obj/fuzz_%.o: tests/fuzz/fuzz_%.c | $(BUILD)/.deps-fuzz
	@mkdir -p $(@D)
	$(FUZZ_CC) $(FUZZ_CFLAGS) $(DEPFLAGS) -c $< -o $@

define fuzz_link
$(BUILD)/fuzz/fuzz_$(1): $(BUILD)/fuzz/obj/fuzz_$(1).o $(addprefix $(BUILD)/fuzz/obj/,$(addsuffix .o,$(FUZZ_OBJS_$(1)))) | $(BUILD)/.deps-fuzz
	$$(FUZZ_CC) $$(FUZZ_SAN) -fsanitize=fuzzer $$^ $(FUZZ_LIBS_$(1)) -lm -lpthread -o $$@
endef
$(foreach t,$(FUZZ_NAMES),$(eval $(call fuzz_link,$(t))))

.PHONY: fuzz check-fuzz
fuzz: $(FUZZ_BINS)
	@mkdir -p $(BUILD)/fuzz/artifacts
	@for t in $(FUZZ_NAMES); do \
	  case $$t in parser) ml=$(FUZZ_MAXLEN_parser);; cli) ml=$(FUZZ_MAXLEN_cli);; *) ml=$(FUZZ_MAXLEN_dump);; esac; \
	  mkdir -p $(BUILD)/fuzz/work/$$t; echo "== fuzz_$$t for $(FUZZ_SECONDS) s"; \
	  nice -n 19 $(BUILD)/fuzz/fuzz_$$t $(FUZZ_OPTS) -max_len=$$ml -max_total_time=$(FUZZ_SECONDS) \
	    -artifact_prefix=$(BUILD)/fuzz/artifacts/$$t- $(BUILD)/fuzz/work/$$t tests/fuzz/corpus/$$t \
	    >$(BUILD)/fuzz/$$t.log 2>&1; rc=$$?; \
	  grep -E '^(Done|stat::|SUMMARY)|ERROR|Test unit written' $(BUILD)/fuzz/$$t.log; \
	  if [ $$rc -ne 0 ]; then echo "fuzz_$$t: exit $$rc, input in $(BUILD)/fuzz/artifacts, log $(BUILD)/fuzz/$$t.log"; exit 1; fi; \
	done

# In make check: every regression input and seed once, then FUZZ_CHECK_RUNS mutations with a
# fixed seed from a fresh work directory (the same inputs every time).
check-fuzz: $(FUZZ_BINS)
	@fail=0; for t in $(FUZZ_NAMES); do \
	  case $$t in parser) ml=$(FUZZ_MAXLEN_parser);; cli) ml=$(FUZZ_MAXLEN_cli);; *) ml=$(FUZZ_MAXLEN_dump);; esac; \
	  rm -rf $(BUILD)/fuzz/check/$$t; mkdir -p $(BUILD)/fuzz/check/$$t; \
	  reg=$$(ls tests/fuzz/regress/$$t-* 2>/dev/null); \
	  if [ -n "$$reg" ]; then $(RUNTEST) fuzz/$$t-regress $(BUILD)/fuzz/fuzz_$$t $(FUZZ_OPTS) $$reg || fail=1; fi; \
	  $(RUNTEST) fuzz/$$t $(BUILD)/fuzz/fuzz_$$t $(FUZZ_OPTS) -seed=1 -max_len=$$ml -runs=$(FUZZ_CHECK_RUNS) \
	    -artifact_prefix=$(BUILD)/fuzz/check/$$t- $(BUILD)/fuzz/check/$$t tests/fuzz/corpus/$$t || fail=1; \
	done; exit $$fail
CHECK_TARGETS += check-fuzz
