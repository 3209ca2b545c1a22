/* parse_object.c: the scene language's objects: shapes, CSG, pigments, finishes, textures and
 * transforms, built in the parser's object store.
 */
#include "parse_impl.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

/* ---- objects ---------------------------------------------------------------------------- */

void
sdr_material_default(sdr_material_t *m)
{
  m->color.r = m->color.g = m->color.b = 0.0; /* POV's default pigment is black */
  m->transmit = 0.0;
  m->ambient = 0.1;
  m->diffuse = 0.6;
}

static size_t
new_object(sdr_parser_t *p, sdr_shape_kind_t kind, int line)
{
  pobj_t *o;
  if (p->nobjs >= MAX_OBJECTS) {
    sdr_perr_here(p, "too many objects (max %d)", MAX_OBJECTS);
    return NO_INDEX;
  }
  if (sdr_grow(p, (void **)&p->objs, &p->capobjs, p->nobjs + 1, sizeof *p->objs) != 0)
    return NO_INDEX;
  o = &p->objs[p->nobjs];
  memset(o, 0, sizeof *o);
  o->o.kind = kind;
  o->o.line = line;
  sdr_xform_identity(&o->o.xform);
  sdr_material_default(&o->o.mat);
  o->height = 1;
  return p->nobjs++;
}

/* Append a contiguous child list; returns its first index in the store's kids array. */
static size_t
append_kids(sdr_parser_t *p, const size_t *k, size_t n)
{
  size_t first = p->nkids;
  if (sdr_grow(p, (void **)&p->kids, &p->capkids, p->nkids + n + 1, sizeof *p->kids) != 0)
    return 0;
  if (n)
    memcpy(p->kids + p->nkids, k, n * sizeof *k);
  p->nkids += n;
  return first;
}

/* Apply t after the object's transforms (t in world terms, like POV's object modifiers). In
 * the store an object's xform is relative to its parent; emit() (parse_scene.c) folds the
 * parents' in, so a transform costs O(1) whatever the size of the CSG below. */
static void
apply_xform(sdr_parser_t *p, size_t idx, const sdr_xform_t *t)
{
  sdr_object_t *o = &p->objs[idx].o;
  sdr_xform_then(&o->xform, t);
  o->has_xform = 1;
}

/* Deep copy of a stored object (for `object { Name }`); indices only, the store may move. */
static size_t
copy_object(sdr_parser_t *p, size_t src)
{
  size_t dst = new_object(p, SDR_SHAPE_BOX, 0), n, i, *tmp;
  if (dst == NO_INDEX)
    return NO_INDEX;
  p->objs[dst] = p->objs[src];
  n = p->objs[src].o.n_children;
  if (n == 0)
    return dst;
  tmp = malloc(n * sizeof *tmp);
  if (tmp == NULL) {
    sdr_perr_here(p, "out of memory");
    return NO_INDEX;
  }
  for (i = 0; i < n && !p->failed; i++)
    tmp[i] = copy_object(p, p->kids[p->objs[src].o.first_child + i]);
  if (!p->failed)
    p->objs[dst].o.first_child = append_kids(p, tmp, n);
  free(tmp);
  return p->failed ? NO_INDEX : dst;
}

/* A colour into a material's pigment. */
static void
set_pigment(sdr_material_t *m, const double c[5])
{
  m->color.r = c[0];
  m->color.g = c[1];
  m->color.b = c[2];
  m->transmit = c[4];
}

/* pigment -> 'pigment' '{' (IDENT | colour) '}'   (IDENT: a declared pigment or colour) */
void
sdr_parse_pigment_block(sdr_parser_t *p, double color[5])
{
  loc_t kw = sdr_here(p);
  sdr_consume(p);
  if (!sdr_begin_block(p, "pigment", &kw))
    return;
  if (sdr_peek(p)->kind == SDR_TOK_IDENT && sdr_sym_find(p, sdr_peek(p)->text) != NULL &&
      sdr_sym_find(p, sdr_peek(p)->text)->val.type == VT_PIGMENT) {
    memcpy(color, sdr_sym_find(p, sdr_peek(p)->text)->val.v, 5 * sizeof *color);
    sdr_consume(p);
  } else if (sdr_peek(p)->kind == '}') {
    sdr_perr_here(p, "expected a colour");
    return;
  } else {
    loc_t at = sdr_here(p);
    sdr_parse_color5(p, color);
    if (!p->failed && color[3] != 0.0)
      sdr_perr(p, &at, "filter (rgbf) is not supported; use transmit (rgbt)");
  }
  if (!p->failed && !sdr_end_block(p))
    sdr_bad_item(p, "pigment");
}

