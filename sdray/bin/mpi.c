/* sdray-mpi: one render across the ranks of an MPI job.
 *
 * Every rank reads the scene itself (a shared file system, as on any cluster) and renders with
 * its own threads and its own trees (job.h), kept across the tiles and frames it renders. Rank 0
 * cuts every frame (or its --region) into tiles and hands them out one at a time to whichever
 * rank asks next; it renders tiles too, in a thread of its own, while its main thread, the only
 * one that calls MPI, answers the other ranks, pastes their tiles and writes each frame when
 * its last tile is in (atomically, as sdray does). A failure on any rank is reported by rank 0
 * ("sdray-mpi: error: rank R: ...") and ends the whole job with MPI_Abort before anything of
 * that frame is written; a rank that dies (a signal, a lost node) makes mpirun end the job.
 *
 * The image: march and compatible tiles are the pixels of the whole single-process render
 * (compatible: every rank refines its trees for the whole frame first), so the image is the
 * same for any number of ranks; on-demand tiles depend on which rank rendered what before.
 */
#include <errno.h>
#include <math.h>
#include <mpi.h>
#include <pthread.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <time.h>
#include <unistd.h>

#include "cli.h"
#include "fileio.h"
#include "interp_cli.h"
#include "job.h"
#include "json.h"

#define ERRLEN 1024
#define MAX_TILE 4096

enum { TAG_WORK = 1, TAG_STOP = 2, TAG_RESULT = 3, TAG_PIXELS = 4, TAG_ERROR = 5, TAG_FINAL = 6 };

/* One piece of work: a crop of a frame. */
typedef struct unit {
  int frame;
  int box[4];
} unit_t;

/* What a rank reports with each tile, as doubles (one MPI message). */
enum {
  R_UNIT,
  R_SECONDS,
  R_RAYS,
  R_STEPS,
  R_CMIN,
  R_CMAX,
  R_CSUM,
  R_OMIN,
  R_OMAX,
  R_OSUM,
  R_THREADS,
  R_NEW_SAMPLES,
  R_REUSED,
  R_INTERPOLATED,
  R_MEETING,
  R_M_DEPTH,
  R_M_NOT_FINAL,
  R_M_EYE,
  R_M_CLIPPED,
  R_HANGING,
  R_CPU,
  R_COUNT
};

/* What a rank reports when it is told to stop: its trees as they are, and its CPU time. */
enum { F_SAMPLES_HELD, F_TREE_PEAK, F_CPU, F_COUNT };

static double
now_seconds(void)
{
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (double)ts.tv_sec + 1e-9 * ts.tv_nsec;
}

static double
cpu_seconds(void)
{
  struct rusage ru;
  if (getrusage(RUSAGE_SELF, &ru) != 0)
    return 0.0;
  return (double)ru.ru_utime.tv_sec + 1e-6 * ru.ru_utime.tv_usec + (double)ru.ru_stime.tv_sec +
         1e-6 * ru.ru_stime.tv_usec;
}

/* ---- options ------------------------------------------------------------------------------ */

typedef struct mpi_opts {
  int tile_w, tile_h; /* --tile WxH, default 64x64 */
} mpi_opts_t;

/* Take sdray-mpi's own options out of argv (kept in order), so that the rest is sdray's. */
static int
take_own_options(int *argc, char **argv, mpi_opts_t *mo, char *err, size_t n)
{
  int i, k = 1;
  mo->tile_w = mo->tile_h = 64;
  for (i = 1; i < *argc; i++) {
    const char *a = argv[i], *v = NULL;
    if (strcmp(a, "--") == 0) {
      while (i < *argc)
        argv[k++] = argv[i++];
      break;
    }
    if (strcmp(a, "--tile") == 0) {
      if (i + 1 >= *argc) {
        snprintf(err, n, "--tile needs a value (WxH)");
        return -1;
      }
      v = argv[++i];
    } else if (strncmp(a, "--tile=", 7) == 0) {
      v = a + 7;
    } else {
      argv[k++] = argv[i];
      continue;
    }
    {
      char tail;
      if (sscanf(v, "%dx%d%c", &mo->tile_w, &mo->tile_h, &tail) != 2 || mo->tile_w < 1 ||
          mo->tile_h < 1 || mo->tile_w > MAX_TILE || mo->tile_h > MAX_TILE) {
        snprintf(err, n, "--tile: expected WxH with sides 1 to %d (e.g. 64x64), got '%s'", MAX_TILE,
                 v);
        return -1;
      }
    }
  }
  *argc = k;
  argv[k] = NULL;
  return 0;
}

