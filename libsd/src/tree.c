/* tree.c: the adaptive sd-tree: sampling, termination, the three refinement modes, queries,
 * the LRU cache, statistics and invariant checks (paper §2.3-§3.2, docs/algorithms.md §7).
 *
 * Concurrency (see sd_tree.h): one rwlock per tree. A query first locates its leaf under the
 * read lock; if the leaf is final (and, on demand, needs no split) it answers there. Otherwise it
 * takes the write lock and refines. New vertices are inserted *pending* (channel 0 is NaN) by the
 * thread that bisects; that thread samples them with no lock held and stores the values under the
 * write lock again. Any other thread that needs a pending vertex's value waits for it. Final
 * leaves never have pending vertices, so the read-only path never waits.
 *
 * A sample that fails leaves its vertices *orphaned*: still pending (no leaf using them answers
 * or becomes final) but owned by nobody; the next refining query samples them again (it fails
 * only if its own samples do), as does any query whose leaf needs one (the kd-tree drops its
 * failed corners instead: it links cells only once their corners are in). So a failed callback
 * fails the queries that needed it, never the tree. A query from inside the
 * tree's own sampling callback is refused (SD_ERR_INVALID_ARGUMENT): it could wait for ever for
 * the sample its own thread is taking.
 */

#include "sd/sd_tree.h"

#include <float.h>
#include <math.h>
#include <pthread.h>
#include <string.h>

#include "internal.h"
#include "stores.h"
#include "params.h"
#include "tree_internal.h"

#define ATOMIC_ADD(p, v) __atomic_fetch_add((p), (v), __ATOMIC_RELAXED)
#define ATOMIC_LOAD(p) __atomic_load_n((p), __ATOMIC_RELAXED)
#define ATOMIC_STORE(p, v) __atomic_store_n((p), (v), __ATOMIC_RELAXED)

/* Structural headroom reserved before each refinement step, so the tables do not grow in the
 * middle of one: 2048 nodes (a compatible closure rarely adds more), or 1/64 of a cache budget's
 * worth when that is smaller. A closure larger than the headroom grows a table past the budget
 * until the next step prunes: that is the budget's stated constant. */
#define ROOM_NODES_MAX 2048
#define ROOM_NODES(t) ((t)->room_nodes)
#define ROOM_VERTS(t) ((t)->room_nodes / 4)

/* Keys of the pending vertices one query owns: it samples them with no lock held. */
typedef struct {
  sd_key_t *keys;
  size_t n, cap;
  sd_key_t inline_keys[64];
} owned_t;

void
sd_tree_params_init(sd_tree_params_t *p)
{
  if (!p)
    return;
  memset(p, 0, sizeof *p);
  for (int j = 0; j < SD_DIM; j++) {
    p->domain_lo[j] = -1.0;
    p->domain_hi[j] = 1.0;
  }
  for (int c = 0; c < SD_MAX_CHANNELS; c++)
    p->weights[c] = 1.0f;
  p->distance = SD_DISTANCE_MAX;
  p->threshold = 0.015;
  p->max_depth = SD_MAX_LEVEL < 40 ? SD_MAX_LEVEL : 40;
  p->mode = SD_REFINE_ON_DEMAND;
  p->ondemand_test = SD_ONDEMAND_VERTEX_HASH;
  p->error_measure = SD_ERROR_VERTEX_SPREAD;
  p->prune_fraction = 0.5;
}

/* ---- small helpers --------------------------------------------------------------------- */

/* An orphaned vertex (see the top of this file): channel 0 is a NaN with this payload, a pending
 * vertex being sampled has the plain NAN (another payload). */
#define ORPHAN_BITS 0x7fc0a5a5u

static void
mark_orphan(float *v)
{
  const uint32_t b = ORPHAN_BITS;
  memcpy(v, &b, sizeof b);
}

static int
is_orphan(const float *v)
{
  uint32_t b;
  memcpy(&b, v, sizeof b);
  return b == ORPHAN_BITS;
}

/* e(S) as stored: a distance beyond float range (samples near FLT_MAX) saturates at FLT_MAX, so
 * that it stays finite (the dump format refuses infinite errors) and above every threshold. */
static float
stored_error(double e)
{
  return e < (double)FLT_MAX ? (float)e : FLT_MAX;
}

static size_t
tree_bytes(const sd_tree_t *t)
{
  return sizeof *t + sd_nodes_bytes(t->nodes) + sd_verts_bytes(t->verts) +
         (t->aux ? sd_verts_bytes(t->aux) : 0);
}

static void
note_peak(sd_tree_t *t)
{
  size_t b = tree_bytes(t);
  if (b > t->peak_bytes)
    t->peak_bytes = b;
}

void
sd_tree_to_domain(const sd_tree_t *t, const double p[SD_DIM], double x[SD_DIM])
{
  if (!t || !p || !x)
    return;
  sd__lattice_to_domain(&t->p, t->scale, p, x);
}

void
sd_tree_from_domain(const sd_tree_t *t, const double x[SD_DIM], double p[SD_DIM])
{
  if (!t || !x || !p)
    return;
  sd__domain_to_lattice(&t->p, t->scale, x, p);
}

static double
distance(const sd_tree_t *t, const float *a, const float *b)
{
  return sd__params_distance(&t->p, a, b);
}

/* The values of s's vertices. Returns 1 if all are stored and sampled, 0 if one is pending, -1
 * if one is missing (a broken tree). */
static int
vertex_values(const sd_tree_t *t, const sd_simplex_t *s, const float *vals[SD_CORNERS])
{
  sd_coord_t v[SD_CORNERS][SD_DIM];
  sd_simplex_vertices(s, v);
  int ok = 1;
  for (int i = 0; i < SD_CORNERS; i++) {
    vals[i] = sd_verts_find(t->verts, sd_vertex_key(v[i]));
    if (!vals[i])
      return -1;
    if (sd__is_pending(vals[i]))
      ok = 0;
  }
  return ok;
}

/* Room for one more key; 0 when out of memory. */
static int
owned_reserve(sd_tree_t *t, owned_t *o)
{
  if (o->n == o->cap) {
    size_t cap = o->cap * 2;
    sd_key_t *k = sd__alloc(&t->alloc, cap * sizeof *k);
    if (!k)
      return 0;
    memcpy(k, o->keys, o->n * sizeof *k);
    if (o->keys != o->inline_keys)
      sd__free(&t->alloc, o->keys, o->cap * sizeof *k);
    o->keys = k;
    o->cap = cap;
  }
  return 1;
}

static void
owned_free(sd_tree_t *t, owned_t *o)
{
  if (o->keys != o->inline_keys)
    sd__free(&t->alloc, o->keys, o->cap * sizeof *o->keys);
}

/* The write lock; every holder may move slots, so cursors' cached pointers die here. */
static void
wrlock(sd_tree_t *t)
{
  sd__rwlock_wrlock(&t->lock);
  t->epoch++;
}

static void
rdlock(sd_tree_t *t)
{
  sd__rwlock_rdlock(&t->lock);
}

/* Sample one lattice point into out; 0 on success. Non-finite samples are a callback failure. */
static int
sample_at(const sd_tree_t *t, const double p[SD_DIM], float *out)
{
  double x[SD_DIM];
  sd_tree_to_domain(t, p, x);
  return sd__params_sample(&t->p, x, out); /* fails without a callback: an inspection tree */
}

/* ---- hanging vertices and the on-demand tests ------------------------------------------ */

/* The exact test of docs/algorithms.md §7.3: an edge midpoint of s is a mesh vertex. With only >= 0,
 * just the edges at vertex `only` (the others are known clean). */
static int
hanging_at(const sd_tree_t *t, const sd_simplex_t *s, int only)
{
  sd_coord_t v[SD_CORNERS][SD_DIM];
  sd_simplex_vertices(s, v);
  for (int a = 0; a < SD_CORNERS; a++) {
    for (int b = a + 1; b < SD_CORNERS; b++) {
      if (only >= 0 && a != only && b != only)
        continue;
      sd_coord_t m[SD_DIM];
      int odd = 0;
      for (int j = 0; j < SD_DIM; j++) {
        sd_coord_t sum = v[a][j] + v[b][j];
        odd |= sum & 1;
        m[j] = sum >> 1;
      }
      if (!odd && sd_verts_find(t->verts, sd_vertex_key(m)))
        return 1;
    }
  }
  return 0;
}

