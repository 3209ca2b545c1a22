/* test_dump.c: the tree dump, versions 2 (written) and 1 (still read): dump -> load -> dump is
 * byte-identical, also across versions, the loaded tree holds the same nodes and vertices and
 * answers as the original, in every mode and for trees the LRU cache pruned or whose samples
 * failed; a version-2 dump stores no vertex key for any tree libsd builds (its vertices are those
 * of the nodes); and damaged or hostile files (every truncation, random bit flips, forged fields
 * with a recomputed checksum, every flipped structure bit) are rejected with a message, never a
 * crash (this runs under ASan too), while a forged version-2 file that loads dumps back to the
 * same bytes.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "sd/sd.h"
#include "sd/sd_nodes.h"
#include "sd/sd_verts.h"
#include "test_util.h"
#include "internal.h"      /* sd__free */
#include "tree_internal.h" /* sd__tree_load_bytes: damage in memory, no disk per case */

/* Fails every 5th call while *fail_some (user) is set: orphans that later queries sample. */
static long sample_calls;
static int
smooth(void *user, const double x[SD_DIM], float *out)
{
  sample_calls++;
  if (user && *(const int *)user && sample_calls % 5 == 0)
    return 1;
  double s = 1.0;
  for (int j = 0; j < SD_DIM; j++)
    s *= cos(1.7 * x[j] + 0.3 * j);
  out[0] = (float)(0.5 + 0.4 * s);
  out[1] = (float)(0.2 + 0.1 * x[0]);
  return 0;
}

static float
aux_of(void *user, const sd_node_t *n)
{
  (void)user;
  return (n->flags & SD_NODE_REFINED) ? NAN : (float)(n->key % 1000) * 0.001f;
}

static unsigned char *
slurp(const char *path, size_t *n)
{
  FILE *f = fopen(path, "rb");
  CHECK(f != NULL, "open %s", path);
  fseek(f, 0, SEEK_END);
  long sz = ftell(f);
  fseek(f, 0, SEEK_SET);
  unsigned char *p = malloc((size_t)sz + 1);
  CHECK(p && fread(p, 1, (size_t)sz, f) == (size_t)sz, "read %s", path);
  fclose(f);
  *n = (size_t)sz;
  return p;
}

static void
spit(const char *path, const unsigned char *p, size_t n)
{
  FILE *f = fopen(path, "wb");
  CHECK(f && fwrite(p, 1, n, f) == n && fclose(f) == 0, "write %s", path);
}

/* FNV-1a as the format defines it, to forge well-formed but wrong files. */
static void
reseal(unsigned char *p, size_t n)
{
  uint64_t h = 0xcbf29ce484222325ULL;
  for (size_t i = 0; i < n - 8; i++)
    h = (h ^ p[i]) * 0x100000001b3ULL;
  for (int i = 0; i < 8; i++)
    p[n - 8 + (size_t)i] = (unsigned char)(h >> (8 * i));
}

/* A tree of the given mode after `queries` random refining queries. cache: a cache budget in
 * bytes (0: none; small enough, the LRU cache prunes). fail_some: samples fail during the first
 * half of the queries, so that later ones take over the orphans. */
static int fail_flag;
static long failed_queries;
static sd_tree_t *
build_with(int queries, sd_refine_mode_t mode, size_t cache, int fail_some)
{
  sd_tree_params_t p;
  sd_tree_params_init(&p);
  p.channels = 2;
  p.sample = smooth;
  p.sample_user = &fail_flag;
  p.mode = mode;
  p.threshold = 0.05;
  p.max_depth = 3 * SD_DIM;
  p.cache_bytes = cache;
  fail_flag = 0;
  sd_tree_t *t;
  CHECK(sd_tree_new(&p, &t, NULL, 0) == SD_OK, "new");
  uint64_t rng = 17;
  for (int q = 0; q < queries; q++) {
    double x[SD_DIM];
    sd_query_result_t r;
    for (int j = 0; j < SD_DIM; j++)
      x[j] = 2.0 * test_uniform(&rng) - 1.0;
    fail_flag = fail_some && q < queries / 2;
    const sd_status_t st = sd_tree_query(t, x, SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, &r);
    CHECK(st == SD_OK || (fail_flag && st == SD_ERR_CALLBACK), "query: status %d", (int)st);
    failed_queries += st != SD_OK;
  }
  fail_flag = 0;
  return t;
}

