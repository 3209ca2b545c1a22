/* test_image.c: sdray's EXR and PNG writers and readers.
 *
 * Round trips compare every pixel against the quantisation the format implies (half floats for
 * EXR, the sRGB curve and 8/16-bit rounding for PNG); stdout, a pipe, a FILE* and a file must
 * receive identical bytes; the error paths (missing or unwritable directory, a full disk via
 * /dev/full, a closed pipe, a directory as target) must fail cleanly and leave no file behind.
 */
#include "image.h"
#include "merge.h"

#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include "check.h"

typedef struct ctx {
  char dir[4096];   /* private scratch directory */
  char err[512];
} ctx_t;

static void
path_in(const ctx_t *c, const char *name, char *out, size_t n)
{
  snprintf(out, n, "%s/%s", c->dir, name);
}

/* A 37x23 image (more than one 16-line ZIP chunk, odd width) whose values cover negative,
 * tiny, ordinary, above-one and large numbers, different in every channel. */
static void
make_test_image(sdr_image_t *img)
{
  char err[256];
  int x, y;
  CHECK(sdr_image_init(img, 37, 23, err, sizeof err) == 0, "%s", err);
  for (y = 0; y < img->height; y++) {
    for (x = 0; x < img->width; x++) {
      float *p = img->rgba + ((size_t)y * img->width + x) * 4;
      p[0] = (float)x / (img->width - 1);                      /* 0..1 ramp */
      p[1] = (float)y / (img->height - 1) * 1.5f - 0.25f;      /* below 0 and above 1 */
      p[2] = (float)((x * 7 + y * 13) % 17) * 1e-3f;           /* small values */
      p[3] = (float)((x + y) % 5) / 4.0f;                      /* alpha 0, .25, .. 1 */
      if (x == 3 && y == 4) {
        p[0] = 1000.0f;  /* large */
        p[1] = 1e-6f;    /* half subnormal */
        p[2] = 65504.0f; /* largest half */
      }
    }
  }
}

/* The half nearest to v is within half an ulp: 2^-11 relative, 2^-25 absolute (subnormals). */
static int
half_close(float got, float want)
{
  double tol = fabs(want) * (1.0 / 2048.0);
  if (tol < 1.0 / 33554432.0)
    tol = 1.0 / 33554432.0;
  return fabs((double)got - want) <= tol * 1.0000001;
}

/* What a PNG written from v reads back as. */
static double
png_expected(double v, unsigned maxv, int is_alpha)
{
  double e, q;
  if (is_alpha) {
    e = v < 0 ? 0 : (v > 1 ? 1 : v);
    return floor(e * maxv + 0.5) / maxv;
  }
  e = sdr_srgb_encode(v);
  q = floor(e * maxv + 0.5);
  return sdr_srgb_decode(q / maxv);
}

static void
read_file(const char *path, sdr_buffer_t *b)
{
  FILE *fp = fopen(path, "rb");
  CHECK(fp != NULL, "%s: %s", path, strerror(errno));
  memset(b, 0, sizeof *b);
  b->cap = 1 << 20;
  b->data = malloc(b->cap);
  CHECK(b->data != NULL, "oom");
  for (;;) {
    size_t k;
    if (b->size == b->cap) {
      b->cap *= 2;
      b->data = realloc(b->data, b->cap);
      CHECK(b->data != NULL, "oom");
    }
    k = fread(b->data + b->size, 1, b->cap - b->size, fp);
    if (k == 0)
      break;
    b->size += k;
  }
  fclose(fp);
}

static int
same_bytes(const sdr_buffer_t *a, const sdr_buffer_t *b)
{
  return a->size == b->size && memcmp(a->data, b->data, a->size) == 0;
}

/* Files in the scratch directory other than those expected: catches leftover temporaries. */
static int
count_entries(const ctx_t *c)
{
  DIR *d = opendir(c->dir);
  struct dirent *e;
  int n = 0;
  CHECK(d != NULL, "opendir %s", c->dir);
  while ((e = readdir(d)) != NULL)
    if (strcmp(e->d_name, ".") != 0 && strcmp(e->d_name, "..") != 0)
      n++;
  closedir(d);
  return n;
}

