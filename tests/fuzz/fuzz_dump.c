/* fuzz_dump.c: libFuzzer target for the tree dump loader (libsd/src/dump.c), versions 1 and 2.
 *
 * Each input is loaded twice through the in-memory entry sd__tree_load_bytes: once as it is
 * (nearly every mutation then stops at the FNV-1a checksum), and once with its last 8 bytes
 * replaced by the correct checksum, so that mutations reach the field checks and the tree
 * invariants behind it. A loaded tree must pass sd_tree_check, report its stats and cracks, and
 * answer interpolate-only queries (no sampler: p is NULL, as sdinspect opens dumps) without a
 * crash; a rejected one must say why. A third pass forges: it overwrites fields the input's
 * first bytes choose with values at the edge of validity (infinities, NaN, huge and denormal
 * numbers, keys outside the lattice or past the deepest level), recomputes the checksum and
 * loads that: every field check, not only the checksum, must hold the line. The first byte picks
 * the valid dump it starts from: version 1 (domain, weights, threshold, depth, modes, node keys,
 * flags, errors, aux values, vertex keys and values) or version 2 (the same header fields,
 * structure bits, payload bytes and floats, vertex values, extra vertex keys). A tree that loads
 * must also dump and load back (every dump libsd writes loads), a version-2 file that loads must
 * dump back to its own bytes (the format has one encoding per tree), and the tree must answer
 * NULL for vertices off the lattice. Built and run by tests/fuzz/fuzz.mk; by hand:
 *   make build/fuzz/fuzz_dump && nice -n 19 build/fuzz/fuzz_dump -max_len=65536 \
 *     -max_total_time=300 build/fuzz/work/dump tests/fuzz/corpus/dump
 */
#include <float.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "sd/sd_tree.h"
#include "internal.h"
#include "tree_internal.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

static uint64_t fnv1a(const unsigned char *p, size_t n)
{
  uint64_t h = 14695981039346656037ULL;
  size_t i;
  for (i = 0; i < n; i++) {
    h ^= p[i];
    h *= 1099511628211ULL;
  }
  return h;
}

static float aux_loaded(void *user, const sd_node_t *n)
{
  return sd_tree_node_aux((const sd_tree_t *)user, n->key);
}

static void exercise(const unsigned char *data, size_t size, int round_trip)
{
  sd_tree_t *t = NULL;
  char err[512];
  sd_status_t st;
  err[0] = '\0';
  st = sd__tree_load_bytes(data, size, "fuzz.dump", NULL, &t, err, sizeof err);
  if (st != SD_OK) {
    if (t != NULL || err[0] == '\0') {
      fprintf(stderr, "fuzz_dump: rejected (%d) without a message or with a tree\n", (int)st);
      abort();
    }
    return;
  }
  if (sd_tree_check(t, err, sizeof err) != SD_OK) {
    fprintf(stderr, "fuzz_dump: a loaded tree fails its check: %s\n", err);
    abort();
  }
  if (size > 12 && data[8] == 2) {
    /* a version-2 file that loads is the one encoding of its tree (before the queries below
     * change its counters) */
    unsigned char *bytes = NULL;
    size_t n = 0, cap = 0;
    const int has_aux = (data[20] & 1) != 0;
    st = sd__tree_dump_bytes(t, "fuzz.dump", has_aux ? aux_loaded : NULL, t, &bytes, &n, &cap,
                             err, sizeof err);
    if (st == SD_OK && (n != size || memcmp(bytes, data, size) != 0)) {
      fprintf(stderr, "fuzz_dump: a version-2 file loads but dumps back to other bytes\n");
      abort();
    }
    if (st == SD_OK)
      sd__free(sd_allocator_default(), bytes, cap);
  }
  {
    sd_tree_stats_t ts;
    sd_crack_stats_t cs;
    const sd_tree_params_t *p = sd_tree_params(t);
    sd_tree_cursor_t cur;
    int q, k;
    sd_tree_stats(t, &ts);
    sd_tree_cracks(t, &cs);
    sd_tree_cursor_init(&cur);
    /* points spread over the domain, from the input's bytes: interpolation needs no sampler */
    for (q = 0; q < 16; q++) {
      double x[SD_DIM];
      sd_query_result_t r;
      for (k = 0; k < SD_DIM; k++) {
        double u = (double)data[(size_t)(q * SD_DIM + k) % size] / 255.0;
        x[k] = p->domain_lo[k] + u * (p->domain_hi[k] - p->domain_lo[k]);
      }
      st = sd_tree_query_cursor(t, x, SD_QUERY_INTERPOLATE, &cur, &r);
      if (st == SD_OK && r.answer == SD_ANSWER_INTERPOLATED) {
        for (k = 0; k < p->channels; k++) {
          if (!isfinite(r.values[k])) {
            fprintf(stderr, "fuzz_dump: a loaded tree interpolates a non-finite value\n");
            abort();
          }
        }
      }
    }
  }
  {
    /* off the lattice: no vertex (16-bit keys would wrap onto a real one) */
    sd_coord_t off[SD_DIM] = {0};
    off[0] = 4 * SD_N;
    if (sd_tree_vertex(t, off) != NULL) {
      fprintf(stderr, "fuzz_dump: a vertex off the lattice\n");
      abort();
    }
  }
  if (round_trip) {
    /* every dump written loads back (in memory: the bytes sd_tree_dump writes) */
    unsigned char *bytes = NULL;
    size_t n = 0, cap = 0;
    sd_tree_t *u = NULL;
    st = sd__tree_dump_bytes(t, "fuzz.dump", NULL, NULL, &bytes, &n, &cap, err, sizeof err);
    if (st == SD_OK && sd__tree_load_bytes(bytes, n, "fuzz.dump", NULL, &u, err, sizeof err) !=
                           SD_OK) {
      fprintf(stderr, "fuzz_dump: a dump of a loaded tree does not load: %s\n", err);
      abort();
    }
    if (st == SD_OK)
      sd__free(sd_allocator_default(), bytes, cap);
    sd_tree_destroy(u);
  }
  sd_tree_destroy(t);
}

