/* render.c: camera, surfaces, compositing and the threaded image loop (see render.h). */
#include "render.h"

#include <math.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "geometry.h"
#include "povmedia.h"
#include "raymap.h"
#include "shade.h"

#define MAX_THREADS 256

struct sdr_renderer {
  const sdr_scene_t *s;
  sdr_geom_t *g;
  sdr_shader_t *sh;
  sdr_pov_t *pov;                 /* POV-Ray media (integrator pov), else NULL */
  sdr_vec3_t eye, dir, right, up; /* POV camera vectors after look_at / angle */
  int width, height;
};

static sdr_vec3_t
v3(double x, double y, double z)
{
  sdr_vec3_t v;
  v.x = x, v.y = y, v.z = z;
  return v;
}
static sdr_vec3_t
vsub(sdr_vec3_t a, sdr_vec3_t b)
{
  return v3(a.x - b.x, a.y - b.y, a.z - b.z);
}
static double
vdot(sdr_vec3_t a, sdr_vec3_t b)
{
  return a.x * b.x + a.y * b.y + a.z * b.z;
}
static double
vlen(sdr_vec3_t a)
{
  return sqrt(vdot(a, a));
}
static sdr_vec3_t
vscale(sdr_vec3_t a, double k)
{
  return v3(a.x * k, a.y * k, a.z * k);
}
static sdr_vec3_t
vcross(sdr_vec3_t a, sdr_vec3_t b)
{
  return v3(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x);
}

/* POV-Ray's camera set-up: angle fixes the direction length from the right vector; look_at
 * turns direction toward the target and rebuilds right and up from sky, keeping the lengths and
 * the handedness of the given vectors (left-handed by default). */
static int
camera_setup(sdr_renderer_t *r, char *err, size_t errlen)
{
  const sdr_camera_t *c = &r->s->camera;
  sdr_vec3_t dir = c->direction, right = c->right, up = c->up, to;
  double ld = vlen(dir), lr = vlen(right), lu = vlen(up), hand;
  if (!(ld > 0.0) || !(lr > 0.0) || !(lu > 0.0)) {
    snprintf(err, errlen, "camera direction, right and up must be non-zero");
    return -1;
  }
  hand = vdot(vcross(up, dir), right) >= 0.0 ? 1.0 : -1.0;
  if (c->angle != 0.0) {
    if (!(c->angle > 0.0 && c->angle < 180.0)) {
      snprintf(err, errlen, "camera angle must be in (0, 180) degrees");
      return -1;
    }
    ld = 0.5 * lr / tan(c->angle * 3.14159265358979323846 / 360.0);
  }
  to = vsub(c->look_at, c->location);
  if (vlen(to) > 0.0) {
    sdr_vec3_t rr;
    dir = vscale(to, ld / vlen(to));
    rr = vcross(c->sky, dir);
    if (!(vlen(rr) > 0.0)) {
      snprintf(err, errlen, "camera sky is parallel to the viewing direction");
      return -1;
    }
    right = vscale(rr, hand * lr / vlen(rr));
    up = vcross(dir, right);
    up = vscale(up, hand * lu / vlen(up));
  } else {
    dir = vscale(dir, ld / vlen(dir));
  }
  r->eye = c->location;
  r->dir = dir;
  r->right = right;
  r->up = up;
  return 0;
}

int
sdr_renderer_new(const sdr_scene_t *s, sdr_renderer_t **out, char *err, size_t errlen)
{
  sdr_renderer_t *r;
  *out = NULL;
  if (s->settings.width < 1 || s->settings.height < 1 || s->settings.width > 65536 ||
      s->settings.height > 65536) {
    snprintf(err, errlen, "image size %dx%d out of range 1..65536", s->settings.width,
             s->settings.height);
    return -1;
  }
  r = calloc(1, sizeof *r);
  if (!r) {
    snprintf(err, errlen, "out of memory");
    return -1;
  }
  r->s = s;
  r->width = s->settings.width;
  r->height = s->settings.height;
  if (camera_setup(r, err, errlen) != 0 || sdr_geom_new(s, &r->g, err, errlen) != 0 ||
      sdr_shader_new(s, r->g, &r->sh, err, errlen) != 0 ||
      (s->media.integrator == SDR_INTEGRATOR_POV &&
       sdr_pov_new(s, r->g, &r->pov, err, errlen) != 0)) {
    sdr_renderer_destroy(r);
    return -1;
  }
  *out = r;
  return 0;
}

