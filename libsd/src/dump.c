/* dump.c: the tree dump format (docs/dump-format.md): writing, and loading with full validation.
 *
 * A dump is one little-endian byte string: a fixed header (magic, version, dimension, channels,
 * the tree's parameters and counters), the nodes sorted by key, the vertices sorted by key, and an
 * FNV-1a 64-bit checksum of everything before it. Sorting makes the bytes a function of the tree
 * alone, so dump -> load -> dump is byte-identical. The loader checks the size against the counts
 * before allocating anything, the checksum before parsing, and every field and the hierarchy's
 * invariants after.
 */
#define _XOPEN_SOURCE 700 /* realpath */
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/types.h>
#include <unistd.h>

#include "internal.h"
#include "stores.h"
#include "tree_internal.h"

#define DUMP_MAGIC "sd-tree\n"
#define DUMP_VERSION 1u
#define DUMP_HAS_AUX 1u
#define DUMP_MAX_BYTES ((uint64_t)1 << 36) /* 64 GiB: beyond this a file is refused outright */
#define KNOWN_FLAGS                                                                          \
  (SD_NODE_REFINED | SD_NODE_FINAL | SD_NODE_DEPTH_STOP | SD_NODE_CRACKED | SD_NODE_RES_STOP)

/* ---- a growable little-endian byte buffer -------------------------------------------------- */

typedef struct {
  unsigned char *p;
  size_t n, cap;
  const sd_allocator_t *a;
  int failed;
} wbuf_t;

static void
put(wbuf_t *b, const void *src, size_t n)
{
  if (b->failed)
    return;
  if (b->n + n > b->cap) {
    size_t cap = b->cap ? b->cap : 4096;
    while (cap < b->n + n)
      cap *= 2;
    unsigned char *q = sd__alloc(b->a, cap);
    if (!q) {
      b->failed = 1;
      return;
    }
    if (b->p) {
      memcpy(q, b->p, b->n);
      sd__free(b->a, b->p, b->cap);
    }
    b->p = q;
    b->cap = cap;
  }
  memcpy(b->p + b->n, src, n);
  b->n += n;
}

static void
put_u32(wbuf_t *b, uint32_t v)
{
  unsigned char c[4];
  for (int i = 0; i < 4; i++)
    c[i] = (unsigned char)(v >> (8 * i));
  put(b, c, 4);
}

static void
put_u64(wbuf_t *b, uint64_t v)
{
  unsigned char c[8];
  for (int i = 0; i < 8; i++)
    c[i] = (unsigned char)(v >> (8 * i));
  put(b, c, 8);
}

static void
put_f32(wbuf_t *b, float f)
{
  uint32_t v;
  memcpy(&v, &f, 4);
  put_u32(b, v);
}

static void
put_f64(wbuf_t *b, double f)
{
  uint64_t v;
  memcpy(&v, &f, 8);
  put_u64(b, v);
}

#define FNV_START 0xcbf29ce484222325ULL

static uint64_t
fnv1a_more(uint64_t h, const unsigned char *p, size_t n)
{
  for (size_t i = 0; i < n; i++)
    h = (h ^ p[i]) * 0x100000001b3ULL;
  return h;
}

static uint64_t
fnv1a(const unsigned char *p, size_t n)
{
  return fnv1a_more(FNV_START, p, n);
}

/* ---- a bounds-checked reader ------------------------------------------------------------------ */

typedef struct {
  const unsigned char *p;
  size_t n, at;
} rbuf_t;

static uint32_t
get_u32(rbuf_t *r)
{
  uint32_t v = 0;
  for (int i = 0; i < 4; i++)
    v |= (uint32_t)r->p[r->at + (size_t)i] << (8 * i);
  r->at += 4;
  return v;
}

static uint64_t
get_u64(rbuf_t *r)
{
  uint64_t v = 0;
  for (int i = 0; i < 8; i++)
    v |= (uint64_t)r->p[r->at + (size_t)i] << (8 * i);
  r->at += 8;
  return v;
}

static float
get_f32(rbuf_t *r)
{
  uint32_t v = get_u32(r);
  float f;
  memcpy(&f, &v, 4);
  return f;
}