int
sd_tree_has_hanging_vertex(const sd_tree_t *t, const sd_simplex_t *s)
{
  if (!t || !s || !sd_simplex_is_valid(s))
    return 0;
  return hanging_at(t, s, -1);
}

/* The paper's test from codes (docs/algorithms.md §7.3 must_split_codes): a facet neighbour was
 * bisected along an edge of the shared facet. */
static int
must_split_facet(const sd_tree_t *t, const sd_simplex_t *s)
{
  const int k = sd_simplex_tag(s);
  for (int i = 0; i <= SD_DIM; i++) {
    sd_simplex_t nb;
    int j;
    if (!sd_simplex_neighbor(s, i, &nb, &j))
      continue;
    const sd_node_t *n = sd_nodes_find(t->nodes, sd_simplex_key(&nb));
    if (!n || !(n->flags & SD_NODE_REFINED))
      continue;
    if (j != 0 && j != k)
      return 1;
    sd_simplex_t c;
    sd_simplex_child(&nb, j == 0 ? 1 : 0, &c);
    const sd_node_t *cn = sd_nodes_find(t->nodes, sd_simplex_key(&c));
    if (cn && (cn->flags & SD_NODE_REFINED))
      return 1;
  }
  return 0;
}

/* Does on-demand refinement have to split leaf s before it answers? clean >= 0 says that every
 * edge of s not at vertex `clean` is known to have no mesh vertex at its midpoint (s is a child
 * just made from a parent that passed this test, and only the new vertex was added since). */
static int
must_split(const sd_tree_t *t, const sd_simplex_t *s, int clean)
{
  if (t->p.mode != SD_REFINE_ON_DEMAND || s->level >= SD_MAX_LEVEL)
    return 0;
  return t->p.ondemand_test == SD_ONDEMAND_FACET ? must_split_facet(t, s) : hanging_at(t, s, clean);
}

/* ---- bisection ------------------------------------------------------------------------- */

/* Bisect stored leaf s; its new midpoint (if new) is inserted pending and owned by the caller.
 * The children are stamped with the query's clock now: they were just used, and a prune in the
 * same step must not take back what the step made (in compatible mode it would undo a closure
 * that the next bisection needs again, over and over). */
static sd_status_t
bisect_one(sd_tree_t *t, const sd_simplex_t *s, owned_t *own, uint32_t now)
{
  sd_coord_t z[SD_DIM];
  sd_simplex_split_vertex(s, z);
  const sd_key_t zk = sd_vertex_key(z);
  /* reserve everything first, so nothing fails once the first change is made */
  /* an existing midpoint (the star's other members) needs no vertex slot and no owned key */
  const int have = sd_verts_find(t->verts, zk) != NULL;
  sd_status_t st = have ? SD_OK : sd_verts_reserve(t->verts, 1);
  if (st == SD_OK)
    st = sd_nodes_reserve(t->nodes, 2);
  if (st == SD_OK && !have && !owned_reserve(t, own))
    st = SD_ERR_OUT_OF_MEMORY;
  if (st != SD_OK)
    return st;
  float *vals;
  int created;
  st = sd_verts_insert(t->verts, zk, &vals, &created);
  if (st != SD_OK)
    return st;
  if (created) {
    vals[0] = NAN;
    own->keys[own->n++] = zk;
  }
  st = sd__nodes_bisect_stamped(t->nodes, s, now);
  if (st != SD_OK)
    return st;
  t->bisections++;
  return SD_OK;
}

/* Compatible bisection of leaf s (sd_nodes_bisect_compatible): before each star of the
 * closure is bisected, its one new vertex is inserted pending, owned by this query. */
typedef struct star_ctx {
  sd_tree_t *t;
  owned_t *own;
} star_ctx_t;

static sd_status_t
star_vertex(void *user, const sd_simplex_t *star, int n)
{
  star_ctx_t *c = user;
  sd_coord_t z[SD_DIM];
  sd_simplex_split_vertex(&star[0], z);
  const sd_key_t zk = sd_vertex_key(z);
  if (!sd_verts_find(c->t->verts, zk)) {
    float *vals;
    if (!owned_reserve(c->t, c->own))
      return SD_ERR_OUT_OF_MEMORY;
    sd_status_t st = sd_verts_insert(c->t->verts, zk, &vals, NULL);
    if (st != SD_OK)
      return st;
    vals[0] = NAN;
    c->own->keys[c->own->n++] = zk;
  }
  c->t->bisections += (uint64_t)n;
  return SD_OK;
}

static sd_status_t
compat_bisect(sd_tree_t *t, const sd_simplex_t *s, owned_t *own, uint32_t now)
{
  star_ctx_t c = {t, own};
  /* the new nodes stamped now, as bisect_one's (see there) */
  return sd__nodes_bisect_compatible_stamped(t->nodes, s, star_vertex, &c, now);
}

/* ---- the LRU cache ---------------------------------------------------------------------- */

static int
key_level(sd_key_t key)
{
  return (int)(key >> (SD_SIG_BITS + SD_DIM * SD_KEY_QBITS_RAW));
}

/* Collapse refined node n (at code pc) whose children are both leaves older than T. */
static int
children_prunable(const sd_tree_t *t, const sd_simplex_t *pc, uint32_t T, uint32_t *newest)
{
  const sd_node_t *pn = sd_nodes_find(t->nodes, sd_simplex_key(pc));
  if (!pn || !(pn->flags & SD_NODE_REFINED))
    return 0;
  for (int c = 0; c < 2; c++) {
    sd_simplex_t ch;
    sd_simplex_child(pc, c, &ch);
    const sd_node_t *cn = sd_nodes_find(t->nodes, sd_simplex_key(&ch));
    if (!cn || (cn->flags & SD_NODE_REFINED) || cn->stamp >= T)
      return 0;
    if (cn->stamp > *newest)
      *newest = cn->stamp;
  }
  return 1;
}

static void
collapse(sd_tree_t *t, const sd_simplex_t *pc, uint32_t stamp)
{
  for (int c = 0; c < 2; c++) {
    sd_simplex_t ch;
    sd_simplex_child(pc, c, &ch);
    sd_nodes_remove(t->nodes, sd_simplex_key(&ch));
  }
  sd_node_t *pn = sd_nodes_find(t->nodes, sd_simplex_key(pc));
  pn->flags &= ~(uint32_t)(SD_NODE_REFINED | SD_NODE_FINAL | SD_NODE_DEPTH_STOP |
                           SD_NODE_CRACKED | SD_NODE_RES_STOP);
  pn->stamp = stamp;
  t->pruned_nodes += 2;
}

/* Try to collapse the refined node pc (see collapse_older_than). */
static void
try_collapse(sd_tree_t *t, const sd_simplex_t *pc, uint32_t T)
{
  uint32_t newest = 0;
  if (!children_prunable(t, pc, T, &newest))
    return;
  if (t->p.mode != SD_REFINE_COMPATIBLE) {
    collapse(t, pc, newest);
    return;
  }
  sd_simplex_t star[SD__STAR_MAX];
  size_t ns = 0;
  star[ns++] = *pc;
  const int k = sd_simplex_tag(pc);
  for (size_t m = 0; m < ns; m++) {
    for (int i = 1; i <= SD_DIM; i++) {
      sd_simplex_t y;
      if (i == k || !sd_simplex_neighbor(&star[m], i, &y, NULL) || sd__in_list(star, ns, &y))
        continue;
      if (ns == SD__STAR_MAX || !children_prunable(t, &y, T, &newest))
        return;
      star[ns++] = y;
    }
  }
  for (size_t m = 0; m < ns; m++)
    collapse(t, &star[m], newest);
}

/* Collapse sibling leaf pairs older than T, bottom-up (deepest refined nodes first, so a parent
 * whose children just became leaves is tried after them). In compatible mode a pair goes only
 * with its whole star, which keeps the mesh conforming: the star's facets that do not contain
 * the refinement edge lie whole in one child, so nothing else changes. The refined nodes are
 * listed first (sorted by level), because collapsing shifts table slots. */
