# sd: top-level GNU Makefile. One build for everything (docs/building.md).
#
#   make              build libsd, sdray (and sdinspect when VTK is present)
#   make check        build and run every test (installs missing Debian packages as root)
#   make bench        run the benchmarks (tables on stdout)
#   make render       render the default scene to warehouse.png
#   make install PREFIX=/usr/local     make uninstall     make clean
#
# Each component keeps its rules in its own fragment (libsd/libsd.mk, sdray/sdray.mk,
# sdinspect/sdinspect.mk, tests/*.mk); they append to ALL_TARGETS, CHECK_TARGETS and
# BENCH_TARGETS. Build products go to build/ (BUILD=...), never beside the sources.

.DEFAULT_GOAL := all
SHELL   := /bin/sh
PREFIX  ?= /usr/local
BUILD   ?= build
SD_DIM  ?= 4

CC      ?= cc
CXX     ?= c++
AR      ?= ar
CSTD    := -std=c99 -Wall -Wextra -Wpedantic -Werror
CXXSTD  := -std=c++17 -Wall -Wextra -Wpedantic -Werror
OPT     ?= -O2 -g
SAN     := -fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=all
# Header dependencies come from the compiler: every compile writes TARGET.d beside its target
# (-MP adds a phony rule per header, so a deleted header does not break the build); the .d
# files are read back at the end of this file. In a rule made by $(eval), write $$(DEPFLAGS).
DEPFLAGS = -MMD -MP -MT $@ -MF $@.d
CPPFLAGS_COMMON := -D_POSIX_C_SOURCE=200809L

DEPS    := tools/deps.sh
# Stamp files under build/ record that a dependency group was checked this build.
define need
$(BUILD)/.deps-$(1):
	@mkdir -p $(BUILD)
	@sh $(DEPS) $(1)
	@touch $$@
endef
$(foreach g,build image oracle vtk memcheck fuzz peer format docs vdb mpi,$(eval $(call need,$(g))))

ALL_TARGETS   :=
CHECK_TARGETS :=
BENCH_TARGETS :=
INSTALL_TARGETS :=
UNINSTALL_TARGETS :=

include version.mk
include libsd/libsd.mk
include sdray/sdray.mk
include sdinspect/sdinspect.mk
include tests/tests.mk
include bench/bench.mk
include tests/fuzz/fuzz.mk

# Formatting (.clang-format, docs/building.md): `make format` rewrites FORMAT_FILES in place;
# check-format (part of make check) fails when one of them is not formatted: libsd, sdray and
# sdinspect (tests/ keeps the layout of its tables of cases by hand).
FORMAT_FILES := $(sort $(wildcard libsd/include/sd/*.h libsd/src/*.c libsd/src/*.h \
                  libsd/examples/*.c sdray/src/*.c sdray/src/*.h sdray/src/*.cpp sdray/bin/*.c \
                  sdinspect/src/*.cpp sdinspect/src/*.h))
format: | $(BUILD)/.deps-format
	clang-format -i --style=file $(FORMAT_FILES)
check-format: | $(BUILD)/.deps-format
	@$(RUNTEST) format/clang-format sh tools/check-format.sh $(FORMAT_FILES)
CHECK_TARGETS += check-format

.PHONY: all check bench clean install uninstall render format check-format
all: $(ALL_TARGETS)

# Each test runs through tools/runtest.sh (one PASS/FAIL line each, logs in build/test-logs);
# the closing "N passed, N failed" line is the one CI reads.
RESULTS := $(BUILD)/test-results
RUNTEST  = sh tools/runtest.sh $(RESULTS)
check:
	@mkdir -p $(BUILD); rm -f $(RESULTS)
	@$(MAKE) --no-print-directory check-groups
	@sh tools/summarize.sh $(RESULTS)
.PHONY: check-groups
check-groups: $(CHECK_TARGETS)

bench: $(BENCH_TARGETS)

install: $(INSTALL_TARGETS)
uninstall: $(UNINSTALL_TARGETS)

clean:
	rm -rf $(BUILD)

# The compiler-written header dependencies of everything built so far (none before the first
# build, when everything is built anyway).
-include $(shell find $(BUILD) -name '*.d' -type f 2>/dev/null)
