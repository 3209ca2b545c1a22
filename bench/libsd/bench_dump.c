/* bench_dump.c: the size and the load time of tree dumps in format versions 1 and 2.
 *
 * For each dump given (any version; sdray --dump writes them), or without arguments for trees it
 * builds itself (a smooth function queried along a 2D sheet of lines through one eye, as a
 * camera does, in each refinement mode), it writes the tree in both versions to temporary files
 * and prints a table: nodes, vertices, the bytes of each version and the process CPU time of
 * sd_tree_load on each file (the best of 3: CPU time, so that it holds on a loaded machine).
 * The aux values of a dump that has them are kept.
 *   build/bench/libsd/bench_dump [FILE.dump...]
 * Uses the internal sd__tree_dump_version to write version 1, which sd_tree_dump no longer does.
 */
#define _POSIX_C_SOURCE 200809L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "sd/sd.h"
#include "internal.h"
#include "tree_internal.h"

static double
cpu_now(void)
{
  struct timespec ts;
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static float
aux_loaded(void *user, const sd_node_t *n)
{
  return sd_tree_node_aux((const sd_tree_t *)user, n->key);
}

static int
smooth(void *user, const double x[SD_DIM], float *out)
{
  (void)user;
  double s = 1.0;
  for (int j = 0; j < SD_DIM; j++)
    s *= cos(1.3 * x[j] + 0.4 * j);
  out[0] = (float)(0.5 + 0.4 * s);
  out[1] = (float)(0.3 + 0.2 * sin(2.0 * x[0] * x[2]));
  return 0;
}

/* Write t in version v to path; its size, or 0 on failure. */
static size_t
write_version(const sd_tree_t *t, int aux, uint32_t v, const char *path)
{
  unsigned char *b;
  size_t n, cap;
  char err[512];
  if (sd__tree_dump_version(t, path, aux ? aux_loaded : NULL, (void *)t, v, &b, &n, &cap, err,
                            sizeof err) != SD_OK) {
    fprintf(stderr, "bench_dump: %s\n", err);
    return 0;
  }
  FILE *f = fopen(path, "wb");
  const int ok = f && fwrite(b, 1, n, f) == n && fclose(f) == 0;
  sd__free(sd_allocator_default(), b, cap);
  if (!ok) {
    fprintf(stderr, "bench_dump: cannot write %s\n", path);
    return 0;
  }
  return n;
}

/* The best of 3 CPU times of loading path; negative on failure. */
static double
load_time(const char *path)
{
  double best = -1.0;
  for (int k = 0; k < 3; k++) {
    char err[512];
    sd_tree_t *t;
    const double t0 = cpu_now();
    if (sd_tree_load(path, NULL, &t, err, sizeof err) != SD_OK) {
      fprintf(stderr, "bench_dump: %s\n", err);
      return -1.0;
    }
    const double dt = cpu_now() - t0;
    sd_tree_destroy(t);
    if (best < 0.0 || dt < best)
      best = dt;
  }
  return best;
}

static const char *
mode_name(sd_refine_mode_t m)
{
  return m == SD_REFINE_COMPATIBLE ? "compatible" : m == SD_REFINE_ON_DEMAND ? "on-demand" : "none";
}

static int
row(const char *name, const sd_tree_t *t, int aux)
{
  const char *tmp = getenv("TMPDIR") ? getenv("TMPDIR") : "/tmp";
  char p1[512], p2[512];
  snprintf(p1, sizeof p1, "%s/bench_dump_%ld_v1.dump", tmp, (long)getpid());
  snprintf(p2, sizeof p2, "%s/bench_dump_%ld_v2.dump", tmp, (long)getpid());
  sd_tree_stats_t st;
  sd_tree_stats(t, &st);
  const size_t n1 = write_version(t, aux, 1, p1), n2 = write_version(t, aux, 2, p2);
  const double l1 = n1 ? load_time(p1) : -1.0, l2 = n2 ? load_time(p2) : -1.0;
  remove(p1);
  remove(p2);
  if (l1 < 0.0 || l2 < 0.0)
    return 1;
  printf("%-34s %-10s %10llu %9llu %12zu %11zu %6.1fx %8.3f %8.3f\n", name,
         mode_name(sd_tree_params(t)->mode), (unsigned long long)st.nodes,
         (unsigned long long)st.vertices, n1, n2, (double)n1 / (double)n2, l1, l2);
  return 0;
}

int
main(int argc, char **argv)
{
  printf("%-34s %-10s %10s %9s %12s %11s %7s %8s %8s\n", "dump", "mode", "nodes", "vertices",
         "v1 bytes", "v2 bytes", "ratio", "v1 load", "v2 load");
  int fail = 0;
  if (argc > 1) {
    for (int i = 1; i < argc; i++) {
      char err[512];
      sd_tree_t *t;
      if (sd_tree_load(argv[i], NULL, &t, err, sizeof err) != SD_OK) {
        fprintf(stderr, "bench_dump: %s\n", err);
        fail = 1;
        continue;
      }
      /* the header's flag bit 0: the dump has aux values, which the copies keep */
      unsigned char head[24] = {0};
      FILE *f = fopen(argv[i], "rb");
      const int aux = f && fread(head, 1, sizeof head, f) == sizeof head && (head[20] & 1);
      if (f)
        fclose(f);
      const char *base = strrchr(argv[i], '/');
      fail |= row(base ? base + 1 : argv[i], t, aux);
      sd_tree_destroy(t);
    }
    return fail;
  }
  for (int m = 0; m < 3; m++) {
    sd_tree_params_t p;
    sd_tree_params_init(&p);
    p.channels = 2;
    p.sample = smooth;
    p.mode = (sd_refine_mode_t)m;
    p.threshold = 0.01;
    p.max_depth = 36;
    sd_tree_t *t;
    char err[512];
    if (sd_tree_new(&p, &t, err, sizeof err) != SD_OK) {
      fprintf(stderr, "bench_dump: %s\n", err);
      return 1;
    }
    /* lines through one eye: (s, t) on a near plane, (s', t') on a far one, a 2D sheet */
    for (int y = 0; y < 36; y++)
      for (int x = 0; x < 48; x++) {
        const double s = -0.8 + 1.6 * x / 47.0, u = -0.6 + 1.2 * y / 35.0;
        const double q[SD_DIM] = {0.3 * s, 0.3 * u, 0.9 * s, 0.9 * u};
        if (sd_tree_query(t, q, SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, NULL) != SD_OK) {
          fprintf(stderr, "bench_dump: a query failed\n");
          return 1;
        }
      }
    fail |= row("48x36 lines through one eye", t, 0);
    sd_tree_destroy(t);
  }
  return fail;
}
