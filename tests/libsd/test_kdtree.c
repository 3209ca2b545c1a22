/* test_kdtree.c: the adaptive kd-tree baseline (sd_kdtree.h): multilinear functions
 * reproduced exactly, cells tiling the cube, corners sampled once, the crack (the interpolant
 * jumps across a face with a finer neighbour, while the sd-tree's compatible mode is continuous
 * on the same function), crack statistics against a brute-force oracle, the depth rules, bad
 * parameters, callback failure, cursors, threads and a failing-allocator sweep.
 */
#include <math.h>
#include <pthread.h>
#include <string.h>

#include "sd/sd.h"
#include "test_util.h"
#include "test_alloc.h"

/* ---- the sampled functions ---------------------------------------------------------------- */

enum { K_MULTILINEAR, K_BUMP, K_CONST };

#define NCH 3 /* channels of the multilinear function */

/* A depth constraint deep enough not to matter here (40, or the deepest cell in 2D). */
#define DEEP (SD_KDTREE_MAX_DEPTH < 40 ? SD_KDTREE_MAX_DEPTH : 40)

typedef struct {
  int kind;
  int channels;
  /* multilinear: per channel a constant, SD_DIM linear, SD_DIM^2 (i < j used) bilinear and one
   * product coefficient, all multiples of 1/4 in [-1, 1] */
  double a[NCH], b[NCH][SD_DIM], c[NCH][SD_DIM][SD_DIM], d[NCH];
  long calls;      /* atomic */
  long fail_after; /* fail calls after this many (-1 = never) */
  int nan_at;      /* return NaN on this call (0 = never) */
  int fail_every;  /* fail every call whose number is a multiple of this (0 = never) */
  int inexact;     /* atomic: a multilinear value was not a float (the test's premise broke) */
  int slow;        /* busy-work per sample, so concurrent splits overlap (the threads test) */
  int inflight, max_inflight; /* atomic: callbacks running now, and the most at once */
} fn_t;

static void
fn_init(fn_t *f, int kind, uint64_t seed)
{
  memset(f, 0, sizeof *f);
  f->kind = kind;
  f->channels = kind == K_MULTILINEAR ? NCH : 2;
  f->fail_after = -1;
  uint64_t rng = seed;
  for (int ch = 0; ch < NCH; ch++) {
    f->a[ch] = (double)((int)(test_rand(&rng) % 9) - 4) / 4.0;
    f->d[ch] = (double)((int)(test_rand(&rng) % 8) + 1) / 4.0; /* nonzero: truly multilinear */
    for (int i = 0; i < SD_DIM; i++) {
      f->b[ch][i] = (double)((int)(test_rand(&rng) % 9) - 4) / 4.0;
      for (int j = i + 1; j < SD_DIM; j++)
        f->c[ch][i][j] = (double)((int)(test_rand(&rng) % 9) - 4) / 4.0;
    }
  }
}

/* The exact value of channel ch at domain point x. */
static double
fn_eval(const fn_t *f, int ch, const double x[SD_DIM])
{
  switch (f->kind) {
  case K_MULTILINEAR: {
    double v = f->a[ch], prod = f->d[ch];
    for (int i = 0; i < SD_DIM; i++) {
      v += f->b[ch][i] * x[i];
      for (int j = i + 1; j < SD_DIM; j++)
        v += f->c[ch][i][j] * x[i] * x[j];
      prod *= x[i];
    }
    return v + prod;
  }
  case K_BUMP: {
    /* smooth, not multilinear anywhere; channel 1 is a smaller bump elsewhere */
    double r2 = 0.0;
    for (int j = 0; j < SD_DIM; j++) {
      double cj = ch == 0 ? 0.3 - 0.1 * j : -0.4 + 0.15 * j;
      r2 += (x[j] - cj) * (x[j] - cj);
    }
    return (ch == 0 ? 1.0 : 0.5) * exp(-r2 / 0.25);
  }
  default:
    return ch == 0 ? 0.25 : -0.5;
  }
}

/* Lipschitz constant of the bump: max |grad| of a exp(-r^2/s^2) is a sqrt(2/e)/s (s = 0.5). */
#define BUMP_LIPSCHITZ (2.0 * sqrt(2.0 / exp(1.0)))

static int
fn_sample(void *user, const double x[SD_DIM], float *out)
{
  fn_t *f = user;
  const long call = __atomic_add_fetch(&f->calls, 1, __ATOMIC_RELAXED);
  const int now = __atomic_add_fetch(&f->inflight, 1, __ATOMIC_RELAXED);
  int seen = __atomic_load_n(&f->max_inflight, __ATOMIC_RELAXED);
  while (now > seen &&
         !__atomic_compare_exchange_n(&f->max_inflight, &seen, now, 0, __ATOMIC_RELAXED,
                                      __ATOMIC_RELAXED))
    ;
  volatile double busy = 0.0;
  for (int i = 0; i < f->slow; i++)
    busy += sqrt((double)i);
  __atomic_sub_fetch(&f->inflight, 1, __ATOMIC_RELAXED);
  for (int ch = 0; ch < f->channels; ch++) {
    double v = fn_eval(f, ch, x);
    out[ch] = (float)v;
    if (f->kind == K_MULTILINEAR && (double)out[ch] != v)
      __atomic_store_n(&f->inexact, 1, __ATOMIC_RELAXED);
  }
  if (f->nan_at && call == f->nan_at)
    out[0] = NAN;
  return (f->fail_after >= 0 && call > f->fail_after) || (f->fail_every && call % f->fail_every == 0);
}

static void
params_for(sd_tree_params_t *p, fn_t *f, double threshold, int min_depth, int max_depth)
{
  sd_tree_params_init(p);
  p->channels = f->channels;
  p->sample = fn_sample;
  p->sample_user = f;
  p->threshold = threshold;
  p->min_depth = min_depth;
  p->max_depth = max_depth;
}

static sd_kdtree_t *
make_kd(const sd_tree_params_t *p)
{
  sd_kdtree_t *t = NULL;
  char err[256] = "";
  sd_status_t st = sd_kdtree_new(p, &t, err, sizeof err);
  CHECK(st == SD_OK && t, "sd_kdtree_new: %s", err);
  return t;
}

static void
check_kd(const sd_kdtree_t *t, const char *what)
{
  char err[256] = "";
  sd_status_t st = sd_kdtree_check(t, err, sizeof err);
  CHECK(st == SD_OK, "%s: %s", what, err);
}

static void
random_point(uint64_t *rng, double x[SD_DIM])
{
  for (int j = 0; j < SD_DIM; j++)
    x[j] = 2.0 * test_uniform(rng) - 1.0;
}

/* A growable list of leaves. */
typedef struct {
  sd_kdtree_leaf_t *v;
  size_t n;
} leaves_t;

static leaves_t
all_leaves(const sd_kdtree_t *t)
{
  sd_kdtree_stats_t st;
  sd_kdtree_stats(t, &st);
  leaves_t l = {malloc((st.leaves + 1) * sizeof(sd_kdtree_leaf_t)), 0};
  CHECK(l.v != NULL, "out of memory");
  size_t cur = 0;
  while (sd_kdtree_next_leaf(t, &cur, &l.v[l.n]))
    l.n++;
  CHECK(l.n == st.leaves, "the walk gives %zu leaves, stats %llu", l.n,
        (unsigned long long)st.leaves);
  return l;
}