static void
test_names(void)
{
  sdr_image_format_t f = SDR_FORMAT_PNG;
  sdr_exr_compression_t z;
  int i;
  CHECK(sdr_image_format_from_path("out.exr", &f) == 0 && f == SDR_FORMAT_EXR, "exr");
  CHECK(sdr_image_format_from_path("dir.png/OUT.EXR", &f) == 0 && f == SDR_FORMAT_EXR, "EXR");
  CHECK(sdr_image_format_from_path("a/b.PnG", &f) == 0 && f == SDR_FORMAT_PNG, "png");
  f = SDR_FORMAT_PNG;
  CHECK(sdr_image_format_from_path("out.tif", &f) == -1 && f == SDR_FORMAT_PNG, "tif");
  CHECK(sdr_image_format_from_path("exr", &f) == -1, "no dot");
  CHECK(sdr_image_format_from_path("", &f) == -1, "empty");
  CHECK(sdr_image_format_from_path("out.exr.gz", &f) == -1, "gz");
  CHECK(strcmp(sdr_image_format_name(SDR_FORMAT_PNG), "png") == 0, "png name");
  for (i = SDR_EXR_NONE; i <= SDR_EXR_PIZ; i++) {
    CHECK(sdr_exr_compression_parse(sdr_exr_compression_name((sdr_exr_compression_t)i), &z) == 0 &&
            (int)z == i, "compression %d round trip", i);
  }
  CHECK(sdr_exr_compression_parse("dwaa", &z) == -1, "dwaa refused");
  CHECK(strcmp(sdr_exr_compression_name((sdr_exr_compression_t)99), "?") == 0, "bad name");
}

static void
test_srgb(void)
{
  int i;
  /* reference values of the IEC 61966-2-1 curve */
  CHECK(fabs(sdr_srgb_encode(0.5) - 0.735356983) < 1e-8, "encode 0.5 = %.9f",
        sdr_srgb_encode(0.5));
  CHECK(fabs(sdr_srgb_decode(0.5) - 0.214041140) < 1e-8, "decode 0.5 = %.9f",
        sdr_srgb_decode(0.5));
  CHECK(fabs(sdr_srgb_encode(0.0031308) - 0.040449936) < 1e-8, "knee");
  CHECK(sdr_srgb_encode(-1) == 0 && sdr_srgb_encode(2) == 1 && sdr_srgb_encode(NAN) == 0,
        "clamping");
  for (i = 0; i <= 1000; i++) {
    double v = i / 1000.0;
    CHECK(fabs(sdr_srgb_decode(sdr_srgb_encode(v)) - v) < 1e-12, "round trip %g", v);
    if (i > 0)
      CHECK(sdr_srgb_encode(v) > sdr_srgb_encode(v - 1e-3), "monotone at %g", v);
  }
}

