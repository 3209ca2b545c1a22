/* test_mesh.h: adaptive hierarchies for the tests, built with the node table alone.
 *
 * Shared by test_locate.c (C99) and the CGAL oracle (C++17), so it is written in the common
 * subset of both: static inline helpers, explicit casts from void *, no compound literals.
 * Include test_util.h first (CHECK, test_rand).
 *
 * Refinements of the same hierarchy:
 *   - plain bisection of the leaf that contains a random point (not conforming: hanging
 *     vertices are allowed), which reaches SD_MAX_LEVEL near a focus point cheaply;
 *   - the conforming closure of docs/algorithms.md §7.2, written here independently of libsd
 *     (tm_compat_bisect): a leaf is bisected only together with its whole star, and a missing
 *     star member is first created by bisecting its parent, recursively;
 *   - the same closure by libsd's sd_nodes_bisect_compatible, whose stars the hook checks.
 */
#ifndef SD_TEST_MESH_H
#define SD_TEST_MESH_H

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "sd/sd.h"
#include "sd/sd_nodes.h"
#include "sd/sd_verts.h"

/* A growable array of codes. */
typedef struct tm_list {
  sd_simplex_t *s;
  size_t n, cap;
} tm_list_t;

static inline void
tm_push(tm_list_t *l, const sd_simplex_t *s)
{
  if (l->n == l->cap) {
    l->cap = l->cap ? 2 * l->cap : 1024;
    l->s = (sd_simplex_t *)realloc(l->s, l->cap * sizeof *l->s);
    CHECK(l->s != NULL, "out of memory");
  }
  l->s[l->n++] = *s;
}

static inline void
tm_list_free(tm_list_t *l)
{
  free(l->s);
  l->s = NULL;
  l->n = l->cap = 0;
}

/* Every stored leaf (node without SD_NODE_REFINED), in slot order. */
static inline void
tm_leaves(const sd_nodes_t *t, tm_list_t *out)
{
  size_t cur = 0;
  const sd_node_t *n;
  out->n = 0;
  while ((n = sd_nodes_next(t, &cur)) != NULL) {
    if (n->flags & SD_NODE_REFINED)
      continue;
    sd_simplex_t s;
    CHECK(sd_simplex_from_key(n->key, &s), "stored key %llx is not a code",
          (unsigned long long)n->key);
    tm_push(out, &s);
  }
}

/* Stars have at most 48 members in 4D (docs/algorithms.md §7.1). */
#define TM_STAR_MAX 64

/* compat_bisect (docs/algorithms.md §7.2) on the stored leaf s of a conforming hierarchy: bisects
 * s's whole star, creating missing members first. Adds the bisections made to *count. The
 * spec's claims are checked on the way: every member reached exists or has a stored leaf as
 * parent, and no member found is already refined. */
static inline void
tm_compat_bisect(sd_nodes_t *t, const sd_simplex_t *s, long *count)
{
  sd_simplex_t star[TM_STAR_MAX];
  int n = 1;
  star[0] = *s;
  CHECK(sd_nodes_is_leaf(t, s), "compat_bisect of a non-leaf at level %d", s->level);
  for (int x = 0; x < n; x++) {
    const int k = sd_simplex_tag(&star[x]);
    for (int i = 1; i <= SD_DIM; i++) {
      sd_simplex_t y;
      if (i == k || !sd_simplex_neighbor(&star[x], i, &y, NULL))
        continue;
      int seen = 0;
      for (int m = 0; m < n && !seen; m++)
        seen = sd_simplex_equal(&star[m], &y);
      if (seen)
        continue;
      const sd_node_t *yn = sd_nodes_find(t, sd_simplex_key(&y));
      if (!yn) {
        sd_simplex_t par;
        CHECK(y.level > 0, "a root is missing from the node table");
        sd_simplex_parent(&y, &par);
        CHECK(sd_nodes_is_leaf(t, &par),
              "missing star member's parent is not a stored leaf (level %d)", par.level);
        tm_compat_bisect(t, &par, count);
        CHECK(sd_nodes_is_leaf(t, &y), "closure did not create the star member");
      } else {
        CHECK(!(yn->flags & SD_NODE_REFINED), "star member at level %d already refined",
              y.level);
      }
      CHECK(n < TM_STAR_MAX, "star larger than %d", TM_STAR_MAX);
      star[n++] = y;
    }
  }
  for (int x = 0; x < n; x++) {
    sd_status_t st = sd_nodes_bisect(t, &star[x]);
    CHECK(st == SD_OK, "bisect star member: %s", sd_status_string(st));
  }
  *count += n;
}

/* The hook of sd_nodes_bisect_compatible in the tests: checks what the call promises of each
 * star (stored leaves of one level sharing one refinement edge) and counts the members. */
static inline sd_status_t
tm_star_hook(void *user, const sd_simplex_t *star, int n)
{
  CHECK(n >= 1 && n <= TM_STAR_MAX, "star of %d members", n);
  sd_coord_t z0[SD_DIM];
  sd_simplex_split_vertex(&star[0], z0);
  for (int m = 0; m < n; m++) {
    sd_coord_t z[SD_DIM];
    sd_simplex_split_vertex(&star[m], z);
    CHECK(star[m].level == star[0].level, "star members at levels %d and %d", star[m].level,
          star[0].level);
    CHECK(memcmp(z, z0, sizeof z) == 0, "star member %d splits another edge", m);
  }
  *(long *)user += n;
  return SD_OK;
}