/* The leaf's box contains lattice point p (closed). */
static int
box_contains(const sd_kdcell_t *c, const double p[SD_DIM])
{
  for (int j = 0; j < SD_DIM; j++)
    if (p[j] < (double)c->lo[j] || p[j] > (double)(c->lo[j] + c->size[j]))
      return 0;
  return 1;
}

static int
same_cell(const sd_kdcell_t *a, const sd_kdcell_t *b)
{
  if (a->depth != b->depth)
    return 0;
  for (int j = 0; j < SD_DIM; j++)
    if (a->lo[j] != b->lo[j] || a->size[j] != b->size[j])
      return 0;
  return 1;
}

/* ---- cells and keys ------------------------------------------------------------------------ */

static void
test_cells(void)
{
  uint64_t rng = 3;
  for (int depth = 0; depth <= SD_KDTREE_MAX_DEPTH; depth++) {
    sd_coord_t size[SD_DIM];
    sd_kdcell_sizes(depth, size);
    /* longest-side bisection: the volume halves once per depth */
    uint64_t vol = 1;
    for (int j = 0; j < SD_DIM; j++)
      vol *= (uint64_t)size[j];
    CHECK(vol == (uint64_t)1 << (SD_DIM * SD_COORD_BITS - depth), "volume at depth %d", depth);
    if (depth < SD_KDTREE_MAX_DEPTH) {
      const int a = sd_kdcell_split_axis(depth);
      sd_coord_t next[SD_DIM];
      sd_kdcell_sizes(depth + 1, next);
      for (int j = 0; j < SD_DIM; j++) {
        CHECK(size[j] <= size[a] && (size[j] < size[a] || j >= a), "axis %d not the longest", a);
        CHECK(next[j] == (j == a ? size[j] / 2 : size[j]), "depth %d halves axis %d", depth, a);
      }
    }
    for (int k = 0; k < 20; k++) {
      sd_kdcell_t c, back;
      c.depth = depth;
      memcpy(c.size, size, sizeof size);
      for (int j = 0; j < SD_DIM; j++)
        c.lo[j] = (sd_coord_t)(test_rand(&rng) % (uint64_t)(SD_N / size[j])) * size[j];
      CHECK(sd_kdcell_is_valid(&c), "cell at depth %d invalid", depth);
      sd_key_t key = sd_kdcell_key(&c);
      CHECK(key != SD_KEY_NONE && key >> depth == 1, "key marker at depth %d", depth);
      CHECK(sd_kdcell_from_key(key, &back) && same_cell(&c, &back), "key round trip, depth %d",
            depth);
      sd_kdcell_t bad = c;
      bad.lo[k % SD_DIM] += size[k % SD_DIM] > 1 ? 1 : SD_N;
      CHECK(!sd_kdcell_is_valid(&bad), "misaligned cell accepted");
      bad = c;
      bad.size[0] *= 2;
      CHECK(!sd_kdcell_is_valid(&bad), "cell with wrong sizes accepted");
    }
  }
  sd_kdcell_t c;
  CHECK(!sd_kdcell_from_key(0, &c) && !sd_kdcell_from_key(SD_KEY_NONE, &c), "bad keys accepted");
  printf("cells: sizes, split axes, keys at depths 0..%d\n", SD_KDTREE_MAX_DEPTH);
}

/* ---- multilinear functions are reproduced exactly ----------------------------------------- */

static void
test_multilinear(void)
{
  fn_t f;
  fn_init(&f, K_MULTILINEAR, 5);
  sd_tree_params_t p;
  /* depth <= 3 SD_DIM keeps lattice points on multiples of 1/4 (1/8 on one axis), where the
   * function's values are floats exactly: then the interpolant must equal it exactly */
  params_for(&p, &f, 0.5 * SD_DIM, SD_DIM, 3 * SD_DIM);
  sd_kdtree_t *t = make_kd(&p);
  uint64_t rng = 17;
  double worst = 0.0;
  long interpolated = 0;
  for (int q = 0; q < 3000; q++) {
    double x[SD_DIM];
    sd_kdtree_result_t r;
    random_point(&rng, x);
    const unsigned flags = q < 1500 ? SD_QUERY_REFINE | SD_QUERY_INTERPOLATE : SD_QUERY_INTERPOLATE;
    CHECK(sd_kdtree_query(t, x, flags, &r) == SD_OK, "query");
    CHECK(r.answer != SD_ANSWER_NONE, "no values");
    interpolated += r.answer == SD_ANSWER_INTERPOLATED;
    for (int ch = 0; ch < NCH; ch++) {
      double e = fabs(r.values[ch] - fn_eval(&f, ch, x)) / (1.0 + fabs(fn_eval(&f, ch, x)));
      worst = fmax(worst, e);
    }
  }
  CHECK(!f.inexact, "a sample was not a float exactly: the test's premise does not hold");
  CHECK(worst <= 1e-12, "multilinear function reproduced to %g only", worst);
  CHECK(interpolated > 1000, "only %ld interpolated answers", interpolated);
  check_kd(t, "multilinear");
  sd_kdtree_stats_t st;
  sd_kdtree_stats(t, &st);
  printf("multilinear: %d channels reproduced to %.1e at 3000 points (%llu leaves, depth <= %d)\n",
         NCH, worst, (unsigned long long)st.leaves, st.max_depth);
  sd_kdtree_destroy(t);
}

/* ---- tiling, corners, sampling once ------------------------------------------------------- */

static sd_kdtree_t *
adaptive_bump(fn_t *f, int queries, uint64_t seed)
{
  sd_tree_params_t p;
  params_for(&p, f, 0.1, SD_DIM, 2 * SD_DIM + 3);
  sd_kdtree_t *t = make_kd(&p);
  uint64_t rng = seed;
  for (int q = 0; q < queries; q++) {
    double x[SD_DIM];
    random_point(&rng, x);
    CHECK(sd_kdtree_query(t, x, SD_QUERY_REFINE, NULL) == SD_OK, "refine");
  }
  return t;
}

static int
key_cmp(const void *a, const void *b)
{
  const sd_key_t x = *(const sd_key_t *)a, y = *(const sd_key_t *)b;
  return x < y ? -1 : x > y;
}

