/* test_geometry.c: ray queries against boxes, spheres, planes, transforms and CSG, and the
 * warehouse windows: shadow tests checked against an independent analytic answer. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "geometry.h"
#include "render_fixtures.h"

static double next_u(unsigned long long *s)
{
  *s = *s * 6364136223846793005ull + 1442695040888963407ull;
  return (double)(*s >> 11) * (1.0 / 9007199254740992.0);
}

static sdr_geom_t *make(const sdr_scene_t *s)
{
  sdr_geom_t *g;
  char err[200];
  CHECK(sdr_geom_new(s, &g, err, sizeof err) == 0, "sdr_geom_new: %s", err);
  return g;
}

static void check_normal(sdr_vec3_t n, double x, double y, double z, const char *what)
{
  double d = n.x * x + n.y * y + n.z * z;
  CHECK_NEAR(fabs(d), 1.0, 1e-9, what);
}

static void test_primitives(void)
{
  sdr_scene_t s;
  sdr_geom_t *g;
  sdr_hit_t h;
  size_t b, sp, pl;
  fx_scene(&s);
  b = fx_box(&s, fx_v(1, 1, 1), fx_v(-1, -1, -1)); /* corners in any order, as POV */
  sp = fx_obj(&s, SDR_SHAPE_SPHERE, fx_v(0, 0, 10), fx_v(0, 0, 0), 2.0);
  pl = fx_obj(&s, SDR_SHAPE_PLANE, fx_v(0, 1, 0), fx_v(0, 0, 0), -3.0);
  fx_root(&s, b);
  fx_root(&s, sp);
  fx_root(&s, pl);
  g = make(&s);
  CHECK(sdr_geom_intersect(g, fx_v(0, 0, -5), fx_v(0, 0, 1), 0, HUGE_VAL, &h), "box hit");
  CHECK_NEAR(h.t, 4.0, 1e-12, "box t");
  CHECK(h.prim == &s.objects[b], "box prim");
  check_normal(h.normal, 0, 0, 1, "box normal");
  /* from inside the box, the first surface is its far side */
  CHECK(sdr_geom_intersect(g, fx_v(0, 0, 0), fx_v(0, 0, 1), 0, HUGE_VAL, &h), "inside hit");
  CHECK_NEAR(h.t, 1.0, 1e-12, "box exit t");
  CHECK(sdr_geom_intersect(g, fx_v(0, 0, 3), fx_v(0, 0, 2), 0, HUGE_VAL, &h), "sphere hit");
  CHECK_NEAR(h.t, 2.5, 1e-12, "sphere t in units of d");
  check_normal(h.normal, 0, 0, 1, "sphere normal");
  CHECK(sdr_geom_intersect(g, fx_v(5, 2, 0), fx_v(0, -1, 0), 0, HUGE_VAL, &h), "plane hit");
  CHECK_NEAR(h.t, 5.0, 1e-12, "plane t");
  check_normal(h.normal, 0, 1, 0, "plane normal");
  CHECK(!sdr_geom_intersect(g, fx_v(5, 2, 0), fx_v(0, 1, 0), 0, HUGE_VAL, &h), "miss upward");
  CHECK(!sdr_geom_intersect(g, fx_v(0, 0, -5), fx_v(0, 0, 1), 0, 3.9, &h), "tmax respected");
  CHECK(sdr_geom_occluded(g, fx_v(0, 0, -5), fx_v(0, 0, 1), 0, 4.5), "occluded by box");
  CHECK(!sdr_geom_occluded(g, fx_v(0, 0, -5), fx_v(0, 0, 1), 0, 3.5), "not yet");
  CHECK(sdr_geom_inside(g, fx_v(0.5, 0.2, -0.3)), "inside box");
  CHECK(sdr_geom_inside(g, fx_v(30, -4, 7)), "inside plane half-space");
  CHECK(!sdr_geom_inside(g, fx_v(3, 0, 0)), "outside everything");
  sdr_geom_destroy(g);
  sdr_scene_free(&s);
}

