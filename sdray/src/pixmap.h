/* pixmap.h: the pixel map, which leaf answered each pixel of a render by interpolation.
 *
 * sdray --dump FILE writes the busiest sd-tree to FILE (libsd's dump) and this map beside it as
 * FILE.pixels; sdinspect reads both to draw the view from the camera: per pixel the leaf that
 * answered its centre ray, that leaf's depth and error, and how many of its rays came from a
 * leaf with a hanging vertex (a crack). The format is in docs/dump-format.md ("The pixel map");
 * this file is its only reader and writer (sdinspect compiles it too).
 *
 * Everything here is plain C99 with libc; nothing keeps global state. Recording
 * (sdr_pixmap_note) is thread-safe for distinct pixels, which is how the renderer calls it: one
 * row belongs to one thread.
 */
#ifndef SDR_PIXMAP_H
#define SDR_PIXMAP_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* How one eye ray's smoke was obtained. Stored as a byte; the values are part of the format. */
typedef enum sdr_ray_kind {
  SDR_RAY_NO_MEDIA = 0,     /* the ray misses the media box: no smoke */
  SDR_RAY_INTERPOLATED = 1, /* a final leaf answered */
  SDR_RAY_DEPTH_STOP = 2,   /* the leaf stopped at the depth constraint: marched */
  SDR_RAY_NOT_FINAL = 3,    /* the leaf was not final (a cache prune): marched */
  SDR_RAY_EYE_INSIDE = 4,   /* the eye is inside the media box: marched */
  SDR_RAY_CLIPPED = 5,      /* a surface inside the box cuts the segment: marched */
  SDR_RAY_RES_STOP = 6,     /* the leaf stopped at the resolution limit: marched */
  SDR_RAY_KINDS = 7
} sdr_ray_kind_t;

/* 1 for the kinds whose ray a leaf of a tree answered (it has a key and a level): interpolated,
 * depth stop, not final, resolution limit. */
#define sdr_ray_kind_has_leaf(k)                                                                   \
  (((k) >= SDR_RAY_INTERPOLATED && (k) <= SDR_RAY_NOT_FINAL) || (k) == SDR_RAY_RES_STOP)

/* One pixel. The "centre ray" is ray n / 2 of the pixel's n = k * k stratified rays (row-major
 * on the sub-pixel grid): the centre cell when k is odd. */
typedef struct sdr_pixel_rec {
  uint64_t key;          /* node key of the leaf that answered the centre ray (interpolated,
                         * depth stop or not final), else UINT64_MAX */
  int8_t cls;            /* plane-pair class of the centre ray (raymap.h), -1 if it has none */
  uint8_t kind;          /* sdr_ray_kind_t of the centre ray */
  uint8_t level;         /* level of that leaf (0 when key is UINT64_MAX) */
  uint16_t interpolated; /* the pixel's rays answered by interpolation */
  uint16_t hanging;      /* ... of which by a leaf with a hanging vertex when it answered */
  uint16_t marched;      /* the pixel's rays marched directly (any reason) */
  float err_color;       /* largest per-ray |colour error| of its interpolated rays against the
                          * marched truth (sdray --compare), NaN if not measured */
  float err_opacity;     /* the same for opacity */
} sdr_pixel_rec_t;

/* A pixel map: width x height records, row-major from the top-left pixel. */
typedef struct sdr_pixmap {
  uint32_t width, height;
  uint32_t rays;          /* rays per pixel n */
  int32_t dump_class;     /* class of the tree written to the companion dump, -1 if none */
  uint32_t flags;         /* SDR_PIXMAP_* */
  uint64_t dump_nodes;    /* nodes and vertices of that tree when the map was written: lets a */
  uint64_t dump_vertices; /* reader tell that a dump and a map belong together */
  sdr_pixel_rec_t *px;    /* width * height records, owned */
} sdr_pixmap_t;

/* flags */
#define SDR_PIXMAP_ERRORS 1u /* per-ray errors were measured (--compare) */

/* Bytes of the file header, of a record, and of the trailing checksum. */
#define SDR_PIXMAP_HEADER_BYTES 48
#define SDR_PIXMAP_RECORD_BYTES 28
#define SDR_PIXMAP_LIMIT 16384 /* largest width and height (as sdray's images) */

/* Allocate a map of width x height pixels (1..SDR_PIXMAP_LIMIT each) with every record "no
 * media" (key UINT64_MAX, class -1, errors NaN). Returns 0, or -1 with a message (bad size, out
 * of memory). Free with sdr_pixmap_free. O(pixels). */
int sdr_pixmap_init(sdr_pixmap_t *m, uint32_t width, uint32_t height, uint32_t rays, char *err,
                    size_t errlen);

/* Free the records; the struct may be initialised again. NULL or a zeroed struct is a no-op. */
void sdr_pixmap_free(sdr_pixmap_t *m);

/* Clear every record back to "no media" (for the next frame). O(pixels). */
void sdr_pixmap_clear(sdr_pixmap_t *m);

/* Record one ray of pixel (x, y): ray is its index 0..n-1 within the pixel, kind how it was
 * answered, key/cls/level its leaf (key UINT64_MAX when none), hanging whether that leaf had a
 * hanging vertex, err_* its errors (NaN if not measured). Out-of-range pixels are ignored.
 * Thread-safe for distinct pixels. O(1). */
void sdr_pixmap_note(sdr_pixmap_t *m, int x, int y, int ray, sdr_ray_kind_t kind, uint64_t key,
                     int cls, int level, int hanging, float err_color, float err_opacity);

/* Write the map to path atomically (a temporary file renamed into place; nothing partial on
 * failure). Returns 0 or -1 with a message naming the file. O(pixels). */
int sdr_pixmap_write(const sdr_pixmap_t *m, const char *path, char *err, size_t errlen);

/* The file's bytes in memory (malloc'd, *out freed by the caller); for the writer and tests. */
int sdr_pixmap_encode(const sdr_pixmap_t *m, unsigned char **out, size_t *n, char *err,
                      size_t errlen);

/* Read a map (validated completely: magic, version, size, checksum, every field in range);
 * *m is initialised by the call and freed by the caller with sdr_pixmap_free, also after a
 * failure. Returns 0 or -1 with a message naming the file. Never allocates more than the file's
 * size justifies. O(file size). */
int sdr_pixmap_read(sdr_pixmap_t *m, const char *path, char *err, size_t errlen);

/* The same from bytes in memory (name is used in messages). */
int sdr_pixmap_decode(sdr_pixmap_t *m, const unsigned char *data, size_t n, const char *name,
                      char *err, size_t errlen);

/* A short name of a ray kind: "no media", "interpolated", "depth stop", "not final",
 * "eye inside", "clipped" ("?" out of range). */
const char *sdr_ray_kind_name(int kind);

#ifdef __cplusplus
}
#endif

#endif
