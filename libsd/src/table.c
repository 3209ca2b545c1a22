/* table.c: the open-addressing hash table behind the node and vertex stores.
 *
 * Both stores are arrays of fixed-size slots whose first 8 bytes are the key (SD_KEY_NONE when
 * empty). Linear probing keeps a probe sequence inside one or two cache lines; backward-shift
 * deletion keeps every sequence gap-free without tombstones, so a pruned table is as fast as a
 * fresh one. The home slot is a multiply-shift of the mixed key over any capacity, which lets the
 * table grow by half instead of doubling (less memory between growths).
 */
#include "table.h"

#include <string.h>

#include "internal.h"

/* The largest slot: a vertex key and SD_MAX_CHANNELS floats (8 + 4 * 16 = 72 bytes). */
#define SLOT_MAX 80
#define MAX_LOAD_NUM 4
#define MAX_LOAD_DEN 5

static size_t
home(const sd__table_t *t, sd_key_t key)
{
  return (size_t)(((sd__mix64(key) >> 32) * (uint64_t)t->cap) >> 32);
}

static sd_key_t
slot_key(const sd__table_t *t, size_t i)
{
  sd_key_t k;
  memcpy(&k, t->slots + i * t->stride, sizeof k);
  return k;
}

static void
fill_empty(unsigned char *slots, size_t cap, size_t stride)
{
  memset(slots, 0, cap * stride);
  const sd_key_t none = SD_KEY_NONE;
  for (size_t i = 0; i < cap; i++)
    memcpy(slots + i * stride, &none, sizeof none);
}

sd_status_t
sd__table_init(sd__table_t *t, size_t stride, size_t capacity, const sd_allocator_t *alloc)
{
  memset(t, 0, sizeof *t);
  t->alloc = alloc ? *alloc : *sd_allocator_default();
  t->stride = stride;
  if (stride < sizeof(sd_key_t) || stride > SLOT_MAX)
    return SD_ERR_INVALID_ARGUMENT;
  if (capacity > ((size_t)1 << 40))
    return SD_ERR_LIMIT;
  /* exactly enough for `capacity` keys at the load limit: any capacity works (multiply-shift) */
  size_t cap = capacity + capacity / 4 + 1;
  if (cap < 16)
    cap = 16;
  t->slots = sd__alloc(&t->alloc, cap * stride);
  if (!t->slots)
    return SD_ERR_OUT_OF_MEMORY;
  fill_empty(t->slots, cap, stride);
  t->cap = cap;
  return SD_OK;
}

void
sd__table_free(sd__table_t *t)
{
  sd__free(&t->alloc, t->slots, t->cap * t->stride);
  t->slots = NULL;
  t->cap = t->count = 0;
}

/* How far slot i lies past the home slot of the key stored there. */
static size_t
displacement(const sd__table_t *t, size_t i, sd_key_t k)
{
  size_t h = home(t, k);
  return i >= h ? i - h : i + t->cap - h;
}

void *
sd__table_find(const sd__table_t *t, sd_key_t key)
{
  /* Robin Hood order: along a run, displacements never drop by more than one per slot, so a
   * key is absent as soon as a resident sits nearer its home than the key would (a miss stops
   * after about as many probes as a hit, even at load 0.8) */
  size_t i = home(t, key);
  for (size_t dist = 0;; dist++) {
    sd_key_t k = slot_key(t, i);
    if (k == key)
      return t->slots + i * t->stride;
    if (k == SD_KEY_NONE || displacement(t, i, k) < dist)
      return NULL;
    if (++i == t->cap)
      i = 0;
  }
}

/* Place the slot at src (its key first) in Robin Hood order; returns where that key landed. The
 * table must have a free slot. */
