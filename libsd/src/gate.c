/* gate.c: stripes and the gate (gate.h). */
#include "gate.h"

#include <sched.h>
#include <string.h>
#include <time.h>

#include "internal.h"
#include "params.h"

#define SPINS_BEFORE_YIELD 200

uint64_t
sd__now_ns(void)
{
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (uint64_t)ts.tv_sec * 1000000000u + (uint64_t)ts.tv_nsec;
}

void
sd__relax(unsigned *spins)
{
  if (++*spins < SPINS_BEFORE_YIELD) {
#if defined(__GNUC__) && (defined(__x86_64__) || defined(__i386__))
    __builtin_ia32_pause();
#endif
  } else {
    sched_yield(); /* the thread we wait for may need this core (more threads than cores) */
  }
}

int
sd__gate_init(sd__gate_t *g, const sd_allocator_t *alloc, int timed)
{
  memset(g, 0, sizeof *g);
  g->timed = timed;
  g->block_bytes = SD__STRIPES * sizeof(sd__stripe_slot_t) + 128;
  g->block = sd__alloc(alloc, g->block_bytes);
  if (!g->block)
    return 1;
  memset(g->block, 0, g->block_bytes);
  /* align the stripes to 128 bytes (a line and its prefetched neighbour) */
  uintptr_t at = ((uintptr_t)g->block + 127) & ~(uintptr_t)127;
  for (int i = 0; i < SD__STRIPES; i++)
    g->stripe[i] = &((sd__stripe_slot_t *)at)[i].s;
  if (pthread_mutex_init(&g->wmu, NULL) != 0)
    goto fail_block;
  if (pthread_mutex_init(&g->mu, NULL) != 0)
    goto fail_wmu;
  if (pthread_cond_init(&g->cv, NULL) != 0)
    goto fail_mu;
  return 0;
fail_mu:
  pthread_mutex_destroy(&g->mu);
fail_wmu:
  pthread_mutex_destroy(&g->wmu);
fail_block:
  sd__free(alloc, g->block, g->block_bytes);
  g->block = NULL;
  return 1;
}

void
sd__gate_destroy(sd__gate_t *g, const sd_allocator_t *alloc)
{
  if (!g->block)
    return;
  pthread_cond_destroy(&g->cv);
  pthread_mutex_destroy(&g->mu);
  pthread_mutex_destroy(&g->wmu);
  sd__free(alloc, g->block, g->block_bytes);
  g->block = NULL;
}

sd__stripe_t *
sd__gate_thread_stripe(sd__gate_t *g)
{
  /* pthread_t is opaque: hash its bytes */
  pthread_t self = pthread_self();
  unsigned char b[sizeof self];
  memcpy(b, &self, sizeof self);
  uint64_t h = 0;
  for (size_t i = 0; i < sizeof self; i++)
    h = h * 131 + b[i];
  return g->stripe[sd__mix64(h) % SD__STRIPES];
}

int
sd__gate_take_stripe(sd__gate_t *g)
{
  return (int)(__atomic_fetch_add(&g->next, 1, __ATOMIC_RELAXED) % SD__STRIPES);
}

/* Help with the job the exclusive section offers, once per offer. Returns 1 if it helped. */
static int
help(sd__gate_t *g, uint32_t *round)
{
  /* count ourselves before looking, so that withdraw cannot free the job under us */
  __atomic_fetch_add(&g->helping, 1, __ATOMIC_SEQ_CST);
  sd__job_t *job = __atomic_load_n(&g->job, __ATOMIC_SEQ_CST);
  const uint32_t r = __atomic_load_n(&g->job_round, __ATOMIC_SEQ_CST);
  int helped = 0;
  if (job && r != *round) {
    *round = r;
    job->run(job);
    helped = 1;
  }
  __atomic_fetch_sub(&g->helping, 1, __ATOMIC_SEQ_CST);
  return helped;
}

/* Wait (spinning, then sleeping, helping with the section's work when it offers some) until no
 * exclusive section is wanted. */
static void
wait_writer(sd__gate_t *g)
{
  uint32_t round = 0;
  for (unsigned spins = 0; spins < SPINS_BEFORE_YIELD; spins++) {
    if (!__atomic_load_n(&g->writer, __ATOMIC_SEQ_CST))
      return;
    help(g, &round);
#if defined(__GNUC__) && (defined(__x86_64__) || defined(__i386__))
    __builtin_ia32_pause();
#endif
  }
  /* sections last long (a rehash of millions of slots): sleep; the unlock broadcasts after
   * clearing writer under mu, so the test below cannot miss it, and so does an offer */
  pthread_mutex_lock(&g->mu);
  while (__atomic_load_n(&g->writer, __ATOMIC_SEQ_CST)) {
    if (__atomic_load_n(&g->job, __ATOMIC_SEQ_CST) &&
        __atomic_load_n(&g->job_round, __ATOMIC_SEQ_CST) != round) {
      pthread_mutex_unlock(&g->mu);
      help(g, &round);
      pthread_mutex_lock(&g->mu);
      continue;
    }
    pthread_cond_wait(&g->cv, &g->mu);
  }
  pthread_mutex_unlock(&g->mu);
}

void
sd__gate_offer(sd__gate_t *g, sd__job_t *job)
{
  pthread_mutex_lock(&g->mu);
  __atomic_fetch_add(&g->job_round, 1, __ATOMIC_SEQ_CST);
  __atomic_store_n(&g->job, job, __ATOMIC_SEQ_CST);
  pthread_cond_broadcast(&g->cv);
  pthread_mutex_unlock(&g->mu);
}

