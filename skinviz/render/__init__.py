"""VTK rendering: the only package that imports VTK / PyVista.

Importing this package changes nothing and loads no VTK. The modules that import VTK
(``actors``, and ``renderer`` through it) prepare headless rendering first: with no ``DISPLAY``
(and no ``WAYLAND_DISPLAY``) they set ``VTK_DEFAULT_OPENGL_WINDOW=vtkEGLRenderWindow`` and
``PYVISTA_OFF_SCREEN=true`` unless they are set already, so skinviz renders on a machine with no X
server (Mesa llvmpipe through EGL). VTK itself is imported lazily, on first use of
:class:`SkinRenderer` and friends.

Modules, in the order of the data flow: ``arrays`` (the VTK-free :class:`SkinScene`), ``shading``
(the NumPy references of the shading maths), ``glsl`` (GLSL assembly, VTK-free), ``actors`` (the
VTK actors of the display modes), ``renderer`` (off-screen rendering and screenshots).
"""
from __future__ import annotations

import os
from typing import Any


def _configure_headless() -> None:
    if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
        os.environ.setdefault("PYVISTA_OFF_SCREEN", "true")


#: The public names, and the module that holds each (imported on first use: VTK is heavy).
_LAZY = {
    "MODES": "actors",
    "EDIT_MESH_COLOR": "actors",
    "EDIT_VERTEX_COLOR": "actors",
    "EDIT_D1_COLOR": "actors",
    "EDIT_D2_COLOR": "actors",
    "SkinActors": "actors",
    "ShaderError": "glsl",
    "load_glsl": "glsl",
    "lafortune_glsl": "glsl",
    "SkinScene": "arrays",
    "SkinRenderer": "renderer",
    "render_image": "renderer",
    "save_screenshot": "renderer",
}

__all__ = list(_LAZY)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f"skinviz.render.{_LAZY[name]}"), name)
    raise AttributeError(f"module 'skinviz.render' has no attribute {name!r}")
