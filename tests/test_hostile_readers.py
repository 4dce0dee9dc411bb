"""The mesh readers under hostile but valid input: what they must read right (a byte-order mark,
uppercase STL keywords, glTF sparse accessors, a large external buffer file of which only the
buffer is read, a buffer in a sub-folder), and the number checker on huge integers."""
from __future__ import annotations

import base64
import json
import os
import struct
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))

from bad_inputs import GLTF_BIN, OBJ, STL, TRI_F, TRI_V, glb, gltf, gltf_doc  # noqa: E402

from skinviz.geometry.mesh_formats import MeshError, read_mesh_file  # noqa: E402
from skinviz.numbers import HugeInteger, check_number, loads_json, parse_number  # noqa: E402
from skinviz.params import FurrowParams, ParameterError  # noqa: E402


def _faces_as_points(V, F):
    """The triangles as sorted tuples of corner positions (independent of vertex order)."""
    return sorted(tuple(sorted(map(tuple, np.round(V[f], 5)))) for f in F)


EXPECTED = _faces_as_points(np.array(TRI_V), np.array(TRI_F))


def test_obj_with_a_byte_order_mark_keeps_its_first_vertex(tmp_path):
    p = tmp_path / "m.obj"
    p.write_bytes(b"\xef\xbb\xbf" + OBJ.encode())
    V, F = read_mesh_file(p)
    assert V.shape == (4, 3) and V[0].tolist() == [0.0, 0.0, 0.0]
    assert _faces_as_points(V, F) == EXPECTED


@pytest.mark.parametrize("suffix,text", [(".stl", STL.upper()), (".stl", "\ufeff" + STL)])
def test_ascii_stl_in_uppercase_or_with_a_bom_is_read(tmp_path, suffix, text):
    p = tmp_path / f"m{suffix}"
    p.write_text(text, encoding="utf-8")
    V, F = read_mesh_file(p)
    assert _faces_as_points(V, F) == EXPECTED


def test_ply_with_a_bom_is_read(tmp_path):
    head = ("ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n"
            "element face 2\nproperty list uchar int vertex_indices\nend_header\n")
    body = "".join("%r %r %r\n" % v for v in TRI_V) + "".join("3 %d %d %d\n" % f for f in TRI_F)
    p = tmp_path / "m.ply"
    p.write_bytes(b"\xef\xbb\xbf" + (head + body).encode())
    V, F = read_mesh_file(p)
    assert _faces_as_points(V, F) == EXPECTED


def test_gltf_reads_the_two_triangles_in_millimetres(tmp_path):
    (tmp_path / "m.gltf").write_text(gltf())
    (tmp_path / "m.bin").write_bytes(GLTF_BIN)
    V, F = read_mesh_file(tmp_path / "m.gltf")
    assert _faces_as_points(V, F) == EXPECTED


def test_gltf_sparse_accessor_is_applied(tmp_path):
    """Sparse substitution moves vertex 3 to (2, 2, 2) mm: the mesh read is the file's, not the base's."""
    moved = struct.pack("<3f", 0.002, 0.002, 0.002)
    sparse_idx = struct.pack("<I", 3)
    data = GLTF_BIN + sparse_idx + moved
    doc = gltf_doc(**{"buffers.0.byteLength": len(data)})
    doc["bufferViews"] += [{"buffer": 0, "byteOffset": 60, "byteLength": 4},
                           {"buffer": 0, "byteOffset": 64, "byteLength": 12}]
    doc["accessors"][0]["sparse"] = {"count": 1, "indices": {"bufferView": 2, "componentType": 5125},
                                     "values": {"bufferView": 3}}
    (tmp_path / "m.gltf").write_text(json.dumps(doc))
    (tmp_path / "m.bin").write_bytes(data)
    V, F = read_mesh_file(tmp_path / "m.gltf")
    want = [list(v) for v in TRI_V]
    want[3] = [2.0, 2.0, 2.0]
    assert _faces_as_points(V, F) == _faces_as_points(np.array(want), np.array(TRI_F))


