/* fuzz_cli.c: libFuzzer target for sdray's command-line parser (sdray/src/cli.c).
 *
 * The input is split at NUL bytes into argv[1..] (at most 64 arguments; argv[0] is "sdray"), then
 * given to sdr_cli_parse and, when that accepts it, to sdr_cli_write_opts and sdr_cli_apply, as
 * main.c does. A rejection must come with a message; an accepted command line must name a scene
 * (unless --help/--version) and hold values inside the documented ranges. Built and run by
 * tests/fuzz/fuzz.mk; by hand:
 *   make build/fuzz/fuzz_cli && nice -n 19 build/fuzz/fuzz_cli -max_len=512 \
 *     -max_total_time=300 build/fuzz/work/cli tests/fuzz/corpus/cli
 */
#include "cli.h"

#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define MAX_ARGS 64

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

static void fail(const char *what, const char *err)
{
  fprintf(stderr, "fuzz_cli: %s (\"%s\")\n", what, err);
  abort();
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
  /* a private NUL-terminated copy, so every piece is a C string and argv may not be kept */
  char *buf = malloc(size + 1);
  char *argv[MAX_ARGS + 2];
  char err[512];
  int argc = 1;
  size_t i, start = 0;
  sdr_cli_t cli;
  if (buf == NULL) return 0;
  memcpy(buf, data, size);
  buf[size] = '\0';
  argv[0] = "sdray";
  for (i = 0; i <= size && argc <= MAX_ARGS; i++) {
    if (buf[i] == '\0') {
      if (i < size || i > start) argv[argc++] = buf + start;
      start = i + 1;
    }
  }
  argv[argc] = NULL;
  err[0] = '\0';
  if (sdr_cli_parse(argc, argv, &cli, err, sizeof err) != SDR_EXIT_OK) {
    if (err[0] == '\0') fail("rejected without a message", err);
  } else if (!cli.help && !cli.version) {
    sdr_write_opts_t o;
    sdr_scene_t s;
    if (cli.scene_path == NULL) fail("accepted without a scene", "");
    if ((cli.has_width && (cli.width < 1 || cli.width > SDR_CLI_MAX_SIDE)) ||
        (cli.has_height && (cli.height < 1 || cli.height > SDR_CLI_MAX_SIDE)) ||
        (cli.has_rays && (cli.rays < 1 || cli.rays > SDR_CLI_MAX_RAYS)) ||
        (cli.has_threads && (cli.threads < 0 || cli.threads > SDR_CLI_MAX_THREADS)) ||
        (cli.has_frames && (cli.frames < 1 || cli.frames > SDR_CLI_MAX_FRAMES)) ||
        (cli.has_passes && (cli.passes < 0 || cli.passes > SDR_CLI_MAX_PASSES)))
      fail("accepted a value out of range", "");
    if ((cli.has_threshold && !(cli.threshold >= 0.0)) || (cli.has_cache_mb && !(cli.cache_mb >= 0.0)))
      fail("accepted a negative or NaN number", "");
    err[0] = '\0';
    if (sdr_cli_write_opts(&cli, &o, err, sizeof err) != SDR_EXIT_OK && err[0] == '\0')
      fail("write options rejected without a message", err);
    sdr_scene_init(&s);
    sdr_cli_apply(&cli, &s.settings);
    sdr_scene_free(&s);
  }
  free(buf);
  return 0;
}
