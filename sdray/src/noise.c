/* noise.c: improved Perlin noise and fBm (see noise.h). */
#include "noise.h"

#include <math.h>

/* Perlin's fixed permutation of 0..255, written twice so that perm[i + 1] and perm[perm[i] + j]
 * never need a modulo (every index stays below 512). */
#define SDR_PERM_256                                                                               \
  151, 160, 137, 91, 90, 15, 131, 13, 201, 95, 96, 53, 194, 233, 7, 225, 140, 36, 103, 30, 69,     \
      142, 8, 99, 37, 240, 21, 10, 23, 190, 6, 148, 247, 120, 234, 75, 0, 26, 197, 62, 94, 252,    \
      219, 203, 117, 35, 11, 32, 57, 177, 33, 88, 237, 149, 56, 87, 174, 20, 125, 136, 171, 168,   \
      68, 175, 74, 165, 71, 134, 139, 48, 27, 166, 77, 146, 158, 231, 83, 111, 229, 122, 60, 211,  \
      133, 230, 220, 105, 92, 41, 55, 46, 245, 40, 244, 102, 143, 54, 65, 25, 63, 161, 1, 216, 80, \
      73, 209, 76, 132, 187, 208, 89, 18, 169, 200, 196, 135, 130, 116, 188, 159, 86, 164, 100,    \
      109, 198, 173, 186, 3, 64, 52, 217, 226, 250, 124, 123, 5, 202, 38, 147, 118, 126, 255, 82,  \
      85, 212, 207, 206, 59, 227, 47, 16, 58, 17, 182, 189, 28, 42, 223, 183, 170, 213, 119, 248,  \
      152, 2, 44, 154, 163, 70, 221, 153, 101, 155, 167, 43, 172, 9, 129, 22, 39, 253, 19, 98,     \
      108, 110, 79, 113, 224, 232, 178, 185, 112, 104, 218, 246, 97, 228, 251, 34, 242, 193, 238,  \
      210, 144, 12, 191, 179, 162, 241, 81, 51, 145, 235, 249, 14, 239, 107, 49, 192, 214, 31,     \
      181, 199, 106, 157, 184, 84, 204, 176, 115, 121, 50, 45, 127, 4, 150, 254, 138, 236, 205,    \
      93, 222, 114, 67, 29, 24, 72, 243, 141, 128, 195, 78, 66, 215, 61, 156, 180

static const unsigned char perm[512] = {SDR_PERM_256, SDR_PERM_256};

/* The lattice cell of x, reduced to the noise's period 0..255, and x's fraction in it. A 64-bit
 * cast is the floor (cheaper than floor() in the inner loop) for any |x| < 2^63; an int cast
 * would overflow past 2^31 (a frequency of 1e9 gets there). Past 2^52 every double is an integer
 * and the fraction is 0; the parser keeps scenes below that. */
static int
lattice_cell(double x, double *frac)
{
  long long i = (long long)x;
  i -= x < (double)i;
  *frac = x - (double)i;
  return (int)(i & 255);
}

static double
fade(double t)
{
  return t * t * t * (t * (t * 6.0 - 15.0) + 10.0);
}

static double
lerp(double t, double a, double b)
{
  return a + t * (b - a);
}

/* Perlin's gradient rule: the 12 cube-edge directions, 4 repeated to fill 16 slots; for h = 12
 * and 14 the first component is y and the second x (h = 13, 15: y and z). */
static double
grad(int h, double x, double y, double z)
{
  double a, b;
  h &= 15;
  a = h < 8 ? x : y;
  b = h < 4 ? y : (h == 12 || h == 14) ? x : z;
  return ((h & 1) ? -a : a) + ((h & 2) ? -b : b);
}

double
sdr_noise3(double x, double y, double z)
{
  int X = lattice_cell(x, &x), Y = lattice_cell(y, &y), Z = lattice_cell(z, &z);
  double u, v, w;
  int A, AA, AB, B, BA, BB;
  u = fade(x);
  v = fade(y);
  w = fade(z);
  A = perm[X] + Y;
  AA = perm[A] + Z;
  AB = perm[A + 1] + Z;
  B = perm[X + 1] + Y;
  BA = perm[B] + Z;
  BB = perm[B + 1] + Z;
  return lerp(
      w,
      lerp(v, lerp(u, grad(perm[AA], x, y, z), grad(perm[BA], x - 1, y, z)),
           lerp(u, grad(perm[AB], x, y - 1, z), grad(perm[BB], x - 1, y - 1, z))),
      lerp(v, lerp(u, grad(perm[AA + 1], x, y, z - 1), grad(perm[BA + 1], x - 1, y, z - 1)),
           lerp(u, grad(perm[AB + 1], x, y - 1, z - 1), grad(perm[BB + 1], x - 1, y - 1, z - 1))));
}

double
sdr_fbm(double x, double y, double z, int first, int count, double lacunarity, double gain)
{
  double f = pow(lacunarity, first), amp = pow(gain, first), s = 0.0;
  int i;
  for (i = 0; i < count; i++) {
    s += amp * sdr_noise3(x * f, y * f, z * f);
    f *= lacunarity;
    amp *= gain;
  }
  return s;
}

double
sdr_smoothstep(double a, double b, double x)
{
  double t = (x - a) / (b - a);
  if (t <= 0.0)
    return 0.0;
  if (t >= 1.0)
    return 1.0;
  return t * t * (3.0 - 2.0 * t);
}
