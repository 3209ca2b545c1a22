/* test_oom.c: the failing-allocator sweep. A whole build-and-query run of an sd_tree (new,
 * refining queries with and without a cursor, interpolate-only queries, a small cache budget so
 * that pruning runs, stats, cracks, dump, load, queries on the loaded tree, destroy) is repeated
 * with an allocator that fails its Nth allocation, for every N up to the number of allocations the
 * run makes when nothing fails, in every refinement mode. Each time:
 *  - the call that met the failure returns SD_ERR_OUT_OF_MEMORY, or SD_OK where the library
 *    documents a best-effort step (an LRU prune that cannot get its scratch list keeps the tree
 *    larger); a call never crashes (this also runs under ASan+UBSan);
 *  - the tree is still valid (sd_tree_check), or was never created (*out NULL);
 *  - the same query asked again (nothing fails twice) succeeds, so the tree recovered;
 *  - a failed dump leaves no file at all, not even a temporary one;
 *  - after destroy the allocator holds zero live bytes and blocks (nothing leaks), and every free
 *    names the size its allocation had.
 * It prints, per mode, how many allocation points the sweep covered and how the failures ended.
 */
#include <dirent.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "sd/sd.h"
#include "test_util.h"
#include "test_alloc.h"

/* ---- the counting, failing allocator: test_alloc.h ------------------------------------------- */

typedef test_alloc_t oom_t;

/* ---- the function the trees sample ----------------------------------------------------------- */

static int
field(void *user, const double x[SD_DIM], float *out)
{
  (void)user;
  double s = 0.0;
  for (int j = 0; j < SD_DIM; j++)
    s += sin(2.3 * x[j] + 0.7 * j);
  out[0] = (float)(0.5 + 0.25 * s / SD_DIM);
  out[1] = (float)(x[0] * x[SD_DIM - 1]);
  return 0;
}

/* ---- one run --------------------------------------------------------------------------------- */

typedef struct {
  sd_refine_mode_t mode;
  sd_ondemand_test_t test;
  sd_error_measure_t measure;
  double threshold; /* compatible closures are large: a coarser tree keeps the sweep short */
  const char *name;
} config_t;

/* How the injected failure ended. */
typedef struct {
  long reported;  /* the call returned SD_ERR_OUT_OF_MEMORY */
  long absorbed;  /* the call succeeded anyway (best-effort prune) */
  long in_new, in_query, in_dump, in_load, in_loaded_query, in_other;
} outcome_t;

#define QUERIES 40
#define LOADED_QUERIES 8

static const char *scratch_dir;

static int
dir_is_empty(const char *dir)
{
  DIR *d = opendir(dir);
  CHECK(d != NULL, "open %s", dir);
  struct dirent *e;
  int n = 0;
  while ((e = readdir(d)) != NULL)
    if (strcmp(e->d_name, ".") != 0 && strcmp(e->d_name, "..") != 0)
      n++;
  closedir(d);
  return n == 0;
}

static void
check_valid(oom_t *o, const sd_tree_t *t, const char *when, long n)
{
  char err[256];
  int armed = o->armed;
  o->armed = 0;
  CHECK(sd_tree_check(t, err, sizeof err) == SD_OK, "N=%ld: tree invalid after %s: %s", n, when,
        err);
  o->armed = armed;
}

/* Account for a call that returned st: if the allocator refused something during it (failures
 * moved from f0), the call must have reported it or absorbed it; without a failure it must
 * succeed. Returns 1 if this call met the failure. */
static int
account(const oom_t *o, long f0, sd_status_t st, outcome_t *out, long *where, const char *what,
        long n)
{
  if (o->failures == f0) {
    CHECK(st == SD_OK, "N=%ld: %s failed (%s) with no allocation refused", n, what,
          sd_status_string(st));
    return 0;
  }
  CHECK(st == SD_OK || st == SD_ERR_OUT_OF_MEMORY, "N=%ld: %s after a refused allocation: %s", n,
        what, sd_status_string(st));
  if (st == SD_OK)
    out->absorbed++;
  else
    out->reported++;
  (*where)++;
  return 1;
}

static void
point(uint64_t *rng, double x[SD_DIM])
{
  for (int j = 0; j < SD_DIM; j++)
    x[j] = 2.0 * test_uniform(rng) - 1.0;
}

