/* image.h: sdray's float RGBA image and its EXR / PNG writers and readers.
 *
 * Pixels are linear, premultiplied-free RGBA floats, row-major from the top row, 4 floats per
 * pixel. Writers never leave a partial file: they write to a temporary file beside the target
 * and rename it on success (or write a memory buffer to a FILE* in one go).
 *
 * Colour encoding of the files: EXR stores the linear values as half floats (RGBA, scanline,
 * ZIP by default); PNG stores sRGB-encoded 8- or 16-bit samples (colour clamped to [0,1] and
 * passed through the sRGB transfer curve, alpha stored linearly) with an sRGB chunk, so image
 * viewers show the render as intended. The readers undo exactly that, so reading back a file
 * gives the linear values up to quantisation.
 *
 * Errors: every function that can fail returns 0 on success and -1 on failure with a message
 * ("what: why", no "error:" prefix, no newline) in the caller's buffer err[errlen] (truncated to
 * fit; err may be NULL when errlen is 0). Nothing here prints or exits.
 */
#ifndef SDR_IMAGE_H
#define SDR_IMAGE_H

#include <stdio.h>
#include <stddef.h>

#include "fileio.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef struct sdr_image {
  int width, height;
  float *rgba; /* width*height*4 floats, owned */
} sdr_image_t;

/* Allocate a zeroed width x height image. Returns 0, or -1 (out of memory / bad size, message in
 * err). The caller frees it with sdr_image_free. */
int sdr_image_init(sdr_image_t *img, int width, int height, char *err, size_t errlen);

/* Free the pixels; safe on a zeroed or freed image. */
void sdr_image_free(sdr_image_t *img);

/* ---- file formats and write options --------------------------------------------------- */

typedef enum sdr_image_format {
  SDR_FORMAT_EXR = 0, /* half-float RGBA OpenEXR, linear */
  SDR_FORMAT_PNG = 1  /* 8- or 16-bit RGBA PNG, sRGB-encoded */
} sdr_image_format_t;

/* The EXR compressions OpenEXRCore 3.1 can write losslessly (DWAA/DWAB are not implemented
 * there, B44 is lossy); the values are sdray's own, not OpenEXR's. */
typedef enum sdr_exr_compression {
  SDR_EXR_NONE = 0,
  SDR_EXR_RLE = 1,
  SDR_EXR_ZIPS = 2,
  SDR_EXR_ZIP = 3, /* default: zlib over 16 lines */
  SDR_EXR_PIZ = 4
} sdr_exr_compression_t;

/* How to encode an image. Fill with sdr_write_opts_init, then change fields. */
typedef struct sdr_write_opts {
  sdr_image_format_t format;             /* default SDR_FORMAT_EXR */
  int png_bit_depth;                     /* 8 (default) or 16 */
  int png_alpha;                         /* 1 (default): RGBA PNG; 0: RGB, alpha dropped */
  sdr_exr_compression_t exr_compression; /* default SDR_EXR_ZIP */
  const char *comment; /* optional text stored in the file (EXR "comments" attribute, PNG tEXt
                        * "Comment"); NULL = none (default). Not owned; must outlive the call. */
  /* A crop (full_width > 0): the image is the part crop_x0 <= x < crop_x0 + width,
   * crop_y0 <= y < crop_y0 + height of a full_width x full_height picture. EXR stores the
   * picture as its display window and the crop as its data window, as compositors expect; PNG
   * stores the crop's pixels, its position in an oFFs chunk (pixels) and the picture's size in a
   * tEXt "sdray:display" ("WxH"). Default 0: the image is the whole picture. */
  int crop_x0, crop_y0, full_width, full_height;
  /* optional identity of what was rendered, but for the crop (scene, size, mode, frame...):
   * EXR attribute "sdrayJob", PNG tEXt "sdray:job"; sdray-merge assembles only crops whose
   * identities are equal. NULL = none (default). Not owned. */
  const char *job;
} sdr_write_opts_t;

/* Set every field of *o to its default (above). O(1). */
void sdr_write_opts_init(sdr_write_opts_t *o);

/* The format a file name asks for by its extension (case-insensitive ".exr" or ".png").
 * Returns 0 and sets *fmt, or -1 for any other name (nothing written to *fmt). O(strlen). */
int sdr_image_format_from_path(const char *path, sdr_image_format_t *fmt);

/* Name of a format ("exr", "png") and of an EXR compression ("none", "rle", "zips", "zip",
 * "piz"); static strings, never NULL ("?" for an out-of-range value). */
const char *sdr_image_format_name(sdr_image_format_t fmt);
const char *sdr_exr_compression_name(sdr_exr_compression_t c);

/* Parse an EXR compression name as printed by sdr_exr_compression_name. Returns 0 or -1. */
int sdr_exr_compression_parse(const char *name, sdr_exr_compression_t *out);

/* ---- encoding to memory ----------------------------------------------------------------- */

/* A growable byte buffer; zero-initialise it ({0}) before first use. */
typedef struct sdr_buffer {
  unsigned char *data; /* owned, size bytes valid */
  size_t size, cap;
} sdr_buffer_t;

