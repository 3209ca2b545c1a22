/* test_locate.c: point location, barycentrics, interpolation and leaf neighbours on adaptive
 * hierarchies (docs/algorithms.md §5, §6.2, §7.2).
 *
 * Ground truth is exact: every query point is a multiple of 2^-FRAC_BITS lattice units, so
 * after scaling by 2^FRAC_BITS it is an integer, and its barycentric coordinates in a simplex
 * are exact rationals num_i / den computed with int64 only (Cramer's rule on the simplex's
 * edge vectors in units of half its cube size, whose adjugate has tiny entries; see
 * exact_bary). Containment is "every num_i >= 0", with no tolerance.
 *
 * Checked: roots on ties; locate and locate_fast return the same stored leaf, which contains
 * the point exactly; the descent's barycentrics against the exact ones and the direct
 * formula; reconstruction of the point; interpolation of two random linear functions from an
 * sd_verts table at depths down to SD_MAX_LEVEL; leaf neighbours on conforming meshes made by
 * compat_bisect against brute-force facet matching, and -1 where the mesh was broken.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "sd/sd.h"
#include "sd/sd_nodes.h"
#include "sd/sd_verts.h"
#include "test_util.h"
#include "test_mesh.h"

/* Query points are multiples of 2^-70 lattice units (every double >= 2^-17 is; smaller
 * coordinates are rounded to that grid). Exact values are two int64 digits in base 2^40,
 * v = hi 2^40 + lo with 0 <= lo < 2^40: p 2^70 needs 85 bits, and the sums in exact_bary
 * stay below 2^54 in hi. */
#define FRAC_BITS 70
#define LO_BITS 40
#define LO_ONE ((int64_t)1 << LO_BITS)
/* Points built on vertices, edges and facets use 2^-8 weights: their barycentrics are short
 * dyadic numbers, so the double descent must reproduce them bit for bit. */
#define COARSE_BITS 8

#if SD_DIM == 2
#define HIER_STEPS 3000
#define QUERIES 20000
#define CONF_STEPS 1500
#define CONF_LEVEL SD_MAX_LEVEL
#elif SD_DIM == 3
#define HIER_STEPS 3000
#define QUERIES 15000
#define CONF_STEPS 800
#define CONF_LEVEL 24
#else
#define HIER_STEPS 4000
#define QUERIES 20000
#define CONF_STEPS 250
#define CONF_LEVEL 16
#endif

static double
dabs(double x)
{
  return x < 0 ? -x : x;
}

/* ---- exact barycentrics ----------------------------------------------------------------- */
typedef struct {
  int64_t hi, lo;
} xnum_t;

static xnum_t
xn_make(int64_t hi, int64_t lo)
{
  int64_t c = lo / LO_ONE; /* floor division: bring lo into [0, 2^40) */
  if (lo % LO_ONE < 0)
    c--;
  xnum_t r;
  r.hi = hi + c;
  r.lo = lo - c * LO_ONE;
  return r;
}

static int
xn_sign(xnum_t x)
{
  return x.hi != 0 ? (x.hi > 0 ? 1 : -1) : x.lo > 0;
}

static double
xn_double(xnum_t x)
{
  return ldexp((double)x.hi, LO_BITS) + (double)x.lo;
}

static int
xn_eq(xnum_t a, xnum_t b)
{
  return a.hi == b.hi && a.lo == b.lo;
}

typedef struct {
  xnum_t num[SD_CORNERS]; /* lambda_i = num[i] / den */
  xnum_t den;             /* > 0 */
} xbary_t;

/* Determinant of the n x n submatrix of m on the given rows and columns (Laplace expansion;
 * used only on matrices with entries in [-2, 2], so int64 is exact). */
static int64_t
det_sub(int64_t m[SD_DIM][SD_DIM], int n, const int *rows, const int *cols)
{
  if (n == 1)
    return m[rows[0]][cols[0]];
  int64_t sum = 0;
  int sub[SD_DIM];
  for (int c = 0; c < n; c++) {
    int w = 0;
    for (int u = 0; u < n; u++)
      if (u != c)
        sub[w++] = cols[u];
    const int64_t term = m[rows[0]][cols[c]] * det_sub(m, n - 1, rows + 1, sub);
    sum += c % 2 ? -term : term;
  }
  return sum;
}

/* Exact barycentrics of p (on the 2^-FRAC_BITS grid) in s, from its vertices alone. With
 * g = h/2, the edge matrix E (column i = (x_{i+1} - x_0) / g) has entries in [-2, 2];
 * p - x_0 = g E mu with mu the barycentrics of x_1..x_d, so mu = adj(E) D / (det(E) g 2^F)
 * with D = (p - x_0) 2^F an integer vector. */
