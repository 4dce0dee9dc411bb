"""The segment-record topology: the crossing search against testing every pair."""
from __future__ import annotations

import numpy as np
import pytest
from _synth import brute_force_crossings

from skinviz.analysis.metrics.topology import _segment_crossings


def _pairs(a: np.ndarray, b: np.ndarray) -> set[tuple[int, int]]:
    return {(min(i, j), max(i, j)) for i, j in zip(a.tolist(), b.tolist())}


def _records(P: np.ndarray, Q: np.ndarray) -> np.ndarray:
    n = len(P)
    return np.column_stack([P, Q, np.arange(1, n + 1), np.zeros(n)])


def _edge_cases(rng: np.random.Generator, W: float) -> tuple[np.ndarray, np.ndarray]:
    """Segments that touch without crossing: chains sharing end points, an end on another's
    interior (a T), collinear overlaps, duplicates, zero-length segments, and a proper cross."""
    P, Q = [], []
    for _ in range(40):
        c = rng.uniform(5, W - 5, 2)
        d = rng.normal(0, 1, 2)
        e = rng.normal(0, 1, 2)
        P += [c, c + d, c + 0.5 * d, c, c, c - d]   # chain, T on the interior, collinear overlap
        Q += [c + d, c + d + e, c + 0.5 * d + e, c + 1.5 * d, c + d, c + d]  # duplicate, overlap through
        P.append(c + e)                               # zero length
        Q.append(c + e)
        P.append(c + 0.5 * d - 0.5 * e)               # crosses the first properly
        Q.append(c + 0.5 * d + 0.5 * e)
    return np.array(P), np.array(Q)


@pytest.mark.parametrize("periodic", [False, True])
def test_crossings_match_every_pair_with_touching_and_collinear_segments(periodic):
    rng = np.random.default_rng(11)
    W = 48
    n = 1500
    P = rng.uniform(0, W, (n, 2))
    Q = P + rng.normal(0, 0.6, (n, 2))
    Q[:3] = P[:3] + np.array([[20.0, 7.0], [-9.0, 18.0], [30.0, -2.0]])   # a few long ones
    EP, EQ = _edge_cases(rng, W)
    P, Q = np.concatenate([P, EP]), np.concatenate([Q, EQ])
    if periodic:  # some across the seam
        Q[5:40, 0] = P[5:40, 0] + W * 0.02 + rng.uniform(0, 1.5, 35)
        P[5:40, 0] = W - 0.3
    segs = _records(P, Q)
    a, b, x = _segment_crossings(segs, W, periodic, t_tol=0.0)
    want = brute_force_crossings(segs, W, periodic)
    got = _pairs(a, b)
    assert len(got) == len(a)                       # each crossing once
    assert len(want) > 100
    assert got == want
    # the edge cases: exactly the designed proper crossings among them, no touch or overlap
    k = np.arange(n, len(P))
    designed = {(int(i), int(i) + 7) for i in k[(k - n) % 8 == 0]}
    among = {p for p in got if p[0] >= n and p[1] >= n}
    assert designed <= among
    # the points lie on both segments
    for (i, j), pt in zip(zip(a.tolist(), b.tolist()), x):
        for s in (i, j):
            p0, q0 = P[s].copy(), Q[s].copy()
            if periodic:
                sh = np.round((pt[0] - 0.5 * (p0[0] + q0[0])) / W) * W
                p0[0] += sh
                q0[0] += sh
            d = q0 - p0
            t = np.clip(np.dot(pt - p0, d) / np.dot(d, d), 0, 1)
            assert np.hypot(*(p0 + t * d - pt)) < 1e-6


@pytest.fixture(scope="module")
def hand_segments():
    from skinviz.analysis.metrics import segment_capacity
    from skinviz.pipeline import Pipeline
    from skinviz.project import open_target

    pipe = Pipeline(open_target("hand"), reuse_buffers=False)
    tex = pipe.texture()
    res = pipe.maps(keep_fields=True, record_segments=segment_capacity(tex.width, tex.height)).furrows
    return tex, res


