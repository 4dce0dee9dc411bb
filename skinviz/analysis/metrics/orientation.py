"""Orientation and spacing of the furrows: the structure tensor's direction against the fields, and
the centre-to-centre spacing along the local normal."""
from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy import ndimage as ndi

from skinviz.wrinkles import _furrows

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
    h = np.ascontiguousarray(height, dtype=np.float64)
    if h.ndim != 2:
        raise ValueError(f"height has shape {h.shape}; expected (H, W)")
    g_col = _gaussian(h, sigma, (0, 1))
    g_row = _gaussian(h, sigma, (1, 0))
    return _orientation(g_col, g_row, lambda a: _gaussian(a, rho, (0, 0)))


def _structure_orientation_reference(height: np.ndarray, *, sigma: float = 1.0, rho: float = 2.0
                                     ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`structure_orientation` with ``scipy.ndimage.gaussian_filter`` (the definition the C
    core's filtering is tested against)."""
    h = np.asarray(height, dtype=np.float64)
    g_col = ndi.gaussian_filter(h, sigma, order=(0, 1), mode="nearest")
    g_row = ndi.gaussian_filter(h, sigma, order=(1, 0), mode="nearest")
    return _orientation(g_col, g_row, lambda a: ndi.gaussian_filter(a, rho, mode="nearest"))


def _gaussian_weights(sigma: float, order: int) -> np.ndarray:
    """Correlation weights of the Gaussian of ``sigma`` (order 0) or its derivative (order 1),
    radius ``int(4 sigma + 0.5)``: ``scipy.ndimage.gaussian_filter1d``'s, reversed for correlation."""
    radius = int(4.0 * float(sigma) + 0.5)
    sigma2 = float(sigma) * float(sigma)
    x = np.arange(-radius, radius + 1)
    phi = np.exp(-0.5 / sigma2 * x ** 2)
    phi = phi / phi.sum()
    if order == 0:
        return phi[::-1].copy()
    if order != 1:
        raise ValueError(f"order = {order}; expected 0 or 1")
    q = np.array([0.0, -1.0 / sigma2])  # the derivative's polynomial factor, -x / sigma^2
    return ((x[:, None] ** np.arange(2)).dot(q) * phi)[::-1].copy()


def _gaussian(img: np.ndarray, sigma: float, order: tuple[int, int]) -> np.ndarray:
    """``scipy.ndimage.gaussian_filter(img, sigma, order, mode="nearest")`` of a float64 image,
    bit for bit: axis 0, then axis 1, in the C core."""
    x = np.ascontiguousarray(img, dtype=np.float64)
    H, W = x.shape
    if sigma <= 1e-15:
        return x.copy()
    for axis in (0, 1):
        w = _gaussian_weights(sigma, order[axis])
        out = np.empty_like(x)
        _furrows.correlate_axis(x, H, W, axis, w, 1 if order[axis] == 0 else -1, out)
        x = out
    return x


def _orientation(g_col: np.ndarray, g_row: np.ndarray, smooth: Any) -> tuple[np.ndarray, np.ndarray]:
    gs, gt = g_col, -g_row
    j11 = smooth(gs * gs)
    j22 = smooth(gt * gt)
    j12 = smooth(gs * gt)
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
    near_r, near_c = ndi.distance_transform_edt(~sk, return_distances=False, return_indices=True)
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
