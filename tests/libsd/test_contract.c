/* test_contract.c: libsd's contracts at its edges, one section per class of misuse or hostile
 * input: NULL arguments and incomplete allocators (no crash: SD_ERR_INVALID_ARGUMENT), points
 * off the lattice, invalid codes that share a valid code's key, preconditions that return a
 * status (also in release builds: nothing here relies on assertions), dumps that must load back,
 * a sampling callback that calls back into its tree (refused, no deadlock), a callback that fails
 * and then works again (the tree recovers), leaf neighbours where the mesh does not conform, and
 * the dump's file handling: devices, FIFOs and links as targets or sources, sparse and forged
 * files (nothing large allocated). Device nodes are made with mknod in a temporary directory
 * when running as root (never the real /dev); the other cases run as any user.
 */
#define _XOPEN_SOURCE 700 /* mkdtemp, mknod */
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <pthread.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/sysmacros.h>
#include <sys/types.h>
#include <unistd.h>

#include "sd/sd.h"
#include "sd/sd_nodes.h" /* the extended API: the tables themselves */
#include "sd/sd_verts.h"
#include "test_util.h"
#include "test_alloc.h"

static char dir[512];

static void
path_in(char *buf, size_t n, const char *name)
{
  snprintf(buf, n, "%s/%s", dir, name);
}

/* Entries of the temporary directory (a failed write must leave no temporary). */
static int
entries(void)
{
  char cmd[600];
  snprintf(cmd, sizeof cmd, "ls -A '%s' | wc -l", dir);
  FILE *f = popen(cmd, "r");
  int n = -1;
  CHECK(f && fscanf(f, "%d", &n) == 1, "count entries");
  pclose(f);
  return n;
}

typedef struct {
  int calls, fail_from, fail_to; /* calls numbered from 0; [fail_from, fail_to) fail */
  int huge;                      /* values near FLT_MAX, alternating in sign */
  void *tree;                    /* for the re-entry test: the tree to query from inside */
  int kd;                        /* tree is an sd_kdtree_t */
  int reentered;                 /* re-entrant queries made */
  sd_status_t reentry_status;    /* what the last one got */
  pthread_mutex_t mu;
} smp_t;

static int
sample(void *user, const double x[SD_DIM], float *out)
{
  smp_t *s = user;
  pthread_mutex_lock(&s->mu);
  const int call = s->calls++;
  void *tree = s->tree;
  pthread_mutex_unlock(&s->mu);
  if (tree) {
    double y[SD_DIM];
    for (int j = 0; j < SD_DIM; j++)
      y[j] = 0.25;
    sd_status_t st;
    if (s->kd) {
      sd_kdtree_result_t r;
      st = sd_kdtree_query(tree, y, SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, &r);
    } else {
      sd_query_result_t r;
      st = sd_tree_query(tree, y, SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, &r);
    }
    pthread_mutex_lock(&s->mu);
    s->reentered++;
    s->reentry_status = st;
    pthread_mutex_unlock(&s->mu);
  }
  if (call >= s->fail_from && call < s->fail_to)
    return 1;
  double v = 1.0;
  for (int j = 0; j < SD_DIM; j++)
    v *= sin(2.5 * x[j] + 0.7 * j);
  out[0] = (float)(0.5 + 0.5 * v);
  out[1] = (float)(x[0] * x[0]);
  if (s->huge) {
    /* vertices on either side of a sign change differ by about 2 FLT_MAX: e(S) overflows */
    out[0] = v > 0.0 ? 3.0e38f : -3.0e38f;
  }
  return 0;
}

static void
smp_init(smp_t *s)
{
  memset(s, 0, sizeof *s);
  s->fail_from = s->fail_to = -1;
  pthread_mutex_init(&s->mu, NULL);
}

static void
params(sd_tree_params_t *p, smp_t *s, sd_refine_mode_t mode)
{
  sd_tree_params_init(p);
  p->channels = 2;
  p->sample = sample;
  p->sample_user = s;
  p->threshold = 0.02;
  p->max_depth = SD_MAX_LEVEL < 24 ? SD_MAX_LEVEL : 24;
  p->mode = mode;
}

static void
point(uint64_t *rng, double x[SD_DIM])
{
  for (int j = 0; j < SD_DIM; j++)
    x[j] = 2.0 * test_uniform(rng) - 1.0;
}

/* ---- NULL arguments, incomplete allocators ------------------------------------------------ */

