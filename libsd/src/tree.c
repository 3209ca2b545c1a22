/* tree.c: the adaptive sd-tree: sampling, termination, the three refinement modes, queries,
 * the LRU cache, statistics and invariant checks (paper §2.3-§3.2, docs/algorithms.md §7).
 *
 * Concurrency (see sd_tree.h and docs/libsd.md, "Threads"). Threads that work in different
 * parts of the domain never wait for each other:
 * - Lookups take no lock. A slot, once it holds a key, stays where it is until an exclusive
 *   section (table growth, pruning), so node and vertex pointers stay valid in between; the
 *   tables' claims insert a key with one compare-and-swap into an empty slot that already holds
 *   the new entry's payload (a node with e(S) unknown, a vertex pending: channel 0 NaN).
 * - A query holds the gate shared (a reader count on its own stripe) while it changes the
 *   structure, and never while sampling. Growth and pruning take the gate exclusive: every other
 *   thread waits for that section, and only for it.
 * - A bisection claims the node it splits (SD_NODE_PENDING, set and cleared with atomic
 *   operations on the node's flags), claims the children and the midpoint in the tables, and
 *   publishes the split by setting SD_NODE_REFINED with release order; a reader that sees the
 *   flag sees the children. A thread that finds the node claimed waits for that one bisection,
 *   which never waits for anything itself. A compatible closure claims the nodes of its stars one
 *   at a time; two closures that meet finish each other's stars (also a coarse star another
 *   closure is part way through: nodes.c, make_member).
 * - A new vertex is inserted pending by the thread whose claim created it; that thread samples
 *   it with no lock held and publishes the values (channel 0 last, release); another thread that
 *   needs it sleeps until then. So each vertex is sampled exactly once. Final leaves never have
 *   pending vertices, so answering from a final leaf never waits.
 * - Table slots are reserved per stripe in blocks; counters and the LRU clock live on stripes;
 *   so what every query writes is a cache line of its own thread.
 * - Region counters: inserting a vertex bumps, before and after the key appears, one counter per
 *   cube around it at a few cube levels; a cursor remembers the counter of a cube holding its
 *   leaf, so it knows in one load that no vertex can have appeared on the leaf's edges since its
 *   hanging test (which the on-demand mode must otherwise repeat).
 *
 * Failures. A sample that fails leaves its vertices *orphaned*: channel 0 holds a NaN with the
 * payload ORPHAN_BITS instead of the plain NaN of a vertex being sampled, so that no leaf using
 * them answers or becomes final, nobody waits for them, and a prune may drop them (nobody owns
 * them). A query that needs an orphan takes it over by turning channel 0 from ORPHAN_BITS to
 * NaN under orphan_mu (pending, owned by the winner, whom the others wait for) and samples it
 * again; it fails only if its own samples do. The next refining query also takes over every
 * orphan of the tree's list (orphan_mu guards the list; only a failed sample adds to it and only
 * a query that finds it non-empty takes it, so while no sample fails no query touches the mutex).
 * So a failed callback fails the queries that needed it, never the tree.
 *
 * Re-entry. A query from inside the tree's own sampling callback could wait for ever (for the
 * sample its own thread is taking, or at the gate for an exclusive section that waits for a
 * thread out of its shared section). It is refused (SD_ERR_INVALID_ARGUMENT): a thread that
 * samples registers a record on its stack with the stripe its thread id hashes to (gate.c,
 * sd__gate_sampling_begin), and every query first reads that stripe's count of samplers. No
 * thread-local or global state: the records are the tree's.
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

#define LOAD(p) __atomic_load_n((p), __ATOMIC_RELAXED)
#define STORE(p, v) __atomic_store_n((p), (v), __ATOMIC_RELAXED)
#define ADD(p, v) __atomic_fetch_add((p), (v), __ATOMIC_RELAXED)

/* How many table slots a stripe may hold in reserve at most (t->room_nodes: 2048 nodes, or
 * 1/64 of a cache budget's worth when that is smaller), and the headroom a growth adds. */
#define ROOM_NODES_MAX 2048
#define ROOM_NODES(t) ((t)->room_nodes)
#define ROOM_VERTS(t) ((t)->room_nodes / 4)

/* A compatible closure needs a growth before it can go on (internal status). */
#define NEED_ROOM ((sd_status_t)100)

/* Keys of the pending vertices one query owns: it samples them with no lock held. */
typedef struct {
  sd_key_t *keys;
  size_t n, cap;
  sd_key_t inline_keys[64];
} owned_t;

/* Table slots reserved for one step: what is left of them. */
typedef struct {
  int64_t nodes, verts;
} room_t;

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

/* The vertex filter's words for a vertex table of cap slots: 16 bits a slot, a power of 2. */
static size_t
filter_words_for(size_t cap)
{
  size_t w = 64;
  while (w < cap / 4)
    w *= 2;
  return w;
}

/* What the cache budget counts: the slot arrays (with the vertex filter) and the header. */
static size_t
budget_bytes(const sd_tree_t *t)
{
  return sizeof *t + sd_nodes_bytes(t->nodes) + sd_verts_bytes(t->verts) +
         t->filter_words * sizeof *t->filter + (t->aux ? sd_verts_bytes(t->aux) : 0);
}