void
sd__gate_withdraw(sd__gate_t *g)
{
  __atomic_store_n(&g->job, NULL, __ATOMIC_SEQ_CST);
  for (unsigned spins = 0; __atomic_load_n(&g->helping, __ATOMIC_SEQ_CST) != 0;)
    sd__relax(&spins);
}

uint64_t
sd__gate_enter(sd__gate_t *g, sd__stripe_t *s)
{
  uint64_t t0 = 0;
  for (int first = 1;; first = 0) {
    /* Dekker with the writer: both sides store, then load the other's word, all seq_cst, so
     * at least one of them sees the other */
    __atomic_fetch_add(&s->readers, 1, __ATOMIC_SEQ_CST);
    if (!__atomic_load_n(&g->writer, __ATOMIC_SEQ_CST))
      break;
    __atomic_fetch_sub(&s->readers, 1, __ATOMIC_SEQ_CST);
    if (first && g->timed)
      t0 = sd__now_ns();
    wait_writer(g);
  }
  if (!g->timed)
    return 0;
  const uint64_t now = sd__now_ns();
  __atomic_fetch_add(&s->lock.shared, 1, __ATOMIC_RELAXED);
  if (t0) {
    __atomic_fetch_add(&s->lock.shared_waits, 1, __ATOMIC_RELAXED);
    __atomic_fetch_add(&s->lock.shared_wait_ns, now - t0, __ATOMIC_RELAXED);
  }
  return now;
}

void
sd__gate_leave(sd__gate_t *g, sd__stripe_t *s, uint64_t entered)
{
  if (g->timed && entered)
    __atomic_fetch_add(&s->lock.work_ns, sd__now_ns() - entered, __ATOMIC_RELAXED);
  __atomic_fetch_sub(&s->readers, 1, __ATOMIC_RELEASE);
}

void
sd__gate_lock(sd__gate_t *g, sd__stripe_t *s)
{
  const uint64_t t0 = g->timed ? sd__now_ns() : 0;
  /* another exclusive section first: help it like a reader would (its growth may well be the
   * one this caller wants) */
  if (__atomic_load_n(&g->writer, __ATOMIC_SEQ_CST))
    wait_writer(g);
  pthread_mutex_lock(&g->wmu);
  __atomic_store_n(&g->writer, 1, __ATOMIC_SEQ_CST);
  for (int i = 0; i < SD__STRIPES; i++)
    for (unsigned spins = 0; __atomic_load_n(&g->stripe[i]->readers, __ATOMIC_SEQ_CST) != 0;)
      sd__relax(&spins);
  if (g->timed) {
    g->locked_at = sd__now_ns();
    __atomic_fetch_add(&s->lock.exclusive, 1, __ATOMIC_RELAXED);
    __atomic_fetch_add(&s->lock.exclusive_wait_ns, g->locked_at - t0, __ATOMIC_RELAXED);
  }
}

void
sd__gate_unlock(sd__gate_t *g, sd__stripe_t *s)
{
  if (g->timed)
    __atomic_fetch_add(&s->lock.exclusive_hold_ns, sd__now_ns() - g->locked_at, __ATOMIC_RELAXED);
  pthread_mutex_lock(&g->mu);
  __atomic_store_n(&g->writer, 0, __ATOMIC_SEQ_CST);
  pthread_cond_broadcast(&g->cv);
  pthread_mutex_unlock(&g->mu);
  pthread_mutex_unlock(&g->wmu);
}

/* ---- threads inside the sampling callback ------------------------------------------------- */

static void
samplers_lock(sd__stripe_t *s)
{
  unsigned spins = 0;
  while (__atomic_exchange_n(&s->samplers_busy, 1u, __ATOMIC_ACQUIRE))
    sd__relax(&spins);
}

static void
samplers_unlock(sd__stripe_t *s)
{
  __atomic_store_n(&s->samplers_busy, 0u, __ATOMIC_RELEASE);
}

void
sd__gate_sampling_begin(sd__gate_t *g, struct sd__sampler *me)
{
  sd__stripe_t *s = sd__gate_thread_stripe(g);
  samplers_lock(s);
  sd__samplers_push(&s->samplers, me);
  __atomic_fetch_add(&s->sampling, 1u, __ATOMIC_RELAXED);
  samplers_unlock(s);
}

void
sd__gate_sampling_end(sd__gate_t *g, struct sd__sampler *me)
{
  sd__stripe_t *s = sd__gate_thread_stripe(g); /* the same thread: the same stripe */
  samplers_lock(s);
  sd__samplers_pop(&s->samplers, me);
  __atomic_fetch_sub(&s->sampling, 1u, __ATOMIC_RELAXED);
  samplers_unlock(s);
}

int
sd__gate_sampling_self(sd__gate_t *g)
{
  sd__stripe_t *s = sd__gate_thread_stripe(g);
  /* the calling thread's own begin is visible to it whatever the order: a zero here means it is
   * not sampling (other threads' records do not matter) */
  if (!__atomic_load_n(&s->sampling, __ATOMIC_RELAXED))
    return 0;
  samplers_lock(s);
  const int self = sd__samplers_has_self(s->samplers);
  samplers_unlock(s);
  return self;
}
