/* test_table.c: the node table (sd_nodes_*) and the vertex table (sd_verts_*) against a
 * reference (a sorted universe of keys and a presence array).
 *
 * For both tables: interleaved inserts and removals over 120k keys of three kinds (random,
 * consecutive, high bits only), each followed by the reference's answer; full sweeps that
 * find every present key with its payload intact and miss every absent one (so backward-shift
 * deletion and growth kept every run gap-free and moved payloads with their keys); iteration
 * visiting each present key once; byte accounting equal to what the allocator holds; a
 * counting allocator (every allocation freed, with the size it was made with) and a failing
 * one (SD_ERR_OUT_OF_MEMORY, then the table unchanged and still usable). A small table at
 * high load, where runs wrap around the end of the slot array, is checked after every step.
 * make check also runs this test under valgrind.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "sd/sd.h"
#include "sd/sd_nodes.h"
#include "sd/sd_verts.h"
#include "test_util.h"

/* ---- a counting, optionally failing allocator ------------------------------------------- */
typedef struct {
  long allocs, frees, refused, size_mismatch;
  size_t live, peak;
  long fail_after; /* allocations still allowed; < 0: unlimited */
} counting_t;

#define HDR 16 /* keeps the caller's block 16-byte aligned */

static void *
counting_alloc(void *user, size_t size)
{
  counting_t *c = user;
  if (c->fail_after == 0) {
    c->refused++;
    return NULL;
  }
  if (c->fail_after > 0)
    c->fail_after--;
  unsigned char *p = malloc(size + HDR);
  if (!p)
    return NULL;
  memcpy(p, &size, sizeof size);
  c->allocs++;
  c->live += size;
  if (c->live > c->peak)
    c->peak = c->live;
  return p + HDR;
}

static void
counting_free(void *user, void *ptr, size_t size)
{
  counting_t *c = user;
  if (!ptr)
    return;
  unsigned char *p = (unsigned char *)ptr - HDR;
  size_t made;
  memcpy(&made, p, sizeof made);
  if (made != size)
    c->size_mismatch++;
  c->frees++;
  c->live -= made;
  free(p);
}

static sd_allocator_t
counting_allocator(counting_t *c)
{
  memset(c, 0, sizeof *c);
  c->fail_after = -1;
  sd_allocator_t a = {counting_alloc, counting_free, c};
  return a;
}

/* ---- one interface over both tables ------------------------------------------------------ */
#define CHANNELS 3

typedef struct {
  int verts; /* 0: sd_nodes_t, 1: sd_verts_t */
  sd_nodes_t *nodes;
  sd_verts_t *vt;
} table_t;

/* The payload written for key number idx, and checked wherever the key is found. */
static void
put_payload(const table_t *t, void *slot, size_t idx)
{
  if (t->verts) {
    float *f = slot;
    for (int c = 0; c < CHANNELS; c++)
      f[c] = (float)(idx * CHANNELS + (size_t)c);
  } else {
    sd_node_t *n = slot;
    n->error = (float)(idx & 0xffff);
    n->stamp = (uint32_t)idx;
    n->queries = ~(uint32_t)idx;
    n->flags = (uint32_t)(idx % 31);
  }
}

static int
payload_ok(const table_t *t, const void *slot, size_t idx)
{
  if (t->verts) {
    const float *f = slot;
    for (int c = 0; c < CHANNELS; c++)
      if (f[c] != (float)(idx * CHANNELS + (size_t)c))
        return 0;
    return 1;
  }
  const sd_node_t *n = slot;
  return n->error == (float)(idx & 0xffff) && n->stamp == (uint32_t)idx &&
         n->queries == ~(uint32_t)idx && n->flags == (uint32_t)(idx % 31);
}

/* A new entry must come zeroed: nodes with error -1 and nothing else, vertices all 0. */
static int
fresh_ok(const table_t *t, const void *slot, sd_key_t key)
{
  if (t->verts) {
    const float *f = slot;
    for (int c = 0; c < CHANNELS; c++)
      if (f[c] != 0.0f)
        return 0;
    return 1;
  }
  const sd_node_t *n = slot;
  return n->key == key && n->error == -1.0f && n->stamp == 0 && n->queries == 0 && n->flags == 0;
}

