"""Statistics of a generated wrinkle pattern, to check the thesis's three claims (Bando 2001, sec. 6).

The claims of sec. 2 / 6 (Figure 6.4) and the numbers that test them:

1. *Furrows run along local directions*: ``orientation_error_mean_deg`` / ``_p90_deg``, the angle
   between the furrows' direction (from the structure tensor of the height field) and the nearer
   of the two direction fields, on the furrows' centre lines.
2. *Most closed polygons are roughly diamond-shaped*: ``cells_count``, ``diamond_fraction``.
3. *An intersection of two furrows of the same direction is the endpoint of one of them*: with
   per-field masks, ``crossings_1`` / ``crossings_2`` (furrows of one field crossing each other)
   should be about 0 while ``t_junctions_1`` / ``t_junctions_2`` count the furrows that end at
   another of their field; in the merged image the crossings are those of the two fields.
   Skeletons of per-field masks overcount crossings: furrows of one field that run side by side
   within a texel or two (they touch but never meet, so neither stops) merge into one line that
   splits again. For a generated pattern, :func:`measure_furrows` takes the exact per-field
   topology from the rasterizer's segment records (:func:`segment_topology`); images fall back
   to skeletons. :func:`thesis_claims` states with numbers whether each claim holds.

Everything here is scipy.ndimage + numpy (no scikit-image). Conventions are those of
:mod:`skinviz.geometry.texture`: image row 0 at the top, ``s`` right and ``t`` **up**, so a direction
``(ds, dt)`` points towards increasing column and *decreasing* row.

Definitions
-----------
furrow mask
    ``height < threshold`` (default 0.999: any texel the rasterizer lowered, since the noise-free
    image is exactly 1 off the furrows; pass a lower value, or ``"otsu"``, for noisy images), inside
    ``region`` (default: the whole image; the sweep passes the mesh's projection).
coverage
    Furrow texels / region texels.
skeleton
    Topology-preserving thinning of the furrow mask (8-connected centre lines), then removal of
    spurs: branches that end freely within ``prune_px`` texels of a junction (thinning artefacts at
    the corners of wide furrows).
endpoints, t_junctions, crossings, junctions_other
    On the skeleton: an *endpoint* is a pixel whose 8-neighbourhood, read as a cycle, has exactly one
    0 -> 1 transition (the crossing number; a staircase is one branch). Pixels with a crossing number
    >= 3 or with 3 or more neighbours are junction candidates; candidates linked by a skeleton branch
    of at most ``merge_px`` pixels form one junction (thinning turns a wide "+" into two 3-way
    points joined by a short branch). The *degree* of a junction is the number of skeleton branches
    that leave it (a thick spot of a line has degree 2 and is no junction): 3 is a T-junction (a
    furrow ending at another; Y-shapes included), 4 a crossing, more ``junctions_other``. Only
    features whose neighbourhood lies at least ``border_px`` texels inside the region and the image
    are counted (furrows stop at the mesh border; those ends are no pattern feature).
orientation_error_mean_deg, orientation_error_p90_deg
    Structure tensor ``J = G_rho * (grad h grad h^T)`` with Gaussian derivatives of scale
    ``sigma``; the furrow direction is perpendicular to ``J``'s main eigenvector. Its axial angle to
    the field (``field1``/``field2``: per-texel directions, compared modulo 180 degrees, the nearer of
    the two) on skeleton pixels away from junctions (farther than ``1 + rho``). NaN without
    fields. With masks, ``_1`` / ``_2`` compare each field's own furrows with its own field.
    ``coherence_mean``: mean of ``(l1 - l2) / (l1 + l2)`` there (1 = perfectly oriented).
spacing_px, spacing_mm
    From every sampled centre-line pixel (away from junctions), walk along the local normal both
    ways until the next centre line that runs within 30 degrees of parallel (lines of the other
    direction are crossed); the perpendicular distance to it is one sample; ``spacing_px`` is the
    median of the samples (centre to centre). Walks that leave the region or exceed ``max_spacing``
    give no sample. With masks, ``spacing_px_1`` / ``_2`` use one field's centre lines.
width_px
    Furrow area / centre-line length (:func:`skeleton_length`), the mean width.
cells_count, cells_per_mm2, cell_area_*
    Closed cells are the 4-connected components of non-furrow texels of the region that touch
    neither the image edge nor the outside of the region, with at least ``min_cell_px`` texels.
    Areas are interior areas (furrows excluded), in texels (``_px``) and, given ``texel_size_mm``,
    mm^2 (``_mm2``, at the nominal texel size: the mapping's distortion is not undone);
    ``cells_per_mm2`` = closed cells / region area in mm^2.
diamond_fraction
    A cell is *roughly diamond-shaped* when its convex hull (of the pixel centres) is filled by the
    cell to at least ``solidity_min`` (0.8: cell texels / texel centres in the hull, by Pick's
    theorem), the largest quadrilateral with corners on the hull covers at least ``quad_min``
    (0.85) of the hull, and the largest triangle at most ``tri_max``
    (0.8) of it (so triangles do not count as degenerate quadrilaterals). A square or rhombus gives
    quadrilateral 1, triangle 0.5; a regular pentagon 0.72 / 0.60 and a hexagon 0.67 / 0.50 fail.
    ``diamond_fraction`` = diamond cells / closed cells (NaN with no cell).
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy import ndimage as ndi

__all__ = [
    "pattern_metrics",
    "furrow_mask",
    "skeletonize",
    "skeleton_length",
    "junctions",
    "structure_orientation",
    "closed_cells",
    "cell_shape",
    "read_height_image",
    "segment_topology",
    "thesis_claims",
    "format_claims",
    "measure_furrows",
    "segment_capacity",
]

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


_SHIFTS = ((-1, 0, 1), (-1, 1, 2), (0, 1, 4), (1, 1, 8), (1, 0, 16), (1, -1, 32), (0, -1, 64), (-1, -1, 128))


def _codes(mask: np.ndarray) -> np.ndarray:
    """(H, W) uint8 neighbourhood code (bits as in ``_CODE_KERNEL``; outside the image is 0)."""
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
    sk = np.ascontiguousarray(mask, dtype=bool).copy()
    for _ in range(max_iter):
        changed = False
        for lut in _DELETE:
            rm = sk & lut[_codes(sk)]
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


def _crossing_numbers(sk: np.ndarray) -> np.ndarray:
    cn = _CROSSING[_codes(sk)]
    cn[~sk] = 0
    return cn


def _junction_zones(sk: np.ndarray, merge_px: float) -> tuple[np.ndarray, np.ndarray]:
    """Merged junction zones (bool) and their labels (8-connected).

    Junction candidates are merged along the skeleton, not across the background: a branch of at
    most ``merge_px`` pixels between candidates (without a free end) joins them, as thinning turns a
    wide crossing into two 3-way points linked by a short branch; in a dense pattern, neighbouring
    junctions a few texels apart across a cell stay apart.
    """
    cn = _crossing_numbers(sk)
    nbrs = ndi.correlate(sk.astype(np.int8), _EIGHT.astype(np.int8), mode="constant") - sk
    zone = (cn >= 3) | (sk & (nbrs >= 3))
    if zone.any() and merge_px > 0:
        branches = sk & ~zone
        blab, nb = ndi.label(branches, structure=_EIGHT)
        if nb:
            sizes = np.bincount(blab.ravel(), minlength=nb + 1)
            touches = np.zeros(nb + 1, dtype=bool)
            touches[blab[branches & ndi.binary_dilation(zone, structure=_EIGHT)]] = True
            free = np.zeros(nb + 1, dtype=bool)
            free[blab[branches & (cn == 1)]] = True
            short = touches & ~free & (sizes <= merge_px)
            short[0] = False
            zone = zone | short[blab]
    lab, _ = ndi.label(zone, structure=_EIGHT)
    return zone, lab


def _prune(sk: np.ndarray, prune_px: float, merge_px: float) -> np.ndarray:
    """Remove free branches of at most ``prune_px`` pixels that hang off a junction."""
    if prune_px <= 0:
        return sk
    sk = sk.copy()
    for _ in range(3):
        zone, lab = _junction_zones(sk, merge_px)
        if not zone.any():
            return sk
        branches = sk & ~zone
        blab, nb = ndi.label(branches, structure=_EIGHT)
        if nb == 0:
            return sk
        cn = _crossing_numbers(sk)
        ends = (cn == 1) & branches
        sizes = np.bincount(blab.ravel(), minlength=nb + 1)
        has_end = np.zeros(nb + 1, dtype=bool)
        has_end[blab[ends]] = True
        touching = np.zeros(nb + 1, dtype=bool)
        near = ndi.binary_dilation(zone, structure=_EIGHT)
        touching[blab[near & branches]] = True
        spur = has_end & touching & (sizes <= prune_px)
        spur[0] = False
        if not spur.any():
            return sk
        sk &= ~spur[blab]
        sk = skeletonize(sk)
    return sk


def junctions(skeleton: np.ndarray, *, merge_px: float = 2.0, valid: np.ndarray | None = None
              ) -> dict[str, Any]:
    """Endpoints and junctions of an 8-connected skeleton.

    Parameters
    ----------
    skeleton : (H, W) bool
        One-pixel-wide centre lines (see :func:`skeletonize`).
    merge_px : float
        Junction candidates linked by a skeleton branch of at most this many pixels are one junction.
    valid : (H, W) bool, optional
        Only features with a pixel here are counted (default: everywhere).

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
    zone, lab = _junction_zones(sk, merge_px)
    big = np.iinfo(np.int32).max
    near_hi = ndi.grey_dilation(lab, footprint=_EIGHT)
    near_lo = ndi.grey_erosion(np.where(lab > 0, lab, big).astype(np.int32), footprint=_EIGHT)
    branches = sk & ~zone
    blab, nb = ndi.label(branches, structure=_EIGHT)
    n_j = int(lab.max())
    degree = np.zeros(n_j + 1, dtype=np.int64)
    adj = branches & (near_hi > 0)
    if nb and adj.any():
        pairs = np.concatenate([np.stack([near_hi[adj], blab[adj]], 1),
                                np.stack([near_lo[adj], blab[adj]], 1)])
        pairs = np.unique(pairs[pairs[:, 0] != big], axis=0)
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
    counted[near_hi[~valid]] = False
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