static unsigned char *
place(sd__table_t *t, const unsigned char *src)
{
  unsigned char carry[SLOT_MAX], tmp[SLOT_MAX];
  unsigned char *mine = NULL;
  memcpy(carry, src, t->stride);
  sd_key_t ck;
  memcpy(&ck, carry, sizeof ck);
  size_t i = home(t, ck), dist = 0;
  for (;;) {
    unsigned char *slot = t->slots + i * t->stride;
    sd_key_t k;
    memcpy(&k, slot, sizeof k);
    if (k == SD_KEY_NONE) {
      memcpy(slot, carry, t->stride);
      return mine ? mine : slot;
    }
    size_t kd = displacement(t, i, k);
    if (kd < dist) {
      /* the resident is richer (nearer its home): it moves on, the carried key stays */
      memcpy(tmp, slot, t->stride);
      memcpy(slot, carry, t->stride);
      memcpy(carry, tmp, t->stride);
      if (!mine)
        mine = slot;
      dist = kd;
    }
    if (++i == t->cap)
      i = 0;
    dist++;
  }
}

/* Re-insert every slot of the old array into a new one of capacity cap. */
static sd_status_t
rehash(sd__table_t *t, size_t cap)
{
  unsigned char *slots = sd__alloc(&t->alloc, cap * t->stride);
  if (!slots)
    return SD_ERR_OUT_OF_MEMORY;
  fill_empty(slots, cap, t->stride);
  unsigned char *old = t->slots;
  size_t old_cap = t->cap;
  t->slots = slots;
  t->cap = cap;
  for (size_t i = 0; i < old_cap; i++) {
    sd_key_t k;
    memcpy(&k, old + i * t->stride, sizeof k);
    if (k == SD_KEY_NONE)
      continue;
    place(t, old + i * t->stride);
  }
  sd__free(&t->alloc, old, old_cap * t->stride);
  return SD_OK;
}

/* The capacity after growing (by half, repeatedly) until count + extra fit; 0 if absurd. */
static size_t
grown_cap(const sd__table_t *t, size_t extra)
{
  size_t need = t->count + extra, cap = t->cap;
  while (need * MAX_LOAD_DEN > cap * MAX_LOAD_NUM) {
    if (cap > ((size_t)1 << 40))
      return 0;
    cap += cap / 2;
  }
  return cap;
}

sd_status_t
sd__table_reserve(sd__table_t *t, size_t extra)
{
  size_t cap = grown_cap(t, extra);
  if (!cap)
    return SD_ERR_LIMIT;
  return cap == t->cap ? SD_OK : rehash(t, cap);
}

size_t
sd__table_bytes_after(const sd__table_t *t, size_t extra)
{
  size_t cap = grown_cap(t, extra);
  return (cap ? cap : t->cap) * t->stride;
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
  unsigned char fresh[SLOT_MAX];
  memset(fresh, 0, t->stride);
  memcpy(fresh, &key, sizeof key);
  *slot = place(t, fresh);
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
  size_t hole = (size_t)(p - t->slots) / t->stride;
  /* Backward shift: pull the rest of the run back by one until a key at its home (or a gap),
   * which keeps the Robin Hood order and needs no tombstones. */
  for (;;) {
    size_t j = hole + 1 == t->cap ? 0 : hole + 1;
    sd_key_t k = slot_key(t, j);
    if (k == SD_KEY_NONE || displacement(t, j, k) == 0)
      break;
    memcpy(t->slots + hole * t->stride, t->slots + j * t->stride, t->stride);
    hole = j;
  }
  const sd_key_t none = SD_KEY_NONE;
  memcpy(t->slots + hole * t->stride, &none, sizeof none);
  t->count--;
  return 1;
}

void *
sd__table_next(const sd__table_t *t, size_t *cursor)
{
  for (size_t i = *cursor; i < t->cap; i++) {
    if (slot_key(t, i) != SD_KEY_NONE) {
      *cursor = i + 1;
      return t->slots + i * t->stride;
    }
  }
  *cursor = t->cap;
  return NULL;
}
