/* sd_nodes.h: the node table, the pointerless store of a simplex hierarchy.
 *
 * EXTENDED API. This header and sd_verts.h expose the raw tables a tree is made of, for
 * programs that build hierarchies themselves (tests, inspection tools, other refinement
 * schemes). sd.h does not include them: include them by name. Unlike the tree API (sd_tree.h,
 * sd_kdtree.h, sd_simplex.h), which keeps its ABI within a major version, their slot layout and
 * functions may change in any minor version; a program that uses them should require the exact
 * minor version (SD_VERSION_CHECK does while the major version is 0).
 *
 * An open-addressing hash table keyed by node key (sd_simplex_key). A hierarchy is a set of
 * nodes closed under parent: the 24 roots (in 4D) and, for every bisected node, both children.
 * Nothing points anywhere: parent, children and neighbours are computed from codes and looked up
 * here. Linear probing over one control byte per slot (7 bits of the hash: a miss reads about one
 * cache line), with backward-shift deletion (no tombstones), so pruning keeps lookups fast.
 * Capacity grows by half when the load passes 0.8 and need not be a power of two.
 *
 * Threads: lookups may run concurrently with each other; any insert or remove needs exclusive
 * access (the caller's lock). Pointers to slots stay valid until the next insert or remove.
 */
#ifndef SD_NODES_H
#define SD_NODES_H

#include "sd_simplex.h"

