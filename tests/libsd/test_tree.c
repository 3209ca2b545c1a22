/* test_tree.c: the adaptive tree over analytic functions: termination, sampling once, the three
 * refinement modes, C0 continuity, the LRU cache and concurrent queries.
 */
#include <math.h>
#include <pthread.h>
#include <string.h>
#include <time.h>

#include "sd/sd.h"
#include "sd/sd_nodes.h"
#include "sd/sd_verts.h"
#include "test_util.h"

/* ---- functions and a recording sampler --------------------------------------------------- */

enum { F_CONST, F_LINEAR, F_SMOOTH, F_STEP };

typedef struct {
  int fn;
  int fail_after;          /* fail the call after this many samples (-1 = never) */
  pthread_mutex_t mu;
  /* every lattice point sampled, with its count (open addressing on the packed key) */
  sd_key_t *keys;
  int *counts;
  size_t cap, n, calls, dup;
  const sd_tree_t *tree;   /* to map domain points back to the lattice */
} sampler_t;

static void
eval(int fn, const double x[SD_DIM], float *out)
{
  double lin = 0.3;
  for (int j = 0; j < SD_DIM; j++)
    lin += (0.1 + 0.05 * j) * x[j];
  switch (fn) {
  case F_CONST:
    out[0] = 0.25f;
    out[1] = 0.5f;
    break;
  case F_LINEAR:
    out[0] = (float)lin;
    out[1] = (float)(0.5 - 0.2 * x[0] + 0.1 * x[SD_DIM - 1]);
    break;
  case F_SMOOTH: {
    double s = 1.0;
    for (int j = 0; j < SD_DIM; j++)
      s *= cos(1.3 * x[j] + 0.2 * j);
    out[0] = (float)(0.5 + 0.4 * s);
    out[1] = (float)(0.3 + 0.2 * sin(2.0 * x[0] + x[1]));
    break;
  }
  case F_STEP:
    out[0] = x[0] + 0.37 * x[1] > 0.11 ? 1.0f : 0.0f;
    out[1] = 0.0f;
    break;
  }
}

static int
sample_fn(void *user, const double x[SD_DIM], float *out)
{
  sampler_t *s = user;
  eval(s->fn, x, out);
  pthread_mutex_lock(&s->mu);
  s->calls++;
  int fail = s->fail_after >= 0 && s->calls > (size_t)s->fail_after;
  if (s->keys) {
    double p[SD_DIM];
    sd_coord_t c[SD_DIM];
    sd_point_from_unit(x, p); /* the trees here use the default domain [-1,1]^d */
    for (int j = 0; j < SD_DIM; j++)
      c[j] = (sd_coord_t)llround(p[j]);
    sd_key_t k = sd_vertex_key(c);
    size_t i = (size_t)(k * 0x9e3779b97f4a7c15ULL >> 20) % s->cap;
    while (s->keys[i] != SD_KEY_NONE && s->keys[i] != k)
      i = (i + 1) % s->cap;
    if (s->keys[i] == k) {
      s->counts[i]++;
      s->dup++;
    } else {
      s->keys[i] = k;
      s->counts[i] = 1;
      s->n++;
    }
  }
  pthread_mutex_unlock(&s->mu);
  return fail;
}

static void
sampler_init(sampler_t *s, int fn, size_t cap)
{
  memset(s, 0, sizeof *s);
  s->fn = fn;
  s->fail_after = -1;
  pthread_mutex_init(&s->mu, NULL);
  s->cap = cap;
  s->keys = malloc(cap * sizeof *s->keys);
  s->counts = malloc(cap * sizeof *s->counts);
  CHECK(s->keys && s->counts, "out of memory");
  for (size_t i = 0; i < cap; i++)
    s->keys[i] = SD_KEY_NONE;
}

static void
sampler_free(sampler_t *s)
{
  free(s->keys);
  free(s->counts);
  pthread_mutex_destroy(&s->mu);
}

static sd_tree_t *
make_tree(sampler_t *smp, sd_refine_mode_t mode, double thr, int depth)
{
  sd_tree_params_t p;
  sd_tree_params_init(&p);
  p.channels = 2;
  p.sample = sample_fn;
  p.sample_user = smp;
  p.mode = mode;
  p.threshold = thr;
  p.max_depth = depth;
  sd_tree_t *t = NULL;
  char err[256];
  sd_status_t st = sd_tree_new(&p, &t, err, sizeof err);
  CHECK(st == SD_OK, "sd_tree_new: %s", err);
  smp->tree = t;
  return t;
}

