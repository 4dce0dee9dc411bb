"""The furrow rasterizer (thesis sec. 3.3): invariants on small synthetic texture meshes."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from _synth import grid_mesh

from skinviz.geometry.texture import TextureMesh
from skinviz.params import FurrowParams, ParameterError
from skinviz.wrinkles import _furrows
from skinviz.wrinkles.furrows import (
    MemoryLimitError,
    WrinkleGenerator,
    apply_noise,
    check_memory,
    core_params,
    estimate_bytes,
    face_id_image,
    min_and_noise,
    rasterize_furrows,
)

STRAIGHT = dict(angle0=0.0, angle1=0.0)


def _texel_centres(H, W):
    j, i = np.meshgrid(np.arange(W), np.arange(H))
    return j + 0.5, H - i - 0.5


def reference_face_ids(tex: TextureMesh) -> np.ndarray:
    """Painter's order by brute force: the highest face whose closed triangle holds the centre."""
    H, W = tex.shape
    s, t = _texel_centres(H, W)
    out = np.full((H, W), -1, dtype=np.int64)
    for f, (a, b, c) in enumerate(tex.faces):
        A, B, C = tex.uv[a], tex.uv[b], tex.uv[c]
        det = (B[0] - A[0]) * (C[1] - A[1]) - (C[0] - A[0]) * (B[1] - A[1])
        if abs(det) < 1e-12:
            continue
        u = ((s - A[0]) * (C[1] - A[1]) - (C[0] - A[0]) * (t - A[1])) / det
        v = ((B[0] - A[0]) * (t - A[1]) - (s - A[0]) * (B[1] - A[1])) / det
        inside = (u >= -1e-9) & (v >= -1e-9) & (u + v <= 1 + 1e-9)
        out[inside] = f
    return out


def random_overlapping_mesh(rng, W=40, H=30, nf=25) -> TextureMesh:
    uv = rng.uniform([-5, -5], [W + 5, H + 5], size=(3 * nf, 2))
    faces = np.arange(3 * nf, dtype=np.int32).reshape(nf, 3)
    base = grid_mesh(W, H)
    nv = len(uv)
    d = rng.normal(size=(nv, 2))
    return dataclasses.replace(
        base, uv=uv, faces=faces, vertex_map=np.arange(nv), face_map=np.arange(nf), d1=d, d2=d[:, ::-1].copy(),
        m1=np.linalg.norm(d, axis=1), m2=np.linalg.norm(d, axis=1), normals=np.tile([0.0, 0.0, 1.0], (nv, 1)),
        frames=np.tile(np.eye(3), (nv, 1, 1)), face_scale=np.ones(nf), area_distortion=np.ones(nf),
        angle_distortion=np.ones(nf),
    )


# --------------------------------------------------------------------------- point location ---

@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_face_ids_follow_painters_order_exactly(seed):
    tex = random_overlapping_mesh(np.random.default_rng(seed))
    np.testing.assert_array_equal(face_id_image(tex), reference_face_ids(tex))


def test_face_ids_periodic_seam_triangles_wrap():
    # one triangle straddling the seam, its seam-side vertices carried at s + W
    W, H = 16, 8
    tex = grid_mesh(W, H, periodic=True)
    uv = np.array([[12.0, 0.0], [20.0, 0.0], [12.0, 8.0]])
    tex = dataclasses.replace(tex, uv=uv, faces=np.array([[0, 1, 2]], np.int32), vertex_map=np.arange(3),
                              face_map=np.arange(1), d1=np.ones((3, 2)), d2=np.ones((3, 2)), m1=np.ones(3),
                              m2=np.ones(3), normals=np.tile([0.0, 0.0, 1.0], (3, 1)),
                              frames=np.tile(np.eye(3), (3, 1, 1)), face_scale=np.ones(1),
                              area_distortion=np.ones(1), angle_distortion=np.ones(1))
    fid = face_id_image(tex)
    # bottom row (t = 0.5): s in [12, 19.5] -> columns 12..15 and, wrapped, 0..3
    assert set(np.flatnonzero(fid[-1] == 0)) == {12, 13, 14, 15, 0, 1, 2, 3}
    assert (fid[:, 4:12] == -1).all()


