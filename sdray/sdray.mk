# sdray: the scene language, the smoke shader, the marcher, image output, the CLI (C99).
#
# sdray/src/*.c except main.c form libsdr.a and libsdray-common.a; main.c is the command line.
# libsdray-common.a holds the pieces sdinspect shares with sdray (SDRAY_COMMON_SRC: the atomic
# file writer and helpers, the pixel map); every program of sdray links both archives
# (SDRAY_ARCHIVES_<variant>, libsdr.a first). Tests: tests/sdray/test_*.c (C programs, linked
# with them; run from the repository root) and tests/sdray/test_*.sh (shell tests, given
# SDRAY=<binary>), built normally and under ASan.

SDRAY_COMMON_SRC := sdray/src/fileio.c sdray/src/pixmap.c
SDRAY_SRC     := $(filter-out sdray/src/main.c $(SDRAY_COMMON_SRC),$(wildcard sdray/src/*.c))
SDRAY_CXXSRC  := $(wildcard sdray/src/*.cpp)
SDRAY_CTESTS  := $(basename $(notdir $(wildcard tests/sdray/test_*.c)))
SDRAY_SHTESTS := $(notdir $(wildcard tests/sdray/test_*.sh))
# OpenVDB (tools/deps.sh group "vdb") for the density files; vdb.cpp is the only C++ in sdray, so
# the C link adds the C++ runtime
SDRAY_LIBS    := -lOpenEXRCore -lpng16 -lopenvdb -ltbb -lImath -lstdc++ -lz -lm -lpthread
SDRAY_CXXFLAGS := $(CXXSTD) -Isdray/src
SDRAY_CFLAGS  := $(CSTD) $(CPPFLAGS_COMMON) -Isdray/src -Ilibsd/include \
                 -DSD_VERSION_STRING='"$(SD_VERSION)"' -DSD_DIM=4

SDRAY_VFLAGS_rel  := $(OPT) -O3
SDRAY_VFLAGS_asan := -O1 -g $(SAN)
SDRAY_LIBSD_rel   := $(BUILD)/libsd/d4/libsd.a
SDRAY_LIBSD_asan  := $(BUILD)/libsd/asan/libsd.a
# the release build's common archive is the one sdinspect links, in build/lib
SDRAY_COMMON_A_rel  := $(BUILD)/lib/libsdray-common.a
SDRAY_COMMON_A_asan := $(BUILD)/sdray/asan/libsdray-common.a
SDRAY_ARCHIVES_rel  := $(BUILD)/sdray/rel/libsdr.a $(SDRAY_COMMON_A_rel)
SDRAY_ARCHIVES_asan := $(BUILD)/sdray/asan/libsdr.a $(SDRAY_COMMON_A_asan)

define sdray_variant
$(BUILD)/sdray/$(1)/%.o: sdray/src/%.c | $(BUILD)/.deps-build $(BUILD)/.deps-image
	@mkdir -p $$(@D)
	$$(CC) $$(SDRAY_CFLAGS) $$(SDRAY_VFLAGS_$(1)) $$(DEPFLAGS) -c $$< -o $$@
$(BUILD)/sdray/$(1)/%.o: sdray/src/%.cpp | $(BUILD)/.deps-build $(BUILD)/.deps-vdb
	@mkdir -p $$(@D)
	$$(CXX) $$(SDRAY_CXXFLAGS) $$(SDRAY_VFLAGS_$(1)) $$(DEPFLAGS) -c $$< -o $$@
$(BUILD)/sdray/$(1)/libsdr.a: $(patsubst sdray/src/%.c,$(BUILD)/sdray/$(1)/%.o,$(SDRAY_SRC)) \
                              $(patsubst sdray/src/%.cpp,$(BUILD)/sdray/$(1)/%.o,$(SDRAY_CXXSRC))
	@rm -f $$@
	$$(AR) rcs $$@ $$^
$(SDRAY_COMMON_A_$(1)): $(patsubst sdray/src/%.c,$(BUILD)/sdray/$(1)/%.o,$(SDRAY_COMMON_SRC))
	@mkdir -p $$(@D); rm -f $$@
	$$(AR) rcs $$@ $$^
$(BUILD)/sdray/$(1)/sdray: $(BUILD)/sdray/$(1)/main.o $(SDRAY_ARCHIVES_$(1)) $(SDRAY_LIBSD_$(1))
	$$(CC) $$(SDRAY_VFLAGS_$(1)) $$^ $(SDRAY_LIBS) -o $$@
$(BUILD)/sdray/$(1)/bin/%.o: sdray/bin/%.c | $(BUILD)/.deps-build $(BUILD)/.deps-image
	@mkdir -p $$(@D)
	$$(CC) $$(SDRAY_CFLAGS) $$(SDRAY_VFLAGS_$(1)) $$(DEPFLAGS) -c $$< -o $$@
$(BUILD)/sdray/$(1)/sdray-merge: $(BUILD)/sdray/$(1)/bin/merge.o $(SDRAY_ARCHIVES_$(1)) $(SDRAY_LIBSD_$(1))
	$$(CC) $$(SDRAY_VFLAGS_$(1)) $$^ $(SDRAY_LIBS) -o $$@
$(BUILD)/tests/sdray/$(1)/tools/%: tests/sdray/tools/%.c $(SDRAY_ARCHIVES_$(1)) $(SDRAY_LIBSD_$(1))
	@mkdir -p $$(@D)
	$$(CC) $$(SDRAY_CFLAGS) $$(SDRAY_VFLAGS_$(1)) $$(DEPFLAGS) $$< $(SDRAY_ARCHIVES_$(1)) \
	  $(SDRAY_LIBSD_$(1)) $(SDRAY_LIBS) -o $$@
$(BUILD)/tests/sdray/$(1)/%: tests/sdray/%.c $(SDRAY_ARCHIVES_$(1)) $(SDRAY_LIBSD_$(1))
	@mkdir -p $$(@D)
	$$(CC) $$(SDRAY_CFLAGS) $$(SDRAY_VFLAGS_$(1)) $$(DEPFLAGS) -Itests/sdray $$< $(SDRAY_ARCHIVES_$(1)) \
	  $(SDRAY_LIBSD_$(1)) $(SDRAY_LIBS) -o $$@
endef
$(foreach v,rel asan,$(eval $(call sdray_variant,$(v))))

SDRAY := $(BUILD)/bin/sdray
$(SDRAY): $(BUILD)/sdray/rel/sdray
	@mkdir -p $(@D); cp $< $@.tmp && mv -f $@.tmp $@
ifneq ($(wildcard sdray/src/main.c),)
ALL_TARGETS += $(SDRAY)
endif
# sdray-merge: crops into one picture (sdray/bin/merge.c)
SDRAY_MERGE := $(BUILD)/bin/sdray-merge
$(SDRAY_MERGE): $(BUILD)/sdray/rel/sdray-merge
	@mkdir -p $(@D); cp $< $@.tmp && mv -f $@.tmp $@
ALL_TARGETS += $(SDRAY_MERGE)

# (defined before the rules that name it: prerequisites expand when read)
# sdray-mpi: one render across MPI ranks (sdray/bin/mpi.c), built with Open MPI's mpicc. `make`
# builds it when mpicc is there; `make check` installs Open MPI (tools/deps.sh mpi) and tests it.
MPICC ?= mpicc
SDRAY_MPI := $(BUILD)/bin/sdray-mpi
$(BUILD)/sdray/mpi/mpi.o: sdray/bin/mpi.c | $(BUILD)/.deps-build $(BUILD)/.deps-image $(BUILD)/.deps-mpi
	@mkdir -p $(@D)
	$(MPICC) $(SDRAY_CFLAGS) $(SDRAY_VFLAGS_rel) $(DEPFLAGS) -c $< -o $@
$(BUILD)/sdray/mpi/sdray-mpi: $(BUILD)/sdray/mpi/mpi.o $(SDRAY_ARCHIVES_rel) $(SDRAY_LIBSD_rel)
	$(MPICC) $(SDRAY_VFLAGS_rel) $^ $(SDRAY_LIBS) -o $@
$(SDRAY_MPI): $(BUILD)/sdray/mpi/sdray-mpi
	@mkdir -p $(@D); cp $< $@.tmp && mv -f $@.tmp $@
ifneq ($(shell command -v $(MPICC) 2>/dev/null),)
ALL_TARGETS += $(SDRAY_MPI)
endif
.PHONY: check-mpi
check-mpi: $(SDRAY_MPI) $(SDRAY) $(SDRAY_MERGE) $(BUILD)/tests/sdray/rel/tools/cropdiff | $(BUILD)/.deps-mpi
	@fail=0; for t in test_mpi test_slurm; do \
	  SDRAY=$(SDRAY) SDRAY_MPI=$(SDRAY_MPI) SDRAY_MERGE=$(SDRAY_MERGE) \
	  CROPDIFF=$(BUILD)/tests/sdray/rel/tools/cropdiff TMPDIR=$(BUILD)/tmp \
	  $(RUNTEST) mpi/$$t sh tests/mpi/$$t.sh || fail=1; done; exit $$fail
CHECK_TARGETS += check-mpi

.PHONY: check-sdray
SDRAY_TEST_BINS := $(foreach v,rel asan,$(addprefix $(BUILD)/tests/sdray/$(v)/,$(SDRAY_CTESTS)))
# imgdiff: the 8-bit sRGB image difference of the POV-Ray comparisons (test_pov.sh, bench-pov);
# gen_grids: density files of known fields (C++ and OpenVDB, like sdray/src/vdb.cpp)
GEN_GRIDS := $(BUILD)/tests/sdray/gen_grids
$(GEN_GRIDS): tests/sdray/gen_grids.cpp $(SDRAY_ARCHIVES_rel) | $(BUILD)/.deps-vdb
	@mkdir -p $(@D)
	$(CXX) $(SDRAY_CXXFLAGS) -O2 $< $(SDRAY_ARCHIVES_rel) $(SDRAY_LIBS) -o $@
SDRAY_TEST_TOOLS := $(foreach v,rel asan,$(BUILD)/tests/sdray/$(v)/imgdiff) $(GEN_GRIDS)

# scenes/vdb-smoke.sds reads this grid (a path relative to the scene, so it needs BUILD=build):
# sdray's procedural smoke sampled on 256^3 voxels, generated rather than committed (55 MB)
SCENE_VDB := $(BUILD)/scenes/smoke256.vdb
$(SCENE_VDB): $(GEN_GRIDS)
	@mkdir -p $(@D)
	$(GEN_GRIDS) smoke 256 $@.tmp.vdb --box -2,0,-2,2,3,2 --frequency 0.6 --octaves 4 --smokevary 1
	mv -f $@.tmp.vdb $@
ifneq ($(wildcard sdray/src/main.c),)
ALL_TARGETS += $(SCENE_VDB)
endif
# (test_render renders every scenes/*.sds, vdb-smoke.sds too)
check-sdray: $(SDRAY_TEST_BINS) $(SDRAY_TEST_TOOLS) $(SCENE_VDB) \
             $(if $(wildcard sdray/src/main.c),$(SDRAY) $(BUILD)/sdray/asan/sdray) \
             $(BUILD)/sdray/rel/sdray-merge $(BUILD)/sdray/asan/sdray-merge \
             $(BUILD)/tests/sdray/rel/tools/cropdiff
	@fail=0; for v in rel asan; do \
	  for t in $(SDRAY_CTESTS); do $(RUNTEST) sdray/$$v/$$t $(BUILD)/tests/sdray/$$v/$$t || fail=1; done; \
	  for t in $(SDRAY_SHTESTS); do SDRAY=$(BUILD)/sdray/$$v/sdray SDRAY_MERGE=$(BUILD)/sdray/$$v/sdray-merge \
	    IMGDIFF=$(BUILD)/tests/sdray/$$v/imgdiff CROPDIFF=$(BUILD)/tests/sdray/rel/tools/cropdiff \
	    GEN_GRIDS=$(GEN_GRIDS) TMPDIR=$(BUILD)/tmp LSAN_OPTIONS=suppressions=$(CURDIR)/tests/sdray/lsan.supp \
	    $(RUNTEST) sdray/$$v/$$t sh tests/sdray/$$t || fail=1; done; done; exit $$fail
ifneq ($(SDRAY_CTESTS)$(SDRAY_SHTESTS),)
CHECK_TARGETS += check-sdray
endif

# The README's first command: build everything (sdinspect too, for the README's next commands)
# and render the default scene. RENDER_FLAGS: more sdray options, e.g. --size 200x150.
.PHONY: render
render: all
	$(SDRAY) $(RENDER_FLAGS) -o warehouse.png scenes/warehouse.sds

.PHONY: install-sdray uninstall-sdray
install-sdray: $(SDRAY) $(SDRAY_MERGE)
	install -d $(DESTDIR)$(PREFIX)/bin $(DESTDIR)$(PREFIX)/share/man/man1
	install -m 755 $(SDRAY) $(SDRAY_MERGE) $(DESTDIR)$(PREFIX)/bin/
	if [ -x $(SDRAY_MPI) ]; then install -m 755 $(SDRAY_MPI) $(DESTDIR)$(PREFIX)/bin/; fi
	if [ -f docs/man/sdray.1 ]; then install -m 644 docs/man/sdray.1 $(DESTDIR)$(PREFIX)/share/man/man1/; fi
uninstall-sdray:
	rm -f $(DESTDIR)$(PREFIX)/bin/sdray $(DESTDIR)$(PREFIX)/bin/sdray-merge \
	  $(DESTDIR)$(PREFIX)/bin/sdray-mpi \
	  $(DESTDIR)$(PREFIX)/share/man/man1/sdray.1
ifneq ($(wildcard sdray/src/main.c),)
INSTALL_TARGETS += install-sdray
UNINSTALL_TARGETS += uninstall-sdray
endif

# Benchmarks for sdray live in bench/sdray/*.sh (given SDRAY=<binary>).
SDRAY_BENCH := $(wildcard bench/sdray/*.sh)
.PHONY: bench-sdray
bench-sdray: $(SDRAY)
	@for b in $(SDRAY_BENCH); do echo "== $$b"; SDRAY=$(SDRAY) sh $$b || exit 1; done
ifneq ($(SDRAY_BENCH),)
BENCH_TARGETS += bench-sdray
endif
