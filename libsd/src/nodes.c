/* nodes.c: the node table and the hierarchy queries that need only it (location, neighbours). */
#include "sd/sd_nodes.h"

#include <string.h>

#include "internal.h"
#include "stores.h"

struct sd_nodes {
  sd__table_t tab;
};

/* Whether n is refined. The tree's bisections set the flag with release order while other
 * threads look: the acquire makes the children it promises visible. */
static int
refined(const sd_node_t *n)
{
  return (__atomic_load_n(&n->flags, __ATOMIC_ACQUIRE) & SD_NODE_REFINED) != 0;
}

sd_status_t
sd_nodes_new(size_t capacity, const sd_allocator_t *alloc, sd_nodes_t **out)
{
  if (!out)
    return SD_ERR_INVALID_ARGUMENT;
  *out = NULL;
  if (alloc && (!alloc->alloc || !alloc->free))
    return SD_ERR_INVALID_ARGUMENT;
  const sd_allocator_t *a = alloc ? alloc : sd_allocator_default();
  sd_nodes_t *t = sd__alloc(a, sizeof *t);
  if (!t)
    return SD_ERR_OUT_OF_MEMORY;
  sd_status_t st = sd__table_init(&t->tab, sizeof(sd_node_t), capacity, a);
  if (st != SD_OK) {
    sd__free(a, t, sizeof *t);
    return st;
  }
  /* a slot claimed without a lock (the tree's bisections) starts as a new node: e(S) unknown */
  sd_node_t empty;
  memset(&empty, 0, sizeof empty);
  empty.error = -1.0f;
  sd__table_set_empty(&t->tab, (const unsigned char *)&empty + sizeof empty.key);
  *out = t;
  return SD_OK;
}

void
sd_nodes_destroy(sd_nodes_t *t)
{
  if (!t)
    return;
  sd_allocator_t a = t->tab.alloc;
  sd__table_free(&t->tab);
  sd__free(&a, t, sizeof *t);
}

size_t
sd_nodes_count(const sd_nodes_t *t)
{
  if (!t)
    return 0;
  return t->tab.count;
}

size_t
sd_nodes_bytes(const sd_nodes_t *t)
{
  if (!t)
    return 0;
  return sizeof *t + sd__table_bytes(&t->tab);
}

sd_node_t *
sd_nodes_find(const sd_nodes_t *t, sd_key_t key)
{
  if (!t || key == SD_KEY_NONE)
    return NULL;
  return sd__table_find(&t->tab, key);
}

sd_status_t
sd_nodes_insert(sd_nodes_t *t, sd_key_t key, sd_node_t **node, int *created)
{
  void *slot;
  int fresh = 0;
  if (!t || !node || key == SD_KEY_NONE)
    return SD_ERR_INVALID_ARGUMENT;
  sd_status_t st = sd__table_insert(&t->tab, key, &slot, &fresh);
  if (st != SD_OK)
    return st;
  sd_node_t *n = slot;
  if (fresh)
    n->error = -1.0f;
  if (created)
    *created = fresh;
  *node = n;
  return SD_OK;
}

int
sd_nodes_remove(sd_nodes_t *t, sd_key_t key)
{
  if (!t || key == SD_KEY_NONE)
    return 0;
  return sd__table_remove(&t->tab, key);
}

sd_status_t
sd_nodes_reserve(sd_nodes_t *t, size_t extra)
{
  if (!t)
    return SD_ERR_INVALID_ARGUMENT;
  return sd__table_reserve(&t->tab, extra);
}

sd_node_t *
sd_nodes_next(const sd_nodes_t *t, size_t *cursor)
{
  if (!t || !cursor)
    return NULL;
  return sd__table_next(&t->tab, cursor);
}

sd_status_t
sd_nodes_add_roots(sd_nodes_t *t)
{
  if (!t)
    return SD_ERR_INVALID_ARGUMENT;
  sd_status_t st = sd_nodes_reserve(t, SD_ROOTS);
  if (st != SD_OK)
    return st;
  for (int id = 0; id < SD_ROOTS; id++) {
    sd_simplex_t r;
    sd_node_t *n;
    sd_simplex_root(id, &r);
    st = sd_nodes_insert(t, sd_simplex_key(&r), &n, NULL);
    if (st != SD_OK)
      return st; /* cannot happen after the reserve */
  }
  return SD_OK;
}

