/* povmedia.c: POV-Ray 3.7's media (see povmedia.h). The structure follows POV-Ray 3.7.0's
 * algorithm step by step, so that its results can be compared pixel by pixel:
 *   ray piece -> lit intervals (lights) -> media intervals -> samples (method 1, 2 or 3) ->
 *   colour = colour * exp(-optical depth) + emitted light.
 * docs/scene-language.md ("POV-Ray media") states the rules in words. */
#include "povmedia.h"

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "pattern.h"

#define EPS 1.0e-10       /* POV-Ray's EPSILON */
#define SHADOW_TOL 1.0e-3 /* POV-Ray's SHADOW_TOLERANCE and SMALL_TOLERANCE */
#define MAX_DIST 1.0e7    /* POV-Ray's MAX_DISTANCE */
#define MAX_CONTAINERS 64
#define MAX_PIECE_MEDIA 64 /* media blocks in one piece of a ray */
#define MAX_SPANS 8        /* pieces of one container along one ray */
#define MAX_LIT 64         /* lit intervals of one piece */

typedef uint64_t cset_t; /* a set of containers: bit i = container i */

/* A media block prepared for sampling. */
typedef struct pmedia {
  const sdr_pov_media_t *m;
  double ext[3], emi[3], sca[3];
  int constant; /* no density: POV-Ray's is_constant */
  int plain;    /* no density or the first one plain (the shadow fast path) */
  int use_ext, use_scat;
  double *threshold; /* max_samples variance thresholds (methods 1, 2) */
} pmedia_t;

struct sdr_pov {
  const sdr_scene_t *s;
  const sdr_geom_t *g;
  sdr_povnoise_t noise;
  pmedia_t *pm;
  size_t *mlights, n_mlights; /* the media-interacting lights */
  cset_t hollow;              /* containers whose media POV-Ray computes */
  cset_t shadowing;           /* containers that dim shadow rays (not no_shadow) */
  cset_t bounded;             /* containers whose media is zero outside sup_lo..sup_hi */
  double sup_lo[MAX_CONTAINERS][3], sup_hi[MAX_CONTAINERS][3];
  int disabled; /* the camera is inside a solid that is not hollow */
};

/* ---- deterministic random numbers -------------------------------------------------------- */

typedef struct rng {
  uint64_t s;
} rng_t;

static uint64_t
mix64(uint64_t z)
{
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9u;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebu;
  return z ^ (z >> 31);
}

static void
rng_seed(rng_t *r, const double *v, int n)
{
  uint64_t h = 0x9e3779b97f4a7c15u;
  int i;
  for (i = 0; i < n; i++) {
    uint64_t b;
    memcpy(&b, &v[i], sizeof b);
    h = mix64(h ^ (b + 0x9e3779b97f4a7c15u + (h << 6) + (h >> 2)));
  }
  r->s = h;
}

static double
rng_next(rng_t *r)
{
  r->s += 0x9e3779b97f4a7c15u;
  return (double)(mix64(r->s) >> 11) * (1.0 / 9007199254740992.0);
}

/* ---- the inverse chi-square (POV-Ray's variance thresholds) ------------------------------- */

/* The regularised upper incomplete gamma Q(a, x) (series below a + 1, continued fraction
 * above). */
static double
gamma_q(double a, double x)
{
  double gln = lgamma(a);
  if (x <= 0.0)
    return 1.0;
  if (x < a + 1.0) {
    double ap = a, sum = 1.0 / a, del = sum;
    int n;
    for (n = 0; n < 500; n++) {
      ap += 1.0;
      del *= x / ap;
      sum += del;
      if (fabs(del) < fabs(sum) * 1e-15)
        break;
    }
    return 1.0 - sum * exp(-x + a * log(x) - gln);
  } else {
    double b = x + 1.0 - a, c = 1.0 / 1e-300, d = 1.0 / b, h = d;
    int i;
    for (i = 1; i < 500; i++) {
      double an = -i * (i - a), del;
      b += 2.0;
      d = an * d + b;
      if (fabs(d) < 1e-300)
        d = 1e-300;
      c = b + an / c;
      if (fabs(c) < 1e-300)
        c = 1e-300;
      d = 1.0 / d;
      del = d * c;
      h *= del;
      if (fabs(del - 1.0) < 1e-15)
        break;
    }
    return exp(-x + a * log(x) - gln) * h;
  }
}

/* x with P(chi-square(df) > x) = y (Cephes' chdtri), by bisection. */
static double
chdtri(double df, double y)
{
  double lo = 0.0, hi = 1.0;
  int i;
  while (gamma_q(0.5 * df, 0.5 * hi) > y && hi < 1e12)
    hi *= 2.0;
  for (i = 0; i < 200; i++) {
    double mid = 0.5 * (lo + hi);
    if (gamma_q(0.5 * df, 0.5 * mid) > y)
      lo = mid;
    else
      hi = mid;
  }
  return 0.5 * (lo + hi);
}

/* ---- preparation ------------------------------------------------------------------------- */

/* The box outside which all of container c's media is zero (every media has a density of
 * bounded support, an OpenVDB grid: the intersection of its densities' boxes; the container:
 * the union over its media). Returns 0 when some media reaches everywhere. */
