"""The surface method's maps: trace on the mesh once, rasterise into the project's layout.

:class:`SurfaceGenerator` is the surface-method twin of
:class:`~skinviz.wrinkles.furrows.WrinkleGenerator` (the same ``generate`` / ``update`` / ``remake``
and the same :class:`~skinviz.wrinkles.furrows.WrinkleMaps`), so the pipeline, the app's worker,
sweeps and exports take either. What differs:

* The furrows are traced on the surface in millimetres (:func:`~skinviz.wrinkles.surface.trace_surface_furrows`)
  from the project's :class:`~skinviz.params.FurrowParams` (:meth:`SurfaceFurrowParams.from_furrows`).
  The trace is kept while the fields and the furrow parameters stay the same: a new resolution or
  layout only rasterises again, and a preview at a coarse raster shows the very furrows of the final
  image.
* Bump: the height's relief is in millimetres, so ``k_bump`` multiplies true slopes. One unit of
  height is ``THESIS_TEXEL_MM`` of relief in ``units='px'`` (the thesis's look at 512 on the hand)
  and ``relief_um`` in ``units='mm'``; the slope per texel is that over the texel's size, so the
  normal map looks the same at every resolution.
* For the pattern metrics (``keep_fields`` / ``record_segments``) the per-field heights are the
  furrows of one field rasterised alone, and the segment records are the traced polylines mapped
  into the layout's texel coordinates, in the thesis rasterizer's row format; any positive
  ``record_segments`` records all of them (their number does not grow with the texel count).
"""
from __future__ import annotations

import os
import time

import numpy as np

from skinviz.blas import blas_limited
from skinviz.geometry.fields import DirectionFields
from skinviz.geometry.texture import TextureMesh
from skinviz.params import FurrowParams
from skinviz.wrinkles.bounds import CancelToken, GenerateCancelled, check_memory
from skinviz.wrinkles.furrows import (
    FurrowResult,
    WrinkleGenerator,
    WrinkleMaps,
    apply_noise,
    keep_precompute,
    min_and_noise,
    precompute,
)
from skinviz.wrinkles.prepared import PreparedMesh, default_threads, prepare_mesh
from skinviz.wrinkles.surface import (
    THESIS_TEXEL_MM,
    LayoutRaster,
    SurfaceFurrowParams,
    SurfaceFurrows,
    SurfaceMesh,
    layout_raster,
    rasterize_surface_furrows,
    trace_and_rasterize,
    trace_surface_furrows,
)

__all__ = ["SurfaceGenerator", "surface_bump", "segment_records", "field_subset", "join_fields"]

#: The thesis rasterizer's end codes (segments' last column) for the surface tracer's
#: (0 N_limit, 1 another furrow, 2 border, 3 no direction) -> (3 N_limit, 1 furrow, 2 border, 3).
_END_CODES = np.array([3, 1, 2, 3], dtype=np.float64)
#: Segments longer in the layout than this many times their length on the surface (plus two texels)
#: are across a cut.
MAX_SEGMENT_STRETCH = 8.0


def surface_bump(params: FurrowParams, texel_size: float) -> float:
    """``k_bump`` as the normal map's factor on per-texel height steps: relief per unit of height
    (``THESIS_TEXEL_MM``, or ``relief_um`` in ``units='mm'``) over the texel's size in mm."""
    relief_mm = params.relief_um / 1000.0 if params.units == "mm" else THESIS_TEXEL_MM
    return float(params.bump) * relief_mm / float(texel_size)


def field_subset(fur: SurfaceFurrows, k: int) -> SurfaceFurrows:
    """The furrows of field ``k`` (1 or 2) alone, as their own :class:`SurfaceFurrows`."""
    import dataclasses

    sel = np.flatnonzero(fur.field == k)
    lo, hi = fur.start[sel], fur.start[sel + 1]
    counts = hi - lo
    idx = np.repeat(lo - np.concatenate([[0], np.cumsum(counts)[:-1]]), counts) + np.arange(int(counts.sum()))
    start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return dataclasses.replace(
        fur, field=fur.field[sel], start=start, ends=fur.ends[sel], seed_point=fur.seed_point[sel],
        face=np.ascontiguousarray(fur.face[idx]), bary=np.ascontiguousarray(fur.bary[idx]),
        pos=np.ascontiguousarray(fur.pos[idx]), width=np.ascontiguousarray(fur.width[idx]),
        depth=np.ascontiguousarray(fur.depth[idx]), stats={str(k): fur.stats.get(str(k), {})})


