/* cropdiff: compare two images pixel by pixel, for the shell tests of crops, frames and MPI.
 *
 *   cropdiff [--tol X] WHOLE PART
 *
 * PART may be a crop (its EXR data window or PNG oFFs says where it lies): its pixels are
 * compared with the same pixels of WHOLE. Prints "max_abs_diff D mean_abs_diff M
 * differing_pixels N pixels P part WxH+X+Y of FWxFH" (the largest and the mean difference of a
 * channel, PART's size, place and picture) and exits 0 when every channel of every pixel differs by at most X (default 0: bit-identical
 * values), 1 otherwise, 2 on an error (unreadable file, a crop outside WHOLE).
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "image.h"

int
main(int argc, char **argv)
{
  sdr_image_t a = {0, 0, NULL}, b = {0, 0, NULL};
  sdr_image_info_t ia, ib;
  char err[1024];
  double tol = 0.0, dmax = 0.0, dsum = 0.0;
  long differing = 0;
  int x, y, c, i = 1;
  if (argc > 2 && strcmp(argv[1], "--tol") == 0) {
    tol = atof(argv[2]);
    i = 3;
  }
  if (argc - i != 2) {
    fprintf(stderr, "usage: cropdiff [--tol X] WHOLE PART\n");
    return 2;
  }
  if (sdr_image_read_info(argv[i], &a, &ia, err, sizeof err) != 0 ||
      sdr_image_read_info(argv[i + 1], &b, &ib, err, sizeof err) != 0) {
    fprintf(stderr, "cropdiff: %s\n", err);
    return 2;
  }
  if (ib.x0 < 0 || ib.y0 < 0 || ib.x0 + b.width > a.width || ib.y0 + b.height > a.height) {
    fprintf(stderr, "cropdiff: %s (%dx%d at %d,%d) is not inside %s (%dx%d)\n", argv[i + 1], b.width,
            b.height, ib.x0, ib.y0, argv[i], a.width, a.height);
    return 2;
  }
  for (y = 0; y < b.height; y++)
    for (x = 0; x < b.width; x++) {
      const float *p = b.rgba + 4 * ((size_t)y * b.width + x);
      const float *q = a.rgba + 4 * ((size_t)(y + ib.y0) * a.width + (x + ib.x0));
      int differs = 0;
      for (c = 0; c < 4; c++) {
        double d = fabs((double)p[c] - q[c]);
        dsum += d;
        if (d > dmax)
          dmax = d;
        differs |= p[c] != q[c];
      }
      differing += differs;
    }
  printf("max_abs_diff %.9g mean_abs_diff %.9g differing_pixels %ld pixels %ld part %dx%d+%d+%d "
         "of %dx%d\n",
         dmax, dsum / (4.0 * b.width * b.height), differing, (long)b.width * b.height, b.width,
         b.height, ib.x0, ib.y0, ib.full_width, ib.full_height);
  sdr_image_free(&a);
  sdr_image_free(&b);
  return dmax <= tol ? 0 : 1;
}
