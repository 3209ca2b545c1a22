/* kdtree.c: the adaptive kd-tree baseline (sd_kdtree.h; docs/libsd.md "The kd-tree baseline").
 *
 * Storage: one array of fixed-size node records; a split appends the two children next to each
 * other, so a node names its children by one index and the array only grows (indices stay valid
 * across reallocation, which the refinement loop relies on when it drops the lock). The cell's
 * sizes are not stored: they follow from the depth (the split axis at depth d is d mod SD_DIM).
 * Corner values live in the shared vertex table (sd_verts.h), keyed by lattice point.
 *
 * Invariant: every node's 2^SD_DIM corners are in the vertex table with their values before the
 * node is linked into the tree, so a reader never meets a cell it cannot interpolate. A split
 * inserts the new corners it is the first to need as *pending* (channel 0 NaN), samples them with
 * the lock dropped, stores them under the write lock again, and links the children once every
 * corner of the mid-plane has its value; a thread that needs a corner another thread is sampling
 * sleeps until it is stored (or dropped, when that sample failed: then it samples it itself). So
 * each point is sampled once, and samples of different threads run in parallel.
 */
#include "sd/sd_kdtree.h"
#include "sd/sd_verts.h"

#include <math.h>
#include <pthread.h>
#include <string.h>

#include "internal.h"
#include "params.h"

#define ATOMIC_ADD(p, v) __atomic_fetch_add((p), (v), __ATOMIC_RELAXED)
#define ATOMIC_LOAD(p) __atomic_load_n((p), __ATOMIC_RELAXED)

/* The flags a node can carry (a subset of sd_nodes.h's, so tools read both trees alike). */
#define KD_FLAGS (SD_NODE_FINAL | SD_NODE_DEPTH_STOP | SD_NODE_RES_STOP)

/* New corners of a split: the corners of the cell's mid-plane, 2^(SD_DIM-1). */
#define MID_CORNERS (SD_KDTREE_CORNERS / 2)

typedef struct {
  sd_coord_t lo[SD_DIM];
  uint32_t child; /* index of the lower child (the upper one is child + 1); 0 = a leaf */
  uint8_t depth;
  uint8_t flags; /* KD_FLAGS */
  uint16_t unused;
  float error;      /* vertex spread once computed, else -1 */
  uint32_t queries; /* answers given as a leaf (saturates) */
} kdnode_t;

struct sd_kdtree {
  sd_tree_params_t p;
  sd_allocator_t alloc;
  kdnode_t *nodes;
  size_t count, cap;
  sd_verts_t *verts;
  pthread_rwlock_t lock;
  sd__waiters_t waiters;   /* threads waiting for pending corners */
  sd__sampler_t *samplers; /* threads in the sampling callback now (re-entry is refused) */
  double scale[SD_DIM];    /* lattice units per domain unit */
  uint64_t epoch;          /* bumped whenever the write lock is taken: invalidates cursors */
  size_t peak_bytes;
  /* changed under the write lock */
  uint64_t samples, splits;
  /* changed under the read lock (atomic) */
  uint64_t queries, interpolated, depth_answers, cracked_answers, cursor_hits;
};

/* ---- cells --------------------------------------------------------------------------- */

void
sd_kdcell_sizes(int depth, sd_coord_t size[SD_DIM])
{
  if (!size)
    return;
  if (depth < 0 || depth > SD_KDTREE_MAX_DEPTH) {
    for (int j = 0; j < SD_DIM; j++)
      size[j] = 0; /* no cell has this depth */
    return;
  }
  const int q = depth / SD_DIM, r = depth % SD_DIM;
  for (int j = 0; j < SD_DIM; j++)
    size[j] = (sd_coord_t)SD_N >> (q + (j < r));
}

int
sd_kdcell_split_axis(int depth)
{
  return depth % SD_DIM;
}

/* Bit i of the path (the i-th split from the root): which half of its parent the cell is in. */
static int
path_bit(const sd_coord_t lo[SD_DIM], int i)
{
  return (int)(lo[i % SD_DIM] >> (SD_COORD_BITS - 1 - i / SD_DIM)) & 1;
}

sd_key_t
sd_kdcell_key(const sd_kdcell_t *c)
{
  if (!c || !sd_kdcell_is_valid(c))
    return SD_KEY_NONE;
  sd_key_t key = 1;
  for (int i = 0; i < c->depth; i++)
    key = key << 1 | (sd_key_t)path_bit(c->lo, i);
  return key;
}

int
sd_kdcell_from_key(sd_key_t key, sd_kdcell_t *out)
{
  if (!out || key == 0 || key == SD_KEY_NONE)
    return 0;
  int depth = 0;
  while ((key >> depth) > 1)
    depth++;
  if (depth > SD_KDTREE_MAX_DEPTH)
    return 0;
  out->depth = depth;
  for (int j = 0; j < SD_DIM; j++)
    out->lo[j] = 0;
  for (int i = 0; i < depth; i++)
    if (key >> (depth - 1 - i) & 1)
      out->lo[i % SD_DIM] |= (sd_coord_t)1 << (SD_COORD_BITS - 1 - i / SD_DIM);
  sd_kdcell_sizes(depth, out->size);
  return 1;
}