/* The whole run with the allocation fail_at refused (0: none). Returns the allocations counted. */
static long
run(const config_t *c, size_t cache_bytes, long fail_at, outcome_t *out, size_t *peak,
    uint64_t *prunes)
{
  oom_t o;
  sd_allocator_t a = test_alloc_init(&o, fail_at);
  sd_tree_params_t p;
  sd_tree_params_init(&p);
  p.channels = 2;
  p.sample = field;
  p.mode = c->mode;
  p.ondemand_test = c->test;
  p.error_measure = c->measure;
  p.threshold = c->threshold;
  p.max_depth = 2 * SD_DIM + 2;
  p.cache_bytes = cache_bytes;
  p.alloc = &a;
  char err[256], path[600];
  snprintf(path, sizeof path, "%s/t.dump", scratch_dir);
  long f0 = o.failures;
  sd_tree_t *t = NULL;
  sd_status_t st = sd_tree_new(&p, &t, err, sizeof err);
  if (account(&o, f0, st, out, &out->in_new, "sd_tree_new", fail_at)) {
    CHECK(st != SD_OK && t == NULL, "N=%ld: new failed but made a tree", fail_at);
    CHECK(o.live_bytes == 0 && o.live_blocks == 0, "N=%ld: failed new leaks %zu bytes", fail_at,
          o.live_bytes);
    st = sd_tree_new(&p, &t, err, sizeof err); /* nothing fails twice */
    CHECK(st == SD_OK, "N=%ld: new after a failure: %s", fail_at, err);
  }
  uint64_t rng = 12345;
  sd_tree_cursor_t cur;
  sd_tree_cursor_init(&cur);
  for (int q = 0; q < QUERIES; q++) {
    double x[SD_DIM];
    sd_query_result_t r;
    point(&rng, x);
    if (q % 3 == 2) /* a coherent neighbour of the last point, through the cursor */
      for (int j = 0; j < SD_DIM; j++)
        x[j] = x[j] * 0.01;
    unsigned flags = q % 4 == 3 ? SD_QUERY_INTERPOLATE : SD_QUERY_REFINE | SD_QUERY_INTERPOLATE;
    f0 = o.failures;
    st = q % 2 ? sd_tree_query_cursor(t, x, flags, &cur, &r) : sd_tree_query(t, x, flags, &r);
    if (account(&o, f0, st, out, &out->in_query, "query", fail_at)) {
      check_valid(&o, t, "a failed query", fail_at);
      sd_tree_cursor_init(&cur);
      st = sd_tree_query(t, x, flags, &r);
      CHECK(st == SD_OK, "N=%ld: the query again: %s", fail_at, sd_status_string(st));
    }
    if (st == SD_OK && r.answer == SD_ANSWER_INTERPOLATED)
      CHECK(isfinite(r.values[0]) && isfinite(r.values[1]), "N=%ld: non-finite answer", fail_at);
  }
  check_valid(&o, t, "the queries", fail_at);
  sd_tree_stats_t ts;
  sd_crack_stats_t cs;
  f0 = o.failures;
  sd_tree_stats(t, &ts);
  sd_tree_cracks(t, &cs);
  CHECK(o.failures == f0, "N=%ld: stats/cracks allocate (and cannot report failure)", fail_at);
  CHECK(cs.cracked_leaves <= cs.final_leaves, "N=%ld: cracks", fail_at);
  if (c->mode == SD_REFINE_COMPATIBLE)
    CHECK(cs.cracked_leaves == 0, "N=%ld: a compatible tree has cracks", fail_at);
  if (peak) {
    *peak = ts.peak_bytes;
    if (getenv("TEST_OOM_VERBOSE"))
      fprintf(stderr, "%s: %llu nodes, %llu vertices, peak %zu bytes, %ld allocations\n", c->name,
              (unsigned long long)ts.nodes, (unsigned long long)ts.vertices, ts.peak_bytes, o.count);
  }
  if (prunes)
    *prunes = ts.prunes;

  /* dump and load through the same allocator */
  f0 = o.failures;
  st = sd_tree_dump(t, path, NULL, NULL, err, sizeof err);
  int dumped = 1;
  if (account(&o, f0, st, out, &out->in_dump, "dump", fail_at) && st != SD_OK) {
    CHECK(dir_is_empty(scratch_dir), "N=%ld: a failed dump left a file", fail_at);
    dumped = 0;
  }
  check_valid(&o, t, "dump", fail_at);
  if (dumped) {
    sd_tree_t *u = NULL;
    f0 = o.failures;
    st = sd_tree_load(path, &p, &u, err, sizeof err);
    if (account(&o, f0, st, out, &out->in_load, "load", fail_at)) {
      CHECK(st != SD_OK && u == NULL, "N=%ld: a failed load made a tree", fail_at);
      st = sd_tree_load(path, &p, &u, err, sizeof err);
      CHECK(st == SD_OK, "N=%ld: load again: %s", fail_at, err);
    }
    check_valid(&o, u, "load", fail_at);
    for (int q = 0; q < LOADED_QUERIES; q++) {
      double x[SD_DIM];
      sd_query_result_t r;
      point(&rng, x);
      f0 = o.failures;
      st = sd_tree_query(u, x, SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, &r);
      if (account(&o, f0, st, out, &out->in_loaded_query, "query of the loaded tree", fail_at)) {
        check_valid(&o, u, "a failed query of the loaded tree", fail_at);
        CHECK(sd_tree_query(u, x, SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, &r) == SD_OK,
              "N=%ld: loaded query again", fail_at);
      }
    }
    check_valid(&o, u, "the loaded tree's queries", fail_at);
    sd_tree_destroy(u);
    CHECK(unlink(path) == 0, "remove %s", path);
  }
  sd_tree_destroy(t);
  CHECK(o.live_bytes == 0 && o.live_blocks == 0, "N=%ld (%s): %zu bytes in %ld blocks leaked",
        fail_at, c->name, o.live_bytes, o.live_blocks);
  CHECK(o.failures == (fail_at >= 1 && fail_at <= o.count), "N=%ld: failures %ld", fail_at,
        o.failures);
  if (fail_at && !o.failures)
    out->in_other++; /* the run took another path and never reached N */
  return o.count;
}

