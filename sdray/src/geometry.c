/* geometry.c: interval CSG ray queries (see geometry.h). */
#include "geometry.h"

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define MAX_DEPTH 64
#define FACE_NONE (-1) /* span end made by clipping to the query window: no surface */
#define FACE_SPHERE 6
#define FACE_PLANE 7
#define FACE_SIDE 8 /* cylinder and cone: the lateral surface */
#define FACE_BASE 9 /* cylinder and cone: the end caps */
#define FACE_CAP 10
#define FACE_TORUS 11
#define FACE_OPEN 12 /* the missing cap of an `open` cylinder or cone: no surface */
#define FACES 16     /* face codes per object */

/* A direction prepared for slab tests: components, reciprocals, and which are zero (a zero
 * component would make 0 * inf = NaN in the slab formula, so it is tested separately). */
typedef struct dir3 {
  double d[3], inv[3];
  int zero[3];
  int neg[3]; /* d[k] < 0: the slab is entered through its max side (no swap in the test) */
} dir3_t;

/* One piece of a ray inside a solid, t0 < t1; f0/f1 name the surface at each end as
 * object index * FACES + face, or FACE_NONE. */
typedef struct span {
  double t0, t1;
  long f0, f1;
} span_t;

typedef struct span_list {
  int n;
  span_t s[SDR_GEOM_MAX_SPANS];
} span_list_t;

typedef struct ray {
  double o[3];
  const dir3_t *w; /* world-space direction: wbuf, or a parallel light's own (not copied) */
  dir3_t wbuf;
  const dir3_t *dirs; /* per object: object-space direction, or NULL (compute) */
  uint64_t live;      /* with a light grid: bit i = object i may meet this ray; else ~0 */
  int masked;         /* live is meaningful (the scene has at most 64 objects) */
} ray_t;

typedef struct bbox {
  double c[2][3]; /* the min corner, then the max corner */
} bbox_t;

typedef struct light_data {
  double toward[3]; /* parallel: unit direction toward the light */
  dir3_t w;         /* parallel: the same, prepared */
  dir3_t *dirs;     /* parallel: per object, object-space direction */
  /* Parallel lights: a light buffer (Haines & Greenberg). Every shadow ray of the light is a
   * line along `toward`; projected on the plane spanned by u and v it is a single point q. A
   * grid over that plane keeps, per cell, the objects whose projected bounding box meets the
   * cell: an object outside it cannot meet any shadow ray starting in the cell, so it is
   * skipped exactly (a window far from the ray's line costs nothing). */
  double u[3], v[3];
  double lo_u, lo_v, cell_inv;
  int nu, nv;
  uint64_t *grid;   /* nu * nv masks, NULL when the scene has more than 64 objects */
  uint64_t outside; /* mask for q outside the grid: the unbounded objects */
} light_data_t;

struct sdr_geom {
  const sdr_scene_t *s;
  bbox_t *box;              /* per object, world space (infinite for planes) */
  double (*corner)[2][3];   /* per object: box corners sorted (min, max), object space */
  size_t *vis, n_vis;       /* visible roots */
  size_t *cast, n_cast;     /* shadow-casting roots */
  unsigned char *prim_diff; /* per object: a difference whose children are all primitives */
  light_data_t *light;      /* per light */
};

static void
dir_prepare(dir3_t *p, const double d[3])
{
  int k;
  for (k = 0; k < 3; k++) {
    p->d[k] = d[k];
    p->zero[k] = d[k] == 0.0;
    p->neg[k] = d[k] < 0.0;
    p->inv[k] = p->zero[k] ? 0.0 : 1.0 / d[k];
  }
}

static void
to_object_point(const sdr_object_t *ob, const double p[3], double out[3])
{
  int k;
  if (!ob->has_xform) {
    out[0] = p[0], out[1] = p[1], out[2] = p[2];
    return;
  }
  for (k = 0; k < 3; k++)
    out[k] = ob->xform.inv_m[k][0] * p[0] + ob->xform.inv_m[k][1] * p[1] +
             ob->xform.inv_m[k][2] * p[2] + ob->xform.inv_c[k];
}

static void
to_object_dir(const sdr_object_t *ob, const double d[3], double out[3])
{
  int k;
  for (k = 0; k < 3; k++)
    out[k] =
        ob->xform.inv_m[k][0] * d[0] + ob->xform.inv_m[k][1] * d[1] + ob->xform.inv_m[k][2] * d[2];
}

/* Clip [*t0, *t1] by the slab box[0] <= o + t d <= box[1] (box[0] <= box[1]) on every axis; 0 if
 * it becomes empty. The side a slab is entered through comes from the sign of d, which makes
 * the same two values as computing both and ordering them, without the unpredictable branch
 * (this is the shadow rays' innermost test). */
static inline int
clip_slabs(const double o[3], const dir3_t *d, const double box[2][3], double *t0, double *t1,
           int *ax0, int *ax1)
{
  int k;
  for (k = 0; k < 3; k++) {
    double a, b;
    if (d->zero[k]) {
      if (o[k] < box[0][k] || o[k] > box[1][k])
        return 0;
      continue;
    }
    a = (box[d->neg[k]][k] - o[k]) * d->inv[k];
    b = (box[1 - d->neg[k]][k] - o[k]) * d->inv[k];
    if (a > *t0) {
      *t0 = a;
      *ax0 = k;
    }
    if (b < *t1) {
      *t1 = b;
      *ax1 = k;
    }
    if (*t0 >= *t1)
      return 0;
  }
  return 1;
}

static int
bbox_hit(const bbox_t *b, const ray_t *r, double tmin, double tmax)
{
  int a0 = -1, a1 = -1;
  return clip_slabs(r->o, r->w, b->c, &tmin, &tmax, &a0, &a1);
}

/* Real roots of t^2 * A + 2 B t + C = 0 in *t0 <= *t1; 0 when none (or A == 0). */
static int
quadratic(double A, double B, double C, double *t0, double *t1)
{
  double disc = B * B - A * C, q;
  if (A == 0.0 || !(disc > 0.0))
    return 0;
  /* the stable form: no cancellation between -B and sqrt(disc) */
  q = -(B + (B < 0.0 ? -sqrt(disc) : sqrt(disc)));
  *t0 = q / A;
  *t1 = C / q;
  if (*t0 > *t1) {
    double t = *t0;
    *t0 = *t1;
    *t1 = t;
  }
  return 1;
}

/* The span of o + t d inside the solid { q(t) <= 0 } for q(t) = A t^2 + 2 B t + C, as a list of
 * up to 2 intervals (A < 0 gives two unbounded ones). */