static sd_tree_t *
build(int queries, sd_refine_mode_t mode)
{
  return build_with(queries, mode, 0, 0);
}

static uint64_t
le64(const unsigned char *p)
{
  uint64_t v = 0;
  for (int i = 0; i < 8; i++)
    v |= (uint64_t)p[i] << (8 * i);
  return v;
}

/* Offsets in the header (docs/dump-format.md): the counts follow the 8 counters. */
static size_t
counts_at(int channels)
{
  return 8 + 16 + 16 * SD_DIM + 4 * (size_t)channels + 36 + 64;
}

/* The same nodes (flags, e(S) bits, queries) and vertices (value bits) in both trees. */
static void
same_tree(const sd_tree_t *t, const sd_tree_t *u, const char *what)
{
  const uint32_t known = SD_NODE_REFINED | SD_NODE_FINAL | SD_NODE_DEPTH_STOP |
                         SD_NODE_CRACKED | SD_NODE_RES_STOP;
  sd_tree_stats_t s1, s2;
  sd_tree_stats(t, &s1);
  sd_tree_stats(u, &s2);
  CHECK(s1.nodes == s2.nodes && s1.vertices == s2.vertices && s1.samples == s2.samples &&
            s1.queries == s2.queries && s1.bisections == s2.bisections,
        "%s: stats differ after load", what);
  size_t cur = 0;
  const sd_node_t *n;
  while ((n = sd_tree_next_node(t, &cur)) != NULL) {
    const sd_node_t *m = sd_nodes_find(sd_tree_nodes(u), n->key);
    CHECK(m && (m->flags & known) == (n->flags & known) && m->queries == n->queries &&
              memcmp(&m->error, &n->error, sizeof n->error) == 0,
          "%s: node %016llx differs after load", what, (unsigned long long)n->key);
  }
  cur = 0;
  sd_key_t key;
  const float *v;
  while ((v = sd_verts_next(sd_tree_verts(t), &cur, &key)) != NULL) {
    const float *w = sd_verts_find(sd_tree_verts(u), key);
    CHECK(w && memcmp(v, w, 2 * sizeof *v) == 0, "%s: vertex %016llx differs after load", what,
          (unsigned long long)key);
  }
}

/* The bytes of t's dump in version v. */
static unsigned char *
dump_bytes(const sd_tree_t *t, uint32_t v, sd_node_aux_fn aux, void *user, size_t *n)
{
  unsigned char *b;
  size_t cap;
  char err[512];
  CHECK(sd__tree_dump_version(t, "mem.dump", aux, user, v, &b, n, &cap, err, sizeof err) ==
            SD_OK, "dump v%u: %s", v, err);
  unsigned char *copy = malloc(*n);
  CHECK(copy != NULL, "malloc");
  memcpy(copy, b, *n);
  sd__free(sd_allocator_default(), b, cap);
  return copy;
}

static sd_tree_t *
load_bytes(const unsigned char *b, size_t n, const char *what)
{
  sd_tree_t *u = NULL;
  char err[512];
  CHECK(sd__tree_load_bytes(b, n, "mem.dump", NULL, &u, err, sizeof err) == SD_OK, "%s: load: %s",
        what, err);
  return u;
}

/* Round trips of one tree: the file API (version 2), then in memory across versions: v1 -> load
 * -> v2 gives the v2 bytes, v1 -> load -> v1 the v1 bytes. The v2 dump stores no vertex key. */
