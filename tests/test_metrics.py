"""Pattern metrics on synthetic images whose answers are known by construction."""
from __future__ import annotations

import math

import numpy as np
import pytest
from _synth import brute_force_crossings

from skinviz.analysis.metrics import (
    cell_shape,
    closed_cells,
    pattern_metrics,
    skeleton_length,
    skeletonize,
    structure_orientation,
)


def _grid(H, W):
    i, j = np.mgrid[0:H, 0:W]
    return j + 0.5, H - i - 0.5  # texel centres (s, t), t up


def lines(H, W, angle_deg, spacing, width, offset=0.0):
    """Parallel lines along (cos a, sin a) in the (s, t) frame, centre to centre ``spacing``."""
    s, t = _grid(H, W)
    a = math.radians(angle_deg)
    d = -s * math.sin(a) + t * math.cos(a) - offset
    return np.abs((d + spacing / 2) % spacing - spacing / 2) < width / 2


def segment(H, W, p0, p1, width):
    s, t = _grid(H, W)
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    v = p1 - p0
    u = np.clip(((s - p0[0]) * v[0] + (t - p0[1]) * v[1]) / (v @ v), 0, 1)
    return (s - p0[0] - u * v[0]) ** 2 + (t - p0[1] - u * v[1]) ** 2 < (width / 2) ** 2


def const_field(H, W, angle_deg):
    a = math.radians(angle_deg)
    return np.tile([math.cos(a), math.sin(a)], (H, W, 1))


def height(mask, depth=0.25):
    return np.where(mask, 1.0 - depth, 1.0)


def rot(p, deg, c=(50.0, 50.0)):
    a = math.radians(deg)
    x, y = p[0] - c[0], p[1] - c[1]
    return (c[0] + x * math.cos(a) - y * math.sin(a), c[1] + x * math.sin(a) + y * math.cos(a))


JUNCTION_KEYS = ("endpoints", "t_junctions", "crossings", "junctions_other")


@pytest.mark.parametrize("angle", [0, 30, 45, 70, 135])
@pytest.mark.parametrize("spacing,width", [(12, 2.5), (20, 3.0)])
def test_parallel_lines_spacing_coverage_orientation(angle, spacing, width):
    H = W = 160
    m = lines(H, W, angle, spacing, width, offset=0.3)
    r = pattern_metrics(height(m), field1=const_field(H, W, angle), texel_size_mm=0.05)
    assert r["spacing_px"] == pytest.approx(spacing, rel=0.03)
    assert r["spacing_mm"] == pytest.approx(spacing * 0.05, rel=0.03)
    assert r["coverage"] == pytest.approx(m.mean())
    assert r["coverage"] == pytest.approx(width / spacing, abs=0.05)
    assert r["orientation_error_mean_deg"] < 1.5
    assert r["orientation_error_p90_deg"] < 3.0
    assert r["coherence_mean"] > 0.9
    # endless lines: no ends, junctions or closed cells
    assert [r[k] for k in JUNCTION_KEYS] == [0, 0, 0, 0]
    assert r["cells_count"] == 0 and math.isnan(r["diamond_fraction"])


def test_orientation_uses_t_up_convention():
    """A line rising to the right in (s, t) is falling in row order: the mirrored field is 60 deg off."""
    H = W = 120
    h = height(lines(H, W, 30, 12, 2.5))
    good = pattern_metrics(h, field1=const_field(H, W, 30))
    mirrored = pattern_metrics(h, field1=const_field(H, W, -30))
    assert good["orientation_error_mean_deg"] < 1.5
    assert mirrored["orientation_error_mean_deg"] == pytest.approx(60.0, abs=1.5)
    # the nearer of two fields counts; an axis-reversed vector is the same direction
    both = pattern_metrics(h, field1=const_field(H, W, 120), field2=const_field(H, W, 210))
    assert both["orientation_error_mean_deg"] < 1.5
    theta, _ = structure_orientation(h)
    assert np.degrees(np.median(theta[h < 1])) == pytest.approx(30.0, abs=1.0)


@pytest.mark.parametrize("width", [1.5, 3.0, 5.0])
@pytest.mark.parametrize("deg", [0, 17, 45])
def test_t_and_plus(width, deg):
    H = W = 100
    T = segment(H, W, rot((10, 60), deg), rot((90, 60), deg), width) | \
        segment(H, W, rot((50, 60), deg), rot((50, 15), deg), width)
    P = segment(H, W, rot((10, 50), deg), rot((90, 50), deg), width) | \
        segment(H, W, rot((50, 90), deg), rot((50, 10), deg), width)
    rt, rp = pattern_metrics(height(T)), pattern_metrics(height(P))
    assert [rt[k] for k in JUNCTION_KEYS] == [3, 1, 0, 0]
    assert [rp[k] for k in JUNCTION_KEYS] == [4, 0, 1, 0]


