/* image.c: the float RGBA image, EXR output through OpenEXRCore and PNG through libpng, written
 * with fileio.c's atomic writer.
 *
 * Both encoders produce the whole file in memory first. OpenEXRCore has to: it writes the
 * chunk-offset table last, backwards, at a position just after the header, so a pipe cannot be
 * its target. Doing the same for PNG gives one output path for both formats:
 * stdout and a file receive the same bytes, and a file is written as a temporary that is renamed
 * into place only when complete.
 */
#include "image.h"

#include <OpenEXR/openexr.h> /* as a system header: its anonymous unions are not C99 */
#include <png.h>

#include <errno.h>
#include <limits.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

/* The largest side we accept; keeps every byte count below 2^31 (EXR line strides are int32). */
#define MAX_SIDE 65536
#define MAX_PIXELS ((size_t)1 << 28)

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

/* ORDER sdr_exr_compression_t */
static const char *const exr_compression_names[] = {"none", "rle", "zips", "zip", "piz"};
static const exr_compression_t exr_compression_codes[] = {
  EXR_COMPRESSION_NONE, EXR_COMPRESSION_RLE, EXR_COMPRESSION_ZIPS, EXR_COMPRESSION_ZIP,
  EXR_COMPRESSION_PIZ};
#define N_EXR_COMPRESSIONS (sizeof exr_compression_names / sizeof exr_compression_names[0])

const char *
sdr_exr_compression_name(sdr_exr_compression_t c)
{
  if ((unsigned)c >= N_EXR_COMPRESSIONS)
    return "?";
  return exr_compression_names[c];
}

