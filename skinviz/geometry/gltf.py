"""The glTF 2.0 reader (``.glb`` and ``.gltf``): every triangle primitive of every mesh.

A parser of our own over the JSON document, so that every index, offset, stride and count is
checked against the bytes it points into before anything is allocated: a malformed file gives a
:class:`GltfError` naming the accessor, view or buffer, never a crash
or a read past a buffer. External buffers (``uri``) are read only from the model's folder or below
it: absolute paths, URLs, ``..`` and symbolic links that lead out of the folder are refused; a
missing file is named as such; only the buffer's ``byteLength`` bytes are read. Sparse accessors
are applied. Node transforms are not applied; positions are converted from glTF's metres to
millimetres and bit-identical positions welded (glTF splits vertices along UV seams);
``TEXCOORD_0`` gives the UVs.
"""
from __future__ import annotations

import base64
import binascii
import json
import os
import struct
import urllib.parse
from pathlib import Path
from typing import Any

import numpy as np

from skinviz.errors import SkinvizError
from skinviz.files import check_readable

__all__ = ["GltfError", "read_gltf"]

#: glTF accessor component types and element sizes.
_COMPONENTS = {5120: "i1", 5121: "u1", 5122: "i2", 5123: "u2", 5125: "u4", 5126: "f4"}
_TYPES = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
#: glTF lengths are metres; skinviz's meshes are millimetres.
_MM_PER_M = 1000.0
_GLB_MAGIC, _JSON_CHUNK, _BIN_CHUNK = 0x46546C67, 0x4E4F534A, 0x004E4942


class GltfError(SkinvizError, ValueError):
    """A glTF file that cannot be read (the mesh readers raise it as their ``MeshError``)."""


def _error(path: Path, text: str) -> GltfError:
    return GltfError(f"{path}: {text}")


