/* footprint.c: eye rays per simplex of line space (see footprint.h). */
#include "footprint.h"

#include <math.h>
#include <string.h>

#define MAX_POLY 32

/* The slopes w whose ray from eye e meets the box of m, as the half-planes of the convex hull of
 * the slopes of the box's corners ahead of the eye (a central projection of a convex body is the
 * hull of its vertices' projections). With the eye inside or on the box every ray meets it:
 * n_sil 0. With no corner ahead, none does: one half-plane that nothing satisfies. */
static void
silhouette(sdr_footprint_t *f, const sdr_raymap_t *m, const double e[3], int k, int j0, int j1,
           double sigma)
{
  double p[8][2], h[9][2];
  int n = 0, i, lo, hn = 0;
  const double ext = m->hi[k] - m->lo[k];
  f->n_sil = 0;
  if (e[0] >= m->lo[0] && e[0] <= m->hi[0] && e[1] >= m->lo[1] && e[1] <= m->hi[1] &&
      e[2] >= m->lo[2] && e[2] <= m->hi[2])
    return;
  for (i = 0; i < 8; i++) {
    const double c[3] = {i & 1 ? m->hi[0] : m->lo[0], i & 2 ? m->hi[1] : m->lo[1],
                         i & 4 ? m->hi[2] : m->lo[2]};
    /* the part of the box ahead of the eye along the class's direction: a corner behind the
     * eye's plane is moved onto a plane just ahead of it (its slopes are then very large, and
     * the class's |w| <= 1 clips them) */
    double tau = sigma * (c[k] - e[k]);
    if (tau < 1e-6 * ext)
      tau = 1e-6 * ext;
    p[n][0] = sigma * (c[j0] - e[j0]) / tau;
    p[n][1] = sigma * (c[j1] - e[j1]) / tau;
    n++;
  }
  /* the hull (monotone chain, counter-clockwise) */
  for (i = 1; i < n; i++) {
    double t0 = p[i][0], t1 = p[i][1];
    int j = i - 1;
    while (j >= 0 && (p[j][0] > t0 || (p[j][0] == t0 && p[j][1] > t1))) {
      p[j + 1][0] = p[j][0], p[j + 1][1] = p[j][1];
      j--;
    }
    p[j + 1][0] = t0, p[j + 1][1] = t1;
  }
  for (lo = 0; lo < 2; lo++) {
    const int start = hn;
    for (i = 0; i < n; i++) {
      const double *q = p[lo ? n - 1 - i : i];
      while (hn >= start + 2 && (h[hn - 1][0] - h[hn - 2][0]) * (q[1] - h[hn - 2][1]) -
                                        (h[hn - 1][1] - h[hn - 2][1]) * (q[0] - h[hn - 2][0]) <=
                                    0.0)
        hn--;
      h[hn][0] = q[0], h[hn][1] = q[1];
      hn++;
    }
    hn--; /* the last point starts the other chain */
  }
  if (hn < 3) {
    f->n_sil = 1; /* degenerate: no ray meets the box with any area */
    f->sil[0][0] = -1.0, f->sil[0][1] = 0.0, f->sil[0][2] = 0.0;
    return;
  }
  for (i = 0; i < hn && i < 8; i++) {
    const double *a = h[i], *b = h[(i + 1) % hn];
    /* left of a -> b: (b - a) x (w - a) >= 0 */
    f->sil[i][1] = -(b[1] - a[1]);
    f->sil[i][2] = b[0] - a[0];
    f->sil[i][0] = -(f->sil[i][1] * a[0] + f->sil[i][2] * a[1]);
  }
  f->n_sil = hn < 8 ? hn : 8;
}

void
sdr_footprint_init(sdr_footprint_t *f, const sdr_camera_rays_t *c, const sdr_raymap_t *m, int cls)
{
  const int k = cls / 2, j0 = (k + 1) % 3, j1 = (k + 2) % 3;
  const double sigma = cls % 2 ? -1.0 : 1.0;
  const double e[3] = {c->eye.x, c->eye.y, c->eye.z};
  const double b[3][3] = {{c->right.x, c->up.x, c->dir.x},
                          {c->right.y, c->up.y, c->dir.y},
                          {c->right.z, c->up.z, c->dir.z}};
  double inv[3][3], det, pf, pb;
  int i, j;
  memset(f, 0, sizeof *f);
  if (cls < 0 || cls >= SDR_RAYMAP_CLASSES || !(c->rays > 0.0))
    return;
  det = b[0][0] * (b[1][1] * b[2][2] - b[1][2] * b[2][1]) -
        b[0][1] * (b[1][0] * b[2][2] - b[1][2] * b[2][0]) +
        b[0][2] * (b[1][0] * b[2][1] - b[1][1] * b[2][0]);
  if (!(fabs(det) > 1e-300) || !isfinite(det))
    return;
  for (i = 0; i < 3; i++)
    for (j = 0; j < 3; j++) {
      /* the adjugate: cofactor of b[j][i] */
      const int r0 = (j + 1) % 3, r1 = (j + 2) % 3, c0 = (i + 1) % 3, c1 = (i + 2) % 3;
      inv[i][j] = (b[r0][c0] * b[r1][c1] - b[r0][c1] * b[r1][c0]) / det;
    }
  pf = m->front[cls];
  pb = m->back[cls];
  f->df = pf - e[k];
  f->db = pb - e[k];
  f->x0[0] = f->x0[2] = e[j0];
  f->x0[1] = f->x0[3] = e[j1];
  /* direction of slope w: sigma (e_k + w0 e_j0 + w1 e_j1); its image coordinates inv * d */
  for (i = 0; i < 3; i++) {
    f->q0[i] = sigma * inv[i][k];
    f->q[i][0] = sigma * inv[i][j0];
    f->q[i][1] = sigma * inv[i][j1];
  }
  f->density = c->rays;
  f->valid = 1;
  silhouette(f, m, e, k, j0, j1, sigma);
}

