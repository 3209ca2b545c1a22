/* parser.c: the .sds scene language, a state-passing recursive descent (see parser.h and
 * docs/scene-language.md).
 *
 * Every function takes the one sdr_parser_t. The first error sets a sticky flag and the message;
 * from then on peek() only returns end-of-file, so every loop unwinds and nothing else is
 * reported (no longjmp). Lookahead is lazy (one token, fetched on demand) so that a directive
 * runs exactly when the parser reaches it in the text: directives (#declare, #include, #if,
 * #while, ...) are handled inside the token fetch and may appear between any two tokens, as in
 * POV-Ray.
 *
 * Objects are built in a parser-owned store (declared objects live there too, and
 * `object { Name }` deep-copies them); at the end the objects reachable from the top level are
 * copied into the scene in depth-first order, with materials inherited down the CSG trees.
 */
/* realpath() is XSI, beyond the POSIX level the build asks for */
#define _XOPEN_SOURCE 700

#include "parser.h"

#include <errno.h>
#include <limits.h>
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "fileio.h"
#include "geometry.h"
#include "lexer.h"
#include "pattern.h"
#include "vdb.h"

#define MAX_INCLUDE_DEPTH 16
#define MAX_NESTING 64           /* blocks, expressions, CSG trees, directives */
#define MAX_FILE_SIZE (16L << 20)
/* The work limits below may be lowered at build time (tests/fuzz/fuzz.mk does, so that an input
 * reaching one costs the instrumented fuzzer milliseconds, not seconds). */
#ifndef MAX_OBJECTS
#define MAX_OBJECTS 100000       /* in the store, declared objects and copies included */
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
  VT_FLOAT, VT_VECTOR, VT_COLOR, VT_OBJECT, VT_PIGMENT, VT_FINISH,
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
  char *real;       /* canonical path for cycle detection (owned), or NULL */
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

static const char *frame_name(frame_kind_t k)
{
  return k == FRAME_WHILE ? "#while" : k == FRAME_FOR ? "#for" : "#if";
}

typedef struct pobj {
  sdr_object_t o;
  int has_pigment, has_finish;
  int height; /* 1 for a shape, 1 + the tallest child for CSG */
  /* POV-Ray media in the interior: the parser's media store [media_first, + media_n), and the
   * object's transform when the interior was read (transforms before it do not move the media,
   * as in POV-Ray) */
  size_t media_first, media_n;
  sdr_xform_t media_base;
  loc_t media_at;     /* the interior keyword, for messages */
} pobj_t;

/* A #macro: its parameters and a copy of its body (the text up to its #end). */
typedef struct macro {
  char name[SDR_LEX_MAX_IDENT + 1];
  char params[16][SDR_LEX_MAX_IDENT + 1];
  int nparams;
  char *body;         /* owned */
  size_t len;
  const char *file;   /* where it was defined (kept in the parser's name list) */
  int line, col;      /* of the body's first character */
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
  int drop_semicolon; /* the next token may be an optional ';' after a declared object */
  int rel_ok; /* inside parentheses: comparisons, & | and ?: are allowed (POV's rule) */
  int noeval; /* > 0 in the branch ?: does not take: no arithmetic errors there */
  long total_iterations; /* #while and #for rounds so far */
  long includes;         /* #include directives read so far */
  int camera_line;
  int media_line;         /* the AppNote / physical media (one per scene) */
  loc_t media_at;         /* its media keyword, for the checks made once the scene is whole */
  int pov_media_line;     /* the first POV-Ray media */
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
  int no_expand;          /* > 0: an identifier is a name being defined, not a macro call */
  size_t skip_end;        /* byte offset of the #end that ended the last skip_block */
  int warned_noise_gen;   /* the noise_generator 1/2 substitution was reported */
} sdr_parser_t;

/* ---- errors --------------------------------------------------------------------------- */

static void perr_v(sdr_parser_t *p, const loc_t *at, const char *fmt, va_list ap)
{
  char msg[512];
  if (p->failed) return;
  p->failed = 1;
  vsnprintf(msg, sizeof msg, fmt, ap);
  if (p->errlen == 0) return;
  if (at->near[0])
    snprintf(p->err, p->errlen, "%s:%d:%d: error: %s near '%s'", at->file, at->line, at->col, msg,
             at->near);
  else
    snprintf(p->err, p->errlen, "%s:%d:%d: error: %s", at->file, at->line, at->col, msg);
}

/* A warning: "file:line: warning: message" appended to the scene's warnings (the parser prints
 * nothing itself). */
static void pwarn(sdr_parser_t *p, const char *file, int line, const char *fmt, ...)
{
  char msg[600], *w;
  size_t old = p->scene->warnings ? strlen(p->scene->warnings) : 0, n;
  va_list ap;
  va_start(ap, fmt);
  n = (size_t)snprintf(msg, sizeof msg, "%s:%d: warning: ", file, line);
  if (n < sizeof msg) vsnprintf(msg + n, sizeof msg - n, fmt, ap);
  va_end(ap);
  n = strlen(msg);
  w = realloc(p->scene->warnings, old + n + 2);
  if (w == NULL) return; /* a lost warning is no error */
  memcpy(w + old, msg, n);
  w[old + n] = '\n';
  w[old + n + 1] = '\0';
  p->scene->warnings = w;
}

static void perr(sdr_parser_t *p, const loc_t *at, const char *fmt, ...)
{
  va_list ap;
  va_start(ap, fmt);
  perr_v(p, at, fmt, ap);
  va_end(ap);
}

static void loc_of(const sdr_token_t *t, const char *file, loc_t *l)
{
  l->file = file;
  l->line = t->line;
  l->col = t->col;
  if (t->kind == SDR_TOK_EOF)
    l->near[0] = '\0';
  else if (t->kind == SDR_TOK_STRING)
    snprintf(l->near, sizeof l->near, "\"%.40s\"", t->text);
  else
    snprintf(l->near, sizeof l->near, "%.40s", t->text);
}

static const sdr_token_t *peek(sdr_parser_t *p);

/* The location of the lookahead token. */
static loc_t here(sdr_parser_t *p)
{
  loc_t l;
  loc_of(peek(p), p->tok_file, &l);
  return l;
}

/* An error at the lookahead. At the end of the file an open block explains it better than
 * "expected ...", so the innermost one is named instead. */
static void perr_here(sdr_parser_t *p, const char *fmt, ...)
{
  loc_t l = here(p);
  va_list ap;
  if (peek(p)->kind == SDR_TOK_EOF && p->nopen > 0) {
    const opener_t *o = &p->open[p->nopen - 1];
    if (o->file == l.file)
      perr(p, &l, "missing '%c' to close '%s' opened at line %d", o->closer, o->what, o->line);
    else
      perr(p, &l, "missing '%c' to close '%s' opened at %s:%d", o->closer, o->what, o->file,
           o->line);
    return;
  }
  va_start(ap, fmt);
  perr_v(p, &l, fmt, ap);
  va_end(ap);
}

/* ---- memory ----------------------------------------------------------------------------- */

/* Grow *arr (elements of size sz, capacity *cap) to hold need elements. */
static int grow(sdr_parser_t *p, void **arr, size_t *cap, size_t need, size_t sz)
{
  size_t ncap;
  void *np;
  if (need <= *cap) return 0;
  ncap = *cap ? *cap : 16;
  while (ncap < need) ncap *= 2;
  np = realloc(*arr, ncap * sz);
  if (np == NULL) {
    loc_t l;
    l.file = p->tok_file ? p->tok_file : "?";
    l.line = p->has_tok ? p->tok.line : 0;
    l.col = p->has_tok ? p->tok.col : 0;
    l.near[0] = '\0';
    perr(p, &l, "out of memory");
    return -1;
  }
  *arr = np;
  *cap = ncap;
  return 0;
}

static char *dup_str(const char *s)
{
  size_t n = strlen(s) + 1;
  char *d = malloc(n);
  if (d) memcpy(d, s, n);
  return d;
}

/* ---- files and tokens ------------------------------------------------------------------- */

/* Read a whole file, refusing more than MAX_FILE_SIZE bytes. The descriptor is checked before
 * anything is read: a regular file (its size bounded before reading), or a pipe or FIFO (as
 * `sdray <(gen)` gives; bounded while reading); a device or directory is refused, and a FIFO
 * without a writer does not block the open. Returns 0, or -1 with a reason. */
static int read_file(const char *path, char **text, size_t *len, char *why, size_t whylen)
{
  unsigned char *data = NULL;
  long long size;
  size_t n = 0;
  int fd, rc;
  char msg[512];
  if (sdr_file_open_input(path, 1, &fd, &size, msg, sizeof msg) != 0) {
    struct stat st;
    if (stat(path, &st) != 0)
      snprintf(why, whylen, "cannot open '%.400s': %s", path, strerror(errno));
    else
      snprintf(why, whylen, "cannot read '%.400s': %s", path,
               S_ISDIR(st.st_mode) ? strerror(EISDIR) : "not a regular file or a pipe");
    return -1;
  }
  if (size > (long long)MAX_FILE_SIZE) {
    close(fd);
    snprintf(why, whylen, "'%.400s' is too large (max 16 MiB)", path);
    return -1;
  }
  rc = sdr_file_read_fd(fd, path, (size_t)MAX_FILE_SIZE, &data, &n, msg, sizeof msg);
  close(fd);
  if (rc != 0) {
    if (strstr(msg, "too large") != NULL)
      snprintf(why, whylen, "'%.400s' is too large (max 16 MiB)", path);
    else if (strstr(msg, "out of memory") != NULL)
      snprintf(why, whylen, "out of memory reading '%.400s'", path);
    else
      snprintf(why, whylen, "cannot read '%.400s': %s", path, strerror(errno));
    return -1;
  }
  if (size < 0 && n == 0) {
    /* a FIFO nobody writes to reads as empty at once: not an (empty) scene, a mistake */
    free(data);
    snprintf(why, whylen, "cannot read '%.400s': a pipe or FIFO that gave nothing (no writer?)",
             path);
    return -1;
  }
  {
    /* the parser wants room for a terminating NUL */
    char *buf = realloc(data, n + 1);
    if (buf == NULL) {
      free(data);
      snprintf(why, whylen, "out of memory reading '%.400s'", path);
      return -1;
    }
    *text = buf;
    *len = n;
  }
  return 0;
}

static const char *keep_name(sdr_parser_t *p, const char *name)
{
  char *d;
  if (grow(p, (void **)&p->names, &p->capnames, p->nnames + 1, sizeof *p->names) != 0) return NULL;
  d = dup_str(name);
  if (d == NULL) return NULL;
  p->names[p->nnames++] = d;
  return d;
}

/* Push a source buffer (text owned from now on). */
static int push_file(sdr_parser_t *p, const char *name, char *text, size_t len)
{
  src_file_t *f = &p->files[p->nfiles];
  f->name = keep_name(p, name);
  if (f->name == NULL) {
    free(text);
    return -1;
  }
  f->text = text;
  f->len = len;
  f->real = realpath(name, NULL);
  sdr_lexer_init(&f->lx, text, len);
  p->nfiles++;
  return 0;
}

static void sym_remove(sdr_parser_t *p, long idx);

/* Forget the #local names of the file at include depth `depth` (it has ended). */
static void drop_locals(sdr_parser_t *p, int depth)
{
  long i = p->depth_head[depth];
  while (i >= 0) {
    long next = p->syms[i].dnext;
    sym_remove(p, i);
    i = next;
  }
  p->depth_head[depth] = -1;
}

static void pop_file(sdr_parser_t *p)
{
  src_file_t *f = &p->files[--p->nfiles];
  free(f->text);
  free(f->real);
  f->text = NULL;
  f->real = NULL;
  drop_locals(p, p->nfiles);
}

static void handle_directive(sdr_parser_t *p, const sdr_token_t *d, const char *file);
static void invoke_macro(sdr_parser_t *p, size_t mi, const sdr_token_t *t);
static symbol_t *sym_find(sdr_parser_t *p, const char *name);

/* Fetch the next raw token of the innermost file into *t (directives included). Lexical errors
 * are reported here. */
static int raw_next(sdr_parser_t *p, sdr_token_t *t)
{
  src_file_t *f = &p->files[p->nfiles - 1];
  int k = sdr_lexer_next(&f->lx, t);
  p->tok_file = f->name;
  if (k == SDR_TOK_ERROR) {
    loc_t l;
    loc_of(t, f->name, &l);
    perr(p, &l, "%s", f->lx.msg);
    t->kind = SDR_TOK_EOF;
    t->text[0] = '\0';
  }
  return t->kind;
}

/* The lookahead token, fetched if needed. Handles directives and the ends of included files.
 * After an error it is always end of file. */
static const sdr_token_t *peek(sdr_parser_t *p)
{
  while (!p->has_tok) {
    int k;
    if (p->failed) {
      p->tok.kind = SDR_TOK_EOF;
      p->tok.text[0] = '\0';
      if (p->tok_file == NULL) p->tok_file = p->files[0].name;
      p->has_tok = 1;
      break;
    }
    k = raw_next(p, &p->tok);
    if (p->failed) continue;
    if (p->drop_semicolon) {
      p->drop_semicolon = 0;
      if (k == ';') continue;
    }
    if (k == SDR_TOK_EOF) {
      int depth = p->nfiles - 1;
      if (p->nframes > 0 && p->frames[p->nframes - 1].file == depth) {
        loc_t l;
        const frame_t *fr = &p->frames[p->nframes - 1];
        loc_of(&p->tok, p->tok_file, &l);
        perr(p, &l, "missing '#end' to close '%s' opened at line %d", frame_name(fr->kind),
             fr->line);
        continue;
      }
      if (depth > 0) {
        pop_file(p);
        continue;
      }
      p->has_tok = 1;
    } else if (k > SDR_DIR_FIRST_ && k < SDR_KW_FIRST_) {
      sdr_token_t d = p->tok;
      handle_directive(p, &d, p->tok_file);
    } else if (k == SDR_TOK_IDENT && !p->no_expand && sym_find(p, p->tok.text) &&
               sym_find(p, p->tok.text)->val.type == VT_MACRO) {
      sdr_token_t d = p->tok;
      invoke_macro(p, sym_find(p, p->tok.text)->val.obj, &d);
    } else {
      p->has_tok = 1;
    }
  }
  return &p->tok;
}

static void consume(sdr_parser_t *p)
{
  peek(p);
  if (p->tok.kind != SDR_TOK_EOF) p->has_tok = 0;
}

static int accept(sdr_parser_t *p, int kind)
{
  if (peek(p)->kind != kind) return 0;
  consume(p);
  return 1;
}

static const char *kind_spelling(int kind, char buf[2])
{
  if (kind < 256) {
    buf[0] = (char)kind;
    buf[1] = '\0';
    return buf;
  }
  return sdr_token_kind_name(kind);
}

static int expect(sdr_parser_t *p, int kind)
{
  char b[2];
  if (accept(p, kind)) return 1;
  perr_here(p, "expected '%s'", kind_spelling(kind, b));
  return 0;
}

/* Open a block or bracket: the token that opens it has been consumed at location at. */
static int open_block(sdr_parser_t *p, char closer, const char *what, const loc_t *at)
{
  if (p->nopen >= MAX_NESTING) {
    perr(p, at, "blocks nested too deeply (max %d)", MAX_NESTING);
    return 0;
  }
  p->open[p->nopen].closer = closer;
  p->open[p->nopen].what = what;
  p->open[p->nopen].file = at->file;
  p->open[p->nopen].line = at->line;
  p->nopen++;
  return 1;
}

/* '{' after a block keyword (already consumed at kw). */
static int begin_block(sdr_parser_t *p, const char *what, const loc_t *kw)
{
  if (!expect(p, '{')) return 0;
  return open_block(p, '}', what, kw);
}

/* Consume the closer if it is next and pop the block; returns 1 when the block ended. At end of
 * file it reports the unclosed block (via perr_here) and also returns 1. */
static int end_block(sdr_parser_t *p)
{
  char closer = p->open[p->nopen - 1].closer;
  if (accept(p, (unsigned char)closer)) {
    p->nopen--;
    return 1;
  }
  if (peek(p)->kind == SDR_TOK_EOF) {
    perr_here(p, "%s", ""); /* at end of file perr_here names the open block */
    return 1;
  }
  return 0;
}

/* ---- symbols ---------------------------------------------------------------------------- */

/* Symbols live in a hash table (FNV-1a of the name), so that a scene with very many names
 * stays linear. A name may exist once per depth; the deepest visible one wins. */
static unsigned long sym_hash(const sdr_parser_t *p, const char *name)
{
  unsigned long h = 2166136261ul;
  for (; *name; name++) h = ((h ^ (unsigned char)*name) * 16777619ul) & 0xfffffffful;
  return h & (p->sym_nb - 1);
}

/* (Re)build the hash heads with nb buckets, relinking every symbol in use. Returns 0 or -1. */
static int sym_rehash(sdr_parser_t *p, size_t nb)
{
  long *heads = malloc(nb * sizeof *heads);
  size_t i;
  if (heads == NULL) return -1;
  for (i = 0; i < nb; i++) heads[i] = -1;
  free(p->sym_head);
  p->sym_head = heads;
  p->sym_nb = nb;
  for (i = 0; i < p->nsyms; i++)
    if (p->syms[i].name[0] != '\0') {
      unsigned long h = sym_hash(p, p->syms[i].name);
      p->syms[i].next = heads[h];
      heads[h] = (long)i;
    }
  return 0;
}

static int sym_init(sdr_parser_t *p)
{
  int i;
  for (i = 0; i <= MAX_INCLUDE_DEPTH; i++) p->depth_head[i] = -1;
  p->sym_free = -1;
  return sym_rehash(p, SYM_BUCKETS_MIN);
}

static symbol_t *sym_find(sdr_parser_t *p, const char *name)
{
  symbol_t *best = NULL;
  long i;
  for (i = p->sym_head[sym_hash(p, name)]; i >= 0; i = p->syms[i].next)
    if (strcmp(p->syms[i].name, name) == 0 && (best == NULL || p->syms[i].depth > best->depth))
      best = &p->syms[i];
  return best;
}

static void sym_set(sdr_parser_t *p, const char *name, int depth, const value_t *v)
{
  unsigned long h = sym_hash(p, name);
  long i;
  symbol_t *sy;
  for (i = p->sym_head[h]; i >= 0; i = p->syms[i].next)
    if (p->syms[i].depth == depth && strcmp(p->syms[i].name, name) == 0) {
      p->syms[i].val = *v;
      return;
    }
  if (p->sym_used + 1 > 2 * p->sym_nb) { /* keep the chains short */
    if (sym_rehash(p, 2 * p->sym_nb) != 0) {
      perr_here(p, "out of memory");
      return;
    }
    h = sym_hash(p, name);
  }
  p->sym_used++;
  if (p->sym_free >= 0) {
    i = p->sym_free;
    p->sym_free = p->syms[i].next;
  } else {
    if (grow(p, (void **)&p->syms, &p->capsyms, p->nsyms + 1, sizeof *p->syms) != 0) return;
    i = (long)p->nsyms++;
  }
  sy = &p->syms[i];
  strcpy(sy->name, name);
  sy->depth = depth;
  sy->val = *v;
  sy->next = p->sym_head[h];
  p->sym_head[h] = i;
  sy->dnext = p->depth_head[depth];
  p->depth_head[depth] = i;
}

/* Unlink a symbol from its hash chain and free its slot (the caller fixes the depth list). */
static void sym_remove(sdr_parser_t *p, long idx)
{
  long *link = &p->sym_head[sym_hash(p, p->syms[idx].name)];
  while (*link >= 0 && *link != idx) link = &p->syms[*link].next;
  if (*link == idx) *link = p->syms[idx].next;
  p->syms[idx].name[0] = '\0';
  p->syms[idx].next = p->sym_free;
  p->sym_free = idx;
  p->sym_used--;
}

/* ---- values ----------------------------------------------------------------------------- */

/* The type of a value with its article, for messages: "a float", "an object". */
static const char *type_name(const value_t *v, char buf[32])
{
  switch (v->type) {
  case VT_FLOAT: return "a float";
  case VT_VECTOR:
    if (v->n == 3) return "a vector";
    snprintf(buf, 32, "a %d-component vector", v->n);
    return buf;
  case VT_COLOR: return "a colour";
  case VT_OBJECT: return "an object";
  case VT_PIGMENT: return "a pigment";
  case VT_DENSITY: return "a density";
  case VT_MEDIA: return "a media";
  case VT_MACRO: return "a macro";
  default: return "a finish";
  }
}

static void set_float(value_t *v, double f)
{
  memset(v, 0, sizeof *v);
  v->type = VT_FLOAT;
  v->n = 1;
  v->v[0] = f;
}

static void set_vec3(value_t *v, double x, double y, double z)
{
  memset(v, 0, sizeof *v);
  v->type = VT_VECTOR;
  v->n = 3;
  v->v[0] = x;
  v->v[1] = y;
  v->v[2] = z;
}

static int truth(double f)
{
  return fabs(f) >= FALSE_EPSILON;
}

static int check_float(sdr_parser_t *p, const value_t *v, const loc_t *at)
{
  char b[32];
  if (v->type == VT_FLOAT) return 1;
  perr(p, at, "expected a float, found %s", type_name(v, b));
  return 0;
}

/* A float, vector or colour can take part in arithmetic; objects and materials cannot. */
static int check_arith(sdr_parser_t *p, const value_t *v, const loc_t *at)
{
  char b[32];
  if (v->type == VT_FLOAT || v->type == VT_VECTOR || v->type == VT_COLOR) return 1;
  perr(p, at, "%s cannot be used in an expression", type_name(v, b));
  return 0;
}

static int check_finite_value(sdr_parser_t *p, const value_t *v, const loc_t *at, const char *what)
{
  int i;
  if (p->noeval) return 1;
  for (i = 0; i < v->n; i++)
    if (!isfinite(v->v[i])) {
      if (what)
        perr(p, at, "result of '%s' is not a finite number", what);
      else
        perr(p, at, "result is not a finite number");
      return 0;
    }
  return 1;
}

