/* lexer.c: the .sds tokenizer (see lexer.h). */
#include "lexer.h"

#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define X_NAME(name, text) text,
static const char *const keyword_names[] = {SDR_KEYWORDS(X_NAME)};
static const char *const directive_names[] = {SDR_DIRECTIVES(X_NAME)};
#undef X_NAME
#define N_KEYWORDS (sizeof keyword_names / sizeof keyword_names[0])
#define N_DIRECTIVES (sizeof directive_names / sizeof directive_names[0])

void
sdr_lexer_init(sdr_lexer_t *lx, const char *src, size_t len)
{
  lx->src = src;
  lx->len = len;
  lx->pos = 0;
  lx->line = 1;
  lx->col = 1;
  lx->msg[0] = '\0';
}

/* Compare a counted spelling with a NUL-terminated name, strcmp-style. */
static int
cmp_counted(const char *s, size_t n, const char *name)
{
  size_t i;
  for (i = 0; i < n && name[i]; i++)
    if ((unsigned char)s[i] != (unsigned char)name[i])
      return (unsigned char)s[i] < (unsigned char)name[i] ? -1 : 1;
  if (i < n)
    return 1;
  return name[i] ? -1 : 0;
}

static int
bisect(const char *const *names, size_t count, const char *s, size_t n)
{
  size_t lo = 0, hi = count;
  while (lo < hi) {
    size_t mid = lo + (hi - lo) / 2;
    int c = cmp_counted(s, n, names[mid]);
    if (c == 0)
      return (int)mid;
    if (c < 0)
      hi = mid;
    else
      lo = mid + 1;
  }
  return -1;
}

int
sdr_keyword_lookup(const char *s, size_t n)
{
  int i = bisect(keyword_names, N_KEYWORDS, s, n);
  return i < 0 ? SDR_TOK_IDENT : SDR_KW_FIRST_ + 1 + i;
}

int
sdr_directive_lookup(const char *s, size_t n)
{
  int i = bisect(directive_names, N_DIRECTIVES, s, n);
  return i < 0 ? SDR_TOK_ERROR : SDR_DIR_FIRST_ + 1 + i;
}

const char *
sdr_token_kind_name(int kind)
{
  static const char *const hashed[] = {
#define X_HASH(name, text) "#" text,
      SDR_DIRECTIVES(X_HASH)
#undef X_HASH
  };
  if (kind > SDR_KW_FIRST_ && kind < SDR_TOK_LIMIT_)
    return keyword_names[kind - SDR_KW_FIRST_ - 1];
  if (kind > SDR_DIR_FIRST_ && kind < SDR_KW_FIRST_)
    return hashed[kind - SDR_DIR_FIRST_ - 1];
  switch (kind) {
  case SDR_TOK_EOF: return "end of file";
  case SDR_TOK_NUMBER: return "number";
  case SDR_TOK_STRING: return "string";
  case SDR_TOK_IDENT: return "identifier";
  case SDR_TOK_LE: return "<=";
  case SDR_TOK_GE: return ">=";
  case SDR_TOK_NE: return "!=";
  default: return "?";
  }
}

static int
peek_at(const sdr_lexer_t *lx, size_t ahead)
{
  return lx->pos + ahead < lx->len ? (unsigned char)lx->src[lx->pos + ahead] : -1;
}

static void
advance(sdr_lexer_t *lx)
{
  if (lx->pos >= lx->len)
    return;
  if (lx->src[lx->pos] == '\n') {
    lx->line++;
    lx->col = 1;
  } else {
    lx->col++;
  }
  lx->pos++;
}

static int
fail(sdr_lexer_t *lx, const char *msg)
{
  snprintf(lx->msg, sizeof lx->msg, "%s", msg);
  return SDR_TOK_ERROR;
}

static int
is_ident_start(int c)
{
  return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || c == '_';
}

static int
is_digit(int c)
{
  return c >= '0' && c <= '9';
}

