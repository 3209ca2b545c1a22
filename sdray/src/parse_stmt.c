/* parse_stmt.c: the scene language's statements: camera, light_source, global_settings,
 * background, render, and the top-level loop over the scene's items.
 */
#include "parse_impl.h"

#include <math.h>
#include <string.h>

/* ---- scene items ------------------------------------------------------------------------ */

/* camera -> 'camera' '{' {camera_item} '}'
 * camera_item -> 'perspective' | 'location' vector | 'look_at' vector | 'angle' float
 *              | 'right' vector | 'up' vector | 'sky' vector | 'direction' vector */
static void
parse_camera(sdr_parser_t *p)
{
  sdr_camera_t *cam = &p->scene->camera;
  loc_t kw = sdr_here(p), at;
  sdr_consume(p);
  if (p->camera_line) {
    sdr_perr(p, &kw, "only one camera is allowed (the first is at line %d)", p->camera_line);
    return;
  }
  p->camera_line = kw.line;
  p->scene->has_camera = 1;
  if (!sdr_begin_block(p, "camera", &kw))
    return;
  while (!p->failed && !sdr_end_block(p)) {
    int k = sdr_peek(p)->kind;
    at = sdr_here(p);
    switch (k) {
    case SDR_KW_PERSPECTIVE: sdr_consume(p); break;
    case SDR_KW_LOCATION:
      sdr_consume(p);
      cam->location = sdr_parse_vector(p);
      break;
    case SDR_KW_LOOK_AT:
      sdr_consume(p);
      cam->look_at = sdr_parse_vector(p);
      break;
    case SDR_KW_RIGHT:
      sdr_consume(p);
      cam->right = sdr_parse_vector(p);
      break;
    case SDR_KW_UP:
      sdr_consume(p);
      cam->up = sdr_parse_vector(p);
      break;
    case SDR_KW_SKY:
      sdr_consume(p);
      cam->sky = sdr_parse_vector(p);
      break;
    case SDR_KW_DIRECTION:
      sdr_consume(p);
      cam->direction = sdr_parse_vector(p);
      break;
    case SDR_KW_ANGLE:
      sdr_consume(p);
      at = sdr_here(p);
      cam->angle = sdr_parse_float(p);
      if (!p->failed && !(cam->angle > 0.0 && cam->angle < 180.0))
        sdr_perr(p, &at, "'angle' must be between 0 and 180 (exclusive)");
      break;
    default: sdr_bad_item(p, "camera"); break;
    }
  }
  if (!p->failed && cam->location.x == cam->look_at.x && cam->location.y == cam->look_at.y &&
      cam->location.z == cam->look_at.z)
    sdr_perr(p, &kw, "the camera 'look_at' equals its 'location'");
}

/* light -> 'light_source' '{' vector [','] colour {light_item} '}'
 * light_item -> 'parallel' | 'spotlight' | 'cylinder' | 'point_at' vector | 'radius' float
 *   | 'falloff' float | 'tightness' float | 'fade_distance' float | 'fade_power' float
 *   | 'shadowless' | 'media_interaction' bool_opt | 'media_attenuation' bool_opt | transform
 * (POV-Ray's meaning: radius and falloff are half angles in degrees for spotlights, lengths for
 * cylinder lights, and only count after 'spotlight' or 'cylinder', as in POV-Ray) */
