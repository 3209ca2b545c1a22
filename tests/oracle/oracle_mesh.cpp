// oracle_mesh.cpp: CGAL as the exact oracle for libsd's 4D hierarchies.
//
// For several random adaptive refinements (conforming ones made by the compatible closure of
// docs/algorithms.md §7.2, both the tests' own and libsd's sd_nodes_bisect_compatible, and plain
// random bisection down to SD_MAX_LEVEL):
//   - every node's orientation, by CGAL's exact orientation predicate (Epick_d: filtered,
//     exact on double input; all our coordinates are dyadic, so exactly representable), is
//     non-zero and follows the fixed rule: a root's is the sign of its axis permutation,
//     child 0 keeps its parent's, child 1 has (-1)^k times it (k the parent's tag: child 1 is
//     the parent with x_0 replaced by the midpoint, then the first k+1 vertices rotated);
//   - the same sign from a CGAL::Gmpq determinant, and the leaf volumes |det|/24 summed in
//     Gmpq equal N^4 exactly; every child has exactly half its parent's volume;
//   - thousands of random rational points (full 53-bit doubles, points near the refinement
//     focus, and dyadic points on leaf facets, edges and vertices): the leaf libsd locates
//     (sd_nodes_locate and sd_nodes_locate_fast) contains the point in its closure by CGAL,
//     and it is one of the leaves an exact search finds (a walk down the stored hierarchy
//     keeping every node whose closure holds the point); a point strictly inside a leaf has
//     no other containing leaf;
//   - conforming meshes are simplicial complexes: every interior facet is shared by exactly
//     two leaves lying on opposite sides of it (exact), every unshared facet is on the cube
//     boundary, and no mesh vertex lies on the closure of a leaf without being one of its
//     vertices. The plain meshes must show hanging vertices, so the check is seen to fire.
// gcc 12 at -O1 reports a false "may be used uninitialized" inside CGAL's filtered
// orientation (transforming_iterator.h); silence it for CGAL's headers only.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#include <CGAL/Epick_d.h>
#include <CGAL/Gmpq.h>
#pragma GCC diagnostic pop

#include <algorithm>
#include <array>
#include <cstdio>
#include <vector>

#include "sd/sd.h"
#include "sd/sd_nodes.h"
#include "sd/sd_verts.h"
#include "../libsd/test_util.h"
#include "../libsd/test_mesh.h"

#if SD_DIM != 4
#error "the oracle checks the 4D library"
#endif

typedef CGAL::Epick_d<CGAL::Dimension_tag<4>> K;
typedef K::Point_d Point;

static const K kernel;

static Point
to_point(const double x[4])
{
  std::array<double, 4> a = {{x[0], x[1], x[2], x[3]}};
  return Point(a.begin(), a.end());
}

static Point
to_point(const sd_coord_t x[4])
{
  std::array<double, 4> a = {{(double)x[0], (double)x[1], (double)x[2], (double)x[3]}};
  return Point(a.begin(), a.end());
}

typedef std::array<Point, 5> Simplex;

static Simplex
simplex_points(const sd_simplex_t &s)
{
  sd_coord_t v[SD_CORNERS][SD_DIM];
  sd_simplex_vertices(&s, v);
  Simplex r = {{to_point(v[0]), to_point(v[1]), to_point(v[2]), to_point(v[3]), to_point(v[4])}};
  return r;
}

static int
orientation(const Simplex &s)
{
  return (int)kernel.orientation_d_object()(s.begin(), s.end());
}

// Exact closed containment: 1 strictly inside, 0 on the boundary, -1 outside.
static int
side_of(const Simplex &s, int orient, const Point &q)
{
  int zero = 0;
  for (int i = 0; i < 5; i++) {
    Simplex t = s;
    t[i] = q;
    const int o = orientation(t) * orient;
    if (o < 0)
      return -1;
    zero |= o == 0;
  }
  return zero ? 0 : 1;
}

