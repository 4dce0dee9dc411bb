"""skinviz: human skin wrinkles generated along direction fields on body-part meshes.

Importing ``skinviz`` pulls in neither VTK nor Qt: the compute stages are plain functions of NumPy
arrays and frozen parameter objects (see ``skinviz.params``); rendering lives in ``skinviz.render``
and the desktop application in ``skinviz.widgets``.
"""
__version__ = "0.1.0"

import os as _os
import sys as _sys

# BLAS on one thread (skinviz.blas says why): before NumPy and SciPy load their OpenBLAS, and for
# those already loaded
_os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
if "numpy" in _sys.modules:
    from skinviz.blas import limit_blas as _limit_blas

    _limit_blas()
