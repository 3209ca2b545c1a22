/* test_interp.c: rendering by interpolation (interp.h) and the line map (raymap.h) on small
 * scenes: the map and its inverse, every mode within an error bound of the marched image, every
 * ray accounted for, a crack-free compatible tree, compatible images independent of the thread
 * count, over a cache budget the march's image, save + load + re-render, the eye inside the
 * box. */
#include <stdint.h>
#include <unistd.h>

#include "interp.h"
#include "raymap.h"
#include "render.h"
#include "render_fixtures.h"
#include "interp_check.h"

#define W 16
#define H 12
#define RPP 4

static void small_smoke(sdr_scene_t *s)
{
  fx_smoke_box(s, W, H, RPP);
}

static uint32_t rng_state = 12345u;
static double rnd(void) /* in [0, 1) */
{
  rng_state = rng_state * 1664525u + 1013904223u;
  return (rng_state >> 8) / 16777216.0;
}

/* Every line through the box lands inside its class's domain, and the inverse map gives back the
 * line's segment in the box. */
static void test_raymap(void)
{
  sdr_raymap_t m;
  sdr_vec3_t lo = fx_v(-2, 0, 1), hi = fx_v(3, 1, 5);
  int i, inside = 0;
  CHECK(sdr_raymap_init(&m, lo, hi) == 0, "init");
  CHECK(sdr_raymap_init(&m, hi, lo) != 0, "an empty box is refused");
  CHECK(sdr_raymap_init(&m, lo, hi) == 0, "init again");
  CHECK(sdr_raymap_class(fx_v(0.1, -0.2, 0.9)) == 4, "+Z");
  CHECK(sdr_raymap_class(fx_v(0.1, -0.95, 0.9)) == 3, "-Y");
  CHECK(sdr_raymap_class(fx_v(-1, 0.5, 0.9)) == 1, "-X");
  for (i = 0; i < 20000; i++) {
    /* a point in the box and a direction: a line through the box */
    sdr_vec3_t p = fx_v(-2 + 5 * rnd(), rnd(), 1 + 4 * rnd());
    sdr_vec3_t d = fx_v(rnd() - 0.5, rnd() - 0.5, rnd() - 0.5), a, b, o;
    double x[4], t0 = -1e9, t1 = 1e9, oo[3], dd[3], lo3[3] = {-2, 0, 1}, hi3[3] = {3, 1, 5};
    double dl = sqrt(d.x * d.x + d.y * d.y + d.z * d.z);
    int cls, k;
    if (dl < 1e-3)
      continue;
    o = fx_v(p.x - 7 * d.x, p.y - 7 * d.y, p.z - 7 * d.z); /* the origin anywhere on the line */
    CHECK(sdr_raymap_point(&m, o, d, &cls, x) == 0, "point");
    for (k = 0; k < 4; k++)
      CHECK(x[k] >= m.dom_lo[cls][k] - 1e-9 && x[k] <= m.dom_hi[cls][k] + 1e-9,
            "line %d: coordinate %d = %g outside the %s domain [%g, %g]", i, k, x[k],
            sdr_raymap_class_name(cls), m.dom_lo[cls][k], m.dom_hi[cls][k]);
    CHECK(sdr_raymap_segment(&m, cls, x, &a, &b) == 1, "line %d meets the box", i);
    oo[0] = o.x, oo[1] = o.y, oo[2] = o.z, dd[0] = d.x, dd[1] = d.y, dd[2] = d.z;
    CHECK(sdr_box_clip(lo3, hi3, oo, dd, &t0, &t1) == 1, "clip");
    /* the segment runs with the direction: a is the entry */
    CHECK_NEAR(a.x, o.x + t0 * d.x, 1e-9, "entry x");
    CHECK_NEAR(a.y, o.y + t0 * d.y, 1e-9, "entry y");
    CHECK_NEAR(a.z, o.z + t0 * d.z, 1e-9, "entry z");
    CHECK_NEAR(b.x, o.x + t1 * d.x, 1e-9, "exit x");
    CHECK_NEAR(b.y, o.y + t1 * d.y, 1e-9, "exit y");
    CHECK_NEAR(b.z, o.z + t1 * d.z, 1e-9, "exit z");
    inside++;
  }
  CHECK(inside > 19000, "enough lines tried: %d", inside);
  {
    /* a line beside the box: its point exists, its segment is empty */
    double x[4];
    sdr_vec3_t a, b;
    int cls;
    CHECK(sdr_raymap_point(&m, fx_v(10, 10, 0), fx_v(0, 0, 1), &cls, x) == 0, "point");
    CHECK(sdr_raymap_segment(&m, cls, x, &a, &b) == 0, "a line missing the box");
    CHECK(sdr_raymap_point(&m, fx_v(0, 0, 0), fx_v(0, 0, 0), &cls, x) != 0, "zero direction");
  }
}