void
sdr_renderer_destroy(sdr_renderer_t *r)
{
  if (!r)
    return;
  sdr_shader_destroy(r->sh);
  sdr_pov_destroy(r->pov);
  sdr_geom_destroy(r->g);
  free(r);
}

const sdr_scene_t *
sdr_renderer_scene(const sdr_renderer_t *r)
{
  return r->s;
}

const struct sdr_geom *
sdr_renderer_geom(const sdr_renderer_t *r)
{
  return r->g;
}

void
sdr_renderer_eye_ray(const sdr_renderer_t *r, double px, double py, sdr_vec3_t *origin,
                     sdr_vec3_t *dir)
{
  double u = px / r->width - 0.5, v = 0.5 - py / r->height;
  sdr_vec3_t d =
      v3(r->dir.x + u * r->right.x + v * r->up.x, r->dir.y + u * r->right.y + v * r->up.y,
         r->dir.z + u * r->right.z + v * r->up.z);
  *origin = r->eye;
  *dir = vscale(d, 1.0 / vlen(d));
}

void
sdr_renderer_camera(const sdr_renderer_t *r, sdr_vec3_t *eye, sdr_vec3_t *dir, sdr_vec3_t *right,
                    sdr_vec3_t *up)
{
  if (eye)
    *eye = r->eye;
  if (dir)
    *dir = r->dir;
  if (right)
    *right = r->right;
  if (up)
    *up = r->up;
}

int
sdr_renderer_surface(const sdr_renderer_t *r, sdr_vec3_t o, sdr_vec3_t dir, double *t_hit,
                     sdr_rgb_t *color)
{
  const sdr_scene_t *s = r->s;
  sdr_hit_t h;
  sdr_vec3_t p, n;
  const sdr_material_t *mat;
  double lr, lg, lb;
  size_t i;
  if (!sdr_geom_intersect(r->g, o, dir, 0.0, HUGE_VAL, &h)) {
    *t_hit = HUGE_VAL;
    *color = s->background;
    return 0;
  }
  *t_hit = h.t;
  p = v3(o.x + h.t * dir.x, o.y + h.t * dir.y, o.z + h.t * dir.z);
  n = vdot(h.normal, dir) > 0.0 ? vscale(h.normal, -1.0) : h.normal; /* face the viewer, as POV */
  mat = &h.prim->mat;
  lr = mat->ambient * s->ambient_light.r;
  lg = mat->ambient * s->ambient_light.g;
  lb = mat->ambient * s->ambient_light.b;
  for (i = 0; i < s->n_lights; i++) {
    double dist, k, a;
    sdr_vec3_t w;
    sdr_rgb_t lc;
    if (r->pov) { /* POV-Ray's lighting: the light dimmed by the container media on its way */
      if (!sdr_pov_surface_light(r->pov, i, p, o, dir, h.t, &lc, &w))
        continue;
      k = mat->diffuse * vdot(n, w);
      if (!(k > 1e-10))
        continue;
    } else {
      w = sdr_light_ray(&s->lights[i], p, &dist);
      k = mat->diffuse * vdot(n, w);
      if (!(k > 0.0) || sdr_geom_light_blocked(r->g, i, &p))
        continue;
      a = sdr_light_attenuation(&s->lights[i], p, w, dist);
      lc.r = a * s->lights[i].color.r;
      lc.g = a * s->lights[i].color.g;
      lc.b = a * s->lights[i].color.b;
    }
    lr += k * lc.r;
    lg += k * lc.g;
    lb += k * lc.b;
  }
  color->r = mat->color.r * lr;
  color->g = mat->color.g * lg;
  color->b = mat->color.b * lb;
  return 1;
}