static void
exact_bary(const sd_simplex_t *s, const double p[SD_DIM], xbary_t *out)
{
  sd_coord_t v[SD_CORNERS][SD_DIM];
  sd_simplex_vertices(s, v);
  const int64_t g = sd_simplex_cube_size(s) / 2;
  int64_t e[SD_DIM][SD_DIM];
  xnum_t d[SD_DIM];
  for (int j = 0; j < SD_DIM; j++) {
    CHECK(p[j] >= 0 && p[j] <= SD_N, "point outside the cube");
    const double hi = floor(ldexp(p[j], FRAC_BITS - LO_BITS));
    const double lo = ldexp(p[j] - ldexp(hi, LO_BITS - FRAC_BITS), FRAC_BITS);
    CHECK(lo == floor(lo) && lo >= 0 && lo < ldexp(1.0, LO_BITS), "point off the 2^-%d grid",
          FRAC_BITS);
    d[j] = xn_make((int64_t)hi - ((int64_t)v[0][j] << (FRAC_BITS - LO_BITS)), (int64_t)lo);
    for (int i = 0; i < SD_DIM; i++) {
      const int64_t diff = v[i + 1][j] - v[0][j];
      CHECK(diff % g == 0 && diff / g >= -2 && diff / g <= 2, "edge not on the g lattice");
      e[j][i] = diff / g;
    }
  }
  int all[SD_DIM];
  for (int j = 0; j < SD_DIM; j++)
    all[j] = j;
  const int64_t det = det_sub(e, SD_DIM, all, all);
  CHECK(det != 0 && det >= -512 && det <= 512, "edge determinant %lld", (long long)det);
  xnum_t den = xn_make(det * g * ((int64_t)1 << (FRAC_BITS - LO_BITS)), 0), rest = den;
  for (int i = 0; i < SD_DIM; i++) {
    /* row i of adj(E): cofactor (j, i) of E, i.e. drop row j and column i */
    int64_t hi = 0, lo = 0;
    for (int j = 0; j < SD_DIM; j++) {
      int rows[SD_DIM], cols[SD_DIM], r = 0, c = 0;
      for (int u = 0; u < SD_DIM; u++) {
        if (u != j)
          rows[r++] = u;
        if (u != i)
          cols[c++] = u;
      }
      const int64_t cof = ((i + j) % 2 ? -1 : 1) * det_sub(e, SD_DIM - 1, rows, cols);
      CHECK(cof >= -64 && cof <= 64, "cofactor %lld", (long long)cof);
      hi += cof * d[j].hi;
      lo += cof * d[j].lo;
    }
    out->num[i + 1] = xn_make(hi, lo);
    rest = xn_make(rest.hi - out->num[i + 1].hi, rest.lo - out->num[i + 1].lo);
  }
  out->num[0] = rest;
  if (xn_sign(den) < 0) {
    den = xn_make(-den.hi, -den.lo);
    for (int i = 0; i <= SD_DIM; i++)
      out->num[i] = xn_make(-out->num[i].hi, -out->num[i].lo);
  }
  out->den = den;
}

static double
xb_lambda(const xbary_t *b, int i)
{
  return xn_double(b->num[i]) / xn_double(b->den);
}

static int
xb_contains(const xbary_t *b)
{
  for (int i = 0; i <= SD_DIM; i++)
    if (xn_sign(b->num[i]) < 0)
      return 0;
  return 1;
}

static int
xb_on_boundary(const xbary_t *b)
{
  for (int i = 0; i <= SD_DIM; i++)
    if (xn_sign(b->num[i]) == 0)
      return 1;
  return 0;
}

/* Round to the 2^-FRAC_BITS grid. */
static double
on_grid(double x)
{
  return ldexp(floor(ldexp(x, FRAC_BITS)), -FRAC_BITS);
}

/* Exact barycentrics of a simplex's own vertices are the unit vectors, and a point beyond a
 * vertex is outside: a self-test of exact_bary, so the containment checks cannot pass
 * vacuously. */
static void
check_exact_bary_on_vertices(const sd_simplex_t *s)
{
  sd_coord_t v[SD_CORNERS][SD_DIM];
  sd_simplex_vertices(s, v);
  for (int i = 0; i <= SD_DIM; i++) {
    double p[SD_DIM];
    xbary_t b;
    for (int j = 0; j < SD_DIM; j++)
      p[j] = v[i][j];
    exact_bary(s, p, &b);
    for (int u = 0; u <= SD_DIM; u++)
      CHECK(xn_eq(b.num[u], u == i ? b.den : xn_make(0, 0)), "exact_bary of vertex %d: "
            "num[%d] wrong", i, u);
  }
  /* just beyond x_i, away from the centroid: num[i] > den and some other num < 0 */
  for (int i = 0; i <= SD_DIM; i++) {
    double p[SD_DIM];
    xbary_t b;
    int inside_cube = 1;
    for (int j = 0; j < SD_DIM; j++) {
      double c = 0;
      for (int u = 0; u <= SD_DIM; u++)
        c += v[u][j];
      p[j] = on_grid(v[i][j] + (v[i][j] - c / SD_CORNERS) * ldexp(1.0, -10));
      inside_cube &= p[j] >= 0 && p[j] <= SD_N;
    }
    if (!inside_cube)
      continue;
    exact_bary(s, p, &b);
    CHECK(!xb_contains(&b), "a point beyond x_%d is reported inside", i);
  }
}

/* ---- roots and ties ------------------------------------------------------------------------ */
static long tie_points;