static int
quadric_spans(double A, double B, double C, double lo[2], double hi[2])
{
  double t0, t1;
  if (A == 0.0) { /* linear (or constant) */
    if (B == 0.0) {
      if (C > 0.0)
        return 0;
      lo[0] = -HUGE_VAL, hi[0] = HUGE_VAL;
      return 1;
    }
    if (B > 0.0)
      lo[0] = -HUGE_VAL, hi[0] = -C / (2.0 * B);
    else
      lo[0] = -C / (2.0 * B), hi[0] = HUGE_VAL;
    return 1;
  }
  if (!quadratic(A, B, C, &t0, &t1)) {
    if (A > 0.0)
      return 0;
    lo[0] = -HUGE_VAL, hi[0] = HUGE_VAL;
    return 1;
  }
  if (A > 0.0) {
    lo[0] = t0, hi[0] = t1;
    return 1;
  }
  lo[0] = -HUGE_VAL, hi[0] = t0;
  lo[1] = t1, hi[1] = HUGE_VAL;
  return 2;
}

/* Cylinder (k = 0) and cone in object space: axis from a to b, radius r at a growing by k per
 * unit of axis; spans tagged with the side and cap faces. */
static void
eval_axial(const sdr_object_t *ob, long id, const double o[3], const double dd[3], span_list_t *out)
{
  double w[3] = {ob->b.x - ob->a.x, ob->b.y - ob->a.y, ob->b.z - ob->a.z};
  double L = sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2]);
  double oc[3] = {o[0] - ob->a.x, o[1] - ob->a.y, o[2] - ob->a.z}, ow, dw, op[3], dp[3];
  double k = (ob->r2 - ob->r) / L, rho0, A, B, C, lo[2], hi[2], s0, s1;
  int j, n, m;
  w[0] /= L, w[1] /= L, w[2] /= L;
  ow = oc[0] * w[0] + oc[1] * w[1] + oc[2] * w[2];
  dw = dd[0] * w[0] + dd[1] * w[1] + dd[2] * w[2];
  for (j = 0; j < 3; j++) {
    op[j] = oc[j] - ow * w[j];
    dp[j] = dd[j] - dw * w[j];
  }
  rho0 = ob->r + k * ow; /* the radius at the ray origin's axial position */
  A = dp[0] * dp[0] + dp[1] * dp[1] + dp[2] * dp[2] - k * k * dw * dw;
  B = op[0] * dp[0] + op[1] * dp[1] + op[2] * dp[2] - k * rho0 * dw;
  C = op[0] * op[0] + op[1] * op[1] + op[2] * op[2] - rho0 * rho0;
  /* the slab 0 <= axial <= L */
  if (dw == 0.0) {
    if (ow < 0.0 || ow > L)
      return;
    s0 = -HUGE_VAL, s1 = HUGE_VAL;
  } else {
    s0 = -ow / dw, s1 = (L - ow) / dw;
    if (s0 > s1) {
      double t = s0;
      s0 = s1;
      s1 = t;
    }
  }
  n = quadric_spans(A, B, C, lo, hi);
  m = 0;
  for (j = 0; j < n && m < 2; j++) {
    double t0 = lo[j] > s0 ? lo[j] : s0, t1 = hi[j] < s1 ? hi[j] : s1;
    long f0, f1;
    if (!(t0 < t1))
      continue;
    /* at the slab ends the surface is a cap: the base at axial 0, the cap at L */
    if (lo[j] > s0)
      f0 = id + FACE_SIDE;
    else
      f0 = id + ((dw > 0.0) == 1 ? FACE_BASE : FACE_CAP);
    if (hi[j] < s1)
      f1 = id + FACE_SIDE;
    else
      f1 = id + ((dw > 0.0) == 1 ? FACE_CAP : FACE_BASE);
    if (ob->open) {
      if (f0 % FACES != FACE_SIDE)
        f0 = id + FACE_OPEN;
      if (f1 % FACES != FACE_SIDE)
        f1 = id + FACE_OPEN;
    }
    out->s[m].t0 = t0, out->s[m].t1 = t1, out->s[m].f0 = f0, out->s[m].f1 = f1;
    m++;
  }
  out->n = m;
}

/* Evaluate the polynomial c[0] + c[1] s + ... + c[n] s^n. */
static double
poly_eval(const double *c, int n, double x)
{
  double v = c[n];
  int i;
  for (i = n - 1; i >= 0; i--)
    v = v * x + c[i];
  return v;
}

/* The root of polynomial c (degree n) in [a, b] where it changes sign, by bisection. */
static double
bisect_root(const double *c, int n, double a, double b, double fa)
{
  int it;
  for (it = 0; it < 100 && b - a > 1e-15 * (1.0 + fabs(a) + fabs(b)); it++) {
    double m = 0.5 * (a + b), fm = poly_eval(c, n, m);
    if ((fm < 0.0) == (fa < 0.0))
      a = m, fa = fm;
    else
      b = m;
  }
  return 0.5 * (a + b);
}

/* The real roots of polynomial c of degree n (1..4) in [lo, hi], ascending: the roots of its
 * derivative cut [lo, hi] into pieces where it is monotonic, and each piece with a sign change
 * holds exactly one root, found by bisection. Robust where roots are close (grazing rays), unlike
 * the closed forms. Returns the count (at most n). */
static int
poly_roots(const double *c, int n, double lo, double hi, double *r)
{
  double d[4], cut[5], fa;
  int nd = 0, nc = 0, i, k = 0;
  if (n == 1) {
    if (c[1] == 0.0)
      return 0;
    r[0] = -c[0] / c[1];
    return r[0] >= lo && r[0] <= hi;
  }
  for (i = 1; i <= n; i++)
    d[i - 1] = i * c[i];
  cut[nc++] = lo;
  nd = poly_roots(d, n - 1, lo, hi, cut + 1);
  nc += nd;
  cut[nc++] = hi;
  fa = poly_eval(c, n, cut[0]);
  for (i = 0; i + 1 < nc; i++) {
    double fb = poly_eval(c, n, cut[i + 1]);
    if (fa == 0.0) {
      if (k == 0 || r[k - 1] != cut[i])
        r[k++] = cut[i];
    } else if ((fa < 0.0) != (fb < 0.0) && fb != 0.0) {
      r[k++] = bisect_root(c, n, cut[i], cut[i + 1], fa);
    }
    fa = fb;
  }
  if (fa == 0.0 && (k == 0 || r[k - 1] != cut[nc - 1]))
    r[k++] = cut[nc - 1];
  return k < n ? k : n;
}