static void
test_exr_round_trip(ctx_t *c)
{
  sdr_image_t img, back, first;
  sdr_write_opts_t o;
  char path[4200];
  int comp;
  size_t i, n;

  make_test_image(&img);
  n = (size_t)img.width * img.height * 4;
  memset(&first, 0, sizeof first);
  for (comp = SDR_EXR_NONE; comp <= SDR_EXR_PIZ; comp++) {
    sdr_write_opts_init(&o);
    o.exr_compression = (sdr_exr_compression_t)comp;
    path_in(c, "rt.exr", path, sizeof path);
    CHECK(sdr_image_write(&img, &o, path, c->err, sizeof c->err) == 0, "%s", c->err);
    CHECK(sdr_image_read_exr(path, &back, c->err, sizeof c->err) == 0, "%s", c->err);
    CHECK(back.width == img.width && back.height == img.height, "size %dx%d", back.width,
          back.height);
    for (i = 0; i < n; i++)
      CHECK(half_close(back.rgba[i], img.rgba[i]), "%s: sample %zu: %.9g read back as %.9g",
            sdr_exr_compression_name(o.exr_compression), i, img.rgba[i], back.rgba[i]);
    /* every compression is lossless: same halves whatever the compression */
    if (first.rgba == NULL) {
      first = back;
    } else {
      CHECK(memcmp(first.rgba, back.rgba, n * sizeof(float)) == 0, "%s differs from none",
            sdr_exr_compression_name(o.exr_compression));
      sdr_image_free(&back);
    }
    /* the generic reader recognises the file by its magic number */
    CHECK(sdr_image_read(path, &back, c->err, sizeof c->err) == 0, "%s", c->err);
    CHECK(memcmp(first.rgba, back.rgba, n * sizeof(float)) == 0, "sdr_image_read");
    sdr_image_free(&back);
  }
  /* "-" reads stdin (which cannot be assumed seekable: the reader buffers it) */
  {
    int saved = dup(STDIN_FILENO), fd = open(path, O_RDONLY), rc;
    CHECK(saved >= 0 && fd >= 0, "redirect stdin");
    dup2(fd, STDIN_FILENO);
    close(fd);
    rc = sdr_image_read_exr("-", &back, c->err, sizeof c->err);
    dup2(saved, STDIN_FILENO);
    close(saved);
    CHECK(rc == 0, "%s", c->err);
    CHECK(memcmp(first.rgba, back.rgba, n * sizeof(float)) == 0, "EXR from stdin");
    sdr_image_free(&back);
  }
  sdr_image_free(&first);

  /* values that are exact halves come back exactly */
  for (i = 0; i < n; i++)
    img.rgba[i] = (float)((int)(i % 4096) - 2048) / 1024.0f;
  CHECK(sdr_image_write(&img, NULL, path, c->err, sizeof c->err) == 0, "%s", c->err);
  CHECK(sdr_image_read_exr(path, &back, c->err, sizeof c->err) == 0, "%s", c->err);
  CHECK(memcmp(back.rgba, img.rgba, n * sizeof(float)) == 0, "exact halves");
  sdr_image_free(&back);
  sdr_image_free(&img);
  unlink(path);

  /* a 1x1 image, the smallest */
  CHECK(sdr_image_init(&img, 1, 1, c->err, sizeof c->err) == 0, "%s", c->err);
  img.rgba[0] = 0.25f;
  img.rgba[3] = 1.0f;
  CHECK(sdr_image_write(&img, NULL, path, c->err, sizeof c->err) == 0, "%s", c->err);
  CHECK(sdr_image_read_exr(path, &back, c->err, sizeof c->err) == 0, "%s", c->err);
  CHECK(back.width == 1 && back.height == 1 && back.rgba[0] == 0.25f && back.rgba[1] == 0 &&
          back.rgba[3] == 1.0f, "1x1");
  sdr_image_free(&back);
  sdr_image_free(&img);
  unlink(path);
}

