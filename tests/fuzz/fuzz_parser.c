/* fuzz_parser.c: libFuzzer harness for the scene parser (not part of `make check`).
 *
 * Build and run from the repository root (clang with libFuzzer, tools/deps.sh group "fuzz"):
 *   clang -std=c99 -D_POSIX_C_SOURCE=200809L -g -O1 -fsanitize=fuzzer,address,undefined \
 *     -Isdray/src tests/sdray/fuzz_parser.c sdray/src/lexer.c sdray/src/parser.c \
 *     sdray/src/scene.c -lm -o build/fuzz_parser
 *   build/fuzz_parser -max_total_time=300 -max_len=4096 build/fuzz-corpus tests/sdray/parser
 * Every input must either parse (and then print) or fail with a "file:line:col: error:"
 * message; anything else (a crash, a sanitizer report, a missing message) is a bug.
 */
#include "parser.h"

#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
  sdr_scene_t s;
  char err[512];
  /* the name gives #include a base: tests/sdray/parser/inc/... exists, so includes are fuzzed too */
  if (sdr_scene_parse("tests/sdray/parser/fuzz.sds", (const char *)data, size, &s, err,
                      sizeof err) == 0) {
    FILE *f = fopen("/dev/null", "w");
    if (f) {
      sdr_scene_print(&s, f);
      fclose(f);
    }
  } else if (strstr(err, ": error: ") == NULL) {
    abort();
  }
  sdr_scene_free(&s);
  return 0;
}
