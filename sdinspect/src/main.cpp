/* main.cpp: sdinspect's command line: load the dumps (libsd) and a render's pixel map, make sure
 * an X display exists before anything renders (VTK aborts without one), then slice, write,
 * render, plot or draw the view from the camera. */
#include "camera.h"
#include "slice.h"
#include "view.h"

#include <X11/Xlib.h>

#include <cerrno>
#include <csignal>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <unistd.h>
#include <vector>

namespace {

const char *const usage_text =
    "usage: sdinspect [options] TREE.dump [TREE.dump...]\n"
    "\n"
    "Look at an sd-tree (the 4D mesh over line space that sdray interpolates in): slices of line\n"
    "space coloured by any leaf field, the cracks of the mesh, and plots of depth and error.\n"
    "Several dumps can be given; --pair chooses the one shown and the 'p' key cycles them.\n"
    "A PREFIX of sdray --save-tree PREFIX stands for its plane-pair dumps PREFIX.px .. .nz.\n"
    "\n"
    "options:\n"
    "  --slice A=V[,B=W]  fix coordinate A (0..3) at V, and B at W for a 2D slice (default:\n"
    "                     3=busy). V is in domain coordinates, 'mid', P% of the range, or\n"
    "                     'busy': the query-weighted mean of the leaves (where rays went; the\n"
    "                     middle when no leaf answered a query)\n"
    "  --color FIELD      depth, error (e(S)), final, cracked, queries, color, opacity, aux\n"
    "                     (the dump's per-leaf error against the marched truth); default depth;\n"
    "                     with --camera: leaf, depth, error or kind (default leaf)\n"
    "  --cracks           crack view: cracked leaves red, hanging vertices as yellow dots\n"
    "  --queried          draw only the leaves that answered queries (the rays' leaves)\n"
    "  --cutaway          3D: leave out the cells of the octant nearest the camera (see inside)\n"
    "  --stretch          scale the axes to equal lengths (automatic past 10:1 extents)\n"
    "  --zoom F           zoom the camera by F towards where the queries went\n"
    "  -o FILE.png        render offscreen to FILE.png (needs an X server; see below)\n"
    "  --size WxH         picture size (default 800x600)\n"
    "  --vtu FILE.vtu     write a 3D slice for ParaView (binary, zlib; needs no X server)\n"
    "  --vtp FILE.vtp     write a 2D slice for ParaView (binary, zlib; needs no X server)\n"
    "  --ascii            write --vtu and --vtp files as ASCII XML instead (diffable)\n"
    "  --plots PREFIX     PREFIX-depth.png, PREFIX-error.png, PREFIX-error-depth.png\n"
    "  --info             print the tree's counts and the slice's measure on stdout (with\n"
    "                     --camera and no -o: the summary only, no X server needed)\n"
    "  --camera           the view from the camera of a dump written by sdray --dump: per pixel\n"
    "                     the leaf that answered its centre ray (--color leaf), its depth, its\n"
    "                     error against the marched truth, or how the ray was answered (kind);\n"
    "                     pixels answered at a crack in magenta; a summary on stdout\n"
    "  --pixels FILE      the pixel map for --camera (default: TREE.dump.pixels)\n"
    "  --no-overlay       --camera: do not mark the cracked pixels\n"
    "  --pair N           show the N-th dump given (0-based; default 0)\n"
    "  -i, --interactive  open the window even when files are written\n"
    "  -h, --help         this text     --version   the version\n"
    "\n"
    "With no -o, --vtu, --vtp, --plots or --info, a window opens (slider: slice position; keys\n"
    "a: next axis, c: next colouring, k: crack view, x: cutaway, p: next plane pair, d: 3D/2D\n"
    "slice; with --camera: c: next colouring, k: crack overlay).\n"
    "Without a display it renders offscreen to sdinspect.png instead. Rendering needs an X\n"
    "server: when DISPLAY is unset or unusable, sdinspect re-runs itself under `xvfb-run -a`\n"
    "and says so.\n"
    "\n"
    "examples:\n"
    "  sdray -m on_demand --compare --dump tree.dump -o w.png scenes/warehouse.sds\n"
    "  sdinspect -o slice.png --color error tree.dump\n"
    "  sdinspect -o cracks.png --cracks --slice 3=0.1 tree.dump\n"
    "  sdinspect -o fig1b.png --slice 2=busy,3=busy --zoom 30 tree.dump\n"
    "  sdinspect -o rays.png --queried --slice 3=busy --color aux tree.dump\n"
    "  sdinspect -o inside.png --cutaway --slice 1=mid tree.dump\n"
    "  sdinspect --vtu slice.vtu --slice 0=25% tree.dump      (then open it in ParaView)\n"
    "  sdinspect --plots stats tree.dump\n"
    "  sdinspect --camera -o leaves.png tree.dump        (reads tree.dump.pixels)\n"
    "  sdinspect --camera --color error -o error.png tree.dump\n";

[[noreturn]] void die(const std::string &msg, int code = 1)
{
  std::fprintf(stderr, "sdinspect: error: %s\n", msg.c_str());
  std::exit(code);
}

/* "A=V[,B=W]" with V a number, "mid" or "P%": axis and value (resolved per tree later). */
struct fix {
  int axis;
  std::string value;
};

bool parse_slice(const std::string &s, std::vector<fix> &out)
{
  out.clear();
  size_t pos = 0;
  while (pos <= s.size()) {
    size_t comma = s.find(',', pos);
    std::string item = s.substr(pos, comma == std::string::npos ? std::string::npos : comma - pos);
    size_t eq = item.find('=');
    if (eq == std::string::npos || eq == 0 || eq + 1 >= item.size())
      return false;
    std::string a = item.substr(0, eq);
    if (a.size() == 2 && a[0] == 'x')
      a = a.substr(1);
    if (a.size() != 1 || a[0] < '0' || a[0] > '3')
      return false;
    out.push_back({a[0] - '0', item.substr(eq + 1)});
    if (comma == std::string::npos)
      break;
    pos = comma + 1;
  }
  return out.size() == 1 || out.size() == 2;
}

/* The query-weighted mean of the leaves' barycentres along axis (domain coordinates): where
 * the renderer's rays went. The middle of the domain if no leaf answered a query. */
double busy_centre(const sd_tree_t *t, int axis)
{
  double sum = 0.0, w = 0.0;
  sdi::for_each_leaf(t, [&](const sd_node_t *nd, const sd_simplex_t &s) {
    if (nd->queries == 0)
      return;
    sd_coord_t v[SD_CORNERS][SD_DIM];
    sd_simplex_vertices(&s, v);
    double p[SD_DIM] = {0, 0, 0, 0}, x[SD_DIM];
    for (int i = 0; i < SD_CORNERS; i++)
      for (int j = 0; j < SD_DIM; j++)
        p[j] += v[i][j] / (double)SD_CORNERS;
    sd_tree_to_domain(t, p, x);
    sum += nd->queries * x[axis];
    w += nd->queries;
  });
  const sd_tree_params_t *pr = sd_tree_params(t);
  return w > 0.0 ? sum / w : 0.5 * (pr->domain_lo[axis] + pr->domain_hi[axis]);
}

bool resolve(const fix &f, const sd_tree_t *t, double &v)
{
  const sd_tree_params_t *p = sd_tree_params(t);
  double lo = p->domain_lo[f.axis], hi = p->domain_hi[f.axis];
  const std::string &s = f.value;
  char *end = nullptr;
  if (s == "mid") {
    v = 0.5 * (lo + hi);
    return true;
  }
  if (s == "busy") {
    v = busy_centre(t, f.axis);
    return true;
  }
  errno = 0;
  double x = std::strtod(s.c_str(), &end);
  if (end == s.c_str() || errno != 0 || !std::isfinite(x))
    return false;
  if (*end == '%' && end[1] == '\0') {
    v = lo + x / 100.0 * (hi - lo);
    return true;
  }
  if (*end != '\0')
    return false;
  v = x;
  return true;
}

/* Can we talk to the X server in DISPLAY? Tried before any VTK window exists, because VTK
 * aborts the process when it cannot. The connection is returned and kept open until exit: an X
 * server without -noreset (xvfb-run's) resets when its last client leaves, and VTK connecting
 * during that reset fails or crashes. A few tries ride over a reset caused by a client before
 * us. */
Display *display_open()
{
  const char *d = std::getenv("DISPLAY");
  if (!d || !*d)
    return nullptr;
  for (int i = 0; i < 5; i++) {
    if (Display *dpy = XOpenDisplay(nullptr))
      return dpy;
    usleep(100000);
  }
  return nullptr;
}

/* Re-run this program under xvfb-run -a (a private X server on a free display). Returns only if
 * that is impossible. */
void reexec_under_xvfb(char **argv)
{
  if (std::getenv("SDINSPECT_UNDER_XVFB"))
    die("no usable X display even under xvfb-run (is Xvfb working? see docs/sdinspect.md)");
  std::vector<char *> args;
  std::string xr = "xvfb-run", a = "-a", s = "-s", sa = "-screen 0 1280x1024x24 -noreset";
  args.push_back(&xr[0]);
  args.push_back(&a[0]);
  args.push_back(&s[0]);
  args.push_back(&sa[0]);
  char buf[4096];
  ssize_t n = readlink("/proc/self/exe", buf, sizeof buf - 1);
  std::string me = n > 0 ? std::string(buf, (size_t)n) : std::string(argv[0]);
  args.push_back(&me[0]);
  for (int i = 1; argv[i]; i++)
    args.push_back(argv[i]);
  args.push_back(nullptr);
  std::fprintf(stderr, "sdinspect: no X display (DISPLAY %s): re-running under xvfb-run -a\n",
               std::getenv("DISPLAY") ? "unusable" : "unset");
  std::fflush(stderr);
  setenv("SDINSPECT_UNDER_XVFB", "1", 1);
  execvp("xvfb-run", args.data());
  die("rendering needs an X server: DISPLAY is not usable and xvfb-run cannot be run (" +
      std::string(std::strerror(errno)) +
      "); install xvfb, or write --vtu/--vtp files, which need none");
}

/* The X display for a run that renders (window: it would open one): the display, or, when
 * there is none, a re-run under xvfb-run that does not return. No window without a display (the
 * private server has no screen anyone sees): a picture instead, as --help says; the re-run gets
 * the same arguments (plus -o) and no window. */
Display *x_display(char **argv, int argc, bool window, std::string &png,
                   std::vector<sd_tree_t *> &trees)
{
  if (Display *dpy = display_open())
    return dpy;
  std::vector<char *> args(argv, argv + argc);
  std::string o = "-o";
  if (window && png.empty()) {
    png = "sdinspect.png";
    std::fprintf(stderr, "sdinspect: no display: rendering offscreen to %s\n", png.c_str());
    args.push_back(&o[0]);
    args.push_back(&png[0]);
  }
  args.push_back(nullptr);
  for (sd_tree_t *t : trees)
    sd_tree_destroy(t);
  trees.clear();
  setenv("SDINSPECT_NO_WINDOW", "1", 1);
  reexec_under_xvfb(args.data());
  return nullptr; /* not reached: reexec_under_xvfb exits when it cannot run */
}

/* sdinspect --camera: the pixel map of trees[pair] (dump_name.pixels, or pixels), checked
 * against it, summarised on stdout and drawn to png or in a window. Returns the exit status. */
int camera_main(int argc, char **argv, std::vector<sd_tree_t *> &trees, size_t pair,
                const std::string &dump_name, std::string pixels, sdi::camera_opts co, bool info,
                std::string png, bool force_window, int width, int height)
{
  const bool given = !pixels.empty();
  if (!given)
    pixels = dump_name + ".pixels";
  if (access(pixels.c_str(), F_OK) != 0)
    die("cannot open the pixel map " + pixels + ": " + std::strerror(errno) +
        (given ? ""
               : " (sdray --dump FILE writes FILE.pixels beside the dump; --pixels names "
                 "another)"));
  sdi::camera_map map;
  std::string err;
  /* the map is checked before any X server is started, as the dumps are */
  if (!sdi::camera_load(trees[pair], pixels, map, err))
    die(err);
  /* --info alone: the summary only, no picture and no X server */
  const bool window = force_window || (png.empty() && !info);
  Display *dpy = window || !png.empty() ? x_display(argv, argc, window, png, trees) : nullptr;
  std::string summary = sdi::camera_summary(map, dump_name);
  std::printf("%s\n", summary.c_str());
  std::fflush(stdout);
  co.width = width, co.height = height;
  co.caption = dump_name + "   colour: " + co.coloring +
               (co.overlay ? "   magenta: cracked" : "   (no crack overlay)");
  int status = 0;
  if (!png.empty() && !sdi::camera_render_png(map, co, png, err)) {
    std::fprintf(stderr, "sdinspect: error: %s\n", err.c_str());
    status = 1;
  }
  if (status == 0 && window && !std::getenv("SDINSPECT_NO_WINDOW"))
    status = sdi::camera_interact(map, co);
  for (sd_tree_t *t : trees)
    sd_tree_destroy(t);
  if (dpy)
    XCloseDisplay(dpy);
  return status;
}

}  // namespace

