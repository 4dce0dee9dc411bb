"""Exact per-field topology of a generated pattern from the rasterizer's segment records: true
segment crossings and T-junctions (a furrow that ended on another of its field)."""
from __future__ import annotations

from typing import Any

import numpy as np
from scipy import ndimage as ndi

from skinviz.analysis.metrics.skeleton import _EIGHT, _disk, dilate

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


def _candidate_pairs(lo: np.ndarray, hi: np.ndarray, W: int, periodic: bool
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pairs of segments whose bounding boxes ``[lo, hi]`` (m, 2) overlap, each pair once.

    A uniform grid hash: every segment is entered in the cells its box covers, pairs are formed
    within each cell, and a pair is kept only in the cell that holds the lower-left corner of the
    two boxes' intersection (so it is found once, with no sort of the pairs). Returns ``(a, b,
    shift)``: indices into the rows, and the multiple of ``W`` that brings ``b`` into ``a``'s period
    (0 unless ``periodic``: by their midpoints).
    """
    m = len(lo)
    ext = np.maximum(hi - lo, 0.0).max(axis=1)
    g = max(2.0 * float(np.median(ext)), 0.5)
    if periodic:
        ncols = max(1, int(W // g))
        g = W / ncols
    ix0, ix1 = np.floor(lo[:, 0] / g).astype(np.int64), np.floor(hi[:, 0] / g).astype(np.int64)
    iy0, iy1 = np.floor(lo[:, 1] / g).astype(np.int64), np.floor(hi[:, 1] / g).astype(np.int64)
    nx = ix1 - ix0 + 1
    if periodic:
        nx = np.minimum(nx, ncols)
    ny = iy1 - iy0 + 1
    cnt = nx * ny
    total = int(cnt.sum())
    seg = np.repeat(np.arange(m), cnt)
    k = np.arange(total) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    cx = ix0[seg] + k % nx[seg]
    cy = iy0[seg] + k // nx[seg] - iy0.min()
    if periodic:
        cx, span = np.mod(cx, ncols), ncols
    else:
        cx, span = cx - ix0.min(), int(ix1.max() - ix0.min() + 1)
    cell = cy * span + cx
    order = np.argsort(cell, kind="stable")
    cell, seg = cell[order], seg[order]
    # pairs of entries within each cell: entry e with every later entry of its cell
    starts = np.flatnonzero(np.r_[True, cell[1:] != cell[:-1]])
    ends = np.r_[starts[1:], total]
    end_e = np.repeat(ends, np.diff(np.r_[starts, total]))
    later = end_e - np.arange(total) - 1
    first = np.repeat(np.arange(total), later)
    second = first + 1 + (np.arange(len(first)) - np.repeat(np.cumsum(later) - later, later))
    a, b, c = seg[first], seg[second], cell[first]
    if periodic:
        mid = 0.5 * (lo[:, 0] + hi[:, 0])
        turns = np.round((mid[a] - mid[b]) / W).astype(np.int64)
        shift = turns * float(W)
    else:
        turns = np.zeros(len(a), dtype=np.int64)
        shift = np.zeros(len(a))
    # the box intersection's lower-left corner, in cells (from the cells the boxes were entered in)
    ccx = np.where(lo[a, 0] >= lo[b, 0] + shift, ix0[a], ix0[b] + turns * (ncols if periodic else 0))
    ccy = np.where(lo[a, 1] >= lo[b, 1], iy0[a], iy0[b]) - iy0.min()
    ccx = np.mod(ccx, ncols) if periodic else ccx - ix0.min()
    tol = 1e-9 * (1.0 + float(ext.max()))
    keep = ((ccy * span + ccx == c)
            & (lo[a, 0] <= hi[b, 0] + shift + tol) & (lo[b, 0] + shift <= hi[a, 0] + tol)
            & (lo[a, 1] <= hi[b, 1] + tol) & (lo[b, 1] <= hi[a, 1] + tol))
    return a[keep], b[keep], shift[keep]


def _segment_crossings(segs: np.ndarray, W: int, periodic: bool, *, t_tol: float
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Proper intersections of the segments of one field that are not a T-junction.

    Returns the indices ``(a, b)`` of the crossing segment pairs and the crossing points (n, 2)
    in ``(s, t)``. Segments that share an end point (consecutive ones of a half, the first ones of
    the two halves at the seed) do not intersect properly; the last segment of a half that ended
    on another furrow (code 1) stops within the hit pixel, so it may cut the other furrow's centre
    line by up to a pixel: an intersection within ``t_tol`` texels of its end is that T-junction.
    Candidate pairs come from a grid hash of the segments' bounding boxes
    (:func:`_candidate_pairs`); the result is that of testing every pair.
    """
    empty = (np.empty(0, np.int64), np.empty(0, np.int64), np.empty((0, 2)))
    P, Q = segs[:, 0:2], segs[:, 2:4]
    ok = np.all(np.isfinite(segs[:, :4]), axis=1)
    if np.count_nonzero(ok) < 2:
        return empty
    L = np.hypot(Q[:, 0] - P[:, 0], Q[:, 1] - P[:, 1])
    if not float(L[ok].max()) > 0:
        return empty
    idx = np.flatnonzero(ok)
    ca, cb, shift = _candidate_pairs(np.minimum(P[idx], Q[idx]), np.maximum(P[idx], Q[idx]), W, periodic)
    if ca.size == 0:
        return empty
    a, b = idx[ca], idx[cb]
    pa, da = P[a], Q[a] - P[a]
    pb, db = P[b].copy(), Q[b] - P[b]
    pb[:, 0] += shift  # b in the period of a
    den = da[:, 0] * db[:, 1] - da[:, 1] * db[:, 0]
    w = pb - pa
    with np.errstate(divide="ignore", invalid="ignore"):
        u = (w[:, 0] * db[:, 1] - w[:, 1] * db[:, 0]) / den
        v = (w[:, 0] * da[:, 1] - w[:, 1] * da[:, 0]) / den
    eps = 1e-9
    hit = ((np.abs(den) > 1e-12 * np.maximum(L[a] * L[b], 1e-300))
           & (u > eps) & (u < 1 - eps) & (v > eps) & (v < 1 - eps))
    end = segs[:, 5]
    u, v = np.where(hit, u, 0.5), np.where(hit, v, 0.5)  # (parallel or zero-length pairs: no hit)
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
        drop[lab[dilate(tees, _disk(radius))]] = True
    inside = np.zeros(n + 1, dtype=bool)
    inside[lab[valid & contact]] = True
    return int(np.count_nonzero(inside & ~drop))
