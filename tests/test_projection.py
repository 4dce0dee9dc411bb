import math
import warnings

import numpy as np
import pytest
from _meshes import grid_mesh

from skinviz.geometry.fields import DirectionFields, initial_fields
from skinviz.geometry.mesh import MeshError, load_part, make_mesh
from skinviz.geometry.projection import (
    cylinder_frame,
    face_jacobians,
    face_singular_values,
    jacobian_singular_values,
    planar_frame,
    project_mesh,
)
from skinviz.params import ProjectionParams


def fields_of(m, d1, d2):
    return DirectionFields(d1=np.tile(np.asarray(d1, float), (m.n_vertices, 1)),
                           d2=np.tile(np.asarray(d2, float), (m.n_vertices, 1)))


def test_planar_z_maps_xy_with_one_isotropic_scale_and_t_up():
    V, F = grid_mesh(3, size=2.0)
    V[:, 1] *= 0.5  # 2 wide, 1 high
    m = make_mesh(V, F)
    f = fields_of(m, (0.3, 0.4, 0.0), (-0.4, 0.3, 0.0))
    tex = project_mesh(m, f, ProjectionParams(resolution=64, margin=4))
    assert (tex.width, tex.height) == (64, 64)
    k = (64 - 8) / 2.0  # texels per unit: the longer extent (x, 2 units) fills 56 texels
    assert tex.texel_size == pytest.approx(1 / k)
    # (s, t) = k (x, y) + offset, centred; t grows with y (up the image)
    expect = V[:, :2] * k + [4.0, (64 - 1.0 * k) / 2]
    assert np.allclose(tex.uv, expect)
    assert np.allclose(tex.d1, [0.3, 0.4]) and np.allclose(tex.d2, [-0.4, 0.3])  # (d_x, d_y)
    assert np.allclose(tex.normals, [0, 0, 1])
    assert np.allclose(tex.area_distortion, 1) and np.allclose(tex.angle_distortion, 1)
    cropped = project_mesh(m, f, ProjectionParams(resolution=64, margin=4, square=False))
    assert (cropped.width, cropped.height) == (64, 36)


def test_planar_frames_are_right_handed_for_any_axis():
    for axis in [(0, 0, 1), (0, 1, 0), (1, 0, 0), (0, 0, -1), (1, 2, 3)]:
        R = planar_frame(axis)
        assert np.allclose(R @ R.T, np.eye(3))
        assert np.allclose(np.cross(R[0], R[1]), R[2])
        assert np.allclose(R[2], np.asarray(axis) / np.linalg.norm(axis))
    # the foot's top view: looking down -Y, toes (+Z) up the image
    R = planar_frame((0, 1, 0))
    assert np.allclose(R[1], [0, 0, 1])


def test_planar_distortion_of_a_tilted_plane():
    theta = math.radians(60)
    V, F = grid_mesh(4)
    V = np.column_stack([V[:, 0] * math.cos(theta), V[:, 1], V[:, 0] * math.sin(theta)])
    m = make_mesh(V, F)
    tex = project_mesh(m, initial_fields(m), ProjectionParams(resolution=64))
    assert np.allclose(tex.area_distortion, math.cos(theta))
    assert np.allclose(tex.angle_distortion, 1 / math.cos(theta))
    assert np.allclose(tex.face_scale, math.sqrt(math.cos(theta)))


def test_painter_order_puts_viewer_facing_faces_last():
    m = load_part("hand")
    tex = project_mesh(m, initial_fields(m))
    n = np.cross(m.V[m.F[:, 1]] - m.V[m.F[:, 0]], m.V[m.F[:, 2]] - m.V[m.F[:, 0]])[:, 2]
    facing = n[tex.face_map]
    assert np.all(np.diff(facing) >= 0)
    assert np.array_equal(np.sort(tex.face_map), np.arange(m.n_faces))
    assert np.array_equal(tex.faces, m.F[tex.face_map])


