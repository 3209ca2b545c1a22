/* test_threads.c: many threads on one sd-tree. For 1, 2, 4 and 8 threads, every refinement mode
 * (compatible, on-demand with the exact and with the paper's test, none), with and without a
 * cache budget small enough that pruning runs while the threads refine:
 *  - the tree is valid afterwards (sd_tree_check: closure, children, vertices, final leaves,
 *    conformity in compatible mode), with no vertex left pending;
 *  - no on-demand answer came from a leaf with a hanging vertex (the exact test);
 *  - every vertex was sampled once: never two samples of one lattice point at the same time, and
 *    without a budget never twice at all (with one, only vertices a prune dropped come back);
 *  - compatible two-pass gives the same tree (the same node keys and flags, the same vertices)
 *    and bit-identical answers for any number of threads, and mode none bit-identical answers
 *    for any number of threads and with or without the budget (its leaves depend only on the
 *    function).
 * The threads race: half of them walk the points coherently through a cursor, half query them
 * scattered without one, over interleaved blocks and then all over the same points, so they
 * refine the same leaves and wait for each other's samples. The sampler spins a little, so samples
 * overlap. Lock timings are switched on in half the runs (they must not change any result).
 * Then failures and re-entry under threads: a sampler that fails every few calls and, on some
 * calls, queries its own tree from inside. Queries fail only with SD_ERR_CALLBACK, every
 * re-entrant query is refused with SD_ERR_INVALID_ARGUMENT, no point is sampled by two threads
 * at once nor successfully twice; once the sampler works again every query succeeds and no
 * vertex is left unsampled (the orphans were taken over and sampled).
 * The ThreadSanitizer build runs this program too (a smaller workload).
 */
#include <math.h>
#include <pthread.h>
#include <stdlib.h>
#include <string.h>

#include "sd/sd.h"
#include "sd/sd_nodes.h" /* the extended API: the tree's tables, to compare trees */
#include "sd/sd_verts.h"
#include "test_util.h"

#if defined(__SANITIZE_THREAD__) || defined(__SANITIZE_ADDRESS__)
#define SLOW_BUILD 1
#elif defined(__has_feature)
#if __has_feature(thread_sanitizer) || __has_feature(address_sanitizer)
#define SLOW_BUILD 1
#endif
#endif
#ifndef SLOW_BUILD
#define SLOW_BUILD 0
#endif

#define MAX_THREADS 8

/* ---- the sampled function, and a record of every sample ---------------------------------- */

typedef struct {
  pthread_mutex_t mu;
  sd_key_t *keys;
  int *count, *busy;
  size_t cap, distinct, dup, overlap;
  int spin; /* busy work per sample, so that samples of different threads overlap */
  /* flaky_fn: every fail_every-th call fails; tree (when set) is queried from inside the
   * callback on every third call, and what those re-entrant queries got is counted */
  long calls, fail_every, reentries, reentry_bad;
  sd_tree_t *tree;
} sampler_t;

static void
eval(const double x[SD_DIM], float *out)
{
  double s = 1.0;
  for (int j = 0; j < SD_DIM; j++)
    s *= cos(1.3 * x[j] + 0.2 * j);
  out[0] = (float)(0.5 + 0.4 * s);
  out[1] = (float)(0.3 + 0.2 * sin(2.0 * x[0] + x[1]) + (x[0] + 0.4 * x[1] > 0.2 ? 0.15 : 0.0));
}

static size_t
slot_of(sampler_t *s, sd_key_t k)
{
  size_t i = (size_t)(k * 0x9e3779b97f4a7c15ULL >> 20) % s->cap;
  while (s->keys[i] != SD_KEY_NONE && s->keys[i] != k)
    i = (i + 1) % s->cap;
  return i;
}

