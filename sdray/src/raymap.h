/* raymap.h: rays as points in 4D, the two-plane parameterisation of the paper's §2.1, and back.
 *
 * A directed line is put in one of 6 classes by its dominant direction (the axis k of the
 * largest |d_k| and its sign): class = 2 * k + (d_k < 0), i.e. +X, -X, +Y, -Y, +Z, -Z. It is
 * then the 4D point (s, t, u, v): (s, t) its intercept with the FRONT plane of the media box
 * orthogonal to k (the face the line enters by: lo_k for +, hi_k for -), (u, v) with the BACK
 * plane (the other face), in the axes (k+1) mod 3 and (k+2) mod 3.
 *
 * The domain of each class must hold every line through the box of that class, also the ones
 * that enter or leave through a side face: those intercept the planes outside the box's faces.
 * With |d_j| <= |d_k| a line through box point p meets the plane k = c at
 * p_j + (c - p_k) d_j / d_k, at most |c - p_k| <= extent_k away from p_j. So the domain of the
 * class is [lo_j - extent_k, hi_j + extent_k] in each of the two other axes j, on both planes.
 * Every point of that 4D box is a line (front point to back point); the inverse map gives the
 * part of that line inside the media box, possibly empty (then the function is zero smoke).
 *
 * Everything here is O(1), allocates nothing and is reentrant.
 */
#ifndef SDR_RAYMAP_H
#define SDR_RAYMAP_H

#include "scene.h"

#ifdef __cplusplus
extern "C" {
#endif

#define SDR_RAYMAP_CLASSES 6

/* The media box and the 4D domains of its 6 classes. */
typedef struct sdr_raymap {
  double lo[3], hi[3];                  /* the media box */
  double front[SDR_RAYMAP_CLASSES];     /* per class: the front and back planes' coordinate */
  double back[SDR_RAYMAP_CLASSES];      /* along its axis (the box faces, see init) */
  double dom_lo[SDR_RAYMAP_CLASSES][4]; /* per class: s, t, u, v lower bounds */
  double dom_hi[SDR_RAYMAP_CLASSES][4];
} sdr_raymap_t;

/* Set up the map of box [box_min, box_max]. Returns 0, or -1 if the box is empty or not finite
 * in some axis (then *m is unusable). */
int sdr_raymap_init(sdr_raymap_t *m, sdr_vec3_t box_min, sdr_vec3_t box_max);

/* Move the front plane of class cls to the plane through eye orthogonal to its axis, and make
 * its (s, t) domain a square of side 2 slab around the eye there (the eye off its centre, away
 * from every face of the mesh): for the lines of one
 * viewpoint, which all cross that plane at the eye. Lines elsewhere in the domain are still
 * lines near the eye's; their segment in the box is whatever part of the box they cross. The
 * (u, v) domain on the back plane stays. Returns 0, or -1 if the eye's plane is the back plane
 * or slab is not > 0 and finite. */
int sdr_raymap_eye_plane(sdr_raymap_t *m, int cls, const double eye[3], double slab);

/* The class (0..5) of direction d (not all zero; ties go to the lower axis). */
int sdr_raymap_class(sdr_vec3_t d);

/* The 4D point of the line o + t * d (d not zero) in class *cls (set from d). Returns 0, or -1 if
 * d is zero or not finite. The point may lie outside the class domain only if the line misses
 * the box. */
int sdr_raymap_point(const sdr_raymap_t *m, sdr_vec3_t o, sdr_vec3_t d, int *cls, double x[4]);

/* The inverse: the directed line of 4D point x of class cls (from its front-plane point to its
 * back-plane point) clipped to the box. Returns 1 and sets *a (entry, on the front side) and
 * *b (exit), or 0 when the line misses the box (or only touches it). */
int sdr_raymap_segment(const sdr_raymap_t *m, int cls, const double x[4], sdr_vec3_t *a,
                       sdr_vec3_t *b);

/* The two points of x on the front and back planes (no clipping). */
void sdr_raymap_line(const sdr_raymap_t *m, int cls, const double x[4], sdr_vec3_t *front,
                     sdr_vec3_t *back);

/* Clip the line o + t * d to the box [lo, hi] (slabs): narrows [*t0, *t1] to the part inside
 * and returns 1 if it is not empty (*t0 < *t1), else 0. A zero component of d keeps the
 * interval if o is between that axis's faces. Shared by the renderer's media segment. */
int sdr_box_clip(const double lo[3], const double hi[3], const double o[3], const double d[3],
                 double *t0, double *t1);

/* The name of a class: "+X", "-X", "+Y", "-Y", "+Z", "-Z" ("?" if out of range). */
const char *sdr_raymap_class_name(int cls);

#ifdef __cplusplus
}
#endif

#endif
