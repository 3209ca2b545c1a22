/* pattern.c: POV-Ray 3.7's density patterns, maps, turbulence and noise, and df3 files (see
 * pattern.h). */
#include "pattern.h"

#include <errno.h>
#include <limits.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "noise.h"

/* ---- POV-Ray's noise_generator 3 ------------------------------------------------------------ */

/* POV-Ray's generator: x := x * 1812433253 + 12345 on 32-bit integers, 15 bits from bit 16 on. */
static unsigned
lcg_next(uint32_t *x)
{
  *x = *x * 1812433253u + 12345u;
  return (unsigned)((*x >> 16) & 0x7FFFu);
}

void
sdr_povnoise_init(sdr_povnoise_t *n)
{
  const int N = SDR_POVNOISE_N;
  uint32_t x = 1;
  int i, j, k;
  memset(n, 0, sizeof *n);
  /* gradients: uniform on the unit sphere by rejection from the cube [-1, 1)^3 */
  for (i = 0; i < N; i++) {
    double v[3], s;
    do {
      for (j = 0; j < 3; j++)
        v[j] = (double)((int)(lcg_next(&x) % (unsigned)(2 * N)) - N) / (double)N;
      s = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
    } while (s > 1.0 || s < 1.0e-5);
    s = 1.0 / sqrt(s);
    for (j = 0; j < 3; j++)
      n->grad[i][j] = v[j] * s;
  }
  /* the permutation: POV-Ray swaps every second entry from N down (entry N starts at 0, and
   * is overwritten by the duplication below: one value of 0..N-1 is lost, another doubled,
   * which these values must reproduce) */
  for (i = 0; i < N; i++)
    n->perm[i] = i;
  for (i = N; i > 0; i -= 2) {
    k = n->perm[i];
    j = (int)(lcg_next(&x) % (unsigned)N);
    n->perm[i] = n->perm[j];
    n->perm[j] = k;
  }
  for (i = 0; i < N + 2; i++) {
    n->perm[N + i] = n->perm[i];
    for (j = 0; j < 3; j++)
      n->grad[N + i][j] = n->grad[i][j];
  }
}

/* the lattice cell and offsets of one coordinate (a large shift keeps floor() of negative
 * coordinates in one integer range, as POV-Ray does) */
static void
setup(double p, int *b0, int *b1, double *r0, double *r1)
{
  double t = p + 10000000.023157213;
  int it = (int)floor(t);
  *b0 = it & (SDR_POVNOISE_N - 1);
  *b1 = (*b0 + 1) & (SDR_POVNOISE_N - 1);
  *r0 = t - it;
  *r1 = *r0 - 1.0;
}

static double
scurve(double t)
{
  return t * t * (3.0 - 2.0 * t);
}
static double
lerp(double t, double a, double b)
{
  return a + t * (b - a);
}

double
sdr_povnoise_solid(const sdr_povnoise_t *n, const double p[3])
{
  int bx0, bx1, by0, by1, bz0, bz1, b00, b10, b01, b11, i, j;
  double rx0, rx1, ry0, ry1, rz0, rz1, sx, sy, sz, a, b, c, d, u, v;
  const double *q;
  setup(p[0], &bx0, &bx1, &rx0, &rx1);
  setup(p[1], &by0, &by1, &ry0, &ry1);
  setup(p[2], &bz0, &bz1, &rz0, &rz1);
  i = n->perm[bx0];
  j = n->perm[bx1];
  b00 = n->perm[i + by0];
  b10 = n->perm[j + by0];
  b01 = n->perm[i + by1];
  b11 = n->perm[j + by1];
  sx = scurve(rx0);
  sy = scurve(ry0);
  sz = scurve(rz0);
#define AT(idx, x, y, z) (q = n->grad[idx], (x)*q[0] + (y)*q[1] + (z)*q[2])
  u = AT(b00 + bz0, rx0, ry0, rz0);
  v = AT(b10 + bz0, rx1, ry0, rz0);
  a = lerp(sx, u, v);
  u = AT(b01 + bz0, rx0, ry1, rz0);
  v = AT(b11 + bz0, rx1, ry1, rz0);
  b = lerp(sx, u, v);
  c = lerp(sy, a, b);
  u = AT(b00 + bz1, rx0, ry0, rz1);
  v = AT(b10 + bz1, rx1, ry0, rz1);
  a = lerp(sx, u, v);
  u = AT(b01 + bz1, rx0, ry1, rz1);
  v = AT(b11 + bz1, rx1, ry1, rz1);
  b = lerp(sx, u, v);
  d = lerp(sy, a, b);
#undef AT
  return lerp(sz, c, d);
}

