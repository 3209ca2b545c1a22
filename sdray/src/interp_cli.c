/* interp_cli.c: the command-line driver of the sd-tree modes (see interp_cli.h). */
#include "interp_cli.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>

#include "interp.h"

#define ERRLEN 1024

int
sdr_print_reference(const sdr_cli_t *cli, const sdr_image_t *img, double out[4], char *err,
                    size_t errlen)
{
  sdr_image_t ref = {0, 0, NULL};
  double e[4];
  /* the render's size is required: a forged header cannot make the reader allocate more */
  if (sdr_image_read_sized(cli->reference, img->width, img->height, &ref, err, errlen) != 0) {
    sdr_image_free(&ref);
    return -1;
  }
  if (ref.width != img->width || ref.height != img->height) {
    snprintf(err, errlen, "%s: the reference is %dx%d, the render %dx%d", cli->reference, ref.width,
             ref.height, img->width, img->height);
    sdr_image_free(&ref);
    return -1;
  }
  sdr_image_errors(img, &ref, 0, 0, e);
  sdr_image_free(&ref);
  sdr_print_errors(cli->reference, e);
  if (out)
    memcpy(out, e, sizeof e);
  return 0;
}

void
sdr_print_errors(const char *reference, const double e[4])
{
  fprintf(stderr,
          "sdray: against %s (per pixel): colour error avg %.6f max %.6f, alpha error avg %.6f "
          "max %.6f\n",
          reference, e[0], e[1], e[2], e[3]);
}

/* FILE.ext -> FILE-0007.ext for frame 7 of several. */
static int
frame_path(char *buf, size_t n, const char *out, int f, int frames)
{
  const char *dot = strrchr(out, '.'), *slash = strrchr(out, '/');
  int k;
  if (frames <= 1)
    k = snprintf(buf, n, "%s", out);
  else if (dot && (!slash || dot > slash))
    k = snprintf(buf, n, "%.*s-%04d%s", (int)(dot - out), out, f, dot);
  else
    k = snprintf(buf, n, "%s-%04d", out, f);
  return k > 0 && (size_t)k < n ? 0 : -1;
}

static void
json_num(FILE *f, const char *name, double v, int comma)
{
  if (isfinite(v))
    fprintf(f, "    \"%s\": %.9g%s\n", name, v, comma ? "," : "");
  else
    fprintf(f, "    \"%s\": null%s\n", name, comma ? "," : "");
}