/* A random lattice point, quantised to multiples of 2^-frac_bits: uniform in the cube half of
 * the time; otherwise the focus itself (1 in 8) or the focus plus a uniform offset at a random
 * scale N 2^-e, e in [0, 17], which reaches the finest levels around the focus. */
static inline void
tm_random_point(uint64_t *rng, const double focus[SD_DIM], int frac_bits, double p[SD_DIM])
{
  const uint64_t r = test_rand(rng);
  const double q = ldexp(1.0, frac_bits);
  if ((r & 1) == 0) {
    for (int j = 0; j < SD_DIM; j++)
      p[j] = test_uniform(rng) * SD_N;
  } else if ((r >> 1 & 7) == 0) {
    for (int j = 0; j < SD_DIM; j++)
      p[j] = focus[j];
  } else {
    const double scale = (double)SD_N * ldexp(1.0, -(int)(test_rand(rng) % 18));
    for (int j = 0; j < SD_DIM; j++) {
      double v = focus[j] + (2.0 * test_uniform(rng) - 1.0) * scale;
      p[j] = v < 0.0 ? 0.0 : v > SD_N ? SD_N : v;
    }
  }
  for (int j = 0; j < SD_DIM; j++)
    p[j] = floor(p[j] * q) / q;
}

/* How tm_refine bisects a leaf. */
enum { TM_PLAIN = 0, TM_CLOSURE = 1, TM_LIBSD_CLOSURE = 2 };

/* Refine: `steps` times, locate the leaf containing a random point (tm_random_point with
 * 2^-30 resolution) and, if its level is below max_level, bisect it (TM_PLAIN) or its star
 * (conforming, §7.2: TM_CLOSURE here, TM_LIBSD_CLOSURE libsd's). The random sequence does not
 * depend on the mode until the meshes differ. Returns the number of bisections. */
static inline long
tm_refine(sd_nodes_t *t, uint64_t *rng, const double focus[SD_DIM], long steps, int max_level,
          int conforming)
{
  long count = 0;
  for (long it = 0; it < steps; it++) {
    double p[SD_DIM], lam[SD_CORNERS];
    sd_simplex_t leaf;
    tm_random_point(rng, focus, 30, p);
    CHECK(sd_nodes_locate(t, p, &leaf, lam) != NULL, "locate found no root");
    if (leaf.level >= max_level)
      continue;
    if (conforming == TM_LIBSD_CLOSURE) {
      sd_status_t st = sd_nodes_bisect_compatible(t, &leaf, tm_star_hook, &count);
      CHECK(st == SD_OK, "sd_nodes_bisect_compatible: %s", sd_status_string(st));
    } else if (conforming) {
      tm_compat_bisect(t, &leaf, &count);
    } else {
      sd_status_t st = sd_nodes_bisect(t, &leaf);
      CHECK(st == SD_OK, "bisect: %s", sd_status_string(st));
      count++;
    }
  }
  return count;
}

/* One facet of one leaf, for brute-force matching by sorting: the facet's vertex keys in
 * increasing order, the leaf (index into a list) and the facet number. */
typedef struct tm_facet {
  sd_key_t vk[SD_DIM];
  size_t leaf;
  int facet;
} tm_facet_t;

static inline int
tm_cmp_key(const void *a, const void *b)
{
  const sd_key_t x = *(const sd_key_t *)a, y = *(const sd_key_t *)b;
  return x < y ? -1 : x > y;
}

static inline int
tm_cmp_facet(const void *a, const void *b)
{
  const tm_facet_t *x = (const tm_facet_t *)a, *y = (const tm_facet_t *)b;
  for (int j = 0; j < SD_DIM; j++)
    if (x->vk[j] != y->vk[j])
      return x->vk[j] < y->vk[j] ? -1 : 1;
  return 0;
}

/* All facets of all leaves, sorted by vertex set (equal facets are adjacent). Caller frees. */
static inline tm_facet_t *
tm_sorted_facets(const tm_list_t *leaves, size_t *count)
{
  const size_t n = leaves->n * SD_FACES;
  tm_facet_t *f = (tm_facet_t *)malloc((n ? n : 1) * sizeof *f);
  CHECK(f != NULL, "out of memory");
  for (size_t s = 0; s < leaves->n; s++) {
    sd_coord_t v[SD_CORNERS][SD_DIM];
    sd_simplex_vertices(&leaves->s[s], v);
    for (int i = 0; i <= SD_DIM; i++) {
      tm_facet_t *e = &f[s * SD_FACES + (size_t)i];
      int m = 0;
      for (int u = 0; u <= SD_DIM; u++)
        if (u != i)
          e->vk[m++] = sd_vertex_key(v[u]);
      qsort(e->vk, SD_DIM, sizeof e->vk[0], tm_cmp_key);
      e->leaf = s;
      e->facet = i;
    }
  }
  qsort(f, n, sizeof *f, tm_cmp_facet);
  *count = n;
  return f;
}

/* 1 if facet i of s lies on the cube boundary: all its vertices share a coordinate 0 or N. */
static inline int
tm_facet_on_boundary(sd_coord_t v[SD_CORNERS][SD_DIM], int i)
{
  for (int j = 0; j < SD_DIM; j++) {
    for (int side = 0; side <= SD_N; side += SD_N) {
      int all = 1;
      for (int u = 0; u <= SD_DIM && all; u++)
        if (u != i && v[u][j] != side)
          all = 0;
      if (all)
        return 1;
    }
  }
  return 0;
}

#endif
