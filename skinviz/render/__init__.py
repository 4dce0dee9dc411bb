"""VTK rendering: the only package that imports VTK / PyVista.

Importing this package prepares headless rendering before VTK is imported: with no ``DISPLAY`` (and
no ``WAYLAND_DISPLAY``) it sets ``VTK_DEFAULT_OPENGL_WINDOW=vtkEGLRenderWindow`` and
``PYVISTA_OFF_SCREEN=true`` unless they are set already, so the command line renders on a machine
with no X server (Mesa llvmpipe through EGL). VTK itself is imported lazily, on first use of
:class:`SkinRenderer` and friends (``skinviz.render.scene``).
"""
from __future__ import annotations

import os
from typing import Any


def _configure_headless() -> None:
    if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
        os.environ.setdefault("PYVISTA_OFF_SCREEN", "true")


_configure_headless()

_SCENE_NAMES = (
    "MODES",
    "ShaderError",
    "SkinScene",
    "SkinActors",
    "SkinRenderer",
    "render_image",
    "save_screenshot",
    "load_glsl",
)

__all__ = list(_SCENE_NAMES)


def __getattr__(name: str) -> Any:
    if name in _SCENE_NAMES:
        from skinviz.render import scene

        return getattr(scene, name)
    raise AttributeError(f"module 'skinviz.render' has no attribute {name!r}")