static double
get_f64(rbuf_t *r)
{
  uint64_t v = get_u64(r);
  double f;
  memcpy(&f, &v, 8);
  return f;
}

/* Size of the header, which depends only on the dimension and the channel count. */
static size_t
header_bytes(int channels)
{
  return 8 + 4 * 4                       /* magic, version, dim, channels, flags */
         + 8 * 2 * SD_DIM                /* domain */
         + 4 * (size_t)channels          /* weights */
         + 4 + 8 + 4 + 8 + 4 + 4 + 4     /* distance .. error measure */
         + 8 * 8                         /* counters */
         + 8 + 8;                        /* node and vertex counts */
}

static int
cmp_key(const void *a, const void *b)
{
  sd_key_t x = *(const sd_key_t *)a, y = *(const sd_key_t *)b;
  return x < y ? -1 : x > y;
}

/* ---- writing the file ---------------------------------------------------------------------- */

static const char *
file_kind(mode_t m)
{
  return S_ISDIR(m) ? "a directory" : S_ISFIFO(m) ? "a FIFO" : S_ISCHR(m) ? "a character device"
         : S_ISBLK(m) ? "a block device" : S_ISSOCK(m) ? "a socket" : "not a regular file";
}

/* The name to replace: path itself, or for a symbolic link the file it leads to (the link
 * stays). Anything but a regular file or a new name is refused and never opened: renaming over a
 * device node (as root) or writing into a FIFO would touch something that is not the output.
 * *real: NULL when path itself is the target, else the resolved name (libc's malloc). */
static sd_status_t
dump_target(const char *path, char **real, char *err, size_t errlen)
{
  struct stat sb;
  *real = NULL;
  if (lstat(path, &sb) != 0)
    return errno == ENOENT ? SD_OK
                           : sd__fail(err, errlen, SD_ERR_IO, "cannot write %s: %s", path,
                                      strerror(errno));
  if (S_ISLNK(sb.st_mode)) {
    if (stat(path, &sb) != 0)
      return sd__fail(err, errlen, SD_ERR_IO,
                      "cannot write %s: a symbolic link to nothing usable (%s)", path,
                      strerror(errno));
    if (!S_ISREG(sb.st_mode))
      return sd__fail(err, errlen, SD_ERR_IO,
                      "cannot write %s: it links to %s, not a regular file (refusing to write "
                      "through it)", path, file_kind(sb.st_mode));
    *real = realpath(path, NULL);
    if (!*real)
      return sd__fail(err, errlen, SD_ERR_IO, "cannot write %s: cannot resolve the link: %s", path,
                      strerror(errno));
    return SD_OK;
  }
  if (!S_ISREG(sb.st_mode))
    return sd__fail(err, errlen, SD_ERR_IO,
                    "cannot write %s: it is %s, not a regular file (refusing to replace it)", path,
                    file_kind(sb.st_mode));
  return SD_OK;
}

static int
write_all(int fd, const unsigned char *p, size_t n)
{
  while (n > 0) {
    const ssize_t k = write(fd, p, n);
    if (k < 0) {
      if (errno == EINTR)
        continue;
      return -1;
    }
    p += k;
    n -= (size_t)k;
  }
  return 0;
}

/* Write n bytes to target through a new temporary ".NAME.tmp-PID-K" in its directory (created
 * exclusively, so nothing that already exists is opened), synced and renamed over target. */
