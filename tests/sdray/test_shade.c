/* test_shade.c: the smoke integrals against closed forms and an independent transcription of
 * the AppNote #20 loop (docs/sdray.md): homogeneous smoke under constant light (opacity
 * 1 - exp(-tau), the colour sum in closed form, both colour rules, RGB scatter), noise and
 * shadows, jitter, and the physical integrator (Beer-Lambert, phase functions, self-shadowing,
 * step-size invariance), spotlight and fade attenuation of the light term. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "geometry.h"
#include "noise.h"
#include "render_fixtures.h"
#include "shade.h"

#define PI 3.14159265358979323846

typedef struct fixture {
  sdr_scene_t s;
  sdr_geom_t *g;
  sdr_shader_t *sh;
} fixture_t;

/* Homogeneous smoke in [0,100]^3 lit by one parallel light straight from +y (colour li). */
static void setup(fixture_t *f, sdr_rgb_t li)
{
  sdr_light_t *l;
  fx_scene(&f->s);
  l = fx_light(&f->s, fx_v(0, 1000, 0), li);
  l->parallel = 1;
  l->point_at = fx_v(0, 0, 0);
  f->s.media.present = 1;
  f->s.media.box_min = fx_v(0, 0, 0);
  f->s.media.box_max = fx_v(100, 100, 100);
  f->s.media.use_noise = 0;
  f->s.media.density = 0.05;
  f->s.media.stepsize = 0.3;
  f->s.media.lightscale = 15;
  f->g = NULL;
  f->sh = NULL;
}

static void prepare(fixture_t *f)
{
  char err[200];
  sdr_shader_destroy(f->sh);
  sdr_geom_destroy(f->g);
  CHECK(sdr_geom_new(&f->s, &f->g, err, sizeof err) == 0, "geom: %s", err);
  CHECK(sdr_shader_new(&f->s, f->g, &f->sh, err, sizeof err) == 0, "shader: %s", err);
}

static void teardown(fixture_t *f)
{
  sdr_shader_destroy(f->sh);
  sdr_geom_destroy(f->g);
  sdr_scene_free(&f->s);
}

static double ch(sdr_rgb_t c, int k)
{
  return k == 0 ? c.r : k == 1 ? c.g : c.b;
}

/* Closed form of the AppNote loop for constant density rho and light li over a segment of
 * length len: samples at ss, 2 ss, ..., K ss and (when the loop took K + 1 steps) at the end;
 * the first trapezoid starts from zero, so tau_1 = rho ss / 2. */
static void appnote_closed(double rho, double ss, double len, long steps, double li, double sc,
                           int step_invariant, double *color, double *opacity)
{
  double end = len - 1e-4;
  long K = (long)floor(end / ss);
  double t1 = rho * ss / 2, t = rho * ss, tl = rho * (end - K * ss), T, C;
  CHECK(steps == K || steps == K + 1, "steps %ld for K = %ld", steps, K);
  if (!step_invariant) {
    C = li * t1 * (1 - exp(-sc * t1)) + li * t * exp(-sc * t1) * (1 - exp(-sc * (K - 1) * t));
  } else {
    C = li * t1 + li * t * exp(-sc * t1) * (1 - exp(-sc * (K - 1) * t)) / (1 - exp(-sc * t));
  }
  T = exp(-sc * (t1 + (K - 1) * t));
  if (steps == K + 1) {
    C += T * li * tl * (step_invariant ? 1.0 : 1 - exp(-sc * tl));
    T *= exp(-sc * tl);
  }
  *color = C;
  *opacity = 1 - T;
}