void
sdr_interp_json(FILE *f, const sdr_interp_opts_t *o, const sdr_interp_stats_t *st,
                const sdr_render_stats_t *rs, int frame, long peak_rss_kb, const double *ref)
{
  double rays = (double)rs->rays, through = (double)st->rays;
  const char *dist[] = {"max", "euclidean", "sum"};
  fprintf(f,
          "{\n    \"frame\": %d,\n    \"index\": \"%s\",\n    \"mode\": \"%s\",\n"
          "    \"passes_option\": %d,\n",
          frame, sdr_index_name(o->index),
          o->mode == SDR_MODE_COMPATIBLE ? "compatible"
          : o->mode == SDR_MODE_NONE     ? "none"
                                         : "on_demand",
          o->passes);
  fprintf(f, "    \"error_units\": \"%s\",\n", o->tolerance > 0.0 ? "display" : "absolute");
  json_num(f, "tolerance", o->tolerance, 1);
  json_num(f, "threshold", o->threshold, 1);
  json_num(f, "min_rays", o->min_rays, 1);
  json_num(f, "max_rays", o->max_rays, 1);
  json_num(f, "budget", o->budget, 1);
  json_num(f, "light_guard", o->light_guard, 1);
  fprintf(f, "    \"error\": \"%s\",\n", sdr_error_name(o->error_measure));
  json_num(f, "spread_factor", o->error_measure == SD_ERROR_SURPLUS ? o->spread_factor : 0.0, 1);
  fprintf(f, "    \"line_space\": \"%s\",\n", o->line_space == SDR_LINES_BOX ? "box" : "eye");
  fprintf(f, "    \"depth\": %d,\n    \"distance\": \"%s\",\n", o->depth,
          dist[o->distance >= 0 && o->distance <= 2 ? o->distance : 0]);
  json_num(f, "weight_color", o->weight_color, 1);
  json_num(f, "weight_opacity", o->weight_opacity, 1);
  fprintf(f, "    \"cache_bytes\": %lu,\n", (unsigned long)o->cache_bytes);
  fprintf(f,
          "    \"channels\": %d,\n    \"trees\": %d,\n    \"line_spaces\": %d,\n"
          "    \"passes_run\": %d,\n    \"unfinished\": %d,\n",
          st->channels, st->trees, st->groups, st->passes, st->unfinished);
  fprintf(f, "    \"eye_rays\": %lld,\n    \"rays_meeting_box\": %lld,\n", rs->rays, st->rays);
  fprintf(f, "    \"interpolated\": %lld,\n    \"marched_depth\": %lld,\n", st->interpolated,
          st->marched_depth);
  fprintf(f, "    \"marched_not_final\": %lld,\n    \"marched_eye_inside\": %lld,\n",
          st->marched_not_final, st->marched_eye_inside);
  fprintf(f, "    \"marched_clipped\": %lld,\n    \"marched_resolution\": %lld,\n",
          st->marched_clipped, st->marched_resolution);
  fprintf(f, "    \"hanging_answers\": %lld,\n", st->hanging_answers);
  /* the fractions of the rays meeting the media: how each was answered */
  json_num(f, "fraction_interpolated", through > 0 ? st->interpolated / through : 0.0, 1);
  json_num(f, "fraction_marched_resolution", through > 0 ? st->marched_resolution / through : 0.0,
           1);
  json_num(f, "fraction_marched_eye_inside", through > 0 ? st->marched_eye_inside / through : 0.0,
           1);
  json_num(f, "fraction_marched_other",
           through > 0 ? (st->marched_depth + st->marched_not_final + st->marched_clipped) / through
                       : 0.0,
           1);
  json_num(f, "samples_per_ray", through > 0 ? st->new_samples / through : 0.0, 1);
  fprintf(f, "    \"samples\": %llu,\n    \"new_samples\": %llu,\n    \"resamples\": %llu,\n",
          (unsigned long long)st->samples, (unsigned long long)st->new_samples,
          (unsigned long long)st->resamples);
  fprintf(f, "    \"discarded_samples\": %llu,\n", (unsigned long long)st->discarded_samples);
  fprintf(f, "    \"reused_samples\": %llu,\n", (unsigned long long)st->reused_samples);
  fprintf(f, "    \"nodes\": %llu,\n    \"leaves\": %llu,\n    \"final_leaves\": %llu,\n",
          (unsigned long long)st->nodes, (unsigned long long)st->leaves,
          (unsigned long long)st->final_leaves);
  fprintf(f, "    \"vertices\": %llu,\n    \"bisections\": %llu,\n    \"prunes\": %llu,\n",
          (unsigned long long)st->vertices, (unsigned long long)st->bisections,
          (unsigned long long)st->prunes);
  fprintf(f, "    \"max_level\": %d,\n", st->max_level);
  fprintf(f, "    \"cracked_leaves\": %llu,\n    \"cracked_answers\": %llu,\n",
          (unsigned long long)st->cracks.cracked_leaves,
          (unsigned long long)st->cracks.cracked_answers);
  json_num(f, "pct_cracked_leaves",
           st->cracks.final_leaves ? 100.0 * st->cracks.cracked_leaves / st->cracks.final_leaves
                                   : 0.0,
           1);
  json_num(f, "pct_cracked_rays",
           st->cracks.answered ? 100.0 * st->cracks.cracked_answers / st->cracks.answered : 0.0, 1);
  json_num(f, "rays_per_sample", st->new_samples ? rays / st->new_samples : 0.0, 1);
  json_num(f, "seconds", st->seconds, 1);
  json_num(f, "refine_seconds", st->refine_seconds, 1);
  json_num(f, "sample_seconds", st->sample_seconds, 1);
  json_num(f, "locate_interpolate_seconds", st->query_seconds, 1);
  {
    /* every ray that queried a tree pays the locate, the marched ones too */
    const long long queried =
        st->interpolated + st->marched_resolution + st->marched_depth + st->marched_not_final;
    json_num(f, "locate_interpolate_us_per_ray", queried ? 1e6 * st->query_seconds / queried : 0.0,
             1);
  }
  json_num(f, "march_seconds", st->march_seconds, 1);
  json_num(f, "sample_us", st->new_samples ? 1e6 * st->sample_seconds / st->new_samples : 0.0, 1);
  fprintf(f, "    \"tree_bytes\": %lu,\n    \"tree_peak_bytes\": %lu,\n", (unsigned long)st->bytes,
          (unsigned long)st->peak_bytes);
  fprintf(f, "    \"peak_rss_kb\": %ld,\n", peak_rss_kb);
  if (ref) {
    fputs("    \"reference\": {", f);
    fprintf(f,
            "\"color_avg\": %.9g, \"color_max\": %.9g, \"alpha_avg\": %.9g, "
            "\"alpha_max\": %.9g},\n",
            ref[0], ref[1], ref[2], ref[3]);
  }
  fprintf(f, "    \"compared\": %lld", st->compared);
  if (st->compared > 0) {
    /* the paper's figures: averages over all rays shot (rays missing the box are exact) */
    fputs(",\n", f);
    json_num(f, "compare_seconds", st->compare_seconds, 1);
    json_num(f, "err_color_avg", st->err_color_sum / rays, 1);
    json_num(f, "err_color_max", st->err_color_max, 1);
    json_num(f, "err_opacity_avg", st->err_opacity_sum / rays, 1);
    json_num(f, "err_opacity_max", st->err_opacity_max, 1);
    json_num(f, "err_color_avg_box", through > 0 ? st->err_color_sum / through : 0.0, 1);
    json_num(f, "err_opacity_avg_box", through > 0 ? st->err_opacity_sum / through : 0.0, 0);
  } else {
    fputc('\n', f);
  }
  fputs("  }", f);
}

