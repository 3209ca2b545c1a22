/* test_pixmap.c: the pixel map (pixmap.h): what a ray's note does to its pixel, the file round
 * trip, every truncation and bit flip refused, forged records (with a recomputed checksum)
 * refused, and a render by interpolation whose map accounts for every ray the statistics count
 * and names leaves that are in the dumped tree. */
#include <stdint.h>
#include <unistd.h>

#include "interp.h"
#include "pixmap.h"
#include "render.h"
#include "render_fixtures.h"
#include "interp_check.h"
#include "sd/sd_nodes.h"

static uint64_t fnv(const unsigned char *p, size_t n)
{
  uint64_t h = 0xcbf29ce484222325ULL;
  size_t i;
  for (i = 0; i < n; i++)
    h = (h ^ p[i]) * 0x100000001b3ULL;
  return h;
}

/* Rewrite the trailing checksum after a deliberate change. */
static void reseal(unsigned char *b, size_t n)
{
  uint64_t h = fnv(b, n - 8);
  int i;
  for (i = 0; i < 8; i++)
    b[n - 8 + i] = (unsigned char)(h >> (8 * i));
}

static void test_note(void)
{
  sdr_pixmap_t m;
  char err[256];
  const sdr_pixel_rec_t *r;
  CHECK(sdr_pixmap_init(&m, 0, 3, 1, err, sizeof err) == -1, "a zero width is refused");
  CHECK(sdr_pixmap_init(&m, 3, 2, 0, err, sizeof err) == -1, "zero rays are refused");
  CHECK(sdr_pixmap_init(&m, 4, 3, 9, err, sizeof err) == 0, "%s", err);
  r = &m.px[1 * 4 + 2];
  CHECK(r->key == UINT64_MAX && r->cls == -1 && r->kind == SDR_RAY_NO_MEDIA && isnan(r->err_color),
        "a fresh record is 'no media'");
  /* pixel (2, 1): rays 0..8, the centre is ray 4 */
  sdr_pixmap_note(&m, 2, 1, 0, SDR_RAY_INTERPOLATED, 77, 4, 12, 1, 0.25f, 0.5f);
  sdr_pixmap_note(&m, 2, 1, 1, SDR_RAY_DEPTH_STOP, 78, 4, 40, 0, NAN, NAN);
  sdr_pixmap_note(&m, 2, 1, 2, SDR_RAY_INTERPOLATED, 79, 4, 13, 0, 0.75f, 0.125f);
  sdr_pixmap_note(&m, 2, 1, 3, SDR_RAY_NO_MEDIA, UINT64_MAX, -1, 0, 0, NAN, NAN);
  CHECK(r->key == UINT64_MAX && r->kind == SDR_RAY_NO_MEDIA, "only the centre ray names the leaf");
  sdr_pixmap_note(&m, 2, 1, 4, SDR_RAY_INTERPOLATED, 80, 5, 14, 0, NAN, NAN);
  sdr_pixmap_note(&m, 2, 1, 5, SDR_RAY_CLIPPED, UINT64_MAX, 5, 0, 0, NAN, NAN);
  CHECK(r->key == 80 && r->cls == 5 && r->level == 14 && r->kind == SDR_RAY_INTERPOLATED,
        "centre ray: key %llu class %d level %d kind %d", (unsigned long long)r->key, r->cls,
        r->level, r->kind);
  CHECK(r->interpolated == 3 && r->hanging == 1 && r->marched == 2,
        "counts: %d interpolated, %d hanging, %d marched", r->interpolated, r->hanging,
        r->marched);
  CHECK(r->err_color == 0.75f && r->err_opacity == 0.5f, "largest errors, NaN ignored: %g %g",
        r->err_color, r->err_opacity);
  sdr_pixmap_note(&m, 4, 0, 4, SDR_RAY_INTERPOLATED, 1, 0, 1, 0, 0, 0);
  sdr_pixmap_note(&m, -1, 0, 4, SDR_RAY_INTERPOLATED, 1, 0, 1, 0, 0, 0);
  sdr_pixmap_clear(&m);
  CHECK(r->key == UINT64_MAX && r->interpolated == 0, "clear empties the records");
  sdr_pixmap_free(&m);
  sdr_pixmap_free(&m); /* twice is harmless */
}

