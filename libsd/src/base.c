/* base.c: status strings, the default allocator, version and dimension queries. */
#include "sd/sd_base.h"

#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>

#include "internal.h"

/* The dimension guard's target (sd_api.h): only a library of this SD_DIM defines it. */
const int SD__ABI_TAG(SD_DIM) = SD_DIM;

const char *
sd_status_string(sd_status_t status)
{
  switch (status) {
  case SD_OK: return "ok";
  case SD_ERR_INVALID_ARGUMENT: return "invalid argument";
  case SD_ERR_OUT_OF_MEMORY: return "out of memory";
  case SD_ERR_IO: return "input/output error";
  case SD_ERR_FORMAT: return "bad file format";
  case SD_ERR_LIMIT: return "limit exceeded";
  case SD_ERR_NOT_FOUND: return "not found";
  case SD_ERR_CALLBACK: return "callback failed";
  }
  return "unknown status";
}

static void *
libc_alloc(void *user, size_t size)
{
  (void)user;
  return malloc(size);
}

static void
libc_free(void *user, void *ptr, size_t size)
{
  (void)user;
  (void)size;
  free(ptr);
}

static const sd_allocator_t libc_allocator = {libc_alloc, libc_free, NULL};

const sd_allocator_t *
sd_allocator_default(void)
{
  return &libc_allocator;
}

void *
sd__alloc(const sd_allocator_t *a, size_t size)
{
  return a->alloc(a->user, size ? size : 1);
}

void
sd__free(const sd_allocator_t *a, void *p, size_t size)
{
  if (p)
    a->free(a->user, p, size ? size : 1);
}

sd_status_t
sd__fail(char *err, size_t errlen, sd_status_t st, const char *fmt, ...)
{
  if (err && errlen) {
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(err, errlen, fmt, ap);
    va_end(ap);
  }
  return st;
}

int
sd_dim(void)
{
  return SD_DIM;
}

const char *
sd_version(void)
{
  return SD_VERSION_TEXT;
}

int
sd_version_check(int major, int minor, int patch)
{
  (void)patch;
  if (major != SD_VERSION_MAJOR)
    return 0;
  return SD_VERSION_MAJOR == 0 ? minor == SD_VERSION_MINOR : minor <= SD_VERSION_MINOR;
}