def _lattice_expectations(H, W, a1, a2, S, off1, off2, margin):
    """Intersections of the two line families strictly inside the image by ``margin``."""
    n1 = np.array([-math.sin(math.radians(a1)), math.cos(math.radians(a1))])
    n2 = np.array([-math.sin(math.radians(a2)), math.cos(math.radians(a2))])
    A = np.stack([n1, n2])
    count = 0
    for k1 in range(-60, 61):
        for k2 in range(-60, 61):
            s, t = np.linalg.solve(A, [off1 + k1 * S, off2 + k2 * S])
            if margin < s < W - margin and margin < t < H - margin:
                count += 1
    return count


@pytest.mark.parametrize("a1,a2,S", [(45, 135, 16), (30, 150, 20), (60, 120, 14), (20, 100, 24)])
def test_diamond_lattice(a1, a2, S):
    H = W = 256
    m1 = lines(H, W, a1, S, 2.0, offset=0.37)
    m2 = lines(H, W, a2, S, 2.0, offset=0.21)
    r = pattern_metrics(height(m1 | m2), field1=const_field(H, W, a1), field2=const_field(H, W, a2),
                        masks=(m1, m2), texel_size_mm=0.1)
    # every intersection well inside the image is a crossing; none near the border is missed or
    # doubled by more than the border band allows
    inner = _lattice_expectations(H, W, a1, a2, S, 0.37, 0.21, margin=12)
    outer = _lattice_expectations(H, W, a1, a2, S, 0.37, 0.21, margin=2)
    assert inner <= r["crossings"] <= outer
    assert r["t_junctions"] <= 0.03 * r["crossings"]
    assert r["endpoints"] == 0 and r["junctions_other"] == 0
    # one cell per lattice rhombus: area = S^2 / sin(angle between the families) minus the furrows
    sin_ab = abs(math.sin(math.radians(a2 - a1)))
    cell = (S - 2.0) ** 2 / sin_ab
    assert r["cell_area_median_px"] == pytest.approx(cell, rel=0.08)
    assert r["cells_count"] == pytest.approx(H * W * sin_ab / S ** 2, rel=0.35)
    # the density of the lattice, furrows shared out among the cells: one cell per rhombus
    assert r["cells_per_mm2"] == pytest.approx(sin_ab / (S ** 2 * 0.01), rel=0.05)
    assert r["cell_area_shared_mean_mm2"] == pytest.approx(S ** 2 / sin_ab * 0.01, rel=0.05)
    assert r["diamond_fraction"] >= 0.95
    # claim 3 per field: furrows of one direction never cross each other
    for k in (1, 2):
        assert r[f"crossings_{k}"] == 0 and r[f"t_junctions_{k}"] == 0
        assert r[f"spacing_px_{k}"] == pytest.approx(S, rel=0.03)
        assert r[f"orientation_error_mean_deg_{k}"] < 2.0
    assert r["orientation_error_mean_deg"] < 2.0


def test_per_field_t_junctions():
    """Field-1 furrows ending at each other give T's in field 1 only; crossings are between fields."""
    H = W = 120
    f1 = segment(H, W, (10, 60), (110, 60), 2) | segment(H, W, (60, 60), (60, 100), 2)
    f2 = segment(H, W, (30, 10), (30, 110), 2)
    r = pattern_metrics(height(f1 | f2), masks=(f1, f2))
    assert (r["t_junctions_1"], r["crossings_1"], r["endpoints_1"]) == (1, 0, 3)
    assert (r["t_junctions_2"], r["crossings_2"], r["endpoints_2"]) == (0, 0, 2)
    assert (r["t_junctions"], r["crossings"]) == (1, 1)