static sd_status_t
write_replace(const char *target, const char *path, const unsigned char *data, size_t n,
              const sd_allocator_t *a, char *err, size_t errlen)
{
  const char *slash = strrchr(target, '/');
  const char *base = slash ? slash + 1 : target;
  const size_t dirlen = (size_t)(base - target), len = strlen(target) + 64;
  if (*base == '\0')
    return sd__fail(err, errlen, SD_ERR_IO, "cannot write %s: not a file name", path);
  char *tmp = sd__alloc(a, len);
  if (!tmp)
    return sd__fail(err, errlen, SD_ERR_OUT_OF_MEMORY, "out of memory writing %s", path);
  int fd = -1;
  for (int k = 0; k < 100 && fd < 0; k++) {
    snprintf(tmp, len, "%.*s.%s.tmp-%ld-%d", (int)dirlen, target, base, (long)getpid(), k);
    fd = open(tmp, O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0666);
    if (fd < 0 && errno != EEXIST)
      break;
  }
  if (fd < 0) {
    const int e = errno;
    sd__free(a, tmp, len);
    return sd__fail(err, errlen, SD_ERR_IO, "cannot write %s: cannot create a file beside it: %s",
                    path, strerror(e));
  }
  /* synced before the rename: after a crash the name holds the old or the new file, never an
   * empty one (EINVAL: a file system that cannot sync) */
  const char *step = NULL;
  int e = 0;
  if (write_all(fd, data, n) != 0)
    step = "write failed", e = errno;
  else if (fsync(fd) != 0 && errno != EINVAL)
    step = "sync failed", e = errno;
  if (close(fd) != 0 && !step)
    step = "close failed", e = errno;
  if (!step && rename(tmp, target) != 0)
    step = "cannot rename the temporary file into place", e = errno;
  sd_status_t st = SD_OK;
  if (step) {
    unlink(tmp);
    st = sd__fail(err, errlen, SD_ERR_IO, "cannot write %s: %s: %s", path, step, strerror(e));
  }
  sd__free(a, tmp, len);
  return st;
}

/* ---- dumping ------------------------------------------------------------------------------- */

sd_status_t
sd__tree_dump_bytes(const sd_tree_t *t, const char *path, sd_node_aux_fn aux, void *user,
                    unsigned char **out, size_t *out_n, size_t *out_cap, char *err, size_t errlen)
{
  sd_status_t st = SD_OK;
  *out = NULL;
  *out_n = *out_cap = 0;
  const sd_tree_params_t *p = &t->p;
  sd__tree_settle(t); /* the counters and counts of every thread's stripe */
  const size_t nn = sd_nodes_count(t->nodes), nv = sd_verts_count(t->verts);
  sd_key_t *nk = sd__alloc(&t->alloc, (nn + 1) * sizeof *nk);
  sd_key_t *vk = sd__alloc(&t->alloc, (nv + 1) * sizeof *vk);
  wbuf_t b = {NULL, 0, 0, &t->alloc, 0};
  if (!nk || !vk) {
    st = sd__fail(err, errlen, SD_ERR_OUT_OF_MEMORY, "out of memory writing %s", path);
    goto done;
  }
  size_t cur = 0, i = 0;
  const sd_node_t *n;
  while ((n = sd_nodes_next(t->nodes, &cur)) != NULL)
    nk[i++] = n->key;
  cur = 0;
  i = 0;
  sd_key_t key;
  while (sd_verts_next(t->verts, &cur, &key) != NULL)
    vk[i++] = key;
  qsort(nk, nn, sizeof *nk, cmp_key);
  qsort(vk, nv, sizeof *vk, cmp_key);

  put(&b, DUMP_MAGIC, 8);
  put_u32(&b, DUMP_VERSION);
  put_u32(&b, SD_DIM);
  put_u32(&b, (uint32_t)p->channels);
  put_u32(&b, aux ? DUMP_HAS_AUX : 0);
  for (int j = 0; j < SD_DIM; j++)
    put_f64(&b, p->domain_lo[j]);
  for (int j = 0; j < SD_DIM; j++)
    put_f64(&b, p->domain_hi[j]);
  for (int c = 0; c < p->channels; c++)
    put_f32(&b, p->weights[c]);
  put_u32(&b, (uint32_t)p->distance);
  put_f64(&b, p->threshold);
  put_u32(&b, (uint32_t)p->max_depth);
  put_f64(&b, p->min_cell);
  put_u32(&b, (uint32_t)p->mode);
  put_u32(&b, (uint32_t)p->ondemand_test);
  put_u32(&b, (uint32_t)p->error_measure);
  put_u64(&b, t->samples);
  put_u64(&b, t->vertex_samples);
  put_u64(&b, t->queries);
  put_u64(&b, t->interpolated);
  put_u64(&b, t->depth_answers);
  put_u64(&b, t->hanging_answers);
  put_u64(&b, t->bisections);
  put_u64(&b, t->prunes);
  put_u64(&b, nn);
  put_u64(&b, nv);
  /* what the loader refuses is refused here, so that every dump written loads back */
  for (i = 0; i < nn; i++) {
    n = sd_nodes_find(t->nodes, nk[i]);
    const float a = aux ? aux(user, n) : 0.0f;
    if (!isfinite(n->error) || isinf(a)) {
      st = sd__fail(err, errlen, SD_ERR_INVALID_ARGUMENT,
                    "%s: node %016llx has an infinite %s (only finite values, or NaN for an "
                    "unknown aux, can be stored)", path, (unsigned long long)nk[i],
                    isinf(a) ? "aux value" : "error");
      goto done;
    }
    put_u64(&b, n->key);
    put_u32(&b, n->flags & KNOWN_FLAGS);
    put_f32(&b, n->error);
    put_u32(&b, n->queries);
    if (aux)
      put_f32(&b, a);
  }
  for (i = 0; i < nv; i++) {
    const float *v = sd_verts_find(t->verts, vk[i]);
    for (int c = 0; c < p->channels; c++)
      if (!isfinite(v[c])) {
        st = sd__fail(err, errlen, SD_ERR_INVALID_ARGUMENT,
                      "%s: vertex %016llx has no sample (one failed, or a query is running): "
                      "query the tree again, which samples it, before dumping",
                      path, (unsigned long long)vk[i]);
        goto done;
      }
    put_u64(&b, vk[i]);
    for (int c = 0; c < p->channels; c++)
      put_f32(&b, v[c]);
  }
  if (b.failed) {
    st = sd__fail(err, errlen, SD_ERR_OUT_OF_MEMORY, "out of memory writing %s", path);
    goto done;
  }
  put_u64(&b, fnv1a(b.p, b.n));
  if (b.failed) {
    st = sd__fail(err, errlen, SD_ERR_OUT_OF_MEMORY, "out of memory writing %s", path);
    goto done;
  }
  *out = b.p;
  *out_n = b.n;
  *out_cap = b.cap;
  b.p = NULL;
  b.cap = 0;
done:
  sd__free(&t->alloc, nk, (nn + 1) * sizeof *nk);
  sd__free(&t->alloc, vk, (nv + 1) * sizeof *vk);
  if (b.p)
    sd__free(&t->alloc, b.p, b.cap);
  return st;
}

