/* pixmap.c: the pixel map file (see pixmap.h and docs/dump-format.md). */
#include "pixmap.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "fileio.h"

static const unsigned char magic[8] = {'s', 'd', 'r', '-', 'p', 'i', 'x', '\n'};
#define PIXMAP_VERSION 1u
#define KEY_NONE UINT64_MAX

static void
rec_clear(sdr_pixel_rec_t *r)
{
  memset(r, 0, sizeof *r);
  r->key = KEY_NONE;
  r->cls = -1;
  r->kind = SDR_RAY_NO_MEDIA;
  r->err_color = r->err_opacity = NAN;
}

int
sdr_pixmap_init(sdr_pixmap_t *m, uint32_t width, uint32_t height, uint32_t rays, char *err,
                size_t errlen)
{
  memset(m, 0, sizeof *m);
  m->dump_class = -1;
  if (width < 1 || height < 1 || width > SDR_PIXMAP_LIMIT || height > SDR_PIXMAP_LIMIT) {
    sdr_set_err(err, errlen, "pixel map size %ux%u out of range (1..%d per side)", (unsigned)width,
                (unsigned)height, SDR_PIXMAP_LIMIT);
    return -1;
  }
  if (rays < 1 || rays > 65535) {
    sdr_set_err(err, errlen, "pixel map: %u rays per pixel out of range (1..65535)",
                (unsigned)rays);
    return -1;
  }
  m->px = malloc((size_t)width * height * sizeof *m->px);
  if (!m->px) {
    sdr_set_err(err, errlen, "pixel map: out of memory (%ux%u)", (unsigned)width, (unsigned)height);
    return -1;
  }
  m->width = width, m->height = height, m->rays = rays;
  sdr_pixmap_clear(m);
  return 0;
}

void
sdr_pixmap_free(sdr_pixmap_t *m)
{
  if (!m)
    return;
  free(m->px);
  m->px = NULL;
  m->width = m->height = 0;
}

void
sdr_pixmap_clear(sdr_pixmap_t *m)
{
  size_t i, n = (size_t)m->width * m->height;
  for (i = 0; i < n; i++)
    rec_clear(&m->px[i]);
}

static float
fmax_nan(float a, float b)
{
  if (isnan(b))
    return a;
  if (isnan(a) || b > a)
    return b;
  return a;
}

void
sdr_pixmap_note(sdr_pixmap_t *m, int x, int y, int ray, sdr_ray_kind_t kind, uint64_t key, int cls,
                int level, int hanging, float err_color, float err_opacity)
{
  sdr_pixel_rec_t *r;
  if (!m->px || x < 0 || y < 0 || (uint32_t)x >= m->width || (uint32_t)y >= m->height)
    return;
  r = &m->px[(size_t)y * m->width + x];
  if (kind == SDR_RAY_INTERPOLATED) {
    if (r->interpolated < UINT16_MAX)
      r->interpolated++;
    if (hanging && r->hanging < UINT16_MAX)
      r->hanging++;
    r->err_color = fmax_nan(r->err_color, err_color);
    r->err_opacity = fmax_nan(r->err_opacity, err_opacity);
  } else if (kind != SDR_RAY_NO_MEDIA && r->marched < UINT16_MAX) {
    r->marched++;
  }
  if ((uint32_t)ray == m->rays / 2) {
    r->kind = (uint8_t)kind;
    r->cls = (int8_t)cls;
    r->key = key;
    r->level = key == KEY_NONE ? 0 : (uint8_t)level;
  }
}

/* ---- encoding ------------------------------------------------------------------------- */

static uint64_t
fnv1a(const unsigned char *p, size_t n)
{
  uint64_t h = 0xcbf29ce484222325ULL;
  size_t i;
  for (i = 0; i < n; i++) {
    h ^= p[i];
    h *= 0x100000001b3ULL;
  }
  return h;
}

static void
put(unsigned char **p, uint64_t v, int bytes)
{
  int i;
  for (i = 0; i < bytes; i++)
    (*p)[i] = (unsigned char)(v >> (8 * i));
  *p += bytes;
}

static uint64_t
get(const unsigned char **p, int bytes)
{
  uint64_t v = 0;
  int i;
  for (i = 0; i < bytes; i++)
    v |= (uint64_t)(*p)[i] << (8 * i);
  *p += bytes;
  return v;
}

static uint32_t
float_bits(float f)
{
  uint32_t u;
  memcpy(&u, &f, sizeof u);
  return u;
}

static float
bits_float(uint32_t u)
{
  float f;
  memcpy(&f, &u, sizeof f);
  return f;
}