static void test_appnote_homogeneous(void)
{
  const double lens[] = {10.0, 37.77, 100.0, 3.0001};
  const double steps[] = {0.3, 0.1, 0.25, 1.0};
  int il, is, rule, k;
  for (rule = 0; rule < 2; rule++)
    for (il = 0; il < 4; il++)
      for (is = 0; is < 4; is++) {
        fixture_t f;
        sdr_smoke_t sm;
        long n;
        setup(&f, fx_c(1.0, 0.5, 0.25));
        f.s.media.scatter = fx_c(1.0, 2.0, 0.5);
        f.s.media.stepsize = steps[is];
        f.s.media.step_invariant = rule;
        prepare(&f);
        n = sdr_shader_segment(f.sh, fx_v(1, 5, 5), fx_v(1 + lens[il], 5, 5), &sm);
        for (k = 0; k < 3; k++) {
          double c, o;
          appnote_closed(0.05, steps[is], lens[il], n, ch(f.s.lights[0].color, k),
                         ch(f.s.media.scatter, k), rule, &c, &o);
          CHECK_NEAR(ch(sm.opacity, k), o, 1e-12, "AppNote opacity = 1 - exp(-tau)");
          CHECK_NEAR(ch(sm.color, k), 15 * c, 1e-11 * (1 + 15 * c), "AppNote colour");
        }
        teardown(&f);
      }
  /* the faithful colour rule is proportional to the step size (docs/sdray.md) */
  {
    fixture_t f;
    sdr_smoke_t a, b;
    setup(&f, fx_c(1, 1, 1));
    f.s.media.density = 0.001;
    f.s.media.stepsize = 0.2;
    prepare(&f);
    sdr_shader_segment(f.sh, fx_v(0, 5, 5), fx_v(60, 5, 5), &a);
    f.s.media.stepsize = 0.1;
    prepare(&f);
    sdr_shader_segment(f.sh, fx_v(0, 5, 5), fx_v(60, 5, 5), &b);
    CHECK_NEAR(a.color.r / b.color.r, 2.0, 0.01, "halving the step halves the AppNote colour");
    CHECK_NEAR(a.opacity.r, b.opacity.r, 2e-4, "opacity barely depends on the step");
    teardown(&f);
  }
}

/* An independent transcription of the AppNote loop (docs/sdray.md) with noise, lit-only octaves and an
 * analytic shadow: smoke box [0,20]x[0,10]x[0,10], light straight down, a slab above x in
 * [10, 30] shadowing that part. */
static void reference(const sdr_media_t *m, double li_on, sdr_vec3_t a, sdr_vec3_t b,
                      double *color, double *opacity)
{
  double D[3] = {b.x - a.x, b.y - a.y, b.z - a.z};
  double len = sqrt(D[0] * D[0] + D[1] * D[1] + D[2] * D[2]);
  double end = len - 1e-4, d = 0, ss, dtau_prev = 0, li_prev = 0, Cv = 0, Ov = 0;
  int k;
  for (k = 0; k < 3; k++)
    D[k] /= len;
  ss = m->stepsize < end - d ? m->stepsize : end - d;
  d += ss;
  while (d <= end) {
    double p[3] = {a.x + d * D[0], a.y + d * D[1], a.z + d * D[2]};
    double li = (p[0] >= 10 && p[0] <= 30) ? 0.0 : li_on;
    double q[3] = {m->freq * p[0], m->freq * p[1], m->freq * p[2]};
    double s = sdr_noise3(q[0], q[1], q[2]), dtau, tau, lt, dO;
    if (li > 0.01)
      s += 0.5 * sdr_noise3(2 * q[0], 2 * q[1], 2 * q[2]) +
           0.25 * sdr_noise3(4 * q[0], 4 * q[1], 4 * q[2]);
    dtau = m->density * sdr_smoothstep(-1, 1, m->smokevary * s);
    tau = ss / 2 * (dtau + dtau_prev);
    lt = ss / 2 * (li * dtau + li_prev * dtau_prev);
    dO = 1 - exp(-tau);
    Cv += (1 - Ov) * lt * dO;
    Ov += (1 - Ov) * dO;
    dtau_prev = dtau;
    li_prev = li;
    ss = ss < end - d ? ss : end - d;
    if (ss < 0.005)
      ss = 0.005;
    d += ss;
  }
  *color = m->lightscale * Cv;
  *opacity = Ov;
}