static int
sample_fn(void *user, const double x[SD_DIM], float *out)
{
  sampler_t *s = user;
  double p[SD_DIM];
  sd_coord_t c[SD_DIM];
  sd_point_from_unit(x, p); /* the trees use the default domain [-1,1]^d */
  for (int j = 0; j < SD_DIM; j++)
    c[j] = (sd_coord_t)llround(p[j]);
  const sd_key_t k = sd_vertex_key(c);
  pthread_mutex_lock(&s->mu);
  size_t i = slot_of(s, k);
  if (s->keys[i] == k) {
    s->dup++;
  } else {
    s->keys[i] = k;
    s->distinct++;
  }
  s->count[i]++;
  s->overlap += s->busy[i] > 0; /* another thread is sampling the same point right now */
  s->busy[i]++;
  pthread_mutex_unlock(&s->mu);
  double acc = 0.0;
  for (int r = 0; r < s->spin; r++)
    acc += sin(r * 1e-3);
  eval(x, out);
  if (acc < -1e300) /* never: only keeps the busy loop */
    out[0] = 0.0f;
  pthread_mutex_lock(&s->mu);
  s->busy[i]--;
  pthread_mutex_unlock(&s->mu);
  return 0;
}

static int
flaky_fn(void *user, const double x[SD_DIM], float *out)
{
  sampler_t *s = user;
  pthread_mutex_lock(&s->mu);
  const long call = s->calls++;
  const int fail = s->fail_every && call % s->fail_every == s->fail_every - 1;
  sd_tree_t *tree = s->tree;
  pthread_mutex_unlock(&s->mu);
  if (tree && call % 3 == 0) {
    double y[SD_DIM];
    for (int j = 0; j < SD_DIM; j++)
      y[j] = x[j] * 0.5;
    sd_tree_cursor_t c;
    sd_tree_cursor_init(&c);
    const sd_status_t st =
        call % 2 ? sd_tree_query(tree, y, SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, NULL)
                 : sd_tree_query_cursor(tree, y, SD_QUERY_INTERPOLATE, &c, NULL);
    pthread_mutex_lock(&s->mu);
    s->reentries++;
    s->reentry_bad += st != SD_ERR_INVALID_ARGUMENT;
    pthread_mutex_unlock(&s->mu);
  }
  return fail ? 1 : sample_fn(user, x, out); /* a failed call records no sample */
}

static void
sampler_init(sampler_t *s, size_t cap, int spin)
{
  memset(s, 0, sizeof *s);
  pthread_mutex_init(&s->mu, NULL);
  s->cap = cap;
  s->spin = spin;
  s->keys = malloc(cap * sizeof *s->keys);
  s->count = calloc(cap, sizeof *s->count);
  s->busy = calloc(cap, sizeof *s->busy);
  CHECK(s->keys && s->count && s->busy, "out of memory");
  for (size_t i = 0; i < cap; i++)
    s->keys[i] = SD_KEY_NONE;
}

static void
sampler_free(sampler_t *s)
{
  free(s->keys);
  free(s->count);
  free(s->busy);
  pthread_mutex_destroy(&s->mu);
}

/* ---- the workers ------------------------------------------------------------------------- */

typedef struct {
  sd_tree_t *t;
  const double (*pts)[SD_DIM];
  int n, id, threads, shared; /* shared: every thread queries all points */
  unsigned flags;
  int ondemand;
  double *out;           /* answers by point (each point answered by one thread) or NULL */
  long failed, hanging;  /* failed queries; on-demand refine answers from a hanging leaf */
  long answers;
  sd_tree_cursor_t cur;  /* the cursor of an even thread */
  sd_status_t why;       /* the status of the last failed query */
} job_t;

static void *
worker(void *arg)
{
  job_t *j = arg;
  sd_tree_cursor_init(&j->cur);
  const int use_cursor = j->id % 2 == 0;
  /* interleaved blocks of 64 points: threads refine neighbouring regions at once */
  const int blocks = (j->n + 63) / 64;
  for (int bi = 0; bi < blocks; bi++) {
    /* shared: each thread starts its pass elsewhere, so that they meet */
    const int b = j->shared ? (bi + j->id * blocks / j->threads) % blocks : bi;
    if (!j->shared && b % j->threads != j->id)
      continue;
    for (int q0 = 0; q0 < 64; q0++) {
      const int q = b * 64 + (use_cursor ? q0 : 63 - q0);
      if (q >= j->n)
        continue;
      sd_query_result_t r;
      sd_status_t st = use_cursor ? sd_tree_query_cursor(j->t, j->pts[q], j->flags, &j->cur, &r)
                                  : sd_tree_query(j->t, j->pts[q], j->flags, &r);
      if (st != SD_OK) {
        j->failed++;
        j->why = st;
        continue;
      }
      if (!(j->flags & SD_QUERY_INTERPOLATE))
        continue;
      j->answers++;
      if (j->ondemand && (j->flags & SD_QUERY_REFINE) && r.hanging)
        j->hanging++;
      if (j->out && !j->shared)
        j->out[q] = r.answer == SD_ANSWER_DEPTH_STOP ? -1.0 : r.values[0];
    }
  }
  return NULL;
}

