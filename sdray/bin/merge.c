/* sdray-merge: assemble the crops of one picture (sdray --region, a farm's tiles) into the whole
 * picture, refusing crops that overlap, leave a gap or do not belong together (merge.h).
 *
 *   sdray-merge -o OUT.exr CROP.exr...
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cli.h"
#include "image.h"
#include "merge.h"

#define ERRLEN 1024

static void
usage(FILE *fp)
{
  fputs("usage: sdray-merge [options] -o OUT CROP...\n"
        "\n"
        "Assembles crops rendered with sdray --region (EXR: their data windows inside the\n"
        "display window; PNG: their oFFs position and sdray:display size) into the whole\n"
        "picture. Refused with a message, nothing written: crops of other formats, bit\n"
        "depths, picture sizes or renders (the sdrayJob / sdray:job identity: scene, size,\n"
        "rays, mode, parameters, frame, clock), crops that overlap, pixels no crop covers.\n"
        "\n"
        "options:\n"
        "  -o, --output FILE             the picture (.exr or .png; '-' = stdout, with\n"
        "                                --format); written atomically\n"
        "  -f, --format exr|png          needed for stdout; else from the name\n"
        "      --exr-compression NAME    none, rle, zips, zip (default) or piz\n"
        "      --bit-depth 8|16          PNG output (default: the crops' depth, 8 for EXR)\n"
        "  -q, --quiet                   no summary line on stderr\n"
        "  -h, --help                    this help\n"
        "  -V, --version                 print the version\n"
        "\n"
        "exit codes: 0 success, 1 the crops were refused or an I/O error, 2 usage error\n",
        fp);
}

static int
usage_error(const char *fmt, const char *arg)
{
  fputs("sdray-merge: error: ", stderr);
  fprintf(stderr, fmt, arg);
  fputs(" (see --help)\n", stderr);
  return SDR_EXIT_USAGE;
}

int
main(int argc, char **argv)
{
  const char *out = NULL, *format = NULL, *comp = NULL, *depth = NULL;
  const char **inputs = calloc((size_t)argc + 1, sizeof *inputs);
  int n = 0, i, quiet = 0, rc = SDR_EXIT_OK, only_files = 0;
  char err[ERRLEN], comment[1024];
  sdr_image_t img = {0, 0, NULL};
  sdr_image_info_t info;
  sdr_write_opts_t wo;
  if (!inputs) {
    fputs("sdray-merge: error: out of memory\n", stderr);
    return SDR_EXIT_FAILURE;
  }
  for (i = 1; i < argc; i++) {
    const char *a = argv[i];
    const char **to = NULL;
    if (only_files || a[0] != '-' || a[1] == '\0') {
      inputs[n++] = a;
      continue;
    }
    if (strcmp(a, "--") == 0) {
      only_files = 1;
    } else if (strcmp(a, "-h") == 0 || strcmp(a, "--help") == 0) {
      usage(stdout);
      free(inputs);
      return fflush(stdout) == 0 ? SDR_EXIT_OK : SDR_EXIT_FAILURE;
    } else if (strcmp(a, "-V") == 0 || strcmp(a, "--version") == 0) {
      printf("sdray-merge %s\n", SD_VERSION_STRING);
      free(inputs);
      return fflush(stdout) == 0 ? SDR_EXIT_OK : SDR_EXIT_FAILURE;
    } else if (strcmp(a, "-q") == 0 || strcmp(a, "--quiet") == 0) {
      quiet = 1;
    } else if (strcmp(a, "-o") == 0 || strcmp(a, "--output") == 0) {
      to = &out;
    } else if (strcmp(a, "-f") == 0 || strcmp(a, "--format") == 0) {
      to = &format;
    } else if (strcmp(a, "--exr-compression") == 0) {
      to = &comp;
    } else if (strcmp(a, "--bit-depth") == 0) {
      to = &depth;
    } else {
      free(inputs);
      return usage_error("unknown option '%s'", a);
    }
    if (to) {
      if (i + 1 >= argc) {
        free(inputs);
        return usage_error("%s needs a value", a);
      }
      *to = argv[++i];
    }
  }
  sdr_write_opts_init(&wo);
  if (!out || !*out) {
    rc = usage_error("%s", "no output: give -o FILE");
  } else if (n == 0) {
    rc = usage_error("%s", "no crops to merge");
  } else if (format && strcmp(format, "exr") != 0 && strcmp(format, "png") != 0) {
    rc = usage_error("unknown format '%s' (exr or png)", format);
  } else if (comp && sdr_exr_compression_parse(comp, &wo.exr_compression) != 0) {
    rc = usage_error("unknown EXR compression '%s' (none, rle, zips, zip, piz)", comp);
  } else if (depth && strcmp(depth, "8") != 0 && strcmp(depth, "16") != 0) {
    rc = usage_error("PNG bit depth must be 8 or 16, not '%s'", depth);
  } else if (format) {
    wo.format = format[0] == 'p' ? SDR_FORMAT_PNG : SDR_FORMAT_EXR;
  } else if (strcmp(out, "-") == 0 || sdr_image_format_from_path(out, &wo.format) != 0) {
    rc = usage_error("cannot tell the image format of '%s' (use .exr or .png, or --format)", out);
  }
  if (rc != SDR_EXIT_OK) {
    free(inputs);
    return rc;
  }
  if (sdr_merge_files(inputs, n, &img, &info, err, sizeof err) != 0) {
    fprintf(stderr, "sdray-merge: error: %s\n", err);
    free(inputs);
    return SDR_EXIT_FAILURE;
  }
  if (wo.format == SDR_FORMAT_PNG)
    wo.png_bit_depth = depth ? atoi(depth) : info.format == SDR_FORMAT_PNG ? info.bit_depth : 8;
  snprintf(comment, sizeof comment, "sdray-merge %s of %d crops%s%s", SD_VERSION_STRING, n,
           info.job[0] ? ": " : "", info.job);
  wo.comment = comment;
  wo.job = info.job[0] ? info.job : NULL;
  if ((strcmp(out, "-") == 0 ? sdr_image_write_stream(&img, &wo, stdout, NULL, err, sizeof err)
                             : sdr_image_write(&img, &wo, out, err, sizeof err)) != 0) {
    fprintf(stderr, "sdray-merge: error: %s\n", err);
    rc = SDR_EXIT_FAILURE;
  } else if (!quiet) {
    fprintf(stderr, "sdray-merge: %d crops -> %s (%dx%d)\n", n, out, img.width, img.height);
  }
  sdr_image_free(&img);
  free(inputs);
  return rc;
}
