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

void *
sd__table_find(const sd__table_t *t, sd_key_t key)
{
  size_t i = home(t, key);
  for (;;) {
    sd_key_t k = slot_key(t, i);
    if (k == key)
      return t->slots + i * t->stride;
    if (k == SD_KEY_NONE)
      return NULL;
    if (++i == t->cap)
      i = 0;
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
    size_t j = home(t, k);
    while (slot_key(t, j) != SD_KEY_NONE)
      if (++j == cap)
        j = 0;
    memcpy(slots + j * t->stride, old + i * t->stride, t->stride);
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
  size_t i = home(t, key);
  while (slot_key(t, i) != SD_KEY_NONE)
    if (++i == t->cap)
      i = 0;
  unsigned char *p = t->slots + i * t->stride;
  memset(p, 0, t->stride);
  memcpy(p, &key, sizeof key);
  t->count++;
  *slot = p;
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
  /* Backward shift: move later members of the run into the hole when their home slot does not
   * lie (cyclically) strictly between the hole and their position. */
  size_t j = hole;
  for (;;) {
    if (++j == t->cap)
      j = 0;
    sd_key_t k = slot_key(t, j);
    if (k == SD_KEY_NONE)
      break;
    size_t h = home(t, k);
    int movable = hole <= j ? (h <= hole || h > j) : (h <= hole && h > j);
    if (movable) {
      memcpy(t->slots + hole * t->stride, t->slots + j * t->stride, t->stride);
      hole = j;
    }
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