static void
test_tiling(void)
{
  fn_t f;
  fn_init(&f, K_BUMP, 0);
  sd_kdtree_t *t = adaptive_bump(&f, 800, 23);
  check_kd(t, "bump");
  leaves_t l = all_leaves(t);
  sd_kdtree_stats_t st;
  sd_kdtree_stats(t, &st);
  /* exact volumes sum to the cube; keys are unique */
  uint64_t vol = 0;
  sd_key_t *keys = malloc(l.n * sizeof *keys);
  CHECK(keys != NULL, "out of memory");
  int min_d = 99, max_d = 0;
  for (size_t i = 0; i < l.n; i++) {
    const sd_kdcell_t *c = &l.v[i].cell;
    CHECK(sd_kdcell_is_valid(c), "leaf %zu is not a cell", i);
    uint64_t v = 1;
    for (int j = 0; j < SD_DIM; j++)
      v *= (uint64_t)c->size[j];
    vol += v;
    keys[i] = l.v[i].key;
    CHECK(keys[i] == sd_kdcell_key(c), "leaf key");
    min_d = c->depth < min_d ? c->depth : min_d;
    max_d = c->depth > max_d ? c->depth : max_d;
    /* every corner is stored with the callback's exact value */
    for (int k = 0; k < SD_KDTREE_CORNERS; k++) {
      sd_coord_t x[SD_DIM];
      double pl[SD_DIM], xd[SD_DIM];
      for (int j = 0; j < SD_DIM; j++) {
        x[j] = c->lo[j] + ((k >> j & 1) ? c->size[j] : 0);
        pl[j] = (double)x[j];
      }
      const float *v = sd_kdtree_vertex(t, x);
      CHECK(v != NULL, "leaf %zu corner %d not stored", i, k);
      sd_kdtree_to_domain(t, pl, xd);
      for (int ch = 0; ch < f.channels; ch++)
        CHECK(v[ch] == (float)fn_eval(&f, ch, xd), "corner value differs from the sample");
    }
  }
  CHECK(vol == (uint64_t)1 << (SD_DIM * SD_COORD_BITS), "leaf volumes sum to %llu",
        (unsigned long long)vol);
  CHECK(max_d > min_d, "the tree is not adaptive (depths %d..%d)", min_d, max_d);
  qsort(keys, l.n, sizeof *keys, key_cmp);
  for (size_t i = 1; i < l.n; i++)
    CHECK(keys[i] != keys[i - 1], "two leaves share a key");
  /* each lattice point sampled exactly once: every stored vertex was sampled (its value is the
   * callback's) and there are as many calls as vertices */
  CHECK((uint64_t)f.calls == st.vertices && st.samples == st.vertices && !st.discarded_samples,
        "%ld calls, %llu samples for %llu vertices", f.calls, (unsigned long long)st.samples,
        (unsigned long long)st.vertices);
  /* no overlap: random points off the lattice lie in exactly one leaf, the one the query finds */
  uint64_t rng = 29;
  for (int q = 0; q < 300; q++) {
    double pl[SD_DIM], x[SD_DIM];
    for (int j = 0; j < SD_DIM; j++)
      pl[j] = floor(test_uniform(&rng) * SD_N) + 0.25 + 0.5 * test_uniform(&rng);
    sd_kdtree_to_domain(t, pl, x);
    size_t hits = 0, which = 0;
    for (size_t i = 0; i < l.n; i++)
      if (box_contains(&l.v[i].cell, pl)) {
        hits++;
        which = i;
      }
    CHECK(hits == 1, "point in %zu leaves", hits);
    sd_kdtree_result_t r;
    CHECK(sd_kdtree_query(t, x, SD_QUERY_INTERPOLATE, &r) == SD_OK, "query");
    CHECK(same_cell(&r.cell, &l.v[which].cell) && r.key == l.v[which].key, "query found another leaf");
  }
  /* the check can fail: with a lower threshold (a white-box edit through the params the tree
   * reports) its final leaves break the termination rule */
  sd_tree_params_t *tp = (sd_tree_params_t *)sd_kdtree_params(t);
  const double thr = tp->threshold;
  tp->threshold = 0.0;
  char err[256] = "";
  CHECK(sd_kdtree_check(t, err, sizeof err) == SD_ERR_FORMAT && strstr(err, "termination"),
        "check accepts final leaves above the threshold (%s)", err);
  tp->threshold = thr;
  check_kd(t, "threshold restored");
  printf("tiling: %zu leaves (depth %d..%d) tile the cube exactly; %llu vertices, each sampled "
         "once; %zu bytes, %zu per node record\n",
         l.n, min_d, max_d, (unsigned long long)st.vertices, st.bytes, st.node_bytes);
  free(keys);
  free(l.v);
  sd_kdtree_destroy(t);
}

/* ---- cracks --------------------------------------------------------------------------------- */

/* Brute force: leaf c has a finer leaf across face (j, side): a leaf touching the face from
 * outside, overlapping it in a (d-1)-dimensional piece that is smaller than the face. */
static int
oracle_finer(const leaves_t *l, const sd_kdcell_t *c, int j, int side)
{
  const sd_coord_t plane = c->lo[j] + (side ? c->size[j] : 0);
  for (size_t i = 0; i < l->n; i++) {
    const sd_kdcell_t *o = &l->v[i].cell;
    if ((side && o->lo[j] != plane) || (!side && o->lo[j] + o->size[j] != plane))
      continue;
    int overlap = 1, smaller = 0;
    for (int k = 0; k < SD_DIM; k++) {
      if (k == j)
        continue;
      const sd_coord_t lo = o->lo[k] > c->lo[k] ? o->lo[k] : c->lo[k];
      const sd_coord_t hi = o->lo[k] + o->size[k] < c->lo[k] + c->size[k] ? o->lo[k] + o->size[k]
                                                                         : c->lo[k] + c->size[k];
      overlap &= lo < hi;
      smaller |= o->lo[k] > c->lo[k] || o->lo[k] + o->size[k] < c->lo[k] + c->size[k];
    }
    if (overlap && smaller)
      return 1;
  }
  return 0;
}

static double
max_channel_diff(const double *a, const double *b, int channels)
{
  double m = 0.0;
  for (int ch = 0; ch < channels; ch++)
    m = fmax(m, fabs(a[ch] - b[ch]));
  return m;
}

/* The step either side of a face, in domain units: far below a lattice unit (2/SD_N), far above
 * rounding. Continuity then means a difference of order EPS * Lipschitz. */
#define EPS 1e-7

/* The kd-tree's crack: interpolants on both sides of faces, crack flags against the oracle.
 * Returns the largest jump across faces with a finer neighbour. */