# --------------------------------------------------------------------------- orientation ---

def structure_orientation(height: np.ndarray, *, sigma: float = 1.0, rho: float = 2.0
                          ) -> tuple[np.ndarray, np.ndarray]:
    """Furrow direction angle and coherence from the structure tensor.

    Returns
    -------
    theta : (H, W) float64
        Angle in radians of the direction *along* the furrows in the ``(s, t)`` frame (``t`` up),
        in ``[0, pi)``: perpendicular to the tensor's main eigenvector.
    coherence : (H, W) float64
        ``(l1 - l2) / (l1 + l2)`` in [0, 1] (0 where the image is flat).
    """
    h = np.asarray(height, dtype=np.float64)
    g_col = ndi.gaussian_filter(h, sigma, order=(0, 1), mode="nearest")
    g_row = ndi.gaussian_filter(h, sigma, order=(1, 0), mode="nearest")
    gs, gt = g_col, -g_row
    j11 = ndi.gaussian_filter(gs * gs, rho, mode="nearest")
    j22 = ndi.gaussian_filter(gt * gt, rho, mode="nearest")
    j12 = ndi.gaussian_filter(gs * gt, rho, mode="nearest")
    phi = 0.5 * np.arctan2(2.0 * j12, j11 - j22)
    theta = np.mod(phi + 0.5 * np.pi, np.pi)
    tr = j11 + j22
    coh = np.where(tr > 1e-12, np.sqrt((j11 - j22) ** 2 + 4 * j12 ** 2) / np.maximum(tr, 1e-300), 0.0)
    return theta, coh


def _axial_error(theta: np.ndarray, field: np.ndarray) -> np.ndarray:
    """Angle in degrees in [0, 90] between axial directions ``theta`` and vectors ``field`` (n, 2)."""
    psi = np.arctan2(field[:, 1], field[:, 0])
    d = np.mod(theta - psi, np.pi)
    err = np.degrees(np.minimum(d, np.pi - d))
    err[np.hypot(field[:, 0], field[:, 1]) < 1e-12] = np.nan
    return err


def _check_field(name: str, f: Any, shape: tuple[int, int]) -> np.ndarray | None:
    if f is None:
        return None
    arr = np.asarray(f, dtype=np.float64)
    if arr.shape != shape + (2,):
        raise ValueError(f"{name} has shape {arr.shape}; expected {shape + (2,)} (per-texel (ds, dt))")
    return arr


# --------------------------------------------------------------------------------- spacing ---