/* A small map with every kind of record, encoded. */
static void sample_map(sdr_pixmap_t *m)
{
  char err[256];
  int x, y, k;
  CHECK(sdr_pixmap_init(m, 5, 3, 4, err, sizeof err) == 0, "%s", err);
  m->dump_class = 4;
  m->flags = SDR_PIXMAP_ERRORS;
  m->dump_nodes = 12345;
  m->dump_vertices = 678;
  for (y = 0; y < 3; y++)
    for (x = 0; x < 5; x++)
      for (k = 0; k < 4; k++) {
        int kind = (x + y + k) % SDR_RAY_KINDS;
        int leaf = sdr_ray_kind_has_leaf(kind);
        sdr_pixmap_note(m, x, y, k, (sdr_ray_kind_t)kind, leaf ? (uint64_t)(1000 + x + 7 * y) : UINT64_MAX,
                        kind == SDR_RAY_NO_MEDIA ? -1 : (x + y) % 6, leaf ? 10 + y : 0, k & 1,
                        (float)(0.01 * x), (float)(0.02 * y));
      }
}

static void test_round_trip(void)
{
  sdr_pixmap_t m, back;
  unsigned char *buf, *b2;
  size_t n, n2, i;
  char err[256], path[256];
  const char *tmp = getenv("TMPDIR");
  sample_map(&m);
  CHECK(sdr_pixmap_encode(&m, &buf, &n, err, sizeof err) == 0, "%s", err);
  CHECK(n == SDR_PIXMAP_HEADER_BYTES + 15 * SDR_PIXMAP_RECORD_BYTES + 8, "size %zu", n);
  CHECK(sdr_pixmap_decode(&back, buf, n, "mem", err, sizeof err) == 0, "decode: %s", err);
  CHECK(back.width == 5 && back.height == 3 && back.rays == 4 && back.dump_class == 4 &&
            back.flags == SDR_PIXMAP_ERRORS && back.dump_nodes == 12345 &&
            back.dump_vertices == 678,
        "header back");
  for (i = 0; i < 15; i++) {
    const sdr_pixel_rec_t *a = &m.px[i], *b = &back.px[i];
    CHECK(a->key == b->key && a->cls == b->cls && a->kind == b->kind && a->level == b->level &&
              a->interpolated == b->interpolated && a->hanging == b->hanging &&
              a->marched == b->marched &&
              (a->err_color == b->err_color || (isnan(a->err_color) && isnan(b->err_color))) &&
              (a->err_opacity == b->err_opacity ||
               (isnan(a->err_opacity) && isnan(b->err_opacity))),
          "record %zu back", i);
  }
  /* file round trip: the same bytes */
  snprintf(path, sizeof path, "%s/test_pixmap_%d.pixels", tmp ? tmp : "/tmp", (int)getpid());
  CHECK(sdr_pixmap_write(&back, path, err, sizeof err) == 0, "write: %s", err);
  sdr_pixmap_free(&back);
  CHECK(sdr_pixmap_read(&back, path, err, sizeof err) == 0, "read: %s", err);
  CHECK(sdr_pixmap_encode(&back, &b2, &n2, err, sizeof err) == 0, "%s", err);
  CHECK(n2 == n && memcmp(buf, b2, n) == 0, "write + read + encode gives the same bytes");
  free(b2);
  sdr_pixmap_free(&back);
  remove(path);
  CHECK(sdr_pixmap_read(&back, path, err, sizeof err) == -1 && strstr(err, path) != NULL,
        "a missing file: an error naming it: %s", err);
  sdr_pixmap_free(&back);

  /* every truncation and every single bit flip is refused */
  for (i = 0; i < n; i++) {
    CHECK(sdr_pixmap_decode(&back, buf, i, "mem", err, sizeof err) == -1, "truncated to %zu", i);
    sdr_pixmap_free(&back);
  }
  for (i = 0; i < 8 * n; i++) {
    buf[i / 8] ^= (unsigned char)(1u << (i % 8));
    CHECK(sdr_pixmap_decode(&back, buf, n, "mem", err, sizeof err) == -1, "bit %zu flipped", i);
    sdr_pixmap_free(&back);
    buf[i / 8] ^= (unsigned char)(1u << (i % 8));
  }
  /* forgeries with a valid checksum: only the field checks can catch them */
  {
    static const struct {
      size_t off;
      unsigned char val;
      const char *what;
    } forged[] = {
        {8, 2, "version 2"},
        {20, 0, "zero rays"},
        {24, 6, "dumped class 6"},
        {28, 2, "unknown flag"},
        {SDR_PIXMAP_HEADER_BYTES + 8, 6, "record class 6"},
        {SDR_PIXMAP_HEADER_BYTES + 9, SDR_RAY_KINDS, "unknown kind"},
        {SDR_PIXMAP_HEADER_BYTES + 11, 1, "padding set"},
        {SDR_PIXMAP_HEADER_BYTES + 12, 5, "more rays than the pixel has"},
        {SDR_PIXMAP_HEADER_BYTES + 27, 0xbf, "a negative opacity error"},
    };
    for (i = 0; i < sizeof forged / sizeof forged[0]; i++) {
      unsigned char keep = buf[forged[i].off];
      buf[forged[i].off] = forged[i].val;
      reseal(buf, n);
      CHECK(sdr_pixmap_decode(&back, buf, n, "mem", err, sizeof err) == -1, "forged: %s",
            forged[i].what);
      sdr_pixmap_free(&back);
      buf[forged[i].off] = keep;
    }
    sdr_pixmap_free(&m);
    sample_map(&m);
    free(buf);
    CHECK(sdr_pixmap_encode(&m, &buf, &n, err, sizeof err) == 0, "%s", err);
    CHECK(sdr_pixmap_decode(&back, buf, n, "mem", err, sizeof err) == 0,
          "the restored bytes decode again: %s", err);
    sdr_pixmap_free(&back);
  }
  free(buf);
  sdr_pixmap_free(&m);
}

