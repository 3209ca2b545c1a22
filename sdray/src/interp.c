/* interp.c: rendering by interpolation in 6 sd-trees (or 6 kd-trees) over line space (see
 * interp.h). The render path is one; the index_* functions below are the only code that knows
 * which index answers. */
#include "interp.h"
#include "pixmap.h"

#include <math.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

/* the vertex table (libsd's extended API): the memo of compatible mode's samples */
#include <sd/sd_verts.h>

/* One class's index: the sd-tree or the kd-tree (which one is the interp's o.index); NULL
 * until made. */
typedef struct index {
  sd_tree_t *sd;
  sd_kdtree_t *kd;
} index_t;

/* Per-thread counters, so that the per-ray bookkeeping takes no lock. Linked into the interp's
 * list on first use, summed by sdr_interp_stats. */
typedef struct tls {
  struct tls *next;
  index_t idx[SDR_RAYMAP_CLASSES];      /* this thread's copy of the index pointers */
  sd_tree_cursor_t cur[SDR_RAYMAP_CLASSES]; /* coherent queries: adjacent rays, same leaf */
  sd_kdtree_cursor_t kcur[SDR_RAYMAP_CLASSES];
  long long rays, interpolated, marched_depth, marched_not_final, marched_eye_inside;
  long long marched_clipped, hanging, compared;
  long long memo_hits;                  /* samples answered from the memo (compatible) */
  long long sampled;                    /* samples taken (the smoke marched for a line) */
  double sample_seconds, query_seconds, march_seconds, compare_seconds;
  int untimed;                          /* queries since the last timed one */
  double ec_sum, ec_max, eo_sum, eo_max;
  int px, py, pray;                     /* the pixel and ray being rendered (ray_begin) */
} tls_t;

/* Largest colour error seen per leaf key (for the dump's aux), open addressing. */
typedef struct leaf_err {
  sd_key_t *keys;
  float *err;
  size_t cap, n;
} leaf_err_t;

typedef struct class_ctx {
  struct sdr_interp *ip;
  int cls;
} class_ctx_t;

enum { PHASE_REFINE = 0, PHASE_FINAL = 1 };

struct sdr_interp {
  const sdr_renderer_t *r;             /* samples come from this renderer (media, lights) */
  sdr_interp_opts_t o;
  sdr_raymap_t map;
  int channels;                        /* smoke channels: 2 (grey) or 6 */
  int guard;                           /* guard channels after them: 0 or 4 (see tree_params) */
  double tol;                          /* distance below which two points coincide */
  index_t idx[SDR_RAYMAP_CLASSES];
  class_ctx_t ctx[SDR_RAYMAP_CLASSES];
  leaf_err_t leaf_err[SDR_RAYMAP_CLASSES];
  int phase, passes;
  double seconds, refine_seconds;
  sdr_pixmap_t pixmap;                 /* the last render's pixels (o.record_pixels) */
  /* Compatible mode: every frame's mesh is refined from the roots for that frame's rays (so a
   * frame never depends on the frames before it), and the samples of earlier frames' trees and
   * of loaded trees are kept here, by lattice key, to answer the sampling callback. */
  sd_verts_t *memo[SDR_RAYMAP_CLASSES];
  const sdr_renderer_t *refined_for;   /* compatible: the renderer whose whole image the trees
                                        * were refined for; its crops skip the refine passes */
  pthread_mutex_t lock;                /* idx[] creation, the tls list, leaf_err */
  pthread_key_t key;
  tls_t *tls_list;
};

/* One final-pass query in this many is timed for query_seconds (see interp_smoke). */
#define QUERY_TIMING_STRIDE 8

