/* vdb_none.c: the fuzzer's stand-in for sdray/src/vdb.cpp, so that the parser's fuzz target
 * needs neither C++ nor OpenVDB: an OpenVDB density file is refused with the message sdray gives
 * for a file it cannot open, and the fuzzer never reads files named in its inputs. */
#include <stdio.h>
#include <string.h>

#include "vdb.h"

int sdr_vdb_read(const char *path, const char *grid, const char *emission, sdr_grid_t *g,
                 char *err, size_t errlen)
{
  (void)grid;
  (void)emission;
  memset(g, 0, sizeof *g);
  snprintf(err, errlen, "%s: cannot open the VDB file: not read by the fuzzer", path);
  return -1;
}