sd_status_t
sd_tree_dump(const sd_tree_t *t, const char *path, sd_node_aux_fn aux, void *user, char *err,
             size_t errlen)
{
  if (!t || !path)
    return sd__fail(err, errlen, SD_ERR_INVALID_ARGUMENT, "no tree or no file name");
  char *real = NULL;
  unsigned char *bytes;
  size_t n, cap;
  sd_status_t st = dump_target(path, &real, err, errlen);
  if (st == SD_OK)
    st = sd__tree_dump_bytes(t, path, aux, user, &bytes, &n, &cap, err, errlen);
  if (st == SD_OK) {
    st = write_replace(real ? real : path, path, bytes, n, &t->alloc, err, errlen);
    sd__free(&t->alloc, bytes, cap);
  }
  free(real);
  return st;
}

/* The layout checks, before anything is allocated: magic, version, dimension, channels and
 * flags, then the node and vertex counts against the file's size, which they must account for
 * exactly. data holds the first avail bytes of a file of size bytes (avail >= the header when
 * the file is that long). */
static sd_status_t
check_layout(const unsigned char *data, size_t avail, uint64_t size, const char *path,
             uint32_t *channels_out, uint32_t *flags_out, char *err, size_t errlen)
{
#define BAD(...) sd__fail(err, errlen, SD_ERR_FORMAT, __VA_ARGS__)
  rbuf_t r = {data, avail, 0};
  if (size < 8 + 16 || avail < 8 + 16 || memcmp(data, DUMP_MAGIC, 8) != 0)
    return BAD("%s: not an sd-tree dump (bad magic)", path);
  r.at = 8;
  uint32_t version = get_u32(&r), dim = get_u32(&r), channels = get_u32(&r),
           flags = get_u32(&r);
  if (version != DUMP_VERSION)
    return BAD("%s: dump version %u, this libsd reads version %u", path, version, DUMP_VERSION);
  if (dim != SD_DIM)
    return BAD("%s: a %u-dimensional tree, this libsd is %d-dimensional", path, dim, SD_DIM);
  if (channels < 1 || channels > SD_MAX_CHANNELS)
    return BAD("%s: %u channels (1..%d allowed)", path, channels, SD_MAX_CHANNELS);
  if (flags & ~DUMP_HAS_AUX)
    return BAD("%s: unknown flags %#x", path, flags);
  const size_t hb = header_bytes((int)channels);
  if (size < hb + 8 || avail < hb)
    return BAD("%s: truncated header (%llu bytes)", path, (unsigned long long)size);
  const size_t node_rec = 8 + 4 + 4 + 4 + ((flags & DUMP_HAS_AUX) ? 4 : 0);
  const size_t vert_rec = 8 + 4 * (size_t)channels;
  rbuf_t rc = {data, avail, hb - 16};
  uint64_t nn = get_u64(&rc), nv = get_u64(&rc);
  const uint64_t body = size - hb - 8;
  if (nn > body / node_rec || nv > body / vert_rec || nn * node_rec + nv * vert_rec != body)
    return BAD("%s: truncated or padded (%llu bytes for %llu nodes and %llu vertices)", path,
               (unsigned long long)size, (unsigned long long)nn, (unsigned long long)nv);
  *channels_out = channels;
  *flags_out = flags;
  return SD_OK;
#undef BAD
}