static void
test_null_arguments(void)
{
  smp_t s;
  smp_init(&s);
  sd_tree_params_t p;
  params(&p, &s, SD_REFINE_ON_DEMAND);
  sd_tree_t *t = (sd_tree_t *)&p; /* not NULL: the calls must set it */
  char err[256];
  const double x[SD_DIM] = {0};
  CHECK(sd_tree_new(&p, NULL, err, sizeof err) == SD_ERR_INVALID_ARGUMENT, "new, out NULL");
  CHECK(sd_tree_new(NULL, &t, err, sizeof err) == SD_ERR_INVALID_ARGUMENT && t == NULL,
        "new, params NULL");
  sd_allocator_t half = {test_alloc_alloc, NULL, NULL};
  p.alloc = &half;
  CHECK(sd_tree_new(&p, &t, err, sizeof err) == SD_ERR_INVALID_ARGUMENT && t == NULL,
        "an allocator without free: %s", err);
  sd_kdtree_t *k = NULL;
  CHECK(sd_kdtree_new(&p, &k, err, sizeof err) == SD_ERR_INVALID_ARGUMENT && k == NULL,
        "kd-tree, an allocator without free");
  half.alloc = NULL;
  half.free = test_alloc_free;
  CHECK(sd_tree_new(&p, &t, NULL, 0) == SD_ERR_INVALID_ARGUMENT, "an allocator without alloc");
  CHECK(sd_tree_load("x", &p, &t, NULL, 0) == SD_ERR_INVALID_ARGUMENT, "load, half allocator");
  sd_nodes_t *nt;
  sd_verts_t *vt;
  CHECK(sd_nodes_new(8, &half, &nt) == SD_ERR_INVALID_ARGUMENT, "nodes, half allocator");
  CHECK(sd_verts_new(2, 8, &half, &vt) == SD_ERR_INVALID_ARGUMENT, "verts, half allocator");
  CHECK(sd_nodes_new(8, NULL, NULL) == SD_ERR_INVALID_ARGUMENT, "nodes, out NULL");
  CHECK(sd_verts_new(2, 8, NULL, NULL) == SD_ERR_INVALID_ARGUMENT, "verts, out NULL");
  p.alloc = NULL;
  CHECK(sd_tree_new(&p, &t, err, sizeof err) == SD_OK, "new: %s", err);
  CHECK(sd_kdtree_new(&p, &k, err, sizeof err) == SD_OK, "kd new: %s", err);

  sd_query_result_t r;
  sd_tree_cursor_t c;
  sd_tree_cursor_init(&c);
  CHECK(sd_tree_query(NULL, x, SD_QUERY_INTERPOLATE, &r) == SD_ERR_INVALID_ARGUMENT, "query t");
  CHECK(sd_tree_query(t, NULL, SD_QUERY_INTERPOLATE, &r) == SD_ERR_INVALID_ARGUMENT, "query x");
  CHECK(sd_tree_query(t, x, 0x80, &r) == SD_ERR_INVALID_ARGUMENT, "an unknown flag");
  CHECK(sd_tree_query_cursor(t, x, SD_QUERY_INTERPOLATE, NULL, &r) == SD_ERR_INVALID_ARGUMENT,
        "cursor NULL");
  CHECK(sd_tree_query_cursor(NULL, x, SD_QUERY_INTERPOLATE, &c, &r) == SD_ERR_INVALID_ARGUMENT,
        "cursor query, t NULL");
  CHECK(sd_tree_query_cursor(t, NULL, SD_QUERY_INTERPOLATE, &c, &r) == SD_ERR_INVALID_ARGUMENT,
        "cursor query, x NULL");
  CHECK(sd_tree_query(t, x, SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, NULL) == SD_OK,
        "res NULL is allowed");
  sd_kdtree_result_t kr;
  sd_kdtree_cursor_t kc;
  sd_kdtree_cursor_init(&kc);
  CHECK(sd_kdtree_query(NULL, x, SD_QUERY_INTERPOLATE, &kr) == SD_ERR_INVALID_ARGUMENT, "kd t");
  CHECK(sd_kdtree_query(k, NULL, SD_QUERY_INTERPOLATE, &kr) == SD_ERR_INVALID_ARGUMENT, "kd x");
  CHECK(sd_kdtree_query_cursor(k, x, SD_QUERY_INTERPOLATE, NULL, &kr) == SD_ERR_INVALID_ARGUMENT,
        "kd cursor NULL");
  CHECK(sd_kdtree_query(k, x, 0x80, &kr) == SD_ERR_INVALID_ARGUMENT, "kd unknown flag");

  char path[600];
  path_in(path, sizeof path, "null.dump");
  CHECK(sd_tree_dump(t, NULL, NULL, NULL, err, sizeof err) == SD_ERR_INVALID_ARGUMENT, "dump path");
  CHECK(sd_tree_dump(NULL, path, NULL, NULL, err, sizeof err) == SD_ERR_INVALID_ARGUMENT, "dump t");
  CHECK(sd_tree_load(path, NULL, NULL, err, sizeof err) == SD_ERR_INVALID_ARGUMENT, "load out");
  sd_tree_t *u = t;
  CHECK(sd_tree_load(NULL, NULL, &u, err, sizeof err) == SD_ERR_INVALID_ARGUMENT && u == NULL,
        "load path");
  CHECK(sd_tree_check(NULL, err, sizeof err) == SD_ERR_INVALID_ARGUMENT, "check NULL");
  CHECK(sd_kdtree_check(NULL, err, sizeof err) == SD_ERR_INVALID_ARGUMENT, "kd check NULL");

  /* the calls without a status: no crash, and an empty answer */
  sd_tree_stats_t ts;
  sd_tree_stats(NULL, &ts);
  CHECK(ts.nodes == 0, "stats of NULL");
  sd_tree_stats(t, NULL);
  sd_crack_stats_t cs;
  sd_tree_cracks(NULL, &cs);
  sd_tree_cracks(t, NULL);
  sd_kdtree_stats_t ks;
  sd_kdtree_stats(NULL, &ks);
  sd_kdtree_stats(k, NULL);
  sd_kdtree_cracks(NULL, &cs);
  size_t cur = 0;
  CHECK(sd_tree_next_node(NULL, &cur) == NULL && sd_tree_next_node(t, NULL) == NULL, "next");
  CHECK(sd_tree_vertex(NULL, NULL) == NULL && sd_tree_vertex(t, NULL) == NULL, "vertex NULL");
  CHECK(sd_tree_nodes(NULL) == NULL && sd_tree_verts(NULL) == NULL &&
            sd_tree_params(NULL) == NULL, "accessors of NULL");
  CHECK(isnan(sd_tree_node_aux(NULL, 0)), "aux of NULL");
  CHECK(sd_tree_has_hanging_vertex(NULL, NULL) == 0 && sd_tree_has_hanging_vertex(t, NULL) == 0,
        "hanging of NULL");
  double y[SD_DIM];
  sd_tree_to_domain(NULL, x, y);
  sd_tree_from_domain(t, NULL, y);
  sd_tree_cursor_init(NULL);
  sd_tree_params_init(NULL);
  sd_kdtree_cursor_init(NULL);
  CHECK(sd_kdtree_vertex(NULL, NULL) == NULL && sd_kdtree_verts(NULL) == NULL &&
            sd_kdtree_params(NULL) == NULL, "kd accessors of NULL");
  sd_kdtree_leaf_t leaf;
  CHECK(sd_kdtree_next_leaf(NULL, &cur, &leaf) == 0 && sd_kdtree_next_leaf(k, NULL, &leaf) == 0,
        "kd leaf walk of NULL");
  CHECK(sd_kdtree_is_cracked(NULL, NULL) == -1, "is_cracked of NULL");

  /* the tables */
  CHECK(sd_nodes_count(NULL) == 0 && sd_nodes_bytes(NULL) == 0 && sd_nodes_find(NULL, 1) == NULL,
        "nodes of NULL");
  sd_node_t *nn;
  CHECK(sd_nodes_insert(NULL, 1, &nn, NULL) == SD_ERR_INVALID_ARGUMENT, "insert into NULL");
  CHECK(sd_nodes_reserve(NULL, 1) == SD_ERR_INVALID_ARGUMENT && sd_nodes_add_roots(NULL) != SD_OK,
        "reserve, roots of NULL");
  CHECK(sd_nodes_bisect(NULL, NULL) == SD_ERR_INVALID_ARGUMENT && sd_nodes_is_leaf(NULL, NULL) == 0,
        "bisect, is_leaf of NULL");
  CHECK(sd_verts_count(NULL) == 0 && sd_verts_find(NULL, 1) == NULL && sd_verts_channels(NULL) == 0,
        "verts of NULL");
  float *fv;
  CHECK(sd_verts_insert(NULL, 1, &fv, NULL) == SD_ERR_INVALID_ARGUMENT, "verts insert NULL");
  CHECK(sd_verts_insert((sd_verts_t *)sd_tree_verts(t), SD_KEY_NONE, &fv, NULL) ==
            SD_ERR_INVALID_ARGUMENT, "insert the empty-slot key");
  sd_nodes_t *tab;
  CHECK(sd_nodes_new(8, NULL, &tab) == SD_OK, "nodes new");
  CHECK(sd_nodes_insert(tab, SD_KEY_NONE, &nn, NULL) == SD_ERR_INVALID_ARGUMENT,
        "insert the empty-slot node key");
  sd_nodes_destroy(tab);
  sd_tree_destroy(t);
  sd_kdtree_destroy(k);
}