static void
usage(FILE *fp)
{
  fputs("usage: mpirun [-np N] sdray-mpi [--tile WxH] [sdray options] scene.sds\n"
        "\n"
        "Renders one image (or --frames A-B) across the ranks of an MPI job: rank 0 hands out\n"
        "tiles (default 64x64, --tile WxH) to the ranks as they ask, every rank renders with\n"
        "its own threads (-t) and sd-trees, rank 0 assembles and writes the images. march and\n"
        "compatible images equal sdray's for any number of ranks. Any rank's failure ends the\n"
        "job with an error and no image of the failed frame. Not available here: --dump,\n"
        "--save-tree (every rank has trees of its own); --load-tree is read by every rank.\n"
        "See docs/farm.md (Slurm: srun, sbatch arrays of frame ranges).\n"
        "\n",
        fp);
  sdr_cli_usage(fp);
}

/* ---- the shared state of rank 0 ------------------------------------------------------------ */

/* A frame being assembled. */
typedef struct frame_buf {
  sdr_image_t img; /* the frame's box */
  int tiles, done;
  int written;
} frame_buf_t;

typedef struct per_rank {
  long tiles;
  double busy, cpu, rays, new_samples, reused, interpolated, meeting, samples_held, tree_peak;
} per_rank_t;

typedef struct farm {
  const sdr_cli_t *cli;
  int ranks;
  unit_t *units;
  int n_units, per_frame; /* every frame has per_frame units, frame by frame in units[] */
  int *lo, *hi;           /* [frame * ranks + rank]: the units of a frame's band of rows that
                             * rank owns and has not taken yet, lo <= u < hi */
  int frame_lo;           /* the first frame with units left */
  int first_frame, nframes;
  int box[4]; /* the frames' box (the --region, or the whole image) */
  frame_buf_t *frames;
  per_rank_t *rank;
  double res_sum[R_COUNT]; /* sums over tiles */
  double cmin, cmax, omin, omax;
  long results;
  int threads;
  pthread_mutex_t lock;
  /* the local renderer (rank 0's thread) */
  int local_done, local_failed;
  char local_msg[ERRLEN];
} farm_t;

/* Make frame f's buffer (the lock held). 0 or -1. */
static int
frame_alloc(farm_t *fm, int f)
{
  frame_buf_t *b = &fm->frames[f - fm->first_frame];
  char err[256];
  if (b->img.rgba)
    return 0;
  return sdr_image_init(&b->img, fm->box[2] - fm->box[0], fm->box[3] - fm->box[1], err, sizeof err);
}

/* Paste a tile's pixels and count its results (the lock held). */
static int
farm_take(farm_t *fm, int rank, const double *res, const float *px)
{
  const unit_t *u = &fm->units[(int)res[R_UNIT]];
  frame_buf_t *b = &fm->frames[u->frame - fm->first_frame];
  per_rank_t *pr = &fm->rank[rank];
  int w = u->box[2] - u->box[0], h = u->box[3] - u->box[1], y, k;
  if (frame_alloc(fm, u->frame) != 0)
    return -1;
  for (y = 0; y < h; y++)
    memcpy(b->img.rgba + 4 * ((size_t)(u->box[1] - fm->box[1] + y) * b->img.width +
                              (size_t)(u->box[0] - fm->box[0])),
           px + 4 * (size_t)y * w, 4 * sizeof(float) * (size_t)w);
  b->done++;
  for (k = 0; k < R_COUNT; k++)
    fm->res_sum[k] += res[k];
  if (fm->results++ == 0) {
    fm->cmin = res[R_CMIN], fm->cmax = res[R_CMAX];
    fm->omin = res[R_OMIN], fm->omax = res[R_OMAX];
  }
  if (res[R_CMIN] < fm->cmin)
    fm->cmin = res[R_CMIN];
  if (res[R_CMAX] > fm->cmax)
    fm->cmax = res[R_CMAX];
  if (res[R_OMIN] < fm->omin)
    fm->omin = res[R_OMIN];
  if (res[R_OMAX] > fm->omax)
    fm->omax = res[R_OMAX];
  fm->threads = (int)res[R_THREADS];
  pr->tiles++;
  pr->busy += res[R_SECONDS];
  pr->cpu = res[R_CPU]; /* cumulative; the final report replaces it */
  pr->rays += res[R_RAYS];
  pr->new_samples += res[R_NEW_SAMPLES];
  pr->reused += res[R_REUSED];
  pr->interpolated += res[R_INTERPOLATED];
  pr->meeting += res[R_MEETING];
  return 0;
}

/* A rank's final report (F_*), of job j (NULL: none). */
static void
final_report(const sdr_job_t *j, double fin[F_COUNT])
{
  memset(fin, 0, F_COUNT * sizeof *fin);
  if (j && sdr_job_interp(j)) {
    sdr_interp_stats_t is;
    sdr_interp_stats(sdr_job_interp(j), &is); /* O(nodes): once per rank */
    fin[F_SAMPLES_HELD] = (double)is.samples;
    fin[F_TREE_PEAK] = (double)is.peak_bytes;
  }
  fin[F_CPU] = cpu_seconds();
}

