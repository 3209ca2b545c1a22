/* test_kdindex.c: rendering by interpolation with the kd-tree index (interp.h, opts.index =
 * SDR_INDEX_KDTREE) on the small smoke box: every ray accounted for, within an error bound of
 * the marched image, the same image for 1 and 2 threads (the kd-tree's refinement is per cell,
 * so the final tree does not depend on the query order), refine passes and mode none change
 * nothing but the crack counts, the leaves tile the domain (sd_kdtree_check), cracked answers on
 * an adaptive render where the sd-tree's compatible mode has none, the pixel map marks the
 * cracked answers, and the options that do not apply to the kd-tree are refused. */
#include <stdint.h>
#include <unistd.h>

#include "cli.h"
#include "interp.h"
#include "pixmap.h"
#include "render.h"
#include "render_fixtures.h"
#include "interp_check.h"

#define W 16
#define H 12
#define RPP 4

static void opts(sdr_interp_opts_t *io, sdr_index_t index, sdr_mode_t mode, int passes)
{
  sdr_interp_opts_init(io);
  io->index = index;
  io->mode = mode;
  io->passes = passes;
  io->threshold = 0.03; /* as test_interp: the compatible closure is costly */
  io->compare = 1;
}

/* One render with new trees; *keep receives the interpolator (else it is destroyed). */
static void render(const sdr_renderer_t *r, const sdr_interp_opts_t *io, int threads, run_t *out,
                   sdr_interp_t **keep)
{
  sdr_interp_t *ip;
  char err[512];
  CHECK(sdr_interp_new(r, io, &ip, err, sizeof err) == 0, "new: %s", err);
  render_interp(ip, r, threads, out);
  if (keep)
    *keep = ip;
  else
    sdr_interp_destroy(ip);
}

static int same_image(const run_t *a, const run_t *b)
{
  return memcmp(a->img.rgba, b->img.rgba, sizeof(float) * 4 * W * H) == 0;
}

/* accounted(), and every ray meeting the box compared with its march */
static void accounted_compared(const run_t *x, const char *what)
{
  accounted(x, what);
  CHECK(x->is.compared == x->is.rays, "%s: compared every ray: %lld of %lld", what,
        x->is.compared, x->is.rays);
}