static void
collapse_older_than(sd_tree_t *t, uint32_t T, int max_level)
{
  size_t count[SD_MAX_LEVEL + 2] = {0}, total = 0, cur = 0;
  const sd_node_t *n;
  while ((n = sd_nodes_next(t->nodes, &cur)) != NULL)
    if (n->flags & SD_NODE_REFINED) {
      count[key_level(n->key)]++;
      total++;
    }
  sd_key_t *keys = sd__alloc(&t->alloc, total * sizeof *keys);
  if (!keys)
    return; /* nothing pruned: the tree stays valid, only larger */
  size_t start[SD_MAX_LEVEL + 2], pos = 0;
  for (int l = max_level; l >= 0; l--) {
    start[l] = pos;
    pos += count[l];
  }
  cur = 0;
  while ((n = sd_nodes_next(t->nodes, &cur)) != NULL)
    if (n->flags & SD_NODE_REFINED)
      keys[start[key_level(n->key)]++] = n->key;
  for (size_t i = 0; i < total; i++) {
    sd_simplex_t pc;
    const sd_node_t *pn = sd_nodes_find(t->nodes, keys[i]);
    if (pn && (pn->flags & SD_NODE_REFINED) && sd_simplex_from_key(keys[i], &pc))
      try_collapse(t, &pc, T);
  }
  sd__free(&t->alloc, keys, total * sizeof *keys);
}

/* Free the vertices no leaf uses (every vertex of an internal node is a vertex of a leaf below
 * it, so marking the leaves' vertices suffices). Pending vertices stay: their owner returns
 * (orphans have none: they go like the others).
 * This must not give up when memory is short: a collapsed star's midpoint left behind would look
 * like a hanging vertex of the coarser leaves. So without memory for the marks it marks the table
 * in windows of MARK_WINDOW slots with a stack bitmap, and without memory for the list of keys to
 * remove it removes them in batches, a new pass after each (slow, but only when out of memory). */
#define MARK_WINDOW 4096
static void
sweep_vertices(sd_tree_t *t)
{
  const sd__table_t *vt = sd__verts_ctable(t->verts);
  uint64_t mark_local[MARK_WINDOW / 64];
  sd_key_t kill_local[256];
  int full;
  do {
    const size_t words = vt->cap / 64 + 1;
    uint64_t *mark = sd__alloc(&t->alloc, words * sizeof *mark);
    const size_t window = mark ? vt->cap + 1 : MARK_WINDOW;
    uint64_t *bits = mark ? mark : mark_local;
    size_t nkill = 0, cap = sizeof kill_local / sizeof kill_local[0];
    sd_key_t *kill = kill_local;
    full = 0;
    for (size_t w0 = 0; w0 < vt->cap && !full; w0 += window) {
      const size_t w1 = vt->cap - w0 < window ? vt->cap : w0 + window;
      memset(bits, 0, ((w1 - w0) / 64 + 1) * sizeof *bits);
      size_t cur = 0;
      const sd_node_t *n;
      while ((n = sd_nodes_next(t->nodes, &cur)) != NULL) {
        sd_simplex_t s;
        if ((n->flags & SD_NODE_REFINED) || !sd_simplex_from_key(n->key, &s))
          continue;
        sd_coord_t v[SD_CORNERS][SD_DIM];
        sd_simplex_vertices(&s, v);
        for (int i = 0; i < SD_CORNERS; i++) {
          const float *f = sd_verts_find(t->verts, sd_vertex_key(v[i]));
          if (f) {
            size_t idx = sd__table_index(vt, (const unsigned char *)f - sizeof(sd_key_t));
            if (idx >= w0 && idx < w1)
              bits[(idx - w0) / 64] |= (uint64_t)1 << ((idx - w0) % 64);
          }
        }
      }
      /* collect, then remove: removal shifts slots, so it cannot run inside the walk */
      for (size_t i = w0; i < w1; i++) {
        sd_key_t key;
        memcpy(&key, vt->slots + i * vt->stride, sizeof key);
        const float *f = (const float *)(vt->slots + i * vt->stride + sizeof key);
        if (key == SD_KEY_NONE || (bits[(i - w0) / 64] >> ((i - w0) % 64) & 1) ||
            (sd__is_pending(f) && !is_orphan(f)))
          continue;
        if (nkill == cap) {
          size_t nc = cap * 4;
          sd_key_t *nk = sd__alloc(&t->alloc, nc * sizeof *nk);
          if (!nk) {
            full = 1; /* remove this batch, then another pass */
            break;
          }
          memcpy(nk, kill, nkill * sizeof *nk);
          if (kill != kill_local)
            sd__free(&t->alloc, kill, cap * sizeof *kill);
          kill = nk;
          cap = nc;
        }
        kill[nkill++] = key;
      }
    }
    if (mark)
      sd__free(&t->alloc, mark, words * sizeof *mark);
    for (size_t i = 0; i < nkill; i++)
      sd_verts_remove(t->verts, kill[i]);
    t->pruned_vertices += nkill;
    if (kill != kill_local)
      sd__free(&t->alloc, kill, cap * sizeof *kill);
  } while (full);
}

/* Prune to prune_fraction of the budget: keep the most recently used leaves (by their LRU
 * stamps), raising the stamp cut until the tree fits. */
static void
prune(sd_tree_t *t, uint32_t now)
{
  const size_t target = (size_t)((double)t->p.cache_bytes * t->p.prune_fraction);
  uint64_t hist[256] = {0};
  uint32_t lo = UINT32_MAX, hi = 0;
  int max_level = 0;
  size_t cur = 0;
  const sd_node_t *n;
  while ((n = sd_nodes_next(t->nodes, &cur)) != NULL) {
    int level = key_level(n->key);
    if (level > max_level)
      max_level = level;
    if (n->flags & SD_NODE_REFINED)
      continue;
    if (n->stamp < lo)
      lo = n->stamp;
    if (n->stamp > hi)
      hi = n->stamp;
  }
  if (lo > hi)
    return;
  const double span = (double)(hi - lo) + 1.0;
  cur = 0;
  uint64_t leaves = 0;
  while ((n = sd_nodes_next(t->nodes, &cur)) != NULL) {
    if (n->flags & SD_NODE_REFINED)
      continue;
    hist[(int)((double)(n->stamp - lo) / span * 256.0)]++;
    leaves++;
  }
  t->prunes++;
  double keep = (double)target / (double)tree_bytes(t);
  uint32_t prev_T = 0;
  for (int attempt = 0; attempt < 12 && keep < 1.0; attempt++, keep *= 0.5) {
    /* the stamp above which about `keep` of the leaves lie */
    uint64_t want = (uint64_t)((double)leaves * keep), acc = 0;
    int b = 256;
    while (b > 0 && acc + hist[b - 1] <= want)
      acc += hist[--b];
    uint32_t T = lo + (uint32_t)((double)b / 256.0 * span);
    if (T > now)
      T = now; /* never the leaf the current query is refining */
    if (attempt > 0 && T == prev_T)
      continue; /* same cut as before: frees nothing more */
    prev_T = T;
    const size_t before = sd_nodes_count(t->nodes);
    collapse_older_than(t, T, max_level);
    if (sd_nodes_count(t->nodes) == before) {
      if (T == now)
        break; /* nothing older is left that can go (a conforming closure may hold it) */
      continue;
    }
    sweep_vertices(t);
    /* shrink, leaving room to grow back without an immediate rehash */
    sd__table_fit(sd__nodes_table(t->nodes), 4 * ROOM_NODES(t));
    sd__table_fit(sd__verts_table(t->verts), 4 * ROOM_VERTS(t));
    if (tree_bytes(t) <= target || b == 256)
      break;
  }
  /* Hysteresis: if the budget cannot be met (too small for what the queries need), do not prune
   * again until the tree has grown by a quarter: pruning every step would thrash. */
  t->prune_floor = tree_bytes(t) + tree_bytes(t) / 4;
}

/* Make room for one refinement step: prune first if the growth it may cause breaks the budget.
 * The budget counts the slot arrays as they stand; while a table grows, its old array is held
 * until the rehash is done (a transient the budget does not count; see docs/libsd.md). */
static sd_status_t
ensure_room(sd_tree_t *t, uint32_t now)
{
  if (t->p.cache_bytes) {
    size_t after = sizeof *t + sd__table_bytes_after(sd__nodes_ctable(t->nodes), ROOM_NODES(t)) +
                   sd__table_bytes_after(sd__verts_ctable(t->verts), ROOM_VERTS(t)) +
                   (t->aux ? sd_verts_bytes(t->aux) : 0);
    if (after > t->p.cache_bytes && tree_bytes(t) >= t->prune_floor)
      prune(t, now);
  }
  sd_status_t st = sd_nodes_reserve(t->nodes, ROOM_NODES(t));
  if (st == SD_OK)
    st = sd_verts_reserve(t->verts, ROOM_VERTS(t));
  note_peak(t);
  return st;
}

/* ---- creation ---------------------------------------------------------------------------- */