sd_status_t
sd__tree_load_bytes(const unsigned char *data, size_t size, const char *path, const sd_tree_params_t *user,
           sd_tree_t **out, char *err, size_t errlen)
{
#define BAD(...) sd__fail(err, errlen, SD_ERR_FORMAT, __VA_ARGS__)
  uint32_t channels, flags;
  sd_status_t lst = check_layout(data, size, size, path, &channels, &flags, err, errlen);
  if (lst != SD_OK)
    return lst;
  const size_t hb = header_bytes((int)channels);
  rbuf_t r = {data, size, 8 + 16};
  rbuf_t rc = {data, size, hb - 16};
  const uint64_t nn = get_u64(&rc), nv = get_u64(&rc);
  rbuf_t rs = {data, size, size - 8};
  if (get_u64(&rs) != fnv1a(data, size - 8))
    return BAD("%s: checksum mismatch (the file is damaged)", path);

  sd_tree_params_t p;
  if (user)
    p = *user;
  else
    sd_tree_params_init(&p);
  p.channels = (int)channels;
  for (int j = 0; j < SD_DIM; j++)
    p.domain_lo[j] = get_f64(&r);
  for (int j = 0; j < SD_DIM; j++)
    p.domain_hi[j] = get_f64(&r);
  for (uint32_t c = 0; c < channels; c++)
    p.weights[c] = get_f32(&r);
  p.distance = (sd_distance_t)get_u32(&r);
  p.threshold = get_f64(&r);
  p.max_depth = (int)get_u32(&r);
  p.min_cell = get_f64(&r);
  p.mode = (sd_refine_mode_t)get_u32(&r);
  p.ondemand_test = (sd_ondemand_test_t)get_u32(&r);
  p.error_measure = (sd_error_measure_t)get_u32(&r);
  uint64_t counters[8];
  for (int i = 0; i < 8; i++)
    counters[i] = get_u64(&r);
  r.at += 16; /* the counts, read above */
  char why[160];
  sd_tree_t *t;
  sd_status_t st = sd__tree_alloc(&p, &t, why, sizeof why);
  if (st != SD_OK)
    return st == SD_ERR_INVALID_ARGUMENT ? BAD("%s: bad parameters: %s", path, why)
                                         : sd__fail(err, errlen, st, "%s: %s", path, why);
  t->samples = counters[0];
  t->vertex_samples = counters[1];
  t->queries = counters[2];
  t->interpolated = counters[3];
  t->depth_answers = counters[4];
  t->hanging_answers = counters[5];
  t->bisections = counters[6];
  t->prunes = counters[7];
  if (sd_nodes_reserve(t->nodes, (size_t)nn) != SD_OK ||
      sd_verts_reserve(t->verts, (size_t)nv) != SD_OK ||
      ((flags & DUMP_HAS_AUX) &&
       (sd_verts_new(1, (size_t)nn, &t->alloc, &t->aux) != SD_OK))) {
    sd_tree_destroy(t);
    return sd__fail(err, errlen, SD_ERR_OUT_OF_MEMORY, "%s: out of memory", path);
  }
  sd_key_t prev = 0;
  for (uint64_t i = 0; i < nn; i++) {
    sd_key_t key = get_u64(&r);
    uint32_t nf = get_u32(&r);
    float e = get_f32(&r);
    uint32_t q = get_u32(&r);
    float a = (flags & DUMP_HAS_AUX) ? get_f32(&r) : NAN;
    sd_simplex_t s;
    if ((i > 0 && key <= prev) || !sd_simplex_from_key(key, &s)) {
      sd_tree_destroy(t);
      return BAD("%s: node %llu: bad or unsorted key %016llx", path, (unsigned long long)i,
                 (unsigned long long)key);
    }
    if ((nf & ~(uint32_t)KNOWN_FLAGS) || !(e == e) || isinf(e) || (isnan(a) ? 0 : isinf(a))) {
      sd_tree_destroy(t);
      return BAD("%s: node %llu: bad flags or error value", path, (unsigned long long)i);
    }
    prev = key;
    sd_node_t *n;
    sd_nodes_insert(t->nodes, key, &n, NULL); /* reserved: cannot fail */
    n->flags = nf;
    n->error = e;
    n->queries = q;
    if (t->aux) {
      float *v;
      sd_verts_insert(t->aux, key, &v, NULL);
      v[0] = a;
    }
  }
  prev = 0;
  for (uint64_t i = 0; i < nv; i++) {
    sd_key_t key = get_u64(&r);
    sd_coord_t x[SD_DIM];
    sd_vertex_from_key(key, x);
    int ok = (i == 0 || key > prev) && key != SD_KEY_NONE && sd_vertex_key(x) == key;
    for (int j = 0; j < SD_DIM; j++)
      ok = ok && x[j] <= SD_N;
    float *v = NULL;
    if (ok)
      sd_verts_insert(t->verts, key, &v, NULL);
    for (uint32_t c = 0; c < channels; c++) {
      float f = get_f32(&r);
      ok = ok && isfinite(f);
      if (ok)
        v[c] = f;
    }
    if (!ok) {
      sd_tree_destroy(t);
      return BAD("%s: vertex %llu: bad key or value", path, (unsigned long long)i);
    }
    prev = key;
  }
  t->filter_stale = 1; /* the vertices went in by the public insert */
  st = sd_tree_check(t, why, sizeof why);
  if (st != SD_OK) {
    sd_tree_destroy(t);
    return BAD("%s: inconsistent tree: %s", path, why);
  }
  *out = t;
  return SD_OK;
#undef BAD
}

