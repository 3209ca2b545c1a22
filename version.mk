# The one version number of the project: libsd, sdray, sdinspect and --version share it.
SD_VERSION_MAJOR := 0
SD_VERSION_MINOR := 1
SD_VERSION_PATCH := 0
SD_VERSION := $(SD_VERSION_MAJOR).$(SD_VERSION_MINOR).$(SD_VERSION_PATCH)
