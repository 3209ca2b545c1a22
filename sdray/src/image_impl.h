/* image_impl.h: what image.c shares with the format files image_exr.c and image_png.c
 * (internal: the public interface is image.h).
 */
#ifndef SDR_IMAGE_IMPL_H
#define SDR_IMAGE_IMPL_H

#include <stddef.h>

#include "image.h"

/* The largest side we accept; keeps every byte count below 2^31 (EXR line strides are int32). */
#define MAX_SIDE 65536
#define MAX_PIXELS ((size_t)1 << 28)

/* Where a reader's bytes come from: a file in memory (stdin, read whole) or an open regular
 * file, read only where a decoder asks, so that nothing proportional to the file's size is
 * allocated: memory follows the image size in the header, which is checked first. */
typedef struct img_src {
  const unsigned char *data; /* in memory, or NULL */
  int fd;                    /* else the descriptor */
  size_t size;
  int expect_w, expect_h; /* the size the caller wants (0: any) */
} img_src_t;

/* pwrite into the buffer: gaps are zero-filled, size is the furthest byte written. Returns 0, or
 * -1 when out of memory (image.c). */
int sdr_buffer_write_at(sdr_buffer_t *b, const void *src, size_t n, size_t offset);

/* The encoders: the whole file of a valid image into *out (emptied first by the caller); 0, or
 * -1 with a message. */
int sdr_encode_exr(const sdr_image_t *img, const sdr_write_opts_t *opts, sdr_buffer_t *out,
                   char *err, size_t errlen);
int sdr_encode_png(const sdr_image_t *img, const sdr_write_opts_t *opts, sdr_buffer_t *out,
                   char *err, size_t errlen);

/* The decoders: file's bytes (its first 8 in sig for PNG) into *img, with the bit depth (PNG)
 * and what the file says of its place (info, may be NULL); 0, or -1 with a message. */
int sdr_decode_exr(const char *path, const img_src_t *file, sdr_image_t *img,
                   sdr_image_info_t *info, char *err, size_t errlen);
int sdr_decode_png(const char *path, const img_src_t *file, const unsigned char *sig,
                   sdr_image_t *img, int *bit_depth, sdr_image_info_t *info, char *err,
                   size_t errlen);

/* 1 when sig (8 bytes) is the PNG signature (image_png.c, so that image.c needs no libpng). */
int sdr_png_signature(const unsigned char sig[8]);

#endif
