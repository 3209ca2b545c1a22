/* table.h: the generic open-addressing table shared by the node and vertex stores (internal). */
#ifndef SD_TABLE_H
#define SD_TABLE_H

#include "sd/sd_base.h"

typedef struct sd__table {
  unsigned char *slots; /* cap slots of stride bytes; the key is the first 8 bytes */
  size_t stride;
  size_t cap;
  size_t count;
  sd_allocator_t alloc;
} sd__table_t;

sd_status_t sd__table_init(sd__table_t *t, size_t stride, size_t capacity,
                           const sd_allocator_t *alloc);
void sd__table_free(sd__table_t *t);
void *sd__table_find(const sd__table_t *t, sd_key_t key);
sd_status_t sd__table_insert(sd__table_t *t, sd_key_t key, void **slot, int *created);
int sd__table_remove(sd__table_t *t, sd_key_t key);
sd_status_t sd__table_reserve(sd__table_t *t, size_t extra);
void *sd__table_next(const sd__table_t *t, size_t *cursor);

#endif

/* Bytes the slots would take after the growth that inserting `extra` more keys triggers (the
 * current size if none is needed). */
size_t sd__table_bytes_after(const sd__table_t *t, size_t extra);
/* Shrink (or grow) to the smallest capacity holding count + extra at the load limit. */
sd_status_t sd__table_fit(sd__table_t *t, size_t extra);
/* Slot index of a slot pointer returned by find/insert/next. */
size_t sd__table_index(const sd__table_t *t, const void *slot);
