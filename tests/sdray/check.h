/* check.h: the CHECK macro of sdray's C tests. Two flavours, chosen before the include:
 *  - default: CHECK(cond, fmt, ...) prints where and what, and exits 1 (the test stops);
 *  - with SDR_TEST_COUNT_FAILURES defined: CHECK(cond, label) prints and counts into `failures`,
 *    so a table-driven test reports every failing case; main() exits non-zero if any.
 */
#ifndef SDR_TEST_CHECK_H
#define SDR_TEST_CHECK_H

#include <stdio.h>
#include <stdlib.h>

#ifdef SDR_TEST_COUNT_FAILURES
static int failures;
#define CHECK(cond, label)                                                        \
  do {                                                                            \
    if (!(cond)) {                                                                \
      fprintf(stderr, "%s:%d: FAIL %s (%s)\n", __FILE__, __LINE__, label, #cond); \
      failures++;                                                                 \
    }                                                                             \
  } while (0)
#else
#define CHECK(cond, ...)                                                        \
  do {                                                                          \
    if (!(cond)) {                                                              \
      fprintf(stderr, "%s:%d: check failed: %s: ", __FILE__, __LINE__, #cond); \
      fprintf(stderr, __VA_ARGS__);                                             \
      fprintf(stderr, "\n");                                                    \
      exit(1);                                                                  \
    }                                                                           \
  } while (0)
#endif

#endif
