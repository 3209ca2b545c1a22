/* parse_pre.c: the scene language's preprocessor: files and tokens (the lazy lookahead that
 * runs directives as the parser reaches them), symbols, the directives (#declare, #local,
 * #include, #if, #while, #for, #macro, #undef, #version) and the animation clock.
 */
/* realpath() is XSI, beyond the POSIX level the build asks for */
#define _XOPEN_SOURCE 700

#include "parse_impl.h"

#include <errno.h>
#include <limits.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "fileio.h"

static const char *
frame_name(frame_kind_t k)
{
  return k == FRAME_WHILE ? "#while" : k == FRAME_FOR ? "#for" : "#if";
}

/* ---- files and tokens ------------------------------------------------------------------- */

/* Read a whole file, refusing more than MAX_FILE_SIZE bytes. The descriptor is checked before
 * anything is read: a regular file (its size bounded before reading), or a pipe or FIFO (as
 * `sdray <(gen)` gives; bounded while reading); a device or directory is refused, and a FIFO
 * without a writer does not block the open. Returns 0, or -1 with a reason. */
int
sdr_read_file(const char *path, char **text, size_t *len, char *why, size_t whylen)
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

static const char *
keep_name(sdr_parser_t *p, const char *name)
{
  char *d;
  if (sdr_grow(p, (void **)&p->names, &p->capnames, p->nnames + 1, sizeof *p->names) != 0)
    return NULL;
  d = sdr_dup_str(name);
  if (d == NULL)
    return NULL;
  p->names[p->nnames++] = d;
  return d;
}

/* Push a source buffer (text owned from now on). */
int
sdr_push_file(sdr_parser_t *p, const char *name, char *text, size_t len)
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
static void
drop_locals(sdr_parser_t *p, int depth)
{
  long i = p->depth_head[depth];
  while (i >= 0) {
    long next = p->syms[i].dnext;
    sym_remove(p, i);
    i = next;
  }
  p->depth_head[depth] = -1;
}

void
sdr_pop_file(sdr_parser_t *p)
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

/* Fetch the next raw token of the innermost file into *t (directives included). Lexical errors
 * are reported here. */
static int
raw_next(sdr_parser_t *p, sdr_token_t *t)
{
  src_file_t *f = &p->files[p->nfiles - 1];
  int k = sdr_lexer_next(&f->lx, t);
  p->tok_file = f->name;
  if (k == SDR_TOK_ERROR) {
    loc_t l;
    sdr_loc_of(t, f->name, &l);
    sdr_perr(p, &l, "%s", f->lx.msg);
    t->kind = SDR_TOK_EOF;
    t->text[0] = '\0';
  }
  return t->kind;
}

/* The lookahead token, fetched if needed. Handles directives and the ends of included files.
 * After an error it is always end of file. */
const sdr_token_t *
sdr_peek(sdr_parser_t *p)
{
  while (!p->has_tok) {
    int k;
    if (p->failed) {
      p->tok.kind = SDR_TOK_EOF;
      p->tok.text[0] = '\0';
      if (p->tok_file == NULL)
        p->tok_file = p->files[0].name;
      p->has_tok = 1;
      break;
    }
    k = raw_next(p, &p->tok);
    if (p->failed)
      continue;
    if (p->drop_semicolon) {
      p->drop_semicolon = 0;
      if (k == ';')
        continue;
    }
    if (k == SDR_TOK_EOF) {
      int depth = p->nfiles - 1;
      if (p->nframes > 0 && p->frames[p->nframes - 1].file == depth) {
        loc_t l;
        const frame_t *fr = &p->frames[p->nframes - 1];
        sdr_loc_of(&p->tok, p->tok_file, &l);
        sdr_perr(p, &l, "missing '#end' to close '%s' opened at line %d", frame_name(fr->kind),
                 fr->line);
        continue;
      }
      if (depth > 0) {
        sdr_pop_file(p);
        continue;
      }
      p->has_tok = 1;
    } else if (k > SDR_DIR_FIRST_ && k < SDR_KW_FIRST_) {
      sdr_token_t d = p->tok;
      handle_directive(p, &d, p->tok_file);
    } else if (k == SDR_TOK_IDENT && !p->no_expand && sdr_sym_find(p, p->tok.text) &&
               sdr_sym_find(p, p->tok.text)->val.type == VT_MACRO) {
      sdr_token_t d = p->tok;
      invoke_macro(p, sdr_sym_find(p, p->tok.text)->val.obj, &d);
    } else {
      p->has_tok = 1;
    }
  }
  return &p->tok;
}

