/* shade.h: the smoke integrals along one segment: the RenderMan AppNote #20 smoke shader
 * (faithfully, docs/sdray.md) and a step-size-invariant physical single-scattering
 * integrator. The renderer (render.c) calls these through sdr_renderer_smoke.
 *
 * AppNote: fixed steps from the segment start (optionally jittered, seeded), trapezoid sums
 * of extinction and of light * extinction, the first trapezoid starting from zero, density
 * smoothstep(-1, 1, smokevary * fBm) with the extra octaves only at lit points (switchable),
 * light from every media-interacting light at every step with a shadow test against the
 * solids, no phase function, no self-shadowing, front-to-back compositing, lightscale.
 *
 * Physical: the same density field with all octaves everywhere; extinction sigma_t = density *
 * field * scatter (per channel), scattering sigma_s = albedo * sigma_t; per step (midpoint
 * sample) the exact integral of a homogeneous slab: transmittance exp(-sigma_t h) and
 * in-scattered light albedo * (1 - exp(-sigma_t h)) * sum over lights of phase * light *
 * self-shadow transmittance (marched toward the light with twice the step). Exact for
 * homogeneous smoke at any step size; heterogeneous smoke converges as the step shrinks.
 * Phase: isotropic 1/(4 pi) or Henyey-Greenstein.
 */
#ifndef SDR_SHADE_H
#define SDR_SHADE_H

#include <stddef.h>

#include "geometry.h"
#include "render.h"
#include "scene.h"

#ifdef __cplusplus
extern "C" {
#endif

/* The media of a scene prepared for marching (opaque, read-only after creation, thread-safe). */
typedef struct sdr_shader sdr_shader_t;

/* Prepare s->media. g (borrowed, may be NULL: no shadows) gives the shadow tests; s and g must
 * outlive the shader. Returns 0, or -1 with a message in err (stepsize <= 0, octaves < 1 with
 * noise, lacunarity <= 0, |hg_g| >= 1, out of memory). Works when the scene has no media (every
 * segment then gives zero smoke). Cost: O(lights). */
int sdr_shader_new(const sdr_scene_t *s, const sdr_geom_t *g, sdr_shader_t **out, char *err,
                   size_t errlen);

/* Free; NULL is a no-op. */
void sdr_shader_destroy(sdr_shader_t *sh);

/* The smoke over segment a -> b (viewer at a) with the media's integrator; returns the number of
 * density samples along the segment (self-shadow samples not counted). Allocates nothing.
 * Deterministic; with jitter the start offset is a hash of the seed and the endpoints. */
long sdr_shader_segment(const sdr_shader_t *sh, sdr_vec3_t a, sdr_vec3_t b, sdr_smoke_t *out);

/* The density multiplier of the field at world point p, in [0, 1] (smoothstep of smokevary *
 * fBm; 1 without noise); lit selects all octaves, else the first only. For tests and tools. */
double sdr_shader_field(const sdr_shader_t *sh, sdr_vec3_t p, int lit);

/* Light reaching point p from all media-interacting lights, shadow tests included (the AppNote's
 * li). For tests and tools. */
sdr_rgb_t sdr_shader_light(const sdr_shader_t *sh, sdr_vec3_t p);

#ifdef __cplusplus
}
#endif

#endif
