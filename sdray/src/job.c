/* job.c: crops, frames and the animation clock, the trees kept across them (see job.h). */
#include "job.h"

#include <errno.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "fileio.h"
#include "interp_cli.h"
#include "json.h"

#define ERRLEN 1024

/* ---- the sequence ------------------------------------------------------------------------ */

void
sdr_sequence_from_cli(const sdr_cli_t *c, sdr_sequence_t *q)
{
  memset(q, 0, sizeof *q);
  q->final_clock = 1.0;
  if (c->has_clock) {
    q->has_clock = 1;
    q->clock = c->clock;
    return;
  }
  if (!c->has_frames)
    return;
  q->animated = 1;
  q->first = c->frame_first;
  q->last = c->frame_last;
  q->initial_frame = c->has_initial_frame ? c->initial_frame : c->frame_first < 1 ? 0 : 1;
  q->final_frame = c->has_final_frame ? c->final_frame : c->frame_last;
  q->initial_clock = c->has_initial_clock ? c->initial_clock : 0.0;
  q->final_clock = c->has_final_clock ? c->final_clock : 1.0;
  q->cyclic = c->cyclic;
}

void
sdr_sequence_anim(const sdr_sequence_t *q, int f, sdr_anim_t *a)
{
  int span;
  sdr_anim_init(a);
  if (!q->animated) {
    a->clock = q->has_clock ? q->clock : 0.0;
    return;
  }
  span = q->final_frame - q->initial_frame + (q->cyclic ? 1 : 0);
  a->clock_on = 1;
  a->frame_number = f;
  a->initial_frame = q->initial_frame;
  a->final_frame = q->final_frame;
  a->initial_clock = q->initial_clock;
  a->final_clock = q->final_clock;
  a->clock_delta = span > 0 ? (q->final_clock - q->initial_clock) / span : 0.0;
  a->clock =
      span > 0 ? q->initial_clock + (f - q->initial_frame) * a->clock_delta : q->initial_clock;
}

int
sdr_frame_path(char *buf, size_t n, const char *out, const sdr_sequence_t *q, int f)
{
  const char *dot = strrchr(out, '.'), *slash = strrchr(out, '/');
  int digits = 1, k, v;
  if (!q->animated) {
    k = snprintf(buf, n, "%s", out);
    return k >= 0 && (size_t)k < n ? 0 : -1;
  }
  for (v = q->final_frame; v >= 10; v /= 10)
    digits++;
  if (dot && (!slash || dot > slash))
    k = snprintf(buf, n, "%.*s%0*d%s", (int)(dot - out), out, digits, f, dot);
  else
    k = snprintf(buf, n, "%s%0*d", out, digits, f);
  return k >= 0 && (size_t)k < n ? 0 : -1;
}

/* floor(f * side) with a little slack for fractions that are not exact in binary */
static int
frac_pixel(double f, int side)
{
  return (int)floor(f * side + 1e-9);
}

int
sdr_region_resolve(const sdr_cli_t *c, int width, int height, int box[4], char *err, size_t errlen)
{
  sdr_render_opts_t o;
  sdr_render_opts_init(&o);
  if (c->has_region) {
    memcpy(o.region, c->region, sizeof o.region);
  } else if (c->has_region_frac) {
    o.region[0] = frac_pixel(c->region_frac[0], width);
    o.region[1] = frac_pixel(c->region_frac[1], height);
    o.region[2] = frac_pixel(c->region_frac[2], width);
    o.region[3] = frac_pixel(c->region_frac[3], height);
    if (o.region[0] >= o.region[2] || o.region[1] >= o.region[3]) {
      snprintf(err, errlen, "--region-frac %g,%g,%g,%g is less than a pixel of the %dx%d image",
               c->region_frac[0], c->region_frac[1], c->region_frac[2], c->region_frac[3], width,
               height);
      return -1;
    }
  }
  return sdr_render_region(&o, width, height, box, err, errlen);
}

int
sdr_job_wanted(const sdr_cli_t *c)
{
  return c->has_frames || c->has_clock || c->has_region || c->has_region_frac;
}