def _spacing_samples(sk: np.ndarray, theta: np.ndarray, inside: np.ndarray, origins: np.ndarray, *,
                     max_spacing: float, parallel_deg: float = 30.0, step: float = 0.5) -> np.ndarray:
    """Perpendicular distances from ``origins`` (k, 2 rows/cols) to the next parallel centre line."""
    if origins.size == 0 or not sk.any():
        return np.empty(0)
    H, W = sk.shape
    _, (near_r, near_c) = ndi.distance_transform_edt(~sk, return_indices=True)
    r0 = origins[:, 0].astype(np.float64)
    c0 = origins[:, 1].astype(np.float64)
    th0 = theta[origins[:, 0], origins[:, 1]]
    # normal in (s, t) is (-sin th, cos th); in (col, row) that is (-sin th, -cos th)
    ncol, nrow = -np.sin(th0), -np.cos(th0)
    cos_par = math.cos(math.radians(parallel_deg))
    out = []
    for sign in (1.0, -1.0):
        dist = np.full(r0.shape, np.nan)
        active = np.ones(r0.shape, dtype=bool)
        for k in np.arange(1.5, max_spacing + step, step):
            idx = np.flatnonzero(active)
            if idx.size == 0:
                break
            pr = r0[idx] + sign * k * nrow[idx]
            pc = c0[idx] + sign * k * ncol[idx]
            ir, ic = np.rint(pr).astype(np.int64), np.rint(pc).astype(np.int64)
            ok = (ir >= 0) & (ir < H) & (ic >= 0) & (ic < W)
            okc = ok.copy()
            okc[ok] = inside[ir[ok], ic[ok]]
            active[idx[~okc]] = False
            idx, pr, pc, ir, ic = idx[okc], pr[okc], pc[okc], ir[okc], ic[okc]
            qr, qc = near_r[ir, ic], near_c[ir, ic]
            close = (qr - pr) ** 2 + (qc - pc) ** 2 < 0.75 ** 2
            far = (qr - r0[idx]) ** 2 + (qc - c0[idx]) ** 2 > 1.5 ** 2
            par = np.abs(np.cos(theta[qr, qc] - th0[idx])) >= cos_par
            hit = close & far & par
            if hit.any():
                h = idx[hit]
                pos_q = _line_position(sk, theta, qr[hit], qc[hit], nrow[h], ncol[h], th0[h], cos_par)
                pos_o = _line_position(sk, theta, origins[h, 0], origins[h, 1], nrow[h], ncol[h], th0[h], cos_par)
                dist[h] = np.abs(pos_q - pos_o)
                active[h] = False
        out.append(dist[np.isfinite(dist)])
    return np.concatenate(out)


_WIN = np.array([(dr, dc) for dr in range(-2, 3) for dc in range(-2, 3)], dtype=np.int64)


def _line_position(sk, theta, r, c, nrow, ncol, th0, cos_par):
    """Sub-pixel position along the normal of the centre line through skeleton pixel (r, c): the
    mean projection of the parallel skeleton pixels of its 5 x 5 window that lie within 1.5 texels
    of it across the line (a digital line's pixels straddle the true line symmetrically)."""
    H, W = sk.shape
    rr = r[:, None] + _WIN[None, :, 0]
    cc = c[:, None] + _WIN[None, :, 1]
    inb = (rr >= 0) & (rr < H) & (cc >= 0) & (cc < W)
    rrc, ccc = np.clip(rr, 0, H - 1), np.clip(cc, 0, W - 1)
    proj = _WIN[None, :, 0] * nrow[:, None] + _WIN[None, :, 1] * ncol[:, None]
    use = inb & sk[rrc, ccc] & (np.abs(proj) <= 1.5)
    use &= np.abs(np.cos(theta[rrc, ccc] - th0[:, None])) >= cos_par
    n = np.maximum(use.sum(axis=1), 1)
    return r * nrow + c * ncol + (proj * use).sum(axis=1) / n


# ----------------------------------------------------------------------------------- cells ---

def closed_cells(mask: np.ndarray, region: np.ndarray | None = None, *, min_cell_px: int = 4
                 ) -> tuple[np.ndarray, int]:
    """Label image of the closed cells (4-connected non-furrow components away from every border).

    Returns
    -------
    labels : (H, W) int32
        0 outside any closed cell, 1..n the cells.
    n : int
    """
    mask = np.asarray(mask, dtype=bool)
    region = np.ones(mask.shape, dtype=bool) if region is None else np.asarray(region, dtype=bool)
    free = region & ~mask
    lab, n = ndi.label(free, structure=_FOUR)
    if n == 0:
        return lab.astype(np.int32), 0
    open_ = np.zeros(n + 1, dtype=bool)
    for edge in (lab[0], lab[-1], lab[:, 0], lab[:, -1]):
        open_[edge] = True
    outside = ~region
    if outside.any():
        open_[lab[ndi.binary_dilation(outside, structure=_FOUR)]] = True
    sizes = np.bincount(lab.ravel(), minlength=n + 1)
    keep = ~open_ & (sizes >= min_cell_px)
    keep[0] = False
    new = np.zeros(n + 1, dtype=np.int32)
    new[keep] = np.arange(1, int(keep.sum()) + 1, dtype=np.int32)
    return new[lab], int(keep.sum())


def _hull(points: np.ndarray) -> np.ndarray:
    """Convex hull (counter-clockwise, no collinear points) of distinct points, Andrew's monotone chain."""
    pts = np.asarray(points)  # distinct points (pixel centres)
    if len(pts) < 3:
        return pts
    pts = pts[np.lexsort((pts[:, 1], pts[:, 0]))]

    def half(ps):
        h: list = []
        for p in ps:
            while len(h) >= 2 and ((h[-1][0] - h[-2][0]) * (p[1] - h[-2][1])
                                   - (h[-1][1] - h[-2][1]) * (p[0] - h[-2][0])) <= 0:
                h.pop()
            h.append(p)
        return h

    lower = half(pts)
    upper = half(pts[::-1])
    return np.array(lower[:-1] + upper[:-1], dtype=np.float64)


def _lattice_count(hull: np.ndarray) -> float:
    """Pixel centres inside or on a convex lattice polygon (Pick: A + B/2 + 1)."""
    n = len(hull)
    if n == 0:
        return 0.0
    if n < 3:
        d = np.abs(np.diff(hull, axis=0)).astype(np.int64)
        return float(1 + (np.gcd(d[:, 0], d[:, 1]).sum() if len(d) else 0))
    x, y = hull[:, 0], hull[:, 1]
    area = 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))
    d = np.abs(np.roll(hull, -1, axis=0) - hull).astype(np.int64)
    b = float(np.gcd(d[:, 0], d[:, 1]).sum())
    return area + b / 2 + 1