static void
check_root_point(const double p[SD_DIM])
{
  sd_simplex_t r1, r2, r3;
  double lam[SD_CORNERS];
  xbary_t b;
  const int id = sd_simplex_root_of_point(p, &r1);
  CHECK(id >= 0 && id < SD_ROOTS, "root id %d", id);
  sd_simplex_root(id, &r2);
  CHECK(sd_simplex_equal(&r1, &r2), "root_of_point's code is not root %d", id);
  sd_simplex_locate_root(p, &r3, lam);
  CHECK(sd_simplex_equal(&r1, &r3), "locate_root and root_of_point disagree");
  exact_bary(&r1, p, &b);
  CHECK(xb_contains(&b), "root %d does not contain (%g %g ...)", id, p[0], p[1]);
  double sum = 0;
  for (int i = 0; i <= SD_DIM; i++) {
    CHECK(lam[i] == xb_lambda(&b, i), "root barycentric %d inexact", i);
    sum += lam[i];
  }
  CHECK(sum == 1.0, "root barycentrics sum to %.17g", sum);
  tie_points++;
}

static void
test_roots(uint64_t *rng)
{
  /* every point of the 5^d grid {0, N/4, N/2, 3N/4, N}^d: full of ties and boundary points */
  long cells = 1;
  for (int j = 0; j < SD_DIM; j++)
    cells *= 5;
  for (long c = 0; c < cells; c++) {
    double p[SD_DIM];
    long r = c;
    for (int j = 0; j < SD_DIM; j++) {
      p[j] = (double)(r % 5) * (SD_N / 4);
      r /= 5;
    }
    check_root_point(p);
  }
  /* random points with forced ties between random pairs of coordinates */
  for (int it = 0; it < 4000; it++) {
    double p[SD_DIM];
    for (int j = 0; j < SD_DIM; j++)
      p[j] = on_grid(test_uniform(rng) * SD_N);
    const int ties = 1 + (int)(test_rand(rng) % SD_DIM);
    for (int t = 0; t < ties; t++)
      p[test_rand(rng) % SD_DIM] = p[test_rand(rng) % SD_DIM];
    check_root_point(p);
  }
}

/* ---- one adaptive hierarchy: location and interpolation ----------------------------------- */
typedef struct {
  double c[2][SD_DIM + 1]; /* f_c(x) = c[0] + sum c[1+j] x_j, integer coefficients */
  double range[2];         /* max - min of f_c over the cube */
} linfun_t;

static double
linfun_eval(const linfun_t *f, int ch, const double x[SD_DIM])
{
  double v = f->c[ch][0];
  for (int j = 0; j < SD_DIM; j++)
    v += f->c[ch][1 + j] * x[j];
  return v;
}

typedef struct {
  long queries, on_boundary, deep, coarse_exact, inexact;
  int max_level;
  double max_neg, max_sum_err, max_direct_err, max_exact_err, max_recon_err, max_interp_err;
} loc_stats_t;

static void
check_query(const sd_nodes_t *t, const sd_verts_t *vt, const linfun_t *f, const double p[SD_DIM],
            int coarse, loc_stats_t *st)
{
  sd_simplex_t l1, l2;
  double lam1[SD_CORNERS], lam2[SD_CORNERS], direct[SD_CORNERS];
  const sd_node_t *n1 = sd_nodes_locate(t, p, &l1, lam1);
  const sd_node_t *n2 = sd_nodes_locate_fast(t, p, &l2, lam2);
  CHECK(n1 != NULL && n2 != NULL, "no leaf found");
  CHECK(sd_simplex_equal(&l1, &l2) && n1 == n2, "locate (level %d) and locate_fast (level %d) "
        "differ", l1.level, l2.level);
  CHECK(n1 == sd_nodes_find(t, sd_simplex_key(&l1)), "returned node is not the leaf's");
  CHECK(sd_nodes_is_leaf(t, &l1), "located simplex (level %d) is not a stored leaf", l1.level);
  xbary_t b;
  exact_bary(&l1, p, &b);
  CHECK(xb_contains(&b), "leaf at level %d does not contain the point exactly", l1.level);
  sd_simplex_barycentric(&l1, p, direct);
  sd_coord_t v[SD_CORNERS][SD_DIM];
  sd_simplex_vertices(&l1, v);
  double sum = 0;
  int inexact = 0;
  for (int i = 0; i <= SD_DIM; i++) {
    const double ex = xb_lambda(&b, i);
    CHECK(lam1[i] >= -1e-12, "barycentric %d = %g at level %d", i, lam1[i], l1.level);
    CHECK(dabs(lam1[i] - lam2[i]) <= 1e-12, "locate_fast barycentric differs");
    CHECK(dabs(lam1[i] - direct[i]) <= 1e-9, "descent %.17g, direct %.17g", lam1[i], direct[i]);
    CHECK(dabs(lam1[i] - ex) <= 1e-9, "descent %.17g, exact %.17g", lam1[i], ex);
    if (coarse) {
      CHECK(lam1[i] == ex && direct[i] == ex, "dyadic barycentric not exact: %.17g %.17g %.17g",
            lam1[i], direct[i], ex);
    }
    inexact += lam1[i] != ex;
    if (-lam1[i] > st->max_neg)
      st->max_neg = -lam1[i];
    if (dabs(lam1[i] - direct[i]) > st->max_direct_err)
      st->max_direct_err = dabs(lam1[i] - direct[i]);
    if (dabs(lam1[i] - ex) > st->max_exact_err)
      st->max_exact_err = dabs(lam1[i] - ex);
    sum += lam1[i];
  }
  CHECK(dabs(sum - 1.0) <= 1e-12, "barycentrics sum to %.17g", sum);
  if (dabs(sum - 1.0) > st->max_sum_err)
    st->max_sum_err = dabs(sum - 1.0);
  for (int j = 0; j < SD_DIM; j++) {
    double x = 0;
    for (int i = 0; i <= SD_DIM; i++)
      x += lam1[i] * v[i][j];
    CHECK(dabs(x - p[j]) <= 1e-9 * SD_N, "reconstruction off by %g", x - p[j]);
    if (dabs(x - p[j]) / SD_N > st->max_recon_err)
      st->max_recon_err = dabs(x - p[j]) / SD_N;
  }
  double out[2];
  sd_status_t s = sd_verts_interpolate(vt, &l1, lam1, out);
  CHECK(s == SD_OK, "interpolate: %s", sd_status_string(s));
  for (int ch = 0; ch < 2; ch++) {
    const double err = dabs(out[ch] - linfun_eval(f, ch, p)) / f->range[ch];
    CHECK(err <= 1e-12, "interpolated channel %d off by %g of its range at level %d", ch, err,
          l1.level);
    if (err > st->max_interp_err)
      st->max_interp_err = err;
  }
  st->queries++;
  st->coarse_exact += coarse;
  st->inexact += inexact > 0;
  st->on_boundary += xb_on_boundary(&b);
  st->deep += l1.level >= 40 || l1.level >= SD_MAX_LEVEL - 2;
  if (l1.level > st->max_level)
    st->max_level = l1.level;
}