/* Everything the tree holds: also its fixed per-thread stripes and region counters. */
static size_t
tree_bytes(const sd_tree_t *t)
{
  return budget_bytes(t) + t->gate.block_bytes + SD__REGIONS * sizeof *t->regions;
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

static int
timed(const sd_tree_t *t)
{
  return t->gate.timed;
}

/* ---- node and vertex fields that other threads change -------------------------------------- */

static uint32_t
node_flags(const sd_node_t *n)
{
  return __atomic_load_n(&n->flags, __ATOMIC_ACQUIRE);
}

static float
node_error(const sd_node_t *n)
{
  float e;
  __atomic_load(&n->error, &e, __ATOMIC_RELAXED);
  return e;
}

static void
set_error(sd_node_t *n, float e)
{
  __atomic_store(&n->error, &e, __ATOMIC_RELAXED);
}

/* Set bits on a node that is still a leaf; 0 if it was bisected meanwhile. */
static int
flags_set_leaf(sd_node_t *n, uint32_t bits)
{
  uint32_t f = __atomic_load_n(&n->flags, __ATOMIC_RELAXED);
  do {
    if (f & SD_NODE_REFINED)
      return 0;
  } while (!__atomic_compare_exchange_n(&n->flags, &f, f | bits, 1, __ATOMIC_RELAXED,
                                        __ATOMIC_RELAXED));
  return 1;
}

static void
flags_clear(sd_node_t *n, uint32_t bits)
{
  __atomic_fetch_and(&n->flags, ~bits, __ATOMIC_RELAXED);
}

/* A vertex being sampled by the thread that inserted it (channel 0 NaN). The load pairs with
 * the store that publishes the values: once it reads a value, the others are there. Sequentially
 * consistent for the sleep protocol (wait_for_others); on x86 that is a plain load. */
static int
pending(const float *v)
{
  float f;
  __atomic_load(v, &f, __ATOMIC_SEQ_CST);
  return f != f;
}

/* An orphaned vertex (see the top of this file): channel 0 is a NaN with this payload; a vertex
 * being sampled has the plain NAN (another payload). */
#define ORPHAN_BITS 0x7fc0a5a5u

static float
orphan_value(void)
{
  const uint32_t b = ORPHAN_BITS;
  float f;
  memcpy(&f, &b, sizeof f);
  return f;
}

static void
mark_orphan(float *v)
{
  float f = orphan_value();
  __atomic_store(v, &f, __ATOMIC_SEQ_CST); /* as a sample's publication (wait_for_others) */
}

static int
is_orphan(const float *v)
{
  float f;
  uint32_t b;
  __atomic_load(v, &f, __ATOMIC_SEQ_CST);
  memcpy(&b, &f, sizeof b);
  return b == ORPHAN_BITS;
}

/* Take orphan v over: 1 when this thread won it (it is pending again, this thread's to sample).
 * Takeovers are serialised by orphan_mu (they happen only after a failed sample, so the lock
 * costs the common path nothing): a thread that comes second sees the winner's pending value
 * and writes nothing. A compare-and-swap would be as correct, but ThreadSanitizer counts a
 * failed one as a write, which then races with every reader of the sample the winner publishes
 * (reported as a race, never seen as a wrong value). Only the vertex's owner turns it from
 * pending to orphaned, and only a takeover turns it back, so the test and the store under the
 * lock cannot interleave with another change. */
static int
adopt_orphan(sd_tree_t *t, float *v)
{
  pthread_mutex_lock(&t->orphan_mu);
  const int won = is_orphan(v);
  if (won) {
    float mine = NAN;
    __atomic_store(v, &mine, __ATOMIC_SEQ_CST);
  }
  pthread_mutex_unlock(&t->orphan_mu);
  return won;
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

/* e(S) as stored: a distance beyond float range (samples near FLT_MAX) saturates at FLT_MAX, so
 * that it stays finite (the dump format refuses infinite errors) and above every threshold. */
static float
stored_error(double e)
{
  return e < (double)FLT_MAX ? (float)e : FLT_MAX;
}

/* A final leaf at the depth or the caller's resolution limit: its queries are evaluated
 * directly (SD_ANSWER_DEPTH_STOP, SD_ANSWER_RES_STOP), never interpolated. */
static int
answers_directly(uint32_t flags)
{
  return (flags & (SD_NODE_FINAL | SD_NODE_DEPTH_STOP)) == (SD_NODE_FINAL | SD_NODE_DEPTH_STOP);
}

/* How a leaf with flags f answers. */
static sd_answer_t
answer_of(uint32_t f)
{
  if (f & SD_NODE_DEPTH_STOP)
    return (f & SD_NODE_RES_STOP) ? SD_ANSWER_RES_STOP : SD_ANSWER_DEPTH_STOP;
  return (f & SD_NODE_FINAL) ? SD_ANSWER_INTERPOLATED : SD_ANSWER_NOT_FINAL;
}

/* ---- stripes: per-thread counters, clock and reserved slots ---------------------------------- */

static sd__stripe_t *
stripe_of(sd_tree_t *t, sd_tree_cursor_t *c)
{
  if (!c)
    return sd__gate_thread_stripe(&t->gate);
  if (c->tree != t) {
    /* a cursor meeting this tree: it takes a stripe, and remembers nothing yet */
    sd_tree_cursor_init(c);
    c->tree = t;
    c->stripe = sd__gate_take_stripe(&t->gate);
    /* a fresh block of the LRU clock: the stripe's may be from long ago (its last cursor), and
     * stamps that old would make this cursor's leaves look unused, and cap a prune's cut there */
    sd__stripe_t *s = t->gate.stripe[c->stripe];
    STORE(&s->base, ADD(&t->clock, 64u));
  }
  return t->gate.stripe[c->stripe];
}

/* The LRU clock: one tick per query. Each stripe takes blocks of 64 ticks from the tree's clock,
 * so one thread's stamps are exact and several threads' are ordered to within a block each. */
static uint32_t
tick(sd_tree_t *t, sd__stripe_t *s)
{
  const uint32_t k = ADD(&s->tick, 1);
  if ((k & 63) == 0)
    STORE(&s->base, ADD(&t->clock, 64u));
  return LOAD(&s->base) + (k & 63) + 1;
}

/* ---- region counters --------------------------------------------------------------------- */

/* The cube levels watched (cube side SD_N >> j). A leaf at level l lies in one closed cube of
 * each level j <= l / SD_DIM (every SD_DIM levels the simplices tile the cubes of half the
 * side); it uses the finest watched one. */
static const int region_levels[] = {1, 3, 6};
#define REGION_LEVELS ((int)(sizeof region_levels / sizeof region_levels[0]))
#define REGION_BEGIN ((uint64_t)1 << 32)

static size_t
region_index(int j, const sd_coord_t cube[SD_DIM])
{
  /* cube indices have at most 15 bits: pack them with the level, then one multiplicative hash */
  uint64_t h = (uint64_t)j;
  for (int a = 0; a < SD_DIM; a++)
    h = h << 15 | (uint64_t)(uint32_t)cube[a];
  return (size_t)((h * 0x9e3779b97f4a7c15ULL) >> 53) & (SD__REGIONS - 1);
}

/* The counter watching leaf s (-1 for the coarsest leaves, and in compatible mode, which has no
 * hanging vertices to watch). */
static int
region_of(const sd_tree_t *t, const sd_simplex_t *s)
{
  if (t->p.mode == SD_REFINE_COMPATIBLE)
    return -1;
  const int q = s->level / SD_DIM;
  int j = -1;
  for (int i = 0; i < REGION_LEVELS; i++)
    if (region_levels[i] <= q)
      j = region_levels[i];
  if (j < 0)
    return -1;
  /* the lower corner of s's level-q cube: x_0, less a side on the axes the path walks down */
  const sd_coord_t h = sd_simplex_cube_size(s);
  sd_coord_t cube[SD_DIM];
  for (int a = 0; a < SD_DIM; a++)
    cube[a] = s->t[a];
  for (int i = 0; i < SD_DIM; i++)
    if (s->a[i] < 0)
      cube[-s->a[i] - 1] -= h;
  for (int a = 0; a < SD_DIM; a++)
    cube[a] >>= SD_COORD_BITS - j;
  return (int)region_index(j, cube);
}

static uint64_t
region_read(const sd_tree_t *t, int r)
{
  return __atomic_load_n(&t->regions[r], __ATOMIC_SEQ_CST);
}

/* Bump the counters of every watched cube whose closure holds point z (a cube side divides a
 * coordinate: both cubes on that axis), by `by` (REGION_BEGIN before the vertex's key appears,
 * 1 after). Returns how many of the bumps hit counter `watch`. */
static int
region_bump(sd_tree_t *t, const sd_coord_t z[SD_DIM], uint64_t by, int watch)
{
  int hits = 0;
  for (int i = 0; i < REGION_LEVELS; i++) {
    const int j = region_levels[i], sh = SD_COORD_BITS - j;
    sd_coord_t lo[SD_DIM];
    int two = 0; /* axes on which z lies on a cube boundary inside the domain */
    for (int a = 0; a < SD_DIM; a++) {
      lo[a] = z[a] >> sh;
      if ((z[a] & ((1 << sh) - 1)) == 0 && z[a] > 0) {
        lo[a]--; /* the cube below; and above too, unless z is on the domain's upper face */
        if (z[a] < SD_N)
          two |= 1 << a;
      }
    }
    /* the subsets of `two`: each boundary axis takes the lower or the upper cube */
    for (int m = two;; m = (m - 1) & two) {
      sd_coord_t cube[SD_DIM];
      for (int a = 0; a < SD_DIM; a++)
        cube[a] = lo[a] + ((m >> a) & 1);
      const int r = (int)region_index(j, cube);
      __atomic_fetch_add(&t->regions[r], by, __ATOMIC_SEQ_CST);
      hits += r == watch;
      if (m == 0)
        break;
    }
  }
  return hits;
}

/* A counter value read before a hanging test is usable only if no insertion was under way. */
static int
region_quiet(uint64_t v)
{
  return (v >> 32) == (v & 0xffffffffu);
}

/* ---- the vertex filter -------------------------------------------------------------------- */

/* Bits independent of the table's hash (which places the key): the word from the low bits, the
 * two bit positions from the top twelve. */
static uint64_t
filter_hash(sd_key_t k)
{
  return sd__mix64(k ^ 0x5bd1e9955bd1e995ULL);
}

static uint64_t
filter_mask(uint64_t h)
{
  return ((uint64_t)1 << (h >> 52 & 63)) | ((uint64_t)1 << (h >> 58));
}

/* 0 if key is surely not a vertex; 1 if it may be (look it up). An inserter sets the bits
 * before its key appears (release), so a key a lookup could have seen has its bits set. */
static int
filter_maybe(const sd_tree_t *t, sd_key_t k)
{
  if (!t->filter)
    return 1;
  const uint64_t h = filter_hash(k), m = filter_mask(h);
  return (__atomic_load_n(&t->filter[h & (t->filter_words - 1)], __ATOMIC_ACQUIRE) & m) == m;
}

static void
filter_add(sd_tree_t *t, sd_key_t k)
{
  if (!t->filter)
    return;
  const uint64_t h = filter_hash(k);
  __atomic_fetch_or(&t->filter[h & (t->filter_words - 1)], filter_mask(h), __ATOMIC_RELEASE);
}

/* Size the filter for the vertex table and fill it with every key (exclusive, or no query
 * running). Without memory the tree goes on without it. */
static void
filter_rebuild(sd_tree_t *t)
{
  const sd__table_t *vt = sd__verts_ctable(t->verts);
  const size_t words = filter_words_for(vt->cap);
  if (words != t->filter_words) {
    if (t->filter)
      sd__free(&t->alloc, t->filter, t->filter_words * sizeof *t->filter);
    t->filter = sd__alloc(&t->alloc, words * sizeof *t->filter);
    t->filter_words = t->filter ? words : 0;
  }
  t->filter_cap = vt->cap;
  t->filter_stale = 0;
  if (!t->filter)
    return;
  memset(t->filter, 0, words * sizeof *t->filter);
  size_t cur = 0;
  sd_key_t k;
  while (sd_verts_next(t->verts, &cur, &k) != NULL)
    filter_add(t, k);
}

/* ---- vertices ------------------------------------------------------------------------------ */

/* The values of s's vertices. Returns 1 if all are stored and sampled, 0 if one is pending, -1
 * if one is missing (a broken tree). */
static int
vertex_values_at(const sd_tree_t *t, const sd_coord_t v[SD_CORNERS][SD_DIM],
                 const float *vals[SD_CORNERS])
{
  sd_key_t keys[SD_CORNERS];
  for (int i = 0; i < SD_CORNERS; i++) {
    keys[i] = sd_vertex_key(v[i]);
    sd__table_prefetch(sd__verts_ctable(t->verts), keys[i]); /* the 5 misses at once */
  }
  int ok = 1;
  for (int i = 0; i < SD_CORNERS; i++) {
    vals[i] = sd_verts_find(t->verts, keys[i]);
    if (!vals[i])
      return -1;
    if (pending(vals[i]))
      ok = 0;
  }
  return ok;
}

static int
vertex_values(const sd_tree_t *t, const sd_simplex_t *s, const float *vals[SD_CORNERS])
{
  sd_coord_t v[SD_CORNERS][SD_DIM];
  sd_simplex_vertices(s, v);
  return vertex_values_at(t, (const sd_coord_t(*)[SD_DIM])v, vals);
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
hanging_at(const sd_tree_t *t, const sd_coord_t v[SD_CORNERS][SD_DIM], int only)
{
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
      if (odd)
        continue;
      const sd_key_t mk = sd_vertex_key(m);
      if (filter_maybe(t, mk) && sd_verts_find(t->verts, mk))
        return 1;
    }
  }
  return 0;
}

/* sd_tree_has_hanging_vertex for a code the tree made (valid: not checked again). */
static int
leaf_hanging(const sd_tree_t *t, const sd_simplex_t *s)
{
  sd_coord_t v[SD_CORNERS][SD_DIM];
  sd_simplex_vertices(s, v);
  return hanging_at(t, (const sd_coord_t(*)[SD_DIM])v, -1);
}

int
sd_tree_has_hanging_vertex(const sd_tree_t *t, const sd_simplex_t *s)
{
  if (!t || !s || !sd_simplex_is_valid(s))
    return 0;
  return leaf_hanging(t, s);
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
    if (!n || !(node_flags(n) & SD_NODE_REFINED))
      continue;
    if (j != 0 && j != k)
      return 1;
    sd_simplex_t c;
    sd_simplex_child(&nb, j == 0 ? 1 : 0, &c);
    const sd_node_t *cn = sd_nodes_find(t->nodes, sd_simplex_key(&c));
    if (cn && (node_flags(cn) & SD_NODE_REFINED))
      return 1;
  }
  return 0;
}