double
sdr_povnoise(const sdr_povnoise_t *n, const double p[3])
{
  double s = 0.5 * (1.59 * sdr_povnoise_solid(n, p) + 0.985);
  return s < 0.0 ? 0.0 : s > 1.0 ? 1.0 : s;
}

void
sdr_povnoise_vec(const sdr_povnoise_t *n, const double p[3], double out[3])
{
  /* three decorrelated solid noises (offset lattices), scaled to about [-1, 1] */
  static const double off[3][3] = {{0.0, 0.0, 0.0}, {31.416, -17.32, 11.7}, {-7.77, 43.21, -23.9}};
  int k;
  for (k = 0; k < 3; k++) {
    double q[3] = {p[0] + off[k][0], p[1] + off[k][1], p[2] + off[k][2]};
    out[k] = 1.59 * sdr_povnoise_solid(n, q);
  }
}

/* ---- patterns ------------------------------------------------------------------------------- */

/* POV-Ray's CLIP_DENSITY: a distance r becomes 1 - r on [0, 1], 0 beyond 1 (1 below 0). */
static double
clip_density(double r)
{
  return r < 0.0 ? 1.0 : r > 1.0 ? 0.0 : 1.0 - r;
}

static int
noise_gen(const sdr_density_t *d, const sdr_scene_t *s)
{
  return d->noise_generator ? d->noise_generator : (s->noise_generator ? s->noise_generator : 2);
}

static double
granite(const sdr_povnoise_t *nz, const double p[3], int gen)
{
  double v = 0.0, freq = 1.0;
  int i;
  for (i = 0; i < 6; i++, freq *= 2.0) {
    double q[3] = {4.0 * p[0] * freq, 4.0 * p[1] * freq, 4.0 * p[2] * freq}, t;
    if (gen == 1) {
      t = fabs(0.5 - sdr_povnoise(nz, q));
    } else {
      t = fabs(1.0 - 2.0 * sdr_povnoise(nz, q));
      if (t > 0.5)
        t = 0.5;
    }
    v += t / freq;
  }
  return v;
}

static double
wrinkles(const sdr_povnoise_t *nz, const double p[3], int gen)
{
  double lambda = 2.0, omega = 0.5, v;
  int i;
  if (gen > 1) {
    double t = sdr_povnoise(nz, p) * 2.0 - 0.5;
    v = t < 0.0 ? 0.0 : t > 1.0 ? 1.0 : t;
  } else {
    v = sdr_povnoise(nz, p);
  }
  for (i = 1; i < 10; i++) {
    double q[3] = {p[0] * lambda, p[1] * lambda, p[2] * lambda};
    if (gen > 1) {
      double t = sdr_povnoise(nz, q) * 2.0 - 0.5;
      v += omega * (t < 0.0 ? 0.0 : t > 1.0 ? 1.0 : t);
    } else {
      v += omega * sdr_povnoise(nz, q);
    }
    lambda *= 2.0;
    omega *= 0.5;
  }
  return v / 2.0;
}

/* POV-Ray's tricubic kernel through fb (t = 0) and fc (t = 1), in single precision as there. */
static float
intp3(float t, float fa, float fb, float fc, float fd)
{
  float b = (fc - fa) * 0.5f, d = (fd - fb) * 0.5f;
  float e = 2.0f * (fb - fc) + b + d, f = -3.0f * (fb - fc) - 2.0f * b - d;
  return ((e * t + f) * t + b) * t + fb;
}

/* A df3 grid in the unit cube, POV-Ray's density_file pattern: voxel (i, j, k) sits at
 * (i, j, k) / size; trilinear interpolation wraps from the last voxel to the first. */
