"""MikkTSpace tangent frames: the reference algorithm (Mikkelsen 2008) that Blender, glTF and most
engines use to decode a tangent-space normal map, in NumPy.

Per face corner the tangent ``T`` and the bitangent sign ``w`` (``B = w N x T``), computed as the
reference implementation does (``genTangSpaceDefault``, angular threshold 180 degrees):

1. **Welding**: vertices with the same position, normal and texture coordinate are one vertex
   (float32 comparison, as the reference compares the values it was given).
2. **Per face**: ``vOs``, ``vOt`` = the unit directions of ``dP/du`` and ``dP/dv`` from the
   texture-coordinate derivatives; the face *preserves orientation* when its signed UV area is
   positive. A face with zero UV area or a zero derivative is *degenerate*: it joins its
   neighbours' groups (taking the orientation of its first non-degenerate neighbour) but adds
   nothing.
3. **Groups**: the corners at one welded vertex are grouped by connectivity: two faces that share
   an edge (the same two welded vertices, opposite directions) and have the same orientation are
   in one group. A vertex thus gets one frame per smoothing fan and orientation.
4. **Averaging**: per group, the sum over its faces of ``vOs`` projected on the plane of the
   vertex normal and normalised, weighted by the corner's angle (between its two edges, projected
   on the same plane), normalised. With the 180-degree threshold the reference's sub-groups (faces
   whose projected ``vOs`` / ``vOt`` point more than the threshold apart) never split a group, so a
   group is one frame.
5. ``w = +1`` for orientation-preserving groups, else -1.

The result is per corner; :func:`split_by_frame` turns it into per-vertex attributes (a vertex
whose corners fall in different groups is duplicated, as glTF's vertex attributes need).
"""
from __future__ import annotations

import numpy as np

__all__ = ["corner_tangents", "split_by_frame"]

_FLT_MIN = float(np.finfo(np.float32).tiny)


