/* footprint.h: how many eye rays of a pinhole camera a simplex of line space holds.
 *
 * The eye rays of one plane-pair class (raymap.h) all pass through the eye E, so in that class's
 * 4D line coordinates they lie on a 2D sheet: with w = (d_j / d_k, d_l / d_k) the slopes of a
 * direction d of class k, the line through E is the point
 *
 *   x(w) = (E_j + Df w_0, E_l + Df w_1, E_j + Db w_0, E_l + Db w_1),  Df = front - E_k,
 *                                                                    Db = back - E_k,
 *
 * affine in w. A 4-simplex S meets the sheet in a convex polygon {w : the barycentrics of x(w)
 * in S are >= 0}; clipped to the camera's frustum (also half-planes in w, since w -> image
 * point is a projective map) and mapped to the image plane, its area times the ray density of
 * the image (width * height * rays per pixel per unit of the (u, v) image square) is the number
 * of eye rays whose lines lie in S, up to the discreteness of the ray grid. The renderer stops
 * refining a leaf when that number drops below a few dozen rays (the resolution limit of the
 * paper's section 2.3 in line space): past it, a new sample costs about as much as the marches
 * it could save. Only rays that meet the box count: with the eye outside, the slopes are also
 * clipped to the box's silhouette (the convex hull of its corners' slopes), since a ray that
 * misses the box costs nothing to march.
 *
 * Everything here is O(1), allocates nothing and is reentrant.
 */
#ifndef SDR_FOOTPRINT_H
#define SDR_FOOTPRINT_H

#include "raymap.h"
#include "scene.h"

#ifdef __cplusplus
extern "C" {
#endif

/* The camera seen from one class: precomputed by sdr_footprint_init. */
typedef struct sdr_footprint {
  int valid;             /* 0: the camera has no rays of this class (or is degenerate) */
  double x0[4];          /* x(0) */
  double df, db;         /* the sheet's slopes: x(w) = x0 + (df w, db w) */
  double q0[3], q[3][2]; /* the image point of slope w: (u tau, v tau, tau) = q0 + q w */
  double density;        /* eye rays per unit area of the (u, v) image square */
  int n_sil;             /* half-planes h0 + h1 w0 + h2 w1 >= 0 of the slopes whose ray from the
                       * eye meets the box (0: all do, the eye is in or on the box) */
  double sil[8][3];
} sdr_footprint_t;

/* The camera: eye, and the unnormalised direction of image point (u, v) in [-1/2, 1/2]^2 is
 * dir + u right + v up (render.h's eye rays); width * height * rays_per_pixel rays spread
 * evenly over that square. */
typedef struct sdr_camera_rays {
  sdr_vec3_t eye, dir, right, up;
  double rays; /* width * height * rays per pixel */
} sdr_camera_rays_t;

/* Prepare the footprint of camera c in class cls of map m. f->valid is 0 when right, up and
 * dir are not independent. */
void sdr_footprint_init(sdr_footprint_t *f, const sdr_camera_rays_t *c, const sdr_raymap_t *m,
                        int cls);

/* The number of eye rays whose lines lie in the simplex with vertices v (line coordinates of
 * the class), as a real number (0 when none or f is not valid). */
double sdr_footprint_rays(const sdr_footprint_t *f, const double v[5][4]);

#ifdef __cplusplus
}
#endif

#endif