static double
df3_value(const sdr_grid_t *g, int interp, const double p[3])
{
  const size_t sx = (size_t)g->nx, sy = (size_t)g->ny, sz = (size_t)g->nz;
  double ex = p[0], ey = p[1], ez = p[2];
#define V(x, y, z) ((double)g->raw[((z)*sy + (y)) * sx + (x)] / g->raw_max)
  if (!(ex >= 0.0 && ex < 1.0 && ey >= 0.0 && ey < 1.0 && ez >= 0.0 && ez < 1.0) || !sx || !sy ||
      !sz)
    return 0.0;
  switch (interp % 10) {
  case 0: {
    size_t x = (size_t)(ex * (double)sx), y = (size_t)(ey * (double)sy),
           z = (size_t)(ez * (double)sz);
    if (x >= sx || y >= sy || z >= sz)
      return 0.0;
    return V(x, y, z);
  }
  case 1: {
    double xx = ex * (double)sx, yy = ey * (double)sy, zz = ez * (double)sz, xi, yi;
    size_t x1 = (size_t)xx, y1 = (size_t)yy, z1 = (size_t)zz;
    size_t x2 = (x1 + 1) % sx, y2 = (y1 + 1) % sy, z2 = (z1 + 1) % sz;
    xx -= floor(xx);
    yy -= floor(yy);
    zz -= floor(zz);
    xi = 1.0 - xx;
    yi = 1.0 - yy;
    return ((V(x1, y1, z1) * xi + V(x2, y1, z1) * xx) * yi +
            (V(x1, y2, z1) * xi + V(x2, y2, z1) * xx) * yy) *
               (1.0 - zz) +
           ((V(x1, y1, z2) * xi + V(x2, y1, z2) * xx) * yi +
            (V(x1, y2, z2) * xi + V(x2, y2, z2) * xx) * yy) *
               zz;
  }
  default: { /* tricubic; unsigned index arithmetic wraps below 0 as POV-Ray's does */
    double xx = ex * (double)sx, yy = ey * (double)sy, zz = ez * (double)sz;
    size_t x1 = (size_t)xx, y1 = (size_t)yy, z1 = (size_t)zz, k[4], i, j;
    float t2[4][4];
    xx -= floor(xx);
    yy -= floor(yy);
    zz -= floor(zz);
    for (i = 0; i < 4; i++)
      k[i] = (z1 + i - 1) % sz;
    for (i = 0; i < 4; i++) {
      size_t ii = (i + x1 - 1) % sx;
      for (j = 0; j < 4; j++) {
        size_t jj = (j + y1 - 1) % sy;
        t2[i][j] = intp3((float)zz, (float)V(ii, jj, k[0]), (float)V(ii, jj, k[1]),
                         (float)V(ii, jj, k[2]), (float)V(ii, jj, k[3]));
      }
    }
    for (i = 0; i < 4; i++)
      t2[0][i] = intp3((float)yy, t2[i][0], t2[i][1], t2[i][2], t2[i][3]);
    {
      double v = intp3((float)xx, t2[0][0], t2[0][1], t2[0][2], t2[0][3]);
      return v < 0.0 ? 0.0 : v; /* the cubic overshoots below 0: POV-Ray clips it */
    }
  }
  }
#undef V
}

/* An OpenVDB grid: trilinear in index space, zero (the background) outside the active box.
 * unit: the active box fills the unit cube (voxel centres at (i + 1/2) / n); else p is in the
 * grid's world space. */
static double
vdb_value(const sdr_grid_t *g, const float *data, int unit, const double p[3])
{
  double x[3];
  int n[3] = {g->nx, g->ny, g->nz}, b[3], k;
  double f[3], v = 0.0;
  if (unit) {
    for (k = 0; k < 3; k++)
      x[k] = p[k] * n[k] - 0.5;
  } else {
    sdr_vec3_t w = {p[0], p[1], p[2]}, q = sdr_xform_inv_point(&g->index_to_world, w);
    x[0] = q.x - g->i0, x[1] = q.y - g->j0, x[2] = q.z - g->k0;
  }
  for (k = 0; k < 3; k++) {
    double fl;
    if (!(x[k] > -1.0 && x[k] < n[k]))
      return 0.0;
    fl = floor(x[k]);
    b[k] = (int)fl;
    f[k] = x[k] - fl;
  }
  {
    int dx, dy, dz;
    for (dz = 0; dz < 2; dz++)
      for (dy = 0; dy < 2; dy++)
        for (dx = 0; dx < 2; dx++) {
          int ix = b[0] + dx, iy = b[1] + dy, iz = b[2] + dz;
          double w;
          if (ix < 0 || iy < 0 || iz < 0 || ix >= n[0] || iy >= n[1] || iz >= n[2])
            continue;
          w = (dx ? f[0] : 1.0 - f[0]) * (dy ? f[1] : 1.0 - f[1]) * (dz ? f[2] : 1.0 - f[2]);
          v += w * data[((size_t)iz * n[1] + iy) * n[0] + ix];
        }
  }
  return v;
}

