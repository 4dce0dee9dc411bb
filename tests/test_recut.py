"""Clean cut ends of the bundled meshes: each open end is one planar loop with no
spikes or notches and no slivers beside it, and the re-cut (skinviz.geometry.recut) that made them
keeps the rest of the surface as it was.

The boundary checks here measure the files with libigl and NumPy alone, not with the re-cut's own
helpers; the meshes as they were before the re-cut fail every one of them (the sawtooth ends turn by
100 to 170 degrees from one boundary edge to the next, lie up to 17 mm off their plane and have
triangles with angles under 1.1 degrees beside them)."""
from __future__ import annotations

import igl
import numpy as np
import pytest
from scipy.spatial import cKDTree

from skinviz.geometry.mesh import PARTS, load_part, part_path, read_mesh_arrays
from skinviz.geometry.recut import FRAMES, recut_part

#: Cut ends of each part (the head's eye sockets are closed pockets, not cuts).
CUT_ENDS = {"hand": 1, "foot": 1, "arm": 2, "leg": 2, "head": 1}
PLANAR_MM = 0.01        # float32 coordinates of a few hundred mm round to about 3e-5 mm
MAX_TURN_DEG = 45.0     # between successive boundary edges
MIN_ANGLE_DEG = 5.0     # of every triangle with a corner on a boundary


def _loops(F):
    return [np.asarray(q, dtype=np.int64) for q in igl.boundary_loop_all(F)]


def _plane(P):
    c = P.mean(axis=0)
    return c, np.linalg.svd(P - c)[2][2]


def _min_angles(V, F):
    T = V[F]
    out = np.full(len(F), 180.0)
    for i in range(3):
        u, w = T[:, (i + 1) % 3] - T[:, i], T[:, (i + 2) % 3] - T[:, i]
        cos = np.einsum("ij,ij->i", u, w) / (np.linalg.norm(u, axis=1) * np.linalg.norm(w, axis=1))
        out = np.minimum(out, np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))
    return out


def cut_end_problems(V, F, n_ends):
    """What is wrong with the cut ends of ``(V, F)``: a list of messages, empty when they are clean."""
    bad = []
    loops = _loops(F)
    if len(loops) != n_ends:
        bad.append(f"{len(loops)} boundary loops, expected {n_ends}")
    if not igl.is_edge_manifold(F)[0] or not np.all(igl.is_vertex_manifold(F)):
        bad.append("not manifold")
    area = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    if area.min() <= 1e-6 * np.median(area):
        bad.append(f"zero-area triangle (area {area.min():.3g} mm^2)")
    near, _ = cKDTree(V).query(V, k=2)
    if near[:, 1].min() < 1e-3:
        bad.append(f"duplicate vertices ({near[:, 1].min():.3g} mm apart)")
    angles = _min_angles(V, F)
    for k, loop in enumerate(loops):
        P = V[loop]
        c, n = _plane(P)
        off = float(np.abs((P - c) @ n).max())
        if off > PLANAR_MM:
            bad.append(f"loop {k}: {off:.3g} mm off its plane")
        e = np.roll(P, -1, axis=0) - P
        cos = np.einsum("ij,ij->i", e, np.roll(e, 1, axis=0)) / (
            np.linalg.norm(e, axis=1) * np.linalg.norm(np.roll(e, 1, axis=0), axis=1))
        turn = float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))).max())
        if turn > MAX_TURN_DEG:
            bad.append(f"loop {k}: turns by {turn:.0f} degrees at a vertex (spike or notch)")
        beside = np.isin(F, loop).any(axis=1)
        if angles[beside].min() < MIN_ANGLE_DEG:
            bad.append(f"loop {k}: sliver beside it (angle {angles[beside].min():.2f} degrees)")
    return bad


@pytest.mark.parametrize("name", list(PARTS))
def test_bundled_cut_ends_are_planar_smooth_loops_without_slivers(name):
    V, F = read_mesh_arrays(part_path(name))
    assert cut_end_problems(np.asarray(V, dtype=np.float64), np.asarray(F, dtype=np.int64), CUT_ENDS[name]) == []


