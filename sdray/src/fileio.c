/* fileio.c: atomic file writes, staged outputs and bounded whole-file reads (see fileio.h). */
#define _XOPEN_SOURCE 700 /* realpath */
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

/* strerror, with the cases users meet at a pipe and under a file size limit spelt out. */
static const char *
io_reason(int e)
{
  if (e == EPIPE)
    return "broken pipe (the reading end was closed)";
  if (e == EFBIG)
    return "File too large (the file size limit, ulimit -f, was reached)";
  return strerror(e);
}

static const char *
display_name(const char *name)
{
  return name != NULL ? name : "<stdout>";
}

const char *
sdr_file_kind(unsigned mode)
{
  const mode_t m = (mode_t)mode;
  return S_ISDIR(m)    ? "a directory"
         : S_ISFIFO(m) ? "a FIFO"
         : S_ISCHR(m)  ? "a character device"
         : S_ISBLK(m)  ? "a block device"
         : S_ISSOCK(m) ? "a socket"
         : S_ISLNK(m)  ? "a symbolic link"
         : S_ISREG(m)  ? "a regular file"
                       : "not a regular file";
}

int
sdr_stream_write(FILE *fp, const char *name, const void *data, size_t n, char *err, size_t errlen)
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

/* ---- where an output goes ----------------------------------------------------------------- */

/* The file to replace for output path: path itself, or for a symbolic link the regular file it
 * leads to (the link stays; the temporary goes beside that file). Anything else is refused and
 * never opened: renaming over a device node (as root) or a FIFO would destroy it, and writing
 * into one would touch something that is not the output. *real: NULL when path itself is the
 * target, else the resolved name (malloc'd). */
static int
output_target(const char *path, char **real, char *err, size_t errlen)
{
  struct stat st;
  *real = NULL;
  if (lstat(path, &st) != 0) {
    if (errno == ENOENT)
      return 0; /* a new file; a missing directory is reported by the temporary's creation */
    sdr_set_err(err, errlen, "%s: cannot write: %s", path, strerror(errno));
    return -1;
  }
  if (S_ISLNK(st.st_mode)) {
    if (stat(path, &st) != 0) {
      sdr_set_err(err, errlen,
                  "%s: a symbolic link to nothing usable (%s): refusing to write "
                  "through it",
                  path, strerror(errno));
      return -1;
    }
    if (!S_ISREG(st.st_mode)) {
      sdr_set_err(err, errlen,
                  "%s: a symbolic link to %s, not a regular file: refusing to write "
                  "through it",
                  path, sdr_file_kind(st.st_mode));
      return -1;
    }
    *real = realpath(path, NULL);
    if (*real == NULL) {
      sdr_set_err(err, errlen, "%s: cannot resolve the symbolic link: %s", path, strerror(errno));
      return -1;
    }
    return 0;
  }
  if (!S_ISREG(st.st_mode)) {
    sdr_set_err(err, errlen, "%s: is %s, not a regular file: refusing to replace it", path,
                sdr_file_kind(st.st_mode));
    return -1;
  }
  return 0;
}

/* Split path into its directory ("." when there is none) for messages. */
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

/* Create a new file beside path, named ".<base>.tmp-<pid>-<k>", exclusively (nothing that exists
 * is opened), mode 0666 less the umask (so the result has the permissions a plain fopen would
 * give). name is the output's name for messages. */
