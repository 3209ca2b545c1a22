/* test_parser.c: the scene language (lexer.c, parser.c and its layers parse_*.c).
 *
 *  - golden files: every .sds file in tests/sdray/parser/ is parsed; its dump (sdr_scene_print) must
 *    equal NAME.out, or its error message NAME.err. SDR_REGEN=1 rewrites those files instead of
 *    comparing (review the diff before committing them);
 *  - one test per error message: err_cases below, each with its exact text, and a check that
 *    every message format in the parser's files and lexer.c is provoked by some case or golden
 *    .err file;
 *  - expressions (precedence, functions, types), includes (relative paths, depth limit, cycles),
 *    and the structure of what the parser builds (CSG child lists, inherited materials,
 *    transforms folded into CSG children, copies of declared objects).
 * Run from the repository root.
 */
#include "lexer.h"
#include "parser.h"
#include "scene.h"

#include <dirent.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#define GOLDEN_DIR "tests/sdray/parser"
#define SDR_TEST_PI 3.14159265358979323846

#define SDR_TEST_COUNT_FAILURES
#include "check.h"

/* ---- helpers ---------------------------------------------------------------------------- */

static char *read_all(const char *path, size_t *len)
{
  FILE *f = fopen(path, "rb");
  char *buf = NULL;
  size_t n = 0, cap = 0, got;
  if (f == NULL) return NULL;
  do {
    if (n + 4096 + 1 > cap) {
      cap = (n + 4096 + 1) * 2;
      buf = realloc(buf, cap);
      if (buf == NULL) {
        fclose(f);
        return NULL;
      }
    }
    got = fread(buf + n, 1, 4096, f);
    n += got;
  } while (got > 0);
  fclose(f);
  buf[n] = '\0';
  if (len) *len = n;
  return buf;
}

static int write_all(const char *path, const char *text)
{
  FILE *f = fopen(path, "wb");
  int ok;
  if (f == NULL) return -1;
  ok = fputs(text, f) >= 0;
  ok = (fclose(f) == 0) && ok;
  return ok ? 0 : -1;
}

/* The dump of a scene as a malloc'd string. */
static char *dump(const sdr_scene_t *s)
{
  char *buf = NULL;
  size_t len = 0;
  FILE *f = open_memstream(&buf, &len);
  if (f == NULL) return NULL;
  sdr_scene_print(s, f);
  fclose(f);
  return buf;
}

/* Parse src as "t.sds"; returns 0/-1 and the message. */
static int parse(const char *src, sdr_scene_t *s, char *err, size_t errlen)
{
  return sdr_scene_parse("t.sds", src, strlen(src), s, err, errlen);
}

/* The message part of "file:line:col: error: MESSAGE". */
static const char *message_of(const char *err)
{
  const char *m = strstr(err, ": error: ");
  return m ? m + 9 : err;
}

/* ---- golden files ----------------------------------------------------------------------- */

static char golden_errors[64][1100]; /* the .err texts, for the message coverage check */
static int n_golden_errors;

static void test_golden(void)
{
  DIR *d = opendir(GOLDEN_DIR);
  struct dirent *e;
  int regen = getenv("SDR_REGEN") != NULL, count = 0;
  CHECK(d != NULL, "golden directory exists");
  if (d == NULL) return;
  while ((e = readdir(d)) != NULL) {
    char path[512], out_path[512], err_path[512], err[1024];
    size_t n = strlen(e->d_name);
    sdr_scene_t s;
    int rc;
    char *want_out, *want_err;
    if (n < 5 || strcmp(e->d_name + n - 4, ".sds") != 0) continue;
    snprintf(path, sizeof path, "%s/%s", GOLDEN_DIR, e->d_name);
    snprintf(out_path, sizeof out_path, "%s/%.*s.out", GOLDEN_DIR, (int)(n - 4), e->d_name);
    snprintf(err_path, sizeof err_path, "%s/%.*s.err", GOLDEN_DIR, (int)(n - 4), e->d_name);
    count++;
    {
      /* NAME.anim beside it: the animation clock to parse with (clock, clock_delta, clock_on,
       * frame_number, initial_clock, final_clock, initial_frame, final_frame) */
      char anim_path[512], *at;
      sdr_anim_t an;
      snprintf(anim_path, sizeof anim_path, "%s/%.*s.anim", GOLDEN_DIR, (int)(n - 4), e->d_name);
      sdr_anim_init(&an);
      at = read_all(anim_path, NULL);
      if (at != NULL) {
        int k = sscanf(at, "%lf %lf %d %d %lf %lf %d %d", &an.clock, &an.clock_delta, &an.clock_on,
                       &an.frame_number, &an.initial_clock, &an.final_clock, &an.initial_frame,
                       &an.final_frame);
        CHECK(k == 8, anim_path);
        free(at);
      }
      rc = sdr_scene_load_anim(path, &an, &s, err, sizeof err);
    }
    want_out = read_all(out_path, NULL);
    want_err = read_all(err_path, NULL);
    if (regen) {
      char *got = rc == 0 ? dump(&s) : NULL;
      if (rc == 0) {
        write_all(out_path, got);
        remove(err_path);
      } else {
        char line[1100];
        snprintf(line, sizeof line, "%s\n", err);
        write_all(err_path, line);
        remove(out_path);
        if (n_golden_errors < 64) snprintf(golden_errors[n_golden_errors++], 1100, "%s", line);
      }
      printf("regenerated %s\n", rc == 0 ? out_path : err_path);
      free(got);
    } else if (want_out != NULL) {
      char *got = rc == 0 ? dump(&s) : NULL;
      if (rc != 0) fprintf(stderr, "%s: unexpected error: %s\n", path, err);
      CHECK(rc == 0, path);
      if (got && strcmp(got, want_out) != 0) {
        fprintf(stderr, "%s: dump differs from %s; got:\n%s", path, out_path, got);
        CHECK(0, "golden dump");
      }
      free(got);
    } else if (want_err != NULL) {
      char line[1100];
      snprintf(line, sizeof line, "%s\n", err);
      if (rc == 0) fprintf(stderr, "%s: parsed, but %s expects an error\n", path, err_path);
      CHECK(rc != 0, path);
      if (rc != 0 && strcmp(line, want_err) != 0) {
        fprintf(stderr, "%s: error differs:\n got  %s want %s", path, line, want_err);
        CHECK(0, "golden error");
      }
      if (n_golden_errors < 64) snprintf(golden_errors[n_golden_errors++], 1100, "%s", want_err);
    } else {
      fprintf(stderr, "%s: no .out or .err beside it (run with SDR_REGEN=1)\n", path);
      CHECK(0, "golden file present");
    }
    free(want_out);
    free(want_err);
    sdr_scene_free(&s);
  }
  closedir(d);
  CHECK(count >= 8, "golden scenes found");
}

/* ---- one test per error message --------------------------------------------------------- */

typedef struct err_case {
  const char *src;
  const char *want; /* the whole message */
} err_case_t;