static sd_status_t
t_insert(table_t *t, sd_key_t key, void **slot, int *created)
{
  if (t->verts) {
    float *f = NULL;
    sd_status_t st = sd_verts_insert(t->vt, key, &f, created);
    *slot = f;
    return st;
  }
  sd_node_t *n = NULL;
  sd_status_t st = sd_nodes_insert(t->nodes, key, &n, created);
  *slot = n;
  return st;
}

static void *
t_find(const table_t *t, sd_key_t key)
{
  return t->verts ? (void *)sd_verts_find(t->vt, key) : (void *)sd_nodes_find(t->nodes, key);
}

static int
t_remove(table_t *t, sd_key_t key)
{
  return t->verts ? sd_verts_remove(t->vt, key) : sd_nodes_remove(t->nodes, key);
}

static size_t
t_count(const table_t *t)
{
  return t->verts ? sd_verts_count(t->vt) : sd_nodes_count(t->nodes);
}

static size_t
t_bytes(const table_t *t)
{
  return t->verts ? sd_verts_bytes(t->vt) : sd_nodes_bytes(t->nodes);
}

static sd_status_t
t_reserve(table_t *t, size_t extra)
{
  return t->verts ? sd_verts_reserve(t->vt, extra) : sd_nodes_reserve(t->nodes, extra);
}

/* Next entry of an iteration: its payload, and its key in *key. */
static void *
t_next(const table_t *t, size_t *cursor, sd_key_t *key)
{
  if (t->verts)
    return sd_verts_next(t->vt, cursor, key);
  sd_node_t *n = sd_nodes_next(t->nodes, cursor);
  if (n)
    *key = n->key;
  return n;
}

static sd_status_t
t_new(table_t *t, int verts, size_t capacity, const sd_allocator_t *a)
{
  t->verts = verts;
  t->nodes = NULL;
  t->vt = NULL;
  return verts ? sd_verts_new(CHANNELS, capacity, a, &t->vt) : sd_nodes_new(capacity, a, &t->nodes);
}

static void
t_destroy(table_t *t)
{
  if (t->verts)
    sd_verts_destroy(t->vt);
  else
    sd_nodes_destroy(t->nodes);
}

/* ---- the reference ------------------------------------------------------------------------- */
typedef struct {
  sd_key_t *key; /* sorted, distinct, never SD_KEY_NONE */
  unsigned char *present;
  size_t n, count;
} ref_t;

static int
cmp_key(const void *a, const void *b)
{
  const sd_key_t x = *(const sd_key_t *)a, y = *(const sd_key_t *)b;
  return x < y ? -1 : x > y;
}

/* n keys: a third random, a third consecutive small integers, a third differing only in the
 * high bits (a weak hash would send those to few slots). For the vertex table, keys are
 * packed lattice points, so the random third is random coordinates. */
static void
ref_init(ref_t *r, size_t n, int verts, uint64_t *rng)
{
  r->key = malloc(n * sizeof *r->key);
  r->present = calloc(n, 1);
  CHECK(r->key && r->present, "out of memory");
  size_t m = 0;
  while (m < n) {
    sd_key_t k;
    switch (m % 3) {
    case 0:
      if (verts) {
        sd_coord_t x[SD_DIM];
        for (int j = 0; j < SD_DIM; j++)
          x[j] = (sd_coord_t)(test_rand(rng) % (SD_N + 1));
        k = sd_vertex_key(x);
      } else {
        k = test_rand(rng);
      }
      break;
    case 1:
      k = (sd_key_t)m;
      break;
    default:
      k = (sd_key_t)m << 40;
      break;
    }
    if (k != SD_KEY_NONE)
      r->key[m++] = k;
  }
  qsort(r->key, n, sizeof *r->key, cmp_key);
  size_t w = 0; /* drop the (rare) duplicates */
  for (size_t i = 0; i < n; i++)
    if (w == 0 || r->key[i] != r->key[w - 1])
      r->key[w++] = r->key[i];
  r->n = w;
  r->count = 0;
}

static void
ref_free(ref_t *r)
{
  free(r->key);
  free(r->present);
}

static size_t
ref_index(const ref_t *r, sd_key_t key)
{
  const sd_key_t *p = bsearch(&key, r->key, r->n, sizeof *r->key, cmp_key);
  CHECK(p != NULL, "iteration returned key %llx, never inserted", (unsigned long long)key);
  return (size_t)(p - r->key);
}

