"""The metrics' kernels against their definitions: the C core's thinning, neighbourhood codes
and neighbourhood labels against the NumPy references, the shifted-slice dilation and erosion and
the C core's Gaussian filtering against scipy.ndimage, the batched cell shapes against the
cell-by-cell reference; on random images and on the hand's furrow masks."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage as ndi

from skinviz.analysis.metrics import skeleton as S
from skinviz.wrinkles import _furrows


def _random_masks(seed: int, n: int):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        H, W = (int(v) for v in rng.integers(1, 70, 2))
        kind = rng.integers(0, 3)
        if kind == 0:  # salt and pepper of any density
            m = rng.random((H, W)) < rng.random()
        elif kind == 1:  # blobs and thick strokes: what thinning has to work on
            m = ndi.gaussian_filter(rng.random((H, W)), 1.5) > 0.5
        else:  # thick lines at random angles
            y, x = np.mgrid[:H, :W]
            a = rng.uniform(0, np.pi)
            m = np.mod(x * np.cos(a) + y * np.sin(a), rng.uniform(4, 12)) < rng.uniform(1, 4)
        yield m


@pytest.fixture(scope="module")
def hand_masks():
    """The hand's merged and per-field furrow masks, as ``skinviz metrics hand`` measures them."""
    from skinviz.analysis.metrics import segment_capacity
    from skinviz.pipeline import Pipeline
    from skinviz.project import open_target

    pipe = Pipeline(open_target("hand"), reuse_buffers=False)
    tex = pipe.texture()
    res = pipe.maps(keep_fields=True, record_segments=segment_capacity(tex.width, tex.height)).furrows
    region = res.faceid >= 0
    return [(res.height0 < 0.999) & region] + [(f < 1.0) & region for f in res.fields]


def test_codes_match_the_reference_on_random_images():
    for m in _random_masks(1, 200):
        assert np.array_equal(S._codes(m), S._codes_reference(m))


def test_thinning_matches_the_reference_on_random_images():
    for m in _random_masks(2, 200):
        for it in (0, 1, 2, 1000):
            got = S.skeletonize(m, max_iter=it)
            assert got.dtype == bool and got.shape == m.shape
            assert np.array_equal(got, S._skeletonize_reference(m, max_iter=it))


def test_thinning_and_codes_match_the_reference_on_the_hand(hand_masks):
    for m in hand_masks:
        assert m.any()
        sk = S.skeletonize(m)
        assert np.array_equal(sk, S._skeletonize_reference(m))
        assert np.count_nonzero(sk) < np.count_nonzero(m)
        assert np.array_equal(S._codes(m), S._codes_reference(m))
        assert np.array_equal(S._codes(sk), S._codes_reference(sk))


def test_neighbour_labels_match_the_reference_on_random_images():
    rng = np.random.default_rng(6)
    for t, m in enumerate(_random_masks(7, 200)):
        if t % 3:
            lab = ndi.label(m, structure=S._EIGHT)[0]
        else:  # any int32 labels, negative and huge ones too
            lab = rng.integers(-5, 2**31 - 1, m.shape, dtype=np.int32) * (rng.random(m.shape) < 0.5)
        at = rng.random(m.shape) < rng.random()
        got, want = S._neighbour_labels(lab, at), S._neighbour_labels_reference(lab, at)
        for g, w in zip(got, want):
            assert g.dtype == w.dtype == np.int32 and np.array_equal(g, w)


def test_neighbour_labels_match_the_reference_on_the_hand(hand_masks):
    for m in hand_masks:
        sk = S.skeletonize(m)
        lab = ndi.label(S._crossing_numbers(sk) >= 3, structure=S._EIGHT)[0]
        assert lab.max() > 0
        for at in (sk & (lab == 0), ~m):
            got, want = S._neighbour_labels(lab, at), S._neighbour_labels_reference(lab, at)
            assert all(np.array_equal(g, w) for g, w in zip(got, want))


