/* shade.c: the AppNote #20 smoke shader and the physical single-scattering integrator (see
 * shade.h; the algorithm, step by step: docs/sdray.md, "The AppNote #20 smoke shader"). */
#include "shade.h"

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "noise.h"
#include "povmedia.h"

#define PI 3.14159265358979323846

struct sdr_shader {
  const sdr_scene_t *s;
  const sdr_geom_t *g;
  const sdr_media_t *m;
  size_t *lights; /* indices of the media-interacting lights */
  size_t n_lights;
  double nm[3][3]; /* world point -> noise lookup point: nm p + nc (noise transform, freq) */
  double nc[3];
  double sc[3]; /* scatter per channel */
  int grey;     /* all three scatter channels equal: one exp per step */
  double box_lo[3], box_hi[3];
};

int
sdr_shader_new(const sdr_scene_t *s, const sdr_geom_t *g, sdr_shader_t **out, char *err,
               size_t errlen)
{
  const sdr_media_t *m = &s->media;
  sdr_shader_t *sh;
  size_t i;
  int j, k;
  *out = NULL;
  if (m->present) {
    if (!(m->stepsize > 0.0)) {
      snprintf(err, errlen, "media stepsize must be > 0 (line %d)", m->line);
      return -1;
    }
    if (m->use_noise && (m->octaves < 1 || m->octaves > 30)) {
      snprintf(err, errlen, "media octaves must be in 1..30 (line %d)", m->line);
      return -1;
    }
    if (m->use_noise && !(m->lacunarity > 0.0)) {
      snprintf(err, errlen, "media lacunarity must be > 0 (line %d)", m->line);
      return -1;
    }
    if (m->phase == SDR_PHASE_HG && !(fabs(m->hg_g) < 1.0)) {
      snprintf(err, errlen, "Henyey-Greenstein eccentricity must be in (-1, 1) (line %d)", m->line);
      return -1;
    }
  }
  sh = calloc(1, sizeof *sh);
  if (!sh || !(sh->lights = calloc(s->n_lights + 1, sizeof *sh->lights))) {
    free(sh);
    snprintf(err, errlen, "out of memory");
    return -1;
  }
  sh->s = s;
  sh->g = g;
  sh->m = m;
  for (i = 0; i < s->n_lights; i++)
    if (s->lights[i].media_interaction)
      sh->lights[sh->n_lights++] = i;
  /* noise_xform maps world to noise space (the parser stores the inverse of the density
   * block's transforms, POV-Ray pattern semantics); freq then scales the lookup point (the
   * AppNote's p * freq). One affine map, applied once per ray (see march_appnote). */
  for (j = 0; j < 3; j++) {
    for (k = 0; k < 3; k++)
      sh->nm[j][k] = m->freq * (m->has_noise_xform ? m->noise_xform.m[j][k] : (j == k));
    sh->nc[j] = m->freq * (m->has_noise_xform ? m->noise_xform.c[j] : 0.0);
  }
  sh->sc[0] = m->scatter.r;
  sh->sc[1] = m->scatter.g;
  sh->sc[2] = m->scatter.b;
  sh->grey = sh->sc[0] == sh->sc[1] && sh->sc[1] == sh->sc[2];
  sh->box_lo[0] = m->box_min.x, sh->box_lo[1] = m->box_min.y, sh->box_lo[2] = m->box_min.z;
  sh->box_hi[0] = m->box_max.x, sh->box_hi[1] = m->box_max.y, sh->box_hi[2] = m->box_max.z;
  *out = sh;
  return 0;
}

void
sdr_shader_destroy(sdr_shader_t *sh)
{
  if (!sh)
    return;
  free(sh->lights);
  free(sh);
}

static void
noise_point(const sdr_shader_t *sh, const double p[3], double q[3])
{
  int j;
  for (j = 0; j < 3; j++)
    q[j] = sh->nm[j][0] * p[0] + sh->nm[j][1] * p[1] + sh->nm[j][2] * p[2] + sh->nc[j];
}