static const err_case_t err_cases[] = {
    /* lexer */
    {"# 5", "t.sds:1:1: error: '#' must be followed by a directive name near '#'"},
    {"#declare Abcdefghijabcdefghijabcdefghijabcdefghijabcdefghijabcdefghijabcd = 1;",
     "t.sds:1:10: error: identifier too long (max 63 characters) near "
     "'Abcdefghijabcdefghijabcdefghijabcdef...'"},
    {"box $", "t.sds:1:5: error: invalid character near '$'"},
    {"box { 0, 1 }\n\x01", "t.sds:2:1: error: invalid character near '\\x01'"},
    {"#declare A = 1e+;", "t.sds:1:14: error: malformed number near '1e+'"},
    {"#declare A = 2x;", "t.sds:1:14: error: malformed number near '2x'"},
    {"box {\n /* a /* b */ c", "t.sds:2:2: error: missing '*/' to close the comment opened at "
                              "line 2 near '/*'"},
    {"#include \"abc", "t.sds:1:10: error: missing '\"' to close the string near '\"'"},
    {"#declare A = 1e999;", "t.sds:1:14: error: number out of range near '1e999'"},
    {"#declare A = "
     "1.00000000000000000000000000000000000000000000000000000000000000000000000;",
     "t.sds:1:14: error: number too long near '1.00000000000000000000000000000000000000'"},
    {"#foo", "t.sds:1:1: error: unknown directive near '#foo'"},
    /* structure */
    {"box { <0,0,0>, <1,1,1> ",
     "t.sds:1:24: error: missing '}' to close 'box' opened at line 1"},
    {"camera {\n location <0, 0,\n", "t.sds:3:1: error: missing '>' to close '<' opened at "
                                    "line 2"},
    {"union { box { 0, 1 } translate x box { 0, 1 } }",
     "t.sds:1:34: error: objects must come before the modifiers in 'union' near 'box'"},
    {"union { }", "t.sds:1:9: error: 'union' needs at least one object near '}'"},
    {"camera { box }", "t.sds:1:10: error: keyword not allowed in 'camera' near 'box'"},
    {"box { 0, 1 interior { media { photons 40 } } }",
     "t.sds:1:31: error: unknown keyword in 'media' near 'photons'"},
    {"camera { 5 }", "t.sds:1:10: error: unexpected token in 'camera' near '5'"},
    {"light_source <0, 0, 0>", "t.sds:1:14: error: expected '{' near '<'"},
    {"render { mode fast }",
     "t.sds:1:15: error: expected 'march', 'compatible', 'on_demand' or 'none' near 'fast'"},
    /* directives */
    {"#end", "t.sds:1:1: error: '#end' without '#if', '#while' or '#for' near '#end'"},
    {"#for (I, 1, 2, 0) #end", "t.sds:1:16: error: the '#for' step must not be 0 near '0'"},
    {"#for (I, 1, 2) #undef I #end",
     "t.sds:1:25: error: the '#for' variable 'I' is no longer a float near '#end'"},
    {"#for (I, 0, 1e9) #end", "t.sds:1:18: error: '#for' loop ran more than 100000 times near "
                              "'#end'"},
    {"#else", "t.sds:1:1: error: '#else' without '#if' near '#else'"},
    {"#if (1) box { 0, 1 }", "t.sds:1:21: error: missing '#end' to close '#if' opened at line 1"},
    {"#if 1 #end", "t.sds:1:5: error: expected '(' after '#if' near '1'"},
    {"#declare 5 = 1;", "t.sds:1:10: error: expected an identifier near '5'"},
    {"#declare A = 1 box { 0, 1 }",
     "t.sds:1:16: error: expected ';' after the value of 'A' near 'box'"},
    {"#version 3.7 box { 0, 1 }", "t.sds:1:14: error: expected ';' after '#version' near 'box'"},
    {"#include foo", "t.sds:1:10: error: expected a file name string after '#include' near 'foo'"},
    {"#include \"no/such/file.inc\"",
     "t.sds:1:10: error: cannot open 'no/such/file.inc': No such file or directory near "
     "'\"no/such/file.inc\"'"},
    {"#declare I = 0; #while (I < 1e6) #declare I = I + 1; #end",
     "t.sds:1:54: error: '#while' loop ran more than 100000 times near '#end'"},
    /* expressions and types */
    {"camera { location Foo }", "t.sds:1:19: error: undeclared identifier near 'Foo'"},
    {"camera { location }", "t.sds:1:19: error: expected an expression near '}'"},
    {"camera { angle <1, 2, 3> }", "t.sds:1:16: error: expected a float, found a vector near '<'"},
    {"box { 0, 1 translate rgb 1 }",
     "t.sds:1:22: error: expected a vector, found a colour near 'rgb'"},
    {"#declare B = box { 0, 1 } box { 0, 1 pigment { B } }",
     "t.sds:1:48: error: expected a colour, found an object near 'B'"},
    {"#declare B = box { 0, 1 } #declare C = B + 1;",
     "t.sds:1:42: error: an object cannot be used in an expression near '+'"},
    {"#declare A = <1, 2, 3> + rgb 1;",
     "t.sds:1:24: error: cannot combine a vector and a colour near '+'"},
    {"#declare A = <1, 2, 3> + <1, 2, 3, 4>;",
     "t.sds:1:24: error: cannot combine a vector and a 4-component vector near '+'"},
    {"#declare A = <1, 2>;", "t.sds:1:14: error: a vector needs 3 to 5 components near '<'"},
    {"#declare A = <1, 2, 3, 4, 5, 6>;",
     "t.sds:1:30: error: a vector has at most 5 components near '6'"},
    {"#declare A = <1, 2 3>;", "t.sds:1:20: error: expected ',' or '>' near '3'"},
    {"#declare A = (1 2);", "t.sds:1:17: error: expected ')' near '2'"},
    {"#declare A = sin(1 2);", "t.sds:1:20: error: expected ',' or ')' near '2'"},
    {"#declare A = sin(1, 2);",
     "t.sds:1:14: error: wrong number of arguments to 'sin' (expects 1) near 'sin'"},
    {"#declare A = max(1,2,3,4,5,6,7,8,9,10,11,12,13,14,15,16,17);",
     "t.sds:1:57: error: too many arguments to 'max' (max 16) near '17'"},
    {"#declare A = rgb <1, 2, 3, 4>;",
     "t.sds:1:18: error: 'rgb' needs a float or a 3-component vector, found a 4-component "
     "vector near '<'"},
    {"#declare A = <1, 2, 3>.red;", "t.sds:1:24: error: not a component of a vector near 'red'"},
    {"#declare A = 1 & 2;",
     "t.sds:1:16: error: comparisons, '&', '|' and '?:' must be inside parentheses near '&'"},
    {"#declare A = 1 / (2 - 2);", "t.sds:1:16: error: division by zero near '/'"},
    {"#declare A = mod(1, 0);", "t.sds:1:14: error: division by zero near 'mod'"},
    {"#declare A = 1e300 * 1e300;", "t.sds:1:20: error: result is not a finite number near '*'"},
    {"#declare A = sqrt(-1);",
     "t.sds:1:14: error: result of 'sqrt' is not a finite number near 'sqrt'"},
    {"#declare A = vnormalize(0);",
     "t.sds:1:14: error: cannot normalize a zero vector near 'vnormalize'"},
    /* objects */
    {"#declare A = 1; object { A }",
     "t.sds:1:26: error: expected an object, found a float near 'A'"},
    {"object { 5 }", "t.sds:1:10: error: expected an object or an object identifier near '5'"},
    {"sphere { 0, 0 }", "t.sds:1:13: error: the sphere radius must be > 0 near '0'"},
    {"plane { 0, 1 }", "t.sds:1:1: error: the plane normal must not be zero near 'plane'"},
    {"box { 0, 1 scale <1, 0, 1> }", "t.sds:1:18: error: scale by zero near '<'"},
    {"box { 0, 1 matrix <0,0,0, 0,0,0, 0,0,0, 0,0,0> }",
     "t.sds:1:19: error: singular matrix near '<'"},
    {"box { 0, 1 matrix <1,0,0, 0,1,0, 0,0,1, 0,0 0> }",
     "t.sds:1:45: error: expected ',' near '0'"},
    {"box { 0, 1 matrix <1,0,0, 0,1,0, 0,0,1, 0,0,0 0> }",
     "t.sds:1:47: error: expected '>' near '0'"},
    {"box { 0, 1 pigment { } }", "t.sds:1:22: error: expected a colour near '}'"},
    {"box { 0, 1 pigment { rgbf 0.5 } }",
     "t.sds:1:22: error: filter (rgbf) is not supported; use transmit (rgbt) near 'rgbf'"},
    {"#declare F = 1; box { 0, 1 finish { F } }",
     "t.sds:1:37: error: expected a finish, found a float near 'F'"},
    {"box { 0, 1 finish { ambient -1 } }", "t.sds:1:29: error: 'ambient' must be >= 0 near '-'"},
    /* media: the AppNote shader (its keywords, or integrator appnote) */
    {"sphere { 0, 1 interior { media { stepsize 1 } } }",
     "t.sds:1:15: error: the AppNote shader's media needs a box container near 'interior'"},
    {"union { box { 0, 1 interior { media { stepsize 1 } } } }",
     "t.sds:1:20: error: the media box must be a top-level object (not in a CSG or #declare) "
     "near 'interior'"},
    {"box { 0, 1 interior { media { stepsize 1 } } rotate y * 10 }",
     "t.sds:1:46: error: the media box must stay axis-aligned: no 'rotate' or 'matrix' near "
     "'rotate'"},
    {"box { 0, 1 pigment { rgb 1 } interior { media { integrator appnote } } }",
     "t.sds:1:1: error: the media box must be fully transparent (pigment { rgbt 1 } or none) "
     "near 'box'"},
    {"box { 0, 1 interior { media { stepsize 1 } } }\nbox { 0, 1 interior { media { stepsize 1 } } }",
     "t.sds:2:23: error: only one media volume is supported (the first is at line 1) near "
     "'media'"},
    {"box { 0, 1 interior { media { stepsize 1 } } }\nbox { 0, 1 hollow interior { media { } } }",
     "t.sds:2:30: error: the AppNote shader (line 1) and POV-Ray media cannot be mixed in one "
     "scene near 'media'"},
    {"box { 0, 1 hollow interior { media { } } }\nbox { 0, 1 interior { media { stepsize 1 } } }",
     "t.sds:2:23: error: the AppNote shader and POV-Ray media (line 1) cannot be mixed in one "
     "scene near 'media'"},
    {"box { 0, 1 interior { media { stepsize 1 absorption 1 } } }",
     "t.sds:1:42: error: this is POV-Ray media, but the block also uses the AppNote shader's "
     "keywords (from line 1): write 'integrator pov' and drop them, or drop this one near "
     "'absorption'"},
    {"box { 0, 1 interior { media { stepsize 1 density { bozo } } } }",
     "t.sds:1:52: error: density patterns, maps and turbulence need POV-Ray media (the AppNote "
     "shader's density block takes the noise items only) near 'bozo'"},
    {"box { 0, 1 interior { media { integrator pov lightscale 2 } } }",
     "t.sds:1:46: error: this keyword belongs to sdray's AppNote shader, not to POV-Ray media "
     "(write 'integrator appnote' to use the shader) near 'lightscale'"},
    {"box { 0, 1 interior { media { integrator pov density { smokevary 2 } } } }",
     "t.sds:1:56: error: this keyword belongs to sdray's AppNote shader, not to POV-Ray media "
     "(write 'integrator appnote' to use the shader) near 'smokevary'"},
    {"box { 0, 1 interior { media { density { freq 0 } } } }",
     "t.sds:1:41: error: 'freq' must be > 0 near 'freq'"},
    {"box { 0, 1 interior { media { scattering { 2, 1 } stepsize 1 } } }",
     "t.sds:1:44: error: the AppNote shader takes scattering type 1 (isotropic) or 5 "
     "(Henyey-Greenstein) only near '2'"},
    /* POV-Ray media */
    {"box { 0, 1 interior { media { scattering { 6, 1 } } } }",
     "t.sds:1:44: error: scattering type must be 1 (isotropic), 2 (Mie hazy), 3 (Mie murky), "
     "4 (Rayleigh) or 5 (Henyey-Greenstein) near '6'"},
    {"box { 0, 1 interior { media { scattering { 1, 1 eccentricity 0.5 } } } }",
     "t.sds:1:49: error: 'eccentricity' needs scattering type 5 (Henyey-Greenstein) near "
     "'eccentricity'"},
    {"box { 0, 1 interior { media { samples 10, 5 } } }",
     "t.sds:1:43: error: the maximum number of samples must not be below the minimum near '5'"},
    {"box { 0, 1 interior { media { confidence 1 } } }",
     "t.sds:1:42: error: 'confidence' must be between 0 and 1 (exclusive) near '1'"},
    {"box { 0, 1 interior { media { ratio 0 } } }",
     "t.sds:1:37: error: 'ratio' must be between 0 and 1 (exclusive) near '0'"},
    {"box { 0, 1 interior { media { density { spherical color_map { [0.5 rgb 1] [0.2 rgb 0] } } "
     "} } }",
     "t.sds:1:76: error: map entries must be in increasing order near '0.2'"},
    {"box { 0, 1 interior { media { density { spherical color_map { } } } } }",
     "t.sds:1:51: error: 'color_map' needs at least one entry near 'color_map'"},
    {"box { 0, 1 interior { media { density { spherical color_map { [0 rgb 1 } } } } }",
     "t.sds:1:72: error: expected ']' near '}'"},
    {"box { 0, 1 interior { media { density { bozo interpolate 1 } } } }",
     "t.sds:1:46: error: 'interpolate' needs a 'density_file' pattern near 'interpolate'"},
    {"box { 0, 1 interior { media { density { density_file png \"x\" } } } }",
     "t.sds:1:54: error: expected 'df3' or 'vdb' after 'density_file' near 'png'"},
    {"box { 0, 1 interior { media { density { density_file vdb \"x\" grid 1 } } } }",
     "t.sds:1:67: error: expected a grid name string near '1'"},
    {"box { 0, 1 interior { media { density { density_file vdb \"x\" emission_grid 1 } } } }",
     "t.sds:1:76: error: expected a grid name string near '1'"},
    {"union { box { 0, 1 hollow interior { media { } } } }",
     "t.sds:1:27: error: a media container must be a top-level object (not inside a CSG) near "
     "'interior'"},
    {"box { 0, 1 pigment { rgb 1 } hollow interior { media { } } }",
     "t.sds:1:37: error: a media container must be fully transparent (pigment { rgbt 1 }) near "
     "'interior'"},
    {"plane { y, 0 pigment { rgbt 1 } hollow interior { media { } } }",
     "t.sds:1:40: error: a media container must be bounded (intersect a plane with a box) near "
     "'interior'"},
    {"box { 0, 1 hollow interior { media { } ior 1.5 } }",
     "t.sds:1:44: error: refraction is not supported ('ior' must be 1) near '1.5'"},
    {"#declare D = density { smokevary 2 }",
     "t.sds:1:24: error: a declared density is POV-Ray's: this keyword belongs to sdray's "
     "AppNote shader near 'smokevary'"},
    {"#declare M = media { stepsize 1 }",
     "t.sds:1:14: error: a declared media must be POV-Ray media (the AppNote shader's media "
     "goes directly in its box) near 'media'"},
    {"box { 0, 1 interior { media { stepsize 0 } } }",
     "t.sds:1:40: error: 'stepsize' must be > 0 near '0'"},
    {"box { 0, 1 interior { media { scatter <1, -1, 1> } } }",
     "t.sds:1:39: error: 'scatter' components must be >= 0 near '<'"},
    {"box { 0, 1 interior { media { albedo 2 } } }",
     "t.sds:1:38: error: 'albedo' components must be in 0..1 near '2'"},
    {"box { 0, 1 interior { media { phase hg 1 } } }",
     "t.sds:1:40: error: 'hg' must be between -1 and 1 (exclusive) near '1'"},
    {"box { 0, 1 interior { media { integstart 5 integend 2 } } }",
     "t.sds:1:23: error: 'integend' must be greater than 'integstart' near 'media'"},
    {"box { 0, 1 interior { media { scattering { 1, 1 extinction 0.5 } stepsize 1 } } }",
     "t.sds:1:60: error: only 'extinction 1' is supported (the AppNote extinction is "
     "'density') near '0.5'"},
    {"box { 0, 1 interior { media { octaves 2.5 } } }",
     "t.sds:1:39: error: 'octaves' must be an integer in 1..16 near '2.5'"},
    /* camera, lights, settings */
    {"camera { angle 180 }",
     "t.sds:1:16: error: 'angle' must be between 0 and 180 (exclusive) near '180'"},
    {"camera { look_at 0 }",
     "t.sds:1:1: error: the camera 'look_at' equals its 'location' near 'camera'"},
    {"camera { }\ncamera { }",
     "t.sds:2:1: error: only one camera is allowed (the first is at line 1) near 'camera'"},
    {"light_source { 0, rgbt 1 }",
     "t.sds:1:19: error: expected a colour without filter or transmit near 'rgbt'"},
    {"light_source { 0, 1 point_at x }",
     "t.sds:1:21: error: 'point_at' needs 'parallel', 'spotlight' or 'cylinder' near "
     "'point_at'"},
    {"light_source { x, 1 parallel point_at x }",
     "t.sds:1:1: error: the light's 'point_at' equals its location near 'light_source'"},
    {"light_source { 0, 1 spotlight }",
     "t.sds:1:1: error: the light's 'point_at' equals its location near 'light_source'"},
    {"light_source { 0, 1 radius 5 }",
     "t.sds:1:21: error: 'radius' needs 'spotlight' or 'cylinder' before it near 'radius'"},
    {"light_source { 0, 1 cylinder point_at y falloff 0 }",
     "t.sds:1:1: error: a cylinder light needs 'falloff' > 0 near 'light_source'"},
    /* shapes */
    {"torus { 1, 0 }", "t.sds:1:9: error: the torus radii must be > 0 near '1'"},
    {"cylinder { 0, 0, 1 }", "t.sds:1:1: error: the cylinder's two end points must differ near "
                             "'cylinder'"},
    {"cylinder { 0, y, 0 }", "t.sds:1:18: error: the cylinder radius must be > 0 near '0'"},
    {"cone { 0, 0, y, 0 }", "t.sds:1:11: error: the cone radii must be >= 0 and not both 0 near "
                            "'0'"},
    /* macros */
    {"#macro 5", "t.sds:1:8: error: expected the macro's name near '5'"},
    {"#macro M(1) #end", "t.sds:1:10: error: expected a parameter name near '1'"},
    {"#macro M(A,B,C,D,E,F,G,H,I,J,K,L,M2,N,O,P,Q) #end",
     "t.sds:1:43: error: too many macro parameters (max 16) near 'Q'"},
    {"#macro M(A) #end\nM(1, 2)",
     "t.sds:2:6: error: too many arguments to macro 'M' (it takes 1) near '2'"},
    {"#macro M(A, B) #end\nM(1)", "t.sds:2:1: error: macro 'M' takes 2 arguments, not 1 near 'M'"},
    {"#macro M() M() #end\nM()",
     "t.sds:1:12: error: macro calls and #include nested too deeply (max 16) near 'M'"},
    {"#declare B = box { 0, 1 hollow interior { media { } } }\n"
     "box { 0, 1 hollow interior { media { } } }\nobject { B interior { media { } } }",
     "t.sds:3:23: error: one interior per object near 'media'"},
    {"render { width 0 }", "t.sds:1:16: error: 'width' must be an integer in 1..16384 near '0'"},
    {"render { rays 8 }",
     "t.sds:1:15: error: 'rays' must be a perfect square in 1..1024 (1, 4, 9, 16, ...) near "
     "'8'"},
    {"render { threshold 0 }", "t.sds:1:20: error: 'threshold' must be > 0 near '0'"},
    {"render { depth 52 }", "t.sds:1:16: error: 'depth' must be an integer in 1..51 near '52'"},
    /* huge values are refused without overflowing an int on the way (found by fuzzing) */
    {"render { width 4e137 }",
     "t.sds:1:16: error: 'width' must be an integer in 1..16384 near '4e137'"},
    {"render { rays 4e137 }",
     "t.sds:1:15: error: 'rays' must be a perfect square in 1..1024 (1, 4, 9, 16, ...) near "
     "'4e137'"},
    /* the animation clock is read-only */
    {"#local frame_number = 2;", "t.sds:1:8: error: 'frame_number' is set by the animation "
                                 "(--clock, --frames) and cannot be changed near 'frame_number'"},
    {"#undef clock_delta", "t.sds:1:8: error: 'clock_delta' is set by the animation (--clock, "
                           "--frames) and cannot be changed near 'clock_delta'"},
    {"#for (clock, 1, 2) #end", "t.sds:1:7: error: 'clock' is set by the animation (--clock, "
                                "--frames) and cannot be changed near 'clock'"},
};

