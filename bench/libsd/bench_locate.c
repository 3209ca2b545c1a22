/* bench_locate.c: point location and interpolation speed, and bytes per node and vertex, on a 4D
 * hierarchy refined adaptively to about 10^6 leaves and depth 30 or more.
 *
 * The hierarchy: random bisections biased toward a 2D surface in the hypercube (a smooth
 * feature of codimension 2), so the leaves range from coarse to deep. Queries: random points (uniform in
 * the cube: each a cold walk through a 60 MB table) and a coherent sequence (a random walk of small
 * steps, as consecutive pixels' rays are). Prints a table; one core.
 *   build/bench/libsd/bench_locate [leaves]
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "sd/sd.h"
#include "sd/sd_nodes.h"
#include "sd/sd_verts.h"

static uint64_t
rnd(uint64_t *s)
{
  uint64_t z = (*s += 0x9e3779b97f4a7c15ULL);
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}

static double
uni(uint64_t *s)
{
  return (double)(rnd(s) >> 11) * (1.0 / 9007199254740992.0);
}

static double
now_s(void)
{
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* distance of lattice point p from the 2D surface u0 = 0.8 u1^2, u2 = 0.3 u3 (unit coordinates):
 * a feature of codimension 2, so 10^6 leaves reach depth 30 and more along it */
static double
surface_dist(const double p[SD_DIM])
{
  double u[SD_DIM];
  sd_point_to_unit(p, u);
  return fmax(fabs(u[0] - 0.8 * u[1] * u[1]), fabs(u[2] - 0.3 * u[3]));
}

