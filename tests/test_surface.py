"""Surface furrows: the trace on the mesh in mm and its rasteriser into layouts."""
from __future__ import annotations

import dataclasses
import threading
import time

import numpy as np
import pytest
from _meshes import grid_mesh

from skinviz.geometry.fields import DirectionFields, initial_fields
from skinviz.geometry.mesh import load_part, make_mesh
from skinviz.geometry.projection import project_mesh
from skinviz.params import ParameterError, ProjectionParams
from skinviz.wrinkles import _furrows
from skinviz.wrinkles.furrows import CancelToken, GenerateCancelled
from skinviz.wrinkles.surface import (
    FUNCTION_NAMES,
    SURF_PARAMS_DTYPE,
    SurfaceFurrowParams,
    layout_raster,
    prepare_surface,
    rasterize_surface_furrows,
    trace_and_rasterize,
    trace_surface_furrows,
)

RECORD_FIELDS = ("field", "start", "ends", "seed_point", "face", "bary", "pos", "width", "depth")


def same_records(a, b) -> bool:
    return all(np.array_equal(getattr(a, k), getattr(b, k)) for k in RECORD_FIELDS)


def constant_fields(n, d1, d2=(0.0, 0.0, 0.0)):
    return DirectionFields(np.tile(np.asarray(d1, float), (n, 1)), np.tile(np.asarray(d2, float), (n, 1)))


@pytest.fixture(scope="module")
def hand():
    m = load_part("hand")
    return m, initial_fields(m), prepare_surface(m)


@pytest.fixture(scope="module")
def hand_furrows(hand):
    m, fl, surf = hand
    return trace_surface_furrows(surf, fl, SurfaceFurrowParams())


def test_adjacency_treats_non_manifold_and_border_edges_as_borders():
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [0.5, 0.5, 1], [0.5, -1, 0]], float)
    F = np.array([[0, 1, 2], [1, 3, 2], [1, 2, 4], [0, 5, 1]], np.int32)  # edge (1, 2) has three faces
    adj = prepare_surface(type("M", (), {"V": V, "F": F})()).adjacency()
    assert adj[0].tolist() == [-1, -1, 3]          # edge (1, 2) non-manifold; (2, 0) border; (0, 1) -> face 3
    assert adj[1].tolist() == [-1, -1, -1]
    assert (adj[3] == 0).sum() == 1


def test_records_do_not_depend_on_resolution_and_fine_map_matches_coarse(hand):
    m, fl, surf = hand
    p = SurfaceFurrowParams()
    first = trace_surface_furrows(surf, fl, p)
    heights = {}
    for n in (512, 1024, 4096):
        tex = project_mesh(m, fl, ProjectionParams(resolution=n, margin=n // 256))  # grids nest exactly
        lay = layout_raster(tex)
        fur = trace_surface_furrows(m, fl, p)  # from the Mesh again: a fresh precompute
        assert same_records(fur, first)
        heights[n] = (rasterize_surface_furrows(fur, lay), lay)
        assert same_records(fur, first)  # rasterising does not touch the records
    h4, _ = heights[4096]
    h1, lay1 = heights[1024]
    down = h4.reshape(1024, 4, 1024, 4).mean(axis=(1, 3))
    inside = lay1.face >= 0
    assert (h1[inside] < 0.999).mean() > 0.2  # there are furrows
    r = np.corrcoef(down[inside], h1[inside])[0, 1]
    assert r >= 0.95, r
    # 512 too (its texel is the thesis's): still the same pattern, blurred
    h5, lay5 = heights[512]
    down5 = h1.reshape(512, 2, 512, 2).mean(axis=(1, 3))
    assert np.corrcoef(down5[lay5.face >= 0], h5[lay5.face >= 0])[0, 1] >= 0.9


def test_same_seed_same_records_other_seed_differs(hand, hand_furrows):
    m, fl, surf = hand
    again = trace_surface_furrows(surf, fl, SurfaceFurrowParams(), threads=1)
    assert same_records(again, hand_furrows)
    other = trace_surface_furrows(surf, fl, SurfaceFurrowParams(seed=1))
    assert not same_records(other, hand_furrows)
    assert abs(other.n_furrows - hand_furrows.n_furrows) < 0.1 * hand_furrows.n_furrows


def assert_shuffle_gives_the_same_furrows(V, F, fl, p, fur, seed):
    """The faces of (V, F) shuffled give ``fur``'s furrows on the same faces; returns the shuffle
    (face k of the shuffle = face perm[k])."""
    perm = np.random.default_rng(seed).permutation(len(F))
    shuffled = trace_surface_furrows(type("M", (), {"V": V, "F": F[perm]})(), fl, p)
    assert np.array_equal(perm[shuffled.face], fur.face)
    assert all(np.array_equal(getattr(shuffled, k), getattr(fur, k)) for k in RECORD_FIELDS if k != "face")
    return perm


def test_the_same_faces_in_another_order_give_the_same_furrows(hand, hand_furrows):
    # the seeds follow the surface (the mesh's own order along a curve through the centroids), not
    # the file's order of the faces: shuffled faces give the same furrows on the same faces
    m, fl, surf = hand
    perm = assert_shuffle_gives_the_same_furrows(m.V, m.F, fl, SurfaceFurrowParams(), hand_furrows, 3)
    adj = prepare_surface(type("M", (), {"V": m.V, "F": m.F[perm]})()).adjacency()
    assert np.array_equal(np.where(adj >= 0, perm[adj], -1), surf.adjacency()[perm])


def test_shuffled_faces_of_a_mesh_over_65536_faces_give_the_same_furrows():
    # the random seeds are sorted by face in blocks (by 16-bit digits: two passes above 65536 faces)
    V, F = grid_mesh(183, 30.0)
    assert len(F) > 65536
    fl = constant_fields(len(V), (1.0, 0.3, 0), (-0.3, 1.0, 0))
    p = SurfaceFurrowParams(spacing_mm=1.5, centroids=False)   # random seeds only
    fur = trace_surface_furrows(type("M", (), {"V": V, "F": F})(), fl, p)
    assert fur.n_furrows > 20
    assert_shuffle_gives_the_same_furrows(V, F, fl, p, fur, 5)


def test_random_seeds_are_area_uniform_not_face_uniform():
    # a square whose faces crowd into one side (70 % of them on 49 % of the area), its field zero
    # there: a random seed that lands there starts no furrow and is dropped (the region holds no
    # furrow to block it), so the dropped share of the seeds is that region's share of the area
    V, F = grid_mesh(41, 1.0)
    V = V.copy()
    V[:, 0] = 20.0 * V[:, 0] ** 2
    V[:, 1] *= 20.0
    d = np.tile([1.0, 0.3, 0.0], (len(V), 1))
    d[V[:, 0] < 10.5] = 0.0
    fur = trace_surface_furrows(type("M", (), {"V": V, "F": F})(), DirectionFields(d, 0 * d),
                                SurfaceFurrowParams(spacing_mm=0.4, centroids=False), which=(1,))
    P = V[F]
    area = 0.5 * np.linalg.norm(np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]), axis=1)
    zero = np.abs(d[F]).sum(axis=(1, 2)) == 0
    st = fur.stats["1"]
    dropped = (st["seeds_tested"] - st["seeds_blocked"] - fur.n_furrows) / st["seeds_tested"]
    assert st["seeds_tested"] > 2000 and np.mean(zero) > 0.65
    assert abs(dropped - area[zero].sum() / area.sum()) < 0.06   # (by face count it would be about 0.7)


