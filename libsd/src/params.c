/* params.c: the parts of sd_tree_params_t handling the sd-tree and the kd-tree share (params.h). */
#define _GNU_SOURCE 1 /* pthread_rwlockattr_setkind_np, where glibc has it */
#include "params.h"

#include <math.h>
#include <time.h>

#include "internal.h"

sd_status_t
sd__params_check(const sd_tree_params_t *p, int depth_limit, char *err, size_t errlen)
{
  if (p->channels < 1 || p->channels > SD_MAX_CHANNELS)
    return sd__fail(err, errlen, SD_ERR_INVALID_ARGUMENT, "channels must be 1..%d, not %d",
                    SD_MAX_CHANNELS, p->channels);
  if (!(p->threshold >= 0.0) || !isfinite(p->threshold))
    return sd__fail(err, errlen, SD_ERR_INVALID_ARGUMENT, "threshold must be >= 0");
  if (p->min_depth < 0 || p->min_depth > depth_limit)
    return sd__fail(err, errlen, SD_ERR_INVALID_ARGUMENT, "minimum depth must be 0..%d, not %d",
                    depth_limit, p->min_depth);
  if (p->max_depth < 0 || p->max_depth > depth_limit)
    return sd__fail(err, errlen, SD_ERR_INVALID_ARGUMENT, "depth constraint must be 0..%d, not %d",
                    depth_limit, p->max_depth);
  if (p->distance < SD_DISTANCE_MAX || p->distance > SD_DISTANCE_SUM)
    return sd__fail(err, errlen, SD_ERR_INVALID_ARGUMENT, "unknown distance %d", (int)p->distance);
  if (!(p->parent_factor >= 0.0) || !isfinite(p->parent_factor))
    return sd__fail(err, errlen, SD_ERR_INVALID_ARGUMENT, "parent factor must be finite and >= 0");
  if (!(p->spread_factor >= 0.0) || !isfinite(p->spread_factor))
    return sd__fail(err, errlen, SD_ERR_INVALID_ARGUMENT, "spread factor must be finite and >= 0");
  if (!(p->min_cell >= 0.0))
    return sd__fail(err, errlen, SD_ERR_INVALID_ARGUMENT, "minimum cell size must be >= 0");
  for (int j = 0; j < SD_DIM; j++) {
    if (!(p->domain_hi[j] > p->domain_lo[j]) || !isfinite(p->domain_hi[j] - p->domain_lo[j]))
      return sd__fail(err, errlen, SD_ERR_INVALID_ARGUMENT, "empty or infinite domain on axis %d",
                      j);
    /* a width below about 1e-304 has no finite lattice scale (SD_N / width overflows) */
    if (!isfinite((double)SD_N / (p->domain_hi[j] - p->domain_lo[j])))
      return sd__fail(err, errlen, SD_ERR_INVALID_ARGUMENT, "domain too narrow on axis %d (%g)", j,
                      p->domain_hi[j] - p->domain_lo[j]);
  }
  if (p->alloc && (!p->alloc->alloc || !p->alloc->free))
    return sd__fail(err, errlen, SD_ERR_INVALID_ARGUMENT,
                    "the allocator lacks its alloc or free function");
  for (int c = 0; c < p->channels; c++)
    if (!(p->weights[c] >= 0.0f) || !isfinite(p->weights[c]))
      return sd__fail(err, errlen, SD_ERR_INVALID_ARGUMENT, "weight %d must be finite and >= 0", c);
  return SD_OK;
}

double
sd__params_distance(const sd_tree_params_t *p, const float *a, const float *b)
{
  if (p->distance_fn)
    return p->distance_fn(p->distance_user, a, b, p->channels);
  double acc = 0.0;
  for (int c = 0; c < p->channels; c++) {
    const double d = fabs((double)a[c] - (double)b[c]), w = (double)p->weights[c];
    if (p->distance == SD_DISTANCE_MAX)
      acc = w * d > acc ? w * d : acc;
    else
      acc += p->distance == SD_DISTANCE_EUCLIDEAN ? w * d * d : w * d;
  }
  return p->distance == SD_DISTANCE_EUCLIDEAN ? sqrt(acc) : acc;
}

void
sd__params_scale(const sd_tree_params_t *p, double scale[SD_DIM])
{
  for (int j = 0; j < SD_DIM; j++)
    scale[j] = (double)SD_N / (p->domain_hi[j] - p->domain_lo[j]);
}

void
sd__lattice_to_domain(const sd_tree_params_t *p, const double scale[SD_DIM], const double q[SD_DIM],
                      double x[SD_DIM])
{
  for (int j = 0; j < SD_DIM; j++)
    x[j] = p->domain_lo[j] + q[j] / scale[j];
}

void
sd__domain_to_lattice(const sd_tree_params_t *p, const double scale[SD_DIM], const double x[SD_DIM],
                      double q[SD_DIM])
{
  for (int j = 0; j < SD_DIM; j++) {
    const double v = (x[j] - p->domain_lo[j]) * scale[j];
    q[j] = v < 0.0 ? 0.0 : v > (double)SD_N ? (double)SD_N : v;
  }
}

