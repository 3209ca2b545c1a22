/* fileio.h: writing files so that a failure never leaves a partial one, reading a whole file,
 * and the two helpers every module's messages and option names use. Plain C99 + POSIX (no image
 * libraries): the pixel map (pixmap.h), which sdinspect also compiles, writes through it as the
 * image writers do.
 */
#ifndef SDR_FILEIO_H
#define SDR_FILEIO_H

#include <stddef.h>
#include <stdio.h>

#ifdef __cplusplus
extern "C" {
#endif

/* Write n bytes to path atomically (temporary file in the same directory, fsync, rename), or
 * to stdout for "-". SIGINT, SIGTERM, SIGHUP and SIGQUIT are blocked in the calling thread from
 * creating the temporary to renaming it (then restored), so an interrupt cannot leave the
 * temporary behind. Only a regular file (or a new name) is replaced: a device, FIFO, socket or
 * directory is refused and never opened; a symbolic link to a regular file stays and the file it
 * leads to is replaced (the temporary goes beside that file); a link to anything else, or to
 * nothing, is refused. Between sdr_outputs_begin and sdr_outputs_commit the bytes are staged
 * instead (see there). Used for images, pixel maps and sdray's --stats=FILE. O(n). */
int sdr_file_write_atomic(const char *path, const void *data, size_t n, char *err, size_t errlen);

/* Staged outputs: from sdr_outputs_begin to sdr_outputs_commit or sdr_outputs_abort, every
 * sdr_file_write_atomic writes a complete, synced temporary beside its target (the bytes for
 * stdout are kept in memory) and replaces nothing yet. Commit writes stdout first, then renames
 * every temporary into place; abort removes them all. So a run that fails anywhere (a later
 * frame, a tree dump, a reference image that cannot be read) leaves every output as it was.
 * While outputs are staged, SIGINT, SIGTERM, SIGHUP and SIGQUIT remove the temporaries before
 * they take effect (signals the process ignores stay ignored). For one thread, between renders.
 * begin returns 0, or -1 when outputs are staged already. */
int sdr_outputs_begin(void);

/* 1 while outputs are staged. */
int sdr_outputs_active(void);

/* A staged temporary for path, for a writer that writes by file name (libsd's sd_tree_dump): it
 * exists, is empty and is renamed to path at commit; *tmp is owned by the staged set (valid until
 * commit or abort). The same path again gives the same temporary. path is checked as
 * sdr_file_write_atomic checks it. 0, or -1 with a message. */
int sdr_outputs_temp(const char *path, const char **tmp, char *err, size_t errlen);

/* Write stdout's staged bytes, then rename the temporaries into place. 0, or -1 with a message
 * (what was not renamed yet is removed). Ends staging either way. */
int sdr_outputs_commit(char *err, size_t errlen);

/* Remove every staged temporary and end staging. No-op when nothing is staged. */
void sdr_outputs_abort(void);

/* Write n bytes to fp and flush it, reporting short writes and flush errors (ENOSPC, EPIPE).
 * name is used in messages only ("<stdout>" if NULL). O(n). */
int sdr_stream_write(FILE *fp, const char *name, const void *data, size_t n, char *err,
                     size_t errlen);

/* Check, before a long render, that path could be written: refuses what sdr_file_write_atomic
 * refuses (a device, FIFO, socket, directory, or a link to one), then creates and removes a
 * temporary file beside the target. "-" is always accepted. This is a probe, not a reservation:
 * the real write can still fail (disk full). */
int sdr_file_check_writable(const char *path, char *err, size_t errlen);

/* Format a message into err (printf-style), truncated to errlen; nothing when err is NULL or
 * errlen is 0. The error-reporting helper of sdray's modules. */
void sdr_set_err(char *err, size_t errlen, const char *fmt, ...);

/* The position of name in names[0..n-1], or -1 if it is not there: the name tables of modes,
 * indexes, distances and compressions. O(n) string compares. */
int sdr_name_lookup(const char *const *names, size_t n, const char *name);

/* Read the whole file path ("-" = stdin) into *data (malloc'd, freed by the caller; NULL on
 * failure), *n its size. Only a regular file is read (stdin may be anything): a FIFO, device or
 * directory is refused without blocking. A file larger than max bytes is refused from its size
 * before anything is read, and a reader never allocates more than max + 1 bytes. Returns 0 or -1
 * with a message naming the file. O(n). */
int sdr_file_read_all(const char *path, size_t max, unsigned char **data, size_t *n, char *err,
                      size_t errlen);

/* Open path for reading without blocking on a FIFO, and check the open descriptor with fstat:
 * a regular file, or (pipes != 0) a FIFO or socket; anything else is refused. *size is the
 * file's size, -1 for a pipe. The descriptor blocks again for reads; the caller closes it.
 * 0, or -1 with a message naming the file. */
int sdr_file_open_input(const char *path, int pipes, int *fd, long long *size, char *err,
                        size_t errlen);

/* Read fd to its end into *data (malloc'd; the caller frees it), refusing more than max bytes
 * (never allocating more than max + 1). path names it in messages. 0, or -1 with a message. */
int sdr_file_read_fd(int fd, const char *path, size_t max, unsigned char **data, size_t *n,
                     char *err, size_t errlen);

/* "a FIFO", "a character device", "a directory", ... for an st_mode (messages). */
const char *sdr_file_kind(unsigned mode);

#ifdef __cplusplus
}
#endif

#endif
