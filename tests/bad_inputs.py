"""The bad-input corpus: one line a case, run through the real ``skinviz`` command by
``test_bad_inputs.py``.

Each case is ``case(id, files, command, message)``:

``id``
    Short and unique: ``<input kind>-<what is wrong>``.
``files``
    ``{name: content}`` made in an empty folder before the command runs; ``content`` is text,
    bytes, or one of the builders below (``FOLDER``, ``FIFO``, ``link(target)``, ``unreadable(text)``,
    ``sparse(nbytes)``, ``ply(...)``, ``stl_binary(...)``).
``command``
    The arguments after ``skinviz``, split like a shell does (run in that folder).
``message``
    A regular expression that stderr must contain (``re.search``).

Every case must exit with ``code`` (2 unless given), print no traceback and leave the folder as it
was made: no output file, no temporary. To add a case, add a line; a new kind of input may need a
new builder here (a function of the file's path).
"""
from __future__ import annotations

import json
import os
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

# --- builders ---------------------------------------------------------------------------------

Builder = Callable[[Path], None]


def FOLDER(path: Path) -> None:
    path.mkdir()


def READONLY_FOLDER(path: Path) -> None:
    path.mkdir()
    os.chmod(path, 0o555)


def FIFO(path: Path) -> None:
    os.mkfifo(path)


def link(target: str) -> Builder:
    """A symbolic link to ``target`` (relative to the link's folder; need not exist)."""
    return lambda path: os.symlink(target, path)


def unreadable(text: str) -> Builder:
    def make(path: Path) -> None:
        path.write_text(text)
        os.chmod(path, 0)
    return make


def sparse(nbytes: int) -> Builder:
    """A file of ``nbytes`` zero bytes that takes no disk space."""
    def make(path: Path) -> None:
        with open(path, "wb") as fh:
            fh.truncate(nbytes)
    return make


TRI_V = [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (1.0, 1.0, 0.5)]
TRI_F = [(0, 1, 2), (1, 3, 2)]


def ply(*, binary: bool = False, V=TRI_V, F=TRI_F, nv: int | None = None, nf: int | None = None,
        vtype: str = "float", big_endian: bool = False, cut: int = 0) -> Builder:
    """A PLY file of ``V``, ``F`` whose header may claim ``nv`` vertices and ``nf`` faces instead;
    ``cut`` bytes are removed from the end."""
    def make(path: Path) -> None:
        fmt = "ascii" if not binary else "binary_big_endian" if big_endian else "binary_little_endian"
        head = ["ply", f"format {fmt} 1.0", f"element vertex {len(V) if nv is None else nv}",
                f"property {vtype} x", f"property {vtype} y", f"property {vtype} z",
                f"element face {len(F) if nf is None else nf}", "property list uchar int vertex_indices",
                "end_header"]
        out = bytearray(("\n".join(head) + "\n").encode())
        o, c = (">" if big_endian else "<"), ("d" if vtype == "double" else "f")
        for v in V:
            out += struct.pack(f"{o}3{c}", *v) if binary else ("%r %r %r\n" % tuple(v)).encode()
        for f in F:
            out += struct.pack(f"{o}B{len(f)}i", len(f), *f) if binary else (f"{len(f)} " + " ".join(map(str, f)) + "\n").encode()
        path.write_bytes(bytes(out[: len(out) - cut]))
    return make


def stl_binary(*, V=TRI_V, F=TRI_F, n: int | None = None, cut: int = 0) -> Builder:
    """A binary STL of the triangles ``V[F]`` whose header may claim ``n`` triangles."""
    def make(path: Path) -> None:
        out = bytearray(b"\0" * 80 + struct.pack("<I", len(F) if n is None else n))
        for f in F:
            out += struct.pack("<12fH", 0, 0, 0, *(c for i in f for c in V[i]), 0)
        path.write_bytes(bytes(out[: len(out) - cut]))
    return make


# glTF: the two triangles of TRI_V/TRI_F; the buffer is the 48 position bytes, then 12 index bytes
GLTF_BIN = struct.pack("<12f", *(c / 1000 for v in TRI_V for c in v)) + struct.pack("<6H", *(i for f in TRI_F for i in f))


def gltf_doc(**changes: Any) -> dict:
    """A glTF document of the two triangles, buffer in ``m.bin``; ``changes`` are ``"path.to.key": value``
    (``"bufferViews.0.byteStride": -12``) or top-level keys."""
    doc = {"asset": {"version": "2.0"},
           "buffers": [{"uri": "m.bin", "byteLength": 60}],
           "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": 48},
                           {"buffer": 0, "byteOffset": 48, "byteLength": 12}],
           "accessors": [{"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3"},
                         {"bufferView": 1, "componentType": 5123, "count": 6, "type": "SCALAR"}],
           "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]}]}
    for key, value in changes.items():
        *parents, last = key.split(".")
        node = doc
        for k in parents:
            node = node[int(k)] if isinstance(node, list) else node[k]
        if isinstance(node, list):
            node[int(last)] = value
        else:
            node[last] = value
    return doc


def gltf(**changes: Any) -> str:
    """A .gltf text (see :func:`gltf_doc`); its ``m.bin`` is :data:`GLTF_BIN` (add it to the files)."""
    return json.dumps(gltf_doc(**changes))


def glb(doc: dict | None = None, bin: bytes = GLTF_BIN, tail: bytes = b"") -> bytes:
    """A binary glTF of ``doc`` (default: the two triangles, buffer 0 the binary chunk), then ``tail``."""
    doc = gltf_doc() if doc is None else doc
    doc["buffers"] = [{"byteLength": len(bin)}]
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    bin += b"\0" * (-len(bin) % 4)
    body = struct.pack("<II", len(js), 0x4E4F534A) + js + struct.pack("<II", len(bin), 0x004E4942) + bin
    return struct.pack("<III", 0x46546C67, 2, 12 + len(body)) + body + tail


def pgm(width: int, height: int) -> Builder:
    """A binary PGM image of ``width`` x ``height`` black pixels that takes no disk space."""
    def make(path: Path) -> None:
        head = f"P5\n{width} {height}\n255\n".encode()
        with open(path, "wb") as fh:
            fh.write(head)
            fh.truncate(len(head) + width * height)
    return make


def project(**sections: Any) -> str:
    """A project document: format, version 1 and ``mesh: {"part": "hand"}`` unless given."""
    doc = {"format": "skinviz-project", "version": 1, "mesh": {"part": "hand"}, **sections}
    return json.dumps(doc)


# --- literal files ----------------------------------------------------------------------------

OBJ = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0.5\nf 1 2 3\nf 2 4 3\n"
OFF = "OFF\n4 2 0\n0 0 0\n1 0 0\n0 1 0\n1 1 0.5\n3 0 1 2\n3 1 3 2\n"
STL = ("solid t\n" + "".join(
    " facet normal 0 0 1\n  outer loop\n" + "".join(f"   vertex {x} {y} {z}\n" for x, y, z in (TRI_V[i] for i in f))
    + "  endloop\n endfacet\n" for f in TRI_F) + "endsolid t\n")
VTK = ("# vtk DataFile Version 3.0\nt\nASCII\nDATASET POLYDATA\nPOINTS 4 double\n0 0 0 1 0 0 0 1 0 1 1 0.5\n"
       "POLYGONS 2 8\n3 0 1 2\n3 1 3 2\n")
VTP = ('<?xml version="1.0"?>\n<VTKFile type="PolyData" version="0.1" byte_order="LittleEndian">\n'
       '<PolyData><Piece NumberOfPoints="4" NumberOfPolys="2">\n'
       '<Points><DataArray type="Float64" NumberOfComponents="3" format="ascii">0 0 0 1 0 0 0 1 0 1 1 0.5'
       '</DataArray></Points>\n<Polys><DataArray type="Int64" Name="connectivity" format="ascii">0 1 2 1 3 2'
       '</DataArray>\n<DataArray type="Int64" Name="offsets" format="ascii">3 6</DataArray></Polys>\n'
       '</Piece></PolyData></VTKFile>\n')
BOWTIE = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv -1 0 0\nv 0 -1 0\nf 1 2 3\nf 1 4 5\n"
DEEP = "[" * 200_000 + "]" * 200_000
SWEEP = 'base = "hand"\nset = ["resolution=64"]\noutputs = ["height"]\n'  # + [axes] ...
SWEEP_OK = SWEEP + "[axes]\nscale = [1.0, 1.5]\n"
HUGE = "9" * 5000  # past Python's 4300-digit int conversion limit
BIG = "9" * 300  # converts, but overflows a float
STL_FACET = " facet normal 0 0 1\n  outer loop\n   vertex 0 0 0\n   vertex 1 0 0\n   vertex 0 1 0\n  endloop\n endfacet\n"
PLY_HEAD = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"

# --- the cases --------------------------------------------------------------------------------