sd_status_t
sd__tree_alloc(const sd_tree_params_t *p, sd_tree_t **out, char *err, size_t errlen)
{
  *out = NULL;
  sd_status_t st = sd__params_check(p, SD_MAX_LEVEL, err, errlen);
  if (st != SD_OK)
    return st;
  if (p->mode < SD_REFINE_COMPATIBLE || p->mode > SD_REFINE_NONE ||
      p->ondemand_test < SD_ONDEMAND_VERTEX_HASH || p->ondemand_test > SD_ONDEMAND_FACET ||
      p->error_measure < SD_ERROR_VERTEX_SPREAD || p->error_measure > SD_ERROR_SURPLUS)
    return sd__fail(err, errlen, SD_ERR_INVALID_ARGUMENT, "unknown mode, test or measure");
  if (!(p->prune_fraction > 0.0 && p->prune_fraction < 1.0))
    return sd__fail(err, errlen, SD_ERR_INVALID_ARGUMENT, "prune fraction must be in (0, 1)");
  const sd_allocator_t *a = p->alloc ? p->alloc : sd_allocator_default();
  sd_tree_t *t = sd__alloc(a, sizeof *t);
  if (!t)
    return sd__fail(err, errlen, SD_ERR_OUT_OF_MEMORY, "out of memory");
  memset(t, 0, sizeof *t);
  t->p = *p;
  t->alloc = *a;
  t->p.alloc = NULL; /* the copy in t->alloc is what is used */
  sd__params_scale(p, t->scale);
  t->room_nodes = ROOM_NODES_MAX;
  if (p->cache_bytes && p->cache_bytes / (64 * sizeof(sd_node_t)) < t->room_nodes)
    t->room_nodes = p->cache_bytes / (64 * sizeof(sd_node_t));
  if (t->room_nodes < 64)
    t->room_nodes = 64;
  /* writers preferred: a stream of read-locked queries from other threads would starve the
   * thread that must refine */
  if (sd__rwlock_init(&t->lock) != 0) {
    sd__free(a, t, sizeof *t);
    return sd__fail(err, errlen, SD_ERR_OUT_OF_MEMORY, "cannot create the tree's lock");
  }
  if (sd__waiters_init(&t->waiters) != 0) {
    pthread_rwlock_destroy(&t->lock);
    sd__free(a, t, sizeof *t);
    return sd__fail(err, errlen, SD_ERR_OUT_OF_MEMORY, "cannot create the tree's lock");
  }
  st = sd_nodes_new(256, &t->alloc, &t->nodes);
  if (st == SD_OK)
    st = sd_verts_new(p->channels, 256, &t->alloc, &t->verts);
  if (st != SD_OK) {
    sd_tree_destroy(t);
    return sd__fail(err, errlen, st, "out of memory while creating the tree");
  }
  *out = t;
  return SD_OK;
}

sd_status_t
sd_tree_new(const sd_tree_params_t *p, sd_tree_t **out, char *err, size_t errlen)
{
  if (!out)
    return sd__fail(err, errlen, SD_ERR_INVALID_ARGUMENT, "no place for the tree (out is NULL)");
  *out = NULL;
  if (!p || !p->sample)
    return sd__fail(err, errlen, SD_ERR_INVALID_ARGUMENT, "no sampling callback");
  sd_tree_t *t;
  sd_status_t st = sd__tree_alloc(p, &t, err, errlen);
  if (st != SD_OK)
    return st;
  st = sd_nodes_add_roots(t->nodes);
  for (int c = 0; st == SD_OK && c < (1 << SD_DIM); c++) {
    sd_coord_t x[SD_DIM];
    double pt[SD_DIM];
    for (int j = 0; j < SD_DIM; j++) {
      x[j] = (c >> j & 1) ? SD_N : 0;
      pt[j] = (double)x[j];
    }
    float *vals;
    st = sd_verts_insert(t->verts, sd_vertex_key(x), &vals, NULL);
    if (st == SD_OK && sample_at(t, pt, vals) != 0)
      st = SD_ERR_CALLBACK;
    t->samples++;
    t->vertex_samples++;
  }
  if (st != SD_OK) {
    sd_tree_destroy(t);
    return sd__fail(err, errlen, st, "%s while creating the tree",
                    st == SD_ERR_CALLBACK ? "the sampling callback failed" : sd_status_string(st));
  }
  note_peak(t);
  *out = t;
  return SD_OK;
}

void
sd_tree_destroy(sd_tree_t *t)
{
  if (!t)
    return;
  sd_allocator_t a = t->alloc;
  sd_nodes_destroy(t->nodes);
  sd_verts_destroy(t->verts);
  sd_verts_destroy(t->aux);
  if (t->orphans)
    sd__free(&a, t->orphans, t->cap_orphans * sizeof *t->orphans);
  sd__waiters_destroy(&t->waiters);
  pthread_rwlock_destroy(&t->lock);
  sd__free(&a, t, sizeof *t);
}

/* ---- queries ------------------------------------------------------------------------------ */

/* Answer from leaf s (its vertices sampled): interpolate, count, stamp. */
static void
answer(sd_tree_t *t, sd_node_t *n, const sd_simplex_t *s, const double lambda[SD_CORNERS],
       const float *vals[SD_CORNERS], unsigned flags, uint32_t now, int hanging,
       sd_query_result_t *res)
{
  ATOMIC_STORE(&n->stamp, now);
  if (!res)
    return;
  res->leaf = *s;
  memcpy(res->lambda, lambda, sizeof res->lambda);
  res->hanging = 0;
  if (!(flags & SD_QUERY_INTERPOLATE)) {
    res->answer = SD_ANSWER_NONE;
    return;
  }
  for (int c = 0; c < t->p.channels; c++) {
    double acc = 0.0;
    for (int i = 0; i < SD_CORNERS; i++)
      acc += lambda[i] * (double)vals[i][c];
    res->values[c] = acc;
  }
  uint32_t f = ATOMIC_LOAD(&n->flags);
  if (f & SD_NODE_DEPTH_STOP) {
    res->answer = (f & SD_NODE_RES_STOP) ? SD_ANSWER_RES_STOP : SD_ANSWER_DEPTH_STOP;
    ATOMIC_ADD(&t->depth_answers, 1);
  } else {
    res->answer = (f & SD_NODE_FINAL) ? SD_ANSWER_INTERPOLATED : SD_ANSWER_NOT_FINAL;
    ATOMIC_ADD(&t->interpolated, 1);
  }
  if (n->queries != UINT32_MAX)
    ATOMIC_ADD(&n->queries, 1);
  /* hanging < 0: not known yet (the exact test costs 10 lookups; compatible meshes have none) */
  if (hanging < 0)
    hanging = t->p.mode != SD_REFINE_COMPATIBLE && hanging_at(t, s, -1);
  if (hanging) {
    res->hanging = 1;
    ATOMIC_ADD(&t->hanging_answers, 1);
  }
}

/* SD_ERROR_SURPLUS of leaf s (level > 0, vertices sampled: vals): the distance between the
 * value at the vertex its parent's bisection made and the mean of the values at the two ends of
 * the parent's refinement edge. -1 if an end is not stored or not sampled (then the caller uses
 * the vertex spread). */
static double
surplus(const sd_tree_t *t, const sd_simplex_t *s, const float *vals[SD_CORNERS])
{
  sd_simplex_t p;
  sd_coord_t v[SD_CORNERS][SD_DIM];
  float mean[SD_MAX_CHANNELS];
  sd_simplex_parent(s, &p);
  const int k = sd_simplex_tag(&p); /* the new vertex sits at position k in both children */
  sd_simplex_vertices(&p, v);
  const float *a = sd_verts_find(t->verts, sd_vertex_key(v[0]));
  const float *b = sd_verts_find(t->verts, sd_vertex_key(v[k]));
  if (!a || !b || sd__is_pending(a) || sd__is_pending(b))
    return -1.0;
  for (int c = 0; c < t->p.channels; c++)
    mean[c] = 0.5f * (a[c] + b[c]);
  return distance(t, vals[k], mean);
}

/* parent_factor: 1 if s's parent was decided with an error above parent_factor x threshold. */
static int
parent_too_rough(const sd_tree_t *t, const sd_simplex_t *s)
{
  if (s->level == 0)
    return 0;
  sd_simplex_t p;
  sd_simplex_parent(s, &p);
  const sd_node_t *n = sd_nodes_find(t->nodes, sd_simplex_key(&p));
  return n && n->error >= 0.0f && (double)n->error > t->p.parent_factor * t->p.threshold;
}