def test_cylindrical_eq_3_2_by_hand():
    # points around the Y axis at radius 1 and 2, one triangle each, normal pointing out
    pts = {0.0: (0, 0, 1), 0.5 * math.pi: (1, 0, 0), 1.5 * math.pi: (-1, 0, 0), 0.25 * math.pi: (1, 0, 1)}
    for s_expect, p in pts.items():
        p = np.array(p, float)
        r = np.hypot(p[0], p[2])
        s_eq = math.acos(p[2] / r) if p[0] > 0 else 2 * math.pi - math.acos(p[2] / r)
        assert math.isclose(s_eq % (2 * math.pi), s_expect, abs_tol=1e-12)  # p_x = 0 gives 2 pi = 0
    # a cylinder of radius 2 about Y, 24 sectors
    n, h = 24, 3.0
    ang = np.arange(n) * 2 * math.pi / n
    V = np.concatenate([np.column_stack([2 * np.sin(ang), np.zeros(n), 2 * np.cos(ang)]),
                        np.column_stack([2 * np.sin(ang), np.full(n, h), 2 * np.cos(ang)])])
    F = [(i, (i + 1) % n, n + (i + 1) % n) for i in range(n)] + [(i, n + (i + 1) % n, n + i) for i in range(n)]
    m = make_mesh(V, F)
    d = np.column_stack([np.cos(ang), np.zeros(n), -np.sin(ang)])  # unit tangent along +s
    d = np.vstack([d, d])
    f = DirectionFields(d1=d * 0.7, d2=np.tile([0, 1.0, 0], (2 * n, 1)))
    tex = project_mesh(m, f, ProjectionParams(kind="cylindrical", axis=(0, 1, 0), resolution=128, margin=4))
    assert tex.periodic
    k = 1 / tex.texel_size
    assert tex.width == round(2 * math.pi * 2 * k)
    src = tex.vertex_map
    s = tex.uv[:, 0] / (2 * k)  # back to the angle
    s_true = np.mod(np.arctan2(V[src, 0], V[src, 2]), 2 * math.pi)
    lifted = s > 2 * math.pi - 1e-9
    assert np.allclose(np.where(lifted, s - 2 * math.pi, s), s_true)
    # eq. 3.2's vector mapping: (d_z sin(-s) + d_x cos(-s), d_y) -> (0.7, 0) and (0, 1)
    assert np.allclose(tex.d1, [0.7, 0.0]) and np.allclose(tex.d2, [0.0, 1.0])
    # normals rotated by -s about y: all (0, 0, 1) in the texture frame
    assert np.allclose(tex.normals, [0, 0, 1], atol=1e-12)
    # the seam: no face spans more than a sector's width; seam faces use duplicated vertices
    spans = np.ptp(tex.uv[tex.faces][:, :, 0], axis=1)
    assert spans.max() <= tex.width / n + 1e-9
    assert lifted.sum() == 2 and tex.uv.shape[0] == 2 * n + 2
    assert np.allclose(tex.angle_distortion, tex.angle_distortion[0]) and tex.angle_distortion.max() < 1.02


def test_cylindrical_seam_on_the_arm_does_not_smear():
    m = load_part("arm")
    tex = project_mesh(m, initial_fields(m), ProjectionParams(kind="cylindrical", axis=(0, 1, 0)))
    spans = np.ptp(tex.uv[tex.faces][:, :, 0], axis=1)
    assert spans.max() < 0.05 * tex.width
    assert tex.uv.shape[0] > m.n_vertices  # seam vertices were duplicated
    assert tex.uv[:, 0].min() >= 0 and tex.uv[:, 0].max() < 1.1 * tex.width
    # frames: e_s, e_t, e_n orthonormal and right-handed everywhere
    Fm = tex.frames
    assert np.allclose(np.einsum("vij,vkj->vik", Fm, Fm), np.eye(3), atol=1e-12)
    assert np.allclose(np.cross(Fm[:, 0], Fm[:, 1]), Fm[:, 2])


