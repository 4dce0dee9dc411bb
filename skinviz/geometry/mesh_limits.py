"""Work bounds of the mesh readers, checked before a file is read or handed to VTK.

:func:`check_mesh_size` refuses a file whose parse would need more memory than this process may
still allocate (each format's parse takes a known multiple of the file's size), before one byte of
it is read. :func:`check_vtk_header` reads the counts a ``.vtk`` or ``.vtp`` file's header
declares (points, cells, connectivity, array sizes) and refuses those that the file's bytes cannot
hold, since VTK allocates what the header says before reading and aborts the process when that
fails.
"""
from __future__ import annotations

import re
from pathlib import Path

from skinviz.files import memory_available, read_head

__all__ = ["MAX_MESH_BYTES", "check_mesh_size", "check_vtk_header", "parse_memory_factor"]

#: Largest mesh file read, in bytes (a scan of a whole body as binary PLY is well below).
MAX_MESH_BYTES = 4 * 2**30

#: Peak memory of a parse as a multiple of the file's size: text formats parse line by line into
#: Python lists (measured about 15 times an OBJ's size), binary formats into NumPy arrays.
_TEXT_FACTOR, _BINARY_FACTOR, _VTK_FACTOR = 20, 4, 8


def parse_memory_factor(path: Path, suffix: str, size: int) -> int:
    """The peak memory of reading ``path`` as a multiple of its ``size`` (from its first bytes)."""
    if suffix in (".vtk", ".vtp"):
        return _VTK_FACTOR
    if suffix == ".glb":
        return _BINARY_FACTOR
    head = read_head(path, 512)
    if suffix == ".ply" and b"format binary" in head:
        return _BINARY_FACTOR
    if suffix == ".stl" and len(head) >= 84 and 84 + 50 * int.from_bytes(head[80:84], "little") == size:
        return _BINARY_FACTOR
    return _TEXT_FACTOR


def check_mesh_size(path: Path, suffix: str, size: int, error: type[Exception]) -> None:
    """Raise ``error`` when reading the ``size``-byte file ``path`` would exceed the memory left
    (or :data:`MAX_MESH_BYTES`), before reading it."""
    if size > MAX_MESH_BYTES:
        raise error(f"{path}: {size / 2**30:.1f} GiB, larger than the {MAX_MESH_BYTES / 2**30:g} GiB a mesh file may"
                    " have; give the right file or decimate the mesh")
    need = size * parse_memory_factor(path, suffix, size)
    avail = memory_available()
    if avail is not None and need > avail and need > 64 * 2**20:
        raise error(f"{path}: reading this {size / 2**20:.0f} MiB {suffix[1:].upper()} file needs about"
                    f" {need / 2**30:.1f} GiB of memory, more than the {avail / 2**30:.1f} GiB available; close other"
                    " programs, convert the mesh to a binary format (binary PLY or STL) or decimate it")


#: Least bytes of the file that one counted item takes (an ASCII number and its separator).
_MIN_BYTES = 2
#: zlib, LZ4 and LZMA compress long runs at most about this much.
_MAX_RATIO = 8000
_XML_COUNTS = ("NumberOfPoints", "NumberOfVerts", "NumberOfLines", "NumberOfStrips", "NumberOfPolys",
               "NumberOfCells", "NumberOfTuples", "NumberOfComponents")
_LEGACY_KEYS = {"POINTS": (1,), "VERTICES": (1, 2), "LINES": (1, 2), "POLYGONS": (1, 2), "TRIANGLE_STRIPS": (1, 2),
                "CELLS": (1, 2), "CELL_TYPES": (1,), "POINT_DATA": (1,), "CELL_DATA": (1,), "OFFSETS": (),
                "CONNECTIVITY": (), "FIELD": (2,), "METADATA": (), "LOOKUP_TABLE": (2,), "COLOR_SCALARS": (2,),
                "TEXTURE_COORDINATES": (2,), "SCALARS": ()}
_LEGACY_TYPES = {"bit", "unsigned_char", "char", "unsigned_short", "short", "unsigned_int", "int", "unsigned_long",
                 "long", "float", "double", "vtktypeint64", "vtktypeuint64", "vtkIdType", "string"}


