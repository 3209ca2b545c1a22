/* cli.c: sdray's option parser.
 *
 * A table of options drives both the parser and the option list in --help, so the two cannot
 * drift apart. Hand-written rather than getopt_long: that is a GNU extension (the build is
 * strict POSIX), and we want exact messages and full number checks.
 */
#include "cli.h"
#include "fileio.h"

#include <ctype.h>
#include <errno.h>
#include <math.h>
#include <stddef.h>
#include <stdlib.h>
#include <string.h>

/* ---- modes -------------------------------------------------------------------------------- */

/* ORDER sdr_mode_t */
static const char *const mode_names[] = {"march", "compatible", "on_demand", "none"};
#define N_MODES (sizeof mode_names / sizeof mode_names[0])

const char *
sdr_mode_name(sdr_mode_t mode)
{
  if ((unsigned)mode >= N_MODES)
    return "?";
  return mode_names[mode];
}

int
sdr_mode_parse(const char *name, sdr_mode_t *out)
{
  int i = sdr_name_lookup(mode_names, N_MODES, strcmp(name, "on-demand") == 0 ? "on_demand" : name);
  if (i < 0)
    return -1;
  *out = (sdr_mode_t)i;
  return 0;
}

/* ORDER sdr_index_t */
static const char *const index_names[] = {"sdtree", "kdtree"};
#define N_INDEXES (sizeof index_names / sizeof index_names[0])

const char *
sdr_index_name(sdr_index_t index)
{
  return (unsigned)index < N_INDEXES ? index_names[index] : "?";
}

/* ORDER sd_error_measure_t */
static const char *const error_names[] = {"spread", "barycenter", "surplus"};
#define N_ERRORS (sizeof error_names / sizeof error_names[0])

const char *
sdr_error_name(sd_error_measure_t e)
{
  return (unsigned)e < N_ERRORS ? error_names[e] : "?";
}

int
sdr_index_parse(const char *name, sdr_index_t *out)
{
  int i = sdr_name_lookup(index_names, N_INDEXES, name);
  if (i < 0)
    return -1;
  *out = (sdr_index_t)i;
  return 0;
}

/* ---- numbers ------------------------------------------------------------------------------ */

/* The whole of s is one decimal integer in [lo, hi]. Leading blanks (which strtol skips) are
 * refused too: "--width ' 5'" is more likely a quoting slip than intent. */
static int
parse_int(const char *opt, const char *s, long lo, long hi, int *out, char *err, size_t errlen)
{
  char *end;
  long v;
  if (*s == '\0' || isspace((unsigned char)*s)) {
    sdr_set_err(err, errlen, "%s: expected an integer, got '%s'", opt, s);
    return -1;
  }
  errno = 0;
  v = strtol(s, &end, 10);
  if (*end != '\0') {
    sdr_set_err(err, errlen, "%s: expected an integer, got '%s'", opt, s);
    return -1;
  }
  if (errno == ERANGE || v < lo || v > hi) {
    sdr_set_err(err, errlen, "%s: %s is out of range (%ld to %ld)", opt, s, lo, hi);
    return -1;
  }
  *out = (int)v;
  return 0;
}

/* The whole of s is one finite number with lo <= v <= hi (lo_open: lo < v). */
static int
parse_double(const char *opt, const char *s, double lo, int lo_open, double hi, double *out,
             char *err, size_t errlen)
{
  char *end;
  double v;
  if (*s == '\0' || isspace((unsigned char)*s)) {
    sdr_set_err(err, errlen, "%s: expected a number, got '%s'", opt, s);
    return -1;
  }
  errno = 0;
  v = strtod(s, &end);
  if (*end != '\0' || !isfinite(v)) {
    sdr_set_err(err, errlen, "%s: expected a finite number, got '%s'", opt, s);
    return -1;
  }
  if (errno == ERANGE || v > hi || (lo_open ? !(v > lo) : !(v >= lo))) {
    sdr_set_err(err, errlen, "%s: %s is out of range (%s %g, at most %g)", opt, s,
                lo_open ? "more than" : "at least", lo, hi);
    return -1;
  }
  *out = v;
  return 0;
}

/* ---- option handlers ---------------------------------------------------------------------- */

/* Each handler gets the option's name as written (for messages) and its value (NULL for a
 * flag); returns 0 or -1 with a message. */
typedef int (*opt_fn)(sdr_cli_t *c, const char *opt, const char *val, char *err, size_t errlen);

static int
opt_output(sdr_cli_t *c, const char *opt, const char *val, char *err, size_t errlen)
{
  if (*val == '\0') {
    sdr_set_err(err, errlen, "%s: empty file name", opt);
    return -1;
  }
  c->output = val;
  return 0;
}

static int
opt_format(sdr_cli_t *c, const char *opt, const char *val, char *err, size_t errlen)
{
  if (strcmp(val, "exr") == 0) {
    c->format = SDR_FORMAT_EXR;
  } else if (strcmp(val, "png") == 0) {
    c->format = SDR_FORMAT_PNG;
  } else {
    sdr_set_err(err, errlen, "%s: unknown format '%s' (exr or png)", opt, val);
    return -1;
  }
  c->has_format = 1;
  return 0;
}

