/* fileio.c: atomic file writes and whole-file reads (see fileio.h). */
#include "fileio.h"

#include <errno.h>
#include <fcntl.h>
#include <pthread.h>
#include <signal.h>
#include <stdarg.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/types.h>
#include <unistd.h>

void
sdr_set_err(char *err, size_t errlen, const char *fmt, ...)
{
  va_list ap;
  if (err == NULL || errlen == 0)
    return;
  va_start(ap, fmt);
  vsnprintf(err, errlen, fmt, ap);
  va_end(ap);
}

int
sdr_name_lookup(const char *const *names, size_t n, const char *name)
{
  size_t i;
  for (i = 0; i < n; i++)
    if (strcmp(name, names[i]) == 0)
      return (int)i;
  return -1;
}

/* strerror, with the one case users meet at a pipe spelt out. */
static const char *
io_reason(int e)
{
  if (e == EPIPE)
    return "broken pipe (the reading end was closed)";
  return strerror(e);
}

static const char *
display_name(const char *name)
{
  return name != NULL ? name : "<stdout>";
}

int
sdr_stream_write(FILE *fp, const char *name, const void *data, size_t n, char *err,
                 size_t errlen)
{
  size_t done;
  errno = 0;
  done = fwrite(data, 1, n, fp);
  if (done != n || fflush(fp) != 0 || ferror(fp)) {
    int e = errno ? errno : EIO;
    sdr_set_err(err, errlen, "%s: write failed: %s", display_name(name), io_reason(e));
    return -1;
  }
  return 0;
}

/* Split path into its directory ("." when there is none) for messages and the temporary. */
static char *
dir_of(const char *path)
{
  const char *slash = strrchr(path, '/');
  size_t n;
  char *d;
  if (slash == NULL)
    return strdup(".");
  n = slash == path ? 1 : (size_t)(slash - path);
  d = malloc(n + 1);
  if (d != NULL) {
    memcpy(d, path, n);
    d[n] = '\0';
  }
  return d;
}

/* Create a new file beside path, named ".<base>.tmp-<pid>-<k>", exclusively, mode 0666 less the
 * umask (so the result has the permissions a plain fopen would give). */
static int
open_temp_beside(const char *path, char **tmp_out, char *err, size_t errlen)
{
  const char *slash = strrchr(path, '/');
  const char *base = slash != NULL ? slash + 1 : path;
  size_t dirlen = (size_t)(base - path), len;
  char *tmp;
  int k;

  *tmp_out = NULL;
  if (*base == '\0') {
    sdr_set_err(err, errlen, "%s: is a directory, not a file name", path);
    return -1;
  }
  len = dirlen + strlen(base) + 64;
  tmp = malloc(len);
  if (tmp == NULL) {
    sdr_set_err(err, errlen, "%s: out of memory", path);
    return -1;
  }
  for (k = 0; k < 100; k++) {
    int fd;
    snprintf(tmp, len, "%.*s.%s.tmp-%ld-%d", (int)dirlen, path, base, (long)getpid(), k);
    fd = open(tmp, O_WRONLY | O_CREAT | O_EXCL, 0666);
    if (fd >= 0) {
      *tmp_out = tmp;
      return fd;
    }
    if (errno != EEXIST) {
      int e = errno;
      char *dir = dir_of(path);
      sdr_set_err(err, errlen, "%s: cannot create a file in directory '%s': %s", path,
              dir != NULL ? dir : "?", strerror(e));
      free(dir);
      free(tmp);
      return -1;
    }
  }
  sdr_set_err(err, errlen, "%s: cannot find an unused temporary file name", path);
  free(tmp);
  return -1;
}

static int
write_all_fd(int fd, const unsigned char *p, size_t n)
{
  while (n > 0) {
    ssize_t k = write(fd, p, n);
    if (k < 0) {
      if (errno == EINTR)
        continue;
      return -1;
    }
    p += k;
    n -= (size_t)k;
  }
  return 0;
}

/* The target exists and is a device or a FIFO: it cannot be replaced by a rename (and as root
 * that would replace e.g. a device node), and such targets hold no partial file afterwards. */
static int
write_special(const char *path, const void *data, size_t n, char *err, size_t errlen)
{
  int fd = open(path, O_WRONLY), e;
  if (fd < 0) {
    sdr_set_err(err, errlen, "%s: cannot open: %s", path, strerror(errno));
    return -1;
  }
  if (write_all_fd(fd, data, n) != 0) {
    e = errno;
    close(fd);
    sdr_set_err(err, errlen, "%s: write failed: %s", path, io_reason(e));
    return -1;
  }
  if (close(fd) != 0) {
    sdr_set_err(err, errlen, "%s: write failed: %s", path, io_reason(errno));
    return -1;
  }
  return 0;
}

