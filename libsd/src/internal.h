/* internal.h: helpers shared by libsd's sources; not installed. */
#ifndef SD_INTERNAL_H
#define SD_INTERNAL_H

#include "sd/sd_base.h"

/* Contract checks: on in test builds (-DSD_ENABLE_ASSERT), compiled out in the release
 * library, which never aborts. */
#ifdef SD_ENABLE_ASSERT
#include <stdio.h>
#include <stdlib.h>
#define SD_ASSERT(c)                                                                               \
  do {                                                                                             \
    if (!(c)) {                                                                                    \
      fprintf(stderr, "%s:%d: libsd assertion failed: %s\n", __FILE__, __LINE__, #c);              \
      abort();                                                                                     \
    }                                                                                              \
  } while (0)
#else
#define SD_ASSERT(c) ((void)0)
#endif

/* splitmix64's finaliser (docs/algorithms.md §8): a cheap, well-mixing 64-bit hash. */
static inline uint64_t
sd__mix64(uint64_t x)
{
  x ^= x >> 30;
  x *= 0xbf58476d1ce4e5b9ULL;
  x ^= x >> 27;
  x *= 0x94d049bb133111ebULL;
  x ^= x >> 31;
  return x;
}

/* Allocation through the injected allocator. */
void *sd__alloc(const sd_allocator_t *a, size_t size);
void sd__free(const sd_allocator_t *a, void *p, size_t size);

/* Write a formatted message into a caller buffer (NULL or 0 length allowed). Returns st. */
sd_status_t sd__fail(char *err, size_t errlen, sd_status_t st, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 4, 5)))
#endif
    ;

#endif
