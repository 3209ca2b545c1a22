/* test_scene.c: the scene model's defaults and the affine transforms (scene.c).
 *
 * Transforms are checked against hand-derived values and against POV-Ray 3.7 itself: the
 * vrotate values below were printed by `povray` 3.7.0.10 with #debug vstr(vrotate(...)).
 */
#include "scene.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#define SDR_TEST_COUNT_FAILURES
#include "check.h"

static sdr_vec3_t v3(double x, double y, double z)
{
  sdr_vec3_t v;
  v.x = x;
  v.y = y;
  v.z = z;
  return v;
}

static int near3(sdr_vec3_t a, sdr_vec3_t b, double tol)
{
  return fabs(a.x - b.x) <= tol && fabs(a.y - b.y) <= tol && fabs(a.z - b.z) <= tol;
}

static double dot3(sdr_vec3_t a, sdr_vec3_t b)
{
  return a.x * b.x + a.y * b.y + a.z * b.z;
}

static void test_defaults(void)
{
  sdr_scene_t s;
  sdr_scene_init(&s);
  CHECK(s.settings.width == 800 && s.settings.height == 600, "default size");
  CHECK(s.settings.rays_per_pixel == 9, "default rays");
  CHECK(s.settings.mode == SDR_MODE_ON_DEMAND && s.settings.passes == 1,
        "rendering by interpolation by default");
  CHECK(s.settings.tolerance == SDR_DEFAULT_TOLERANCE && s.settings.threshold == 0.015 &&
            s.settings.min_rays == SDR_DEFAULT_MIN_RAYS &&
            s.settings.max_rays == SDR_DEFAULT_MAX_RAYS &&
            s.settings.budget == SDR_DEFAULT_BUDGET && s.settings.depth == SDR_DEFAULT_DEPTH &&
            s.settings.weight_color == 1.0 && s.settings.weight_opacity == 1.0,
        "default sd-tree params");
  CHECK(s.media.density == 60 && s.media.stepsize == 0.1 && s.media.lightscale == 15,
        "AppNote defaults");
  CHECK(s.media.integend == 1000 && s.media.octaves == 3 && s.media.lit_octaves == 1,
        "AppNote defaults 2");
  CHECK(!s.media.present && s.n_lights == 0 && s.n_objects == 0, "empty scene");
  CHECK(near3(s.camera.right, v3(1.33, 0, 0), 1e-15), "camera right");
  CHECK(near3(s.camera.look_at, v3(0, 0, 1), 0), "camera look_at");
  CHECK(s.ambient_light.r == 1 && s.background.g == 0, "ambient and background");
  /* free on an initialised (empty) scene is allowed and leaves it initialised */
  sdr_scene_free(&s);
  CHECK(s.settings.width == 800 && s.lights == NULL, "free re-initialises");
}

/* POV applies transforms in the order written: `scale 2 translate x` maps p to 2p + x, while
 * `translate x scale 2` maps it to 2(p + x). */
static void test_order(void)
{
  sdr_xform_t a, b, t;
  sdr_vec3_t p = v3(1, 2, 3);
  sdr_xform_scale(&a, v3(2, 2, 2));
  sdr_xform_translate(&b, v3(1, 0, 0));
  t = a;
  sdr_xform_then(&t, &b);
  CHECK(near3(sdr_xform_point(&t, p), v3(3, 4, 6), 1e-15), "scale then translate");
  t = b;
  sdr_xform_then(&t, &a);
  CHECK(near3(sdr_xform_point(&t, p), v3(4, 4, 6), 1e-15), "translate then scale");
  /* rotate then translate vs translate then rotate */
  sdr_xform_rotate(&a, v3(0, 0, 90));
  t = a;
  sdr_xform_then(&t, &b);
  CHECK(near3(sdr_xform_point(&t, v3(1, 0, 0)), v3(1, 1, 0), 1e-15), "rotate then translate");
  t = b;
  sdr_xform_then(&t, &a);
  CHECK(near3(sdr_xform_point(&t, v3(1, 0, 0)), v3(0, 2, 0), 1e-15), "translate then rotate");
}

