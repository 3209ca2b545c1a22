/* dump.c: the tree dump format (docs/dump-format.md): writing, and loading with full validation.
 *
 * A dump is one little-endian byte string: a fixed header (magic, version, dimension, channels,
 * the tree's parameters and counters), the tree, and an FNV-1a 64-bit checksum of everything
 * before it. Version 2 (written) stores the hierarchy as one bit per node in preorder from the
 * roots, so keys, parents and children are implicit; then the payloads of the nodes that have
 * one, and the vertex values in the order the preorder walk meets the vertices, without keys.
 * Version 1 (still read; written only for tests) stores keyed node and vertex records sorted by
 * key. Either way the bytes are a function of the tree alone, so dump -> load -> dump is
 * byte-identical. The loader checks the size against the counts before allocating anything, the
 * checksum before parsing, and every field and the hierarchy's invariants after.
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
#define DUMP_V1 1u
#define DUMP_V2 2u
#define DUMP_HAS_AUX 1u
#define DUMP_MAX_BYTES ((uint64_t)1 << 36) /* 64 GiB: beyond this a file is refused outright */
#define KNOWN_FLAGS                                                                                \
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
  if (b->failed || n == 0)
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

/* Size of the header, which depends only on the dimension, the channel count and the version. */
static size_t
header_bytes(int channels, uint32_t version)
{
  return 8 + 4 * 4                       /* magic, version, dim, channels, flags */
         + 8 * 2 * SD_DIM                /* domain */
         + 4 * (size_t)channels          /* weights */
         + 4 + 8 + 4 + 8 + 4 + 4 + 4     /* distance .. error measure */
         + 8 * 8                         /* counters */
         + (version == DUMP_V1 ? 8 + 8   /* node and vertex counts */
                               : 4 * 8); /* nodes, vertices, extra vertices, payload bytes */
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
  return S_ISDIR(m)    ? "a directory"
         : S_ISFIFO(m) ? "a FIFO"
         : S_ISCHR(m)  ? "a character device"
         : S_ISBLK(m)  ? "a block device"
         : S_ISSOCK(m) ? "a socket"
                       : "not a regular file";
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
    return errno == ENOENT
               ? SD_OK
               : sd__fail(err, errlen, SD_ERR_IO, "cannot write %s: %s", path, strerror(errno));
  if (S_ISLNK(sb.st_mode)) {
    if (stat(path, &sb) != 0)
      return sd__fail(err, errlen, SD_ERR_IO,
                      "cannot write %s: a symbolic link to nothing usable (%s)", path,
                      strerror(errno));
    if (!S_ISREG(sb.st_mode))
      return sd__fail(err, errlen, SD_ERR_IO,
                      "cannot write %s: it links to %s, not a regular file (refusing to write "
                      "through it)",
                      path, file_kind(sb.st_mode));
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

/* ---- the preorder walk of version 2 --------------------------------------------------------- */

/* Node payload flags of version 2: which fields follow, and the node's own flags (the same bits
 * as SD_NODE_*; refined is the structure's bit, and bit 7 is reserved). */
#define PAY_ERROR 0x01u   /* f32 e(S) follows */
#define PAY_QUERIES 0x10u /* varint query count follows */
#define PAY_AUX 0x40u     /* f32 aux follows */
#define PAY_NODE (SD_NODE_FINAL | SD_NODE_DEPTH_STOP | SD_NODE_CRACKED | SD_NODE_RES_STOP)
#define PAY_KNOWN (PAY_ERROR | PAY_QUERIES | PAY_AUX | PAY_NODE)
#if (PAY_NODE & (PAY_ERROR | PAY_QUERIES | PAY_AUX | 0x80u)) != 0
#error "the node flags must not meet the payload's own bits"
#endif
#define CUBE_CORNERS (1 << SD_DIM)

/* The nodes in the order of a version-2 dump: the roots by id, each followed by its subtrees,
 * child 0's before child 1's (preorder). Pop a node; if it is refined, push its children. The
 * stack holds at most one pending sibling per level, and the two children of the deepest. */
typedef struct {
  int root, sp;
  sd_simplex_t stack[SD_MAX_LEVEL + 2];
} walk_t;

static int
walk_pop(walk_t *w, sd_simplex_t *s)
{
  if (w->sp > 0) {
    *s = w->stack[--w->sp];
    return 1;
  }
  if (w->root >= SD_ROOTS)
    return 0;
  sd_simplex_root(w->root++, s);
  return 1;
}

/* s is refined and above SD_MAX_LEVEL (the caller checked): its children cannot fail. */
static void
walk_push_children(walk_t *w, const sd_simplex_t *s)
{
  sd_simplex_child(s, 1, &w->stack[w->sp]);
  sd_simplex_child(s, 0, &w->stack[w->sp + 1]);
  w->sp += 2;
}

/* Corner c of the root cube (bit j of c: axis j at SD_N). */
static void
cube_corner(int c, sd_coord_t x[SD_DIM])
{
  for (int j = 0; j < SD_DIM; j++)
    x[j] = (c >> j & 1) ? SD_N : 0;
}

static sd_key_t
split_key(const sd_simplex_t *s)
{
  sd_coord_t z[SD_DIM];
  sd_simplex_split_vertex(s, z);
  return sd_vertex_key(z);
}

static uint32_t
f32_bits(float f)
{
  uint32_t v;
  memcpy(&v, &f, 4);
  return v;
}

/* What an absent field stands for: e(S) not evaluated, and the aux value sd_tree_node_aux gives
 * for a node without one (the quiet NaN 0x7fc00000). */
#define NO_ERROR_BITS f32_bits(-1.0f)
#define NO_AUX_BITS f32_bits(NAN)

static void
put_varint(wbuf_t *b, uint64_t v)
{
  unsigned char c[10];
  int n = 0;
  do {
    c[n] = (unsigned char)(v & 0x7f);
    v >>= 7;
    if (v)
      c[n] |= 0x80;
    n++;
  } while (v);
  put(b, c, (size_t)n);
}

/* ---- dumping ------------------------------------------------------------------------------- */

#define OOM_WRITING() sd__fail(err, errlen, SD_ERR_OUT_OF_MEMORY, "out of memory writing %s", path)

static void
put_header(wbuf_t *b, const sd_tree_t *t, uint32_t version, int has_aux)
{
  const sd_tree_params_t *p = &t->p;
  put(b, DUMP_MAGIC, 8);
  put_u32(b, version);
  put_u32(b, SD_DIM);
  put_u32(b, (uint32_t)p->channels);
  put_u32(b, has_aux ? DUMP_HAS_AUX : 0);
  for (int j = 0; j < SD_DIM; j++)
    put_f64(b, p->domain_lo[j]);
  for (int j = 0; j < SD_DIM; j++)
    put_f64(b, p->domain_hi[j]);
  for (int c = 0; c < p->channels; c++)
    put_f32(b, p->weights[c]);
  put_u32(b, (uint32_t)p->distance);
  put_f64(b, p->threshold);
  put_u32(b, (uint32_t)p->max_depth);
  put_f64(b, p->min_cell);
  put_u32(b, (uint32_t)p->mode);
  put_u32(b, (uint32_t)p->ondemand_test);
  put_u32(b, (uint32_t)p->error_measure);
  put_u64(b, t->samples);
  put_u64(b, t->vertex_samples);
  put_u64(b, t->queries);
  put_u64(b, t->interpolated);
  put_u64(b, t->depth_answers);
  put_u64(b, t->hanging_answers);
  put_u64(b, t->bisections);
  put_u64(b, t->prunes);
}

/* The node's aux value, refused (as the loader refuses it) when infinite; so is an e(S) that is
 * not finite. */
static sd_status_t
node_aux(const sd_node_t *n, sd_node_aux_fn aux, void *user, float *a, const char *path, char *err,
         size_t errlen)
{
  *a = aux ? aux(user, n) : 0.0f;
  if (!isfinite(n->error) || isinf(*a))
    return sd__fail(err, errlen, SD_ERR_INVALID_ARGUMENT,
                    "%s: node %016llx has an infinite %s (only finite values, or NaN for an "
                    "unknown aux, can be stored)",
                    path, (unsigned long long)n->key, isinf(*a) ? "aux value" : "error");
  return SD_OK;
}

/* The values of the vertex with this key, refused when missing or not sampled. */
static sd_status_t
vertex_out(const sd_tree_t *t, sd_key_t key, const float **out, const char *path, char *err,
           size_t errlen)
{
  const float *v = sd_verts_find(t->verts, key);
  *out = v;
  if (!v)
    return sd__fail(err, errlen, SD_ERR_INVALID_ARGUMENT,
                    "%s: vertex %016llx of the hierarchy is not stored (not a valid tree)", path,
                    (unsigned long long)key);
  for (int c = 0; c < t->p.channels; c++)
    if (!isfinite(v[c]))
      return sd__fail(err, errlen, SD_ERR_INVALID_ARGUMENT,
                      "%s: vertex %016llx has no sample (one failed, or a query is running): "
                      "query the tree again, which samples it, before dumping",
                      path, (unsigned long long)key);
  return SD_OK;
}

static void
put_values(wbuf_t *b, const float *v, int channels)
{
  for (int c = 0; c < channels; c++)
    put_f32(b, v[c]);
}

/* Version 1: the counts, then keyed node and vertex records sorted by key. */
static sd_status_t
dump_v1(const sd_tree_t *t, const char *path, sd_node_aux_fn aux, void *user, wbuf_t *b, char *err,
        size_t errlen)
{
  sd_status_t st = SD_OK;
  const size_t nn = sd_nodes_count(t->nodes), nv = sd_verts_count(t->verts);
  sd_key_t *nk = sd__alloc(&t->alloc, (nn + 1) * sizeof *nk);
  sd_key_t *vk = sd__alloc(&t->alloc, (nv + 1) * sizeof *vk);
  if (!nk || !vk) {
    st = OOM_WRITING();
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
  put_u64(b, nn);
  put_u64(b, nv);
  for (i = 0; i < nn && st == SD_OK; i++) {
    n = sd_nodes_find(t->nodes, nk[i]);
    float a;
    st = node_aux(n, aux, user, &a, path, err, errlen);
    put_u64(b, n->key);
    put_u32(b, n->flags & KNOWN_FLAGS);
    put_f32(b, n->error);
    put_u32(b, n->queries);
    if (aux)
      put_f32(b, a);
  }
  for (i = 0; i < nv && st == SD_OK; i++) {
    const float *v;
    st = vertex_out(t, vk[i], &v, path, err, errlen);
    put_u64(b, vk[i]);
    if (st == SD_OK)
      put_values(b, v, t->p.channels);
  }
done:
  sd__free(&t->alloc, nk, (nn + 1) * sizeof *nk);
  sd__free(&t->alloc, vk, (nv + 1) * sizeof *vk);
  return st;
}

/* The stored vertices that are no vertex of a node (not in seen), sorted, as keyed records. No
 * tree libsd builds has any (a prune sweeps what no leaf uses); a loaded version-1 file may. */
static sd_status_t
put_extras(const sd_tree_t *t, const sd_verts_t *seen, wbuf_t *b, uint64_t *count, const char *path,
           char *err, size_t errlen)
{
  const size_t nv = sd_verts_count(t->verts), nx = nv - sd_verts_count(seen);
  *count = nx;
  if (nx == 0)
    return SD_OK;
  sd_key_t *xk = sd__alloc(&t->alloc, nx * sizeof *xk);
  if (!xk)
    return OOM_WRITING();
  size_t cur = 0, i = 0;
  sd_key_t key;
  while (sd_verts_next(t->verts, &cur, &key) != NULL)
    if (!sd_verts_find(seen, key) && i < nx)
      xk[i++] = key;
  qsort(xk, i, sizeof *xk, cmp_key);
  sd_status_t st = SD_OK;
  for (size_t k = 0; k < i && st == SD_OK; k++) {
    const float *v;
    st = vertex_out(t, xk[k], &v, path, err, errlen);
    put_u64(b, xk[k]);
    if (st == SD_OK)
      put_values(b, v, t->p.channels);
  }
  sd__free(&t->alloc, xk, nx * sizeof *xk);
  return st;
}

/* A vertex met by the walk: its values go out the first time only. */
static sd_status_t
meet_vertex(const sd_tree_t *t, sd_verts_t *seen, sd_key_t key, wbuf_t *vals, const char *path,
            char *err, size_t errlen)
{
  float *mark;
  int created;
  if (sd_verts_insert(seen, key, &mark, &created) != SD_OK)
    return OOM_WRITING();
  if (!created)
    return SD_OK;
  const float *v;
  sd_status_t st = vertex_out(t, key, &v, path, err, errlen);
  if (st == SD_OK)
    put_values(vals, v, t->p.channels);
  return st;
}

/* Version 2: the counts, the structure bits, the payloads, the walk's vertex values, the extra
 * vertices (docs/dump-format.md). */
static sd_status_t
dump_v2(const sd_tree_t *t, const char *path, sd_node_aux_fn aux, void *user, wbuf_t *b, char *err,
        size_t errlen)
{
  const size_t nn = sd_nodes_count(t->nodes), nv = sd_verts_count(t->verts);
  const size_t sbytes = (nn + 7) / 8;
  const uint32_t no_aux = NO_AUX_BITS, no_error = NO_ERROR_BITS;
  wbuf_t pay = {NULL, 0, 0, &t->alloc, 0}, vals = pay, extra = pay;
  sd_verts_t *seen = NULL;
  sd_status_t st = SD_OK;
  unsigned char *bits = sd__alloc(&t->alloc, sbytes + 1);
  if (!bits || sd_verts_new(1, nv + 1, &t->alloc, &seen) != SD_OK) {
    st = OOM_WRITING();
    goto done;
  }
  memset(bits, 0, sbytes + 1);
  for (int c = 0; c < CUBE_CORNERS && st == SD_OK; c++) {
    sd_coord_t x[SD_DIM];
    cube_corner(c, x);
    st = meet_vertex(t, seen, sd_vertex_key(x), &vals, path, err, errlen);
  }
  walk_t w;
  w.root = w.sp = 0;
  sd_simplex_t s;
  uint64_t i = 0, next = 0; /* next: the first node index the next payload's gap counts from */
  while (st == SD_OK && walk_pop(&w, &s)) {
    const sd_node_t *n = sd_nodes_find(t->nodes, sd_simplex_key(&s));
    if (!n || i >= nn) {
      st = sd__fail(err, errlen, SD_ERR_INVALID_ARGUMENT,
                    "%s: a refined node lacks a child (not a valid tree)", path);
      break;
    }
    float a;
    st = node_aux(n, aux, user, &a, path, err, errlen);
    const uint32_t refined = n->flags & SD_NODE_REFINED;
    unsigned f = n->flags & PAY_NODE;
    if (f32_bits(n->error) != no_error)
      f |= PAY_ERROR;
    if (n->queries)
      f |= PAY_QUERIES;
    if (aux && f32_bits(a) != no_aux)
      f |= PAY_AUX;
    if (f) {
      const unsigned char fb = (unsigned char)f;
      put_varint(&pay, i - next);
      put(&pay, &fb, 1);
      if (f & PAY_ERROR)
        put_f32(&pay, n->error);
      if (f & PAY_QUERIES)
        put_varint(&pay, n->queries);
      if (f & PAY_AUX)
        put_f32(&pay, a);
      next = i + 1;
    }
    if (refined) {
      if (s.level >= SD_MAX_LEVEL) {
        st = sd__fail(err, errlen, SD_ERR_INVALID_ARGUMENT,
                      "%s: a refined node at the deepest level (not a valid tree)", path);
        break;
      }
      bits[i / 8] |= (unsigned char)(1u << (i % 8));
      walk_push_children(&w, &s);
      if (st == SD_OK)
        st = meet_vertex(t, seen, split_key(&s), &vals, path, err, errlen);
    }
    i++;
  }
  if (st == SD_OK && i != nn)
    st = sd__fail(err, errlen, SD_ERR_INVALID_ARGUMENT,
                  "%s: %llu nodes lie outside the hierarchy of the roots (not a valid tree)", path,
                  (unsigned long long)(nn - i));
  uint64_t nx = 0;
  if (st == SD_OK)
    st = put_extras(t, seen, &extra, &nx, path, err, errlen);
  if (st != SD_OK)
    goto done;
  put_u64(b, nn);
  put_u64(b, nv);
  put_u64(b, nx);
  put_u64(b, pay.n);
  put(b, bits, sbytes);
  put(b, pay.p, pay.n);
  put(b, vals.p, vals.n);
  put(b, extra.p, extra.n);
  if (pay.failed || vals.failed || extra.failed)
    st = OOM_WRITING();
done:
  if (bits)
    sd__free(&t->alloc, bits, sbytes + 1);
  sd_verts_destroy(seen);
  sd__free(&t->alloc, pay.p, pay.cap);
  sd__free(&t->alloc, vals.p, vals.cap);
  sd__free(&t->alloc, extra.p, extra.cap);
  return st;
}

sd_status_t
sd__tree_dump_version(const sd_tree_t *t, const char *path, sd_node_aux_fn aux, void *user,
                      uint32_t version, unsigned char **out, size_t *out_n, size_t *out_cap,
                      char *err, size_t errlen)
{
  *out = NULL;
  *out_n = *out_cap = 0;
  if (version != DUMP_V1 && version != DUMP_V2)
    return sd__fail(err, errlen, SD_ERR_INVALID_ARGUMENT, "%s: no dump version %u", path, version);
  sd__tree_settle(t); /* the counters and counts of every thread's stripe */
  wbuf_t b = {NULL, 0, 0, &t->alloc, 0};
  put_header(&b, t, version, aux != NULL);
  sd_status_t st = version == DUMP_V1 ? dump_v1(t, path, aux, user, &b, err, errlen)
                                      : dump_v2(t, path, aux, user, &b, err, errlen);
  if (st == SD_OK && !b.failed)
    put_u64(&b, fnv1a(b.p, b.n));
  if (st == SD_OK && b.failed)
    st = OOM_WRITING();
  if (st != SD_OK) {
    if (b.p)
      sd__free(&t->alloc, b.p, b.cap);
    return st;
  }
  *out = b.p;
  *out_n = b.n;
  *out_cap = b.cap;
  return SD_OK;
}

sd_status_t
sd__tree_dump_bytes(const sd_tree_t *t, const char *path, sd_node_aux_fn aux, void *user,
                    unsigned char **out, size_t *out_n, size_t *out_cap, char *err, size_t errlen)
{
  return sd__tree_dump_version(t, path, aux, user, DUMP_V2, out, out_n, out_cap, err, errlen);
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

/* ---- loading --------------------------------------------------------------------------------- */

/* A format error: every loader's message names the file and the problem. */
#define BAD(...) sd__fail(err, errlen, SD_ERR_FORMAT, __VA_ARGS__)

/* What the header says about the file's layout. */
typedef struct {
  uint32_t version, channels, flags;
  size_t hb;             /* header bytes */
  uint64_t nodes, verts; /* counts */
  uint64_t extra, pay;   /* version 2: extra vertices, payload bytes */
} layout_t;

/* The layout checks, before anything is allocated: magic, version, dimension, channels and
 * flags, then the counts against the file's size, which they must account for exactly. data
 * holds the first avail bytes of a file of size bytes (avail >= the header when the file is that
 * long). */
static sd_status_t
check_layout(const unsigned char *data, size_t avail, uint64_t size, const char *path, layout_t *L,
             char *err, size_t errlen)
{
  rbuf_t r = {data, avail, 0};
  if (size < 8 + 16 || avail < 8 + 16 || memcmp(data, DUMP_MAGIC, 8) != 0)
    return BAD("%s: not an sd-tree dump (bad magic)", path);
  r.at = 8;
  L->version = get_u32(&r);
  const uint32_t dim = get_u32(&r);
  L->channels = get_u32(&r);
  L->flags = get_u32(&r);
  if (L->version != DUMP_V1 && L->version != DUMP_V2)
    return BAD("%s: dump version %u, this libsd reads versions %u and %u", path, L->version,
               DUMP_V1, DUMP_V2);
  if (dim != SD_DIM)
    return BAD("%s: a %u-dimensional tree, this libsd is %d-dimensional", path, dim, SD_DIM);
  if (L->channels < 1 || L->channels > SD_MAX_CHANNELS)
    return BAD("%s: %u channels (1..%d allowed)", path, L->channels, SD_MAX_CHANNELS);
  if (L->flags & ~DUMP_HAS_AUX)
    return BAD("%s: unknown flags %#x", path, L->flags);
  const size_t hb = header_bytes((int)L->channels, L->version);
  L->hb = hb;
  if (size < hb + 8 || avail < hb)
    return BAD("%s: truncated header (%llu bytes)", path, (unsigned long long)size);
  const uint64_t body = size - hb - 8, vrec = 4 * (uint64_t)L->channels;
  if (L->version == DUMP_V1) {
    rbuf_t rc = {data, avail, hb - 16};
    L->nodes = get_u64(&rc);
    L->verts = get_u64(&rc);
    L->extra = L->pay = 0;
    const uint64_t node_rec = 8 + 4 + 4 + 4 + ((L->flags & DUMP_HAS_AUX) ? 4 : 0);
    const uint64_t nn = L->nodes, nv = L->verts;
    if (nn > body / node_rec || nv > body / (8 + vrec) || nn * node_rec + nv * (8 + vrec) != body)
      return BAD("%s: truncated or padded (%llu bytes for %llu nodes and %llu vertices)", path,
                 (unsigned long long)size, (unsigned long long)nn, (unsigned long long)nv);
    return SD_OK;
  }
  rbuf_t rc = {data, avail, hb - 32};
  L->nodes = get_u64(&rc);
  L->verts = get_u64(&rc);
  L->extra = get_u64(&rc);
  L->pay = get_u64(&rc);
  const uint64_t nn = L->nodes, nv = L->verts, nx = L->extra, np = L->pay;
  /* each bounded first, so that the sum cannot wrap */
  if (nn > 8 * body || nv > body / vrec || nx > nv || np > body ||
      (nn + 7) / 8 + np + nv * vrec + nx * 8 != body)
    return BAD("%s: truncated or padded (%llu bytes for %llu nodes, %llu vertices of which %llu "
               "extra, and %llu bytes of payloads)",
               path, (unsigned long long)size, (unsigned long long)nn, (unsigned long long)nv,
               (unsigned long long)nx, (unsigned long long)np);
  return SD_OK;
}

/* The parameters and counters of the header (after magic, version, dimension, channels and
 * flags) into a new tree, whose parameters sd__tree_alloc checks. */
static sd_status_t
read_header(rbuf_t *r, const layout_t *L, const sd_tree_params_t *user, const char *path,
            sd_tree_t **out, char *err, size_t errlen)
{
  sd_tree_params_t p;
  if (user)
    p = *user;
  else
    sd_tree_params_init(&p);
  p.channels = (int)L->channels;
  for (int j = 0; j < SD_DIM; j++)
    p.domain_lo[j] = get_f64(r);
  for (int j = 0; j < SD_DIM; j++)
    p.domain_hi[j] = get_f64(r);
  for (uint32_t c = 0; c < L->channels; c++)
    p.weights[c] = get_f32(r);
  p.distance = (sd_distance_t)get_u32(r);
  p.threshold = get_f64(r);
  p.max_depth = (int)get_u32(r);
  p.min_cell = get_f64(r);
  p.mode = (sd_refine_mode_t)get_u32(r);
  p.ondemand_test = (sd_ondemand_test_t)get_u32(r);
  p.error_measure = (sd_error_measure_t)get_u32(r);
  uint64_t counters[8];
  for (int i = 0; i < 8; i++)
    counters[i] = get_u64(r);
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
  *out = t;
  return SD_OK;
}

/* A vertex key of the lattice: each axis in [0, SD_N], the unused bits zero. */
static int
vertex_key_ok(sd_key_t key)
{
  sd_coord_t x[SD_DIM];
  sd_vertex_from_key(key, x);
  int ok = key != SD_KEY_NONE && sd_vertex_key(x) == key;
  for (int j = 0; j < SD_DIM; j++)
    ok = ok && x[j] <= SD_N;
  return ok;
}

/* K finite floats from r into v (which may be NULL: checked only); 0 if one is not finite. */
static int
get_values(rbuf_t *r, float *v, uint32_t channels)
{
  int ok = 1;
  for (uint32_t c = 0; c < channels; c++) {
    const float f = get_f32(r);
    ok = ok && isfinite(f);
    if (v)
      v[c] = f;
  }
  return ok;
}

static sd_status_t
load_v1(sd_tree_t *t, rbuf_t *r, const layout_t *L, const char *path, char *err, size_t errlen)
{
  const uint64_t nn = L->nodes, nv = L->verts;
  const uint32_t flags = L->flags, channels = L->channels;
  if (sd_nodes_reserve(t->nodes, (size_t)nn) != SD_OK ||
      sd_verts_reserve(t->verts, (size_t)nv) != SD_OK ||
      ((flags & DUMP_HAS_AUX) && (sd_verts_new(1, (size_t)nn, &t->alloc, &t->aux) != SD_OK)))
    return sd__fail(err, errlen, SD_ERR_OUT_OF_MEMORY, "%s: out of memory", path);
  sd_key_t prev = 0;
  for (uint64_t i = 0; i < nn; i++) {
    sd_key_t key = get_u64(r);
    uint32_t nf = get_u32(r);
    float e = get_f32(r);
    uint32_t q = get_u32(r);
    float a = (flags & DUMP_HAS_AUX) ? get_f32(r) : NAN;
    sd_simplex_t s;
    if ((i > 0 && key <= prev) || !sd_simplex_from_key(key, &s))
      return BAD("%s: node %llu: bad or unsorted key %016llx", path, (unsigned long long)i,
                 (unsigned long long)key);
    if ((nf & ~(uint32_t)KNOWN_FLAGS) || !(e == e) || isinf(e) || (isnan(a) ? 0 : isinf(a)))
      return BAD("%s: node %llu: bad flags or error value", path, (unsigned long long)i);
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
    sd_key_t key = get_u64(r);
    int ok = (i == 0 || key > prev) && vertex_key_ok(key);
    float *v = NULL;
    if (ok)
      sd_verts_insert(t->verts, key, &v, NULL);
    if (!get_values(r, v, channels) || !ok)
      return BAD("%s: vertex %llu: bad key or value", path, (unsigned long long)i);
    prev = key;
  }
  t->filter_stale = 1; /* the vertices went in by the public insert */
  char why[160];
  if (sd_tree_check(t, why, sizeof why) != SD_OK)
    return BAD("%s: inconsistent tree: %s", path, why);
  return SD_OK;
}

/* The structure of a version-2 dump, before anything is allocated for it: bits[0..nn-1] must
 * describe exactly SD_ROOTS complete trees in preorder (a 1 is a refined node, followed by its
 * two subtrees), refine nothing at SD_MAX_LEVEL, and leave the last byte's unused bits zero.
 * NULL, or what is wrong. */
static const char *
check_structure(const unsigned char *bits, uint64_t nn)
{
  int8_t stack[SD_MAX_LEVEL + 2];
  uint64_t i = 0;
  for (int root = 0; root < SD_ROOTS; root++) {
    int sp = 0;
    stack[sp++] = 0;
    while (sp > 0) {
      const int level = stack[--sp];
      if (i >= nn)
        return "the structure ends inside a tree (fewer nodes than it needs)";
      if (bits[i / 8] >> (i % 8) & 1) {
        if (level >= SD_MAX_LEVEL)
          return "a refined node at the deepest level";
        stack[sp++] = (int8_t)(level + 1);
        stack[sp++] = (int8_t)(level + 1);
      }
      i++;
    }
  }
  if (i != nn)
    return "the structure has more nodes than the trees of the roots";
  if (nn % 8 && bits[nn / 8] >> (nn % 8))
    return "unused bits of the structure are set";
  return NULL;
}

/* An unsigned LEB128 number of r below end, in its shortest form and below 2^64; 0 otherwise. */
static int
get_varint(rbuf_t *r, size_t end, uint64_t *out)
{
  uint64_t v = 0;
  for (int k = 0; k < 10; k++) {
    if (r->at >= end)
      return 0;
    const unsigned c = r->p[r->at++];
    if (k == 9 && c > 1)
      return 0;
    v |= (uint64_t)(c & 0x7f) << (7 * k);
    if (!(c & 0x80)) {
      *out = v;
      return c != 0 || k == 0; /* a last byte 0 after others: not the shortest form */
    }
  }
  return 0;
}

static const char no_memory[] = "out of memory";

/* The payload record of node n (flags set from the structure already) from r below end. NULL, or
 * what is wrong (no_memory: the aux table could not grow). */
static const char *
get_payload(sd_tree_t *t, rbuf_t *r, size_t end, sd_node_t *n, int has_aux)
{
  if (r->at >= end)
    return "a payload runs past its section";
  const unsigned f = r->p[r->at++];
  if (f == 0 || (f & ~PAY_KNOWN) || ((f & PAY_AUX) && !has_aux))
    return "bad payload flags";
  if ((n->flags & SD_NODE_REFINED) && (f & (SD_NODE_FINAL | SD_NODE_DEPTH_STOP)))
    return "a refined node flagged final";
  n->flags |= f & PAY_NODE;
  if (f & PAY_ERROR) {
    if (end - r->at < 4)
      return "a payload runs past its section";
    const float e = get_f32(r);
    if (!isfinite(e) || f32_bits(e) == NO_ERROR_BITS)
      return "an e(S) not finite, or stored though it is the default";
    n->error = e;
  }
  if (f & PAY_QUERIES) {
    uint64_t q;
    if (!get_varint(r, end, &q) || q == 0 || q > UINT32_MAX)
      return "a bad query count";
    n->queries = (uint32_t)q;
  }
  if (f & PAY_AUX) {
    if (end - r->at < 4)
      return "a payload runs past its section";
    const float a = get_f32(r);
    if (isinf(a) || f32_bits(a) == NO_AUX_BITS)
      return "an aux value infinite, or stored though it is the default";
    float *v;
    if ((!t->aux && sd_verts_new(1, 64, &t->alloc, &t->aux) != SD_OK) ||
        sd_verts_insert(t->aux, n->key, &v, NULL) != SD_OK)
      return no_memory;
    v[0] = a;
  }
  return NULL;
}

/* The termination rule a final leaf s must meet (as sd_tree_check states it). */
static int
final_ok(const sd_tree_t *t, const sd_node_t *n, const sd_simplex_t *s)
{
  const int depth_stop = (n->flags & SD_NODE_DEPTH_STOP) != 0;
  const int res_stop = (n->flags & SD_NODE_RES_STOP) != 0;
  const int ok_error = n->error >= 0.0f && (double)n->error <= t->p.threshold;
  const int ok_depth = s->level >= t->p.max_depth || s->level >= SD_MAX_LEVEL;
  return (ok_error || (depth_stop && ok_depth) || res_stop) &&
         !(depth_stop && !ok_depth && !res_stop);
}

/* The vertex with this key, new or not; a new one takes the next values of r (one of left). 1
 * when done, 0 for a bad value, -1 when no values are left. */
static int
take_vertex(sd_tree_t *t, sd_key_t key, rbuf_t *r, uint64_t *left, uint32_t channels)
{
  float *v;
  int created;
  sd_verts_insert(t->verts, key, &v, &created); /* reserved: cannot fail */
  if (!created)
    return 1;
  if (*left == 0)
    return -1;
  --*left;
  return get_values(r, v, channels);
}

static sd_status_t
load_v2(sd_tree_t *t, const unsigned char *data, size_t size, const layout_t *L, const char *path,
        char *err, size_t errlen)
{
  const uint64_t nn = L->nodes, nv = L->verts, nx = L->extra;
  const uint32_t K = L->channels;
  const unsigned char *bits = data + L->hb;
  const size_t p_at = L->hb + (size_t)((nn + 7) / 8), p_end = p_at + (size_t)L->pay;
  const size_t v_at = p_end, x_at = v_at + (size_t)((nv - nx) * 4 * K);
  const char *why = check_structure(bits, nn);
  if (why)
    return BAD("%s: %s", path, why);
  if (sd_nodes_reserve(t->nodes, (size_t)nn) != SD_OK ||
      sd_verts_reserve(t->verts, (size_t)nv + 1) != SD_OK)
    return sd__fail(err, errlen, SD_ERR_OUT_OF_MEMORY, "%s: out of memory", path);
  rbuf_t vr = {data, size, v_at}, pr = {data, size, p_at};
  uint64_t left = nv - nx;
  for (int c = 0; c < CUBE_CORNERS; c++) {
    sd_coord_t x[SD_DIM];
    cube_corner(c, x);
    const int got = take_vertex(t, sd_vertex_key(x), &vr, &left, K);
    if (got <= 0)
      return BAD("%s: %s", path,
                 got < 0 ? "fewer vertex values than the cube's corners"
                         : "a vertex value is not finite");
  }
  uint64_t next = UINT64_MAX, gap; /* the index of the next node with a payload */
  if (pr.at < p_end) {
    if (!get_varint(&pr, p_end, &gap) || gap >= nn)
      return BAD("%s: a bad payload gap", path);
    next = gap;
  }
  /* the walk in batches: their node slots are fetched together, so that filling a table larger
   * than the caches waits for the misses of a batch at once, not one after the other */
  enum { BATCH = 32 };
  sd_simplex_t bs[BATCH];
  sd_key_t bk[BATCH];
  const sd__table_t *nt = sd__nodes_ctable(t->nodes);
  walk_t w;
  w.root = w.sp = 0;
  uint64_t i = 0; /* exactly nn nodes: check_structure */
  for (int nb = 1; nb > 0;) {
    for (nb = 0; nb < BATCH && walk_pop(&w, &bs[nb]); nb++) {
      const uint64_t j = i + (uint64_t)nb;
      if (bits[j / 8] >> (j % 8) & 1)
        walk_push_children(&w, &bs[nb]);
      bk[nb] = sd_simplex_key(&bs[nb]);
      sd__table_prefetch(nt, bk[nb]);
    }
    for (int k = 0; k < nb; k++, i++) {
      const sd_simplex_t *s = &bs[k];
      sd_node_t *n;
      sd_nodes_insert(t->nodes, bk[k], &n, NULL); /* reserved: cannot fail */
      const int refined = bits[i / 8] >> (i % 8) & 1;
      n->flags = refined ? SD_NODE_REFINED : 0;
      if (i == next) {
        why = get_payload(t, &pr, p_end, n, L->flags & DUMP_HAS_AUX);
        if (why == no_memory)
          return sd__fail(err, errlen, SD_ERR_OUT_OF_MEMORY, "%s: out of memory", path);
        if (why)
          return BAD("%s: node %llu: %s", path, (unsigned long long)i, why);
        next = UINT64_MAX;
        if (pr.at < p_end) {
          if (!get_varint(&pr, p_end, &gap) || gap >= nn - i - 1)
            return BAD("%s: a bad payload gap after node %llu", path, (unsigned long long)i);
          next = i + 1 + gap;
        }
      }
      if (refined) {
        const int got = take_vertex(t, split_key(s), &vr, &left, K);
        if (got <= 0)
          return BAD("%s: %s", path,
                     got < 0 ? "more vertices in the hierarchy than values"
                             : "a vertex value is not finite");
      } else if ((n->flags & SD_NODE_FINAL) && !final_ok(t, n, s)) {
        return BAD("%s: inconsistent tree: final leaf %016llx at level %d breaks the "
                   "termination rule (e(S) = %g, threshold %g)",
                   path, (unsigned long long)n->key, s->level, (double)n->error, t->p.threshold);
      }
    }
  }
  if (left != 0)
    return BAD("%s: %llu vertex values more than the hierarchy has vertices", path,
               (unsigned long long)left);
  rbuf_t xr = {data, size, x_at};
  sd_key_t prev = 0;
  for (uint64_t k = 0; k < nx; k++) {
    const sd_key_t key = get_u64(&xr);
    float *v;
    int created = 0;
    if ((k > 0 && key <= prev) || !vertex_key_ok(key))
      return BAD("%s: extra vertex %llu: bad or unsorted key", path, (unsigned long long)k);
    sd_verts_insert(t->verts, key, &v, &created); /* reserved: cannot fail */
    if (!created)
      return BAD("%s: extra vertex %016llx is a vertex of the hierarchy", path,
                 (unsigned long long)key);
    if (!get_values(&xr, v, K))
      return BAD("%s: extra vertex %016llx: a value is not finite", path, (unsigned long long)key);
    prev = key;
  }
  /* the vertices went in by the public insert: rebuild the vertex filter, which the hanging
   * tests of the check below and of every later query read */
  t->filter_stale = 1;
  sd__tree_settle(t);
  if (t->p.mode == SD_REFINE_COMPATIBLE) {
    /* the one invariant the structure does not imply: no leaf has a hanging vertex */
    w.root = w.sp = 0;
    sd_simplex_t s;
    for (i = 0; walk_pop(&w, &s); i++) {
      if (bits[i / 8] >> (i % 8) & 1)
        walk_push_children(&w, &s);
      else if (sd_tree_has_hanging_vertex(t, &s))
        return BAD("%s: inconsistent tree: compatible tree has a hanging vertex on leaf %016llx "
                   "(level %d)",
                   path, (unsigned long long)sd_simplex_key(&s), s.level);
    }
  }
  return SD_OK;
}

sd_status_t
sd__tree_load_bytes(const unsigned char *data, size_t size, const char *path,
                    const sd_tree_params_t *user, sd_tree_t **out, char *err, size_t errlen)
{
  layout_t L;
  sd_status_t st = check_layout(data, size, size, path, &L, err, errlen);
  if (st != SD_OK)
    return st;
  rbuf_t rs = {data, size, size - 8};
  if (get_u64(&rs) != fnv1a(data, size - 8))
    return BAD("%s: checksum mismatch (the file is damaged)", path);
  rbuf_t r = {data, size, 8 + 16};
  sd_tree_t *t = NULL;
  st = read_header(&r, &L, user, path, &t, err, errlen);
  if (st != SD_OK)
    return st;
  r.at = L.hb; /* past the counts, read by check_layout */
  st = L.version == DUMP_V1 ? load_v1(t, &r, &L, path, err, errlen)
                            : load_v2(t, data, size, &L, path, err, errlen);
  if (st != SD_OK) {
    sd_tree_destroy(t);
    return st;
  }
  *out = t;
  return SD_OK;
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
sd_tree_load(const char *path, const sd_tree_params_t *p, sd_tree_t **out, char *err, size_t errlen)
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
  const size_t hmax = header_bytes(SD_MAX_CHANNELS, DUMP_V2);
  const size_t hn = size < hmax ? (size_t)size : hmax;
  layout_t L;
  sd_status_t st;
  if (hn > sizeof head || read_at(fd, head, hn, 0) != 0) {
    st = sd__fail(err, errlen, SD_ERR_IO, "cannot read %s: %s", path, strerror(errno));
    close(fd);
    return st;
  }
  st = check_layout(head, hn, size, path, &L, err, errlen);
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
#undef BAD