static void
round_trips(sd_tree_t *t, const char *what, const char *a, const char *b, size_t *v1_bytes,
            size_t *v2_bytes)
{
  char err[512];
  CHECK(sd_tree_dump(t, a, aux_of, NULL, err, sizeof err) == SD_OK, "%s: dump: %s", what, err);
  sd_tree_t *u;
  CHECK(sd_tree_load(a, NULL, &u, err, sizeof err) == SD_OK, "%s: load: %s", what, err);
  CHECK(sd_tree_dump(u, b, aux_of, NULL, err, sizeof err) == SD_OK, "%s: dump 2: %s", what, err);
  size_t na, nb;
  unsigned char *pa = slurp(a, &na), *pb = slurp(b, &nb);
  CHECK(na == nb && memcmp(pa, pb, na) == 0, "%s: dump, load, dump differs (%zu vs %zu bytes)",
        what, na, nb);
  CHECK(na > 12 && pa[8] == 2 && pa[9] == 0 && pa[10] == 0 && pa[11] == 0,
        "%s: sd_tree_dump writes version 2", what);
  /* every vertex is a corner or a refined node's midpoint: none needs its key stored */
  CHECK(le64(pa + counts_at(2) + 16) == 0, "%s: %llu extra vertices stored", what,
        (unsigned long long)le64(pa + counts_at(2) + 16));
  same_tree(t, u, what);
  size_t cur = 0;
  const sd_node_t *n;
  while ((n = sd_tree_next_node(t, &cur)) != NULL) {
    float want = aux_of(NULL, n), got = sd_tree_node_aux(u, n->key);
    CHECK((isnan(want) && isnan(got)) || want == got, "%s: aux of %016llx", what,
          (unsigned long long)n->key);
  }
  size_t n1, n1b, n2;
  unsigned char *d1 = dump_bytes(t, 1, aux_of, NULL, &n1);
  sd_tree_t *w = load_bytes(d1, n1, what);
  same_tree(t, w, what);
  unsigned char *d2 = dump_bytes(w, 2, aux_of, NULL, &n2);
  CHECK(n2 == na && memcmp(d2, pa, na) == 0, "%s: v1 -> load -> v2 differs from the v2 dump",
        what);
  unsigned char *d1b = dump_bytes(w, 1, aux_of, NULL, &n1b);
  CHECK(n1b == n1 && memcmp(d1, d1b, n1) == 0, "%s: v1 -> load -> v1 differs", what);
  *v1_bytes = n1;
  *v2_bytes = n2;
  sd_tree_destroy(w);
  sd_tree_destroy(u);
  free(d1);
  free(d1b);
  free(d2);
  free(pa);
  free(pb);
}

/* A tree opened for inspection (no callback): refinement that needs a sample fails cleanly. To
 * be sure a sample is needed, open it with a minimum depth at the depth constraint (not stored in
 * dumps: given at load) and refine the coarsest leaf's barycentre. */
static void
inspection_fails(const char *a, int mode)
{
  char err[512];
  sd_tree_t *u;
  CHECK(sd_tree_load(a, NULL, &u, err, sizeof err) == SD_OK, "load: %s", err);
  sd_tree_params_t pw;
  sd_tree_params_init(&pw);
  pw.min_depth = sd_tree_params(u)->max_depth;
  sd_tree_destroy(u);
  sd_tree_t *w;
  CHECK(sd_tree_load(a, &pw, &w, err, sizeof err) == SD_OK, "load for refinement: %s", err);
  sd_simplex_t coarse;
  coarse.level = -1;
  size_t cur = 0;
  const sd_node_t *n;
  while ((n = sd_tree_next_node(w, &cur)) != NULL) {
    sd_simplex_t s;
    /* final leaves answer as they are; a leaf nobody made final must split (min_depth) */
    if (!(n->flags & (SD_NODE_REFINED | SD_NODE_FINAL)) && sd_simplex_from_key(n->key, &s) &&
        s.level < pw.min_depth && (coarse.level < 0 || s.level < coarse.level))
      coarse = s;
  }
  if (coarse.level < 0) {
    /* every leaf final: no query can need a sample; say so, and check that none fails */
    printf("mode %d: every leaf of the dump is final: refinement needs no sample\n", mode);
    double x0[SD_DIM] = {0.25};
    CHECK(sd_tree_query(w, x0, SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, NULL) == SD_OK,
          "mode %d: a final tree answers without samples", mode);
    sd_tree_destroy(w);
    return;
  }
  sd_coord_t v[SD_CORNERS][SD_DIM];
  double cb[SD_DIM] = {0}, xb[SD_DIM];
  sd_simplex_vertices(&coarse, v);
  for (int i = 0; i < SD_CORNERS; i++)
    for (int j = 0; j < SD_DIM; j++)
      cb[j] += (double)v[i][j] / SD_CORNERS;
  sd_tree_to_domain(w, cb, xb);
  sd_status_t st = sd_tree_query(w, xb, SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, NULL);
  CHECK(st == SD_ERR_CALLBACK, "mode %d: refining an inspection tree gives SD_ERR_CALLBACK, "
        "not status %d", mode, (int)st);
  CHECK(sd_tree_query(w, xb, SD_QUERY_INTERPOLATE, NULL) == SD_ERR_CALLBACK,
        "mode %d: the failure is reported to later queries too", mode);
  sd_tree_destroy(w);
}