int
main(int argc, char **argv)
{
  const long want = argc > 1 ? atol(argv[1]) : 1000000;
  sd_nodes_t *nodes;
  sd_verts_t *verts;
  if (sd_nodes_new(2 * (size_t)want, NULL, &nodes) != SD_OK ||
      sd_verts_new(2, (size_t)want / 4, NULL, &verts) != SD_OK || sd_nodes_add_roots(nodes) != SD_OK)
    return 1;
  /* vertex values: two linear functions, so interpolation is checkable */
  sd_coord_t cube[SD_DIM];
  for (int c = 0; c < (1 << SD_DIM); c++) {
    float *v;
    for (int j = 0; j < SD_DIM; j++)
      cube[j] = (c >> j & 1) ? SD_N : 0;
    sd_verts_insert(verts, sd_vertex_key(cube), &v, NULL);
    v[0] = (float)(cube[0] + 2 * cube[1]) / SD_N;
    v[1] = (float)(cube[2] - cube[3]) / SD_N;
  }
  /* refine: descend to random points (half of them on the surface) and bisect the leaf, deeper
   * nearer the surface */
  uint64_t rng = 12345;
  double t0 = now_s();
  long leaves = SD_ROOTS;
  int max_level = 0;
  while (leaves < want) {
    double p[SD_DIM], lam[SD_CORNERS];
    for (int j = 0; j < SD_DIM; j++)
      p[j] = uni(&rng) * SD_N;
    /* pull the point onto the surface half of the time */
    if (rnd(&rng) & 1) {
      double u[SD_DIM];
      sd_point_to_unit(p, u);
      u[0] = 0.8 * u[1] * u[1] + 1e-6 * (uni(&rng) - 0.5);
      u[2] = 0.3 * u[3] + 1e-6 * (uni(&rng) - 0.5);
      sd_point_from_unit(u, p);
    }
    sd_simplex_t s;
    sd_nodes_locate_fast(nodes, p, &s, lam);
    double d = surface_dist(p);
    int target = d < 1e-4 ? 44 : d < 1e-3 ? 36 : d < 1e-2 ? 28 : d < 0.1 ? 20 : 12;
    if (s.level >= target)
      continue;
    if (sd_nodes_bisect(nodes, &s) != SD_OK)
      return 1;
    sd_coord_t z[SD_DIM];
    sd_simplex_split_vertex(&s, z);
    float *v;
    int created;
    sd_verts_insert(verts, sd_vertex_key(z), &v, &created);
    if (created) {
      v[0] = (float)(z[0] + 2 * z[1]) / SD_N;
      v[1] = (float)(z[2] - z[3]) / SD_N;
    }
    leaves++;
    if (s.level + 1 > max_level)
      max_level = s.level + 1;
  }
  double t_build = now_s() - t0;
  const size_t nn = sd_nodes_count(nodes), nv = sd_verts_count(verts);

  /* query sets */
  const int nq = 2000000;
  double (*rq)[SD_DIM] = malloc(sizeof(double[SD_DIM]) * nq);
  double (*cq)[SD_DIM] = malloc(sizeof(double[SD_DIM]) * nq);
  if (!rq || !cq)
    return 1;
  double w[SD_DIM];
  for (int j = 0; j < SD_DIM; j++)
    w[j] = uni(&rng) * SD_N;
  for (int q = 0; q < nq; q++) {
    for (int j = 0; j < SD_DIM; j++) {
      rq[q][j] = uni(&rng) * SD_N;
      /* coherent: a random walk of steps about a pixel (1/800 of the cube) long */
      w[j] += (uni(&rng) - 0.5) * SD_N / 800.0;
      w[j] = w[j] < 0 ? -w[j] : w[j] > SD_N ? 2.0 * SD_N - w[j] : w[j];
      cq[q][j] = w[j];
    }
  }
  printf("4D hierarchy: %zu nodes, %ld leaves, %zu vertices, deepest level %d, built in %.2f s\n",
         nn, leaves, nv, max_level, t_build);
  printf("\n| method | order | queries/s (M) | ns/query | max interpolation error |\n");
  printf("|---|---|---|---|---|\n");
  for (int method = 0; method < 3; method++) {
    for (int order = 0; order < 2; order++) {
      double (*qs)[SD_DIM] = order ? cq : rq;
      double sum = 0.0, maxerr = 0.0;
      sd_simplex_t hint;
      hint.level = -1;
      t0 = now_s();
      for (int q = 0; q < nq; q++) {
        sd_simplex_t s;
        double lam[SD_CORNERS], out[2];
        if (method == 0)
          sd_nodes_locate(nodes, qs[q], &s, lam);
        else if (method == 1)
          sd_nodes_locate_fast(nodes, qs[q], &s, lam);
        else {
          sd_nodes_locate_hint(nodes, qs[q], &hint, lam);
          s = hint;
        }
        sd_verts_interpolate(verts, &s, lam, out);
        sum += out[0];
        if ((q & 1023) == 0) {
          double truth = (qs[q][0] + 2 * qs[q][1]) / SD_N;
          double e = fabs(out[0] - truth);
          maxerr = e > maxerr ? e : maxerr;
        }
      }
      double dt = now_s() - t0;
      static const char *names[3] = {"descent (1 lookup a level)", "galloping + binary search",
                                     "hint (previous leaf) + galloping"};
      printf("| %s | %s | %.2f | %.0f | %.1e |\n", names[method], order ? "coherent" : "random",
             nq / dt / 1e6, dt / nq * 1e9, maxerr);
      if (sum == 42.0)
        printf("(unlikely)\n");
    }
  }
  /* vertex values are float: the interpolation error above is the float rounding of the values */
  printf("\n| store (slot + 1 control byte) | count | bytes held | bytes per entry | load factor |\n|---|---|---|---|---|\n");
  /* a slot is 24 bytes (a node) or 16 (a vertex, 2 channels), and one control byte */
  printf("| nodes (24-byte slots) | %zu | %zu | %.1f | %.2f |\n", nn, sd_nodes_bytes(nodes),
         (double)sd_nodes_bytes(nodes) / nn, nn * 25.0 / sd_nodes_bytes(nodes));
  printf("| vertices, 2 float channels (16-byte slots) | %zu | %zu | %.1f | %.2f |\n", nv,
         sd_verts_bytes(verts), (double)sd_verts_bytes(verts) / nv,
         nv * 17.0 / sd_verts_bytes(verts));
  /* the same stores sized exactly for their contents (what a loaded dump or a pruned tree has) */
  sd_nodes_t *n2;
  sd_verts_t *v2;
  sd_nodes_new(nn, NULL, &n2);
  sd_verts_new(2, nv, NULL, &v2);
  printf("| nodes, table sized for them | %zu | %zu | %.1f | %.2f |\n", nn, sd_nodes_bytes(n2),
         (double)sd_nodes_bytes(n2) / nn, nn * 25.0 / sd_nodes_bytes(n2));
  printf("| vertices, table sized for them | %zu | %zu | %.1f | %.2f |\n", nv, sd_verts_bytes(v2),
         (double)sd_verts_bytes(v2) / nv, nv * 17.0 / sd_verts_bytes(v2));
  sd_nodes_destroy(n2);
  sd_verts_destroy(v2);
  sd_nodes_destroy(nodes);
  sd_verts_destroy(verts);
  free(rq);
  free(cq);
  return 0;
}
