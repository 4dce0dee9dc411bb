"""The region of the skin a sweep's contact sheets show: one square of the texture that the
render's view sees, and the box of the render that shows that same piece of surface.

A point's worker calls :func:`view_region` after its first render, with the render's camera
(world to normalized device coordinates) and depth buffer: the texels whose surface point is in
front (not hidden, inside the view) are the visible skin; the square window of the texture most
covered by visible skin (:func:`best_window`) is the height tiles' crop, and the surface points of
its visible texels, projected, give the render tile's box. Both go into ``result.json`` as
``region``, so the report crops every tile of one point to the same piece of skin.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["texel_points", "best_window", "project", "view_region"]

#: Texels along the longer side of the texture that :func:`view_region` samples at most.
SAMPLES = 384
#: Depth (of the 0-1 depth buffer) a texel's surface point may lie behind the nearest surface at
#: its pixel and still count as seen there.
DEPTH_TOLERANCE = 0.01


def texel_points(tex: Any, faceid: np.ndarray, points: np.ndarray,
                 step: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The surface point under every texel centre (every ``step``-th row and column) that lies in
    a texture face.

    Parameters
    ----------
    tex : TextureMesh
        ``uv``, ``faces``, ``width``, ``height``, ``periodic``.
    faceid : (H, W) int
        Painter's-order texture face of each texel (negative: none).
    points : (Vt, 3) float
        Object-space position of each texture vertex (a :class:`~skinviz.render.arrays.SkinScene`'s
        ``points``).
    step : int
        Take every ``step``-th texel of every ``step``-th row.

    Returns
    -------
    rows, cols : (N,) int
        The texels (row 0 at the top).
    pos : (N, 3) float64
        Their surface points: the texel centre's barycentric coordinates in its face, applied to
        the face's corners.
    """
    H, W = faceid.shape
    rows, cols = np.nonzero(faceid[::step, ::step] >= 0)
    rows, cols = rows * step, cols * step
    f = faceid[rows, cols].astype(np.int64)
    tri = np.asarray(tex.faces, dtype=np.int64)[f]
    uv = np.asarray(tex.uv, dtype=np.float64)[tri]  # (N, 3, 2)
    s = cols + 0.5
    t = H - rows - 0.5
    if tex.periodic:  # the seam's duplicated corners have s + width: take the copy of s nearest the face
        s = s + W * np.round((uv[:, :, 0].mean(axis=1) - s) / W)
    a, b, c = uv[:, 0], uv[:, 1], uv[:, 2]
    v0, v1 = b - a, c - a
    d = np.stack([s - a[:, 0], t - a[:, 1]], axis=1)
    den = v0[:, 0] * v1[:, 1] - v1[:, 0] * v0[:, 1]
    den = np.where(np.abs(den) < 1e-300, 1e-300, den)
    l1 = (d[:, 0] * v1[:, 1] - v1[:, 0] * d[:, 1]) / den
    l2 = (v0[:, 0] * d[:, 1] - d[:, 0] * v0[:, 1]) / den
    bary = np.clip(np.stack([1 - l1 - l2, l1, l2], axis=1), 0.0, 1.0)
    bary /= bary.sum(axis=1, keepdims=True)
    corners = np.asarray(points, dtype=np.float64)[tri]  # (N, 3, 3)
    return rows, cols, np.einsum("nk,nkj->nj", bary, corners)