#ifdef __cplusplus
extern "C" {
#endif

/** Create an empty table with room for about capacity nodes before it grows. alloc may be NULL
 *  (libc). The caller destroys it with sd_nodes_destroy. */
SD_API sd_status_t sd_nodes_new(size_t capacity, const sd_allocator_t *alloc, sd_nodes_t **out);

/** Free the table. NULL is a no-op. */
SD_API void sd_nodes_destroy(sd_nodes_t *t);

/** Number of stored nodes. O(1). */
SD_API size_t sd_nodes_count(const sd_nodes_t *t);

/** Bytes the table holds (slots and header). O(1). */
SD_API size_t sd_nodes_bytes(const sd_nodes_t *t);

/** The node with this key, or NULL. Expected O(1). */
SD_API sd_node_t *sd_nodes_find(const sd_nodes_t *t, sd_key_t key);

/** Insert key (error -1, stamp 0, no queries, no flags) or return the existing node in *node.
 *  Returns SD_OK, or SD_ERR_OUT_OF_MEMORY when growth failed (the table is unchanged). *created
 *  (may be NULL) tells whether the node is new. Expected amortised O(1). */
SD_API sd_status_t sd_nodes_insert(sd_nodes_t *t, sd_key_t key, sd_node_t **node, int *created);

/** Remove key if present. Returns 1 if it was. Expected O(1). Never shrinks. */
SD_API int sd_nodes_remove(sd_nodes_t *t, sd_key_t key);

/** Make sure count + extra nodes fit without growth. SD_ERR_OUT_OF_MEMORY leaves it unchanged. */
SD_API sd_status_t sd_nodes_reserve(sd_nodes_t *t, size_t extra);

/** Iterate: start with *cursor = 0; returns the next node, or NULL at the end. Order is the
 *  slot order (arbitrary); the table must not change during the walk. */
SD_API sd_node_t *sd_nodes_next(const sd_nodes_t *t, size_t *cursor);

/** Insert the SD_ROOTS roots of the hypercube (as leaves). */
SD_API sd_status_t sd_nodes_add_roots(sd_nodes_t *t);

/** Bisect the stored leaf s: insert both children and flag s refined. The caller samples the
 *  new vertex. SD_ERR_LIMIT at SD_MAX_LEVEL, SD_ERR_INVALID_ARGUMENT if s is not a valid code
 *  (sd_simplex_is_valid: an invalid code may share a stored node's key) or not a stored leaf. */
SD_API sd_status_t sd_nodes_bisect(sd_nodes_t *t, const sd_simplex_t *s);

/** Called by sd_nodes_bisect_compatible just before it bisects one star: star[0..n-1] are
 *  stored leaves of one level that share their refinement edge, so bisecting them adds one
 *  vertex, the midpoint sd_simplex_split_vertex(&star[0]) (for example, sample it here). Return
 *  SD_OK to go ahead; any other status leaves this star unbisected, stops the refinement and is
 *  returned by sd_nodes_bisect_compatible. */
typedef sd_status_t (*sd_star_fn)(void *user, const sd_simplex_t *star, int n);

/** Compatible bisection of the stored leaf s (Maubach's closure, docs/algorithms.md §7.2): bisects
 *  every leaf that has s's refinement edge as its own (s's star, at most 48 in 4D), first
 *  bisecting, recursively, each coarser leaf that the star needs split, so that a conforming
 *  hierarchy stays conforming (no hanging vertex anywhere). hook (may be NULL) is called once
 *  per star before its bisection, coarsest first, with user. Every star is bisected whole or
 *  not at all, so whatever fails leaves a conforming hierarchy. Returns SD_OK;
 *  SD_ERR_INVALID_ARGUMENT if s is not a valid code of a stored leaf; SD_ERR_LIMIT if s is at
 *  SD_MAX_LEVEL; SD_ERR_FORMAT if the hierarchy is not conforming around s (a missing star
 *  member's parent is not a leaf); SD_ERR_OUT_OF_MEMORY; or what hook returned. Cost: O(star
 *  size * d^2) arithmetic and lookups per star, for s's star and each coarser star the closure
 *  has to bisect. The table needs exclusive access. */
SD_API sd_status_t sd_nodes_bisect_compatible(sd_nodes_t *t, const sd_simplex_t *s, sd_star_fn hook,
                                              void *user);

/** 1 if s is a valid code (sd_simplex_is_valid), stored and has no children; else 0 (also
 *  for NULL). O(d^2) plus a lookup. */
SD_API int sd_nodes_is_leaf(const sd_nodes_t *t, const sd_simplex_t *s);

/** Point location (§5): the stored leaf containing lattice point p (inside [0,SD_N]^d), with
 *  p's barycentric coordinates in it. Descends from the root level by level, one lookup a level:
 *  O(depth) lookups. The roots must be stored. Returns the leaf's node (or NULL if no root is). */
SD_API sd_node_t *sd_nodes_locate(const sd_nodes_t *t, const double p[SD_DIM], sd_simplex_t *leaf,
                                  double lambda[SD_CORNERS]);

/** The same leaf as sd_nodes_locate, found by a galloping then binary search over the levels
 *  of p's path (the hierarchy is closed under parent, so "stored" is monotone along the path):
 *  O(depth) arithmetic but only O(log depth) lookups, which are the cache misses, prefetched in
 *  batches of two probes so that they overlap. */
SD_API sd_node_t *sd_nodes_locate_fast(const sd_nodes_t *t, const double p[SD_DIM],
                                       sd_simplex_t *leaf, double lambda[SD_CORNERS]);

/** Coherent point location: if *leaf (the previous answer) is still a stored leaf and contains
 *  p, return its node after one lookup and O(d) arithmetic; otherwise locate p from the root
 *  (sd_nodes_locate_fast) and update *leaf. A leaf with level < 0 counts as no hint. */
SD_API sd_node_t *sd_nodes_locate_hint(const sd_nodes_t *t, const double p[SD_DIM],
                                       sd_simplex_t *leaf, double lambda[SD_CORNERS]);

/** Leaf neighbour across facet i (§6.2): the stored leaf whose facet is exactly s's facet i,
 *  written to *out. Returns 1; 0 when the facet lies on the cube boundary; -1 when no stored
 *  leaf has exactly that facet, which happens only where the mesh does not conform: the leaves
 *  across split the facet (a bisection across it cut one of its edges), or the leaf across is
 *  coarser with a larger facet that s's is only a part of. In a conforming mesh every interior
 *  facet gets 1, with a leaf of the same level, one finer or one coarser; elsewhere the leaf
 *  found may be more levels away. -1 also for an invalid code, i outside 0..SD_DIM or NULL.
 *  *out is written only when 1 is returned. O(d^2) per level between s and the answer, one
 *  lookup per level. */
SD_API int sd_nodes_leaf_neighbor(const sd_nodes_t *t, const sd_simplex_t *s, int i,
                                  sd_simplex_t *out);

#ifdef __cplusplus
}
#endif
#endif