int
sd_kdcell_is_valid(const sd_kdcell_t *c)
{
  if (!c || c->depth < 0 || c->depth > SD_KDTREE_MAX_DEPTH)
    return 0;
  sd_coord_t size[SD_DIM];
  sd_kdcell_sizes(c->depth, size);
  for (int j = 0; j < SD_DIM; j++)
    if (c->size[j] != size[j] || c->lo[j] < 0 || c->lo[j] % size[j] != 0 ||
        c->lo[j] > SD_N - size[j])
      return 0;
  return 1;
}

static void
node_cell(const kdnode_t *n, sd_kdcell_t *c)
{
  c->depth = n->depth;
  memcpy(c->lo, n->lo, sizeof c->lo);
  sd_kdcell_sizes(n->depth, c->size);
}

/* Point p (lattice coordinates) in cell c, with the descent's rule: a point on a face between
 * two cells belongs to the upper one, and the cube's upper boundary to the cells at it. */
static int
cell_contains(const sd_kdcell_t *c, const double p[SD_DIM])
{
  for (int j = 0; j < SD_DIM; j++) {
    const sd_coord_t hi = c->lo[j] + c->size[j];
    if (!(p[j] >= (double)c->lo[j] && (p[j] < (double)hi || (hi == SD_N && p[j] == (double)SD_N))))
      return 0;
  }
  return 1;
}

/* The corner c of a cell: lo, plus size on the axes of c's bits. */
static void
corner(const sd_kdcell_t *cell, int c, sd_coord_t x[SD_DIM])
{
  for (int j = 0; j < SD_DIM; j++)
    x[j] = cell->lo[j] + ((c >> j & 1) ? cell->size[j] : 0);
}

/* ---- small helpers --------------------------------------------------------------------- */

void
sd_kdtree_to_domain(const sd_kdtree_t *t, const double p[SD_DIM], double x[SD_DIM])
{
  if (!t || !p || !x)
    return;
  sd__lattice_to_domain(&t->p, t->scale, p, x);
}

void
sd_kdtree_from_domain(const sd_kdtree_t *t, const double x[SD_DIM], double p[SD_DIM])
{
  if (!t || !x || !p)
    return;
  sd__domain_to_lattice(&t->p, t->scale, x, p);
}

static size_t
tree_bytes(const sd_kdtree_t *t)
{
  return sizeof *t + t->cap * sizeof *t->nodes + sd_verts_bytes(t->verts);
}

static void
note_peak(sd_kdtree_t *t)
{
  size_t b = tree_bytes(t);
  if (b > t->peak_bytes)
    t->peak_bytes = b;
}

/* Sample lattice point x into out; 0 on success (params.h: non-finite samples fail). */
static int
sample_at(const sd_kdtree_t *t, const sd_coord_t x[SD_DIM], float *out)
{
  double p[SD_DIM], d[SD_DIM];
  for (int j = 0; j < SD_DIM; j++)
    p[j] = (double)x[j];
  sd_kdtree_to_domain(t, p, d);
  return sd__params_sample(&t->p, d, out);
}

/* The values of cell's corners; 0 if one is missing (a broken tree). */
static int
corner_values(const sd_kdtree_t *t, const sd_kdcell_t *cell, const float *vals[SD_KDTREE_CORNERS])
{
  for (int c = 0; c < SD_KDTREE_CORNERS; c++) {
    sd_coord_t x[SD_DIM];
    corner(cell, c, x);
    vals[c] = sd_verts_find(t->verts, sd_vertex_key(x));
    if (!vals[c])
      return 0;
  }
  return 1;
}

/* The write lock; every holder may move the node array and vertex slots, so cursors' cached
 * pointers die here. */
static void
wrlock(sd_kdtree_t *t)
{
  sd__rwlock_wrlock(&t->lock);
  t->epoch++;
}

/* Drop the write lock until some pending corners are stored or dropped, then take it again. */
static void
wait_for_others(sd_kdtree_t *t)
{
  const uint64_t gen = sd__waiters_gen(&t->waiters);
  pthread_rwlock_unlock(&t->lock);
  sd__waiters_sleep(&t->waiters, gen);
  wrlock(t);
}

/* ---- descent and cracks ------------------------------------------------------------------ */

/* From node i down to the leaf containing p; records the nodes below i in path[depth] when path
 * is not NULL (path[depth of i] is set too). Returns the leaf's index. O(depth). */
static uint32_t
descend(const sd_kdtree_t *t, uint32_t i, const double p[SD_DIM], uint32_t *path)
{
  if (path)
    path[t->nodes[i].depth] = i;
  while (t->nodes[i].child) {
    const kdnode_t *n = &t->nodes[i];
    const int a = n->depth % SD_DIM;
    const sd_coord_t mid = n->lo[a] + (((sd_coord_t)SD_N >> (n->depth / SD_DIM)) >> 1);
    i = n->child + (p[a] >= (double)mid);
    if (path)
      path[n->depth + 1] = i;
  }
  return i;
}