/* Run fn on `threads` threads, thread i on jobs + i * size, and wait for them all. */
static void
run_threads(int threads, void *(*fn)(void *), void *jobs, size_t size)
{
  pthread_t th[MAX_THREADS];
  for (int i = 0; i < threads; i++)
    CHECK(pthread_create(&th[i], NULL, fn, (char *)jobs + (size_t)i * size) == 0,
          "pthread_create");
  for (int i = 0; i < threads; i++)
    pthread_join(th[i], NULL);
}

/* One pass over the points with `threads` threads; returns hanging answers, checks failures. */
static long
pass(sd_tree_t *t, const double (*pts)[SD_DIM], int n, int threads, unsigned flags, int shared,
     int ondemand, double *out)
{
  job_t jobs[MAX_THREADS];
  for (int i = 0; i < threads; i++) {
    memset(&jobs[i], 0, sizeof jobs[i]);
    jobs[i] = (job_t){t, pts, n, i, threads, shared, flags, ondemand, out, 0, 0, 0, jobs[i].cur, SD_OK};
  }
  run_threads(threads, worker, jobs, sizeof jobs[0]);
  long hanging = 0, failed = 0;
  sd_status_t why = SD_OK;
  for (int i = 0; i < threads; i++) {
    hanging += jobs[i].hanging;
    failed += jobs[i].failed;
    why = jobs[i].failed ? jobs[i].why : why;
  }
  CHECK(failed == 0, "%ld queries failed with %d threads (%s)", failed, threads,
        sd_status_string(why));
  /* each cursor's lock timings are its own thread's: a part of the whole */
  sd_tree_lock_stats_t all, mine;
  sd_tree_lock_stats(t, NULL, &all);
  uint64_t sum = 0;
  for (int i = 0; i < threads; i += 2) {
    sd_tree_lock_stats(t, &jobs[i].cur, &mine);
    CHECK(mine.work_ns <= all.work_ns && mine.shared <= all.shared, "cursor timings over the total");
    sum += mine.shared;
  }
  CHECK(sum <= all.shared, "cursor timings sum over the total");
  return hanging;
}

/* ---- one run ----------------------------------------------------------------------------- */

typedef struct {
  sd_refine_mode_t mode;
  sd_ondemand_test_t test;
  const char *name;
} mode_t_;

typedef struct {
  size_t nodes, verts;
  sd_key_t *node_keys;
  uint32_t *node_flags;
  sd_key_t *vert_keys;
  float *vert_vals;
  double *answers;
  uint64_t prunes, pruned_vertices, queries;
  size_t peak;
} snapshot_t;

static int
cmp_key(const void *a, const void *b)
{
  const sd_key_t x = *(const sd_key_t *)a, y = *(const sd_key_t *)b;
  return x < y ? -1 : x > y;
}