/* Skip blanks and comments. Block comments nest, as in POV-Ray 3.7. Returns 0, or
 * SDR_TOK_ERROR for an unclosed block comment (t points at its opening). */
static int
skip_space(sdr_lexer_t *lx, sdr_token_t *t)
{
  for (;;) {
    int c = peek_at(lx, 0);
    if (c == ' ' || c == '\t' || c == '\n' || c == '\r' || c == '\f' || c == '\v') {
      advance(lx);
    } else if (c == '/' && peek_at(lx, 1) == '/') {
      while (lx->pos < lx->len && lx->src[lx->pos] != '\n')
        advance(lx);
    } else if (c == '/' && peek_at(lx, 1) == '*') {
      int depth = 0;
      t->line = lx->line;
      t->col = lx->col;
      t->pos = lx->pos;
      do {
        if (lx->pos >= lx->len) {
          snprintf(lx->msg, sizeof lx->msg, "missing '*/' to close the comment opened at line %d",
                   t->line);
          strcpy(t->text, "/*");
          return SDR_TOK_ERROR;
        }
        if (peek_at(lx, 0) == '/' && peek_at(lx, 1) == '*') {
          depth++;
          advance(lx);
        } else if (peek_at(lx, 0) == '*' && peek_at(lx, 1) == '/') {
          depth--;
          advance(lx);
        }
        advance(lx);
      } while (depth > 0);
    } else {
      return 0;
    }
  }
}

/* number -> digits ['.' digits] [('e'|'E') ['+'|'-'] digits] | '.' digits [...] */
static int
lex_number(sdr_lexer_t *lx, sdr_token_t *t)
{
  size_t start = lx->pos, n;
  char *end;
  while (is_digit(peek_at(lx, 0)))
    advance(lx);
  if (peek_at(lx, 0) == '.') {
    advance(lx);
    while (is_digit(peek_at(lx, 0)))
      advance(lx);
  }
  if (peek_at(lx, 0) == 'e' || peek_at(lx, 0) == 'E') {
    advance(lx);
    if (peek_at(lx, 0) == '+' || peek_at(lx, 0) == '-')
      advance(lx);
    if (!is_digit(peek_at(lx, 0))) {
      n = lx->pos - start;
      memcpy(t->text, lx->src + start, n);
      t->text[n] = '\0';
      return fail(lx, "malformed number");
    }
    while (is_digit(peek_at(lx, 0)))
      advance(lx);
  }
  /* a letter glued to a number (`2x`, `1.5.3`) is a typo, not two tokens */
  if (is_ident_start(peek_at(lx, 0)) || peek_at(lx, 0) == '.' || is_digit(peek_at(lx, 0))) {
    while (is_ident_start(peek_at(lx, 0)) || is_digit(peek_at(lx, 0)) || peek_at(lx, 0) == '.')
      advance(lx);
    n = lx->pos - start;
    if (n > 40)
      n = 40;
    memcpy(t->text, lx->src + start, n);
    t->text[n] = '\0';
    return fail(lx, "malformed number");
  }
  n = lx->pos - start;
  if (n > 64) {
    memcpy(t->text, lx->src + start, 40);
    t->text[40] = '\0';
    return fail(lx, "number too long");
  }
  memcpy(t->text, lx->src + start, n);
  t->text[n] = '\0';
  errno = 0;
  t->num = strtod(t->text, &end);
  if (*end != '\0' || (n == 1 && t->text[0] == '.'))
    return fail(lx, "malformed number");
  if (errno == ERANGE && fabs(t->num) > 1.0)
    return fail(lx, "number out of range");
  if (errno == ERANGE)
    t->num = 0.0; /* underflow: as good as zero */
  return t->kind = SDR_TOK_NUMBER;
}