static double
kd_cracks(void)
{
  fn_t f;
  fn_init(&f, K_BUMP, 0);
  sd_kdtree_t *t = adaptive_bump(&f, 800, 23);
  leaves_t l = all_leaves(t);
  uint64_t rng = 31;
  double crack_jump = 0.0, equal_jump = 0.0;
  long crack_faces = 0, equal_faces = 0, cracked_leaves = 0, cracked_any = 0;
  for (size_t i = 0; i < l.n; i++) {
    const sd_kdcell_t *c = &l.v[i].cell;
    int cracked = 0;
    for (int j = 0; j < SD_DIM; j++)
      for (int side = 0; side < 2; side++) {
        const sd_coord_t plane = c->lo[j] + (side ? c->size[j] : 0);
        if (plane == 0 || plane == SD_N)
          continue;
        const int finer = oracle_finer(&l, c, j, side);
        cracked |= finer;
        for (int k = 0; k < 2; k++) {
          /* a random point q of the face, and q -/+ EPS along the normal */
          double pl[SD_DIM], q[SD_DIM], in[SD_DIM], out[SD_DIM];
          for (int m = 0; m < SD_DIM; m++)
            pl[m] = (double)c->lo[m] + (0.05 + 0.9 * test_uniform(&rng)) * (double)c->size[m];
          pl[j] = (double)plane;
          sd_kdtree_to_domain(t, pl, q);
          memcpy(in, q, sizeof q);
          memcpy(out, q, sizeof q);
          in[j] += side ? -EPS : EPS;
          out[j] += side ? EPS : -EPS;
          sd_kdtree_result_t ri, ro;
          CHECK(sd_kdtree_query(t, in, SD_QUERY_INTERPOLATE, &ri) == SD_OK, "query");
          CHECK(sd_kdtree_query(t, out, SD_QUERY_INTERPOLATE, &ro) == SD_OK, "query");
          CHECK(same_cell(&ri.cell, c), "the inside point is not in its leaf");
          CHECK(!same_cell(&ro.cell, c), "the outside point is in the leaf");
          const double jump = max_channel_diff(ri.values, ro.values, f.channels);
          if (finer) {
            crack_jump = fmax(crack_jump, jump);
            crack_faces++;
          } else if (ro.cell.depth == c->depth) {
            equal_jump = fmax(equal_jump, jump);
            equal_faces++;
          }
        }
      }
    if (l.v[i].flags & SD_NODE_FINAL)
      cracked_leaves += cracked; /* sd_kdtree_cracks counts final leaves */
    cracked_any += cracked;
    /* the query's flag and sd_kdtree_is_cracked agree with the oracle */
    double centre[SD_DIM], pl[SD_DIM];
    for (int m = 0; m < SD_DIM; m++)
      pl[m] = (double)c->lo[m] + 0.5 * (double)c->size[m];
    sd_kdtree_to_domain(t, pl, centre);
    sd_kdtree_result_t r;
    CHECK(sd_kdtree_query(t, centre, SD_QUERY_INTERPOLATE, &r) == SD_OK, "query");
    CHECK(r.cracked == cracked, "leaf %zu: the query says cracked %d, the oracle %d", i,
          r.cracked, cracked);
    CHECK(sd_kdtree_is_cracked(t, c) == cracked, "sd_kdtree_is_cracked disagrees");
  }
  sd_crack_stats_t cs;
  sd_kdtree_cracks(t, &cs);
  CHECK(cs.cracked_leaves == (uint64_t)cracked_leaves, "%llu cracked leaves, the oracle %ld",
        (unsigned long long)cs.cracked_leaves, cracked_leaves);
  CHECK(cracked_leaves > 0 && crack_faces > 0, "the adaptive kd-tree has no crack");
  CHECK(cs.cracked_answers > 0 && cs.cracked_answers <= cs.answered, "crack answers");
  CHECK(equal_faces > 0, "no faces between equal cells");
  /* the crack: a jump far larger than a continuous interpolant can make over 2 EPS */
  const double smooth = 2.0 * EPS * BUMP_LIPSCHITZ;
  CHECK(crack_jump > 1e4 * smooth && crack_jump > 1e-3, "largest jump across a crack only %g",
        crack_jump);
  /* and the control: equal neighbours share the face's corners, so no jump there */
  CHECK(equal_jump <= 4.0 * smooth, "jump %g across faces between equal cells", equal_jump);
  sd_kdtree_stats_t st;
  sd_kdtree_stats(t, &st);
  printf("kd-tree cracks: %ld of %zu leaves cracked (%ld of %llu final ones, = sd_kdtree_cracks); "
         "jump across %ld crack-face points up to %.3g, %.0fx 2*eps*L (eps %g); across %ld "
         "equal-face points %.1e; %llu of %llu answers cracked\n",
         cracked_any, l.n, cracked_leaves, (unsigned long long)cs.final_leaves, crack_faces, crack_jump, crack_jump / smooth, EPS, equal_faces,
         equal_jump, (unsigned long long)cs.cracked_answers, (unsigned long long)cs.answered);
  free(l.v);
  sd_kdtree_destroy(t);
  return crack_jump;
}

/* The sd-tree in compatible mode on the same function and queries: continuous across the facets
 * between leaves of different levels. */
static void
sd_continuity(double kd_jump)
{
  fn_t f;
  fn_init(&f, K_BUMP, 0);
  sd_tree_params_t p;
  params_for(&p, &f, 0.1, SD_DIM, 2 * SD_DIM + 3);
  p.mode = SD_REFINE_COMPATIBLE;
  sd_tree_t *t = NULL;
  char err[256] = "";
  CHECK(sd_tree_new(&p, &t, err, sizeof err) == SD_OK, "sd_tree_new: %s", err);
  uint64_t rng = 23;
  for (int q = 0; q < 800; q++) {
    double x[SD_DIM];
    random_point(&rng, x);
    CHECK(sd_tree_query(t, x, SD_QUERY_REFINE, NULL) == SD_OK, "refine");
  }
  CHECK(sd_tree_check(t, err, sizeof err) == SD_OK, "sd-tree: %s", err);
  long facets = 0, leaves = 0;
  double worst = 0.0;
  size_t cur = 0;
  const sd_node_t *n;
  while ((n = sd_tree_next_node(t, &cur)) != NULL) {
    sd_simplex_t s;
    if ((n->flags & SD_NODE_REFINED) || !sd_simplex_from_key(n->key, &s))
      continue;
    leaves++;
    sd_coord_t v[SD_CORNERS][SD_DIM];
    sd_simplex_vertices(&s, v);
    for (int i = 0; i <= SD_DIM; i++) {
      for (int k = 0; k < 2; k++) {
        /* a random point q of the facet opposite vertex i; step towards vertex i and away */
        double w[SD_CORNERS], sum = 0.0, pl[SD_DIM] = {0}, dir[SD_DIM], len = 0.0;
        for (int m = 0; m <= SD_DIM; m++) {
          w[m] = m == i ? 0.0 : 0.1 + test_uniform(&rng);
          sum += w[m];
        }
        for (int m = 0; m <= SD_DIM; m++)
          for (int j = 0; j < SD_DIM; j++)
            pl[j] += w[m] / sum * (double)v[m][j];
        double q[SD_DIM], vi[SD_DIM], pv[SD_DIM], in[SD_DIM], out[SD_DIM];
        for (int j = 0; j < SD_DIM; j++)
          pv[j] = (double)v[i][j];
        sd_tree_to_domain(t, pl, q);
        sd_tree_to_domain(t, pv, vi);
        for (int j = 0; j < SD_DIM; j++) {
          dir[j] = vi[j] - q[j];
          len += dir[j] * dir[j];
        }
        len = sqrt(len);
        int inside = 1;
        for (int j = 0; j < SD_DIM; j++) {
          in[j] = q[j] + EPS * dir[j] / len;
          out[j] = q[j] - EPS * dir[j] / len;
          inside &= out[j] > p.domain_lo[j] && out[j] < p.domain_hi[j];
        }
        if (!inside)
          continue; /* a facet on the cube's boundary */
        sd_query_result_t ri, ro;
        CHECK(sd_tree_query(t, in, SD_QUERY_INTERPOLATE, &ri) == SD_OK, "query");
        CHECK(sd_tree_query(t, out, SD_QUERY_INTERPOLATE, &ro) == SD_OK, "query");
        CHECK(sd_simplex_equal(&ri.leaf, &s), "the inside point is not in its leaf");
        if (ro.leaf.level == s.level)
          continue; /* only facets between leaves of different size */
        worst = fmax(worst, max_channel_diff(ri.values, ro.values, f.channels));
        facets++;
      }
    }
  }
  /* a linear interpolant on Kuhn simplices (bounded shape) has a gradient of a few L */
  const double smooth = 2.0 * EPS * BUMP_LIPSCHITZ;
  CHECK(facets >= 50, "only %ld facet points between leaves of different levels", facets);
  CHECK(worst <= 10.0 * smooth, "the compatible sd-tree jumps by %g across a facet", worst);
  CHECK(kd_jump > 1000.0 * worst, "the kd-tree's crack (%g) is not much larger than %g", kd_jump,
        worst);
  printf("sd-tree compatible: %ld leaves; across %ld facet points between leaves of different "
         "levels the largest difference is %.2e (%.1fx 2*eps*L): continuous; the kd-tree's "
         "crack is %.0fx that\n",
         leaves, facets, worst, worst / smooth, kd_jump / fmax(worst, 1e-300));
  sd_tree_destroy(t);
}