def _sawtooth_tube(rings=12, around=24, radius=20.0, pitch=4.0):
    """A tube along +Y whose top end is a sawtooth: every other quad of the top row is missing."""
    a = np.linspace(0, 2 * np.pi, around, endpoint=False)
    V = np.array([[radius * np.cos(t), pitch * r, radius * np.sin(t)] for r in range(rings) for t in a])
    F = []
    for r in range(rings - 1):
        for j in range(around):
            if r == rings - 2 and j % 2:
                continue
            p, q = r * around + j, r * around + (j + 1) % around
            F += [[p, p + around, q], [q, p + around, q + around]]
    V, F = np.asarray(V), np.asarray(F)
    used = np.unique(F)
    remap = np.full(len(V), -1)
    remap[used] = np.arange(len(used))
    return V[used], remap[F]


def test_recut_makes_a_planar_end_and_keeps_the_rest_of_the_surface():
    V, F = _sawtooth_tube()
    assert cut_end_problems(V, F, 2) != []   # the sawtooth end
    r = recut_part(V, F, frame=None)
    assert cut_end_problems(r.V, r.F, 2) == []
    top = max(r.cuts, key=lambda c: c.point[1])
    assert top.normal[1] > 0.99 and top.point[1] < V[:, 1].max() - 4.0   # below the teeth's roots
    kept = np.flatnonzero(r.old_to_new >= 0)
    moved = np.linalg.norm(r.V[r.old_to_new[kept]] - V[kept], axis=1) > 0
    assert not moved[V[kept, 1] < top.point[1] - 4.0].any()   # away from the cut: the same vertices
    assert (V[r.old_to_new < 0, 1] > top.point[1] - 4.0).all()   # only the end was cut away
    assert np.isclose(r.V[:, 1].max(), top.point[1])


def test_recut_of_a_clean_mesh_changes_nothing():
    V, F = _sawtooth_tube()
    once = recut_part(V, F, frame="axis")
    twice = recut_part(once.V, once.F, frame="axis")
    assert np.array_equal(twice.V, once.V) and np.array_equal(twice.F, once.F)
    assert np.array_equal(twice.old_to_new, np.arange(len(once.V))) and not twice.shift.any()
    assert (once.n_cut, twice.n_cut) == (1, 0)   # the tube's other end was planar from the start


def test_recut_command_refuses_an_unknown_part(capsys):
    from skinviz.geometry.recut import main

    assert main(["hand", "elbow"]) == 2
    assert "unknown body part 'elbow'; bundled parts are: hand, foot, arm, leg, head" in capsys.readouterr().err


@pytest.mark.parametrize("name", list(PARTS))
def test_bundled_meshes_are_the_recuts_fixed_point(name):
    # the files are what `python -m skinviz.geometry.recut` writes: re-cutting them changes nothing
    V, F = read_mesh_arrays(part_path(name))
    r = recut_part(V, F, FRAMES[name])
    assert np.array_equal(r.V, V) and np.array_equal(r.F, F)


def _centre(P, n):
    o = P.mean(axis=0)
    a, b = P - o, np.roll(P, -1, axis=0) - o
    w = np.cross(a, b) @ n
    return o + ((a + b) / 3.0 * w[:, None]).sum(axis=0) / w.sum()


def test_frames_after_the_recut():
    centres = {}
    for name in PARTS:
        m = load_part(name)
        centres[name] = sorted((_centre(m.V[q], _plane(m.V[q])[1]) for q in _loops(m.F)), key=lambda c: c[1])
    assert np.allclose(centres["hand"][0], 0.0, atol=1e-3)   # origin at the wrist cut's centre
    lo, hi = centres["arm"]
    assert np.allclose(lo + hi, 0.0, atol=1e-3) and lo[1] < -80 and hi[1] > 80   # elbow +Y, wrist -Y
    assert np.linalg.norm(hi - lo - [0, hi[1] - lo[1], 0]) < 3.0   # the Y axis through both centres
    assert load_part("head").V[:, 1].min() == 0.0 and load_part("foot").V[:, 1].min() == 0.0
