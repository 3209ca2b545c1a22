/* camera.h: the view from the camera. sdray --dump FILE writes, beside the tree dump, the pixel
 * map FILE.pixels (sdray/src/pixmap.h: per pixel the leaf that answered its centre ray, how
 * its rays were answered, their errors). Here the map is read (by pixmap.c, the format's only
 * reader), checked against the dump it claims to belong to and classified per pixel against
 * that tree; camera_view.cpp draws it with VTK. Nothing in this header needs VTK.
 */
#ifndef SDINSPECT_CAMERA_H
#define SDINSPECT_CAMERA_H

#include <sd/sd.h>

#include <cmath>
#include <cstdint>
#include <string>
#include <vector>

namespace sdi {

/** What a pixel's centre ray was, as the camera view shows it: pixmap.h's ray kinds, plus
 *  "another tree" for a ray answered by a tree of another plane-pair class than the dump's. */
enum camera_kind {
  CAM_NO_MEDIA = 0,
  CAM_INTERPOLATED = 1,
  CAM_DEPTH_STOP = 2,
  CAM_NOT_FINAL = 3,
  CAM_EYE_INSIDE = 4,
  CAM_CLIPPED = 5,
  CAM_RES_STOP = 6,
  CAM_OTHER_TREE = 7,
  CAM_KINDS = 8
};

/** A short name of a camera_kind ("no media" .. "other tree"; "?" out of range). Static
 *  storage. O(1). */
const char *camera_kind_name(int kind);

/** Why a pixel counts as answered at a crack (bits; 0 = not cracked). */
enum {
  CAM_CRACK_HANGING = 1,  /**< some of its rays came from a leaf with a hanging vertex */
  CAM_CRACK_BISECTED = 2, /**< its leaf was bisected after it answered (refined in the dump) */
  CAM_CRACK_NOW = 4       /**< its leaf is final in the dump and has a hanging vertex now */
};

/** One pixel, classified against the dump. */
struct camera_pixel {
  uint64_t key = UINT64_MAX; /**< the centre ray's leaf (UINT64_MAX: none) */
  float err = NAN;           /**< largest per-ray colour error of its interpolated rays */
  uint16_t interpolated = 0, hanging = 0, marched = 0;
  uint8_t kind = CAM_NO_MEDIA; /**< camera_kind */
  uint8_t level = 0;           /**< the leaf's level (0 without a leaf) */
  uint8_t crack = 0;           /**< CAM_CRACK_* bits (only for pixels of the dump's tree) */
  bool missing = false;        /**< the leaf is not in the dump (dropped by a cache prune) */
};

/** The counts the summary prints. */
struct camera_counts {
  uint64_t kind[CAM_KINDS] = {};
  uint64_t leaves = 0;       /**< distinct leaves among the dump's tree's pixels */
  uint64_t final_leaves = 0; /**< the dump's final leaves, for comparison */
  uint64_t cracked = 0;      /**< pixels with any CAM_CRACK_* bit */
  uint64_t crack_hanging = 0, crack_bisected = 0, crack_now = 0; /**< per reason (overlap) */
  uint64_t missing = 0;   /**< pixels whose leaf the dump does not hold */
  uint64_t err_known = 0; /**< pixels with a measured error */
  double err_mean = 0.0, err_max = 0.0;
  int level_min = 0, level_max = 0; /**< over the pixels with a leaf of the dump's tree */
  uint64_t rays_interpolated = 0, rays_hanging = 0, rays_marched = 0; /**< over all pixels */
};

/** The pixel map of one dump, classified: width x height pixels, row-major from the top left. */
struct camera_map {
  std::string path; /**< the map's file */
  uint32_t width = 0, height = 0, rays = 0;
  int dump_class = -1; /**< the plane-pair class of the dumped tree */
  bool errors = false; /**< errors were measured (sdray --compare) */
  std::vector<camera_pixel> px;
  camera_counts counts;
};

/** Read the pixel map at path (pixmap.c validates it completely), check that it belongs to tree
 *  t (its recorded node and vertex counts equal t's) and classify every pixel against t into
 *  out (which owns its pixels; t is not kept). Returns false with a message naming the file on
 *  any failure. O(pixels) plus a node lookup and a hanging-vertex test per distinct leaf. */
bool camera_load(const sd_tree_t *t, const std::string &path, camera_map &out, std::string &err);

/** The summary lines (no trailing newline on the last), as printed on stdout. O(1). */
std::string camera_summary(const camera_map &m, const std::string &dump_name);

/** The camera view's colourings, in the order the 'c' key cycles them. */
extern const char *const camera_colorings[];
extern const int camera_coloring_count;

/** 1 if name is one of camera_colorings. O(1). */
bool camera_coloring_known(const std::string &name);

/** How the camera view is drawn. */
struct camera_opts {
  std::string coloring = "leaf"; /**< one of camera_colorings */
  bool overlay = true;           /**< cracked pixels in the overlay colour */
  int width = 0, height = 0;     /**< picture size; 0: from the map (camera_picture_size) */
  std::string caption;           /**< the first caption line */
};

/** The default picture size for a map: the map at an integer scale (at least 1, about 640
 *  wide; shrunk to fit 1280x960), plus the side panel for the scalar bar or legend and the
 *  caption strip. O(1). */
void camera_picture_size(const camera_map &m, int &width, int &height);

/** Render the camera view offscreen to a PNG of o.width x o.height (0: camera_picture_size),
 *  written to a temporary file and renamed (no partial file). Needs an X display (VTK).
 *  O(pixels). */
bool camera_render_png(const camera_map &m, const camera_opts &o, const std::string &path,
                       std::string &err);

/** The camera view in a window: keys c (next colouring), k (crack overlay on/off); a rectangle
 *  drag zooms, the middle button pans. Returns 0 when the window is closed. Needs X. */
int camera_interact(const camera_map &m, const camera_opts &o);

}  // namespace sdi

#endif
