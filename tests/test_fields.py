import numpy as np
import pytest
from _meshes import grid_mesh

from skinviz.geometry.fields import (
    Constraint,
    FieldInterpolator,
    constraint_from_tangent,
    initial_fields,
    interpolate_fields,
)
from skinviz.geometry.mesh import load_part, make_mesh
from skinviz.params import InterpolationParams, ParameterError

IDW = InterpolationParams(method="inverse_distance")  # the thesis's eq. 3.1


def tilted_triangle_mesh():
    # two separate triangles: one flat in z = 0, one in the plane x = z (normal (1, 0, -1)/sqrt2)
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [3, 0, 3], [3, 1, 3], [4, 0, 4.0]])
    return make_mesh(V, [[0, 1, 2], [3, 4, 5]], name="two")


def test_initial_fields_are_y_projected_and_d1_cross_n():
    m = tilted_triangle_mesh()
    f = initial_fields(m)
    for v in range(6):
        n = m.N[v]
        y = np.array([0.0, 1.0, 0.0])
        d1 = y - y.dot(n) * n
        assert np.allclose(f.d1[v], d1)
        assert np.allclose(f.d2[v], np.cross(d1, n))
    # a vertex whose normal is along y has no initial direction: zero, not NaN
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 0, -1.0]])  # normal +y
    m2 = make_mesh(V, [[0, 1, 2]])
    f2 = initial_fields(m2)
    assert np.allclose(f2.d1, 0) and np.isfinite(f2.d2).all()


def test_eq_3_1_inverse_distance_by_hand():
    m = make_mesh(*grid_mesh(3, size=2.0))  # vertices at 0, 1, 2 in x and y, all normals +z
    c0 = Constraint(vertex=0, d1=(1.0, 0, 0), d2=(0, 1.0, 0), weight=1.0)   # at (0, 0)
    c8 = Constraint(vertex=8, d1=(0, 2.0, 0), d2=(-0.5, 0, 0), weight=3.0)  # at (2, 2)
    raw = interpolate_fields(m, [c0, c8], InterpolationParams(method="inverse_distance", tangent_projection=False))
    # vertex 1 at (1, 0): distances 1 and sqrt(5); w = 1/1, 3/sqrt(5)
    w0, w8 = 1.0, 3.0 / np.sqrt(5.0)
    expect_d1 = (w0 * np.array([1, 0, 0]) + w8 * np.array([0, 2, 0])) / (w0 + w8)
    expect_d2 = (w0 * np.array([0, 1, 0]) + w8 * np.array([-0.5, 0, 0])) / (w0 + w8)
    assert np.allclose(raw.d1[1], expect_d1, atol=1e-12)
    assert np.allclose(raw.d2[1], expect_d2, atol=1e-12)
    # constrained vertices keep their vectors exactly
    assert tuple(raw.d1[0]) == c0.d1 and tuple(raw.d2[8]) == c8.d2
    # default: same direction (already tangent here) with the interpolated magnitude
    f = interpolate_fields(m, [c0, c8], IDW)
    mag = (w0 * 1.0 + w8 * 2.0) / (w0 + w8)
    assert np.allclose(f.d1[1], expect_d1 / np.linalg.norm(expect_d1) * mag, atol=1e-12)
    assert tuple(f.d1[8]) == c8.d1


def test_tangent_projection_on_a_curved_mesh():
    m = load_part("arm")
    rng = np.random.default_rng(3)
    cons = [constraint_from_tangent(m, int(v), rng.normal(size=3) * 0.5, rng.normal(size=3) * 0.5)
            for v in rng.choice(m.n_vertices, 6, replace=False)]
    for method in ("inverse_distance", "geodesic_heat", "harmonic"):
        f = interpolate_fields(m, cons, InterpolationParams(method=method))
        assert np.abs(np.einsum("ij,ij->i", f.d1, m.N)).max() < 1e-9
        assert f.m1.max() <= max(np.linalg.norm(c.d1) for c in cons) + 1e-9
        for c in cons:
            assert tuple(f.d1[c.vertex]) == c.d1 and tuple(f.d2[c.vertex]) == c.d2
    raw = interpolate_fields(m, cons, InterpolationParams(method="inverse_distance", tangent_projection=False))
    assert np.abs(np.einsum("ij,ij->i", raw.d1, m.N)).max() > 1e-3  # the thesis's average is not tangent


