/* table.c: the open-addressing hash table behind the node and vertex stores.
 *
 * Both stores are arrays of fixed-size slots whose first 8 bytes are the key, and beside them
 * one control byte per slot: empty, being claimed, or 7 bits of the key's hash. Linear probing
 * scans the control bytes, which are dense (64 slots a cache line), and looks at a slot only when
 * its 7 bits match, so a lookup that misses costs about one cache line even at load 0.8, and one
 * that hits a second line, the slot's. A key, once in a slot, stays there until an exclusive
 * removal or rehash: that is what lets lookups run with no lock beside threads that insert
 * (sd__table_claim: a compare-and-swap of the control byte from empty to claimed, the key and the
 * prepared payload, then the hash bits with release order; an empty slot's bytes are never read),
 * and what keeps slot pointers valid between exclusive operations. Removal shifts the rest of the
 * run back (Knuth's algorithm R), so there are no tombstones and a pruned table is as fast as a
 * fresh one. The home slot is a multiply-shift of the mixed key over any capacity, which lets the
 * table grow by half instead of doubling (less memory between growths); the same map, monotone in
 * the hash, keeps a rehash writing the new array nearly in order.
 */
/* madvise and MADV_HUGEPAGE (Linux) are outside POSIX: glibc declares them with these */
#if defined(__linux__)
#define _DEFAULT_SOURCE
#endif
#include "table.h"

#include <stdint.h>
#include <string.h>
#if defined(__linux__)
#include <sys/mman.h>
#endif

#include "gate.h"
#include "internal.h"

#define MAX_LOAD_NUM 4
#define MAX_LOAD_DEN 5
#define CTRL_EMPTY 0x80u
#define CTRL_BUSY 0x81u

static size_t
home_of(uint64_t h, size_t cap)
{
  return (size_t)(((h >> 32) * (uint64_t)cap) >> 32);
}

static unsigned char
tag_of(uint64_t h)
{
  return (unsigned char)(h & 0x7f);
}

static sd_key_t *
key_at(const sd__table_t *t, size_t i)
{
  return (sd_key_t *)(void *)(t->slots + i * t->stride);
}

static size_t
limit_of(size_t cap)
{
  return cap / MAX_LOAD_DEN * MAX_LOAD_NUM + cap % MAX_LOAD_DEN * MAX_LOAD_NUM / MAX_LOAD_DEN;
}

static size_t
block_bytes(size_t cap, size_t stride)
{
  return cap * (stride + 1);
}

/* Ask the kernel for huge pages under a large slot array from libc's allocator. Lookups land at
 * random in it: with 4 KiB pages each one in a table of tens of MB misses the TLB as well as the
 * caches, and the page walk doubles the wait. Advice only (nothing depends on it being taken),
 * and never on memory the caller's own allocator provides. */
static void
advise_huge(const sd__table_t *t, void *p, size_t n)
{
#if defined(__linux__) && defined(MADV_HUGEPAGE)
  const uintptr_t huge = (uintptr_t)1 << 21;
  const uintptr_t a = ((uintptr_t)p + huge - 1) & ~(huge - 1);
  const uintptr_t e = ((uintptr_t)p + n) & ~(huge - 1);
  if (t->alloc.alloc == sd_allocator_default()->alloc && n >= 4 * huge && e > a)
    (void)madvise((void *)a, e - a, MADV_HUGEPAGE);
#else
  (void)t, (void)p, (void)n;
#endif
}

/* An empty array of cap slots: only the control bytes say so (an empty slot's bytes are never
 * read), which keeps a growth to writing what it moves. */
static void
fill_empty(const sd__table_t *t, unsigned char *block, size_t cap)
{
  memset(block + cap * t->stride, CTRL_EMPTY, cap);
}

sd_status_t
sd__table_init(sd__table_t *t, size_t stride, size_t capacity, const sd_allocator_t *alloc)
{
  memset(t, 0, sizeof *t);
  t->alloc = alloc ? *alloc : *sd_allocator_default();
  t->stride = stride;
  if (stride < sizeof(sd_key_t) || stride > SD_TABLE_SLOT_MAX || stride % sizeof(sd_key_t))
    return SD_ERR_INVALID_ARGUMENT;
  if (capacity > ((size_t)1 << 40))
    return SD_ERR_LIMIT;
  /* exactly enough for `capacity` keys at the load limit: any capacity works (multiply-shift) */
  size_t cap = capacity + capacity / 4 + 1;
  if (cap < 16)
    cap = 16;
  t->slots = sd__alloc(&t->alloc, block_bytes(cap, stride));
  if (!t->slots)
    return SD_ERR_OUT_OF_MEMORY;
  advise_huge(t, t->slots, block_bytes(cap, stride));
  t->cap = cap;
  t->ctrl = t->slots + cap * stride;
  t->limit = limit_of(cap);
  fill_empty(t, t->slots, cap);
  return SD_OK;
}