/* the pattern-space point of world point p: inverse transform, then the turbulence */
static void
pattern_point(const sdr_density_t *d, const sdr_povnoise_t *nz, const double p[3], double q[3])
{
  sdr_vec3_t w = {p[0], p[1], p[2]}, t = sdr_xform_inv_point(&d->xform, w);
  q[0] = t.x, q[1] = t.y, q[2] = t.z;
  if (d->has_turb) {
    double r[3], v[3], l = d->lambda, o = d->omega, s[3];
    int i;
    sdr_povnoise_vec(nz, q, r);
    for (i = 2; i <= d->turb_octaves; i++) {
      s[0] = q[0] * l, s[1] = q[1] * l, s[2] = q[2] * l;
      sdr_povnoise_vec(nz, s, v);
      r[0] += o * v[0], r[1] += o * v[1], r[2] += o * v[2];
      l *= d->lambda;
      o *= d->omega;
    }
    q[0] += r[0] * d->turb.x;
    q[1] += r[1] * d->turb.y;
    q[2] += r[2] * d->turb.z;
  }
}

static double
raw_value(const sdr_density_t *d, const sdr_scene_t *s, const sdr_povnoise_t *nz, const double q[3],
          int emission, int *post)
{
  double r;
  *post = 1;
  switch (d->kind) {
  case SDR_PAT_SPHERICAL: return clip_density(sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2]));
  case SDR_PAT_BOXED:
    r = fabs(q[0]);
    if (fabs(q[1]) > r)
      r = fabs(q[1]);
    if (fabs(q[2]) > r)
      r = fabs(q[2]);
    return clip_density(r);
  case SDR_PAT_CYLINDRICAL: return clip_density(sqrt(q[0] * q[0] + q[2] * q[2]));
  case SDR_PAT_PLANAR: return clip_density(fabs(q[1]));
  case SDR_PAT_ONION: return fmod(sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2]), 1.0);
  case SDR_PAT_GRADIENT:
    r = q[0] * d->gradient.x + q[1] * d->gradient.y + q[2] * d->gradient.z;
    return r > 1.0 ? fmod(r, 1.0) : r;
  case SDR_PAT_BOZO:
  case SDR_PAT_SPOTTED: return sdr_povnoise(nz, q);
  case SDR_PAT_GRANITE: return granite(nz, q, noise_gen(d, s));
  case SDR_PAT_WRINKLES: return wrinkles(nz, q, noise_gen(d, s));
  case SDR_PAT_DENTS: r = sdr_povnoise(nz, q); return r * r * r;
  case SDR_PAT_SMOKE: {
    double f = d->freq, v = 0.0;
    *post = 0;
    if (d->noise_generator == 3) { /* signed POV-Ray noise: 2 f_noise_generator(p, 3) - 1 */
      double amp = 1.0, l = f, x[3];
      int i;
      for (i = 0; i < d->octaves; i++) {
        x[0] = l * q[0], x[1] = l * q[1], x[2] = l * q[2];
        v += amp * (2.0 * sdr_povnoise(nz, x) - 1.0);
        amp *= d->gain;
        l *= d->lacunarity;
      }
    } else {
      v = sdr_fbm(f * q[0], f * q[1], f * q[2], 0, d->octaves, d->lacunarity, d->gain);
    }
    return sdr_smoothstep(-1.0, 1.0, d->smokevary * v);
  }
  case SDR_PAT_DENSITY_FILE: {
    const sdr_grid_t *g = &s->grids[d->grid];
    if (!g->vdb)
      return df3_value(g, d->interpolate, q);
    *post = 0; /* simulation data is not confined to [0, 1]: no modulo */
    return vdb_value(g, emission && g->emission ? g->emission : g->data, d->unit, q);
  }
  default: return 1.0;
  }
}

/* POV-Ray's frequency, phase and wave shaping of a pattern value */
static double
post_value(const sdr_density_t *d, double v)
{
  if (d->frequency != 0.0)
    v = fmod(v * d->frequency + d->phase, 1.00001);
  if (v < 0.0)
    v -= floor(v);
  switch (d->wave) {
  case SDR_WAVE_SINE: return 0.5 * (1.0 + sin(v * 2.0 * 3.14159265358979323846));
  case SDR_WAVE_TRIANGLE: {
    double o = v - floor(v);
    return o >= 0.5 ? 2.0 * (1.0 - o) : 2.0 * o;
  }
  case SDR_WAVE_SCALLOP: return fabs(sin(v * 0.5 * 2.0 * 3.14159265358979323846));
  case SDR_WAVE_CUBIC: return v * v * (3.0 - 2.0 * v);
  case SDR_WAVE_POLY: return pow(v, d->exponent);
  default: return v;
  }
}