static void
test_png_round_trip(ctx_t *c)
{
  static const int depths[2] = {8, 16};
  sdr_image_t img, back;
  sdr_write_opts_t o;
  char path[4200];
  int d, alpha, got_depth;
  size_t i, n;

  make_test_image(&img);
  n = (size_t)img.width * img.height * 4;
  path_in(c, "rt.png", path, sizeof path);
  for (d = 0; d < 2; d++) {
    for (alpha = 0; alpha <= 1; alpha++) {
      unsigned maxv = depths[d] == 16 ? 65535u : 255u;
      double worst = 0;
      sdr_write_opts_init(&o);
      o.format = SDR_FORMAT_PNG;
      o.png_bit_depth = depths[d];
      o.png_alpha = alpha;
      CHECK(sdr_image_write(&img, &o, path, c->err, sizeof c->err) == 0, "%s", c->err);
      got_depth = 0;
      CHECK(sdr_image_read_png(path, &back, &got_depth, c->err, sizeof c->err) == 0, "%s",
            c->err);
      CHECK(got_depth == depths[d], "bit depth %d, want %d", got_depth, depths[d]);
      CHECK(back.width == img.width && back.height == img.height, "size");
      for (i = 0; i < n; i++) {
        int is_alpha = i % 4 == 3;
        double want = is_alpha && !alpha ? 1.0 : png_expected(img.rgba[i], maxv, is_alpha);
        double clamped = img.rgba[i] < 0 ? 0 : (img.rgba[i] > 1 ? 1 : img.rgba[i]);
        CHECK(fabs(back.rgba[i] - want) < 1e-6, "depth %d alpha %d sample %zu: %.9g -> %.9g, "
              "want %.9g", depths[d], alpha, i, img.rgba[i], back.rgba[i], want);
        if (!is_alpha || alpha) {
          double e = fabs(back.rgba[i] - clamped);
          if (e > worst)
            worst = e;
        }
      }
      /* independent of the formula above: the error is what the depth allows (the sRGB
       * curve's steepest step near 1 is 1/maxv * 2.4 / 1.055 in linear terms) */
      CHECK(worst <= 2.4 / 1.055 / maxv * 0.5 + 1e-7, "depth %d: worst error %g", depths[d],
            worst);
      sdr_image_free(&back);
    }
  }
  /* sRGB-encoded: linear 0.5 is stored as 188 (0.7354 * 255), not 128 */
  for (i = 0; i < n; i++)
    img.rgba[i] = 0.5f;
  sdr_write_opts_init(&o);
  o.format = SDR_FORMAT_PNG;
  CHECK(sdr_image_write(&img, &o, path, c->err, sizeof c->err) == 0, "%s", c->err);
  CHECK(sdr_image_read_png(path, &back, NULL, c->err, sizeof c->err) == 0, "%s", c->err);
  CHECK(fabs(back.rgba[0] - sdr_srgb_decode(188 / 255.0)) < 1e-7, "0.5 -> %.7f", back.rgba[0]);
  CHECK(fabs(back.rgba[3] - 128 / 255.0) < 1e-7, "alpha 0.5 -> %.7f", back.rgba[3]);
  sdr_image_free(&back);
  o.png_bit_depth = 12;
  CHECK(sdr_image_write(&img, &o, path, c->err, sizeof c->err) == -1 &&
          strstr(c->err, "8 or 16") != NULL, "bit depth 12: %s", c->err);
  sdr_image_free(&img);
  unlink(path);
}

/* The same bytes reach a file, a FILE* (tmpfile), stdout ("-") and a pipe, for both formats. */
static void
test_stream_identity(ctx_t *c)
{
  static const sdr_image_format_t fmts[2] = {SDR_FORMAT_EXR, SDR_FORMAT_PNG};
  sdr_image_t img;
  sdr_write_opts_t o;
  char file[4200], viastdout[4200], viapipe[4200], cmd[8600];
  int k;

  make_test_image(&img);
  path_in(c, "file.img", file, sizeof file);
  path_in(c, "stdout.img", viastdout, sizeof viastdout);
  path_in(c, "pipe.img", viapipe, sizeof viapipe);
  for (k = 0; k < 2; k++) {
    sdr_buffer_t mem, a, b;
    FILE *fp;
    int saved, fd;
    sdr_write_opts_init(&o);
    o.format = fmts[k];
    o.comment = "sdray test_image";
    CHECK(sdr_image_encode(&img, &o, &mem, c->err, sizeof c->err) == 0, "%s", c->err);
    CHECK(mem.size > 100, "encoded size %zu", mem.size);
    CHECK(sdr_image_write(&img, &o, file, c->err, sizeof c->err) == 0, "%s", c->err);
    read_file(file, &a);
    CHECK(same_bytes(&a, &mem), "%s: file differs from memory", sdr_image_format_name(o.format));
    /* the comment is stored verbatim (EXR header, PNG tEXt), so it is in the bytes */
    {
      size_t i, m = strlen(o.comment);
      int found = 0;
      for (i = 0; i + m <= a.size && !found; i++)
        found = memcmp(a.data + i, o.comment, m) == 0;
      CHECK(found, "%s: comment not stored", sdr_image_format_name(o.format));
    }

    /* a FILE* that is a regular file */
    fp = tmpfile();
    CHECK(fp != NULL, "tmpfile");
    CHECK(sdr_image_write_stream(&img, &o, fp, "tmpfile", c->err, sizeof c->err) == 0, "%s",
          c->err);
    rewind(fp);
    memset(&b, 0, sizeof b);
    b.cap = mem.size + 1;
    b.data = malloc(b.cap);
    b.size = fread(b.data, 1, b.cap, fp);
    fclose(fp);
    CHECK(same_bytes(&a, &b), "%s: tmpfile differs", sdr_image_format_name(o.format));
    sdr_buffer_free(&b);

    /* "-": stdout, redirected to a file for the test */
    fflush(stdout);
    saved = dup(STDOUT_FILENO);
    fd = open(viastdout, O_WRONLY | O_CREAT | O_TRUNC, 0644);
    CHECK(saved >= 0 && fd >= 0, "redirect stdout");
    dup2(fd, STDOUT_FILENO);
    close(fd);
    {
      int rc = sdr_image_write(&img, &o, "-", c->err, sizeof c->err);
      fflush(stdout);
      dup2(saved, STDOUT_FILENO);
      close(saved);
      CHECK(rc == 0, "%s", c->err);
    }
    read_file(viastdout, &b);
    CHECK(same_bytes(&a, &b), "%s: stdout differs", sdr_image_format_name(o.format));
    sdr_buffer_free(&b);

    /* a real pipe, which cannot seek: through cat */
    snprintf(cmd, sizeof cmd, "cat > '%s'", viapipe);
    fp = popen(cmd, "w");
    CHECK(fp != NULL, "popen");
    CHECK(sdr_image_write_stream(&img, &o, fp, "pipe", c->err, sizeof c->err) == 0, "%s",
          c->err);
    CHECK(pclose(fp) == 0, "cat failed");
    read_file(viapipe, &b);
    CHECK(same_bytes(&a, &b), "%s: pipe differs", sdr_image_format_name(o.format));
    sdr_buffer_free(&b);

    sdr_buffer_free(&a);
    sdr_buffer_free(&mem);
  }
  unlink(file);
  unlink(viastdout);
  unlink(viapipe);
  sdr_image_free(&img);
}