static int
opt_bit_depth(sdr_cli_t *c, const char *opt, const char *val, char *err, size_t errlen)
{
  if (strcmp(val, "8") != 0 && strcmp(val, "16") != 0) {
    sdr_set_err(err, errlen, "%s: PNG bit depth must be 8 or 16, not '%s'", opt, val);
    return -1;
  }
  c->png_bit_depth = val[0] == '8' ? 8 : 16;
  return 0;
}

static int
opt_png16(sdr_cli_t *c, const char *opt, const char *val, char *err, size_t errlen)
{
  (void)opt, (void)val, (void)err, (void)errlen;
  c->png_bit_depth = 16;
  return 0;
}

static int
opt_exr_compression(sdr_cli_t *c, const char *opt, const char *val, char *err, size_t errlen)
{
  if (sdr_exr_compression_parse(val, &c->exr_compression) != 0) {
    sdr_set_err(err, errlen, "%s: unknown EXR compression '%s' (none, rle, zips, zip, piz)", opt,
                val);
    return -1;
  }
  c->has_exr_compression = 1;
  return 0;
}

/* WxH, e.g. 320x240 */
static int
opt_size(sdr_cli_t *c, const char *opt, const char *val, char *err, size_t errlen)
{
  const char *x = strchr(val, 'x');
  char w[32];
  size_t n;
  if (x == NULL || (n = (size_t)(x - val)) == 0 || n >= sizeof w || x[1] == '\0') {
    sdr_set_err(err, errlen, "%s: expected WIDTHxHEIGHT (e.g. 320x240), got '%s'", opt, val);
    return -1;
  }
  memcpy(w, val, n);
  w[n] = '\0';
  c->has_width = c->has_height = 1;
  if (parse_int(opt, w, 1, SDR_CLI_MAX_SIDE, &c->width, err, errlen) != 0)
    return -1;
  return parse_int(opt, x + 1, 1, SDR_CLI_MAX_SIDE, &c->height, err, errlen);
}

static int
opt_rays(sdr_cli_t *c, const char *opt, const char *val, char *err, size_t errlen)
{
  int k;
  if (parse_int(opt, val, 1, SDR_CLI_MAX_RAYS, &c->rays, err, errlen) != 0)
    return -1;
  /* the rays of a pixel sit on a k x k stratified grid */
  for (k = 1; k * k < c->rays; k++)
    ;
  if (k * k != c->rays) {
    sdr_set_err(err, errlen, "%s: %d is not a perfect square (1, 4, 9, 16, ...)", opt, c->rays);
    return -1;
  }
  c->has_rays = 1;
  return 0;
}

static int
opt_mode(sdr_cli_t *c, const char *opt, const char *val, char *err, size_t errlen)
{
  if (sdr_mode_parse(val, &c->mode) != 0) {
    sdr_set_err(err, errlen, "%s: unknown mode '%s' (march, compatible, on_demand, none)", opt,
                val);
    return -1;
  }
  c->has_mode = 1;
  return 0;
}

/* a file name option: not empty */
static int
opt_path(const char *opt, const char *val, const char **to, char *err, size_t errlen)
{
  if (*val == '\0') {
    sdr_set_err(err, errlen, "%s: empty file name", opt);
    return -1;
  }
  *to = val;
  return 0;
}

static int
opt_reference(sdr_cli_t *c, const char *opt, const char *val, char *err, size_t errlen)
{
  return opt_path(opt, val, &c->reference, err, errlen);
}

static int
opt_save_tree(sdr_cli_t *c, const char *opt, const char *val, char *err, size_t errlen)
{
  return opt_path(opt, val, &c->save_tree, err, errlen);
}

static int
opt_load_tree(sdr_cli_t *c, const char *opt, const char *val, char *err, size_t errlen)
{
  return opt_path(opt, val, &c->load_tree, err, errlen);
}

static int
opt_dump_tree(sdr_cli_t *c, const char *opt, const char *val, char *err, size_t errlen)
{
  return opt_path(opt, val, &c->dump_tree, err, errlen);
}

/* DX,DY,DZ into v[3] */
static int
parse_vec3(const char *opt, const char *val, double v[3], char *err, size_t errlen)
{
  const char *p = val;
  int k;
  for (k = 0; k < 3; k++) {
    char part[64];
    const char *e = k < 2 ? strchr(p, ',') : p + strlen(p);
    size_t n;
    if (e == NULL || (n = (size_t)(e - p)) == 0 || n >= sizeof part) {
      sdr_set_err(err, errlen, "%s: expected DX,DY,DZ (e.g. 0.5,0,0), got '%s'", opt, val);
      return -1;
    }
    memcpy(part, p, n);
    part[n] = '\0';
    if (parse_double(opt, part, -1e6, 0, 1e6, &v[k], err, errlen) != 0)
      return -1;
    p = e + 1;
  }
  return 0;
}

static int
opt_camera_step(sdr_cli_t *c, const char *opt, const char *val, char *err, size_t errlen)
{
  c->has_camera_step = 1;
  return parse_vec3(opt, val, c->camera_step, err, errlen);
}

static int
opt_look_step(sdr_cli_t *c, const char *opt, const char *val, char *err, size_t errlen)
{
  c->has_look_step = 1;
  return parse_vec3(opt, val, c->look_step, err, errlen);
}