/* sd_nodes_bisect for a code the caller made (valid by construction, not checked again), the
 * children stamped with the LRU clock value stamp. */
static sd_status_t
bisect_stamped(sd_nodes_t *t, const sd_simplex_t *s, uint32_t stamp)
{
  const sd_key_t key = sd_simplex_key(s);
  sd_node_t *n = sd_nodes_find(t, key);
  if (!n || (n->flags & SD_NODE_REFINED))
    return SD_ERR_INVALID_ARGUMENT;
  if (s->level >= SD_MAX_LEVEL)
    return SD_ERR_LIMIT;
  sd_status_t st = sd_nodes_reserve(t, 2); /* then neither insert can fail */
  if (st != SD_OK)
    return st;
  for (int c = 0; c < 2; c++) {
    sd_simplex_t ch;
    sd_node_t *cn;
    sd_simplex_child(s, c, &ch);
    st = sd_nodes_insert(t, sd_simplex_key(&ch), &cn, NULL);
    if (st != SD_OK)
      return st;
    cn->stamp = stamp;
  }
  n = sd_nodes_find(t, key); /* the inserts may have moved it */
  n->flags = (n->flags | SD_NODE_REFINED) & ~(uint32_t)(SD_NODE_FINAL | SD_NODE_DEPTH_STOP);
  return SD_OK;
}

sd_status_t
sd_nodes_bisect(sd_nodes_t *t, const sd_simplex_t *s)
{
  /* an invalid code can share a valid one's key (a root's, say): check the code itself */
  if (!t || !s || !sd_simplex_is_valid(s))
    return SD_ERR_INVALID_ARGUMENT;
  return bisect_stamped(t, s, 0);
}

int
sd_nodes_is_leaf(const sd_nodes_t *t, const sd_simplex_t *s)
{
  if (!t || !s || !sd_simplex_is_valid(s))
    return 0;
  const sd_node_t *n = sd_nodes_find(t, sd_simplex_key(s));
  return n && !refined(n);
}

sd_node_t *
sd_nodes_locate(const sd_nodes_t *t, const double p[SD_DIM], sd_simplex_t *leaf,
                double lambda[SD_CORNERS])
{
  if (!t || !p || !leaf || !lambda)
    return NULL;
  sd_simplex_t s;
  sd_simplex_locate_root(p, &s, lambda);
  sd_node_t *n = sd_nodes_find(t, sd_simplex_key(&s));
  while (n && refined(n) && s.level < SD_MAX_LEVEL) {
    sd_simplex_descend(&s, lambda);
    n = sd_nodes_find(t, sd_simplex_key(&s));
  }
  *leaf = s;
  return n;
}

/* The galloping search probes every LOCATE_STRIDE-th level, LOCATE_BATCH levels at a time:
 * the batch's keys are computed and their slots prefetched before the first is looked at, so a
 * query in a table larger than the caches waits for a batch's misses together rather than for a
 * chain of dependent ones (the keys depend on the point alone, not on what a lookup finds). */
#define LOCATE_STRIDE 4
#define LOCATE_BATCH 2

/* Extend p's path (path[0..*have], with barycentrics) down to level `to`. */
static void
extend_path(sd_simplex_t path[], double lam[][SD_CORNERS], int *have, int to)
{
  for (; *have < to; (*have)++) {
    path[*have + 1] = path[*have];
    memcpy(lam[*have + 1], lam[*have], sizeof lam[*have]);
    sd_simplex_descend(&path[*have + 1], lam[*have + 1]);
  }
}