/* ---- points off the lattice ----------------------------------------------------------------- */

static void
test_vertex_bounds(void)
{
  smp_t s;
  smp_init(&s);
  sd_tree_params_t p;
  params(&p, &s, SD_REFINE_ON_DEMAND);
  sd_tree_t *t;
  sd_kdtree_t *k;
  CHECK(sd_tree_new(&p, &t, NULL, 0) == SD_OK && sd_kdtree_new(&p, &k, NULL, 0) == SD_OK, "new");
  sd_coord_t x[SD_DIM] = {0};
  CHECK(sd_tree_vertex(t, x) != NULL && sd_kdtree_vertex(k, x) != NULL, "corner 0 is a vertex");
  /* 16-bit keys: 4 SD_N, SD_N + 65536 - SD_N... would wrap onto corner 0 */
  const sd_coord_t off[] = {4 * SD_N, 2 * SD_N, SD_N + 1, -1, -SD_N, 65536, INT32_MAX, INT32_MIN};
  for (size_t i = 0; i < sizeof off / sizeof off[0]; i++)
    for (int j = 0; j < SD_DIM; j++) {
      sd_coord_t y[SD_DIM] = {0};
      y[j] = off[i];
      CHECK(sd_tree_vertex(t, y) == NULL, "sd-tree vertex at %ld on axis %d", (long)off[i], j);
      CHECK(sd_kdtree_vertex(k, y) == NULL, "kd-tree vertex at %ld on axis %d", (long)off[i], j);
    }
  sd_tree_destroy(t);
  sd_kdtree_destroy(k);
}

/* ---- invalid codes and preconditions -------------------------------------------------------- */

