/* tree_query.c: the sd-tree's queries: locating a point's leaf (from the roots or near a cursor's
 * last leaf), the read phase that answers from a final leaf, the refine phase that samples,
 * measures and splits until a leaf may answer, the on-demand tests (hanging vertices), the
 * stripes' clock and the region counters the cursors watch. The design: tree.c.
 */

#include "sd/sd_tree.h"

#include <float.h>
#include <math.h>
#include <pthread.h>
#include <string.h>

#include "tree_impl.h"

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
int
sd__tree_region_bump(sd_tree_t *t, const sd_coord_t z[SD_DIM], uint64_t by, int watch)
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

int
sd__tree_vertex_values(const sd_tree_t *t, const sd_simplex_t *s, const float *vals[SD_CORNERS])
{
  sd_coord_t v[SD_CORNERS][SD_DIM];
  sd_simplex_vertices(s, v);
  return vertex_values_at(t, (const sd_coord_t(*)[SD_DIM])v, vals);
}

/* Room for one more key; 0 when out of memory. */
int
sd__tree_owned_reserve(sd_tree_t *t, owned_t *o)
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
int
sd__tree_sample_at(const sd_tree_t *t, const double p[SD_DIM], float *out)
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
int
sd__tree_leaf_hanging(const sd_tree_t *t, const sd_simplex_t *s)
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
  return sd__tree_leaf_hanging(t, s);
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

/* ---- queries ------------------------------------------------------------------------------ */