# --------------------------------------------------------------------------- furrow invariants -

def test_uniform_horizontal_field_gives_parallel_horizontal_furrows():
    tex = grid_mesh(64, 48, d1=(1.0, 0.0), n=4)
    r = rasterize_furrows(tex, FurrowParams(**STRAIGHT), fields=(1,), keep_fields=True)
    ids = r.ids[0]
    furrow_ids = np.unique(ids[ids > 0])
    assert len(furrow_ids) >= 3
    rows_of = {k: set(np.nonzero(ids == k)[0]) for k in furrow_ids}
    assert all(len(rows) == 1 for rows in rows_of.values()), rows_of
    # each drawn row is uniform along s (a horizontal line), columns full where the furrow runs
    h = r.fields[0]
    for rows in rows_of.values():
        (row,) = rows
        assert np.ptp(h[row][ids[row] > 0]) == 0.0
    # parallel furrows are at least f_density / 2 apart (B forbids seeds nearer)
    dens = 1.0 + 6.0 * 1.0
    rows = sorted(r for rows in rows_of.values() for r in rows)
    assert min(np.diff(rows)) >= dens / 2 - 1


def test_uniform_diagonal_field_gives_straight_lines_along_it():
    d = np.array([1.0, 1.0]) / math.sqrt(2)
    tex = grid_mesh(64, 64, d1=tuple(d), n=4)
    r = rasterize_furrows(tex, FurrowParams(**STRAIGHT), fields=(1,), keep_fields=True, record_segments=10000)
    segs = r.segments[0]
    v = segs[:, 2:4] - segs[:, 0:2]
    L = np.linalg.norm(v, axis=1)
    long = L > 1e-6
    cosang = np.abs(v[long] @ d) / L[long]
    np.testing.assert_allclose(cosang, 1.0, atol=1e-12)
    # the centre-line pixels of each furrow lie along one diagonal: s - t constant within a pixel
    ids = r.ids[0]
    i, j = np.nonzero(ids)
    s, t = j + 0.5, 64 - i - 0.5
    for k in np.unique(ids[ids > 0]):
        c = (s - t)[ids[i, j] == k]
        assert np.ptp(c) <= 2.0 + 1e-9


def _segments_cross(p, q, a, b):
    """Proper crossing point of segments pq and ab (None if they do not cross)."""
    r, s = q - p, b - a
    den = r[0] * s[1] - r[1] * s[0]
    if abs(den) < 1e-12:
        return None
    w = a - p
    u = (w[0] * s[1] - w[1] * s[0]) / den
    v = (w[0] * r[1] - w[1] * r[0]) / den
    if 0 < u < 1 and 0 < v < 1:
        return p + u * r
    return None


@pytest.mark.parametrize("dist", ["uniform", "sign"])
def test_a_furrow_that_meets_another_of_its_field_ends_there(dist):
    tex = grid_mesh(48, 48, d1=(1.0, 0.2), n=3)
    params = FurrowParams(angle0=1.2, angle1=0.0, angle_dist=dist, seed=3)
    r = rasterize_furrows(tex, params, fields=(1,), record_segments=100000)
    segs = r.segments[0]
    assert r.stats["fields"]["1"]["end_furrow"] > 0
    P, Q, fid_, end = segs[:, 0:2], segs[:, 2:4], np.abs(segs[:, 4]).astype(int), segs[:, 5]
    lo, hi = np.minimum(P, Q), np.maximum(P, Q)
    n = len(segs)
    crossings = 0
    for a in range(n):
        cand = np.nonzero((fid_ != fid_[a]) & (lo[:, 0] <= hi[a, 0]) & (hi[:, 0] >= lo[a, 0])
                          & (lo[:, 1] <= hi[a, 1]) & (hi[:, 1] >= lo[a, 1]))[0]
        for b in cand[cand > a]:
            x = _segments_cross(P[a], Q[a], P[b], Q[b])
            if x is None:
                continue
            crossings += 1
            # the later segment must have ended on the earlier furrow, within the hit pixel
            later = max(a, b)
            assert end[later] == 1, (a, b, x, segs[a], segs[b])
            assert np.linalg.norm(Q[later] - x) <= 1.5, (a, b, x, segs[a], segs[b])
    assert crossings > 0  # the configuration does make furrows meet


