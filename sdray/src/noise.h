/* noise.h: improved Perlin noise (Perlin, SIGGRAPH 2002) and its fBm, for the smoke density.
 *
 * Exactly Perlin's reference algorithm: his permutation table, the
 * quintic fade, and Perlin's own gradient rule for hash values 12..15 (NOT pbrt's variant), so
 * that values can be pinned by test vectors. Pure functions of their arguments, no state,
 * allocate nothing, thread-safe.
 */
#ifndef SDR_NOISE_H
#define SDR_NOISE_H

#ifdef __cplusplus
extern "C" {
#endif

/* Signed improved noise at (x, y, z): 0 at every integer lattice point, nominal range [-1, 1]
 * (4 M random samples ranged -0.9995 .. +1.0015, standard deviation 0.27), mean 0, period 256 per axis.
 * C2-continuous. Each coordinate must be finite and below 2^63 in magnitude (past 2^52 the
 * noise is 0: no fractional part is left; the scene parser refuses media whose noise coordinates
 * get there). Cost: one lattice cell, 8 gradient dot products, about 20 ns. */
double sdr_noise3(double x, double y, double z);

/* fBm: sum_{i=first}^{first+count-1} gain^i * noise(lacunarity^i * (x, y, z)), i.e. octaves
 * first .. first+count-1 of the series (first = 0, count = n gives the usual n-octave fBm; the
 * AppNote shader adds octaves 1 .. n-1 only at lit points, hence the range). count <= 0 gives 0.
 * Cost: count noise evaluations. */
double sdr_fbm(double x, double y, double z, int first, int count, double lacunarity, double gain);

/* smoothstep(a, b, x): 0 below a, 1 above b, t^2 (3 - 2t) with t = (x - a) / (b - a) between
 * (RenderMan's definition). Requires a < b. */
double sdr_smoothstep(double a, double b, double x);

#ifdef __cplusplus
}
#endif

#endif