sd_node_t *
sd_nodes_locate_fast(const sd_nodes_t *t, const double p[SD_DIM], sd_simplex_t *leaf,
                     double lambda[SD_CORNERS])
{
  /* path[l], lam[l] and key[l]: p's simplex, barycentrics and key at level l, made as needed */
  sd_simplex_t path[SD_MAX_LEVEL + 1];
  double lam[SD_MAX_LEVEL + 1][SD_CORNERS];
  sd_key_t key[SD_MAX_LEVEL + 1];
  int have = 0;
  if (!t || !p || !leaf || !lambda)
    return NULL;
  sd_simplex_locate_root(p, &path[0], lam[0]);
  sd_node_t *found = sd_nodes_find(t, sd_simplex_key(&path[0]));
  /* path[lo] is stored (found); path[hi] is not (-1: no such level seen yet) */
  int lo = 0, hi = -1, at_leaf = !found || !refined(found);
  while (!at_leaf && hi < 0 && lo < SD_MAX_LEVEL) {
    int probe[LOCATE_BATCH], np = 0;
    for (int l = lo + LOCATE_STRIDE; np < LOCATE_BATCH; l += LOCATE_STRIDE) {
      probe[np++] = l < SD_MAX_LEVEL ? l : SD_MAX_LEVEL;
      if (l >= SD_MAX_LEVEL)
        break;
    }
    extend_path(path, lam, &have, probe[np - 1]);
    for (int i = 0; i < np; i++) {
      key[probe[i]] = sd_simplex_key(&path[probe[i]]);
      sd__table_prefetch(&t->tab, key[probe[i]]);
    }
    for (int i = 0; i < np; i++) {
      sd_node_t *n = sd_nodes_find(t, key[probe[i]]);
      if (!n) {
        hi = probe[i];
        break;
      }
      lo = probe[i];
      found = n;
      if (!refined(n)) {
        at_leaf = 1;
        break;
      }
    }
  }
  if (!at_leaf && hi > lo + 1) {
    /* the leaf is at a level in [lo, hi): fetch the levels between together, then bisect */
    for (int l = lo + 1; l < hi; l++) {
      key[l] = sd_simplex_key(&path[l]);
      sd__table_prefetch(&t->tab, key[l]);
    }
    while (hi - lo > 1) {
      int mid = lo + (hi - lo) / 2;
      sd_node_t *n = sd_nodes_find(t, key[mid]);
      if (!n) {
        hi = mid;
        continue;
      }
      lo = mid;
      found = n;
      if (!refined(n))
        break;
    }
  }
  *leaf = path[lo];
  memcpy(lambda, lam[lo], sizeof lam[lo]);
  return found;
}

sd_node_t *
sd_nodes_locate_hint(const sd_nodes_t *t, const double p[SD_DIM], sd_simplex_t *leaf,
                     double lambda[SD_CORNERS])
{
  if (!t || !p || !leaf || !lambda)
    return NULL;
  if (leaf->level >= 0 && sd_simplex_is_valid(leaf)) {
    sd_simplex_barycentric(leaf, p, lambda);
    int inside = 1;
    for (int i = 0; i < SD_CORNERS; i++)
      inside &= lambda[i] >= 0.0;
    if (inside) {
      sd_node_t *n = sd_nodes_find(t, sd_simplex_key(leaf));
      if (n && !refined(n))
        return n;
    }
  }
  return sd_nodes_locate_fast(t, p, leaf, lambda);
}

/* 1 if every vertex of s except vertex i is a vertex of u: u's closure holds s's facet i as one
 * of its own facets (not only a part of a larger facet). */
static int
has_facet_of(const sd_simplex_t *u, const sd_simplex_t *s, int i)
{
  sd_coord_t vs[SD_CORNERS][SD_DIM], vu[SD_CORNERS][SD_DIM];
  sd_simplex_vertices(s, vs);
  sd_simplex_vertices(u, vu);
  for (int a = 0; a < SD_CORNERS; a++) {
    if (a == i)
      continue;
    int found = 0;
    for (int b = 0; b < SD_CORNERS && !found; b++)
      found = memcmp(vs[a], vu[b], sizeof vs[a]) == 0;
    if (!found)
      return 0;
  }
  return 1;
}

