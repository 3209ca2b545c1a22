/* test_util.h: the check macro and small helpers shared by libsd's test programs. */
#ifndef SD_TEST_UTIL_H
#define SD_TEST_UTIL_H

#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>

static long sd_test_checks;

/* Count a check; on failure print where and what, and exit non-zero (the run fails). */
#define CHECK(cond, ...)                                                   \
  do {                                                                     \
    sd_test_checks++;                                                      \
    if (!(cond)) {                                                         \
      fprintf(stderr, "%s:%d: check failed: %s: ", __FILE__, __LINE__, #cond); \
      fprintf(stderr, __VA_ARGS__);                                        \
      fputc('\n', stderr);                                                 \
      exit(1);                                                             \
    }                                                                      \
  } while (0)

/* Deterministic 64-bit PRNG (splitmix64), so every run checks the same cases. */
static inline uint64_t
test_rand(uint64_t *state)
{
  uint64_t z = (*state += 0x9e3779b97f4a7c15ULL);
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}

/* Uniform double in [0, 1). */
static inline double
test_uniform(uint64_t *state)
{
  return (double)(test_rand(state) >> 11) * (1.0 / 9007199254740992.0);
}

#endif