def test_weight_zero_has_no_influence_and_no_edits_give_initial_fields(flat_grid):
    a = Constraint(vertex=0, d1=(1.0, 0, 0), d2=(0, 1.0, 0))
    b = Constraint(vertex=24, d1=(0, 1.0, 0), d2=(1.0, 0, 0), weight=0.0)
    f = interpolate_fields(flat_grid, [a, b], IDW)
    assert np.allclose(f.d1[1:24], [1, 0, 0])
    assert tuple(f.d1[24]) == b.d1  # but it keeps its own vectors
    init = initial_fields(flat_grid)
    g = interpolate_fields(flat_grid, [], IDW)
    assert np.array_equal(g.d1, init.d1) and np.array_equal(g.d2, init.d2)


def test_harmonic_reproduces_linear_data_on_a_flat_grid():
    m = make_mesh(*grid_mesh(7))
    on_border = (np.isclose(m.V[:, 0], 0) | np.isclose(m.V[:, 0], 1) | np.isclose(m.V[:, 1], 0)
                 | np.isclose(m.V[:, 1], 1))

    def vec(p):  # a linear field, its direction fixed so magnitudes are linear too
        return (0.2 + 0.8 * p[0], 0.0, 0.0), (0.0, 0.5 + 0.5 * p[1], 0.0)

    cons = [Constraint(vertex=int(v), d1=vec(m.V[v])[0], d2=vec(m.V[v])[1]) for v in np.flatnonzero(on_border)]
    f = interpolate_fields(m, cons, InterpolationParams(method="harmonic"))
    for v in np.flatnonzero(~on_border):
        assert np.allclose(f.d1[v], vec(m.V[v])[0], atol=1e-10)
        assert np.allclose(f.d2[v], vec(m.V[v])[1], atol=1e-10)


def _fingertip_vertices(m):
    # finger tips: the highest vertices (+Y) in x-bands of the index and middle fingers
    tips = {}
    order = np.argsort(-m.V[:, 1])
    for v in order[:4000]:
        x = m.V[v, 0]
        key = "middle" if -5 < x < 12 else "index" if 20 < x < 40 else None
        if key and key not in tips:
            tips[key] = int(v)
    return tips


def test_geodesic_interpolation_does_not_leak_across_fingers():
    m = load_part("hand")
    tips = _fingertip_vertices(m)
    assert {"middle", "index"} <= set(tips)
    # the middle finger's knuckle: about as far from the middle tip in space as along the skin
    far = int(np.argmin(np.linalg.norm(m.V - [3, 125, 12], axis=1)))
    finger = constraint_from_tangent(m, tips["index"], (1.5, 0, 0), (0, 1.5, 0))
    base = constraint_from_tangent(m, far, (0, 1, 0), (1, 0, 0))
    # probe: the middle finger's tip, about 40 mm from the index tip in space, 150 mm along the skin
    probe = tips["middle"]
    eu = np.linalg.norm(m.V[probe] - m.V[tips["index"]])
    share = {}
    for method in ("inverse_distance", "geodesic_heat"):
        f = interpolate_fields(m, [finger, base], InterpolationParams(method=method, tangent_projection=False))
        # fraction of the probe's vector that comes from the finger constraint (d2 = (0,1.5,0) vs (1,0,0))
        d1 = f.d1[probe]
        share[method] = d1[0] / 1.5 / (d1[0] / 1.5 + d1[1])
    assert eu < 40
    assert share["inverse_distance"] > 0.55  # Euclidean distance leaks the index finger into the middle finger
    assert share["geodesic_heat"] < 0.4      # geodesic distance runs down one finger and up the other
    assert share["geodesic_heat"] < share["inverse_distance"] - 0.2


def test_exact_geodesic_agrees_with_heat_on_a_small_mesh():
    m = load_part("arm")
    cons = [constraint_from_tangent(m, 10, (0, 1, 0), (1, 0, 0)),
            constraint_from_tangent(m, 2000, (1, 0, 0), (0, 1, 0))]
    fe = FieldInterpolator(m, InterpolationParams(method="geodesic_exact"))
    fh = FieldInterpolator(m, InterpolationParams(method="geodesic_heat"))
    de, dh = fe.distances([10]), fh.distances([10])
    rel = np.abs(de - dh)[:, 0] / np.maximum(de[:, 0], 1.0)
    assert np.median(rel) < 0.05
    assert np.allclose(fe.solve(cons).m1, fh.solve(cons).m1, atol=0.1)