static void
farm_final(farm_t *fm, int rank, const double fin[F_COUNT])
{
  per_rank_t *pr = &fm->rank[rank];
  pr->samples_held = fin[F_SAMPLES_HELD];
  pr->tree_peak = fin[F_TREE_PEAK];
  pr->cpu = fin[F_CPU];
}

/* The next unit for rank r, or -1 (the lock held). Every frame's tiles are cut into one band of
 * rows per rank, so that a rank's tree serves one part of the image (its lines mostly), as the
 * tiles of a farm do; a rank whose band is done takes the last tile of the band with most left
 * (the other end from its owner's), so the work stays dynamic. Frames go in order. */
static int
farm_next(farm_t *fm, int r)
{
  for (; fm->frame_lo < fm->nframes; fm->frame_lo++) {
    int *lo = fm->lo + (size_t)fm->frame_lo * fm->ranks,
        *hi = fm->hi + (size_t)fm->frame_lo * fm->ranks;
    int best = -1, c;
    if (lo[r] < hi[r])
      return lo[r]++;
    for (c = 0; c < fm->ranks; c++)
      if (hi[c] > lo[c] && (best < 0 || hi[c] - lo[c] > hi[best] - lo[best]))
        best = c;
    if (best >= 0)
      return --hi[best];
  }
  return -1;
}

/* ---- rendering a unit (every rank) --------------------------------------------------------- */

/* Render unit u with job j (moving it to u's frame when needed): the pixels in *img, the report
 * in res. Returns an exit code with msg. */
static int
render_unit(sdr_job_t *j, const unit_t *u, int index, const sdr_render_opts_t *ro, sdr_image_t *img,
            double res[R_COUNT], char *msg, size_t n)
{
  sdr_render_stats_t st;
  int rc;
  memset(res, 0, R_COUNT * sizeof *res);
  memset(&st, 0, sizeof st);
  if (sdr_job_frame_number(j) != u->frame &&
      (rc = sdr_job_frame(j, u->frame, msg, n)) != SDR_EXIT_OK)
    return rc;
  if ((rc = sdr_job_render(j, u->box, ro, img, &st, msg, n)) != SDR_EXIT_OK)
    return rc;
  res[R_UNIT] = index;
  res[R_SECONDS] = st.seconds;
  res[R_RAYS] = (double)st.rays;
  res[R_STEPS] = (double)st.steps;
  res[R_CMIN] = st.color_min, res[R_CMAX] = st.color_max;
  res[R_CSUM] = st.color_mean * (double)st.rays;
  res[R_OMIN] = st.opacity_min, res[R_OMAX] = st.opacity_max;
  res[R_OSUM] = st.opacity_mean * (double)st.rays;
  res[R_THREADS] = st.threads;
  if (sdr_job_interp(j)) {
    sdr_interp_stats_t is;
    sdr_interp_counters(sdr_job_interp(j), &is); /* O(threads): every tile */
    res[R_NEW_SAMPLES] = (double)is.new_samples;
    res[R_REUSED] = (double)is.reused_samples;
    res[R_INTERPOLATED] = (double)is.interpolated;
    res[R_MEETING] = (double)is.rays;
    res[R_M_DEPTH] = (double)is.marched_depth;
    res[R_M_NOT_FINAL] = (double)is.marched_not_final;
    res[R_M_EYE] = (double)is.marched_eye_inside;
    res[R_M_CLIPPED] = (double)is.marched_clipped;
    res[R_HANGING] = (double)is.hanging_answers;
  }
  res[R_CPU] = cpu_seconds();
  return SDR_EXIT_OK;
}

/* ---- workers (ranks 1..) ------------------------------------------------------------------ */