/* ---- the job ------------------------------------------------------------------------------ */

struct sdr_job {
  const sdr_cli_t *cli;
  int warn, no_trees;
  sdr_sequence_t seq;
  int frame, kept;
  sdr_scene_t *scene; /* the current frame (owned) */
  sdr_renderer_t *r;
  sdr_scene_t *smoke_scene; /* the scene the trees sample (owned; may be the current one) */
  sdr_renderer_t *smoke_r;
  sdr_interp_t *ip;     /* NULL in march mode */
  sdr_interp_opts_t io; /* the interpolation options of the current frame */
  int has_io;           /* the current frame is in an interpolation mode */
  int loaded;           /* --load-tree done */
  int warned_media, warned_restart;
};

static void
scene_release(sdr_scene_t *s, sdr_renderer_t *r)
{
  sdr_renderer_destroy(r);
  if (s) {
    sdr_scene_free(s);
    free(s);
  }
}

static void
smoke_release(sdr_job_t *j)
{
  sdr_interp_destroy(j->ip);
  j->ip = NULL;
  if (j->smoke_scene && j->smoke_scene != j->scene)
    scene_release(j->smoke_scene, j->smoke_r);
  j->smoke_scene = NULL;
  j->smoke_r = NULL;
}

int
sdr_job_new(const sdr_cli_t *cli, unsigned flags, sdr_job_t **out, char *msg, size_t n)
{
  sdr_job_t *j = calloc(1, sizeof *j);
  *out = NULL;
  if (!j) {
    snprintf(msg, n, "sdray: error: out of memory");
    return SDR_EXIT_FAILURE;
  }
  j->cli = cli;
  j->warn = (flags & SDR_JOB_WARN) != 0;
  j->no_trees = (flags & SDR_JOB_NO_TREES) != 0;
  sdr_sequence_from_cli(cli, &j->seq);
  j->frame = -1;
  *out = j;
  return SDR_EXIT_OK;
}

void
sdr_job_destroy(sdr_job_t *j)
{
  if (!j)
    return;
  smoke_release(j);
  scene_release(j->scene, j->r);
  free(j);
}

const sdr_sequence_t *
sdr_job_sequence(const sdr_job_t *j)
{
  return &j->seq;
}

const sdr_scene_t *
sdr_job_scene(const sdr_job_t *j)
{
  return j->scene;
}

int
sdr_job_frame_number(const sdr_job_t *j)
{
  return j->frame;
}

int
sdr_job_trees_kept(const sdr_job_t *j)
{
  return j->kept;
}

const sdr_interp_t *
sdr_job_interp(const sdr_job_t *j)
{
  return j->ip;
}

const sdr_interp_opts_t *
sdr_job_interp_opts(const sdr_job_t *j)
{
  return j->has_io ? &j->io : NULL;
}

/* The scene as the sampled function sees it: its canonical print without the camera, the image
 * settings and what only surfaces use (background, ambient light). Two scenes with the same text
 * have the same smoke to 10 significant digits. malloc'd, or NULL. */
static char *
smoke_text(const sdr_scene_t *s)
{
  sdr_scene_t t = *s; /* shallow: only read */
  sdr_scene_t d;
  char *text = NULL;
  size_t len = 0;
  FILE *f;
  sdr_scene_init(&d);
  t.camera = d.camera;
  t.has_camera = 0;
  t.settings = d.settings;
  t.background = d.background;
  t.ambient_light = d.ambient_light;
  f = open_memstream(&text, &len);
  if (!f)
    return NULL;
  sdr_scene_print(&t, f);
  if (fclose(f) != 0) {
    free(text);
    return NULL;
  }
  return text;
}

static int
same_smoke(const sdr_scene_t *a, const sdr_scene_t *b)
{
  char *ta = smoke_text(a), *tb = smoke_text(b);
  int same = ta && tb && strcmp(ta, tb) == 0;
  free(ta);
  free(tb);
  return same;
}