static void test_appnote_noise_shadow(void)
{
  fixture_t f;
  sdr_smoke_t sm;
  size_t occ;
  double c, o, lit_sum = 0;
  sdr_vec3_t a = fx_v(0.3, 5, 5), b = fx_v(19.7, 5.5, 5.2);
  setup(&f, fx_c(2, 2, 2));
  f.s.media.box_max = fx_v(20, 10, 10);
  f.s.media.use_noise = 1;
  f.s.media.density = 0.3;
  f.s.media.freq = 0.7;
  f.s.media.smokevary = 2.0;
  occ = fx_box(&f.s, fx_v(10, 11, -5), fx_v(30, 12, 15));
  fx_root(&f.s, occ);
  prepare(&f);
  sdr_shader_segment(f.sh, a, b, &sm);
  reference(&f.s.media, 2.0, a, b, &c, &o);
  CHECK_NEAR(sm.color.r, c, 1e-12, "colour vs the transcription");
  CHECK_NEAR(sm.opacity.r, o, 1e-12, "opacity vs the transcription");
  CHECK(sm.color.g == sm.color.r && sm.opacity.b == sm.opacity.r, "grey smoke is grey");
  CHECK(c > 0.01 && o > 0.05, "the case is not trivial: colour %g opacity %g", c, o);
  /* the light term itself: shadowed under the slab, lit elsewhere */
  lit_sum = sdr_shader_light(f.sh, fx_v(5, 5, 5)).r + sdr_shader_light(f.sh, fx_v(15, 5, 5)).r;
  CHECK_NEAR(lit_sum, 2.0, 0, "lit at x=5, shadowed at x=15");
  /* lit-only octaves: the field differs between lit and unlit evaluation; off = always all */
  {
    sdr_vec3_t p = fx_v(3.3, 4.4, 5.5);
    double one = sdr_smoothstep(-1, 1, 2.0 * sdr_noise3(0.7 * 3.3, 0.7 * 4.4, 0.7 * 5.5));
    CHECK_NEAR(sdr_shader_field(f.sh, p, 0), one, 1e-15, "one octave where unlit");
    CHECK(sdr_shader_field(f.sh, p, 1) != one, "three octaves where lit");
    f.s.media.lit_octaves = 0;
    prepare(&f);
    sdr_shader_segment(f.sh, a, b, &sm);
    CHECK(fabs(sm.opacity.r - o) > 1e-6, "all octaves everywhere changes the shadowed part");
  }
  teardown(&f);
}

/* Spotlights and fading lights light the smoke with POV-Ray's attenuation in every integrator:
 * full inside the cone's radius, none outside its falloff, 2 / (1 + (d / fd)^fp) with fade. */
static void test_light_attenuation(void)
{
  fixture_t f;
  sdr_light_t *l;
  double in, edge, out, dist = 1000.0 - 5.0;
  setup(&f, fx_c(1, 1, 1));
  l = &f.s.lights[0];
  l->parallel = 0;
  l->location = fx_v(50, 1000, 50);
  l->kind = SDR_LIGHT_SPOT;
  l->point_at = fx_v(50, 0, 50);
  l->radius = cos(10.0 * PI / 180.0);
  l->falloff = cos(20.0 * PI / 180.0);
  l->tightness = 0.0;
  prepare(&f);
  in = sdr_shader_light(f.sh, fx_v(50, 5, 50)).r;
  /* 15 degrees off the axis: between radius and falloff, partly lit */
  edge = sdr_shader_light(f.sh, fx_v(50 + dist * tan(15.0 * PI / 180.0), 5, 50)).r;
  out = sdr_shader_light(f.sh, fx_v(50 + dist * tan(25.0 * PI / 180.0), 5, 50)).r;
  CHECK_NEAR(in, 1.0, 1e-12, "on the spotlight's axis: full light");
  CHECK(edge > 0.05 && edge < 0.95, "between radius and falloff: partial light %g", edge);
  CHECK_NEAR(out, 0.0, 0, "outside the falloff: no light");
  l->kind = SDR_LIGHT_POINT;
  l->fade_distance = 100.0;
  l->fade_power = 2.0;
  prepare(&f);
  CHECK_NEAR(sdr_shader_light(f.sh, fx_v(50, 5, 50)).r,
             2.0 / (1.0 + (dist / 100.0) * (dist / 100.0)), 1e-12, "fade_distance, fade_power");
  teardown(&f);
}