static float aux_half(void *user, const sd_node_t *n)
{
  (void)user;
  return (n->key & 3) ? 0.5f : NAN;
}

static void put_le(unsigned char *p, uint64_t v, int bytes)
{
  int i;
  for (i = 0; i < bytes; i++)
    p[i] = (unsigned char)(v >> (8 * i));
}

static uint64_t get_le(const unsigned char *p, int bytes)
{
  uint64_t v = 0;
  int i;
  for (i = 0; i < bytes; i++)
    v |= (uint64_t)p[i] << (8 * i);
  return v;
}

/* Values at the edge of validity, by kind. */
static uint64_t edge_f64(unsigned k)
{
  static const double v[] = {HUGE_VAL, -HUGE_VAL, NAN, DBL_MAX, -DBL_MAX, 4.9e-324, 0.0, -0.0,
                             1e308, -1e308, 1e-310, 1e300, -1e300, 1e-300, 32768.0, 1.0};
  uint64_t b;
  memcpy(&b, &v[k % (sizeof v / sizeof v[0])], 8);
  return b;
}

static uint64_t edge_f32(unsigned k)
{
  static const float v[] = {INFINITY, -INFINITY, NAN, FLT_MAX, -FLT_MAX, 1e-45f, 0.0f, -0.0f,
                            -1.0f, 1e38f, -1e-38f, 2.0f};
  uint32_t b;
  memcpy(&b, &v[k % (sizeof v / sizeof v[0])], 4);
  return b;
}

static uint64_t edge_u32(unsigned k)
{
  static const uint32_t v[] = {0u, 1u, 2u, 3u, 40u, SD_MAX_LEVEL, SD_MAX_LEVEL + 1u, 63u, 64u,
                               0x7fffffffu, 0x80000000u, 0xffffffffu};
  return v[k % (sizeof v / sizeof v[0])];
}

/* A vertex key with an axis outside [0, SD_N], a node key past the deepest level, and others. */
static uint64_t edge_key(unsigned k, uint64_t was)
{
  const int axis = (int)(k / 8) % SD_DIM;
  switch (k % 8) {
  case 0: return SD_KEY_NONE;
  case 1: return (was & ~((uint64_t)0xffff << (16 * axis))) | ((uint64_t)(SD_N + 1) << (16 * axis));
  case 2: return (was & ~((uint64_t)0xffff << (16 * axis))) | ((uint64_t)0xffff << (16 * axis));
  case 3: return (uint64_t)(SD_MAX_LEVEL + 1) << (SD_SIG_BITS + SD_DIM * SD_KEY_QBITS_RAW);
  case 4: return (uint64_t)63 << (SD_SIG_BITS + SD_DIM * SD_KEY_QBITS_RAW);
  case 5: return was + 1;
  case 6: return was ^ ((uint64_t)1 << 62);
  default: return 0;
  }
}

