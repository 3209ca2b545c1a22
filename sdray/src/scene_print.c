/* scene_print.c: the canonical text dump of a parsed scene (sdr_scene_print, parser.h), for the
 * golden tests and `sdray --dump-scene`.
 */
#include "parse_impl.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

/* ---- the dump --------------------------------------------------------------------------- */

/* Numbers in the dump: 10 significant digits, and no "-0". */
static void
put_num(FILE *f, double v)
{
  if (v == 0.0)
    v = 0.0;
  fprintf(f, "%.10g", v);
}

static void
put_vec(FILE *f, double x, double y, double z)
{
  fputc('<', f);
  put_num(f, x);
  fputs(", ", f);
  put_num(f, y);
  fputs(", ", f);
  put_num(f, z);
  fputc('>', f);
}

static void
put_v3(FILE *f, const char *label, sdr_vec3_t v)
{
  fprintf(f, " %s ", label);
  put_vec(f, v.x, v.y, v.z);
}

static void
put_rgb(FILE *f, const char *label, sdr_rgb_t c)
{
  fprintf(f, " %s ", label);
  put_vec(f, c.r, c.g, c.b);
}

static void
put_f(FILE *f, const char *label, double v)
{
  fprintf(f, " %s ", label);
  put_num(f, v);
}

static void
put_xform(FILE *f, const char *indent, const char *label, const sdr_xform_t *t)
{
  int i;
  fprintf(f, "%s%s", indent, label);
  for (i = 0; i < 3; i++) {
    fputc(' ', f);
    put_vec(f, t->m[i][0], t->m[i][1], t->m[i][2]);
  }
  fputs(" +", f);
  put_vec(f, t->c[0], t->c[1], t->c[2]);
  fputc('\n', f);
}

static const char *
shape_name(sdr_shape_kind_t k)
{
  switch (k) {
  case SDR_SHAPE_BOX: return "box";
  case SDR_SHAPE_SPHERE: return "sphere";
  case SDR_SHAPE_PLANE: return "plane";
  case SDR_SHAPE_UNION: return "union";
  case SDR_SHAPE_DIFFERENCE: return "difference";
  case SDR_SHAPE_CYLINDER: return "cylinder";
  case SDR_SHAPE_CONE: return "cone";
  case SDR_SHAPE_TORUS: return "torus";
  default: return "intersection";
  }
}

static const char *
pattern_name(sdr_pattern_kind_t k)
{
  static const char *const names[] = {"plain",    "spherical", "boxed", "cylindrical", "planar",
                                      "onion",    "gradient",  "bozo",  "spotted",     "granite",
                                      "wrinkles", "dents",     "smoke", "density_file"};
  return (unsigned)k < sizeof names / sizeof names[0] ? names[k] : "?";
}