static void test_jitter(void)
{
  fixture_t f;
  sdr_smoke_t s0, s1, s2, s3;
  sdr_vec3_t a = fx_v(0.5, 5, 5), b = fx_v(60, 5, 5);
  setup(&f, fx_c(1, 1, 1));
  f.s.media.use_noise = 1;
  f.s.media.freq = 0.5;
  f.s.media.density = 0.05;
  prepare(&f);
  sdr_shader_segment(f.sh, a, b, &s0);
  f.s.media.jitter = 1;
  f.s.media.seed = 1;
  prepare(&f);
  sdr_shader_segment(f.sh, a, b, &s1);
  sdr_shader_segment(f.sh, a, b, &s2);
  f.s.media.seed = 2;
  prepare(&f);
  sdr_shader_segment(f.sh, a, b, &s3);
  CHECK(s1.color.r == s2.color.r && s1.opacity.r == s2.opacity.r, "jitter is deterministic");
  CHECK(s1.color.r != s0.color.r && s3.color.r != s1.color.r, "seeds move the samples");
  CHECK_NEAR(s1.opacity.r, s0.opacity.r, 0.01, "jitter only shifts the samples");
  teardown(&f);
}

static double hg(double g, double c)
{
  double den = 1 + g * g - 2 * g * c;
  return (1 - g * g) / (4 * PI * den * sqrt(den));
}