int
sdr_exr_compression_parse(const char *name, sdr_exr_compression_t *out)
{
  int i = sdr_name_lookup(exr_compression_names, N_EXR_COMPRESSIONS, name);
  if (i < 0)
    return -1;
  *out = (sdr_exr_compression_t)i;
  return 0;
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
static int
buffer_write_at(sdr_buffer_t *b, const void *src, size_t n, size_t offset)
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

/* ---- EXR ---------------------------------------------------------------------------------- */

/* Per-context I/O state, reached from the library callbacks through user_data. */
typedef struct exr_io {
  sdr_buffer_t *out;          /* writing */
  const unsigned char *in;    /* reading: the file in memory, or */
  int in_fd;                  /* its descriptor (-1: in memory), read where the library asks */
  size_t in_size;
  int out_of_memory;
  char msg[256];              /* the library's first error message */
} exr_io_t;

static void
exr_on_error(exr_const_context_t ctxt, exr_result_t code, const char *msg)
{
  void *ud = NULL;
  (void)code;
  if (exr_get_user_data(ctxt, &ud) == EXR_ERR_SUCCESS && ud != NULL) {
    exr_io_t *io = ud;
    if (io->msg[0] == '\0')
      snprintf(io->msg, sizeof io->msg, "%s", msg != NULL ? msg : "unknown error");
  }
}

static int64_t
exr_mem_write(exr_const_context_t ctxt, void *ud, const void *buffer, uint64_t sz, uint64_t offset,
              exr_stream_error_func_ptr_t error_cb)
{
  exr_io_t *io = ud;
  if (sz > SIZE_MAX || offset > SIZE_MAX ||
      buffer_write_at(io->out, buffer, (size_t)sz, (size_t)offset) != 0) {
    io->out_of_memory = 1;
    error_cb(ctxt, EXR_ERR_OUT_OF_MEMORY, "out of memory for the encoded image");
    return -1;
  }
  return (int64_t)sz;
}

static int64_t
exr_mem_read(exr_const_context_t ctxt, void *ud, void *buffer, uint64_t sz, uint64_t offset,
             exr_stream_error_func_ptr_t error_cb)
{
  exr_io_t *io = ud;
  size_t n, done = 0;
  (void)ctxt;
  (void)error_cb;
  if (offset >= io->in_size)
    return 0;
  n = io->in_size - (size_t)offset;
  if (sz < n)
    n = (size_t)sz;
  if (io->in_fd < 0) {
    memcpy(buffer, io->in + offset, n);
    return (int64_t)n;
  }
  while (done < n) {
    ssize_t k = pread(io->in_fd, (unsigned char *)buffer + done, n - done,
                      (off_t)(offset + done));
    if (k < 0 && errno == EINTR)
      continue;
    if (k <= 0)
      return done > 0 ? (int64_t)done : -1;
    done += (size_t)k;
  }
  return (int64_t)done;
}

static int64_t
exr_mem_size(exr_const_context_t ctxt, void *ud)
{
  (void)ctxt;
  return (int64_t)((exr_io_t *)ud)->in_size;
}

static int
exr_fail(exr_result_t rc, const exr_io_t *io, const char *what, char *err, size_t errlen)
{
  if (io->out_of_memory)
    sdr_set_err(err, errlen, "%s: out of memory", what);
  else
    sdr_set_err(err, errlen, "%s: %s", what,
            io->msg[0] ? io->msg : exr_get_default_error_message(rc));
  return -1;
}

/* Which RGBA component an EXR channel name is, or -1. */
static int
exr_component(const char *name)
{
  if (name == NULL || name[0] == '\0' || name[1] != '\0')
    return -1;
  switch (name[0]) {
  case 'R': return 0;
  case 'G': return 1;
  case 'B': return 2;
  case 'A': return 3;
  }
  return -1;
}

static int
encode_exr(const sdr_image_t *img, const sdr_write_opts_t *opts, sdr_buffer_t *out, char *err,
           size_t errlen)
{
  static const char *const chan[4] = {"R", "G", "B", "A"};
  exr_context_initializer_t init = EXR_DEFAULT_CONTEXT_INITIALIZER;
  exr_context_t ctx = NULL;
  exr_encode_pipeline_t enc = EXR_ENCODE_PIPELINE_INITIALIZER;
  exr_io_t io;
  exr_result_t rc;
  int part = 0, lpc = 0, y, c, have_enc = 0;
  const int w = img->width, h = img->height;
  const int x0 = opts->full_width > 0 ? opts->crop_x0 : 0;
  const int y0 = opts->full_width > 0 ? opts->crop_y0 : 0;

  if ((unsigned)opts->exr_compression >= N_EXR_COMPRESSIONS) {
    sdr_set_err(err, errlen, "unknown EXR compression %d", (int)opts->exr_compression);
    return -1;
  }
  memset(&io, 0, sizeof io);
  io.out = out;
  init.user_data = &io;
  init.write_fn = exr_mem_write;
  init.error_handler_fn = exr_on_error;

  /* with a write_fn, the name only appears in the library's messages */
  rc = exr_start_write(&ctx, "image.exr", EXR_WRITE_FILE_DIRECTLY, &init);
  if (rc != EXR_ERR_SUCCESS)
    return exr_fail(rc, &io, "EXR encoder", err, errlen);
  rc = exr_add_part(ctx, NULL, EXR_STORAGE_SCANLINE, &part);
  if (rc == EXR_ERR_SUCCESS)
    rc = exr_initialize_required_attr_simple(
      ctx, part, w, h, exr_compression_codes[opts->exr_compression]);
  for (c = 0; c < 4 && rc == EXR_ERR_SUCCESS; c++)
    rc = exr_add_channel(ctx, part, chan[c], EXR_PIXEL_HALF, EXR_PERCEPTUALLY_LINEAR, 1, 1);
  if (rc == EXR_ERR_SUCCESS && opts->full_width > 0) {
    exr_attr_box2i_t disp, data;
    disp.min.x = 0, disp.min.y = 0;
    disp.max.x = opts->full_width - 1, disp.max.y = opts->full_height - 1;
    data.min.x = x0, data.min.y = y0;
    data.max.x = x0 + w - 1, data.max.y = y0 + h - 1;
    rc = (exr_result_t)exr_set_display_window(ctx, part, &disp);
    if (rc == EXR_ERR_SUCCESS)
      rc = (exr_result_t)exr_set_data_window(ctx, part, &data);
  }
  if (rc == EXR_ERR_SUCCESS && opts->comment != NULL)
    rc = exr_attr_set_string(ctx, part, "comments", opts->comment);
  if (rc == EXR_ERR_SUCCESS && opts->job != NULL)
    rc = exr_attr_set_string(ctx, part, "sdrayJob", opts->job);
  if (rc == EXR_ERR_SUCCESS)
    rc = exr_write_header(ctx);
  if (rc == EXR_ERR_SUCCESS)
    rc = exr_get_scanlines_per_chunk(ctx, part, &lpc);
  if (rc == EXR_ERR_SUCCESS && lpc < 1)
    rc = EXR_ERR_INVALID_ARGUMENT;

  /* chunks are numbered in data window coordinates */
  for (y = y0; y < y0 + h && rc == EXR_ERR_SUCCESS; y += lpc) {
    exr_chunk_info_t ci;
    rc = exr_write_scanline_chunk_info(ctx, part, y, &ci);
    if (rc != EXR_ERR_SUCCESS)
      break;
    rc = have_enc ? exr_encoding_update(ctx, part, &ci, &enc)
                  : exr_encoding_initialize(ctx, part, &ci, &enc);
    if (rc != EXR_ERR_SUCCESS)
      break;
    /* the pipeline lists channels in file order (A, B, G, R): match them by name */
    for (c = 0; c < enc.channel_count; c++) {
      exr_coding_channel_info_t *ch = &enc.channels[c];
      int comp = exr_component(ch->channel_name);
      if (comp < 0) {
        rc = EXR_ERR_INVALID_ARGUMENT;
        break;
      }
      /* float in, half in the file: the library rounds (no float<->half in the Core API) */
      ch->user_data_type = EXR_PIXEL_FLOAT;
      ch->user_bytes_per_element = 4;
      ch->user_pixel_stride = 4 * (int32_t)sizeof(float);
      ch->user_line_stride = w * 4 * (int32_t)sizeof(float);
      ch->encode_from_ptr =
        (const uint8_t *)(img->rgba + ((size_t)(ci.start_y - y0) * (size_t)w) * 4 + (size_t)comp);
    }
    if (rc != EXR_ERR_SUCCESS)
      break;
    if (!have_enc)
      rc = exr_encoding_choose_default_routines(ctx, part, &enc);
    have_enc = 1;
    if (rc == EXR_ERR_SUCCESS)
      rc = exr_encoding_run(ctx, part, &enc);
  }
  if (have_enc)
    exr_encoding_destroy(ctx, &enc);
  {
    /* exr_finish writes the offset table, so its result matters even after success */
    exr_result_t frc = exr_finish(&ctx);
    if (rc == EXR_ERR_SUCCESS)
      rc = frc;
  }
  if (rc != EXR_ERR_SUCCESS) {
    sdr_buffer_free(out);
    return exr_fail(rc, &io, "EXR encoding failed", err, errlen);
  }
  return 0;
}

/* ---- PNG ---------------------------------------------------------------------------------- */

/* State of one libpng run. It lives in the caller of the function that calls setjmp, so that
 * nothing libpng's longjmp returns over is an automatic variable of that function (whose value
 * would be indeterminate after the jump, C99 7.13.2.1). */
typedef struct png_job {
  sdr_buffer_t *out;          /* writing: the encoded file */
  const sdr_image_t *src;
  const sdr_write_opts_t *opts;
  unsigned char *row;         /* one packed output row */
  const unsigned char *in;    /* reading: the file in memory, or */
  int in_fd;                  /* its descriptor (-1: in memory), read as libpng asks */
  size_t in_size, in_pos;
  int expect_w, expect_h;     /* the size the caller wants (0: any), checked before decoding */
  sdr_image_t *dst;
  unsigned char *raw;         /* decoded samples, 8- or 16-bit RGBA */
  png_bytep *rows;
  size_t bps;                 /* bytes per decoded sample */
  int depth;                  /* the file's bit depth */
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
  if (buffer_write_at(j->out, data, n, j->out->size) != 0)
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

static int
encode_png(const sdr_image_t *img, const sdr_write_opts_t *opts, sdr_buffer_t *out, char *err,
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
sdr_image_encode(const sdr_image_t *img, const sdr_write_opts_t *opts, sdr_buffer_t *out,
                 char *err, size_t errlen)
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
  case SDR_FORMAT_EXR: return encode_exr(img, opts, out, err, errlen);
  case SDR_FORMAT_PNG: return encode_png(img, opts, out, err, errlen);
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
sdr_image_write(const sdr_image_t *img, const sdr_write_opts_t *opts, const char *path,
                char *err, size_t errlen)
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

/* Where a reader's bytes come from: a file in memory (stdin, read whole) or an open regular
 * file, read only where a decoder asks, so that nothing proportional to the file's size is
 * allocated: memory follows the image size in the header, which is checked first. */
typedef struct img_src {
  const unsigned char *data; /* in memory, or NULL */
  int fd;                    /* else the descriptor */
  size_t size;
  int expect_w, expect_h;    /* the size the caller wants (0: any) */
} img_src_t;

static int
decode_exr(const char *path, const img_src_t *file, sdr_image_t *img, sdr_image_info_t *info,
           char *err, size_t errlen)
{
  exr_context_initializer_t init = EXR_DEFAULT_CONTEXT_INITIALIZER;
  exr_context_t ctx = NULL;
  exr_decode_pipeline_t dec = EXR_DECODE_PIPELINE_INITIALIZER;
  exr_io_t io;
  exr_result_t rc;
  exr_storage_t storage;
  exr_attr_box2i_t dw;
  const exr_attr_chlist_t *chl = NULL;
  int count = 0, lpc = 0, have_dec = 0, found[4] = {0, 0, 0, 0}, i, y;
  int64_t w64, h64;
  float *plane = NULL;
  char what[64] = "";

  memset(&io, 0, sizeof io);
  io.in = file->data;
  io.in_fd = file->data != NULL ? -1 : file->fd;
  io.in_size = file->size;
  init.user_data = &io;
  init.read_fn = exr_mem_read;
  init.size_fn = exr_mem_size;
  init.error_handler_fn = exr_on_error;
  rc = exr_start_read(&ctx, path, &init);
  if (rc != EXR_ERR_SUCCESS) {
    sdr_set_err(err, errlen, "%s: not a readable EXR file: %s", path,
            io.msg[0] ? io.msg : exr_get_default_error_message(rc));
    return -1;
  }
  rc = exr_get_count(ctx, &count);
  if (rc == EXR_ERR_SUCCESS && count != 1)
    snprintf(what, sizeof what, "%d parts (only single-part files are read)", count);
  if (rc == EXR_ERR_SUCCESS && !what[0])
    rc = exr_get_storage(ctx, 0, &storage);
  if (rc == EXR_ERR_SUCCESS && !what[0] && storage != EXR_STORAGE_SCANLINE)
    snprintf(what, sizeof what, "not a flat scanline image (tiled or deep)");
  if (rc == EXR_ERR_SUCCESS && !what[0])
    rc = exr_get_data_window(ctx, 0, &dw);
  if (rc == EXR_ERR_SUCCESS && !what[0])
    rc = exr_get_channels(ctx, 0, &chl);
  if (rc == EXR_ERR_SUCCESS && !what[0]) {
    for (i = 0; i < chl->num_channels; i++) {
      const exr_attr_chlist_entry_t *e = &chl->entries[i];
      int comp = exr_component(e->name.str);
      if (comp < 0)
        continue;
      if (e->x_sampling != 1 || e->y_sampling != 1)
        snprintf(what, sizeof what, "channel %s is sub-sampled", e->name.str);
      else if (e->pixel_type != EXR_PIXEL_HALF && e->pixel_type != EXR_PIXEL_FLOAT)
        snprintf(what, sizeof what, "channel %s is not half or float", e->name.str);
      else if (info != NULL && e->pixel_type == EXR_PIXEL_FLOAT)
        info->bit_depth = 32;
      found[comp] = 1;
    }
    if (!what[0] && !(found[0] && found[1] && found[2]))
      snprintf(what, sizeof what, "no R, G and B channels");
  }
  if (rc == EXR_ERR_SUCCESS && !what[0]) {
    w64 = (int64_t)dw.max.x - dw.min.x + 1;
    h64 = (int64_t)dw.max.y - dw.min.y + 1;
    if (w64 < 1 || h64 < 1 || w64 > MAX_SIDE || h64 > MAX_SIDE)
      snprintf(what, sizeof what, "unsupported data window size");
    else if (file->expect_w > 0 && (w64 != file->expect_w || h64 != file->expect_h))
      snprintf(what, sizeof what, "the image is %lldx%lld, not %dx%d", (long long)w64,
               (long long)h64, file->expect_w, file->expect_h);
    else if (sdr_image_init(img, (int)w64, (int)h64, err, errlen) != 0)
      snprintf(what, sizeof what, "%s", err != NULL && errlen ? err : "out of memory");
  }
  if (rc == EXR_ERR_SUCCESS && !what[0] && info != NULL) {
    exr_attr_box2i_t disp;
    const char *job = NULL;
    int32_t jlen = 0;
    rc = exr_get_display_window(ctx, 0, &disp);
    if (rc == EXR_ERR_SUCCESS) {
      int64_t fw = (int64_t)disp.max.x - disp.min.x + 1, fh = (int64_t)disp.max.y - disp.min.y + 1;
      if (fw < 1 || fh < 1 || fw > MAX_SIDE || fh > MAX_SIDE) {
        snprintf(what, sizeof what, "unsupported display window size");
      } else {
        info->full_width = (int)fw, info->full_height = (int)fh;
        info->x0 = (int)((int64_t)dw.min.x - disp.min.x);
        info->y0 = (int)((int64_t)dw.min.y - disp.min.y);
        info->has_position = 1;
      }
    }
    if (rc == EXR_ERR_SUCCESS && exr_attr_get_string(ctx, 0, "sdrayJob", &jlen, &job) ==
                                     EXR_ERR_SUCCESS && job != NULL)
      snprintf(info->job, sizeof info->job, "%.*s", (int)jlen, job);
  }
  if (rc == EXR_ERR_SUCCESS && !what[0])
    rc = exr_get_scanlines_per_chunk(ctx, 0, &lpc);
  if (rc == EXR_ERR_SUCCESS && !what[0] && lpc < 1)
    snprintf(what, sizeof what, "bad scanlines per chunk");
  if (rc != EXR_ERR_SUCCESS || what[0]) {
    sdr_set_err(err, errlen, "%s: %s", path,
            what[0] ? what : (io.msg[0] ? io.msg : exr_get_default_error_message(rc)));
    exr_finish(&ctx);
    sdr_image_free(img);
    return -1;
  }

  if (!found[3]) {
    size_t p, n = (size_t)img->width * (size_t)img->height;
    for (p = 0; p < n; p++)
      img->rgba[4 * p + 3] = 1.0f;
  }
  /* Decode into per-channel planes of one chunk, then interleave: OpenEXRCore 3.1.5 picks a
   * specialised unpacker for four interleaved half channels that ignores the channel-to-pointer
   * mapping (RGBA came back as ABGR), while planar targets go through the generic path. */
  plane = malloc((size_t)lpc * (size_t)img->width * 4 * sizeof(float));
  if (plane == NULL) {
    rc = EXR_ERR_OUT_OF_MEMORY;
    snprintf(io.msg, sizeof io.msg, "out of memory");
  }
  for (y = dw.min.y; y <= dw.max.y && rc == EXR_ERR_SUCCESS; y += lpc) {
    exr_chunk_info_t ci;
    const size_t w = (size_t)img->width, psize = (size_t)lpc * w;
    int c, line;
    rc = exr_read_scanline_chunk_info(ctx, 0, y, &ci);
    if (rc != EXR_ERR_SUCCESS)
      break;
    if (ci.height < 1 || ci.height > lpc || ci.start_y < dw.min.y ||
        ci.start_y + ci.height - 1 > dw.max.y) {
      rc = EXR_ERR_CORRUPT_CHUNK;
      break;
    }
    rc = have_dec ? exr_decoding_update(ctx, 0, &ci, &dec)
                  : exr_decoding_initialize(ctx, 0, &ci, &dec);
    if (rc != EXR_ERR_SUCCESS)
      break;
    for (c = 0; c < dec.channel_count; c++) {
      exr_coding_channel_info_t *ch = &dec.channels[c];
      int comp = exr_component(ch->channel_name);
      if (comp < 0) {
        ch->decode_to_ptr = NULL; /* skipped by the decoder */
        continue;
      }
      ch->user_data_type = EXR_PIXEL_FLOAT;
      ch->user_bytes_per_element = 4;
      ch->user_pixel_stride = (int32_t)sizeof(float);
      ch->user_line_stride = img->width * (int32_t)sizeof(float);
      ch->decode_to_ptr = (uint8_t *)(plane + (size_t)comp * psize);
    }
    if (!have_dec)
      rc = exr_decoding_choose_default_routines(ctx, 0, &dec);
    have_dec = 1;
    if (rc == EXR_ERR_SUCCESS)
      rc = exr_decoding_run(ctx, 0, &dec);
    for (line = 0; line < ci.height && rc == EXR_ERR_SUCCESS; line++) {
      float *dst = img->rgba + (size_t)(ci.start_y - dw.min.y + line) * w * 4;
      size_t x;
      for (c = 0; c < 4; c++) {
        const float *src = plane + (size_t)c * psize + (size_t)line * w;
        if (!found[c])
          continue;
        for (x = 0; x < w; x++)
          dst[4 * x + (size_t)c] = src[x];
      }
    }
  }
  free(plane);
  if (have_dec)
    exr_decoding_destroy(ctx, &dec);
  exr_finish(&ctx);
  if (rc != EXR_ERR_SUCCESS) {
    sdr_set_err(err, errlen, "%s: EXR decoding failed: %s", path,
            io.msg[0] ? io.msg : exr_get_default_error_message(rc));
    sdr_image_free(img);
    return -1;
  }
  return 0;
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

static int
decode_png(const char *path, const img_src_t *file, const unsigned char *sig, sdr_image_t *img,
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
    sdr_set_err(err, errlen, "%s: PNG decoding failed: %s", path, j.msg[0] ? j.msg : "unknown error");
  }
  free(j.raw);
  free(j.rows);
  return rc;
}

/* stdin is read whole (it cannot be read at offsets), up to what the largest image can need */
#define MAX_STDIN_BYTES ((size_t)MAX_PIXELS * 16 + ((size_t)64 << 20))

/* Read path and decode it as want (-1: whichever its first bytes say); expect_w x expect_h is
 * the size required (0: any), checked from the header before the pixels are allocated; info may be NULL. */
static int
read_image(const char *path, int want, int expect_w, int expect_h, sdr_image_t *img,
           int *bit_depth, sdr_image_info_t *info, char *err, size_t errlen)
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
    if (sdr_file_read_fd(STDIN_FILENO, "<stdin>", MAX_STDIN_BYTES, &mem, &file.size, err,
                         errlen) != 0)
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
  is_png = file.size >= 8 && png_sig_cmp(sig, 0, 8) == 0;
  if (info != NULL) {
    memset(info, 0, sizeof *info);
    info->format = is_exr ? SDR_FORMAT_EXR : SDR_FORMAT_PNG;
    info->bit_depth = 16;
  }
  if (want == SDR_FORMAT_EXR || (want < 0 && is_exr)) {
    rc = decode_exr(path, &file, img, info, err, errlen);
  } else if (want == SDR_FORMAT_PNG || (want < 0 && is_png)) {
    rc = decode_png(path, &file, sig, img, info != NULL ? &info->bit_depth : bit_depth, info, err,
                    errlen);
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
sdr_image_read_png(const char *path, sdr_image_t *img, int *bit_depth, char *err,
                   size_t errlen)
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
      if (c > cmax) cmax = c;
      if (a > amax) amax = a;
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
