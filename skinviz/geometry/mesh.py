"""Triangle meshes: loading, validation, cleaning and vertex normals.

The readers for OBJ, OFF, PLY (ASCII and binary), STL (ASCII and binary), VTK and VTP are in
:mod:`skinviz.geometry.mesh_formats` (loaded when a file is read); :func:`read_mesh_arrays` here is
their entry point.

Vertex normals come from libigl's ``per_vertex_normals`` with **angle weighting** (each incident
face normal weighted by the face's interior angle at the vertex, Thuermer & Wuethrich 1998), which,
unlike area weighting, does not depend on how the surface around a vertex is tessellated.
"""
from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from skinviz.errors import warn_user
from skinviz.geometry.mesh_formats import MESH_SUFFIXES, MeshError  # noqa: F401  (defined with the readers)
from skinviz.params import COORDINATE_LIMIT as _COORDINATE_LIMIT

#: Bundled body parts: name -> (file in skinviz.data/meshes, description).
PARTS = {
    "hand": ("hand.ply", "left hand, wrist cut at y=0, +Y to the middle finger, back of hand +Z"),
    "foot": ("foot.ply", "left foot, sole at y=0, +Z toes, big toe at -X"),
    "arm": ("forearm.ply", "left forearm, Y through elbow (+Y) and wrist (-Y) cut centres, +Z palm side"),
    "leg": ("leg.ply", "left leg, thigh to ankle along Y (hip +Y), +Z kneecap"),
    "head": ("head.ply", "head, Y up, +Z face forward, y=0 at the neck cut"),
}



class MeshWarning(UserWarning):
    """A mesh was usable after repair (dropped triangles or vertices, non-manifold edges)."""


@dataclass(frozen=True, eq=False)
class Mesh:
    """A validated triangle mesh.

    Attributes
    ----------
    V : (nV, 3) float64, C-contiguous
        Vertex positions (millimetres for the bundled parts).
    F : (nF, 3) int64, C-contiguous
        Triangles, counter-clockwise seen from outside.
    N : (nV, 3) float64
        Unit vertex normals (libigl, angle-weighted).
    name : str
        Part name or file name, for messages and reports.
    uv : (nF, 3, 2) float64 or None
        The file's texture coordinates of each triangle's corners (NaN where a face has none), or
        ``None``; read by ``projection.kind = "mesh_uv"``.
    """

    V: np.ndarray
    F: np.ndarray
    N: np.ndarray
    name: str = "mesh"
    uv: np.ndarray | None = None

    @property
    def n_vertices(self) -> int:
        return int(self.V.shape[0])

    @property
    def n_faces(self) -> int:
        return int(self.F.shape[0])

    def face_areas(self) -> np.ndarray:
        """(nF,) triangle areas."""
        return 0.5 * np.linalg.norm(_face_cross(self.V, self.F), axis=1)

    def mean_edge_length(self) -> float:
        e = self.V[self.F[:, [1, 2, 0]]] - self.V[self.F]
        return float(np.linalg.norm(e, axis=2).mean())


