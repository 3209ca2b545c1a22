/* pattern.h: POV-Ray 3.7's density patterns, their maps and turbulence, the noise they use, and
 * the density files (df3) read into grids.
 *
 * The patterns reproduce POV-Ray 3.7.0's formulas (docs/scene-language.md lists them), with
 * POV-Ray's noise_generator 3 rebuilt from its published algorithm: gradients and a permutation
 * drawn with POV-Ray's linear congruential generator, so its values are POV-Ray's own.
 * noise_generator 1 and 2 (POV-Ray's default is 2) use a table of random numbers that is not
 * part of the algorithm; sdray evaluates them with generator 3 (different values, the same kind
 * of noise). Turbulence is POV-Ray's octave sum over a vector noise of its own: the same
 * parameters, not the same displacements. Everything is a pure function of its arguments once
 * the tables are built: thread-safe, allocation-free.
 */
#ifndef SDR_PATTERN_H
#define SDR_PATTERN_H

#include <stddef.h>

#include "scene.h"

#ifdef __cplusplus
extern "C" {
#endif

#define SDR_POVNOISE_N 2048

/* POV-Ray's noise_generator 3 tables (about 130 KiB). */
typedef struct sdr_povnoise {
  int perm[2 * (SDR_POVNOISE_N + 1)];
  double grad[2 * (SDR_POVNOISE_N + 1)][3];
} sdr_povnoise_t;

/* Build the tables exactly as POV-Ray 3.7 does (deterministic). O(N). */
void sdr_povnoise_init(sdr_povnoise_t *n);

/* POV-Ray's Noise(p, 3): 0.5 (1.59 solid noise + 0.985) clamped to [0, 1]. O(1). */
double sdr_povnoise(const sdr_povnoise_t *n, const double p[3]);

/* The raw solid (gradient) noise before the remapping, about [-0.63, 0.63]. O(1). */
double sdr_povnoise_solid(const sdr_povnoise_t *n, const double p[3]);

/* A vector noise for turbulence, each component about [-1, 1]. O(1). */
void sdr_povnoise_vec(const sdr_povnoise_t *n, const double p[3], double out[3]);

/* The value of density d's pattern at world point p (after its transform, turbulence,
 * frequency, phase and wave), POV-Ray's Evaluate_TPat: usually in [0, 1]. s supplies the grids
 * and the global noise generator. O(octaves). */
double sdr_pattern_value(const sdr_density_t *d, const sdr_scene_t *s, const sdr_povnoise_t *nz,
                         const double p[3]);

/* The colour of density d at world point p: the pattern value looked up in its map (or the
 * plain colour). *emission (may be NULL) receives the value to use for emission: the same,
 * except for an OpenVDB density with an emission grid. O(octaves + map entries). */
void sdr_density_color(const sdr_density_t *d, const sdr_scene_t *s, const sdr_povnoise_t *nz,
                       const double p[3], sdr_rgb_t *out, sdr_rgb_t *emission);

/* 1 if density d is zero outside the world-space box [lo, hi] (a grid of an OpenVDB file: its
 * active voxels), so the march may be clipped to it; fills lo, hi. */
int sdr_density_support(const sdr_density_t *d, const sdr_scene_t *s, sdr_vec3_t *lo,
                        sdr_vec3_t *hi);

/* Read a POV-Ray density file (df3: three big-endian 16-bit sizes, then 8-, 16- or 32-bit
 * big-endian voxels, x fastest; the voxel size is the file size divided by the voxel count) into
 * *g, values scaled to [0, 1]. Returns 0, or -1 with "path: reason" in err (missing, truncated,
 * wrong size, empty, too large); *g is then empty. O(voxels). */
int sdr_df3_read(const char *path, sdr_grid_t *g, char *err, size_t errlen);

/* Free what a grid owns and zero it. */
void sdr_grid_free(sdr_grid_t *g);

#ifdef __cplusplus
}
#endif

#endif
