/* parser.h: sdray's scene language (.sds) -> sdr_scene_t (the language: docs/scene-language.md).
 *
 * A POV-Ray-style language read by a recursive-descent parser that keeps all of its state in one
 * parser object per call: no globals, safe to call from several threads on different scenes.
 * On error nothing is left allocated in *out (it is freed and re-initialised), and err holds one
 * line "file:line:col: error: message near 'tok'" (no newline; the "near" part only when there is
 * a token at hand), truncated to errlen. err may be NULL when errlen is 0.
 * Cost: linear in the input, plus the work of #while loops and object copies it asks for.
 */
#ifndef SDR_PARSER_H
#define SDR_PARSER_H

#include <stddef.h>
#include <stdio.h>

#include "scene.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Parse the file at path into *out (initialised by the call). Returns 0, or -1 with
 * "file:line:col: error: message near 'tok'" in err. #include paths are relative to the including
 * file. The caller frees *out with sdr_scene_free (also after a failure: it is then empty). */
int sdr_scene_load(const char *path, sdr_scene_t *out, char *err, size_t errlen);

/* Same from memory (text[0..len), need not be NUL-terminated; not kept after the call); name is
 * used in messages and as the base for relative #include. */
int sdr_scene_parse(const char *name, const char *text, size_t len, sdr_scene_t *out, char *err,
                    size_t errlen);

/* POV-Ray's animation clock, which the scene reads as the read-only floats clock, clock_delta,
 * clock_on, frame_number, initial_clock, final_clock, initial_frame and final_frame. */
typedef struct sdr_anim {
  double clock;       /* the frame's time */
  double clock_delta; /* the time between frames (0 for a still image) */
  double initial_clock, final_clock;
  int frame_number;               /* the frame rendered (0 for a still image) */
  int initial_frame, final_frame; /* the whole sequence (0, 0 for a still image) */
  int clock_on;                   /* 1 while rendering an animation */
} sdr_anim_t;

/* All zero: a still image, as POV-Ray without animation options (--clock sets clock alone). */
void sdr_anim_init(sdr_anim_t *a);

/* sdr_scene_load and sdr_scene_parse with the animation clock anim (NULL = sdr_anim_init's).
 * Declaring, #undef-ing or looping over one of the clock's names is a scene error. */
int sdr_scene_load_anim(const char *path, const sdr_anim_t *anim, sdr_scene_t *out, char *err,
                        size_t errlen);
int sdr_scene_parse_anim(const char *name, const char *text, size_t len, const sdr_anim_t *anim,
                         sdr_scene_t *out, char *err, size_t errlen);

/* Print a canonical, deterministic text dump of the scene (for golden tests and
 * `sdray --dump-scene`): every field the renderer reads, numbers with 10 significant digits,
 * objects as a tree in parse order. Writes to f only; O(size of the scene). */
void sdr_scene_print(const sdr_scene_t *s, FILE *f);

#ifdef __cplusplus
}
#endif

#endif