/* Torus about the y axis, object space: (|p|^2 + R^2 - r^2)^2 <= 4 R^2 (x^2 + z^2). */
static void
eval_torus(const sdr_object_t *ob, long id, const double o[3], const double dd[3], span_list_t *out)
{
  double R = ob->r, rr = ob->r2, dl2 = dd[0] * dd[0] + dd[1] * dd[1] + dd[2] * dd[2];
  double dl = sqrt(dl2), u[3] = {dd[0] / dl, dd[1] / dl, dd[2] / dl}, t0, q[3], roots[4];
  double bound = R + rr, oq, qq, k, c3, c2, c1, c0;
  int n, i, m = 0;
  /* move the origin to the point of the ray nearest the centre: small, well-scaled terms */
  t0 = -(o[0] * u[0] + o[1] * u[1] + o[2] * u[2]);
  q[0] = o[0] + t0 * u[0], q[1] = o[1] + t0 * u[1], q[2] = o[2] + t0 * u[2];
  qq = q[0] * q[0] + q[1] * q[1] + q[2] * q[2];
  if (qq > bound * bound)
    return;
  oq = q[0] * u[0] + q[1] * u[1] + q[2] * u[2]; /* ~0 */
  k = qq + R * R - rr * rr;
  /* (s^2 + 2 oq s + k)^2 - 4 R^2 ((qx + s ux)^2 + (qz + s uz)^2) in s */
  c3 = 4.0 * oq;
  c2 = 2.0 * k + 4.0 * oq * oq - 4.0 * R * R * (u[0] * u[0] + u[2] * u[2]);
  c1 = 4.0 * oq * k - 8.0 * R * R * (q[0] * u[0] + q[2] * u[2]);
  c0 = k * k - 4.0 * R * R * (q[0] * q[0] + q[2] * q[2]);
  {
    double c[5] = {c0, c1, c2, c3, 1.0}, h = sqrt(bound * bound - qq);
    n = poly_roots(c, 4, -h, h, roots);
  }
  for (i = 0; i + 1 < n && m < 2; i += 2) {
    out->s[m].t0 = (t0 + roots[i]) / dl;
    out->s[m].t1 = (t0 + roots[i + 1]) / dl;
    out->s[m].f0 = out->s[m].f1 = id + FACE_TORUS;
    if (out->s[m].t0 < out->s[m].t1)
      m++;
  }
  out->n = m;
}

/* The spans of primitive number oi, clipped to (tmin, tmax). */
static void
eval_prim(const sdr_geom_t *g, size_t oi, const ray_t *r, double tmin, double tmax,
          span_list_t *out)
{
  const sdr_object_t *ob = &g->s->objects[oi];
  double o[3], dbuf[3];
  dir3_t local;
  const dir3_t *d;
  long id = (long)oi * FACES;
  int k, m;
  out->n = 0;
  to_object_point(ob, r->o, o);
  if (!ob->has_xform)
    d = r->w;
  else if (r->dirs)
    d = &r->dirs[oi];
  else {
    to_object_dir(ob, r->w->d, dbuf);
    dir_prepare(&local, dbuf);
    d = &local;
  }
  if (ob->kind == SDR_SHAPE_BOX) {
    /* The commonest primitive, clipped to the window by the slab test itself: an end stays on
     * the window (no surface) unless a slab moves it strictly inside, which is what the general
     * clip below decides, and a ray missing the window is rejected at the first slab. */
    double t0 = tmin, t1 = tmax;
    int a0 = -1, a1 = -1;
    if (!clip_slabs(o, d, (const double(*)[3])g->corner[oi], &t0, &t1, &a0, &a1))
      return;
    /* the face an end lies on: axis * 2, + 1 for the max side */
    out->s[0].f0 = a0 < 0 ? FACE_NONE : id + a0 * 2 + (d->d[a0] < 0.0);
    out->s[0].f1 = a1 < 0 ? FACE_NONE : id + a1 * 2 + (d->d[a1] > 0.0);
    out->s[0].t0 = t0;
    out->s[0].t1 = t1;
    out->n = 1;
    return;
  } else if (ob->kind == SDR_SHAPE_SPHERE) {
    double oc[3] = {o[0] - ob->a.x, o[1] - ob->a.y, o[2] - ob->a.z};
    double A = d->d[0] * d->d[0] + d->d[1] * d->d[1] + d->d[2] * d->d[2];
    double B = oc[0] * d->d[0] + oc[1] * d->d[1] + oc[2] * d->d[2];
    double C = oc[0] * oc[0] + oc[1] * oc[1] + oc[2] * oc[2] - ob->r * ob->r;
    if (!quadratic(A, B, C, &out->s[0].t0, &out->s[0].t1))
      return;
    out->s[0].f0 = out->s[0].f1 = id + FACE_SPHERE;
    out->n = 1;
  } else if (ob->kind == SDR_SHAPE_PLANE) { /* inside a.p < r */
    double ao = ob->a.x * o[0] + ob->a.y * o[1] + ob->a.z * o[2];
    double ad = ob->a.x * d->d[0] + ob->a.y * d->d[1] + ob->a.z * d->d[2];
    out->s[0].f0 = out->s[0].f1 = id + FACE_PLANE;
    if (ad == 0.0) {
      if (ao >= ob->r)
        return;
      out->s[0].t0 = -HUGE_VAL;
      out->s[0].t1 = HUGE_VAL;
    } else if (ad > 0.0) {
      out->s[0].t0 = -HUGE_VAL;
      out->s[0].t1 = (ob->r - ao) / ad;
    } else {
      out->s[0].t0 = (ob->r - ao) / ad;
      out->s[0].t1 = HUGE_VAL;
    }
    out->n = 1;
  } else if (ob->kind == SDR_SHAPE_TORUS) {
    eval_torus(ob, id, o, d->d, out);
  } else { /* cylinder, cone */
    eval_axial(ob, id, o, d->d, out);
  }
  /* clip to the query window; an end made by the clip is no surface */
  for (k = 0, m = 0; k < out->n; k++) {
    span_t sp = out->s[k];
    if (sp.t0 <= tmin) {
      sp.t0 = tmin;
      sp.f0 = FACE_NONE;
    }
    if (sp.t1 >= tmax) {
      sp.t1 = tmax;
      sp.f1 = FACE_NONE;
    }
    if (sp.t0 < sp.t1)
      out->s[m++] = sp;
  }
  out->n = m;
}

static void
push(span_list_t *l, double t0, long f0, double t1, long f1)
{
  if (t0 >= t1 || l->n >= SDR_GEOM_MAX_SPANS)
    return;
  /* touching pieces become one (a union of adjacent boxes has no inner surface) */
  if (l->n > 0 && l->s[l->n - 1].t1 >= t0) {
    if (t1 > l->s[l->n - 1].t1) {
      l->s[l->n - 1].t1 = t1;
      l->s[l->n - 1].f1 = f1;
    }
    return;
  }
  l->s[l->n].t0 = t0;
  l->s[l->n].f0 = f0;
  l->s[l->n].t1 = t1;
  l->s[l->n].f1 = f1;
  l->n++;
}

/* Copy only the used spans: a whole list is 1 KiB, far more than the few spans a ray meets. */
static void
list_copy(span_list_t *dst, const span_list_t *src)
{
  dst->n = src->n;
  memcpy(dst->s, src->s, (size_t)src->n * sizeof src->s[0]);
}

