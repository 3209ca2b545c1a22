/* parse_media.c: media and density blocks, read once into both models (sdray's AppNote shader
 * and POV-Ray media) and decided at the block's end; interiors and density files.
 */
#include "parse_impl.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "vdb.h"

/* ---- media ------------------------------------------------------------------------------ */

/* A media { } block is read once into both models, and which one it is decided at its end:
 * `integrator appnote|physical|pov` says it; without it, a block that uses a keyword only the
 * AppNote shader has (stepsize, lightscale, `density F`, smokevary, ...) is the AppNote shader
 * (sdray's scenes before POV-Ray media), and any other block is POV-Ray media with POV-Ray's
 * meaning and defaults. Keywords only POV-Ray media has (absorption, method, density patterns,
 * ...) make the AppNote reading an error. */

/* The reading of one media block. */
typedef struct media_read {
  sdr_media_t lm;     /* the AppNote / physical reading */
  sdr_pov_media_t pm; /* the POV-Ray reading (densities: the store from pm.first_density) */
  int explicit_int;   /* integrator given */
  int has_pov, has_appnote;
  loc_t pov_at, appnote_at;
  int has_scattering, scat_type;
  loc_t scat_at, ext_at;
  double scat_ext;
  double jitter;
  int has_jitter;
  dens_read_t dens[16];
  int ndens;
} media_read_t;

static void
note_pov(int *has, loc_t *at, const loc_t *l)
{
  if (!*has) {
    *has = 1;
    *at = *l;
  }
}

static size_t
new_density(sdr_parser_t *p)
{
  if (sdr_grow(p, (void **)&p->pdens, &p->cappdens, p->npdens + 1, sizeof *p->pdens) != 0)
    return NO_INDEX;
  sdr_density_init(&p->pdens[p->npdens]);
  return p->npdens++;
}

/* The inverse of a transform: swap the two halves. O(1). */
void
sdr_xform_invert(sdr_xform_t *t)
{
  sdr_xform_t r;
  memcpy(r.m, t->inv_m, sizeof r.m);
  memcpy(r.c, t->inv_c, sizeof r.c);
  memcpy(r.inv_m, t->m, sizeof r.inv_m);
  memcpy(r.inv_c, t->c, sizeof r.inv_c);
  *t = r;
}

/* map -> ('color_map' | 'colour_map' | 'density_map') '{' { '[' float [','] colour ']' } '}' */
static void
parse_map(sdr_parser_t *p, sdr_density_t *d)
{
  loc_t kw = sdr_here(p), at;
  const char *what = sdr_token_kind_name(sdr_peek(p)->kind);
  sdr_consume(p);
  d->n_map = 0;
  if (!sdr_begin_block(p, what, &kw))
    return;
  while (!p->failed && !sdr_end_block(p)) {
    loc_t bl = sdr_here(p);
    double v, c[5];
    if (!sdr_expect(p, '[') || !sdr_open_block(p, ']', "[", &bl))
      return;
    at = sdr_here(p);
    {
      int saved = p->rel_ok;
      p->rel_ok = 0;
      v = sdr_parse_float(p);
      p->rel_ok = saved;
    }
    if (p->failed)
      return;
    if (d->n_map > 0 && v < d->map[d->n_map - 1].value) {
      sdr_perr(p, &at, "map entries must be in increasing order");
      return;
    }
    if (d->n_map == SDR_MAX_MAP) {
      sdr_perr(p, &at, "too many map entries (max %d)", SDR_MAX_MAP);
      return;
    }
    sdr_accept(p, ',');
    sdr_parse_color5(p, c);
    if (p->failed)
      return;
    d->map[d->n_map].value = v;
    d->map[d->n_map].color.r = c[0];
    d->map[d->n_map].color.g = c[1];
    d->map[d->n_map].color.b = c[2];
    d->n_map++;
    if (!p->failed && !sdr_end_block(p))
      sdr_perr_here(p, "expected ']'");
  }
  if (!p->failed && d->n_map == 0)
    sdr_perr(p, &kw, "'%s' needs at least one entry", what);
}

static int
is_pattern_keyword(int k)
{
  return k == SDR_KW_SPHERICAL || k == SDR_KW_BOXED || k == SDR_KW_CYLINDRICAL ||
         k == SDR_KW_PLANAR || k == SDR_KW_ONION || k == SDR_KW_GRADIENT || k == SDR_KW_BOZO ||
         k == SDR_KW_SPOTTED || k == SDR_KW_BUMPS || k == SDR_KW_GRANITE || k == SDR_KW_WRINKLES ||
         k == SDR_KW_DENTS || k == SDR_KW_DENSITY_FILE;
}

static size_t read_grid(sdr_parser_t *p, int vdb, const char *file, const char *grid,
                        const char *emission, const loc_t *at);

/* density_file -> 'density_file' ('df3' STRING | 'vdb' STRING ['grid' STRING]
 *                 ['emission_grid' STRING] ['unit'])   (paths relative to the scene file) */
