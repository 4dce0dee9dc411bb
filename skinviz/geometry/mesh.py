"""Triangle meshes: loading, validation, cleaning and vertex normals.

The readers for OBJ, OFF, PLY (ASCII and binary) and STL (ASCII and binary) are small NumPy parsers
of our own, so that a malformed file gives an error that names the file, the line or element and
what is wrong, never a crash inside a C++ reader; polygons are fan-triangulated. ``.vtk`` and
``.vtp`` files are read with VTK, imported only when such a file is opened.

Vertex normals come from libigl's ``per_vertex_normals`` with **angle weighting** (each incident
face normal weighted by the face's interior angle at the vertex, Thuermer & Wuethrich 1998), which,
unlike area weighting, does not depend on how the surface around a vertex is tessellated.
"""
from __future__ import annotations

import re
import struct
import warnings
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

#: Bundled body parts: name -> (file in skinviz.data/meshes, description).
PARTS = {
    "hand": ("hand.ply", "left hand, wrist cut at y=0, +Y to the middle finger, back of hand +Z"),
    "foot": ("foot.ply", "left foot, sole at y=0, +Z toes, big toe at -X"),
    "arm": ("forearm.ply", "left forearm, Y through elbow (+Y) and wrist (-Y) cut centres, +Z palm side"),
    "leg": ("leg.ply", "left leg, thigh to ankle along Y (hip +Y), +Z kneecap"),
    "head": ("head.ply", "head, Y up, +Z face forward, y=0 at the neck cut"),
}

MESH_SUFFIXES = (".obj", ".off", ".ply", ".stl", ".vtk", ".vtp")


class MeshError(ValueError):
    """A mesh file or array that cannot be used, with what was wrong."""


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
    """

    V: np.ndarray
    F: np.ndarray
    N: np.ndarray
    name: str = "mesh"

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


def make_mesh(V, F, name: str = "mesh", *, area_tol: float = 1e-12) -> Mesh:
    """Validate and clean ``(V, F)`` and compute vertex normals.

    Parameters
    ----------
    V : (nV, 3) array_like of float
    F : (nF, 3) array_like of int
    name : str
        Used in messages.
    area_tol : float
        Triangles with area below ``area_tol * bbox_diagonal**2`` count as zero-area.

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
    diag = float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))
    area2 = np.linalg.norm(_face_cross(V, F), axis=1)
    repeated = (F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 2] == F[:, 0])
    keep = (area2 > 2.0 * area_tol * max(diag, 1e-300) ** 2) & ~repeated
    notes = []
    if not keep.all():
        notes.append(f"dropped {int((~keep).sum())} zero-area triangles")
        F = F[keep]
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
        warnings.warn(f"{name}: " + "; ".join(notes), MeshWarning, stacklevel=2)
    V = np.ascontiguousarray(V)
    F = np.ascontiguousarray(F)
    return Mesh(V=V, F=F, N=vertex_normals(V, F), name=name)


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


def load_mesh(path: str | Path) -> Mesh:
    """Load, validate and clean a mesh file (OBJ, OFF, PLY, STL, VTK, VTP)."""
    path = Path(path)
    return make_mesh(*read_mesh_arrays(path), name=path.name)


