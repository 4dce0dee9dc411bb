"""The mesh as the C core takes it: :class:`PreparedMesh` (a texture mesh validated and converted
once, with its point-location grid, face ids and unperturbed normals computed on first use), the
texel interpolation of vertex values, and the default thread count. Shared by the furrow
rasterizer (:mod:`skinviz.wrinkles.furrows`) and the normal maps (:mod:`skinviz.wrinkles.normalmap`),
which therefore do not import each other."""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from skinviz.geometry.texture import TextureMesh
from skinviz.wrinkles import _furrows

MAX_SIDE = 8192

#: Grids of at least this many texels use two threads by default (the fields in parallel, the
#: noise and normal maps by bands of rows); smaller ones stay on one core.
THREADS_MIN_TEXELS = 1 << 16


def default_threads(width: int, height: int) -> int:
    """Threads used when ``threads=None``: 2 for grids of 256 x 256 texels and more, else 1 (the
    two fields run in parallel; at 512 that takes a generate of the hand from about 12 to 8 ms)."""
    return 2 if int(width) * int(height) >= THREADS_MIN_TEXELS and (os.cpu_count() or 1) >= 2 else 1


# ----------------------------------------------------------------------------- validation ---

def _as(name: str, a: Any, dtype: Any, shape: tuple[int | None, ...]) -> np.ndarray:
    arr = np.asarray(a)
    if arr.ndim != len(shape) or any(s is not None and s != n for s, n in zip(shape, arr.shape)):
        want = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"TextureMesh.{name} has shape {arr.shape}; expected {want}")
    return np.ascontiguousarray(arr, dtype=dtype)