/* Known clean: no edge of the leaf has a mesh vertex at its midpoint (see query). */
#define CLEAN_ALL (-2)

/* Does on-demand refinement have to split leaf s (vertices v) before it answers? clean >= 0 says that every
 * edge of s not at vertex `clean` is known to have no mesh vertex at its midpoint (s is a child
 * just made from a parent that passed this test, and only the new vertex was added since);
 * CLEAN_ALL that no edge has one. */
static int
must_split(const sd_tree_t *t, const sd_simplex_t *s, const sd_coord_t v[SD_CORNERS][SD_DIM],
           int clean)
{
  if (t->p.mode != SD_REFINE_ON_DEMAND || s->level >= SD_MAX_LEVEL)
    return 0;
  if (t->p.ondemand_test == SD_ONDEMAND_FACET)
    return must_split_facet(t, s);
  return clean == CLEAN_ALL ? 0 : hanging_at(t, v, clean);
}

/* ---- reserved table slots ------------------------------------------------------------------ */

/* Move `want` slots (at least `need`) from the tree's pool to a stripe's; 0 if the pool has fewer
 * than `need`: the table must grow first. */
static int
take_room(int64_t *pool, int64_t *mine, int64_t need, int64_t want)
{
  int64_t p = __atomic_load_n(pool, __ATOMIC_RELAXED);
  for (;;) {
    if (p < need)
      return 0;
    const int64_t got = p < want ? p : want;
    if (__atomic_compare_exchange_n(pool, &p, p - got, 1, __ATOMIC_RELAXED, __ATOMIC_RELAXED)) {
      __atomic_fetch_add(mine, got, __ATOMIC_RELAXED);
      return 1;
    }
  }
}

/* Take n slots from a stripe's reserve, refilling it from the pool. */
static int
take_slots(int64_t *pool, int64_t *mine, int64_t n, int64_t block)
{
  for (;;) {
    int64_t have = __atomic_load_n(mine, __ATOMIC_RELAXED);
    if (have >= n) {
      if (__atomic_compare_exchange_n(mine, &have, have - n, 1, __ATOMIC_RELAXED,
                                      __ATOMIC_RELAXED))
        return 1;
      continue;
    }
    if (!take_room(pool, mine, n - (have > 0 ? have : 0), n + block))
      return 0;
  }
}

/* Reserve room->nodes node slots and room->verts vertex slots for one step (every claim that
 * creates a key consumes one). 0 when a table must grow first (nothing is taken then). */
static int
reserve(sd_tree_t *t, sd__stripe_t *sp, const room_t *room)
{
  const int64_t block = (int64_t)ROOM_NODES(t) / 16 + 2;
  if (!take_slots(&t->room_nodes_left, &sp->room_nodes, room->nodes, block))
    return 0;
  if (!take_slots(&t->room_verts_left, &sp->room_verts, room->verts, block / 4 + 1)) {
    ADD(&sp->room_nodes, room->nodes);
    return 0;
  }
  return 1;
}

/* Give back what a step did not use. */
static void
unreserve(sd__stripe_t *sp, const room_t *left)
{
  ADD(&sp->room_nodes, left->nodes);
  ADD(&sp->room_verts, left->verts);
}

/* ---- bisection ------------------------------------------------------------------------- */

/* Claim leaf n for bisection: 1 when this thread may bisect it, 0 when it is (or, after a
 * wait for the thread that claimed it, has been) bisected. */
static int
claim_node(const sd_tree_t *t, sd__stripe_t *sp, sd_node_t *n)
{
  unsigned spins = 0;
  uint64_t t0 = 0;
  int got = 0;
  for (;;) {
    uint32_t f = __atomic_load_n(&n->flags, __ATOMIC_ACQUIRE);
    if (f & SD_NODE_REFINED)
      break;
    if (!(f & SD_NODE_PENDING)) {
      if (__atomic_compare_exchange_n(&n->flags, &f, f | SD_NODE_PENDING, 1, __ATOMIC_ACQ_REL,
                                      __ATOMIC_ACQUIRE)) {
        got = 1;
        break;
      }
      continue;
    }
    /* another thread is bisecting it: that takes a microsecond and waits for nothing */
    if (!t0 && timed(t)) {
      t0 = sd__now_ns();
      ADD(&sp->lock.claim_waits, 1);
    }
    sd__relax(&spins);
  }
  if (t0)
    ADD(&sp->lock.claim_wait_ns, sd__now_ns() - t0);
  return got;
}

/* Insert vertex z (key zk) if new, bumping the region counters around it before and after its
 * key appears (not in compatible mode: nobody watches them). Returns 1 if this call created it
 * (pending); *hits: how many bumps fell on counter `watch`. */
static int
claim_vertex(sd_tree_t *t, const sd_coord_t z[SD_DIM], sd_key_t zk, int watch, int *hits)
{
  float *vals;
  if (filter_maybe(t, zk) && sd_verts_find(t->verts, zk))
    return 0;
  const int watched = t->p.mode != SD_REFINE_COMPATIBLE;
  if (watched)
    region_bump(t, z, REGION_BEGIN, watch);
  filter_add(t, zk); /* before the key appears */
  const int created = sd__table_claim(sd__verts_table(t->verts), zk, (void **)&vals);
  if (watched) {
    const int h = region_bump(t, z, 1, watch);
    if (hits)
      *hits += h;
  }
  return created;
}

/* Bisect stored leaf s (node n): claim it, claim both children and the midpoint, then publish
 * the split. The midpoint, if this call created it, is pending and owned by the caller. room
 * must hold 2 node slots and 1 vertex slot. Returns SD_OK also when another thread bisected s
 * meanwhile. *made (may be NULL) is set to 1 if the midpoint is new; *hits counts the region
 * bumps on counter `watch`. */