def read_mesh_arrays(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read ``(V, F)`` from a mesh file without validating; polygons are fan-triangulated."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in MESH_SUFFIXES:
        raise MeshError(f"{path}: unsupported mesh format {suffix!r}; use one of {', '.join(MESH_SUFFIXES)}")
    if not path.is_file():
        raise MeshError(f"{path}: no such file")
    data = path.read_bytes()
    reader = {".obj": _read_obj, ".off": _read_off, ".ply": _read_ply, ".stl": _read_stl}.get(suffix, _read_vtk)
    try:
        return reader(data, path)
    except MeshError:
        raise
    except (ValueError, IndexError, struct.error, UnicodeDecodeError) as exc:
        raise MeshError(f"{path}: malformed {suffix[1:].upper()} file ({exc})") from exc


def _fan(polys: list[list[int]]) -> np.ndarray:
    tris = [(p[0], p[i], p[i + 1]) for p in polys for i in range(1, len(p) - 1)]
    return np.array(tris, dtype=np.int64).reshape(-1, 3)


def _read_obj(data: bytes, path: Path):
    verts, polys = [], []
    for lineno, raw in enumerate(data.decode("utf-8", errors="replace").splitlines(), 1):
        parts = raw.split()
        if not parts:
            continue
        if parts[0] == "v":
            if len(parts) < 4:
                raise MeshError(f"{path}:{lineno}: vertex needs 3 coordinates: {raw.strip()!r}")
            try:
                verts.append([float(x) for x in parts[1:4]])
            except ValueError:
                raise MeshError(f"{path}:{lineno}: vertex coordinates are not numbers: {raw.strip()!r}") from None
        elif parts[0] == "f":
            try:
                idx = [int(tok.split("/")[0]) for tok in parts[1:]]
            except ValueError:
                raise MeshError(f"{path}:{lineno}: face indices are not integers: {raw.strip()!r}") from None
            if len(idx) < 3:
                raise MeshError(f"{path}:{lineno}: a face needs at least 3 vertices: {raw.strip()!r}")
            n = len(verts)
            # OBJ is 1-based; negative indices count back from the last vertex read so far.
            polys.append([i - 1 if i > 0 else n + i if i < 0 else -(2**40) for i in idx])
    return np.array(verts, dtype=np.float64).reshape(-1, 3), _fan(polys)


def _tokens_no_comments(data: bytes) -> list[str]:
    text = data.decode("utf-8", errors="replace")
    return [ln.split("#", 1)[0] for ln in text.splitlines()]


def _read_off(data: bytes, path: Path):
    lines = [ln.split() for ln in _tokens_no_comments(data)]
    lines = [ln for ln in lines if ln]
    if not lines or not lines[0][0].upper().endswith("OFF"):
        raise MeshError(f"{path}: not an OFF file (no 'OFF' header)")
    head = lines[0][1:] or lines[1]
    body = lines[1:] if lines[0][1:] else lines[2:]
    nv, nf = int(head[0]), int(head[1])
    if nv < 0 or nf < 0 or len(body) < nv + nf:
        raise MeshError(f"{path}: header promises {nv} vertices and {nf} faces but the file has {len(body)} data lines")
    V = np.array([[float(x) for x in ln[:3]] for ln in body[:nv]], dtype=np.float64).reshape(-1, 3)
    polys = []
    for k, ln in enumerate(body[nv : nv + nf]):
        cnt = int(ln[0])
        if cnt < 3 or len(ln) < cnt + 1:
            raise MeshError(f"{path}: face {k} is malformed: {' '.join(ln)!r}")
        polys.append([int(x) for x in ln[1 : cnt + 1]])
    return V, _fan(polys)


_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
    "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}


def _read_ply(data: bytes, path: Path):
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise MeshError(f"{path}: not a PLY file (missing 'ply' magic or 'end_header')")
    nl = data.find(b"\n", end)
    header = data[:end].decode("ascii", errors="replace").splitlines()
    body = data[nl + 1 :] if nl >= 0 else b""
    fmt, elements = None, []
    for ln in header:
        p = ln.split()
        if not p:
            continue
        if p[0] == "format":
            fmt = p[1]
        elif p[0] == "element":
            elements.append([p[1], int(p[2]), []])
        elif p[0] == "property":
            if not elements:
                raise MeshError(f"{path}: PLY property before any element")
            if p[1] == "list":
                elements[-1][2].append((p[4], "list", _ply_type(p[2], path), _ply_type(p[3], path)))
            else:
                elements[-1][2].append((p[2], _ply_type(p[1], path), None, None))
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise MeshError(f"{path}: unsupported PLY format {fmt!r}")
    V = F = None
    if fmt == "ascii":
        toks = body.decode("ascii", errors="replace").split()
        pos = 0
        for name, count, props in elements:
            rows = []
            for _ in range(count):
                row = []
                for pname, kind, ctype, itype in props:
                    if kind == "list":
                        n = int(toks[pos]); pos += 1
                        row.append([float(t) for t in toks[pos : pos + n]]); pos += n
                    else:
                        row.append(float(toks[pos])); pos += 1
                rows.append(row)
            if name == "vertex":
                names = [p[0] for p in props]
                V = np.array([[r[names.index(c)] for c in "xyz"] for r in rows], dtype=np.float64).reshape(-1, 3)
            elif name == "face":
                li = [k for k, p in enumerate(props) if p[1] == "list"][0]
                F = _fan([[int(x) for x in r[li]] for r in rows])
        if pos > len(toks):
            raise MeshError(f"{path}: PLY data ends early")
    else:
        order = "<" if fmt == "binary_little_endian" else ">"
        off = 0
        for name, count, props in elements:
            if all(p[1] != "list" for p in props):
                dt = np.dtype([(p[0], order + p[1]) for p in props])
                if off + count * dt.itemsize > len(body):
                    raise MeshError(f"{path}: PLY data ends early in element {name!r}")
                arr = np.frombuffer(body, dtype=dt, count=count, offset=off)
                off += count * dt.itemsize
                if name == "vertex":
                    try:
                        V = np.stack([arr[c].astype(np.float64) for c in "xyz"], axis=1)
                    except (KeyError, ValueError):
                        raise MeshError(f"{path}: PLY vertex element lacks x, y, z") from None
            else:
                polys, off = _ply_binary_lists(body, off, count, props, order, path)
                if name == "face":
                    F = polys
    if V is None or F is None:
        raise MeshError(f"{path}: PLY file has no vertex or no face element")
    return V, F


def _ply_type(t: str, path: Path) -> str:
    if t not in _PLY_TYPES:
        raise MeshError(f"{path}: unknown PLY type {t!r}")
    return _PLY_TYPES[t]


def _ply_binary_lists(body, off, count, props, order, path):
    """Parse an element with a list property (faces); a fast path when all lists have one length."""
    if len(props) == 1:
        _, _, ctype, itype = props[0]
        csize, isize = np.dtype(ctype).itemsize, np.dtype(itype).itemsize
        if count > 0 and off + csize <= len(body):
            n = int(np.frombuffer(body, dtype=order + ctype, count=1, offset=off)[0])
            dt = np.dtype([("n", order + ctype), ("i", order + itype, (n,))])
            if n >= 3 and off + count * dt.itemsize <= len(body):
                arr = np.frombuffer(body, dtype=dt, count=count, offset=off)
                if np.all(arr["n"] == n):
                    idx = arr["i"].astype(np.int64)
                    tris = np.concatenate([idx[:, [0, k, k + 1]] for k in range(1, n - 1)], axis=0)
                    return tris, off + count * dt.itemsize
    polys = []
    for _ in range(count):
        row = None
        for pname, kind, ctype, itype in props:
            if kind == "list":
                n = int(np.frombuffer(body, dtype=order + ctype, count=1, offset=off)[0])
                off += np.dtype(ctype).itemsize
                vals = np.frombuffer(body, dtype=order + itype, count=n, offset=off)
                off += n * np.dtype(itype).itemsize
                if row is None:
                    row = [int(v) for v in vals]
            else:
                off += np.dtype(kind).itemsize
        if row is None or len(row) < 3:
            raise MeshError(f"{path}: PLY face with fewer than 3 vertices")
        polys.append(row)
    return _fan(polys), off


def _read_stl(data: bytes, path: Path):
    if len(data) >= 84:
        n = struct.unpack_from("<I", data, 80)[0]
        if 84 + 50 * n == len(data):
            dt = np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
            tri = np.frombuffer(data, dtype=dt, count=n, offset=84)["v"].astype(np.float64)
            return _weld(tri.reshape(-1, 3))
    text = data.decode("ascii", errors="replace")
    if not text.lstrip().lower().startswith("solid"):
        raise MeshError(f"{path}: neither a binary STL (size does not match its triangle count) nor an ASCII STL")
    nums = re.findall(r"^\s*vertex\s+(\S+)\s+(\S+)\s+(\S+)", text, flags=re.M)
    if len(nums) % 3:
        raise MeshError(f"{path}: ASCII STL has {len(nums)} vertices, not a multiple of 3")
    return _weld(np.array(nums, dtype=np.float64).reshape(-1, 3))


def _weld(P: np.ndarray):
    """Merge bit-identical STL corner positions into shared vertices."""
    if P.shape[0] == 0:
        return P.reshape(0, 3), np.zeros((0, 3), dtype=np.int64)
    V, inv = np.unique(P, axis=0, return_inverse=True)
    return V, inv.reshape(-1, 3).astype(np.int64)


def _read_vtk(data: bytes, path: Path):
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkCommonCore import vtkLogger
    from vtkmodules.vtkFiltersCore import vtkTriangleFilter
    from vtkmodules.vtkIOLegacy import vtkPolyDataReader
    from vtkmodules.vtkIOXML import vtkXMLPolyDataReader

    vtkLogger.SetStderrVerbosity(vtkLogger.VERBOSITY_OFF)
    reader = vtkXMLPolyDataReader() if path.suffix.lower() == ".vtp" else vtkPolyDataReader()
    reader.SetFileName(str(path))
    reader.Update()
    poly = reader.GetOutput()
    if poly is None or poly.GetPoints() is None or poly.GetNumberOfPolys() == 0:
        raise MeshError(f"{path}: VTK could not read any polygons from this file")
    tri = vtkTriangleFilter()
    tri.SetInputData(poly)
    tri.PassVertsOff()
    tri.PassLinesOff()
    tri.Update()
    out = tri.GetOutput()
    V = vtk_to_numpy(out.GetPoints().GetData()).astype(np.float64)
    conn = vtk_to_numpy(out.GetPolys().GetConnectivityArray()).astype(np.int64)
    return V, conn.reshape(-1, 3)