static void
list_union(span_list_t *acc, const span_list_t *b)
{
  span_list_t out;
  int i = 0, j = 0;
  out.n = 0;
  while (i < acc->n || j < b->n) {
    const span_t *s;
    if (j >= b->n || (i < acc->n && acc->s[i].t0 <= b->s[j].t0))
      s = &acc->s[i++];
    else
      s = &b->s[j++];
    push(&out, s->t0, s->f0, s->t1, s->f1);
  }
  list_copy(acc, &out);
}

static void
list_intersect(span_list_t *acc, const span_list_t *b)
{
  span_list_t out;
  int i = 0, j = 0;
  out.n = 0;
  while (i < acc->n && j < b->n) {
    const span_t *x = &acc->s[i], *y = &b->s[j];
    /* on a tie keep the real surface: the other end may only be the clipping window */
    int xs = x->t0 > y->t0 || (x->t0 == y->t0 && y->f0 == FACE_NONE);
    int xe = x->t1 < y->t1 || (x->t1 == y->t1 && y->f1 == FACE_NONE);
    double t0 = xs ? x->t0 : y->t0, t1 = xe ? x->t1 : y->t1;
    long f0 = xs ? x->f0 : y->f0, f1 = xe ? x->f1 : y->f1;
    push(&out, t0, f0, t1, f1);
    if (x->t1 < y->t1)
      i++;
    else
      j++;
  }
  list_copy(acc, &out);
}

static void
list_subtract(span_list_t *acc, const span_list_t *b)
{
  span_list_t out;
  int i, j = 0;
  out.n = 0;
  for (i = 0; i < acc->n; i++) {
    double t0 = acc->s[i].t0, t1 = acc->s[i].t1;
    long f0 = acc->s[i].f0, f1 = acc->s[i].f1;
    while (j < b->n && b->s[j].t1 <= t0)
      j++;
    /* walk the cutters overlapping [t0, t1]; a cutter may also overlap the next span */
    {
      int k = j;
      while (k < b->n && b->s[k].t0 < t1) {
        if (b->s[k].t0 > t0)
          push(&out, t0, f0, b->s[k].t0, b->s[k].f0);
        if (b->s[k].t1 > t0) {
          t0 = b->s[k].t1;
          f0 = b->s[k].f1;
        }
        if (t0 >= t1)
          break;
        k++;
      }
    }
    push(&out, t0, f0, t1, f1);
  }
  list_copy(acc, &out);
}

static void
eval(const sdr_geom_t *g, size_t oi, const ray_t *r, double tmin, double tmax, span_list_t *out,
     int depth)
{
  const sdr_scene_t *s = g->s;
  const sdr_object_t *ob = &s->objects[oi];
  span_list_t tmp;
  size_t c;
  out->n = 0;
  if (r->masked && !((r->live >> oi) & 1u))
    return;
  if (!SDR_SHAPE_IS_CSG(ob->kind)) {
    eval_prim(g, oi, r, tmin, tmax, out);
    return;
  }
  if (depth >= MAX_DEPTH || !bbox_hit(&g->box[oi], r, tmin, tmax))
    return;
  for (c = 0; c < ob->n_children; c++) {
    size_t ci = s->children[ob->first_child + c];
    /* no bounding-box test per child: a primitive's own test costs the same, and a CSG child
     * tests its box first thing in eval */
    if (ob->kind == SDR_SHAPE_UNION) {
      eval(g, ci, r, tmin, tmax, &tmp, depth + 1);
      if (tmp.n > 0)
        list_union(out, &tmp);
    } else if (c == 0) {
      eval(g, ci, r, tmin, tmax, out, depth + 1);
    } else {
      double lo, hi;
      if (out->n == 0)
        return;
      /* later children only matter where the first ones left something */
      lo = out->s[0].t0;
      hi = out->s[out->n - 1].t1;
      eval(g, ci, r, lo, hi, &tmp, depth + 1);
      if (ob->kind == SDR_SHAPE_DIFFERENCE) {
        if (tmp.n > 0) /* most cutters (windows) miss most rays: nothing to do then */
          list_subtract(out, &tmp);
      } else if (tmp.n == 0) {
        out->n = 0;
        return;
      } else {
        list_intersect(out, &tmp);
      }
    }
  }
}

/* ---- preparation ------------------------------------------------------------------------- */

static void
bbox_empty(bbox_t *b)
{
  int k;
  for (k = 0; k < 3; k++) {
    b->c[0][k] = HUGE_VAL;
    b->c[1][k] = -HUGE_VAL;
  }
}

static void
bbox_add(bbox_t *b, const double p[3])
{
  int k;
  for (k = 0; k < 3; k++) {
    if (p[k] < b->c[0][k])
      b->c[0][k] = p[k];
    if (p[k] > b->c[1][k])
      b->c[1][k] = p[k];
  }
}

/* World box of the object-space box [lo, hi] under ob's transform (its 8 corners). */
static void
bbox_of_local(const sdr_object_t *ob, const double lo[3], const double hi[3], bbox_t *out)
{
  int c, k;
  bbox_empty(out);
  for (c = 0; c < 8; c++) {
    double p[3] = {(c & 1) ? hi[0] : lo[0], (c & 2) ? hi[1] : lo[1], (c & 4) ? hi[2] : lo[2]};
    double w[3];
    if (ob->has_xform)
      for (k = 0; k < 3; k++)
        w[k] = ob->xform.m[k][0] * p[0] + ob->xform.m[k][1] * p[1] + ob->xform.m[k][2] * p[2] +
               ob->xform.c[k];
    else
      w[0] = p[0], w[1] = p[1], w[2] = p[2];
    bbox_add(out, w);
  }
}