int
sdr_pixmap_encode(const sdr_pixmap_t *m, unsigned char **out, size_t *n, char *err, size_t errlen)
{
  size_t np = (size_t)m->width * m->height, size, i;
  unsigned char *buf, *p;
  *out = NULL;
  *n = 0;
  if (!m->px || np == 0) {
    sdr_set_err(err, errlen, "pixel map: nothing to write (empty map)");
    return -1;
  }
  size = SDR_PIXMAP_HEADER_BYTES + np * SDR_PIXMAP_RECORD_BYTES + 8;
  if (!(buf = malloc(size))) {
    sdr_set_err(err, errlen, "pixel map: out of memory (%zu bytes)", size);
    return -1;
  }
  p = buf;
  memcpy(p, magic, sizeof magic);
  p += sizeof magic;
  put(&p, PIXMAP_VERSION, 4);
  put(&p, m->width, 4);
  put(&p, m->height, 4);
  put(&p, m->rays, 4);
  put(&p, (uint32_t)m->dump_class, 4);
  put(&p, m->flags, 4);
  put(&p, m->dump_nodes, 8);
  put(&p, m->dump_vertices, 8);
  for (i = 0; i < np; i++) {
    const sdr_pixel_rec_t *r = &m->px[i];
    put(&p, r->key, 8);
    put(&p, (uint8_t)r->cls, 1);
    put(&p, r->kind, 1);
    put(&p, r->level, 1);
    put(&p, 0, 1);
    put(&p, r->interpolated, 2);
    put(&p, r->hanging, 2);
    put(&p, r->marched, 2);
    put(&p, 0, 2);
    put(&p, float_bits(r->err_color), 4);
    put(&p, float_bits(r->err_opacity), 4);
  }
  put(&p, fnv1a(buf, (size_t)(p - buf)), 8);
  *out = buf;
  *n = size;
  return 0;
}

int
sdr_pixmap_write(const sdr_pixmap_t *m, const char *path, char *err, size_t errlen)
{
  unsigned char *buf;
  size_t n;
  int rc;
  if (sdr_pixmap_encode(m, &buf, &n, err, errlen) != 0)
    return -1;
  rc = sdr_file_write_atomic(path, buf, n, err, errlen);
  free(buf);
  return rc;
}

/* ---- decoding ------------------------------------------------------------------------- */

/* A float field: finite and >= 0, or NaN (unknown). */
static int
error_ok(float f)
{
  return isnan(f) || (isfinite(f) && f >= 0.0f);
}

int
sdr_pixmap_decode(sdr_pixmap_t *m, const unsigned char *data, size_t n, const char *name, char *err,
                  size_t errlen)
{
  const unsigned char *p = data, *tail;
  uint32_t version, w, h, rays, flags;
  int32_t cls;
  size_t np, i, want;
  memset(m, 0, sizeof *m);
  m->dump_class = -1;
  if (n < SDR_PIXMAP_HEADER_BYTES + 8 || memcmp(p, magic, sizeof magic) != 0) {
    sdr_set_err(err, errlen, "%s: not a pixel map (bad magic or too short)", name);
    return -1;
  }
  p += sizeof magic;
  version = (uint32_t)get(&p, 4);
  if (version != PIXMAP_VERSION) {
    sdr_set_err(err, errlen, "%s: pixel map version %u (this build reads version %u)", name,
                (unsigned)version, PIXMAP_VERSION);
    return -1;
  }
  w = (uint32_t)get(&p, 4);
  h = (uint32_t)get(&p, 4);
  rays = (uint32_t)get(&p, 4);
  if (w < 1 || h < 1 || w > SDR_PIXMAP_LIMIT || h > SDR_PIXMAP_LIMIT) {
    sdr_set_err(err, errlen, "%s: image size %ux%u out of range", name, (unsigned)w, (unsigned)h);
    return -1;
  }
  /* the size check comes before any allocation: a forged size cannot make us allocate */
  np = (size_t)w * h;
  want = SDR_PIXMAP_HEADER_BYTES + np * SDR_PIXMAP_RECORD_BYTES + 8;
  if (n != want) {
    sdr_set_err(err, errlen, "%s: %zu bytes, but a %ux%u pixel map has %zu (truncated or damaged)",
                name, n, (unsigned)w, (unsigned)h, want);
    return -1;
  }
  tail = data + n - 8;
  if (get(&tail, 8) != fnv1a(data, n - 8)) {
    sdr_set_err(err, errlen, "%s: checksum mismatch (the file is damaged)", name);
    return -1;
  }
  cls = (int32_t)(uint32_t)get(&p, 4);
  flags = (uint32_t)get(&p, 4);
  if (rays < 1 || rays > 65535) {
    sdr_set_err(err, errlen, "%s: %u rays per pixel out of range", name, (unsigned)rays);
    return -1;
  }
  if (cls < -1 || cls > 5) {
    sdr_set_err(err, errlen, "%s: dumped tree class %d out of range (-1..5)", name, (int)cls);
    return -1;
  }
  if (flags & ~SDR_PIXMAP_ERRORS) {
    sdr_set_err(err, errlen, "%s: unknown flags 0x%x", name, (unsigned)flags);
    return -1;
  }
  if (sdr_pixmap_init(m, w, h, rays, err, errlen) != 0)
    return -1;
  m->dump_class = cls;
  m->flags = flags;
  m->dump_nodes = get(&p, 8);
  m->dump_vertices = get(&p, 8);
  for (i = 0; i < np; i++) {
    sdr_pixel_rec_t *r = &m->px[i];
    unsigned pad1, pad2;
    r->key = get(&p, 8);
    r->cls = (int8_t)(uint8_t)get(&p, 1);
    r->kind = (uint8_t)get(&p, 1);
    r->level = (uint8_t)get(&p, 1);
    pad1 = (unsigned)get(&p, 1);
    r->interpolated = (uint16_t)get(&p, 2);
    r->hanging = (uint16_t)get(&p, 2);
    r->marched = (uint16_t)get(&p, 2);
    pad2 = (unsigned)get(&p, 2);
    r->err_color = bits_float((uint32_t)get(&p, 4));
    r->err_opacity = bits_float((uint32_t)get(&p, 4));
    if (pad1 || pad2 || r->kind >= SDR_RAY_KINDS || r->cls < -1 || r->cls > 5 ||
        (uint32_t)r->interpolated + r->marched > rays || r->hanging > r->interpolated ||
        (r->key == KEY_NONE && r->level != 0) || (r->kind == SDR_RAY_NO_MEDIA && r->cls != -1) ||
        (r->key != KEY_NONE) != sdr_ray_kind_has_leaf(r->kind) || !error_ok(r->err_color) ||
        !error_ok(r->err_opacity)) {
      sdr_set_err(err, errlen, "%s: pixel (%zu, %zu): invalid record", name, i % w, i / w);
      sdr_pixmap_free(m);
      return -1;
    }
  }
  return 0;
}

