/* slice.cpp: exact sections of the leaves (see slice.h). Pure geometry on libsd's codes. */
#include "slice.h"

#include <sd/sd_verts.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <set>

namespace sdi {

namespace {

point3 sub(const point3 &a, const point3 &b) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }
double dot(const point3 &a, const point3 &b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
point3 cross(const point3 &a, const point3 &b)
{
  return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
}
double norm(const point3 &a) { return std::sqrt(dot(a, a)); }

/* The largest coordinate range of a point set: the length scale of its tolerances. */
double extent(const std::vector<point3> &p)
{
  double e = 0.0;
  for (int k = 0; k < 3; k++) {
    double lo = HUGE_VAL, hi = -HUGE_VAL;
    for (const point3 &q : p)
      lo = std::min(lo, q[k]), hi = std::max(hi, q[k]);
    e = std::max(e, hi - lo);
  }
  return e;
}

/* Append q unless a point within tol (max norm) is already there: vertices on the flat are
 * found once per vertex but an edge through them would add them again. */
void add_unique(std::vector<point3> &p, const point3 &q, double tol)
{
  for (const point3 &r : p)
    if (std::fabs(r[0] - q[0]) <= tol && std::fabs(r[1] - q[1]) <= tol &&
        std::fabs(r[2] - q[2]) <= tol)
      return;
  p.push_back(q);
}

/* A cell is taken from the side above the flat, except at the box's top where nothing is above:
 * of two leaves sharing a facet in the flat exactly one contributes. */
bool takes(double fmin, double fmax, bool top)
{
  return top ? (fmin < 0.0 && fmax >= 0.0) : (fmax > 0.0 && fmin <= 0.0);
}

/* Corners of the section by coordinate k == c of the segments (a[i], b[i]) of dim-n points,
 * written as n-vectors (the caller drops coordinate k). */
template <int N>
void cut_edges(const std::vector<std::array<double, N>> &v,
               const std::vector<std::pair<int, int>> &edges, int k, double c,
               std::vector<std::array<double, N>> &out)
{
  for (const std::array<double, N> &q : v)
    if (q[k] == c)
      out.push_back(q);
  for (auto e : edges) {
    double fi = v[e.first][k] - c, fj = v[e.second][k] - c;
    if (!((fi < 0.0 && fj > 0.0) || (fi > 0.0 && fj < 0.0)))
      continue;
    double s = fi / (fi - fj);
    std::array<double, N> q;
    for (int j = 0; j < N; j++)
      q[j] = v[e.first][j] + s * (v[e.second][j] - v[e.first][j]);
    q[k] = c; /* exactly on the flat */
    out.push_back(q);
  }
}

}  // namespace

double tet_volume(const point3 &a, const point3 &b, const point3 &c, const point3 &d)
{
  return dot(sub(b, a), cross(sub(c, a), sub(d, a))) / 6.0;
}

double hull3_tetrahedra(const std::vector<point3> &p, std::vector<point3> &tets)
{
  const size_t n = p.size();
  if (n < 4 || n > 60)
    return 0.0;
  const double ext = extent(p);
  if (!(ext > 0.0))
    return 0.0;
  const double tol = 1e-9 * ext;
  /* Hull faces by brute force (n <= 6 in practice): the plane through three points is a face
   * plane when no point lies strictly on both sides; its face is every point on it. */
  std::vector<unsigned long long> faces;
  std::vector<point3> normals;
  bool spans = false;
  for (size_t i = 0; i < n; i++)
    for (size_t j = i + 1; j < n; j++)
      for (size_t k = j + 1; k < n; k++) {
        point3 nv = cross(sub(p[j], p[i]), sub(p[k], p[i]));
        double len = norm(nv);
        if (len <= 1e-12 * ext * ext)
          continue; /* collinear */
        nv = {nv[0] / len, nv[1] / len, nv[2] / len};
        bool pos = false, neg = false;
        unsigned long long mask = 0;
        for (size_t m = 0; m < n; m++) {
          double s = dot(nv, sub(p[m], p[i]));
          if (s > tol)
            pos = true;
          else if (s < -tol)
            neg = true;
          else
            mask |= 1ull << m;
        }
        if (pos || neg)
          spans = true;
        if (pos && neg)
          continue;
        if (std::find(faces.begin(), faces.end(), mask) == faces.end()) {
          faces.push_back(mask);
          normals.push_back(nv);
        }
      }
  if (!spans)
    return 0.0; /* all points in one plane */
  /* Fan from corner 0 over the faces that do not contain it. */
  double vol = 0.0;
  for (size_t f = 0; f < faces.size(); f++) {
    if (faces[f] & 1ull)
      continue;
    std::vector<size_t> q;
    point3 c = {0, 0, 0};
    for (size_t m = 0; m < n; m++)
      if (faces[f] >> m & 1ull) {
        q.push_back(m);
        for (int k = 0; k < 3; k++)
          c[k] += p[m][k];
      }
    for (int k = 0; k < 3; k++)
      c[k] /= (double)q.size();
    point3 u = sub(p[q[0]], c);
    double ul = norm(u);
    u = {u[0] / ul, u[1] / ul, u[2] / ul};
    point3 w = cross(normals[f], u);
    std::vector<std::pair<double, size_t>> ang;
    for (size_t m : q) {
      point3 d = sub(p[m], c);
      ang.push_back({std::atan2(dot(w, d), dot(u, d)), m});
    }
    std::sort(ang.begin(), ang.end());
    for (size_t k = 1; k + 1 < ang.size(); k++) {
      point3 a = p[0], b = p[ang[0].second], cc = p[ang[k].second], d = p[ang[k + 1].second];
      double v = tet_volume(a, b, cc, d);
      if (v < 0.0) {
        std::swap(cc, d);
        v = -v;
      }
      if (v <= 1e-15 * ext * ext * ext)
        continue; /* a sliver from collinear face points: no volume */
      tets.push_back(a), tets.push_back(b), tets.push_back(cc), tets.push_back(d);
      vol += v;
    }
  }
  return vol;
}

double hull2(const std::vector<point3> &p, std::vector<point3> &hull)
{
  hull.clear();
  const size_t n = p.size();
  if (n < 3 || n > 200)
    return 0.0;
  const double ext = extent(p);
  if (!(ext > 0.0))
    return 0.0;
  const double tol = 1e-9 * ext;
  /* Brute force (n is small): (i, j) is a hull edge when no point lies to its right and every
   * point on its line lies within the segment. A sort-based hull (monotone chain) orders points
   * that differ by rounding in x wrongly along a vertical edge and drops a corner. */
  std::vector<size_t> corner;
  for (size_t i = 0; i < n; i++)
    for (size_t j = 0; j < n; j++) {
      if (i == j)
        continue;
      double dx = p[j][0] - p[i][0], dy = p[j][1] - p[i][1], len = std::hypot(dx, dy);
      if (len <= tol)
        continue;
      bool edge = true;
      for (size_t k = 0; k < n && edge; k++) {
        if (k == i || k == j)
          continue;
        double ex = p[k][0] - p[i][0], ey = p[k][1] - p[i][1];
        double d = (dx * ey - dy * ex) / len; /* > 0: left of i -> j */
        double t = (dx * ex + dy * ey) / (len * len);
        if (d < -tol || (d <= tol && (t < 0.0 || t > 1.0)))
          edge = false;
      }
      if (edge) {
        if (std::find(corner.begin(), corner.end(), i) == corner.end())
          corner.push_back(i);
        if (std::find(corner.begin(), corner.end(), j) == corner.end())
          corner.push_back(j);
      }
    }
  if (corner.size() < 3)
    return 0.0;
  /* The corners are in convex position: order them by angle around their mean. */
  double cx = 0.0, cy = 0.0;
  for (size_t i : corner)
    cx += p[i][0] / (double)corner.size(), cy += p[i][1] / (double)corner.size();
  std::vector<std::pair<double, size_t>> ang;
  for (size_t i : corner)
    ang.push_back({std::atan2(p[i][1] - cy, p[i][0] - cx), i});
  std::sort(ang.begin(), ang.end());
  double a = 0.0;
  for (size_t k = 0; k < ang.size(); k++) {
    const point3 &u = p[ang[k].second], &v = p[ang[(k + 1) % ang.size()].second];
    a += (u[0] - cx) * (v[1] - cy) - (u[1] - cy) * (v[0] - cx);
  }
  a *= 0.5;
  if (a <= tol * ext)
    return 0.0;
  for (auto &e : ang)
    hull.push_back(p[e.second]);
  return a;
}

static int sample_none(void *, const double *, float *) { return -1; }

sd_tree_t *load_dump(const std::string &path, std::string &err)
{
  sd_tree_params_t p;
  sd_tree_params_init(&p);
  p.channels = 1; /* replaced by the file's */
  p.sample = sample_none;
  sd_tree_t *t = nullptr;
  char msg[1024];
  if (sd_tree_load(path.c_str(), &p, &t, msg, sizeof msg) != SD_OK) {
    err = msg;
    return nullptr;
  }
  return t;
}

bool slice_tree(const sd_tree_t *t, const slice_spec &spec, slice &out, std::string &err)
{
  const sd_tree_params_t *prm = sd_tree_params(t);
  out = slice();
  if (spec.naxes != 1 && spec.naxes != 2) {
    err = "a slice fixes 1 or 2 coordinates";
    return false;
  }
  for (int i = 0; i < spec.naxes; i++) {
    int a = spec.axis[i];
    if (a < 0 || a >= SD_DIM) {
      err = "axis " + std::to_string(a) + " is not one of 0.." + std::to_string(SD_DIM - 1);
      return false;
    }
    if (!(spec.at[i] >= prm->domain_lo[a] && spec.at[i] <= prm->domain_hi[a])) {
      char buf[200];
      std::snprintf(buf, sizeof buf, "x%d = %.17g is outside the domain [%.17g, %.17g]", a,
                    spec.at[i], prm->domain_lo[a], prm->domain_hi[a]);
      err = buf;
      return false;
    }
  }
  if (spec.naxes == 2 && spec.axis[0] == spec.axis[1]) {
    err = "the two fixed axes must differ";
    return false;
  }
  out.dim = SD_DIM - spec.naxes;
  int nf = 0;
  for (int a = 0; a < SD_DIM; a++)
    if (a != spec.axis[0] && (spec.naxes < 2 || a != spec.axis[1]))
      out.free_axis[nf++] = a;
  out.box_measure = 1.0;
  for (int j = 0; j < nf; j++)
    out.box_measure *= prm->domain_hi[out.free_axis[j]] - prm->domain_lo[out.free_axis[j]];

  /* The fixed values on the lattice (the tree's affine map, clamped into [0, SD_N]). */
  double fixed_lat[2];
  for (int i = 0; i < spec.naxes; i++) {
    double x[SD_DIM], p[SD_DIM];
    for (int j = 0; j < SD_DIM; j++)
      x[j] = prm->domain_lo[j];
    x[spec.axis[i]] = spec.at[i];
    sd_tree_from_domain(t, x, p);
    fixed_lat[i] = p[spec.axis[i]];
  }
  const int a0 = spec.axis[0];
  const bool top0 = fixed_lat[0] >= (double)SD_N;

  /* Lift a free-axis lattice point to 4D lattice and map it to the output's domain coordinates. */
  auto lift = [&](const double *freep, double p4[SD_DIM]) {
    for (int i = 0; i < spec.naxes; i++)
      p4[spec.axis[i]] = fixed_lat[i];
    for (int j = 0; j < nf; j++)
      p4[out.free_axis[j]] = freep[j];
  };
  auto to_out = [&](const double *freep) {
    double p4[SD_DIM], x[SD_DIM];
    lift(freep, p4);
    sd_tree_to_domain(t, p4, x);
    point3 o = {0, 0, 0};
    for (int j = 0; j < nf; j++)
      o[j] = x[out.free_axis[j]];
    return o;
  };

  static const std::vector<std::pair<int, int>> edges5 = [] {
    std::vector<std::pair<int, int>> e;
    for (int i = 0; i < SD_CORNERS; i++)
      for (int j = i + 1; j < SD_CORNERS; j++)
        e.push_back({i, j});
    return e;
  }();
  static const std::vector<std::pair<int, int>> edges4 = {{0, 1}, {0, 2}, {0, 3},
                                                          {1, 2}, {1, 3}, {2, 3}};
  const int channels = prm->channels;
  std::set<sd_key_t> glyph_keys;
  for_each_leaf(t, [&](const sd_node_t *nd, const sd_simplex_t &s) {
    sd_coord_t v[SD_CORNERS][SD_DIM];
    sd_simplex_vertices(&s, v);
    double fmin = HUGE_VAL, fmax = -HUGE_VAL;
    for (int i = 0; i < SD_CORNERS; i++) {
      double f = v[i][a0] - fixed_lat[0];
      fmin = std::min(fmin, f), fmax = std::max(fmax, f);
    }
    if (!takes(fmin, fmax, top0))
      return;
    /* Section by the first fixed axis: points in 4D lattice coordinates. */
    std::vector<std::array<double, SD_DIM>> v4(SD_CORNERS), cut4;
    for (int i = 0; i < SD_CORNERS; i++)
      for (int j = 0; j < SD_DIM; j++)
        v4[i][j] = v[i][j];
    cut_edges<SD_DIM>(v4, edges5, a0, fixed_lat[0], cut4);
    double leaf_ext = 0.0;
    for (int j = 0; j < SD_DIM; j++) {
      double lo = HUGE_VAL, hi = -HUGE_VAL;
      for (int i = 0; i < SD_CORNERS; i++)
        lo = std::min(lo, (double)v[i][j]), hi = std::max(hi, (double)v[i][j]);
      leaf_ext = std::max(leaf_ext, hi - lo);
    }
    const double tol = 1e-9 * leaf_ext;
    std::vector<point3> p3;
    std::vector<std::array<double, SD_DIM>> p4u;
    for (const auto &q : cut4) {
      /* the first cut's free axes: every axis but a0, in order */
      point3 r = {0, 0, 0};
      int jj = 0;
      for (int j = 0; j < SD_DIM; j++)
        if (j != a0)
          r[jj++] = q[j];
      size_t before = p3.size();
      add_unique(p3, r, tol);
      if (p3.size() > before)
        p4u.push_back(q);
    }
    std::vector<point3> tets;
    if (hull3_tetrahedra(p3, tets) <= 0.0)
      return;
    leaf_section ls;
    double centroid[SD_DIM] = {0, 0, 0, 0};
    if (spec.naxes == 1) {
      for (const point3 &q : tets)
        ls.pts.push_back(to_out(q.data()));
      for (size_t k = 0; k < ls.pts.size(); k += 4)
        ls.measure += tet_volume(ls.pts[k], ls.pts[k + 1], ls.pts[k + 2], ls.pts[k + 3]);
      for (const auto &q : p4u)
        for (int j = 0; j < SD_DIM; j++)
          centroid[j] += q[j] / (double)p4u.size();
    } else {
      /* Cut the 3D section's tetrahedra by the second axis (its index among the first cut's
       * free axes), gather every corner and take their planar hull: a section of a convex
       * polytope is the hull of the sections of any triangulation's edges. */
      int jb = spec.axis[1] < a0 ? spec.axis[1] : spec.axis[1] - 1;
      const bool top1 = fixed_lat[1] >= (double)SD_N;
      double gmin = HUGE_VAL, gmax = -HUGE_VAL;
      for (const point3 &q : p3)
        gmin = std::min(gmin, q[jb] - fixed_lat[1]), gmax = std::max(gmax, q[jb] - fixed_lat[1]);
      if (!takes(gmin, gmax, top1))
        return;
      std::vector<std::array<double, 3>> corners;
      for (size_t k = 0; k < tets.size(); k += 4) {
        std::vector<std::array<double, 3>> tv(tets.begin() + (long)k, tets.begin() + (long)k + 4);
        cut_edges<3>(tv, edges4, jb, fixed_lat[1], corners);
      }
      std::vector<point3> flat;
      for (const auto &q : corners) {
        point3 r = {0, 0, 0};
        int jj = 0;
        for (int j = 0; j < 3; j++)
          if (j != jb)
            r[jj++] = q[j];
        add_unique(flat, r, tol);
      }
      std::vector<point3> poly;
      if (hull2(flat, poly) <= 0.0)
        return;
      std::vector<point3> outp;
      for (const point3 &q : poly)
        outp.push_back(to_out(q.data()));
      for (size_t i = 0; i < outp.size(); i++) {
        const point3 &u = outp[i], &w = outp[(i + 1) % outp.size()];
        ls.measure += 0.5 * (u[0] * w[1] - u[1] * w[0]);
      }
      ls.pts = outp;
      for (const point3 &q : poly) {
        double p4[SD_DIM];
        lift(q.data(), p4);
        for (int j = 0; j < SD_DIM; j++)
          centroid[j] += p4[j] / (double)poly.size();
      }
    }
    ls.key = nd->key;
    ls.level = s.level;
    ls.error = nd->error;
    ls.flags = nd->flags;
    ls.queries = nd->queries;
    ls.aux = sd_tree_node_aux(t, nd->key);
    /* Cracked as in libsd's crack statistics: a final leaf (one that answers) with a hanging
     * vertex. A leaf that is not final may have one too, but it is split before it answers. */
    ls.cracked = (nd->flags & SD_NODE_FINAL) && sd_tree_has_hanging_vertex(t, &s);
    /* The tree's interpolant at the section's centroid: colour channels first, opacity last
     * (sdray's layout: K/2 of each). */
    double lambda[SD_CORNERS];
    sd_simplex_barycentric(&s, centroid, lambda);
    double col = 0.0, opa = 0.0;
    const int ncol = channels >= 2 ? channels / 2 : channels;
    for (int i = 0; i < SD_CORNERS; i++) {
      const float *val = sd_tree_vertex(t, v[i]);
      if (!val)
        continue;
      for (int c = 0; c < channels; c++)
        (c < ncol ? col : opa) += lambda[i] * val[c];
    }
    ls.color = col / ncol;
    ls.opacity = channels >= 2 ? opa / (channels - ncol) : NAN;
    if (ls.cracked) {
      /* Hanging vertices: edge midpoints that the mesh holds as vertices. */
      for (auto e : edges5) {
        sd_coord_t m[SD_DIM];
        bool ok = true;
        for (int j = 0; j < SD_DIM; j++) {
          sd_coord_t sum = v[e.first][j] + v[e.second][j];
          ok = ok && (sum % 2 == 0);
          m[j] = sum / 2;
        }
        if (!ok || !sd_tree_vertex(t, m) || !glyph_keys.insert(sd_vertex_key(m)).second)
          continue;
        double fp[3] = {0, 0, 0};
        for (int j = 0; j < nf; j++)
          fp[j] = m[out.free_axis[j]];
        out.hanging.push_back(to_out(fp));
      }
    }
    out.cells.push_back(std::move(ls));
  });
  return true;
}

}  // namespace sdi