/* The header fields every version has, edited: 1 if edit c was one of them. */
static int forge_header(unsigned char *d, unsigned c, unsigned v, size_t which, uint32_t channels)
{
  const size_t dom = 24, w = dom + 16 * SD_DIM, after = w + 4 * channels;
  switch (c % 12) {
  case 0: put_le(d + dom + 8 * (which % (2 * SD_DIM)), edge_f64(v), 8); return 1;
  case 1: put_le(d + w + 4 * (which % channels), edge_f32(v), 4); return 1;
  case 2: put_le(d + after + 4, edge_f64(v), 8); return 1;              /* threshold */
  case 3: put_le(d + after + 12, edge_u32(v), 4); return 1;             /* max_depth */
  case 4: put_le(d + after + 16, edge_f64(v), 8); return 1;             /* min_cell */
  case 5: put_le(d + after + 24 + 4 * (which % 3), edge_u32(v), 4); return 1; /* modes */
  case 6: put_le(d + after, edge_u32(v), 4); return 1;                  /* distance */
  default: return 0;
  }
}

/* Version 2's sections (docs/dump-format.md), edited: structure bits, payload bytes and floats at
 * any offset, vertex values, extra vertex keys. 0 if d is not laid out as a version-2 dump. */
static int forge_v2(unsigned char *d, size_t size, const unsigned char *choice, size_t nchoice,
                    uint32_t channels)
{
  const size_t hb = 24 + 16 * SD_DIM + 4 * channels + 36 + 64 + 32;
  uint64_t nn, nv, nx, np;
  size_t p_at, v_at, x_at, i;
  unsigned edits;
  if (size < hb + 8)
    return 0;
  nn = get_le(d + hb - 32, 8);
  nv = get_le(d + hb - 24, 8);
  nx = get_le(d + hb - 16, 8);
  np = get_le(d + hb - 8, 8);
  if (nn > 8 * size || nv > size || nx > nv || np > size ||
      hb + (nn + 7) / 8 + np + nv * 4 * channels + nx * 8 + 8 != size)
    return 0;
  p_at = hb + (size_t)((nn + 7) / 8);
  v_at = p_at + (size_t)np;
  x_at = v_at + (size_t)((nv - nx) * 4 * channels);
  edits = nchoice / 3 < 8 ? (unsigned)(nchoice / 3) : 8;
  for (i = 0; i < edits; i++) {
    const unsigned c = choice[3 * i], v = choice[3 * i + 1];
    const size_t which = choice[3 * i + 2] | (size_t)v << 8;
    if (forge_header(d, c, v, which, channels))
      continue;
    switch (c % 12) {
    case 7:
      if (nn) {
        const size_t bit = which % (size_t)nn;
        d[hb + bit / 8] ^= (unsigned char)(1u << (bit % 8)); /* refined <-> leaf */
      }
      break;
    case 8:
      if (np)
        d[p_at + which % np] = (unsigned char)v; /* a gap, flags or float byte */
      break;
    case 9:
      if (np >= 4)
        put_le(d + p_at + which % (np - 3), edge_f32(v), 4);
      break;
    case 10:
      if (nx) {
        unsigned char *r = d + x_at + (8 + 4 * channels) * (which % nx);
        put_le(r, edge_key(v, get_le(r, 8)), 8);
        break;
      }
      /* fall through: no extra vertex, a value instead */
    default:
      if (nv > nx)
        put_le(d + v_at + 4 * (which % ((nv - nx) * channels)), edge_f32(v), 4);
      break;
    }
  }
  return 1;
}

/* Overwrite fields of dump d with edge values, the fields and values chosen by the bytes of
 * choice (3 per edit, up to 8 edits); 0 if d is not laid out as a dump. */