static sd_status_t
bisect_one(sd_tree_t *t, sd__stripe_t *sp, const sd_simplex_t *s, sd_node_t *n, owned_t *own,
           room_t *room, uint32_t now, int watch, int *made, int *hits)
{
  if (made)
    *made = 0;
  if (s->level >= SD_MAX_LEVEL)
    return SD_ERR_LIMIT;
  if (!owned_reserve(t, own))
    return SD_ERR_OUT_OF_MEMORY;
  if (!claim_node(t, sp, n))
    return SD_OK;
  sd_coord_t z[SD_DIM];
  sd_simplex_split_vertex(s, z);
  const sd_key_t zk = sd_vertex_key(z);
  if (claim_vertex(t, z, zk, watch, hits)) {
    own->keys[own->n++] = zk;
    room->verts--;
    ADD(&sp->made_verts, 1);
    if (made)
      *made = 1;
  }
  for (int c = 0; c < 2; c++) {
    sd_simplex_t ch;
    void *slot;
    sd_simplex_child(s, c, &ch);
    if (sd__table_claim(sd__nodes_table(t->nodes), sd_simplex_key(&ch), &slot)) {
      room->nodes--;
      ADD(&sp->made_nodes, 1);
      /* as new as the query that made it: a prune meanwhile (this query may have to wait for
       * a growth in the middle of a closure) must not undo the closure it is part of */
      STORE(&((sd_node_t *)slot)->stamp, now);
    }
  }
  /* publish: a reader that sees REFINED (acquire) finds both children */
  uint32_t f = __atomic_load_n(&n->flags, __ATOMIC_RELAXED);
  while (!__atomic_compare_exchange_n(
      &n->flags, &f,
      (f | SD_NODE_REFINED) & ~(uint32_t)(SD_NODE_PENDING | SD_NODE_FINAL | SD_NODE_DEPTH_STOP), 1,
      __ATOMIC_RELEASE, __ATOMIC_RELAXED))
    ;
  ADD(&sp->bisections, 1);
  return SD_OK;
}

/* Split one star of a compatible closure (sd__nodes_closure): reserve for the whole star before
 * its first bisection, so that a star is split completely or not at all (the members share one
 * new vertex) and running out of room leaves only whole stars split, a conforming mesh; then
 * bisect every member, each claimed in turn. Threads closing overlapping stars skip the members
 * already bisected (or wait for the one being bisected), so each finishes the other's star.
 * NEED_ROOM when the tables must grow first. */
typedef struct {
  sd_tree_t *t;
  sd__stripe_t *sp;
  owned_t *own;
  uint32_t now;
} star_ctx_t;

static sd_status_t
split_star(void *user, const sd_simplex_t *star, int n)
{
  star_ctx_t *c = user;
  room_t room = {2 * (int64_t)n, 1};
  if (!reserve(c->t, c->sp, &room))
    return NEED_ROOM;
  sd_status_t st = SD_OK;
  for (int m = 0; m < n && st == SD_OK; m++) {
    sd_node_t *xn = sd_nodes_find(c->t->nodes, sd_simplex_key(&star[m]));
    if (!xn)
      st = SD_ERR_FORMAT;
    else if (!(node_flags(xn) & SD_NODE_REFINED))
      st = bisect_one(c->t, c->sp, &star[m], xn, c->own, &room, c->now, -1, NULL, NULL);
  }
  unreserve(c->sp, &room);
  return st;
}

/* Compatible bisection of leaf s (docs/algorithms.md §7.2), beside other threads. */
static sd_status_t
compat_bisect(sd_tree_t *t, sd__stripe_t *sp, const sd_simplex_t *s, owned_t *own, uint32_t now)
{
  star_ctx_t c = {t, sp, own, now};
  return sd__nodes_closure(t->nodes, s, split_star, &c);
}

/* ---- the LRU cache ---------------------------------------------------------------------- */

static int
key_level(sd_key_t key)
{
  return (int)(key >> (SD_SIG_BITS + SD_DIM * SD_KEY_QBITS_RAW));
}

/* Collapse refined node n (at code pc) whose children are both leaves older than T. Not while
 * its midpoint is pending: the thread sampling it is still refining there, and the vertex would
 * outlive the pair, a hanging vertex of the leaf left. */
static int
children_prunable(const sd_tree_t *t, const sd_simplex_t *pc, uint32_t T, uint32_t *newest)
{
  const sd_node_t *pn = sd_nodes_find(t->nodes, sd_simplex_key(pc));
  if (!pn || !(pn->flags & SD_NODE_REFINED))
    return 0;
  sd_coord_t z[SD_DIM];
  sd_simplex_split_vertex(pc, z);
  const float *zv = sd_verts_find(t->verts, sd_vertex_key(z));
  if (zv && sd__is_pending(zv))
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
        if (!sd__table_used(vt, i))
          continue;
        sd_key_t key;
        memcpy(&key, vt->slots + i * vt->stride, sizeof key);
        const float *f = (const float *)(vt->slots + i * vt->stride + sizeof key);
        if ((bits[(i - w0) / 64] >> ((i - w0) % 64) & 1) || (pending(f) && !is_orphan(f)))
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
  double keep = (double)target / (double)budget_bytes(t);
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
    if (budget_bytes(t) <= target || b == 256)
      break;
  }
  /* Hysteresis: if the budget cannot be met (too small for what the queries need), do not prune
   * again until the tree has grown by a quarter: pruning every step would thrash. */
  t->prune_floor = budget_bytes(t) + budget_bytes(t) / 4;
}


/* ---- settling the stripes, and exclusive sections ------------------------------------------- */

/* Fold every stripe's counters and claimed slots into the tree and its tables, take back the
 * stripes' reserved slots, and refill the pools (no query running: an exclusive section, or a
 * call that must not overlap queries). */
static void
settle(sd_tree_t *t)
{
  size_t made_nodes = 0, made_verts = 0;
  for (int i = 0; i < SD__STRIPES; i++) {
    sd__stripe_t *s = t->gate.stripe[i];
    t->queries += s->queries;
    t->interpolated += s->interpolated;
    t->depth_answers += s->depth_answers;
    t->hanging_answers += s->hanging_answers;
    t->cursor_hits += s->cursor_hits;
    t->samples += s->samples;
    t->vertex_samples += s->vertex_samples;
    t->bisections += s->bisections;
    s->queries = s->interpolated = s->depth_answers = s->hanging_answers = s->cursor_hits = 0;
    s->samples = s->vertex_samples = s->bisections = 0;
    made_nodes += s->made_nodes;
    made_verts += s->made_verts;
    s->made_nodes = s->made_verts = 0;
    s->room_nodes = s->room_verts = 0;
  }
  sd__table_t *nt = sd__nodes_table(t->nodes), *vt = sd__verts_table(t->verts);
  sd__table_add_count(nt, made_nodes);
  sd__table_add_count(vt, made_verts);
  if (t->filter_stale || t->filter_cap != vt->cap)
    filter_rebuild(t);
  t->room_nodes_left = (int64_t)nt->limit - (int64_t)nt->count;
  t->room_verts_left = (int64_t)vt->limit - (int64_t)vt->count;
}

void
sd__tree_settle(const sd_tree_t *t)
{
  settle((sd_tree_t *)t); /* the tree is never const itself: only the callers' view of it */
}

/* The headroom an exclusive section leaves: ROOM, and enough for the largest step there is (a
 * star of the compatible closure) even with a small budget's ROOM. */
#define GROW_NODES(t) (ROOM_NODES(t) + 2 * SD__STAR_MAX)
#define GROW_VERTS(t) (ROOM_VERTS(t) + 2)

/* What the budget would count once the tables have that headroom (exclusive: the counts are
 * exact after settle). */
static size_t
budget_after_room(const sd_tree_t *t)
{
  const sd__table_t *nt = sd__nodes_ctable(t->nodes), *vt = sd__verts_ctable(t->verts);
  const size_t vbytes = sd__table_bytes_after(vt, GROW_VERTS(t));
  return budget_bytes(t) - sd__table_bytes(nt) - sd__table_bytes(vt) -
         t->filter_words * sizeof *t->filter + sd__table_bytes_after(nt, GROW_NODES(t)) + vbytes +
         filter_words_for(vbytes / (vt->stride + 1)) * sizeof *t->filter;
}

/* Is the cache budget in danger (under the gate, cheap)? When the tree is over it already, or
 * the tables could not take ROOM more slots without growing; and the tree is not below the size
 * the last prune left it at (hysteresis). The exclusive section decides exactly, and leaves this
 * false (make_room). */
static int
budget_due(const sd_tree_t *t)
{
  if (!t->p.cache_bytes || budget_bytes(t) < t->prune_floor)
    return 0;
  return budget_bytes(t) > t->p.cache_bytes ||
         LOAD(&t->room_nodes_left) < (int64_t)ROOM_NODES(t) ||
         LOAD(&t->room_verts_left) < (int64_t)ROOM_VERTS(t);
}

/* Make room for a refinement step (called without the gate): in an exclusive section, prune if
 * the tables, grown to take ROOM more slots, would break the budget, then grow them so that they
 * can. The budget counts the slot arrays as they stand; while a table grows, its old array is held
 * until the rehash is done (a transient the budget does not count; see docs/libsd.md). */