static void
parse_density_file(sdr_parser_t *p, sdr_density_t *d)
{
  loc_t at = sdr_here(p), fl;
  char file[SDR_LEX_MAX_STRING + 1], grid[SDR_LEX_MAX_STRING + 1] = "density";
  char emis[SDR_LEX_MAX_STRING + 1] = "";
  int vdb = 0;
  sdr_consume(p);
  if (sdr_accept(p, SDR_KW_DF3)) {
    vdb = 0;
  } else if (sdr_peek(p)->kind == SDR_TOK_IDENT && strcmp(sdr_peek(p)->text, "vdb") == 0) {
    sdr_consume(p);
    vdb = 1;
  } else {
    sdr_perr_here(p, "expected 'df3' or 'vdb' after 'density_file'");
    return;
  }
  fl = sdr_here(p);
  if (sdr_peek(p)->kind != SDR_TOK_STRING) {
    sdr_perr_here(p, "expected a file name string");
    return;
  }
  strcpy(file, sdr_peek(p)->text);
  sdr_consume(p);
  if (vdb) {
    for (;;) {
      const sdr_token_t *t = sdr_peek(p);
      if (t->kind == SDR_TOK_IDENT && strcmp(t->text, "grid") == 0) {
        sdr_consume(p);
        if (sdr_peek(p)->kind != SDR_TOK_STRING) {
          sdr_perr_here(p, "expected a grid name string");
          return;
        }
        strcpy(grid, sdr_peek(p)->text);
        sdr_consume(p);
      } else if (t->kind == SDR_TOK_IDENT && strcmp(t->text, "emission_grid") == 0) {
        sdr_consume(p);
        if (sdr_peek(p)->kind != SDR_TOK_STRING) {
          sdr_perr_here(p, "expected a grid name string");
          return;
        }
        strcpy(emis, sdr_peek(p)->text);
        sdr_consume(p);
      } else if (t->kind == SDR_TOK_IDENT && strcmp(t->text, "unit") == 0) {
        sdr_consume(p);
        d->unit = 1;
      } else {
        break;
      }
    }
  }
  (void)at;
  d->kind = SDR_PAT_DENSITY_FILE;
  d->grid = read_grid(p, vdb, file, grid, emis[0] ? emis : NULL, &fl);
  if (!vdb)
    d->interpolate = 0; /* POV-Ray's default: no interpolation */
  else
    d->interpolate = 1;
}

/* density_block -> 'density' '{' [IDENT | pattern | colour] {density_item} '}'
 * pattern -> 'spherical' | 'boxed' | 'cylindrical' | 'planar' | 'onion' | 'gradient' vector
 *          | 'bozo' | 'spotted' | 'bumps' | 'granite' | 'wrinkles' | 'dents' | 'smoke'
 *          | density_file
 * density_item -> map | transform | 'turbulence' vector | 'octaves' int | 'omega' float
 *   | 'lambda' float | 'frequency' float | 'phase' float | 'noise_generator' int
 *   | ('ramp_wave' | 'sine_wave' | 'triangle_wave' | 'scallop_wave' | 'cubic_wave')
 *   | 'poly_wave' [float] | 'interpolate' int
 *   | 'freq' float | 'lacunarity' float | 'gain' float | 'smokevary' float | 'use_noise' bool
 * The transforms move the pattern (POV-Ray's pattern transforms; in the AppNote reading, the
 * noise). Read into the store (dr->idx). */
