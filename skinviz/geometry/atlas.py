"""Layouts that cover the whole surface one to one: an automatic chart atlas and the mesh's own UVs.

``chart_atlas``
    xatlas (its Python bindings) cuts the mesh into charts, flattens each with little distortion
    and packs them into one square. xatlas scales every chart by the same number of texels per
    surface unit; the small differences its packing leaves (about 1 %) are removed here by
    shrinking each chart about its own centre to the largest chart's texel size, so that one texel
    covers the same length of skin in every chart (``chart_texel_spread`` reports what is left).
    Charts keep a gap of ``PADDING_REF`` texels of the reference packing (about 1/90 of the side),
    which the maps' gutters fill (see :mod:`skinviz.wrinkles.prepared`). The result is
    deterministic (xatlas gives the same atlas for the same mesh, tested) and is **cached**: in
    memory for the process, and on disk as ``atlas-<sha256>.npz`` in :func:`cache_dir` (``$SKINVIZ_CACHE_DIR``,
    else ``$XDG_CACHE_HOME/skinviz``, else ``~/.cache/skinviz``), keyed by a hash of the vertex
    and face arrays, the xatlas version and the options below; an unwritable cache folder only
    costs the cache. The atlas does not depend on the texel resolution: every resolution scales the
    same layout, so a preview and the final image agree. No chart is mirrored: xatlas flattens
    some charts with their orientation reversed (signed UV area negative, a left-handed tangent
    frame, MikkTSpace's ``w = -1``); each such chart is reflected in ``u`` about the middle of its
    own bounding box, so it keeps its place in the packing and every chart maps the surface with
    its orientation (``w = +1``, which readers that ignore ``w`` also shade right).
``mesh_uv_layout``
    The UVs that came with the mesh file (OBJ ``vt``, PLY per-vertex ``s, t`` / ``u, v`` /
    ``texture_u, texture_v`` or a per-face ``texcoord`` list). Refused with what is wrong when they
    are missing, not finite, outside [0, 1], or overlap (with the fraction of the mapped area that
    is covered twice).

Both return texture vertices ``vmap`` (the mesh vertex of each), texture faces in the mesh's face
order **and corner order** (so a texture face's barycentrics are its mesh face's), and coordinates.
"""
from __future__ import annotations

import hashlib
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from skinviz.geometry.mesh import Mesh, MeshError

#: Reference packing: xatlas packs into about this many texels a side, with this many texels
#: between charts (the gap scales with the resolution the atlas is drawn at).
RESOLUTION_REF = 1024
PADDING_REF = 16
#: Bump when the atlas options or post-processing change (old cache files are then ignored).
ATLAS_FORMAT = 4
#: Largest fraction of overlapping UV area accepted in a mesh's own UVs (rounding at shared edges).
OVERLAP_TOLERANCE = 1e-3

_MEMORY: dict[str, "ChartAtlas"] = {}


@dataclass(frozen=True, eq=False)
class ChartAtlas:
    """A chart atlas of one mesh, in surface units (mm for the bundled parts).

    Attributes
    ----------
    vmap : (Vt,) int64
        Mesh vertex of each texture vertex (vertices on chart seams appear once per chart).
    faces : (nF, 3) int64
        Texture faces, row ``f`` is mesh face ``f`` with the same corner order.
    uv : (Vt, 2) float64
        Chart coordinates in surface units: one unit of ``uv`` is one unit of surface length.
    chart : (nF,) int32
        Chart of each face.
    gap : float
        Smallest distance between two charts, in surface units.
    chart_texel_spread : float
        ``max / min - 1`` of the charts' surface length per uv unit after equalising (0 ideal).
    seconds : float
        Time xatlas took to build it (when it was built, not when it came from the cache).
    source : str
        ``built``, ``memory`` or ``disk``: where this call got it.
    """

    vmap: np.ndarray
    faces: np.ndarray
    uv: np.ndarray
    chart: np.ndarray
    gap: float
    chart_texel_spread: float
    seconds: float
    source: str = "built"

    @property
    def n_charts(self) -> int:
        return int(self.chart.max()) + 1 if self.chart.size else 0


def cache_dir() -> Path:
    """Folder of the atlas cache files (see the module docs)."""
    env = os.environ.get("SKINVIZ_CACHE_DIR")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "skinviz"


def atlas_key(mesh: Mesh) -> str:
    """Content hash of what the atlas of ``mesh`` depends on."""
    import xatlas

    h = hashlib.sha256()
    h.update(f"skinviz-atlas {ATLAS_FORMAT} xatlas {getattr(xatlas, '__version__', '?')} "
             f"{RESOLUTION_REF} {PADDING_REF}".encode())
    h.update(np.ascontiguousarray(mesh.V, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh.F, dtype=np.int64).tobytes())
    return h.hexdigest()


