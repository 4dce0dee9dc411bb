"""Mapping the mesh and its fields to texture space (thesis sec. 3.2), and its distortion.

Three mappings, each giving texture coordinates in model units that :func:`fit_to_grid` then
scales isotropically (one scale for ``s`` and ``t``) into a texel grid with a margin:

``planar``
    Along ``axis`` (default ``+Z``, the thesis): ``(p . e_s, p . e_t)`` with ``e_n = axis``;
    vectors ``(d . e_s, d . e_t)``. The image is what an orthographic camera looking down ``-axis``
    sees. ``e_t`` is world ``+Y`` projected (``+Z`` when the axis is along ``Y``) and
    ``e_s = e_t x e_n``.
``cylindrical``
    About ``axis`` through ``center`` (eq. 3.2): ``s`` is the angle from the local ``z`` axis,
    ``t`` the height; ``s`` is multiplied by the mean radius so that a texel covers about the same
    surface length on both axes, and vectors map to ``(d_z sin(-s) + d_x cos(-s), d_y)``. The grid
    is periodic in ``s``: triangles that straddle the seam get duplicated vertices at ``s + 2 pi``
    instead of spanning the whole image.
``lscm``
    libigl's least-squares conformal map of the mesh (needs one connected piece with a boundary:
    the bundled parts are open at their cuts). It removes the limitation the thesis states for
    planar projection, the strong distortion at the sides of the hand and foot: a conformal map
    preserves angles, so its remaining distortion is a local isotropic scale that the rasterizer
    can compensate exactly. Scaled so that the total area is preserved, and rotated so that the
    model's ``+Y`` points up the image on average. Vectors are mapped by the per-vertex average of
    the incident faces' Jacobians.
``atlas``
    An automatic chart atlas (:mod:`skinviz.geometry.atlas`, xatlas): the surface cut into charts
    that each map one to one, packed without overlap, every chart at the same texel size, so that no
    face ever shares texels with another and the maps are right from every side. Computed once per
    mesh and cached. Vectors and frames as for ``lscm``, per texture vertex (a vertex on a chart
    seam has one texture vertex per chart); charts that the packing mirrored get left-handed
    ``(e_s, e_t)`` on the surface, so their frame's ``e_n`` is the inward normal.
``mesh_uv``
    The mesh file's own UVs, drawn as they are over the whole grid (``u, v`` in [0, 1] are the
    image, so maps written for it line up with the file's UVs in any other program). Missing,
    non-finite, out-of-range or overlapping UVs are refused.

The ``atlas`` and ``mesh_uv`` layouts have gutters: :attr:`TextureMesh.gutter` texels round every
chart that the maps fill from the nearest chart texel, so that bilinear and mipmapped sampling
never mixes in the empty background at a seam.

Every mapping reports each face's Jacobian singular values ``sigma1 >= sigma2`` (texture length
per surface length, relative to the nominal scale): ``area_distortion = sigma1 sigma2`` and
``angle_distortion = sigma1 / sigma2``.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from skinviz.blas import blas_limited
from skinviz.errors import warn_user
from skinviz.geometry.fields import DirectionFields
from skinviz.geometry.mesh import Mesh, MeshError
from skinviz.geometry.texture import TextureMesh
from skinviz.params import ProjectionParams


class ProjectionWarning(UserWarning):
    """The mapping is usable but degenerate somewhere (e.g. vertices on a cylinder's axis)."""


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


def planar_frame(axis) -> np.ndarray:
    """(3, 3) rows ``e_s, e_t, e_n`` of the planar projection along ``axis``."""
    n = _unit(axis)
    up = np.array([0.0, 1.0, 0.0]) if abs(n[1]) < 0.9 else np.array([0.0, 0.0, 1.0])
    et = _unit(up - up.dot(n) * n)
    es = np.cross(et, n)
    return np.stack([es, et, n])


def cylinder_frame(axis) -> np.ndarray:
    """(3, 3) rows ``e_x, e_y, e_z`` of the cylinder's local frame: ``e_y`` the axis, ``e_z`` the
    direction of ``s = 0`` (world ``+Z`` projected, or ``+X`` when the axis is along ``Z``)."""
    ey = _unit(axis)
    ref = np.array([0.0, 0.0, 1.0]) if abs(ey[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    ez = _unit(ref - ref.dot(ey) * ey)
    ex = np.cross(ey, ez)
    return np.stack([ex, ey, ez])


def face_jacobians(V: np.ndarray, F: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """(nF, 2, 3) linear maps from 3D tangent vectors of each face to ``uv``.

    ``J = [uv_1 - uv_0, uv_2 - uv_0] [p_1 - p_0, p_2 - p_0]^+`` (pseudo-inverse), so ``J d`` is
    the texture-space image of a tangent vector ``d``; normal components map to zero.
    """
    E = np.stack([V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]], axis=2)  # (nF, 3, 2)
    e = np.stack([uv[F[:, 1]] - uv[F[:, 0]], uv[F[:, 2]] - uv[F[:, 0]]], axis=2)  # (nF, 2, 2)
    G = np.einsum("fki,fkj->fij", E, E)  # (nF, 2, 2) Gram matrices
    det = G[:, 0, 0] * G[:, 1, 1] - G[:, 0, 1] * G[:, 1, 0]
    det = np.where(np.abs(det) > 0, det, np.inf)
    Ginv = np.stack([np.stack([G[:, 1, 1], -G[:, 0, 1]], -1), np.stack([-G[:, 1, 0], G[:, 0, 0]], -1)], 1)
    Ginv = Ginv / det[:, None, None]
    pinv = np.einsum("fij,fkj->fik", Ginv, E)  # (nF, 2, 3)
    return np.einsum("fij,fjk->fik", e, pinv)


def jacobian_singular_values(J: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Singular values ``sigma1 >= sigma2`` of each (2, 3) map restricted to its face's plane."""
    # the nonzero singular values of a rank-<=2 (2x3) matrix are those of J J^T (2x2)
    A = np.einsum("fik,fjk->fij", J, J)
    tr = A[:, 0, 0] + A[:, 1, 1]
    det = A[:, 0, 0] * A[:, 1, 1] - A[:, 0, 1] * A[:, 1, 0]
    disc = np.sqrt(np.maximum(tr * tr / 4 - det, 0.0))
    s1 = np.sqrt(np.maximum(tr / 2 + disc, 0.0))
    s2 = np.sqrt(np.maximum(tr / 2 - disc, 0.0))
    return s1, s2


def face_singular_values(V: np.ndarray, F: np.ndarray, uv: np.ndarray, Fuv: np.ndarray | None = None):
    """Singular values ``sigma1 >= sigma2`` of each face's map from the surface to ``uv``.

    Same as ``jacobian_singular_values(face_jacobians(V, F, uv))``, computed in closed form on the
    face's own 2D frame (edge 1 along x), about ten times faster. ``Fuv`` indexes ``uv`` when
    texture faces differ from ``F`` (seam duplicates); it defaults to ``F``.
    """
    x1, x2, y2, _ = _face_frames(V, F)
    F = F if Fuv is None else Fuv
    a = uv[F[:, 1]] - uv[F[:, 0]]
    b = uv[F[:, 2]] - uv[F[:, 0]]
    # J = [a b] [[x1, x2], [0, y2]]^-1 = [a / x1, (b - a x2 / x1) / y2]
    with np.errstate(divide="ignore", invalid="ignore"):
        c0 = a / x1[:, None]
        c1 = (b - c0 * x2[:, None]) / y2[:, None]
    p, q, r, t = c0[:, 0], c1[:, 0], c0[:, 1], c1[:, 1]
    # singular values of [[p, q], [r, t]]
    e, f = (p + t) / 2, (p - t) / 2
    g, h = (r + q) / 2, (r - q) / 2
    qq, rr = np.hypot(e, h), np.hypot(f, g)
    s1, s2 = qq + rr, np.abs(qq - rr)
    bad = ~np.isfinite(s1) | ~np.isfinite(s2)
    return np.where(bad, np.inf, s1), np.where(bad, 0.0, s2)


_FRAME_CACHE: dict[tuple[int, int, tuple], tuple] = {}


def _face_frames(V: np.ndarray, F: np.ndarray):
    """Each face in its own 2D frame, ``(x1, x2, y2)``, and its unnormalised normal; cached for the
    last few (V, F) pairs (meshes are immutable), since every projection of a mesh needs them."""
    key = (id(V), id(F), V.shape + F.shape)
    hit = _FRAME_CACHE.get(key)
    if hit is not None and hit[0] is V and hit[1] is F:
        return hit[2]
    E1 = V[F[:, 1]] - V[F[:, 0]]
    E2 = V[F[:, 2]] - V[F[:, 0]]
    x1 = np.sqrt(np.einsum("ij,ij->i", E1, E1))
    x2 = np.einsum("ij,ij->i", E1, E2) / np.maximum(x1, 1e-300)
    cr = np.cross(E1, E2)
    y2 = np.sqrt(np.einsum("ij,ij->i", cr, cr)) / np.maximum(x1, 1e-300)
    out = (x1, x2, y2, cr)
    if len(_FRAME_CACHE) >= 8:
        _FRAME_CACHE.pop(next(iter(_FRAME_CACHE)))
    _FRAME_CACHE[key] = (V, F, out)
    return out


def _map_vectors(M: np.ndarray, d: np.ndarray) -> np.ndarray:
    """``M[v] @ d[v]`` for (Vt, 2, 3) maps ``M``; one map for all (a broadcast view): ``d @ M[0].T``."""
    if M.shape[0] and M.strides[0] == 0:
        return d @ M[0].T
    return np.einsum("vij,vj->vi", M, d)


def _check_fields(mesh: Mesh, fields: DirectionFields) -> None:
    if fields.d1.shape != mesh.V.shape or fields.d2.shape != mesh.V.shape:
        raise ValueError(
            f"fields ({fields.d1.shape}, {fields.d2.shape}) do not match the mesh's {mesh.V.shape} vertices"
        )


@blas_limited
def project_mesh(mesh: Mesh, fields: DirectionFields, params: ProjectionParams = ProjectionParams()) -> TextureMesh:
    """Map ``mesh`` and ``fields`` to a texel grid of ``params.resolution`` texels (longer side)."""
    _check_fields(mesh, fields)
    kind = params.kind
    if kind == "planar":
        parts = _planar(mesh, params)
    elif kind == "cylindrical":
        parts = _cylindrical(mesh, params)
    elif kind == "atlas":
        parts = _atlas(mesh, params)
    elif kind == "mesh_uv":
        parts = _mesh_uv(mesh, params)
    else:
        parts = _lscm(mesh, params)
    return _assemble(mesh, fields, params, **parts)


def with_fields(tex: TextureMesh, mesh: Mesh, fields: DirectionFields) -> TextureMesh:
    """``tex`` (a layout of ``mesh`` by :func:`project_mesh`) with ``fields`` mapped in instead of its
    own: the same arrays but ``d1, d2, m1, m2``, equal to ``project_mesh(mesh, fields, ...)`` bit for
    bit, without recomputing the layout (what an edit of the vectors needs)."""
    _check_fields(mesh, fields)
    if tex.vector_map is None or tex.vector_map.shape != (tex.uv.shape[0], 2, 3) or \
            tex.vertex_map.size and tex.vertex_map.max() >= mesh.n_vertices:
        raise ValueError("with_fields needs a TextureMesh of this mesh made by project_mesh")
    return dataclasses.replace(tex, **_mapped_fields(tex.vector_map, tex.vertex_map, fields))


def _mapped_fields(M: np.ndarray, vmap: np.ndarray, fields: DirectionFields) -> dict[str, np.ndarray]:
    return {"d1": np.ascontiguousarray(_map_vectors(M, fields.d1[vmap]), dtype=np.float64),
            "d2": np.ascontiguousarray(_map_vectors(M, fields.d2[vmap]), dtype=np.float64),
            "m1": np.linalg.norm(fields.d1, axis=1)[vmap], "m2": np.linalg.norm(fields.d2, axis=1)[vmap]}


#: Gutter texels are at most this (a 4096 atlas of a bundled part has gaps of about 45 texels).
MAX_GUTTER = 32


def _atlas(mesh, params):
    from skinviz.geometry.atlas import chart_atlas

    a = chart_atlas(mesh)
    parts = _chart_parts(mesh, a.uv, a.faces, a.vmap)
    return dict(parts, charts=a.chart, gap=a.gap)


def _mesh_uv(mesh, params):
    from skinviz.geometry.atlas import mesh_uv_layout, uv_components

    vmap, faces, uv = mesh_uv_layout(mesh)
    N = params.resolution
    parts = _chart_parts(mesh, uv * N, faces, vmap)
    # the file's (u, v) in [0, 1] are the whole image: no fit, margin or centring
    area_uv = np.abs(_signed_uv_areas(uv * N, faces)).sum()
    texel = math.sqrt(mesh.face_areas().sum() / max(area_uv, 1e-300))
    charts = uv_components(faces, uv.shape[0])
    return dict(parts, charts=charts, gap=None, grid=(1.0 / texel, N, N))


def _signed_uv_areas(uv: np.ndarray, faces: np.ndarray) -> np.ndarray:
    e1, e2 = uv[faces[:, 1]] - uv[faces[:, 0]], uv[faces[:, 2]] - uv[faces[:, 0]]
    return 0.5 * (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])


def _chart_parts(mesh, uv, faces, vmap):
    """Frames, vector maps and normals of a layout given per texture vertex (``faces`` in the mesh's
    face and corner order): per-texture-vertex averages of the incident faces' Jacobians (which map
    the fields), and the orientation of each texture vertex's chart (mirrored charts: left-handed on
    the surface)."""
    J = face_jacobians(mesh.V[vmap], faces, uv)
    area = mesh.face_areas()
    n_t = uv.shape[0]
    Jv = _vertex_average(mesh, J.reshape(-1, 6), faces=faces, n=n_t).reshape(-1, 2, 3)
    sgn = np.zeros(n_t)
    signed = _signed_uv_areas(uv, faces)
    for k in range(3):
        np.add.at(sgn, faces[:, k], np.sign(signed) * area)
    sign = np.where(sgn < 0, -1.0, 1.0)
    N = mesh.N[vmap]
    frames = _tangent_frames(Jv, N, sign)
    return dict(st=uv, faces=faces, vmap=vmap, frames=frames, period=None, vector_map=Jv,
                normals=np.einsum("vij,vj->vi", frames, N), facing=np.ones(faces.shape[0]))


def _planar(mesh, params):
    R = planar_frame(params.axis)
    st = mesh.V @ R[:2].T
    frames = np.broadcast_to(R, (mesh.n_vertices, 3, 3))  # read-only view: one frame for all
    return dict(st=st, faces=mesh.F, vmap=np.arange(mesh.n_vertices), frames=frames, period=None,
                vector_map=frames[:, :2], normals=mesh.N @ R.T,
                facing=_face_frames(mesh.V, mesh.F)[3] @ R[2])


def _cylindrical(mesh, params):
    C = cylinder_frame(params.axis)
    P = (mesh.V - np.asarray(params.center)) @ C.T  # local (x, y, z)
    r = np.hypot(P[:, 0], P[:, 2])
    on_axis = r < 1e-9 * max(1.0, float(np.abs(P).max()))
    if on_axis.any():
        warn_user(f"{mesh.name}: {int(on_axis.sum())} vertices lie on the cylinder's axis; their angle s is"
                  " arbitrary", ProjectionWarning)
    s = np.mod(np.arctan2(P[:, 0], P[:, 2]), 2 * math.pi)  # eq. 3.2: acos(p_z/r), or 2 pi - that for p_x <= 0
    t = P[:, 1]
    R = float(r[~on_axis].mean()) if (~on_axis).any() else 1.0
    # seam: a face whose angles span more than pi straddles s = 0; lift its small-s corners by 2 pi
    F = mesh.F
    sf = s[F]
    straddle = (sf.max(axis=1) - sf.min(axis=1)) > math.pi
    lift = straddle[:, None] & (sf < math.pi)
    dup_src = np.unique(F[lift])
    new_index = np.full(mesh.n_vertices, -1, dtype=np.int64)
    new_index[dup_src] = mesh.n_vertices + np.arange(dup_src.size)
    Ft = F.copy()
    Ft[lift] = new_index[F[lift]]
    vmap = np.concatenate([np.arange(mesh.n_vertices), dup_src])
    s_all = np.concatenate([s, s[dup_src] + 2 * math.pi])
    st = np.column_stack([s_all * R, t[vmap]])
    cs, sn = np.cos(s_all), np.sin(s_all)
    # frame per texture vertex: e_s = cos s e_x - sin s e_z, e_t = e_y, e_n = sin s e_x + cos s e_z
    es = cs[:, None] * C[0] - sn[:, None] * C[2]
    en = sn[:, None] * C[0] + cs[:, None] * C[2]
    et = np.broadcast_to(C[1], es.shape)
    frames = np.stack([es, et, en], axis=1)
    # eq. 3.2's vectors (d_z sin(-s) + d_x cos(-s), d_y) in the local frame are (d . e_s, d . e_t)
    normals = np.einsum("vij,vj->vi", frames, mesh.N[vmap])
    facing = np.ones(F.shape[0])  # a cylinder's unrolled faces do not overlap: keep mesh order
    return dict(st=st, faces=Ft, vmap=vmap, frames=frames, period=2 * math.pi * R, vector_map=frames[:, :2],
                normals=normals, facing=facing)


def _lscm(mesh, params):
    import igl

    from skinviz.geometry.fields import vertex_components

    comps = vertex_components(mesh)
    if comps.max() > 0:
        raise MeshError(f"{mesh.name}: the lscm mapping needs one connected piece; this mesh has {comps.max() + 1}."
                        " Use planar or cylindrical projection, or split the mesh")
    _check_lscm_manifold(mesh)
    loop = np.asarray(igl.boundary_loop(mesh.F), dtype=np.int64)
    if loop.size < 3:
        raise MeshError(f"{mesh.name}: the lscm mapping needs a mesh with a boundary (a cut); this one is closed."
                        " Use planar or cylindrical projection")
    b = np.array([loop[0], loop[loop.size // 2]], dtype=np.int64)
    bc = np.array([[0.0, 0.0], [1.0, 0.0]])
    try:
        uv = np.asarray(igl.lscm(mesh.V, mesh.F, b, bc)[0], dtype=np.float64)
    except RuntimeError as exc:  # libigl's solver gives no reason; the checks above catch the known ones
        raise MeshError(f"{mesh.name}: the lscm mapping failed on this mesh ({exc}); use planar or cylindrical"
                        " projection") from None
    if not np.isfinite(uv).all():
        raise MeshError(f"{mesh.name}: the lscm solve failed (non-finite result); use planar or cylindrical projection")
    F = mesh.F
    e1, e2 = uv[F[:, 1]] - uv[F[:, 0]], uv[F[:, 2]] - uv[F[:, 0]]
    signed = 0.5 * (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    if signed.sum() < 0:  # keep the surface's outside facing the viewer of the texture
        uv[:, 0] = -uv[:, 0]
        signed = -signed
    uv *= math.sqrt(mesh.face_areas().sum() / max(np.abs(signed).sum(), 1e-300))
    # rotate so that the model's +Y maps to +t on average
    J = face_jacobians(mesh.V, F, uv)
    ymap = np.einsum("fij,j->fi", J, np.array([0.0, 1.0, 0.0])) * mesh.face_areas()[:, None]
    ang = math.atan2(ymap[:, 0].sum(), ymap[:, 1].sum())
    c, s = math.cos(ang), math.sin(ang)
    uv = uv @ np.array([[c, -s], [s, c]])
    J = face_jacobians(mesh.V, F, uv)
    Jv = _vertex_average(mesh, J.reshape(-1, 6)).reshape(-1, 2, 3)
    frames = _tangent_frames(Jv, mesh.N)
    return dict(st=uv, faces=F, vmap=np.arange(mesh.n_vertices), frames=frames, period=None, vector_map=Jv,
                normals=np.einsum("vij,vj->vi", frames, mesh.N), facing=np.ones(F.shape[0]))


def _check_lscm_manifold(mesh: Mesh) -> None:
    """Refuse meshes that libigl's lscm cannot map: non-manifold edges or vertices (a "bowtie":
    two fans of triangles that share only a vertex)."""
    from skinviz.geometry.atlas import check_manifold

    check_manifold(mesh, "lscm")


def _vertex_average(mesh: Mesh, X: np.ndarray, *, faces: np.ndarray | None = None, n: int | None = None) -> np.ndarray:
    """Area-weighted average of per-face rows ``X`` (nF, k) at the vertices (of ``faces``, ``n``
    texture vertices, when given: faces in the mesh's order)."""
    w = mesh.face_areas()
    F = mesh.F if faces is None else faces
    n = mesh.n_vertices if n is None else n
    out = np.zeros((n, X.shape[1]))
    wsum = np.zeros(n)
    for k in range(3):
        np.add.at(out, F[:, k], X * w[:, None])
        np.add.at(wsum, F[:, k], w)
    return out / np.maximum(wsum, 1e-300)[:, None]


def _tangent_frames(Jv: np.ndarray, N: np.ndarray, sign: np.ndarray | None = None) -> np.ndarray:
    """Orthonormal right-handed frames (e_s, e_t, e_n) from per-vertex Jacobians: e_s along the 3D
    direction whose image is +s (the first row of J, which is J^T (1, 0)), tangent-projected;
    ``e_t = sign N x e_s`` and ``e_n = sign N`` (``sign`` -1 where the layout is mirrored)."""
    es = Jv[:, 0, :] - np.einsum("vi,vi->v", Jv[:, 0, :], N)[:, None] * N
    es /= np.maximum(np.linalg.norm(es, axis=1), 1e-300)[:, None]
    s = np.ones(N.shape[0]) if sign is None else np.asarray(sign, dtype=np.float64)
    et = np.cross(N, es) * s[:, None]
    return np.stack([es, et, N * s[:, None]], axis=1)


def grid_size(extent_s: float, extent_t: float, params: ProjectionParams, period: float | None):
    """Texels per model unit and ``(width, height)`` for a mapping of the given extents."""
    N, m = params.resolution, params.margin
    if period is None:
        k = (N - 2 * m) / max(extent_s, extent_t, 1e-300)
        if params.square:
            return k, N, N
        return k, int(math.ceil(extent_s * k + 2 * m)), int(math.ceil(extent_t * k + 2 * m))
    k0 = min(N / period, (N - 2 * m) / max(extent_t, 1e-300))
    W = max(8, int(round(period * k0)))
    while W > 8 and extent_t * (W / period) + 2 * m > N:
        W -= 1
    k = W / period
    return k, W, min(N, int(math.ceil(extent_t * k + 2 * m)))


def _assemble(mesh, fields, params, *, st, faces, vmap, frames, period, vector_map, normals, facing,
              charts=None, gap=None, grid=None):
    lo, hi = st.min(axis=0), st.max(axis=0)
    ext = hi - lo
    if period is None and (ext <= 0).any() or period is not None and ext[1] <= 0:
        raise MeshError(f"{mesh.name}: the mesh projects to a line or a point under {params.kind} projection"
                        f" along {params.axis}; choose another axis")
    if grid is not None:  # coordinates already in texels (mesh_uv): (texels per surface unit, W, H)
        k, W, H = grid
        uv = st
    else:
        k, W, H = grid_size(float(ext[0]), float(ext[1]), params, period)
        if period is None:
            off = np.array([(W - ext[0] * k) / 2, (H - ext[1] * k) / 2]) - lo * k
        else:
            off = np.array([0.0, (H - ext[1] * k) / 2 - lo[1] * k])
        uv = st * k + off
    if charts is None:
        gutter = 0
    elif gap is None or not math.isfinite(gap):  # the file's own UVs (gaps unknown) or a single chart (no
        gutter = MAX_GUTTER                          # neighbour): the gutter fills whatever room there is
    else:  # half the narrowest gap between charts, less a texel of rounding
        gutter = int(min(MAX_GUTTER, max(0, math.floor(gap * k / 2 - 1))))
    s1, s2 = face_singular_values(mesh.V, mesh.F, uv / k, faces)  # texture length per surface length
    # painter's order: most viewer-facing faces last
    order = np.argsort(facing, kind="stable") if period is None else np.arange(faces.shape[0])
    faces = np.ascontiguousarray(faces[order], dtype=np.int32)
    face_map = order.astype(np.int64)
    s1, s2 = s1[order], s2[order]
    with np.errstate(divide="ignore", invalid="ignore"):
        angle = np.where(s2 > 1e-12 * np.maximum(s1, 1e-300), s1 / s2, np.inf)
    area = s1 * s2
    vmap = np.ascontiguousarray(vmap, dtype=np.int64)
    return TextureMesh(
        uv=np.ascontiguousarray(uv), faces=faces, vertex_map=vmap, face_map=face_map,
        **_mapped_fields(vector_map, vmap, fields), vector_map=vector_map,
        normals=np.ascontiguousarray(normals / np.maximum(np.linalg.norm(normals, axis=1), 1e-300)[:, None]),
        frames=frames, width=int(W), height=int(H), texel_size=1.0 / k,
        periodic=period is not None, face_scale=np.sqrt(area), area_distortion=area, angle_distortion=angle,
        gutter=gutter, charts=None if charts is None else np.asarray(charts, dtype=np.int32)[order],
    )


def distortion_summary(tex: TextureMesh, face_areas: np.ndarray | None = None) -> dict[str, float]:
    """Area-weighted statistics of a mapping's distortion (for reports and ``skinviz info``).

    Besides the distortions: ``texel_size_p5/median/p95``, the surface length of one texel face by
    face (mm for the bundled parts; area-weighted quantiles), and for layouts of several charts
    (with ``face_areas``) the charts' own texel sizes (``chart_texel_size_min/max`` and
    ``chart_texel_spread = max / min - 1``: 0 when every chart has one texel size), the chart count
    and the gutter width in texels.
    """
    w = np.ones(tex.faces.shape[0]) if face_areas is None else face_areas[tex.face_map]
    w = w / w.sum()
    ang = tex.angle_distortion
    finite = np.isfinite(ang)
    logarea = np.log(np.maximum(tex.area_distortion, 1e-12))
    out = {
        "area_distortion_rms_log": float(np.sqrt((w * logarea**2).sum())),
        "angle_distortion_mean": float((w[finite] * ang[finite]).sum() / max(w[finite].sum(), 1e-300)),
        "angle_distortion_p90": float(np.quantile(ang[finite], 0.9)) if finite.any() else math.inf,
        "faces_edge_on": int((~finite).sum()),
    }
    # the surface length of one texel, face by face (texel_size / face_scale), area-weighted
    ok = np.isfinite(tex.face_scale) & (tex.face_scale > 0)
    if ok.any():
        local = tex.texel_size / tex.face_scale[ok]
        order = np.argsort(local)
        cw = np.cumsum(w[ok][order])
        cw /= cw[-1]
        q = {p: float(local[order][min(np.searchsorted(cw, p), local.size - 1)]) for p in (0.05, 0.5, 0.95)}
        out.update(texel_size_p5=q[0.05], texel_size_median=q[0.5], texel_size_p95=q[0.95])
    if tex.charts is not None and face_areas is not None:
        # per chart: sqrt(surface area / texel area) x 1 texel; one value in every chart when uniform
        n = int(tex.charts.max()) + 1
        a3 = np.bincount(tex.charts, weights=face_areas[tex.face_map], minlength=n)
        e1 = tex.uv[tex.faces[:, 1]] - tex.uv[tex.faces[:, 0]]
        e2 = tex.uv[tex.faces[:, 2]] - tex.uv[tex.faces[:, 0]]
        at = np.bincount(tex.charts, weights=0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]), minlength=n)
        ts = np.sqrt(a3 / np.maximum(at, 1e-300))
        out.update(charts=n, chart_texel_size_min=float(ts.min()), chart_texel_size_max=float(ts.max()),
                   chart_texel_spread=float(ts.max() / ts.min() - 1.0), gutter_texels=int(tex.gutter))
    return out