/* finish -> 'finish' '{' [IDENT] {'ambient' float | 'diffuse' float} '}' */
void
sdr_parse_finish_block(sdr_parser_t *p, double fin[2])
{
  loc_t kw = sdr_here(p);
  sdr_consume(p);
  fin[0] = 0.1;
  fin[1] = 0.6;
  if (!sdr_begin_block(p, "finish", &kw))
    return;
  if (sdr_peek(p)->kind == SDR_TOK_IDENT) {
    const symbol_t *s = sdr_sym_find(p, sdr_peek(p)->text);
    char b[32];
    if (s == NULL) {
      sdr_perr_here(p, "undeclared identifier");
      return;
    }
    if (s->val.type != VT_FINISH) {
      sdr_perr_here(p, "expected a finish, found %s", sdr_type_name(&s->val, b));
      return;
    }
    fin[0] = s->val.v[0];
    fin[1] = s->val.v[1];
    sdr_consume(p);
  }
  while (!p->failed && !sdr_end_block(p)) {
    if (sdr_accept(p, SDR_KW_AMBIENT))
      fin[0] = sdr_parse_nonneg(p, "ambient");
    else if (sdr_accept(p, SDR_KW_DIFFUSE))
      fin[1] = sdr_parse_nonneg(p, "diffuse");
    else
      sdr_bad_item(p, "finish");
  }
}

/* object modifier: pigment (see parse_pigment_block) */
static void
parse_pigment_into(sdr_parser_t *p, size_t idx)
{
  double c[5];
  sdr_parse_pigment_block(p, c);
  if (p->failed)
    return;
  set_pigment(&p->objs[idx].o.mat, c);
  p->objs[idx].has_pigment = 1;
}

/* object modifier: finish (see parse_finish_block) */
static void
parse_finish_into(sdr_parser_t *p, size_t idx)
{
  double f[2];
  sdr_parse_finish_block(p, f);
  p->objs[idx].o.mat.ambient = f[0];
  p->objs[idx].o.mat.diffuse = f[1];
  p->objs[idx].has_finish = 1;
}

/* texture -> 'texture' '{' {pigment | finish} '}' */
static void
parse_texture(sdr_parser_t *p, size_t idx)
{
  loc_t kw = sdr_here(p);
  sdr_consume(p);
  if (!sdr_begin_block(p, "texture", &kw))
    return;
  while (!p->failed && !sdr_end_block(p)) {
    if (sdr_peek(p)->kind == SDR_KW_PIGMENT)
      parse_pigment_into(p, idx);
    else if (sdr_peek(p)->kind == SDR_KW_FINISH)
      parse_finish_into(p, idx);
    else
      sdr_bad_item(p, "texture");
  }
}

/* transform -> 'translate' vector | 'rotate' vector | 'scale' vector
 *            | 'matrix' '<' float{11 × ',' float} '>' */