/* The kd-tree against the march, and against the sd-tree's compatible mode on cracks. */
static void test_render_kd(void)
{
  sdr_scene_t s;
  sdr_renderer_t *r;
  sdr_image_t march = {0, 0, NULL};
  sdr_render_stats_t ms;
  sdr_render_opts_t o;
  sdr_interp_opts_t io;
  sdr_interp_t *ip;
  run_t kd, comp;
  char err[512];
  double avg, max;
  int c, trees = 0;
  fx_smoke_box(&s, W, H, RPP);
  CHECK(sdr_renderer_new(&s, &r, err, sizeof err) == 0, "%s", err);
  sdr_render_opts_init(&o);
  o.threads = 2;
  CHECK(sdr_render_with(r, &o, &march, &ms, err, sizeof err) == 0, "%s", err);

  opts(&io, SDR_INDEX_KDTREE, SDR_MODE_ON_DEMAND, 1);
  render(r, &io, 2, &kd, &ip);
  image_error(&kd.img, &march, &avg, &max);
  printf("kd-tree: samples %llu (%llu discarded), max depth %d, interpolated %lld/%lld, "
         "marched at depth %lld, pixel err avg %.5f max %.4f, cracked answers %lld at the "
         "answer, %llu/%llu at the end, cracked leaves %llu/%llu\n",
         (unsigned long long)kd.is.samples, (unsigned long long)kd.is.discarded_samples,
         kd.is.max_level, kd.is.interpolated, kd.is.rays, kd.is.marched_depth, avg, max,
         kd.is.hanging_answers, (unsigned long long)kd.is.cracks.cracked_answers,
         (unsigned long long)kd.is.cracks.answered,
         (unsigned long long)kd.is.cracks.cracked_leaves,
         (unsigned long long)kd.is.cracks.final_leaves);
  fflush(stdout);
  CHECK(kd.is.index == SDR_INDEX_KDTREE, "stats name the kd-tree");
  accounted_compared(&kd, "kd-tree");
  CHECK(kd.is.interpolated > kd.is.rays / 2, "most rays interpolated (%lld of %lld)",
        kd.is.interpolated, kd.is.rays);
  /* the bounds of test_interp's sd-tree modes: a leaf's per-ray error is about the threshold */
  CHECK(avg < 0.004 && max < 0.05, "pixel error avg %g max %g", avg, max);
  CHECK(kd.is.err_color_max < 0.06 && kd.is.err_opacity_max < 0.06 &&
            kd.is.err_color_sum / kd.is.rays < 0.004,
        "per-ray errors: colour avg %g max %g, opacity max %g", kd.is.err_color_sum / kd.is.rays,
        kd.is.err_color_max, kd.is.err_opacity_max);
  CHECK(kd.is.samples > 16 && kd.is.samples < (uint64_t)kd.is.rays * 20,
        "samples %llu for %lld rays", (unsigned long long)kd.is.samples, kd.is.rays);
  /* the kd-tree is not a cell complex: an adaptive render leaves cracks, and rays answered by
   * cells with a finer neighbour across a face */
  CHECK(kd.is.hanging_answers > 0 && kd.is.cracks.cracked_leaves > 0 &&
            kd.is.cracks.cracked_answers >= (uint64_t)kd.is.hanging_answers,
        "cracks: %lld answers at the answer, %llu at the end, %llu leaves", kd.is.hanging_answers,
        (unsigned long long)kd.is.cracks.cracked_answers,
        (unsigned long long)kd.is.cracks.cracked_leaves);
  CHECK(kd.is.cracks.answered == (uint64_t)kd.is.interpolated + kd.is.marched_depth,
        "the trees counted every answer: %llu, the render %lld",
        (unsigned long long)kd.is.cracks.answered, kd.is.interpolated + kd.is.marched_depth);
  for (c = 0; c < SDR_RAYMAP_CLASSES; c++) {
    const sd_kdtree_t *t = sdr_interp_kdtree(ip, c);
    CHECK(sdr_interp_tree(ip, c) == NULL, "class %d: no sd-tree", c);
    if (!t)
      continue;
    trees++;
    /* the leaves tile the domain, every final leaf meets the termination rule */
    CHECK(sd_kdtree_check(t, err, sizeof err) == SD_OK, "class %d: %s", c, err);
  }
  CHECK(trees == kd.is.trees && trees >= 1, "%d kd-trees, stats say %d", trees, kd.is.trees);
  CHECK(sdr_interp_save(ip, "/nonexistent/x", err, sizeof err) == -1 &&
            strstr(err, "kd-tree") != NULL,
        "save refused: %s", err);
  CHECK(sdr_interp_load(ip, "/nonexistent/x", err, sizeof err) == -1 &&
            strstr(err, "kd-tree") != NULL,
        "load refused: %s", err);
  CHECK(sdr_interp_dump(ip, "/nonexistent/x", NULL, err, sizeof err) == -1 &&
            strstr(err, "kd-tree") != NULL,
        "dump refused: %s", err);
  sdr_interp_destroy(ip);

  /* the same scene and threshold, the sd-tree made conforming: no ray answered by a crack */
  opts(&io, SDR_INDEX_SDTREE, SDR_MODE_COMPATIBLE, 1);
  render(r, &io, 2, &comp, NULL);
  CHECK(comp.is.index == SDR_INDEX_SDTREE, "stats name the sd-tree");
  CHECK(comp.is.hanging_answers == 0 && comp.is.cracks.cracked_answers == 0,
        "compatible sd-tree: %lld hanging answers, %llu cracked", comp.is.hanging_answers,
        (unsigned long long)comp.is.cracks.cracked_answers);
  printf("sd-tree compatible: samples %llu, hanging answers %lld\n",
         (unsigned long long)comp.is.samples, comp.is.hanging_answers);
  sdr_image_free(&kd.img);
  sdr_image_free(&comp.img);
  sdr_image_free(&march);
  sdr_renderer_destroy(r);
  sdr_scene_free(&s);
}

/* A cell splits on its own corner values alone, and a final cell never splits again, so a ray's
 * answer depends only on the final cell holding it: the image does not depend on the thread
 * count, on refine passes before the final one, nor on mode none against on_demand. */