def test_crossings_of_the_hand_match_every_pair(hand_segments):
    """Both fields' records of the hand at its own resolution together (the fields cross each
    other thousands of times): the search finds, in a window, the pairs that testing every pair
    of the window finds."""
    tex, res = hand_segments
    s1, s2 = res.segments
    s2 = s2.copy()
    s2[:, 4] = np.sign(s2[:, 4]) * (np.abs(s2[:, 4]) + 10 ** 6)
    segs = np.concatenate([s1, s2])
    W = tex.width
    a, b, _ = _segment_crossings(segs, W, bool(tex.periodic), t_tol=0.0)
    assert len(a) > 1000
    mid = 0.5 * (segs[:, 0:2] + segs[:, 2:4])
    # a window with the most segments
    cs, ct = np.median(mid[:, 0]), np.median(mid[:, 1])
    inside = np.flatnonzero((np.abs(mid[:, 0] - cs) < 24) & (np.abs(mid[:, 1] - ct) < 24))
    assert len(inside) > 300
    sub = segs[inside]
    want = {(int(inside[i]), int(inside[j])) for i, j in brute_force_crossings(sub, W, bool(tex.periodic))}
    keep = np.isin(a, inside) & np.isin(b, inside)
    got = _pairs(a[keep], b[keep])
    assert len(want) > 50
    assert got == want
    # per field: none (the rasterizer stops a furrow where it meets another of its field)
    for sg in res.segments:
        assert len(_segment_crossings(sg, W, bool(tex.periodic), t_tol=1.5)[0]) == 0


# ------------------------------------------------------------------ skeleton junctions ---

def _drawn(H, W, pieces, width):
    """Mask of straight pieces ((s0, t0), (s1, t1)) drawn with ``width`` (t up)."""
    i, j = np.mgrid[0:H, 0:W]
    s, t = j + 0.5, H - i - 0.5
    m = np.zeros((H, W), dtype=bool)
    for p0, p1 in pieces:
        p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
        v = p1 - p0
        u = np.clip(((s - p0[0]) * v[0] + (t - p0[1]) * v[1]) / (v @ v), 0, 1)
        m |= (s - p0[0] - u * v[0]) ** 2 + (t - p0[1] - u * v[1]) ** 2 < (width / 2) ** 2
    return m


@pytest.mark.parametrize("width", [2.0, 3.0])
def test_brick_pattern_ts_and_free_ends_exact(width):
    """Rows of furrows with staggered rungs ending on them (two T's each) and stubs that end
    freely (one T and one end each): the counts are those drawn."""
    from skinviz.analysis.metrics import pattern_metrics

    H = W = 160
    rows = list(range(10, H - 9, 14))
    pieces = [((0.0, r), (float(W), r)) for r in rows]
    n_rung = n_stub = 0
    for k, (r0, r1) in enumerate(zip(rows[:-1], rows[1:])):
        for j, s in enumerate(range(12 + 9 * (k % 2), W - 10, 18)):
            if j % 3 == 2:       # a stub: from the lower row half-way up
                pieces.append(((s, r0), (s, r0 + 7.0)))
                n_stub += 1
            else:
                pieces.append(((s, r0), (s, r1)))
                n_rung += 1
    m = _drawn(H, W, pieces, width)
    r = pattern_metrics(np.where(m, 0.7, 1.0))
    assert (r["endpoints"], r["t_junctions"], r["crossings"], r["junctions_other"]) == \
        (n_stub, 2 * n_rung + n_stub, 0, 0)


def _lattice(H, W, angles, S, offsets):
    """Pieces of two families of parallel lines (angles in degrees, centre to centre ``S``) and
    their intersection points (s, t)."""
    fams = []
    for a, off in zip(angles, offsets):
        d = np.array([np.cos(np.radians(a)), np.sin(np.radians(a))])
        n = np.array([-d[1], d[0]])
        ks = np.arange(-int(2 * (H + W) / S), int(2 * (H + W) / S) + 1)
        fams.append((n, d, off + ks * S))
    pieces = [(tuple(n * c - 3 * (H + W) * d), tuple(n * c + 3 * (H + W) * d))
              for n, d, cs in fams for c in cs]
    (n1, _, c1), (n2, _, c2) = fams
    A = np.stack([n1, n2])
    pts = np.linalg.solve(A, np.stack(np.broadcast_arrays(c1[:, None], c2[None, :]), 0).reshape(2, -1)).T
    return pieces, pts