static int
prepare_bounds(sdr_geom_t *g, size_t oi, int depth, char *err, size_t errlen)
{
  const sdr_scene_t *s = g->s;
  const sdr_object_t *ob = &s->objects[oi];
  bbox_t *b = &g->box[oi];
  size_t c;
  int k;
  if (depth >= MAX_DEPTH) {
    snprintf(err, errlen, "CSG nested deeper than %d (object at line %d)", MAX_DEPTH, ob->line);
    return -1;
  }
  if (ob->kind == SDR_SHAPE_BOX) {
    double a[3] = {ob->a.x, ob->a.y, ob->a.z}, bb[3] = {ob->b.x, ob->b.y, ob->b.z};
    for (k = 0; k < 3; k++) {
      g->corner[oi][0][k] = a[k] < bb[k] ? a[k] : bb[k];
      g->corner[oi][1][k] = a[k] < bb[k] ? bb[k] : a[k];
    }
    bbox_of_local(ob, g->corner[oi][0], g->corner[oi][1], b);
    return 0;
  }
  if (ob->kind == SDR_SHAPE_SPHERE) {
    double lo[3] = {ob->a.x - ob->r, ob->a.y - ob->r, ob->a.z - ob->r};
    double hi[3] = {ob->a.x + ob->r, ob->a.y + ob->r, ob->a.z + ob->r};
    bbox_of_local(ob, lo, hi, b);
    return 0;
  }
  if (ob->kind == SDR_SHAPE_PLANE) {
    for (k = 0; k < 3; k++) {
      b->c[0][k] = -HUGE_VAL;
      b->c[1][k] = HUGE_VAL;
    }
    return 0;
  }
  if (ob->kind == SDR_SHAPE_CYLINDER || ob->kind == SDR_SHAPE_CONE) {
    /* the box of the two end discs: per axis, radius * sqrt(1 - w_k^2) around each end */
    double w[3] = {ob->b.x - ob->a.x, ob->b.y - ob->a.y, ob->b.z - ob->a.z};
    double L = sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2]), lo[3], hi[3];
    double pa[3] = {ob->a.x, ob->a.y, ob->a.z}, pb[3] = {ob->b.x, ob->b.y, ob->b.z};
    double rb = ob->kind == SDR_SHAPE_CONE ? ob->r2 : ob->r;
    for (k = 0; k < 3; k++) {
      double e = sqrt(fmax(0.0, 1.0 - (w[k] / L) * (w[k] / L)));
      lo[k] = fmin(pa[k] - ob->r * e, pb[k] - rb * e);
      hi[k] = fmax(pa[k] + ob->r * e, pb[k] + rb * e);
    }
    bbox_of_local(ob, lo, hi, b);
    return 0;
  }
  if (ob->kind == SDR_SHAPE_TORUS) {
    double lo[3] = {-(ob->r + ob->r2), -ob->r2, -(ob->r + ob->r2)};
    double hi[3] = {ob->r + ob->r2, ob->r2, ob->r + ob->r2};
    bbox_of_local(ob, lo, hi, b);
    return 0;
  }
  if (!SDR_SHAPE_IS_CSG(ob->kind) || ob->first_child + ob->n_children > s->n_children) {
    snprintf(err, errlen, "malformed object at line %d", ob->line);
    return -1;
  }
  bbox_empty(b);
  g->prim_diff[oi] = ob->kind == SDR_SHAPE_DIFFERENCE && ob->n_children > 0;
  for (c = 0; c < ob->n_children; c++) {
    size_t ci = s->children[ob->first_child + c];
    const bbox_t *cb;
    if (ci >= s->n_objects || ci == oi) {
      snprintf(err, errlen, "malformed CSG child list at line %d", ob->line);
      return -1;
    }
    if (prepare_bounds(g, ci, depth + 1, err, errlen) != 0)
      return -1;
    if (SDR_SHAPE_IS_CSG(s->objects[ci].kind) || s->objects[ci].kind == SDR_SHAPE_TORUS)
      g->prim_diff[oi] = 0; /* the fast path takes one interval per child */
    cb = &g->box[ci];
    for (k = 0; k < 3; k++) {
      if (ob->kind == SDR_SHAPE_UNION || c == 0) {
        if (cb->c[0][k] < b->c[0][k])
          b->c[0][k] = cb->c[0][k];
        if (cb->c[1][k] > b->c[1][k])
          b->c[1][k] = cb->c[1][k];
      } else if (ob->kind == SDR_SHAPE_INTERSECTION) {
        if (cb->c[0][k] > b->c[0][k])
          b->c[0][k] = cb->c[0][k];
        if (cb->c[1][k] < b->c[1][k])
          b->c[1][k] = cb->c[1][k];
      }
    }
  }
  return 0;
}

static void
normalize3(double v[3])
{
  double l = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
  if (l > 0.0) {
    v[0] /= l;
    v[1] /= l;
    v[2] /= l;
  }
}

#define GRID_N 128

/* floor((x - lo) / cell) as an int, clamped to [-1, n] (x finite, perhaps far outside) */
static int
cell_index(double x, double lo, double cell, int n)
{
  double f = floor((x - lo) / cell);
  if (!(f > -1.0))
    return -1;
  return f < (double)n ? (int)f : n;
}

/* The light buffer of a parallel light (see light_data_t); 0, or -1 when out of memory. A scene
 * with more than 64 objects gets none (every query then tests every object). */
