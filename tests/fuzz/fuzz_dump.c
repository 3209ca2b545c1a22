/* fuzz_dump.c: libFuzzer target for the tree dump loader (libsd/src/dump.c).
 *
 * Each input is loaded twice through the in-memory entry sd__tree_load_bytes: once as it is
 * (nearly every mutation then stops at the FNV-1a checksum), and once with its last 8 bytes
 * replaced by the correct checksum, so that mutations reach the field checks and the tree
 * invariants behind it. A loaded tree must pass sd_tree_check, report its stats and cracks, and
 * answer interpolate-only queries (no sampler: p is NULL, as sdinspect opens dumps) without a
 * crash; a rejected one must say why. Built and run by tests/fuzz/fuzz.mk; by hand:
 *   make build/fuzz/fuzz_dump && nice -n 19 build/fuzz/fuzz_dump -max_len=65536 \
 *     -max_total_time=300 build/fuzz/work/dump tests/fuzz/corpus/dump
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "sd/sd_tree.h"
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

static void exercise(const unsigned char *data, size_t size)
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
  sd_tree_destroy(t);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
  exercise(data, size);
  if (size > 8) {
    unsigned char *fixed = malloc(size);
    uint64_t h;
    int i;
    if (fixed == NULL) return 0;
    memcpy(fixed, data, size);
    h = fnv1a(fixed, size - 8);
    for (i = 0; i < 8; i++) fixed[size - 8 + i] = (unsigned char)(h >> (8 * i));
    exercise(fixed, size);
    free(fixed);
  }
  return 0;
}