/* A point on the closure of leaf s: 2^-COARSE_BITS weights on 1..d of its vertices, so it
 * lies on a facet, edge or vertex. */
static void
closure_point(uint64_t *rng, const sd_simplex_t *s, double p[SD_DIM])
{
  sd_coord_t v[SD_CORNERS][SD_DIM];
  sd_simplex_vertices(s, v);
  int w[SD_CORNERS] = {0};
  const int used = 1 + (int)(test_rand(rng) % SD_DIM); /* < SD_CORNERS: one weight is 0 */
  int left = 1 << COARSE_BITS;
  for (int u = 0; u < used; u++) {
    const int i = (int)(test_rand(rng) % SD_CORNERS);
    const int give = u == used - 1 ? left : (int)(test_rand(rng) % (unsigned)(left + 1));
    w[i] += give;
    left -= give;
  }
  for (int j = 0; j < SD_DIM; j++) {
    int64_t acc = 0;
    for (int i = 0; i <= SD_DIM; i++)
      acc += (int64_t)w[i] * v[i][j];
    p[j] = ldexp((double)acc, -COARSE_BITS);
  }
}

static void
test_hierarchy(uint64_t seed, const double focus_in[SD_DIM])
{
  uint64_t rng = seed;
  double focus[SD_DIM];
  for (int j = 0; j < SD_DIM; j++)
    focus[j] = focus_in[j];
  sd_nodes_t *t;
  CHECK(sd_nodes_new(0, NULL, &t) == SD_OK, "sd_nodes_new");
  CHECK(sd_nodes_add_roots(t) == SD_OK, "add_roots");
  tm_refine(t, &rng, focus, HIER_STEPS, SD_MAX_LEVEL, 0);
  /* drill the focus down to SD_MAX_LEVEL, where bisection must refuse */
  for (;;) {
    sd_simplex_t leaf;
    double lam[SD_CORNERS];
    CHECK(sd_nodes_locate(t, focus, &leaf, lam) != NULL, "locate focus");
    if (leaf.level == SD_MAX_LEVEL) {
      const size_t before = sd_nodes_count(t);
      CHECK(sd_nodes_bisect(t, &leaf) == SD_ERR_LIMIT, "bisect at SD_MAX_LEVEL accepted");
      CHECK(sd_nodes_count(t) == before && sd_nodes_is_leaf(t, &leaf), "refused bisect changed");
      break;
    }
    CHECK(sd_nodes_bisect(t, &leaf) == SD_OK, "bisect focus leaf");
  }
  tm_list_t leaves = {NULL, 0, 0};
  tm_leaves(t, &leaves);
  for (size_t s = 0; s < leaves.n; s += 97)
    check_exact_bary_on_vertices(&leaves.s[s]);

  /* two random linear functions, exact in float at every lattice vertex (|f| < 2^24) */
  linfun_t f;
  for (int ch = 0; ch < 2; ch++) {
    f.c[ch][0] = (double)((int64_t)(test_rand(&rng) % (1u << 21)) - (1 << 20));
    f.range[ch] = 0;
    for (int j = 0; j < SD_DIM; j++) {
      f.c[ch][1 + j] = (double)((int)(test_rand(&rng) % 201) - 100);
      f.range[ch] += dabs(f.c[ch][1 + j]) * SD_N;
    }
    if (f.range[ch] == 0) {
      f.c[ch][1] = 1;
      f.range[ch] = SD_N;
    }
  }
  sd_verts_t *vt;
  CHECK(sd_verts_new(2, 0, NULL, &vt) == SD_OK, "sd_verts_new");
  for (size_t s = 0; s < leaves.n; s++) {
    sd_coord_t v[SD_CORNERS][SD_DIM];
    sd_simplex_vertices(&leaves.s[s], v);
    for (int i = 0; i <= SD_DIM; i++) {
      float *val;
      int created;
      CHECK(sd_verts_insert(vt, sd_vertex_key(v[i]), &val, &created) == SD_OK, "verts_insert");
      if (!created)
        continue;
      double x[SD_DIM];
      for (int j = 0; j < SD_DIM; j++)
        x[j] = v[i][j];
      for (int ch = 0; ch < 2; ch++) {
        const double fv = linfun_eval(&f, ch, x);
        val[ch] = (float)fv;
        CHECK((double)val[ch] == fv, "vertex value %g not exact in float", fv);
      }
    }
  }

  loc_stats_t st;
  memset(&st, 0, sizeof st);
  for (int q = 0; q < QUERIES; q++) {
    double p[SD_DIM];
    const int coarse = q % 4 == 3;
    if (coarse) {
      closure_point(&rng, &leaves.s[test_rand(&rng) % leaves.n], p);
    } else if (q % 4 == 2) {
      /* full 53-bit mantissas at random binades toward the origin corner */
      for (int j = 0; j < SD_DIM; j++)
        p[j] = on_grid(ldexp(test_uniform(&rng) * SD_N, -(int)(test_rand(&rng) % 40)));
    } else {
      tm_random_point(&rng, focus, FRAC_BITS, p);
    }
    check_query(t, vt, &f, p, coarse, &st);
  }
  /* a missing vertex is reported, not read */
  {
    const sd_simplex_t *s = &leaves.s[0];
    sd_coord_t v[SD_CORNERS][SD_DIM];
    double lam[SD_CORNERS] = {1}, out[2];
    sd_simplex_vertices(s, v);
    CHECK(sd_verts_remove(vt, sd_vertex_key(v[SD_DIM])) == 1, "verts_remove");
    CHECK(sd_verts_interpolate(vt, s, lam, out) == SD_ERR_NOT_FOUND,
          "interpolate with a missing vertex did not fail");
  }
  CHECK(st.max_level == SD_MAX_LEVEL, "queries reached level %d only", st.max_level);
  CHECK(st.deep >= 100, "only %ld queries answered at depth >= 40 (or max - 2)", st.deep);
  CHECK(st.on_boundary >= QUERIES / 8, "only %ld points on leaf boundaries", st.on_boundary);
  printf("  hierarchy seed %llu: %zu nodes, %zu leaves, %zu vertices, %ld queries (%ld on leaf "
         "closures, %ld exact dyadic, %ld at depth >= %d, max level %d, %ld rounded); worst: "
         "lambda %.1e "
         "below 0, sum %.1e, vs direct %.1e, vs exact %.1e, reconstruction %.1e N, "
         "interpolation %.1e of range\n",
         (unsigned long long)seed, sd_nodes_count(t), leaves.n, sd_verts_count(vt), st.queries,
         st.on_boundary, st.coarse_exact, st.deep,
         SD_MAX_LEVEL - 2 < 40 ? SD_MAX_LEVEL - 2 : 40, st.max_level, st.inexact, st.max_neg,
         st.max_sum_err, st.max_direct_err, st.max_exact_err, st.max_recon_err,
         st.max_interp_err);
  tm_list_free(&leaves);
  sd_verts_destroy(vt);
  sd_nodes_destroy(t);
}