def chart_atlas(mesh: Mesh) -> ChartAtlas:
    """The chart atlas of ``mesh``: from memory, from the disk cache, or built (see the module docs).

    Raises
    ------
    MeshError
        A non-manifold mesh (edges shared by more than two faces, or "bowtie" vertices).
    """
    from dataclasses import replace

    key = atlas_key(mesh)
    hit = _MEMORY.get(key)
    if hit is not None:
        return replace(hit, source="memory")
    path = cache_dir() / f"atlas-{key}.npz"
    atlas = _load(path, mesh)
    if atlas is None:
        atlas = _build(mesh)
        _save(path, atlas)
    if len(_MEMORY) >= 8:
        _MEMORY.pop(next(iter(_MEMORY)))
    _MEMORY[key] = atlas
    return atlas


def _load(path: Path, mesh: Mesh) -> ChartAtlas | None:
    try:
        with np.load(path, allow_pickle=False) as z:
            a = ChartAtlas(vmap=z["vmap"].astype(np.int64), faces=z["faces"].astype(np.int64),
                           uv=z["uv"].astype(np.float64), chart=z["chart"].astype(np.int32), gap=float(z["gap"]),
                           chart_texel_spread=float(z["spread"]), seconds=float(z["seconds"]), source="disk")
    except (OSError, KeyError, ValueError):
        return None
    ok = (a.faces.shape == mesh.F.shape and a.vmap.size and a.vmap.max() < mesh.n_vertices
          and a.faces.max() < a.uv.shape[0] and np.array_equal(a.vmap[a.faces], mesh.F))
    return a if ok else None


def _save(path: Path, a: ChartAtlas) -> None:
    """Write the cache file atomically; a folder that cannot be written only costs the cache."""
    from skinviz.atomic import atomic_path

    try:
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            np.savez(fh, vmap=a.vmap, faces=a.faces, uv=a.uv, chart=a.chart, gap=a.gap,
                     spread=a.chart_texel_spread, seconds=a.seconds)
    except OSError:
        pass


def check_manifold(mesh: Mesh, what: str) -> None:
    """Refuse meshes that a chart parametrisation cannot map: non-manifold edges or "bowtie" vertices."""
    import igl

    from skinviz.geometry.mesh import count_nonmanifold_edges

    nm_edges = count_nonmanifold_edges(mesh.F)
    if nm_edges:
        raise MeshError(f"{mesh.name}: the {what} mapping needs a manifold mesh; {nm_edges} edges are shared by more"
                        " than two triangles. Use planar or cylindrical projection, or repair the mesh")
    ok = np.asarray(igl.is_vertex_manifold(mesh.F), dtype=bool).ravel()
    if not ok.all():
        v = int(np.flatnonzero(~ok)[0])
        raise MeshError(f"{mesh.name}: the {what} mapping needs a manifold mesh; {int((~ok).sum())} vertices join"
                        f" surface pieces that share only that vertex (first: vertex {v}, a 'bowtie'). Use planar"
                        " or cylindrical projection, or repair the mesh")


def _build(mesh: Mesh) -> ChartAtlas:
    import xatlas

    check_manifold(mesh, "atlas")
    t0 = time.perf_counter()
    atlas = xatlas.Atlas()
    atlas.add_mesh(np.ascontiguousarray(mesh.V, dtype=np.float32), np.ascontiguousarray(mesh.F, dtype=np.uint32),
                   np.ascontiguousarray(mesh.N, dtype=np.float32))
    pack = xatlas.PackOptions()
    pack.resolution = RESOLUTION_REF
    pack.padding = PADDING_REF
    pack.bilinear = True
    atlas.generate(xatlas.ChartOptions(), pack)
    if atlas.atlas_count != 1:
        raise MeshError(f"{mesh.name}: the atlas did not fit one image ({atlas.atlas_count}); use lscm or planar")
    vmap, idx, uv01 = atlas.get_mesh(0)
    seconds = time.perf_counter() - t0
    vmap = np.asarray(vmap, dtype=np.int64)
    faces = np.asarray(idx, dtype=np.int64)
    if not np.array_equal(vmap[faces], mesh.F):
        raise RuntimeError("xatlas changed the faces' corner order")  # the layout contract; a bug if it happens
    # texels of the reference packing -> surface units (xatlas: texels_per_unit texels per unit)
    uv = np.asarray(uv01, dtype=np.float64) * np.array([atlas.width, atlas.height]) / atlas.texels_per_unit
    uv[:, 1] = uv[:, 1].max() - uv[:, 1] + uv[:, 1].min()  # xatlas's v runs down the image; ours runs up
    chart = uv_components(faces, uv.shape[0])
    flipped = unmirror_charts(uv, faces, chart)
    if flipped is not uv:  # a reflected chart no longer nests where it was packed: pack again
        vmap, faces, uv = _repack(vmap, faces, flipped, pack)
        if not np.array_equal(vmap[faces], mesh.F):
            raise RuntimeError("xatlas changed the faces' corner order")
        chart = uv_components(faces, uv.shape[0])
    uv, spread = _equalise_charts(mesh, uv, faces, chart)
    gap = _chart_gap(uv, faces, chart, 2.0 / atlas.texels_per_unit)  # 2-texel raster: 6x faster, a little short
    return ChartAtlas(vmap=vmap, faces=faces, uv=uv, chart=chart, gap=gap, chart_texel_spread=spread,
                      seconds=seconds, source="built")