void
sdr_parse_density_block(sdr_parser_t *p, dens_read_t *dr, const loc_t *kw)
{
  sdr_density_t *d;
  size_t idx;
  memset(dr, 0, sizeof *dr);
  idx = new_density(p);
  if (idx == NO_INDEX)
    return;
  dr->idx = idx;
  if (!sdr_begin_block(p, "density", kw))
    return;
  /* the leading item: a declared density, a pattern, or a colour */
  {
    const sdr_token_t *t = sdr_peek(p);
    loc_t at = sdr_here(p);
    if (t->kind == SDR_TOK_IDENT && sdr_sym_find(p, t->text) &&
        sdr_sym_find(p, t->text)->val.type == VT_DENSITY) {
      p->pdens[idx] = p->pdens[sdr_sym_find(p, t->text)->val.obj];
      sdr_consume(p);
      note_pov(&dr->has_pov, &dr->pov_at, &at);
    } else if (t->kind == SDR_TOK_IDENT && strcmp(t->text, "smoke") == 0 &&
               sdr_sym_find(p, t->text) == NULL) {
      sdr_consume(p);
      p->pdens[idx].kind = SDR_PAT_SMOKE;
      note_pov(&dr->has_pov, &dr->pov_at, &at);
    } else if (is_pattern_keyword(t->kind)) {
      int k = t->kind;
      d = &p->pdens[idx];
      note_pov(&dr->has_pov, &dr->pov_at, &at);
      if (k == SDR_KW_DENSITY_FILE) {
        parse_density_file(p, d);
      } else {
        sdr_consume(p);
        d->kind = k == SDR_KW_SPHERICAL     ? SDR_PAT_SPHERICAL
                  : k == SDR_KW_BOXED       ? SDR_PAT_BOXED
                  : k == SDR_KW_CYLINDRICAL ? SDR_PAT_CYLINDRICAL
                  : k == SDR_KW_PLANAR      ? SDR_PAT_PLANAR
                  : k == SDR_KW_ONION       ? SDR_PAT_ONION
                  : k == SDR_KW_GRADIENT    ? SDR_PAT_GRADIENT
                  : k == SDR_KW_GRANITE     ? SDR_PAT_GRANITE
                  : k == SDR_KW_WRINKLES    ? SDR_PAT_WRINKLES
                  : k == SDR_KW_DENTS       ? SDR_PAT_DENTS
                                            : SDR_PAT_BOZO;
        if (k == SDR_KW_GRADIENT)
          d->gradient = sdr_parse_vector(p);
        /* the same noise as bozo, but POV-Ray's grey default map */
        if (k == SDR_KW_SPOTTED || k == SDR_KW_BUMPS)
          d->kind = SDR_PAT_SPOTTED;
      }
    } else if (sdr_starts_expression(p) && t->kind != SDR_TOK_IDENT) {
      double c[5];
      sdr_parse_color5(p, c);
      d = &p->pdens[idx];
      d->kind = SDR_PAT_PLAIN;
      d->color.r = c[0], d->color.g = c[1], d->color.b = c[2];
      note_pov(&dr->has_pov, &dr->pov_at, &at);
    } else if (t->kind == SDR_TOK_IDENT && sdr_sym_find(p, t->text) &&
               (sdr_sym_find(p, t->text)->val.type == VT_COLOR ||
                sdr_sym_find(p, t->text)->val.type == VT_FLOAT ||
                sdr_sym_find(p, t->text)->val.type == VT_VECTOR)) {
      double c[5];
      sdr_parse_color5(p, c);
      d = &p->pdens[idx];
      d->kind = SDR_PAT_PLAIN;
      d->color.r = c[0], d->color.g = c[1], d->color.b = c[2];
      note_pov(&dr->has_pov, &dr->pov_at, &at);
    }
  }
  while (!p->failed && !sdr_end_block(p)) {
    sdr_xform_t t;
    int k = sdr_peek(p)->kind;
    loc_t at = sdr_here(p);
    d = &p->pdens[idx];
    if (sdr_parse_transform(p, &t, NULL, NULL)) {
      if (!p->failed) {
        sdr_xform_then(&p->pdens[idx].xform, &t);
        dr->has_xform = 1;
      }
      continue;
    }
    switch (k) {
    case SDR_KW_COLOR_MAP:
    case SDR_KW_COLOUR_MAP:
    case SDR_KW_DENSITY_MAP:
      note_pov(&dr->has_pov, &dr->pov_at, &at);
      parse_map(p, d);
      break;
    case SDR_KW_TURBULENCE:
      sdr_consume(p);
      note_pov(&dr->has_pov, &dr->pov_at, &at);
      d->turb = sdr_parse_vector(p);
      d->has_turb = 1;
      break;
    case SDR_KW_OCTAVES:
      sdr_consume(p);
      dr->octaves = (int)sdr_parse_int(p, "octaves", 1, 16);
      dr->has_octaves = 1;
      break;
    case SDR_KW_OMEGA:
    case SDR_KW_GAIN:
      sdr_consume(p);
      dr->omega = sdr_parse_positive(p, k == SDR_KW_OMEGA ? "omega" : "gain");
      dr->has_omega = 1;
      if (k == SDR_KW_GAIN)
        note_pov(&dr->has_appnote, &dr->appnote_at, &at);
      break;
    case SDR_KW_LAMBDA:
    case SDR_KW_LACUNARITY:
      sdr_consume(p);
      dr->lambda = sdr_parse_positive(p, k == SDR_KW_LAMBDA ? "lambda" : "lacunarity");
      dr->has_lambda = 1;
      if (k == SDR_KW_LACUNARITY)
        note_pov(&dr->has_appnote, &dr->appnote_at, &at);
      break;
    case SDR_KW_FREQUENCY:
    case SDR_KW_FREQ:
      sdr_consume(p);
      dr->frequency = sdr_parse_float(p);
      dr->has_frequency = 1;
      if (k == SDR_KW_FREQ)
        note_pov(&dr->has_appnote, &dr->appnote_at, &at);
      break;
    case SDR_KW_SMOKEVARY:
      sdr_consume(p);
      dr->smokevary = sdr_parse_nonneg(p, "smokevary");
      dr->has_smokevary = 1;
      if (d->kind != SDR_PAT_SMOKE)
        note_pov(&dr->has_appnote, &dr->appnote_at, &at);
      break;
    case SDR_KW_USE_NOISE:
      sdr_consume(p);
      dr->use_noise = sdr_parse_bool_opt(p);
      dr->has_use_noise = 1;
      note_pov(&dr->has_appnote, &dr->appnote_at, &at);
      break;
    case SDR_KW_PHASE:
      sdr_consume(p);
      note_pov(&dr->has_pov, &dr->pov_at, &at);
      d->phase = sdr_parse_float(p);
      break;
    case SDR_KW_NOISE_GENERATOR:
      sdr_consume(p);
      note_pov(&dr->has_pov, &dr->pov_at, &at);
      d->noise_generator = (int)sdr_parse_int(p, "noise_generator", 1, 3);
      break;
    case SDR_KW_RAMP_WAVE:
    case SDR_KW_SINE_WAVE:
    case SDR_KW_TRIANGLE_WAVE:
    case SDR_KW_SCALLOP_WAVE:
    case SDR_KW_CUBIC_WAVE:
    case SDR_KW_POLY_WAVE:
      sdr_consume(p);
      note_pov(&dr->has_pov, &dr->pov_at, &at);
      d->wave = k == SDR_KW_RAMP_WAVE       ? SDR_WAVE_RAMP
                : k == SDR_KW_SINE_WAVE     ? SDR_WAVE_SINE
                : k == SDR_KW_TRIANGLE_WAVE ? SDR_WAVE_TRIANGLE
                : k == SDR_KW_SCALLOP_WAVE  ? SDR_WAVE_SCALLOP
                : k == SDR_KW_CUBIC_WAVE    ? SDR_WAVE_CUBIC
                                            : SDR_WAVE_POLY;
      if (k == SDR_KW_POLY_WAVE && sdr_starts_expression(p))
        p->pdens[idx].exponent = sdr_parse_float(p);
      break;
    case SDR_KW_INTERPOLATE:
      sdr_consume(p);
      note_pov(&dr->has_pov, &dr->pov_at, &at);
      if (d->kind != SDR_PAT_DENSITY_FILE) {
        sdr_perr(p, &at, "'interpolate' needs a 'density_file' pattern");
        break;
      }
      d->interpolate = (int)sdr_parse_int(p, "interpolate", 0, 2);
      break;
    default: sdr_bad_item(p, "density"); break;
    }
  }
}

/* The density blocks of a media in the POV-Ray reading: octaves, omega and lambda are the
 * turbulence's (the smoke pattern's fBm for `smoke`), frequency the pattern's. */
