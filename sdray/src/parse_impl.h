/* parse_impl.h: what the files of the scene-language parser share (internal: the public entry is
 * parser.h).
 *
 * The parser is one recursive descent over one sdr_parser_t, split by the layers of the language:
 *   parser.c        errors, memory, the entry points (sdr_scene_load, sdr_scene_parse, ...)
 *   parse_pre.c     the preprocessor: files and tokens, symbols, directives, the animation clock
 *   parse_expr.c    values and expressions, and the typed readers built on them
 *   parse_object.c  objects: shapes, CSG, pigments, finishes, transforms
 *   parse_media.c   media and density blocks, interiors
 *   parse_stmt.c    the scene items (camera, lights, settings) and the top-level loop
 *   parse_scene.c   from the parser's object store to the sdr_scene_t
 *   scene_print.c   the canonical text dump of a scene
 * The layers call each other (a #declare reads an object, the token fetch runs directives), so
 * the functions used by more than one file are declared here, named sdr_ + their name in their
 * file; everything else stays static where it is.
 */
#ifndef SDR_PARSE_IMPL_H
#define SDR_PARSE_IMPL_H

#include <stdarg.h>
#include <stddef.h>

#include "lexer.h"
#include "parser.h"
#include "pattern.h"

#define MAX_INCLUDE_DEPTH 16
#define MAX_NESTING 64 /* blocks, expressions, CSG trees, directives */
#define MAX_FILE_SIZE (16L << 20)
/* The work limits below may be lowered at build time (tests/fuzz/fuzz.mk does, so that an input
 * reaching one costs the instrumented fuzzer milliseconds, not seconds). */
#ifndef MAX_OBJECTS
#define MAX_OBJECTS 100000 /* in the store, declared objects and copies included */
#endif
#ifndef MAX_WHILE_ITERATIONS
#define MAX_WHILE_ITERATIONS 100000L
#endif
/* Work limits for the whole parse, so that nested loops or a file including another one many
 * times over cannot make the parser run for hours. */
#ifndef MAX_TOTAL_ITERATIONS
#define MAX_TOTAL_ITERATIONS 1000000L
#endif
#ifndef MAX_INCLUDES
#define MAX_INCLUDES 10000L
#endif
#define MAX_ARGS 16
#define FALSE_EPSILON 1e-10 /* POV-Ray: |v| below this is false, and a = b means |a-b| below it */
#define NO_INDEX ((size_t)-1)

typedef enum vtype {
  VT_FLOAT,
  VT_VECTOR,
  VT_COLOR,
  VT_OBJECT,
  VT_PIGMENT,
  VT_FINISH,
  VT_DENSITY, /* a density { } block: obj indexes the parser's density store */
  VT_MEDIA,   /* a media { } block (POV-Ray media): obj indexes the parser's media store */
  VT_MACRO    /* a #macro: obj indexes the parser's macros */
} vtype_t;

/* A value of the language. Vectors have n = 3..5 components in v; colours always 5
 * (r, g, b, filter, transmit); a pigment is a colour; a finish is v[0] ambient, v[1] diffuse;
 * an object is an index into the parser's object store. */
typedef struct value {
  vtype_t type;
  int n;
  double v[5];
  size_t obj;
} value_t;

typedef struct symbol {
  char name[SDR_LEX_MAX_IDENT + 1];
  int depth; /* 0: #declare (global); k: #local of the file at include depth k */
  value_t val;
  long next;  /* next symbol in the same hash bucket, or in the free list; -1 ends */
  long dnext; /* next symbol of the same depth (to drop a file's locals), -1 ends */
} symbol_t;

#define SYM_BUCKETS_MIN 64 /* hash buckets to start with; doubled as names are added */

/* Where something is, for messages: a copy, so that it outlives the token it came from. */
typedef struct loc {
  const char *file;
  int line, col;
  char near[48]; /* "" = no token at hand (end of file) */
} loc_t;

typedef struct src_file {
  const char *name; /* owned by the parser's name list */
  char *text;       /* owned */
  size_t len;
  char *real; /* canonical path for cycle detection (owned), or NULL */
  sdr_lexer_t lx;
} src_file_t;

/* An open block or bracket, for "missing '}' to close 'box' opened at line 12". */
typedef struct opener {
  char closer;
  const char *what;
  const char *file;
  int line;
} opener_t;

typedef enum frame_kind { FRAME_IF, FRAME_WHILE, FRAME_FOR } frame_kind_t;