static int
container_support(const sdr_scene_t *s, const sdr_container_t *c, double lo[3], double hi[3])
{
  size_t k, j;
  int a;
  for (a = 0; a < 3; a++)
    lo[a] = HUGE_VAL, hi[a] = -HUGE_VAL;
  for (k = 0; k < c->n_media; k++) {
    const sdr_pov_media_t *m = &s->pov_media[c->first_media + k];
    double ml[3] = {-HUGE_VAL, -HUGE_VAL, -HUGE_VAL}, mh[3] = {HUGE_VAL, HUGE_VAL, HUGE_VAL};
    int bounded = 0;
    for (j = 0; j < m->n_density; j++) {
      sdr_vec3_t l, h;
      if (!sdr_density_support(&s->densities[m->first_density + j], s, &l, &h))
        continue;
      bounded = 1;
      if (l.x > ml[0])
        ml[0] = l.x;
      if (l.y > ml[1])
        ml[1] = l.y;
      if (l.z > ml[2])
        ml[2] = l.z;
      if (h.x < mh[0])
        mh[0] = h.x;
      if (h.y < mh[1])
        mh[1] = h.y;
      if (h.z < mh[2])
        mh[2] = h.z;
    }
    if (!bounded)
      return 0;
    for (a = 0; a < 3; a++) {
      if (ml[a] < lo[a])
        lo[a] = ml[a];
      if (mh[a] > hi[a])
        hi[a] = mh[a];
    }
  }
  return c->n_media > 0;
}

/* Clip the piece o + t*d, *t0 <= t <= *t1, of the containers in set to the box outside which
 * their media is zero (density files' active voxels), when they all have one. Returns 0 when
 * nothing is left. POV-Ray has no such files; for them this only moves the samples to where
 * the density is. */
static int
clip_support(const sdr_pov_t *pv, cset_t set, const double o[3], const double d[3], double *t0,
             double *t1)
{
  double lo[3] = {HUGE_VAL, HUGE_VAL, HUGE_VAL}, hi[3] = {-HUGE_VAL, -HUGE_VAL, -HUGE_VAL};
  double a = *t0, b = *t1;
  size_t i;
  int k;
  if (!set || (set & ~pv->bounded))
    return 1;
  for (i = 0; i < pv->s->n_containers && i < MAX_CONTAINERS; i++) {
    if (!((set >> i) & 1u))
      continue;
    for (k = 0; k < 3; k++) {
      if (pv->sup_lo[i][k] < lo[k])
        lo[k] = pv->sup_lo[i][k];
      if (pv->sup_hi[i][k] > hi[k])
        hi[k] = pv->sup_hi[i][k];
    }
  }
  for (k = 0; k < 3; k++) {
    if (d[k] != 0.0) {
      double u = (lo[k] - o[k]) / d[k], v = (hi[k] - o[k]) / d[k];
      if (u > v) {
        double w = u;
        u = v, v = w;
      }
      if (u > a)
        a = u;
      if (v < b)
        b = v;
    } else if (o[k] < lo[k] || o[k] > hi[k]) {
      return 0;
    }
  }
  if (!(b > a))
    return 0;
  *t0 = a, *t1 = b;
  return 1;
}

int
sdr_pov_new(const sdr_scene_t *s, const sdr_geom_t *g, sdr_pov_t **out, char *err, size_t errlen)
{
  sdr_pov_t *pv;
  size_t i;
  *out = NULL;
  if (s->n_containers > MAX_CONTAINERS) {
    snprintf(err, errlen, "too many media containers (%lu, max %d)", (unsigned long)s->n_containers,
             MAX_CONTAINERS);
    return -1;
  }
  pv = calloc(1, sizeof *pv);
  if (!pv) {
    snprintf(err, errlen, "out of memory");
    return -1;
  }
  pv->s = s;
  pv->g = g;
  sdr_povnoise_init(&pv->noise);
  pv->pm = calloc(s->n_pov_media + 1, sizeof *pv->pm);
  pv->mlights = calloc(s->n_lights + 1, sizeof *pv->mlights);
  if (!pv->pm || !pv->mlights) {
    sdr_pov_destroy(pv);
    snprintf(err, errlen, "out of memory");
    return -1;
  }
  for (i = 0; i < s->n_pov_media; i++) {
    const sdr_pov_media_t *m = &s->pov_media[i];
    pmedia_t *p = &pv->pm[i];
    int k;
    p->m = m;
    p->ext[0] = m->absorption.r + m->extinction * m->scattering.r;
    p->ext[1] = m->absorption.g + m->extinction * m->scattering.g;
    p->ext[2] = m->absorption.b + m->extinction * m->scattering.b;
    p->emi[0] = m->emission.r, p->emi[1] = m->emission.g, p->emi[2] = m->emission.b;
    p->sca[0] = m->scattering.r, p->sca[1] = m->scattering.g, p->sca[2] = m->scattering.b;
    p->use_scat = p->sca[0] != 0.0 || p->sca[1] != 0.0 || p->sca[2] != 0.0;
    p->use_ext =
        p->use_scat || m->absorption.r != 0.0 || m->absorption.g != 0.0 || m->absorption.b != 0.0;
    p->constant = m->n_density == 0;
    p->plain = m->n_density == 0 || s->densities[m->first_density].kind == SDR_PAT_PLAIN;
    p->threshold = calloc((size_t)(m->max_samples > 0 ? m->max_samples : 1), sizeof(double));
    if (!p->threshold) {
      sdr_pov_destroy(pv);
      snprintf(err, errlen, "out of memory");
      return -1;
    }
    if (m->max_samples > 1) {
      double t = chdtri((double)(m->max_samples - 1), m->confidence);
      t = t > 0.0 ? m->variance / t : m->variance * EPS;
      for (k = 0; k < m->max_samples; k++)
        p->threshold[k] = t * chdtri((double)(k + 1), m->confidence);
    }
  }
  for (i = 0; i < s->n_lights; i++)
    if (s->lights[i].media_interaction)
      pv->mlights[pv->n_mlights++] = i;
  /* POV-Ray: every camera ray (and its shadow rays) then carries a non-hollow interior, and no
   * media is computed along it */
  pv->disabled = s->camera_in_solid != 0;
  for (i = 0; i < s->n_containers; i++) {
    if (s->containers[i].hollow)
      pv->hollow |= (cset_t)1 << i;
    if (!s->containers[i].no_shadow)
      pv->shadowing |= (cset_t)1 << i;
    if (i < MAX_CONTAINERS && container_support(s, &s->containers[i], pv->sup_lo[i], pv->sup_hi[i]))
      pv->bounded |= (cset_t)1 << i;
  }
  *out = pv;
  return 0;
}