int
sdr_parse_transform(sdr_parser_t *p, sdr_xform_t *t, loc_t *rot_at, int *rotated)
{
  int k = sdr_peek(p)->kind;
  loc_t at = sdr_here(p);
  if (k == SDR_KW_TRANSLATE) {
    sdr_consume(p);
    sdr_xform_translate(t, sdr_parse_vector(p));
  } else if (k == SDR_KW_ROTATE) {
    sdr_consume(p);
    sdr_xform_rotate(t, sdr_parse_vector(p));
    if (rotated && !*rotated) {
      *rotated = 1;
      *rot_at = at;
    }
  } else if (k == SDR_KW_SCALE) {
    sdr_vec3_t s;
    loc_t vl;
    sdr_consume(p);
    vl = sdr_here(p);
    s = sdr_parse_vector(p);
    if (!p->failed && (s.x == 0.0 || s.y == 0.0 || s.z == 0.0)) {
      sdr_perr(p, &vl, "scale by zero");
      return 1;
    }
    sdr_xform_scale(t, s);
  } else if (k == SDR_KW_MATRIX) {
    /* POV's matrix <a..l>: rows of the 4x3 matrix applied to row vectors, i.e. the transpose
     * of our m with the last row as the translation */
    double m[12], det;
    int i;
    loc_t vl;
    sdr_consume(p);
    vl = sdr_here(p);
    if (!sdr_expect(p, '<') || !sdr_open_block(p, '>', "<", &vl))
      return 1;
    {
      int saved = p->rel_ok;
      p->rel_ok = 0;
      for (i = 0; i < 12 && !p->failed; i++) {
        m[i] = sdr_parse_float(p);
        if (i < 11 && !p->failed && !sdr_expect(p, ','))
          break;
      }
      p->rel_ok = saved;
    }
    if (p->failed)
      return 1;
    if (!sdr_end_block(p)) {
      sdr_perr_here(p, "expected '>'");
      return 1;
    }
    sdr_xform_identity(t);
    for (i = 0; i < 9; i++)
      t->m[i % 3][i / 3] = m[i];
    for (i = 0; i < 3; i++)
      t->c[i] = m[9 + i];
    det = t->m[0][0] * (t->m[1][1] * t->m[2][2] - t->m[1][2] * t->m[2][1]) -
          t->m[0][1] * (t->m[1][0] * t->m[2][2] - t->m[1][2] * t->m[2][0]) +
          t->m[0][2] * (t->m[1][0] * t->m[2][1] - t->m[1][1] * t->m[2][0]);
    if (fabs(det) < 1e-12) {
      sdr_perr(p, &vl, "singular matrix");
      return 1;
    }
    {
      double(*a)[3] = t->m, (*w)[3] = t->inv_m;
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
        for (s = 0; s < 3; s++)
          t->inv_c[r] -= w[r][s] * t->c[s];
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
static int
parse_modifier(sdr_parser_t *p, objctx_t *c)
{
  int k = sdr_peek(p)->kind;
  sdr_xform_t t;
  if (sdr_parse_transform(p, &t, &c->rot, &c->rotated)) {
    if (!p->failed)
      apply_xform(p, c->idx, &t);
    return 1;
  }
  switch (k) {
  case SDR_KW_PIGMENT: parse_pigment_into(p, c->idx); return 1;
  case SDR_KW_FINISH: parse_finish_into(p, c->idx); return 1;
  case SDR_KW_TEXTURE: parse_texture(p, c->idx); return 1;
  case SDR_KW_NO_SHADOW:
    sdr_consume(p);
    p->objs[c->idx].o.no_shadow = 1;
    return 1;
  case SDR_KW_OPEN:
    if (p->objs[c->idx].o.kind != SDR_SHAPE_CYLINDER && p->objs[c->idx].o.kind != SDR_SHAPE_CONE)
      return 0;
    sdr_consume(p);
    p->objs[c->idx].o.open = 1;
    return 1;
  case SDR_KW_HOLLOW:
    sdr_consume(p);
    p->objs[c->idx].o.hollow = sdr_parse_bool_opt(p);
    return 1;
  case SDR_KW_INTERIOR: sdr_parse_interior(p, c); return 1;
  default: return 0;
  }
}

/* box -> 'box' '{' vector [','] vector {modifier} '}'
 * sphere -> 'sphere' '{' vector [','] float {modifier} '}'
 * plane -> 'plane' '{' vector [','] float {modifier} '}'
 * cylinder -> 'cylinder' '{' vector [','] vector [','] float ['open'] {modifier} '}'
 * cone -> 'cone' '{' vector [','] float [','] vector [','] float ['open'] {modifier} '}'
 * torus -> 'torus' '{' float [','] float ['sturm'] {modifier} '}' */
static size_t
parse_shape(sdr_parser_t *p, int top)
{
  loc_t kw = sdr_here(p), at;
  int k = sdr_peek(p)->kind;
  objctx_t c;
  sdr_object_t *o;
  sdr_vec3_t a = {0, 0, 0};
  double r = 0.0, r2 = 0.0;
  sdr_vec3_t b = {0, 0, 0};
  memset(&c, 0, sizeof c);
  c.what = sdr_token_kind_name(k);
  c.top = top;
  c.idx = new_object(p,
                     k == SDR_KW_BOX        ? SDR_SHAPE_BOX
                     : k == SDR_KW_SPHERE   ? SDR_SHAPE_SPHERE
                     : k == SDR_KW_CYLINDER ? SDR_SHAPE_CYLINDER
                     : k == SDR_KW_CONE     ? SDR_SHAPE_CONE
                     : k == SDR_KW_TORUS    ? SDR_SHAPE_TORUS
                                            : SDR_SHAPE_PLANE,
                     kw.line);
  sdr_consume(p);
  if (c.idx == NO_INDEX || !sdr_begin_block(p, c.what, &kw))
    return NO_INDEX;
  if (k == SDR_KW_TORUS) {
    at = sdr_here(p);
    r = sdr_parse_float(p);
    sdr_accept(p, ',');
    if (!p->failed)
      r2 = sdr_parse_float(p);
    if (!p->failed && !(r > 0.0 && r2 > 0.0)) {
      sdr_perr(p, &at, "the torus radii must be > 0");
      return NO_INDEX;
    }
  } else {
    a = sdr_parse_vector(p);
    sdr_accept(p, ',');
    at = sdr_here(p);
    if (k == SDR_KW_BOX || k == SDR_KW_CYLINDER) {
      b = sdr_parse_vector(p);
    } else {
      r = sdr_parse_float(p);
    }
    if (!p->failed && k == SDR_KW_CYLINDER) {
      sdr_accept(p, ',');
      at = sdr_here(p);
      r = r2 = sdr_parse_float(p);
    }
    if (!p->failed && k == SDR_KW_CONE) {
      sdr_accept(p, ',');
      b = sdr_parse_vector(p);
      sdr_accept(p, ',');
      if (!p->failed)
        r2 = sdr_parse_float(p);
    }
  }
  if (p->failed)
    return NO_INDEX;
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
      sdr_perr(p, &at, "the sphere radius must be > 0");
      return NO_INDEX;
    }
    o->a = a;
    o->r = r;
  } else if (k == SDR_KW_CYLINDER || k == SDR_KW_CONE) {
    if (a.x == b.x && a.y == b.y && a.z == b.z) {
      sdr_perr(p, &kw, "the %s's two end points must differ", c.what);
      return NO_INDEX;
    }
    if (k == SDR_KW_CYLINDER ? !(r > 0.0) : !(r >= 0.0 && r2 >= 0.0 && r + r2 > 0.0)) {
      sdr_perr(p, &at,
               k == SDR_KW_CYLINDER ? "the cylinder radius must be > 0"
                                    : "the cone radii must be >= 0 and not both 0");
      return NO_INDEX;
    }
    o->a = a;
    o->b = b;
    o->r = r;
    o->r2 = r2;
    if (sdr_accept(p, SDR_KW_OPEN))
      o->open = 1;
  } else if (k == SDR_KW_TORUS) {
    o->r = r;
    o->r2 = r2;
    sdr_accept(p, SDR_KW_STURM); /* POV's more careful root solver: sdray's is the only one */
  } else {
    double len = sqrt(a.x * a.x + a.y * a.y + a.z * a.z);
    if (len == 0.0) {
      sdr_perr(p, &kw, "the plane normal must not be zero");
      return NO_INDEX;
    }
    /* POV normalises the normal and divides the distance by its length */
    o->a.x = a.x / len;
    o->a.y = a.y / len;
    o->a.z = a.z / len;
    o->r = r / len;
  }
  while (!p->failed && !sdr_end_block(p))
    if (!parse_modifier(p, &c))
      sdr_bad_item(p, c.what);
  if (p->failed)
    return NO_INDEX;
  if (c.media) {
    sdr_media_t *m = &p->scene->media;
    const sdr_object_t *bo = &p->objs[c.idx].o;
    sdr_vec3_t lo = sdr_xform_point(&bo->xform, bo->a), hi = sdr_xform_point(&bo->xform, bo->b);
    const pobj_t *po = &p->objs[c.idx];
    if (c.rotated) {
      sdr_perr(p, &c.rot, "the media box must stay axis-aligned: no 'rotate' or 'matrix'");
      return NO_INDEX;
    }
    if (po->has_pigment && bo->mat.transmit != 1.0) {
      sdr_perr(p, &kw, "the media box must be fully transparent (pigment { rgbt 1 } or none)");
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
static size_t
parse_csg(sdr_parser_t *p)
{
  loc_t kw = sdr_here(p);
  int k = sdr_peek(p)->kind, height = 0;
  objctx_t c;
  size_t *tmp = NULL, n = 0, cap = 0;
  memset(&c, 0, sizeof c);
  c.what = sdr_token_kind_name(k);
  sdr_consume(p);
  if (!sdr_begin_block(p, c.what, &kw))
    return NO_INDEX;
  if (k == SDR_KW_OBJECT) {
    if (sdr_peek(p)->kind == SDR_TOK_IDENT) {
      const symbol_t *s = sdr_sym_find(p, sdr_peek(p)->text);
      char b[32];
      if (s == NULL) {
        sdr_perr_here(p, "undeclared identifier");
        return NO_INDEX;
      }
      if (s->val.type != VT_OBJECT) {
        sdr_perr_here(p, "expected an object, found %s", sdr_type_name(&s->val, b));
        return NO_INDEX;
      }
      sdr_consume(p);
      c.idx = copy_object(p, s->val.obj);
    } else if (sdr_is_object_keyword(sdr_peek(p)->kind)) {
      c.idx = sdr_parse_object(p, 0);
    } else {
      sdr_perr_here(p, "expected an object or an object identifier");
      return NO_INDEX;
    }
    if (p->failed)
      return NO_INDEX;
    while (!p->failed && !sdr_end_block(p))
      if (!parse_modifier(p, &c))
        sdr_bad_item(p, "object");
    return p->failed ? NO_INDEX : c.idx;
  }
  /* children first: their indices are collected here and stored contiguously at the end */
  while (!p->failed && sdr_is_object_keyword(sdr_peek(p)->kind)) {
    size_t child = sdr_parse_object(p, 0);
    if (p->failed)
      break;
    if (n == cap) {
      size_t *nt;
      cap = cap ? cap * 2 : 8;
      nt = realloc(tmp, cap * sizeof *nt);
      if (nt == NULL) {
        sdr_perr_here(p, "out of memory");
        break;
      }
      tmp = nt;
    }
    tmp[n++] = child;
    if (p->objs[child].height > height)
      height = p->objs[child].height;
  }
  if (!p->failed && n == 0)
    sdr_perr_here(p, "'%s' needs at least one object", c.what);
  if (!p->failed && height + 1 > MAX_NESTING)
    sdr_perr(p, &kw, "objects nested too deeply (max %d)", MAX_NESTING);
  if (!p->failed)
    c.idx = new_object(p,
                       k == SDR_KW_DIFFERENCE     ? SDR_SHAPE_DIFFERENCE
                       : k == SDR_KW_INTERSECTION ? SDR_SHAPE_INTERSECTION
                                                  : SDR_SHAPE_UNION,
                       kw.line);
  if (!p->failed) {
    p->objs[c.idx].o.first_child = append_kids(p, tmp, n);
    p->objs[c.idx].o.n_children = n;
    p->objs[c.idx].height = height + 1;
  }
  free(tmp);
  while (!p->failed && !sdr_end_block(p)) {
    if (sdr_is_object_keyword(sdr_peek(p)->kind))
      sdr_perr_here(p, "objects must come before the modifiers in '%s'", c.what);
    else if (!parse_modifier(p, &c))
      sdr_bad_item(p, c.what);
  }
  return p->failed ? NO_INDEX : c.idx;
}

/* object -> box | sphere | plane | cylinder | cone | torus | csg | instance */
size_t
sdr_parse_object(sdr_parser_t *p, int top)
{
  int k = sdr_peek(p)->kind;
  if (k == SDR_KW_BOX || k == SDR_KW_SPHERE || k == SDR_KW_PLANE || k == SDR_KW_CYLINDER ||
      k == SDR_KW_CONE || k == SDR_KW_TORUS)
    return parse_shape(p, top);
  return parse_csg(p);
}