/* n comma-separated finite numbers into v[] (within [lo, hi]) */
static int
parse_list(const char *opt, const char *val, int n, double lo, double hi, double *v,
           const char *form, char *err, size_t errlen)
{
  const char *p = val;
  int k;
  for (k = 0; k < n; k++) {
    char part[64];
    const char *e = k < n - 1 ? strchr(p, ',') : p + strlen(p);
    size_t len;
    if (e == NULL || (len = (size_t)(e - p)) == 0 || len >= sizeof part ||
        (k == n - 1 && strchr(p, ',') != NULL)) {
      sdr_set_err(err, errlen, "%s: expected %s, got '%s'", opt, form, val);
      return -1;
    }
    memcpy(part, p, len);
    part[len] = '\0';
    if (parse_double(opt, part, lo, 0, hi, &v[k], err, errlen) != 0)
      return -1;
    p = e + 1;
  }
  return 0;
}

static int
opt_region(sdr_cli_t *c, const char *opt, const char *val, char *err, size_t errlen)
{
  double v[4];
  int k;
  if (parse_list(opt, val, 4, 0, SDR_CLI_MAX_SIDE, v, "X0,Y0,X1,Y1 in pixels (e.g. 0,0,400,300)",
                 err, errlen) != 0)
    return -1;
  for (k = 0; k < 4; k++) {
    if (v[k] != floor(v[k])) {
      sdr_set_err(err, errlen,
                  "%s: pixel bounds are integers, got '%s' (fractions: "
                  "--region-frac)",
                  opt, val);
      return -1;
    }
    c->region[k] = (int)v[k];
  }
  if (c->region[0] >= c->region[2] || c->region[1] >= c->region[3]) {
    sdr_set_err(err, errlen,
                "%s: the region %s is empty (X0 < X1 and Y0 < Y1: X1, Y1 are "
                "excluded)",
                opt, val);
    return -1;
  }
  c->has_region = 1;
  return 0;
}

static int
opt_region_frac(sdr_cli_t *c, const char *opt, const char *val, char *err, size_t errlen)
{
  if (parse_list(opt, val, 4, 0.0, 1.0, c->region_frac, "X0,Y0,X1,Y1 in [0,1] (e.g. 0,0,0.5,0.5)",
                 err, errlen) != 0)
    return -1;
  if (!(c->region_frac[0] < c->region_frac[2]) || !(c->region_frac[1] < c->region_frac[3])) {
    sdr_set_err(err, errlen, "%s: the region %s is empty (X0 < X1 and Y0 < Y1)", opt, val);
    return -1;
  }
  c->has_region_frac = 1;
  return 0;
}

/* --frames N (frames 1 to N) or A-B (frames A to B of the sequence) */
static int
opt_frames(sdr_cli_t *c, const char *opt, const char *val, char *err, size_t errlen)
{
  const char *dash = strchr(val, '-');
  char a[32];
  size_t n;
  if (dash == NULL) {
    if (parse_int(opt, val, 1, SDR_CLI_MAX_FRAMES, &c->frames, err, errlen) != 0)
      return -1;
    c->frame_first = 1;
    c->frame_last = c->frames;
    c->has_frames = 1;
    return 0;
  }
  if ((n = (size_t)(dash - val)) == 0 || n >= sizeof a || dash[1] == '\0') {
    sdr_set_err(err, errlen, "%s: expected N or FIRST-LAST (e.g. 1-24), got '%s'", opt, val);
    return -1;
  }
  memcpy(a, val, n);
  a[n] = '\0';
  if (parse_int(opt, a, 0, SDR_CLI_MAX_FRAME, &c->frame_first, err, errlen) != 0 ||
      parse_int(opt, dash + 1, 0, SDR_CLI_MAX_FRAME, &c->frame_last, err, errlen) != 0)
    return -1;
  if (c->frame_last < c->frame_first) {
    sdr_set_err(err, errlen, "%s: the last frame comes before the first in '%s'", opt, val);
    return -1;
  }
  if (c->frame_last - c->frame_first >= SDR_CLI_MAX_FRAMES) {
    sdr_set_err(err, errlen, "%s: '%s' is more than %d frames in one run", opt, val,
                SDR_CLI_MAX_FRAMES);
    return -1;
  }
  c->frames = c->frame_last - c->frame_first + 1;
  c->has_frames = 1;
  return 0;
}

static int
opt_line_space(sdr_cli_t *c, const char *opt, const char *val, char *err, size_t errlen)
{
  static const char *const names[] = {"eye", "box"}; /* ORDER sdr_line_space_t */
  int i = sdr_name_lookup(names, sizeof names / sizeof names[0], val);
  if (i >= 0) {
    c->line_space = i;
    c->has_line_space = 1;
    return 0;
  }
  sdr_set_err(err, errlen, "%s: unknown line space '%s' (eye, box)", opt, val);
  return -1;
}

static int
opt_error(sdr_cli_t *c, const char *opt, const char *val, char *err, size_t errlen)
{
  int i = sdr_name_lookup(error_names, N_ERRORS, val);
  if (i >= 0) {
    c->error_measure = i;
    c->has_error_measure = 1;
    return 0;
  }
  sdr_set_err(err, errlen, "%s: unknown error measure '%s' (spread, barycenter, surplus)", opt,
              val);
  return -1;
}

static int
opt_distance(sdr_cli_t *c, const char *opt, const char *val, char *err, size_t errlen)
{
  static const char *const names[] = {"max", "euclidean", "sum"}; /* ORDER sd_distance_t */
  int i = sdr_name_lookup(names, sizeof names / sizeof names[0], val);
  if (i >= 0) {
    c->distance = i;
    c->has_distance = 1;
    return 0;
  }
  sdr_set_err(err, errlen, "%s: unknown distance '%s' (max, euclidean, sum)", opt, val);
  return -1;
}

