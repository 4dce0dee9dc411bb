"""Normal maps from the height field (thesis sec. 4.1), computed in the C core.

``n(s, t)``: the vertex normals in the texture frame ``(e_s, e_t, e_n)`` interpolated
barycentrically over the projected triangle that contains the texel centre (the same painter's
order as the furrows), normalised. Eq. 4.10 perturbs it::

    N'' = n + k_bump h_s (n x (0, n_z, -n_y)) + k_bump h_t ((n_z, 0, -n_x) x n)

with the forward differences of eq. 4.11, one texel apart: ``h_s = h[i, j+1] - h[i, j]`` and,
since ``t`` is up and image row 0 is the top, ``h_t = h[i-1, j] - h[i, j]`` (the row above). At the
image edge the difference is 0 (periodic grids wrap in ``s``). In ``units='px'`` (the thesis)
``k_bump`` multiplies height steps per texel, so its visual effect depends on the resolution; in
``units='mm'`` it multiplies true slopes, ``relief_um / 1000 / texel_size`` per unit of ``h``.

Tangent-space normal map (for Blender, game engines, glTF): the OpenGL / Blender / glTF convention,
"Y+": per texel the frame is ``T`` = the surface direction of increasing ``s`` (u), i.e. ``dP/ds`` of
the smooth surface of sec. 4.1, ``(n_z, 0, -n_x)`` normalised (it is orthogonal to ``n``, as
MikkTSpace's tangent is after orthogonalisation); ``B = n x T`` (increasing ``t`` / v, right-handed);
``N = n``. The stored vector is ``(N''.T, N''.B, N''.n)``, flat = ``(0, 0, 1)``; encode it as
``(v + 1) / 2`` for an 8/16-bit image (:func:`encode_normals`) - flat is (0.5, 0.5, 1.0), "bluish".
Rows are stored top = largest ``t`` (v = 1), as image files are. For DirectX-convention engines
(Unreal) flip the green channel (``Y-``). Outside the mesh every map holds ``(0, 0, 1)``.
"""
from __future__ import annotations

import numpy as np

from skinviz.geometry.texture import TextureMesh
from skinviz.params import FurrowParams
from skinviz.wrinkles import _furrows
from skinviz.wrinkles.bounds import CancelToken, run_cancellable
from skinviz.wrinkles.prepared import PreparedMesh, default_threads, prepare_mesh


def bump_factors(params: FurrowParams | float, texel_size: float = 1.0) -> tuple[float, float]:
    """``(k_s, k_t)``: what multiplies the per-texel height differences in eq. 4.10."""
    if isinstance(params, FurrowParams):
        k = float(params.bump)
        if params.units == "mm":
            k *= (params.relief_um / 1000.0) / float(texel_size)
        return k, k
    return float(params), float(params)


def _prep(tex):
    return tex if isinstance(tex, PreparedMesh) else prepare_mesh(tex)