def test_a_trace_after_others_on_the_same_mesh_gives_a_fresh_meshs_records(hand, hand_furrows):
    # nothing of an earlier trace on the mesh (other parameters, two fields at once) reaches a later one
    m, fl, surf = hand
    trace_surface_furrows(surf, fl, SurfaceFurrowParams(spacing_mm=0.9, seed=5), threads=2)
    trace_surface_furrows(surf, fl, SurfaceFurrowParams(spacing_mm=2.5, width_mm=0.5), which=(2,))
    again = trace_surface_furrows(surf, fl, SurfaceFurrowParams(), threads=2)
    assert same_records(again, hand_furrows)
    fresh = trace_surface_furrows(prepare_surface(m), fl, SurfaceFurrowParams(), threads=1)
    assert same_records(fresh, hand_furrows)


def test_records_are_consistent_points_on_their_faces(hand, hand_furrows):
    m, fl, surf = hand
    f = hand_furrows
    assert f.n_furrows > 500 and set(np.unique(f.field)) == {1, 2}
    assert np.allclose(f.bary.sum(axis=1), 1.0) and (f.bary >= -1e-12).all()
    pos = np.einsum("pk,pkc->pc", f.bary, m.V[m.F[f.face]])
    assert np.allclose(pos, f.pos, atol=1e-9)
    assert (np.diff(f.start) >= 1).all() and f.start[-1] == len(f.face)
    # smooth: the turn between consecutive segments along the surface stays small (no kink per step)
    turns = surface_turns(f, m)   # all of them: a sample of every 7th moves the 99th percentile
    assert np.quantile(turns, 0.9) < 0.15 and np.quantile(turns, 0.99) < 0.25, np.quantile(turns, [0.9, 0.99])
    # nor at the seed: the -F half leaves it along the +F half's line (two independent random
    # directions there would turn by about 10 degrees at the median, up to f_angle = 34)
    seed_turns = []
    for k in range(f.n_furrows):
        a, b = int(f.start[k]), int(f.start[k + 1])
        s = a + int(f.seed_point[k])
        if a < s < b - 1:
            d1, d2 = f.pos[s] - f.pos[s - 1], f.pos[s + 1] - f.pos[s]
            if min(np.linalg.norm(d1), np.linalg.norm(d2)) > 1e-3:
                seed_turns.append(np.arccos(np.clip(d1 @ d2 / np.linalg.norm(d1) / np.linalg.norm(d2), -1, 1)))
    assert len(seed_turns) > 500
    assert np.median(seed_turns) < np.radians(6) and max(seed_turns) < 0.25, (np.median(seed_turns), max(seed_turns))


def surface_turns(f, m):
    """The turn (radians) at every joint of the furrows' polylines (segments of at least 1 um), along
    the surface: both segments projected into the plane of the mean normal of the faces of the joint
    and its two neighbours, so that a joint on an edge counts no fold of the mesh there (a straight
    walk across an edge turns by 0)."""
    V, F = np.asarray(m.V, float), np.asarray(m.F)
    N = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    N /= np.linalg.norm(N, axis=1)[:, None]
    out = []
    for k in range(f.n_furrows):
        a, b = int(f.start[k]), int(f.start[k + 1])
        d = np.diff(f.pos[a:b], axis=0)
        idx = np.flatnonzero(np.linalg.norm(d, axis=1) > 1e-3)
        if len(idx) < 2:
            continue
        j0, j1 = idx[:-1], idx[1:]
        fa = f.face[a:b]
        n = N[fa[j0]] + N[fa[j1]] + N[fa[j1 + 1]]
        n /= np.linalg.norm(n, axis=1)[:, None]
        u = [v - (v * n).sum(1)[:, None] * n for v in (d[j0], d[j1])]
        u = [v / np.linalg.norm(v, axis=1)[:, None] for v in u]
        out.append(np.arccos(np.clip((u[0] * u[1]).sum(1), -1, 1)))
    return np.concatenate(out) if out else np.zeros(0)


