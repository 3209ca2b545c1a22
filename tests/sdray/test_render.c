/* test_render.c: the camera (POV-Ray conventions), stratified sampling and compositing, the
 * plug-in smoke function, progress, identical images for any thread count, and a tiny
 * end-to-end render of every scene in scenes/. Run from the repository root. */
#include <dirent.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "parser.h"
#include "render.h"
#include "render_fixtures.h"

static sdr_renderer_t *make(const sdr_scene_t *s)
{
  sdr_renderer_t *r;
  char err[200];
  CHECK(sdr_renderer_new(s, &r, err, sizeof err) == 0, "renderer: %s", err);
  return r;
}

static void render_ok(const sdr_scene_t *s, const sdr_render_opts_t *o, sdr_image_t *img,
                      sdr_render_stats_t *st)
{
  char err[200];
  CHECK(sdr_render(s, o, img, st, err, sizeof err) == 0, "render: %s", err);
}

static double deg(double rad)
{
  return rad * 180.0 / 3.14159265358979323846;
}

static void test_camera(void)
{
  sdr_scene_t s;
  sdr_renderer_t *r;
  sdr_vec3_t o, d;
  fx_warehouse(&s);
  s.settings.width = 800;
  s.settings.height = 600;
  r = make(&s);
  sdr_renderer_eye_ray(r, 400, 300, &o, &d);
  CHECK(o.x == 0 && o.y == 25 && o.z == -0.5, "origin is the camera location");
  CHECK_NEAR(d.z, 1.0, 1e-12, "centre ray looks at look_at");
  sdr_renderer_eye_ray(r, 0, 300, &o, &d);
  CHECK(d.x < 0, "pixel x = 0 is on the left (left-handed, +x right)");
  CHECK_NEAR(deg(acos(d.z)), 42.0, 1e-9, "angle is the horizontal field of view");
  sdr_renderer_eye_ray(r, 400, 0, &o, &d);
  CHECK(d.y > 0, "pixel y = 0 is the top");
  /* POV-Ray's default right vector is 1.33 x (not 4/3): up / right = 1 / 1.33 */
  CHECK_NEAR(d.y / d.z, tan(42.0 * 3.14159265358979323846 / 180) / 1.33, 1e-12,
             "up / right = 1 / 1.33 (POV-Ray's default right)");
  sdr_renderer_destroy(r);
  /* look_at along +x: right becomes -z (sky y, left-handed) */
  s.camera.location = fx_v(0, 0, 0);
  s.camera.look_at = fx_v(10, 0, 0);
  r = make(&s);
  sdr_renderer_eye_ray(r, 800, 300, &o, &d);
  CHECK(d.x > 0 && d.z < 0 && fabs(d.y) < 1e-12, "right edge turns toward -z");
  sdr_renderer_destroy(r);
  sdr_scene_free(&s);
}

/* One pixel by hand: the k x k sub-pixel grid, each ray = smoke + (1 - opacity) * surface. */
static void pixel_by_hand(const sdr_renderer_t *r, int x, int y, int k, double out[4])
{
  int sx, sy;
  out[0] = out[1] = out[2] = out[3] = 0;
  for (sy = 0; sy < k; sy++)
    for (sx = 0; sx < k; sx++) {
      sdr_vec3_t o, d, a, b;
      sdr_rgb_t surf;
      sdr_smoke_t sm;
      double t;
      int hit;
      sdr_renderer_eye_ray(r, x + (sx + 0.5) / k, y + (sy + 0.5) / k, &o, &d);
      hit = sdr_renderer_surface(r, o, d, &t, &surf);
      memset(&sm, 0, sizeof sm);
      if (sdr_renderer_media_segment(r, o, d, t, &a, &b))
        sdr_renderer_smoke(r, a, b, &sm);
      out[0] += (sm.color.r + (1 - sm.opacity.r) * surf.r) / (k * k);
      out[1] += (sm.color.g + (1 - sm.opacity.g) * surf.g) / (k * k);
      out[2] += (sm.color.b + (1 - sm.opacity.b) * surf.b) / (k * k);
      out[3] += (hit ? 1.0 : (sm.opacity.r + sm.opacity.g + sm.opacity.b) / 3) / (k * k);
    }
}