/* Free the buffer's memory and zero it; safe on a zeroed buffer. */
void sdr_buffer_free(sdr_buffer_t *b);

/* Encode img as a complete file image in memory according to *opts (NULL = defaults).
 * On success *out (zeroed or previously freed by the caller) holds the bytes; the caller
 * frees it with sdr_buffer_free. On failure *out is left empty. Cost: O(pixels) time and
 * about 8 bytes per pixel (EXR) or 4-8 (PNG) of extra memory. */
int sdr_image_encode(const sdr_image_t *img, const sdr_write_opts_t *opts, sdr_buffer_t *out,
                     char *err, size_t errlen);

/* ---- writing ---------------------------------------------------------------------------- */

/* Encode img and write it to path, or to stdout when path is "-". A file is written as a
 * temporary file in the target's directory that is renamed over the target only when every
 * byte was written, flushed and closed, so a failure never leaves a partial (or a clobbered)
 * output file. Errors name the path and the reason (strerror; "broken pipe" for EPIPE: the
 * caller should ignore SIGPIPE so that a closed pipe is reported instead of killing it). */
int sdr_image_write(const sdr_image_t *img, const sdr_write_opts_t *opts, const char *path,
                    char *err, size_t errlen);

/* Encode img and write it to an open stream fp (not closed; flushed). name is used in error
 * messages only ("<stdout>" if NULL). The bytes are exactly those sdr_image_write puts in a
 * file. */
int sdr_image_write_stream(const sdr_image_t *img, const sdr_write_opts_t *opts, FILE *fp,
                           const char *name, char *err, size_t errlen);

/* ---- reading ---------------------------------------------------------------------------- */

/* Read a scanline EXR with R, G, B and optionally A channels (half or float; A defaults
 * to 1; other channels are ignored) into *img, which the function initialises (the caller
 * frees it with sdr_image_free). path "-" reads stdin. The data window's size is the image
 * size. Tiled, deep, multi-part and sub-sampled files are refused. O(pixels). */
int sdr_image_read_exr(const char *path, sdr_image_t *img, char *err, size_t errlen);

/* Read a PNG of any colour type and bit depth into *img (initialised here; caller frees),
 * converting sRGB-encoded colour to linear with the inverse of the writer's curve (alpha stays
 * linear; missing alpha becomes 1). *bit_depth (may be NULL) receives the file's bit depth.
 * path "-" reads stdin. O(pixels). */
int sdr_image_read_png(const char *path, sdr_image_t *img, int *bit_depth, char *err,
                       size_t errlen);

/* Read an EXR or a PNG, recognised by its first bytes (not its name). As the readers above.
 * Every reader checks the file with fstat first (a regular file; a FIFO or device is refused
 * without blocking) and reads it where the decoder asks, so memory follows the image size its
 * header states, not the file's size; stdin is read whole, bounded by the largest image. */
int sdr_image_read(const char *path, sdr_image_t *img, char *err, size_t errlen);

/* sdr_image_read of an image that must be width x height: another size in the header is refused
 * before any pixel is allocated or decoded ("the image is WxH, not WxH"). For references. */
int sdr_image_read_sized(const char *path, int width, int height, sdr_image_t *img, char *err,
                         size_t errlen);

/* What a file says about itself beyond its pixels. */
typedef struct sdr_image_info {
  sdr_image_format_t format;
  int bit_depth;               /* PNG: 8 or 16; EXR: 16 (half) or 32 (float: some channel) */
  int full_width, full_height; /* the whole picture: the EXR display window; for PNG the
                                * "sdray:display" text (the image's size without it) */
  int x0, y0;                  /* the image's top-left pixel in the picture (the EXR data
                                * window against the display window; PNG oFFs in pixels) */
  int is_crop;                 /* the image is not the whole picture */
  int has_position;            /* EXR always; PNG only with an oFFs chunk in pixels */
  char job[512];               /* "sdrayJob" / "sdray:job", "" when absent (truncated) */
} sdr_image_info_t;

/* sdr_image_read, and what the file says of its place in a picture (*info, fully written). A
 * data window outside the display window is accepted (EXR allows it); the caller judges.
 * O(pixels). */
int sdr_image_read_info(const char *path, sdr_image_t *img, sdr_image_info_t *info, char *err,
                        size_t errlen);

/* The per-pixel error of img against the pixels of ref from (ox, oy) on (img must fit inside
 * ref there: the caller checks): out[0], out[1] the mean and largest absolute difference of the
 * pixels' mean RGB, out[2], out[3] those of alpha. O(pixels of img). */
void sdr_image_errors(const sdr_image_t *img, const sdr_image_t *ref, int ox, int oy,
                      double out[4]);

/* ---- colour ----------------------------------------------------------------------------- */

/* The sRGB transfer curve (IEC 61966-2-1) on [0,1]; inputs outside are clamped, NaN gives 0.
 * O(1). */
double sdr_srgb_encode(double linear);
double sdr_srgb_decode(double encoded);

#ifdef __cplusplus
}
#endif

#endif