/* smoothstep(-1, 1, smokevary * fBm) at lookup point q; extra octaves only when `all`. */
static double
field_q(const sdr_shader_t *sh, const double q[3], int all)
{
  const sdr_media_t *m = sh->m;
  double s = sdr_noise3(q[0], q[1], q[2]);
  if (all && m->octaves > 1)
    s += sdr_fbm(q[0], q[1], q[2], 1, m->octaves - 1, m->lacunarity, m->gain);
  /* smoothstep(-1, 1, x), written out: this runs at every march step */
  s = 0.5 * (m->smokevary * s + 1.0);
  if (s <= 0.0)
    return 0.0;
  if (s >= 1.0)
    return 1.0;
  return s * s * (3.0 - 2.0 * s);
}

double
sdr_shader_field(const sdr_shader_t *sh, sdr_vec3_t p, int lit)
{
  double pp[3] = {p.x, p.y, p.z}, q[3];
  if (!sh->m->use_noise)
    return 1.0;
  noise_point(sh, pp, q);
  return field_q(sh, q, lit);
}

/* The share of light L's colour that reaches p: the spotlight or cylinder falloff and the fade
 * (POV-Ray's meaning, as on surfaces); 1 at once for a plain point light, the common case. */
static double
light_gain(const sdr_light_t *L, const sdr_vec3_t *p)
{
  double dist;
  sdr_vec3_t w;
  if (L->kind == SDR_LIGHT_POINT && !(L->fade_power > 0.0))
    return 1.0;
  w = sdr_light_ray(L, *p, &dist);
  return sdr_light_attenuation(L, *p, w, dist);
}

/* The AppNote's li: sum of the colours of the unblocked media-interacting lights. */
static void
light_at(const sdr_shader_t *sh, const sdr_vec3_t *p, double li[3])
{
  size_t i;
  li[0] = li[1] = li[2] = 0.0;
  for (i = 0; i < sh->n_lights; i++) {
    size_t l = sh->lights[i];
    const sdr_light_t *L = &sh->s->lights[l];
    double a;
    if (sh->g && sdr_geom_light_blocked(sh->g, l, p))
      continue;
    if (!((a = light_gain(L, p)) > 0.0))
      continue;
    li[0] += a * L->color.r;
    li[1] += a * L->color.g;
    li[2] += a * L->color.b;
  }
}

sdr_rgb_t
sdr_shader_light(const sdr_shader_t *sh, sdr_vec3_t p)
{
  double li[3];
  sdr_rgb_t c;
  light_at(sh, &p, li);
  c.r = li[0], c.g = li[1], c.b = li[2];
  return c;
}

/* A uniform number in [0, 1) from the seed and the segment (splitmix64 finaliser over the bits
 * of the endpoints): the same segment gets the same offset in any thread and any order. */
static double
jitter_u(unsigned seed, sdr_vec3_t a, sdr_vec3_t b)
{
  double v[6] = {a.x, a.y, a.z, b.x, b.y, b.z};
  uint64_t h = 0x9e3779b97f4a7c15u ^ (uint64_t)seed;
  int i;
  for (i = 0; i < 6; i++) {
    uint64_t bits;
    memcpy(&bits, &v[i], sizeof bits);
    h ^= bits + 0x9e3779b97f4a7c15u + (h << 6) + (h >> 2);
    h ^= h >> 30;
    h *= 0xbf58476d1ce4e5b9u;
    h ^= h >> 27;
    h *= 0x94d049bb133111ebu;
    h ^= h >> 31;
  }
  return (double)(h >> 11) * (1.0 / 9007199254740992.0);
}

