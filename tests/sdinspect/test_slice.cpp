/* test_slice.cpp: sdinspect's sections are exact (no VTK; also run under ASan).
 *
 *   test_slice TREE.dump...
 *
 * The hull helpers against shapes of known measure (cube, octahedron, prism, coplanar sets);
 * then, for every dump given and many flats (every axis and axis pair, generic positions,
 * dyadic positions on lattice planes where facets lie in the flat, and both ends of the box):
 *   - the cells' measures sum to the section of the domain box, to 1e-9 relative;
 *   - every cell corner, lifted back to 4D, lies in its own leaf and on the flat, every cell is
 *     positively oriented, so cells of different leaves cannot overlap: an exact tiling;
 *   - every cell carries its leaf's fields (level, e(S), flags, queries, aux, cracked) and the
 *     interpolated colour at a point of the leaf;
 *   - a bad spec is refused with a message.
 */
#include "slice.h"

#include <sd/sd_nodes.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>

static int failures = 0;
#define CHECK(cond, ...)                                                                        \
  do {                                                                                          \
    if (!(cond)) {                                                                              \
      std::fprintf(stderr, "%s:%d: check failed: %s: ", __FILE__, __LINE__, #cond);            \
      std::fprintf(stderr, __VA_ARGS__);                                                        \
      std::fprintf(stderr, "\n");                                                               \
      if (++failures > 20)                                                                      \
        std::exit(1);                                                                           \
    }                                                                                           \
  } while (0)

using sdi::point3;

static void test_hulls()
{
  std::vector<point3> cube, tets;
  for (int i = 0; i < 8; i++)
    cube.push_back({(double)(i & 1), (double)(i >> 1 & 1), (double)(i >> 2 & 1)});
  double v = sdi::hull3_tetrahedra(cube, tets);
  CHECK(std::fabs(v - 1.0) < 1e-12, "cube volume %.17g", v);
  double sum = 0.0;
  for (size_t k = 0; k < tets.size(); k += 4) {
    double tv = sdi::tet_volume(tets[k], tets[k + 1], tets[k + 2], tets[k + 3]);
    CHECK(tv > 0.0, "tet %zu not positively oriented (%g)", k / 4, tv);
    sum += tv;
  }
  CHECK(std::fabs(sum - 1.0) < 1e-12, "cube tets sum %.17g", sum);
  /* the cube with its centre and a face centre added (not corners of the hull) */
  cube.push_back({0.5, 0.5, 0.5});
  cube.push_back({0.5, 0.5, 0.0});
  tets.clear();
  v = sdi::hull3_tetrahedra(cube, tets);
  CHECK(std::fabs(v - 1.0) < 1e-12, "cube with inner points: %.17g", v);
  std::vector<point3> octa = {{1, 0, 0}, {-1, 0, 0}, {0, 1, 0}, {0, -1, 0}, {0, 0, 1}, {0, 0, -1}};
  tets.clear();
  v = sdi::hull3_tetrahedra(octa, tets);
  CHECK(std::fabs(v - 4.0 / 3.0) < 1e-12, "octahedron %.17g", v);
  /* a sheared triangular prism: base area 0.5 * 3 * 2, height 5 */
  std::vector<point3> prism = {{0, 0, 0}, {3, 0, 0}, {0, 2, 0}, {1, 1, 5}, {4, 1, 5}, {1, 3, 5}};
  tets.clear();
  v = sdi::hull3_tetrahedra(prism, tets);
  CHECK(std::fabs(v - 15.0) < 1e-11, "prism %.17g", v);
  std::vector<point3> flat = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {1, 1, 0}, {0.5, 0.2, 0}};
  tets.clear();
  CHECK(sdi::hull3_tetrahedra(flat, tets) == 0.0 && tets.empty(), "coplanar points have volume");
  std::vector<point3> poly;
  double a = sdi::hull2({{0, 0, 0}, {2, 0, 0}, {2, 3, 0}, {0, 3, 0}, {1, 1, 0}, {1, 0, 0}}, poly);
  CHECK(std::fabs(a - 6.0) < 1e-12 && poly.size() == 4, "rectangle area %g, %zu corners", a,
        poly.size());
  CHECK(sdi::hull2({{0, 0, 0}, {1, 1, 0}, {2, 2, 0}}, poly) == 0.0, "collinear points have area");
}