static void test_transforms(void)
{
  sdr_scene_t s;
  sdr_geom_t *g;
  sdr_hit_t h;
  sdr_xform_t t;
  size_t a, b;
  fx_scene(&s);
  a = fx_box(&s, fx_v(-1, -1, -1), fx_v(1, 1, 1)); /* scale 2, translate <10,0,0> */
  s.objects[a].has_xform = 1;
  sdr_xform_scale(&s.objects[a].xform, fx_v(2, 2, 2));
  sdr_xform_translate(&t, fx_v(10, 0, 0));
  sdr_xform_then(&s.objects[a].xform, &t);
  b = fx_box(&s, fx_v(-1, -1, -1), fx_v(1, 1, 1)); /* rotate 45 degrees about z */
  s.objects[b].has_xform = 1;
  sdr_xform_rotate(&s.objects[b].xform, fx_v(0, 0, 45));
  fx_root(&s, a);
  fx_root(&s, b);
  g = make(&s);
  CHECK(sdr_geom_intersect(g, fx_v(10, 0, -5), fx_v(0, 0, 1), 0, HUGE_VAL, &h), "scaled hit");
  CHECK_NEAR(h.t, 3.0, 1e-12, "scaled box t");
  CHECK(h.prim == &s.objects[a], "scaled prim");
  CHECK(sdr_geom_intersect(g, fx_v(11.9, 1.9, -5), fx_v(0, 0, 1), 0, HUGE_VAL, &h), "corner");
  CHECK(!sdr_geom_intersect(g, fx_v(12.1, 0, -5), fx_v(0, 0, 1), 0, HUGE_VAL, &h), "beside");
  CHECK(sdr_geom_intersect(g, fx_v(-5, 0, 0), fx_v(1, 0, 0), 0, HUGE_VAL, &h), "rotated hit");
  CHECK_NEAR(h.t, 5.0 - sqrt(2.0), 1e-12, "rotated box t (its corner)");
  CHECK(sdr_geom_intersect(g, fx_v(-5, 0.5, 0), fx_v(1, 0, 0), 0, HUGE_VAL, &h), "face hit");
  check_normal(h.normal, -sqrt(0.5), sqrt(0.5), 0, "rotated normal");
  sdr_geom_destroy(g);
  sdr_scene_free(&s);
}

