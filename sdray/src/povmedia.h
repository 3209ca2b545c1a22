/* povmedia.h: POV-Ray 3.7's participating media, as POV-Ray 3.7.0 renders them.
 *
 * A ray is cut at every boundary of a media container; each piece is one POV-Ray media
 * computation over the media of all the containers it lies in (their coefficients add, the
 * phase functions are averaged, the sampling settings are those of the media with the most
 * intervals), with POV-Ray's intervals (split where spotlights and cylinder lights begin and
 * end, weighted by `ratio`), its three sampling methods (method 3, the default: samples/2 + 1
 * sub-intervals refined adaptively to aa_level by aa_threshold, attenuation taken at the start
 * of each sub-interval, POV-Ray's own sub-interval spacing) and its compositing (intervals front
 * to back, colour = colour * exp(-optical depth) + emitted and scattered light). Light reaching
 * a media sample or a surface is POV-Ray's: spotlight and cylinder falloff, fade_distance and
 * fade_power, shadows of solids, and the media of every container the shadow ray leaves on its
 * way (not the one a light sits inside, as in POV-Ray), except containers marked no_shadow.
 * Phase functions are POV-Ray's (isotropic = 1, not 1/(4 pi)). When the camera is inside a solid
 * that is not hollow (scene->camera_in_solid), POV-Ray computes no media at all, and neither does
 * this. Where POV-Ray draws random
 * numbers (method 1, jitter) sdray uses its own deterministic sequence, seeded by the ray, so the
 * result is the same in every run and thread but not POV-Ray's noise.
 *
 * Prepared once per scene (sdr_pov_new), then read-only: every query is thread-safe.
 */
#ifndef SDR_POVMEDIA_H
#define SDR_POVMEDIA_H

#include <stddef.h>

#include "geometry.h"
#include "render.h"
#include "scene.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef struct sdr_pov sdr_pov_t;

/* Prepare the scene's containers and POV-Ray media. s and g are borrowed and must outlive the
 * result. Returns 0, or -1 with a message in err (more than 64 containers, out of memory).
 * Works for a scene without containers (everything then gives no media). Cost: O(media). */
int sdr_pov_new(const sdr_scene_t *s, const sdr_geom_t *g, sdr_pov_t **out, char *err,
                size_t errlen);

/* Free; NULL is a no-op. */
void sdr_pov_destroy(sdr_pov_t *pv);

/* The media along o + t*d, t0 <= t <= t1 (d unit; the viewer at t0): colour and opacity per
 * channel, every container piece composited front to back. Returns the number of media samples
 * taken (shadow-ray samples not counted). Deterministic. Allocates nothing. */
long sdr_pov_ray(const sdr_pov_t *pv, sdr_vec3_t o, sdr_vec3_t d, double t0, double t1,
                 sdr_smoke_t *out);

/* The light of light li reaching surface point p, seen along the eye ray o + t*d that hits p at
 * t = t_hit: attenuation (spotlight, cylinder, fade), shadows and the container media on the way,
 * POV-Ray's TestShadow. Returns 0 when no light arrives, else 1 with *col and the unit direction
 * toward the light in *dir. */
int sdr_pov_surface_light(const sdr_pov_t *pv, size_t li, sdr_vec3_t p, sdr_vec3_t o, sdr_vec3_t d,
                          double t_hit, sdr_rgb_t *col, sdr_vec3_t *dir);

/* POV-Ray's Attenuate_Light: the spotlight / cylinder falloff and the fade of light L at a
 * point that sees the light in unit direction w (toward it) at shadow-ray distance dist, from
 * point p. 1 for a plain point or parallel light without fade. O(1). */
double sdr_light_attenuation(const sdr_light_t *L, sdr_vec3_t p, sdr_vec3_t w, double dist);

/* Direction (unit, toward the light) and POV-Ray's shadow-ray length from p to light L: the
 * distance for point lights and spotlights, the distance to the plane through the light
 * perpendicular to its direction for parallel and cylinder lights. O(1). */
sdr_vec3_t sdr_light_ray(const sdr_light_t *L, sdr_vec3_t p, double *dist);

#ifdef __cplusplus
}
#endif

#endif
