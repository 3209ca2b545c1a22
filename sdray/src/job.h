/* job.h: a render beyond one still image, for one machine or a farm: crops (--region), frames
 * of an animation with POV-Ray's clock (--frames, --clock), and the sd-trees kept across the
 * frames and crops a process renders. sdray runs a whole job with sdr_run_job; sdray-mpi uses
 * the pieces (a frame, a crop of it, the image's name and identity) on every rank.
 *
 * Frames: every frame re-reads the scene with its clock (the scene language's clock,
 * frame_number, ...: parser.h), applies the command line and the per-frame camera steps, and
 * renders. The trees of the interpolation modes are kept from one frame to the next while the
 * sampled function stays the same (the media, the lights and the solids print the same:
 * sdr_scene_print); when the clock moves any of them, the trees start again. In compatible mode
 * a kept tree keeps its samples, and each frame's mesh is refined from the roots
 * (sdr_interp_new_frame): a frame's image does not depend on the frames rendered before it, so
 * a range of frames gives the same images as the whole sequence.
 *
 * Messages: the functions that can fail write one complete line (no newline) into msg, with its
 * prefix ("sdray: error: ..." or the scene's "file:line:col: error: ..."), and return an
 * sdr_exit_t; warnings go to stderr when the job's warn flag is set.
 */
#ifndef SDR_JOB_H
#define SDR_JOB_H

#include <stddef.h>
#include <stdio.h>

#include "cli.h"
#include "image.h"
#include "interp.h"
#include "parser.h"
#include "render.h"

