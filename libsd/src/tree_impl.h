/* tree_impl.h: what the files of the sd-tree's implementation share (tree.c, tree_query.c,
 * tree_bisect.c, tree_cache.c; not installed, and not seen by dump.c, which needs only the
 * tree's state in tree_internal.h). The small helpers are static inline, so that splitting the
 * files changed no cost on the query's paths; the functions that cross files are sd__tree_
 * internals (hidden: libsd builds with -fvisibility=hidden and exports only SD_API).
 */
#ifndef SD_TREE_IMPL_H
#define SD_TREE_IMPL_H

#include <stdint.h>
#include <string.h>

#include "internal.h"
#include "params.h"
#include "stores.h"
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

/* One insertion begun, in a region counter (begun << 32 | ended: tree_internal.h). */
#define REGION_BEGIN ((uint64_t)1 << 32)

/* ---- small helpers --------------------------------------------------------------------- */

/* The vertex filter's words for a vertex table of cap slots: 16 bits a slot, a power of 2. */
static inline size_t
filter_words_for(size_t cap)
{
  size_t w = 64;
  while (w < cap / 4)
    w *= 2;
  return w;
}
/* What the cache budget counts: the slot arrays (with the vertex filter) and the header. */
static inline size_t
budget_bytes(const sd_tree_t *t)
{
  return sizeof *t + sd_nodes_bytes(t->nodes) + sd_verts_bytes(t->verts) +
         t->filter_words * sizeof *t->filter + (t->aux ? sd_verts_bytes(t->aux) : 0);
}
/* Everything the tree holds: also its fixed per-thread stripes and region counters. */
static inline size_t
tree_bytes(const sd_tree_t *t)
{
  return budget_bytes(t) + t->gate.block_bytes + SD__REGIONS * sizeof *t->regions;
}
static inline void
note_peak(sd_tree_t *t)
{
  size_t b = tree_bytes(t);
  if (b > t->peak_bytes)
    t->peak_bytes = b;
}
static inline double
distance(const sd_tree_t *t, const float *a, const float *b)
{
  return sd__params_distance(&t->p, a, b);
}
static inline int
timed(const sd_tree_t *t)
{
  return t->gate.timed;
}
/* ---- node and vertex fields that other threads change -------------------------------------- */

static inline uint32_t
node_flags(const sd_node_t *n)
{
  return __atomic_load_n(&n->flags, __ATOMIC_ACQUIRE);
}

static inline float
node_error(const sd_node_t *n)
{
  float e;
  __atomic_load(&n->error, &e, __ATOMIC_RELAXED);
  return e;
}

static inline void
set_error(sd_node_t *n, float e)
{
  __atomic_store(&n->error, &e, __ATOMIC_RELAXED);
}

/* Set bits on a node that is still a leaf; 0 if it was bisected meanwhile. */
static inline int
flags_set_leaf(sd_node_t *n, uint32_t bits)
{
  uint32_t f = __atomic_load_n(&n->flags, __ATOMIC_RELAXED);
  do {
    if (f & SD_NODE_REFINED)
      return 0;
  } while (
      !__atomic_compare_exchange_n(&n->flags, &f, f | bits, 1, __ATOMIC_RELAXED, __ATOMIC_RELAXED));
  return 1;
}

static inline void
flags_clear(sd_node_t *n, uint32_t bits)
{
  __atomic_fetch_and(&n->flags, ~bits, __ATOMIC_RELAXED);
}

/* A vertex being sampled by the thread that inserted it (channel 0 NaN). The load pairs with
 * the store that publishes the values: once it reads a value, the others are there. Sequentially
 * consistent for the sleep protocol (wait_for_others); on x86 that is a plain load. */
static inline int
pending(const float *v)
{
  float f;
  __atomic_load(v, &f, __ATOMIC_SEQ_CST);
  return f != f;
}

/* An orphaned vertex (see the top of this file): channel 0 is a NaN with this payload; a vertex
 * being sampled has the plain NAN (another payload). */
#define ORPHAN_BITS 0x7fc0a5a5u

static inline float
orphan_value(void)
{
  const uint32_t b = ORPHAN_BITS;
  float f;
  memcpy(&f, &b, sizeof f);
  return f;
}

static inline void
mark_orphan(float *v)
{
  float f = orphan_value();
  __atomic_store(v, &f, __ATOMIC_SEQ_CST); /* as a sample's publication (wait_for_others) */
}

