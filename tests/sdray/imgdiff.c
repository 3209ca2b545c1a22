/* imgdiff.c: the difference of two images as 8-bit sRGB values, for the POV-Ray comparisons
 * (make bench-pov, tests/sdray/test_pov.sh).
 *
 *   imgdiff A.png B.png   prints "mad_r mad_g mad_b mad psnr max": the mean absolute difference
 *                         per channel and over all channels, in 8-bit sRGB levels (0..255), the
 *                         PSNR in dB (99 for identical images) and the largest difference.
 * Exit 0, or 1 with "imgdiff: error: ..." (unreadable file, different sizes).
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "image.h"

int main(int argc, char **argv)
{
  sdr_image_t a = {0, 0, NULL}, b = {0, 0, NULL};
  char err[512];
  double sum[3] = {0, 0, 0}, sq = 0.0, mse;
  long maxd = 0;
  size_t i, n;
  int c, rc = 1;
  if (argc != 3) {
    fprintf(stderr, "usage: imgdiff A.png B.png\n");
    return 2;
  }
  if (sdr_image_read(argv[1], &a, err, sizeof err) != 0 ||
      sdr_image_read(argv[2], &b, err, sizeof err) != 0) {
    fprintf(stderr, "imgdiff: error: %s\n", err);
    goto done;
  }
  if (a.width != b.width || a.height != b.height) {
    fprintf(stderr, "imgdiff: error: %s is %dx%d, %s is %dx%d\n", argv[1], a.width, a.height,
            argv[2], b.width, b.height);
    goto done;
  }
  n = (size_t)a.width * a.height;
  for (i = 0; i < n; i++)
    for (c = 0; c < 3; c++) {
      /* back to the 8-bit levels the files hold (the readers decode sRGB to linear) */
      long va = lround(255.0 * sdr_srgb_encode(a.rgba[4 * i + c]));
      long vb = lround(255.0 * sdr_srgb_encode(b.rgba[4 * i + c]));
      long d = labs(va - vb);
      sum[c] += (double)d;
      sq += (double)(d * d);
      if (d > maxd) maxd = d;
    }
  mse = sq / (3.0 * n);
  printf("%.4f %.4f %.4f %.4f %.2f %ld\n", sum[0] / n, sum[1] / n, sum[2] / n,
         (sum[0] + sum[1] + sum[2]) / (3.0 * n), mse > 0.0 ? 10.0 * log10(255.0 * 255.0 / mse) : 99.0,
         maxd);
  rc = 0;
done:
  sdr_image_free(&a);
  sdr_image_free(&b);
  return rc;
}
