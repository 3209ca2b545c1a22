/* compare.c: for bench/scenes/run.sh and the tests: how far an interpolated render is from the
 * march in what a viewer sees, the 8-bit sRGB values of a PNG.
 *
 *   compare MARCHED INTERPOLATED [STRIP.png]
 *
 * Both images (EXR or PNG, the same size) are encoded as an 8-bit PNG would be (colour clamped
 * to [0,1], sRGB curve, rounded); the difference of a pixel is the largest of its three
 * channels' differences in those 8-bit steps. Prints one line:
 *
 *   pixels N within1 F within2 F max M over8 K mean_abs A at X,Y
 *
 * F the fractions of pixels within 1 and 2 steps, M the largest difference (first seen at pixel
 * X,Y), K the pixels beyond 8 steps, A the mean absolute channel difference in steps. With STRIP.png, also writes the
 * marched image, the interpolated one and their difference amplified 32 times (1 step = 1/8 of
 * full grey, 8 steps and more white) side by side with a 4-pixel gap, for docs/results.md.
 * Exit 0, 1 with "compare: error: ..." on stderr, 2 for usage. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "image.h"

/* The 8-bit sRGB code of linear value v, as the PNG writer makes it. */
static int srgb8(double v)
{
  double s;
  if (!(v > 0.0))
    return 0;
  if (v >= 1.0)
    return 255;
  s = v <= 0.0031308 ? 12.92 * v : 1.055 * pow(v, 1.0 / 2.4) - 0.055;
  return (int)floor(s * 255.0 + 0.5);
}

static double from_srgb8(int c)
{
  double s = c / 255.0;
  return s <= 0.04045 ? s / 12.92 : pow((s + 0.055) / 1.055, 2.4);
}

int main(int argc, char **argv)
{
  sdr_image_t a = {0, 0, NULL}, b = {0, 0, NULL}, out = {0, 0, NULL};
  char err[1024];
  long long n, within1 = 0, within2 = 0, over8 = 0;
  double sum = 0.0;
  int x, y, k, worst = 0, wx = 0, wy = 0, rc = 1, gap = 4;
  if (argc < 3 || argc > 4) {
    fprintf(stderr, "usage: compare MARCHED INTERPOLATED [STRIP.png]\n");
    return 2;
  }
  if (sdr_image_read(argv[1], &a, err, sizeof err) != 0 ||
      sdr_image_read(argv[2], &b, err, sizeof err) != 0) {
    fprintf(stderr, "compare: error: %s\n", err);
    goto done;
  }
  if (a.width != b.width || a.height != b.height) {
    fprintf(stderr, "compare: error: %s is %dx%d, %s %dx%d\n", argv[1], a.width, a.height,
            argv[2], b.width, b.height);
    goto done;
  }
  if (argc == 4 &&
      sdr_image_init(&out, 3 * a.width + 2 * gap, a.height, err, sizeof err) != 0) {
    fprintf(stderr, "compare: error: %s\n", err);
    goto done;
  }
  for (y = 0; y < a.height; y++)
    for (x = 0; x < a.width; x++) {
      const float *p = a.rgba + 4 * ((size_t)y * a.width + x);
      const float *q = b.rgba + 4 * ((size_t)y * a.width + x);
      int d = 0;
      for (k = 0; k < 3; k++) {
        int e = abs(srgb8(p[k]) - srgb8(q[k]));
        sum += e;
        if (e > d)
          d = e;
      }
      within1 += d <= 1;
      within2 += d <= 2;
      over8 += d > 8;
      if (d > worst)
        worst = d, wx = x, wy = y;
      if (out.rgba) {
        float *o = out.rgba + 4 * ((size_t)y * out.width + x);
        int w = a.width + gap;
        double g = from_srgb8(d * 32 > 255 ? 255 : d * 32);
        for (k = 0; k < 3; k++) {
          o[k] = p[k];
          o[w * 4 + k] = q[k];
          o[2 * w * 4 + k] = (float)g;
        }
        o[3] = o[w * 4 + 3] = o[2 * w * 4 + 3] = 1.0f;
      }
    }
  n = (long long)a.width * a.height;
  printf("pixels %lld within1 %.6f within2 %.6f max %d over8 %lld mean_abs %.5f at %d,%d\n", n,
         (double)within1 / n, (double)within2 / n, worst, over8, sum / (3.0 * n), wx, wy);
  if (out.rgba) {
    sdr_write_opts_t wo;
    for (y = 0; y < a.height; y++)
      for (k = 0; k < 2; k++)
        for (x = 0; x < gap; x++) {
          float *o = out.rgba + 4 * ((size_t)y * out.width + (k + 1) * a.width + k * gap + x);
          o[0] = o[1] = o[2] = o[3] = 1.0f;
        }
    sdr_write_opts_init(&wo);
    wo.format = SDR_FORMAT_PNG;
    wo.png_alpha = 0;
    if (sdr_image_write(&out, &wo, argv[3], err, sizeof err) != 0) {
      fprintf(stderr, "compare: error: %s\n", err);
      goto done;
    }
  }
  rc = 0;
done:
  sdr_image_free(&a);
  sdr_image_free(&b);
  sdr_image_free(&out);
  return rc;
}