static void
test_write_errors(ctx_t *c)
{
  sdr_image_t img, back;
  sdr_write_opts_t o;
  char path[4200], sub[4200];
  FILE *fp;
  int fds[2], before;

  make_test_image(&img);
  before = count_entries(c);

  /* a directory that does not exist */
  path_in(c, "missing/out.exr", path, sizeof path);
  CHECK(sdr_image_write(&img, NULL, path, c->err, sizeof c->err) == -1, "missing dir");
  CHECK(strstr(c->err, path) != NULL && strstr(c->err, "No such file") != NULL, "msg: %s",
        c->err);
  CHECK(sdr_file_check_writable(path, c->err, sizeof c->err) == -1, "probe missing dir");

  /* a "directory" that is a regular file */
  path_in(c, "plain", sub, sizeof sub);
  fp = fopen(sub, "w");
  CHECK(fp != NULL, "create %s", sub);
  fclose(fp);
  path_in(c, "plain/out.png", path, sizeof path);
  CHECK(sdr_image_write(&img, NULL, path, c->err, sizeof c->err) == -1 &&
          strstr(c->err, "Not a directory") != NULL, "ENOTDIR: %s", c->err);
  unlink(sub);

  /* the target is a directory; the name ends in '/' */
  path_in(c, "adir.exr", path, sizeof path);
  CHECK(mkdir(path, 0755) == 0, "mkdir");
  CHECK(sdr_image_write(&img, NULL, path, c->err, sizeof c->err) == -1 &&
          strstr(c->err, "is a directory") != NULL, "dir target: %s", c->err);
  CHECK(sdr_file_check_writable(path, c->err, sizeof c->err) == -1, "probe dir target");
  strcat(path, "/");
  CHECK(sdr_image_write(&img, NULL, path, c->err, sizeof c->err) == -1, "trailing slash");
  path[strlen(path) - 1] = '\0';

  /* an unwritable directory; root ignores permissions, so only as another user */
  if (geteuid() != 0) {
    CHECK(chmod(path, 0555) == 0, "chmod");
    strcat(path, "/out.exr");
    CHECK(sdr_image_write(&img, NULL, path, c->err, sizeof c->err) == -1 &&
            strstr(c->err, "Permission denied") != NULL, "EACCES: %s", c->err);
    CHECK(sdr_file_check_writable(path, c->err, sizeof c->err) == -1, "probe EACCES");
    path[strlen(path) - strlen("/out.exr")] = '\0';
    chmod(path, 0755);
  } else {
    printf("note: running as root, the permission-denied case is not exercised\n");
  }
  CHECK(rmdir(path) == 0, "rmdir %s (it must be empty)", path);
  CHECK(count_entries(c) == before, "files left behind: %d, before %d", count_entries(c), before);

  /* a full disk: /dev/full as a stream; as a target path it is a device, refused and never
   * opened (replacing a device node, as root, would destroy it) */
  fp = fopen("/dev/full", "w");
  if (fp != NULL) {
    CHECK(sdr_image_write_stream(&img, NULL, fp, "/dev/full", c->err, sizeof c->err) == -1,
          "/dev/full stream");
    CHECK(strstr(c->err, "No space left") != NULL, "msg: %s", c->err);
    fclose(fp);
    sdr_write_opts_init(&o);
    o.format = SDR_FORMAT_PNG;
    CHECK(sdr_image_write(&img, &o, "/dev/full", c->err, sizeof c->err) == -1 &&
            strstr(c->err, "a character device, not a regular file") != NULL,
          "/dev/full path: %s", c->err);
  } else {
    printf("note: no /dev/full, the full-disk case is not exercised\n");
  }

  /* a closed pipe: EPIPE reported (SIGPIPE is ignored in main) */
  CHECK(pipe(fds) == 0, "pipe");
  close(fds[0]);
  fp = fdopen(fds[1], "w");
  CHECK(fp != NULL, "fdopen");
  CHECK(sdr_image_write_stream(&img, NULL, fp, "<stdout>", c->err, sizeof c->err) == -1,
        "closed pipe accepted");
  CHECK(strstr(c->err, "broken pipe") != NULL && strstr(c->err, "<stdout>") != NULL, "msg: %s",
        c->err);
  fclose(fp);

  /* a failed write leaves an existing file untouched; a good one replaces it */
  path_in(c, "keep.png", path, sizeof path);
  fp = fopen(path, "w");
  CHECK(fp != NULL, "create");
  fputs("old", fp);
  fclose(fp);
  before = count_entries(c);
  sdr_write_opts_init(&o);
  o.format = SDR_FORMAT_PNG;
  o.png_bit_depth = 7;
  CHECK(sdr_image_write(&img, &o, path, c->err, sizeof c->err) == -1, "depth 7");
  {
    sdr_buffer_t b;
    read_file(path, &b);
    CHECK(b.size == 3 && memcmp(b.data, "old", 3) == 0, "old file changed");
    sdr_buffer_free(&b);
  }
  o.png_bit_depth = 16;
  CHECK(sdr_image_write(&img, &o, path, c->err, sizeof c->err) == 0, "%s", c->err);
  CHECK(sdr_image_read_png(path, &back, NULL, c->err, sizeof c->err) == 0, "%s", c->err);
  sdr_image_free(&back);
  CHECK(count_entries(c) == before, "temporary left behind");
  CHECK(sdr_file_check_writable(path, c->err, sizeof c->err) == 0, "%s", c->err);
  CHECK(count_entries(c) == before, "probe left a file");
  /* the writer blocks interrupts only while it writes: the caller's mask is unchanged after */
  {
    sigset_t before_mask, after_mask;
    CHECK(pthread_sigmask(SIG_SETMASK, NULL, &before_mask) == 0, "sigmask");
    CHECK(sdr_file_write_atomic(path, "x", 1, c->err, sizeof c->err) == 0, "%s", c->err);
    CHECK(pthread_sigmask(SIG_SETMASK, NULL, &after_mask) == 0, "sigmask");
    CHECK(sigismember(&after_mask, SIGINT) == sigismember(&before_mask, SIGINT) &&
            sigismember(&after_mask, SIGTERM) == sigismember(&before_mask, SIGTERM),
          "signal mask not restored");
  }
  unlink(path);

  /* no image */
  memset(&back, 0, sizeof back);
  CHECK(sdr_image_write(&back, NULL, path, c->err, sizeof c->err) == -1, "empty image");
  CHECK(access(path, F_OK) != 0, "file created for an empty image");
  CHECK(sdr_image_init(&back, 0, 5, c->err, sizeof c->err) == -1, "0x5 accepted");
  CHECK(sdr_image_init(&back, 70000, 5, c->err, sizeof c->err) == -1, "70000 wide accepted");
  sdr_image_free(&img);
}