def normal_maps(
    tex: TextureMesh,
    h: np.ndarray,
    params: FurrowParams | float,
    *,
    faceid: np.ndarray | None = None,
    tangent: bool = True,
    world: bool = True,
    out: tuple[np.ndarray | None, np.ndarray | None] | None = None,
    threads: int | None = None,
    cancel: CancelToken | None = None,
) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Perturbed normal map in the texture frame and the tangent-space normal map.

    Parameters
    ----------
    tex : TextureMesh
    h : (H, W) float
        Height field (with or without noise).
    params : FurrowParams or float
        ``bump`` (and units) from a FurrowParams, or k_bump itself.
    faceid : (H, W) int32, optional
        Face-id image of ``tex`` (computed if absent).
    out : pair of (H, W, 3) float32 or None, optional
        Arrays to write the two maps into (else new ones).
    threads : int, optional
        1 or 2 bands of rows in parallel (default: 2 from 1024 x 1024 texels); same result.
    cancel : CancelToken, optional
        Stops it (:class:`~skinviz.wrinkles.bounds.GenerateCancelled`), as the furrows' generate.

    Returns
    -------
    world : (H, W, 3) float32 or None
        Unit normals of eq. 4.10 in ``(e_s, e_t, e_n)``.
    tangent : (H, W, 3) float32 or None
        Unit normals in the tangent frame described in the module docstring.
    """
    prep = _prep(tex)
    H, W = prep.height, prep.width
    h = np.asarray(h)
    if h.shape != (H, W):
        raise ValueError(f"h has shape {h.shape}; expected {(H, W)}")
    hc = np.ascontiguousarray(h, dtype=np.float32)
    if faceid is None:
        fid, base = prep.faceid(), prep.base_normals()
    else:
        fid = np.ascontiguousarray(faceid, dtype=np.int32)
        if fid.shape != (H, W):
            raise ValueError(f"faceid has shape {fid.shape}; expected {(H, W)}")
        same = fid is prep.faceid() or np.array_equal(fid, prep.faceid())
        base = prep.base_normals() if same else base_normals(prep, faceid=fid)
    ks, kt = bump_factors(params, prep.texel_size)
    ow0, ot0 = out if out is not None else (None, None)
    for a in (ow0, ot0):
        if a is not None and (a.shape != (H, W, 3) or a.dtype != np.float32 or not a.flags.c_contiguous):
            raise ValueError(f"out array has shape {a.shape} and dtype {a.dtype}; expected {(H, W, 3)} float32")
    ow = (ow0 if ow0 is not None else np.empty((H, W, 3), dtype=np.float32)) if world else None
    ot = (ot0 if ot0 is not None else np.empty((H, W, 3), dtype=np.float32)) if tangent else None
    nthreads = default_threads(W, H) if threads is None else int(threads)
    token = cancel if cancel is not None else CancelToken()
    run_cancellable(lambda: _furrows.perturb_normals(W, H, prep.periodic, fid, base, hc, ks, kt, ow, ot, nthreads,
                                                     token.flag), token)
    return ow, ot


def base_normals(tex: TextureMesh, *, faceid: np.ndarray | None = None) -> np.ndarray:
    """(H, W, 3) float32 unperturbed normal map ``n(s, t)`` of sec. 4.1."""
    prep = _prep(tex)
    H, W = prep.height, prep.width
    if faceid is None:
        return prep.base_normals().copy()
    fid = np.ascontiguousarray(faceid, dtype=np.int32)
    if fid.shape != (H, W):
        raise ValueError(f"faceid has shape {fid.shape}; expected {(H, W)}")
    out = np.empty((H, W, 3), dtype=np.float32)
    _furrows.base_normals(*prep.mesh_args(), fid, prep.normals, out)
    return out


def perturb_normals(n: np.ndarray, h: np.ndarray, k_bump: float, *, periodic: bool = False) -> np.ndarray:
    """NumPy reference of eq. 4.10-4.11 on a given unperturbed normal map ``n`` (H, W, 3)."""
    n = np.asarray(n, dtype=np.float64)
    h = np.asarray(h, dtype=np.float64)
    hs = np.zeros_like(h)
    ht = np.zeros_like(h)
    if periodic:
        hs = np.roll(h, -1, axis=1) - h
    else:
        hs[:, :-1] = h[:, 1:] - h[:, :-1]
    ht[1:, :] = h[:-1, :] - h[1:, :]
    nx, ny, nz = n[..., 0], n[..., 1], n[..., 2]
    a = np.cross(n, np.stack([np.zeros_like(nz), nz, -ny], -1))
    b = np.cross(np.stack([nz, np.zeros_like(nz), -nx], -1), n)
    out = n + k_bump * hs[..., None] * a + k_bump * ht[..., None] * b
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def encode_normals(n: np.ndarray) -> np.ndarray:
    """Unit normals to colours in [0, 1]: ``(n + 1) / 2``."""
    return np.clip((np.asarray(n, dtype=np.float32) + 1.0) * 0.5, 0.0, 1.0)


def decode_normals(c: np.ndarray) -> np.ndarray:
    """Inverse of :func:`encode_normals`, renormalised."""
    v = np.asarray(c, dtype=np.float32) * 2.0 - 1.0
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)