/* Insert key idx into both; the table must agree with the reference. */
static void
op_insert(table_t *t, ref_t *r, size_t idx)
{
  void *slot;
  int created = -1;
  sd_status_t st = t_insert(t, r->key[idx], &slot, &created);
  CHECK(st == SD_OK, "insert: %s", sd_status_string(st));
  CHECK(created == !r->present[idx], "insert of a key %s reported created = %d",
        r->present[idx] ? "present" : "absent", created);
  if (created) {
    CHECK(fresh_ok(t, slot, r->key[idx]), "new entry not initialised");
    put_payload(t, slot, idx);
    r->present[idx] = 1;
    r->count++;
  } else {
    CHECK(payload_ok(t, slot, idx), "insert of a present key: payload lost");
  }
  CHECK(t_find(t, r->key[idx]) == slot, "find does not return the inserted slot");
}

static void
op_remove(table_t *t, ref_t *r, size_t idx)
{
  const int was = t_remove(t, r->key[idx]);
  CHECK(was == r->present[idx], "remove returned %d for a key %s", was,
        r->present[idx] ? "present" : "absent");
  CHECK(t_find(t, r->key[idx]) == NULL, "removed key still found");
  if (was) {
    r->present[idx] = 0;
    r->count--;
  }
}

static long sweeps;

/* Every key: found with its payload iff present; the count; iteration visits each present
 * key exactly once; bytes equal the allocator's live bytes. */
static void
sweep(const table_t *t, const ref_t *r, const counting_t *c)
{
  for (size_t i = 0; i < r->n; i++) {
    const void *slot = t_find(t, r->key[i]);
    if (r->present[i])
      CHECK(slot && payload_ok(t, slot, i), "present key %zu %s", i, slot ? "has a wrong payload"
            : "not found");
    else
      CHECK(slot == NULL, "absent key %zu found", i);
  }
  CHECK(t_count(t) == r->count, "count %zu, reference %zu", t_count(t), r->count);
  unsigned char *seen = calloc(r->n ? r->n : 1, 1);
  CHECK(seen != NULL, "out of memory");
  size_t cursor = 0, visited = 0;
  sd_key_t key;
  const void *slot;
  while ((slot = t_next(t, &cursor, &key)) != NULL) {
    const size_t i = ref_index(r, key);
    CHECK(r->present[i] && !seen[i], "iteration: key %zu %s", i, seen[i] ? "twice" : "absent");
    CHECK(payload_ok(t, slot, i), "iteration: wrong payload");
    seen[i] = 1;
    visited++;
  }
  CHECK(visited == r->count, "iteration visited %zu of %zu", visited, r->count);
  CHECK(t_next(t, &cursor, &key) == NULL, "iteration restarted after its end");
  free(seen);
  const size_t slot_bytes = t->verts ? sizeof(sd_key_t) + CHANNELS * sizeof(float)
                                     : sizeof(sd_node_t);
  CHECK(t_bytes(t) == c->live, "table reports %zu bytes, the allocator holds %zu", t_bytes(t),
        c->live);
  CHECK(t_bytes(t) >= r->count * slot_bytes, "bytes %zu below %zu entries", t_bytes(t), r->count);
  sweeps++;
}

