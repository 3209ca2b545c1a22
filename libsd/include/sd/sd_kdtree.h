/* sd_kdtree.h: an adaptive kd-tree over the same domain as the sd-tree: the baseline of the
 * paper's Figure 2 (a kd-tree is not a cell complex: neighbouring cells of different sizes leave
 * cracks). docs/libsd.md, "The kd-tree baseline", compares the two.
 *
 * Cells are boxes of libsd's integer lattice [0, SD_N]^SD_DIM, mapped affinely to the domain box
 * as the sd-tree maps it (sd_kdtree_to_domain). The root is the whole cube; a cell splits at the
 * midpoint of its longest side (ties: the lowest axis), so the split axis at depth d is d mod
 * SD_DIM, the side lengths follow from the depth alone, and depth d halves the volume d times as
 * sd-tree level d does: max_depth and min_depth mean the same in both. A cell of side 1 on every
 * axis (depth SD_KDTREE_MAX_DEPTH) cannot split. Termination is the sd-tree's vertex-spread rule
 * over the cell's 2^SD_DIM corners; corner samples are shared through a vertex table (sd_verts.h),
 * so each lattice point is sampled once; answers interpolate the corners multilinearly.
 *
 * The interface mirrors sd_tree.h: the same parameters (sd_tree_params_t), query flags
 * (SD_QUERY_*) and answers (sd_answer_t), so a caller switches index with little code.
 *
 * Ownership: sd_kdtree_new allocates through the params' allocator; the caller frees the tree
 * with sd_kdtree_destroy. The sampling callback's user pointer is borrowed and must outlive it.
 *
 * Threads: sd_kdtree_query and sd_kdtree_query_cursor may run concurrently from any number of
 * threads on one tree. One reader-writer lock (writers preferred): a query whose cell is already
 * final takes the read lock only; refinement takes the write lock. The sampling callback runs
 * with no lock held (it must be thread-safe when several threads query): a split inserts the new
 * corners it needs first as pending, drops the write lock to sample them and takes it again to
 * store them; a thread that needs a corner another one is sampling waits for it. So each lattice
 * point is sampled exactly once, with or without concurrency, and samples run in parallel.
 * sd_kdtree_is_cracked may overlap queries too (it takes the read lock); stats, cracks, check,
 * the leaf walk, vertex lookups and destroy must not.
 */
#ifndef SD_KDTREE_H
#define SD_KDTREE_H

#include "sd_tree.h"