/* Bring a and b to a common shape for a binary operator: a float is promoted to the other
 * side's vector or colour; vectors must have the same size; vectors and colours do not mix. */
static int unify(sdr_parser_t *p, value_t *a, value_t *b, const loc_t *at)
{
  int i;
  char b1[32], b2[32];
  if (a->type == b->type && a->n == b->n) return 1;
  if (a->type == VT_FLOAT) {
    double f = a->v[0];
    *a = *b;
    for (i = 0; i < a->n; i++) a->v[i] = f;
    return 1;
  }
  if (b->type == VT_FLOAT) {
    double f = b->v[0];
    *b = *a;
    for (i = 0; i < b->n; i++) b->v[i] = f;
    return 1;
  }
  perr(p, at, "cannot combine %s and %s", type_name(a, b1), type_name(b, b2));
  return 0;
}

/* a := a op b, op one of + - * / (component-wise on vectors and colours). */
static void arith(sdr_parser_t *p, value_t *a, value_t *b, int op, const loc_t *at)
{
  int i;
  if (!check_arith(p, a, at) || !check_arith(p, b, at) || !unify(p, a, b, at)) return;
  for (i = 0; i < a->n; i++) {
    double x = a->v[i], y = b->v[i];
    switch (op) {
    case '+': a->v[i] = x + y; break;
    case '-': a->v[i] = x - y; break;
    case '*': a->v[i] = x * y; break;
    default:
      if (y == 0.0) {
        if (!p->noeval) perr(p, at, "division by zero");
        a->v[i] = 0.0;
      } else {
        a->v[i] = x / y;
      }
      break;
    }
  }
  check_finite_value(p, a, at, NULL);
}

/* ---- expressions ------------------------------------------------------------------------ */

static void parse_expr(sdr_parser_t *p, value_t *out);
static void parse_sum(sdr_parser_t *p, value_t *out);
static void parse_unary(sdr_parser_t *p, value_t *out);
static size_t parse_object(sdr_parser_t *p, int top);

static int enter_expr(sdr_parser_t *p)
{
  if (p->expr_depth >= MAX_NESTING) {
    perr_here(p, "expression nested too deeply (max %d)", MAX_NESTING);
    return 0;
  }
  p->expr_depth++;
  return 1;
}

static int is_object_keyword(int k)
{
  return k == SDR_KW_BOX || k == SDR_KW_SPHERE || k == SDR_KW_PLANE || k == SDR_KW_CYLINDER ||
         k == SDR_KW_CONE || k == SDR_KW_TORUS || k == SDR_KW_UNION ||
         k == SDR_KW_MERGE || k == SDR_KW_DIFFERENCE || k == SDR_KW_INTERSECTION ||
         k == SDR_KW_OBJECT;
}

/* The built-in functions: name, argument count (-2: two or more), argument kind (0 floats,
 * 1 vectors). */
typedef struct func_info {
  int kw;
  int nargs;
  int vec_args;
} func_info_t;

static const func_info_t functions[] = {
    {SDR_KW_SIN, 1, 0},     {SDR_KW_COS, 1, 0},        {SDR_KW_TAN, 1, 0},
    {SDR_KW_ASIN, 1, 0},    {SDR_KW_ACOS, 1, 0},       {SDR_KW_ATAN, 1, 0},
    {SDR_KW_ATAN2, 2, 0},   {SDR_KW_SQRT, 1, 0},       {SDR_KW_POW, 2, 0},
    {SDR_KW_EXP, 1, 0},     {SDR_KW_LOG, 1, 0},        {SDR_KW_LN, 1, 0},
    {SDR_KW_ABS, 1, 0},     {SDR_KW_MIN, -2, 0},       {SDR_KW_MAX, -2, 0},
    {SDR_KW_FLOOR, 1, 0},   {SDR_KW_CEIL, 1, 0},       {SDR_KW_INT, 1, 0},
    {SDR_KW_MOD, 2, 0},     {SDR_KW_RADIANS, 1, 0},    {SDR_KW_DEGREES, 1, 0},
    {SDR_KW_VLENGTH, 1, 1}, {SDR_KW_VNORMALIZE, 1, 1}, {SDR_KW_VDOT, 2, 1},
    {SDR_KW_VCROSS, 2, 1},  {SDR_KW_VROTATE, 2, 1},
};

static const func_info_t *find_function(int kw)
{
  size_t i;
  for (i = 0; i < sizeof functions / sizeof functions[0]; i++)
    if (functions[i].kw == kw) return &functions[i];
  return NULL;
}

static int starts_expression(sdr_parser_t *p)
{
  const sdr_token_t *t = peek(p);
  switch (t->kind) {
  case SDR_TOK_NUMBER: case '(': case '<': case '-': case '+': case '!':
  case SDR_KW_X: case SDR_KW_Y: case SDR_KW_Z: case SDR_KW_PI: case SDR_KW_TRUE:
  case SDR_KW_FALSE: case SDR_KW_YES: case SDR_KW_NO: case SDR_KW_ON: case SDR_KW_OFF:
  case SDR_KW_RGB: case SDR_KW_RGBF: case SDR_KW_RGBT: case SDR_KW_RGBFT: case SDR_KW_COLOR:
  case SDR_KW_COLOUR:
    return 1;
  case SDR_TOK_IDENT:
    return sym_find(p, t->text) != NULL;
  default:
    return find_function(t->kind) != NULL;
  }
}

/* Turn an rgb/rgbf/rgbt/rgbft operand into a colour. */
static void make_color(sdr_parser_t *p, int kw, value_t *v, const loc_t *at)
{
  /* components of the operand by keyword: rgb 3, rgbf/rgbt 4, rgbft 5 */
  int want = kw == SDR_KW_RGB ? 3 : kw == SDR_KW_RGBFT ? 5 : 4;
  double c[5] = {0, 0, 0, 0, 0};
  int i;
  char b[32];
  if (v->type == VT_FLOAT) {
    for (i = 0; i < want; i++) c[i] = v->v[0];
  } else if (v->type == VT_VECTOR && v->n == want) {
    for (i = 0; i < want; i++) c[i] = v->v[i];
  } else {
    perr(p, at, "'%s' needs a float or a %d-component vector, found %s",
         sdr_token_kind_name(kw), want, type_name(v, b));
    return;
  }
  if (kw == SDR_KW_RGBT) { /* <r,g,b,t> */
    c[4] = c[3];
    c[3] = 0.0;
  }
  memset(v, 0, sizeof *v);
  v->type = VT_COLOR;
  v->n = 5;
  memcpy(v->v, c, sizeof c);
}

/* A value in a colour context: colours as they are; a float is grey; a vector is rgb (3), rgbf
 * (4) or rgbft (5), as in POV-Ray. */
static int to_color(sdr_parser_t *p, value_t *v, const loc_t *at)
{
  char b[32];
  if (v->type == VT_COLOR) return 1;
  if (v->type == VT_FLOAT) {
    make_color(p, SDR_KW_RGB, v, at);
    return !p->failed;
  }
  if (v->type == VT_VECTOR) {
    make_color(p, v->n == 3 ? SDR_KW_RGB : v->n == 4 ? SDR_KW_RGBF : SDR_KW_RGBFT, v, at);
    return !p->failed;
  }
  perr(p, at, "expected a colour, found %s", type_name(v, b));
  return 0;
}

static int to_vec3(sdr_parser_t *p, value_t *v, const loc_t *at)
{
  char b[32];
  if (v->type == VT_FLOAT) {
    set_vec3(v, v->v[0], v->v[0], v->v[0]);
    return 1;
  }
  if (v->type == VT_VECTOR && v->n == 3) return 1;
  perr(p, at, "expected a vector, found %s", type_name(v, b));
  return 0;
}

static sdr_vec3_t vec_of(const value_t *v)
{
  sdr_vec3_t r;
  r.x = v->v[0];
  r.y = v->v[1];
  r.z = v->v[2];
  return r;
}

/* call -> FUNCTION '(' expr {',' expr} ')' */
static void parse_call(sdr_parser_t *p, const func_info_t *fi, value_t *out)
{
  loc_t at = here(p), argloc[MAX_ARGS];
  const char *name = sdr_token_kind_name(fi->kw);
  value_t a[MAX_ARGS];
  int n = 0, i, saved_rel = p->rel_ok;
  double r = 0.0, x, y;
  consume(p);
  {
    loc_t l = here(p);
    if (!expect(p, '(') || !open_block(p, ')', "(", &l)) return;
  }
  p->rel_ok = 1;
  do {
    if (n == MAX_ARGS) {
      perr_here(p, "too many arguments to '%s' (max %d)", name, MAX_ARGS);
      break;
    }
    argloc[n] = here(p);
    parse_expr(p, &a[n]);
    n++;
  } while (!p->failed && accept(p, ','));
  p->rel_ok = saved_rel;
  if (p->failed || !end_block(p)) {
    if (!p->failed) perr_here(p, "expected ',' or ')'");
    return;
  }
  if (fi->nargs >= 0 ? n != fi->nargs : n < -fi->nargs) {
    perr(p, &at, "wrong number of arguments to '%s' (expects %s)", name,
         fi->nargs == 1 ? "1" : fi->nargs == 2 ? "2" : "2 or more");
    return;
  }
  for (i = 0; i < n; i++)
    if (fi->vec_args ? !to_vec3(p, &a[i], &argloc[i]) : !check_float(p, &a[i], &argloc[i]))
      return;
  x = a[0].v[0];
  y = n > 1 ? a[1].v[0] : 0.0;
  switch (fi->kw) {
  case SDR_KW_SIN: r = sin(x); break;
  case SDR_KW_COS: r = cos(x); break;
  case SDR_KW_TAN: r = tan(x); break;
  case SDR_KW_ASIN: r = asin(x); break;
  case SDR_KW_ACOS: r = acos(x); break;
  case SDR_KW_ATAN: r = atan(x); break;
  case SDR_KW_ATAN2: r = atan2(x, y); break;
  case SDR_KW_SQRT: r = sqrt(x); break;
  case SDR_KW_POW: r = pow(x, y); break;
  case SDR_KW_EXP: r = exp(x); break;
  case SDR_KW_LOG: r = log10(x); break; /* POV-Ray: log is base 10, ln is natural */
  case SDR_KW_LN: r = log(x); break;
  case SDR_KW_ABS: r = fabs(x); break;
  case SDR_KW_FLOOR: r = floor(x); break;
  case SDR_KW_CEIL: r = ceil(x); break;
  case SDR_KW_INT: r = x < 0 ? ceil(x) : floor(x); break; /* truncation, as POV */
  case SDR_KW_RADIANS: r = x * (3.14159265358979323846 / 180.0); break;
  case SDR_KW_DEGREES: r = x * (180.0 / 3.14159265358979323846); break;
  case SDR_KW_MIN:
  case SDR_KW_MAX:
    r = x;
    for (i = 1; i < n; i++)
      r = fi->kw == SDR_KW_MIN ? (a[i].v[0] < r ? a[i].v[0] : r) : (a[i].v[0] > r ? a[i].v[0] : r);
    break;
  case SDR_KW_MOD:
    if (y == 0.0) {
      if (!p->noeval) perr(p, &at, "division by zero");
      r = 0.0;
    } else {
      r = fmod(x, y);
    }
    break;
  case SDR_KW_VLENGTH:
    r = sqrt(x * x + a[0].v[1] * a[0].v[1] + a[0].v[2] * a[0].v[2]);
    break;
  case SDR_KW_VDOT:
    r = x * a[1].v[0] + a[0].v[1] * a[1].v[1] + a[0].v[2] * a[1].v[2];
    break;
  case SDR_KW_VNORMALIZE: {
    double len = sqrt(x * x + a[0].v[1] * a[0].v[1] + a[0].v[2] * a[0].v[2]);
    if (len == 0.0) {
      if (!p->noeval) perr(p, &at, "cannot normalize a zero vector");
      len = 1.0;
    }
    set_vec3(out, x / len, a[0].v[1] / len, a[0].v[2] / len);
    check_finite_value(p, out, &at, name);
    return;
  }
  case SDR_KW_VCROSS: {
    const double *u = a[0].v, *w = a[1].v;
    set_vec3(out, u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2], u[0] * w[1] - u[1] * w[0]);
    check_finite_value(p, out, &at, name);
    return;
  }
  default: { /* vrotate */
    sdr_xform_t t;
    sdr_vec3_t q;
    sdr_xform_rotate(&t, vec_of(&a[1]));
    q = sdr_xform_point(&t, vec_of(&a[0]));
    set_vec3(out, q.x, q.y, q.z);
    check_finite_value(p, out, &at, name);
    return;
  }
  }
  set_float(out, r);
  check_finite_value(p, out, &at, name);
}

/* vector -> '<' expr ',' expr ',' expr [',' expr [',' expr]] '>' */
static void parse_vector_literal(sdr_parser_t *p, value_t *out)
{
  loc_t at = here(p), cl;
  int saved_rel = p->rel_ok, n = 0;
  consume(p);
  if (!open_block(p, '>', "<", &at)) return;
  memset(out, 0, sizeof *out);
  out->type = VT_VECTOR;
  p->rel_ok = 0; /* '>' closes the vector here */
  do {
    value_t c;
    cl = here(p);
    if (n == 5) {
      perr(p, &cl, "a vector has at most 5 components");
      break;
    }
    parse_expr(p, &c);
    if (!p->failed && !check_float(p, &c, &cl)) break;
    out->v[n++] = c.v[0];
  } while (!p->failed && accept(p, ','));
  p->rel_ok = saved_rel;
  if (p->failed) return;
  if (!end_block(p)) {
    perr_here(p, "expected ',' or '>'");
    return;
  }
  if (n < 3) perr(p, &at, "a vector needs 3 to 5 components");
  out->n = n;
}

/* primary -> NUMBER | IDENT | '(' expr ')' | vector | 'x' | 'y' | 'z' | 'pi' | 'true' | 'false'
 *          | 'yes' | 'no' | 'on' | 'off' | ('rgb'|'rgbf'|'rgbt'|'rgbft') sum
 *          | ('color'|'colour') sum | call */
static void parse_primary(sdr_parser_t *p, value_t *out)
{
  const sdr_token_t *t = peek(p);
  loc_t at = here(p);
  const func_info_t *fi;
  set_float(out, 0.0);
  switch (t->kind) {
  case SDR_TOK_NUMBER:
    set_float(out, t->num);
    consume(p);
    return;
  case SDR_KW_X: set_vec3(out, 1, 0, 0); consume(p); return;
  case SDR_KW_Y: set_vec3(out, 0, 1, 0); consume(p); return;
  case SDR_KW_Z: set_vec3(out, 0, 0, 1); consume(p); return;
  case SDR_KW_PI: set_float(out, 3.14159265358979323846); consume(p); return;
  case SDR_KW_TRUE: case SDR_KW_YES: case SDR_KW_ON: set_float(out, 1); consume(p); return;
  case SDR_KW_FALSE: case SDR_KW_NO: case SDR_KW_OFF: set_float(out, 0); consume(p); return;
  case SDR_KW_RGB: case SDR_KW_RGBF: case SDR_KW_RGBT: case SDR_KW_RGBFT: {
    int kw = t->kind;
    loc_t ol;
    consume(p);
    ol = here(p);
    parse_sum(p, out);
    if (!p->failed) make_color(p, kw, out, &ol);
    return;
  }
  case SDR_KW_COLOR: case SDR_KW_COLOUR: {
    loc_t ol;
    consume(p);
    ol = here(p);
    parse_sum(p, out);
    if (!p->failed) to_color(p, out, &ol);
    return;
  }
  case '(': {
    int saved = p->rel_ok;
    consume(p);
    if (!open_block(p, ')', "(", &at)) return;
    p->rel_ok = 1;
    parse_expr(p, out);
    p->rel_ok = saved;
    if (!p->failed && !end_block(p)) perr_here(p, "expected ')'");
    return;
  }
  case '<':
    parse_vector_literal(p, out);
    return;
  case SDR_TOK_IDENT: {
    const symbol_t *s = sym_find(p, t->text);
    if (s == NULL) {
      perr(p, &at, "undeclared identifier");
      return;
    }
    *out = s->val;
    consume(p);
    return;
  }
  default:
    fi = find_function(t->kind);
    if (fi != NULL) {
      parse_call(p, fi, out);
      return;
    }
    perr_here(p, "expected an expression");
  }
}

/* postfix -> primary ['.' ('x'|'y'|'z'|'red'|'green'|'blue'|'filter'|'transmit')] */
static void parse_postfix(sdr_parser_t *p, value_t *out)
{
  loc_t at;
  const char *name;
  int idx = -1;
  char b[32];
  parse_primary(p, out);
  if (p->failed || peek(p)->kind != '.') return;
  consume(p);
  at = here(p);
  name = peek(p)->text;
  if (out->type == VT_VECTOR) {
    idx = peek(p)->kind == SDR_KW_X ? 0 : peek(p)->kind == SDR_KW_Y ? 1
        : peek(p)->kind == SDR_KW_Z ? 2 : -1;
  } else if (out->type == VT_COLOR) {
    static const char *const comp[] = {"red", "green", "blue", "filter", "transmit"};
    int i;
    for (i = 0; i < 5; i++)
      if (peek(p)->kind == SDR_TOK_IDENT && strcmp(name, comp[i]) == 0) idx = i;
  }
  if (idx < 0) {
    perr(p, &at, "not a component of %s", type_name(out, b));
    return;
  }
  consume(p);
  set_float(out, out->v[idx]);
}

/* unary -> ('-' | '+' | '!') unary | postfix */
static void parse_unary(sdr_parser_t *p, value_t *out)
{
  int k = peek(p)->kind;
  loc_t at = here(p);
  if (!enter_expr(p)) return;
  if (k == '-' || k == '+' || k == '!') {
    int i;
    consume(p);
    parse_unary(p, out);
    if (!p->failed) {
      if (k == '!') {
        if (check_float(p, out, &at)) set_float(out, truth(out->v[0]) ? 0.0 : 1.0);
      } else if (check_arith(p, out, &at) && k == '-') {
        for (i = 0; i < out->n; i++) out->v[i] = -out->v[i];
      }
    }
  } else {
    parse_postfix(p, out);
  }
  p->expr_depth--;
}

/* term -> unary {('*' | '/') unary} */
static void parse_term(sdr_parser_t *p, value_t *out)
{
  parse_unary(p, out);
  while (!p->failed && (peek(p)->kind == '*' || peek(p)->kind == '/')) {
    int op = peek(p)->kind;
    loc_t at = here(p);
    value_t b;
    consume(p);
    parse_unary(p, &b);
    if (!p->failed) arith(p, out, &b, op, &at);
  }
}

/* sum -> term {('+' | '-') term} */
static void parse_sum(sdr_parser_t *p, value_t *out)
{
  parse_term(p, out);
  while (!p->failed && (peek(p)->kind == '+' || peek(p)->kind == '-')) {
    int op = peek(p)->kind;
    loc_t at = here(p);
    value_t b;
    consume(p);
    parse_term(p, &b);
    if (!p->failed) arith(p, out, &b, op, &at);
  }
}

static int is_relational(int k)
{
  return k == '<' || k == '>' || k == '=' || k == SDR_TOK_LE || k == SDR_TOK_GE || k == SDR_TOK_NE;
}

/* rel -> sum {('<' | '<=' | '=' | '!=' | '>=' | '>') sum}   (inside parentheses only) */
static void parse_rel(sdr_parser_t *p, value_t *out)
{
  parse_sum(p, out);
  while (!p->failed && is_relational(peek(p)->kind)) {
    int op = peek(p)->kind, r = 0;
    loc_t at = here(p);
    value_t b;
    double x, y;
    consume(p);
    parse_sum(p, &b);
    if (p->failed || !check_float(p, out, &at) || !check_float(p, &b, &at)) return;
    x = out->v[0];
    y = b.v[0];
    switch (op) {
    case '<': r = x < y; break;
    case '>': r = x > y; break;
    case SDR_TOK_LE: r = x <= y; break;
    case SDR_TOK_GE: r = x >= y; break;
    case '=': r = fabs(x - y) < FALSE_EPSILON; break;
    default: r = fabs(x - y) >= FALSE_EPSILON; break;
    }
    set_float(out, r);
  }
}

/* logic -> rel {('&' | '|') rel}   (one level, left to right, as POV-Ray 3.7 evaluates them) */
static void parse_logic(sdr_parser_t *p, value_t *out)
{
  parse_rel(p, out);
  while (!p->failed && (peek(p)->kind == '&' || peek(p)->kind == '|')) {
    int op = peek(p)->kind;
    loc_t at = here(p);
    value_t b;
    consume(p);
    parse_rel(p, &b);
    if (p->failed || !check_float(p, out, &at) || !check_float(p, &b, &at)) return;
    set_float(out, op == '&' ? (truth(out->v[0]) && truth(b.v[0]))
                             : (truth(out->v[0]) || truth(b.v[0])));
  }
}

/* cond -> logic ['?' cond ':' cond] */
static void parse_cond(sdr_parser_t *p, value_t *out)
{
  loc_t at;
  value_t a, b;
  int c;
  parse_logic(p, out);
  if (p->failed || peek(p)->kind != '?') return;
  at = here(p);
  if (!check_float(p, out, &at) || !enter_expr(p)) return;
  consume(p);
  c = truth(out->v[0]);
  /* both branches are parsed; the one not taken raises no arithmetic errors, so that
   * (X = 0 ? 0 : 1/X) works */
  if (!c) p->noeval++;
  parse_cond(p, &a);
  if (!c) p->noeval--;
  if (!p->failed) expect(p, ':');
  if (c) p->noeval++;
  if (!p->failed) parse_cond(p, &b);
  if (c) p->noeval--;
  p->expr_depth--;
  *out = c ? a : b;
}