int
sdr_renderer_media_segment(const sdr_renderer_t *r, sdr_vec3_t o, sdr_vec3_t dir, double t_max,
                           sdr_vec3_t *a, sdr_vec3_t *b)
{
  const sdr_media_t *m = &r->s->media;
  const double oo[3] = {o.x, o.y, o.z}, dd[3] = {dir.x, dir.y, dir.z};
  const double lo[3] = {m->box_min.x, m->box_min.y, m->box_min.z};
  const double hi[3] = {m->box_max.x, m->box_max.y, m->box_max.z};
  double t0 = 0.0, t1 = t_max;
  if (!m->present || !sdr_box_clip(lo, hi, oo, dd, &t0, &t1))
    return 0;
  *a = v3(o.x + t0 * dir.x, o.y + t0 * dir.y, o.z + t0 * dir.z);
  *b = v3(o.x + t1 * dir.x, o.y + t1 * dir.y, o.z + t1 * dir.z);
  return 1;
}

long
sdr_renderer_smoke(const sdr_renderer_t *r, sdr_vec3_t a, sdr_vec3_t b, sdr_smoke_t *out)
{
  if (r->pov) {
    sdr_vec3_t d = vsub(b, a);
    double len = vlen(d);
    if (!(len > 0.0)) {
      memset(out, 0, sizeof *out);
      return 0;
    }
    return sdr_pov_ray(r->pov, a, vscale(d, 1.0 / len), 0.0, len, out);
  }
  return sdr_shader_segment(r->sh, a, b, out);
}

void
sdr_render_opts_init(sdr_render_opts_t *o)
{
  memset(o, 0, sizeof *o);
}

/* ---- the image loop ---------------------------------------------------------------------- */

/* Per-row statistics, combined in row order at the end so that they do not depend on which
 * thread did which row. */
typedef struct row_stats {
  long long steps;
  double cmin, cmax, csum, omin, omax, osum;
} row_stats_t;

typedef struct job {
  const sdr_renderer_t *r;
  const sdr_render_opts_t *o;
  sdr_image_t *img;
  row_stats_t *rows;
  int k;          /* sub-pixel grid is k x k */
  int alpha;      /* alpha is coverage (output_alpha) rather than 1 */
  int box[4];     /* the pixels rendered: x0 <= x < x1, y0 <= y < y1 (sdr_render_region) */
  int rows_total; /* y1 - y0 */
  pthread_mutex_t lock;
  int next_row, rows_done, failed;
  int nonfinite;    /* a smoke value was not finite (failed is set too) */
  int bad_x, bad_y; /* where */
} job_t;

static long
march_default(void *user, const sdr_renderer_t *r, sdr_vec3_t a, sdr_vec3_t b, sdr_smoke_t *out)
{
  (void)user;
  return sdr_renderer_smoke(r, a, b, out);
}

/* Render row i of the box (image row box[1] + i); returns 0, -1 when the smoke function failed,
 * or -2 when a smoke value or a pixel is not a finite number (*bad_x: the pixel). */