static double
value_at(const sdr_density_t *d, const sdr_scene_t *s, const sdr_povnoise_t *nz, const double p[3],
         int emission)
{
  double q[3], v;
  int post;
  pattern_point(d, nz, p, q);
  v = raw_value(d, s, nz, q, emission, &post);
  return post ? post_value(d, v) : v;
}

double
sdr_pattern_value(const sdr_density_t *d, const sdr_scene_t *s, const sdr_povnoise_t *nz,
                  const double p[3])
{
  return value_at(d, s, nz, p, 0);
}

/* POV-Ray's colour map lookup: the entries around v, blended linearly (equal values: a step). */
static sdr_rgb_t
map_lookup(const sdr_map_entry_t *m, int n, double v)
{
  static const sdr_map_entry_t bozo_map[6] = {{0.4, {1, 1, 1}}, {0.4, {0, 1, 0}}, {0.6, {0, 1, 0}},
                                              {0.6, {0, 0, 1}}, {0.8, {0, 0, 1}}, {0.8, {1, 0, 0}}};
  const sdr_map_entry_t *prev, *cur;
  sdr_rgb_t c;
  double f;
  int i;
  if (n < 0) {
    m = bozo_map;
    n = 6;
  }
  if (n == 0) {
    c.r = c.g = c.b = v;
    return c;
  }
  if (v >= m[n - 1].value) {
    prev = cur = &m[n - 1];
  } else {
    prev = cur = &m[0];
    for (i = 0; v > cur->value && i + 1 < n; i++)
      prev = cur++;
  }
  if (v == cur->value)
    prev = cur;
  if (prev == cur)
    return cur->color;
  f = (v - prev->value) / (cur->value - prev->value);
  c.r = prev->color.r + f * (cur->color.r - prev->color.r);
  c.g = prev->color.g + f * (cur->color.g - prev->color.g);
  c.b = prev->color.b + f * (cur->color.b - prev->color.b);
  return c;
}

void
sdr_density_color(const sdr_density_t *d, const sdr_scene_t *s, const sdr_povnoise_t *nz,
                  const double p[3], sdr_rgb_t *out, sdr_rgb_t *emission)
{
  int n;
  double v;
  if (d->kind == SDR_PAT_PLAIN) {
    *out = d->color;
    if (emission)
      *emission = d->color;
    return;
  }
  /* the default map: bozo's colour bands, grey for every other pattern (POV-Ray) */
  n = d->n_map ? d->n_map : (d->kind == SDR_PAT_BOZO ? -1 : 0);
  v = value_at(d, s, nz, p, 0);
  *out = map_lookup(d->map, n, v);
  if (emission) {
    if (d->kind == SDR_PAT_DENSITY_FILE && s->grids[d->grid].emission)
      *emission = map_lookup(d->map, n, value_at(d, s, nz, p, 1));
    else
      *emission = *out;
  }
}

int
sdr_density_support(const sdr_density_t *d, const sdr_scene_t *s, sdr_vec3_t *lo, sdr_vec3_t *hi)
{
  const sdr_grid_t *g;
  int c;
  if (d->kind != SDR_PAT_DENSITY_FILE || d->has_turb)
    return 0;
  g = &s->grids[d->grid];
  if (!g->vdb)
    return 0;
  /* a map that gives a colour to 0 would make the outside non-zero */
  if (d->n_map > 0 && (d->map[0].color.r != 0.0 || d->map[0].color.g != 0.0 ||
                       d->map[0].color.b != 0.0 || d->map[0].value > 0.0))
    return 0;
  lo->x = lo->y = lo->z = HUGE_VAL;
  hi->x = hi->y = hi->z = -HUGE_VAL;
  for (c = 0; c < 8; c++) {
    /* the index box one voxel wider: trilinear weights reach zero there */
    sdr_vec3_t q, w;
    if (d->unit) {
      q.x = (c & 1) ? 1.0 + 1.0 / g->nx : -1.0 / g->nx;
      q.y = (c & 2) ? 1.0 + 1.0 / g->ny : -1.0 / g->ny;
      q.z = (c & 4) ? 1.0 + 1.0 / g->nz : -1.0 / g->nz;
    } else {
      sdr_vec3_t i = {(c & 1) ? g->i0 + g->nx : g->i0 - 1.0, (c & 2) ? g->j0 + g->ny : g->j0 - 1.0,
                      (c & 4) ? g->k0 + g->nz : g->k0 - 1.0};
      q = sdr_xform_point(&g->index_to_world, i);
    }
    w = sdr_xform_point(&d->xform, q);
    if (w.x < lo->x)
      lo->x = w.x;
    if (w.y < lo->y)
      lo->y = w.y;
    if (w.z < lo->z)
      lo->z = w.z;
    if (w.x > hi->x)
      hi->x = w.x;
    if (w.y > hi->y)
      hi->y = w.y;
    if (w.z > hi->z)
      hi->z = w.z;
  }
  return 1;
}

