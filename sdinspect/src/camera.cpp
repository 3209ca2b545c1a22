/* camera.cpp: the pixel map read, checked against its dump and classified (see camera.h). */
#include "camera.h"

#include "pixmap.h"

#include <sd/sd_nodes.h>

#include <algorithm>
#include <cstdarg>
#include <cstdio>
#include <unordered_map>

namespace sdi {

/* camera_kind extends pixmap.h's ray kinds, which are part of the file format */
static_assert((int)CAM_NO_MEDIA == (int)SDR_RAY_NO_MEDIA &&
                  (int)CAM_INTERPOLATED == (int)SDR_RAY_INTERPOLATED &&
                  (int)CAM_DEPTH_STOP == (int)SDR_RAY_DEPTH_STOP &&
                  (int)CAM_NOT_FINAL == (int)SDR_RAY_NOT_FINAL &&
                  (int)CAM_EYE_INSIDE == (int)SDR_RAY_EYE_INSIDE &&
                  (int)CAM_CLIPPED == (int)SDR_RAY_CLIPPED &&
                  (int)CAM_RES_STOP == (int)SDR_RAY_RES_STOP &&
                  (int)CAM_OTHER_TREE == (int)SDR_RAY_KINDS,
              "camera_kind must extend sdr_ray_kind_t");

const char *const camera_colorings[] = {"leaf", "depth", "error", "kind"};
const int camera_coloring_count = 4;

bool camera_coloring_known(const std::string &name)
{
  for (int i = 0; i < camera_coloring_count; i++)
    if (name == camera_colorings[i])
      return true;
  return false;
}

const char *camera_kind_name(int kind)
{
  if (kind == CAM_OTHER_TREE)
    return "other tree";
  return sdr_ray_kind_name(kind); /* the same numbering below CAM_OTHER_TREE */
}

namespace {

/* The class names of raymap.h, and the suffixes of sdray --save-tree's dumps. */
const char *class_name(int cls)
{
  static const char *const n[6] = {"+X (px)", "-X (nx)", "+Y (py)",
                                   "-Y (ny)", "+Z (pz)", "-Z (nz)"};
  return cls >= 0 && cls < 6 ? n[cls] : "none";
}

std::string fmt(const char *f, ...) __attribute__((format(printf, 1, 2)));
std::string fmt(const char *f, ...)
{
  char b[1024];
  va_list ap;
  va_start(ap, f);
  std::vsnprintf(b, sizeof b, f, ap);
  va_end(ap);
  return b;
}

/* What the dump says about a leaf that answered: missing, bisected since, cracked now. */
struct leaf_state {
  bool missing = false;
  uint8_t crack = 0;
};

}  // namespace

bool camera_load(const sd_tree_t *t, const std::string &path, camera_map &out, std::string &err)
{
  sdr_pixmap_t m;
  char msg[1024];
  if (sdr_pixmap_read(&m, path.c_str(), msg, sizeof msg) != 0) {
    sdr_pixmap_free(&m);
    err = msg;
    return false;
  }
  /* Free m on every path out. */
  struct guard {
    sdr_pixmap_t *m;
    ~guard() { sdr_pixmap_free(m); }
  } g{&m};
  sd_tree_stats_t st;
  sd_tree_stats(t, &st);
  if (m.dump_nodes != st.nodes || m.dump_vertices != st.vertices) {
    err = fmt("%s: the pixel map belongs to another dump: it was written beside a tree of %llu "
              "nodes and %llu vertices, this dump has %llu nodes and %llu vertices",
              path.c_str(), (unsigned long long)m.dump_nodes, (unsigned long long)m.dump_vertices,
              (unsigned long long)st.nodes, (unsigned long long)st.vertices);
    return false;
  }
  if (m.dump_class < 0) {
    err = path + ": the pixel map names no dumped tree (class -1): no tree answered its rays";
    return false;
  }
  out = camera_map();
  out.path = path;
  out.width = m.width, out.height = m.height, out.rays = m.rays;
  out.dump_class = m.dump_class;
  out.errors = (m.flags & SDR_PIXMAP_ERRORS) != 0;
  const size_t n = (size_t)m.width * m.height;
  out.px.resize(n);
  camera_counts &c = out.counts;
  c.final_leaves = st.final_leaves;
  c.level_min = SD_MAX_LEVEL + 1;
  std::unordered_map<uint64_t, leaf_state> seen;
  const sd_nodes_t *nodes = sd_tree_nodes(t);
  const bool compatible = sd_tree_params(t)->mode == SD_REFINE_COMPATIBLE;
  double err_sum = 0.0;
  for (size_t i = 0; i < n; i++) {
    const sdr_pixel_rec_t &r = m.px[i];
    camera_pixel &p = out.px[i];
    p.key = r.key;
    p.level = r.level;
    p.interpolated = r.interpolated, p.hanging = r.hanging, p.marched = r.marched;
    p.kind = r.kind;
    c.rays_interpolated += r.interpolated;
    c.rays_hanging += r.hanging;
    c.rays_marched += r.marched;
    if (r.hanging > 0)
      p.crack |= CAM_CRACK_HANGING;
    const bool answered = sdr_ray_kind_has_leaf(r.kind);
    if (answered && r.cls != m.dump_class) {
      p.kind = CAM_OTHER_TREE;
    } else if (answered) {
      auto it = seen.find(r.key);
      if (it == seen.end()) {
        sd_simplex_t s;
        if (!sd_simplex_from_key(r.key, &s) || s.level != r.level) {
          err = fmt("%s: pixel (%zu, %zu): leaf key %#llx is no simplex of level %d: the map "
                    "does not belong to this dump",
                    path.c_str(), i % m.width, i / m.width, (unsigned long long)r.key, r.level);
          return false;
        }
        leaf_state ls;
        const sd_node_t *nd = sd_nodes_find(nodes, r.key);
        if (!nd)
          ls.missing = true;
        else if (nd->flags & SD_NODE_REFINED)
          /* bisected after it answered: in none / on-demand mode because a neighbour's split
           * had cracked it; compatible refinement splits whole stars, its mesh conforms at
           * every moment, so an earlier answer there is coarser but at no crack */
          ls.crack = compatible ? 0 : CAM_CRACK_BISECTED;
        else if ((nd->flags & SD_NODE_FINAL) && sd_tree_has_hanging_vertex(t, &s))
          ls.crack = CAM_CRACK_NOW;
        it = seen.emplace(r.key, ls).first;
        c.leaves++;
      }
      p.missing = it->second.missing;
      p.crack |= it->second.crack;
      c.missing += p.missing;
      c.level_min = std::min(c.level_min, (int)r.level);
      c.level_max = std::max(c.level_max, (int)r.level);
      if (out.errors && std::isfinite(r.err_color)) {
        p.err = r.err_color;
        c.err_known++;
        err_sum += r.err_color;
        c.err_max = std::max(c.err_max, (double)r.err_color);
      }
    }
    c.kind[p.kind]++;
    c.cracked += p.crack != 0;
    c.crack_hanging += (p.crack & CAM_CRACK_HANGING) != 0;
    c.crack_bisected += (p.crack & CAM_CRACK_BISECTED) != 0;
    c.crack_now += (p.crack & CAM_CRACK_NOW) != 0;
  }
  if (c.leaves == 0)
    c.level_min = 0;
  c.err_mean = c.err_known ? err_sum / (double)c.err_known : 0.0;
  return true;
}

std::string camera_summary(const camera_map &m, const std::string &dump_name)
{
  const camera_counts &c = m.counts;
  std::string s =
      fmt("camera view of %s (pixel map %s): %ux%u pixels, %u rays each, the dump's "
          "tree is class %s\n",
          dump_name.c_str(), m.path.c_str(), m.width, m.height, m.rays, class_name(m.dump_class));
  s += "pixels:";
  for (int k : {CAM_INTERPOLATED, CAM_RES_STOP, CAM_DEPTH_STOP, CAM_NOT_FINAL, CAM_EYE_INSIDE,
                CAM_CLIPPED, CAM_NO_MEDIA, CAM_OTHER_TREE})
    s += fmt("%s %s %llu", k == CAM_INTERPOLATED ? "" : ",", camera_kind_name(k),
             (unsigned long long)c.kind[k]);
  s += "\n";
  s += fmt("leaves: %llu answered this tree's pixels (of %llu final leaves in the dump), levels "
           "%d..%d; %llu pixels' leaves are not in the dump\n",
           (unsigned long long)c.leaves, (unsigned long long)c.final_leaves, c.level_min,
           c.level_max, (unsigned long long)c.missing);
  s += fmt("cracked pixels: %llu (rays from a leaf with a hanging vertex %llu, leaf bisected "
           "since %llu, leaf cracked now %llu)\n",
           (unsigned long long)c.cracked, (unsigned long long)c.crack_hanging,
           (unsigned long long)c.crack_bisected, (unsigned long long)c.crack_now);
  s += fmt("rays: %llu interpolated (%llu by a leaf with a hanging vertex), %llu marched\n",
           (unsigned long long)c.rays_interpolated, (unsigned long long)c.rays_hanging,
           (unsigned long long)c.rays_marched);
  if (m.errors)
    s += fmt("error (colour, per pixel the largest over its interpolated rays): %llu pixels of "
             "this tree measured, mean %.6g, max %.6g",
             (unsigned long long)c.err_known, c.err_mean, c.err_max);
  else
    s += "error: not measured (render with sdray --compare)";
  return s;
}

void camera_picture_size(const camera_map &m, int &width, int &height)
{
  /* an integer scale keeps every map pixel the same size on screen; about 640 wide, at most
   * 1280x960 for the image (the private X server's screen is 1280x1024) */
  double fit = std::min(640.0 / m.width, 480.0 / m.height);
  int k = std::max(1, (int)fit);
  double w = (double)m.width * k, h = (double)m.height * k;
  double shrink = std::min(1.0, std::min(1280.0 / w, 960.0 / h));
  width = (int)std::lround(w * shrink) + 180; /* the side panel */
  height = (int)std::lround(h * shrink) + 46; /* the caption strip */
  width = std::max(width, 360), height = std::max(height, 300);
}

}  // namespace sdi
