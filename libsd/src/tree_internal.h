/* tree_internal.h: the sd-tree's state, shared by tree.c (and the files of its implementation,
 * through tree_impl.h) and dump.c (not installed). */
#ifndef SD_TREE_INTERNAL_H
#define SD_TREE_INTERNAL_H

#include <pthread.h>

#include "sd/sd_tree.h"

#include "gate.h"
#include "params.h"

/* Region counters (tree_query.c): a vertex inserted at a point bumps the counters of the cubes
 * around it at a few cube levels, so a cursor can tell in one load whether its leaf may have
 * gained a hanging vertex. */
#define SD__REGIONS 2048

struct sd_tree {
  sd_tree_params_t p;
  sd_allocator_t alloc;
  sd_nodes_t *nodes;
  sd_verts_t *verts;
  sd_verts_t *aux; /* per-node aux floats from a loaded dump, or NULL */
  sd__gate_t gate;
  double scale[SD_DIM]; /* lattice units per domain unit */
  uint32_t clock;       /* the LRU clock: stripes take blocks of 64 ticks from it (atomic) */
  /* vertices whose sample failed (orphans: see tree.c), retried by the next refining query.
   * n_orphans is read without the mutex (atomic), the list only with it. */
  pthread_mutex_t orphan_mu;
  sd_key_t *orphans;
  size_t n_orphans, cap_orphans;
  /* counters folded in from the stripes by sd__tree_settle, and read from dumps */
  uint64_t samples, vertex_samples, bisections, queries, interpolated, depth_answers,
      hanging_answers, cursor_hits;
  uint64_t prunes, pruned_nodes, pruned_vertices; /* exclusive sections only */
  size_t peak_bytes;
  size_t prune_floor; /* no prune below this size (set by the last prune) */
  size_t room_nodes;  /* how many slots a stripe reserves at a time, at most */
  uint64_t gen;       /* bumped by every exclusive section: slots may have moved (cursors) */
  /* slots the stripes may still reserve before a table must grow (atomic; exact in exclusive
   * sections, where sd__tree_settle returns the stripes' reservations) */
  int64_t room_nodes_left, room_verts_left;
  /* threads waiting for another thread's samples: a generation count bumped (and broadcast)
   * whenever pending vertices get their values */
  sd__waiters_t waiters;
  uint64_t *regions; /* SD__REGIONS counters: begun << 32 | ended (atomic) */
  /* a filter of the vertex keys (2 bits set per key, in one word; 16 bits per vertex slot), so
   * that the on-demand test's midpoints, mostly not vertices, are told absent from one load;
   * rebuilt in exclusive sections when the vertex table's capacity changes, and whenever
   * vertices were inserted by other paths (creation, loading): filter_stale. NULL when there was
   * no memory for it (then every midpoint is looked up). */
  uint64_t *filter;
  size_t filter_words, filter_cap;
  int filter_stale;
};

/* Allocate a tree for p without sampling anything and without roots (the loader fills it).
 * On failure returns a status and leaves *out NULL. */
sd_status_t sd__tree_alloc(const sd_tree_params_t *p, sd_tree_t **out, char *err, size_t errlen);

/* The bytes of t's dump (what sd_tree_dump writes: version 2) in *out, allocated through t's
 * allocator (*out_cap bytes: free with sd__free); path names it in messages. The same refusals
 * as sd_tree_dump. For sd_tree_dump and for tests that round-trip in memory. */
sd_status_t sd__tree_dump_bytes(const sd_tree_t *t, const char *path, sd_node_aux_fn aux,
                                void *user, unsigned char **out, size_t *out_n, size_t *out_cap,
                                char *err, size_t errlen);

/* The same in a given format version, 1 or 2 (docs/dump-format.md): version 1 only for tests
 * of the loader's older format. */
sd_status_t sd__tree_dump_version(const sd_tree_t *t, const char *path, sd_node_aux_fn aux,
                                  void *user, uint32_t version, unsigned char **out, size_t *out_n,
                                  size_t *out_cap, char *err, size_t errlen);

/* Fold the stripes' counters and claimed slots into the tree and its tables (no query may run):
 * afterwards the counters above and the tables' counts are exact. */
void sd__tree_settle(const sd_tree_t *t);

/* Parse and validate the bytes of a dump (path is only used in messages). For sd_tree_load and for
 * tests that damage dumps in memory. */
sd_status_t sd__tree_load_bytes(const unsigned char *data, size_t size, const char *path,
                                const sd_tree_params_t *p, sd_tree_t **out, char *err,
                                size_t errlen);

#endif
