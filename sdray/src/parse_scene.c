/* parse_scene.c: from the parser's object store to the sdr_scene_t: the objects reachable from
 * the top level, copied in depth-first order with materials inherited down the CSG trees, and
 * the containers of POV-Ray media.
 */
#include "parse_impl.h"

#include <math.h>
#include <stdarg.h>
#include <stdlib.h>

#include "geometry.h"

/* ---- from the store to the scene -------------------------------------------------------- */

static size_t
count_tree(const sdr_parser_t *p, size_t idx, size_t *nkids)
{
  const sdr_object_t *o = &p->objs[idx].o;
  size_t i, n = 1;
  *nkids += o->n_children;
  for (i = 0; i < o->n_children; i++)
    n += count_tree(p, p->kids[o->first_child + i], nkids);
  return n;
}

/* Copy a tree into the scene in depth-first order, resolving materials: a shape or CSG without
 * its own pigment (finish) takes the enclosing CSG's, as POV-Ray's textures do. */
static size_t
emit(sdr_parser_t *p, size_t idx, const sdr_material_t *inherited, int no_shadow, int hollow,
     const sdr_xform_t *parent)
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
static size_t
nested_container(const sdr_parser_t *p, size_t idx, int top)
{
  const pobj_t *po = &p->objs[idx];
  size_t i;
  if (!top && po->media_n)
    return idx;
  for (i = 0; i < po->o.n_children; i++) {
    size_t r = nested_container(p, p->kids[po->o.first_child + i], 0);
    if (r != NO_INDEX)
      return r;
  }
  return NO_INDEX;
}

static void
perr_at_line(sdr_parser_t *p, const char *file, int line, const char *fmt, ...)
{
  loc_t l;
  va_list ap;
  l.file = file ? file : p->files[0].name;
  l.line = line;
  l.col = 1;
  l.near[0] = '\0';
  va_start(ap, fmt);
  sdr_perr_v(p, &l, fmt, ap);
  va_end(ap);
}

/* The containers of POV-Ray media: each top-level object with media gets its own copy of its
 * media and density blocks, placed by the transforms written after its interior (POV-Ray's
 * rule); then the bounding box of them all becomes scene->media's box (the domain of the sd-tree
 * modes). Returns 0, or -1 after an error. */
int
sdr_emit_containers(sdr_parser_t *p)
{
  sdr_scene_t *s = p->scene;
  size_t i, nc = 0, nm = 0, nd = 0;
  sdr_geom_t *g = NULL;
  char err[256];
  for (i = 0; i < p->nroots; i++) {
    const pobj_t *po = &p->objs[p->roots[i]];
    size_t k, nested = nested_container(p, p->roots[i], 1);
    if (nested != NO_INDEX) {
      sdr_perr(p, &p->objs[nested].media_at,
               "a media container must be a top-level object (not inside a CSG)");
      return -1;
    }
    if (!po->media_n)
      continue;
    nc++;
    nm += po->media_n;
    for (k = 0; k < po->media_n; k++)
      nd += p->pmed[po->media_first + k].n_density;
  }
  if (nc == 0)
    return 0;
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
    if (!po->media_n)
      continue;
    if (!po->has_pigment) {
      /* POV-Ray's default pigment is opaque black: the media cannot be seen */
      sdr_pwarn(p, po->media_at.file, po->media_at.line,
                "the media container has no pigment: POV-Ray renders it opaque black (its default "
                "pigment), hiding the media; add pigment { rgbt 1 }");
      continue;
    }
    if (o->mat.transmit != 1.0) {
      sdr_perr(p, &po->media_at,
               "a media container must be fully transparent (pigment { rgbt 1 })");
      break;
    }
    /* the domain of the sd-tree: the containers' bounding box */
    sdr_geom_object_bounds(g, s->roots[i], &lo, &hi);
    if (!(isfinite(lo.x) && isfinite(lo.y) && isfinite(lo.z) && isfinite(hi.x) && isfinite(hi.y) &&
          isfinite(hi.z))) {
      sdr_perr(p, &po->media_at,
               "a media container must be bounded (intersect a plane with a box)");
      break;
    }
    if (lo.x < mb->box_min.x)
      mb->box_min.x = lo.x;
    if (lo.y < mb->box_min.y)
      mb->box_min.y = lo.y;
    if (lo.z < mb->box_min.z)
      mb->box_min.z = lo.z;
    if (hi.x > mb->box_max.x)
      mb->box_max.x = hi.x;
    if (hi.y > mb->box_max.y)
      mb->box_max.y = hi.y;
    if (hi.z > mb->box_max.z)
      mb->box_max.z = hi.z;
    o->mat.transmit = 1.0; /* the container is not a surface */
    o->container = (int)s->n_containers + 1;
    c = &s->containers[s->n_containers++];
    c->object = s->roots[i];
    c->first_media = s->n_pov_media;
    c->n_media = po->media_n;
    c->hollow = o->hollow;
    c->no_shadow = o->no_shadow;
    c->line = po->media_at.line;
    if (!mb->line)
      mb->line = c->line;
    if (!o->hollow)
      sdr_pwarn(
          p, po->media_at.file, po->media_at.line,
          "the media container is not hollow: POV-Ray computes no media in it (add 'hollow')");
    /* the transforms after the interior: final object -> world after inverse(at interior) */
    after = po->media_base;
    sdr_xform_invert(&after);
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
  if (s->n_containers == 0)
    s->media.present = 0;
  /* POV-Ray: a camera inside a solid that is not hollow sees no media at all */
  for (i = 0; i < p->nroots && !p->failed; i++) {
    const sdr_object_t *o = &s->objects[s->roots[i]];
    if (!o->hollow && sdr_geom_object_inside(g, s->roots[i], s->camera.location)) {
      s->camera_in_solid = o->line;
      sdr_pwarn(p, p->files[0].name, o->line,
                "the camera is inside this object, which is not hollow: POV-Ray computes no media "
                "at all then (add 'hollow' to it)");
      break;
    }
  }
  sdr_geom_destroy(g);
  return p->failed ? -1 : 0;
}

int
sdr_emit_scene(sdr_parser_t *p)
{
  sdr_scene_t *s = p->scene;
  size_t i, nobj = 0, nkids = 0;
  sdr_material_t def;
  for (i = 0; i < p->nroots; i++)
    nobj += count_tree(p, p->roots[i], &nkids);
  if (nobj == 0)
    return 0;
  s->objects = calloc(nobj, sizeof *s->objects);
  s->roots = calloc(p->nroots, sizeof *s->roots);
  s->children = calloc(nkids ? nkids : 1, sizeof *s->children);
  if (s->objects == NULL || s->roots == NULL || s->children == NULL)
    return -1;
  sdr_material_default(&def);
  for (i = 0; i < p->nroots; i++)
    s->roots[i] = emit(p, p->roots[i], &def, 0, 0, NULL);
  s->n_roots = p->nroots;
  return 0;
}