/* expr -> cond (inside parentheses) | sum (elsewhere: POV-Ray wants comparisons, logic and ?:
 * in parentheses, which also keeps '>' free to close vectors) */
static void parse_expr(sdr_parser_t *p, value_t *out)
{
  int k;
  if (p->rel_ok) {
    parse_cond(p, out);
    return;
  }
  parse_sum(p, out);
  k = peek(p)->kind;
  if (!p->failed && (k == '&' || k == '|' || k == '?' || k == '=' || k == SDR_TOK_LE ||
                     k == SDR_TOK_GE || k == SDR_TOK_NE))
    perr_here(p, "comparisons, '&', '|' and '?:' must be inside parentheses");
}

/* Typed items. Each reports a wrong type at the start of the expression.
 * float -> expr   (a float) */
static double parse_float(sdr_parser_t *p)
{
  loc_t at = here(p);
  value_t v;
  parse_expr(p, &v);
  if (p->failed || !check_float(p, &v, &at)) return 0.0;
  return v.v[0];
}

/* vector -> expr   (a 3-vector, or a float promoted to one) */
static sdr_vec3_t parse_vector(sdr_parser_t *p)
{
  loc_t at = here(p);
  value_t v;
  parse_expr(p, &v);
  if (p->failed || !to_vec3(p, &v, &at)) set_vec3(&v, 0, 0, 0);
  return vec_of(&v);
}

/* colour -> expr   (a colour, or a float or vector promoted to one) */
static void parse_color5(sdr_parser_t *p, double c[5])
{
  loc_t at = here(p);
  value_t v;
  parse_expr(p, &v);
  if (p->failed || !to_color(p, &v, &at)) memset(v.v, 0, sizeof v.v);
  memcpy(c, v.v, 5 * sizeof *c);
}

/* A colour where only red, green and blue mean something (lights, media, background). */
static sdr_rgb_t parse_rgb(sdr_parser_t *p)
{
  loc_t at = here(p);
  double c[5];
  sdr_rgb_t r;
  parse_color5(p, c);
  if (!p->failed && (c[3] != 0.0 || c[4] != 0.0))
    perr(p, &at, "expected a colour without filter or transmit");
  r.r = c[0];
  r.g = c[1];
  r.b = c[2];
  return r;
}

/* A float that must be an integer in [lo, hi]. Returns lo after an error, so that callers may
 * convert the result to int without overflow. */
static double parse_int(sdr_parser_t *p, const char *what, double lo, double hi)
{
  loc_t at = here(p);
  double v = parse_float(p);
  if (p->failed) return lo;
  if (v != floor(v) || v < lo || v > hi) {
    perr(p, &at, "'%s' must be an integer in %.0f..%.0f", what, lo, hi);
    return lo;
  }
  return v;
}

/* positive -> float   (> 0) */
static double parse_positive(sdr_parser_t *p, const char *what)
{
  loc_t at = here(p);
  double v = parse_float(p);
  if (!p->failed && !(v > 0.0)) perr(p, &at, "'%s' must be > 0", what);
  return v;
}

/* nonneg -> float   (>= 0) */
static double parse_nonneg(sdr_parser_t *p, const char *what)
{
  loc_t at = here(p);
  double v = parse_float(p);
  if (!p->failed && !(v >= 0.0)) perr(p, &at, "'%s' must be >= 0", what);
  return v;
}

/* bool_opt -> [expr]: a flag alone means on (POV: `hollow`, `media_interaction off`). */
static int parse_bool_opt(sdr_parser_t *p)
{
  if (!starts_expression(p)) return 1;
  return truth(parse_float(p));
}

/* One of a fixed set of names (identifiers, not reserved words): returns its index. */
static int parse_name(sdr_parser_t *p, const char *const *names, int n, const char *expected)
{
  const sdr_token_t *t = peek(p);
  int i;
  if (t->kind == SDR_TOK_IDENT)
    for (i = 0; i < n; i++)
      if (strcmp(t->text, names[i]) == 0) {
        consume(p);
        return i;
      }
  perr_here(p, "expected %s", expected);
  return 0;
}

/* The error for a token that is not an item of the block `what`. */
static void bad_item(sdr_parser_t *p, const char *what)
{
  int k = peek(p)->kind;
  if (k == SDR_TOK_EOF)
    perr_here(p, "%s", ""); /* names the open block */
  else if (k > SDR_KW_FIRST_)
    perr_here(p, "keyword not allowed in '%s'", what);
  else if (k == SDR_TOK_IDENT)
    perr_here(p, "unknown keyword in '%s'", what);
  else
    perr_here(p, "unexpected token in '%s'", what);
}

/* ---- directives ------------------------------------------------------------------------- */

/* condition -> '(' expr ')'   (the ')' is consumed without looking further, so that a
 * directive right after it is not run before the #if or #while has decided) */
static int clock_name_refused(sdr_parser_t *p, const char *name);

static int parse_condition(sdr_parser_t *p, const char *what)
{
  loc_t at = here(p);
  value_t v;
  int saved = p->rel_ok;
  if (peek(p)->kind != '(') {
    perr_here(p, "expected '(' after '%s'", what);
    return 0;
  }
  consume(p);
  p->rel_ok = 1;
  parse_expr(p, &v);
  p->rel_ok = saved;
  if (p->failed || !expect(p, ')') || !check_float(p, &v, &at)) return 0;
  return truth(v.v[0]);
}

/* Skip raw tokens up to the #end (or, with to_else, an #else / #elseif) that matches an
 * #if or #while at line `line`; returns the directive that stopped it. */
static int skip_block(sdr_parser_t *p, int to_else, const char *what, int line)
{
  int depth = 0;
  sdr_token_t t;
  for (;;) {
    int k = raw_next(p, &t);
    if (p->failed) return SDR_TOK_EOF;
    if (k == SDR_TOK_EOF) {
      loc_t l;
      loc_of(&t, p->tok_file, &l);
      perr(p, &l, "missing '#end' to close '%s' opened at line %d", what, line);
      return SDR_TOK_EOF;
    }
    if (k == SDR_DIR_IF || k == SDR_DIR_IFDEF || k == SDR_DIR_IFNDEF || k == SDR_DIR_WHILE ||
        k == SDR_DIR_FOR || k == SDR_DIR_MACRO) {
      depth++;
    } else if (k == SDR_DIR_END) {
      p->skip_end = t.pos;
      if (depth == 0) return k;
      depth--;
    } else if ((k == SDR_DIR_ELSE || k == SDR_DIR_ELSEIF) && depth == 0 && to_else) {
      return k;
    }
  }
}

static int push_frame(sdr_parser_t *p, frame_kind_t kind, const sdr_token_t *d)
{
  frame_t *f;
  if (p->nframes >= MAX_NESTING) {
    loc_t l;
    loc_of(d, p->tok_file, &l);
    perr(p, &l, "'#if', '#while' and '#for' nested too deeply (max %d)", MAX_NESTING);
    return 0;
  }
  f = &p->frames[p->nframes++];
  f->kind = kind;
  f->file = p->nfiles - 1;
  f->line = d->line;
  f->iterations = 0;
  return 1;
}

/* if -> '#if' condition ... {'#elseif' condition ...} ['#else' ...] '#end'
 * ifdef -> ('#ifdef' | '#ifndef') '(' IDENT ')' ... ['#else' ...] '#end' */
static void directive_if(sdr_parser_t *p, const sdr_token_t *d)
{
  int taken;
  if (d->kind == SDR_DIR_IF) {
    taken = parse_condition(p, "#if");
  } else {
    if (peek(p)->kind != '(') {
      perr_here(p, "expected '(' after '%s'", sdr_token_kind_name(d->kind));
      return;
    }
    consume(p);
    p->no_expand++;
    if (peek(p)->kind != SDR_TOK_IDENT) {
      p->no_expand--;
      perr_here(p, "expected an identifier");
      return;
    }
    p->no_expand--;
    taken = sym_find(p, peek(p)->text) != NULL;
    if (d->kind == SDR_DIR_IFNDEF) taken = !taken;
    consume(p);
    if (!expect(p, ')')) return;
  }
  while (!p->failed && !taken) {
    int k = skip_block(p, 1, sdr_token_kind_name(d->kind), d->line);
    if (k == SDR_DIR_ELSE) {
      taken = 1;
    } else if (k == SDR_DIR_ELSEIF) {
      taken = parse_condition(p, "#elseif");
    } else {
      return; /* #end or failure: nothing taken */
    }
  }
  if (!p->failed) push_frame(p, FRAME_IF, d);
}

/* while -> '#while' condition ... '#end' */
static void directive_while(sdr_parser_t *p, const sdr_token_t *d)
{
  const sdr_lexer_t *lx = &p->files[p->nfiles - 1].lx;
  size_t pos = lx->pos;
  int lline = lx->line, lcol = lx->col;
  if (!parse_condition(p, "#while")) {
    if (!p->failed) skip_block(p, 0, "#while", d->line);
    return;
  }
  if (push_frame(p, FRAME_WHILE, d)) {
    frame_t *f = &p->frames[p->nframes - 1];
    f->pos = pos;
    f->lline = lline;
    f->lcol = lcol;
  }
}

/* Whether a #for variable at v has not passed the end (a little slack for steps like 0.1 that
 * accumulate rounding). */
static int for_continues(double v, double end, double step)
{
  double slack = 1e-9 * fabs(step);
  return step > 0 ? v <= end + slack : v >= end - slack;
}

/* for -> '#for' '(' IDENT ',' expr ',' expr [',' expr] ')' ... '#end'   (POV-Ray 3.7: the
 * variable runs from the start to the end inclusive, by the step, default 1) */
static void directive_for(sdr_parser_t *p, const sdr_token_t *d)
{
  char name[SDR_LEX_MAX_IDENT + 1];
  double start, end = 0.0, step = 1.0;
  int saved = p->rel_ok;
  value_t v;
  if (peek(p)->kind != '(') {
    perr_here(p, "expected '(' after '%s'", "#for");
    return;
  }
  consume(p);
  p->no_expand++;
  if (peek(p)->kind != SDR_TOK_IDENT) {
    p->no_expand--;
    perr_here(p, "expected an identifier");
    return;
  }
  p->no_expand--;
  if (clock_name_refused(p, peek(p)->text)) return;
  strcpy(name, peek(p)->text);
  consume(p);
  if (!expect(p, ',')) return;
  p->rel_ok = 1;
  start = parse_float(p);
  if (!p->failed && expect(p, ',')) end = parse_float(p);
  if (!p->failed && accept(p, ',')) {
    loc_t at = here(p);
    step = parse_float(p);
    if (!p->failed && step == 0.0) perr(p, &at, "the '#for' step must not be 0");
  }
  p->rel_ok = saved;
  if (p->failed || !expect(p, ')')) return;
  set_float(&v, start);
  sym_set(p, name, p->nfiles - 1, &v);
  if (!for_continues(start, end, step)) {
    skip_block(p, 0, "#for", d->line);
    return;
  }
  if (push_frame(p, FRAME_FOR, d)) {
    frame_t *f = &p->frames[p->nframes - 1];
    const sdr_lexer_t *lx = &p->files[p->nfiles - 1].lx;
    f->pos = lx->pos;
    f->lline = lx->line;
    f->lcol = lx->col;
    strcpy(f->var, name);
    f->end = end;
    f->step = step;
  }
}

static void directive_end(sdr_parser_t *p, const sdr_token_t *d, int kind)
{
  frame_t *f = p->nframes > 0 ? &p->frames[p->nframes - 1] : NULL;
  loc_t l;
  loc_of(d, p->tok_file, &l);
  if (f == NULL || f->file != p->nfiles - 1 || (kind != SDR_DIR_END && f->kind != FRAME_IF)) {
    if (kind == SDR_DIR_END)
      perr(p, &l, "'#end' without '#if', '#while' or '#for'");
    else
      perr(p, &l, "'%s' without '#if'", sdr_token_kind_name(kind));
    return;
  }
  if (kind != SDR_DIR_END) { /* the taken branch ends here: skip the rest */
    skip_block(p, 0, "#if", f->line);
    p->nframes--;
    return;
  }
  if (f->kind == FRAME_IF) {
    p->nframes--;
    return;
  }
  {
    sdr_lexer_t *lx = &p->files[p->nfiles - 1].lx;
    size_t end_pos = lx->pos;
    int end_line = lx->line, end_col = lx->col;
    if (++f->iterations > MAX_WHILE_ITERATIONS) {
      perr(p, &l, "'%s' loop ran more than %ld times", frame_name(f->kind), MAX_WHILE_ITERATIONS);
      return;
    }
    if (++p->total_iterations > MAX_TOTAL_ITERATIONS) {
      perr(p, &l, "loops ran more than %ld times in all", MAX_TOTAL_ITERATIONS);
      return;
    }
    if (f->kind == FRAME_FOR) {
      symbol_t *var = sym_find(p, f->var);
      if (var == NULL || var->val.type != VT_FLOAT) {
        perr(p, &l, "the '#for' variable '%s' is no longer a float", f->var);
        return;
      }
      var->val.v[0] += f->step;
      if (for_continues(var->val.v[0], f->end, f->step)) {
        lx->pos = f->pos;
        lx->line = f->lline;
        lx->col = f->lcol;
      } else {
        p->nframes--;
      }
      return;
    }
    lx->pos = f->pos;
    lx->line = f->lline;
    lx->col = f->lcol;
    if (parse_condition(p, "#while")) return; /* go round again */
    lx->pos = end_pos;
    lx->line = end_line;
    lx->col = end_col;
    p->nframes--;
  }
}

static void parse_pigment_block(sdr_parser_t *p, double color[5]);
static void parse_finish_block(sdr_parser_t *p, double fin[2]);
/* What a density { } block said, in both readings: POV-Ray's pattern block (d) and the AppNote
 * noise (octaves, frequency, lacunarity/lambda, gain/omega, smokevary, use_noise). */
typedef struct dens_read {
  size_t idx;          /* its density in the store */
  int octaves, has_octaves;
  double frequency, lambda, omega, smokevary;
  int has_frequency, has_lambda, has_omega, has_smokevary;
  int use_noise, has_use_noise;
  int has_xform;
  loc_t pov_at;        /* the first POV-Ray-only item (has_pov) */
  int has_pov;
  loc_t appnote_at;    /* the first AppNote-only item (has_appnote) */
  int has_appnote;
} dens_read_t;

static void parse_density_block(sdr_parser_t *p, dens_read_t *dr, const loc_t *kw);
static void density_as_pov(sdr_parser_t *p, const dens_read_t *dr);
static int parse_media(sdr_parser_t *p, size_t *pov_idx);

/* ---- the animation clock ---------------------------------------------------------------- */

/* POV-Ray's animation identifiers, predefined (read-only) floats. */
static const char *const clock_names[] = {"clock",       "clock_delta",   "clock_on",
                                          "frame_number", "initial_clock", "final_clock",
                                          "initial_frame", "final_frame"};
#define N_CLOCK_NAMES (sizeof clock_names / sizeof clock_names[0])

void sdr_anim_init(sdr_anim_t *a)
{
  memset(a, 0, sizeof *a);
}

static void define_clock(sdr_parser_t *p, const sdr_anim_t *a)
{
  const double vals[N_CLOCK_NAMES] = {a->clock,         a->clock_delta,   a->clock_on ? 1.0 : 0.0,
                                      a->frame_number,  a->initial_clock, a->final_clock,
                                      a->initial_frame, a->final_frame};
  size_t i;
  for (i = 0; i < N_CLOCK_NAMES; i++) {
    value_t v;
    set_float(&v, vals[i]);
    sym_set(p, clock_names[i], 0, &v);
  }
}

/* The clock's names cannot be declared, undefined or used as loop variables (as in POV-Ray,
 * where they are keywords): 1 (and an error) when name is one. */
static int clock_name_refused(sdr_parser_t *p, const char *name)
{
  size_t i;
  for (i = 0; i < N_CLOCK_NAMES; i++)
    if (strcmp(name, clock_names[i]) == 0) {
      perr_here(p, "'%s' is set by the animation (--clock, --frames) and cannot be changed", name);
      return 1;
    }
  return 0;
}

/* declare -> ('#declare' | '#local') IDENT '=' (expr ';' | object [';'] | pigment [';']
 *            | finish [';']) */
static void directive_declare(sdr_parser_t *p, int local)
{
  char name[SDR_LEX_MAX_IDENT + 1];
  value_t v;
  int depth = local ? p->nfiles - 1 : 0, k;
  p->no_expand++; /* the name may be a macro's: it is being redefined, not called */
  if (peek(p)->kind != SDR_TOK_IDENT) {
    p->no_expand--;
    perr_here(p, "expected an identifier");
    return;
  }
  if (clock_name_refused(p, peek(p)->text)) return;
  strcpy(name, peek(p)->text);
  consume(p);
  p->no_expand--;
  if (!expect(p, '=')) return;
  k = peek(p)->kind;
  memset(&v, 0, sizeof v);
  if (k == SDR_KW_DENSITY) {
    loc_t kw = here(p);
    dens_read_t dr;
    consume(p);
    parse_density_block(p, &dr, &kw);
    if (p->failed) return;
    if (dr.has_appnote) {
      perr(p, &dr.appnote_at, "a declared density is POV-Ray's: this keyword belongs to sdray's "
                              "AppNote shader");
      return;
    }
    density_as_pov(p, &dr);
    v.type = VT_DENSITY;
    v.obj = dr.idx;
  } else if (k == SDR_KW_MEDIA) {
    loc_t kw = here(p);
    size_t mi = 0;
    int r = parse_media(p, &mi);
    if (r < 0) return;
    if (r == 0) {
      perr(p, &kw, "a declared media must be POV-Ray media (the AppNote shader's media goes "
                   "directly in its box)");
      return;
    }
    v.type = VT_MEDIA;
    v.obj = mi;
  } else if (is_object_keyword(k)) {
    v.type = VT_OBJECT;
    v.obj = parse_object(p, 0);
  } else if (k == SDR_KW_PIGMENT) {
    v.type = VT_PIGMENT;
    v.n = 5;
    parse_pigment_block(p, v.v);
  } else if (k == SDR_KW_FINISH) {
    v.type = VT_FINISH;
    v.n = 2;
    parse_finish_block(p, v.v);
  } else {
    parse_expr(p, &v);
    if (p->failed) return;
    if (v.type == VT_FLOAT || v.type == VT_VECTOR || v.type == VT_COLOR) {
      /* the value is stored before the ';' is read: reading past it may run a directive */
      sym_set(p, name, depth, &v);
      if (peek(p)->kind != ';') perr_here(p, "expected ';' after the value of '%s'", name);
      consume(p);
      return;
    }
  }
  if (p->failed) return;
  sym_set(p, name, depth, &v);
  /* An optional ';' may follow. Looking for it here would run the directive after it inside
   * this one (and a long run of declarations would nest deeper and deeper), so the token
   * fetch drops it instead. */
  p->drop_semicolon = 1;
}

/* include -> '#include' STRING   (relative to the including file) */
static void directive_include(sdr_parser_t *p)
{
  loc_t at = here(p);
  char path[4096 + SDR_LEX_MAX_STRING + 2], why[512];
  const char *base = p->files[p->nfiles - 1].name, *slash;
  char *text = NULL, *real;
  size_t len = 0;
  int i;
  if (peek(p)->kind != SDR_TOK_STRING) {
    perr_here(p, "expected a file name string after '#include'");
    return;
  }
  slash = strrchr(base, '/');
  if (p->tok.text[0] != '/' && slash != NULL && (size_t)(slash - base) < 4096)
    snprintf(path, sizeof path, "%.*s/%s", (int)(slash - base), base, p->tok.text);
  else
    snprintf(path, sizeof path, "%s", p->tok.text);
  if (p->nfiles > MAX_INCLUDE_DEPTH) {
    perr(p, &at, "#include nested too deeply (max %d)", MAX_INCLUDE_DEPTH);
    return;
  }
  if (++p->includes > MAX_INCLUDES) {
    perr(p, &at, "more than %ld #include directives in all", MAX_INCLUDES);
    return;
  }
  real = realpath(path, NULL);
  for (i = 0; real != NULL && i < p->nfiles; i++)
    if (p->files[i].real != NULL && strcmp(p->files[i].real, real) == 0) {
      free(real);
      perr(p, &at, "#include cycle: '%s' is already being read", path);
      return;
    }
  free(real);
  if (read_file(path, &text, &len, why, sizeof why) != 0) {
    perr(p, &at, "%s", why);
    return;
  }
  consume(p); /* the name; the next token comes from the new file */
  push_file(p, path, text, len);
}

/* macro -> '#macro' IDENT '(' [IDENT {',' IDENT}] ')' ... '#end'   (the body is kept as text
 * and read again at each call) */
static void directive_macro(sdr_parser_t *p, const sdr_token_t *d)
{
  macro_t m;
  const src_file_t *f;
  size_t start, idx;
  value_t v;
  memset(&m, 0, sizeof m);
  p->no_expand++;
  if (peek(p)->kind != SDR_TOK_IDENT) {
    p->no_expand--;
    perr_here(p, "expected the macro's name");
    return;
  }
  strcpy(m.name, peek(p)->text);
  consume(p);
  if (!expect(p, '(')) {
    p->no_expand--;
    return;
  }
  while (!p->failed && peek(p)->kind != ')') {
    if (m.nparams == 16) {
      perr_here(p, "too many macro parameters (max 16)");
      break;
    }
    if (peek(p)->kind != SDR_TOK_IDENT) {
      perr_here(p, "expected a parameter name");
      break;
    }
    strcpy(m.params[m.nparams++], peek(p)->text);
    consume(p);
    if (peek(p)->kind != ')' && !expect(p, ',')) break;
  }
  p->no_expand--;
  if (p->failed) return;
  /* the ')' is consumed without fetching more: the lexer stands at the body's first character */
  if (!expect(p, ')')) return;
  f = &p->files[p->nfiles - 1];
  start = f->lx.pos;
  m.line = f->lx.line;
  m.col = f->lx.col;
  m.file = f->name;
  if (skip_block(p, 0, "#macro", d->line) != SDR_DIR_END) return;
  m.len = p->skip_end - start;
  m.body = malloc(m.len + 1);
  if (!m.body) {
    perr_here(p, "out of memory");
    return;
  }
  memcpy(m.body, p->files[p->nfiles - 1].text + start, m.len);
  if (grow(p, (void **)&p->macros, &p->capmacros, p->nmacros + 1, sizeof *p->macros) != 0) {
    free(m.body);
    return;
  }
  idx = p->nmacros;
  p->macros[p->nmacros++] = m;
  memset(&v, 0, sizeof v);
  v.type = VT_MACRO;
  v.obj = idx;
  sym_set(p, m.name, 0, &v);
}

