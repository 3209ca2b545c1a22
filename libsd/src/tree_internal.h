/* tree_internal.h: the sd-tree's state, shared by tree.c and dump.c (not installed). */
#ifndef SD_TREE_INTERNAL_H
#define SD_TREE_INTERNAL_H

#include <pthread.h>

#include "sd/sd_tree.h"

#include "params.h"

struct sd_tree {
  sd_tree_params_t p;
  sd_allocator_t alloc;
  sd_nodes_t *nodes;
  sd_verts_t *verts;
  sd_verts_t *aux; /* per-node aux floats from a loaded dump, or NULL */
  pthread_rwlock_t lock;
  double scale[SD_DIM];    /* lattice units per domain unit */
  uint32_t clock;          /* LRU clock, one tick per query (atomic) */
  sd__sampler_t *samplers; /* threads in the sampling callback now (re-entry is refused) */
  sd_key_t *orphans;       /* vertices whose sample failed, retried by the next refining query */
  size_t n_orphans, cap_orphans;
  /* counters changed under the write lock */
  uint64_t samples, vertex_samples, bisections, prunes, pruned_nodes, pruned_vertices;
  size_t peak_bytes;
  size_t prune_floor; /* no prune below this size (set by the last prune) */
  size_t room_nodes;  /* headroom reserved before each refinement step */
  uint64_t epoch;     /* bumped whenever the write lock is taken: invalidates cursors */
  /* waiting for another thread's samples: a generation count bumped (and broadcast) whenever
   * pending vertices get their values, so waiters sleep instead of spinning on the rwlock */
  sd__waiters_t waiters; /* threads waiting for another thread's samples */
  /* counters changed under the read lock (atomic) */
  uint64_t queries, interpolated, depth_answers, hanging_answers, cursor_hits;
};

/* Allocate a tree for p without sampling anything and without roots (the loader fills it).
 * On failure returns a status and leaves *out NULL. */
sd_status_t sd__tree_alloc(const sd_tree_params_t *p, sd_tree_t **out, char *err, size_t errlen);

/* The bytes of t's dump (what sd_tree_dump writes) in *out, allocated through t's allocator
 * (*out_cap bytes: free with sd__free); path names it in messages. The same refusals as
 * sd_tree_dump. For sd_tree_dump and for tests that round-trip in memory. */
sd_status_t sd__tree_dump_bytes(const sd_tree_t *t, const char *path, sd_node_aux_fn aux,
                                void *user, unsigned char **out, size_t *out_n, size_t *out_cap,
                                char *err, size_t errlen);

/* Parse and validate the bytes of a dump (path is only used in messages). For sd_tree_load and for
 * tests that damage dumps in memory. */
sd_status_t sd__tree_load_bytes(const unsigned char *data, size_t size, const char *path,
                                const sd_tree_params_t *p, sd_tree_t **out, char *err,
                                size_t errlen);

#endif
