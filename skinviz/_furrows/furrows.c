#include "furrows.h"
int skv_abi_version(void) { return SKV_ABI_VERSION; }
