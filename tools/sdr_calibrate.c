/* sdr_calibrate.c: render a scene with the ray marcher and print the per-ray smoke statistics
 * next to the paper's (Atalay & Mount, section 4), for calibrating scenes/warehouse.sds.
 *
 *   sdr_calibrate [-s WxH] [-r RAYS] [-t THREADS] [-o out.png] [NAME=VALUE ...] scene.sds
 *
 * NAME=VALUE overrides a media parameter after parsing (density, stepsize, lightscale,
 * smokevary, freq, octaves) or `sun`, the grey colour of the first light, so that a sweep needs
 * no edits of the scene file. Built and run by tools/calibrate.sh. Exit 0 when the render
 * worked (the table says whether the figures are within 25% of the paper's); 1 on errors. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "image.h"
#include "parser.h"
#include "render.h"

static int set_param(sdr_scene_t *s, const char *arg)
{
  const char *eq = strchr(arg, '=');
  char *end;
  double v;
  size_t n;
  if (!eq)
    return -1;
  n = (size_t)(eq - arg);
  v = strtod(eq + 1, &end);
  if (*end != '\0' || end == eq + 1)
    return -1;
#define IS(name) (n == strlen(name) && strncmp(arg, name, n) == 0)
  if (IS("density")) s->media.density = v;
  else if (IS("stepsize")) s->media.stepsize = v;
  else if (IS("lightscale")) s->media.lightscale = v;
  else if (IS("smokevary")) s->media.smokevary = v;
  else if (IS("freq")) s->media.freq = v;
  else if (IS("octaves")) s->media.octaves = (int)v;
  else if (IS("sun") && s->n_lights > 0)
    s->lights[0].color.r = s->lights[0].color.g = s->lights[0].color.b = v;
  else
    return -1;
#undef IS
  return 0;
}

static void row(const char *what, double got, double paper)
{
  double rel = paper > 0 ? got / paper - 1.0 : 0.0;
  printf("| %-13s | %9.4f | %9.4f | %+7.1f%% | %s |\n", what, got, paper, 100 * rel,
         paper > 0 ? (fabs(rel) <= 0.25 ? "yes" : "NO") : "-");
}

int main(int argc, char **argv)
{
  sdr_scene_t s;
  sdr_image_t img = {0, 0, NULL};
  sdr_render_stats_t st;
  sdr_render_opts_t o;
  char err[1024];
  const char *out = NULL, *path = NULL;
  int w = 0, h = 0, rays = 0, threads = 2, i;
  for (i = 1; i < argc; i++) {
    if (!strcmp(argv[i], "-s") && i + 1 < argc) {
      if (sscanf(argv[++i], "%dx%d", &w, &h) != 2) {
        fprintf(stderr, "sdr_calibrate: error: bad size '%s'\n", argv[i]);
        return 1;
      }
    } else if (!strcmp(argv[i], "-r") && i + 1 < argc) {
      rays = atoi(argv[++i]);
    } else if (!strcmp(argv[i], "-t") && i + 1 < argc) {
      threads = atoi(argv[++i]);
    } else if (!strcmp(argv[i], "-o") && i + 1 < argc) {
      out = argv[++i];
    } else if (!strchr(argv[i], '=')) {
      path = argv[i];
    }
  }
  if (!path) {
    fprintf(stderr, "usage: sdr_calibrate [-s WxH] [-r RAYS] [-t THREADS] [-o out.png] "
                    "[NAME=VALUE ...] scene.sds\n");
    return 1;
  }
  if (sdr_scene_load(path, &s, err, sizeof err) != 0) {
    fprintf(stderr, "%s\n", err);
    sdr_scene_free(&s);
    return 1;
  }
  for (i = 1; i < argc; i++)
    if (strchr(argv[i], '=') && set_param(&s, argv[i]) != 0) {
      fprintf(stderr, "sdr_calibrate: error: unknown or bad override '%s'\n", argv[i]);
      sdr_scene_free(&s);
      return 1;
    }
  if (w > 0 && h > 0) {
    s.settings.width = w;
    s.settings.height = h;
  }
  if (rays > 0)
    s.settings.rays_per_pixel = rays;
  sdr_render_opts_init(&o);
  o.threads = threads;
  if (sdr_render(&s, &o, &img, &st, err, sizeof err) != 0) {
    fprintf(stderr, "%s: error: %s\n", path, err);
    sdr_image_free(&img);
    sdr_scene_free(&s);
    return 1;
  }
  printf("%s: %dx%d x %d rays, %d threads: %.2f s, %lld rays, %lld steps (%.1f per ray), "
         "%.1f ns per step per thread\n",
         path, s.settings.width, s.settings.height, s.settings.rays_per_pixel, st.threads,
         st.seconds, st.rays, st.steps, (double)st.steps / st.rays,
         1e9 * st.seconds * st.threads / (st.steps > 0 ? st.steps : 1));
  printf("media: density %g stepsize %g lightscale %g smokevary %g freq %g octaves %d\n",
         s.media.density, s.media.stepsize, s.media.lightscale, s.media.smokevary, s.media.freq,
         s.media.octaves);
  printf("| per-ray       |    sdray  |   paper   |  diff    | within 25%% |\n");
  printf("|---------------|-----------|-----------|----------|-----|\n");
  row("colour min", st.color_min, 0.0);
  row("colour max", st.color_max, 0.2953);
  row("colour mean", st.color_mean, 0.05419);
  row("opacity min", st.opacity_min, 0.0);
  row("opacity max", st.opacity_max, 0.5045);
  row("opacity mean", st.opacity_mean, 0.1249);
  if (out) {
    sdr_write_opts_t wo;
    sdr_write_opts_init(&wo);
    if (sdr_image_format_from_path(out, &wo.format) != 0 ||
        sdr_image_write(&img, &wo, out, err, sizeof err) != 0) {
      fprintf(stderr, "%s: error: cannot write: %s\n", out, err);
      sdr_image_free(&img);
      sdr_scene_free(&s);
      return 1;
    }
  }
  sdr_image_free(&img);
  sdr_scene_free(&s);
  return 0;
}
