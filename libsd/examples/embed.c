/* embed.c: the smallest complete libsd program. It builds an sd-tree over a function of its own
 * (a soft ridge in 4D that costs a few microseconds), queries it at 100,000 points in coherent
 * order, and reports how many samples the tree took and how close the interpolation is.
 *
 *   cc embed.c $(pkg-config --cflags --libs libsd) -lm -o embed && ./embed
 */
#include <math.h>
#include <stdio.h>

#include <sd/sd.h>

/* The function to approximate: K = 2 channels at a point of [-1,1]^4. Return 0 on success. */
static int
ridge(void *user, const double x[SD_DIM], float *out)
{
  long *calls = user;
  ++*calls;
  double d = x[0] - 0.5 * x[2];
  out[0] = (float)(0.3 + 0.2 * exp(-4.0 * d * d));
  out[1] = (float)(0.5 + 0.1 * sin(2.0 * x[1] + x[3]));
  return 0;
}

int
main(void)
{
  if (sd_dim() != SD_DIM) {
    fprintf(stderr, "embed: libsd was built for %d dimensions, this program for %d\n", sd_dim(),
            SD_DIM);
    return 1;
  }
  long calls = 0;
  sd_tree_params_t p;
  sd_tree_params_init(&p); /* defaults: domain [-1,1]^4, on-demand refinement, threshold 0.015 */
  p.channels = 2;
  p.sample = ridge;
  p.sample_user = &calls;
  p.threshold = 0.02;
  sd_tree_t *tree;
  char err[256];
  if (sd_tree_new(&p, &tree, err, sizeof err) != SD_OK) {
    fprintf(stderr, "embed: %s\n", err);
    return 1;
  }
  /* a raster over a 2D sheet of the 4D domain: consecutive points are neighbours */
  sd_tree_cursor_t cursor;
  sd_tree_cursor_init(&cursor);
  double max_err = 0.0;
  const int n = 316;
  for (int j = 0; j < n; j++) {
    for (int i = 0; i < n; i++) {
      double x[SD_DIM] = {-1 + 2.0 * i / (n - 1), -1 + 2.0 * j / (n - 1), 0.0, 0.0};
      x[2] = 0.5 * x[0];
      x[3] = -0.3 * x[1];
      sd_query_result_t r;
      sd_status_t st =
          sd_tree_query_cursor(tree, x, SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, &cursor, &r);
      if (st != SD_OK) {
        fprintf(stderr, "embed: query failed: %s\n", sd_status_string(st));
        sd_tree_destroy(tree);
        return 1;
      }
      float truth[2];
      long dummy = 0;
      ridge(&dummy, x, truth);
      double e = fabs(r.values[0] - truth[0]);
      if (r.answer == SD_ANSWER_INTERPOLATED && e > max_err)
        max_err = e;
    }
  }
  sd_tree_stats_t st;
  sd_tree_stats(tree, &st);
  printf("libsd %s: %d queries answered from %ld samples (%llu nodes, %zu bytes); "
         "largest error %.4f\n",
         sd_version(), n * n, calls, (unsigned long long)st.nodes, st.bytes, max_err);
  sd_tree_destroy(tree);
  /* succeed when the tree saved most of the evaluations and stayed close to the function */
  return max_err < 0.05 && calls < n * n / 3 ? 0 : 1;
}