// Exact signed determinant of the edge vectors in Gmpq (Gaussian elimination).
static CGAL::Gmpq
det_gmpq(const sd_simplex_t &s)
{
  sd_coord_t v[SD_CORNERS][SD_DIM];
  sd_simplex_vertices(&s, v);
  CGAL::Gmpq m[4][4];
  for (int i = 0; i < 4; i++)
    for (int j = 0; j < 4; j++)
      m[i][j] = CGAL::Gmpq(v[i + 1][j] - v[0][j]);
  CGAL::Gmpq det(1);
  for (int c = 0; c < 4; c++) {
    int p = c;
    while (p < 4 && m[p][c] == 0)
      p++;
    if (p == 4)
      return CGAL::Gmpq(0);
    if (p != c) {
      for (int j = 0; j < 4; j++)
        std::swap(m[p][j], m[c][j]);
      det = -det;
    }
    det *= m[c][c];
    for (int r = c + 1; r < 4; r++) {
      const CGAL::Gmpq f = m[r][c] / m[c][c];
      for (int j = c; j < 4; j++)
        m[r][j] -= f * m[c][j];
    }
  }
  return det;
}

static int
perm_sign(const int8_t a[4])
{
  int inv = 0;
  for (int i = 0; i < 4; i++)
    for (int j = i + 1; j < 4; j++)
      inv += a[i] > a[j];
  return inv % 2 ? -1 : 1;
}

struct stats_t {
  long nodes = 0, leaves = 0, vertices = 0, points = 0, on_closure = 0, multi = 0;
  long facets_shared = 0, facets_boundary = 0, facets_unshared = 0, hanging = 0;
  long vertex_incidences = 0;
  int max_level = 0;
};

// Orientation rule, exact volumes and halving over every stored node.
static void
check_orientation_and_volume(const sd_nodes_t *t, stats_t &st)
{
  CGAL::Gmpq leaf_sum(0);
  size_t cur = 0;
  const sd_node_t *n;
  while ((n = sd_nodes_next(t, &cur)) != NULL) {
    sd_simplex_t s;
    CHECK(sd_simplex_from_key(n->key, &s), "bad key");
    const int o = orientation(simplex_points(s));
    const CGAL::Gmpq det = det_gmpq(s);
    CHECK(o != 0, "degenerate node at level %d", s.level);
    CHECK(CGAL::sign(det) == o, "Gmpq determinant sign %d, CGAL orientation %d",
          (int)CGAL::sign(det), o);
    if (s.level == 0)
      CHECK(o == perm_sign(s.a), "root orientation %d, permutation sign %d", o, perm_sign(s.a));
    st.nodes++;
    if (s.level > st.max_level)
      st.max_level = s.level;
    if (!(n->flags & SD_NODE_REFINED)) {
      leaf_sum += CGAL::abs(det) / CGAL::Gmpq(24);
      st.leaves++;
      continue;
    }
    const int k = sd_simplex_tag(&s);
    for (int c = 0; c < 2; c++) {
      sd_simplex_t ch;
      sd_simplex_child(&s, c, &ch);
      CHECK(sd_nodes_find(t, sd_simplex_key(&ch)) != NULL, "refined node lacks child %d", c);
      const int oc = orientation(simplex_points(ch));
      const int want = c == 0 || k % 2 == 0 ? o : -o;
      CHECK(oc == want, "child %d of a tag-%d node: orientation %d, rule says %d", c, k, oc,
            want);
      CHECK(det_gmpq(ch) * CGAL::Gmpq(2 * want * o) == det, "child %d is not half its parent",
            c);
    }
  }
  const CGAL::Gmpq cube = CGAL::Gmpq(SD_N) * SD_N * SD_N * SD_N;
  CHECK(leaf_sum == cube, "leaf volumes sum to %.17g, the cube is %.17g", CGAL::to_double(leaf_sum),
        CGAL::to_double(cube));
}

// All stored leaves whose closure contains q, by exact containment down the hierarchy.
static void
containing_leaves(const sd_nodes_t *t, const sd_simplex_t &s, const Point &q,
                  std::vector<std::pair<sd_simplex_t, int>> &out)
{
  const sd_node_t *n = sd_nodes_find(t, sd_simplex_key(&s));
  if (!n)
    return;
  const Simplex sp = simplex_points(s);
  const int side = side_of(sp, orientation(sp), q);
  if (side < 0)
    return;
  if (!(n->flags & SD_NODE_REFINED)) {
    out.push_back(std::make_pair(s, side));
    return;
  }
  for (int c = 0; c < 2; c++) {
    sd_simplex_t ch;
    sd_simplex_child(&s, c, &ch);
    containing_leaves(t, ch, q, out);
  }
}

