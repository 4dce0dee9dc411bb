"""Readers of the mesh file formats: OBJ, OFF, PLY (ASCII and binary), STL (ASCII and binary), VTK, glTF.

Small NumPy parsers of our own, so that a malformed file gives a :class:`MeshError` that names the
file, the line or element and what is wrong (a count that does not match the data, an index out of
range, a truncated file ...), never a crash inside a C++ reader; polygons are fan-triangulated.
Before a file is read its size is checked against the memory its parse needs
(:mod:`skinviz.geometry.mesh_limits`); FIFOs, devices and folders are refused unopened; text
formats may start with a UTF-8 byte-order mark. ``.vtk`` and ``.vtp`` files have their header's
counts checked, then are read by VTK in a child process (:mod:`skinviz.geometry.vtk_reader`);
glTF 2.0 (``.glb``, ``.gltf``) by :mod:`skinviz.geometry.gltf`. Validation of the arrays read
(NaN, ranges, degenerate triangles) is :func:`skinviz.geometry.mesh.make_mesh`'s.
"""
from __future__ import annotations

import os
import re
import struct
from pathlib import Path

import numpy as np

from skinviz.errors import SkinvizError
from skinviz.files import check_readable, read_input_file
from skinviz.geometry.mesh_limits import MAX_MESH_BYTES, check_mesh_size, check_vtk_header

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
    st = check_readable(path, what="mesh file", error=MeshError)
    check_mesh_size(path, suffix, st.st_size, MeshError)
    data = read_input_file(path, what="mesh file", error=MeshError, limit=MAX_MESH_BYTES)
    if not data.strip():
        raise MeshError(f"{path}: the file is empty")
    reader = {".obj": _read_obj, ".off": _read_off, ".ply": _read_ply, ".stl": _read_stl, ".glb": _read_gltf,
              ".gltf": _read_gltf}.get(suffix, _read_vtk)
    try:
        return reader(data, path)
    except MeshError:
        raise
    except (ValueError, IndexError, TypeError, struct.error, UnicodeDecodeError, OverflowError) as exc:
        raise MeshError(f"{path}: malformed {suffix[1:].upper()} file ({exc})") from exc


def _text(data: bytes) -> str:
    """A text format's bytes as text: UTF-8 (a byte-order mark dropped), undecodable bytes replaced."""
    return data.decode("utf-8-sig", errors="replace")


def _fan(polys: list[list[int]]) -> np.ndarray:
    tris = [(p[0], p[i], p[i + 1]) for p in polys for i in range(1, len(p) - 1)]
    return np.array(tris, dtype=np.int64).reshape(-1, 3)


def _read_obj(data: bytes, path: Path):
    verts, polys, lines, tex, tpolys = [], [], [], [], []
    for lineno, raw in enumerate(_text(data).splitlines(), 1):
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
    text = _text(data)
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
    for name, count, props in elements:  # every row takes bytes of the file: bound the loops before them
        if count and not props:
            raise MeshError(f"{path}: PLY element {name!r} has {count} rows but no properties")
        if count > len(body):
            raise MeshError(f"{path}: PLY element {name!r} claims {count} rows, more than the file's {len(body)} bytes"
                            f" of data can hold (the header's counts: {counts})")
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
    if data.startswith(b"\xef\xbb\xbf"):
        data = data[3:]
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
            if len(p) < 3 or not p[2].isdigit() or len(p[2]) > 15:
                raise MeshError(f"{path}: header line {lineno}: expected 'element NAME COUNT', got {ln.strip()!r}")
            if any(e[0] == p[1] for e in elements):
                raise MeshError(f"{path}: header line {lineno}: a second element {p[1]!r}; a PLY file has one of"
                                " each")
            elements.append([p[1], int(p[2]), []])
        elif p[0] == "property":
            if not elements:
                raise MeshError(f"{path}: PLY property before any element")
            if len(p) < 3 or (p[1] == "list" and len(p) < 5):
                raise MeshError(f"{path}: header line {lineno}: malformed property {ln.strip()!r}")
            pname = p[4] if p[1] == "list" else p[2]
            if any(q[0] == pname for q in elements[-1][2]):
                raise MeshError(f"{path}: header line {lineno}: element {elements[-1][0]!r} has a second property"
                                f" {pname!r}")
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
            dt = np.dtype([("n", order + ctype), ("i", order + itype, (max(n, 1),))])
            if 3 <= n <= len(body) and off + count * dt.itemsize <= len(body):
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
    text = _text(data)
    if not text.lstrip().lower().startswith("solid"):
        size = f"a binary STL of {n} triangles has {84 + 50 * n} bytes, this file {len(data)}" if n is not None \
            else f"{len(data)} bytes is less than a binary STL's 84-byte header"
        raise MeshError(f"{path}: neither a binary STL ({size}) nor an ASCII STL (which starts with 'solid');"
                        " the file is truncated or not an STL")
    return _weld(_stl_ascii(text, path))