static void test_compositing(void)
{
  sdr_scene_t s;
  sdr_renderer_t *r;
  sdr_image_t img = {0, 0, NULL};
  sdr_render_stats_t st;
  sdr_render_opts_t o;
  const int pts[][2] = {{0, 0}, {7, 5}, {15, 11}, {3, 9}, {12, 2}};
  int i, c;
  fx_warehouse(&s);
  s.media.density = 0.02; /* thick enough that the smoke matters in every pixel */
  s.settings.width = 16;
  s.settings.height = 12;
  s.settings.rays_per_pixel = 4;
  sdr_render_opts_init(&o);
  o.threads = 1;
  render_ok(&s, &o, &img, &st);
  r = make(&s);
  for (i = 0; i < 5; i++) {
    double want[4];
    const float *px = img.rgba + 4 * (pts[i][1] * 16 + pts[i][0]);
    pixel_by_hand(r, pts[i][0], pts[i][1], 2, want);
    for (c = 0; c < 4; c++)
      CHECK_NEAR(px[c], want[c], 1e-6 * (1 + fabs(want[c])), "pixel = box filter of 2x2 rays");
  }
  CHECK(st.rays == 16 * 12 * 4 && st.steps > st.rays * 100, "rays %lld steps %lld", st.rays,
        st.steps);
  CHECK(st.color_min <= st.color_mean && st.color_mean <= st.color_max && st.color_max > 0,
        "colour statistics ordered");
  CHECK(st.opacity_min > 0 && st.opacity_max < 1 && st.opacity_min <= st.opacity_mean &&
            st.opacity_mean <= st.opacity_max,
        "opacity statistics ordered");
  sdr_renderer_destroy(r);
  sdr_image_free(&img);
  /* a non-square ray count is refused */
  {
    char err[200];
    s.settings.rays_per_pixel = 8;
    CHECK(sdr_render(&s, &o, &img, &st, err, sizeof err) != 0 && strstr(err, "square"),
          "rays per pixel 8 refused");
    sdr_image_free(&img);
  }
  sdr_scene_free(&s);
}

static long const_smoke(void *user, const sdr_renderer_t *r, sdr_vec3_t a, sdr_vec3_t b,
                        sdr_smoke_t *out)
{
  (void)r, (void)a, (void)b;
  if (user)
    return -1;
  out->color = fx_c(0.25, 0.125, 0.0625);
  out->opacity = fx_c(0.5, 0.5, 0.5);
  return 0;
}

typedef struct progress_log {
  int calls;
  double last;
  int monotone;
} progress_log_t;

static void on_progress(void *user, double f)
{
  progress_log_t *p = user;
  if (f < p->last)
    p->monotone = 0;
  p->last = f;
  p->calls++;
}

static void test_plugin_and_progress(void)
{
  sdr_scene_t s;
  sdr_renderer_t *r;
  sdr_image_t img = {0, 0, NULL};
  sdr_render_opts_t o;
  progress_log_t log = {0, 0.0, 1};
  char err[200];
  int x, y;
  fx_warehouse(&s);
  s.settings.width = 10;
  s.settings.height = 8;
  s.settings.rays_per_pixel = 1;
  sdr_render_opts_init(&o);
  o.threads = 2;
  o.smoke = const_smoke;
  o.progress = on_progress;
  o.user = &log;
  render_ok(&s, &o, &img, NULL);
  CHECK(log.calls == 8 && log.last == 1.0 && log.monotone, "progress: %d calls, last %g",
        log.calls, log.last);
  r = make(&s);
  for (y = 0; y < 8; y++)
    for (x = 0; x < 10; x++) {
      sdr_vec3_t or, d;
      sdr_rgb_t surf;
      double t;
      sdr_renderer_eye_ray(r, x + 0.5, y + 0.5, &or, &d);
      sdr_renderer_surface(r, or, d, &t, &surf);
      CHECK_NEAR(img.rgba[4 * (y * 10 + x)], 0.25 + 0.5 * surf.r, 1e-6, "plug-in red");
      CHECK_NEAR(img.rgba[4 * (y * 10 + x) + 2], 0.0625 + 0.5 * surf.b, 1e-6, "plug-in blue");
    }
  sdr_renderer_destroy(r);
  sdr_image_free(&img);
  o.smoke_user = &log; /* non-NULL: const_smoke fails */
  CHECK(sdr_render(&s, &o, &img, NULL, err, sizeof err) != 0, "a failing smoke fn fails");
  sdr_image_free(&img);
  sdr_scene_free(&s);
}

