/* label.c: write labels into a picture of panels side by side, so that the picture says what
 * each panel is wherever it is shown (bench/paper/run.sh and bench/fig2/run.sh label theirs).
 *
 *   label IN.png OUT.png "LEFT|MIDDLE|RIGHT" ["CAPTION"]
 *
 * Adds a dark strip above the picture with one label centred over each of the equal-width
 * columns (as many columns as labels), and, with CAPTION, a strip below it with the caption.
 * The text is a 5x7 dot-matrix font (with descenders), scaled to the panel width. The pixels of the picture are
 * copied unchanged (read and written through sdray's PNG code: 8-bit sRGB round trips exactly).
 * IN and OUT may be the same file. Exit 0, 1 with "label: error: ..." on stderr, 2 for a bad
 * command line. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "font5x7.h"
#include "image.h"

#define MAX_LABELS 8

/* Draw text with its left end at x and its top at y, s pixels a dot, in grey level v. */
static void draw_text(sdr_image_t *im, const char *text, int x, int y, int s, float v)
{
  for (const char *c = text; *c; c++, x += 6 * s) {
    int ch = (unsigned char)*c;
    if (ch < 32 || ch > 126)
      ch = '?';
    for (int col = 0; col < 5; col++)
      for (int row = 0; row < 8; row++) {
        if (!(font5x7[ch - 32][col] >> row & 1))
          continue;
        for (int dy = 0; dy < s; dy++)
          for (int dx = 0; dx < s; dx++) {
            int px = x + col * s + dx, py = y + row * s + dy;
            if (px < 0 || py < 0 || px >= im->width || py >= im->height)
              continue;
            float *p = im->rgba + 4 * ((size_t)py * im->width + px);
            p[0] = p[1] = p[2] = v;
          }
      }
  }
}

static int text_width(const char *text, int s)
{
  int n = (int)strlen(text);
  return n > 0 ? (6 * n - 1) * s : 0;
}

int main(int argc, char **argv)
{
  sdr_image_t in = {0, 0, NULL}, out = {0, 0, NULL};
  sdr_write_opts_t wo;
  char err[1024], buf[1024];
  char *labels[MAX_LABELS];
  int n = 0, rc = 1;
  if (argc < 4 || argc > 5 || strlen(argv[3]) >= sizeof buf) {
    fprintf(stderr, "usage: label IN.png OUT.png \"LEFT|MIDDLE|RIGHT\" [\"CAPTION\"]\n");
    return 2;
  }
  strcpy(buf, argv[3]);
  for (char *p = buf, *bar; n < MAX_LABELS; p = bar + 1) {
    labels[n++] = p;
    if ((bar = strchr(p, '|')) == NULL)
      break;
    *bar = '\0';
  }
  if (sdr_image_read(argv[1], &in, err, sizeof err) != 0) {
    fprintf(stderr, "label: error: %s\n", err);
    return 1;
  }
  const int colw = in.width / n;
  /* dots of 1..3 pixels: the longest label fits its column with room to spare */
  int s = colw >= 700 ? 3 : colw >= 300 ? 2 : 1;
  for (int i = 0; i < n; i++)
    while (s > 1 && text_width(labels[i], s) > colw - 8)
      s--;
  const char *caption = argc > 4 ? argv[4] : NULL;
  int cs = s;
  while (caption && cs > 1 && text_width(caption, cs) > in.width - 8)
    cs--;
  const int top = 12 * s, bottom = caption ? 12 * cs : 0;
  if (sdr_image_init(&out, in.width, in.height + top + bottom, err, sizeof err) != 0) {
    fprintf(stderr, "label: error: %s\n", err);
    goto done;
  }
  for (size_t i = 0; i < (size_t)out.width * out.height; i++) {
    float *p = out.rgba + 4 * i;
    p[0] = p[1] = p[2] = 0.012f; /* a dark grey, not the black of the renders */
    p[3] = 1.0f;
  }
  for (int y = 0; y < in.height; y++)
    memcpy(out.rgba + 4 * ((size_t)(y + top) * out.width), in.rgba + 4 * ((size_t)y * in.width),
           4 * sizeof(float) * (size_t)in.width);
  for (int i = 0; i < n; i++)
    draw_text(&out, labels[i], i * colw + (colw - text_width(labels[i], s)) / 2, 2 * s, s, 1.0f);
  if (caption)
    draw_text(&out, caption, 4, top + in.height + 2 * cs, cs, 0.75f);
  sdr_write_opts_init(&wo);
  wo.format = SDR_FORMAT_PNG;
  wo.png_alpha = 0;
  wo.comment = argv[3];
  if (sdr_image_write(&out, &wo, argv[2], err, sizeof err) != 0) {
    fprintf(stderr, "label: error: %s\n", err);
    goto done;
  }
  rc = 0;
done:
  sdr_image_free(&in);
  sdr_image_free(&out);
  return rc;
}