static void
parse_light(sdr_parser_t *p)
{
  sdr_light_t l;
  loc_t kw = sdr_here(p), pa, at;
  int has_point_at = 0;
  sdr_scene_t *s = p->scene;
  sdr_xform_t t;
  sdr_consume(p);
  memset(&l, 0, sizeof l);
  l.media_interaction = 1;
  l.line = kw.line;
  if (!sdr_begin_block(p, "light_source", &kw))
    return;
  l.location = sdr_parse_vector(p);
  sdr_accept(p, ',');
  if (!p->failed)
    l.color = sdr_parse_rgb(p);
  while (!p->failed && !sdr_end_block(p)) {
    int k = sdr_peek(p)->kind;
    at = sdr_here(p);
    if (sdr_parse_transform(p, &t, NULL, NULL)) { /* moves the light and its point_at */
      if (!p->failed) {
        l.location = sdr_xform_point(&t, l.location);
        l.point_at = sdr_xform_point(&t, l.point_at);
      }
      continue;
    }
    switch (k) {
    case SDR_KW_PARALLEL:
      sdr_consume(p);
      l.parallel = 1;
      break;
    case SDR_KW_SHADOWLESS:
      sdr_consume(p);
      l.shadowless = 1;
      break;
    case SDR_KW_SPOTLIGHT:
      sdr_consume(p);
      l.kind = SDR_LIGHT_SPOT;
      l.radius = cos(30.0 * 3.14159265358979323846 / 180.0);
      l.falloff = cos(45.0 * 3.14159265358979323846 / 180.0);
      l.tightness = 0.0;
      break;
    case SDR_KW_CYLINDER:
      sdr_consume(p);
      l.kind = SDR_LIGHT_CYLINDER;
      l.radius = 0.75;
      l.falloff = 1.0;
      l.tightness = 0.0;
      l.parallel = 1;
      break;
    case SDR_KW_POINT_AT:
      pa = sdr_here(p);
      sdr_consume(p);
      l.point_at = sdr_parse_vector(p);
      has_point_at = 1;
      break;
    case SDR_KW_RADIUS:
    case SDR_KW_FALLOFF:
    case SDR_KW_TIGHTNESS: {
      double v;
      sdr_consume(p);
      if (l.kind == SDR_LIGHT_POINT) {
        sdr_perr(p, &at, "'%s' needs 'spotlight' or 'cylinder' before it", sdr_token_kind_name(k));
        return;
      }
      v = k == SDR_KW_TIGHTNESS ? sdr_parse_nonneg(p, "tightness")
                                : sdr_parse_nonneg(p, sdr_token_kind_name(k));
      if (k != SDR_KW_TIGHTNESS && l.kind == SDR_LIGHT_SPOT)
        v = cos(v * 3.14159265358979323846 / 180.0);
      if (k == SDR_KW_RADIUS)
        l.radius = v;
      else if (k == SDR_KW_FALLOFF)
        l.falloff = v;
      else
        l.tightness = v;
      break;
    }
    case SDR_KW_FADE_DISTANCE:
      sdr_consume(p);
      l.fade_distance = sdr_parse_float(p);
      break;
    case SDR_KW_FADE_POWER:
      sdr_consume(p);
      l.fade_power = sdr_parse_nonneg(p, "fade_power");
      break;
    case SDR_KW_MEDIA_INTERACTION:
      sdr_consume(p);
      l.media_interaction = sdr_parse_bool_opt(p);
      break;
    case SDR_KW_MEDIA_ATTENUATION:
      sdr_consume(p);
      l.media_attenuation = sdr_parse_bool_opt(p);
      break;
    default: sdr_bad_item(p, "light_source"); break;
    }
  }
  if (p->failed)
    return;
  if (has_point_at && !l.parallel && l.kind == SDR_LIGHT_POINT) {
    sdr_perr(p, &pa, "'point_at' needs 'parallel', 'spotlight' or 'cylinder'");
    return;
  }
  if ((l.parallel || l.kind != SDR_LIGHT_POINT) && l.point_at.x == l.location.x &&
      l.point_at.y == l.location.y && l.point_at.z == l.location.z) {
    sdr_perr(p, &kw, "the light's 'point_at' equals its location");
    return;
  }
  if (l.kind == SDR_LIGHT_CYLINDER && !(l.falloff > 0.0)) {
    sdr_perr(p, &kw, "a cylinder light needs 'falloff' > 0");
    return;
  }
  if (sdr_grow(p, (void **)&s->lights, &p->lights_cap, s->n_lights + 1, sizeof *s->lights) == 0)
    s->lights[s->n_lights++] = l;
}

/* global_settings -> 'global_settings' '{' {'ambient_light' colour | 'assumed_gamma' float
 *                    | 'max_trace_level' int} '}'   (the last two accepted, no effect) */
static void
parse_global_settings(sdr_parser_t *p)
{
  loc_t kw = sdr_here(p), at;
  sdr_consume(p);
  if (!sdr_begin_block(p, "global_settings", &kw))
    return;
  while (!p->failed && !sdr_end_block(p)) {
    if (sdr_accept(p, SDR_KW_AMBIENT_LIGHT)) {
      at = sdr_here(p);
      p->scene->ambient_light = sdr_parse_rgb(p);
      sdr_check_rgb_range(p, p->scene->ambient_light, "ambient_light", HUGE_VAL, &at);
    } else if (sdr_accept(p, SDR_KW_ASSUMED_GAMMA)) {
      sdr_parse_positive(p, "assumed_gamma");
    } else if (sdr_accept(p, SDR_KW_MAX_TRACE_LEVEL)) {
      sdr_parse_int(p, "max_trace_level", 1, 256);
    } else if (sdr_accept(p, SDR_KW_NOISE_GENERATOR)) {
      p->scene->noise_generator = (int)sdr_parse_int(p, "noise_generator", 1, 3);
    } else {
      sdr_bad_item(p, "global_settings");
    }
  }
}

/* background -> 'background' '{' colour '}' */
static void
parse_background(sdr_parser_t *p)
{
  loc_t kw = sdr_here(p);
  sdr_consume(p);
  if (!sdr_begin_block(p, "background", &kw))
    return;
  p->scene->background = sdr_parse_rgb(p);
  if (!p->failed && !sdr_end_block(p))
    sdr_bad_item(p, "background");
}

