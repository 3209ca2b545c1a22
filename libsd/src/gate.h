/* gate.h: how the threads that query one sd-tree share it (internal).
 *
 * Stripes: per-thread state kept in one of SD__STRIPES cache-line-aligned blocks, so that what
 * every query touches (its counters, the clock, the reservation of table slots, the gate's reader
 * count) is not one cache line that every core writes. A cursor takes a stripe of its own when it
 * first meets a tree; other calls use the stripe their thread's id hashes to. Two threads on one
 * stripe are correct, only slower.
 *
 * The gate: a reader-writer lock whose readers each count on their own stripe. Queries hold it
 * shared for their structural work (never while sampling); an exclusive section (a table growing,
 * a prune) waits until every stripe's count is zero and keeps new readers out. Readers thus cost
 * one atomic increment and decrement of a line they own, and never wait for each other.
 */
#ifndef SD_GATE_H
#define SD_GATE_H

#include <pthread.h>

#include "sd/sd_tree.h"

#define SD__STRIPES 64

typedef struct sd__stripe {
  uint64_t readers; /* shared sections open on this stripe */
  /* table slots this stripe may claim without asking the tree (tree_bisect.c, sd__tree_reserve) */
  int64_t room_nodes, room_verts;
  uint64_t made_nodes, made_verts; /* slots claimed and not yet added to the tables' counts */
  /* counters, summed by sd_tree_stats */
  uint64_t queries, interpolated, depth_answers, hanging_answers, cursor_hits;
  uint64_t samples, vertex_samples, bisections;
  uint32_t tick, base; /* the LRU clock: base is this stripe's block of 64 ticks */
  sd_tree_lock_stats_t lock;
  /* the threads whose id hashes here that are inside the sampling callback now (records on
   * their stacks, pushed and popped under samplers_busy, a spin flag), and how many (atomic:
   * a query reads it first, without the flag) */
  uint32_t sampling, samplers_busy;
  struct sd__sampler *samplers;
} sd__stripe_t;

typedef struct {
  sd__stripe_t s;
  unsigned char pad[(sizeof(sd__stripe_t) + 127) / 128 * 128 - sizeof(sd__stripe_t) + 1];
} sd__stripe_slot_t;

/* Work an exclusive section shares with the threads waiting for it (a rehash, in chunks): run
 * takes chunks until there are none left and returns. */
typedef struct sd__job {
  void (*run)(struct sd__job *job);
} sd__job_t;

typedef struct sd__gate {
  uint32_t writer;     /* an exclusive section is wanted or running */
  sd__job_t *job;      /* work offered by the exclusive section, or NULL (atomic) */
  uint32_t job_round;  /* bumped at each offer, so a helper takes part once (atomic) */
  uint32_t helping;    /* threads between looking for a job and leaving it (atomic) */
  int timed;           /* record lock timings (the tree's lock_stats) */
  pthread_mutex_t wmu; /* one exclusive section at a time */
  pthread_mutex_t mu;  /* readers sleep on cv while an exclusive section runs */
  pthread_cond_t cv;
  uint32_t next;      /* the stripe the next cursor takes */
  uint64_t locked_at; /* when the running exclusive section began (timed) */
  void *block;        /* the allocation holding the stripes */
  size_t block_bytes;
  sd__stripe_t *stripe[SD__STRIPES];
} sd__gate_t;

/* 0 on success (the stripes come from alloc). */
int sd__gate_init(sd__gate_t *g, const sd_allocator_t *alloc, int timed);
void sd__gate_destroy(sd__gate_t *g, const sd_allocator_t *alloc);

/* The stripe of the calling thread. */
sd__stripe_t *sd__gate_thread_stripe(sd__gate_t *g);
/* A stripe for a new cursor (round robin, so up to SD__STRIPES cursors have one each). */
int sd__gate_take_stripe(sd__gate_t *g);

/* Monotonic nanoseconds, for the lock timings. */
uint64_t sd__now_ns(void);

/* Shared: returns the time of entry when timed (for sd__gate_leave's work time), else 0. */
uint64_t sd__gate_enter(sd__gate_t *g, sd__stripe_t *s);
void sd__gate_leave(sd__gate_t *g, sd__stripe_t *s, uint64_t entered);
/* Exclusive: every thread out of its shared section, none let in until sd__gate_unlock. The
 * caller must not hold the gate shared (it would wait for itself). */
void sd__gate_lock(sd__gate_t *g, sd__stripe_t *s);
void sd__gate_unlock(sd__gate_t *g, sd__stripe_t *s);

/* In an exclusive section: let the threads waiting at the gate run job too (and wake those
 * asleep); withdraw waits until none is inside job->run any more. The holder runs it itself as
 * well, and knows from the job's own counts when all of it is done. */
void sd__gate_offer(sd__gate_t *g, sd__job_t *job);
void sd__gate_withdraw(sd__gate_t *g);

/* The calling thread enters (me: its record, on its stack) or leaves the sampling callback. */
void sd__gate_sampling_begin(sd__gate_t *g, struct sd__sampler *me);
void sd__gate_sampling_end(sd__gate_t *g, struct sd__sampler *me);
/* 1 when the calling thread is inside the sampling callback (between begin and end): a query
 * from there is re-entry. One load of the thread's stripe when no thread hashing there samples. */
int sd__gate_sampling_self(sd__gate_t *g);

/* Spin, then yield, while waiting for another thread: *spins counts the calls. */
void sd__relax(unsigned *spins);

#endif