static void
random_point(uint64_t *rng, double x[SD_DIM])
{
  for (int j = 0; j < SD_DIM; j++)
    x[j] = 2.0 * test_uniform(rng) - 1.0;
}

static void
check_tree(const sd_tree_t *t, const char *what)
{
  char err[256];
  sd_status_t st = sd_tree_check(t, err, sizeof err);
  CHECK(st == SD_OK, "%s: %s", what, err);
}

/* ---- termination and sampling --------------------------------------------------------------- */

static void
test_constant_and_linear(void)
{
  sampler_t smp;
  sampler_init(&smp, F_CONST, 1 << 12);
  sd_tree_t *t = make_tree(&smp, SD_REFINE_ON_DEMAND, 0.001, SD_MAX_LEVEL < 30 ? SD_MAX_LEVEL : 30);
  uint64_t rng = 1;
  for (int q = 0; q < 2000; q++) {
    double x[SD_DIM];
    sd_query_result_t r;
    random_point(&rng, x);
    CHECK(sd_tree_query(t, x, SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, &r) == SD_OK, "query");
    CHECK(r.answer == SD_ANSWER_INTERPOLATED && fabs(r.values[0] - 0.25) < 1e-7, "constant");
  }
  sd_tree_stats_t st;
  sd_tree_stats(t, &st);
  CHECK(st.nodes == SD_ROOTS && st.vertex_samples == (1u << SD_DIM),
        "constant: the roots suffice (%llu nodes, %llu samples)", (unsigned long long)st.nodes,
        (unsigned long long)st.vertex_samples);
  sd_tree_destroy(t);
  sampler_free(&smp);

  /* linear with the barycentre measure: the interpolant is exact, so the roots suffice */
  sampler_init(&smp, F_LINEAR, 1 << 12);
  sd_tree_params_t p;
  sd_tree_params_init(&p);
  p.channels = 2;
  p.sample = sample_fn;
  p.sample_user = &smp;
  p.threshold = 1e-5;
  p.error_measure = SD_ERROR_BARYCENTER;
  CHECK(sd_tree_new(&p, &t, NULL, 0) == SD_OK, "new");
  smp.tree = t;
  double maxerr = 0.0;
  for (int q = 0; q < 2000; q++) {
    double x[SD_DIM];
    sd_query_result_t r;
    float f[2];
    random_point(&rng, x);
    CHECK(sd_tree_query(t, x, SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, &r) == SD_OK, "query");
    eval(F_LINEAR, x, f);
    maxerr = fmax(maxerr, fabs(r.values[0] - f[0]));
  }
  sd_tree_stats(t, &st);
  CHECK(st.nodes == SD_ROOTS, "linear + barycentre measure: %llu nodes",
        (unsigned long long)st.nodes);
  CHECK(maxerr < 1e-6, "linear interpolated with error %g", maxerr);
  sd_tree_destroy(t);
  sampler_free(&smp);
  /* a minimum depth refines even a constant function down to it, and no further */
  sampler_init(&smp, F_CONST, 1 << 14);
  sd_tree_params_init(&p);
  p.channels = 2;
  p.sample = sample_fn;
  p.sample_user = &smp;
  p.min_depth = SD_DIM + 1;
  CHECK(sd_tree_new(&p, &t, NULL, 0) == SD_OK, "new");
  for (int q = 0; q < 2000; q++) {
    double x[SD_DIM];
    sd_query_result_t r;
    random_point(&rng, x);
    CHECK(sd_tree_query(t, x, SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, &r) == SD_OK, "query");
    CHECK(r.leaf.level == SD_DIM + 1, "min depth: answered at level %d", r.leaf.level);
  }
  check_tree(t, "min depth");
  sd_tree_destroy(t);
  sampler_free(&smp);
  p.min_depth = SD_MAX_LEVEL + 1;
  CHECK(sd_tree_new(&p, &t, NULL, 0) == SD_ERR_INVALID_ARGUMENT, "min depth out of range");
  printf("constant and linear functions: the %d roots suffice; min_depth %d refines to it\n",
         SD_ROOTS, SD_DIM + 1);
}