def uv_components(faces: np.ndarray, n_uv: int) -> np.ndarray:
    """(nF,) int32 chart of each face: faces joined through shared texture vertices."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    nf = faces.shape[0]
    rows = np.repeat(np.arange(nf), 3)
    A = sp.coo_matrix((np.ones(rows.size), (rows, faces.ravel())), shape=(nf, n_uv)).tocsr()
    _, lab = connected_components(A @ A.T, directed=False)
    # number charts by their first face, so that the numbering is the same however scipy labels
    first = np.full(lab.max() + 1, nf)
    np.minimum.at(first, lab, np.arange(nf))
    rank = np.empty_like(first)
    rank[np.argsort(first)] = np.arange(first.size)
    return rank[lab].astype(np.int32)


def _repack(vmap: np.ndarray, faces: np.ndarray, uv: np.ndarray, ref):
    """xatlas's packing of the charts ``uv[faces]`` as they are: ``(vmap, faces, uv)`` with ``uv``
    in the input's units. Its chart rotations are off: xatlas turns a chart by swapping ``u`` and
    ``v`` (a reflection) and aligns it to its axes with a basis that may be one."""
    import xatlas

    pack = xatlas.PackOptions()
    pack.resolution, pack.padding, pack.bilinear = ref.resolution, ref.padding, ref.bilinear
    pack.rotate_charts = False
    pack.rotate_charts_to_axis = False
    atlas = xatlas.Atlas()
    lo = uv.min(axis=0)
    atlas.add_uv_mesh(np.ascontiguousarray(uv - lo, dtype=np.float32), np.ascontiguousarray(faces, dtype=np.uint32))
    atlas.generate(xatlas.ChartOptions(), pack)
    if atlas.atlas_count != 1:
        raise MeshError(f"the atlas did not fit one image ({atlas.atlas_count}); use lscm or planar")
    vmap2, idx, uv01 = atlas.get_mesh(0)
    vmap2 = np.asarray(vmap2, dtype=np.int64)
    out = np.asarray(uv01, dtype=np.float64) * np.array([atlas.width, atlas.height]) / atlas.texels_per_unit
    return vmap[vmap2], np.asarray(idx, dtype=np.int64), out


def unmirror_charts(uv: np.ndarray, faces: np.ndarray, chart: np.ndarray) -> np.ndarray:
    """(Vt, 2) ``uv`` with every chart whose total signed area is negative (mirrored: its faces
    run clockwise in ``uv`` while they run counter-clockwise on the surface) reflected in ``u``
    about the middle of its own bounding box: the chart covers the same box, now with the
    surface's orientation."""
    n = int(chart.max()) + 1
    mirrored = np.bincount(chart, weights=_signed_areas(uv, faces), minlength=n) < 0
    if not mirrored.any():
        return uv
    vchart = np.zeros(uv.shape[0], dtype=np.int64)
    vchart[faces.ravel()] = np.repeat(chart, 3)
    lo = np.full(n, np.inf)
    hi = np.full(n, -np.inf)
    np.minimum.at(lo, vchart, uv[:, 0])
    np.maximum.at(hi, vchart, uv[:, 0])
    out = uv.copy()
    flip = mirrored[vchart]
    out[flip, 0] = lo[vchart[flip]] + hi[vchart[flip]] - uv[flip, 0]
    return out


def _signed_areas(uv: np.ndarray, faces: np.ndarray) -> np.ndarray:
    e1 = uv[faces[:, 1]] - uv[faces[:, 0]]
    e2 = uv[faces[:, 2]] - uv[faces[:, 0]]
    return 0.5 * (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])