#: The order of an ASCII STL facet's keywords: after each keyword, the ones that may follow it.
_STL_NEXT = {"solid": ("facet", "endsolid"), "facet": ("outer",), "outer": ("vertex",), "vertex": ("vertex", "endloop"),
             "endloop": ("endfacet",), "endfacet": ("facet", "endsolid"), "endsolid": ("solid",)}
_STL_WORDS = re.compile(r"^[ \t]*(solid|facet|outer|vertex|endloop|endfacet|endsolid)\b([^\n]*)", re.M | re.I)


def _stl_ascii(text: str, path: Path) -> np.ndarray:
    """The (3 nF, 3) corner positions of an ASCII STL; keywords in any case; each facet must have
    exactly 3 vertices and every keyword its place (:class:`MeshError` with the line otherwise)."""
    def line_of(pos: int) -> int:
        return text.count("\n", 0, pos) + 1

    words = list(_STL_WORDS.finditer(text))
    coords, state, in_facet, facet_start = [], None, 0, 0
    for m in words:
        word = m.group(1).lower()
        if state is None:
            if word != "solid":
                raise MeshError(f"{path}:{line_of(m.start())}: ASCII STL: expected 'solid', got {word!r}")
        elif word not in _STL_NEXT[state]:
            want = " or ".join(repr(w) for w in _STL_NEXT[state])
            if word == "endloop" or (word != "vertex" and state == "vertex"):
                raise MeshError(f"{path}:{line_of(m.start())}: ASCII STL facet {in_facet} has"
                                f" {len(coords) - facet_start} vertices; a facet has exactly 3")
            raise MeshError(f"{path}:{line_of(m.start())}: ASCII STL: {word!r} where {want} was expected")
        if word == "facet":
            in_facet += 1
            facet_start = len(coords)
        elif word == "vertex":
            if len(coords) - facet_start >= 3:
                raise MeshError(f"{path}:{line_of(m.start())}: ASCII STL facet {in_facet} has more than 3 vertices;"
                                " a facet has exactly 3")
            parts = m.group(2).split()
            if len(parts) != 3:
                raise MeshError(f"{path}:{line_of(m.start())}: ASCII STL vertex needs 3 coordinates:"
                                f" {m.group(0).strip()[:80]!r}")
            try:
                coords.append([float(v) for v in parts])
            except ValueError:
                bad = next(v for v in parts if not _is_float(v))
                raise MeshError(f"{path}:{line_of(m.start())}: ASCII STL vertex coordinate {bad[:40]!r} is not a"
                                " number") from None
        elif word == "endloop" and len(coords) - facet_start != 3:
            raise MeshError(f"{path}:{line_of(m.start())}: ASCII STL facet {in_facet} has {len(coords) - facet_start}"
                            " vertices; a facet has exactly 3")
        state = word
    if state not in ("endsolid", "endfacet", "solid"):
        if state is None:
            raise MeshError(f"{path}: ASCII STL has no facets")
        if state == "vertex" and len(coords) - facet_start != 3:
            raise MeshError(f"{path}: ASCII STL has {len(coords)} vertices, not a multiple of 3: facet {in_facet} ends"
                            f" after {len(coords) - facet_start} (truncated?)")
        raise MeshError(f"{path}: ASCII STL ends inside facet {in_facet} (no 'endfacet'): the file is truncated")
    return np.array(coords, dtype=np.float64).reshape(-1, 3)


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
    from skinviz.geometry.vtk_reader import VtkError, read_vtk

    check_vtk_header(path, data, MeshError)
    try:
        return read_vtk(path)
    except VtkError as exc:
        raise MeshError(str(exc)) from None


def _read_gltf(data: bytes, path: Path):
    from skinviz.geometry.gltf import GltfError, read_gltf

    try:
        return read_gltf(data, path)
    except GltfError as exc:
        raise MeshError(str(exc)) from None