static int
worker(const sdr_cli_t *cli, int rank)
{
  sdr_job_t *j = NULL;
  sdr_render_opts_t ro;
  char msg[ERRLEN];
  int rc = sdr_job_new(cli, 0, &j, msg, sizeof msg);
  sdr_render_opts_init(&ro);
  for (;;) {
    int w[6];
    unit_t u;
    MPI_Status ms;
    sdr_image_t img = {0, 0, NULL};
    double res[R_COUNT];
    if (rc == SDR_EXIT_OK) {
      MPI_Recv(w, 6, MPI_INT, 0, MPI_ANY_TAG, MPI_COMM_WORLD, &ms);
      if (ms.MPI_TAG == TAG_STOP) {
        double fin[F_COUNT];
        final_report(j, fin);
        MPI_Send(fin, F_COUNT, MPI_DOUBLE, 0, TAG_FINAL, MPI_COMM_WORLD);
        break;
      }
      u.frame = w[1];
      memcpy(u.box, w + 2, sizeof u.box);
      rc = render_unit(j, &u, w[0], &ro, &img, res, msg, sizeof msg);
    }
    if (rc != SDR_EXIT_OK) {
      /* rank 0 prints it and ends the job (MPI_Abort): this rank waits for that */
      int len = (int)strlen(msg) + 1;
      char head[ERRLEN + 64];
      snprintf(head, sizeof head, "%c%s", (char)rc, msg);
      MPI_Send(head, len + 1, MPI_CHAR, 0, TAG_ERROR, MPI_COMM_WORLD);
      MPI_Recv(w, 6, MPI_INT, 0, MPI_ANY_TAG, MPI_COMM_WORLD, &ms);
      sdr_image_free(&img);
      break;
    }
    (void)rank;
    MPI_Send(res, R_COUNT, MPI_DOUBLE, 0, TAG_RESULT, MPI_COMM_WORLD);
    MPI_Send(img.rgba, 4 * img.width * img.height, MPI_FLOAT, 0, TAG_PIXELS, MPI_COMM_WORLD);
    sdr_image_free(&img);
  }
  sdr_job_destroy(j);
  return rc;
}

/* ---- rank 0 -------------------------------------------------------------------------------- */

static void *
local_renderer(void *arg)
{
  farm_t *fm = arg;
  sdr_job_t *j = NULL;
  sdr_render_opts_t ro;
  char msg[ERRLEN];
  int rc = sdr_job_new(fm->cli, SDR_JOB_WARN, &j, msg, sizeof msg);
  sdr_render_opts_init(&ro);
  while (rc == SDR_EXIT_OK) {
    sdr_image_t img = {0, 0, NULL};
    double res[R_COUNT];
    int u;
    pthread_mutex_lock(&fm->lock);
    u = farm_next(fm, 0);
    pthread_mutex_unlock(&fm->lock);
    if (u < 0)
      break;
    rc = render_unit(j, &fm->units[u], u, &ro, &img, res, msg, sizeof msg);
    pthread_mutex_lock(&fm->lock);
    if (rc == SDR_EXIT_OK && farm_take(fm, 0, res, img.rgba) != 0) {
      snprintf(msg, sizeof msg, "sdray: error: out of memory for a frame");
      rc = SDR_EXIT_FAILURE;
    }
    pthread_mutex_unlock(&fm->lock);
    sdr_image_free(&img);
  }
  pthread_mutex_lock(&fm->lock);
  if (rc != SDR_EXIT_OK) {
    fm->local_failed = rc;
    snprintf(fm->local_msg, sizeof fm->local_msg, "%s", msg);
  } else {
    double fin[F_COUNT];
    final_report(j, fin);
    farm_final(fm, 0, fin);
  }
  fm->local_done = 1;
  pthread_mutex_unlock(&fm->lock);
  sdr_job_destroy(j);
  return NULL;
}

/* End the whole job: the message of the rank that failed, exit code rc everywhere. */
static void
fail_job(int rank, int rc, const char *msg)
{
  /* the rank's message may carry its own prefix: one is enough */
  if (strncmp(msg, "sdray: error: ", 14) == 0)
    msg += 14;
  else if (strncmp(msg, "sdray-mpi: error: ", 18) == 0)
    msg += 18;
  fprintf(stderr, "sdray-mpi: error: rank %d: %s\n", rank, msg);
  fflush(stderr);
  MPI_Abort(MPI_COMM_WORLD, rc);
  exit(rc); /* not reached */
}

/* Hand unit u (or the stop, u < 0) to rank r. */
static void
send_unit(const farm_t *fm, int r, int u)
{
  int w[6] = {u, 0, 0, 0, 0, 0};
  if (u >= 0) {
    w[1] = fm->units[u].frame;
    memcpy(w + 2, fm->units[u].box, sizeof fm->units[u].box);
  }
  MPI_Send(w, 6, MPI_INT, r, u >= 0 ? TAG_WORK : TAG_STOP, MPI_COMM_WORLD);
}

static void
progress(const farm_t *fm, double t0, int *shown)
{
  double frac = fm->n_units ? (double)fm->results / fm->n_units : 1.0, el = now_seconds() - t0;
  int pct = (int)(frac * 100.0);
  if (pct == *shown)
    return;
  *shown = pct;
  if (frac > 0.0 && frac < 1.0)
    fprintf(stderr, "\rsdray-mpi: %3d%%  %ld of %d tiles, %d ranks, %.1f s, about %.0f s left ",
            pct, fm->results, fm->n_units, fm->ranks, el, el / frac * (1.0 - frac));
  else
    fprintf(stderr, "\rsdray-mpi: %3d%%  %ld of %d tiles, %d ranks, %.1f s                 ", pct,
            fm->results, fm->n_units, fm->ranks, el);
  fflush(stderr);
}

