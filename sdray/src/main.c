/* main.c: the sdray command line: parse options, load the scene, render, write the image.
 *
 * Order matters for the "no partial output" promise and for failing early: everything that
 * can be checked before the (long) render is checked first: options, the output name and
 * format, a terminal on stdout, the output directory (a probe file), the scene. The image
 * is written only after a successful render, atomically (image.h).
 */
#include <errno.h>
#include <math.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "cli.h"
#include "fileio.h"
#include "interp_cli.h"
#include "image.h"
#include "job.h"
#include "json.h"
#include "parser.h"
#include "render.h"
#include "scene.h"

#define ERRLEN 1024

/* ---- render modes ------------------------------------------------------------------------- */

typedef int (*render_fn)(const sdr_scene_t *s, const sdr_render_opts_t *o, sdr_image_t *img,
                         sdr_render_stats_t *st, char *err, size_t errlen);

/* The renderer of each mode, NULL while a mode is not implemented. The sd-tree modes plug in
 * here (and nowhere else in this file). */
static render_fn
mode_renderer(sdr_mode_t mode)
{
  switch (mode) {
  case SDR_MODE_MARCH: return sdr_render;
  case SDR_MODE_COMPATIBLE:
  case SDR_MODE_ON_DEMAND:
  case SDR_MODE_NONE: return NULL;
  }
  return NULL;
}

/* ---- progress bar ------------------------------------------------------------------------- */

typedef struct progress {
  FILE *fp;
  double t0; /* monotonic start time */
  int shown; /* last percentage drawn, -1 = none yet */
} progress_t;

static double
now_seconds(void)
{
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (double)ts.tv_sec + ts.tv_nsec * 1e-9;
}

/* Called by sdr_render from worker threads, never concurrently (render.h): no lock needed. */
static void
progress_update(void *user, double fraction)
{
  progress_t *p = user;
  enum { BAR = 40 };
  char bar[BAR + 1];
  int pct, i, fill;
  double el;
  if (!(fraction >= 0.0))
    fraction = 0.0;
  if (fraction > 1.0)
    fraction = 1.0;
  pct = (int)(fraction * 100.0);
  if (pct == p->shown)
    return;
  p->shown = pct;
  fill = (int)(fraction * BAR);
  for (i = 0; i < BAR; i++)
    bar[i] = i < fill ? '#' : '.';
  bar[BAR] = '\0';
  el = now_seconds() - p->t0;
  if (fraction > 0.0 && fraction < 1.0)
    fprintf(p->fp, "\rsdray: [%s] %3d%%  %.1f s, about %.0f s left ", bar, pct, el,
            el / fraction * (1.0 - fraction));
  else
    fprintf(p->fp, "\rsdray: [%s] %3d%%  %.1f s                ", bar, pct, el);
  fflush(p->fp);
}

/* The bar on stderr, unless --quiet or (without --progress) stderr is no terminal. */
static void
progress_setup(const sdr_cli_t *cli, sdr_render_opts_t *ro, progress_t *p)
{
  p->fp = stderr;
  p->t0 = now_seconds();
  p->shown = -1;
  if (!cli->quiet && (cli->progress || isatty(STDERR_FILENO))) {
    ro->progress = progress_update;
    ro->user = p;
  }
}

static void
progress_end(progress_t *p)
{
  if (p->shown >= 0)
    fputc('\n', p->fp);
}

/* ---- stats -------------------------------------------------------------------------------- */

/* The writers of json.h under the names this file has always used. */
static void
json_string(FILE *f, const char *s)
{
  sdr_json_string(f, s);
}
static void
json_number(FILE *f, double v)
{
  sdr_json_number(f, v);
}
#define json_range sdr_json_range

/* The --stats summary as one JSON object, with member "interp": extra when extra is not NULL.
 * Returns a malloc'd string, or NULL (out of memory). */
