/* stores.h: the tree's access to the tables behind the node and vertex stores (internal). */
#ifndef SD_STORES_H
#define SD_STORES_H

#include "sd/sd_nodes.h"
#include "sd/sd_verts.h"
#include "table.h"

/* The largest star of a refinement edge: 48 in 4D (docs/algorithms.md §7.1); d! * 2 bounds it. */
#define SD__STAR_MAX (2 * SD_ROOTS)

/* 1 if s is one of list[0..n-1] (stars are small: a linear scan). */
static inline int
sd__in_list(const sd_simplex_t *list, size_t n, const sd_simplex_t *s)
{
  for (size_t i = 0; i < n; i++)
    if (sd_simplex_equal(&list[i], s))
      return 1;
  return 0;
}

/* Maubach's closure of leaf s (sd_nodes_bisect_compatible's walk), handing each star to split,
 * coarsest first: split(user, star, n) bisects star[0..n-1], leaves that share their refinement
 * edge, or returns why not (which stops the walk and is returned). For closures beside other
 * threads' (split claims each node): a missing star member may sit below a coarser leaf than its
 * parent while another closure is part way through a star, which this walk then finishes. */
typedef sd_status_t (*sd__star_split_fn)(void *user, const sd_simplex_t *star, int n);
sd_status_t sd__nodes_closure(sd_nodes_t *t, const sd_simplex_t *s, sd__star_split_fn split,
                              void *user);

sd__table_t *sd__nodes_table(sd_nodes_t *t);
const sd__table_t *sd__nodes_ctable(const sd_nodes_t *t);

sd__table_t *sd__verts_table(sd_verts_t *t);
const sd__table_t *sd__verts_ctable(const sd_verts_t *t);

#endif
