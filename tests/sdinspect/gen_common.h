/* gen_common.h: what the test generators gen_tree.c and gen_camera.c share: the domain of their
 * trees, the refinement mode by name, and the smoke front. Header-only (static inline): each
 * generator is one C file built on its own. */
#ifndef SDI_GEN_COMMON_H
#define SDI_GEN_COMMON_H

#include <math.h>
#include <stdio.h>
#include <string.h>

#include "sd/sd.h"

/* [-1, 1]^2 x [0, 2] x [-0.5, 0.5]: unequal extents, so that slices see them. */
static const double gen_lo[SD_DIM] = {-1, -1, 0, -0.5}, gen_hi[SD_DIM] = {1, 1, 2, 0.5};

/* Set p's mode and domain: mode is compatible, none or on-demand. Returns 0, or -1 with a
 * message on stderr (prog: the generator's name). */
static inline int
gen_setup(sd_tree_params_t *p, const char *mode, const char *prog)
{
  if (!strcmp(mode, "compatible"))
    p->mode = SD_REFINE_COMPATIBLE;
  else if (!strcmp(mode, "none"))
    p->mode = SD_REFINE_NONE;
  else if (!strcmp(mode, "on-demand"))
    p->mode = SD_REFINE_ON_DEMAND;
  else {
    fprintf(stderr, "%s: error: unknown mode '%s'\n", prog, mode);
    return -1;
  }
  for (int j = 0; j < SD_DIM; j++)
    p->domain_lo[j] = gen_lo[j], p->domain_hi[j] = gen_hi[j];
  p->channels = 2;
  return 0;
}

/* A sharp smoke front across d = x0 + 0.7 x1 - 0.3 x2 - 0.1 (width ~0.1): colour, opacity. */
static inline void
gen_front(const double x[SD_DIM], float out[2])
{
  double d = x[0] + 0.7 * x[1] - 0.3 * x[2] - 0.1;
  double f = 1.0 / (1.0 + exp(-12.0 * d));
  out[0] = (float)(0.2 + 0.7 * f);
  out[1] = (float)(0.9 * f);
}

#endif