static void
test_codes(void)
{
  sd_simplex_t root, fake, s;
  CHECK(sd_simplex_root(0, &root) == SD_OK, "root 0");
  CHECK(sd_simplex_root(-1, &s) == SD_ERR_INVALID_ARGUMENT, "root -1");
  CHECK(sd_simplex_root(SD_ROOTS, &s) == SD_ERR_INVALID_ARGUMENT, "root SD_ROOTS");
  CHECK(sd_simplex_root(0, NULL) == SD_ERR_INVALID_ARGUMENT, "root out NULL");
  /* off the lattice by one: the same key as root 0, but not a code of the hierarchy */
  fake = root;
  fake.t[0] = 1;
  CHECK(sd_simplex_key(&fake) == sd_simplex_key(&root), "the forged code shares the root's key");
  CHECK(!sd_simplex_is_valid(&fake), "the forged code is invalid");
  sd_nodes_t *t;
  CHECK(sd_nodes_new(0, NULL, &t) == SD_OK && sd_nodes_add_roots(t) == SD_OK, "table");
  CHECK(sd_nodes_is_leaf(t, &root) == 1, "root 0 is a leaf");
  CHECK(sd_nodes_is_leaf(t, &fake) == 0, "an invalid code is no leaf");
  CHECK(sd_nodes_bisect(t, &fake) == SD_ERR_INVALID_ARGUMENT, "bisect an invalid code");
  CHECK(sd_nodes_is_leaf(t, &root) == 1 && sd_nodes_count(t) == SD_ROOTS,
        "the root was not bisected through the forged code");
  sd_simplex_t out;
  CHECK(sd_nodes_leaf_neighbor(t, &fake, 0, &out) == -1, "neighbour of an invalid code");
  CHECK(sd_nodes_leaf_neighbor(t, &root, -1, &out) == -1 &&
            sd_nodes_leaf_neighbor(t, &root, SD_DIM + 1, &out) == -1, "neighbour, bad facet");
  /* a garbage signed permutation: no key (and no out-of-bounds read) */
  fake = root;
  fake.a[0] = 0;
  CHECK(sd_simplex_key(&fake) == SD_KEY_NONE, "key of a = 0");
  fake = root;
  fake.level = 99;
  CHECK(sd_simplex_key(&fake) == SD_KEY_NONE && !sd_simplex_is_valid(&fake), "key of level 99");
  CHECK(sd_simplex_cube_size(&fake) == 0 && sd_simplex_tag(NULL) == 0, "cube of level 99");
  CHECK(sd_simplex_key(NULL) == SD_KEY_NONE && !sd_simplex_is_valid(NULL) &&
            !sd_simplex_from_key(sd_simplex_key(&root), NULL) && sd_simplex_equal(NULL, NULL) &&
            !sd_simplex_equal(&root, NULL), "simplex calls with NULL");
  {
    sd_coord_t vv[SD_CORNERS][SD_DIM];
    double pp[SD_DIM] = {0}, ll[SD_CORNERS];
    sd_simplex_vertices(NULL, vv);
    sd_simplex_split_vertex(NULL, vv[0]);
    sd_simplex_barycentric(NULL, pp, ll);
    sd_simplex_locate_root(NULL, &fake, ll);
    CHECK(sd_simplex_descend(NULL, ll) == -1 && sd_simplex_root_of_point(NULL, &fake) == -1,
          "descend, root_of_point with NULL");
  }

  /* the deepest code: children refused (they would not fit the key) */
  s = root;
  for (int l = 0; l < SD_MAX_LEVEL; l++)
    CHECK(sd_simplex_child(&s, l & 1, &s) == SD_OK, "child at level %d", l);
  CHECK(s.level == SD_MAX_LEVEL && sd_simplex_is_valid(&s), "a valid code at the deepest level");
  out = s;
  CHECK(sd_simplex_child(&s, 0, &out) == SD_ERR_LIMIT && sd_simplex_equal(&out, &s),
        "a child of the deepest level, nothing written");
  CHECK(sd_simplex_child(&root, 2, &out) == SD_ERR_INVALID_ARGUMENT, "child 2");
  CHECK(sd_simplex_child(NULL, 0, &out) == SD_ERR_INVALID_ARGUMENT, "child of NULL");
  double lam[SD_CORNERS];
  for (int i = 0; i < SD_CORNERS; i++)
    lam[i] = 1.0 / SD_CORNERS;
  sd_simplex_t deep = s;
  CHECK(sd_simplex_descend(&s, lam) == -1 && sd_simplex_equal(&s, &deep), "descend at the end");
  CHECK(sd_simplex_parent(&root, &out) == SD_ERR_INVALID_ARGUMENT, "parent of a root");
  CHECK(sd_simplex_child_index(&root) == -1, "child index of a root");
  CHECK(sd_simplex_parent(&deep, &out) == SD_OK && out.level == SD_MAX_LEVEL - 1, "parent");
  CHECK(sd_simplex_neighbor(&root, SD_DIM + 1, &out, NULL) == -1 &&
            sd_simplex_neighbor(&root, -1, &out, NULL) == -1, "neighbor, facet out of range");
  /* the node table refuses to bisect the deepest level */
  sd_status_t st = SD_OK;
  s = root;
  for (int l = 0; l < SD_MAX_LEVEL && st == SD_OK; l++) {
    st = sd_nodes_bisect(t, &s);
    sd_simplex_child(&s, 0, &s);
  }
  CHECK(st == SD_OK && sd_nodes_bisect(t, &s) == SD_ERR_LIMIT, "bisect at SD_MAX_LEVEL");
  sd_nodes_destroy(t);

  /* kd-tree cells */
  sd_coord_t size[SD_DIM];
  sd_kdcell_sizes(-1, size);
  for (int j = 0; j < SD_DIM; j++)
    CHECK(size[j] == 0, "sizes at depth -1");
  sd_kdcell_sizes(SD_KDTREE_MAX_DEPTH + 1, size);
  CHECK(size[0] == 0, "sizes past the deepest depth");
  sd_kdcell_t bad = {SD_KDTREE_MAX_DEPTH + 5, {0}, {0}};
  CHECK(sd_kdcell_key(&bad) == SD_KEY_NONE && sd_kdcell_key(NULL) == SD_KEY_NONE, "kd key");
}

/* ---- leaf neighbours where the mesh does not conform ---------------------------------------- */

/* Where sd_nodes_leaf_neighbor answers 1, the leaf it names has every vertex of s's facet i (the
 * whole facet, not a part of a larger one); where it answers -1 no leaf other than s has them
 * all. Checked on every facet of every leaf of a plainly bisected (non-conforming) mesh, against
 * a brute-force search over the leaves. */