/* The POV-Ray media of the dump: each container, its media blocks and their densities. */
static void
print_pov_media(const sdr_scene_t *s, FILE *f)
{
  static const char *const waves[] = {"ramp", "sine", "triangle", "scallop", "cubic", "poly"};
  size_t i, k, j;
  int e;
  if (s->camera_in_solid)
    fprintf(f, "camera_in_solid line %d\n", s->camera_in_solid);
  for (i = 0; i < s->n_containers; i++) {
    const sdr_container_t *c = &s->containers[i];
    fprintf(f, "container %lu object %lu line %d hollow %d no_shadow %d media %lu\n",
            (unsigned long)i, (unsigned long)c->object, c->line, c->hollow, c->no_shadow,
            (unsigned long)c->n_media);
    for (k = 0; k < c->n_media; k++) {
      const sdr_pov_media_t *m = &s->pov_media[c->first_media + k];
      fprintf(f, "  pov_media line %d", m->line);
      put_rgb(f, "absorption", m->absorption);
      put_rgb(f, "emission", m->emission);
      fputs("\n   ", f);
      fprintf(f, " scattering %d", (int)m->type);
      put_rgb(f, "color", m->scattering);
      put_f(f, "eccentricity", m->eccentricity);
      put_f(f, "extinction", m->extinction);
      fputs("\n   ", f);
      fprintf(f, " method %d intervals %d samples %d %d aa_level %d", m->method, m->intervals,
              m->min_samples, m->max_samples, m->aa_level);
      put_f(f, "aa_threshold", m->aa_threshold);
      put_f(f, "jitter", m->jitter);
      put_f(f, "confidence", m->confidence);
      put_f(f, "variance", m->variance);
      put_f(f, "ratio", m->ratio);
      if (m->stepsize > 0.0)
        put_f(f, "stepsize", m->stepsize);
      fprintf(f, " densities %lu\n", (unsigned long)m->n_density);
      for (j = 0; j < m->n_density; j++) {
        const sdr_density_t *d = &s->densities[m->first_density + j];
        fprintf(f, "    density %s", pattern_name(d->kind));
        if (d->kind == SDR_PAT_PLAIN)
          put_rgb(f, "color", d->color);
        if (d->kind == SDR_PAT_GRADIENT)
          put_v3(f, "vector", d->gradient);
        if (d->kind == SDR_PAT_DENSITY_FILE)
          fprintf(f, " grid %lu interpolate %d unit %d", (unsigned long)d->grid, d->interpolate,
                  d->unit);
        if (d->kind == SDR_PAT_SMOKE) {
          fprintf(f, " octaves %d", d->octaves);
          put_f(f, "freq", d->freq);
          put_f(f, "lacunarity", d->lacunarity);
          put_f(f, "gain", d->gain);
          put_f(f, "smokevary", d->smokevary);
        }
        fprintf(f, " noise_generator %d", d->noise_generator);
        put_f(f, "frequency", d->frequency);
        put_f(f, "phase", d->phase);
        fprintf(f, " wave %s", waves[d->wave]);
        if (d->wave == SDR_WAVE_POLY)
          put_f(f, "exponent", d->exponent);
        if (d->has_turb) {
          put_v3(f, "turbulence", d->turb);
          fprintf(f, " octaves %d", d->turb_octaves);
          put_f(f, "omega", d->omega);
          put_f(f, "lambda", d->lambda);
        }
        fputc('\n', f);
        if (d->n_map > 0) {
          fputs("      map", f);
          for (e = 0; e < d->n_map; e++) {
            fputs(" [", f);
            put_num(f, d->map[e].value);
            fputc(' ', f);
            put_vec(f, d->map[e].color.r, d->map[e].color.g, d->map[e].color.b);
            fputc(']', f);
          }
          fputc('\n', f);
        }
        put_xform(f, "      ", "xform", &d->xform);
      }
    }
  }
  for (i = 0; i < s->n_grids; i++) {
    const sdr_grid_t *g = &s->grids[i];
    fprintf(f, "grid %lu %s %dx%dx%d%s\n", (unsigned long)i, g->vdb ? "vdb" : "df3", g->nx, g->ny,
            g->nz, g->emission ? " emission" : "");
  }
}

static void
print_object(const sdr_scene_t *s, size_t idx, int depth, FILE *f)
{
  const sdr_object_t *o = &s->objects[idx];
  char indent[2 * MAX_NESTING + 3];
  size_t i;
  int d = depth < MAX_NESTING ? depth : MAX_NESTING;
  memset(indent, ' ', (size_t)(2 * d + 1));
  indent[2 * d + 1] = '\0';
  fprintf(f, "%.*sobject %lu %s line %d", 2 * d, indent, (unsigned long)idx, shape_name(o->kind),
          o->line);
  switch (o->kind) {
  case SDR_SHAPE_BOX:
    put_v3(f, "min", o->a);
    put_v3(f, "max", o->b);
    break;
  case SDR_SHAPE_SPHERE:
    put_v3(f, "center", o->a);
    put_f(f, "radius", o->r);
    break;
  case SDR_SHAPE_PLANE:
    put_v3(f, "normal", o->a);
    put_f(f, "offset", o->r);
    break;
  case SDR_SHAPE_CYLINDER:
    put_v3(f, "base", o->a);
    put_v3(f, "cap", o->b);
    put_f(f, "radius", o->r);
    if (o->open)
      fputs(" open", f);
    break;
  case SDR_SHAPE_CONE:
    put_v3(f, "base", o->a);
    put_f(f, "base_radius", o->r);
    put_v3(f, "cap", o->b);
    put_f(f, "cap_radius", o->r2);
    if (o->open)
      fputs(" open", f);
    break;
  case SDR_SHAPE_TORUS:
    put_f(f, "major", o->r);
    put_f(f, "minor", o->r2);
    break;
  default: fprintf(f, " children %lu", (unsigned long)o->n_children); break;
  }
  fputc('\n', f);
  fprintf(f, "%s", indent);
  put_rgb(f, "color", o->mat.color);
  put_f(f, "transmit", o->mat.transmit);
  put_f(f, "ambient", o->mat.ambient);
  put_f(f, "diffuse", o->mat.diffuse);
  fprintf(f, " no_shadow %d hollow %d", o->no_shadow, o->hollow);
  if (o->container)
    fprintf(f, " container %d", o->container - 1);
  fputc('\n', f);
  if (o->has_xform)
    put_xform(f, indent, " xform", &o->xform);
  for (i = 0; i < o->n_children; i++)
    print_object(s, s->children[o->first_child + i], depth + 1, f);
}