static sd_status_t
make_room(sd_tree_t *t, sd__stripe_t *sp, uint32_t now)
{
  sd__gate_lock(&t->gate, sp);
  settle(t);
  const sd__table_t *nt = sd__nodes_ctable(t->nodes), *vt = sd__verts_ctable(t->verts);
  const size_t before_n = nt->cap, before_v = vt->cap;
  const uint64_t prunes = t->prunes;
  /* the floor against the size the growth would give: the tables' capacity, which the budget
   * counts, changes only here, so against their size now a tree over the budget would never
   * reach the floor set after its last growth, and never prune again */
  const size_t after = budget_after_room(t);
  if (t->p.cache_bytes && after > t->p.cache_bytes && after >= t->prune_floor)
    prune(t, now);
  /* the threads that wait for this section take chunks of the rehash */
  sd_status_t st = sd__table_reserve_shared(sd__nodes_table(t->nodes), GROW_NODES(t), &t->gate);
  if (st == SD_OK)
    st = sd__table_reserve_shared(sd__verts_table(t->verts), GROW_VERTS(t), &t->gate);
  t->room_nodes_left = (int64_t)nt->limit - (int64_t)nt->count;
  t->room_verts_left = (int64_t)vt->limit - (int64_t)vt->count;
  if (t->filter_cap != vt->cap)
    filter_rebuild(t); /* still exclusive: no test looks at it now */
  if (t->prunes != prunes || nt->cap != before_n || vt->cap != before_v)
    t->gen++; /* slots moved: cursors must look again */
  /* whatever happened, the next step must not come back here for the budget at once (the tree
   * may be over a budget too small for what the queries need: then it grows by a quarter first) */
  if (st == SD_OK && budget_due(t))
    t->prune_floor = budget_bytes(t) + budget_bytes(t) / 4 + 1;
  note_peak(t);
  sd__gate_unlock(&t->gate, sp);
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
  if (sd__gate_init(&t->gate, &t->alloc, p->lock_stats != 0) != 0) {
    sd__free(a, t, sizeof *t);
    return sd__fail(err, errlen, SD_ERR_OUT_OF_MEMORY, "cannot create the tree's locks");
  }
  if (sd__waiters_init(&t->waiters) != 0) {
    sd__gate_destroy(&t->gate, &t->alloc);
    sd__free(a, t, sizeof *t);
    return sd__fail(err, errlen, SD_ERR_OUT_OF_MEMORY, "cannot create the tree's locks");
  }
  if (pthread_mutex_init(&t->orphan_mu, NULL) != 0) {
    sd__waiters_destroy(&t->waiters);
    sd__gate_destroy(&t->gate, &t->alloc);
    sd__free(a, t, sizeof *t);
    return sd__fail(err, errlen, SD_ERR_OUT_OF_MEMORY, "cannot create the tree's locks");
  }
  t->filter_stale = 1; /* the corners or a dump's vertices go in by the public inserts */
  t->regions = sd__alloc(&t->alloc, SD__REGIONS * sizeof *t->regions);
  if (t->regions)
    memset(t->regions, 0, SD__REGIONS * sizeof *t->regions);
  st = t->regions ? sd_nodes_new(256, &t->alloc, &t->nodes) : SD_ERR_OUT_OF_MEMORY;
  if (st == SD_OK)
    st = sd_verts_new(p->channels, 256, &t->alloc, &t->verts);
  if (st != SD_OK) {
    sd_tree_destroy(t);
    return sd__fail(err, errlen, st, "out of memory while creating the tree");
  }
  /* a claimed vertex slot starts pending: channel 0 NaN */
  float empty[SD_MAX_CHANNELS + 2] = {0};
  empty[0] = NAN;
  sd__table_set_empty(sd__verts_table(t->verts), empty);
  filter_rebuild(t); /* later, without memory, a rebuild goes on without it; not at creation */
  if (!t->filter) {
    sd_tree_destroy(t);
    return sd__fail(err, errlen, SD_ERR_OUT_OF_MEMORY, "out of memory while creating the tree");
  }
  settle(t);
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
  t->filter_stale = 1; /* the corners went in by the public insert */
  settle(t);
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
  if (t->regions)
    sd__free(&a, t->regions, SD__REGIONS * sizeof *t->regions);
  if (t->filter)
    sd__free(&a, t->filter, t->filter_words * sizeof *t->filter);
  if (t->orphans)
    sd__free(&a, t->orphans, t->cap_orphans * sizeof *t->orphans);
  pthread_mutex_destroy(&t->orphan_mu);
  sd__waiters_destroy(&t->waiters);
  sd__gate_destroy(&t->gate, &a);
  sd__free(&a, t, sizeof *t);
}

/* ---- queries ------------------------------------------------------------------------------ */

/* Answer from leaf s (its vertices sampled): interpolate, count, stamp. */
static void
answer(const sd_tree_t *t, sd__stripe_t *sp, sd_node_t *n, const sd_simplex_t *s,
       const double lambda[SD_CORNERS], const float *vals[SD_CORNERS], unsigned flags,
       uint32_t now, int hanging, sd_query_result_t *res)
{
  STORE(&n->stamp, now);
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
  const uint32_t f = node_flags(n);
  res->answer = answer_of(f);
  if (f & SD_NODE_DEPTH_STOP)
    ADD(&sp->depth_answers, 1);
  else
    ADD(&sp->interpolated, 1);
  if (LOAD(&n->queries) != UINT32_MAX)
    ADD(&n->queries, 1);
  /* hanging < 0: not known yet (the exact test costs 10 lookups; compatible meshes have none);
   * a direct answer interpolates nothing, so no vertex of it can crack */
  if (answers_directly(f))
    hanging = 0;
  else if (hanging < 0)
    hanging = t->p.mode != SD_REFINE_COMPATIBLE && leaf_hanging(t, s);
  if (hanging) {
    res->hanging = 1;
    ADD(&sp->hanging_answers, 1);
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
  if (!a || !b || pending(a) || pending(b))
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
  if (!n)
    return 0;
  const float e = node_error(n);
  return e >= 0.0f && (double)e > t->p.parent_factor * t->p.threshold;
}

/* What the refinement loop does next at a leaf. */
enum { STEP_ANSWER, STEP_SPLIT, STEP_SAMPLE_BARY, STEP_RELOCATE };

/* Evaluate leaf s (vertices sampled) and decide; sets the final flags. Several threads may
 * decide the same leaf at once: they compute the same e(S) and flags. STEP_RELOCATE: another
 * thread bisected s meanwhile. */
static int
decide(const sd_tree_t *t, sd_node_t *n, const sd_simplex_t *s,
       const sd_coord_t v[SD_CORNERS][SD_DIM], const float *vals[SD_CORNERS], int clean,
       int *forced)
{
  /* a leaf answered directly (the depth or the caller's resolution limit) interpolates nothing:
   * a hanging vertex on it makes no crack, and splitting it would only take samples */
  *forced = !answers_directly(node_flags(n)) && must_split(t, s, v, clean);
  if (*forced) {
    flags_clear(n, SD_NODE_FINAL | SD_NODE_DEPTH_STOP | SD_NODE_RES_STOP);
    return STEP_SPLIT;
  }
  const uint32_t f = node_flags(n);
  if (f & SD_NODE_REFINED)
    return STEP_RELOCATE;
  if (f & SD_NODE_FINAL)
    return STEP_ANSWER;
  float err = node_error(n);
  if (err < 0.0f) {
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
    err = stored_error(e);
    set_error(n, err);
  }
  const int at_depth = s->level >= t->p.max_depth || s->level >= SD_MAX_LEVEL;
  if (s->level < t->p.min_depth && !at_depth)
    return STEP_SPLIT;
  int res_stop = 0;
  if (!at_depth && (t->p.min_cell > 0.0 || t->p.resolution)) {
    double dv[SD_CORNERS][SD_DIM];
    for (int i = 0; i < SD_CORNERS; i++) {
      double pv[SD_DIM];
      for (int j = 0; j < SD_DIM; j++)
        pv[j] = (double)v[i][j];
      sd_tree_to_domain(t, pv, dv[i]);
    }
    if (t->p.resolution) {
      res_stop =
          t->p.resolution(t->p.resolution_user, s, (const double(*)[SD_DIM])dv, (double)err);
      if (res_stop == SD_RESOLUTION_SPLIT)
        return STEP_SPLIT; /* coarser than the predicate allows, whatever its error */
      if (res_stop == SD_RESOLUTION_DIRECT) /* evaluate directly, whatever its error */
        return flags_set_leaf(n, SD_NODE_FINAL | SD_NODE_RES_STOP | SD_NODE_DEPTH_STOP)
                   ? STEP_ANSWER
                   : STEP_RELOCATE;
    }
    if (t->p.min_cell > 0.0 && !res_stop) {
      const int k = sd_simplex_tag(s);
      double len2 = 0.0;
      for (int j = 0; j < SD_DIM; j++)
        len2 += (dv[k][j] - dv[0][j]) * (dv[k][j] - dv[0][j]);
      res_stop = sqrt(len2) < t->p.min_cell;
    }
  }
  uint32_t stop = 0;
  if ((double)err <= t->p.threshold &&
      !(t->p.parent_factor > 0.0 && !at_depth && parent_too_rough(t, s)))
    stop = SD_NODE_FINAL;
  else if (at_depth)
    stop = SD_NODE_FINAL | SD_NODE_DEPTH_STOP;
  else if (res_stop)
    stop = SD_NODE_FINAL | SD_NODE_RES_STOP;
  if (!stop)
    return STEP_SPLIT;
  return flags_set_leaf(n, stop) ? STEP_ANSWER : STEP_RELOCATE;
}

static void
wake_waiters(sd_tree_t *t)
{
  sd__waiters_wake_sleepers(&t->waiters);
}

/* Remember n orphaned vertices for retry_orphans. Without memory for the list they are still
 * sampled again by the queries whose leaves need them. */
static void
note_orphans(sd_tree_t *t, const sd_key_t *keys, size_t n)
{
  pthread_mutex_lock(&t->orphan_mu);
  const size_t have = t->n_orphans;
  if (have + n > t->cap_orphans) {
    size_t cap = t->cap_orphans ? 2 * t->cap_orphans : 64;
    while (cap < have + n)
      cap *= 2;
    sd_key_t *k = sd__alloc(&t->alloc, cap * sizeof *k);
    if (!k) {
      pthread_mutex_unlock(&t->orphan_mu);
      return;
    }
    if (have)
      memcpy(k, t->orphans, have * sizeof *k);
    if (t->orphans)
      sd__free(&t->alloc, t->orphans, t->cap_orphans * sizeof *k);
    t->orphans = k;
    t->cap_orphans = cap;
  }
  memcpy(t->orphans + have, keys, n * sizeof *keys);
  __atomic_store_n(&t->n_orphans, have + n, __ATOMIC_RELAXED);
  pthread_mutex_unlock(&t->orphan_mu);
}

/* Sample the owned pending vertices with no lock held, then publish them under the gate
 * (called, and returning, without the gate). When the callback fails, the samples taken before
 * are published and the rest are orphaned (the next query that needs one samples it again).
 * own is empty on return. */
static sd_status_t
sample_owned(sd_tree_t *t, sd__stripe_t *sp, owned_t *own)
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
  size_t bad = own->n; /* the first vertex not sampled */
  sd__sampler_t me;
  sd__gate_sampling_begin(&t->gate, &me);
  for (size_t i0 = 0; i0 < own->n && !failed; i0 += chunk) {
    const size_t i1 = own->n - i0 < chunk ? own->n : i0 + chunk;
    size_t got = i0; /* samples of this chunk taken so far */
    for (; got < i1 && !failed; got++) {
      sd_coord_t x[SD_DIM];
      double p[SD_DIM];
      sd_vertex_from_key(own->keys[got], x);
      for (int j = 0; j < SD_DIM; j++)
        p[j] = (double)x[j];
      failed = sample_at(t, p, b + (got - i0) * (size_t)K);
    }
    if (failed)
      bad = --got; /* the last one tried is the one that failed */
    const uint64_t entered = sd__gate_enter(&t->gate, sp);
    for (size_t i = i0; i < got; i++) {
      float *v = sd_verts_find(t->verts, own->keys[i]);
      if (!v)
        continue;
      const float *src = b + (i - i0) * (size_t)K;
      if (K > 1)
        memcpy(v + 1, src + 1, (size_t)(K - 1) * sizeof *v);
      float first = src[0];
      __atomic_store(&v[0], &first, __ATOMIC_SEQ_CST); /* the value that ends "pending" */
    }
    for (size_t i = bad; i < own->n; i++) {
      float *v = sd_verts_find(t->verts, own->keys[i]);
      if (v)
        mark_orphan(v);
    }
    ADD(&sp->samples, got - i0 + (size_t)failed);
    ADD(&sp->vertex_samples, got - i0);
    sd__gate_leave(&t->gate, sp, entered);
  }
  sd__gate_sampling_end(&t->gate, &me);
  if (failed)
    note_orphans(t, own->keys + bad, own->n - bad);
  wake_waiters(t); /* also those waiting for what is orphaned now: they take it over */
  if (buf)
    sd__free(&t->alloc, buf, need * sizeof *buf);
  own->n = 0;
  return failed ? SD_ERR_CALLBACK : SD_OK;
}