def test_gltf_accessor_without_view_is_zeros_plus_sparse(tmp_path):
    """An accessor with no bufferView starts as zeros; its sparse values are all there is."""
    pos = struct.pack("<9f", 0.0, 0.0, 0.0, 0.001, 0.0, 0.0, 0.0, 0.001, 0.0)
    data = pos + struct.pack("<3I", 0, 1, 2)
    doc = {"asset": {"version": "2.0"}, "buffers": [{"uri": "m.bin", "byteLength": len(data)}],
           "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": 36},
                           {"buffer": 0, "byteOffset": 36, "byteLength": 12}],
           "accessors": [{"componentType": 5126, "count": 3, "type": "VEC3",
                          "sparse": {"count": 3, "indices": {"bufferView": 1, "componentType": 5125},
                                     "values": {"bufferView": 0}}}],
           "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}]}
    (tmp_path / "m.gltf").write_text(json.dumps(doc))
    (tmp_path / "m.bin").write_bytes(data)
    V, F = read_mesh_file(tmp_path / "m.gltf")
    assert _faces_as_points(V, F) == [((0.0, 0.0, 0.0), (0.0, 1.0, 0.0), (1.0, 0.0, 0.0))]


def test_gltf_reads_only_the_buffer_of_a_huge_external_file(tmp_path):
    """A 2 GiB (sparse) file for a 60-byte buffer: the reader reads 60 bytes, not 2 GiB."""
    (tmp_path / "m.gltf").write_text(gltf())
    with open(tmp_path / "m.bin", "wb") as fh:
        fh.write(GLTF_BIN)
        fh.truncate(2 * 2**30)
    import resource

    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    V, F = read_mesh_file(tmp_path / "m.gltf")
    grown_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before
    assert _faces_as_points(V, F) == EXPECTED
    assert grown_kib < 100 * 1024, f"peak memory grew by {grown_kib} KiB"


def test_gltf_buffer_in_a_subfolder_and_a_data_uri_are_read(tmp_path):
    (tmp_path / "bin").mkdir()
    (tmp_path / "bin" / "my mesh.bin").write_bytes(GLTF_BIN)
    (tmp_path / "a.gltf").write_text(gltf(**{"buffers.0.uri": "bin/my%20mesh.bin"}))
    V, F = read_mesh_file(tmp_path / "a.gltf")
    assert _faces_as_points(V, F) == EXPECTED
    uri = "data:application/octet-stream;base64," + base64.b64encode(GLTF_BIN).decode()
    (tmp_path / "b.gltf").write_text(gltf(**{"buffers.0.uri": uri}))
    V, F = read_mesh_file(tmp_path / "b.gltf")
    assert _faces_as_points(V, F) == EXPECTED


def test_gltf_symlink_inside_the_folder_is_read_and_one_out_of_it_refused(tmp_path):
    inner = tmp_path / "model"
    inner.mkdir()
    (inner / "real.bin").write_bytes(GLTF_BIN)
    os.symlink("real.bin", inner / "m.bin")
    (inner / "m.gltf").write_text(gltf())
    V, F = read_mesh_file(inner / "m.gltf")
    assert _faces_as_points(V, F) == EXPECTED
    (tmp_path / "outside.bin").write_bytes(GLTF_BIN)
    os.remove(inner / "m.bin")
    os.symlink("../outside.bin", inner / "m.bin")
    with pytest.raises(MeshError, match=r"leads out of the model's folder"):
        read_mesh_file(inner / "m.gltf")


def test_glb_reads_the_two_triangles(tmp_path):
    (tmp_path / "m.glb").write_bytes(glb())
    V, F = read_mesh_file(tmp_path / "m.glb")
    assert _faces_as_points(V, F) == EXPECTED


def test_glb_with_a_byte_stride_reads_interleaved_positions(tmp_path):
    """Positions interleaved with a 4-byte pad (stride 16) read as the same triangles."""
    inter = b"".join(struct.pack("<3f", *(c / 1000 for c in v)) + b"\xaa" * 4 for v in TRI_V)
    data = inter + GLTF_BIN[48:]
    doc = gltf_doc(**{"bufferViews.0.byteLength": 64, "bufferViews.0.byteStride": 16,
                      "bufferViews.1.byteOffset": 64})
    (tmp_path / "m.glb").write_bytes(glb(doc, data))
    V, F = read_mesh_file(tmp_path / "m.glb")
    assert _faces_as_points(V, F) == EXPECTED


def test_huge_integers_are_kept_unconverted_and_refused_by_name():
    doc = loads_json('{"seed": ' + "7" * 100_000 + "}")
    assert isinstance(doc["seed"], HugeInteger) and doc["seed"].digits == 100_000
    with pytest.raises(ParameterError, match=r"FurrowParams\.seed = <an integer of 100000 digits> is out of range"):
        FurrowParams(seed=doc["seed"])
    with pytest.raises(ParameterError, match=r"FurrowParams\.seed = <an integer of about 40[01] digits>"):
        FurrowParams(seed=10**400)  # from Python: compared exactly, never turned into a float
    assert check_number(2**63 - 1, "seed", 0, 2**63 - 1, integer=True) == 2**63 - 1
    assert parse_number("1e3", "n", integer=True) == 1000
    for bad in ("nan", "inf", "-inf", "9" * 5000, "1.5"):
        with pytest.raises(ValueError):
            parse_number(bad, "--n", 0, 10, integer=True)


