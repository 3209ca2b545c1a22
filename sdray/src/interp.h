/* interp.h: rendering by interpolation (the paper's §3): the smoke of each eye ray answered by
 * barycentric interpolation in an sd-tree over the space of lines through the media box, or
 * (opts.index, the baseline of the paper's Figure 2) by multilinear interpolation in an adaptive
 * kd-tree over the same space (sd_kdtree.h).
 *
 * One index per plane-pair class (raymap.h), created when a ray of that class first comes,
 * all shared by the render threads. POV-Ray media in containers whose bounding boxes do not
 * meet get one such set per group of containers, over the group's own box (sdr_interp_new):
 * a ray is answered piece by piece, and the pieces composited front to back. Both indexes get the same sampled function, domains and
 * termination parameters; only the cells differ (simplices that form a conforming mesh in
 * compatible mode; boxes whose faces may meet finer boxes: cracks). The tree's function at a 4D
 * point is the smoke integral (sdr_renderer_smoke) over the whole segment of that line inside
 * the media box, as 2 channels (colour, opacity) for grey smoke or 6 (r, g, b colour; r, g, b
 * opacity) otherwise. That equals
 * the eye ray's smoke only when the ray's segment is the whole line segment in the box, so each
 * ray is classified: interpolated; marched because its leaf stopped at the depth constraint (or
 * was not final: a cache prune); marched because the eye is inside the media box; marched
 * because a surface inside the box cuts the segment. Surfaces are shaded per ray and composited
 * by the renderer (render.h) as in march mode.
 *
 * Modes: compatible (refine-only passes until one makes no bisection, then an interpolate-only
 * pass: the image does not depend on thread count or order), on-demand with 1..3 passes (passes
 * 1..n-1 refine only, the last refines and interpolates: the paper's Table 2), none (one pass,
 * plain bisection: shows the cracks). The kd-tree has no refinement mode (a kd-tree cannot be
 * made conforming): on-demand and none both mean refine-and-interpolate in one pass, with
 * passes - 1 refine-only passes first; compatible and a cache budget are refused.
 *
 * Threads: sdr_interp_render runs the renderer's threads; every other call must not overlap it.
 */
#ifndef SDR_INTERP_H
#define SDR_INTERP_H

#include <stddef.h>
#include <stdint.h>

#include <sd/sd_kdtree.h>
#include <sd/sd_tree.h>

#include "raymap.h"
#include "render.h"