@pytest.mark.parametrize("max_turn_deg", [0.0, 2.0, 5.0, 12.0])
def test_sub_steps_turn_by_at_most_max_turn_or_an_equal_part_of_the_step(max_turn_deg):
    """On a flat square with a constant field, a step's turn is at most f_angle (the heading reaches
    each step's random direction), so no joint turns by more than max(max_turn, angle / substeps);
    fewer sub-steps where they may turn more: fewer points for the same furrows' reach."""
    V, F = grid_mesh(81, 40.0)
    m = make_mesh(V, F)
    angle, sub = 0.6, 4
    fl = constant_fields(len(V), (1.0, 0.3, 0))
    p = SurfaceFurrowParams(angle=angle, limit=40, spacing_mm=4.0, substeps=sub, max_turn_deg=max_turn_deg)
    fur = trace_surface_furrows(m, fl, p, which=(1,))
    turns = surface_turns(fur, m)
    bound = max(np.radians(max_turn_deg), angle / sub)
    assert len(turns) > 500 and turns.max() <= bound + 1e-6, (np.degrees(turns.max()), np.degrees(bound))
    fixed = trace_surface_furrows(m, fl, dataclasses.replace(p, max_turn_deg=0.0), which=(1,))
    if max_turn_deg == 0.0:
        assert same_records(fur, fixed)
    else:   # fewer pieces (the edges crossed split them all alike), kinks up to the larger bound
        assert len(fur.pos) < len(fixed.pos), (len(fur.pos), len(fixed.pos))
        if np.radians(max_turn_deg) > angle / sub:
            assert turns.max() > angle / sub + 1e-3


def test_a_straight_step_is_one_piece():
    """angle 0 and a constant field: every step is straight, so walked as one piece (a point per step
    and per edge crossed), and the furrows are the same lines as with fixed sub-steps."""
    V, F = grid_mesh(9, 40.0)   # 5 mm cells: few edges crossed per 1.9 mm step
    m = make_mesh(V, F)
    fl = constant_fields(len(V), (1.0, 0, 0))
    p = SurfaceFurrowParams(angle=0.0, limit=10000, spacing_mm=4.0)
    fur = trace_surface_furrows(m, fl, p, which=(1,))
    fixed = trace_surface_furrows(m, fl, dataclasses.replace(p, max_turn_deg=0.0), which=(1,))
    assert fur.n_furrows == fixed.n_furrows
    assert np.allclose(fur.pos[fur.start[:-1]], fixed.pos[fixed.start[:-1]], atol=1e-9)  # the same ends
    assert np.allclose(fur.pos[fur.start[1:] - 1], fixed.pos[fixed.start[1:] - 1], atol=1e-9)
    assert len(fur.pos) < 0.5 * len(fixed.pos), (len(fur.pos), len(fixed.pos))


def test_flat_square_gives_straight_parallel_furrows_at_spacing():
    V, F = grid_mesh(161, 40.0)  # 0.25 mm cells, well below the band
    m = make_mesh(V, F)
    spacing = 2.0
    p = SurfaceFurrowParams(angle=0.0, limit=10000, spacing_mm=spacing)
    fur = trace_surface_furrows(m, constant_fields(len(V), (1.0, 0, 0)), p, which=(1,))
    spans, rows = [], []
    for k in range(fur.n_furrows):
        P = fur.points(k)
        spans.append(np.ptp(P[:, 1]))
        rows.append((P[:, 0].min(), P[:, 0].max(), P[:, 1].mean()))
    assert max(spans) < 1e-9  # straight, along x
    rows = np.array(rows)
    gaps = []
    for x in np.linspace(8, 32, 7):  # spacing = perpendicular distance to the next furrow of the field
        y = np.sort(rows[(rows[:, 0] <= x) & (rows[:, 1] >= x), 2])
        y = y[(y > 4) & (y < 36)]
        gaps += list(np.diff(y))
    assert abs(np.mean(gaps) - spacing) <= 0.1 * spacing, np.mean(gaps)


def cylinder(radius=20.0, height=60.0, nt=96, nh=40):
    th = 2 * np.pi * np.arange(nt) / nt
    ys = np.linspace(0, height, nh)
    V = np.array([(radius * np.sin(a), y, radius * np.cos(a)) for y in ys for a in th])
    F = []
    for i in range(nh - 1):
        for j in range(nt):
            a, b = i * nt + j, i * nt + (j + 1) % nt
            c, d = a + nt, b + nt
            F += [(a, c, b), (b, c, d)]
    return make_mesh(V, np.array(F))


