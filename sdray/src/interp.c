/* interp.c: rendering by interpolation in 6 sd-trees (or 6 kd-trees) over line space (see
 * interp.h). The render path is one; the index_* functions below are the only code that knows
 * which index answers. */
#include "interp.h"
#include "footprint.h"
#include "cli.h"
#include "fileio.h"
#include "pixmap.h"
#include "geometry.h"
#include "raymap.h"

#include <math.h>
#include <pthread.h>
#include <signal.h>
#include <errno.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include <sys/stat.h>
#include <time.h>

/* the vertex table (libsd's extended API): the memo of compatible mode's samples */
#include <sd/sd_verts.h>

/* One class's index: the sd-tree or the kd-tree (which one is the interp's o.index); NULL
 * until made. */
typedef struct index {
  sd_tree_t *sd;
  sd_kdtree_t *kd;
} index_t;

/* Per-thread counters, so that the per-ray bookkeeping takes no lock. Linked into the interp's
 * list on first use, summed by sdr_interp_stats. */
typedef struct tls {
  struct tls *next;
  index_t idx[SDR_RAYMAP_CLASSES];          /* this thread's copy of the index pointers */
  sd_tree_cursor_t cur[SDR_RAYMAP_CLASSES]; /* coherent queries: adjacent rays, same leaf */
  sd_kdtree_cursor_t kcur[SDR_RAYMAP_CLASSES];
  long long rays, interpolated, marched_depth, marched_not_final, marched_eye_inside;
  long long marched_clipped, marched_resolution, hanging, compared;
  long long memo_hits; /* samples answered from the memo (compatible) */
  uint64_t sampled;    /* samples taken (the smoke marched for a line) */
  double sample_seconds, query_seconds, march_seconds, compare_seconds;
  int untimed; /* queries since the last timed one */
  double ec_sum, ec_max, eo_sum, eo_max;
  int px, py, pray; /* the pixel and ray being rendered (ray_begin) */
} tls_t;

/* Largest colour error seen per leaf key (for the dump's aux), open addressing. */
typedef struct leaf_err {
  sd_key_t *keys;
  float *err;
  size_t cap, n;
} leaf_err_t;

/* The sample budget of the regions of one class's tree (see resolution_stop): open addressing
 * over the keys of the regions' nodes, under the class's region_lock. */
typedef struct region {
  sd_key_t key; /* SD_KEY_NONE: free */
  float rays;   /* the current camera's eye rays in the region */
  float spent;  /* samples its queries took since the camera was set */
  float credit; /* eye rays in its leaves that became final (it has shown it interpolates) */
} region_t;

typedef struct class_ctx {
  struct sdr_interp *ip;
  int cls;
  int region_level;  /* the regions are the nodes at this level (-1: no budget) */
  region_t *regions; /* table of cap slots (a power of two) */
  size_t cap, n;
  int full; /* the table could not grow: no more budgets (refine as without them) */
  pthread_mutex_t region_lock; /* the table: charged after queries, read by the predicate */
} class_ctx_t;

enum { PHASE_REFINE = 0, PHASE_FINAL = 1 };

/* At most this many container groups: POV-Ray media have at most 64 containers (povmedia.h). */
#define SDR_MAX_GROUPS 64

/* Samples of the display curve (display_step): 8-bit sRGB steps of linear values in [0, 1]. */
#define DISPLAY_TABLE 4096

struct sdr_interp {
  const sdr_renderer_t *r; /* samples come from this renderer (media, lights) */
  sdr_interp_opts_t o;
  sdr_raymap_t full;                    /* the media box */
  sdr_raymap_t map[SDR_RAYMAP_CLASSES]; /* per class: the box, or with the eye inside the part
                                        * of it ahead of the eye (see set_boxes) */
  int map_ok[SDR_RAYMAP_CLASSES];       /* 0: that part is empty (the eye is on its far face) */
  int boxes_set, eye_inside, from_eye;  /* how map[] was last set (set_boxes) */
  double eye[3];
  sdr_footprint_t fp[SDR_RAYMAP_CLASSES]; /* the current camera's rays per leaf, per class */
  sdr_camera_rays_t cam;                  /* the camera the footprints and trees were set for */
  int have_cam;
  int channels;                     /* smoke channels: 2 (grey) or 6 */
  int surf;                         /* index of the 3 surface channels (= channels) */
  int guard;                        /* guard channels after them: 0 or 4 (see tree_params) */
  int guard_at;                     /* index of the first guard channel */
  double guard_weight;              /* weight of a guard channel in the distance */
  double budget;                    /* opts.budget, 0 in compatible mode: the budgets depend
                                        * on the order of the queries, and a compatible image
                                        * must not */
  double tol;                       /* distance below which two points coincide */
  float display[DISPLAY_TABLE + 2]; /* display_step's table */
  index_t idx[SDR_RAYMAP_CLASSES];
  class_ctx_t ctx[SDR_RAYMAP_CLASSES];
  leaf_err_t leaf_err[SDR_RAYMAP_CLASSES];
  int phase, passes;
  double seconds, refine_seconds;
  sdr_pixmap_t pixmap; /* the last render's pixels (o.record_pixels) */
  /* Compatible mode: every frame's mesh is refined from the roots for that frame's rays (so a
   * frame never depends on the frames before it), and the samples of earlier frames' trees and
   * of loaded trees are kept here, by lattice key, to answer the sampling callback. */
  sd_verts_t *memo[SDR_RAYMAP_CLASSES];
  sdr_raymap_t memo_map[SDR_RAYMAP_CLASSES]; /* the line space of the memo's samples */
  const sdr_renderer_t *refined_for;         /* compatible: the renderer whose whole image the trees
                                        * were refined for; its crops skip the refine passes */
  pthread_mutex_t lock;                      /* idx[] creation, the tls list, leaf_err */
  pthread_key_t key;
  tls_t *tls_list;
  pthread_mutex_t fail_lock; /* fail, fail_msg */
  int fail;                  /* a smoke query failed: fail_msg says why (the first) */
  char fail_msg[512];
  /* POV-Ray media in containers whose bounding boxes do not meet: each group of containers
   * (those whose boxes meet, transitively) has a line space of its own over its own box, and
   * this interpolator only hands each ray's pieces to them (see groups_smoke); its own trees
   * stay unused. n_groups is 0 for one domain (this one). */
  int n_groups;
  struct sdr_interp **group;
  /* Compatible mode: the last refinement could not reach the conforming mesh (the cache budget
   * pruned it, or the passes ran out). Which leaves survived a prune depends on the order in
   * which the threads queried, so the final pass marches every ray: the image stays the same
   * for any thread count (the march's, for the rays meeting the media). */
  int unfinished;
  /* The positions of the lights inside the box that light the media (point and spot lights; see
   * near_lamp), set with the view. */
  double (*lamp)[3];
  size_t n_lamps;
};

/* Keep the first failure's message for the render's error (render.h's smoke_error). */
static void note_failure(sdr_interp_t *ip, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 2, 3)))
#endif
    ;
static void
note_failure(sdr_interp_t *ip, const char *fmt, ...)
{
  va_list ap;
  pthread_mutex_lock(&ip->fail_lock);
  if (!ip->fail) {
    ip->fail = 1;
    va_start(ap, fmt);
    vsnprintf(ip->fail_msg, sizeof ip->fail_msg, fmt, ap);
    va_end(ap);
  }
  pthread_mutex_unlock(&ip->fail_lock);
}

static void
interp_smoke_error(void *user, char *err, size_t errlen)
{
  sdr_interp_t *ip = user;
  int g;
  for (g = 0; g < ip->n_groups; g++)
    if (ip->group[g]->fail) {
      interp_smoke_error(ip->group[g], err, errlen);
      return;
    }
  pthread_mutex_lock(&ip->fail_lock);
  snprintf(err, errlen, "%s", ip->fail ? ip->fail_msg : "the interpolating smoke function failed");
  pthread_mutex_unlock(&ip->fail_lock);
}

/* One final-pass query in this many is timed for query_seconds (see interp_smoke). */
#define QUERY_TIMING_STRIDE 8

