/* scene.c: defaults of the scene model and the affine transforms (see scene.h).
 *
 * A transform is p' = M p + c with its inverse kept beside it, so that the renderer never
 * inverts a matrix per ray and composition stays exact for the inverse as well.
 */
#include "scene.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

static sdr_vec3_t
vec3(double x, double y, double z)
{
  sdr_vec3_t v;
  v.x = x;
  v.y = y;
  v.z = z;
  return v;
}

static sdr_rgb_t
grey(double v)
{
  sdr_rgb_t c;
  c.r = c.g = c.b = v;
  return c;
}

static void
media_init(sdr_media_t *m)
{
  memset(m, 0, sizeof *m);
  m->integrator = SDR_INTEGRATOR_APPNOTE;
  m->density = 60.0;
  m->stepsize = 0.1;
  m->lightscale = 15.0;
  m->integstart = 0.0;
  m->integend = 1000.0;
  m->scatter = grey(1.0);
  m->use_noise = 1;
  m->octaves = 3;
  m->freq = 1.0;
  m->lacunarity = 2.0;
  m->gain = 0.5;
  m->smokevary = 1.0;
  sdr_xform_identity(&m->noise_xform);
  m->lit_octaves = 1;
  m->albedo = grey(1.0);
  m->phase = SDR_PHASE_ISOTROPIC;
}

void
sdr_scene_init(sdr_scene_t *s)
{
  memset(s, 0, sizeof *s);
  s->camera.location = vec3(0, 0, 0);
  s->camera.look_at = vec3(0, 0, 1);
  s->camera.right = vec3(1.33, 0, 0); /* POV-Ray 3.7: 1.33, not 4/3 */
  s->camera.up = vec3(0, 1, 0);
  s->camera.sky = vec3(0, 1, 0);
  s->camera.direction = vec3(0, 0, 1);
  s->camera.angle = 0.0;
  s->background = grey(0.0);
  s->ambient_light = grey(1.0);
  s->noise_generator = 2; /* POV-Ray 3.7's default (range-corrected noise) */
  media_init(&s->media);
  s->settings.width = 800;
  s->settings.height = 600;
  s->settings.rays_per_pixel = 9;
  s->settings.mode = SDR_MODE_ON_DEMAND;
  s->settings.passes = 1;
  s->settings.tolerance = SDR_DEFAULT_TOLERANCE;
  s->settings.threshold = 0.015;
  s->settings.min_rays = SDR_DEFAULT_MIN_RAYS;
  s->settings.max_rays = SDR_DEFAULT_MAX_RAYS;
  s->settings.budget = SDR_DEFAULT_BUDGET;
  s->settings.weight_color = 1.0;
  s->settings.weight_opacity = 1.0;
  s->settings.depth = SDR_DEFAULT_DEPTH;
  s->settings.cache_mb = 0.0;
  s->settings.cache_mb_set = 0;
  s->settings.threads = 0;
  s->settings.output_alpha = 0;
}

void
sdr_pov_media_init(sdr_pov_media_t *m)
{
  memset(m, 0, sizeof *m);
  m->type = SDR_SCATTER_ISOTROPIC;
  m->extinction = 1.0;
  m->method = 3;
  m->intervals = 1;
  m->min_samples = m->max_samples = 10;
  m->aa_level = 3;
  m->aa_threshold = 0.1;
  m->confidence = 0.9;
  m->variance = 1.0 / 128.0;
  m->ratio = 0.9;
}

void
sdr_density_init(sdr_density_t *d)
{
  memset(d, 0, sizeof *d);
  d->kind = SDR_PAT_PLAIN;
  d->color = grey(1.0);
  d->frequency = 1.0;
  d->exponent = 1.0;
  sdr_xform_identity(&d->xform);
  d->turb_octaves = 6;
  d->omega = 0.5;
  d->lambda = 2.0;
  d->octaves = 3;
  d->freq = 1.0;
  d->lacunarity = 2.0;
  d->gain = 0.5;
  d->smokevary = 1.0;
}

static int
is_grey(sdr_rgb_t c)
{
  return c.r == c.g && c.r == c.b;
}