/* ---- leaf neighbours ------------------------------------------------------------------------ */
typedef struct {
  long facets, same, finer, coarser, boundary, broken, coarser_larger;
  int max_level;
} nb_stats_t;

/* 1 if facet i of a simplex with vertices v lies inside one facet of o (exactly: every
 * vertex has a zero barycentric on one common vertex of o and none negative). */
static int
facet_inside_facet(sd_coord_t v[SD_CORNERS][SD_DIM], int i, const sd_simplex_t *o)
{
  int common = (1 << SD_CORNERS) - 1;
  for (int u = 0; u <= SD_DIM; u++) {
    if (u == i)
      continue;
    double p[SD_DIM];
    xbary_t b;
    for (int j = 0; j < SD_DIM; j++)
      p[j] = v[u][j];
    exact_bary(o, p, &b);
    if (!xb_contains(&b))
      return 0;
    int zero = 0;
    for (int m = 0; m <= SD_DIM; m++)
      if (xn_sign(b.num[m]) == 0)
        zero |= 1 << m;
    common &= zero;
  }
  return common != 0;
}

/* Compare sd_nodes_leaf_neighbor on every facet of every leaf with brute-force matching of
 * the leaves' facet vertex sets. conforming: every facet must be matched or on the boundary,
 * and leaf_neighbor must find the match. Otherwise: a returned neighbour must be a true match,
 * 0 only on the boundary, and -1 only where no leaf within one level carries the facet. */
