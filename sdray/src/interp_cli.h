/* interp_cli.h: the command-line driver of the sd-tree modes (interp.h), kept out of main.c:
 * trees loaded and saved, a camera path of frames, --compare and --reference errors, the
 * "interp" object of --stats.
 */
#ifndef SDR_INTERP_CLI_H
#define SDR_INTERP_CLI_H

#include <stddef.h>

#include "cli.h"
#include "image.h"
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

#ifdef __cplusplus
}
#endif

#endif