/* ---- the big randomized run ------------------------------------------------------------- */
static void
test_reference(int verts, uint64_t seed)
{
  uint64_t rng = seed;
  counting_t c;
  sd_allocator_t a = counting_allocator(&c);
  ref_t r;
  ref_init(&r, 120000, verts, &rng);
  table_t t;
  CHECK(t_new(&t, verts, 0, &a) == SD_OK, "new table");
  sweep(&t, &r, &c);

  /* growth with interleaved removals: 70% inserts, 30% removals of random keys */
  long grows = 0, ops = 0;
  size_t peak_bytes = 0;
  for (long it = 0; it < 300000; it++, ops++) {
    const size_t idx = test_rand(&rng) % r.n;
    const long before = c.allocs;
    if (test_rand(&rng) % 10 < 7) {
      op_insert(&t, &r, idx);
      /* only growth allocates, and growth keeps the load <= 0.8 */
      grows += c.allocs > before;
    } else {
      op_remove(&t, &r, idx);
      CHECK(c.allocs == before, "remove allocated");
    }
    if (it % 50000 == 49999)
      sweep(&t, &r, &c);
  }
  sweep(&t, &r, &c);
  CHECK(grows >= 5, "the table grew only %ld times", grows);
  peak_bytes = t_bytes(&t);
  const size_t peak_count = r.count;

  /* reserve, then that many new keys go in without an allocation */
  {
    size_t want = 0;
    for (size_t i = 0; i < r.n; i++)
      want += !r.present[i];
    CHECK(t_reserve(&t, want) == SD_OK, "reserve %zu", want);
    const long before = c.allocs;
    for (size_t i = 0; i < r.n; i++)
      if (!r.present[i])
        op_insert(&t, &r, i);
    CHECK(c.allocs == before, "inserts after reserve allocated %ld times", c.allocs - before);
    CHECK(r.count == r.n, "all keys present");
    sweep(&t, &r, &c);
  }

  /* remove everything in random order, checking every key as the runs shift back */
  size_t *order = malloc(r.n * sizeof *order);
  CHECK(order != NULL, "out of memory");
  for (size_t i = 0; i < r.n; i++)
    order[i] = i;
  for (size_t i = r.n; i > 1; i--) {
    const size_t j = test_rand(&rng) % i, tmp = order[i - 1];
    order[i - 1] = order[j];
    order[j] = tmp;
  }
  const size_t full_bytes = t_bytes(&t);
  for (size_t i = 0; i < r.n; i++) {
    op_remove(&t, &r, order[i]);
    if (i % 30000 == 29999)
      sweep(&t, &r, &c);
  }
  sweep(&t, &r, &c);
  CHECK(t_count(&t) == 0 && t_bytes(&t) == full_bytes, "emptied table: count %zu, bytes %zu",
        t_count(&t), t_bytes(&t));
  /* still usable after emptying */
  for (size_t i = 0; i < r.n; i += 3)
    op_insert(&t, &r, i);
  sweep(&t, &r, &c);
  free(order);

  t_destroy(&t);
  CHECK(c.live == 0 && c.allocs == c.frees, "destroy leaked: %zu bytes, %ld allocs, %ld frees",
        c.live, c.allocs, c.frees);
  CHECK(c.size_mismatch == 0, "%ld frees with a size other than the allocation's",
        c.size_mismatch);
  printf("  %s table: %zu keys, %ld operations, peak %zu entries in %zu bytes (%.1f bytes an "
         "entry), %ld growths, %ld allocations, all freed\n",
         verts ? "vertex" : "node", r.n, ops, peak_count, peak_bytes,
         (double)peak_bytes / (double)peak_count, grows, c.allocs);
  ref_free(&r);
}

/* A small table kept at high load (12 entries in 16 slots, no growth), checked after every
 * step: runs wrap around the end of the slot array and deletions shift across it. */
static void
test_high_load(int verts, uint64_t seed)
{
  uint64_t rng = seed;
  counting_t c;
  sd_allocator_t a = counting_allocator(&c);
  ref_t r;
  ref_init(&r, 48, verts, &rng);
  table_t t;
  CHECK(t_new(&t, verts, 0, &a) == SD_OK, "new table");
  const size_t bytes0 = t_bytes(&t);
  for (int it = 0; it < 20000; it++) {
    const size_t idx = test_rand(&rng) % r.n;
    if (r.count < 12 && !r.present[idx])
      op_insert(&t, &r, idx);
    else
      op_remove(&t, &r, idx);
    for (size_t i = 0; i < r.n; i++) {
      const void *slot = t_find(&t, r.key[i]);
      CHECK(r.present[i] ? slot && payload_ok(&t, slot, i) : slot == NULL,
            "high load, step %d: key %zu wrong", it, i);
    }
  }
  CHECK(t_bytes(&t) == bytes0, "a table of at most 12 entries grew");
  sweep(&t, &r, &c);
  t_destroy(&t);
  CHECK(c.live == 0, "leak");
  ref_free(&r);
}

/* ---- allocation failure ----------------------------------------------------------------- */
static long oom_checks;