static void test_csg(void)
{
  sdr_scene_t s;
  sdr_geom_t *g;
  sdr_hit_t h;
  size_t k[3], diff, inter, uni;
  fx_scene(&s);
  /* sphere r=2 at z=10 minus the half z < 10: hit on the flat cut face at z = 10 */
  k[0] = fx_obj(&s, SDR_SHAPE_SPHERE, fx_v(0, 0, 10), fx_v(0, 0, 0), 2.0);
  k[1] = fx_box(&s, fx_v(-5, -5, 0), fx_v(5, 5, 10));
  diff = fx_csg(&s, SDR_SHAPE_DIFFERENCE, k, 2);
  fx_root(&s, diff);
  /* two overlapping spheres at x = 20: the lens between them */
  k[0] = fx_obj(&s, SDR_SHAPE_SPHERE, fx_v(19, 0, 10), fx_v(0, 0, 0), 2.0);
  k[1] = fx_obj(&s, SDR_SHAPE_SPHERE, fx_v(21, 0, 10), fx_v(0, 0, 0), 2.0);
  inter = fx_csg(&s, SDR_SHAPE_INTERSECTION, k, 2);
  fx_root(&s, inter);
  /* two touching boxes at x = 40: one solid, no inner surface */
  k[0] = fx_box(&s, fx_v(39, -1, 0), fx_v(41, 1, 2));
  k[1] = fx_box(&s, fx_v(39, -1, 2), fx_v(41, 1, 4));
  uni = fx_csg(&s, SDR_SHAPE_UNION, k, 2);
  fx_root(&s, uni);
  g = make(&s);
  CHECK(sdr_geom_intersect(g, fx_v(0.5, 0, 0), fx_v(0, 0, 1), 0, HUGE_VAL, &h), "cut face");
  CHECK_NEAR(h.t, 10.0, 1e-12, "difference t");
  check_normal(h.normal, 0, 0, 1, "cut face normal");
  CHECK(sdr_geom_intersect(g, fx_v(0, 0, 20), fx_v(0, 0, -1), 0, HUGE_VAL, &h), "from behind");
  CHECK_NEAR(h.t, 8.0, 1e-12, "sphere side of the difference");
  CHECK(sdr_geom_intersect(g, fx_v(20, 0, 0), fx_v(0, 0, 1), 0, HUGE_VAL, &h), "lens");
  CHECK_NEAR(h.t, 10.0 - sqrt(3.0), 1e-12, "intersection t");
  CHECK(!sdr_geom_intersect(g, fx_v(17.5, 0, 0), fx_v(0, 0, 1), 0, HUGE_VAL, &h),
        "only in one sphere: not in the intersection");
  CHECK(sdr_geom_intersect(g, fx_v(40, 0, 1), fx_v(0, 0, 1), 0, HUGE_VAL, &h), "union exit");
  CHECK_NEAR(h.t, 3.0, 1e-12, "no surface between touching union members");
  CHECK(sdr_geom_inside(g, fx_v(40, 0, 3)) && !sdr_geom_inside(g, fx_v(0, 0, 9)), "inside");
  sdr_geom_destroy(g);
  sdr_scene_free(&s);
}

static void test_flags(void)
{
  sdr_scene_t s;
  sdr_geom_t *g;
  sdr_hit_t h;
  size_t a, b;
  fx_scene(&s);
  a = fx_box(&s, fx_v(-1, -1, 0), fx_v(1, 1, 1)); /* a media container: rgbt 1 */
  s.objects[a].mat.transmit = 1.0;
  b = fx_box(&s, fx_v(-1, -1, 5), fx_v(1, 1, 6));
  s.objects[b].no_shadow = 1;
  fx_root(&s, a);
  fx_root(&s, b);
  g = make(&s);
  CHECK(sdr_geom_intersect(g, fx_v(0, 0, -5), fx_v(0, 0, 1), 0, HUGE_VAL, &h), "hit");
  CHECK(h.prim == &s.objects[b] && fabs(h.t - 10.0) < 1e-12, "transparent box is no surface");
  CHECK(!sdr_geom_occluded(g, fx_v(0, 0, -5), fx_v(0, 0, 1), 0, 100), "no_shadow casts none");
  sdr_geom_destroy(g);
  sdr_scene_free(&s);
}

/* Is p lit by the warehouse sun? Independent answer: the ray toward the sun must leave the
 * room's air through the left wall (x = -60), and cross the 2-thick wall inside one window
 * opening (both crossings inside the opening, which is convex). Returns -1 when p is within
 * 1e-6 of an edge (no reliable answer). */
static int warehouse_lit(const double w[3], sdr_vec3_t p)
{
  double tx = (-60 - p.x) / w[0], ty = (50 - p.y) / w[1], tz = (-6 - p.z) / w[2];
  double t2 = (-62 - p.x) / w[0], e = 1e-6;
  double y1, z1, y2, z2, wz;
  int i;
  if (fabs(tx - ty) < e || fabs(tx - tz) < e)
    return -1;
  if (tx > ty || tx > tz)
    return 0; /* through the ceiling or the front wall: solid */
  y1 = p.y + tx * w[1], z1 = p.z + tx * w[2];
  y2 = p.y + t2 * w[1], z2 = p.z + t2 * w[2];
  for (i = 0, wz = 14; i < 4; i++, wz += 22) {
    double lo = wz - 4.5, hi = wz + 4.5;
    int in1 = y1 > 24 && y1 < 42 && z1 > lo && z1 < hi;
    int in2 = y2 > 24 && y2 < 42 && z2 > lo && z2 < hi;
    if (fabs(y1 - 24) < e || fabs(y1 - 42) < e || fabs(z1 - lo) < e || fabs(z1 - hi) < e ||
        fabs(y2 - 24) < e || fabs(y2 - 42) < e || fabs(z2 - lo) < e || fabs(z2 - hi) < e)
      return -1;
    if (in1 && in2)
      return 1;
  }
  return 0;
}

