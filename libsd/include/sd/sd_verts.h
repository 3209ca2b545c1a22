/* sd_verts.h: the vertex table, the sample cache of a hierarchy (docs/algorithms.md §8).
 *
 * EXTENDED API, as sd_nodes.h: the raw table behind a tree, not included by sd.h, and free to
 * change in a minor version.
 *
 * An open-addressing hash table keyed by a vertex's integer lattice coordinates (16 bits per
 * axis packed in 64 bits), each slot holding the key and the vertex's K float channels inline:
 * 8 + 4K bytes a slot (16 bytes for K = 2) and a control byte. Linear probing over the control
 * bytes, backward-shift deletion, growth by half past load 0.8. Same threading rule as the node table: concurrent lookups are safe, any
 * change needs exclusive access. Value pointers stay valid until the next insert or remove.
 */
#ifndef SD_VERTS_H
#define SD_VERTS_H

#include "sd_simplex.h"

#ifdef __cplusplus
extern "C" {
#endif

/** Pack lattice coordinates (each in [0, SD_N]) into a vertex key; never SD_KEY_NONE. O(d). */
SD_API sd_key_t sd_vertex_key(const sd_coord_t x[SD_DIM]);

/** Unpack a vertex key. O(d). */
SD_API void sd_vertex_from_key(sd_key_t key, sd_coord_t x[SD_DIM]);

/** Create an empty table for vertices of `channels` floats (1..SD_MAX_CHANNELS), with room for
 *  about capacity vertices. alloc may be NULL (libc). Free with sd_verts_destroy. */
SD_API sd_status_t sd_verts_new(int channels, size_t capacity, const sd_allocator_t *alloc,
                                sd_verts_t **out);

/** Free the table. NULL is a no-op. */
SD_API void sd_verts_destroy(sd_verts_t *t);

/** Channels per vertex. */
SD_API int sd_verts_channels(const sd_verts_t *t);

/** Number of stored vertices. O(1). */
SD_API size_t sd_verts_count(const sd_verts_t *t);

/** Bytes the table holds (slots and header). O(1). */
SD_API size_t sd_verts_bytes(const sd_verts_t *t);

/** The values of the vertex with this key (channels floats), or NULL. Expected O(1). */
SD_API float *sd_verts_find(const sd_verts_t *t, sd_key_t key);

/** Insert key, or find it: *values points to its channels (zero for a new vertex, which the
 *  caller fills). *created (may be NULL) tells which. SD_ERR_OUT_OF_MEMORY leaves it unchanged. */
SD_API sd_status_t sd_verts_insert(sd_verts_t *t, sd_key_t key, float **values, int *created);

/** Remove key if present; returns 1 if it was. */
SD_API int sd_verts_remove(sd_verts_t *t, sd_key_t key);

/** Make sure count + extra vertices fit without growth. */
SD_API sd_status_t sd_verts_reserve(sd_verts_t *t, size_t extra);

/** Iterate: start with *cursor = 0; returns the next vertex's values and writes its key, or
 *  NULL at the end. The table must not change during the walk. */
SD_API float *sd_verts_next(const sd_verts_t *t, size_t *cursor, sd_key_t *key);

/** Barycentric interpolation over simplex s with weights lambda: out[c] = sum_i lambda_i
 *  f_c(x_i). Returns SD_OK, or SD_ERR_NOT_FOUND if a vertex of s is not stored. O(d^2 + dK). */
SD_API sd_status_t sd_verts_interpolate(const sd_verts_t *t, const sd_simplex_t *s,
                                        const double lambda[SD_CORNERS], double *out);

#ifdef __cplusplus
}
#endif
#endif
