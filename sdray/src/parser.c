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

#include "lexer.h"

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

typedef enum vtype { VT_FLOAT, VT_VECTOR, VT_COLOR, VT_OBJECT, VT_PIGMENT, VT_FINISH } vtype_t;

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
} pobj_t;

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
  int media_line;
  size_t lights_cap;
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

/* Read a whole file, refusing more than MAX_FILE_SIZE bytes. Returns 0, or -1 with a reason. */
static int read_file(const char *path, char **text, size_t *len, char *why, size_t whylen)
{
  FILE *f = fopen(path, "rb");
  char *buf = NULL;
  size_t n = 0, cap = 0;
  if (f == NULL) {
    snprintf(why, whylen, "cannot open '%s': %s", path, strerror(errno));
    return -1;
  }
  for (;;) {
    size_t got;
    if (n == cap) {
      char *nb;
      cap = cap ? cap * 2 : 65536;
      nb = realloc(buf, cap + 1);
      if (nb == NULL) {
        snprintf(why, whylen, "out of memory reading '%s'", path);
        break;
      }
      buf = nb;
    }
    got = fread(buf + n, 1, cap - n, f);
    n += got;
    if (n > (size_t)MAX_FILE_SIZE) {
      snprintf(why, whylen, "'%s' is too large (max 16 MiB)", path);
      break;
    }
    if (got == 0) {
      if (ferror(f)) {
        snprintf(why, whylen, "cannot read '%s': %s", path, strerror(errno));
        break;
      }
      fclose(f);
      *text = buf;
      *len = n;
      return 0;
    }
  }
  fclose(f);
  free(buf);
  return -1;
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
  return k == SDR_KW_BOX || k == SDR_KW_SPHERE || k == SDR_KW_PLANE || k == SDR_KW_UNION ||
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
        k == SDR_DIR_FOR) {
      depth++;
    } else if (k == SDR_DIR_END) {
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
    if (peek(p)->kind != SDR_TOK_IDENT) {
      perr_here(p, "expected an identifier");
      return;
    }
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
  if (peek(p)->kind != SDR_TOK_IDENT) {
    perr_here(p, "expected an identifier");
    return;
  }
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
  if (peek(p)->kind != SDR_TOK_IDENT) {
    perr_here(p, "expected an identifier");
    return;
  }
  if (clock_name_refused(p, peek(p)->text)) return;
  strcpy(name, peek(p)->text);
  consume(p);
  if (!expect(p, '=')) return;
  k = peek(p)->kind;
  memset(&v, 0, sizeof v);
  if (is_object_keyword(k)) {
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
  case SDR_DIR_UNDEF:
    /* undef -> '#undef' IDENT */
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
  case SDR_KW_HOLLOW: consume(p); p->objs[c->idx].o.hollow = parse_bool_opt(p); return 1;
  case SDR_KW_INTERIOR: parse_interior(p, c); return 1;
  default: return 0;
  }
}

/* box -> 'box' '{' vector [','] vector {modifier} '}'
 * sphere -> 'sphere' '{' vector [','] float {modifier} '}'
 * plane -> 'plane' '{' vector [','] float {modifier} '}' */