/* The --stats object of the whole job. */
static char *
farm_json(const farm_t *fm, const sdr_job_t *plan, const sdr_write_opts_t *wo, double wall)
{
  const sdr_cli_t *c = fm->cli;
  const sdr_scene_t *s = sdr_job_scene(plan);
  const double *t = fm->res_sum;
  char *text = NULL;
  size_t len = 0;
  int r;
  FILE *f = open_memstream(&text, &len);
  if (!f)
    return NULL;
  sdr_job_stats_head(f, c, "sdray-mpi", wo, &s->settings);
  fprintf(f, "  \"region\": [%d, %d, %d, %d],\n", fm->box[0], fm->box[1], fm->box[2], fm->box[3]);
  fprintf(f, "  \"samples_per_pixel\": %d,\n", s->settings.rays_per_pixel);
  fprintf(f, "  \"ranks\": %d,\n  \"threads\": %d,\n", fm->ranks, fm->threads);
  fprintf(f, "  \"frames\": %d,\n  \"tiles\": %d,\n", fm->nframes, fm->n_units);
  fputs("  \"seconds\": ", f);
  sdr_json_number(f, wall);
  fputs(",\n  \"busy_seconds\": ", f);
  sdr_json_number(f, t[R_SECONDS]);
  fprintf(f, ",\n  \"rays\": %.0f,\n  \"steps\": %.0f,\n", t[R_RAYS], t[R_STEPS]);
  sdr_json_range(f, "color", fm->cmin, fm->cmax, t[R_RAYS] > 0 ? t[R_CSUM] / t[R_RAYS] : 0.0, 0);
  sdr_json_range(f, "opacity", fm->omin, fm->omax, t[R_RAYS] > 0 ? t[R_OSUM] / t[R_RAYS] : 0.0, 0);
  if (sdr_job_interp_opts(plan)) {
    fprintf(f,
            "  \"interp\": {\"new_samples\": %.0f, \"reused_samples\": %.0f, "
            "\"rays_meeting_box\": %.0f, \"interpolated\": %.0f, \"marched_depth\": %.0f, "
            "\"marched_not_final\": %.0f, \"marched_eye_inside\": %.0f, "
            "\"marched_clipped\": %.0f, \"hanging_answers\": %.0f},\n",
            t[R_NEW_SAMPLES], t[R_REUSED], t[R_MEETING], t[R_INTERPOLATED], t[R_M_DEPTH],
            t[R_M_NOT_FINAL], t[R_M_EYE], t[R_M_CLIPPED], t[R_HANGING]);
  }
  fputs("  \"per_rank\": [", f);
  for (r = 0; r < fm->ranks; r++) {
    const per_rank_t *p = &fm->rank[r];
    fprintf(f,
            "%s\n    {\"rank\": %d, \"tiles\": %ld, \"busy_seconds\": %.6f, "
            "\"cpu_seconds\": %.3f, \"rays\": %.0f, \"new_samples\": %.0f, "
            "\"reused_samples\": %.0f, \"interpolated\": %.0f, \"samples_held\": %.0f, "
            "\"tree_peak_bytes\": %.0f}",
            r ? "," : "", r, p->tiles, p->busy, p->cpu, p->rays, p->new_samples, p->reused,
            p->interpolated, p->samples_held, p->tree_peak);
  }
  fputs("\n  ]\n}\n", f);
  if (fclose(f) != 0) {
    free(text);
    return NULL;
  }
  return text;
}

/* Everything sdray checks before it renders (rank 0): 0, or an exit code with msg. */
static int
preflight(const sdr_cli_t *c, sdr_write_opts_t *wo, char *msg, size_t n)
{
  const char *out = c->output ? c->output : "-";
  char err[ERRLEN];
  int to_stdout = strcmp(out, "-") == 0;
  if (c->dump_tree || c->save_tree) {
    snprintf(msg, n,
             "sdray-mpi: error: %s does not apply: every rank has trees of its own "
             "(use sdray)",
             c->dump_tree ? "--dump" : "--save-tree");
    return SDR_EXIT_USAGE;
  }
  if (c->dump_scene) {
    snprintf(msg, n, "sdray-mpi: error: --dump-scene: use sdray");
    return SDR_EXIT_USAGE;
  }
  if (sdr_cli_write_opts(c, wo, err, sizeof err) != SDR_EXIT_OK) {
    snprintf(msg, n, "sdray-mpi: error: %.900s", err);
    return SDR_EXIT_USAGE;
  }
  if (to_stdout && isatty(STDOUT_FILENO)) {
    snprintf(msg, n,
             "sdray-mpi: error: refusing to write a binary image to a terminal: give "
             "-o FILE");
    return SDR_EXIT_USAGE;
  }
  if (to_stdout && c->has_frames) {
    snprintf(msg, n, "sdray-mpi: error: --frames needs -o FILE");
    return SDR_EXIT_USAGE;
  }
  if (sdr_file_check_writable(out, err, sizeof err) != 0 ||
      (c->stats_path && sdr_file_check_writable(c->stats_path, err, sizeof err) != 0)) {
    snprintf(msg, n, "sdray-mpi: error: %.900s", err);
    return SDR_EXIT_FAILURE;
  }
  return SDR_EXIT_OK;
}

