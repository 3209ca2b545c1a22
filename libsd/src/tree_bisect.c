/* tree_bisect.c: the sd-tree's bisection: one leaf (claimed, its children and midpoint inserted,
 * the split published), the compatible closure's stars (docs/algorithms.md §7.2), and the table
 * slots a stripe reserves for a step. The design: tree.c.
 */

#include "sd/sd_tree.h"

#include <float.h>
#include <math.h>
#include <pthread.h>
#include <string.h>

#include "tree_impl.h"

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
      if (__atomic_compare_exchange_n(mine, &have, have - n, 1, __ATOMIC_RELAXED, __ATOMIC_RELAXED))
        return 1;
      continue;
    }
    if (!take_room(pool, mine, n - (have > 0 ? have : 0), n + block))
      return 0;
  }
}

/* Reserve room->nodes node slots and room->verts vertex slots for one step (every claim that
 * creates a key consumes one). 0 when a table must grow first (nothing is taken then). */
int
sd__tree_reserve(sd_tree_t *t, sd__stripe_t *sp, const room_t *room)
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
void
sd__tree_unreserve(sd__stripe_t *sp, const room_t *left)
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
    sd__tree_region_bump(t, z, REGION_BEGIN, watch);
  filter_add(t, zk); /* before the key appears */
  const int created = sd__table_claim(sd__verts_table(t->verts), zk, (void **)&vals);
  if (watched) {
    const int h = sd__tree_region_bump(t, z, 1, watch);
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
sd_status_t
sd__tree_bisect_one(sd_tree_t *t, sd__stripe_t *sp, const sd_simplex_t *s, sd_node_t *n,
                    owned_t *own, room_t *room, uint32_t now, int watch, int *made, int *hits)
{
  if (made)
    *made = 0;
  if (s->level >= SD_MAX_LEVEL)
    return SD_ERR_LIMIT;
  if (!sd__tree_owned_reserve(t, own))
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
  if (!sd__tree_reserve(c->t, c->sp, &room))
    return NEED_ROOM;
  sd_status_t st = SD_OK;
  for (int m = 0; m < n && st == SD_OK; m++) {
    sd_node_t *xn = sd_nodes_find(c->t->nodes, sd_simplex_key(&star[m]));
    if (!xn)
      st = SD_ERR_FORMAT;
    else if (!(node_flags(xn) & SD_NODE_REFINED))
      st = sd__tree_bisect_one(c->t, c->sp, &star[m], xn, c->own, &room, c->now, -1, NULL, NULL);
  }
  sd__tree_unreserve(c->sp, &room);
  return st;
}

/* Compatible bisection of leaf s (docs/algorithms.md §7.2), beside other threads. */
sd_status_t
sd__tree_compat_bisect(sd_tree_t *t, sd__stripe_t *sp, const sd_simplex_t *s, owned_t *own,
                       uint32_t now)
{
  star_ctx_t c = {t, sp, own, now};
  return sd__nodes_closure(t->nodes, s, split_star, &c);
}