static void
test_cracks(void)
{
  sd_continuity(kd_cracks());
  /* a uniform kd-tree (every leaf at one depth) has no crack */
  fn_t f;
  fn_init(&f, K_BUMP, 0);
  sd_tree_params_t p;
  const int depth = 2 * SD_DIM;
  params_for(&p, &f, 1e30, depth, DEEP);
  sd_kdtree_t *t = make_kd(&p);
  const int per_axis = 4, cells = 1 << (2 * SD_DIM);
  for (int i = 0; i < cells; i++) {
    double pl[SD_DIM], x[SD_DIM];
    int r = i;
    for (int j = 0; j < SD_DIM; j++, r /= per_axis)
      pl[j] = ((double)(r % per_axis) + 0.5) * (SD_N / per_axis);
    sd_kdtree_to_domain(t, pl, x);
    sd_kdtree_result_t res;
    CHECK(sd_kdtree_query(t, x, SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, &res) == SD_OK, "query");
    CHECK(res.cell.depth == depth && res.answer == SD_ANSWER_INTERPOLATED, "uniform leaf");
    CHECK(!res.cracked, "an answer of the uniform tree is cracked");
  }
  sd_kdtree_stats_t st;
  sd_kdtree_stats(t, &st);
  CHECK(st.leaves == (uint64_t)cells && st.depth_histogram[depth] == (uint64_t)cells,
        "uniform tree has %llu leaves", (unsigned long long)st.leaves);
  sd_crack_stats_t cs;
  sd_kdtree_cracks(t, &cs);
  CHECK(cs.cracked_leaves == 0 && cs.cracked_answers == 0 && cs.final_leaves == (uint64_t)cells,
        "uniform tree: %llu cracked leaves", (unsigned long long)cs.cracked_leaves);
  CHECK(st.cracked_answers == 0, "uniform tree counted cracked answers");
  printf("uniform kd-tree: %d leaves at depth %d, no crack\n", cells, depth);
  sd_kdtree_destroy(t);
}

/* ---- depth rules -------------------------------------------------------------------------- */

static void
test_depth(void)
{
  fn_t f;
  fn_init(&f, K_BUMP, 0);
  sd_tree_params_t p;
  uint64_t rng = 41;
  /* threshold 0 on a bump: every answer stops at the depth constraint */
  params_for(&p, &f, 0.0, 0, SD_DIM + 1);
  sd_kdtree_t *t = make_kd(&p);
  for (int q = 0; q < 200; q++) {
    double x[SD_DIM];
    sd_kdtree_result_t r;
    random_point(&rng, x);
    CHECK(sd_kdtree_query(t, x, SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, &r) == SD_OK, "query");
    CHECK(r.answer == SD_ANSWER_DEPTH_STOP && r.cell.depth == SD_DIM + 1, "depth stop");
  }
  sd_kdtree_stats_t st;
  sd_kdtree_stats(t, &st);
  CHECK(st.depth_answers == 200 && st.interpolated == 0 && st.depth_stopped == st.final_leaves,
        "depth answers %llu", (unsigned long long)st.depth_answers);
  check_kd(t, "depth stop");
  sd_kdtree_destroy(t);
  /* max_depth 0: the root answers */
  params_for(&p, &f, 0.0, 0, 0);
  t = make_kd(&p);
  double x0[SD_DIM] = {0};
  sd_kdtree_result_t r;
  CHECK(sd_kdtree_query(t, x0, SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, &r) == SD_OK, "query");
  CHECK(r.answer == SD_ANSWER_DEPTH_STOP && r.cell.depth == 0, "root depth stop");
  sd_kdtree_destroy(t);
  /* the deepest cell: side 1 on every axis, cannot split */
  params_for(&p, &f, 0.0, 0, SD_KDTREE_MAX_DEPTH);
  t = make_kd(&p);
  double x1[SD_DIM];
  random_point(&rng, x1);
  CHECK(sd_kdtree_query(t, x1, SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, &r) == SD_OK, "query");
  CHECK(r.answer == SD_ANSWER_DEPTH_STOP && r.cell.depth == SD_KDTREE_MAX_DEPTH, "deepest");
  for (int j = 0; j < SD_DIM; j++)
    CHECK(r.cell.size[j] == 1, "deepest cell side %d", r.cell.size[j]);
  check_kd(t, "deepest");
  sd_kdtree_destroy(t);
  /* min_depth on a constant: nothing above it is final, everything at it is */
  fn_t fc;
  fn_init(&fc, K_CONST, 0);
  params_for(&p, &fc, 0.01, 5, DEEP);
  t = make_kd(&p);
  for (int q = 0; q < 100; q++) {
    double x[SD_DIM];
    random_point(&rng, x);
    CHECK(sd_kdtree_query(t, x, SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, &r) == SD_OK, "query");
    CHECK(r.answer == SD_ANSWER_INTERPOLATED && r.cell.depth == 5, "min depth: depth %d",
          r.cell.depth);
    CHECK(fabs(r.values[0] - 0.25) < 1e-15 && fabs(r.values[1] + 0.5) < 1e-15, "constant");
  }
  sd_kdtree_destroy(t);
  /* interpolate-only before any refinement: the root, not final, still interpolating */
  t = make_kd(&p);
  CHECK(sd_kdtree_query(t, x1, SD_QUERY_INTERPOLATE, &r) == SD_OK, "query");
  CHECK(r.answer == SD_ANSWER_NOT_FINAL && r.cell.depth == 0 && fabs(r.values[1] + 0.5) < 1e-15,
        "not final");
  /* refine-only gives no values */
  CHECK(sd_kdtree_query(t, x1, SD_QUERY_REFINE, &r) == SD_OK && r.answer == SD_ANSWER_NONE,
        "refine-only");
  CHECK(sd_kdtree_query(t, x1, SD_QUERY_INTERPOLATE, &r) == SD_OK &&
            r.answer == SD_ANSWER_INTERPOLATED && r.cell.depth == 5, "after the refine pass");
  sd_kdtree_destroy(t);
  /* min_cell: the side being split, in domain units (the domain is 2 wide: depth d's split side
   * is 2^-(d / SD_DIM) * 2) */
  params_for(&p, &f, 0.0, 0, DEEP);
  p.min_cell = 0.3;
  t = make_kd(&p);
  CHECK(sd_kdtree_query(t, x1, SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, &r) == SD_OK, "query");
  CHECK(r.answer == SD_ANSWER_INTERPOLATED && r.cell.depth == 3 * SD_DIM, "min_cell: depth %d",
        r.cell.depth);
  check_kd(t, "min_cell");
  sd_kdtree_destroy(t);
  printf("depth: stop at max_depth, at the root, at side 1 (depth %d), min_depth, min_cell\n",
         SD_KDTREE_MAX_DEPTH);
}

/* ---- bad input and failures --------------------------------------------------------------- */

static int
no_resolution(void *user, const sd_simplex_t *s, const double v[SD_CORNERS][SD_DIM], double e)
{
  (void)user;
  (void)s;
  (void)v;
  (void)e;
  return 0;
}