/* What the refinement loop does next at a leaf. */
enum { STEP_ANSWER, STEP_SPLIT, STEP_SAMPLE_BARY };

/* Evaluate leaf s (write lock held, vertices sampled) and decide. Sets the final flags. */
static int
decide(sd_tree_t *t, sd_node_t *n, const sd_simplex_t *s, const float *vals[SD_CORNERS], int clean,
       int *forced)
{
  *forced = must_split(t, s, clean);
  if (*forced) {
    n->flags &= ~(uint32_t)(SD_NODE_FINAL | SD_NODE_DEPTH_STOP | SD_NODE_RES_STOP);
    return STEP_SPLIT;
  }
  if (n->flags & SD_NODE_FINAL)
    return STEP_ANSWER;
  if (n->error < 0.0f) {
    if (t->p.error_measure == SD_ERROR_BARYCENTER)
      return STEP_SAMPLE_BARY;
    double e = -1.0;
    if (t->p.error_measure == SD_ERROR_SURPLUS && s->level > 0)
      e = surplus(t, s, vals);
    if (e < 0.0) {
      e = 0.0;
      for (int i = 0; i < SD_CORNERS; i++)
        for (int j = i + 1; j < SD_CORNERS; j++) {
          double d = distance(t, vals[i], vals[j]);
          if (d > e)
            e = d;
        }
    }
    n->error = stored_error(e);
  }
  const int at_depth = s->level >= t->p.max_depth || s->level >= SD_MAX_LEVEL;
  if (s->level < t->p.min_depth && !at_depth)
    return STEP_SPLIT;
  int res_stop = 0;
  if (!at_depth && (t->p.min_cell > 0.0 || t->p.resolution)) {
    sd_coord_t v[SD_CORNERS][SD_DIM];
    double dv[SD_CORNERS][SD_DIM];
    sd_simplex_vertices(s, v);
    for (int i = 0; i < SD_CORNERS; i++) {
      double pv[SD_DIM];
      for (int j = 0; j < SD_DIM; j++)
        pv[j] = (double)v[i][j];
      sd_tree_to_domain(t, pv, dv[i]);
    }
    if (t->p.resolution) {
      res_stop = t->p.resolution(t->p.resolution_user, s, (const double(*)[SD_DIM])dv,
                                 (double)n->error);
      if (res_stop == SD_RESOLUTION_SPLIT)
        return STEP_SPLIT; /* coarser than the predicate allows, whatever its error */
      if (res_stop == SD_RESOLUTION_DIRECT) {
        n->flags |= SD_NODE_FINAL | SD_NODE_RES_STOP | SD_NODE_DEPTH_STOP;
        return STEP_ANSWER; /* evaluate directly, whatever its error */
      }
    }
    if (t->p.min_cell > 0.0 && !res_stop) {
      const int k = sd_simplex_tag(s);
      double len2 = 0.0;
      for (int j = 0; j < SD_DIM; j++)
        len2 += (dv[k][j] - dv[0][j]) * (dv[k][j] - dv[0][j]);
      res_stop = sqrt(len2) < t->p.min_cell;
    }
  }
  if ((double)n->error <= t->p.threshold && !(t->p.parent_factor > 0.0 && !at_depth &&
                                               parent_too_rough(t, s))) {
    n->flags |= SD_NODE_FINAL;
    return STEP_ANSWER;
  }
  if (at_depth) {
    n->flags |= SD_NODE_FINAL | SD_NODE_DEPTH_STOP;
    return STEP_ANSWER;
  }
  if (res_stop) {
    /* DIRECT: final, but answered like the depth constraint (evaluate directly) */
    n->flags |= SD_NODE_FINAL | SD_NODE_RES_STOP |
                (res_stop == SD_RESOLUTION_DIRECT ? SD_NODE_DEPTH_STOP : 0u);
    return STEP_ANSWER;
  }
  return STEP_SPLIT;
}

static void
wake_waiters(sd_tree_t *t)
{
  sd__waiters_wake(&t->waiters);
}

/* Remember n orphaned vertices for retry_orphans (write lock held). Without memory for the list
 * they are still sampled again by the queries whose leaves need them. */
static void
note_orphans(sd_tree_t *t, const sd_key_t *keys, size_t n)
{
  if (t->n_orphans + n > t->cap_orphans) {
    size_t cap = t->cap_orphans ? 2 * t->cap_orphans : 64;
    while (cap < t->n_orphans + n)
      cap *= 2;
    sd_key_t *k = sd__alloc(&t->alloc, cap * sizeof *k);
    if (!k)
      return;
    if (t->n_orphans)
      memcpy(k, t->orphans, t->n_orphans * sizeof *k);
    if (t->orphans)
      sd__free(&t->alloc, t->orphans, t->cap_orphans * sizeof *k);
    t->orphans = k;
    t->cap_orphans = cap;
  }
  memcpy(t->orphans + t->n_orphans, keys, n * sizeof *keys);
  t->n_orphans += n;
}

/* Sample the owned pending vertices with no lock held, then store them under the write lock
 * (which the caller holds again on return). When the callback fails, the samples taken before
 * are stored and the rest are orphaned (the next query that needs one samples it again).
 * own is empty on return. */
static sd_status_t
sample_owned(sd_tree_t *t, owned_t *own)
{
  const int K = t->p.channels;
  float local[64 * 4];
  const size_t need = own->n * (size_t)K;
  float *buf = need <= sizeof local / sizeof local[0] ? NULL : sd__alloc(&t->alloc, need * sizeof *buf);
  /* without memory for one buffer, sample in chunks through the local one: failing here would
   * leave the vertices pending for ever, and the tree unusable */
  float *b = buf ? buf : local;
  const size_t chunk = buf ? own->n : sizeof local / sizeof local[0] / (size_t)K;
  int failed = 0;
  sd__sampler_t me;
  for (size_t i0 = 0; i0 < own->n && !failed; i0 += chunk) {
    const size_t i1 = own->n - i0 < chunk ? own->n : i0 + chunk;
    size_t got = i0; /* samples of this chunk taken so far */
    sd__samplers_push(&t->samplers, &me);
    pthread_rwlock_unlock(&t->lock);
    for (; got < i1 && !failed; got++) {
      sd_coord_t x[SD_DIM];
      double p[SD_DIM];
      sd_vertex_from_key(own->keys[got], x);
      for (int j = 0; j < SD_DIM; j++)
        p[j] = (double)x[j];
      failed = sample_at(t, p, b + (got - i0) * (size_t)K);
    }
    if (failed)
      got--; /* the last one tried is the one that failed */
    wrlock(t);
    sd__samplers_pop(&t->samplers, &me);
    for (size_t i = i0; i < got; i++) {
      float *v = sd_verts_find(t->verts, own->keys[i]);
      if (v)
        memcpy(v, b + (i - i0) * (size_t)K, (size_t)K * sizeof *v);
    }
    t->samples += got - i0 + (size_t)failed;
    t->vertex_samples += got - i0;
    if (failed) {
      for (size_t i = got; i < own->n; i++) {
        float *v = sd_verts_find(t->verts, own->keys[i]);
        if (v)
          mark_orphan(v);
      }
      note_orphans(t, own->keys + got, own->n - got);
    }
  }
  wake_waiters(t);
  if (buf)
    sd__free(&t->alloc, buf, need * sizeof *buf);
  own->n = 0;
  return failed ? SD_ERR_CALLBACK : SD_OK;
}

/* Take over every orphan the list knows (write lock held) and sample them: the retry of the
 * next refining query. What fails again is orphaned again; the caller's query goes on either
 * way (it fails only on its own samples). */
static void
retry_orphans(sd_tree_t *t)
{
  owned_t own;
  own.keys = own.inline_keys;
  own.n = 0;
  own.cap = sizeof own.inline_keys / sizeof own.inline_keys[0];
  size_t i = 0;
  for (; i < t->n_orphans; i++) {
    float *f = sd_verts_find(t->verts, t->orphans[i]);
    if (!f || !is_orphan(f))
      continue; /* sampled since by the query that needed it, or pruned */
    if (!owned_reserve(t, &own))
      break; /* out of memory: the rest wait for the next query */
    f[0] = NAN;
    own.keys[own.n++] = t->orphans[i];
  }
  memmove(t->orphans, t->orphans + i, (t->n_orphans - i) * sizeof *t->orphans);
  t->n_orphans -= i;
  if (own.n)
    (void)sample_owned(t, &own);
  owned_free(t, &own);
}