def _unit(a: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(a, axis=-1, keepdims=True)
    return np.where(n > _FLT_MIN, a / np.where(n > _FLT_MIN, n, 1.0), a)


def _weld(points: np.ndarray, normals: np.ndarray, uv: np.ndarray) -> np.ndarray:
    key = np.column_stack([points, normals, uv]).astype(np.float32)
    _, inv = np.unique(key, axis=0, return_inverse=True)
    return inv.reshape(-1)


def corner_tangents(points: np.ndarray, normals: np.ndarray, uv: np.ndarray,
                    faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """MikkTSpace tangents of a triangle mesh with per-vertex attributes (see the module docs).

    Parameters
    ----------
    points, normals : (V, 3) float
        Positions and unit normals.
    uv : (V, 2) float
        Texture coordinates, ``v`` up (Blender's and OpenGL's convention).
    faces : (F, 3) int
        Triangles, counter-clockwise seen from the normals' side.

    Returns
    -------
    tangents : (F, 3, 4) float64
        Per corner ``(T, w)``: unit tangent and bitangent sign.
    group : (F, 3) int64
        Per corner the index of its group (corners of one group share one frame).
    """
    P = np.asarray(points, dtype=np.float64)
    N = _unit(np.asarray(normals, dtype=np.float64))
    UV = np.asarray(uv, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    nf = F.shape[0]
    w = _weld(P, N, UV)[F]  # (F, 3) welded vertex of each corner

    # 2. per-face derivatives and orientation (the reference's InitTriInfo)
    d1, d2 = P[F[:, 1]] - P[F[:, 0]], P[F[:, 2]] - P[F[:, 0]]
    t21, t31 = UV[F[:, 1]] - UV[F[:, 0]], UV[F[:, 2]] - UV[F[:, 0]]
    area2 = t21[:, 0] * t31[:, 1] - t21[:, 1] * t31[:, 0]
    vos = t31[:, 1:2] * d1 - t21[:, 1:2] * d2
    vot = -t31[:, 0:1] * d1 + t21[:, 0:1] * d2
    orient = area2 > 0
    sgn = np.where(orient, 1.0, -1.0)[:, None]
    los, lot = np.linalg.norm(vos, axis=1), np.linalg.norm(vot, axis=1)
    good = (np.abs(area2) > _FLT_MIN) & (los > _FLT_MIN) & (lot > _FLT_MIN)
    vos = np.where(good[:, None], sgn * vos / np.where(los > 0, los, 1.0)[:, None], 0.0)
    degenerate_pos = (w[:, 0] == w[:, 1]) | (w[:, 1] == w[:, 2]) | (w[:, 0] == w[:, 2])

    # neighbours across each edge i (corner i -> i + 1): the face with the reversed edge
    nv = int(w.max()) + 1 if w.size else 0
    a, b = w, np.roll(w, -1, axis=1)
    key = (a * nv + b).reshape(-1)
    rev = (b * nv + a).reshape(-1)
    order = np.argsort(key, kind="stable")
    pos = np.searchsorted(key[order], rev)
    pos = np.minimum(pos, key.size - 1)
    hit = key[order][pos] == rev
    neigh_edge = np.where(hit, order[pos], -1)  # flat index g * 3 + j of the neighbour's edge
    neigh_edge[degenerate_pos.repeat(3)] = -1

    # degenerate faces take the orientation of their first good neighbour
    bad = ~good
    if bad.any():
        nface = np.where(neigh_edge >= 0, neigh_edge // 3, -1).reshape(nf, 3)
        for f in np.flatnonzero(bad):
            for g in nface[f]:
                if g >= 0 and good[g]:
                    orient[f] = orient[g]
                    break

    # 3. groups: link corner (f, i) with the neighbour's corner at the same welded vertex
    src_e = np.flatnonzero(neigh_edge >= 0)
    dst_e = neigh_edge[src_e]
    fa, ia = src_e // 3, src_e % 3
    gb, jb = dst_e // 3, dst_e % 3
    same = orient[fa] == orient[gb]
    fa, ia, gb, jb = fa[same], ia[same], gb[same], jb[same]
    # edge (f: i -> i+1) is (g: j -> j+1) reversed: corner i of f is corner j+1 of g, i+1 is j
    rows = np.concatenate([fa * 3 + ia, fa * 3 + (ia + 1) % 3])
    cols = np.concatenate([gb * 3 + (jb + 1) % 3, gb * 3 + jb])
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    A = sp.coo_matrix((np.ones(rows.size), (rows, cols)), shape=(3 * nf, 3 * nf))
    _, group = connected_components(A, directed=False)
    group = group.reshape(nf, 3).astype(np.int64)

    # 4. angle-weighted average of the projected face tangents, per group
    n = N[F]  # (F, 3, 3) normal of each corner
    t = vos[:, None, :] - np.einsum("fkc,fc->fk", n, vos)[..., None] * n
    t = _unit(t)
    p = P[F]
    e1 = np.roll(p, 1, axis=1) - p  # to the previous corner
    e2 = np.roll(p, -1, axis=1) - p  # to the next corner
    e1 = _unit(e1 - np.einsum("fkc,fkc->fk", e1, n)[..., None] * n)
    e2 = _unit(e2 - np.einsum("fkc,fkc->fk", e2, n)[..., None] * n)
    ang = np.arccos(np.clip(np.einsum("fkc,fkc->fk", e1, e2), -1.0, 1.0))
    ang = np.where(good[:, None], ang, 0.0)
    ng = int(group.max()) + 1 if group.size else 0
    acc = np.zeros((ng, 3))
    np.add.at(acc, group.reshape(-1), (t * ang[..., None]).reshape(-1, 3))
    gt = _unit(acc)
    # a group with no contribution: the reference's default frame, (1, 0, 0)
    empty = np.linalg.norm(acc, axis=1) <= _FLT_MIN
    gt[empty] = (1.0, 0.0, 0.0)
    tang = gt[group]
    wsign = np.where(orient, 1.0, -1.0)[:, None].repeat(3, axis=1)
    return np.concatenate([tang, wsign[..., None]], axis=2), group


def split_by_frame(faces: np.ndarray, group: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vertices for per-corner frames: ``(source, new_faces)`` with ``source`` (V',) the original
    vertex of each new vertex (one per distinct (vertex, group)) and ``new_faces`` (F, 3) indexing
    them; a vertex whose corners all share one frame stays one vertex, in the original order first."""
    faces = np.asarray(faces, dtype=np.int64)
    nv = int(faces.max()) + 1
    pair = faces.reshape(-1) * (int(group.max()) + 1) + group.reshape(-1)
    uniq, first, inv = np.unique(pair, return_index=True, return_inverse=True)
    src = faces.reshape(-1)[first]
    # keep the first frame of each vertex at its own index, extra frames after the last vertex
    keep = np.zeros(uniq.size, dtype=bool)
    _, one = np.unique(src, return_index=True)
    keep[one] = True
    index = np.empty(uniq.size, dtype=np.int64)
    index[keep] = src[keep]
    extra = np.flatnonzero(~keep)
    index[extra] = nv + np.arange(extra.size)
    source = np.concatenate([np.arange(nv), src[extra]])
    return source, index[inv].reshape(faces.shape)