/* Smooth: the error falls with the threshold; every final leaf meets the rule; samples once. */
static void
test_smooth(sd_refine_mode_t mode, const char *name)
{
  double prev_err = 1e9;
  printf("smooth, %s:", name);
  for (double thr = 0.1; thr > 0.01; thr /= 2.5) {
    sampler_t smp;
    sampler_init(&smp, F_SMOOTH, 1 << 20);
    /* a conforming closure grows fast with depth: keep its tree small */
    int depth = mode == SD_REFINE_COMPATIBLE ? 2 * SD_DIM + 4 : 3 * SD_DIM + 6;
    sd_tree_t *t = make_tree(&smp, mode, thr, depth);
    uint64_t rng = 7;
    double err = 0.0;
    int n = 1500;
    for (int q = 0; q < n; q++) {
      double x[SD_DIM];
      sd_query_result_t r;
      float f[2];
      random_point(&rng, x);
      CHECK(sd_tree_query(t, x, SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, &r) == SD_OK, "query");
      CHECK(r.answer == SD_ANSWER_INTERPOLATED || r.answer == SD_ANSWER_DEPTH_STOP, "answer");
      if (mode == SD_REFINE_ON_DEMAND)
        CHECK(!r.hanging, "on-demand answered from a leaf with a hanging vertex");
      eval(F_SMOOTH, x, f);
      err += fabs(r.values[0] - f[0]);
    }
    err /= n;
    check_tree(t, name);
    sd_tree_stats_t st;
    sd_tree_stats(t, &st);
    CHECK(smp.dup == 0, "%zu vertices sampled more than once", smp.dup);
    CHECK(smp.n == st.vertices && st.vertex_samples == st.vertices,
          "samples %zu, vertices %llu, vertex samples %llu", smp.n,
          (unsigned long long)st.vertices, (unsigned long long)st.vertex_samples);
    CHECK(err < prev_err, "error did not fall: %g at threshold %g after %g", err, thr, prev_err);
    printf(" thr %.3f: %llu samples, mean error %.5f;", thr,
           (unsigned long long)st.vertex_samples, err);
    prev_err = err;
    sd_tree_destroy(t);
    sampler_free(&smp);
  }
  printf("\n");
}

/* Step: refinement concentrates at the discontinuity. */
static void
test_step(void)
{
  sampler_t smp;
  sampler_init(&smp, F_STEP, 1 << 20);
  const int depth = 4 * SD_DIM + 2;
  sd_tree_t *t = make_tree(&smp, SD_REFINE_COMPATIBLE, 0.1, depth);
  uint64_t rng = 3;
  long depth_answers = 0;
  for (int q = 0; q < 3000; q++) {
    double x[SD_DIM];
    sd_query_result_t r;
    random_point(&rng, x);
    CHECK(sd_tree_query(t, x, SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, &r) == SD_OK, "query");
    if (r.answer == SD_ANSWER_DEPTH_STOP) {
      depth_answers++;
      /* a depth-stopped leaf straddles the step: the plane crosses it */
      double g = x[0] + 0.37 * x[1] - 0.11;
      CHECK(fabs(g) < 0.5, "depth stop far (%g) from the discontinuity", g);
    } else {
      float f[2];
      eval(F_STEP, x, f);
      CHECK(fabs(r.values[0] - f[0]) <= 0.1 + 1e-9, "step interpolated with error %g",
            fabs(r.values[0] - f[0]));
    }
  }
  check_tree(t, "step");
  /* mean leaf level near the plane vs far from it */
  double near_sum = 0, far_sum = 0;
  long near_n = 0, far_n = 0;
  size_t cur = 0;
  const sd_node_t *n;
  while ((n = sd_tree_next_node(t, &cur)) != NULL) {
    sd_simplex_t s;
    if ((n->flags & SD_NODE_REFINED) || !sd_simplex_from_key(n->key, &s))
      continue;
    sd_coord_t v[SD_CORNERS][SD_DIM];
    sd_simplex_vertices(&s, v);
    double c[SD_DIM] = {0}, x[SD_DIM];
    for (int i = 0; i < SD_CORNERS; i++)
      for (int j = 0; j < SD_DIM; j++)
        c[j] += v[i][j] / (double)SD_CORNERS;
    sd_tree_to_domain(t, c, x);
    double g = fabs(x[0] + 0.37 * x[1] - 0.11);
    if (g < 0.05) {
      near_sum += s.level;
      near_n++;
    } else if (g > 0.5) {
      far_sum += s.level;
      far_n++;
    }
  }
  CHECK(near_n > 0 && far_n > 0, "leaves near %ld far %ld", near_n, far_n);
  CHECK(near_sum / near_n > far_sum / far_n + 2.0, "near mean level %.2f, far %.2f",
        near_sum / near_n, far_sum / far_n);
  CHECK(depth_answers > 0, "no leaf reached the depth constraint at the step");
  printf("step: mean leaf level %.2f at the discontinuity, %.2f away; %ld depth-stopped answers\n",
         near_sum / near_n, far_sum / far_n, depth_answers);
  sd_tree_destroy(t);
  sampler_free(&smp);
}

