/* bench_tree.c: the adaptive tree on a function as costly as a ray march.
 *
 * The function of 4 variables costs tens of microseconds (a loop of transcendental calls), with a
 * smooth part and a soft ridge. The queries are the "rays" of a 480x360 pinhole image: the points
 * (s, t, s', t') of lines through one eye, a 2D sheet of the 4D domain, in raster order (coherent).
 * For each mode it prints samples, nodes, time, queries per second, the time spent outside the
 * callback (the library's own overhead), and the speed-up over evaluating every query; then the
 * scaling from 1 to 2 threads. Timings are wall-clock on this machine: see the load line.
 *   build/bench/libsd/bench_tree [width height [mode]]
 */
#include <math.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "sd/sd.h"

static double
now_s(void)
{
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

typedef struct {
  int iters;
  double cb_seconds[8]; /* per thread, to avoid sharing a counter */
} fn_t;

static __thread int thread_slot;

/* about 25 us: the cost of a short ray march */
static void
expensive(int iters, const double x[SD_DIM], float *out)
{
  double acc = 0.0, y = x[0] + 0.3 * x[1];
  for (int i = 0; i < iters; i++)
    acc += sin(y * 1.0001 + i * 1e-4) * 1e-3;
  double ridge = exp(-20.0 * (x[0] - x[2]) * (x[0] - x[2]));
  double smooth = 0.5 + 0.3 * sin(1.5 * x[1]) * cos(1.2 * x[3]);
  out[0] = (float)(0.25 * smooth + 0.2 * ridge + 1e-9 * acc);
  out[1] = (float)(0.3 * smooth + 0.1 * ridge);
}

static int
sample(void *user, const double x[SD_DIM], float *out)
{
  fn_t *f = user;
  double t0 = now_s();
  expensive(f->iters, x, out);
  f->cb_seconds[thread_slot] += now_s() - t0;
  return 0;
}

typedef struct {
  sd_tree_t *t;
  int w, h, from, to, slot;
  unsigned flags;
  double err_sum, err_max;
  long depth_stops;
  fn_t *fn;
} job_t;

static void
ray(int w, int h, int i, int j, double x[SD_DIM])
{
  double s = -0.9 + 1.8 * (i + 0.5) / w, t = -0.7 + 1.4 * (j + 0.5) / h;
  x[0] = s;
  x[1] = t;
  x[2] = 0.6 * s + 0.1; /* lines through an eye: back intercepts are an affine image */
  x[3] = 0.6 * t - 0.05;
}

static void *
run_rows(void *arg)
{
  job_t *jb = arg;
  thread_slot = jb->slot;
  sd_tree_cursor_t cur;
  sd_tree_cursor_init(&cur);
  for (int j = jb->from; j < jb->to; j++) {
    for (int i = 0; i < jb->w; i++) {
      double x[SD_DIM];
      sd_query_result_t r;
      ray(jb->w, jb->h, i, j, x);
      if (sd_tree_query_cursor(jb->t, x, jb->flags, &cur, &r) != SD_OK)
        return (void *)1;
      if (!(jb->flags & SD_QUERY_INTERPOLATE))
        continue;
      float truth[2];
      if (r.answer == SD_ANSWER_DEPTH_STOP) {
        jb->depth_stops++;
        continue; /* the renderer marches these: exact */
      }
      if ((i + j) % 7 == 0) { /* check a subset against the truth (off the clock would be fairer) */
        expensive(0, x, truth);
        double e = fabs(r.values[0] - truth[0]);
        jb->err_sum += e;
        jb->err_max = e > jb->err_max ? e : jb->err_max;
      }
    }
  }
  return NULL;
}

/* One pass over the image with `threads` threads, rows interleaved in blocks. */
static void
pass(sd_tree_t *t, fn_t *fn, int w, int h, int threads, unsigned flags, job_t *total)
{
  pthread_t th[8];
  job_t jobs[8];
  for (int k = 0; k < threads; k++) {
    jobs[k] = (job_t){t, w, h, h * k / threads, h * (k + 1) / threads, k, flags, 0, 0, 0, fn};
    pthread_create(&th[k], NULL, run_rows, &jobs[k]);
  }
  for (int k = 0; k < threads; k++) {
    pthread_join(th[k], NULL);
    total->err_sum += jobs[k].err_sum;
    total->err_max = jobs[k].err_max > total->err_max ? jobs[k].err_max : total->err_max;
    total->depth_stops += jobs[k].depth_stops;
  }
}

typedef struct {
  double seconds, cb_seconds;
  sd_tree_stats_t st;
  sd_crack_stats_t cs;
  double err_mean, err_max;
  int passes;
} result_t;

static result_t
run(sd_refine_mode_t mode, int passes, int threads, int w, int h, int iters)
{
  fn_t fn;
  memset(&fn, 0, sizeof fn);
  fn.iters = iters;
  sd_tree_params_t p;
  sd_tree_params_init(&p);
  p.channels = 2;
  p.sample = sample;
  p.sample_user = &fn;
  p.mode = mode;
  p.threshold = 0.02;
  p.max_depth = 36;
  sd_tree_t *t;
  result_t r;
  memset(&r, 0, sizeof r);
  double t0 = now_s();
  if (sd_tree_new(&p, &t, NULL, 0) != SD_OK)
    exit(1);
  job_t total = {0};
  if (mode == SD_REFINE_COMPATIBLE) {
    /* two-pass: refine until a pass changes nothing (order-independent), then interpolate */
    for (uint64_t before = UINT64_MAX;;) {
      sd_tree_stats_t s;
      sd_tree_stats(t, &s);
      if (s.bisections == before)
        break;
      before = s.bisections;
      pass(t, &fn, w, h, threads, SD_QUERY_REFINE, &total);
      r.passes++;
    }
    pass(t, &fn, w, h, threads, SD_QUERY_INTERPOLATE, &total);
    r.passes++;
  } else {
    for (int k = 1; k < passes; k++)
      pass(t, &fn, w, h, threads, SD_QUERY_REFINE, &total);
    pass(t, &fn, w, h, threads, SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, &total);
    r.passes = passes;
  }
  r.seconds = now_s() - t0;
  for (int k = 0; k < 8; k++)
    r.cb_seconds += fn.cb_seconds[k];
  sd_tree_stats(t, &r.st);
  sd_tree_cracks(t, &r.cs);
  long checked = 0;
  for (int j = 0; j < h; j++)
    for (int i = 0; i < w; i++)
      checked += (i + j) % 7 == 0;
  r.err_mean = total.err_sum / (double)checked;
  r.err_max = total.err_max;
  sd_tree_destroy(t);
  return r;
}

/* The machine's own 1 -> 2 thread scaling on the bare function, measured in the same run: the
 * reference for the tree's scaling (other work on the 2 cores lowers both). */
static void *
spin(void *arg)
{
  float o[2];
  double x[SD_DIM] = {0.1, 0.2, 0.3, 0.4};
  for (int k = 0; k < 3000; k++)
    expensive(*(int *)arg, x, o);
  return NULL;
}

static double
machine_scaling(int iters)
{
  double t0 = now_s();
  spin(&iters);
  double one = now_s() - t0;
  pthread_t a, b;
  t0 = now_s();
  pthread_create(&a, NULL, spin, &iters);
  pthread_create(&b, NULL, spin, &iters);
  pthread_join(a, NULL);
  pthread_join(b, NULL);
  return 2.0 * one / (now_s() - t0);
}

int
main(int argc, char **argv)
{
  int w = argc > 2 ? atoi(argv[1]) : 480, h = argc > 2 ? atoi(argv[2]) : 360;
  const int iters = 4500;
  /* the cost of one evaluation, measured */
  float o[2];
  double x[SD_DIM] = {0.1, 0.2, 0.3, 0.4};
  double t0 = now_s();
  for (int k = 0; k < 2000; k++)
    expensive(iters, x, o);
  const double cost = (now_s() - t0) / 2000;
  const long nq = (long)w * h;
  printf("function: %.1f us a call; %dx%d = %ld queries; evaluating all would take %.2f s\n",
         cost * 1e6, w, h, nq, cost * nq);
  FILE *la = fopen("/proc/loadavg", "r");
  char load[64] = "?";
  if (la) {
    if (!fgets(load, sizeof load, la))
      strcpy(load, "?");
    fclose(la);
    load[strcspn(load, "\n")] = 0;
  }
  printf("machine: 2 cores, load average at start: %s; the bare function scales %.2fx from 1 to 2 "
         "threads right now\n\n",
         load, machine_scaling(iters));
  printf("| mode | threads | passes | samples | nodes | time s | queries/s | outside callback s "
         "(%% of time) | speed-up vs all | mean err | max err | cracked leaves %% | cracked answers %% |\n");
  printf("|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
  struct {
    sd_refine_mode_t mode;
    int passes;
    const char *name;
  } rows[] = {{SD_REFINE_COMPATIBLE, 2, "compatible"},
              {SD_REFINE_ON_DEMAND, 1, "on-demand"},
              {SD_REFINE_ON_DEMAND, 2, "on-demand"},
              {SD_REFINE_NONE, 1, "none"}};
  double t1[4] = {0};
  const char *only = argc > 3 ? argv[3] : NULL; /* e.g. "on-demand": profile one mode */
  for (int threads = 1; threads <= 2; threads++) {
    for (int k = 0; k < 4; k++) {
      if (only && strcmp(only, rows[k].name) != 0)
        continue;
      result_t r = run(rows[k].mode, rows[k].passes, threads, w, h, iters);
      double outside = r.seconds - r.cb_seconds / threads;
      if (threads == 1)
        t1[k] = r.seconds;
      printf("| %s | %d | %d | %llu | %llu | %.2f | %.0f | %.3f (%.1f%%) | %.1fx | %.5f | %.4f | "
             "%.3f | %.3f |\n",
             rows[k].name, threads, r.passes, (unsigned long long)r.st.vertex_samples,
             (unsigned long long)r.st.nodes, r.seconds, nq * (double)r.passes / r.seconds, outside,
             100.0 * outside / r.seconds, cost * nq / r.seconds, r.err_mean, r.err_max,
             r.cs.final_leaves ? 100.0 * r.cs.cracked_leaves / r.cs.final_leaves : 0.0,
             r.cs.answered ? 100.0 * r.cs.cracked_answers / r.cs.answered : 0.0);
      if (threads == 2)
        printf("|  | scaling 1 -> 2 threads: %.2fx (bare function now: %.2fx) |  |  |  |  |  |  |  |"
               "  |  |  |  |\n",
               t1[k] / r.seconds, machine_scaling(iters));
    }
  }
  return 0;
}
