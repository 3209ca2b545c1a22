/* sd_simplex.h: the code of a simplex and its algebra (docs/algorithms.md §2-§6).
 *
 * A simplex of the hierarchy is named by its code (level l, signed permutation a, translation
 * t): no pointers, no tree needed. From the code alone we get its vertices, its children, its
 * parent and its same-level neighbour across each facet. Every function here is pure:
 * it allocates nothing, keeps no state and is safe to call from any thread. Unless stated,
 * outputs may alias inputs (each function reads everything before writing).
 *
 * Frame: the root hypercube is [0, SD_N]^SD_DIM. Vertex order matters: a simplex is the
 * ordered list x_0..x_d, its refinement edge is (x_0, x_k) with k its tag, and facet i is the
 * facet opposite x_i.
 */
#ifndef SD_SIMPLEX_H
#define SD_SIMPLEX_H

#include "sd_base.h"

#ifdef __cplusplus
extern "C" {
#endif

/** The code of one simplex. a[j] in {±1..±SD_DIM} (a signed axis; |a| is a permutation);
 *  t is the integer position of its vertex x_0. A small value: copy it freely. */
typedef struct sd_simplex {
  int8_t level;
  int8_t a[SD_DIM];
  sd_coord_t t[SD_DIM];
} sd_simplex_t;

/** The tag k = SD_DIM - (level mod SD_DIM), 1..SD_DIM: the refinement edge is (x_0, x_k). O(1). */
SD_API int sd_simplex_tag(const sd_simplex_t *s);

/** Edge length h = SD_N >> (level / SD_DIM) of the cube that contains the simplex. O(1). */
SD_API sd_coord_t sd_simplex_cube_size(const sd_simplex_t *s);

/** Root number id (0..SD_ROOTS-1, the lexicographic rank of the axis permutation) of the
 *  hypercube's Kuhn triangulation: x_0 = 0, x_i = x_{i-1} + SD_N e_{pi(i)}. Returns SD_OK, or
 *  SD_ERR_INVALID_ARGUMENT (nothing written) for an id out of range or a NULL out. O(d^2). */
SD_API sd_status_t sd_simplex_root(int id, sd_simplex_t *out);

/** The root containing point p (lattice coordinates, within [0, SD_N]): the permutation that
 *  sorts p's coordinates in decreasing order (ties: the lower axis first). Returns the root id. */
SD_API int sd_simplex_root_of_point(const double p[SD_DIM], sd_simplex_t *out);

/** 1 if s is a well-formed code of the hierarchy inside the root cube (level in range, a a
 *  signed permutation, t on the lattice of its level and all vertices inside the cube, and the
 *  code reachable by bisection from a root), else 0. O(d^2). */
SD_API int sd_simplex_is_valid(const sd_simplex_t *s);

/** 1 if the two codes are equal. O(d). */
SD_API int sd_simplex_equal(const sd_simplex_t *s, const sd_simplex_t *u);

/** Vertices x_0..x_d from the code (§4.2), in lattice coordinates. O(d^2). */
SD_API void sd_simplex_vertices(const sd_simplex_t *s, sd_coord_t v[SD_CORNERS][SD_DIM]);

/** The new vertex made by bisecting s: the midpoint of its refinement edge (x_0 + x_k)/2. O(d). */
SD_API void sd_simplex_split_vertex(const sd_simplex_t *s, sd_coord_t z[SD_DIM]);

/** Child c (0 or 1) of s (§4.3). Returns SD_OK; SD_ERR_LIMIT when s is at SD_MAX_LEVEL (its
 *  children would not fit the key); SD_ERR_INVALID_ARGUMENT for c not 0 or 1, a negative level or
 *  a NULL pointer. *out is written only on SD_OK. O(d). */
SD_API sd_status_t sd_simplex_child(const sd_simplex_t *s, int c, sd_simplex_t *out);

/** Which child of its parent s is (0 or 1); -1 for a root (level < 1), a level above
 *  SD_MAX_LEVEL or NULL. O(d). */
SD_API int sd_simplex_child_index(const sd_simplex_t *s);

/** The parent of s (§4.4). Returns SD_OK, or SD_ERR_INVALID_ARGUMENT (nothing written) for a
 *  root (level < 1), a level above SD_MAX_LEVEL or a NULL pointer. O(d). */
SD_API sd_status_t sd_simplex_parent(const sd_simplex_t *s, sd_simplex_t *out);

/** The same-level neighbour of s across facet i (0..SD_DIM) (§6.1). Returns 1 and writes *out
 *  (and, if nonshared is not NULL, the position in *out of its vertex not shared with s), or
 *  returns 0 when the facet lies on the cube boundary (then *out is unspecified), or -1 for i
 *  outside 0..SD_DIM, a level outside 0..SD_MAX_LEVEL or a NULL pointer (nothing written). A
 *  caller that tests the result as a truth value must pass a valid i. O(d^2). */
SD_API int sd_simplex_neighbor(const sd_simplex_t *s, int i, sd_simplex_t *out, int *nonshared);

/** The packed node key (level, signed permutation rank, cube index) of §8: unique per code,
 *  never SD_KEY_NONE for a level in 0..SD_MAX_LEVEL; SD_KEY_NONE for a level outside it (a key
 *  no table holds). Keys of codes that are not valid (sd_simplex_is_valid) may equal a valid
 *  code's: check codes that do not come from this library before using their keys. O(d^2). */
SD_API sd_key_t sd_simplex_key(const sd_simplex_t *s);

/** The code with this key. Returns 1, or 0 if the key is not a valid code's key. O(d^2). */
SD_API int sd_simplex_from_key(sd_key_t key, sd_simplex_t *out);

/** Barycentric coordinates of point p (lattice coordinates) in s, directly from the code in
 *  O(d) (§5). lambda[i] belongs to x_i; they sum to 1 and are all >= 0 iff p lies in s. */
SD_API void sd_simplex_barycentric(const sd_simplex_t *s, const double p[SD_DIM],
                                   double lambda[SD_CORNERS]);

/** One step of point location (§5): replaces *s by the child containing the point whose
 *  barycentric coordinates in s are lambda, and updates lambda in place to the child's.
 *  Returns the child index taken (ties go to child 0), or -1 (s and lambda unchanged) when s is
 *  at SD_MAX_LEVEL or has a negative level. O(d). */
SD_API int sd_simplex_descend(sd_simplex_t *s, double lambda[SD_CORNERS]);

/** Start of point location: the root containing p, and p's barycentrics in it. O(d log d). */
SD_API void sd_simplex_locate_root(const double p[SD_DIM], sd_simplex_t *root,
                                   double lambda[SD_CORNERS]);

/** Signed-permutation rank of a (§4.5), 0..SD_SIGNED_PERMS-1, and its inverse. O(d^2). */
SD_API int sd_sigperm_rank(const int8_t a[SD_DIM]);
SD_API void sd_sigperm_unrank(int rank, int8_t a[SD_DIM]);

/** Map a point of [-1,1]^SD_DIM (the renderer's hypercube) to lattice coordinates and back.
 *  The one place where floating point meets the lattice. */
SD_API void sd_point_from_unit(const double x[SD_DIM], double p[SD_DIM]);
SD_API void sd_point_to_unit(const double p[SD_DIM], double x[SD_DIM]);

#ifdef __cplusplus
}
#endif
#endif