static void test_rotate(void)
{
  sdr_xform_t t;
  sdr_xform_rotate(&t, v3(90, 0, 0));
  CHECK(near3(sdr_xform_point(&t, v3(0, 1, 0)), v3(0, 0, 1), 0), "x*90 takes y to z (exact)");
  sdr_xform_rotate(&t, v3(0, 90, 0));
  CHECK(near3(sdr_xform_point(&t, v3(1, 0, 0)), v3(0, 0, -1), 0), "y*90 takes x to -z");
  sdr_xform_rotate(&t, v3(0, 0, 90));
  CHECK(near3(sdr_xform_point(&t, v3(1, 0, 0)), v3(0, 1, 0), 0), "z*90 takes x to y");
  sdr_xform_rotate(&t, v3(0, -270, 0));
  CHECK(near3(sdr_xform_point(&t, v3(1, 0, 0)), v3(0, 0, -1), 0), "y*-270 = y*90");
  /* POV-Ray 3.7: vrotate(<1,2,3>, <30,40,50>) = <1.801281, 2.507690, 2.113499> */
  sdr_xform_rotate(&t, v3(30, 40, 50));
  CHECK(near3(sdr_xform_point(&t, v3(1, 2, 3)), v3(1.801281, 2.507690, 2.113499), 1e-6),
        "x then y then z matches POV-Ray vrotate");
  /* and that is not the same as z then y then x */
  {
    sdr_xform_t zx, r;
    sdr_xform_rotate(&zx, v3(0, 0, 50));
    sdr_xform_rotate(&r, v3(0, 40, 0));
    sdr_xform_then(&zx, &r);
    sdr_xform_rotate(&r, v3(30, 0, 0));
    sdr_xform_then(&zx, &r);
    CHECK(!near3(sdr_xform_point(&zx, v3(1, 2, 3)), v3(1.801281, 2.507690, 2.113499), 1e-3),
          "axis order matters");
  }
  /* a rotation keeps lengths */
  CHECK(fabs(dot3(sdr_xform_vector(&t, v3(1, 2, 3)), sdr_xform_vector(&t, v3(1, 2, 3))) - 14) <
            1e-12,
        "rotation is orthogonal");
}

/* Composite of many random-ish pieces: inverse round trips for points and vectors, and
 * normals stay perpendicular to transformed tangents. */
static void test_inverse(void)
{
  sdr_xform_t t, piece;
  int i;
  unsigned state = 12345u;
  sdr_xform_identity(&t);
  for (i = 0; i < 30; i++) {
    double r[3];
    int k;
    for (k = 0; k < 3; k++) {
      state = state * 1103515245u + 12345u;
      r[k] = ((state >> 8) % 2001) / 1000.0 - 1.0; /* [-1, 1] */
    }
    switch (i % 3) {
    case 0:
      sdr_xform_translate(&piece, v3(5 * r[0], 5 * r[1], 5 * r[2]));
      break;
    case 1:
      sdr_xform_rotate(&piece, v3(180 * r[0], 180 * r[1], 180 * r[2]));
      break;
    default:
      sdr_xform_scale(&piece, v3(1.1 + r[0] * 0.5, -(1.2 + r[1] * 0.5), 0.9 + r[2] * 0.3));
      break;
    }
    sdr_xform_then(&t, &piece);
  }
  {
    sdr_vec3_t p = v3(0.3, -1.7, 2.5), q, tan = v3(1, 2, -1), nrm = v3(-1, 1, 1);
    q = sdr_xform_point(&t, p);
    CHECK(near3(sdr_xform_inv_point(&t, q), p, 1e-9), "inverse point round trip");
    CHECK(near3(sdr_xform_point(&t, sdr_xform_inv_point(&t, p)), p, 1e-9),
          "forward of inverse round trip");
    CHECK(near3(sdr_xform_inv_vector(&t, sdr_xform_vector(&t, tan)), tan, 1e-9),
          "inverse vector round trip");
    CHECK(fabs(dot3(tan, nrm)) < 1e-15, "tangent perpendicular to normal");
    CHECK(fabs(dot3(sdr_xform_vector(&t, tan), sdr_xform_normal(&t, nrm))) < 1e-9,
          "transformed normal stays perpendicular");
    /* vectors ignore translation */
    sdr_xform_translate(&piece, v3(7, 8, 9));
    CHECK(near3(sdr_xform_vector(&piece, tan), tan, 0), "vector ignores translation");
  }
  /* then() may take a copy of its own argument */
  {
    sdr_xform_t a, b;
    sdr_xform_translate(&a, v3(1, 2, 3));
    b = a;
    sdr_xform_then(&a, &b);
    CHECK(near3(sdr_xform_point(&a, v3(0, 0, 0)), v3(2, 4, 6), 0), "compose with itself");
  }
}

int main(void)
{
  test_defaults();
  test_order();
  test_rotate();
  test_inverse();
  if (failures) {
    fprintf(stderr, "test_scene: %d failure(s)\n", failures);
    return 1;
  }
  printf("test_scene: all checks passed\n");
  return 0;
}