int
sdr_pixmap_read(sdr_pixmap_t *m, const char *path, char *err, size_t errlen)
{
  unsigned char head[SDR_PIXMAP_HEADER_BYTES], *data = NULL;
  const unsigned char *p = head + sizeof magic;
  long long size;
  uint64_t w, h, want;
  size_t n;
  int fd, rc;
  memset(m, 0, sizeof *m);
  m->dump_class = -1;
  if (sdr_file_open_input(path, 0, &fd, &size, err, errlen) != 0)
    return -1;
  /* the header first: the size it gives for its width and height must be the file's, before
   * anything larger than the header is allocated or read */
  if (size < (long long)sizeof head || pread(fd, head, sizeof head, 0) != (ssize_t)sizeof head) {
    close(fd);
    return sdr_pixmap_decode(m, head, 0, path, err, errlen); /* "bad magic or too short" */
  }
  if (memcmp(head, magic, sizeof magic) != 0) {
    close(fd);
    return sdr_pixmap_decode(m, head, sizeof head, path, err, errlen); /* its "bad magic" */
  }
  w = get(&p, 4); /* the version */
  if (w != PIXMAP_VERSION) {
    close(fd);
    sdr_set_err(err, errlen, "%s: pixel map version %u (this build reads version %u)", path,
                (unsigned)w, PIXMAP_VERSION);
    return -1;
  }
  w = get(&p, 4);
  h = get(&p, 4);
  if (w < 1 || h < 1 || w > SDR_PIXMAP_LIMIT || h > SDR_PIXMAP_LIMIT) {
    close(fd);
    sdr_set_err(err, errlen, "%s: image size %ux%u out of range", path, (unsigned)w, (unsigned)h);
    return -1;
  }
  want = SDR_PIXMAP_HEADER_BYTES + w * h * SDR_PIXMAP_RECORD_BYTES + 8;
  if ((uint64_t)size != want) {
    close(fd);
    sdr_set_err(err, errlen,
                "%s: %lld bytes, but a %ux%u pixel map has %llu (truncated or "
                "damaged)",
                path, size, (unsigned)w, (unsigned)h, (unsigned long long)want);
    return -1;
  }
  rc = sdr_file_read_fd(fd, path, (size_t)want, &data, &n, err, errlen);
  close(fd);
  if (rc != 0)
    return -1;
  rc = sdr_pixmap_decode(m, data, n, path, err, errlen);
  free(data);
  return rc;
}

const char *
sdr_ray_kind_name(int kind)
{
  static const char *const names[SDR_RAY_KINDS] = {"no media",        "interpolated", "depth stop",
                                                   "not final",       "eye inside",   "clipped",
                                                   "resolution limit"};
  return kind >= 0 && kind < SDR_RAY_KINDS ? names[kind] : "?";
}
