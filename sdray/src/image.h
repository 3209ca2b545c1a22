/* image.h: sdray's float RGBA image and its EXR / PNG writers and readers.
 *
 * Pixels are linear, premultiplied-free RGBA floats, row-major from the top row, 4 floats per
 * pixel. Writers never leave a partial file: they write to a temporary file beside the target
 * and rename it on success (or write a memory buffer to a FILE* in one go).
 */
#ifndef SDR_IMAGE_H
#define SDR_IMAGE_H

#include <stdio.h>
#include <stddef.h>

typedef struct sdr_image {
  int width, height;
  float *rgba; /* width*height*4 floats, owned */
} sdr_image_t;

/* Allocate a zeroed width x height image. Returns 0, or -1 (out of memory / bad size, message in
 * err). The caller frees it with sdr_image_free. */
int sdr_image_init(sdr_image_t *img, int width, int height, char *err, size_t errlen);

/* Free the pixels; safe on a zeroed or freed image. */
void sdr_image_free(sdr_image_t *img);

#endif