/* Solve the 4x4 system a x = r for 3 right-hand sides at once (partial pivoting). 0 if
 * singular. */
static int
solve4(double a[4][7])
{
  int col, row, k;
  for (col = 0; col < 4; col++) {
    int p = col;
    for (row = col + 1; row < 4; row++)
      if (fabs(a[row][col]) > fabs(a[p][col]))
        p = row;
    if (!(fabs(a[p][col]) > 1e-300))
      return 0;
    if (p != col)
      for (k = 0; k < 7; k++) {
        double t = a[p][k];
        a[p][k] = a[col][k];
        a[col][k] = t;
      }
    for (row = 0; row < 4; row++) {
      double g;
      if (row == col)
        continue;
      g = a[row][col] / a[col][col];
      for (k = col; k < 7; k++)
        a[row][k] -= g * a[col][k];
    }
  }
  for (row = 0; row < 4; row++)
    for (k = 4; k < 7; k++)
      a[row][k] /= a[row][row];
  return 1;
}

/* Keep the part of polygon p (n vertices) where h0 + h1 w0 + h2 w1 >= 0; returns the new count. */
static int
clip(double p[][2], int n, const double h[3])
{
  double out[MAX_POLY][2];
  int i, m = 0;
  for (i = 0; i < n && m < MAX_POLY - 1; i++) {
    const double *a = p[i], *b = p[(i + 1) % n];
    const double fa = h[0] + h[1] * a[0] + h[2] * a[1], fb = h[0] + h[1] * b[0] + h[2] * b[1];
    if (fa >= 0.0) {
      out[m][0] = a[0], out[m][1] = a[1];
      m++;
    }
    if ((fa >= 0.0) != (fb >= 0.0)) {
      const double t = fa / (fa - fb);
      out[m][0] = a[0] + t * (b[0] - a[0]);
      out[m][1] = a[1] + t * (b[1] - a[1]);
      m++;
    }
  }
  memcpy(p, out, (size_t)m * sizeof out[0]);
  return m;
}

double
sdr_footprint_rays(const sdr_footprint_t *f, const double v[5][4])
{
  double a[4][7], h[3], poly[MAX_POLY][2], area = 0.0;
  int i, j, n = 4;
  if (!f->valid)
    return 0.0;
  for (i = 0; i < 4; i++) {
    for (j = 0; j < 4; j++)
      a[i][j] = v[j + 1][i] - v[0][i];
    a[i][4] = f->x0[i] - v[0][i];
    a[i][5] = i == 0 ? f->df : i == 2 ? f->db : 0.0;
    a[i][6] = i == 1 ? f->df : i == 3 ? f->db : 0.0;
  }
  if (!solve4(a))
    return 0.0;
  /* the class's slopes: |w| <= 1 in both axes */
  poly[0][0] = -1, poly[0][1] = -1;
  poly[1][0] = 1, poly[1][1] = -1;
  poly[2][0] = 1, poly[2][1] = 1;
  poly[3][0] = -1, poly[3][1] = 1;
  /* barycentrics 1..4 are the solution's rows, barycentric 0 is one minus their sum */
  h[0] = 1.0, h[1] = 0.0, h[2] = 0.0;
  for (i = 0; i < 4 && n > 0; i++) {
    const double g[3] = {a[i][4], a[i][5], a[i][6]};
    n = clip(poly, n, g);
    h[0] -= a[i][4], h[1] -= a[i][5], h[2] -= a[i][6];
  }
  if (n > 0)
    n = clip(poly, n, h);
  /* the rays that meet the box */
  for (i = 0; i < f->n_sil && n > 0; i++)
    n = clip(poly, n, f->sil[i]);
  /* the frustum: tau >= 0, -tau/2 <= u tau <= tau/2, the same for v */
  for (i = 0; i < 5 && n > 0; i++) {
    const int ax = i == 0 ? -1 : (i - 1) / 2;
    const double s = i == 0 ? 0.0 : (i % 2 ? 1.0 : -1.0);
    double g[3];
    for (j = 0; j < 3; j++) {
      const double z = j == 0 ? f->q0[2] : f->q[2][j - 1];
      const double c = ax < 0 ? 0.0 : j == 0 ? f->q0[ax] : f->q[ax][j - 1];
      g[j] = (ax < 0 ? z : 0.5 * z) + s * c;
    }
    n = clip(poly, n, g);
  }
  if (n < 3)
    return 0.0;
  for (i = 0; i < n; i++) {
    const double *p = poly[i], *q = poly[(i + 1) % n];
    const double zp = f->q0[2] + f->q[2][0] * p[0] + f->q[2][1] * p[1];
    const double zq = f->q0[2] + f->q[2][0] * q[0] + f->q[2][1] * q[1];
    double up, vp, uq, vq;
    if (!(zp > 0.0) || !(zq > 0.0))
      return 0.0;
    up = (f->q0[0] + f->q[0][0] * p[0] + f->q[0][1] * p[1]) / zp;
    vp = (f->q0[1] + f->q[1][0] * p[0] + f->q[1][1] * p[1]) / zp;
    uq = (f->q0[0] + f->q[0][0] * q[0] + f->q[0][1] * q[1]) / zq;
    vq = (f->q0[1] + f->q[1][0] * q[0] + f->q[1][1] * q[1]) / zq;
    area += up * vq - uq * vp;
  }
  return 0.5 * fabs(area) * f->density;
}