/* ---- df3 files ------------------------------------------------------------------------------ */

#define DF3_MAX_VOXELS (1u << 30)

void
sdr_grid_free(sdr_grid_t *g)
{
  free(g->data);
  free(g->raw);
  free(g->emission);
  free(g->path);
  free(g->names);
  memset(g, 0, sizeof *g);
}

int
sdr_df3_read(const char *path, sdr_grid_t *g, char *err, size_t errlen)
{
  FILE *f = fopen(path, "rb");
  unsigned char h[6];
  long len;
  size_t n, i, bytes;
  unsigned char *buf = NULL;
  memset(g, 0, sizeof *g);
  if (!f) {
    snprintf(err, errlen, "%s: cannot open the density file: %s", path, strerror(errno));
    return -1;
  }
  if (fread(h, 1, 6, f) != 6) {
    snprintf(err, errlen, "%s: not a df3 density file (shorter than its 6-byte header)", path);
    fclose(f);
    return -1;
  }
  g->nx = (h[0] << 8) | h[1];
  g->ny = (h[2] << 8) | h[3];
  g->nz = (h[4] << 8) | h[5];
  n = (size_t)g->nx * g->ny * g->nz;
  if (n == 0 || n > DF3_MAX_VOXELS) {
    snprintf(err, errlen, "%s: df3 size %dx%dx%d is %s", path, g->nx, g->ny, g->nz,
             n == 0 ? "empty" : "too large (max 2^30 voxels)");
    fclose(f);
    memset(g, 0, sizeof *g);
    return -1;
  }
  if (fseek(f, 0, SEEK_END) != 0 || (len = ftell(f)) < 6 || fseek(f, 6, SEEK_SET) != 0) {
    snprintf(err, errlen, "%s: cannot read the density file", path);
    fclose(f);
    memset(g, 0, sizeof *g);
    return -1;
  }
  bytes = (size_t)(len - 6);
  if (bytes != n && bytes != 2 * n && bytes != 4 * n) {
    snprintf(err, errlen,
             "%s: df3 data is %lu bytes, but %dx%dx%d voxels need %lu, %lu or %lu "
             "(truncated or not a df3 file)",
             path, (unsigned long)bytes, g->nx, g->ny, g->nz, (unsigned long)n,
             (unsigned long)(2 * n), (unsigned long)(4 * n));
    fclose(f);
    memset(g, 0, sizeof *g);
    return -1;
  }
  buf = malloc(bytes ? bytes : 1);
  g->raw = malloc(n * sizeof *g->raw);
  if (!buf || !g->raw) {
    snprintf(err, errlen, "%s: out of memory for %lu voxels", path, (unsigned long)n);
    free(buf);
    fclose(f);
    sdr_grid_free(g);
    return -1;
  }
  if (fread(buf, 1, bytes, f) != bytes) {
    snprintf(err, errlen, "%s: cannot read the density file", path);
    free(buf);
    fclose(f);
    sdr_grid_free(g);
    return -1;
  }
  fclose(f);
  g->raw_max = bytes == n ? 255.0 : bytes == 2 * n ? 65535.0 : 4294967295.0;
  for (i = 0; i < n; i++) {
    if (bytes == n)
      g->raw[i] = buf[i];
    else if (bytes == 2 * n)
      g->raw[i] = ((unsigned)buf[2 * i] << 8) | buf[2 * i + 1];
    else
      g->raw[i] = ((uint32_t)buf[4 * i] << 24) | ((uint32_t)buf[4 * i + 1] << 16) |
                  ((uint32_t)buf[4 * i + 2] << 8) | buf[4 * i + 3];
  }
  free(buf);
  return 0;
}
