/* table.h: the generic open-addressing table shared by the node and vertex stores (internal).
 *
 * Slots never move except in sd__table_remove, sd__table_reserve/fit (rehash) and
 * sd__table_free, so a slot pointer from a lookup stays valid until one of those runs. Lookups
 * (sd__table_find) and claims (sd__table_claim) may run concurrently from any number of threads;
 * everything else needs exclusive access. */
#ifndef SD_TABLE_H
#define SD_TABLE_H

#include "sd/sd_base.h"

/* The largest slot: a vertex key and SD_MAX_CHANNELS floats (8 + 4 * 16 = 72 bytes). */
#define SD_TABLE_SLOT_MAX 80

typedef struct sd__table {
  unsigned char *slots; /* cap slots of stride bytes; the key is the first 8 bytes */
  unsigned char *ctrl;  /* cap control bytes (after the slots, in the same block) */
  size_t stride;
  size_t cap;
  size_t count; /* keys stored (claims by the tree are added in batches: sd__table_add_count) */
  size_t limit; /* most keys before the table must grow (the load limit times cap) */
  /* what an empty slot holds after its key: a claimed slot starts with this payload */
  unsigned char empty[SD_TABLE_SLOT_MAX];
  sd_allocator_t alloc;
} sd__table_t;

sd_status_t sd__table_init(sd__table_t *t, size_t stride, size_t capacity,
                           const sd_allocator_t *alloc);
void sd__table_free(sd__table_t *t);
/* The slot with this key, or NULL. Safe beside concurrent claims. */
void *sd__table_find(const sd__table_t *t, sd_key_t key);
/* Start fetching the lines a find of key will read: several lookups then wait for their cache
 * misses together instead of one after the other. */
void sd__table_prefetch(const sd__table_t *t, sd_key_t key);
/* Find or insert (growing as needed), then zero a new slot's payload. Exclusive. */
sd_status_t sd__table_insert(sd__table_t *t, sd_key_t key, void **slot, int *created);
int sd__table_remove(sd__table_t *t, sd_key_t key);
sd_status_t sd__table_reserve(sd__table_t *t, size_t extra);
void *sd__table_next(const sd__table_t *t, size_t *cursor);

/* Bytes the slots (and control bytes) would take after the growth that inserting `extra` more keys triggers (the
 * current size if none is needed). */
size_t sd__table_bytes_after(const sd__table_t *t, size_t extra);
/* Shrink (or grow) to the smallest capacity holding count + extra at the load limit. */
sd_status_t sd__table_fit(sd__table_t *t, size_t extra);
/* sd__table_reserve inside an exclusive section of gate g (NULL: alone): the threads waiting at
 * the gate take chunks of the rehash. */
struct sd__gate;
sd_status_t sd__table_reserve_shared(sd__table_t *t, size_t extra, struct sd__gate *g);
/* Bytes the slot array and its control bytes take. */
size_t sd__table_bytes(const sd__table_t *t);
/* Slot index of a slot pointer returned by find/insert/next. */
size_t sd__table_index(const sd__table_t *t, const void *slot);

/* Set the payload a claimed slot starts with (stride - 8 bytes after the key). Exclusive. The
 * tree's vertex table starts its vertices pending (channel 0 NaN). */
void sd__table_set_empty(sd__table_t *t, const void *payload);

/* 1 if slot i holds a key (only the control byte says: an empty slot's bytes are garbage). */
static inline int
sd__table_used(const sd__table_t *t, size_t i)
{
  return !(t->ctrl[i] & 0x80);
}

/* Claim key without taking a lock: returns 1 and the new slot (holding the empty payload) if
 * this call inserted it, 0 and the existing slot if it was there (possibly inserted a moment ago
 * by another thread). Never grows and does not count: the caller guarantees a free slot (count +
 * claims in flight < cap) and adds its claims with sd__table_add_count. */
int sd__table_claim(sd__table_t *t, sd_key_t key, void **slot);
/* Add n claimed keys to the count. Exclusive, or under the caller's own accounting. */
void sd__table_add_count(sd__table_t *t, size_t n);

#endif
