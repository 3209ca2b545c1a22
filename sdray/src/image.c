/* image.c: the float RGBA image, EXR output through OpenEXRCore and PNG through libpng, written
 * with fileio.c's atomic writer.
 *
 * Both encoders produce the whole file in memory first. OpenEXRCore has to: it writes the
 * chunk-offset table last, backwards, at a position just after the header, so a pipe cannot be
 * its target. Doing the same for PNG gives one output path for both formats:
 * stdout and a file receive the same bytes, and a file is written as a temporary that is renamed
 * into place only when complete.
 *
 * This file holds what both formats share: the image, the options and format names, the sRGB
 * curve, the byte buffer, the encoder and reader dispatch. The formats are image_exr.c
 * (OpenEXRCore) and image_png.c (libpng); image_impl.h is what they share with this file.
 */
#include "image_impl.h"

#include <errno.h>
#include <limits.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

/* ---- image -------------------------------------------------------------------------------- */

int
sdr_image_init(sdr_image_t *img, int width, int height, char *err, size_t errlen)
{
  img->width = 0;
  img->height = 0;
  img->rgba = NULL;
  if (width < 1 || height < 1 || width > MAX_SIDE || height > MAX_SIDE ||
      (size_t)width * (size_t)height > MAX_PIXELS) {
    sdr_set_err(err, errlen, "bad image size %dx%d (each side 1..%d, at most %zu pixels)", width,
                height, MAX_SIDE, MAX_PIXELS);
    return -1;
  }
  img->rgba = calloc((size_t)width * (size_t)height * 4, sizeof(float));
  if (img->rgba == NULL) {
    sdr_set_err(err, errlen, "out of memory for a %dx%d image", width, height);
    return -1;
  }
  img->width = width;
  img->height = height;
  return 0;
}

void
sdr_image_free(sdr_image_t *img)
{
  if (img == NULL)
    return;
  free(img->rgba);
  img->rgba = NULL;
  img->width = 0;
  img->height = 0;
}

static int
image_is_valid(const sdr_image_t *img, char *err, size_t errlen)
{
  if (img == NULL || img->rgba == NULL || img->width < 1 || img->height < 1 ||
      img->width > MAX_SIDE || img->height > MAX_SIDE) {
    sdr_set_err(err, errlen, "no image to write");
    return 0;
  }
  return 1;
}

/* ---- options and names ------------------------------------------------------------------ */

void
sdr_write_opts_init(sdr_write_opts_t *o)
{
  memset(o, 0, sizeof *o);
  o->format = SDR_FORMAT_EXR;
  o->png_bit_depth = 8;
  o->png_alpha = 1;
  o->exr_compression = SDR_EXR_ZIP;
  o->comment = NULL;
}

static int
ends_with_ci(const char *s, const char *suffix)
{
  size_t n = strlen(s), m = strlen(suffix), i;
  if (n < m)
    return 0;
  for (i = 0; i < m; i++) {
    char c = s[n - m + i];
    if (c >= 'A' && c <= 'Z')
      c = (char)(c - 'A' + 'a');
    if (c != suffix[i])
      return 0;
  }
  return 1;
}

int
sdr_image_format_from_path(const char *path, sdr_image_format_t *fmt)
{
  /* ".exr" alone (a hidden file with no stem) is still a name with that extension */
  if (ends_with_ci(path, ".exr")) {
    *fmt = SDR_FORMAT_EXR;
    return 0;
  }
  if (ends_with_ci(path, ".png")) {
    *fmt = SDR_FORMAT_PNG;
    return 0;
  }
  return -1;
}

const char *
sdr_image_format_name(sdr_image_format_t fmt)
{
  switch (fmt) {
  case SDR_FORMAT_EXR: return "exr";
  case SDR_FORMAT_PNG: return "png";
  }
  return "?";
}

/* ---- colour ------------------------------------------------------------------------------- */

double
sdr_srgb_encode(double v)
{
  if (!(v > 0.0)) /* also NaN */
    return 0.0;
  if (v >= 1.0)
    return 1.0;
  if (v <= 0.0031308)
    return 12.92 * v;
  return 1.055 * pow(v, 1.0 / 2.4) - 0.055;
}