def join_fields(a: SurfaceFurrows, b: SurfaceFurrows) -> SurfaceFurrows:
    """The furrows of ``a`` then ``b`` as one :class:`SurfaceFurrows` (the inverse of
    :func:`field_subset` for the two fields)."""
    import dataclasses

    cat = {k: np.ascontiguousarray(np.concatenate([getattr(a, k), getattr(b, k)]))
           for k in ("field", "ends", "seed_point", "face", "bary", "pos", "width", "depth")}
    cat["start"] = np.concatenate([a.start[:-1], b.start + a.start[-1]]).astype(np.int64)
    return dataclasses.replace(a, stats={**a.stats, **b.stats}, **cat)


def segment_records(fur: SurfaceFurrows, tex: TextureMesh, k: int, capacity: int,
                    layout: LayoutRaster | None = None) -> np.ndarray:
    """Field ``k``'s traced polylines as the thesis rasterizer's segment rows ``(Ps, Pt, Qs, Qt, +-id,
    end)`` in ``tex``'s texel coordinates: each half drawn from the seed outwards, ``+id`` along F,
    ``-id`` along -F, ``end`` on its last segment (at most ``capacity`` rows).

    With ``layout``, only the segments seen in the image are kept: both ends on the surface point
    that their texel shows (within 1.5 texel footprints), not hidden under another part of the mesh
    where the layout overlaps itself (the palm under the back of the hand in a planar projection).
    """
    sub = field_subset(fur, k)
    face_of = np.full(int(fur.surface.F.shape[0]), -1, dtype=np.int64)
    face_of[np.asarray(tex.face_map, dtype=np.int64)] = np.arange(tex.face_map.shape[0])
    tf = face_of[sub.face]
    ok = tf >= 0
    corners = tex.uv[tex.faces[np.where(ok, tf, 0)]]                    # (P, 3, 2)
    st = np.einsum("pk,pkc->pc", sub.bary, corners)
    st[~ok] = np.nan
    if layout is not None:
        H, W = layout.shape
        col = np.floor(np.mod(st[:, 0], W) if tex.periodic else st[:, 0])
        row = np.floor(H - st[:, 1])
        inb = ok & (col >= 0) & (col < W) & (row >= 0) & (row < H)
        r_, c_ = row[inb].astype(np.int64), col[inb].astype(np.int64)
        seen = np.zeros(st.shape[0], dtype=bool)
        lf = layout.face[r_, c_]
        F, V = fur.surface.F, fur.surface.V
        bary = layout.bary[r_, c_].astype(np.float64)
        there = np.einsum("pk,pkc->pc", bary, V[F[np.maximum(lf, 0)]])
        near = np.linalg.norm(there - sub.pos[inb], axis=1) <= 1.5 * layout.footprint[r_, c_] + 1e-9
        seen[np.flatnonzero(inb)] = (lf >= 0) & near
        st[~seen] = np.nan
    seg3 = np.linalg.norm(np.diff(sub.pos, axis=0), axis=1)   # each point to the next, mm (on the surface)
    rows, lens = [], []
    for j in range(sub.n_furrows):
        a, b, s = int(sub.start[j]), int(sub.start[j + 1]), int(sub.start[j] + sub.seed_point[j])
        fid = j + 1
        for sign, idx, end in ((1, np.arange(s, b), sub.ends[j, 1]), (-1, np.arange(s, a - 1, -1), sub.ends[j, 0])):
            if idx.size < 2:
                continue
            seg = np.empty((idx.size - 1, 6))
            seg[:, 0:2], seg[:, 2:4] = st[idx[:-1]], st[idx[1:]]
            seg[:, 4] = sign * fid
            seg[:, 5] = 0.0
            seg[-1, 5] = _END_CODES[int(end)] if 0 <= int(end) < 4 else 3.0
            rows.append(seg)
            lens.append(seg3[np.minimum(idx[:-1], idx[1:])])
    out = np.concatenate(rows) if rows else np.empty((0, 6))
    if tex.periodic:  # Q in the period of P (the two faces may lie on either side of the seam)
        out[:, 2] += np.round((out[:, 0] - out[:, 2]) / tex.width) * tex.width
    # a segment whose ends lie in two charts (a layout's cut) is no segment in texture space: it is
    # far longer there than on the surface (a chart's own distortion stays well below the stretch)
    seg_mm = np.hypot(out[:, 2] - out[:, 0], out[:, 3] - out[:, 1]) * tex.texel_size
    len_mm = np.concatenate(lens) if lens else np.empty(0)
    keep = np.isfinite(out[:, :4]).all(axis=1) & (seg_mm <= MAX_SEGMENT_STRETCH * len_mm + 2.0 * tex.texel_size)
    return out[keep][:capacity]