/* ---- modes: conformity, cracks, C0 ------------------------------------------------------------- */

static double
facet_value(const sd_tree_t *t, const sd_simplex_t *s, const double p[SD_DIM])
{
  double lam[SD_CORNERS], out[2];
  sd_simplex_barycentric(s, p, lam);
  CHECK(sd_verts_interpolate(sd_tree_verts(t), s, lam, out) == SD_OK, "interpolate");
  return out[0];
}

static void
test_modes(void)
{
  sd_crack_stats_t cs[3];
  const char *names[3] = {"compatible", "on-demand", "none"};
  for (int mode = 0; mode < 3; mode++) {
    sampler_t smp;
    sampler_init(&smp, F_STEP, 1 << 20);
    sd_tree_t *t = make_tree(&smp, (sd_refine_mode_t)mode, 0.1, 3 * SD_DIM + 3);
    uint64_t rng = 11;
    for (int q = 0; q < 2000; q++) {
      double x[SD_DIM];
      sd_query_result_t r;
      random_point(&rng, x);
      CHECK(sd_tree_query(t, x, SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, &r) == SD_OK, "query");
      if (mode == SD_REFINE_ON_DEMAND)
        CHECK(!r.hanging, "on-demand answered from a leaf with a hanging vertex");
      if (mode == SD_REFINE_COMPATIBLE && q % 400 == 0)
        check_tree(t, "compatible, during refinement"); /* conforming at every stage */
    }
    check_tree(t, names[mode]);
    sd_tree_cracks(t, &cs[mode]);
    if (mode == SD_REFINE_COMPATIBLE) {
      CHECK(cs[mode].cracked_leaves == 0, "compatible mesh has %llu cracked leaves",
            (unsigned long long)cs[mode].cracked_leaves);
      /* C0: across every interior facet of every leaf, both sides interpolate alike */
      long facets = 0;
      double worst = 0.0;
      size_t cur = 0;
      const sd_node_t *n;
      while ((n = sd_tree_next_node(t, &cur)) != NULL) {
        sd_simplex_t s, nb;
        if ((n->flags & SD_NODE_REFINED) || !sd_simplex_from_key(n->key, &s))
          continue;
        sd_coord_t v[SD_CORNERS][SD_DIM];
        sd_simplex_vertices(&s, v);
        for (int i = 0; i <= SD_DIM; i++) {
          int r = sd_nodes_leaf_neighbor(sd_tree_nodes(t), &s, i, &nb);
          CHECK(r >= 0, "leaf_neighbor says not conforming");
          if (r == 0)
            continue;
          /* a random point of the facet opposite vertex i */
          double w[SD_CORNERS], sum = 0, p[SD_DIM] = {0};
          for (int m = 0; m <= SD_DIM; m++) {
            w[m] = m == i ? 0.0 : 0.1 + test_uniform(&rng);
            sum += w[m];
          }
          for (int m = 0; m <= SD_DIM; m++)
            for (int j = 0; j < SD_DIM; j++)
              p[j] += w[m] / sum * v[m][j];
          double a = facet_value(t, &s, p), b = facet_value(t, &nb, p);
          worst = fmax(worst, fabs(a - b));
          facets++;
        }
      }
      CHECK(worst <= 1e-12, "interpolation jumps by %g across a facet", worst);
      printf("compatible: C0 across %ld leaf facets (largest jump %.1e)\n", facets, worst);
    }
    sd_tree_destroy(t);
    sampler_free(&smp);
  }
  for (int mode = 0; mode < 3; mode++)
    printf("%s: %llu of %llu final leaves cracked, %llu of %llu answers from cracked leaves\n",
           names[mode], (unsigned long long)cs[mode].cracked_leaves,
           (unsigned long long)cs[mode].final_leaves, (unsigned long long)cs[mode].cracked_answers,
           (unsigned long long)cs[mode].answered);
  CHECK(cs[SD_REFINE_NONE].cracked_leaves > 0, "mode none shows no cracks");
  CHECK(cs[SD_REFINE_ON_DEMAND].cracked_answers * cs[SD_REFINE_NONE].answered <
            cs[SD_REFINE_NONE].cracked_answers * cs[SD_REFINE_ON_DEMAND].answered,
        "on-demand answers from cracked leaves as often as none");
}