/* The tree's nodes and vertices, sorted by key. */
static void
snapshot(const sd_tree_t *t, snapshot_t *s)
{
  sd_tree_stats_t st;
  sd_tree_stats(t, &st);
  s->prunes = st.prunes;
  s->pruned_vertices = st.pruned_vertices;
  s->queries = st.queries;
  s->peak = st.peak_bytes;
  s->nodes = st.nodes;
  s->verts = st.vertices;
  s->node_keys = malloc((s->nodes + 1) * sizeof *s->node_keys);
  s->node_flags = malloc((s->nodes + 1) * sizeof *s->node_flags);
  s->vert_keys = malloc((s->verts + 1) * sizeof *s->vert_keys);
  s->vert_vals = malloc((s->verts + 1) * 2 * sizeof *s->vert_vals);
  CHECK(s->node_keys && s->node_flags && s->vert_keys && s->vert_vals, "out of memory");
  size_t cur = 0, i = 0;
  const sd_node_t *nd;
  while ((nd = sd_tree_next_node(t, &cur)) != NULL)
    s->node_keys[i++] = nd->key;
  CHECK(i == s->nodes, "iteration found %zu of %zu nodes", i, s->nodes);
  qsort(s->node_keys, s->nodes, sizeof *s->node_keys, cmp_key);
  for (i = 0; i < s->nodes; i++)
    s->node_flags[i] = sd_nodes_find(sd_tree_nodes(t), s->node_keys[i])->flags;
  cur = 0;
  i = 0;
  sd_key_t k;
  const float *v;
  while ((v = sd_verts_next(sd_tree_verts(t), &cur, &k)) != NULL) {
    CHECK(v[0] == v[0], "vertex %016llx left pending", (unsigned long long)k);
    s->vert_keys[i++] = k;
  }
  CHECK(i == s->verts, "iteration found %zu of %zu vertices", i, s->verts);
  qsort(s->vert_keys, s->verts, sizeof *s->vert_keys, cmp_key);
  for (i = 0; i < s->verts; i++)
    memcpy(s->vert_vals + 2 * i, sd_verts_find(sd_tree_verts(t), s->vert_keys[i]),
           2 * sizeof(float));
}

static void
snapshot_free(snapshot_t *s)
{
  free(s->node_keys);
  free(s->node_flags);
  free(s->vert_keys);
  free(s->vert_vals);
  free(s->answers);
}

static void
same_tree(const snapshot_t *a, const snapshot_t *b, const char *what)
{
  CHECK(a->nodes == b->nodes && a->verts == b->verts, "%s: %zu/%zu nodes, %zu/%zu vertices", what,
        a->nodes, b->nodes, a->verts, b->verts);
  for (size_t i = 0; i < a->nodes; i++)
    CHECK(a->node_keys[i] == b->node_keys[i] &&
              (a->node_flags[i] & (SD_NODE_REFINED | SD_NODE_FINAL | SD_NODE_DEPTH_STOP)) ==
                  (b->node_flags[i] & (SD_NODE_REFINED | SD_NODE_FINAL | SD_NODE_DEPTH_STOP)),
          "%s: node %zu differs", what, i);
  for (size_t i = 0; i < a->verts; i++)
    CHECK(a->vert_keys[i] == b->vert_keys[i] &&
              memcmp(a->vert_vals + 2 * i, b->vert_vals + 2 * i, 2 * sizeof(float)) == 0,
          "%s: vertex %zu differs", what, i);
}

static void
same_answers(const double *a, const double *b, int n, const char *what)
{
  for (int q = 0; q < n; q++)
    CHECK(a[q] == b[q], "%s: point %d answered %.17g and %.17g", what, q, a[q], b[q]);
}

/* Build with `threads` threads and fill *snap. Compatible: refine-only passes until one changes
 * nothing, then interpolate-only (the order-independent two-pass use). The others: one pass of
 * refine + interpolate over disjoint blocks, a racing pass over all points, then an
 * interpolate-only pass for the answers. */
