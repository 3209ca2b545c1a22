/* test_dump.c: the tree dump: dump -> load -> dump is byte-identical, the loaded tree answers as
 * the original, and damaged or hostile files (every truncation, random bit flips, well-formed files
 * with bad content) are rejected with a message, never a crash (this runs under ASan too).
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "sd/sd.h"
#include "test_util.h"
#include "tree_internal.h" /* sd__tree_load_bytes: damage in memory, no disk per case */

static int
smooth(void *user, const double x[SD_DIM], float *out)
{
  (void)user;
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

static sd_tree_t *
build(int queries, sd_refine_mode_t mode)
{
  sd_tree_params_t p;
  sd_tree_params_init(&p);
  p.channels = 2;
  p.sample = smooth;
  p.mode = mode;
  p.threshold = 0.05;
  p.max_depth = 3 * SD_DIM;
  sd_tree_t *t;
  CHECK(sd_tree_new(&p, &t, NULL, 0) == SD_OK, "new");
  uint64_t rng = 17;
  for (int q = 0; q < queries; q++) {
    double x[SD_DIM];
    sd_query_result_t r;
    for (int j = 0; j < SD_DIM; j++)
      x[j] = 2.0 * test_uniform(&rng) - 1.0;
    CHECK(sd_tree_query(t, x, SD_QUERY_REFINE | SD_QUERY_INTERPOLATE, &r) == SD_OK, "query");
  }
  return t;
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

  /* round trip, with and without aux, in every mode */
  for (int mode = 0; mode < 3; mode++) {
    sd_tree_t *t = build(600, (sd_refine_mode_t)mode);
    CHECK(sd_tree_dump(t, a, aux_of, NULL, err, sizeof err) == SD_OK, "dump: %s", err);
    sd_tree_t *u;
    CHECK(sd_tree_load(a, NULL, &u, err, sizeof err) == SD_OK, "load: %s", err);
    CHECK(sd_tree_dump(u, b, aux_of, NULL, err, sizeof err) == SD_OK, "dump 2: %s", err);
    size_t na, nb;
    unsigned char *pa = slurp(a, &na), *pb = slurp(b, &nb);
    CHECK(na == nb && memcmp(pa, pb, na) == 0, "dump, load, dump differs (%zu vs %zu bytes)", na,
          nb);
    free(pa);
    free(pb);
    /* the loaded tree holds the same nodes, aux values and answers */
    sd_tree_stats_t s1, s2;
    sd_tree_stats(t, &s1);
    sd_tree_stats(u, &s2);
    CHECK(s1.nodes == s2.nodes && s1.vertices == s2.vertices && s1.samples == s2.samples,
          "stats differ after load");
    size_t cur = 0;
    const sd_node_t *n;
    while ((n = sd_tree_next_node(t, &cur)) != NULL) {
      float want = aux_of(NULL, n), got = sd_tree_node_aux(u, n->key);
      CHECK((isnan(want) && isnan(got)) || want == got, "aux of %016llx", (unsigned long long)n->key);
    }
    uint64_t rng = 99;
    for (int q = 0; q < 500; q++) {
      double x[SD_DIM];
      sd_query_result_t r1, r2;
      for (int j = 0; j < SD_DIM; j++)
        x[j] = 2.0 * test_uniform(&rng) - 1.0;
      CHECK(sd_tree_query(t, x, SD_QUERY_INTERPOLATE, &r1) == SD_OK, "q");
      CHECK(sd_tree_query(u, x, SD_QUERY_INTERPOLATE, &r2) == SD_OK, "q");
      CHECK(r1.values[0] == r2.values[0] && r1.answer == r2.answer, "answers differ after load");
    }
    /* opened for inspection (no callback): refinement that needs a sample fails cleanly. To be
     * sure a sample is needed, open it again with a minimum depth at the depth constraint (not
     * stored in dumps: given at load) and refine the coarsest leaf's barycentre. */
    sd_tree_params_t pw;
    sd_tree_params_init(&pw);
    pw.min_depth = sd_tree_params(u)->max_depth;
    sd_tree_t *w;
    CHECK(sd_tree_load(a, &pw, &w, err, sizeof err) == SD_OK, "load for refinement: %s", err);
    sd_simplex_t coarse;
    coarse.level = -1;
    cur = 0;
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
      sd_tree_destroy(u);
      sd_tree_destroy(t);
      continue;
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
    sd_tree_destroy(u);
    sd_tree_destroy(t);
  }

  /* damage: a small tree, so that every truncation can be tried */
  sd_tree_t *t = build(40, SD_REFINE_ON_DEMAND);
  CHECK(sd_tree_dump(t, a, NULL, NULL, err, sizeof err) == SD_OK, "dump: %s", err);
  sd_tree_destroy(t);
  size_t n;
  unsigned char *good = slurp(a, &n);
  long truncs = 0, flips = 0, forged = 0;
  for (size_t len = 0; len < n; len++) {
    sd_tree_t *u = NULL;
    err[0] = 0;
    CHECK(sd__tree_load_bytes(good, len, "t.dump", NULL, &u, err, sizeof err) == SD_ERR_FORMAT &&
              u == NULL,
          "truncated at %zu accepted", len);
    CHECK(strstr(err, "t.dump") != NULL, "message names the file: %s", err);
    truncs++;
  }
  /* and through the file API for a few lengths */
  for (size_t len = 0; len < n; len += n / 7 + 1) {
    spit(c, good, len);
    sd_tree_t *u = NULL;
    CHECK(sd_tree_load(c, NULL, &u, err, sizeof err) == SD_ERR_FORMAT && u == NULL,
          "truncated file at %zu accepted", len);
  }
  unsigned char *bad = malloc(n);
  uint64_t rng = 4242;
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
          "bit flips accepted");
    flips++;
  }
  /* forged: flips outside the checksum, then resealed, so only validation can catch them */
  for (int k = 0; k < 3000; k++) {
    memcpy(bad, good, n);
    size_t at = 8 + (size_t)(test_rand(&rng) % (n - 16));
    bad[at] ^= (unsigned char)(1u << (test_rand(&rng) % 8));
    reseal(bad, n);
    sd_tree_t *u = NULL;
    sd_status_t st = sd__tree_load_bytes(bad, n, "t.dump", NULL, &u, err, sizeof err);
    if (st == SD_OK) {
      /* some fields may change harmlessly (a counter, a value, a weight): still a valid tree */
      CHECK(sd_tree_check(u, err, sizeof err) == SD_OK, "forged file loaded broken: %s", err);
      sd_tree_destroy(u);
    } else {
      CHECK(st == SD_ERR_FORMAT && u == NULL, "forged file: status %d", (int)st);
      forged++;
    }
  }
  /* a hostile node count with a valid checksum: refused before any allocation */
  memcpy(bad, good, n);
  /* the node count: after magic, 4 u32s, the domain, 2 weights, 36 bytes of parameters and
   * 8 counters (docs/dump-format.md) */
  const size_t counts = 8 + 16 + 16 * SD_DIM + 4 * 2 + 36 + 64;
  for (int i = 0; i < 8; i++)
    bad[counts + (size_t)i] = 0xff;
  reseal(bad, n);
  spit(c, bad, n);
  sd_tree_t *u = NULL;
  CHECK(sd_tree_load(c, NULL, &u, err, sizeof err) == SD_ERR_FORMAT, "huge count accepted");
  CHECK(strstr(err, "truncated") != NULL, "huge count message: %s", err);
  CHECK(sd_tree_load("/nonexistent/x.dump", NULL, &u, err, sizeof err) == SD_ERR_IO, "missing");
  CHECK(sd_tree_load(tmp, NULL, &u, err, sizeof err) == SD_ERR_IO, "a directory");
  t = build(1, SD_REFINE_NONE);
  CHECK(sd_tree_dump(t, "/nonexistent/x.dump", NULL, NULL, err, sizeof err) == SD_ERR_IO,
        "unwritable path");
  CHECK(access("/nonexistent", F_OK) != 0, "no file left");
  sd_tree_destroy(t);
  free(good);
  free(bad);
  remove(a);
  remove(b);
  remove(c);
  printf("test_dump (d=%d): round trips byte-identical in 3 modes; %zu-byte dump rejected at all "
         "%ld truncations and %ld bit-flip cases; %ld of 3000 forged files rejected by "
         "validation, the rest valid; %ld checks: ok\n",
         SD_DIM, n, truncs, flips, forged, sd_test_checks);
  return 0;
}
