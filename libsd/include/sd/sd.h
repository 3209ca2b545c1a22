/* sd.h: the umbrella header of libsd, the pointerless simplex decomposition tree.
 *
 *   #include <sd/sd.h>      cc prog.c $(pkg-config --cflags --libs libsd)
 *
 * The stable API: sd_base.h (configuration, status, allocator; with sd_api.h, the export macro
 * and the dimension guard, and sd_version.h, the version and its run-time check),
 * sd_simplex.h (codes and their algebra), sd_tree.h (the adaptive tree over a function:
 * refinement modes, queries, the LRU cache, cracks, dumps), sd_kdtree.h (the adaptive kd-tree
 * baseline over the same domain and parameters).
 *
 * The extended API is not included here: sd_nodes.h (the node table, point location,
 * neighbours, compatible refinement) and sd_verts.h (the vertex table and interpolation), the
 * raw tables behind a tree, which may change in a minor version. Include them by name.
 *
 * See docs/libsd.md for the concepts and a walk-through, and `man libsd` (docs/man/libsd.3).
 */
#ifndef SD_H
#define SD_H

#include "sd_base.h"
#include "sd_simplex.h"
#include "sd_tree.h"
#include "sd_kdtree.h"

#endif