static void
test_neighbors_nonconforming(void)
{
  sd_nodes_t *t;
  CHECK(sd_nodes_new(0, NULL, &t) == SD_OK && sd_nodes_add_roots(t) == SD_OK, "table");
  uint64_t rng = 77;
  for (int step = 0; step < (SD_DIM == 4 ? 300 : 600); step++) {
    double p[SD_DIM], lam[SD_CORNERS];
    sd_simplex_t leaf;
    for (int j = 0; j < SD_DIM; j++)
      p[j] = SD_N * (0.3 + 0.4 * test_uniform(&rng));
    if (sd_nodes_locate(t, p, &leaf, lam) && leaf.level < 3 * SD_DIM)
      CHECK(sd_nodes_bisect(t, &leaf) == SD_OK, "bisect");
  }
  size_t cur = 0, nl = 0;
  const sd_node_t *n;
  sd_simplex_t *leaves = malloc(sd_nodes_count(t) * sizeof *leaves);
  CHECK(leaves != NULL, "memory");
  while ((n = sd_nodes_next(t, &cur)) != NULL)
    if (!(n->flags & SD_NODE_REFINED))
      CHECK(sd_simplex_from_key(n->key, &leaves[nl++]), "leaf code");
  long ones = 0, minus = 0, zeros = 0;
  for (size_t a = 0; a < nl; a++) {
    sd_coord_t v[SD_CORNERS][SD_DIM];
    sd_simplex_vertices(&leaves[a], v);
    for (int i = 0; i <= SD_DIM; i++) {
      sd_simplex_t out;
      const int r = sd_nodes_leaf_neighbor(t, &leaves[a], i, &out);
      long holders = 0; /* other leaves having every vertex of the facet */
      size_t holder = 0;
      for (size_t b = 0; b < nl; b++) {
        if (b == a)
          continue;
        sd_coord_t w[SD_CORNERS][SD_DIM];
        sd_simplex_vertices(&leaves[b], w);
        int all = 1;
        for (int m = 0; m < SD_CORNERS && all; m++) {
          if (m == i)
            continue;
          int found = 0;
          for (int q = 0; q < SD_CORNERS && !found; q++)
            found = memcmp(v[m], w[q], sizeof v[m]) == 0;
          all = found;
        }
        if (all)
          holders++, holder = b;
      }
      CHECK(holders <= 1, "a facet held whole by %ld leaves", holders);
      if (r == 1) {
        CHECK(holders == 1 && sd_simplex_equal(&out, &leaves[holder]),
              "neighbour across facet %d of a level-%d leaf is not the leaf holding the facet",
              i, leaves[a].level);
        ones++;
      } else if (r == -1) {
        CHECK(holders == 0, "-1 across facet %d although a leaf holds it whole", i);
        minus++;
      } else {
        CHECK(r == 0 && holders == 0, "answer %d across facet %d", r, i);
        zeros++;
      }
    }
  }
  CHECK(ones > 0 && minus > 0 && zeros > 0, "every answer seen: %ld 1, %ld -1, %ld 0", ones, minus,
        zeros);
  printf("  non-conforming mesh: %zu leaves, facets: %ld neighbours, %ld none (split or larger), "
         "%ld boundary\n", nl, ones, minus, zeros);
  free(leaves);
  sd_nodes_destroy(t);
}

/* ---- dumps that load back ---------------------------------------------------------------------- */

static float
aux_inf(void *user, const sd_node_t *n)
{
  (void)user;
  return (n->key & 1) ? INFINITY : 0.5f;
}

static float
aux_nan(void *user, const sd_node_t *n)
{
  (void)user;
  (void)n;
  return NAN;
}

static void
refine(sd_tree_t *t, int queries, uint64_t seed)
{
  uint64_t rng = seed;
  for (int q = 0; q < queries; q++) {
    double x[SD_DIM];
    point(&rng, x);
    CHECK(sd_tree_query(t, x, SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, NULL) == SD_OK, "query");
  }
}

static void
test_dump_round_trip(void)
{
  smp_t s;
  smp_init(&s);
  sd_tree_params_t p;
  params(&p, &s, SD_REFINE_ON_DEMAND);
  sd_tree_t *t, *u;
  char path[600], err[512];
  CHECK(sd_tree_new(&p, &t, err, sizeof err) == SD_OK, "new");
  refine(t, 50, 3);
  path_in(path, sizeof path, "aux.dump");
  const int before = entries();
  CHECK(sd_tree_dump(t, path, aux_inf, NULL, err, sizeof err) == SD_ERR_INVALID_ARGUMENT,
        "an infinite aux value refused");
  CHECK(strstr(err, "infinite aux") != NULL, "message: %s", err);
  CHECK(entries() == before, "no file (nor temporary) after the refusal");
  CHECK(sd_tree_dump(t, path, aux_nan, NULL, err, sizeof err) == SD_OK, "NaN aux: %s", err);
  CHECK(sd_tree_load(path, &p, &u, err, sizeof err) == SD_OK, "NaN aux loads back: %s", err);
  sd_tree_destroy(u);
  sd_tree_destroy(t);

  /* samples near FLT_MAX: e(S) overflows float and saturates, so the dump still loads */
  s.huge = 1;
  CHECK(sd_tree_new(&p, &t, err, sizeof err) == SD_OK, "new (huge)");
  refine(t, 20, 4);
  int saturated = 0;
  size_t cur = 0;
  const sd_node_t *n;
  while ((n = sd_tree_next_node(t, &cur)) != NULL) {
    CHECK(isfinite(n->error), "a stored e(S) is not finite");
    saturated += n->error == 3.4028234663852886e38f;
  }
  CHECK(saturated > 0, "no e(S) saturated: the case is not exercised");
  path_in(path, sizeof path, "huge.dump");
  CHECK(sd_tree_dump(t, path, NULL, NULL, err, sizeof err) == SD_OK, "dump (huge): %s", err);
  CHECK(sd_tree_load(path, &p, &u, err, sizeof err) == SD_OK, "huge loads back: %s", err);
  sd_tree_destroy(u);
  sd_tree_destroy(t);
  unlink(path);
  path_in(path, sizeof path, "aux.dump");
  unlink(path);
}

/* ---- re-entry from the sampling callback ---------------------------------------------------- */