void
sdr_density_as_pov(sdr_parser_t *p, const dens_read_t *dr)
{
  sdr_density_t *d = &p->pdens[dr->idx];
  if (d->kind == SDR_PAT_SMOKE) {
    if (dr->has_octaves)
      d->octaves = dr->octaves;
    if (dr->has_lambda)
      d->lacunarity = dr->lambda;
    if (dr->has_omega)
      d->gain = dr->omega;
    if (dr->has_frequency)
      d->freq = dr->frequency;
    if (dr->has_smokevary)
      d->smokevary = dr->smokevary;
    return;
  }
  if (dr->has_octaves)
    d->turb_octaves = dr->octaves;
  if (dr->has_lambda)
    d->lambda = dr->lambda;
  if (dr->has_omega)
    d->omega = dr->omega;
  if (dr->has_frequency)
    d->frequency = dr->frequency;
  if ((d->noise_generator == 1 || d->noise_generator == 2 ||
       (d->noise_generator == 0 && p->scene->noise_generator != 3)) &&
      (d->kind == SDR_PAT_BOZO || d->kind == SDR_PAT_SPOTTED || d->kind == SDR_PAT_GRANITE ||
       d->kind == SDR_PAT_WRINKLES || d->kind == SDR_PAT_DENTS) &&
      !p->warned_noise_gen) {
    p->warned_noise_gen = 1;
    sdr_pwarn(p, dr->pov_at.file, dr->pov_at.line,
              "noise_generator 1 and 2 (POV-Ray's default is 2) draw on a table of random numbers "
              "sdray does not have: sdray evaluates this pattern with noise_generator 3 (POV-Ray's "
              "Perlin noise); write noise_generator 3 for POV-Ray's own values");
  }
}

/* The density blocks of a media in the AppNote reading: the noise parameters and transform. */
static void
density_as_appnote(sdr_parser_t *p, const dens_read_t *dr, sdr_media_t *m)
{
  if (dr->has_octaves)
    m->octaves = dr->octaves;
  if (dr->has_frequency) {
    if (!(dr->frequency > 0.0)) {
      sdr_perr(p, &dr->appnote_at, "'freq' must be > 0");
      return;
    }
    m->freq = dr->frequency;
  }
  if (dr->has_lambda)
    m->lacunarity = dr->lambda;
  if (dr->has_omega)
    m->gain = dr->omega;
  if (dr->has_smokevary)
    m->smokevary = dr->smokevary;
  if (dr->has_use_noise)
    m->use_noise = dr->use_noise;
  if (dr->has_xform) {
    /* compose the pattern -> world maps in order; the scene keeps world -> noise */
    sdr_xform_invert(&m->noise_xform);
    sdr_xform_then(&m->noise_xform, &p->pdens[dr->idx].xform);
    sdr_xform_invert(&m->noise_xform);
    m->has_noise_xform = 1;
  }
}

void
sdr_check_rgb_range(sdr_parser_t *p, sdr_rgb_t c, const char *what, double hi, const loc_t *at)
{
  if (p->failed)
    return;
  if (!(c.r >= 0 && c.g >= 0 && c.b >= 0 && c.r <= hi && c.g <= hi && c.b <= hi)) {
    if (hi > 1.0)
      sdr_perr(p, at, "'%s' components must be >= 0", what);
    else
      sdr_perr(p, at, "'%s' components must be in 0..1", what);
  }
}

/* scattering -> 'scattering' '{' int [','] colour {'eccentricity' float | 'extinction' float}
 * '}'   (type 1 isotropic, 2 Mie hazy, 3 Mie murky, 4 Rayleigh, 5 Henyey-Greenstein) */
static void
parse_scattering(sdr_parser_t *p, media_read_t *mr)
{
  loc_t kw = sdr_here(p), at;
  double type;
  sdr_consume(p);
  if (!sdr_begin_block(p, "scattering", &kw))
    return;
  at = sdr_here(p);
  type = sdr_parse_float(p);
  if (p->failed)
    return;
  if (type != floor(type) || type < 1.0 || type > 5.0) {
    sdr_perr(p, &at,
             "scattering type must be 1 (isotropic), 2 (Mie hazy), 3 (Mie murky), "
             "4 (Rayleigh) or 5 (Henyey-Greenstein)");
    return;
  }
  mr->has_scattering = 1;
  mr->scat_at = at;
  mr->scat_type = (int)type;
  mr->pm.type = (sdr_scatter_type_t)(int)type;
  sdr_accept(p, ',');
  {
    loc_t cl = sdr_here(p);
    mr->pm.scattering = sdr_parse_rgb(p);
    sdr_check_rgb_range(p, mr->pm.scattering, "scattering", HUGE_VAL, &cl);
  }
  while (!p->failed && !sdr_end_block(p)) {
    if (sdr_peek(p)->kind == SDR_KW_ECCENTRICITY) {
      if (mr->scat_type != 5) {
        sdr_perr_here(p, "'eccentricity' needs scattering type 5 (Henyey-Greenstein)");
        return;
      }
      sdr_consume(p);
      at = sdr_here(p);
      mr->pm.eccentricity = sdr_parse_float(p);
      if (!p->failed && !(mr->pm.eccentricity > -1.0 && mr->pm.eccentricity < 1.0))
        sdr_perr(p, &at, "'%s' must be between -1 and 1 (exclusive)", "eccentricity");
    } else if (sdr_accept(p, SDR_KW_EXTINCTION)) {
      mr->ext_at = sdr_here(p);
      mr->pm.extinction = sdr_parse_nonneg(p, "extinction");
    } else {
      sdr_bad_item(p, "scattering");
    }
  }
}

/* The media's numbers together, once the scene is whole (box, lights): each value alone may be
 * finite and still overflow inside the shader, which would give NaN pixels, or lose the
 * noise's fractional part (integer lattice cells past 2^52), which would give a noise that is 0
 * everywhere. Reported at the media keyword, naming the parameters. */
