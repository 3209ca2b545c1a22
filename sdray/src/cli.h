/* cli.h: sdray's command line: option parsing, validation and the help text.
 *
 * Kept apart from main.c so that the parser is a plain function over (argc, argv) with no I/O
 * except the help text: main.c decides what to do with the result. Numbers are parsed with
 * strtol/strtod and checked completely (no trailing junk, no overflow, ranges below).
 */
#ifndef SDR_CLI_H
#define SDR_CLI_H

#include <stdio.h>
#include <stddef.h>

#include "image.h"
#include "interp.h"
#include "scene.h"

#ifdef __cplusplus
extern "C" {
#endif

/* sdray's exit codes (also in --help and sdray(1)). */
typedef enum sdr_exit {
  SDR_EXIT_OK = 0,      /* success */
  SDR_EXIT_FAILURE = 1, /* render or I/O failure (output not written, write error, ...) */
  SDR_EXIT_USAGE = 2,   /* bad command line (unknown option, bad number, bad output name...) */
  SDR_EXIT_SCENE = 3    /* the scene file cannot be read or has an error */
} sdr_exit_t;

/* Ranges the options accept. */
#define SDR_CLI_MAX_SIDE 16384     /* --width, --height (as the scene file) */
#define SDR_CLI_MAX_RAYS 1024      /* --rays: a perfect square k*k <= this */
#define SDR_CLI_MAX_THREADS 1024   /* --threads (0 = all cores) */
#define SDR_CLI_MAX_DEPTH 51       /* --depth (as the scene file) */
#define SDR_CLI_MAX_PASSES 3       /* --passes */
#define SDR_CLI_MAX_FRAMES 10000   /* --frames: frames in one run */
#define SDR_CLI_MAX_FRAME 99999999 /* --frames, --initial-frame, --final-frame: frame numbers */

/* The parsed command line. Strings point into argv (borrowed: argv must outlive it). For every
 * scene setting there is a has_* flag: only given options override the scene. */
typedef struct sdr_cli {
  const char *scene_path; /* the one positional argument; NULL only with help/version */
  const char *output;     /* -o: a file name, "-" for stdout; NULL = not given (stdout) */
  int has_format;         /* --format given */
  sdr_image_format_t format;
  int png_bit_depth; /* --bit-depth / --png16: 8 or 16; 0 = not given */
  int has_exr_compression;
  sdr_exr_compression_t exr_compression;

  int has_width, has_height, has_rays, has_threads, has_mode;
  int has_threshold, has_depth, has_cache_mb, has_passes, has_tolerance, has_min_rays;
  int width, height, rays, threads, depth, passes;
  double threshold, cache_mb, tolerance, min_rays;
  sdr_mode_t mode;

  /* rendering by interpolation (interp.h); strings borrowed from argv, NULL = not given */
  int compare;            /* --compare: march every interpolated ray too (per-ray errors) */
  const char *reference;  /* --reference FILE: pixel errors against a marched EXR/PNG */
  const char *save_tree;  /* --save-tree PREFIX: files PREFIX.<class> */
  const char *load_tree;  /* --load-tree PREFIX */
  const char *dump_tree;  /* --dump FILE: the busiest tree and FILE.pixels, for sdinspect */
  int has_frames, frames; /* --frames N or A-B: how many frames (B - A + 1), see below */
  int has_camera_step;    /* --camera-step DX,DY,DZ: camera (and look_at) move per frame */
  double camera_step[3];
  int has_look_step; /* --look-step DX,DY,DZ: look_at alone moves per frame (a pan) */
  double look_step[3];
  int has_weight_color, has_weight_opacity;
  double weight_color, weight_opacity; /* --weight-color, --weight-opacity: distance weights */
  int has_max_rays, has_budget, has_light_guard, has_spread_factor;
  double max_rays, budget, light_guard; /* --max-rays, --budget, --light-guard (interp.h) */
  double spread_factor;                 /* --spread-factor (interp.h) */
  int paper; /* --paper: the paper's method as published (interp_cli.c) */
  int has_line_space;
  int line_space; /* --line-space eye|box (sdr_line_space_t) */
  int has_error_measure;
  int error_measure; /* --error spread|barycenter|surplus (sd_error_measure_t) */
  int has_distance;
  int distance;      /* --distance max|euclidean|sum (sd_distance_t) */
  sdr_index_t index; /* --index sdtree|kdtree (default the sd-tree) */

  int quiet;              /* --quiet: no progress bar */
  int progress;           /* --progress: a progress bar even when stderr is no terminal */
  int stats;              /* --stats given */
  const char *stats_path; /* --stats=FILE; NULL = stderr */
  int dump_scene;         /* --dump-scene */
  int help, version;      /* --help / --version: print and exit, nothing else checked */

  /* crops, frames and the animation clock (job.h) */
  int has_region; /* --region X0,Y0,X1,Y1: pixels x0 <= x < x1, y0 <= y < y1 */
  int region[4];
  int has_region_frac; /* --region-frac X0,Y0,X1,Y1: the same in fractions of the size */
  double region_frac[4];
  int frame_first, frame_last;          /* --frames A-B (N means 1-N); valid when has_frames */
  int has_initial_frame, initial_frame; /* --initial-frame, --final-frame: the whole sequence */
  int has_final_frame, final_frame;
  int has_initial_clock, has_final_clock;
  double initial_clock, final_clock; /* --initial-clock, --final-clock (default 0 and 1) */
  int cyclic;                        /* --cyclic: the last frame is not the final clock */
  int has_clock;                     /* --clock X: a still image at this clock */
  double clock;
} sdr_cli_t;

/* Parse argv[1..argc-1] into *cli (fully overwritten). Returns SDR_EXIT_OK, or SDR_EXIT_USAGE
 * with a one-line message in err (no "sdray: error:" prefix, no newline). With --help or
 * --version it returns OK at once (later arguments are not examined). Errors: unknown option,
 * missing or extra value, bad or out-of-range number, no or two scene files, unknown mode or
 * format, options that contradict each other (--bit-depth with EXR output, --quiet with
 * --progress). The output name's extension is checked by sdr_cli_write_opts. O(argc). */
int sdr_cli_parse(int argc, char *const argv[], sdr_cli_t *cli, char *err, size_t errlen);

/* The checks of the animation and crop options among themselves (sdr_cli_parse runs them):
 * --clock against the frame options, --frames inside the sequence, --region against
 * --region-frac, --camera-step without --frames. Returns 0, or -1 with a message. O(1). */
int sdr_cli_check_animation(const sdr_cli_t *cli, char *err, size_t errlen);

/* Overwrite the scene settings the command line gave (width, height, rays, threads, mode and
 * the sd-tree parameters). O(1). */
void sdr_cli_apply(const sdr_cli_t *cli, sdr_settings_t *settings);

/* The image write options the command line asks for: the format from --format or else the
 * output name's extension (EXR for stdout), the PNG bit depth, the EXR compression. Returns
 * SDR_EXIT_OK or SDR_EXIT_USAGE with a message (unknown extension, --format contradicting the
 * extension, PNG-only or EXR-only options for the other format). o->comment is left NULL. */
int sdr_cli_write_opts(const sdr_cli_t *cli, sdr_write_opts_t *o, char *err, size_t errlen);

/* Print the usage text (options, examples, exit codes) to fp. */
void sdr_cli_usage(FILE *fp);

/* Names of the render modes, as --mode and the scene file spell them: "march", "compatible",
 * "on_demand", "none". sdr_mode_name returns "?" for an unknown value; sdr_mode_parse returns
 * 0, or -1 for an unknown name ("on-demand" is accepted too). */
const char *sdr_mode_name(sdr_mode_t mode);
int sdr_mode_parse(const char *name, sdr_mode_t *out);

/* Names of the indexes (interp.h), as --index spells them: "sdtree", "kdtree". sdr_index_name
 * returns "?" for an unknown value; sdr_index_parse returns 0, or -1 for an unknown name. */
const char *sdr_index_name(sdr_index_t index);
int sdr_index_parse(const char *name, sdr_index_t *out);

/* The name --error gives an error measure: "spread", "barycenter", "surplus" ("?" for an
 * unknown value). */
const char *sdr_error_name(sd_error_measure_t e);

#ifdef __cplusplus
}
#endif

#endif