static void
run(const mode_t_ *m, int threads, size_t budget, int timed, const double (*pts)[SD_DIM], int n,
    snapshot_t *snap)
{
  sampler_t smp;
  sampler_init(&smp, (size_t)1 << 20, SLOW_BUILD ? 200 : 2000);
  sd_tree_params_t p;
  sd_tree_params_init(&p);
  p.channels = 2;
  p.sample = sample_fn;
  p.sample_user = &smp;
  p.mode = m->mode;
  p.ondemand_test = m->test;
  p.threshold = m->mode == SD_REFINE_COMPATIBLE ? 0.06 : 0.025;
  p.max_depth = m->mode == SD_REFINE_COMPATIBLE ? 2 * SD_DIM + 3 : 3 * SD_DIM + 4;
  p.cache_bytes = budget;
  p.lock_stats = timed;
  sd_tree_t *t;
  char err[256];
  CHECK(sd_tree_new(&p, &t, err, sizeof err) == SD_OK, "new: %s", err);
  const int ondemand = m->mode == SD_REFINE_ON_DEMAND && m->test == SD_ONDEMAND_VERTEX_HASH;
  double *out = malloc(sizeof(double) * (size_t)n);
  CHECK(out != NULL, "out of memory");
  long hanging = 0;
  if (m->mode == SD_REFINE_COMPATIBLE) {
    /* with a budget, prunes undo what the passes build: a fixed number of them then */
    for (int k = 0, changed = 1; budget ? k < 2 : changed; k++) {
      sd_tree_stats_t before, after;
      CHECK(k < 12, "%s: refine passes do not converge", m->name);
      sd_tree_stats(t, &before);
      pass(t, pts, n, threads, SD_QUERY_REFINE, 0, 0, NULL);
      sd_tree_stats(t, &after);
      changed = after.bisections != before.bisections;
    }
  } else {
    hanging += pass(t, pts, n, threads, SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, 0, ondemand, NULL);
    hanging += pass(t, pts, n, threads, SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, 1, ondemand, NULL);
  }
  {
    const sd_status_t st = sd_tree_check(t, err, sizeof err);
    CHECK(st == SD_OK, "%s, %d threads, budget %zu: %s", m->name, threads, budget, err);
  }
  /* the answers: interpolate-only (the second pass); with a budget, a prune may have dropped a
   * point's leaf, so its query refines it again first */
  hanging += pass(t, pts, n, threads,
                  budget ? SD_QUERY_REFINE | SD_QUERY_INTERPOLATE : SD_QUERY_INTERPOLATE, 0,
                  ondemand, out);
  CHECK(hanging == 0, "%s, %d threads: %ld answers from leaves with a hanging vertex", m->name,
        threads, hanging);
  CHECK(sd_tree_check(t, err, sizeof err) == SD_OK, "%s, %d threads, budget %zu, answered: %s",
        m->name, threads, budget, err);
  sd_tree_stats_t st;
  sd_tree_stats(t, &st);
  if (ondemand && m->test == SD_ONDEMAND_VERTEX_HASH)
    CHECK(st.hanging_answers <= (uint64_t)n, "%s: %llu hanging answers", m->name,
          (unsigned long long)st.hanging_answers);
  CHECK(smp.overlap == 0, "%s, %d threads: %zu samples of a point while another thread sampled "
        "it", m->name, threads, smp.overlap);
  if (!budget)
    CHECK(smp.dup == 0 && smp.distinct == st.vertices && st.vertex_samples == st.vertices,
          "%s, %d threads: %zu repeated samples, %zu points, %llu vertices, %llu vertex samples",
          m->name, threads, smp.dup, smp.distinct, (unsigned long long)st.vertices,
          (unsigned long long)st.vertex_samples);
  else
    CHECK(smp.dup <= st.pruned_vertices, "%s, %d threads: %zu repeated samples, %llu pruned",
          m->name, threads, smp.dup, (unsigned long long)st.pruned_vertices);
  if (timed) {
    sd_tree_lock_stats_t ls;
    sd_tree_lock_stats(t, NULL, &ls);
    CHECK(ls.shared > 0 && ls.work_ns > 0, "%s: lock timings on, but none recorded", m->name);
    CHECK(!budget || st.prunes == 0 || ls.exclusive >= st.prunes, "%s: %llu prunes, %llu exclusive "
          "sections", m->name, (unsigned long long)st.prunes, (unsigned long long)ls.exclusive);
  } else {
    sd_tree_lock_stats_t ls;
    sd_tree_lock_stats(t, NULL, &ls);
    CHECK(ls.shared == 0 && ls.work_ns == 0, "lock timings recorded while off");
  }
  snapshot(t, snap);
  snap->answers = out;
  sd_tree_destroy(t);
  sampler_free(&smp);
}

/* ---- failures and re-entry under threads -------------------------------------------------- */

typedef struct {
  sd_tree_t *t;
  const double (*pts)[SD_DIM];
  int n, id;
  long ok, callback, other;
} flaky_job_t;

