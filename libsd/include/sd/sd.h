/* sd.h: the umbrella header of libsd, the pointerless simplex decomposition tree.
 *
 *   #include <sd/sd.h>      cc prog.c $(pkg-config --cflags --libs libsd)
 *
 * Modules: sd_base.h (configuration, status, allocator), sd_simplex.h (codes and their
 * algebra), sd_nodes.h (the node table, point location, neighbours), sd_verts.h (the vertex
 * table and interpolation), sd_tree.h (the adaptive tree over a function: refinement
 * modes, queries, the LRU cache, cracks, dumps), sd_kdtree.h (the adaptive kd-tree baseline over
 * the same domain and parameters). See docs/libsd.md for the concepts and a walk-through.
 */
#ifndef SD_H
#define SD_H

#include "sd_base.h"
#include "sd_simplex.h"
#include "sd_nodes.h"
#include "sd_verts.h"
#include "sd_tree.h"
#include "sd_kdtree.h"

#endif