static inline int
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
static inline int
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
static inline int
any_orphan(const float *vals[SD_CORNERS])
{
  for (int i = 0; i < SD_CORNERS; i++)
    if (vals[i] && is_orphan(vals[i]))
      return 1;
  return 0;
}

/* e(S) as stored: a distance beyond float range (samples near FLT_MAX) saturates at FLT_MAX, so
 * that it stays finite (the dump format refuses infinite errors) and above every threshold. */
static inline float
stored_error(double e)
{
  return e < (double)FLT_MAX ? (float)e : FLT_MAX;
}

/* A final leaf at the depth or the caller's resolution limit: its queries are evaluated
 * directly (SD_ANSWER_DEPTH_STOP, SD_ANSWER_RES_STOP), never interpolated. */
static inline int
answers_directly(uint32_t flags)
{
  return (flags & (SD_NODE_FINAL | SD_NODE_DEPTH_STOP)) == (SD_NODE_FINAL | SD_NODE_DEPTH_STOP);
}

/* How a leaf with flags f answers. */
static inline sd_answer_t
answer_of(uint32_t f)
{
  if (f & SD_NODE_DEPTH_STOP)
    return (f & SD_NODE_RES_STOP) ? SD_ANSWER_RES_STOP : SD_ANSWER_DEPTH_STOP;
  return (f & SD_NODE_FINAL) ? SD_ANSWER_INTERPOLATED : SD_ANSWER_NOT_FINAL;
}

/* Bits independent of the table's hash (which places the key): the word from the low bits, the
 * two bit positions from the top twelve. */
static inline uint64_t
filter_hash(sd_key_t k)
{
  return sd__mix64(k ^ 0x5bd1e9955bd1e995ULL);
}
static inline uint64_t
filter_mask(uint64_t h)
{
  return ((uint64_t)1 << (h >> 52 & 63)) | ((uint64_t)1 << (h >> 58));
}
/* 0 if key is surely not a vertex; 1 if it may be (look it up). An inserter sets the bits
 * before its key appears (release), so a key a lookup could have seen has its bits set. */
static inline int
filter_maybe(const sd_tree_t *t, sd_key_t k)
{
  if (!t->filter)
    return 1;
  const uint64_t h = filter_hash(k), m = filter_mask(h);
  return (__atomic_load_n(&t->filter[h & (t->filter_words - 1)], __ATOMIC_ACQUIRE) & m) == m;
}
static inline void
filter_add(sd_tree_t *t, sd_key_t k)
{
  if (!t->filter)
    return;
  const uint64_t h = filter_hash(k);
  __atomic_fetch_or(&t->filter[h & (t->filter_words - 1)], filter_mask(h), __ATOMIC_RELEASE);
}
static inline int
key_level(sd_key_t key)
{
  return (int)(key >> (SD_SIG_BITS + SD_DIM * SD_KEY_QBITS_RAW));
}

/* ---- across the files ------------------------------------------------------------------ */

/* The vertex filter (tree.c). */
void sd__tree_filter_rebuild(sd_tree_t *t);

/* The region counters (tree_query.c). */
int sd__tree_region_bump(sd_tree_t *t, const sd_coord_t z[SD_DIM], uint64_t by, int watch);

/* Vertices (tree_query.c). */
int sd__tree_vertex_values(const sd_tree_t *t, const sd_simplex_t *s,
                           const float *vals[SD_CORNERS]);
int sd__tree_owned_reserve(sd_tree_t *t, owned_t *o);
int sd__tree_sample_at(const sd_tree_t *t, const double p[SD_DIM], float *out);

/* The on-demand test (tree_query.c). */
int sd__tree_leaf_hanging(const sd_tree_t *t, const sd_simplex_t *s);

/* Reserved table slots and bisection (tree_bisect.c). */
int sd__tree_reserve(sd_tree_t *t, sd__stripe_t *sp, const room_t *room);
void sd__tree_unreserve(sd__stripe_t *sp, const room_t *left);
sd_status_t sd__tree_bisect_one(sd_tree_t *t, sd__stripe_t *sp, const sd_simplex_t *s, sd_node_t *n,
                                owned_t *own, room_t *room, uint32_t now, int watch, int *made,
                                int *hits);
sd_status_t sd__tree_compat_bisect(sd_tree_t *t, sd__stripe_t *sp, const sd_simplex_t *s,
                                   owned_t *own, uint32_t now);

/* Exclusive sections (tree_cache.c). */
int sd__tree_budget_due(const sd_tree_t *t);
sd_status_t sd__tree_make_room(sd_tree_t *t, sd__stripe_t *sp, uint32_t now);

#endif