static size_t parse_shape(sdr_parser_t *p, int top)
{
  loc_t kw = here(p), at;
  int k = peek(p)->kind;
  objctx_t c;
  sdr_object_t *o;
  sdr_vec3_t a;
  double r = 0.0;
  sdr_vec3_t b = {0, 0, 0};
  memset(&c, 0, sizeof c);
  c.what = sdr_token_kind_name(k);
  c.top = top;
  c.idx = new_object(p, k == SDR_KW_BOX ? SDR_SHAPE_BOX : k == SDR_KW_SPHERE ? SDR_SHAPE_SPHERE
                                                                              : SDR_SHAPE_PLANE,
                     kw.line);
  consume(p);
  if (c.idx == NO_INDEX || !begin_block(p, c.what, &kw)) return NO_INDEX;
  a = parse_vector(p);
  accept(p, ',');
  at = here(p);
  if (k == SDR_KW_BOX)
    b = parse_vector(p);
  else
    r = parse_float(p);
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

/* object -> box | sphere | plane | csg | instance */
static size_t parse_object(sdr_parser_t *p, int top)
{
  int k = peek(p)->kind;
  if (k == SDR_KW_BOX || k == SDR_KW_SPHERE || k == SDR_KW_PLANE) return parse_shape(p, top);
  return parse_csg(p);
}

/* ---- media ------------------------------------------------------------------------------ */

/* noise_item -> 'octaves' int | ('freq' | 'frequency') float | ('lacunarity' | 'lambda') float
 *             | ('gain' | 'omega') float | 'smokevary' float | 'use_noise' bool_opt
 * (shared by media and its density block) */
static int parse_noise_item(sdr_parser_t *p, sdr_media_t *m)
{
  switch (peek(p)->kind) {
  case SDR_KW_OCTAVES: consume(p); m->octaves = (int)parse_int(p, "octaves", 1, 16); return 1;
  case SDR_KW_FREQ: case SDR_KW_FREQUENCY:
    consume(p);
    m->freq = parse_positive(p, "freq");
    return 1;
  case SDR_KW_LACUNARITY: case SDR_KW_LAMBDA:
    consume(p);
    m->lacunarity = parse_positive(p, "lacunarity");
    return 1;
  case SDR_KW_GAIN: case SDR_KW_OMEGA: consume(p); m->gain = parse_positive(p, "gain"); return 1;
  case SDR_KW_SMOKEVARY: consume(p); m->smokevary = parse_nonneg(p, "smokevary"); return 1;
  case SDR_KW_USE_NOISE: consume(p); m->use_noise = parse_bool_opt(p); return 1;
  default: return 0;
  }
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

/* density_block -> '{' {noise_item | transform} '}'
 * The transforms move the density pattern as in POV-Ray (`scale 2` makes the noise features
 * twice as large), i.e. they compose a noise -> world map in the order written; the scene
 * keeps its inverse, world -> noise (scene.h). A second density block continues the first. */
static void parse_density_block(sdr_parser_t *p, sdr_media_t *m, const loc_t *kw)
{
  xform_invert(&m->noise_xform); /* back to noise -> world while composing */
  if (!begin_block(p, "density", kw)) return;
  while (!p->failed && !end_block(p)) {
    sdr_xform_t t;
    if (parse_transform(p, &t, NULL, NULL)) {
      if (!p->failed) {
        sdr_xform_then(&m->noise_xform, &t);
        m->has_noise_xform = 1;
      }
    } else if (!parse_noise_item(p, m)) {
      bad_item(p, "density");
    }
  }
  xform_invert(&m->noise_xform);
}

/* scattering -> 'scattering' '{' int [','] colour {'eccentricity' float | 'extinction' float}
 * '}'   (type 1 isotropic, 5 Henyey-Greenstein; the colour is the AppNote scatter) */
static void parse_scattering(sdr_parser_t *p, sdr_media_t *m)
{
  loc_t kw = here(p), at;
  double type;
  consume(p);
  if (!begin_block(p, "scattering", &kw)) return;
  at = here(p);
  type = parse_float(p);
  if (p->failed) return;
  if (type != 1.0 && type != 5.0) {
    perr(p, &at, "scattering type must be 1 (isotropic) or 5 (Henyey-Greenstein)");
    return;
  }
  m->phase = type == 1.0 ? SDR_PHASE_ISOTROPIC : SDR_PHASE_HG;
  accept(p, ',');
  m->scatter = parse_rgb(p);
  while (!p->failed && !end_block(p)) {
    if (accept(p, SDR_KW_ECCENTRICITY)) {
      at = here(p);
      m->hg_g = parse_float(p);
      if (!p->failed && !(m->hg_g > -1.0 && m->hg_g < 1.0))
        perr(p, &at, "'%s' must be between -1 and 1 (exclusive)", "eccentricity");
    } else if (accept(p, SDR_KW_EXTINCTION)) {
      at = here(p);
      if (parse_float(p) != 1.0 && !p->failed)
        perr(p, &at, "only 'extinction 1' is supported (the AppNote extinction is 'density')");
    } else {
      bad_item(p, "scattering");
    }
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

/* media -> 'media' '{' {media_item} '}'
 * media_item -> 'density' (float | density_block) | 'stepsize' float | 'lightscale' float
 *   | 'integstart' float | 'integend' float | 'scatter' colour | noise_item
 *   | 'lit_octaves' bool_opt | 'step_invariant' bool_opt | 'jitter' bool_opt | 'seed' int
 *   | 'integrator' ('appnote' | 'physical') | 'albedo' colour
 *   | 'phase' ('isotropic' | 'hg' float) | 'self_shadow' bool_opt | scattering */
static void parse_media(sdr_parser_t *p)
{
  static const char *const integrators[] = {"appnote", "physical"};
  static const char *const phases[] = {"isotropic", "hg"};
  sdr_media_t *m = &p->scene->media;
  loc_t kw = here(p), at;
  consume(p);
  if (!begin_block(p, "media", &kw)) return;
  while (!p->failed && !end_block(p)) {
    int k = peek(p)->kind;
    loc_t il = here(p);
    if (parse_noise_item(p, m)) continue;
    if (k == SDR_KW_SCATTERING) {
      parse_scattering(p, m);
      continue;
    }
    if (k != SDR_KW_DENSITY && k != SDR_KW_STEPSIZE && k != SDR_KW_LIGHTSCALE &&
        k != SDR_KW_INTEGSTART && k != SDR_KW_INTEGEND && k != SDR_KW_SCATTER &&
        k != SDR_KW_LIT_OCTAVES && k != SDR_KW_STEP_INVARIANT && k != SDR_KW_JITTER &&
        k != SDR_KW_SEED && k != SDR_KW_INTEGRATOR && k != SDR_KW_ALBEDO && k != SDR_KW_PHASE &&
        k != SDR_KW_SELF_SHADOW) {
      bad_item(p, "media");
      break;
    }
    consume(p);
    at = here(p);
    switch (k) {
    case SDR_KW_DENSITY:
      if (peek(p)->kind == '{')
        parse_density_block(p, m, &il);
      else
        m->density = parse_nonneg(p, "density");
      break;
    case SDR_KW_STEPSIZE: m->stepsize = parse_positive(p, "stepsize"); break;
    case SDR_KW_LIGHTSCALE: m->lightscale = parse_nonneg(p, "lightscale"); break;
    case SDR_KW_INTEGSTART: m->integstart = parse_nonneg(p, "integstart"); break;
    case SDR_KW_INTEGEND: m->integend = parse_positive(p, "integend"); break;
    case SDR_KW_SCATTER:
      m->scatter = parse_rgb(p);
      check_rgb_range(p, m->scatter, "scatter", HUGE_VAL, &at);
      break;
    case SDR_KW_LIT_OCTAVES: m->lit_octaves = parse_bool_opt(p); break;
    case SDR_KW_STEP_INVARIANT: m->step_invariant = parse_bool_opt(p); break;
    case SDR_KW_JITTER: m->jitter = parse_bool_opt(p); break;
    case SDR_KW_SEED: m->seed = (unsigned)parse_int(p, "seed", 0, 4294967295.0); break;
    case SDR_KW_INTEGRATOR:
      m->integrator = (sdr_integrator_t)parse_name(p, integrators, 2, "'appnote' or 'physical'");
      break;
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
  }
  if (!p->failed && !(m->integend > m->integstart))
    perr(p, &kw, "'integend' must be greater than 'integstart'");
}

/* interior -> 'interior' '{' media '}' */
static void parse_interior(sdr_parser_t *p, objctx_t *c)
{
  loc_t kw = here(p);
  consume(p);
  if (p->objs[c->idx].o.kind != SDR_SHAPE_BOX) {
    perr(p, &kw, "media needs a box container");
    return;
  }
  if (!c->top) {
    perr(p, &kw, "the media box must be a top-level object (not in a CSG or #declare)");
    return;
  }
  if (!begin_block(p, "interior", &kw)) return;
  while (!p->failed && !end_block(p)) {
    if (peek(p)->kind == SDR_KW_MEDIA) {
      loc_t ml = here(p);
      if (p->media_line) {
        perr(p, &ml, "only one media volume is supported (the first is at line %d)",
             p->media_line);
        return;
      }
      p->media_line = ml.line;
      parse_media(p);
      c->media = 1;
    } else {
      bad_item(p, "interior");
    }
  }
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
 * light_item -> 'parallel' | 'point_at' vector | 'shadowless' | 'media_interaction' bool_opt */
static void parse_light(sdr_parser_t *p)
{
  sdr_light_t l;
  loc_t kw = here(p), pa;
  int has_point_at = 0;
  sdr_scene_t *s = p->scene;
  consume(p);
  memset(&l, 0, sizeof l);
  l.media_interaction = 1;
  l.line = kw.line;
  if (!begin_block(p, "light_source", &kw)) return;
  l.location = parse_vector(p);
  accept(p, ',');
  if (!p->failed) l.color = parse_rgb(p);
  while (!p->failed && !end_block(p)) {
    switch (peek(p)->kind) {
    case SDR_KW_PARALLEL: consume(p); l.parallel = 1; break;
    case SDR_KW_SHADOWLESS: consume(p); l.shadowless = 1; break;
    case SDR_KW_POINT_AT:
      pa = here(p);
      consume(p);
      l.point_at = parse_vector(p);
      has_point_at = 1;
      break;
    case SDR_KW_MEDIA_INTERACTION: consume(p); l.media_interaction = parse_bool_opt(p); break;
    default: bad_item(p, "light_source"); break;
    }
  }
  if (p->failed) return;
  if (has_point_at && !l.parallel) {
    perr(p, &pa, "'point_at' needs 'parallel' (spotlights are not supported)");
    return;
  }
  if (l.parallel && l.point_at.x == l.location.x && l.point_at.y == l.location.y &&
      l.point_at.z == l.location.z) {
    perr(p, &kw, "a parallel light's 'point_at' equals its location");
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
 *           | 'threshold' float | 'depth' int | 'cache_mb' float | 'threads' int} '}'
 * MODE -> 'march' | 'compatible' | 'on_demand' | 'none' */
static void parse_render(sdr_parser_t *p)
{
  static const char *const modes[] = {"march", "compatible", "on_demand", "none"};
  sdr_settings_t *st = &p->scene->settings;
  loc_t kw = here(p), at;
  consume(p);
  if (!begin_block(p, "render", &kw)) return;
  while (!p->failed && !end_block(p)) {
    int k = peek(p)->kind;
    if (k != SDR_KW_WIDTH && k != SDR_KW_HEIGHT && k != SDR_KW_RAYS && k != SDR_KW_MODE &&
        k != SDR_KW_PASSES && k != SDR_KW_THRESHOLD && k != SDR_KW_DEPTH &&
        k != SDR_KW_CACHE_MB && k != SDR_KW_THREADS) {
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
    case SDR_KW_THRESHOLD: st->threshold = parse_positive(p, "threshold"); break;
    case SDR_KW_DEPTH: st->depth = (int)parse_int(p, "depth", 1, 51); break;
    case SDR_KW_CACHE_MB: st->cache_mb = parse_nonneg(p, "cache_mb"); break;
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
  default: return "intersection";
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
  default: fprintf(f, " children %lu", (unsigned long)o->n_children); break;
  }
  fputc('\n', f);
  fprintf(f, "%s", indent);
  put_rgb(f, "color", o->mat.color);
  put_f(f, "transmit", o->mat.transmit);
  put_f(f, "ambient", o->mat.ambient);
  put_f(f, "diffuse", o->mat.diffuse);
  fprintf(f, " no_shadow %d hollow %d\n", o->no_shadow, o->hollow);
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
  put_f(f, "threshold", st->threshold);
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
    fprintf(f, " shadowless %d media_interaction %d\n", l->shadowless, l->media_interaction);
  }
  if (m->present) {
    fprintf(f, "media line %d", m->line);
    put_v3(f, "min", m->box_min);
    put_v3(f, "max", m->box_max);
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
  fprintf(f, "objects %lu roots %lu\n", (unsigned long)s->n_objects, (unsigned long)s->n_roots);
  for (i = 0; i < s->n_roots; i++) print_object(s, s->roots[i], 0, f);
}