def chart_texel_sizes(mesh: Mesh, uv: np.ndarray, faces: np.ndarray, chart: np.ndarray) -> np.ndarray:
    """Surface length per uv unit of each chart: ``sqrt(surface area / uv area)``."""
    n = int(chart.max()) + 1
    a3 = np.bincount(chart, weights=mesh.face_areas(), minlength=n)
    auv = np.bincount(chart, weights=np.abs(_signed_areas(uv, faces)), minlength=n)
    return np.sqrt(a3 / np.maximum(auv, 1e-300))


def _equalise_charts(mesh: Mesh, uv: np.ndarray, faces: np.ndarray, chart: np.ndarray):
    """Shrink each chart about its centre to the largest chart's texel size (shrinking never closes
    a gap by more than the chart's own change, about 1 % of its size)."""
    ts = chart_texel_sizes(mesh, uv, faces, chart)
    target = ts.max()
    vchart = np.zeros(uv.shape[0], dtype=np.int64)
    vchart[faces.ravel()] = np.repeat(chart, 3)
    lo = np.full((ts.size, 2), np.inf)
    hi = np.full((ts.size, 2), -np.inf)
    np.minimum.at(lo, vchart, uv)
    np.maximum.at(hi, vchart, uv)
    c = (lo + hi) / 2
    s = (ts / target)[vchart]
    out = (c[vchart] + (uv - c[vchart]) * s[:, None]) * target  # then one uv unit = one surface unit
    after = chart_texel_sizes(mesh, out, faces, chart)
    return out, float(after.max() / after.min() - 1.0)


def coverage(uv: np.ndarray, faces: np.ndarray, width: int, height: int, *, label: np.ndarray | None = None):
    """Rasterise the triangles ``uv[faces]`` (texel units, ``t`` up) at texel centres.

    Returns ``(count, last)``: (H, W) int32 how many triangles contain each texel centre strictly
    (a centre on a shared edge counts for neither side's tie only once), and the ``label`` of the
    last one (or its face index), -1 where none. Rows are top = largest ``t``.
    """
    P = uv[faces]  # (nF, 3, 2)
    lo = np.floor(P.min(axis=1) - 0.5).astype(np.int64) + 1
    hi = np.ceil(P.max(axis=1) - 0.5).astype(np.int64) - 0
    lo = np.maximum(lo, 0)
    hi = np.minimum(hi, np.array([width - 1, height - 1]))
    nx = np.maximum(hi[:, 0] - lo[:, 0] + 1, 0)
    ny = np.maximum(hi[:, 1] - lo[:, 1] + 1, 0)
    n = nx * ny
    count = np.zeros(width * height, dtype=np.int32)
    last = np.full(width * height, -1, dtype=np.int64)
    lab = np.arange(faces.shape[0]) if label is None else np.asarray(label)
    chunk = 4_000_000
    f0 = 0
    cum = np.cumsum(n)
    while f0 < faces.shape[0]:
        base = cum[f0 - 1] if f0 else 0
        f1 = int(np.searchsorted(cum, base + chunk, side="right"))
        f1 = max(f1, f0 + 1)
        idx = np.repeat(np.arange(f0, f1), n[f0:f1])
        if idx.size:
            k = np.arange(idx.size) - np.repeat(cum[f0:f1] - n[f0:f1] - base, n[f0:f1])
            x = lo[idx, 0] + k % nx[idx]
            y = lo[idx, 1] + k // nx[idx]
            px, py = x + 0.5, y + 0.5
            a, b, c = P[idx, 0], P[idx, 1], P[idx, 2]
            d = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
            w0 = (b[:, 0] - px) * (c[:, 1] - py) - (b[:, 1] - py) * (c[:, 0] - px)
            w1 = (c[:, 0] - px) * (a[:, 1] - py) - (c[:, 1] - py) * (a[:, 0] - px)
            w2 = d - w0 - w1
            sg = np.sign(d)
            eps = 1e-9 * np.abs(d)
            inside = (w0 * sg > eps) & (w1 * sg > eps) & (w2 * sg > eps) & (d != 0)
            pix = (height - 1 - y[inside]) * width + x[inside]
            np.add.at(count, pix, 1)
            last[pix] = lab[idx[inside]]
        f0 = f1
    return count.reshape(height, width), last.reshape(height, width)