/* The units: every frame's box in tiles, row by row; the frames' box in fm->box. */
static int
plan_units(farm_t *fm, sdr_job_t *plan, const mpi_opts_t *mo, char *msg, size_t n)
{
  const sdr_sequence_t *q = sdr_job_sequence(plan);
  char err[ERRLEN];
  int f, x, y, k = 0, rc, per;
  const sdr_settings_t *s;
  if ((rc = sdr_job_frame(plan, q->first, msg, n)) != SDR_EXIT_OK)
    return rc;
  s = &sdr_job_scene(plan)->settings;
  if (sdr_region_resolve(fm->cli, s->width, s->height, fm->box, err, sizeof err) != 0) {
    snprintf(msg, n, "sdray-mpi: error: %.900s", err);
    return SDR_EXIT_USAGE;
  }
  fm->first_frame = q->first;
  fm->nframes = q->last - q->first + 1;
  per = ((fm->box[2] - fm->box[0] + mo->tile_w - 1) / mo->tile_w) *
        ((fm->box[3] - fm->box[1] + mo->tile_h - 1) / mo->tile_h);
  fm->n_units = per * fm->nframes;
  fm->per_frame = per;
  fm->units = calloc((size_t)fm->n_units, sizeof *fm->units);
  fm->frames = calloc((size_t)fm->nframes, sizeof *fm->frames);
  fm->lo = calloc((size_t)fm->nframes * fm->ranks, sizeof *fm->lo);
  fm->hi = calloc((size_t)fm->nframes * fm->ranks, sizeof *fm->hi);
  if (!fm->units || !fm->frames || !fm->lo || !fm->hi) {
    snprintf(msg, n, "sdray-mpi: error: out of memory");
    return SDR_EXIT_FAILURE;
  }
  for (f = q->first; f <= q->last; f++) {
    int r;
    fm->frames[f - q->first].tiles = per;
    for (r = 0; r < fm->ranks; r++) {
      fm->lo[(size_t)(f - q->first) * fm->ranks + r] = k + (int)((long)per * r / fm->ranks);
      fm->hi[(size_t)(f - q->first) * fm->ranks + r] = k + (int)((long)per * (r + 1) / fm->ranks);
    }
    for (y = fm->box[1]; y < fm->box[3]; y += mo->tile_h)
      for (x = fm->box[0]; x < fm->box[2]; x += mo->tile_w) {
        unit_t *u = &fm->units[k++];
        u->frame = f;
        u->box[0] = x;
        u->box[1] = y;
        u->box[2] = x + mo->tile_w < fm->box[2] ? x + mo->tile_w : fm->box[2];
        u->box[3] = y + mo->tile_h < fm->box[3] ? y + mo->tile_h : fm->box[3];
      }
  }
  return SDR_EXIT_OK;
}

/* Write every complete frame not written yet, in order (the main thread). */
static void
write_frames(farm_t *fm, sdr_job_t *plan, const sdr_write_opts_t *wo, int *next)
{
  const sdr_cli_t *c = fm->cli;
  char msg[ERRLEN], path[4096];
  while (*next < fm->nframes) {
    frame_buf_t *b = &fm->frames[*next];
    int f = fm->first_frame + *next, rc, complete;
    sdr_image_t img;
    pthread_mutex_lock(&fm->lock);
    complete = b->done == b->tiles;
    img = b->img;
    pthread_mutex_unlock(&fm->lock);
    if (!complete)
      return;
    /* complete: no thread touches it any more */
    rc = sdr_job_frame_number(plan) == f ? SDR_EXIT_OK : sdr_job_frame(plan, f, msg, sizeof msg);
    if (rc == SDR_EXIT_OK && sdr_frame_path(path, sizeof path, c->output ? c->output : "-",
                                            sdr_job_sequence(plan), f) != 0) {
      snprintf(msg, sizeof msg, "sdray-mpi: error: file name too long");
      rc = SDR_EXIT_FAILURE;
    }
    if (rc == SDR_EXIT_OK) {
      if (strcmp(path, "-") == 0) {
        sdr_write_opts_t w = *wo;
        char err[ERRLEN];
        if (sdr_image_write_stream(&img, &w, stdout, NULL, err, sizeof err) != 0) {
          snprintf(msg, sizeof msg, "sdray-mpi: error: %.900s", err);
          rc = SDR_EXIT_FAILURE;
        }
      } else {
        rc = sdr_job_write(plan, &img, fm->box, wo, path, msg, sizeof msg);
      }
    }
    if (rc == SDR_EXIT_OK && c->reference && *next == 0) {
      double e[4];
      rc = sdr_job_reference(plan, c->reference, &img, fm->box, e, msg, sizeof msg);
    }
    if (rc != SDR_EXIT_OK)
      fail_job(0, rc, msg);
    sdr_image_free(&b->img);
    b->written = 1;
    ++*next;
  }
}