/* The options that shape the trees are the same. */
static int
same_interp_opts(const sdr_interp_opts_t *a, const sdr_interp_opts_t *b)
{
  return a->index == b->index && a->mode == b->mode && a->passes == b->passes &&
         a->threshold == b->threshold && a->depth == b->depth && a->cache_bytes == b->cache_bytes &&
         a->distance == b->distance && a->weight_color == b->weight_color &&
         a->weight_opacity == b->weight_opacity && a->compare == b->compare &&
         a->max_refine_passes == b->max_refine_passes && a->min_extent == b->min_extent &&
         a->record_pixels == b->record_pixels;
}

/* Frame f's scene: parsed at its clock, the command line applied, the camera stepped. */
static int
load_frame_scene(sdr_job_t *j, int f, sdr_scene_t **out, char *msg, size_t n)
{
  const sdr_cli_t *c = j->cli;
  sdr_anim_t a;
  sdr_scene_t *s = malloc(sizeof *s);
  char err[ERRLEN];
  *out = NULL;
  if (!s) {
    snprintf(msg, n, "sdray: error: out of memory");
    return SDR_EXIT_FAILURE;
  }
  sdr_sequence_anim(&j->seq, f, &a);
  if (sdr_scene_load_anim(c->scene_path, &a, s, err, sizeof err) != 0) {
    snprintf(msg, n, "%s", err); /* already "file:line:col: error: ..." */
    scene_release(s, NULL);
    return SDR_EXIT_SCENE;
  }
  sdr_cli_apply(c, &s->settings);
  if (j->seq.animated && (c->has_camera_step || c->has_look_step)) {
    const double *cs = c->camera_step, *ls = c->look_step; /* zero when not given */
    int k = f - j->seq.initial_frame;
    s->camera.location.x += k * cs[0];
    s->camera.location.y += k * cs[1];
    s->camera.location.z += k * cs[2];
    s->camera.look_at.x += k * (cs[0] + ls[0]);
    s->camera.look_at.y += k * (cs[1] + ls[1]);
    s->camera.look_at.z += k * (cs[2] + ls[2]);
  }
  if (s->settings.mode != SDR_MODE_MARCH && !s->media.present) {
    /* nothing to interpolate: the march of every ray is exact and costs nothing */
    if (j->warn && !j->warned_media)
      fprintf(stderr,
              "%s: warning: mode %s: the scene has no media, so there is nothing to "
              "interpolate; rendering as march\n",
              c->scene_path, sdr_mode_name(s->settings.mode));
    j->warned_media = 1;
    s->settings.mode = SDR_MODE_MARCH;
  }
  if (s->settings.mode == SDR_MODE_MARCH && (c->dump_tree || c->save_tree || c->load_tree)) {
    /* options that promise a tree file: a usage error when no tree is made */
    snprintf(msg, n,
             "sdray: error: %s needs an interpolating mode (--mode compatible, on_demand "
             "or none): %s",
             c->dump_tree   ? "--dump"
             : c->save_tree ? "--save-tree"
                            : "--load-tree",
             s->media.present ? "the mode is march" : "the scene has no media");
    scene_release(s, NULL);
    return SDR_EXIT_USAGE;
  }
  *out = s;
  return SDR_EXIT_OK;
}

/* The trees for the current frame: kept when the smoke and the options are those of the trees
 * held, else made again (loading --load-tree the first time). */