double
sdr_srgb_decode(double v)
{
  if (!(v > 0.0))
    return 0.0;
  if (v >= 1.0)
    return 1.0;
  if (v <= 0.04045)
    return v / 12.92;
  return pow((v + 0.055) / 1.055, 2.4);
}

/* ---- buffers ------------------------------------------------------------------------------ */

void
sdr_buffer_free(sdr_buffer_t *b)
{
  if (b == NULL)
    return;
  free(b->data);
  b->data = NULL;
  b->size = 0;
  b->cap = 0;
}

static int
buffer_reserve(sdr_buffer_t *b, size_t need)
{
  size_t cap;
  unsigned char *p;
  if (need <= b->cap)
    return 0;
  cap = b->cap ? b->cap : 4096;
  while (cap < need) {
    if (cap > SIZE_MAX / 2)
      return -1;
    cap *= 2;
  }
  p = realloc(b->data, cap);
  if (p == NULL)
    return -1;
  b->data = p;
  b->cap = cap;
  return 0;
}

/* pwrite into the buffer: gaps are zero-filled, size is the furthest byte written. */
int
sdr_buffer_write_at(sdr_buffer_t *b, const void *src, size_t n, size_t offset)
{
  if (offset > SIZE_MAX - n || buffer_reserve(b, offset + n) != 0)
    return -1;
  if (offset > b->size)
    memset(b->data + b->size, 0, offset - b->size);
  memcpy(b->data + offset, src, n);
  if (offset + n > b->size)
    b->size = offset + n;
  return 0;
}

int
sdr_image_encode(const sdr_image_t *img, const sdr_write_opts_t *opts, sdr_buffer_t *out, char *err,
                 size_t errlen)
{
  sdr_write_opts_t defaults;
  if (opts == NULL) {
    sdr_write_opts_init(&defaults);
    opts = &defaults;
  }
  out->data = NULL;
  out->size = out->cap = 0;
  if (!image_is_valid(img, err, errlen))
    return -1;
  switch (opts->format) {
  case SDR_FORMAT_EXR: return sdr_encode_exr(img, opts, out, err, errlen);
  case SDR_FORMAT_PNG: return sdr_encode_png(img, opts, out, err, errlen);
  }
  sdr_set_err(err, errlen, "unknown image format %d", (int)opts->format);
  return -1;
}

int
sdr_image_write_stream(const sdr_image_t *img, const sdr_write_opts_t *opts, FILE *fp,
                       const char *name, char *err, size_t errlen)
{
  sdr_buffer_t buf;
  int rc;
  if (sdr_image_encode(img, opts, &buf, err, errlen) != 0)
    return -1;
  rc = sdr_stream_write(fp, name, buf.data, buf.size, err, errlen);
  sdr_buffer_free(&buf);
  return rc;
}

int
sdr_image_write(const sdr_image_t *img, const sdr_write_opts_t *opts, const char *path, char *err,
                size_t errlen)
{
  sdr_buffer_t buf;
  int rc;
  if (sdr_image_encode(img, opts, &buf, err, errlen) != 0)
    return -1;
  rc = sdr_file_write_atomic(path, buf.data, buf.size, err, errlen);
  sdr_buffer_free(&buf);
  return rc;
}

/* ---- reading ------------------------------------------------------------------------------ */

/* stdin is read whole (it cannot be read at offsets), up to what the largest image can need */
#define MAX_STDIN_BYTES ((size_t)MAX_PIXELS * 16 + ((size_t)64 << 20))

/* Read path and decode it as want (-1: whichever its first bytes say); expect_w x expect_h is
 * the size required (0: any), checked from the header before the pixels are allocated; info may be NULL. */