static int
master(const sdr_cli_t *cli, const mpi_opts_t *mo, int ranks, sdr_write_opts_t *wo)
{
  farm_t fm;
  sdr_job_t *plan = NULL;
  char msg[ERRLEN];
  pthread_t tid;
  double t0 = now_seconds();
  int rc, r, active = 0, next_write = 0, shown = -1, show;
  long nap_us = 100;
  float *px = NULL;
  size_t px_cap = 0;
  memset(&fm, 0, sizeof fm);
  fm.cli = cli;
  fm.ranks = ranks;
  show = !cli->quiet && (cli->progress || isatty(STDERR_FILENO));
  if ((rc = sdr_job_new(cli, SDR_JOB_NO_TREES, &plan, msg, sizeof msg)) != SDR_EXIT_OK ||
      (rc = plan_units(&fm, plan, mo, msg, sizeof msg)) != SDR_EXIT_OK)
    fail_job(0, rc, msg);
  fm.rank = calloc((size_t)ranks, sizeof *fm.rank);
  if (!fm.rank || pthread_mutex_init(&fm.lock, NULL) != 0)
    fail_job(0, SDR_EXIT_FAILURE, "sdray: error: out of memory");
  /* active: the ranks whose final report has not come (a stopped rank sends one) */
  for (r = 1; r < ranks; r++) {
    send_unit(&fm, r, farm_next(&fm, r));
    active++;
  }
  if (pthread_create(&tid, NULL, local_renderer, &fm) != 0)
    fail_job(0, SDR_EXIT_FAILURE, "sdray: error: cannot create the rendering thread");
  for (;;) {
    int flag = 0, local_done, local_failed;
    MPI_Status ms;
    pthread_mutex_lock(&fm.lock);
    local_done = fm.local_done;
    local_failed = fm.local_failed;
    pthread_mutex_unlock(&fm.lock);
    if (local_failed)
      fail_job(0, local_failed, fm.local_msg);
    if (active == 0 && local_done)
      break;
    MPI_Iprobe(MPI_ANY_SOURCE, MPI_ANY_TAG, MPI_COMM_WORLD, &flag, &ms);
    if (!flag) {
      /* idle: sleep 0.1 ms, doubling to 4 ms while nothing comes (a rank waits at most that
       * for its next tile, and this thread costs rank 0 next to no CPU) */
      struct timespec ts;
      write_frames(&fm, plan, wo, &next_write);
      if (show) {
        pthread_mutex_lock(&fm.lock);
        progress(&fm, t0, &shown);
        pthread_mutex_unlock(&fm.lock);
      }
      ts.tv_sec = 0;
      ts.tv_nsec = 1000L * nap_us;
      nanosleep(&ts, NULL);
      if (nap_us < 4000)
        nap_us *= 2;
      continue;
    }
    nap_us = 100;
    if (ms.MPI_TAG == TAG_ERROR) {
      char text[ERRLEN + 64];
      MPI_Recv(text, (int)sizeof text, MPI_CHAR, ms.MPI_SOURCE, TAG_ERROR, MPI_COMM_WORLD,
               MPI_STATUS_IGNORE);
      text[sizeof text - 1] = '\0';
      fail_job(ms.MPI_SOURCE, (unsigned char)text[0] ? (unsigned char)text[0] : 1, text + 1);
    } else if (ms.MPI_TAG == TAG_RESULT) {
      double res[R_COUNT];
      const unit_t *u;
      size_t need;
      int u_next;
      MPI_Recv(res, R_COUNT, MPI_DOUBLE, ms.MPI_SOURCE, TAG_RESULT, MPI_COMM_WORLD,
               MPI_STATUS_IGNORE);
      if (!(res[R_UNIT] >= 0 && res[R_UNIT] < fm.n_units))
        fail_job(ms.MPI_SOURCE, SDR_EXIT_FAILURE, "a result for no unit");
      u = &fm.units[(int)res[R_UNIT]];
      need = 4 * (size_t)(u->box[2] - u->box[0]) * (size_t)(u->box[3] - u->box[1]);
      if (need > px_cap) {
        free(px);
        px = malloc(need * sizeof *px);
        px_cap = px ? need : 0;
        if (!px)
          fail_job(0, SDR_EXIT_FAILURE, "sdray: error: out of memory");
      }
      MPI_Recv(px, (int)need, MPI_FLOAT, ms.MPI_SOURCE, TAG_PIXELS, MPI_COMM_WORLD,
               MPI_STATUS_IGNORE);
      pthread_mutex_lock(&fm.lock);
      rc = farm_take(&fm, ms.MPI_SOURCE, res, px);
      u_next = farm_next(&fm, ms.MPI_SOURCE);
      pthread_mutex_unlock(&fm.lock);
      if (rc != 0)
        fail_job(0, SDR_EXIT_FAILURE, "sdray: error: out of memory for a frame");
      send_unit(&fm, ms.MPI_SOURCE, u_next);
    } else if (ms.MPI_TAG == TAG_FINAL) {
      double fin[F_COUNT];
      MPI_Recv(fin, F_COUNT, MPI_DOUBLE, ms.MPI_SOURCE, TAG_FINAL, MPI_COMM_WORLD,
               MPI_STATUS_IGNORE);
      pthread_mutex_lock(&fm.lock);
      farm_final(&fm, ms.MPI_SOURCE, fin);
      pthread_mutex_unlock(&fm.lock);
      active--;
    } else {
      fail_job(ms.MPI_SOURCE, SDR_EXIT_FAILURE, "an unexpected message");
    }
  }
  pthread_join(tid, NULL);
  write_frames(&fm, plan, wo, &next_write);
  if (show) {
    progress(&fm, t0, &shown);
    fputc('\n', stderr);
  }
  rc = SDR_EXIT_OK;
  if (cli->stats) {
    char *json = farm_json(&fm, plan, wo, now_seconds() - t0);
    rc = sdr_job_stats_emit(cli, json, "sdray-mpi");
    free(json);
  }
  if (!cli->quiet)
    fprintf(stderr, "sdray-mpi: %d frame%s, %d tiles on %d ranks, %.3f s\n", fm.nframes,
            fm.nframes == 1 ? "" : "s", fm.n_units, ranks, now_seconds() - t0);
  free(px);
  free(fm.units);
  free(fm.frames);
  free(fm.lo);
  free(fm.hi);
  free(fm.rank);
  pthread_mutex_destroy(&fm.lock);
  sdr_job_destroy(plan);
  return rc;
}

