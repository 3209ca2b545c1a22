/* vdb.h: OpenVDB grids for sdray's density files, a C interface to a small C++ reader
 * (vdb.cpp, the only C++ in sdray, linked with the OpenVDB library).
 *
 * A named float grid is read into a dense array over its active voxels' bounding box, with the
 * grid's own (linear) index -> world transform, so that the renderer samples it trilinearly
 * without OpenVDB, from any number of threads at once.
 */
#ifndef SDR_VDB_H
#define SDR_VDB_H

#include <stddef.h>

#include "scene.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Read float grid `grid` of OpenVDB file path into *g (dense values over the active bounding
 * box, data[0] at index (g->i0, g->j0, g->k0), x fastest; index_to_world from the grid's
 * transform), and, when emission is not NULL, the float grid of that name sampled on the same
 * voxels into g->emission (it must have the same transform). Returns 0, or -1 with a message
 * naming the file in err ("cannot open", "not a VDB file", "no grid named", "is not a float
 * grid", "no active voxels", "too large", "corrupt or truncated"); *g is then empty.
 * O(voxels of the bounding box). */
int sdr_vdb_read(const char *path, const char *grid, const char *emission, sdr_grid_t *g, char *err,
                 size_t errlen);

#ifdef __cplusplus
}
#endif

#endif
