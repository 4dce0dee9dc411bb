"""Furrow masks and their skeletons: thresholding (fixed or Otsu), topology-preserving thinning,
spur pruning, and junction classification (endpoints, T-junctions, crossings)."""
from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy import ndimage as ndi

from skinviz.wrinkles import _furrows

_EIGHT = np.ones((3, 3), dtype=bool)
_FOUR = ndi.generate_binary_structure(2, 1)
# bit k of the neighbourhood code is neighbour P(k+2) of Zhang-Suen: N, NE, E, SE, S, SW, W, NW
_CODE_KERNEL = np.array([[128, 1, 2], [64, 0, 4], [32, 16, 8]], dtype=np.int32)


def _neighbour_bits(code: int) -> list[int]:
    return [(code >> k) & 1 for k in range(8)]


def _build_luts() -> tuple[list[np.ndarray], np.ndarray]:
    """Deletion tables of the four directional sub-iterations, and the crossing numbers."""
    dels = [np.zeros(256, dtype=bool) for _ in range(4)]
    crossing = np.zeros(256, dtype=np.int8)
    for code in range(256):
        p = _neighbour_bits(code)  # N, NE, E, SE, S, SW, W, NW
        crossing[code] = sum(1 for k in range(8) if p[k] == 0 and p[(k + 1) % 8] == 1)
        # Yokoi's 8-connectivity number over E, NE, N, NW, W, SW, S, SE
        x = [p[2], p[1], p[0], p[7], p[6], p[5], p[4], p[3]]
        xb = [1 - v for v in x] + [1 - x[0], 1 - x[1]]
        n8 = sum(xb[k] - xb[k] * xb[k + 1] * xb[k + 2] for k in (0, 2, 4, 6))
        deletable = n8 == 1 and sum(p) >= 2  # simple and not an end point
        for d, bit in enumerate((0, 4, 2, 6)):  # north, south, east, west border points
            dels[d][code] = deletable and p[bit] == 0
    return dels, crossing


_DELETE, _CROSSING = _build_luts()
_DELETE_TABLES = np.ascontiguousarray(np.stack(_DELETE).astype(np.uint8))  # (4, 256), for the C core


_SHIFTS = ((-1, 0, 1), (-1, 1, 2), (0, 1, 4), (1, 1, 8), (1, 0, 16), (1, -1, 32), (0, -1, 64), (-1, -1, 128))


def _codes(mask: np.ndarray) -> np.ndarray:
    """(H, W) uint8 neighbourhood code (bits as in ``_CODE_KERNEL``; outside the image is 0)."""
    m = np.ascontiguousarray(mask, dtype=bool).view(np.uint8)
    code = np.empty(m.shape, dtype=np.uint8)
    _furrows.neighbour_codes(m, m.shape[0], m.shape[1], code)
    return code


def _codes_reference(mask: np.ndarray) -> np.ndarray:
    """:func:`_codes` in NumPy (the definition the C core's ``neighbour_codes`` is tested against)."""
    m = np.pad(np.asarray(mask, dtype=np.uint8), 1)
    H, W = m.shape[0] - 2, m.shape[1] - 2
    code = np.zeros((H, W), dtype=np.uint8)
    for dr, dc, bit in _SHIFTS:
        code |= m[1 + dr:1 + dr + H, 1 + dc:1 + dc + W] * np.uint8(bit)
    return code


def _disk(r: float) -> np.ndarray:
    n = int(math.ceil(r))
    y, x = np.mgrid[-n:n + 1, -n:n + 1]
    return x * x + y * y <= r * r + 1e-9


def _structure_offsets(structure: np.ndarray) -> tuple[int, int, np.ndarray]:
    st = np.asarray(structure, dtype=bool)
    if st.ndim != 2 or st.shape[0] % 2 == 0 or st.shape[1] % 2 == 0:
        raise ValueError(f"structure has shape {st.shape}; expected odd sides (a centre)")
    a, b = st.shape[0] // 2, st.shape[1] // 2
    return a, b, np.argwhere(st) - (a, b)