/* Take over the orphaned vertices of leaf s (write lock held) and sample them. SD_OK when
 * there were none or all are sampled now; SD_ERR_CALLBACK (they are orphaned again) or
 * SD_ERR_OUT_OF_MEMORY (they stay orphaned). */
static sd_status_t
resample_orphans(sd_tree_t *t, const sd_simplex_t *s)
{
  sd_coord_t v[SD_CORNERS][SD_DIM];
  owned_t own;
  own.keys = own.inline_keys;
  own.n = 0;
  own.cap = sizeof own.inline_keys / sizeof own.inline_keys[0];
  sd_simplex_vertices(s, v);
  for (int i = 0; i < SD_CORNERS; i++) {
    const sd_key_t key = sd_vertex_key(v[i]);
    float *f = sd_verts_find(t->verts, key);
    if (f && is_orphan(f)) {
      f[0] = NAN; /* pending again, ours to sample */
      own.keys[own.n++] = key; /* SD_CORNERS fit the inline keys */
    }
  }
  const sd_status_t st = own.n ? sample_owned(t, &own) : SD_OK;
  owned_free(t, &own);
  return st;
}

/* 1 if one of the values is an orphaned vertex's. */
static int
any_orphan(const float *vals[SD_CORNERS])
{
  for (int i = 0; i < SD_CORNERS; i++)
    if (vals[i] && is_orphan(vals[i]))
      return 1;
  return 0;
}

/* The barycentre sample of leaf s for the SD_ERROR_BARYCENTER measure (no lock held). A failed
 * sample fails this query only: e(S) stays unknown and the next query measures it again. */
static sd_status_t
measure_barycenter(sd_tree_t *t, const sd_simplex_t *s)
{
  sd_coord_t v[SD_CORNERS][SD_DIM];
  double b[SD_DIM] = {0};
  float fb[SD_MAX_CHANNELS];
  sd__sampler_t me;
  sd_simplex_vertices(s, v);
  for (int i = 0; i < SD_CORNERS; i++)
    for (int j = 0; j < SD_DIM; j++)
      b[j] += (double)v[i][j] / SD_CORNERS;
  sd__samplers_push(&t->samplers, &me);
  pthread_rwlock_unlock(&t->lock);
  int failed = sample_at(t, b, fb);
  wrlock(t);
  sd__samplers_pop(&t->samplers, &me);
  t->samples++;
  if (failed)
    return SD_ERR_CALLBACK;
  sd_node_t *n = sd_nodes_find(t->nodes, sd_simplex_key(s));
  const float *vals[SD_CORNERS];
  if (!n || (n->flags & SD_NODE_REFINED) || n->error >= 0.0f || vertex_values(t, s, vals) != 1)
    return SD_OK; /* changed meanwhile: the loop looks again */
  float fi[SD_MAX_CHANNELS];
  for (int c = 0; c < t->p.channels; c++) {
    double acc = 0.0;
    for (int i = 0; i < SD_CORNERS; i++)
      acc += (double)vals[i][c] / SD_CORNERS;
    fi[c] = (float)acc;
  }
  n->error = stored_error(distance(t, fb, fi));
  return SD_OK;
}

/* Wait for another thread's samples (a vertex we need is pending): sleep until some pending
 * vertices get their values, then take the lock again and look again. The timeout only guards
 * against a lost wake-up; correctness does not depend on it. */
static void
wait_for_others(sd_tree_t *t, int write)
{
  const uint64_t gen = sd__waiters_gen(&t->waiters);
  pthread_rwlock_unlock(&t->lock);
  sd__waiters_sleep(&t->waiters, gen);
  if (write)
    wrlock(t);
  else
    rdlock(t);
}

/* p's leaf from a simplex s that contains p (lambda: p's barycentrics in s), stored or not: if
 * s is not stored, its nearest stored ancestor is p's leaf (a refined node has both children);
 * if it is refined, descend. NULL when that takes more than a few lookups (the caller then
 * searches from the roots). */
static sd_node_t *
locate_from(const sd_tree_t *t, const double p[SD_DIM], sd_simplex_t *s,
            double lambda[SD_CORNERS])
{
  sd_node_t *n = sd_nodes_find(t->nodes, sd_simplex_key(s));
  for (int up = 0; !n && up < 4 && s->level > 0; up++) {
    sd_simplex_parent(s, s);
    if ((n = sd_nodes_find(t->nodes, sd_simplex_key(s))) != NULL)
      sd_simplex_barycentric(s, p, lambda);
  }
  while (n && (ATOMIC_LOAD(&n->flags) & SD_NODE_REFINED) && s->level < SD_MAX_LEVEL) {
    sd_simplex_descend(s, lambda);
    n = sd_nodes_find(t->nodes, sd_simplex_key(s));
  }
  return n && !(ATOMIC_LOAD(&n->flags) & SD_NODE_REFINED) ? n : NULL;
}

static int
all_nonnegative(const double lambda[SD_CORNERS])
{
  int inside = 1;
  for (int i = 0; i < SD_CORNERS; i++)
    inside &= lambda[i] >= 0.0;
  return inside;
}

/* Locate p's leaf near the cursor's last leaf: coherent points land in that leaf (refined since,
 * or not) or, when they have crossed one of its facets, in the neighbour across it (same level,
 * finer or coarser). That costs a lookup or two instead of a search from the roots, which is
 * the fallback. */
static sd_node_t *
locate_near(const sd_tree_t *t, const sd_tree_cursor_t *c, const double p[SD_DIM], sd_simplex_t *s,
            double lambda[SD_CORNERS])
{
  if (c && c->leaf.level >= 0) {
    sd_simplex_barycentric(&c->leaf, p, lambda);
    int start = all_nonnegative(lambda);
    if (start) {
      *s = c->leaf;
    } else {
      int i = 0, nonshared;
      for (int k = 1; k < SD_CORNERS; k++)
        if (lambda[k] < lambda[i])
          i = k;
      if (sd_simplex_neighbor(&c->leaf, i, s, &nonshared)) {
        sd_simplex_barycentric(s, p, lambda);
        start = all_nonnegative(lambda);
      }
      /* across an edge or a vertex instead: a near ancestor of the leaf holds p */
      if (!start)
        *s = c->leaf;
      for (int up = 0; !start && up < 6 && s->level > 0; up++) {
        sd_simplex_parent(s, s);
        sd_simplex_barycentric(s, p, lambda);
        start = all_nonnegative(lambda);
      }
    }
    sd_node_t *n = start ? locate_from(t, p, s, lambda) : NULL;
    if (n)
      return n;
  }
  return sd_nodes_locate_fast(t->nodes, p, s, lambda);
}

/* Fill cursor c with leaf s (node n, vertex values vals) that just answered, lock held: valid
 * until the next write. hanging: the answer's hanging flag, -1 when it was not computed. */
static void
remember(const sd_tree_t *t, sd_tree_cursor_t *c, sd_node_t *n, const sd_simplex_t *s,
         const float *vals[SD_CORNERS], int hanging)
{
  const uint32_t f = ATOMIC_LOAD(&n->flags);
  c->epoch = t->epoch;
  c->leaf = *s;
  c->node = n;
  memcpy(c->vals, vals, sizeof c->vals);
  c->answer = (f & SD_NODE_DEPTH_STOP) ? ((f & SD_NODE_RES_STOP) ? SD_ANSWER_RES_STOP
                                                                 : SD_ANSWER_DEPTH_STOP)
              : (f & SD_NODE_FINAL)    ? SD_ANSWER_INTERPOLATED
                                       : SD_ANSWER_NOT_FINAL;
  c->hanging = hanging >= 0 ? hanging
               : t->p.mode != SD_REFINE_COMPATIBLE && hanging_at(t, s, -1);
}

/* sd_tree_query, with cursor c (may be NULL) as the locate hint and filled with the answering
 * leaf (or reset, level -1, when the query fails). */