static int
frame_trees(sdr_job_t *j, char *msg, size_t n)
{
  const sdr_cli_t *c = j->cli;
  sdr_interp_opts_t io;
  char err[ERRLEN];
  if (sdr_interp_opts_from_cli(c, j->scene, &io, err, sizeof err) != 0) {
    snprintf(msg, n, "sdray: error: %.900s", err);
    return SDR_EXIT_USAGE;
  }
  if (j->no_trees) {
    j->io = io;
    j->has_io = 1;
    return SDR_EXIT_OK;
  }
  if (j->ip && same_interp_opts(&io, &j->io) && same_smoke(j->smoke_scene, j->scene)) {
    j->kept = 1;
    if (sdr_interp_new_frame(j->ip, err, sizeof err) != 0) {
      snprintf(msg, n, "sdray: error: frame %d: %s", j->frame, err);
      return SDR_EXIT_FAILURE;
    }
    return SDR_EXIT_OK;
  }
  if (j->ip && j->warn && !j->warned_restart && !c->quiet)
    fprintf(stderr,
            "sdray: frame %d: the smoke, the lights or the solids moved: the trees "
            "start again (and at every such frame)\n",
            j->frame);
  if (j->ip)
    j->warned_restart = 1;
  smoke_release(j);
  j->io = io;
  j->has_io = 1;
  j->smoke_scene = j->scene;
  j->smoke_r = j->r;
  if (sdr_interp_new(j->r, &io, &j->ip, err, sizeof err) != 0) {
    snprintf(msg, n, "%s: error: %s", c->scene_path, err);
    return SDR_EXIT_SCENE;
  }
  if (c->load_tree && !j->loaded) {
    int k = sdr_interp_load(j->ip, c->load_tree, err, sizeof err);
    j->loaded = 1;
    if (k < 0) {
      snprintf(msg, n, "sdray: error: --load-tree: %s", err);
      return SDR_EXIT_FAILURE;
    }
    if (k == 0) {
      snprintf(msg, n, "sdray: error: --load-tree: no file %s.px .. %s.nz exists", c->load_tree,
               c->load_tree);
      return SDR_EXIT_FAILURE;
    }
    if (j->warn && !c->quiet)
      fprintf(stderr, "sdray: loaded %d tree%s from %s.*\n", k, k == 1 ? "" : "s", c->load_tree);
  }
  return SDR_EXIT_OK;
}

int
sdr_job_frame(sdr_job_t *j, int f, char *msg, size_t n)
{
  sdr_scene_t *s;
  sdr_renderer_t *r;
  char err[ERRLEN];
  int rc = load_frame_scene(j, f, &s, msg, n);
  if (rc != SDR_EXIT_OK)
    return rc;
  if (sdr_renderer_new(s, &r, err, sizeof err) != 0) {
    snprintf(msg, n, "%s: error: %s", j->cli->scene_path, err);
    scene_release(s, NULL);
    return SDR_EXIT_SCENE;
  }
  if (j->scene != j->smoke_scene)
    scene_release(j->scene, j->r);
  j->scene = s;
  j->r = r;
  j->frame = f;
  j->kept = 0;
  j->has_io = 0;
  if (s->settings.mode == SDR_MODE_MARCH) {
    smoke_release(j);
    return SDR_EXIT_OK;
  }
  rc = frame_trees(j, msg, n);
  if (rc == SDR_EXIT_OK && j->ip && j->warn && sdr_interp_eye_inside(j->ip, j->r))
    fprintf(stderr,
            "sdray: warning: %sthe eye <%g, %g, %g> is inside the media box: the sd-tree "
            "holds whole-segment integrals, so every ray is marched\n",
            j->seq.animated ? "this frame: " : "", s->camera.location.x, s->camera.location.y,
            s->camera.location.z);
  return rc;
}

int
sdr_job_render(sdr_job_t *j, const int box[4], const sdr_render_opts_t *ro, sdr_image_t *img,
               sdr_render_stats_t *st, char *msg, size_t n)
{
  sdr_render_opts_t o;
  char err[ERRLEN];
  int rc;
  memset(img, 0, sizeof *img);
  if (ro)
    o = *ro;
  else
    sdr_render_opts_init(&o);
  if (box)
    memcpy(o.region, box, sizeof o.region);
  else
    memset(o.region, 0, sizeof o.region);
  if (j->has_io && !j->ip) {
    snprintf(msg, n, "sdray: error: this job reads scenes only (no trees)");
    return SDR_EXIT_FAILURE;
  }
  if (j->ip)
    rc = sdr_interp_render(j->ip, j->r, &o, img, st, err, sizeof err);
  else
    rc = sdr_render_with(j->r, &o, img, st, err, sizeof err);
  if (rc != 0) {
    snprintf(msg, n, "sdray: error: render failed: %s", err);
    return SDR_EXIT_FAILURE;
  }
  return SDR_EXIT_OK;
}

