/* bench_tree.c: the adaptive tree on a function as costly as a ray march, from 1 to 8 threads.
 *
 * The function of 4 variables costs tens of microseconds (a loop of transcendental calls), with a
 * smooth part and a soft ridge. The queries are the "rays" of a 480x360 pinhole image: the points
 * (s, t, s', t') of lines through one eye, a 2D sheet of the 4D domain, in raster order (coherent),
 * each thread a band of rows with its own cursor. For each mode and thread count it prints samples,
 * nodes, wall and CPU time, the library's CPU time per new sample (process CPU time less the
 * callback's own CPU time, measured per thread, so it holds on a loaded machine), the speed-up over
 * evaluating every query and the scaling over one thread. Then the same runs with the tree's lock
 * timings on (sd_tree_lock_stats): per thread, the structural work, the waits (for an exclusive
 * section, for a node another thread bisects, for a vertex another thread samples) and the
 * exclusive sections' time, and from them a projection of the speed-up on 16 and 64 cores.
 *   build/bench/libsd/bench_tree [W H [MODE]] [--threads N] [--iters N] [--no-locks]
 * MODE is compatible, on-demand or none; --iters sets the function's cost (4500 by default; 0 for
 * instruction counts under callgrind, which then measure the library alone).
 */
#define _GNU_SOURCE 1 /* CLOCK_THREAD_CPUTIME_ID, sysconf(_SC_NPROCESSORS_ONLN) */
#include <math.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "sd/sd.h"

#define MAX_THREADS 8

static double
clock_s(clockid_t id)
{
  struct timespec ts;
  clock_gettime(id, &ts);
  return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static double
now_s(void)
{
  return clock_s(CLOCK_MONOTONIC);
}

typedef struct {
  int iters;
  double cb_cpu[MAX_THREADS]; /* per thread, to avoid sharing a counter */
} fn_t;

static __thread int thread_slot;

/* about 25-75 us at 4500 iterations: the cost of a short ray march */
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
  const double t0 = clock_s(CLOCK_THREAD_CPUTIME_ID);
  expensive(f->iters, x, out);
  f->cb_cpu[thread_slot] += clock_s(CLOCK_THREAD_CPUTIME_ID) - t0;
  return 0;
}

typedef struct {
  sd_tree_t *t;
  int w, h, from, to, slot;
  unsigned flags;
  double err_sum, err_max;
  long depth_stops;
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
      if ((i + j) % 7 == 0) { /* check a subset against the truth */
        expensive(0, x, truth);
        double e = fabs(r.values[0] - truth[0]);
        jb->err_sum += e;
        jb->err_max = e > jb->err_max ? e : jb->err_max;
      }
    }
  }
  return NULL;
}

/* One pass over the image with `threads` threads, each a band of rows. */
static void
pass(sd_tree_t *t, int w, int h, int threads, unsigned flags, job_t *jobs)
{
  pthread_t th[MAX_THREADS];
  job_t run[MAX_THREADS];
  for (int k = 0; k < threads; k++) {
    memset(&run[k], 0, sizeof run[k]);
    run[k].t = t;
    run[k].w = w;
    run[k].h = h;
    run[k].from = h * k / threads;
    run[k].to = h * (k + 1) / threads;
    run[k].slot = k;
    run[k].flags = flags;
    pthread_create(&th[k], NULL, run_rows, &run[k]);
  }
  for (int k = 0; k < threads; k++) {
    void *rv;
    pthread_join(th[k], &rv);
    if (rv)
      exit(1);
    jobs[k].err_sum += run[k].err_sum;
    jobs[k].err_max = run[k].err_max > jobs[k].err_max ? run[k].err_max : jobs[k].err_max;
    jobs[k].depth_stops += run[k].depth_stops;
  }
}

typedef struct {
  double seconds, cpu, cb_cpu;
  sd_tree_stats_t st;
  sd_crack_stats_t cs;
  double err_mean, err_max;
  int passes;
  sd_tree_lock_stats_t total; /* over all threads */
  uint64_t leaves, answering; /* leaves, and those that answered a query of the last pass */
} result_t;