static int
read_image(const char *path, int want, int expect_w, int expect_h, sdr_image_t *img, int *bit_depth,
           sdr_image_info_t *info, char *err, size_t errlen)
{
  static const unsigned char exr_magic[4] = {0x76, 0x2f, 0x31, 0x01};
  unsigned char *mem = NULL, sig[8] = {0};
  img_src_t file;
  int rc, is_exr, is_png;
  img->width = img->height = 0;
  img->rgba = NULL;
  memset(&file, 0, sizeof file);
  file.fd = -1;
  file.expect_w = expect_w;
  file.expect_h = expect_h;
  if (strcmp(path, "-") == 0) {
    if (sdr_file_read_fd(STDIN_FILENO, "<stdin>", MAX_STDIN_BYTES, &mem, &file.size, err, errlen) !=
        0)
      return -1;
    file.data = mem;
    memcpy(sig, mem, file.size < 8 ? file.size : 8);
  } else {
    long long size;
    if (sdr_file_open_input(path, 0, &file.fd, &size, err, errlen) != 0)
      return -1;
    file.size = (size_t)size;
    if (size >= 8 && pread(file.fd, sig, 8, 0) != 8) {
      sdr_set_err(err, errlen, "%s: cannot read: %s", path, strerror(errno));
      close(file.fd);
      return -1;
    }
  }
  is_exr = file.size >= 4 && memcmp(sig, exr_magic, 4) == 0;
  is_png = file.size >= 8 && sdr_png_signature(sig);
  if (info != NULL) {
    memset(info, 0, sizeof *info);
    info->format = is_exr ? SDR_FORMAT_EXR : SDR_FORMAT_PNG;
    info->bit_depth = 16;
  }
  if (want == SDR_FORMAT_EXR || (want < 0 && is_exr)) {
    rc = sdr_decode_exr(path, &file, img, info, err, errlen);
  } else if (want == SDR_FORMAT_PNG || (want < 0 && is_png)) {
    rc = sdr_decode_png(path, &file, sig, img, info != NULL ? &info->bit_depth : bit_depth, info,
                        err, errlen);
  } else {
    sdr_set_err(err, errlen, "%s: neither an EXR nor a PNG file", path);
    rc = -1;
  }
  if (file.fd >= 0)
    close(file.fd);
  free(mem);
  return rc;
}

int
sdr_image_read_exr(const char *path, sdr_image_t *img, char *err, size_t errlen)
{
  return read_image(path, SDR_FORMAT_EXR, 0, 0, img, NULL, NULL, err, errlen);
}

int
sdr_image_read_png(const char *path, sdr_image_t *img, int *bit_depth, char *err, size_t errlen)
{
  return read_image(path, SDR_FORMAT_PNG, 0, 0, img, bit_depth, NULL, err, errlen);
}

int
sdr_image_read(const char *path, sdr_image_t *img, char *err, size_t errlen)
{
  return read_image(path, -1, 0, 0, img, NULL, NULL, err, errlen);
}

int
sdr_image_read_sized(const char *path, int width, int height, sdr_image_t *img, char *err,
                     size_t errlen)
{
  if (width < 1 || height < 1) {
    img->width = img->height = 0;
    img->rgba = NULL;
    sdr_set_err(err, errlen, "%s: bad expected size %dx%d", path, width, height);
    return -1;
  }
  return read_image(path, -1, width, height, img, NULL, NULL, err, errlen);
}

void
sdr_image_errors(const sdr_image_t *img, const sdr_image_t *ref, int ox, int oy, double out[4])
{
  double csum = 0.0, cmax = 0.0, asum = 0.0, amax = 0.0;
  size_t n = (size_t)img->width * (size_t)img->height;
  int x, y;
  for (y = 0; y < img->height; y++)
    for (x = 0; x < img->width; x++) {
      const float *p = img->rgba + 4 * ((size_t)y * img->width + x);
      const float *q = ref->rgba + 4 * ((size_t)(y + oy) * ref->width + (x + ox));
      double c = fabs((p[0] + p[1] + p[2]) / 3.0 - (q[0] + q[1] + q[2]) / 3.0);
      double a = fabs((double)p[3] - q[3]);
      csum += c;
      asum += a;
      if (c > cmax)
        cmax = c;
      if (a > amax)
        amax = a;
    }
  out[0] = n ? csum / n : 0.0, out[1] = cmax, out[2] = n ? asum / n : 0.0, out[3] = amax;
}

int
sdr_image_read_info(const char *path, sdr_image_t *img, sdr_image_info_t *info, char *err,
                    size_t errlen)
{
  if (read_image(path, -1, 0, 0, img, NULL, info, err, errlen) != 0)
    return -1;
  info->is_crop = info->x0 != 0 || info->y0 != 0 || info->full_width != img->width ||
                  info->full_height != img->height;
  return 0;
}