static void one_mode(const sdr_renderer_t *r, sdr_mode_t mode, int passes, int threads,
                     run_t *out, sdr_interp_t **keep)
{
  sdr_interp_opts_t io;
  sdr_interp_t *ip;
  char err[512];
  sdr_interp_opts_init(&io);
  paper_opts(&io);
  io.mode = mode;
  io.passes = passes;
  io.threshold = 0.03; /* the compatible closure is costly: keep the test small */
  io.compare = 1;
  CHECK(sdr_interp_new(r, &io, &ip, err, sizeof err) == 0, "new: %s", err);
  render_interp(ip, r, threads, out);
  if (keep)
    *keep = ip;
  else
    sdr_interp_destroy(ip);
}

static void test_modes(void)
{
  sdr_scene_t s;
  sdr_renderer_t *r;
  sdr_image_t march = {0, 0, NULL};
  sdr_render_stats_t ms;
  sdr_render_opts_t o;
  char err[512];
  static const struct {
    sdr_mode_t mode;
    int passes;
    const char *name;
  } modes[] = {{SDR_MODE_ON_DEMAND, 1, "on-demand 1"},
               {SDR_MODE_COMPATIBLE, 1, "compatible"},
               {SDR_MODE_ON_DEMAND, 2, "on-demand 2"},
               {SDR_MODE_ON_DEMAND, 3, "on-demand 3"},
               {SDR_MODE_NONE, 1, "none"}};
  size_t i;
  small_smoke(&s);
  CHECK(sdr_renderer_new(&s, &r, err, sizeof err) == 0, "%s", err);
  sdr_render_opts_init(&o);
  o.threads = 2;
  CHECK(sdr_render_with(r, &o, &march, &ms, err, sizeof err) == 0, "%s", err);
  CHECK(ms.opacity_max > 0.2 && ms.color_max > 0.02, "visible smoke: %g %g", ms.opacity_max,
        ms.color_max);
  for (i = 0; i < sizeof modes / sizeof modes[0]; i++) {
    run_t x;
    sdr_interp_t *ip;
    double avg, max;
    one_mode(r, modes[i].mode, modes[i].passes, 2, &x, &ip);
    image_error(&x.img, &march, &avg, &max);
    printf("%-12s samples %6llu, max level %d, interpolated %lld/%lld, marched at depth %lld, "
           "pixel err avg %.5f max %.4f, cracks %llu/%llu leaves %llu/%llu rays\n",
           modes[i].name, (unsigned long long)x.is.samples, x.is.max_level, x.is.interpolated,
           x.is.rays, x.is.marched_depth, avg, max,
           (unsigned long long)x.is.cracks.cracked_leaves,
           (unsigned long long)x.is.cracks.final_leaves,
           (unsigned long long)x.is.cracks.cracked_answers,
           (unsigned long long)x.is.cracks.answered);
    printf("  per ray: colour avg %.5f max %.4f, opacity avg %.5f max %.4f\n",
           x.is.err_color_sum / x.is.rays, x.is.err_color_max, x.is.err_opacity_sum / x.is.rays,
           x.is.err_opacity_max);
    fflush(stdout);
    accounted(&x, modes[i].name);
    CHECK(x.is.interpolated > x.is.rays / 2, "%s: most rays interpolated (%lld of %lld)",
          modes[i].name, x.is.interpolated, x.is.rays);
    /* regression bounds (measured: about 2.6 and 20 samples per ray at this tiny size) */
    CHECK(x.is.samples < (uint64_t)x.is.rays * (modes[i].mode == SDR_MODE_COMPATIBLE ? 40 : 5),
          "%s: samples %llu for %lld rays", modes[i].name, (unsigned long long)x.is.samples,
          x.is.rays);
    /* the per-ray error of a leaf is at most about the threshold; pixels average rays */
    CHECK(avg < 0.004 && max < 0.05, "%s: pixel error avg %g max %g", modes[i].name, avg, max);
    CHECK(x.is.compared == x.is.rays, "%s: compared every ray", modes[i].name);
    CHECK(x.is.err_color_max < 0.06 && x.is.err_opacity_max < 0.06 &&
              x.is.err_color_sum / x.is.rays < 0.004,
          "%s: per-ray errors: colour avg %g max %g, opacity max %g", modes[i].name,
          x.is.err_color_sum / x.is.rays, x.is.err_color_max, x.is.err_opacity_max);
    if (modes[i].mode == SDR_MODE_COMPATIBLE) {
      const sd_tree_t *t = sdr_interp_tree(ip, 4);
      CHECK(t != NULL, "the +Z tree exists");
      CHECK(sd_tree_check(t, err, sizeof err) == SD_OK, "compatible tree: %s", err);
      CHECK(x.is.cracks.cracked_leaves == 0 && x.is.cracks.cracked_answers == 0 &&
                x.is.hanging_answers == 0,
            "compatible: crack-free (%llu cracked leaves, %llu cracked answers)",
            (unsigned long long)x.is.cracks.cracked_leaves,
            (unsigned long long)x.is.cracks.cracked_answers);
      CHECK(x.is.passes >= 2, "compatible: refine passes and the interpolation pass: %d",
            x.is.passes);
    }
    sdr_interp_destroy(ip);
    sdr_image_free(&x.img);
  }
  sdr_image_free(&march);
  sdr_renderer_destroy(r);
  sdr_scene_free(&s);
}