static sd_status_t
query(sd_tree_t *t, const double x[SD_DIM], unsigned flags, sd_query_result_t *res,
      sd_tree_cursor_t *c)
{
  double p[SD_DIM], lambda[SD_CORNERS];
  sd_tree_from_domain(t, x, p);
  sd_simplex_t s;
  sd_node_t *n;
  const float *vals[SD_CORNERS];
  sd_status_t st = SD_OK;

  /* fast path: the leaf is already final (or we only interpolate) */
  rdlock(t);
  if (t->samplers && sd__samplers_has_self(t->samplers)) {
    pthread_rwlock_unlock(&t->lock);
    return SD_ERR_INVALID_ARGUMENT; /* from this tree's own sampling callback */
  }
  const uint32_t now = ATOMIC_ADD(&t->clock, 1) + 1;
  ATOMIC_ADD(&t->queries, 1);
  int located; /* s and lambda hold p's leaf, found under this hold of the read lock */
  for (;;) {
    located = 0;
    if ((flags & SD_QUERY_REFINE) && t->n_orphans)
      break; /* samples failed before: a refining query retries them (the write path) */
    n = locate_near(t, c, p, &s, lambda);
    located = 1;
    if (!n) {
      st = SD_ERR_FORMAT;
      break;
    }
    int hanging = -1;
    if (flags & SD_QUERY_REFINE) {
      if (!(ATOMIC_LOAD(&n->flags) & SD_NODE_FINAL))
        break;
      if (t->p.mode == SD_REFINE_ON_DEMAND) {
        if (must_split(t, &s, -1))
          break;
        if (t->p.ondemand_test == SD_ONDEMAND_VERTEX_HASH && s.level < SD_MAX_LEVEL)
          hanging = 0; /* the same test just said so (it is skipped at the deepest level) */
      }
    }
    int have = vertex_values(t, &s, vals);
    if (have < 0) {
      st = SD_ERR_FORMAT;
      break;
    }
    if (have == 0) {
      if (any_orphan(vals)) {
        /* a failed sample left it: take it over under the write lock */
        pthread_rwlock_unlock(&t->lock);
        wrlock(t);
        st = resample_orphans(t, &s);
        pthread_rwlock_unlock(&t->lock);
        if (st != SD_OK)
          return st;
        rdlock(t);
        continue;
      }
      wait_for_others(t, 0);
      continue;
    }
    answer(t, n, &s, lambda, vals, flags, now, hanging, res);
    if (c)
      remember(t, c, n, &s, vals, res && res->answer != SD_ANSWER_NONE ? res->hanging : hanging);
    pthread_rwlock_unlock(&t->lock);
    return SD_OK;
  }
  const uint64_t seen = t->epoch; /* the tree as the read pass located s in it */
  pthread_rwlock_unlock(&t->lock);
  if (st != SD_OK)
    return st;

  /* refinement, under the write lock */
  owned_t own;
  own.keys = own.inline_keys;
  own.n = 0;
  own.cap = sizeof own.inline_keys / sizeof own.inline_keys[0];
  wrlock(t);
  if (t->n_orphans)
    retry_orphans(t); /* samples that failed before: the callback may work again */
  /* 0: s and lambda are already p's leaf: nobody wrote since the read pass found it (our own
   * wrlock is the one epoch step), or we just bisected and descended */
  int relocate = !located || t->epoch != seen + 1;
  int clean = -1;   /* >= 0: only s's edges at this vertex need the on-demand test */
  for (;;) {
    n = relocate ? NULL : sd_nodes_find(t->nodes, sd_simplex_key(&s));
    if (!n || (n->flags & SD_NODE_REFINED)) {
      n = sd_nodes_locate_fast(t->nodes, p, &s, lambda);
      clean = -1;
    }
    relocate = 1;
    if (!n) {
      st = SD_ERR_FORMAT;
      break;
    }
    n->stamp = now; /* the leaf in use is the newest: a prune keeps it */
    int have = vertex_values(t, &s, vals);
    if (have < 0) {
      st = SD_ERR_FORMAT;
      break;
    }
    if (have == 0) {
      if (any_orphan(vals)) {
        st = resample_orphans(t, &s);
        if (st != SD_OK)
          break;
        continue;
      }
      wait_for_others(t, 1);
      continue;
    }
    int forced;
    int step = decide(t, n, &s, vals, clean, &forced);
    clean = -1;
    if (step == STEP_ANSWER) {
      /* on-demand with the exact test: decide just found no hanging vertex (else it splits) */
      const int hanging = t->p.mode == SD_REFINE_ON_DEMAND &&
                                  t->p.ondemand_test == SD_ONDEMAND_VERTEX_HASH &&
                                  s.level < SD_MAX_LEVEL
                              ? 0
                              : -1;
      answer(t, n, &s, lambda, vals, flags, now, hanging, res);
      if (c)
        remember(t, c, n, &s, vals, res && res->answer != SD_ANSWER_NONE ? res->hanging : hanging);
      break;
    }
    if (step == STEP_SAMPLE_BARY) {
      st = measure_barycenter(t, &s);
      if (st != SD_OK)
        break;
      continue;
    }
    st = ensure_room(t, now);
    if (st != SD_OK)
      break;
    /* the prune may have moved slots; find the leaf again before splitting it */
    if (!sd_nodes_find(t->nodes, sd_simplex_key(&s)))
      continue;
    st = t->p.mode == SD_REFINE_COMPATIBLE ? compat_bisect(t, &s, &own, now)
                                           : bisect_one(t, &s, &own, now);
    const uint64_t epoch = t->epoch;
    if (st == SD_OK && own.n)
      st = sample_owned(t, &own);
    note_peak(t);
    if (st != SD_OK)
      break;
    /* nobody else held the write lock meanwhile: the tree is as we left it, so the next leaf
     * is a child of s, one step down instead of a walk from the root */
    if (t->epoch <= epoch + 1 && s.level < SD_MAX_LEVEL) {
      const int k = sd_simplex_tag(&s); /* the new vertex's position in both children */
      sd_simplex_descend(&s, lambda);
      relocate = 0;
      if (!forced && t->p.mode == SD_REFINE_ON_DEMAND)
        clean = k;
    }
  }
  /* a step that failed (out of memory, say) may have split whole stars first: sample their new
   * vertices, so that none is left pending and the tree stays usable (a sample that fails
   * orphans them: a later query samples them again) */
  if (own.n)
    (void)sample_owned(t, &own);
  pthread_rwlock_unlock(&t->lock);
  owned_free(t, &own);
  return st;
}

/* The checks every query makes first: a tree, a point without NaN, known flags. */
static int
query_args_ok(const sd_tree_t *t, const double x[SD_DIM], unsigned flags)
{
  if (!t || !x || (flags & ~(unsigned)(SD_QUERY_REFINE | SD_QUERY_INTERPOLATE)))
    return 0;
  for (int j = 0; j < SD_DIM; j++)
    if (x[j] != x[j])
      return 0;
  return 1;
}

sd_status_t
sd_tree_query(sd_tree_t *t, const double x[SD_DIM], unsigned flags, sd_query_result_t *res)
{
  if (!query_args_ok(t, x, flags))
    return SD_ERR_INVALID_ARGUMENT;
  return query(t, x, flags, res, NULL);
}

/* ---- statistics, cracks, checks --------------------------------------------------------- */

void
sd_tree_stats(const sd_tree_t *t, sd_tree_stats_t *st)
{
  if (!st)
    return;
  memset(st, 0, sizeof *st);
  if (!t)
    return;
  st->samples = t->samples;
  st->vertex_samples = t->vertex_samples;
  st->bisections = t->bisections;
  st->prunes = t->prunes;
  st->pruned_nodes = t->pruned_nodes;
  st->pruned_vertices = t->pruned_vertices;
  st->queries = t->queries;
  st->interpolated = t->interpolated;
  st->depth_answers = t->depth_answers;
  st->hanging_answers = t->hanging_answers;
  st->cursor_hits = t->cursor_hits;
  st->nodes = sd_nodes_count(t->nodes);
  st->vertices = sd_verts_count(t->verts);
  st->bytes = tree_bytes(t);
  st->peak_bytes = t->peak_bytes > st->bytes ? t->peak_bytes : st->bytes;
  size_t cur = 0;
  const sd_node_t *n;
  while ((n = sd_nodes_next(t->nodes, &cur)) != NULL) {
    if (n->flags & SD_NODE_REFINED)
      continue;
    int level = key_level(n->key);
    st->leaves++;
    st->depth_histogram[level]++;
    if (level > st->max_level)
      st->max_level = level;
    if (n->flags & SD_NODE_FINAL)
      st->final_leaves++;
    if (n->flags & SD_NODE_DEPTH_STOP)
      st->depth_stopped++;
  }
}

