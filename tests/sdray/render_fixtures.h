/* render_fixtures.h: scenes built in C for the renderer tests (test_geometry, test_shade,
 * test_render), independent of the parser so that those tests check the renderer alone.
 * Header-only, static functions; the scene owns everything (sdr_scene_free frees it). */
#ifndef SDR_RENDER_FIXTURES_H
#define SDR_RENDER_FIXTURES_H

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "scene.h"

#define FX_CAP 64

#include "check.h"

#define CHECK_NEAR(a, b, tol, what)                                                         \
  do {                                                                                      \
    double a_ = (a), b_ = (b);                                                              \
    CHECK(fabs(a_ - b_) <= (tol), "%s: got %.9g, expected %.9g (tol %g)", what, a_, b_,     \
          (double)(tol));                                                                   \
  } while (0)

static inline sdr_vec3_t fx_v(double x, double y, double z)
{
  sdr_vec3_t v;
  v.x = x, v.y = y, v.z = z;
  return v;
}

static inline sdr_rgb_t fx_c(double r, double g, double b)
{
  sdr_rgb_t c;
  c.r = r, c.g = g, c.b = b;
  return c;
}

/* An empty scene with room for FX_CAP objects and lights. */
static inline void fx_scene(sdr_scene_t *s)
{
  sdr_scene_init(s);
  s->objects = calloc(FX_CAP, sizeof *s->objects);
  s->roots = calloc(FX_CAP, sizeof *s->roots);
  s->children = calloc(FX_CAP, sizeof *s->children);
  s->lights = calloc(FX_CAP, sizeof *s->lights);
  if (!s->objects || !s->roots || !s->children || !s->lights) {
    fprintf(stderr, "out of memory\n");
    exit(1);
  }
}

/* Add an object (not yet a root); returns its index. Material: grey 0.5, POV defaults. */
static inline size_t fx_obj(sdr_scene_t *s, sdr_shape_kind_t kind, sdr_vec3_t a, sdr_vec3_t b,
                            double r)
{
  sdr_object_t *o = &s->objects[s->n_objects];
  if (s->n_objects >= FX_CAP) {
    fprintf(stderr, "fixture too big\n");
    exit(1);
  }
  memset(o, 0, sizeof *o);
  o->kind = kind;
  o->a = a;
  o->b = b;
  o->r = r;
  sdr_xform_identity(&o->xform);
  o->mat.color = fx_c(0.5, 0.5, 0.5);
  o->mat.ambient = 0.1;
  o->mat.diffuse = 0.6;
  return s->n_objects++;
}

static inline size_t fx_box(sdr_scene_t *s, sdr_vec3_t a, sdr_vec3_t b)
{
  return fx_obj(s, SDR_SHAPE_BOX, a, b, 0.0);
}

/* A CSG node over the n objects in kids (all added before). */
static inline size_t fx_csg(sdr_scene_t *s, sdr_shape_kind_t kind, const size_t *kids, size_t n)
{
  size_t i, o = fx_obj(s, kind, fx_v(0, 0, 0), fx_v(0, 0, 0), 0.0);
  s->objects[o].first_child = s->n_children;
  s->objects[o].n_children = n;
  for (i = 0; i < n; i++)
    s->children[s->n_children++] = kids[i];
  return o;
}

static inline void fx_root(sdr_scene_t *s, size_t o)
{
  s->roots[s->n_roots++] = o;
}

static inline sdr_light_t *fx_light(sdr_scene_t *s, sdr_vec3_t pos, sdr_rgb_t color)
{
  sdr_light_t *l = &s->lights[s->n_lights++];
  memset(l, 0, sizeof *l);
  l->location = pos;
  l->color = color;
  l->media_interaction = 1;
  return l;
}

/* The warehouse of the paper's section 4, as bench/peer/warehouse-peer.pov builds it: a closed
 * room with four windows in the left wall, a parallel sun shining in, the smoke box filling the
 * room in front of the eye. Media parameters are the calibrated ones of scenes/warehouse.sds. */
static inline void fx_warehouse(sdr_scene_t *s)
{
  size_t kids[6], room, i;
  sdr_vec3_t sun_dir;
  double len, wz;
  sdr_light_t *l;
  fx_scene(s);
  kids[0] = fx_box(s, fx_v(-62, -2, -8), fx_v(62, 52, 102));
  kids[1] = fx_box(s, fx_v(-60, 0, -6), fx_v(60, 50, 100));
  for (i = 0, wz = 14; i < 4; i++, wz += 22)
    kids[2 + i] = fx_box(s, fx_v(-63, 24, wz - 4.5), fx_v(-59, 42, wz + 4.5));
  room = fx_csg(s, SDR_SHAPE_DIFFERENCE, kids, 6);
  for (i = 0; i <= room; i++) {
    s->objects[i].mat.color = fx_c(0.55, 0.53, 0.50);
    s->objects[i].mat.ambient = 0.0;
    s->objects[i].mat.diffuse = 0.7;
  }
  fx_root(s, room);
  len = sqrt(1.0 + 0.36 + 0.2025);
  sun_dir = fx_v(1.0 / len, -0.6 / len, 0.45 / len);
  l = fx_light(s, fx_v(-2000 * sun_dir.x, -2000 * sun_dir.y, 50 - 2000 * sun_dir.z),
               fx_c(2.5, 2.5, 2.5));
  l->parallel = 1;
  l->point_at = fx_v(0, 0, 50);
  l = fx_light(s, fx_v(0, 45, 20), fx_c(0.08, 0.08, 0.08));
  l->shadowless = 1;
  l->media_interaction = 0;
  s->ambient_light = fx_c(0, 0, 0);
  s->has_camera = 1;
  s->camera.location = fx_v(0, 25, -0.5);
  s->camera.look_at = fx_v(0, 25, 100);
  s->camera.angle = 84;
  s->media.present = 1;
  s->media.box_min = fx_v(-59.999, 0.001, 0);
  s->media.box_max = fx_v(59.999, 49.999, 99.999);
  s->media.stepsize = 0.3;
  s->media.density = 0.0027;
  s->media.freq = 0.08;
  s->media.smokevary = 1.0;
  s->media.lightscale = 15.0;
}

/* A smoke box seen from just outside its front face (so every ray enters through that face, as
 * in the warehouse), a back wall behind it, one point light; width x height pixels, rays per
 * pixel. For the interpolation tests. */
static inline void fx_smoke_box(sdr_scene_t *s, int width, int height, int rays)
{
  fx_scene(s);
  fx_root(s, fx_box(s, fx_v(-6, -6, 4.5), fx_v(6, 6, 5)));
  fx_light(s, fx_v(3, 4, -3), fx_c(1, 1, 1));
  s->has_camera = 1;
  s->camera.location = fx_v(0.1, 0.05, -0.3);
  s->camera.look_at = fx_v(0, 0, 4);
  s->camera.angle = 50;
  s->media.present = 1;
  s->media.box_min = fx_v(-1.5, -1.5, 0);
  s->media.box_max = fx_v(1.5, 1.5, 4);
  s->media.stepsize = 0.1;
  s->media.density = 1.5;
  s->media.lightscale = 1;
  s->media.freq = 0.6;
  s->settings.width = width;
  s->settings.height = height;
  s->settings.rays_per_pixel = rays;
}

#endif