/* Compatible: refine until stable, then interpolate only: the same image for 1, 2, 4 and 8
 * threads (more threads than cores: the interleavings differ the more). */
static void test_threads(void)
{
  static const int threads[] = {2, 4, 8};
  sdr_scene_t s;
  sdr_renderer_t *r;
  run_t a, b;
  char err[512];
  size_t i;
  small_smoke(&s);
  CHECK(sdr_renderer_new(&s, &r, err, sizeof err) == 0, "%s", err);
  one_mode(r, SDR_MODE_COMPATIBLE, 1, 1, &a, NULL);
  CHECK(a.rs.threads == 1 && !a.is.unfinished, "1 thread, a finished refinement");
  for (i = 0; i < sizeof threads / sizeof threads[0]; i++) {
    one_mode(r, SDR_MODE_COMPATIBLE, 1, threads[i], &b, NULL);
    CHECK(b.rs.threads == threads[i], "threads used: %d of %d", b.rs.threads, threads[i]);
    CHECK(memcmp(a.img.rgba, b.img.rgba, sizeof(float) * 4 * W * H) == 0,
          "compatible: 1 and %d threads give the same image", threads[i]);
    CHECK(a.is.samples == b.is.samples && a.is.nodes == b.is.nodes,
          "the same samples and nodes on %d threads: %llu, %llu; %llu, %llu", threads[i],
          (unsigned long long)a.is.samples, (unsigned long long)b.is.samples,
          (unsigned long long)a.is.nodes, (unsigned long long)b.is.nodes);
    sdr_image_free(&b.img);
  }
  sdr_image_free(&a.img);
  sdr_renderer_destroy(r);
  sdr_scene_free(&s);
}