def test_cylinder_frame():
    C = cylinder_frame((0, 1, 0))
    assert np.allclose(C, np.eye(3))  # e_x, e_y, e_z: the thesis's frame
    C = cylinder_frame((0, 0, 2))
    assert np.allclose(np.cross(C[0], C[1]), C[2]) and np.allclose(C[1], [0, 0, 1])


def test_lscm_removes_the_side_distortion_of_planar_projection():
    m = load_part("hand")
    f = initial_fields(m)
    planar = project_mesh(m, f)
    lscm = project_mesh(m, f, ProjectionParams(kind="lscm"))
    w = m.face_areas()
    side = np.abs(np.cross(m.V[m.F[:, 1]] - m.V[m.F[:, 0]], m.V[m.F[:, 2]] - m.V[m.F[:, 0]])[:, 2]) < 0.3 * 2 * w
    pa = planar.angle_distortion[np.argsort(planar.face_map)]
    la = lscm.angle_distortion[np.argsort(lscm.face_map)]
    assert np.median(pa[side]) > 3.0        # the sides of the hand, seen edge-on from +Z
    assert np.median(la[side]) < 1.3        # conformal: nearly no shear anywhere
    assert np.median(la) < 1.25
    # vectors: mapped by the Jacobians, so a tangent vector's image has about its length times scale
    assert np.isfinite(lscm.d1).all()


def test_lscm_refuses_closed_meshes():
    # an octahedron: closed, no boundary
    V = [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]]
    F = [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]]
    m = make_mesh(V, F)
    with pytest.raises(MeshError, match="boundary"):
        project_mesh(m, initial_fields(m), ProjectionParams(kind="lscm"))


def test_projection_to_a_line_is_an_error():
    V = np.array([[0, 0, 0], [0, 0, 1], [0, 1, 0.5]])  # in the plane x = 0, projected along x
    m = make_mesh(V, [[0, 1, 2]])
    with pytest.raises(MeshError, match="projects to a line"):
        project_mesh(m, initial_fields(m), ProjectionParams(axis=(0, 1, 0)))


def test_mismatched_fields_are_an_error(flat_grid):
    f = DirectionFields(d1=np.zeros((3, 3)), d2=np.zeros((3, 3)))
    with pytest.raises(ValueError, match="do not match"):
        project_mesh(flat_grid, f)


def test_fast_singular_values_match_the_jacobians():
    m = load_part("foot")
    rng = np.random.default_rng(2)
    uv = rng.normal(size=(m.n_vertices, 2))
    a = jacobian_singular_values(face_jacobians(m.V, m.F, uv))
    b = face_singular_values(m.V, m.F, uv)
    assert np.allclose(a[0], b[0]) and np.allclose(a[1], b[1])


def test_vertices_on_the_cylinder_axis_warn():
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 1.0], [1, 1, 1]])
    m = make_mesh(V, [[0, 1, 2], [1, 3, 2]])
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        project_mesh(m, initial_fields(m), ProjectionParams(kind="cylindrical", axis=(0, 1, 0)))
    assert any("axis" in str(x.message) for x in w)


def test_lscm_refuses_bowtie_and_non_manifold_meshes_clearly():
    bowtie = make_mesh([[0, 0, 0], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]], [[0, 1, 2], [0, 3, 4]], name="bow")
    with pytest.raises(MeshError, match=r"bow: the lscm mapping needs a manifold mesh.*vertex 0, a 'bowtie'"):
        project_mesh(bowtie, initial_fields(bowtie), ProjectionParams(kind="lscm"))
    with pytest.warns(UserWarning, match="non-manifold"):
        fin = make_mesh([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]], [[0, 1, 2], [1, 0, 3], [0, 1, 4]],
                        name="fin")
    with pytest.raises(MeshError, match=r"fin: the lscm mapping needs a manifold mesh; 1 edges are shared"):
        project_mesh(fin, initial_fields(fin), ProjectionParams(kind="lscm"))