long
sdr_peak_rss_kb(void)
{
  struct rusage ru;
  return getrusage(RUSAGE_SELF, &ru) == 0 ? ru.ru_maxrss : -1;
}

int
sdr_interp_opts_from_cli(const sdr_cli_t *cli, const sdr_scene_t *s, sdr_interp_opts_t *io,
                         char *err, size_t errlen)
{
  sdr_interp_opts_init(io);
  sdr_interp_opts_from_settings(io, &s->settings);
  if (cli->paper) {
    /* the paper's method as published, whatever the defaults (options given with it win) */
    io->tolerance = 0.0;
    io->line_space = SDR_LINES_BOX;
    io->error_measure = SD_ERROR_VERTEX_SPREAD;
    io->error_explicit = 1;
    io->min_rays = cli->has_min_rays ? cli->min_rays : 0.0;
    io->max_rays = cli->has_max_rays ? cli->max_rays : 0.0;
    io->budget = cli->has_budget ? cli->budget : 0.0;
    io->light_guard = 0.0;
    io->parent_factor = 0.0;
    if (!cli->has_depth)
      io->depth = 40; /* the depth constraint before the resolution limit made it a backstop */
  }
  if (cli->has_light_guard)
    io->light_guard = cli->light_guard;
  if (cli->has_line_space)
    io->line_space = (sdr_line_space_t)cli->line_space;
  if (cli->has_error_measure) {
    io->error_measure = (sd_error_measure_t)cli->error_measure;
    io->error_explicit = 1;
  }
  if (cli->has_spread_factor)
    io->spread_factor = cli->spread_factor;
  if (cli->has_distance)
    io->distance = (sd_distance_t)cli->distance;
  io->compare = cli->compare;
  io->index = cli->index;
  if (io->index == SDR_INDEX_KDTREE) {
    /* usage errors (exit 2) before anything is rendered or written; the mode may come from the
     * scene file, hence here and not in the option parser */
    const char *bad = io->mode == SDR_MODE_COMPATIBLE
                          ? "mode compatible does not apply: a kd-tree cannot be made "
                            "conforming (use --mode on_demand or none)"
                      : io->cache_bytes > 0 ? "--cache-mb (or the scene's cache_mb) does not "
                                              "apply: the kd-tree has no LRU cache (the sd-tree "
                                              "only)"
                      : cli->dump_tree      ? "--dump does not apply: there is no kd-tree dump "
                                              "format (the sd-tree only)"
                      : cli->save_tree      ? "--save-tree does not apply: there is no kd-tree "
                                              "file format (the sd-tree only)"
                      : cli->load_tree      ? "--load-tree does not apply: there is no kd-tree "
                                              "file format (the sd-tree only)"
                                            : NULL;
    if (bad) {
      snprintf(err, errlen, "--index kdtree: %s", bad);
      return -1;
    }
  }
  io->record_pixels = cli->dump_tree != NULL; /* the camera view of sdinspect */
  return 0;
}