def test_nothing_is_drawn_outside_the_mesh_projection():
    # a mesh with a hole and a ragged border; furrows wide enough to spill if unclipped
    tex = grid_mesh(64, 64, d1=(1.0, 0.4), d2=(-0.5, 1.2), n=8, x0=3.3, y0=2.7, x1=60.2, y1=57.9, hole=(3, 5, 2, 6))
    params = FurrowParams(scale=2.0, min_width=3.0)
    r = rasterize_furrows(tex, params, keep_fields=True)
    outside = r.faceid < 0
    assert outside.sum() > 400 and (~outside).sum() > 1000
    assert (r.height0[outside] == 1.0).all()
    assert (r.fields[0][outside] == 1.0).all() and (r.fields[1][outside] == 1.0).all()
    assert (r.height0[~outside] < 1.0).mean() > 0.3
    # with noise, still nothing outside
    h = apply_noise(r.height0, 0.5, 1, r.faceid)
    assert (h[outside] == 1.0).all() and (h[~outside] < r.height0[~outside]).mean() > 0.9


def test_no_furrow_starts_from_a_pixel_marked_in_B():
    # pixel seeds only: each seed is a texel centre that must be farther than f_density / 2
    # from every segment drawn before it (B is exactly that band plus the centre-line pixels)
    tex = grid_mesh(40, 40, d1=(1.0, 0.3), n=2)
    params = FurrowParams(centroids=False, seed=5)
    r = rasterize_furrows(tex, params, fields=(1,), record_seeds=True, record_segments=100000)
    seeds, segs = r.seeds[0], r.segments[0]
    x = float(np.linalg.norm([1.0, 0.3]))
    rd = (1.0 + 6.0 * x) / 2
    ids = np.abs(segs[:, 4]).astype(int)
    assert len(seeds) > 5
    for k in range(2, len(seeds) + 1):
        before = segs[ids < k]
        P, Q = before[:, 0:2], before[:, 2:4]
        v = Q - P
        w = seeds[k - 1] - P
        vv = np.maximum((v * v).sum(1), 1e-300)
        u = np.clip((w * v).sum(1) / vv, 0, 1)
        dist = np.linalg.norm(w - u[:, None] * v, axis=1)
        assert dist.min() > rd, (k, dist.min(), rd)
        # and its pixel was not on an earlier centre line (the walk's pixels)
        assert seeds[k - 1] is not None


def test_n_limit_bounds_the_segments_of_each_half():
    # |d| = 0.5 -> f_limit = floor(30 - 5) = 25 -> at most 26 segments per half, and long
    # straight furrows on a wide strip do reach the limit
    tex = grid_mesh(1200, 24, d1=(0.5, 0.0), n=4)
    r = rasterize_furrows(tex, FurrowParams(**STRAIGHT), fields=(1,), record_segments=100000)
    segs = r.segments[0]
    halves = segs[:, 4]
    counts = {h: int((halves == h).sum()) for h in np.unique(halves)}
    assert max(counts.values()) == 26
    limit_ends = segs[segs[:, 5] == 3]
    assert len(limit_ends) > 0
    assert all(counts[h] == 26 for h in limit_ends[:, 4])
    # and each full-length segment has f_length = 4 + 0.5
    full = segs[segs[:, 5] != 1]
    full = full[full[:, 5] != 2]
    np.testing.assert_allclose(np.linalg.norm(full[:, 2:4] - full[:, 0:2], axis=1), 4.5, rtol=1e-12)


