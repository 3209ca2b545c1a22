# libsd: the pointerless simplex hierarchy (plain C99, libc + libm only).
#
# Objects are built once per variant: d4 (the library, -fPIC), d2 and d3 (dimension tests),
# asan (sanitizer tests, 4D). Tests are tests/libsd/test_*.c, one program each, built and
# run for every variant; the CGAL oracle is tests/oracle/*.cpp.

LIBSD_SRC    := $(wildcard libsd/src/*.c)
LIBSD_TESTS  := $(basename $(notdir $(wildcard tests/libsd/test_*.c)))
# -fvisibility=hidden: libsd.so exports only what the headers mark SD_API (sd_api.h).
LIBSD_CFLAGS := $(CSTD) $(CPPFLAGS_COMMON) -Ilibsd/include -Ilibsd/src -fvisibility=hidden
LIBSD_SONAME := libsd.so.$(SD_VERSION_MAJOR)

# variant -> extra flags
LIBSD_VFLAGS_d4   := -DSD_DIM=4 $(OPT) -fPIC
LIBSD_VFLAGS_d3   := -DSD_DIM=3 $(OPT) -DSD_ENABLE_ASSERT
LIBSD_VFLAGS_d2   := -DSD_DIM=2 $(OPT) -DSD_ENABLE_ASSERT
LIBSD_VFLAGS_asan := -DSD_DIM=4 -O1 -g $(SAN) -DSD_ENABLE_ASSERT
LIBSD_VFLAGS_t4   := -DSD_DIM=4 $(OPT) -DSD_ENABLE_ASSERT
LIBSD_VFLAGS_tsan := -DSD_DIM=4 -O1 -g -fsanitize=thread -DSD_ENABLE_ASSERT
LIBSD_VARIANTS    := d4 d3 d2 asan t4 tsan

define libsd_variant
$(BUILD)/libsd/$(1)/%.o: libsd/src/%.c | $(BUILD)/.deps-build
	@mkdir -p $$(@D)
	$$(CC) $$(LIBSD_CFLAGS) $$(LIBSD_VFLAGS_$(1)) $$(DEPFLAGS) -c $$< -o $$@
$(BUILD)/libsd/$(1)/libsd.a: $(patsubst libsd/src/%.c,$(BUILD)/libsd/$(1)/%.o,$(LIBSD_SRC))
	@rm -f $$@
	$$(AR) rcs $$@ $$^
$(BUILD)/tests/libsd/$(1)/%: tests/libsd/%.c $(BUILD)/libsd/$(1)/libsd.a
	@mkdir -p $$(@D)
	$$(CC) $$(LIBSD_CFLAGS) $$(LIBSD_VFLAGS_$(1)) $$(DEPFLAGS) -Itests/libsd $$< $(BUILD)/libsd/$(1)/libsd.a -lm -lpthread -o $$@
endef
$(foreach v,$(LIBSD_VARIANTS),$(eval $(call libsd_variant,$(v))))

# The installable library: 4D, release flags, static and shared with a soname.
LIBSD_A  := $(BUILD)/lib/libsd.a
LIBSD_SO := $(BUILD)/lib/libsd.so.$(SD_VERSION)
$(LIBSD_A): $(BUILD)/libsd/d4/libsd.a
	@mkdir -p $(@D); cp $< $@
$(LIBSD_SO): $(patsubst libsd/src/%.c,$(BUILD)/libsd/d4/%.o,$(LIBSD_SRC))
	@mkdir -p $(@D)
	$(CC) -shared -Wl,-soname,$(LIBSD_SONAME) $^ -lm -lpthread -o $@
	ln -sf libsd.so.$(SD_VERSION) $(BUILD)/lib/$(LIBSD_SONAME)
	ln -sf $(LIBSD_SONAME) $(BUILD)/lib/libsd.so
ALL_TARGETS += $(LIBSD_A) $(LIBSD_SO)

# ---- tests ----------------------------------------------------------------------------
# Every test in 2D, 3D and 4D (with assertions on) and under ASan+UBSan; one under valgrind.
LIBSD_TEST_BINS := $(foreach v,d2 d3 t4 asan,$(addprefix $(BUILD)/tests/libsd/$(v)/,$(LIBSD_TESTS)))
.PHONY: check-libsd check-libsd-valgrind check-oracle
check-libsd: $(LIBSD_TEST_BINS)
	@fail=0; for v in d2 d3 t4 asan; do for t in $(LIBSD_TESTS); do \
	  $(RUNTEST) libsd/$$v/$$t $(BUILD)/tests/libsd/$$v/$$t || fail=1; done; done; exit $$fail
CHECK_TARGETS += check-libsd

# ThreadSanitizer over the tests that run many threads on one tree (4D). TSAN_OPTIONS makes a
# report fail the test (exit code 66) and keeps the report in the log.
LIBSD_TSAN_TESTS := test_threads test_kdtree
LIBSD_TSAN_BINS  := $(addprefix $(BUILD)/tests/libsd/tsan/,$(LIBSD_TSAN_TESTS))
.PHONY: check-libsd-tsan
check-libsd-tsan: $(LIBSD_TSAN_BINS)
	@fail=0; for t in $(LIBSD_TSAN_TESTS); do \
	  TSAN_OPTIONS="halt_on_error=1 exitcode=66 second_deadlock_stack=1" \
	    $(RUNTEST) libsd/tsan/$$t $(BUILD)/tests/libsd/tsan/$$t || fail=1; done; exit $$fail
CHECK_TARGETS += check-libsd-tsan

# valgrind memcheck over every libsd test: the 2D builds (the code is dimension-generic and 2D runs
# in seconds under valgrind), and the 4D table test.
LIBSD_VALGRIND_BINS := $(addprefix $(BUILD)/tests/libsd/d2/,$(LIBSD_TESTS)) $(BUILD)/tests/libsd/t4/test_table
check-libsd-valgrind: $(LIBSD_VALGRIND_BINS) | $(BUILD)/.deps-memcheck
	@fail=0; for b in $(LIBSD_VALGRIND_BINS); do \
	  $(RUNTEST) valgrind/$$(basename $$(dirname $$b))/$$(basename $$b) valgrind -q --leak-check=full \
	    --errors-for-leak-kinds=all --error-exitcode=9 $$b || fail=1; done; exit $$fail
CHECK_TARGETS += check-libsd-valgrind

# ---- the CGAL oracle (C++17; needs CGAL, Eigen, GMP, MPFR) ----------------------------
ORACLE_SRC   := $(wildcard tests/oracle/*.cpp)
ORACLE_BINS  := $(patsubst tests/oracle/%.cpp,$(BUILD)/tests/oracle/%,$(ORACLE_SRC))
ORACLE_FLAGS := $(CXXSTD) -O1 -frounding-math -DCGAL_EIGEN3_ENABLED -isystem /usr/include/eigen3 \
                -DSD_DIM=4 -Ilibsd/include -Wno-unused-parameter
$(BUILD)/tests/oracle/%: tests/oracle/%.cpp $(BUILD)/libsd/t4/libsd.a | $(BUILD)/.deps-oracle
	@mkdir -p $(@D)
	$(CXX) $(ORACLE_FLAGS) $(DEPFLAGS) $< $(BUILD)/libsd/t4/libsd.a -lmpfr -lgmp -lpthread -o $@
check-oracle: $(ORACLE_BINS)
	@fail=0; for t in $(ORACLE_BINS); do $(RUNTEST) oracle/$$(basename $$t) $$t || fail=1; done; exit $$fail
ifneq ($(ORACLE_SRC),)
CHECK_TARGETS += check-oracle
endif

# ---- benchmarks -----------------------------------------------------------------------
LIBSD_BENCH_SRC  := $(wildcard bench/libsd/*.c)
LIBSD_BENCH_BINS := $(patsubst bench/libsd/%.c,$(BUILD)/bench/libsd/%,$(LIBSD_BENCH_SRC))
$(BUILD)/bench/libsd/%: bench/libsd/%.c $(BUILD)/libsd/d4/libsd.a
	@mkdir -p $(@D)
	$(CC) $(LIBSD_CFLAGS) -DSD_DIM=4 -O2 -g $(DEPFLAGS) $< $(BUILD)/libsd/d4/libsd.a -lm -lpthread -o $@
.PHONY: bench-libsd
bench-libsd: $(LIBSD_BENCH_BINS)
	@for b in $(LIBSD_BENCH_BINS); do echo "== $$b"; $$b || exit 1; done
BENCH_TARGETS += bench-libsd

# ---- install --------------------------------------------------------------------------
.PHONY: install-libsd uninstall-libsd
install-libsd: $(LIBSD_A) $(LIBSD_SO)
	install -d $(DESTDIR)$(PREFIX)/lib $(DESTDIR)$(PREFIX)/include/sd $(DESTDIR)$(PREFIX)/lib/pkgconfig \
	  $(DESTDIR)$(PREFIX)/share/man/man3
	install -m 644 $(LIBSD_A) $(DESTDIR)$(PREFIX)/lib/
	install -m 755 $(LIBSD_SO) $(DESTDIR)$(PREFIX)/lib/
	ln -sf libsd.so.$(SD_VERSION) $(DESTDIR)$(PREFIX)/lib/$(LIBSD_SONAME)
	ln -sf $(LIBSD_SONAME) $(DESTDIR)$(PREFIX)/lib/libsd.so
	install -m 644 libsd/include/sd/*.h $(DESTDIR)$(PREFIX)/include/sd/
	install -m 644 docs/man/libsd.3 $(DESTDIR)$(PREFIX)/share/man/man3/
	sed -e 's|@PREFIX@|$(PREFIX)|' -e 's|@VERSION@|$(SD_VERSION)|' libsd/libsd.pc.in \
	  > $(DESTDIR)$(PREFIX)/lib/pkgconfig/libsd.pc
uninstall-libsd:
	rm -f $(DESTDIR)$(PREFIX)/lib/libsd.a $(DESTDIR)$(PREFIX)/lib/libsd.so* \
	  $(DESTDIR)$(PREFIX)/lib/pkgconfig/libsd.pc $(DESTDIR)$(PREFIX)/share/man/man3/libsd.3
	rm -rf $(DESTDIR)$(PREFIX)/include/sd
INSTALL_TARGETS += install-libsd
UNINSTALL_TARGETS += uninstall-libsd