/* Answer from leaf s (its vertices sampled): interpolate, count, stamp. */
static void
answer(const sd_tree_t *t, sd__stripe_t *sp, sd_node_t *n, const sd_simplex_t *s,
       const double lambda[SD_CORNERS], const float *vals[SD_CORNERS], unsigned flags, uint32_t now,
       int hanging, sd_query_result_t *res)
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
    hanging = t->p.mode != SD_REFINE_COMPATIBLE && sd__tree_leaf_hanging(t, s);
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
    /* the vertex spread: the measure itself, or the bound on it that spread_factor sets (no
     * surplus known: the spread alone) */
    if (e < 0.0 || t->p.spread_factor > 0.0) {
      double spread = 0.0;
      for (int i = 0; i < SD_CORNERS; i++)
        for (int j = i + 1; j < SD_CORNERS; j++) {
          double d = distance(t, vals[i], vals[j]);
          if (d > spread)
            spread = d;
        }
      if (e < 0.0)
        e = spread;
      else if (spread / t->p.spread_factor > e)
        e = spread / t->p.spread_factor;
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
      res_stop = t->p.resolution(t->p.resolution_user, s, (const double(*)[SD_DIM])dv, (double)err);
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
  float *buf =
      need <= sizeof local / sizeof local[0] ? NULL : sd__alloc(&t->alloc, need * sizeof *buf);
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
      failed = sd__tree_sample_at(t, p, b + (got - i0) * (size_t)K);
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
adopt_orphans(sd_tree_t *t, const sd_coord_t v[SD_CORNERS][SD_DIM], const float *vals[SD_CORNERS],
              owned_t *own)
{
  size_t n = 0;
  for (int i = 0; i < SD_CORNERS; i++)
    if (is_orphan(vals[i]) && sd__tree_owned_reserve(t, own) && adopt_orphan(t, (float *)vals[i])) {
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
    if (!sd__tree_owned_reserve(t, &own))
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
  const int failed = sd__tree_sample_at(t, b, fb);
  sd__gate_sampling_end(&t->gate, &me);
  const uint64_t entered = sd__gate_enter(&t->gate, sp);
  ADD(&sp->samples, 1);
  sd_node_t *n = failed ? NULL : sd_nodes_find(t->nodes, sd_simplex_key(s));
  const float *vals[SD_CORNERS];
  if (n && !(node_flags(n) & SD_NODE_REFINED) && node_error(n) < 0.0f &&
      sd__tree_vertex_values(t, s, vals) == 1) {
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
  const int still = sd__tree_vertex_values(t, s, vals) == 0 && !any_orphan(vals);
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
locate_from(const sd_tree_t *t, const double p[SD_DIM], sd_simplex_t *s, double lambda[SD_CORNERS])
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
  c->hanging =
      hanging >= 0 ? hanging : t->p.mode != SD_REFINE_COMPATIBLE && sd__tree_leaf_hanging(t, s);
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

/* What one query carries from its read phase to its refine phase. */
typedef struct {
  double p[SD_DIM];              /* the point, in lattice units */
  double lambda[SD_CORNERS];     /* its barycentrics in s */
  sd_simplex_t s;                /* the leaf found */
  sd_node_t *n;                  /* its node, or NULL: locate it again */
  const float *vals[SD_CORNERS]; /* s's vertex values */
  int region;                    /* the counter watching s (-1: none), and its value before s's */
  uint64_t seen;                 /* hanging status was established */
  owned_t own;                   /* the pending vertices this query owns */
  uint64_t entered;              /* the gate, held from the read phase to the end */
  uint32_t now;                  /* the query's LRU tick */
} query_state_t;

/* The read phase, under the gate (q->entered; it may leave and enter it again to sample orphans
 * or wait for other threads' samples): locate q->p's leaf and answer from it if it may answer,
 * a final leaf (or any leaf, without SD_QUERY_REFINE) whose vertices all have values. Returns 1
 * when the query is done: answered (*st SD_OK, cursor c filled) or failed (*st); 0 when leaf
 * q->n at q->s must be refined first (the refine phase goes on from it). The fast path, one
 * locate and one answer, for a leaf that is already final. */
static int
query_read(sd_tree_t *t, sd__stripe_t *sp, query_state_t *q, unsigned flags, sd_query_result_t *res,
           sd_tree_cursor_t *c, sd_status_t *st)
{
  *st = SD_OK;
  for (;;) {
    q->n = locate_near(t, c, q->p, &q->s, q->lambda);
    if (!q->n) {
      *st = SD_ERR_FORMAT;
      return 1;
    }
    if (c)
      watch(t, &q->s, &q->region, &q->seen);
    int hanging = -1;
    sd_coord_t v[SD_CORNERS][SD_DIM];
    sd_simplex_vertices(&q->s, v);
    if (flags & SD_QUERY_REFINE) {
      if (!(node_flags(q->n) & SD_NODE_FINAL))
        return 0;
      if (t->p.mode == SD_REFINE_ON_DEMAND && !answers_directly(node_flags(q->n))) {
        if (must_split(t, &q->s, (const sd_coord_t(*)[SD_DIM])v, -1))
          return 0;
        if (t->p.ondemand_test == SD_ONDEMAND_VERTEX_HASH && q->s.level < SD_MAX_LEVEL)
          hanging = 0; /* the same test just said so (it is skipped at the deepest level) */
      }
    }
    int have = vertex_values_at(t, (const sd_coord_t(*)[SD_DIM])v, q->vals);
    if (have < 0) {
      *st = SD_ERR_FORMAT;
      return 1;
    }
    if (have == 0) {
      if (adopt_orphans(t, (const sd_coord_t(*)[SD_DIM])v, q->vals, &q->own)) {
        /* a failed sample left them: sample them now, with no lock (and fail with them) */
        sd__gate_leave(&t->gate, sp, q->entered);
        *st = sample_owned(t, sp, &q->own);
        q->entered = sd__gate_enter(&t->gate, sp);
        if (*st != SD_OK)
          return 1;
        continue;
      }
      q->entered = wait_for_others(t, sp, &q->s, q->entered);
      continue;
    }
    /* the barycentrics straight from the leaf's code, as a cursor hit computes them: an answer
     * then depends on the leaf and the point only, not on the path that found the leaf */
    sd_simplex_barycentric(&q->s, q->p, q->lambda);
    answer(t, sp, q->n, &q->s, q->lambda, q->vals, flags, q->now, hanging, res);
    if (c)
      remember(t, c, q->n, &q->s, q->vals,
               res && res->answer != SD_ANSWER_NONE ? res->hanging : hanging, q->region, q->seen);
    return 1;
  }
}

/* The refine phase, still under the gate, from the leaf the read phase found (q->n at q->s, or
 * none): sample, measure and split (growing or pruning the tables when a step needs room) until
 * the leaf holding q->p may answer, then answer from it (filling cursor c). Leaves the gate,
 * samples whatever vertices a failed step left pending, frees q->own, and returns the query's
 * status. */
static sd_status_t
query_refine(sd_tree_t *t, sd__stripe_t *sp, query_state_t *q, unsigned flags,
             sd_query_result_t *res, sd_tree_cursor_t *c)
{
  sd_status_t st = SD_OK;
  uint64_t gen = LOAD(&t->gen);
  int clean = -1; /* >= 0 or CLEAN_ALL: what is known of s's edges (must_split) */
  for (;;) {
    st = SD_OK; /* a NEED_ROOM that made room is behind us */
    /* after the gate was left: an exclusive section may have moved or removed nodes */
    if (LOAD(&t->gen) != gen) {
      gen = LOAD(&t->gen);
      q->n = NULL;
      clean = -1;
    }
    if (!q->n || (node_flags(q->n) & SD_NODE_REFINED)) {
      q->n = locate_from(t, q->p, &q->s, q->lambda);
      if (!q->n)
        q->n = sd_nodes_locate_fast(t->nodes, q->p, &q->s, q->lambda);
      clean = -1;
    }
    if (!q->n) {
      st = SD_ERR_FORMAT;
      break;
    }
    STORE(&q->n->stamp, q->now); /* the leaf in use is the newest: a prune keeps it */
    sd_coord_t v[SD_CORNERS][SD_DIM];
    sd_simplex_vertices(&q->s, v);
    int have = vertex_values_at(t, (const sd_coord_t(*)[SD_DIM])v, q->vals);
    if (have < 0) {
      st = SD_ERR_FORMAT;
      break;
    }
    if (have == 0) {
      if (adopt_orphans(t, (const sd_coord_t(*)[SD_DIM])v, q->vals, &q->own)) {
        /* a failed sample left them: sample them now, with no lock (and fail with them) */
        sd__gate_leave(&t->gate, sp, q->entered);
        st = sample_owned(t, sp, &q->own);
        q->entered = sd__gate_enter(&t->gate, sp);
        if (st != SD_OK)
          break;
        continue;
      }
      q->entered = wait_for_others(t, sp, &q->s, q->entered);
      continue;
    }
    if (clean == -1)
      watch(t, &q->s, &q->region, &q->seen); /* else the parent's counter, which holds s too */
    int forced;
    const int step =
        decide(t, q->n, &q->s, (const sd_coord_t(*)[SD_DIM])v, q->vals, clean, &forced);
    clean = -1;
    if (step == STEP_RELOCATE)
      continue;
    if (step == STEP_ANSWER) {
      /* on-demand with the exact test: decide just found no hanging vertex (else it splits) */
      const int hanging = t->p.mode == SD_REFINE_ON_DEMAND &&
                                  t->p.ondemand_test == SD_ONDEMAND_VERTEX_HASH &&
                                  q->s.level < SD_MAX_LEVEL
                              ? 0
                              : -1;
      sd_simplex_barycentric(&q->s, q->p, q->lambda); /* as in the read phase */
      answer(t, sp, q->n, &q->s, q->lambda, q->vals, flags, q->now, hanging, res);
      if (c)
        remember(t, c, q->n, &q->s, q->vals,
                 res && res->answer != SD_ANSWER_NONE ? res->hanging : hanging, q->region, q->seen);
      break;
    }
    if (step == STEP_SAMPLE_BARY) {
      sd__gate_leave(&t->gate, sp, q->entered);
      st = measure_barycenter(t, sp, &q->s);
      q->entered = sd__gate_enter(&t->gate, sp);
      if (st != SD_OK)
        break;
      continue;
    }
    /* split: reserve the slots first (a growth needs every thread out of the gate) */
    int made = 0, hits = 0;
    if (sd__tree_budget_due(t)) {
      st = NEED_ROOM;
    } else if (t->p.mode == SD_REFINE_COMPATIBLE) {
      st = sd__tree_compat_bisect(t, sp, &q->s, &q->own, q->now);
    } else {
      room_t room = {2, 1};
      if (!sd__tree_reserve(t, sp, &room)) {
        st = NEED_ROOM;
      } else {
        st = sd__tree_bisect_one(t, sp, &q->s, q->n, &q->own, &room, q->now, q->region, &made,
                                 &hits);
        sd__tree_unreserve(sp, &room);
      }
    }
    const int k = sd_simplex_tag(&q->s); /* the new vertex's position in both children */
    if (st == NEED_ROOM || q->own.n) {
      sd__gate_leave(&t->gate, sp, q->entered);
      sd_status_t sst = q->own.n ? sample_owned(t, sp, &q->own) : SD_OK;
      if (st == NEED_ROOM && sst == SD_OK)
        st = sd__tree_make_room(t, sp, q->now) == SD_OK ? NEED_ROOM : SD_ERR_OUT_OF_MEMORY;
      if (sst != SD_OK)
        st = sst;
      q->entered = sd__gate_enter(&t->gate, sp);
    }
    if (st == NEED_ROOM) {
      q->now = tick(t, sp); /* newer than the prune's cut, if there was one */
      continue;             /* the tables have grown: the same step again */
    }
    if (st != SD_OK)
      break;
    /* The next leaf is the child of s holding p, one step down instead of a search (unless an
     * exclusive section ran meanwhile). On demand, if s passed the hanging test, its children
     * inherit what is known: the edges not at the new vertex are clean; and if this bisection
     * created the vertex, so are the edges at it (no simplex had it as a vertex, so none can
     * have split an edge at it). Unless another thread inserted a vertex near s meanwhile: the
     * region counter of s tells, once our own bumps are accounted for. */
    if (LOAD(&t->gen) == gen && q->s.level < SD_MAX_LEVEL) {
      sd_simplex_descend(&q->s, q->lambda);
      q->n = sd_nodes_find(t->nodes, sd_simplex_key(&q->s));
      const uint64_t ours = (uint64_t)hits * (REGION_BEGIN + 1);
      if (!forced && t->p.mode == SD_REFINE_ON_DEMAND && q->region >= 0 &&
          region_read(t, q->region) == q->seen + ours) {
        clean = made ? CLEAN_ALL : k; /* and s's counter keeps watching the child */
        q->seen += ours;
      }
    } else {
      q->n = NULL;
    }
  }
  sd__gate_leave(&t->gate, sp, q->entered);
  /* a step that failed (out of memory, say) may have split whole stars first: sample their new
   * vertices, so that none is left pending and the tree stays usable (a sample that fails
   * orphans them: a later query samples them again) */
  if (q->own.n)
    (void)sample_owned(t, sp, &q->own);
  owned_free(t, &q->own);
  return st;
}

/* sd_tree_query on stripe sp, with cursor c (may be NULL) as the locate hint and filled with the
 * answering leaf (or reset, level -1, when the query fails): the read phase, and the refine
 * phase when the leaf it found must be refined first. */
static sd_status_t
query(sd_tree_t *t, sd__stripe_t *sp, const double x[SD_DIM], unsigned flags,
      sd_query_result_t *res, sd_tree_cursor_t *c)
{
  query_state_t q;
  sd_tree_from_domain(t, x, q.p);
  q.n = NULL;
  q.region = -1;
  q.seen = 0;
  q.own.keys = q.own.inline_keys;
  q.own.n = 0;
  q.own.cap = sizeof q.own.inline_keys / sizeof q.own.inline_keys[0];
  if ((flags & SD_QUERY_REFINE) && LOAD(&t->n_orphans))
    retry_orphans(t, sp); /* samples that failed before: the callback may work again */

  /* The stripe's counters are written under the gate only: an exclusive section folds them into
   * the tree. */
  q.entered = sd__gate_enter(&t->gate, sp);
  q.now = tick(t, sp);
  ADD(&sp->queries, 1);
  sd_status_t st;
  if (query_read(t, sp, &q, flags, res, c, &st)) {
    sd__gate_leave(&t->gate, sp, q.entered);
    if (st != SD_OK)
      owned_free(t, &q.own);
    return st;
  }
  return query_refine(t, sp, &q, flags, res, c);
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
  if (c->leaf.level >= 0 && c->epoch == LOAD(&t->gen) && cursor_valid(t, c, flags, &ans)) {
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
