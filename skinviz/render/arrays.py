"""The renderer's input as plain arrays (no VTK): :class:`SkinScene`, and how a pipeline's stages make one.

The scene holds the texture-space vertices (seam duplicates included), their object-space normals
and texture coordinates, the normal map turned into object space, the height field, and the glyphs
of Edit vectors mode. Everything here is NumPy (plus the C core's barycentric interpolation of the
texture frames), so the pipeline can build a scene without importing VTK.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from skinviz.geometry.fields import DirectionFields
from skinviz.geometry.texture import TextureMesh

__all__ = ["SkinScene", "make_scene", "object_space_normals"]

def _as(a: Any, dtype: Any, shape: tuple[int | None, ...], what: str) -> np.ndarray:
    arr = np.ascontiguousarray(np.asarray(a), dtype=dtype)
    if arr.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, arr.shape)):
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"SkinScene.{what} must have shape {want}, got {np.shape(a)}")
    if dtype is not np.bool_ and arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
        raise ValueError(f"SkinScene.{what} contains NaN or infinity")
    return arr


@dataclass(eq=False)
class SkinScene:
    """Everything the renderer draws, as plain arrays.

    Attributes
    ----------
    points : (V, 3) float64
        Object-space vertex positions (texture-space vertices: seam duplicates included).
    faces : (F, 3) int64
        Triangles indexing ``points``.
    normals : (V, 3) float64
        Unit vertex normals, object space (Overview mode; fallback where the normal map is empty).
    tcoords : (V, 2) float64
        Texture coordinates in texture units, ``u = s / width``, ``v = t / height`` with ``t`` up:
        ``v = 1`` is the top of the images (row 0). ``u`` may exceed 1 (or be negative) on the
        seam triangles of a cylindrical mapping: textures wrap (REPEAT).
    normal_map : (H, W, 3) float32 or None
        Unit normals in **object space**, ``xyz`` stored as they are (no packing: the texture is
        float), row 0 = top = largest ``t``. Texels with a zero vector mean "no normal" and fall back
        to the interpolated vertex normal. ``None``: Wrinkles mode shows the vertex normals.
    height : (H', W') float32 or None
        Height field in [0, 1] (1 = skin surface), row 0 = top. ``None``: a white surface.
    glyph_points : (K, 3) float64 or None
        Where the direction vectors of Edit vectors mode start (usually the vertices).
    glyph_d1, glyph_d2 : (K, 3) float64 or None
        Field 1 (red) and field 2 (green) as 3D vectors of magnitude 0 to 2.
    edited : (K,) bool or None
        Which vectors the user edited (``only_edited`` shows just those). ``None``: none.
    glyph_scale : float or None
        Model length of a vector of magnitude 1. ``None``: 3 % of the bounding-box diagonal.
    """

    points: np.ndarray
    faces: np.ndarray
    normals: np.ndarray
    tcoords: np.ndarray
    normal_map: np.ndarray | None = None
    height: np.ndarray | None = None
    glyph_points: np.ndarray | None = None
    glyph_d1: np.ndarray | None = None
    glyph_d2: np.ndarray | None = None
    edited: np.ndarray | None = None
    glyph_scale: float | None = None

    def __post_init__(self) -> None:
        self.points = _as(self.points, np.float64, (None, 3), "points")
        nv = self.points.shape[0]
        self.faces = _as(self.faces, np.int64, (None, 3), "faces")
        if self.faces.size and (self.faces.min() < 0 or self.faces.max() >= nv):
            raise ValueError(f"SkinScene.faces index outside [0, {nv}) (range {self.faces.min()}..{self.faces.max()})")
        self.normals = _as(self.normals, np.float64, (nv, 3), "normals")
        self.tcoords = _as(self.tcoords, np.float64, (nv, 2), "tcoords")
        if self.normal_map is not None:
            self.normal_map = _as(self.normal_map, np.float32, (None, None, 3), "normal_map")
        if self.height is not None:
            self.height = _as(self.height, np.float32, (None, None), "height")
        if self.glyph_points is not None:
            self.glyph_points = _as(self.glyph_points, np.float64, (None, 3), "glyph_points")
            k = self.glyph_points.shape[0]
            for name in ("glyph_d1", "glyph_d2"):
                v = getattr(self, name)
                if v is not None:
                    setattr(self, name, _as(v, np.float64, (k, 3), name))
            if self.edited is not None:
                self.edited = _as(self.edited, np.bool_, (k,), "edited")
        if self.glyph_scale is not None and not (math.isfinite(self.glyph_scale) and self.glyph_scale > 0):
            raise ValueError(f"SkinScene.glyph_scale = {self.glyph_scale!r} must be a positive number")

    @property
    def diagonal(self) -> float:
        """Length of the bounding-box diagonal of ``points``."""
        if not len(self.points):
            return 1.0
        return float(np.linalg.norm(self.points.max(axis=0) - self.points.min(axis=0))) or 1.0


def object_space_normals(tex: TextureMesh, normal_tex: np.ndarray, prepared=None, *, cancel=None) -> np.ndarray:
    """(H, W, 3) float32 normal map in object space from one in the texture frame.

    Each texel's vector ``(a, b, c)`` in ``(e_s, e_t, e_n)`` becomes ``a e_s + b e_t + c e_n``, with
    the texture frames of ``tex.frames`` interpolated over the projected triangles (exact for
    planar mappings, whose frame is constant). Texels outside the mesh get the zero vector, which
    the renderer reads as "use the vertex normal", except in a layout's gutters (atlas), which
    hold the nearest chart texel's normal. ``prepared``: the
    :class:`~skinviz.wrinkles.furrows.PreparedMesh` of ``tex`` (made if absent). ``cancel``: a
    :class:`~skinviz.wrinkles.furrows.CancelToken` that stops it
    (:class:`~skinviz.wrinkles.furrows.GenerateCancelled`).
    """
    from skinviz.wrinkles import _furrows
    from skinviz.wrinkles.furrows import CancelToken, default_threads, fill_gutters, prepare_mesh, run_cancellable

    prep = prepared if prepared is not None else prepare_mesh(tex)
    n = np.ascontiguousarray(normal_tex, dtype=np.float32)
    if n.shape != (prep.height, prep.width, 3):
        raise ValueError(f"normal map has shape {n.shape}; expected {(prep.height, prep.width, 3)}")
    fid = prep.faceid()
    fr = tex.frames
    if fr.shape[0] and (fr.strides[0] == 0 or np.all(fr == fr[:1])):  # one frame everywhere
        out = n @ fr[0].astype(np.float32)
        out[fid < 0] = 0.0
    else:  # the frames interpolated over each texel's face, in the C core (one pass, two bands of rows)
        out = np.empty_like(n)
        token = cancel if cancel is not None else CancelToken()
        frames = np.ascontiguousarray(fr.reshape(-1, 9), dtype=np.float64)
        run_cancellable(lambda: _furrows.frame_normals(*prep.mesh_args(), fid, frames, n, out,
                                                       default_threads(prep.width, prep.height), token.flag), token)
    fill_gutters(prep, out)  # atlas layouts: padding round every chart, so filtering shows no seams
    return np.ascontiguousarray(out, dtype=np.float32)


def make_scene(mesh, constraints, fields: DirectionFields, tex: TextureMesh, *, normal: np.ndarray | None = None,
               height: np.ndarray | None = None, prepared=None, object_normal: np.ndarray | None = None) -> SkinScene:
    """A :class:`SkinScene` from the stages' arrays.

    ``normal`` is the (H, W, 3) normal map in the texture frame (as the rasterizer writes it); it is
    turned into object space here (or pass ``object_normal``, already in object space). The scene's
    vertices are the texture-space vertices (seam duplicates included), its glyphs the mesh's
    vertices with both fields.
    """
    vm = tex.vertex_map
    edited = np.zeros(mesh.n_vertices, dtype=bool)
    edited[[c.vertex for c in constraints]] = True
    if object_normal is None and normal is not None:
        object_normal = object_space_normals(tex, normal, prepared)
    return SkinScene(
        points=mesh.V[vm], faces=tex.faces.astype(np.int64), normals=mesh.N[vm],
        tcoords=tex.uv / np.array([tex.width, tex.height], dtype=np.float64),
        normal_map=object_normal, height=height,
        glyph_points=mesh.V, glyph_d1=fields.d1, glyph_d2=fields.d2, edited=edited,
        glyph_scale=1.5 * mesh.mean_edge_length(),
    )
