// included by include_main.sds
#local Hidden = 1;
#declare Width = 4 + Hidden;
#include "sub/more.inc"