static void
check_leaf_neighbors(const sd_nodes_t *t, int conforming, nb_stats_t *st)
{
  tm_list_t leaves = {NULL, 0, 0};
  tm_leaves(t, &leaves);
  size_t nf;
  tm_facet_t *f = tm_sorted_facets(&leaves, &nf);
  /* partner[s * FACES + i]: index into f of the other leaf's copy of the facet, or -1 */
  long *partner = malloc(nf * sizeof *partner);
  CHECK(partner != NULL, "out of memory");
  for (size_t e = 0; e < nf; e++)
    partner[f[e].leaf * SD_FACES + (size_t)f[e].facet] = -1;
  for (size_t e = 0; e + 1 < nf; e++) {
    if (tm_cmp_facet(&f[e], &f[e + 1]) != 0)
      continue;
    CHECK(e + 2 >= nf || tm_cmp_facet(&f[e], &f[e + 2]) != 0, "facet shared by 3 leaves");
    partner[f[e].leaf * SD_FACES + (size_t)f[e].facet] = (long)e + 1;
    partner[f[e + 1].leaf * SD_FACES + (size_t)f[e + 1].facet] = (long)e;
  }
  for (size_t s = 0; s < leaves.n; s++) {
    const sd_simplex_t *S = &leaves.s[s];
    sd_coord_t v[SD_CORNERS][SD_DIM];
    sd_simplex_vertices(S, v);
    if (S->level > st->max_level)
      st->max_level = S->level;
    for (int i = 0; i <= SD_DIM; i++) {
      sd_simplex_t out;
      const int r = sd_nodes_leaf_neighbor(t, S, i, &out);
      const long pe = partner[s * SD_FACES + (size_t)i];
      const int bnd = tm_facet_on_boundary(v, i);
      st->facets++;
      if (pe >= 0) {
        const sd_simplex_t *o = &leaves.s[f[pe].leaf];
        const int dl = o->level - S->level;
        CHECK(!bnd, "a boundary facet is shared");
        /* a leaf holding the whole facet is always found, at any level distance */
        CHECK(r == 1, "leaf_neighbor returned %d across facet %d (level %d) shared with level %d",
              r, i, S->level, o->level);
        CHECK(sd_simplex_equal(&out, o), "leaf_neighbor across facet %d (level %d) is not the "
              "leaf sharing it (level %d vs %d)", i, S->level, out.level, o->level);
        if (r == 1) {
          CHECK(!conforming || (dl >= -1 && dl <= 1), "neighbour %d levels away", dl);
          if (dl == 0)
            st->same++;
          else if (dl > 0)
            st->finer++;
          else
            st->coarser++;
        } else {
          st->broken++;
        }
      } else if (bnd) {
        CHECK(r == 0, "boundary facet %d (level %d): leaf_neighbor returned %d", i, S->level, r);
        st->boundary++;
      } else {
        CHECK(!conforming, "interior facet %d of a level-%d leaf is not shared: not conforming",
              i, S->level);
        /* no leaf has exactly this facet (split across, or part of a larger coarser facet,
         * which facet_inside_facet tells): -1, never a leaf that only carries a part of it */
        CHECK(r == -1, "interior facet %d (level %d) held by no leaf: leaf_neighbor returned %d",
              i, S->level, r);
        {
          sd_simplex_t nb;
          int jn;
          if (sd_simplex_neighbor(S, i, &nb, &jn) && !sd_nodes_find(t, sd_simplex_key(&nb))) {
            sd_simplex_t par = nb;
            while (par.level > 0 && !sd_nodes_find(t, sd_simplex_key(&par)))
              sd_simplex_parent(&par, &par);
            if (sd_nodes_is_leaf(t, &par) && facet_inside_facet(v, i, &par))
              st->coarser_larger++;
          }
        }
        st->broken++;
      }
    }
  }
  free(partner);
  free(f);
  tm_list_free(&leaves);
}

/* Break a conforming mesh on purpose: for leaves with a same-level neighbour whose refinement
 * edge lies in the shared facet, or a finer neighbour (whose refinement edge always lies in
 * the facet, §7.3), bisect that neighbour plainly; leaf_neighbor must then return -1. */
static long
break_and_check(sd_nodes_t *t, uint64_t *rng, int want)
{
  tm_list_t leaves = {NULL, 0, 0};
  tm_leaves(t, &leaves);
  long broken = 0;
  for (int tries = 0; broken < want && tries < 100 * want; tries++) {
    const sd_simplex_t S = leaves.s[test_rand(rng) % leaves.n];
    const int i = (int)(test_rand(rng) % SD_FACES);
    sd_simplex_t nb, out;
    int j;
    if (!sd_nodes_is_leaf(t, &S) || !sd_simplex_neighbor(&S, i, &nb, &j))
      continue;
    if (sd_nodes_leaf_neighbor(t, &S, i, &out) != 1 || out.level < S.level ||
        out.level >= SD_MAX_LEVEL)
      continue;
    if (out.level == S.level && (j == 0 || j == sd_simplex_tag(&nb)))
      continue; /* bisecting nb would keep the facet whole */
    CHECK(sd_nodes_bisect(t, &out) == SD_OK, "bisect neighbour");
    const int r = sd_nodes_leaf_neighbor(t, &S, i, &out);
    CHECK(r == -1, "after splitting the facet, leaf_neighbor returned %d", r);
    broken++;
  }
  tm_list_free(&leaves);
  return broken;
}