def check_vtk_header(path: Path, data: bytes, error: type[Exception]) -> None:
    """Raise ``error`` when a count in the header of the ``.vtk`` / ``.vtp`` file ``data`` is more
    than its bytes can hold (or than memory allows), naming the count."""
    size = len(data)
    avail = memory_available()
    counts: list[tuple[str, int]] = []
    if path.suffix.lower() == ".vtp":
        compressed = b"compressor=" in data[:65536] or b"compressor =" in data[:65536]
        text = data.decode("latin-1")
        for name in _XML_COUNTS:
            for m in re.finditer(name + r'\s*=\s*"([^"]*)"', text):
                value = m.group(1).strip()
                if not re.fullmatch(r"[+]?\d+", value) or len(value) > 18:
                    raise error(f"{path}: the VTK XML header's {name}=\"{value[:40]}\" is not a count")
                counts.append((name, int(value)))
        limit = size * (_MAX_RATIO if compressed else 1) // _MIN_BYTES
        points = max([c for n, c in counts if n == "NumberOfPoints"], default=0)
        comps = max([c for n, c in counts if n == "NumberOfComponents"], default=1)
        if comps > 4096:
            raise error(f"{path}: the VTK XML header's NumberOfComponents={comps} is more than a mesh's arrays have")
        counts.append(("NumberOfPoints x NumberOfComponents", points * comps))
    else:
        limit = size // _MIN_BYTES
        for lineno, raw in enumerate(data.split(b"\n"), 1):
            parts = raw.decode("latin-1").split()
            if not parts:
                continue
            key = parts[0].upper()
            fields = _LEGACY_KEYS.get(key, None)
            if fields is None and len(parts) == 4 and parts[3] in _LEGACY_TYPES:  # FIELD array: name comps tuples type
                fields, key = (1, 2), f"field array {parts[0][:40]!r}"
            for k in fields or ():
                if k < len(parts):
                    tok = parts[k]
                    if not tok.isdigit() or len(tok) > 18:
                        if key in ("LOOKUP_TABLE", "SCALARS", "FIELD", "TEXTURE_COORDINATES", "COLOR_SCALARS"):
                            continue  # a name or type there, not a count
                        raise error(f"{path}:{lineno}: {key} {tok[:40]!r} is not a count")
                    n = int(tok)
                    counts.append((f"{key} (line {lineno})", n * (3 if key == "POINTS" else 1)))
            if len(parts) >= 4 and parts[0] in ("SCALARS",) and parts[3].isdigit() and int(parts[3]) > 4:
                raise error(f"{path}:{lineno}: SCALARS with {parts[3]} components; VTK reads 1 to 4")
    for name, n in counts:
        if n > limit:
            raise error(f"{path}: the VTK header declares {name} = {n}, more than a {size}-byte file can hold;"
                        " the file is corrupt or truncated")
        if avail is not None and n * 16 > avail:
            raise error(f"{path}: the VTK header declares {name} = {n}, which needs more memory than the"
                        f" {avail / 2**30:.1f} GiB available")
    if path.suffix.lower() != ".vtp":
        _check_legacy_cells(path, data, error)


_CELL_LINE = re.compile(rb"^[ \t]*(VERTICES|LINES|POLYGONS|TRIANGLE_STRIPS)[ \t]+(\d{1,18})[ \t]+(\d{1,18})[ \t]*\r?$",
                        re.M | re.I)
_KEYWORD_LINE = re.compile(rb"^[ \t]*[A-Za-z]", re.M)


def _check_legacy_cells(path: Path, data: bytes, error: type[Exception]) -> None:
    """Walk the cell lists of a legacy ``.vtk`` file (``POLYGONS n size`` then ``size`` integers, each
    cell its point count and that many indices) and refuse one whose counts run past the list or do
    not add up: VTK's reader would read past its buffer. Files in the newer layout (``OFFSETS`` and
    ``CONNECTIVITY`` arrays) are checked after VTK has read them."""
    import numpy as np

    binary = re.search(rb"^[ \t]*BINARY[ \t]*\r?$", data[:1024], re.M | re.I) is not None
    for m in _CELL_LINE.finditer(data):
        key, n, total = m.group(1).decode().upper(), int(m.group(2)), int(m.group(3))
        start = m.end() + 1
        if re.match(rb"\s*OFFSETS", data[start: start + 64]):
            continue
        if binary:
            if start + 4 * total > len(data):
                raise error(f"{path}: VTK could not read any polygons from this file; is it a complete VTK PolyData"
                            f" file? ({key} {n} {total}: the file ends before the list's {total} integers)")
            arr = np.frombuffer(data, dtype=">i4", count=total, offset=start).astype(np.int64)
        else:
            end = _KEYWORD_LINE.search(data, start)
            chunk = data[start: end.start() if end else len(data)].split(None, total + 1)
            if len(chunk) < total:
                raise error(f"{path}: VTK could not read any polygons from this file; is it a complete VTK PolyData"
                            f" file? ({key} {n} {total}: the list has only {len(chunk)} of its {total} integers;"
                            " the file is truncated)")
            try:
                arr = np.array(chunk[:total], dtype=np.int64)
            except (ValueError, OverflowError):
                raise error(f"{path}: {key} {n} {total}: the cell list has entries that are not integers") from None
        i = 0
        for k in range(n):
            if i >= total:
                raise error(f"{path}: {key} {n} {total}: the list ends at cell {k} of {n}")
            c = int(arr[i])
            if c < 0 or i + 1 + c > total:
                raise error(f"{path}: {key} {n} {total}: cell {k} claims {c} points, more than the list has left")
            i += 1 + c
        if i != total:
            raise error(f"{path}: {key} {n} {total}: the {n} cells take {i} integers, not {total}")
