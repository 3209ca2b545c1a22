/* test_alloc.h: a counting allocator that refuses its Nth allocation, for failing-allocator
 * sweeps: it tracks the live bytes and blocks (to find leaks) and checks that every free names
 * the size its allocation had. Include test_util.h first (CHECK). */
#ifndef SD_TEST_ALLOC_H
#define SD_TEST_ALLOC_H

#include <stdlib.h>
#include <string.h>

#include "sd/sd_base.h"

typedef struct {
  long count;    /* allocations asked for while armed */
  long fail_at;  /* refuse the allocation with this 1-based number; 0 = never */
  long failures; /* allocations refused */
  int armed;     /* 0: nothing is counted or refused (while a test verifies) */
  size_t live_bytes;
  long live_blocks;
  size_t largest; /* the largest block asked for while armed */
} test_alloc_t;

/* A header before each block records its size, so free can be checked against it. */
#define TEST_ALLOC_HDR 16

static inline void *
test_alloc_alloc(void *user, size_t size)
{
  test_alloc_t *o = (test_alloc_t *)user;
  if (o->armed && size > o->largest)
    o->largest = size;
  if (o->armed && ++o->count == o->fail_at) {
    o->failures++;
    return NULL;
  }
  unsigned char *p = (unsigned char *)malloc(size + TEST_ALLOC_HDR);
  if (!p)
    return NULL;
  memcpy(p, &size, sizeof size);
  o->live_bytes += size;
  o->live_blocks++;
  return p + TEST_ALLOC_HDR;
}

static inline void
test_alloc_free(void *user, void *ptr, size_t size)
{
  test_alloc_t *o = (test_alloc_t *)user;
  if (!ptr)
    return;
  unsigned char *p = (unsigned char *)ptr - TEST_ALLOC_HDR;
  size_t had;
  memcpy(&had, p, sizeof had);
  /* libsd passes 1 for a zero-size block (sd__free) */
  CHECK(had == size || (had == 0 && size == 1), "free of a %zu-byte block says %zu", had, size);
  o->live_bytes -= had;
  o->live_blocks--;
  free(p);
}

/* An armed allocator that refuses allocation fail_at (0 = none), and the sd_allocator_t for it. */
static inline sd_allocator_t
test_alloc_init(test_alloc_t *o, long fail_at)
{
  memset(o, 0, sizeof *o);
  o->fail_at = fail_at;
  o->armed = 1;
  sd_allocator_t a = {test_alloc_alloc, test_alloc_free, o};
  return a;
}

#endif