def test_thinning_of_degenerate_grids():
    for shape in ((0, 0), (0, 5), (5, 0), (1, 1), (1, 9), (9, 1)):
        m = np.ones(shape, dtype=bool)
        assert np.array_equal(S.skeletonize(m), S._skeletonize_reference(m))
    # a non-contiguous view is read as it looks, and the input is left alone
    m = np.ones((20, 30), dtype=bool)[:, ::2]
    before = m.copy()
    assert np.array_equal(S.skeletonize(m), S._skeletonize_reference(m))
    assert np.array_equal(m, before)


def test_core_rejects_wrong_buffers():
    img = np.zeros((4, 5), dtype=np.uint8)
    with pytest.raises(ValueError):
        _furrows.thin(img, 5, 5, S._DELETE_TABLES, 10)  # fewer pixels than the grid
    with pytest.raises(ValueError):
        _furrows.thin(img, 4, 5, S._DELETE_TABLES[:2], 10)  # not 4 tables
    with pytest.raises(ValueError):
        _furrows.thin(img, 4, 5, S._DELETE_TABLES, -1)
    with pytest.raises(ValueError):
        _furrows.thin(img, -4, -5, S._DELETE_TABLES, 1)
    with pytest.raises(TypeError):
        _furrows.thin(img.astype(np.float32), 4, 5, S._DELETE_TABLES, 1)
    with pytest.raises(BufferError):
        _furrows.thin(bytes(20), 4, 5, S._DELETE_TABLES, 1)  # read-only
    with pytest.raises(ValueError):
        _furrows.neighbour_codes(img, 4, 5, np.zeros(19, dtype=np.uint8))
    lab = np.zeros((4, 5), dtype=np.int32)
    at = np.ones((4, 5), dtype=np.uint8)
    with pytest.raises(ValueError, match="one entry per on pixel"):  # 20 on pixels, room for 19
        _furrows.neighbour_labels(lab, at, 4, 5, np.zeros(19, dtype=np.int32), np.zeros(19, dtype=np.int32))
    with pytest.raises(TypeError):
        _furrows.neighbour_labels(lab.astype(np.int64), at, 4, 5, np.zeros(20, dtype=np.int32),
                                  np.zeros(20, dtype=np.int32))


