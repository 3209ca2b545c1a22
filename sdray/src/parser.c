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
 *
 * This file holds the errors, the memory helpers and the entry points; the language's layers
 * are in parse_pre.c, parse_expr.c, parse_object.c, parse_media.c, parse_stmt.c and
 * parse_scene.c (the map: parse_impl.h).
 */
#include "parse_impl.h"

#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* ---- errors --------------------------------------------------------------------------- */

void
sdr_perr_v(sdr_parser_t *p, const loc_t *at, const char *fmt, va_list ap)
{
  char msg[512];
  if (p->failed)
    return;
  p->failed = 1;
  vsnprintf(msg, sizeof msg, fmt, ap);
  if (p->errlen == 0)
    return;
  if (at->near[0])
    snprintf(p->err, p->errlen, "%s:%d:%d: error: %s near '%s'", at->file, at->line, at->col, msg,
             at->near);
  else
    snprintf(p->err, p->errlen, "%s:%d:%d: error: %s", at->file, at->line, at->col, msg);
}

/* A warning: "file:line: warning: message" appended to the scene's warnings (the parser prints
 * nothing itself). */
void
sdr_pwarn(sdr_parser_t *p, const char *file, int line, const char *fmt, ...)
{
  char msg[600], *w;
  size_t old = p->scene->warnings ? strlen(p->scene->warnings) : 0, n;
  va_list ap;
  va_start(ap, fmt);
  n = (size_t)snprintf(msg, sizeof msg, "%s:%d: warning: ", file, line);
  if (n < sizeof msg)
    vsnprintf(msg + n, sizeof msg - n, fmt, ap);
  va_end(ap);
  n = strlen(msg);
  w = realloc(p->scene->warnings, old + n + 2);
  if (w == NULL)
    return; /* a lost warning is no error */
  memcpy(w + old, msg, n);
  w[old + n] = '\n';
  w[old + n + 1] = '\0';
  p->scene->warnings = w;
}

void
sdr_perr(sdr_parser_t *p, const loc_t *at, const char *fmt, ...)
{
  va_list ap;
  va_start(ap, fmt);
  sdr_perr_v(p, at, fmt, ap);
  va_end(ap);
}

void
sdr_loc_of(const sdr_token_t *t, const char *file, loc_t *l)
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

/* The location of the lookahead token. */
loc_t
sdr_here(sdr_parser_t *p)
{
  loc_t l;
  sdr_loc_of(sdr_peek(p), p->tok_file, &l);
  return l;
}

/* An error at the lookahead. At the end of the file an open block explains it better than
 * "expected ...", so the innermost one is named instead. */
void
sdr_perr_here(sdr_parser_t *p, const char *fmt, ...)
{
  loc_t l = sdr_here(p);
  va_list ap;
  if (sdr_peek(p)->kind == SDR_TOK_EOF && p->nopen > 0) {
    const opener_t *o = &p->open[p->nopen - 1];
    if (o->file == l.file)
      sdr_perr(p, &l, "missing '%c' to close '%s' opened at line %d", o->closer, o->what, o->line);
    else
      sdr_perr(p, &l, "missing '%c' to close '%s' opened at %s:%d", o->closer, o->what, o->file,
               o->line);
    return;
  }
  va_start(ap, fmt);
  sdr_perr_v(p, &l, fmt, ap);
  va_end(ap);
}

/* ---- memory ----------------------------------------------------------------------------- */

/* Grow *arr (elements of size sz, capacity *cap) to hold need elements. */
int
sdr_grow(sdr_parser_t *p, void **arr, size_t *cap, size_t need, size_t sz)
{
  size_t ncap;
  void *np;
  if (need <= *cap)
    return 0;
  ncap = *cap ? *cap : 16;
  while (ncap < need)
    ncap *= 2;
  np = realloc(*arr, ncap * sz);
  if (np == NULL) {
    loc_t l;
    l.file = p->tok_file ? p->tok_file : "?";
    l.line = p->has_tok ? p->tok.line : 0;
    l.col = p->has_tok ? p->tok.col : 0;
    l.near[0] = '\0';
    sdr_perr(p, &l, "out of memory");
    return -1;
  }
  *arr = np;
  *cap = ncap;
  return 0;
}

