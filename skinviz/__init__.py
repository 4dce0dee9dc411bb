"""skinviz: human skin wrinkles generated along direction fields on body-part meshes.

Importing ``skinviz`` pulls in neither VTK nor Qt: the compute stages are plain functions of NumPy
arrays and frozen parameter objects (see ``skinviz.params``); rendering lives in ``skinviz.render``
and the desktop application in ``skinviz.widgets``.
"""
__version__ = "0.1.0"
