/* geometry.h: ray queries against the scene's solids: first hit (with normal and material) and
 * shadow tests, for boxes, spheres, planes and CSG union / difference / intersection under
 * affine transforms, plus cylinders, cones and tori.
 *
 * A ray meets a solid in a list of parameter intervals; CSG combines the lists (union merges,
 * intersection intersects, difference subtracts), so window openings cut out of a wall are
 * exact, not approximated. Each CSG node has a world-space bounding box that lets a ray skip
 * the whole subtree. For every parallel light the object-space light direction of every
 * primitive is precomputed, so the per-march-step shadow test only transforms the point.
 *
 * Transparency: a root object whose material has transmit >= 1 (a media container) is neither
 * a surface nor a shadow caster; partial transmit is treated as opaque. A root object with
 * no_shadow casts no shadow. A ray crosses at most SDR_GEOM_MAX_SPANS separate pieces of one
 * root object; beyond that the farthest pieces are dropped.
 */
#ifndef SDR_GEOMETRY_H
#define SDR_GEOMETRY_H

#include <stddef.h>

#include "scene.h"

#ifdef __cplusplus
extern "C" {
#endif

#define SDR_GEOM_MAX_SPANS 32

/* The scene's solids prepared for queries (opaque, read-only after creation: all queries are
 * reentrant and thread-safe). */
typedef struct sdr_geom sdr_geom_t;

/* Prepare the objects and lights of s. s is borrowed and must outlive the result. Returns 0, or
 * -1 with a message in err (out of memory, malformed CSG child list, CSG nested deeper than 64).
 * Cost: O(objects * lights). */
int sdr_geom_new(const sdr_scene_t *s, sdr_geom_t **out, char *err, size_t errlen);

/* Free; NULL is a no-op. */
void sdr_geom_destroy(sdr_geom_t *g);

/* A ray's first surface hit. */
typedef struct sdr_hit {
  double t;                 /* ray parameter of the hit */
  sdr_vec3_t normal;        /* unit world-space normal, sign arbitrary (face it yourself) */
  const sdr_object_t *prim; /* the primitive whose surface was hit (material: prim->mat) */
} sdr_hit_t;

/* First surface of a visible root object along o + t*d with tmin < t < tmax (d need not be
 * unit; t is in units of d). Returns 1 and fills *hit, or 0. Allocates nothing. Cost: O(objects)
 * (bounding boxes cut it down). */
int sdr_geom_intersect(const sdr_geom_t *g, sdr_vec3_t o, sdr_vec3_t d, double tmin, double tmax,
                       sdr_hit_t *hit);

/* 1 if a surface of a shadow-casting object lies on o + t*d for some tmin < t < tmax, else 0
 * (POV-Ray's shadow rule: a ray that stays inside a solid, in front of a plane used as a wall,
 * say, is not blocked by it). */
int sdr_geom_occluded(const sdr_geom_t *g, sdr_vec3_t o, sdr_vec3_t d, double tmin, double tmax);

/* 1 if light number li of the scene is blocked from point p, else 0 (always 0 for a shadowless
 * light). Parallel lights use the precomputed directions; as in POV-Ray, only solids between p
 * and the plane through the light's location perpendicular to its direction cast shadows.
 * Self-intersection is avoided by starting the shadow ray a tiny relative distance from p.
 * Cost: O(objects), the cheapest query here; p is passed by address because this is the march's
 * innermost call (a 24-byte struct by value goes through the stack, and its copy stalls). */
int sdr_geom_light_blocked(const sdr_geom_t *g, size_t li, const sdr_vec3_t *p);

/* Unit direction from p toward light li and the distance to it (HUGE_VAL for parallel lights). */
sdr_vec3_t sdr_geom_light_dir(const sdr_geom_t *g, size_t li, sdr_vec3_t p, double *dist);

/* The pieces of o + t*d with tmin < t < tmax inside root object oi (any root, media
 * containers included): up to max intervals (t0[i], t1[i]) in increasing order; returns their
 * number (a piece beyond max is dropped). d need not be unit. Allocates nothing. O(object). */
int sdr_geom_object_spans(const sdr_geom_t *g, size_t oi, sdr_vec3_t o, sdr_vec3_t d, double tmin,
                          double tmax, double *t0, double *t1, int max);

/* 1 if point p is inside the solid of root object oi (any root), else 0; points on the boundary
 * may go either way. O(object). */
int sdr_geom_object_inside(const sdr_geom_t *g, size_t oi, sdr_vec3_t p);

/* The world-space bounding box of object oi (infinite components for planes). O(1). */
void sdr_geom_object_bounds(const sdr_geom_t *g, size_t oi, sdr_vec3_t *lo, sdr_vec3_t *hi);

/* 1 if p is inside the solid of some visible root object, else 0 (for tests and scene checks).
 * Points on a boundary may go either way. */
int sdr_geom_inside(const sdr_geom_t *g, sdr_vec3_t p);

#ifdef __cplusplus
}
#endif

#endif