static void
write_bytes(const char *path, const void *p, size_t n)
{
  FILE *fp = fopen(path, "wb");
  CHECK(fp != NULL && fwrite(p, 1, n, fp) == n && fclose(fp) == 0, "write %s", path);
}

/* Broken input never crashes a reader: truncated files at many lengths, garbage, empty. */
static void
test_read_errors(ctx_t *c)
{
  static const sdr_image_format_t fmts[2] = {SDR_FORMAT_EXR, SDR_FORMAT_PNG};
  sdr_image_t img, back;
  sdr_write_opts_t o;
  char path[4200];
  int k;

  make_test_image(&img);
  path_in(c, "broken", path, sizeof path);
  for (k = 0; k < 2; k++) {
    sdr_buffer_t mem;
    size_t cut;
    sdr_write_opts_init(&o);
    o.format = fmts[k];
    o.exr_compression = SDR_EXR_ZIP;
    CHECK(sdr_image_encode(&img, &o, &mem, c->err, sizeof c->err) == 0, "%s", c->err);
    for (cut = 0; cut < mem.size; cut += 1 + cut / 3) {
      int rc;
      write_bytes(path, mem.data, cut);
      rc = k == 0 ? sdr_image_read_exr(path, &back, c->err, sizeof c->err)
                  : sdr_image_read_png(path, &back, NULL, c->err, sizeof c->err);
      CHECK(rc == -1, "%s truncated to %zu of %zu bytes was accepted",
            sdr_image_format_name(o.format), cut, mem.size);
      CHECK(back.rgba == NULL && c->err[0] != '\0', "failed read left an image or no message");
    }
    /* flip bytes in the compressed data: must fail or succeed, never crash */
    mem.data[mem.size / 2] ^= 0x5a;
    mem.data[mem.size / 2 + 7] ^= 0xa5;
    write_bytes(path, mem.data, mem.size);
    if (sdr_image_read(path, &back, c->err, sizeof c->err) == 0)
      sdr_image_free(&back);
    sdr_buffer_free(&mem);
  }
  write_bytes(path, "GIF89a, not an image we read", 29);
  CHECK(sdr_image_read(path, &back, c->err, sizeof c->err) == -1 &&
          strstr(c->err, "neither") != NULL, "garbage: %s", c->err);
  CHECK(sdr_image_read_png(path, &back, NULL, c->err, sizeof c->err) == -1 &&
          strstr(c->err, "not a PNG") != NULL, "garbage png: %s", c->err);
  CHECK(sdr_image_read_exr(path, &back, c->err, sizeof c->err) == -1, "garbage exr");
  unlink(path);
  CHECK(sdr_image_read(path, &back, c->err, sizeof c->err) == -1 &&
          strstr(c->err, "No such file") != NULL, "missing: %s", c->err);
  sdr_image_free(&img);
}

