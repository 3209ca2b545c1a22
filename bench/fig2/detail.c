/* detail.c: for bench/fig2/run.sh: the paper's Figure 2 (c, d), enlarged details of a kd-tree
 * render, an sd-tree render and the marched image of the same view, in one PNG.
 *
 *   detail OUT.png CROP_W CROP_H KDTREE SDTREE MARCHED [kd|sd|X,Y]
 *
 * Row 1: the three whole images (kd-tree | sd-tree | marched), the detail framed in red.
 * Row 2: the detail of each, CROP_W x CROP_H pixels, enlarged by an integer factor (as large as
 *        fits under its whole image) with nearest-neighbour, so blocks stay blocks.
 * Row 3: heat maps of the detail's |mean RGB difference| against the marched image (kd-tree,
 *        sd-tree), black - red - yellow - white at 0.03 and above; the third panel black.
 * The detail is where the kd-tree's error (kd, the default) or the sd-tree's (sd) summed over
 * the window is largest (windows on a grid of a quarter of the crop), or at pixel X,Y. Prints
 * the detail's place and both renders' mean and largest |colour difference| in it. Exit 0, or
 * 1 with "detail: error: ..." on stderr (2 for bad arguments). */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "image.h"

#define GAP 4 /* pixels between panels, grey */

static double colour(const sdr_image_t *im, int x, int y)
{
  const float *p = im->rgba + 4 * ((size_t)y * im->width + x);
  return (p[0] + p[1] + p[2]) / 3.0;
}

static double diff(const sdr_image_t *a, const sdr_image_t *m, int x, int y)
{
  return fabs(colour(a, x, y) - colour(m, x, y));
}

static void put(sdr_image_t *out, int x, int y, float r, float g, float b)
{
  float *o;
  if (x < 0 || y < 0 || x >= out->width || y >= out->height)
    return;
  o = out->rgba + 4 * ((size_t)y * out->width + x);
  o[0] = r, o[1] = g, o[2] = b, o[3] = 1.0f;
}

/* the heat ramp of bench/paper/sidebyside.c: t in [0, 1] */
static void heat(double t, float *r, float *g, float *b)
{
  t = t > 1.0 ? 1.0 : t < 0.0 ? 0.0 : t;
  *r = (float)(t * 3.0 > 1.0 ? 1.0 : t * 3.0);
  *g = (float)(t * 3.0 - 1.0 < 0.0 ? 0.0 : t * 3.0 - 1.0 > 1.0 ? 1.0 : t * 3.0 - 1.0);
  *b = (float)(t * 3.0 - 2.0 < 0.0 ? 0.0 : t * 3.0 - 2.0);
}

/* The window of cw x ch whose summed error of a against m is largest. */
static void worst_window(const sdr_image_t *a, const sdr_image_t *m, int cw, int ch, int *bx,
                         int *by)
{
  int step = (cw < ch ? cw : ch) / 4, x0, y0, x, y;
  double best = -1.0;
  if (step < 1)
    step = 1;
  *bx = *by = 0;
  for (y0 = 0; y0 + ch <= m->height; y0 += step)
    for (x0 = 0; x0 + cw <= m->width; x0 += step) {
      double s = 0.0;
      for (y = y0; y < y0 + ch; y++)
        for (x = x0; x < x0 + cw; x++)
          s += diff(a, m, x, y);
      if (s > best)
        best = s, *bx = x0, *by = y0;
    }
}