def test_cylinder_pattern_is_continuous_across_the_layout_seam():
    m = cylinder()
    ang = np.arctan2(m.V[:, 0], m.V[:, 2])
    d1 = np.column_stack([np.cos(ang), np.zeros_like(ang), -np.sin(ang)])  # round the cylinder
    fl = DirectionFields(np.ascontiguousarray(d1), np.zeros_like(d1))
    fur = trace_surface_furrows(m, fl, SurfaceFurrowParams(), which=(1,))
    # furrows cross s = 0 (x = 0, z > 0) without stopping there
    P = fur.pos
    s = np.mod(np.arctan2(P[:, 0], P[:, 2]), 2 * np.pi)
    same = np.repeat(np.arange(fur.n_furrows), np.diff(fur.start))
    jump = (np.abs(np.diff(s)) > np.pi) & (same[1:] == same[:-1])
    assert jump.sum() >= 10
    tex = project_mesh(m, fl, ProjectionParams(kind="cylindrical", axis=(0.0, 1.0, 0.0), resolution=512, margin=2))
    lay = layout_raster(tex)
    h = rasterize_surface_furrows(fur, lay)
    rows = (lay.face[:, 0] >= 0) & (lay.face[:, -1] >= 0)
    seam = np.corrcoef(h[rows, 0], h[rows, -1])[0, 1]
    inner = np.corrcoef(h[rows, 1], h[rows, 2])[0, 1]
    assert seam > 0.8 and seam > inner - 0.1, (seam, inner)


def test_parallel_plates_half_a_millimetre_apart_are_independent():
    V, F = grid_mesh(41, 20.0)
    V2 = V + [0.0, 0.0, 0.5]
    both = make_mesh(np.vstack([V, V2]), np.vstack([F, F + len(V)]))
    n = len(V)
    fl_both = constant_fields(2 * n, (1.0, 0.3, 0.0))
    p = SurfaceFurrowParams()
    fb = trace_surface_furrows(both, fl_both, p, which=(1,))
    fa = trace_surface_furrows(make_mesh(V, F), constant_fields(n, (1.0, 0.3, 0.0)), p, which=(1,))
    fc = trace_surface_furrows(make_mesh(V2, F), constant_fields(n, (1.0, 0.3, 0.0)), p, which=(1,))
    na = fa.n_furrows
    assert fb.n_furrows == na + fc.n_furrows
    k = fb.start[na]
    assert np.array_equal(fb.pos[:k], fa.pos) and np.array_equal(fb.face[:k], fa.face)
    assert np.array_equal(fb.pos[k:], fc.pos) and np.array_equal(fb.face[k:] - len(F), fc.face)
    assert np.array_equal(fb.ends[:na], fa.ends)


def count_meetings(fur, field: int) -> tuple[int, int]:
    """Same-field meetings (two furrows' bands touch or overlap) and touches (meetings where neither
    furrow ends near the other: they brush and carry on)."""
    from scipy.spatial import cKDTree

    sel = np.flatnonzero(fur.field == field)
    seg_a, seg_b, seg_w, seg_f = [], [], [], []
    ends = {}
    for k in sel:
        P = fur.pos[fur.start[k]:fur.start[k + 1]]
        w = fur.width[fur.start[k]:fur.start[k + 1] - 1]
        if len(P) < 2:
            continue
        seg_a.append(P[:-1])
        seg_b.append(P[1:])
        seg_w.append(w)
        seg_f.append(np.full(len(P) - 1, k))
        ends[k] = P[[0, -1]]
    a, b, w, f = map(np.concatenate, (seg_a, seg_b, seg_w, seg_f))
    mid = 0.5 * (a + b)
    half = 0.5 * np.linalg.norm(b - a, axis=1)
    pairs = cKDTree(mid).query_pairs(2 * w.max() + 2 * half.max(), output_type="ndarray")
    pairs = pairs[f[pairs[:, 0]] != f[pairs[:, 1]]]
    i, j = pairs[:, 0], pairs[:, 1]
    t = np.linspace(0, 1, 21)
    pts = a[i, None, :] + t[None, :, None] * (b[i] - a[i])[:, None, :]
    ab = b[j] - a[j]
    u = np.clip(((pts - a[j][:, None]) * ab[:, None]).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-300)[:, None], 0, 1)
    dist = np.linalg.norm(pts - (a[j][:, None] + u[..., None] * ab[:, None]), axis=-1).min(1)
    R = 0.5 * (w[i] + w[j])
    met = dist <= R * (1 + 1e-3) + 1e-9
    meetings: dict[tuple[int, int], float] = {}
    for fi, fj, r in zip(f[i][met], f[j][met], R[met]):
        key = (min(fi, fj), max(fi, fj))
        meetings[key] = max(meetings.get(key, 0.0), r)
    def end_near(k, other, r):
        m = f == other
        for e in ends[k]:
            ab_ = b[m] - a[m]
            uu = np.clip(((e - a[m]) * ab_).sum(1) / np.maximum((ab_ * ab_).sum(1), 1e-300), 0, 1)
            if np.linalg.norm(e - (a[m] + uu[:, None] * ab_), axis=1).min() <= r * 1.05 + 1e-6:
                return True
        return False
    touches = sum(1 for (p, q), r in meetings.items() if not end_near(p, q, r) and not end_near(q, p, r))
    return len(meetings), touches


def test_meeting_counter_sees_a_crossing_as_a_touch():
    class F:  # two straight furrows crossing in their middles
        field = np.array([1, 1])
        start = np.array([0, 3, 6])
        pos = np.array([[-1, 0, 0], [0, 0, 0], [1, 0, 0], [0, -1, 0], [0, 0.01, 0], [0, 1, 0]], float)
        width = np.full(6, 0.1)
    assert count_meetings(F, 1) == (1, 1)