def best_window(skin: np.ndarray, frac: float = 1 / 3) -> tuple[int, int, int]:
    """The square window (side ``frac`` of the shorter side) most covered by ``skin``:
    ``(x0, y0, side)`` in texels. Of the windows whose least-covered quarter is the most covered
    (those within 2 % of the best), the one nearest the image's centre."""
    H, W = skin.shape
    side = min(max(8, int(round(min(H, W) * frac))), H, W)
    ii = np.pad(np.asarray(skin, dtype=np.float64).cumsum(0).cumsum(1), ((1, 0), (1, 0)))
    step = max(1, side // 8)
    q = max(1, side // 2)
    best: list[tuple[float, float, int, int]] = []
    for y in range(0, H - side + 1, step):
        for x in range(0, W - side + 1, step):
            s = min((ii[y0 + q, x0 + q] - ii[y0, x0 + q] - ii[y0 + q, x0] + ii[y0, x0]) / (q * q)
                    for y0 in (y, y + q) for x0 in (x, x + q))
            best.append((s, math.hypot(x + side / 2 - W / 2, y + side / 2 - H / 2), x, y))
    top = max(b[0] for b in best)
    _, _, x, y = min((b for b in best if b[0] >= 0.98 * top), key=lambda b: b[1])
    return x, y, side


def project(matrix: np.ndarray, pos: np.ndarray, size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Points through a camera: ``matrix`` (4, 4) world to normalized device coordinates (VTK's
    composite projection), ``size`` the image's ``(width, height)``.

    Returns
    -------
    xy : (N, 2) float64
        Image coordinates in pixels: column, row from the top (pixel ``(c, r)`` covers
        ``[c, c + 1] x [r, r + 1]``).
    depth : (N,) float64
        Depth-buffer values (0 near, 1 far).
    """
    w, h = size
    hom = np.c_[np.asarray(pos, dtype=np.float64), np.ones(len(pos))] @ np.asarray(matrix, dtype=np.float64).T
    ndc = hom[:, :3] / hom[:, 3:4]
    xy = np.stack([(ndc[:, 0] + 1) * 0.5 * w, (1 - ndc[:, 1]) * 0.5 * h], axis=1)
    return xy, (ndc[:, 2] + 1) * 0.5


def view_region(tex: Any, faceid: np.ndarray, points: np.ndarray, matrix: np.ndarray, depth: np.ndarray,
                frac: float = 1 / 3) -> dict[str, Any] | None:
    """The texture square the render sees best and the render box that shows it.

    Parameters
    ----------
    tex, faceid, points
        As for :func:`texel_points`.
    matrix : (4, 4) float
        The render's camera, world to normalized device coordinates.
    depth : (h, w) float
        The render's depth buffer (0 near, 1 far; 1 where nothing is drawn), row 0 at the top.
    frac : float
        The crop's side as a fraction of the texture's shorter side.

    Returns
    -------
    dict or None
        ``crop``: ``[x0, y0, side]`` as fractions of the texture's width, height and shorter side;
        ``render_box``: ``[x0, y0, side]`` as fractions of the render's width, height and shorter
        side; ``centre_texel``: the crop's centre texel (row, column; the seen texel nearest the
        crop's centre); ``centre_px``: where its surface point is in the render (column, row);
        ``visible``: the fraction of the crop's texels seen. ``None`` when the
        render sees no texel.
    """
    H, W = faceid.shape
    h, w = depth.shape
    k = max(1, int(math.ceil(max(H, W) / SAMPLES)))
    rows, cols, pos = texel_points(tex, faceid, points, k)
    if not len(rows):
        return None
    xy, z = project(matrix, pos, (w, h))
    px = np.floor(xy).astype(np.int64)
    inside = (px[:, 0] >= 0) & (px[:, 0] < w) & (px[:, 1] >= 0) & (px[:, 1] < h)
    seen = np.zeros(len(rows), dtype=bool)
    ins = np.nonzero(inside)[0]
    seen[ins] = z[ins] <= depth[px[ins, 1], px[ins, 0]] + DEPTH_TOLERANCE
    if not seen.any():
        return None
    skin = np.zeros(((H + k - 1) // k, (W + k - 1) // k), dtype=bool)
    skin[rows[seen] // k, cols[seen] // k] = True
    x0, y0, side = (v * k for v in best_window(skin, frac))
    side = min(side, H - y0, W - x0)
    inwin = seen & (cols >= x0) & (cols < x0 + side) & (rows >= y0) & (rows < y0 + side)
    if not inwin.any():
        return None
    # the crop's centre texel (or the seen texel nearest it) and the texels of the crop within
    # the crop's surface half-diagonal of its surface point: one piece of skin, not the other
    # charts of an atlas that the square may also hold
    cy, cx = y0 + side / 2, x0 + side / 2
    cand = np.nonzero(inwin)[0]
    c = cand[np.argmin((rows[cand] + 0.5 - cy) ** 2 + (cols[cand] + 0.5 - cx) ** 2)]
    reach = 0.75 * side * float(getattr(tex, "texel_size", 1.0) or 1.0)
    near = inwin & (np.linalg.norm(pos - pos[c], axis=1) <= reach)
    pts = xy[near]
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre = xy[c]
    half = max(4.0, float(np.abs(np.r_[centre - lo, hi - centre]).max()))  # the box covers those texels
    return {"crop": [x0 / W, y0 / H, side / min(H, W)],
            "render_box": [max(0.0, float(centre[0]) - half) / w, max(0.0, float(centre[1]) - half) / h,
                           min(2 * half, min(w, h)) / min(w, h)],
            "centre_px": [float(centre[0]), float(centre[1])],
            "centre_texel": [int(rows[c]), int(cols[c])],
            "visible": float(inwin.sum()) / float(max(1, (faceid[y0:y0 + side:k, x0:x0 + side:k] >= 0).sum()))}
