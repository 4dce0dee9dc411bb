"""Closed cells between furrows: labelling, convex hulls, lattice-point counts and the diamond /
triangle shape classification."""
from __future__ import annotations

import math

import numpy as np
from scipy import ndimage as ndi

from skinviz.analysis.metrics.skeleton import _FOUR, dilate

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
        open_[lab[dilate(outside, _FOUR)]] = True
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
    return _hull_of([(p[0], p[1]) for p in pts.tolist()])


def _lattice_count(hull: np.ndarray) -> float:
    """Pixel centres inside or on a convex lattice polygon (Pick: A + B/2 + 1)."""
    n = len(hull)
    if n == 0:
        return 0.0
    pts = [(int(round(x)), int(round(y))) for x, y in np.asarray(hull).tolist()]
    if n < 3:
        return float(1 + sum(math.gcd(abs(q[0] - p[0]), abs(q[1] - p[1])) for p, q in zip(pts, pts[1:])))
    area2 = 0
    b = 0
    for (x0, y0), (x1, y1) in zip(pts, pts[1:] + pts[:1]):
        area2 += x0 * y1 - y0 * x1
        b += math.gcd(abs(x1 - x0), abs(y1 - y0))
    return 0.5 * abs(area2) + b / 2 + 1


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
    xl, yl = x.tolist(), y.tolist()
    area = 0.5 * sum(xl[i - 1] * yl[i] - yl[i - 1] * xl[i] for i in range(n))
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


def _cell_points(labels: np.ndarray, n: int) -> list[list[tuple[int, int]]]:
    """Pixel centres ``(col, -row)`` of each cell 1..n, in row-major order (one sort for all)."""
    flat = np.asarray(labels).ravel()
    idx = np.flatnonzero(flat)
    idx = idx[np.argsort(flat[idx], kind="stable")]
    W = labels.shape[1]
    xs, ys = (idx % W).tolist(), (-(idx // W)).tolist()
    ends = np.cumsum(np.bincount(flat[idx], minlength=n + 1)[1:]).tolist()
    out, start = [], 0
    for end in ends:
        out.append(list(zip(xs[start:end], ys[start:end])))
        start = end
    return out


def _hull_of(points: list[tuple[float, float]]) -> np.ndarray:
    """:func:`_hull` of distinct points given as a list of ``(x, y)``: sorted by ``x``, then ``y``,
    then the lower and upper chains."""
    if len(points) < 3:
        return np.array(points, dtype=np.float64).reshape(-1, 2)
    ps = sorted(points)  # a cell's few points: plain numbers

    def half(seq):
        h: list = []
        for p in seq:
            while len(h) >= 2 and ((h[-1][0] - h[-2][0]) * (p[1] - h[-2][1])
                                   - (h[-1][1] - h[-2][1]) * (p[0] - h[-2][0])) <= 0:
                h.pop()
            h.append(p)
        return h

    lower = half(ps)
    upper = half(ps[::-1])
    return np.array(lower[:-1] + upper[:-1], dtype=np.float64)


def _shapes(hulls: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """:func:`cell_shape`'s quadrilateral and triangle fractions of many hulls, those of a size
    at a time (the same arithmetic, element by element)."""
    quad = np.zeros(len(hulls))
    tri = np.zeros(len(hulls))
    by_size: dict[int, list[int]] = {}
    for i, h in enumerate(hulls):
        if len(h) >= 3:
            by_size.setdefault(len(h), []).append(i)
    for n, ids in by_size.items():
        step = max(1, (1 << 20) // (n * n * n))
        for j in range(0, len(ids), step):
            part = ids[j:j + step]
            hs = np.stack([hulls[i] for i in part])
            area = np.array([0.5 * sum(xl[i - 1] * yl[i] - yl[i - 1] * xl[i] for i in range(n))
                             for xl, yl in ((h[:, 0].tolist(), h[:, 1].tolist()) for h in hs)])
            x, y = hs[:, :, 0], hs[:, :, 1]
            dx = x[:, None, :] - x[:, :, None]
            dy = y[:, None, :] - y[:, :, None]
            S = 0.5 * (dx[:, :, :, None] * dy[:, :, None, :] - dy[:, :, :, None] * dx[:, :, None, :])
            t = np.abs(S).max(axis=(1, 2, 3))
            q = (np.clip(S, 0, None).max(axis=2) + np.clip(-S, 0, None).max(axis=2)).max(axis=(1, 2))
            ok = area > 0
            safe = np.where(ok, area, 1.0)
            quad[part] = np.where(ok, q / safe, 0.0)
            tri[part] = np.where(ok, t / safe, 0.0)
    return quad, tri


def _cell_stats(labels: np.ndarray, n: int, *, solidity_min: float, quad_min: float, tri_max: float
                ) -> tuple[np.ndarray, np.ndarray]:
    """Per cell: area in texels and whether it is diamond-shaped."""
    areas = np.bincount(labels.ravel(), minlength=n + 1)[1:].astype(np.float64)
    shaped, hulls = [], []
    for k, pts in enumerate(_cell_points(labels, n)):
        hull = _hull_of(pts)
        if len(hull) < 3 or areas[k] / _lattice_count(hull) < solidity_min:
            continue
        shaped.append(k)
        hulls.append(_simplify(hull, 24))
    diamond = np.zeros(n, dtype=bool)
    if shaped:
        q, t = _shapes(hulls)
        diamond[shaped] = (q >= quad_min) & (t <= tri_max)
    return areas, diamond


def _cell_stats_reference(labels: np.ndarray, n: int, *, solidity_min: float, quad_min: float, tri_max: float
                          ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_cell_stats` cell by cell with :func:`cell_shape` (its definition, for the tests)."""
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


def shared_cell_areas(labels: np.ndarray, n: int, mask: np.ndarray, max_dist: float) -> np.ndarray:
    """Area (texels) of each closed cell with the furrow area shared out among its neighbours.

    Every furrow texel within ``max_dist`` texels of a closed cell (the furrow's width: the
    furrows between cells) goes to the nearest cell, so the cells tile the skin they enclose and
    ``1 / mean area`` is the cell density of that skin (furrows included), not of the cells alone.

    Returns (n,) int64 areas of cells 1..n.
    """
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    dist, (ir, ic) = ndi.distance_transform_edt(labels == 0, return_indices=True)
    near = labels[ir, ic]
    take = (labels > 0) | (np.asarray(mask, dtype=bool) & (dist <= max_dist))
    return np.bincount(near[take].ravel(), minlength=n + 1)[1:].astype(np.int64)