void
sdr_pov_destroy(sdr_pov_t *pv)
{
  size_t i;
  if (!pv)
    return;
  if (pv->pm)
    for (i = 0; i < pv->s->n_pov_media; i++)
      free(pv->pm[i].threshold);
  free(pv->pm);
  free(pv->mlights);
  free(pv);
}

/* ---- lights ------------------------------------------------------------------------------ */

static sdr_vec3_t
v3(double x, double y, double z)
{
  sdr_vec3_t v;
  v.x = x, v.y = y, v.z = z;
  return v;
}

static double
dot3(sdr_vec3_t a, sdr_vec3_t b)
{
  return a.x * b.x + a.y * b.y + a.z * b.z;
}

/* the unit direction location -> point_at (spotlights, parallel and cylinder lights) */
static sdr_vec3_t
light_axis(const sdr_light_t *L)
{
  sdr_vec3_t d = v3(L->point_at.x - L->location.x, L->point_at.y - L->location.y,
                    L->point_at.z - L->location.z);
  double l = sqrt(dot3(d, d));
  if (l > 0.0)
    d.x /= l, d.y /= l, d.z /= l;
  return d;
}

sdr_vec3_t
sdr_light_ray(const sdr_light_t *L, sdr_vec3_t p, double *dist)
{
  sdr_vec3_t w;
  if (L->kind == SDR_LIGHT_CYLINDER) { /* along the beam, toward the light */
    sdr_vec3_t ax = light_axis(L);
    w = v3(-ax.x, -ax.y, -ax.z);
    *dist = dot3(v3(L->location.x - p.x, L->location.y - p.y, L->location.z - p.z), w);
    return w;
  }
  w = v3(L->location.x - p.x, L->location.y - p.y, L->location.z - p.z);
  *dist = sqrt(dot3(w, w));
  if (*dist > 0.0)
    w.x /= *dist, w.y /= *dist, w.z /= *dist;
  if (L->parallel) { /* the distance to the light's plane, the direction of the light */
    sdr_vec3_t ax = light_axis(L);
    *dist *= -dot3(ax, w);
    w = v3(-ax.x, -ax.y, -ax.z);
  }
  return w;
}

/* smooth step 0 -> 1 between low and high (POV-Ray's cubic_spline) */
static double
cubic_spline(double low, double high, double pos)
{
  if (pos < low)
    return 0.0;
  if (pos >= high)
    return 1.0;
  pos = (pos - low) / (high - low);
  return (3.0 - 2.0 * pos) * pos * pos;
}

double
sdr_light_attenuation(const sdr_light_t *L, sdr_vec3_t p, sdr_vec3_t w, double dist)
{
  double a = 1.0;
  if (L->kind == SDR_LIGHT_SPOT) {
    double c = -dot3(w, light_axis(L));
    if (dist <= 0.0)
      c = -c;
    if (!(c > 0.0))
      return 0.0;
    a = pow(c, L->tightness);
    if (L->radius > 0.0 && c < L->radius)
      a *= cubic_spline(L->falloff, L->radius, c);
  } else if (L->kind == SDR_LIGHT_CYLINDER) {
    sdr_vec3_t ax = light_axis(L),
               v = v3(p.x - L->location.x, p.y - L->location.y, p.z - L->location.z), q;
    double k = dot3(v, ax), len;
    if (!(k > 0.0))
      return 0.0;
    q = v3(v.x - k * ax.x, v.y - k * ax.y, v.z - k * ax.z);
    len = sqrt(dot3(q, q));
    if (!(len < L->falloff))
      return 0.0;
    a = pow(1.0 - len / L->falloff, L->tightness);
    if (L->radius > 0.0 && len > L->radius)
      a *= cubic_spline(0.0, 1.0 - L->radius / L->falloff, 1.0 - len / L->falloff);
  }
  if (a > 0.0 && L->fade_power > 0.0 && fabs(L->fade_distance) > EPS)
    a *= 2.0 / (1.0 + pow(dist / L->fade_distance, L->fade_power));
  return a;
}

/* ---- one piece of a ray ------------------------------------------------------------------- */

/* A light's lit stretch of the piece (distances from the piece's start). */
typedef struct lit_light {
  size_t li;
  double s0, s1;
} lit_light_t;

typedef struct piece {
  const sdr_pov_t *pv;
  const pmedia_t *med[MAX_PIECE_MEDIA];
  int nmed;
  cset_t set; /* the containers the piece lies in */
  double o[3], d[3], depth;
  int shadow; /* a shadow ray: extinction only */
  rng_t *rng;
  const pmedia_t *im; /* the media with the most intervals: its settings rule */
  double aa_threshold;
  int use_scat, use_ext, fast; /* fast: POV-Ray's all_constant_and_light_ray */
  lit_light_t lights[MAX_LIT];
  int nl;
  long samples; /* density samples taken */
} piece_t;

typedef struct ival {
  int lit;
  double s0, ds;
  int samples;
  double od[3], te[3], te2[3];
} ival_t;

static double shadow_transmit(const sdr_pov_t *pv, sdr_vec3_t p, sdr_vec3_t w, double dist,
                              cset_t set, rng_t *rng, double T[3]);

/* The light of media-interacting light l at point h of the piece (POV-Ray's TestShadow): 0 when
 * none arrives. */