static int
render_row(job_t *j, int i, int *bad_x)
{
  const sdr_renderer_t *r = j->r;
  sdr_smoke_fn fn = j->o->smoke ? j->o->smoke : march_default;
  row_stats_t *st = &j->rows[i];
  int k = j->k, x, sx, sy, y = j->box[1] + i, w = j->box[2] - j->box[0];
  double inv_n = 1.0 / (k * k);
  st->steps = 0;
  st->cmin = st->omin = HUGE_VAL;
  st->cmax = st->omax = -HUGE_VAL;
  st->csum = st->osum = 0.0;
  for (x = j->box[0]; x < j->box[2]; x++) {
    double acc[4] = {0, 0, 0, 0};
    float *px = j->img->rgba + 4 * ((size_t)i * w + (x - j->box[0]));
    for (sy = 0; sy < k; sy++)
      for (sx = 0; sx < k; sx++) {
        sdr_vec3_t o, d, a, b;
        sdr_rgb_t surf;
        sdr_smoke_t sm;
        double t_hit, cm, om;
        int hit;
        if (j->o->ray_begin)
          j->o->ray_begin(j->o->smoke_user, x, y, sy * k + sx);
        sdr_renderer_eye_ray(r, x + (sx + 0.5) / k, y + (sy + 0.5) / k, &o, &d);
        if (j->o->no_shading) {
          sdr_hit_t h;
          hit = sdr_geom_intersect(r->g, o, d, 0.0, HUGE_VAL, &h);
          t_hit = hit ? h.t : HUGE_VAL;
          surf = r->s->background;
        } else {
          hit = sdr_renderer_surface(r, o, d, &t_hit, &surf);
        }
        memset(&sm, 0, sizeof sm);
        if (sdr_renderer_media_segment(r, o, d, t_hit, &a, &b)) {
          long n = fn(j->o->smoke_user, r, a, b, &sm);
          if (n < 0)
            return -1;
          st->steps += n;
          if (!isfinite(sm.color.r + sm.color.g + sm.color.b + sm.opacity.r + sm.opacity.g +
                        sm.opacity.b)) {
            *bad_x = x;
            return -2;
          }
        }
        acc[0] += sm.color.r + (1.0 - sm.opacity.r) * surf.r;
        acc[1] += sm.color.g + (1.0 - sm.opacity.g) * surf.g;
        acc[2] += sm.color.b + (1.0 - sm.opacity.b) * surf.b;
        cm = (sm.color.r + sm.color.g + sm.color.b) / 3.0;
        om = (sm.opacity.r + sm.opacity.g + sm.opacity.b) / 3.0;
        acc[3] += hit || !j->alpha ? 1.0 : om;
        if (cm < st->cmin)
          st->cmin = cm;
        if (cm > st->cmax)
          st->cmax = cm;
        if (om < st->omin)
          st->omin = om;
        if (om > st->omax)
          st->omax = om;
        st->csum += cm;
        st->osum += om;
      }
    px[0] = (float)(acc[0] * inv_n);
    px[1] = (float)(acc[1] * inv_n);
    px[2] = (float)(acc[2] * inv_n);
    px[3] = (float)(acc[3] * inv_n);
    if (!isfinite(px[0]) || !isfinite(px[1]) || !isfinite(px[2]) || !isfinite(px[3])) {
      *bad_x = x;
      return -2;
    }
  }
  return 0;
}

static void *
worker(void *arg)
{
  job_t *j = arg;
  for (;;) {
    int y, rc;
    pthread_mutex_lock(&j->lock);
    y = j->failed ? j->rows_total : j->next_row++;
    pthread_mutex_unlock(&j->lock);
    if (y >= j->rows_total)
      break;
    int bad_x = -1;
    rc = render_row(j, y, &bad_x);
    pthread_mutex_lock(&j->lock);
    if (rc == -2 && !j->failed) {
      j->nonfinite = 1;
      j->bad_x = bad_x;
      j->bad_y = j->box[1] + y;
    }
    if (rc != 0)
      j->failed = 1;
    else if (j->o->progress)
      j->o->progress(j->o->user, (double)++j->rows_done / j->rows_total);
    pthread_mutex_unlock(&j->lock);
  }
  return NULL;
}

