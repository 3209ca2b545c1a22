/* merge.c: crops into one picture (see merge.h). */
#include "merge.h"

#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* The first difference between two crops' headers that forbids assembling them, or NULL. */
static const char *
header_mismatch(const sdr_image_info_t *a, const sdr_image_info_t *b)
{
  if (a->format != b->format)
    return "one is EXR, the other PNG";
  if (a->bit_depth != b->bit_depth)
    return "their bit depths differ";
  if (a->full_width != b->full_width || a->full_height != b->full_height)
    return "they are crops of pictures of different sizes (display windows)";
  if (strcmp(a->job, b->job) != 0)
    return "they were rendered differently (scene, size, rays, mode, parameters, frame or "
           "clock: the sdrayJob / sdray:job text)";
  return NULL;
}

int
sdr_merge_files(const char *const *paths, int n, sdr_image_t *out, sdr_image_info_t *info,
                char *err, size_t errlen)
{
  sdr_image_info_t first, in;
  int32_t *owner = NULL; /* per pixel: 1 + the file that covers it, 0 = none yet */
  size_t np = 0, gaps = 0, gap_at = 0, p;
  int i, rc = -1;
  memset(out, 0, sizeof *out);
  memset(&first, 0, sizeof first);
  if (n < 1) {
    snprintf(err, errlen, "no crops to merge");
    return -1;
  }
  for (i = 0; i < n; i++) {
    sdr_image_t img = {0, 0, NULL};
    const char *why;
    int x, y;
    if (sdr_image_read_info(paths[i], &img, &in, err, errlen) != 0)
      goto fail;
    if (in.format == SDR_FORMAT_PNG && !in.has_position) {
      snprintf(err, errlen,
               "%s: a PNG without its position in the picture (no oFFs chunk): not "
               "a crop written by sdray --region",
               paths[i]);
      sdr_image_free(&img);
      goto fail;
    }
    if (i == 0) {
      first = in;
      if (sdr_image_init(out, in.full_width, in.full_height, err, errlen) != 0) {
        sdr_image_free(&img);
        goto fail;
      }
      np = (size_t)in.full_width * (size_t)in.full_height;
      owner = calloc(np, sizeof *owner);
      if (!owner) {
        snprintf(err, errlen, "out of memory for a %dx%d picture", in.full_width, in.full_height);
        sdr_image_free(&img);
        goto fail;
      }
    } else if ((why = header_mismatch(&first, &in)) != NULL) {
      snprintf(err, errlen, "%s and %s do not belong together: %s", paths[0], paths[i], why);
      sdr_image_free(&img);
      goto fail;
    }
    if (in.x0 < 0 || in.y0 < 0 || (int64_t)in.x0 + img.width > in.full_width ||
        (int64_t)in.y0 + img.height > in.full_height) {
      snprintf(err, errlen, "%s: the crop %d,%d,%d,%d reaches outside the %dx%d picture", paths[i],
               in.x0, in.y0, in.x0 + img.width, in.y0 + img.height, in.full_width, in.full_height);
      sdr_image_free(&img);
      goto fail;
    }
    for (y = 0; y < img.height; y++)
      for (x = 0; x < img.width; x++) {
        size_t q = (size_t)(in.y0 + y) * (size_t)in.full_width + (size_t)(in.x0 + x);
        if (owner[q] != 0) {
          snprintf(err, errlen, "%s and %s overlap (at pixel %d,%d of the picture)",
                   paths[owner[q] - 1], paths[i], in.x0 + x, in.y0 + y);
          sdr_image_free(&img);
          goto fail;
        }
        owner[q] = i + 1;
        memcpy(out->rgba + 4 * q, img.rgba + 4 * ((size_t)y * img.width + x), 4 * sizeof(float));
      }
    sdr_image_free(&img);
  }
  for (p = 0; p < np; p++)
    if (owner[p] == 0 && gaps++ == 0)
      gap_at = p;
  if (gaps > 0) {
    snprintf(err, errlen,
             "the crops leave a gap: %lu of the %dx%d picture's pixels are in no "
             "crop, the first at %d,%d",
             (unsigned long)gaps, first.full_width, first.full_height,
             (int)(gap_at % (size_t)first.full_width), (int)(gap_at / (size_t)first.full_width));
    goto fail;
  }
  if (info) {
    *info = first;
    info->x0 = info->y0 = 0;
    info->is_crop = 0;
  }
  rc = 0;
fail:
  free(owner);
  if (rc != 0)
    sdr_image_free(out);
  return rc;
}
