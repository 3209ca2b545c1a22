/* image_png.c: PNG writing and reading through libpng (8- or 16-bit sRGB, alpha optional), in
 * memory, with sdray's crop placement in text chunks.
 */
#include "image_impl.h"

#include <png.h>

#include <errno.h>
#include <limits.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

/* v in any range -> integer sample 0..maxv; colour through the sRGB curve, alpha linear. */
static unsigned
quantise(double v, unsigned maxv, int is_colour)
{
  double e;
  if (is_colour) {
    e = sdr_srgb_encode(v);
  } else {
    e = v > 0.0 ? (v < 1.0 ? v : 1.0) : 0.0; /* NaN -> 0 */
  }
  return (unsigned)(e * maxv + 0.5);
}

/* ---- PNG ---------------------------------------------------------------------------------- */

/* State of one libpng run. It lives in the caller of the function that calls setjmp, so that
 * nothing libpng's longjmp returns over is an automatic variable of that function (whose value
 * would be indeterminate after the jump, C99 7.13.2.1). */
typedef struct png_job {
  sdr_buffer_t *out; /* writing: the encoded file */
  const sdr_image_t *src;
  const sdr_write_opts_t *opts;
  unsigned char *row;      /* one packed output row */
  const unsigned char *in; /* reading: the file in memory, or */
  int in_fd;               /* its descriptor (-1: in memory), read as libpng asks */
  size_t in_size, in_pos;
  int expect_w, expect_h; /* the size the caller wants (0: any), checked before decoding */
  sdr_image_t *dst;
  unsigned char *raw; /* decoded samples, 8- or 16-bit RGBA */
  png_bytep *rows;
  size_t bps; /* bytes per decoded sample */
  int depth;  /* the file's bit depth */
  png_structp png;
  png_infop info;
  char msg[256];              /* libpng's first error message */
  char display[32];           /* writing a crop: "WxH" of the picture */
  sdr_image_info_t *info_out; /* reading: what the file says of its place (may be NULL) */
} png_job_t;

static void
png_on_error(png_structp png, png_const_charp msg)
{
  png_job_t *j = png_get_error_ptr(png);
  if (j != NULL && j->msg[0] == '\0')
    snprintf(j->msg, sizeof j->msg, "%s", msg != NULL ? msg : "unknown error");
  png_longjmp(png, 1);
}

static void
png_on_warning(png_structp png, png_const_charp msg)
{
  /* warnings (e.g. a benign unknown chunk) do not make a read fail and must not print */
  (void)png;
  (void)msg;
}

static void
png_mem_write(png_structp png, png_bytep data, png_size_t n)
{
  png_job_t *j = png_get_io_ptr(png);
  if (sdr_buffer_write_at(j->out, data, n, j->out->size) != 0)
    png_error(png, "out of memory for the encoded image");
}

static void
png_mem_flush(png_structp png)
{
  (void)png;
}

static void
png_mem_read(png_structp png, png_bytep data, png_size_t n)
{
  png_job_t *j = png_get_io_ptr(png);
  size_t done = 0;
  if (n > j->in_size - j->in_pos)
    png_error(png, "file is truncated");
  if (j->in_fd < 0) {
    memcpy(data, j->in + j->in_pos, n);
  } else {
    while (done < n) {
      ssize_t k = pread(j->in_fd, data + done, n - done, (off_t)(j->in_pos + done));
      if (k < 0 && errno == EINTR)
        continue;
      if (k <= 0)
        png_error(png, "file is truncated or unreadable");
      done += (size_t)k;
    }
  }
  j->in_pos += n;
}