/* The aux callback of a re-dump of a loaded tree: what it loaded. */
static float
aux_loaded(void *user, const sd_node_t *n)
{
  return sd_tree_node_aux((const sd_tree_t *)user, n->key);
}

/* Damage to a dump good[0..n-1] of version v (aux: it has aux values). Counts what it tried. */
static void
damage(const unsigned char *good, size_t n, int v, int aux, long *truncs, long *flips,
       long *forged, long *canonical, const char *c)
{
  char err[512];
  for (size_t len = 0; len < n; len++) {
    sd_tree_t *u = NULL;
    err[0] = 0;
    CHECK(sd__tree_load_bytes(good, len, "t.dump", NULL, &u, err, sizeof err) == SD_ERR_FORMAT &&
              u == NULL,
          "v%d: truncated at %zu accepted", v, len);
    CHECK(strstr(err, "t.dump") != NULL, "message names the file: %s", err);
    ++*truncs;
  }
  /* and through the file API for a few lengths */
  for (size_t len = 0; len < n; len += n / 7 + 1) {
    spit(c, good, len);
    sd_tree_t *u = NULL;
    CHECK(sd_tree_load(c, NULL, &u, err, sizeof err) == SD_ERR_FORMAT && u == NULL,
          "v%d: truncated file at %zu accepted", v, len);
  }
  unsigned char *bad = malloc(n);
  CHECK(bad != NULL, "malloc");
  uint64_t rng = 4242 + (uint64_t)v;
  for (int k = 0; k < 3000; k++) {
    memcpy(bad, good, n);
    int nflip = 1 + (int)(test_rand(&rng) % 3);
    for (int f = 0; f < nflip; f++) {
      size_t at = (size_t)(test_rand(&rng) % n);
      bad[at] ^= (unsigned char)(1u << (test_rand(&rng) % 8));
    }
    if (memcmp(bad, good, n) == 0)
      continue;
    sd_tree_t *u = NULL;
    CHECK(sd__tree_load_bytes(bad, n, "t.dump", NULL, &u, err, sizeof err) == SD_ERR_FORMAT &&
              u == NULL,
          "v%d: bit flips accepted", v);
    ++*flips;
  }
  /* forged: flips outside the checksum, then resealed, so only validation can catch them; a
   * version-2 file that loads is canonical: it dumps back to the same bytes */
  for (int k = 0; k < 3000; k++) {
    memcpy(bad, good, n);
    size_t at = 8 + (size_t)(test_rand(&rng) % (n - 16));
    bad[at] ^= (unsigned char)(1u << (test_rand(&rng) % 8));
    reseal(bad, n);
    sd_tree_t *u = NULL;
    sd_status_t st = sd__tree_load_bytes(bad, n, "t.dump", NULL, &u, err, sizeof err);
    if (st == SD_OK) {
      /* some fields may change harmlessly (a counter, a value, a weight): still a valid tree */
      CHECK(sd_tree_check(u, err, sizeof err) == SD_OK, "v%d: forged file loaded broken: %s", v,
            err);
      if (v == 2) {
        size_t m;
        unsigned char *again = dump_bytes(u, 2, aux ? aux_loaded : NULL, u, &m);
        CHECK(m == n && memcmp(again, bad, n) == 0,
              "v2: a forged file (bit %zu.%d) loads but dumps back to other bytes", at, k);
        free(again);
        ++*canonical;
      }
      sd_tree_destroy(u);
    } else {
      CHECK(st == SD_ERR_FORMAT && u == NULL, "v%d: forged file: status %d", v, (int)st);
      CHECK(strstr(err, "t.dump") != NULL, "message names the file: %s", err);
      ++*forged;
    }
  }
  /* a hostile count with a valid checksum: refused before any allocation (version 2 has four) */
  for (int f = 0; f < (v == 1 ? 2 : 4); f++) {
    memcpy(bad, good, n);
    for (int i = 0; i < 8; i++)
      bad[counts_at(2) + 8 * (size_t)f + (size_t)i] = 0xff;
    reseal(bad, n);
    spit(c, bad, n);
    sd_tree_t *u = NULL;
    CHECK(sd_tree_load(c, NULL, &u, err, sizeof err) == SD_ERR_FORMAT, "v%d: huge count %d accepted",
          v, f);
    CHECK(strstr(err, "truncated") != NULL, "huge count message: %s", err);
  }
  free(bad);
}

