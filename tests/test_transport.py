"""Direction fields by parallel transport: angles kept on curved surfaces, the crossing angle,
local reach and the default field, measured on the bundled parts and presets."""
import json

import igl
import numpy as np
import pytest
from _meshes import grid_mesh

from skinviz.geometry.fields import Constraint, FieldInterpolator, constraint_from_tangent, interpolate_fields
from skinviz.geometry.mesh import PARTS, load_part, make_mesh
from skinviz.params import InterpolationParams
from skinviz.project import Project, load_preset, load_project


def _line_angle_deg(a, b):
    """(n,) angle in degrees between the lines of the (n, 3) vectors ``a`` and ``b``."""
    c = np.abs(np.einsum("ij,ij->i", a, b)) / np.maximum(np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1), 1e-300)
    return np.degrees(np.arccos(np.clip(c, 0.0, 1.0)))


def _areas(m):
    return igl.massmatrix(m.V, m.F, igl.MASSMATRIX_TYPE_VORONOI).diagonal()


@pytest.mark.parametrize("name", ["forearm-adult", "forearm-child", "arm"])
def test_forearm_presets_run_30_degrees_off_the_circumference(name):
    p = load_preset(name)
    assert p.interpolation.method == "transport"
    m = p.load_mesh()
    f = FieldInterpolator(m, p.interpolation).solve(p.constraints)
    circ = np.cross([0.0, 1.0, 0.0], m.N)  # the arm's axis is Y
    y = m.V[:, 1]
    lo, hi = np.percentile(y, [25, 75])
    mid = (y > lo) & (y < hi)
    for d in (f.d1, f.d2):
        med = np.median(_line_angle_deg(d, circ)[mid])
        assert 25.0 <= med <= 35.0, (name, med)
    # the thesis's inverse distance averages the circumferential parts away (about 72 degrees)
    g = FieldInterpolator(m, InterpolationParams(method="inverse_distance")).solve(p.constraints)
    assert np.median(_line_angle_deg(g.d1, circ)[mid]) > 50.0


@pytest.mark.parametrize("name", ["hand", "foot", "arm"])
def test_no_combed_zones_on_the_thesis_presets(name):
    p = load_preset(name)
    m = p.load_mesh()
    A = _areas(m)
    f = FieldInterpolator(m, p.interpolation).solve(p.constraints)
    live = (f.m1 > 1e-6) & (f.m2 > 1e-6)
    close = live & (_line_angle_deg(f.d1, f.d2) < 20.0)
    assert A[close].sum() / A[live].sum() <= 0.01
    # inverse distance, for comparison, combs 3 to 22 % of these parts
    g = FieldInterpolator(m, InterpolationParams(method="inverse_distance")).solve(p.constraints)
    assert A[_line_angle_deg(g.d1, g.d2) < 20.0].sum() / A.sum() > 0.02


@pytest.mark.parametrize("part", sorted(PARTS))
def test_default_field_never_vanishes(part):
    m = load_part(part)
    f = FieldInterpolator(m).solve([])
    assert f.m1.min() >= 0.5 and f.m2.min() >= 0.5
    assert np.abs(np.einsum("ij,ij->i", f.d1, m.N)).max() < 1e-9  # tangent
    assert _line_angle_deg(f.d1, f.d2).min() > 89.0  # a frame
    if part in ("arm", "leg"):  # limbs along Y: d1 along the circumference
        side = np.abs(m.N[:, 1]) < 0.5
        assert np.median(_line_angle_deg(f.d1, np.cross([0.0, 1.0, 0.0], m.N))[side]) < 10.0


@pytest.mark.parametrize("name", ["hand", "foot", "arm"])
def test_preset_magnitudes_only_where_edits_ask(name):
    p = load_preset(name)
    m = p.load_mesh()
    f = FieldInterpolator(m, p.interpolation).solve(p.constraints)
    asked = min(min(np.linalg.norm(c.d1), np.linalg.norm(c.d2)) for c in p.constraints)
    assert min(f.m1.min(), f.m2.min()) >= min(0.5, asked) - 1e-9


def test_transport_keeps_the_edit_on_a_flat_grid_and_the_edits_exactly():
    m = make_mesh(*grid_mesh(9, size=40.0))
    c = Constraint(vertex=40, d1=(1.5, 0, 0), d2=(0, 0.5, 0))
    f = interpolate_fields(m, [c], InterpolationParams(reach_mm=400.0))  # the default field far away
    assert tuple(f.d1[40]) == c.d1 and tuple(f.d2[40]) == c.d2
    near = np.linalg.norm(m.V - m.V[40], axis=1) < 15.0
    assert _line_angle_deg(f.d1[near], np.tile([1.0, 0, 0], (near.sum(), 1))).max() < 1.0
    assert np.all(f.m1[near] > 1.2) and np.all(f.m2[near] < 0.8)


def test_one_edit_turns_only_its_neighbourhood():
    m = load_part("hand")
    params = InterpolationParams(reach_mm=30.0)
    interp = FieldInterpolator(m, params)
    base = interp.solve([])
    v = int(np.argmin(np.linalg.norm(m.V - [0.0, 60.0, 30.0], axis=1)))
    t = np.cross(m.N[v], base.d1[v])  # the edit turns the default by 90 degrees
    f = interp.solve([constraint_from_tangent(m, v, t, np.cross(m.N[v], t))])
    dist = np.linalg.norm(m.V - m.V[v], axis=1)
    far, near = dist > 3 * params.reach_mm, dist < 8.0
    assert far.sum() > m.n_vertices // 4
    assert np.percentile(_line_angle_deg(f.d1[far], base.d1[far]), 95) < 5.0
    assert np.median(_line_angle_deg(f.d1[near], base.d1[near])) > 70.0
    # a longer reach carries the edit farther
    g = FieldInterpolator(m, InterpolationParams(reach_mm=120.0)).solve(
        [constraint_from_tangent(m, v, t, np.cross(m.N[v], t))])
    ring = (dist > 40) & (dist < 60)
    turned_long = np.median(_line_angle_deg(g.d1[ring], base.d1[ring]))
    assert turned_long > np.median(_line_angle_deg(f.d1[ring], base.d1[ring])) + 20