/* An open #if, #while or #for. A #while keeps the lexer state just after its `#while`, to go
 * back to the condition at its #end; a #for the state after its ')', its variable, end and
 * step. */
typedef struct frame {
  frame_kind_t kind;
  int file; /* include depth it belongs to */
  int line;
  size_t pos;
  int lline, lcol;
  long iterations;
  char var[SDR_LEX_MAX_IDENT + 1]; /* #for */
  double end, step;
} frame_t;

typedef struct pobj {
  sdr_object_t o;
  int has_pigment, has_finish;
  int height; /* 1 for a shape, 1 + the tallest child for CSG */
  /* POV-Ray media in the interior: the parser's media store [media_first, + media_n), and the
   * object's transform when the interior was read (transforms before it do not move the media,
   * as in POV-Ray) */
  size_t media_first, media_n;
  sdr_xform_t media_base;
  loc_t media_at; /* the interior keyword, for messages */
} pobj_t;

/* A #macro: its parameters and a copy of its body (the text up to its #end). */
typedef struct macro {
  char name[SDR_LEX_MAX_IDENT + 1];
  char params[16][SDR_LEX_MAX_IDENT + 1];
  int nparams;
  char *body; /* owned */
  size_t len;
  const char *file; /* where it was defined (kept in the parser's name list) */
  int line, col;    /* of the body's first character */
} macro_t;

typedef struct sdr_parser {
  sdr_scene_t *scene;
  char *err;
  size_t errlen;
  int failed;

  src_file_t files[MAX_INCLUDE_DEPTH + 1];
  int nfiles;
  char **names; /* every file name read, kept to the end for locations (owned) */
  size_t nnames, capnames;

  sdr_token_t tok; /* the lookahead, valid when has_tok */
  int has_tok;
  const char *tok_file;

  symbol_t *syms; /* slots; free ones are chained from sym_free */
  size_t nsyms, capsyms;
  long *sym_head; /* hash chains by name, sym_nb of them (a power of two) */
  size_t sym_nb, sym_used;
  long sym_free;
  long depth_head[MAX_INCLUDE_DEPTH + 1]; /* symbols of each include depth */

  pobj_t *objs;
  size_t nobjs, capobjs;
  size_t *kids;
  size_t nkids, capkids;
  size_t *roots;
  size_t nroots, caproots;

  opener_t open[MAX_NESTING];
  int nopen;
  frame_t frames[MAX_NESTING];
  int nframes;
  int expr_depth;
  int dir_depth;
  int drop_semicolon;    /* the next token may be an optional ';' after a declared object */
  int rel_ok;            /* inside parentheses: comparisons, & | and ?: are allowed (POV's rule) */
  int noeval;            /* > 0 in the branch ?: does not take: no arithmetic errors there */
  long total_iterations; /* #while and #for rounds so far */
  long includes;         /* #include directives read so far */
  int camera_line;
  int media_line;     /* the AppNote / physical media (one per scene) */
  loc_t media_at;     /* its media keyword, for the checks made once the scene is whole */
  int pov_media_line; /* the first POV-Ray media */
  size_t lights_cap;
  /* POV-Ray media and density blocks, as parsed (templates: each container gets its own copy,
   * placed by its transform, at the end) */
  sdr_pov_media_t *pmed;
  size_t npmed, cappmed;
  sdr_density_t *pdens;
  size_t npdens, cappdens;
  size_t caps_grids;
  macro_t *macros;
  size_t nmacros, capmacros;
  int no_expand;        /* > 0: an identifier is a name being defined, not a macro call */
  size_t skip_end;      /* byte offset of the #end that ended the last skip_block */
  int warned_noise_gen; /* the noise_generator 1/2 substitution was reported */
} sdr_parser_t;

/* What a density { } block said, in both readings: POV-Ray's pattern block (d) and the AppNote
 * noise (octaves, frequency, lacunarity/lambda, gain/omega, smokevary, use_noise). */
typedef struct dens_read {
  size_t idx; /* its density in the store */
  int octaves, has_octaves;
  double frequency, lambda, omega, smokevary;
  int has_frequency, has_lambda, has_omega, has_smokevary;
  int use_noise, has_use_noise;
  int has_xform;
  loc_t pov_at; /* the first POV-Ray-only item (has_pov) */
  int has_pov;
  loc_t appnote_at; /* the first AppNote-only item (has_appnote) */
  int has_appnote;
} dens_read_t;

/* State of one object's modifiers, for the checks that need the whole object. */
typedef struct objctx {
  size_t idx;
  const char *what;
  int top;     /* a top-level object (may hold the media) */
  int rotated; /* a rotate or matrix was seen at rot */
  loc_t rot;
  int media; /* an interior with media was parsed */
} objctx_t;