static void
test_bad_params(void)
{
  fn_t f;
  fn_init(&f, K_BUMP, 0);
  sd_tree_params_t good;
  params_for(&good, &f, 0.1, 0, 20);
  for (int k = 0; k < 17; k++) {
    sd_tree_params_t p = good;
    switch (k) {
    case 0: p.channels = 0; break;
    case 1: p.channels = SD_MAX_CHANNELS + 1; break;
    case 2: p.sample = NULL; break;
    case 3: p.threshold = -1.0; break;
    case 4: p.threshold = NAN; break;
    case 5: p.max_depth = -1; break;
    case 6: p.max_depth = SD_KDTREE_MAX_DEPTH + 1; break;
    case 7: p.min_depth = SD_KDTREE_MAX_DEPTH + 1; break;
    case 8: p.distance = (sd_distance_t)7; break;
    case 9: p.error_measure = SD_ERROR_BARYCENTER; break;
    case 10: p.cache_bytes = 1 << 20; break;
    case 11: p.resolution = no_resolution; break;
    case 12: p.min_cell = -1.0; break;
    case 13: p.domain_hi[SD_DIM - 1] = p.domain_lo[SD_DIM - 1]; break;
    case 14: p.weights[1] = -1.0f; break;
    case 15: p.domain_hi[0] = INFINITY; break;
    case 16: p.min_depth = -2; break;
    }
    sd_kdtree_t *t = (sd_kdtree_t *)&f; /* must be overwritten with NULL */
    char err[256] = "";
    CHECK(sd_kdtree_new(&p, &t, err, sizeof err) == SD_ERR_INVALID_ARGUMENT, "bad param %d", k);
    CHECK(t == NULL && err[0] != '\0', "bad param %d: no message or a tree", k);
  }
  CHECK(f.calls == 0, "bad params sampled");
  /* what does not apply is ignored */
  sd_tree_params_t p = good;
  p.mode = SD_REFINE_NONE;
  p.ondemand_test = SD_ONDEMAND_FACET;
  sd_kdtree_t *t = make_kd(&p);
  CHECK(sd_kdtree_params(t)->mode == SD_REFINE_NONE && sd_kdtree_params(t)->alloc == NULL,
        "params copy");
  /* NaN queries */
  double x[SD_DIM] = {0};
  x[SD_DIM - 1] = NAN;
  sd_kdtree_result_t r;
  sd_kdtree_cursor_t c;
  sd_kdtree_cursor_init(&c);
  CHECK(sd_kdtree_query(t, x, SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, &r) ==
            SD_ERR_INVALID_ARGUMENT, "NaN query");
  CHECK(sd_kdtree_query_cursor(t, x, SD_QUERY_INTERPOLATE, &c, &r) == SD_ERR_INVALID_ARGUMENT,
        "NaN cursor query");
  /* points outside the domain are clamped */
  for (int j = 0; j < SD_DIM; j++)
    x[j] = 5.0;
  CHECK(sd_kdtree_query(t, x, SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, &r) == SD_OK, "clamped");
  for (int j = 0; j < SD_DIM; j++)
    CHECK(r.cell.lo[j] + r.cell.size[j] == SD_N && r.u[j] == 1.0, "clamped to the upper corner");
  sd_kdtree_destroy(t);
  sd_kdtree_destroy(NULL);
  printf("bad params: 17 rejected with messages; NaN queries rejected\n");
}

static void
test_callback_failure(void)
{
  fn_t f;
  fn_init(&f, K_BUMP, 0);
  sd_tree_params_t p;
  params_for(&p, &f, 0.05, SD_DIM, 3 * SD_DIM);
  /* during creation */
  f.fail_after = 3;
  sd_kdtree_t *t = (sd_kdtree_t *)&f;
  char err[256] = "";
  CHECK(sd_kdtree_new(&p, &t, err, sizeof err) == SD_ERR_CALLBACK && !t && err[0],
        "failing corner sample");
  /* a non-finite sample is a failure too */
  f.fail_after = -1;
  f.calls = 0;
  f.nan_at = 2;
  CHECK(sd_kdtree_new(&p, &t, err, sizeof err) == SD_ERR_CALLBACK && !t, "NaN sample");
  f.nan_at = 0;
  /* during refinement: the query fails, the tree is unchanged and recovers */
  f.calls = 0;
  t = make_kd(&p);
  sd_kdtree_stats_t first, before, after;
  sd_kdtree_stats(t, &first);
  f.fail_after = f.calls + 40;
  double x[SD_DIM];
  uint64_t rng = 43;
  sd_kdtree_result_t r;
  sd_status_t st = SD_OK;
  for (int q = 0; q < 1000 && st == SD_OK; q++) {
    random_point(&rng, x);
    sd_kdtree_stats(t, &before);
    st = sd_kdtree_query(t, x, SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, &r);
  }
  CHECK(st == SD_ERR_CALLBACK, "a failing sample gave %s", sd_status_string(st));
  check_kd(t, "after a callback failure");
  sd_kdtree_stats(t, &after);
  CHECK(after.nodes > first.nodes, "no refinement before the failure");
  /* the splits above the failing one stay; the failing one left nothing behind */
  CHECK((uint64_t)f.calls == after.samples && after.samples > after.vertices &&
            after.samples - after.vertices <= SD_KDTREE_CORNERS / 2,
        "the failed split stored its samples (%llu samples, %llu vertices)",
        (unsigned long long)after.samples, (unsigned long long)after.vertices);
  CHECK(after.nodes >= before.nodes, "nodes lost");
  f.fail_after = -1;
  CHECK(sd_kdtree_query(t, x, SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, &r) == SD_OK &&
            r.answer != SD_ANSWER_NONE, "the tree does not recover");
  check_kd(t, "recovered");
  sd_kdtree_destroy(t);
  printf("callback failure: creation, NaN sample, mid-refinement (the failed split left nothing, "
         "the tree is valid and recovers)\n");
}

/* ---- cursors and threads ------------------------------------------------------------------ */

static void
test_cursor(void)
{
  fn_t f1, f2;
  fn_init(&f1, K_BUMP, 0);
  fn_init(&f2, K_BUMP, 0);
  sd_tree_params_t p1, p2;
  params_for(&p1, &f1, 0.1, SD_DIM, 2 * SD_DIM + 3);
  params_for(&p2, &f2, 0.1, SD_DIM, 2 * SD_DIM + 3);
  sd_kdtree_t *a = make_kd(&p1), *b = make_kd(&p2);
  sd_kdtree_cursor_t c;
  sd_kdtree_cursor_init(&c);
  uint64_t rng = 47;
  double x[SD_DIM];
  random_point(&rng, x);
  for (int q = 0; q < 4000; q++) {
    /* a coherent walk: small steps, a jump now and then; both flags, then interpolate-only */
    if (q % 200 == 0)
      random_point(&rng, x);
    for (int j = 0; j < SD_DIM; j++)
      x[j] = fmin(1.0, fmax(-1.0, x[j] + 0.01 * (test_uniform(&rng) - 0.5)));
    const unsigned flags = q < 3000 ? SD_QUERY_REFINE | SD_QUERY_INTERPOLATE : SD_QUERY_INTERPOLATE;
    sd_kdtree_result_t ra, rb;
    CHECK(sd_kdtree_query(a, x, flags, &ra) == SD_OK, "query");
    CHECK(sd_kdtree_query_cursor(b, x, flags, &c, &rb) == SD_OK, "cursor query");
    CHECK(ra.answer == rb.answer && same_cell(&ra.cell, &rb.cell) && ra.key == rb.key &&
              ra.cracked == rb.cracked, "query %d: the cursor answers differently", q);
    for (int ch = 0; ch < f1.channels; ch++)
      CHECK(ra.values[ch] == rb.values[ch], "query %d: the cursor's value differs", q);
    for (int j = 0; j < SD_DIM; j++)
      CHECK(ra.u[j] == rb.u[j], "local coordinates differ");
  }
  /* refine-only through a cursor with no result, as a build pass does */
  for (int q = 0; q < 200; q++) {
    random_point(&rng, x);
    CHECK(sd_kdtree_query_cursor(b, x, SD_QUERY_REFINE, &c, NULL) == SD_OK, "cursor, no result");
    CHECK(sd_kdtree_query(a, x, SD_QUERY_REFINE, NULL) == SD_OK, "no result");
  }
  sd_kdtree_stats_t sa, sb;
  sd_kdtree_stats(a, &sa);
  sd_kdtree_stats(b, &sb);
  CHECK(sb.cursor_hits > 1000 && sa.cursor_hits == 0, "%llu cursor hits",
        (unsigned long long)sb.cursor_hits);
  CHECK(sa.nodes == sb.nodes && sa.queries == sb.queries && sa.cracked_answers == sb.cracked_answers,
        "the trees differ");
  printf("cursor: 4000 coherent queries bit-identical, %llu cursor hits\n",
         (unsigned long long)sb.cursor_hits);
  sd_kdtree_destroy(a);
  sd_kdtree_destroy(b);
}