static result_t
run(sd_refine_mode_t mode, int passes, int threads, int w, int h, int iters, int timed)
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
  p.lock_stats = timed;
  sd_tree_t *t;
  result_t r;
  memset(&r, 0, sizeof r);
  job_t jobs[MAX_THREADS];
  memset(jobs, 0, sizeof jobs);
  const double t0 = now_s(), c0 = clock_s(CLOCK_PROCESS_CPUTIME_ID);
  if (sd_tree_new(&p, &t, NULL, 0) != SD_OK)
    exit(1);
  if (mode == SD_REFINE_COMPATIBLE) {
    /* two-pass: refine until a pass changes nothing (order-independent), then interpolate */
    for (uint64_t before = UINT64_MAX;;) {
      sd_tree_stats_t s;
      sd_tree_stats(t, &s);
      if (s.bisections == before)
        break;
      before = s.bisections;
      pass(t, w, h, threads, SD_QUERY_REFINE, jobs);
      r.passes++;
    }
    pass(t, w, h, threads, SD_QUERY_INTERPOLATE, jobs);
    r.passes++;
  } else {
    for (int k = 1; k < passes; k++)
      pass(t, w, h, threads, SD_QUERY_REFINE, jobs);
    pass(t, w, h, threads, SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, jobs);
    r.passes = passes;
  }
  r.seconds = now_s() - t0;
  r.cpu = clock_s(CLOCK_PROCESS_CPUTIME_ID) - c0;
  for (int k = 0; k < MAX_THREADS; k++)
    r.cb_cpu += fn.cb_cpu[k];
  sd_tree_stats(t, &r.st);
  sd_tree_cracks(t, &r.cs);
  sd_tree_lock_stats(t, NULL, &r.total);
  size_t cur = 0;
  const sd_node_t *nd;
  while ((nd = sd_tree_next_node(t, &cur)) != NULL)
    if (!(nd->flags & SD_NODE_REFINED)) {
      r.leaves++;
      r.answering += nd->queries > 0;
    }
  long checked = 0;
  double err_sum = 0.0;
  for (int j = 0; j < h; j++)
    for (int i = 0; i < w; i++)
      checked += (i + j) % 7 == 0;
  for (int k = 0; k < threads; k++) {
    err_sum += jobs[k].err_sum;
    r.err_max = jobs[k].err_max > r.err_max ? jobs[k].err_max : r.err_max;
  }
  r.err_mean = err_sum / (double)checked;
  sd_tree_destroy(t);
  return r;
}

/* The machine's own 1 -> 2 thread scaling on the bare function, measured in the same run: the
 * reference for the tree's scaling (other work on the cores lowers both). */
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

static void
load_average(char *out, size_t n)
{
  FILE *la = fopen("/proc/loadavg", "r");
  snprintf(out, n, "?");
  if (la) {
    if (!fgets(out, (int)n, la))
      snprintf(out, n, "?");
    fclose(la);
    out[strcspn(out, "\n")] = 0;
  }
}