static int
light_at(const piece_t *pc, size_t li, sdr_vec3_t h, double col[3], sdr_vec3_t *w)
{
  const sdr_pov_t *pv = pc->pv;
  const sdr_light_t *L = &pv->s->lights[li];
  double dist, a, T[3] = {1, 1, 1};
  *w = sdr_light_ray(L, h, &dist);
  a = sdr_light_attenuation(L, h, *w, dist);
  col[0] = L->color.r * a, col[1] = L->color.g * a, col[2] = L->color.b * a;
  if (fabs(col[0]) < EPS && fabs(col[1]) < EPS && fabs(col[2]) < EPS)
    return 0;
  if (L->shadowless)
    return 1;
  if (sdr_geom_light_blocked(pv->g, li, &h))
    return 0;
  shadow_transmit(pv, h, *w, dist, pc->set, pc->rng, T);
  col[0] *= T[0], col[1] *= T[1], col[2] *= T[2];
  return !(fabs(col[0]) < EPS && fabs(col[1]) < EPS && fabs(col[2]) < EPS);
}

/* POV-Ray's phase functions, averaged over the media of the piece (isotropic = 1). */
static double
phase_avg(const piece_t *pc, double alpha)
{
  double k = 0.0;
  int i;
  for (i = 0; i < pc->nmed; i++) {
    const sdr_pov_media_t *m = pc->med[i]->m;
    switch (m->type) {
    case SDR_SCATTER_RAYLEIGH: k += 0.799372013 * (1.0 + alpha * alpha); break;
    case SDR_SCATTER_MIE_HAZY:
      k += 0.576655375 * (1.0 + 9.0 * pow(0.5 * (1.0 + alpha), 8.0));
      break;
    case SDR_SCATTER_MIE_MURKY:
      k += 0.495714547 * (1.0 + 50.0 * pow(0.5 * (1.0 + alpha), 32.0));
      break;
    case SDR_SCATTER_HG: {
      double g = m->eccentricity, g2 = g * g;
      k += (1.0 - g2) / pow(1.0 + g2 - 2.0 * g * alpha, 1.5);
      break;
    }
    default: k += 1.0; break;
    }
  }
  return k / pc->nmed;
}

/* One media sample at fraction d0 of interval iv (POV-Ray's ComputeOneMediaSample): *col gets
 * the emitted and scattered light times the interval length, *od the optical depth estimate of
 * the whole interval; methods 1 and 2 also accumulate into the interval. */
static void
sample(piece_t *pc, ival_t *iv, double d0, int method, double col[3], double od[3])
{
  const sdr_pov_t *pv = pc->pv;
  const sdr_scene_t *s = pv->s;
  double dist = d0 * iv->ds, d1 = iv->s0 + dist, h[3], ext[3] = {0, 0, 0}, emi[3] = {0, 0, 0};
  double sca[3] = {0, 0, 0};
  int i, c;
  pc->samples++;
  for (c = 0; c < 3; c++)
    h[c] = pc->o[c] + d1 * pc->d[c];
  for (i = 0; i < pc->nmed; i++) {
    const pmedia_t *pm = pc->med[i];
    sdr_rgb_t dc = {1, 1, 1}, de = {1, 1, 1};
    size_t k;
    for (k = 0; k < pm->m->n_density; k++) { /* several densities multiply (POV-Ray) */
      sdr_rgb_t a, e;
      sdr_density_color(&s->densities[pm->m->first_density + k], s, &pv->noise, h, &a, &e);
      dc.r *= a.r, dc.g *= a.g, dc.b *= a.b;
      de.r *= e.r, de.g *= e.g, de.b *= e.b;
    }
    ext[0] += dc.r * pm->ext[0], ext[1] += dc.g * pm->ext[1], ext[2] += dc.b * pm->ext[2];
    if (!pc->shadow) {
      emi[0] += de.r * pm->emi[0], emi[1] += de.g * pm->emi[1], emi[2] += de.b * pm->emi[2];
      sca[0] += dc.r * pm->sca[0], sca[1] += dc.g * pm->sca[1], sca[2] += dc.b * pm->sca[2];
    }
  }
  for (c = 0; c < 3; c++)
    od[c] = ext[c] * iv->ds;
  if (method != 3)
    for (c = 0; c < 3; c++)
      iv->od[c] += od[c];
  if (!pc->shadow && pc->use_scat && iv->lit) {
    sdr_vec3_t hp = v3(h[0], h[1], h[2]), dir = v3(pc->d[0], pc->d[1], pc->d[2]);
    for (i = 0; i < pc->nl; i++) {
      double lc[3], k;
      sdr_vec3_t w;
      if (!(d1 >= pc->lights[i].s0 && d1 <= pc->lights[i].s1))
        continue;
      if (!light_at(pc, pc->lights[i].li, hp, lc, &w))
        continue;
      k = phase_avg(pc, dot3(w, dir));
      for (c = 0; c < 3; c++)
        emi[c] += k * sca[c] * lc[c];
    }
  }
  for (c = 0; c < 3; c++)
    col[c] = method == 3 ? emi[c] * iv->ds : emi[c] * iv->ds * exp(-ext[c] * dist);
  if (method != 3)
    for (c = 0; c < 3; c++) {
      iv->te[c] += col[c];
      iv->te2[c] += col[c] * col[c];
    }
  iv->samples++;
}

static double
cdist(const double a[3], const double b[3])
{
  return fabs(a[0] - b[0]) + fabs(a[1] - b[1]) + fabs(a[2] - b[2]);
}

/* POV-Ray's adaptive refinement of [d1, d3] (fractions of the interval): the samples at the ends
 * and the middle are averaged 1:1:1, halves refined where neighbours differ by more than
 * aa_threshold, to depth. */