/* ---- the LRU cache ------------------------------------------------------------------------- */

static void
test_cache(void)
{
  /* In mode none a point's final leaf depends only on the function, so a pruned tree must give
   * bit-identical answers to an unbounded one, re-sampling only what it dropped. */
  const int nq = 6000;
  sampler_t s1, s2;
  sampler_init(&s1, F_SMOOTH, 1 << 20);
  sampler_init(&s2, F_SMOOTH, 1 << 20);
  sd_tree_t *big = make_tree(&s1, SD_REFINE_NONE, 0.03, 3 * SD_DIM + 4);
  double (*ans)[2] = malloc(sizeof(double[2]) * nq);
  double (*pts)[SD_DIM] = malloc(sizeof(double[SD_DIM]) * nq);
  CHECK(ans && pts, "out of memory");
  uint64_t rng = 5;
  for (int q = 0; q < nq; q++) {
    sd_query_result_t a;
    random_point(&rng, pts[q]);
    /* revisit earlier regions: a third of the queries repeat a drifting sequence */
    if (q % 3 == 0) {
      uint64_t r2 = 5 + (uint64_t)(q / 3);
      random_point(&r2, pts[q]);
    }
    CHECK(sd_tree_query(big, pts[q], SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, &a) == SD_OK, "q");
    ans[q][0] = a.values[0];
    ans[q][1] = a.values[1];
  }
  sd_tree_stats_t sb;
  sd_tree_stats(big, &sb);
  sd_tree_params_t p = *sd_tree_params(big);
  p.sample_user = &s2;
  p.cache_bytes = sb.bytes / 4; /* a quarter of the unbounded tree */
  sd_tree_t *small = NULL;
  CHECK(sd_tree_new(&p, &small, NULL, 0) == SD_OK, "new");
  s2.tree = small;
  for (int q = 0; q < nq; q++) {
    sd_query_result_t b;
    CHECK(sd_tree_query(small, pts[q], SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, &b) == SD_OK, "q");
    CHECK(ans[q][0] == b.values[0] && ans[q][1] == b.values[1],
          "pruned tree answered %g, unbounded %g", b.values[0], ans[q][0]);
  }
  free(ans);
  free(pts);
  check_tree(small, "pruned tree");
  sd_tree_stats_t ss;
  sd_tree_stats(small, &ss);
  CHECK(ss.prunes > 0, "the budget never triggered a prune (unbounded tree %zu bytes)", sb.bytes);
  /* the stated constant: table headroom of ROOM_NODES/ROOM_VERTS slots, under 64 KiB */
  CHECK(ss.peak_bytes <= p.cache_bytes + 64 * 1024, "peak %zu bytes over budget %zu",
        ss.peak_bytes, p.cache_bytes);
  CHECK(s2.dup > 0 && s2.dup <= ss.pruned_vertices, "re-samples %zu, dropped vertices %llu",
        s2.dup, (unsigned long long)ss.pruned_vertices);
  CHECK(s1.dup == 0, "unbounded tree re-sampled");
  printf("cache: budget %zu bytes, peak %zu, unbounded %zu; %llu prunes dropped %llu vertices, "
         "%zu re-sampled; answers identical\n",
         p.cache_bytes, ss.peak_bytes, sb.bytes, (unsigned long long)ss.prunes,
         (unsigned long long)ss.pruned_vertices, s2.dup);
  sd_tree_destroy(big);
  sd_tree_destroy(small);
  sampler_free(&s1);
  sampler_free(&s2);

  /* compatible and on-demand stay valid (conforming, for compatible) under pruning. A
   * conforming mesh can only shrink to the closure of its recently used leaves, which for
   * scattered queries is far larger than a lazy tree: it gets a larger budget and is checked for
   * validity and conformity, not for the bound. */
  for (int mode = 0; mode < 2; mode++) {
    const int nqm = mode == SD_REFINE_COMPATIBLE ? nq / 12 : nq;
    const double thr = mode == 0 ? 0.08 : 0.03;
    const int depth = mode == 0 ? 2 * SD_DIM + 5 : 3 * SD_DIM + 4;
    /* the unbounded size of the same run sets the compatible budget (a third of it) */
    sampler_t s;
    sampler_init(&s, F_SMOOTH, 1 << 20);
    sd_tree_t *t = make_tree(&s, (sd_refine_mode_t)mode, thr, depth);
    uint64_t rng0 = rng;
    for (int q = 0; q < nqm && mode == SD_REFINE_COMPATIBLE; q++) {
      double x[SD_DIM];
      random_point(&rng0, x);
      CHECK(sd_tree_query(t, x, SD_QUERY_REFINE, NULL) == SD_OK, "q");
    }
    sd_tree_stats_t full;
    sd_tree_stats(t, &full);
    sd_tree_params_t pp = *sd_tree_params(t);
    sd_tree_destroy(t);
    pp.cache_bytes = mode == SD_REFINE_COMPATIBLE ? full.bytes / 3 : p.cache_bytes;
    rng0 = rng; /* the same queries again */
    CHECK(sd_tree_new(&pp, &t, NULL, 0) == SD_OK, "new");
    s.tree = t;
    for (int q = 0; q < nqm; q++) {
      double x[SD_DIM];
      sd_query_result_t r;
      random_point(&rng0, x);
      CHECK(sd_tree_query(t, x, SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, &r) == SD_OK, "q");
      if (mode == SD_REFINE_ON_DEMAND)
        CHECK(!r.hanging, "hanging answer under pruning");
      if (q % 500 == 0)
        check_tree(t, "pruned, during refinement");
    }
    check_tree(t, "pruned");
    sd_tree_stats_t st;
    sd_tree_stats(t, &st);
    if (full.nodes > 4000 || mode != SD_REFINE_COMPATIBLE)
      CHECK(st.prunes > 0, "no prune in mode %d", mode);
    if (mode == SD_REFINE_ON_DEMAND)
      CHECK(st.peak_bytes <= pp.cache_bytes + 64 * 1024, "peak %zu over budget %zu",
            st.peak_bytes, pp.cache_bytes);
    printf("cache, %s: budget %zu, peak %zu bytes, %llu prunes\n",
           mode == SD_REFINE_COMPATIBLE ? "compatible" : "on-demand", pp.cache_bytes,
           st.peak_bytes, (unsigned long long)st.prunes);
    sd_tree_destroy(t);
    sampler_free(&s);
  }
}