static void *
flaky_worker(void *arg)
{
  flaky_job_t *j = arg;
  sd_tree_cursor_t c;
  sd_tree_cursor_init(&c);
  for (int q0 = 0; q0 < j->n; q0++) {
    const int q = (q0 + j->id * j->n / MAX_THREADS) % j->n; /* each starts elsewhere: they meet */
    sd_query_result_t r;
    const sd_status_t st =
        j->id % 2 ? sd_tree_query(j->t, j->pts[q], SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, &r)
                  : sd_tree_query_cursor(j->t, j->pts[q], SD_QUERY_REFINE | SD_QUERY_INTERPOLATE,
                                         &c, &r);
    j->ok += st == SD_OK;
    j->callback += st == SD_ERR_CALLBACK;
    j->other += st != SD_OK && st != SD_ERR_CALLBACK;
  }
  return NULL;
}

/* One pass of `threads` threads over all the points; returns the failed queries (callback). */
static long
flaky_pass(sd_tree_t *t, const double (*pts)[SD_DIM], int n, int threads)
{
  flaky_job_t jobs[MAX_THREADS];
  for (int i = 0; i < threads; i++)
    jobs[i] = (flaky_job_t){t, pts, n, i, 0, 0, 0};
  run_threads(threads, flaky_worker, jobs, sizeof jobs[0]);
  long callback = 0, other = 0;
  for (int i = 0; i < threads; i++) {
    callback += jobs[i].callback;
    other += jobs[i].other;
  }
  CHECK(other == 0, "%ld queries failed with a status other than SD_ERR_CALLBACK", other);
  return callback;
}

static void
test_failures(const double (*pts)[SD_DIM], int n)
{
  static const sd_refine_mode_t modes[] = {SD_REFINE_ON_DEMAND, SD_REFINE_COMPATIBLE};
  for (size_t m = 0; m < sizeof modes / sizeof modes[0]; m++) {
    sampler_t smp;
    sampler_init(&smp, (size_t)1 << 20, SLOW_BUILD ? 50 : 500);
    sd_tree_params_t p;
    sd_tree_params_init(&p);
    p.channels = 2;
    p.sample = flaky_fn;
    p.sample_user = &smp;
    p.mode = modes[m];
    p.threshold = modes[m] == SD_REFINE_COMPATIBLE ? 0.06 : 0.025;
    p.max_depth = modes[m] == SD_REFINE_COMPATIBLE ? 2 * SD_DIM + 3 : 3 * SD_DIM + 4;
    sd_tree_t *t;
    char err[256];
    CHECK(sd_tree_new(&p, &t, err, sizeof err) == SD_OK, "new: %s", err);
    smp.fail_every = 7;
    smp.tree = t;
    const int threads = 4;
    const long failed = flaky_pass(t, pts, n, threads);
    CHECK(failed > 0, "mode %d: no query met a failing sample", (int)modes[m]);
    CHECK(smp.reentries > 0 && smp.reentry_bad == 0,
          "mode %d: %ld of %ld re-entrant queries were not refused", (int)modes[m],
          smp.reentry_bad, smp.reentries);
    CHECK(sd_tree_check(t, err, sizeof err) == SD_OK, "check after failures: %s", err);
    /* the sampler works again: every query succeeds, and the orphans get sampled */
    smp.fail_every = 0;
    smp.tree = NULL;
    CHECK(flaky_pass(t, pts, n, threads) == 0, "mode %d: queries failed after recovery",
          (int)modes[m]);
    CHECK(sd_tree_check(t, err, sizeof err) == SD_OK, "check after recovery: %s", err);
    size_t cur = 0, unsampled = 0, verts = 0;
    const float *v;
    sd_key_t key;
    while ((v = sd_verts_next(sd_tree_verts(t), &cur, &key)) != NULL) {
      verts++;
      unsampled += v[0] != v[0];
    }
    CHECK(unsampled == 0, "mode %d: %zu of %zu vertices left unsampled", (int)modes[m],
          unsampled, verts);
    CHECK(smp.overlap == 0, "mode %d: %zu samples of one point at the same time", (int)modes[m],
          smp.overlap);
    CHECK(smp.dup == 0, "mode %d: %zu points sampled successfully twice", (int)modes[m], smp.dup);
    printf("failures, mode %d, %d threads: %ld failed queries, %ld re-entries refused, %zu "
           "vertices: valid, all sampled once\n",
           (int)modes[m], threads, failed, smp.reentries, verts);
    sd_tree_destroy(t);
    sampler_free(&smp);
  }
}