int
main(int argc, char **argv)
{
  int w = 480, h = 360, iters = 4500, max_threads = MAX_THREADS, locks = 1, pos = 0;
  const char *only = NULL; /* e.g. "on-demand": profile one mode */
  for (int a = 1; a < argc; a++) {
    if (!strcmp(argv[a], "--threads") && a + 1 < argc)
      max_threads = atoi(argv[++a]);
    else if (!strcmp(argv[a], "--iters") && a + 1 < argc)
      iters = atoi(argv[++a]);
    else if (!strcmp(argv[a], "--no-locks"))
      locks = 0;
    else if (pos == 0 && a + 1 < argc && argv[a][0] != '-') {
      w = atoi(argv[a]);
      h = atoi(argv[++a]);
      pos = 1;
    } else if (pos == 1 && argv[a][0] != '-') {
      only = argv[a];
      pos = 2;
    } else {
      fprintf(stderr, "usage: bench_tree [W H [MODE]] [--threads N] [--iters N] [--no-locks]\n");
      return 2;
    }
  }
  if (max_threads < 1 || max_threads > MAX_THREADS || w < 1 || h < 1 || iters < 0) {
    fprintf(stderr, "bench_tree: bad size, thread count (1..%d) or iterations\n", MAX_THREADS);
    return 2;
  }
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
  char load[64];
  load_average(load, sizeof load);
  printf("machine: %ld cores online, load average at start: %s; the bare function scales %.2fx "
         "from 1 to 2 threads right now\n\n",
         sysconf(_SC_NPROCESSORS_ONLN), load, machine_scaling(iters));
  printf("| mode | threads | passes | samples | nodes | wall s | CPU s | queries/s | library CPU "
         "s | library us per new sample | speed-up vs all | wall scaling vs 1 thread | CPU vs 1 "
         "thread | mean err | max err | cracked leaves %% | cracked answers %% |\n");
  printf("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
  struct {
    sd_refine_mode_t mode;
    int passes;
    const char *name;
  } rows[] = {{SD_REFINE_COMPATIBLE, 2, "compatible"},
              {SD_REFINE_ON_DEMAND, 1, "on-demand"},
              {SD_REFINE_ON_DEMAND, 2, "on-demand"},
              {SD_REFINE_NONE, 1, "none"}};
  enum { ROWS = sizeof rows / sizeof rows[0] };
  double t1[ROWS] = {0}, c1[ROWS] = {0};
  uint64_t leaves[ROWS] = {0}, answering[ROWS] = {0};
  static const int counts[] = {1, 2, 4, 8};
  for (int k = 0; k < ROWS; k++) {
    if (only && strcmp(only, rows[k].name) != 0)
      continue;
    for (int c = 0; c < 4 && counts[c] <= max_threads; c++) {
      const int threads = counts[c];
      result_t r = run(rows[k].mode, rows[k].passes, threads, w, h, iters, 0);
      const double lib = r.cpu - r.cb_cpu;
      if (threads == 1) {
        t1[k] = r.seconds;
        c1[k] = r.cpu;
        leaves[k] = r.leaves;
        answering[k] = r.answering;
      }
      printf("| %s%s | %d | %d | %llu | %llu | %.2f | %.2f | %.0f | %.3f (%.0f%%) | %.2f | %.1fx | "
             "%.2fx | %.2f | %.5f | %.4f | %.3f | %.3f |\n",
             rows[k].name, rows[k].mode == SD_REFINE_ON_DEMAND && rows[k].passes == 2 ? ", 2 passes" : "",
             threads, r.passes, (unsigned long long)r.st.vertex_samples,
             (unsigned long long)r.st.nodes, r.seconds, r.cpu, nq * (double)r.passes / r.seconds,
             lib, 100.0 * lib / r.cpu, 1e6 * lib / (double)r.st.vertex_samples,
             cost * nq / r.seconds, t1[k] / r.seconds, r.cpu / c1[k], r.err_mean, r.err_max,
             r.cs.final_leaves ? 100.0 * r.cs.cracked_leaves / r.cs.final_leaves : 0.0,
             r.cs.answered ? 100.0 * r.cs.cracked_answers / r.cs.answered : 0.0);
    }
  }
  /* how much of each tree the image's queries use: the rest is there for conformity (the
   * compatible closure) or was split before the last pass */
  printf("\n");
  for (int k = 0; k < ROWS; k++)
    if (leaves[k])
      printf("%s%s, 1 thread: %llu leaves, %llu of them (%.1f%%) answered a query of the last "
             "pass\n",
             rows[k].name,
             rows[k].mode == SD_REFINE_ON_DEMAND && rows[k].passes == 2 ? ", 2 passes" : "",
             (unsigned long long)leaves[k], (unsigned long long)answering[k],
             100.0 * (double)answering[k] / (double)leaves[k]);
  if (!locks)
    return 0;
  load_average(load, sizeof load);
  printf("\nLock timings (params.lock_stats on; load average now: %s). Per thread, the mean over "
         "the threads (ms): structural work in shared sections; waits for an exclusive section, for "
         "a node another thread bisects, for a vertex another thread samples; the exclusive "
         "sections (table growth) the tree ran, which every other thread waits for, as a "
         "fraction of the 1-thread wall time (the serial fraction s).\n\n",
         load);
  printf("| mode | threads | wall s | work ms | gate waits (ms) | claim waits (ms) | sample waits "
         "(ms) | waiting %% of wall | exclusive sections | exclusive ms | s = exclusive / wall(1) |\n");
  printf("|---|---|---|---|---|---|---|---|---|---|---|\n");
  for (int k = 0; k < ROWS; k++) {
    if (only && strcmp(only, rows[k].name) != 0)
      continue;
    double wall1 = 0, serial = 0, wait_max = 0;
    int tmax = 1;
    for (int c = 0; c < 4 && counts[c] <= max_threads; c++) {
      const int threads = counts[c];
      result_t r = run(rows[k].mode, rows[k].passes, threads, w, h, iters, 1);
      const sd_tree_lock_stats_t *l = &r.total;
      const double work = l->work_ns * 1e-6,
                   gw = (l->shared_wait_ns + l->exclusive_wait_ns) * 1e-6,
                   cw = l->claim_wait_ns * 1e-6, sw = l->sample_wait_ns * 1e-6;
      const uint64_t gn = l->shared_waits, cn = l->claim_waits, sn = l->sample_waits;
      const double excl = r.total.exclusive_hold_ns * 1e-6;
      if (threads == 1) {
        wall1 = r.seconds;
        serial = excl * 1e-3 / wall1;
      }
      /* waiting for each other's work (a node being bisected, a vertex being sampled); the gate
       * waits are the exclusive sections seen from the other threads, counted in s */
      const double waiting = (gw + cw + sw) / threads * 1e-3 / r.seconds,
                   contention = (cw + sw) / threads * 1e-3 / r.seconds;
      if (threads > 1 && contention / (threads - 1) > wait_max)
        wait_max = contention / (threads - 1);
      tmax = threads;
      printf("| %s%s | %d | %.2f | %.1f | %.1f (%llu) | %.2f (%llu) | %.1f (%llu) | %.2f | %llu | "
             "%.1f | %.4f |\n",
             rows[k].name, rows[k].mode == SD_REFINE_ON_DEMAND && rows[k].passes == 2 ? ", 2 passes" : "",
             threads, r.seconds, work / threads, gw / threads, (unsigned long long)(gn / threads),
             cw / threads, (unsigned long long)(cn / threads), sw / threads,
             (unsigned long long)(sn / threads), 100.0 * waiting,
             (unsigned long long)r.total.exclusive, excl, excl * 1e-3 / wall1);
    }
    /* Amdahl with contention: on P cores a thread spends s of the 1-thread time in sections
     * nobody else can run beside, (1 - s) / P in parallel work, and waits for other threads a
     * fraction that grows with the number of others, taken here per other thread from the worst
     * measured (w, at up to tmax threads), so w (P - 1) at P. */
    if (tmax > 1) {
      printf("|  | projection (s = %.4f, claim and sample waits %.4f of wall per other thread): 16 cores %.1fx, 64 "
             "cores %.1fx (no waits: %.1fx, %.1fx) |  |  |  |  |  |  |  |  |  |\n",
             serial, wait_max, 1.0 / (serial + (1 - serial) / 16 + wait_max * 15),
             1.0 / (serial + (1 - serial) / 64 + wait_max * 63),
             1.0 / (serial + (1 - serial) / 16), 1.0 / (serial + (1 - serial) / 64));
    }
  }
  return 0;
}