#define N_ERR_CASES (sizeof err_cases / sizeof err_cases[0])

/* Cases whose source is generated: nesting limits and sizes. */
/* Values that are each in range but overflow together inside the shader, or make the noise
 * degenerate: refused at the media keyword with file:line:col, not rendered as NaN pixels. And a
 * NUL byte inside a string (an #include name would be cut short at it). */
static void test_number_ranges(char generated[][1024], int *ng)
{
  static const struct {
    const char *media, *want;
  } cases[] = {
      {"density 5 frequency 1e100", "t.sds:1:57: error: the noise is too fine for the media box: "
                                    "its coordinates reach 4e+100"},
      {"density 5 density { scale 1e-300 }", "t.sds:1:57: error: the noise is too fine"},
      {"density 5 frequency 1e15 lacunarity 10 octaves 3", "t.sds:1:57: error: the noise is too "
                                                           "fine"},
      {"density 5 gain 1e30 octaves 16", "t.sds:1:57: error: 'gain' 1e+30 over 16 octaves"},
      {"density 1e306 lightscale 1e10", "t.sds:1:57: error: the media's numbers overflow "
                                        "together"},
      {"density 1 scatter <1e300, 1, 1>", "t.sds:1:57: error: the media's numbers overflow"},
  };
  char src[512], err[1024];
  sdr_scene_t s;
  size_t i;
  for (i = 0; i < sizeof cases / sizeof cases[0]; i++) {
    snprintf(src, sizeof src, "light_source { <0, 5, 0> rgb 1 } box { -1, 1 interior { media { "
                              "%s } } }", cases[i].media);
    CHECK(parse(src, &s, err, sizeof err) != 0, cases[i].media);
    CHECK(strncmp(err, cases[i].want, strlen(cases[i].want)) == 0, err);
    snprintf(generated[(*ng)++], 1024, "%s", err);
  }
  /* near the limits, but finite: accepted (the renderer's own check catches what remains) */
  CHECK(parse("box { -1, 1 interior { media { density 5 frequency 1e9 gain 1e30 } } }", &s, err,
              sizeof err) == 0, err);
  sdr_scene_free(&s);
  {
    /* a FIFO nobody writes to: an error, not an empty scene (and no wait at the open) */
    char dir[] = "/tmp/test_parser.XXXXXX", fifo[64];
    CHECK(mkdtemp(dir) != NULL, "mkdtemp");
    snprintf(fifo, sizeof fifo, "%s/f.sds", dir);
    CHECK(mkfifo(fifo, 0600) == 0, "mkfifo");
    CHECK(sdr_scene_load(fifo, &s, err, sizeof err) != 0, "a FIFO without a writer accepted");
    CHECK(strstr(err, "a pipe or FIFO that gave nothing") != NULL, err);
    snprintf(generated[(*ng)++], 1024, "%s", err);
    sdr_scene_free(&s);
    unlink(fifo);
    rmdir(dir);
  }
  {
    static const char nul[] = "#include \"a.sds\0junk\"\n";
    CHECK(sdr_scene_parse("t.sds", nul, sizeof nul - 1, &s, err, sizeof err) != 0,
          "a NUL byte in a string accepted");
    CHECK(strcmp(err, "t.sds:1:10: error: NUL byte in a string near '\"'") == 0, err);
    snprintf(generated[(*ng)++], 1024, "%s", err);
  }
}