/* call -> MACRO '(' [arg {',' arg}] ')'   (arg: an expression, or any declared identifier):
 * the body is read in place, as a file of its own whose #local names are the parameters. */
static void invoke_macro(sdr_parser_t *p, size_t mi, const sdr_token_t *t)
{
  value_t args[16];
  int n = 0, saved = p->rel_ok;
  const macro_t *m = &p->macros[mi];
  loc_t at;
  char *text;
  src_file_t *f;
  loc_of(t, p->tok_file, &at);
  if (p->nfiles > MAX_INCLUDE_DEPTH) {
    perr(p, &at, "macro calls and #include nested too deeply (max %d)", MAX_INCLUDE_DEPTH);
    return;
  }
  if (!expect(p, '(')) return;
  p->rel_ok = 1;
  while (!p->failed && peek(p)->kind != ')') {
    const sdr_token_t *a = peek(p);
    const symbol_t *sy = a->kind == SDR_TOK_IDENT ? sym_find(p, a->text) : NULL;
    if (n == 16 || n == m->nparams) {
      perr_here(p, "too many arguments to macro '%s' (it takes %d)", m->name, m->nparams);
      break;
    }
    if (sy && sy->val.type != VT_FLOAT && sy->val.type != VT_VECTOR && sy->val.type != VT_COLOR) {
      args[n++] = sy->val; /* an object, density, media, pigment, finish or macro */
      consume(p);
    } else {
      parse_expr(p, &args[n++]);
    }
    if (p->failed || peek(p)->kind == ')') break;
    if (!expect(p, ',')) break;
  }
  p->rel_ok = saved;
  if (p->failed) return;
  if (n != m->nparams) {
    perr(p, &at, "macro '%s' takes %d argument%s, not %d", m->name, m->nparams,
         m->nparams == 1 ? "" : "s", n);
    return;
  }
  if (!expect(p, ')')) return; /* nothing fetched after it: the body comes next */
  text = malloc(m->len + 1);
  if (!text) {
    perr(p, &at, "out of memory");
    return;
  }
  memcpy(text, m->body, m->len);
  if (push_file(p, m->file, text, m->len) != 0) return;
  f = &p->files[p->nfiles - 1];
  free(f->real); /* a macro body is no file of its own: no #include cycle through it */
  f->real = NULL;
  f->lx.line = m->line;
  f->lx.col = m->col;
  {
    int i;
    for (i = 0; i < n; i++) sym_set(p, p->macros[mi].params[i], p->nfiles - 1, &args[i]);
  }
}

static void handle_directive(sdr_parser_t *p, const sdr_token_t *d, const char *file)
{
  loc_t l;
  loc_of(d, file, &l);
  if (p->dir_depth >= MAX_NESTING) {
    perr(p, &l, "directives nested too deeply (max %d)", MAX_NESTING);
    return;
  }
  p->dir_depth++;
  switch (d->kind) {
  case SDR_DIR_DECLARE: directive_declare(p, 0); break;
  case SDR_DIR_LOCAL: directive_declare(p, 1); break;
  case SDR_DIR_INCLUDE: directive_include(p); break;
  case SDR_DIR_VERSION:
    /* version -> '#version' float ';'  (accepted; the language has one version) */
    parse_float(p);
    if (!p->failed && peek(p)->kind != ';') perr_here(p, "expected ';' after '#version'");
    consume(p);
    break;
  case SDR_DIR_MACRO: directive_macro(p, d); break;
  case SDR_DIR_UNDEF:
    /* undef -> '#undef' IDENT */
    p->no_expand++;
    peek(p);
    p->no_expand--;
    if (peek(p)->kind != SDR_TOK_IDENT) {
      perr_here(p, "expected an identifier");
    } else if (!clock_name_refused(p, peek(p)->text)) {
      symbol_t *s = sym_find(p, peek(p)->text);
      if (s == NULL) {
        perr_here(p, "undeclared identifier");
      } else {
        long idx = (long)(s - p->syms), *link = &p->depth_head[s->depth];
        while (*link >= 0 && *link != idx) link = &p->syms[*link].dnext;
        if (*link == idx) *link = s->dnext;
        sym_remove(p, idx);
        consume(p);
      }
    }
    break;
  case SDR_DIR_IF: case SDR_DIR_IFDEF: case SDR_DIR_IFNDEF: directive_if(p, d); break;
  case SDR_DIR_WHILE: directive_while(p, d); break;
  case SDR_DIR_FOR: directive_for(p, d); break;
  default: directive_end(p, d, d->kind); break; /* #else, #elseif, #end */
  }
  p->dir_depth--;
}

/* ---- objects ---------------------------------------------------------------------------- */

static void material_default(sdr_material_t *m)
{
  m->color.r = m->color.g = m->color.b = 0.0; /* POV's default pigment is black */
  m->transmit = 0.0;
  m->ambient = 0.1;
  m->diffuse = 0.6;
}

static size_t new_object(sdr_parser_t *p, sdr_shape_kind_t kind, int line)
{
  pobj_t *o;
  if (p->nobjs >= MAX_OBJECTS) {
    perr_here(p, "too many objects (max %d)", MAX_OBJECTS);
    return NO_INDEX;
  }
  if (grow(p, (void **)&p->objs, &p->capobjs, p->nobjs + 1, sizeof *p->objs) != 0) return NO_INDEX;
  o = &p->objs[p->nobjs];
  memset(o, 0, sizeof *o);
  o->o.kind = kind;
  o->o.line = line;
  sdr_xform_identity(&o->o.xform);
  material_default(&o->o.mat);
  o->height = 1;
  return p->nobjs++;
}

/* Append a contiguous child list; returns its first index in the store's kids array. */
static size_t append_kids(sdr_parser_t *p, const size_t *k, size_t n)
{
  size_t first = p->nkids;
  if (grow(p, (void **)&p->kids, &p->capkids, p->nkids + n + 1, sizeof *p->kids) != 0) return 0;
  if (n) memcpy(p->kids + p->nkids, k, n * sizeof *k);
  p->nkids += n;
  return first;
}

/* Apply t after the object's transforms (t in world terms, like POV's object modifiers). In
 * the store an object's xform is relative to its parent; emit() folds the parents' in, so a
 * transform costs O(1) whatever the size of the CSG below. */
static void apply_xform(sdr_parser_t *p, size_t idx, const sdr_xform_t *t)
{
  sdr_object_t *o = &p->objs[idx].o;
  sdr_xform_then(&o->xform, t);
  o->has_xform = 1;
}

/* Deep copy of a stored object (for `object { Name }`); indices only, the store may move. */
static size_t copy_object(sdr_parser_t *p, size_t src)
{
  size_t dst = new_object(p, SDR_SHAPE_BOX, 0), n, i, *tmp;
  if (dst == NO_INDEX) return NO_INDEX;
  p->objs[dst] = p->objs[src];
  n = p->objs[src].o.n_children;
  if (n == 0) return dst;
  tmp = malloc(n * sizeof *tmp);
  if (tmp == NULL) {
    perr_here(p, "out of memory");
    return NO_INDEX;
  }
  for (i = 0; i < n && !p->failed; i++)
    tmp[i] = copy_object(p, p->kids[p->objs[src].o.first_child + i]);
  if (!p->failed) p->objs[dst].o.first_child = append_kids(p, tmp, n);
  free(tmp);
  return p->failed ? NO_INDEX : dst;
}

/* A colour into a material's pigment. */
static void set_pigment(sdr_material_t *m, const double c[5])
{
  m->color.r = c[0];
  m->color.g = c[1];
  m->color.b = c[2];
  m->transmit = c[4];
}

/* pigment -> 'pigment' '{' (IDENT | colour) '}'   (IDENT: a declared pigment or colour) */
static void parse_pigment_block(sdr_parser_t *p, double color[5])
{
  loc_t kw = here(p);
  consume(p);
  if (!begin_block(p, "pigment", &kw)) return;
  if (peek(p)->kind == SDR_TOK_IDENT && sym_find(p, peek(p)->text) != NULL &&
      sym_find(p, peek(p)->text)->val.type == VT_PIGMENT) {
    memcpy(color, sym_find(p, peek(p)->text)->val.v, 5 * sizeof *color);
    consume(p);
  } else if (peek(p)->kind == '}') {
    perr_here(p, "expected a colour");
    return;
  } else {
    loc_t at = here(p);
    parse_color5(p, color);
    if (!p->failed && color[3] != 0.0)
      perr(p, &at, "filter (rgbf) is not supported; use transmit (rgbt)");
  }
  if (!p->failed && !end_block(p)) bad_item(p, "pigment");
}

/* finish -> 'finish' '{' [IDENT] {'ambient' float | 'diffuse' float} '}' */
static void parse_finish_block(sdr_parser_t *p, double fin[2])
{
  loc_t kw = here(p);
  consume(p);
  fin[0] = 0.1;
  fin[1] = 0.6;
  if (!begin_block(p, "finish", &kw)) return;
  if (peek(p)->kind == SDR_TOK_IDENT) {
    const symbol_t *s = sym_find(p, peek(p)->text);
    char b[32];
    if (s == NULL) {
      perr_here(p, "undeclared identifier");
      return;
    }
    if (s->val.type != VT_FINISH) {
      perr_here(p, "expected a finish, found %s", type_name(&s->val, b));
      return;
    }
    fin[0] = s->val.v[0];
    fin[1] = s->val.v[1];
    consume(p);
  }
  while (!p->failed && !end_block(p)) {
    if (accept(p, SDR_KW_AMBIENT))
      fin[0] = parse_nonneg(p, "ambient");
    else if (accept(p, SDR_KW_DIFFUSE))
      fin[1] = parse_nonneg(p, "diffuse");
    else
      bad_item(p, "finish");
  }
}

/* object modifier: pigment (see parse_pigment_block) */
static void parse_pigment_into(sdr_parser_t *p, size_t idx)
{
  double c[5];
  parse_pigment_block(p, c);
  if (p->failed) return;
  set_pigment(&p->objs[idx].o.mat, c);
  p->objs[idx].has_pigment = 1;
}

/* object modifier: finish (see parse_finish_block) */
static void parse_finish_into(sdr_parser_t *p, size_t idx)
{
  double f[2];
  parse_finish_block(p, f);
  p->objs[idx].o.mat.ambient = f[0];
  p->objs[idx].o.mat.diffuse = f[1];
  p->objs[idx].has_finish = 1;
}

/* texture -> 'texture' '{' {pigment | finish} '}' */
static void parse_texture(sdr_parser_t *p, size_t idx)
{
  loc_t kw = here(p);
  consume(p);
  if (!begin_block(p, "texture", &kw)) return;
  while (!p->failed && !end_block(p)) {
    if (peek(p)->kind == SDR_KW_PIGMENT)
      parse_pigment_into(p, idx);
    else if (peek(p)->kind == SDR_KW_FINISH)
      parse_finish_into(p, idx);
    else
      bad_item(p, "texture");
  }
}

/* State of one object's modifiers, for the checks that need the whole object. */
typedef struct objctx {
  size_t idx;
  const char *what;
  int top;          /* a top-level object (may hold the media) */
  int rotated;      /* a rotate or matrix was seen at rot */
  loc_t rot;
  int media;        /* an interior with media was parsed */
} objctx_t;

static void parse_interior(sdr_parser_t *p, objctx_t *c);

/* transform -> 'translate' vector | 'rotate' vector | 'scale' vector
 *            | 'matrix' '<' float{11 × ',' float} '>' */
static int parse_transform(sdr_parser_t *p, sdr_xform_t *t, loc_t *rot_at, int *rotated)
{
  int k = peek(p)->kind;
  loc_t at = here(p);
  if (k == SDR_KW_TRANSLATE) {
    consume(p);
    sdr_xform_translate(t, parse_vector(p));
  } else if (k == SDR_KW_ROTATE) {
    consume(p);
    sdr_xform_rotate(t, parse_vector(p));
    if (rotated && !*rotated) {
      *rotated = 1;
      *rot_at = at;
    }
  } else if (k == SDR_KW_SCALE) {
    sdr_vec3_t s;
    loc_t vl;
    consume(p);
    vl = here(p);
    s = parse_vector(p);
    if (!p->failed && (s.x == 0.0 || s.y == 0.0 || s.z == 0.0)) {
      perr(p, &vl, "scale by zero");
      return 1;
    }
    sdr_xform_scale(t, s);
  } else if (k == SDR_KW_MATRIX) {
    /* POV's matrix <a..l>: rows of the 4x3 matrix applied to row vectors, i.e. the transpose
     * of our m with the last row as the translation */
    double m[12], det;
    int i;
    loc_t vl;
    consume(p);
    vl = here(p);
    if (!expect(p, '<') || !open_block(p, '>', "<", &vl)) return 1;
    {
      int saved = p->rel_ok;
      p->rel_ok = 0;
      for (i = 0; i < 12 && !p->failed; i++) {
        m[i] = parse_float(p);
        if (i < 11 && !p->failed && !expect(p, ',')) break;
      }
      p->rel_ok = saved;
    }
    if (p->failed) return 1;
    if (!end_block(p)) {
      perr_here(p, "expected '>'");
      return 1;
    }
    sdr_xform_identity(t);
    for (i = 0; i < 9; i++) t->m[i % 3][i / 3] = m[i];
    for (i = 0; i < 3; i++) t->c[i] = m[9 + i];
    det = t->m[0][0] * (t->m[1][1] * t->m[2][2] - t->m[1][2] * t->m[2][1]) -
          t->m[0][1] * (t->m[1][0] * t->m[2][2] - t->m[1][2] * t->m[2][0]) +
          t->m[0][2] * (t->m[1][0] * t->m[2][1] - t->m[1][1] * t->m[2][0]);
    if (fabs(det) < 1e-12) {
      perr(p, &vl, "singular matrix");
      return 1;
    }
    {
      double (*a)[3] = t->m, (*w)[3] = t->inv_m;
      int r, s;
      w[0][0] = (a[1][1] * a[2][2] - a[1][2] * a[2][1]) / det;
      w[0][1] = (a[0][2] * a[2][1] - a[0][1] * a[2][2]) / det;
      w[0][2] = (a[0][1] * a[1][2] - a[0][2] * a[1][1]) / det;
      w[1][0] = (a[1][2] * a[2][0] - a[1][0] * a[2][2]) / det;
      w[1][1] = (a[0][0] * a[2][2] - a[0][2] * a[2][0]) / det;
      w[1][2] = (a[0][2] * a[1][0] - a[0][0] * a[1][2]) / det;
      w[2][0] = (a[1][0] * a[2][1] - a[1][1] * a[2][0]) / det;
      w[2][1] = (a[0][1] * a[2][0] - a[0][0] * a[2][1]) / det;
      w[2][2] = (a[0][0] * a[1][1] - a[0][1] * a[1][0]) / det;
      for (r = 0; r < 3; r++) {
        t->inv_c[r] = 0.0;
        for (s = 0; s < 3; s++) t->inv_c[r] -= w[r][s] * t->c[s];
      }
    }
    if (rotated && !*rotated) {
      *rotated = 1;
      *rot_at = at;
    }
  } else {
    return 0;
  }
  return 1;
}

/* modifier -> transform | pigment | finish | texture | 'no_shadow' | 'hollow' bool_opt
 *           | interior   (top-level boxes only) */
static int parse_modifier(sdr_parser_t *p, objctx_t *c)
{
  int k = peek(p)->kind;
  sdr_xform_t t;
  if (parse_transform(p, &t, &c->rot, &c->rotated)) {
    if (!p->failed) apply_xform(p, c->idx, &t);
    return 1;
  }
  switch (k) {
  case SDR_KW_PIGMENT: parse_pigment_into(p, c->idx); return 1;
  case SDR_KW_FINISH: parse_finish_into(p, c->idx); return 1;
  case SDR_KW_TEXTURE: parse_texture(p, c->idx); return 1;
  case SDR_KW_NO_SHADOW: consume(p); p->objs[c->idx].o.no_shadow = 1; return 1;
  case SDR_KW_OPEN:
    if (p->objs[c->idx].o.kind != SDR_SHAPE_CYLINDER && p->objs[c->idx].o.kind != SDR_SHAPE_CONE)
      return 0;
    consume(p);
    p->objs[c->idx].o.open = 1;
    return 1;
  case SDR_KW_HOLLOW: consume(p); p->objs[c->idx].o.hollow = parse_bool_opt(p); return 1;
  case SDR_KW_INTERIOR: parse_interior(p, c); return 1;
  default: return 0;
  }
}

/* box -> 'box' '{' vector [','] vector {modifier} '}'
 * sphere -> 'sphere' '{' vector [','] float {modifier} '}'
 * plane -> 'plane' '{' vector [','] float {modifier} '}'
 * cylinder -> 'cylinder' '{' vector [','] vector [','] float ['open'] {modifier} '}'
 * cone -> 'cone' '{' vector [','] float [','] vector [','] float ['open'] {modifier} '}'
 * torus -> 'torus' '{' float [','] float ['sturm'] {modifier} '}' */
static size_t parse_shape(sdr_parser_t *p, int top)
{
  loc_t kw = here(p), at;
  int k = peek(p)->kind;
  objctx_t c;
  sdr_object_t *o;
  sdr_vec3_t a = {0, 0, 0};
  double r = 0.0, r2 = 0.0;
  sdr_vec3_t b = {0, 0, 0};
  memset(&c, 0, sizeof c);
  c.what = sdr_token_kind_name(k);
  c.top = top;
  c.idx = new_object(p, k == SDR_KW_BOX ? SDR_SHAPE_BOX : k == SDR_KW_SPHERE ? SDR_SHAPE_SPHERE
                        : k == SDR_KW_CYLINDER ? SDR_SHAPE_CYLINDER
                        : k == SDR_KW_CONE ? SDR_SHAPE_CONE
                        : k == SDR_KW_TORUS ? SDR_SHAPE_TORUS : SDR_SHAPE_PLANE,
                     kw.line);
  consume(p);
  if (c.idx == NO_INDEX || !begin_block(p, c.what, &kw)) return NO_INDEX;
  if (k == SDR_KW_TORUS) {
    at = here(p);
    r = parse_float(p);
    accept(p, ',');
    if (!p->failed) r2 = parse_float(p);
    if (!p->failed && !(r > 0.0 && r2 > 0.0)) {
      perr(p, &at, "the torus radii must be > 0");
      return NO_INDEX;
    }
  } else {
    a = parse_vector(p);
    accept(p, ',');
    at = here(p);
    if (k == SDR_KW_BOX || k == SDR_KW_CYLINDER) {
      b = parse_vector(p);
    } else {
      r = parse_float(p);
    }
    if (!p->failed && k == SDR_KW_CYLINDER) {
      accept(p, ',');
      at = here(p);
      r = r2 = parse_float(p);
    }
    if (!p->failed && k == SDR_KW_CONE) {
      accept(p, ',');
      b = parse_vector(p);
      accept(p, ',');
      if (!p->failed) r2 = parse_float(p);
    }
  }
  if (p->failed) return NO_INDEX;
  o = &p->objs[c.idx].o;
  if (k == SDR_KW_BOX) { /* POV swaps the corners per axis as well */
    o->a.x = a.x < b.x ? a.x : b.x;
    o->b.x = a.x < b.x ? b.x : a.x;
    o->a.y = a.y < b.y ? a.y : b.y;
    o->b.y = a.y < b.y ? b.y : a.y;
    o->a.z = a.z < b.z ? a.z : b.z;
    o->b.z = a.z < b.z ? b.z : a.z;
  } else if (k == SDR_KW_SPHERE) {
    if (!(r > 0.0)) {
      perr(p, &at, "the sphere radius must be > 0");
      return NO_INDEX;
    }
    o->a = a;
    o->r = r;
  } else if (k == SDR_KW_CYLINDER || k == SDR_KW_CONE) {
    if (a.x == b.x && a.y == b.y && a.z == b.z) {
      perr(p, &kw, "the %s's two end points must differ", c.what);
      return NO_INDEX;
    }
    if (k == SDR_KW_CYLINDER ? !(r > 0.0) : !(r >= 0.0 && r2 >= 0.0 && r + r2 > 0.0)) {
      perr(p, &at, k == SDR_KW_CYLINDER ? "the cylinder radius must be > 0"
                                        : "the cone radii must be >= 0 and not both 0");
      return NO_INDEX;
    }
    o->a = a;
    o->b = b;
    o->r = r;
    o->r2 = r2;
    if (accept(p, SDR_KW_OPEN)) o->open = 1;
  } else if (k == SDR_KW_TORUS) {
    o->r = r;
    o->r2 = r2;
    accept(p, SDR_KW_STURM); /* POV's more careful root solver: sdray's is the only one */
  } else {
    double len = sqrt(a.x * a.x + a.y * a.y + a.z * a.z);
    if (len == 0.0) {
      perr(p, &kw, "the plane normal must not be zero");
      return NO_INDEX;
    }
    /* POV normalises the normal and divides the distance by its length */
    o->a.x = a.x / len;
    o->a.y = a.y / len;
    o->a.z = a.z / len;
    o->r = r / len;
  }
  while (!p->failed && !end_block(p))
    if (!parse_modifier(p, &c)) bad_item(p, c.what);
  if (p->failed) return NO_INDEX;
  if (c.media) {
    sdr_media_t *m = &p->scene->media;
    const sdr_object_t *bo = &p->objs[c.idx].o;
    sdr_vec3_t lo = sdr_xform_point(&bo->xform, bo->a), hi = sdr_xform_point(&bo->xform, bo->b);
    const pobj_t *po = &p->objs[c.idx];
    if (c.rotated) {
      perr(p, &c.rot, "the media box must stay axis-aligned: no 'rotate' or 'matrix'");
      return NO_INDEX;
    }
    if (po->has_pigment && bo->mat.transmit != 1.0) {
      perr(p, &kw, "the media box must be fully transparent (pigment { rgbt 1 } or none)");
      return NO_INDEX;
    }
    m->box_min.x = lo.x < hi.x ? lo.x : hi.x;
    m->box_max.x = lo.x < hi.x ? hi.x : lo.x;
    m->box_min.y = lo.y < hi.y ? lo.y : hi.y;
    m->box_max.y = lo.y < hi.y ? hi.y : lo.y;
    m->box_min.z = lo.z < hi.z ? lo.z : hi.z;
    m->box_max.z = lo.z < hi.z ? hi.z : lo.z;
    m->present = 1;
    m->line = kw.line;
    /* the container is the media, not a surface: it is not an object of the scene */
    p->nobjs--;
    return NO_INDEX;
  }
  return c.idx;
}

