"""Readers of the mesh file formats: OBJ, OFF, PLY (ASCII and binary), STL (ASCII and binary), VTK, glTF.

Small NumPy parsers of our own, so that a malformed file gives a :class:`MeshError` that names the
file, the line or element and what is wrong (a count that does not match the data, an index out of
range, a truncated file ...), never a crash inside a C++ reader; polygons are fan-triangulated.
``.vtk`` and ``.vtp`` files are read with VTK, imported only when such a file is opened; glTF 2.0
(``.glb``, ``.gltf``) with pygltflib: every triangle primitive of every mesh, node transforms not
applied, positions converted from glTF's metres to millimetres and bit-identical positions welded
(glTF splits vertices along UV seams), ``TEXCOORD_0`` as the UVs. Validation
of the arrays read (NaN, ranges, degenerate triangles) is :func:`skinviz.geometry.mesh.make_mesh`'s.
"""
from __future__ import annotations

import os
import re
import struct
from pathlib import Path

import numpy as np

from skinviz.errors import SkinvizError
from skinviz.files import check_readable, read_input_file

__all__ = ["MESH_SUFFIXES", "MeshError", "mesh_suffix", "read_mesh_file"]

MESH_SUFFIXES = (".obj", ".off", ".ply", ".stl", ".vtk", ".vtp", ".glb", ".gltf")


class MeshError(SkinvizError, ValueError):
    """A mesh file or array that cannot be used, with what was wrong."""