static void test_limits(char generated[][1024], int *ng)
{
  char *src = malloc(70000), err[1024];
  sdr_scene_t s;
  int i;
  size_t n;
  /* a colour map of 65 entries, a media of 17 density blocks */
  strcpy(src, "box { 0, 1 interior { media { density { spherical color_map {");
  for (i = 0; i < 65; i++) sprintf(src + strlen(src), " [%d rgb 1]", i);
  strcat(src, " } } } } }");
  CHECK(parse(src, &s, err, sizeof err) != 0, "long map refused");
  CHECK(strcmp(err, "t.sds:1:758: error: too many map entries (max 64) near '64'") == 0, err);
  snprintf(generated[(*ng)++], 1024, "%s", err);
  strcpy(src, "box { 0, 1 interior { media {");
  for (i = 0; i < 17; i++) strcat(src, " density { spherical }");
  strcat(src, " } } }");
  CHECK(parse(src, &s, err, sizeof err) != 0, "17 density blocks refused");
  CHECK(strcmp(err, "t.sds:1:383: error: too many density blocks in one media (max 16) near "
                    "'density'") == 0,
        err);
  snprintf(generated[(*ng)++], 1024, "%s", err);
  /* blocks: 65 nested unions */
  src[0] = '\0';
  for (i = 0; i < 65; i++) strcat(src, "union {");
  CHECK(parse(src, &s, err, sizeof err) != 0, "block nesting refused");
  CHECK(strcmp(err, "t.sds:1:449: error: blocks nested too deeply (max 64) near 'union'") == 0,
        err);
  snprintf(generated[(*ng)++], 1024, "%s", err);
  /* expressions: 65 nested parentheses */
  strcpy(src, "#declare A = ");
  for (i = 0; i < 65; i++) strcat(src, "-");
  strcat(src, "1;");
  CHECK(parse(src, &s, err, sizeof err) != 0, "expression nesting refused");
  CHECK(strcmp(err, "t.sds:1:78: error: expression nested too deeply (max 64) near '-'") == 0,
        err);
  snprintf(generated[(*ng)++], 1024, "%s", err);
  /* and 64 still work */
  strcpy(src, "#declare A = ");
  for (i = 0; i < 63; i++) strcat(src, "-");
  strcat(src, "1; camera { location A look_at 0 }");
  CHECK(parse(src, &s, err, sizeof err) == 0 && s.camera.location.x == -1.0, "63 minus signs");
  sdr_scene_free(&s);
  /* #if frames */
  src[0] = '\0';
  for (i = 0; i < 65; i++) strcat(src, "#if (1) ");
  CHECK(parse(src, &s, err, sizeof err) != 0, "#if nesting refused");
  CHECK(strcmp(err, "t.sds:1:513: error: '#if', '#while' and '#for' nested too deeply (max 64) "
                    "near '#if'") == 0,
        err);
  snprintf(generated[(*ng)++], 1024, "%s", err);
  /* directives inside directives */
  src[0] = '\0';
  for (i = 0; i < 65; i++) strcat(src, "#declare A = ");
  CHECK(parse(src, &s, err, sizeof err) != 0, "directive nesting refused");
  CHECK(strcmp(err, "t.sds:1:833: error: directives nested too deeply (max 64) near "
                    "'#declare'") == 0,
        err);
  snprintf(generated[(*ng)++], 1024, "%s", err);
  /* object trees made tall by copies */
  strcpy(src, "#declare A = box { 0, 1 }\n");
  for (i = 0; i < 64; i++) strcat(src, "#declare A = union { object { A } }\n");
  CHECK(parse(src, &s, err, sizeof err) != 0, "object height refused");
  CHECK(strcmp(err, "t.sds:65:14: error: objects nested too deeply (max 64) near 'union'") == 0,
        err);
  snprintf(generated[(*ng)++], 1024, "%s", err);
  /* object count: doubling a declared union */
  strcpy(src, "#declare A = box { 0, 1 }\n#declare I = 0;\n"
              "#while (I < 20) #declare A = union { object { A } object { A } }\n"
              "#declare I = I + 1; #end\n");
  CHECK(parse(src, &s, err, sizeof err) != 0, "object count refused");
  CHECK(strstr(err, "error: too many objects (max 100000)") != NULL, err);
  snprintf(generated[(*ng)++], 1024, "%s", err);
  /* nested loops: each within its own limit, too many rounds together */
  strcpy(src, "#for (I, 1, 2000) #for (J, 1, 1000) #end #end");
  CHECK(parse(src, &s, err, sizeof err) != 0, "total loop rounds refused");
  CHECK(strcmp(err, "t.sds:1:37: error: loops ran more than 1000000 times in all near '#end'") ==
            0,
        err);
  snprintf(generated[(*ng)++], 1024, "%s", err);
  /* string length */
  strcpy(src, "#include \"");
  n = strlen(src);
  memset(src + n, 'a', 1100);
  strcpy(src + n + 1100, "\"");
  CHECK(parse(src, &s, err, sizeof err) != 0, "long string refused");
  CHECK(strcmp(err, "t.sds:1:10: error: string too long (max 1023 characters) near '\"'") == 0,
        err);
  snprintf(generated[(*ng)++], 1024, "%s", err);
  free(src);
  /* file size: the limit applies before anything is read */
  {
    size_t big = (16u << 20) + 1;
    char *text = malloc(big);
    memset(text, ' ', big);
    CHECK(sdr_scene_parse("big.sds", text, big, &s, err, sizeof err) != 0, "size refused");
    CHECK(strcmp(err, "big.sds:1:1: error: 'big.sds' is too large (max 16 MiB)") == 0, err);
    snprintf(generated[(*ng)++], 1024, "%s", err);
    /* exactly 16 MiB of blanks is fine */
    CHECK(sdr_scene_parse("big.sds", text, big - 1, &s, err, sizeof err) == 0, "16 MiB accepted");
    sdr_scene_free(&s);
    free(text);
  }
}