@dataclass(frozen=True)
class Case:
    id: str
    files: dict[str, Any]
    command: str
    message: str
    code: int = 2
    needs: tuple[str, ...] = field(default=())  # "non-root": permission bits must bind


def case(id: str, files: dict[str, Any], command: str, message: str, code: int = 2, needs: tuple[str, ...] = ()) -> Case:
    return Case(id, files, command, message, code, needs)


NOT_ROOT = ("non-root",)

CASES = [
    # -- OBJ
    case("obj-empty", {"m.obj": ""}, "info m.obj", r"m\.obj: the file is empty"),
    case("obj-index-0", {"m.obj": OBJ.replace("f 1 2 3", "f 0 1 2")}, "info m.obj", r"m\.obj:5: face index 0 is invalid: OBJ indices start at 1"),
    case("obj-index-past", {"m.obj": OBJ.replace("f 1 2 3", "f 1 2 9")}, "info m.obj", r"m\.obj:5: face index 9 indexes past the 4 vertices"),
    case("obj-negative-past-first", {"m.obj": OBJ.replace("f 1 2 3", "f -1 -2 -9")}, "info m.obj", r"m\.obj:5: face index -9 counts back past the first vertex"),
    case("obj-nan", {"m.obj": OBJ.replace("v 1 0 0", "v nan 0 0")}, "info m.obj", r"NaN or Inf coordinates \(first: vertex 1"),
    case("obj-1e200", {"m.obj": OBJ.replace("v 1 0 0", "v 1e200 0 0")}, "info m.obj", r"vertex 1 = \[1e\+200, 0\.0, 0\.0\] is out of range"),
    case("obj-not-numbers", {"m.obj": OBJ.replace("v 1 0 0", "v 1 zero 0")}, "info m.obj", r"m\.obj:2: vertex coordinates are not numbers"),
    case("obj-truncated", {"m.obj": OBJ[:30]}, "info m.obj", r"m\.obj:4: vertex needs 3 coordinates: 'v 1 1'"),
    case("obj-face-not-integers", {"m.obj": OBJ.replace("f 1 2 3", "f 1 2.5 3")}, "info m.obj", r"m\.obj:5: face indices are not integers"),
    case("obj-all-zero-area", {"m.obj": "v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n"}, "info m.obj", r"every triangle has zero area"),
    case("obj-folder", {"m.obj": FOLDER}, "info m.obj", r"m\.obj: not a regular file \(a folder\)"),
    case("obj-fifo", {"m.obj": FIFO}, "info m.obj", r"m\.obj: not a regular file \(a named pipe\)"),
    case("obj-unreadable", {"m.obj": unreadable(OBJ)}, "info m.obj", r"m\.obj: permission denied", needs=NOT_ROOT),
    case("obj-symlink-loop", {"m.obj": link("m.obj")}, "info m.obj", r"m\.obj: symbolic link loop"),
    case("obj-dangling-link", {"m.obj": link("gone.obj")}, "info m.obj", r"m\.obj: the symbolic link points to 'gone\.obj', which does not exist"),
    case("obj-missing", {}, "info m.obj", r"m\.obj: no such mesh file"),
    # -- OFF
    case("off-empty", {"m.off": "\n\n"}, "info m.off", r"m\.off: the file is empty"),
    case("off-no-header", {"m.off": OFF[4:]}, "info m.off", r"m\.off: not an OFF file"),
    case("off-no-counts", {"m.off": "OFF\n"}, "info m.off", r"m\.off: the OFF header needs the vertex and face counts"),
    case("off-counts-too-big", {"m.off": OFF.replace("4 2 0", "9 2 0")}, "info m.off", r"header promises 9 vertices and 2 faces but the file has 6 data lines"),
    case("off-counts-too-small", {"m.off": OFF.replace("4 2 0", "3 2 0")}, "info m.off", r"m\.off: face 0 is malformed: '1 1 0\.5'.*3 vertices and 2 faces, match"),
    case("off-index-past", {"m.off": OFF.replace("3 1 3 2", "3 1 7 2")}, "info m.off", r"face 1 = \[1, 7, 2\] indexes past the 4 vertices"),
    case("off-nan", {"m.off": OFF.replace("1 0 0\n", "1 nan 0\n")}, "info m.off", r"NaN or Inf coordinates"),
    case("off-1e200", {"m.off": OFF.replace("1 0 0\n", "1 1e200 0\n")}, "info m.off", r"out of range: coordinates must be within"),
    case("off-truncated", {"m.off": OFF[:-12]}, "info m.off", r"header promises 4 vertices and 2 faces"),
    # -- PLY, ASCII
    case("ply-ascii-empty", {"m.ply": ""}, "info m.ply", r"m\.ply: the file is empty"),
    case("ply-ascii-not-ply", {"m.ply": "hello\n"}, "info m.ply", r"not a PLY file"),
    case("ply-ascii-format", {"m.ply": "ply\nformat bogus 1.0\nend_header\n"}, "info m.ply", r"unsupported PLY format 'bogus'"),
    case("ply-ascii-vertex-count-too-big", {"m.ply": ply(nv=6)}, "info m.ply", r"PLY data ends early in element 'face'.*vertex 6, face 2"),
    case("ply-ascii-vertex-count-too-small", {"m.ply": ply(nv=3)}, "info m.ply", r"PLY element 'face' row 0: cannot read '1\.0'.*counts, vertex 3, face 2, match"),
    case("ply-ascii-face-count-too-big", {"m.ply": ply(nf=5)}, "info m.ply", r"ends early in element 'face' \(row 2 of 5\)"),
    case("ply-ascii-face-count-too-small", {"m.ply": ply(nf=1)}, "info m.ply", r"4 values are left after the elements the header declares \(vertex 4, face 1\)"),
    case("ply-ascii-truncated", {"m.ply": ply(cut=8)}, "info m.ply", r"PLY data ends early"),
    case("ply-ascii-index-past", {"m.ply": ply(F=[(0, 1, 2), (1, 3, 9)])}, "info m.ply", r"face 1 = \[1, 3, 9\] indexes past the 4 vertices"),
    case("ply-ascii-nan", {"m.ply": ply(V=[(0, 0, 0), (float("nan"), 0, 0), (0, 1, 0), (1, 1, 0.5)])}, "info m.ply", r"NaN or Inf"),
    case("ply-ascii-1e200", {"m.ply": ply(V=[(0, 0, 0), (1e200, 0, 0), (0, 1, 0), (1, 1, 0.5)])}, "info m.ply", r"is out of range"),
    case("ply-ascii-no-xyz", {"m.ply": "ply\nformat ascii 1.0\nelement vertex 1\nproperty float a\nelement face 0\nproperty list uchar int vertex_indices\nend_header\n0\n"}, "info m.ply", r"PLY vertex element lacks x, y, z"),
    # -- PLY, binary
    case("ply-binary-truncated", {"m.ply": ply(binary=True, cut=10)}, "info m.ply", r"PLY data ends early in element 'face'"),
    case("ply-binary-vertex-count-too-big", {"m.ply": ply(binary=True, nv=7)}, "info m.ply", r"PLY data ends early in element 'vertex'.*vertex 7, face 2"),
    case("ply-binary-vertex-count-too-small", {"m.ply": ply(binary=True, nv=3)}, "info m.ply", r"PLY face with fewer than 3 vertices \(do the header's counts, vertex 3, face 2, match"),
    case("ply-binary-face-count-too-big", {"m.ply": ply(binary=True, nf=3)}, "info m.ply", r"ends early in element 'face'.*vertex 4, face 3"),
    case("ply-binary-face-count-too-small", {"m.ply": ply(binary=True, nf=1)}, "info m.ply", r"13 bytes are left after the elements the header declares \(vertex 4, face 1\)"),
    case("ply-binary-index-past", {"m.ply": ply(binary=True, F=[(0, 1, 2), (1, 3, -4)])}, "info m.ply", r"face 1 = \[1, 3, -4\] indexes past the 4 vertices"),
    case("ply-binary-nan", {"m.ply": ply(binary=True, V=[(0, 0, 0), (float("nan"), 0, 0), (0, 1, 0), (1, 1, 0.5)])}, "info m.ply", r"NaN or Inf"),
    case("ply-binary-1e200", {"m.ply": ply(binary=True, vtype="double", V=[(0, 0, 0), (1e200, 0, 0), (0, 1, 0), (1, 1, 0.5)])}, "info m.ply", r"is out of range"),
    case("ply-big-endian-truncated", {"m.ply": ply(binary=True, big_endian=True, cut=3)}, "info m.ply", r"PLY data ends early"),
    case("ply-unknown-type", {"m.ply": "ply\nformat ascii 1.0\nelement vertex 1\nproperty quad x\nend_header\n"}, "info m.ply", r"unknown PLY type 'quad'"),
    case("ply-folder", {"m.ply": FOLDER}, "info m.ply", r"m\.ply: not a regular file \(a folder\)"),
    # -- STL
    case("stl-ascii-empty", {"m.stl": ""}, "info m.stl", r"m\.stl: the file is empty"),
    case("stl-ascii-truncated", {"m.stl": STL[: STL.index("endloop")]}, "info m.stl", r"m\.stl: ASCII STL ends inside facet 1 \(no 'endfacet'\): the file is truncated"),
    case("stl-ascii-cut-mid-vertex", {"m.stl": STL[: STL.rindex("vertex") - 3]}, "info m.stl", r"not a multiple of 3"),
    case("stl-ascii-nan", {"m.stl": STL.replace("vertex 1.0 0.0 0.0", "vertex nan 0.0 0.0", 1)}, "info m.stl", r"NaN or Inf"),
    case("stl-ascii-1e200", {"m.stl": STL.replace("vertex 1.0 0.0 0.0", "vertex 1e200 0.0 0.0")}, "info m.stl", r"is out of range"),
    case("stl-ascii-not-a-number", {"m.stl": STL.replace("vertex 1.0 0.0 0.0", "vertex 1.0 x 0.0", 1)}, "info m.stl", r"ASCII STL vertex coordinate 'x' is not a number"),
    case("stl-binary-truncated", {"m.stl": stl_binary(cut=7)}, "info m.stl", r"neither a binary STL \(a binary STL of 2 triangles has 184 bytes, this file 177\)"),
    case("stl-binary-wrong-count", {"m.stl": stl_binary(n=3)}, "info m.stl", r"a binary STL of 3 triangles has 234 bytes, this file 184"),
    case("stl-binary-no-triangles", {"m.stl": stl_binary(F=[])}, "info m.stl", r"the mesh is empty"),
    case("stl-binary-nan", {"m.stl": stl_binary(V=[(0, 0, 0), (float("nan"), 0, 0), (0, 1, 0), (1, 1, 0.5)])}, "info m.stl", r"NaN or Inf"),
    case("stl-fifo", {"m.stl": FIFO}, "info m.stl", r"m\.stl: not a regular file \(a named pipe\)"),
    # -- VTK legacy and XML
    case("vtk-empty", {"m.vtk": ""}, "info m.vtk", r"m\.vtk: the file is empty"),
    case("vtk-garbage", {"m.vtk": "hello\n"}, "info m.vtk", r"VTK could not read any polygons"),
    case("vtk-truncated", {"m.vtk": VTK[:-14]}, "info m.vtk", r"m\.vtk: VTK could not read any polygons from this file; is it a complete VTK PolyData file\?"),
    case("vtk-nan", {"m.vtk": VTK.replace("0 0 0 1 0 0", "0 0 0 nan 0 0")}, "info m.vtk", r"NaN or Inf"),
    case("vtk-1e200", {"m.vtk": VTK.replace("0 0 0 1 0 0", "0 0 0 1e200 0 0")}, "info m.vtk", r"is out of range"),
    case("vtk-index-past", {"m.vtk": VTK.replace("3 1 3 2", "3 1 7 2")}, "info m.vtk", r"face 1 = \[1, 7, 2\] indexes past the 4 vertices"),
    case("vtk-folder", {"m.vtk": FOLDER}, "info m.vtk", r"not a regular file \(a folder\)"),
    case("vtp-garbage", {"m.vtp": "<VTKFile"}, "info m.vtp", r"VTK could not read any polygons"),
    case("vtp-truncated", {"m.vtp": VTP[:200]}, "info m.vtp", r"VTK could not read any polygons"),
    case("vtp-nan", {"m.vtp": VTP.replace("0 0 0 1 0 0", "0 0 0 nan 0 0")}, "info m.vtp", r"m\.vtp: 1 vertices have NaN or Inf coordinates"),
    case("vtp-symlink-loop", {"m.vtp": link("m.vtp")}, "info m.vtp", r"symbolic link loop"),
    case("vtp-fifo", {"m.vtp": FIFO}, "info m.vtp", r"not a regular file \(a named pipe\)"),
    # -- file types
    case("unknown-suffix", {"m.xyz": "1 2 3\n"}, "info m.xyz", r"m\.xyz: unsupported file type '\.xyz': give a project file \(\.json\) or a mesh file \(\.obj, \.off"),
    case("unknown-suffix-obj-text", {"m.txt": OBJ}, "info m.txt", r"unsupported file type '\.txt'"),
    case("link-without-suffix", {"m": OBJ, "l": link("m")}, "info l", r"l: corrupt project file, not valid JSON.*a mesh file must be named with its format's suffix"),
    # -- project files
    case("project-bad-json", {"p.json": '{"format": "skinviz-project",'}, "info p.json", r"p\.json: corrupt project file, not valid JSON \(line 1"),
    case("project-empty", {"p.json": ""}, "info p.json", r"p\.json: corrupt project file"),
    case("project-not-object", {"p.json": "[1, 2]"}, "info p.json", r"not a JSON object"),
    case("project-not-utf8", {"p.json": b'{"format": "\xff"}'}, "info p.json", r"byte 12 is not UTF-8"),
    case("project-other-format", {"p.json": '{"format": "other", "version": 1}'}, "info p.json", r"not a skinviz project \(format is 'other'"),
    case("project-newer-version", {"p.json": project(version=7)}, "info p.json", r"newer skinviz \(project version 7.*Upgrade"),
    case("project-version-string", {"p.json": project(version="1")}, "info p.json", r"no valid version number \('1'\)"),
    case("project-mesh-path-number", {"p.json": project(mesh={"path": 5})}, "info p.json", r"mesh\.path must be a non-empty string \(a file name\), got 5"),
    case("project-mesh-part-list", {"p.json": project(mesh={"part": ["hand"]})}, "info p.json", r"mesh\.part must be a non-empty string"),
    case("project-mesh-both", {"p.json": project(mesh={"part": "hand", "path": "m.obj"})}, "info p.json", r"'mesh' must be \{\"part\": NAME\} or"),
    case("project-unknown-part", {"p.json": project(mesh={"part": "elbow"})}, "info p.json", r"unknown body part 'elbow'"),
    case("project-missing-mesh", {"p.json": project(mesh={"path": "nope.ply"})}, "info p.json", r"nope\.ply: no such mesh file"),
    case("project-bad-mesh", {"p.json": project(mesh={"path": "m.obj"}), "m.obj": OBJ.replace("f 1 2 3", "f 0 1 2")}, "info p.json", r"m\.obj:5: face index 0"),
    case("project-axis-number", {"p.json": project(projection={"axis": 5})}, "info p.json", r"projection\.axis must be a list of 3 numbers, got 5"),
    case("project-scale-string", {"p.json": project(furrows={"scale": "big"})}, "info p.json", r"furrows\.scale must be a number, got 'big'"),
    case("project-kind-number", {"p.json": project(projection={"kind": 3})}, "info p.json", r"projection\.kind must be a string, got 3"),
    case("project-scale-out-of-range", {"p.json": project(furrows={"scale": 9})}, "info p.json", r"FurrowParams\.scale = 9 is out of range \[0\.5, 2\.0\]"),
    case("project-section-not-object", {"p.json": project(shading=[1])}, "info p.json", r"section 'shading' must be an object, got list"),
    case("project-unknown-field", {"p.json": project(furrows={"scael": 1})}, "info p.json", r"unknown furrows parameters scael; known:"),
    case("project-unknown-section", {"p.json": project(extra=1)}, "info p.json", r"unknown sections extra"),
    case("project-constraints-not-list", {"p.json": project(constraints={"vertex": 1})}, "info p.json", r"'constraints' must be a list"),
    case("project-constraint-fields", {"p.json": project(constraints=[{"vertex": 1}])}, "info p.json", r"constraint 0 must have vertex, d1, d2"),
    case("project-constraint-d1-number", {"p.json": project(constraints=[{"vertex": 1, "d1": 1, "d2": [0, 1, 0]}])}, "info p.json", r"constraint 0: 'd1' must be a list of three numbers, got 1"),
    case("project-vertex-past", {"p.json": project(constraints=[{"vertex": 999999, "d1": [1, 0, 0], "d2": [0, 1, 0]}])}, "info p.json", r"Constraint\.vertex = 999999 is past the mesh's 6517 vertices"),
    case("project-vertex-negative", {"p.json": project(constraints=[{"vertex": -1, "d1": [1, 0, 0], "d2": [0, 1, 0]}])}, "info p.json", r"Constraint\.vertex = -1 must be a non-negative integer"),
    case("project-deep-nesting", {"p.json": DEEP}, "info p.json", r"p\.json: corrupt project file: its JSON is nested too deeply"),
    case("project-dev-zero", {"p.json": link("/dev/zero")}, "info p.json", r"p\.json: larger than the 64 MiB a project file may have"),
    case("project-huge", {"p.json": sparse(65 * 2**20)}, "info p.json", r"p\.json: 65\.0 MiB, larger than the 64 MiB"),
    case("project-folder", {"p.json": FOLDER}, "info p.json", r"p\.json: not a regular file \(a folder\); give a project file"),
    case("project-symlink-loop", {"p.json": link("p.json")}, "info p.json", r"p\.json: symbolic link loop"),
    case("project-unreadable", {"p.json": unreadable(project())}, "info p.json", r"p\.json: permission denied", needs=NOT_ROOT),
    case("project-missing", {}, "info p.json", r"p\.json: no such project file"),
    case("target-unknown", {}, "info elbow", r"'elbow' is neither a bundled part"),
    # -- --set
    case("set-unknown-name", {}, "info hand --set bogus=1", r"--set 'bogus=1': no parameter named 'bogus'"),
    case("set-unknown-section", {}, "info hand --set foo.scale=1", r"unknown section 'foo'"),
    case("set-unknown-field", {}, "info hand --set furrows.bogus=1", r"FurrowParams has no parameter bogus"),
    case("set-no-equals", {}, "info hand --set scale", r"expected name=value"),
    case("set-out-of-range", {}, "info hand --set scale=7", r"FurrowParams\.scale = 7 is out of range \[0\.5, 2\.0\]"),
    case("set-nan", {}, "info hand --set scale=NaN", r"FurrowParams\.scale = nan is out of range"),
    case("set-nan-lowercase", {}, "info hand --set scale=nan", r"FurrowParams\.scale = 'nan' is not a number"),
    case("set-infinity", {}, "info hand --set noise=Infinity", r"FurrowParams\.noise = inf is out of range"),
    case("set-wrong-type", {}, "info hand --set scale=big", r"FurrowParams\.scale = 'big' is not a number"),
    case("set-int-not-integer", {}, "info hand --set seed=1.5", r"FurrowParams\.seed = 1\.5 is not an integer"),
    case("set-axis-number", {}, "info hand --set axis=1", r"ProjectionParams\.axis = 1 must be three finite numbers"),
    case("set-axis-zero", {}, "info hand --set axis=0,0,0", r"axis = \(0\.0, 0\.0, 0\.0\) is the zero vector"),
    case("set-bool", {}, "info hand --set square=maybe", r"ProjectionParams\.square = 'maybe' must be true or false"),
    case("set-choice", {}, "info hand --set kind=sphere", r"ProjectionParams\.kind = 'sphere' is not one of planar, cylindrical, lscm"),
    case("set-lscm-bowtie", {"m.obj": BOWTIE}, "info m.obj --set projection.kind=lscm", r"the lscm mapping needs a manifold mesh.*bowtie"),
    case("set-atlas-bowtie", {"m.obj": BOWTIE}, "info m.obj --set projection.kind=atlas", r"the atlas mapping needs a manifold mesh.*bowtie"),
    case("set-mesh-uv-missing", {"m.obj": BOWTIE}, "info m.obj --set projection.kind=mesh_uv", r"m\.obj: the mesh has no texture coordinates.*use projection\.kind = atlas"),
    case("set-mesh-uv-outside", {"m.obj": "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 2 0\nvt 0 1\nf 1/1 2/2 3/3\n"}, "info m.obj --set projection.kind=mesh_uv", r"1 faces have texture coordinates outside \[0, 1\]"),
    case("set-mesh-uv-flat", {"m.obj": "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 0.5 0.5\nvt 1 1\nf 1/1 2/2 3/3\n"}, "info m.obj --set projection.kind=mesh_uv", r"1 faces have zero area in their texture coordinates"),
    case("obj-vt-past-end", {"m.obj": "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/1 2/2 3/3\n"}, "info m.obj --set projection.kind=mesh_uv", r"m\.obj: 1 of 1 faces have no texture coordinates"),
    case("glb-garbage", {"m.glb": "not a glb at all"}, "info m.glb", r"m\.glb: not a readable glTF 2\.0 file"),
    case("gltf-no-meshes", {"m.gltf": '{"asset": {"version": "2.0"}}'}, "info m.gltf", r"m\.gltf: the glTF file has no meshes"),
    case("export-onto-folder", {"hand.glb": FOLDER}, "export hand -o hand.glb", r"-o hand\.glb is a folder; give a file name such as hand\.glb"),
    case("export-unwritable-folder", {"ro": READONLY_FOLDER}, "export hand -o ro/hand.glb", r"the folder ro is not writable; choose another folder", needs=NOT_ROOT),
    case("export-suffix", {}, "export hand -o hand.fbx", r"unknown export type '\.fbx'; use \.glb .* or \.obj"),
    case("export-no-folder", {}, "export hand -o out/hand.glb", r"the folder out does not exist; create it first"),
    case("export-planar-mesh-uv-missing", {"m.obj": OBJ}, "export m.obj -o m.glb --set projection.kind=mesh_uv", r"m\.obj: the mesh has no texture coordinates"),
    case("set-lscm-closed", {"m.obj": "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 2 3 4\nf 3 1 4\n"}, "info m.obj --set projection.kind=lscm", r"lscm mapping needs a mesh with a boundary"),
    # -- --resolution
    case("resolution-huge", {}, "fields hand -o f.png --resolution 100000", r"ProjectionParams\.resolution = 100000 is out of range \[64, 8192\]"),
    case("resolution-zero", {}, "fields hand -o f.png --resolution 0", r"resolution = 0 is out of range"),
    case("resolution-negative", {}, "fields hand -o f.png --resolution -5", r"resolution = -5 is out of range"),
    case("resolution-not-int", {}, "fields hand -o f.png --resolution big", r"argument --resolution: invalid int value: 'big'"),
    case("set-resolution-huge", {}, "info hand --set resolution=1e9", r"resolution = 1000000000\.0 is out of range"),
    # -- fields and save write nothing on a bad input
    case("fields-bad-mesh", {"m.ply": ply(nf=9)}, "fields m.ply -o f.png", r"PLY data ends early"),
    case("fields-bad-set", {}, "fields hand -o f.png --set spacing=3", r"no parameter named 'spacing'"),
    case("save-missing-mesh", {}, "save no-such.ply -o p.json", r"the project's mesh cannot be loaded: .*no-such\.ply: no such mesh file"),
    case("save-bad-mesh", {"m.obj": OBJ.replace("f 1 2 3", "f 1 2 9")}, "save m.obj -o p.json", r"face index 9 indexes past the 4 vertices"),
    case("save-vertex-past", {"q.json": project(constraints=[{"vertex": 999999, "d1": [1, 0, 0], "d2": [0, 1, 0]}])}, "save q.json -o p.json", r"vertex = 999999 is past the mesh's 6517 vertices"),
    case("save-onto-folder", {"d": FOLDER}, "save hand -o d", r"d: cannot save a project onto a folder; give a file name, e.g\. d/project\.json"),
    case("save-onto-fifo", {"p.json": FIFO}, "save hand -o p.json", r"p\.json: cannot save a project onto a named pipe"),
    case("save-bad-set", {}, "save hand -o p.json --set scale=0", r"FurrowParams\.scale = 0 is out of range"),
    # -- render and generate options are checked before any work
    case("render-zoom-0", {}, "render hand -o z.png --zoom 0", r"--zoom = 0\.0: expected a number from 0\.01 to 100"),
    case("render-zoom-nan", {}, "render hand -o z.png --zoom nan", r"--zoom = nan"),
    case("render-view-nan", {}, "render hand -o z.png --view nan,nan", r"--view = nan,nan: azimuth and elevation must be finite"),
    case("render-light-zero", {}, "render hand -o z.png --light 0,0,0", r"--light = 0,0,0: expected a non-zero direction"),
    case("render-bad-suffix", {}, "render hand -o r.xyz", r"-o r\.xyz: unknown image type '\.xyz'"),
    case("render-no-dir", {}, "render hand -o no/such/dir/r.png", r"the folder no/such/dir does not exist"),
    case("render-onto-folder", {"d.png": FOLDER}, "render hand -o d.png", r"-o d\.png is a folder"),
    case("generate-onto-file", {"out": "x"}, "generate hand -o out", r"-o out is a file, not a folder"),
    case("generate-formats-bogus", {}, "generate hand -o out --formats bogus", r"formats \['bogus'\] not supported"),
    case("generate-formats-empty", {}, "generate hand -o out --formats ,", r"--formats ',' names no format"),
    # -- sweep files: every point is made and checked, and the options, folder and scheduler, before any work
    case("sweep-missing-file", {}, "sweep s.toml -o out", r"s\.toml: no such sweep file"),
    case("sweep-bad-toml", {"s.toml": "[axes\n"}, "sweep s.toml -o out", r"s\.toml: not valid TOML"),
    case("sweep-unknown-key", {"s.toml": SWEEP_OK + "[colour]\n"}, "sweep s.toml -o out", r"s\.toml: unknown keys colour"),
    case("sweep-axis-unknown-name", {"s.toml": SWEEP + "[axes]\nsclae = [1, 2]\n"}, "sweep s.toml -o out", r"s\.toml: axis 'sclae': no parameter named 'sclae'"),
    case("sweep-axis-unknown-field", {"s.toml": SWEEP + "[axes]\nfurrows.sclae = [1]\n"}, "sweep s.toml -o out", r"axis 'furrows\.sclae': furrows has no parameter 'sclae'"),
    case("sweep-axis-unknown-section", {"s.toml": SWEEP + '[axes]\n"render.size" = [1]\n'}, "sweep s.toml -o out", r"axis 'render\.size': unknown section 'render'"),
    case("sweep-value-out-of-range", {"s.toml": SWEEP + "[axes]\nscale = [1.0, 5.0, 7]\n"}, "sweep s.toml -o out", r"2 of 3 points are invalid, nothing was run; the first \(scale=5\): FurrowParams\.scale = 5\.0 is out of range \[0\.5, 2\.0\]"),
    case("sweep-value-wrong-type", {"s.toml": SWEEP + '[axes]\nseed = [1, "two"]\n'}, "sweep s.toml -o out", r"the first \(seed=two\): FurrowParams\.seed = 'two' is not an integer"),
    case("sweep-work-explodes", {"s.toml": SWEEP.replace('"resolution=64"', '"resolution=64", "furrows.method=thesis"') + "[axes]\nwidth0 = [0, 100]\ndensity0 = [0]\ndensity1 = [0]\n"}, "sweep s.toml -o out", r"1 of 2 points are invalid.*f_width\(\|d\| = 0\) = 110 texels is more than 16 times the exclusion width"),
    case("sweep-surface-no-band", {"s.toml": SWEEP + "[axes]\nwidth0 = [0, 100]\ndensity0 = [0]\ndensity1 = [0]\n"}, "sweep s.toml -o out", r"2 of 2 points are invalid.*f_density\(\|d\| = 0\) = 0 mm must be > 0 .*raise density0/density1"),
    case("sweep-surface-too-wide", {"s.toml": SWEEP + "[axes]\nwidth0 = [0, 100]\n"}, "sweep s.toml -o out", r"1 of 2 points are invalid.*f_width\(\|d\| = 0\) = [0-9.]+ mm is above f_density"),
    case("sweep-set-out-of-range", {"s.toml": SWEEP_OK.replace("resolution=64", "resolution=9")}, "sweep s.toml -o out", r"s\.toml: set: ProjectionParams\.resolution = 9 is out of range"),
    case("sweep-base-missing-mesh", {"s.toml": SWEEP_OK.replace('"hand"', '"nope.ply"')}, "sweep s.toml -o out", r"base 'nope\.ply': .*nope\.ply: no such mesh file"),
    case("sweep-base-unknown", {"s.toml": SWEEP + '[axes]\nbase = ["hand", "elbow"]\n'}, "sweep s.toml -o out", r"base 'elbow': 'elbow' is neither a bundled part"),
    case("sweep-grid-too-big", {"s.toml": SWEEP + "[axes]\nseed = {start = 0, stop = 999}\nscale = {linspace = [0.5, 2, 1000]}\n"}, "sweep s.toml -o out", r"the sweep has 1000000 points \(seed 1000 x scale 1000\), more than the limit of 10000; .*--max-points 1000000"),
    case("sweep-grid-over-max-points", {"s.toml": SWEEP + "[axes]\nseed = {start = 0, stop = 4}\n"}, "sweep s.toml -o out --max-points 4", r"the sweep has 5 points \(seed 5\), more than the limit of 4"),
    case("sweep-axis-too-long", {"s.toml": SWEEP + "[axes]\nbump = {linspace = [0, 1, 100000000]}\n"}, "sweep s.toml -o out", r"linspace has 100000000 values, more than the 1000000 an axis may have"),
    case("sweep-range-infinite", {"s.toml": SWEEP + "[axes]\nbump = {start = 0, stop = inf, step = 1}\n"}, "sweep s.toml -o out", r"range needs finite numbers"),
    case("sweep-grid-samples", {"s.toml": "samples = 5\n" + SWEEP_OK}, "sweep s.toml -o out", r"samples apply to sampling = \"random\" only; remove them"),
    case("sweep-grid-seed", {"s.toml": "seed = 3\n" + SWEEP_OK}, "sweep s.toml -o out", r"seed apply to sampling = \"random\" only"),
    case("sweep-outputs-not-list", {"s.toml": SWEEP_OK.replace('["height"]', "5")}, "sweep s.toml -o out", r"outputs must be a non-empty list"),
    case("sweep-render-unknown-key", {"s.toml": SWEEP_OK + "[render]\ncolour = [1, 0, 0]\n"}, "sweep s.toml -o out", r"unknown \[render\] options colour; known: size"),
    case("sweep-render-size", {"s.toml": SWEEP_OK + "[render]\nsize = [0, 10]\n"}, "sweep s.toml -o out", r"\[render\] size = \[0, 10\]: width and height must be integers from 16 to 8192"),
    case("sweep-render-zoom", {"s.toml": SWEEP_OK + "[render]\nzoom = 0\n"}, "sweep s.toml -o out", r"\[render\] zoom = 0: expected a number from 0\.01 to 100"),
    case("sweep-render-light-zero", {"s.toml": SWEEP_OK + "[render]\nlight = [0, 0, 0]\n"}, "sweep s.toml -o out", r"\[render\] light = \[0, 0, 0\]: expected a non-zero direction"),
    case("sweep-output-is-file", {"s.toml": SWEEP_OK, "out": "x"}, "sweep s.toml -o out", r"-o out: is a file, not a folder"),
    case("sweep-output-under-file", {"s.toml": SWEEP_OK, "f": "x"}, "sweep s.toml -o f/out", r"-o f/out: f is a file, not a folder"),
    case("sweep-output-unwritable", {"s.toml": SWEEP_OK, "ro": READONLY_FOLDER}, "sweep s.toml -o ro/out", r"-o ro/out: ro is not writable", needs=NOT_ROOT),
    case("sweep-scheduler-unreachable", {"s.toml": SWEEP_OK}, "sweep s.toml -o out --scheduler tcp://127.0.0.1:1", r"--scheduler tcp://127\.0\.0\.1:1: no Dask scheduler answered within 5 s"),
    case("sweep-only-no-match", {"s.toml": SWEEP_OK}, "sweep s.toml -o out --only scale=1.9", r"--only scale=1\.9 matches none of the 2 points"),
    case("sweep-only-unknown-name", {"s.toml": SWEEP_OK}, "sweep s.toml -o out --only sclae=1", r"--only 'sclae=1': no parameter named 'sclae'"),
    case("sweep-only-out-of-range", {"s.toml": SWEEP_OK}, "sweep s.toml -o out --only scale=9", r"--only 'scale=9': FurrowParams\.scale = 9 is out of range"),
    case("sweep-timeout-negative", {"s.toml": SWEEP_OK}, "sweep s.toml -o out --timeout -1", r"--timeout -1\.0: expected a positive number of seconds"),
    case("sweep-workers-zero", {"s.toml": SWEEP_OK}, "sweep s.toml -o out --workers 0", r"--workers 0: expected a positive number of worker processes"),
    case("sweep-rerun-and-no-retry", {"s.toml": SWEEP_OK}, "sweep s.toml -o out --rerun-failed --no-retry-failed", r"argument --no-retry-failed: not allowed with argument --rerun-failed"),
    # -- hostile input: counts in headers that the file cannot hold (VTK would abort on them)
    case("vtk-points-1e10", {"m.vtk": VTK.replace("POINTS 4", "POINTS 10000000000")}, "info m.vtk", r"m\.vtk: the VTK header declares POINTS \(line 5\) = 30000000000, more than a \d+-byte file can hold"),
    case("vtk-polygons-1e10", {"m.vtk": VTK.replace("POLYGONS 2 8", "POLYGONS 10000000000 8")}, "info m.vtk", r"declares POLYGONS \(line 7\) = 10000000000"),
    case("vtk-polygons-size-1e10", {"m.vtk": VTK.replace("POLYGONS 2 8", "POLYGONS 2 10000000000")}, "info m.vtk", r"declares POLYGONS \(line 7\) = 10000000000"),
    case("vtk-point-data-1e10", {"m.vtk": VTK + "POINT_DATA 10000000000\n"}, "info m.vtk", r"declares POINT_DATA"),
    case("vtk-cell-count-past-list", {"m.vtk": VTK.replace("3 1 3 2\n", "38\n3 0 1 2\n3 1 3 2\n")}, "info m.vtk", r"m\.vtk: POLYGONS 2 8: cell 1 claims 38 points, more than the list has left"),
    case("vtk-cell-counts-short", {"m.vtk": VTK.replace("POLYGONS 2 8", "POLYGONS 3 8")}, "info m.vtk", r"POLYGONS 3 8: the list ends at cell 2 of 3"),
    case("vtk-cell-negative-count", {"m.vtk": VTK.replace("3 1 3 2\n", "-3 1 3 2\n")}, "info m.vtk", r"cell 1 claims -3 points"),
    case("vtp-offsets-1e10", {"m.vtp": VTP.replace(">3 6<", ">3 10000000000<")}, "info m.vtp", r"m\.vtp: VTK's reader (ran out of memory|crashed \(SIG\w+\)) on this file; the file is corrupt or declares more data than it holds|m\.vtp: the VTK polygons do not match"),
    case("vtp-connectivity-past-points", {"m.vtp": VTP.replace(">0 1 2 1 3 2<", ">0 1 2 1 3 9<")}, "info m.vtp", r"m\.vtp: face 1 = \[1, 3, 9\] indexes past the 4 vertices"),
    case("vtk-count-not-number", {"m.vtk": VTK.replace("POINTS 4", "POINTS x4")}, "info m.vtk", r"m\.vtk:5: POINTS 'x4' is not a count"),
    case("vtk-count-huge-digits", {"m.vtk": VTK.replace("POINTS 4", "POINTS " + HUGE)}, "info m.vtk", r"m\.vtk:5: POINTS '9+' is not a count"),
    case("vtp-points-1e10", {"m.vtp": VTP.replace('NumberOfPoints="4"', 'NumberOfPoints="10000000000"')}, "info m.vtp", r"m\.vtp: the VTK header declares NumberOfPoints = 10000000000"),
    case("vtp-polys-1e10", {"m.vtp": VTP.replace('NumberOfPolys="2"', 'NumberOfPolys="10000000000"')}, "info m.vtp", r"declares NumberOfPolys = 10000000000"),
    case("vtp-components-huge", {"m.vtp": VTP.replace('NumberOfComponents="3"', 'NumberOfComponents="1000000000"')}, "info m.vtp", r"NumberOfComponents=1000000000"),
    case("vtp-count-negative", {"m.vtp": VTP.replace('NumberOfPoints="4"', 'NumberOfPoints="-4"')}, "info m.vtp", r"NumberOfPoints=\"-4\" is not a count"),
    # -- hostile input: glTF offsets, strides and counts
    case("gltf-negative-stride", {"m.gltf": gltf(**{"bufferViews.0.byteStride": -12}), "m.bin": GLTF_BIN}, "info m.gltf", r"m\.gltf: glTF bufferView 0 byteStride = -12 is not an integer from 4 to 252"),
    case("gltf-huge-stride", {"m.gltf": gltf(**{"bufferViews.0.byteStride": 2**62}), "m.bin": GLTF_BIN}, "info m.gltf", r"byteStride = \d+ is not an integer from 4 to 252"),
    case("gltf-stride-too-small", {"m.gltf": gltf(**{"bufferViews.0.byteStride": 4}), "m.bin": GLTF_BIN}, "info m.gltf", r"byteStride 4 is less than an element's 12 bytes"),
    case("gltf-count-past-view", {"m.gltf": gltf(**{"accessors.0.count": 5}), "m.bin": GLTF_BIN}, "info m.gltf", r"accessor 0 \(POSITION\) reaches past the end of its bufferView"),
    case("gltf-count-huge", {"m.gltf": gltf(**{"accessors.0.count": 10**15}), "m.bin": GLTF_BIN}, "info m.gltf", r"claims 1000000000000000 elements"),
    case("gltf-count-negative", {"m.gltf": gltf(**{"accessors.0.count": -1}), "m.bin": GLTF_BIN}, "info m.gltf", r"count = -1 is not an integer from 1"),
    case("gltf-offset-negative", {"m.gltf": gltf(**{"accessors.0.byteOffset": -8}), "m.bin": GLTF_BIN}, "info m.gltf", r"byteOffset = -8 is not an integer from 0"),
    case("gltf-offset-float", {"m.gltf": gltf(**{"bufferViews.1.byteOffset": 1.5}), "m.bin": GLTF_BIN}, "info m.gltf", r"bufferView 1 byteOffset = 1\.5 is not an integer"),
    case("gltf-view-past-buffer", {"m.gltf": gltf(**{"bufferViews.1.byteLength": 100}), "m.bin": GLTF_BIN}, "info m.gltf", r"bufferView 1 \(read by accessor 1 \(indices\)\) reaches past the end of its buffer \(48 \+ 100 > 60 bytes\)"),
    case("gltf-accessor-missing", {"m.gltf": gltf(**{"meshes.0.primitives.0.attributes.POSITION": 7}), "m.bin": GLTF_BIN}, "info m.gltf", r"glTF accessor \(POSITION\) 7 does not exist \(the file has 2\)"),
    case("gltf-index-huge-int", {"m.gltf": gltf().replace('"POSITION": 0', '"POSITION": ' + HUGE), "m.bin": GLTF_BIN}, "info m.gltf", r"accessor \(POSITION\) index = inf is not an integer"),
    case("gltf-indices-not-triangles", {"m.gltf": gltf(**{"accessors.1.count": 5}), "m.bin": GLTF_BIN}, "info m.gltf", r"5 indices is not a whole number of triangles"),
    case("gltf-indices-past", {"m.gltf": gltf(**{"accessors.0.count": 2, "bufferViews.0.byteLength": 24}), "m.bin": GLTF_BIN}, "info m.gltf", r"indices of primitive 0 of mesh 0 reach past its 2 vertices"),
    case("gltf-position-type", {"m.gltf": gltf(**{"accessors.0.type": "VEC2"}), "m.bin": GLTF_BIN}, "info m.gltf", r"accessor 0 \(POSITION\) has componentType 5126 and type 'VEC2'; expected one of 5126 and VEC3"),
    case("gltf-no-attributes", {"m.gltf": gltf(**{"meshes.0.primitives.0": {"indices": 1}}), "m.bin": GLTF_BIN}, "info m.gltf", r"m\.gltf: glTF primitive 0 of mesh 0 has no POSITION attribute"),
    case("gltf-attributes-list", {"m.gltf": gltf(**{"meshes.0.primitives.0.attributes": [0]}), "m.bin": GLTF_BIN}, "info m.gltf", r"has no POSITION attribute"),
    case("gltf-primitives-missing", {"m.gltf": gltf(**{"meshes.0": {}}), "m.bin": GLTF_BIN}, "info m.gltf", r"glTF mesh 0 has no primitives"),
    case("gltf-mesh-not-object", {"m.gltf": gltf(meshes=[5])}, "info m.gltf", r"glTF mesh 0 is not a JSON object"),
    case("gltf-document-list", {"m.gltf": "[1, 2]"}, "info m.gltf", r"glTF document is not a JSON object"),
    case("gltf-sparse-index-past", {"m.gltf": gltf(**{"accessors.0.sparse": {"count": 1, "indices": {"bufferView": 1, "byteOffset": 4, "componentType": 5123}, "values": {"bufferView": 0}}, "accessors.0.count": 2, "bufferViews.0.byteLength": 24}), "m.bin": GLTF_BIN}, "info m.gltf", r"sparse indices must increase and stay below the accessor's count 2"),
    case("gltf-sparse-count-past", {"m.gltf": gltf(**{"accessors.0.sparse": {"count": 9, "indices": {"bufferView": 1, "componentType": 5123}, "values": {"bufferView": 0}}}), "m.bin": GLTF_BIN}, "info m.gltf", r"sparse count = 9 is not an integer from 1 to 4"),
    case("gltf-sparse-bad-type", {"m.gltf": gltf(**{"accessors.0.sparse": {"count": 1, "indices": {"bufferView": 1, "componentType": 5126}, "values": {"bufferView": 0}}}), "m.bin": GLTF_BIN}, "info m.gltf", r"sparse indices have componentType 5126"),
    case("glb-junk-after-magic", {"m.glb": b"glTF" + bytes(range(256)) * 4}, "info m.glb", r"m\.glb: not a readable glTF 2\.0 file"),
    case("glb-length-past-end", {"m.glb": glb()[:-8]}, "info m.glb", r"the header gives a length of \d+ bytes, the file has \d+ \(truncated\?\)"),
    case("glb-json-junk", {"m.glb": b"glTF" + struct.pack("<II", 2, 28) + struct.pack("<II", 8, 0x4E4F534A) + b"\xff{junk}!"}, "info m.glb", r"byte 0 of its JSON is not UTF-8"),
    case("glb-version-1", {"m.glb": b"glTF" + struct.pack("<II", 1, 28) + bytes(16)}, "info m.glb", r"binary glTF version 1; only 2 is read"),
    case("glb-no-bin-chunk", {"m.glb": glb()[:12 + 8 + len(json.dumps(gltf_doc(buffers=[{"byteLength": 60}])))]}, "info m.glb", r"m\.glb: not a readable glTF 2\.0 file"),
    # -- hostile input: glTF buffers read only from the model's folder
    case("gltf-uri-absolute", {"m.gltf": gltf(**{"buffers.0.uri": "/etc/passwd"})}, "info m.gltf", r"buffer 0 uri '/etc/passwd' is not a relative path: external buffers are read only from the model's folder"),
    case("gltf-uri-file-url", {"m.gltf": gltf(**{"buffers.0.uri": "file:///etc/passwd"})}, "info m.gltf", r"uri 'file:///etc/passwd' is not a relative path"),
    case("gltf-uri-climbs", {"m.gltf": gltf(**{"buffers.0.uri": "../../m.bin"})}, "info m.gltf", r"uri '\.\./\.\./m\.bin' leads out of the model's folder"),
    case("gltf-uri-climbs-encoded", {"m.gltf": gltf(**{"buffers.0.uri": "%2e%2e/%2e%2e/m.bin"})}, "info m.gltf", r"leads out of the model's folder"),
    case("gltf-uri-symlink-out", {"m.gltf": gltf(), "m.bin": link("/etc/passwd")}, "info m.gltf", r"uri 'm\.bin' leads out of the model's folder"),
    case("gltf-uri-missing", {"m.gltf": gltf()}, "info m.gltf", r"m\.gltf: glTF buffer 0: its file 'm\.bin' cannot be read \(no such glTF buffer file"),
    case("gltf-uri-folder", {"m.gltf": gltf(), "m.bin": FOLDER}, "info m.gltf", r"its file 'm\.bin' cannot be read \(not a regular file \(a folder\)"),
    case("gltf-uri-fifo", {"m.gltf": gltf(), "m.bin": FIFO}, "info m.gltf", r"its file 'm\.bin' cannot be read \(not a regular file \(a named pipe\)"),
    case("gltf-uri-short-file", {"m.gltf": gltf(), "m.bin": GLTF_BIN[:30]}, "info m.gltf", r"its file 'm\.bin' has 30 bytes, less than the buffer's byteLength 60"),
    case("gltf-uri-nul", {"m.gltf": gltf(**{"buffers.0.uri": "m.bin\u0000x"}), "m.bin": GLTF_BIN}, "info m.gltf", r"contains a NUL byte"),
    case("gltf-uri-not-string", {"m.gltf": gltf(**{"buffers.0.uri": 5})}, "info m.gltf", r"glTF buffer 0 uri is not a string"),
    case("gltf-data-uri-bad", {"m.gltf": gltf(**{"buffers.0.uri": "data:application/octet-stream;base64,@@@"})}, "info m.gltf", r"the data: URI is not valid base64"),
    # -- hostile input: files that would give a wrong mesh silently
    case("stl-ascii-facet-2-vertices", {"m.stl": "solid t\n" + STL_FACET.replace("   vertex 0 1 0\n", "") + "endsolid t\n"}, "info m.stl", r"m\.stl:6: ASCII STL facet 1 has 2 vertices; a facet has exactly 3"),
    case("stl-ascii-facet-4-vertices", {"m.stl": "solid t\n" + STL_FACET.replace("   vertex 0 1 0\n", "   vertex 0 1 0\n   vertex 1 1 0\n") + "endsolid t\n"}, "info m.stl", r"m\.stl:7: ASCII STL facet 1 has more than 3 vertices"),
    case("stl-ascii-vertex-2-coordinates", {"m.stl": "solid t\n" + STL_FACET.replace("vertex 1 0 0", "vertex 1 0") + "endsolid t\n"}, "info m.stl", r"m\.stl:5: ASCII STL vertex needs 3 coordinates"),
    case("stl-ascii-no-loop", {"m.stl": "solid t\n" + STL_FACET.replace("  outer loop\n", "") + "endsolid t\n"}, "info m.stl", r"m\.stl:3: ASCII STL: 'vertex' where 'outer' was expected"),
    case("stl-ascii-no-facets", {"m.stl": "solid t\nendsolid t\n"}, "info m.stl", r"the mesh is empty"),
    case("ply-duplicate-x", {"m.ply": PLY_HEAD.replace("property float z", "property float x") + "element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"}, "info m.ply", r"m\.ply: header line 6: element 'vertex' has a second property 'x'"),
    case("ply-two-vertex-elements", {"m.ply": PLY_HEAD + "element vertex 3\nproperty float x\nend_header\n"}, "info m.ply", r"m\.ply: header line 7: a second element 'vertex'; a PLY file has one of each"),
    case("ply-element-without-properties", {"m.ply": PLY_HEAD + "element face 4294967295\nend_header\n0 0 0\n1 0 0\n0 1 0\n"}, "info m.ply", r"m\.ply: PLY element 'face' has 4294967295 rows but no properties"),
    case("ply-count-past-bytes", {"m.ply": ply(binary=True, nf=10**12)}, "info m.ply", r"PLY element 'face' claims 1000000000000 rows, more than the file's 74 bytes of data can hold"),
    case("ply-count-huge-digits", {"m.ply": PLY_HEAD.replace("vertex 3", "vertex " + HUGE) + "end_header\n"}, "info m.ply", r"expected 'element NAME COUNT'"),
    case("ply-binary-list-count-negative", {"m.ply": "ply\nformat binary_little_endian 1.0\nelement face 1\nproperty list char int vertex_indices\nend_header\n\xff"}, "info m.ply", r"PLY data ends early|fewer than 3"),
    # -- hostile input: sizes refused before reading
    case("obj-sparse-10g", {"m.obj": sparse(10 * 2**30)}, "info m.obj", r"m\.obj: 10\.0 GiB, larger than the 4 GiB a mesh file may have"),
    case("obj-dev-zero", {"m.obj": link("/dev/zero")}, "info m.obj", r"m\.obj: not a regular file \(a character device\)"),
    case("glb-dev-zero", {"m.glb": link("/dev/zero")}, "info m.glb", r"not a regular file \(a character device\)"),
    case("metrics-image-12288", {"h.pgm": pgm(12288, 12288)}, "metrics h.pgm", r"h\.pgm: 12288x12288 pixels is more than the 67108864 a height image may have"),
    case("metrics-image-dev-zero", {"h.png": link("/dev/zero")}, "metrics h.png", r"h\.png: not a regular file \(a character device\)"),
    case("metrics-image-fifo", {"h.png": FIFO}, "metrics h.png", r"h\.png: not a regular file \(a named pipe\)"),
    case("metrics-image-garbage", {"h.png": "not an image"}, "metrics h.png", r"h\.png: not a readable image"),
    case("metrics-image-missing", {}, "metrics h.png", r"h\.png: no such height image"),
    # -- hostile input: absurd numbers in project files, --set, sweep files and options
    case("project-seed-5000-digits", {"p.json": project(furrows={"seed": "SEED"}).replace('"SEED"', HUGE)}, "info p.json", r"FurrowParams\.seed = <an integer of 5000 digits> is out of range"),
    case("project-seed-300-digits", {"p.json": project(furrows={"seed": "SEED"}).replace('"SEED"', BIG)}, "info p.json", r"FurrowParams\.seed = <an integer of 300 digits> is out of range"),
    case("project-scale-300-digits", {"p.json": project(furrows={"scale": "S"}).replace('"S"', BIG)}, "info p.json", r"FurrowParams\.scale = <an integer of 300 digits> is out of range"),
    case("project-resolution-negative-huge", {"p.json": project(projection={"resolution": "R"}).replace('"R"', "-" + HUGE)}, "info p.json", r"ProjectionParams\.resolution = -<an integer of 5000 digits> is out of range"),
    case("project-version-5000-digits", {"p.json": project().replace('"version": 1', '"version": ' + HUGE)}, "info p.json", r"no valid version number"),
    case("project-vertex-5000-digits", {"p.json": project(constraints=[{"vertex": "V", "d1": [1, 0, 0], "d2": [0, 1, 0]}]).replace('"V"', HUGE)}, "info p.json", r"Constraint\.vertex = <an integer of 5000 digits> must be a non-negative integer"),
    case("project-d1-300-digits", {"p.json": project(constraints=[{"vertex": 1, "d1": ["D", 0, 0], "d2": [0, 1, 0]}]).replace('"D"', BIG)}, "info p.json", r"Constraint\.d1 at vertex 1 = \(<an integer of 300 digits>, 0, 0\) must be three numbers"),
    case("project-axis-5000-digits", {"p.json": project(projection={"axis": ["A", 0, 0]}).replace('"A"', HUGE)}, "info p.json", r"ProjectionParams\.axis = .* must be three finite numbers"),
    case("project-center-1e308", {"p.json": project(projection={"kind": "cylindrical", "center": [1e308, 0, 0]})}, "info p.json", r"ProjectionParams\.center = .* is out of range: coordinates must be within \+-1e\+30"),
    case("project-mesh-path-nul", {"p.json": project(mesh={"path": "m\u0000.obj"})}, "info p.json", r"a file name cannot contain a NUL byte"),
    case("set-seed-5000-digits", {}, "info hand --set seed=" + HUGE, r"FurrowParams\.seed = <an integer of 5000 digits> is out of range"),
    case("set-seed-300-digits", {}, "info hand --set seed=" + BIG, r"FurrowParams\.seed = <an integer of 300 digits> is out of range"),
    case("set-margin-300-digits", {}, "info hand --set margin=" + BIG, r"ProjectionParams\.margin = <an integer of 300 digits> is out of range"),
    case("set-center-1e308", {}, "info hand --set kind=cylindrical --set center=1e308,0,0", r"ProjectionParams\.center = .* is out of range"),
    case("set-deep-nesting", {}, "info hand --set axis=" + "[" * 100000, r"nested too deeply"),
    case("option-seed-5000-digits", {}, "generate hand -o out --seed " + HUGE, r"argument --seed: <an integer of 5000 digits> is out of range"),
    case("option-resolution-300-digits", {}, "generate hand -o out --resolution " + BIG, r"argument --resolution: <an integer of 300 digits> is out of range"),
    case("option-workers-300-digits", {"s.toml": SWEEP_OK}, "sweep s.toml -o out --workers " + BIG, r"--workers|workers"),
    case("render-light-1e308", {}, "render hand -o r.png --light 1e308,0,0", r"--light = 1e308,0,0: expected a non-zero direction x,y,z of finite numbers \(each within \+-1e15\)"),
    case("render-view-1e308", {}, "render hand -o r.png --view 1e308,0", r"--view = 1e308,0: azimuth and elevation must be within"),
    case("render-size-300-digits", {}, "render hand -o r.png --size " + BIG + "x10", r"--size = 9+x10: width and height must be 16 to 8192 pixels"),
    case("sweep-axis-5000-digits", {"s.toml": SWEEP + "[axes]\nseed = [" + HUGE + "]\n"}, "sweep s.toml -o out", r"s\.toml: line 5: 'seed': an integer of 5000 digits"),
    case("sweep-axis-300-digits", {"s.toml": SWEEP + "[axes]\nseed = [1, " + BIG + "]\n"}, "sweep s.toml -o out", r"FurrowParams\.seed = <an integer of 300 digits> is out of range"),
    case("sweep-range-300-digits", {"s.toml": SWEEP + "[axes]\nseed = {start = 0, stop = " + BIG + "}\n"}, "sweep s.toml -o out", r"axis 'seed': range: 9+ is not a finite number within \+-1e\+15"),
    case("sweep-range-step-1e-300", {"s.toml": SWEEP + "[axes]\nbump = {start = 0, stop = 1e10, step = 1e-300}\n"}, "sweep s.toml -o out", r"axis 'bump': range has too many values, more than the 1000000"),
    case("sweep-range-step-tiny", {"s.toml": SWEEP + "[axes]\nbump = {start = 0, stop = 1, step = 1e-300}\n"}, "sweep s.toml -o out", r"axis 'bump': range has \d+ values, more than the 1000000"),
    case("sweep-linspace-300-digits", {"s.toml": SWEEP + "[axes]\nbump = {linspace = [0, " + BIG + ", 3]}\n"}, "sweep s.toml -o out", r"linspace: 9+ is not a finite number"),
    case("sweep-random-300-digits", {"s.toml": 'sampling = "random"\nsamples = 2\n' + SWEEP + "[axes]\nbump = {low = 0, high = " + BIG + "}\n"}, "sweep s.toml -o out", r"high: 9+ is not a finite number"),
    case("sweep-render-light-1e308", {"s.toml": SWEEP_OK + "[render]\nlight = [1e308, 0, 0]\n"}, "sweep s.toml -o out", r"\[render\] light = \[1e\+308, 0, 0\]: expected numbers within \+-1e\+15"),
    case("sweep-render-size-300-digits", {"s.toml": SWEEP_OK + "[render]\nsize = [" + BIG + ", 10]\n"}, "sweep s.toml -o out", r"width and height must be integers from 16 to 8192"),
    case("sweep-not-utf8", {"s.toml": b"base = \"h\xffand\"\n"}, "sweep s.toml -o out", r"s\.toml:1: not a sweep file: byte 9 is not UTF-8 text"),
    case("sweep-center-1e308", {"s.toml": SWEEP + '[axes]\n"projection.center" = [[1e308, 0, 0]]\n'}, "sweep s.toml -o out", r"ProjectionParams\.center = .* is out of range"),
    case("sweep-metrics-threshold-nan", {"s.toml": SWEEP_OK + "[metrics]\nthreshold = nan\n"}, "sweep s.toml -o out", r"s\.toml: \[metrics\] threshold = nan is out of range \(0\.0, 1\.0\]"),
    case("sweep-metrics-not-integer", {"s.toml": SWEEP_OK + "[metrics]\nborder_px = 2.5\n"}, "sweep s.toml -o out", r"\[metrics\] border_px = 2\.5 is not an integer"),
    case("sweep-base-nul", {"s.toml": SWEEP_OK.replace('"hand"', '"m\\u0000.obj"')}, "sweep s.toml -o out", r"base 'm\\x00\.obj': .*not a part, preset or file name \(empty, or with a NUL byte\)"),
    # -- hostile input: special files where a regular file is expected
    case("sweep-fifo", {"s.toml": FIFO}, "sweep s.toml -o out", r"s\.toml: not a regular file \(a named pipe\); give a sweep file"),
    case("sweep-dev-zero", {"s.toml": link("/dev/zero")}, "sweep s.toml -o out", r"s\.toml: not a regular file \(a character device\)"),
    case("sweep-folder", {"s.toml": FOLDER}, "sweep s.toml -o out", r"s\.toml: not a regular file \(a folder\)"),
    case("sweep-huge", {"s.toml": sparse(5 * 2**20)}, "sweep s.toml -o out", r"s\.toml: 5\.0 MiB, larger than the 4 MiB a sweep file may have"),
    # -- hostile input: nonsense that must be refused
    case("fields-spacing-0", {}, "fields hand -o f.png --spacing 0", r"argument --spacing: 0\.0 is out of range \(0\.0, 10000\.0\]"),
    case("fields-spacing-negative", {}, "fields hand -o f.png --spacing -3", r"argument --spacing: -3\.0 is out of range"),
    case("fields-spacing-nan", {}, "fields hand -o f.png --spacing nan", r"argument --spacing: nan is out of range"),
    case("fields-bad-suffix", {}, "fields hand -o out.xyz", r"-o out\.xyz: unknown picture type '\.xyz'; use one of \.png"),
    case("fields-onto-folder", {"f.png": FOLDER}, "fields hand -o f.png", r"-o f\.png is a folder"),
    case("generate-output-empty", {}, "generate hand -o ''", r"argument -o/--output: the path is empty"),
    case("render-output-empty", {}, "render hand -o ''", r"argument -o/--output: the path is empty"),
    case("metrics-threshold-bogus", {}, "metrics hand --threshold bogus", r"argument --threshold: 'bogus' is not a number; give a height in \(0, 1\] or 'otsu'"),
    case("metrics-threshold-nan", {}, "metrics hand --threshold nan", r"argument --threshold: nan is out of range"),
    case("metrics-texel-size-0", {}, "metrics hand --texel-size-mm 0", r"argument --texel-size-mm: 0\.0 is out of range"),
    case("metrics-texel-size-negative", {}, "metrics hand --texel-size-mm -1", r"argument --texel-size-mm: -1\.0 is out of range"),
    case("sweep-axes-one-parameter", {"s.toml": SWEEP + "[axes]\nscale = [1.0]\n\"furrows.scale\" = [1.5]\n"}, "sweep s.toml -o out", r"s\.toml: axes 'scale' and 'furrows\.scale' both name furrows\.scale; keep one axis per parameter"),
    case("sweep-report-only-missing", {"s.toml": SWEEP_OK}, "sweep s.toml -o out --report-only", r"-o out: no such sweep folder; --report-only rewrites the reports"),
    case("sweep-base-bad-mesh", {"s.toml": SWEEP_OK.replace('"hand"', '"m.obj"'), "m.obj": OBJ.replace("f 1 2 3", "f 1 2 9")}, "sweep s.toml -o out", r"s\.toml: base 'm\.obj': its mesh cannot be loaded: .*m\.obj:5: face index 9"),
    case("sweep-base-empty-mesh", {"s.toml": SWEEP_OK.replace('"hand"', '"m.stl"'), "m.stl": ""}, "sweep s.toml -o out", r"base 'm\.stl': its mesh cannot be loaded: .*m\.stl: the file is empty"),
    case("app-size-bogus", {}, "app hand --size axb", r"--size 'axb': expected WxH"),
    case("app-size-tiny", {}, "app hand --size 1x1", r"--size '1x1': expected WxH with whole numbers of pixels from 16 to 8192"),
    case("app-screenshot-suffix", {}, "app hand --screenshot x.xyz", r"--screenshot x\.xyz: unknown picture type '\.xyz'"),
    case("app-glb-junk", {"m.glb": b"glTF" + bytes(range(256))}, "app m.glb", r"m\.glb: not a readable glTF 2\.0 file"),
]