/* Temporary file, write, sync, rename; the temporary is removed on failure. */
static int
write_via_temp(const char *path, const void *data, size_t n, char *err, size_t errlen)
{
  char *tmp = NULL;
  int fd, e;
  const char *step;

  fd = open_temp_beside(path, &tmp, err, errlen);
  if (fd < 0)
    return -1;
  step = "write failed";
  if (write_all_fd(fd, data, n) != 0)
    goto fail;
  /* fsync before rename: after a crash the name then holds the old or the new file, never an
   * empty one. EINVAL: the file system cannot sync (nothing to wait for). */
  step = "sync failed";
  if (fsync(fd) != 0 && errno != EINVAL)
    goto fail;
  step = "close failed";
  if (close(fd) != 0) {
    fd = -1;
    goto fail;
  }
  fd = -1;
  step = "cannot rename the temporary file into place";
  if (rename(tmp, path) != 0)
    goto fail;
  free(tmp);
  return 0;

fail:
  e = errno;
  if (fd >= 0)
    close(fd);
  unlink(tmp);
  sdr_set_err(err, errlen, "%s: %s: %s", path, step, io_reason(e));
  free(tmp);
  return -1;
}

int
sdr_file_write_atomic(const char *path, const void *data, size_t n, char *err, size_t errlen)
{
  struct stat st;
  sigset_t block, old;
  int rc, masked;

  if (strcmp(path, "-") == 0)
    return sdr_stream_write(stdout, "<stdout>", data, n, err, errlen);
  if (stat(path, &st) == 0) {
    if (S_ISDIR(st.st_mode)) {
      sdr_set_err(err, errlen, "%s: is a directory", path);
      return -1;
    }
    if (!S_ISREG(st.st_mode))
      return write_special(path, data, n, err, errlen);
  }
  /* Ctrl-C (or a kill) between creating the temporary and renaming it would leave the
   * temporary behind: hold those signals off for that short window (a local write; pipes and
   * FIFOs, which may block, are not covered) and let them act right after. The calling
   * thread's mask is restored as it was. */
  sigemptyset(&block);
  sigaddset(&block, SIGINT);
  sigaddset(&block, SIGTERM);
  sigaddset(&block, SIGHUP);
  sigaddset(&block, SIGQUIT);
  masked = pthread_sigmask(SIG_BLOCK, &block, &old) == 0;
  rc = write_via_temp(path, data, n, err, errlen);
  if (masked)
    pthread_sigmask(SIG_SETMASK, &old, NULL);
  return rc;
}

int
sdr_file_check_writable(const char *path, char *err, size_t errlen)
{
  struct stat st;
  char *tmp = NULL;
  int fd;
  if (strcmp(path, "-") == 0)
    return 0;
  if (stat(path, &st) == 0) {
    if (S_ISDIR(st.st_mode)) {
      sdr_set_err(err, errlen, "%s: is a directory", path);
      return -1;
    }
    if (!S_ISREG(st.st_mode)) {
      /* a FIFO or device: not opened here, since closing a FIFO's only writer would hand its
       * reader an end of file before the image came */
      if (access(path, W_OK) != 0) {
        sdr_set_err(err, errlen, "%s: cannot write: %s", path, strerror(errno));
        return -1;
      }
      return 0;
    }
  }
  fd = open_temp_beside(path, &tmp, err, errlen);
  if (fd < 0)
    return -1;
  close(fd);
  unlink(tmp);
  free(tmp);
  return 0;
}
int
sdr_file_read_all(const char *path, size_t max, unsigned char **data, size_t *n, char *err,
                  size_t errlen)
{
  FILE *fp;
  int is_stdin = strcmp(path, "-") == 0;
  unsigned char *buf = NULL;
  size_t size = 0, cap = 0;
  *data = NULL;
  *n = 0;
  fp = is_stdin ? stdin : fopen(path, "rb");
  if (fp == NULL) {
    sdr_set_err(err, errlen, "%s: cannot open: %s", path, strerror(errno));
    return -1;
  }
  for (;;) {
    size_t k;
    if (size == cap) {
      size_t nc = cap ? cap + cap / 2 : 65536;
      unsigned char *nb;
      if (cap > max) {
        sdr_set_err(err, errlen, "%s: too large (more than %zu bytes)", path, max);
        goto fail;
      }
      nb = realloc(buf, nc);
      if (nb == NULL) {
        sdr_set_err(err, errlen, "%s: out of memory", path);
        goto fail;
      }
      buf = nb, cap = nc;
    }
    k = fread(buf + size, 1, cap - size, fp);
    size += k;
    if (k == 0) {
      if (ferror(fp)) {
        sdr_set_err(err, errlen, "%s: read failed: %s", path, strerror(errno ? errno : EIO));
        goto fail;
      }
      break;
    }
  }
  if (size > max) {
    sdr_set_err(err, errlen, "%s: too large (more than %zu bytes)", path, max);
    goto fail;
  }
  if (!is_stdin)
    fclose(fp);
  *data = buf;
  *n = size;
  return 0;
fail:
  if (!is_stdin)
    fclose(fp);
  free(buf);
  return -1;
}
