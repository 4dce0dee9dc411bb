import struct
import warnings

import numpy as np
import pytest

from skinviz.geometry.mesh import (
    PARTS,
    MeshError,
    MeshWarning,
    load_mesh,
    load_part,
    make_mesh,
    read_mesh_arrays,
    vertex_normals,
)

# 20 mm across: a plausible body-part size in mm (smaller meshes warn about their units)
QUAD_V = 20.0 * np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, 0.5, 1.0]], dtype=float)
# a square pyramid without its base: four triangles around the apex, plus the base as one quad
POLYS = [[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4], [3, 2, 1, 0]]


def write_obj(path, V, polys):
    with open(path, "w") as fh:
        fh.write("# test\n")
        for v in V:
            fh.write("v %r %r %r\n" % tuple(map(float, v)))
        for p in polys:
            fh.write("f " + " ".join(f"{i + 1}/{i + 1}" for i in p) + "\n")


def write_off(path, V, polys):
    with open(path, "w") as fh:
        fh.write(f"OFF\n{len(V)} {len(polys)} 0\n")
        for v in V:
            fh.write("%r %r %r\n" % tuple(map(float, v)))
        for p in polys:
            fh.write(f"{len(p)} " + " ".join(map(str, p)) + "\n")


def write_ply(path, V, polys, binary):
    head = ["ply", "format " + ("binary_little_endian" if binary else "ascii") + " 1.0",
            f"element vertex {len(V)}", "property float x", "property float y", "property float z",
            "property uchar red",
            f"element face {len(polys)}", "property list uchar int vertex_indices", "end_header"]
    with open(path, "wb") as fh:
        fh.write(("\n".join(head) + "\n").encode())
        for v in V:
            fh.write(struct.pack("<fffB", *v, 7) if binary else ("%r %r %r 7\n" % tuple(map(float, v))).encode())
        for p in polys:
            fh.write(struct.pack(f"<B{len(p)}i", len(p), *p) if binary else
                     (f"{len(p)} " + " ".join(map(str, p)) + "\n").encode())


def fan(polys):
    return [(p[0], p[i], p[i + 1]) for p in polys for i in range(1, len(p) - 1)]


def write_stl(path, V, polys, binary):
    tris = [V[list(t)] for t in fan(polys)]
    if binary:
        with open(path, "wb") as fh:
            fh.write(b"\0" * 80 + struct.pack("<I", len(tris)))
            for t in tris:
                fh.write(struct.pack("<12fH", 0, 0, 0, *t.ravel(), 0))
    else:
        with open(path, "w") as fh:
            fh.write("solid t\n")
            for t in tris:
                fh.write(" facet normal 0 0 0\n  outer loop\n")
                for p in t:
                    fh.write("   vertex %r %r %r\n" % tuple(map(float, p)))
                fh.write("  endloop\n endfacet\n")
            fh.write("endsolid t\n")


def canonical(V, F):
    """Triangles as sorted tuples of corner coordinates: comparable whatever the vertex order."""
    return sorted(tuple(sorted(tuple(np.round(V[i], 6)) for i in t)) for t in F)


@pytest.mark.parametrize("fmt", ["obj", "off", "ply-ascii", "ply-binary", "stl-ascii", "stl-binary", "vtk", "vtp"])
def test_every_format_reads_the_same_triangulated_mesh(tmp_path, fmt):
    path = tmp_path / f"m.{fmt.split('-')[0]}"
    if fmt == "obj":
        write_obj(path, QUAD_V, POLYS)
    elif fmt == "off":
        write_off(path, QUAD_V, POLYS)
    elif fmt.startswith("ply"):
        write_ply(path, QUAD_V, POLYS, fmt.endswith("binary"))
    elif fmt.startswith("stl"):
        write_stl(path, QUAD_V, POLYS, fmt.endswith("binary"))
    else:
        import pyvista as pv

        faces = np.concatenate([[len(p), *p] for p in POLYS])
        pv.PolyData(QUAD_V, faces).save(path, binary=fmt == "vtp")
    V, F = read_mesh_arrays(path)
    assert F.shape == (6, 3)
    got, want = canonical(V, F), canonical(QUAD_V, np.array(fan(POLYS)))
    if fmt in ("vtk", "vtp"):  # VTK may split the quad along the other diagonal
        apex = tuple(QUAD_V[4])
        got = [t for t in got if apex in t] + [len([t for t in got if apex not in t])]
        want = [t for t in want if apex in t] + [2]
    assert got == want
    m = load_mesh(path)
    assert m.n_faces == 6 and m.n_vertices == 5


def test_bundled_parts_match_their_documented_counts():
    expect = {"hand": (6517, 12989), "foot": (4460, 8871), "arm": (2595, 4968), "leg": (6903, 13604),
              "head": (16586, 33052)}
    for name, (nv, nf) in expect.items():
        m = load_part(name)
        assert (m.n_vertices, m.n_faces) == (nv, nf)
        assert np.allclose(np.linalg.norm(m.N, axis=1), 1.0)
    assert set(PARTS) == {"hand", "foot", "arm", "leg", "head"}