/* #include depth: a chain of 18 files in a fresh temporary directory. */
static void test_include_depth(char generated[][1024], int *ng)
{
  const char *tmp = getenv("TMPDIR");
  char dir[512], path[600], body[128], err[1024], want[1024];
  sdr_scene_t s;
  int i;
  snprintf(dir, sizeof dir, "%s/sdr_parser_XXXXXX", tmp && *tmp ? tmp : "/tmp");
  if (mkdtemp(dir) == NULL) {
    CHECK(0, "mkdtemp");
    return;
  }
  for (i = 0; i <= 17; i++) {
    snprintf(path, sizeof path, "%s/d%d.inc", dir, i);
    snprintf(body, sizeof body, "// level %d\n#include \"d%d.inc\"\n", i, i + 1);
    write_all(path, i == 17 ? "box { 0, 1 }\n" : body);
  }
  /* main including d2 nests d2..d17: 16 includes, the limit; from d1 on it is one too many */
  snprintf(path, sizeof path, "%s/main.sds", dir);
  write_all(path, "#include \"d2.inc\"\n");
  CHECK(sdr_scene_load(path, &s, err, sizeof err) == 0, err);
  CHECK(s.n_objects == 1, "the box at the bottom of the chain");
  sdr_scene_free(&s);
  write_all(path, "#include \"d1.inc\"\n");
  CHECK(sdr_scene_load(path, &s, err, sizeof err) != 0, "include depth refused");
  snprintf(want, sizeof want, "%s/d16.inc:2:10: error: #include nested too deeply (max 16) near "
                              "'\"d17.inc\"'", dir);
  CHECK(strcmp(err, want) == 0, err);
  snprintf(generated[(*ng)++], 1024, "%s", err);
  for (i = 0; i <= 17; i++) {
    snprintf(path, sizeof path, "%s/d%d.inc", dir, i);
    remove(path);
  }
  /* includes in all: d0 reads d1 100 times and each d1 reads d2 100 times (nested only 3
   * deep, no cycle): after 99 rounds of d0 (1 + 99 * 101 = 10000 includes) the next is one
   * too many */
  snprintf(path, sizeof path, "%s/d0.inc", dir);
  write_all(path, "#for (K, 1, 100) #include \"d1.inc\" #end\n");
  snprintf(path, sizeof path, "%s/d1.inc", dir);
  write_all(path, "#for (L, 1, 100) #include \"d2.inc\" #end\n");
  snprintf(path, sizeof path, "%s/d2.inc", dir);
  write_all(path, "// nothing\n");
  snprintf(path, sizeof path, "%s/main.sds", dir);
  write_all(path, "#include \"d0.inc\"\n");
  CHECK(sdr_scene_load(path, &s, err, sizeof err) != 0, "include count refused");
  snprintf(want, sizeof want, "%s/d0.inc:1:27: error: more than 10000 #include directives in "
                              "all near '\"d1.inc\"'", dir);
  CHECK(strcmp(err, want) == 0, err);
  snprintf(generated[(*ng)++], 1024, "%s", err);
  for (i = 0; i <= 2; i++) {
    snprintf(path, sizeof path, "%s/d%d.inc", dir, i);
    remove(path);
  }
  snprintf(path, sizeof path, "%s/main.sds", dir);
  remove(path);
  rmdir(dir);
}

/* Does text match the printf format fmt, each conversion standing for any run of
 * characters? (Enough for the formats used in the parser and lexer.c.) */
static int format_matches(const char *fmt, const char *text)
{
  if (*fmt == '\0') return 1; /* a prefix match: " near '...'" may follow */
  if (fmt[0] == '%' && fmt[1] != '%') {
    const char *f = fmt + 1;
    while (*f && strchr("0123456789.*l", *f)) f++;
    if (*f) f++;
    for (;; text++) {
      if (format_matches(f, text)) return 1;
      if (*text == '\0') return 0;
    }
  }
  if (fmt[0] == '%') fmt++;
  return *text == *fmt && format_matches(fmt + 1, text + 1);
}

