/* params.h: what the sd-tree and the kd-tree share about sd_tree_params_t (not installed):
 * validation of the common fields, the distance between two values, the affine map between the
 * lattice and the domain box, sampling with the finite check, the writer-preferring lock and
 * the wait for another thread's samples. */
#ifndef SD_PARAMS_H
#define SD_PARAMS_H

#include <pthread.h>

#include "sd/sd_tree.h"

/* Check the fields both trees read: channels, threshold, min_depth and max_depth against
 * depth_limit, distance, min_cell, domain (finite, non-empty, and wide enough for a finite
 * lattice scale), weights, an allocator with both functions (not the callback: a loaded sd-tree
 * may have none). SD_OK, or SD_ERR_INVALID_ARGUMENT with a message. */
sd_status_t sd__params_check(const sd_tree_params_t *p, int depth_limit, char *err, size_t errlen);

/* The distance d between two values: p's kind and weights over p->channels. */
double sd__params_distance(const sd_tree_params_t *p, const float *a, const float *b);

/* Lattice units per domain unit on each axis (p's domain must be valid). */
void sd__params_scale(const sd_tree_params_t *p, double scale[SD_DIM]);

/* Domain point of lattice point q, and back (clamped into [0, SD_N]). */
void sd__lattice_to_domain(const sd_tree_params_t *p, const double scale[SD_DIM],
                           const double q[SD_DIM], double x[SD_DIM]);
void sd__domain_to_lattice(const sd_tree_params_t *p, const double scale[SD_DIM],
                           const double x[SD_DIM], double q[SD_DIM]);

/* Call p's sampling callback at domain point x; 0 on success, 1 when it failed, returned a
 * non-finite value or there is no callback. */
int sd__params_sample(const sd_tree_params_t *p, const double x[SD_DIM], float *out);

/* Initialise a reader-writer lock that prefers writers where glibc allows it (its default
 * prefers readers: a stream of read-locked queries would starve a refining thread). 0 on
 * success. */
int sd__rwlock_init(pthread_rwlock_t *lock);

/* Take the lock for writing or reading, spinning a while before blocking: holds are a few
 * microseconds, and sleeping in the kernel and being woken costs more than that. */
void sd__rwlock_wrlock(pthread_rwlock_t *lock);
void sd__rwlock_rdlock(pthread_rwlock_t *lock);

/* A vertex being sampled by the thread that inserted it: channel 0 holds NaN (samples are
 * finite, sd__params_sample refuses others). */
static inline int
sd__is_pending(const float *v)
{
  return v[0] != v[0];
}

/* Threads waiting for other threads' samples: a generation count bumped (and broadcast) whenever
 * samples are stored or dropped. A waiter reads the generation while it still holds the tree's
 * lock, drops the lock, then sleeps until the generation moves: a store in between is not
 * missed. */
typedef struct {
  pthread_mutex_t mu;
  pthread_cond_t cv;
  uint64_t gen;      /* atomic */
  uint32_t sleepers; /* atomic: threads between sd__waiters_prepare and sd__waiters_finish */
} sd__waiters_t;

/* The threads that are inside a tree's sampling callback right now (with the tree's lock
 * released). A query from inside the callback could wait for ever for the sample its own thread
 * is taking, so it is refused instead. Each record lives on its sampling thread's stack; it is
 * pushed and popped under the tree's write lock and read under either lock. */
typedef struct sd__sampler {
  pthread_t self;
  struct sd__sampler *next;
} sd__sampler_t;

/* Register the calling thread (me: its record) before it drops the lock to sample. */
void sd__samplers_push(sd__sampler_t **head, sd__sampler_t *me);

/* Remove me again (the write lock held again). */
void sd__samplers_pop(sd__sampler_t **head, sd__sampler_t *me);

/* 1 when the calling thread is in the list: it is calling back into the tree from its own
 * sampling callback. O(threads sampling now). */
int sd__samplers_has_self(const sd__sampler_t *head);

/* 0 on success. */
int sd__waiters_init(sd__waiters_t *w);
void sd__waiters_destroy(sd__waiters_t *w);
/* The generation now. */
uint64_t sd__waiters_gen(sd__waiters_t *w);
/* Bump the generation and wake every sleeper. */
void sd__waiters_wake(sd__waiters_t *w);
/* Sleep until the generation differs from gen; the 2 ms timeout only guards a lost wake-up. */
void sd__waiters_sleep(sd__waiters_t *w, uint64_t gen);

/* The lock-free protocol (the sd-tree, where values are published without a common lock):
 * a waiter calls prepare (counts itself a sleeper, returns the generation), looks at the
 * values again with sequentially consistent loads, then calls finish (sleeps if they were still
 * pending and the generation has not moved). A publisher stores its values sequentially
 * consistent, then calls wake_sleepers, which costs one load when nobody sleeps. */
uint64_t sd__waiters_prepare(sd__waiters_t *w);
void sd__waiters_finish(sd__waiters_t *w, uint64_t gen, int sleep);
void sd__waiters_wake_sleepers(sd__waiters_t *w);

#endif