void
sdr_check_media_numbers(sdr_parser_t *p)
{
  const sdr_media_t *m = &p->scene->media;
  const sdr_scene_t *s = p->scene;
  const double two52 = 4503599627370496.0;
  double ext = 0.0, amp = 0.0, g = 1.0, lights = 0.0, scat, diag, bound, phase = 1.0;
  int i, o;
  if (p->failed || !m->present)
    return;
  if (m->use_noise) {
    /* the noise coordinates of the box's corners (the world -> noise map is affine) */
    for (i = 0; i < 8; i++) {
      sdr_vec3_t c, q;
      c.x = (i & 1) ? m->box_max.x : m->box_min.x;
      c.y = (i & 2) ? m->box_max.y : m->box_min.y;
      c.z = (i & 4) ? m->box_max.z : m->box_min.z;
      q = m->has_noise_xform ? sdr_xform_point(&m->noise_xform, c) : c;
      if (!(fabs(q.x) <= ext))
        ext = fabs(q.x);
      if (!(fabs(q.y) <= ext))
        ext = fabs(q.y);
      if (!(fabs(q.z) <= ext))
        ext = fabs(q.z);
    }
    ext *= m->freq * fmax(1.0, pow(m->lacunarity, m->octaves - 1));
    if (!(ext <= two52)) {
      sdr_perr(p, &p->media_at,
               "the noise is too fine for the media box: its coordinates reach %g "
               "(at most 2^52 = %g, past which the noise has no fractional part); lower "
               "'frequency' or 'lacunarity', or the density block's scale",
               ext, two52);
      return;
    }
    for (o = 0; o < m->octaves; o++, g *= m->gain)
      amp += g;
    if (!(amp * m->smokevary * 4.0 < HUGE_VAL)) {
      sdr_perr(p, &p->media_at,
               "'gain' %g over %d octaves (times 'smokevary' %g) overflows: the "
               "noise sum is not a finite number",
               m->gain, m->octaves, m->smokevary);
      return;
    }
  }
  for (i = 0; i < (int)s->n_lights; i++)
    if (s->lights[i].media_interaction)
      lights +=
          fabs(s->lights[i].color.r) + fabs(s->lights[i].color.g) + fabs(s->lights[i].color.b);
  scat = fmax(m->scatter.r, fmax(m->scatter.g, m->scatter.b));
  diag = sqrt((m->box_max.x - m->box_min.x) * (m->box_max.x - m->box_min.x) +
              (m->box_max.y - m->box_min.y) * (m->box_max.y - m->box_min.y) +
              (m->box_max.z - m->box_min.z) * (m->box_max.z - m->box_min.z));
  /* a generous bound on every intermediate of both integrators: extinction per step, light
   * gathered per step, summed over the steps of the longest segment, phase functions included */
  if (m->integrator == SDR_INTEGRATOR_PHYSICAL && m->phase == SDR_PHASE_HG)
    phase = (1.0 + fabs(m->hg_g)) / ((1.0 - fabs(m->hg_g)) * (1.0 - fabs(m->hg_g))); /* its peak */
  bound = phase * m->density * fmax(1.0, scat) * fmax(1.0, lights) * fmax(1.0, m->lightscale) *
          fmax(1.0, diag) * fmax(1.0, m->stepsize) * fmax(1.0, diag / m->stepsize) * 1e16;
  if (!(bound < HUGE_VAL))
    sdr_perr(p, &p->media_at,
             "the media's numbers overflow together (density %g, scatter %g, "
             "lights %g, lightscale %g, box diagonal %g, stepsize %g): the smoke would not be a "
             "finite number",
             m->density, scat, lights, m->lightscale, diag, m->stepsize);
}

/* Settle the reading of a media block: the AppNote / physical model into lm, or POV-Ray media
 * (returns 1). Reports the keywords the chosen model does not have. */
static int
media_decide(sdr_parser_t *p, media_read_t *mr, const loc_t *kw)
{
  int i, pov;
  if (mr->explicit_int)
    pov = mr->lm.integrator == SDR_INTEGRATOR_POV;
  else
    pov = !mr->has_appnote;
  for (i = 0; i < mr->ndens; i++) {
    if (pov && mr->dens[i].has_appnote && !mr->explicit_int)
      pov = 0;
  }
  if (!pov) {
    if (mr->lm.integrator == SDR_INTEGRATOR_POV)
      mr->lm.integrator = SDR_INTEGRATOR_APPNOTE;
    if (mr->has_pov) {
      sdr_perr(p, &mr->pov_at,
               "this is POV-Ray media, but the block also uses the AppNote "
               "shader's keywords (from line %d): write 'integrator pov' and drop "
               "them, or drop this one",
               mr->appnote_at.line ? mr->appnote_at.line : kw->line);
      return 0;
    }
    for (i = 0; i < mr->ndens; i++) {
      if (mr->dens[i].has_pov) {
        sdr_perr(p, &mr->dens[i].pov_at,
                 "density patterns, maps and turbulence need POV-Ray media "
                 "(the AppNote shader's density block takes the noise "
                 "items only)");
        return 0;
      }
      density_as_appnote(p, &mr->dens[i], &mr->lm);
    }
    if (mr->has_scattering) {
      if (mr->scat_type != 1 && mr->scat_type != 5) {
        sdr_perr(p, &mr->scat_at,
                 "the AppNote shader takes scattering type 1 (isotropic) or 5 "
                 "(Henyey-Greenstein) only");
        return 0;
      }
      if (mr->pm.extinction != 1.0) {
        sdr_perr(p, &mr->ext_at,
                 "only 'extinction 1' is supported (the AppNote extinction is "
                 "'density')");
        return 0;
      }
      mr->lm.phase = mr->scat_type == 1 ? SDR_PHASE_ISOTROPIC : SDR_PHASE_HG;
      mr->lm.hg_g = mr->pm.eccentricity;
      mr->lm.scatter = mr->pm.scattering;
    }
    if (mr->has_jitter)
      mr->lm.jitter = sdr_truth(mr->jitter);
    if (!p->failed && !(mr->lm.integend > mr->lm.integstart))
      sdr_perr(p, kw, "'integend' must be greater than 'integstart'");
    return 0;
  }
  if (mr->has_appnote) {
    sdr_perr(p, &mr->appnote_at,
             "this keyword belongs to sdray's AppNote shader, not to POV-Ray "
             "media (write 'integrator appnote' to use the shader)");
    return 0;
  }
  for (i = 0; i < mr->ndens; i++) {
    if (mr->dens[i].has_appnote) {
      sdr_perr(p, &mr->dens[i].appnote_at,
               "this keyword belongs to sdray's AppNote shader, not to "
               "POV-Ray media (write 'integrator appnote' to use the "
               "shader)");
      return 0;
    }
    sdr_density_as_pov(p, &mr->dens[i]);
  }
  if (mr->has_jitter)
    mr->pm.jitter = mr->jitter;
  mr->pm.n_density = (size_t)mr->ndens;
  return 1;
}