static void
refine(piece_t *pc, ival_t *iv, double d1, double d3, const double C1[3], const double C3[3],
       const double o1[3], const double o3[3], int depth, double R[3], double O[3])
{
  double jitter = pc->im->m->jitter, d2 = 0.5 * (d1 + d3), C2[3], o2[3], R2[3], O2[3];
  int c;
  sample(pc, iv, d2 + jitter * (d3 - d1) * (rng_next(pc->rng) - 0.5), 3, C2, o2);
  if (depth <= 0) {
    for (c = 0; c < 3; c++) {
      R[c] = (C1[c] + C2[c] + C3[c]) / 3.0;
      O[c] = (o1[c] + o2[c] + o3[c]) / 3.0;
    }
    return;
  }
  if (cdist(C1, C2) > pc->aa_threshold) {
    refine(pc, iv, d1, d2, C1, C2, o1, o2, depth - 1, R2, O2);
    for (c = 0; c < 3; c++)
      R[c] = R2[c] / 2.0, O[c] = O2[c] / 2.0;
  } else {
    for (c = 0; c < 3; c++)
      R[c] = C1[c] / 3.0 + C2[c] / 6.0, O[c] = o1[c] / 3.0 + o2[c] / 6.0;
  }
  if (cdist(C2, C3) > pc->aa_threshold) {
    refine(pc, iv, d2, d3, C2, C3, o2, o3, depth - 1, R2, O2);
    for (c = 0; c < 3; c++)
      R[c] += R2[c] / 2.0, O[c] += O2[c] / 2.0;
  } else {
    for (c = 0; c < 3; c++)
      R[c] += C2[c] / 6.0 + C3[c] / 3.0, O[c] += o2[c] / 6.0 + o3[c] / 3.0;
  }
}

/* Method 3 on one interval (POV-Ray 3.7.0: samples/2 + 1 sub-intervals of 1/(that + 1) of the
 * interval each, so the last stretch of the interval is not sampled; each sub-interval's light
 * is attenuated by the optical depth before it). */
static void
adaptive(piece_t *pc, ival_t *iv)
{
  const sdr_pov_media_t *m = pc->im->m;
  int sc = (int)(m->min_samples / 2.0) + 1, j, c;
  double dd, d0 = 0.0, n, C0[3], C1[3], o0[3], o1[3], R[3], O[3];
  if (sc < 2)
    sc = 2;
  dd = 1.0 / (double)(sc + 1);
  n = 1.0 / (double)sc;
  sample(pc, iv, d0 + dd * m->jitter * (rng_next(pc->rng) - 0.5), 3, C0, o0);
  memset(iv->te, 0, sizeof iv->te);
  memset(iv->od, 0, sizeof iv->od);
  for (j = 1, d0 += dd; j <= sc; j++, d0 += dd) {
    sample(pc, iv, d0 + dd * m->jitter * (rng_next(pc->rng) - 0.5), 3, C1, o1);
    refine(pc, iv, d0 - dd, d0, C0, C1, o0, o1, m->aa_level - 1, R, O);
    for (c = 0; c < 3; c++) {
      iv->te[c] += R[c] * exp(-iv->od[c] * n);
      iv->od[c] += O[c];
      C0[c] = C1[c];
      o0[c] = o1[c];
    }
  }
  iv->samples = sc;
}

/* Methods 1 and 2 (and the shadow rays of constant media) on one interval. */
static void
regular(piece_t *pc, ival_t *iv)
{
  const sdr_pov_media_t *m = pc->im->m;
  int j, c, N = m->min_samples;
  double col[3], od[3];
  for (j = 0; j < N; j++) {
    if (m->method == 2)
      sample(pc, iv, (j + 0.5) / N + rng_next(pc->rng) * m->jitter / N, 2, col, od);
    else
      sample(pc, iv, rng_next(pc->rng), 1, col, od);
    if (pc->fast)
      break;
  }
  if (!pc->shadow && m->max_samples > N && iv->samples < m->max_samples) {
    for (;;) {
      double n = 1.0 / iv->samples, va[3];
      const double th = pc->im->threshold[iv->samples - 1];
      for (c = 0; c < 3; c++)
        va[c] = (iv->te2[c] * n - (iv->te[c] * n) * (iv->te[c] * n)) * n;
      if (!(va[0] >= th || va[1] >= th || va[2] >= th))
        break;
      sample(pc, iv, rng_next(pc->rng), 1, col, od);
      if (iv->samples > m->max_samples)
        break;
    }
  }
}

/* POV-Ray's spotlight cone along the piece: the lit stretch [*t1, *t2], or 0. */
static int
spot_interval(const piece_t *pc, const sdr_light_t *L, double *d1, double *d2)
{
  sdr_vec3_t ax = light_axis(L), dir = v3(pc->d[0], pc->d[1], pc->d[2]);
  sdr_vec3_t V1 = v3(pc->o[0] - L->location.x, pc->o[1] - L->location.y, pc->o[2] - L->location.z);
  double m = 1.0 / (L->falloff * L->falloff), k1 = dot3(dir, ax), k2 = dot3(V1, ax);
  double l = sqrt(dot3(V1, V1)), k3, k4, a, b, c, d;
  int inside = l > EPS ? (k2 / l >= L->falloff) : 0;
  if (k1 <= 0.0 && k2 < 0.0)
    return 0;
  k3 = dot3(V1, dir);
  k4 = dot3(V1, V1);
  a = 1.0 - k1 * k1 * m;
  b = k3 - k1 * k2 * m;
  c = k4 - k2 * k2 * m;
  if (a != 0.0) {
    d = b * b - a * c;
    if (d > EPS) {
      double t1, t2, l1, l2;
      d = sqrt(d);
      t1 = (-b + d) / a;
      t2 = (-b - d) / a;
      if (t1 > t2) {
        double t = t1;
        t1 = t2;
        t2 = t;
      }
      l1 = k2 + t1 * k1;
      l2 = k2 + t2 * k1;
      if (l1 <= 0.0 && l2 <= 0.0)
        return 0;
      if (l1 <= 0.0 || l2 <= 0.0) {
        if (l1 <= 0.0) {
          if (inside) {
            t1 = 0.0;
            t2 = t2 > 0.0 ? t2 : MAX_DIST;
          } else {
            t1 = t2;
            t2 = MAX_DIST;
          }
        } else {
          if (inside) {
            t2 = t1;
            t1 = 0.0;
          } else {
            t2 = MAX_DIST;
          }
        }
      }
      *d1 = t1;
      *d2 = t2;
      return 1;
    } else if (d > -EPS) {
      if (inside) {
        *d1 = 0.0;
        *d2 = -b / a;
      } else {
        *d1 = -b / a;
        *d2 = MAX_DIST;
      }
      return 1;
    }
  } else if (inside) {
    *d1 = 0.0;
    *d2 = -c / b;
    return 1;
  }
  return 0;
}