static double
now_seconds(void)
{
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

int
sdr_render_region(const sdr_render_opts_t *o, int width, int height, int box[4], char *err,
                  size_t errlen)
{
  const int *g = o ? o->region : NULL;
  if (!g || (g[0] == 0 && g[1] == 0 && g[2] == 0 && g[3] == 0)) {
    box[0] = 0, box[1] = 0, box[2] = width, box[3] = height;
    return 0;
  }
  if (g[0] < 0 || g[1] < 0 || g[2] > width || g[3] > height || g[0] >= g[2] || g[1] >= g[3]) {
    snprintf(err, errlen,
             "the region %d,%d,%d,%d is empty or not inside the %dx%d image (x0 < x1 <= width, "
             "y0 < y1 <= height)",
             g[0], g[1], g[2], g[3], width, height);
    return -1;
  }
  memcpy(box, g, 4 * sizeof *box);
  return 0;
}

int
sdr_render_with(const sdr_renderer_t *r, const sdr_render_opts_t *o, sdr_image_t *img,
                sdr_render_stats_t *st, char *err, size_t errlen)
{
  const sdr_scene_t *s = r->s;
  sdr_render_opts_t defaults;
  pthread_t tid[MAX_THREADS];
  job_t j;
  int n = s->settings.rays_per_pixel, k = (int)floor(sqrt((double)n) + 0.5);
  int threads, started = 0, i, rc = 0, box[4];
  double t_start = now_seconds();
  memset(img, 0, sizeof *img); /* safe to free whatever happens below */
  if (!o) {
    sdr_render_opts_init(&defaults);
    o = &defaults;
  }
  if (n < 1 || k * k != n) {
    snprintf(err, errlen, "rays per pixel must be a perfect square (1, 4, 9, ...), not %d", n);
    return -1;
  }
  if (sdr_render_region(o, r->width, r->height, box, err, errlen) != 0)
    return -1;
  if (sdr_image_init(img, box[2] - box[0], box[3] - box[1], err, errlen) != 0)
    return -1;
  threads = o->threads > 0 ? o->threads : s->settings.threads;
  if (threads <= 0) {
    long nc = sysconf(_SC_NPROCESSORS_ONLN);
    threads = nc > 0 ? (int)nc : 1;
  }
  if (threads > MAX_THREADS)
    threads = MAX_THREADS;
  memset(&j, 0, sizeof j);
  memcpy(j.box, box, sizeof j.box);
  j.rows_total = box[3] - box[1];
  if (threads > j.rows_total)
    threads = j.rows_total;
  j.r = r;
  j.o = o;
  j.img = img;
  j.k = k;
  j.alpha = s->settings.output_alpha;
  j.rows = calloc((size_t)j.rows_total, sizeof *j.rows);
  if (!j.rows) {
    snprintf(err, errlen, "out of memory");
    return -1;
  }
  if (pthread_mutex_init(&j.lock, NULL) != 0) {
    free(j.rows);
    snprintf(err, errlen, "cannot create a mutex");
    return -1;
  }
  /* the calling thread works too, so one thread means no thread creation at all */
  for (i = 1; i < threads; i++) {
    if (pthread_create(&tid[i], NULL, worker, &j) != 0)
      break;
    started++;
  }
  worker(&j);
  for (i = 1; i <= started; i++)
    pthread_join(tid[i], NULL);
  pthread_mutex_destroy(&j.lock);
  if (j.failed) {
    if (j.nonfinite)
      snprintf(err, errlen,
               "pixel (%d, %d) is not a finite number: the scene's values overflow "
               "(a huge density, gain, frequency, light or colour?)",
               j.bad_x, j.bad_y);
    else if (o->smoke_error)
      o->smoke_error(o->smoke_user, err, errlen);
    else
      snprintf(err, errlen, "the smoke function failed");
    rc = -1;
  } else if (st) {
    long long nr = (long long)img->width * img->height * n;
    double csum = 0.0, osum = 0.0;
    memset(st, 0, sizeof *st);
    st->threads = 1 + started;
    st->rays = nr;
    st->color_min = st->opacity_min = HUGE_VAL;
    st->color_max = st->opacity_max = -HUGE_VAL;
    for (i = 0; i < j.rows_total; i++) {
      const row_stats_t *w = &j.rows[i];
      st->steps += w->steps;
      if (w->cmin < st->color_min)
        st->color_min = w->cmin;
      if (w->cmax > st->color_max)
        st->color_max = w->cmax;
      if (w->omin < st->opacity_min)
        st->opacity_min = w->omin;
      if (w->omax > st->opacity_max)
        st->opacity_max = w->omax;
      csum += w->csum;
      osum += w->osum;
    }
    st->color_mean = csum / nr;
    st->opacity_mean = osum / nr;
    st->seconds = now_seconds() - t_start;
  }
  free(j.rows);
  return rc;
}

int
sdr_render(const sdr_scene_t *s, const sdr_render_opts_t *o, sdr_image_t *img,
           sdr_render_stats_t *st, char *err, size_t errlen)
{
  sdr_renderer_t *r;
  int rc;
  memset(img, 0, sizeof *img);
  if (sdr_renderer_new(s, &r, err, errlen) != 0)
    return -1;
  rc = sdr_render_with(r, o, img, st, err, errlen);
  sdr_renderer_destroy(r);
  return rc;
}
