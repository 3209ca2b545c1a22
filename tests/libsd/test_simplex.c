/* test_simplex.c: exhaustive checks of the code algebra on uniform refinement (docs/algorithms.md §9).
 *
 * Ground truth is an explicit bisection of vertex lists by Maubach's rule (§3), independent of
 * the code formulas. For every node down to TEST_LEVEL (2D 14, 3D 12, 4D 10 levels, beyond the
 * spec's table) it checks: vertices from the code equal the explicit ones; parent(child_c(S)) = S
 * with child index c; the two children halve the parent exactly; every uniform level is
 * conforming; the neighbour from the code equals brute-force facet matching on every facet,
 * boundary included; node keys are unique and invert; and, at small levels, that the validity
 * predicate accepts exactly the codes bisection reaches.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "sd/sd.h"
#include "sd/sd_nodes.h"
#include "sd/sd_verts.h"
#include "test_util.h"

#ifndef TEST_LEVEL
#if SD_DIM == 2
#define TEST_LEVEL 14
#elif SD_DIM == 3
#define TEST_LEVEL 12
#else
#define TEST_LEVEL 10
#endif
#endif

typedef struct {
  sd_simplex_t code;
  sd_coord_t v[SD_CORNERS][SD_DIM]; /* explicit vertices, in Maubach order */
  int tag;
} enode_t;

/* Exact integer determinant of the d difference vectors, in units of the finest lattice step
 * used (so the entries are small and int64 is exact). */
static int64_t
det_scaled(sd_coord_t v[SD_CORNERS][SD_DIM])
{
  const sd_coord_t g = SD_N >> (TEST_LEVEL / SD_DIM + 1);
  int64_t m[SD_DIM][SD_DIM];
  for (int i = 0; i < SD_DIM; i++)
    for (int j = 0; j < SD_DIM; j++)
      m[i][j] = (v[i + 1][j] - v[0][j]) / g;
  /* fraction-free Gaussian elimination (Bareiss): exact in integers */
  int64_t prev = 1;
  int sign = 1;
  for (int k = 0; k < SD_DIM - 1; k++) {
    if (m[k][k] == 0) {
      int r = k + 1;
      while (r < SD_DIM && m[r][k] == 0)
        r++;
      if (r == SD_DIM)
        return 0;
      for (int j = 0; j < SD_DIM; j++) {
        int64_t tmp = m[k][j];
        m[k][j] = m[r][j];
        m[r][j] = tmp;
      }
      sign = -sign;
    }
    for (int i = k + 1; i < SD_DIM; i++)
      for (int j = k + 1; j < SD_DIM; j++)
        m[i][j] = (m[i][j] * m[k][k] - m[i][k] * m[k][j]) / prev;
    prev = m[k][k];
  }
  return sign * m[SD_DIM - 1][SD_DIM - 1];
}

static int64_t
iabs64(int64_t x)
{
  return x < 0 ? -x : x;
}

static void
explicit_children(const enode_t *p, enode_t *c0, enode_t *c1)
{
  const int k = p->tag;
  sd_coord_t z[SD_DIM];
  for (int j = 0; j < SD_DIM; j++)
    z[j] = (p->v[0][j] + p->v[k][j]) / 2;
  for (int i = 0; i <= SD_DIM; i++) {
    for (int j = 0; j < SD_DIM; j++) {
      sd_coord_t a, b;
      if (i < k) {
        a = p->v[i][j];
        b = p->v[i + 1][j];
      } else if (i == k) {
        a = b = z[j];
      } else {
        a = b = p->v[i][j];
      }
      c0->v[i][j] = a;
      c1->v[i][j] = b;
    }
  }
  c0->tag = c1->tag = k == 1 ? SD_DIM : k - 1;
}

static int
same_point(const sd_coord_t *a, const sd_coord_t *b)
{
  return memcmp(a, b, sizeof(sd_coord_t) * SD_DIM) == 0;
}

/* ---- facet matching (brute force) ---------------------------------------------------- */
typedef struct {
  sd_key_t vk[SD_DIM]; /* sorted vertex keys of the facet */
  int owner[2], facet[2], n;
} fentry_t;

typedef struct {
  fentry_t *e;
  size_t cap;
} fmap_t;