int
sdr_run_interp(const sdr_cli_t *cli, const sdr_scene_t *s, const sdr_write_opts_t *wo,
               const sdr_render_opts_t *ro, sdr_render_stats_t *st_out, char **json)
{
  char err[ERRLEN], path[4096];
  sdr_renderer_t *r0 = NULL;
  sdr_interp_t *ip = NULL;
  sdr_interp_opts_t io;
  char *frames_json = NULL;
  size_t frames_len = 0;
  FILE *fj = NULL;
  sdr_render_stats_t last_st;
  const char *out = cli->output != NULL ? cli->output : "-";
  int frames = cli->has_frames ? cli->frames : 1, f, rc = SDR_EXIT_FAILURE;

  memset(&last_st, 0, sizeof last_st);
  *json = NULL;
  if (sdr_interp_opts_from_cli(cli, s, &io, err, sizeof err) != 0) {
    fprintf(stderr, "sdray: error: %s\n", err);
    return SDR_EXIT_USAGE;
  }
  if (sdr_renderer_new(s, &r0, err, sizeof err) != 0 ||
      sdr_interp_new(r0, &io, &ip, err, sizeof err) != 0) {
    fprintf(stderr, "%s: error: %s\n", cli->scene_path, err);
    sdr_renderer_destroy(r0);
    return SDR_EXIT_SCENE;
  }
  if (cli->load_tree) {
    int n;
    sdr_interp_set_view(ip, r0);
    n = sdr_interp_load(ip, cli->load_tree, err, sizeof err);
    if (n < 0) {
      fprintf(stderr, "sdray: error: --load-tree: %s\n", err);
      goto done;
    }
    if (n == 0) {
      fprintf(stderr, "sdray: error: --load-tree: no file %s.px .. %s.nz exists\n", cli->load_tree,
              cli->load_tree);
      goto done;
    }
    if (!cli->quiet)
      fprintf(stderr, "sdray: loaded %d tree%s from %s.*\n", n, n == 1 ? "" : "s", cli->load_tree);
    {
      /* libsd keeps a dump's own parameters: say so when they are not the ones asked for */
      const sdr_interp_opts_t *used = sdr_interp_opts(ip);
      const char *unit = used->tolerance > 0.0 ? "tolerance" : "threshold";
      const double want = used->tolerance > 0.0 ? io.tolerance : io.threshold,
                   got = used->tolerance > 0.0 ? used->tolerance : used->threshold;
      if (got != want || used->depth != io.depth || used->distance != io.distance ||
          used->mode != io.mode || used->weight_color != io.weight_color ||
          used->weight_opacity != io.weight_opacity)
        fprintf(stderr,
                "sdray: warning: --load-tree: the trees were made with mode %s, %s %g, "
                "depth %d, weights %g/%g; those are used (not mode %s, %s %g, depth %d, "
                "weights %g/%g)\n",
                sdr_mode_name(used->mode), unit, got, used->depth, used->weight_color,
                used->weight_opacity, sdr_mode_name(io.mode), unit, want, io.depth, io.weight_color,
                io.weight_opacity);
    }
  }
  fj = open_memstream(&frames_json, &frames_len);
  if (!fj) {
    fprintf(stderr, "sdray: error: out of memory\n");
    goto done;
  }
  for (f = 0; f < frames; f++) {
    sdr_scene_t fs = *s; /* shallow: only the camera differs; nothing here is freed */
    sdr_renderer_t *rf = r0;
    sdr_image_t img = {0, 0, NULL};
    sdr_render_stats_t st;
    sdr_interp_stats_t ist;
    double refv[4], *ref = NULL;
    char comment[512];
    int bad;
    if ((cli->has_camera_step || cli->has_look_step) && f > 0) {
      const double *cs = cli->camera_step, *ls = cli->look_step; /* zero when not given */
      fs.camera.location.x += f * cs[0];
      fs.camera.location.y += f * cs[1];
      fs.camera.location.z += f * cs[2];
      fs.camera.look_at.x += f * (cs[0] + ls[0]);
      fs.camera.look_at.y += f * (cs[1] + ls[1]);
      fs.camera.look_at.z += f * (cs[2] + ls[2]);
      if (sdr_renderer_new(&fs, &rf, err, sizeof err) != 0) {
        fprintf(stderr, "sdray: error: frame %d: %s\n", f, err);
        goto done;
      }
    }
    memset(&st, 0, sizeof st);
    bad = sdr_interp_render(ip, rf, ro, &img, &st, err, sizeof err);
    if (rf != r0)
      sdr_renderer_destroy(rf);
    if (ro->progress)
      fputc('\n', stderr);
    if (bad != 0) {
      fprintf(stderr, "sdray: error: render failed: %s\n", err);
      sdr_image_free(&img);
      goto done;
    }
    last_st = st;
    if (frame_path(path, sizeof path, out, f, frames) != 0) {
      fprintf(stderr, "sdray: error: %s: file name too long\n", out);
      sdr_image_free(&img);
      goto done;
    }
    snprintf(comment, sizeof comment,
             "sdray %s, %s, mode %s, index %s, %d rays per pixel, frame %d", SD_VERSION_STRING,
             cli->scene_path, sdr_mode_name(s->settings.mode), sdr_index_name(io.index),
             s->settings.rays_per_pixel, f);
    {
      sdr_write_opts_t w = *wo;
      w.comment = comment;
      if (sdr_image_write(&img, &w, path, err, sizeof err) != 0) {
        fprintf(stderr, "sdray: error: %s\n", err);
        sdr_image_free(&img);
        goto done;
      }
    }
    if (cli->reference && f == 0) {
      if (sdr_print_reference(cli, &img, refv, err, sizeof err) != 0) {
        fprintf(stderr, "sdray: error: %s\n", err);
        sdr_image_free(&img);
        goto done;
      }
      ref = refv;
    }
    sdr_image_free(&img);
    sdr_interp_stats(ip, &ist);
    if (ist.unfinished && ist.prunes > 0)
      fprintf(stderr,
              "sdray: warning: %sthe cache budget (%.1f MiB per tree) cannot hold the conforming "
              "tree: refinement stopped after %d pass%s and all %lld rays were marched instead "
              "(--cache-mb 0: unbounded)\n",
              frames > 1 ? "this frame: " : "", sdr_interp_opts(ip)->cache_bytes / 1048576.0,
              ist.passes - 1, ist.passes == 2 ? "" : "es", ist.rays);
    else if (ist.unfinished)
      fprintf(stderr,
              "sdray: warning: %sthe mesh did not conform after %d refine passes: all %lld rays "
              "were marched instead\n",
              frames > 1 ? "this frame: " : "", ist.passes - 1, ist.rays);
    if (!cli->quiet && frames > 1)
      fprintf(stderr, "sdray: frame %d: %.3f s, %llu new samples, %lld of %lld rays interpolated\n",
              f, st.seconds, (unsigned long long)ist.new_samples, ist.interpolated, ist.rays);
    fputs(f == 0 ? "" : ", ", fj);
    sdr_interp_json(fj, sdr_interp_opts(ip), &ist, &st, f, sdr_peak_rss_kb(), ref);
  }
  if (fclose(fj) != 0) {
    fj = NULL;
    fprintf(stderr, "sdray: error: out of memory\n");
    goto done;
  }
  fj = NULL;
  if (cli->save_tree) {
    int n = sdr_interp_save(ip, cli->save_tree, err, sizeof err);
    if (n < 0) {
      fprintf(stderr, "sdray: error: --save-tree: %s\n", err);
      goto done;
    }
  }
  if (cli->dump_tree) {
    int cls;
    if (sdr_interp_dump(ip, cli->dump_tree, &cls, err, sizeof err) != 0) {
      fprintf(stderr, "sdray: error: --dump: %s\n", err);
      goto done;
    }
    if (!cli->quiet)
      fprintf(stderr, "sdray: wrote the %s tree to %s and its pixel map to %s.pixels\n",
              sdr_raymap_class_name(cls), cli->dump_tree, cli->dump_tree);
  }
  rc = SDR_EXIT_OK;
  *st_out = last_st;
  if (frames > 1) {
    /* one array of the frames' objects */
    size_t n = strlen(frames_json);
    char *arr = malloc(n + 3);
    if (!arr) {
      fprintf(stderr, "sdray: error: out of memory for the statistics\n");
      rc = SDR_EXIT_FAILURE;
      goto done;
    }
    arr[0] = '[';
    memcpy(arr + 1, frames_json, n);
    arr[n + 1] = ']';
    arr[n + 2] = '\0';
    *json = arr;
  } else {
    *json = frames_json;
    frames_json = NULL;
  }
done:
  if (fj)
    fclose(fj);
  free(frames_json);
  sdr_interp_destroy(ip);
  sdr_renderer_destroy(r0);
  return rc;
}