static void test_order_independent(void)
{
  sdr_scene_t s;
  sdr_renderer_t *r;
  sdr_interp_opts_t io;
  run_t t1, t2, p2, p3, none;
  char err[512];
  fx_smoke_box(&s, W, H, RPP);
  CHECK(sdr_renderer_new(&s, &r, err, sizeof err) == 0, "%s", err);
  opts(&io, SDR_INDEX_KDTREE, SDR_MODE_ON_DEMAND, 1);
  render(r, &io, 1, &t1, NULL);
  render(r, &io, 2, &t2, NULL);
  CHECK(t1.rs.threads == 1 && t2.rs.threads == 2, "threads used: %d, %d", t1.rs.threads,
        t2.rs.threads);
  CHECK(same_image(&t1, &t2), "1 and 2 threads: the same image");
  CHECK(t1.is.discarded_samples == 0, "one thread discards no sample: %llu",
        (unsigned long long)t1.is.discarded_samples);
  /* if two threads sample a point twice (libsd counts it as discarded), it is stored once */
  CHECK(t1.is.vertices == t2.is.vertices && t1.is.nodes == t2.is.nodes &&
            t1.is.samples == t2.is.samples - t2.is.discarded_samples,
        "the same tree: vertices %llu/%llu, nodes %llu/%llu, samples %llu/%llu-%llu",
        (unsigned long long)t1.is.vertices, (unsigned long long)t2.is.vertices,
        (unsigned long long)t1.is.nodes, (unsigned long long)t2.is.nodes,
        (unsigned long long)t1.is.samples, (unsigned long long)t2.is.samples,
        (unsigned long long)t2.is.discarded_samples);
  CHECK(t1.is.err_color_max == t2.is.err_color_max && t1.is.interpolated == t2.is.interpolated,
        "the same per-ray errors");

  opts(&io, SDR_INDEX_KDTREE, SDR_MODE_ON_DEMAND, 2);
  render(r, &io, 2, &p2, NULL);
  opts(&io, SDR_INDEX_KDTREE, SDR_MODE_ON_DEMAND, 3);
  render(r, &io, 1, &p3, NULL);
  opts(&io, SDR_INDEX_KDTREE, SDR_MODE_NONE, 1);
  render(r, &io, 1, &none, NULL);
  CHECK(p2.is.passes == 2 && p3.is.passes == 3 && none.is.passes == 1 && t1.is.passes == 1,
        "passes run: %d, %d, %d, %d", t1.is.passes, p2.is.passes, p3.is.passes, none.is.passes);
  CHECK(same_image(&t1, &p2) && same_image(&t1, &p3) && same_image(&t1, &none),
        "refine passes and mode none: the one-pass image");
  CHECK(p3.is.vertices == t1.is.vertices && none.is.samples == t1.is.samples,
        "the same tree: vertices %llu/%llu", (unsigned long long)p3.is.vertices,
        (unsigned long long)t1.is.vertices);
  /* after a refine pass every neighbour is as fine as it will be: a crack is seen when the
   * final pass answers, so no answer is "cracked later" */
  CHECK((uint64_t)p2.is.hanging_answers == p2.is.cracks.cracked_answers &&
            p3.is.hanging_answers == p2.is.hanging_answers &&
            t1.is.hanging_answers <= p2.is.hanging_answers &&
            (uint64_t)t1.is.hanging_answers <= t1.is.cracks.cracked_answers,
        "refined first: %lld cracked at the answer = %llu at the end (one pass: %lld <= %llu)",
        p2.is.hanging_answers, (unsigned long long)p2.is.cracks.cracked_answers,
        t1.is.hanging_answers, (unsigned long long)t1.is.cracks.cracked_answers);
  printf("kd-tree passes 1/2/3: cracked at the answer %lld/%lld/%lld\n", t1.is.hanging_answers,
         p2.is.hanging_answers, p3.is.hanging_answers);
  sdr_image_free(&t1.img);
  sdr_image_free(&t2.img);
  sdr_image_free(&p2.img);
  sdr_image_free(&p3.img);
  sdr_image_free(&none.img);
  sdr_renderer_destroy(r);
  sdr_scene_free(&s);
}

