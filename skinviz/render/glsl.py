"""GLSL assembly (VTK-free): the shader files shipped with the package, the Lafortune lobe sum
unrolled for a BRDF's lobe count (and its table variant), and the error a failed shader raises.
See :mod:`skinviz.render.actors` for how the pieces are put into VTK's shaders."""
from __future__ import annotations

import importlib.resources

from skinviz.errors import SkinvizError

_LIGHTING_GLSL = {"blinn": "blinn", "brdf1": "lafortune", "brdf2": "kelemen"}


class ShaderError(SkinvizError, RuntimeError):
    """VTK reported an error while rendering (a GLSL compile or link error, among others)."""


def load_glsl(name: str) -> str:
    """The text of ``skinviz/render/<name>.glsl`` (package data)."""
    return (importlib.resources.files("skinviz.render") / f"{name}.glsl").read_text(encoding="utf-8")


_LOBES_MARKER = "// @SKIN_LAFORTUNE_LOBES@"


def lafortune_glsl(lobes: int, table: bool = False) -> str:
    """``lafortune.glsl`` with its lobe sum unrolled for ``lobes`` lobes (uniforms lafCxy<i>, ...);
    ``table``: compile the table path instead (``#define SKIN_LAFORTUNE_TABLE``, see the file)."""
    text = load_glsl("lafortune")
    if table:
        text = "#define SKIN_LAFORTUNE_TABLE\n" + text
    if _LOBES_MARKER not in text:
        raise ShaderError(f"lafortune.glsl lacks the marker {_LOBES_MARKER!r}")
    lines = "\n".join(
        f"      f += pow(max(lafCxy{i} * uxyvxy + lafCz{i} * uzvz, vec3(0.0)), lafN{i});" for i in range(lobes)
    )
    return text.replace(_LOBES_MARKER, lines or "// no lobes")


def output_glsl(output: str = "srgb") -> str:
    """``srgb.glsl``: ``vec3 skinDisplay(vec3)``, the output encoding of the shaded modes
    (``'srgb'``: IEC 61966-2-1, ``'linear'``: clamped only; :mod:`skinviz.render.colour`)."""
    if output not in ("srgb", "linear"):
        raise ValueError(f"output = {output!r} is not one of srgb, linear")
    text = load_glsl("srgb")
    return ("#define SKIN_SRGB_OUTPUT\n" + text) if output == "srgb" else text