static int
light_grid_build(sdr_geom_t *g, light_data_t *ld)
{
  const sdr_scene_t *s = g->s;
  const double *w = ld->toward;
  double(*rect)[4], lo_u = HUGE_VAL, lo_v = HUGE_VAL, hi_u = -HUGE_VAL, hi_v = -HUGE_VAL, cell;
  size_t i;
  int k, a, b;
  if (s->n_objects > 64 || s->n_objects == 0)
    return 0;
  /* u, v: an orthonormal basis of the plane perpendicular to w */
  /* the axis least aligned with w, crossed with w, gives a well-conditioned u */
  k = fabs(w[0]) < fabs(w[1]) ? (fabs(w[0]) < fabs(w[2]) ? 0 : 2)
                              : (fabs(w[1]) < fabs(w[2]) ? 1 : 2);
  {
    double e[3] = {0, 0, 0};
    e[k] = 1.0;
    ld->u[0] = w[1] * e[2] - w[2] * e[1];
    ld->u[1] = w[2] * e[0] - w[0] * e[2];
    ld->u[2] = w[0] * e[1] - w[1] * e[0];
    normalize3(ld->u);
    ld->v[0] = w[1] * ld->u[2] - w[2] * ld->u[1];
    ld->v[1] = w[2] * ld->u[0] - w[0] * ld->u[2];
    ld->v[2] = w[0] * ld->u[1] - w[1] * ld->u[0];
  }
  rect = malloc(s->n_objects * sizeof *rect);
  if (!rect)
    return -1;
  ld->outside = 0;
  for (i = 0; i < s->n_objects; i++) {
    const bbox_t *bb = &g->box[i];
    double r4[4] = {HUGE_VAL, -HUGE_VAL, HUGE_VAL, -HUGE_VAL};
    int c, finite = 1;
    for (k = 0; k < 3; k++)
      if (!(bb->c[0][k] > -HUGE_VAL && bb->c[1][k] < HUGE_VAL && bb->c[0][k] <= bb->c[1][k]))
        finite = 0;
    if (!finite) { /* unbounded (planes) or never prepared: always live */
      ld->outside |= (uint64_t)1 << i;
      r4[0] = r4[2] = -HUGE_VAL;
      r4[1] = r4[3] = HUGE_VAL;
    } else {
      for (c = 0; c < 8; c++) {
        double p[3] = {(c & 1) ? bb->c[1][0] : bb->c[0][0], (c & 2) ? bb->c[1][1] : bb->c[0][1],
                       (c & 4) ? bb->c[1][2] : bb->c[0][2]};
        double pu = p[0] * ld->u[0] + p[1] * ld->u[1] + p[2] * ld->u[2];
        double pv = p[0] * ld->v[0] + p[1] * ld->v[1] + p[2] * ld->v[2];
        if (pu < r4[0])
          r4[0] = pu;
        if (pu > r4[1])
          r4[1] = pu;
        if (pv < r4[2])
          r4[2] = pv;
        if (pv > r4[3])
          r4[3] = pv;
      }
      if (r4[0] < lo_u)
        lo_u = r4[0];
      if (r4[1] > hi_u)
        hi_u = r4[1];
      if (r4[2] < lo_v)
        lo_v = r4[2];
      if (r4[3] > hi_v)
        hi_v = r4[3];
    }
    memcpy(rect[i], r4, sizeof r4);
  }
  if (!(lo_u < hi_u) || !(lo_v < hi_v)) { /* nothing bounded: no grid */
    free(rect);
    return 0;
  }
  cell = (hi_u - lo_u > hi_v - lo_v ? hi_u - lo_u : hi_v - lo_v) / GRID_N;
  ld->lo_u = lo_u;
  ld->lo_v = lo_v;
  ld->cell_inv = 1.0 / cell;
  ld->nu = (int)ceil((hi_u - lo_u) / cell) + 1;
  ld->nv = (int)ceil((hi_v - lo_v) / cell) + 1;
  ld->grid = calloc((size_t)ld->nu * ld->nv, sizeof *ld->grid);
  if (!ld->grid) {
    free(rect);
    return -1;
  }
  /* cell (a, b) covers [lo + a cell, lo + (a+1) cell]; rounding outward keeps it conservative */
  for (i = 0; i < s->n_objects; i++) {
    int a0 = 0, a1 = ld->nu - 1, b0 = 0, b1 = ld->nv - 1;
    /* an unbounded object (its rectangle is not finite) covers every cell, conservatively */
    if (!((ld->outside >> i) & 1u) && isfinite(rect[i][0]) && isfinite(rect[i][1]) &&
        isfinite(rect[i][2]) && isfinite(rect[i][3])) {
      a0 = cell_index(rect[i][0], lo_u, cell, ld->nu) - 1;
      a1 = cell_index(rect[i][1], lo_u, cell, ld->nu) + 1;
      b0 = cell_index(rect[i][2], lo_v, cell, ld->nv) - 1;
      b1 = cell_index(rect[i][3], lo_v, cell, ld->nv) + 1;
    }
    if (a0 < 0)
      a0 = 0;
    if (b0 < 0)
      b0 = 0;
    if (a1 > ld->nu - 1)
      a1 = ld->nu - 1;
    if (b1 > ld->nv - 1)
      b1 = ld->nv - 1;
    for (b = b0; b <= b1; b++)
      for (a = a0; a <= a1; a++)
        ld->grid[(size_t)b * ld->nu + a] |= (uint64_t)1 << i;
  }
  free(rect);
  return 0;
}

/* The objects a shadow ray of a parallel light from p may meet (all, without a grid). */
static uint64_t
light_live(const light_data_t *ld, const double p[3])
{
  double pu, pv;
  int a, b;
  if (!ld->grid)
    return ~(uint64_t)0;
  pu = (p[0] * ld->u[0] + p[1] * ld->u[1] + p[2] * ld->u[2] - ld->lo_u) * ld->cell_inv;
  pv = (p[0] * ld->v[0] + p[1] * ld->v[1] + p[2] * ld->v[2] - ld->lo_v) * ld->cell_inv;
  if (!(pu >= 0.0 && pv >= 0.0 && pu < ld->nu && pv < ld->nv))
    return ld->outside;
  a = (int)pu;
  b = (int)pv;
  return ld->grid[(size_t)b * ld->nu + a];
}

int
sdr_geom_new(const sdr_scene_t *s, sdr_geom_t **out, char *err, size_t errlen)
{
  sdr_geom_t *g;
  size_t i, j, n = s->n_objects ? s->n_objects : 1;
  *out = NULL;
  g = calloc(1, sizeof *g);
  if (!g) {
    snprintf(err, errlen, "out of memory");
    return -1;
  }
  g->s = s;
  g->box = calloc(n, sizeof *g->box);
  g->corner = calloc(n, sizeof *g->corner);
  g->prim_diff = calloc(n, 1);
  g->vis = calloc(s->n_roots + 1, sizeof *g->vis);
  g->cast = calloc(s->n_roots + 1, sizeof *g->cast);
  g->light = calloc(s->n_lights + 1, sizeof *g->light);
  if (!g->box || !g->corner || !g->prim_diff || !g->vis || !g->cast || !g->light) {
    snprintf(err, errlen, "out of memory");
    sdr_geom_destroy(g);
    return -1;
  }
  for (i = 0; i < s->n_roots; i++) {
    size_t oi = s->roots[i];
    const sdr_object_t *ob;
    if (oi >= s->n_objects) {
      snprintf(err, errlen, "malformed scene: root object %zu of %zu", oi, s->n_objects);
      sdr_geom_destroy(g);
      return -1;
    }
    if (prepare_bounds(g, oi, 0, err, errlen) != 0) {
      sdr_geom_destroy(g);
      return -1;
    }
    ob = &s->objects[oi];
    if (ob->mat.transmit >= 1.0)
      continue;
    g->vis[g->n_vis++] = oi;
    if (!ob->no_shadow)
      g->cast[g->n_cast++] = oi;
  }
  for (i = 0; i < s->n_lights; i++) {
    const sdr_light_t *L = &s->lights[i];
    light_data_t *ld = &g->light[i];
    if (!L->parallel)
      continue;
    ld->toward[0] = L->location.x - L->point_at.x;
    ld->toward[1] = L->location.y - L->point_at.y;
    ld->toward[2] = L->location.z - L->point_at.z;
    normalize3(ld->toward);
    dir_prepare(&ld->w, ld->toward);
    ld->dirs = calloc(n, sizeof *ld->dirs);
    if (!ld->dirs) {
      snprintf(err, errlen, "out of memory");
      sdr_geom_destroy(g);
      return -1;
    }
    for (j = 0; j < s->n_objects; j++) {
      double od[3];
      if (s->objects[j].has_xform)
        to_object_dir(&s->objects[j], ld->toward, od);
      else
        od[0] = ld->toward[0], od[1] = ld->toward[1], od[2] = ld->toward[2];
      dir_prepare(&ld->dirs[j], od);
    }
    if (light_grid_build(g, ld) != 0) {
      snprintf(err, errlen, "out of memory");
      sdr_geom_destroy(g);
      return -1;
    }
  }
  *out = g;
  return 0;
}