static void
check_point(const sd_nodes_t *t, const double p[4], stats_t &st)
{
  sd_simplex_t l1, l2;
  double lam1[5], lam2[5];
  CHECK(sd_nodes_locate(t, p, &l1, lam1) != NULL, "no leaf");
  CHECK(sd_nodes_locate_fast(t, p, &l2, lam2) != NULL, "no leaf (fast)");
  CHECK(sd_simplex_equal(&l1, &l2), "locate and locate_fast differ");
  CHECK(sd_nodes_is_leaf(t, &l1), "located simplex is not a stored leaf");
  const Point q = to_point(p);
  const Simplex s = simplex_points(l1);
  const int side = side_of(s, orientation(s), q);
  CHECK(side >= 0, "CGAL: the point (%.17g %.17g %.17g %.17g) is outside the located leaf "
        "(level %d)", p[0], p[1], p[2], p[3], l1.level);
  std::vector<std::pair<sd_simplex_t, int>> all;
  for (int id = 0; id < SD_ROOTS; id++) {
    sd_simplex_t r;
    sd_simplex_root(id, &r);
    containing_leaves(t, r, q, all);
  }
  bool found = false;
  for (size_t i = 0; i < all.size(); i++) {
    found |= sd_simplex_equal(&all[i].first, &l1) != 0;
    if (all[i].second == 1)
      CHECK(all.size() == 1, "a point strictly inside a leaf lies in %zu leaves", all.size());
  }
  CHECK(found, "the located leaf is not among the %zu leaves containing the point", all.size());
  st.points++;
  st.on_closure += side == 0;
  st.multi += all.size() > 1;
}

// A dyadic point on the closure of s: 2^-8 weights on 1..4 of its vertices.
static void
closure_point(uint64_t *rng, const sd_simplex_t &s, double p[4])
{
  sd_coord_t v[SD_CORNERS][SD_DIM];
  sd_simplex_vertices(&s, v);
  int w[5] = {0, 0, 0, 0, 0};
  const int used = 1 + (int)(test_rand(rng) % 4);
  int left = 256;
  for (int u = 0; u < used; u++) {
    const int i = (int)(test_rand(rng) % 5);
    const int give = u == used - 1 ? left : (int)(test_rand(rng) % (unsigned)(left + 1));
    w[i] += give;
    left -= give;
  }
  for (int j = 0; j < 4; j++) {
    long acc = 0;
    for (int i = 0; i < 5; i++)
      acc += (long)w[i] * v[i][j];
    p[j] = (double)acc / 256.0;
  }
}

// Simplicial complex check: facets, and hanging vertices (exact, with a double prefilter
// that can only reject points far outside: its error is far below 1e-9).
static void
check_complex(const sd_nodes_t *t, const tm_list_t &leaves, bool conforming, stats_t &st)
{
  size_t nf;
  tm_facet_t *f = tm_sorted_facets(&leaves, &nf);
  for (size_t e = 0; e < nf;) {
    size_t g = e + 1;
    while (g < nf && tm_cmp_facet(&f[e], &f[g]) == 0)
      g++;
    CHECK(g - e <= 2, "a facet is shared by %zu leaves", g - e);
    sd_coord_t v[SD_CORNERS][SD_DIM];
    sd_simplex_vertices(&leaves.s[f[e].leaf], v);
    if (g - e == 2) {
      // the facet in a fixed (key) order plus each leaf's opposite vertex
      int sides[2];
      for (int m = 0; m < 2; m++) {
        sd_coord_t w[SD_CORNERS][SD_DIM];
        sd_simplex_vertices(&leaves.s[f[e + m].leaf], w);
        Simplex s;
        for (int u = 0; u < 4; u++) {
          sd_coord_t x[4];
          sd_vertex_from_key(f[e].vk[u], x);
          s[u] = to_point(x);
        }
        s[4] = to_point(w[f[e + m].facet]);
        sides[m] = orientation(s);
      }
      CHECK(sides[0] != 0 && sides[0] == -sides[1], "leaves sharing a facet lie on sides %d, %d",
            sides[0], sides[1]);
      st.facets_shared++;
    } else if (tm_facet_on_boundary(v, f[e].facet)) {
      st.facets_boundary++;
    } else {
      CHECK(!conforming, "an interior facet of a level-%d leaf is not shared",
            leaves.s[f[e].leaf].level);
      st.facets_unshared++;
    }
    e = g;
  }
  free(f);

  // mesh vertices, each searched for down the hierarchy: every leaf whose closure holds it
  // must have it as a vertex
  std::vector<sd_key_t> verts;
  for (size_t s = 0; s < leaves.n; s++) {
    sd_coord_t v[SD_CORNERS][SD_DIM];
    sd_simplex_vertices(&leaves.s[s], v);
    for (int i = 0; i < 5; i++)
      verts.push_back(sd_vertex_key(v[i]));
  }
  std::sort(verts.begin(), verts.end());
  verts.erase(std::unique(verts.begin(), verts.end()), verts.end());
  st.vertices = (long)verts.size();
  std::vector<sd_simplex_t> stack;
  for (size_t vi = 0; vi < verts.size(); vi++) {
    sd_coord_t x[4];
    sd_vertex_from_key(verts[vi], x);
    const double p[4] = {(double)x[0], (double)x[1], (double)x[2], (double)x[3]};
    const Point q = to_point(x);
    stack.clear();
    for (int id = 0; id < SD_ROOTS; id++) {
      sd_simplex_t r;
      sd_simplex_root(id, &r);
      stack.push_back(r);
    }
    while (!stack.empty()) {
      const sd_simplex_t s = stack.back();
      stack.pop_back();
      const sd_node_t *n = sd_nodes_find(t, sd_simplex_key(&s));
      if (!n)
        continue;
      double lam[5];
      sd_simplex_barycentric(&s, p, lam);
      if (*std::min_element(lam, lam + 5) < -1e-9)
        continue;
      const Simplex sp = simplex_points(s);
      if (side_of(sp, orientation(sp), q) < 0)
        continue;
      if (n->flags & SD_NODE_REFINED) {
        for (int c = 0; c < 2; c++) {
          sd_simplex_t ch;
          sd_simplex_child(&s, c, &ch);
          stack.push_back(ch);
        }
        continue;
      }
      sd_coord_t w[SD_CORNERS][SD_DIM];
      sd_simplex_vertices(&s, w);
      bool is_vertex = false;
      for (int i = 0; i < 5; i++)
        is_vertex |= sd_vertex_key(w[i]) == verts[vi];
      st.vertex_incidences++;
      if (!is_vertex) {
        CHECK(!conforming, "hanging vertex (%d %d %d %d) on a level-%d leaf", x[0], x[1], x[2],
              x[3], s.level);
        st.hanging++;
      }
    }
  }
  if (!conforming)
    CHECK(st.hanging > 0 && st.facets_unshared > 0, "plain bisection without hanging vertices");
}