/* Every message format in the sources, found as the first string literal of each perr(),
 * perr_here() and lexer fail()/msg call and of read_file's reasons. */
static int collect_formats(const char *path, char formats[][256], int max, int n)
{
  static const char *const calls[] = {"perr(p, ", "perr_here(p, \"", "fail(lx, \"",
                                      "snprintf(lx->msg, sizeof lx->msg, \"",
                                      "snprintf(why, whylen, \""};
  char *src = read_all(path, NULL), *at;
  size_t c;
  CHECK(src != NULL, path);
  if (src == NULL) return n;
  for (c = 0; c < sizeof calls / sizeof calls[0]; c++)
    for (at = strstr(src, calls[c]); at != NULL; at = strstr(at + 1, calls[c])) {
      char *q = strchr(at, '"'), *e;
      size_t len;
      if (strncmp(at, "perr(p, ", 8) == 0 && (strchr(at, ';') < q)) continue;
      e = q + 1;
      while (*e && *e != '"') e += *e == '\\' ? 2 : 1;
      len = (size_t)(e - q - 1);
      if (n < max && len < 255) {
        /* unescape \" and \\ */
        char *o = formats[n];
        const char *r;
        for (r = q + 1; r < e; r++) {
          if (*r == '\\') r++;
          *o++ = *r;
        }
        *o = '\0';
        n++;
      }
    }
  free(src);
  return n;
}

static void test_errors(void)
{
  static char formats[256][256];
  static char generated[64][1024];
  int ng = 0, nf = 0, i;
  size_t k;
  for (k = 0; k < N_ERR_CASES; k++) {
    sdr_scene_t s;
    char err[1024];
    int rc = parse(err_cases[k].src, &s, err, sizeof err);
    if (rc == 0 || strcmp(err, err_cases[k].want) != 0) {
      fprintf(stderr, "error case %lu: %s\n  got  %s\n  want %s\n", (unsigned long)k,
              err_cases[k].src, rc == 0 ? "(parsed)" : err, err_cases[k].want);
      failures++;
    }
    CHECK(s.n_objects == 0 && s.lights == NULL && s.path == NULL, "failed parse leaves it empty");
    sdr_scene_free(&s);
  }
  {
    sdr_scene_t s;
    char err[1024];
    CHECK(sdr_scene_load("no/such.sds", &s, err, sizeof err) != 0, "missing file");
    CHECK(strcmp(err, "no/such.sds:1:1: error: cannot open 'no/such.sds': No such file or "
                      "directory") == 0,
          err);
    CHECK(s.n_objects == 0 && s.path == NULL, "missing file: empty scene");
    sdr_scene_free(&s);
    /* errlen 0 and err NULL are allowed */
    CHECK(sdr_scene_parse("t.sds", "box {", 5, &s, NULL, 0) != 0, "no message buffer");
    sdr_scene_free(&s);
  }
  test_limits(generated, &ng);
  test_number_ranges(generated, &ng);
  test_include_depth(generated, &ng);
  {
    /* the parser is parser.c and its layers, sdray/src/parse_*.c */
    DIR *d = opendir("sdray/src");
    struct dirent *e;
    int nfiles = 0;
    CHECK(d != NULL, "sdray/src");
    while (d != NULL && (e = readdir(d)) != NULL) {
      size_t n = strlen(e->d_name);
      char path[512];
      if ((strncmp(e->d_name, "parse_", 6) != 0 && strcmp(e->d_name, "parser.c") != 0) || n < 2 ||
          strcmp(e->d_name + n - 2, ".c") != 0)
        continue;
      snprintf(path, sizeof path, "sdray/src/%s", e->d_name);
      nf = collect_formats(path, formats, 256, nf);
      nfiles++;
    }
    if (d != NULL) closedir(d);
    CHECK(nfiles >= 2, "the parser's files found in sdray/src");
  }
  nf = collect_formats("sdray/src/lexer.c", formats, 256, nf);
  CHECK(nf > 80, "message formats found in the sources");
  for (i = 0; i < nf; i++) {
    const char *f = formats[i];
    int hit = 0, j;
    /* not provoked here: a plain pass-through, and allocation failures */
    if (strcmp(f, "%s") == 0 || strstr(f, "out of memory") != NULL) continue;
    for (k = 0; k < N_ERR_CASES && !hit; k++)
      hit = format_matches(f, message_of(err_cases[k].want));
    for (j = 0; j < ng && !hit; j++) hit = format_matches(f, message_of(generated[j]));
    for (j = 0; j < n_golden_errors && !hit; j++)
      hit = format_matches(f, message_of(golden_errors[j]));
    if (!hit) {
      fprintf(stderr, "no test provokes the message \"%s\"\n", f);
      failures++;
    }
  }
}

/* ---- expressions ------------------------------------------------------------------------ */

/* The value of a float expression, via the camera location (in parentheses, as POV wants for
 * comparisons). */
static double eval(const char *expr)
{
  char src[1024], err[1024];
  sdr_scene_t s;
  double v;
  snprintf(src, sizeof src, "camera { location <(%s), 0, 0> look_at <0, 0, 1> }", expr);
  if (parse(src, &s, err, sizeof err) != 0) {
    fprintf(stderr, "eval(%s): %s\n", expr, err);
    failures++;
    return NAN;
  }
  v = s.camera.location.x;
  sdr_scene_free(&s);
  return v;
}

static sdr_vec3_t eval_vec(const char *expr)
{
  char src[1024], err[1024];
  sdr_scene_t s;
  sdr_vec3_t v = {NAN, NAN, NAN};
  snprintf(src, sizeof src, "camera { location %s look_at <1e9, 0, 0> }", expr);
  if (parse(src, &s, err, sizeof err) != 0) {
    fprintf(stderr, "eval_vec(%s): %s\n", expr, err);
    failures++;
    return v;
  }
  v = s.camera.location;
  sdr_scene_free(&s);
  return v;
}

static int near(double a, double b)
{
  return fabs(a - b) <= 1e-12 * (1.0 + fabs(b));
}

static int vnear(sdr_vec3_t v, double x, double y, double z)
{
  return near(v.x, x) && near(v.y, y) && near(v.z, z);
}