def test_same_field_meetings_are_endpoints_not_touches(hand_furrows):
    for field in (1, 2):
        meetings, touches = count_meetings(hand_furrows, field)
        assert meetings > 300
        assert touches <= 0.02 * meetings, (field, meetings, touches)


def test_hand_in_metres_gives_the_same_pattern(hand, hand_furrows):
    m, fl, surf = hand
    mm = type("M", (), {"V": m.V / 1000.0, "F": m.F})()
    fur_m = trace_surface_furrows(mm, fl, SurfaceFurrowParams().scaled(1e-3))
    assert fur_m.n_furrows == hand_furrows.n_furrows
    assert np.array_equal(fur_m.start, hand_furrows.start) and np.array_equal(fur_m.face, hand_furrows.face)
    assert np.allclose(fur_m.pos * 1000.0, hand_furrows.pos, rtol=0, atol=1e-6)
    assert np.allclose(fur_m.width * 1000.0, hand_furrows.width, rtol=1e-9)


@pytest.mark.serial
@pytest.mark.parametrize("drawn", [False, True])
def test_cancel_from_another_thread_stops_within_100_ms(drawn):
    """A long trace (the head at a quarter-millimetre spacing) stops within 100 ms of a cancel, and
    so does one drawn while traced (both threads)."""
    m = load_part("head")
    fl = initial_fields(m)
    surf = prepare_surface(m)
    p = SurfaceFurrowParams(spacing_mm=0.25, width_mm=0.05, seeds_per_cell=16.0)
    token = CancelToken()
    result: dict = {}
    lay = layout_raster(project_mesh(m, fl, ProjectionParams(resolution=256))) if drawn else None
    out = np.zeros(lay.shape, np.float32) if drawn else None

    def run():
        try:
            if drawn:
                trace_and_rasterize(surf, fl, p, 1, lay, cancel=token, out=out)
            else:
                trace_surface_furrows(surf, fl, p, cancel=token)
        except GenerateCancelled:
            result["stopped"] = time.perf_counter()
    th = threading.Thread(target=run)
    th.start()
    time.sleep(0.3)
    assert th.is_alive(), "the trace finished before it could be cancelled: make it longer"
    t0 = time.perf_counter()
    token.cancel()
    th.join(5.0)
    assert "stopped" in result
    assert result["stopped"] - t0 < 0.1, result["stopped"] - t0
    if drawn:   # nothing half drawn is left
        assert (out == 1.0).all()


def test_rasteriser_cancel_and_profiles(hand, hand_furrows):
    m, fl, surf = hand
    lay = layout_raster(project_mesh(m, fl, ProjectionParams(resolution=256)))
    token = CancelToken()
    token.cancel()
    with pytest.raises(GenerateCancelled):
        rasterize_surface_furrows(hand_furrows, lay, cancel=token)
    flat = rasterize_surface_furrows(hand_furrows, lay, profile="flat")
    v = rasterize_surface_furrows(hand_furrows, lay, profile="v")
    rnd = rasterize_surface_furrows(hand_furrows, lay, profile="round", threads=1)
    # height: flat (deepest) <= round <= v, and they differ
    assert (rnd >= flat - 1e-6).all() and (v >= rnd - 1e-6).all() and (v > flat + 1e-3).any()
    assert np.array_equal(rasterize_surface_furrows(hand_furrows, lay, threads=1), flat)
    assert (flat[lay.face < 0] == 1).all() and flat.min() >= 0.0


@pytest.mark.parametrize("threads", [1, 2])
def test_trace_drawn_while_traced_is_the_trace_then_its_raster(hand, threads):
    """trace_and_rasterize (the drawing of each furrow on a second thread while the next is traced)
    gives the very records of trace_surface_furrows and the very height of rasterize_surface_furrows
    of them, for each field and profile; a cancel set before leaves the height all 1."""
    m, fl, surf = hand
    lay = layout_raster(project_mesh(m, fl, ProjectionParams(resolution=512)))
    for k, profile in ((1, "round"), (2, "flat")):
        p = SurfaceFurrowParams(profile=profile, seed=3)
        fur, h = trace_and_rasterize(surf, fl, p, k, lay, threads=threads)
        ref = trace_surface_furrows(surf, fl, p, which=(k,))
        assert same_records(fur, ref) and (fur.field == k).all()
        assert np.array_equal(h, rasterize_surface_furrows(ref, lay))
        assert 0.05 < np.mean(h[lay.face >= 0] < 1.0) < 0.9
    token = CancelToken()
    token.cancel()
    out = np.zeros(lay.shape, np.float32)
    with pytest.raises(GenerateCancelled):
        trace_and_rasterize(surf, fl, SurfaceFurrowParams(), 1, lay, cancel=token, out=out)
    assert (out == 1.0).all()
    with pytest.raises(ValueError, match="field 1 or 2"):
        trace_and_rasterize(surf, fl, SurfaceFurrowParams(), 3, lay)
    with pytest.raises(ValueError, match="expected C-contiguous"):
        trace_and_rasterize(surf, fl, SurfaceFurrowParams(), 1, lay, out=np.zeros((3, 3), np.float32))


