/* test_noise.c: improved Perlin noise and fBm against test vectors (Perlin's rule), the
 * lattice zeros, continuity, period, and the statistics of 2.4. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "noise.h"
#include "render_fixtures.h"

/* A small deterministic generator for sample points (the test must not depend on rand()). */
static double next_u(unsigned long long *s)
{
  *s = *s * 6364136223846793005ull + 1442695040888963407ull;
  return (double)(*s >> 11) * (1.0 / 9007199254740992.0);
}

/* Perlin's gradient rule written out as the table of the 16 directions it realises; a
 * different rule for h = 12..15 (pbrt's) gives other values at points using those hashes. */
static void check_vectors(void)
{
  CHECK_NEAR(sdr_noise3(0.5, 0.5, 0.5), -0.25, 1e-12, "noise(0.5,0.5,0.5)");
  CHECK_NEAR(sdr_noise3(1.25, 2.5, 3.75), -0.038363, 5e-7, "noise(1.25,2.5,3.75)");
  CHECK_NEAR(sdr_noise3(3.7, 1.2, 9.1), 0.431262, 5e-7, "noise(3.7,1.2,9.1)");
}

static void check_lattice_and_period(void)
{
  int x, y, z;
  unsigned long long s = 7;
  int i;
  for (x = -5; x <= 5; x++)
    for (y = -5; y <= 5; y++)
      for (z = -5; z <= 5; z++)
        CHECK(sdr_noise3(x, y, z) == 0.0, "noise at lattice point (%d,%d,%d) = %g", x, y, z,
              sdr_noise3(x, y, z));
  CHECK(sdr_noise3(300, -17, 1000) == 0.0, "far lattice point");
  for (i = 0; i < 1000; i++) {
    double px = 40 * next_u(&s) - 20, py = 40 * next_u(&s) - 20, pz = 40 * next_u(&s) - 20;
    CHECK_NEAR(sdr_noise3(px + 256, py, pz), sdr_noise3(px, py, pz), 1e-9, "period x");
    CHECK_NEAR(sdr_noise3(px, py - 256, pz + 512), sdr_noise3(px, py, pz), 1e-9, "period y,z");
  }
}

/* Values agree on both sides of every cell face (the fast floor must handle negatives). */
static void check_continuity(void)
{
  unsigned long long s = 11;
  int i;
  for (i = 0; i < 2000; i++) {
    double k = floor(20 * next_u(&s) - 10), a = 20 * next_u(&s) - 10, b = 20 * next_u(&s) - 10;
    double e = 1e-9;
    CHECK_NEAR(sdr_noise3(k - e, a, b), sdr_noise3(k + e, a, b), 1e-7, "continuity in x");
    CHECK_NEAR(sdr_noise3(a, k - e, b), sdr_noise3(a, k + e, b), 1e-7, "continuity in y");
    CHECK_NEAR(sdr_noise3(a, b, k - e), sdr_noise3(a, b, k + e), 1e-7, "continuity in z");
  }
}

static void check_statistics(void)
{
  unsigned long long s = 12345;
  const int n = 400000;
  double sum = 0, sum2 = 0, mn = 1e9, mx = -1e9, ssum = 0, ssum2 = 0;
  int i;
  for (i = 0; i < n; i++) {
    double x = 256 * next_u(&s), y = 256 * next_u(&s), z = 256 * next_u(&s);
    double v = sdr_noise3(x, y, z);
    double f = sdr_smoothstep(-1, 1, sdr_fbm(x, y, z, 0, 3, 2.0, 0.5));
    sum += v;
    sum2 += v * v;
    if (v < mn) mn = v;
    if (v > mx) mx = v;
    ssum += f;
    ssum2 += f * f;
  }
  sum /= n;
  ssum /= n;
  printf("noise: mean %.4f std %.4f min %.4f max %.4f; smoothstep(fBm3): mean %.4f std %.4f\n",
         sum, sqrt(sum2 / n - sum * sum), mn, mx, ssum, sqrt(ssum2 / n - ssum * ssum));
  CHECK(fabs(sum) < 0.005, "noise mean %g", sum);
  CHECK_NEAR(sqrt(sum2 / n - sum * sum), 0.271, 0.01, "noise std");
  CHECK(mn > -1.05 && mx < 1.05 && mn < -0.8 && mx > 0.8, "noise range %g..%g", mn, mx);
  CHECK_NEAR(ssum, 0.500, 0.005, "mean of smoothstep(-1,1,fBm3)");
  CHECK_NEAR(sqrt(ssum2 / n - ssum * ssum), 0.213, 0.01, "std of smoothstep(-1,1,fBm3)");
}

static void check_fbm(void)
{
  unsigned long long s = 99;
  int i;
  for (i = 0; i < 500; i++) {
    double x = 50 * next_u(&s) - 25, y = 50 * next_u(&s) - 25, z = 50 * next_u(&s) - 25;
    double by_hand = sdr_noise3(x, y, z) + 0.5 * sdr_noise3(2 * x, 2 * y, 2 * z) +
                     0.25 * sdr_noise3(4 * x, 4 * y, 4 * z);
    double lac = 1.9, g = 0.6;
    double by_hand2 = sdr_noise3(x, y, z) + g * sdr_noise3(lac * x, lac * y, lac * z);
    CHECK_NEAR(sdr_fbm(x, y, z, 0, 3, 2.0, 0.5), by_hand, 1e-12, "fBm3 = sum of octaves");
    CHECK_NEAR(sdr_fbm(x, y, z, 0, 1, 2.0, 0.5) + sdr_fbm(x, y, z, 1, 2, 2.0, 0.5), by_hand,
               1e-12, "octave ranges add up");
    CHECK_NEAR(sdr_fbm(x, y, z, 0, 2, lac, g), by_hand2, 1e-12, "lacunarity and gain");
  }
  CHECK(sdr_fbm(1.3, 2.2, 3.1, 0, 0, 2, 0.5) == 0.0, "no octaves");
}

static void check_smoothstep(void)
{
  CHECK(sdr_smoothstep(-1, 1, -3) == 0.0, "below");
  CHECK(sdr_smoothstep(-1, 1, 2) == 1.0, "above");
  CHECK_NEAR(sdr_smoothstep(-1, 1, 0), 0.5, 1e-15, "middle");
  CHECK_NEAR(sdr_smoothstep(-1, 1, 0.5), 0.75 * 0.75 * (3 - 1.5), 1e-15, "t = 0.75");
}

int main(void)
{
  check_vectors();
  check_lattice_and_period();
  check_continuity();
  check_fbm();
  check_smoothstep();
  check_statistics();
  printf("test_noise: ok\n");
  return 0;
}
