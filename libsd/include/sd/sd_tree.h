/* sd_tree.h: an adaptive sd-tree over a caller's function of SD_DIM variables (paper §2.3-§3.2).
 *
 * The caller gives a sampling callback (a point of the domain box in, K float channels out) and
 * the termination parameters. The tree starts as the SD_ROOTS roots over the 2^SD_DIM sampled
 * corners, and grows only where queries go: a query descends to the leaf containing its point,
 * bisects it while its error e(S) exceeds the threshold (sampling each new midpoint once), and
 * answers by barycentric interpolation of the final leaf's SD_CORNERS vertex values.
 *
 * Ownership: sd_tree_new allocates the tree through the params' allocator; the caller frees it
 * with sd_tree_destroy. The callbacks' user pointers are borrowed, never freed, and must outlive
 * the tree.
 *
 * Threads: every sd_tree_query* call may run concurrently from any number of threads on one
 * tree, and threads working in different parts of the domain do not wait for each other: lookups
 * take no lock, a bisection claims only the node it splits (and the table slots of its children
 * and midpoint, one atomic swap each), a compatible closure claims the nodes of the stars it
 * splits one at a time. Only growing a table and pruning stop the other threads, for as long as
 * the rehash or the prune takes. The sampling callback is called with no lock held, from any
 * thread, so it must be thread-safe; the resolution predicate and a distance_fn are called in the
 * middle of a query's structural work and must be thread-safe too. A vertex is sampled exactly
 * once even under concurrency: the thread that creates it owns its sample, others wait for it.
 * Stats, cracks, check, dump, load, the lock timings, the node and vertex iteration and destroy
 * must not overlap queries. The sampling callback must not query its own tree: such a query is
 * refused with SD_ERR_INVALID_ARGUMENT (it could wait for ever for the sample its own thread is
 * taking, or for a growth that waits for its own thread). The tree recognizes such a call
 * without thread-local or global state: a thread that samples registers itself (its thread id,
 * in a record on its own stack) on the tree's per-thread stripe its id hashes to, and every
 * query looks at its own stripe's count of samplers first (one load of a line its thread owns),
 * and at the records only when that count is not zero.
 *
 * Failures: a failed sample fails the query that needed it (SD_ERR_CALLBACK), not the tree: the
 * vertices whose samples failed stay unsampled ("orphans", owned by no thread), no leaf using
 * them answers or becomes final, and the next query that needs one takes it over (one atomic
 * swap of its first channel, so exactly one thread samples it again while the others wait) and
 * samples it again; the next refining query anywhere also retries every orphan the tree knows
 * of (a short list under a mutex of its own, which only failures and retries take). Running out
 * of memory likewise leaves a valid, usable tree.
 */
#ifndef SD_TREE_H
#define SD_TREE_H

#include "sd_simplex.h"