static void test_threads_identical(void)
{
  sdr_scene_t s;
  sdr_image_t a = {0, 0, NULL}, b = {0, 0, NULL}, c = {0, 0, NULL};
  sdr_render_stats_t sa, sb, sc;
  sdr_render_opts_t o;
  fx_warehouse(&s);
  s.settings.width = 40;
  s.settings.height = 30;
  s.settings.rays_per_pixel = 4;
  s.media.jitter = 1; /* the jittered start must not depend on the thread either */
  sdr_render_opts_init(&o);
  o.threads = 1;
  render_ok(&s, &o, &a, &sa);
  o.threads = 2;
  render_ok(&s, &o, &b, &sb);
  o.threads = 3;
  render_ok(&s, &o, &c, &sc);
  CHECK(sa.threads == 1 && sb.threads == 2 && sc.threads == 3, "thread counts used");
  CHECK(memcmp(a.rgba, b.rgba, sizeof(float) * 4 * 40 * 30) == 0, "1 vs 2 threads: same image");
  CHECK(memcmp(a.rgba, c.rgba, sizeof(float) * 4 * 40 * 30) == 0, "1 vs 3 threads: same image");
  CHECK(sa.steps == sb.steps && sa.color_mean == sb.color_mean &&
            sa.opacity_max == sc.opacity_max && sa.color_mean == sc.color_mean,
        "same statistics");
  sdr_image_free(&a);
  sdr_image_free(&b);
  sdr_image_free(&c);
  sdr_scene_free(&s);
}

/* The segments a smoke function is handed, summed (one thread: no lock needed). */
typedef struct seg_log {
  long long calls;
  double sum;
} seg_log_t;

static long logging_smoke(void *user, const sdr_renderer_t *r, sdr_vec3_t a, sdr_vec3_t b,
                          sdr_smoke_t *out)
{
  seg_log_t *l = user;
  l->calls++;
  l->sum += a.x + 3 * a.y + 7 * a.z + 11 * b.x + 13 * b.y + 17 * b.z;
  return sdr_renderer_smoke(r, a, b, out);
}

/* opts.no_shading (refine-only passes): the smoke function sees exactly the segments of a full
 * render, and the pixels are the smoke over the background, the surfaces unshaded. */
static void test_no_shading(void)
{
  sdr_scene_t s;
  sdr_image_t a = {0, 0, NULL}, b = {0, 0, NULL}, c = {0, 0, NULL};
  sdr_render_stats_t sa, sb;
  sdr_render_opts_t o;
  seg_log_t la = {0, 0.0}, lb = {0, 0.0};
  size_t i, n = 24 * 18 * 4, differ = 0;
  fx_warehouse(&s);
  s.settings.width = 24;
  s.settings.height = 18;
  s.settings.rays_per_pixel = 4;
  sdr_render_opts_init(&o);
  o.threads = 1;
  o.smoke = logging_smoke;
  o.smoke_user = &la;
  render_ok(&s, &o, &a, &sa);
  o.smoke_user = &lb;
  o.no_shading = 1;
  render_ok(&s, &o, &b, &sb);
  CHECK(la.calls > 0 && la.calls == lb.calls && la.sum == lb.sum && sa.steps == sb.steps,
        "no_shading: the same segments (%lld and %lld calls, sums %.17g and %.17g)", la.calls,
        lb.calls, la.sum, lb.sum);
  /* under a constant smoke (colour 0.25, opacity 0.5) a pixel shows the background behind it */
  o.smoke = const_smoke;
  o.smoke_user = NULL;
  render_ok(&s, &o, &c, NULL);
  for (i = 0; i < n; i += 4) {
    differ += a.rgba[i] != b.rgba[i];
    CHECK(c.rgba[i] == (float)(0.25 + 0.5 * s.background.r) || c.rgba[i] == (float)s.background.r,
          "no_shading: pixel %zu is the smoke over the background (%g)", i / 4, c.rgba[i]);
  }
  CHECK(differ > 0, "the shaded surfaces show in the full render only");
  sdr_image_free(&a);
  sdr_image_free(&b);
  sdr_image_free(&c);
  sdr_scene_free(&s);
}

/* A crop (opts.region) is the same pixels as the whole render, ray for ray; empty crops and
 * crops leaving the image are refused. */
