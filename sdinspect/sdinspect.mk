# sdinspect: the C++17 / VTK 9.1 viewer of sd-tree dumps (docs/sdinspect.md).
#
# sdinspect/src/*.cpp form the binary; slice.cpp (the exact sections) needs no VTK and is also
# linked into the unit test tests/sdinspect/test_slice.cpp, built normally and under ASan.
# tests/sdinspect/gen_tree.c writes the test dumps, gen_camera.c dumps with pixel maps; check_output.cpp reads sdinspect's files
# back with VTK; tests/sdinspect/test_*.sh drive the binary (rendering ones under xvfb-run -a).
# Only these targets wait for the VTK install group ($(BUILD)/.deps-vtk).
# The camera view reads sdray's pixel map through sdray's own reader: sdinspect links sdray's
# library of shared pieces (libsdray-common.a: pixmap.c, and fileio.c, which it reads and writes
# files with; built by sdray/sdray.mk, the release one in build/lib), -Isdray/src for their headers.

SDI_SRC     := $(wildcard sdinspect/src/*.cpp)
SDI_OBJ     := $(patsubst sdinspect/src/%.cpp,$(BUILD)/sdinspect/%.o,$(SDI_SRC))
SDI_CXXFLAGS := $(CXXSTD) -O1 -g -DSD_DIM=4 -Ilibsd/include -Isdinspect/src -Isdray/src \
                -DSD_VERSION_STRING='"$(SD_VERSION)"'
SDI_VTK_CXXFLAGS := -isystem /usr/include/vtk-9.1
# The nine every VTK program here needs (docs/building.md, "VTK"), plus charts, text,
# annotation and the interaction widgets.
SDI_VTK_LIBS := -lvtkRenderingOpenGL2-9.1 -lvtkRenderingCore-9.1 -lvtkIOImage-9.1 -lvtkIOXML-9.1 \
                -lvtkFiltersGeneral-9.1 -lvtkFiltersCore-9.1 -lvtkCommonExecutionModel-9.1 \
                -lvtkCommonDataModel-9.1 -lvtkCommonCore-9.1 \
                -lvtkChartsCore-9.1 -lvtkViewsContext2D-9.1 -lvtkRenderingContext2D-9.1 \
                -lvtkRenderingContextOpenGL2-9.1 -lvtkRenderingFreeType-9.1 \
                -lvtkRenderingAnnotation-9.1 -lvtkInteractionWidgets-9.1 \
                -lvtkInteractionStyle-9.1 -lvtkCommonColor-9.1 -lX11
SDI_LIBSD   := $(BUILD)/libsd/d4/libsd.a
SDINSPECT   := $(BUILD)/bin/sdinspect
SDI_SDR_LIB := $(SDRAY_COMMON_A_rel)
SDI_SDR_ASAN_LIB := $(SDRAY_COMMON_A_asan)

# One VTK translation unit at a time even under make -j (each takes ~250 MB and a core): the
# VTK objects are chained by order-only prerequisites (.NOTPARALLEL with targets needs make 4.4).
$(BUILD)/sdinspect/plots.o: | $(BUILD)/sdinspect/view.o
$(BUILD)/sdinspect/interact.o: | $(BUILD)/sdinspect/plots.o
$(BUILD)/sdinspect/camera_view.o: | $(BUILD)/sdinspect/interact.o
$(BUILD)/sdinspect/camera.o: | $(BUILD)/sdinspect/camera_view.o
$(BUILD)/sdinspect/slice.o: sdinspect/src/slice.cpp | $(BUILD)/.deps-build
	@mkdir -p $(@D)
	$(CXX) $(SDI_CXXFLAGS) $(DEPFLAGS) -c $< -o $@
$(BUILD)/sdinspect/%.o: sdinspect/src/%.cpp | $(BUILD)/.deps-vtk
	@mkdir -p $(@D)
	$(CXX) $(SDI_CXXFLAGS) $(SDI_VTK_CXXFLAGS) $(DEPFLAGS) -c $< -o $@
$(SDINSPECT): $(SDI_OBJ) $(SDI_SDR_LIB) $(SDI_LIBSD) | $(BUILD)/.deps-vtk
	@mkdir -p $(@D)
	$(CXX) $(SDI_OBJ) $(SDI_SDR_LIB) $(SDI_LIBSD) $(SDI_VTK_LIBS) -lm -lpthread -o $@
ifneq ($(SDI_SRC),)
ALL_TARGETS += $(SDINSPECT)
endif

# The ASan+UBSan build, for the tests (VTK itself is not instrumented; UBSan's vptr check needs
# the typeinfo of vtkViewsCore too).
SDI_ASAN_OBJ := $(patsubst sdinspect/src/%.cpp,$(BUILD)/sdinspect/asan/%.o,$(SDI_SRC))
$(BUILD)/sdinspect/asan/plots.o: | $(BUILD)/sdinspect/asan/view.o
$(BUILD)/sdinspect/asan/interact.o: | $(BUILD)/sdinspect/asan/plots.o
$(BUILD)/sdinspect/asan/camera_view.o: | $(BUILD)/sdinspect/asan/interact.o
$(BUILD)/sdinspect/asan/camera.o: | $(BUILD)/sdinspect/asan/camera_view.o
$(BUILD)/sdinspect/asan/view.o: | $(BUILD)/sdinspect/camera.o
$(BUILD)/sdinspect/asan/slice.o: sdinspect/src/slice.cpp | $(BUILD)/.deps-build
	@mkdir -p $(@D)
	$(CXX) $(SDI_CXXFLAGS) $(SAN) $(DEPFLAGS) -c $< -o $@
$(BUILD)/sdinspect/asan/%.o: sdinspect/src/%.cpp | $(BUILD)/.deps-vtk
	@mkdir -p $(@D)
	$(CXX) $(SDI_CXXFLAGS) $(SAN) $(SDI_VTK_CXXFLAGS) $(DEPFLAGS) -c $< -o $@
$(BUILD)/sdinspect/asan/sdinspect: $(SDI_ASAN_OBJ) $(SDI_SDR_ASAN_LIB) $(BUILD)/libsd/asan/libsd.a \
                                   | $(BUILD)/.deps-vtk
	$(CXX) $(SAN) $(SDI_ASAN_OBJ) $(SDI_SDR_ASAN_LIB) $(BUILD)/libsd/asan/libsd.a \
	  $(SDI_VTK_LIBS) -lvtkViewsCore-9.1 \
	  -lm -lpthread -o $@

# ---- tests ----------------------------------------------------------------------------
SDI_TDIR    := $(BUILD)/tests/sdinspect
SDI_SHTESTS := $(notdir $(wildcard tests/sdinspect/test_*.sh))
$(SDI_TDIR)/gen_tree: tests/sdinspect/gen_tree.c $(SDI_LIBSD)
	@mkdir -p $(@D)
	$(CC) $(CSTD) $(CPPFLAGS_COMMON) $(DEPFLAGS) -O2 -DSD_DIM=4 -Ilibsd/include $< $(SDI_LIBSD) -lm -lpthread -o $@
# gen_camera writes a dump and its pixel map with pixmap.c, as sdray --dump does.
$(SDI_TDIR)/gen_camera: tests/sdinspect/gen_camera.c $(SDI_SDR_LIB) $(SDI_LIBSD)
	@mkdir -p $(@D)
	$(CC) $(CSTD) $(CPPFLAGS_COMMON) $(DEPFLAGS) -O2 -DSD_DIM=4 -Ilibsd/include -Isdray/src $< \
	  $(SDI_SDR_LIB) $(SDI_LIBSD) -lm -lpthread -o $@
$(SDI_TDIR)/test_slice: tests/sdinspect/test_slice.cpp $(BUILD)/sdinspect/slice.o $(SDI_LIBSD)
	@mkdir -p $(@D)
	$(CXX) $(SDI_CXXFLAGS) $(DEPFLAGS) $^ -lm -lpthread -o $@
$(SDI_TDIR)/asan/test_slice: tests/sdinspect/test_slice.cpp $(BUILD)/sdinspect/asan/slice.o \
                             $(BUILD)/libsd/asan/libsd.a
	@mkdir -p $(@D)
	$(CXX) $(SDI_CXXFLAGS) $(SAN) $(DEPFLAGS) $^ -lm -lpthread -o $@
$(SDI_TDIR)/check_output: tests/sdinspect/check_output.cpp $(SDI_LIBSD) | $(BUILD)/.deps-vtk
	@mkdir -p $(@D)
	$(CXX) $(SDI_CXXFLAGS) $(SDI_VTK_CXXFLAGS) $(DEPFLAGS) $< $(SDI_LIBSD) -lvtkIOXML-9.1 -lvtkIOImage-9.1 \
	  -lvtkCommonDataModel-9.1 -lvtkCommonExecutionModel-9.1 -lvtkCommonCore-9.1 -lm -lpthread -o $@

# The test trees (gen_tree MODE FUNCTION QUERIES): a uniform one, and adaptive ones in each
# refinement mode; the flat one is the 24 roots alone (big cells: generic sections).
SDI_DUMPDIR := $(SDI_TDIR)/dumps
SDI_DUMP_uniform    := none uniform 5
SDI_DUMP_flat       := compatible flat 0
SDI_DUMP_compatible := compatible front 400
SDI_DUMP_none       := none front 1500
SDI_DUMP_ondemand   := on-demand smooth 1500
SDI_DUMPS := $(foreach d,uniform flat compatible none ondemand,$(SDI_DUMPDIR)/$(d).dump)
$(SDI_DUMPDIR)/%.dump: $(SDI_TDIR)/gen_tree
	@mkdir -p $(@D)
	$(SDI_TDIR)/gen_tree $(SDI_DUMP_$*) $@

SDI_TEST_BINS := $(SDI_TDIR)/gen_tree $(SDI_TDIR)/gen_camera $(SDI_TDIR)/test_slice $(SDI_TDIR)/asan/test_slice \
                 $(SDI_TDIR)/check_output $(BUILD)/sdinspect/asan/sdinspect
# The shell tests render, so they run under a private X server (xvfb-run -a: a free display),
# with the release and the ASan binary; leak checks are off for the rendering test because Mesa
# and VTK's render pipeline leak a few bytes at exit that are not ours.
# -noreset: a server that resets when its last client leaves refuses (or drops) the next one
# for a moment, which made back-to-back renders fail now and then.
SDI_XVFB := -screen 0 1280x1024x24 -noreset
.PHONY: check-sdinspect
check-sdinspect: $(SDINSPECT) $(SDI_TEST_BINS) $(SDI_DUMPS) $(SDRAY)
	@mkdir -p $(BUILD)/tmp; fail=0; \
	$(RUNTEST) sdinspect/test_slice $(SDI_TDIR)/test_slice $(SDI_DUMPS) || fail=1; \
	$(RUNTEST) sdinspect/asan/test_slice $(SDI_TDIR)/asan/test_slice $(SDI_DUMPDIR)/uniform.dump \
	  $(SDI_DUMPDIR)/flat.dump $(SDI_DUMPDIR)/none.dump || fail=1; \
	for v in rel asan; do bin=$(SDINSPECT); [ $$v = asan ] && bin=$(BUILD)/sdinspect/asan/sdinspect; \
	for t in $(SDI_SHTESTS); do lk=1; case $$t in *render*|*sdray*|*camera*) lk=0;; esac; \
	  SDINSPECT=$$bin SDRAY=$(SDRAY) SDI_TOOLS=$(SDI_TDIR) SDI_DUMPS=$(SDI_DUMPDIR) \
	  ASAN_OPTIONS=detect_leaks=$$lk TMPDIR=$(BUILD)/tmp \
	  $(RUNTEST) sdinspect/$$v/$$t xvfb-run -a -s "$(SDI_XVFB)" sh tests/sdinspect/$$t || fail=1; \
	done; done; exit $$fail
ifneq ($(SDI_SRC),)
CHECK_TARGETS += check-sdinspect
endif

# ---- install --------------------------------------------------------------------------
.PHONY: install-sdinspect uninstall-sdinspect
install-sdinspect: $(SDINSPECT)
	install -d $(DESTDIR)$(PREFIX)/bin $(DESTDIR)$(PREFIX)/share/man/man1
	install -m 755 $(SDINSPECT) $(DESTDIR)$(PREFIX)/bin/
	install -m 644 docs/man/sdinspect.1 $(DESTDIR)$(PREFIX)/share/man/man1/
uninstall-sdinspect:
	rm -f $(DESTDIR)$(PREFIX)/bin/sdinspect $(DESTDIR)$(PREFIX)/share/man/man1/sdinspect.1
ifneq ($(SDI_SRC),)
INSTALL_TARGETS += install-sdinspect
UNINSTALL_TARGETS += uninstall-sdinspect
endif