#ifdef __cplusplus
extern "C" {
#endif

/* The spatial index over line space. */
typedef enum sdr_index {
  SDR_INDEX_SDTREE = 0, /* the sd-tree (sd_tree.h): the paper's method, the default */
  SDR_INDEX_KDTREE = 1  /* the adaptive kd-tree (sd_kdtree.h): Figure 2's baseline */
} sdr_index_t;

/* Its names are in cli.h (sdr_index_name, sdr_index_parse), with the modes'. */

/* How a line is named in the trees (see set_boxes in interp.c). */
typedef enum sdr_line_space {
  SDR_LINES_EYE = 0, /* front planes through the eye, a thin slab around it: the default */
  SDR_LINES_BOX = 1  /* the paper's: the box faces; one set of trees for every eye outside */
} sdr_line_space_t;

/* The half-side of the eye slab, as a fraction of the sum of the box's three extents. */
#define SDR_EYE_SLAB 0.01

/* The regions of the sample budget hold about this many eye rays. */
#define SDR_REGION_RAYS 4096.0
#define SDR_DEFAULT_BUDGET_GAIN 0.25
#define SDR_DEFAULT_BUDGET_MAX 0.25

/* Two levels must agree before a leaf is final (sd_tree_params_t.parent_factor). */
#define SDR_DEFAULT_PARENT_FACTOR 3.0

/* On demand a leaf's error is its surplus (the distance between its newest vertex's sample and
 * its parent's interpolant there), compared with this share of the display tolerance, and at
 * least its vertex spread divided by SDR_DEFAULT_SPREAD_FACTOR (libsd's spread_factor): with the
 * tolerance of 2 steps, the surplus within 1 step and the spread within 3. */
#define SDR_SURPLUS_SHARE 0.5
#define SDR_DEFAULT_SPREAD_FACTOR 3.0

/* A leaf whose lines pass through a light inside the media, or nearer to it than this many
 * times the leaf's own width there, is split down to the resolution limit (see near_lamp). */
#define SDR_DEFAULT_LIGHT_GUARD 1.0

typedef struct sdr_interp_opts {
  sdr_index_t index;           /* SDR_INDEX_SDTREE (default) or SDR_INDEX_KDTREE */
  sdr_mode_t mode;             /* SDR_MODE_COMPATIBLE, SDR_MODE_ON_DEMAND or SDR_MODE_NONE */
  sdr_line_space_t line_space; /* SDR_LINES_EYE (default) or SDR_LINES_BOX */
  int passes;                  /* on-demand passes 1..3 (the sd-tree's other modes ignore it; the
                             * kd-tree uses it in both of its modes) */
  double tolerance;            /* > 0: e(S) in what a viewer sees, 8-bit sRGB steps of the pixel
                             * the lines would show (the default, SDR_DEFAULT_TOLERANCE); 0: the
                             * absolute threshold below with the weighted distance */
  double threshold;            /* absolute distance threshold of e(S) (> 0), when tolerance is 0 */
  double min_rays;             /* the resolution limit: a leaf holding fewer of the camera's eye
                             * rays is not bisected and its rays are marched (footprint.h;
                             * default SDR_DEFAULT_MIN_RAYS; 0 = off; the sd-tree only) */
  double max_rays;             /* no leaf holding more eye rays is final (default
                             * SDR_DEFAULT_MAX_RAYS; 0 = off) */
  double parent_factor;        /* a leaf is final only if its parent's error was within this many
                             * tolerances (libsd's parent_factor; default
                             * SDR_DEFAULT_PARENT_FACTOR; 0 = off; not used in compatible
                             * mode, where it would make the mesh depend on query order) */
  double budget;               /* samples per eye ray a region of line space may spend before it
                             * stops refining (default SDR_DEFAULT_BUDGET; 0 = off) ... */
  double budget_gain;          /* ... plus this many per eye ray of its leaves that became final
                             * (default SDR_DEFAULT_BUDGET_GAIN) ... */
  double budget_max;           /* ... up to this many per eye ray (SDR_DEFAULT_BUDGET_MAX) */
  double light_guard;          /* lights inside the media: the margin of near_lamp in leaf
                             * widths (default SDR_DEFAULT_LIGHT_GUARD; 0 = off) */
  int depth;                   /* depth constraint (tree levels, 1..SD_MAX_LEVEL) */
  sd_error_measure_t error_measure; /* e(S): SD_ERROR_SURPLUS (default), the paper's
                             * SD_ERROR_VERTEX_SPREAD, or SD_ERROR_BARYCENTER (a sample more).
                             * Unless error_explicit, compatible mode and the kd-tree use the
                             * spread instead of the surplus (a compatible mesh must not depend
                             * on the order of the samples; the kd-tree knows no other) */
  int error_explicit;               /* error_measure was asked for: keep it in every mode */
  double spread_factor;             /* SD_ERROR_SURPLUS: e(S) is at least the vertex spread / this
                             * (default SDR_DEFAULT_SPREAD_FACTOR; 0 = the surplus alone) */
  size_t cache_bytes;     /* LRU budget of EACH tree; 0 = unbounded (the kd-tree: must be 0) */
  sd_distance_t distance; /* the weighted distance over colour and opacity */
  double weight_color;    /* channel weights of the distance (default 1, 1) */
  double weight_opacity;
  int compare;           /* also march every interpolated ray: per-ray errors (slow) */
  int max_refine_passes; /* compatible: stop refining after this many passes (default 16) */
  double min_extent;     /* no leaf is final while wider than this fraction of the domain in
                             * a line coordinate (default 1/16; 0 = off; only with the max
                             * distance): a minimum depth, so that a coarse leaf whose corner
                             * lines all miss the box cannot answer zero for lines that meet it */
  int record_pixels;     /* keep a pixel map of each render (pixmap.h): which leaf answered
                             * each pixel; sdr_interp_dump then writes it beside the dump */
} sdr_interp_opts_t;

/* Defaults: the sd-tree, on-demand, 1 pass, tolerance SDR_DEFAULT_TOLERANCE (absolute threshold
 * 0.015 when the tolerance is 0), min_rays SDR_DEFAULT_MIN_RAYS, depth SDR_DEFAULT_DEPTH,
 * unbounded, SD_DISTANCE_MAX, weights 1 and 1, no compare, 16 refine passes at most, min_extent
 * 1/16. */
void sdr_interp_opts_init(sdr_interp_opts_t *o);

/* The cache budget of each tree in mode compatible when none is given: BYTES_PER_RAY for each
 * eye ray of the image (the converged conforming trees of the bench scenes hold 0.1-0.6 samples
 * and under 1 KiB a ray), at least MIN_MB, at most MAX_MB and 1 / MEMORY_SHARE of the machine's
 * memory. A conforming tree can need gigabytes where the smoke has sharp edges, which the bound
 * prevents (a 96x72 render at 9 rays a pixel: 91 MiB a tree); a budget far below what the image
 * needs makes compatible mode march most of its rays (16 MiB: 95% of a 400x300 barn's). */
#define SDR_COMPATIBLE_BYTES_PER_RAY 1536.0
#define SDR_COMPATIBLE_MEMORY_SHARE 8
#define SDR_COMPATIBLE_MIN_MB 16.0
#define SDR_COMPATIBLE_MAX_MB 4096.0

/* The default compatible budget of one tree in bytes, for an image of `rays` eye rays. */
size_t sdr_compatible_default_bytes(double rays);

/* The options of a scene's render settings (mode, passes, tolerance, threshold, min_rays,
 * depth, weights, cache_mb) over the defaults; mode compatible without a cache_mb (scene or
 * command line) gets sdr_compatible_default_bytes(). */
void sdr_interp_opts_from_settings(sdr_interp_opts_t *o, const sdr_settings_t *s);

typedef struct sdr_interp sdr_interp_t;

/* Prepare rendering by interpolation of the scene of r (borrowed: it must outlive the result).
 * No tree is made yet. POV-Ray media containers whose world bounding boxes meet, transitively,
 * form a group; with more than one group each gets its own line space over its own box (the
 * calls below act on all of them; counts add up). O(containers^2). Returns 0, or -1 with a
 * message (no media, bad options - the kd-tree with mode compatible or a cache budget among
 * them -, out of memory). */
int sdr_interp_new(const sdr_renderer_t *r, const sdr_interp_opts_t *o, sdr_interp_t **out,
                   char *err, size_t errlen);

/* Free everything (trees included). NULL is a no-op. */
void sdr_interp_destroy(sdr_interp_t *ip);

/* The options in force: those given to sdr_interp_new, with the parameters of loaded trees
 * (sdr_interp_load) and the default cache budget of compatible mode filled in. Borrowed. */
const sdr_interp_opts_t *sdr_interp_opts(const sdr_interp_t *ip);

/* 1 if the camera location of renderer r is inside (or on) the media box of ip: each class's
 * trees then cover only the part of the box ahead of the eye (interp.c, set_boxes). */
int sdr_interp_eye_inside(const sdr_interp_t *ip, const sdr_renderer_t *r);

/* Set up the trees' line space for the camera of renderer r (what sdr_interp_render does first):
 * call it before sdr_interp_load, so that trees saved for this view are recognised as such.
 * Drops held trees made for another part of line space (with opts.line_space SDR_LINES_EYE, or
 * the eye inside the box: another eye position). O(trees). */
void sdr_interp_set_view(sdr_interp_t *ip, const sdr_renderer_t *r);

/* Render the image of renderer r (its camera; its scene must have the same media and lights as
 * the one ip was made for, e.g. a shallow copy with another camera) as sdr_render_with does
 * (img initialised by the call; the caller frees it), with the mode's passes; o->smoke is
 * ignored (replaced). The trees persist across calls (a camera path reuses them); the
 * per-render counters restart. st->seconds covers all passes. Returns 0 or -1 with a message.
 * With o->region (a crop, render.h) the on-demand passes cover the crop alone; the compatible
 * refine passes cover the whole image of r, and only the first time r is rendered (until
 * sdr_interp_new_frame), so the crops of one frame refine once and each crop's pixels are those
 * of the whole render.
 * Cost: the samples of new vertices plus per pass one tree descent per ray. */
int sdr_interp_render(sdr_interp_t *ip, const sdr_renderer_t *r, const sdr_render_opts_t *o,
                      sdr_image_t *img, sdr_render_stats_t *st, char *err, size_t errlen);

/* What the last sdr_interp_render did, and the trees as they are. */
typedef struct sdr_interp_stats {
  sdr_index_t index;
  int channels, trees, passes;   /* passes run in the last render (refine + final) */
  int unfinished;                /* compatible: the refinement did not reach the conforming
                                        * mesh (cache budget, or the passes ran out), so the
                                        * final pass marched every ray (marched_not_final) */
  int groups;                    /* line spaces: 1, or the container groups (see
                                        * sdr_interp_new); with several, the ray counts below
                                        * count pieces of rays, one per group's box a ray meets */
  long long rays;                /* smoke queries of the final pass (rays meeting the box) */
  long long interpolated;        /* answered by a final leaf */
  long long marched_depth;       /* leaf at the depth constraint: marched directly */
  long long marched_not_final;   /* leaf not final (pruned by the cache): marched */
  long long marched_eye_inside;  /* the ray starts inside the box: marched */
  long long marched_clipped;     /* a surface inside the box cuts the segment: marched */
  long long marched_resolution;  /* the leaf reached the resolution limit (min_rays)
                                        * with its error above the tolerance: marched */
  long long hanging_answers;     /* interpolated by a leaf with a hanging vertex (the
                                        * kd-tree: by a cell with a finer face neighbour) */
  uint64_t samples, new_samples; /* vertex samples: held by the trees, taken this render
                                        * (the kd-tree: callback calls, discarded included) */
  uint64_t discarded_samples;    /* kd-tree: samples of a point another thread stored
                                        * first (sd_kdtree_stats; 0 on one thread) */
  uint64_t resamples, nodes, leaves, final_leaves, vertices, bisections, prunes;
  /* bisections: the kd-tree's splits */
  size_t bytes, peak_bytes; /* tree memory now and at its peak (sum over trees) */
  int max_level;            /* the deepest leaf (kd-tree: depth, the same scale) */
  sd_crack_stats_t cracks;  /* summed over the trees (sd_tree_cracks or
                                        * sd_kdtree_cracks: the same meaning) */
  double seconds;           /* all passes, wall clock */
  double refine_seconds;    /* wall clock of the refine-only passes */
  double sample_seconds;    /* time in the sampling callback (summed over threads) */
  double query_seconds;     /* time in tree queries minus sampling: locate+interpolate
                                        * (estimated: every 8th query is timed, x 8) */
  double march_seconds;     /* time marching rays directly (not the compare) */
  /* with opts.compare: per-ray absolute errors of the mean colour and opacity, over the rays
   * meeting the box (rays marched directly count as exact) */
  long long compared;
  double err_color_sum, err_color_max, err_opacity_sum, err_opacity_max;
  double compare_seconds; /* time of the compare marches (summed over threads) */
  /* compatible mode: samples answered from the memo (earlier frames' and loaded trees' samples;
   * not counted in new_samples), and the memo's size */
  uint64_t reused_samples, memo_vertices;
  size_t memo_bytes;
} sdr_interp_stats_t;

/* Fill *st. O(nodes) (crack statistics). */
void sdr_interp_stats(const sdr_interp_t *ip, sdr_interp_stats_t *st);

/* Only the last render's counters of *st (index, channels, passes, seconds, rays and their
 * accounting, new and reused samples; the rest zero), in O(threads): for a caller that renders
 * many crops with one interpolator and reports each. */
void sdr_interp_counters(const sdr_interp_t *ip, sdr_interp_stats_t *st);

/* Say that the next render is another frame (another renderer, perhaps at the same address).
 * On-demand and none keep the trees as they are (a frame then depends on the frames before it,
 * by design). Compatible mode moves the trees' samples into a memo kept by ip and drops the
 * trees: every frame's conforming mesh is refined from the roots for that frame's rays, with
 * samples answered from the memo where they exist, so a frame's image is the same whatever
 * frames were rendered before it (or whatever trees were loaded), and only samples of new lines
 * are taken. Returns 0, or -1 with a message (out of memory). O(vertices). */
int sdr_interp_new_frame(sdr_interp_t *ip, char *err, size_t errlen);

/* Write the trees to files "<prefix>.<class>" (class px nx py ny pz nz, only trees that exist)
 * with sd_tree_dump (the sd-tree only: with the kd-tree, -1 and a message: it has no file
 * format); the per-node aux float is the largest per-ray error of colour measured at
 * that leaf by --compare (NaN where unknown). Returns the number of files written, or -1 with a
 * message (nothing half-written: each file is written atomically). */
int sdr_interp_save(const sdr_interp_t *ip, const char *prefix, char *err, size_t errlen);

/* Load the trees "<prefix>.<class>" that exist (made by sdr_interp_save for the same smoke:
 * this is not checkable and is the caller's promise), replacing trees held. Each must cover the
 * domain its class has for this media box (another box's tree is refused), and all must have the
 * same parameters; those (threshold, depth, distance, weights, refinement mode) become the
 * options, since libsd keeps a dump's own (sdr_interp_opts tells what is used). In compatible
 * mode their samples go to the memo (see sdr_interp_new_frame): the next render takes no sample
 * the files hold and refines its mesh for its own rays. Returns the number of trees loaded (0 if
 * no file exists), or -1 with a message naming the file (also for the kd-tree). A FIFO or device
 * is refused without blocking. */
int sdr_interp_load(sdr_interp_t *ip, const char *prefix, char *err, size_t errlen);

/* Write the tree that answered the most rays to path (for sdinspect), aux as in sdr_interp_save,
 * and with opts.record_pixels the last render's pixel map to "<path>.pixels" (pixmap.h; its
 * header names the dumped class and the tree's node and vertex counts). *cls (may be NULL)
 * receives the class. Returns 0, or -1 with a message (also when no tree exists, and for the
 * kd-tree). */
int sdr_interp_dump(const sdr_interp_t *ip, const char *path, int *cls, char *err, size_t errlen);

/* The last render's pixel map (opts.record_pixels), or NULL when none is kept. Borrowed: valid
 * until the next render or sdr_interp_destroy. */
struct sdr_pixmap;
const struct sdr_pixmap *sdr_interp_pixmap(const sdr_interp_t *ip);

/* The sd-tree of class cls, or NULL if none was made (or the index is the kd-tree). Borrowed. */
const sd_tree_t *sdr_interp_tree(const sdr_interp_t *ip, int cls);

/* The kd-tree of class cls, or NULL if none was made (or the index is the sd-tree). Borrowed. */
const sd_kdtree_t *sdr_interp_kdtree(const sdr_interp_t *ip, int cls);

#ifdef __cplusplus
}
#endif

#endif