static void test_warehouse_windows(void)
{
  sdr_scene_t s;
  sdr_geom_t *g;
  sdr_hit_t h;
  unsigned long long seed = 2024;
  double w[3];
  sdr_vec3_t wd;
  int i, lit = 0, n = 0;
  fx_warehouse(&s);
  g = make(&s);
  wd = sdr_geom_light_dir(g, 0, fx_v(0, 0, 0), &w[0]);
  w[0] = wd.x, w[1] = wd.y, w[2] = wd.z;
  CHECK(w[0] < 0 && w[1] > 0 && w[2] < 0, "the sun is up, left and behind the eye");
  for (i = 0; i < 40000; i++) {
    sdr_vec3_t p = fx_v(-59.99 + 119.98 * next_u(&seed), 0.01 + 49.98 * next_u(&seed),
                        -5.99 + 105.98 * next_u(&seed));
    int want = warehouse_lit(w, p), got = sdr_geom_light_blocked(g, 0, &p) ? 0 : 1;
    if (want < 0)
      continue;
    CHECK(got == want, "sun at (%.6f, %.6f, %.6f): lit %d, expected %d", p.x, p.y, p.z, got,
          want);
    CHECK(!sdr_geom_inside(g, p), "room air is not solid");
    lit += got;
    n++;
  }
  printf("warehouse: %d of %d random room points sunlit\n", lit, n);
  CHECK(lit > n / 50 && lit < n / 2, "a plausible sunlit fraction: %d of %d", lit, n);
  CHECK(sdr_geom_inside(g, fx_v(-61, 10, 50)) && !sdr_geom_inside(g, fx_v(-61, 30, 58)),
        "wall solid, window open");
  {
    sdr_vec3_t q = fx_v(0, 10, 50);
    CHECK(sdr_geom_light_blocked(g, 1, &q) == 0, "shadowless light never blocked");
  }
  /* out through the middle of a window: nothing is hit; beside it: the wall's inner face */
  CHECK(!sdr_geom_intersect(g, fx_v(0, 33, 58), fx_v(-1, 0, 0), 0, HUGE_VAL, &h), "window");
  CHECK(sdr_geom_intersect(g, fx_v(0, 10, 58), fx_v(-1, 0, 0), 0, HUGE_VAL, &h), "wall");
  CHECK_NEAR(h.t, 60.0, 1e-9, "inner face of the left wall");
  check_normal(h.normal, 1, 0, 0, "wall normal");
  /* the window reveal: a ray slanting through the opening hits its side (z = 58 + 4.5) */
  CHECK(sdr_geom_intersect(g, fx_v(-59, 33, 60), fx_v(-1, 0, 1), 0, HUGE_VAL, &h), "reveal");
  CHECK_NEAR(h.t, 2.5, 1e-9, "window side face");
  check_normal(h.normal, 0, 0, 1, "reveal normal");
  sdr_geom_destroy(g);
  sdr_scene_free(&s);
}


/* The fast shadow paths (the light buffer of a parallel light, the list-free occlusion test)
 * against the general interval-list intersection, on transformed CSG: for points above the
 * floor plane, the sun is blocked exactly when the ray toward it meets a surface. */