/* media -> 'media' '{' [IDENT] {media_item} '}'
 * media_item (POV-Ray) -> 'absorption' colour | 'emission' colour | scattering
 *   | 'method' int | 'intervals' int | 'samples' int [',' int] | 'aa_level' int
 *   | 'aa_threshold' float | 'jitter' float | 'confidence' float | 'variance' float
 *   | 'ratio' float | density_block | transform | 'stepsize' float (with integrator pov)
 * media_item (AppNote) -> 'density' float | 'stepsize' float | 'lightscale' float
 *   | 'integstart' float | 'integend' float | 'scatter' colour | noise_item
 *   | 'lit_octaves' bool | 'step_invariant' bool | 'jitter' bool | 'seed' int | 'albedo' colour
 *   | 'phase' ('isotropic' | 'hg' float) | 'self_shadow' bool | scattering | density_block
 * 'integrator' ('appnote' | 'physical' | 'pov') chooses (see above).
 * Returns 1 and sets *pov_idx (the media store) for POV-Ray media, 0 for the AppNote reading
 * (written to the scene), -1 after an error. */
int
sdr_parse_media(sdr_parser_t *p, size_t *pov_idx)
{
  static const char *const integrators[] = {"appnote", "physical", "pov"};
  static const char *const phases[] = {"isotropic", "hg"};
  media_read_t *mr = calloc(1, sizeof *mr);
  loc_t kw = sdr_here(p), at;
  size_t first_density = p->npdens;
  int rc = -1;
  if (!mr) {
    sdr_perr_here(p, "out of memory");
    return -1;
  }
  mr->lm = p->scene->media;
  sdr_pov_media_init(&mr->pm);
  mr->pm.line = kw.line;
  sdr_consume(p);
  if (!sdr_begin_block(p, "media", &kw))
    goto done;
  /* media { M ... }: start from a declared (POV-Ray) media */
  if (sdr_peek(p)->kind == SDR_TOK_IDENT && sdr_sym_find(p, sdr_peek(p)->text) &&
      sdr_sym_find(p, sdr_peek(p)->text)->val.type == VT_MEDIA) {
    const sdr_pov_media_t *src = &p->pmed[sdr_sym_find(p, sdr_peek(p)->text)->val.obj];
    size_t k;
    at = sdr_here(p);
    mr->pm = *src;
    mr->pm.line = kw.line;
    for (k = 0; k < src->n_density && !p->failed; k++) {
      size_t d = new_density(p);
      if (d == NO_INDEX)
        goto done;
      p->pdens[d] = p->pdens[src->first_density + k];
      if (mr->ndens < 16) {
        memset(&mr->dens[mr->ndens], 0, sizeof mr->dens[0]);
        mr->dens[mr->ndens].idx = d;
        mr->ndens++;
      }
    }
    mr->explicit_int = 1;
    mr->lm.integrator = SDR_INTEGRATOR_POV;
    note_pov(&mr->has_pov, &mr->pov_at, &at);
    sdr_consume(p);
  }
  while (!p->failed && !sdr_end_block(p)) {
    int k = sdr_peek(p)->kind;
    sdr_xform_t t;
    at = sdr_here(p);
    if (sdr_parse_transform(p, &t, NULL, NULL)) {
      /* POV-Ray: a transform in media moves the density blocks read so far */
      int i;
      note_pov(&mr->has_pov, &mr->pov_at, &at);
      for (i = 0; i < mr->ndens && !p->failed; i++)
        sdr_xform_then(&p->pdens[mr->dens[i].idx].xform, &t);
      continue;
    }
    switch (k) {
    case SDR_KW_SCATTERING: parse_scattering(p, mr); continue;
    case SDR_KW_DENSITY:
      sdr_consume(p);
      if (sdr_peek(p)->kind == '{') {
        if (mr->ndens == 16) {
          sdr_perr(p, &at, "too many density blocks in one media (max 16)");
          goto done;
        }
        sdr_parse_density_block(p, &mr->dens[mr->ndens], &at);
        mr->ndens++;
      } else {
        note_pov(&mr->has_appnote, &mr->appnote_at, &at);
        mr->lm.density = sdr_parse_nonneg(p, "density");
      }
      continue;
    case SDR_KW_JITTER:
      sdr_consume(p);
      mr->has_jitter = 1;
      mr->jitter = sdr_starts_expression(p) ? sdr_parse_float(p) : 1.0;
      continue;
    case SDR_KW_INTEGRATOR:
      sdr_consume(p);
      mr->lm.integrator =
          (sdr_integrator_t)sdr_parse_name(p, integrators, 3, "'appnote', 'physical' or 'pov'");
      mr->explicit_int = 1;
      continue;
    case SDR_KW_STEPSIZE:
      sdr_consume(p);
      if (mr->explicit_int && mr->lm.integrator == SDR_INTEGRATOR_POV) {
        mr->pm.stepsize = sdr_parse_positive(p, "stepsize");
      } else {
        note_pov(&mr->has_appnote, &mr->appnote_at, &at);
        mr->lm.stepsize = sdr_parse_positive(p, "stepsize");
        mr->pm.stepsize = mr->lm.stepsize;
      }
      continue;
    default: break;
    }
    /* POV-Ray media items */
    if (k == SDR_KW_ABSORPTION || k == SDR_KW_EMISSION || k == SDR_KW_METHOD ||
        k == SDR_KW_INTERVALS || k == SDR_KW_SAMPLES || k == SDR_KW_AA_LEVEL ||
        k == SDR_KW_AA_THRESHOLD || k == SDR_KW_CONFIDENCE || k == SDR_KW_VARIANCE ||
        k == SDR_KW_RATIO) {
      note_pov(&mr->has_pov, &mr->pov_at, &at);
      sdr_consume(p);
      at = sdr_here(p);
      switch (k) {
      case SDR_KW_ABSORPTION:
        mr->pm.absorption = sdr_parse_rgb(p);
        sdr_check_rgb_range(p, mr->pm.absorption, "absorption", HUGE_VAL, &at);
        break;
      case SDR_KW_EMISSION:
        mr->pm.emission = sdr_parse_rgb(p);
        sdr_check_rgb_range(p, mr->pm.emission, "emission", HUGE_VAL, &at);
        break;
      case SDR_KW_METHOD: mr->pm.method = (int)sdr_parse_int(p, "method", 1, 3); break;
      case SDR_KW_INTERVALS:
        mr->pm.intervals = (int)sdr_parse_int(p, "intervals", 1, 1000000);
        break;
      case SDR_KW_SAMPLES:
        mr->pm.min_samples = (int)sdr_parse_int(p, "samples", 1, 100000);
        mr->pm.max_samples = mr->pm.min_samples;
        if (!p->failed && sdr_accept(p, ',')) {
          loc_t ml = sdr_here(p);
          mr->pm.max_samples = (int)sdr_parse_int(p, "samples", 1, 100000);
          if (!p->failed && mr->pm.max_samples < mr->pm.min_samples)
            sdr_perr(p, &ml, "the maximum number of samples must not be below the minimum");
        }
        break;
      case SDR_KW_AA_LEVEL: mr->pm.aa_level = (int)sdr_parse_int(p, "aa_level", 1, 16); break;
      case SDR_KW_AA_THRESHOLD: mr->pm.aa_threshold = sdr_parse_positive(p, "aa_threshold"); break;
      case SDR_KW_CONFIDENCE:
        mr->pm.confidence = sdr_parse_float(p);
        if (!p->failed && !(mr->pm.confidence > 0.0 && mr->pm.confidence < 1.0))
          sdr_perr(p, &at, "'confidence' must be between 0 and 1 (exclusive)");
        break;
      case SDR_KW_VARIANCE: mr->pm.variance = sdr_parse_positive(p, "variance"); break;
      default:
        mr->pm.ratio = sdr_parse_float(p);
        if (!p->failed && !(mr->pm.ratio > 0.0 && mr->pm.ratio < 1.0))
          sdr_perr(p, &at, "'ratio' must be between 0 and 1 (exclusive)");
        break;
      }
      continue;
    }
    /* AppNote items */
    if (k == SDR_KW_LIGHTSCALE || k == SDR_KW_INTEGSTART || k == SDR_KW_INTEGEND ||
        k == SDR_KW_SCATTER || k == SDR_KW_LIT_OCTAVES || k == SDR_KW_STEP_INVARIANT ||
        k == SDR_KW_SEED || k == SDR_KW_ALBEDO || k == SDR_KW_PHASE || k == SDR_KW_SELF_SHADOW ||
        k == SDR_KW_OCTAVES || k == SDR_KW_FREQ || k == SDR_KW_FREQUENCY ||
        k == SDR_KW_LACUNARITY || k == SDR_KW_LAMBDA || k == SDR_KW_GAIN || k == SDR_KW_OMEGA ||
        k == SDR_KW_SMOKEVARY || k == SDR_KW_USE_NOISE) {
      sdr_media_t *m = &mr->lm;
      note_pov(&mr->has_appnote, &mr->appnote_at, &at);
      sdr_consume(p);
      at = sdr_here(p);
      switch (k) {
      case SDR_KW_OCTAVES: m->octaves = (int)sdr_parse_int(p, "octaves", 1, 16); break;
      case SDR_KW_FREQ:
      case SDR_KW_FREQUENCY: m->freq = sdr_parse_positive(p, "freq"); break;
      case SDR_KW_LACUNARITY:
      case SDR_KW_LAMBDA: m->lacunarity = sdr_parse_positive(p, "lacunarity"); break;
      case SDR_KW_GAIN:
      case SDR_KW_OMEGA: m->gain = sdr_parse_positive(p, "gain"); break;
      case SDR_KW_SMOKEVARY: m->smokevary = sdr_parse_nonneg(p, "smokevary"); break;
      case SDR_KW_USE_NOISE: m->use_noise = sdr_parse_bool_opt(p); break;
      case SDR_KW_LIGHTSCALE: m->lightscale = sdr_parse_nonneg(p, "lightscale"); break;
      case SDR_KW_INTEGSTART: m->integstart = sdr_parse_nonneg(p, "integstart"); break;
      case SDR_KW_INTEGEND: m->integend = sdr_parse_positive(p, "integend"); break;
      case SDR_KW_SCATTER:
        m->scatter = sdr_parse_rgb(p);
        sdr_check_rgb_range(p, m->scatter, "scatter", HUGE_VAL, &at);
        break;
      case SDR_KW_LIT_OCTAVES: m->lit_octaves = sdr_parse_bool_opt(p); break;
      case SDR_KW_STEP_INVARIANT: m->step_invariant = sdr_parse_bool_opt(p); break;
      case SDR_KW_SEED: m->seed = (unsigned)sdr_parse_int(p, "seed", 0, 4294967295.0); break;
      case SDR_KW_ALBEDO:
        m->albedo = sdr_parse_rgb(p);
        sdr_check_rgb_range(p, m->albedo, "albedo", 1.0, &at);
        break;
      case SDR_KW_PHASE:
        m->phase = (sdr_phase_t)sdr_parse_name(p, phases, 2, "'isotropic' or 'hg'");
        m->hg_g = 0.0;
        if (!p->failed && m->phase == SDR_PHASE_HG) {
          at = sdr_here(p);
          m->hg_g = sdr_parse_float(p);
          if (!p->failed && !(m->hg_g > -1.0 && m->hg_g < 1.0))
            sdr_perr(p, &at, "'%s' must be between -1 and 1 (exclusive)", "hg");
        }
        break;
      default: m->self_shadow = sdr_parse_bool_opt(p); break;
      }
      continue;
    }
    if (k == SDR_TOK_IDENT && strcmp(sdr_peek(p)->text, "collect") == 0) {
      sdr_consume(p); /* photons: sdray has none */
      if (sdr_starts_expression(p))
        sdr_parse_float(p);
      continue;
    }
    sdr_bad_item(p, "media");
  }
  if (p->failed)
    goto done;
  mr->pm.first_density = first_density;
  rc = media_decide(p, mr, &kw);
  if (p->failed) {
    rc = -1;
    goto done;
  }
  if (rc == 1) {
    if (sdr_grow(p, (void **)&p->pmed, &p->cappmed, p->npmed + 1, sizeof *p->pmed) != 0) {
      rc = -1;
      goto done;
    }
    /* the media's densities are contiguous in the store from first_density; a declared media
     * copied above and the blocks read here all are */
    mr->pm.first_density = mr->ndens ? mr->dens[0].idx : p->npdens;
    p->pmed[p->npmed] = mr->pm;
    *pov_idx = p->npmed++;
  } else {
    p->scene->media = mr->lm;
    p->npdens = first_density; /* the AppNote reading keeps no density blocks */
  }
done:
  free(mr);
  return rc;
}