/* Every libpng write call; returns -1 when libpng reported an error (message in j->msg). */
static int
png_write_guarded(png_job_t *j)
{
  const sdr_image_t *img = j->src;
  const int w = img->width, h = img->height, nch = j->opts->png_alpha ? 4 : 3;
  const unsigned maxv = j->opts->png_bit_depth == 16 ? 65535u : 255u;
  int y;

  if (setjmp(png_jmpbuf(j->png)))
    return -1;
  png_set_write_fn(j->png, j, png_mem_write, png_mem_flush);
  png_set_IHDR(j->png, j->info, (png_uint_32)w, (png_uint_32)h, j->opts->png_bit_depth,
               nch == 4 ? PNG_COLOR_TYPE_RGB_ALPHA : PNG_COLOR_TYPE_RGB, PNG_INTERLACE_NONE,
               PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
  png_set_sRGB(j->png, j->info, PNG_sRGB_INTENT_PERCEPTUAL);
  {
    png_text text[3];
    int nt = 0;
    const char *keys[3] = {"Comment", "sdray:display", "sdray:job"};
    const char *vals[3];
    int i;
    vals[0] = j->opts->comment;
    vals[1] = j->opts->full_width > 0 ? j->display : NULL;
    vals[2] = j->opts->job;
    for (i = 0; i < 3; i++) {
      if (vals[i] == NULL)
        continue;
      memset(&text[nt], 0, sizeof text[nt]);
      text[nt].compression = PNG_TEXT_COMPRESSION_NONE;
      text[nt].key = (png_charp)keys[i];
      text[nt].text = (png_charp)vals[i];
      text[nt].text_length = strlen(vals[i]);
      nt++;
    }
    if (nt > 0)
      png_set_text(j->png, j->info, text, nt);
  }
  if (j->opts->full_width > 0)
    png_set_oFFs(j->png, j->info, j->opts->crop_x0, j->opts->crop_y0, PNG_OFFSET_PIXEL);
  png_write_info(j->png, j->info);
  for (y = 0; y < h; y++) {
    const float *src = img->rgba + (size_t)y * (size_t)w * 4;
    unsigned char *dst = j->row;
    int x, c;
    for (x = 0; x < w; x++) {
      for (c = 0; c < nch; c++) {
        unsigned q = quantise(src[4 * x + c], maxv, c < 3);
        /* PNG samples are big-endian whatever the host: store the bytes explicitly rather
         * than rely on png_set_swap */
        if (maxv > 255u)
          *dst++ = (unsigned char)(q >> 8);
        *dst++ = (unsigned char)(q & 0xffu);
      }
    }
    png_write_row(j->png, j->row);
  }
  png_write_end(j->png, j->info);
  return 0;
}

int
sdr_encode_png(const sdr_image_t *img, const sdr_write_opts_t *opts, sdr_buffer_t *out, char *err,
               size_t errlen)
{
  png_job_t j;
  int rc;
  if (opts->png_bit_depth != 8 && opts->png_bit_depth != 16) {
    sdr_set_err(err, errlen, "PNG bit depth must be 8 or 16, not %d", opts->png_bit_depth);
    return -1;
  }
  memset(&j, 0, sizeof j);
  j.out = out;
  j.src = img;
  j.opts = opts;
  snprintf(j.display, sizeof j.display, "%dx%d", opts->full_width, opts->full_height);
  j.row = malloc((size_t)img->width * 4 * 2);
  if (j.row != NULL)
    j.png = png_create_write_struct(PNG_LIBPNG_VER_STRING, &j, png_on_error, png_on_warning);
  if (j.png != NULL)
    j.info = png_create_info_struct(j.png);
  if (j.info == NULL) {
    png_destroy_write_struct(&j.png, NULL);
    free(j.row);
    sdr_set_err(err, errlen, "PNG encoder: out of memory");
    return -1;
  }
  rc = png_write_guarded(&j);
  png_destroy_write_struct(&j.png, &j.info);
  free(j.row);
  if (rc != 0) {
    sdr_buffer_free(out);
    sdr_set_err(err, errlen, "PNG encoding failed: %s", j.msg[0] ? j.msg : "unknown error");
  }
  return rc;
}

int
sdr_png_signature(const unsigned char sig[8])
{
  return png_sig_cmp(sig, 0, 8) == 0;
}

/* What a PNG says of its place in a picture (sdray's crops), into j->info_out. */
static void
png_read_place(png_job_t *j, int w, int h)
{
  sdr_image_info_t *in = j->info_out;
  png_textp text = NULL;
  png_int_32 ox, oy;
  int unit, n, i;
  in->full_width = w, in->full_height = h;
  if (png_get_oFFs(j->png, j->info, &ox, &oy, &unit) && unit == PNG_OFFSET_PIXEL) {
    in->x0 = (int)ox, in->y0 = (int)oy;
    in->has_position = 1;
  }
  n = png_get_text(j->png, j->info, &text, NULL);
  for (i = 0; i < n; i++) {
    if (strcmp(text[i].key, "sdray:job") == 0) {
      snprintf(in->job, sizeof in->job, "%s", text[i].text);
    } else if (strcmp(text[i].key, "sdray:display") == 0) {
      int fw, fh;
      char tail;
      if (sscanf(text[i].text, "%dx%d%c", &fw, &fh, &tail) == 2 && fw > 0 && fh > 0 &&
          fw <= MAX_SIDE && fh <= MAX_SIDE)
        in->full_width = fw, in->full_height = fh;
    }
  }
}

/* Every libpng read call, filling j->dst and j->raw; -1 when libpng reported an error. */
static int
png_read_guarded(png_job_t *j)
{
  png_uint_32 w, h, y;
  int ctype;
  size_t rowbytes;

  if (setjmp(png_jmpbuf(j->png)))
    return -1;
  png_set_read_fn(j->png, j, png_mem_read);
  png_read_info(j->png, j->info);
  w = png_get_image_width(j->png, j->info);
  h = png_get_image_height(j->png, j->info);
  j->depth = png_get_bit_depth(j->png, j->info);
  ctype = png_get_color_type(j->png, j->info);
  if (w < 1 || h < 1 || w > MAX_SIDE || h > MAX_SIDE)
    png_error(j->png, "unsupported image size");
  if (j->expect_w > 0 && (w != (png_uint_32)j->expect_w || h != (png_uint_32)j->expect_h)) {
    snprintf(j->msg, sizeof j->msg, "the image is %ux%u, not %dx%d", (unsigned)w, (unsigned)h,
             j->expect_w, j->expect_h);
    png_error(j->png, j->msg);
  }
  /* normalise every colour type to 8- or 16-bit RGBA */
  png_set_expand(j->png);
  if (ctype == PNG_COLOR_TYPE_GRAY || ctype == PNG_COLOR_TYPE_GRAY_ALPHA)
    png_set_gray_to_rgb(j->png);
  if (!(ctype & PNG_COLOR_MASK_ALPHA) && !png_get_valid(j->png, j->info, PNG_INFO_tRNS))
    png_set_add_alpha(j->png, 0xffff, PNG_FILLER_AFTER);
  png_set_interlace_handling(j->png);
  png_read_update_info(j->png, j->info);
  j->bps = png_get_bit_depth(j->png, j->info) == 16 ? 2 : 1;
  rowbytes = png_get_rowbytes(j->png, j->info);
  if (rowbytes != (size_t)w * 4 * j->bps)
    png_error(j->png, "unexpected row layout");
  if (sdr_image_init(j->dst, (int)w, (int)h, NULL, 0) != 0)
    png_error(j->png, "out of memory");
  j->raw = malloc(rowbytes * h);
  j->rows = malloc(sizeof(png_bytep) * h);
  if (j->raw == NULL || j->rows == NULL)
    png_error(j->png, "out of memory");
  for (y = 0; y < h; y++)
    j->rows[y] = j->raw + (size_t)y * rowbytes;
  png_read_image(j->png, j->rows);
  png_read_end(j->png, j->info);
  if (j->info_out != NULL)
    png_read_place(j, (int)w, (int)h);
  return 0;
}

int
sdr_decode_png(const char *path, const img_src_t *file, const unsigned char *sig, sdr_image_t *img,
               int *bit_depth, sdr_image_info_t *info, char *err, size_t errlen)
{
  png_job_t j;
  int rc;

  img->width = img->height = 0;
  img->rgba = NULL;
  if (file->size < 8 || png_sig_cmp(sig, 0, 8) != 0) {
    sdr_set_err(err, errlen, "%s: not a PNG file", path);
    return -1;
  }
  memset(&j, 0, sizeof j);
  j.in = file->data;
  j.in_fd = file->data != NULL ? -1 : file->fd;
  j.in_size = file->size;
  j.expect_w = file->expect_w;
  j.expect_h = file->expect_h;
  j.dst = img;
  j.info_out = info;
  j.png = png_create_read_struct(PNG_LIBPNG_VER_STRING, &j, png_on_error, png_on_warning);
  if (j.png != NULL)
    j.info = png_create_info_struct(j.png);
  if (j.info == NULL) {
    png_destroy_read_struct(&j.png, NULL, NULL);
    sdr_set_err(err, errlen, "%s: out of memory", path);
    return -1;
  }
  rc = png_read_guarded(&j);
  png_destroy_read_struct(&j.png, &j.info, NULL);
  if (rc == 0) {
    const double maxv = j.bps == 2 ? 65535.0 : 255.0;
    size_t x, n = (size_t)img->width * (size_t)img->height * 4;
    for (x = 0; x < n; x++) {
      unsigned q = j.bps == 2 ? ((unsigned)j.raw[2 * x] << 8) | j.raw[2 * x + 1] : j.raw[x];
      img->rgba[x] = (float)(x % 4 == 3 ? q / maxv : sdr_srgb_decode(q / maxv));
    }
    if (bit_depth != NULL)
      *bit_depth = j.depth;
  } else {
    sdr_image_free(img);
    sdr_set_err(err, errlen, "%s: PNG decoding failed: %s", path,
                j.msg[0] ? j.msg : "unknown error");
  }
  free(j.raw);
  free(j.rows);
  return rc;
}