/* POV-Ray's cylinder-light beam along the piece. */
static int
cylinder_interval(const piece_t *pc, const sdr_light_t *L, double *d1, double *d2)
{
  sdr_vec3_t ax = light_axis(L), dir = v3(pc->d[0], pc->d[1], pc->d[2]);
  sdr_vec3_t V1 = v3(pc->o[0] - L->location.x, pc->o[1] - L->location.y, pc->o[2] - L->location.z);
  double k1 = dot3(dir, ax), k2 = dot3(V1, ax), a, b, c, d, k3, k4;
  if (k1 <= 0.0 && k2 < 0.0)
    return 0;
  a = 1.0 - k1 * k1;
  if (a != 0.0) {
    k3 = dot3(V1, dir);
    k4 = dot3(V1, V1);
    b = k3 - k1 * k2;
    c = k4 - k2 * k2 - L->falloff * L->falloff;
    d = b * b - a * c;
    if (d > EPS) {
      double t1, t2, l1, l2;
      d = sqrt(d);
      t1 = (-b + d) / a;
      t2 = (-b - d) / a;
      if (t1 > t2) {
        double t = t1;
        t1 = t2;
        t2 = t;
      }
      l1 = k2 + t1 * k1;
      l2 = k2 + t2 * k1;
      if (l1 <= 0.0 && l2 <= 0.0)
        return 0;
      if (l1 <= 0.0 || l2 <= 0.0) {
        if (l1 <= 0.0)
          t1 = 0.0;
        else
          t2 = (MAX_DIST - k2) / k1;
      }
      *d1 = t1;
      *d2 = t2;
      return 1;
    }
  }
  return 0;
}

static int
cmp_double(const void *a, const void *b)
{
  double x = *(const double *)a, y = *(const double *)b;
  return x < y ? -1 : x > y;
}

/* Add interval [s0, s0 + ds) to the running result (POV-Ray's ComputeMediaColour, one interval
 * at a time: Te += te / samples * exp(-Od); Od += od / samples). */
static void
run_interval(piece_t *pc, int lit, double s0, double ds, double Te[3], double Od[3])
{
  ival_t iv;
  int c;
  memset(&iv, 0, sizeof iv);
  iv.lit = lit;
  iv.s0 = s0;
  iv.ds = ds;
  if (pc->im->m->method == 3 && !pc->fast)
    adaptive(pc, &iv);
  else
    regular(pc, &iv);
  if (iv.samples < 1)
    return;
  for (c = 0; c < 3; c++) {
    double n = 1.0 / iv.samples;
    Te[c] += iv.te[c] * n * exp(-Od[c]);
    Od[c] += iv.od[c] * n;
  }
}

/* The media of one piece (POV-Ray's ComputeMedia): Te, the light it sends toward the piece's
 * start, and Od, its optical depth, per channel. */