/* Version 2: every single bit of the structure flipped (resealed) changes the node count the
 * structure describes, so each is refused (all bits up to 4096 of them, else 4096 chosen at
 * random); so is a payload gap that runs on. */
static void
structure_forgeries(const unsigned char *good, size_t n, long *count)
{
  uint64_t rng = 77;
  const size_t hb = counts_at(2) + 32;
  const uint64_t nn = le64(good + counts_at(2));
  unsigned char *bad = malloc(n);
  CHECK(bad != NULL, "malloc");
  char err[512];
  const uint64_t nbits = (nn + 7) / 8 * 8;
  for (uint64_t k = 0; k < nbits && k < 4096; k++) {
    const uint64_t bit = nbits <= 4096 ? k : test_rand(&rng) % nbits;
    memcpy(bad, good, n);
    bad[hb + bit / 8] ^= (unsigned char)(1u << (bit % 8));
    reseal(bad, n);
    sd_tree_t *u = NULL;
    CHECK(sd__tree_load_bytes(bad, n, "t.dump", NULL, &u, err, sizeof err) == SD_ERR_FORMAT &&
              u == NULL,
          "structure bit %llu flipped: accepted", (unsigned long long)bit);
    CHECK(strstr(err, "structure") != NULL || strstr(err, "deepest") != NULL,
          "structure bit %llu: message: %s", (unsigned long long)bit, err);
    ++*count;
  }
  /* the first payload's gap: the node count itself is one past the last node */
  const size_t pay = hb + (size_t)((nn + 7) / 8);
  if (le64(good + counts_at(2) + 24) > 0 && good[pay] < 0x80) {
    memcpy(bad, good, n);
    bad[pay] = 0xff; /* an unfinished varint that swallows the next byte */
    reseal(bad, n);
    sd_tree_t *u = NULL;
    CHECK(sd__tree_load_bytes(bad, n, "t.dump", NULL, &u, err, sizeof err) == SD_ERR_FORMAT,
          "a payload gap past the nodes accepted");
    ++*count;
  }
  free(bad);
}

/* A stored vertex that is no vertex of a node (no tree libsd builds has one; a version-1 file
 * may): version 2 keeps it as a keyed extra vertex, and refuses one that is a node's vertex. */