static int
opt_index(sdr_cli_t *c, const char *opt, const char *val, char *err, size_t errlen)
{
  if (sdr_index_parse(val, &c->index) != 0) {
    sdr_set_err(err, errlen, "%s: unknown index '%s' (sdtree, kdtree)", opt, val);
    return -1;
  }
  return 0;
}

static int
opt_stats(sdr_cli_t *c, const char *opt, const char *val, char *err, size_t errlen)
{
  if (val != NULL && *val == '\0') {
    sdr_set_err(err, errlen, "%s: empty file name", opt);
    return -1;
  }
  c->stats = 1;
  c->stats_path = val;
  return 0;
}

/* ---- the option table --------------------------------------------------------------------- */

typedef enum arg_kind {
  ARG_NONE,     /* a flag */
  ARG_REQUIRED, /* --name VALUE, --name=VALUE, -x VALUE, -xVALUE */
  ARG_OPTIONAL  /* --name or --name=VALUE only (a following word is not taken) */
} arg_kind_t;

typedef enum val_kind {
  VAL_CUSTOM, /* fn handles the value */
  VAL_FLAG,   /* sets the int at `at` to 1 */
  VAL_INT,    /* an integer in [lo, hi] into the int at `at`; sets the int at `has` */
  VAL_REAL    /* a finite number in [lo, hi] (lo excluded if lo_open) into the double at `at` */
} val_kind_t;

typedef struct opt_def {
  const char *name; /* long name without "--" */
  char short_name;  /* 0 = none */
  arg_kind_t arg;
  const char *metavar;
  val_kind_t kind;
  opt_fn fn;
  size_t at, has; /* offsets into sdr_cli_t */
  double lo, hi;
  int lo_open;
  const char *help;
} opt_def_t;