/* csg -> ('union' | 'merge' | 'difference' | 'intersection') '{' object {object} {modifier} '}'
 * instance -> 'object' '{' (IDENT | object) {modifier} '}' */
static size_t parse_csg(sdr_parser_t *p)
{
  loc_t kw = here(p);
  int k = peek(p)->kind, height = 0;
  objctx_t c;
  size_t *tmp = NULL, n = 0, cap = 0;
  memset(&c, 0, sizeof c);
  c.what = sdr_token_kind_name(k);
  consume(p);
  if (!begin_block(p, c.what, &kw)) return NO_INDEX;
  if (k == SDR_KW_OBJECT) {
    if (peek(p)->kind == SDR_TOK_IDENT) {
      const symbol_t *s = sym_find(p, peek(p)->text);
      char b[32];
      if (s == NULL) {
        perr_here(p, "undeclared identifier");
        return NO_INDEX;
      }
      if (s->val.type != VT_OBJECT) {
        perr_here(p, "expected an object, found %s", type_name(&s->val, b));
        return NO_INDEX;
      }
      consume(p);
      c.idx = copy_object(p, s->val.obj);
    } else if (is_object_keyword(peek(p)->kind)) {
      c.idx = parse_object(p, 0);
    } else {
      perr_here(p, "expected an object or an object identifier");
      return NO_INDEX;
    }
    if (p->failed) return NO_INDEX;
    while (!p->failed && !end_block(p))
      if (!parse_modifier(p, &c)) bad_item(p, "object");
    return p->failed ? NO_INDEX : c.idx;
  }
  /* children first: their indices are collected here and stored contiguously at the end */
  while (!p->failed && is_object_keyword(peek(p)->kind)) {
    size_t child = parse_object(p, 0);
    if (p->failed) break;
    if (n == cap) {
      size_t *nt;
      cap = cap ? cap * 2 : 8;
      nt = realloc(tmp, cap * sizeof *nt);
      if (nt == NULL) {
        perr_here(p, "out of memory");
        break;
      }
      tmp = nt;
    }
    tmp[n++] = child;
    if (p->objs[child].height > height) height = p->objs[child].height;
  }
  if (!p->failed && n == 0) perr_here(p, "'%s' needs at least one object", c.what);
  if (!p->failed && height + 1 > MAX_NESTING)
    perr(p, &kw, "objects nested too deeply (max %d)", MAX_NESTING);
  if (!p->failed) c.idx = new_object(p, k == SDR_KW_DIFFERENCE ? SDR_SHAPE_DIFFERENCE
                                     : k == SDR_KW_INTERSECTION ? SDR_SHAPE_INTERSECTION
                                                                : SDR_SHAPE_UNION,
                                     kw.line);
  if (!p->failed) {
    p->objs[c.idx].o.first_child = append_kids(p, tmp, n);
    p->objs[c.idx].o.n_children = n;
    p->objs[c.idx].height = height + 1;
  }
  free(tmp);
  while (!p->failed && !end_block(p)) {
    if (is_object_keyword(peek(p)->kind))
      perr_here(p, "objects must come before the modifiers in '%s'", c.what);
    else if (!parse_modifier(p, &c))
      bad_item(p, c.what);
  }
  return p->failed ? NO_INDEX : c.idx;
}

/* object -> box | sphere | plane | cylinder | cone | torus | csg | instance */
static size_t parse_object(sdr_parser_t *p, int top)
{
  int k = peek(p)->kind;
  if (k == SDR_KW_BOX || k == SDR_KW_SPHERE || k == SDR_KW_PLANE || k == SDR_KW_CYLINDER ||
      k == SDR_KW_CONE || k == SDR_KW_TORUS)
    return parse_shape(p, top);
  return parse_csg(p);
}

/* ---- media ------------------------------------------------------------------------------ */

/* A media { } block is read once into both models, and which one it is decided at its end:
 * `integrator appnote|physical|pov` says it; without it, a block that uses a keyword only the
 * AppNote shader has (stepsize, lightscale, `density F`, smokevary, ...) is the AppNote shader
 * (sdray's scenes before POV-Ray media), and any other block is POV-Ray media with POV-Ray's
 * meaning and defaults. Keywords only POV-Ray media has (absorption, method, density patterns,
 * ...) make the AppNote reading an error. */

/* The reading of one media block. */
typedef struct media_read {
  sdr_media_t lm;      /* the AppNote / physical reading */
  sdr_pov_media_t pm;  /* the POV-Ray reading (densities: the store from pm.first_density) */
  int explicit_int;    /* integrator given */
  int has_pov, has_appnote;
  loc_t pov_at, appnote_at;
  int has_scattering, scat_type;
  loc_t scat_at, ext_at;
  double scat_ext;
  double jitter;
  int has_jitter;
  dens_read_t dens[16];
  int ndens;
} media_read_t;

static void note_pov(int *has, loc_t *at, const loc_t *l)
{
  if (!*has) {
    *has = 1;
    *at = *l;
  }
}

static size_t new_density(sdr_parser_t *p)
{
  if (grow(p, (void **)&p->pdens, &p->cappdens, p->npdens + 1, sizeof *p->pdens) != 0)
    return NO_INDEX;
  sdr_density_init(&p->pdens[p->npdens]);
  return p->npdens++;
}

/* The inverse of a transform: swap the two halves. O(1). */
static void xform_invert(sdr_xform_t *t)
{
  sdr_xform_t r;
  memcpy(r.m, t->inv_m, sizeof r.m);
  memcpy(r.c, t->inv_c, sizeof r.c);
  memcpy(r.inv_m, t->m, sizeof r.inv_m);
  memcpy(r.inv_c, t->c, sizeof r.inv_c);
  *t = r;
}

/* map -> ('color_map' | 'colour_map' | 'density_map') '{' { '[' float [','] colour ']' } '}' */
static void parse_map(sdr_parser_t *p, sdr_density_t *d)
{
  loc_t kw = here(p), at;
  const char *what = sdr_token_kind_name(peek(p)->kind);
  consume(p);
  d->n_map = 0;
  if (!begin_block(p, what, &kw)) return;
  while (!p->failed && !end_block(p)) {
    loc_t bl = here(p);
    double v, c[5];
    if (!expect(p, '[') || !open_block(p, ']', "[", &bl)) return;
    at = here(p);
    {
      int saved = p->rel_ok;
      p->rel_ok = 0;
      v = parse_float(p);
      p->rel_ok = saved;
    }
    if (p->failed) return;
    if (d->n_map > 0 && v < d->map[d->n_map - 1].value) {
      perr(p, &at, "map entries must be in increasing order");
      return;
    }
    if (d->n_map == SDR_MAX_MAP) {
      perr(p, &at, "too many map entries (max %d)", SDR_MAX_MAP);
      return;
    }
    accept(p, ',');
    parse_color5(p, c);
    if (p->failed) return;
    d->map[d->n_map].value = v;
    d->map[d->n_map].color.r = c[0];
    d->map[d->n_map].color.g = c[1];
    d->map[d->n_map].color.b = c[2];
    d->n_map++;
    if (!p->failed && !end_block(p)) perr_here(p, "expected ']'");
  }
  if (!p->failed && d->n_map == 0) perr(p, &kw, "'%s' needs at least one entry", what);
}

static int is_pattern_keyword(int k)
{
  return k == SDR_KW_SPHERICAL || k == SDR_KW_BOXED || k == SDR_KW_CYLINDRICAL ||
         k == SDR_KW_PLANAR || k == SDR_KW_ONION || k == SDR_KW_GRADIENT || k == SDR_KW_BOZO ||
         k == SDR_KW_SPOTTED || k == SDR_KW_BUMPS || k == SDR_KW_GRANITE ||
         k == SDR_KW_WRINKLES || k == SDR_KW_DENTS || k == SDR_KW_DENSITY_FILE;
}

static size_t read_grid(sdr_parser_t *p, int vdb, const char *file, const char *grid,
                        const char *emission, const loc_t *at);

/* density_file -> 'density_file' ('df3' STRING | 'vdb' STRING ['grid' STRING]
 *                 ['emission_grid' STRING] ['unit'])   (paths relative to the scene file) */
static void parse_density_file(sdr_parser_t *p, sdr_density_t *d)
{
  loc_t at = here(p), fl;
  char file[SDR_LEX_MAX_STRING + 1], grid[SDR_LEX_MAX_STRING + 1] = "density";
  char emis[SDR_LEX_MAX_STRING + 1] = "";
  int vdb = 0;
  consume(p);
  if (accept(p, SDR_KW_DF3)) {
    vdb = 0;
  } else if (peek(p)->kind == SDR_TOK_IDENT && strcmp(peek(p)->text, "vdb") == 0) {
    consume(p);
    vdb = 1;
  } else {
    perr_here(p, "expected 'df3' or 'vdb' after 'density_file'");
    return;
  }
  fl = here(p);
  if (peek(p)->kind != SDR_TOK_STRING) {
    perr_here(p, "expected a file name string");
    return;
  }
  strcpy(file, peek(p)->text);
  consume(p);
  if (vdb) {
    for (;;) {
      const sdr_token_t *t = peek(p);
      if (t->kind == SDR_TOK_IDENT && strcmp(t->text, "grid") == 0) {
        consume(p);
        if (peek(p)->kind != SDR_TOK_STRING) {
          perr_here(p, "expected a grid name string");
          return;
        }
        strcpy(grid, peek(p)->text);
        consume(p);
      } else if (t->kind == SDR_TOK_IDENT && strcmp(t->text, "emission_grid") == 0) {
        consume(p);
        if (peek(p)->kind != SDR_TOK_STRING) {
          perr_here(p, "expected a grid name string");
          return;
        }
        strcpy(emis, peek(p)->text);
        consume(p);
      } else if (t->kind == SDR_TOK_IDENT && strcmp(t->text, "unit") == 0) {
        consume(p);
        d->unit = 1;
      } else {
        break;
      }
    }
  }
  (void)at;
  d->kind = SDR_PAT_DENSITY_FILE;
  d->grid = read_grid(p, vdb, file, grid, emis[0] ? emis : NULL, &fl);
  if (!vdb) d->interpolate = 0; /* POV-Ray's default: no interpolation */
  else d->interpolate = 1;
}

/* density_block -> 'density' '{' [IDENT | pattern | colour] {density_item} '}'
 * pattern -> 'spherical' | 'boxed' | 'cylindrical' | 'planar' | 'onion' | 'gradient' vector
 *          | 'bozo' | 'spotted' | 'bumps' | 'granite' | 'wrinkles' | 'dents' | 'smoke'
 *          | density_file
 * density_item -> map | transform | 'turbulence' vector | 'octaves' int | 'omega' float
 *   | 'lambda' float | 'frequency' float | 'phase' float | 'noise_generator' int
 *   | ('ramp_wave' | 'sine_wave' | 'triangle_wave' | 'scallop_wave' | 'cubic_wave')
 *   | 'poly_wave' [float] | 'interpolate' int
 *   | 'freq' float | 'lacunarity' float | 'gain' float | 'smokevary' float | 'use_noise' bool
 * The transforms move the pattern (POV-Ray's pattern transforms; in the AppNote reading, the
 * noise). Read into the store (dr->idx). */
static void parse_density_block(sdr_parser_t *p, dens_read_t *dr, const loc_t *kw)
{
  sdr_density_t *d;
  size_t idx;
  memset(dr, 0, sizeof *dr);
  idx = new_density(p);
  if (idx == NO_INDEX) return;
  dr->idx = idx;
  if (!begin_block(p, "density", kw)) return;
  /* the leading item: a declared density, a pattern, or a colour */
  {
    const sdr_token_t *t = peek(p);
    loc_t at = here(p);
    if (t->kind == SDR_TOK_IDENT && sym_find(p, t->text) &&
        sym_find(p, t->text)->val.type == VT_DENSITY) {
      p->pdens[idx] = p->pdens[sym_find(p, t->text)->val.obj];
      consume(p);
      note_pov(&dr->has_pov, &dr->pov_at, &at);
    } else if (t->kind == SDR_TOK_IDENT && strcmp(t->text, "smoke") == 0 &&
               sym_find(p, t->text) == NULL) {
      consume(p);
      p->pdens[idx].kind = SDR_PAT_SMOKE;
      note_pov(&dr->has_pov, &dr->pov_at, &at);
    } else if (is_pattern_keyword(t->kind)) {
      int k = t->kind;
      d = &p->pdens[idx];
      note_pov(&dr->has_pov, &dr->pov_at, &at);
      if (k == SDR_KW_DENSITY_FILE) {
        parse_density_file(p, d);
      } else {
        consume(p);
        d->kind = k == SDR_KW_SPHERICAL ? SDR_PAT_SPHERICAL
                : k == SDR_KW_BOXED ? SDR_PAT_BOXED
                : k == SDR_KW_CYLINDRICAL ? SDR_PAT_CYLINDRICAL
                : k == SDR_KW_PLANAR ? SDR_PAT_PLANAR
                : k == SDR_KW_ONION ? SDR_PAT_ONION
                : k == SDR_KW_GRADIENT ? SDR_PAT_GRADIENT
                : k == SDR_KW_GRANITE ? SDR_PAT_GRANITE
                : k == SDR_KW_WRINKLES ? SDR_PAT_WRINKLES
                : k == SDR_KW_DENTS ? SDR_PAT_DENTS : SDR_PAT_BOZO;
        if (k == SDR_KW_GRADIENT) d->gradient = parse_vector(p);
        /* the same noise as bozo, but POV-Ray's grey default map */
        if (k == SDR_KW_SPOTTED || k == SDR_KW_BUMPS) d->kind = SDR_PAT_SPOTTED;
      }
    } else if (starts_expression(p) && t->kind != SDR_TOK_IDENT) {
      double c[5];
      parse_color5(p, c);
      d = &p->pdens[idx];
      d->kind = SDR_PAT_PLAIN;
      d->color.r = c[0], d->color.g = c[1], d->color.b = c[2];
      note_pov(&dr->has_pov, &dr->pov_at, &at);
    } else if (t->kind == SDR_TOK_IDENT && sym_find(p, t->text) &&
               (sym_find(p, t->text)->val.type == VT_COLOR ||
                sym_find(p, t->text)->val.type == VT_FLOAT ||
                sym_find(p, t->text)->val.type == VT_VECTOR)) {
      double c[5];
      parse_color5(p, c);
      d = &p->pdens[idx];
      d->kind = SDR_PAT_PLAIN;
      d->color.r = c[0], d->color.g = c[1], d->color.b = c[2];
      note_pov(&dr->has_pov, &dr->pov_at, &at);
    }
  }
  while (!p->failed && !end_block(p)) {
    sdr_xform_t t;
    int k = peek(p)->kind;
    loc_t at = here(p);
    d = &p->pdens[idx];
    if (parse_transform(p, &t, NULL, NULL)) {
      if (!p->failed) {
        sdr_xform_then(&p->pdens[idx].xform, &t);
        dr->has_xform = 1;
      }
      continue;
    }
    switch (k) {
    case SDR_KW_COLOR_MAP: case SDR_KW_COLOUR_MAP: case SDR_KW_DENSITY_MAP:
      note_pov(&dr->has_pov, &dr->pov_at, &at);
      parse_map(p, d);
      break;
    case SDR_KW_TURBULENCE:
      consume(p);
      note_pov(&dr->has_pov, &dr->pov_at, &at);
      d->turb = parse_vector(p);
      d->has_turb = 1;
      break;
    case SDR_KW_OCTAVES:
      consume(p);
      dr->octaves = (int)parse_int(p, "octaves", 1, 16);
      dr->has_octaves = 1;
      break;
    case SDR_KW_OMEGA: case SDR_KW_GAIN:
      consume(p);
      dr->omega = parse_positive(p, k == SDR_KW_OMEGA ? "omega" : "gain");
      dr->has_omega = 1;
      if (k == SDR_KW_GAIN) note_pov(&dr->has_appnote, &dr->appnote_at, &at);
      break;
    case SDR_KW_LAMBDA: case SDR_KW_LACUNARITY:
      consume(p);
      dr->lambda = parse_positive(p, k == SDR_KW_LAMBDA ? "lambda" : "lacunarity");
      dr->has_lambda = 1;
      if (k == SDR_KW_LACUNARITY) note_pov(&dr->has_appnote, &dr->appnote_at, &at);
      break;
    case SDR_KW_FREQUENCY: case SDR_KW_FREQ:
      consume(p);
      dr->frequency = parse_float(p);
      dr->has_frequency = 1;
      if (k == SDR_KW_FREQ) note_pov(&dr->has_appnote, &dr->appnote_at, &at);
      break;
    case SDR_KW_SMOKEVARY:
      consume(p);
      dr->smokevary = parse_nonneg(p, "smokevary");
      dr->has_smokevary = 1;
      if (d->kind != SDR_PAT_SMOKE) note_pov(&dr->has_appnote, &dr->appnote_at, &at);
      break;
    case SDR_KW_USE_NOISE:
      consume(p);
      dr->use_noise = parse_bool_opt(p);
      dr->has_use_noise = 1;
      note_pov(&dr->has_appnote, &dr->appnote_at, &at);
      break;
    case SDR_KW_PHASE:
      consume(p);
      note_pov(&dr->has_pov, &dr->pov_at, &at);
      d->phase = parse_float(p);
      break;
    case SDR_KW_NOISE_GENERATOR:
      consume(p);
      note_pov(&dr->has_pov, &dr->pov_at, &at);
      d->noise_generator = (int)parse_int(p, "noise_generator", 1, 3);
      break;
    case SDR_KW_RAMP_WAVE: case SDR_KW_SINE_WAVE: case SDR_KW_TRIANGLE_WAVE:
    case SDR_KW_SCALLOP_WAVE: case SDR_KW_CUBIC_WAVE: case SDR_KW_POLY_WAVE:
      consume(p);
      note_pov(&dr->has_pov, &dr->pov_at, &at);
      d->wave = k == SDR_KW_RAMP_WAVE ? SDR_WAVE_RAMP : k == SDR_KW_SINE_WAVE ? SDR_WAVE_SINE
              : k == SDR_KW_TRIANGLE_WAVE ? SDR_WAVE_TRIANGLE
              : k == SDR_KW_SCALLOP_WAVE ? SDR_WAVE_SCALLOP
              : k == SDR_KW_CUBIC_WAVE ? SDR_WAVE_CUBIC : SDR_WAVE_POLY;
      if (k == SDR_KW_POLY_WAVE && starts_expression(p))
        p->pdens[idx].exponent = parse_float(p);
      break;
    case SDR_KW_INTERPOLATE:
      consume(p);
      note_pov(&dr->has_pov, &dr->pov_at, &at);
      if (d->kind != SDR_PAT_DENSITY_FILE) {
        perr(p, &at, "'interpolate' needs a 'density_file' pattern");
        break;
      }
      d->interpolate = (int)parse_int(p, "interpolate", 0, 2);
      break;
    default: bad_item(p, "density"); break;
    }
  }
}

/* The density blocks of a media in the POV-Ray reading: octaves, omega and lambda are the
 * turbulence's (the smoke pattern's fBm for `smoke`), frequency the pattern's. */
static void density_as_pov(sdr_parser_t *p, const dens_read_t *dr)
{
  sdr_density_t *d = &p->pdens[dr->idx];
  if (d->kind == SDR_PAT_SMOKE) {
    if (dr->has_octaves) d->octaves = dr->octaves;
    if (dr->has_lambda) d->lacunarity = dr->lambda;
    if (dr->has_omega) d->gain = dr->omega;
    if (dr->has_frequency) d->freq = dr->frequency;
    if (dr->has_smokevary) d->smokevary = dr->smokevary;
    return;
  }
  if (dr->has_octaves) d->turb_octaves = dr->octaves;
  if (dr->has_lambda) d->lambda = dr->lambda;
  if (dr->has_omega) d->omega = dr->omega;
  if (dr->has_frequency) d->frequency = dr->frequency;
  if ((d->noise_generator == 1 || d->noise_generator == 2 ||
       (d->noise_generator == 0 && p->scene->noise_generator != 3)) &&
      (d->kind == SDR_PAT_BOZO || d->kind == SDR_PAT_SPOTTED || d->kind == SDR_PAT_GRANITE || d->kind == SDR_PAT_WRINKLES ||
       d->kind == SDR_PAT_DENTS) && !p->warned_noise_gen) {
    p->warned_noise_gen = 1;
    pwarn(p, dr->pov_at.file, dr->pov_at.line,
          "noise_generator 1 and 2 (POV-Ray's default is 2) draw on a table of random numbers "
          "sdray does not have: sdray evaluates this pattern with noise_generator 3 (POV-Ray's "
          "Perlin noise); write noise_generator 3 for POV-Ray's own values");
  }
}