void
sdr_job_identity(const sdr_job_t *j, char *buf, size_t n)
{
  const sdr_settings_t *s = &j->scene->settings;
  const char *dist[] = {"max", "euclidean", "sum"};
  size_t k;
  int w =
      snprintf(buf, n, "sdray %s; scene %s; size %dx%d; rays %d; mode %s", SD_VERSION_STRING,
               j->cli->scene_path, s->width, s->height, s->rays_per_pixel, sdr_mode_name(s->mode));
  k = w > 0 ? (size_t)w : 0;
  if (j->has_io && k < n) {
    const sdr_interp_opts_t *o = &j->io;
    w = snprintf(buf + k, n - k,
                 "; index %s; threshold %.17g; depth %d; passes %d; distance %s; weights %.17g "
                 "%.17g; cache %lu",
                 sdr_index_name(o->index), o->threshold, o->depth, o->passes,
                 dist[o->distance >= 0 && o->distance <= 2 ? o->distance : 0], o->weight_color,
                 o->weight_opacity, (unsigned long)o->cache_bytes);
    k += w > 0 ? (size_t)w : 0;
  }
  if ((j->seq.animated || j->seq.has_clock) && k < n) {
    sdr_anim_t a;
    sdr_sequence_anim(&j->seq, j->frame, &a);
    snprintf(buf + k, n - k, "; frame %d; clock %.17g", a.frame_number, a.clock);
  }
}

int
sdr_job_write(const sdr_job_t *j, const sdr_image_t *img, const int box[4],
              const sdr_write_opts_t *wo, const char *path, char *msg, size_t n)
{
  const sdr_settings_t *s = &j->scene->settings;
  sdr_write_opts_t w = *wo;
  char comment[512], id[1024], err[ERRLEN];
  int k =
      snprintf(comment, sizeof comment, "sdray %s, %s, mode %s, %d rays per pixel",
               SD_VERSION_STRING, j->cli->scene_path, sdr_mode_name(s->mode), s->rays_per_pixel);
  if (j->seq.animated && k > 0 && (size_t)k < sizeof comment)
    snprintf(comment + k, sizeof comment - (size_t)k, ", frame %d", j->frame);
  sdr_job_identity(j, id, sizeof id);
  w.comment = comment;
  w.job = id;
  if (box && (box[0] != 0 || box[1] != 0 || box[2] != s->width || box[3] != s->height)) {
    w.crop_x0 = box[0];
    w.crop_y0 = box[1];
    w.full_width = s->width;
    w.full_height = s->height;
  }
  if (sdr_image_write(img, &w, path, err, sizeof err) != 0) {
    snprintf(msg, n, "sdray: error: %.900s", err);
    return SDR_EXIT_FAILURE;
  }
  return SDR_EXIT_OK;
}

int
sdr_job_finish(sdr_job_t *j, char *msg, size_t n)
{
  const sdr_cli_t *c = j->cli;
  char err[ERRLEN];
  if (!j->ip)
    return SDR_EXIT_OK;
  if (c->save_tree && sdr_interp_save(j->ip, c->save_tree, err, sizeof err) < 0) {
    snprintf(msg, n, "sdray: error: --save-tree: %s", err);
    return SDR_EXIT_FAILURE;
  }
  if (c->dump_tree) {
    int cls;
    if (sdr_interp_dump(j->ip, c->dump_tree, &cls, err, sizeof err) != 0) {
      snprintf(msg, n, "sdray: error: --dump: %s", err);
      return SDR_EXIT_FAILURE;
    }
    if (j->warn && !c->quiet)
      fprintf(stderr, "sdray: wrote the %s tree to %s and its pixel map to %s.pixels\n",
              sdr_raymap_class_name(cls), c->dump_tree, c->dump_tree);
  }
  return SDR_EXIT_OK;
}

/* ---- the run of sdray --------------------------------------------------------------------- */