int main(int argc, char **argv)
{
  sdr_image_t im[3] = {{0, 0, NULL}, {0, 0, NULL}, {0, 0, NULL}}, out = {0, 0, NULL};
  static const char *const names[3] = {"kd-tree", "sd-tree", "marched"};
  sdr_write_opts_t wo;
  char err[1024], *end;
  int cw, ch, cx = 0, cy = 0, w, h, scale, i, x, y, rc = 1, row2, row3;
  if (argc < 7 || argc > 8) {
    fprintf(stderr, "usage: detail OUT.png CROP_W CROP_H KDTREE SDTREE MARCHED [kd|sd|X,Y]\n");
    return 2;
  }
  cw = (int)strtol(argv[2], &end, 10);
  ch = *end ? 0 : (int)strtol(argv[3], &end, 10);
  if (*end || cw < 1 || ch < 1) {
    fprintf(stderr, "detail: error: CROP_W and CROP_H must be positive integers\n");
    return 2;
  }
  for (i = 0; i < 3; i++)
    if (sdr_image_read(argv[4 + i], &im[i], err, sizeof err) != 0) {
      fprintf(stderr, "detail: error: %s\n", err);
      goto done;
    }
  w = im[2].width, h = im[2].height;
  for (i = 0; i < 2; i++)
    if (im[i].width != w || im[i].height != h) {
      fprintf(stderr, "detail: error: %s is %dx%d, %s %dx%d\n", argv[4 + i], im[i].width,
              im[i].height, argv[6], w, h);
      goto done;
    }
  if (cw > w || ch > h) {
    fprintf(stderr, "detail: error: the detail %dx%d is larger than the images %dx%d\n", cw, ch,
            w, h);
    goto done;
  }
  if (argc < 8 || strcmp(argv[7], "kd") == 0) {
    worst_window(&im[0], &im[2], cw, ch, &cx, &cy);
  } else if (strcmp(argv[7], "sd") == 0) {
    worst_window(&im[1], &im[2], cw, ch, &cx, &cy);
  } else if (sscanf(argv[7], "%d,%d", &cx, &cy) != 2 || cx < 0 || cy < 0 || cx + cw > w ||
             cy + ch > h) {
    fprintf(stderr, "detail: error: the detail at '%s' is not inside the images\n", argv[7]);
    rc = 2;
    goto done;
  }
  scale = w / cw < h / ch ? w / cw : h / ch;
  if (scale < 1)
    scale = 1;
  row2 = h + GAP;
  row3 = row2 + ch * scale + GAP;
  if (sdr_image_init(&out, 3 * w + 2 * GAP, row3 + ch * scale, err, sizeof err) != 0) {
    fprintf(stderr, "detail: error: %s\n", err);
    goto done;
  }
  for (y = 0; y < out.height; y++)
    for (x = 0; x < out.width; x++)
      put(&out, x, y, 0.5f, 0.5f, 0.5f);
  for (i = 0; i < 3; i++) {
    const sdr_image_t *a = &im[i];
    int ox = i * (w + GAP);
    double sum = 0.0, max = 0.0;
    for (y = 0; y < h; y++)
      for (x = 0; x < w; x++) {
        const float *p = a->rgba + 4 * ((size_t)y * w + x);
        put(&out, ox + x, y, p[0], p[1], p[2]);
      }
    for (x = -1; x <= cw; x++) { /* the red frame, just outside the detail */
      put(&out, ox + cx + x, cy - 1, 1, 0, 0);
      put(&out, ox + cx + x, cy + ch, 1, 0, 0);
    }
    for (y = -1; y <= ch; y++) {
      put(&out, ox + cx - 1, cy + y, 1, 0, 0);
      put(&out, ox + cx + cw, cy + y, 1, 0, 0);
    }
    for (y = 0; y < ch * scale; y++)
      for (x = 0; x < cw * scale; x++) {
        int sx = cx + x / scale, sy = cy + y / scale;
        const float *p = a->rgba + 4 * ((size_t)sy * w + sx);
        float r = 0, g = 0, b = 0;
        put(&out, ox + x, row2 + y, p[0], p[1], p[2]);
        if (i < 2)
          heat(diff(a, &im[2], sx, sy) / 0.03, &r, &g, &b);
        put(&out, ox + x, row3 + y, r, g, b);
      }
    for (y = cy; y < cy + ch; y++)
      for (x = cx; x < cx + cw; x++) {
        double e = diff(a, &im[2], x, y);
        sum += e;
        if (e > max)
          max = e;
      }
    if (i < 2)
      printf("%s: detail %dx%d at %d,%d (x%d): pixel |colour difference| to marched mean %.5f "
             "max %.5f\n",
             names[i], cw, ch, cx, cy, scale, sum / ((double)cw * ch), max);
  }
  sdr_write_opts_init(&wo);
  wo.format = SDR_FORMAT_PNG;
  wo.comment = "kd-tree | sd-tree | marched; details enlarged; heat maps of |difference|";
  if (sdr_image_write(&out, &wo, argv[1], err, sizeof err) != 0) {
    fprintf(stderr, "detail: error: %s\n", err);
    goto done;
  }
  rc = 0;
done:
  for (i = 0; i < 3; i++)
    sdr_image_free(&im[i]);
  sdr_image_free(&out);
  return rc;
}