/* Crops: the EXR windows and the PNG place are read back; crops of every compression and depth
 * merge into the picture they were cut from; sdr_merge_files refuses gaps, overlaps and crops
 * that do not belong together. */
static void
test_crops(ctx_t *c)
{
  sdr_image_t img, part, back;
  sdr_image_info_t info;
  sdr_write_opts_t o;
  char paths[4][4200];
  const char *list[4];
  const int boxes[4][4] = {{0, 0, 20, 10}, {20, 0, 37, 10}, {0, 10, 37, 23}, {5, 3, 25, 12}};
  int f, k, y;
  make_test_image(&img);
  for (f = 0; f < 2; f++) {
    const char *ext = f == 0 ? "exr" : "png";
    for (k = 0; k < 4; k++) {
      const int *b = boxes[k];
      char name[32];
      CHECK(sdr_image_init(&part, b[2] - b[0], b[3] - b[1], c->err, sizeof c->err) == 0, "%s",
            c->err);
      for (y = b[1]; y < b[3]; y++)
        memcpy(part.rgba + 4 * (size_t)(y - b[1]) * part.width,
               img.rgba + 4 * ((size_t)y * img.width + b[0]), 4 * sizeof(float) * part.width);
      sdr_write_opts_init(&o);
      o.format = f == 0 ? SDR_FORMAT_EXR : SDR_FORMAT_PNG;
      o.crop_x0 = b[0], o.crop_y0 = b[1], o.full_width = img.width, o.full_height = img.height;
      o.job = "the test picture";
      snprintf(name, sizeof name, "crop%d.%s", k, ext);
      path_in(c, name, paths[k], sizeof paths[k]);
      list[k] = paths[k];
      CHECK(sdr_image_write(&part, &o, paths[k], c->err, sizeof c->err) == 0, "%s", c->err);
      CHECK(sdr_image_read_info(paths[k], &back, &info, c->err, sizeof c->err) == 0, "%s",
            c->err);
      CHECK(back.width == part.width && back.height == part.height && info.x0 == b[0] &&
              info.y0 == b[1] && info.full_width == img.width &&
              info.full_height == img.height && info.is_crop && info.has_position &&
              strcmp(info.job, "the test picture") == 0,
            "%s: %dx%d at %d,%d of %dx%d, job '%s'", paths[k], back.width, back.height, info.x0,
            info.y0, info.full_width, info.full_height, info.job);
      sdr_image_free(&back);
      sdr_image_free(&part);
    }
    CHECK(sdr_merge_files(list, 3, &back, &info, c->err, sizeof c->err) == 0, "%s", c->err);
    CHECK(back.width == img.width && back.height == img.height && !info.is_crop, "merged size");
    if (f == 0) {
      size_t i;
      for (i = 0; i < (size_t)img.width * img.height * 4; i++)
        CHECK(half_close(back.rgba[i], img.rgba[i]), "merged sample %zu", i);
    }
    sdr_image_free(&back);
    CHECK(sdr_merge_files(list, 2, &back, NULL, c->err, sizeof c->err) == -1 &&
            strstr(c->err, "the crops leave a gap: 481 of the 37x23 picture's pixels") != NULL &&
            back.rgba == NULL, "gap: %s", c->err);
    CHECK(sdr_merge_files(list, 4, &back, NULL, c->err, sizeof c->err) == -1 &&
            strstr(c->err, "overlap (at pixel 5,3 of the picture)") != NULL, "overlap: %s",
          c->err);
    for (k = 0; k < 4; k++)
      unlink(paths[k]);
  }
  /* a whole image is no crop; another identity does not merge */
  sdr_write_opts_init(&o);
  path_in(c, "whole.exr", paths[0], sizeof paths[0]);
  CHECK(sdr_image_write(&img, &o, paths[0], c->err, sizeof c->err) == 0, "%s", c->err);
  CHECK(sdr_image_read_info(paths[0], &back, &info, c->err, sizeof c->err) == 0 && !info.is_crop &&
          info.job[0] == '\0', "whole image info");
  sdr_image_free(&back);
  o.job = "another";
  path_in(c, "other.exr", paths[1], sizeof paths[1]);
  CHECK(sdr_image_write(&img, &o, paths[1], c->err, sizeof c->err) == 0, "%s", c->err);
  list[0] = paths[0], list[1] = paths[1];
  CHECK(sdr_merge_files(list, 2, &back, NULL, c->err, sizeof c->err) == -1 &&
          strstr(c->err, "do not belong together") != NULL, "identity: %s", c->err);
  unlink(paths[0]);
  unlink(paths[1]);
  sdr_image_free(&img);
}

int
main(void)
{
  ctx_t c;
  const char *tmp = getenv("TMPDIR");
  memset(&c, 0, sizeof c);
  /* a closed pipe must be an error return, not a signal */
  signal(SIGPIPE, SIG_IGN);
  snprintf(c.dir, sizeof c.dir, "%s/sdray-test-image-XXXXXX", tmp && *tmp ? tmp : "/tmp");
  CHECK(mkdtemp(c.dir) != NULL, "mkdtemp %s: %s", c.dir, strerror(errno));

  test_names();
  test_srgb();
  test_exr_round_trip(&c);
  test_png_round_trip(&c);
  test_stream_identity(&c);
  test_write_errors(&c);
  test_read_errors(&c);
  test_crops(&c);

  CHECK(count_entries(&c) == 0, "scratch directory not empty at the end");
  CHECK(rmdir(c.dir) == 0, "rmdir %s", c.dir);
  printf("test_image: all checks passed\n");
  return 0;
}
