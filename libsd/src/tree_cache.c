/* tree_cache.c: the sd-tree's LRU cache (pruning the leaves least recently used, and their
 * vertices) and the exclusive sections that make room for a refinement step (prune, then grow
 * the tables). The design: tree.c.
 */

#include "sd/sd_tree.h"

#include <float.h>
#include <math.h>
#include <pthread.h>
#include <string.h>

#include "tree_impl.h"

/* ---- the LRU cache ---------------------------------------------------------------------- */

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
  pn->flags &= ~(uint32_t)(SD_NODE_REFINED | SD_NODE_FINAL | SD_NODE_DEPTH_STOP | SD_NODE_CRACKED |
                           SD_NODE_RES_STOP);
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
int
sd__tree_budget_due(const sd_tree_t *t)
{
  if (!t->p.cache_bytes || budget_bytes(t) < t->prune_floor)
    return 0;
  return budget_bytes(t) > t->p.cache_bytes || LOAD(&t->room_nodes_left) < (int64_t)ROOM_NODES(t) ||
         LOAD(&t->room_verts_left) < (int64_t)ROOM_VERTS(t);
}

/* Make room for a refinement step (called without the gate): in an exclusive section, prune if
 * the tables, grown to take ROOM more slots, would break the budget, then grow them so that they
 * can. The budget counts the slot arrays as they stand; while a table grows, its old array is held
 * until the rehash is done (a transient the budget does not count; see docs/libsd.md). */
sd_status_t
sd__tree_make_room(sd_tree_t *t, sd__stripe_t *sp, uint32_t now)
{
  sd__gate_lock(&t->gate, sp);
  sd__tree_settle(t);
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
    sd__tree_filter_rebuild(t); /* still exclusive: no test looks at it now */
  if (t->prunes != prunes || nt->cap != before_n || vt->cap != before_v)
    t->gen++; /* slots moved: cursors must look again */
  /* whatever happened, the next step must not come back here for the budget at once (the tree
   * may be over a budget too small for what the queries need: then it grows by a quarter first) */
  if (st == SD_OK && sd__tree_budget_due(t))
    t->prune_floor = budget_bytes(t) + budget_bytes(t) / 4 + 1;
  note_peak(t);
  sd__gate_unlock(&t->gate, sp);
  return st;
}