@pytest.mark.parametrize("angles,S,width", [((0, 90), 7, 2.0), ((30, 120), 9, 3.5), ((30, 120), 8, 3.0),
                                            ((20, 100), 9, 3.0), ((45, 135), 10, 4.0)])
def test_dense_lattice_every_crossing_once(angles, S, width):
    """Crossings a few texels apart along every furrow (a thinned wide crossing is two 3-way
    points joined by a short branch, as are two neighbouring crossings): each crossing is one,
    none merged with its neighbours into a junction of higher degree."""
    from skinviz.analysis.metrics import pattern_metrics

    H = W = 150
    pieces, pts = _lattice(H, W, angles, S, (0.37, 0.21))
    m = _drawn(H, W, pieces, width)
    r = pattern_metrics(np.where(m, 0.7, 1.0))

    def inside(margin):
        return int(np.count_nonzero(np.all((pts > margin) & (pts < W - margin), axis=1)))

    lo, hi = inside(3 + width), inside(2)   # crossings near the border band may be cut off
    assert lo <= r["crossings"] <= hi
    assert r["t_junctions"] <= hi - lo and r["junctions_other"] == 0 and r["endpoints"] == 0


def test_hand_image_junctions_agree_with_the_records():
    """The hand where its furrows are resolved (1024 texels, k_scale 2: spacing about 10 texels,
    furrows about 3 wide): the junctions read off the merged height image agree with those of the
    rasterizer's segment records, an independent reading of the same pattern: T-junctions (halves
    that ended on a furrow of their field) and crossings (a segment of one field properly crossing
    one of the other) within a stated tolerance. The image reads somewhat fewer of both: where a
    T-junction and a crossing lie within a furrow width, the skeleton sees one junction of degree 5."""
    import dataclasses

    from scipy import ndimage as ndi

    from skinviz.analysis.metrics import pattern_metrics, segment_capacity, segment_topology
    from skinviz.analysis.metrics.topology import _point_pixels
    from skinviz.pipeline import Pipeline
    from skinviz.project import open_target
    from skinviz.settings import apply_settings

    project = open_target("hand")
    project = apply_settings(dataclasses.replace(project, projection=project.projection.replace(resolution=1024)),
                             ["scale=2"])
    pipe = Pipeline(project, reuse_buffers=False)
    tex = pipe.texture()
    res = pipe.maps(keep_fields=True, record_segments=segment_capacity(tex.width, tex.height)).furrows
    H, W = res.height0.shape
    periodic = bool(tex.periodic)
    region = res.faceid >= 0
    valid = ndi.binary_erosion(np.pad(region, 1), structure=np.ones((3, 3), bool), iterations=3)[1:-1, 1:-1]
    image = pattern_metrics(res.height0, region=region)
    # the records: T-junctions per field, crossings between the fields
    s1, s2 = res.segments
    tees = sum(segment_topology(sg, (H, W), periodic=periodic, valid=valid)["t_junctions"] for sg in (s1, s2))
    s2 = s2.copy()
    s2[:, 4] = np.sign(s2[:, 4]) * (np.abs(s2[:, 4]) + 10 ** 6)
    a, b, x = _segment_crossings(np.concatenate([s1, s2]), W, periodic, t_tol=0.0)
    xr, xc = _point_pixels(x[:, 0], x[:, 1], (H, W), periodic)
    crossings = int(np.count_nonzero(((a < len(s1)) != (b < len(s1))) & valid[xr, xc]))
    assert crossings > 1000 and tees > 300
    assert 0.75 * crossings <= image["crossings"] <= 1.05 * crossings
    assert 0.6 * tees <= image["t_junctions"] <= 1.1 * tees
    assert image["junctions_other"] <= 0.1 * (crossings + tees)
