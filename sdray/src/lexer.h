/* lexer.h: tokens of sdray's scene language (.sds), one source buffer at a time.
 *
 * The lexer turns a byte buffer into tokens: single-character symbols are their own character
 * code, everything else (numbers, strings, identifiers, two-character operators, directives and
 * keywords) has a code from 256 up. It skips `//` comments and nested block comments. It keeps
 * no state beyond the sdr_lexer_t it is given, allocates nothing and never reads past len, so
 * the buffer need not be NUL-terminated. #include and the directives' meaning are the parser's.
 */
#ifndef SDR_LEXER_H
#define SDR_LEXER_H

#include <stddef.h>

#ifdef __cplusplus
extern "C" {
#endif

#define SDR_LEX_MAX_IDENT 63    /* identifier length limit (POV's old docs: 40) */
#define SDR_LEX_MAX_STRING 1023 /* string literal length limit */

/* The reserved words, ALPHABETICALLY SORTED (sdr_keyword_lookup bisects this list; the parser
 * test checks that every keyword maps back to itself). K(CODE_SUFFIX, "spelling"). Laid out by
 * hand: the formatter cannot wrap one macro of 200 items. */
// clang-format off
#define SDR_KEYWORDS(K)                                                                   \
  K(AA_LEVEL, "aa_level") K(AA_THRESHOLD, "aa_threshold") K(ABS, "abs")                   \
  K(ABSORPTION, "absorption") K(ACOS, "acos") K(ALBEDO, "albedo") K(AMBIENT, "ambient")   \
  K(AMBIENT_LIGHT, "ambient_light") K(ANGLE, "angle") K(ASIN, "asin")                     \
  K(ASSUMED_GAMMA, "assumed_gamma") K(ATAN, "atan") K(ATAN2, "atan2")                     \
  K(BACKGROUND, "background") K(BOX, "box") K(BOXED, "boxed") K(BOZO, "bozo")             \
  K(BUMPS, "bumps") K(CACHE_MB, "cache_mb") K(CAMERA, "camera") K(CEIL, "ceil")           \
  K(COLOR, "color") K(COLOR_MAP, "color_map") K(COLOUR, "colour")                         \
  K(COLOUR_MAP, "colour_map") K(CONE, "cone") K(CONFIDENCE, "confidence") K(COS, "cos")   \
  K(CUBIC_WAVE, "cubic_wave") K(CYLINDER, "cylinder") K(CYLINDRICAL, "cylindrical")       \
  K(DEGREES, "degrees") K(DENSITY, "density") K(DENSITY_FILE, "density_file")             \
  K(DENSITY_MAP, "density_map") K(DENTS, "dents") K(DEPTH, "depth") K(DF3, "df3")         \
  K(DIFFERENCE, "difference") K(DIFFUSE, "diffuse") K(DIRECTION, "direction")             \
  K(ECCENTRICITY, "eccentricity") K(EMISSION, "emission") K(EXP, "exp")                   \
  K(EXTINCTION, "extinction") K(FADE_DISTANCE, "fade_distance")                           \
  K(FADE_POWER, "fade_power") K(FALLOFF, "falloff") K(FALSE, "false")                     \
  K(FINISH, "finish") K(FLOOR, "floor") K(FREQ, "freq") K(FREQUENCY, "frequency")         \
  K(GAIN, "gain") K(GLOBAL_SETTINGS, "global_settings") K(GRADIENT, "gradient")           \
  K(GRANITE, "granite") K(HEIGHT, "height") K(HOLLOW, "hollow") K(INT, "int")             \
  K(INTEGEND, "integend") K(INTEGRATOR, "integrator") K(INTEGSTART, "integstart")         \
  K(INTERIOR, "interior") K(INTERPOLATE, "interpolate") K(INTERSECTION, "intersection")   \
  K(INTERVALS, "intervals") K(IOR, "ior") K(JITTER, "jitter")                             \
  K(LACUNARITY, "lacunarity") K(LAMBDA, "lambda") K(LIGHT_SOURCE, "light_source")         \
  K(LIGHTSCALE, "lightscale") K(LIT_OCTAVES, "lit_octaves") K(LN, "ln")                   \
  K(LOCATION, "location") K(LOG, "log") K(LOOK_AT, "look_at") K(MATRIX, "matrix")         \
  K(MAX, "max") K(MAX_TRACE_LEVEL, "max_trace_level") K(MEDIA, "media")                   \
  K(MEDIA_ATTENUATION, "media_attenuation") K(MEDIA_INTERACTION, "media_interaction")     \
  K(MERGE, "merge") K(METHOD, "method") K(MIN, "min") K(MIN_RAYS, "min_rays")             \
  K(MOD, "mod") K(MODE, "mode") K(NO, "no") K(NO_SHADOW, "no_shadow")                     \
  K(NOISE_GENERATOR, "noise_generator") K(OBJECT, "object") K(OCTAVES, "octaves")         \
  K(OFF, "off") K(OMEGA, "omega") K(ON, "on") K(ONION, "onion") K(OPEN, "open")           \
  K(OUTPUT_ALPHA, "output_alpha") K(PARALLEL, "parallel") K(PASSES, "passes")             \
  K(PERSPECTIVE, "perspective") K(PHASE, "phase") K(PI, "pi") K(PIGMENT, "pigment")       \
  K(PLANAR, "planar") K(PLANE, "plane") K(POINT_AT, "point_at")                           \
  K(POLY_WAVE, "poly_wave") K(POW, "pow") K(RADIANS, "radians") K(RADIUS, "radius")       \
  K(RAMP_WAVE, "ramp_wave") K(RATIO, "ratio") K(RAYS, "rays") K(RENDER, "render")         \
  K(RGB, "rgb") K(RGBF, "rgbf") K(RGBFT, "rgbft") K(RGBT, "rgbt") K(RIGHT, "right")       \
  K(ROTATE, "rotate") K(SAMPLES, "samples") K(SCALE, "scale")                             \
  K(SCALLOP_WAVE, "scallop_wave") K(SCATTER, "scatter") K(SCATTERING, "scattering")       \
  K(SEED, "seed") K(SELF_SHADOW, "self_shadow") K(SHADOWLESS, "shadowless")               \
  K(SIN, "sin") K(SINE_WAVE, "sine_wave") K(SKY, "sky") K(SMOKEVARY, "smokevary")         \
  K(SPHERE, "sphere") K(SPHERICAL, "spherical") K(SPOTLIGHT, "spotlight")                 \
  K(SPOTTED, "spotted") K(SQRT, "sqrt") K(STEP_INVARIANT, "step_invariant")               \
  K(STEPSIZE, "stepsize") K(STURM, "sturm") K(TAN, "tan") K(TEXTURE, "texture")           \
  K(THREADS, "threads") K(THRESHOLD, "threshold") K(TIGHTNESS, "tightness")               \
  K(TOLERANCE, "tolerance") K(TORUS, "torus") K(TRANSLATE, "translate")                   \
  K(TRIANGLE_WAVE, "triangle_wave") K(TRUE, "true") K(TURBULENCE, "turbulence")           \
  K(UNION, "union") K(UP, "up") K(USE_NOISE, "use_noise") K(VARIANCE, "variance")         \
  K(VCROSS, "vcross") K(VDOT, "vdot") K(VLENGTH, "vlength") K(VNORMALIZE, "vnormalize")   \
  K(VROTATE, "vrotate") K(WEIGHT_COLOR, "weight_color")                                   \
  K(WEIGHT_OPACITY, "weight_opacity") K(WIDTH, "width") K(WRINKLES, "wrinkles")           \
  K(X, "x") K(Y, "y") K(YES, "yes") K(Z, "z")
// clang-format on

/* The directives, `#name` (ALPHABETICALLY SORTED as well). */
// clang-format off
#define SDR_DIRECTIVES(X)                                                                         \
  X(DECLARE, "declare") X(ELSE, "else") X(ELSEIF, "elseif") X(END, "end") X(FOR, "for")          \
  X(IF, "if") X(IFDEF, "ifdef") X(IFNDEF, "ifndef") X(INCLUDE, "include") X(LOCAL, "local")      \
  X(MACRO, "macro") X(UNDEF, "undef") X(VERSION, "version") X(WHILE, "while")
// clang-format on

#define SDR_X_ENUM_KW(name, text) SDR_KW_##name,
#define SDR_X_ENUM_DIR(name, text) SDR_DIR_##name,
typedef enum sdr_tok_kind {
  SDR_TOK_EOF = 256,
  SDR_TOK_ERROR,  /* a lexical error; the message is in the lexer */
  SDR_TOK_NUMBER, /* value in num */
  SDR_TOK_STRING, /* contents (escapes resolved) in text */
  SDR_TOK_IDENT,  /* spelling in text */
  SDR_TOK_LE,     /* <= */
  SDR_TOK_GE,     /* >= */
  SDR_TOK_NE,     /* != */
  SDR_DIR_FIRST_,
  SDR_DIRECTIVES(SDR_X_ENUM_DIR) SDR_KW_FIRST_,
  SDR_KEYWORDS(SDR_X_ENUM_KW) SDR_TOK_LIMIT_
} sdr_tok_kind_t;
#undef SDR_X_ENUM_KW
#undef SDR_X_ENUM_DIR

typedef struct sdr_token {
  int kind;                          /* a character code (< 256) or an sdr_tok_kind_t */
  double num;                        /* SDR_TOK_NUMBER */
  char text[SDR_LEX_MAX_STRING + 1]; /* identifier, string contents, or the spelling */
  int line, col; /* 1-based position of the first character; tabs count as one column */
  size_t pos;    /* byte offset of the first character */
} sdr_token_t;

typedef struct sdr_lexer {
  const char *src; /* not owned; must outlive the lexer */
  size_t len;
  size_t pos;    /* next byte to read */
  int line, col; /* position of src[pos] */
  char msg[128]; /* after SDR_TOK_ERROR: what went wrong (no position, no "error:") */
} sdr_lexer_t;

/* Start lexing src[0..len). Allocates nothing. */
void sdr_lexer_init(sdr_lexer_t *lx, const char *src, size_t len);

/* Read the next token into *t and return its kind. At the end returns SDR_TOK_EOF (again and
 * again); on a lexical error returns SDR_TOK_ERROR with lx->msg set and t's position at the
 * offending character. O(token length). */
int sdr_lexer_next(sdr_lexer_t *lx, sdr_token_t *t);

/* The keyword or directive code for a spelling (without '#'), or SDR_TOK_IDENT (keywords) /
 * SDR_TOK_ERROR (directives) when it is none. O(log n). */
int sdr_keyword_lookup(const char *s, size_t n);
int sdr_directive_lookup(const char *s, size_t n);

/* The spelling of a token kind for messages: "box", "#declare", "<=", "end of file"; single
 * characters are not handled here (static strings; "?" for other codes). */
const char *sdr_token_kind_name(int kind);

#ifdef __cplusplus
}
#endif

#endif