/* Does leaf c have a finer neighbour across a face? For each interior face, locate the leaf just
 * outside the face's centre; it is finer when its face does not cover c's (kd cells nest, so it
 * either covers c's face on every axis or is smaller on one). With c's root path, each search
 * starts at the other child of the ancestor whose split made that face, a few levels up. */
static int
cracked_at(const sd_kdtree_t *t, const sd_kdcell_t *c, const uint32_t *path)
{
  for (int j = 0; j < SD_DIM; j++) {
    for (int side = 0; side < 2; side++) {
      const sd_coord_t plane = c->lo[j] + (side ? c->size[j] : 0);
      if (plane == 0 || plane == SD_N)
        continue; /* the cube's boundary: no neighbour */
      double q[SD_DIM];
      for (int k = 0; k < SD_DIM; k++)
        q[k] = (double)c->lo[k] + 0.5 * (double)c->size[k];
      q[j] = (double)plane + (side ? 0.5 : -0.5);
      uint32_t start = 0;
      if (path) {
        for (int i = c->depth - 1; i >= 0; i--) {
          const kdnode_t *a = &t->nodes[path[i]];
          if (i % SD_DIM != j)
            continue;
          const sd_coord_t mid = a->lo[j] + (((sd_coord_t)SD_N >> (i / SD_DIM)) >> 1);
          if (mid == plane) {
            start = a->child + (path[i + 1] == a->child);
            break;
          }
        }
      }
      const kdnode_t *nb = &t->nodes[descend(t, start, q, NULL)];
      sd_coord_t size[SD_DIM];
      sd_kdcell_sizes(nb->depth, size);
      for (int k = 0; k < SD_DIM; k++)
        if (k != j && (nb->lo[k] > c->lo[k] || nb->lo[k] + size[k] < c->lo[k] + c->size[k]))
          return 1;
    }
  }
  return 0;
}

/* sd_kdtree_is_cracked with the lock held. */
static int
is_cracked_locked(const sd_kdtree_t *t, const sd_kdcell_t *c)
{
  double centre[SD_DIM];
  for (int j = 0; j < SD_DIM; j++)
    centre[j] = (double)c->lo[j] + 0.5 * (double)c->size[j];
  uint32_t path[SD_KDTREE_MAX_DEPTH + 1];
  const kdnode_t *n = &t->nodes[descend(t, 0, centre, path)];
  if (n->depth != c->depth || memcmp(n->lo, c->lo, sizeof n->lo) != 0)
    return -1;
  return cracked_at(t, c, path);
}

int
sd_kdtree_is_cracked(const sd_kdtree_t *t, const sd_kdcell_t *c)
{
  if (!t || !sd_kdcell_is_valid(c))
    return -1;
  /* the tree is not const to its lock: queries may run meanwhile */
  pthread_rwlock_t *lock = (pthread_rwlock_t *)&t->lock;
  sd__rwlock_rdlock(lock);
  const int r = is_cracked_locked(t, c);
  pthread_rwlock_unlock(lock);
  return r;
}

/* ---- creation ---------------------------------------------------------------------------- */

/* The common checks (params.h), then what the kd-tree does not support. */
static sd_status_t
validate(const sd_tree_params_t *p, char *err, size_t errlen)
{
  if (!p || !p->sample)
    return sd__fail(err, errlen, SD_ERR_INVALID_ARGUMENT, "no sampling callback");
  sd_status_t st = sd__params_check(p, SD_KDTREE_MAX_DEPTH, err, errlen);
  if (st != SD_OK)
    return st;
  if (p->error_measure != SD_ERROR_VERTEX_SPREAD)
    return sd__fail(err, errlen, SD_ERR_INVALID_ARGUMENT,
                    "the kd-tree supports only the vertex-spread error measure");
  if (p->cache_bytes != 0)
    return sd__fail(err, errlen, SD_ERR_INVALID_ARGUMENT,
                    "the kd-tree has no cache budget (cache_bytes must be 0)");
  if (p->resolution)
    return sd__fail(err, errlen, SD_ERR_INVALID_ARGUMENT,
                    "the kd-tree has no resolution predicate (it takes simplices); use min_cell");
  return SD_OK;
}

/* Room for extra more nodes. The allocator has no realloc: copy into a doubled array. */
static sd_status_t
reserve_nodes(sd_kdtree_t *t, size_t extra)
{
  if (t->count + extra <= t->cap)
    return SD_OK;
  if (t->count + extra > UINT32_MAX)
    return SD_ERR_LIMIT; /* child indices are 32 bits */
  size_t cap = t->cap ? t->cap * 2 : 64;
  while (cap < t->count + extra)
    cap *= 2;
  if (cap > UINT32_MAX)
    cap = UINT32_MAX;
  kdnode_t *a = sd__alloc(&t->alloc, cap * sizeof *a);
  if (!a)
    return SD_ERR_OUT_OF_MEMORY;
  if (t->count)
    memcpy(a, t->nodes, t->count * sizeof *a);
  if (t->nodes)
    sd__free(&t->alloc, t->nodes, t->cap * sizeof *t->nodes);
  t->nodes = a;
  t->cap = cap;
  return SD_OK;
}