def dilate(mask: np.ndarray, structure: np.ndarray) -> np.ndarray:
    """Binary dilation of ``mask`` (H, W) by ``structure`` (odd sides, centred): ``out[p]`` is set
    where ``mask[p - o]`` is for an offset ``o`` of the structure (outside the image is off);
    ``scipy.ndimage.binary_dilation``'s result, by shifted slices."""
    m = np.asarray(mask, dtype=bool)
    a, b, offs = _structure_offsets(structure)
    H, W = m.shape
    pad = np.pad(m, ((a, a), (b, b)))
    out = np.zeros((H, W), dtype=bool)
    for dr, dc in offs.tolist():
        out |= pad[a - dr:a - dr + H, b - dc:b - dc + W]
    return out


def erode(mask: np.ndarray, structure: np.ndarray, iterations: int = 1) -> np.ndarray:
    """Binary erosion of ``mask`` (H, W) by ``structure`` (odd sides, centred), ``iterations``
    times: ``out[p]`` is set where ``mask[p + o]`` is for every offset ``o`` (outside the image is
    off); ``scipy.ndimage.binary_erosion``'s result, by shifted slices."""
    m = np.asarray(mask, dtype=bool)
    a, b, offs = _structure_offsets(structure)
    H, W = m.shape
    for _ in range(iterations):
        pad = np.pad(m, ((a, a), (b, b)))
        out = np.ones((H, W), dtype=bool)
        for dr, dc in offs.tolist():
            out &= pad[a + dr:a + dr + H, b + dc:b + dc + W]
        m = out
    return m.copy() if iterations <= 0 else m


# --------------------------------------------------------------------------------- masks ---

def furrow_mask(height: np.ndarray, threshold: float | str = 0.999,
                region: np.ndarray | None = None) -> np.ndarray:
    """(H, W) bool: texels of ``height`` below ``threshold`` (a number or ``"otsu"``), inside ``region``."""
    h = np.asarray(height, dtype=np.float64)
    if isinstance(threshold, str):
        if threshold != "otsu":
            raise ValueError(f"threshold = {threshold!r}; expected a number or 'otsu'")
        vals = h[region] if region is not None else h.ravel()
        threshold = _otsu(vals)
    m = h < float(threshold)
    if region is not None:
        m &= region
    return m


def _otsu(values: np.ndarray, bins: int = 256) -> float:
    values = values[np.isfinite(values)]
    if values.size == 0 or values.min() == values.max():
        return float(values.max()) if values.size else 1.0
    hist, edges = np.histogram(values, bins=bins)
    centres = 0.5 * (edges[:-1] + edges[1:])
    w0 = np.cumsum(hist)
    w1 = w0[-1] - w0
    m0 = np.cumsum(hist * centres)
    mu0 = m0 / np.maximum(w0, 1)
    mu1 = (m0[-1] - m0) / np.maximum(w1, 1)
    between = w0 * w1 * (mu0 - mu1) ** 2
    return float(edges[int(np.argmax(between[:-1])) + 1])


# ------------------------------------------------------------------------------ skeleton ---

def skeletonize(mask: np.ndarray, *, max_iter: int = 1000) -> np.ndarray:
    """Thin a boolean image to 8-connected one-pixel centre lines, preserving its topology.

    Directional parallel thinning (Rosenfeld 1975): four sub-iterations delete, all at once, the
    north / south / east / west border pixels that are 8-simple (Yokoi's connectivity number 1) and
    not end points, until nothing changes. Unlike Zhang-Suen it never erases two-pixel-thick
    diagonal lines.

    Parameters
    ----------
    mask : (H, W) bool
    max_iter : int
        Cap on the pairs of sub-iterations (each removes one layer of boundary pixels).

    Returns
    -------
    (H, W) bool
    """
    sk = np.array(mask, dtype=bool, order="C")
    if sk.ndim != 2:
        raise ValueError(f"mask has shape {sk.shape}; expected (H, W)")
    _furrows.thin(sk.view(np.uint8), sk.shape[0], sk.shape[1], _DELETE_TABLES, max(int(max_iter), 0))
    return sk