/* The pixel map of a kd-tree render: every interpolated ray and every cracked answer is in it,
 * and each centre ray's cell key is a cell of its depth. */
static void test_pixmap(void)
{
  sdr_scene_t s;
  sdr_renderer_t *r;
  sdr_interp_opts_t io;
  sdr_interp_t *ip;
  const sdr_pixmap_t *m;
  run_t x;
  char err[512];
  long long interp = 0, cracked = 0, named = 0;
  size_t i;
  fx_smoke_box(&s, W, H, RPP);
  CHECK(sdr_renderer_new(&s, &r, err, sizeof err) == 0, "%s", err);
  opts(&io, SDR_INDEX_KDTREE, SDR_MODE_ON_DEMAND, 1);
  io.record_pixels = 1;
  render(r, &io, 2, &x, &ip);
  m = sdr_interp_pixmap(ip);
  CHECK(m != NULL && m->width == W && m->height == H && m->rays == RPP, "a map of the render");
  for (i = 0; i < (size_t)W * H; i++) {
    const sdr_pixel_rec_t *p = &m->px[i];
    interp += p->interpolated;
    cracked += p->hanging;
    if (p->key != UINT64_MAX) {
      sd_kdcell_t c;
      CHECK(sd_kdcell_from_key(p->key, &c) == 1 && c.depth == p->level,
            "pixel %zu: key %llx is a cell of depth %d", i, (unsigned long long)p->key, p->level);
      named++;
    }
  }
  CHECK(interp == x.is.interpolated, "interpolated: map %lld, stats %lld", interp,
        x.is.interpolated);
  CHECK(cracked == x.is.hanging_answers && cracked > 0, "cracked answers: map %lld, stats %lld",
        cracked, x.is.hanging_answers);
  CHECK(named > W * H / 2, "most centre rays name their cell: %lld", named);
  sdr_interp_destroy(ip);
  sdr_image_free(&x.img);
  sdr_renderer_destroy(r);
  sdr_scene_free(&s);
}

/* What the kd-tree cannot do is refused with a message that says why. */
static void test_refused(void)
{
  sdr_scene_t s;
  sdr_renderer_t *r;
  sdr_interp_opts_t io;
  sdr_interp_t *ip = NULL;
  char err[512];
  sdr_index_t ix;
  fx_smoke_box(&s, W, H, RPP);
  CHECK(sdr_renderer_new(&s, &r, err, sizeof err) == 0, "%s", err);
  opts(&io, SDR_INDEX_KDTREE, SDR_MODE_COMPATIBLE, 1);
  CHECK(sdr_interp_new(r, &io, &ip, err, sizeof err) == -1 && ip == NULL &&
            strstr(err, "conforming") != NULL,
        "kd-tree + compatible: %s", err);
  opts(&io, SDR_INDEX_KDTREE, SDR_MODE_ON_DEMAND, 1);
  io.cache_bytes = 1 << 20;
  CHECK(sdr_interp_new(r, &io, &ip, err, sizeof err) == -1 && strstr(err, "cache") != NULL,
        "kd-tree + cache: %s", err);
  opts(&io, (sdr_index_t)7, SDR_MODE_ON_DEMAND, 1);
  CHECK(sdr_interp_new(r, &io, &ip, err, sizeof err) == -1, "an unknown index");
  CHECK(sdr_index_parse("kdtree", &ix) == 0 && ix == SDR_INDEX_KDTREE, "parse kdtree");
  CHECK(sdr_index_parse("sdtree", &ix) == 0 && ix == SDR_INDEX_SDTREE, "parse sdtree");
  CHECK(sdr_index_parse("octree", &ix) == -1, "parse octree");
  CHECK(strcmp(sdr_index_name(SDR_INDEX_KDTREE), "kdtree") == 0 &&
            strcmp(sdr_index_name((sdr_index_t)9), "?") == 0,
        "names");
  sdr_renderer_destroy(r);
  sdr_scene_free(&s);
}

int main(void)
{
  test_render_kd();
  test_order_independent();
  test_pixmap();
  test_refused();
  printf("test_kdindex: ok\n");
  return 0;
}