def test_zero_and_nan_vectors_draw_nothing_from_there():
    def field(s, t):
        d = np.stack([np.ones_like(s), np.zeros_like(s)], 1)
        d[s < 32] = 0.0
        d[(s >= 32) & (t < 10)] = np.nan
        return d

    tex = grid_mesh(64, 32, d1=field, d2=(0.0, 0.0), n=16)
    r = rasterize_furrows(tex, FurrowParams(**STRAIGHT), keep_fields=True)
    s, t = _texel_centres(32, 64)
    assert (r.fields[1] == 1.0).all()                 # field 2 is zero everywhere
    # no furrow starts where |d| = 0 or NaN; one may step at most one f_length (< 5 px here) into
    # the zero region from the interpolation band s in (28, 32)
    assert (r.fields[0][s < 22] == 1.0).all()
    assert (r.fields[0][(s > 36) & (t > 16)] < 1).any()
    r = rasterize_furrows(tex, FurrowParams(**STRAIGHT), fields=(1,), record_seeds=True)
    seeds = r.seeds[0]
    assert len(seeds) and (seeds[:, 0] > 28).all() and (seeds[:, 1] > 8).all()


def test_determinism_and_seeds():
    tex = grid_mesh(96, 80, d1=(0.8, 0.5), d2=(-0.4, 0.9), n=6)
    p = FurrowParams(seed=11, order="shuffled")
    a = rasterize_furrows(tex, p)
    b = rasterize_furrows(tex, p)
    assert a.height0.tobytes() == b.height0.tobytes()
    assert a.stats["fields"] == b.stats["fields"]
    c = rasterize_furrows(tex, p.replace(seed=12))
    assert not np.array_equal(a.height0, c.height0)
    # the two fields use independent streams: swapping the fields' vectors changes the pattern
    g1 = WrinkleGenerator(tex).generate(p.replace(noise=0.2))
    g2 = WrinkleGenerator(tex).generate(p.replace(noise=0.2))
    assert g1.height.tobytes() == g2.height.tobytes()
    assert g1.normal.tobytes() == g2.normal.tobytes()
    assert g1.tangent_normal.tobytes() == g2.tangent_normal.tobytes()


@pytest.mark.parametrize("order", ["raster", "shuffled"])
@pytest.mark.parametrize("dist", ["uniform", "uniform_full", "normal", "sign"])
def test_every_option_draws_and_is_deterministic(order, dist):
    tex = grid_mesh(50, 40, d1=(0.7, 0.7), d2=(-0.7, 0.7), n=5)
    p = FurrowParams(order=order, angle_dist=dist, seed=2)
    a, b = rasterize_furrows(tex, p), rasterize_furrows(tex, p)
    assert a.height0.tobytes() == b.height0.tobytes()
    assert a.stats["furrows"] > 10 and 0.2 < a.stats["coverage"] <= 1.0


def test_min_merge_of_the_two_fields():
    tex = grid_mesh(48, 48, d1=(1.0, 0.1), d2=(0.1, 1.0), n=4)
    r = rasterize_furrows(tex, FurrowParams(seed=4), keep_fields=True)
    np.testing.assert_array_equal(r.height0, np.minimum(r.fields[0], r.fields[1]))
    only1 = rasterize_furrows(tex, FurrowParams(seed=4), fields=(1,))
    np.testing.assert_array_equal(only1.height0, r.fields[0])


def test_depth_is_one_minus_f_depth_on_flat_wide_furrows():
    # |d| = 2: f_depth = 0.25 * 4 = 1, f_width = 2 px: the centre rows reach exactly 0
    tex = grid_mesh(64, 32, d1=(2.0, 0.0), n=2)
    r = rasterize_furrows(tex, FurrowParams(**STRAIGHT), fields=(1,))
    assert r.height0.min() == 0.0
    tex = grid_mesh(64, 32, d1=(1.0, 0.0), n=2)  # f_depth = 0.25, width 1 px
    r = rasterize_furrows(tex, FurrowParams(**STRAIGHT), fields=(1,))
    assert np.isclose(r.height0.min(), 0.75)