static void
on_alarm(int sig)
{
  (void)sig;
  static const char msg[] = "test_contract: a re-entrant query deadlocked\n";
  if (write(2, msg, sizeof msg - 1) < 0) {
  }
  _exit(1);
}

static void
test_reentry(void)
{
  signal(SIGALRM, on_alarm);
  alarm(60); /* a deadlock fails the test instead of hanging it */
  for (int kd = 0; kd < 2; kd++)
    for (int mode = 0; mode < 3; mode++) {
      if (kd && mode)
        continue;
      smp_t s;
      smp_init(&s);
      sd_tree_params_t p;
      params(&p, &s, (sd_refine_mode_t)mode);
      void *tree;
      char err[256];
      if (kd) {
        sd_kdtree_t *k;
        CHECK(sd_kdtree_new(&p, &k, err, sizeof err) == SD_OK, "kd new");
        tree = k;
      } else {
        sd_tree_t *t;
        CHECK(sd_tree_new(&p, &t, err, sizeof err) == SD_OK, "new");
        tree = t;
      }
      s.tree = tree; /* from now on, every sample queries its own tree */
      s.kd = kd;
      uint64_t rng = 5;
      for (int q = 0; q < 20; q++) {
        double x[SD_DIM];
        point(&rng, x);
        sd_status_t st;
        if (kd) {
          sd_kdtree_cursor_t c;
          sd_kdtree_cursor_init(&c);
          st = sd_kdtree_query_cursor(tree, x, SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, &c, NULL);
        } else {
          sd_tree_cursor_t c;
          sd_tree_cursor_init(&c);
          st = sd_tree_query_cursor(tree, x, SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, &c, NULL);
        }
        CHECK(st == SD_OK, "the outer query failed: %d", (int)st);
      }
      CHECK(s.reentered > 0, "no sample was taken: nothing re-entered");
      CHECK(s.reentry_status == SD_ERR_INVALID_ARGUMENT, "a re-entrant query got %d",
            (int)s.reentry_status);
      s.tree = NULL;
      /* and queries from outside still work */
      double x[SD_DIM] = {0};
      if (kd) {
        CHECK(sd_kdtree_query(tree, x, SD_QUERY_INTERPOLATE, NULL) == SD_OK, "kd after");
        CHECK(sd_kdtree_check(tree, err, sizeof err) == SD_OK, "kd check: %s", err);
        sd_kdtree_destroy(tree);
      } else {
        CHECK(sd_tree_query(tree, x, SD_QUERY_INTERPOLATE, NULL) == SD_OK, "after");
        CHECK(sd_tree_check(tree, err, sizeof err) == SD_OK, "check: %s", err);
        sd_tree_destroy(tree);
      }
    }
  alarm(0);
}

/* ---- a callback that fails, then works again ---------------------------------------------------- */

static void
test_recovery(void)
{
  for (int mode = 0; mode < 3; mode++) {
    smp_t s, clean;
    smp_init(&s);
    smp_init(&clean);
    sd_tree_params_t p, pc;
    params(&p, &s, (sd_refine_mode_t)mode);
    params(&pc, &clean, (sd_refine_mode_t)mode);
    /* coarse enough that compatible closures stay small (this runs under valgrind too) */
    p.threshold = pc.threshold = 0.1;
    p.max_depth = pc.max_depth = SD_MAX_LEVEL < 14 ? SD_MAX_LEVEL : 14;
    sd_tree_t *t, *ref, *u;
    char err[512], path[600];
    CHECK(sd_tree_new(&p, &t, err, sizeof err) == SD_OK && sd_tree_new(&pc, &ref, err, sizeof err) ==
          SD_OK, "new");
    s.fail_from = 60; /* samples 60..99 fail */
    s.fail_to = 100;
    uint64_t rng = 11;
    double pts[300][SD_DIM];
    int failed = 0;
    for (int q = 0; q < 300; q++) {
      point(&rng, pts[q]);
      const sd_status_t st = sd_tree_query(t, pts[q], SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, NULL);
      CHECK(st == SD_OK || st == SD_ERR_CALLBACK, "query %d: status %d", q, (int)st);
      failed += st == SD_ERR_CALLBACK;
    }
    CHECK(failed > 0, "mode %d: no query met the failing samples", mode);
    CHECK(s.calls > s.fail_to, "mode %d: the tree stopped sampling after the failures", mode);
    CHECK(sd_tree_check(t, err, sizeof err) == SD_OK, "check after failures: %s", err);
    /* the same points again, now that the callback works: every query succeeds */
    for (int q = 0; q < 300; q++)
      CHECK(sd_tree_query(t, pts[q], SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, NULL) == SD_OK,
            "mode %d: query %d after recovery", mode, q);
    for (int q = 0; q < 300; q++)
      CHECK(sd_tree_query(ref, pts[q], SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, NULL) == SD_OK,
            "reference query");
    if (mode == SD_REFINE_COMPATIBLE) {
      /* compatible refinement converges to a tree that does not depend on the order: the same
       * as a clean run's, once both stop bisecting */
      sd_tree_t *both[2] = {t, ref};
      for (int w = 0; w < 2; w++)
        for (int pass = 0; pass < 40; pass++) {
          sd_tree_stats_t b0, b1;
          sd_tree_stats(both[w], &b0);
          for (int q = 0; q < 300; q++)
            CHECK(sd_tree_query(both[w], pts[q], SD_QUERY_REFINE, NULL) == SD_OK, "converge");
          sd_tree_stats(both[w], &b1);
          if (b1.bisections == b0.bisections)
            break;
        }
      sd_tree_stats_t a, b;
      sd_tree_stats(t, &a);
      sd_tree_stats(ref, &b);
      CHECK(a.nodes == b.nodes && a.vertices == b.vertices && a.final_leaves == b.final_leaves,
            "recovered compatible tree: %llu nodes, %llu vertices; clean %llu, %llu",
            (unsigned long long)a.nodes, (unsigned long long)a.vertices,
            (unsigned long long)b.nodes, (unsigned long long)b.vertices);
      for (int q = 0; q < 300; q++) {
        sd_query_result_t ra, rb;
        CHECK(sd_tree_query(t, pts[q], SD_QUERY_INTERPOLATE, &ra) == SD_OK &&
                  sd_tree_query(ref, pts[q], SD_QUERY_INTERPOLATE, &rb) == SD_OK,
              "interpolate");
        CHECK(ra.values[0] == rb.values[0] && ra.values[1] == rb.values[1],
              "point %d: %g vs %g", q, ra.values[0], rb.values[0]);
      }
    }
    path_in(path, sizeof path, "recovered.dump");
    /* the first query after the failures retried every failed sample: nothing is left over */
    CHECK(sd_tree_dump(t, path, NULL, NULL, err, sizeof err) == SD_OK, "dump: %s", err);
    CHECK(sd_tree_load(path, &p, &u, err, sizeof err) == SD_OK, "load: %s", err);
    sd_tree_destroy(u);
    unlink(path);

    /* a failure that leaves a vertex unsampled: the dump is refused (it could not load back),
     * then a query over the same point samples it again and the dump works */
    s.fail_from = s.calls;
    s.fail_to = s.calls + 1000000;
    double x[SD_DIM];
    sd_status_t st = SD_OK;
    for (int q = 0; q < 200 && st == SD_OK; q++) {
      point(&rng, x);
      st = sd_tree_query(t, x, SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, NULL);
    }
    CHECK(st == SD_ERR_CALLBACK, "mode %d: no query failed", mode);
    {
      const int before = entries();
      const sd_status_t ds = sd_tree_dump(t, path, NULL, NULL, err, sizeof err);
      CHECK(ds == SD_ERR_INVALID_ARGUMENT && strstr(err, "no sample") != NULL,
            "dump with an unsampled vertex: %d %s", (int)ds, err);
      CHECK(entries() == before, "a refused dump left a file");
    }
    /* the callback works again: the next refining query (anywhere) retries the failed samples */
    s.fail_to = 0;
    for (int j = 0; j < SD_DIM; j++)
      x[j] = 0.0;
    CHECK(sd_tree_query(t, x, SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, NULL) == SD_OK,
          "a query after the callback healed");
    CHECK(sd_tree_dump(t, path, NULL, NULL, err, sizeof err) == SD_OK, "dump after the retry: %s",
          err);
    CHECK(sd_tree_load(path, &p, &u, err, sizeof err) == SD_OK, "load after the retry: %s", err);
    sd_tree_destroy(u);
    unlink(path);
    sd_tree_destroy(t);
    sd_tree_destroy(ref);
  }
}