int
sd_nodes_leaf_neighbor(const sd_nodes_t *t, const sd_simplex_t *s, int i, sd_simplex_t *out)
{
  sd_simplex_t nb;
  int j;
  if (!t || !s || !out || i < 0 || i > SD_DIM || !sd_simplex_is_valid(s))
    return -1;
  if (!sd_simplex_neighbor(s, i, &nb, &j))
    return 0;
  const sd_node_t *n = sd_nodes_find(t, sd_simplex_key(&nb));
  if (!n) {
    /* Coarser: the nearest stored ancestor of nb is a leaf (the hierarchy is closed under
     * parent); it is the neighbour if its facet is exactly s's. Where the mesh does not conform
     * its facet may be larger (s's facet is then only a part of it, and a vertex of s hangs on
     * it). In a conforming mesh it is nb's parent. */
    while (!n) {
      if (nb.level == 0)
        return -1;
      sd_simplex_parent(&nb, &nb);
      n = sd_nodes_find(t, sd_simplex_key(&nb));
    }
    if (refined(n) || !has_facet_of(&nb, s, i))
      return -1;
    *out = nb;
    return 1;
  }
  /* Same level, or finer: descend into the child that keeps the whole shared facet (the one
   * that drops nb's non-shared vertex, which must be an end of the refinement edge) until a
   * leaf; if a bisection splits the facet, no leaf across has it whole. In a conforming mesh the
   * descent is at most one level. */
  while (refined(n)) {
    if (nb.level >= SD_MAX_LEVEL)
      return -1;
    sd_simplex_t ch[2];
    sd_simplex_child(&nb, 0, &ch[0]);
    sd_simplex_child(&nb, 1, &ch[1]);
    const int c = has_facet_of(&ch[0], s, i) ? 0 : has_facet_of(&ch[1], s, i) ? 1 : -1;
    if (c < 0)
      return -1;
    nb = ch[c];
    n = sd_nodes_find(t, sd_simplex_key(&nb));
    if (!n)
      return -1; /* a refined node without its child: not a hierarchy */
  }
  *out = nb;
  return 1;
}

/* ---- compatible refinement ---------------------------------------------------------------- */

/* is_leaf for codes this file computed (valid by construction: no check again) */
static int
leaf_unchecked(const sd_nodes_t *t, const sd_simplex_t *s)
{
  const sd_node_t *n = sd_nodes_find(t, sd_simplex_key(s));
  return n && !refined(n);
}

static sd_status_t closure(sd_nodes_t *t, const sd_simplex_t *s, sd__star_split_fn split,
                           void *user, int shared, int depth);

/* Make the missing star member y exist beside other threads that split too (the sd-tree's
 * closures): bisect its nearest stored ancestor, a leaf, by a closure of its own, until y is
 * there. Serially that ancestor is y's parent (Maubach). Beside others it may be coarser: a star
 * is bisected one member at a time, so while another thread is part way through a coarse star,
 * a member it has bisected (whose children later closures may have bisected in turn) can lie
 * next to one it has not reached yet; this closure then finishes that star, as two closures
 * that meet do. An ancestor found refined was bisected since the lookups: its children are
 * there now (a bisection stores them before the flag), so the next round starts lower. Each
 * round goes a level down, so at most y's level rounds. */
static sd_status_t
make_member(sd_nodes_t *t, const sd_simplex_t *y, sd__star_split_fn split, void *user, int depth)
{
  for (int round = 0; round <= y->level; round++) {
    if (sd_nodes_find(t, sd_simplex_key(y)))
      return SD_OK;
    sd_simplex_t a = *y;
    const sd_node_t *an = NULL;
    while (!an && a.level > 0) {
      sd_simplex_parent(&a, &a);
      an = sd_nodes_find(t, sd_simplex_key(&a));
    }
    if (!an)
      return SD_ERR_FORMAT; /* no stored root: not a hierarchy */
    if (!refined(an)) {
      const sd_status_t st = closure(t, &a, split, user, 1, depth + 1);
      if (st != SD_OK)
        return st;
    }
  }
  return sd_nodes_find(t, sd_simplex_key(y)) ? SD_OK : SD_ERR_FORMAT;
}

