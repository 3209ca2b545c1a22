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
 * temporary behind. An existing FIFO or device is written in place. Used for images and for
 * sdray's --stats=FILE. O(n). */
int sdr_file_write_atomic(const char *path, const void *data, size_t n, char *err,
                          size_t errlen);

/* Write n bytes to fp and flush it, reporting short writes and flush errors (ENOSPC, EPIPE).
 * name is used in messages only ("<stdout>" if NULL). O(n). */
int sdr_stream_write(FILE *fp, const char *name, const void *data, size_t n, char *err,
                     size_t errlen);

/* Check, before a long render, that path could be written: creates and removes a temporary
 * file in its directory and refuses a directory as the target. "-" is always accepted.
 * This is a probe, not a reservation: the real write can still fail (disk full). */
int sdr_file_check_writable(const char *path, char *err, size_t errlen);

/* Format a message into err (printf-style), truncated to errlen; nothing when err is NULL or
 * errlen is 0. The error-reporting helper of sdray's modules. */
void sdr_set_err(char *err, size_t errlen, const char *fmt, ...);

/* The position of name in names[0..n-1], or -1 if it is not there: the name tables of modes,
 * indexes, distances and compressions. O(n) string compares. */
int sdr_name_lookup(const char *const *names, size_t n, const char *name);

/* Read the whole file path ("-" = stdin) into *data (malloc'd, freed by the caller; NULL on
 * failure), *n its size. A file larger than max bytes is refused (so a reader never allocates
 * more than it will accept). Returns 0 or -1 with a message naming the file. O(n). */
int sdr_file_read_all(const char *path, size_t max, unsigned char **data, size_t *n, char *err,
                      size_t errlen);

#ifdef __cplusplus
}
#endif

#endif