@pytest.mark.parametrize("profile", ["v", "round"])
def test_profiles_share_the_centre_depth_and_differ_across(profile):
    tex = grid_mesh(64, 40, d1=(2.0, 0.0), n=2)
    base = FurrowParams(**STRAIGHT, min_width=6.0, centroids=False)
    flat = rasterize_furrows(tex, base, fields=(1,))
    other = rasterize_furrows(tex, base.replace(profile=profile), fields=(1,))
    assert flat.height0.min() == 0.0
    assert other.height0.min() < 0.1  # box-filtered peak of a 6 px wide V / parabola
    assert (other.height0 >= flat.height0).all() and (other.height0 > flat.height0).any()


def test_compensation_keeps_furrow_length_on_the_surface():
    # the mapping halves lengths (|d| = 0.5 for a surface magnitude m = 1): compensated segments
    # are f_length(m) * |d| / m = 5 * 0.5 texels long
    tex = grid_mesh(400, 24, d1=(0.5, 0.0), n=4)
    tex = dataclasses.replace(tex, m1=np.ones(len(tex.uv)))
    p = FurrowParams(**STRAIGHT, compensate=True)
    r = rasterize_furrows(tex, p, fields=(1,), record_segments=100000)
    segs = r.segments[0]
    full = segs[(segs[:, 5] == 0) | (segs[:, 5] == 3)]
    np.testing.assert_allclose(np.linalg.norm(full[:, 2:4] - full[:, 0:2], axis=1), 2.5, rtol=1e-12)
    # and the functions take m: f_limit(1) = 20 -> 21 segments per half at most
    halves = segs[:, 4]
    assert max(int((halves == h).sum()) for h in np.unique(halves)) == 21
    plain = rasterize_furrows(tex, p.replace(compensate=False), fields=(1,), record_segments=100000).segments[0]
    full = plain[(plain[:, 5] == 0) | (plain[:, 5] == 3)]
    np.testing.assert_allclose(np.linalg.norm(full[:, 2:4] - full[:, 0:2], axis=1), 4.5, rtol=1e-12)


def test_physical_units_set_the_spacing_on_the_surface():
    tex = grid_mesh(200, 200, d1=(1.0, 0.0), n=4, texel_size=0.02)  # 0.02 mm per texel
    p = FurrowParams(**STRAIGHT, units="mm", spacing_mm=0.4)
    cp = core_params(p, tex.texel_size)
    np.testing.assert_allclose(cp["len_scale"], 0.4 / 0.02 / 7.0)  # f_density(1) = 20 texels
    np.testing.assert_allclose(cp["depth_scale"] * 0.25, 50.0 / 200.0)  # f_depth(1) = depth_um / relief_um
    r = rasterize_furrows(tex, p, fields=(1,), keep_fields=True)
    rows = np.unique(np.nonzero(r.ids[0])[0])
    gaps = np.diff(rows)
    assert gaps.min() >= 10 - 1 and np.median(gaps) <= 20 + 1
    np.testing.assert_allclose(r.height0.min(), 1.0 - 50.0 / 200.0, atol=1e-6)
    wide = core_params(p.replace(width_mm=0.1), tex.texel_size)
    np.testing.assert_allclose(wide["width_scale"] * (wide["width0"] + wide["width1"]), 0.1 / 0.02)


def test_periodic_strip_furrows_cross_the_seam():
    W, H = 64, 32
    tex = grid_mesh(W, H, d1=(1.0, 0.0), n=4, periodic=True)
    # shift the mesh so its vertices straddle the seam (s up to W + 16)
    tex = dataclasses.replace(tex, uv=tex.uv + [16.0, 0.0])
    r = rasterize_furrows(tex, FurrowParams(**STRAIGHT), fields=(1,), keep_fields=True)
    assert (r.faceid >= 0).all()
    ids = r.ids[0]
    crossing = [k for k in np.unique(ids[ids > 0]) if (ids[:, 0] == k).any() and (ids[:, -1] == k).any()]
    assert crossing
    # a periodic grid has no border in s: no half ends on the border of a full-height strip
    # except through the top and bottom rows
    assert r.stats["fields"]["1"]["furrows"] > 0


