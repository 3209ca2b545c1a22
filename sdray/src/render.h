/* render.h: sdray's renderer: camera, solid surfaces, the smoke integral along one segment (the
 * "sampled function" the sd-tree caches), and the per-pixel compositing with threads.
 *
 * Two layers, so that the sd-tree renderer can replace the smoke integral and keep the rest:
 *  - sdr_renderer_t: a scene prepared for rendering (camera basis, per-light shadow data,
 *    bounding boxes). Read-only after sdr_renderer_new, so every query below is reentrant and
 *    may be called from any number of threads at once.
 *  - sdr_render(): the whole image. Each eye ray is clipped to the media box and to the first
 *    surface; the smoke over that segment comes from opts.smoke (default: the ray marcher,
 *    sdr_renderer_smoke) and the pixel is smoke colour + (1 - smoke opacity) * surface colour.
 *
 * Conventions: POV-Ray's left-handed world (+x right, +y up, +z into the screen). Pixel
 * coordinates are continuous, (0,0) is the top-left corner of the image, x to the right, y down.
 */
#ifndef SDR_RENDER_H
#define SDR_RENDER_H

#include <stddef.h>

#include "image.h"
#include "scene.h"

#ifdef __cplusplus
extern "C" {
#endif

/* The smoke over one segment: colour (premultiplied, lightscale applied) and opacity, per
 * channel. Grey smoke has equal channels. Opacity is in [0,1]; colour is >= 0. */
typedef struct sdr_smoke {
  sdr_rgb_t color;
  sdr_rgb_t opacity;
} sdr_smoke_t;

/* A scene prepared for rendering (opaque). */
typedef struct sdr_renderer sdr_renderer_t;

/* Prepare scene s for rendering: camera basis, object bounding boxes, per-light shadow data.
 * s must outlive the renderer (it is borrowed, not copied) and must not change meanwhile.
 * Returns 0, or -1 with a message in err (out of memory, degenerate camera, media step <= 0,
 * bad settings). On failure *out is NULL. Cost: O(objects * lights). */
int sdr_renderer_new(const sdr_scene_t *s, sdr_renderer_t **out, char *err, size_t errlen);

/* Free a renderer; NULL is a no-op. */
void sdr_renderer_destroy(sdr_renderer_t *r);

/* The eye ray through continuous pixel position (px, py) of a width x height image (the scene's
 * settings): origin = camera location, dir = unit direction. O(1), allocates nothing. */
void sdr_renderer_eye_ray(const sdr_renderer_t *r, double px, double py, sdr_vec3_t *origin,
                          sdr_vec3_t *dir);

/* The camera: the eye and the vectors of its rays (the unnormalised direction of image point
 * (u, v) in [-1/2, 1/2]^2, u to the right and v up, is dir + u right + v up; pixel (px, py) of a
 * W x H image is u = px / W - 1/2, v = 1/2 - py / H). Any pointer may be NULL. O(1). */
void sdr_renderer_camera(const sdr_renderer_t *r, sdr_vec3_t *eye, sdr_vec3_t *dir,
                         sdr_vec3_t *right, sdr_vec3_t *up);

/* First solid surface along o + t*dir (dir unit), t > 0. Returns 1 and sets *t_hit and *color
 * (diffuse + ambient, shadow tests toward every light, spotlight and fade attenuation; with
 * POV-Ray media the light is also dimmed by the container media on its way, as POV-Ray does), or
 * 0 when nothing is hit (then *color is the scene background and *t_hit is HUGE_VAL). Transparent objects (transmit >= 1, e.g. the
 * media container) are not surfaces. Cost: O(objects * lights). */
int sdr_renderer_surface(const sdr_renderer_t *r, sdr_vec3_t o, sdr_vec3_t dir, double *t_hit,
                         sdr_rgb_t *color);

/* The part of o + t*dir, 0 <= t <= t_max, inside the media box (with POV-Ray media: the bounding
 * box of all the containers). Returns 1 and sets the segment
 * endpoints *a (near) and *b (far), or 0 when there is no media or the ray misses it. O(1). */
int sdr_renderer_media_segment(const sdr_renderer_t *r, sdr_vec3_t o, sdr_vec3_t dir, double t_max,
                               sdr_vec3_t *a, sdr_vec3_t *b);

/* THE SAMPLED FUNCTION: the smoke integral over the segment a -> b (the viewer is at a; light
 * reaching the viewer flows from b to a), with the scene's integrator (AppNote, physical, or
 * POV-Ray's media of every container along the segment, povmedia.h).
 * Deterministic: the same segment gives bit-identical results in any thread; with the media's
 * jitter option the per-ray offset is a hash of the seed and the segment's endpoints.
 * Returns the number of march steps taken (>= 0). Allocates nothing. Cost: O(length / step *
 * lights * shadow cost), more with self-shadowing. A segment of zero length gives zero smoke. */
long sdr_renderer_smoke(const sdr_renderer_t *r, sdr_vec3_t a, sdr_vec3_t b, sdr_smoke_t *out);

/* The scene a renderer was made from (borrowed). */
const sdr_scene_t *sdr_renderer_scene(const sdr_renderer_t *r);

/* The renderer's prepared geometry (borrowed): object bounds, intersections (geometry.h). */
struct sdr_geom;
const struct sdr_geom *sdr_renderer_geom(const sdr_renderer_t *r);

/* A replacement for sdr_renderer_smoke (the sd-tree plugs in here). Must fill *out for the
 * segment a -> b and return the number of march steps it took (0 when it interpolated), or -1
 * on failure (the render then stops with an error; opts.smoke_error tells why). Called from several threads at once when
 * threads > 1: it must be thread-safe; for an image identical for any thread count it must also
 * give results independent of call order. */
typedef long (*sdr_smoke_fn)(void *user, const sdr_renderer_t *r, sdr_vec3_t a, sdr_vec3_t b,
                             sdr_smoke_t *out);

typedef struct sdr_render_opts {
  int threads;                                   /* 0 = the scene's setting (0 there = all cores) */
  void (*progress)(void *user, double fraction); /* optional; see sdr_render */
  void *user;                                    /* passed to progress, not touched */
  sdr_smoke_fn smoke;                            /* NULL = ray-march every segment */
  void *smoke_user;                              /* passed to smoke and ray_begin, not touched */
  /* Optional: called on the worker thread before each eye ray with its pixel (x, y) and its
   * index 0..n-1 among the pixel's n rays (row-major on the sub-pixel grid), so that the smoke
   * function can tell which pixel it serves (sdray's pixel map). */
  void (*ray_begin)(void *user, int x, int y, int ray);
  /* Optional: when opts.smoke failed, called once after the threads stopped to write why into
   * err (the render's message then carries the smoke function's own: a libsd failure with the
   * tree and reason, say), instead of a generic "the smoke function failed". */
  void (*smoke_error)(void *user, char *err, size_t errlen);

  /* Optional crop: render only the pixels x0 <= x < x1, y0 <= y < y1 of the scene's image
   * ({x0, y0, x1, y1}; all four 0 = the whole image). The image then has the crop's size, its
   * pixel (0, 0) being the image's (x0, y0); every pixel is computed exactly as in the whole
   * image (the same eye rays), so a crop of the march is bit-identical to the same pixels of the
   * whole render. ray_begin still gets whole-image coordinates. */
  int region[4];
  /* 1: the image is thrown away (a refine-only pass of rendering by interpolation): each eye
   * ray is intersected with the surfaces for where its media segment ends, but the surfaces are
   * not shaded (no light or shadow rays), and the pixels are the smoke over the background. The
   * smoke function sees exactly the segments of a full render. */
  int no_shading;
} sdr_render_opts_t;

/* Set every option to its default (0 / NULL). Call first, then set fields (forward-compatible). */
void sdr_render_opts_init(sdr_render_opts_t *o);

/* Per-render statistics. Per-ray colour and opacity are the mean of the three channels of the
 * smoke of each eye ray (rays missing the media count as 0), over all eye rays. */
typedef struct sdr_render_stats {
  double seconds;  /* wall-clock time of the render */
  int threads;     /* threads actually used */
  long long rays;  /* eye rays (width * height * rays per pixel) */
  long long steps; /* march steps over all eye rays (what opts.smoke reported) */
  double color_min, color_max, color_mean;
  double opacity_min, opacity_max, opacity_mean;
} sdr_render_stats_t;

/* Render scene s into img (initialised by the call to the scene's width x height, or the size
 * of o->region, whatever it held before, which is not freed; the caller frees it with sdr_image_free, also after a
 * failure, which is safe). Rays per pixel n = k*k are
 * placed on a stratified k x k sub-pixel grid (cell centres) and box-filtered. RGB is linear;
 * alpha is 1 (opaque, as POV-Ray writes by default), or with the scene's output_alpha: 1 where
 * the pixel's rays hit a surface, else the smoke opacity (POV-Ray's +UA). One ray per pixel
 * goes through the pixel's centre, where POV-Ray 3.7 traces without anti-aliasing.
 * Rows are handed to threads one at a time, and each pixel depends only on its own rays, so the
 * image and the statistics are identical for any thread count. progress (if set) is called with
 * the fraction of rows done, non-decreasing, from worker threads but never concurrently.
 * st may be NULL. Returns 0, or -1 with a message in err (bad settings, out of memory, thread
 * creation failure, opts.smoke failure, a smoke value or pixel that is not a finite number:
 * the scene's numbers overflow, and no image with NaN or infinite pixels is returned). Cost: O(pixels * n * cost of the smoke and surface). */
int sdr_render(const sdr_scene_t *s, const sdr_render_opts_t *o, sdr_image_t *img,
               sdr_render_stats_t *st, char *err, size_t errlen);

/* Like sdr_render with an already prepared renderer (e.g. one shared with an sd-tree). */
int sdr_render_with(const sdr_renderer_t *r, const sdr_render_opts_t *o, sdr_image_t *img,
                    sdr_render_stats_t *st, char *err, size_t errlen);

/* The crop o->region means for a width x height image, into box {x0, y0, x1, y1}: the whole
 * image when the region is all zero. Returns 0, or -1 with a message when the region is empty
 * or not inside the image. O(1). */
int sdr_render_region(const sdr_render_opts_t *o, int width, int height, int box[4], char *err,
                      size_t errlen);

#ifdef __cplusplus
}
#endif

#endif