def test_dilation_and_erosion_match_scipy():
    rng = np.random.default_rng(3)
    structures = [S._EIGHT, S._FOUR, S._disk(1.5), S._disk(3.0)]
    for t, m in enumerate(_random_masks(4, 200)):
        if t % 5:
            st = structures[t % 4]
        else:  # a random one, not symmetric
            st = rng.random((2 * rng.integers(0, 3) + 1, 2 * rng.integers(0, 3) + 1)) < 0.6
            st[st.shape[0] // 2, st.shape[1] // 2] = True
        assert np.array_equal(S.dilate(m, st), ndi.binary_dilation(m, structure=st))
        it = int(rng.integers(1, 4))
        assert np.array_equal(S.erode(m, st, it), ndi.binary_erosion(m, structure=st, iterations=it))


def test_dilation_and_erosion_match_scipy_on_the_hand(hand_masks):
    for m in hand_masks:
        for st in (S._EIGHT, S._FOUR, S._disk(3.0)):
            assert np.array_equal(S.dilate(m, st), ndi.binary_dilation(m, structure=st))
        valid = np.pad(m, 1)
        assert np.array_equal(S.erode(valid, S._EIGHT, 3), ndi.binary_erosion(valid, structure=S._EIGHT, iterations=3))


def test_dilation_needs_a_centred_structure():
    with pytest.raises(ValueError, match="odd sides"):
        S.dilate(np.ones((3, 3), dtype=bool), np.ones((2, 3), dtype=bool))


def _kw():
    return {"solidity_min": 0.8, "quad_min": 0.85, "tri_max": 0.8}


def test_cell_stats_match_the_cell_by_cell_reference_on_random_cells():
    from skinviz.analysis.metrics import cells as C

    rng = np.random.default_rng(8)
    for _ in range(80):
        H, W = (int(v) for v in rng.integers(5, 80, 2))
        free = ndi.gaussian_filter(rng.random((H, W)), rng.uniform(0.7, 3.0)) > rng.uniform(0.45, 0.55)
        labels, n = ndi.label(free, structure=S._FOUR)
        for kw in (_kw(), {"solidity_min": 0.0, "quad_min": 0.5, "tri_max": 0.9}):
            areas, diamond = C._cell_stats(labels, n, **kw)
            want_areas, want_diamond = C._cell_stats_reference(labels, n, **kw)
            assert np.array_equal(areas, want_areas) and np.array_equal(diamond, want_diamond)


def test_cell_stats_match_the_reference_on_the_hand(hand_masks):
    from skinviz.analysis.metrics import cells as C

    labels, n = C.closed_cells(hand_masks[0], None)
    assert n > 100
    areas, diamond = C._cell_stats(labels, n, **_kw())
    want_areas, want_diamond = C._cell_stats_reference(labels, n, **_kw())
    assert np.array_equal(areas, want_areas) and np.array_equal(diamond, want_diamond)
    assert 0 < diamond.sum() < n


def test_batched_shapes_equal_cell_shape_exactly():
    from skinviz.analysis.metrics import cells as C

    rng = np.random.default_rng(9)
    hulls = []
    for _ in range(300):
        pts = np.unique(rng.integers(-30, 30, (int(rng.integers(1, 40)), 2)), axis=0).astype(np.float64)
        hulls.append(C._simplify(C._hull(pts), 24))
    hulls.append(np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]))  # degenerate: no area
    quad, tri = C._shapes(hulls)
    for h, q, t in zip(hulls, quad, tri):
        _, q0, t0 = C.cell_shape(h)
        assert q == q0 and t == t0


@pytest.mark.parametrize(("sigma", "order"),
                         [(1.0, (0, 1)), (1.0, (1, 0)), (2.0, (0, 0)), (0.6, (1, 1)), (3.3, (0, 0))])
def test_gaussian_equals_scipy_bit_for_bit(sigma, order):
    from skinviz.analysis.metrics.orientation import _gaussian

    rng = np.random.default_rng(10)
    for t in range(40):
        H, W = (int(v) for v in rng.integers(1, 60, 2))  # sides below the radius too
        img = rng.normal(size=(H, W)) if t % 2 else (rng.random((H, W)) < 0.3).astype(np.float64)
        want = ndi.gaussian_filter(img, sigma, order=order, mode="nearest")
        assert np.array_equal(_gaussian(img, sigma, order), want)


def test_structure_orientation_equals_the_scipy_reference_on_the_hand(hand_masks):
    from skinviz.analysis.metrics.orientation import _structure_orientation_reference, structure_orientation

    for m in hand_masks:
        img = np.where(m, 0.0, 1.0)
        for got, want in zip(structure_orientation(img), _structure_orientation_reference(img)):
            assert np.array_equal(got, want)


def test_correlation_rejects_wrong_buffers():
    img = np.zeros((4, 5))
    out = np.zeros((4, 5))
    w = np.ones(3)
    with pytest.raises(ValueError, match="odd"):
        _furrows.correlate_axis(img, 4, 5, 0, np.ones(4), 1, out)
    with pytest.raises(ValueError, match="axis"):
        _furrows.correlate_axis(img, 4, 5, 2, w, 1, out)
    with pytest.raises(ValueError, match="not"):
        _furrows.correlate_axis(img, 4, 5, 0, w, 1, img)
    with pytest.raises(ValueError):
        _furrows.correlate_axis(img, 5, 5, 0, w, 1, out)
    with pytest.raises(TypeError):
        _furrows.correlate_axis(img.astype(np.float32), 4, 5, 0, w, 1, out)