void
sdr_consume(sdr_parser_t *p)
{
  sdr_peek(p);
  if (p->tok.kind != SDR_TOK_EOF)
    p->has_tok = 0;
}

int
sdr_accept(sdr_parser_t *p, int kind)
{
  if (sdr_peek(p)->kind != kind)
    return 0;
  sdr_consume(p);
  return 1;
}

static const char *
kind_spelling(int kind, char buf[2])
{
  if (kind < 256) {
    buf[0] = (char)kind;
    buf[1] = '\0';
    return buf;
  }
  return sdr_token_kind_name(kind);
}

int
sdr_expect(sdr_parser_t *p, int kind)
{
  char b[2];
  if (sdr_accept(p, kind))
    return 1;
  sdr_perr_here(p, "expected '%s'", kind_spelling(kind, b));
  return 0;
}

/* Open a block or bracket: the token that opens it has been consumed at location at. */
int
sdr_open_block(sdr_parser_t *p, char closer, const char *what, const loc_t *at)
{
  if (p->nopen >= MAX_NESTING) {
    sdr_perr(p, at, "blocks nested too deeply (max %d)", MAX_NESTING);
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
int
sdr_begin_block(sdr_parser_t *p, const char *what, const loc_t *kw)
{
  if (!sdr_expect(p, '{'))
    return 0;
  return sdr_open_block(p, '}', what, kw);
}

/* Consume the closer if it is next and pop the block; returns 1 when the block ended. At end of
 * file it reports the unclosed block (via perr_here) and also returns 1. */
int
sdr_end_block(sdr_parser_t *p)
{
  char closer = p->open[p->nopen - 1].closer;
  if (sdr_accept(p, (unsigned char)closer)) {
    p->nopen--;
    return 1;
  }
  if (sdr_peek(p)->kind == SDR_TOK_EOF) {
    sdr_perr_here(p, "%s", ""); /* at end of file perr_here names the open block */
    return 1;
  }
  return 0;
}

/* ---- symbols ---------------------------------------------------------------------------- */

/* Symbols live in a hash table (FNV-1a of the name), so that a scene with very many names
 * stays linear. A name may exist once per depth; the deepest visible one wins. */
static unsigned long
sym_hash(const sdr_parser_t *p, const char *name)
{
  unsigned long h = 2166136261ul;
  for (; *name; name++)
    h = ((h ^ (unsigned char)*name) * 16777619ul) & 0xfffffffful;
  return h & (p->sym_nb - 1);
}

/* (Re)build the hash heads with nb buckets, relinking every symbol in use. Returns 0 or -1. */
static int
sym_rehash(sdr_parser_t *p, size_t nb)
{
  long *heads = malloc(nb * sizeof *heads);
  size_t i;
  if (heads == NULL)
    return -1;
  for (i = 0; i < nb; i++)
    heads[i] = -1;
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

int
sdr_sym_init(sdr_parser_t *p)
{
  int i;
  for (i = 0; i <= MAX_INCLUDE_DEPTH; i++)
    p->depth_head[i] = -1;
  p->sym_free = -1;
  return sym_rehash(p, SYM_BUCKETS_MIN);
}

symbol_t *
sdr_sym_find(sdr_parser_t *p, const char *name)
{
  symbol_t *best = NULL;
  long i;
  for (i = p->sym_head[sym_hash(p, name)]; i >= 0; i = p->syms[i].next)
    if (strcmp(p->syms[i].name, name) == 0 && (best == NULL || p->syms[i].depth > best->depth))
      best = &p->syms[i];
  return best;
}

static void
sym_set(sdr_parser_t *p, const char *name, int depth, const value_t *v)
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
      sdr_perr_here(p, "out of memory");
      return;
    }
    h = sym_hash(p, name);
  }
  p->sym_used++;
  if (p->sym_free >= 0) {
    i = p->sym_free;
    p->sym_free = p->syms[i].next;
  } else {
    if (sdr_grow(p, (void **)&p->syms, &p->capsyms, p->nsyms + 1, sizeof *p->syms) != 0)
      return;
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
static void
sym_remove(sdr_parser_t *p, long idx)
{
  long *link = &p->sym_head[sym_hash(p, p->syms[idx].name)];
  while (*link >= 0 && *link != idx)
    link = &p->syms[*link].next;
  if (*link == idx)
    *link = p->syms[idx].next;
  p->syms[idx].name[0] = '\0';
  p->syms[idx].next = p->sym_free;
  p->sym_free = idx;
  p->sym_used--;
}

/* ---- directives ------------------------------------------------------------------------- */

/* condition -> '(' expr ')'   (the ')' is consumed without looking further, so that a
 * directive right after it is not run before the #if or #while has decided) */
static int clock_name_refused(sdr_parser_t *p, const char *name);

static int
parse_condition(sdr_parser_t *p, const char *what)
{
  loc_t at = sdr_here(p);
  value_t v;
  int saved = p->rel_ok;
  if (sdr_peek(p)->kind != '(') {
    sdr_perr_here(p, "expected '(' after '%s'", what);
    return 0;
  }
  sdr_consume(p);
  p->rel_ok = 1;
  sdr_parse_expr(p, &v);
  p->rel_ok = saved;
  if (p->failed || !sdr_expect(p, ')') || !sdr_check_float(p, &v, &at))
    return 0;
  return sdr_truth(v.v[0]);
}

/* Skip raw tokens up to the #end (or, with to_else, an #else / #elseif) that matches an
 * #if or #while at line `line`; returns the directive that stopped it. */
static int
skip_block(sdr_parser_t *p, int to_else, const char *what, int line)
{
  int depth = 0;
  sdr_token_t t;
  for (;;) {
    int k = raw_next(p, &t);
    if (p->failed)
      return SDR_TOK_EOF;
    if (k == SDR_TOK_EOF) {
      loc_t l;
      sdr_loc_of(&t, p->tok_file, &l);
      sdr_perr(p, &l, "missing '#end' to close '%s' opened at line %d", what, line);
      return SDR_TOK_EOF;
    }
    if (k == SDR_DIR_IF || k == SDR_DIR_IFDEF || k == SDR_DIR_IFNDEF || k == SDR_DIR_WHILE ||
        k == SDR_DIR_FOR || k == SDR_DIR_MACRO) {
      depth++;
    } else if (k == SDR_DIR_END) {
      p->skip_end = t.pos;
      if (depth == 0)
        return k;
      depth--;
    } else if ((k == SDR_DIR_ELSE || k == SDR_DIR_ELSEIF) && depth == 0 && to_else) {
      return k;
    }
  }
}

static int
push_frame(sdr_parser_t *p, frame_kind_t kind, const sdr_token_t *d)
{
  frame_t *f;
  if (p->nframes >= MAX_NESTING) {
    loc_t l;
    sdr_loc_of(d, p->tok_file, &l);
    sdr_perr(p, &l, "'#if', '#while' and '#for' nested too deeply (max %d)", MAX_NESTING);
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
static void
directive_if(sdr_parser_t *p, const sdr_token_t *d)
{
  int taken;
  if (d->kind == SDR_DIR_IF) {
    taken = parse_condition(p, "#if");
  } else {
    if (sdr_peek(p)->kind != '(') {
      sdr_perr_here(p, "expected '(' after '%s'", sdr_token_kind_name(d->kind));
      return;
    }
    sdr_consume(p);
    p->no_expand++;
    if (sdr_peek(p)->kind != SDR_TOK_IDENT) {
      p->no_expand--;
      sdr_perr_here(p, "expected an identifier");
      return;
    }
    p->no_expand--;
    taken = sdr_sym_find(p, sdr_peek(p)->text) != NULL;
    if (d->kind == SDR_DIR_IFNDEF)
      taken = !taken;
    sdr_consume(p);
    if (!sdr_expect(p, ')'))
      return;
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
  if (!p->failed)
    push_frame(p, FRAME_IF, d);
}

/* while -> '#while' condition ... '#end' */
static void
directive_while(sdr_parser_t *p, const sdr_token_t *d)
{
  const sdr_lexer_t *lx = &p->files[p->nfiles - 1].lx;
  size_t pos = lx->pos;
  int lline = lx->line, lcol = lx->col;
  if (!parse_condition(p, "#while")) {
    if (!p->failed)
      skip_block(p, 0, "#while", d->line);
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
static int
for_continues(double v, double end, double step)
{
  double slack = 1e-9 * fabs(step);
  return step > 0 ? v <= end + slack : v >= end - slack;
}

/* for -> '#for' '(' IDENT ',' expr ',' expr [',' expr] ')' ... '#end'   (POV-Ray 3.7: the
 * variable runs from the start to the end inclusive, by the step, default 1) */
static void
directive_for(sdr_parser_t *p, const sdr_token_t *d)
{
  char name[SDR_LEX_MAX_IDENT + 1];
  double start, end = 0.0, step = 1.0;
  int saved = p->rel_ok;
  value_t v;
  if (sdr_peek(p)->kind != '(') {
    sdr_perr_here(p, "expected '(' after '%s'", "#for");
    return;
  }
  sdr_consume(p);
  p->no_expand++;
  if (sdr_peek(p)->kind != SDR_TOK_IDENT) {
    p->no_expand--;
    sdr_perr_here(p, "expected an identifier");
    return;
  }
  p->no_expand--;
  if (clock_name_refused(p, sdr_peek(p)->text))
    return;
  strcpy(name, sdr_peek(p)->text);
  sdr_consume(p);
  if (!sdr_expect(p, ','))
    return;
  p->rel_ok = 1;
  start = sdr_parse_float(p);
  if (!p->failed && sdr_expect(p, ','))
    end = sdr_parse_float(p);
  if (!p->failed && sdr_accept(p, ',')) {
    loc_t at = sdr_here(p);
    step = sdr_parse_float(p);
    if (!p->failed && step == 0.0)
      sdr_perr(p, &at, "the '#for' step must not be 0");
  }
  p->rel_ok = saved;
  if (p->failed || !sdr_expect(p, ')'))
    return;
  sdr_set_float(&v, start);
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

static void
directive_end(sdr_parser_t *p, const sdr_token_t *d, int kind)
{
  frame_t *f = p->nframes > 0 ? &p->frames[p->nframes - 1] : NULL;
  loc_t l;
  sdr_loc_of(d, p->tok_file, &l);
  if (f == NULL || f->file != p->nfiles - 1 || (kind != SDR_DIR_END && f->kind != FRAME_IF)) {
    if (kind == SDR_DIR_END)
      sdr_perr(p, &l, "'#end' without '#if', '#while' or '#for'");
    else
      sdr_perr(p, &l, "'%s' without '#if'", sdr_token_kind_name(kind));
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
      sdr_perr(p, &l, "'%s' loop ran more than %ld times", frame_name(f->kind),
               MAX_WHILE_ITERATIONS);
      return;
    }
    if (++p->total_iterations > MAX_TOTAL_ITERATIONS) {
      sdr_perr(p, &l, "loops ran more than %ld times in all", MAX_TOTAL_ITERATIONS);
      return;
    }
    if (f->kind == FRAME_FOR) {
      symbol_t *var = sdr_sym_find(p, f->var);
      if (var == NULL || var->val.type != VT_FLOAT) {
        sdr_perr(p, &l, "the '#for' variable '%s' is no longer a float", f->var);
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
    if (parse_condition(p, "#while"))
      return; /* go round again */
    lx->pos = end_pos;
    lx->line = end_line;
    lx->col = end_col;
    p->nframes--;
  }
}

/* ---- the animation clock ---------------------------------------------------------------- */

/* POV-Ray's animation identifiers, predefined (read-only) floats. */
static const char *const clock_names[] = {"clock",         "clock_delta",   "clock_on",
                                          "frame_number",  "initial_clock", "final_clock",
                                          "initial_frame", "final_frame"};
#define N_CLOCK_NAMES (sizeof clock_names / sizeof clock_names[0])

void
sdr_anim_init(sdr_anim_t *a)
{
  memset(a, 0, sizeof *a);
}

void
sdr_define_clock(sdr_parser_t *p, const sdr_anim_t *a)
{
  const double vals[N_CLOCK_NAMES] = {a->clock,         a->clock_delta,   a->clock_on ? 1.0 : 0.0,
                                      a->frame_number,  a->initial_clock, a->final_clock,
                                      a->initial_frame, a->final_frame};
  size_t i;
  for (i = 0; i < N_CLOCK_NAMES; i++) {
    value_t v;
    sdr_set_float(&v, vals[i]);
    sym_set(p, clock_names[i], 0, &v);
  }
}

/* The clock's names cannot be declared, undefined or used as loop variables (as in POV-Ray,
 * where they are keywords): 1 (and an error) when name is one. */
static int
clock_name_refused(sdr_parser_t *p, const char *name)
{
  size_t i;
  for (i = 0; i < N_CLOCK_NAMES; i++)
    if (strcmp(name, clock_names[i]) == 0) {
      sdr_perr_here(p, "'%s' is set by the animation (--clock, --frames) and cannot be changed",
                    name);
      return 1;
    }
  return 0;
}

/* declare -> ('#declare' | '#local') IDENT '=' (expr ';' | object [';'] | pigment [';']
 *            | finish [';']) */
static void
directive_declare(sdr_parser_t *p, int local)
{
  char name[SDR_LEX_MAX_IDENT + 1];
  value_t v;
  int depth = local ? p->nfiles - 1 : 0, k;
  p->no_expand++; /* the name may be a macro's: it is being redefined, not called */
  if (sdr_peek(p)->kind != SDR_TOK_IDENT) {
    p->no_expand--;
    sdr_perr_here(p, "expected an identifier");
    return;
  }
  if (clock_name_refused(p, sdr_peek(p)->text))
    return;
  strcpy(name, sdr_peek(p)->text);
  sdr_consume(p);
  p->no_expand--;
  if (!sdr_expect(p, '='))
    return;
  k = sdr_peek(p)->kind;
  memset(&v, 0, sizeof v);
  if (k == SDR_KW_DENSITY) {
    loc_t kw = sdr_here(p);
    dens_read_t dr;
    sdr_consume(p);
    sdr_parse_density_block(p, &dr, &kw);
    if (p->failed)
      return;
    if (dr.has_appnote) {
      sdr_perr(p, &dr.appnote_at,
               "a declared density is POV-Ray's: this keyword belongs to sdray's "
               "AppNote shader");
      return;
    }
    sdr_density_as_pov(p, &dr);
    v.type = VT_DENSITY;
    v.obj = dr.idx;
  } else if (k == SDR_KW_MEDIA) {
    loc_t kw = sdr_here(p);
    size_t mi = 0;
    int r = sdr_parse_media(p, &mi);
    if (r < 0)
      return;
    if (r == 0) {
      sdr_perr(p, &kw,
               "a declared media must be POV-Ray media (the AppNote shader's media goes "
               "directly in its box)");
      return;
    }
    v.type = VT_MEDIA;
    v.obj = mi;
  } else if (sdr_is_object_keyword(k)) {
    v.type = VT_OBJECT;
    v.obj = sdr_parse_object(p, 0);
  } else if (k == SDR_KW_PIGMENT) {
    v.type = VT_PIGMENT;
    v.n = 5;
    sdr_parse_pigment_block(p, v.v);
  } else if (k == SDR_KW_FINISH) {
    v.type = VT_FINISH;
    v.n = 2;
    sdr_parse_finish_block(p, v.v);
  } else {
    sdr_parse_expr(p, &v);
    if (p->failed)
      return;
    if (v.type == VT_FLOAT || v.type == VT_VECTOR || v.type == VT_COLOR) {
      /* the value is stored before the ';' is read: reading past it may run a directive */
      sym_set(p, name, depth, &v);
      if (sdr_peek(p)->kind != ';')
        sdr_perr_here(p, "expected ';' after the value of '%s'", name);
      sdr_consume(p);
      return;
    }
  }
  if (p->failed)
    return;
  sym_set(p, name, depth, &v);
  /* An optional ';' may follow. Looking for it here would run the directive after it inside
   * this one (and a long run of declarations would nest deeper and deeper), so the token
   * fetch drops it instead. */
  p->drop_semicolon = 1;
}

/* include -> '#include' STRING   (relative to the including file) */
static void
directive_include(sdr_parser_t *p)
{
  loc_t at = sdr_here(p);
  char path[4096 + SDR_LEX_MAX_STRING + 2], why[512];
  const char *base = p->files[p->nfiles - 1].name, *slash;
  char *text = NULL, *real;
  size_t len = 0;
  int i;
  if (sdr_peek(p)->kind != SDR_TOK_STRING) {
    sdr_perr_here(p, "expected a file name string after '#include'");
    return;
  }
  slash = strrchr(base, '/');
  if (p->tok.text[0] != '/' && slash != NULL && (size_t)(slash - base) < 4096)
    snprintf(path, sizeof path, "%.*s/%s", (int)(slash - base), base, p->tok.text);
  else
    snprintf(path, sizeof path, "%s", p->tok.text);
  if (p->nfiles > MAX_INCLUDE_DEPTH) {
    sdr_perr(p, &at, "#include nested too deeply (max %d)", MAX_INCLUDE_DEPTH);
    return;
  }
  if (++p->includes > MAX_INCLUDES) {
    sdr_perr(p, &at, "more than %ld #include directives in all", MAX_INCLUDES);
    return;
  }
  real = realpath(path, NULL);
  for (i = 0; real != NULL && i < p->nfiles; i++)
    if (p->files[i].real != NULL && strcmp(p->files[i].real, real) == 0) {
      free(real);
      sdr_perr(p, &at, "#include cycle: '%s' is already being read", path);
      return;
    }
  free(real);
  if (sdr_read_file(path, &text, &len, why, sizeof why) != 0) {
    sdr_perr(p, &at, "%s", why);
    return;
  }
  sdr_consume(p); /* the name; the next token comes from the new file */
  sdr_push_file(p, path, text, len);
}

/* macro -> '#macro' IDENT '(' [IDENT {',' IDENT}] ')' ... '#end'   (the body is kept as text
 * and read again at each call) */
static void
directive_macro(sdr_parser_t *p, const sdr_token_t *d)
{
  macro_t m;
  const src_file_t *f;
  size_t start, idx;
  value_t v;
  memset(&m, 0, sizeof m);
  p->no_expand++;
  if (sdr_peek(p)->kind != SDR_TOK_IDENT) {
    p->no_expand--;
    sdr_perr_here(p, "expected the macro's name");
    return;
  }
  strcpy(m.name, sdr_peek(p)->text);
  sdr_consume(p);
  if (!sdr_expect(p, '(')) {
    p->no_expand--;
    return;
  }
  while (!p->failed && sdr_peek(p)->kind != ')') {
    if (m.nparams == 16) {
      sdr_perr_here(p, "too many macro parameters (max 16)");
      break;
    }
    if (sdr_peek(p)->kind != SDR_TOK_IDENT) {
      sdr_perr_here(p, "expected a parameter name");
      break;
    }
    strcpy(m.params[m.nparams++], sdr_peek(p)->text);
    sdr_consume(p);
    if (sdr_peek(p)->kind != ')' && !sdr_expect(p, ','))
      break;
  }
  p->no_expand--;
  if (p->failed)
    return;
  /* the ')' is consumed without fetching more: the lexer stands at the body's first character */
  if (!sdr_expect(p, ')'))
    return;
  f = &p->files[p->nfiles - 1];
  start = f->lx.pos;
  m.line = f->lx.line;
  m.col = f->lx.col;
  m.file = f->name;
  if (skip_block(p, 0, "#macro", d->line) != SDR_DIR_END)
    return;
  m.len = p->skip_end - start;
  m.body = malloc(m.len + 1);
  if (!m.body) {
    sdr_perr_here(p, "out of memory");
    return;
  }
  memcpy(m.body, p->files[p->nfiles - 1].text + start, m.len);
  if (sdr_grow(p, (void **)&p->macros, &p->capmacros, p->nmacros + 1, sizeof *p->macros) != 0) {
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
static void
invoke_macro(sdr_parser_t *p, size_t mi, const sdr_token_t *t)
{
  value_t args[16];
  int n = 0, saved = p->rel_ok;
  const macro_t *m = &p->macros[mi];
  loc_t at;
  char *text;
  src_file_t *f;
  sdr_loc_of(t, p->tok_file, &at);
  if (p->nfiles > MAX_INCLUDE_DEPTH) {
    sdr_perr(p, &at, "macro calls and #include nested too deeply (max %d)", MAX_INCLUDE_DEPTH);
    return;
  }
  if (!sdr_expect(p, '('))
    return;
  p->rel_ok = 1;
  while (!p->failed && sdr_peek(p)->kind != ')') {
    const sdr_token_t *a = sdr_peek(p);
    const symbol_t *sy = a->kind == SDR_TOK_IDENT ? sdr_sym_find(p, a->text) : NULL;
    if (n == 16 || n == m->nparams) {
      sdr_perr_here(p, "too many arguments to macro '%s' (it takes %d)", m->name, m->nparams);
      break;
    }
    if (sy && sy->val.type != VT_FLOAT && sy->val.type != VT_VECTOR && sy->val.type != VT_COLOR) {
      args[n++] = sy->val; /* an object, density, media, pigment, finish or macro */
      sdr_consume(p);
    } else {
      sdr_parse_expr(p, &args[n++]);
    }
    if (p->failed || sdr_peek(p)->kind == ')')
      break;
    if (!sdr_expect(p, ','))
      break;
  }
  p->rel_ok = saved;
  if (p->failed)
    return;
  if (n != m->nparams) {
    sdr_perr(p, &at, "macro '%s' takes %d argument%s, not %d", m->name, m->nparams,
             m->nparams == 1 ? "" : "s", n);
    return;
  }
  if (!sdr_expect(p, ')'))
    return; /* nothing fetched after it: the body comes next */
  text = malloc(m->len + 1);
  if (!text) {
    sdr_perr(p, &at, "out of memory");
    return;
  }
  memcpy(text, m->body, m->len);
  if (sdr_push_file(p, m->file, text, m->len) != 0)
    return;
  f = &p->files[p->nfiles - 1];
  free(f->real); /* a macro body is no file of its own: no #include cycle through it */
  f->real = NULL;
  f->lx.line = m->line;
  f->lx.col = m->col;
  {
    int i;
    for (i = 0; i < n; i++)
      sym_set(p, p->macros[mi].params[i], p->nfiles - 1, &args[i]);
  }
}

static void
handle_directive(sdr_parser_t *p, const sdr_token_t *d, const char *file)
{
  loc_t l;
  sdr_loc_of(d, file, &l);
  if (p->dir_depth >= MAX_NESTING) {
    sdr_perr(p, &l, "directives nested too deeply (max %d)", MAX_NESTING);
    return;
  }
  p->dir_depth++;
  switch (d->kind) {
  case SDR_DIR_DECLARE: directive_declare(p, 0); break;
  case SDR_DIR_LOCAL: directive_declare(p, 1); break;
  case SDR_DIR_INCLUDE: directive_include(p); break;
  case SDR_DIR_VERSION:
    /* version -> '#version' float ';'  (accepted; the language has one version) */
    sdr_parse_float(p);
    if (!p->failed && sdr_peek(p)->kind != ';')
      sdr_perr_here(p, "expected ';' after '#version'");
    sdr_consume(p);
    break;
  case SDR_DIR_MACRO: directive_macro(p, d); break;
  case SDR_DIR_UNDEF:
    /* undef -> '#undef' IDENT */
    p->no_expand++;
    sdr_peek(p);
    p->no_expand--;
    if (sdr_peek(p)->kind != SDR_TOK_IDENT) {
      sdr_perr_here(p, "expected an identifier");
    } else if (!clock_name_refused(p, sdr_peek(p)->text)) {
      symbol_t *s = sdr_sym_find(p, sdr_peek(p)->text);
      if (s == NULL) {
        sdr_perr_here(p, "undeclared identifier");
      } else {
        long idx = (long)(s - p->syms), *link = &p->depth_head[s->depth];
        while (*link >= 0 && *link != idx)
          link = &p->syms[*link].dnext;
        if (*link == idx)
          *link = s->dnext;
        sym_remove(p, idx);
        sdr_consume(p);
      }
    }
    break;
  case SDR_DIR_IF:
  case SDR_DIR_IFDEF:
  case SDR_DIR_IFNDEF: directive_if(p, d); break;
  case SDR_DIR_WHILE: directive_while(p, d); break;
  case SDR_DIR_FOR: directive_for(p, d); break;
  default: directive_end(p, d, d->kind); break; /* #else, #elseif, #end */
  }
  p->dir_depth--;
}