/* The density blocks of a media in the AppNote reading: the noise parameters and transform. */
static void density_as_appnote(sdr_parser_t *p, const dens_read_t *dr, sdr_media_t *m)
{
  if (dr->has_octaves) m->octaves = dr->octaves;
  if (dr->has_frequency) {
    if (!(dr->frequency > 0.0)) {
      perr(p, &dr->appnote_at, "'freq' must be > 0");
      return;
    }
    m->freq = dr->frequency;
  }
  if (dr->has_lambda) m->lacunarity = dr->lambda;
  if (dr->has_omega) m->gain = dr->omega;
  if (dr->has_smokevary) m->smokevary = dr->smokevary;
  if (dr->has_use_noise) m->use_noise = dr->use_noise;
  if (dr->has_xform) {
    /* compose the pattern -> world maps in order; the scene keeps world -> noise */
    xform_invert(&m->noise_xform);
    sdr_xform_then(&m->noise_xform, &p->pdens[dr->idx].xform);
    xform_invert(&m->noise_xform);
    m->has_noise_xform = 1;
  }
}

static void check_rgb_range(sdr_parser_t *p, sdr_rgb_t c, const char *what, double hi,
                            const loc_t *at)
{
  if (p->failed) return;
  if (!(c.r >= 0 && c.g >= 0 && c.b >= 0 && c.r <= hi && c.g <= hi && c.b <= hi)) {
    if (hi > 1.0)
      perr(p, at, "'%s' components must be >= 0", what);
    else
      perr(p, at, "'%s' components must be in 0..1", what);
  }
}

/* scattering -> 'scattering' '{' int [','] colour {'eccentricity' float | 'extinction' float}
 * '}'   (type 1 isotropic, 2 Mie hazy, 3 Mie murky, 4 Rayleigh, 5 Henyey-Greenstein) */
static void parse_scattering(sdr_parser_t *p, media_read_t *mr)
{
  loc_t kw = here(p), at;
  double type;
  consume(p);
  if (!begin_block(p, "scattering", &kw)) return;
  at = here(p);
  type = parse_float(p);
  if (p->failed) return;
  if (type != floor(type) || type < 1.0 || type > 5.0) {
    perr(p, &at, "scattering type must be 1 (isotropic), 2 (Mie hazy), 3 (Mie murky), "
                 "4 (Rayleigh) or 5 (Henyey-Greenstein)");
    return;
  }
  mr->has_scattering = 1;
  mr->scat_at = at;
  mr->scat_type = (int)type;
  mr->pm.type = (sdr_scatter_type_t)(int)type;
  accept(p, ',');
  {
    loc_t cl = here(p);
    mr->pm.scattering = parse_rgb(p);
    check_rgb_range(p, mr->pm.scattering, "scattering", HUGE_VAL, &cl);
  }
  while (!p->failed && !end_block(p)) {
    if (peek(p)->kind == SDR_KW_ECCENTRICITY) {
      if (mr->scat_type != 5) {
        perr_here(p, "'eccentricity' needs scattering type 5 (Henyey-Greenstein)");
        return;
      }
      consume(p);
      at = here(p);
      mr->pm.eccentricity = parse_float(p);
      if (!p->failed && !(mr->pm.eccentricity > -1.0 && mr->pm.eccentricity < 1.0))
        perr(p, &at, "'%s' must be between -1 and 1 (exclusive)", "eccentricity");
    } else if (accept(p, SDR_KW_EXTINCTION)) {
      mr->ext_at = here(p);
      mr->pm.extinction = parse_nonneg(p, "extinction");
    } else {
      bad_item(p, "scattering");
    }
  }
}

/* The media's numbers together, once the scene is whole (box, lights): each value alone may be
 * finite and still overflow inside the shader, which would give NaN pixels, or lose the
 * noise's fractional part (integer lattice cells past 2^52), which would give a noise that is 0
 * everywhere. Reported at the media keyword, naming the parameters. */
static void check_media_numbers(sdr_parser_t *p)
{
  const sdr_media_t *m = &p->scene->media;
  const sdr_scene_t *s = p->scene;
  const double two52 = 4503599627370496.0;
  double ext = 0.0, amp = 0.0, g = 1.0, lights = 0.0, scat, diag, bound, phase = 1.0;
  int i, o;
  if (p->failed || !m->present) return;
  if (m->use_noise) {
    /* the noise coordinates of the box's corners (the world -> noise map is affine) */
    for (i = 0; i < 8; i++) {
      sdr_vec3_t c, q;
      c.x = (i & 1) ? m->box_max.x : m->box_min.x;
      c.y = (i & 2) ? m->box_max.y : m->box_min.y;
      c.z = (i & 4) ? m->box_max.z : m->box_min.z;
      q = m->has_noise_xform ? sdr_xform_point(&m->noise_xform, c) : c;
      if (!(fabs(q.x) <= ext)) ext = fabs(q.x);
      if (!(fabs(q.y) <= ext)) ext = fabs(q.y);
      if (!(fabs(q.z) <= ext)) ext = fabs(q.z);
    }
    ext *= m->freq * fmax(1.0, pow(m->lacunarity, m->octaves - 1));
    if (!(ext <= two52)) {
      perr(p, &p->media_at, "the noise is too fine for the media box: its coordinates reach %g "
           "(at most 2^52 = %g, past which the noise has no fractional part); lower "
           "'frequency' or 'lacunarity', or the density block's scale", ext, two52);
      return;
    }
    for (o = 0; o < m->octaves; o++, g *= m->gain)
      amp += g;
    if (!(amp * m->smokevary * 4.0 < HUGE_VAL)) {
      perr(p, &p->media_at, "'gain' %g over %d octaves (times 'smokevary' %g) overflows: the "
           "noise sum is not a finite number", m->gain, m->octaves, m->smokevary);
      return;
    }
  }
  for (i = 0; i < (int)s->n_lights; i++)
    if (s->lights[i].media_interaction)
      lights += fabs(s->lights[i].color.r) + fabs(s->lights[i].color.g) +
                fabs(s->lights[i].color.b);
  scat = fmax(m->scatter.r, fmax(m->scatter.g, m->scatter.b));
  diag = sqrt((m->box_max.x - m->box_min.x) * (m->box_max.x - m->box_min.x) +
              (m->box_max.y - m->box_min.y) * (m->box_max.y - m->box_min.y) +
              (m->box_max.z - m->box_min.z) * (m->box_max.z - m->box_min.z));
  /* a generous bound on every intermediate of both integrators: extinction per step, light
   * gathered per step, summed over the steps of the longest segment, phase functions included */
  if (m->integrator == SDR_INTEGRATOR_PHYSICAL && m->phase == SDR_PHASE_HG)
    phase = (1.0 + fabs(m->hg_g)) / ((1.0 - fabs(m->hg_g)) * (1.0 - fabs(m->hg_g))); /* its peak */
  bound = phase * m->density * fmax(1.0, scat) * fmax(1.0, lights) * fmax(1.0, m->lightscale) *
          fmax(1.0, diag) * fmax(1.0, m->stepsize) * fmax(1.0, diag / m->stepsize) * 1e16;
  if (!(bound < HUGE_VAL))
    perr(p, &p->media_at, "the media's numbers overflow together (density %g, scatter %g, "
         "lights %g, lightscale %g, box diagonal %g, stepsize %g): the smoke would not be a "
         "finite number", m->density, scat, lights, m->lightscale, diag, m->stepsize);
}

/* Settle the reading of a media block: the AppNote / physical model into lm, or POV-Ray media
 * (returns 1). Reports the keywords the chosen model does not have. */
static int media_decide(sdr_parser_t *p, media_read_t *mr, const loc_t *kw)
{
  int i, pov;
  if (mr->explicit_int)
    pov = mr->lm.integrator == SDR_INTEGRATOR_POV;
  else
    pov = !mr->has_appnote;
  for (i = 0; i < mr->ndens; i++) {
    if (pov && mr->dens[i].has_appnote && !mr->explicit_int) pov = 0;
  }
  if (!pov) {
    if (mr->lm.integrator == SDR_INTEGRATOR_POV) mr->lm.integrator = SDR_INTEGRATOR_APPNOTE;
    if (mr->has_pov) {
      perr(p, &mr->pov_at, "this is POV-Ray media, but the block also uses the AppNote "
                           "shader's keywords (from line %d): write 'integrator pov' and drop "
                           "them, or drop this one",
           mr->appnote_at.line ? mr->appnote_at.line : kw->line);
      return 0;
    }
    for (i = 0; i < mr->ndens; i++) {
      if (mr->dens[i].has_pov) {
        perr(p, &mr->dens[i].pov_at, "density patterns, maps and turbulence need POV-Ray media "
                                     "(the AppNote shader's density block takes the noise "
                                     "items only)");
        return 0;
      }
      density_as_appnote(p, &mr->dens[i], &mr->lm);
    }
    if (mr->has_scattering) {
      if (mr->scat_type != 1 && mr->scat_type != 5) {
        perr(p, &mr->scat_at, "the AppNote shader takes scattering type 1 (isotropic) or 5 "
                              "(Henyey-Greenstein) only");
        return 0;
      }
      if (mr->pm.extinction != 1.0) {
        perr(p, &mr->ext_at, "only 'extinction 1' is supported (the AppNote extinction is "
                             "'density')");
        return 0;
      }
      mr->lm.phase = mr->scat_type == 1 ? SDR_PHASE_ISOTROPIC : SDR_PHASE_HG;
      mr->lm.hg_g = mr->pm.eccentricity;
      mr->lm.scatter = mr->pm.scattering;
    }
    if (mr->has_jitter) mr->lm.jitter = truth(mr->jitter);
    if (!p->failed && !(mr->lm.integend > mr->lm.integstart))
      perr(p, kw, "'integend' must be greater than 'integstart'");
    return 0;
  }
  if (mr->has_appnote) {
    perr(p, &mr->appnote_at, "this keyword belongs to sdray's AppNote shader, not to POV-Ray "
                             "media (write 'integrator appnote' to use the shader)");
    return 0;
  }
  for (i = 0; i < mr->ndens; i++) {
    if (mr->dens[i].has_appnote) {
      perr(p, &mr->dens[i].appnote_at, "this keyword belongs to sdray's AppNote shader, not to "
                                       "POV-Ray media (write 'integrator appnote' to use the "
                                       "shader)");
      return 0;
    }
    density_as_pov(p, &mr->dens[i]);
  }
  if (mr->has_jitter) mr->pm.jitter = mr->jitter;
  mr->pm.n_density = (size_t)mr->ndens;
  return 1;
}

/* media -> 'media' '{' [IDENT] {media_item} '}'
 * media_item (POV-Ray) -> 'absorption' colour | 'emission' colour | scattering
 *   | 'method' int | 'intervals' int | 'samples' int [',' int] | 'aa_level' int
 *   | 'aa_threshold' float | 'jitter' float | 'confidence' float | 'variance' float
 *   | 'ratio' float | density_block | transform | 'stepsize' float (with integrator pov)
 * media_item (AppNote) -> 'density' float | 'stepsize' float | 'lightscale' float
 *   | 'integstart' float | 'integend' float | 'scatter' colour | noise_item
 *   | 'lit_octaves' bool | 'step_invariant' bool | 'jitter' bool | 'seed' int | 'albedo' colour
 *   | 'phase' ('isotropic' | 'hg' float) | 'self_shadow' bool | scattering | density_block
 * 'integrator' ('appnote' | 'physical' | 'pov') chooses (see above).
 * Returns 1 and sets *pov_idx (the media store) for POV-Ray media, 0 for the AppNote reading
 * (written to the scene), -1 after an error. */
static int parse_media(sdr_parser_t *p, size_t *pov_idx)
{
  static const char *const integrators[] = {"appnote", "physical", "pov"};
  static const char *const phases[] = {"isotropic", "hg"};
  media_read_t *mr = calloc(1, sizeof *mr);
  loc_t kw = here(p), at;
  size_t first_density = p->npdens;
  int rc = -1;
  if (!mr) {
    perr_here(p, "out of memory");
    return -1;
  }
  mr->lm = p->scene->media;
  sdr_pov_media_init(&mr->pm);
  mr->pm.line = kw.line;
  consume(p);
  if (!begin_block(p, "media", &kw)) goto done;
  /* media { M ... }: start from a declared (POV-Ray) media */
  if (peek(p)->kind == SDR_TOK_IDENT && sym_find(p, peek(p)->text) &&
      sym_find(p, peek(p)->text)->val.type == VT_MEDIA) {
    const sdr_pov_media_t *src = &p->pmed[sym_find(p, peek(p)->text)->val.obj];
    size_t k;
    at = here(p);
    mr->pm = *src;
    mr->pm.line = kw.line;
    for (k = 0; k < src->n_density && !p->failed; k++) {
      size_t d = new_density(p);
      if (d == NO_INDEX) goto done;
      p->pdens[d] = p->pdens[src->first_density + k];
      if (mr->ndens < 16) {
        memset(&mr->dens[mr->ndens], 0, sizeof mr->dens[0]);
        mr->dens[mr->ndens].idx = d;
        mr->ndens++;
      }
    }
    mr->explicit_int = 1;
    mr->lm.integrator = SDR_INTEGRATOR_POV;
    note_pov(&mr->has_pov, &mr->pov_at, &at);
    consume(p);
  }
  while (!p->failed && !end_block(p)) {
    int k = peek(p)->kind;
    sdr_xform_t t;
    at = here(p);
    if (parse_transform(p, &t, NULL, NULL)) {
      /* POV-Ray: a transform in media moves the density blocks read so far */
      int i;
      note_pov(&mr->has_pov, &mr->pov_at, &at);
      for (i = 0; i < mr->ndens && !p->failed; i++)
        sdr_xform_then(&p->pdens[mr->dens[i].idx].xform, &t);
      continue;
    }
    switch (k) {
    case SDR_KW_SCATTERING: parse_scattering(p, mr); continue;
    case SDR_KW_DENSITY:
      consume(p);
      if (peek(p)->kind == '{') {
        if (mr->ndens == 16) {
          perr(p, &at, "too many density blocks in one media (max 16)");
          goto done;
        }
        parse_density_block(p, &mr->dens[mr->ndens], &at);
        mr->ndens++;
      } else {
        note_pov(&mr->has_appnote, &mr->appnote_at, &at);
        mr->lm.density = parse_nonneg(p, "density");
      }
      continue;
    case SDR_KW_JITTER:
      consume(p);
      mr->has_jitter = 1;
      mr->jitter = starts_expression(p) ? parse_float(p) : 1.0;
      continue;
    case SDR_KW_INTEGRATOR:
      consume(p);
      mr->lm.integrator = (sdr_integrator_t)parse_name(p, integrators, 3,
                                                        "'appnote', 'physical' or 'pov'");
      mr->explicit_int = 1;
      continue;
    case SDR_KW_STEPSIZE:
      consume(p);
      if (mr->explicit_int && mr->lm.integrator == SDR_INTEGRATOR_POV) {
        mr->pm.stepsize = parse_positive(p, "stepsize");
      } else {
        note_pov(&mr->has_appnote, &mr->appnote_at, &at);
        mr->lm.stepsize = parse_positive(p, "stepsize");
        mr->pm.stepsize = mr->lm.stepsize;
      }
      continue;
    default: break;
    }
    /* POV-Ray media items */
    if (k == SDR_KW_ABSORPTION || k == SDR_KW_EMISSION || k == SDR_KW_METHOD ||
        k == SDR_KW_INTERVALS || k == SDR_KW_SAMPLES || k == SDR_KW_AA_LEVEL ||
        k == SDR_KW_AA_THRESHOLD || k == SDR_KW_CONFIDENCE || k == SDR_KW_VARIANCE ||
        k == SDR_KW_RATIO) {
      note_pov(&mr->has_pov, &mr->pov_at, &at);
      consume(p);
      at = here(p);
      switch (k) {
      case SDR_KW_ABSORPTION:
        mr->pm.absorption = parse_rgb(p);
        check_rgb_range(p, mr->pm.absorption, "absorption", HUGE_VAL, &at);
        break;
      case SDR_KW_EMISSION:
        mr->pm.emission = parse_rgb(p);
        check_rgb_range(p, mr->pm.emission, "emission", HUGE_VAL, &at);
        break;
      case SDR_KW_METHOD: mr->pm.method = (int)parse_int(p, "method", 1, 3); break;
      case SDR_KW_INTERVALS: mr->pm.intervals = (int)parse_int(p, "intervals", 1, 1000000); break;
      case SDR_KW_SAMPLES:
        mr->pm.min_samples = (int)parse_int(p, "samples", 1, 100000);
        mr->pm.max_samples = mr->pm.min_samples;
        if (!p->failed && accept(p, ',')) {
          loc_t ml = here(p);
          mr->pm.max_samples = (int)parse_int(p, "samples", 1, 100000);
          if (!p->failed && mr->pm.max_samples < mr->pm.min_samples)
            perr(p, &ml, "the maximum number of samples must not be below the minimum");
        }
        break;
      case SDR_KW_AA_LEVEL: mr->pm.aa_level = (int)parse_int(p, "aa_level", 1, 16); break;
      case SDR_KW_AA_THRESHOLD: mr->pm.aa_threshold = parse_positive(p, "aa_threshold"); break;
      case SDR_KW_CONFIDENCE:
        mr->pm.confidence = parse_float(p);
        if (!p->failed && !(mr->pm.confidence > 0.0 && mr->pm.confidence < 1.0))
          perr(p, &at, "'confidence' must be between 0 and 1 (exclusive)");
        break;
      case SDR_KW_VARIANCE: mr->pm.variance = parse_positive(p, "variance"); break;
      default:
        mr->pm.ratio = parse_float(p);
        if (!p->failed && !(mr->pm.ratio > 0.0 && mr->pm.ratio < 1.0))
          perr(p, &at, "'ratio' must be between 0 and 1 (exclusive)");
        break;
      }
      continue;
    }
    /* AppNote items */
    if (k == SDR_KW_LIGHTSCALE || k == SDR_KW_INTEGSTART || k == SDR_KW_INTEGEND ||
        k == SDR_KW_SCATTER || k == SDR_KW_LIT_OCTAVES || k == SDR_KW_STEP_INVARIANT ||
        k == SDR_KW_SEED || k == SDR_KW_ALBEDO || k == SDR_KW_PHASE || k == SDR_KW_SELF_SHADOW ||
        k == SDR_KW_OCTAVES || k == SDR_KW_FREQ || k == SDR_KW_FREQUENCY ||
        k == SDR_KW_LACUNARITY || k == SDR_KW_LAMBDA || k == SDR_KW_GAIN || k == SDR_KW_OMEGA ||
        k == SDR_KW_SMOKEVARY || k == SDR_KW_USE_NOISE) {
      sdr_media_t *m = &mr->lm;
      note_pov(&mr->has_appnote, &mr->appnote_at, &at);
      consume(p);
      at = here(p);
      switch (k) {
      case SDR_KW_OCTAVES: m->octaves = (int)parse_int(p, "octaves", 1, 16); break;
      case SDR_KW_FREQ: case SDR_KW_FREQUENCY: m->freq = parse_positive(p, "freq"); break;
      case SDR_KW_LACUNARITY: case SDR_KW_LAMBDA:
        m->lacunarity = parse_positive(p, "lacunarity");
        break;
      case SDR_KW_GAIN: case SDR_KW_OMEGA: m->gain = parse_positive(p, "gain"); break;
      case SDR_KW_SMOKEVARY: m->smokevary = parse_nonneg(p, "smokevary"); break;
      case SDR_KW_USE_NOISE: m->use_noise = parse_bool_opt(p); break;
      case SDR_KW_LIGHTSCALE: m->lightscale = parse_nonneg(p, "lightscale"); break;
      case SDR_KW_INTEGSTART: m->integstart = parse_nonneg(p, "integstart"); break;
      case SDR_KW_INTEGEND: m->integend = parse_positive(p, "integend"); break;
      case SDR_KW_SCATTER:
        m->scatter = parse_rgb(p);
        check_rgb_range(p, m->scatter, "scatter", HUGE_VAL, &at);
        break;
      case SDR_KW_LIT_OCTAVES: m->lit_octaves = parse_bool_opt(p); break;
      case SDR_KW_STEP_INVARIANT: m->step_invariant = parse_bool_opt(p); break;
      case SDR_KW_SEED: m->seed = (unsigned)parse_int(p, "seed", 0, 4294967295.0); break;
      case SDR_KW_ALBEDO:
        m->albedo = parse_rgb(p);
        check_rgb_range(p, m->albedo, "albedo", 1.0, &at);
        break;
      case SDR_KW_PHASE:
        m->phase = (sdr_phase_t)parse_name(p, phases, 2, "'isotropic' or 'hg'");
        m->hg_g = 0.0;
        if (!p->failed && m->phase == SDR_PHASE_HG) {
          at = here(p);
          m->hg_g = parse_float(p);
          if (!p->failed && !(m->hg_g > -1.0 && m->hg_g < 1.0))
            perr(p, &at, "'%s' must be between -1 and 1 (exclusive)", "hg");
        }
        break;
      default: m->self_shadow = parse_bool_opt(p); break;
      }
      continue;
    }
    if (k == SDR_TOK_IDENT && strcmp(peek(p)->text, "collect") == 0) {
      consume(p); /* photons: sdray has none */
      if (starts_expression(p)) parse_float(p);
      continue;
    }
    bad_item(p, "media");
  }
  if (p->failed) goto done;
  mr->pm.first_density = first_density;
  rc = media_decide(p, mr, &kw);
  if (p->failed) {
    rc = -1;
    goto done;
  }
  if (rc == 1) {
    if (grow(p, (void **)&p->pmed, &p->cappmed, p->npmed + 1, sizeof *p->pmed) != 0) {
      rc = -1;
      goto done;
    }
    /* the media's densities are contiguous in the store from first_density; a declared media
     * copied above and the blocks read here all are */
    mr->pm.first_density = mr->ndens ? mr->dens[0].idx : p->npdens;
    p->pmed[p->npmed] = mr->pm;
    *pov_idx = p->npmed++;
  } else {
    p->scene->media = mr->lm;
    p->npdens = first_density; /* the AppNote reading keeps no density blocks */
  }
done:
  free(mr);
  return rc;
}