static int forge(unsigned char *d, size_t size, const unsigned char *choice, size_t nchoice)
{
  uint32_t channels, flags;
  size_t hb, node_rec, vert_rec, nn, nv, i, dom, w, after;
  unsigned edits;
  if (size < 24 + 8 || memcmp(d, "sd-tree\n", 8) != 0)
    return 0;
  channels = (uint32_t)get_le(d + 16, 4);
  flags = (uint32_t)get_le(d + 20, 4);
  if (channels < 1 || channels > SD_MAX_CHANNELS || (flags & ~1u))
    return 0;
  if (get_le(d + 8, 4) == 2)
    return forge_v2(d, size, choice, nchoice, channels);
  dom = 24;
  w = dom + 16 * SD_DIM;
  after = w + 4 * channels;
  hb = after + 4 + 8 + 4 + 8 + 4 + 4 + 4 + 64 + 16;
  node_rec = 20 + (flags & 1u ? 4 : 0);
  vert_rec = 8 + 4 * (size_t)channels;
  if (size < hb + 8)
    return 0;
  nn = (size_t)get_le(d + hb - 16, 8);
  nv = (size_t)get_le(d + hb - 8, 8);
  if (nn > size / node_rec || nv > size / vert_rec || hb + nn * node_rec + nv * vert_rec + 8 != size)
    return 0;
  edits = nchoice / 3 < 8 ? (unsigned)(nchoice / 3) : 8;
  for (i = 0; i < edits; i++) {
    const unsigned c = choice[3 * i], v = choice[3 * i + 1];
    const size_t which = choice[3 * i + 2];
    if (forge_header(d, c, v, which, channels))
      continue;
    switch (c % 12) {
    case 7:
      if (nn) {
        unsigned char *r = d + hb + node_rec * (which % nn);
        put_le(r, edge_key(v, get_le(r, 8)), 8);
      }
      break;
    case 8:
      if (nn) {
        unsigned char *r = d + hb + node_rec * (which % nn);
        if (v & 1)
          put_le(r + 8, edge_u32(v >> 1), 4); /* flags */
        else
          put_le(r + 12, edge_f32(v >> 1), 4); /* e(S) */
      }
      break;
    case 9:
      if (nn && (flags & 1u))
        put_le(d + hb + node_rec * (which % nn) + 20, edge_f32(v), 4); /* aux */
      break;
    case 10:
      if (nv) {
        unsigned char *r = d + hb + nn * node_rec + vert_rec * (which % nv);
        put_le(r, edge_key(v, get_le(r, 8)), 8);
      }
      break;
    default:
      if (nv) {
        unsigned char *r = d + hb + nn * node_rec + vert_rec * (which % nv);
        put_le(r + 8 + 4 * (v % channels), edge_f32(v / channels), 4);
      }
      break;
    }
  }
  return 1;
}

static int sample_smooth(void *user, const double x[SD_DIM], float *out)
{
  double v = 1.0;
  int j;
  (void)user;
  for (j = 0; j < SD_DIM; j++)
    v *= cos(1.9 * x[j] + 0.4 * j);
  out[0] = (float)(0.5 + 0.4 * v);
  out[1] = (float)(0.3 + 0.2 * x[0]);
  return 0;
}

/* Valid dumps with aux values, versions 1 and 2, made once: the forger's starting points, so
 * that its edits meet a file that is valid everywhere else. */
static unsigned char *pristine[2];
static size_t pristine_n[2];

static void make_pristine(void)
{
  sd_tree_params_t p;
  sd_tree_t *t = NULL;
  size_t cap;
  int q, j;
  sd_tree_params_init(&p);
  p.channels = 2;
  p.sample = sample_smooth;
  p.threshold = 0.05;
  p.max_depth = 10; /* small: every input loads, checks and round-trips it */
  if (sd_tree_new(&p, &t, NULL, 0) != SD_OK)
    abort();
  for (q = 0; q < 12; q++) {
    double x[SD_DIM];
    for (j = 0; j < SD_DIM; j++)
      x[j] = -0.9 + 1.8 * (double)((q * 7 + j * 3) % 11) / 10.0;
    sd_tree_query(t, x, SD_QUERY_REFINE, NULL);
  }
  for (j = 0; j < 2; j++)
    if (sd__tree_dump_version(t, "pristine", aux_half, NULL, (uint32_t)(j + 1), &pristine[j],
                              &pristine_n[j], &cap, NULL, 0) != SD_OK)
      abort();
  sd_tree_destroy(t);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
  exercise(data, size, 0);
  if (size > 8) {
    unsigned char *fixed = malloc(size);
    uint64_t h;
    int i;
    if (fixed == NULL) return 0;
    memcpy(fixed, data, size);
    h = fnv1a(fixed, size - 8);
    for (i = 0; i < 8; i++) fixed[size - 8 + i] = (unsigned char)(h >> (8 * i));
    exercise(fixed, size, 1);
    free(fixed);
  }
  /* forged: a valid dump (the first byte picks its version) with edge values where the input's
   * bytes say, resealed */
  if (!pristine[0])
    make_pristine();
  if (size > 0) {
    const int k = data[0] & 1;
    const size_t pn = pristine_n[k];
    unsigned char *f = malloc(pn);
    uint64_t h;
    int i;
    if (f == NULL) return 0;
    memcpy(f, pristine[k], pn);
    if (forge(f, pn, data + 1, size - 1)) {
      h = fnv1a(f, pn - 8);
      for (i = 0; i < 8; i++) f[pn - 8 + i] = (unsigned char)(h >> (8 * i));
      exercise(f, pn, 1);
    }
    free(f);
  }
  return 0;
}