static void
analyse(const char *name, uint64_t seed, sd_nodes_t *t, const double focus[4], bool conforming,
        int npoints)
{
  uint64_t rng = seed * 7919;
  tm_list_t leaves = {NULL, 0, 0};
  tm_leaves(t, &leaves);
  stats_t st;
  check_orientation_and_volume(t, st);
  for (int i = 0; i < npoints; i++) {
    double p[4];
    switch (i % 4) {
    case 0: // full 53-bit doubles
      for (int j = 0; j < 4; j++)
        p[j] = test_uniform(&rng) * SD_N;
      break;
    case 1: // near the focus, at every scale
      tm_random_point(&rng, focus, 52, p);
      break;
    case 2: { // a vertex of a random leaf
      sd_coord_t v[SD_CORNERS][SD_DIM];
      sd_simplex_vertices(&leaves.s[test_rand(&rng) % leaves.n], v);
      const int u = (int)(test_rand(&rng) % 5);
      for (int j = 0; j < 4; j++)
        p[j] = v[u][j];
      break;
    }
    default: // on a facet, edge or 2-face of a random leaf
      closure_point(&rng, leaves.s[test_rand(&rng) % leaves.n], p);
      break;
    }
    check_point(t, p, st);
  }
  check_complex(t, leaves, conforming, st);
  std::printf("  %s (seed %llu): %ld nodes, %ld leaves (max level %d), %ld vertices; "
              "orientation rule and exact volume ok; %ld points located (%ld on a leaf "
              "boundary, %ld in several leaves), all agree with CGAL; facets: %ld shared with "
              "opposite sides, %ld on the boundary, %ld unshared; %ld vertex-leaf incidences, "
              "%ld hanging\n",
              name, (unsigned long long)seed, st.nodes, st.leaves, st.max_level, st.vertices,
              st.points, st.on_closure, st.multi, st.facets_shared, st.facets_boundary,
              st.facets_unshared, st.vertex_incidences, st.hanging);
  std::fflush(stdout);
  tm_list_free(&leaves);
}

