"""skinviz: human skin wrinkles generated along direction fields on body-part meshes.

Importing ``skinviz`` pulls in neither VTK nor Qt: the compute stages are plain functions of NumPy
arrays and frozen parameter objects (see ``skinviz.params``); rendering lives in ``skinviz.render``
and the desktop application in ``skinviz.widgets``. Nor does it change the environment or any
library's thread pools (``skinviz.blas``).

The Python API is :func:`skinviz.open` (:mod:`skinviz.api`)::

    s = skinviz.open("hand", scale=1.2)
    s.generate(); s.maps.height; s.render(view=(0, 0), zoom=3); s.export("hand.glb")
"""
__version__ = "0.1.0"

#: The Python API (:mod:`skinviz.api`), loaded on first use: ``skinviz.open("hand")``.
_API = ("open", "Skin", "Maps", "Image")
__all__ = ["__version__", *_API]


def __getattr__(name: str):
    if name in _API:
        from skinviz import api

        return getattr(api, name)
    raise AttributeError(f"module 'skinviz' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_API])