@pytest.mark.serial
def test_layout_index_build_stops_within_100_ms_of_a_cancel(hand, hand_furrows):
    from skinviz.wrinkles import _furrows
    from skinviz.wrinkles import surface as surface_mod

    m, fl, surf = hand
    lay = layout_raster(project_mesh(m, fl, ProjectionParams(resolution=4096)))
    args = (surf.capsule, lay.face, lay.bary, lay.footprint, 0.0, lay.shape[1])
    token = CancelToken()
    t0 = time.perf_counter()
    _furrows.surface_layout_index(*args, token.flag)
    build = time.perf_counter() - t0
    result: dict = {}

    def run():
        try:
            _furrows.surface_layout_index(*args, token.flag)
        except _furrows.Cancelled:
            result["stopped"] = time.perf_counter()
    th = threading.Thread(target=run)
    th.start()
    time.sleep(min(0.02, build / 4))
    t1 = time.perf_counter()
    token.cancel()
    th.join(5.0)
    assert "stopped" in result, f"the index build ({1e3 * build:.0f} ms) ended before the cancel"
    assert result["stopped"] - t1 < 0.1, result["stopped"] - t1
    # through the rasteriser: a cancelled first use keeps no index; the next call builds it
    with pytest.raises(GenerateCancelled):
        rasterize_surface_furrows(hand_furrows, lay, cancel=token)
    assert lay not in surface_mod._LAYOUT_INDEX
    h = rasterize_surface_furrows(hand_furrows, lay, cancel=CancelToken())
    assert lay in surface_mod._LAYOUT_INDEX and (h < 1.0).any()


def test_narrow_furrow_blurs_instead_of_vanishing():
    V, F = grid_mesh(21, 10.0)
    m = make_mesh(V, F)
    p = SurfaceFurrowParams(angle=0.0, width_mm=0.02, limit=1000)
    fur = trace_surface_furrows(m, constant_fields(len(V), (1.0, 0, 0)), p, which=(1,))
    tex = project_mesh(m, constant_fields(len(V), (1.0, 0, 0), (0, 1.0, 0)), ProjectionParams(resolution=64))
    h = rasterize_surface_furrows(fur, layout_raster(tex))
    texel = tex.texel_size
    expect = p.depth * p.width_mm / texel  # the furrow's depth spread over one texel
    assert 1 - h.min() == pytest.approx(expect, rel=0.35)


@pytest.mark.parametrize("kw, word", [
    ({"length_mm": 0.0}, "length_mm"), ({"spacing_mm": 0.0}, "spacing_mm"), ({"width_mm": 5.0}, "width_mm"),
    ({"depth": 1.5}, "depth"), ({"profile": "square"}, "profile"), ({"limit": 0}, "limit"),
    ({"max_turn_deg": -1.0}, "max_turn_deg"), ({"max_turn_deg": float("nan")}, "max_turn_deg"),
    ({"max_turn_deg": 200.0}, "max_turn_deg"),
])
def test_bad_parameters_are_refused_naming_them(kw, word):
    with pytest.raises(ParameterError, match=word):
        SurfaceFurrowParams(**kw)


def test_parameters_that_would_run_for_minutes_are_refused(hand):
    m, fl, surf = hand
    with pytest.raises(ParameterError, match="limit"):
        trace_surface_furrows(surf, fl, SurfaceFurrowParams(spacing_mm=0.002, width_mm=0.0))
    with pytest.raises(ParameterError, match="diagonal"):
        trace_surface_furrows(surf, fl, SurfaceFurrowParams(length_mm=1e-4))
    # a band that falls to ~0 at |d| = 0 blocks no seed: every seed would become a furrow
    thin = dataclasses.replace(SurfaceFurrowParams(), functions=tuple(
        1e-9 if n == "density0" else v for n, v in zip(FUNCTION_NAMES, SurfaceFurrowParams().core_params().item())))
    with pytest.raises(ParameterError, match="blocks no seed"):
        trace_surface_furrows(surf, fl, thin)
    # the core refuses on its own too (length 0, density 0, width above density)
    base = SurfaceFurrowParams().core_params()
    for changes in ({"length0": 0.0}, {"length0": 0.0, "length1": -1.0}, {"density0": 0.0, "density1": 0.0},
                    {"width1": 100.0}, {"density0": 1e-300}):
        bad = base.copy()
        for name, val in changes.items():
            bad[name] = val
        assert _furrows.surface_check(surf.capsule, bad) == -4
    assert _furrows.surface_check(surf.capsule, base) == 0
    bad = base.copy()
    bad["angle0"] = float("nan")
    assert _furrows.surface_check(None, bad) == -2


def test_faces_far_larger_than_the_spacing_are_refused_up_front():
    """The contact search is per face: a face holding n segments costs about n^2 tests. A square
    of two 300 mm triangles at the default spacing (about 2.6e9 tests, a minute of tracing) is
    refused before any work, naming the limit and what to do; a 50 mm one, and the same 300 mm
    square subdivided, are traced."""
    sp = SurfaceFurrowParams()

    def square(L, n):
        V, F = grid_mesh(n, size=L)  # (n x n) vertices, two triangles per cell
        return make_mesh(V, F, f"square{L}")

    big = square(300.0, 2)
    d = constant_fields(big.n_vertices, (1.0, 0.0, 0.0), (0.0, 1.0, 0.0))
    t = time.perf_counter()
    with pytest.raises(ParameterError, match="subdivide the mesh"):
        trace_surface_furrows(big, d, sp)
    assert time.perf_counter() - t < 1.0
    assert _furrows.surface_check(prepare_surface(big).capsule, sp.core_params()) == -4  # the core's own check
    small = square(50.0, 2)
    assert trace_surface_furrows(small, constant_fields(small.n_vertices, (1.0, 0.0, 0.0)), sp).n_furrows > 10
    fine = square(300.0, 31)  # 1800 faces of 10 mm: the same surface, cheap to search
    assert _furrows.surface_check(prepare_surface(fine).capsule, sp.core_params()) == 0