int main(int argc, char **argv)
{
  std::vector<std::string> dumps;
  std::vector<fix> fixes = {{3, "busy"}}; /* through where the queries went */
  sdi::view_opts vo;
  std::string png, vtu, vtp, plots, pixels;
  bool info = false, force_window = false, camera = false, size_given = false, ascii = false;
  std::string slice_only; /* the last option given that only the slice views use */
  sdi::camera_opts co;
  std::string color;
  long pair = 0;
  /* a file size limit (ulimit -f) or a closed pipe must be a write error with its reason, and
   * no half-written file, not a death by signal */
  std::signal(SIGXFSZ, SIG_IGN);
  std::signal(SIGPIPE, SIG_IGN);
  for (int i = 1; i < argc; i++) {
    std::string a = argv[i];
    auto value = [&](void) -> std::string {
      if (i + 1 >= argc)
        die(a + " needs a value (see --help)", 2);
      return argv[++i];
    };
    if (a == "-h" || a == "--help") {
      std::fputs(usage_text, stdout);
      return std::fflush(stdout) == 0 ? 0 : 1;
    } else if (a == "--version") {
      std::printf("sdinspect %s (libsd %s)\n", SD_VERSION_STRING, sd_version());
      return 0;
    } else if (a == "-o") {
      png = value();
    } else if (a == "--vtu") {
      vtu = value();
    } else if (a == "--vtp") {
      vtp = value();
    } else if (a == "--plots") {
      plots = value();
    } else if (a == "--info") {
      info = true;
    } else if (a == "--camera") {
      camera = true;
    } else if (a == "--pixels") {
      pixels = value();
      camera = true;
    } else if (a == "--no-overlay") {
      co.overlay = false;
    } else if (a == "-i" || a == "--interactive") {
      force_window = true;
    } else if (a == "--ascii") {
      ascii = true, slice_only = a;
    } else if (a == "--cutaway") {
      vo.cutaway = true, slice_only = a;
    } else if (a == "--stretch") {
      vo.stretch = true, slice_only = a;
    } else if (a == "--queried") {
      vo.queried_only = true, slice_only = a;
    } else if (a == "--zoom") {
      slice_only = a;
      std::string s = value();
      char *end = nullptr;
      vo.zoom = std::strtod(s.c_str(), &end);
      if (s.empty() || *end != '\0' || !(vo.zoom >= 0.01 && vo.zoom <= 1e6))
        die("bad --zoom '" + s + "': want a factor in [0.01, 1e6]", 2);
    } else if (a == "--cracks") {
      vo.cracks = true, slice_only = a;
    } else if (a == "--color" || a == "--colour") {
      color = value(); /* checked below: the camera view has colourings of its own */
    } else if (a == "--slice") {
      slice_only = a;
      std::string s = value();
      if (!parse_slice(s, fixes))
        die("bad --slice '" + s + "': want A=V or A=V,B=W with A, B in 0..3", 2);
    } else if (a == "--size") {
      std::string s = value();
      int w = 0, h = 0;
      char tail = 0;
      if (std::sscanf(s.c_str(), "%dx%d%c", &w, &h, &tail) != 2 || w < 16 || h < 16 || w > 8192 ||
          h > 8192)
        die("bad --size '" + s + "': want WxH, each 16..8192", 2);
      vo.width = w, vo.height = h, size_given = true;
    } else if (a == "--pair") {
      std::string s = value();
      char *end = nullptr;
      pair = std::strtol(s.c_str(), &end, 10);
      if (s.empty() || *end != '\0' || pair < 0)
        die("bad --pair '" + s + "': want a dump's index, 0 for the first", 2);
    } else if (a.size() > 1 && a[0] == '-') {
      die("unknown option '" + a + "' (see --help)", 2);
    } else {
      dumps.push_back(a);
    }
  }
  if (dumps.empty())
    die("no dump given (see --help)", 2);
  if (camera) {
    if (!color.empty() && !sdi::camera_coloring_known(color))
      die("unknown colouring '" + color + "' for --camera --color (leaf, depth, error, kind)", 2);
    if (!color.empty())
      co.coloring = color;
    if (!vtu.empty() || !vtp.empty() || !plots.empty() || !slice_only.empty())
      die(std::string(!vtu.empty()     ? "--vtu"
                      : !vtp.empty()   ? "--vtp"
                      : !plots.empty() ? "--plots"
                                       : slice_only.c_str()) +
              " belongs to the slice views, not to --camera",
          2);
  } else if (!color.empty()) {
    if (!sdi::field_known(color))
      die("unknown field '" + color +
              "' for --color (depth, error, final, cracked, queries, color, opacity, aux; "
              "leaf and kind are --camera colourings)",
          2);
    vo.field = color;
  } else if (!co.overlay) {
    die("--no-overlay belongs to --camera", 2);
  }

  /* Load everything first: a bad dump is reported before any X server is started. */
  /* A name that is no file but the PREFIX of sdray --save-tree stands for the plane pairs'
   * dumps PREFIX.px .. PREFIX.nz that exist. */
  {
    std::vector<std::string> expanded;
    for (const std::string &d : dumps) {
      if (access(d.c_str(), F_OK) == 0) {
        expanded.push_back(d);
        continue;
      }
      size_t before = expanded.size();
      for (const char *c : {"px", "nx", "py", "ny", "pz", "nz"})
        if (access((d + "." + c).c_str(), F_OK) == 0)
          expanded.push_back(d + "." + c);
      if (expanded.size() == before)
        expanded.push_back(d); /* libsd says it cannot be opened */
    }
    dumps = expanded;
    if (pair >= (long)dumps.size())
      die("--pair " + std::to_string(pair) + ": only " + std::to_string(dumps.size()) +
              " dump(s) given",
          2);
  }
  std::vector<sd_tree_t *> trees;
  for (const std::string &d : dumps) {
    std::string err;
    sd_tree_t *t = sdi::load_dump(d, err);
    if (!t)
      die(err);
    trees.push_back(t);
  }
  const sd_tree_t *tree = trees[(size_t)pair];
  if (camera)
    return camera_main(argc, argv, trees, (size_t)pair, dumps[(size_t)pair], pixels, co, info, png,
                       force_window, size_given ? vo.width : 0, size_given ? vo.height : 0);

  sdi::slice_spec spec;
  spec.naxes = (int)fixes.size();
  for (int i = 0; i < spec.naxes; i++) {
    spec.axis[i] = fixes[(size_t)i].axis;
    if (!resolve(fixes[(size_t)i], tree, spec.at[i]))
      die("bad --slice value '" + fixes[(size_t)i].value + "': want a number, 'mid', 'busy' or P%",
          2);
  }
  if (!vtu.empty() && spec.naxes != 1)
    die("--vtu writes 3D slices: fix one coordinate (--slice A=V), or use --vtp", 2);
  if (!vtp.empty() && spec.naxes != 2)
    die("--vtp writes 2D slices: fix two coordinates (--slice A=V,B=W), or use --vtu", 2);

  bool outputs = !png.empty() || !vtu.empty() || !vtp.empty() || !plots.empty() || info;
  bool window = force_window || !outputs;
  bool needs_x = window || !png.empty() || !plots.empty();
  Display *dpy = needs_x ? x_display(argv, argc, window, png, trees) : nullptr;
  if (std::getenv("SDINSPECT_NO_WINDOW"))
    window = false;

  sdi::slice sl;
  std::string err;
  if (!sdi::slice_tree(tree, spec, sl, err))
    die("--slice: " + err, 2);
  {
    char cap[600];
    std::string fixed;
    for (int i = 0; i < spec.naxes; i++) {
      char b[80];
      std::snprintf(b, sizeof b, "%sx%d = %.6g", i ? ", " : "", spec.axis[i], spec.at[i]);
      fixed += b;
    }
    std::snprintf(cap, sizeof cap, "%s   %s   %s   %zu leaves cut", dumps[(size_t)pair].c_str(),
                  fixed.c_str(), vo.cracks ? "crack view" : ("colour: " + vo.field).c_str(),
                  sl.cells.size());
    vo.caption = cap;
  }
  int status = 0;
  if (info) {
    sd_tree_stats_t st;
    sd_tree_stats(tree, &st);
    sd_crack_stats_t cs;
    sd_tree_cracks(tree, &cs);
    double sum = 0.0;
    size_t cracked = 0;
    for (const sdi::leaf_section &c : sl.cells)
      sum += c.measure, cracked += c.cracked ? 1 : 0;
    std::printf("tree %s: %d channels, %llu nodes, %llu leaves (%llu final, %llu cracked), "
                "max depth %d, %llu vertices\n",
                dumps[(size_t)pair].c_str(), sd_tree_params(tree)->channels,
                (unsigned long long)st.nodes, (unsigned long long)st.leaves,
                (unsigned long long)st.final_leaves, (unsigned long long)cs.cracked_leaves,
                st.max_level, (unsigned long long)st.vertices);
    const sd_tree_params_t *pr = sd_tree_params(tree);
    std::printf("domain");
    for (int j = 0; j < SD_DIM; j++)
      std::printf(" x%d [%.6g, %.6g]", j, pr->domain_lo[j], pr->domain_hi[j]);
    std::printf("; busy centre");
    for (int j = 0; j < SD_DIM; j++)
      std::printf(" %.6g", busy_centre(tree, j));
    std::printf("\n");
    std::printf("slice %dD: %zu leaves cut (%zu cracked), %zu hanging vertices, measure %.17g "
                "of %.17g (relative difference %.3g)\n",
                sl.dim, sl.cells.size(), cracked, sl.hanging.size(), sum, sl.box_measure,
                std::fabs(sum - sl.box_measure) / sl.box_measure);
  }
  if (!vtu.empty() && !sdi::slice_write(sl, vtu, ascii, err))
    die(err);
  if (!vtp.empty() && !sdi::slice_write(sl, vtp, ascii, err))
    die(err);
  if (!png.empty() && !sdi::slice_render_png(sl, vo, png, err))
    die(err);
  if (!plots.empty() && !sdi::tree_plots_png(tree, plots, vo.width, vo.height, err))
    die(err);
  if (window) {
    std::vector<const sd_tree_t *> ct(trees.begin(), trees.end());
    status = sdi::interact(ct, dumps, (int)pair, spec, vo);
  }
  for (sd_tree_t *t : trees)
    sd_tree_destroy(t);
  if (dpy)
    XCloseDisplay(dpy);
  return status;
}