int
main(void)
{
  setvbuf(stdout, NULL, _IOLBF, 0);
  const int n = SLOW_BUILD ? 1200 : 3000;
  double (*pts)[SD_DIM] = malloc(sizeof(double[SD_DIM]) * (size_t)n);
  CHECK(pts != NULL, "out of memory");
  /* a random walk: the blocks of 64 are coherent, as rows of pixels are */
  uint64_t rng = 77;
  double x[SD_DIM] = {0};
  for (int q = 0; q < n; q++) {
    if (q % 64 == 0)
      for (int j = 0; j < SD_DIM; j++)
        x[j] = 1.8 * test_uniform(&rng) - 0.9;
    for (int j = 0; j < SD_DIM; j++) {
      x[j] += 0.02 * (test_uniform(&rng) - 0.5);
      x[j] = x[j] < -1 ? -1 : x[j] > 1 ? 1 : x[j];
      pts[q][j] = x[j];
    }
  }
  static const mode_t_ modes[] = {
      {SD_REFINE_COMPATIBLE, SD_ONDEMAND_VERTEX_HASH, "compatible"},
      {SD_REFINE_ON_DEMAND, SD_ONDEMAND_VERTEX_HASH, "on-demand"},
      {SD_REFINE_ON_DEMAND, SD_ONDEMAND_FACET, "on-demand (facet test)"},
      {SD_REFINE_NONE, SD_ONDEMAND_VERTEX_HASH, "none"},
  };
  static const int thread_counts[] = {1, 2, 4, 8};
  for (size_t m = 0; m < sizeof modes / sizeof modes[0]; m++) {
    snapshot_t base;
    memset(&base, 0, sizeof base);
    size_t budget = 0;
    for (int b = 0; b < 2; b++) {
      for (size_t k = 0; k < sizeof thread_counts / sizeof thread_counts[0]; k++) {
        const int threads = thread_counts[k];
        const char *only = getenv("TEST_THREADS_ONLY"); /* "mode,threads,budget": debugging */
        if (only && (b || k) && !(m == (size_t)atoi(only) && threads == atoi(strchr(only, ',') + 1) &&
                                  b == atoi(strrchr(only, ',') + 1)))
          continue;
        snapshot_t s;
        run(&modes[m], threads, b ? budget : 0, (int)(k + b) % 2, (const double(*)[SD_DIM])pts,
            n, &s);
        if (b == 0 && k == 0) {
          base = s;
          /* a budget that prunes: about a third of the unbounded tree's slot arrays */
          budget = (size_t)(base.nodes * sizeof(sd_node_t) + base.verts * 16) * 5 / 12;
          printf("%s: %zu nodes, %zu vertices with 1 thread; budget %zu bytes\n", modes[m].name,
                 base.nodes, base.verts, budget);
          continue;
        }
        char what[128];
        snprintf(what, sizeof what, "%s, %d threads%s", modes[m].name, threads,
                 budget && b ? ", budget" : "");
        if (modes[m].mode == SD_REFINE_COMPATIBLE && b == 0) {
          same_tree(&base, &s, what);
          same_answers(base.answers, s.answers, n, what);
        }
        if (modes[m].mode == SD_REFINE_NONE)
          same_answers(base.answers, s.answers, n, what);
        if (b == 1)
          CHECK(s.prunes > 0 || modes[m].mode == SD_REFINE_COMPATIBLE,
                "%s: the budget never pruned (%zu nodes, peak %zu bytes)", what, s.nodes, s.peak);
        printf("  %s: %zu nodes, %zu vertices, %llu prunes: valid%s\n", what, s.nodes, s.verts,
               (unsigned long long)s.prunes,
               modes[m].mode == SD_REFINE_COMPATIBLE && b == 0 ? ", same tree and answers"
               : modes[m].mode == SD_REFINE_NONE              ? ", same answers"
                                                              : "");
        snapshot_free(&s);
      }
    }
    snapshot_free(&base);
  }
  test_failures((const double(*)[SD_DIM])pts, n);
  free(pts);
  printf("test_threads (d=%d): %ld checks: ok\n", SD_DIM, sd_test_checks);
  return 0;
}