static double now_seconds(void)
{
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

void sdr_interp_opts_init(sdr_interp_opts_t *o)
{
  memset(o, 0, sizeof *o);
  o->index = SDR_INDEX_SDTREE;
  o->mode = SDR_MODE_ON_DEMAND;
  o->passes = 1;
  o->threshold = 0.015;
  o->depth = 40;
  o->distance = SD_DISTANCE_MAX;
  o->weight_color = 1.0;
  o->weight_opacity = 1.0;
  o->max_refine_passes = 16;
  o->min_extent = 1.0 / 16.0;
}

void sdr_interp_opts_from_settings(sdr_interp_opts_t *o, const sdr_settings_t *s)
{
  o->mode = s->mode;
  o->passes = s->passes;
  o->threshold = s->threshold;
  o->depth = s->depth;
  o->cache_bytes = s->cache_mb > 0.0 ? (size_t)(s->cache_mb * 1048576.0) : 0;
}

/* Grey smoke (equal channels everywhere) needs 2 channels; anything coloured 6. */
static int smoke_is_grey(const sdr_scene_t *s)
{
  const sdr_media_t *m = &s->media;
  size_t i;
  if (m->scatter.r != m->scatter.g || m->scatter.r != m->scatter.b)
    return 0;
  if (m->integrator == SDR_INTEGRATOR_PHYSICAL &&
      (m->albedo.r != m->albedo.g || m->albedo.r != m->albedo.b))
    return 0;
  for (i = 0; i < s->n_lights; i++) {
    const sdr_rgb_t *c = &s->lights[i].color;
    if (s->lights[i].media_interaction && (c->r != c->g || c->r != c->b))
      return 0;
  }
  return 1;
}

static tls_t *get_tls(sdr_interp_t *ip)
{
  tls_t *t = pthread_getspecific(ip->key);
  int c;
  if (t)
    return t;
  t = calloc(1, sizeof *t);
  if (!t)
    return NULL;
  for (c = 0; c < SDR_RAYMAP_CLASSES; c++) {
    sd_tree_cursor_init(&t->cur[c]);
    sd_kdtree_cursor_init(&t->kcur[c]);
  }
  if (pthread_setspecific(ip->key, t) != 0) {
    free(t);
    return NULL;
  }
  pthread_mutex_lock(&ip->lock);
  t->next = ip->tls_list;
  ip->tls_list = t;
  pthread_mutex_unlock(&ip->lock);
  return t;
}

/* The memo's values for domain point x of class cls, or NULL. x is a lattice point mapped to the
 * domain as libsd maps it (lo + q / (SD_N / (hi - lo))); a point that does not map back exactly
 * is not looked up (it is sampled). Read-only during a render: safe from any thread. */
static const float *memo_find(const sdr_interp_t *ip, int cls, const double x[SD_DIM])
{
  sd_coord_t q[SD_DIM];
  int k;
  if (!ip->memo[cls])
    return NULL;
  for (k = 0; k < SD_DIM; k++) {
    double lo = ip->map.dom_lo[cls][k], scale = (double)SD_N / (ip->map.dom_hi[cls][k] - lo);
    double v = floor((x[k] - lo) * scale + 0.5);
    if (!(v >= 0.0 && v <= (double)SD_N) || lo + v / scale != x[k])
      return NULL;
    q[k] = (sd_coord_t)v;
  }
  return sd_verts_find(ip->memo[cls], sd_vertex_key(q));
}

/* The sampled function: the smoke over the whole segment of line x inside the box. */
static int sample_line(void *user, const double x[SD_DIM], float *out)
{
  class_ctx_t *c = user;
  sdr_interp_t *ip = c->ip;
  sdr_vec3_t a, b;
  sdr_smoke_t sm;
  double t0 = now_seconds();
  tls_t *t = get_tls(ip);
  const float *kept;
  if (!t)
    return -1;
  if ((kept = memo_find(ip, c->cls, x)) != NULL) {
    memcpy(out, kept, (size_t)(ip->channels + ip->guard) * sizeof *out);
    t->memo_hits++;
    return 0;
  }
  memset(&sm, 0, sizeof sm);
  if (sdr_raymap_segment(&ip->map, c->cls, x, &a, &b))
    sdr_renderer_smoke(ip->r, a, b, &sm);
  if (ip->channels == 2) {
    out[0] = (float)((sm.color.r + sm.color.g + sm.color.b) / 3.0);
    out[1] = (float)((sm.opacity.r + sm.opacity.g + sm.opacity.b) / 3.0);
  } else {
    out[0] = (float)sm.color.r, out[1] = (float)sm.color.g, out[2] = (float)sm.color.b;
    out[3] = (float)sm.opacity.r, out[4] = (float)sm.opacity.g, out[5] = (float)sm.opacity.b;
  }
  if (ip->guard) {
    int k;
    for (k = 0; k < 4; k++)
      out[ip->channels + k] = (float)((x[k] - ip->map.dom_lo[c->cls][k]) /
                                      (ip->map.dom_hi[c->cls][k] - ip->map.dom_lo[c->cls][k]));
  }
  t->sample_seconds += now_seconds() - t0;
  t->sampled++;
  return 0;
}

static void tree_params(sdr_interp_t *ip, int cls, sd_tree_params_t *p)
{
  int i, k;
  sd_tree_params_init(p);
  /* The guard channels are the normalised line coordinates: linear, so interpolated exactly
   * (they add no error), but their spread over a leaf is its extent, so with the max distance
   * and weight threshold / min_extent no leaf is final while larger than min_extent of the
   * domain. Without them a coarse leaf whose 5 corner lines all miss the box (zero smoke at every
   * vertex: e(S) = 0) would answer 0 for lines through its middle that cross the box. libsd has
   * no minimum depth (yet); this is one. */
  p->channels = ip->channels + ip->guard;
  for (k = 0; k < ip->guard; k++)
    p->weights[ip->channels + k] = (float)(ip->o.threshold / ip->o.min_extent);
  p->sample = sample_line;
  p->sample_user = &ip->ctx[cls];
  for (i = 0; i < 4; i++) {
    p->domain_lo[i] = ip->map.dom_lo[cls][i];
    p->domain_hi[i] = ip->map.dom_hi[cls][i];
  }
  for (k = 0; k < ip->channels; k++)
    p->weights[k] = (float)(k < ip->channels / 2 ? ip->o.weight_color : ip->o.weight_opacity);
  p->distance = ip->o.distance;
  p->threshold = ip->o.threshold;
  p->max_depth = ip->o.depth;
  p->cache_bytes = ip->o.cache_bytes;
  p->mode = ip->o.mode == SDR_MODE_COMPATIBLE ? SD_REFINE_COMPATIBLE
            : ip->o.mode == SDR_MODE_NONE     ? SD_REFINE_NONE
                                              : SD_REFINE_ON_DEMAND;
}

/* ---- the index ---------------------------------------------------------------------------- */

/* What a query of either index answered, in the renderer's terms. */
typedef struct idx_answer {
  sd_answer_t answer;
  double values[SD_MAX_CHANNELS];
  sd_key_t key;   /* the answering leaf's key (sd_simplex_key or sd_kdcell_key) */
  int level;      /* its level (sd-tree) or depth (kd-tree): the same volume scale */
  int cracked;    /* sd-tree: a hanging vertex; kd-tree: a finer neighbour across a face */
} idx_answer_t;

/* Counters of one class's index, in the sd-tree's terms. */
typedef struct idx_stats {
  uint64_t samples, discarded, resamples, nodes, leaves, final_leaves, vertices, bisections;
  uint64_t prunes, queries;
  size_t bytes, peak_bytes;
  int max_level;
} idx_stats_t;

static int index_made(const sdr_interp_t *ip, int cls)
{
  return ip->idx[cls].sd != NULL || ip->idx[cls].kd != NULL;
}

/* Make the index of class cls (the lock held). 0, or -1 (the sampling callback or memory). */
static int index_new(sdr_interp_t *ip, int cls)
{
  sd_tree_params_t p;
  char err[256];
  tree_params(ip, cls, &p);
  /* the kd-tree ignores p.mode; p.cache_bytes is 0 (sdr_interp_new refuses a budget) */
  if (ip->o.index == SDR_INDEX_KDTREE)
    return sd_kdtree_new(&p, &ip->idx[cls].kd, err, sizeof err) == SD_OK ? 0 : -1;
  return sd_tree_new(&p, &ip->idx[cls].sd, err, sizeof err) == SD_OK ? 0 : -1;
}

static void index_destroy(index_t *x)
{
  sd_tree_destroy(x->sd);
  sd_kdtree_destroy(x->kd);
  x->sd = NULL;
  x->kd = NULL;
}

/* The index of class cls, made on first use (under the lock: made once). NULL on failure. */
static const index_t *get_index(sdr_interp_t *ip, tls_t *t, int cls)
{
  const index_t *x = &t->idx[cls];
  if (x->sd || x->kd)
    return x;
  pthread_mutex_lock(&ip->lock);
  if (!index_made(ip, cls) && index_new(ip, cls) != 0)
    index_destroy(&ip->idx[cls]);
  t->idx[cls] = ip->idx[cls];
  pthread_mutex_unlock(&ip->lock);
  return x->sd || x->kd ? x : NULL; /* this thread's copy: no lock needed */
}

/* Query the point q in index x (flags SD_QUERY_*) with this thread's cursor of class cls; a
 * may be NULL for refine-only queries. Returns the libsd status. */
static sd_status_t index_query(tls_t *t, const index_t *x, int cls, const double q[4],
                               unsigned flags, idx_answer_t *a)
{
  sd_status_t st;
  if (x->kd) {
    sd_kdtree_result_t res;
    st = sd_kdtree_query_cursor(x->kd, q, flags, &t->kcur[cls], a ? &res : NULL);
    if (st == SD_OK && a) {
      a->answer = res.answer;
      memcpy(a->values, res.values, sizeof a->values);
      a->key = res.key;
      a->level = res.cell.depth;
      a->cracked = res.cracked;
    }
  } else {
    sd_query_result_t res;
    st = sd_tree_query_cursor(x->sd, q, flags, &t->cur[cls], a ? &res : NULL);
    if (st == SD_OK && a) {
      a->answer = res.answer;
      memcpy(a->values, res.values, sizeof a->values);
      a->key = sd_simplex_key(&res.leaf);
      a->level = res.leaf.level;
      a->cracked = res.hanging != 0;
    }
  }
  return st;
}

/* The counters of class cls's index and, when cs is not NULL, its crack statistics (O(nodes)).
 * Returns 0 when the class has no index (*st zeroed). */
static int index_stats(const sdr_interp_t *ip, int cls, idx_stats_t *st, sd_crack_stats_t *cs)
{
  const index_t *x = &ip->idx[cls];
  memset(st, 0, sizeof *st);
  if (cs)
    memset(cs, 0, sizeof *cs);
  if (x->kd) {
    sd_kdtree_stats_t ks;
    sd_kdtree_stats(x->kd, &ks);
    st->samples = ks.samples;
    st->discarded = ks.discarded_samples;
    st->nodes = ks.nodes;
    st->leaves = ks.leaves;
    st->final_leaves = ks.final_leaves;
    st->vertices = ks.vertices;
    st->bisections = ks.splits;
    st->queries = ks.queries;
    st->bytes = ks.bytes;
    st->peak_bytes = ks.peak_bytes;
    st->max_level = ks.max_depth;
    if (cs)
      sd_kdtree_cracks(x->kd, cs);
    return 1;
  }
  if (x->sd) {
    sd_tree_stats_t ts;
    sd_tree_stats(x->sd, &ts);
    st->samples = ts.vertex_samples;
    st->resamples = ts.resamples;
    st->nodes = ts.nodes;
    st->leaves = ts.leaves;
    st->final_leaves = ts.final_leaves;
    st->vertices = ts.vertices;
    st->bisections = ts.bisections;
    st->prunes = ts.prunes;
    st->queries = ts.queries;
    st->bytes = ts.bytes;
    st->peak_bytes = ts.peak_bytes;
    st->max_level = ts.max_level;
    if (cs)
      sd_tree_cracks(x->sd, cs);
    return 1;
  }
  return 0;
}

/* The message of the calls that need sd-tree files. */
static int no_kd_files(const sdr_interp_t *ip, const char *what, char *err, size_t errlen)
{
  if (ip->o.index != SDR_INDEX_KDTREE)
    return 0;
  snprintf(err, errlen, "%s: the kd-tree has no file format (the sd-tree only)", what);
  return -1;
}

static void leaf_err_note(leaf_err_t *m, sd_key_t key, float e)
{
  size_t i;
  if (m->n * 2 >= m->cap) {
    size_t nc = m->cap ? 2 * m->cap : 1024, j;
    sd_key_t *nk = malloc(nc * sizeof *nk);
    float *ne = malloc(nc * sizeof *ne);
    if (!nk || !ne) {
      free(nk);
      free(ne);
      return; /* the aux is a diagnostic: losing an entry only leaves it unknown */
    }
    for (j = 0; j < nc; j++)
      nk[j] = SD_KEY_NONE;
    for (j = 0; j < m->cap; j++)
      if (m->keys[j] != SD_KEY_NONE) {
        size_t h = (size_t)((m->keys[j] * 0x9E3779B97F4A7C15ull) >> 20) & (nc - 1);
        while (nk[h] != SD_KEY_NONE)
          h = (h + 1) & (nc - 1);
        nk[h] = m->keys[j];
        ne[h] = m->err[j];
      }
    free(m->keys);
    free(m->err);
    m->keys = nk, m->err = ne, m->cap = nc;
  }
  i = (size_t)((key * 0x9E3779B97F4A7C15ull) >> 20) & (m->cap - 1);
  while (m->keys[i] != SD_KEY_NONE && m->keys[i] != key)
    i = (i + 1) & (m->cap - 1);
  if (m->keys[i] == SD_KEY_NONE) {
    m->keys[i] = key;
    m->err[i] = e;
    m->n++;
  } else if (e > m->err[i]) {
    m->err[i] = e;
  }
}

static float leaf_err_get(const leaf_err_t *m, sd_key_t key)
{
  size_t i;
  if (m->cap == 0)
    return NAN;
  i = (size_t)((key * 0x9E3779B97F4A7C15ull) >> 20) & (m->cap - 1);
  while (m->keys[i] != SD_KEY_NONE) {
    if (m->keys[i] == key)
      return m->err[i];
    i = (i + 1) & (m->cap - 1);
  }
  return NAN;
}

static double dist3(sdr_vec3_t p, sdr_vec3_t q)
{
  double dx = p.x - q.x, dy = p.y - q.y, dz = p.z - q.z;
  return sqrt(dx * dx + dy * dy + dz * dz);
}

/* How one eye-ray segment a -> b relates to its line's segment in the box. */
enum { RAY_WHOLE, RAY_EYE_INSIDE, RAY_CLIPPED, RAY_EMPTY };

static int classify(const sdr_interp_t *ip, sdr_vec3_t a, sdr_vec3_t b, int *cls, double x[4])
{
  sdr_vec3_t d, la, lb;
  d.x = b.x - a.x, d.y = b.y - a.y, d.z = b.z - a.z;
  if (sdr_raymap_point(&ip->map, a, d, cls, x) != 0)
    return RAY_EMPTY;
  if (!sdr_raymap_segment(&ip->map, *cls, x, &la, &lb))
    return RAY_EYE_INSIDE; /* a segment of length > 0 whose line misses: only rounding */
  if (dist3(a, la) > ip->tol)
    return RAY_EYE_INSIDE;
  if (dist3(b, lb) > ip->tol)
    return RAY_CLIPPED;
  return RAY_WHOLE;
}

static double mean3(sdr_rgb_t c)
{
  return (c.r + c.g + c.b) / 3.0;
}

static void values_to_smoke(const sdr_interp_t *ip, const double *v, sdr_smoke_t *out)
{
  double c[6];
  int k;
  if (ip->channels == 2) {
    c[0] = c[1] = c[2] = v[0];
    c[3] = c[4] = c[5] = v[1];
  } else {
    for (k = 0; k < 6; k++)
      c[k] = v[k];
  }
  for (k = 0; k < 6; k++) {
    if (!(c[k] >= 0.0))
      c[k] = 0.0;
    if (k >= 3 && c[k] > 1.0)
      c[k] = 1.0;
  }
  out->color.r = c[0], out->color.g = c[1], out->color.b = c[2];
  out->opacity.r = c[3], out->opacity.g = c[4], out->opacity.b = c[5];
}

static long march(tls_t *t, const sdr_renderer_t *r, sdr_vec3_t a, sdr_vec3_t b, sdr_smoke_t *out)
{
  double t0 = now_seconds();
  long n = sdr_renderer_smoke(r, a, b, out);
  t->march_seconds += now_seconds() - t0;
  return n;
}

/* Record the final pass's ray in the pixel map (if kept). Each pixel is rendered by one thread,
 * so no lock is needed. */
static void note_ray(sdr_interp_t *ip, const tls_t *t, sdr_ray_kind_t kind, int cls,
                     const idx_answer_t *a, double ec, double eo)
{
  if (!ip->pixmap.px)
    return;
  sdr_pixmap_note(&ip->pixmap, t->px, t->py, t->pray, kind, a ? a->key : UINT64_MAX, cls,
                  a ? a->level : 0, a ? a->cracked : 0, (float)ec, (float)eo);
}

/* The renderer tells which pixel's ray comes next (render.h's ray_begin). */
static void interp_ray_begin(void *user, int x, int y, int ray)
{
  sdr_interp_t *ip = user;
  tls_t *t = get_tls(ip);
  if (t)
    t->px = x, t->py = y, t->pray = ray;
}

/* The smoke function plugged into the renderer (render.h). */
static long interp_smoke(void *user, const sdr_renderer_t *r, sdr_vec3_t a, sdr_vec3_t b,
                         sdr_smoke_t *out)
{
  sdr_interp_t *ip = user;
  tls_t *t = get_tls(ip);
  const index_t *tr;
  idx_answer_t res;
  double x[4], q0 = 0.0, s0 = 0.0, ec = NAN, eo = NAN;
  int timed;
  int cls, kind, interpolated = 0;
  long n = 0;
  if (!t)
    return -1;
  memset(out, 0, sizeof *out);
  kind = classify(ip, a, b, &cls, x);
  if (ip->phase == PHASE_REFINE) {
    if (kind != RAY_WHOLE)
      return 0;
    if (!(tr = get_index(ip, t, cls)))
      return -1;
    return index_query(t, tr, cls, x, SD_QUERY_REFINE, NULL) == SD_OK ? 0 : -1;
  }
  t->rays++;
  if (kind == RAY_EMPTY) {
    note_ray(ip, t, SDR_RAY_NO_MEDIA, -1, NULL, NAN, NAN);
    return 0;
  }
  if (kind == RAY_EYE_INSIDE || kind == RAY_CLIPPED) {
    if (kind == RAY_EYE_INSIDE)
      t->marched_eye_inside++;
    else
      t->marched_clipped++;
    note_ray(ip, t, kind == RAY_EYE_INSIDE ? SDR_RAY_EYE_INSIDE : SDR_RAY_CLIPPED, cls, NULL, NAN,
             NAN);
    return march(t, r, a, b, out);
  }
  if (!(tr = get_index(ip, t, cls)))
    return -1;
  /* The clock costs ~20 ns a read, a few % of a render at 4 M rays: time one query in
   * QUERY_TIMING_STRIDE (the same stride in every row, so the sample is systematic) and scale. */
  timed = ++t->untimed >= QUERY_TIMING_STRIDE;
  if (timed) {
    t->untimed = 0;
    q0 = now_seconds();
    s0 = t->sample_seconds;
  }
  if (index_query(t, tr, cls, x,
                  ip->o.mode == SDR_MODE_COMPATIBLE ? SD_QUERY_INTERPOLATE
                                                    : SD_QUERY_REFINE | SD_QUERY_INTERPOLATE,
                  &res) != SD_OK)
    return -1;
  if (timed)
    t->query_seconds +=
        QUERY_TIMING_STRIDE * ((now_seconds() - q0) - (t->sample_seconds - s0));
  if (res.answer == SD_ANSWER_INTERPOLATED) {
    values_to_smoke(ip, res.values, out);
    t->interpolated++;
    t->hanging += res.cracked != 0;
    interpolated = 1;
  } else if (res.answer == SD_ANSWER_DEPTH_STOP) {
    t->marched_depth++;
    n = march(t, r, a, b, out);
  } else {
    t->marched_not_final++;
    n = march(t, r, a, b, out);
  }
  if (ip->o.compare) {
    t->compared++;
    if (interpolated) {
      sdr_smoke_t truth;
      double c0 = now_seconds();
      sdr_renderer_smoke(r, a, b, &truth);
      ec = fabs(mean3(out->color) - mean3(truth.color));
      eo = fabs(mean3(out->opacity) - mean3(truth.opacity));
      t->ec_sum += ec;
      t->eo_sum += eo;
      if (ec > t->ec_max) t->ec_max = ec;
      if (eo > t->eo_max) t->eo_max = eo;
      pthread_mutex_lock(&ip->lock);
      leaf_err_note(&ip->leaf_err[cls], res.key, (float)ec);
      pthread_mutex_unlock(&ip->lock);
      t->compare_seconds += now_seconds() - c0;
    }
  }
  note_ray(ip, t,
           interpolated                              ? SDR_RAY_INTERPOLATED
           : res.answer == SD_ANSWER_DEPTH_STOP ? SDR_RAY_DEPTH_STOP
                                                     : SDR_RAY_NOT_FINAL,
           cls, &res, ec, eo);
  return n;
}

int sdr_interp_new(const sdr_renderer_t *r, const sdr_interp_opts_t *o, sdr_interp_t **out,
                   char *err, size_t errlen)
{
  const sdr_scene_t *s = sdr_renderer_scene(r);
  sdr_interp_t *ip;
  int c;
  *out = NULL;
  if (!s->media.present) {
    snprintf(err, errlen, "the scene has no media: nothing to interpolate (use mode march)");
    return -1;
  }
  if (o->mode != SDR_MODE_COMPATIBLE && o->mode != SDR_MODE_ON_DEMAND && o->mode != SDR_MODE_NONE) {
    snprintf(err, errlen, "interpolation needs mode compatible, on_demand or none");
    return -1;
  }
  if (o->index != SDR_INDEX_SDTREE && o->index != SDR_INDEX_KDTREE) {
    snprintf(err, errlen, "unknown index %d", (int)o->index);
    return -1;
  }
  if (o->index == SDR_INDEX_KDTREE && o->mode == SDR_MODE_COMPATIBLE) {
    snprintf(err, errlen, "the kd-tree has no compatible mode (a kd-tree cannot be made "
                          "conforming): use mode on_demand or none");
    return -1;
  }
  if (o->index == SDR_INDEX_KDTREE && o->cache_bytes > 0) {
    snprintf(err, errlen, "the kd-tree has no cache budget (no LRU): the sd-tree only");
    return -1;
  }
  if (!(o->threshold > 0.0) || o->depth < 1 || o->depth > SD_MAX_LEVEL || o->passes < 1 ||
      o->passes > 3 || !(o->weight_color >= 0.0) || !(o->weight_opacity >= 0.0) ||
      o->max_refine_passes < 1 || !(o->min_extent >= 0.0 && o->min_extent <= 1.0)) {
    snprintf(err, errlen, "bad interpolation options (threshold > 0, depth 1..%d, passes 1..3)",
             SD_MAX_LEVEL);
    return -1;
  }
  ip = calloc(1, sizeof *ip);
  if (!ip) {
    snprintf(err, errlen, "out of memory");
    return -1;
  }
  ip->r = r;
  ip->o = *o;
  if (sdr_raymap_init(&ip->map, s->media.box_min, s->media.box_max) != 0) {
    free(ip);
    snprintf(err, errlen, "the media box is empty or not finite");
    return -1;
  }
  ip->channels = smoke_is_grey(s) ? 2 : 6;
  /* the guard is a minimum leaf size only under the max distance (see tree_params) */
  ip->guard = o->min_extent > 0.0 && o->distance == SD_DISTANCE_MAX ? 4 : 0;
  ip->tol = 1e-7 * dist3(s->media.box_min, s->media.box_max);
  for (c = 0; c < SDR_RAYMAP_CLASSES; c++) {
    ip->ctx[c].ip = ip;
    ip->ctx[c].cls = c;
  }
  if (pthread_mutex_init(&ip->lock, NULL) != 0) {
    free(ip);
    snprintf(err, errlen, "cannot create a mutex");
    return -1;
  }
  if (pthread_key_create(&ip->key, NULL) != 0) {
    pthread_mutex_destroy(&ip->lock);
    free(ip);
    snprintf(err, errlen, "cannot create a thread key");
    return -1;
  }
  *out = ip;
  return 0;
}

void sdr_interp_destroy(sdr_interp_t *ip)
{
  int c;
  tls_t *t;
  if (!ip)
    return;
  for (c = 0; c < SDR_RAYMAP_CLASSES; c++) {
    index_destroy(&ip->idx[c]);
    sd_verts_destroy(ip->memo[c]);
    free(ip->leaf_err[c].keys);
    free(ip->leaf_err[c].err);
  }
  sdr_pixmap_free(&ip->pixmap);
  while ((t = ip->tls_list)) {
    ip->tls_list = t->next;
    free(t);
  }
  pthread_key_delete(ip->key);
  pthread_mutex_destroy(&ip->lock);
  free(ip);
}

int sdr_interp_eye_inside(const sdr_interp_t *ip, const sdr_renderer_t *r)
{
  sdr_vec3_t o, d;
  sdr_renderer_eye_ray(r, 0.5, 0.5, &o, &d);
  return o.x >= ip->map.lo[0] && o.x <= ip->map.hi[0] && o.y >= ip->map.lo[1] &&
         o.y <= ip->map.hi[1] && o.z >= ip->map.lo[2] && o.z <= ip->map.hi[2];
}

static uint64_t total_bisections(const sdr_interp_t *ip, int *trees)
{
  uint64_t b = 0;
  int c;
  *trees = 0;
  for (c = 0; c < SDR_RAYMAP_CLASSES; c++) {
    idx_stats_t st;
    if (index_stats(ip, c, &st, NULL)) {
      b += st.bisections;
      ++*trees;
    }
  }
  return b;
}

/* Zero the per-thread counters. The thread-local tree pointers go stale when trees are replaced
 * (load: keep_trees 0); the cursors are reset in any case (a cheap miss at the next query). */
static void reset_counters(sdr_interp_t *ip, int keep_trees)
{
  tls_t *t;
  for (t = ip->tls_list; t; t = t->next) {
    tls_t *next = t->next;
    index_t idx[SDR_RAYMAP_CLASSES];
    int c;
    memcpy(idx, t->idx, sizeof idx);
    memset(t, 0, sizeof *t);
    t->next = next;
    if (keep_trees)
      memcpy(t->idx, idx, sizeof idx);
    for (c = 0; c < SDR_RAYMAP_CLASSES; c++) {
      sd_tree_cursor_init(&t->cur[c]);
      sd_kdtree_cursor_init(&t->kcur[c]);
    }
  }
}

int sdr_interp_render(sdr_interp_t *ip, const sdr_renderer_t *r, const sdr_render_opts_t *o,
                      sdr_image_t *img, sdr_render_stats_t *st, char *err, size_t errlen)
{
  sdr_render_opts_t ro;
  sdr_render_stats_t tmp_st;
  double t0 = now_seconds();
  int refine_passes = 0, pass;
  if (o)
    ro = *o;
  else
    sdr_render_opts_init(&ro);
  ro.smoke = interp_smoke;
  ro.smoke_user = ip;
  ro.ray_begin = ip->o.record_pixels ? interp_ray_begin : NULL;
  if (ip->o.record_pixels) {
    const sdr_settings_t *set = &sdr_renderer_scene(r)->settings;
    sdr_pixmap_free(&ip->pixmap);
    if (sdr_pixmap_init(&ip->pixmap, (uint32_t)set->width, (uint32_t)set->height,
                        (uint32_t)set->rays_per_pixel, err, errlen) != 0)
      return -1;
    if (ip->o.compare)
      ip->pixmap.flags |= SDR_PIXMAP_ERRORS;
  }
  reset_counters(ip, 1);
  ip->passes = 0;
  ip->refine_seconds = 0.0;
  if (ip->o.mode == SDR_MODE_ON_DEMAND || ip->o.index == SDR_INDEX_KDTREE)
    refine_passes = ip->o.passes - 1; /* the kd-tree's none is its on-demand (interp.h) */
  else if (ip->o.mode == SDR_MODE_COMPATIBLE && ip->refined_for != r)
    refine_passes = ip->o.max_refine_passes;
  ip->phase = PHASE_REFINE;
  for (pass = 0; pass < refine_passes; pass++) {
    sdr_image_t scratch = {0, 0, NULL};
    sdr_render_opts_t rp = ro;
    int compat = ip->o.mode == SDR_MODE_COMPATIBLE, trees0 = 0, trees1 = 0, rc;
    /* O(nodes): only compatible mode needs it (many crops of one frame render many passes) */
    uint64_t b0 = compat ? total_bisections(ip, &trees0) : 0, b1;
    rp.progress = NULL; /* the bar shows the final pass */
    /* The conforming mesh depends on every ray of the image (the closure of one ray's
     * bisections reaches its neighbours'), so a crop in compatible mode refines for the whole
     * image: its pixels are then those of the whole render. */
    if (ip->o.mode == SDR_MODE_COMPATIBLE && ip->o.index == SDR_INDEX_SDTREE)
      memset(rp.region, 0, sizeof rp.region);
    rc = sdr_render_with(r, &rp, &scratch, &tmp_st, err, errlen);
    sdr_image_free(&scratch);
    ip->passes++;
    if (rc != 0)
      return -1;
    b1 = compat ? total_bisections(ip, &trees1) : 0;
    /* compatible: stable when a pass neither bisected nor made a tree */
    if (compat && b1 == b0 && trees1 == trees0)
      break;
  }
  if (ip->o.mode == SDR_MODE_COMPATIBLE)
    ip->refined_for = r;
  ip->refine_seconds = now_seconds() - t0;
  ip->phase = PHASE_FINAL; /* the counters go on: sampling time covers every pass */
  if (sdr_render_with(r, &ro, img, st, err, errlen) != 0)
    return -1;
  ip->passes++;
  ip->seconds = now_seconds() - t0;
  if (st)
    st->seconds = ip->seconds;
  return 0;
}

void sdr_interp_stats(const sdr_interp_t *ip, sdr_interp_stats_t *st)
{
  const tls_t *t;
  int c;
  memset(st, 0, sizeof *st);
  st->index = ip->o.index;
  st->channels = ip->channels;
  st->passes = ip->passes;
  st->seconds = ip->seconds;
  st->refine_seconds = ip->refine_seconds;
  for (c = 0; c < SDR_RAYMAP_CLASSES; c++) {
    idx_stats_t ts;
    sd_crack_stats_t cs;
    if (!index_stats(ip, c, &ts, &cs))
      continue;
    st->trees++;
    st->samples += ts.samples;
    st->discarded_samples += ts.discarded;
    st->resamples += ts.resamples;
    st->nodes += ts.nodes;
    st->leaves += ts.leaves;
    st->final_leaves += ts.final_leaves;
    st->vertices += ts.vertices;
    st->bisections += ts.bisections;
    st->prunes += ts.prunes;
    st->bytes += ts.bytes;
    st->peak_bytes += ts.peak_bytes;
    if (ts.max_level > st->max_level)
      st->max_level = ts.max_level;
    st->cracks.final_leaves += cs.final_leaves;
    st->cracks.cracked_leaves += cs.cracked_leaves;
    st->cracks.answered += cs.answered;
    st->cracks.cracked_answers += cs.cracked_answers;
  }
  for (c = 0; c < SDR_RAYMAP_CLASSES; c++)
    if (ip->memo[c]) {
      st->memo_vertices += sd_verts_count(ip->memo[c]);
      st->memo_bytes += sd_verts_bytes(ip->memo[c]);
    }
  for (t = ip->tls_list; t; t = t->next) {
    st->reused_samples += (uint64_t)t->memo_hits;
    st->new_samples += (uint64_t)t->sampled; /* the callback's calls: every vertex sample */
    st->rays += t->rays;
    st->interpolated += t->interpolated;
    st->marched_depth += t->marched_depth;
    st->marched_not_final += t->marched_not_final;
    st->marched_eye_inside += t->marched_eye_inside;
    st->marched_clipped += t->marched_clipped;
    st->hanging_answers += t->hanging;
    st->sample_seconds += t->sample_seconds;
    st->query_seconds += t->query_seconds;
    st->march_seconds += t->march_seconds;
    st->compared += t->compared;
    st->err_color_sum += t->ec_sum;
    st->err_opacity_sum += t->eo_sum;
    if (t->ec_max > st->err_color_max) st->err_color_max = t->ec_max;
    if (t->eo_max > st->err_opacity_max) st->err_opacity_max = t->eo_max;
    st->compare_seconds += t->compare_seconds;
  }
}

void sdr_interp_counters(const sdr_interp_t *ip, sdr_interp_stats_t *st)
{
  const tls_t *t;
  memset(st, 0, sizeof *st);
  st->index = ip->o.index;
  st->channels = ip->channels;
  st->passes = ip->passes;
  st->seconds = ip->seconds;
  st->refine_seconds = ip->refine_seconds;
  for (t = ip->tls_list; t; t = t->next) {
    st->new_samples += (uint64_t)t->sampled;
    st->reused_samples += (uint64_t)t->memo_hits;
    st->rays += t->rays;
    st->interpolated += t->interpolated;
    st->marched_depth += t->marched_depth;
    st->marched_not_final += t->marched_not_final;
    st->marched_eye_inside += t->marched_eye_inside;
    st->marched_clipped += t->marched_clipped;
    st->hanging_answers += t->hanging;
  }
}

/* Compatible mode: move the samples of every tree into the memo and drop the trees, so that the
 * next render refines its mesh from the roots (answering samples from the memo). 0, or -1 out of
 * memory (nothing lost: the trees that were not moved yet are kept). */
static int trees_to_memo(sdr_interp_t *ip)
{
  int c;
  for (c = 0; c < SDR_RAYMAP_CLASSES; c++) {
    const sd_verts_t *v;
    size_t cur = 0;
    sd_key_t key;
    const float *vals;
    int k = ip->channels + ip->guard;
    if (!ip->idx[c].sd)
      continue;
    v = sd_tree_verts(ip->idx[c].sd);
    if (!ip->memo[c] && sd_verts_new(k, sd_verts_count(v), NULL, &ip->memo[c]) != SD_OK)
      return -1;
    if (sd_verts_reserve(ip->memo[c], sd_verts_count(v)) != SD_OK)
      return -1;
    while ((vals = sd_verts_next(v, &cur, &key)) != NULL) {
      float *dst;
      int created;
      if (sd_verts_insert(ip->memo[c], key, &dst, &created) != SD_OK)
        return -1;
      if (created)
        memcpy(dst, vals, (size_t)k * sizeof *dst);
    }
    index_destroy(&ip->idx[c]);
  }
  reset_counters(ip, 0);
  return 0;
}

int sdr_interp_new_frame(sdr_interp_t *ip, char *err, size_t errlen)
{
  ip->refined_for = NULL;
  if (ip->o.mode != SDR_MODE_COMPATIBLE || ip->o.index != SDR_INDEX_SDTREE)
    return 0;
  if (trees_to_memo(ip) != 0) {
    snprintf(err, errlen, "out of memory for the samples kept across frames");
    return -1;
  }
  return 0;
}

const sd_tree_t *sdr_interp_tree(const sdr_interp_t *ip, int cls)
{
  return cls >= 0 && cls < SDR_RAYMAP_CLASSES ? ip->idx[cls].sd : NULL;
}

const struct sdr_pixmap *sdr_interp_pixmap(const sdr_interp_t *ip)
{
  return ip->pixmap.px ? &ip->pixmap : NULL;
}

const sd_kdtree_t *sdr_interp_kdtree(const sdr_interp_t *ip, int cls)
{
  return cls >= 0 && cls < SDR_RAYMAP_CLASSES ? ip->idx[cls].kd : NULL;
}

/* ---- files -------------------------------------------------------------------------------- */

static const char *const class_suffix[SDR_RAYMAP_CLASSES] = {"px", "nx", "py", "ny", "pz", "nz"};

typedef struct aux_ctx {
  const leaf_err_t *m;
} aux_ctx_t;

static float node_aux(void *user, const sd_node_t *node)
{
  const aux_ctx_t *a = user;
  return leaf_err_get(a->m, node->key);
}

static int dump_one(const sdr_interp_t *ip, int c, const char *path, char *err, size_t errlen)
{
  aux_ctx_t a;
  char msg[512];
  a.m = &ip->leaf_err[c];
  if (sd_tree_dump(ip->idx[c].sd, path, node_aux, &a, msg, sizeof msg) != SD_OK) {
    snprintf(err, errlen, "%s: %s", path, msg);
    return -1;
  }
  return 0;
}

static int class_path(char *buf, size_t n, const char *prefix, int c)
{
  int k = snprintf(buf, n, "%s.%s", prefix, class_suffix[c]);
  return k > 0 && (size_t)k < n ? 0 : -1;
}

int sdr_interp_save(const sdr_interp_t *ip, const char *prefix, char *err, size_t errlen)
{
  char path[4096];
  int c, n = 0;
  if (no_kd_files(ip, "--save-tree", err, errlen) != 0)
    return -1;
  for (c = 0; c < SDR_RAYMAP_CLASSES; c++) {
    if (!ip->idx[c].sd)
      continue;
    if (class_path(path, sizeof path, prefix, c) != 0) {
      snprintf(err, errlen, "%s: file name too long", prefix);
      return -1;
    }
    if (dump_one(ip, c, path, err, errlen) != 0)
      return -1;
    n++;
  }
  return n;
}

int sdr_interp_load(sdr_interp_t *ip, const char *prefix, char *err, size_t errlen)
{
  char path[4096];
  int c, n = 0;
  if (no_kd_files(ip, "--load-tree", err, errlen) != 0)
    return -1;
  for (c = 0; c < SDR_RAYMAP_CLASSES; c++) {
    sd_tree_params_t p;
    sd_tree_t *t;
    char msg[512];
    FILE *f;
    if (class_path(path, sizeof path, prefix, c) != 0) {
      snprintf(err, errlen, "%s: file name too long", prefix);
      return -1;
    }
    if (!(f = fopen(path, "rb")))
      continue;
    fclose(f);
    tree_params(ip, c, &p);
    if (sd_tree_load(path, &p, &t, msg, sizeof msg) != SD_OK) {
      snprintf(err, errlen, "%s: %s", path, msg);
      return -1;
    }
    if (sd_tree_params(t)->channels != ip->channels + ip->guard) {
      snprintf(err, errlen, "%s: the tree has %d channels, this scene and options need %d", path,
               sd_tree_params(t)->channels, ip->channels + ip->guard);
      sd_tree_destroy(t);
      return -1;
    }
    sd_tree_destroy(ip->idx[c].sd);
    ip->idx[c].sd = t;
    n++;
  }
  reset_counters(ip, 0);
  /* compatible: the loaded trees supply samples, the mesh is refined for the image (so the
   * image is that of a render from scratch, whatever trees were loaded) */
  if (sdr_interp_new_frame(ip, err, errlen) != 0)
    return -1;
  return n;
}

int sdr_interp_dump(const sdr_interp_t *ip, const char *path, int *cls, char *err, size_t errlen)
{
  int c, best = -1;
  uint64_t most = 0;
  if (no_kd_files(ip, "--dump", err, errlen) != 0)
    return -1;
  for (c = 0; c < SDR_RAYMAP_CLASSES; c++)
    if (ip->idx[c].sd) {
      sd_tree_stats_t st;
      sd_tree_stats(ip->idx[c].sd, &st);
      if (best < 0 || st.queries > most)
        best = c, most = st.queries;
    }
  if (best < 0) {
    snprintf(err, errlen, "%s: no tree to dump (no ray met the media box)", path);
    return -1;
  }
  if (cls)
    *cls = best;
  if (dump_one(ip, best, path, err, errlen) != 0)
    return -1;
  if (ip->pixmap.px) {
    char mp[4096];
    sd_tree_stats_t st;
    int k = snprintf(mp, sizeof mp, "%s.pixels", path);
    if (k < 0 || (size_t)k >= sizeof mp) {
      snprintf(err, errlen, "%s: file name too long", path);
      return -1;
    }
    sd_tree_stats(ip->idx[best].sd, &st);
    /* a const interp: the map's header is filled on a copy of the struct, records shared */
    {
      sdr_pixmap_t m = ip->pixmap;
      m.dump_class = best;
      m.dump_nodes = st.nodes;
      m.dump_vertices = st.vertices;
      if (sdr_pixmap_write(&m, mp, err, errlen) != 0)
        return -1;
    }
  }
  return 0;
}
