/* interp_cli.h: the command-line driver of the sd-tree modes (interp.h), kept out of main.c:
 * trees loaded and saved, a camera path of frames, --compare and --reference errors, the
 * "interp" object of --stats.
 */
#ifndef SDR_INTERP_CLI_H
#define SDR_INTERP_CLI_H

#include <stddef.h>

#include "cli.h"
#include "image.h"
#include "interp.h"
#include "render.h"
#include "scene.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Render scene s (settings already overridden by the command line; it has media) in its sd-tree
 * mode as the command line asks: load trees, render the frame(s), write the image(s), print
 * --reference errors, save and dump trees. ro holds the threads and the progress bar. *st gets
 * the last frame's render statistics and *json (caller frees) the value of the "interp" member
 * of --stats (an object, or an array of one per frame). Prints its own errors ("sdray: error:
 * ...") and returns an sdr_exit_t. */
int sdr_run_interp(const sdr_cli_t *cli, const sdr_scene_t *s, const sdr_write_opts_t *wo,
                   const sdr_render_opts_t *ro, sdr_render_stats_t *st, char **json);

/* --reference: compare img with the image in cli->reference (same size) per pixel: mean and
 * largest absolute error of the pixel's mean RGB and of its alpha, printed to stderr as one
 * line; *out (may be NULL) receives the four figures (colour avg, max, alpha avg, max).
 * Returns 0, or -1 with a message (unreadable file, other size). O(pixels). */
int sdr_print_reference(const sdr_cli_t *cli, const sdr_image_t *img, double out[4], char *err,
                        size_t errlen);

/* The line --reference prints (to stderr) for the errors e of sdr_image_errors. */
void sdr_print_errors(const char *reference, const double e[4]);

/* The interpolation options the command line and the scene's settings ask for (weights,
 * distance, index, compare, pixel recording over sdr_interp_opts_from_settings). Returns 0, or
 * -1 with a usage message (the kd-tree with an option it cannot honour). O(1). */
int sdr_interp_opts_from_cli(const sdr_cli_t *cli, const sdr_scene_t *s, sdr_interp_opts_t *io,
                             char *err, size_t errlen);

/* Write the "interp" object of --stats for one render (no trailing newline) to f: the options o,
 * the statistics st and rs of the render, its frame number, the process's peak RSS and, when ref
 * is not NULL, the four --reference errors. */
void sdr_interp_json(FILE *f, const sdr_interp_opts_t *o, const sdr_interp_stats_t *st,
                     const sdr_render_stats_t *rs, int frame, long peak_rss_kb, const double *ref);

/* The process's peak resident set in KiB (getrusage), or -1. */
long sdr_peak_rss_kb(void);

#ifdef __cplusplus
}
#endif

#endif