void
sd__table_free(sd__table_t *t)
{
  sd__free(&t->alloc, t->slots, block_bytes(t->cap, t->stride));
  t->slots = t->ctrl = NULL;
  t->cap = t->count = t->limit = 0;
}

size_t
sd__table_bytes(const sd__table_t *t)
{
  return block_bytes(t->cap, t->stride);
}

void
sd__table_set_empty(sd__table_t *t, const void *payload)
{
  memcpy(t->empty, payload, t->stride - sizeof(sd_key_t));
}

void *
sd__table_find(const sd__table_t *t, sd_key_t key)
{
  const uint64_t h = sd__mix64(key);
  const unsigned char tag = tag_of(h);
  const size_t home = home_of(h, t->cap);
  /* the key is most likely at or just after its home: fetch that line beside the control byte's,
   * so that a lookup in a table larger than the caches waits for one miss, not two in a row */
  __builtin_prefetch(key_at(t, home));
  for (size_t i = home;;) {
    /* the acquire pairs with the claim's release: the tag seen, the key is there too */
    const unsigned char c = __atomic_load_n(&t->ctrl[i], __ATOMIC_ACQUIRE);
    if (c == tag && __atomic_load_n(key_at(t, i), __ATOMIC_RELAXED) == key)
      return key_at(t, i);
    if (c == CTRL_EMPTY)
      return NULL;
    if (++i == t->cap)
      i = 0;
  }
}

void
sd__table_prefetch(const sd__table_t *t, sd_key_t key)
{
  const size_t home = home_of(sd__mix64(key), t->cap);
  __builtin_prefetch(&t->ctrl[home]);
  __builtin_prefetch(key_at(t, home));
}

int
sd__table_claim(sd__table_t *t, sd_key_t key, void **slot)
{
  const uint64_t h = sd__mix64(key);
  const unsigned char tag = tag_of(h);
  for (size_t i = home_of(h, t->cap);;) {
    unsigned char c = __atomic_load_n(&t->ctrl[i], __ATOMIC_ACQUIRE);
    if (c == CTRL_EMPTY) {
      if (__atomic_compare_exchange_n(&t->ctrl[i], &c, (unsigned char)CTRL_BUSY, 0,
                                      __ATOMIC_ACQUIRE, __ATOMIC_ACQUIRE)) {
        /* the slot is ours: key and payload, then the tag that shows them (release) */
        __atomic_store_n(key_at(t, i), key, __ATOMIC_RELAXED);
        memcpy((unsigned char *)key_at(t, i) + sizeof key, t->empty, t->stride - sizeof key);
        __atomic_store_n(&t->ctrl[i], tag, __ATOMIC_RELEASE);
        *slot = key_at(t, i);
        return 1;
      }
      continue; /* someone claimed it first: look at it again */
    }
    /* Being claimed: it may be this very key, so wait (two stores away). Control bytes only go
     * from empty to claimed to full, so a thread inserting the same key cannot have claimed a
     * slot this probe has already passed: no duplicates. */
    if (c == CTRL_BUSY) {
#if defined(__GNUC__) && (defined(__x86_64__) || defined(__i386__))
      __builtin_ia32_pause();
#endif
      continue;
    }
    if (c == tag && __atomic_load_n(key_at(t, i), __ATOMIC_RELAXED) == key) {
      *slot = key_at(t, i);
      return 0;
    }
    if (++i == t->cap)
      i = 0;
  }
}

void
sd__table_add_count(sd__table_t *t, size_t n)
{
  t->count += n;
}