void
sdr_scene_print(const sdr_scene_t *s, FILE *f)
{
  static const char *const modes[] = {"march", "compatible", "on_demand", "none"};
  const sdr_settings_t *st = &s->settings;
  const sdr_camera_t *c = &s->camera;
  const sdr_media_t *m = &s->media;
  size_t i;
  fprintf(f, "render width %d height %d rays %d mode %s passes %d", st->width, st->height,
          st->rays_per_pixel, (unsigned)st->mode < 4 ? modes[st->mode] : "?", st->passes);
  put_f(f, "tolerance", st->tolerance);
  put_f(f, "threshold", st->threshold);
  put_f(f, "min_rays", st->min_rays);
  put_f(f, "weight_color", st->weight_color);
  put_f(f, "weight_opacity", st->weight_opacity);
  fprintf(f, " depth %d", st->depth);
  put_f(f, "cache_mb", st->cache_mb);
  fprintf(f, " threads %d\n", st->threads);
  fputs("global", f);
  put_rgb(f, "ambient_light", s->ambient_light);
  put_rgb(f, "background", s->background);
  fputc('\n', f);
  fprintf(f, "camera %s", s->has_camera ? "given" : "default");
  put_v3(f, "location", c->location);
  put_v3(f, "look_at", c->look_at);
  put_f(f, "angle", c->angle);
  fputs("\n ", f);
  put_v3(f, "right", c->right);
  put_v3(f, "up", c->up);
  put_v3(f, "sky", c->sky);
  put_v3(f, "direction", c->direction);
  fputc('\n', f);
  for (i = 0; i < s->n_lights; i++) {
    const sdr_light_t *l = &s->lights[i];
    fprintf(f, "light %lu line %d", (unsigned long)i, l->line);
    put_v3(f, "location", l->location);
    put_rgb(f, "color", l->color);
    fprintf(f, "\n  parallel %d", l->parallel);
    put_v3(f, "point_at", l->point_at);
    fprintf(f, " shadowless %d media_interaction %d", l->shadowless, l->media_interaction);
    if (l->media_attenuation)
      fputs(" media_attenuation 1", f);
    if (l->kind != SDR_LIGHT_POINT) {
      int spot = l->kind == SDR_LIGHT_SPOT;
      fprintf(f, "\n  %s", spot ? "spotlight" : "cylinder");
      /* spotlights keep the cosines: shown as the angles written */
      put_f(f, "radius", spot ? acos(l->radius) * (180.0 / 3.14159265358979323846) : l->radius);
      put_f(f, "falloff", spot ? acos(l->falloff) * (180.0 / 3.14159265358979323846) : l->falloff);
      put_f(f, "tightness", l->tightness);
    }
    if (l->fade_power > 0.0 || l->fade_distance != 0.0) {
      fputs(l->kind != SDR_LIGHT_POINT ? "" : "\n ", f);
      put_f(f, "fade_distance", l->fade_distance);
      put_f(f, "fade_power", l->fade_power);
    }
    fputc('\n', f);
  }
  if (m->present) {
    fprintf(f, "media line %d", m->line);
    put_v3(f, "min", m->box_min);
    put_v3(f, "max", m->box_max);
    if (m->integrator == SDR_INTEGRATOR_POV) {
      fputs(" integrator pov", f);
      if (s->noise_generator != 2)
        fprintf(f, " noise_generator %d", s->noise_generator);
      fputc('\n', f);
      print_pov_media(s, f);
      goto objects;
    }
    fprintf(f, " integrator %s\n ",
            m->integrator == SDR_INTEGRATOR_PHYSICAL ? "physical" : "appnote");
    put_f(f, "density", m->density);
    put_f(f, "stepsize", m->stepsize);
    put_f(f, "lightscale", m->lightscale);
    put_f(f, "integstart", m->integstart);
    put_f(f, "integend", m->integend);
    put_rgb(f, "scatter", m->scatter);
    fprintf(f, "\n  use_noise %d octaves %d", m->use_noise, m->octaves);
    put_f(f, "freq", m->freq);
    put_f(f, "lacunarity", m->lacunarity);
    put_f(f, "gain", m->gain);
    put_f(f, "smokevary", m->smokevary);
    fprintf(f, " lit_octaves %d step_invariant %d jitter %d seed %u\n ", m->lit_octaves,
            m->step_invariant, m->jitter, m->seed);
    put_rgb(f, "albedo", m->albedo);
    fprintf(f, " phase %s", m->phase == SDR_PHASE_HG ? "hg" : "isotropic");
    put_f(f, "hg_g", m->hg_g);
    fprintf(f, " self_shadow %d\n", m->self_shadow);
    if (m->has_noise_xform)
      put_xform(f, "  ", "noise_xform", &m->noise_xform);
  } else {
    fputs("media none\n", f);
  }
objects:
  fprintf(f, "objects %lu roots %lu\n", (unsigned long)s->n_objects, (unsigned long)s->n_roots);
  for (i = 0; i < s->n_roots; i++)
    print_object(s, s->roots[i], 0, f);
}