static int
cmp_key(const void *a, const void *b)
{
  sd_key_t x = *(const sd_key_t *)a, y = *(const sd_key_t *)b;
  return x < y ? -1 : x > y;
}

static void
facet_keys(const enode_t *n, int i, sd_key_t vk[SD_DIM])
{
  int m = 0;
  for (int v = 0; v <= SD_DIM; v++)
    if (v != i)
      vk[m++] = sd_vertex_key(n->v[v]);
  qsort(vk, SD_DIM, sizeof vk[0], cmp_key);
}

static fentry_t *
fmap_get(fmap_t *f, const sd_key_t vk[SD_DIM])
{
  uint64_t h = 1469598103934665603ULL;
  for (int j = 0; j < SD_DIM; j++)
    h = (h ^ vk[j]) * 1099511628211ULL;
  size_t i = (size_t)(h % f->cap);
  for (;;) {
    fentry_t *e = &f->e[i];
    if (e->n == 0) {
      memcpy(e->vk, vk, sizeof e->vk);
      return e;
    }
    if (memcmp(e->vk, vk, sizeof e->vk) == 0)
      return e;
    i = (i + 1) % f->cap;
  }
}

/* A facet lies on the cube boundary iff all its vertices share a coordinate 0 or SD_N. */
static int
facet_on_boundary(const enode_t *n, int i)
{
  for (int j = 0; j < SD_DIM; j++) {
    for (int side = 0; side <= SD_N; side += SD_N) {
      int all = 1;
      for (int v = 0; v <= SD_DIM && all; v++)
        if (v != i && n->v[v][j] != side)
          all = 0;
      if (all)
        return 1;
    }
  }
  return 0;
}

static long facets_checked, boundary_facets, interior_facets;

static void
check_level_neighbors(const enode_t *lev, size_t n)
{
  fmap_t f;
  f.cap = n * SD_FACES * 2 + 1;
  f.e = calloc(f.cap, sizeof *f.e);
  CHECK(f.e != NULL, "out of memory");
  for (size_t s = 0; s < n; s++) {
    for (int i = 0; i <= SD_DIM; i++) {
      sd_key_t vk[SD_DIM];
      facet_keys(&lev[s], i, vk);
      fentry_t *e = fmap_get(&f, vk);
      CHECK(e->n < 2, "facet shared by more than two simplices at level %d", lev[s].code.level);
      e->owner[e->n] = (int)s;
      e->facet[e->n] = i;
      e->n++;
    }
  }
  /* conformity: a facet is shared by exactly two simplices unless it is on the boundary */
  for (size_t s = 0; s < n; s++) {
    for (int i = 0; i <= SD_DIM; i++) {
      sd_key_t vk[SD_DIM];
      facet_keys(&lev[s], i, vk);
      fentry_t *e = fmap_get(&f, vk);
      int bnd = facet_on_boundary(&lev[s], i);
      CHECK(e->n == (bnd ? 1 : 2), "level %d facet %d: shared by %d, boundary %d",
            lev[s].code.level, i, e->n, bnd);
      sd_simplex_t nb;
      int j = -1;
      int has = sd_simplex_neighbor(&lev[s].code, i, &nb, &j);
      facets_checked++;
      if (bnd) {
        boundary_facets++;
        CHECK(!has, "boundary facet %d at level %d got a neighbour", i, lev[s].code.level);
        continue;
      }
      interior_facets++;
      CHECK(has, "interior facet %d at level %d has no neighbour", i, lev[s].code.level);
      const enode_t *o = &lev[e->owner[0] == (int)s ? e->owner[1] : e->owner[0]];
      int oi = e->owner[0] == (int)s ? e->facet[1] : e->facet[0];
      CHECK(sd_simplex_equal(&nb, &o->code), "neighbour across facet %d at level %d differs", i,
            lev[s].code.level);
      CHECK(j == oi, "non-shared position %d, brute force says %d", j, oi);
      /* order preservation for non-sibling neighbours: vertex m equals x_m for m != i */
      if (j == i) {
        for (int m = 0; m <= SD_DIM; m++)
          if (m != i)
            CHECK(same_point(o->v[m], lev[s].v[m]), "vertex order not preserved across facet %d",
                  i);
        sd_simplex_t back;
        CHECK(sd_simplex_neighbor(&nb, i, &back, NULL) && sd_simplex_equal(&back, &lev[s].code),
              "crossing facet %d back does not return", i);
      }
    }
  }
  free(f.e);
}

