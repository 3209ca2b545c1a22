/* raymap.c: the two-plane parameterisation of lines through the media box (see raymap.h). */
#include "raymap.h"

#include <math.h>

static void
to_arr(sdr_vec3_t v, double a[3])
{
  a[0] = v.x, a[1] = v.y, a[2] = v.z;
}

static sdr_vec3_t
from_arr(const double a[3])
{
  sdr_vec3_t v;
  v.x = a[0], v.y = a[1], v.z = a[2];
  return v;
}

int
sdr_raymap_init(sdr_raymap_t *m, sdr_vec3_t box_min, sdr_vec3_t box_max)
{
  int k, c;
  to_arr(box_min, m->lo);
  to_arr(box_max, m->hi);
  for (k = 0; k < 3; k++)
    if (!isfinite(m->lo[k]) || !isfinite(m->hi[k]) || !(m->lo[k] < m->hi[k]))
      return -1;
  for (c = 0; c < SDR_RAYMAP_CLASSES; c++) {
    int ax = c / 2, i;
    double ext = m->hi[ax] - m->lo[ax];
    m->front[c] = c % 2 == 0 ? m->lo[ax] : m->hi[ax];
    m->back[c] = c % 2 == 0 ? m->hi[ax] : m->lo[ax];
    for (i = 0; i < 2; i++) {
      int j = (ax + 1 + i) % 3;
      m->dom_lo[c][i] = m->dom_lo[c][2 + i] = m->lo[j] - ext;
      m->dom_hi[c][i] = m->dom_hi[c][2 + i] = m->hi[j] + ext;
    }
  }
  return 0;
}

int
sdr_raymap_class(sdr_vec3_t d)
{
  double a[3];
  int k = 0;
  to_arr(d, a);
  if (fabs(a[1]) > fabs(a[k]))
    k = 1;
  if (fabs(a[2]) > fabs(a[k]))
    k = 2;
  return 2 * k + (a[k] < 0.0);
}

/* The planes of class c: front (entered first) and back coordinates along its axis. */
static void
planes(const sdr_raymap_t *m, int c, double *front, double *back)
{
  *front = m->front[c];
  *back = m->back[c];
}

int
sdr_raymap_eye_plane(sdr_raymap_t *m, int cls, const double eye[3], double slab)
{
  const int ax = cls / 2;
  int i;
  if (cls < 0 || cls >= SDR_RAYMAP_CLASSES || !(slab > 0.0) || !isfinite(slab) ||
      !isfinite(eye[ax]) || eye[ax] == m->back[cls])
    return -1;
  /* The eye must not sit on a face of the mesh: the faces of the simplices lie in planes where
   * s, t, s + t or s - t is a dyadic fraction of the domain, and a sheet of eye rays lying in
   * one would be counted by the simplices on both sides and interpolated from one face. So it
   * sits at sqrt(2) - 1 and sqrt(3) - 1 of the slab: neither they nor their sum or difference
   * (1.146, 0.318) is near a dyadic fraction of the coarse levels. */
  static const double at[2] = {0.414213562373095, 0.732050807568877};
  m->front[cls] = eye[ax];
  for (i = 0; i < 2; i++) {
    const double e = eye[(ax + 1 + i) % 3];
    m->dom_lo[cls][i] = e - 2.0 * slab * at[i];
    m->dom_hi[cls][i] = e + 2.0 * slab * (1.0 - at[i]);
  }
  return 0;
}

int
sdr_raymap_point(const sdr_raymap_t *m, sdr_vec3_t o, sdr_vec3_t d, int *cls, double x[4])
{
  double oo[3], dd[3], pf, pb;
  int c, ax, i;
  to_arr(o, oo);
  to_arr(d, dd);
  for (i = 0; i < 3; i++)
    if (!isfinite(oo[i]) || !isfinite(dd[i]))
      return -1;
  if (dd[0] == 0.0 && dd[1] == 0.0 && dd[2] == 0.0)
    return -1;
  c = sdr_raymap_class(d);
  ax = c / 2;
  planes(m, c, &pf, &pb);
  for (i = 0; i < 2; i++) {
    int j = (ax + 1 + i) % 3;
    double slope = dd[j] / dd[ax];
    x[i] = oo[j] + (pf - oo[ax]) * slope;
    x[2 + i] = oo[j] + (pb - oo[ax]) * slope;
  }
  *cls = c;
  return 0;
}

void
sdr_raymap_line(const sdr_raymap_t *m, int cls, const double x[4], sdr_vec3_t *front,
                sdr_vec3_t *back)
{
  double f[3], b[3], pf, pb;
  int ax = cls / 2, i;
  planes(m, cls, &pf, &pb);
  f[ax] = pf;
  b[ax] = pb;
  for (i = 0; i < 2; i++) {
    int j = (ax + 1 + i) % 3;
    f[j] = x[i];
    b[j] = x[2 + i];
  }
  *front = from_arr(f);
  *back = from_arr(b);
}

int
sdr_box_clip(const double lo[3], const double hi[3], const double o[3], const double d[3],
             double *t0, double *t1)
{
  int k;
  for (k = 0; k < 3; k++) {
    double ta, tb;
    if (d[k] == 0.0) {
      if (o[k] < lo[k] || o[k] > hi[k])
        return 0;
      continue;
    }
    ta = (lo[k] - o[k]) / d[k];
    tb = (hi[k] - o[k]) / d[k];
    if (ta > tb) {
      double t = ta;
      ta = tb;
      tb = t;
    }
    if (ta > *t0)
      *t0 = ta;
    if (tb < *t1)
      *t1 = tb;
  }
  return *t0 < *t1;
}

int
sdr_raymap_segment(const sdr_raymap_t *m, int cls, const double x[4], sdr_vec3_t *a, sdr_vec3_t *b)
{
  sdr_vec3_t fv, bv;
  double f[3], e[3], d[3], t0 = -HUGE_VAL, t1 = HUGE_VAL, p[3], q[3];
  int k;
  sdr_raymap_line(m, cls, x, &fv, &bv);
  to_arr(fv, f);
  to_arr(bv, e);
  for (k = 0; k < 3; k++)
    d[k] = e[k] - f[k];
  if (!sdr_box_clip(m->lo, m->hi, f, d, &t0, &t1))
    return 0;
  for (k = 0; k < 3; k++) {
    /* on the faces exactly: the clip must not leave a 1-ulp sliver outside the box */
    p[k] = fmin(fmax(f[k] + t0 * d[k], m->lo[k]), m->hi[k]);
    q[k] = fmin(fmax(f[k] + t1 * d[k], m->lo[k]), m->hi[k]);
  }
  *a = from_arr(p);
  *b = from_arr(q);
  return 1;
}

const char *
sdr_raymap_class_name(int cls)
{
  static const char *const names[SDR_RAYMAP_CLASSES] = {"+X", "-X", "+Y", "-Y", "+Z", "-Z"};
  return cls >= 0 && cls < SDR_RAYMAP_CLASSES ? names[cls] : "?";
}