static void
init_node(kdnode_t *n, const sd_coord_t lo[SD_DIM], int depth)
{
  memset(n, 0, sizeof *n);
  memcpy(n->lo, lo, sizeof n->lo);
  n->depth = (uint8_t)depth;
  n->error = -1.0f;
}

sd_status_t
sd_kdtree_new(const sd_tree_params_t *p, sd_kdtree_t **out, char *err, size_t errlen)
{
  if (!out)
    return sd__fail(err, errlen, SD_ERR_INVALID_ARGUMENT, "no place for the tree (out is NULL)");
  *out = NULL;
  sd_status_t st = validate(p, err, errlen);
  if (st != SD_OK)
    return st;
  const sd_allocator_t *a = p->alloc ? p->alloc : sd_allocator_default();
  sd_kdtree_t *t = sd__alloc(a, sizeof *t);
  if (!t)
    return sd__fail(err, errlen, SD_ERR_OUT_OF_MEMORY, "out of memory");
  memset(t, 0, sizeof *t);
  t->p = *p;
  t->alloc = *a;
  t->p.alloc = NULL; /* the copy in t->alloc is what is used */
  sd__params_scale(p, t->scale);
  if (sd__rwlock_init(&t->lock) != 0) {
    sd__free(a, t, sizeof *t);
    return sd__fail(err, errlen, SD_ERR_OUT_OF_MEMORY, "cannot create the tree's lock");
  }
  if (sd__waiters_init(&t->waiters) != 0) {
    pthread_rwlock_destroy(&t->lock);
    sd__free(a, t, sizeof *t);
    return sd__fail(err, errlen, SD_ERR_OUT_OF_MEMORY, "cannot create the tree's lock");
  }
  st = reserve_nodes(t, 1);
  if (st == SD_OK)
    st = sd_verts_new(p->channels, 4 * SD_KDTREE_CORNERS, &t->alloc, &t->verts);
  if (st != SD_OK) {
    sd_kdtree_destroy(t);
    return sd__fail(err, errlen, st, "out of memory while creating the kd-tree");
  }
  const sd_coord_t zero[SD_DIM] = {0};
  init_node(&t->nodes[0], zero, 0);
  t->count = 1;
  sd_kdcell_t root;
  node_cell(&t->nodes[0], &root);
  for (int c = 0; st == SD_OK && c < SD_KDTREE_CORNERS; c++) {
    sd_coord_t x[SD_DIM];
    corner(&root, c, x);
    float *vals;
    st = sd_verts_insert(t->verts, sd_vertex_key(x), &vals, NULL);
    if (st == SD_OK && sample_at(t, x, vals) != 0)
      st = SD_ERR_CALLBACK;
    t->samples++;
  }
  if (st != SD_OK) {
    sd_kdtree_destroy(t);
    return sd__fail(err, errlen, st, "%s while creating the kd-tree",
                    st == SD_ERR_CALLBACK ? "the sampling callback failed" : sd_status_string(st));
  }
  note_peak(t);
  *out = t;
  return SD_OK;
}

void
sd_kdtree_destroy(sd_kdtree_t *t)
{
  if (!t)
    return;
  sd_allocator_t a = t->alloc;
  if (t->nodes)
    sd__free(&a, t->nodes, t->cap * sizeof *t->nodes);
  sd_verts_destroy(t->verts);
  sd__waiters_destroy(&t->waiters);
  pthread_rwlock_destroy(&t->lock);
  sd__free(&a, t, sizeof *t);
}

/* ---- queries ------------------------------------------------------------------------------ */

/* Answer from leaf li (cell c, corner values vals) for point p: local coordinates, multilinear
 * interpolation, counts. cracked < 0: not known yet (path, if not NULL, is li's root path). */
static void
answer(sd_kdtree_t *t, uint32_t li, const sd_kdcell_t *c, const double p[SD_DIM],
       const float *vals[SD_KDTREE_CORNERS], unsigned flags, const uint32_t *path, int cracked,
       sd_kdtree_result_t *res)
{
  if (!res)
    return;
  kdnode_t *n = &t->nodes[li];
  res->cell = *c;
  res->key = sd_kdcell_key(c);
  for (int j = 0; j < SD_DIM; j++) {
    double u = (p[j] - (double)c->lo[j]) / (double)c->size[j];
    res->u[j] = u < 0.0 ? 0.0 : u > 1.0 ? 1.0 : u;
  }
  res->cracked = 0;
  if (!(flags & SD_QUERY_INTERPOLATE)) {
    res->answer = SD_ANSWER_NONE;
    return;
  }
  /* the weight of corner c is the product over axes of u or 1 - u, as c's bit says */
  double w[SD_KDTREE_CORNERS];
  w[0] = 1.0;
  for (int j = 0; j < SD_DIM; j++) {
    const int m = 1 << j;
    for (int k = 0; k < m; k++) {
      w[k + m] = w[k] * res->u[j];
      w[k] *= 1.0 - res->u[j];
    }
  }
  for (int ch = 0; ch < t->p.channels; ch++) {
    double acc = 0.0;
    for (int k = 0; k < SD_KDTREE_CORNERS; k++)
      acc += w[k] * (double)vals[k][ch];
    res->values[ch] = acc;
  }
  if (n->flags & SD_NODE_DEPTH_STOP) {
    res->answer = SD_ANSWER_DEPTH_STOP;
    ATOMIC_ADD(&t->depth_answers, 1);
  } else {
    res->answer = (n->flags & SD_NODE_FINAL) ? SD_ANSWER_INTERPOLATED : SD_ANSWER_NOT_FINAL;
    ATOMIC_ADD(&t->interpolated, 1);
  }
  if (ATOMIC_LOAD(&n->queries) != UINT32_MAX)
    ATOMIC_ADD(&n->queries, 1);
  if (cracked < 0)
    cracked = cracked_at(t, c, path);
  if (cracked) {
    res->cracked = 1;
    ATOMIC_ADD(&t->cracked_answers, 1);
  }
}

