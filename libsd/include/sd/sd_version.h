/* sd_version.h: the version of the libsd headers, and a run-time check against the library.
 *
 * The one version number of the project (libsd, sdray, sdinspect, libsd.pc and the soname
 * libsd.so.MAJOR): version.mk reads it from here. A program checks at start-up that the library
 * it runs with serves the headers it was compiled with:
 *
 *   if (!SD_VERSION_CHECK())
 *     fprintf(stderr, "libsd %s cannot serve a program built for %s\n", sd_version(),
 *             SD_VERSION_TEXT);
 */
#ifndef SD_VERSION_H
#define SD_VERSION_H

#include "sd_api.h"

#ifdef __cplusplus
extern "C" {
#endif

#define SD_VERSION_MAJOR 0
#define SD_VERSION_MINOR 1
#define SD_VERSION_PATCH 0

#define SD__STR2(x) #x
#define SD__STR(x) SD__STR2(x)
/** The headers' version as a string literal, "MAJOR.MINOR.PATCH". */
#define SD_VERSION_TEXT                                                                            \
  SD__STR(SD_VERSION_MAJOR) "." SD__STR(SD_VERSION_MINOR) "." SD__STR(SD_VERSION_PATCH)
/** One increasing number, MAJOR * 10000 + MINOR * 100 + PATCH, for #if comparisons. */
#define SD_VERSION_NUMBER (SD_VERSION_MAJOR * 10000 + SD_VERSION_MINOR * 100 + SD_VERSION_PATCH)

/** The library's version, "MAJOR.MINOR.PATCH" (of the library linked at run time, which may
 *  differ from SD_VERSION_TEXT). A constant string; never NULL. */
SD_API const char *sd_version(void);

/** 1 if the library linked at run time can serve a program compiled against headers of version
 *  major.minor.patch, else 0. A library serves headers of its own major version and of a minor
 *  version not above its own; while the major version is 0 the minor versions must be equal
 *  (before 1.0 a minor version may change the ABI). Patch versions never matter. O(1). */
SD_API int sd_version_check(int major, int minor, int patch);

/** sd_version_check with the version of the headers being compiled. */
#define SD_VERSION_CHECK() sd_version_check(SD_VERSION_MAJOR, SD_VERSION_MINOR, SD_VERSION_PATCH)

#ifdef __cplusplus
}
#endif
#endif
