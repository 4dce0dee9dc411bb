/* skinviz furrow rasterizer: the C core. It knows nothing of Python. */
#ifndef SKINVIZ_FURROWS_H
#define SKINVIZ_FURROWS_H
#define SKV_ABI_VERSION 1
int skv_abi_version(void);
#endif