static void test_region(void)
{
  static const int boxes[][4] = {{0, 0, 40, 30}, {7, 3, 29, 17}, {39, 29, 40, 30}, {0, 12, 40, 13}};
  static const int bad[][4] = {{0, 0, 41, 30}, {5, 5, 5, 9}, {-1, 0, 10, 10}, {3, 4, 2, 9}};
  sdr_scene_t s;
  sdr_image_t whole = {0, 0, NULL}, part = {0, 0, NULL};
  sdr_render_stats_t st;
  sdr_render_opts_t o;
  char err[256];
  size_t i;
  int y;
  fx_warehouse(&s);
  s.settings.width = 40;
  s.settings.height = 30;
  s.settings.rays_per_pixel = 4;
  sdr_render_opts_init(&o);
  o.threads = 2;
  render_ok(&s, &o, &whole, NULL);
  for (i = 0; i < sizeof boxes / sizeof boxes[0]; i++) {
    const int *b = boxes[i];
    memcpy(o.region, b, sizeof o.region);
    render_ok(&s, &o, &part, &st);
    CHECK(part.width == b[2] - b[0] && part.height == b[3] - b[1], "crop size %dx%d", part.width,
          part.height);
    CHECK(st.rays == (long long)part.width * part.height * 4, "crop rays %lld", st.rays);
    for (y = 0; y < part.height; y++)
      CHECK(memcmp(part.rgba + 4 * (size_t)y * part.width,
                   whole.rgba + 4 * ((size_t)(y + b[1]) * whole.width + b[0]),
                   sizeof(float) * 4 * part.width) == 0,
            "crop %d,%d,%d,%d row %d: the whole render's pixels", b[0], b[1], b[2], b[3], y);
    sdr_image_free(&part);
  }
  for (i = 0; i < sizeof bad / sizeof bad[0]; i++) {
    memcpy(o.region, bad[i], sizeof o.region);
    CHECK(sdr_render(&s, &o, &part, NULL, err, sizeof err) != 0 &&
              strstr(err, "is empty or not inside the 40x30 image") != NULL,
          "bad crop %zu: %s", i, err);
    sdr_image_free(&part);
  }
  sdr_image_free(&whole);
  sdr_scene_free(&s);
}

/* Every scene in scenes/ parses and renders (tiny) to finite pixels with visible smoke. */
static void test_scenes(void)
{
  DIR *dir = opendir("scenes");
  struct dirent *e;
  int n = 0;
  CHECK(dir != NULL, "scenes/ not found (run from the repository root)");
  while ((e = readdir(dir)) != NULL) {
    char path[512], err[512];
    size_t len = strlen(e->d_name), i;
    sdr_scene_t s;
    sdr_image_t img = {0, 0, NULL};
    sdr_render_stats_t st;
    sdr_render_opts_t o;
    if (len < 5 || strcmp(e->d_name + len - 4, ".sds") != 0)
      continue;
    snprintf(path, sizeof path, "scenes/%s", e->d_name);
    CHECK(sdr_scene_load(path, &s, err, sizeof err) == 0, "%s: %s", path, err);
    s.settings.width = 32;
    s.settings.height = 24;
    s.settings.rays_per_pixel = 1;
    sdr_render_opts_init(&o);
    o.threads = 2;
    CHECK(sdr_render(&s, &o, &img, &st, err, sizeof err) == 0, "%s: %s", path, err);
    for (i = 0; i < (size_t)32 * 24 * 4; i++)
      CHECK(isfinite(img.rgba[i]) && img.rgba[i] >= 0, "%s: pixel value %g", path,
            img.rgba[i]);
    CHECK(!s.media.present || (st.opacity_max > 0.01 && st.color_max > 0.001),
          "%s: smoke visible (opacity max %g, colour max %g)", path, st.opacity_max,
          st.color_max);
    printf("%s: %.3f s, colour %.4f..%.4f mean %.4f, opacity %.4f..%.4f mean %.4f\n", path,
           st.seconds, st.color_min, st.color_max, st.color_mean, st.opacity_min,
           st.opacity_max, st.opacity_mean);
    sdr_image_free(&img);
    sdr_scene_free(&s);
    n++;
  }
  closedir(dir);
  CHECK(n >= 3, "at least three scenes, found %d", n);
}

int main(void)
{
  test_camera();
  test_compositing();
  test_plugin_and_progress();
  test_threads_identical();
  test_no_shading();
  test_region();
  test_scenes();
  printf("test_render: ok\n");
  return 0;
}