def test_empty_mesh_is_an_error():
    with pytest.raises(MeshError, match="empty"):
        make_mesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=int))


def test_nan_and_inf_coordinates_are_errors():
    V = QUAD_V.copy()
    V[2, 1] = np.nan
    with pytest.raises(MeshError, match="NaN or Inf.*vertex 2"):
        make_mesh(V, fan(POLYS))
    V[2, 1] = np.inf
    with pytest.raises(MeshError, match="NaN or Inf"):
        make_mesh(V, fan(POLYS))


def test_nan_in_a_file_is_an_error(tmp_path):
    p = tmp_path / "nan.obj"
    p.write_text("v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n")
    with pytest.raises(MeshError, match="NaN or Inf"):
        load_mesh(p)


def test_face_index_past_the_vertex_count_is_an_error(tmp_path):
    with pytest.raises(MeshError, match=r"face 1 = \[0, 1, 7\] indexes past the 5 vertices"):
        make_mesh(QUAD_V, [[0, 1, 4], [0, 1, 7]])
    p = tmp_path / "bad.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 9\n")
    with pytest.raises(MeshError, match="indexes past the 3 vertices"):
        load_mesh(p)
    p.write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nf 0 1 2\n")  # OBJ indices start at 1
    with pytest.raises(MeshError, match=r"bad.obj:4: face index 0 is invalid: OBJ indices start at 1"):
        load_mesh(p)


@pytest.mark.parametrize("text,match", [
    ("v 0 0\nf 1 2 3\n", "vertex needs 3 coordinates"),
    ("v 0 0 zero\n", "not numbers"),
    ("v 0 0 0\nf 1 x 3\n", "not integers"),
    ("v 0 0 0\nf 1 2\n", "at least 3 vertices"),
])
def test_malformed_obj_lines_are_named(tmp_path, text, match):
    p = tmp_path / "m.obj"
    p.write_text(text)
    with pytest.raises(MeshError, match=match):
        load_mesh(p)


def test_truncated_binary_ply_and_bad_stl_and_unknown_files(tmp_path):
    p = tmp_path / "m.ply"
    write_ply(p, QUAD_V, POLYS, True)
    p.write_bytes(p.read_bytes()[:-30])
    with pytest.raises(MeshError):
        load_mesh(p)
    s = tmp_path / "m.stl"
    s.write_bytes(b"\x01" * 200)
    with pytest.raises(MeshError, match="neither a binary STL"):
        load_mesh(s)
    with pytest.raises(MeshError, match="unsupported mesh format"):
        load_mesh(tmp_path / "m.xyz")
    with pytest.raises(MeshError, match="no such mesh file"):
        load_mesh(tmp_path / "missing.ply")
    o = tmp_path / "m.off"
    o.write_text("OFF\n5 2 0\n0 0 0\n")
    with pytest.raises(MeshError, match="promises 5 vertices"):
        load_mesh(o)


def test_zero_area_triangles_and_unreferenced_vertices_are_dropped_with_a_warning():
    V = np.vstack([QUAD_V, [[5.0, 5.0, 5.0]], [[2.0, 0.0, 0.0]]])  # vertex 5 unused; 6 collinear with 0,1
    F = fan(POLYS) + [(0, 1, 6), (2, 2, 3)]
    with pytest.warns(MeshWarning, match="dropped 2 zero-area triangles.*dropped 2 unreferenced vertices"):
        m = make_mesh(V, F)
    assert m.n_faces == 6 and m.n_vertices == 5
    assert canonical(m.V, m.F) == canonical(QUAD_V, np.array(fan(POLYS)))


def test_all_degenerate_is_an_error():
    with pytest.raises(MeshError, match="zero area"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            make_mesh([[0, 0, 0], [1, 0, 0], [2, 0, 0]], [[0, 1, 2]])


def test_non_manifold_edges_warn():
    V = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]]
    F = [[0, 1, 2], [1, 0, 3], [0, 1, 4]]  # edge 0-1 shared by three triangles
    with pytest.warns(MeshWarning, match="1 non-manifold edges"):
        make_mesh(V, F)


def test_vertex_normals_are_angle_weighted():
    # apex of the pyramid: four faces, each with the same apex angle, so the angle-weighted normal
    # is the normalised mean of the four face normals: straight up
    F = np.array(fan(POLYS[:4]))
    N = vertex_normals(QUAD_V, F)
    assert np.allclose(N[4], [0, 0, 1])
    # corner 0 of a right-angled fan: faces (0,1,2) in z=0 and (0,2,3) in the plane x=0 with angles
    # 45 and 90 degrees at vertex 0: weights pi/4 and pi/2 (not the areas, which are equal)
    V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 0, 1.0]])
    F = np.array([[0, 1, 2], [0, 2, 3]])
    n1 = np.array([0, 0, 1.0])
    n2 = np.cross(V[2] - V[0], V[3] - V[0])
    n2 /= np.linalg.norm(n2)
    a2 = np.arccos(np.dot(V[2], V[3]) / (np.linalg.norm(V[2]) * np.linalg.norm(V[3])))
    expect = np.pi / 4 * n1 + a2 * n2
    expect /= np.linalg.norm(expect)
    assert np.allclose(vertex_normals(V, F)[0], expect)