/* One flat of one tree: the tiling and the fields. */
static void check_flat(const sd_tree_t *t, const sdi::slice_spec &spec, const char *name)
{
  sdi::slice s;
  std::string err;
  bool ok = sdi::slice_tree(t, spec, s, err);
  CHECK(ok, "%s: %s", name, err.c_str());
  if (!ok)
    return;
  const sd_tree_params_t *p = sd_tree_params(t);
  const int channels = p->channels;
  double sum = 0.0;
  for (const sdi::leaf_section &c : s.cells) {
    sum += c.measure;
    CHECK(c.measure > 0.0, "%s: a cell of measure %g", name, c.measure);
    const sd_node_t *nd = sd_nodes_find(sd_tree_nodes(t), c.key);
    CHECK(nd != nullptr && !(nd->flags & SD_NODE_REFINED), "%s: cell of no leaf", name);
    if (!nd)
      continue;
    sd_simplex_t sx;
    sd_simplex_from_key(c.key, &sx);
    CHECK(c.level == sx.level && c.flags == nd->flags && c.queries == nd->queries &&
              (c.error == nd->error) &&
              ((std::isnan(c.aux) && std::isnan(sd_tree_node_aux(t, c.key))) ||
               c.aux == sd_tree_node_aux(t, c.key)),
          "%s: the fields of leaf %llx differ", name, (unsigned long long)c.key);
    int hang = (nd->flags & SD_NODE_FINAL) && sd_tree_has_hanging_vertex(t, &sx);
    CHECK(c.cracked == hang, "%s: cracked %d, hanging test %d", name, c.cracked, hang);
    /* every corner inside the leaf and on the flat */
    sd_coord_t v[SD_CORNERS][SD_DIM];
    sd_simplex_vertices(&sx, v);
    double cmin = HUGE_VAL, cmax = -HUGE_VAL;
    for (int i = 0; i < SD_CORNERS; i++) {
      const float *val = sd_tree_vertex(t, v[i]);
      CHECK(val != nullptr, "%s: a leaf vertex is missing", name);
      if (!val)
        continue;
      double col = 0.0;
      int ncol = channels >= 2 ? channels / 2 : channels;
      for (int k = 0; k < ncol; k++)
        col += val[k] / ncol;
      cmin = std::min(cmin, col), cmax = std::max(cmax, col);
    }
    /* the interpolant is a convex combination of the vertex values */
    CHECK(c.color >= cmin - 1e-6 && c.color <= cmax + 1e-6, "%s: colour %g outside [%g, %g]", name,
          c.color, cmin, cmax);
    for (size_t k = 0; k < c.pts.size(); k++) {
      double x[SD_DIM], lat[SD_DIM], lambda[SD_CORNERS];
      for (int i = 0; i < spec.naxes; i++)
        x[spec.axis[i]] = spec.at[i];
      for (int j = 0; j < s.dim; j++)
        x[s.free_axis[j]] = c.pts[k][j];
      sd_tree_from_domain(t, x, lat);
      sd_simplex_barycentric(&sx, lat, lambda);
      double lmin = 1.0;
      for (int i = 0; i < SD_CORNERS; i++)
        lmin = std::min(lmin, lambda[i]);
      CHECK(lmin > -1e-9, "%s: a corner of leaf %llx lies outside it (lambda %g)", name,
            (unsigned long long)c.key, lmin);
    }
    if (s.dim == 3)
      for (size_t k = 0; k + 3 < c.pts.size(); k += 4)
        CHECK(sdi::tet_volume(c.pts[k], c.pts[k + 1], c.pts[k + 2], c.pts[k + 3]) > 0.0,
              "%s: a tetrahedron is not positively oriented", name);
  }
  double rel = std::fabs(sum - s.box_measure) / s.box_measure;
  CHECK(rel <= 1e-9, "%s: measure %.17g, box section %.17g (relative %.3g)", name, sum,
        s.box_measure, rel);
}

static void test_tree(const char *path)
{
  std::string err;
  sd_tree_t *t = sdi::load_dump(path, err);
  if (!t) {
    CHECK(false, "%s", err.c_str());
    return;
  }
  const sd_tree_params_t *p = sd_tree_params(t);
  /* fractions of the range: generic, dyadic (lattice planes), and both ends */
  const double fr[] = {0.0, 0.125, 0.3141592653589793, 0.5, 0.6180339887, 0.75, 1.0};
  int flats = 0;
  for (int a = 0; a < SD_DIM; a++)
    for (double f : fr) {
      sdi::slice_spec sp;
      sp.naxes = 1;
      sp.axis[0] = a;
      sp.at[0] = p->domain_lo[a] + f * (p->domain_hi[a] - p->domain_lo[a]);
      char name[600];
      std::snprintf(name, sizeof name, "%s x%d=%g", path, a, sp.at[0]);
      check_flat(t, sp, name);
      flats++;
      for (int b = 0; b < SD_DIM; b++) {
        if (b == a)
          continue;
        for (double g : {0.0, 0.375, 0.5, 0.7071067811865476, 1.0}) {
          sp.naxes = 2;
          sp.axis[1] = b;
          sp.at[1] = p->domain_lo[b] + g * (p->domain_hi[b] - p->domain_lo[b]);
          std::snprintf(name, sizeof name, "%s x%d=%g x%d=%g", path, a, sp.at[0], b, sp.at[1]);
          check_flat(t, sp, name);
          flats++;
        }
        sp.naxes = 1;
      }
    }
  /* bad specs */
  sdi::slice s;
  std::string msg;
  sdi::slice_spec bad;
  bad.axis[0] = 4;
  CHECK(!sdi::slice_tree(t, bad, s, msg) && !msg.empty(), "axis 4 accepted");
  bad.axis[0] = 0;
  bad.at[0] = p->domain_hi[0] + 1.0;
  CHECK(!sdi::slice_tree(t, bad, s, msg) && msg.find("outside") != std::string::npos,
        "a value outside the domain accepted (%s)", msg.c_str());
  bad.at[0] = NAN;
  CHECK(!sdi::slice_tree(t, bad, s, msg), "NaN accepted");
  bad.naxes = 2;
  bad.axis[0] = bad.axis[1] = 1;
  bad.at[0] = bad.at[1] = p->domain_lo[1];
  CHECK(!sdi::slice_tree(t, bad, s, msg), "a repeated axis accepted");
  std::printf("%s: %d flats checked\n", path, flats);
  sd_tree_destroy(t);
}

int main(int argc, char **argv)
{
  test_hulls();
  if (argc < 2) {
    std::fprintf(stderr, "usage: test_slice TREE.dump...\n");
    return 2;
  }
  for (int i = 1; i < argc; i++)
    test_tree(argv[i]);
  if (failures) {
    std::fprintf(stderr, "%d checks failed\n", failures);
    return 1;
  }
  std::printf("all checks passed\n");
  return 0;
}