int
sdr_job_reference(const sdr_job_t *j, const char *path, const sdr_image_t *img, const int box[4],
                  double out[4], char *msg, size_t n)
{
  const int width = j->scene->settings.width, height = j->scene->settings.height;
  sdr_image_t ref = {0, 0, NULL};
  char err[ERRLEN];
  int ox, oy;
  if (sdr_image_read(path, &ref, err, sizeof err) != 0) {
    snprintf(msg, n, "sdray: error: %.900s", err);
    sdr_image_free(&ref);
    return SDR_EXIT_FAILURE;
  }
  if (ref.width == img->width && ref.height == img->height) {
    ox = oy = 0;
  } else if (ref.width == width && ref.height == height) {
    ox = box[0], oy = box[1];
  } else {
    snprintf(msg, n,
             "sdray: error: %s: the reference is %dx%d, the render %dx%d (a crop of "
             "%dx%d)",
             path, ref.width, ref.height, img->width, img->height, width, height);
    sdr_image_free(&ref);
    return SDR_EXIT_FAILURE;
  }
  sdr_image_errors(img, &ref, ox, oy, out);
  sdr_image_free(&ref);
  sdr_print_errors(path, out);
  return SDR_EXIT_OK;
}

/* The statistics of several renders (frames, crops) summed. */
typedef struct job_totals {
  int renders, threads;
  double seconds;
  long long rays, steps;
  double cmin, cmax, csum, omin, omax, osum;
} job_totals_t;

static void
totals_add(job_totals_t *t, const sdr_render_stats_t *st)
{
  if (t->renders++ == 0) {
    t->cmin = st->color_min, t->cmax = st->color_max;
    t->omin = st->opacity_min, t->omax = st->opacity_max;
  }
  t->threads = st->threads;
  t->seconds += st->seconds;
  t->rays += st->rays;
  t->steps += st->steps;
  if (st->color_min < t->cmin)
    t->cmin = st->color_min;
  if (st->color_max > t->cmax)
    t->cmax = st->color_max;
  if (st->opacity_min < t->omin)
    t->omin = st->opacity_min;
  if (st->opacity_max > t->omax)
    t->omax = st->opacity_max;
  t->csum += st->color_mean * (double)st->rays;
  t->osum += st->opacity_mean * (double)st->rays;
}

/* The --stats object: the job's totals, one entry per frame, the interp objects (one, or an
 * array of one per frame). frames_json and interp_json are comma-separated lists. */
static char *
job_json(const sdr_cli_t *c, const sdr_job_t *j, const sdr_write_opts_t *wo, const int box[4],
         const job_totals_t *t, int nframes, const char *frames_json, const char *interp_json)
{
  const sdr_settings_t *s = &j->scene->settings;
  char *text = NULL;
  size_t len = 0;
  FILE *f = open_memstream(&text, &len);
  if (!f)
    return NULL;
  sdr_job_stats_head(f, c, NULL, wo, s);
  fprintf(f, "  \"region\": [%d, %d, %d, %d],\n", box[0], box[1], box[2], box[3]);
  fprintf(f, "  \"samples_per_pixel\": %d,\n", s->rays_per_pixel);
  fprintf(f, "  \"threads\": %d,\n", t->threads);
  fprintf(f, "  \"frames\": %d,\n", nframes);
  fputs("  \"seconds\": ", f);
  sdr_json_number(f, t->seconds);
  fprintf(f, ",\n  \"rays\": %lld,\n  \"steps\": %lld,\n", t->rays, t->steps);
  fputs("  \"steps_per_ray\": ", f);
  sdr_json_number(f, t->rays > 0 ? (double)t->steps / (double)t->rays : 0.0);
  fputs(",\n  \"seconds_per_ray\": ", f);
  sdr_json_number(f, t->rays > 0 ? t->seconds / (double)t->rays : 0.0);
  fputs(",\n", f);
  sdr_json_range(f, "color", t->cmin, t->cmax, t->rays > 0 ? t->csum / (double)t->rays : 0.0, 0);
  sdr_json_range(f, "opacity", t->omin, t->omax, t->rays > 0 ? t->osum / (double)t->rays : 0.0, 0);
  fprintf(f, "  \"frame_stats\": [%s]", frames_json);
  if (interp_json && interp_json[0])
    fprintf(f, ",\n  \"interp\": %s%s%s", nframes > 1 ? "[" : "", interp_json,
            nframes > 1 ? "]" : "");
  fputs("\n}\n", f);
  if (fclose(f) != 0) {
    free(text);
    return NULL;
  }
  return text;
}