static void
test_neighbors(uint64_t seed)
{
  uint64_t rng = seed;
  double focus[SD_DIM];
  for (int j = 0; j < SD_DIM; j++)
    focus[j] = floor(ldexp(test_uniform(&rng) * SD_N, 20)) * ldexp(1.0, -20);
  sd_nodes_t *t;
  CHECK(sd_nodes_new(0, NULL, &t) == SD_OK && sd_nodes_add_roots(t) == SD_OK, "new table");
  const long bis = tm_refine(t, &rng, focus, CONF_STEPS, CONF_LEVEL, 1);
  nb_stats_t conf, bad, plain;
  memset(&conf, 0, sizeof conf);
  memset(&bad, 0, sizeof bad);
  memset(&plain, 0, sizeof plain);
  check_leaf_neighbors(t, 1, &conf);
  const size_t conf_leaves = (sd_nodes_count(t) + SD_ROOTS) / 2;
  CHECK(conf.same > 0 && conf.finer > 0 && conf.coarser > 0 && conf.boundary > 0,
        "conforming mesh lacks a case: same %ld finer %ld coarser %ld boundary %ld", conf.same,
        conf.finer, conf.coarser, conf.boundary);
  const long made = break_and_check(t, &rng, 20);
  CHECK(made == 20, "could break only %ld facets", made);
  check_leaf_neighbors(t, 0, &bad);
  CHECK(bad.broken >= made, "broken mesh: %ld -1 answers for %ld splits", bad.broken, made);
  sd_nodes_destroy(t);

  /* plain random bisection: not conforming anywhere near the focus */
  CHECK(sd_nodes_new(0, NULL, &t) == SD_OK && sd_nodes_add_roots(t) == SD_OK, "new table");
  tm_refine(t, &rng, focus, 2000, SD_MAX_LEVEL, 0);
  check_leaf_neighbors(t, 0, &plain);
  CHECK(plain.broken > 0, "plain bisection gave no -1 answer");
  sd_nodes_destroy(t);
  printf("  conforming mesh seed %llu: %ld star bisections, %zu leaves, max level %d; %ld facets: "
         "%ld same level, %ld finer, %ld coarser, %ld boundary; after %ld deliberate splits: "
         "%ld facets, %ld answered -1; plain bisection: %ld facets, %ld answered -1, %ld a "
         "coarser leaf whose facet contains the split one\n",
         (unsigned long long)seed, bis, conf_leaves, conf.max_level, conf.facets, conf.same,
         conf.finer, conf.coarser, conf.boundary, made, bad.facets, bad.broken, plain.facets,
         plain.broken, plain.coarser_larger);
}

/* A hook that refuses the star after `left` more members. */
typedef struct refuse {
  long left, members;
} refuse_t;

static sd_status_t
refuse_hook(void *user, const sd_simplex_t *star, int n)
{
  refuse_t *r = (refuse_t *)user;
  if (r->left < n)
    return SD_ERR_CALLBACK;
  r->left -= n;
  return tm_star_hook(&r->members, star, n);
}

/* libsd's compatible bisection on the node table (sd_nodes_bisect_compatible) against the
 * test's own closure (tm_compat_bisect): the same random refinement builds the same hierarchy,
 * node for node; the result conforms (check_leaf_neighbors); a hook that fails stops the
 * closure between stars, leaving a conforming mesh; bad arguments are refused. */