def test_cells_shapes():
    """Square cells are diamonds (quadrilaterals); hexagons and triangles are not."""
    H = W = 129
    grid = np.zeros((H, W), dtype=bool)
    grid[::16, :] = True
    grid[:, ::16] = True
    r = pattern_metrics(height(grid), border_px=0)
    assert r["cells_count"] == 64
    assert r["cell_area_median_px"] == 225
    assert r["diamond_fraction"] == 1.0
    # regular hexagon / pentagon / triangle polygons
    for k, (q_max, expect) in {6: (0.7, False), 5: (0.75, False), 4: (1.0, True)}.items():
        ang = np.linspace(0, 2 * np.pi, k, endpoint=False)
        poly = np.stack([np.cos(ang), np.sin(ang)], 1)
        _, q, t = cell_shape(poly)
        assert q <= q_max + 1e-9
        assert (q >= 0.85 and t <= 0.8) == expect
    _, q, t = cell_shape(np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]))
    assert t == pytest.approx(1.0)
    # a triangular cell drawn in an image
    tri = ~(segment(H, W, (20, 20), (110, 20), 2) | segment(H, W, (110, 20), (65, 100), 2)
            | segment(H, W, (65, 100), (20, 20), 2))
    r = pattern_metrics(height(~tri))
    assert r["cells_count"] == 1 and r["diamond_fraction"] == 0.0


def test_region_limits_cells_and_features():
    H = W = 100
    m = segment(H, W, (0, 50), (100, 50), 2)
    region = np.zeros((H, W), dtype=bool)
    region[10:90, 20:80] = True
    r = pattern_metrics(height(m), region=region)
    # the line ends at the region border: no endpoints counted, no closed cell (both halves open)
    assert r["endpoints"] == 0 and r["cells_count"] == 0
    assert r["coverage"] == pytest.approx(np.count_nonzero(m & region) / region.sum())
    box = np.zeros((H, W), dtype=bool)
    box[30:70, 30:70] = True
    box[32:68, 32:68] = False
    r = pattern_metrics(height(box))
    assert r["cells_count"] == 1 and r["cell_area_mean_px"] == 36 * 36


def test_empty_and_full_images():
    r = pattern_metrics(np.ones((40, 50)))
    assert r["coverage"] == 0.0
    assert [r[k] for k in JUNCTION_KEYS] == [0, 0, 0, 0]
    assert r["cells_count"] == 0
    assert math.isnan(r["spacing_px"]) and math.isnan(r["diamond_fraction"])
    assert math.isnan(r["orientation_error_mean_deg"])
    r = pattern_metrics(np.zeros((40, 50)), field1=np.zeros((40, 50, 2)))
    assert r["coverage"] == 1.0 and r["cells_count"] == 0
    assert all(isinstance(v, (int, float)) for v in r.values())


def test_thinning_keeps_thin_diagonals_and_length():
    H = W = 80
    m = lines(H, W, 45, 10, 1.5, offset=0.3)
    sk = skeletonize(m)
    assert np.all(sk <= m)
    # every line survives: as many skeleton pieces as lines
    from scipy import ndimage as ndi

    assert ndi.label(sk, structure=np.ones((3, 3)))[1] == ndi.label(m, structure=np.ones((3, 3)))[1]
    diag = np.eye(30, dtype=bool)
    assert skeleton_length(diag) == pytest.approx(29 * math.sqrt(2))
    assert skeleton_length(np.ones((1, 30), dtype=bool)) == 29


def test_closed_cells_min_size_and_open_cells():
    m = np.zeros((20, 20), dtype=bool)
    m[5, :] = m[:, 5] = m[8, :] = m[:, 8] = True  # a 2x2 cell (area 4) and open border cells
    labels, n = closed_cells(m, min_cell_px=4)
    assert n == 1 and np.count_nonzero(labels) == 4
    assert closed_cells(m, min_cell_px=5)[1] == 0


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match="expected \\(H, W\\)"):
        pattern_metrics(np.ones((3, 3, 3)))
    with pytest.raises(ValueError, match="field1 has shape"):
        pattern_metrics(np.ones((10, 10)), field1=np.ones((10, 10)))
    with pytest.raises(ValueError, match="threshold"):
        pattern_metrics(np.ones((10, 10)), threshold="median")


# ------------------------------------------------------------- rasterizer topology / claims ---

def _seg(ps, pt, qs, qt, sid, end):
    return [ps, pt, qs, qt, sid, end]