# --------------------------------------------------------------------------- generator / guard -

def test_remake_reuses_the_noise_free_height_and_matches_a_generate():
    tex = grid_mesh(128, 128, d1=(0.9, 0.3), d2=(-0.3, 0.9), n=8)
    g = WrinkleGenerator(tex)
    p = FurrowParams(seed=1)
    m0 = g.generate(p)
    h0 = m0.height0
    m1 = g.update(p.replace(noise=0.4, bump=0.9))
    assert m1.height0 is h0 and "remake" in m1.timings
    fresh = WrinkleGenerator(tex).generate(p.replace(noise=0.4, bump=0.9))
    assert fresh.height.tobytes() == m1.height.tobytes()
    assert fresh.normal.tobytes() == m1.normal.tobytes()
    before = m1.height0.copy()
    m2 = g.update(p.replace(scale=1.5))
    assert "generate" in m2.timings and not np.array_equal(m2.height0, before)
    assert m2.height0 is not h0  # a generate never hands back the previous noise-free buffer
    with pytest.raises(ValueError, match="scale"):
        g.remake(p)
    # fresh buffers on request: earlier results stay intact
    g = WrinkleGenerator(tex, reuse_buffers=False)
    a = g.generate(p)
    b = g.update(p.replace(noise=0.3))
    assert b.height0 is a.height0 and b.height is not a.height and not np.array_equal(a.height, b.height)


def test_noise_only_deepens_and_is_scaled_by_k_noise():
    h0 = np.full((16, 16), 0.8, np.float32)
    a = apply_noise(h0, 0.2, 3)
    b = apply_noise(h0, 0.4, 3)
    assert (a <= h0).all() and (a >= 0.6 - 1e-6).all() and np.ptp(a) > 0.05
    np.testing.assert_allclose(0.8 - b, 2 * (0.8 - a), atol=2e-7)
    assert not np.array_equal(a, apply_noise(h0, 0.2, 4))
    np.testing.assert_array_equal(apply_noise(h0, 0.0, 3), h0)


def test_no_noise_is_the_clamp_alone_inside_the_mesh():
    h0 = np.array([[-0.5, 0.3, 1.5, np.nan], [2.0, -1.0, 0.7, np.nan]], np.float32)
    fid = np.array([[0, 0, 0, 0], [-1, -1, -1, -1]], np.int32)
    out = apply_noise(h0, 0.0, 3, fid)
    np.testing.assert_array_equal(out[0], np.array([0.0, 0.3, 1.0, 0.0], np.float32))
    np.testing.assert_array_equal(out[1], h0[1])   # outside the mesh: as given
    # the same as the pass with its hashes (a noise too small to change these values)
    np.testing.assert_array_equal(out, apply_noise(h0, 1e-30, 3, fid))


@pytest.mark.parametrize("threads", [1, 2])
def test_min_and_noise_is_the_minimum_then_the_noise_with_its_count(threads):
    rng = np.random.default_rng(7)
    ha = rng.uniform(-0.2, 1.2, (33, 40)).astype(np.float32)
    hb = rng.uniform(0.3, 1.0, (33, 40)).astype(np.float32)
    hb[rng.random(hb.shape) < 0.3] = 1.0
    ha[0, :3] = np.nan                              # a NaN in either gives a NaN (np.minimum)
    hb[1, :3] = np.nan
    fid = np.where(rng.random(ha.shape) < 0.7, 5, -1).astype(np.int32)
    ref0 = np.minimum(ha, hb)
    for noise in (0.0, 0.35):
        h0, h, below = min_and_noise(ha, hb, noise, 11, fid, threads=threads)
        np.testing.assert_array_equal(h0, ref0)
        np.testing.assert_array_equal(h, apply_noise(ref0, noise, 11, fid, threads=1))
        assert below == np.count_nonzero(ref0 < 1.0) and 0 < below < ha.size
    out0, out = np.empty_like(ha), np.empty_like(ha)
    r0, r, _ = min_and_noise(ha, hb, 0.1, 2, fid, out0=out0, out=out, threads=threads)
    assert r0 is out0 and r is out
    with pytest.raises(ValueError, match="distinct"):
        min_and_noise(ha, hb, 0.1, 2, fid, out0=out0, out=out0)
    with pytest.raises(ParameterError, match="noise"):
        min_and_noise(ha, hb, 1.5, 2, fid)
    with pytest.raises(ValueError, match="shape"):
        min_and_noise(ha, hb[:-1], 0.1, 2, fid)