static void
extra_vertices(void)
{
  sd_tree_t *t = build(60, SD_REFINE_ON_DEMAND);
  sd_coord_t x[SD_DIM];
  for (int j = 0; j < SD_DIM; j++)
    x[j] = 1 + j; /* finer than any vertex of this tree */
  float *v;
  int created;
  CHECK(sd_verts_insert(t->verts, sd_vertex_key(x), &v, &created) == SD_OK && created,
        "insert an extra vertex");
  v[0] = 0.25f;
  v[1] = 0.5f;
  t->filter_stale = 1;
  size_t n, m;
  unsigned char *d = dump_bytes(t, 2, NULL, NULL, &n);
  CHECK(le64(d + counts_at(2) + 16) == 1, "one extra vertex stored");
  sd_tree_t *u = load_bytes(d, n, "extra");
  same_tree(t, u, "extra");
  unsigned char *again = dump_bytes(u, 2, NULL, NULL, &m);
  CHECK(m == n && memcmp(d, again, n) == 0, "extra vertex: dump, load, dump differs");
  /* its key replaced by a corner's (key 0: the origin), resealed */
  const size_t at = n - 8 - (8 + 4 * 2);
  CHECK(le64(d + at) == sd_vertex_key(x), "the extra vertex's key at the end");
  memset(d + at, 0, 8);
  reseal(d, n);
  sd_tree_t *w = NULL;
  char err[512];
  CHECK(sd__tree_load_bytes(d, n, "t.dump", NULL, &w, err, sizeof err) == SD_ERR_FORMAT &&
            strstr(err, "is a vertex of the hierarchy") != NULL,
        "an extra vertex that is a node's: %s", err);
  free(d);
  free(again);
  sd_tree_destroy(u);
  sd_tree_destroy(t);
}