void
sdr_geom_destroy(sdr_geom_t *g)
{
  size_t i;
  if (!g)
    return;
  if (g->light)
    for (i = 0; i < g->s->n_lights; i++)
      free(g->light[i].dirs), free(g->light[i].grid);
  free(g->light);
  free(g->box);
  free(g->corner);
  free(g->prim_diff);
  free(g->vis);
  free(g->cast);
  free(g);
}

/* ---- queries ----------------------------------------------------------------------------- */

static void
ray_init(ray_t *r, sdr_vec3_t o, sdr_vec3_t d)
{
  double dd[3] = {d.x, d.y, d.z};
  r->o[0] = o.x, r->o[1] = o.y, r->o[2] = o.z;
  dir_prepare(&r->wbuf, dd);
  r->w = &r->wbuf;
  r->dirs = NULL;
  r->live = ~(uint64_t)0;
  r->masked = 0;
}

/* A span end that is a surface a ray can hit (not the query window, not an open cap). */
static int
is_surface(long f)
{
  return f != FACE_NONE && f % FACES != FACE_OPEN;
}

static sdr_vec3_t
face_normal(const sdr_geom_t *g, long f, const ray_t *r, double t)
{
  const sdr_object_t *ob = &g->s->objects[f / FACES];
  int face = (int)(f % FACES);
  double n[3] = {0, 0, 0}, w[3];
  sdr_vec3_t res;
  int k;
  if (face < 6) {
    n[face / 2] = 1.0;
  } else if (face == FACE_SPHERE || face == FACE_SIDE || face == FACE_TORUS) {
    double p[3] = {r->o[0] + t * r->w->d[0], r->o[1] + t * r->w->d[1], r->o[2] + t * r->w->d[2]};
    double q[3];
    to_object_point(ob, p, q);
    if (face == FACE_SPHERE) {
      n[0] = q[0] - ob->a.x;
      n[1] = q[1] - ob->a.y;
      n[2] = q[2] - ob->a.z;
    } else if (face == FACE_TORUS) { /* away from the nearest point of the core circle */
      double h = sqrt(q[0] * q[0] + q[2] * q[2]);
      double f = h > 0.0 ? ob->r / h : 0.0;
      n[0] = q[0] - f * q[0];
      n[1] = q[1];
      n[2] = q[2] - f * q[2];
    } else { /* the side of a cylinder or cone: the gradient of |q_perp|^2 - rho(h)^2 */
      double w[3] = {ob->b.x - ob->a.x, ob->b.y - ob->a.y, ob->b.z - ob->a.z};
      double L = sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2]), qa[3], h, rho, kk;
      w[0] /= L, w[1] /= L, w[2] /= L;
      qa[0] = q[0] - ob->a.x, qa[1] = q[1] - ob->a.y, qa[2] = q[2] - ob->a.z;
      h = qa[0] * w[0] + qa[1] * w[1] + qa[2] * w[2];
      kk = ob->kind == SDR_SHAPE_CONE ? (ob->r2 - ob->r) / L : 0.0;
      rho = ob->r + kk * h;
      for (k = 0; k < 3; k++)
        n[k] = qa[k] - h * w[k] - kk * rho * w[k];
    }
  } else if (face == FACE_BASE || face == FACE_CAP) {
    n[0] = ob->b.x - ob->a.x, n[1] = ob->b.y - ob->a.y, n[2] = ob->b.z - ob->a.z;
  } else {
    n[0] = ob->a.x, n[1] = ob->a.y, n[2] = ob->a.z;
  }
  if (ob->has_xform) /* normals map by the inverse transpose */
    for (k = 0; k < 3; k++)
      w[k] = ob->xform.inv_m[0][k] * n[0] + ob->xform.inv_m[1][k] * n[1] +
             ob->xform.inv_m[2][k] * n[2];
  else
    w[0] = n[0], w[1] = n[1], w[2] = n[2];
  normalize3(w);
  res.x = w[0], res.y = w[1], res.z = w[2];
  return res;
}

int
sdr_geom_intersect(const sdr_geom_t *g, sdr_vec3_t o, sdr_vec3_t d, double tmin, double tmax,
                   sdr_hit_t *hit)
{
  ray_t r;
  span_list_t l;
  size_t i;
  double best = tmax;
  long best_f = FACE_NONE;
  ray_init(&r, o, d);
  for (i = 0; i < g->n_vis; i++) {
    int k;
    eval(g, g->vis[i], &r, tmin, best, &l, 0);
    /* the first real surface: a span start, or the far end of a span we start inside */
    for (k = 0; k < l.n; k++) {
      if (is_surface(l.s[k].f0) && l.s[k].t0 > tmin && l.s[k].t0 < best) {
        best = l.s[k].t0;
        best_f = l.s[k].f0;
        break;
      }
      if (is_surface(l.s[k].f1) && l.s[k].t1 < best) {
        best = l.s[k].t1;
        best_f = l.s[k].f1;
        break;
      }
    }
  }
  if (best_f == FACE_NONE)
    return 0;
  hit->t = best;
  hit->normal = face_normal(g, best_f, &r, best);
  hit->prim = &g->s->objects[best_f / FACES];
  return 1;
}

/* Does a span list cross a surface? A shadow ray is blocked where it passes through a surface,
 * as in POV-Ray: a point inside a solid (in front of a plane used as a wall, say) is not in its
 * shadow unless the ray leaves the solid before the light. */
static int
crosses(const span_list_t *l)
{
  int k;
  for (k = 0; k < l->n; k++)
    if (is_surface(l->s[k].f0) || is_surface(l->s[k].f1))
      return 1;
  return 0;
}

/* Does a surface of object oi lie on the ray in (tmin, tmax)? The same answer as crosses() on
 * eval's list, without building lists where that is not needed: a union does if a child does,
 * and a difference of primitives (a wall minus its windows) does unless the cutters' intervals
 * cover the first primitive's interval. */