/* A render by interpolation keeps a map that agrees with its statistics and its dumped tree. */
/* paper: the paper's method as it stands (interp_check.h), which interpolates most rays of
 * this tiny image; else the renderer's defaults, which march most of them at the resolution
 * limit: both kinds of record appear */
static void test_render(sdr_mode_t mode, int paper)
{
  enum { W = 20, H = 15, RPP = 4 };
  sdr_scene_t s;
  sdr_renderer_t *r;
  sdr_interp_t *ip;
  sdr_interp_opts_t io;
  sdr_interp_stats_t st;
  sdr_render_opts_t ro;
  sdr_image_t img = {0, 0, NULL};
  sdr_pixmap_t m;
  sd_tree_t *tree;
  char err[512], path[256], mpath[300];
  const char *tmp = getenv("TMPDIR");
  long long interp = 0, marched = 0, hanging = 0, centre_leaves = 0;
  int cls;
  size_t i;
  fx_smoke_box(&s, W, H, RPP);
  CHECK(sdr_renderer_new(&s, &r, err, sizeof err) == 0, "%s", err);
  sdr_interp_opts_init(&io);
  if (paper)
    paper_opts(&io);
  io.mode = mode;
  io.threshold = 0.03;
  io.compare = 1;
  io.record_pixels = 1;
  CHECK(sdr_interp_new(r, &io, &ip, err, sizeof err) == 0, "%s", err);
  sdr_render_opts_init(&ro);
  ro.threads = 2;
  CHECK(sdr_interp_render(ip, r, &ro, &img, NULL, err, sizeof err) == 0, "render: %s", err);
  sdr_interp_stats(ip, &st);
  snprintf(path, sizeof path, "%s/test_pixmap_render_%d.dump", tmp ? tmp : "/tmp", (int)getpid());
  snprintf(mpath, sizeof mpath, "%s.pixels", path);
  CHECK(sdr_interp_dump(ip, path, &cls, err, sizeof err) == 0, "dump: %s", err);
  CHECK(sdr_pixmap_read(&m, mpath, err, sizeof err) == 0, "the map beside the dump: %s", err);
  CHECK(m.width == W && m.height == H && m.rays == RPP && m.dump_class == cls &&
            (m.flags & SDR_PIXMAP_ERRORS),
        "map header: %ux%u, %u rays, class %d (dumped %d)", m.width, m.height, m.rays,
        m.dump_class, cls);
  CHECK(sd_tree_load(path, NULL, &tree, err, sizeof err) == SD_OK, "load: %s", err);
  {
    sd_tree_stats_t ts;
    sd_tree_stats(tree, &ts);
    CHECK(m.dump_nodes == ts.nodes && m.dump_vertices == ts.vertices,
          "the map names its dump: %llu/%llu nodes, %llu/%llu vertices",
          (unsigned long long)m.dump_nodes, (unsigned long long)ts.nodes,
          (unsigned long long)m.dump_vertices, (unsigned long long)ts.vertices);
  }
  for (i = 0; i < (size_t)W * H; i++) {
    const sdr_pixel_rec_t *p = &m.px[i];
    interp += p->interpolated;
    marched += p->marched;
    hanging += p->hanging;
    if (p->interpolated)
      CHECK(!isnan(p->err_color) && p->err_color <= st.err_color_max + 1e-6,
            "pixel %zu: measured colour error %g <= the render's largest %g", i, p->err_color,
            st.err_color_max);
    if (p->key != UINT64_MAX && p->cls == cls) {
      const sd_node_t *nd = sd_nodes_find(sd_tree_nodes(tree), p->key);
      sd_simplex_t sx;
      CHECK(nd != NULL, "pixel %zu: its leaf %llx is a node of the dumped tree", i,
            (unsigned long long)p->key);
      CHECK(sd_simplex_from_key(p->key, &sx) == 1 && sx.level == p->level,
            "pixel %zu: level %d matches the key", i, p->level);
      centre_leaves++;
    }
  }
  CHECK(interp == st.interpolated, "interpolated rays: map %lld, stats %lld", interp,
        st.interpolated);
  CHECK(marched == st.marched_depth + st.marched_not_final + st.marched_eye_inside +
                       st.marched_clipped + st.marched_resolution,
        "marched rays: map %lld, stats %lld", marched,
        st.marched_depth + st.marched_not_final + st.marched_eye_inside + st.marched_clipped +
            st.marched_resolution);
  CHECK(hanging == st.hanging_answers, "hanging answers: map %lld, stats %lld", hanging,
        st.hanging_answers);
  CHECK(centre_leaves > W * H / 4, "most centre rays name a leaf of the dumped tree: %lld",
        centre_leaves);
  printf("mode %d%s: %lld interpolated, %lld marched, %lld hanging rays; %lld centre leaves\n",
         (int)mode, paper ? " (the paper's)" : "", interp, marched, hanging, centre_leaves);
  remove(path);
  remove(mpath);
  sd_tree_destroy(tree);
  sdr_pixmap_free(&m);
  sdr_image_free(&img);
  sdr_interp_destroy(ip);
  sdr_renderer_destroy(r);
  sdr_scene_free(&s);
}

int main(void)
{
  test_note();
  test_round_trip();
  test_render(SDR_MODE_ON_DEMAND, 1);
  test_render(SDR_MODE_NONE, 1);
  test_render(SDR_MODE_COMPATIBLE, 1);
  test_render(SDR_MODE_ON_DEMAND, 0);
  test_render(SDR_MODE_COMPATIBLE, 0);
  printf("test_pixmap: ok\n");
  return 0;
}