/* ---- coherent queries with a cursor ------------------------------------------------------- */

static void
test_cursor(void)
{
  for (int mode = 0; mode < 3; mode++) {
    sampler_t s1, s2;
    sampler_init(&s1, F_SMOOTH, 1 << 20);
    sampler_init(&s2, F_SMOOTH, 1 << 20);
    sd_tree_t *a = make_tree(&s1, (sd_refine_mode_t)mode, 0.03, 3 * SD_DIM + 2);
    sd_tree_t *b = make_tree(&s2, (sd_refine_mode_t)mode, 0.03, 3 * SD_DIM + 2);
    sd_tree_cursor_t cur;
    sd_tree_cursor_init(&cur);
    uint64_t rng = 31;
    double x[SD_DIM];
    random_point(&rng, x);
    for (int q = 0; q < 4000; q++) {
      /* a random walk: consecutive points are close, as adjacent pixels' rays */
      for (int j = 0; j < SD_DIM; j++) {
        x[j] += 0.01 * (test_uniform(&rng) - 0.5);
        x[j] = x[j] < -1 ? -1 : x[j] > 1 ? 1 : x[j];
      }
      /* blocks of refine + interpolate, interpolate-only and refine-only queries */
      static const unsigned kinds[3] = {SD_QUERY_REFINE | SD_QUERY_INTERPOLATE,
                                        SD_QUERY_INTERPOLATE, SD_QUERY_REFINE};
      unsigned flags = kinds[(q / 700) % 3];
      sd_query_result_t ra, rb;
      CHECK(sd_tree_query(a, x, flags, &ra) == SD_OK, "query");
      CHECK(sd_tree_query_cursor(b, x, flags, &cur, &rb) == SD_OK, "cursor query");
      CHECK(ra.answer == rb.answer &&
                (ra.answer == SD_ANSWER_NONE || ra.values[0] == rb.values[0]) &&
                ra.hanging == rb.hanging && sd_simplex_equal(&ra.leaf, &rb.leaf),
            "mode %d query %d: cursor answered %g (%d), plain %g (%d)", mode, q, rb.values[0],
            (int)rb.answer, ra.values[0], (int)ra.answer);
    }
    sd_tree_stats_t sa, sb;
    sd_tree_stats(a, &sa);
    sd_tree_stats(b, &sb);
    CHECK(sa.nodes == sb.nodes && sa.interpolated == sb.interpolated, "trees differ");
    CHECK(sb.cursor_hits > 1000, "the cursor answered only %llu queries itself",
          (unsigned long long)sb.cursor_hits);
    printf("cursor, mode %d: identical answers over 4000 coherent queries, %llu from the cursor\n",
           mode, (unsigned long long)sb.cursor_hits);
    sd_tree_destroy(a);
    sd_tree_destroy(b);
    sampler_free(&s1);
    sampler_free(&s2);
  }
}