void
sdr_job_stats_head(FILE *f, const sdr_cli_t *c, const char *program, const sdr_write_opts_t *wo,
                   const sdr_settings_t *s)
{
  fputs("{\n  \"sdray\": ", f);
  sdr_json_string(f, SD_VERSION_STRING);
  if (program) {
    fputs(",\n  \"program\": ", f);
    sdr_json_string(f, program);
  }
  fputs(",\n  \"scene\": ", f);
  sdr_json_string(f, c->scene_path);
  fputs(",\n  \"output\": ", f);
  sdr_json_string(f, c->output ? c->output : "-");
  fprintf(f, ",\n  \"format\": \"%s\",\n", sdr_image_format_name(wo->format));
  if (wo->format == SDR_FORMAT_PNG)
    fprintf(f, "  \"bit_depth\": %d,\n", wo->png_bit_depth);
  fprintf(f, "  \"mode\": \"%s\",\n", sdr_mode_name(s->mode));
  fprintf(f, "  \"width\": %d,\n  \"height\": %d,\n", s->width, s->height);
}

int
sdr_job_stats_emit(const sdr_cli_t *c, const char *json, const char *prefix)
{
  char err[ERRLEN];
  if (!json) {
    fprintf(stderr, "%s: error: out of memory for the statistics\n", prefix);
    return SDR_EXIT_FAILURE;
  }
  if (!c->stats_path) {
    fputs(json, stderr);
    return SDR_EXIT_OK;
  }
  if (sdr_file_write_atomic(c->stats_path, json, strlen(json), err, sizeof err) != 0) {
    fprintf(stderr, "%s: error: %s\n", prefix, err);
    return SDR_EXIT_FAILURE;
  }
  return SDR_EXIT_OK;
}

/* One frame's entry of "frame_stats". */
static void
frame_json(FILE *f, const sdr_job_t *j, const char *path, const sdr_render_stats_t *st)
{
  sdr_anim_t a;
  sdr_sequence_anim(&j->seq, j->frame, &a);
  fprintf(f, "{\"frame\": %d, \"clock\": ", j->frame);
  sdr_json_number(f, a.clock);
  fputs(", \"output\": ", f);
  sdr_json_string(f, path);
  fputs(", \"seconds\": ", f);
  sdr_json_number(f, st->seconds);
  fprintf(f, ", \"rays\": %lld, \"steps\": %lld, \"trees_kept\": %s}", st->rays, st->steps,
          j->kept ? "true" : "false");
}

static int
dump_first_scene(sdr_job_t *j)
{
  char msg[ERRLEN];
  int rc = sdr_job_frame(j, j->seq.first, msg, sizeof msg);
  if (rc != SDR_EXIT_OK) {
    fprintf(stderr, "%s\n", msg);
    return rc;
  }
  sdr_scene_print(j->scene, stdout);
  if (fflush(stdout) != 0 || ferror(stdout)) {
    int e = errno;
    fprintf(stderr, "sdray: error: <stdout>: write failed: %s\n",
            e == EPIPE ? "broken pipe (the reading end was closed)" : strerror(e ? e : EIO));
    return SDR_EXIT_FAILURE;
  }
  return SDR_EXIT_OK;
}