static void
test_oom(int verts)
{
  uint64_t rng = 99;
  counting_t c;
  sd_allocator_t a = counting_allocator(&c);
  table_t t;
  /* creation: the header, then the slots, can fail; nothing stays allocated */
  for (long allow = 0; allow < 2; allow++) {
    c.fail_after = allow;
    CHECK(t_new(&t, verts, 1000, &a) == SD_ERR_OUT_OF_MEMORY, "new with %ld allocations", allow);
    CHECK((verts ? (void *)t.vt : (void *)t.nodes) == NULL, "failed new left *out set");
    CHECK(c.live == 0, "failed new leaked %zu bytes", c.live);
    oom_checks++;
  }
  c.fail_after = -1;
  ref_t r;
  ref_init(&r, 3000, verts, &rng);
  CHECK(t_new(&t, verts, 0, &a) == SD_OK, "new");
  /* fill; with allocation refused, inserts succeed until one needs growth, which fails and
   * leaves the table exactly as it was */
  size_t next = 0;
  int failures = 0;
  while (next < r.n && failures < 6) {
    c.fail_after = 0;
    void *slot;
    int created;
    const size_t count = t_count(&t), bytes = t_bytes(&t), live = c.live;
    sd_status_t st = t_insert(&t, r.key[next], &slot, &created);
    if (st == SD_OK) {
      CHECK(created, "fresh key not created");
      put_payload(&t, slot, next);
      r.present[next++] = 1;
      r.count++;
      continue;
    }
    CHECK(st == SD_ERR_OUT_OF_MEMORY, "insert under a failing allocator: %s",
          sd_status_string(st));
    CHECK(t_count(&t) == count && t_bytes(&t) == bytes && c.live == live,
          "failed insert changed the table");
    CHECK(t_find(&t, r.key[next]) == NULL, "failed insert left the key in");
    CHECK(t_reserve(&t, 1000000) == SD_ERR_OUT_OF_MEMORY, "reserve under a failing allocator");
    sweep(&t, &r, &c);
    /* a present key is still "inserted" (found) without allocating */
    if (next > 0) {
      CHECK(t_insert(&t, r.key[0], &slot, &created) == SD_OK && !created &&
            payload_ok(&t, slot, 0), "insert of a present key needed memory");
    }
    failures++;
    oom_checks++;
    c.fail_after = 1; /* let exactly the growth through */
    op_insert(&t, &r, next++);
    sweep(&t, &r, &c);
  }
  CHECK(failures == 6, "only %d growth failures in %zu inserts", failures, next);
  t_destroy(&t);
  CHECK(c.live == 0, "leak after OOM tests");
  ref_free(&r);
}

/* The hierarchy operations that allocate: add_roots and bisect fail cleanly too. */
static void
test_nodes_oom(void)
{
  counting_t c;
  sd_allocator_t a = counting_allocator(&c);
  sd_nodes_t *t;
  CHECK(sd_nodes_new(0, &a, &t) == SD_OK, "new");
  /* fill the fresh table to just below growth with keys no root has (level 63), so that
   * adding the roots must grow it */
  c.fail_after = 0; /* from here on, anything that needs to grow fails */
  for (sd_key_t k = (sd_key_t)63 << 57; sd_nodes_reserve(t, SD_ROOTS) == SD_OK; k++) {
    sd_node_t *n;
    CHECK(sd_nodes_insert(t, k, &n, NULL) == SD_OK, "fill");
  }
  const size_t filled = sd_nodes_count(t);
  CHECK(sd_nodes_add_roots(t) == SD_ERR_OUT_OF_MEMORY && sd_nodes_count(t) == filled,
        "add_roots under a failing allocator");
  for (int id = 0; id < SD_ROOTS; id++) {
    sd_simplex_t r;
    sd_simplex_root(id, &r);
    CHECK(!sd_nodes_find(t, sd_simplex_key(&r)), "failed add_roots left root %d", id);
  }
  oom_checks++;
  c.fail_after = -1;
  CHECK(sd_nodes_add_roots(t) == SD_OK && sd_nodes_count(t) == filled + SD_ROOTS, "add_roots");
  /* bisect leaves of root 0's subtree with allocation refused until one needs growth */
  sd_simplex_t s;
  sd_simplex_root(0, &s);
  int failed = 0;
  for (int it = 0; it < 2000 && failed < 3; it++) {
    c.fail_after = 0;
    const size_t count = sd_nodes_count(t);
    sd_status_t st = sd_nodes_bisect(t, &s);
    if (st == SD_OK) {
      CHECK(sd_nodes_count(t) == count + 2 && !sd_nodes_is_leaf(t, &s), "bisect");
      sd_simplex_child(&s, (int)(it % 2), &s);
      continue;
    }
    CHECK(st == SD_ERR_OUT_OF_MEMORY, "bisect: %s", sd_status_string(st));
    sd_simplex_t ch;
    sd_simplex_child(&s, 0, &ch);
    CHECK(sd_nodes_count(t) == count && sd_nodes_is_leaf(t, &s) &&
          sd_nodes_find(t, sd_simplex_key(&ch)) == NULL, "failed bisect changed the table");
    failed++;
    oom_checks++;
    c.fail_after = -1;
  }
  CHECK(failed == 3, "bisect never needed to grow");
  CHECK(sd_nodes_bytes(t) == c.live, "bytes");
  sd_nodes_destroy(t);
  CHECK(c.live == 0 && c.size_mismatch == 0, "leak");
}