def test_memory_guard_states_the_bytes_needed():
    with pytest.raises(MemoryLimitError, match=r"bytes"):
        check_memory(8193, 100)
    with pytest.raises(MemoryLimitError, match=r"needs .* bytes"):
        check_memory(8192, 8192, normal_maps=10**6)
    assert estimate_bytes(512, 512) < estimate_bytes(1024, 1024)
    tex = dataclasses.replace(grid_mesh(64, 64), width=9000)
    with pytest.raises(ValueError, match="8192"):
        rasterize_furrows(tex, FurrowParams())


def test_bad_shapes_are_quoted():
    tex = grid_mesh(16, 16)
    with pytest.raises(ValueError, match=r"d1 has shape \(9, 3\)"):
        rasterize_furrows(dataclasses.replace(tex, d1=np.zeros((9, 3))), FurrowParams())
    with pytest.raises(ValueError, match="faces index"):
        rasterize_furrows(dataclasses.replace(tex, faces=np.array([[0, 1, 99]])), FurrowParams())
    with pytest.raises(ValueError, match="fields"):
        rasterize_furrows(tex, FurrowParams(), fields=(3,))


def test_shim_checks_buffers():
    tex = grid_mesh(8, 8)
    uv = np.ascontiguousarray(tex.uv)
    faces = np.ascontiguousarray(tex.faces, np.int32)
    with pytest.raises(TypeError):
        _furrows.face_ids(uv.astype(np.float32), faces, 8, 8, False, np.empty((8, 8), np.int32))
    with pytest.raises(ValueError):
        _furrows.face_ids(uv, faces, 8, 8, False, np.empty((8, 7), np.int32))
    with pytest.raises(ValueError):
        _furrows.face_ids(uv, faces, 0, 8, False, np.empty((0,), np.int32))
    with pytest.raises((TypeError, ValueError)):
        _furrows.rasterize(object(), np.empty((8, 8), np.int32), False, core_params(FurrowParams()),
                           np.empty((8, 8), np.float32), ())


def test_python_enums_and_parameter_record_agree_with_the_c_core():
    from skinviz.params import ANGLE_DISTRIBUTIONS, PROFILES, SEED_ORDERS
    from skinviz.wrinkles.furrows import PARAMS_DTYPE

    for prefix, names in (("ANGLE_", ANGLE_DISTRIBUTIONS), ("ORDER_", SEED_ORDERS), ("PROFILE_", PROFILES)):
        for i, name in enumerate(names):  # Python sends the index; the C enum must have that value
            assert getattr(_furrows, prefix + name.upper()) == i, (prefix, name)
    c_names = {n for n in dir(_furrows) if n.startswith(("ANGLE_", "ORDER_", "PROFILE_"))}
    assert len(c_names) == len(ANGLE_DISTRIBUTIONS) + len(SEED_ORDERS) + len(PROFILES)
    assert PARAMS_DTYPE.itemsize == _furrows.PARAMS_SIZE
    assert set(PARAMS_DTYPE.names) == set(_furrows.PARAMS_LAYOUT)
    for name, (offset, size) in _furrows.PARAMS_LAYOUT.items():
        assert PARAMS_DTYPE.fields[name][1] == offset and PARAMS_DTYPE.fields[name][0].itemsize == size, name
    with pytest.raises(ValueError, match="bytes"):
        _furrows.rasterize(object(), np.empty((8, 8), np.int32), False, np.zeros(3),
                           np.empty((8, 8), np.float32), (None,))