/* interior -> 'interior' '{' {media | 'ior' float} '}' */
void
sdr_parse_interior(sdr_parser_t *p, objctx_t *c)
{
  loc_t kw = sdr_here(p);
  pobj_t *po;
  sdr_consume(p);
  if (!sdr_begin_block(p, "interior", &kw))
    return;
  while (!p->failed && !sdr_end_block(p)) {
    if (sdr_peek(p)->kind == SDR_KW_MEDIA) {
      loc_t ml = sdr_here(p);
      size_t pi = 0;
      int r = sdr_parse_media(p, &pi);
      if (r < 0)
        return;
      po = &p->objs[c->idx];
      if (r == 0) { /* the AppNote / physical media: one box, as before */
        if (p->media_line) {
          sdr_perr(p, &ml, "only one media volume is supported (the first is at line %d)",
                   p->media_line);
          return;
        }
        if (p->pov_media_line) {
          sdr_perr(p, &ml,
                   "the AppNote shader and POV-Ray media (line %d) cannot be mixed in one "
                   "scene",
                   p->pov_media_line);
          return;
        }
        if (po->o.kind != SDR_SHAPE_BOX) {
          sdr_perr(p, &kw, "the AppNote shader's media needs a box container");
          return;
        }
        if (!c->top) {
          sdr_perr(p, &kw, "the media box must be a top-level object (not in a CSG or #declare)");
          return;
        }
        p->media_line = ml.line;
        p->media_at = ml;
        c->media = 1;
      } else {
        if (p->media_line) {
          sdr_perr(p, &ml,
                   "the AppNote shader (line %d) and POV-Ray media cannot be mixed in one "
                   "scene",
                   p->media_line);
          return;
        }
        if (!p->pov_media_line)
          p->pov_media_line = ml.line;
        if (po->media_n == 0) {
          po->media_first = pi;
          po->media_base = po->o.xform;
          po->media_at = kw;
        } else if (po->media_first + po->media_n != pi) {
          sdr_perr(p, &ml, "one interior per object");
          return;
        }
        po->media_n++;
      }
    } else if (sdr_accept(p, SDR_KW_IOR)) {
      loc_t at = sdr_here(p);
      double ior = sdr_parse_float(p);
      if (!p->failed && ior != 1.0)
        sdr_perr(p, &at, "refraction is not supported ('ior' must be 1)");
    } else {
      sdr_bad_item(p, "interior");
    }
  }
}