/* Evaluate leaf n (cell c, write lock held): 1 if it answers (sets its final flags), 0 if it
 * splits. */
static int
decide(sd_kdtree_t *t, kdnode_t *n, const sd_kdcell_t *c, const float *vals[SD_KDTREE_CORNERS])
{
  if (n->flags & SD_NODE_FINAL)
    return 1;
  if (n->error < 0.0f) {
    double e = 0.0;
    for (int a = 0; a < SD_KDTREE_CORNERS; a++)
      for (int b = a + 1; b < SD_KDTREE_CORNERS; b++) {
        double d = sd__params_distance(&t->p, vals[a], vals[b]);
        if (d > e)
          e = d;
      }
    n->error = (float)e;
  }
  const int at_depth = c->depth >= t->p.max_depth || c->depth >= SD_KDTREE_MAX_DEPTH;
  if (c->depth < t->p.min_depth && !at_depth)
    return 0;
  if ((double)n->error <= t->p.threshold) {
    n->flags |= SD_NODE_FINAL;
    return 1;
  }
  if (at_depth) {
    n->flags |= SD_NODE_FINAL | SD_NODE_DEPTH_STOP;
    return 1;
  }
  const int a = c->depth % SD_DIM;
  if (t->p.min_cell > 0.0 && (double)c->size[a] / t->scale[a] < t->p.min_cell) {
    n->flags |= SD_NODE_FINAL | SD_NODE_RES_STOP;
    return 1;
  }
  return 0;
}

/* Split leaf li (cell c; write lock held, dropped and retaken to sample or wait). *raced is set
 * when another thread split li meanwhile (then descend from li again). On failure nothing is
 * linked: a failed sample drops this thread's pending corners; out of memory for the children
 * keeps the corners it sampled (a retry uses them). */
static sd_status_t
split(sd_kdtree_t *t, uint32_t li, const sd_kdcell_t *c, int *raced)
{
  *raced = 0;
  const int a = c->depth % SD_DIM;
  const sd_coord_t mid = c->lo[a] + c->size[a] / 2;
  for (;;) {
    if (t->nodes[li].child) {
      *raced = 1;
      return SD_OK;
    }
    /* the mid-plane's corners: stored, pending (another thread samples them) or missing */
    sd_coord_t pts[MID_CORNERS][SD_DIM];
    float vals[MID_CORNERS][SD_MAX_CHANNELS];
    int n = 0, others = 0;
    for (int k = 0; k < SD_KDTREE_CORNERS; k++) {
      if (k >> a & 1)
        continue;
      corner(c, k, pts[n]);
      pts[n][a] = mid;
      const float *v = sd_verts_find(t->verts, sd_vertex_key(pts[n]));
      if (!v)
        n++;
      else
        others += sd__is_pending(v);
    }
    if (n == 0 && others == 0)
      break;
    if (n == 0) {
      wait_for_others(t);
      continue;
    }
    /* claim the missing ones, sample them unlocked, store them */
    sd_status_t st = sd_verts_reserve(t->verts, (size_t)n);
    if (st != SD_OK)
      return st;
    for (int i = 0; i < n; i++) {
      float *v;
      st = sd_verts_insert(t->verts, sd_vertex_key(pts[i]), &v, NULL);
      SD_ASSERT(st == SD_OK); /* reserved */
      v[0] = NAN;
    }
    sd__sampler_t me;
    sd__samplers_push(&t->samplers, &me);
    pthread_rwlock_unlock(&t->lock);
    int taken = 0, failed = 0;
    for (; taken < n && !failed; taken++)
      failed = sample_at(t, pts[taken], vals[taken]);
    wrlock(t);
    sd__samplers_pop(&t->samplers, &me);
    t->samples += (uint64_t)taken;
    for (int i = 0; i < n; i++) {
      const sd_key_t key = sd_vertex_key(pts[i]);
      if (failed) {
        sd_verts_remove(t->verts, key);
      } else {
        float *v = sd_verts_find(t->verts, key);
        SD_ASSERT(v && sd__is_pending(v)); /* ours: nobody else touches a pending corner */
        memcpy(v, vals[i], (size_t)t->p.channels * sizeof *v);
      }
    }
    sd__waiters_wake(&t->waiters);
    if (failed)
      return SD_ERR_CALLBACK;
  }
  sd_status_t st = reserve_nodes(t, 2);
  if (st != SD_OK)
    return st;
  const uint32_t ci = (uint32_t)t->count;
  sd_coord_t lo[SD_DIM];
  memcpy(lo, c->lo, sizeof lo);
  init_node(&t->nodes[ci], lo, c->depth + 1);
  lo[a] = mid;
  init_node(&t->nodes[ci + 1], lo, c->depth + 1);
  t->nodes[li].child = ci;
  t->count += 2;
  t->splits++;
  note_peak(t);
  return SD_OK;
}