int
sdr_scene_media_is_grey(const sdr_scene_t *s)
{
  const sdr_media_t *m = &s->media;
  size_t i, k;
  for (i = 0; i < s->n_lights; i++)
    if (s->lights[i].media_interaction && !is_grey(s->lights[i].color))
      return 0;
  if (m->integrator != SDR_INTEGRATOR_POV)
    return is_grey(m->scatter) && (m->integrator != SDR_INTEGRATOR_PHYSICAL || is_grey(m->albedo));
  for (i = 0; i < s->n_pov_media; i++) {
    const sdr_pov_media_t *pm = &s->pov_media[i];
    if (!is_grey(pm->absorption) || !is_grey(pm->emission) || !is_grey(pm->scattering))
      return 0;
    for (k = 0; k < pm->n_density; k++) {
      const sdr_density_t *d = &s->densities[pm->first_density + k];
      int j;
      if (d->kind == SDR_PAT_PLAIN && !is_grey(d->color))
        return 0;
      if (d->kind == SDR_PAT_BOZO && d->n_map == 0) /* POV-Ray's coloured default map */
        return 0;
      for (j = 0; j < d->n_map; j++)
        if (!is_grey(d->map[j].color))
          return 0;
    }
  }
  return 1;
}

void
sdr_scene_free(sdr_scene_t *s)
{
  size_t i;
  for (i = 0; i < s->n_grids; i++) { /* sdr_grid_free's work, without linking pattern.c */
    free(s->grids[i].data);
    free(s->grids[i].raw);
    free(s->grids[i].emission);
    free(s->grids[i].path);
    free(s->grids[i].names);
  }
  free(s->grids);
  free(s->warnings);
  free(s->containers);
  free(s->pov_media);
  free(s->densities);
  free(s->lights);
  free(s->objects);
  free(s->roots);
  free(s->children);
  free(s->path);
  sdr_scene_init(s);
}

/* ---- transforms ----------------------------------------------------------------------- */

static void
mat_identity(double m[3][3])
{
  int i, j;
  for (i = 0; i < 3; i++)
    for (j = 0; j < 3; j++)
      m[i][j] = i == j ? 1.0 : 0.0;
}

/* r := a * b on row-major 3x3 matrices given by their first element (flat pointers, because
 * C99 will not pass a double[3][3] where a const one is expected); r may alias neither. */
static void
mat_mul(double r[3][3], const double *a, const double *b)
{
  int i, j, k;
  for (i = 0; i < 3; i++)
    for (j = 0; j < 3; j++) {
      double s = 0.0;
      for (k = 0; k < 3; k++)
        s += a[i * 3 + k] * b[k * 3 + j];
      r[i][j] = s;
    }
}

static void
mat_apply(const double *m, const double v[3], double r[3])
{
  int i;
  for (i = 0; i < 3; i++)
    r[i] = m[i * 3] * v[0] + m[i * 3 + 1] * v[1] + m[i * 3 + 2] * v[2];
}

void
sdr_xform_identity(sdr_xform_t *t)
{
  mat_identity(t->m);
  mat_identity(t->inv_m);
  t->c[0] = t->c[1] = t->c[2] = 0.0;
  t->inv_c[0] = t->inv_c[1] = t->inv_c[2] = 0.0;
}

/* Composition "a, then b": M = Mb Ma, c = Mb ca + cb; the inverse runs the other way:
 * inv_M = inv_Ma inv_Mb, inv_c = inv_Ma inv_cb + inv_ca. Everything is read before written, so
 * b may be a copy of a. */
void
sdr_xform_then(sdr_xform_t *a, const sdr_xform_t *b)
{
  sdr_xform_t r;
  int i;
  mat_mul(r.m, &b->m[0][0], &a->m[0][0]);
  mat_apply(&b->m[0][0], a->c, r.c);
  for (i = 0; i < 3; i++)
    r.c[i] += b->c[i];
  mat_mul(r.inv_m, &a->inv_m[0][0], &b->inv_m[0][0]);
  mat_apply(&a->inv_m[0][0], b->inv_c, r.inv_c);
  for (i = 0; i < 3; i++)
    r.inv_c[i] += a->inv_c[i];
  *a = r;
}

void
sdr_xform_translate(sdr_xform_t *t, sdr_vec3_t v)
{
  sdr_xform_identity(t);
  t->c[0] = v.x;
  t->c[1] = v.y;
  t->c[2] = v.z;
  t->inv_c[0] = -v.x;
  t->inv_c[1] = -v.y;
  t->inv_c[2] = -v.z;
}