int
main(void)
{
  const char *tmp = getenv("TMPDIR") ? getenv("TMPDIR") : "/tmp";
  char dir[512];
  snprintf(dir, sizeof dir, "%s/test_oom_%ld", tmp, (long)getpid());
  CHECK(mkdir(dir, 0700) == 0, "mkdir %s", dir);
  scratch_dir = dir;

  static const config_t configs[] = {
    {SD_REFINE_COMPATIBLE, SD_ONDEMAND_VERTEX_HASH, SD_ERROR_VERTEX_SPREAD, 0.3, "compatible"},
    {SD_REFINE_ON_DEMAND, SD_ONDEMAND_VERTEX_HASH, SD_ERROR_VERTEX_SPREAD, 0.12, "on_demand/hash"},
    {SD_REFINE_ON_DEMAND, SD_ONDEMAND_FACET, SD_ERROR_BARYCENTER, 0.12, "on_demand/facet+bary"},
    {SD_REFINE_NONE, SD_ONDEMAND_VERTEX_HASH, SD_ERROR_VERTEX_SPREAD, 0.12, "none"},
  };
  long total_points = 0;
  printf("%-22s %10s %6s %8s %9s %9s %5s %6s %5s %5s %7s %6s\n", "mode", "budget", "prunes", "points",
         "reported", "absorbed", "new", "query", "dump", "load", "loadedq", "other");
  for (size_t i = 0; i < sizeof configs / sizeof configs[0]; i++) {
    const config_t *c = &configs[i];
    outcome_t none = {0};
    size_t peak = 0;
    run(c, 0, 0, &none, &peak, NULL);
    /* a budget well under the unbounded run's peak, so that the LRU prune runs */
    size_t budget = peak / 3;
    uint64_t prunes = 0;
    for (int k = 0; k < 8; k++, budget /= 2) {
      run(c, budget, 0, &none, NULL, &prunes);
      if (prunes > 0)
        break;
    }
    CHECK(prunes > 0, "%s: no budget down to %zu made the tree prune", c->name, budget);
    outcome_t out = {0};
    long n = run(c, budget, 0, &out, NULL, NULL);
    CHECK(n > 0, "no allocations counted");
    for (long k = 1; k <= n; k++)
      run(c, budget, k, &out, NULL, NULL);
    CHECK(out.reported + out.absorbed + out.in_other == n, "%s: %ld + %ld + %ld != %ld", c->name,
          out.reported, out.absorbed, out.in_other, n);
    printf("%-22s %10zu %6llu %8ld %9ld %9ld %5ld %6ld %5ld %5ld %7ld %6ld\n", c->name, budget,
           (unsigned long long)prunes, n,
           out.reported, out.absorbed, out.in_new, out.in_query, out.in_dump, out.in_load,
           out.in_loaded_query, out.in_other);
    total_points += n;
  }
  printf("allocation points covered: %ld (every one failed once, in its own run)\n", total_points);
  CHECK(dir_is_empty(dir), "files left in %s", dir);
  rmdir(dir);
  printf("test_oom: %ld checks passed\n", sd_test_checks);
  return 0;
}
