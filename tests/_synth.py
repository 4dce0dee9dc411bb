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