int
main(void)
{
  const char *tmp = getenv("TMPDIR") ? getenv("TMPDIR") : "/tmp";
  char a[512], b[512], c[512];
  snprintf(a, sizeof a, "%s/test_dump_%ld_a.dump", tmp, (long)getpid());
  snprintf(b, sizeof b, "%s/test_dump_%ld_b.dump", tmp, (long)getpid());
  snprintf(c, sizeof c, "%s/test_dump_%ld_c.dump", tmp, (long)getpid());
  char err[512];

  /* round trips with aux in every mode, then pruned by the LRU cache and after failed samples */
  static const char *names[] = {"compatible", "on-demand", "none"};
  for (int mode = 0; mode < 3; mode++) {
    sd_tree_t *t = build(600, (sd_refine_mode_t)mode);
    size_t n1, n2;
    round_trips(t, names[mode], a, b, &n1, &n2);
    printf("%-10s %7zu nodes: version 1 %8zu bytes, version 2 %7zu bytes\n", names[mode],
           sd_nodes_count(sd_tree_nodes(t)), n1, n2);
    uint64_t rng = 99;
    sd_tree_t *u;
    CHECK(sd_tree_load(a, NULL, &u, err, sizeof err) == SD_OK, "load: %s", err);
    for (int q = 0; q < 500; q++) {
      double x[SD_DIM];
      sd_query_result_t r1, r2;
      for (int j = 0; j < SD_DIM; j++)
        x[j] = 2.0 * test_uniform(&rng) - 1.0;
      CHECK(sd_tree_query(t, x, SD_QUERY_INTERPOLATE, &r1) == SD_OK, "q");
      CHECK(sd_tree_query(u, x, SD_QUERY_INTERPOLATE, &r2) == SD_OK, "q");
      CHECK(r1.values[0] == r2.values[0] && r1.answer == r2.answer, "answers differ after load");
    }
    sd_tree_destroy(u);
    /* loaded with the sampler, it refines as the original does (the hanging tests of on-demand
     * refinement read the vertex filter the load rebuilt) */
    sd_tree_params_t ps;
    sd_tree_params_init(&ps);
    ps.sample = smooth;
    CHECK(sd_tree_load(a, &ps, &u, err, sizeof err) == SD_OK, "load with a sampler: %s", err);
    for (int q = 0; q < 400; q++) {
      double x[SD_DIM];
      sd_query_result_t r1, r2;
      for (int j = 0; j < SD_DIM; j++)
        x[j] = 2.0 * test_uniform(&rng) - 1.0;
      const unsigned f = SD_QUERY_REFINE | SD_QUERY_INTERPOLATE;
      CHECK(sd_tree_query(t, x, f, &r1) == SD_OK && sd_tree_query(u, x, f, &r2) == SD_OK, "q");
      CHECK(r1.values[0] == r2.values[0] && r1.answer == r2.answer,
            "%s: refining answers differ after load", names[mode]);
    }
    CHECK(sd_nodes_count(sd_tree_nodes(t)) == sd_nodes_count(sd_tree_nodes(u)),
          "%s: the loaded tree refined differently", names[mode]);
    sd_tree_destroy(u);
    inspection_fails(a, mode);
    sd_tree_destroy(t);
  }
  for (int mode = 0; mode < 2; mode++) {
    /* a budget under the unbounded run's peak, lowered until the cache prunes vertices */
    sd_tree_t *t = build(1500, (sd_refine_mode_t)mode);
    sd_tree_stats_t st;
    sd_tree_stats(t, &st);
    sd_tree_destroy(t);
    size_t budget = st.peak_bytes / 2;
    for (int k = 0;; k++, budget = budget * 3 / 4) {
      t = build_with(1500, (sd_refine_mode_t)mode, budget, 0);
      sd_tree_stats(t, &st);
      if ((st.prunes > 0 && st.pruned_vertices > 0) || k == 8)
        break;
      sd_tree_destroy(t);
    }
    CHECK(st.prunes > 0 && st.pruned_vertices > 0, "%s: no budget down to %zu pruned vertices",
          names[mode], budget);
    char what[64];
    snprintf(what, sizeof what, "%s, pruned %llu times", names[mode],
             (unsigned long long)st.prunes);
    size_t n1, n2;
    round_trips(t, what, a, b, &n1, &n2);
    sd_tree_destroy(t);
    failed_queries = 0;
    t = build_with(600, (sd_refine_mode_t)mode, 0, 1);
    CHECK(failed_queries > 0, "%s: some queries failed on their samples", names[mode]);
    snprintf(what, sizeof what, "%s, samples failed", names[mode]);
    round_trips(t, what, a, b, &n1, &n2);
    sd_tree_destroy(t);
  }
  extra_vertices();

  /* damage: a small tree, so that every truncation can be tried; both versions */
  long truncs = 0, flips = 0, forged = 0, canonical = 0, structure = 0;
  size_t n[3];
  for (int v = 1; v <= 2; v++) {
    sd_tree_t *t = build(40, SD_REFINE_ON_DEMAND);
    unsigned char *good = dump_bytes(t, (uint32_t)v, v == 2 ? aux_of : NULL, NULL, &n[v]);
    damage(good, n[v], v, v == 2, &truncs, &flips, &forged, &canonical, c);
    if (v == 2)
      structure_forgeries(good, n[v], &structure);
    free(good);
    sd_tree_destroy(t);
  }
  /* a compatible tree: a forged file may lose the conformity the loader checks */
  {
    sd_tree_t *t = build(40, SD_REFINE_COMPATIBLE);
    size_t nc;
    unsigned char *good = dump_bytes(t, 2, NULL, NULL, &nc);
    structure_forgeries(good, nc, &structure);
    sd_tree_destroy(t);
    free(good);
  }
  sd_tree_t *u = NULL;
  CHECK(sd_tree_load("/nonexistent/x.dump", NULL, &u, err, sizeof err) == SD_ERR_IO, "missing");
  CHECK(sd_tree_load(tmp, NULL, &u, err, sizeof err) == SD_ERR_IO, "a directory");
  sd_tree_t *t = build(1, SD_REFINE_NONE);
  CHECK(sd_tree_dump(t, "/nonexistent/x.dump", NULL, NULL, err, sizeof err) == SD_ERR_IO,
        "unwritable path");
  CHECK(access("/nonexistent", F_OK) != 0, "no file left");
  sd_tree_destroy(t);
  remove(a);
  remove(b);
  remove(c);
  printf("test_dump (d=%d): round trips byte-identical in 3 modes, pruned and after failed "
         "samples, across versions 1 and 2; %zu- and %zu-byte dumps (v1, v2) rejected at all "
         "%ld truncations and %ld bit-flip cases; %ld of 6000 forged files rejected by "
         "validation, the rest valid (%ld version-2 ones dump back to the same bytes); %ld "
         "structure forgeries rejected; %ld checks: ok\n",
         SD_DIM, n[1], n[2], truncs, flips, forged, canonical, structure, sd_test_checks);
  return 0;
}