#ifdef __cplusplus
extern "C" {
#endif

/** How bisection keeps (or does not keep) the mesh conforming. */
typedef enum sd_refine_mode {
  /** bisect the whole star of the refinement edge first (paper §2.4, docs/algorithms.md §7.2) */
  SD_REFINE_COMPATIBLE = 0,
  /** split a leaf when a query reaches it and a neighbour split an edge (paper §3.2) */
  SD_REFINE_ON_DEMAND = 1,
  /** plain bisection, cracks allowed (the kd-tree-like baseline) */
  SD_REFINE_NONE = 2
} sd_refine_mode_t;

/** The on-demand test that decides a leaf must split before it answers. */
typedef enum sd_ondemand_test {
  /** exact: an edge midpoint of S is a mesh vertex (docs/algorithms.md §7.3) */
  SD_ONDEMAND_VERTEX_HASH = 0,
  /** the paper's test: a facet neighbour split an edge S shares */
  SD_ONDEMAND_FACET = 1
} sd_ondemand_test_t;

/** The error of a leaf that the threshold is compared with. */
typedef enum sd_error_measure {
  /** e(S): the largest distance between the values at two vertices (the paper's) */
  SD_ERROR_VERTEX_SPREAD = 0,
  /** the distance of sample and interpolant at the barycentre (costs a sample) */
  SD_ERROR_BARYCENTER = 1,
  /** the hierarchical surplus: the distance between the sample at the vertex whose bisection
   *  made S and the parent's interpolant there (the mean of its refinement edge's ends); roots
   *  use the vertex spread. Costs no sample; siblings share it. A function linear over a region
   *  stops refining there at once, so set min_depth to guard against coarse leaves whose
   *  vertices happen to agree */
  SD_ERROR_SURPLUS = 2
} sd_error_measure_t;

/** The distance d between two values: weighted over channels with the params' weights. */
typedef enum sd_distance {
  SD_DISTANCE_MAX = 0,       /**< max_c w_c |a_c - b_c| */
  SD_DISTANCE_EUCLIDEAN = 1, /**< sqrt(sum_c w_c (a_c - b_c)^2) */
  SD_DISTANCE_SUM = 2        /**< sum_c w_c |a_c - b_c| */
} sd_distance_t;

/** Sample the function at point x (domain coordinates) into out[0..channels-1].
 *  Return 0 on success, non-zero to fail the query (the tree then reports SD_ERR_CALLBACK, as it
 *  does for a sample that is not finite). */
typedef int (*sd_sample_fn)(void *user, const double x[SD_DIM], float *out);

/** Optional resolution predicate (the paper's "pixel resolution reached"), asked once for every
 *  leaf that the termination rule decides (below the depth constraint and at or past
 *  min_depth), given its vertices in domain coordinates and its error e(S). It returns one of
 *  the SD_RESOLUTION_* values (any other non-zero value means SD_RESOLUTION_INTERPOLATE).
 *  SD_RESOLUTION_INTERPOLATE applies only when e(S) exceeds the threshold (else the leaf is
 *  final as usual); SD_RESOLUTION_DIRECT and SD_RESOLUTION_SPLIT apply whatever e(S). Called
 *  from any querying thread, in the middle of its structural work (the tree's gate held
 *  shared, see "Threads"): it must be thread-safe and must not call back into the tree. */
typedef int (*sd_resolution_fn)(void *user, const sd_simplex_t *s,
                                const double vertices[SD_CORNERS][SD_DIM], double error);

/** What a resolution predicate answers. */
enum {
  SD_RESOLUTION_CONTINUE = 0,    /**< not reached: bisect as the termination rule says */
  SD_RESOLUTION_INTERPOLATE = 1, /**< reached: the leaf is final and interpolates (the paper) */
  /** stop: the leaf is final but does not interpolate, whatever its error; its queries answer
   *  SD_ANSWER_RES_STOP (evaluate directly, as at the depth constraint) */
  SD_RESOLUTION_DIRECT = 2,
  /** too coarse: bisect the leaf even if e(S) is below the threshold (a minimum resolution) */
  SD_RESOLUTION_SPLIT = 3
};

/** Optional distance between two samples a and b (channels floats each), replacing the
 *  built-in weighted one (then weights and distance are ignored). It must be >= 0, symmetric,
 *  deterministic and thread-safe; it is called from any querying thread with the tree's gate
 *  held shared and must not call back into the tree. Not stored in dumps: give it again to sd_tree_load. */
typedef double (*sd_distance_fn)(void *user, const float *a, const float *b, int channels);

typedef struct sd_tree_params {
  int channels;             /**< K floats per sample, 1..SD_MAX_CHANNELS (required) */
  sd_sample_fn sample;      /**< the function (required) */
  void *sample_user;        /**< passed to sample; not owned */
  double domain_lo[SD_DIM]; /**< the domain box, default [-1, 1]^SD_DIM */
  double domain_hi[SD_DIM];
  float weights[SD_MAX_CHANNELS]; /**< per-channel weights of d, default 1 */
  sd_distance_t distance;         /**< default SD_DISTANCE_MAX */
  sd_distance_fn distance_fn;     /**< optional caller's distance (above); NULL = built-in */
  void *distance_user;            /**< passed to distance_fn; not owned */
  double threshold;               /**< distance threshold, default 0.015 */
  int max_depth;                  /**< depth constraint, default 40 (or SD_MAX_LEVEL if less) */
  /** No leaf above this level is final, whatever e(S) (default 0): guards against coarse leaves
   *  whose vertices happen to agree. Not stored in dumps: give it again to sd_tree_load. */
  int min_depth;
  double min_cell; /**< stop at edges shorter than this (domain units); 0 = off */
  /** > 0: a leaf within the threshold is final only if its parent's error was within
   *  parent_factor x threshold too (two levels must agree: 5 vertex values that meet by chance
   *  in a varying region no longer end the refinement); 0 = off (default). The parent's error
   *  is the one stored when a query decided the parent; a parent that a compatible closure split
   *  before any query reached it has none and does not count, so with this rule a compatible
   *  mesh depends on the order of the queries (with threads, on the run): leave it 0 in
   *  compatible mode where the mesh must not. Not stored in dumps: give it again to
   *  sd_tree_load. */
  double parent_factor;
  sd_resolution_fn resolution; /**< optional pixel-resolution predicate; NULL = off */
  void *resolution_user;
  sd_refine_mode_t mode;            /**< default SD_REFINE_ON_DEMAND */
  sd_ondemand_test_t ondemand_test; /**< default SD_ONDEMAND_VERTEX_HASH */
  sd_error_measure_t error_measure; /**< default SD_ERROR_VERTEX_SPREAD */
  size_t cache_bytes;               /**< memory budget of nodes + vertices; 0 = unbounded */
  double prune_fraction;            /**< prune to this fraction of the budget, default 0.5 */
  const sd_allocator_t *alloc;      /**< NULL = libc; copied, must stay valid */
  int lock_stats;                   /**< time every lock wait and hold (sd_tree_lock_stats);
                                         costs two clock reads per section; 0 (default) = off */
  /** SD_ERROR_SURPLUS only, > 0: e(S) is the larger of the surplus and the vertex spread divided
   *  by spread_factor, so a leaf is final only if its newest vertex lies within the threshold
   *  of its parent's interpolant AND its vertices within spread_factor x threshold of each
   *  other: the surplus forgives a gradient (linear interpolation is exact on one), the bound on
   *  the spread keeps the leaves that are too coarse for the surplus's single witness. 0 = the
   *  surplus alone (default). No extra sample or lookup. Not stored in dumps: give it again to
   *  sd_tree_load. */
  double spread_factor;
} sd_tree_params_t;

/** Fill p with the defaults above (channels 0 and sample NULL: the caller must set them). */
SD_API void sd_tree_params_init(sd_tree_params_t *p);

typedef struct sd_tree sd_tree_t;

/** Create a tree: validate p, sample the 2^SD_DIM corners and make the roots. On failure *out
 *  is NULL and err (may be NULL) holds a message: SD_ERR_INVALID_ARGUMENT (NULL p or out, no
 *  callback, a parameter out of range, an allocator lacking a function), SD_ERR_CALLBACK (a
 *  corner's sample failed), SD_ERR_OUT_OF_MEMORY. Cost: 2^SD_DIM samples. */
SD_API sd_status_t sd_tree_new(const sd_tree_params_t *p, sd_tree_t **out, char *err,
                               size_t errlen);

/** Free the tree and everything it holds. NULL is a no-op. */
SD_API void sd_tree_destroy(sd_tree_t *t);

/** What a query does. */
enum {
  SD_QUERY_REFINE = 1u << 0,     /**< refine the leaf until it is final (a build pass) */
  SD_QUERY_INTERPOLATE = 1u << 1 /**< interpolate and count the answer */
};

/** How a query was answered. */
typedef enum sd_answer {
  SD_ANSWER_INTERPOLATED = 0, /**< values hold the interpolant of a final leaf */
  SD_ANSWER_DEPTH_STOP = 1,   /**< the leaf stopped at the depth constraint: evaluate directly */
  SD_ANSWER_NOT_FINAL = 2,    /**< interpolate-only reached a leaf that is not final: values hold
                                   its interpolant anyway (a coarser answer) */
  SD_ANSWER_NONE = 3,         /**< refine-only: no values */
  /** the leaf stopped at the resolution predicate's SD_RESOLUTION_DIRECT: evaluate directly
   *  (values hold its interpolant, not to be used as the answer) */
  SD_ANSWER_RES_STOP = 4
} sd_answer_t;

typedef struct sd_query_result {
  sd_answer_t answer;
  double values[SD_MAX_CHANNELS]; /**< the interpolated channels (see answer) */
  sd_simplex_t leaf;              /**< the leaf that answered */
  double lambda[SD_CORNERS];      /**< the point's barycentrics in it */
  int hanging; /**< the leaf had a hanging vertex when it answered (never for a direct answer) */
} sd_query_result_t;

/** Query the point x (domain coordinates, clamped into the domain box). flags is a combination
 *  of SD_QUERY_*. res may be NULL (nothing is reported). Returns:
 *  - SD_OK;
 *  - SD_ERR_INVALID_ARGUMENT: t or x NULL, a NaN coordinate, an unknown flag, or a call from
 *    inside this tree's own sampling callback;
 *  - SD_ERR_CALLBACK: a sample the query needed failed or was not finite (also: a tree loaded
 *    without a callback that needs a sample); the tree stays usable, see "Failures" above;
 *  - SD_ERR_OUT_OF_MEMORY: the tree stays valid and usable;
 *  - SD_ERR_FORMAT or SD_ERR_LIMIT: the tree's structure is broken (a leaf without a stored
 *    vertex, a compatible mesh that does not conform). Never for a tree made by sd_tree_new or
 *    accepted by sd_tree_load, which keep the invariants sd_tree_check tests.
 *  Cost: O(depth) lookups plus the samples of new vertices. */
SD_API sd_status_t sd_tree_query(sd_tree_t *t, const double x[SD_DIM], unsigned flags,
                                 sd_query_result_t *res);

/** A cursor for coherent queries (consecutive points close together, as adjacent pixels' rays):
 *  it remembers the last leaf and its vertex values, so a query that lands in the same leaf
 *  while the tree has not changed costs O(d) arithmetic and no lookups. One cursor per thread;
 *  initialise with sd_tree_cursor_init. Holds no resources. */
typedef struct sd_tree_cursor {
  uint64_t epoch;                /**< the tree's generation (moved by growth and pruning) when
                                      the cache was filled */
  sd_simplex_t leaf;             /**< the last leaf (level -1: none) */
  const float *vals[SD_CORNERS]; /**< its vertex values (valid while epoch matches) */
  void *node;                    /**< its node */
  int answer;                    /**< how that leaf answered (sd_answer_t) */
  int hanging;                   /**< whether it had a hanging vertex */
  int region;                    /**< the region counter watching the leaf's edges (-1: none) */
  uint64_t region_seen;          /**< that counter when the hanging test ran */
  const void *tree;              /**< the tree the cursor last queried */
  int stripe;                    /**< its per-thread state in that tree */
} sd_tree_cursor_t;

/** Reset a cursor to "no leaf remembered" (also makes it safe to use with another tree). */
SD_API void sd_tree_cursor_init(sd_tree_cursor_t *c);

/** sd_tree_query with a cursor: the same answers and statuses (SD_ERR_INVALID_ARGUMENT also for
 *  a NULL cursor), faster for coherent points. A cursor hit costs O(d) arithmetic; otherwise the
 *  leaf is searched for near the cursor's leaf (a lookup or two when the point crossed one of
 *  its facets), then from the roots. */
SD_API sd_status_t sd_tree_query_cursor(sd_tree_t *t, const double x[SD_DIM], unsigned flags,
                                        sd_tree_cursor_t *c, sd_query_result_t *res);

/** Counters of a tree. */
typedef struct sd_tree_stats {
  uint64_t samples;        /**< callback calls (vertices, plus barycentres if measured) */
  uint64_t vertex_samples; /**< samples taken at mesh vertices */
  uint64_t resamples;      /**< vertex samples of vertices that an LRU prune had dropped */
  uint64_t nodes, leaves, final_leaves, depth_stopped;
  uint64_t vertices;
  uint64_t queries, interpolated, depth_answers;
  uint64_t hanging_answers; /**< interpolated answers of a leaf with a hanging vertex then */
  uint64_t cursor_hits;     /**< queries a cursor answered from its cached leaf */
  uint64_t prunes, pruned_nodes, pruned_vertices;
  uint64_t bisections;
  size_t bytes;                               /**< bytes held now (tables and the tree header) */
  size_t peak_bytes;                          /**< the largest bytes seen */
  int max_level;                              /**< the deepest leaf */
  uint64_t depth_histogram[SD_MAX_LEVEL + 1]; /**< leaves per level */
} sd_tree_stats_t;

/** Fill *st. O(nodes) for the leaf counts and the histogram. */
SD_API void sd_tree_stats(const sd_tree_t *t, sd_tree_stats_t *st);

/** The counters of sd_tree_stats without walking the nodes: everything but leaves,
 *  final_leaves, depth_stopped, max_level and depth_histogram (zero here). O(threads), for a
 *  caller that polls a large tree often (sdray asks after every refine pass whether one
 *  bisected anything). Safe wherever sd_tree_stats is. */
SD_API void sd_tree_counters(const sd_tree_t *t, sd_tree_stats_t *st);

/** Crack statistics as in the paper's Table 1, on the tree as it is now. A final leaf is cracked
 *  when a mesh vertex lies on its closure that is not one of its vertices (the exact vertex-hash
 *  test). A query counts as answered by a cracked leaf when its leaf is cracked now or has been
 *  bisected since it answered (then its answer disagrees with the finer mesh). A leaf whose
 *  queries are evaluated directly (the depth or the resolution limit) interpolates nothing and is
 *  never cracked: on demand it is not split for a hanging vertex either. O(nodes). */
typedef struct sd_crack_stats {
  uint64_t final_leaves, cracked_leaves;
  uint64_t answered, cracked_answers;
} sd_crack_stats_t;
SD_API void sd_tree_cracks(const sd_tree_t *t, sd_crack_stats_t *cs);

/** Lock timings (all zero unless the tree was made with params.lock_stats set). Queries hold a
 *  gate shared while they change the structure (never while sampling); growing a table or
 *  pruning holds it exclusive and so stops every other thread. Waits for a node another thread is
 *  bisecting, and for a vertex another thread is sampling, are counted apart. */
typedef struct sd_tree_lock_stats {
  uint64_t shared;            /**< shared sections entered (structural work of queries) */
  uint64_t shared_waits;      /**< entries that had to wait for an exclusive section */
  uint64_t shared_wait_ns;    /**< time those waits took */
  uint64_t work_ns;           /**< time inside shared sections (runs in parallel) */
  uint64_t exclusive;         /**< exclusive sections: table growth and prunes */
  uint64_t exclusive_wait_ns; /**< time waiting for the other threads to leave their sections */
  uint64_t exclusive_hold_ns; /**< time inside exclusive sections (every other thread waits) */
  uint64_t claim_waits;       /**< a node being bisected by another thread was in the way */
  uint64_t claim_wait_ns;     /**< time those waits took */
  uint64_t sample_waits;      /**< a vertex another thread was sampling was needed */
  uint64_t sample_wait_ns;    /**< time those waits took */
} sd_tree_lock_stats_t;

/** The lock timings of the thread that used cursor c (its own stripe of the tree: exact while
 *  at most 64 cursors query the tree), or with c NULL the sum over all threads. Must not overlap
 *  queries. O(1) for a cursor, O(64) for the sum. */
SD_API void sd_tree_lock_stats(const sd_tree_t *t, const sd_tree_cursor_t *c,
                               sd_tree_lock_stats_t *out);

/** Check the tree's invariants: closure under parent, both children of every refined node, every
 *  leaf's vertices stored, final leaves meeting the termination rule, and in compatible mode a
 *  conforming mesh (no hanging vertex on any leaf). Returns SD_OK or SD_ERR_FORMAT with a message.
 *  O(nodes). For tests and the dump loader. */
SD_API sd_status_t sd_tree_check(const sd_tree_t *t, char *err, size_t errlen);

/** Iterate over the nodes (read-only): start with *cursor = 0; NULL at the end. */
SD_API const sd_node_t *sd_tree_next_node(const sd_tree_t *t, size_t *cursor);

/** The values of the vertex at lattice point x, or NULL: not a vertex, not sampled (yet, or its
 *  sample failed), or x outside [0, SD_N]^SD_DIM (vertex keys hold 16 bits per axis: such a point
 *  would otherwise name another one). */
SD_API const float *sd_tree_vertex(const sd_tree_t *t, const sd_coord_t x[SD_DIM]);

/** The node and vertex tables, read-only, for inspection tools: their functions are the extended
 *  API (sd_nodes.h, sd_verts.h). */
SD_API const sd_nodes_t *sd_tree_nodes(const sd_tree_t *t);
SD_API const sd_verts_t *sd_tree_verts(const sd_tree_t *t);

/** The parameters the tree was made with (callbacks included). */
SD_API const sd_tree_params_t *sd_tree_params(const sd_tree_t *t);

/** Domain point of lattice point p, and back (the tree's affine map). */
SD_API void sd_tree_to_domain(const sd_tree_t *t, const double p[SD_DIM], double x[SD_DIM]);
SD_API void sd_tree_from_domain(const sd_tree_t *t, const double x[SD_DIM], double p[SD_DIM]);

/** Make every leaf that a resolution predicate stopped (final with SD_NODE_RES_STOP) a plain
 *  leaf again, whose next query asks the predicate anew: for a predicate that changed (e.g. a
 *  renderer's camera moved). Must not overlap queries. Returns how many leaves it reopened.
 *  O(nodes). */
SD_API uint64_t sd_tree_reopen_resolution_stops(sd_tree_t *t);

/** 1 if final leaf s has a hanging vertex (an edge midpoint is a mesh vertex). O(d^2) lookups. */
SD_API int sd_tree_has_hanging_vertex(const sd_tree_t *t, const sd_simplex_t *s);

/** Write the tree to a dump file (format version 2, docs/dump-format.md: about a bit per node
 *  and 4 bytes per vertex channel, plus the nodes' payloads). aux, if not NULL, gives one
 *  float per node stored with it (e.g. a per-leaf error the caller measured; NaN = unknown; an
 *  infinite value is refused). Every dump written loads back: a tree sd_tree_load would refuse
 *  (an unsampled vertex, say, after a failed sample) gets SD_ERR_INVALID_ARGUMENT and no file.
 *  The file is written as a temporary in the target's directory, synced and renamed over the
 *  target, so a failure leaves no partial file. The target must be a regular file or a new name:
 *  a device, FIFO, socket or directory is refused (SD_ERR_IO) and never opened; a symbolic link
 *  to a regular file stays, the file it names is replaced; a link to anything else, or to
 *  nothing, is refused. Write errors give SD_ERR_IO with the system's reason (a process with a
 *  file size limit should ignore SIGXFSZ to get that error rather than be killed). */
typedef float (*sd_node_aux_fn)(void *user, const sd_node_t *node);
SD_API sd_status_t sd_tree_dump(const sd_tree_t *t, const char *path, sd_node_aux_fn aux,
                                void *user, char *err, size_t errlen);

/** Load a dump (format version 2 or 1) into a new tree (*out, freed by the caller with
 *  sd_tree_destroy). p supplies what a file cannot hold (sampling and resolution callbacks,
 *  allocator, cache budget); p may be NULL for a tree opened only to inspect or interpolate
 *  (refinement that needs a sample then fails with SD_ERR_CALLBACK). Only a regular file is
 *  read (SD_ERR_IO otherwise; a FIFO or device is opened without blocking and checked before
 *  any read). The file is validated completely: a damaged or hostile file gets SD_ERR_FORMAT
 *  and a message naming it, never a crash; nothing larger than the header is allocated before
 *  the file's size matches the counts in its header and its checksum is right. Per-node aux
 *  floats stored in the dump are read with sd_tree_node_aux. O(file size + nodes). */
SD_API sd_status_t sd_tree_load(const char *path, const sd_tree_params_t *p, sd_tree_t **out,
                                char *err, size_t errlen);

/** The aux float a loaded dump stored for the node with this key (NaN if none). O(1). */
SD_API float sd_tree_node_aux(const sd_tree_t *t, sd_key_t key);

#ifdef __cplusplus
}
#endif
#endif