#define CUSTOM(fn) VAL_CUSTOM, fn, 0, 0, 0, 0, 0
#define FLAG(f) VAL_FLAG, NULL, offsetof(sdr_cli_t, f), 0, 0, 0, 0
#define INT(f, lo, hi)                                                                             \
  VAL_INT, NULL, offsetof(sdr_cli_t, f), offsetof(sdr_cli_t, has_##f), lo, hi, 0
#define REAL(f, lo, open, hi)                                                                      \
  VAL_REAL, NULL, offsetof(sdr_cli_t, f), offsetof(sdr_cli_t, has_##f), lo, hi, open

static const opt_def_t options[] = {
    {"output", 'o', ARG_REQUIRED, "FILE", CUSTOM(opt_output),
     "write the image to FILE (.exr or .png; '-' = stdout). Default: EXR to"
     " stdout, which must not be a terminal"},
    {"format", 'f', ARG_REQUIRED, "exr|png", CUSTOM(opt_format),
     "image format; needed for PNG on stdout, else taken from -o's extension"},
    {"bit-depth", 0, ARG_REQUIRED, "8|16", CUSTOM(opt_bit_depth), "PNG bit depth (default 8)"},
    {"png16", 0, ARG_NONE, NULL, CUSTOM(opt_png16), "the same as --bit-depth 16"},
    {"exr-compression", 0, ARG_REQUIRED, "NAME", CUSTOM(opt_exr_compression),
     "none, rle, zips, zip (default) or piz"},
    {"width", 'W', ARG_REQUIRED, "N", INT(width, 1, SDR_CLI_MAX_SIDE),
     "image width in pixels (scene: width)"},
    {"height", 'H', ARG_REQUIRED, "N", INT(height, 1, SDR_CLI_MAX_SIDE),
     "image height in pixels (scene: height)"},
    {"size", 's', ARG_REQUIRED, "WxH", CUSTOM(opt_size), "width and height at once, e.g. 320x240"},
    {"rays", 'r', ARG_REQUIRED, "N", CUSTOM(opt_rays),
     "rays per pixel, a perfect square: 1, 4, 9 (3x3 stratified), ..."},
    {"threads", 't', ARG_REQUIRED, "N", INT(threads, 0, SDR_CLI_MAX_THREADS),
     "render threads; 0 = all cores (default). The image does not depend on it"},
    {"mode", 'm', ARG_REQUIRED, "MODE", CUSTOM(opt_mode),
     "march (every ray marched), compatible, on_demand (also on-demand), none"
     " (the sd-tree modes: rendering by interpolation)"},
    {"tolerance", 0, ARG_REQUIRED, "T", REAL(tolerance, 0.0, 1, 255.0),
     "interpolation accuracy in steps of 8-bit sRGB (default 2; scene: tolerance): on demand a "
     "leaf interpolates while the pixel its newest vertex line shows is within T/2 of what its "
     "parent predicted there and its vertex lines' pixels within 1.5 T of each other; in "
     "compatible mode while they are within T"},
    {"threshold", 0, ARG_REQUIRED, "X", REAL(threshold, 0.0, 1, 1e9),
     "expert: an absolute distance threshold of colour and opacity instead of --tolerance (> 0)"},
    {"min-rays", 0, ARG_REQUIRED, "N", REAL(min_rays, 0.0, 0, 1e9),
     "expert: the resolution limit: a leaf holding fewer of the camera's eye rays is not split and"
     " its rays are marched (default 8; 0 = off; scene: min_rays)"},
    {"max-rays", 0, ARG_REQUIRED, "N", REAL(max_rays, 0.0, 0, 1e12),
     "expert: no leaf holding more of the camera's eye rays answers; it is split (default 512; "
     "0 = off)"},
    {"budget", 0, ARG_REQUIRED, "F", REAL(budget, 0.0, 0, 1e6),
     "expert: samples per eye ray a region of line space may spend before it stops refining and "
     "marches (default 0.02; 0 = no budget)"},
    {"light-guard", 0, ARG_REQUIRED, "F", REAL(light_guard, 0.0, 0, 1e6),
     "expert: a leaf whose lines pass through a point or spot light inside the media, or within F"
     " times the leaf's width of it, is split down to the resolution limit (default 1; 0 = off)"},
    {"paper", 0, ARG_NONE, NULL, FLAG(paper),
     "the paper's method as published: the absolute --threshold (default 0.015) with the vertex "
     "spread, lines named by the media box's faces, no resolution limit, no sample budget, no "
     "largest leaf, no parent check (the benchmarks of its tables use it)"},
    {"line-space", 0, ARG_REQUIRED, "eye|box", CUSTOM(opt_line_space),
     "expert: name lines by planes through the eye (default: trees for this viewpoint) or by the "
     "media box's faces (the paper's: trees that serve every eye outside the box)"},
    {"depth", 0, ARG_REQUIRED, "N", INT(depth, 1, SDR_CLI_MAX_DEPTH),
     "expert: sd-tree depth constraint (1-51, default 48)"},
    {"cache-mb", 0, ARG_REQUIRED, "X", REAL(cache_mb, 0.0, 0, 1e9),
     "sd-tree cache budget of each tree in MiB (0 = unbounded, the default; mode compatible: "
     "1.5 KiB per eye ray, 16 to 4096 and at most an eighth of the memory, unless given)"},
    {"passes", 0, ARG_REQUIRED, "N", INT(passes, 1, SDR_CLI_MAX_PASSES), "on-demand passes (1-3)"},
    {"weight-color", 0, ARG_REQUIRED, "X", REAL(weight_color, 0.0, 0, 1e6),
     "expert: weight of colour in the absolute distance of --threshold (default 1)"},
    {"weight-opacity", 0, ARG_REQUIRED, "X", REAL(weight_opacity, 0.0, 0, 1e6),
     "expert: weight of opacity in the absolute distance of --threshold (default 1)"},
    {"error", 0, ARG_REQUIRED, "spread|surplus|barycenter", CUSTOM(opt_error),
     "expert: a leaf's error e(S): the surplus of the sample that made it, bounded below by the "
     "spread over --spread-factor (surplus, the default on demand), the largest difference "
     "between its vertices (spread, the paper's; the default in compatible mode and for the "
     "kd-tree), or the error at its barycentre (a sample more per leaf)"},
    {"spread-factor", 0, ARG_REQUIRED, "K", REAL(spread_factor, 0.0, 0, 1e6),
     "expert: with --error surplus, a leaf's vertices may differ by at most K times what its "
     "surplus may (default 3; 0 = the surplus alone)"},
    {"distance", 0, ARG_REQUIRED, "max|euclidean|sum", CUSTOM(opt_distance),
     "expert: how the absolute distance of --threshold combines the weighted channels (default "
     "max)"},
    {"index", 0, ARG_REQUIRED, "sdtree|kdtree", CUSTOM(opt_index),
     "the index over line space of the interpolation modes: sdtree (default) or kdtree (the "
     "paper's Figure 2 baseline: cracks between cells; modes on_demand and none only, no "
     "--cache-mb, --dump, --save-tree, --load-tree)"},
    {"compare", 0, ARG_NONE, NULL, FLAG(compare),
     "sd-tree modes: march every interpolated ray too and report per-ray errors in --stats"},
    {"reference", 0, ARG_REQUIRED, "FILE", CUSTOM(opt_reference),
     "print the pixel error of the render against a marched image FILE (EXR or PNG)"},
    {"save-tree", 0, ARG_REQUIRED, "PREFIX", CUSTOM(opt_save_tree),
     "sd-tree modes: save the trees to PREFIX.px .. PREFIX.nz after the render"},
    {"load-tree", 0, ARG_REQUIRED, "PREFIX", CUSTOM(opt_load_tree),
     "sd-tree modes: start from the trees saved with --save-tree PREFIX (same smoke)"},
    {"dump", 0, ARG_REQUIRED, "FILE", CUSTOM(opt_dump_tree),
     "sd-tree modes: write the busiest tree with per-leaf errors (--compare), and FILE.pixels "
     "(which leaf answered each pixel), for sdinspect"},
    {"region", 0, ARG_REQUIRED, "X0,Y0,X1,Y1", CUSTOM(opt_region),
     "render only the pixels X0 <= x < X1, Y0 <= y < Y1 (0,0 is the top left): EXR keeps the "
     "whole image as its display window, PNG holds the crop; sdray-merge assembles crops"},
    {"region-frac", 0, ARG_REQUIRED, "X0,Y0,X1,Y1", CUSTOM(opt_region_frac),
     "the same in fractions of the width and height, as POV-Ray's +SC +SR +EC +ER (pixel "
     "floor(f*size))"},
    {"frames", 0, ARG_REQUIRED, "N|A-B", CUSTOM(opt_frames),
     "render frames A to B of an animation (N: 1 to N), re-reading the scene at each frame's "
     "clock; images OUT<frame>.ext as POV-Ray names them; the sd-tree kept across frames"},
    {"initial-frame", 0, ARG_REQUIRED, "N", INT(initial_frame, 0, SDR_CLI_MAX_FRAME),
     "the first frame of the whole sequence (default 1; POV-Ray's Initial_Frame)"},
    {"final-frame", 0, ARG_REQUIRED, "N", INT(final_frame, 0, SDR_CLI_MAX_FRAME),
     "the last frame of the whole sequence (default: the last of --frames)"},
    {"initial-clock", 0, ARG_REQUIRED, "X", REAL(initial_clock, -1e9, 0, 1e9),
     "the clock at the initial frame (default 0)"},
    {"final-clock", 0, ARG_REQUIRED, "X", REAL(final_clock, -1e9, 0, 1e9),
     "the clock at the final frame (default 1)"},
    {"cyclic", 0, ARG_NONE, NULL, FLAG(cyclic),
     "a cyclic animation: the final clock is one frame after the final frame (POV-Ray's +KC)"},
    {"clock", 0, ARG_REQUIRED, "X", REAL(clock, -1e9, 0, 1e9),
     "render one still image with the scene's clock at X (POV-Ray's +K)"},
    {"camera-step", 0, ARG_REQUIRED, "DX,DY,DZ", CUSTOM(opt_camera_step),
     "with --frames: move the camera location and look_at by this much per frame after the "
     "initial one"},
    {"look-step", 0, ARG_REQUIRED, "DX,DY,DZ", CUSTOM(opt_look_step),
     "with --frames: move look_at alone by this much per frame (a pan: the same eye point)"},
    {"quiet", 'q', ARG_NONE, NULL, FLAG(quiet), "no progress bar"},
    {"progress", 0, ARG_NONE, NULL, FLAG(progress),
     "a progress bar even when stderr is not a terminal"},
    {"stats", 0, ARG_OPTIONAL, "FILE", CUSTOM(opt_stats),
     "print a JSON summary of the render to stderr, or to FILE with --stats=FILE"},
    {"dump-scene", 0, ARG_NONE, NULL, FLAG(dump_scene),
     "print the parsed scene (with the options applied) to stdout and exit"},
    {"help", 'h', ARG_NONE, NULL, FLAG(help), "this help"},
    {"version", 'V', ARG_NONE, NULL, FLAG(version), "print the version"},
};
#define N_OPTIONS (sizeof options / sizeof options[0])

static const opt_def_t *
find_long(const char *name, size_t len)
{
  size_t i;
  for (i = 0; i < N_OPTIONS; i++)
    if (strlen(options[i].name) == len && strncmp(options[i].name, name, len) == 0)
      return &options[i];
  return NULL;
}

static const opt_def_t *
find_short(char c)
{
  size_t i;
  for (i = 0; i < N_OPTIONS; i++)
    if (options[i].short_name == c)
      return &options[i];
  return NULL;
}

/* ---- parsing ------------------------------------------------------------------------------ */

static void
cli_init(sdr_cli_t *c)
{
  memset(c, 0, sizeof *c);
  c->format = SDR_FORMAT_EXR;
  c->exr_compression = SDR_EXR_ZIP;
  c->mode = SDR_MODE_ON_DEMAND;
  c->index = SDR_INDEX_SDTREE;
}

/* One option at argv[*i]; advances *i past a separate value. */
static int
parse_option(int argc, char *const argv[], int *i, sdr_cli_t *c, char *err, size_t errlen)
{
  const char *arg = argv[*i], *val = NULL;
  const opt_def_t *d;
  char shown[64];

  if (arg[1] == '-') { /* --name, --name=value */
    const char *name = arg + 2, *eq = strchr(name, '=');
    size_t len = eq != NULL ? (size_t)(eq - name) : strlen(name);
    d = find_long(name, len);
    snprintf(shown, sizeof shown, "--%.*s", (int)(len < 40 ? len : 40), name);
    if (d == NULL) {
      sdr_set_err(err, errlen, "unknown option '%s' (see --help)", shown);
      return -1;
    }
    if (eq != NULL) {
      if (d->arg == ARG_NONE) {
        sdr_set_err(err, errlen, "%s takes no value", shown);
        return -1;
      }
      val = eq + 1;
    } else if (d->arg == ARG_REQUIRED) {
      if (*i + 1 >= argc) {
        sdr_set_err(err, errlen, "%s needs a value (%s)", shown, d->metavar);
        return -1;
      }
      val = argv[++*i];
    }
  } else { /* -x, -x value, -xvalue */
    d = find_short(arg[1]);
    snprintf(shown, sizeof shown, "-%c", arg[1]);
    if (d == NULL) {
      sdr_set_err(err, errlen, "unknown option '%s' (see --help)", shown);
      return -1;
    }
    if (d->arg == ARG_NONE) {
      if (arg[2] != '\0') {
        sdr_set_err(err, errlen, "%s takes no value (short options cannot be combined): '%s'",
                    shown, arg);
        return -1;
      }
    } else if (arg[2] != '\0') {
      val = arg + 2;
    } else {
      if (*i + 1 >= argc) {
        sdr_set_err(err, errlen, "%s needs a value (%s)", shown, d->metavar);
        return -1;
      }
      val = argv[++*i];
    }
  }
  switch (d->kind) {
  case VAL_FLAG: *(int *)((char *)c + d->at) = 1; return 0;
  case VAL_INT:
    *(int *)((char *)c + d->has) = 1;
    return parse_int(shown, val, (long)d->lo, (long)d->hi, (int *)((char *)c + d->at), err, errlen);
  case VAL_REAL:
    *(int *)((char *)c + d->has) = 1;
    return parse_double(shown, val, d->lo, d->lo_open, d->hi, (double *)((char *)c + d->at), err,
                        errlen);
  case VAL_CUSTOM: break;
  }
  return d->fn(c, shown, val, err, errlen);
}

int
sdr_cli_check_animation(const sdr_cli_t *c, char *err, size_t errlen)
{
  int seq = c->has_initial_frame || c->has_final_frame || c->has_initial_clock ||
            c->has_final_clock || c->cyclic;
  int first = c->has_initial_frame ? c->initial_frame : 1;
  int last = c->has_final_frame ? c->final_frame : c->has_frames ? c->frame_last : first;
  if (c->has_region && c->has_region_frac) {
    sdr_set_err(err, errlen, "--region and --region-frac contradict each other");
    return -1;
  }
  if (c->has_clock && (c->has_frames || seq)) {
    sdr_set_err(err, errlen,
                "--clock renders one still image: it does not go with --frames, "
                "--initial-frame, --final-frame, --initial-clock, --final-clock, "
                "--cyclic");
    return -1;
  }
  if ((c->has_camera_step || c->has_look_step) && !c->has_frames) {
    sdr_set_err(err, errlen,
                "--camera-step and --look-step move the camera per frame: give "
                "--frames");
    return -1;
  }
  if (seq && !c->has_frames) {
    sdr_set_err(err, errlen,
                "the sequence options (--initial-frame, --final-frame, "
                "--initial-clock, --final-clock, --cyclic) need --frames");
    return -1;
  }
  if (!c->has_frames)
    return 0;
  if (!c->has_initial_frame && c->frame_first < first)
    first = c->frame_first; /* --frames 0-9 alone: the sequence is 0-9 */
  if (last < first) {
    sdr_set_err(err, errlen, "the final frame %d comes before the initial frame %d", last, first);
    return -1;
  }
  if (c->frame_first < first || c->frame_last > last) {
    sdr_set_err(err, errlen,
                "--frames %d-%d is not inside the sequence %d-%d (--initial-frame, "
                "--final-frame)",
                c->frame_first, c->frame_last, first, last);
    return -1;
  }
  return 0;
}

int
sdr_cli_parse(int argc, char *const argv[], sdr_cli_t *c, char *err, size_t errlen)
{
  int i, only_files = 0;
  cli_init(c);
  for (i = 1; i < argc; i++) {
    const char *arg = argv[i];
    if (!only_files && strcmp(arg, "--") == 0) {
      only_files = 1;
      continue;
    }
    if (!only_files && arg[0] == '-' && arg[1] != '\0') {
      if (parse_option(argc, argv, &i, c, err, errlen) != 0)
        return SDR_EXIT_USAGE;
      if (c->help || c->version)
        return SDR_EXIT_OK;
      continue;
    }
    if (c->scene_path != NULL) {
      sdr_set_err(err, errlen, "one scene file only, got '%s' and '%s'", c->scene_path, arg);
      return SDR_EXIT_USAGE;
    }
    c->scene_path = arg;
  }
  if (c->scene_path == NULL) {
    sdr_set_err(err, errlen, "no scene file given (usage: sdray [options] scene.sds; see --help)");
    return SDR_EXIT_USAGE;
  }
  if (c->quiet && c->progress) {
    sdr_set_err(err, errlen, "--quiet and --progress contradict each other");
    return SDR_EXIT_USAGE;
  }
  if (c->paper && c->has_tolerance) {
    sdr_set_err(err, errlen, "--paper uses the absolute --threshold, not --tolerance");
    return SDR_EXIT_USAGE;
  }
  if (c->has_tolerance && c->has_threshold) {
    sdr_set_err(err, errlen,
                "--tolerance (error on the screen) and --threshold (absolute error) are two ways "
                "to set the same thing: give one");
    return SDR_EXIT_USAGE;
  }
  if (sdr_cli_check_animation(c, err, errlen) != 0)
    return SDR_EXIT_USAGE;
  return SDR_EXIT_OK;
}

void
sdr_cli_apply(const sdr_cli_t *c, sdr_settings_t *s)
{
  if (c->has_width)
    s->width = c->width;
  if (c->has_height)
    s->height = c->height;
  if (c->has_rays)
    s->rays_per_pixel = c->rays;
  if (c->has_threads)
    s->threads = c->threads;
  if (c->has_mode)
    s->mode = c->mode;
  if (c->has_threshold) {
    s->threshold = c->threshold;
    s->tolerance = 0.0; /* an absolute threshold replaces the display tolerance */
  }
  if (c->has_tolerance)
    s->tolerance = c->tolerance;
  if (c->has_min_rays)
    s->min_rays = c->min_rays;
  if (c->has_max_rays)
    s->max_rays = c->max_rays;
  if (c->has_budget)
    s->budget = c->budget;
  if (c->has_weight_color)
    s->weight_color = c->weight_color;
  if (c->has_weight_opacity)
    s->weight_opacity = c->weight_opacity;
  if (c->has_depth)
    s->depth = c->depth;
  if (c->has_cache_mb) {
    s->cache_mb = c->cache_mb;
    s->cache_mb_set = 1;
  }
  if (c->has_passes)
    s->passes = c->passes;
}

int
sdr_cli_write_opts(const sdr_cli_t *c, sdr_write_opts_t *o, char *err, size_t errlen)
{
  int to_stdout = c->output == NULL || strcmp(c->output, "-") == 0;
  sdr_image_format_t by_name;

  sdr_write_opts_init(o);
  if (!to_stdout && sdr_image_format_from_path(c->output, &by_name) == 0) {
    if (c->has_format && c->format != by_name) {
      sdr_set_err(err, errlen, "--format %s contradicts the output name '%s'",
                  sdr_image_format_name(c->format), c->output);
      return SDR_EXIT_USAGE;
    }
    o->format = by_name;
  } else if (c->has_format) {
    o->format = c->format;
  } else if (!to_stdout) {
    sdr_set_err(err, errlen,
                "cannot tell the image format of '%s' from its extension (use .exr or .png, "
                "or --format)",
                c->output);
    return SDR_EXIT_USAGE;
  }
  if (c->png_bit_depth != 0 && o->format != SDR_FORMAT_PNG) {
    sdr_set_err(err, errlen, "--bit-depth/--png16 apply to PNG output only (the output is EXR)");
    return SDR_EXIT_USAGE;
  }
  if (c->has_exr_compression && o->format != SDR_FORMAT_EXR) {
    sdr_set_err(err, errlen, "--exr-compression applies to EXR output only (the output is PNG)");
    return SDR_EXIT_USAGE;
  }
  if (c->png_bit_depth != 0)
    o->png_bit_depth = c->png_bit_depth;
  o->exr_compression = c->exr_compression;
  return SDR_EXIT_OK;
}

/* ---- help --------------------------------------------------------------------------------- */

void
sdr_cli_usage(FILE *fp)
{
  size_t i;
  fputs("usage: sdray [options] scene.sds\n"
        "\n"
        "Renders a smoke scene (.sds): by interpolation in sd-trees over the space of\n"
        "lines (the default, within --tolerance steps of 8-bit sRGB of the march), or by\n"
        "marching every ray (--mode march). The image goes to -o FILE, whose extension\n"
        "picks the format, or as EXR to stdout. EXR is linear half-float RGBA; PNG is\n"
        "sRGB-encoded RGBA. Options given here override the scene's render settings.\n"
        "Every output (image, frames, --stats=FILE, --dump, --save-tree) is written at\n"
        "the end, all or none, each through a temporary file renamed over it; only\n"
        "regular files are replaced: a device, FIFO or socket, or a link to one, is\n"
        "refused (use -o - and a redirection). Inputs must be regular files (the scene\n"
        "may also be a pipe).\n"
        "\n"
        "options:\n",
        fp);
  for (i = 0; i < N_OPTIONS; i++) {
    const opt_def_t *d = &options[i];
    char head[64];
    const char *h = d->help;
    size_t col;
    int n;
    if (d->short_name)
      n = snprintf(head, sizeof head, "  -%c, --%s", d->short_name, d->name);
    else
      n = snprintf(head, sizeof head, "      --%s", d->name);
    if (d->arg == ARG_REQUIRED)
      snprintf(head + n, sizeof head - (size_t)n, " %s", d->metavar);
    else if (d->arg == ARG_OPTIONAL)
      snprintf(head + n, sizeof head - (size_t)n, "[=%s]", d->metavar);
    fprintf(fp, "%-30s", head);
    col = 30;
    if (strlen(head) >= 30) {
      fprintf(fp, "\n%30s", "");
    }
    /* word-wrap the help text to 79 columns, continuation lines under its first line */
    while (*h) {
      size_t w = strcspn(h, " ");
      if (col > 30 && col + 1 + w > 79) {
        fprintf(fp, "\n%30s", "");
        col = 30;
      } else if (col > 30) {
        fputc(' ', fp);
        col++;
      }
      fwrite(h, 1, w, fp);
      col += w;
      h += w;
      while (*h == ' ')
        h++;
    }
    fputc('\n', fp);
  }
  fputs("\n"
        "Short options take their value as the next word or attached (-o out.png,\n"
        "-oout.png); they cannot be combined (-qt2 is an error). '--' ends the options.\n"
        "\n"
        "examples:\n"
        "  sdray -o warehouse.png scenes/warehouse.sds\n"
        "  sdray --mode march -o reference.png scenes/warehouse.sds\n"
        "  sdray --size 200x150 --rays 1 -o preview.exr scenes/warehouse.sds\n"
        "  sdray scenes/warehouse.sds > warehouse.exr      (EXR on stdout)\n"
        "  sdray --format png --png16 scene.sds | display -\n"
        "  sdray --stats=stats.json -q -o out.exr scene.sds\n"
        "  sdray --dump-scene scene.sds\n"
        "\n"
        "exit codes:\n"
        "  0  success\n"
        "  1  render or I/O failure, an output that is not a regular file (nothing is\n"
        "     written on failure)\n"
        "  2  usage error: bad option, value or output name; stdout is a terminal; an\n"
        "     option of the interpolating modes (--dump, --save-tree, --load-tree,\n"
        "     --frames, --camera-step, --look-step) in mode march\n"
        "  3  scene error: the scene cannot be read or parsed\n",
        fp);
}