def mesh_suffix(path: str | Path) -> str:
    """The format suffix of a mesh path (``'.ply'`` ...): the name's own, else, for a symbolic link
    whose name has none of :data:`MESH_SUFFIXES`, its target's; :class:`MeshError` if neither."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix in MESH_SUFFIXES:
        return suffix
    if path.is_symlink():
        target = Path(os.path.realpath(path)).suffix.lower()
        if target in MESH_SUFFIXES:
            return target
    said = f"format {suffix!r}" if suffix else "format (the file name has no suffix)"
    raise MeshError(f"{path}: unsupported mesh {said}; use one of {', '.join(MESH_SUFFIXES)}")


def read_mesh_file(path: str | Path, *, uv: bool = False):
    """Read ``(V, F)`` from a mesh file without validating; polygons are fan-triangulated.

    The format is the file name's suffix (a symbolic link's own name first, then its target's).
    Raises :class:`MeshError` for an unknown suffix, a missing or unreadable file, a folder, FIFO
    or device, an empty file and every malformed file, naming the line or element.

    With ``uv`` it returns ``(V, F, UV)``: ``UV`` (nF, 3, 2) float64 the texture coordinates of each
    triangle's corners (OBJ ``vt``; PLY per-vertex ``s, t``, ``u, v``, ``texture_u, texture_v`` or
    ``texture_s, texture_t``), NaN for faces that have none, or ``None`` when the file has none.
    """
    out = _read_any(path)
    if uv:
        return out if len(out) == 3 else (out[0], out[1], None)
    return out[0], out[1]


def _read_any(path: str | Path):
    path = Path(path)
    suffix = mesh_suffix(path)
    if suffix in (".vtk", ".vtp"):  # VTK opens the file itself
        if check_readable(path, what="mesh file", error=MeshError).st_size == 0:
            raise MeshError(f"{path}: the file is empty")
        data = b""
        if not os.access(path, os.R_OK):
            raise MeshError(f"{path}: permission denied; check the permissions of the file and its folders")
    else:
        data = read_input_file(path, what="mesh file", error=MeshError)
        if not data.strip():
            raise MeshError(f"{path}: the file is empty")
    reader = {".obj": _read_obj, ".off": _read_off, ".ply": _read_ply, ".stl": _read_stl, ".glb": _read_gltf,
              ".gltf": _read_gltf}.get(suffix, _read_vtk)
    try:
        return reader(data, path)
    except MeshError:
        raise
    except (ValueError, IndexError, struct.error, UnicodeDecodeError, OverflowError) as exc:
        raise MeshError(f"{path}: malformed {suffix[1:].upper()} file ({exc})") from exc


def _fan(polys: list[list[int]]) -> np.ndarray:
    tris = [(p[0], p[i], p[i + 1]) for p in polys for i in range(1, len(p) - 1)]
    return np.array(tris, dtype=np.int64).reshape(-1, 3)


def _read_obj(data: bytes, path: Path):
    verts, polys, lines, tex, tpolys = [], [], [], [], []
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
        elif parts[0] == "vt":
            try:
                tex.append([float(x) for x in parts[1:3]] + [0.0] * max(0, 3 - len(parts)))
            except ValueError:
                raise MeshError(f"{path}:{lineno}: texture coordinates are not numbers: {raw.strip()!r}") from None
        elif parts[0] == "f":
            try:
                idx = [int(tok.split("/")[0]) for tok in parts[1:]]
                tidx = [tok.split("/")[1] if tok.count("/") >= 1 else "" for tok in parts[1:]]
                tidx = [int(t) for t in tidx] if all(tidx) else None
            except ValueError:
                raise MeshError(f"{path}:{lineno}: face indices are not integers: {raw.strip()!r}") from None
            if len(idx) < 3:
                raise MeshError(f"{path}:{lineno}: a face needs at least 3 vertices: {raw.strip()!r}")
            polys.append(_obj_indices(idx, len(verts), path, lineno, raw))
            tpolys.append(None if tidx is None else _obj_indices(tidx, len(tex), path, lineno, raw))
            lines.append(lineno)
    n = len(verts)
    for poly, lineno in zip(polys, lines):
        if max(poly) >= n:
            raise MeshError(f"{path}:{lineno}: face index {max(poly) + 1} indexes past the {n} vertices of the file"
                            f" (OBJ indices run from 1 to {n})")
    V, F = np.array(verts, dtype=np.float64).reshape(-1, 3), _fan(polys)
    if not any(t is not None for t in tpolys):
        return V, F, None
    # a face whose vt indices point past the file's vt lines has no texture coordinates (NaN): the
    # geometry stays usable, and projection.kind = mesh_uv says that faces lack them
    T = np.vstack([np.array(tex, dtype=np.float64).reshape(-1, 2), [[np.nan, np.nan]]])
    nt = len(tex)
    TF = _fan([tp if tp is not None and max(tp) < nt else [nt] * len(p) for tp, p in zip(tpolys, polys)])
    return V, F, T[TF]


def _obj_indices(idx: list[int], n: int, path: Path, lineno: int, raw: str) -> list[int]:
    """0-based indices of one OBJ face: OBJ counts from 1, and a negative index counts back from the
    last vertex read so far (-1 is that vertex)."""
    out = []
    for i in idx:
        if i == 0:
            raise MeshError(f"{path}:{lineno}: face index 0 is invalid: OBJ indices start at 1 (or count back"
                            f" from -1, the last vertex read); {raw.strip()!r}")
        if i < 0 and n + i < 0:
            raise MeshError(f"{path}:{lineno}: face index {i} counts back past the first vertex (only {n} vertices"
                            f" before this line): {raw.strip()!r}")
        out.append(i - 1 if i > 0 else n + i)
    return out


def _tokens_no_comments(data: bytes) -> list[str]:
    text = data.decode("utf-8", errors="replace")
    return [ln.split("#", 1)[0] for ln in text.splitlines()]


def _read_off(data: bytes, path: Path):
    lines = [ln.split() for ln in _tokens_no_comments(data)]
    lines = [ln for ln in lines if ln]
    if not lines or not lines[0][0].upper().endswith("OFF"):
        raise MeshError(f"{path}: not an OFF file (no 'OFF' header)")
    head = lines[0][1:] or (lines[1] if len(lines) > 1 else [])
    body = lines[1:] if lines[0][1:] else lines[2:]
    try:
        nv, nf = int(head[0]), int(head[1])
    except (IndexError, ValueError):
        raise MeshError(f"{path}: the OFF header needs the vertex and face counts, got {' '.join(head)!r}") from None
    if nv < 0 or nf < 0 or len(body) < nv + nf:
        raise MeshError(f"{path}: header promises {nv} vertices and {nf} faces but the file has {len(body)} data lines")
    for k, ln in enumerate(body[:nv]):
        if len(ln) < 3:
            raise MeshError(f"{path}: vertex {k} needs 3 coordinates: {' '.join(ln)!r}")
    try:
        V = np.array([[float(x) for x in ln[:3]] for ln in body[:nv]], dtype=np.float64).reshape(-1, 3)
    except ValueError:
        raise MeshError(f"{path}: vertex coordinates are not numbers (do the header's counts, {nv} vertices"
                        f" and {nf} faces, match the data?)") from None
    polys = []
    for k, ln in enumerate(body[nv : nv + nf]):
        try:
            cnt = int(ln[0])
            poly = [int(x) for x in ln[1 : cnt + 1]]
        except ValueError:
            raise MeshError(f"{path}: face {k} is not a count and integer indices: {' '.join(ln)!r} (do the header's"
                            f" counts, {nv} vertices and {nf} faces, match the data?)") from None
        if cnt < 3 or len(poly) < cnt:
            raise MeshError(f"{path}: face {k} is malformed: {' '.join(ln)!r} (a face is a count of at least 3 and"
                            f" that many indices; do the header's counts, {nv} vertices and {nf} faces, match the"
                            " data?)")
        polys.append(poly)
    return V, _fan(polys)


_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
    "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}


def _read_ply(data: bytes, path: Path):
    fmt, elements, body = _ply_header(data, path)
    counts = ", ".join(f"{name} {count}" for name, count, _ in elements)
    if fmt == "ascii":
        V, F, uv = _ply_ascii(body, elements, path, counts)
    else:
        V, F, uv = _ply_binary(body, elements, "<" if fmt == "binary_little_endian" else ">", path, counts)
    if V is None or F is None:
        raise MeshError(f"{path}: PLY file has no vertex or no face element")
    return V, F, (None if uv is None else uv[F])


#: PLY vertex properties read as texture coordinates, in order of preference.
_PLY_UV_NAMES = (("s", "t"), ("u", "v"), ("texture_u", "texture_v"), ("texture_s", "texture_t"))


def _ply_header(data: bytes, path: Path):
    """``(format, [[name, count, properties]], body bytes)`` of a PLY file."""
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise MeshError(f"{path}: not a PLY file (missing 'ply' magic or 'end_header')")
    nl = data.find(b"\n", end)
    header = data[:end].decode("ascii", errors="replace").splitlines()
    body = data[nl + 1 :] if nl >= 0 else b""
    fmt, elements = None, []
    for lineno, ln in enumerate(header, 1):
        p = ln.split()
        if not p:
            continue
        if p[0] == "format":
            fmt = p[1] if len(p) > 1 else None
        elif p[0] == "element":
            if len(p) < 3 or not p[2].isdigit():
                raise MeshError(f"{path}: header line {lineno}: expected 'element NAME COUNT', got {ln.strip()!r}")
            elements.append([p[1], int(p[2]), []])
        elif p[0] == "property":
            if not elements:
                raise MeshError(f"{path}: PLY property before any element")
            if len(p) < 3 or (p[1] == "list" and len(p) < 5):
                raise MeshError(f"{path}: header line {lineno}: malformed property {ln.strip()!r}")
            if p[1] == "list":
                elements[-1][2].append((p[4], "list", _ply_type(p[2], path), _ply_type(p[3], path)))
            else:
                elements[-1][2].append((p[2], _ply_type(p[1], path), None, None))
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise MeshError(f"{path}: unsupported PLY format {fmt!r}")
    return fmt, elements, body


def _ply_vertices(name_rows: list[str], cols, path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    """Positions and per-vertex texture coordinates (``None`` when the element has none)."""
    if not all(c in name_rows for c in "xyz"):
        raise MeshError(f"{path}: PLY vertex element lacks x, y, z (it has {', '.join(name_rows)})")
    V = np.column_stack([np.asarray(cols[name_rows.index(c)], dtype=np.float64) for c in "xyz"]).reshape(-1, 3)
    for a, b in _PLY_UV_NAMES:
        if a in name_rows and b in name_rows:
            return V, np.column_stack([np.asarray(cols[name_rows.index(c)], dtype=np.float64) for c in (a, b)])
    return V, None


def _ply_ascii(body: bytes, elements, path: Path, counts: str):
    toks = body.decode("ascii", errors="replace").split()
    pos, V, F, face_rows, uv = 0, None, None, None, None
    for name, count, props in elements:
        rows = []
        for k in range(count):
            row = []
            try:
                for _pname, kind, _ctype, _itype in props:
                    if kind == "list":
                        n = int(toks[pos])
                        pos += 1
                        if n < 0 or pos + n > len(toks):
                            raise IndexError
                        row.append([float(t) for t in toks[pos : pos + n]])
                        pos += n
                    else:
                        row.append(float(toks[pos]))
                        pos += 1
            except IndexError:
                raise MeshError(f"{path}: PLY data ends early in element {name!r} (row {k} of {count}): the header's"
                                f" counts ({counts}) promise more data than the file has") from None
            except ValueError:
                raise MeshError(f"{path}: PLY element {name!r} row {k}: cannot read {toks[pos]!r} as the header's"
                                f" property types say (do its counts, {counts}, match the data?)") from None
            rows.append(row)
        if name == "vertex":
            V, uv = _ply_vertices([p[0] for p in props], list(zip(*rows)) if rows else [[]] * len(props), path)
        elif name == "face":
            lists = [k for k, p in enumerate(props) if p[1] == "list"]
            if not lists:
                raise MeshError(f"{path}: PLY face element has no list property (its vertex indices)")
            face_rows = [r[lists[0]] for r in rows]
    if pos < len(toks):
        raise MeshError(f"{path}: {len(toks) - pos} values are left after the elements the header declares"
                        f" ({counts}): the counts do not match the data")
    if face_rows is not None:
        F = _ply_faces(face_rows, path, counts)
    return V, F, uv


def _ply_faces(polys: list, path: Path, counts: str) -> np.ndarray:
    out = []
    for k, p in enumerate(polys):
        if len(p) < 3:
            raise MeshError(f"{path}: PLY face {k} has {len(p)} vertices; a face needs at least 3 (do the header's"
                            f" counts, {counts}, match the data?)")
        if any(x != int(x) for x in p):
            raise MeshError(f"{path}: PLY face {k} has indices that are not integers: {p}")
        out.append([int(x) for x in p])
    return _fan(out)


def _ply_binary(body: bytes, elements, order: str, path: Path, counts: str):
    off, V, F, uv = 0, None, None, None
    for name, count, props in elements:
        if all(p[1] != "list" for p in props):
            dt = np.dtype([(p[0], order + p[1]) for p in props])
            if off + count * dt.itemsize > len(body):
                raise MeshError(f"{path}: PLY data ends early in element {name!r}: the header's counts ({counts})"
                                " promise more data than the file has")
            arr = np.frombuffer(body, dtype=dt, count=count, offset=off)
            off += count * dt.itemsize
            if name == "vertex":
                V, uv = _ply_vertices([p[0] for p in props], [arr[p[0]] for p in props], path)
        else:
            polys, off = _ply_binary_lists(body, off, count, props, order, path, name, counts)
            if name == "face":
                F = polys
    rest = body[off:]
    if rest.strip(b"\r\n\t \0"):
        raise MeshError(f"{path}: {len(rest)} bytes are left after the elements the header declares ({counts}):"
                        " the counts do not match the data")
    return V, F, uv


def _ply_type(t: str, path: Path) -> str:
    if t not in _PLY_TYPES:
        raise MeshError(f"{path}: unknown PLY type {t!r}")
    return _PLY_TYPES[t]


def _ply_binary_lists(body, off, count, props, order, path, name="face", counts=""):
    """Parse an element with a list property (faces); a fast path when all lists have one length."""
    if len(props) == 1:
        _, _, ctype, itype = props[0]
        csize = np.dtype(ctype).itemsize
        if count > 0 and off + csize <= len(body):
            n = int(np.frombuffer(body, dtype=order + ctype, count=1, offset=off)[0])
            dt = np.dtype([("n", order + ctype), ("i", order + itype, (n,))])
            if n >= 3 and off + count * dt.itemsize <= len(body):
                arr = np.frombuffer(body, dtype=dt, count=count, offset=off)
                if np.all(arr["n"] == n):
                    idx = arr["i"].astype(np.int64)
                    tris = np.concatenate([idx[:, [0, k, k + 1]] for k in range(1, n - 1)], axis=0)
                    return tris, off + count * dt.itemsize
    early = MeshError(f"{path}: PLY data ends early in element {name!r}: the header's counts ({counts}) promise"
                      " more data than the file has")
    polys = []
    for _ in range(count):
        row = None
        for _pname, kind, ctype, itype in props:
            if kind == "list":
                if off + np.dtype(ctype).itemsize > len(body):
                    raise early
                n = int(np.frombuffer(body, dtype=order + ctype, count=1, offset=off)[0])
                off += np.dtype(ctype).itemsize
                if n < 0 or off + n * np.dtype(itype).itemsize > len(body):
                    raise early
                vals = np.frombuffer(body, dtype=order + itype, count=n, offset=off)
                off += n * np.dtype(itype).itemsize
                if row is None:
                    row = [int(v) for v in vals]
            else:
                off += np.dtype(kind).itemsize
        if off > len(body):
            raise early
        if row is None or len(row) < 3:
            raise MeshError(f"{path}: PLY face with fewer than 3 vertices (do the header's counts, {counts},"
                            " match the data?)")
        polys.append(row)
    return _fan(polys), off


def _read_stl(data: bytes, path: Path):
    n = struct.unpack_from("<I", data, 80)[0] if len(data) >= 84 else None
    if n is not None and 84 + 50 * n == len(data):
        dt = np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
        tri = np.frombuffer(data, dtype=dt, count=n, offset=84)["v"].astype(np.float64)
        return _weld(tri.reshape(-1, 3))
    text = data.decode("ascii", errors="replace")
    if not text.lstrip().lower().startswith("solid"):
        size = f"a binary STL of {n} triangles has {84 + 50 * n} bytes, this file {len(data)}" if n is not None \
            else f"{len(data)} bytes is less than a binary STL's 84-byte header"
        raise MeshError(f"{path}: neither a binary STL ({size}) nor an ASCII STL (which starts with 'solid');"
                        " the file is truncated or not an STL")
    nums = re.findall(r"^\s*vertex\s+(\S+)\s+(\S+)\s+(\S+)", text, flags=re.M)
    if len(nums) % 3:
        raise MeshError(f"{path}: ASCII STL has {len(nums)} vertices, not a multiple of 3 (truncated?)")
    facets = len(re.findall(r"^\s*facet\b", text, flags=re.M))
    if facets > len(re.findall(r"^\s*endfacet\b", text, flags=re.M)):
        raise MeshError(f"{path}: ASCII STL ends inside facet {facets} (no 'endfacet'): the file is truncated")
    try:
        P = np.array(nums, dtype=np.float64).reshape(-1, 3)
    except ValueError:
        bad = next(v for row in nums for v in row if not _is_float(v))
        raise MeshError(f"{path}: ASCII STL vertex coordinate {bad!r} is not a number") from None
    return _weld(P)


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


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
        raise MeshError(f"{path}: VTK could not read any polygons from this file; is it a complete VTK"
                        " PolyData file?")
    tri = vtkTriangleFilter()
    tri.SetInputData(poly)
    tri.PassVertsOff()
    tri.PassLinesOff()
    tri.Update()
    out = tri.GetOutput()
    V = vtk_to_numpy(out.GetPoints().GetData()).astype(np.float64)
    conn = vtk_to_numpy(out.GetPolys().GetConnectivityArray()).astype(np.int64)
    return V, conn.reshape(-1, 3)


#: glTF accessor component types and element sizes.
_GLTF_COMPONENTS = {5120: "i1", 5121: "u1", 5122: "i2", 5123: "u2", 5125: "u4", 5126: "f4"}
_GLTF_TYPES = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}
#: glTF lengths are metres; skinviz's meshes are millimetres.
_GLTF_MM_PER_M = 1000.0


def _read_gltf(data: bytes, path: Path):
    import pygltflib

    try:
        if path.suffix.lower() == ".glb":
            g = pygltflib.GLTF2.load_from_bytes(data)
        else:
            g = pygltflib.GLTF2().from_json(data.decode("utf-8"))
            g._path = path.parent  # external buffers are relative to the file
            g.convert_buffers(pygltflib.BufferFormat.BINARYBLOB)
    except MeshError:
        raise
    except Exception as exc:  # pygltflib raises whatever its parser meets
        raise MeshError(f"{path}: not a readable glTF 2.0 file ({type(exc).__name__}: {exc})") from None
    blob = g.binary_blob() or b""

    def read(index: int, what: str) -> np.ndarray:
        acc = g.accessors[index]
        if acc.bufferView is None or acc.componentType not in _GLTF_COMPONENTS or acc.type not in _GLTF_TYPES:
            raise MeshError(f"{path}: glTF accessor {index} ({what}) is sparse or of an unsupported type")
        view = g.bufferViews[acc.bufferView]
        k = _GLTF_TYPES[acc.type]
        dt = np.dtype("<" + _GLTF_COMPONENTS[acc.componentType])
        stride = view.byteStride or k * dt.itemsize
        start = (view.byteOffset or 0) + (acc.byteOffset or 0)
        if acc.count and start + stride * (acc.count - 1) + k * dt.itemsize > len(blob):
            raise MeshError(f"{path}: glTF accessor {index} ({what}) reaches past the end of its buffer")
        rows = np.lib.stride_tricks.as_strided(np.frombuffer(blob, dtype=np.uint8, offset=start),
                                               shape=(acc.count, k * dt.itemsize), strides=(stride, 1))
        out = np.ascontiguousarray(rows).view(dt).reshape(acc.count, k).astype(np.float64)
        if acc.normalized and dt.kind == "u":
            out /= float(np.iinfo(dt).max)
        return out

    Vs, Fs, UVs, n, any_uv = [], [], [], 0, False
    for mesh in g.meshes:
        for prim in mesh.primitives:
            if prim.mode not in (None, 4):
                raise MeshError(f"{path}: glTF primitive of mesh {mesh.name!r} has mode {prim.mode}; only"
                                " triangles (mode 4) are read")
            if prim.attributes.POSITION is None:
                raise MeshError(f"{path}: glTF primitive of mesh {mesh.name!r} has no POSITION")
            V = read(prim.attributes.POSITION, "POSITION")[:, :3] * _GLTF_MM_PER_M
            F = (read(prim.indices, "indices").astype(np.int64).reshape(-1, 3) if prim.indices is not None
                 else np.arange(V.shape[0] - V.shape[0] % 3, dtype=np.int64).reshape(-1, 3))
            if F.size and F.max() >= V.shape[0]:
                raise MeshError(f"{path}: glTF indices of mesh {mesh.name!r} reach past its {V.shape[0]} vertices")
            if prim.attributes.TEXCOORD_0 is not None:
                uv = read(prim.attributes.TEXCOORD_0, "TEXCOORD_0")[:, :2]
                uv[:, 1] = 1.0 - uv[:, 1]  # glTF's v runs down the image, ours up
                UVs.append(uv[F])
                any_uv = True
            else:
                UVs.append(np.full((F.shape[0], 3, 2), np.nan))
            Vs.append(V)
            Fs.append(F + n)
            n += V.shape[0]
    if not Vs:
        raise MeshError(f"{path}: the glTF file has no meshes")
    # glTF splits vertices along UV seams; weld bit-identical positions back into one surface (the
    # corners keep their UVs)
    V, inv = np.unique(np.vstack(Vs), axis=0, return_inverse=True)
    return V, inv.reshape(-1)[np.vstack(Fs)], (np.concatenate(UVs) if any_uv else None)