/* interior -> 'interior' '{' {media | 'ior' float} '}' */
static void parse_interior(sdr_parser_t *p, objctx_t *c)
{
  loc_t kw = here(p);
  pobj_t *po;
  consume(p);
  if (!begin_block(p, "interior", &kw)) return;
  while (!p->failed && !end_block(p)) {
    if (peek(p)->kind == SDR_KW_MEDIA) {
      loc_t ml = here(p);
      size_t pi = 0;
      int r = parse_media(p, &pi);
      if (r < 0) return;
      po = &p->objs[c->idx];
      if (r == 0) { /* the AppNote / physical media: one box, as before */
        if (p->media_line) {
          perr(p, &ml, "only one media volume is supported (the first is at line %d)",
               p->media_line);
          return;
        }
        if (p->pov_media_line) {
          perr(p, &ml, "the AppNote shader and POV-Ray media (line %d) cannot be mixed in one "
                       "scene", p->pov_media_line);
          return;
        }
        if (po->o.kind != SDR_SHAPE_BOX) {
          perr(p, &kw, "the AppNote shader's media needs a box container");
          return;
        }
        if (!c->top) {
          perr(p, &kw, "the media box must be a top-level object (not in a CSG or #declare)");
          return;
        }
        p->media_line = ml.line;
        p->media_at = ml;
        c->media = 1;
      } else {
        if (p->media_line) {
          perr(p, &ml, "the AppNote shader (line %d) and POV-Ray media cannot be mixed in one "
                       "scene", p->media_line);
          return;
        }
        if (!p->pov_media_line) p->pov_media_line = ml.line;
        if (po->media_n == 0) {
          po->media_first = pi;
          po->media_base = po->o.xform;
          po->media_at = kw;
        } else if (po->media_first + po->media_n != pi) {
          perr(p, &ml, "one interior per object");
          return;
        }
        po->media_n++;
      }
    } else if (accept(p, SDR_KW_IOR)) {
      loc_t at = here(p);
      double ior = parse_float(p);
      if (!p->failed && ior != 1.0)
        perr(p, &at, "refraction is not supported ('ior' must be 1)");
    } else {
      bad_item(p, "interior");
    }
  }
}

/* The density file grid for a density_file pattern: read it (once per path and grid names),
 * relative to the directory of the file being read. Returns its index in scene->grids. */
static size_t read_grid(sdr_parser_t *p, int vdb, const char *file, const char *grid,
                        const char *emission, const loc_t *at)
{
  sdr_scene_t *s = p->scene;
  char path[4096 + SDR_LEX_MAX_STRING + 2], names[2 * SDR_LEX_MAX_STRING + 4], why[1024];
  const char *base = p->files[p->nfiles - 1].name, *slash = strrchr(base, '/');
  sdr_grid_t g;
  size_t i;
  if (file[0] != '/' && slash != NULL && (size_t)(slash - base) < 4096)
    snprintf(path, sizeof path, "%.*s/%s", (int)(slash - base), base, file);
  else
    snprintf(path, sizeof path, "%s", file);
  snprintf(names, sizeof names, "%s\n%s", vdb && grid ? grid : "", vdb && emission ? emission : "");
  for (i = 0; i < s->n_grids; i++)
    if (strcmp(s->grids[i].path, path) == 0 && strcmp(s->grids[i].names, names) == 0 &&
        s->grids[i].vdb == vdb)
      return i;
  if (vdb) {
    if (sdr_vdb_read(path, grid, emission, &g, why, sizeof why) != 0) {
      perr(p, at, "%s", why);
      return 0;
    }
  } else if (sdr_df3_read(path, &g, why, sizeof why) != 0) {
    perr(p, at, "%s", why);
    return 0;
  }
  g.vdb = vdb;
  g.path = dup_str(path);
  g.names = dup_str(names);
  if (!g.path || !g.names || grow(p, (void **)&s->grids, &p->caps_grids, s->n_grids + 1, sizeof *s->grids)) {
    sdr_grid_free(&g);
    if (!p->failed) perr(p, at, "out of memory");
    return 0;
  }
  s->grids[s->n_grids] = g;
  return s->n_grids++;
}

/* ---- scene items ------------------------------------------------------------------------ */

/* camera -> 'camera' '{' {camera_item} '}'
 * camera_item -> 'perspective' | 'location' vector | 'look_at' vector | 'angle' float
 *              | 'right' vector | 'up' vector | 'sky' vector | 'direction' vector */
static void parse_camera(sdr_parser_t *p)
{
  sdr_camera_t *cam = &p->scene->camera;
  loc_t kw = here(p), at;
  consume(p);
  if (p->camera_line) {
    perr(p, &kw, "only one camera is allowed (the first is at line %d)", p->camera_line);
    return;
  }
  p->camera_line = kw.line;
  p->scene->has_camera = 1;
  if (!begin_block(p, "camera", &kw)) return;
  while (!p->failed && !end_block(p)) {
    int k = peek(p)->kind;
    at = here(p);
    switch (k) {
    case SDR_KW_PERSPECTIVE: consume(p); break;
    case SDR_KW_LOCATION: consume(p); cam->location = parse_vector(p); break;
    case SDR_KW_LOOK_AT: consume(p); cam->look_at = parse_vector(p); break;
    case SDR_KW_RIGHT: consume(p); cam->right = parse_vector(p); break;
    case SDR_KW_UP: consume(p); cam->up = parse_vector(p); break;
    case SDR_KW_SKY: consume(p); cam->sky = parse_vector(p); break;
    case SDR_KW_DIRECTION: consume(p); cam->direction = parse_vector(p); break;
    case SDR_KW_ANGLE:
      consume(p);
      at = here(p);
      cam->angle = parse_float(p);
      if (!p->failed && !(cam->angle > 0.0 && cam->angle < 180.0))
        perr(p, &at, "'angle' must be between 0 and 180 (exclusive)");
      break;
    default: bad_item(p, "camera"); break;
    }
  }
  if (!p->failed && cam->location.x == cam->look_at.x && cam->location.y == cam->look_at.y &&
      cam->location.z == cam->look_at.z)
    perr(p, &kw, "the camera 'look_at' equals its 'location'");
}

/* light -> 'light_source' '{' vector [','] colour {light_item} '}'
 * light_item -> 'parallel' | 'spotlight' | 'cylinder' | 'point_at' vector | 'radius' float
 *   | 'falloff' float | 'tightness' float | 'fade_distance' float | 'fade_power' float
 *   | 'shadowless' | 'media_interaction' bool_opt | 'media_attenuation' bool_opt | transform
 * (POV-Ray's meaning: radius and falloff are half angles in degrees for spotlights, lengths for
 * cylinder lights, and only count after 'spotlight' or 'cylinder', as in POV-Ray) */
static void parse_light(sdr_parser_t *p)
{
  sdr_light_t l;
  loc_t kw = here(p), pa, at;
  int has_point_at = 0;
  sdr_scene_t *s = p->scene;
  sdr_xform_t t;
  consume(p);
  memset(&l, 0, sizeof l);
  l.media_interaction = 1;
  l.line = kw.line;
  if (!begin_block(p, "light_source", &kw)) return;
  l.location = parse_vector(p);
  accept(p, ',');
  if (!p->failed) l.color = parse_rgb(p);
  while (!p->failed && !end_block(p)) {
    int k = peek(p)->kind;
    at = here(p);
    if (parse_transform(p, &t, NULL, NULL)) { /* moves the light and its point_at */
      if (!p->failed) {
        l.location = sdr_xform_point(&t, l.location);
        l.point_at = sdr_xform_point(&t, l.point_at);
      }
      continue;
    }
    switch (k) {
    case SDR_KW_PARALLEL: consume(p); l.parallel = 1; break;
    case SDR_KW_SHADOWLESS: consume(p); l.shadowless = 1; break;
    case SDR_KW_SPOTLIGHT:
      consume(p);
      l.kind = SDR_LIGHT_SPOT;
      l.radius = cos(30.0 * 3.14159265358979323846 / 180.0);
      l.falloff = cos(45.0 * 3.14159265358979323846 / 180.0);
      l.tightness = 0.0;
      break;
    case SDR_KW_CYLINDER:
      consume(p);
      l.kind = SDR_LIGHT_CYLINDER;
      l.radius = 0.75;
      l.falloff = 1.0;
      l.tightness = 0.0;
      l.parallel = 1;
      break;
    case SDR_KW_POINT_AT:
      pa = here(p);
      consume(p);
      l.point_at = parse_vector(p);
      has_point_at = 1;
      break;
    case SDR_KW_RADIUS: case SDR_KW_FALLOFF: case SDR_KW_TIGHTNESS: {
      double v;
      consume(p);
      if (l.kind == SDR_LIGHT_POINT) {
        perr(p, &at, "'%s' needs 'spotlight' or 'cylinder' before it", sdr_token_kind_name(k));
        return;
      }
      v = k == SDR_KW_TIGHTNESS ? parse_nonneg(p, "tightness") : parse_nonneg(p,
                                                                            sdr_token_kind_name(k));
      if (k != SDR_KW_TIGHTNESS && l.kind == SDR_LIGHT_SPOT)
        v = cos(v * 3.14159265358979323846 / 180.0);
      if (k == SDR_KW_RADIUS) l.radius = v;
      else if (k == SDR_KW_FALLOFF) l.falloff = v;
      else l.tightness = v;
      break;
    }
    case SDR_KW_FADE_DISTANCE: consume(p); l.fade_distance = parse_float(p); break;
    case SDR_KW_FADE_POWER: consume(p); l.fade_power = parse_nonneg(p, "fade_power"); break;
    case SDR_KW_MEDIA_INTERACTION: consume(p); l.media_interaction = parse_bool_opt(p); break;
    case SDR_KW_MEDIA_ATTENUATION: consume(p); l.media_attenuation = parse_bool_opt(p); break;
    default: bad_item(p, "light_source"); break;
    }
  }
  if (p->failed) return;
  if (has_point_at && !l.parallel && l.kind == SDR_LIGHT_POINT) {
    perr(p, &pa, "'point_at' needs 'parallel', 'spotlight' or 'cylinder'");
    return;
  }
  if ((l.parallel || l.kind != SDR_LIGHT_POINT) && l.point_at.x == l.location.x &&
      l.point_at.y == l.location.y && l.point_at.z == l.location.z) {
    perr(p, &kw, "the light's 'point_at' equals its location");
    return;
  }
  if (l.kind == SDR_LIGHT_CYLINDER && !(l.falloff > 0.0)) {
    perr(p, &kw, "a cylinder light needs 'falloff' > 0");
    return;
  }
  if (grow(p, (void **)&s->lights, &p->lights_cap, s->n_lights + 1, sizeof *s->lights) == 0)
    s->lights[s->n_lights++] = l;
}

/* global_settings -> 'global_settings' '{' {'ambient_light' colour | 'assumed_gamma' float
 *                    | 'max_trace_level' int} '}'   (the last two accepted, no effect) */
static void parse_global_settings(sdr_parser_t *p)
{
  loc_t kw = here(p), at;
  consume(p);
  if (!begin_block(p, "global_settings", &kw)) return;
  while (!p->failed && !end_block(p)) {
    if (accept(p, SDR_KW_AMBIENT_LIGHT)) {
      at = here(p);
      p->scene->ambient_light = parse_rgb(p);
      check_rgb_range(p, p->scene->ambient_light, "ambient_light", HUGE_VAL, &at);
    } else if (accept(p, SDR_KW_ASSUMED_GAMMA)) {
      parse_positive(p, "assumed_gamma");
    } else if (accept(p, SDR_KW_MAX_TRACE_LEVEL)) {
      parse_int(p, "max_trace_level", 1, 256);
    } else if (accept(p, SDR_KW_NOISE_GENERATOR)) {
      p->scene->noise_generator = (int)parse_int(p, "noise_generator", 1, 3);
    } else {
      bad_item(p, "global_settings");
    }
  }
}

/* background -> 'background' '{' colour '}' */
static void parse_background(sdr_parser_t *p)
{
  loc_t kw = here(p);
  consume(p);
  if (!begin_block(p, "background", &kw)) return;
  p->scene->background = parse_rgb(p);
  if (!p->failed && !end_block(p)) bad_item(p, "background");
}

/* render -> 'render' '{' {'width' int | 'height' int | 'rays' int | 'mode' MODE | 'passes' int
 *           | 'tolerance' float | 'threshold' float | 'min_rays' float | 'weight_color' float
 *           | 'weight_opacity' float | 'depth' int | 'cache_mb' float | 'threads' int} '}'
 * MODE -> 'march' | 'compatible' | 'on_demand' | 'none'
 * A threshold (absolute error) replaces the tolerance (display error): the later one counts. */
static void parse_render(sdr_parser_t *p)
{
  static const char *const modes[] = {"march", "compatible", "on_demand", "none"};
  sdr_settings_t *st = &p->scene->settings;
  loc_t kw = here(p), at;
  consume(p);
  if (!begin_block(p, "render", &kw)) return;
  while (!p->failed && !end_block(p)) {
    int k = peek(p)->kind;
    if (k == SDR_KW_OUTPUT_ALPHA) {
      consume(p);
      st->output_alpha = parse_bool_opt(p);
      continue;
    }
    if (k != SDR_KW_WIDTH && k != SDR_KW_HEIGHT && k != SDR_KW_RAYS && k != SDR_KW_MODE &&
        k != SDR_KW_PASSES && k != SDR_KW_THRESHOLD && k != SDR_KW_TOLERANCE &&
        k != SDR_KW_MIN_RAYS && k != SDR_KW_WEIGHT_COLOR && k != SDR_KW_WEIGHT_OPACITY &&
        k != SDR_KW_DEPTH && k != SDR_KW_CACHE_MB && k != SDR_KW_THREADS) {
      bad_item(p, "render");
      break;
    }
    consume(p);
    at = here(p);
    switch (k) {
    case SDR_KW_WIDTH: st->width = (int)parse_int(p, "width", 1, 16384); break;
    case SDR_KW_HEIGHT: st->height = (int)parse_int(p, "height", 1, 16384); break;
    case SDR_KW_RAYS: {
      double r = parse_float(p);
      int q = r >= 1 && r <= 1024 ? (int)floor(sqrt(r) + 0.5) : 0; /* no overflow in casts */
      if (p->failed) break;
      if (r != floor(r) || r < 1 || r > 1024 || (double)(q * q) != r) {
        perr(p, &at, "'rays' must be a perfect square in 1..1024 (1, 4, 9, 16, ...)");
        break;
      }
      st->rays_per_pixel = (int)r;
      break;
    }
    case SDR_KW_MODE:
      st->mode = (sdr_mode_t)parse_name(p, modes, 4,
                                        "'march', 'compatible', 'on_demand' or 'none'");
      break;
    case SDR_KW_PASSES: st->passes = (int)parse_int(p, "passes", 1, 3); break;
    case SDR_KW_THRESHOLD:
      st->threshold = parse_positive(p, "threshold");
      st->tolerance = 0.0;
      break;
    case SDR_KW_TOLERANCE: st->tolerance = parse_positive(p, "tolerance"); break;
    case SDR_KW_MIN_RAYS: st->min_rays = parse_nonneg(p, "min_rays"); break;
    case SDR_KW_WEIGHT_COLOR: st->weight_color = parse_nonneg(p, "weight_color"); break;
    case SDR_KW_WEIGHT_OPACITY: st->weight_opacity = parse_nonneg(p, "weight_opacity"); break;
    case SDR_KW_DEPTH: st->depth = (int)parse_int(p, "depth", 1, 51); break;
    case SDR_KW_CACHE_MB:
      st->cache_mb = parse_nonneg(p, "cache_mb");
      st->cache_mb_set = 1;
      break;
    default: st->threads = (int)parse_int(p, "threads", 0, 1024); break;
    }
  }
}

/* scene -> {item} EOF
 * item -> camera | light | object | global_settings | background | render */
static void parse_scene(sdr_parser_t *p)
{
  while (!p->failed && peek(p)->kind != SDR_TOK_EOF) {
    int k = peek(p)->kind;
    if (is_object_keyword(k)) {
      size_t idx = parse_object(p, 1);
      if (!p->failed && idx != NO_INDEX &&
          grow(p, (void **)&p->roots, &p->caproots, p->nroots + 1, sizeof *p->roots) == 0)
        p->roots[p->nroots++] = idx;
    } else if (k == SDR_KW_CAMERA) {
      parse_camera(p);
    } else if (k == SDR_KW_LIGHT_SOURCE) {
      parse_light(p);
    } else if (k == SDR_KW_GLOBAL_SETTINGS) {
      parse_global_settings(p);
    } else if (k == SDR_KW_BACKGROUND) {
      parse_background(p);
    } else if (k == SDR_KW_RENDER) {
      parse_render(p);
    } else {
      bad_item(p, "the scene");
    }
  }
}

/* ---- from the store to the scene -------------------------------------------------------- */

static size_t count_tree(const sdr_parser_t *p, size_t idx, size_t *nkids)
{
  const sdr_object_t *o = &p->objs[idx].o;
  size_t i, n = 1;
  *nkids += o->n_children;
  for (i = 0; i < o->n_children; i++) n += count_tree(p, p->kids[o->first_child + i], nkids);
  return n;
}

/* Copy a tree into the scene in depth-first order, resolving materials: a shape or CSG without
 * its own pigment (finish) takes the enclosing CSG's, as POV-Ray's textures do. */
static size_t emit(sdr_parser_t *p, size_t idx, const sdr_material_t *inherited, int no_shadow,
                   int hollow, const sdr_xform_t *parent)
{
  sdr_scene_t *s = p->scene;
  const pobj_t *po = &p->objs[idx];
  size_t me = s->n_objects++, first, i, n = po->o.n_children;
  sdr_object_t *o = &s->objects[me];
  *o = po->o;
  /* no_shadow and hollow of a CSG hold for all of it, so they are passed down to its parts */
  o->no_shadow |= no_shadow;
  o->hollow |= hollow;
  if (parent != NULL) { /* own transforms first, then the enclosing CSGs' */
    sdr_xform_then(&o->xform, parent);
    o->has_xform = 1;
  }
  if (!po->has_pigment) {
    o->mat.color = inherited->color;
    o->mat.transmit = inherited->transmit;
  }
  if (!po->has_finish) {
    o->mat.ambient = inherited->ambient;
    o->mat.diffuse = inherited->diffuse;
  }
  first = s->n_children;
  s->n_children += n;
  o->first_child = first;
  for (i = 0; i < n; i++) {
    const sdr_object_t *self = &s->objects[me];
    sdr_material_t m = self->mat;
    s->children[first + i] = emit(p, p->kids[po->o.first_child + i], &m, self->no_shadow,
                                  self->hollow, self->has_xform ? &self->xform : NULL);
  }
  return me;
}

/* A media container below the top level (in a CSG): the first one, or NO_INDEX. */
static size_t nested_container(const sdr_parser_t *p, size_t idx, int top)
{
  const pobj_t *po = &p->objs[idx];
  size_t i;
  if (!top && po->media_n) return idx;
  for (i = 0; i < po->o.n_children; i++) {
    size_t r = nested_container(p, p->kids[po->o.first_child + i], 0);
    if (r != NO_INDEX) return r;
  }
  return NO_INDEX;
}

static void perr_at_line(sdr_parser_t *p, const char *file, int line, const char *fmt, ...)
{
  loc_t l;
  va_list ap;
  l.file = file ? file : p->files[0].name;
  l.line = line;
  l.col = 1;
  l.near[0] = '\0';
  va_start(ap, fmt);
  perr_v(p, &l, fmt, ap);
  va_end(ap);
}

/* The containers of POV-Ray media: each top-level object with media gets its own copy of its
 * media and density blocks, placed by the transforms written after its interior (POV-Ray's
 * rule); then the bounding box of them all becomes scene->media's box (the domain of the sd-tree
 * modes). Returns 0, or -1 after an error. */