def _int(value: Any, what: str, path: Path, lo: int = 0, hi: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < lo or (hi is not None and value > hi):
        rng = f"from {lo}" + (f" to {hi}" if hi is not None else "")
        shown = repr(value) if len(repr(value)) < 40 else repr(value)[:37] + "..."
        raise _error(path, f"glTF {what} = {shown} is not an integer {rng}")
    return value


def _obj(value: Any, what: str, path: Path) -> dict:
    if not isinstance(value, dict):
        raise _error(path, f"glTF {what} is not a JSON object")
    return value


def _list(doc: dict, key: str, path: Path) -> list:
    value = doc.get(key, [])
    if not isinstance(value, list):
        raise _error(path, f"glTF '{key}' is not a list")
    return value


def _item(items: list, index: Any, what: str, path: Path) -> dict:
    i = _int(index, f"{what} index", path)
    if i >= len(items):
        raise _error(path, f"glTF {what} {i} does not exist (the file has {len(items)})")
    return _obj(items[i], f"{what} {i}", path)


def _parse_glb(data: bytes, path: Path) -> tuple[Any, bytes | None]:
    if len(data) < 20:
        raise _error(path, f"not a readable glTF 2.0 file (a .glb has a 12-byte header and a JSON chunk; this one"
                           f" has {len(data)} bytes)")
    magic, version, length = struct.unpack_from("<III", data, 0)
    if magic != _GLB_MAGIC:
        raise _error(path, "not a readable glTF 2.0 file (no 'glTF' magic at the start of the .glb)")
    if version != 2:
        raise _error(path, f"not a readable glTF 2.0 file (binary glTF version {version}; only 2 is read)")
    if length > len(data) or length < 20:
        raise _error(path, f"not a readable glTF 2.0 file: the header gives a length of {length} bytes, the file"
                           f" has {len(data)} (truncated?)")
    chunks, off = [], 12
    while off + 8 <= length:
        clen, ctype = struct.unpack_from("<II", data, off)
        if off + 8 + clen > length:
            raise _error(path, f"not a readable glTF 2.0 file: chunk {len(chunks)} of {clen} bytes reaches past the"
                               f" end of the file ({length} bytes)")
        chunks.append((ctype, data[off + 8: off + 8 + clen]))
        off += 8 + clen
    if not chunks or chunks[0][0] != _JSON_CHUNK:
        raise _error(path, "not a readable glTF 2.0 file: the first chunk of a .glb must be its JSON")
    doc = _json(chunks[0][1], path)
    blob = chunks[1][1] if len(chunks) > 1 and chunks[1][0] == _BIN_CHUNK else None
    return doc, blob


def _json(raw: bytes, path: Path) -> Any:
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise _error(path, f"not a readable glTF 2.0 file: byte {exc.start} of its JSON is not UTF-8") from None
    try:
        return json.loads(text, parse_int=lambda t: int(t) if len(t) <= 30 else float("inf"))
    except json.JSONDecodeError as exc:
        raise _error(path, f"not a readable glTF 2.0 file (JSON line {exc.lineno}, column {exc.colno}:"
                           f" {exc.msg})") from None
    except RecursionError:
        raise _error(path, "not a readable glTF 2.0 file: its JSON is nested too deeply") from None


class _Buffers:
    """The bytes of each buffer, read when first needed and checked against ``byteLength``."""

    def __init__(self, doc: dict, blob: bytes | None, path: Path, total: int) -> None:
        self.items, self.blob, self.path, self.cache = _list(doc, "buffers", path), blob, path, {}
        self.total = total

    def get(self, index: Any) -> bytes:
        path = self.path
        i = _int(index, "buffer index", path)
        if i not in self.cache:
            buf = _item(self.items, i, "buffer", path)
            n = _int(buf.get("byteLength"), f"buffer {i} byteLength", path, 1)
            uri = buf.get("uri")
            if uri is None:
                if i != 0 or self.blob is None:
                    raise _error(path, f"glTF buffer {i} has no uri and is not the .glb's binary chunk")
                data = self.blob
            elif not isinstance(uri, str):
                raise _error(path, f"glTF buffer {i} uri is not a string")
            elif uri.startswith("data:"):
                data = self._data_uri(uri, i, n)
            else:
                data = self._file(uri, i, n)
            if len(data) < n:
                raise _error(path, f"glTF buffer {i} has {len(data)} bytes, less than its byteLength {n}")
            self.cache[i] = data[:n]
        return self.cache[i]

    def _data_uri(self, uri: str, i: int, n: int) -> bytes:
        head, _, payload = uri.partition(",")
        if not head.endswith(";base64"):
            raise _error(self.path, f"glTF buffer {i}: only base64 data: URIs are read")
        if len(payload) * 3 // 4 > self.total:
            raise _error(self.path, f"glTF buffer {i}: the data: URI is longer than the file")
        try:
            return base64.b64decode(payload, validate=True)
        except (binascii.Error, ValueError):
            raise _error(self.path, f"glTF buffer {i}: the data: URI is not valid base64") from None

    def _file(self, uri: str, i: int, n: int) -> bytes:
        """The first ``n`` bytes of the external file ``uri``, which must lie in the model's folder."""
        path = self.path
        name = urllib.parse.unquote(uri)
        folder = os.path.realpath(path.parent)
        scheme = urllib.parse.urlsplit(uri).scheme
        if "\0" in name:
            raise _error(path, f"glTF buffer {i} uri {uri!r} contains a NUL byte")
        if (scheme and len(scheme) > 1) or os.path.isabs(name) or name.startswith("\\"):
            raise _error(path, f"glTF buffer {i} uri {uri!r} is not a relative path: external buffers are read"
                               " only from the model's folder")
        target = os.path.realpath(os.path.join(path.parent, name))
        if os.path.commonpath([folder, target]) != folder:
            raise _error(path, f"glTF buffer {i} uri {uri!r} leads out of the model's folder ({path.parent}):"
                               " external buffers are read only from that folder and below it")
        try:
            st = check_readable(target, what="glTF buffer file", error=GltfError)
        except GltfError as exc:
            raise _error(path, f"glTF buffer {i}: its file {uri!r} cannot be read"
                               f" ({str(exc).split(': ', 1)[-1]})") from None
        if st.st_size < n:
            raise _error(path, f"glTF buffer {i}: its file {uri!r} has {st.st_size} bytes, less than the buffer's"
                               f" byteLength {n}")
        try:
            with open(target, "rb") as fh:
                return fh.read(n)
        except OSError as exc:
            raise _error(path, f"glTF buffer {i}: cannot read its file {uri!r} ({exc.strerror})") from None


class _Reader:
    def __init__(self, doc: dict, blob: bytes | None, path: Path, total: int) -> None:
        self.path, self.total = path, total
        self.accessors = _list(doc, "accessors", path)
        self.views = _list(doc, "bufferViews", path)
        self.buffers = _Buffers(doc, blob, path, total)

    def view(self, index: Any, what: str) -> tuple[bytes, int | None]:
        """The bytes of buffer view ``index`` and its stride."""
        path = self.path
        v = _item(self.views, index, "bufferView", path)
        data = self.buffers.get(v.get("buffer"))
        off = _int(v.get("byteOffset", 0), f"bufferView {index} byteOffset", path)
        n = _int(v.get("byteLength"), f"bufferView {index} byteLength", path, 1)
        stride = v.get("byteStride")
        if stride is not None:
            stride = _int(stride, f"bufferView {index} byteStride", path, 4, 252)
        if off + n > len(data):
            raise _error(path, f"glTF bufferView {index} (read by {what}) reaches past the end of its buffer"
                               f" ({off} + {n} > {len(data)} bytes)")
        return data[off: off + n], stride

    def _elements(self, view: Any, offset: Any, count: int, k: int, dt: np.dtype, what: str,
                  allow_stride: bool = True) -> np.ndarray:
        """(count, k) elements of ``dt`` from a buffer view, every byte checked to lie in it."""
        path = self.path
        data, stride = self.view(view, what)
        off = _int(offset if offset is not None else 0, f"{what} byteOffset", path)
        size = k * dt.itemsize
        stride = stride if (stride and allow_stride) else size
        if stride < size:
            raise _error(path, f"glTF {what}: byteStride {stride} is less than an element's {size} bytes")
        if off + stride * (count - 1) + size > len(data):
            raise _error(path, f"glTF {what} reaches past the end of its bufferView ({count} elements of {size}"
                               f" bytes every {stride} from byte {off}; the view has {len(data)})")
        rows = np.ndarray((count, size), dtype=np.uint8, buffer=data, offset=off, strides=(stride, 1))
        return np.ascontiguousarray(rows).view(dt).reshape(count, k)

    def read(self, index: Any, what: str, types: tuple[str, ...], components: tuple[int, ...]) -> np.ndarray:
        """Accessor ``index`` as a (count, k) float64 array (sparse substitution applied)."""
        path = self.path
        acc = _item(self.accessors, index, f"accessor ({what})", path)
        name = f"accessor {index} ({what})"
        ctype, atype = acc.get("componentType"), acc.get("type")
        if ctype not in components or atype not in types:
            raise _error(path, f"glTF {name} has componentType {ctype!r} and type {atype!r}; expected one of"
                               f" {', '.join(map(str, components))} and {' or '.join(types)}")
        k, dt = _TYPES[atype], np.dtype("<" + _COMPONENTS[ctype])
        count = _int(acc.get("count"), f"{name} count", path, 1)
        if count > 8 * self.total + 1024:  # every element takes bytes of the file (sparse ones too)
            raise _error(path, f"glTF {name} claims {count} elements, more than a {self.total}-byte file holds")
        if acc.get("bufferView") is not None:
            out = self._elements(acc["bufferView"], acc.get("byteOffset"), count, k, dt, name).astype(np.float64)
        else:
            out = np.zeros((count, k), dtype=np.float64)
        if acc.get("sparse") is not None:
            self._sparse(_obj(acc["sparse"], f"{name} sparse", path), out, k, dt, name)
        if acc.get("normalized") and dt.kind in "ui":
            out = np.maximum(out / float(np.iinfo(dt).max), -1.0)
        return out

    def _sparse(self, sp: dict, out: np.ndarray, k: int, dt: np.dtype, name: str) -> None:
        path = self.path
        n = _int(sp.get("count"), f"{name} sparse count", path, 1, out.shape[0])
        ind = _obj(sp.get("indices"), f"{name} sparse indices", path)
        val = _obj(sp.get("values"), f"{name} sparse values", path)
        ictype = ind.get("componentType")
        if ictype not in (5121, 5123, 5125):
            raise _error(path, f"glTF {name}: sparse indices have componentType {ictype!r}; expected 5121, 5123 or"
                               " 5125")
        idx = self._elements(ind.get("bufferView"), ind.get("byteOffset"), n, 1, np.dtype("<" + _COMPONENTS[ictype]),
                             f"{name} sparse indices", allow_stride=False).reshape(-1).astype(np.int64)
        if idx.size and (idx.max() >= out.shape[0] or np.any(np.diff(idx) <= 0)):
            raise _error(path, f"glTF {name}: sparse indices must increase and stay below the accessor's count"
                               f" {out.shape[0]}")
        out[idx] = self._elements(val.get("bufferView"), val.get("byteOffset"), n, k, dt, f"{name} sparse values",
                                  allow_stride=False)


def read_gltf(data: bytes, path: Path):
    """``(V, F, UV)`` of a ``.glb`` or ``.gltf`` file's bytes (``UV`` ``None`` without ``TEXCOORD_0``)."""
    if path.suffix.lower() == ".glb":
        doc, blob = _parse_glb(data, path)
    else:
        doc, blob = _json(data, path), None
    doc = _obj(doc, "document", path)
    asset = doc.get("asset")
    if isinstance(asset, dict) and isinstance(asset.get("version"), str) and not asset["version"].startswith("2"):
        raise _error(path, f"glTF version {asset['version']!r}; only glTF 2.0 is read")
    r = _Reader(doc, blob, path, len(data))
    Vs, Fs, UVs, n, any_uv = [], [], [], 0, False
    for mi, mesh in enumerate(_list(doc, "meshes", path)):
        mesh = _obj(mesh, f"mesh {mi}", path)
        label = repr(mesh["name"]) if isinstance(mesh.get("name"), str) else str(mi)
        prims = mesh.get("primitives")
        if not isinstance(prims, list) or not prims:
            raise _error(path, f"glTF mesh {label} has no primitives")
        for pi, prim in enumerate(prims):
            prim = _obj(prim, f"primitive {pi} of mesh {label}", path)
            where = f"primitive {pi} of mesh {label}"
            if prim.get("mode", 4) != 4:
                raise _error(path, f"glTF {where} has mode {prim.get('mode')!r}; only triangles (mode 4) are read")
            attrs = prim.get("attributes")
            if not isinstance(attrs, dict) or attrs.get("POSITION") is None:
                raise _error(path, f"glTF {where} has no POSITION attribute")
            V = r.read(attrs["POSITION"], "POSITION", ("VEC3",), (5126,)) * _MM_PER_M
            if prim.get("indices") is not None:
                idx = r.read(prim["indices"], "indices", ("SCALAR",), (5121, 5123, 5125)).reshape(-1)
                if idx.size % 3:
                    raise _error(path, f"glTF indices of {where}: {idx.size} indices is not a whole number of"
                                       " triangles")
                F = idx.astype(np.int64).reshape(-1, 3)
            else:
                F = np.arange(V.shape[0] - V.shape[0] % 3, dtype=np.int64).reshape(-1, 3)
            if F.size and F.max() >= V.shape[0]:
                raise _error(path, f"glTF indices of {where} reach past its {V.shape[0]} vertices")
            if attrs.get("TEXCOORD_0") is not None:
                uv = r.read(attrs["TEXCOORD_0"], "TEXCOORD_0", ("VEC2",), (5126, 5121, 5123))
                if uv.shape[0] != V.shape[0]:
                    raise _error(path, f"glTF TEXCOORD_0 of {where} has {uv.shape[0]} elements for"
                                       f" {V.shape[0]} positions")
                uv[:, 1] = 1.0 - uv[:, 1]  # glTF's v runs down the image, ours up
                UVs.append(uv[F])
                any_uv = True
            else:
                UVs.append(np.full((F.shape[0], 3, 2), np.nan))
            Vs.append(V)
            Fs.append(F + n)
            n += V.shape[0]
    if not Vs:
        raise _error(path, "the glTF file has no meshes")
    # glTF splits vertices along UV seams; weld bit-identical positions back into one surface (the
    # corners keep their UVs)
    V, inv = np.unique(np.vstack(Vs), axis=0, return_inverse=True)
    return V, inv.reshape(-1)[np.vstack(Fs)], (np.concatenate(UVs) if any_uv else None)