def test_geodesic_reuses_distances_after_an_edit():
    m = load_part("arm")
    interp = FieldInterpolator(m, InterpolationParams(method="geodesic_heat"))
    c = constraint_from_tangent(m, 100, (0, 1, 0), (1, 0, 0))
    f1 = interp.solve([c])
    cached = interp._dist[100]
    c2 = constraint_from_tangent(m, 100, (0, 0.5, 0), (1, 0, 0))
    f2 = interp.solve([c2])
    assert interp._dist[100] is cached
    assert np.allclose(f2.m1[f1.m1 > 0], 0.5)


def test_disconnected_piece_without_edits_keeps_initial_fields():
    V, F = grid_mesh(4)
    V2 = V + [5.0, 0, 0]
    m = make_mesh(np.vstack([V, V2]), np.vstack([F, F + len(V)]))
    c = Constraint(vertex=0, d1=(1.0, 0, 0), d2=(0, 1.0, 0))
    init = initial_fields(m)
    for method in ("geodesic_heat", "harmonic"):
        f = interpolate_fields(m, [c], InterpolationParams(method=method))
        assert np.allclose(f.d1[len(V):], init.d1[len(V):])
        assert np.allclose(f.d1[1:len(V)], [1, 0, 0])


@pytest.mark.parametrize("kwargs,match", [
    (dict(vertex=0, d1=(np.nan, 0, 0), d2=(0, 1, 0)), "finite"),
    (dict(vertex=0, d1=(np.inf, 0, 0), d2=(0, 1, 0)), "finite"),
    (dict(vertex=0, d1=(3, 0, 0), d2=(0, 1, 0)), r"\|d1\| = 3.0 is out of range \[0.0, 2.0\]"),
    (dict(vertex=0, d1=(1, 0, 0), d2=(0, 1, 0), weight=11), r"weight = 11 is out of range \[0.0, 10.0\]"),
    (dict(vertex=-1, d1=(1, 0, 0), d2=(0, 1, 0)), "non-negative"),
    (dict(vertex=0, d1=(1, 0), d2=(0, 1, 0)), "three finite numbers"),
])
def test_bad_constraints_are_clear_errors(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        Constraint(**kwargs)


def test_constraint_past_the_mesh_and_duplicates(flat_grid):
    with pytest.raises(ParameterError, match="past the mesh's 25 vertices"):
        interpolate_fields(flat_grid, [Constraint(vertex=25, d1=(1, 0, 0), d2=(0, 1, 0))])
    c = Constraint(vertex=3, d1=(1, 0, 0), d2=(0, 1, 0))
    with pytest.raises(ParameterError, match="two constraints on vertex 3"):
        interpolate_fields(flat_grid, [c, c])


def test_zero_vectors_are_allowed_and_stay_finite(flat_grid):
    z = Constraint(vertex=12, d1=(0, 0, 0), d2=(0, 0, 0))
    f = interpolate_fields(flat_grid, [z], IDW)
    assert np.isfinite(f.d1).all() and np.allclose(f.d1, 0)


def test_exact_geodesic_through_an_executor_gives_the_same_fields():
    """``FieldInterpolator.executor`` (the app's process pool) computes the same distances."""
    from concurrent.futures import ThreadPoolExecutor

    m = make_mesh(*grid_mesh(12), name="grid")
    cons = [constraint_from_tangent(m, 3, (1, 0, 0), (0, 1, 0)),
            constraint_from_tangent(m, 100, (0, 1, 0), (1, 0, 0))]
    plain = FieldInterpolator(m, InterpolationParams(method="geodesic_exact"))
    pooled = FieldInterpolator(m, InterpolationParams(method="geodesic_exact"))
    with ThreadPoolExecutor(2) as ex:
        pooled.executor = ex
        fp = pooled.solve(cons)
    fa = plain.solve(cons)
    np.testing.assert_array_equal(pooled.distances([3, 100]), plain.distances([3, 100]))
    np.testing.assert_allclose(fp.d1, fa.d1)
    np.testing.assert_allclose(fp.d2, fa.d2)