/* The AppNote loop (docs/sdray.md, steps 1-4); the viewer-side end of the segment plays the ray origin. */
static long
march_appnote(const sdr_shader_t *sh, sdr_vec3_t a, const double D[3], double len, double u,
              sdr_smoke_t *out)
{
  const sdr_media_t *m = sh->m;
  const double pa[3] = {a.x, a.y, a.z};
  double qa[3], qb[3], qD[3];
  double end = (len < m->integend ? len : m->integend) - 1e-4;
  double d = m->integstart + u * m->stepsize, ss;
  double dtau_prev = 0.0, li_prev[3] = {0, 0, 0};
  double Cv[3] = {0, 0, 0}, Ov[3] = {0, 0, 0};
  const double half_density = m->density;
  const int all_octaves = !m->lit_octaves;
  long steps = 0;
  int c;
  /* the lookup point is affine in d: hoist the transform out of the loop */
  {
    double pe[3] = {pa[0] + D[0], pa[1] + D[1], pa[2] + D[2]};
    noise_point(sh, pa, qa);
    noise_point(sh, pe, qb);
    for (c = 0; c < 3; c++)
      qD[c] = qb[c] - qa[c];
  }
  if (d < end) {
    ss = m->stepsize < end - d ? m->stepsize : end - d;
    d += ss;
    while (d <= end) {
      sdr_vec3_t p;
      double li[3], dtau, tau, lt[3], h = 0.5 * ss;
      p.x = pa[0] + d * D[0];
      p.y = pa[1] + d * D[1];
      p.z = pa[2] + d * D[2];
      light_at(sh, &p, li);
      if (m->use_noise) {
        double q[3] = {qa[0] + d * qD[0], qa[1] + d * qD[1], qa[2] + d * qD[2]};
        dtau = half_density * field_q(sh, q, all_octaves || li[0] + li[1] + li[2] > 0.01);
      } else {
        dtau = half_density;
      }
      tau = h * (dtau + dtau_prev);
      for (c = 0; c < 3; c++)
        lt[c] = h * (li[c] * dtau + li_prev[c] * dtau_prev);
      if (sh->grey) {
        double dO = 1.0 - exp(-tau * sh->sc[0]), t = 1.0 - Ov[0];
        for (c = 0; c < 3; c++)
          Cv[c] += t * (m->step_invariant ? lt[c] : lt[c] * dO);
        Ov[0] += t * dO;
        Ov[2] = Ov[1] = Ov[0];
      } else {
        for (c = 0; c < 3; c++) {
          double dO = 1.0 - exp(-tau * sh->sc[c]), t = 1.0 - Ov[c];
          Cv[c] += t * (m->step_invariant ? lt[c] : lt[c] * dO);
          Ov[c] += t * dO;
        }
      }
      dtau_prev = dtau;
      li_prev[0] = li[0], li_prev[1] = li[1], li_prev[2] = li[2];
      steps++;
      ss = end - d < ss ? end - d : ss;
      if (ss < 0.005)
        ss = 0.005;
      d += ss;
    }
  }
  out->color.r = m->lightscale * Cv[0];
  out->color.g = m->lightscale * Cv[1];
  out->color.b = m->lightscale * Cv[2];
  out->opacity.r = Ov[0];
  out->opacity.g = Ov[1];
  out->opacity.b = Ov[2];
  return steps;
}

/* Transmittance of the smoke from p toward light l (self-shadowing), midpoint rule with twice
 * the media step, up to the media box boundary or the light. */
static void
light_transmittance(const sdr_shader_t *sh, sdr_vec3_t p, sdr_vec3_t w, double dist, double Tl[3])
{
  const sdr_media_t *m = sh->m;
  const double pp[3] = {p.x, p.y, p.z}, ww[3] = {w.x, w.y, w.z};
  double tmax = dist, tau = 0.0;
  long i, n;
  int k;
  for (k = 0; k < 3; k++) { /* exit of the media box along w */
    double t;
    if (ww[k] > 0.0)
      t = (sh->box_hi[k] - pp[k]) / ww[k];
    else if (ww[k] < 0.0)
      t = (sh->box_lo[k] - pp[k]) / ww[k];
    else
      continue;
    if (t < tmax)
      tmax = t;
  }
  if (tmax > 0.0) {
    /* twice the view step: the light's transmittance varies slowly along the shadow ray, and
     * this march runs at every view sample (cost O(steps^2) per ray) */
    double h = 2.0 * m->stepsize;
    n = (long)ceil(tmax / h);
    for (i = 0; i < n; i++) {
      double t0 = i * h, hh = (i + 1 == n) ? tmax - t0 : h;
      double q[3], x[3] = {pp[0] + (t0 + 0.5 * hh) * ww[0], pp[1] + (t0 + 0.5 * hh) * ww[1],
                           pp[2] + (t0 + 0.5 * hh) * ww[2]};
      double f = 1.0;
      if (m->use_noise) {
        noise_point(sh, x, q);
        f = field_q(sh, q, 1);
      }
      tau += m->density * f * hh;
    }
  }
  for (k = 0; k < 3; k++)
    Tl[k] = exp(-tau * sh->sc[k]);
}