/* ---- errors and memory (parser.c) ---- */

void sdr_perr_v(sdr_parser_t *p, const loc_t *at, const char *fmt, va_list ap);
void sdr_pwarn(sdr_parser_t *p, const char *file, int line, const char *fmt, ...);
void sdr_perr(sdr_parser_t *p, const loc_t *at, const char *fmt, ...);
void sdr_loc_of(const sdr_token_t *t, const char *file, loc_t *l);
loc_t sdr_here(sdr_parser_t *p);
void sdr_perr_here(sdr_parser_t *p, const char *fmt, ...);
int sdr_grow(sdr_parser_t *p, void **arr, size_t *cap, size_t need, size_t sz);
char *sdr_dup_str(const char *s);

/* ---- the preprocessor (parse_pre.c) ---- */

int sdr_read_file(const char *path, char **text, size_t *len, char *why, size_t whylen);
int sdr_push_file(sdr_parser_t *p, const char *name, char *text, size_t len);
void sdr_pop_file(sdr_parser_t *p);
const sdr_token_t *sdr_peek(sdr_parser_t *p);
void sdr_consume(sdr_parser_t *p);
int sdr_accept(sdr_parser_t *p, int kind);
int sdr_expect(sdr_parser_t *p, int kind);
int sdr_open_block(sdr_parser_t *p, char closer, const char *what, const loc_t *at);
int sdr_begin_block(sdr_parser_t *p, const char *what, const loc_t *kw);
int sdr_end_block(sdr_parser_t *p);
int sdr_sym_init(sdr_parser_t *p);
symbol_t *sdr_sym_find(sdr_parser_t *p, const char *name);
void sdr_define_clock(sdr_parser_t *p, const sdr_anim_t *a);

/* ---- values and expressions (parse_expr.c) ---- */

const char *sdr_type_name(const value_t *v, char buf[32]);
void sdr_set_float(value_t *v, double f);
int sdr_truth(double f);
int sdr_check_float(sdr_parser_t *p, const value_t *v, const loc_t *at);
int sdr_is_object_keyword(int k);
int sdr_starts_expression(sdr_parser_t *p);
void sdr_parse_expr(sdr_parser_t *p, value_t *out);
double sdr_parse_float(sdr_parser_t *p);
sdr_vec3_t sdr_parse_vector(sdr_parser_t *p);
void sdr_parse_color5(sdr_parser_t *p, double c[5]);
sdr_rgb_t sdr_parse_rgb(sdr_parser_t *p);
double sdr_parse_int(sdr_parser_t *p, const char *what, double lo, double hi);
double sdr_parse_positive(sdr_parser_t *p, const char *what);
double sdr_parse_nonneg(sdr_parser_t *p, const char *what);
int sdr_parse_bool_opt(sdr_parser_t *p);
int sdr_parse_name(sdr_parser_t *p, const char *const *names, int n, const char *expected);
void sdr_bad_item(sdr_parser_t *p, const char *what);

/* ---- objects (parse_object.c) ---- */

void sdr_material_default(sdr_material_t *m);
void sdr_parse_pigment_block(sdr_parser_t *p, double color[5]);
void sdr_parse_finish_block(sdr_parser_t *p, double fin[2]);
int sdr_parse_transform(sdr_parser_t *p, sdr_xform_t *t, loc_t *rot_at, int *rotated);
size_t sdr_parse_object(sdr_parser_t *p, int top);

/* ---- media (parse_media.c) ---- */

void sdr_xform_invert(sdr_xform_t *t);
void sdr_parse_density_block(sdr_parser_t *p, dens_read_t *dr, const loc_t *kw);
void sdr_density_as_pov(sdr_parser_t *p, const dens_read_t *dr);
void sdr_check_rgb_range(sdr_parser_t *p, sdr_rgb_t c, const char *what, double hi,
                         const loc_t *at);
void sdr_check_media_numbers(sdr_parser_t *p);
int sdr_parse_media(sdr_parser_t *p, size_t *pov_idx);
void sdr_parse_interior(sdr_parser_t *p, objctx_t *c);

/* ---- the scene items (parse_stmt.c) ---- */

void sdr_parse_scene(sdr_parser_t *p);

/* ---- from the store to the scene (parse_scene.c) ---- */

int sdr_emit_containers(sdr_parser_t *p);
int sdr_emit_scene(sdr_parser_t *p);

#endif