/* Take over the orphans among the vertices v of a leaf (values vals, all stored) into own:
 * this thread samples them. How many it took. */
static size_t
adopt_orphans(sd_tree_t *t, const sd_coord_t v[SD_CORNERS][SD_DIM],
              const float *vals[SD_CORNERS], owned_t *own)
{
  size_t n = 0;
  for (int i = 0; i < SD_CORNERS; i++)
    if (is_orphan(vals[i]) && owned_reserve(t, own) && adopt_orphan(t, (float *)vals[i])) {
      own->keys[own->n++] = sd_vertex_key(v[i]);
      n++;
    }
  return n;
}

/* Take over every orphan the tree's list knows and sample them: the retry of the next refining
 * query (called, and returning, without the gate). What fails again is orphaned again; the
 * caller's query goes on either way (it fails only on its own samples). */
static void
retry_orphans(sd_tree_t *t, sd__stripe_t *sp)
{
  pthread_mutex_lock(&t->orphan_mu);
  sd_key_t *keys = t->orphans;
  const size_t n = t->n_orphans, cap = t->cap_orphans;
  t->orphans = NULL;
  t->cap_orphans = 0;
  __atomic_store_n(&t->n_orphans, 0, __ATOMIC_RELAXED);
  pthread_mutex_unlock(&t->orphan_mu);
  if (!keys)
    return; /* another query took the list */
  owned_t own;
  own.keys = own.inline_keys;
  own.n = 0;
  own.cap = sizeof own.inline_keys / sizeof own.inline_keys[0];
  size_t i = 0;
  const uint64_t entered = sd__gate_enter(&t->gate, sp);
  for (; i < n; i++) {
    float *f = sd_verts_find(t->verts, keys[i]);
    if (!f || !is_orphan(f))
      continue; /* sampled since by a query that needed it, or pruned */
    if (!owned_reserve(t, &own))
      break; /* out of memory: the rest wait for the next query */
    if (adopt_orphan(t, f))
      own.keys[own.n++] = keys[i];
  }
  sd__gate_leave(&t->gate, sp, entered);
  if (i < n)
    note_orphans(t, keys + i, n - i);
  sd__free(&t->alloc, keys, cap * sizeof *keys);
  if (own.n)
    (void)sample_owned(t, sp, &own);
  owned_free(t, &own);
}

/* The barycentre sample of leaf s for the SD_ERROR_BARYCENTER measure (called, and returning,
 * without the gate). A failed sample fails this query only: e(S) stays unknown and the next
 * query measures it again. */
static sd_status_t
measure_barycenter(sd_tree_t *t, sd__stripe_t *sp, const sd_simplex_t *s)
{
  sd_coord_t v[SD_CORNERS][SD_DIM];
  double b[SD_DIM] = {0};
  float fb[SD_MAX_CHANNELS];
  sd_simplex_vertices(s, v);
  for (int i = 0; i < SD_CORNERS; i++)
    for (int j = 0; j < SD_DIM; j++)
      b[j] += (double)v[i][j] / SD_CORNERS;
  sd__sampler_t me;
  sd__gate_sampling_begin(&t->gate, &me);
  const int failed = sample_at(t, b, fb);
  sd__gate_sampling_end(&t->gate, &me);
  const uint64_t entered = sd__gate_enter(&t->gate, sp);
  ADD(&sp->samples, 1);
  sd_node_t *n = failed ? NULL : sd_nodes_find(t->nodes, sd_simplex_key(s));
  const float *vals[SD_CORNERS];
  if (n && !(node_flags(n) & SD_NODE_REFINED) && node_error(n) < 0.0f &&
      vertex_values(t, s, vals) == 1) {
    float fi[SD_MAX_CHANNELS];
    for (int c = 0; c < t->p.channels; c++) {
      double acc = 0.0;
      for (int i = 0; i < SD_CORNERS; i++)
        acc += (double)vals[i][c] / SD_CORNERS;
      fi[c] = (float)acc;
    }
    set_error(n, stored_error(distance(t, fb, fi)));
  } /* else changed meanwhile: the loop looks again */
  sd__gate_leave(&t->gate, sp, entered);
  return failed ? SD_ERR_CALLBACK : SD_OK;
}

/* Wait for another thread's samples: a vertex of s is pending (not orphaned: the caller takes
 * those over). Called under the gate (entered
 * at `entered`), which it leaves while it sleeps; returns the new entry time. The sleeper count
 * goes up first and the vertices are looked at again: a sampler publishes its values, then wakes
 * the waiters only if it sees a sleeper (all sequentially consistent), so one of the two sees
 * the other. The timeout only guards against a lost wake-up; correctness does not depend on it. */
