/* stores.h: the tree's access to the tables behind the node and vertex stores (internal). */
#ifndef SD_STORES_H
#define SD_STORES_H

#include "sd/sd_nodes.h"
#include "sd/sd_verts.h"
#include "table.h"

sd__table_t *sd__nodes_table(sd_nodes_t *t);
const sd__table_t *sd__nodes_ctable(const sd_nodes_t *t);
sd__table_t *sd__verts_table(sd_verts_t *t);
const sd__table_t *sd__verts_ctable(const sd_verts_t *t);

#endif
