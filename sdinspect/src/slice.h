/* slice.h: exact sections of an sd-tree's leaves by axis-aligned flats (no VTK here).
 *
 * Fixing one of the 4 coordinates cuts every leaf 4-simplex in a convex 3D polytope (at most 6
 * corners); fixing two cuts it in a convex polygon. The sections are computed in double
 * precision from the integer lattice vertices: the simplex's edges are intersected with the
 * hyperplane, the corners' convex hull is taken and tetrahedralised by a fan from one corner
 * (3D), or ordered as a convex polygon (2D). The leaves tile the hypercube, so the cells of a
 * slice tile the section of the domain box: their measures sum to the section's measure.
 *
 * A leaf whose facet lies in the flat would be counted twice (once from each side): the rule is
 * that a leaf contributes when it reaches strictly above the flat (strictly below at the top of
 * the box), so exactly one of the two does.
 */
#ifndef SDINSPECT_SLICE_H
#define SDINSPECT_SLICE_H

#include <sd/sd.h>

#include <array>
#include <string>
#include <vector>

namespace sdi {

using point3 = std::array<double, 3>;

/** Which flat: naxes (1 or 2) fixed axes with their values in domain coordinates. */
struct slice_spec {
  int naxes = 1;
  int axis[2] = {3, 2};
  double at[2] = {0.0, 0.0};
};

/** The section of one leaf, with the leaf's fields. */
struct leaf_section {
  sd_key_t key = 0;
  int level = 0;
  float error = -1.0f; /**< e(S), negative when not evaluated */
  unsigned flags = 0;  /**< SD_NODE_* */
  unsigned queries = 0;
  float aux = 0.0f;     /**< the dump's per-leaf error (NaN if unknown) */
  int cracked = 0;      /**< a final leaf with a hanging vertex (sd_tree_has_hanging_vertex) */
  double color = 0.0;   /**< interpolated colour channels (mean) at the section's centroid */
  double opacity = 0.0; /**< interpolated opacity channels (mean), NaN for 1 channel */
  /** 3D: 4 corners per tetrahedron, one after the other; 2D: the polygon's corners in
   *  counter-clockwise order (third coordinate 0). Free-axis domain coordinates. */
  std::vector<point3> pts;
  double measure = 0.0; /**< the section's volume (3D) or area (2D), domain units */
};

/** A whole slice. */
struct slice {
  int dim = 3;                  /**< 3 or 2: the section's dimension */
  int free_axis[3] = {0, 1, 2}; /**< the tree axes of output x, y (, z) */
  std::vector<leaf_section> cells;
  std::vector<point3> hanging; /**< hanging vertices of cut cracked leaves, projected */
  double box_measure = 0.0;    /**< the section of the domain box (product of free extents) */
};

/** Load a dump for inspection through libsd (which validates it completely). The tree gets no
 *  sampling callback: an inspected tree is read, never refined. Returns the tree (the caller
 *  frees it with sd_tree_destroy), or NULL with libsd's message (naming the file) in err. */
sd_tree_t *load_dump(const std::string &path, std::string &err);

/** Call f(node, simplex) for every leaf of t (the nodes without children), in table order. */
template <class F> void for_each_leaf(const sd_tree_t *t, F &&f)
{
  size_t cursor = 0;
  const sd_node_t *nd;
  while ((nd = sd_tree_next_node(t, &cursor)) != nullptr) {
    sd_simplex_t s;
    if (!(nd->flags & SD_NODE_REFINED) && sd_simplex_from_key(nd->key, &s))
      f(nd, s); /* the loader validated every key: from_key cannot fail */
  }
}

/** Compute the slice of tree t. Returns false with a message in err for a bad spec (axis out
 *  of range, repeated axis, value outside the domain). Cost: O(leaves) with a constant of a few
 *  hundred flops per leaf that is cut. */
bool slice_tree(const sd_tree_t *t, const slice_spec &spec, slice &out, std::string &err);

/** Convex hull of n 3D points cut into tetrahedra (fan from one corner): appends 4 points per
 *  tetrahedron to tets, each positively oriented, and returns the total volume (0 and nothing
 *  appended when the points span less than 3 dimensions). Exposed for tests. */
double hull3_tetrahedra(const std::vector<point3> &p, std::vector<point3> &tets);

/** Convex hull of 2D points (x, y of each; z ignored) in counter-clockwise order, collinear
 *  points dropped; returns the area (0 and an empty hull for degenerate input). */
double hull2(const std::vector<point3> &p, std::vector<point3> &hull);

/** Signed volume of tetrahedron (a, b, c, d): det(b-a, c-a, d-a) / 6. */
double tet_volume(const point3 &a, const point3 &b, const point3 &c, const point3 &d);

}  // namespace sdi

#endif