/* ---- callback failure -------------------------------------------------------------------- */

static void
test_callback_failure(void)
{
  sampler_t smp;
  sampler_init(&smp, F_SMOOTH, 1 << 12);
  smp.fail_after = 40;
  sd_tree_t *t = make_tree(&smp, SD_REFINE_COMPATIBLE, 0.001, 20);
  uint64_t rng = 9;
  sd_status_t st = SD_OK;
  for (int q = 0; q < 200 && st == SD_OK; q++) {
    double x[SD_DIM];
    sd_query_result_t r;
    random_point(&rng, x);
    st = sd_tree_query(t, x, SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, &r);
  }
  CHECK(st == SD_ERR_CALLBACK, "a failing callback gave status %d", (int)st);
  double x[SD_DIM] = {0};
  CHECK(sd_tree_query(t, x, SD_QUERY_REFINE, NULL) == SD_ERR_CALLBACK, "failure is sticky");
  sd_tree_destroy(t);
  sampler_free(&smp);
  sd_tree_params_t p;
  sd_tree_params_init(&p);
  char err[128];
  CHECK(sd_tree_new(&p, &t, err, sizeof err) == SD_ERR_INVALID_ARGUMENT && t == NULL, "no cb");
  p.sample = sample_fn;
  p.channels = 2;
  p.threshold = -1;
  CHECK(sd_tree_new(&p, &t, err, sizeof err) == SD_ERR_INVALID_ARGUMENT, "bad threshold");
  CHECK(strstr(err, "threshold") != NULL, "message: %s", err);
}

/* ---- threads ---------------------------------------------------------------------------------- */

typedef struct {
  sd_tree_t *t;
  const double (*pts)[SD_DIM];
  int from, to;
  unsigned flags;
  double *out;
  int hanging;
} job_t;

static void *
run_job(void *arg)
{
  job_t *j = arg;
  for (int q = j->from; q < j->to; q++) {
    sd_query_result_t r;
    if (sd_tree_query(j->t, j->pts[q], j->flags, &r) != SD_OK)
      return (void *)1;
    if (j->out)
      j->out[q] = r.values[0];
    j->hanging += r.hanging;
  }
  return NULL;
}

static void
run_threads(sd_tree_t *t, const double (*pts)[SD_DIM], int n, int threads, unsigned flags,
            double *out, int *hanging)
{
  pthread_t th[8];
  job_t jobs[8];
  for (int i = 0; i < threads; i++) {
    /* interleaved blocks, so threads refine neighbouring regions at the same time */
    jobs[i] = (job_t){t, pts, n * i / threads, n * (i + 1) / threads, flags, out, 0};
    CHECK(pthread_create(&th[i], NULL, run_job, &jobs[i]) == 0, "pthread_create");
  }
  for (int i = 0; i < threads; i++) {
    void *rv;
    pthread_join(th[i], &rv);
    CHECK(rv == NULL, "a query failed in thread %d", i);
    if (hanging)
      *hanging += jobs[i].hanging;
  }
}