/* pread all n bytes at off; 0, or -1 with errno (EIO for a file that shrank). */
static int
read_at(int fd, unsigned char *buf, size_t n, uint64_t off)
{
  while (n > 0) {
    const ssize_t k = pread(fd, buf, n, (off_t)off);
    if (k < 0) {
      if (errno == EINTR)
        continue;
      return -1;
    }
    if (k == 0) {
      errno = EIO;
      return -1;
    }
    buf += k;
    n -= (size_t)k;
    off += (uint64_t)k;
  }
  return 0;
}

sd_status_t
sd_tree_load(const char *path, const sd_tree_params_t *p, sd_tree_t **out, char *err,
             size_t errlen)
{
  if (!out)
    return sd__fail(err, errlen, SD_ERR_INVALID_ARGUMENT, "no place for the tree (out is NULL)");
  *out = NULL;
  if (!path)
    return sd__fail(err, errlen, SD_ERR_INVALID_ARGUMENT, "no file name");
  if (p && p->alloc && (!p->alloc->alloc || !p->alloc->free))
    return sd__fail(err, errlen, SD_ERR_INVALID_ARGUMENT,
                    "the allocator lacks its alloc or free function");
  const sd_allocator_t *a = p && p->alloc ? p->alloc : sd_allocator_default();
  /* O_NONBLOCK: opening a FIFO must not wait for a writer; it is refused just below */
  const int fd = open(path, O_RDONLY | O_NONBLOCK | O_CLOEXEC);
  if (fd < 0)
    return sd__fail(err, errlen, SD_ERR_IO, "cannot open %s: %s", path, strerror(errno));
  struct stat sb;
  if (fstat(fd, &sb) != 0 || !S_ISREG(sb.st_mode)) {
    const int fst = errno;
    sd_status_t st = sd__fail(err, errlen, SD_ERR_IO, "%s is %s, not a regular file", path,
                              fstat(fd, &sb) == 0 ? file_kind(sb.st_mode) : strerror(fst));
    close(fd);
    return st;
  }
  if ((uint64_t)sb.st_size > DUMP_MAX_BYTES) {
    close(fd);
    return sd__fail(err, errlen, SD_ERR_LIMIT, "%s is too large for a dump", path);
  }
  const uint64_t size = (uint64_t)sb.st_size;
  /* the header first: its counts must account for the file's size exactly */
  unsigned char head[8 + 16 + 8 * 2 * SD_DIM + 4 * SD_MAX_CHANNELS + 64 + 128];
  const size_t hmax = header_bytes(SD_MAX_CHANNELS);
  const size_t hn = size < hmax ? (size_t)size : hmax;
  uint32_t channels, flags;
  sd_status_t st;
  if (hn > sizeof head || read_at(fd, head, hn, 0) != 0) {
    st = sd__fail(err, errlen, SD_ERR_IO, "cannot read %s: %s", path, strerror(errno));
    close(fd);
    return st;
  }
  st = check_layout(head, hn, size, path, &channels, &flags, err, errlen);
  if (st != SD_OK) {
    close(fd);
    return st;
  }
  /* then the checksum, streamed: a damaged file is refused without holding it in memory */
  const size_t chunk = 1 << 16;
  unsigned char *buf = sd__alloc(a, chunk);
  if (!buf) {
    close(fd);
    return sd__fail(err, errlen, SD_ERR_OUT_OF_MEMORY, "out of memory reading %s", path);
  }
  uint64_t h = FNV_START, sum = 0;
  int rd = 0;
  for (uint64_t off = 0; off < size - 8 && rd == 0; off += chunk) {
    const size_t k = size - 8 - off < chunk ? (size_t)(size - 8 - off) : chunk;
    rd = read_at(fd, buf, k, off);
    if (rd == 0)
      h = fnv1a_more(h, buf, k);
  }
  if (rd == 0)
    rd = read_at(fd, buf, 8, size - 8);
  if (rd == 0)
    for (int i = 0; i < 8; i++)
      sum |= (uint64_t)buf[i] << (8 * i);
  sd__free(a, buf, chunk);
  if (rd != 0) {
    st = sd__fail(err, errlen, SD_ERR_IO, "cannot read %s: %s", path, strerror(errno));
    close(fd);
    return st;
  }
  if (sum != h) {
    close(fd);
    return sd__fail(err, errlen, SD_ERR_FORMAT, "%s: checksum mismatch (the file is damaged)",
                    path);
  }
  /* the whole file, then every field (sd__tree_load_bytes checks all of it again: the file may
   * have changed in between) */
  unsigned char *data = sd__alloc(a, (size_t)size);
  if (!data) {
    close(fd);
    return sd__fail(err, errlen, SD_ERR_OUT_OF_MEMORY, "out of memory reading %s", path);
  }
  if (read_at(fd, data, (size_t)size, 0) != 0)
    st = sd__fail(err, errlen, SD_ERR_IO, "cannot read %s: %s", path, strerror(errno));
  else
    st = sd__tree_load_bytes(data, (size_t)size, path, p, out, err, errlen);
  close(fd);
  sd__free(a, data, (size_t)size);
  return st;
}