static void test_expressions(void)
{
  sdr_vec3_t v;
  /* precedence and associativity; the values marked POV were printed by povray 3.7.0.10 */
  CHECK(near(eval("1 + 2 * 3 - 4 / 2"), 5), "* / before + - (POV: 5)");
  CHECK(near(eval("10 - 4 - 3"), 3), "- is left-associative");
  CHECK(near(eval("8 / 4 / 2"), 1), "/ is left-associative");
  CHECK(near(eval("-2 * -3"), 6), "unary minus");
  CHECK(near(eval("-(2) * 3"), -6), "unary minus binds tighter than * (POV: -6)");
  CHECK(near(eval("!0 + 1"), 2), "! binds tighter than + (POV: 2)");
  CHECK(near(eval("(1 < 2) + (2 < 1)"), 1), "comparisons give 1 and 0 (POV: 1)");
  CHECK(near(eval("1 | 0 & 0"), 0), "& and | share one level, left to right (POV: 0)");
  CHECK(near(eval("0 & 0 | 1"), 1), "& and | left to right (POV: 1)");
  CHECK(near(eval("1 < 2 & 0"), 0), "comparison before & (POV: 0)");
  CHECK(near(eval("0 ? 1 : 2 + 3"), 5), "?: lowest (POV: 5)");
  CHECK(near(eval("1 ? 0 : 1 ? 5 : 6"), 0), "?: nests to the right (POV: 0)");
  CHECK(near(eval("!1 = 0"), 1), "! before = (POV: 1)");
  CHECK(near(eval("2 = 2.00000000001"), 1), "= within 1e-10 as POV");
  CHECK(near(eval("1 != 1"), 0) && near(eval("1 <= 1"), 1) && near(eval("2 >= 3"), 0),
        "!= <= >=");
  CHECK(near(eval("0 ? 1/0 : 7"), 7), "the branch not taken raises no division by zero");
  /* functions */
  CHECK(near(eval("log(100)"), 2), "log is base 10 (POV: 2)");
  CHECK(near(eval("ln(100)"), log(100.0)), "ln is natural (POV: 4.605170)");
  CHECK(near(eval("int(-2.5)"), -2) && near(eval("floor(-2.5)"), -3), "int truncates (POV)");
  CHECK(near(eval("mod(-7, 3)"), -1), "mod keeps the sign of the dividend (POV: -1)");
  CHECK(near(eval("ceil(1.2)"), 2) && near(eval("abs(-3)"), 3), "ceil abs");
  CHECK(near(eval("sin(pi / 2)"), 1) && near(eval("cos(0)"), 1) && near(eval("tan(0)"), 0),
        "sin cos tan");
  CHECK(near(eval("asin(1)"), SDR_TEST_PI / 2) && near(eval("acos(1)"), 0) &&
            near(eval("atan(1)"), SDR_TEST_PI / 4) &&
            near(eval("atan2(1, -1)"), 3 * SDR_TEST_PI / 4),
        "inverse trigonometry");
  CHECK(near(eval("sqrt(16) + pow(2, 10) + exp(0)"), 1029), "sqrt pow exp");
  CHECK(near(eval("min(3, 1, 2) + max(3, 7, 2)"), 8), "variadic min max");
  CHECK(near(eval("degrees(pi) + radians(180)"), 180 + SDR_TEST_PI), "degrees radians");
  CHECK(near(eval("vlength(<3, 4, 0>) + vdot(x, <5, 6, 7>)"), 10), "vlength vdot");
  CHECK(near(eval("true + yes + on + false + no + off"), 3), "boolean constants");
  v = eval_vec("vcross(x, y)");
  CHECK(vnear(v, 0, 0, 1), "vcross(x, y) = z");
  v = eval_vec("vnormalize(<0, 3, 4>)");
  CHECK(vnear(v, 0, 0.6, 0.8), "vnormalize");
  v = eval_vec("vrotate(y, x * 90)");
  CHECK(vnear(v, 0, 0, 1), "vrotate (POV: <0,0,1>)");
  /* vectors: promotion, component-wise arithmetic, unit vectors, components */
  v = eval_vec("2");
  CHECK(vnear(v, 2, 2, 2), "float promoted to a vector");
  v = eval_vec("x * 4 / 3 + 2 * y - z");
  CHECK(vnear(v, 4.0 / 3.0, 2, -1), "unit vectors");
  v = eval_vec("<1, 2, 3> * <2, 2, 2> + 1");
  CHECK(vnear(v, 3, 5, 7), "component-wise and promotion");
  v = eval_vec("<(1 < 2), -<1, 2, 3>.y, <4, 5, 6>.z>");
  CHECK(vnear(v, 1, -2, 6), "comparisons inside a vector need parentheses; .y .z");
  CHECK(near(eval("(rgbt <0.1, 0.2, 0.3, 0.4>).transmit"), 0.4), ".transmit of rgbt");
  CHECK(near(eval("(rgbft <0.1, 0.2, 0.3, 0.4, 0.5>).filter"), 0.4), ".filter of rgbft");
  CHECK(near(eval("(color <0.1, 0.2, 0.3> * 2).green"), 0.4), "colour arithmetic");
  CHECK(near(eval("(rgbt 1).red + (rgbt 1).transmit"), 2), "rgbt float fills all four");
  /* declarations: #declare, #local inside an include, #undef */
  {
    sdr_scene_t s;
    char err[1024];
    const char *src = "#declare A = 2; #declare B = A * <1, 2, 3>; #declare A = A + 1;\n"
                      "#undef B #ifdef (B) #declare A = 100; #end\n"
                      "#ifndef (B) #declare B = <A, A, A>; #end\n"
                      "camera { location B look_at 0 }";
    CHECK(parse(src, &s, err, sizeof err) == 0, err);
    CHECK(vnear(s.camera.location, 3, 3, 3), "declare, redeclare, undef, ifdef, ifndef");
    sdr_scene_free(&s);
  }
}

/* #if / #elseif / #else and #while. */
static void test_directives(void)
{
  sdr_scene_t s;
  char err[1024];
  const char *src =
      "#declare N = 0; #declare I = 0;\n"
      "#while (I < 5) #declare J = 0; #while (J < I) #declare N = N + 1; #declare J = J + 1; "
      "#end #declare I = I + 1; #end\n"                                   /* N = 0+1+2+3+4 = 10 */
      "#if (N = 10) #declare A = 1; #elseif (1/0) #declare A = 2; #else #declare A = 3; #end\n"
      "#if (0) #declare B = 1; #elseif (N > 5) #declare B = 2; #else #declare B = 3; #end\n"
      "#if (0) #if (1) #declare C = 9; #end #else #declare C = 4; #end\n"
      "#while (0) this is never lexed into tokens of the scene #end\n"
      "#declare S = 0; #for (I, 1, 5) #declare S = S + I; #end\n"              /* S = 15 */
      "#for (I, 5, 1, -2) #declare S = S + 100 * I; #end\n"                     /* + 900 */
      "#for (I, 0, 1, 0.1) #declare S = S + 10000; #end\n"                 /* 11 rounds */
      "#for (I, 3, 1) #declare S = -1; #end\n"                                 /* none */
      "camera { location <N, A * 10 + B, C> look_at 0 right <S, 0, 0> }";
  CHECK(parse(src, &s, err, sizeof err) == 0, err);
  CHECK(vnear(s.camera.location, 10, 12, 4), "#while nested, #if/#elseif/#else, skipped #if");
  CHECK(near(s.camera.right.x, 15 + 900 + 110000), "#for up, down, fractional steps, empty");
  sdr_scene_free(&s);
  /* directives between any two tokens, #while building objects */
  src = "union { #declare K = 0; #while (K < 3) sphere { <K, 0, 0>, 0.5 } #declare K = K + 1; "
        "#end translate <0, #declare Q = 7; Q, 0> }";
  CHECK(parse(src, &s, err, sizeof err) == 0, err);
  CHECK(s.n_objects == 4 && s.objects[0].n_children == 3, "#while makes three spheres");
  CHECK(s.n_objects == 4 && near(s.objects[3].a.x, 2) && near(s.objects[3].xform.c[1], 7),
        "loop variable and a #declare in the middle of a vector");
  sdr_scene_free(&s);
  /* comments nest; // comments end at the newline */
  src = "/* a /* b */ still a comment */ // camera { }\n camera { location 1 look_at 0 }";
  CHECK(parse(src, &s, err, sizeof err) == 0, err);
  CHECK(s.has_camera && near(s.camera.location.x, 1), "nested comments");
  sdr_scene_free(&s);
}

