"""Synthetic TextureMesh objects for the rasterizer tests (no projection code needed)."""
from __future__ import annotations

import numpy as np

from skinviz.geometry.texture import TextureMesh


def grid_mesh(width: int, height: int, d1=(1.0, 0.0), d2=(0.0, 1.0), *, n: int = 1, x0: float = 0.0,
              y0: float = 0.0, x1: float | None = None, y1: float | None = None, periodic: bool = False,
              normal=(0.0, 0.0, 1.0), texel_size: float = 0.1, hole: tuple | None = None) -> TextureMesh:
    """A rectangle [x0, x1] x [y0, y1] (texel units) split into n x n quads of two triangles, with
    uniform fields d1, d2 (constant or callables of (s, t) -> (Vt, 2)). hole = (i0, i1, j0, j1)
    removes those quads."""
    x1 = width if x1 is None else x1
    y1 = height if y1 is None else y1
    xs = np.linspace(x0, x1, n + 1)
    ys = np.linspace(y0, y1, n + 1)
    S, T = np.meshgrid(xs, ys)
    uv = np.stack([S.ravel(), T.ravel()], 1)
    faces = []
    for i in range(n):
        for j in range(n):
            if hole and hole[0] <= i < hole[1] and hole[2] <= j < hole[3]:
                continue
            a = i * (n + 1) + j
            b, c, d = a + 1, a + n + 1, a + n + 2
            faces += [(a, b, d), (a, d, c)]
    faces = np.array(faces, dtype=np.int32).reshape(-1, 3)
    nv = len(uv)

    def field(d):
        if callable(d):
            return np.asarray(d(uv[:, 0], uv[:, 1]), dtype=np.float64)
        return np.tile(np.asarray(d, dtype=np.float64), (nv, 1))

    f1, f2 = field(d1), field(d2)
    nrm = np.tile(np.asarray(normal, dtype=np.float64) / np.linalg.norm(normal), (nv, 1))
    nf = len(faces)
    return TextureMesh(
        uv=uv, faces=faces, vertex_map=np.arange(nv), face_map=np.arange(nf), d1=f1, d2=f2,
        m1=np.linalg.norm(f1, axis=1), m2=np.linalg.norm(f2, axis=1), normals=nrm,
        frames=np.tile(np.eye(3), (nv, 1, 1)), width=width,
        height=height, texel_size=texel_size, periodic=periodic, face_scale=np.ones(nf),
        area_distortion=np.ones(nf), angle_distortion=np.ones(nf),
    )


def brute_force_crossings(segs: np.ndarray, W: int, periodic: bool) -> set[tuple[int, int]]:
    """Every pair tested: proper intersections (strictly inside both segments, not parallel)."""
    P, Q = segs[:, 0:2], segs[:, 2:4]
    n = len(segs)
    out: set[tuple[int, int]] = set()
    for i in range(n - 1):
        j = np.arange(i + 1, n)
        pb, qb = P[j].copy(), Q[j].copy()
        if periodic:  # b in the period of a (by midpoints)
            sh = np.round(((P[i, 0] + Q[i, 0]) - (pb[:, 0] + qb[:, 0])) / (2 * W)) * W
            pb[:, 0] += sh
            qb[:, 0] += sh
        da, db, w = Q[i] - P[i], qb - pb, pb - P[i]
        den = da[0] * db[:, 1] - da[1] * db[:, 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = (w[:, 0] * db[:, 1] - w[:, 1] * db[:, 0]) / den
            v = (w[:, 0] * da[1] - w[:, 1] * da[0]) / den
        hit = (np.abs(den) > 1e-12 * np.hypot(*da) * np.hypot(db[:, 0], db[:, 1])) & (u > 1e-9) & (u < 1 - 1e-9) \
            & (v > 1e-9) & (v < 1 - 1e-9)
        out |= {(i, int(k)) for k in j[hit]}
    return out