def _skeletonize_reference(mask: np.ndarray, *, max_iter: int = 1000) -> np.ndarray:
    """:func:`skeletonize` in NumPy (the definition the C core's ``thin`` is tested against)."""
    sk = np.ascontiguousarray(mask, dtype=bool).copy()
    for _ in range(max_iter):
        changed = False
        for lut in _DELETE:
            rm = sk & lut[_codes_reference(sk)]
            if rm.any():
                sk &= ~rm
                changed = True
        if not changed:
            break
    return sk


def skeleton_length(skeleton: np.ndarray) -> float:
    """Length in texels of 8-connected centre lines: 4-neighbour links count 1, diagonal links
    (not already joined through a 4-neighbour) count sqrt(2)."""
    sk = np.asarray(skeleton, dtype=bool)
    horiz = np.count_nonzero(sk[:, :-1] & sk[:, 1:])
    vert = np.count_nonzero(sk[:-1, :] & sk[1:, :])
    a, b, c, d = sk[:-1, :-1], sk[:-1, 1:], sk[1:, :-1], sk[1:, 1:]
    diag = np.count_nonzero(a & d & ~b & ~c) + np.count_nonzero(b & c & ~a & ~d)
    return float(horiz + vert + math.sqrt(2.0) * diag)


_POPCOUNT = np.array([bin(c).count("1") for c in range(256)], dtype=np.int8)
_OFFSETS = [(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1)]


def _crossing_numbers(sk: np.ndarray) -> np.ndarray:
    cn = _CROSSING[_codes(sk)]
    cn[~sk] = 0
    return cn