static int emit_containers(sdr_parser_t *p)
{
  sdr_scene_t *s = p->scene;
  size_t i, nc = 0, nm = 0, nd = 0;
  sdr_geom_t *g = NULL;
  char err[256];
  for (i = 0; i < p->nroots; i++) {
    const pobj_t *po = &p->objs[p->roots[i]];
    size_t k, nested = nested_container(p, p->roots[i], 1);
    if (nested != NO_INDEX) {
      perr(p, &p->objs[nested].media_at,
           "a media container must be a top-level object (not inside a CSG)");
      return -1;
    }
    if (!po->media_n) continue;
    nc++;
    nm += po->media_n;
    for (k = 0; k < po->media_n; k++) nd += p->pmed[po->media_first + k].n_density;
  }
  if (nc == 0) return 0;
  s->containers = calloc(nc, sizeof *s->containers);
  s->pov_media = calloc(nm, sizeof *s->pov_media);
  s->densities = calloc(nd ? nd : 1, sizeof *s->densities);
  if (!s->containers || !s->pov_media || !s->densities) {
    perr_at_line(p, NULL, 1, "out of memory");
    return -1;
  }
  /* the geometry first: the bounds of every root (the containers' included) */
  if (sdr_geom_new(s, &g, err, sizeof err) != 0) {
    perr_at_line(p, NULL, 1, "%s", err);
    return -1;
  }
  s->media.integrator = SDR_INTEGRATOR_POV;
  s->media.present = 1;
  s->media.box_min.x = s->media.box_min.y = s->media.box_min.z = HUGE_VAL;
  s->media.box_max.x = s->media.box_max.y = s->media.box_max.z = -HUGE_VAL;
  for (i = 0; i < p->nroots; i++) {
    const pobj_t *po = &p->objs[p->roots[i]];
    sdr_object_t *o = &s->objects[s->roots[i]];
    sdr_media_t *mb = &s->media;
    sdr_container_t *c;
    sdr_xform_t after;
    sdr_vec3_t lo, hi;
    size_t k, j;
    if (!po->media_n) continue;
    if (!po->has_pigment) {
      /* POV-Ray's default pigment is opaque black: the media cannot be seen */
      pwarn(p, po->media_at.file, po->media_at.line,
            "the media container has no pigment: POV-Ray renders it opaque black (its default "
            "pigment), hiding the media; add pigment { rgbt 1 }");
      continue;
    }
    if (o->mat.transmit != 1.0) {
      perr(p, &po->media_at,
           "a media container must be fully transparent (pigment { rgbt 1 })");
      break;
    }
    /* the domain of the sd-tree: the containers' bounding box */
    sdr_geom_object_bounds(g, s->roots[i], &lo, &hi);
    if (!(isfinite(lo.x) && isfinite(lo.y) && isfinite(lo.z) && isfinite(hi.x) &&
          isfinite(hi.y) && isfinite(hi.z))) {
      perr(p, &po->media_at, "a media container must be bounded (intersect a plane with a box)");
      break;
    }
    if (lo.x < mb->box_min.x) mb->box_min.x = lo.x;
    if (lo.y < mb->box_min.y) mb->box_min.y = lo.y;
    if (lo.z < mb->box_min.z) mb->box_min.z = lo.z;
    if (hi.x > mb->box_max.x) mb->box_max.x = hi.x;
    if (hi.y > mb->box_max.y) mb->box_max.y = hi.y;
    if (hi.z > mb->box_max.z) mb->box_max.z = hi.z;
    o->mat.transmit = 1.0; /* the container is not a surface */
    o->container = (int)s->n_containers + 1;
    c = &s->containers[s->n_containers++];
    c->object = s->roots[i];
    c->first_media = s->n_pov_media;
    c->n_media = po->media_n;
    c->hollow = o->hollow;
    c->no_shadow = o->no_shadow;
    c->line = po->media_at.line;
    if (!mb->line) mb->line = c->line;
    if (!o->hollow)
      pwarn(p, po->media_at.file, po->media_at.line,
            "the media container is not hollow: POV-Ray computes no media in it (add 'hollow')");
    /* the transforms after the interior: final object -> world after inverse(at interior) */
    after = po->media_base;
    xform_invert(&after);
    sdr_xform_then(&after, &o->xform);
    for (k = 0; k < po->media_n; k++) {
      sdr_pov_media_t *m = &s->pov_media[s->n_pov_media++];
      *m = p->pmed[po->media_first + k];
      m->first_density = s->n_densities;
      for (j = 0; j < p->pmed[po->media_first + k].n_density; j++) {
        sdr_density_t *d = &s->densities[s->n_densities++];
        *d = p->pdens[p->pmed[po->media_first + k].first_density + j];
        sdr_xform_then(&d->xform, &after);
      }
    }
  }
  if (s->n_containers == 0) s->media.present = 0;
  /* POV-Ray: a camera inside a solid that is not hollow sees no media at all */
  for (i = 0; i < p->nroots && !p->failed; i++) {
    const sdr_object_t *o = &s->objects[s->roots[i]];
    if (!o->hollow && sdr_geom_object_inside(g, s->roots[i], s->camera.location)) {
      s->camera_in_solid = o->line;
      pwarn(p, p->files[0].name, o->line,
            "the camera is inside this object, which is not hollow: POV-Ray computes no media "
            "at all then (add 'hollow' to it)");
      break;
    }
  }
  sdr_geom_destroy(g);
  return p->failed ? -1 : 0;
}

static int emit_scene(sdr_parser_t *p)
{
  sdr_scene_t *s = p->scene;
  size_t i, nobj = 0, nkids = 0;
  sdr_material_t def;
  for (i = 0; i < p->nroots; i++) nobj += count_tree(p, p->roots[i], &nkids);
  if (nobj == 0) return 0;
  s->objects = calloc(nobj, sizeof *s->objects);
  s->roots = calloc(p->nroots, sizeof *s->roots);
  s->children = calloc(nkids ? nkids : 1, sizeof *s->children);
  if (s->objects == NULL || s->roots == NULL || s->children == NULL) return -1;
  material_default(&def);
  for (i = 0; i < p->nroots; i++) s->roots[i] = emit(p, p->roots[i], &def, 0, 0, NULL);
  s->n_roots = p->nroots;
  return 0;
}

static void parser_free(sdr_parser_t *p)
{
  size_t i;
  while (p->nfiles > 0) pop_file(p);
  for (i = 0; i < p->nnames; i++) free(p->names[i]);
  free(p->names);
  free(p->syms);
  free(p->sym_head);
  free(p->objs);
  free(p->kids);
  free(p->roots);
  free(p->pmed);
  free(p->pdens);
  for (i = 0; i < p->nmacros; i++) free(p->macros[i].body);
  free(p->macros);
}

/* Parse text (owned from now on) as the top-level file name. The parser state (tens of KiB)
 * is on the heap, not on the caller's stack. */
static int parse_top(const char *name, char *text, size_t len, const sdr_anim_t *anim,
                     sdr_scene_t *out, char *err, size_t errlen)
{
  sdr_parser_t *p = calloc(1, sizeof *p);
  sdr_anim_t still;
  int rc = 0;
  sdr_scene_init(out);
  if (anim == NULL) {
    sdr_anim_init(&still);
    anim = &still;
  }
  if (p == NULL || sym_init(p) != 0) {
    free(p);
    free(text);
    if (err && errlen) snprintf(err, errlen, "%s:1:1: error: out of memory", name);
    return -1;
  }
  p->scene = out;
  p->err = err;
  p->errlen = err ? errlen : 0;
  if (p->errlen) err[0] = '\0';
  if (push_file(p, name, text, len) != 0) {
    if (p->errlen) snprintf(err, errlen, "%s:1:1: error: out of memory", name);
    parser_free(p);
    free(p);
    return -1;
  }
  p->tok_file = p->files[0].name;
  define_clock(p, anim);
  parse_scene(p);
  if (!p->failed && emit_scene(p) != 0) {
    if (p->errlen) snprintf(err, errlen, "%s:1:1: error: out of memory", name);
    p->failed = 1;
  }
  check_media_numbers(p);
  if (!p->failed) emit_containers(p);
  if (!p->failed) {
    out->path = dup_str(name);
    if (out->path == NULL) {
      if (p->errlen) snprintf(err, errlen, "%s:1:1: error: out of memory", name);
      p->failed = 1;
    }
  }
  if (p->failed) {
    sdr_scene_free(out);
    rc = -1;
  }
  parser_free(p);
  free(p);
  return rc;
}

int sdr_scene_load(const char *path, sdr_scene_t *out, char *err, size_t errlen)
{
  return sdr_scene_load_anim(path, NULL, out, err, errlen);
}

int sdr_scene_parse(const char *name, const char *text, size_t len, sdr_scene_t *out, char *err,
                    size_t errlen)
{
  return sdr_scene_parse_anim(name, text, len, NULL, out, err, errlen);
}

int sdr_scene_load_anim(const char *path, const sdr_anim_t *anim, sdr_scene_t *out, char *err,
                        size_t errlen)
{
  char *text = NULL, why[512];
  size_t len = 0;
  if (read_file(path, &text, &len, why, sizeof why) != 0) {
    sdr_scene_init(out);
    if (err && errlen) snprintf(err, errlen, "%s:1:1: error: %s", path, why);
    return -1;
  }
  return parse_top(path, text, len, anim, out, err, errlen);
}

int sdr_scene_parse_anim(const char *name, const char *text, size_t len, const sdr_anim_t *anim,
                         sdr_scene_t *out, char *err, size_t errlen)
{
  char *copy;
  if (len > (size_t)MAX_FILE_SIZE) {
    sdr_scene_init(out);
    if (err && errlen) snprintf(err, errlen, "%s:1:1: error: '%s' is too large (max 16 MiB)", name,
                                name);
    return -1;
  }
  copy = malloc(len + 1);
  if (copy == NULL) {
    sdr_scene_init(out);
    if (err && errlen) snprintf(err, errlen, "%s:1:1: error: out of memory", name);
    return -1;
  }
  if (len) memcpy(copy, text, len);
  return parse_top(name, copy, len, anim, out, err, errlen);
}

/* ---- the dump --------------------------------------------------------------------------- */

/* Numbers in the dump: 10 significant digits, and no "-0". */
static void put_num(FILE *f, double v)
{
  if (v == 0.0) v = 0.0;
  fprintf(f, "%.10g", v);
}

static void put_vec(FILE *f, double x, double y, double z)
{
  fputc('<', f);
  put_num(f, x);
  fputs(", ", f);
  put_num(f, y);
  fputs(", ", f);
  put_num(f, z);
  fputc('>', f);
}

static void put_v3(FILE *f, const char *label, sdr_vec3_t v)
{
  fprintf(f, " %s ", label);
  put_vec(f, v.x, v.y, v.z);
}

static void put_rgb(FILE *f, const char *label, sdr_rgb_t c)
{
  fprintf(f, " %s ", label);
  put_vec(f, c.r, c.g, c.b);
}

static void put_f(FILE *f, const char *label, double v)
{
  fprintf(f, " %s ", label);
  put_num(f, v);
}

static void put_xform(FILE *f, const char *indent, const char *label, const sdr_xform_t *t)
{
  int i;
  fprintf(f, "%s%s", indent, label);
  for (i = 0; i < 3; i++) {
    fputc(' ', f);
    put_vec(f, t->m[i][0], t->m[i][1], t->m[i][2]);
  }
  fputs(" +", f);
  put_vec(f, t->c[0], t->c[1], t->c[2]);
  fputc('\n', f);
}

static const char *shape_name(sdr_shape_kind_t k)
{
  switch (k) {
  case SDR_SHAPE_BOX: return "box";
  case SDR_SHAPE_SPHERE: return "sphere";
  case SDR_SHAPE_PLANE: return "plane";
  case SDR_SHAPE_UNION: return "union";
  case SDR_SHAPE_DIFFERENCE: return "difference";
  case SDR_SHAPE_CYLINDER: return "cylinder";
  case SDR_SHAPE_CONE: return "cone";
  case SDR_SHAPE_TORUS: return "torus";
  default: return "intersection";
  }
}

static const char *pattern_name(sdr_pattern_kind_t k)
{
  static const char *const names[] = {"plain", "spherical", "boxed", "cylindrical", "planar",
                                      "onion", "gradient", "bozo", "spotted", "granite",
                                      "wrinkles", "dents", "smoke", "density_file"};
  return (unsigned)k < sizeof names / sizeof names[0] ? names[k] : "?";
}

/* The POV-Ray media of the dump: each container, its media blocks and their densities. */
static void print_pov_media(const sdr_scene_t *s, FILE *f)
{
  static const char *const waves[] = {"ramp", "sine", "triangle", "scallop", "cubic", "poly"};
  size_t i, k, j;
  int e;
  if (s->camera_in_solid) fprintf(f, "camera_in_solid line %d\n", s->camera_in_solid);
  for (i = 0; i < s->n_containers; i++) {
    const sdr_container_t *c = &s->containers[i];
    fprintf(f, "container %lu object %lu line %d hollow %d no_shadow %d media %lu\n",
            (unsigned long)i, (unsigned long)c->object, c->line, c->hollow, c->no_shadow,
            (unsigned long)c->n_media);
    for (k = 0; k < c->n_media; k++) {
      const sdr_pov_media_t *m = &s->pov_media[c->first_media + k];
      fprintf(f, "  pov_media line %d", m->line);
      put_rgb(f, "absorption", m->absorption);
      put_rgb(f, "emission", m->emission);
      fputs("\n   ", f);
      fprintf(f, " scattering %d", (int)m->type);
      put_rgb(f, "color", m->scattering);
      put_f(f, "eccentricity", m->eccentricity);
      put_f(f, "extinction", m->extinction);
      fputs("\n   ", f);
      fprintf(f, " method %d intervals %d samples %d %d aa_level %d", m->method, m->intervals,
              m->min_samples, m->max_samples, m->aa_level);
      put_f(f, "aa_threshold", m->aa_threshold);
      put_f(f, "jitter", m->jitter);
      put_f(f, "confidence", m->confidence);
      put_f(f, "variance", m->variance);
      put_f(f, "ratio", m->ratio);
      if (m->stepsize > 0.0) put_f(f, "stepsize", m->stepsize);
      fprintf(f, " densities %lu\n", (unsigned long)m->n_density);
      for (j = 0; j < m->n_density; j++) {
        const sdr_density_t *d = &s->densities[m->first_density + j];
        fprintf(f, "    density %s", pattern_name(d->kind));
        if (d->kind == SDR_PAT_PLAIN) put_rgb(f, "color", d->color);
        if (d->kind == SDR_PAT_GRADIENT) put_v3(f, "vector", d->gradient);
        if (d->kind == SDR_PAT_DENSITY_FILE)
          fprintf(f, " grid %lu interpolate %d unit %d", (unsigned long)d->grid, d->interpolate,
                  d->unit);
        if (d->kind == SDR_PAT_SMOKE) {
          fprintf(f, " octaves %d", d->octaves);
          put_f(f, "freq", d->freq);
          put_f(f, "lacunarity", d->lacunarity);
          put_f(f, "gain", d->gain);
          put_f(f, "smokevary", d->smokevary);
        }
        fprintf(f, " noise_generator %d", d->noise_generator);
        put_f(f, "frequency", d->frequency);
        put_f(f, "phase", d->phase);
        fprintf(f, " wave %s", waves[d->wave]);
        if (d->wave == SDR_WAVE_POLY) put_f(f, "exponent", d->exponent);
        if (d->has_turb) {
          put_v3(f, "turbulence", d->turb);
          fprintf(f, " octaves %d", d->turb_octaves);
          put_f(f, "omega", d->omega);
          put_f(f, "lambda", d->lambda);
        }
        fputc('\n', f);
        if (d->n_map > 0) {
          fputs("      map", f);
          for (e = 0; e < d->n_map; e++) {
            fputs(" [", f);
            put_num(f, d->map[e].value);
            fputc(' ', f);
            put_vec(f, d->map[e].color.r, d->map[e].color.g, d->map[e].color.b);
            fputc(']', f);
          }
          fputc('\n', f);
        }
        put_xform(f, "      ", "xform", &d->xform);
      }
    }
  }
  for (i = 0; i < s->n_grids; i++) {
    const sdr_grid_t *g = &s->grids[i];
    fprintf(f, "grid %lu %s %dx%dx%d%s\n", (unsigned long)i, g->vdb ? "vdb" : "df3", g->nx,
            g->ny, g->nz, g->emission ? " emission" : "");
  }
}

static void print_object(const sdr_scene_t *s, size_t idx, int depth, FILE *f)
{
  const sdr_object_t *o = &s->objects[idx];
  char indent[2 * MAX_NESTING + 3];
  size_t i;
  int d = depth < MAX_NESTING ? depth : MAX_NESTING;
  memset(indent, ' ', (size_t)(2 * d + 1));
  indent[2 * d + 1] = '\0';
  fprintf(f, "%.*sobject %lu %s line %d", 2 * d, indent, (unsigned long)idx, shape_name(o->kind),
          o->line);
  switch (o->kind) {
  case SDR_SHAPE_BOX: put_v3(f, "min", o->a); put_v3(f, "max", o->b); break;
  case SDR_SHAPE_SPHERE: put_v3(f, "center", o->a); put_f(f, "radius", o->r); break;
  case SDR_SHAPE_PLANE: put_v3(f, "normal", o->a); put_f(f, "offset", o->r); break;
  case SDR_SHAPE_CYLINDER:
    put_v3(f, "base", o->a);
    put_v3(f, "cap", o->b);
    put_f(f, "radius", o->r);
    if (o->open) fputs(" open", f);
    break;
  case SDR_SHAPE_CONE:
    put_v3(f, "base", o->a);
    put_f(f, "base_radius", o->r);
    put_v3(f, "cap", o->b);
    put_f(f, "cap_radius", o->r2);
    if (o->open) fputs(" open", f);
    break;
  case SDR_SHAPE_TORUS: put_f(f, "major", o->r); put_f(f, "minor", o->r2); break;
  default: fprintf(f, " children %lu", (unsigned long)o->n_children); break;
  }
  fputc('\n', f);
  fprintf(f, "%s", indent);
  put_rgb(f, "color", o->mat.color);
  put_f(f, "transmit", o->mat.transmit);
  put_f(f, "ambient", o->mat.ambient);
  put_f(f, "diffuse", o->mat.diffuse);
  fprintf(f, " no_shadow %d hollow %d", o->no_shadow, o->hollow);
  if (o->container) fprintf(f, " container %d", o->container - 1);
  fputc('\n', f);
  if (o->has_xform) put_xform(f, indent, " xform", &o->xform);
  for (i = 0; i < o->n_children; i++)
    print_object(s, s->children[o->first_child + i], depth + 1, f);
}

void sdr_scene_print(const sdr_scene_t *s, FILE *f)
{
  static const char *const modes[] = {"march", "compatible", "on_demand", "none"};
  const sdr_settings_t *st = &s->settings;
  const sdr_camera_t *c = &s->camera;
  const sdr_media_t *m = &s->media;
  size_t i;
  fprintf(f, "render width %d height %d rays %d mode %s passes %d", st->width, st->height,
          st->rays_per_pixel, (unsigned)st->mode < 4 ? modes[st->mode] : "?", st->passes);
  put_f(f, "tolerance", st->tolerance);
  put_f(f, "threshold", st->threshold);
  put_f(f, "min_rays", st->min_rays);
  put_f(f, "weight_color", st->weight_color);
  put_f(f, "weight_opacity", st->weight_opacity);
  fprintf(f, " depth %d", st->depth);
  put_f(f, "cache_mb", st->cache_mb);
  fprintf(f, " threads %d\n", st->threads);
  fputs("global", f);
  put_rgb(f, "ambient_light", s->ambient_light);
  put_rgb(f, "background", s->background);
  fputc('\n', f);
  fprintf(f, "camera %s", s->has_camera ? "given" : "default");
  put_v3(f, "location", c->location);
  put_v3(f, "look_at", c->look_at);
  put_f(f, "angle", c->angle);
  fputs("\n ", f);
  put_v3(f, "right", c->right);
  put_v3(f, "up", c->up);
  put_v3(f, "sky", c->sky);
  put_v3(f, "direction", c->direction);
  fputc('\n', f);
  for (i = 0; i < s->n_lights; i++) {
    const sdr_light_t *l = &s->lights[i];
    fprintf(f, "light %lu line %d", (unsigned long)i, l->line);
    put_v3(f, "location", l->location);
    put_rgb(f, "color", l->color);
    fprintf(f, "\n  parallel %d", l->parallel);
    put_v3(f, "point_at", l->point_at);
    fprintf(f, " shadowless %d media_interaction %d", l->shadowless, l->media_interaction);
    if (l->media_attenuation) fputs(" media_attenuation 1", f);
    if (l->kind != SDR_LIGHT_POINT) {
      int spot = l->kind == SDR_LIGHT_SPOT;
      fprintf(f, "\n  %s", spot ? "spotlight" : "cylinder");
      /* spotlights keep the cosines: shown as the angles written */
      put_f(f, "radius", spot ? acos(l->radius) * (180.0 / 3.14159265358979323846) : l->radius);
      put_f(f, "falloff", spot ? acos(l->falloff) * (180.0 / 3.14159265358979323846) : l->falloff);
      put_f(f, "tightness", l->tightness);
    }
    if (l->fade_power > 0.0 || l->fade_distance != 0.0) {
      fputs(l->kind != SDR_LIGHT_POINT ? "" : "\n ", f);
      put_f(f, "fade_distance", l->fade_distance);
      put_f(f, "fade_power", l->fade_power);
    }
    fputc('\n', f);
  }
  if (m->present) {
    fprintf(f, "media line %d", m->line);
    put_v3(f, "min", m->box_min);
    put_v3(f, "max", m->box_max);
    if (m->integrator == SDR_INTEGRATOR_POV) {
      fputs(" integrator pov", f);
      if (s->noise_generator != 2) fprintf(f, " noise_generator %d", s->noise_generator);
      fputc('\n', f);
      print_pov_media(s, f);
      goto objects;
    }
    fprintf(f, " integrator %s\n ", m->integrator == SDR_INTEGRATOR_PHYSICAL ? "physical"
                                                                              : "appnote");
    put_f(f, "density", m->density);
    put_f(f, "stepsize", m->stepsize);
    put_f(f, "lightscale", m->lightscale);
    put_f(f, "integstart", m->integstart);
    put_f(f, "integend", m->integend);
    put_rgb(f, "scatter", m->scatter);
    fprintf(f, "\n  use_noise %d octaves %d", m->use_noise, m->octaves);
    put_f(f, "freq", m->freq);
    put_f(f, "lacunarity", m->lacunarity);
    put_f(f, "gain", m->gain);
    put_f(f, "smokevary", m->smokevary);
    fprintf(f, " lit_octaves %d step_invariant %d jitter %d seed %u\n ", m->lit_octaves,
            m->step_invariant, m->jitter, m->seed);
    put_rgb(f, "albedo", m->albedo);
    fprintf(f, " phase %s", m->phase == SDR_PHASE_HG ? "hg" : "isotropic");
    put_f(f, "hg_g", m->hg_g);
    fprintf(f, " self_shadow %d\n", m->self_shadow);
    if (m->has_noise_xform) put_xform(f, "  ", "noise_xform", &m->noise_xform);
  } else {
    fputs("media none\n", f);
  }
objects:
  fprintf(f, "objects %lu roots %lu\n", (unsigned long)s->n_objects, (unsigned long)s->n_roots);
  for (i = 0; i < s->n_roots; i++) print_object(s, s->roots[i], 0, f);
}