/* The query; *leaf and *epoch (may be NULL) tell which leaf answered and the tree's epoch then. */
static sd_status_t
query(sd_kdtree_t *t, const double p[SD_DIM], unsigned flags, sd_kdtree_result_t *res,
      uint32_t *leaf, uint64_t *epoch)
{
  uint32_t path[SD_KDTREE_MAX_DEPTH + 1];
  const float *vals[SD_KDTREE_CORNERS];
  sd_kdcell_t c;
  sd_status_t st = SD_OK;

  /* fast path: the leaf is already final, or we only interpolate */
  sd__rwlock_rdlock(&t->lock);
  if (t->samplers && sd__samplers_has_self(t->samplers)) {
    pthread_rwlock_unlock(&t->lock);
    return SD_ERR_INVALID_ARGUMENT; /* from this tree's own sampling callback */
  }
  ATOMIC_ADD(&t->queries, 1);
  uint32_t li = descend(t, 0, p, path);
  if (!(flags & SD_QUERY_REFINE) || (t->nodes[li].flags & SD_NODE_FINAL)) {
    node_cell(&t->nodes[li], &c);
    if (!corner_values(t, &c, vals)) {
      st = SD_ERR_FORMAT;
    } else {
      answer(t, li, &c, p, vals, flags, path, -1, res);
      if (leaf)
        *leaf = li;
      if (epoch)
        *epoch = t->epoch;
    }
    pthread_rwlock_unlock(&t->lock);
    return st;
  }
  pthread_rwlock_unlock(&t->lock);

  /* refinement, under the write lock */
  wrlock(t);
  li = descend(t, 0, p, path);
  for (;;) {
    kdnode_t *n = &t->nodes[li];
    node_cell(n, &c);
    if (!corner_values(t, &c, vals)) {
      st = SD_ERR_FORMAT;
      break;
    }
    if (decide(t, n, &c, vals)) {
      answer(t, li, &c, p, vals, flags, path, -1, res);
      if (leaf)
        *leaf = li;
      if (epoch)
        *epoch = t->epoch;
      break;
    }
    int raced;
    st = split(t, li, &c, &raced);
    if (st != SD_OK)
      break;
    li = descend(t, li, p, path); /* one step below li, or further when another thread split it */
  }
  pthread_rwlock_unlock(&t->lock);
  return st;
}

/* 1 unless the query's arguments are usable: a tree, a point without NaN, known flags. */
static int
bad_args(const sd_kdtree_t *t, const double x[SD_DIM], unsigned flags)
{
  if (!t || !x || (flags & ~(unsigned)(SD_QUERY_REFINE | SD_QUERY_INTERPOLATE)))
    return 1;
  for (int j = 0; j < SD_DIM; j++)
    if (x[j] != x[j])
      return 1;
  return 0;
}

sd_status_t
sd_kdtree_query(sd_kdtree_t *t, const double x[SD_DIM], unsigned flags, sd_kdtree_result_t *res)
{
  if (bad_args(t, x, flags))
    return SD_ERR_INVALID_ARGUMENT;
  double p[SD_DIM];
  sd_kdtree_from_domain(t, x, p);
  return query(t, p, flags, res, NULL, NULL);
}

void
sd_kdtree_cursor_init(sd_kdtree_cursor_t *c)
{
  if (!c)
    return;
  memset(c, 0, sizeof *c);
  c->cell.depth = -1;
}

