/* fuzz_parser.c: libFuzzer target for the scene parser (lexer, parser, #include, expressions).
 *
 * Built and run by tests/fuzz/fuzz.mk (`make fuzz`, and a short replay in `make check`). By hand:
 *   make build/fuzz/fuzz_parser && nice -n 19 build/fuzz/fuzz_parser -max_len=4096 \
 *     -max_total_time=300 build/fuzz/work/parser tests/fuzz/corpus/parser
 * The input is named fuzz.sds in tests/sdray/parser/ so that #include "inc/..." finds real files and
 * includes are fuzzed too. Every input must either parse (and then print) or fail with a
 * "file:line:col: error:" message; anything else (a crash, a sanitizer report, a leak, a
 * missing message) is a bug.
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
  err[0] = '\0';
  if (sdr_scene_parse("tests/sdray/parser/fuzz.sds", (const char *)data, size, &s, err,
                      sizeof err) == 0) {
    FILE *f = fopen("/dev/null", "w");
    if (f) {
      sdr_scene_print(&s, f);
      fclose(f);
    }
  } else if (strstr(err, ": error: ") == NULL) {
    fprintf(stderr, "parse failed without a located message: \"%s\"\n", err);
    abort();
  }
  sdr_scene_free(&s);
  return 0;
}
