/* test_footprint.c: the eye rays a simplex of line space holds (footprint.h), against a brute
 * force count of the eye rays of a small image that meet the box: for cameras outside and
 * inside the box, looking along every axis both ways (so every class is seen, and the box's
 * silhouette cuts the view), and simplices of many sizes around eye rays' points and away from
 * them. */
#include <math.h>
#include <stdint.h>
#include <stdio.h>

#include "footprint.h"
#include "raymap.h"
#include "render_fixtures.h"

#define W 64
#define H 48
#define K 2 /* K x K rays per pixel */

static uint32_t rng_state = 2024u;
static double rnd(void) /* in [0, 1) */
{
  rng_state = rng_state * 1664525u + 1013904223u;
  return (rng_state >> 8) / 16777216.0;
}

static sdr_vec3_t cross(sdr_vec3_t a, sdr_vec3_t b)
{
  return fx_v(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x);
}

/* A camera at eye looking along fwd (unit-ish), 60 degrees wide, 4:3. */
static sdr_camera_rays_t camera(sdr_vec3_t eye, sdr_vec3_t fwd, sdr_vec3_t sky)
{
  sdr_camera_rays_t c;
  sdr_vec3_t r = cross(sky, fwd);
  double lr = sqrt(r.x * r.x + r.y * r.y + r.z * r.z), wide = 2.0 * tan(3.14159265358979323846 / 6.0);
  c.eye = eye;
  c.dir = fwd;
  c.right = fx_v(r.x / lr * wide, r.y / lr * wide, r.z / lr * wide);
  c.up = cross(fwd, c.right);
  c.up = fx_v(c.up.x * 0.75, c.up.y * 0.75, c.up.z * 0.75);
  c.rays = (double)W * H * K * K;
  return c;
}

/* Barycentrics of x in the simplex v: 1 if all are >= 0. */
static int inside(const double v[5][4], const double x[4])
{
  double a[4][5];
  int i, j, k;
  for (i = 0; i < 4; i++) {
    for (j = 0; j < 4; j++)
      a[i][j] = v[j + 1][i] - v[0][i];
    a[i][4] = x[i] - v[0][i];
  }
  for (k = 0; k < 4; k++) {
    int p = k;
    for (i = k + 1; i < 4; i++)
      if (fabs(a[i][k]) > fabs(a[p][k]))
        p = i;
    for (j = 0; j < 5; j++) {
      double t = a[p][j];
      a[p][j] = a[k][j];
      a[k][j] = t;
    }
    for (i = 0; i < 4; i++)
      if (i != k) {
        double g = a[i][k] / a[k][k];
        for (j = k; j < 5; j++)
          a[i][j] -= g * a[k][j];
      }
  }
  {
    double sum = 0.0;
    for (i = 0; i < 4; i++) {
      double mu = a[i][4] / a[i][i];
      if (mu < 0.0)
        return 0;
      sum += mu;
    }
    return sum <= 1.0;
  }
}

/* The eye rays of class cls that meet the box and whose lines lie in v, counted one by one. */
static long missed; /* rays in a simplex that miss the box (brute counts them out) */

static int brute(const sdr_camera_rays_t *c, const sdr_raymap_t *m, int cls, const double v[5][4])
{
  int px, py, n = 0;
  for (py = 0; py < H * K; py++)
    for (px = 0; px < W * K; px++) {
      double u = (px + 0.5) / (W * K) - 0.5, w = 0.5 - (py + 0.5) / (H * K), x[4];
      sdr_vec3_t d = fx_v(c->dir.x + u * c->right.x + w * c->up.x,
                          c->dir.y + u * c->right.y + w * c->up.y,
                          c->dir.z + u * c->right.z + w * c->up.z);
      const double o[3] = {c->eye.x, c->eye.y, c->eye.z}, dd[3] = {d.x, d.y, d.z};
      double t0 = 0.0, t1 = HUGE_VAL;
      int k;
      if (sdr_raymap_point(m, c->eye, d, &k, x) != 0 || k != cls)
        continue;
      if (!sdr_box_clip(m->lo, m->hi, o, dd, &t0, &t1)) {
        missed += inside(v, x); /* misses the box: not counted */
        continue;
      }
      n += inside(v, x);
    }
  return n;
}