static void
check_keys_unique(const enode_t *lev, size_t n)
{
  sd_key_t *k = malloc(n * sizeof *k);
  CHECK(k != NULL, "out of memory");
  for (size_t s = 0; s < n; s++) {
    k[s] = sd_simplex_key(&lev[s].code);
    CHECK(k[s] != SD_KEY_NONE, "key is SD_KEY_NONE");
    sd_simplex_t back;
    CHECK(sd_simplex_from_key(k[s], &back) && sd_simplex_equal(&back, &lev[s].code),
          "from_key(key(S)) != S at level %d", lev[s].code.level);
  }
  qsort(k, n, sizeof *k, cmp_key);
  for (size_t s = 1; s < n; s++)
    CHECK(k[s] != k[s - 1], "duplicate node key at level %d", lev[0].code.level);
  free(k);
}

/* At small levels, enumerate every (signed permutation, lattice translation) and count what
 * sd_simplex_is_valid accepts: it must be exactly the d! 2^l codes of the level, all of which
 * bisection generated (checked through their keys). */
static void
check_validity_exact(const enode_t *lev, size_t n, int level)
{
  const sd_coord_t h = SD_N >> (level / SD_DIM);
  const int side = SD_N / h + 1;
  long cells = 1;
  for (int j = 0; j < SD_DIM; j++)
    cells *= side;
  sd_key_t *k = malloc(n * sizeof *k);
  CHECK(k != NULL, "out of memory");
  for (size_t s = 0; s < n; s++)
    k[s] = sd_simplex_key(&lev[s].code);
  qsort(k, n, sizeof *k, cmp_key);
  size_t valid = 0;
  for (int sig = 0; sig < SD_SIGNED_PERMS; sig++) {
    for (long c = 0; c < cells; c++) {
      sd_simplex_t s;
      s.level = (int8_t)level;
      sd_sigperm_unrank(sig, s.a);
      long r = c;
      for (int j = 0; j < SD_DIM; j++) {
        s.t[j] = (sd_coord_t)(r % side) * h;
        r /= side;
      }
      if (!sd_simplex_is_valid(&s))
        continue;
      valid++;
      sd_key_t key = sd_simplex_key(&s);
      CHECK(bsearch(&key, k, n, sizeof *k, cmp_key) != NULL,
            "is_valid accepts a code bisection never makes (level %d)", level);
    }
  }
  CHECK(valid == n, "level %d: is_valid accepts %zu codes, bisection makes %zu", level, valid, n);
  free(k);
}

/* The signed-permutation rank against a direct Lehmer code, for every signed permutation: the
 * rank is a bijection onto 0..SD_SIGNED_PERMS-1 and sd_sigperm_unrank inverts it. */
static void
test_sigperm_rank(void)
{
  for (int sig = 0; sig < SD_SIGNED_PERMS; sig++) {
    int8_t a[SD_DIM];
    sd_sigperm_unrank(sig, a);
    int lehmer = 0, neg = 0;
    for (int i = 0; i < SD_DIM; i++) {
      int smaller = 0;
      for (int j = i + 1; j < SD_DIM; j++)
        smaller += abs(a[j]) < abs(a[i]);
      lehmer = lehmer * (SD_DIM - i) + smaller;
      neg |= (a[i] < 0) << i;
    }
    CHECK(sd_sigperm_rank(a) == sig && (lehmer << SD_DIM | neg) == sig,
          "signed permutation %d: rank %d, Lehmer code %d", sig, sd_sigperm_rank(a),
          lehmer << SD_DIM | neg);
  }
}

