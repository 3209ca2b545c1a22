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
    if (mode == SD_REFINE_COMPATIBLE && full.nodes > 4000) {
      /* a budget far below what the conforming closure needs: the tree grows past it, but keeps
       * pruning whenever it has grown by a quarter since the last prune, so it stays well below
       * the unbounded size (a tree that stopped pruning would reach it) */
      pp.cache_bytes = full.bytes / 20;
      rng0 = rng;
      CHECK(sd_tree_new(&pp, &t, NULL, 0) == SD_OK, "new");
      s.tree = t;
      for (int q = 0; q < nqm; q++) {
        double x[SD_DIM];
        random_point(&rng0, x);
        CHECK(sd_tree_query(t, x, SD_QUERY_REFINE, NULL) == SD_OK, "q");
      }
      check_tree(t, "pruned far below its closure");
      sd_tree_stats(t, &st);
      CHECK(st.prunes >= 3 && st.peak_bytes < full.bytes / 2,
            "budget %zu: %llu prunes, peak %zu bytes, unbounded %zu", pp.cache_bytes,
            (unsigned long long)st.prunes, st.peak_bytes, full.bytes);
      printf("cache, compatible, budget %zu (a twentieth): peak %zu of the unbounded %zu bytes, "
             "%llu prunes\n",
             pp.cache_bytes, st.peak_bytes, full.bytes, (unsigned long long)st.prunes);
      sd_tree_destroy(t);
    }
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

/* ---- every answer against a plain recomputation, leaf by leaf --------------------------- */

/* A hanging vertex of s by brute force: a stored vertex at the midpoint of one of its edges,
 * looked up one by one through the public vertex lookup (no filter, no prefetch, no cursor). */
static int
brute_hanging(const sd_tree_t *t, const sd_simplex_t *s)
{
  sd_coord_t v[SD_CORNERS][SD_DIM];
  sd_simplex_vertices(s, v);
  for (int i = 0; i < SD_CORNERS; i++)
    for (int k = i + 1; k < SD_CORNERS; k++) {
      sd_coord_t m[SD_DIM];
      int lattice = 1;
      for (int j = 0; j < SD_DIM; j++) {
        const long sum = (long)v[i][j] + (long)v[k][j];
        lattice &= sum % 2 == 0;
        m[j] = (sd_coord_t)(sum / 2);
      }
      if (lattice && sd_tree_vertex(t, m))
        return 1;
    }
  return 0;
}

/* The fast paths of a query (the 5 vertex slots fetched together, the vertex filter that answers
 * the on-demand test's absent midpoints, the cursor's cached leaf and its region counter) against
 * what they stand for: after every query, the answering leaf is recomputed from its code (it
 * holds the point; its vertices are stored; the answer is the barycentric mix of their stored
 * values to 1e-12) and, on demand, its edge midpoints are looked up one by one (no hanging
 * vertex). A step function keeps the refinement uneven, so neighbours differ in level. */