#ifdef __cplusplus
extern "C" {
#endif

/** The deepest cell: side 1 on every axis (60 in 4D, 45 in 3D, 30 in 2D). */
#define SD_KDTREE_MAX_DEPTH (SD_DIM * SD_COORD_BITS)

/** Corners of a cell. Corner c has lo[j] + size[j] on the axes j whose bit j of c is set. */
#define SD_KDTREE_CORNERS (1 << SD_DIM)

/** A cell of the kd-tree: an axis-aligned box of the lattice. A small value: copy it freely. */
typedef struct sd_kdcell {
  int depth;               /**< splits from the root cube, 0..SD_KDTREE_MAX_DEPTH */
  sd_coord_t lo[SD_DIM];   /**< lower corner (lattice coordinates) */
  sd_coord_t size[SD_DIM]; /**< side lengths: powers of two fixed by depth (sd_kdcell_sizes) */
} sd_kdcell_t;

/** The side lengths of every cell at depth (0..SD_KDTREE_MAX_DEPTH): SD_N >> (depth / SD_DIM),
 *  halved once more on the axes below depth mod SD_DIM; all 0 for a depth outside that range.
 *  Allocates nothing. O(d). */
SD_API void sd_kdcell_sizes(int depth, sd_coord_t size[SD_DIM]);

/** The axis a cell at depth splits on: depth mod SD_DIM. O(1). */
SD_API int sd_kdcell_split_axis(int depth);

/** The location code of c: a marker bit 1 << depth above the depth path bits (1 = the upper
 *  child), one per split. Unique per cell, never SD_KEY_NONE, usable as a hash key for
 *  per-cell bookkeeping (e.g. per-leaf errors in a renderer). SD_KEY_NONE when c is not a cell
 *  of the hierarchy (sd_kdcell_is_valid) or NULL. O(depth). */
SD_API sd_key_t sd_kdcell_key(const sd_kdcell_t *c);

/** The cell with this location code. Returns 1, or 0 when key is not a code (then *out is
 *  unspecified). O(depth). */
SD_API int sd_kdcell_from_key(sd_key_t key, sd_kdcell_t *out);

/** 1 if c is a cell of the hierarchy: depth in range, sizes those of its depth, lo a multiple of
 *  the sizes, inside the cube; else 0. O(d). */
SD_API int sd_kdcell_is_valid(const sd_kdcell_t *c);

typedef struct sd_kdtree sd_kdtree_t;

/** Create a kd-tree: validate p, sample the 2^SD_DIM corners of the root cube. p is
 *  sd_tree_params_t: mode, ondemand_test and prune_fraction do not apply and are ignored;
 *  error_measure must be SD_ERROR_VERTEX_SPREAD, cache_bytes 0 and resolution NULL (else
 *  SD_ERR_INVALID_ARGUMENT with a message); max_depth and min_depth may go up to
 *  SD_KDTREE_MAX_DEPTH; min_cell compares with the side being split (domain units). On failure
 *  *out is NULL and err (may be NULL) holds a message. Cost: 2^SD_DIM samples. */
SD_API sd_status_t sd_kdtree_new(const sd_tree_params_t *p, sd_kdtree_t **out, char *err,
                                 size_t errlen);

/** Free the tree and everything it holds. NULL is a no-op. */
SD_API void sd_kdtree_destroy(sd_kdtree_t *t);

/** The result of a kd-tree query. */
typedef struct sd_kdtree_result {
  sd_answer_t answer;             /**< as for the sd-tree (SD_ANSWER_NONE for refine-only) */
  double values[SD_MAX_CHANNELS]; /**< the interpolated channels (see answer) */
  sd_kdcell_t cell;               /**< the leaf that answered */
  sd_key_t key;                   /**< sd_kdcell_key(&cell) */
  double u[SD_DIM];               /**< the point's local coordinates in the cell, each in [0, 1] */
  int cracked;                    /**< answers with values: the cell had a finer neighbour across
                                       a face when it answered (its interpolant jumps there) */
} sd_kdtree_result_t;

/** Query the point x (domain coordinates, clamped into the domain box) with flags a combination
 *  of SD_QUERY_*, as sd_tree_query: refine the cell containing x until it is final, then
 *  interpolate. Points on a face between cells belong to the upper cell (the cube's upper
 *  boundary to the cells at it). Returns SD_OK, SD_ERR_CALLBACK when a sample failed,
 *  SD_ERR_OUT_OF_MEMORY, SD_ERR_LIMIT past 2^32 - 1 nodes (in these three cases the split that
 *  failed is not made, though out of memory may leave the corners it sampled stored for a
 *  retry; the splits before it in this query stay, and the tree remains valid and usable, as
 *  the sd-tree does), or SD_ERR_INVALID_ARGUMENT for NULL t or x, a NaN coordinate, an unknown
 *  flag, or a call from inside this tree's own sampling callback (it could wait for ever for its
 *  own thread's sample). res may be NULL. Cost: O(depth) for
 *  the descent, 2^SD_DIM vertex lookups to interpolate, up to 2 SD_DIM short descents for the
 *  crack test, plus the samples of new corners. */
SD_API sd_status_t sd_kdtree_query(sd_kdtree_t *t, const double x[SD_DIM], unsigned flags,
                                   sd_kdtree_result_t *res);

/** A cursor for coherent queries, as sd_tree_cursor_t: it remembers the last cell, its corner
 *  values and crack flag, so a query that lands in the same cell while the tree has not changed
 *  costs O(2^d K) arithmetic and no lookups. One per thread; initialise with
 *  sd_kdtree_cursor_init. Holds no resources. */
typedef struct sd_kdtree_cursor {
  uint64_t epoch;                       /**< the tree's change count when it was filled */
  sd_kdcell_t cell;                     /**< the last cell (depth -1: none) */
  uint32_t node;                        /**< its node index */
  const float *vals[SD_KDTREE_CORNERS]; /**< its corner values (valid while epoch matches) */
  int answer;                           /**< how that cell answers (sd_answer_t) */
  int cracked;                          /**< its crack flag */
} sd_kdtree_cursor_t;

/** Reset a cursor to "no cell remembered" (also makes it safe to use with another tree). O(1). */
SD_API void sd_kdtree_cursor_init(sd_kdtree_cursor_t *c);

/** sd_kdtree_query with a cursor: the same answers, bit for bit, faster for coherent points. */
SD_API sd_status_t sd_kdtree_query_cursor(sd_kdtree_t *t, const double x[SD_DIM], unsigned flags,
                                          sd_kdtree_cursor_t *c, sd_kdtree_result_t *res);

/** Counters of a kd-tree. */
typedef struct sd_kdtree_stats {
  uint64_t samples;           /**< callback calls, discarded ones included */
  uint64_t discarded_samples; /**< samples thrown away: always 0 (each point is sampled once;
                                   kept for callers that report it) */
  uint64_t nodes, leaves, final_leaves, depth_stopped;
  uint64_t vertices; /**< lattice points in the vertex table */
  uint64_t splits;
  uint64_t queries, interpolated, depth_answers;
  uint64_t cracked_answers; /**< answers given by a cell that was cracked at that moment */
  uint64_t cursor_hits;     /**< queries a cursor answered from its cached cell */
  size_t bytes;             /**< bytes held now: header, node array, vertex table */
  size_t peak_bytes;        /**< the largest bytes seen */
  size_t node_bytes;        /**< bytes of one node record */
  int max_depth;            /**< the deepest leaf */
  uint64_t depth_histogram[SD_KDTREE_MAX_DEPTH + 1]; /**< leaves per depth */
} sd_kdtree_stats_t;

/** Fill *st. O(nodes) for the leaf counts and the histogram. */
SD_API void sd_kdtree_stats(const sd_kdtree_t *t, sd_kdtree_stats_t *st);

/** Crack statistics with sd_tree_cracks' meaning, on the tree as it is now: a final leaf is
 *  cracked when it has a finer neighbour across a face (a leaf whose face is a proper part of
 *  its face); an answer counts as cracked when its cell is cracked now or has been split since
 *  it answered. O(leaves * d * depth). */
SD_API void sd_kdtree_cracks(const sd_kdtree_t *t, sd_crack_stats_t *cs);

/** 1 if leaf c of t has a finer neighbour across a face now, 0 if not, -1 if c is not a leaf of
 *  t. Takes the read lock, so it may run while other threads query. O(d * depth). */
SD_API int sd_kdtree_is_cracked(const sd_kdtree_t *t, const sd_kdcell_t *c);

/** Check the invariants: every internal node has two children that halve it on its split axis,
 *  every node but the root is the child of exactly one node, every leaf's corners are stored,
 *  final leaves meet the termination rule, the leaves' volumes sum to SD_N^SD_DIM. Returns SD_OK
 *  or SD_ERR_FORMAT with a message. O(nodes * 2^d). For tests. */
SD_API sd_status_t sd_kdtree_check(const sd_kdtree_t *t, char *err, size_t errlen);

/** One leaf, as the leaf walk gives it. */
typedef struct sd_kdtree_leaf {
  sd_kdcell_t cell;
  sd_key_t key;     /**< sd_kdcell_key(&cell) */
  uint32_t flags;   /**< SD_NODE_FINAL, SD_NODE_DEPTH_STOP, SD_NODE_RES_STOP (sd_nodes.h) */
  float error;      /**< the vertex spread once computed, else negative */
  uint32_t queries; /**< answers it gave (saturates) */
} sd_kdtree_leaf_t;

/** Walk the leaves (read-only): start with *cursor = 0; returns 1 and fills *out, or 0 at the
 *  end. The tree must not change during the walk. O(1) amortised per leaf. */
SD_API int sd_kdtree_next_leaf(const sd_kdtree_t *t, size_t *cursor, sd_kdtree_leaf_t *out);

/** The values of the vertex at lattice point x, or NULL if it was never sampled. O(1). */
SD_API const float *sd_kdtree_vertex(const sd_kdtree_t *t, const sd_coord_t x[SD_DIM]);

/** The vertex table, read-only, for inspection tools. */
SD_API const sd_verts_t *sd_kdtree_verts(const sd_kdtree_t *t);

/** The parameters the tree was made with (callbacks included). */
SD_API const sd_tree_params_t *sd_kdtree_params(const sd_kdtree_t *t);

/** Domain point of lattice point p, and back (clamped into the cube): the sd-tree's map for the
 *  same domain box. */
SD_API void sd_kdtree_to_domain(const sd_kdtree_t *t, const double p[SD_DIM], double x[SD_DIM]);
SD_API void sd_kdtree_from_domain(const sd_kdtree_t *t, const double x[SD_DIM], double p[SD_DIM]);

#ifdef __cplusplus
}
#endif
#endif