static void
test_compatible(uint64_t seed)
{
  uint64_t rng = seed, rng2 = seed;
  double focus[SD_DIM];
  for (int j = 0; j < SD_DIM; j++)
    focus[j] = floor(ldexp(test_uniform(&rng) * SD_N, 20)) * ldexp(1.0, -20);
  rng2 = rng;
  sd_nodes_t *mine, *lib;
  CHECK(sd_nodes_new(0, NULL, &mine) == SD_OK && sd_nodes_add_roots(mine) == SD_OK, "new");
  CHECK(sd_nodes_new(0, NULL, &lib) == SD_OK && sd_nodes_add_roots(lib) == SD_OK, "new");
  const long b1 = tm_refine(mine, &rng, focus, CONF_STEPS, CONF_LEVEL, TM_CLOSURE);
  const long b2 = tm_refine(lib, &rng2, focus, CONF_STEPS, CONF_LEVEL, TM_LIBSD_CLOSURE);
  CHECK(b1 == b2, "the test's closure made %ld bisections, libsd's %ld", b1, b2);
  const size_t nodes = sd_nodes_count(lib);
  CHECK(sd_nodes_count(mine) == nodes, "%zu nodes against libsd's %zu", sd_nodes_count(mine),
        nodes);
  size_t cur = 0;
  const sd_node_t *n;
  while ((n = sd_nodes_next(mine, &cur)) != NULL) {
    const sd_node_t *m = sd_nodes_find(lib, n->key);
    CHECK(m != NULL, "libsd's closure lacks node %llx", (unsigned long long)n->key);
    CHECK((m->flags & SD_NODE_REFINED) == (n->flags & SD_NODE_REFINED), "refined flags differ");
  }
  nb_stats_t conf;
  memset(&conf, 0, sizeof conf);
  check_leaf_neighbors(lib, 1, &conf);

  /* a hook that fails part-way: whole stars only, still conforming, the status passed on */
  tm_list_t leaves = {NULL, 0, 0};
  tm_leaves(lib, &leaves);
  long refused = 0, partial = 0;
  for (size_t i = 0; i < leaves.n && refused < 40; i += 1 + leaves.n / 97) {
    const sd_simplex_t *s = &leaves.s[i];
    if (!sd_nodes_is_leaf(lib, s) || s->level >= SD_MAX_LEVEL)
      continue;
    const size_t before = sd_nodes_count(lib);
    refuse_t r = {(long)(test_rand(&rng) % 6), 0};
    sd_status_t st = sd_nodes_bisect_compatible(lib, s, refuse_hook, &r);
    CHECK(st == SD_OK || st == SD_ERR_CALLBACK, "status %s", sd_status_string(st));
    CHECK(sd_nodes_count(lib) == before + 2 * (size_t)r.members,
          "%ld members bisected but %zu nodes added", r.members, sd_nodes_count(lib) - before);
    if (st == SD_ERR_CALLBACK) {
      refused++;
      partial += r.members > 0;
      CHECK(sd_nodes_is_leaf(lib, s), "the refused star's member was bisected");
    }
  }
  CHECK(refused > 0 && partial > 0, "no refusal part-way through a closure (%ld, %ld)", refused,
        partial);
  memset(&conf, 0, sizeof conf);
  check_leaf_neighbors(lib, 1, &conf);
  tm_list_free(&leaves);

  /* bad arguments */
  sd_simplex_t root, bad;
  sd_simplex_root(0, &root);
  CHECK(sd_nodes_bisect_compatible(lib, &root, NULL, NULL) == SD_ERR_INVALID_ARGUMENT,
        "a refined root accepted");
  bad = root;
  bad.a[0] = bad.a[1]; /* not a signed permutation */
  CHECK(sd_nodes_bisect_compatible(lib, &bad, NULL, NULL) == SD_ERR_INVALID_ARGUMENT,
        "an invalid code accepted");
  CHECK(sd_nodes_bisect_compatible(NULL, &root, NULL, NULL) == SD_ERR_INVALID_ARGUMENT,
        "no table accepted");
  sd_simplex_t deep = root;
  while (deep.level < SD_MAX_LEVEL)
    sd_simplex_child(&deep, 0, &deep);
  CHECK(sd_nodes_bisect_compatible(lib, &deep, NULL, NULL) == SD_ERR_INVALID_ARGUMENT,
        "a level-%d code that is not stored accepted", deep.level);
  sd_nodes_destroy(mine);
  sd_nodes_destroy(lib);

  /* on a mesh that does not conform, the closure reports it (or succeeds where it can) */
  sd_nodes_t *plain;
  CHECK(sd_nodes_new(0, NULL, &plain) == SD_OK && sd_nodes_add_roots(plain) == SD_OK, "new");
  tm_refine(plain, &rng, focus, 400, SD_MAX_LEVEL, TM_PLAIN);
  tm_list_t pl = {NULL, 0, 0};
  tm_leaves(plain, &pl);
  long format = 0, limit = 0;
  for (size_t i = 0; i < pl.n; i++) {
    if (!sd_nodes_is_leaf(plain, &pl.s[i]))
      continue;
    sd_status_t st = sd_nodes_bisect_compatible(plain, &pl.s[i], NULL, NULL);
    CHECK(st == SD_OK || st == SD_ERR_FORMAT || st == SD_ERR_LIMIT, "status %s",
          sd_status_string(st));
    format += st == SD_ERR_FORMAT;
    limit += st == SD_ERR_LIMIT;
  }
  CHECK(format > 0, "no SD_ERR_FORMAT on a mesh made by plain bisection");
  CHECK(limit > 0, "no leaf at SD_MAX_LEVEL refused with SD_ERR_LIMIT");
  tm_list_free(&pl);
  sd_nodes_destroy(plain);
  printf("  sd_nodes_bisect_compatible seed %llu: %ld bisections, the same %zu nodes as the "
         "test's closure, conforming (%ld facets); %ld closures refused by the hook (%ld "
         "part-way), still conforming; plain mesh: %ld SD_ERR_FORMAT, %ld SD_ERR_LIMIT\n",
         (unsigned long long)seed, b2, nodes, conf.facets,
         refused, partial, format, limit);
}

int
main(void)
{
  uint64_t rng = 0x5d10ca7e;
  test_roots(&rng);
  printf("test_locate (d=%d):\n  roots: %ld tie and grid points, each in its root exactly\n",
         SD_DIM, tie_points);
  /* foci: a random point, the cube centre (a vertex of every root), a point on a face, and a
   * point next to the origin corner, where doubles carry 2^-70 digits and the descent rounds */
  double foci[4][SD_DIM];
  for (int j = 0; j < SD_DIM; j++) {
    foci[0][j] = on_grid(test_uniform(&rng) * SD_N);
    foci[1][j] = SD_N / 2;
    foci[2][j] = j == 0 ? 0.0 : foci[0][j];
    foci[3][j] = on_grid(test_uniform(&rng) * 0.01);
  }
  for (int h = 0; h < 4; h++)
    test_hierarchy(1000 + (uint64_t)h, foci[h]);
  test_neighbors(77);
  test_neighbors(78);
  test_compatible(79);
  printf("test_locate (d=%d): %ld checks: ok\n", SD_DIM, sd_test_checks);
  return 0;
}