// how is TM_PLAIN, TM_CLOSURE (the tests' own closure) or TM_LIBSD_CLOSURE (libsd's public
// sd_nodes_bisect_compatible): the oracle checks that both closures give simplicial complexes.
static void
run_mesh(const char *name, uint64_t seed, const double focus[4], long steps, int max_level,
         int how, int npoints)
{
  uint64_t rng = seed;
  sd_nodes_t *t;
  CHECK(sd_nodes_new(0, NULL, &t) == SD_OK && sd_nodes_add_roots(t) == SD_OK, "new table");
  tm_refine(t, &rng, focus, steps, max_level, how);
  analyse(name, seed, t, focus, how != TM_PLAIN, npoints);
  sd_nodes_destroy(t);
}

// ---- the adaptive sd-tree itself (libsd's compatible mode) ---------------------------------

// A function with a step across a tilted hyperplane through the focus region: refinement
// concentrates along it.
static int
step_fn(void *user, const double x[SD_DIM], float *out)
{
  (void)user;
  out[0] = x[0] + 0.4 * x[1] - 0.3 * x[3] > 0.05 ? 1.0f : 0.0f;
  out[1] = (float)(0.5 + 0.25 * x[2]);
  return 0;
}

// Build an sd_tree in the given mode from random queries, then run the oracle on its nodes
// (copied into a plain node table, the structure the checks walk).
static void
run_tree(const char *name, uint64_t seed, sd_refine_mode_t mode, int queries, bool conforming)
{
  sd_tree_params_t p;
  sd_tree_params_init(&p);
  p.channels = 2;
  p.sample = step_fn;
  p.mode = mode;
  p.threshold = 0.1;
  p.max_depth = 11;
  sd_tree_t *tree;
  CHECK(sd_tree_new(&p, &tree, NULL, 0) == SD_OK, "sd_tree_new");
  uint64_t rng = seed;
  for (int q = 0; q < queries; q++) {
    double x[SD_DIM];
    for (int j = 0; j < SD_DIM; j++)
      x[j] = 2.0 * test_uniform(&rng) - 1.0;
    CHECK(sd_tree_query(tree, x, SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, NULL) == SD_OK, "query");
    if (conforming && q == queries / 2) {
      char err[256];
      CHECK(sd_tree_check(tree, err, sizeof err) == SD_OK, "half-way: %s", err);
    }
  }
  sd_nodes_t *t;
  CHECK(sd_nodes_new(0, NULL, &t) == SD_OK, "new table");
  size_t cur = 0;
  const sd_node_t *n;
  while ((n = sd_tree_next_node(tree, &cur)) != NULL) {
    sd_node_t *m;
    CHECK(sd_nodes_insert(t, n->key, &m, NULL) == SD_OK, "copy");
    m->flags = n->flags;
  }
  const double focus[4] = {SD_N / 2 + 800.0, SD_N / 2, SD_N / 2, SD_N / 2 + 300.0};
  analyse(name, seed, t, focus, conforming, 3000);
  sd_nodes_destroy(t);
  sd_tree_destroy(tree);
}

int
main()
{
  std::printf("oracle_mesh (CGAL %s, Epick_d<4> exact predicates, Gmpq volumes):\n",
              CGAL_VERSION_STR);
  const double random_focus[4] = {12345.5, 20000.25, 3000.125, 31000.0};
  const double centre[4] = {SD_N / 2, SD_N / 2, SD_N / 2, SD_N / 2};
  const double face[4] = {0.0, 9000.5, 17000.75, 24000.0};
  const double corner[4] = {1.0 / 1024, 0.5, 3.0, 2.0};
  run_mesh("conforming (the tests' closure), random focus", 21, random_focus, 250, 18, TM_CLOSURE,
           6000);
  run_mesh("conforming (sd_nodes_bisect_compatible), random focus", 26, random_focus, 250, 18,
           TM_LIBSD_CLOSURE, 6000);
  run_mesh("conforming (sd_nodes_bisect_compatible), focus on a face", 22, face, 250, 18,
           TM_LIBSD_CLOSURE, 6000);
  run_mesh("conforming (the tests' closure), cube centre", 23, centre, 200, 20, TM_CLOSURE, 6000);
  run_mesh("plain bisection, random focus", 24, random_focus, 6000, SD_MAX_LEVEL, TM_PLAIN, 6000);
  run_mesh("plain bisection, origin corner", 25, corner, 6000, SD_MAX_LEVEL, TM_PLAIN, 6000);
  run_tree("sd_tree compatible mode, step function", 31, SD_REFINE_COMPATIBLE, 300, true);
  run_tree("sd_tree mode none, step function", 32, SD_REFINE_NONE, 300, false);
  std::printf("oracle_mesh: %ld checks: ok\n", sd_test_checks);
  return 0;
}