def cell_shape(hull: np.ndarray) -> tuple[float, float, float]:
    """``(hull area, largest inscribed quadrilateral / hull, largest inscribed triangle / hull)``.

    ``hull`` is a convex polygon (n, 2) in counter-clockwise order. The largest quadrilateral with
    corners among the hull's vertices has a diagonal (i, k) and the farthest vertex on each side of
    it, so it is ``max_ik (max_j S(i,j,k)+ + max_j S(i,j,k)-)`` over signed triangle areas S.
    """
    n = len(hull)
    if n < 3:
        return 0.0, 0.0, 0.0
    x, y = hull[:, 0], hull[:, 1]
    area = 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
    if area <= 0:
        return 0.0, 0.0, 0.0
    # S[i, j, k] = signed area of triangle (i, j, k)
    dx = x[None, :] - x[:, None]
    dy = y[None, :] - y[:, None]
    S = 0.5 * (dx[:, :, None] * dy[:, None, :] - dy[:, :, None] * dx[:, None, :])
    tri = float(np.abs(S).max())
    quad = float((np.clip(S, 0, None).max(axis=1) + np.clip(-S, 0, None).max(axis=1)).max())
    return area, quad / area, tri / area


def _simplify(hull: np.ndarray, max_vertices: int) -> np.ndarray:
    """Visvalingam: drop the vertex of smallest ear area until ``max_vertices`` remain."""
    h = hull
    while len(h) > max_vertices:
        a, b = np.roll(h, 1, axis=0), np.roll(h, -1, axis=0)
        ear = np.abs((h[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1]) - (h[:, 1] - a[:, 1]) * (b[:, 0] - a[:, 0]))
        h = np.delete(h, int(np.argmin(ear)), axis=0)
    return h


def _cell_stats(labels: np.ndarray, n: int, *, solidity_min: float, quad_min: float, tri_max: float
                ) -> tuple[np.ndarray, np.ndarray]:
    """Per cell: area in texels and whether it is diamond-shaped."""
    areas = np.bincount(labels.ravel(), minlength=n + 1)[1:].astype(np.float64)
    diamond = np.zeros(n, dtype=bool)
    for k, sl in enumerate(ndi.find_objects(labels)):
        if sl is None:
            continue
        rr, cc = np.nonzero(labels[sl] == k + 1)
        hull = _hull(np.stack([cc + sl[1].start, -(rr + sl[0].start)], 1).astype(np.float64))
        if len(hull) < 3 or areas[k] / _lattice_count(hull) < solidity_min:
            continue
        _, q, t = cell_shape(_simplify(hull, 24))
        diamond[k] = q >= quad_min and t <= tri_max
    return areas, diamond


# ------------------------------------------------------------------ rasterizer topology ---

#: Codes of the rasterizer's segment records (column 5): how a half ended.
_END_CONTINUES, _END_FURROW, _END_BORDER, _END_LIMIT = 0, 1, 2, 3