static uint64_t
wait_for_others(sd_tree_t *t, sd__stripe_t *sp, const sd_simplex_t *s, uint64_t entered)
{
  const uint64_t t0 = timed(t) ? sd__now_ns() : 0;
  const uint64_t gen = sd__waiters_prepare(&t->waiters);
  const float *vals[SD_CORNERS];
  /* an orphan now (its sampler failed) is not worth a sleep: the caller takes it over */
  const int still = vertex_values(t, s, vals) == 0 && !any_orphan(vals);
  sd__gate_leave(&t->gate, sp, entered);
  sd__waiters_finish(&t->waiters, gen, still);
  if (t0) {
    ADD(&sp->lock.sample_waits, 1);
    ADD(&sp->lock.sample_wait_ns, sd__now_ns() - t0);
  }
  return sd__gate_enter(&t->gate, sp);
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
  while (n && (node_flags(n) & SD_NODE_REFINED) && s->level < SD_MAX_LEVEL) {
    sd_simplex_descend(s, lambda);
    n = sd_nodes_find(t->nodes, sd_simplex_key(s));
  }
  return n && !(node_flags(n) & SD_NODE_REFINED) ? n : NULL;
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

/* Fill cursor c with leaf s (node n, vertex values vals) that just answered, under the gate:
 * valid until the next exclusive section. hanging: the answer's hanging flag, -1 when it was
 * not computed; (region, seen): the counter watching s and its value before that hanging status
 * was established (region -1: none). */
static void
remember(const sd_tree_t *t, sd_tree_cursor_t *c, sd_node_t *n, const sd_simplex_t *s,
         const float *vals[SD_CORNERS], int hanging, int region, uint64_t seen)
{
  const uint32_t f = node_flags(n);
  c->epoch = LOAD(&t->gen);
  c->leaf = *s;
  c->node = n;
  memcpy(c->vals, vals, sizeof c->vals);
  c->answer = answer_of(f);
  c->hanging = hanging >= 0 ? hanging
               : t->p.mode != SD_REFINE_COMPATIBLE && leaf_hanging(t, s);
  c->region = region >= 0 && region_quiet(seen) ? region : -1;
  c->region_seen = seen;
}

/* The counter watching leaf s and its value now, read before a hanging test of s. */
static void
watch(const sd_tree_t *t, const sd_simplex_t *s, int *region, uint64_t *seen)
{
  *region = region_of(t, s);
  *seen = *region >= 0 ? region_read(t, *region) : 0;
}

/* sd_tree_query on stripe sp, with cursor c (may be NULL) as the locate hint and filled with the
 * answering leaf (or reset, level -1, when the query fails). */
static sd_status_t
query(sd_tree_t *t, sd__stripe_t *sp, const double x[SD_DIM], unsigned flags,
      sd_query_result_t *res, sd_tree_cursor_t *c)
{
  double p[SD_DIM], lambda[SD_CORNERS];
  sd_tree_from_domain(t, x, p);
  sd_simplex_t s;
  sd_node_t *n = NULL;
  const float *vals[SD_CORNERS];
  sd_status_t st = SD_OK;
  int region = -1;
  uint64_t seen = 0;
  owned_t own;
  own.keys = own.inline_keys;
  own.n = 0;
  own.cap = sizeof own.inline_keys / sizeof own.inline_keys[0];
  if ((flags & SD_QUERY_REFINE) && LOAD(&t->n_orphans))
    retry_orphans(t, sp); /* samples that failed before: the callback may work again */

  /* fast path: the leaf is already final (or we only interpolate). The stripe's counters are
   * written under the gate only: an exclusive section folds them into the tree. */
  uint64_t entered = sd__gate_enter(&t->gate, sp);
  uint32_t now = tick(t, sp);
  ADD(&sp->queries, 1);
  for (;;) {
    n = locate_near(t, c, p, &s, lambda);
    if (!n) {
      st = SD_ERR_FORMAT;
      break;
    }
    if (c)
      watch(t, &s, &region, &seen);
    int hanging = -1;
    sd_coord_t v[SD_CORNERS][SD_DIM];
    sd_simplex_vertices(&s, v);
    if (flags & SD_QUERY_REFINE) {
      if (!(node_flags(n) & SD_NODE_FINAL))
        break;
      if (t->p.mode == SD_REFINE_ON_DEMAND && !answers_directly(node_flags(n))) {
        if (must_split(t, &s, (const sd_coord_t(*)[SD_DIM])v, -1))
          break;
        if (t->p.ondemand_test == SD_ONDEMAND_VERTEX_HASH && s.level < SD_MAX_LEVEL)
          hanging = 0; /* the same test just said so (it is skipped at the deepest level) */
      }
    }
    int have = vertex_values_at(t, (const sd_coord_t(*)[SD_DIM])v, vals);
    if (have < 0) {
      st = SD_ERR_FORMAT;
      break;
    }
    if (have == 0) {
      if (adopt_orphans(t, (const sd_coord_t(*)[SD_DIM])v, vals, &own)) {
        /* a failed sample left them: sample them now, with no lock (and fail with them) */
        sd__gate_leave(&t->gate, sp, entered);
        st = sample_owned(t, sp, &own);
        entered = sd__gate_enter(&t->gate, sp);
        if (st != SD_OK)
          break;
        continue;
      }
      entered = wait_for_others(t, sp, &s, entered);
      continue;
    }
    /* the barycentrics straight from the leaf's code, as a cursor hit computes them: an answer
     * then depends on the leaf and the point only, not on the path that found the leaf */
    sd_simplex_barycentric(&s, p, lambda);
    answer(t, sp, n, &s, lambda, vals, flags, now, hanging, res);
    if (c)
      remember(t, c, n, &s, vals, res && res->answer != SD_ANSWER_NONE ? res->hanging : hanging,
               region, seen);
    sd__gate_leave(&t->gate, sp, entered);
    return SD_OK;
  }
  if (st != SD_OK) {
    sd__gate_leave(&t->gate, sp, entered);
    owned_free(t, &own);
    return st;
  }

  /* refinement: still under the gate, from the leaf just found */
  uint64_t gen = LOAD(&t->gen);
  int clean = -1; /* >= 0 or CLEAN_ALL: what is known of s's edges (must_split) */
  for (;;) {
    st = SD_OK; /* a NEED_ROOM that made room is behind us */
    /* after the gate was left: an exclusive section may have moved or removed nodes */
    if (LOAD(&t->gen) != gen) {
      gen = LOAD(&t->gen);
      n = NULL;
      clean = -1;
    }
    if (!n || (node_flags(n) & SD_NODE_REFINED)) {
      n = locate_from(t, p, &s, lambda);
      if (!n)
        n = sd_nodes_locate_fast(t->nodes, p, &s, lambda);
      clean = -1;
    }
    if (!n) {
      st = SD_ERR_FORMAT;
      break;
    }
    STORE(&n->stamp, now); /* the leaf in use is the newest: a prune keeps it */
    sd_coord_t v[SD_CORNERS][SD_DIM];
    sd_simplex_vertices(&s, v);
    int have = vertex_values_at(t, (const sd_coord_t(*)[SD_DIM])v, vals);
    if (have < 0) {
      st = SD_ERR_FORMAT;
      break;
    }
    if (have == 0) {
      if (adopt_orphans(t, (const sd_coord_t(*)[SD_DIM])v, vals, &own)) {
        /* a failed sample left them: sample them now, with no lock (and fail with them) */
        sd__gate_leave(&t->gate, sp, entered);
        st = sample_owned(t, sp, &own);
        entered = sd__gate_enter(&t->gate, sp);
        if (st != SD_OK)
          break;
        continue;
      }
      entered = wait_for_others(t, sp, &s, entered);
      continue;
    }
    if (clean == -1)
      watch(t, &s, &region, &seen); /* else the parent's counter, which holds s too */
    int forced;
    const int step = decide(t, n, &s, (const sd_coord_t(*)[SD_DIM])v, vals, clean, &forced);
    clean = -1;
    if (step == STEP_RELOCATE)
      continue;
    if (step == STEP_ANSWER) {
      /* on-demand with the exact test: decide just found no hanging vertex (else it splits) */
      const int hanging = t->p.mode == SD_REFINE_ON_DEMAND &&
                                  t->p.ondemand_test == SD_ONDEMAND_VERTEX_HASH &&
                                  s.level < SD_MAX_LEVEL
                              ? 0
                              : -1;
      sd_simplex_barycentric(&s, p, lambda); /* as above */
      answer(t, sp, n, &s, lambda, vals, flags, now, hanging, res);
      if (c)
        remember(t, c, n, &s, vals, res && res->answer != SD_ANSWER_NONE ? res->hanging : hanging,
                 region, seen);
      break;
    }
    if (step == STEP_SAMPLE_BARY) {
      sd__gate_leave(&t->gate, sp, entered);
      st = measure_barycenter(t, sp, &s);
      entered = sd__gate_enter(&t->gate, sp);
      if (st != SD_OK)
        break;
      continue;
    }
    /* split: reserve the slots first (a growth needs every thread out of the gate) */
    int made = 0, hits = 0;
    if (budget_due(t)) {
      st = NEED_ROOM;
    } else if (t->p.mode == SD_REFINE_COMPATIBLE) {
      st = compat_bisect(t, sp, &s, &own, now);
    } else {
      room_t room = {2, 1};
      if (!reserve(t, sp, &room)) {
        st = NEED_ROOM;
      } else {
        st = bisect_one(t, sp, &s, n, &own, &room, now, region, &made, &hits);
        unreserve(sp, &room);
      }
    }
    const int k = sd_simplex_tag(&s); /* the new vertex's position in both children */
    if (st == NEED_ROOM || own.n) {
      sd__gate_leave(&t->gate, sp, entered);
      sd_status_t sst = own.n ? sample_owned(t, sp, &own) : SD_OK;
      if (st == NEED_ROOM && sst == SD_OK)
        st = make_room(t, sp, now) == SD_OK ? NEED_ROOM : SD_ERR_OUT_OF_MEMORY;
      if (sst != SD_OK)
        st = sst;
      entered = sd__gate_enter(&t->gate, sp);
    }
    if (st == NEED_ROOM) {
      now = tick(t, sp); /* newer than the prune's cut, if there was one */
      continue;          /* the tables have grown: the same step again */
    }
    if (st != SD_OK)
      break;
    /* The next leaf is the child of s holding p, one step down instead of a search (unless an
     * exclusive section ran meanwhile). On demand, if s passed the hanging test, its children
     * inherit what is known: the edges not at the new vertex are clean; and if this bisection
     * created the vertex, so are the edges at it (no simplex had it as a vertex, so none can
     * have split an edge at it). Unless another thread inserted a vertex near s meanwhile: the
     * region counter of s tells, once our own bumps are accounted for. */
    if (LOAD(&t->gen) == gen && s.level < SD_MAX_LEVEL) {
      sd_simplex_descend(&s, lambda);
      n = sd_nodes_find(t->nodes, sd_simplex_key(&s));
      const uint64_t ours = (uint64_t)hits * (REGION_BEGIN + 1);
      if (!forced && t->p.mode == SD_REFINE_ON_DEMAND && region >= 0 &&
          region_read(t, region) == seen + ours) {
        clean = made ? CLEAN_ALL : k; /* and s's counter keeps watching the child */
        seen += ours;
      }
    } else {
      n = NULL;
    }
  }
  sd__gate_leave(&t->gate, sp, entered);
  /* a step that failed (out of memory, say) may have split whole stars first: sample their new
   * vertices, so that none is left pending and the tree stays usable (a sample that fails
   * orphans them: a later query samples them again) */
  if (own.n)
    (void)sample_owned(t, sp, &own);
  owned_free(t, &own);
  return st;
}

/* The checks every query makes first: a tree, a point without NaN, known flags, and not from
 * inside this tree's own sampling callback. */
static int
query_args_ok(sd_tree_t *t, const double x[SD_DIM], unsigned flags)
{
  if (!t || !x || (flags & ~(unsigned)(SD_QUERY_REFINE | SD_QUERY_INTERPOLATE)))
    return 0;
  for (int j = 0; j < SD_DIM; j++)
    if (x[j] != x[j])
      return 0;
  return !sd__gate_sampling_self(&t->gate);
}

sd_status_t
sd_tree_query(sd_tree_t *t, const double x[SD_DIM], unsigned flags, sd_query_result_t *res)
{
  if (!query_args_ok(t, x, flags))
    return SD_ERR_INVALID_ARGUMENT;
  return query(t, stripe_of(t, NULL), x, flags, res, NULL);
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
  sd__tree_settle(t);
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
      cracked = !answers_directly(n->flags) && leaf_hanging(t, &s);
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
  sd__tree_settle(t);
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
    if (t->p.mode == SD_REFINE_COMPATIBLE && leaf_hanging(t, &s))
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
  if (!t)
    return 0;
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
    t->gen++; /* cursors remember how their leaf answered: that changed */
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
  return v && !pending(v) ? v : NULL;
}

const sd_nodes_t *
sd_tree_nodes(const sd_tree_t *t)
{
  if (!t)
    return NULL;
  sd__tree_settle(t); /* so that its count is exact */
  return t->nodes;
}

const sd_verts_t *
sd_tree_verts(const sd_tree_t *t)
{
  if (!t)
    return NULL;
  sd__tree_settle(t);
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


static void
add_lock_stats(sd_tree_lock_stats_t *a, const sd_tree_lock_stats_t *b)
{
  a->shared += b->shared;
  a->shared_waits += b->shared_waits;
  a->shared_wait_ns += b->shared_wait_ns;
  a->work_ns += b->work_ns;
  a->exclusive += b->exclusive;
  a->exclusive_wait_ns += b->exclusive_wait_ns;
  a->exclusive_hold_ns += b->exclusive_hold_ns;
  a->claim_waits += b->claim_waits;
  a->claim_wait_ns += b->claim_wait_ns;
  a->sample_waits += b->sample_waits;
  a->sample_wait_ns += b->sample_wait_ns;
}

void
sd_tree_lock_stats(const sd_tree_t *t, const sd_tree_cursor_t *c, sd_tree_lock_stats_t *out)
{
  if (!out)
    return;
  memset(out, 0, sizeof *out);
  if (!t)
    return;
  if (c) {
    if (c->tree == t)
      add_lock_stats(out, &t->gate.stripe[c->stripe]->lock);
    return;
  }
  for (int i = 0; i < SD__STRIPES; i++)
    add_lock_stats(out, &t->gate.stripe[i]->lock);
}

/* ---- coherent queries ---------------------------------------------------------------------- */

void
sd_tree_cursor_init(sd_tree_cursor_t *c)
{
  if (!c)
    return;
  memset(c, 0, sizeof *c);
  c->leaf.level = -1;
  c->region = -1;
}

/* Is the cursor's leaf still what it was when it answered, as far as a query with these flags
 * cares? Under the gate, with the cursor's epoch current (its pointers valid). Sets *answer to
 * how it answers now. */
static int
cursor_valid(const sd_tree_t *t, const sd_tree_cursor_t *c, unsigned flags, int *answer)
{
  const uint32_t f = node_flags((const sd_node_t *)c->node);
  if (f & SD_NODE_REFINED)
    return 0; /* split since (a compatible closure, or a forced split) */
  *answer = answer_of(f);
  if ((flags & SD_QUERY_REFINE) && *answer == SD_ANSWER_NOT_FINAL)
    return 0;
  if (t->p.mode == SD_REFINE_COMPATIBLE)
    return 1;
  /* the hanging status still holds if no vertex can have appeared on the leaf's edges */
  if (c->region < 0 || region_read(t, c->region) != c->region_seen)
    return 0;
  if ((flags & SD_QUERY_REFINE) && t->p.mode == SD_REFINE_ON_DEMAND && !answers_directly(f)) {
    if (c->hanging)
      return 0;
    /* the paper's test looks at neighbours' nodes, which the counters do not watch */
    if (t->p.ondemand_test == SD_ONDEMAND_FACET && must_split_facet(t, &c->leaf))
      return 0;
  }
  return 1;
}

sd_status_t
sd_tree_query_cursor(sd_tree_t *t, const double x[SD_DIM], unsigned flags, sd_tree_cursor_t *c,
                     sd_query_result_t *res)
{
  if (!c || !query_args_ok(t, x, flags))
    return SD_ERR_INVALID_ARGUMENT;
  sd__stripe_t *sp = stripe_of(t, c);
  double p[SD_DIM], lambda[SD_CORNERS];
  sd_tree_from_domain(t, x, p);
  const uint64_t entered = sd__gate_enter(&t->gate, sp);
  /* the same leaf, and nothing it depends on changed since it answered: answer from the cache */
  int ans;
  if (c->leaf.level >= 0 && c->epoch == LOAD(&t->gen) &&
      cursor_valid(t, c, flags, &ans)) {
    sd_simplex_barycentric(&c->leaf, p, lambda);
    if (all_nonnegative(lambda)) {
      const uint32_t now = tick(t, sp);
      ADD(&sp->queries, 1);
      ADD(&sp->cursor_hits, 1);
      answer(t, sp, c->node, &c->leaf, lambda, c->vals, flags, now, c->hanging, res);
      sd__gate_leave(&t->gate, sp, entered);
      return SD_OK;
    }
  }
  sd__gate_leave(&t->gate, sp, entered);
  /* the full query, from the cursor's leaf, which it then remembers (refine-only queries too:
   * a build pass is as coherent) */
  sd_query_result_t local;
  if (!res)
    res = &local;
  sd_status_t st = query(t, sp, x, flags, res, c);
  if (st != SD_OK)
    c->leaf.level = -1;
  return st;
}