static char *
stats_json(const sdr_cli_t *cli, const sdr_scene_t *s, const sdr_write_opts_t *wo,
           const sdr_render_stats_t *st, const char *extra)
{
  char *text = NULL;
  size_t len = 0;
  FILE *f = open_memstream(&text, &len);
  const sdr_settings_t *set = &s->settings;
  if (f == NULL)
    return NULL;
  fputs("{\n  \"sdray\": ", f);
  json_string(f, SD_VERSION_STRING);
  fputs(",\n  \"scene\": ", f);
  json_string(f, cli->scene_path);
  fputs(",\n  \"output\": ", f);
  json_string(f, cli->output != NULL ? cli->output : "-");
  fprintf(f, ",\n  \"format\": \"%s\",\n", sdr_image_format_name(wo->format));
  if (wo->format == SDR_FORMAT_PNG)
    fprintf(f, "  \"bit_depth\": %d,\n", wo->png_bit_depth);
  fprintf(f, "  \"mode\": \"%s\",\n", sdr_mode_name(set->mode));
  fprintf(f, "  \"width\": %d,\n  \"height\": %d,\n", set->width, set->height);
  fprintf(f, "  \"samples_per_pixel\": %d,\n", set->rays_per_pixel);
  fprintf(f, "  \"threads\": %d,\n", st->threads);
  fputs("  \"seconds\": ", f);
  json_number(f, st->seconds);
  fprintf(f, ",\n  \"rays\": %lld,\n  \"steps\": %lld,\n", st->rays, st->steps);
  fputs("  \"steps_per_ray\": ", f);
  json_number(f, st->rays > 0 ? (double)st->steps / (double)st->rays : 0.0);
  fputs(",\n  \"seconds_per_ray\": ", f);
  json_number(f, st->rays > 0 ? st->seconds / (double)st->rays : 0.0);
  fputs(",\n", f);
  json_range(f, "color", st->color_min, st->color_max, st->color_mean, 0);
  json_range(f, "opacity", st->opacity_min, st->opacity_max, st->opacity_mean, extra == NULL);
  if (extra != NULL)
    fprintf(f, "  \"interp\": %s\n", extra);
  fputs("}\n", f);
  if (ferror(f)) {
    fclose(f);
    free(text);
    return NULL;
  }
  fclose(f);
  return text;
}

/* ---- main --------------------------------------------------------------------------------- */

static int
usage_error(const char *msg)
{
  fprintf(stderr, "sdray: error: %s\n", msg);
  return SDR_EXIT_USAGE;
}

/* sdr_file_check_writable of path + suffix (e.g. the dump's FILE.pixels). */
static int
check_writable_suffixed(const char *path, const char *suffix, char *err, size_t errlen)
{
  char buf[4096];
  int n = snprintf(buf, sizeof buf, "%s%s", path, suffix);
  if (n < 0 || (size_t)n >= sizeof buf) {
    snprintf(err, errlen, "%s%s: file name too long", path, suffix);
    return -1;
  }
  return sdr_file_check_writable(buf, err, errlen);
}

/* Options that do nothing in mode march (the mode may come from the scene file, or from a scene
 * without media): the ones that promise a file or a camera path are usage errors, the tuning
 * ones a warning. 0, or SDR_EXIT_USAGE with the message printed. */
static int
check_march_options(const sdr_cli_t *cli, const char *why)
{
  const char *bad = cli->dump_tree         ? "--dump"
                    : cli->save_tree       ? "--save-tree"
                    : cli->load_tree       ? "--load-tree"
                    : cli->has_frames      ? "--frames"
                    : cli->has_camera_step ? "--camera-step"
                    : cli->has_look_step   ? "--look-step"
                                           : NULL;
  char tuning[512] = "";
  if (bad) {
    fprintf(stderr,
            "sdray: error: %s needs an interpolating mode (--mode compatible, on_demand "
            "or none): %s\n",
            bad, why);
    return SDR_EXIT_USAGE;
  }
  if (cli->has_threshold)
    strcat(tuning, " --threshold");
  if (cli->has_depth)
    strcat(tuning, " --depth");
  if (cli->has_cache_mb)
    strcat(tuning, " --cache-mb");
  if (cli->has_passes)
    strcat(tuning, " --passes");
  if (cli->has_distance)
    strcat(tuning, " --distance");
  if (cli->has_weight_color)
    strcat(tuning, " --weight-color");
  if (cli->has_weight_opacity)
    strcat(tuning, " --weight-opacity");
  if (cli->has_tolerance)
    strcat(tuning, " --tolerance");
  if (cli->has_min_rays)
    strcat(tuning, " --min-rays");
  if (cli->has_max_rays)
    strcat(tuning, " --max-rays");
  if (cli->has_budget)
    strcat(tuning, " --budget");
  if (cli->has_light_guard)
    strcat(tuning, " --light-guard");
  if (cli->has_spread_factor)
    strcat(tuning, " --spread-factor");
  if (cli->has_line_space)
    strcat(tuning, " --line-space");
  if (cli->has_error_measure)
    strcat(tuning, " --error-measure");
  if (cli->paper)
    strcat(tuning, " --paper");
  if (cli->compare)
    strcat(tuning, " --compare");
  if (cli->index != SDR_INDEX_SDTREE)
    strcat(tuning, " --index");
  if (tuning[0])
    fprintf(stderr, "sdray: warning:%s: no effect in mode march (%s)\n", tuning, why);
  return 0;
}