typedef struct {
  sd_kdtree_t *t;
  const double (*pts)[SD_DIM];
  int from, to;
  unsigned flags;
  double *out;
  int use_cursor;
  int rotate; /* start at point `rotate` and wrap around (the racing run) */
  long callback_failures; /* queries that returned SD_ERR_CALLBACK (allowed when tolerant) */
  int tolerant;
} job_t;

static void *
run_job(void *arg)
{
  job_t *j = arg;
  sd_kdtree_cursor_t c;
  sd_kdtree_cursor_init(&c);
  for (int i = j->from; i < j->to; i++) {
    const int q = (i + j->rotate) % j->to;
    sd_kdtree_result_t r;
    sd_status_t st = j->use_cursor ? sd_kdtree_query_cursor(j->t, j->pts[q], j->flags, &c, &r)
                                   : sd_kdtree_query(j->t, j->pts[q], j->flags, &r);
    if (st == SD_ERR_CALLBACK && j->tolerant) {
      j->callback_failures++;
      continue;
    }
    if (st != SD_OK)
      return (void *)1;
    /* the crack test of a leaf may run while other threads refine (-1: split meanwhile) */
    if (q % 16 == 0) {
      const int cr = sd_kdtree_is_cracked(j->t, &r.cell);
      if (cr < -1 || cr > 1 || (cr == -1 && !(j->flags & SD_QUERY_REFINE)))
        return (void *)1;
    }
    if (j->out)
      for (int ch = 0; ch < 2; ch++)
        j->out[2 * q + ch] = r.answer == SD_ANSWER_NONE ? NAN : r.values[ch];
  }
  return NULL;
}

/* Blocks of the points per thread, or (same) all of them in every thread, each starting at its
 * own block and wrapping around: then the threads race to split the same cells. */
static void
run_threads(sd_kdtree_t *t, const double (*pts)[SD_DIM], int n, int threads, unsigned flags,
            double *out, int use_cursor, int same)
{
  pthread_t th[4];
  job_t jobs[4];
  for (int i = 0; i < threads; i++) {
    jobs[i] = same ? (job_t){t, pts, 0, n, flags, NULL, use_cursor, n * i / threads, 0, 0}
                   : (job_t){t, pts, n * i / threads, n * (i + 1) / threads, flags, out, use_cursor,
                             0, 0, 0};
    CHECK(pthread_create(&th[i], NULL, run_job, &jobs[i]) == 0, "pthread_create");
  }
  for (int i = 0; i < threads; i++) {
    void *rv;
    pthread_join(th[i], &rv);
    CHECK(rv == NULL, "a query failed in thread %d", i);
  }
}

static void
test_threads(void)
{
  const int n = 3000;
  double (*pts)[SD_DIM] = malloc(sizeof(double[SD_DIM]) * n);
  CHECK(pts != NULL, "out of memory");
  uint64_t rng = 53;
  for (int q = 0; q < n; q++) {
    /* coherent runs, so cursors hit and threads refine the same regions at once */
    if (q % 50 == 0)
      random_point(&rng, pts[q]);
    else
      for (int j = 0; j < SD_DIM; j++)
        pts[q][j] = fmin(1.0, fmax(-1.0, pts[q - 1][j] + 0.02 * (test_uniform(&rng) - 0.5)));
  }
  enum { RUNS = 4 };
  double *vals[RUNS];
  sd_kdtree_stats_t st[RUNS];
  sd_key_t *keys[RUNS];
  const int threads[RUNS] = {1, 4, 2, 4};
  int parallel[RUNS];
  for (int k = 0; k < RUNS; k++) {
    fn_t f;
    fn_init(&f, K_BUMP, 0);
    sd_tree_params_t p;
    params_for(&p, &f, 0.05, SD_DIM, 2 * SD_DIM + 4);
    sd_kdtree_t *t = make_kd(&p);
    vals[k] = malloc(sizeof(double) * 2 * n);
    CHECK(vals[k] != NULL, "out of memory");
    const double(*cp)[SD_DIM] = (const double(*)[SD_DIM])pts;
    if (k < 2) {
      /* refine-only, then interpolate-only */
      run_threads(t, cp, n, threads[k], SD_QUERY_REFINE, NULL, k, 0);
      run_threads(t, cp, n, threads[k], SD_QUERY_INTERPOLATE, vals[k], k, 0);
    } else if (k == 2) {
      /* one pass with both flags: a kd-tree's final leaves do not depend on query order */
      run_threads(t, cp, n, threads[k], SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, vals[k], 1, 0);
    } else {
      /* every thread refines along the same points with slow samples: splits race; then one
       * interpolating pass */
      f.slow = 20000;
      run_threads(t, cp, n, threads[k], SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, NULL, 0, 1);
      run_threads(t, cp, n, 1, SD_QUERY_INTERPOLATE, vals[k], 0, 0);
    }
    check_kd(t, "threads");
    sd_kdtree_stats(t, &st[k]);
    /* each lattice point sampled exactly once, whatever the threads do */
    CHECK((uint64_t)f.calls == st[k].samples && st[k].samples == st[k].vertices &&
              st[k].discarded_samples == 0,
          "%d threads: %ld calls, %llu samples, %llu vertices", threads[k], f.calls,
          (unsigned long long)st[k].samples, (unsigned long long)st[k].vertices);
    parallel[k] = f.max_inflight;
    leaves_t l = all_leaves(t);
    keys[k] = malloc(l.n * sizeof(sd_key_t));
    CHECK(keys[k] != NULL, "out of memory");
    for (size_t i = 0; i < l.n; i++)
      keys[k][i] = l.v[i].key;
    qsort(keys[k], l.n, sizeof(sd_key_t), key_cmp);
    free(l.v);
    sd_kdtree_destroy(t);
  }
  for (int k = 1; k < RUNS; k++) {
    CHECK(st[k].nodes == st[0].nodes && st[k].leaves == st[0].leaves &&
              st[k].vertices == st[0].vertices,
          "%d threads: %llu nodes, serial %llu", threads[k], (unsigned long long)st[k].nodes,
          (unsigned long long)st[0].nodes);
    CHECK(memcmp(keys[k], keys[0], st[0].leaves * sizeof(sd_key_t)) == 0, "leaf sets differ");
    for (int q = 0; q < 2 * n; q++)
      CHECK(vals[k][q] == vals[0][q], "%d threads: value %d is %g, serially %g", threads[k], q,
            vals[k][q], vals[0][q]);
  }
  printf("threads: 4 threads (cursors), 2 threads one-pass, 4 threads racing on the same points: "
         "trees and values identical to serial, each point sampled once (%llu leaves; at most "
         "%d samples ran at once in the racing run)\n",
         (unsigned long long)st[0].leaves, parallel[3]);
  for (int k = 0; k < RUNS; k++) {
    free(vals[k]);
    free(keys[k]);
  }
  free(pts);
}

