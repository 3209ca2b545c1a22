/* verts.c: the vertex table (sample cache), keyed by packed lattice coordinates. */
#include "sd/sd_verts.h"

#include <string.h>

#include "internal.h"
#include "stores.h"

struct sd_verts {
  sd__table_t tab;
  int channels;
};

sd_key_t
sd_vertex_key(const sd_coord_t x[SD_DIM])
{
  sd_key_t k = 0;
  for (int j = 0; j < SD_DIM; j++)
    k |= (sd_key_t)(uint16_t)x[j] << (16 * j);
  return k;
}

void
sd_vertex_from_key(sd_key_t key, sd_coord_t x[SD_DIM])
{
  for (int j = 0; j < SD_DIM; j++)
    x[j] = (sd_coord_t)((key >> (16 * j)) & 0xffff);
}

sd_status_t
sd_verts_new(int channels, size_t capacity, const sd_allocator_t *alloc, sd_verts_t **out)
{
  if (!out)
    return SD_ERR_INVALID_ARGUMENT;
  *out = NULL;
  if (channels < 1 || channels > SD_MAX_CHANNELS || (alloc && (!alloc->alloc || !alloc->free)))
    return SD_ERR_INVALID_ARGUMENT;
  const sd_allocator_t *a = alloc ? alloc : sd_allocator_default();
  sd_verts_t *t = sd__alloc(a, sizeof *t);
  if (!t)
    return SD_ERR_OUT_OF_MEMORY;
  t->channels = channels;
  /* key + channels floats, padded to 8 bytes so every key is aligned */
  size_t stride = (sizeof(sd_key_t) + sizeof(float) * (size_t)channels + 7) & ~(size_t)7;
  sd_status_t st = sd__table_init(&t->tab, stride, capacity, a);
  if (st != SD_OK) {
    sd__free(a, t, sizeof *t);
    return st;
  }
  *out = t;
  return SD_OK;
}

void
sd_verts_destroy(sd_verts_t *t)
{
  if (!t)
    return;
  sd_allocator_t a = t->tab.alloc;
  sd__table_free(&t->tab);
  sd__free(&a, t, sizeof *t);
}

int
sd_verts_channels(const sd_verts_t *t)
{
  if (!t)
    return 0;
  return t->channels;
}

size_t
sd_verts_count(const sd_verts_t *t)
{
  if (!t)
    return 0;
  return t->tab.count;
}

size_t
sd_verts_bytes(const sd_verts_t *t)
{
  if (!t)
    return 0;
  return sizeof *t + sd__table_bytes(&t->tab);
}

float *
sd_verts_find(const sd_verts_t *t, sd_key_t key)
{
  if (!t || key == SD_KEY_NONE)
    return NULL;
  unsigned char *p = sd__table_find(&t->tab, key);
  return p ? (float *)(p + sizeof(sd_key_t)) : NULL;
}

sd_status_t
sd_verts_insert(sd_verts_t *t, sd_key_t key, float **values, int *created)
{
  void *slot;
  if (!t || !values || key == SD_KEY_NONE)
    return SD_ERR_INVALID_ARGUMENT;
  sd_status_t st = sd__table_insert(&t->tab, key, &slot, created);
  if (st == SD_OK)
    *values = (float *)((unsigned char *)slot + sizeof(sd_key_t));
  return st;
}

int
sd_verts_remove(sd_verts_t *t, sd_key_t key)
{
  if (!t || key == SD_KEY_NONE)
    return 0;
  return sd__table_remove(&t->tab, key);
}

sd_status_t
sd_verts_reserve(sd_verts_t *t, size_t extra)
{
  if (!t)
    return SD_ERR_INVALID_ARGUMENT;
  return sd__table_reserve(&t->tab, extra);
}

float *
sd_verts_next(const sd_verts_t *t, size_t *cursor, sd_key_t *key)
{
  if (!t || !cursor)
    return NULL;
  unsigned char *p = sd__table_next(&t->tab, cursor);
  if (!p)
    return NULL;
  if (key)
    memcpy(key, p, sizeof *key);
  return (float *)(p + sizeof(sd_key_t));
}

sd_status_t
sd_verts_interpolate(const sd_verts_t *t, const sd_simplex_t *s, const double lambda[SD_CORNERS],
                     double *out)
{
  sd_coord_t v[SD_CORNERS][SD_DIM];
  sd_key_t keys[SD_CORNERS];
  if (!t || !s || !lambda || !out || !sd_simplex_is_valid(s))
    return SD_ERR_INVALID_ARGUMENT;
  sd_simplex_vertices(s, v);
  for (int i = 0; i < SD_CORNERS; i++) {
    keys[i] = sd_vertex_key(v[i]);
    sd__table_prefetch(&t->tab, keys[i]); /* the 5 cache misses together */
  }
  const int K = t->channels;
  for (int c = 0; c < K; c++)
    out[c] = 0.0;
  for (int i = 0; i < SD_CORNERS; i++) {
    const float *f = sd_verts_find(t, keys[i]);
    if (!f)
      return SD_ERR_NOT_FOUND;
    for (int c = 0; c < K; c++)
      out[c] += lambda[i] * (double)f[c];
  }
  return SD_OK;
}

sd__table_t *
sd__verts_table(sd_verts_t *t)
{
  return &t->tab;
}

const sd__table_t *
sd__verts_ctable(const sd_verts_t *t)
{
  return &t->tab;
}
