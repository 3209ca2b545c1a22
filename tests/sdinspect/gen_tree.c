/* gen_tree.c: a test helper that writes sd-tree dumps over analytic functions, for sdinspect's
 * tests and docs.
 *
 *   gen_tree MODE FUNCTION QUERIES OUT.dump
 *
 * MODE is compatible, none or on-demand; FUNCTION is
 *   flat    constant values (the 24 roots stay final: a uniform tree with no refinement),
 *   smooth  a product of cosines (moderate adaptive refinement),
 *   front   a sharp smoke front across x0 + x1 (deep refinement along a 3D surface),
 *   uniform a linear ramp refined everywhere to level QUERIES (every leaf at that depth),
 * QUERIES random refine+interpolate queries (a fixed generator: the same file every run). The
 * domain is [-1, 1]^2 x [0, 2] x [-0.5, 0.5], so that slices see unequal extents. Each node's
 * aux is the distance between the function and the leaf's interpolant at the leaf's barycentre
 * (as sdray stores its measured error), NaN for refined nodes.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "gen_common.h"
#include "sd/sd.h"

typedef struct gen {
  int fn;
  const sd_tree_t *tree;
} gen_t;

static int
sample(void *user, const double x[SD_DIM], float *out)
{
  const gen_t *g = user;
  if (g->fn == 0) {
    out[0] = 0.5f;
    out[1] = 0.25f;
  } else if (g->fn == 1) {
    double s = 1.0;
    for (int j = 0; j < SD_DIM; j++)
      s *= cos(1.3 * x[j] + 0.4 * j);
    out[0] = (float)(0.5 + 0.4 * s);
    out[1] = (float)(0.3 + 0.2 * x[0] * x[1]);
  } else if (g->fn == 3) {
    out[0] = (float)(0.5 + 0.2 * x[0] + 0.1 * x[3]);
    out[1] = (float)(0.5 - 0.1 * x[1]);
  } else {
    gen_front(x, out);
  }
  return 0;
}

static float
aux_of(void *user, const sd_node_t *n)
{
  const gen_t *g = user;
  if (n->flags & SD_NODE_REFINED)
    return NAN;
  sd_simplex_t s;
  sd_coord_t v[SD_CORNERS][SD_DIM];
  if (!sd_simplex_from_key(n->key, &s))
    return NAN;
  sd_simplex_vertices(&s, v);
  double p[SD_DIM] = {0}, x[SD_DIM];
  for (int i = 0; i < SD_CORNERS; i++)
    for (int j = 0; j < SD_DIM; j++)
      p[j] += v[i][j] / (double)SD_CORNERS;
  sd_tree_to_domain(g->tree, p, x);
  float truth[2], interp[2] = {0, 0};
  sample(user, x, truth);
  for (int i = 0; i < SD_CORNERS; i++) {
    const float *val = sd_tree_vertex(g->tree, v[i]);
    if (!val)
      return NAN;
    for (int c = 0; c < 2; c++)
      interp[c] += val[c] / (float)SD_CORNERS;
  }
  return fmaxf(fabsf(truth[0] - interp[0]), fabsf(truth[1] - interp[1]));
}

/* Query the barycentre of every leaf that is not final until none is left (uniform trees). */
static int
refine_all(sd_tree_t *t)
{
  for (;;) {
    double *pts = NULL;
    size_t n = 0, cap = 0, cursor = 0;
    const sd_node_t *nd;
    while ((nd = sd_tree_next_node(t, &cursor)) != NULL) {
      if (nd->flags & (SD_NODE_REFINED | SD_NODE_FINAL))
        continue;
      if (n == cap) {
        cap = cap ? 2 * cap : 64;
        double *np = realloc(pts, cap * SD_DIM * sizeof *pts);
        if (!np) {
          free(pts);
          return -1;
        }
        pts = np;
      }
      sd_simplex_t s;
      sd_coord_t v[SD_CORNERS][SD_DIM];
      sd_simplex_from_key(nd->key, &s);
      sd_simplex_vertices(&s, v);
      double c[SD_DIM] = {0};
      for (int i = 0; i < SD_CORNERS; i++)
        for (int j = 0; j < SD_DIM; j++)
          c[j] += v[i][j] / (double)SD_CORNERS;
      sd_tree_to_domain(t, c, pts + n * SD_DIM);
      n++;
    }
    for (size_t i = 0; i < n; i++) {
      sd_query_result_t r;
      if (sd_tree_query(t, pts + i * SD_DIM, SD_QUERY_REFINE, &r) != SD_OK) {
        free(pts);
        return -1;
      }
    }
    free(pts);
    if (n == 0)
      return 0;
  }
}

int
main(int argc, char **argv)
{
  if (argc != 5) {
    fprintf(stderr, "usage: gen_tree compatible|none|on-demand flat|smooth|front QUERIES OUT\n");
    return 2;
  }
  sd_tree_params_t p;
  sd_tree_params_init(&p);
  if (gen_setup(&p, argv[1], "gen_tree") != 0)
    return 2;
  gen_t g = {0, NULL};
  if (!strcmp(argv[2], "flat"))
    g.fn = 0;
  else if (!strcmp(argv[2], "smooth"))
    g.fn = 1;
  else if (!strcmp(argv[2], "front"))
    g.fn = 2;
  else if (!strcmp(argv[2], "uniform"))
    g.fn = 3;
  else {
    fprintf(stderr, "gen_tree: error: unknown function '%s'\n", argv[2]);
    return 2;
  }
  long queries = strtol(argv[3], NULL, 10);
  p.sample = sample;
  p.sample_user = &g;
  p.threshold = g.fn == 3 ? 1e-9 : 0.06;
  p.max_depth = g.fn == 3 ? (int)queries : 12;
  char err[512];
  sd_tree_t *t;
  if (sd_tree_new(&p, &t, err, sizeof err) != SD_OK) {
    fprintf(stderr, "gen_tree: error: %s\n", err);
    return 1;
  }
  g.tree = t;
  if (g.fn == 3 && refine_all(t) != 0)
    return 1;
  unsigned long long rng = 12345;
  for (long q = 0; g.fn != 3 && q < queries; q++) {
    double x[SD_DIM];
    for (int j = 0; j < SD_DIM; j++) {
      rng = rng * 6364136223846793005ULL + 1442695040888963407ULL;
      x[j] = gen_lo[j] + (gen_hi[j] - gen_lo[j]) * (double)(rng >> 11) / 9007199254740992.0;
    }
    sd_query_result_t r;
    sd_status_t st = sd_tree_query(t, x, SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, &r);
    if (st != SD_OK) {
      fprintf(stderr, "gen_tree: error: query: %s\n", sd_status_string(st));
      return 1;
    }
  }
  if (sd_tree_dump(t, argv[4], aux_of, &g, err, sizeof err) != SD_OK) {
    fprintf(stderr, "gen_tree: error: %s\n", err);
    return 1;
  }
  sd_tree_stats_t st;
  sd_tree_stats(t, &st);
  printf("%s: %llu nodes, %llu leaves, max level %d\n", argv[4], (unsigned long long)st.nodes,
         (unsigned long long)st.leaves, st.max_level);
  sd_tree_destroy(t);
  return 0;
}