def _crossings_and_neighbours(sk: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Crossing numbers (0 off the skeleton) and 8-neighbour counts of skeleton pixels."""
    code = _codes(sk)
    cn = _CROSSING[code]
    cn[~sk] = 0
    return cn, _POPCOUNT[code]


def _neighbour_labels(lab: np.ndarray, at: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Largest label (at least 0) and smallest positive label (``int32`` max where none) in the
    3 x 3 neighbourhoods of the pixels ``at`` (bool image), in row-major order: the grey dilation /
    erosion, at those pixels."""
    lab32 = np.ascontiguousarray(lab, dtype=np.int32)
    at8 = np.ascontiguousarray(at, dtype=bool).view(np.uint8)
    n = int(np.count_nonzero(at8))
    hi = np.empty(n, dtype=np.int32)
    lo = np.empty(n, dtype=np.int32)
    _furrows.neighbour_labels(lab32, at8, lab32.shape[0], lab32.shape[1], hi, lo)
    return hi, lo


def _neighbour_labels_reference(lab: np.ndarray, at: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_neighbour_labels` in NumPy (the definition the C core's ``neighbour_labels`` is
    tested against)."""
    H, W = lab.shape
    big = np.iinfo(np.int32).max
    pad = np.pad(lab.astype(np.int32, copy=False), 1)
    r, c = np.nonzero(at)
    flat = (r + 1) * (W + 2) + (c + 1)
    pf = pad.ravel()
    hi = np.zeros(r.shape, dtype=np.int32)
    lo = np.full(r.shape, big, dtype=np.int32)
    for dr, dc in _OFFSETS:
        v = pf[flat + dr * (W + 2) + dc]
        np.maximum(hi, v, out=hi)
        np.minimum(lo, np.where(v > 0, v, big), out=lo)
    return hi, lo


def _cluster_branches(lab: np.ndarray, branches: np.ndarray) -> tuple[np.ndarray, int, np.ndarray]:
    """Label the branches (skeleton pixels outside the clusters ``lab`` > 0) and pair them with the
    clusters they touch: ``(branch labels, number of branches, (k, 2) unique rows (cluster, branch))``."""
    big = np.iinfo(np.int32).max
    blab, nb = ndi.label(branches, structure=_EIGHT)
    if nb == 0 or not lab.any():
        return blab, nb, np.empty((0, 2), dtype=np.int64)
    near_hi, near_lo = _neighbour_labels(lab, branches)
    bl = blab[branches]
    adj = near_hi > 0
    pairs = np.concatenate([np.stack([near_hi[adj], bl[adj]], 1),
                            np.stack([near_lo[adj], bl[adj]], 1)]).astype(np.int64)
    pairs = pairs[pairs[:, 0] != big]
    key = np.unique(pairs[:, 0] * (nb + 1) + pairs[:, 1])
    return blab, nb, np.stack([key // (nb + 1), key % (nb + 1)], 1)


def _junction_zones(sk: np.ndarray, merge_px: float) -> tuple[np.ndarray, np.ndarray]:
    """Merged junction zones (bool) and their labels (8-connected).

    Junction candidates (8-connected clusters of pixels with a crossing number >= 3 or 3 or more
    neighbours) are merged in pairs along the skeleton, not across the background: two 3-way
    clusters linked by a branch of at most ``merge_px`` pixels (without a free end) are one 4-way
    junction, as thinning turns a wide crossing into two 3-way points linked by a short branch.
    Each cluster joins at most one other (the nearest along the skeleton), so in a dense pattern
    junctions a few texels apart along a furrow stay apart instead of chaining into one zone.
    """
    return _zones_of(sk, merge_px)[:2]


def _zones_of(sk: np.ndarray, merge_px: float
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[np.ndarray, int] | None]:
    """:func:`_junction_zones` and what it found on the way: ``(zone, labels, crossing numbers,
    (branch labels, number of branches) of ``sk & ~zone`` or None when not labelled)``."""
    cn, nbrs = _crossings_and_neighbours(sk)
    zone = (cn >= 3) | (sk & (nbrs >= 3))
    lab, nc = ndi.label(zone, structure=_EIGHT)
    known = None
    if nc > 1 and merge_px > 0:
        branches = sk & ~zone
        blab, nb, pairs = _cluster_branches(lab, branches)
        known = (blab, nb)
        if len(pairs):
            sizes = np.bincount(blab.ravel(), minlength=nb + 1)
            n_adj = np.bincount(pairs[:, 1], minlength=nb + 1)
            speck = (sizes[pairs[:, 1]] <= 2) & (n_adj[pairs[:, 1]] == 1)
            degree = np.bincount(pairs[~speck, 0], minlength=nc + 1)
            free = np.zeros(nb + 1, dtype=bool)
            free[blab[branches & (cn == 1)]] = True
            bridge = (n_adj == 2) & ~free & (sizes <= merge_px)
            bridge[0] = False
            sel = pairs[bridge[pairs[:, 1]]]
            if len(sel):
                order = np.lexsort((sel[:, 0], sel[:, 1]))
                sel = sel[order]  # rows in pairs: (c1, b), (c2, b) for each bridge b
                b_ids, c1, c2 = sel[0::2, 1], sel[0::2, 0], sel[1::2, 0]
                ok = (degree[c1] == 3) & (degree[c2] == 3)
                b_ids, c1, c2 = b_ids[ok], c1[ok], c2[ok]
                used = np.zeros(nc + 1, dtype=bool)
                join = np.zeros(nb + 1, dtype=bool)
                for k in np.argsort(sizes[b_ids], kind="stable"):
                    if not (used[c1[k]] or used[c2[k]]):
                        used[c1[k]] = used[c2[k]] = True
                        join[b_ids[k]] = True
                if join.any():
                    zone = zone | join[blab]
                    lab, _ = ndi.label(zone, structure=_EIGHT)
                    known = None
    return zone, lab, cn, known


def _prune(sk: np.ndarray, prune_px: float, merge_px: float
           ) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray] | None]:
    """Remove free branches of at most ``prune_px`` pixels that hang off a junction.

    Returns the pruned skeleton and, when known, its junction zones and their labels (those of
    :func:`_junction_zones` with ``merge_px``; ``None`` when they are still to be computed)."""
    if prune_px <= 0:
        return sk, None
    sk = sk.copy()
    for _ in range(3):
        zone, lab, cn, known = _zones_of(sk, merge_px)
        if not zone.any():
            return sk, (zone, lab)
        branches = sk & ~zone
        blab, nb = known if known is not None else ndi.label(branches, structure=_EIGHT)
        if nb == 0:
            return sk, (zone, lab)
        ends = (cn == 1) & branches
        sizes = np.bincount(blab.ravel(), minlength=nb + 1)
        has_end = np.zeros(nb + 1, dtype=bool)
        has_end[blab[ends]] = True
        touching = np.zeros(nb + 1, dtype=bool)
        near = dilate(zone, _EIGHT)
        touching[blab[near & branches]] = True
        spur = has_end & touching & (sizes <= prune_px)
        spur[0] = False
        if not spur.any():
            return sk, (zone, lab)
        sk &= ~spur[blab]
        sk = skeletonize(sk)
    return sk, None


def junctions(skeleton: np.ndarray, *, merge_px: float = 2.0, valid: np.ndarray | None = None,
              zones: tuple[np.ndarray, np.ndarray] | None = None) -> dict[str, Any]:
    """Endpoints and junctions of an 8-connected skeleton.

    Parameters
    ----------
    skeleton : (H, W) bool
        One-pixel-wide centre lines (see :func:`skeletonize`).
    merge_px : float
        Junction candidates linked by a skeleton branch of at most this many pixels are one junction.
    valid : (H, W) bool, optional
        Only features with a pixel here are counted (default: everywhere).
    zones : pair of (H, W) bool and (H, W) int, optional
        The skeleton's merged junction zones and their labels, when already computed with
        ``merge_px``.

    Returns
    -------
    dict
        ``endpoints``, ``t_junctions``, ``crossings``, ``junctions_other`` (ints); ``endpoint_rc``
        (k, 2) and ``junction_rc`` (m, 2) int rows/cols and ``junction_degree`` (m,) of the counted
        features; ``zone`` (H, W) bool, the merged junction zones.
    """
    sk = np.asarray(skeleton, dtype=bool)
    valid = np.ones(sk.shape, dtype=bool) if valid is None else np.asarray(valid, dtype=bool)
    cn = _crossing_numbers(sk)
    ends = (cn == 1) & valid
    zone, lab = _junction_zones(sk, merge_px) if zones is None else zones
    branches = sk & ~zone
    n_j = int(lab.max())
    degree = np.zeros(n_j + 1, dtype=np.int64)
    blab, nb, pairs = _cluster_branches(lab, branches)
    if nb and len(pairs):
        # a branch of one or two pixels that touches a single junction is a bridge inside it (the
        # two 3-way points of a thinned crossing) or a thinning speck, not a branch
        sizes = np.bincount(blab.ravel(), minlength=nb + 1)
        n_adj = np.bincount(pairs[:, 1], minlength=nb + 1)
        keep = ~((sizes[pairs[:, 1]] <= 2) & (n_adj[pairs[:, 1]] == 1))
        np.add.at(degree, pairs[keep, 0], 1)
    # a junction is counted when it and its neighbourhood lie inside `valid` (a branch cut off by
    # the border would lower its degree)
    counted = np.zeros(n_j + 1, dtype=bool)
    counted[lab[zone & sk]] = True
    if n_j:
        counted[_neighbour_labels(lab, ~valid)[0]] = False
    counted[lab[~valid]] = False
    counted[0] = False
    counted &= degree >= 3  # a thick spot on a line (degree 2) is no junction
    ids = np.flatnonzero(counted)
    centres = ndi.center_of_mass(np.ones(sk.shape), lab, ids) if ids.size else []
    deg = degree[ids]
    # endpoints inside a junction zone are thinning artefacts, not free ends
    ends &= ~zone
    return {
        "endpoints": int(np.count_nonzero(ends)),
        "t_junctions": int(np.count_nonzero(deg == 3)),
        "crossings": int(np.count_nonzero(deg == 4)),
        "junctions_other": int(np.count_nonzero(deg >= 5)),
        "endpoint_rc": np.argwhere(ends),
        "junction_rc": np.round(np.asarray(centres, dtype=np.float64).reshape(-1, 2)).astype(np.int64),
        "junction_degree": deg,
        "zone": zone,
    }