/* Re-insert every slot of the old array into a new one of capacity cap (exclusive). */
static sd_status_t
rehash(sd__table_t *t, size_t cap)
{
  unsigned char *block = sd__alloc(&t->alloc, block_bytes(cap, t->stride));
  if (!block)
    return SD_ERR_OUT_OF_MEMORY;
  advise_huge(t, block, block_bytes(cap, t->stride));
  fill_empty(t, block, cap);
  unsigned char *old = t->slots, *old_ctrl = t->ctrl;
  const size_t old_cap = t->cap;
  t->slots = block;
  t->ctrl = block + cap * t->stride;
  t->cap = cap;
  t->limit = limit_of(cap);
  for (size_t i = 0; i < old_cap; i++) {
    if (old_ctrl[i] & CTRL_EMPTY)
      continue;
    sd_key_t k;
    memcpy(&k, old + i * t->stride, sizeof k);
    size_t j = home_of(sd__mix64(k), cap);
    while (t->ctrl[j] != CTRL_EMPTY)
      if (++j == cap)
        j = 0;
    memcpy(t->slots + j * t->stride, old + i * t->stride, t->stride);
    t->ctrl[j] = old_ctrl[i];
  }
  sd__free(&t->alloc, old, block_bytes(old_cap, t->stride));
  return SD_OK;
}

/* ---- a rehash shared with the threads waiting at a gate ----------------------------------- */

/* Slots a helper takes at a time; tables under 4 chunks rehash alone. Small in the test builds,
 * so that the tests' trees share their rehashes too. */
#ifdef SD_ENABLE_ASSERT
#define CHUNK 256
#else
#define CHUNK 16384
#endif

typedef struct {
  sd__job_t job; /* first: the gate hands back this pointer */
  const sd__table_t *t;
  unsigned char *block; /* the new slots, then control bytes */
  size_t cap;
  const unsigned char *old, *old_ctrl;
  size_t old_cap;
  size_t fill_chunks, place_chunks;
  size_t fill_next, fill_done, place_next, place_done; /* atomic */
} rehash_job_t;

/* Copy old slot i into the new array, beside other threads doing the same with other keys: a
 * claimed (busy) control byte is someone else's slot. */
static void
place_shared(const rehash_job_t *r, const unsigned char *src, unsigned char tag)
{
  sd_key_t k;
  memcpy(&k, src, sizeof k);
  const size_t stride = r->t->stride;
  unsigned char *ctrl = r->block + r->cap * stride;
  for (size_t j = home_of(sd__mix64(k), r->cap);;) {
    unsigned char c = __atomic_load_n(&ctrl[j], __ATOMIC_RELAXED);
    if (c == CTRL_EMPTY && __atomic_compare_exchange_n(&ctrl[j], &c, (unsigned char)CTRL_BUSY, 0,
                                                       __ATOMIC_RELAXED, __ATOMIC_RELAXED)) {
      memcpy(r->block + j * stride, src, stride);
      __atomic_store_n(&ctrl[j], tag, __ATOMIC_RELEASE);
      return;
    }
    if (++j == r->cap)
      j = 0;
  }
}

static void
rehash_run(sd__job_t *job)
{
  rehash_job_t *r = (rehash_job_t *)(void *)job;
  const size_t stride = r->t->stride;
  for (;;) { /* first every chunk of the new array is made empty */
    const size_t c = __atomic_fetch_add(&r->fill_next, 1, __ATOMIC_RELAXED);
    if (c >= r->fill_chunks)
      break;
    const size_t i0 = c * CHUNK, n = r->cap - i0 < CHUNK ? r->cap - i0 : CHUNK;
    memset(r->block + r->cap * stride + i0, CTRL_EMPTY, n);
    __atomic_fetch_add(&r->fill_done, 1, __ATOMIC_RELEASE);
  }
  for (unsigned spins = 0; __atomic_load_n(&r->fill_done, __ATOMIC_ACQUIRE) < r->fill_chunks;)
    sd__relax(&spins);
  for (;;) { /* then the old slots go in, a chunk at a time */
    const size_t c = __atomic_fetch_add(&r->place_next, 1, __ATOMIC_RELAXED);
    if (c >= r->place_chunks)
      break;
    const size_t i1 = (c + 1) * CHUNK < r->old_cap ? (c + 1) * CHUNK : r->old_cap;
    for (size_t i = c * CHUNK; i < i1; i++)
      if (!(r->old_ctrl[i] & CTRL_EMPTY))
        place_shared(r, r->old + i * stride, r->old_ctrl[i]);
    __atomic_fetch_add(&r->place_done, 1, __ATOMIC_RELEASE);
  }
}