static int
occludes(const sdr_geom_t *g, size_t oi, const ray_t *r, double tmin, double tmax, int depth)
{
  const sdr_scene_t *s = g->s;
  const sdr_object_t *ob = &s->objects[oi];
  span_list_t l;
  size_t c;
  if (r->masked && !((r->live >> oi) & 1u))
    return 0;
  if (!SDR_SHAPE_IS_CSG(ob->kind)) {
    eval_prim(g, oi, r, tmin, tmax, &l);
    return crosses(&l);
  }
  if (depth >= MAX_DEPTH || !bbox_hit(&g->box[oi], r, tmin, tmax))
    return 0;
  if (ob->kind == SDR_SHAPE_UNION) {
    for (c = 0; c < ob->n_children; c++)
      if (occludes(g, s->children[ob->first_child + c], r, tmin, tmax, depth + 1))
        return 1;
    return 0;
  }
  if (ob->kind == SDR_SHAPE_DIFFERENCE && g->prim_diff[oi]) {
    double c0[SDR_GEOM_MAX_SPANS], c1[SDR_GEOM_MAX_SPANS], lo, hi, cur;
    int n = 0, k, moved;
    eval_prim(g, s->children[ob->first_child], r, tmin, tmax, &l);
    if (l.n == 0)
      return 0;
    lo = l.s[0].t0;
    hi = l.s[0].t1;
    {
      /* the segment entirely inside the first solid and no cutter: no surface in between */
      int inside = !is_surface(l.s[0].f0) && !is_surface(l.s[0].f1);
      for (c = 1; c < ob->n_children && n < SDR_GEOM_MAX_SPANS; c++) {
        size_t ci = s->children[ob->first_child + c];
        if (r->masked && !((r->live >> ci) & 1u))
          continue;
        eval_prim(g, ci, r, lo, hi, &l);
        if (l.n > 0) {
          c0[n] = l.s[0].t0;
          c1[n++] = l.s[0].t1;
        }
      }
      if (inside && n == 0)
        return 0;
    }
    /* sweep: advance cur over every cutter interval that contains it */
    cur = lo;
    do {
      moved = 0;
      for (k = 0; k < n; k++)
        if (c0[k] <= cur && c1[k] > cur) {
          cur = c1[k];
          moved = 1;
        }
    } while (moved && cur < hi);
    return cur < hi;
  }
  eval(g, oi, r, tmin, tmax, &l, depth);
  return crosses(&l);
}

static int
occluded_ray(const sdr_geom_t *g, const ray_t *r, double tmin, double tmax)
{
  size_t i;
  for (i = 0; i < g->n_cast; i++)
    if (occludes(g, g->cast[i], r, tmin, tmax, 0))
      return 1;
  return 0;
}

int
sdr_geom_occluded(const sdr_geom_t *g, sdr_vec3_t o, sdr_vec3_t d, double tmin, double tmax)
{
  ray_t r;
  ray_init(&r, o, d);
  return occluded_ray(g, &r, tmin, tmax);
}

/* Shadow rays start this far (relative to the size of the coordinates) from the point, so a
 * point on a surface does not shadow itself. */
static double
self_eps(const double p[3])
{
  double m = fabs(p[0]);
  if (fabs(p[1]) > m)
    m = fabs(p[1]);
  if (fabs(p[2]) > m)
    m = fabs(p[2]);
  return 1e-7 * (1.0 + m);
}

int
sdr_geom_light_blocked(const sdr_geom_t *g, size_t li, const sdr_vec3_t *pp)
{
  const sdr_light_t *L = &g->s->lights[li];
  const sdr_vec3_t p = *pp;
  ray_t r;
  double eps;
  r.o[0] = p.x, r.o[1] = p.y, r.o[2] = p.z;
  eps = self_eps(r.o);
  if (L->shadowless || g->n_cast == 0)
    return 0;
  if (L->parallel) {
    const light_data_t *ld = &g->light[li];
    double tmax = (L->location.x - p.x) * ld->toward[0] + (L->location.y - p.y) * ld->toward[1] +
                  (L->location.z - p.z) * ld->toward[2];
    if (tmax <= eps)
      return 0;
    r.w = &ld->w;
    r.dirs = ld->dirs;
    r.live = light_live(ld, r.o);
    r.masked = ld->grid != NULL;
    return occluded_ray(g, &r, eps, tmax);
  } else {
    double d[3] = {L->location.x - p.x, L->location.y - p.y, L->location.z - p.z};
    double len = sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
    if (len <= eps)
      return 0;
    dir_prepare(&r.wbuf, d);
    r.w = &r.wbuf;
    r.dirs = NULL;
    r.live = ~(uint64_t)0;
    r.masked = 0;
    /* t in units of the full vector to the light: the light sits at t = 1 */
    return occluded_ray(g, &r, eps / len, 1.0 - eps / len);
  }
}

sdr_vec3_t
sdr_geom_light_dir(const sdr_geom_t *g, size_t li, sdr_vec3_t p, double *dist)
{
  const sdr_light_t *L = &g->s->lights[li];
  sdr_vec3_t v;
  if (L->parallel) {
    v.x = g->light[li].toward[0];
    v.y = g->light[li].toward[1];
    v.z = g->light[li].toward[2];
    *dist = HUGE_VAL;
  } else {
    double d[3] = {L->location.x - p.x, L->location.y - p.y, L->location.z - p.z};
    double len = sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
    *dist = len;
    if (len > 0.0)
      d[0] /= len, d[1] /= len, d[2] /= len;
    v.x = d[0], v.y = d[1], v.z = d[2];
  }
  return v;
}

int
sdr_geom_inside(const sdr_geom_t *g, sdr_vec3_t p)
{
  /* p is inside a solid iff an (arbitrary) ray through it has a span containing t = 0 */
  sdr_vec3_t d = {0.5773502691896258, 0.5773502691896258, 0.5773502691896257};
  ray_t r;
  span_list_t l;
  size_t i;
  int k;
  ray_init(&r, p, d);
  for (i = 0; i < g->n_vis; i++) {
    eval(g, g->vis[i], &r, -HUGE_VAL, HUGE_VAL, &l, 0);
    for (k = 0; k < l.n; k++)
      if (l.s[k].t0 < 0.0 && l.s[k].t1 > 0.0)
        return 1;
  }
  return 0;
}

int
sdr_geom_object_spans(const sdr_geom_t *g, size_t oi, sdr_vec3_t o, sdr_vec3_t d, double tmin,
                      double tmax, double *t0, double *t1, int max)
{
  ray_t r;
  span_list_t l;
  int k, n = 0;
  if (oi >= g->s->n_objects)
    return 0;
  ray_init(&r, o, d);
  eval(g, oi, &r, tmin, tmax, &l, 0);
  for (k = 0; k < l.n && n < max; k++) {
    t0[n] = l.s[k].t0;
    t1[n] = l.s[k].t1;
    n++;
  }
  return n;
}

void
sdr_geom_object_bounds(const sdr_geom_t *g, size_t oi, sdr_vec3_t *lo, sdr_vec3_t *hi)
{
  const bbox_t *b = &g->box[oi];
  lo->x = b->c[0][0], lo->y = b->c[0][1], lo->z = b->c[0][2];
  hi->x = b->c[1][0], hi->y = b->c[1][1], hi->z = b->c[1][2];
}

int
sdr_geom_object_inside(const sdr_geom_t *g, size_t oi, sdr_vec3_t p)
{
  sdr_vec3_t d = {0.5773502691896258, 0.5773502691896258, 0.5773502691896257};
  ray_t r;
  span_list_t l;
  int k;
  if (oi >= g->s->n_objects)
    return 0;
  ray_init(&r, p, d);
  eval(g, oi, &r, -HUGE_VAL, HUGE_VAL, &l, 0);
  for (k = 0; k < l.n; k++)
    if (l.s[k].t0 < 0.0 && l.s[k].t1 > 0.0)
      return 1;
  return 0;
}
