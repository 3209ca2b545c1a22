/* gen_camera.c: a test helper that writes a tree dump and its pixel map, as sdray --dump does,
 * from a made-up camera over an analytic smoke front, with regions of every kind of pixel.
 *
 *   gen_camera MODE W H OUT.dump [noerr]   writes OUT.dump and OUT.dump.pixels
 *
 * MODE is compatible, none or on-demand. Pixel (x, y) casts 3 x 3 rays; ray (a, b) in [0,1]^2 of
 * the image is the line space point (s, t, u, v) = (-0.9 + 1.8 a, 0.9 - 1.8 b, 1 + 0.8 s, 0.4 t)
 * (a pinhole: the back-plane point is an affine function of the front-plane point) in the
 * domain [-1,1]^2 x [0,2] x [-0.5,0.5] of tests/sdinspect/gen_tree.c. By the pixel's place:
 *   x < W/8                          no media (no tree, no class)
 *   y < H/6 and x >= W/2             answered by another tree (class 1, made-up keys)
 *   y >= 3H/4, W/8 <= x < W/4        eye inside (marched)
 *   y >= 3H/4, W/4 <= x < 3W/8       clipped (marched)
 *   elsewhere                        queried in the tree (refine + interpolate), in row order:
 *                                    interpolated or depth stop, errors against the function
 * The map records class 0 as the dumped tree's, and errors unless noerr is given (as sdray
 * without --compare). Then the figures sdinspect --camera must
 * print are computed here, from the tree in memory (not from the files), and printed as
 *   expect kinds INTERPOLATED DEPTH_STOP NOT_FINAL EYE_INSIDE CLIPPED NO_MEDIA OTHER_TREE
 *   expect leaves N
 *   expect cracked ANY HANGING BISECTED NOW
 *   expect rays INTERPOLATED HANGING MARCHED
 *   expect error KNOWN MEAN MAX
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "gen_common.h"
#include "pixmap.h"
#include "sd/sd.h"
#include "sd/sd_nodes.h"
#include "sd/sd_verts.h"

static int
sample(void *user, const double x[SD_DIM], float *out)
{
  (void)user;
  gen_front(x, out);
  return 0;
}

static int
cmp_key(const void *a, const void *b)
{
  uint64_t x = *(const uint64_t *)a, y = *(const uint64_t *)b;
  return x < y ? -1 : x > y;
}

enum { K_NOMEDIA, K_OTHER, K_EYE, K_CLIP, K_TREE };

static int
region(int x, int y, int w, int h)
{
  if (8 * x < w)
    return K_NOMEDIA;
  if (6 * y < h && 2 * x >= w)
    return K_OTHER;
  if (4 * y >= 3 * h && 4 * x < w)
    return K_EYE;
  if (4 * y >= 3 * h && 8 * x < 3 * w)
    return K_CLIP;
  return K_TREE;
}

int
main(int argc, char **argv)
{
  const int errors = argc != 6;
  if ((argc != 5 && argc != 6) || (argc == 6 && strcmp(argv[5], "noerr") != 0)) {
    fprintf(stderr, "usage: gen_camera compatible|none|on-demand W H OUT.dump [noerr]\n");
    return 2;
  }
  sd_tree_params_t p;
  sd_tree_params_init(&p);
  if (gen_setup(&p, argv[1], "gen_camera") != 0)
    return 2;
  int w = atoi(argv[2]), h = atoi(argv[3]);
  p.sample = sample;
  p.threshold = 0.06;
  p.max_depth = 14; /* low enough that the front's leaves stop at it: depth-stop pixels */
  char err[512];
  sd_tree_t *t;
  if (sd_tree_new(&p, &t, err, sizeof err) != SD_OK) {
    fprintf(stderr, "gen_camera: error: %s\n", err);
    return 1;
  }
  sdr_pixmap_t m;
  if (sdr_pixmap_init(&m, (uint32_t)(w > 0 ? w : 0), (uint32_t)(h > 0 ? h : 0), 9, err,
                      sizeof err) != 0) {
    fprintf(stderr, "gen_camera: error: %s\n", err);
    return 1;
  }
  m.dump_class = 0;
  m.flags = errors ? SDR_PIXMAP_ERRORS : 0;
  /* what sdinspect must find, kept independently of the map's records */
  uint64_t kinds[7] = {0}, rays_i = 0, rays_h = 0, rays_m = 0;
  uint64_t *centre = calloc((size_t)w * h, sizeof *centre); /* tree pixels' leaves, else MAX */
  int *hang = calloc((size_t)w * h, sizeof *hang);
  float *perr = calloc((size_t)w * h, sizeof *perr);
  if (!centre || !hang || !perr)
    return 1;
  for (int y = 0; y < h; y++)
    for (int x = 0; x < w; x++) {
      size_t i = (size_t)y * w + x;
      int reg = region(x, y, w, h);
      centre[i] = UINT64_MAX;
      perr[i] = NAN;
      for (int r = 0; r < 9; r++) {
        double a = (x + (r % 3 + 0.5) / 3.0) / w, b = (y + (r / 3 + 0.5) / 3.0) / h;
        double q[SD_DIM] = {-0.9 + 1.8 * a, 0.9 - 1.8 * b, 0, 0};
        q[2] = 1.0 + 0.8 * q[0], q[3] = 0.4 * q[1];
        if (reg == K_NOMEDIA) {
          sdr_pixmap_note(&m, x, y, r, SDR_RAY_NO_MEDIA, UINT64_MAX, -1, 0, 0, NAN, NAN);
        } else if (reg == K_OTHER) {
          sdr_pixmap_note(&m, x, y, r, SDR_RAY_INTERPOLATED, 0x5000u + (uint64_t)x, 1, 7, 0,
                          NAN, NAN);
          rays_i++;
        } else if (reg == K_EYE || reg == K_CLIP) {
          sdr_pixmap_note(&m, x, y, r, reg == K_EYE ? SDR_RAY_EYE_INSIDE : SDR_RAY_CLIPPED,
                          UINT64_MAX, 0, 0, 0, NAN, NAN);
          rays_m++;
        } else {
          sd_query_result_t res;
          if (sd_tree_query(t, q, SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, &res) != SD_OK) {
            fprintf(stderr, "gen_camera: error: query failed\n");
            return 1;
          }
          uint64_t key = sd_simplex_key(&res.leaf);
          if (res.answer == SD_ANSWER_INTERPOLATED) {
            float truth[2];
            gen_front(q, truth);
            float ec = errors ? (float)fabs(res.values[0] - truth[0]) : NAN;
            float eo = errors ? (float)fabs(res.values[1] - truth[1]) : NAN;
            sdr_pixmap_note(&m, x, y, r, SDR_RAY_INTERPOLATED, key, 0, res.leaf.level,
                            res.hanging, ec, eo);
            rays_i++;
            rays_h += res.hanging != 0;
            hang[i] |= res.hanging != 0;
            if (errors && !(perr[i] >= ec))
              perr[i] = ec;
          } else {
            sdr_pixmap_note(&m, x, y, r, SDR_RAY_DEPTH_STOP, key, 0, res.leaf.level, 0, NAN,
                            NAN);
            rays_m++;
          }
          if (r == 4) {
            centre[i] = key;
            kinds[res.answer == SD_ANSWER_INTERPOLATED ? 1 : 2]++;
          }
        }
      }
      if (reg == K_NOMEDIA)
        kinds[0]++;
      else if (reg == K_OTHER)
        kinds[6]++;
      else if (reg == K_EYE)
        kinds[4]++;
      else if (reg == K_CLIP)
        kinds[5]++;
    }
  sd_tree_stats_t st;
  sd_tree_stats(t, &st);
  m.dump_nodes = st.nodes;
  m.dump_vertices = st.vertices;
  if (sd_tree_dump(t, argv[4], NULL, NULL, err, sizeof err) != SD_OK) {
    fprintf(stderr, "gen_camera: error: %s\n", err);
    return 1;
  }
  char path[4096];
  snprintf(path, sizeof path, "%s.pixels", argv[4]);
  if (sdr_pixmap_write(&m, path, err, sizeof err) != 0) {
    fprintf(stderr, "gen_camera: error: %s\n", err);
    return 1;
  }

  /* the cracks as the dump has them now, and the distinct leaves */
  uint64_t any = 0, n_hang = 0, n_bis = 0, n_now = 0, known = 0, nkeys = 0;
  double esum = 0.0, emax = 0.0;
  uint64_t *keys = malloc(((size_t)w * h + 1) * sizeof *keys);
  if (!keys)
    return 1;
  for (size_t i = 0; i < (size_t)w * h; i++) {
    int bis = 0, now = 0;
    if (centre[i] != UINT64_MAX) {
      keys[nkeys++] = centre[i];
      const sd_node_t *nd = sd_nodes_find(sd_tree_nodes(t), centre[i]);
      sd_simplex_t s;
      sd_simplex_from_key(centre[i], &s);
      /* compatible refinement bisects final leaves too (stars), at no crack */
      bis = nd && (nd->flags & SD_NODE_REFINED) && p.mode != SD_REFINE_COMPATIBLE;
      now = nd && !(nd->flags & SD_NODE_REFINED) && (nd->flags & SD_NODE_FINAL) && sd_tree_has_hanging_vertex(t, &s);
      if (isfinite(perr[i])) {
        known++;
        esum += perr[i];
        if (perr[i] > emax)
          emax = perr[i];
      }
    }
    any += hang[i] || bis || now;
    n_hang += hang[i] != 0;
    n_bis += bis;
    n_now += now;
  }
  qsort(keys, nkeys, sizeof *keys, cmp_key);
  uint64_t leaves = 0;
  for (size_t i = 0; i < nkeys; i++)
    leaves += i == 0 || keys[i] != keys[i - 1];
  printf("%s: %llu nodes, %llu leaves, max level %d; %s\n", argv[4],
         (unsigned long long)st.nodes, (unsigned long long)st.leaves, st.max_level, path);
  printf("expect kinds");
  for (int k = 1; k <= 5; k++)
    printf(" %llu", (unsigned long long)kinds[k]);
  printf(" %llu %llu\n", (unsigned long long)kinds[0], (unsigned long long)kinds[6]);
  printf("expect leaves %llu\n", (unsigned long long)leaves);
  printf("expect cracked %llu %llu %llu %llu\n", (unsigned long long)any,
         (unsigned long long)n_hang, (unsigned long long)n_bis, (unsigned long long)n_now);
  printf("expect rays %llu %llu %llu\n", (unsigned long long)rays_i, (unsigned long long)rays_h,
         (unsigned long long)rays_m);
  printf("expect error %llu %.6g %.6g\n", (unsigned long long)known,
         known ? esum / (double)known : 0.0, emax);
  free(keys);
  free(centre);
  free(hang);
  free(perr);
  sdr_pixmap_free(&m);
  sd_tree_destroy(t);
  return 0;
}