def test_a_band_wider_than_a_finely_meshed_part_is_refused_up_front():
    """The other end: a 0.3 mm square of 79k faces (a part in metres read as millimetres) under the
    default 1.4 mm spacing. Every seed's band test and every step's search would read nearly every
    face (about 1e10 face reads, minutes): refused before any work, naming the limit and the units to
    declare. The same square at 300 mm needs under a hundredth of the limit and is accepted."""
    sp = SurfaceFurrowParams()
    V, F = grid_mesh(200, size=0.3)
    tiny = make_mesh(V, F, "square0.3")
    t = time.perf_counter()
    with pytest.raises(ParameterError, match=r"face reads \(limit 4e\+09\).*--units m"):
        trace_surface_furrows(tiny, constant_fields(tiny.n_vertices, (1.0, 0.0, 0.0)), sp)
    assert time.perf_counter() - t < 2.0
    surf = prepare_surface(tiny)
    assert _furrows.surface_check(surf.capsule, sp.core_params()) == -4  # the core's own check
    nf = F.shape[0]
    assert _furrows.surface_search_work(surf.capsule, sp.core_params()) == pytest.approx(2 * (nf + 1) * nf)
    big = prepare_surface(make_mesh(V * 1000.0, F, "square300"))
    assert _furrows.surface_check(big.capsule, sp.core_params()) == 0
    assert _furrows.surface_search_work(big.capsule, sp.core_params()) < 4e9 / 100


def test_surface_parameter_record_agrees_with_the_c_core():
    assert SURF_PARAMS_DTYPE.itemsize == _furrows.SURF_PARAMS_SIZE
    assert set(SURF_PARAMS_DTYPE.names) == set(_furrows.SURF_PARAMS_LAYOUT)
    for name, (offset, size) in _furrows.SURF_PARAMS_LAYOUT.items():
        assert SURF_PARAMS_DTYPE.fields[name][1] == offset and SURF_PARAMS_DTYPE.fields[name][0].itemsize == size
    with pytest.raises(ValueError, match="bytes"):
        _furrows.surface_check(None, np.zeros(3))


def drawn_segments(fur, merge=True):
    """(first, last) point of each segment the rasteriser draws: with ``merge``, the runs that
    surface.h's rule (SKV_SURF_MERGE_*) draws as one, taken greedily from each furrow's first point."""
    frac, wtol, run = _furrows.SURF_MERGE
    pos, w, dep = fur.pos, fur.width, fur.depth

    def draws(j):
        return bool(np.isfinite(pos[j:j + 2]).all() and 0 < w[j] < 1e100 and 0 < dep[j] < np.inf)

    out = []
    for k in range(fur.n_furrows):
        j, end = int(fur.start[k]), int(fur.start[k + 1])
        while j + 1 < end:
            if not draws(j):
                j += 1
                continue
            e = j + 1
            while merge and e + 1 < end and e + 1 - j <= run and draws(e) and \
                    abs(w[e] - w[j]) <= wtol * w[j] and abs(dep[e] - dep[j]) <= wtol * dep[j]:
                ab = pos[e + 1] - pos[j]
                if not ab @ ab > 0:
                    break
                q = pos[j + 1:e + 1] - pos[j]
                t = np.clip(q @ ab / (ab @ ab), 0.0, 1.0)
                if ((q - t[:, None] * ab) ** 2).sum(axis=1).max() > (frac * w[j]) ** 2:
                    break
                e += 1
            out.append((j, e))
            j = e
    return np.array(out, dtype=np.int64).reshape(-1, 2)


def brute_force_height(fur, lay, profile="flat", merge=True):
    """NumPy reference of the rasteriser: every texel against every drawn segment within reach (3D
    distance; on a mesh where nothing is near through the air and all faces have one footprint, the
    surface search reaches the same segments). ``merge=False``: the records' own segments."""
    from scipy.spatial import cKDTree

    m = fur.surface
    P = m.V[m.F]  # (nF, 3, 3)
    inside = np.flatnonzero(lay.face.ravel() >= 0)
    fi = lay.face.ravel()[inside]
    x = np.einsum("tk,tkc->tc", lay.bary.reshape(-1, 3)[inside].astype(np.float64), P[fi])
    s = lay.footprint.ravel()[inside].astype(np.float64)
    j, e = drawn_segments(fur, merge).T
    a, ab = fur.pos[j], fur.pos[e] - fur.pos[j]
    hw, dep = 0.5 * fur.width[j], np.minimum(fur.depth[j], 1.0)
    mid, half = a + 0.5 * ab, 0.5 * np.linalg.norm(ab, axis=1)
    near = cKDTree(mid).query_ball_point(x, hw.max() + 0.5 * s.max() + half.max() + 1e-9)
    ti = np.repeat(np.arange(len(x)), [len(n) for n in near])
    si = np.concatenate([np.asarray(n, dtype=np.int64) for n in near])
    xa = x[ti] - a[si]
    t = np.clip((xa * ab[si]).sum(-1) / np.maximum((ab[si] ** 2).sum(-1), 1e-300), 0, 1)
    d = np.linalg.norm(xa - t[:, None] * ab[si], axis=-1)
    h, S = hw[si], s[ti]

    def integral(v):
        mm = np.minimum(np.abs(v), h)
        f = {"flat": mm, "v": mm - mm * mm / (2 * h), "round": mm - mm ** 3 / (3 * h * h)}[profile]
        return np.sign(v) * f

    val = np.where(d < h + 0.5 * S, dep[si] * (integral(d + 0.5 * S) - integral(d - 0.5 * S)) / S, 0.0)
    best = np.zeros(len(x))
    np.maximum.at(best, ti, val)
    out = np.ones(lay.face.size)
    out[inside] = np.clip(1.0 - best, 0.0, 1.0)
    return out.reshape(lay.shape)