static void
test_answers_oracle(void)
{
  for (int mode = 0; mode < 3; mode++) {
    for (int use_cursor = 0; use_cursor < 2; use_cursor++) {
      sampler_t smp;
      sampler_init(&smp, F_STEP, 1 << 20);
      const sd_refine_mode_t m = mode == 2 ? SD_REFINE_NONE
                                 : mode    ? SD_REFINE_ON_DEMAND
                                           : SD_REFINE_COMPATIBLE;
      sd_tree_t *t = make_tree(&smp, m, 0.05, 3 * SD_DIM + 4);
      sd_tree_cursor_t cur;
      sd_tree_cursor_init(&cur);
      uint64_t rng = 97 + (uint64_t)use_cursor;
      double x[SD_DIM];
      random_point(&rng, x);
      long checked = 0;
      double worst = 0.0;
      for (int q = 0; q < 3000; q++) {
        if (q % 50 == 0)
          random_point(&rng, x); /* runs of coherent points, as a row of pixels */
        for (int j = 0; j < SD_DIM; j++) {
          x[j] += 0.01 * (test_uniform(&rng) - 0.5);
          x[j] = x[j] < -1 ? -1 : x[j] > 1 ? 1 : x[j];
        }
        sd_query_result_t r;
        const unsigned flags = SD_QUERY_REFINE | SD_QUERY_INTERPOLATE;
        CHECK((use_cursor ? sd_tree_query_cursor(t, x, flags, &cur, &r)
                          : sd_tree_query(t, x, flags, &r)) == SD_OK,
              "query");
        if (r.answer != SD_ANSWER_INTERPOLATED)
          continue;
        double p[SD_DIM], lambda[SD_CORNERS];
        sd_coord_t v[SD_CORNERS][SD_DIM];
        sd_tree_from_domain(t, x, p);
        sd_simplex_barycentric(&r.leaf, p, lambda);
        sd_simplex_vertices(&r.leaf, v);
        for (int i = 0; i < SD_CORNERS; i++)
          CHECK(lambda[i] >= -1e-12, "query %d: the answering leaf does not hold the point", q);
        for (int c = 0; c < 2; c++) {
          double want = 0.0;
          for (int i = 0; i < SD_CORNERS; i++) {
            const float *val = sd_tree_vertex(t, (const sd_coord_t *)v[i]);
            CHECK(val != NULL, "query %d: a vertex of the answering leaf is not stored", q);
            if (val)
              want += lambda[i] * val[c];
          }
          const double d = fabs(r.values[c] - want);
          worst = d > worst ? d : worst;
          CHECK(d <= 1e-12 * (1.0 + fabs(want)),
                "query %d, channel %d: answered %.17g, leaf mix %.17g", q, c, r.values[c], want);
        }
        if (m == SD_REFINE_ON_DEMAND) {
          CHECK(!brute_hanging(t, &r.leaf),
                "query %d: on-demand answer from a leaf with a hanging vertex", q);
          CHECK(!r.hanging, "query %d: reported hanging", q);
        }
        checked++;
      }
      CHECK(checked > 1000, "only %ld interpolated answers checked", checked);
      /* the counters without the walk agree with the full statistics */
      {
        sd_tree_stats_t full, quick;
        sd_tree_stats(t, &full);
        sd_tree_counters(t, &quick);
        CHECK(quick.bisections == full.bisections && quick.samples == full.samples &&
                  quick.nodes == full.nodes && quick.vertices == full.vertices &&
                  quick.queries == full.queries && quick.prunes == full.prunes &&
                  quick.bytes == full.bytes && quick.leaves == 0 && quick.max_level == 0 &&
                  full.leaves > 0,
              "sd_tree_counters: %llu bisections, %llu nodes; sd_tree_stats: %llu, %llu",
              (unsigned long long)quick.bisections, (unsigned long long)quick.nodes,
              (unsigned long long)full.bisections, (unsigned long long)full.nodes);
      }
      /* the brute-force test is not vacuous: it finds the on-demand mesh's hanging vertices on
       * the leaves no query has used since a neighbour was split (and in mode none), and none
       * in compatible mode */
      long hanging_leaves = 0;
      size_t it = 0;
      const sd_node_t *n;
      while ((n = sd_tree_next_node(t, &it)) != NULL) {
        sd_simplex_t leaf;
        if (!(n->flags & SD_NODE_REFINED) && sd_simplex_from_key(n->key, &leaf) &&
            brute_hanging(t, &leaf))
          hanging_leaves++;
      }
      CHECK(m == SD_REFINE_COMPATIBLE ? hanging_leaves == 0 : hanging_leaves > 0,
            "%ld leaves with a hanging vertex found by brute force", hanging_leaves);
      printf("oracle, %s%s: %ld answers recomputed leaf by leaf, largest difference %.1e; %ld "
             "leaves of the mesh with a hanging vertex\n",
             mode == 2 ? "none" : mode ? "on-demand" : "compatible", use_cursor ? ", cursor" : "",
             checked, worst,
             hanging_leaves);
      sd_tree_destroy(t);
      sampler_free(&smp);
    }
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
  /* a callback that keeps failing fails the queries that need it (test_contract.c tests that
   * the tree recovers when it works again) */
  CHECK(sd_tree_query(t, x, SD_QUERY_REFINE, NULL) == SD_ERR_CALLBACK, "still failing");
  char why[256];
  CHECK(sd_tree_check(t, why, sizeof why) == SD_OK, "a tree with failed samples: %s", why);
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

/* ---- the caller's economy: resolution predicate, distance, parent check, surplus --------- */

/* The defaults, 2 channels of smp's function. */
static void
base_params(sd_tree_params_t *p, sampler_t *smp)
{
  sd_tree_params_init(p);
  p->channels = 2;
  p->sample = sample_fn;
  p->sample_user = smp;
}

/* A predicate that marches (DIRECT) every leaf with a vertex left of x0 = -0.5 whose error is
 * above the threshold, splits (SPLIT) every leaf above min_level whatever its error, and
 * records the errors it was given. */
typedef struct {
  int min_level, direct, calls;
  double max_error_seen;
} pred_t;

static int
predicate(void *user, const sd_simplex_t *s, const double v[SD_CORNERS][SD_DIM], double error)
{
  pred_t *p = user;
  p->calls++;
  if (error > p->max_error_seen)
    p->max_error_seen = error;
  if (s->level < p->min_level)
    return SD_RESOLUTION_SPLIT;
  if (p->direct)
    for (int i = 0; i < SD_CORNERS; i++)
      if (v[i][0] < -0.5)
        return SD_RESOLUTION_DIRECT;
  return SD_RESOLUTION_CONTINUE;
}

static void
test_resolution(void)
{
  sampler_t smp;
  pred_t pr = {2 * SD_DIM, 1, 0, 0.0};
  sampler_init(&smp, F_CONST, 1 << 16);
  sd_tree_params_t p;
  base_params(&p, &smp);
  p.resolution = predicate;
  p.resolution_user = &pr;
  sd_tree_t *t = NULL;
  char err[256];
  CHECK(sd_tree_new(&p, &t, err, sizeof err) == SD_OK, "%s", err);
  smp.tree = t;
  /* a constant: e(S) = 0 everywhere, yet SPLIT refines every queried leaf to min_level, and
   * DIRECT marches the leaves touching x0 < -0.5 whatever their error */
  uint64_t rng = 11;
  long direct = 0, interp = 0;
  for (int q = 0; q < 500; q++) {
    double x[SD_DIM];
    sd_query_result_t r;
    random_point(&rng, x);
    CHECK(sd_tree_query(t, x, SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, &r) == SD_OK, "query");
    CHECK(r.leaf.level >= pr.min_level, "SPLIT: level %d < %d", r.leaf.level, pr.min_level);
    sd_coord_t v[SD_CORNERS][SD_DIM];
    double d[SD_CORNERS][SD_DIM];
    int left = 0;
    sd_simplex_vertices(&r.leaf, v);
    for (int i = 0; i < SD_CORNERS; i++) {
      double q2[SD_DIM];
      for (int j = 0; j < SD_DIM; j++)
        q2[j] = (double)v[i][j];
      sd_tree_to_domain(t, q2, d[i]);
      left |= d[i][0] < -0.5;
    }
    CHECK(r.answer == (left ? SD_ANSWER_RES_STOP : SD_ANSWER_INTERPOLATED),
          "answer %d for a leaf %s x0 = -0.5", (int)r.answer, left ? "left of" : "right of");
    direct += r.answer == SD_ANSWER_RES_STOP;
    interp += r.answer == SD_ANSWER_INTERPOLATED;
  }
  CHECK(direct > 50 && interp > 50, "both answers: %ld direct, %ld interpolated", direct, interp);
  CHECK(pr.max_error_seen == 0.0, "the predicate got e(S) of a constant: %g", pr.max_error_seen);
  check_tree(t, "resolution stops");
  /* a leaf answered directly is not split for a hanging vertex (its queries interpolate
   * nothing): refine the rest two levels further, so that the direct leaves on the border get
   * midpoints on their edges, and ask the first points again */
  pr.min_level += 2;
  rng = 99;
  for (int q = 0; q < 500; q++) {
    double x[SD_DIM];
    sd_query_result_t r;
    random_point(&rng, x);
    CHECK(sd_tree_query(t, x, SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, &r) == SD_OK, "query");
  }
  {
    long cracked_direct = 0;
    rng = 11;
    for (int q = 0; q < 500; q++) {
      double x[SD_DIM];
      sd_query_result_t a, b;
      random_point(&rng, x);
      CHECK(sd_tree_query(t, x, SD_QUERY_INTERPOLATE, &a) == SD_OK, "plain");
      if (a.answer != SD_ANSWER_RES_STOP || !sd_tree_has_hanging_vertex(t, &a.leaf))
        continue;
      cracked_direct++;
      CHECK(sd_tree_query(t, x, SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, &b) == SD_OK, "refine");
      CHECK(b.answer == SD_ANSWER_RES_STOP && sd_simplex_key(&b.leaf) == sd_simplex_key(&a.leaf),
            "a direct leaf with a hanging vertex answers unsplit (answer %d, level %d -> %d)",
            (int)b.answer, a.leaf.level, b.leaf.level);
      CHECK(b.hanging == 0, "a direct answer reports no hanging vertex");
    }
    /* (in 2D the leaves at these levels are wide, so the border's neighbours are direct too) */
    CHECK(SD_DIM < 3 || cracked_direct > 0, "some direct leaf has a hanging vertex (%ld)",
          cracked_direct);
  }
  check_tree(t, "direct leaves unsplit");
  /* the cursor's cached answer agrees with the plain query */
  {
    sd_tree_cursor_t c;
    sd_tree_cursor_init(&c);
    rng = 11;
    for (int q = 0; q < 200; q++) {
      double x[SD_DIM];
      sd_query_result_t a, b;
      random_point(&rng, x);
      CHECK(sd_tree_query(t, x, SD_QUERY_INTERPOLATE, &a) == SD_OK, "plain");
      CHECK(sd_tree_query_cursor(t, x, SD_QUERY_INTERPOLATE, &c, &b) == SD_OK, "cursor");
      CHECK(a.answer == b.answer && sd_simplex_key(&a.leaf) == sd_simplex_key(&b.leaf),
            "cursor and plain query agree");
      CHECK(sd_tree_query_cursor(t, x, SD_QUERY_INTERPOLATE, &c, &b) == SD_OK &&
                a.answer == b.answer,
            "a cursor hit agrees");
    }
  }
  /* reopened, with a predicate that no longer marches: the same points interpolate */
  pr.direct = 0;
  CHECK(sd_tree_reopen_resolution_stops(t) > 0, "stops reopened");
  CHECK(sd_tree_reopen_resolution_stops(t) == 0, "nothing left to reopen");
  rng = 11;
  for (int q = 0; q < 500; q++) {
    double x[SD_DIM];
    sd_query_result_t r;
    random_point(&rng, x);
    CHECK(sd_tree_query(t, x, SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, &r) == SD_OK, "query");
    CHECK(r.answer == SD_ANSWER_INTERPOLATED && fabs(r.values[0] - 0.25) < 1e-6,
          "reopened: answer %d value %g", (int)r.answer, r.values[0]);
  }
  check_tree(t, "reopened");
  sd_tree_destroy(t);
  sampler_free(&smp);
}

/* A caller's distance: 10 x the difference of channel 0 (channel 1 ignored). */
static double
dist10(void *user, const float *a, const float *b, int channels)
{
  int *calls = user;
  (void)channels;
  ++*calls;
  return 10.0 * fabs((double)a[0] - (double)b[0]);
}

/* distance_fn replaces the weighted distance: threshold 0.1 on 10|a0 - b0| builds node for
 * node the tree of threshold 0.01 with weights (1, 0) */
static void
test_distance_fn(void)
{
  sd_tree_t *t[2];
  sampler_t smp[2];
  int calls = 0;
  for (int k = 0; k < 2; k++) {
    sd_tree_params_t p;
    char err[256];
    sampler_init(&smp[k], F_SMOOTH, 1 << 16);
    base_params(&p, &smp[k]);
    p.max_depth = 3 * SD_DIM;
    if (k == 0) {
      p.distance_fn = dist10;
      p.distance_user = &calls;
      p.threshold = 0.1;
    } else {
      p.weights[1] = 0.0f;
      p.threshold = 0.01;
    }
    CHECK(sd_tree_new(&p, &t[k], err, sizeof err) == SD_OK, "%s", err);
    smp[k].tree = t[k];
    uint64_t rng = 5;
    for (int q = 0; q < 400; q++) {
      double x[SD_DIM];
      random_point(&rng, x);
      CHECK(sd_tree_query(t[k], x, SD_QUERY_REFINE, NULL) == SD_OK, "query");
    }
    check_tree(t[k], "distance");
  }
  sd_tree_stats_t a, b;
  sd_tree_stats(t[0], &a);
  sd_tree_stats(t[1], &b);
  CHECK(calls > 0, "the caller's distance was used");
  CHECK(a.nodes == b.nodes && a.vertices == b.vertices && a.final_leaves == b.final_leaves,
        "the same tree: %llu/%llu nodes", (unsigned long long)a.nodes,
        (unsigned long long)b.nodes);
  size_t cur = 0;
  const sd_node_t *n;
  while ((n = sd_tree_next_node(t[0], &cur)) != NULL)
    CHECK(sd_nodes_find(sd_tree_nodes(t[1]), n->key) != NULL, "node %llx in both",
          (unsigned long long)n->key);
  for (int k = 0; k < 2; k++) {
    sd_tree_destroy(t[k]);
    sampler_free(&smp[k]);
  }
}

/* parent_factor: no final leaf below a parent whose error exceeded factor x threshold; it
 * refines a step more than without it */
static void
test_parent_factor(void)
{
  uint64_t nodes[2];
  for (int k = 0; k < 2; k++) {
    sampler_t smp;
    sd_tree_params_t p;
    sd_tree_t *t;
    char err[256];
    sampler_init(&smp, F_STEP, 1 << 18);
    base_params(&p, &smp);
    p.threshold = 0.1;
    p.max_depth = 4 * SD_DIM + 2;
    p.parent_factor = k ? 2.0 : 0.0;
    CHECK(sd_tree_new(&p, &t, err, sizeof err) == SD_OK, "%s", err);
    smp.tree = t;
    uint64_t rng = 21;
    for (int q = 0; q < 1500; q++) {
      double x[SD_DIM];
      random_point(&rng, x);
      CHECK(sd_tree_query(t, x, SD_QUERY_REFINE, NULL) == SD_OK, "query");
    }
    check_tree(t, "parent factor");
    size_t cur = 0;
    const sd_node_t *n;
    long checked = 0;
    while (k && (n = sd_tree_next_node(t, &cur)) != NULL) {
      sd_simplex_t s, par;
      if (!(n->flags & SD_NODE_FINAL) || (n->flags & SD_NODE_DEPTH_STOP))
        continue;
      CHECK(sd_simplex_from_key(n->key, &s) == 1, "key");
      if (s.level == 0 || s.level >= p.max_depth)
        continue; /* at the depth constraint a leaf within the threshold is final anyway */
      sd_simplex_parent(&s, &par);
      const sd_node_t *pn = sd_nodes_find(sd_tree_nodes(t), sd_simplex_key(&par));
      CHECK(pn && !(pn->error > 2.0 * 0.1), "final leaf under a rough parent (%g)",
            pn ? (double)pn->error : -1.0);
      checked++;
    }
    CHECK(!k || checked > 0, "final leaves checked");
    sd_tree_stats_t st;
    sd_tree_stats(t, &st);
    nodes[k] = st.nodes;
    sd_tree_destroy(t);
    sampler_free(&smp);
  }
  CHECK(nodes[1] > nodes[0], "the parent check refines more: %llu against %llu",
        (unsigned long long)nodes[1], (unsigned long long)nodes[0]);
}

/* SD_ERROR_SURPLUS: a linear function has no surplus, so the roots' children are final at once
 * and interpolate it exactly; on a smooth one every final leaf's error is its surplus. With a
 * spread factor K every final leaf's error is the larger of its surplus and its vertex spread / K
 * (so a linear function refines until the spread is within K thresholds) */
static void
test_surplus(double spread_factor)
{
  for (int fn = F_LINEAR; fn <= F_SMOOTH; fn++) {
    sampler_t smp;
    sd_tree_params_t p;
    sd_tree_t *t;
    char err[256];
    sampler_init(&smp, fn, 1 << 16);
    base_params(&p, &smp);
    p.threshold = 0.002;
    p.max_depth = 4 * SD_DIM;
    p.error_measure = SD_ERROR_SURPLUS;
    p.spread_factor = -1.0;
    CHECK(sd_tree_new(&p, &t, err, sizeof err) == SD_ERR_INVALID_ARGUMENT, "spread factor -1");
    p.spread_factor = NAN;
    CHECK(sd_tree_new(&p, &t, err, sizeof err) == SD_ERR_INVALID_ARGUMENT, "spread factor NaN");
    p.spread_factor = spread_factor;
    CHECK(sd_tree_new(&p, &t, err, sizeof err) == SD_OK, "%s", err);
    smp.tree = t;
    uint64_t rng = 33;
    int deepest = 0;
    for (int q = 0; q < 300; q++) {
      double x[SD_DIM];
      float f[2];
      sd_query_result_t r;
      random_point(&rng, x);
      CHECK(sd_tree_query(t, x, SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, &r) == SD_OK, "query");
      eval(fn, x, f);
      if (fn == F_LINEAR)
        CHECK((spread_factor > 0.0 || r.leaf.level <= 1) && fabs(r.values[0] - f[0]) < 1e-5,
              "linear: level %d, error %g", r.leaf.level, fabs(r.values[0] - f[0]));
      deepest = r.leaf.level > deepest ? r.leaf.level : deepest;
    }
    if (fn == F_LINEAR && spread_factor > 0.0)
      CHECK(deepest > 1, "linear, spread factor %g: the spread bound refines (level %d)",
            spread_factor, deepest);
    check_tree(t, "surplus");
    size_t cur = 0;
    const sd_node_t *n;
    while ((n = sd_tree_next_node(t, &cur)) != NULL) {
      sd_simplex_t s, par;
      if (!(n->flags & SD_NODE_FINAL) || (n->flags & SD_NODE_DEPTH_STOP))
        continue;
      CHECK(sd_simplex_from_key(n->key, &s) == 1 && s.level > 0, "a final child");
      sd_simplex_parent(&s, &par);
      sd_coord_t v[SD_CORNERS][SD_DIM], w[SD_CORNERS][SD_DIM];
      sd_simplex_vertices(&par, v);
      sd_simplex_vertices(&s, w);
      const int k = sd_simplex_tag(&par);
      const float *a = sd_tree_vertex(t, v[0]), *b = sd_tree_vertex(t, v[k]);
      const float *m = sd_tree_vertex(t, w[k]);
      CHECK(a && b && m, "the edge's ends and midpoint are vertices");
      double e = 0.0;
      for (int c = 0; c < 2; c++) {
        double d = fabs((double)m[c] - 0.5 * ((double)a[c] + (double)b[c]));
        e = d > e ? d : e;
      }
      if (spread_factor > 0.0)
        for (int i = 0; i < SD_CORNERS; i++)
          for (int j = i + 1; j < SD_CORNERS; j++) {
            const float *vi = sd_tree_vertex(t, w[i]), *vj = sd_tree_vertex(t, w[j]);
            CHECK(vi && vj, "a final leaf's vertices are stored");
            for (int c = 0; c < 2; c++) {
              double d = fabs((double)vi[c] - (double)vj[c]) / spread_factor;
              e = d > e ? d : e;
            }
          }
      CHECK(fabs(e - (double)n->error) < 1e-6, "stored error %g, expected %g", (double)n->error,
            e);
      CHECK((double)n->error <= p.threshold * (1.0 + 1e-6), "final at error %g",
            (double)n->error);
    }
    sd_tree_destroy(t);
    sampler_free(&smp);
  }
}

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
  RUN(test_answers_oracle());
  RUN(test_callback_failure());
  RUN(test_threads());
  RUN(test_resolution());
  RUN(test_distance_fn());
  RUN(test_parent_factor());
  RUN(test_surplus(0.0));
  RUN(test_surplus(3.0));
  printf("test_tree (d=%d): %ld checks: ok\n", SD_DIM, sd_test_checks);
  return 0;
}