sd_status_t
sd_kdtree_query_cursor(sd_kdtree_t *t, const double x[SD_DIM], unsigned flags,
                       sd_kdtree_cursor_t *c, sd_kdtree_result_t *res)
{
  if (bad_args(t, x, flags) || !c)
    return SD_ERR_INVALID_ARGUMENT;
  double p[SD_DIM];
  sd_kdtree_from_domain(t, x, p);
  sd__rwlock_rdlock(&t->lock);
  if (t->samplers && sd__samplers_has_self(t->samplers)) {
    pthread_rwlock_unlock(&t->lock);
    return SD_ERR_INVALID_ARGUMENT; /* from this tree's own sampling callback */
  }
  /* the same cell, and nothing changed since it answered: answer from the cached values */
  if (c->cell.depth >= 0 && c->epoch == t->epoch &&
      (!(flags & SD_QUERY_REFINE) || c->answer != SD_ANSWER_NOT_FINAL) &&
      cell_contains(&c->cell, p)) {
    ATOMIC_ADD(&t->queries, 1);
    ATOMIC_ADD(&t->cursor_hits, 1);
    answer(t, c->node, &c->cell, p, c->vals, flags, NULL, c->cracked, res);
    pthread_rwlock_unlock(&t->lock);
    return SD_OK;
  }
  pthread_rwlock_unlock(&t->lock);
  sd_kdtree_result_t local;
  if (!res)
    res = &local;
  uint32_t li = 0;
  uint64_t epoch = 0;
  const sd_status_t st = query(t, p, flags, res, &li, &epoch);
  c->cell.depth = -1;
  if (st != SD_OK)
    return st;
  /* remember the leaf for the next query (refine-only queries too: a build pass is as coherent) */
  sd__rwlock_rdlock(&t->lock);
  const kdnode_t *n = &t->nodes[li];
  sd_kdcell_t cell;
  node_cell(n, &cell);
  if (!n->child && corner_values(t, &cell, c->vals)) {
    c->epoch = t->epoch;
    c->cell = cell;
    c->node = li;
    c->answer = (n->flags & SD_NODE_DEPTH_STOP) ? SD_ANSWER_DEPTH_STOP
                : (n->flags & SD_NODE_FINAL)    ? SD_ANSWER_INTERPOLATED
                                                : SD_ANSWER_NOT_FINAL;
    c->cracked = res->answer != SD_ANSWER_NONE && epoch == t->epoch
                     ? res->cracked
                     : is_cracked_locked(t, &cell) == 1;
  }
  pthread_rwlock_unlock(&t->lock);
  return st;
}

/* ---- statistics, cracks, checks, walks --------------------------------------------------- */

void
sd_kdtree_stats(const sd_kdtree_t *t, sd_kdtree_stats_t *st)
{
  if (!st)
    return;
  memset(st, 0, sizeof *st);
  if (!t)
    return;
  st->samples = t->samples;
  st->splits = t->splits;
  st->queries = t->queries;
  st->interpolated = t->interpolated;
  st->depth_answers = t->depth_answers;
  st->cracked_answers = t->cracked_answers;
  st->cursor_hits = t->cursor_hits;
  st->nodes = t->count;
  st->vertices = sd_verts_count(t->verts);
  st->bytes = tree_bytes(t);
  st->peak_bytes = t->peak_bytes > st->bytes ? t->peak_bytes : st->bytes;
  st->node_bytes = sizeof(kdnode_t);
  for (size_t i = 0; i < t->count; i++) {
    const kdnode_t *n = &t->nodes[i];
    if (n->child)
      continue;
    st->leaves++;
    st->depth_histogram[n->depth]++;
    if (n->depth > st->max_depth)
      st->max_depth = n->depth;
    if (n->flags & SD_NODE_FINAL)
      st->final_leaves++;
    if (n->flags & SD_NODE_DEPTH_STOP)
      st->depth_stopped++;
  }
}

void
sd_kdtree_cracks(const sd_kdtree_t *t, sd_crack_stats_t *cs)
{
  if (!cs)
    return;
  memset(cs, 0, sizeof *cs);
  if (!t)
    return;
  for (size_t i = 0; i < t->count; i++) {
    const kdnode_t *n = &t->nodes[i];
    int cracked = 1; /* an internal node answered, then split: its answers disagree now */
    if (!n->child) {
      sd_kdcell_t c;
      node_cell(n, &c);
      cracked = cracked_at(t, &c, NULL);
      if (n->flags & SD_NODE_FINAL) {
        cs->final_leaves++;
        cs->cracked_leaves += (uint64_t)cracked;
      }
    }
    cs->answered += n->queries;
    if (cracked)
      cs->cracked_answers += n->queries;
  }
}

