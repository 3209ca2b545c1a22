/* sidebyside.c: for bench/paper/run.sh: one PNG with the marched image, the interpolated one
 * and a heat map of their per-pixel difference, side by side.
 *
 *   sidebyside MARCHED INTERPOLATED OUT.png [SCALE]
 *
 * The heat map shows |mean RGB difference| / SCALE (default 0.03, the per-ray goal of the
 * maximum colour error) on a black - red - yellow - white ramp, clamped at 1. Prints the mean
 * and largest difference. Exit 0, or 1 with "sidebyside: error: ..." on stderr. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "image.h"

int main(int argc, char **argv)
{
  sdr_image_t a = {0, 0, NULL}, b = {0, 0, NULL}, out = {0, 0, NULL};
  sdr_write_opts_t wo;
  char err[1024];
  double scale = argc > 4 ? atof(argv[4]) : 0.03, sum = 0.0, max = 0.0;
  int x, y, rc = 1;
  if (argc < 4 || argc > 5 || !(scale > 0.0)) {
    fprintf(stderr, "usage: sidebyside MARCHED INTERPOLATED OUT.png [SCALE > 0]\n");
    return 2;
  }
  if (sdr_image_read(argv[1], &a, err, sizeof err) != 0 ||
      sdr_image_read(argv[2], &b, err, sizeof err) != 0) {
    fprintf(stderr, "sidebyside: error: %s\n", err);
    goto done;
  }
  if (a.width != b.width || a.height != b.height) {
    fprintf(stderr, "sidebyside: error: %s is %dx%d, %s %dx%d\n", argv[1], a.width, a.height,
            argv[2], b.width, b.height);
    goto done;
  }
  if (sdr_image_init(&out, 3 * a.width, a.height, err, sizeof err) != 0) {
    fprintf(stderr, "sidebyside: error: %s\n", err);
    goto done;
  }
  for (y = 0; y < a.height; y++)
    for (x = 0; x < a.width; x++) {
      const float *p = a.rgba + 4 * ((size_t)y * a.width + x);
      const float *q = b.rgba + 4 * ((size_t)y * a.width + x);
      float *o = out.rgba + 4 * ((size_t)y * out.width + x);
      double e = fabs((p[0] + p[1] + p[2]) / 3.0 - (q[0] + q[1] + q[2]) / 3.0), t;
      sum += e;
      if (e > max)
        max = e;
      memcpy(o, p, 4 * sizeof *o);
      memcpy(o + 4 * a.width, q, 4 * sizeof *o);
      o[3] = o[4 * a.width + 3] = 1.0f;
      t = e / scale > 1.0 ? 1.0 : e / scale;
      o += 8 * a.width;
      o[0] = (float)(t * 3.0 > 1.0 ? 1.0 : t * 3.0);
      o[1] = (float)(t * 3.0 - 1.0 < 0.0 ? 0.0 : t * 3.0 - 1.0 > 1.0 ? 1.0 : t * 3.0 - 1.0);
      o[2] = (float)(t * 3.0 - 2.0 < 0.0 ? 0.0 : t * 3.0 - 2.0);
      o[3] = 1.0f;
    }
  sdr_write_opts_init(&wo);
  wo.format = SDR_FORMAT_PNG;
  wo.comment = "marched | interpolated | |difference| heat map";
  if (sdr_image_write(&out, &wo, argv[3], err, sizeof err) != 0) {
    fprintf(stderr, "sidebyside: error: %s\n", err);
    goto done;
  }
  printf("%s: pixel |colour difference| mean %.6f max %.6f (heat map scale %g)\n", argv[3],
         sum / ((double)a.width * a.height), max, scale);
  rc = 0;
done:
  sdr_image_free(&a);
  sdr_image_free(&b);
  sdr_image_free(&out);
  return rc;
}
