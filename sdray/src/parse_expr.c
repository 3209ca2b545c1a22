/* parse_expr.c: the scene language's values and expressions: floats, vectors and colours, the
 * operators with POV-Ray's precedence and the built-in functions, and the typed readers the
 * statements use (parse_float, parse_vector, parse_rgb, ...).
 */
#include "parse_impl.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

/* ---- values ----------------------------------------------------------------------------- */

/* The type of a value with its article, for messages: "a float", "an object". */
const char *
sdr_type_name(const value_t *v, char buf[32])
{
  switch (v->type) {
  case VT_FLOAT: return "a float";
  case VT_VECTOR:
    if (v->n == 3)
      return "a vector";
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

void
sdr_set_float(value_t *v, double f)
{
  memset(v, 0, sizeof *v);
  v->type = VT_FLOAT;
  v->n = 1;
  v->v[0] = f;
}

static void
set_vec3(value_t *v, double x, double y, double z)
{
  memset(v, 0, sizeof *v);
  v->type = VT_VECTOR;
  v->n = 3;
  v->v[0] = x;
  v->v[1] = y;
  v->v[2] = z;
}

int
sdr_truth(double f)
{
  return fabs(f) >= FALSE_EPSILON;
}

int
sdr_check_float(sdr_parser_t *p, const value_t *v, const loc_t *at)
{
  char b[32];
  if (v->type == VT_FLOAT)
    return 1;
  sdr_perr(p, at, "expected a float, found %s", sdr_type_name(v, b));
  return 0;
}

/* A float, vector or colour can take part in arithmetic; objects and materials cannot. */
static int
check_arith(sdr_parser_t *p, const value_t *v, const loc_t *at)
{
  char b[32];
  if (v->type == VT_FLOAT || v->type == VT_VECTOR || v->type == VT_COLOR)
    return 1;
  sdr_perr(p, at, "%s cannot be used in an expression", sdr_type_name(v, b));
  return 0;
}

static int
check_finite_value(sdr_parser_t *p, const value_t *v, const loc_t *at, const char *what)
{
  int i;
  if (p->noeval)
    return 1;
  for (i = 0; i < v->n; i++)
    if (!isfinite(v->v[i])) {
      if (what)
        sdr_perr(p, at, "result of '%s' is not a finite number", what);
      else
        sdr_perr(p, at, "result is not a finite number");
      return 0;
    }
  return 1;
}

/* Bring a and b to a common shape for a binary operator: a float is promoted to the other
 * side's vector or colour; vectors must have the same size; vectors and colours do not mix. */
static int
unify(sdr_parser_t *p, value_t *a, value_t *b, const loc_t *at)
{
  int i;
  char b1[32], b2[32];
  if (a->type == b->type && a->n == b->n)
    return 1;
  if (a->type == VT_FLOAT) {
    double f = a->v[0];
    *a = *b;
    for (i = 0; i < a->n; i++)
      a->v[i] = f;
    return 1;
  }
  if (b->type == VT_FLOAT) {
    double f = b->v[0];
    *b = *a;
    for (i = 0; i < b->n; i++)
      b->v[i] = f;
    return 1;
  }
  sdr_perr(p, at, "cannot combine %s and %s", sdr_type_name(a, b1), sdr_type_name(b, b2));
  return 0;
}

/* a := a op b, op one of + - * / (component-wise on vectors and colours). */
static void
arith(sdr_parser_t *p, value_t *a, value_t *b, int op, const loc_t *at)
{
  int i;
  if (!check_arith(p, a, at) || !check_arith(p, b, at) || !unify(p, a, b, at))
    return;
  for (i = 0; i < a->n; i++) {
    double x = a->v[i], y = b->v[i];
    switch (op) {
    case '+': a->v[i] = x + y; break;
    case '-': a->v[i] = x - y; break;
    case '*': a->v[i] = x * y; break;
    default:
      if (y == 0.0) {
        if (!p->noeval)
          sdr_perr(p, at, "division by zero");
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

static void parse_sum(sdr_parser_t *p, value_t *out);
static void parse_unary(sdr_parser_t *p, value_t *out);

static int
enter_expr(sdr_parser_t *p)
{
  if (p->expr_depth >= MAX_NESTING) {
    sdr_perr_here(p, "expression nested too deeply (max %d)", MAX_NESTING);
    return 0;
  }
  p->expr_depth++;
  return 1;
}

int
sdr_is_object_keyword(int k)
{
  return k == SDR_KW_BOX || k == SDR_KW_SPHERE || k == SDR_KW_PLANE || k == SDR_KW_CYLINDER ||
         k == SDR_KW_CONE || k == SDR_KW_TORUS || k == SDR_KW_UNION || k == SDR_KW_MERGE ||
         k == SDR_KW_DIFFERENCE || k == SDR_KW_INTERSECTION || k == SDR_KW_OBJECT;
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

static const func_info_t *
find_function(int kw)
{
  size_t i;
  for (i = 0; i < sizeof functions / sizeof functions[0]; i++)
    if (functions[i].kw == kw)
      return &functions[i];
  return NULL;
}

int
sdr_starts_expression(sdr_parser_t *p)
{
  const sdr_token_t *t = sdr_peek(p);
  switch (t->kind) {
  case SDR_TOK_NUMBER:
  case '(':
  case '<':
  case '-':
  case '+':
  case '!':
  case SDR_KW_X:
  case SDR_KW_Y:
  case SDR_KW_Z:
  case SDR_KW_PI:
  case SDR_KW_TRUE:
  case SDR_KW_FALSE:
  case SDR_KW_YES:
  case SDR_KW_NO:
  case SDR_KW_ON:
  case SDR_KW_OFF:
  case SDR_KW_RGB:
  case SDR_KW_RGBF:
  case SDR_KW_RGBT:
  case SDR_KW_RGBFT:
  case SDR_KW_COLOR:
  case SDR_KW_COLOUR: return 1;
  case SDR_TOK_IDENT: return sdr_sym_find(p, t->text) != NULL;
  default: return find_function(t->kind) != NULL;
  }
}

/* Turn an rgb/rgbf/rgbt/rgbft operand into a colour. */
static void
make_color(sdr_parser_t *p, int kw, value_t *v, const loc_t *at)
{
  /* components of the operand by keyword: rgb 3, rgbf/rgbt 4, rgbft 5 */
  int want = kw == SDR_KW_RGB ? 3 : kw == SDR_KW_RGBFT ? 5 : 4;
  double c[5] = {0, 0, 0, 0, 0};
  int i;
  char b[32];
  if (v->type == VT_FLOAT) {
    for (i = 0; i < want; i++)
      c[i] = v->v[0];
  } else if (v->type == VT_VECTOR && v->n == want) {
    for (i = 0; i < want; i++)
      c[i] = v->v[i];
  } else {
    sdr_perr(p, at, "'%s' needs a float or a %d-component vector, found %s",
             sdr_token_kind_name(kw), want, sdr_type_name(v, b));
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
static int
to_color(sdr_parser_t *p, value_t *v, const loc_t *at)
{
  char b[32];
  if (v->type == VT_COLOR)
    return 1;
  if (v->type == VT_FLOAT) {
    make_color(p, SDR_KW_RGB, v, at);
    return !p->failed;
  }
  if (v->type == VT_VECTOR) {
    make_color(p, v->n == 3 ? SDR_KW_RGB : v->n == 4 ? SDR_KW_RGBF : SDR_KW_RGBFT, v, at);
    return !p->failed;
  }
  sdr_perr(p, at, "expected a colour, found %s", sdr_type_name(v, b));
  return 0;
}

static int
to_vec3(sdr_parser_t *p, value_t *v, const loc_t *at)
{
  char b[32];
  if (v->type == VT_FLOAT) {
    set_vec3(v, v->v[0], v->v[0], v->v[0]);
    return 1;
  }
  if (v->type == VT_VECTOR && v->n == 3)
    return 1;
  sdr_perr(p, at, "expected a vector, found %s", sdr_type_name(v, b));
  return 0;
}

static sdr_vec3_t
vec_of(const value_t *v)
{
  sdr_vec3_t r;
  r.x = v->v[0];
  r.y = v->v[1];
  r.z = v->v[2];
  return r;
}

/* call -> FUNCTION '(' expr {',' expr} ')' */
static void
parse_call(sdr_parser_t *p, const func_info_t *fi, value_t *out)
{
  loc_t at = sdr_here(p), argloc[MAX_ARGS];
  const char *name = sdr_token_kind_name(fi->kw);
  value_t a[MAX_ARGS];
  int n = 0, i, saved_rel = p->rel_ok;
  double r = 0.0, x, y;
  sdr_consume(p);
  {
    loc_t l = sdr_here(p);
    if (!sdr_expect(p, '(') || !sdr_open_block(p, ')', "(", &l))
      return;
  }
  p->rel_ok = 1;
  do {
    if (n == MAX_ARGS) {
      sdr_perr_here(p, "too many arguments to '%s' (max %d)", name, MAX_ARGS);
      break;
    }
    argloc[n] = sdr_here(p);
    sdr_parse_expr(p, &a[n]);
    n++;
  } while (!p->failed && sdr_accept(p, ','));
  p->rel_ok = saved_rel;
  if (p->failed || !sdr_end_block(p)) {
    if (!p->failed)
      sdr_perr_here(p, "expected ',' or ')'");
    return;
  }
  if (fi->nargs >= 0 ? n != fi->nargs : n < -fi->nargs) {
    sdr_perr(p, &at, "wrong number of arguments to '%s' (expects %s)", name,
             fi->nargs == 1   ? "1"
             : fi->nargs == 2 ? "2"
                              : "2 or more");
    return;
  }
  for (i = 0; i < n; i++)
    if (fi->vec_args ? !to_vec3(p, &a[i], &argloc[i]) : !sdr_check_float(p, &a[i], &argloc[i]))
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
      if (!p->noeval)
        sdr_perr(p, &at, "division by zero");
      r = 0.0;
    } else {
      r = fmod(x, y);
    }
    break;
  case SDR_KW_VLENGTH: r = sqrt(x * x + a[0].v[1] * a[0].v[1] + a[0].v[2] * a[0].v[2]); break;
  case SDR_KW_VDOT: r = x * a[1].v[0] + a[0].v[1] * a[1].v[1] + a[0].v[2] * a[1].v[2]; break;
  case SDR_KW_VNORMALIZE: {
    double len = sqrt(x * x + a[0].v[1] * a[0].v[1] + a[0].v[2] * a[0].v[2]);
    if (len == 0.0) {
      if (!p->noeval)
        sdr_perr(p, &at, "cannot normalize a zero vector");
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
  sdr_set_float(out, r);
  check_finite_value(p, out, &at, name);
}

/* vector -> '<' expr ',' expr ',' expr [',' expr [',' expr]] '>' */
static void
parse_vector_literal(sdr_parser_t *p, value_t *out)
{
  loc_t at = sdr_here(p), cl;
  int saved_rel = p->rel_ok, n = 0;
  sdr_consume(p);
  if (!sdr_open_block(p, '>', "<", &at))
    return;
  memset(out, 0, sizeof *out);
  out->type = VT_VECTOR;
  p->rel_ok = 0; /* '>' closes the vector here */
  do {
    value_t c;
    cl = sdr_here(p);
    if (n == 5) {
      sdr_perr(p, &cl, "a vector has at most 5 components");
      break;
    }
    sdr_parse_expr(p, &c);
    if (!p->failed && !sdr_check_float(p, &c, &cl))
      break;
    out->v[n++] = c.v[0];
  } while (!p->failed && sdr_accept(p, ','));
  p->rel_ok = saved_rel;
  if (p->failed)
    return;
  if (!sdr_end_block(p)) {
    sdr_perr_here(p, "expected ',' or '>'");
    return;
  }
  if (n < 3)
    sdr_perr(p, &at, "a vector needs 3 to 5 components");
  out->n = n;
}

/* primary -> NUMBER | IDENT | '(' expr ')' | vector | 'x' | 'y' | 'z' | 'pi' | 'true' | 'false'
 *          | 'yes' | 'no' | 'on' | 'off' | ('rgb'|'rgbf'|'rgbt'|'rgbft') sum
 *          | ('color'|'colour') sum | call */
static void
parse_primary(sdr_parser_t *p, value_t *out)
{
  const sdr_token_t *t = sdr_peek(p);
  loc_t at = sdr_here(p);
  const func_info_t *fi;
  sdr_set_float(out, 0.0);
  switch (t->kind) {
  case SDR_TOK_NUMBER:
    sdr_set_float(out, t->num);
    sdr_consume(p);
    return;
  case SDR_KW_X:
    set_vec3(out, 1, 0, 0);
    sdr_consume(p);
    return;
  case SDR_KW_Y:
    set_vec3(out, 0, 1, 0);
    sdr_consume(p);
    return;
  case SDR_KW_Z:
    set_vec3(out, 0, 0, 1);
    sdr_consume(p);
    return;
  case SDR_KW_PI:
    sdr_set_float(out, 3.14159265358979323846);
    sdr_consume(p);
    return;
  case SDR_KW_TRUE:
  case SDR_KW_YES:
  case SDR_KW_ON:
    sdr_set_float(out, 1);
    sdr_consume(p);
    return;
  case SDR_KW_FALSE:
  case SDR_KW_NO:
  case SDR_KW_OFF:
    sdr_set_float(out, 0);
    sdr_consume(p);
    return;
  case SDR_KW_RGB:
  case SDR_KW_RGBF:
  case SDR_KW_RGBT:
  case SDR_KW_RGBFT: {
    int kw = t->kind;
    loc_t ol;
    sdr_consume(p);
    ol = sdr_here(p);
    parse_sum(p, out);
    if (!p->failed)
      make_color(p, kw, out, &ol);
    return;
  }
  case SDR_KW_COLOR:
  case SDR_KW_COLOUR: {
    loc_t ol;
    sdr_consume(p);
    ol = sdr_here(p);
    parse_sum(p, out);
    if (!p->failed)
      to_color(p, out, &ol);
    return;
  }
  case '(': {
    int saved = p->rel_ok;
    sdr_consume(p);
    if (!sdr_open_block(p, ')', "(", &at))
      return;
    p->rel_ok = 1;
    sdr_parse_expr(p, out);
    p->rel_ok = saved;
    if (!p->failed && !sdr_end_block(p))
      sdr_perr_here(p, "expected ')'");
    return;
  }
  case '<': parse_vector_literal(p, out); return;
  case SDR_TOK_IDENT: {
    const symbol_t *s = sdr_sym_find(p, t->text);
    if (s == NULL) {
      sdr_perr(p, &at, "undeclared identifier");
      return;
    }
    *out = s->val;
    sdr_consume(p);
    return;
  }
  default:
    fi = find_function(t->kind);
    if (fi != NULL) {
      parse_call(p, fi, out);
      return;
    }
    sdr_perr_here(p, "expected an expression");
  }
}

/* postfix -> primary ['.' ('x'|'y'|'z'|'red'|'green'|'blue'|'filter'|'transmit')] */
static void
parse_postfix(sdr_parser_t *p, value_t *out)
{
  loc_t at;
  const char *name;
  int idx = -1;
  char b[32];
  parse_primary(p, out);
  if (p->failed || sdr_peek(p)->kind != '.')
    return;
  sdr_consume(p);
  at = sdr_here(p);
  name = sdr_peek(p)->text;
  if (out->type == VT_VECTOR) {
    idx = sdr_peek(p)->kind == SDR_KW_X   ? 0
          : sdr_peek(p)->kind == SDR_KW_Y ? 1
          : sdr_peek(p)->kind == SDR_KW_Z ? 2
                                          : -1;
  } else if (out->type == VT_COLOR) {
    static const char *const comp[] = {"red", "green", "blue", "filter", "transmit"};
    int i;
    for (i = 0; i < 5; i++)
      if (sdr_peek(p)->kind == SDR_TOK_IDENT && strcmp(name, comp[i]) == 0)
        idx = i;
  }
  if (idx < 0) {
    sdr_perr(p, &at, "not a component of %s", sdr_type_name(out, b));
    return;
  }
  sdr_consume(p);
  sdr_set_float(out, out->v[idx]);
}

/* unary -> ('-' | '+' | '!') unary | postfix */
static void
parse_unary(sdr_parser_t *p, value_t *out)
{
  int k = sdr_peek(p)->kind;
  loc_t at = sdr_here(p);
  if (!enter_expr(p))
    return;
  if (k == '-' || k == '+' || k == '!') {
    int i;
    sdr_consume(p);
    parse_unary(p, out);
    if (!p->failed) {
      if (k == '!') {
        if (sdr_check_float(p, out, &at))
          sdr_set_float(out, sdr_truth(out->v[0]) ? 0.0 : 1.0);
      } else if (check_arith(p, out, &at) && k == '-') {
        for (i = 0; i < out->n; i++)
          out->v[i] = -out->v[i];
      }
    }
  } else {
    parse_postfix(p, out);
  }
  p->expr_depth--;
}

/* term -> unary {('*' | '/') unary} */
static void
parse_term(sdr_parser_t *p, value_t *out)
{
  parse_unary(p, out);
  while (!p->failed && (sdr_peek(p)->kind == '*' || sdr_peek(p)->kind == '/')) {
    int op = sdr_peek(p)->kind;
    loc_t at = sdr_here(p);
    value_t b;
    sdr_consume(p);
    parse_unary(p, &b);
    if (!p->failed)
      arith(p, out, &b, op, &at);
  }
}

/* sum -> term {('+' | '-') term} */
static void
parse_sum(sdr_parser_t *p, value_t *out)
{
  parse_term(p, out);
  while (!p->failed && (sdr_peek(p)->kind == '+' || sdr_peek(p)->kind == '-')) {
    int op = sdr_peek(p)->kind;
    loc_t at = sdr_here(p);
    value_t b;
    sdr_consume(p);
    parse_term(p, &b);
    if (!p->failed)
      arith(p, out, &b, op, &at);
  }
}

static int
is_relational(int k)
{
  return k == '<' || k == '>' || k == '=' || k == SDR_TOK_LE || k == SDR_TOK_GE || k == SDR_TOK_NE;
}

/* rel -> sum {('<' | '<=' | '=' | '!=' | '>=' | '>') sum}   (inside parentheses only) */
static void
parse_rel(sdr_parser_t *p, value_t *out)
{
  parse_sum(p, out);
  while (!p->failed && is_relational(sdr_peek(p)->kind)) {
    int op = sdr_peek(p)->kind, r = 0;
    loc_t at = sdr_here(p);
    value_t b;
    double x, y;
    sdr_consume(p);
    parse_sum(p, &b);
    if (p->failed || !sdr_check_float(p, out, &at) || !sdr_check_float(p, &b, &at))
      return;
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
    sdr_set_float(out, r);
  }
}

/* logic -> rel {('&' | '|') rel}   (one level, left to right, as POV-Ray 3.7 evaluates them) */
static void
parse_logic(sdr_parser_t *p, value_t *out)
{
  parse_rel(p, out);
  while (!p->failed && (sdr_peek(p)->kind == '&' || sdr_peek(p)->kind == '|')) {
    int op = sdr_peek(p)->kind;
    loc_t at = sdr_here(p);
    value_t b;
    sdr_consume(p);
    parse_rel(p, &b);
    if (p->failed || !sdr_check_float(p, out, &at) || !sdr_check_float(p, &b, &at))
      return;
    sdr_set_float(out, op == '&' ? (sdr_truth(out->v[0]) && sdr_truth(b.v[0]))
                                 : (sdr_truth(out->v[0]) || sdr_truth(b.v[0])));
  }
}

/* cond -> logic ['?' cond ':' cond] */
static void
parse_cond(sdr_parser_t *p, value_t *out)
{
  loc_t at;
  value_t a, b;
  int c;
  parse_logic(p, out);
  if (p->failed || sdr_peek(p)->kind != '?')
    return;
  at = sdr_here(p);
  if (!sdr_check_float(p, out, &at) || !enter_expr(p))
    return;
  sdr_consume(p);
  c = sdr_truth(out->v[0]);
  /* both branches are parsed; the one not taken raises no arithmetic errors, so that
   * (X = 0 ? 0 : 1/X) works */
  if (!c)
    p->noeval++;
  parse_cond(p, &a);
  if (!c)
    p->noeval--;
  if (!p->failed)
    sdr_expect(p, ':');
  if (c)
    p->noeval++;
  if (!p->failed)
    parse_cond(p, &b);
  if (c)
    p->noeval--;
  p->expr_depth--;
  *out = c ? a : b;
}

/* expr -> cond (inside parentheses) | sum (elsewhere: POV-Ray wants comparisons, logic and ?:
 * in parentheses, which also keeps '>' free to close vectors) */
void
sdr_parse_expr(sdr_parser_t *p, value_t *out)
{
  int k;
  if (p->rel_ok) {
    parse_cond(p, out);
    return;
  }
  parse_sum(p, out);
  k = sdr_peek(p)->kind;
  if (!p->failed && (k == '&' || k == '|' || k == '?' || k == '=' || k == SDR_TOK_LE ||
                     k == SDR_TOK_GE || k == SDR_TOK_NE))
    sdr_perr_here(p, "comparisons, '&', '|' and '?:' must be inside parentheses");
}

/* Typed items. Each reports a wrong type at the start of the expression.
 * float -> expr   (a float) */
double
sdr_parse_float(sdr_parser_t *p)
{
  loc_t at = sdr_here(p);
  value_t v;
  sdr_parse_expr(p, &v);
  if (p->failed || !sdr_check_float(p, &v, &at))
    return 0.0;
  return v.v[0];
}

/* vector -> expr   (a 3-vector, or a float promoted to one) */
sdr_vec3_t
sdr_parse_vector(sdr_parser_t *p)
{
  loc_t at = sdr_here(p);
  value_t v;
  sdr_parse_expr(p, &v);
  if (p->failed || !to_vec3(p, &v, &at))
    set_vec3(&v, 0, 0, 0);
  return vec_of(&v);
}

/* colour -> expr   (a colour, or a float or vector promoted to one) */
void
sdr_parse_color5(sdr_parser_t *p, double c[5])
{
  loc_t at = sdr_here(p);
  value_t v;
  sdr_parse_expr(p, &v);
  if (p->failed || !to_color(p, &v, &at))
    memset(v.v, 0, sizeof v.v);
  memcpy(c, v.v, 5 * sizeof *c);
}

/* A colour where only red, green and blue mean something (lights, media, background). */
sdr_rgb_t
sdr_parse_rgb(sdr_parser_t *p)
{
  loc_t at = sdr_here(p);
  double c[5];
  sdr_rgb_t r;
  sdr_parse_color5(p, c);
  if (!p->failed && (c[3] != 0.0 || c[4] != 0.0))
    sdr_perr(p, &at, "expected a colour without filter or transmit");
  r.r = c[0];
  r.g = c[1];
  r.b = c[2];
  return r;
}

/* A float that must be an integer in [lo, hi]. Returns lo after an error, so that callers may
 * convert the result to int without overflow. */
double
sdr_parse_int(sdr_parser_t *p, const char *what, double lo, double hi)
{
  loc_t at = sdr_here(p);
  double v = sdr_parse_float(p);
  if (p->failed)
    return lo;
  if (v != floor(v) || v < lo || v > hi) {
    sdr_perr(p, &at, "'%s' must be an integer in %.0f..%.0f", what, lo, hi);
    return lo;
  }
  return v;
}

/* positive -> float   (> 0) */
double
sdr_parse_positive(sdr_parser_t *p, const char *what)
{
  loc_t at = sdr_here(p);
  double v = sdr_parse_float(p);
  if (!p->failed && !(v > 0.0))
    sdr_perr(p, &at, "'%s' must be > 0", what);
  return v;
}

/* nonneg -> float   (>= 0) */
double
sdr_parse_nonneg(sdr_parser_t *p, const char *what)
{
  loc_t at = sdr_here(p);
  double v = sdr_parse_float(p);
  if (!p->failed && !(v >= 0.0))
    sdr_perr(p, &at, "'%s' must be >= 0", what);
  return v;
}

/* bool_opt -> [expr]: a flag alone means on (POV: `hollow`, `media_interaction off`). */
int
sdr_parse_bool_opt(sdr_parser_t *p)
{
  if (!sdr_starts_expression(p))
    return 1;
  return sdr_truth(sdr_parse_float(p));
}

/* One of a fixed set of names (identifiers, not reserved words): returns its index. */
int
sdr_parse_name(sdr_parser_t *p, const char *const *names, int n, const char *expected)
{
  const sdr_token_t *t = sdr_peek(p);
  int i;
  if (t->kind == SDR_TOK_IDENT)
    for (i = 0; i < n; i++)
      if (strcmp(t->text, names[i]) == 0) {
        sdr_consume(p);
        return i;
      }
  sdr_perr_here(p, "expected %s", expected);
  return 0;
}

/* The error for a token that is not an item of the block `what`. */
void
sdr_bad_item(sdr_parser_t *p, const char *what)
{
  int k = sdr_peek(p)->kind;
  if (k == SDR_TOK_EOF)
    sdr_perr_here(p, "%s", ""); /* names the open block */
  else if (k > SDR_KW_FIRST_)
    sdr_perr_here(p, "keyword not allowed in '%s'", what);
  else if (k == SDR_TOK_IDENT)
    sdr_perr_here(p, "unknown keyword in '%s'", what);
  else
    sdr_perr_here(p, "unexpected token in '%s'", what);
}