def _face_cross(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    return np.cross(b - a, c - a)


# --- building and validating ------------------------------------------------------------------


def make_mesh(V, F, name: str = "mesh", *, area_tol: float = 1e-12, uv=None) -> Mesh:
    """Validate and clean ``(V, F)`` and compute vertex normals.

    Parameters
    ----------
    V : (nV, 3) array_like of float
    F : (nF, 3) array_like of int
    name : str
        Used in messages.
    area_tol : float
        Triangles with area below ``area_tol * bbox_diagonal**2`` count as zero-area.
    uv : (nF, 3, 2) array_like of float, optional
        Texture coordinates of the corners (kept with their faces when faces are dropped).

    Raises
    ------
    MeshError
        Empty mesh, wrong shapes, NaN/Inf coordinates, negative indices or indices past the vertex
        count, nothing left after cleaning.

    Warns
    -----
    MeshWarning
        When zero-area triangles or unreferenced vertices were dropped, or edges are non-manifold.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F)
    if V.ndim != 2 or V.shape[1] != 3:
        raise MeshError(f"{name}: vertices must be an (n, 3) array, got shape {V.shape}")
    if F.ndim != 2 or F.shape[1] != 3:
        raise MeshError(f"{name}: faces must be an (m, 3) array of triangles, got shape {F.shape}")
    if V.shape[0] == 0 or F.shape[0] == 0:
        raise MeshError(f"{name}: the mesh is empty ({V.shape[0]} vertices, {F.shape[0]} faces)")
    if not np.issubdtype(F.dtype, np.integer):
        if not np.all(np.isfinite(F)) or not np.all(F == np.round(F)):
            raise MeshError(f"{name}: face indices must be integers")
    F = F.astype(np.int64)
    if uv is not None:
        uv = np.asarray(uv, dtype=np.float64)
        if uv.shape != (F.shape[0], 3, 2):
            raise MeshError(f"{name}: texture coordinates must be an (m, 3, 2) array, got shape {uv.shape}")
    bad = ~np.isfinite(V).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise MeshError(
            f"{name}: {int(bad.sum())} vertices have NaN or Inf coordinates (first: vertex {i} = {V[i].tolist()})"
        )
    if F.min() < 0 or F.max() >= V.shape[0]:
        j = int(np.flatnonzero((F < 0).any(axis=1) | (F >= V.shape[0]).any(axis=1))[0])
        raise MeshError(
            f"{name}: face {j} = {F[j].tolist()} indexes past the {V.shape[0]} vertices"
            f" (valid indices are 0..{V.shape[0] - 1})"
        )
    _check_coordinate_range(V, name)
    diag = float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))
    area2 = np.linalg.norm(_face_cross(V, F), axis=1)
    repeated = (F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 2] == F[:, 0])
    keep = (area2 > 2.0 * area_tol * max(diag, 1e-300) ** 2) & ~repeated
    notes = []
    if not keep.all():
        notes.append(f"dropped {int((~keep).sum())} zero-area triangles")
        F = F[keep]
        uv = None if uv is None else uv[keep]
        if F.shape[0] == 0:
            raise MeshError(f"{name}: every triangle has zero area; nothing to draw on")
    used = np.zeros(V.shape[0], dtype=bool)
    used[F.ravel()] = True
    if not used.all():
        notes.append(f"dropped {int((~used).sum())} unreferenced vertices")
        remap = np.cumsum(used) - 1
        V = V[used]
        F = remap[F]
    nm = count_nonmanifold_edges(F)
    if nm:
        notes.append(f"{nm} non-manifold edges (shared by more than two triangles); fields and seams may misbehave there")
    if notes:
        warn_user(f"{name}: " + "; ".join(notes), MeshWarning)
    V = np.ascontiguousarray(V)
    F = np.ascontiguousarray(F)
    return Mesh(V=V, F=F, N=vertex_normals(V, F), name=name, uv=None if uv is None else np.ascontiguousarray(uv))


#: Largest coordinate magnitude accepted: products of up to four coordinates (squared areas, the heat
#: method's time step) must stay far from float64's overflow at about 1.8e308.
COORDINATE_LIMIT = _COORDINATE_LIMIT


def _check_coordinate_range(V: np.ndarray, name: str) -> None:
    """Refuse coordinates whose products would overflow (or whose extent underflows) in float64."""
    big = np.abs(V).max(axis=1)
    if big.max() > COORDINATE_LIMIT:
        i = int(np.argmax(big))
        raise MeshError(f"{name}: vertex {i} = {V[i].tolist()} is out of range: coordinates must be within"
                        f" +-{COORDINATE_LIMIT:g} (areas would overflow); rescale the mesh")
    extent = float((V.max(axis=0) - V.min(axis=0)).max())
    if 0 < extent < 1 / COORDINATE_LIMIT:
        raise MeshError(f"{name}: the mesh is {extent:g} units across, too small to compute with"
                        f" (at least {1 / COORDINATE_LIMIT:g}); rescale the mesh")


def count_nonmanifold_edges(F: np.ndarray) -> int:
    """Number of undirected edges shared by more than two triangles."""
    e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    _, counts = np.unique(e, axis=0, return_counts=True)
    return int((counts > 2).sum())


def vertex_normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """(nV, 3) unit vertex normals from libigl, angle-weighted."""
    import igl

    N = igl.per_vertex_normals(V, F, igl.PER_VERTEX_NORMALS_WEIGHTING_TYPE_ANGLE)
    N = np.asarray(N, dtype=np.float64)
    n = np.linalg.norm(N, axis=1, keepdims=True)
    ok = (n[:, 0] > 0) & np.isfinite(n[:, 0])
    N = np.where(ok[:, None], N / np.where(ok, n[:, 0], 1.0)[:, None], np.array([0.0, 0.0, 1.0]))
    return np.ascontiguousarray(N)


# --- loading ----------------------------------------------------------------------------------


def part_path(name: str) -> Path:
    """Path of a bundled part's mesh file."""
    if name not in PARTS:
        raise MeshError(f"unknown body part {name!r}; bundled parts are: {', '.join(PARTS)}")
    return Path(str(resources.files("skinviz.data") / "meshes" / PARTS[name][0]))


def load_part(name: str) -> Mesh:
    """Load a bundled body part (see :data:`PARTS`)."""
    return make_mesh(*read_mesh_arrays(part_path(name)), name=name)


def load_mesh(path: str | Path, mm_per_unit: float = 1.0) -> Mesh:
    """Load, validate and clean a mesh file (OBJ, OFF, PLY, STL, VTK, VTP).

    ``mm_per_unit``: the file's length unit in millimetres; the mesh returned is in millimetres
    (:class:`~skinviz.params.MeshParams`), and :func:`check_mesh_size` warns when its size is
    implausible for a body part.
    """
    from skinviz.geometry.mesh_formats import read_mesh_file

    path = Path(path)
    V, F, uv = read_mesh_file(path, uv=True)
    if mm_per_unit != 1.0:
        V = np.asarray(V, dtype=np.float64) * float(mm_per_unit)
    mesh = make_mesh(V, F, name=path.name, uv=uv)
    check_mesh_size(mesh, mm_per_unit)
    return mesh


#: Longest side (mm) of a plausible body-part mesh: a fingertip to a whole body.
PLAUSIBLE_SIZE_MM = (10.0, 2500.0)
#: Units offered when a mesh's size is implausible, with their size in mm.
_UNIT_HINTS = (("m", 1000.0), ("cm", 10.0), ("in", 25.4), ("mm", 1.0))


def check_mesh_size(mesh: Mesh, mm_per_unit: float = 1.0) -> str | None:
    """Warn (:class:`MeshWarning`) when ``mesh`` (in mm) is implausibly small or large for a body
    part in the units it was read in, naming the units that would make it plausible; returns the
    warning's text (None when the size is plausible)."""
    size = float(np.max(mesh.V.max(axis=0) - mesh.V.min(axis=0)))
    lo, hi = PLAUSIBLE_SIZE_MM
    if lo <= size <= hi or size <= 0:
        return None
    raw = size / mm_per_unit
    fits = [(u, raw * f) for u, f in _UNIT_HINTS if lo <= raw * f <= hi and f != mm_per_unit]
    # prefer the units that give a size nearest a forearm's (about 250 mm)
    fits.sort(key=lambda uf: abs(np.log(uf[1] / 250.0)))
    hint = (f"if its units are {fits[0][0]}, pass --units {fits[0][0]} (or --set mesh.units={fits[0][0]}): it is then"
            f" {fits[0][1]:.4g} mm long" if fits else
            "give its size with --units unitless --set mesh.unit_mm=N (millimetres per model unit)")
    msg = (f"{mesh.name}: the mesh is {size:.4g} mm long as read, implausible for a body part"
           f" ({lo:g} to {hi:g} mm); {hint}")
    warn_user(msg, MeshWarning)
    return msg


def mesh_suffix(path: str | Path) -> str:
    """The format suffix of a mesh path; see :func:`skinviz.geometry.mesh_formats.mesh_suffix`."""
    from skinviz.geometry.mesh_formats import mesh_suffix as suffix_of

    return suffix_of(path)


def read_mesh_arrays(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read ``(V, F)`` from a mesh file without validating; polygons are fan-triangulated.

    The readers are in :mod:`skinviz.geometry.mesh_formats`; :class:`MeshError` names the file, the
    line or element and what is wrong.
    """
    from skinviz.geometry.mesh_formats import read_mesh_file

    return read_mesh_file(path)