@pytest.mark.parametrize("profile", ["flat", "v", "round"])
def test_rasteriser_matches_every_texel_against_every_segment_on_a_flat_square(profile):
    V, F = grid_mesh(21, 10.0)
    m = make_mesh(V, F)
    fl = constant_fields(len(V), (1.0, 0.4, 0), (-0.4, 1.0, 0))
    p = SurfaceFurrowParams(spacing_mm=1.0, width_mm=0.3, length_mm=0.8, profile=profile)
    fur = trace_surface_furrows(m, fl, p)
    lay = layout_raster(project_mesh(m, fl, ProjectionParams(resolution=96)))
    h = rasterize_surface_furrows(fur, lay)
    ref = brute_force_height(fur, lay, profile)
    assert (h < 0.99).mean() > 0.1
    assert np.abs(h - ref).max() < 1e-6
    # the merged runs are drawn within 1 % of the furrow's width of the records' own segments
    assert len(drawn_segments(fur)) < 0.8 * len(drawn_segments(fur, merge=False))
    exact = brute_force_height(fur, lay, profile, merge=False)
    assert np.abs(h - exact).max() < 0.05 * float(np.max(fur.depth))


@pytest.mark.parametrize("kind", ["planar", "cylindrical"])
def test_stored_texel_points_draw_the_same_height_as_points_computed_per_texel(hand, hand_furrows, kind):
    from skinviz.wrinkles.surface import PROFILES

    m, fl, surf = hand
    tex = project_mesh(m, fl, ProjectionParams(kind=kind, resolution=384))
    lay = layout_raster(tex)
    f = hand_furrows
    # the layout's own footprints, and one footprint for every texel: a double half way between two floats
    med = np.float32(np.median(lay.footprint[lay.face >= 0]))
    for footprint, scalar in ((lay.footprint, 0.0), (None, float(med) + 0.5 * float(np.spacing(med)))):
        args = (surf.capsule, lay.face, lay.bary, footprint, scalar, lay.shape[1], None)
        heights = []
        for store in (-1, 0):   # the index keeps every texel (the default at this size), or none
            index = _furrows.surface_layout_index(*args, store)
            for threads in (1, 2):
                for prof in PROFILES:
                    h = np.empty(lay.shape, np.float32)
                    _furrows.surface_rasterize(surf.capsule, f.start, f.face, f.pos, f.width, f.depth, lay.face,
                                               lay.bary, footprint, scalar, lay.shape[1], index,
                                               PROFILES.index(prof), threads, None, h)
                    heights.append(h)
        assert (heights[0] < 0.99).mean() > 0.05
        n = len(heights) // 2
        for a, b in zip(heights[:n], heights[n:]):
            assert np.array_equal(a, b)


def test_rasteriser_matches_the_reference_across_a_periodic_seam():
    m = cylinder()
    ang = np.arctan2(m.V[:, 0], m.V[:, 2])
    d1 = np.column_stack([np.cos(ang), np.zeros_like(ang), -np.sin(ang)])
    fl = DirectionFields(np.ascontiguousarray(d1), np.zeros_like(d1))
    fur = trace_surface_furrows(m, fl, SurfaceFurrowParams(), which=(1,))
    tex = project_mesh(m, fl, ProjectionParams(kind="cylindrical", axis=(0.0, 1.0, 0.0), resolution=256, margin=2))
    lay = layout_raster(tex)
    h = rasterize_surface_furrows(fur, lay, threads=2)
    assert np.abs(h - brute_force_height(fur, lay)).max() < 1e-6
    # the texels next to the seam get furrows from both sides of it
    assert (h[:, :3] < 0.99).any() and (h[:, -3:] < 0.99).any()


def test_layout_index_is_built_once_and_refused_for_another_layout(hand, hand_furrows):
    from skinviz.wrinkles import surface as surface_mod

    m, fl, surf = hand
    lay = layout_raster(project_mesh(m, fl, ProjectionParams(resolution=256)))
    h1 = rasterize_surface_furrows(hand_furrows, lay)
    index = surface_mod._LAYOUT_INDEX[lay][1]
    h2 = rasterize_surface_furrows(hand_furrows, lay, threads=1)
    assert surface_mod._LAYOUT_INDEX[lay][1] is index and np.array_equal(h1, h2)
    other = layout_raster(project_mesh(m, fl, ProjectionParams(resolution=128)))
    f = hand_furrows
    out = np.empty(other.shape, np.float32)
    with pytest.raises(ValueError, match="code -2"):  # an index of another layout
        _furrows.surface_rasterize(surf.capsule, f.start, f.face, f.pos, f.width, f.depth, other.face, other.bary,
                                   other.footprint, 0.0, 128, index, 0, 1, None, out)
    with pytest.raises(ValueError, match="width"):
        _furrows.surface_rasterize(surf.capsule, f.start, f.face, f.pos, f.width, f.depth, other.face, other.bary,
                                   other.footprint, 0.0, 127, None, 0, 1, None, out)