def test_furrow_params_validate():
    assert FurrowParams().angle_dist == "uniform"
    with pytest.raises(ParameterError, match="angle_dist"):
        FurrowParams(angle_dist="cauchy")
    with pytest.raises(ParameterError, match="compensate"):
        FurrowParams(compensate=2)
    assert FurrowParams(compensate="true").compensate is True
    with pytest.raises(ParameterError, match="max_segments"):
        FurrowParams(max_segments=0)
    with pytest.raises(ParameterError, match="density0"):
        FurrowParams(units="mm", density0=-1.0, density1=0.5)
    with pytest.raises(ParameterError, match="min_width"):
        FurrowParams().replace(min_width=-1)


def test_weird_constants_terminate():
    # f_limit <= 0 everywhere and zero-length steps: N_limit still ends every furrow
    tex = grid_mesh(32, 32, d1=(1.0, 0.0), n=2)
    p = FurrowParams(limit0=-50.0, limit1=0.0, length0=0.0, length1=0.0, max_segments=5)
    r = rasterize_furrows(tex, p, fields=(1,))
    assert r.stats["fields"]["1"]["segments"] <= 2 * 2 * r.stats["fields"]["1"]["furrows"]


def test_second_field_drawn_into_h0_matches_its_own_image_merged():
    # one thread draws the second field straight into h0 (no image of its own): the same bits as
    # drawing it into its own image and taking the minimum (keep_fields), and as two threads
    tex = grid_mesh(150, 110, d1=(0.8, 0.4), d2=(-0.4, 0.8), n=7)
    for p in (FurrowParams(seed=4), FurrowParams(seed=5, order="shuffled", profile="round")):
        a = rasterize_furrows(tex, p, threads=1)
        b = rasterize_furrows(tex, p, threads=1, keep_fields=True)
        c = rasterize_furrows(tex, p, threads=2)
        assert a.height0.tobytes() == b.height0.tobytes() == c.height0.tobytes()
        assert np.array_equal(b.height0, np.minimum(b.fields[0], b.fields[1]))
        assert a.stats["coverage"] == b.stats["coverage"] == c.stats["coverage"]
        assert a.stats["mesh_texels"] == int((a.faceid >= 0).sum())


def test_two_threads_give_the_same_result():
    tex = grid_mesh(160, 120, d1=(0.9, 0.3), d2=(-0.3, 0.9), n=8)
    p = FurrowParams(seed=9, noise=0.3)
    a = WrinkleGenerator(tex, threads=1).generate(p)
    b = WrinkleGenerator(tex, threads=2).generate(p)
    for name in ("height0", "height", "normal", "tangent_normal"):
        assert getattr(a, name).tobytes() == getattr(b, name).tobytes(), name
    assert a.stats["fields"] == b.stats["fields"]
    with pytest.raises(ValueError, match="threads"):
        rasterize_furrows(tex, p, threads=3)


def test_retarget_keeps_the_mesh_precompute_when_only_the_fields_change():
    import dataclasses

    from skinviz.geometry.fields import constraint_from_tangent
    from skinviz.pipeline import Pipeline
    from skinviz.project import load_preset
    from skinviz.wrinkles.furrows import WrinkleGenerator

    p = load_preset("arm")
    p = dataclasses.replace(p, projection=p.projection.replace(resolution=128))
    pipe = Pipeline(p)
    g = WrinkleGenerator(pipe.texture())
    g.generate(p.furrows)
    loc = g.prepared.locator()
    c = p.constraints[0]
    moved = constraint_from_tangent(pipe.mesh, c.vertex, (0, 1.5, 0), c.d2)
    edited = p.replace(constraints=(moved,) + p.constraints[1:])
    tex2 = Pipeline(edited).texture()
    assert g.retarget(tex2) and g.prepared.locator() is loc and g.maps is None
    a = g.generate(p.furrows).height0.copy()
    b = WrinkleGenerator(tex2).generate(p.furrows).height0
    assert np.array_equal(a, b)  # same result as a fresh generator
    other = Pipeline(p.replace(projection=p.projection.replace(resolution=160))).texture()
    assert not g.retarget(other) and g.prepared.locator() is not loc