@dataclass(frozen=True, eq=False)
class PreparedMesh:
    """The TextureMesh's arrays converted once for the C core."""

    uv: np.ndarray
    faces: np.ndarray
    d: tuple[np.ndarray, np.ndarray]
    m: tuple[np.ndarray, np.ndarray]
    normals: np.ndarray
    face_scale: np.ndarray
    width: int
    height: int
    periodic: bool
    texel_size: float
    gutter: int = 0
    _cache: dict = field(default_factory=dict, repr=False)

    def mesh_args(self) -> tuple:
        return (self.uv, self.faces, self.width, self.height, self.periodic)

    def locator(self):
        """The C point-location structure (built once per mesh: the precompute of a generate)."""
        loc = self._cache.get("locator")
        if loc is None:
            loc = self._cache["locator"] = _furrows.locator(*self.mesh_args())
        return loc

    def faceid(self) -> np.ndarray:
        """(H, W) int32 painter's-order face-id image (cached; read-only)."""
        fid = self._cache.get("faceid")
        if fid is None:
            fid = np.empty((self.height, self.width), dtype=np.int32)
            _furrows.locator_face_ids(self.locator(), fid)
            fid.setflags(write=False)
            self._cache["faceid"] = fid
        return fid

    def base_normals(self, cancel: np.ndarray | None = None) -> np.ndarray:
        """(H, W, 3) float32 unperturbed normal map n(s, t) (cached; read-only).

        ``cancel``: a :class:`~skinviz.wrinkles.bounds.CancelToken`'s flag, polled by the C core; when
        set, ``_furrows.Cancelled`` is raised and nothing is kept (as for :meth:`gutter_index`)."""
        base = self._cache.get("base")
        if base is None:
            base = np.empty((self.height, self.width, 3), dtype=np.float32)
            _furrows.base_normals(*self.mesh_args(), self.faceid(), self.normals, base, cancel)
            base.setflags(write=False)
            self._cache["base"] = base
        return base

    def gutter_index(self, cancel: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(dst, src)`` flat texel indices: each texel within :attr:`gutter` texels of a chart
        (outside every face) and a nearest texel inside one, by the exact Euclidean distance between
        texel centres (cached; empty without a gutter). ``cancel`` as for :meth:`base_normals`."""
        hit = self._cache.get("gutter")
        if hit is None:
            if self.gutter <= 0:
                hit = (np.empty(0, np.int64), np.empty(0, np.int64))
            else:
                near = np.empty((self.height, self.width), dtype=np.int32)
                _furrows.gutter_sources(self.width, self.height, self.faceid(), int(self.gutter), near, cancel)
                dst = np.flatnonzero(near >= 0)
                hit = (dst, near.ravel()[dst].astype(np.int64))
            self._cache["gutter"] = hit
        return hit

    def precompute(self, cancel: np.ndarray | None = None) -> None:
        """Build everything that depends on the mesh only (locator, face ids, base normals, gutters);
        ``cancel`` as for :meth:`base_normals`."""
        self.base_normals(cancel)
        self.gutter_index(cancel)


def prepare_mesh(tex: TextureMesh) -> PreparedMesh:
    """Validate ``tex`` and convert its arrays once (float64 / int32, C-contiguous)."""
    width, height = int(tex.width), int(tex.height)
    if width < 1 or height < 1:
        raise ValueError(f"TextureMesh grid {height} x {width} is empty")
    if width > MAX_SIDE or height > MAX_SIDE:
        raise ValueError(
            f"TextureMesh grid {height} x {width} exceeds the largest supported side {MAX_SIDE}; "
            f"choose a resolution of at most {MAX_SIDE}"
        )
    uv = _as("uv", tex.uv, np.float64, (None, 2))
    nv = uv.shape[0]
    faces64 = np.asarray(tex.faces)
    if faces64.ndim != 2 or faces64.shape[1] != 3:
        raise ValueError(f"TextureMesh.faces has shape {faces64.shape}; expected (n, 3)")
    if faces64.size and (faces64.min() < 0 or faces64.max() >= nv):
        raise ValueError(
            f"TextureMesh.faces index vertices in [{faces64.min()}, {faces64.max()}]; uv has {nv} vertices"
        )
    faces = np.ascontiguousarray(faces64, dtype=np.int32)
    nf = faces.shape[0]
    d1 = _as("d1", tex.d1, np.float64, (nv, 2))
    d2 = _as("d2", tex.d2, np.float64, (nv, 2))
    m1 = _as("m1", tex.m1, np.float64, (nv,))
    m2 = _as("m2", tex.m2, np.float64, (nv,))
    normals = _as("normals", tex.normals, np.float64, (nv, 3))
    face_scale = _as("face_scale", tex.face_scale, np.float64, (nf,))
    texel = float(tex.texel_size)
    return PreparedMesh(uv, faces, (d1, d2), (m1, m2), normals, face_scale, width, height, bool(tex.periodic), texel,
                        int(getattr(tex, "gutter", 0)))


def same_texels(a: PreparedMesh, b: PreparedMesh) -> bool:
    """Whether ``a`` and ``b`` have the same texel geometry (grid, gutter, uv, faces, normals: what
    the locator, face ids, unperturbed normals and gutter index depend on), so that one's precompute
    serves the other."""
    return (a.width, a.height, a.periodic, a.gutter) == (b.width, b.height, b.periodic, b.gutter) and all(
        x is y or (x.shape == y.shape and np.array_equal(x, y))
        for x, y in ((a.uv, b.uv), (a.faces, b.faces), (a.normals, b.normals)))


def fill_gutters(prep: PreparedMesh, image: np.ndarray) -> np.ndarray:
    """Fill the gutter texels of ``image`` ((H, W) or (H, W, k), in place) with the value of the
    nearest texel inside a chart: the padding that keeps bilinear filtering and mipmaps from reading
    the background at a chart's border (seam). A layout without a gutter is left as it is."""
    dst, src = prep.gutter_index()
    if dst.size:
        flat = image.reshape(prep.height * prep.width, -1)
        if image.dtype == np.float32 and image.flags.c_contiguous:  # the maps: one C pass (4x NumPy's gather)
            _furrows.gather_texels(image, flat.shape[1], dst, src)
            return image
        if image.flags.c_contiguous:  # each texel's values as one item: a 1-D gather (about twice as fast)
            flat = flat.view(np.dtype((np.void, flat.shape[1] * flat.itemsize))).reshape(-1)
        flat[dst] = flat[src]
    return image


def interpolate_vertex_values(prep: PreparedMesh, values: np.ndarray, *, unit: bool = False,
                              out: np.ndarray | None = None) -> np.ndarray:
    """Per-vertex ``values`` (Vt, k) interpolated barycentrically at every texel centre.

    The face of each texel is the prepared mesh's face-id image (painter's order; periodic grids
    wrap). Texels outside the mesh get 0. With ``unit`` (k = 3) the vectors are normalised and
    the outside is (0, 0, 1), as the unperturbed normal map of sec. 4.1 (then float32, else
    float64). This is the one texel interpolation of the package (the C core's).

    Returns
    -------
    (H, W, k) float64, or float32 with ``unit`` (``out`` when given).
    """
    vals = np.ascontiguousarray(values, dtype=np.float64)
    if vals.ndim != 2 or vals.shape[0] != prep.uv.shape[0] or not 1 <= vals.shape[1] <= 16:
        raise ValueError(f"values have shape {vals.shape}; expected ({prep.uv.shape[0]}, k) with 1 <= k <= 16")
    k = vals.shape[1]
    H, W = prep.height, prep.width
    if unit:
        if k != 3:
            raise ValueError(f"unit interpolation needs 3-vectors; values have shape {vals.shape}")
        out = np.empty((H, W, 3), dtype=np.float32) if out is None else out
        _furrows.base_normals(*prep.mesh_args(), prep.faceid(), vals, out)
        return out
    out = np.empty((H, W, k), dtype=np.float64) if out is None else out
    _furrows.interpolate_vertices(*prep.mesh_args(), prep.faceid(), vals, k, out)
    return out


# ----------------------------------------------------------------------------- memory -------
