/* interp_check.h: helpers of the rendering-by-interpolation tests (test_interp.c for the
 * sd-tree modes, test_kdindex.c for the kd-tree index): one render with its statistics, the
 * per-channel pixel error of two images, and the check that every ray meeting the box is
 * accounted for. Header-only, static functions; include after render_fixtures.h. */
#ifndef SDR_TEST_INTERP_CHECK_H
#define SDR_TEST_INTERP_CHECK_H

#include <math.h>

#include "interp.h"
#include "render.h"
#include "render_fixtures.h"

/* One render by interpolation: the image (owned: sdr_image_free), the renderer's and the
 * interpolator's statistics. */
typedef struct run {
  sdr_image_t img;
  sdr_render_stats_t rs;
  sdr_interp_stats_t is;
} run_t;

/* The paper's method as it stands, for the tests of its modes on tiny images: the absolute
 * threshold with the vertex spread, the box's line space, no resolution limit, no sample budget,
 * no largest leaf, no parent check (the renderer's economy is tested on its own). */
static inline void paper_opts(sdr_interp_opts_t *o)
{
  o->tolerance = 0.0;
  o->line_space = SDR_LINES_BOX;
  o->min_rays = 0.0;
  o->max_rays = 0.0;
  o->budget = 0.0;
  o->parent_factor = 0.0;
  o->error_measure = SD_ERROR_VERTEX_SPREAD;
  o->depth = 40;
}

/* Render with ip on `threads` threads into *out (the test stops on failure). */
static inline void render_interp(sdr_interp_t *ip, const sdr_renderer_t *r, int threads, run_t *out)
{
  sdr_render_opts_t o;
  char err[512];
  sdr_render_opts_init(&o);
  o.threads = threads;
  out->img.rgba = NULL;
  CHECK(sdr_interp_render(ip, r, &o, &out->img, &out->rs, err, sizeof err) == 0, "render: %s",
        err);
  sdr_interp_stats(ip, &out->is);
}

/* Average and largest absolute difference over every channel of every pixel (same sizes). */
static inline void image_error(const sdr_image_t *a, const sdr_image_t *b, double *avg, double *max)
{
  size_t i, n = (size_t)a->width * a->height * 4;
  *avg = *max = 0.0;
  for (i = 0; i < n; i++) {
    double e = fabs((double)a->rgba[i] - b->rgba[i]);
    *avg += e / n;
    if (e > *max)
      *max = e;
  }
}

/* Most eye rays meet the box, and each of those is interpolated or marched for one reason. */
static inline void accounted(const run_t *x, const char *what)
{
  const sdr_interp_stats_t *s = &x->is;
  CHECK(s->rays > x->rs.rays / 2 && s->rays <= x->rs.rays,
        "%s: most eye rays meet the box: %lld of %lld", what, s->rays, x->rs.rays);
  CHECK(s->interpolated + s->marched_depth + s->marched_not_final + s->marched_eye_inside +
                s->marched_clipped + s->marched_resolution == s->rays,
        "%s: every ray accounted for: %lld + %lld + %lld + %lld + %lld + %lld != %lld", what,
        s->interpolated, s->marched_depth, s->marched_not_final, s->marched_eye_inside,
        s->marched_clipped, s->marched_resolution, s->rays);
}

#endif
