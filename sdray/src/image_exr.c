/* image_exr.c: OpenEXR writing and reading through OpenEXRCore (half RGBA, linear), in memory:
 * the library writes the chunk-offset table last, backwards, so the whole file is encoded into a
 * buffer first (image.c writes it); the EXR compression names.
 */
#include "image_impl.h"

#include <OpenEXR/openexr.h> /* as a system header: its anonymous unions are not C99 */

#include <errno.h>
#include <limits.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

/* ORDER sdr_exr_compression_t */
static const char *const exr_compression_names[] = {"none", "rle", "zips", "zip", "piz"};
static const exr_compression_t exr_compression_codes[] = {EXR_COMPRESSION_NONE, EXR_COMPRESSION_RLE,
                                                          EXR_COMPRESSION_ZIPS, EXR_COMPRESSION_ZIP,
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

/* ---- EXR ---------------------------------------------------------------------------------- */

/* Per-context I/O state, reached from the library callbacks through user_data. */
typedef struct exr_io {
  sdr_buffer_t *out;       /* writing */
  const unsigned char *in; /* reading: the file in memory, or */
  int in_fd;               /* its descriptor (-1: in memory), read where the library asks */
  size_t in_size;
  int out_of_memory;
  char msg[256]; /* the library's first error message */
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
      sdr_buffer_write_at(io->out, buffer, (size_t)sz, (size_t)offset) != 0) {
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
    ssize_t k = pread(io->in_fd, (unsigned char *)buffer + done, n - done, (off_t)(offset + done));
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

int
sdr_encode_exr(const sdr_image_t *img, const sdr_write_opts_t *opts, sdr_buffer_t *out, char *err,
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
    rc = exr_initialize_required_attr_simple(ctx, part, w, h,
                                             exr_compression_codes[opts->exr_compression]);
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

int
sdr_decode_exr(const char *path, const img_src_t *file, sdr_image_t *img, sdr_image_info_t *info,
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
    if (rc == EXR_ERR_SUCCESS &&
        exr_attr_get_string(ctx, 0, "sdrayJob", &jlen, &job) == EXR_ERR_SUCCESS && job != NULL)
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
