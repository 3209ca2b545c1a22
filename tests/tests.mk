# tests/tests.mk: tests that span components (install + embedding, header documentation).
.PHONY: check-install check-docs
check-install: $(LIBSD_A) $(LIBSD_SO) | $(BUILD)/.deps-docs
	@$(RUNTEST) install/test_install sh tests/install/test_install.sh
CHECK_TARGETS += check-install

# libsd's ABI: the exported symbols (nm) are the headers' SD_API ones, a program built with
# another SD_DIM does not link, the version check.
.PHONY: check-abi
check-abi: $(LIBSD_A) $(LIBSD_SO)
	@TMPDIR=$(BUILD)/tmp $(RUNTEST) install/test_abi sh tests/install/test_abi.sh $(LIBSD_SO) $(LIBSD_A)
CHECK_TARGETS += check-abi

# Every function declared in an installed header carries a doc comment and SD_API, and every link
# and path the documents and comments cite resolves inside the repository.
check-docs:
	@$(RUNTEST) docs/headers-and-links sh tools/check-docs.sh
CHECK_TARGETS += check-docs

# Every shell block of the README and of docs/*.md runs as written, in order, in a fresh copy of
# the repository after the README's two commands (tools/run-doc-commands.sh; small image sizes).
DOC_FILES := README.md $(sort $(wildcard docs/*.md))
.PHONY: check-doc-commands
check-doc-commands: all $(SDI_TDIR)/gen_tree | $(BUILD)/.deps-vtk
	@BUILD=$(BUILD) $(RUNTEST) docs/commands sh tools/run-doc-commands.sh $(BUILD)/doc-commands \
	  $(DOC_FILES)
CHECK_TARGETS += check-doc-commands

# The man pages document every long option the tools' --help lists.
.PHONY: check-man
check-man: $(if $(wildcard sdray/src/main.c),$(SDRAY)) $(if $(SDINSPECT),$(SDINSPECT))
	@$(RUNTEST) docs/man-sdray sh tools/check-man.sh $(SDRAY) docs/man/sdray.1
	@if [ -n "$(SDINSPECT)" ] && [ -x "$(SDINSPECT)" ]; then \
	  $(RUNTEST) docs/man-sdinspect sh tools/check-man.sh $(SDINSPECT) docs/man/sdinspect.1; fi
CHECK_TARGETS += check-man