void
sd_tree_cracks(const sd_tree_t *t, sd_crack_stats_t *cs)
{
  if (!cs)
    return;
  memset(cs, 0, sizeof *cs);
  if (!t)
    return;
  size_t cur = 0;
  const sd_node_t *n;
  while ((n = sd_nodes_next(t->nodes, &cur)) != NULL) {
    sd_simplex_t s;
    if (!sd_simplex_from_key(n->key, &s))
      continue;
    int cracked = 0;
    if (!(n->flags & SD_NODE_REFINED)) {
      cracked = hanging_at(t, &s, -1);
      if (n->flags & SD_NODE_FINAL) {
        cs->final_leaves++;
        cs->cracked_leaves += (uint64_t)cracked;
      }
    } else {
      cracked = 1; /* it answered, then split: its answers disagree with the finer mesh */
    }
    cs->answered += n->queries;
    if (cracked)
      cs->cracked_answers += n->queries;
  }
}

sd_status_t
sd_tree_check(const sd_tree_t *t, char *err, size_t errlen)
{
  if (!t)
    return sd__fail(err, errlen, SD_ERR_INVALID_ARGUMENT, "no tree");
  size_t cur = 0;
  const sd_node_t *n;
  uint64_t roots = 0;
  while ((n = sd_nodes_next(t->nodes, &cur)) != NULL) {
    sd_simplex_t s;
    if (!sd_simplex_from_key(n->key, &s))
      return sd__fail(err, errlen, SD_ERR_FORMAT, "node key %016llx is not a valid code",
                      (unsigned long long)n->key);
    if (s.level == 0) {
      roots++;
    } else {
      sd_simplex_t par;
      sd_simplex_parent(&s, &par);
      const sd_node_t *pn = sd_nodes_find(t->nodes, sd_simplex_key(&par));
      if (!pn || !(pn->flags & SD_NODE_REFINED))
        return sd__fail(err, errlen, SD_ERR_FORMAT,
                        "node %016llx at level %d has no refined parent",
                        (unsigned long long)n->key, s.level);
    }
    if (n->flags & SD_NODE_REFINED) {
      if (s.level >= SD_MAX_LEVEL)
        return sd__fail(err, errlen, SD_ERR_FORMAT, "refined node at the deepest level");
      for (int c = 0; c < 2; c++) {
        sd_simplex_t ch;
        sd_simplex_child(&s, c, &ch);
        if (!sd_nodes_find(t->nodes, sd_simplex_key(&ch)))
          return sd__fail(err, errlen, SD_ERR_FORMAT, "refined node %016llx lacks child %d",
                          (unsigned long long)n->key, c);
      }
      if (n->flags & (SD_NODE_FINAL | SD_NODE_DEPTH_STOP))
        return sd__fail(err, errlen, SD_ERR_FORMAT, "refined node flagged final");
      continue;
    }
    const float *vals[SD_CORNERS];
    int have = vertex_values(t, &s, vals);
    if (have < 0)
      return sd__fail(err, errlen, SD_ERR_FORMAT, "leaf %016llx lacks a vertex",
                      (unsigned long long)n->key);
    if (n->flags & SD_NODE_FINAL) {
      if (have == 0)
        return sd__fail(err, errlen, SD_ERR_FORMAT, "final leaf with an unsampled vertex");
      int depth_stop = (n->flags & SD_NODE_DEPTH_STOP) != 0;
      int res_stop = (n->flags & SD_NODE_RES_STOP) != 0;
      int ok_error = n->error >= 0.0f && (double)n->error <= t->p.threshold;
      int ok_depth = s.level >= t->p.max_depth || s.level >= SD_MAX_LEVEL;
      if (!(ok_error || (depth_stop && ok_depth) || res_stop))
        return sd__fail(err, errlen, SD_ERR_FORMAT,
                        "final leaf at level %d has e(S) = %g above the threshold %g",
                        s.level, (double)n->error, t->p.threshold);
      if (depth_stop && !ok_depth && !res_stop)
        return sd__fail(err, errlen, SD_ERR_FORMAT, "depth-stopped leaf above the constraint");
    }
    if (t->p.mode == SD_REFINE_COMPATIBLE && hanging_at(t, &s, -1))
      return sd__fail(err, errlen, SD_ERR_FORMAT,
                      "compatible tree has a hanging vertex on leaf %016llx (level %d)",
                      (unsigned long long)n->key, s.level);
  }
  if (roots != SD_ROOTS)
    return sd__fail(err, errlen, SD_ERR_FORMAT, "%llu roots instead of %d",
                    (unsigned long long)roots, SD_ROOTS);
  return SD_OK;
}

uint64_t
sd_tree_reopen_resolution_stops(sd_tree_t *t)
{
  const uint32_t stop = SD_NODE_FINAL | SD_NODE_RES_STOP | SD_NODE_DEPTH_STOP;
  uint64_t n = 0;
  size_t cur = 0;
  sd_node_t *node;
  while ((node = (sd_node_t *)sd_nodes_next(t->nodes, &cur)) != NULL)
    if ((node->flags & SD_NODE_RES_STOP) && !(node->flags & SD_NODE_REFINED)) {
      node->flags &= ~stop;
      n++;
    }
  if (n)
    t->epoch++; /* cursors remember how their leaf answered: that changed */
  return n;
}

const sd_node_t *
sd_tree_next_node(const sd_tree_t *t, size_t *cursor)
{
  if (!t || !cursor)
    return NULL;
  return sd_nodes_next(t->nodes, cursor);
}

const float *
sd_tree_vertex(const sd_tree_t *t, const sd_coord_t x[SD_DIM])
{
  if (!t || !x)
    return NULL;
  for (int j = 0; j < SD_DIM; j++)
    if (x[j] < 0 || x[j] > SD_N)
      return NULL; /* off the lattice: its key would wrap onto another point's */
  const float *v = sd_verts_find(t->verts, sd_vertex_key(x));
  return v && !sd__is_pending(v) ? v : NULL;
}

const sd_nodes_t *
sd_tree_nodes(const sd_tree_t *t)
{
  if (!t)
    return NULL;
  return t->nodes;
}

const sd_verts_t *
sd_tree_verts(const sd_tree_t *t)
{
  if (!t)
    return NULL;
  return t->verts;
}

const sd_tree_params_t *
sd_tree_params(const sd_tree_t *t)
{
  if (!t)
    return NULL;
  return &t->p;
}

float
sd_tree_node_aux(const sd_tree_t *t, sd_key_t key)
{
  const float *v = t && t->aux ? sd_verts_find(t->aux, key) : NULL;
  return v ? v[0] : NAN;
}

/* ---- coherent queries ---------------------------------------------------------------------- */

void
sd_tree_cursor_init(sd_tree_cursor_t *c)
{
  if (!c)
    return;
  memset(c, 0, sizeof *c);
  c->leaf.level = -1;
}

sd_status_t
sd_tree_query_cursor(sd_tree_t *t, const double x[SD_DIM], unsigned flags, sd_tree_cursor_t *c,
                     sd_query_result_t *res)
{
  if (!query_args_ok(t, x, flags) || !c)
    return SD_ERR_INVALID_ARGUMENT;
  double p[SD_DIM], lambda[SD_CORNERS];
  sd_tree_from_domain(t, x, p);
  rdlock(t);
  if (t->samplers && sd__samplers_has_self(t->samplers)) {
    pthread_rwlock_unlock(&t->lock);
    return SD_ERR_INVALID_ARGUMENT; /* from this tree's own sampling callback */
  }
  /* the same leaf, and nothing changed since it answered: answer from the cached values */
  if (c->leaf.level >= 0 && c->epoch == t->epoch &&
      (!(flags & SD_QUERY_REFINE) || c->answer != SD_ANSWER_NOT_FINAL)) {
    sd_simplex_barycentric(&c->leaf, p, lambda);
    int inside = 1;
    for (int i = 0; i < SD_CORNERS; i++)
      inside &= lambda[i] >= 0.0;
    if (inside) {
      const uint32_t now = ATOMIC_ADD(&t->clock, 1) + 1;
      ATOMIC_ADD(&t->queries, 1);
      ATOMIC_ADD(&t->cursor_hits, 1);
      answer(t, c->node, &c->leaf, lambda, c->vals, flags, now, c->hanging, res);
      pthread_rwlock_unlock(&t->lock);
      return SD_OK;
    }
  }
  pthread_rwlock_unlock(&t->lock);
  /* the full query, from the cursor's leaf, which it then remembers (refine-only queries too:
   * a build pass is as coherent) */
  sd_query_result_t local;
  if (!res)
    res = &local;
  sd_status_t st = query(t, x, flags, res, c);
  if (st != SD_OK)
    c->leaf.level = -1;
  return st;
}