/* The density file grid for a density_file pattern: read it (once per path and grid names),
 * relative to the directory of the file being read. Returns its index in scene->grids. */
static size_t
read_grid(sdr_parser_t *p, int vdb, const char *file, const char *grid, const char *emission,
          const loc_t *at)
{
  sdr_scene_t *s = p->scene;
  char path[4096 + SDR_LEX_MAX_STRING + 2], names[2 * SDR_LEX_MAX_STRING + 4], why[1024];
  const char *base = p->files[p->nfiles - 1].name, *slash = strrchr(base, '/');
  sdr_grid_t g;
  size_t i;
  if (file[0] != '/' && slash != NULL && (size_t)(slash - base) < 4096)
    snprintf(path, sizeof path, "%.*s/%s", (int)(slash - base), base, file);
  else
    snprintf(path, sizeof path, "%s", file);
  snprintf(names, sizeof names, "%s\n%s", vdb && grid ? grid : "", vdb && emission ? emission : "");
  for (i = 0; i < s->n_grids; i++)
    if (strcmp(s->grids[i].path, path) == 0 && strcmp(s->grids[i].names, names) == 0 &&
        s->grids[i].vdb == vdb)
      return i;
  if (vdb) {
    if (sdr_vdb_read(path, grid, emission, &g, why, sizeof why) != 0) {
      sdr_perr(p, at, "%s", why);
      return 0;
    }
  } else if (sdr_df3_read(path, &g, why, sizeof why) != 0) {
    sdr_perr(p, at, "%s", why);
    return 0;
  }
  g.vdb = vdb;
  g.path = sdr_dup_str(path);
  g.names = sdr_dup_str(names);
  if (!g.path || !g.names ||
      sdr_grow(p, (void **)&s->grids, &p->caps_grids, s->n_grids + 1, sizeof *s->grids)) {
    sdr_grid_free(&g);
    if (!p->failed)
      sdr_perr(p, at, "out of memory");
    return 0;
  }
  s->grids[s->n_grids] = g;
  return s->n_grids++;
}