/* Vertex keys: round trip, never SD_KEY_NONE, the channel limits, zeroed new values. */
static void
test_vertex_keys(void)
{
  uint64_t rng = 5;
  for (int it = 0; it < 20000; it++) {
    sd_coord_t x[SD_DIM], y[SD_DIM];
    for (int j = 0; j < SD_DIM; j++) {
      const uint64_t r = test_rand(&rng);
      x[j] = (sd_coord_t)(r % 4 == 0 ? 0 : r % 4 == 1 ? SD_N : (r >> 8) % (SD_N + 1));
    }
    const sd_key_t k = sd_vertex_key(x);
    CHECK(k != SD_KEY_NONE, "vertex key is SD_KEY_NONE");
    sd_vertex_from_key(k, y);
    CHECK(memcmp(x, y, sizeof x) == 0, "vertex key round trip");
    /* changing one coordinate changes the key */
    const int j = (int)(test_rand(&rng) % SD_DIM);
    y[j] = x[j] == SD_N ? 0 : x[j] + 1;
    CHECK(sd_vertex_key(y) != k, "two points share a vertex key");
  }
  counting_t c;
  sd_allocator_t a = counting_allocator(&c);
  sd_verts_t *v = (sd_verts_t *)&c; /* must be overwritten with NULL on failure */
  CHECK(sd_verts_new(0, 10, &a, &v) == SD_ERR_INVALID_ARGUMENT && v == NULL, "0 channels");
  CHECK(sd_verts_new(SD_MAX_CHANNELS + 1, 10, &a, &v) == SD_ERR_INVALID_ARGUMENT && v == NULL,
        "too many channels");
  CHECK(c.allocs == 0, "rejected arguments allocated");
  CHECK(sd_verts_new(SD_MAX_CHANNELS, 10, &a, &v) == SD_OK, "max channels");
  CHECK(sd_verts_channels(v) == SD_MAX_CHANNELS, "channels");
  float *f;
  int created;
  CHECK(sd_verts_insert(v, 12345, &f, &created) == SD_OK && created, "insert");
  for (int ch = 0; ch < SD_MAX_CHANNELS; ch++) {
    CHECK(f[ch] == 0.0f, "new vertex channel %d not zero", ch);
    f[ch] = (float)ch;
  }
  CHECK(sd_verts_find(v, 12345)[SD_MAX_CHANNELS - 1] == SD_MAX_CHANNELS - 1, "values");
  CHECK(sd_verts_bytes(v) == c.live, "bytes");
  sd_verts_destroy(v);
  sd_verts_destroy(NULL);
  sd_nodes_destroy(NULL);
  CHECK(c.live == 0, "leak");
  /* slots are the key and the channels padded to 8 bytes: 16 bytes for 2 channels (the
   * memory goal is 24 bytes a vertex), 24 for 4, 32 for 6, plus one control byte each (cap of
   * them: the difference between two sizes over 8); the header is the rest */
  size_t b[3];
  for (int m = 0; m < 3; m++) {
    CHECK(sd_verts_new(2 + 2 * m, 1000, &a, &v) == SD_OK, "new");
    b[m] = sd_verts_bytes(v);
    sd_verts_destroy(v);
  }
  const size_t d = b[1] - b[0];
  CHECK(b[2] - b[1] == d && d % 8 == 0 && b[0] > 2 * d + d / 8 && b[0] - 2 * d - d / 8 < 256,
        "slot sizes: %zu %zu %zu bytes", b[0], b[1], b[2]);
  CHECK(sd_verts_new(2, 0, &a, &v) == SD_OK, "new");
  sd_verts_destroy(v);
}

int
main(void)
{
  printf("test_table (d=%d):\n", SD_DIM);
  test_reference(0, 11);
  test_reference(1, 12);
  test_high_load(0, 13);
  test_high_load(1, 14);
  test_oom(0);
  test_oom(1);
  test_nodes_oom();
  test_vertex_keys();
  printf("test_table (d=%d): %ld full sweeps, %ld allocation failures handled, %ld checks: ok\n",
         SD_DIM, sweeps, oom_checks, sd_test_checks);
  return 0;
}