int
sdr_run_job(const sdr_cli_t *c, const sdr_write_opts_t *wo, const sdr_render_opts_t *ro)
{
  char msg[ERRLEN], path[4096];
  const char *out = c->output ? c->output : "-";
  sdr_job_t *j = NULL;
  char *fjson = NULL, *ijson = NULL;
  size_t flen = 0, ilen = 0;
  FILE *ff = NULL, *fi = NULL;
  job_totals_t tot;
  int rc, f, box[4] = {0, 0, 0, 0}, nframes = 0;

  memset(&tot, 0, sizeof tot);
  rc = sdr_job_new(c, SDR_JOB_WARN, &j, msg, sizeof msg);
  if (rc != SDR_EXIT_OK) {
    fprintf(stderr, "%s\n", msg);
    return rc;
  }
  if (wo == NULL) {
    rc = dump_first_scene(j);
    sdr_job_destroy(j);
    return rc;
  }
  ff = open_memstream(&fjson, &flen);
  fi = open_memstream(&ijson, &ilen);
  if (!ff || !fi) {
    snprintf(msg, sizeof msg, "sdray: error: out of memory");
    rc = SDR_EXIT_FAILURE;
    goto done;
  }
  for (f = j->seq.first; f <= j->seq.last; f++) {
    sdr_image_t img = {0, 0, NULL};
    sdr_render_stats_t st;
    double refv[4], *ref = NULL;
    const sdr_settings_t *s;
    char err[ERRLEN];
    memset(&st, 0, sizeof st);
    if ((rc = sdr_job_frame(j, f, msg, sizeof msg)) != SDR_EXIT_OK)
      goto done;
    s = &j->scene->settings;
    if (sdr_region_resolve(c, s->width, s->height, box, err, sizeof err) != 0) {
      snprintf(msg, sizeof msg, "sdray: error: %.900s", err);
      rc = SDR_EXIT_USAGE;
      goto done;
    }
    rc = sdr_job_render(j, box, ro, &img, &st, msg, sizeof msg);
    if (ro && ro->progress) {
      if (rc == SDR_EXIT_OK)
        ro->progress(ro->user, 1.0);
      fputc('\n', stderr);
    }
    if (rc == SDR_EXIT_OK && sdr_frame_path(path, sizeof path, out, &j->seq, f) != 0) {
      snprintf(msg, sizeof msg, "sdray: error: %s: file name too long", out);
      rc = SDR_EXIT_FAILURE;
    }
    if (rc == SDR_EXIT_OK)
      rc = sdr_job_write(j, &img, box, wo, path, msg, sizeof msg);
    if (rc == SDR_EXIT_OK && c->reference && f == j->seq.first) {
      rc = sdr_job_reference(j, c->reference, &img, box, refv, msg, sizeof msg);
      ref = refv;
    }
    sdr_image_free(&img);
    if (rc != SDR_EXIT_OK)
      goto done;
    totals_add(&tot, &st);
    fputs(nframes ? ", " : "", ff);
    frame_json(ff, j, path, &st);
    if (j->ip) {
      sdr_interp_stats_t ist;
      sdr_interp_stats(j->ip, &ist);
      fputs(nframes ? ", " : "", fi);
      sdr_interp_json(fi, sdr_interp_opts(j->ip), &ist, &st, f, sdr_peak_rss_kb(), ref);
      if (!c->quiet && j->seq.last > j->seq.first)
        fprintf(stderr,
                "sdray: frame %d: %.3f s, %llu new samples (%llu reused), %lld of %lld "
                "rays interpolated%s\n",
                f, st.seconds, (unsigned long long)ist.new_samples,
                (unsigned long long)ist.reused_samples, ist.interpolated, ist.rays,
                j->kept ? "" : ", new trees");
    } else if (!c->quiet && j->seq.last > j->seq.first) {
      fprintf(stderr, "sdray: frame %d: %.3f s\n", f, st.seconds);
    }
    nframes++;
  }
  if ((rc = sdr_job_finish(j, msg, sizeof msg)) != SDR_EXIT_OK)
    goto done;
  if (fclose(ff) != 0 || fclose(fi) != 0) {
    ff = fi = NULL;
    snprintf(msg, sizeof msg, "sdray: error: out of memory for the statistics");
    rc = SDR_EXIT_FAILURE;
    goto done;
  }
  ff = fi = NULL;
  if (c->stats) {
    char *json = job_json(c, j, wo, box, &tot, nframes, fjson, ijson);
    rc = sdr_job_stats_emit(c, json, "sdray");
    free(json);
    msg[0] = '\0'; /* printed */
  }
done:
  if (rc != SDR_EXIT_OK && msg[0])
    fprintf(stderr, "%s\n", msg);
  if (ff)
    fclose(ff);
  if (fi)
    fclose(fi);
  free(fjson);
  free(ijson);
  sdr_job_destroy(j);
  return rc;
}
