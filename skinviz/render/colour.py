"""Colour management of the renderer (VTK-free): shading in linear light, sRGB on the way out.

Every lighting model (:mod:`skinviz.render.shading`) computes linear radiance, the same quantity a
path tracer or a PBR viewer computes from the same albedo (the melanin/blood albedo of eq. 5.7 is
a linear reflectance, and the exported glTF material carries it as such). A display expects
sRGB-encoded values, so the renderer clamps the linear colour to [0, 1] and encodes it with the
IEC 61966-2-1 curve before it writes the pixel (``srgb.glsl``); screenshots and PNG renders hold
those display values. The data maps (normal and height) are never encoded: they are numbers, not
colours.

``output='linear'`` (:class:`~skinviz.render.actors.SkinActors`) writes the linear colour
unencoded instead, the look of the thesis's figures (darker and more saturated than the same
material in Blender or a glTF viewer).
"""
from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["OUTPUTS", "srgb_encode", "srgb_decode", "display_colour"]

#: The renderer's output encodings: ``'srgb'`` (the default) or ``'linear'`` (none).
OUTPUTS = ("srgb", "linear")


def srgb_encode(linear: Any) -> np.ndarray:
    """The IEC 61966-2-1 (sRGB) transfer function: ``12.92 c`` up to ``c = 0.0031308``, then
    ``1.055 c^(1/2.4) - 0.055``.

    Parameters
    ----------
    linear : array_like (...)
        Linear values in [0, 1] (values outside are clipped).

    Returns
    -------
    (...) float64
        Encoded values in [0, 1].
    """
    c = np.clip(np.asarray(linear, dtype=np.float64), 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.power(c, 1.0 / 2.4) - 0.055)


def srgb_decode(encoded: Any) -> np.ndarray:
    """The inverse of :func:`srgb_encode`: ``c / 12.92`` up to ``0.04045``, then
    ``((c + 0.055) / 1.055)^2.4``. ``(...)`` in [0, 1] to ``(...)`` float64 in [0, 1]."""
    c = np.clip(np.asarray(encoded, dtype=np.float64), 0.0, 1.0)
    return np.where(c <= 0.04045, c / 12.92, np.power((c + 0.055) / 1.055, 2.4))


def display_colour(linear: Any, output: str = "srgb") -> np.ndarray:
    """What the renderer writes for a linear shading result, in [0, 1] (times 255 and rounded in
    the 8-bit frame): clamped to [0, 1], then sRGB-encoded unless ``output='linear'``.

    Parameters
    ----------
    linear : (..., 3) array_like
        A shading function's result (:func:`skinviz.render.shading.shade`), not clamped.
    output : 'srgb' or 'linear'
    """
    if output not in OUTPUTS:
        raise ValueError(f"output = {output!r} is not one of {', '.join(OUTPUTS)}")
    c = np.clip(np.asarray(linear, dtype=np.float64), 0.0, 1.0)
    return srgb_encode(c) if output == "srgb" else c
