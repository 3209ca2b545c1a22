/* view.h: sdinspect's VTK side: datasets of a slice, ParaView files, offscreen pictures, plots
 * and the interactive window. Everything VTK is behind this header, so main.cpp and slice.cpp
 * compile without VTK.
 */
#ifndef SDINSPECT_VIEW_H
#define SDINSPECT_VIEW_H

#include "slice.h"

#include <string>
#include <vector>

class vtkRenderer;

namespace sdi {

/** The cell fields of a slice, in the order the 'c' key cycles through them. */
extern const char *const field_names[];
extern const int field_count;

/** How a slice is drawn. */
struct view_opts {
  std::string field = "depth"; /**< the colouring field (one of field_names) */
  bool cracks = false;         /**< the crack view: cracked leaves red, hanging vertices yellow */
  bool queried_only = false;   /**< draw only the leaves that answered queries (rays) */
  bool cutaway = false;        /**< 3D: leave out the octant nearest the camera */
  bool stretch = false;        /**< scale the axes to equal lengths (automatic past 10:1) */
  double zoom = 1.0;           /**< camera zoom about the centre of what is drawn */
  int width = 800, height = 600;
  std::string caption; /**< the text in the top left corner */
};

/** 1 if name is one of field_names. */
bool field_known(const std::string &name);

/** Write the slice as XML for ParaView: an unstructured grid of tetrahedra (.vtu) for a 3D
 *  slice, polygons (.vtp) for a 2D one, double coordinates, one cell field per leaf field
 *  (leaf_key, depth, error, final, cracked, queries, color, opacity, aux). Binary, compressed
 *  with zlib (VTK's appended raw format, several times smaller), or ASCII when ascii is set (for
 *  diffs; ASCII is exact too: doubles are written with 17 digits). Written to a temporary file
 *  and renamed: no partial file on failure. */
bool slice_write(const slice &s, const std::string &path, bool ascii, std::string &err);

/** Put the slice's actors (cells, scalar bar or crack glyphs, axes, caption) into r, which is
 *  cleared first. */
void scene_fill(vtkRenderer *r, const slice &s, const view_opts &o);

/** Render the slice offscreen to a PNG of o.width x o.height. Needs an X display. */
bool slice_render_png(const slice &s, const view_opts &o, const std::string &path,
                      std::string &err);

/** The plots of tree t as PNGs: PREFIX-depth.png (leaves per depth), PREFIX-error.png (histogram
 *  of e(S) over the leaves), PREFIX-error-depth.png (e(S), and the dump's aux error when it has
 *  one, against depth). Needs an X display. */
bool tree_plots_png(const sd_tree_t *t, const std::string &prefix, int width, int height,
                    std::string &err);

/** The interactive window over trees[pair] (the others reachable with the 'p' key): a slider
 *  for the slice position, keys a (next axis), c (next field), k (crack view), p (next plane
 *  pair), d (toggle 3D / 2D slice). Returns when the window is closed. */
int interact(const std::vector<const sd_tree_t *> &trees, const std::vector<std::string> &names,
             int pair, const slice_spec &spec, const view_opts &o);

/** Write the picture of a render window's back buffer; shared by the renderers. */
bool window_png(void *vtk_render_window, const std::string &path, std::string &err);

}  // namespace sdi

#endif