def test_minimum_crossing_angle_is_kept_except_where_an_edit_sets_less():
    m = load_part("foot")
    rng = np.random.default_rng(5)
    vs = rng.choice(m.n_vertices, 12, replace=False)
    cons = []
    for v in vs:  # random directions: the two families cross at any angle between the edits
        cons.append(constraint_from_tangent(m, int(v), rng.normal(size=3) * 0.4, rng.normal(size=3) * 0.4))
    crossing = _line_angle_deg(np.array([c.d1 for c in cons]), np.array([c.d2 for c in cons]))
    steep = [c for c, a in zip(cons, crossing) if a >= 30.0]
    f = interpolate_fields(m, steep)
    assert _line_angle_deg(f.d1, f.d2).min() > 30.0 - 1e-6
    assert interpolate_fields(m, steep, InterpolationParams(min_crossing_deg=0.0)) is not None
    # an edit with nearly parallel families keeps them at its vertex, and nearby
    v = int(vs[0])
    t = np.cross(m.N[v], [1.0, 0, 0])
    flat = constraint_from_tangent(m, v, t, t + 0.1 * np.cross(m.N[v], t))
    g = interpolate_fields(m, [flat])
    assert _line_angle_deg(g.d1[[v]], g.d2[[v]])[0] < 10.0
    near = np.linalg.norm(m.V - m.V[v], axis=1) < 3.0
    assert np.median(_line_angle_deg(g.d1[near], g.d2[near])) < 15.0


def test_a_vector_edit_reuses_the_solves_and_weights_matter():
    m = load_part("hand")
    p = load_preset("hand")
    interp = FieldInterpolator(m, p.interpolation)
    interp.solve(p.constraints)
    solved = dict(interp._transport._green)
    c0 = p.constraints[0]
    edited = [Constraint(vertex=c0.vertex, d1=tuple(-np.array(c0.d1)), d2=c0.d2, weight=c0.weight),
              *p.constraints[1:]]
    f = interp.solve(edited)
    assert interp._transport._green.keys() == solved.keys()
    assert all(interp._transport._green[k][0] is solved[k][0] for k in solved)
    heavy = [Constraint(vertex=c0.vertex, d1=c0.d1, d2=c0.d2, weight=10.0), *p.constraints[1:]]
    light = interp.solve(p.constraints)
    h = interp.solve(heavy)
    d = np.linalg.norm(m.V - m.V[c0.vertex], axis=1)
    ring = (d > 5) & (d < 25)
    own = np.tile(c0.d1, (ring.sum(), 1))
    assert np.median(_line_angle_deg(h.d1[ring], own)) < np.median(_line_angle_deg(light.d1[ring], own))
    assert np.isfinite(f.d1).all()


def test_disconnected_piece_and_zero_edit_get_the_default():
    V, F = grid_mesh(5, size=20.0)
    m = make_mesh(np.vstack([V, V + [100.0, 0, 0]]), np.vstack([F, F + len(V)]))
    interp = FieldInterpolator(m)
    base = interp.solve([])
    f = interp.solve([Constraint(vertex=0, d1=(0, 0, 0), d2=(0, 0, 0))])
    assert np.allclose(f.d1[len(V):], base.d1[len(V):]) and np.isfinite(f.d1).all()
    assert np.allclose(f.m1[0], 0.0) and f.m1[len(V):].min() > 0.99


def test_new_projects_transport_old_files_keep_their_method(tmp_path):
    assert Project(part="hand").interpolation.method == "transport"
    doc = Project(part="hand").to_dict()
    del doc["interpolation"]["method"]  # a file from before transport: it meant inverse distance
    path = tmp_path / "old.json"
    path.write_text(json.dumps(doc))
    assert load_project(path).interpolation.method == "inverse_distance"
    doc["interpolation"]["method"] = "harmonic"
    path.write_text(json.dumps(doc))
    assert load_project(path).interpolation.method == "harmonic"


def test_a_mesh_transport_cannot_carry_falls_back_to_inverse_distance_with_a_warning():
    """A non-manifold mesh from elsewhere (three triangles on one edge) still gets its fields: by
    eq. 3.1's inverse distance, the same as asked for by name, with a warning that says so."""
    import warnings

    from skinviz.geometry.mesh import MeshWarning

    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1.0]])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = make_mesh(V, [[0, 1, 2], [1, 0, 3], [0, 1, 4]])  # three triangles on one edge
    cons = []
    with pytest.warns(MeshWarning, match="parallel transport cannot be set up.*inverse distance"):
        fi = FieldInterpolator(m)
    assert fi.params.method == "inverse_distance"
    f = fi.solve(cons)
    ref = FieldInterpolator(m, InterpolationParams(method="inverse_distance")).solve(cons)
    assert np.isfinite(f.d1).all() and np.array_equal(f.d1, ref.d1) and np.array_equal(f.d2, ref.d2)