static void
piece_media(piece_t *pc, double Te[3], double Od[3])
{
  const sdr_pov_t *pv = pc->pv;
  double s0[MAX_LIT], s1[MAX_LIT];
  struct {
    int lit;
    double a, b;
  } li[2 * MAX_LIT + 2];
  int nli = 0, i, j, intervals;
  const pmedia_t *im = pc->med[0];
  Te[0] = Te[1] = Te[2] = Od[0] = Od[1] = Od[2] = 0.0;
  pc->aa_threshold = HUGE_VAL;
  pc->use_ext = pc->use_scat = 0;
  pc->fast = pc->shadow;
  for (i = 0; i < pc->nmed; i++) {
    const pmedia_t *pm = pc->med[i];
    if (pm->m->intervals > im->m->intervals)
      im = pm;
    if (pm->m->aa_threshold < pc->aa_threshold)
      pc->aa_threshold = pm->m->aa_threshold;
    pc->use_ext |= pm->use_ext;
    pc->use_scat |= pm->use_scat;
    pc->fast = pc->fast && pm->plain;
  }
  pc->im = im;
  if (pc->shadow && !pc->use_ext)
    return;
  /* the lights and their lit stretches */
  pc->nl = 0;
  if (!pc->shadow) {
    for (i = 0; i < (int)pv->n_mlights && pc->nl < MAX_LIT; i++) {
      const sdr_light_t *L = &pv->s->lights[pv->mlights[i]];
      double t1 = 0.0, t2 = 0.0;
      int ins = 0;
      if (L->kind == SDR_LIGHT_SPOT) {
        if (spot_interval(pc, L, &t1, &t2))
          ins = t1 < pc->depth && t2 > SHADOW_TOL;
      } else if (L->kind == SDR_LIGHT_CYLINDER) {
        if (cylinder_interval(pc, L, &t1, &t2))
          ins = t1 < pc->depth && t2 > SHADOW_TOL;
      } else {
        t1 = 0.0;
        t2 = pc->depth;
        ins = 1;
      }
      if (ins) {
        pc->lights[pc->nl].li = pv->mlights[i];
        pc->lights[pc->nl].s0 = t1 > 0.0 ? t1 : 0.0;
        pc->lights[pc->nl].s1 = t2 < pc->depth ? t2 : pc->depth;
        pc->nl++;
      }
    }
  }
  if (pc->nl > 0) {
    /* POV-Ray sorts the starts and the ends separately and merges overlapping stretches */
    for (i = 0; i < pc->nl; i++)
      s0[i] = pc->lights[i].s0, s1[i] = pc->lights[i].s1;
    qsort(s0, (size_t)pc->nl, sizeof *s0, cmp_double);
    qsort(s1, (size_t)pc->nl, sizeof *s1, cmp_double);
    if (s0[0] > 0.0)
      li[nli].lit = 0, li[nli].a = 0.0, li[nli].b = s0[0], nli++;
    li[nli].lit = 1, li[nli].a = s0[0], li[nli].b = s1[0], nli++;
    for (i = 1; i < pc->nl; i++) {
      if (s0[i] > li[nli - 1].b) {
        li[nli].lit = 0, li[nli].a = li[nli - 1].b, li[nli].b = s0[i], nli++;
        li[nli].lit = 1, li[nli].a = s0[i], li[nli].b = s1[i], nli++;
      } else if (s1[i] > li[nli - 1].b) {
        li[nli - 1].b = s1[i];
      }
    }
    if (li[nli - 1].b < pc->depth)
      li[nli].lit = 0, li[nli].a = li[nli - 1].b, li[nli].b = pc->depth, nli++;
  } else {
    li[0].lit = 0, li[0].a = 0.0, li[0].b = pc->depth, nli = 1;
  }
  /* the media intervals (POV-Ray's ComputeMediaSampleInterval), run front to back */
  intervals = im->m->intervals;
  if (im->m->stepsize > 0.0) {
    double k = ceil(pc->depth / im->m->stepsize);
    if (k > intervals)
      intervals = k > 1e6 ? 1000000 : (int)k;
  }
  if (nli > intervals)
    intervals = nli;
  if (nli == 1) {
    if (!li[0].lit && im->constant) {
      run_interval(pc, 0, li[0].a, li[0].b - li[0].a, Te, Od);
    } else {
      double delta = (li[0].b - li[0].a) / intervals;
      for (i = 0; i < intervals; i++)
        run_interval(pc, li[0].lit, li[0].a + delta * i, delta, Te, Od);
    }
  } else {
    double sum = 0.0, ratio = im->m->ratio;
    int remaining = intervals;
    for (i = 0; i < nli; i++)
      sum += li[i].lit ? ratio : 1.0 - ratio;
    for (i = 0; i < nli; i++) {
      double w = li[i].lit ? ratio : 1.0 - ratio, delta;
      int n = (int)(w / sum * (double)intervals) + 1, r = remaining - nli + i + 1;
      if (n > r)
        n = r;
      if (n < 1) /* cannot happen with intervals >= the lit intervals; guards the division */
        n = 1;
      delta = (li[i].b - li[i].a) / n;
      for (j = 0; j < n; j++)
        run_interval(pc, li[i].lit, li[i].a + delta * j, delta, Te, Od);
      remaining -= n;
    }
  }
}

/* Fill the piece's media list from the container set (in container order). 0 when the piece
 * has no media POV-Ray would compute (empty, or a container that is not hollow). */
static int
piece_setup(piece_t *pc, const sdr_pov_t *pv, cset_t set)
{
  const sdr_scene_t *s = pv->s;
  size_t i, k;
  pc->pv = pv;
  pc->set = set;
  pc->nmed = 0;
  pc->samples = 0;
  if (!set || (set & ~pv->hollow))
    return 0;
  for (i = 0; i < s->n_containers; i++) {
    const sdr_container_t *c = &s->containers[i];
    if (!((set >> i) & 1u))
      continue;
    for (k = 0; k < c->n_media && pc->nmed < MAX_PIECE_MEDIA; k++)
      pc->med[pc->nmed++] = &pv->pm[c->first_media + k];
  }
  return pc->nmed > 0;
}

/* ---- crossings of container boundaries along a ray --------------------------------------- */

typedef struct cross {
  double t;
  int c;
} cross_t;

static int
cmp_cross(const void *a, const void *b)
{
  const cross_t *x = a, *y = b;
  return x->t < y->t ? -1 : x->t > y->t ? 1 : x->c - y->c;
}

/* The boundary crossings in (t0, t1) of the containers in mask (sorted) and the set of those
 * the ray is inside at t0. */
static int
crossings(const sdr_pov_t *pv, cset_t mask, sdr_vec3_t o, sdr_vec3_t d, double t0, double t1,
          cross_t *out, int max, cset_t *start)
{
  const sdr_scene_t *s = pv->s;
  size_t i;
  int n = 0, k, m;
  *start = 0;
  for (i = 0; i < s->n_containers; i++) {
    double a[MAX_SPANS], b[MAX_SPANS];
    if (!((mask >> i) & 1u))
      continue;
    m = sdr_geom_object_spans(pv->g, s->containers[i].object, o, d, t0, t1, a, b, MAX_SPANS);
    for (k = 0; k < m; k++) {
      if (a[k] <= t0)
        *start |= (cset_t)1 << i;
      else if (n < max)
        out[n].t = a[k], out[n++].c = (int)i;
      if (b[k] < t1 && n < max)
        out[n].t = b[k], out[n++].c = (int)i;
    }
  }
  qsort(out, (size_t)n, sizeof *out, cmp_cross);
  return n;
}

/* The transmittance of the container media between p and the light (POV-Ray's shadow ray: the
 * media of each container is taken over the stretch that ends where the ray leaves or enters a
 * container, starting from the set the point lies in). */