def _point_pixels(s: np.ndarray, t: np.ndarray, shape: tuple[int, int], periodic: bool
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Row and column of the texels holding points ``(s, t)`` (``t`` up; clipped to the image)."""
    H, W = shape
    col = np.floor(s).astype(np.int64)
    col = np.mod(col, W) if periodic else np.clip(col, 0, W - 1)
    row = np.clip(H - 1 - np.floor(t).astype(np.int64), 0, H - 1)
    return row, col


def _segment_crossings(segs: np.ndarray, W: int, periodic: bool, *, t_tol: float
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Proper intersections of the segments of one field that are not a T-junction.

    Returns the indices ``(a, b)`` of the crossing segment pairs and the crossing points (n, 2)
    in ``(s, t)``. Segments that share an end point (consecutive ones of a half, the first ones of
    the two halves at the seed) do not intersect properly; the last segment of a half that ended
    on another furrow (code 1) stops within the hit pixel, so it may cut the other furrow's centre
    line by up to a pixel: an intersection within ``t_tol`` texels of its end is that T-junction.
    """
    from scipy.spatial import cKDTree

    empty = (np.empty(0, np.int64), np.empty(0, np.int64), np.empty((0, 2)))
    P, Q = segs[:, 0:2], segs[:, 2:4]
    ok = np.all(np.isfinite(segs[:, :4]), axis=1)
    if np.count_nonzero(ok) < 2:
        return empty
    L = np.hypot(Q[:, 0] - P[:, 0], Q[:, 1] - P[:, 1])
    mid = 0.5 * (P + Q)
    r = float(L[ok].max())
    if not r > 0:
        return empty
    idx = np.flatnonzero(ok)
    pts = mid[idx].copy()
    if periodic:
        pts[:, 0] = np.mod(pts[:, 0], W)
        span = float(pts[:, 1].max() - pts[:, 1].min())
        pts[:, 1] -= pts[:, 1].min()
        tree = cKDTree(pts, boxsize=[float(W), 2.0 * span + 4.0 * r + 1.0])  # no wrap in t
    else:
        tree = cKDTree(pts)
    pairs = tree.query_pairs(r * (1 + 1e-9) + 1e-9, output_type="ndarray")
    if pairs.size == 0:
        return empty
    a, b = idx[pairs[:, 0]], idx[pairs[:, 1]]
    pa, da = P[a], Q[a] - P[a]
    pb, db = P[b].copy(), Q[b] - P[b]
    if periodic:  # bring b to the period of a
        pb[:, 0] += np.round((mid[a, 0] - mid[b, 0]) / W) * W
    den = da[:, 0] * db[:, 1] - da[:, 1] * db[:, 0]
    w = pb - pa
    with np.errstate(divide="ignore", invalid="ignore"):
        u = (w[:, 0] * db[:, 1] - w[:, 1] * db[:, 0]) / den
        v = (w[:, 0] * da[:, 1] - w[:, 1] * da[:, 0]) / den
    eps = 1e-9
    hit = (np.abs(den) > 1e-12 * np.maximum(L[a] * L[b], 1e-300)) & (u > eps) & (u < 1 - eps) & (v > eps) & (v < 1 - eps)
    end = segs[:, 5]
    tee = ((end[a] == _END_FURROW) & ((1 - u) * L[a] <= t_tol)) | ((end[b] == _END_FURROW) & ((1 - v) * L[b] <= t_tol))
    keep = hit & ~tee
    x = pa[keep] + u[keep, None] * da[keep]
    return a[keep], b[keep], x


def segment_topology(segments: np.ndarray, shape: tuple[int, int], *, periodic: bool = False,
                     valid: np.ndarray | None = None, ids: np.ndarray | None = None,
                     t_tol: float = 1.5, touch_radius: float = 2.0) -> dict[str, Any]:
    """Exact junction counts of one field from the rasterizer's segment records.

    Parameters
    ----------
    segments : (k, 6) float
        :attr:`skinviz.wrinkles.furrows.FurrowResult.segments` of one field, rows ``(Ps, Pt, Qs, Qt, +-id,
        end)`` in drawing order (texel units, ``t`` up), all of them (not truncated).
    shape : (H, W)
        The texture grid.
    periodic : bool
        ``s`` wraps with period ``W`` (cylindrical mappings).
    valid : (H, W) bool, optional
        Only features at texels here are counted (default everywhere).
    ids : (H, W) int, optional
        The field's centre-line furrow ids (:attr:`~skinviz.wrinkles.furrows.FurrowResult.ids`): adds
        ``touches``.
    t_tol : float
        An intersection within this many texels of the end of a half that ended on another
        furrow is that T-junction, not a crossing.
    touch_radius : float
        Contacts within this many texels of a T-junction belong to it (see ``touches``).

    Returns
    -------
    dict
        ``t_junctions``: halves that ended on another furrow of the field (code 1: the thesis's
        "intersection that is the endpoint of one of them"); ``endpoints``: halves that ended
        freely (N_limit or no direction), not at the border; ``border_ends``; ``crossings``:
        proper intersections of two centre-line segments of the field that are not such an end
        (``self_crossings`` of them within one furrow, e.g. its two halves); ``junctions_other``
        0 (segments meet pairwise); ``furrows``; with ``ids``, ``touches``: places where
        centre lines of two different furrows run in 8-adjacent texels (less than about 1.5
        texels apart) without meeting and without a T-junction within ``touch_radius``: they do
        not intersect, but their furrows merge in the image (a skeleton sees a junction there).
    """
    segs = np.asarray(segments, dtype=np.float64)
    if segs.ndim != 2 or segs.shape[1] != 6:
        raise ValueError(f"segments has shape {segs.shape}; expected (k, 6)")
    H, W = int(shape[0]), int(shape[1])
    valid = np.ones((H, W), dtype=bool) if valid is None else np.asarray(valid, dtype=bool)
    segs = segs[np.all(np.isfinite(segs[:, :5]), axis=1)]
    sid = segs[:, 4].astype(np.int64)
    # the last record of each half (signed id) says how it ended, at its Q
    rev = sid[::-1]
    _, last_rev = np.unique(rev, return_index=True)
    last = len(sid) - 1 - last_rev
    code = segs[last, 5]
    er, ec = _point_pixels(segs[last, 2], segs[last, 3], (H, W), periodic)
    inside = valid[er, ec]
    tee = code == _END_FURROW
    border = code == _END_BORDER
    free = ~tee & ~border
    a, b, x = _segment_crossings(segs, W, periodic, t_tol=t_tol)
    xr, xc = _point_pixels(x[:, 0], x[:, 1], (H, W), periodic)
    xin = valid[xr, xc]
    same = np.abs(sid[a]) == np.abs(sid[b])
    out: dict[str, Any] = {
        "furrows": int(np.unique(np.abs(sid)).size),
        "endpoints": int(np.count_nonzero(free & inside)),
        "t_junctions": int(np.count_nonzero(tee & inside)),
        "crossings": int(np.count_nonzero(xin)),
        "self_crossings": int(np.count_nonzero(xin & same)),
        "junctions_other": 0,
        "border_ends": int(np.count_nonzero(border)),
        "t_junction_rc": np.stack([er[tee & inside], ec[tee & inside]], 1),
        "crossing_rc": np.stack([xr[xin], xc[xin]], 1),
    }
    if ids is not None:
        out["touches"] = _touches(np.asarray(ids), valid, er[tee], ec[tee], periodic, touch_radius)
    return out


def _touches(ids: np.ndarray, valid: np.ndarray, tr: np.ndarray, tc: np.ndarray, periodic: bool,
             radius: float) -> int:
    """Runs of 8-adjacent centre-line texels of two different furrows, away from T-junctions."""
    H, W = ids.shape
    contact = np.zeros((H, W), dtype=bool)
    for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
        if periodic:
            q = np.roll(ids, -dc, axis=1)
        else:
            q = np.zeros_like(ids)
            if dc >= 0:
                q[:, :W - dc] = ids[:, dc:]
            else:
                q[:, -dc:] = ids[:, :W + dc]
        if dr:
            q = np.concatenate([q[dr:], np.zeros((dr, W), dtype=ids.dtype)], 0)
        c = (ids > 0) & (q > 0) & (ids != q)
        contact |= c
        # the neighbour's texel too
        cq = c
        if dr:
            cq = np.concatenate([np.zeros((dr, W), dtype=bool), c[:H - dr]], 0)
        if periodic:
            cq = np.roll(cq, dc, axis=1)
        elif dc > 0:
            cq = np.concatenate([np.zeros((H, dc), dtype=bool), cq[:, :W - dc]], 1)
        elif dc < 0:
            cq = np.concatenate([cq[:, -dc:], np.zeros((H, -dc), dtype=bool)], 1)
        contact |= cq
    if not contact.any():
        return 0
    lab, n = ndi.label(contact, structure=_EIGHT)
    drop = np.zeros(n + 1, dtype=bool)
    drop[0] = True
    if tr.size:
        tees = np.zeros((H, W), dtype=bool)
        tees[tr, tc] = True
        drop[lab[ndi.binary_dilation(tees, structure=_disk(radius))]] = True
    inside = np.zeros(n + 1, dtype=bool)
    inside[lab[valid & contact]] = True
    return int(np.count_nonzero(inside & ~drop))


# ---------------------------------------------------------------------------------- public ---

def _pct(a: np.ndarray, q: float) -> float:
    return float(np.percentile(a, q)) if a.size else math.nan


def _mean(a: np.ndarray) -> float:
    return float(np.mean(a)) if a.size else math.nan


def pattern_metrics(
    height: np.ndarray,
    *,
    field1: np.ndarray | None = None,
    field2: np.ndarray | None = None,
    masks: tuple[np.ndarray, np.ndarray] | None = None,
    segments: tuple[np.ndarray | None, np.ndarray | None] | None = None,
    ids: tuple[np.ndarray | None, np.ndarray | None] | None = None,
    periodic: bool = False,
    region: np.ndarray | None = None,
    texel_size_mm: float | None = None,
    threshold: float | str = 0.999,
    sigma: float = 1.0,
    rho: float = 2.0,
    merge_px: float | None = None,
    prune_px: float | None = None,
    border_px: int = 3,
    min_cell_px: int = 4,
    max_spacing: float | None = None,
    max_samples: int = 4000,
    solidity_min: float = 0.8,
    quad_min: float = 0.85,
    tri_max: float = 0.8,
) -> dict[str, float | int]:
    """Pattern statistics of a wrinkle height field (definitions in the module docstring).

    Parameters
    ----------
    height : (H, W) float
        Height in [0, 1], 1 = skin surface, furrows darker; row 0 at the top (largest ``t``).
    field1, field2 : (H, W, 2) float, optional
        Per-texel expected furrow directions ``(ds, dt)`` in the texel frame, ``t`` up (e.g. the
        projected fields interpolated over the texels). Zero vectors are ignored.
    masks : pair of (H, W) bool, optional
        Per-field furrow masks (the rasterizer's per-field images ``< 1``): adds ``_1`` / ``_2``
        junction counts, orientation errors (each against its own field) and spacings.
        The junction counts of a skeleton of such a mask are approximate: furrows of one field
        that run side by side within a texel or two merge in it (see ``touches`` in
        :func:`segment_topology`), and look like junctions.
    segments : pair of (k, 6) float or None, optional
        The rasterizer's complete per-field segment records
        (:attr:`~skinviz.wrinkles.furrows.FurrowResult.segments`; ``None`` for a field whose records were
        truncated): the ``_1`` / ``_2`` junction counts become the exact topology of the centre
        lines (:func:`segment_topology`; also ``self_crossings_k``, ``border_ends_k`` and, with
        ``ids``, ``touches_k``), and ``topology_exact`` is 1 (0 when they come from skeletons).
    ids : pair of (H, W) int or None, optional
        The rasterizer's per-field centre-line furrow ids (with ``segments``: ``touches_k``).
    periodic : bool
        The grid wraps in ``s`` (cylindrical mappings; used with ``segments``).
    region : (H, W) bool, optional
        Texels that belong to the surface (the mesh's projection); default all.
    texel_size_mm : float, optional
        Millimetres per texel: fills the ``_mm`` / ``_mm2`` / ``per_mm2`` entries (NaN otherwise).
    threshold : float or "otsu"
        Furrow texels are ``height < threshold``.
    sigma, rho : float
        Structure-tensor derivative and integration scales (texels).
    merge_px, prune_px : float, optional
        Junction merge distance and spur length; default from the mean furrow width ``w``:
        ``max(2, 1.5 w)`` (skeleton pixels) and ``max(3, 1.5 w)``.
    border_px : int
        Features (ends, junctions) closer than this to the region's or the image's edge are ignored.
    min_cell_px : int
        Smaller closed cells are ignored (specks between crossing furrows).
    max_spacing : float, optional
        Longest walk for the spacing (default a quarter of the shorter image side, at most 256).
    max_samples : int
        Centre-line pixels sampled for orientation and spacing (evenly strided; deterministic).
    solidity_min, quad_min, tri_max : float
        The diamond test's thresholds.

    Returns
    -------
    dict
        Flat ``{name: float or int}``; NaN where a statistic is undefined (no cells, no fields).
    """
    h = np.asarray(height, dtype=np.float64)
    if h.ndim != 2:
        raise ValueError(f"height has shape {h.shape}; expected (H, W)")
    shape = h.shape
    H, W = shape
    if region is None:
        region = np.ones(shape, dtype=bool)
    else:
        region = np.asarray(region, dtype=bool)
        if region.shape != shape:
            raise ValueError(f"region has shape {region.shape}; expected {shape}")
    f1 = _check_field("field1", field1, shape)
    f2 = _check_field("field2", field2, shape)
    if masks is not None:
        if len(masks) != 2:
            raise ValueError("masks must be a pair (mask of field 1, mask of field 2)")
        masks = tuple(np.asarray(m, dtype=bool) & region for m in masks)  # type: ignore[assignment]
        for k, m in enumerate(masks, 1):
            if m.shape != shape:
                raise ValueError(f"masks[{k - 1}] has shape {m.shape}; expected {shape}")
    mm = float(texel_size_mm) if texel_size_mm is not None else math.nan
    if max_spacing is None:
        max_spacing = float(min(256, max(8, min(H, W) // 4)))

    mask = furrow_mask(h, threshold, region)
    n_region = int(np.count_nonzero(region))
    n_furrow = int(np.count_nonzero(mask))
    out: dict[str, float | int] = {
        "region_px": n_region,
        "coverage": n_furrow / n_region if n_region else 0.0,
    }
    valid = np.pad(region, 1, constant_values=False)
    if border_px > 0:
        valid = ndi.binary_erosion(valid, structure=_EIGHT, iterations=border_px)
    valid = valid[1:-1, 1:-1]

    def analyse(m: np.ndarray, img: np.ndarray, fields: list[np.ndarray], suffix: str, need_cells: bool):
        sk0 = skeletonize(m)
        n_sk0 = int(np.count_nonzero(sk0))
        length = skeleton_length(sk0)
        width = int(np.count_nonzero(m)) / length if length > 0 else 0.0
        mp = max(2.0, 1.5 * width) if merge_px is None else float(merge_px)
        pp = max(3.0, 1.5 * width) if prune_px is None else float(prune_px)
        sk = _prune(sk0, pp, mp)
        jn = junctions(sk, merge_px=mp, valid=valid)
        res: dict[str, float | int] = {
            f"endpoints{suffix}": jn["endpoints"],
            f"t_junctions{suffix}": jn["t_junctions"],
            f"crossings{suffix}": jn["crossings"],
            f"junctions_other{suffix}": jn["junctions_other"],
        }
        theta, coh = structure_orientation(img, sigma=sigma, rho=rho)
        away = sk & valid
        if jn["zone"].any():
            away &= ~ndi.binary_dilation(jn["zone"], structure=_disk(1 + rho))
        pix = np.argwhere(away)
        if len(pix) > max_samples:
            pix = pix[np.linspace(0, len(pix) - 1, max_samples).astype(np.int64)]
        th = theta[pix[:, 0], pix[:, 1]] if len(pix) else np.empty(0)
        if fields:
            errs = np.stack([_axial_error(th, f[pix[:, 0], pix[:, 1]]) for f in fields], 0) if len(pix) else \
                np.empty((1, 0))
            with np.errstate(all="ignore"):
                e = np.nanmin(errs, axis=0) if errs.shape[1] and not np.all(np.isnan(errs)) else np.empty(0)
            e = e[np.isfinite(e)] if e.size else e
            res[f"orientation_error_mean_deg{suffix}"] = _mean(e)
            res[f"orientation_error_p90_deg{suffix}"] = _pct(e, 90)
        else:
            res[f"orientation_error_mean_deg{suffix}"] = math.nan
            res[f"orientation_error_p90_deg{suffix}"] = math.nan
        res[f"coherence_mean{suffix}"] = _mean(coh[pix[:, 0], pix[:, 1]]) if len(pix) else math.nan
        sp = _spacing_samples(sk, theta, region, pix, max_spacing=max_spacing)
        spacing = float(np.median(sp)) if sp.size else math.nan
        res[f"spacing_px{suffix}"] = spacing
        res[f"spacing_mm{suffix}"] = spacing * mm
        res[f"width_px{suffix}"] = width
        if suffix == "":
            res["skeleton_px"] = n_sk0
        return res

    fields = [f for f in (f1, f2) if f is not None]
    out.update(analyse(mask, np.where(region, h, 1.0), fields, "", True))
    if masks is not None:
        for k, (m, f) in enumerate(zip(masks, (f1, f2)), 1):
            out.update(analyse(m, np.where(m, 0.0, 1.0), [f] if f is not None else [], f"_{k}", False))
    if masks is not None or segments is not None:
        exact = segments is not None and len(segments) == 2 and all(sg is not None for sg in segments)
        if segments is not None:
            if len(segments) != 2:
                raise ValueError("segments must be a pair (records of field 1, records of field 2)")
            for k, sg in enumerate(segments, 1):
                if sg is None:
                    continue
                idk = None if ids is None else ids[k - 1]
                if idk is not None and np.shape(idk) != shape:
                    raise ValueError(f"ids[{k - 1}] has shape {np.shape(idk)}; expected {shape}")
                topo = segment_topology(sg, shape, periodic=periodic, valid=valid, ids=idk)
                for key in ("endpoints", "t_junctions", "crossings", "junctions_other", "self_crossings",
                            "border_ends", "touches"):
                    if key in topo:
                        out[f"{key}_{k}"] = topo[key]
        out["topology_exact"] = int(exact)

    labels, n_cells = closed_cells(mask, region, min_cell_px=min_cell_px)
    areas, diamond = _cell_stats(labels, n_cells, solidity_min=solidity_min, quad_min=quad_min, tri_max=tri_max)
    area_mm2 = n_region * mm * mm
    out.update({
        "cells_count": n_cells,
        "cells_per_mm2": n_cells / area_mm2 if area_mm2 > 0 else math.nan,
        "cell_area_mean_px": _mean(areas),
        "cell_area_median_px": _pct(areas, 50),
        "cell_area_p10_px": _pct(areas, 10),
        "cell_area_p90_px": _pct(areas, 90),
        "cell_area_mean_mm2": _mean(areas) * mm * mm,
        "cell_area_median_mm2": _pct(areas, 50) * mm * mm,
        "cell_area_p10_mm2": _pct(areas, 10) * mm * mm,
        "cell_area_p90_mm2": _pct(areas, 90) * mm * mm,
        "diamond_fraction": float(diamond.mean()) if n_cells else math.nan,
    })
    return out


def field_texel_images(tex: Any, prepared: Any = None) -> tuple[np.ndarray, np.ndarray]:
    """Both fields of ``tex`` interpolated at every texel centre: two (H, W, 2) float64 images."""
    from skinviz.wrinkles.furrows import interpolate_vertex_values, prepare_mesh

    prep = prepared if prepared is not None else prepare_mesh(tex)
    return interpolate_vertex_values(prep, tex.d1), interpolate_vertex_values(prep, tex.d2)


def segment_capacity(width: int, height: int) -> int:
    """Segment records to ask the rasterizer for (``record_segments``) so that a pattern's are
    all kept: one per 8 texels (a dense 1024 pattern has about one per 70), at most 2**21."""
    return int(max(4096, min(int(width) * int(height) // 8, 1 << 21)))


def measure_furrows(tex: Any, res: Any, *, field_images: tuple[np.ndarray, np.ndarray] | None = None,
                    prepared: Any = None, **kwargs: Any) -> dict[str, float | int]:
    """:func:`pattern_metrics` of a generated pattern, with the rasterizer's per-field data.

    ``res`` is a :class:`~skinviz.wrinkles.furrows.FurrowResult` of ``rasterize_furrows(prep, params,
    keep_fields=True, record_segments=segment_capacity(W, H))``: its per-field images give the
    masks (``< 1``), its segment records (when complete) and centre-line ids the exact per-field
    topology. ``field_images`` are the fields interpolated over the texels (computed when not
    given, with ``prepared``, the texture's :class:`~skinviz.wrinkles.furrows.PreparedMesh`);
    other keyword arguments go to :func:`pattern_metrics`.
    """
    if field_images is None:
        field_images = field_texel_images(tex, prepared)
    fields = res.fields
    masks = tuple(f < 1.0 for f in fields) if fields[0] is not None and fields[1] is not None else None
    segs: list[np.ndarray | None] = [None, None]
    per_field = res.stats.get("fields", {})
    for k in (1, 2):
        sg = res.segments[k - 1]
        n = per_field.get(str(k), {}).get("segments")
        if sg is not None and n is not None and len(sg) >= n:  # complete records only
            segs[k - 1] = sg
    have_segs = any(sg is not None for sg in segs)
    return pattern_metrics(res.height0, field1=field_images[0], field2=field_images[1], masks=masks,
                           segments=tuple(segs) if have_segs else None,  # type: ignore[arg-type]
                           ids=res.ids if res.ids[0] is not None else None, periodic=bool(tex.periodic),
                           region=res.faceid >= 0, **kwargs)


# --------------------------------------------------------------------------------- claims ---

def _num(metrics: dict, key: str) -> float:
    v = metrics.get(key)
    if v is None:
        return math.nan
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def thesis_claims(metrics: dict, *, max_orientation_p90_deg: float = 15.0, min_diamond_fraction: float = 0.5,
                  min_t_per_crossing: float = 10.0) -> dict[str, Any]:
    """Whether the thesis's three claims (sec. 2 / 6) hold, from :func:`pattern_metrics`'s output.

    1. ``orientation``: furrows run along the local directions: the 90th percentile of the
       orientation error is at most ``max_orientation_p90_deg`` (per field, against its own field,
       the worse of the two, when per-field values are there; else the merged image's).
    2. ``diamonds``: most closed cells are roughly diamond-shaped: ``diamond_fraction`` is
       above ``min_diamond_fraction``.
    3. ``t_junctions``: an intersection of two furrows of the same field is the endpoint of one of
       them: summed over the fields, T-junctions are more than zero and at least
       ``min_t_per_crossing`` times the crossings. Needs the per-field counts (``_1`` / ``_2``);
       ``exact`` says whether they are the rasterizer's topology (``topology_exact``) or come
       from skeletons of the per-field masks. Crossings include a furrow crossing itself (it can
       loop around a singular point of its field); ``self_crossings`` and ``touches`` are given
       when known.

    Returns
    -------
    dict
        One entry per claim: ``holds`` (True, False, or None when the numbers are missing), the
        numbers it rests on, the ``threshold`` and a one-line ``text``; and ``all`` (True only
        when all three hold). JSON-safe (no NaN or infinity: None).
    """
    def clean(v: float) -> float | None:
        return None if not math.isfinite(v) else v

    # 1. orientation
    per = [_num(metrics, f"orientation_error_p90_deg_{k}") for k in (1, 2)]
    per_mean = [_num(metrics, f"orientation_error_mean_deg_{k}") for k in (1, 2)]
    if all(math.isfinite(v) for v in per):
        p90, mean, source = max(per), max(per_mean), "per field"
    else:
        p90, mean, source = (_num(metrics, "orientation_error_p90_deg"), _num(metrics, "orientation_error_mean_deg"),
                             "merged image")
    ok1 = None if not math.isfinite(p90) else bool(p90 <= max_orientation_p90_deg)
    text1 = ("orientation error unknown (no direction fields)" if ok1 is None else
             f"orientation error p90 {p90:.1f} deg (mean {mean:.1f}, {source}) "
             f"{'<=' if ok1 else '>'} {max_orientation_p90_deg:g} deg")
    c1 = {"holds": ok1, "p90_deg": clean(p90), "mean_deg": clean(mean), "source": source,
          "threshold": max_orientation_p90_deg, "text": text1}
    # 2. diamonds
    frac, cells = _num(metrics, "diamond_fraction"), _num(metrics, "cells_count")
    ok2 = None if not math.isfinite(frac) else bool(frac > min_diamond_fraction)
    text2 = ("no closed cells" if ok2 is None else
             f"diamond fraction {frac:.2f} of {int(cells) if math.isfinite(cells) else '?'} closed cells "
             f"{'>' if ok2 else '<='} {min_diamond_fraction:g}")
    c2 = {"holds": ok2, "diamond_fraction": clean(frac), "cells": None if not math.isfinite(cells) else int(cells),
          "threshold": min_diamond_fraction, "text": text2}
    # 3. T-junctions within a field, not crossings
    tj = [_num(metrics, f"t_junctions_{k}") for k in (1, 2)]
    cr = [_num(metrics, f"crossings_{k}") for k in (1, 2)]
    exact = bool(_num(metrics, "topology_exact") == 1)
    if all(math.isfinite(v) for v in tj + cr):
        T, X = int(sum(tj)), int(sum(cr))
        ok3: bool | None = bool(T > 0 and T >= min_t_per_crossing * X)
        ratio = T / X if X else None
        text3 = (f"per field {T} T-junctions vs {X} crossings "
                 f"({'no crossings' if X == 0 else f'{ratio:.1f} per crossing'}; "
                 f"{'exact topology' if exact else 'skeletons'}) "
                 f"{'>=' if ok3 else '<'} {min_t_per_crossing:g} per crossing")
        selfx = [_num(metrics, f"self_crossings_{k}") for k in (1, 2)]
        if X and all(math.isfinite(v) for v in selfx):
            text3 += f"; {int(sum(selfx))} of the crossings are a furrow crossing itself"
        touches = [_num(metrics, f"touches_{k}") for k in (1, 2)]
        if all(math.isfinite(v) for v in touches):
            text3 += f"; {int(sum(touches))} touches (furrows of a field side by side, not meeting)"
    else:
        T = X = None  # type: ignore[assignment]
        ok3, ratio, text3 = None, None, "per-field junction counts unknown (needs the per-field data)"
    c3 = {"holds": ok3, "t_junctions": T, "crossings": X, "t_per_crossing": ratio, "exact": exact,
          "threshold": min_t_per_crossing, "text": text3}
    for key in ("self_crossings", "touches"):
        if all(f"{key}_{k}" in metrics for k in (1, 2)):
            c3[key] = int(metrics[f"{key}_1"]) + int(metrics[f"{key}_2"])
    claims = {"orientation": c1, "diamonds": c2, "t_junctions": c3}
    claims["all"] = all(c["holds"] is True for c in claims.values())  # type: ignore[index]
    return claims


_CLAIM_TITLES = {
    "orientation": "(1) furrows run along the local directions",
    "diamonds": "(2) most closed cells are roughly diamond-shaped",
    "t_junctions": "(3) same-field intersections are T-junctions",
}


def format_claims(claims: dict[str, Any]) -> str:
    """The claims of :func:`thesis_claims` as text, one line each."""
    lines = []
    for key, title in _CLAIM_TITLES.items():
        c = claims[key]
        verdict = {True: "HOLDS", False: "FAILS", None: "UNKNOWN"}[c["holds"]]
        lines.append(f"{title}: {verdict}: {c['text']}")
    return "\n".join(lines)


def read_height_image(path: str) -> np.ndarray:
    """(H, W) float64 in [0, 1] from an image file (first channel; OpenImageIO reads every format)."""
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise OSError(f"cannot read {path}: {oiio.geterror()}")
    try:
        img = inp.read_image(format="float")
    finally:
        inp.close()
    if img is None:
        raise OSError(f"cannot read {path}")
    img = np.asarray(img, dtype=np.float64)
    if img.ndim == 3:
        img = img[..., 0]
    return img