/* Samples failing now and then while 4 threads race: a failed sample drops its pending corners
 * and a thread waiting for one samples it itself, so afterwards (no more failures) the tree is the
 * one a serial run builds, with nothing left pending. */
static void
test_threads_failing(void)
{
  const int n = 1500, threads = 4;
  double (*pts)[SD_DIM] = malloc(sizeof(double[SD_DIM]) * n);
  CHECK(pts != NULL, "out of memory");
  uint64_t rng = 61;
  for (int q = 0; q < n; q++)
    random_point(&rng, pts[q]);
  sd_kdtree_stats_t st[2];
  long failures = 0;
  for (int k = 0; k < 2; k++) {
    fn_t f;
    fn_init(&f, K_BUMP, 0);
    sd_tree_params_t p;
    params_for(&p, &f, 0.05, SD_DIM, 2 * SD_DIM + 3);
    sd_kdtree_t *t = make_kd(&p);
    if (k == 1) {
      f.fail_every = 23;
      f.slow = 5000;
      pthread_t th[4];
      job_t jobs[4];
      for (int i = 0; i < threads; i++) {
        jobs[i] = (job_t){t, (const double(*)[SD_DIM])pts, 0, n, SD_QUERY_REFINE, NULL, i & 1,
                          n * i / threads, 0, 1};
        CHECK(pthread_create(&th[i], NULL, run_job, &jobs[i]) == 0, "pthread_create");
      }
      for (int i = 0; i < threads; i++) {
        void *rv;
        pthread_join(th[i], &rv);
        CHECK(rv == NULL, "a query failed otherwise in thread %d", i);
        failures += jobs[i].callback_failures;
      }
      check_kd(t, "after failing samples in threads");
      f.fail_every = 0;
    }
    for (int q = 0; q < n; q++)
      CHECK(sd_kdtree_query(t, pts[q], SD_QUERY_REFINE, NULL) == SD_OK, "refine");
    check_kd(t, "failing threads, completed");
    sd_kdtree_stats(t, &st[k]);
    sd_kdtree_destroy(t);
  }
  CHECK(failures > 0, "no sample failed");
  CHECK(st[1].nodes == st[0].nodes && st[1].vertices == st[0].vertices,
        "after failures: %llu nodes, %llu vertices; serially %llu, %llu",
        (unsigned long long)st[1].nodes, (unsigned long long)st[1].vertices,
        (unsigned long long)st[0].nodes, (unsigned long long)st[0].vertices);
  printf("threads with failing samples: %ld failed queries in 4 threads, then the serial tree "
         "(%llu nodes), nothing pending\n",
         failures, (unsigned long long)st[0].nodes);
  free(pts);
}

/* ---- failing allocations ------------------------------------------------------------------ */

/* One run that fails allocation number fail_at (0 = none). Returns the allocations it made. */
static long
oom_run(long fail_at, long *failed_calls)
{
  test_alloc_t o;
  sd_allocator_t a = test_alloc_init(&o, fail_at);
  fn_t f;
  fn_init(&f, K_BUMP, 0);
  sd_tree_params_t p;
  params_for(&p, &f, 0.1, SD_DIM, 2 * SD_DIM + 3);
  p.alloc = &a;
  sd_kdtree_t *t = NULL;
  char err[256] = "";
  sd_status_t st = sd_kdtree_new(&p, &t, err, sizeof err);
  CHECK(st == SD_OK || (st == SD_ERR_OUT_OF_MEMORY && !t && err[0]), "new: %s",
        sd_status_string(st));
  if (st == SD_OK) {
    uint64_t rng = 59;
    sd_kdtree_cursor_t c;
    sd_kdtree_cursor_init(&c);
    for (int q = 0; q < 300; q++) {
      double x[SD_DIM];
      sd_kdtree_result_t r;
      random_point(&rng, x);
      const unsigned flags = SD_QUERY_REFINE | SD_QUERY_INTERPOLATE;
      st = q % 2 ? sd_kdtree_query(t, x, flags, &r) : sd_kdtree_query_cursor(t, x, flags, &c, &r);
      CHECK(st == SD_OK || st == SD_ERR_OUT_OF_MEMORY, "query: %s", sd_status_string(st));
      if (st != SD_OK) {
        (*failed_calls)++;
        o.armed = 0;
        st = sd_kdtree_check(t, err, sizeof err);
        CHECK(st == SD_OK, "after a failed allocation: %s", err);
        o.armed = 1;
        st = sd_kdtree_query(t, x, flags, &r); /* nothing fails twice */
        CHECK(st == SD_OK && r.answer != SD_ANSWER_NONE, "the tree does not recover");
      }
    }
    sd_kdtree_stats_t s;
    sd_crack_stats_t cs;
    sd_kdtree_stats(t, &s);
    sd_kdtree_cracks(t, &cs);
    st = sd_kdtree_check(t, err, sizeof err);
    CHECK(st == SD_OK || st == SD_ERR_OUT_OF_MEMORY, "check: %s", err);
    if (st != SD_OK)
      (*failed_calls)++;
    sd_kdtree_destroy(t);
  } else {
    (*failed_calls)++;
  }
  CHECK(o.live_bytes == 0 && o.live_blocks == 0, "fail_at %ld: %zu bytes in %ld blocks leak",
        fail_at, o.live_bytes, o.live_blocks);
  CHECK(fail_at == 0 || fail_at > o.count || o.failures == 1, "allocation %ld not refused",
        fail_at);
  return o.count;
}

static void
test_oom(void)
{
  long failed = 0;
  const long total = oom_run(0, &failed);
  CHECK(failed == 0 && total > 3, "the run without failures failed");
  for (long n = 1; n <= total; n++)
    oom_run(n, &failed);
  CHECK(failed == total, "%ld of %ld refused allocations surfaced as SD_ERR_OUT_OF_MEMORY",
        failed, total);
  printf("oom: each of %ld allocations refused in turn: SD_ERR_OUT_OF_MEMORY, tree valid, "
         "recovers, no leak\n",
         total);
}

int
main(void)
{
  setvbuf(stdout, NULL, _IOLBF, 0);
  test_cells();
  test_multilinear();
  test_tiling();
  test_cracks();
  test_depth();
  test_bad_params();
  test_callback_failure();
  test_cursor();
  test_threads();
  test_threads_failing();
  test_oom();
  printf("test_kdtree (d=%d): %ld checks: ok\n", SD_DIM, sd_test_checks);
  return 0;
}
