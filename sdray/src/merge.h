/* merge.h: assembling crops (sdray --region, sdray-mpi's tiles) into the whole picture: the
 * library part of sdray-merge.
 */
#ifndef SDR_MERGE_H
#define SDR_MERGE_H

#include <stddef.h>

#include "image.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Read the n files paths[0..n-1] (EXR or PNG crops, sdr_image_read_info) and paste them into
 * *out (initialised here, the whole picture; the caller frees it). *info (may be NULL) gets the
 * first file's header with the position of the whole picture (x0 = y0 = 0, is_crop 0). Refused,
 * with a message naming the files, and nothing left in *out: files of different formats, bit
 * depths, picture sizes (display windows) or identities (the "sdrayJob" / "sdray:job" text), a
 * PNG without its position (no oFFs chunk), a crop reaching outside the picture, two crops that
 * overlap, and pixels no crop covers (a gap). Returns 0 or -1. O(files' size + picture). */
int sdr_merge_files(const char *const *paths, int n, sdr_image_t *out, sdr_image_info_t *info,
                    char *err, size_t errlen);

#ifdef __cplusplus
}
#endif

#endif