class SurfaceGenerator(WrinkleGenerator):
    """Generate / remake with the surface method for one mesh, its fields and a layout (a
    :class:`~skinviz.wrinkles.furrows.WrinkleGenerator` whose generate traces on the surface; its
    remake, update and normal maps are the base class's, with k_bump as a slope factor).

    Parameters
    ----------
    surface : SurfaceMesh
        The mesh's C precompute (:func:`~skinviz.wrinkles.surface.prepare_surface`).
    tex : TextureMesh
        The layout the maps are drawn in.
    fields : DirectionFields
        Both fields at every vertex of the mesh (in mm units: the mesh's own).
    reuse_buffers, threads
        As :class:`~skinviz.wrinkles.furrows.WrinkleGenerator`'s.
    trace_cache : dict, optional
        The per-field traces, shared with other generators of the same mesh (any layout).
    """

    @blas_limited
    def __init__(self, surface: SurfaceMesh, tex: TextureMesh, fields: DirectionFields, *,
                 reuse_buffers: bool = True, threads: int | None = None, trace_cache: dict | None = None) -> None:
        self.surface = surface
        self.reuse_buffers = reuse_buffers
        self._bufs: dict = {}
        self._threads = threads
        self.maps: WrinkleMaps | None = None
        self._trace: tuple[DirectionFields, SurfaceFurrowParams, SurfaceFurrows] | None = None
        # field -> (its vectors, parameters, records); shareable between generators of one mesh
        self._per_field: dict[int, tuple[np.ndarray, SurfaceFurrowParams, SurfaceFurrows]] = (
            {} if trace_cache is None else trace_cache)
        self._rasters: dict[int, tuple[SurfaceFurrows, LayoutRaster, np.ndarray]] = {}
        self._inside: tuple[LayoutRaster, int] | None = None   # a layout and its count of texels on the mesh
        self._set_tex(tex)
        self.fields = fields

    def _set_tex(self, tex: TextureMesh, prep: PreparedMesh | None = None) -> None:
        self.tex = tex
        self._prep = prepare_mesh(tex) if prep is None else prep
        self._layout: LayoutRaster | None = None
        self.threads = default_threads(tex.width, tex.height) if self._threads is None else int(self._threads)
        # the trace's and the rasteriser's work does not shrink with the texels: two threads on any grid
        self.surface_threads = min(2, os.cpu_count() or 1) if self._threads is None else int(self._threads)

    def layout(self, cancel: CancelToken | None = None) -> LayoutRaster:
        """Where each texel lies on the surface (built once per layout; ``cancel`` stops the build)."""
        if self._layout is None:
            self._layout = layout_raster(self.tex, self._prep, cancel=cancel)
        return self._layout

    def retarget(self, tex: TextureMesh, fields: DirectionFields | None = None) -> bool:
        """Switch to ``tex`` (and ``fields``); the trace is kept while fields and parameters are the
        same, the layout raster while the texel geometry is. Returns whether the raster was kept."""
        layout = self._layout
        new, same = keep_precompute(prepare_mesh(tex), self._prep)  # face ids, normals, gutters kept
        self._set_tex(tex, new)
        if same:
            self._layout = layout
        if fields is not None:
            self.fields = fields
        self.maps = None
        return same

    @blas_limited
    def trace(self, params: FurrowParams, cancel: CancelToken | None = None,
              layout: LayoutRaster | None = None) -> SurfaceFurrows:
        """The furrows on the surface for ``params``: kept while the fields and parameters stay the
        same, and per field, so that an edit of one field's vectors traces that field only (each
        field's records depend on its own vectors and seed alone: the same records as a joint trace).

        With ``layout`` and two threads, a field traced alone (an edit) is drawn into it on the second
        thread while it is traced (:func:`~skinviz.wrinkles.surface.trace_and_rasterize`) and its
        raster kept for ``generate``. (Two fields are traced in parallel, then drawn on both threads:
        tracing and drawing each field on a thread of its own was measured no faster at 1024 and 10-15 %
        slower at 2048 and 4096, where the drawing is the longer part.)
        """
        sp = SurfaceFurrowParams.from_furrows(params)
        hit = self._trace
        if hit is not None and hit[0] is self.fields and hit[1] == sp:
            return hit[2]
        per = self._traced_fields(params, cancel, layout)
        fur = join_fields(per[1], per[2])
        self._trace = (self.fields, sp, fur)
        return fur

    def _traced_fields(self, params: FurrowParams, cancel: CancelToken | None = None,
                       layout: LayoutRaster | None = None) -> dict[int, SurfaceFurrows]:
        """Each field's records for ``params`` (what :meth:`trace` joins; traced as it says)."""
        sp = SurfaceFurrowParams.from_furrows(params)
        per = self._per_field
        d = (np.asarray(self.fields.d1), np.asarray(self.fields.d2))
        need = tuple(k for k in (1, 2) if not (k in per and per[k][1] == sp and np.array_equal(per[k][0], d[k - 1])))
        if len(need) == 1 and layout is not None and self.surface_threads >= 2:
            k = need[0]
            rec, h = trace_and_rasterize(self.surface, self.fields, sp, k, layout, cancel=cancel,
                                         out=self._stale_raster(k, layout))
            per[k] = (d[k - 1].copy(), sp, rec)
            self._rasters[k] = (rec, layout, h)
        elif need:
            new = trace_surface_furrows(self.surface, self.fields, sp, which=need, cancel=cancel,
                                        threads=min(2, self.surface_threads))
            for k in need:
                per[k] = (d[k - 1].copy(), sp, field_subset(new, k) if len(need) > 1 else new)
        return {1: per[1][2], 2: per[2][2]}

    @blas_limited
    def generate(self, params: FurrowParams, *, fields: tuple[int, ...] = (1, 2), keep_fields: bool = False,
                 record_segments: int = 0, cancel: CancelToken | None = None) -> WrinkleMaps:
        """Trace (or reuse the trace), rasterise, noise (step 9) and normal maps."""
        prep = self._prep
        H, W = prep.height, prep.width
        check_memory(W, H, normal_maps=2)
        t0 = time.perf_counter()
        precompute(prep, cancel)   # face ids, base normals, gutters (stopped by a cancel)
        lay = self.layout(cancel)
        faceid = prep.faceid()
        if cancel is not None and cancel.cancelled:   # cancelled while the layout was built: stop here
            raise GenerateCancelled("the generate was cancelled; nothing was written")
        t1 = time.perf_counter()
        both = tuple(sorted(fields)) == (1, 2)
        if both:   # an edited field drawn as traced; both fields' records joined only where asked for
            recs = self._traced_fields(params, cancel, layout=lay)
            fur = self.trace(params, cancel) if keep_fields or record_segments else None
        else:
            fur = self.trace(params, cancel)
            fur = field_subset(fur, fields[0]) if len(fields) == 1 else fur
            recs = {fields[0]: fur} if len(fields) == 1 else {k: field_subset(fur, k) for k in (1, 2)}
        t2 = time.perf_counter()
        prev = self.maps.height0 if self.maps is not None else None
        name = "h0b" if prev is not None and prev is self._bufs.get("h0a") else "h0a"
        below = None   # texels of h0 below 1, when counted on the way
        if both:  # each field's raster kept: an edit of one field draws that one
            h1, h2 = (self._field_raster(k, lay, cancel) for k in (1, 2))
            t3 = time.perf_counter()
            if cancel is not None and cancel.cancelled:
                raise GenerateCancelled("the generate was cancelled; nothing was written")
            # the joint raster (their minimum, bit for bit) and its noise, in one pass
            h0, h, below = min_and_noise(h1, h2, params.noise, params.seed, faceid, out0=self._buf(name, (H, W)),
                                         out=self._buf("h", (H, W)), threads=self.threads)
        else:
            h0 = rasterize_surface_furrows(fur, lay, threads=self.surface_threads, cancel=cancel,
                                           out=self._buf(name, (H, W)))
            t3 = time.perf_counter()
            if cancel is not None and cancel.cancelled:
                raise GenerateCancelled("the generate was cancelled; nothing was written")
            h = apply_noise(h0, params.noise, params.seed, faceid, out=self._buf("h", (H, W)), threads=self.threads)
        t4 = time.perf_counter()
        nw = self._normals(h, params, cancel)
        t5 = time.perf_counter()
        if self._inside is None or self._inside[0] is not lay:   # (per layout: 16M texels to count at 4096)
            self._inside = (lay, int(np.count_nonzero(lay.face >= 0)))
        n_inside = self._inside[1]
        per_field = {str(f): {"furrows": int(np.sum(recs[f].field == f)),
                              "segments": int(np.sum(np.diff(recs[f].start)[recs[f].field == f] - 1).clip(0)),
                              **recs[f].stats.get(str(f), {})} for f in sorted(set(fields))}
        stats = {
            "method": "surface",
            "fields": per_field,
            "furrows": int(sum(v["furrows"] for v in per_field.values())),
            "segments": int(sum(v["segments"] for v in per_field.values())),
            "mesh_texels": n_inside,
            # (the height is 1 outside the mesh: the texels below 1 are inside)
            "coverage": float((np.count_nonzero(h0 < 1.0) if below is None else below) / n_inside) if n_inside else 0.0,
        }
        timings = {"layout": t1 - t0, "trace": t2 - t1, "furrows": t3 - t2, "noise": t4 - t3, "normal_map": t5 - t4,
                   "generate": t5 - t0}
        stats["timings"] = timings
        res = None
        if keep_fields or record_segments:
            res = self._field_result(fur, h0, faceid, params, stats, keep_fields, record_segments, cancel)
        self.maps = WrinkleMaps(h, h0, nw, self._tangent_maker(h, params), faceid, stats, params, timings, res)
        return self.maps

    def _field_raster(self, k: int, lay: LayoutRaster, cancel: CancelToken | None) -> np.ndarray:
        """Field ``k``'s height alone in ``lay``, kept while its records and the layout are the same."""
        rec = self._per_field[k][2]
        hit = self._rasters.get(k)
        if hit is not None and hit[0] is rec and hit[1] is lay:
            return hit[2]
        h = rasterize_surface_furrows(rec, lay, threads=self.surface_threads, cancel=cancel,
                                      out=self._stale_raster(k, lay))
        self._rasters[k] = (rec, lay, h)
        return h

    def _stale_raster(self, k: int, lay: LayoutRaster) -> np.ndarray | None:
        """Field ``k``'s kept raster, to be drawn over (it is about to be replaced), when it has
        ``lay``'s shape: a new 64 MB buffer at 4096 costs about 20 ms of page faults."""
        hit = self._rasters.pop(k, None)
        return hit[2] if hit is not None and hit[2].shape == lay.shape else None

    def _field_result(self, fur, h0, faceid, params, stats, keep_fields, record_segments, cancel) -> FurrowResult:
        per = [None, None]
        segs = [None, None]
        for f in (1, 2):
            if not np.any(fur.field == f):
                continue
            sub = field_subset(fur, f)
            if keep_fields:
                hit = self._rasters.get(f)
                per[f - 1] = hit[2].copy() if hit is not None and hit[1] is self.layout() and hit[0] is \
                    self._per_field.get(f, (None, None, None))[2] else \
                    rasterize_surface_furrows(sub, self.layout(), threads=self.surface_threads, cancel=cancel)
            if record_segments:  # all of them: their number does not grow with the texels
                segs[f - 1] = segment_records(fur, self.tex, f, stats["fields"][str(f)]["segments"], self.layout())
        # the records are complete (never cut by a capacity): say so by their own count
        rec_stats = {**stats, "fields": {f: {**v, "segments": len(segs[int(f) - 1]) if segs[int(f) - 1] is not None
                                              else v["segments"]} for f, v in stats["fields"].items()}}
        none2 = (None, None)
        return FurrowResult(h0, faceid, tuple(per), none2, none2, none2, tuple(segs), rec_stats)  # type: ignore[arg-type]

    def _bump(self, params: FurrowParams) -> float:
        return surface_bump(params, self.tex.texel_size)