def _chart_gap(uv: np.ndarray, faces: np.ndarray, chart: np.ndarray, texel: float) -> float:
    """Smallest distance between two charts (surface units), measured on a raster of ``texel``."""
    from scipy import ndimage

    lo = uv.min(axis=0)
    st = (uv - lo) / texel + 2
    W, H = (int(math.ceil(v)) + 2 for v in st.max(axis=0))
    _, lab = coverage(st, faces, W, H, label=chart)
    gap = np.inf
    n = int(chart.max()) + 1
    if n < 2:
        return float("inf")
    # distance from every texel to the nearest texel of a chart; a texel of chart c whose nearest
    # texel of another chart is d away bounds the gap by d
    empty = lab < 0
    _, (iy, ix) = ndimage.distance_transform_edt(empty, return_indices=True)
    near = lab[iy, ix]
    # boundary pixels where two charts' Voronoi regions meet
    for axis in (0, 1):
        a = near
        b = np.roll(near, -1, axis=axis)
        diff = a != b
        if axis == 0:
            diff[-1, :] = False
        else:
            diff[:, -1] = False
        ys, xs = np.nonzero(diff)
        if ys.size:
            ys2, xs2 = (ys + 1, xs) if axis == 0 else (ys, xs + 1)
            pa = np.stack([iy[ys, xs], ix[ys, xs]], 1)
            pb = np.stack([iy[ys2, xs2], ix[ys2, xs2]], 1)
            gap = min(gap, float(np.sqrt(((pa - pb) ** 2).sum(axis=1)).min()))
    return float(gap - 1.0) * texel  # centre to centre distance less one texel of the charts' own


def mesh_uv_layout(mesh: Mesh) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The mesh's own UVs as texture vertices: ``(vmap, faces, uv)`` with ``uv`` in [0, 1].

    Raises
    ------
    MeshError
        The mesh has no UVs (or some faces lack them), they are NaN/infinite, outside [0, 1]
        (UDIM tiles, wrapping), or they overlap (more than ``OVERLAP_TOLERANCE`` of the mapped area
        is covered twice: mirrored halves, stacked islands), saying which and how much.
    """
    cuv = mesh.uv
    if cuv is None:
        raise MeshError(f"{mesh.name}: the mesh has no texture coordinates (OBJ vt, PLY s/t or u/v); use"
                        " projection.kind = atlas, which makes a layout")
    cuv = np.asarray(cuv, dtype=np.float64)
    missing = ~np.isfinite(cuv).all(axis=(1, 2))
    if missing.any():
        raise MeshError(f"{mesh.name}: {int(missing.sum())} of {cuv.shape[0]} faces have no texture coordinates or"
                        f" NaN/infinite ones (first: face {int(np.flatnonzero(missing)[0])}); use projection.kind ="
                        " atlas")
    out = (cuv < 0) | (cuv > 1)
    if out.any():
        bad = int(out.any(axis=(1, 2)).sum())
        raise MeshError(f"{mesh.name}: {bad} faces have texture coordinates outside [0, 1] (range"
                        f" {cuv.min():.4g} to {cuv.max():.4g}: tiles or wrapping); use projection.kind = atlas")
    flat = np.abs(_signed_areas(cuv.reshape(-1, 2), np.arange(cuv.shape[0] * 3).reshape(-1, 3))) < 1e-14
    if flat.any():
        raise MeshError(f"{mesh.name}: {int(flat.sum())} faces have zero area in their texture coordinates (first:"
                        f" face {int(np.flatnonzero(flat)[0])}); they would get no texels: use projection.kind = atlas")
    # texture vertices: one per distinct (mesh vertex, uv)
    corners = np.column_stack([mesh.F.reshape(-1).astype(np.float64), cuv.reshape(-1, 2)])
    uniq, inv = np.unique(corners, axis=0, return_inverse=True)
    vmap = uniq[:, 0].astype(np.int64)
    uv = uniq[:, 1:].copy()
    faces = inv.reshape(-1, 3).astype(np.int64)
    frac = overlap_fraction(uv, faces)
    if frac > OVERLAP_TOLERANCE:
        raise MeshError(f"{mesh.name}: the mesh's texture coordinates overlap: {100 * frac:.3g} % of the mapped area"
                        " is covered by more than one face (mirrored or stacked UV islands); a texture must cover"
                        " the surface one to one: use projection.kind = atlas")
    return vmap, faces, uv


def overlap_fraction(uv: np.ndarray, faces: np.ndarray, resolution: int = 1024) -> float:
    """Fraction of the area covered by ``uv[faces]`` (in [0, 1]) that more than one face covers,
    measured at ``resolution`` x ``resolution`` texel centres."""
    count, _ = coverage(np.asarray(uv) * resolution, faces, resolution, resolution)
    covered = int((count > 0).sum())
    return float((count > 1).sum()) / covered if covered else 0.0