#ifdef __cplusplus
extern "C" {
#endif

/* The frames of a run and the sequence they belong to (POV-Ray's animation options). */
typedef struct sdr_sequence {
  int animated;                   /* --frames given: the clock runs, names get frame numbers */
  int first, last;                /* the frames this run renders (first == last: one) */
  int initial_frame, final_frame; /* the whole sequence */
  double initial_clock, final_clock;
  int cyclic;
  int has_clock; /* --clock X: one still image at that clock */
  double clock;
} sdr_sequence_t;

/* The sequence the command line asks for (sdr_cli_check_animation has passed): without --frames
 * one still frame 0. O(1). */
void sdr_sequence_from_cli(const sdr_cli_t *cli, sdr_sequence_t *q);

/* POV-Ray's clock values at frame f of q: clock = initial_clock + (f - initial_frame) *
 * clock_delta, clock_delta = (final_clock - initial_clock) / (final_frame - initial_frame)
 * (+ 1 when cyclic; 0 for a one-frame sequence). A still image has all zero but the --clock.
 * O(1). */
void sdr_sequence_anim(const sdr_sequence_t *q, int f, sdr_anim_t *a);

/* The name of frame f's image as POV-Ray names it: the frame number, zero-padded to the digits
 * of the final frame, before the extension ("out.png", frame 7 of 1-24: "out07.png"); out
 * itself for a still image. Returns 0, or -1 when it does not fit in n. */
int sdr_frame_path(char *buf, size_t n, const char *out, const sdr_sequence_t *q, int f);

/* The crop of --region / --region-frac in a width x height image, as {x0, y0, x1, y1} (x1, y1
 * excluded): the whole image without either. A fraction f of a side s is the pixel floor(f * s)
 * (with 1e-9 of slack, so that 0.29 of 100 is 29), as POV-Ray's +SC, +SR, +EC, +ER. Returns 0,
 * or -1 with a message when the crop is empty or leaves the image. O(1). */
int sdr_region_resolve(const sdr_cli_t *cli, int width, int height, int box[4], char *err,
                       size_t errlen);

/* Whether the command line needs a job (frames, a clock or a crop), not a plain render. */
int sdr_job_wanted(const sdr_cli_t *cli);

typedef struct sdr_job sdr_job_t;

enum {
  SDR_JOB_WARN = 1,    /* print warnings (no media, the eye in the media box, trees started
                        * again) to stderr */
  SDR_JOB_NO_TREES = 2 /* read the frames' scenes only (names, identities, writing): no trees */
};

/* A job for the command line cli (borrowed: it must outlive the job), flags SDR_JOB_*.
 * Returns SDR_EXIT_OK with *out, or an exit code with msg. Loads nothing yet. */
int sdr_job_new(const sdr_cli_t *cli, unsigned flags, sdr_job_t **out, char *msg, size_t n);

/* Free everything. NULL is a no-op. */
void sdr_job_destroy(sdr_job_t *j);

/* The job's sequence. */
const sdr_sequence_t *sdr_job_sequence(const sdr_job_t *j);

/* Make frame f current: read the scene at its clock, apply the command line, prepare the
 * renderer and (interpolation modes) the trees, loading --load-tree the first time. Frames
 * must come in increasing order for the trees to be worth keeping (any order is correct).
 * Returns an exit code (SDR_EXIT_SCENE for a scene error, SDR_EXIT_USAGE for options the
 * scene's mode refuses). Cost: a parse, plus moving the samples in compatible mode. */
int sdr_job_frame(sdr_job_t *j, int f, char *msg, size_t n);

/* The current frame's scene (borrowed; valid until the next sdr_job_frame), its number and
 * whether it kept the trees of the frame before (0 for the first or when they started again). */
const sdr_scene_t *sdr_job_scene(const sdr_job_t *j);
int sdr_job_frame_number(const sdr_job_t *j);
int sdr_job_trees_kept(const sdr_job_t *j);

/* Render crop box (sdr_render_region's form; NULL = the whole image) of the current frame with
 * ro's threads and progress (ro->region is replaced). img is initialised by the call (the caller
 * frees it). Returns an exit code. */
int sdr_job_render(sdr_job_t *j, const int box[4], const sdr_render_opts_t *ro, sdr_image_t *img,
                   sdr_render_stats_t *st, char *msg, size_t n);

/* The identity of the current frame's image but for its crop (version, scene, size, rays,
 * mode and its parameters, frame and clock), as stored in the files for sdray-merge. */
void sdr_job_identity(const sdr_job_t *j, char *buf, size_t n);

/* Write img, crop box of the current frame, to path with the write options wo (the comment, the
 * crop window and the identity are set here). Returns an exit code. */
int sdr_job_write(const sdr_job_t *j, const sdr_image_t *img, const int box[4],
                  const sdr_write_opts_t *wo, const char *path, char *msg, size_t n);

/* Interpolation modes: the current interpolator and its options, or NULL in march mode. */
const sdr_interp_t *sdr_job_interp(const sdr_job_t *j);
const sdr_interp_opts_t *sdr_job_interp_opts(const sdr_job_t *j);

/* --reference FILE for crop box of the current frame's image img: the reference is the whole
 * image (its crop is compared) or the crop itself. Prints the errors line on stderr and gives
 * them in out (as sdr_print_reference). Returns an exit code. */
int sdr_job_reference(const sdr_job_t *j, const char *path, const sdr_image_t *img,
                      const int box[4], double out[4], char *msg, size_t n);

/* After the last frame: --save-tree and --dump of the trees held. Returns an exit code. */
int sdr_job_finish(sdr_job_t *j, char *msg, size_t n);

/* The opening members of a --stats object: "{", the version, program (NULL: none), scene,
 * output, format (and PNG bit depth), mode, width and height of settings s. */
void sdr_job_stats_head(FILE *f, const sdr_cli_t *cli, const char *program,
                        const sdr_write_opts_t *wo, const sdr_settings_t *s);

/* Hand a --stats text to --stats=FILE (atomically) or stderr; a failure is printed with prefix
 * ("sdray", "sdray-mpi"). NULL json is out of memory. Returns an exit code. */
int sdr_job_stats_emit(const sdr_cli_t *cli, const char *json, const char *prefix);

/* The whole run of sdray for a command line that sdr_job_wanted: every frame, its image,
 * --reference (against the first frame; a reference of the whole image is cropped), the trees
 * saved and dumped, --stats, --dump-scene (the first frame's scene). wo is NULL with
 * --dump-scene; ro gives the progress bar (threads come from the scene unless ro sets them).
 * Prints its own messages. Returns an exit code. */
int sdr_run_job(const sdr_cli_t *cli, const sdr_write_opts_t *wo, const sdr_render_opts_t *ro);

#ifdef __cplusplus
}
#endif

#endif
