/* sd_base.h: configuration, basic types, status codes and the allocator of libsd.
 *
 * libsd is dimension-generic: SD_DIM is a compile-time constant (default 4; the tests also
 * build the library with 2 and 3). Everything else is derived from it here. A program must be
 * compiled with the same SD_DIM as the library it links: a mismatch fails to link (sd_api.h),
 * and sd_dim() tells which dimension the library has.
 */
#ifndef SD_BASE_H
#define SD_BASE_H

#include <stddef.h>
#include <stdint.h>

#include "sd_api.h"
#include "sd_version.h"

#ifdef __cplusplus
extern "C" {
#endif

/** Vertices of a simplex (also its facets: facet i is opposite vertex i). */
#define SD_CORNERS (SD_DIM + 1)
#define SD_FACES (SD_DIM + 1)
/** Kuhn simplices per hypercube, SD_DIM!. */
#if SD_DIM == 2
#define SD_ROOTS 2
#define SD_SIG_BITS 3 /* signed permutations: 2! * 2^2 = 8 */
#elif SD_DIM == 3
#define SD_ROOTS 6
#define SD_SIG_BITS 6 /* 3! * 2^3 = 48 */
#else
#define SD_ROOTS 24
#define SD_SIG_BITS 9 /* 4! * 2^4 = 384 */
#endif
/** Signed permutations of the axes, SD_DIM! * 2^SD_DIM. */
#define SD_SIGNED_PERMS (SD_ROOTS << SD_DIM)

/** The root hypercube is [0, SD_N]^SD_DIM in integer lattice coordinates (docs/algorithms.md §1). */
#define SD_COORD_BITS 15
#define SD_N (1 << SD_COORD_BITS)

/** Bits per axis for the cube index m in a node key: the key is
 *  level (6 bits) | signed permutation rank (SD_SIG_BITS) | m (SD_DIM * SD_KEY_QBITS), < 2^63. */
#define SD_KEY_QBITS_RAW ((63 - 6 - SD_SIG_BITS) / SD_DIM)
/** Deepest cube level q: limited by the key, and by exact integer vertices
 *  (q + 1 <= SD_COORD_BITS). */
#define SD_MAX_Q (SD_KEY_QBITS_RAW < SD_COORD_BITS - 1 ? SD_KEY_QBITS_RAW : SD_COORD_BITS - 1)
/** Deepest level a node may have: 51 in 4D, 44 in 3D, 29 in 2D. Nodes at this level cannot be
 *  bisected (their children would not fit the key). */
#define SD_MAX_LEVEL (SD_DIM * SD_MAX_Q + SD_DIM - 1)

/** Integer lattice coordinate (vertex positions, translations). */
typedef int32_t sd_coord_t;
/** Packed node key (docs/algorithms.md §8) or vertex key. */
typedef uint64_t sd_key_t;
/** A key no node or vertex has: marks empty slots. */
#define SD_KEY_NONE UINT64_MAX

/** Status of every fallible libsd call. SD_OK is 0; the values are stable. A NULL pointer
 *  where an object or an output is required gives SD_ERR_INVALID_ARGUMENT (calls that return a
 *  pointer give NULL, counts 0; destroy calls accept NULL); never a crash. */
typedef enum sd_status {
  SD_OK = 0,
  SD_ERR_INVALID_ARGUMENT = 1, /**< a parameter is out of range or inconsistent */
  SD_ERR_OUT_OF_MEMORY = 2,    /**< an allocation failed; the object is unchanged or still valid */
  SD_ERR_IO = 3,               /**< reading or writing a file failed */
  SD_ERR_FORMAT = 4,           /**< a file is truncated, corrupted or of another version */
  SD_ERR_LIMIT = 5,            /**< a hard limit (depth, size, budget) would be exceeded */
  SD_ERR_NOT_FOUND = 6,        /**< the node or vertex asked for is not stored */
  SD_ERR_CALLBACK = 7          /**< a caller's callback reported failure */
} sd_status_t;

/** A constant English description of a status ("out of memory"). Never NULL. */
SD_API const char *sd_status_string(sd_status_t status);

/** An injected allocator. alloc returns NULL on failure; free accepts NULL. size is the
 *  size given at allocation, for allocators that want it. user is passed through untouched. */
typedef struct sd_allocator {
  void *(*alloc)(void *user, size_t size);
  void (*free)(void *user, void *ptr, size_t size);
  void *user;
} sd_allocator_t;

/** The libc allocator (malloc/free), used when a params struct gives none. */
SD_API const sd_allocator_t *sd_allocator_default(void);

/** The SD_DIM this library was built with (a program built with another one does not link). */
SD_API int sd_dim(void);

/** Largest number of channels (floats) a sample may carry. */
#define SD_MAX_CHANNELS 16

/** Node flags (sd_node_t.flags). */
enum {
  SD_NODE_REFINED = 1u << 0,    /**< bisected: both children are stored */
  SD_NODE_FINAL = 1u << 1,      /**< a leaf that met the termination rule */
  SD_NODE_DEPTH_STOP = 1u << 2, /**< final by the depth constraint only: not interpolated */
  SD_NODE_CRACKED = 1u << 3,    /**< a final leaf with a foreign mesh vertex on its closure */
  SD_NODE_PENDING = 1u << 4,    /**< being bisected by compatible refinement (transient) */
  SD_NODE_RES_STOP = 1u << 5    /**< final because the resolution limit was reached (used) */
};

/** One node of a hierarchy as the trees report it (sd_tree_next_node, the dump's aux callback)
 *  and as the node table stores it: the key and the node's payload. 24 bytes. */
typedef struct sd_node {
  sd_key_t key;     /**< SD_KEY_NONE in an empty slot */
  float error;      /**< e(S) once computed, else a negative value */
  uint32_t stamp;   /**< LRU clock of the last use */
  uint32_t queries; /**< queries this node answered as a leaf (saturates) */
  uint32_t flags;   /**< SD_NODE_* */
} sd_node_t;

/** The node table and the vertex table behind a tree: opaque here; their functions are the
 *  extended API of sd_nodes.h and sd_verts.h. */
typedef struct sd_nodes sd_nodes_t;
typedef struct sd_verts sd_verts_t;

#ifdef __cplusplus
}
#endif
#endif