# --- bad inputs: each test is a bug that was fixed -----------------------------------

def test_obj_index_0_and_relative_indices(tmp_path):
    p = tmp_path / "m.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf -3 -2 -1\n")  # relative: the last three vertices read
    V, F = read_mesh_arrays(p)
    assert F.tolist() == [[0, 1, 2]]
    p.write_text("v 0 0 0\nv 1 0 0\nf -3 -2 -1\nv 0 1 0\n")
    with pytest.raises(MeshError, match=r"m.obj:3: face index -3 counts back past the first vertex \(only 2"):
        read_mesh_arrays(p)
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 0\n")
    with pytest.raises(MeshError, match=r"face index 0 is invalid") as info:
        read_mesh_arrays(p)
    assert "1099511627776" not in str(info.value)


def test_folders_fifos_loops_and_dangling_links_are_named(tmp_path):
    import os

    (tmp_path / "d.obj").mkdir()
    with pytest.raises(MeshError, match=r"d.obj: not a regular file \(a folder\)"):
        load_mesh(tmp_path / "d.obj")
    os.mkfifo(tmp_path / "f.ply")  # refused without opening: never blocks
    with pytest.raises(MeshError, match=r"f.ply: not a regular file \(a named pipe\)"):
        load_mesh(tmp_path / "f.ply")
    os.symlink("loop.stl", tmp_path / "loop.stl")
    with pytest.raises(MeshError, match="symbolic link loop"):
        load_mesh(tmp_path / "loop.stl")
    os.symlink("gone.off", tmp_path / "l.off")
    with pytest.raises(MeshError, match="points to 'gone.off', which does not exist"):
        load_mesh(tmp_path / "l.off")


def test_unreadable_mesh_file_says_permission_denied(tmp_path, monkeypatch):
    import errno
    import os

    import skinviz.files

    p = tmp_path / "m.obj"
    write_obj(p, QUAD_V, POLYS)

    def denied(path, flags, *a):
        raise PermissionError(errno.EACCES, "Permission denied", str(path))

    monkeypatch.setattr(skinviz.files.os, "open", denied)  # chmod 0 does not stop root
    with pytest.raises(MeshError, match=r"m.obj: permission denied; check the permissions"):
        load_mesh(p)
    monkeypatch.undo()
    assert os.access(p, os.R_OK) and load_mesh(p).n_faces == 6


def test_symlinked_mesh_uses_the_links_suffix(tmp_path):
    import os

    from skinviz.project import open_target

    target = tmp_path / "blob"
    write_ply(target, QUAD_V, POLYS, True)
    os.symlink(target, tmp_path / "m.ply")
    assert load_mesh(tmp_path / "m.ply").n_faces == 6
    p = open_target(tmp_path / "m.ply")
    assert p.mesh_path == str(tmp_path / "m.ply") and p.load_mesh().n_faces == 6


def test_ply_count_mismatches_are_reported(tmp_path):
    p = tmp_path / "m.ply"
    for binary in (False, True):
        write_ply(p, QUAD_V, POLYS, binary)
        good = p.read_bytes()
        for old, new, match in [(b"element vertex 5", b"element vertex 9", "ends early"),
                                (b"element face 5", b"element face 7", "ends early in element 'face'"),
                                (b"element face 5", b"element face 4", "left after the elements the header declares")]:
            p.write_bytes(good.replace(old, new))
            with pytest.raises(MeshError, match=match):
                read_mesh_arrays(p)


def test_huge_and_tiny_coordinates_are_out_of_range_not_zero_area():
    with pytest.raises(MeshError, match=r"vertex 1 = \[1e\+200, 0.0, 0.0\] is out of range"):
        make_mesh([[0, 0, 0], [1e200, 0, 0], [0, 1e200, 0]], [[0, 1, 2]])
    with pytest.raises(MeshError, match="too small to compute with"):
        make_mesh([[0, 0, 0], [1e-200, 0, 0], [0, 1e-200, 0]], [[0, 1, 2]])
    with np.errstate(all="raise"):  # and no overflow on the way for large but valid meshes
        assert make_mesh(QUAD_V * 1e25, fan(POLYS)).n_faces == 6


def test_mesh_warnings_point_at_the_caller_not_at_skinviz(tmp_path):
    p = tmp_path / "m.obj"
    write_obj(p, np.vstack([QUAD_V, [[9.0, 9.0, 9.0]]]), POLYS)  # one unreferenced vertex
    with pytest.warns(MeshWarning, match="dropped 1 unreferenced") as rec:
        load_mesh(p)
    assert rec[0].filename == __file__