_PEAK = """
import sys
from skinviz.errors import SkinvizError
from skinviz.geometry.mesh_formats import read_mesh_file
import vtkmodules.vtkIOLegacy, vtkmodules.vtkFiltersCore  # imported before the peak is taken


def hwm():  # the peak resident size of this process image in KiB (ru_maxrss survives exec)
    with open("/proc/self/status") as fh:
        return next(int(ln.split()[1]) for ln in fh if ln.startswith("VmHWM:"))


base = hwm()
try:
    read_mesh_file(sys.argv[1])
    print("read", end=" ")
except SkinvizError as exc:
    print("refused", end=" ")
print(hwm() - base)
"""


def _peak_kib(path: Path) -> tuple[str, int]:
    import subprocess

    out = subprocess.run([sys.executable, "-c", _PEAK, str(path)], capture_output=True, text=True, check=True,
                         env={**os.environ, "OPENBLAS_NUM_THREADS": "1"}).stdout.split()
    return out[0], int(out[1])


def _binary_ply(path: Path, n: int, claim: int) -> None:
    rng = np.random.default_rng(0)
    V = rng.random((n, 3)).astype("<f4")
    head = (f"ply\nformat binary_little_endian 1.0\nelement vertex {claim}\nproperty float x\nproperty float y\n"
            f"property float z\nelement face {n}\nproperty list uchar int vertex_indices\nend_header\n").encode()
    idx = rng.integers(0, n, (n, 3)).astype("<i4")
    faces = np.zeros(n, dtype=[("c", "u1"), ("i", "<i4", 3)])
    faces["c"], faces["i"] = 3, idx
    path.write_bytes(head + V.tobytes() + faces.tobytes())


@pytest.mark.parametrize("fmt", ["ply", "vtk", "glb"])
def test_a_refused_input_peaks_at_most_1_5_times_the_valid_input_of_its_size(tmp_path, fmt):
    """A header that claims 100 times the data: refused, with at most 1.5 x the peak memory of
    reading the valid file of the same size (about 20 MB)."""
    n = 800_000
    valid, bad = tmp_path / f"ok.{fmt}", tmp_path / f"bad.{fmt}"
    if fmt == "ply":
        _binary_ply(valid, n, n)
        _binary_ply(bad, n, 100 * n)
    elif fmt == "vtk":
        rng = np.random.default_rng(1)
        pts = " ".join(f"{x:.5f}" for x in rng.random(3 * n // 4).tolist())
        polys = "".join(f"3 {a} {b} {c}\n" for a, b, c in rng.integers(0, n // 4, (n // 8, 3)).tolist())
        text = (f"# vtk DataFile Version 3.0\nt\nASCII\nDATASET POLYDATA\nPOINTS {n // 4} float\n{pts}\n"
                f"POLYGONS {n // 8} {n // 2}\n{polys}")
        valid.write_text(text)
        bad.write_text(text.replace(f"POINTS {n // 4} float", f"POINTS {25 * n} float"))
    else:
        rng = np.random.default_rng(2)
        pos = rng.random((n, 3)).astype("<f4").tobytes()
        idx = rng.integers(0, n, 3 * n).astype("<u4").tobytes()
        doc = gltf_doc(**{"bufferViews.0.byteLength": len(pos), "bufferViews.1.byteOffset": len(pos),
                          "bufferViews.1.byteLength": len(idx), "accessors.0.count": n, "accessors.1.count": 3 * n,
                          "accessors.1.componentType": 5125})
        valid.write_bytes(glb(doc, pos + idx))
        doc["accessors"][0]["count"] = 100 * n
        bad.write_bytes(glb(doc, pos + idx))
    assert abs(valid.stat().st_size - bad.stat().st_size) < 64
    what_ok, ok_kib = _peak_kib(valid)
    what_bad, bad_kib = _peak_kib(bad)
    assert (what_ok, what_bad) == ("read", "refused")
    print(f"{fmt}: {valid.stat().st_size / 2**20:.1f} MB; peak valid +{ok_kib / 1024:.0f} MiB,"
          f" refused +{bad_kib / 1024:.0f} MiB")
    assert bad_kib <= 1.5 * ok_kib, f"refused input peaked at {bad_kib} KiB, the valid one at {ok_kib} KiB"