static void
test_threads(void)
{
  const int n = 3000;
  double (*pts)[SD_DIM] = malloc(sizeof(double[SD_DIM]) * n);
  double *one = malloc(sizeof(double) * n), *two = malloc(sizeof(double) * n);
  CHECK(pts && one && two, "out of memory");
  uint64_t rng = 21;
  for (int q = 0; q < n; q++)
    random_point(&rng, pts[q]);
  /* compatible, refine-only then interpolate-only: independent of order and thread count */
  sd_tree_stats_t st[2];
  for (int k = 0; k < 2; k++) {
    sampler_t smp;
    sampler_init(&smp, F_SMOOTH, 1 << 20);
    sd_tree_t *t = make_tree(&smp, SD_REFINE_COMPATIBLE, 0.05, 2 * SD_DIM + 4);
    int threads = k == 0 ? 1 : 3;
    /* refine-only passes until one changes nothing: then every query's path ends in an
     * evaluated final leaf and the tree is the unique fixed point, whatever the order */
    for (int pass = 0, changed = 1; changed; pass++) {
      sd_tree_stats_t before, after;
      CHECK(pass < 10, "refine passes do not converge");
      sd_tree_stats(t, &before);
      run_threads(t, (const double(*)[SD_DIM])pts, n, threads, SD_QUERY_REFINE, NULL, NULL);
      sd_tree_stats(t, &after);
      changed = after.bisections != before.bisections;
    }
    run_threads(t, (const double(*)[SD_DIM])pts, n, threads, SD_QUERY_INTERPOLATE,
                k == 0 ? one : two, NULL);
    check_tree(t, "threads");
    sd_tree_stats(t, &st[k]);
    CHECK(smp.dup == 0, "%zu vertices sampled twice with %d threads", smp.dup, threads);
    sd_tree_destroy(t);
    sampler_free(&smp);
  }
  CHECK(st[0].nodes == st[1].nodes && st[0].vertices == st[1].vertices,
        "tree differs: %llu/%llu nodes", (unsigned long long)st[0].nodes,
        (unsigned long long)st[1].nodes);
  for (int q = 0; q < n; q++)
    CHECK(one[q] == two[q], "query %d: %g with 1 thread, %g with 3", q, one[q], two[q]);
  /* on-demand from 3 threads: valid tree, no hanging answers, the error bound holds */
  sampler_t smp;
  sampler_init(&smp, F_SMOOTH, 1 << 20);
  sd_tree_t *t = make_tree(&smp, SD_REFINE_ON_DEMAND, 0.02, 3 * SD_DIM + 4);
  int hanging = 0;
  run_threads(t, (const double(*)[SD_DIM])pts, n, 3, SD_QUERY_REFINE | SD_QUERY_INTERPOLATE,
              two, &hanging);
  check_tree(t, "on-demand threads");
  CHECK(hanging == 0, "%d hanging answers with threads", hanging);
  CHECK(smp.dup == 0, "sampled twice");
  sd_tree_destroy(t);
  sampler_free(&smp);
  printf("threads: compatible two-pass identical with 1 and 3 threads (%llu nodes); on-demand "
         "valid\n",
         (unsigned long long)st[0].nodes);
  free(pts);
  free(one);
  free(two);
}

static double
now_s(void)
{
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

#define RUN(call)                                                    \
  do {                                                               \
    double t0_ = now_s();                                            \
    call;                                                            \
    printf("  (%s: %.2f s)\n", #call, now_s() - t0_);                 \
  } while (0)

int
main(void)
{
  setvbuf(stdout, NULL, _IOLBF, 0);
  RUN(test_constant_and_linear());
  RUN(test_smooth(SD_REFINE_COMPATIBLE, "compatible"));
  RUN(test_smooth(SD_REFINE_ON_DEMAND, "on-demand"));
  RUN(test_smooth(SD_REFINE_NONE, "none"));
  RUN(test_step());
  RUN(test_modes());
  RUN(test_cache());
  RUN(test_cursor());
  RUN(test_callback_failure());
  RUN(test_threads());
  printf("test_tree (d=%d): %ld checks: ok\n", SD_DIM, sd_test_checks);
  return 0;
}
