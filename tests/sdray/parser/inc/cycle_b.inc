// the other half

#include "cycle_a.inc"