static void test_shadow_paths_agree(void)
{
  sdr_scene_t s;
  sdr_geom_t *g;
  sdr_light_t *l;
  sdr_xform_t t;
  unsigned long long seed = 77;
  size_t k[4], o;
  int i, j, blocked = 0, n = 0;
  fx_scene(&s);
  fx_root(&s, fx_obj(&s, SDR_SHAPE_PLANE, fx_v(0, 1, 0), fx_v(0, 0, 0), 0.0)); /* floor y < 0 */
  for (j = 0; j < 3; j++) { /* a union of three rotated, scaled slabs */
    k[j] = fx_box(&s, fx_v(-4, 0, -0.5), fx_v(4, 1, 0.5));
    s.objects[k[j]].has_xform = 1;
    sdr_xform_rotate(&s.objects[k[j]].xform, fx_v(10.0 * j, 35.0 * j, 5));
    sdr_xform_translate(&t, fx_v(-6 + 6.0 * j, 8 + j, 3 * j - 3));
    sdr_xform_then(&s.objects[k[j]].xform, &t);
  }
  fx_root(&s, fx_csg(&s, SDR_SHAPE_UNION, k, 3));
  /* a ball with two square holes through it (a difference of primitives) */
  k[0] = fx_obj(&s, SDR_SHAPE_SPHERE, fx_v(5, 12, 6), fx_v(0, 0, 0), 3.0);
  k[1] = fx_box(&s, fx_v(4, 11, 0), fx_v(6, 13, 12));
  k[2] = fx_box(&s, fx_v(0, 11.5, 5.5), fx_v(10, 12.5, 6.5));
  fx_root(&s, fx_csg(&s, SDR_SHAPE_DIFFERENCE, k, 3));
  /* an intersection under a non-uniform scale: a lens-shaped cap */
  k[0] = fx_obj(&s, SDR_SHAPE_SPHERE, fx_v(0, 0, 0), fx_v(0, 0, 0), 2.0);
  k[1] = fx_box(&s, fx_v(-3, 0.5, -3), fx_v(3, 3, 3));
  o = fx_csg(&s, SDR_SHAPE_INTERSECTION, k, 2);
  s.objects[o].has_xform = 1;
  sdr_xform_scale(&s.objects[o].xform, fx_v(2, 1, 3));
  sdr_xform_translate(&t, fx_v(-5, 14, 8));
  sdr_xform_then(&s.objects[o].xform, &t);
  fx_root(&s, o);
  l = fx_light(&s, fx_v(-300, 1000, -200), fx_c(1, 1, 1));
  l->parallel = 1;
  l->point_at = fx_v(0, 0, 0);
  g = make(&s);
  for (i = 0; i < 30000; i++) {
    sdr_vec3_t p = fx_v(-15 + 30 * next_u(&seed), 0.01 + 14 * next_u(&seed),
                        -10 + 25 * next_u(&seed));
    double dist;
    sdr_vec3_t w = sdr_geom_light_dir(g, 0, p, &dist);
    sdr_hit_t h;
    int fast, general;
    if (sdr_geom_inside(g, p))
      continue;
    fast = sdr_geom_light_blocked(g, 0, &p);
    general = sdr_geom_intersect(g, p, w, 1e-6, HUGE_VAL, &h);
    CHECK(fast == general, "point (%.6f, %.6f, %.6f): light buffer %d, intersection %d", p.x, p.y,
          p.z, fast, general);
    CHECK(sdr_geom_occluded(g, p, w, 1e-6, 1e9) == general, "occluded() agrees");
    blocked += fast;
    n++;
  }
  printf("shadow paths: %d of %d points blocked\n", blocked, n);
  CHECK(blocked > n / 50 && blocked < n / 2, "a non-trivial case: %d of %d", blocked, n);
  sdr_geom_destroy(g);
  sdr_scene_free(&s);
}

int main(void)
{
  test_primitives();
  test_transforms();
  test_csg();
  test_flags();
  test_warehouse_windows();
  test_shadow_paths_agree();
  printf("test_geometry: ok\n");
  return 0;
}