int
main(int argc, char **argv)
{
  sdr_cli_t cli;
  sdr_write_opts_t wo;
  mpi_opts_t mo;
  char err[ERRLEN], msg[ERRLEN + 64];
  int provided, rank = 0, ranks = 1, rc;
  if (MPI_Init_thread(&argc, &argv, MPI_THREAD_FUNNELED, &provided) != MPI_SUCCESS) {
    fputs("sdray-mpi: error: MPI_Init failed\n", stderr);
    return SDR_EXIT_FAILURE;
  }
  MPI_Comm_rank(MPI_COMM_WORLD, &rank);
  MPI_Comm_size(MPI_COMM_WORLD, &ranks);
  /* every rank parses the same command line and decides alike; rank 0 speaks */
  rc = SDR_EXIT_OK;
  if (provided < MPI_THREAD_FUNNELED) {
    snprintf(msg, sizeof msg, "sdray-mpi: error: this MPI gives no MPI_THREAD_FUNNELED");
    rc = SDR_EXIT_FAILURE;
  } else if (take_own_options(&argc, argv, &mo, err, sizeof err) != 0 ||
             sdr_cli_parse(argc, argv, &cli, err, sizeof err) != SDR_EXIT_OK) {
    snprintf(msg, sizeof msg, "sdray-mpi: error: %s", err);
    rc = SDR_EXIT_USAGE;
  } else if (cli.help || cli.version) {
    if (rank == 0) {
      if (cli.help)
        usage(stdout);
      else
        printf("sdray-mpi %s\n", SD_VERSION_STRING);
      fflush(stdout);
    }
    MPI_Finalize();
    return SDR_EXIT_OK;
  } else if (rank == 0) {
    rc = preflight(&cli, &wo, msg, sizeof msg);
  }
  signal(SIGPIPE, SIG_IGN);
  MPI_Bcast(&rc, 1, MPI_INT, 0, MPI_COMM_WORLD);
  if (rc != SDR_EXIT_OK) {
    if (rank == 0)
      fprintf(stderr, "%s\n", msg);
    MPI_Finalize();
    return rc;
  }
  rc = rank == 0 ? master(&cli, &mo, ranks, &wo) : worker(&cli, rank);
  MPI_Finalize();
  return rc;
}