/* The 4D point of the eye ray through image point (u, v); its class in *cls. */
static void ray_point(const sdr_camera_rays_t *c, const sdr_raymap_t *m, double u, double w,
                      int *cls, double x[4])
{
  sdr_vec3_t d = fx_v(c->dir.x + u * c->right.x + w * c->up.x,
                      c->dir.y + u * c->right.y + w * c->up.y,
                      c->dir.z + u * c->right.z + w * c->up.z);
  CHECK(sdr_raymap_point(m, c->eye, d, cls, x) == 0, "ray point");
}

int main(void)
{
  static const double dirs[6][3] = {{1, 0.2, 0.1},  {-1, 0.1, -0.2}, {0.1, 1, 0.3},
                                    {0.2, -1, 0.1}, {0.1, 0.2, 1},   {-0.2, 0.1, -1}};
  sdr_raymap_t box;
  int e, d, trial, checked = 0, big = 0;
  double worst = 0.0;
  CHECK(sdr_raymap_init(&box, fx_v(-4, -3, -5), fx_v(5, 4, 6)) == 0, "box");
  for (e = 0; e < 2; e++)
    for (d = 0; d < 6; d++) {
      /* outside: 20 units back from the box centre along the view; inside: near the centre */
      const double *f = dirs[d];
      sdr_vec3_t fwd = fx_v(f[0], f[1], f[2]);
      sdr_vec3_t eye = e == 0 ? fx_v(0.5 - 20 * f[0], 0.5 - 20 * f[1], 0.5 - 20 * f[2])
                              : fx_v(0.7, -0.4, 0.3);
      sdr_vec3_t sky = fabs(f[1]) > 0.9 ? fx_v(1, 0, 0) : fx_v(0, 1, 0);
      sdr_camera_rays_t c = camera(eye, fwd, sky);
      sdr_raymap_t m = box;
      sdr_footprint_t fp[SDR_RAYMAP_CLASSES];
      int k;
      for (k = 0; k < SDR_RAYMAP_CLASSES; k++)
        sdr_footprint_init(&fp[k], &c, &m, k);
      for (trial = 0; trial < 60; trial++) {
        double v[5][4], x[4], size = pow(10.0, -0.5 + 1.7 * rnd());
        int cls, i, j, n;
        double got;
        ray_point(&c, &m, 0.9 * (rnd() - 0.5), 0.9 * (rnd() - 0.5), &cls, x);
        /* a random simplex around x (or, one time in four, shifted off the sheet) */
        for (i = 0; i < 5; i++)
          for (j = 0; j < 4; j++)
            v[i][j] = x[j] + size * (2.0 * rnd() - 1.0) + (trial % 4 == 3 ? 3.0 * size : 0.0);
        got = sdr_footprint_rays(&fp[cls], (const double(*)[4])v);
        n = brute(&c, &m, cls, (const double(*)[4])v);
        /* the brute count is a lattice of rays: it differs from the area by about the
         * polygon's perimeter in ray spacings */
        {
          double allow = 6.0 + 4.0 * sqrt((double)n) + 0.02 * n, err = fabs(got - n);
          CHECK(err <= allow, "eye %s, view %d, class %d, size %g: footprint %.2f, brute %d",
                e ? "inside" : "outside", d, cls, size, got, n);
          if (n > 0 && err / n > worst && n >= 100)
            worst = err / n;
        }
        checked++;
        big += n >= 100;
      }
    }
  CHECK(big >= 40, "enough large footprints were checked (%d)", big);
  CHECK(missed > 1000, "the silhouette mattered: %ld rays in simplices missed the box", missed);
  printf("test_footprint: %d simplices, %d with >= 100 rays, largest relative error there %.3f\n",
         checked, big, worst);
  return 0;
}