def test_segment_topology_counts_ts_crossings_and_ends():
    from skinviz.analysis.metrics import segment_topology

    segs = np.array([
        _seg(10, 50, 90, 50, 1, 3),        # furrow 1: a horizontal line, one half, free end at (90, 50)
        _seg(10, 50, 5, 50, -1, 3),        # its other half
        _seg(40, 20, 40, 50.4, 2, 1),      # furrow 2 ends on furrow 1 (a T: Q within the hit pixel)
        _seg(40, 20, 40, 12, -2, 2),       # ... its other half at the border
        _seg(70, 30, 70, 80, 3, 3),        # furrow 3 crosses furrow 1 (not possible by construction)
        _seg(70, 30, 70, 25, -3, 3),
    ], dtype=float)
    topo = segment_topology(segs, (100, 100))
    assert topo["t_junctions"] == 1 and topo["crossings"] == 1 and topo["self_crossings"] == 0
    assert topo["endpoints"] == 4 and topo["border_ends"] == 1 and topo["furrows"] == 3
    assert tuple(topo["crossing_rc"][0]) == (100 - 1 - 50, 70)
    # a valid region that leaves out the crossing does not count it
    valid = np.ones((100, 100), dtype=bool)
    valid[:, 60:] = False
    assert segment_topology(segs, (100, 100), valid=valid)["crossings"] == 0
    # a furrow whose halves cross (a loop) is a self-crossing
    loop = np.array([_seg(50, 50, 60, 50, 1, 0), _seg(60, 50, 60, 60, 1, 0), _seg(60, 60, 55, 40, 1, 3),
                     _seg(50, 50, 45, 50, -1, 3)], dtype=float)
    topo = segment_topology(loop, (100, 100))
    assert topo["crossings"] == 1 and topo["self_crossings"] == 1


def test_segment_topology_periodic_seam_and_touches():
    from skinviz.analysis.metrics import segment_topology

    # furrow 2 crosses furrow 1 across the seam of a 40-texel-wide periodic grid
    segs = np.array([_seg(35, 20, 45, 20, 1, 3), _seg(38, 10, 42, 30, 2, 3)], dtype=float)
    assert segment_topology(segs, (40, 40), periodic=True)["crossings"] == 1
    segs2 = segs.copy()
    segs2[1, [0, 2]] -= 40  # the same line one period to the left
    assert segment_topology(segs2, (40, 40), periodic=True)["crossings"] == 1
    # two furrows on adjacent columns for a while touch once; apart, they do not
    ids = np.zeros((40, 40), dtype=np.int32)
    ids[5:35, 10] = 1
    ids[5:35, 20] = 2
    ids[15:25, 19] = 2
    ids[15:25, 11] = 3
    segs3 = np.array([_seg(10.5, 5, 10.5, 35, 1, 3), _seg(20.5, 5, 20.5, 35, 2, 3), _seg(11.5, 15, 11.5, 25, 3, 3)])
    assert segment_topology(segs3, (40, 40), ids=ids)["touches"] == 1


@pytest.mark.parametrize("periodic", [False, True])
def test_segment_crossings_match_brute_force_with_a_few_long_segments(periodic):
    """The pair search takes the common length, then each longer segment's own reach: the same
    crossings as testing every pair, with many short segments and a few long ones."""
    from skinviz.analysis.metrics.topology import _segment_crossings

    rng = np.random.default_rng(3)
    W = 60
    n = 3000
    P = rng.uniform(0, W, (n, 2))
    Q = P + rng.normal(0, 0.5, (n, 2))
    Q[:2] = P[:2] + np.array([[24.0, 9.0], [-7.0, 26.0]])   # two long ones
    segs = np.column_stack([P, Q, np.arange(n), np.zeros(n)])
    a, b, _ = _segment_crossings(segs, W, periodic, t_tol=0.0)
    got = {tuple(sorted(p)) for p in zip(a.tolist(), b.tolist())}
    want = brute_force_crossings(segs, W, periodic)
    assert len(want) > 50 and any(i < 2 for i, _ in want)
    assert got == want


def _meeting_mesh():
    from _synth import grid_mesh

    return grid_mesh(96, 96, d1=(1.0, 0.25), d2=(-0.3, 1.0), n=3, texel_size=0.1)