/* string -> '"' { char | '\"' | '\\' } '"' on one line */
static int
lex_string(sdr_lexer_t *lx, sdr_token_t *t)
{
  size_t n = 0;
  advance(lx); /* the opening quote */
  for (;;) {
    int c = peek_at(lx, 0);
    if (c < 0 || c == '\n') {
      strcpy(t->text, "\"");
      return fail(lx, "missing '\"' to close the string");
    }
    if (c == '"')
      break;
    if (c == 0) {
      /* a C string would end here: a file name would be cut short without a word */
      strcpy(t->text, "\"");
      return fail(lx, "NUL byte in a string");
    }
    if (c == '\\' && (peek_at(lx, 1) == '"' || peek_at(lx, 1) == '\\')) {
      advance(lx);
      c = peek_at(lx, 0);
    }
    if (n == SDR_LEX_MAX_STRING) {
      strcpy(t->text, "\"");
      return fail(lx, "string too long (max 1023 characters)");
    }
    t->text[n++] = (char)c;
    advance(lx);
  }
  advance(lx);
  t->text[n] = '\0';
  return t->kind = SDR_TOK_STRING;
}

int
sdr_lexer_next(sdr_lexer_t *lx, sdr_token_t *t)
{
  int c;
  t->num = 0.0;
  t->text[0] = '\0';
  if (skip_space(lx, t) != 0)
    return t->kind = SDR_TOK_ERROR;
  t->line = lx->line;
  t->col = lx->col;
  t->pos = lx->pos;
  c = peek_at(lx, 0);
  if (c < 0) {
    strcpy(t->text, "end of file");
    return t->kind = SDR_TOK_EOF;
  }
  if (is_digit(c) || (c == '.' && is_digit(peek_at(lx, 1)))) {
    if (lex_number(lx, t) == SDR_TOK_ERROR)
      return t->kind = SDR_TOK_ERROR;
    return t->kind;
  }
  if (c == '"') {
    if (lex_string(lx, t) == SDR_TOK_ERROR)
      return t->kind = SDR_TOK_ERROR;
    return t->kind;
  }
  if (is_ident_start(c) || c == '#') {
    size_t start = lx->pos, n;
    int hash = c == '#';
    if (hash) {
      advance(lx);
      while (peek_at(lx, 0) == ' ' || peek_at(lx, 0) == '\t')
        advance(lx);
      if (!is_ident_start(peek_at(lx, 0))) {
        strcpy(t->text, "#");
        return t->kind = fail(lx, "'#' must be followed by a directive name");
      }
      start = lx->pos;
    }
    while (is_ident_start(peek_at(lx, 0)) || is_digit(peek_at(lx, 0)))
      advance(lx);
    n = lx->pos - start;
    if (n > SDR_LEX_MAX_IDENT) {
      memcpy(t->text, lx->src + start, 36); /* messages show 40 characters at most */
      strcpy(t->text + 36, "...");
      return t->kind = fail(lx, "identifier too long (max 63 characters)");
    }
    t->text[0] = '#';
    memcpy(t->text + hash, lx->src + start, n);
    t->text[n + hash] = '\0';
    if (hash) {
      t->kind = sdr_directive_lookup(lx->src + start, n);
      if (t->kind == SDR_TOK_ERROR)
        fail(lx, "unknown directive");
      return t->kind;
    }
    return t->kind = sdr_keyword_lookup(t->text, n);
  }
  advance(lx);
  t->text[0] = (char)c;
  t->text[1] = '\0';
  if ((c == '<' || c == '>' || c == '!') && peek_at(lx, 0) == '=') {
    advance(lx);
    t->text[1] = '=';
    t->text[2] = '\0';
    return t->kind = c == '<' ? SDR_TOK_LE : c == '>' ? SDR_TOK_GE : SDR_TOK_NE;
  }
  if (c != 0 && strchr("{}<>()[],;=+-*/?:!&|.", c) != NULL)
    return t->kind = c;
  if (c >= 0x20 && c < 0x7f)
    snprintf(t->text, sizeof t->text, "%c", c);
  else
    snprintf(t->text, sizeof t->text, "\\x%02x", (unsigned)c);
  return t->kind = fail(lx, "invalid character");
}