static int
open_temp_beside(const char *path, const char *name, char **tmp_out, char *err, size_t errlen)
{
  const char *slash = strrchr(path, '/');
  const char *base = slash != NULL ? slash + 1 : path;
  size_t dirlen = (size_t)(base - path), len;
  char *tmp;
  int k;

  *tmp_out = NULL;
  if (*base == '\0') {
    sdr_set_err(err, errlen, "%s: is a directory, not a file name", name);
    return -1;
  }
  len = dirlen + strlen(base) + 64;
  tmp = malloc(len);
  if (tmp == NULL) {
    sdr_set_err(err, errlen, "%s: out of memory", name);
    return -1;
  }
  for (k = 0; k < 100; k++) {
    int fd;
    snprintf(tmp, len, "%.*s.%s.tmp-%ld-%d", (int)dirlen, path, base, (long)getpid(), k);
    fd = open(tmp, O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0666);
    if (fd >= 0) {
      *tmp_out = tmp;
      return fd;
    }
    if (errno != EEXIST) {
      int e = errno;
      char *dir = dir_of(path);
      sdr_set_err(err, errlen, "%s: cannot create a file in directory '%s': %s", name,
                  dir != NULL ? dir : "?", strerror(e));
      free(dir);
      free(tmp);
      return -1;
    }
  }
  sdr_set_err(err, errlen, "%s: cannot find an unused temporary file name", name);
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

/* Write a new temporary beside target, synced and closed; *tmp_out names it. The temporary is
 * removed on failure. */
static int
write_temp(const char *target, const char *name, const void *data, size_t n, char **tmp_out,
           char *err, size_t errlen)
{
  char *tmp = NULL;
  int fd, e;
  const char *step;

  fd = open_temp_beside(target, name, &tmp, err, errlen);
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
  *tmp_out = tmp;
  return 0;

fail:
  e = errno;
  if (fd >= 0)
    close(fd);
  unlink(tmp);
  sdr_set_err(err, errlen, "%s: %s: %s", name, step, io_reason(e));
  free(tmp);
  return -1;
}

/* The signals that end sdray: held off while a temporary is created and renamed (or, with
 * staged outputs, while the list of temporaries changes). */
static void
block_signals(sigset_t *old, int *masked)
{
  sigset_t block;
  sigemptyset(&block);
  sigaddset(&block, SIGINT);
  sigaddset(&block, SIGTERM);
  sigaddset(&block, SIGHUP);
  sigaddset(&block, SIGQUIT);
  *masked = pthread_sigmask(SIG_BLOCK, &block, old) == 0;
}

static void
restore_signals(const sigset_t *old, int masked)
{
  if (masked)
    pthread_sigmask(SIG_SETMASK, old, NULL);
}

/* ---- staged outputs ------------------------------------------------------------------------ */

/* One staged output: its temporary and the name it takes at commit. The list is changed only
 * with the ending signals blocked, and the count is published after the entry, so the handler
 * (which removes the temporaries) always sees whole entries. */
typedef struct staged {
  char *tmp, *target, *name;
} staged_t;

static struct {
  int active;
  staged_t *list;
  size_t n, cap;
  volatile sig_atomic_t published; /* entries the signal handler may read */
  unsigned char *out;              /* the bytes for stdout, written first at commit */
  size_t out_n;
  int have_out;
  struct sigaction old[4];
} outs;

static const int end_signals[4] = {SIGINT, SIGTERM, SIGHUP, SIGQUIT};

/* A signal that ends sdray while outputs are staged: remove the temporaries, then die of it as
 * before (unlink and raise are async-signal-safe). */
static void
on_end_signal(int sig)
{
  sig_atomic_t i, n = outs.published;
  for (i = 0; i < n; i++)
    unlink(outs.list[i].tmp);
  signal(sig, SIG_DFL);
  raise(sig);
}

int
sdr_outputs_begin(void)
{
  struct sigaction sa;
  int i;
  if (outs.active)
    return -1;
  memset(&outs, 0, sizeof outs);
  outs.active = 1;
  memset(&sa, 0, sizeof sa);
  sa.sa_handler = on_end_signal;
  sigemptyset(&sa.sa_mask);
  for (i = 0; i < 4; i++) {
    sigaction(end_signals[i], NULL, &outs.old[i]);
    /* a signal the caller ignores (nohup) stays ignored */
    if (outs.old[i].sa_handler != SIG_IGN)
      sigaction(end_signals[i], &sa, NULL);
  }
  return 0;
}

int
sdr_outputs_active(void)
{
  return outs.active;
}

/* Add a staged entry (the ending signals blocked by the caller). Takes tmp. */
static int
stage(char *tmp, const char *target, const char *name, char *err, size_t errlen)
{
  staged_t *e;
  if (outs.n == outs.cap) {
    size_t cap = outs.cap ? 2 * outs.cap : 16;
    staged_t *nl = malloc(cap * sizeof *nl);
    if (nl == NULL) {
      unlink(tmp);
      free(tmp);
      sdr_set_err(err, errlen, "%s: out of memory", name);
      return -1;
    }
    if (outs.n)
      memcpy(nl, outs.list, outs.n * sizeof *nl);
    free(outs.list);
    outs.list = nl;
    outs.cap = cap;
  }
  e = &outs.list[outs.n];
  e->tmp = tmp;
  e->target = strdup(target);
  e->name = strdup(name);
  if (e->target == NULL || e->name == NULL) {
    free(e->target);
    free(e->name);
    unlink(tmp);
    free(tmp);
    sdr_set_err(err, errlen, "%s: out of memory", name);
    return -1;
  }
  outs.n++;
  outs.published = (sig_atomic_t)outs.n;
  return 0;
}

/* A staged output's entry for target, or NULL: writing the same name twice keeps the last. */
static staged_t *
staged_for(const char *target)
{
  size_t i;
  for (i = 0; i < outs.n; i++)
    if (strcmp(outs.list[i].target, target) == 0)
      return &outs.list[i];
  return NULL;
}

int
sdr_outputs_temp(const char *path, const char **tmp, char *err, size_t errlen)
{
  char *real = NULL, *t = NULL;
  const char *target;
  sigset_t old;
  int masked, fd, rc;
  staged_t *e;
  *tmp = NULL;
  if (!outs.active || strcmp(path, "-") == 0) {
    sdr_set_err(err, errlen, "%s: no staged output for this name", path);
    return -1;
  }
  if (output_target(path, &real, err, errlen) != 0)
    return -1;
  target = real != NULL ? real : path;
  block_signals(&old, &masked);
  e = staged_for(target);
  if (e != NULL) {
    *tmp = e->tmp; /* written again: the writer replaces the same temporary */
    rc = 0;
  } else {
    fd = open_temp_beside(target, path, &t, err, errlen);
    rc = -1;
    if (fd >= 0) {
      close(fd);
      rc = stage(t, target, path, err, errlen);
      if (rc == 0)
        *tmp = outs.list[outs.n - 1].tmp;
    }
  }
  restore_signals(&old, masked);
  free(real);
  return rc;
}

/* Stage n bytes for path (a file, or stdout for "-"). */
static int
stage_bytes(const char *path, const void *data, size_t n, char *err, size_t errlen)
{
  char *real = NULL, *tmp = NULL;
  const char *target;
  sigset_t old;
  int masked, rc;
  staged_t *e;
  if (strcmp(path, "-") == 0) {
    unsigned char *copy = malloc(n ? n : 1);
    if (copy == NULL) {
      sdr_set_err(err, errlen, "<stdout>: out of memory");
      return -1;
    }
    memcpy(copy, data, n);
    free(outs.out);
    outs.out = copy;
    outs.out_n = n;
    outs.have_out = 1;
    return 0;
  }
  if (output_target(path, &real, err, errlen) != 0)
    return -1;
  target = real != NULL ? real : path;
  block_signals(&old, &masked);
  rc = write_temp(target, path, data, n, &tmp, err, errlen);
  if (rc == 0) {
    e = staged_for(target);
    if (e != NULL) { /* the same name again: the new bytes replace the staged ones */
      if (rename(tmp, e->tmp) != 0) {
        sdr_set_err(err, errlen, "%s: cannot replace the staged temporary: %s", path,
                    strerror(errno));
        unlink(tmp);
        rc = -1;
      }
      free(tmp);
    } else {
      rc = stage(tmp, target, path, err, errlen);
    }
  }
  restore_signals(&old, masked);
  free(real);
  return rc;
}

static void
outputs_end(void)
{
  size_t i;
  int k;
  for (k = 0; k < 4; k++)
    if (outs.old[k].sa_handler != SIG_IGN)
      sigaction(end_signals[k], &outs.old[k], NULL);
  for (i = 0; i < outs.n; i++) {
    free(outs.list[i].tmp);
    free(outs.list[i].target);
    free(outs.list[i].name);
  }
  free(outs.list);
  free(outs.out);
  memset(&outs, 0, sizeof outs);
}

void
sdr_outputs_abort(void)
{
  size_t i;
  sigset_t old;
  int masked;
  if (!outs.active)
    return;
  block_signals(&old, &masked);
  for (i = 0; i < outs.n; i++)
    unlink(outs.list[i].tmp);
  outs.published = 0;
  outputs_end();
  restore_signals(&old, masked);
}

int
sdr_outputs_commit(char *err, size_t errlen)
{
  size_t i;
  sigset_t old;
  int masked, rc = 0;
  if (!outs.active)
    return 0;
  /* stdout first: if its reader is gone, no file is replaced either */
  if (outs.have_out &&
      sdr_stream_write(stdout, "<stdout>", outs.out, outs.out_n, err, errlen) != 0) {
    sdr_outputs_abort();
    return -1;
  }
  block_signals(&old, &masked);
  for (i = 0; i < outs.n; i++) {
    if (rc == 0 && rename(outs.list[i].tmp, outs.list[i].target) != 0) {
      sdr_set_err(err, errlen, "%s: cannot rename the temporary file into place: %s",
                  outs.list[i].name, strerror(errno));
      rc = -1;
    }
    if (rc != 0)
      unlink(outs.list[i].tmp); /* this one and the rest: the ones before are in place */
  }
  outs.published = 0;
  outputs_end();
  restore_signals(&old, masked);
  return rc;
}

/* ---- writing ---------------------------------------------------------------------------- */

int
sdr_file_write_atomic(const char *path, const void *data, size_t n, char *err, size_t errlen)
{
  char *real = NULL, *tmp = NULL;
  const char *target;
  sigset_t old;
  int rc, masked;

  if (outs.active)
    return stage_bytes(path, data, n, err, errlen);
  if (strcmp(path, "-") == 0)
    return sdr_stream_write(stdout, "<stdout>", data, n, err, errlen);
  if (output_target(path, &real, err, errlen) != 0)
    return -1;
  target = real != NULL ? real : path;
  /* Ctrl-C (or a kill) between creating the temporary and renaming it would leave the
   * temporary behind: hold those signals off for that short window and let them act right
   * after. The calling thread's mask is restored as it was. */
  block_signals(&old, &masked);
  rc = write_temp(target, path, data, n, &tmp, err, errlen);
  if (rc == 0 && rename(tmp, target) != 0) {
    int e = errno;
    unlink(tmp);
    sdr_set_err(err, errlen, "%s: cannot rename the temporary file into place: %s", path,
                strerror(e));
    rc = -1;
  }
  restore_signals(&old, masked);
  free(tmp);
  free(real);
  return rc;
}

int
sdr_file_check_writable(const char *path, char *err, size_t errlen)
{
  char *real = NULL, *tmp = NULL;
  int fd;
  if (strcmp(path, "-") == 0)
    return 0;
  if (output_target(path, &real, err, errlen) != 0)
    return -1;
  fd = open_temp_beside(real != NULL ? real : path, path, &tmp, err, errlen);
  free(real);
  if (fd < 0)
    return -1;
  close(fd);
  unlink(tmp);
  free(tmp);
  return 0;
}

/* ---- reading ------------------------------------------------------------------------------ */

int
sdr_file_open_input(const char *path, int pipes, int *fd_out, long long *size, char *err,
                    size_t errlen)
{
  struct stat st;
  int fd, flags;
  *fd_out = -1;
  *size = -1;
  /* O_NONBLOCK: opening a FIFO must not wait for a writer (it is refused or read below) */
  fd = open(path, O_RDONLY | O_NONBLOCK | O_CLOEXEC);
  if (fd < 0) {
    sdr_set_err(err, errlen, "%s: cannot open: %s", path, strerror(errno));
    return -1;
  }
  if (fstat(fd, &st) != 0) {
    sdr_set_err(err, errlen, "%s: cannot read: %s", path, strerror(errno));
    close(fd);
    return -1;
  }
  if (!S_ISREG(st.st_mode) && !(pipes && (S_ISFIFO(st.st_mode) || S_ISSOCK(st.st_mode)))) {
    sdr_set_err(err, errlen, "%s: is %s, not a regular file%s", path, sdr_file_kind(st.st_mode),
                S_ISDIR(st.st_mode) ? "" : " (refusing to read it)");
    close(fd);
    return -1;
  }
  /* reads block again (a pipe's writer may be slow); a regular file never blocks */
  flags = fcntl(fd, F_GETFL);
  if (flags != -1)
    fcntl(fd, F_SETFL, flags & ~O_NONBLOCK);
  *fd_out = fd;
  *size = S_ISREG(st.st_mode) ? (long long)st.st_size : -1;
  return 0;
}

int
sdr_file_read_fd(int fd, const char *path, size_t max, unsigned char **data, size_t *n, char *err,
                 size_t errlen)
{
  unsigned char *buf = NULL;
  size_t size = 0, cap = 0;
  *data = NULL;
  *n = 0;
  for (;;) {
    ssize_t k;
    if (size == cap) {
      size_t nc = cap ? cap + cap / 2 : 65536;
      unsigned char *nb;
      if (cap > max) {
        sdr_set_err(err, errlen, "%s: too large (more than %zu bytes)", path, max);
        goto fail;
      }
      if (nc > max + 1)
        nc = max + 1; /* one byte past the limit tells a file that is too large */
      nb = realloc(buf, nc);
      if (nb == NULL) {
        sdr_set_err(err, errlen, "%s: out of memory", path);
        goto fail;
      }
      buf = nb, cap = nc;
    }
    k = read(fd, buf + size, cap - size);
    if (k < 0) {
      if (errno == EINTR)
        continue;
      sdr_set_err(err, errlen, "%s: read failed: %s", path, strerror(errno));
      goto fail;
    }
    if (k == 0)
      break;
    size += (size_t)k;
    if (size > max) {
      sdr_set_err(err, errlen, "%s: too large (more than %zu bytes)", path, max);
      goto fail;
    }
  }
  *data = buf;
  *n = size;
  return 0;
fail:
  free(buf);
  return -1;
}

int
sdr_file_read_all(const char *path, size_t max, unsigned char **data, size_t *n, char *err,
                  size_t errlen)
{
  long long size;
  int fd, rc;
  *data = NULL;
  *n = 0;
  if (strcmp(path, "-") == 0)
    return sdr_file_read_fd(STDIN_FILENO, "<stdin>", max, data, n, err, errlen);
  if (sdr_file_open_input(path, 0, &fd, &size, err, errlen) != 0)
    return -1;
  if (size > (long long)max) {
    sdr_set_err(err, errlen, "%s: too large (%lld bytes, at most %zu accepted)", path, size, max);
    close(fd);
    return -1;
  }
  rc = sdr_file_read_fd(fd, path, max, data, n, err, errlen);
  close(fd);
  return rc;
}
