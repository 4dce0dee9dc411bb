"""Statistics of a generated wrinkle pattern, to check the thesis's three claims (Bando 2001, sec. 6).

The claims of sec. 2 / 6 (Figure 6.4) and the numbers that test them:

1. *Furrows run along local directions*: ``orientation_error_mean_deg`` / ``_p90_deg``, the angle
   between the furrows' direction (from the structure tensor of the height field) and the nearer
   of the two direction fields, on the furrows' centre lines.
2. *Most closed polygons are roughly diamond-shaped*: ``cells_count``, ``diamond_fraction``.
3. *An intersection of two furrows of the same direction is the endpoint of one of them*: with
   per-field masks, ``crossings_1`` / ``crossings_2`` (furrows of one field crossing each other)
   should be about 0 while ``t_junctions_1`` / ``t_junctions_2`` count the furrows that end at
   another of their field; in the merged image the crossings are those of the two fields.
   Skeletons of per-field masks overcount crossings: furrows of one field that run side by side
   within a texel or two (they touch but never meet, so neither stops) merge into one line that
   splits again. For a generated pattern, :func:`measure_furrows` takes the exact per-field
   topology from the rasterizer's segment records (:func:`segment_topology`); images fall back
   to skeletons. :func:`thesis_claims` states with numbers whether each claim holds.

Everything here is scipy.ndimage, NumPy and the C core's image kernels (thinning, neighbourhood codes and
labels, Gaussian filtering; no scikit-image). Conventions are those of
:mod:`skinviz.geometry.texture`: image row 0 at the top, ``s`` right and ``t`` **up**, so a direction
``(ds, dt)`` points towards increasing column and *decreasing* row.

Definitions
-----------
furrow mask
    ``height < threshold`` (default 0.999: any texel the rasterizer lowered, since the noise-free
    image is exactly 1 off the furrows; pass a lower value, or ``"otsu"``, for noisy images), inside
    ``region`` (default: the whole image; the sweep passes the mesh's projection).
coverage
    Furrow texels / region texels.
skeleton
    Topology-preserving thinning of the furrow mask (8-connected centre lines), then removal of
    spurs: branches that end freely within ``prune_px`` texels of a junction (thinning artefacts at
    the corners of wide furrows).
endpoints, t_junctions, crossings, junctions_other
    On the skeleton: an *endpoint* is a pixel whose 8-neighbourhood, read as a cycle, has exactly one
    0 -> 1 transition (the crossing number; a staircase is one branch). Pixels with a crossing number
    >= 3 or with 3 or more neighbours are junction candidates (8-connected clusters of them); two
    3-way clusters linked by a skeleton branch of at most ``merge_px`` pixels form one junction
    (thinning turns a wide "+" into two 3-way points joined by a short branch), each cluster joining
    at most one other, nearest first (so junctions a few texels apart along a furrow of a dense
    pattern stay apart). The *degree* of a junction is the number of skeleton branches
    that leave it (a thick spot of a line has degree 2 and is no junction): 3 is a T-junction (a
    furrow ending at another; Y-shapes included), 4 a crossing, more ``junctions_other``. Only
    features whose neighbourhood lies at least ``border_px`` texels inside the region and the image
    are counted (furrows stop at the mesh border; those ends are no pattern feature).
orientation_error_mean_deg, orientation_error_p90_deg
    Structure tensor ``J = G_rho * (grad h grad h^T)`` with Gaussian derivatives of scale
    ``sigma``; the furrow direction is perpendicular to ``J``'s main eigenvector. Its axial angle to
    the field (``field1``/``field2``: per-texel directions, compared modulo 180 degrees, the nearer of
    the two) on skeleton pixels away from junctions (farther than ``1 + rho``). NaN without
    fields. With masks, ``_1`` / ``_2`` compare each field's own furrows with its own field.
    ``coherence_mean``: mean of ``(l1 - l2) / (l1 + l2)`` there (1 = perfectly oriented).
spacing_px, spacing_mm
    From every sampled centre-line pixel (away from junctions), walk along the local normal both
    ways until the next centre line that runs within 30 degrees of parallel (lines of the other
    direction are crossed); the perpendicular distance to it is one sample; ``spacing_px`` is the
    median of the samples (centre to centre). Walks that leave the region or exceed ``max_spacing``
    give no sample. With masks, ``spacing_px_1`` / ``_2`` use one field's centre lines.
width_px
    Furrow area / centre-line length (:func:`skeleton_length`), the mean width.
width_half_depth_px, width_half_depth_mm
    The same at half depth: the area of the texels deeper than half the furrows' depth (the depth
    is ``1 -`` the 10th percentile of the furrow texels' height) over the centre-line length.
cells_count, cells_per_mm2, cell_area_*
    Closed cells are the 4-connected components of non-furrow texels of the region that touch
    neither the image edge nor the outside of the region, with at least ``min_cell_px`` texels.
    Areas are interior areas (furrows excluded), in texels (``_px``) and, given ``texel_size_mm``,
    mm^2 (``_mm2``, at the nominal texel size: the mapping's distortion is not undone).
    ``cells_per_mm2`` = 1 / ``cell_area_shared_mean_mm2``, the mean area of a cell with the furrow
    area shared out among the neighbouring cells (each furrow texel within a furrow width of a
    closed cell goes to the nearest one: :func:`~skinviz.analysis.metrics.cells.shared_cell_areas`),
    so it is the density of cells on the skin they tile, as skin replicas are measured.
diamond_fraction
    A cell is *roughly diamond-shaped* when its convex hull (of the pixel centres) is filled by the
    cell to at least ``solidity_min`` (0.8: cell texels / texel centres in the hull, by Pick's
    theorem), the largest quadrilateral with corners on the hull covers at least ``quad_min``
    (0.85) of the hull, and the largest triangle at most ``tri_max``
    (0.8) of it (so triangles do not count as degenerate quadrilaterals). A square or rhombus gives
    quadrilateral 1, triangle 0.5; a regular pentagon 0.72 / 0.60 and a hexagon 0.67 / 0.50 fail.
    ``diamond_fraction`` = diamond cells / closed cells (NaN with no cell).

All of these are taken on the noise-free furrows. What k_noise and k_bump change is measured by
:func:`relief_metrics` on the generated maps (a sweep records it with every point):
``relief_std`` (the height's spread with its noise) and ``normal_tilt_mean_deg`` /
``normal_tilt_p90_deg`` (the normal map's angle to the unperturbed normals).
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from skinviz.analysis.metrics.cells import _cell_stats, cell_shape, closed_cells, shared_cell_areas
from skinviz.analysis.metrics.claims import format_claims, thesis_claims
from skinviz.analysis.metrics.orientation import _axial_error, _check_field, _spacing_samples, structure_orientation
from skinviz.analysis.metrics.skeleton import (
    _EIGHT,
    _disk,
    _junction_zones,
    _prune,
    dilate,
    erode,
    furrow_mask,
    junctions,
    skeleton_length,
    skeletonize,
)
from skinviz.analysis.metrics.topology import segment_topology
from skinviz.errors import SkinvizError

__all__ = [
    "pattern_metrics",
    "furrow_mask",
    "skeletonize",
    "skeleton_length",
    "junctions",
    "structure_orientation",
    "closed_cells",
    "cell_shape",
    "read_height_image",
    "segment_topology",
    "thesis_claims",
    "format_claims",
    "measure_furrows",
    "segment_capacity",
]

# ---------------------------------------------------------------------------------- public ---

def _pct(a: np.ndarray, q: float) -> float:
    return float(np.percentile(a, q)) if a.size else math.nan


def _mean(a: np.ndarray) -> float:
    return float(np.mean(a)) if a.size else math.nan


def pattern_metrics(
    height: np.ndarray,
    *,
    field1: np.ndarray | None = None,
    field2: np.ndarray | None = None,
    masks: tuple[np.ndarray, np.ndarray] | None = None,
    segments: tuple[np.ndarray | None, np.ndarray | None] | None = None,
    ids: tuple[np.ndarray | None, np.ndarray | None] | None = None,
    periodic: bool = False,
    region: np.ndarray | None = None,
    texel_size_mm: float | None = None,
    threshold: float | str = 0.999,
    sigma: float = 1.0,
    rho: float = 2.0,
    merge_px: float | None = None,
    prune_px: float | None = None,
    border_px: int = 3,
    min_cell_px: int = 4,
    max_spacing: float | None = None,
    max_samples: int = 4000,
    solidity_min: float = 0.8,
    quad_min: float = 0.85,
    tri_max: float = 0.8,
) -> dict[str, float | int]:
    """Pattern statistics of a wrinkle height field (definitions in the module docstring).

    Parameters
    ----------
    height : (H, W) float
        Height in [0, 1], 1 = skin surface, furrows darker; row 0 at the top (largest ``t``).
    field1, field2 : (H, W, 2) float, optional
        Per-texel expected furrow directions ``(ds, dt)`` in the texel frame, ``t`` up (e.g. the
        projected fields interpolated over the texels). Zero vectors are ignored.
    masks : pair of (H, W) bool, optional
        Per-field furrow masks (the rasterizer's per-field images ``< 1``): adds ``_1`` / ``_2``
        junction counts, orientation errors (each against its own field) and spacings.
        The junction counts of a skeleton of such a mask are approximate: furrows of one field
        that run side by side within a texel or two merge in it (see ``touches`` in
        :func:`segment_topology`), and look like junctions.
    segments : pair of (k, 6) float or None, optional
        The rasterizer's complete per-field segment records
        (:attr:`~skinviz.wrinkles.furrows.FurrowResult.segments`; ``None`` for a field whose records were
        truncated): the ``_1`` / ``_2`` junction counts become the exact topology of the centre
        lines (:func:`segment_topology`; also ``self_crossings_k``, ``border_ends_k`` and, with
        ``ids``, ``touches_k``), and ``topology_exact`` is 1 (0 when they come from skeletons).
    ids : pair of (H, W) int or None, optional
        The rasterizer's per-field centre-line furrow ids (with ``segments``: ``touches_k``).
    periodic : bool
        The grid wraps in ``s`` (cylindrical mappings; used with ``segments``).
    region : (H, W) bool, optional
        Texels that belong to the surface (the mesh's projection); default all.
    texel_size_mm : float, optional
        Millimetres per texel: fills the ``_mm`` / ``_mm2`` / ``per_mm2`` entries (NaN otherwise).
    threshold : float or "otsu"
        Furrow texels are ``height < threshold``.
    sigma, rho : float
        Structure-tensor derivative and integration scales (texels).
    merge_px, prune_px : float, optional
        Junction merge distance and spur length; default from the mean furrow width ``w``:
        ``max(2, 1.5 w)`` (skeleton pixels) and ``max(3, 1.5 w)``.
    border_px : int
        Features (ends, junctions) closer than this to the region's or the image's edge are ignored.
    min_cell_px : int
        Smaller closed cells are ignored (specks between crossing furrows).
    max_spacing : float, optional
        Longest walk for the spacing (default a quarter of the shorter image side, at most 256).
    max_samples : int
        Centre-line pixels sampled for orientation and spacing (evenly strided; deterministic).
    solidity_min, quad_min, tri_max : float
        The diamond test's thresholds.

    Returns
    -------
    dict
        Flat ``{name: float or int}``; NaN where a statistic is undefined (no cells, no fields).
    """
    h = np.asarray(height, dtype=np.float64)
    if h.ndim != 2:
        raise ValueError(f"height has shape {h.shape}; expected (H, W)")
    shape = h.shape
    H, W = shape
    if region is None:
        region = np.ones(shape, dtype=bool)
    else:
        region = np.asarray(region, dtype=bool)
        if region.shape != shape:
            raise ValueError(f"region has shape {region.shape}; expected {shape}")
    f1 = _check_field("field1", field1, shape)
    f2 = _check_field("field2", field2, shape)
    if masks is not None:
        if len(masks) != 2:
            raise ValueError("masks must be a pair (mask of field 1, mask of field 2)")
        masks = tuple(np.asarray(m, dtype=bool) & region for m in masks)  # type: ignore[assignment]
        for k, m in enumerate(masks, 1):
            if m.shape != shape:
                raise ValueError(f"masks[{k - 1}] has shape {m.shape}; expected {shape}")
    mm = float(texel_size_mm) if texel_size_mm is not None else math.nan
    if max_spacing is None:
        max_spacing = float(min(256, max(8, min(H, W) // 4)))

    mask = furrow_mask(h, threshold, region)
    n_region = int(np.count_nonzero(region))
    n_furrow = int(np.count_nonzero(mask))
    out: dict[str, float | int] = {
        "region_px": n_region,
        "coverage": n_furrow / n_region if n_region else 0.0,
    }
    valid = np.pad(region, 1, constant_values=False)
    if border_px > 0:
        valid = erode(valid, _EIGHT, border_px)
    valid = valid[1:-1, 1:-1]

    def analyse(m: np.ndarray, img: np.ndarray, fields: list[np.ndarray], suffix: str,
                topo: dict[str, Any] | None = None):
        """Skeleton statistics of mask ``m``; the junction counts from ``topo`` when given."""
        sk0 = skeletonize(m)
        n_sk0 = int(np.count_nonzero(sk0))
        length = skeleton_length(sk0)
        width = int(np.count_nonzero(m)) / length if length > 0 else 0.0
        mp = max(2.0, 1.5 * width) if merge_px is None else float(merge_px)
        pp = max(3.0, 1.5 * width) if prune_px is None else float(prune_px)
        sk, zones = _prune(sk0, pp, mp)
        if topo is None:
            jn = junctions(sk, merge_px=mp, valid=valid, zones=zones)
            zone = jn["zone"]
        else:  # exact counts from the segment records: the skeleton's zones only
            jn = topo
            zone = (zones if zones is not None else _junction_zones(sk, mp))[0]
        res: dict[str, float | int] = {
            f"endpoints{suffix}": jn["endpoints"],
            f"t_junctions{suffix}": jn["t_junctions"],
            f"crossings{suffix}": jn["crossings"],
            f"junctions_other{suffix}": jn["junctions_other"],
        }
        theta, coh = structure_orientation(img, sigma=sigma, rho=rho)
        away = sk & valid
        if zone.any():
            away &= ~dilate(zone, _disk(1 + rho))
        pix = np.argwhere(away)
        if len(pix) > max_samples:
            pix = pix[np.linspace(0, len(pix) - 1, max_samples).astype(np.int64)]
        th = theta[pix[:, 0], pix[:, 1]] if len(pix) else np.empty(0)
        if fields:
            errs = np.stack([_axial_error(th, f[pix[:, 0], pix[:, 1]]) for f in fields], 0) if len(pix) else \
                np.empty((1, 0))
            with np.errstate(all="ignore"):
                e = np.nanmin(errs, axis=0) if errs.shape[1] and not np.all(np.isnan(errs)) else np.empty(0)
            e = e[np.isfinite(e)] if e.size else e
            res[f"orientation_error_mean_deg{suffix}"] = _mean(e)
            res[f"orientation_error_p90_deg{suffix}"] = _pct(e, 90)
        else:
            res[f"orientation_error_mean_deg{suffix}"] = math.nan
            res[f"orientation_error_p90_deg{suffix}"] = math.nan
        res[f"coherence_mean{suffix}"] = _mean(coh[pix[:, 0], pix[:, 1]]) if len(pix) else math.nan
        sp = _spacing_samples(sk, theta, region, pix, max_spacing=max_spacing)
        spacing = float(np.median(sp)) if sp.size else math.nan
        res[f"spacing_px{suffix}"] = spacing
        res[f"spacing_mm{suffix}"] = spacing * mm
        res[f"width_px{suffix}"] = width
        deep = img[m]
        if deep.size and length > 0:
            half = 1.0 - 0.5 * (1.0 - float(np.percentile(deep, 10)))
            res[f"width_half_depth_px{suffix}"] = int(np.count_nonzero(m & (img < half))) / length
        else:
            res[f"width_half_depth_px{suffix}"] = 0.0
        res[f"width_half_depth_mm{suffix}"] = res[f"width_half_depth_px{suffix}"] * mm
        if suffix == "":
            res["skeleton_px"] = n_sk0
        return res

    topos: list[dict[str, Any] | None] = [None, None]
    if segments is not None:
        if len(segments) != 2:
            raise ValueError("segments must be a pair (records of field 1, records of field 2)")
        for k, sg in enumerate(segments, 1):
            if sg is None:
                continue
            idk = None if ids is None else ids[k - 1]
            if idk is not None and np.shape(idk) != shape:
                raise ValueError(f"ids[{k - 1}] has shape {np.shape(idk)}; expected {shape}")
            topos[k - 1] = segment_topology(sg, shape, periodic=periodic, valid=valid, ids=idk)
    fields = [f for f in (f1, f2) if f is not None]
    out.update(analyse(mask, np.where(region, h, 1.0), fields, ""))
    if masks is not None:
        for k, (m, f) in enumerate(zip(masks, (f1, f2)), 1):
            out.update(analyse(m, np.where(m, 0.0, 1.0), [f] if f is not None else [], f"_{k}", topos[k - 1]))
    if masks is not None or segments is not None:
        exact = segments is not None and len(segments) == 2 and all(sg is not None for sg in segments)
        for k, topo in enumerate(topos, 1):
            if topo is None:
                continue
            for key in ("endpoints", "t_junctions", "crossings", "junctions_other", "self_crossings",
                        "border_ends", "touches"):
                if key in topo:
                    out[f"{key}_{k}"] = topo[key]
        out["topology_exact"] = int(exact)

    labels, n_cells = closed_cells(mask, region, min_cell_px=min_cell_px)
    areas, diamond = _cell_stats(labels, n_cells, solidity_min=solidity_min, quad_min=quad_min, tri_max=tri_max)
    shared = shared_cell_areas(labels, n_cells, mask, max(1.0, float(out.get("width_px", 1.0))))
    shared_mm2 = _mean(shared) * mm * mm
    out.update({
        "cells_count": n_cells,
        "cells_per_mm2": 1.0 / shared_mm2 if shared_mm2 > 0 else math.nan,
        "cell_area_shared_mean_mm2": shared_mm2,
        "cell_area_mean_px": _mean(areas),
        "cell_area_median_px": _pct(areas, 50),
        "cell_area_p10_px": _pct(areas, 10),
        "cell_area_p90_px": _pct(areas, 90),
        "cell_area_mean_mm2": _mean(areas) * mm * mm,
        "cell_area_median_mm2": _pct(areas, 50) * mm * mm,
        "cell_area_p10_mm2": _pct(areas, 10) * mm * mm,
        "cell_area_p90_mm2": _pct(areas, 90) * mm * mm,
        "diamond_fraction": float(diamond.mean()) if n_cells else math.nan,
    })
    return out


def field_texel_images(tex: Any, prepared: Any = None) -> tuple[np.ndarray, np.ndarray]:
    """Both fields of ``tex`` interpolated at every texel centre: two (H, W, 2) float64 images."""
    from skinviz.wrinkles.furrows import interpolate_vertex_values, prepare_mesh

    prep = prepared if prepared is not None else prepare_mesh(tex)
    return interpolate_vertex_values(prep, tex.d1), interpolate_vertex_values(prep, tex.d2)


def relief_metrics(height: np.ndarray, normal: np.ndarray, flat_normal: np.ndarray, region: np.ndarray
                   ) -> dict[str, float]:
    """What noise and bump change, which the pattern metrics (on the noise-free furrows) do not:
    ``relief_std`` (standard deviation of the height with its noise, over ``region``) and
    ``normal_tilt_mean_deg`` / ``normal_tilt_p90_deg`` (angle between the normal map and the
    unperturbed normals ``flat_normal``: the wrinkles' strength in the shading, k_bump times the slopes).
    """
    region = np.asarray(region, dtype=bool)
    if not region.any():
        return {"relief_std": math.nan, "normal_tilt_mean_deg": math.nan, "normal_tilt_p90_deg": math.nan}
    h = np.asarray(height, dtype=np.float64)[region]
    n = np.asarray(normal, dtype=np.float64)[region]
    n0 = np.asarray(flat_normal, dtype=np.float64)[region]
    cos = np.einsum("ij,ij->i", n, n0) / np.maximum(np.linalg.norm(n, axis=1) * np.linalg.norm(n0, axis=1), 1e-300)
    tilt = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    return {"relief_std": float(h.std()), "normal_tilt_mean_deg": float(tilt.mean()),
            "normal_tilt_p90_deg": float(np.percentile(tilt, 90))}


def segment_capacity(width: int, height: int) -> int:
    """Segment records to ask the rasterizer for (``record_segments``) so that a pattern's are
    all kept: one per 8 texels (a dense 1024 pattern has about one per 70), at most 2**21."""
    return int(max(4096, min(int(width) * int(height) // 8, 1 << 21)))


def measure_furrows(tex: Any, res: Any, *, field_images: tuple[np.ndarray, np.ndarray] | None = None,
                    prepared: Any = None, **kwargs: Any) -> dict[str, float | int]:
    """:func:`pattern_metrics` of a generated pattern, with the rasterizer's per-field data.

    ``res`` is a :class:`~skinviz.wrinkles.furrows.FurrowResult` of ``rasterize_furrows(prep, params,
    keep_fields=True, record_segments=segment_capacity(W, H))``: its per-field images give the
    masks (``< 1``), its segment records (when complete) and centre-line ids the exact per-field
    topology. ``field_images`` are the fields interpolated over the texels (computed when not
    given, with ``prepared``, the texture's :class:`~skinviz.wrinkles.furrows.PreparedMesh`);
    other keyword arguments go to :func:`pattern_metrics`.
    """
    if field_images is None:
        field_images = field_texel_images(tex, prepared)
    fields = res.fields
    masks = tuple(f < 1.0 for f in fields) if fields[0] is not None and fields[1] is not None else None
    segs: list[np.ndarray | None] = [None, None]
    per_field = res.stats.get("fields", {})
    for k in (1, 2):
        sg = res.segments[k - 1]
        n = per_field.get(str(k), {}).get("segments")
        if sg is not None and n is not None and len(sg) >= n:  # complete records only
            segs[k - 1] = sg
    have_segs = any(sg is not None for sg in segs)
    return pattern_metrics(res.height0, field1=field_images[0], field2=field_images[1], masks=masks,
                           segments=tuple(segs) if have_segs else None,  # type: ignore[arg-type]
                           ids=res.ids if res.ids[0] is not None else None, periodic=bool(tex.periodic),
                           region=res.faceid >= 0, **kwargs)


class ImageError(SkinvizError, OSError):
    """A height image that cannot be measured (not a regular file, unreadable, too large)."""


#: Largest height image measured, in pixels: skinviz's largest grid (8192 x 8192).
MAX_IMAGE_PIXELS = 8192 * 8192


def read_height_image(path: str) -> np.ndarray:
    """(H, W) float64 in [0, 1] from an image file (first channel; OpenImageIO reads every format).

    The file must be a regular file (a FIFO, device or folder is refused unopened) and its header's
    size at most :data:`MAX_IMAGE_PIXELS`, checked before any pixel is read; only the first channel
    is read.
    """
    import OpenImageIO as oiio

    from skinviz.files import check_readable

    check_readable(path, what="height image", error=ImageError)
    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise ImageError(f"{path}: not a readable image ({oiio.geterror().strip() or 'unknown format'})")
    try:
        spec = inp.spec()
        w, h, d = spec.width, spec.height, max(1, spec.depth)
        if w <= 0 or h <= 0 or spec.nchannels <= 0:
            raise ImageError(f"{path}: the image header gives a size of {w}x{h} with {spec.nchannels} channels")
        if w * h * d > MAX_IMAGE_PIXELS:
            raise ImageError(f"{path}: {w}x{h} pixels is more than the {MAX_IMAGE_PIXELS} a height image may have"
                             " (8192 x 8192); scale it down")
        img = inp.read_image(0, 0, 0, 1, format="float")
    finally:
        inp.close()
    if img is None:
        raise ImageError(f"{path}: cannot read the image ({oiio.geterror().strip() or 'truncated or corrupt'})")
    img = np.asarray(img, dtype=np.float64)
    if img.ndim == 3:
        img = img[..., 0]
    return img