char *
sdr_dup_str(const char *s)
{
  size_t n = strlen(s) + 1;
  char *d = malloc(n);
  if (d)
    memcpy(d, s, n);
  return d;
}

static void
parser_free(sdr_parser_t *p)
{
  size_t i;
  while (p->nfiles > 0)
    sdr_pop_file(p);
  for (i = 0; i < p->nnames; i++)
    free(p->names[i]);
  free(p->names);
  free(p->syms);
  free(p->sym_head);
  free(p->objs);
  free(p->kids);
  free(p->roots);
  free(p->pmed);
  free(p->pdens);
  for (i = 0; i < p->nmacros; i++)
    free(p->macros[i].body);
  free(p->macros);
}

/* Parse text (owned from now on) as the top-level file name. The parser state (tens of KiB)
 * is on the heap, not on the caller's stack. */
static int
parse_top(const char *name, char *text, size_t len, const sdr_anim_t *anim, sdr_scene_t *out,
          char *err, size_t errlen)
{
  sdr_parser_t *p = calloc(1, sizeof *p);
  sdr_anim_t still;
  int rc = 0;
  sdr_scene_init(out);
  if (anim == NULL) {
    sdr_anim_init(&still);
    anim = &still;
  }
  if (p == NULL || sdr_sym_init(p) != 0) {
    free(p);
    free(text);
    if (err && errlen)
      snprintf(err, errlen, "%s:1:1: error: out of memory", name);
    return -1;
  }
  p->scene = out;
  p->err = err;
  p->errlen = err ? errlen : 0;
  if (p->errlen)
    err[0] = '\0';
  if (sdr_push_file(p, name, text, len) != 0) {
    if (p->errlen)
      snprintf(err, errlen, "%s:1:1: error: out of memory", name);
    parser_free(p);
    free(p);
    return -1;
  }
  p->tok_file = p->files[0].name;
  sdr_define_clock(p, anim);
  sdr_parse_scene(p);
  if (!p->failed && sdr_emit_scene(p) != 0) {
    if (p->errlen)
      snprintf(err, errlen, "%s:1:1: error: out of memory", name);
    p->failed = 1;
  }
  sdr_check_media_numbers(p);
  if (!p->failed)
    sdr_emit_containers(p);
  if (!p->failed) {
    out->path = sdr_dup_str(name);
    if (out->path == NULL) {
      if (p->errlen)
        snprintf(err, errlen, "%s:1:1: error: out of memory", name);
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

int
sdr_scene_load(const char *path, sdr_scene_t *out, char *err, size_t errlen)
{
  return sdr_scene_load_anim(path, NULL, out, err, errlen);
}

int
sdr_scene_parse(const char *name, const char *text, size_t len, sdr_scene_t *out, char *err,
                size_t errlen)
{
  return sdr_scene_parse_anim(name, text, len, NULL, out, err, errlen);
}

int
sdr_scene_load_anim(const char *path, const sdr_anim_t *anim, sdr_scene_t *out, char *err,
                    size_t errlen)
{
  char *text = NULL, why[512];
  size_t len = 0;
  if (sdr_read_file(path, &text, &len, why, sizeof why) != 0) {
    sdr_scene_init(out);
    if (err && errlen)
      snprintf(err, errlen, "%s:1:1: error: %s", path, why);
    return -1;
  }
  return parse_top(path, text, len, anim, out, err, errlen);
}

int
sdr_scene_parse_anim(const char *name, const char *text, size_t len, const sdr_anim_t *anim,
                     sdr_scene_t *out, char *err, size_t errlen)
{
  char *copy;
  if (len > (size_t)MAX_FILE_SIZE) {
    sdr_scene_init(out);
    if (err && errlen)
      snprintf(err, errlen, "%s:1:1: error: '%s' is too large (max 16 MiB)", name, name);
    return -1;
  }
  copy = malloc(len + 1);
  if (copy == NULL) {
    sdr_scene_init(out);
    if (err && errlen)
      snprintf(err, errlen, "%s:1:1: error: out of memory", name);
    return -1;
  }
  if (len)
    memcpy(copy, text, len);
  return parse_top(name, copy, len, anim, out, err, errlen);
}