sd_status_t
sd_kdtree_check(const sd_kdtree_t *t, char *err, size_t errlen)
{
  if (!t)
    return sd__fail(err, errlen, SD_ERR_INVALID_ARGUMENT, "no tree");
  if (t->count < 1 || t->nodes[0].depth != 0)
    return sd__fail(err, errlen, SD_ERR_FORMAT, "no root cell");
  for (int j = 0; j < SD_DIM; j++)
    if (t->nodes[0].lo[j] != 0)
      return sd__fail(err, errlen, SD_ERR_FORMAT, "the root is not the whole cube");
  /* every node but the root is referenced by exactly one parent */
  const size_t words = t->count / 64 + 1;
  uint64_t *seen = sd__alloc(&t->alloc, words * sizeof *seen);
  if (!seen)
    return sd__fail(err, errlen, SD_ERR_OUT_OF_MEMORY, "out of memory while checking");
  memset(seen, 0, words * sizeof *seen);
  sd_status_t st = SD_OK;
  uint64_t volume = 0;
  for (size_t i = 0; i < t->count && st == SD_OK; i++) {
    const kdnode_t *n = &t->nodes[i];
    sd_kdcell_t c;
    node_cell(n, &c);
    if (!sd_kdcell_is_valid(&c) || (n->flags & ~(unsigned)KD_FLAGS)) {
      st = sd__fail(err, errlen, SD_ERR_FORMAT, "node %zu is not a valid cell", i);
      break;
    }
    if (n->child) {
      const int a = n->depth % SD_DIM;
      if (n->depth >= SD_KDTREE_MAX_DEPTH || n->child <= i || (size_t)n->child + 1 >= t->count) {
        st = sd__fail(err, errlen, SD_ERR_FORMAT, "node %zu has bad children %u", i, n->child);
        break;
      }
      for (uint32_t k = 0; k < 2 && st == SD_OK; k++) {
        const uint32_t ci = n->child + k;
        const kdnode_t *ch = &t->nodes[ci];
        if (seen[ci / 64] >> (ci % 64) & 1)
          st = sd__fail(err, errlen, SD_ERR_FORMAT, "node %u has two parents", ci);
        seen[ci / 64] |= (uint64_t)1 << (ci % 64);
        for (int j = 0; j < SD_DIM && st == SD_OK; j++) {
          const sd_coord_t want = n->lo[j] + (j == a && k ? c.size[a] / 2 : 0);
          if (ch->depth != n->depth + 1 || ch->lo[j] != want)
            st = sd__fail(err, errlen, SD_ERR_FORMAT, "child %u does not halve node %zu", ci, i);
        }
      }
      if (st == SD_OK && (n->flags & KD_FLAGS))
        st = sd__fail(err, errlen, SD_ERR_FORMAT, "split node %zu flagged final", i);
      continue;
    }
    uint64_t v = 1;
    for (int j = 0; j < SD_DIM; j++)
      v *= (uint64_t)c.size[j];
    volume += v;
    const float *vals[SD_KDTREE_CORNERS];
    if (!corner_values(t, &c, vals)) {
      st = sd__fail(err, errlen, SD_ERR_FORMAT, "leaf %zu lacks a corner sample", i);
      break;
    }
    if (n->flags & SD_NODE_FINAL) {
      const int depth_stop = (n->flags & SD_NODE_DEPTH_STOP) != 0;
      const int res_stop = (n->flags & SD_NODE_RES_STOP) != 0;
      const int ok_error = n->error >= 0.0f && (double)n->error <= t->p.threshold;
      const int ok_depth = n->depth >= t->p.max_depth || n->depth >= SD_KDTREE_MAX_DEPTH;
      const int ok_min = n->depth >= t->p.min_depth || ok_depth;
      if (!ok_min || !(ok_error || (depth_stop && ok_depth) || res_stop))
        st = sd__fail(err, errlen, SD_ERR_FORMAT,
                      "final leaf %zu at depth %d breaks the termination rule (error %g)", i,
                      n->depth, (double)n->error);
      else if (depth_stop && !ok_depth)
        st = sd__fail(err, errlen, SD_ERR_FORMAT, "depth-stopped leaf %zu above the constraint", i);
    }
  }
  for (size_t i = 1; i < t->count && st == SD_OK; i++)
    if (!(seen[i / 64] >> (i % 64) & 1))
      st = sd__fail(err, errlen, SD_ERR_FORMAT, "node %zu has no parent", i);
  /* with no query running, no corner is left pending */
  size_t cur = 0;
  sd_key_t key;
  const float *v;
  while (st == SD_OK && (v = sd_verts_next(t->verts, &cur, &key)) != NULL)
    if (sd__is_pending(v))
      st = sd__fail(err, errlen, SD_ERR_FORMAT, "vertex %016llx is pending, with no query running",
                    (unsigned long long)key);
  sd__free(&t->alloc, seen, words * sizeof *seen);
  if (st == SD_OK && volume != (uint64_t)1 << (SD_DIM * SD_COORD_BITS))
    st = sd__fail(err, errlen, SD_ERR_FORMAT, "leaf volumes sum to %llu, not SD_N^%d",
                  (unsigned long long)volume, SD_DIM);
  return st;
}

int
sd_kdtree_next_leaf(const sd_kdtree_t *t, size_t *cursor, sd_kdtree_leaf_t *out)
{
  if (!t || !cursor || !out)
    return 0;
  while (*cursor < t->count) {
    const kdnode_t *n = &t->nodes[(*cursor)++];
    if (n->child)
      continue;
    node_cell(n, &out->cell);
    out->key = sd_kdcell_key(&out->cell);
    out->flags = n->flags;
    out->error = n->error;
    out->queries = n->queries;
    return 1;
  }
  return 0;
}

const float *
sd_kdtree_vertex(const sd_kdtree_t *t, const sd_coord_t x[SD_DIM])
{
  if (!t || !x)
    return NULL;
  for (int j = 0; j < SD_DIM; j++)
    if (x[j] < 0 || x[j] > SD_N)
      return NULL;
  return sd_verts_find(t->verts, sd_vertex_key(x));
}

const sd_verts_t *
sd_kdtree_verts(const sd_kdtree_t *t)
{
  if (!t)
    return NULL;
  return t->verts;
}

const sd_tree_params_t *
sd_kdtree_params(const sd_kdtree_t *t)
{
  if (!t)
    return NULL;
  return &t->p;
}
