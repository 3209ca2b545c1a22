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
 *
 * Files: this one holds creation, parameters, the vertex filter, statistics and checks;
 * tree_query.c the queries (the read phase, the refine phase, the cursors); tree_bisect.c the
 * bisection of a leaf and the compatible closure; tree_cache.c the LRU cache and the exclusive
 * sections that grow the tables or prune; tree_impl.h what they share.
 */

#include "sd/sd_tree.h"

#include <float.h>
#include <math.h>
#include <pthread.h>
#include <string.h>

#include "tree_impl.h"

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

/* ---- the vertex filter -------------------------------------------------------------------- */

/* Size the filter for the vertex table and fill it with every key (exclusive, or no query
 * running). Without memory the tree goes on without it. */
void
sd__tree_filter_rebuild(sd_tree_t *t)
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
    sd__tree_filter_rebuild(t);
  t->room_nodes_left = (int64_t)nt->limit - (int64_t)nt->count;
  t->room_verts_left = (int64_t)vt->limit - (int64_t)vt->count;
}

void
sd__tree_settle(const sd_tree_t *t)
{
  settle((sd_tree_t *)t); /* the tree is never const itself: only the callers' view of it */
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
  /* later, without memory, a rebuild goes on without it; not at creation */
  sd__tree_filter_rebuild(t);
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
    if (st == SD_OK && sd__tree_sample_at(t, pt, vals) != 0)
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

/* ---- statistics, cracks, checks --------------------------------------------------------- */

void
sd_tree_counters(const sd_tree_t *t, sd_tree_stats_t *st)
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
}

void
sd_tree_stats(const sd_tree_t *t, sd_tree_stats_t *st)
{
  sd_tree_counters(t, st);
  if (!t || !st)
    return;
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
      cracked = !answers_directly(n->flags) && sd__tree_leaf_hanging(t, &s);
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
    int have = sd__tree_vertex_values(t, &s, vals);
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
                        "final leaf at level %d has e(S) = %g above the threshold %g", s.level,
                        (double)n->error, t->p.threshold);
      if (depth_stop && !ok_depth && !res_stop)
        return sd__fail(err, errlen, SD_ERR_FORMAT, "depth-stopped leaf above the constraint");
    }
    if (t->p.mode == SD_REFINE_COMPATIBLE && sd__tree_leaf_hanging(t, &s))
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