/* rehash, with the threads waiting at gate g taking chunks of it (g holds exclusive). */
static sd_status_t
rehash_shared(sd__table_t *t, size_t cap, sd__gate_t *g)
{
  if (!g || cap < 4 * CHUNK)
    return rehash(t, cap);
  rehash_job_t r;
  memset(&r, 0, sizeof r);
  r.job.run = rehash_run;
  r.t = t;
  r.block = sd__alloc(&t->alloc, block_bytes(cap, t->stride));
  if (!r.block)
    return SD_ERR_OUT_OF_MEMORY;
  advise_huge(t, r.block, block_bytes(cap, t->stride));
  r.cap = cap;
  r.old = t->slots;
  r.old_ctrl = t->ctrl;
  r.old_cap = t->cap;
  r.fill_chunks = (cap + CHUNK - 1) / CHUNK;
  r.place_chunks = (t->cap + CHUNK - 1) / CHUNK;
  sd__gate_offer(g, &r.job);
  rehash_run(&r.job);
  for (unsigned spins = 0; __atomic_load_n(&r.place_done, __ATOMIC_ACQUIRE) < r.place_chunks;)
    sd__relax(&spins);
  sd__gate_withdraw(g);
  sd__free(&t->alloc, t->slots, block_bytes(t->cap, t->stride));
  t->slots = r.block;
  t->ctrl = r.block + cap * t->stride;
  t->cap = cap;
  t->limit = limit_of(cap);
  return SD_OK;
}

/* The capacity after growing (by half, repeatedly) until count + extra fit; 0 if absurd. */
static size_t
grown_cap(const sd__table_t *t, size_t extra)
{
  size_t need = t->count + extra, cap = t->cap;
  while (need > limit_of(cap)) {
    if (cap > ((size_t)1 << 40))
      return 0;
    cap += cap / 2;
  }
  return cap;
}

sd_status_t
sd__table_reserve(sd__table_t *t, size_t extra)
{
  return sd__table_reserve_shared(t, extra, NULL);
}

sd_status_t
sd__table_reserve_shared(sd__table_t *t, size_t extra, sd__gate_t *g)
{
  size_t cap = grown_cap(t, extra);
  if (!cap)
    return SD_ERR_LIMIT;
  return cap == t->cap ? SD_OK : rehash_shared(t, cap, g);
}

size_t
sd__table_bytes_after(const sd__table_t *t, size_t extra)
{
  size_t cap = grown_cap(t, extra);
  return block_bytes(cap ? cap : t->cap, t->stride);
}

sd_status_t
sd__table_fit(sd__table_t *t, size_t extra)
{
  size_t need = t->count + extra;
  if (need > ((size_t)1 << 40))
    return SD_ERR_LIMIT;
  size_t cap = need + need / 4 + 1;
  if (cap < 16)
    cap = 16;
  while (limit_of(cap) < need)
    cap++;
  return cap == t->cap ? SD_OK : rehash(t, cap);
}

size_t
sd__table_index(const sd__table_t *t, const void *slot)
{
  return (size_t)((const unsigned char *)slot - t->slots) / t->stride;
}

sd_status_t
sd__table_insert(sd__table_t *t, sd_key_t key, void **slot, int *created)
{
  void *s = sd__table_find(t, key);
  if (s) {
    *slot = s;
    if (created)
      *created = 0;
    return SD_OK;
  }
  sd_status_t st = sd__table_reserve(t, 1);
  if (st != SD_OK)
    return st;
  sd__table_claim(t, key, slot);
  memset((unsigned char *)*slot + sizeof key, 0, t->stride - sizeof key);
  t->count++;
  if (created)
    *created = 1;
  return SD_OK;
}

int
sd__table_remove(sd__table_t *t, sd_key_t key)
{
  unsigned char *p = sd__table_find(t, key);
  if (!p)
    return 0;
  size_t hole = (size_t)(p - t->slots) / t->stride, j = hole;
  /* Algorithm R: walk the rest of the run; an entry whose home does not lie cyclically in
   * (hole, j] can move back into the hole, which keeps every probe sequence gap-free. */
  for (;;) {
    if (++j == t->cap)
      j = 0;
    if (t->ctrl[j] == CTRL_EMPTY)
      break;
    const size_t h = home_of(sd__mix64(*key_at(t, j)), t->cap);
    const int stays = hole <= j ? (hole < h && h <= j) : (hole < h || h <= j);
    if (stays)
      continue;
    memcpy(t->slots + hole * t->stride, t->slots + j * t->stride, t->stride);
    t->ctrl[hole] = t->ctrl[j];
    hole = j;
  }
  t->ctrl[hole] = CTRL_EMPTY;
  t->count--;
  return 1;
}

void *
sd__table_next(const sd__table_t *t, size_t *cursor)
{
  for (size_t i = *cursor; i < t->cap; i++) {
    if (!(t->ctrl[i] & CTRL_EMPTY)) {
      *cursor = i + 1;
      return key_at(t, i);
    }
  }
  *cursor = t->cap;
  return NULL;
}