int
main(void)
{
  test_sigperm_rank();
  size_t n = SD_ROOTS;
  enode_t *lev = malloc(n * sizeof *lev);
  CHECK(lev != NULL, "out of memory");
  for (int id = 0; id < SD_ROOTS; id++) {
    enode_t *e = &lev[id];
    sd_simplex_root(id, &e->code);
    e->tag = SD_DIM;
    /* explicit Kuhn simplex: x_0 = 0, x_i = x_{i-1} + N e_pi(i) */
    memset(e->v, 0, sizeof e->v);
    for (int i = 1; i <= SD_DIM; i++) {
      memcpy(e->v[i], e->v[i - 1], sizeof e->v[i]);
      e->v[i][e->code.a[i - 1] - 1] += SD_N;
    }
    CHECK(sd_simplex_root_of_point((double[SD_DIM]){0}, &e->code) >= 0, "root_of_point");
    sd_simplex_root(id, &e->code);
  }
  /* the roots tile the cube: their volumes sum to N^d (d! simplices of volume N^d/d!) */
  long nodes = 0, internal = 0;
  for (int level = 0; level <= TEST_LEVEL; level++) {
    int64_t vol_sum = 0;
    for (size_t s = 0; s < n; s++) {
      enode_t *e = &lev[s];
      sd_coord_t v[SD_CORNERS][SD_DIM];
      CHECK(e->code.level == level, "level");
      CHECK(sd_simplex_is_valid(&e->code), "generated code invalid at level %d", level);
      CHECK(sd_simplex_tag(&e->code) == e->tag, "tag %d, explicit %d", sd_simplex_tag(&e->code),
            e->tag);
      sd_simplex_vertices(&e->code, v);
      for (int i = 0; i <= SD_DIM; i++)
        CHECK(same_point(v[i], e->v[i]), "level %d vertex %d from code differs", level, i);
      int64_t det = det_scaled(e->v);
      CHECK(det != 0, "degenerate simplex at level %d", level);
      vol_sum += iabs64(det);
    }
    /* the level tiles the cube: sum |det| = d! vol(cube) in scaled units, independent of level */
    {
      int64_t cube = 1, fact = 1;
      for (int j = 0; j < SD_DIM; j++) {
        cube *= (int64_t)1 << (TEST_LEVEL / SD_DIM + 1);
        fact *= j + 1;
      }
      CHECK(vol_sum == cube * fact, "level %d volumes sum to %lld, cube %lld", level,
            (long long)vol_sum, (long long)(cube * fact));
    }
    check_level_neighbors(lev, n);
    check_keys_unique(lev, n);
    if (level <= 2 * SD_DIM - 1)
      check_validity_exact(lev, n, level);
    nodes += (long)n;
    if (level == TEST_LEVEL)
      break;
    /* next level: children by code and by explicit bisection */
    enode_t *next = malloc(2 * n * sizeof *next);
    CHECK(next != NULL, "out of memory");
    for (size_t s = 0; s < n; s++) {
      enode_t *p = &lev[s], *c0 = &next[2 * s], *c1 = &next[2 * s + 1];
      explicit_children(p, c0, c1);
      sd_simplex_child(&p->code, 0, &c0->code);
      sd_simplex_child(&p->code, 1, &c1->code);
      sd_coord_t z[SD_DIM];
      sd_simplex_split_vertex(&p->code, z);
      CHECK(same_point(z, c0->v[p->tag]), "split vertex differs from the midpoint");
      int64_t dp = iabs64(det_scaled(p->v));
      for (int c = 0; c < 2; c++) {
        enode_t *ch = c ? c1 : c0;
        sd_simplex_t par;
        CHECK(sd_simplex_child_index(&ch->code) == c, "child_index of child %d at level %d", c,
              level + 1);
        sd_simplex_parent(&ch->code, &par);
        CHECK(sd_simplex_equal(&par, &p->code), "parent(child_%d(S)) != S at level %d", c, level);
        /* halving: each child has half the parent's volume, and their vertex lists are the
         * parent's with x_k (child 0) or x_0 (child 1) replaced by the midpoint */
        CHECK(2 * iabs64(det_scaled(ch->v)) == dp, "child %d does not halve its parent", c);
      }
      internal++;
    }
    free(lev);
    lev = next;
    n *= 2;
  }
  free(lev);
  printf("test_simplex (d=%d): levels 0-%d, %ld nodes (%ld internal), %ld facets "
         "(%ld interior, %ld boundary), %ld checks: ok\n",
         SD_DIM, TEST_LEVEL, nodes, internal, facets_checked, interior_facets, boundary_facets,
         sd_test_checks);
  return 0;
}
