# The one version number of the project: libsd, sdray, sdinspect and --version share it. It is
# written once, in libsd's installed header sd_version.h (SD_VERSION_MAJOR/MINOR/PATCH).
sd_version_part = $(shell sed -n 's/^\#define SD_VERSION_$(1) \([0-9][0-9]*\)$$/\1/p' libsd/include/sd/sd_version.h)
SD_VERSION_MAJOR := $(call sd_version_part,MAJOR)
SD_VERSION_MINOR := $(call sd_version_part,MINOR)
SD_VERSION_PATCH := $(call sd_version_part,PATCH)
SD_VERSION := $(SD_VERSION_MAJOR).$(SD_VERSION_MINOR).$(SD_VERSION_PATCH)