static void test_physical(void)
{
  const double steps[] = {0.3, 0.07, 1.7, 25.0};
  int is, k;
  for (is = 0; is < 4; is++) {
    fixture_t f;
    sdr_smoke_t sm;
    double L = 37.3, rho = 0.04;
    setup(&f, fx_c(1.5, 1.0, 0.5));
    f.s.media.integrator = SDR_INTEGRATOR_PHYSICAL;
    f.s.media.density = rho;
    f.s.media.stepsize = steps[is];
    f.s.media.albedo = fx_c(0.8, 0.6, 0.4);
    f.s.media.scatter = fx_c(1, 2, 3);
    f.s.media.lightscale = 2;
    prepare(&f);
    sdr_shader_segment(f.sh, fx_v(1, 4, 5), fx_v(1 + L, 4, 5), &sm);
    for (k = 0; k < 3; k++) {
      double sc = ch(f.s.media.scatter, k), o = 1 - exp(-rho * sc * L);
      double c = 2 * ch(f.s.media.albedo, k) * ch(f.s.lights[0].color, k) / (4 * PI) * o;
      CHECK_NEAR(ch(sm.opacity, k), o, 1e-12, "Beer-Lambert at any step");
      CHECK_NEAR(ch(sm.color, k), c, 1e-12, "isotropic single scattering at any step");
    }
    /* Henyey-Greenstein: the ray runs along +x, the light comes from +y (cos = 0) */
    f.s.media.phase = SDR_PHASE_HG;
    f.s.media.hg_g = 0.6;
    prepare(&f);
    sdr_shader_segment(f.sh, fx_v(1, 4, 5), fx_v(1 + L, 4, 5), &sm);
    CHECK_NEAR(sm.color.r, 2 * 0.8 * 1.5 * hg(0.6, 0.0) * (1 - exp(-rho * L)), 1e-12, "HG, 90");
    /* toward the light (light from +x: the ray looks into it): forward peak */
    f.s.lights[0].location = fx_v(1000, 4, 5);
    f.s.lights[0].point_at = fx_v(0, 4, 5);
    prepare(&f);
    sdr_shader_segment(f.sh, fx_v(1, 4, 5), fx_v(1 + L, 4, 5), &sm);
    CHECK_NEAR(sm.color.r, 2 * 0.8 * 1.5 * hg(0.6, 1.0) * (1 - exp(-rho * L)), 1e-12, "HG fwd");
    /* self-shadowing: light from +y through 100 - 4 units of smoke */
    f.s.lights[0].location = fx_v(0, 1000, 0);
    f.s.lights[0].point_at = fx_v(0, 0, 0);
    f.s.media.phase = SDR_PHASE_ISOTROPIC;
    f.s.media.self_shadow = 1;
    prepare(&f);
    sdr_shader_segment(f.sh, fx_v(1, 4, 5), fx_v(1 + L, 4, 5), &sm);
    CHECK_NEAR(sm.color.r, 2 * 0.8 * 1.5 / (4 * PI) * exp(-rho * 96) * (1 - exp(-rho * L)),
               1e-12, "self-shadowed single scattering");
    CHECK_NEAR(sm.color.b,
               2 * 0.4 * 0.5 / (4 * PI) * exp(-3 * rho * 96) * (1 - exp(-3 * rho * L)), 1e-12,
               "self-shadowing per channel");
    teardown(&f);
  }
  /* heterogeneous smoke: converges as the step shrinks (the AppNote rule would halve) */
  {
    fixture_t f;
    sdr_smoke_t a, b;
    setup(&f, fx_c(1, 1, 1));
    f.s.media.integrator = SDR_INTEGRATOR_PHYSICAL;
    f.s.media.use_noise = 1;
    f.s.media.freq = 0.2;
    f.s.media.density = 0.05;
    f.s.media.stepsize = 0.1;
    prepare(&f);
    sdr_shader_segment(f.sh, fx_v(0, 5, 5), fx_v(60, 7, 5), &a);
    f.s.media.stepsize = 0.05;
    prepare(&f);
    sdr_shader_segment(f.sh, fx_v(0, 5, 5), fx_v(60, 7, 5), &b);
    CHECK_NEAR(a.color.r / b.color.r, 1.0, 1e-3, "step-size invariant colour");
    CHECK_NEAR(a.opacity.r / b.opacity.r, 1.0, 1e-3, "step-size invariant opacity");
    teardown(&f);
  }
}

static void test_edges(void)
{
  fixture_t f;
  sdr_smoke_t sm;
  char err[200];
  sdr_shader_t *bad;
  setup(&f, fx_c(1, 1, 1));
  prepare(&f);
  CHECK(sdr_shader_segment(f.sh, fx_v(1, 1, 1), fx_v(1, 1, 1), &sm) == 0 && sm.color.r == 0 &&
            sm.opacity.r == 0,
        "a zero-length segment has no smoke");
  f.s.lights[0].media_interaction = 0;
  prepare(&f);
  sdr_shader_segment(f.sh, fx_v(1, 5, 5), fx_v(50, 5, 5), &sm);
  CHECK(sm.color.r == 0 && sm.opacity.r > 0, "a light without media interaction lights nothing");
  f.s.media.stepsize = 0;
  CHECK(sdr_shader_new(&f.s, f.g, &bad, err, sizeof err) != 0 && bad == NULL, "step 0 refused");
  printf("expected error: %s\n", err);
  f.s.media.stepsize = 0.1;
  f.s.media.phase = SDR_PHASE_HG;
  f.s.media.hg_g = 1.0;
  CHECK(sdr_shader_new(&f.s, f.g, &bad, err, sizeof err) != 0, "g = 1 refused");
  teardown(&f);
}

int main(void)
{
  test_appnote_homogeneous();
  test_appnote_noise_shadow();
  test_light_attenuation();
  test_jitter();
  test_physical();
  test_edges();
  printf("test_shade: ok\n");
  return 0;
}