static double
now_seconds(void)
{
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

void
sdr_interp_opts_init(sdr_interp_opts_t *o)
{
  memset(o, 0, sizeof *o);
  o->index = SDR_INDEX_SDTREE;
  o->mode = SDR_MODE_ON_DEMAND;
  o->passes = 1;
  o->tolerance = SDR_DEFAULT_TOLERANCE;
  o->threshold = 0.015;
  o->min_rays = SDR_DEFAULT_MIN_RAYS;
  o->max_rays = SDR_DEFAULT_MAX_RAYS;
  o->budget = SDR_DEFAULT_BUDGET;
  o->budget_gain = SDR_DEFAULT_BUDGET_GAIN;
  o->budget_max = SDR_DEFAULT_BUDGET_MAX;
  o->parent_factor = SDR_DEFAULT_PARENT_FACTOR;
  o->light_guard = SDR_DEFAULT_LIGHT_GUARD;
  o->depth = SDR_DEFAULT_DEPTH;
  o->error_measure = SD_ERROR_SURPLUS;
  o->spread_factor = SDR_DEFAULT_SPREAD_FACTOR;
  o->distance = SD_DISTANCE_MAX;
  o->weight_color = 1.0;
  o->weight_opacity = 1.0;
  o->max_refine_passes = 16;
  o->min_extent = 1.0 / 16.0;
}

void
sdr_interp_opts_from_settings(sdr_interp_opts_t *o, const sdr_settings_t *s)
{
  o->mode = s->mode;
  o->passes = s->passes;
  o->tolerance = s->tolerance;
  o->threshold = s->threshold;
  o->min_rays = s->min_rays;
  o->max_rays = s->max_rays;
  o->budget = s->budget;
  o->depth = s->depth;
  o->weight_color = s->weight_color;
  o->weight_opacity = s->weight_opacity;
  o->cache_bytes = s->cache_mb > 0.0 ? (size_t)(s->cache_mb * 1048576.0) : 0;
  /* a conforming tree can need gigabytes where the smoke has sharp edges (every closure reaches
   * the depth constraint): compatible mode is bounded unless a budget (0 too) was given */
  if (!s->cache_mb_set && s->mode == SDR_MODE_COMPATIBLE)
    o->cache_bytes = sdr_compatible_default_bytes((double)s->width * s->height * s->rays_per_pixel);
}

size_t
sdr_compatible_default_bytes(double rays)
{
  const long pages = sysconf(_SC_PHYS_PAGES), page = sysconf(_SC_PAGESIZE);
  const double mib = 1048576.0;
  double b = rays * SDR_COMPATIBLE_BYTES_PER_RAY, cap = SDR_COMPATIBLE_MAX_MB * mib;
  if (pages > 0 && page > 0 && (double)pages * (double)page / SDR_COMPATIBLE_MEMORY_SHARE < cap)
    cap = (double)pages * (double)page / SDR_COMPATIBLE_MEMORY_SHARE;
  if (!(b <= cap))
    b = cap;
  if (b < SDR_COMPATIBLE_MIN_MB * mib)
    b = SDR_COMPATIBLE_MIN_MB * mib;
  return (size_t)b;
}

static tls_t *
get_tls(sdr_interp_t *ip)
{
  tls_t *t = pthread_getspecific(ip->key);
  int c;
  if (t)
    return t;
  t = calloc(1, sizeof *t);
  if (!t)
    return NULL;
  for (c = 0; c < SDR_RAYMAP_CLASSES; c++) {
    sd_tree_cursor_init(&t->cur[c]);
    sd_kdtree_cursor_init(&t->kcur[c]);
  }
  if (pthread_setspecific(ip->key, t) != 0) {
    free(t);
    return NULL;
  }
  pthread_mutex_lock(&ip->lock);
  t->next = ip->tls_list;
  ip->tls_list = t;
  pthread_mutex_unlock(&ip->lock);
  return t;
}

/* The memo's values for domain point x of class cls, or NULL. x is a lattice point mapped to the
 * domain as libsd maps it (lo + q / (SD_N / (hi - lo))); a point that does not map back exactly
 * is not looked up (it is sampled). Read-only during a render: safe from any thread. */
static const float *
memo_find(const sdr_interp_t *ip, int cls, const double x[SD_DIM])
{
  const sdr_raymap_t *m = &ip->memo_map[cls];
  sd_coord_t q[SD_DIM];
  int k;
  /* the same four numbers name another line when the view moved the line space (eye planes) */
  if (!ip->memo[cls] || memcmp(m, &ip->map[cls], sizeof *m) != 0)
    return NULL;
  for (k = 0; k < SD_DIM; k++) {
    double lo = m->dom_lo[cls][k], scale = (double)SD_N / (m->dom_hi[cls][k] - lo);
    double v = floor((x[k] - lo) * scale + 0.5);
    if (!(v >= 0.0 && v <= (double)SD_N) || lo + v / scale != x[k])
      return NULL;
    q[k] = (sd_coord_t)v;
  }
  return sd_verts_find(ip->memo[cls], sd_vertex_key(q));
}

/* The sampled function: the smoke over the whole segment of line x inside the box. */
static int
sample_line(void *user, const double x[SD_DIM], float *out)
{
  class_ctx_t *c = user;
  sdr_interp_t *ip = c->ip;
  sdr_vec3_t a, b;
  sdr_smoke_t sm;
  sdr_rgb_t surf;
  double t0 = now_seconds();
  tls_t *t = get_tls(ip);
  const float *kept;
  if (!t) {
    note_failure(ip, "out of memory for a render thread's counters");
    return -1;
  }
  if ((kept = memo_find(ip, c->cls, x)) != NULL) {
    memcpy(out, kept, (size_t)(ip->guard_at + ip->guard) * sizeof *out);
    t->memo_hits++;
    return 0;
  }
  memset(&sm, 0, sizeof sm);
  surf = sdr_renderer_scene(ip->r)->background;
  if (sdr_raymap_segment(&ip->map[c->cls], c->cls, x, &a, &b)) {
    sdr_vec3_t d;
    double len, t_hit;
    sdr_renderer_smoke(ip->r, a, b, &sm);
    /* what the line shows behind the box: the display distance weighs the smoke against it
     * (the absolute distance does not look at it, and its sample costs no surface query) */
    d.x = b.x - a.x, d.y = b.y - a.y, d.z = b.z - a.z;
    len = sqrt(d.x * d.x + d.y * d.y + d.z * d.z);
    if (len > 0.0 && ip->o.tolerance > 0.0) {
      d.x /= len, d.y /= len, d.z /= len;
      sdr_renderer_surface(ip->r, b, d, &t_hit, &surf);
    }
  }
  if (!isfinite(sm.color.r + sm.color.g + sm.color.b + sm.opacity.r + sm.opacity.g +
                sm.opacity.b)) {
    note_failure(ip,
                 "the smoke of line (%g, %g, %g, %g) of class %s is not a finite number: "
                 "the media's values overflow",
                 x[0], x[1], x[2], x[3], sdr_raymap_class_name(c->cls));
    return -1;
  }
  if (ip->channels == 2) {
    out[0] = (float)((sm.color.r + sm.color.g + sm.color.b) / 3.0);
    out[1] = (float)((sm.opacity.r + sm.opacity.g + sm.opacity.b) / 3.0);
  } else {
    out[0] = (float)sm.color.r, out[1] = (float)sm.color.g, out[2] = (float)sm.color.b;
    out[3] = (float)sm.opacity.r, out[4] = (float)sm.opacity.g, out[5] = (float)sm.opacity.b;
  }
  out[ip->surf] = (float)surf.r, out[ip->surf + 1] = (float)surf.g;
  out[ip->surf + 2] = (float)surf.b;
  if (ip->guard) {
    const sdr_raymap_t *m = &ip->map[c->cls];
    int k;
    for (k = 0; k < 4; k++)
      out[ip->guard_at + k] =
          (float)((x[k] - m->dom_lo[c->cls][k]) / (m->dom_hi[c->cls][k] - m->dom_lo[c->cls][k]));
  }
  t->sample_seconds += now_seconds() - t0;
  t->sampled++;
  return 0;
}

/* 8-bit sRGB steps of linear value v, as a PNG shows it (colour clamped to [0,1], sRGB curve,
 * x 255), but continued above 1 with the curve's slope there so that bright values of an EXR
 * still count: the unit of the display tolerance. */
static double
display_step(const sdr_interp_t *ip, double v)
{
  double f;
  int i;
  if (!(v > 0.0))
    return 0.0;
  if (v >= 1.0)
    return 255.0 + (v - 1.0) * (255.0 * 1.055 / 2.4);
  f = v * DISPLAY_TABLE;
  i = (int)f;
  return ip->display[i] + (f - i) * (ip->display[i + 1] - ip->display[i]);
}

static void
display_init(sdr_interp_t *ip)
{
  int i;
  for (i = 0; i <= DISPLAY_TABLE + 1; i++) {
    const double v = i >= DISPLAY_TABLE ? 1.0 : (double)i / DISPLAY_TABLE;
    ip->display[i] =
        (float)(255.0 * (v <= 0.0031308 ? 12.92 * v : 1.055 * pow(v, 1.0 / 2.4) - 0.055));
  }
}

/* The distance of two samples in what a viewer sees (the default; opts.tolerance): the largest,
 * over the three colour channels, of the difference in display steps of the pixel the two lines
 * would show, smoke colour + (1 - opacity) x background, with the background at either of the
 * two lines' surface colours (the darker is where a step is smallest, the brighter where opacity
 * matters most). So a difference in the smoke counts for what it changes on the screen: much
 * over black, little in bright smoke. The guard channels count as in tree_params. */
static double
display_distance(void *user, const float *a, const float *b, int channels)
{
  const sdr_interp_t *ip = user;
  const int grey = ip->channels == 2, op = grey ? 1 : 3;
  double d = 0.0;
  int k;
  (void)channels;
  for (k = 0; k < 3; k++) {
    const int c = grey ? 0 : k;
    const double ca = a[c], cb = b[c], ta = 1.0 - a[op + c], tb = 1.0 - b[op + c];
    const double sa = a[ip->surf + k], sb = b[ip->surf + k];
    const double lo = sa < sb ? sa : sb, hi = sa < sb ? sb : sa;
    const double e0 = fabs(display_step(ip, ca + ta * lo) - display_step(ip, cb + tb * lo));
    const double e1 = fabs(display_step(ip, ca + ta * hi) - display_step(ip, cb + tb * hi));
    if (e0 > d)
      d = e0;
    if (e1 > d)
      d = e1;
  }
  for (k = 0; k < ip->guard; k++) {
    const double e = ip->guard_weight * fabs((double)a[ip->guard_at + k] - b[ip->guard_at + k]);
    if (e > d)
      d = e;
  }
  return d;
}

/* The threshold the trees compare e(S) with: the display tolerance, or the absolute one. */
static double
tree_threshold(const sdr_interp_t *ip)
{
  if (!(ip->o.tolerance > 0.0))
    return ip->o.threshold;
  return ip->o.error_measure == SD_ERROR_SURPLUS ? SDR_SURPLUS_SHARE * ip->o.tolerance
                                                 : ip->o.tolerance;
}

/* The domain point of lattice point q of class cls's tree (libsd's map: lattice [0, SD_N]^4 onto
 * the tree's domain box). */
static void
lattice_to_line(const sdr_interp_t *ip, int cls, const sd_coord_t q[SD_DIM], double x[SD_DIM])
{
  const sdr_raymap_t *m = &ip->map[cls];
  int j;
  for (j = 0; j < SD_DIM; j++)
    x[j] = m->dom_lo[cls][j] + (double)q[j] / SD_N * (m->dom_hi[cls][j] - m->dom_lo[cls][j]);
}

/* The region of s (its ancestor at the class's region level) and its entry in the budget table,
 * made on first use. NULL when s is above the region level, or the table cannot grow. */
static region_t *
region_of(class_ctx_t *c, const sd_simplex_t *s)
{
  sd_simplex_t a = *s;
  sd_key_t key;
  size_t i;
  if (c->region_level < 0 || s->level <= c->region_level || c->full)
    return NULL;
  while (a.level > c->region_level)
    sd_simplex_parent(&a, &a);
  key = sd_simplex_key(&a);
  if (2 * (c->n + 1) > c->cap) {
    size_t nc = c->cap ? 2 * c->cap : 256, j;
    region_t *nr = malloc(nc * sizeof *nr);
    if (!nr) {
      c->full = 1; /* the budget is an economy, not a correctness matter */
      return NULL;
    }
    for (j = 0; j < nc; j++)
      nr[j].key = SD_KEY_NONE;
    for (j = 0; j < c->cap; j++)
      if (c->regions[j].key != SD_KEY_NONE) {
        size_t h = (size_t)((c->regions[j].key * 0x9E3779B97F4A7C15ull) >> 20) & (nc - 1);
        while (nr[h].key != SD_KEY_NONE)
          h = (h + 1) & (nc - 1);
        nr[h] = c->regions[j];
      }
    free(c->regions);
    c->regions = nr;
    c->cap = nc;
  }
  i = (size_t)((key * 0x9E3779B97F4A7C15ull) >> 20) & (c->cap - 1);
  while (c->regions[i].key != SD_KEY_NONE && c->regions[i].key != key)
    i = (i + 1) & (c->cap - 1);
  if (c->regions[i].key == SD_KEY_NONE) {
    sd_coord_t q[SD_CORNERS][SD_DIM];
    double v[SD_CORNERS][SD_DIM];
    int k;
    sd_simplex_vertices(&a, q);
    for (k = 0; k < SD_CORNERS; k++)
      lattice_to_line(c->ip, c->cls, q[k], v[k]);
    c->regions[i].key = key;
    c->regions[i].rays = (float)sdr_footprint_rays(&c->ip->fp[c->cls], (const double(*)[4])v);
    c->regions[i].spent = 0.0f;
    c->regions[i].credit = 0.0f;
    c->n++;
  }
  return &c->regions[i];
}

/* Charge the samples a query took to the region of the leaf that answered it. */
static void
charge(sdr_interp_t *ip, int cls, const sd_simplex_t *leaf, uint64_t samples)
{
  class_ctx_t *c = &ip->ctx[cls];
  region_t *reg;
  if (!(ip->budget > 0.0) || samples == 0 || leaf->level < 0)
    return;
  pthread_mutex_lock(&c->region_lock);
  reg = region_of(c, leaf);
  if (reg)
    reg->spent += (float)samples;
  pthread_mutex_unlock(&c->region_lock);
}

/* 1 if p lies inside the open box lo..hi. */
static int
strictly_inside(const double lo[3], const double hi[3], const double p[3])
{
  return p[0] > lo[0] && p[0] < hi[0] && p[1] > lo[1] && p[1] < hi[1] && p[2] > lo[2] &&
         p[2] < hi[2];
}

/* 1 if a line of the leaf with vertex lines v (class cls) passes through one of the lights
 * inside the class's part of the box, or within light_guard times the leaf's width of it.
 * Near a light the light reaching the media falls off as 1 / r^2, so the smoke of a line grows
 * as 1 / (its distance to the light) and has a singularity where the line meets the light: five
 * vertex lines around that place can agree within the tolerance while the lines between them
 * (the ones near the light) are far brighter (a spotlight's apex seen from the stage). Every
 * line of the class crosses the plane through the light orthogonal to the class's axis, at a
 * point that is an affine function of the line's 4D point; so where the leaf's lines cross that
 * plane is exactly the convex hull of where its 5 vertex lines do, and the test is the distance
 * of the light from that hull against its diameter. O(lights). */
static int
near_lamp(const sdr_interp_t *ip, int cls, const double v[SD_CORNERS][SD_DIM])
{
  const sdr_raymap_t *m = &ip->map[cls];
  const int k = cls / 2, j0 = (k + 1) % 3, j1 = (k + 2) % 3;
  double f[SD_CORNERS][3], g[SD_CORNERS][3];
  size_t l;
  int i, have_lines = 0;
  for (l = 0; l < ip->n_lamps; l++) {
    const double *p = ip->lamp[l];
    double q[SD_CORNERS][2], diam2 = 0.0, d2 = HUGE_VAL, lam;
    int a, b, c, inside = 0;
    if (!strictly_inside(m->lo, m->hi, p))
      continue;
    for (i = 0; i < SD_CORNERS && !have_lines; i++) {
      sdr_vec3_t fa, fb;
      sdr_raymap_line(m, cls, v[i], &fa, &fb);
      f[i][0] = fa.x, f[i][1] = fa.y, f[i][2] = fa.z;
      g[i][0] = fb.x, g[i][1] = fb.y, g[i][2] = fb.z;
    }
    have_lines = 1;
    for (i = 0; i < SD_CORNERS; i++) {
      const double dk = g[i][k] - f[i][k];
      if (!(fabs(dk) > 0.0))
        return 0; /* no line of the class is parallel to its planes: cannot happen */
      lam = (p[k] - f[i][k]) / dk;
      q[i][0] = f[i][j0] + lam * (g[i][j0] - f[i][j0]) - p[j0];
      q[i][1] = f[i][j1] + lam * (g[i][j1] - f[i][j1]) - p[j1];
    }
    /* the light is the origin: inside a triangle of the points, or near a segment of them (the
     * hull's boundary is among the 10 segments) */
    for (a = 0; a < SD_CORNERS && !inside; a++)
      for (b = a + 1; b < SD_CORNERS; b++) {
        const double ex = q[b][0] - q[a][0], ey = q[b][1] - q[a][1], e2 = ex * ex + ey * ey;
        double t = e2 > 0.0 ? -(q[a][0] * ex + q[a][1] * ey) / e2 : 0.0, dx, dy;
        if (e2 > diam2)
          diam2 = e2;
        t = t < 0.0 ? 0.0 : t > 1.0 ? 1.0 : t;
        dx = q[a][0] + t * ex, dy = q[a][1] + t * ey;
        if (dx * dx + dy * dy < d2)
          d2 = dx * dx + dy * dy;
        for (c = b + 1; c < SD_CORNERS; c++) {
          const double s0 = q[a][0] * q[b][1] - q[a][1] * q[b][0];
          const double s1 = q[b][0] * q[c][1] - q[b][1] * q[c][0];
          const double s2 = q[c][0] * q[a][1] - q[c][1] * q[a][0];
          if ((s0 >= 0.0 && s1 >= 0.0 && s2 >= 0.0) || (s0 <= 0.0 && s1 <= 0.0 && s2 <= 0.0)) {
            inside = 1;
            break;
          }
        }
      }
    if (inside || d2 <= ip->o.light_guard * ip->o.light_guard * diam2)
      return 1;
  }
  return 0;
}

/* The renderer's economy, asked by libsd for every leaf it decides (sd_resolution_fn), with the
 * current camera's eye rays in the leaf (footprint.h):
 *  - a leaf holding more than opts.max_rays eye rays is split whatever its error: no leaf that
 *    large may answer on the word of its 5 vertex lines alone (a thin shaft can pass between
 *    them);
 *  - a leaf within the tolerance is final;
 *  - a leaf holding fewer than opts.min_rays rays is not split: the resolution limit in line
 *    space, where a new sample costs about as much as the marches it could save; its rays are
 *    marched (SD_RESOLUTION_DIRECT);
 *  - first of all, a leaf whose region (its ancestor at the level where a node holds about
 *    SDR_REGION_RAYS rays) has spent opts.budget samples per ray of the region (the samples
 *    that the queries answered there took: charge) is neither split nor trusted to
 *    interpolate, whatever its error (a region that burnt its budget is one where five vertex
 *    values agreeing proves little): where the smoke is too fine to interpolate, refinement would go on to the
 *    resolution limit and its samples would be lost; the budget bounds that loss to a few
 *    percent of the march, while a coherent region finishes far below it.
 * Called by libsd from any thread (the regions have their own lock). */
static int
resolution_stop(void *user, const sd_simplex_t *s, const double v[SD_CORNERS][SD_DIM], double error)
{
  class_ctx_t *c = user;
  const sdr_interp_t *ip = c->ip;
  region_t *reg;
  double n;
  if (!ip->have_cam)
    return SD_RESOLUTION_CONTINUE;
  n = sdr_footprint_rays(&ip->fp[c->cls], v);
  if (ip->budget > 0.0) {
    int over = 0;
    pthread_mutex_lock(&c->region_lock);
    reg = region_of(c, s);
    if (reg) {
      double allow = ip->budget * reg->rays + ip->o.budget_gain * reg->credit;
      if (allow > ip->o.budget_max * reg->rays)
        allow = ip->o.budget_max * reg->rays;
      over = reg->spent >= allow;
      if (!over && error <= tree_threshold(ip) && !(ip->o.max_rays > 0.0 && n > ip->o.max_rays))
        reg->credit += (float)n;
    }
    pthread_mutex_unlock(&c->region_lock);
    if (over)
      return SD_RESOLUTION_DIRECT;
  }
  if (ip->n_lamps && ip->o.light_guard > 0.0 && near_lamp(ip, c->cls, v))
    return n >= ip->o.min_rays ? SD_RESOLUTION_SPLIT : SD_RESOLUTION_DIRECT;
  if (ip->o.max_rays > 0.0 && n > ip->o.max_rays)
    return SD_RESOLUTION_SPLIT;
  if (error <= tree_threshold(ip))
    return SD_RESOLUTION_CONTINUE;
  return n < ip->o.min_rays ? SD_RESOLUTION_DIRECT : SD_RESOLUTION_CONTINUE;
}

static void
tree_params(sdr_interp_t *ip, int cls, sd_tree_params_t *p)
{
  int i, k;
  sd_tree_params_init(p);
  /* Channels: the smoke (answers), the colour behind the line (for the display distance only),
   * the guard. The guard channels are the normalised line coordinates: linear, so interpolated
   * exactly (they add no error), but their spread over a leaf is its extent, so with the max
   * distance and weight threshold / min_extent no leaf is final while larger than min_extent of
   * the domain. Without them a coarse leaf whose 5 corner lines all miss the box (zero smoke at
   * every vertex: e(S) = 0) would answer 0 for lines through its middle that cross the box. */
  p->channels = ip->guard_at + ip->guard;
  for (k = 0; k < ip->channels; k++)
    p->weights[k] = (float)(k < ip->channels / 2 ? ip->o.weight_color : ip->o.weight_opacity);
  for (k = 0; k < 3; k++)
    p->weights[ip->surf + k] = 0.0f;
  for (k = 0; k < ip->guard; k++)
    p->weights[ip->guard_at + k] = (float)ip->guard_weight;
  p->sample = sample_line;
  p->sample_user = &ip->ctx[cls];
  for (i = 0; i < 4; i++) {
    p->domain_lo[i] = ip->map[cls].dom_lo[cls][i];
    p->domain_hi[i] = ip->map[cls].dom_hi[cls][i];
  }
  p->distance = ip->o.distance;
  if (ip->o.tolerance > 0.0) {
    p->distance_fn = display_distance;
    p->distance_user = ip;
  }
  p->threshold = tree_threshold(ip);
  p->error_measure = ip->o.error_measure;
  p->spread_factor = ip->o.error_measure == SD_ERROR_SURPLUS ? ip->o.spread_factor : 0.0;
  /* the surplus of a linear function is 0: the guard channels cannot make a minimum size under
   * it, so a minimum depth does (a leaf at level 4 m spans at most 2^-m of each coordinate) */
  if (ip->o.error_measure == SD_ERROR_SURPLUS && ip->o.min_extent > 0.0) {
    int m = (int)ceil(-log2(ip->o.min_extent) - 1e-9);
    p->min_depth = 4 * (m < 0 ? 0 : m) < ip->o.depth ? 4 * (m < 0 ? 0 : m) : ip->o.depth;
  }
  p->max_depth = ip->o.depth;
  /* not in compatible mode: the rule reads the parent's e(S), which exists only if a query
   * decided the parent before a closure split it, so the conforming mesh (and the image) would
   * depend on the order of the queries, hence on the threads */
  p->parent_factor = ip->o.mode == SDR_MODE_COMPATIBLE ? 0.0 : ip->o.parent_factor;
  p->cache_bytes = ip->o.cache_bytes;
  p->mode = ip->o.mode == SDR_MODE_COMPATIBLE ? SD_REFINE_COMPATIBLE
            : ip->o.mode == SDR_MODE_NONE     ? SD_REFINE_NONE
                                              : SD_REFINE_ON_DEMAND;
  /* the kd-tree takes no simplex predicate (it is the paper's baseline as it stands) */
  if (ip->o.min_rays > 0.0 && ip->o.index == SDR_INDEX_SDTREE) {
    p->resolution = resolution_stop;
    p->resolution_user = &ip->ctx[cls];
  }
}

/* ---- the index ---------------------------------------------------------------------------- */

/* What a query of either index answered, in the renderer's terms. */
typedef struct idx_answer {
  sd_answer_t answer;
  double values[SD_MAX_CHANNELS];
  sd_key_t key;      /* the answering leaf's key (sd_simplex_key or sd_kdcell_key) */
  int level;         /* its level (sd-tree) or depth (kd-tree): the same volume scale */
  int cracked;       /* sd-tree: a hanging vertex; kd-tree: a finer neighbour across a face */
  sd_simplex_t leaf; /* sd-tree: the answering leaf (level -1 for the kd-tree) */
} idx_answer_t;

/* Counters of one class's index, in the sd-tree's terms. */
typedef struct idx_stats {
  uint64_t samples, discarded, resamples, nodes, leaves, final_leaves, vertices, bisections;
  uint64_t prunes, queries;
  size_t bytes, peak_bytes;
  int max_level;
} idx_stats_t;

static int
index_made(const sdr_interp_t *ip, int cls)
{
  return ip->idx[cls].sd != NULL || ip->idx[cls].kd != NULL;
}

/* Make the index of class cls (the lock held). 0, or -1 (the sampling callback or memory). */
static int
index_new(sdr_interp_t *ip, int cls)
{
  sd_tree_params_t p;
  char err[256];
  sd_status_t st;
  tree_params(ip, cls, &p);
  /* the kd-tree ignores p.mode; p.cache_bytes is 0 (sdr_interp_new refuses a budget) */
  if (ip->o.index == SDR_INDEX_KDTREE)
    st = sd_kdtree_new(&p, &ip->idx[cls].kd, err, sizeof err);
  else
    st = sd_tree_new(&p, &ip->idx[cls].sd, err, sizeof err);
  if (st != SD_OK) {
    note_failure(ip, "cannot make the %s of class %s: %s",
                 ip->o.index == SDR_INDEX_KDTREE ? "kd-tree" : "sd-tree",
                 sdr_raymap_class_name(cls), err);
    return -1;
  }
  return 0;
}

static void
index_destroy(index_t *x)
{
  sd_tree_destroy(x->sd);
  sd_kdtree_destroy(x->kd);
  x->sd = NULL;
  x->kd = NULL;
}

/* The index of class cls, made on first use (under the lock: made once). NULL on failure. */
static const index_t *
get_index(sdr_interp_t *ip, tls_t *t, int cls)
{
  const index_t *x = &t->idx[cls];
  if (x->sd || x->kd)
    return x;
  pthread_mutex_lock(&ip->lock);
  if (!index_made(ip, cls) && index_new(ip, cls) != 0)
    index_destroy(&ip->idx[cls]);
  t->idx[cls] = ip->idx[cls];
  pthread_mutex_unlock(&ip->lock);
  return x->sd || x->kd ? x : NULL; /* this thread's copy: no lock needed */
}

/* Query the point q in index x (flags SD_QUERY_*) with this thread's cursor of class cls; a
 * may be NULL for refine-only queries. Returns the libsd status. */
static sd_status_t
index_query(tls_t *t, const index_t *x, int cls, const double q[4], unsigned flags, idx_answer_t *a)
{
  sd_status_t st;
  if (x->kd) {
    sd_kdtree_result_t res;
    st = sd_kdtree_query_cursor(x->kd, q, flags, &t->kcur[cls], a ? &res : NULL);
    if (st == SD_OK && a) {
      a->answer = res.answer;
      memcpy(a->values, res.values, sizeof a->values);
      a->key = res.key;
      a->level = res.cell.depth;
      a->leaf.level = -1;
      a->cracked = res.cracked;
    }
  } else {
    sd_query_result_t res;
    st = sd_tree_query_cursor(x->sd, q, flags, &t->cur[cls], a ? &res : NULL);
    if (st == SD_OK && a) {
      a->answer = res.answer;
      memcpy(a->values, res.values, sizeof a->values);
      a->key = sd_simplex_key(&res.leaf);
      a->level = res.leaf.level;
      a->leaf = res.leaf;
      a->cracked = res.hanging != 0;
    }
  }
  return st;
}

/* The message of a failed query (the sampling callback keeps its own, more precise one). */
static void
query_failed(sdr_interp_t *ip, const index_t *x, int cls, sd_status_t st)
{
  size_t bytes = 0;
  if (x->sd) {
    sd_tree_stats_t ts;
    sd_tree_stats(x->sd, &ts);
    bytes = ts.bytes;
  } else if (x->kd) {
    sd_kdtree_stats_t ks;
    sd_kdtree_stats(x->kd, &ks);
    bytes = ks.bytes;
  }
  note_failure(ip, "the %s of class %s (%.1f MiB): %s%s", x->kd ? "kd-tree" : "sd-tree",
               sdr_raymap_class_name(cls), bytes / 1048576.0, sd_status_string(st),
               st == SD_ERR_OUT_OF_MEMORY
                   ? " (give the trees a budget, --cache-mb, or a coarser --threshold or --depth)"
                   : "");
}

/* The counters of class cls's index and, when cs is not NULL, its crack statistics (O(nodes)).
 * Returns 0 when the class has no index (*st zeroed). */
static int
index_stats(const sdr_interp_t *ip, int cls, idx_stats_t *st, sd_crack_stats_t *cs)
{
  const index_t *x = &ip->idx[cls];
  memset(st, 0, sizeof *st);
  if (cs)
    memset(cs, 0, sizeof *cs);
  if (x->kd) {
    sd_kdtree_stats_t ks;
    sd_kdtree_stats(x->kd, &ks);
    st->samples = ks.samples;
    st->discarded = ks.discarded_samples;
    st->nodes = ks.nodes;
    st->leaves = ks.leaves;
    st->final_leaves = ks.final_leaves;
    st->vertices = ks.vertices;
    st->bisections = ks.splits;
    st->queries = ks.queries;
    st->bytes = ks.bytes;
    st->peak_bytes = ks.peak_bytes;
    st->max_level = ks.max_depth;
    if (cs)
      sd_kdtree_cracks(x->kd, cs);
    return 1;
  }
  if (x->sd) {
    sd_tree_stats_t ts;
    sd_tree_stats(x->sd, &ts);
    st->samples = ts.vertex_samples;
    st->resamples = ts.resamples;
    st->nodes = ts.nodes;
    st->leaves = ts.leaves;
    st->final_leaves = ts.final_leaves;
    st->vertices = ts.vertices;
    st->bisections = ts.bisections;
    st->prunes = ts.prunes;
    st->queries = ts.queries;
    st->bytes = ts.bytes;
    st->peak_bytes = ts.peak_bytes;
    st->max_level = ts.max_level;
    if (cs)
      sd_tree_cracks(x->sd, cs);
    return 1;
  }
  return 0;
}

/* The message of the calls that need sd-tree files. */
static int
no_kd_files(const sdr_interp_t *ip, const char *what, char *err, size_t errlen)
{
  if (ip->o.index != SDR_INDEX_KDTREE)
    return 0;
  snprintf(err, errlen, "%s: the kd-tree has no file format (the sd-tree only)", what);
  return -1;
}

static void
leaf_err_note(leaf_err_t *m, sd_key_t key, float e)
{
  size_t i;
  if (m->n * 2 >= m->cap) {
    size_t nc = m->cap ? 2 * m->cap : 1024, j;
    sd_key_t *nk = malloc(nc * sizeof *nk);
    float *ne = malloc(nc * sizeof *ne);
    if (!nk || !ne) {
      free(nk);
      free(ne);
      return; /* the aux is a diagnostic: losing an entry only leaves it unknown */
    }
    for (j = 0; j < nc; j++)
      nk[j] = SD_KEY_NONE;
    for (j = 0; j < m->cap; j++)
      if (m->keys[j] != SD_KEY_NONE) {
        size_t h = (size_t)((m->keys[j] * 0x9E3779B97F4A7C15ull) >> 20) & (nc - 1);
        while (nk[h] != SD_KEY_NONE)
          h = (h + 1) & (nc - 1);
        nk[h] = m->keys[j];
        ne[h] = m->err[j];
      }
    free(m->keys);
    free(m->err);
    m->keys = nk, m->err = ne, m->cap = nc;
  }
  i = (size_t)((key * 0x9E3779B97F4A7C15ull) >> 20) & (m->cap - 1);
  while (m->keys[i] != SD_KEY_NONE && m->keys[i] != key)
    i = (i + 1) & (m->cap - 1);
  if (m->keys[i] == SD_KEY_NONE) {
    m->keys[i] = key;
    m->err[i] = e;
    m->n++;
  } else if (e > m->err[i]) {
    m->err[i] = e;
  }
}

static float
leaf_err_get(const leaf_err_t *m, sd_key_t key)
{
  size_t i;
  if (m->cap == 0)
    return NAN;
  i = (size_t)((key * 0x9E3779B97F4A7C15ull) >> 20) & (m->cap - 1);
  while (m->keys[i] != SD_KEY_NONE) {
    if (m->keys[i] == key)
      return m->err[i];
    i = (i + 1) & (m->cap - 1);
  }
  return NAN;
}

static double
dist3(sdr_vec3_t p, sdr_vec3_t q)
{
  double dx = p.x - q.x, dy = p.y - q.y, dz = p.z - q.z;
  return sqrt(dx * dx + dy * dy + dz * dz);
}

/* How one eye-ray segment a -> b relates to its line's segment in the box. */
enum { RAY_WHOLE, RAY_EYE_INSIDE, RAY_CLIPPED, RAY_EMPTY };

static int
classify(const sdr_interp_t *ip, sdr_vec3_t a, sdr_vec3_t b, int *cls, double x[4])
{
  sdr_vec3_t d, la, lb;
  d.x = b.x - a.x, d.y = b.y - a.y, d.z = b.z - a.z;
  if (!(d.x != 0.0 || d.y != 0.0 || d.z != 0.0))
    return RAY_EMPTY;
  *cls = sdr_raymap_class(d);
  if (!ip->map_ok[*cls] || sdr_raymap_point(&ip->map[*cls], a, d, cls, x) != 0)
    return RAY_EYE_INSIDE; /* the eye on the far face of its part of the box: a sliver */
  if (!sdr_raymap_segment(&ip->map[*cls], *cls, x, &la, &lb))
    return RAY_EYE_INSIDE; /* a segment of length > 0 whose line misses: only rounding */
  if (dist3(a, la) > ip->tol)
    return RAY_EYE_INSIDE;
  if (dist3(b, lb) > ip->tol)
    return RAY_CLIPPED;
  return RAY_WHOLE;
}

static double
mean3(sdr_rgb_t c)
{
  return (c.r + c.g + c.b) / 3.0;
}

static void
values_to_smoke(const sdr_interp_t *ip, const double *v, sdr_smoke_t *out)
{
  double c[6];
  int k;
  if (ip->channels == 2) {
    c[0] = c[1] = c[2] = v[0];
    c[3] = c[4] = c[5] = v[1];
  } else {
    for (k = 0; k < 6; k++)
      c[k] = v[k];
  }
  for (k = 0; k < 6; k++) {
    if (!(c[k] >= 0.0))
      c[k] = 0.0;
    if (k >= 3 && c[k] > 1.0)
      c[k] = 1.0;
  }
  out->color.r = c[0], out->color.g = c[1], out->color.b = c[2];
  out->opacity.r = c[3], out->opacity.g = c[4], out->opacity.b = c[5];
}

static long
march(tls_t *t, const sdr_renderer_t *r, sdr_vec3_t a, sdr_vec3_t b, sdr_smoke_t *out)
{
  double t0 = now_seconds();
  long n = sdr_renderer_smoke(r, a, b, out);
  t->march_seconds += now_seconds() - t0;
  return n;
}

/* Record the final pass's ray in the pixel map (if kept). Each pixel is rendered by one thread,
 * so no lock is needed. */
static void
note_ray(sdr_interp_t *ip, const tls_t *t, sdr_ray_kind_t kind, int cls, const idx_answer_t *a,
         double ec, double eo)
{
  if (!ip->pixmap.px)
    return;
  sdr_pixmap_note(&ip->pixmap, t->px, t->py, t->pray, kind, a ? a->key : UINT64_MAX, cls,
                  a ? a->level : 0, a ? a->cracked : 0, (float)ec, (float)eo);
}

/* The renderer tells which pixel's ray comes next (render.h's ray_begin). */
static void
interp_ray_begin(void *user, int x, int y, int ray)
{
  sdr_interp_t *ip = user;
  tls_t *t;
  int g;
  for (g = 0; g < ip->n_groups; g++)
    interp_ray_begin(ip->group[g], x, y, ray);
  if (ip->n_groups)
    return;
  t = get_tls(ip);
  if (t)
    t->px = x, t->py = y, t->pray = ray;
}

static long interp_smoke(void *user, const sdr_renderer_t *r, sdr_vec3_t a, sdr_vec3_t b,
                         sdr_smoke_t *out);

/* Several container groups: the segment a -> b (in the box of all of them) is cut where it
 * enters and leaves each group's box; each piece is answered by its group's interpolator, and
 * the pieces are composited front to back as the integrator composites its own (colour +=
 * transmittance x colour, transmittance x= 1 - opacity, per channel): the boxes do not meet, so
 * no medium spans two pieces and the composite is the segment's smoke. A ray meeting no group's
 * box (it passes between them) is counted by the first group as one that meets no media. */
static long
groups_smoke(sdr_interp_t *ip, const sdr_renderer_t *r, sdr_vec3_t a, sdr_vec3_t b,
             sdr_smoke_t *out)
{
  const double o[3] = {a.x, a.y, a.z}, d[3] = {b.x - a.x, b.y - a.y, b.z - a.z};
  double t0[SDR_MAX_GROUPS], t1[SDR_MAX_GROUPS], T[3] = {1, 1, 1};
  int order[SDR_MAX_GROUPS], n = 0, g, i;
  long steps = 0;
  memset(out, 0, sizeof *out);
  for (g = 0; g < ip->n_groups; g++) {
    const sdr_raymap_t *m = &ip->group[g]->full;
    double u0 = 0.0, u1 = 1.0;
    if (!sdr_box_clip(m->lo, m->hi, o, d, &u0, &u1) || !(u1 > u0))
      continue;
    for (i = n; i > 0 && t0[i - 1] > u0; i--) { /* by entry: the boxes do not overlap */
      t0[i] = t0[i - 1], t1[i] = t1[i - 1], order[i] = order[i - 1];
    }
    t0[i] = u0, t1[i] = u1, order[i] = g;
    n++;
  }
  if (n == 0) /* between the groups' boxes: an empty segment is counted as meeting no media */
    return interp_smoke(ip->group[0], r, a, a, out);
  for (i = 0; i < n; i++) {
    sdr_smoke_t sm;
    /* the segment's own ends where a piece keeps them: they tell the eye inside a box, or a
     * surface cutting the segment, from a piece that crosses a whole box */
    sdr_vec3_t pa = a, pb = b;
    if (t0[i] > 0.0)
      pa.x = a.x + t0[i] * d[0], pa.y = a.y + t0[i] * d[1], pa.z = a.z + t0[i] * d[2];
    if (t1[i] < 1.0)
      pb.x = a.x + t1[i] * d[0], pb.y = a.y + t1[i] * d[1], pb.z = a.z + t1[i] * d[2];
    long k = interp_smoke(ip->group[order[i]], r, pa, pb, &sm);
    if (k < 0)
      return -1;
    steps += k;
    out->color.r += T[0] * sm.color.r;
    out->color.g += T[1] * sm.color.g;
    out->color.b += T[2] * sm.color.b;
    T[0] *= 1.0 - sm.opacity.r;
    T[1] *= 1.0 - sm.opacity.g;
    T[2] *= 1.0 - sm.opacity.b;
  }
  out->opacity.r = 1.0 - T[0];
  out->opacity.g = 1.0 - T[1];
  out->opacity.b = 1.0 - T[2];
  return steps;
}

/* The smoke function plugged into the renderer (render.h). */
static long
interp_smoke(void *user, const sdr_renderer_t *r, sdr_vec3_t a, sdr_vec3_t b, sdr_smoke_t *out)
{
  sdr_interp_t *ip = user;
  tls_t *t = ip->n_groups ? NULL : get_tls(ip);
  const index_t *tr;
  idx_answer_t res;
  double x[4], q0 = 0.0, s0 = 0.0, ec = NAN, eo = NAN;
  uint64_t taken;
  int timed;
  int cls, kind, interpolated = 0;
  long n = 0;
  sd_status_t st;
  if (ip->n_groups)
    return groups_smoke(ip, r, a, b, out);
  if (!t) {
    note_failure(ip, "out of memory for a render thread's counters");
    return -1;
  }
  memset(out, 0, sizeof *out);
  kind = classify(ip, a, b, &cls, x);
  if (ip->phase == PHASE_REFINE) {
    if (kind != RAY_WHOLE)
      return 0;
    if (!(tr = get_index(ip, t, cls)))
      return -1;
    {
      const uint64_t before = t->sampled;
      st = index_query(t, tr, cls, x, SD_QUERY_REFINE, &res);
      if (st != SD_OK) {
        query_failed(ip, tr, cls, st);
        return -1;
      }
      charge(ip, cls, &res.leaf, t->sampled - before);
      return 0;
    }
  }
  t->rays++;
  if (kind == RAY_EMPTY) {
    note_ray(ip, t, SDR_RAY_NO_MEDIA, -1, NULL, NAN, NAN);
    return 0;
  }
  if (kind == RAY_EYE_INSIDE || kind == RAY_CLIPPED) {
    if (kind == RAY_EYE_INSIDE)
      t->marched_eye_inside++;
    else
      t->marched_clipped++;
    note_ray(ip, t, kind == RAY_EYE_INSIDE ? SDR_RAY_EYE_INSIDE : SDR_RAY_CLIPPED, cls, NULL, NAN,
             NAN);
    return march(t, r, a, b, out);
  }
  if (ip->unfinished) {
    t->marched_not_final++;
    note_ray(ip, t, SDR_RAY_NOT_FINAL, cls, NULL, NAN, NAN);
    return march(t, r, a, b, out);
  }
  if (!(tr = get_index(ip, t, cls)))
    return -1;
  /* The clock costs ~20 ns a read, a few % of a render at 4 M rays: time one query in
   * QUERY_TIMING_STRIDE (the same stride in every row, so the sample is systematic) and scale. */
  timed = ++t->untimed >= QUERY_TIMING_STRIDE;
  if (timed) {
    t->untimed = 0;
    q0 = now_seconds();
    s0 = t->sample_seconds;
  }
  taken = t->sampled;
  st = index_query(t, tr, cls, x,
                   ip->o.mode == SDR_MODE_COMPATIBLE ? SD_QUERY_INTERPOLATE
                                                     : SD_QUERY_REFINE | SD_QUERY_INTERPOLATE,
                   &res);
  if (st != SD_OK) {
    query_failed(ip, tr, cls, st);
    return -1;
  }
  charge(ip, cls, &res.leaf, t->sampled - taken);
  if (timed)
    t->query_seconds += QUERY_TIMING_STRIDE * ((now_seconds() - q0) - (t->sample_seconds - s0));
  if (res.answer == SD_ANSWER_INTERPOLATED) {
    values_to_smoke(ip, res.values, out);
    t->interpolated++;
    t->hanging += res.cracked != 0;
    interpolated = 1;
  } else if (res.answer == SD_ANSWER_RES_STOP) {
    t->marched_resolution++;
    n = march(t, r, a, b, out);
  } else if (res.answer == SD_ANSWER_DEPTH_STOP) {
    t->marched_depth++;
    n = march(t, r, a, b, out);
  } else {
    t->marched_not_final++;
    n = march(t, r, a, b, out);
  }
  if (ip->o.compare) {
    t->compared++;
    if (interpolated) {
      sdr_smoke_t truth;
      double c0 = now_seconds();
      sdr_renderer_smoke(r, a, b, &truth);
      ec = fabs(mean3(out->color) - mean3(truth.color));
      eo = fabs(mean3(out->opacity) - mean3(truth.opacity));
      t->ec_sum += ec;
      t->eo_sum += eo;
      if (ec > t->ec_max)
        t->ec_max = ec;
      if (eo > t->eo_max)
        t->eo_max = eo;
      pthread_mutex_lock(&ip->lock);
      leaf_err_note(&ip->leaf_err[cls], res.key, (float)ec);
      pthread_mutex_unlock(&ip->lock);
      t->compare_seconds += now_seconds() - c0;
    }
  }
  note_ray(ip, t,
           interpolated                         ? SDR_RAY_INTERPOLATED
           : res.answer == SD_ANSWER_RES_STOP   ? SDR_RAY_RES_STOP
           : res.answer == SD_ANSWER_DEPTH_STOP ? SDR_RAY_DEPTH_STOP
                                                : SDR_RAY_NOT_FINAL,
           cls, &res, ec, eo);
  return n;
}

/* An interpolator over the lines through the box lo..hi (the media's, or one container
 * group's). */
static int
interp_new_box(const sdr_renderer_t *r, const sdr_interp_opts_t *o, sdr_vec3_t lo, sdr_vec3_t hi,
               sdr_interp_t **out, char *err, size_t errlen)
{
  const sdr_scene_t *s = sdr_renderer_scene(r);
  sdr_interp_t *ip;
  int c;
  *out = NULL;
  if (o->mode != SDR_MODE_COMPATIBLE && o->mode != SDR_MODE_ON_DEMAND && o->mode != SDR_MODE_NONE) {
    snprintf(err, errlen, "interpolation needs mode compatible, on_demand or none");
    return -1;
  }
  if (o->index != SDR_INDEX_SDTREE && o->index != SDR_INDEX_KDTREE) {
    snprintf(err, errlen, "unknown index %d", (int)o->index);
    return -1;
  }
  if (o->index == SDR_INDEX_KDTREE && o->mode == SDR_MODE_COMPATIBLE) {
    snprintf(err, errlen,
             "the kd-tree has no compatible mode (a kd-tree cannot be made "
             "conforming): use mode on_demand or none");
    return -1;
  }
  if (o->index == SDR_INDEX_KDTREE && o->cache_bytes > 0) {
    snprintf(err, errlen, "the kd-tree has no cache budget (no LRU): the sd-tree only");
    return -1;
  }
  if (!(o->threshold > 0.0) || !(o->tolerance >= 0.0) || !isfinite(o->tolerance) ||
      !(o->min_rays >= 0.0) || !isfinite(o->min_rays) || o->depth < 1 || o->depth > SD_MAX_LEVEL ||
      o->passes < 1 || o->passes > 3 || !(o->weight_color >= 0.0) || !(o->weight_opacity >= 0.0) ||
      o->max_refine_passes < 1 || !(o->min_extent >= 0.0 && o->min_extent <= 1.0) ||
      !(o->spread_factor >= 0.0 && isfinite(o->spread_factor))) {
    snprintf(err, errlen,
             "bad interpolation options (threshold > 0, tolerance >= 0, min_rays >= 0, depth "
             "1..%d, passes 1..3, spread factor >= 0)",
             SD_MAX_LEVEL);
    return -1;
  }
  ip = calloc(1, sizeof *ip);
  if (!ip) {
    snprintf(err, errlen, "out of memory");
    return -1;
  }
  ip->r = r;
  ip->o = *o;
  if (!o->error_explicit && o->error_measure == SD_ERROR_SURPLUS &&
      (o->mode == SDR_MODE_COMPATIBLE || o->index == SDR_INDEX_KDTREE))
    ip->o.error_measure = SD_ERROR_VERTEX_SPREAD;
  if (sdr_raymap_init(&ip->full, lo, hi) != 0) {
    free(ip);
    snprintf(err, errlen, "the media box is empty or not finite");
    return -1;
  }
  for (c = 0; c < SDR_RAYMAP_CLASSES; c++) {
    ip->map[c] = ip->full;
    ip->map_ok[c] = 1;
  }
  ip->channels = sdr_scene_media_is_grey(s) ? 2 : 6; /* grey smoke needs 2 channels */
  ip->surf = ip->channels;
  ip->guard_at = ip->surf + 3;
  /* the guard is a minimum leaf size only under a max distance (see tree_params) */
  ip->guard = o->min_extent > 0.0 && ip->o.error_measure != SD_ERROR_SURPLUS &&
                      (o->tolerance > 0.0 || o->distance == SD_DISTANCE_MAX)
                  ? 4
                  : 0;
  ip->guard_weight = tree_threshold(ip) / (o->min_extent > 0.0 ? o->min_extent : 1.0);
  ip->tol = 1e-7 * dist3(lo, hi);
  ip->budget = o->mode == SDR_MODE_COMPATIBLE ? 0.0 : o->budget;
  display_init(ip);
  for (c = 0; c < SDR_RAYMAP_CLASSES; c++) {
    ip->ctx[c].ip = ip;
    ip->ctx[c].cls = c;
    ip->ctx[c].region_level = -1;
  }
  if (pthread_mutex_init(&ip->lock, NULL) != 0) {
    free(ip);
    snprintf(err, errlen, "cannot create a mutex");
    return -1;
  }
  for (c = 0; c < SDR_RAYMAP_CLASSES; c++)
    if (pthread_mutex_init(&ip->ctx[c].region_lock, NULL) != 0) {
      while (c-- > 0)
        pthread_mutex_destroy(&ip->ctx[c].region_lock);
      pthread_mutex_destroy(&ip->lock);
      free(ip);
      snprintf(err, errlen, "cannot create a mutex");
      return -1;
    }
  if (pthread_key_create(&ip->key, NULL) != 0) {
    for (c = 0; c < SDR_RAYMAP_CLASSES; c++)
      pthread_mutex_destroy(&ip->ctx[c].region_lock);
    pthread_mutex_destroy(&ip->lock);
    free(ip);
    snprintf(err, errlen, "cannot create a thread key");
    return -1;
  }
  if (pthread_mutex_init(&ip->fail_lock, NULL) != 0) {
    pthread_key_delete(ip->key);
    pthread_mutex_destroy(&ip->lock);
    free(ip);
    snprintf(err, errlen, "cannot create a mutex");
    return -1;
  }
  *out = ip;
  return 0;
}

/* The container groups of POV-Ray media: containers whose world bounding boxes meet (touching
 * counts), transitively, share a group; each group's box is the union of its containers'. With
 * one group (or the AppNote shader's one box) ip keeps its one domain. 0, or -1 with a message. */
static int
make_groups(sdr_interp_t *ip, char *err, size_t errlen)
{
  const sdr_scene_t *s = sdr_renderer_scene(ip->r);
  const sdr_geom_t *geo = sdr_renderer_geom(ip->r);
  sdr_vec3_t lo[SDR_MAX_GROUPS], hi[SDR_MAX_GROUPS];
  int parent[SDR_MAX_GROUPS], root_group[SDR_MAX_GROUPS], n = (int)s->n_containers, i, j, g = 0;
  if (s->media.integrator != SDR_INTEGRATOR_POV || n < 2 || n > SDR_MAX_GROUPS || !geo)
    return 0;
  for (i = 0; i < n; i++) {
    sdr_geom_object_bounds(geo, s->containers[i].object, &lo[i], &hi[i]);
    parent[i] = i;
  }
  for (i = 0; i < n; i++)
    for (j = i + 1; j < n; j++)
      if (lo[i].x <= hi[j].x && lo[j].x <= hi[i].x && lo[i].y <= hi[j].y && lo[j].y <= hi[i].y &&
          lo[i].z <= hi[j].z && lo[j].z <= hi[i].z) {
        int a = i, b = j;
        while (parent[a] != a)
          a = parent[a];
        while (parent[b] != b)
          b = parent[b];
        if (a != b)
          parent[b > a ? b : a] = b > a ? a : b; /* the lower index is the root: a stable order */
      }
  for (i = 0; i < n; i++)
    root_group[i] = -1;
  for (i = 0; i < n; i++) {
    int a = i;
    while (parent[a] != a)
      a = parent[a];
    if (root_group[a] < 0)
      root_group[a] = g++;
  }
  if (g < 2)
    return 0;
  ip->group = calloc((size_t)g, sizeof *ip->group);
  if (!ip->group) {
    snprintf(err, errlen, "out of memory");
    return -1;
  }
  ip->n_groups = g;
  for (j = 0; j < g; j++) {
    sdr_vec3_t glo = {HUGE_VAL, HUGE_VAL, HUGE_VAL}, ghi = {-HUGE_VAL, -HUGE_VAL, -HUGE_VAL};
    for (i = 0; i < n; i++) {
      int a = i;
      while (parent[a] != a)
        a = parent[a];
      if (root_group[a] != j)
        continue;
      glo.x = fmin(glo.x, lo[i].x), glo.y = fmin(glo.y, lo[i].y), glo.z = fmin(glo.z, lo[i].z);
      ghi.x = fmax(ghi.x, hi[i].x), ghi.y = fmax(ghi.y, hi[i].y), ghi.z = fmax(ghi.z, hi[i].z);
    }
    if (interp_new_box(ip->r, &ip->o, glo, ghi, &ip->group[j], err, errlen) != 0)
      return -1;
  }
  return 0;
}

int
sdr_interp_new(const sdr_renderer_t *r, const sdr_interp_opts_t *o, sdr_interp_t **out, char *err,
               size_t errlen)
{
  const sdr_scene_t *s = sdr_renderer_scene(r);
  *out = NULL;
  if (!s->media.present) {
    snprintf(err, errlen, "the scene has no media: nothing to interpolate (use mode march)");
    return -1;
  }
  if (interp_new_box(r, o, s->media.box_min, s->media.box_max, out, err, errlen) != 0)
    return -1;
  if (make_groups(*out, err, errlen) != 0) {
    sdr_interp_destroy(*out);
    *out = NULL;
    return -1;
  }
  return 0;
}

void
sdr_interp_destroy(sdr_interp_t *ip)
{
  int c;
  tls_t *t;
  if (!ip)
    return;
  for (c = 0; c < ip->n_groups; c++)
    sdr_interp_destroy(ip->group[c]);
  free(ip->group);
  for (c = 0; c < SDR_RAYMAP_CLASSES; c++) {
    index_destroy(&ip->idx[c]);
    sd_verts_destroy(ip->memo[c]);
    free(ip->leaf_err[c].keys);
    free(ip->leaf_err[c].err);
    free(ip->ctx[c].regions);
    pthread_mutex_destroy(&ip->ctx[c].region_lock);
  }
  free(ip->lamp);
  sdr_pixmap_free(&ip->pixmap);
  while ((t = ip->tls_list)) {
    ip->tls_list = t->next;
    free(t);
  }
  pthread_key_delete(ip->key);
  pthread_mutex_destroy(&ip->fail_lock);
  pthread_mutex_destroy(&ip->lock);
  free(ip);
}

const sdr_interp_opts_t *
sdr_interp_opts(const sdr_interp_t *ip)
{
  return ip->n_groups ? sdr_interp_opts(ip->group[0]) : &ip->o;
}

int
sdr_interp_eye_inside(const sdr_interp_t *ip, const sdr_renderer_t *r)
{
  sdr_vec3_t o, d;
  const sdr_raymap_t *m = &ip->full;
  sdr_renderer_eye_ray(r, 0.5, 0.5, &o, &d);
  return o.x >= m->lo[0] && o.x <= m->hi[0] && o.y >= m->lo[1] && o.y <= m->hi[1] &&
         o.z >= m->lo[2] && o.z <= m->hi[2];
}

/* 1 if class c's index covers the domain map[c] gives it now (a tree loaded or made for this
 * view), 0 if it covers another. */
static int
same_domain(const sdr_interp_t *ip, int c)
{
  const sdr_raymap_t *m = &ip->map[c];
  const sd_tree_params_t *p;
  int k;
  if (!ip->idx[c].sd)
    return 0; /* the kd-tree: made per view, like an sd-tree of another domain */
  p = sd_tree_params(ip->idx[c].sd);
  for (k = 0; k < 4; k++)
    if (p->domain_lo[k] != m->dom_lo[c][k] || p->domain_hi[k] != m->dom_hi[c][k])
      return 0;
  return 1;
}

/* The part of line space each class's trees cover (the domain, and the planes that name a line).
 *
 * The paper's line space (opts.line_space SDR_LINES_BOX, with the eye outside the box): a line
 * is named by where it crosses the box's front and back faces, and the trees hold the smoke over
 * its whole segment in the box, for any eye outside (a camera path reuses them).
 *
 * From the eye (SDR_LINES_EYE, the default, and always with the eye inside): the front plane of
 * each class goes through the eye E, and its (s, t) domain shrinks to a thin slab around E, since
 * every eye ray crosses that plane at E. A wide leaf in the box's line space holds lines that
 * cross the front face far apart and pass beside a thin feature (a shaft) that the eye rays
 * between them cross; here a leaf's lines all pass within the slab of the eye, so its vertices
 * are (almost) eye rays, and refinement follows what the eye sees. The trees are then the eye's:
 * a new eye position drops them.
 *
 * With E inside the box, class +k (rays going up axis k) also covers only the part of the box
 * with x_k >= E_k, class -k the part with x_k <= E_k: an eye ray of class +k enters that part at
 * E and leaves where it leaves the box, so its segment is its line's whole segment in the part.
 *
 * Returns 1 if a tree was dropped. */
static int
set_boxes(sdr_interp_t *ip, const sdr_renderer_t *r)
{
  sdr_vec3_t o, d;
  double e[3], size;
  int inside = sdr_interp_eye_inside(ip, r), c, dropped = 0;
  const int from_eye = inside || ip->o.line_space == SDR_LINES_EYE;
  sdr_renderer_eye_ray(r, 0.5, 0.5, &o, &d);
  e[0] = o.x, e[1] = o.y, e[2] = o.z;
  if (ip->boxes_set && inside == ip->eye_inside && from_eye == ip->from_eye &&
      (!from_eye || memcmp(e, ip->eye, sizeof e) == 0))
    return 0;
  size = ip->full.hi[0] - ip->full.lo[0] + ip->full.hi[1] - ip->full.lo[1] + ip->full.hi[2] -
         ip->full.lo[2];
  for (c = 0; c < SDR_RAYMAP_CLASSES; c++) {
    sdr_vec3_t lo, hi;
    const int k = c / 2;
    double l[3], h[3];
    memcpy(l, ip->full.lo, sizeof l);
    memcpy(h, ip->full.hi, sizeof h);
    if (inside) {
      if (c % 2 == 0)
        l[k] = e[k];
      else
        h[k] = e[k];
    }
    lo.x = l[0], lo.y = l[1], lo.z = l[2];
    hi.x = h[0], hi.y = h[1], hi.z = h[2];
    ip->map_ok[c] = sdr_raymap_init(&ip->map[c], lo, hi) == 0 && h[k] - l[k] > ip->tol;
    if (from_eye && ip->map_ok[c] &&
        sdr_raymap_eye_plane(&ip->map[c], c, e, SDR_EYE_SLAB * size) != 0)
      ip->map_ok[c] = 0; /* the eye on the back plane: no ray of the class meets the box */
    if (index_made(ip, c) && !same_domain(ip, c)) {
      index_destroy(&ip->idx[c]);
      dropped = 1;
    }
  }
  ip->boxes_set = 1;
  ip->eye_inside = inside;
  ip->from_eye = from_eye;
  memcpy(ip->eye, e, sizeof e);
  return dropped;
}

/* The region level of class c for the current footprints: a node's share of the class's eye
 * rays halves about every two levels (its cross-section with the 2D sheet of eye rays halves with
 * every two halvings of its volume), so the level where a node holds SDR_REGION_RAYS rays is
 * about 2 log2(rays in a root / SDR_REGION_RAYS). The budgets restart. */
static void
set_regions(sdr_interp_t *ip, int c)
{
  class_ctx_t *x = &ip->ctx[c];
  sd_simplex_t root;
  double rays = 0.0;
  int r;
  free(x->regions);
  x->regions = NULL;
  x->cap = x->n = 0;
  x->full = 0;
  x->region_level = -1;
  if (!ip->map_ok[c] || !ip->fp[c].valid)
    return;
  for (r = 0; r < SD_ROOTS; r++) {
    sd_coord_t q[SD_CORNERS][SD_DIM];
    double v[SD_CORNERS][SD_DIM];
    int k;
    sd_simplex_root(r, &root);
    sd_simplex_vertices(&root, q);
    for (k = 0; k < SD_CORNERS; k++)
      lattice_to_line(ip, c, q[k], v[k]);
    rays += sdr_footprint_rays(&ip->fp[c], (const double(*)[4])v);
  }
  if (rays / SD_ROOTS > SDR_REGION_RAYS)
    x->region_level = (int)floor(2.0 * log2(rays / SD_ROOTS / SDR_REGION_RAYS) + 0.5);
  else
    x->region_level = 0;
}

/* The camera of renderer r: the footprints of its rays (the resolution limit), and the
 * resolution stops of trees made for another camera reopened. */
static void
set_camera(sdr_interp_t *ip, const sdr_renderer_t *r)
{
  const sdr_settings_t *set = &sdr_renderer_scene(r)->settings;
  sdr_camera_rays_t cam;
  int c;
  memset(&cam, 0, sizeof cam);
  sdr_renderer_camera(r, &cam.eye, &cam.dir, &cam.right, &cam.up);
  cam.rays = (double)set->width * set->height * set->rays_per_pixel;
  if (ip->have_cam && memcmp(&cam, &ip->cam, sizeof cam) == 0)
    return;
  for (c = 0; c < SDR_RAYMAP_CLASSES; c++) {
    sdr_footprint_init(&ip->fp[c], &cam, &ip->map[c], c);
    if (ip->idx[c].sd && ip->have_cam)
      sd_tree_reopen_resolution_stops(ip->idx[c].sd);
    set_regions(ip, c);
  }
  ip->cam = cam;
  ip->have_cam = 1;
}

/* Bisections and LRU prunes summed over the trees, and how many trees exist. */
static uint64_t
total_bisections(const sdr_interp_t *ip, int *trees, uint64_t *prunes)
{
  uint64_t b = 0;
  int c;
  *trees = 0;
  *prunes = 0;
  if (ip->n_groups) {
    for (c = 0; c < ip->n_groups; c++) {
      int tg;
      uint64_t pg;
      b += total_bisections(ip->group[c], &tg, &pg);
      *trees += tg;
      *prunes += pg;
    }
    return b;
  }
  for (c = 0; c < SDR_RAYMAP_CLASSES; c++) {
    idx_stats_t st;
    if (ip->idx[c].sd) { /* the counters alone: no walk over millions of nodes between passes */
      sd_tree_stats_t ts;
      sd_tree_counters(ip->idx[c].sd, &ts);
      b += ts.bisections;
      *prunes += ts.prunes;
      ++*trees;
    } else if (index_stats(ip, c, &st, NULL)) {
      b += st.bisections;
      *prunes += st.prunes;
      ++*trees;
    }
  }
  return b;
}

/* Zero the per-thread counters. The thread-local tree pointers go stale when trees are replaced
 * (load: keep_trees 0); the cursors are reset in any case (a cheap miss at the next query). */
static void
reset_counters(sdr_interp_t *ip, int keep_trees)
{
  tls_t *t;
  for (t = ip->tls_list; t; t = t->next) {
    tls_t *next = t->next;
    index_t idx[SDR_RAYMAP_CLASSES];
    int c;
    memcpy(idx, t->idx, sizeof idx);
    memset(t, 0, sizeof *t);
    t->next = next;
    if (keep_trees)
      memcpy(t->idx, idx, sizeof idx);
    for (c = 0; c < SDR_RAYMAP_CLASSES; c++) {
      sd_tree_cursor_init(&t->cur[c]);
      sd_kdtree_cursor_init(&t->kcur[c]);
    }
  }
}

/* The lights near_lamp watches: point and spot lights that light the media, inside the box. A
 * failed allocation leaves none (the guard is off, the render goes on). */
static void
set_lamps(sdr_interp_t *ip, const sdr_renderer_t *r)
{
  const sdr_scene_t *s = sdr_renderer_scene(r);
  size_t i, n = 0;
  free(ip->lamp);
  ip->lamp = NULL;
  ip->n_lamps = 0;
  if (!(ip->o.light_guard > 0.0) || s->n_lights == 0)
    return;
  if (!(ip->lamp = malloc(s->n_lights * sizeof *ip->lamp)))
    return;
  for (i = 0; i < s->n_lights; i++) {
    const sdr_light_t *L = &s->lights[i];
    const double p[3] = {L->location.x, L->location.y, L->location.z};
    if (L->parallel || !L->media_interaction ||
        (L->kind != SDR_LIGHT_POINT && L->kind != SDR_LIGHT_SPOT))
      continue;
    if (strictly_inside(ip->full.lo, ip->full.hi, p))
      memcpy(ip->lamp[n++], p, sizeof p);
  }
  ip->n_lamps = n;
}

void
sdr_interp_set_view(sdr_interp_t *ip, const sdr_renderer_t *r)
{
  int g;
  for (g = 0; g < ip->n_groups; g++)
    sdr_interp_set_view(ip->group[g], r);
  if (ip->n_groups)
    return;
  reset_counters(ip, !set_boxes(ip, r));
  set_lamps(ip, r);
  set_camera(ip, r);
}

/* The phase of ip and its groups' (interp_smoke reads each one's own). */
static void
set_phase(sdr_interp_t *ip, int phase)
{
  int g;
  ip->phase = phase;
  for (g = 0; g < ip->n_groups; g++)
    set_phase(ip->group[g], phase);
}

/* A new render: no failure yet, and (opts.record_pixels) an empty pixel map of the image, for
 * ip and its groups. 0, or -1 with a message. */
static int
render_begin(sdr_interp_t *ip, const sdr_renderer_t *r, char *err, size_t errlen)
{
  int g;
  ip->fail = 0;
  if (ip->o.record_pixels) {
    const sdr_settings_t *set = &sdr_renderer_scene(r)->settings;
    sdr_pixmap_free(&ip->pixmap);
    if (sdr_pixmap_init(&ip->pixmap, (uint32_t)set->width, (uint32_t)set->height,
                        (uint32_t)set->rays_per_pixel, err, errlen) != 0)
      return -1;
    if (ip->o.compare)
      ip->pixmap.flags |= SDR_PIXMAP_ERRORS;
  }
  for (g = 0; g < ip->n_groups; g++)
    if (render_begin(ip->group[g], r, err, errlen) != 0)
      return -1;
  return 0;
}

/* Set the unfinished flag of ip and of its container groups' interpolators. */
static void
set_unfinished(sdr_interp_t *ip, int on)
{
  int g;
  ip->unfinished = on;
  for (g = 0; g < ip->n_groups; g++)
    set_unfinished(ip->group[g], on);
}

int
sdr_interp_render(sdr_interp_t *ip, const sdr_renderer_t *r, const sdr_render_opts_t *o,
                  sdr_image_t *img, sdr_render_stats_t *st, char *err, size_t errlen)
{
  sdr_render_opts_t ro;
  sdr_render_stats_t tmp_st;
  double t0 = now_seconds();
  int refine_passes = 0, pass;
  if (o)
    ro = *o;
  else
    sdr_render_opts_init(&ro);
  ro.smoke = interp_smoke;
  ro.smoke_user = ip;
  ro.smoke_error = interp_smoke_error;
  ro.ray_begin = ip->o.record_pixels ? interp_ray_begin : NULL;
  if (render_begin(ip, r, err, errlen) != 0)
    return -1;
  sdr_interp_set_view(ip, r);
  ip->passes = 0;
  ip->refine_seconds = 0.0;
  if (ip->o.mode == SDR_MODE_ON_DEMAND || ip->o.index == SDR_INDEX_KDTREE)
    refine_passes = ip->o.passes - 1; /* the kd-tree's none is its on-demand (interp.h) */
  else if (ip->o.mode == SDR_MODE_COMPATIBLE && ip->refined_for != r)
    refine_passes = ip->o.max_refine_passes;
  set_phase(ip, PHASE_REFINE);
  if (refine_passes > 0)
    set_unfinished(ip, ip->o.mode == SDR_MODE_COMPATIBLE);
  for (pass = 0; pass < refine_passes; pass++) {
    sdr_image_t scratch = {0, 0, NULL};
    sdr_render_opts_t rp = ro;
    int compat = ip->o.mode == SDR_MODE_COMPATIBLE, trees0 = 0, trees1 = 0, rc;
    /* O(nodes): only compatible mode needs it (many crops of one frame render many passes) */
    uint64_t p0 = 0, p1 = 0, b0 = compat ? total_bisections(ip, &trees0, &p0) : 0, b1;
    rp.progress = NULL; /* the bar shows the final pass */
    rp.no_shading = 1;  /* its image is thrown away: only the rays' segments matter */
    /* The conforming mesh depends on every ray of the image (the closure of one ray's
     * bisections reaches its neighbours'), so a crop in compatible mode refines for the whole
     * image: its pixels are then those of the whole render. */
    if (ip->o.mode == SDR_MODE_COMPATIBLE && ip->o.index == SDR_INDEX_SDTREE)
      memset(rp.region, 0, sizeof rp.region);
    rc = sdr_render_with(r, &rp, &scratch, &tmp_st, err, errlen);
    sdr_image_free(&scratch);
    ip->passes++;
    if (rc != 0)
      return -1;
    b1 = compat ? total_bisections(ip, &trees1, &p1) : 0;
    /* compatible: stable when a pass neither bisected nor made a tree. A pass that had to prune
     * (the cache budget) is the last one: the trees cannot hold what the rays need, so another
     * pass would only prune and redo the same refinement (16 times over). Only a pass that
     * bisected nothing leaves the conforming mesh, the same for any order of the queries;
     * otherwise (a prune, or the passes ran out) the final pass marches every ray */
    if (compat && p1 != p0)
      break;
    if (compat && b1 == b0 && trees1 == trees0) {
      set_unfinished(ip, 0);
      break;
    }
  }
  if (ip->o.mode == SDR_MODE_COMPATIBLE)
    ip->refined_for = r;
  ip->refine_seconds = now_seconds() - t0;
  set_phase(ip, PHASE_FINAL); /* the counters go on: sampling time covers every pass */
  if (sdr_render_with(r, &ro, img, st, err, errlen) != 0)
    return -1;
  ip->passes++;
  ip->seconds = now_seconds() - t0;
  if (st)
    st->seconds = ip->seconds;
  return 0;
}

/* Add thread t's per-ray counters and sample counts into *st (both stats calls). */
static void
add_ray_counters(const tls_t *t, sdr_interp_stats_t *st)
{
  st->reused_samples += (uint64_t)t->memo_hits;
  st->new_samples += (uint64_t)t->sampled; /* the callback's calls: every vertex sample */
  st->rays += t->rays;
  st->interpolated += t->interpolated;
  st->marched_depth += t->marched_depth;
  st->marched_not_final += t->marched_not_final;
  st->marched_eye_inside += t->marched_eye_inside;
  st->marched_clipped += t->marched_clipped;
  st->marched_resolution += t->marched_resolution;
  st->hanging_answers += t->hanging;
}

/* Add group g's statistics into *st (the totals of several line spaces). */
static void
add_stats(sdr_interp_stats_t *st, const sdr_interp_stats_t *g)
{
  st->trees += g->trees;
  st->rays += g->rays;
  st->interpolated += g->interpolated;
  st->marched_depth += g->marched_depth;
  st->marched_not_final += g->marched_not_final;
  st->marched_eye_inside += g->marched_eye_inside;
  st->marched_clipped += g->marched_clipped;
  st->marched_resolution += g->marched_resolution;
  st->hanging_answers += g->hanging_answers;
  st->samples += g->samples;
  st->new_samples += g->new_samples;
  st->discarded_samples += g->discarded_samples;
  st->resamples += g->resamples;
  st->nodes += g->nodes;
  st->leaves += g->leaves;
  st->final_leaves += g->final_leaves;
  st->vertices += g->vertices;
  st->bisections += g->bisections;
  st->prunes += g->prunes;
  st->bytes += g->bytes;
  st->peak_bytes += g->peak_bytes;
  if (g->max_level > st->max_level)
    st->max_level = g->max_level;
  st->cracks.final_leaves += g->cracks.final_leaves;
  st->cracks.cracked_leaves += g->cracks.cracked_leaves;
  st->cracks.answered += g->cracks.answered;
  st->cracks.cracked_answers += g->cracks.cracked_answers;
  st->sample_seconds += g->sample_seconds;
  st->query_seconds += g->query_seconds;
  st->march_seconds += g->march_seconds;
  st->compared += g->compared;
  st->err_color_sum += g->err_color_sum;
  st->err_opacity_sum += g->err_opacity_sum;
  if (g->err_color_max > st->err_color_max)
    st->err_color_max = g->err_color_max;
  if (g->err_opacity_max > st->err_opacity_max)
    st->err_opacity_max = g->err_opacity_max;
  st->compare_seconds += g->compare_seconds;
  st->reused_samples += g->reused_samples;
  st->memo_vertices += g->memo_vertices;
  st->memo_bytes += g->memo_bytes;
}

/* sdr_interp_stats or sdr_interp_counters over the groups of ip. */
static void
group_stats(const sdr_interp_t *ip, sdr_interp_stats_t *st,
            void (*each)(const sdr_interp_t *, sdr_interp_stats_t *))
{
  int g;
  memset(st, 0, sizeof *st);
  for (g = 0; g < ip->n_groups; g++) {
    sdr_interp_stats_t gs;
    each(ip->group[g], &gs);
    add_stats(st, &gs);
  }
  st->index = ip->o.index;
  st->channels = ip->channels;
  st->passes = ip->passes;
  st->unfinished = ip->unfinished;
  st->seconds = ip->seconds;
  st->refine_seconds = ip->refine_seconds;
  st->groups = ip->n_groups;
}

void
sdr_interp_stats(const sdr_interp_t *ip, sdr_interp_stats_t *st)
{
  const tls_t *t;
  int c;
  if (ip->n_groups) {
    group_stats(ip, st, sdr_interp_stats);
    return;
  }
  memset(st, 0, sizeof *st);
  st->groups = 1;
  st->index = ip->o.index;
  st->channels = ip->channels;
  st->passes = ip->passes;
  st->unfinished = ip->unfinished;
  st->seconds = ip->seconds;
  st->refine_seconds = ip->refine_seconds;
  for (c = 0; c < SDR_RAYMAP_CLASSES; c++) {
    idx_stats_t ts;
    sd_crack_stats_t cs;
    if (!index_stats(ip, c, &ts, &cs))
      continue;
    st->trees++;
    st->samples += ts.samples;
    st->discarded_samples += ts.discarded;
    st->resamples += ts.resamples;
    st->nodes += ts.nodes;
    st->leaves += ts.leaves;
    st->final_leaves += ts.final_leaves;
    st->vertices += ts.vertices;
    st->bisections += ts.bisections;
    st->prunes += ts.prunes;
    st->bytes += ts.bytes;
    st->peak_bytes += ts.peak_bytes;
    if (ts.max_level > st->max_level)
      st->max_level = ts.max_level;
    st->cracks.final_leaves += cs.final_leaves;
    st->cracks.cracked_leaves += cs.cracked_leaves;
    st->cracks.answered += cs.answered;
    st->cracks.cracked_answers += cs.cracked_answers;
  }
  for (c = 0; c < SDR_RAYMAP_CLASSES; c++)
    if (ip->memo[c]) {
      st->memo_vertices += sd_verts_count(ip->memo[c]);
      st->memo_bytes += sd_verts_bytes(ip->memo[c]);
    }
  for (t = ip->tls_list; t; t = t->next) {
    add_ray_counters(t, st);
    st->sample_seconds += t->sample_seconds;
    st->query_seconds += t->query_seconds;
    st->march_seconds += t->march_seconds;
    st->compared += t->compared;
    st->err_color_sum += t->ec_sum;
    st->err_opacity_sum += t->eo_sum;
    if (t->ec_max > st->err_color_max)
      st->err_color_max = t->ec_max;
    if (t->eo_max > st->err_opacity_max)
      st->err_opacity_max = t->eo_max;
    st->compare_seconds += t->compare_seconds;
  }
}

void
sdr_interp_counters(const sdr_interp_t *ip, sdr_interp_stats_t *st)
{
  const tls_t *t;
  if (ip->n_groups) {
    group_stats(ip, st, sdr_interp_counters);
    return;
  }
  memset(st, 0, sizeof *st);
  st->groups = 1;
  st->index = ip->o.index;
  st->channels = ip->channels;
  st->passes = ip->passes;
  st->unfinished = ip->unfinished;
  st->seconds = ip->seconds;
  st->refine_seconds = ip->refine_seconds;
  for (t = ip->tls_list; t; t = t->next)
    add_ray_counters(t, st);
}

/* Compatible mode: move the samples of every tree into the memo and drop the trees, so that the
 * next render refines its mesh from the roots (answering samples from the memo). 0, or -1 out of
 * memory (nothing lost: the trees that were not moved yet are kept). */
static int
trees_to_memo(sdr_interp_t *ip)
{
  int c;
  for (c = 0; c < SDR_RAYMAP_CLASSES; c++) {
    const sd_verts_t *v;
    size_t cur = 0;
    sd_key_t key;
    const float *vals;
    int k = ip->guard_at + ip->guard; /* every channel of a sample: smoke, surface, guard */
    if (!ip->idx[c].sd)
      continue;
    v = sd_tree_verts(ip->idx[c].sd);
    if (ip->memo[c] && memcmp(&ip->memo_map[c], &ip->map[c], sizeof ip->map[c]) != 0) {
      sd_verts_destroy(ip->memo[c]); /* samples of another line space: of no use now */
      ip->memo[c] = NULL;
    }
    ip->memo_map[c] = ip->map[c];
    if (!ip->memo[c] && sd_verts_new(k, sd_verts_count(v), NULL, &ip->memo[c]) != SD_OK)
      return -1;
    if (sd_verts_reserve(ip->memo[c], sd_verts_count(v)) != SD_OK)
      return -1;
    while ((vals = sd_verts_next(v, &cur, &key)) != NULL) {
      float *dst;
      int created;
      if (sd_verts_insert(ip->memo[c], key, &dst, &created) != SD_OK)
        return -1;
      if (created)
        memcpy(dst, vals, (size_t)k * sizeof *dst);
    }
    index_destroy(&ip->idx[c]);
  }
  reset_counters(ip, 0);
  return 0;
}

int
sdr_interp_new_frame(sdr_interp_t *ip, char *err, size_t errlen)
{
  int g;
  ip->refined_for = NULL;
  for (g = 0; g < ip->n_groups; g++)
    if (sdr_interp_new_frame(ip->group[g], err, errlen) != 0)
      return -1;
  if (ip->o.mode != SDR_MODE_COMPATIBLE || ip->o.index != SDR_INDEX_SDTREE)
    return 0;
  if (trees_to_memo(ip) != 0) {
    snprintf(err, errlen, "out of memory for the samples kept across frames");
    return -1;
  }
  return 0;
}

const sd_tree_t *
sdr_interp_tree(const sdr_interp_t *ip, int cls)
{
  if (ip->n_groups)
    return sdr_interp_tree(ip->group[0], cls);
  return cls >= 0 && cls < SDR_RAYMAP_CLASSES ? ip->idx[cls].sd : NULL;
}

const struct sdr_pixmap *
sdr_interp_pixmap(const sdr_interp_t *ip)
{
  if (ip->n_groups)
    return sdr_interp_pixmap(ip->group[0]);
  return ip->pixmap.px ? &ip->pixmap : NULL;
}

const sd_kdtree_t *
sdr_interp_kdtree(const sdr_interp_t *ip, int cls)
{
  if (ip->n_groups)
    return sdr_interp_kdtree(ip->group[0], cls);
  return cls >= 0 && cls < SDR_RAYMAP_CLASSES ? ip->idx[cls].kd : NULL;
}

/* ---- files -------------------------------------------------------------------------------- */

static const char *const class_suffix[SDR_RAYMAP_CLASSES] = {"px", "nx", "py", "ny", "pz", "nz"};

typedef struct aux_ctx {
  const leaf_err_t *m;
} aux_ctx_t;

static float
node_aux(void *user, const sd_node_t *node)
{
  const aux_ctx_t *a = user;
  return leaf_err_get(a->m, node->key);
}

static int
dump_one(const sdr_interp_t *ip, int c, const char *path, char *err, size_t errlen)
{
  aux_ctx_t a;
  char msg[512];
  const char *to = path;
  sigset_t block, old;
  int masked;
  sd_status_t st;
  a.m = &ip->leaf_err[c];
  /* with staged outputs (fileio.h) libsd writes the staged temporary, renamed at commit */
  if (sdr_outputs_active() && sdr_outputs_temp(path, &to, err, errlen) != 0)
    return -1;
  /* libsd's own temporary beside it is unknown to the staged set's signal handler: hold the
   * ending signals off while it exists */
  sigemptyset(&block);
  sigaddset(&block, SIGINT);
  sigaddset(&block, SIGTERM);
  sigaddset(&block, SIGHUP);
  sigaddset(&block, SIGQUIT);
  masked = pthread_sigmask(SIG_BLOCK, &block, &old) == 0;
  st = sd_tree_dump(ip->idx[c].sd, to, node_aux, &a, msg, sizeof msg);
  if (masked)
    pthread_sigmask(SIG_SETMASK, &old, NULL);
  if (st != SD_OK) {
    /* libsd names the file it wrote: say the output's name, not its staged temporary's */
    const char *at = to != path ? strstr(msg, to) : NULL;
    if (at != NULL)
      snprintf(err, errlen, "%.*s%s%s", (int)(at - msg), msg, path, at + strlen(to));
    else
      snprintf(err, errlen, "%s", msg);
    return -1;
  }
  return 0;
}

static int
class_path(char *buf, size_t n, const char *prefix, int c)
{
  int k = snprintf(buf, n, "%s.%s", prefix, class_suffix[c]);
  return k > 0 && (size_t)k < n ? 0 : -1;
}

/* The file prefix of group g: the prefix itself for the first, "<prefix>.g<g+1>" for the others
 * (so that a scene with one group keeps the plain names). */
static int
group_prefix(char *buf, size_t n, const char *prefix, int g)
{
  int k = g == 0 ? snprintf(buf, n, "%s", prefix) : snprintf(buf, n, "%s.g%d", prefix, g + 1);
  return k > 0 && (size_t)k < n ? 0 : -1;
}

/* Run save or load for every group of ip; the number of files, or -1. */
static int
each_group_file(sdr_interp_t *ip, const char *prefix, char *err, size_t errlen,
                int (*fn)(sdr_interp_t *, const char *, char *, size_t))
{
  char gp[4096];
  int g, n = 0, k;
  for (g = 0; g < ip->n_groups; g++) {
    if (group_prefix(gp, sizeof gp, prefix, g) != 0) {
      snprintf(err, errlen, "%s: file name too long", prefix);
      return -1;
    }
    if ((k = fn(ip->group[g], gp, err, errlen)) < 0)
      return -1;
    n += k;
  }
  return n;
}

static int
save_one(sdr_interp_t *ip, const char *prefix, char *err, size_t errlen)
{
  return sdr_interp_save(ip, prefix, err, errlen);
}

int
sdr_interp_save(const sdr_interp_t *ip, const char *prefix, char *err, size_t errlen)
{
  char path[4096];
  int c, n = 0;
  if (ip->n_groups) /* files are only read here: the cast lets one walker serve load too */
    return each_group_file((sdr_interp_t *)ip, prefix, err, errlen, save_one);
  if (no_kd_files(ip, "--save-tree", err, errlen) != 0)
    return -1;
  for (c = 0; c < SDR_RAYMAP_CLASSES; c++) {
    if (!ip->idx[c].sd)
      continue;
    if (class_path(path, sizeof path, prefix, c) != 0) {
      snprintf(err, errlen, "%s: file name too long", prefix);
      return -1;
    }
    if (dump_one(ip, c, path, err, errlen) != 0)
      return -1;
    n++;
  }
  return n;
}

static sdr_mode_t
mode_of_tree(sd_refine_mode_t m)
{
  return m == SD_REFINE_COMPATIBLE ? SDR_MODE_COMPATIBLE
         : m == SD_REFINE_NONE     ? SDR_MODE_NONE
                                   : SDR_MODE_ON_DEMAND;
}

/* Does loaded tree t fit class c of this scene (its domain) and the options (its parameters)?
 * adopt: take its parameters as the options (the first tree loaded: libsd keeps a dump's
 * parameters, so the options must say what is really used); else they must be equal. */
static int
check_loaded(sdr_interp_t *ip, int c, const sd_tree_t *t, const sd_tree_params_t *want, int adopt,
             const char *path, char *err, size_t errlen)
{
  const sd_tree_params_t *lp = sd_tree_params(t);
  const int k = ip->channels;
  int j;
  if (lp->channels != ip->guard_at + ip->guard) {
    snprintf(err, errlen, "%s: the tree has %d channels, this scene and options need %d", path,
             lp->channels, ip->guard_at + ip->guard);
    return -1;
  }
  for (j = 0; j < 4; j++)
    if (lp->domain_lo[j] != want->domain_lo[j] || lp->domain_hi[j] != want->domain_hi[j]) {
      snprintf(err, errlen,
               "%s: the tree covers [%g, %g] on line axis %d, but class %s here "
               "needs [%g, %g] (made for another media box or view, or from inside the box)",
               path, lp->domain_lo[j], lp->domain_hi[j], j, sdr_raymap_class_name(c),
               want->domain_lo[j], want->domain_hi[j]);
      return -1;
    }
  if (adopt) {
    /* the dump keeps the threshold in the units it was made in: the display tolerance, or the
     * absolute threshold (tree_threshold); it is taken as this render's units say */
    if (ip->o.tolerance > 0.0)
      ip->o.tolerance = lp->threshold;
    else
      ip->o.threshold = lp->threshold;
    ip->o.depth = lp->max_depth;
    ip->o.distance = lp->distance;
    ip->o.mode = mode_of_tree(lp->mode);
    ip->o.weight_color = lp->weights[0];
    ip->o.weight_opacity = lp->weights[k / 2];
    return 0;
  }
  if (lp->threshold != tree_threshold(ip) || lp->max_depth != ip->o.depth ||
      lp->distance != ip->o.distance || mode_of_tree(lp->mode) != ip->o.mode ||
      lp->weights[0] != (float)ip->o.weight_color ||
      lp->weights[k / 2] != (float)ip->o.weight_opacity) {
    snprintf(err, errlen,
             "%s: made with other parameters (threshold %g, depth %d, mode %s) than "
             "the trees loaded before it (threshold %g, depth %d, mode %s)",
             path, lp->threshold, lp->max_depth, sdr_mode_name(mode_of_tree(lp->mode)),
             tree_threshold(ip), ip->o.depth, sdr_mode_name(ip->o.mode));
    return -1;
  }
  return 0;
}

int
sdr_interp_load(sdr_interp_t *ip, const char *prefix, char *err, size_t errlen)
{
  char path[4096];
  int c, n = 0;
  if (ip->n_groups) {
    n = each_group_file(ip, prefix, err, errlen, sdr_interp_load);
    ip->o = ip->group[0]->o; /* a loaded tree's parameters are the options (as below) */
    return n;
  }
  if (no_kd_files(ip, "--load-tree", err, errlen) != 0)
    return -1;
  for (c = 0; c < SDR_RAYMAP_CLASSES; c++) {
    sd_tree_params_t p;
    sd_tree_t *t;
    char msg[512];
    struct stat st;
    if (class_path(path, sizeof path, prefix, c) != 0) {
      snprintf(err, errlen, "%s: file name too long", prefix);
      return -1;
    }
    /* a name that is not there is a class without a tree; anything else is loaded (never
     * opened here: a FIFO would block the open; libsd refuses it without blocking) */
    if (lstat(path, &st) != 0 && errno == ENOENT)
      continue;
    tree_params(ip, c, &p);
    if (sd_tree_load(path, &p, &t, msg, sizeof msg) != SD_OK) {
      snprintf(err, errlen, "%s", msg);
      return -1;
    }
    if (check_loaded(ip, c, t, &p, n == 0, path, err, errlen) != 0) {
      sd_tree_destroy(t);
      return -1;
    }
    /* its resolution stops stay as the saving render decided them: for the same view (the
     * only one an eye-space tree loads for) they are what this render would decide again */
    sd_tree_destroy(ip->idx[c].sd);
    ip->idx[c].sd = t;
    n++;
  }
  reset_counters(ip, 0);
  /* compatible: the loaded trees supply samples, the mesh is refined for the image (so the
   * image is that of a render from scratch, whatever trees were loaded) */
  if (sdr_interp_new_frame(ip, err, errlen) != 0)
    return -1;
  return n;
}

int
sdr_interp_dump(const sdr_interp_t *ip, const char *path, int *cls, char *err, size_t errlen)
{
  int c, best = -1;
  uint64_t most = 0;
  if (ip->n_groups) {
    /* the group whose trees answered the most rays (its pixel map holds its pieces only) */
    int g, gbest = 0;
    long long rays = -1;
    for (g = 0; g < ip->n_groups; g++) {
      sdr_interp_stats_t gs;
      sdr_interp_counters(ip->group[g], &gs);
      if (gs.rays > rays)
        rays = gs.rays, gbest = g;
    }
    return sdr_interp_dump(ip->group[gbest], path, cls, err, errlen);
  }
  if (no_kd_files(ip, "--dump", err, errlen) != 0)
    return -1;
  for (c = 0; c < SDR_RAYMAP_CLASSES; c++)
    if (ip->idx[c].sd) {
      sd_tree_stats_t st;
      sd_tree_stats(ip->idx[c].sd, &st);
      if (best < 0 || st.queries > most)
        best = c, most = st.queries;
    }
  if (best < 0) {
    snprintf(err, errlen, "%s: no tree to dump (no ray met the media box)", path);
    return -1;
  }
  if (cls)
    *cls = best;
  if (dump_one(ip, best, path, err, errlen) != 0)
    return -1;
  if (ip->pixmap.px) {
    char mp[4096];
    sd_tree_stats_t st;
    int k = snprintf(mp, sizeof mp, "%s.pixels", path);
    if (k < 0 || (size_t)k >= sizeof mp) {
      snprintf(err, errlen, "%s: file name too long", path);
      return -1;
    }
    sd_tree_stats(ip->idx[best].sd, &st);
    /* a const interp: the map's header is filled on a copy of the struct, records shared */
    {
      sdr_pixmap_t m = ip->pixmap;
      m.dump_class = best;
      m.dump_nodes = st.nodes;
      m.dump_vertices = st.vertices;
      if (sdr_pixmap_write(&m, mp, err, errlen) != 0)
        return -1;
    }
  }
  return 0;
}