/* Compatible with a cache budget too small for the conforming mesh: which leaves survive a prune
 * depends on the order of the threads' queries, so every ray is marched. The image is the
 * march's, bit for bit, for 1 and 3 threads. */
static void test_overflow(void)
{
  sdr_scene_t s;
  sdr_renderer_t *r;
  sdr_render_opts_t o;
  sdr_render_stats_t ms;
  sdr_image_t march = {0, 0, NULL};
  run_t x[2];
  char err[512];
  int i;
  small_smoke(&s);
  CHECK(sdr_renderer_new(&s, &r, err, sizeof err) == 0, "%s", err);
  sdr_render_opts_init(&o);
  o.threads = 1;
  CHECK(sdr_render_with(r, &o, &march, &ms, err, sizeof err) == 0, "%s", err);
  for (i = 0; i < 2; i++) {
    sdr_interp_opts_t io;
    sdr_interp_t *ip;
    sdr_interp_opts_init(&io);
    paper_opts(&io);
    io.mode = SDR_MODE_COMPATIBLE;
    io.threshold = 0.03;
    io.cache_bytes = 48 * 1024;
    CHECK(sdr_interp_new(r, &io, &ip, err, sizeof err) == 0, "new: %s", err);
    render_interp(ip, r, i == 0 ? 1 : 3, &x[i]);
    accounted(&x[i], "compatible over budget");
    CHECK(x[i].is.prunes > 0 && x[i].is.unfinished,
          "the budget pruned (%llu prunes, unfinished %d)", (unsigned long long)x[i].is.prunes,
          x[i].is.unfinished);
    CHECK(x[i].is.interpolated == 0 && x[i].is.marched_not_final > 0,
          "every ray marched: %lld interpolated, %lld marched", x[i].is.interpolated,
          x[i].is.marched_not_final);
    CHECK(memcmp(x[i].img.rgba, march.rgba, sizeof(float) * 4 * W * H) == 0,
          "over budget, %d thread(s): the march's image", i == 0 ? 1 : 3);
    sdr_interp_destroy(ip);
    sdr_image_free(&x[i].img);
  }
  sdr_image_free(&march);
  sdr_renderer_destroy(r);
  sdr_scene_free(&s);
}

/* Save the trees, load them into a new interpolator: re-rendering gives the image (and the
 * samples) of a re-render with the trees kept in memory; compatible: samples nothing and gives
 * the image of the first render. */