/* render -> 'render' '{' {'width' int | 'height' int | 'rays' int | 'mode' MODE | 'passes' int
 *           | 'tolerance' float | 'threshold' float | 'min_rays' float | 'weight_color' float
 *           | 'weight_opacity' float | 'depth' int | 'cache_mb' float | 'threads' int} '}'
 * MODE -> 'march' | 'compatible' | 'on_demand' | 'none'
 * A threshold (absolute error) replaces the tolerance (display error): the later one counts. */
static void
parse_render(sdr_parser_t *p)
{
  static const char *const modes[] = {"march", "compatible", "on_demand", "none"};
  sdr_settings_t *st = &p->scene->settings;
  loc_t kw = sdr_here(p), at;
  sdr_consume(p);
  if (!sdr_begin_block(p, "render", &kw))
    return;
  while (!p->failed && !sdr_end_block(p)) {
    int k = sdr_peek(p)->kind;
    if (k == SDR_KW_OUTPUT_ALPHA) {
      sdr_consume(p);
      st->output_alpha = sdr_parse_bool_opt(p);
      continue;
    }
    if (k != SDR_KW_WIDTH && k != SDR_KW_HEIGHT && k != SDR_KW_RAYS && k != SDR_KW_MODE &&
        k != SDR_KW_PASSES && k != SDR_KW_THRESHOLD && k != SDR_KW_TOLERANCE &&
        k != SDR_KW_MIN_RAYS && k != SDR_KW_WEIGHT_COLOR && k != SDR_KW_WEIGHT_OPACITY &&
        k != SDR_KW_DEPTH && k != SDR_KW_CACHE_MB && k != SDR_KW_THREADS) {
      sdr_bad_item(p, "render");
      break;
    }
    sdr_consume(p);
    at = sdr_here(p);
    switch (k) {
    case SDR_KW_WIDTH: st->width = (int)sdr_parse_int(p, "width", 1, 16384); break;
    case SDR_KW_HEIGHT: st->height = (int)sdr_parse_int(p, "height", 1, 16384); break;
    case SDR_KW_RAYS: {
      double r = sdr_parse_float(p);
      int q = r >= 1 && r <= 1024 ? (int)floor(sqrt(r) + 0.5) : 0; /* no overflow in casts */
      if (p->failed)
        break;
      if (r != floor(r) || r < 1 || r > 1024 || (double)(q * q) != r) {
        sdr_perr(p, &at, "'rays' must be a perfect square in 1..1024 (1, 4, 9, 16, ...)");
        break;
      }
      st->rays_per_pixel = (int)r;
      break;
    }
    case SDR_KW_MODE:
      st->mode =
          (sdr_mode_t)sdr_parse_name(p, modes, 4, "'march', 'compatible', 'on_demand' or 'none'");
      break;
    case SDR_KW_PASSES: st->passes = (int)sdr_parse_int(p, "passes", 1, 3); break;
    case SDR_KW_THRESHOLD:
      st->threshold = sdr_parse_positive(p, "threshold");
      st->tolerance = 0.0;
      break;
    case SDR_KW_TOLERANCE: st->tolerance = sdr_parse_positive(p, "tolerance"); break;
    case SDR_KW_MIN_RAYS: st->min_rays = sdr_parse_nonneg(p, "min_rays"); break;
    case SDR_KW_WEIGHT_COLOR: st->weight_color = sdr_parse_nonneg(p, "weight_color"); break;
    case SDR_KW_WEIGHT_OPACITY: st->weight_opacity = sdr_parse_nonneg(p, "weight_opacity"); break;
    case SDR_KW_DEPTH: st->depth = (int)sdr_parse_int(p, "depth", 1, 51); break;
    case SDR_KW_CACHE_MB:
      st->cache_mb = sdr_parse_nonneg(p, "cache_mb");
      st->cache_mb_set = 1;
      break;
    default: st->threads = (int)sdr_parse_int(p, "threads", 0, 1024); break;
    }
  }
}

/* scene -> {item} EOF
 * item -> camera | light | object | global_settings | background | render */
void
sdr_parse_scene(sdr_parser_t *p)
{
  while (!p->failed && sdr_peek(p)->kind != SDR_TOK_EOF) {
    int k = sdr_peek(p)->kind;
    if (sdr_is_object_keyword(k)) {
      size_t idx = sdr_parse_object(p, 1);
      if (!p->failed && idx != NO_INDEX &&
          sdr_grow(p, (void **)&p->roots, &p->caproots, p->nroots + 1, sizeof *p->roots) == 0)
        p->roots[p->nroots++] = idx;
    } else if (k == SDR_KW_CAMERA) {
      parse_camera(p);
    } else if (k == SDR_KW_LIGHT_SOURCE) {
      parse_light(p);
    } else if (k == SDR_KW_GLOBAL_SETTINGS) {
      parse_global_settings(p);
    } else if (k == SDR_KW_BACKGROUND) {
      parse_background(p);
    } else if (k == SDR_KW_RENDER) {
      parse_render(p);
    } else {
      sdr_bad_item(p, "the scene");
    }
  }
}