int
sd__params_sample(const sd_tree_params_t *p, const double x[SD_DIM], float *out)
{
  if (!p->sample || p->sample(p->sample_user, x, out) != 0)
    return 1;
  for (int c = 0; c < p->channels; c++)
    if (!isfinite(out[c]))
      return 1;
  return 0;
}

int
sd__rwlock_init(pthread_rwlock_t *lock)
{
  pthread_rwlockattr_t la;
  if (pthread_rwlockattr_init(&la) != 0)
    return 1;
#ifdef PTHREAD_RWLOCK_PREFER_WRITER_NONRECURSIVE_NP
  pthread_rwlockattr_setkind_np(&la, PTHREAD_RWLOCK_PREFER_WRITER_NONRECURSIVE_NP);
#endif
  const int r = pthread_rwlock_init(lock, &la);
  pthread_rwlockattr_destroy(&la);
  return r != 0;
}

#define SPIN_TRIES 2000

static void
cpu_relax(void)
{
#if defined(__GNUC__) && (defined(__x86_64__) || defined(__i386__))
  __builtin_ia32_pause();
#endif
}

void
sd__rwlock_wrlock(pthread_rwlock_t *lock)
{
  for (int i = 0; i < SPIN_TRIES; i++) {
    if (pthread_rwlock_trywrlock(lock) == 0)
      return;
    cpu_relax();
  }
  pthread_rwlock_wrlock(lock);
}

void
sd__rwlock_rdlock(pthread_rwlock_t *lock)
{
  for (int i = 0; i < SPIN_TRIES; i++) {
    if (pthread_rwlock_tryrdlock(lock) == 0)
      return;
    cpu_relax();
  }
  pthread_rwlock_rdlock(lock);
}

void
sd__samplers_push(sd__sampler_t **head, sd__sampler_t *me)
{
  me->self = pthread_self();
  me->next = *head;
  *head = me;
}

void
sd__samplers_pop(sd__sampler_t **head, sd__sampler_t *me)
{
  for (sd__sampler_t **q = head; *q; q = &(*q)->next)
    if (*q == me) {
      *q = me->next;
      return;
    }
}

int
sd__samplers_has_self(const sd__sampler_t *head)
{
  const pthread_t self = pthread_self();
  for (; head; head = head->next)
    if (pthread_equal(head->self, self))
      return 1;
  return 0;
}

int
sd__waiters_init(sd__waiters_t *w)
{
  w->gen = 0;
  w->sleepers = 0;
  if (pthread_mutex_init(&w->mu, NULL) != 0)
    return 1;
  if (pthread_cond_init(&w->cv, NULL) != 0) {
    pthread_mutex_destroy(&w->mu);
    return 1;
  }
  return 0;
}

void
sd__waiters_destroy(sd__waiters_t *w)
{
  pthread_cond_destroy(&w->cv);
  pthread_mutex_destroy(&w->mu);
}

uint64_t
sd__waiters_gen(sd__waiters_t *w)
{
  pthread_mutex_lock(&w->mu);
  const uint64_t g = __atomic_load_n(&w->gen, __ATOMIC_SEQ_CST);
  pthread_mutex_unlock(&w->mu);
  return g;
}

void
sd__waiters_wake(sd__waiters_t *w)
{
  pthread_mutex_lock(&w->mu);
  __atomic_fetch_add(&w->gen, 1, __ATOMIC_SEQ_CST);
  pthread_cond_broadcast(&w->cv);
  pthread_mutex_unlock(&w->mu);
}

void
sd__waiters_sleep(sd__waiters_t *w, uint64_t gen)
{
  pthread_mutex_lock(&w->mu);
  if (__atomic_load_n(&w->gen, __ATOMIC_SEQ_CST) == gen) {
    struct timespec ts;
    clock_gettime(CLOCK_REALTIME, &ts);
    ts.tv_nsec += 2000000;
    if (ts.tv_nsec >= 1000000000L) {
      ts.tv_sec++;
      ts.tv_nsec -= 1000000000L;
    }
    pthread_cond_timedwait(&w->cv, &w->mu, &ts);
  }
  pthread_mutex_unlock(&w->mu);
}

uint64_t
sd__waiters_prepare(sd__waiters_t *w)
{
  __atomic_fetch_add(&w->sleepers, 1, __ATOMIC_SEQ_CST);
  return __atomic_load_n(&w->gen, __ATOMIC_SEQ_CST);
}

void
sd__waiters_finish(sd__waiters_t *w, uint64_t gen, int sleep)
{
  if (sleep)
    sd__waiters_sleep(w, gen);
  __atomic_fetch_sub(&w->sleepers, 1, __ATOMIC_SEQ_CST);
}

void
sd__waiters_wake_sleepers(sd__waiters_t *w)
{
  if (__atomic_load_n(&w->sleepers, __ATOMIC_SEQ_CST))
    sd__waiters_wake(w);
}