/* Maubach's closure as a star walk (docs/algorithms.md §7.2): collect the star of s's refinement
 * edge by crossing the facets that contain it, stepping only out of members that exist; a
 * missing member's parent is a coarser leaf, bisected first (recursively, so the members found
 * so far stay leaves); then hand the members that are still leaves to split. shared: other
 * threads split too (the sd-tree's closures), so a missing member's nearest stored ancestor may
 * be coarser than its parent for a moment (make_member); serially that is a hierarchy that does
 * not conform around s. */
static sd_status_t
closure(sd_nodes_t *t, const sd_simplex_t *s, sd__star_split_fn split, void *user, int shared,
        int depth)
{
  sd_simplex_t star[SD__STAR_MAX];
  int n = 0;
  star[n++] = *s;
  const int k = sd_simplex_tag(s);
  if (depth > SD_MAX_LEVEL + 1)
    return SD_ERR_FORMAT; /* cannot happen in a conforming mesh: each step is a level up */
  for (int m = 0; m < n; m++) {
    for (int i = 1; i <= SD_DIM; i++) {
      sd_simplex_t y;
      if (i == k || !sd_simplex_neighbor(&star[m], i, &y, NULL) || sd__in_list(star, (size_t)n, &y))
        continue;
      if (shared) {
        const sd_status_t st = make_member(t, &y, split, user, depth);
        if (st != SD_OK)
          return st;
      } else if (!sd_nodes_find(t, sd_simplex_key(&y))) {
        sd_simplex_t par;
        sd_simplex_parent(&y, &par);
        if (!leaf_unchecked(t, &par))
          return SD_ERR_FORMAT; /* Maubach: the missing member's parent is a leaf */
        const sd_status_t st = closure(t, &par, split, user, 0, depth + 1);
        if (st != SD_OK)
          return st;
      }
      if (n == SD__STAR_MAX)
        return SD_ERR_FORMAT;
      star[n++] = y;
    }
  }
  /* Members already refined exist only in a mesh that lost conformity (a failed step), or
   * because another thread's closure got there first: skip. */
  int todo = 0;
  for (int m = 0; m < n; m++)
    if (leaf_unchecked(t, &star[m]))
      star[todo++] = star[m];
  return todo ? split(user, star, todo) : SD_OK;
}

sd_status_t
sd__nodes_closure(sd_nodes_t *t, const sd_simplex_t *s, sd__star_split_fn split, void *user)
{
  return closure(t, s, split, user, 1, 0);
}

typedef struct {
  sd_nodes_t *t;
  sd_star_fn hook;
  void *user;
} serial_ctx_t;

/* Reserve for the whole star and ask the hook before the first bisection: the members share one
 * new vertex, so a star is split completely or not at all, and a failure leaves only whole stars
 * split, a conforming mesh (a half-split star has hanging vertices). */
static sd_status_t
split_serial(void *user, const sd_simplex_t *star, int n)
{
  serial_ctx_t *c = user;
  sd_status_t st = sd_nodes_reserve(c->t, 2 * (size_t)n);
  if (st == SD_OK && c->hook)
    st = c->hook(c->user, star, n);
  for (int m = 0; m < n && st == SD_OK; m++)
    st = bisect_stamped(c->t, &star[m], 0); /* codes the walk made: valid */
  return st;
}

sd_status_t
sd_nodes_bisect_compatible(sd_nodes_t *t, const sd_simplex_t *s, sd_star_fn hook, void *user)
{
  if (!t || !s || !sd_simplex_is_valid(s))
    return SD_ERR_INVALID_ARGUMENT;
  if (!leaf_unchecked(t, s))
    return SD_ERR_INVALID_ARGUMENT;
  if (s->level >= SD_MAX_LEVEL)
    return SD_ERR_LIMIT;
  serial_ctx_t c = {t, hook, user};
  return closure(t, s, split_serial, &c, 0, 0);
}

sd__table_t *
sd__nodes_table(sd_nodes_t *t)
{
  return &t->tab;
}

const sd__table_t *
sd__nodes_ctable(const sd_nodes_t *t)
{
  return &t->tab;
}