static void test_save_load(void)
{
  static const sdr_mode_t modes[] = {SDR_MODE_COMPATIBLE, SDR_MODE_ON_DEMAND};
  sdr_scene_t s;
  sdr_renderer_t *r;
  char err[512], prefix[256];
  size_t m;
  const char *tmp = getenv("TMPDIR");
  small_smoke(&s);
  CHECK(sdr_renderer_new(&s, &r, err, sizeof err) == 0, "%s", err);
  for (m = 0; m < 2; m++) {
    run_t first, kept, loaded;
    sdr_interp_t *ip, *ip2;
    sdr_interp_opts_t io;
    FILE *f;
    snprintf(prefix, sizeof prefix, "%s/test_interp_tree_%d_%d", tmp ? tmp : "/tmp",
             (int)getpid(), (int)m);
    /* one thread: on-demand answers depend on the query order */
    one_mode(r, modes[m], 1, 1, &first, &ip);
    CHECK(sdr_interp_save(ip, prefix, err, sizeof err) == 1, "save: %s", err);
    sdr_interp_opts_init(&io);
    paper_opts(&io);
    io.mode = modes[m];
    io.threshold = 0.03;
    CHECK(sdr_interp_new(r, &io, &ip2, err, sizeof err) == 0, "%s", err);
    CHECK(sdr_interp_load(ip2, prefix, err, sizeof err) == 1, "load: %s", err);
    render_interp(ip, r, 1, &kept);
    render_interp(ip2, r, 1, &loaded);
    /* compatible: the tree is stable, nothing new; on-demand: a second pass over the same rays
     * still splits leaves that a later neighbour left with a hanging vertex (Table 2) */
    CHECK(modes[m] != SDR_MODE_COMPATIBLE || loaded.is.new_samples == 0,
          "compatible: the loaded tree samples nothing new: %llu",
          (unsigned long long)loaded.is.new_samples);
    CHECK(loaded.is.new_samples == kept.is.new_samples && loaded.is.samples == kept.is.samples,
          "loaded and kept trees sample the same: %llu, %llu",
          (unsigned long long)loaded.is.new_samples, (unsigned long long)kept.is.new_samples);
    CHECK(memcmp(kept.img.rgba, loaded.img.rgba, sizeof(float) * 4 * W * H) == 0,
          "mode %d: loaded tree, same image as the kept one", (int)modes[m]);
    if (modes[m] == SDR_MODE_COMPATIBLE)
      CHECK(memcmp(first.img.rgba, loaded.img.rgba, sizeof(float) * 4 * W * H) == 0,
            "compatible: loaded tree, same image as one render");
    accounted(&loaded, "loaded");
    /* a missing file is no tree, a damaged one an error */
    CHECK(sdr_interp_load(ip2, "/nonexistent/prefix", err, sizeof err) == 0, "no file: 0");
    snprintf(err, sizeof err, "%s.pz", prefix);
    f = fopen(err, "wb");
    CHECK(f != NULL, "rewrite");
    fputs("not a tree", f);
    fclose(f);
    CHECK(sdr_interp_load(ip2, prefix, err, sizeof err) == -1, "a damaged file is refused");
    snprintf(err, sizeof err, "%s.pz", prefix);
    remove(err);
    sdr_interp_destroy(ip);
    sdr_interp_destroy(ip2);
    sdr_image_free(&first.img);
    sdr_image_free(&kept.img);
    sdr_image_free(&loaded.img);
  }
  sdr_renderer_destroy(r);
  sdr_scene_free(&s);
}

/* The eye inside the media box: each class's trees cover the part of the box ahead of the eye
 * (interp.c, set_boxes), so the rays are interpolated like any others, and within the bounds of
 * test_modes of the march. */
static void test_eye_inside(void)
{
  sdr_scene_t s;
  sdr_renderer_t *r;
  sdr_image_t march = {0, 0, NULL};
  sdr_render_stats_t ms;
  sdr_render_opts_t o;
  run_t x;
  char err[512];
  sdr_interp_t *ip;
  small_smoke(&s);
  s.camera.location = fx_v(0.2, 0.1, 1.0);
  CHECK(sdr_renderer_new(&s, &r, err, sizeof err) == 0, "%s", err);
  sdr_render_opts_init(&o);
  o.threads = 2;
  CHECK(sdr_render_with(r, &o, &march, &ms, err, sizeof err) == 0, "%s", err);
  one_mode(r, SDR_MODE_ON_DEMAND, 1, 2, &x, &ip);
  CHECK(sdr_interp_eye_inside(ip, r) == 1, "the eye is inside");
  accounted(&x, "eye inside");
  CHECK(x.is.interpolated > x.is.rays / 2 && x.is.marched_eye_inside < x.is.rays / 10,
        "most rays interpolated: %lld of %lld (%lld marched for the eye)", x.is.interpolated,
        x.is.rays, x.is.marched_eye_inside);
  {
    double avg, max;
    image_error(&x.img, &march, &avg, &max);
    CHECK(avg < 0.004 && max < 0.05, "eye inside: pixel error avg %g max %g", avg, max);
    CHECK(x.is.err_color_max < 0.06 && x.is.err_opacity_max < 0.06,
          "eye inside: per-ray errors colour %g opacity %g", x.is.err_color_max,
          x.is.err_opacity_max);
  }
  sdr_interp_destroy(ip);
  sdr_image_free(&x.img);
  sdr_image_free(&march);
  sdr_renderer_destroy(r);
  sdr_scene_free(&s);
}

int main(void)
{
  test_raymap();
  test_modes();
  test_threads();
  test_overflow();
  test_save_load();
  test_eye_inside();
  printf("test_interp: ok\n");
  return 0;
}
