"""Bundled data of skinviz (installed as ``skinviz.data``): meshes, BRDF tables, preset projects."""
