# tests/tests.mk: tests that span components (install + embedding, header documentation).
.PHONY: check-install check-docs
check-install: $(LIBSD_A) $(LIBSD_SO)
	@$(RUNTEST) install/test_install sh tests/install/test_install.sh
CHECK_TARGETS += check-install

# Every function declared in an installed header carries a doc comment (issue 8).
check-docs:
	@$(RUNTEST) docs/undocumented-symbols sh tools/check-docs.sh libsd/include/sd/*.h
CHECK_TARGETS += check-docs