static double
phase(const sdr_media_t *m, double cos_theta)
{
  double g = m->hg_g, den;
  if (m->phase != SDR_PHASE_HG)
    return 1.0 / (4.0 * PI);
  den = 1.0 + g * g - 2.0 * g * cos_theta;
  return (1.0 - g * g) / (4.0 * PI * den * sqrt(den));
}

static long
march_physical(const sdr_shader_t *sh, sdr_vec3_t a, const double D[3], double len, double u,
               sdr_smoke_t *out)
{
  const sdr_media_t *m = sh->m;
  const sdr_scene_t *s = sh->s;
  const double pa[3] = {a.x, a.y, a.z};
  const double alb[3] = {m->albedo.r, m->albedo.g, m->albedo.b};
  double start = m->integstart, end = len < m->integend ? len : m->integend;
  double T[3] = {1, 1, 1}, C[3] = {0, 0, 0};
  long i, n = 0;
  int c;
  if (end > start) {
    n = (long)ceil((end - start) / m->stepsize);
    for (i = 0; i < n; i++) {
      double t0 = start + i * m->stepsize;
      double hh = (i + 1 == n) ? end - t0 : m->stepsize;
      double t = t0 + (m->jitter ? u : 0.5) * hh, f = 1.0, S[3] = {0, 0, 0};
      double x[3] = {pa[0] + t * D[0], pa[1] + t * D[1], pa[2] + t * D[2]};
      sdr_vec3_t p;
      size_t l;
      if (m->use_noise) {
        double q[3];
        noise_point(sh, x, q);
        f = field_q(sh, q, 1);
      }
      if (!(f > 0.0) || !(hh > 0.0))
        continue;
      p.x = x[0], p.y = x[1], p.z = x[2];
      for (l = 0; l < sh->n_lights; l++) {
        const sdr_light_t *L = &s->lights[sh->lights[l]];
        double dist, ph, a, Tl[3] = {1, 1, 1};
        sdr_vec3_t w;
        if (sh->g && sdr_geom_light_blocked(sh->g, sh->lights[l], &p))
          continue;
        if (!((a = light_gain(L, &p)) > 0.0))
          continue;
        w = sdr_geom_light_dir(sh->g, sh->lights[l], p, &dist);
        ph = a * phase(m, w.x * D[0] + w.y * D[1] + w.z * D[2]);
        if (m->self_shadow)
          light_transmittance(sh, p, w, dist, Tl);
        S[0] += ph * L->color.r * Tl[0];
        S[1] += ph * L->color.g * Tl[1];
        S[2] += ph * L->color.b * Tl[2];
      }
      for (c = 0; c < 3; c++) {
        double Ts = exp(-m->density * f * sh->sc[c] * hh);
        C[c] += T[c] * alb[c] * S[c] * (1.0 - Ts);
        T[c] *= Ts;
      }
    }
  }
  out->color.r = m->lightscale * C[0];
  out->color.g = m->lightscale * C[1];
  out->color.b = m->lightscale * C[2];
  out->opacity.r = 1.0 - T[0];
  out->opacity.g = 1.0 - T[1];
  out->opacity.b = 1.0 - T[2];
  return n;
}

long
sdr_shader_segment(const sdr_shader_t *sh, sdr_vec3_t a, sdr_vec3_t b, sdr_smoke_t *out)
{
  double D[3] = {b.x - a.x, b.y - a.y, b.z - a.z};
  double len = sqrt(D[0] * D[0] + D[1] * D[1] + D[2] * D[2]), u;
  memset(out, 0, sizeof *out);
  if (!sh->m->present || !(len > 0.0))
    return 0;
  D[0] /= len, D[1] /= len, D[2] /= len;
  u = sh->m->jitter ? jitter_u(sh->m->seed, a, b) : 0.0;
  if (sh->m->integrator == SDR_INTEGRATOR_PHYSICAL)
    return march_physical(sh, a, D, len, u, out);
  return march_appnote(sh, a, D, len, u, out);
}