void
sdr_xform_scale(sdr_xform_t *t, sdr_vec3_t v)
{
  sdr_xform_identity(t);
  t->m[0][0] = v.x;
  t->m[1][1] = v.y;
  t->m[2][2] = v.z;
  t->inv_m[0][0] = 1.0 / v.x;
  t->inv_m[1][1] = 1.0 / v.y;
  t->inv_m[2][2] = 1.0 / v.z;
}

/* cos and sin of an angle in degrees, exact at multiples of 90 so that `rotate y*90` gives
 * clean matrices (and clean golden dumps) instead of 6e-17 residues. */
static void
cos_sin_deg(double deg, double *c, double *s)
{
  double q = deg / 90.0;
  if (q == floor(q) && fabs(q) < 1e15) {
    long k = (long)fmod(q, 4.0);
    if (k < 0)
      k += 4;
    *c = k == 0 ? 1.0 : k == 2 ? -1.0 : 0.0;
    *s = k == 1 ? 1.0 : k == 3 ? -1.0 : 0.0;
    return;
  }
  *c = cos(deg * (3.14159265358979323846 / 180.0));
  *s = sin(deg * (3.14159265358979323846 / 180.0));
}

/* A rotation about one axis (0 x, 1 y, 2 z). POV-Ray's matrices are the textbook ones
 * (rotate x*90 takes +y to +z, y*90 takes +x to -z, z*90 takes +x to +y, checked with POV-Ray
 * 3.7's vrotate); with the left-handed axes they turn clockwise when seen from the positive end
 * of the axis. The inverse of a rotation is its transpose. */
static void
axis_rotation(sdr_xform_t *t, int axis, double deg)
{
  double c, s;
  int i = (axis + 1) % 3, j = (axis + 2) % 3, a, b;
  cos_sin_deg(deg, &c, &s);
  sdr_xform_identity(t);
  t->m[i][i] = c;
  t->m[i][j] = -s;
  t->m[j][i] = s;
  t->m[j][j] = c;
  for (a = 0; a < 3; a++)
    for (b = 0; b < 3; b++)
      t->inv_m[a][b] = t->m[b][a];
}

void
sdr_xform_rotate(sdr_xform_t *t, sdr_vec3_t degrees)
{
  sdr_xform_t r;
  axis_rotation(t, 0, degrees.x);
  axis_rotation(&r, 1, degrees.y);
  sdr_xform_then(t, &r);
  axis_rotation(&r, 2, degrees.z);
  sdr_xform_then(t, &r);
}

static sdr_vec3_t
affine(const double m[3][3], const double c[3], sdr_vec3_t p)
{
  return vec3(m[0][0] * p.x + m[0][1] * p.y + m[0][2] * p.z + c[0],
              m[1][0] * p.x + m[1][1] * p.y + m[1][2] * p.z + c[1],
              m[2][0] * p.x + m[2][1] * p.y + m[2][2] * p.z + c[2]);
}

sdr_vec3_t
sdr_xform_point(const sdr_xform_t *t, sdr_vec3_t p)
{
  return affine(t->m, t->c, p);
}

sdr_vec3_t
sdr_xform_inv_point(const sdr_xform_t *t, sdr_vec3_t p)
{
  return affine(t->inv_m, t->inv_c, p);
}

sdr_vec3_t
sdr_xform_vector(const sdr_xform_t *t, sdr_vec3_t v)
{
  static const double zero[3] = {0.0, 0.0, 0.0};
  return affine(t->m, zero, v);
}

sdr_vec3_t
sdr_xform_inv_vector(const sdr_xform_t *t, sdr_vec3_t v)
{
  static const double zero[3] = {0.0, 0.0, 0.0};
  return affine(t->inv_m, zero, v);
}

/* Normals transform with the inverse transpose, so that they stay perpendicular to
 * transformed tangents. Not normalised: the caller normalises when it needs a unit normal. */
sdr_vec3_t
sdr_xform_normal(const sdr_xform_t *t, sdr_vec3_t n)
{
  const double(*w)[3] = t->inv_m;
  return vec3(w[0][0] * n.x + w[1][0] * n.y + w[2][0] * n.z,
              w[0][1] * n.x + w[1][1] * n.y + w[2][1] * n.z,
              w[0][2] * n.x + w[1][2] * n.y + w[2][2] * n.z);
}