/* ---- files: devices, FIFOs, links, sparse and forged dumps ---------------------------------- */

static int
is_kind(const char *path, mode_t kind)
{
  struct stat st;
  return lstat(path, &st) == 0 && (st.st_mode & S_IFMT) == kind;
}

static void
test_files(void)
{
  smp_t s;
  smp_init(&s);
  sd_tree_params_t p;
  params(&p, &s, SD_REFINE_ON_DEMAND);
  sd_tree_t *t, *u;
  char err[512], fifo[600], dev[600], link[600], dangling[600], file[600], real[600];
  CHECK(sd_tree_new(&p, &t, err, sizeof err) == SD_OK, "new");
  refine(t, 20, 8);
  path_in(fifo, sizeof fifo, "fifo");
  path_in(dev, sizeof dev, "dev");
  path_in(link, sizeof link, "link");
  path_in(dangling, sizeof dangling, "dangling");
  path_in(file, sizeof file, "file.dump");
  path_in(real, sizeof real, "real.dump");
  CHECK(mkfifo(fifo, 0600) == 0, "mkfifo: %s", strerror(errno));
  signal(SIGALRM, on_alarm);
  alarm(60); /* opening a FIFO must never block */
  const int base = entries();
  CHECK(sd_tree_dump(t, fifo, NULL, NULL, err, sizeof err) == SD_ERR_IO, "dump to a FIFO");
  CHECK(strstr(err, "a FIFO") != NULL && is_kind(fifo, S_IFIFO), "FIFO kept: %s", err);
  CHECK(sd_tree_load(fifo, NULL, &u, err, sizeof err) == SD_ERR_IO && u == NULL, "load a FIFO");
  CHECK(strstr(err, "not a regular file") != NULL, "message: %s", err);
  CHECK(sd_tree_dump(t, dir, NULL, NULL, err, sizeof err) == SD_ERR_IO, "dump to a directory");
  /* a link to a regular file: the file is replaced, the link stays */
  CHECK(sd_tree_dump(t, real, NULL, NULL, err, sizeof err) == SD_OK, "dump: %s", err);
  CHECK(symlink("real.dump", link) == 0, "symlink");
  refine(t, 20, 9);
  CHECK(sd_tree_dump(t, link, NULL, NULL, err, sizeof err) == SD_OK, "dump via a link: %s", err);
  CHECK(is_kind(link, S_IFLNK) && is_kind(real, S_IFREG), "the link stays a link");
  CHECK(sd_tree_load(real, NULL, &u, err, sizeof err) == SD_OK, "the linked file: %s", err);
  {
    sd_tree_stats_t a, b;
    sd_tree_stats(t, &a);
    sd_tree_stats(u, &b);
    CHECK(a.nodes == b.nodes, "the linked file holds the new dump");
  }
  sd_tree_destroy(u);
  unlink(link);
  CHECK(symlink("fifo", link) == 0, "symlink to the FIFO");
  CHECK(sd_tree_dump(t, link, NULL, NULL, err, sizeof err) == SD_ERR_IO, "dump via a link to a FIFO");
  CHECK(is_kind(link, S_IFLNK) && is_kind(fifo, S_IFIFO), "link and FIFO kept: %s", err);
  CHECK(symlink("nowhere/x", dangling) == 0, "dangling symlink");
  CHECK(sd_tree_dump(t, dangling, NULL, NULL, err, sizeof err) == SD_ERR_IO, "dangling link");
  CHECK(is_kind(dangling, S_IFLNK), "dangling link kept");
  if (geteuid() == 0) {
    /* as root, a character device node (the null device's numbers) in the temporary directory */
    CHECK(mknod(dev, S_IFCHR | 0600, makedev(1, 3)) == 0, "mknod: %s", strerror(errno));
    CHECK(sd_tree_dump(t, dev, NULL, NULL, err, sizeof err) == SD_ERR_IO, "dump to a device");
    CHECK(is_kind(dev, S_IFCHR), "the device node was replaced: %s", err);
    CHECK(sd_tree_load(dev, NULL, &u, err, sizeof err) == SD_ERR_IO, "load a device");
    unlink(link);
    CHECK(symlink("dev", link) == 0, "symlink to the device");
    CHECK(sd_tree_dump(t, link, NULL, NULL, err, sizeof err) == SD_ERR_IO, "via a link to it");
    CHECK(is_kind(dev, S_IFCHR) && is_kind(link, S_IFLNK), "device and link kept");
    unlink(dev);
  } else {
    printf("  note: not root, the device-node cases are not exercised\n");
  }
  alarm(0);
  CHECK(entries() == base + 3 + (geteuid() == 0 ? 0 : 0), "temporaries left: %d entries, %d before",
        entries(), base);

  /* a 2 GiB sparse file: refused from its first bytes, nothing large allocated */
  test_alloc_t ta;
  sd_allocator_t a = test_alloc_init(&ta, 0);
  sd_tree_params_t pa;
  sd_tree_params_init(&pa);
  pa.alloc = &a;
  int fd = open(file, O_WRONLY | O_CREAT | O_TRUNC, 0600);
  CHECK(fd >= 0 && ftruncate(fd, (off_t)2 << 30) == 0, "sparse file");
  close(fd);
  CHECK(sd_tree_load(file, &pa, &u, err, sizeof err) == SD_ERR_FORMAT, "sparse: %s", err);
  CHECK(ta.largest <= 4096, "a refused sparse file made libsd allocate %zu bytes", ta.largest);
  /* a real header whose counts make the file 256 MiB long, checksum wrong: refused after a
   * streamed checksum, again without a large allocation (any size would do: 256 MiB keeps the
   * valgrind run short); in both dump versions (version 2: 2^31 nodes of one structure bit) */
  CHECK(sd_tree_dump(t, real, NULL, NULL, err, sizeof err) == SD_OK, "dump: %s", err);
  unsigned char head[4096];
  fd = open(real, O_RDONLY);
  const ssize_t hn = read(fd, head, sizeof head);
  close(fd);
  const size_t hb2 = 8 + 16 + 16 * SD_DIM + 4 * 2 + 4 + 8 + 4 + 8 + 4 + 4 + 4 + 64 + 32;
  CHECK(hn > (ssize_t)hb2 && head[8] == 2, "a version-2 header");
  const uint64_t body = (uint64_t)256 << 20;
  for (int v = 1; v <= 2; v++) {
    const size_t hb = v == 1 ? hb2 - 16 : hb2, counts = v == 1 ? hb - 16 : hb - 32;
    /* version 1: node records of 20 bytes (no aux); version 2: the structure alone */
    const uint64_t nodes = v == 1 ? body / 20 : 8 * body;
    head[8] = (unsigned char)v;
    for (size_t i = counts; i < hb; i++)
      head[i] = 0;
    for (int i = 0; i < 8; i++)
      head[counts + (size_t)i] = (unsigned char)(nodes >> (8 * i));
    fd = open(file, O_WRONLY | O_CREAT | O_TRUNC, 0600);
    CHECK(fd >= 0 && write(fd, head, hb) == (ssize_t)hb &&
              ftruncate(fd, (off_t)(hb + (v == 1 ? nodes * 20 : body) + 8)) == 0,
          "forged file");
    close(fd);
    ta.largest = 0;
    CHECK(sd_tree_load(file, &pa, &u, err, sizeof err) == SD_ERR_FORMAT, "forged v%d: %s", v, err);
    CHECK(strstr(err, "checksum") != NULL, "the forged v%d file fails at its checksum: %s", v,
          err);
    CHECK(ta.largest <= 65536 + 4096, "a forged 256 MiB v%d dump made libsd allocate %zu bytes",
          v, ta.largest);
    CHECK(ta.live_blocks == 0, "leak");
  }
  unlink(file);
  unlink(real);
  unlink(link);
  unlink(dangling);
  unlink(fifo);
  sd_tree_destroy(t);
}

int
main(void)
{
  const char *tmp = getenv("TMPDIR") ? getenv("TMPDIR") : "/tmp";
  snprintf(dir, sizeof dir, "%s/test_contract.XXXXXX", tmp);
  CHECK(mkdtemp(dir) != NULL, "mkdtemp: %s", strerror(errno));
  test_null_arguments();
  test_vertex_bounds();
  test_codes();
  test_neighbors_nonconforming();
  test_dump_round_trip();
  test_reentry();
  test_recovery();
  test_files();
  CHECK(rmdir(dir) == 0, "the temporary directory is not empty: %s", strerror(errno));
  printf("test_contract (%dD): %ld checks passed\n", SD_DIM, sd_test_checks);
  return 0;
}