static double
shadow_transmit(const sdr_pov_t *pv, sdr_vec3_t p, sdr_vec3_t w, double dist, cset_t set,
                rng_t *rng, double T[3])
{
  cross_t cr[MAX_CONTAINERS * MAX_SPANS * 2];
  cset_t ignored;
  double start = 0.0, Od[3] = {0, 0, 0};
  int n, i;
  T[0] = T[1] = T[2] = 1.0;
  if (!pv->shadowing || !(dist > 2.0 * SHADOW_TOL))
    return 1.0;
  n = crossings(pv, pv->shadowing, p, w, SHADOW_TOL, dist - SHADOW_TOL, cr,
                (int)(sizeof cr / sizeof cr[0]), &ignored);
  set &= pv->shadowing;
  for (i = 0; i < n; i++) {
    piece_t pc;
    double a = start, b = cr[i].t, po[3] = {p.x, p.y, p.z}, pd[3] = {w.x, w.y, w.z};
    if (piece_setup(&pc, pv, set) && clip_support(pv, set, po, pd, &a, &b)) {
      double Te[3], O[3];
      pc.o[0] = p.x + a * w.x, pc.o[1] = p.y + a * w.y, pc.o[2] = p.z + a * w.z;
      pc.d[0] = w.x, pc.d[1] = w.y, pc.d[2] = w.z;
      pc.depth = b - a;
      pc.shadow = 1;
      pc.rng = rng;
      piece_media(&pc, Te, O);
      Od[0] += O[0], Od[1] += O[1], Od[2] += O[2];
    }
    set ^= (cset_t)1 << cr[i].c;
    start = cr[i].t;
  }
  T[0] = exp(-Od[0]), T[1] = exp(-Od[1]), T[2] = exp(-Od[2]);
  return T[0];
}

long
sdr_pov_ray(const sdr_pov_t *pv, sdr_vec3_t o, sdr_vec3_t d, double t0, double t1, sdr_smoke_t *out)
{
  cross_t cr[MAX_CONTAINERS * MAX_SPANS * 2 + 1];
  cset_t set,
      all = pv->s->n_containers >= 64 ? ~(cset_t)0 : (((cset_t)1 << pv->s->n_containers) - 1);
  double C[3] = {0, 0, 0}, T[3] = {1, 1, 1}, start = t0;
  double seed[7] = {o.x, o.y, o.z, d.x, d.y, d.z, t1};
  long samples = 0;
  rng_t rng;
  int n, i, c;
  memset(out, 0, sizeof *out);
  if (!(t1 > t0) || !all || pv->disabled)
    return 0;
  rng_seed(&rng, seed, 7);
  n = crossings(pv, all, o, d, t0, t1, cr, (int)(sizeof cr / sizeof cr[0]) - 1, &set);
  cr[n].t = t1; /* the end of the last piece */
  cr[n].c = -1;
  for (i = 0; i <= n; i++) {
    piece_t pc;
    double a = start, b = cr[i].t, ro[3] = {o.x, o.y, o.z}, rd[3] = {d.x, d.y, d.z};
    if (cr[i].t > start && piece_setup(&pc, pv, set) && clip_support(pv, set, ro, rd, &a, &b)) {
      double Te[3], Od[3];
      pc.o[0] = o.x + a * d.x, pc.o[1] = o.y + a * d.y, pc.o[2] = o.z + a * d.z;
      pc.d[0] = d.x, pc.d[1] = d.y, pc.d[2] = d.z;
      pc.depth = b - a;
      pc.shadow = 0;
      pc.rng = &rng;
      piece_media(&pc, Te, Od);
      for (c = 0; c < 3; c++) {
        C[c] += T[c] * Te[c];
        T[c] *= exp(-Od[c]);
      }
      samples += pc.samples;
    }
    if (cr[i].c >= 0)
      set ^= (cset_t)1 << cr[i].c;
    start = cr[i].t > start ? cr[i].t : start;
  }
  out->color.r = C[0], out->color.g = C[1], out->color.b = C[2];
  out->opacity.r = 1.0 - T[0], out->opacity.g = 1.0 - T[1], out->opacity.b = 1.0 - T[2];
  return samples;
}

int
sdr_pov_surface_light(const sdr_pov_t *pv, size_t li, sdr_vec3_t p, sdr_vec3_t o, sdr_vec3_t d,
                      double t_hit, sdr_rgb_t *col, sdr_vec3_t *dir)
{
  const sdr_light_t *L = &pv->s->lights[li];
  double dist, a, T[3];
  double seed[6] = {p.x, p.y, p.z, (double)li, o.x, t_hit};
  rng_t rng;
  *dir = sdr_light_ray(L, p, &dist);
  a = sdr_light_attenuation(L, p, *dir, dist);
  col->r = L->color.r * a, col->g = L->color.g * a, col->b = L->color.b * a;
  if (fabs(col->r) < EPS && fabs(col->g) < EPS && fabs(col->b) < EPS)
    return 0;
  if (L->shadowless)
    return 1;
  if (sdr_geom_light_blocked(pv->g, li, &p))
    return 0;
  if (pv->shadowing && !pv->disabled) {
    cross_t cr[MAX_CONTAINERS * MAX_SPANS * 2];
    cset_t start, set = 0;
    int n, i;
    /* the containers the eye ray is inside when it reaches the surface */
    n = crossings(pv, pv->shadowing, o, d, 0.0, t_hit, cr, (int)(sizeof cr / sizeof cr[0]), &start);
    set = start;
    for (i = 0; i < n; i++)
      set ^= (cset_t)1 << cr[i].c;
    rng_seed(&rng, seed, 6);
    shadow_transmit(pv, p, *dir, dist, set, &rng, T);
    col->r *= T[0], col->g *= T[1], col->b *= T[2];
  }
  return !(fabs(col->r) < EPS && fabs(col->g) < EPS && fabs(col->b) < EPS);
}