def test_generated_pattern_has_t_junctions_and_no_same_field_crossings():
    from skinviz.analysis.metrics import measure_furrows, segment_capacity, thesis_claims
    from skinviz.params import FurrowParams
    from skinviz.wrinkles.furrows import rasterize_furrows

    tex = _meeting_mesh()
    params = FurrowParams(angle0=1.0, angle1=0.0, seed=5)
    res = rasterize_furrows(tex, params, keep_fields=True, record_segments=segment_capacity(96, 96))
    assert res.stats["fields"]["1"]["end_furrow"] > 0
    m = measure_furrows(tex, res)
    assert m["topology_exact"] == 1
    for k in (1, 2):
        assert m[f"crossings_{k}"] == 0 and m[f"self_crossings_{k}"] == 0
        assert m[f"t_junctions_{k}"] > 0
        assert m[f"t_junctions_{k}"] <= res.stats["fields"][str(k)]["end_furrow"]
        assert m[f"touches_{k}"] >= 0
    assert thesis_claims(m)["t_junctions"]["holds"] is True
    # truncated segment records: the counts fall back to skeletons of the per-field masks
    part = rasterize_furrows(tex, params, keep_fields=True, record_segments=10)
    m2 = measure_furrows(tex, part)
    assert m2["topology_exact"] == 0 and "self_crossings_1" not in m2
    assert m2["orientation_error_p90_deg_1"] == m["orientation_error_p90_deg_1"]


def _claim_dict(**kw):
    base = {"orientation_error_p90_deg_1": 10.0, "orientation_error_p90_deg_2": 12.0,
            "orientation_error_mean_deg_1": 5.0, "orientation_error_mean_deg_2": 6.0,
            "orientation_error_p90_deg": 30.0, "orientation_error_mean_deg": 20.0,
            "diamond_fraction": 0.6, "cells_count": 100, "t_junctions_1": 50, "t_junctions_2": 40,
            "crossings_1": 0, "crossings_2": 1, "topology_exact": 1}
    base.update(kw)
    return base


def test_thesis_claims_on_synthetic_metrics():
    import json

    from skinviz.analysis.metrics import format_claims, thesis_claims

    c = thesis_claims(_claim_dict())
    assert c["all"] is True
    assert c["orientation"]["p90_deg"] == 12.0 and c["orientation"]["source"] == "per field"
    assert c["t_junctions"]["t_junctions"] == 90 and c["t_junctions"]["crossings"] == 1
    assert c["t_junctions"]["t_per_crossing"] == 90 and c["t_junctions"]["exact"] is True
    json.dumps(c, allow_nan=False)
    text = format_claims(c)
    assert text.count("HOLDS") == 3 and "12.0 deg" in text
    # each claim fails on its own
    assert thesis_claims(_claim_dict(orientation_error_p90_deg_2=16.0))["orientation"]["holds"] is False
    assert thesis_claims(_claim_dict(diamond_fraction=0.5))["diamonds"]["holds"] is False
    bad = thesis_claims(_claim_dict(crossings_1=8, crossings_2=2, self_crossings_1=3, self_crossings_2=0))
    assert bad["t_junctions"]["holds"] is False and bad["all"] is False
    assert bad["t_junctions"]["self_crossings"] == 3 and "3 of the crossings" in bad["t_junctions"]["text"]
    assert thesis_claims(_claim_dict(t_junctions_1=0, t_junctions_2=0, crossings_2=0))["t_junctions"]["holds"] is False
    # thresholds are parameters
    assert thesis_claims(_claim_dict(diamond_fraction=0.45), min_diamond_fraction=0.4)["diamonds"]["holds"] is True
    # without per-field values: the merged orientation, and claim 3 unknown
    merged = {k: v for k, v in _claim_dict().items() if k[-2:] not in ("_1", "_2")}
    c = thesis_claims(merged)
    assert c["orientation"]["source"] == "merged image" and c["orientation"]["holds"] is False
    assert c["t_junctions"]["holds"] is None and c["all"] is False
    c = thesis_claims({"diamond_fraction": math.nan, "cells_count": 0})
    assert c["diamonds"]["holds"] is None and c["orientation"]["holds"] is None
    assert "UNKNOWN" in format_claims(c)


def test_cli_metrics_of_a_part(capsys):
    import json

    from skinviz.cli.sweep import main

    assert main(["metrics", "hand", "--resolution", "128", "--set", "scale=1.5", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["topology_exact"] == 1 and res["crossings_1"] == 0 and res["crossings_2"] == 0
    assert res["t_junctions_1"] + res["t_junctions_2"] > 0
    assert res["claims"]["t_junctions"]["holds"] is True and res["claims"]["t_junctions"]["exact"] is True
    assert main(["metrics", "hand", "--resolution", "128", "--claims"]) == 0
    out = capsys.readouterr().out
    assert "(3) same-field intersections are T-junctions: HOLDS" in out and "coverage" not in out
    assert main(["metrics", "hand", "--set", "nonsense=1"]) == 2
    assert main(["metrics", "no-such-part"]) == 2
    assert main(["metrics", "h.png", "--set", "scale=2"]) == 2
    assert "apply to a generated target" in capsys.readouterr().err