/* What the parser builds: CSG lists, inheritance, transforms, copies. */
static void test_structure(void)
{
  sdr_scene_t s;
  char err[1024];
  size_t i;
  const char *src =
      "#declare Pane = box { <0, 0, 0>, <1, 1, 1> pigment { rgb <0, 1, 0> } }\n"
      "difference {\n"
      "  box { -1, 1 }\n"
      "  union { object { Pane translate x } sphere { 0, 0.5 } scale 2 }\n"
      "  pigment { rgb <1, 0, 0> } finish { ambient 0 diffuse 0.9 }\n"
      "  translate <0, 10, 0>\n"
      "}\n"
      "object { Pane rotate y * 90 no_shadow }\n";
  CHECK(parse(src, &s, err, sizeof err) == 0, err);
  if (failures) return;
  CHECK(s.n_roots == 2 && s.n_objects == 6, "two roots, six objects (declared one not kept)");
  /* children lists: contiguous, in parse order, indices valid */
  for (i = 0; i < s.n_objects; i++)
    CHECK(s.objects[i].first_child + s.objects[i].n_children <= s.n_children, "child range");
  {
    const sdr_object_t *d = &s.objects[s.roots[0]];
    const sdr_object_t *b = &s.objects[s.children[d->first_child]];
    const sdr_object_t *u = &s.objects[s.children[d->first_child + 1]];
    const sdr_object_t *pane = &s.objects[s.children[u->first_child]];
    const sdr_object_t *sph = &s.objects[s.children[u->first_child + 1]];
    sdr_vec3_t p = {0, 0, 0}, q;
    CHECK(d->kind == SDR_SHAPE_DIFFERENCE && d->n_children == 2, "difference of two");
    CHECK(b->kind == SDR_SHAPE_BOX && u->kind == SDR_SHAPE_UNION, "box then union");
    /* materials: the pane keeps its own pigment, takes the finish of the difference; the
     * sphere and box inherit both */
    CHECK(pane->mat.color.g == 1 && pane->mat.color.r == 0, "own pigment kept");
    CHECK(pane->mat.diffuse == 0.9 && pane->mat.ambient == 0, "finish inherited");
    CHECK(sph->mat.color.r == 1 && b->mat.color.r == 1 && sph->mat.diffuse == 0.9,
          "pigment inherited");
    /* transforms fold down: pane = translate x, scale 2, translate 10y */
    q = sdr_xform_point(&pane->xform, p);
    CHECK(vnear(q, 2, 10, 0), "pane origin -> (2, 10, 0)");
    q = sdr_xform_point(&sph->xform, p);
    CHECK(vnear(q, 0, 10, 0) && near(sph->xform.m[0][0], 2), "sphere scaled 2, lifted 10");
    CHECK(b->has_xform && near(b->xform.c[1], 10), "box lifted by the difference's translate");
  }
  {
    const sdr_object_t *o = &s.objects[s.roots[1]];
    sdr_vec3_t p = {1, 0, 0}, q = sdr_xform_point(&o->xform, p);
    CHECK(o->kind == SDR_SHAPE_BOX && o->no_shadow && o->mat.color.g == 1, "instance copy");
    CHECK(vnear(q, 0, 0, -1), "instance rotated, the declared object untouched");
  }
  sdr_scene_free(&s);
  /* an optional ';' after a declared object, even right before another directive */
  src = "#declare A = box { 0, 1 }; #declare B = object { A translate x }; object { B }";
  CHECK(parse(src, &s, err, sizeof err) == 0, err);
  CHECK(s.n_objects == 1 && near(s.objects[0].xform.c[0], 1), "';' after declared objects");
  sdr_scene_free(&s);
  /* box corners are sorted per axis; plane normals normalised with the offset */
  src = "box { <1, 0, 5>, <0, 1, 2> } plane { <0, 2, 0>, 3 }";
  CHECK(parse(src, &s, err, sizeof err) == 0, err);
  CHECK(vnear(s.objects[0].a, 0, 0, 2) && vnear(s.objects[0].b, 1, 1, 5), "box corners");
  CHECK(vnear(s.objects[1].a, 0, 1, 0) && near(s.objects[1].r, 1.5), "plane normalised");
  sdr_scene_free(&s);
  /* the media box: transforms move it, and it is not a scene object */
  src = "box { 0, 1 hollow interior { media { density 2 } } scale <2, 3, -4> translate 1 }";
  CHECK(parse(src, &s, err, sizeof err) == 0, err);
  CHECK(s.media.present && s.n_objects == 0, "media box is not an object");
  CHECK(vnear(s.media.box_min, 1, 1, -3) && vnear(s.media.box_max, 3, 4, 1), "media box moved");
  sdr_scene_free(&s);
  /* noise space: `scale 2 translate x` in density{} makes features twice as large and moves
   * them by x, so the world -> noise map takes (2+1, 2, 2) to (1, 1, 1) */
  src = "box { 0, 1 interior { media { integrator appnote density { scale 2 translate x } } } }";
  CHECK(parse(src, &s, err, sizeof err) == 0, err);
  {
    sdr_vec3_t w = {3, 2, 2};
    CHECK(s.media.has_noise_xform && vnear(sdr_xform_point(&s.media.noise_xform, w), 1, 1, 1),
          "density transforms are POV pattern transforms");
  }
  sdr_scene_free(&s);
}

/* Bad input never crashes or hangs: every prefix of every golden scene, and copies with
 * bytes replaced by a fixed pseudo-random sequence, must parse or fail cleanly (ASan and UBSan
 * check the rest in the sanitizer build). */
static void test_robustness(void)
{
  static const char noise[] = "{}<>()\",;#/*-+.0123456789eyx\n\x01";
  const char *names[] = {"warehouse", "csg", "media_physical", "include_main", "settings"};
  size_t i, cut;
  unsigned state = 2463534242u;
  for (i = 0; i < sizeof names / sizeof names[0]; i++) {
    char path[256], err[1024], *text;
    size_t len;
    int round;
    snprintf(path, sizeof path, "%s/%s.sds", GOLDEN_DIR, names[i]);
    text = read_all(path, &len);
    CHECK(text != NULL, path);
    if (text == NULL) continue;
    for (cut = 0; cut <= len; cut++) {
      sdr_scene_t s;
      int rc = sdr_scene_parse(path, text, cut, &s, err, sizeof err);
      CHECK(rc == 0 || strstr(err, ": error: ") != NULL, "a failure has a message");
      sdr_scene_free(&s);
    }
    for (round = 0; round < 300 && len > 0; round++) {
      char *copy = malloc(len);
      sdr_scene_t s;
      int k;
      memcpy(copy, text, len);
      for (k = 0; k < 3; k++) {
        state ^= state << 13;
        state ^= state >> 17;
        state ^= state << 5;
        copy[state % len] = noise[(state >> 16) % (sizeof noise - 1)];
      }
      if (sdr_scene_parse(path, copy, len, &s, err, sizeof err) != 0)
        CHECK(strstr(err, ": error: ") != NULL, "a mutated failure has a message");
      sdr_scene_free(&s);
      free(copy);
    }
    free(text);
  }
}

static void test_keywords(void)
{
  int k;
  for (k = SDR_KW_FIRST_ + 1; k < SDR_TOK_LIMIT_; k++) {
    const char *name = sdr_token_kind_name(k);
    CHECK(sdr_keyword_lookup(name, strlen(name)) == k, name);
  }
  for (k = SDR_DIR_FIRST_ + 1; k < SDR_KW_FIRST_; k++) {
    const char *name = sdr_token_kind_name(k) + 1; /* after the '#' */
    CHECK(sdr_directive_lookup(name, strlen(name)) == k, name);
  }
  CHECK(sdr_keyword_lookup("boxes", 5) == SDR_TOK_IDENT, "not a keyword");
  CHECK(sdr_keyword_lookup("box", 2) == SDR_TOK_IDENT, "counted spelling");
}

/* POV-Ray's animation identifiers: all 0 for a still image, the values given otherwise. */
static void test_clock(void)
{
  static const char *const names[] = {"clock",        "clock_delta",   "clock_on",
                                      "frame_number", "initial_clock", "final_clock",
                                      "initial_frame", "final_frame"};
  const double want[] = {0.375, 0.125, 1, 4, 0.25, 1.25, 2, 10};
  sdr_anim_t a;
  size_t i;
  for (i = 0; i < sizeof names / sizeof names[0]; i++) {
    char src[256], err[1024];
    sdr_scene_t s;
    CHECK(eval(names[i]) == 0.0, names[i]); /* a still image */
    sdr_anim_init(&a);
    a.clock = 0.375, a.clock_delta = 0.125, a.clock_on = 1, a.frame_number = 4;
    a.initial_clock = 0.25, a.final_clock = 1.25, a.initial_frame = 2, a.final_frame = 10;
    snprintf(src, sizeof src, "camera { location <%s, 0, 0> look_at <0, 0, 1> }", names[i]);
    CHECK(sdr_scene_parse_anim("t.sds", src, strlen(src), &a, &s, err, sizeof err) == 0, err);
    CHECK(s.camera.location.x == want[i], names[i]);
    sdr_scene_free(&s);
  }
  /* in expressions and directives, like any float */
  sdr_anim_init(&a);
  a.clock = 0.5, a.clock_on = 1, a.frame_number = 3;
  {
    const char *src = "#declare N = 0;\n#while (N < frame_number) #declare N = N + 1; #end\n"
                      "camera { location <N * 2 + (clock_on ? clock : 7), 0, 0> look_at z }";
    char err[1024];
    sdr_scene_t s;
    CHECK(sdr_scene_parse_anim("t.sds", src, strlen(src), &a, &s, err, sizeof err) == 0, err);
    CHECK(s.camera.location.x == 6.5, "the clock in a #while and a ?:");
    sdr_scene_free(&s);
  }
}

int main(void)
{
  test_keywords();
  test_clock();
  test_expressions();
  test_directives();
  test_structure();
  test_golden();
  test_errors();
  test_robustness();
  if (failures) {
    fprintf(stderr, "test_parser: %d failure(s)\n", failures);
    return 1;
  }
  printf("test_parser: all checks passed (%lu error cases)\n", (unsigned long)N_ERR_CASES);
  return 0;
}