/* Text on stdout (--help, --version, --dump-scene) must reach its reader too. */
static int
finish_stdout(void)
{
  if (fflush(stdout) != 0 || ferror(stdout)) {
    int e = errno;
    fprintf(stderr, "sdray: error: <stdout>: write failed: %s\n",
            e == EPIPE ? "broken pipe (the reading end was closed)" : strerror(e ? e : EIO));
    return SDR_EXIT_FAILURE;
  }
  return SDR_EXIT_OK;
}

static int
run(const sdr_cli_t *cli)
{
  char err[ERRLEN];
  sdr_write_opts_t wo;
  sdr_scene_t scene;
  sdr_render_opts_t ro;
  sdr_render_stats_t st;
  sdr_image_t img = {0, 0, NULL};
  progress_t prog;
  render_fn render;
  char comment[512];
  char *interp_json = NULL; /* the sd-tree modes' "interp" value for --stats */
  const char *out = cli->output != NULL ? cli->output : "-";
  int rc, to_stdout = strcmp(out, "-") == 0;

  if (!cli->dump_scene) {
    if (sdr_cli_write_opts(cli, &wo, err, sizeof err) != SDR_EXIT_OK)
      return usage_error(err);
    if (to_stdout && isatty(STDOUT_FILENO))
      return usage_error("refusing to write a binary image to a terminal: redirect stdout "
                         "(sdray scene.sds > out.exr) or use -o FILE");
    if (to_stdout && cli->stats_path != NULL && strcmp(cli->stats_path, "-") == 0)
      return usage_error("--stats=- and the image both on stdout: give -o FILE or --stats");
    if (cli->has_frames && to_stdout)
      return usage_error("--frames needs -o FILE (the frames are FILE01.ext, FILE02.ext, ... as "
                         "POV-Ray names them)");
    /* fail before the render, not after it, when an output cannot be created: the image, the
     * stats, the dump and its pixel map, the saved trees (all in one directory: PREFIX.px) */
    if (sdr_file_check_writable(out, err, sizeof err) != 0 ||
        (cli->stats_path != NULL && sdr_file_check_writable(cli->stats_path, err, sizeof err)) ||
        (cli->dump_tree != NULL && check_writable_suffixed(cli->dump_tree, "", err, sizeof err)) ||
        (cli->dump_tree != NULL &&
         check_writable_suffixed(cli->dump_tree, ".pixels", err, sizeof err)) ||
        (cli->save_tree != NULL &&
         check_writable_suffixed(cli->save_tree, ".px", err, sizeof err))) {
      fprintf(stderr, "sdray: error: %s\n", err);
      return SDR_EXIT_FAILURE;
    }
    /* an input that cannot be read fails now, not after the render */
    if (cli->reference != NULL) {
      int fd;
      long long size;
      if (sdr_file_open_input(cli->reference, 0, &fd, &size, err, sizeof err) != 0) {
        fprintf(stderr, "sdray: error: --reference: %s\n", err);
        return SDR_EXIT_FAILURE;
      }
      close(fd);
    }
    /* every output is staged and replaces its target only when all of them are complete
     * (main commits): a failure anywhere leaves no file */
    sdr_outputs_begin();
  }

  if (sdr_job_wanted(cli)) { /* frames, a clock, a crop: job.h */
    sdr_render_opts_init(&ro);
    progress_setup(cli, &ro, &prog);
    return sdr_run_job(cli, cli->dump_scene ? NULL : &wo, &ro);
  }
  sdr_scene_init(&scene); /* so that freeing is safe whatever the loader did */
  if (sdr_scene_load(cli->scene_path, &scene, err, sizeof err) != 0) {
    fprintf(stderr, "%s\n", err); /* already "file:line:col: error: ..." */
    sdr_scene_free(&scene);
    return SDR_EXIT_SCENE;
  }
  if (scene.warnings)
    fputs(scene.warnings, stderr);
  sdr_cli_apply(cli, &scene.settings);
  if (cli->dump_scene) {
    sdr_scene_print(&scene, stdout);
    sdr_scene_free(&scene);
    return finish_stdout();
  }
  render = mode_renderer(scene.settings.mode);
  if (render == NULL && !scene.media.present) {
    /* nothing to interpolate: the march of every ray is exact and costs nothing */
    fprintf(stderr,
            "%s: warning: mode %s: the scene has no media, so there is nothing to "
            "interpolate; rendering as march\n",
            cli->scene_path, sdr_mode_name(scene.settings.mode));
    scene.settings.mode = SDR_MODE_MARCH;
    render = mode_renderer(scene.settings.mode);
    rc = check_march_options(cli, "the scene has no media");
  } else {
    rc = render != NULL ? check_march_options(cli, "the mode is march") : 0;
  }
  if (rc != 0) {
    sdr_scene_free(&scene);
    return rc;
  }

  sdr_render_opts_init(&ro);
  ro.threads = scene.settings.threads;
  if (ro.threads <= 0) {
    long n = sysconf(_SC_NPROCESSORS_ONLN);
    ro.threads = n >= 1 && n <= SDR_CLI_MAX_THREADS ? (int)n : 1;
  }
  progress_setup(cli, &ro, &prog);
  memset(&st, 0, sizeof st);
  if (render == NULL) { /* the sd-tree modes write their own image(s) */
    rc = sdr_run_interp(cli, &scene, &wo, &ro, &st, &interp_json);
    if (rc != SDR_EXIT_OK) {
      sdr_scene_free(&scene);
      return rc;
    }
    goto stats;
  }
  rc = render(&scene, &ro, &img, &st, err, sizeof err);
  if (rc == 0 && ro.progress != NULL)
    progress_update(&prog, 1.0); /* the bar ends at 100% whatever the renderer reported */
  progress_end(&prog);
  if (rc != 0) {
    fprintf(stderr, "sdray: error: render failed: %s\n", err);
    sdr_image_free(&img);
    sdr_scene_free(&scene);
    return SDR_EXIT_FAILURE;
  }

  snprintf(comment, sizeof comment, "sdray %s, %s, mode %s, %d rays per pixel", SD_VERSION_STRING,
           cli->scene_path, sdr_mode_name(scene.settings.mode), scene.settings.rays_per_pixel);
  wo.comment = comment;
  rc = SDR_EXIT_OK;
  if (cli->reference != NULL && sdr_print_reference(cli, &img, NULL, err, sizeof err) != 0) {
    fprintf(stderr, "sdray: error: --reference: %s\n", err);
    rc = SDR_EXIT_FAILURE;
  }
  if (rc == SDR_EXIT_OK && sdr_image_write(&img, &wo, out, err, sizeof err) != 0) {
    fprintf(stderr, "sdray: error: %s\n", err);
    rc = SDR_EXIT_FAILURE;
  }
stats:
  if (rc == SDR_EXIT_OK && cli->stats) {
    char *json = stats_json(cli, &scene, &wo, &st, interp_json);
    if (json == NULL) {
      fprintf(stderr, "sdray: error: out of memory for the statistics\n");
      rc = SDR_EXIT_FAILURE;
    } else if (cli->stats_path != NULL) {
      if (sdr_file_write_atomic(cli->stats_path, json, strlen(json), err, sizeof err) != 0) {
        fprintf(stderr, "sdray: error: %s\n", err);
        rc = SDR_EXIT_FAILURE;
      }
    } else {
      fputs(json, stderr);
    }
    free(json);
  }
  free(interp_json);
  sdr_image_free(&img);
  sdr_scene_free(&scene);
  return rc;
}

int
main(int argc, char **argv)
{
  sdr_cli_t cli;
  char err[ERRLEN];

  int rc;
  /* a closed pipe on stdout must be an error message and exit code 1, not a silent death; so
   * must a file size limit (ulimit -f): write() then fails with EFBIG, which is reported, and
   * the temporary is removed */
  signal(SIGPIPE, SIG_IGN);
  signal(SIGXFSZ, SIG_IGN);
  if (sdr_cli_parse(argc, argv, &cli, err, sizeof err) != SDR_EXIT_OK)
    return usage_error(err);
  if (cli.help) {
    sdr_cli_usage(stdout);
    return finish_stdout();
  }
  if (cli.version) {
    printf("sdray %s\n", SD_VERSION_STRING);
    return finish_stdout();
  }
  rc = run(&cli);
  if (sdr_outputs_active()) {
    if (rc == SDR_EXIT_OK && sdr_outputs_commit(err, sizeof err) != 0) {
      fprintf(stderr, "sdray: error: %s\n", err);
      rc = SDR_EXIT_FAILURE;
    }
    sdr_outputs_abort(); /* after a failure: nothing replaces a target */
  }
  return rc;
}
