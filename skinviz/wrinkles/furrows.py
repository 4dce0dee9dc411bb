"""The wrinkle height field of thesis sec. 3.3: public API over the C furrow rasterizer.

A little over 500 lines because the rasterizer's parameter record, its validation, the call and
the generate / remake cycle of :class:`WrinkleGenerator` are one unit (bounds and cancelling are in
:mod:`skinviz.wrinkles.bounds`, the prepared mesh in :mod:`skinviz.wrinkles.prepared`).

Three layers (see DESIGN.md): the C core (``skinviz/wrinkles/_furrows/furrows.c``) knows nothing of Python;
the shim (``module.c``) checks buffers and releases the GIL; this module validates the
:class:`~skinviz.geometry.texture.TextureMesh`, converts its arrays once, allocates every buffer (so the
memory guard can count them), and raises errors that quote bad shapes.

Reading of the thesis (see ALGORITHM-NOTES.md): the image starts at 1 (skin surface); a furrow is
drawn at height ``1 - f_depth`` by taking the minimum; B is marked within ``f_density / 2`` of each
segment's centre line (and on the pixels the centre line passes through, as an OpenGL line always
covers at least those); a moving furrow stops at the first pixel whose centre line belongs to
another furrow of the same field, or at the mesh border; both halves of a furrow (along F and -F
from the seed) share one id, so neither stops on the other. Fields are drawn separately, into two
images with their own B, merged by the minimum (step 8); noise (step 9) only deepens and the result
is clamped to [0, 1], as a colour buffer is. Nothing is drawn outside the mesh's projection (pixels
whose centre no triangle contains).

Determinism: every random choice comes from splitmix64 streams seeded from ``params.seed`` and the
field number (field 1 and field 2 have independent streams), so equal inputs give bit-identical
outputs. The noise is a counter-based hash of (seed, pixel), so changing ``noise`` only rescales it.
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from skinviz.blas import blas_limited
from skinviz.geometry.texture import TextureMesh
from skinviz.params import ANGLE_DISTRIBUTIONS, PROFILES, SEED_ORDERS, FurrowParams, ParameterError
from skinviz.wrinkles import _furrows
from skinviz.wrinkles.bounds import (  # noqa: F401  (public here too)
    CancelToken,
    GenerateCancelled,
    MemoryLimitError,
    _seed_cap,
    check_memory,
    estimate_bytes,
    run_cancellable,
)
from skinviz.wrinkles.normalmap import normal_maps
from skinviz.wrinkles.prepared import (  # noqa: F401  (public here too)
    MAX_SIDE,
    THREADS_MIN_TEXELS,
    PreparedMesh,
    _as,
    default_threads,
    fill_gutters,
    interpolate_vertex_values,
    prepare_mesh,
    same_texels,
)

#: The C core's enum value of each name is its index in the parameter's choices
#: (``SKV_ANGLE_*``, ``SKV_ORDER_*``, ``SKV_PROFILE_*`` in furrows.h; a test checks they agree).
_ANGLE = {name: i for i, name in enumerate(ANGLE_DISTRIBUTIONS)}
_ORDER = {name: i for i, name in enumerate(SEED_ORDERS)}
_PROFILE = {name: i for i, name in enumerate(PROFILES)}

#: One ``skv_params`` record (furrows.h) as NumPy lays it out: the C struct's doubles, then its
#: int32s, aligned as a C compiler aligns them (a test checks the offsets against ``offsetof``).
PARAMS_DTYPE = np.dtype([(n, np.float64) for n in (
    "angle0", "angle1", "length0", "length1", "density0", "density1", "width0", "width1",
    "depth0", "depth1", "depth2", "limit0", "limit1", "len_scale", "width_scale", "depth_scale", "min_width")]
    + [(n, np.int32) for n in ("angle_dist", "order", "profile", "compensate", "centroids", "pixels",
                                "max_segments")], align=True)

#: Parameters that a remake (noise and normal map only) may change without a generate.
REMAKE_PARAMS = frozenset({"noise", "bump"})


# ----------------------------------------------------------------------------- parameters ---

def core_params(params: FurrowParams, texel_size: float = 1.0) -> np.ndarray:
    """The C core's ``skv_params`` record (functions 5.1-5.6 with unit conversion folded in):
    a 0-d array of :data:`PARAMS_DTYPE`."""
    p = params
    w0, w1 = p.width0, p.width1
    if p.units == "px":
        len_scale = width_scale = p.scale
        depth_scale = 1.0
    else:
        if not (texel_size > 0 and np.isfinite(texel_size)):
            raise ParameterError(f"units='mm' needs a positive texel_size; the texture has {texel_size!r}")
        px_per_mm = 1.0 / texel_size
        ref = p.density0 + p.density1
        len_scale = width_scale = p.scale * p.spacing_mm * px_per_mm / ref
        if p.width_mm > 0:
            wref = p.width0 + p.width1
            if wref <= 0:
                raise ParameterError(f"FurrowParams.width0 + width1 = {wref!r} must be > 0 to set width_mm")
            r = p.width_mm * px_per_mm * p.scale / (width_scale * wref)
            w0, w1 = w0 * r, w1 * r
        dref = p.depth0 + p.depth1 + p.depth2
        if dref <= 0:
            raise ParameterError(f"FurrowParams.depth0 + depth1 + depth2 = {dref!r} must be > 0 in units='mm'")
        depth_scale = (p.depth_um / p.relief_um) / dref
    _check_work(p, len_scale, width_scale, w0, w1)
    rec = np.zeros((), dtype=PARAMS_DTYPE)
    for name in ("angle0", "angle1", "length0", "length1", "density0", "density1", "depth0", "depth1", "depth2",
                 "limit0", "limit1", "min_width", "max_segments"):
        rec[name] = getattr(p, name)
    rec["width0"], rec["width1"] = w0, w1
    rec["len_scale"], rec["width_scale"], rec["depth_scale"] = len_scale, width_scale, depth_scale
    rec["angle_dist"], rec["order"], rec["profile"] = _ANGLE[p.angle_dist], _ORDER[p.order], _PROFILE[p.profile]
    rec["compensate"], rec["centroids"], rec["pixels"] = int(p.compensate), int(p.centroids), int(p.pixels)
    return rec


#: Work limits (texels): a step must advance at least MIN_STEP unless N_limit ends every furrow
#: within FEW_STEPS steps, and a furrow may be at most MAX_WIDTH_RATIO times wider than the
#: exclusion width f_density (at least one texel). Beyond them a generate with in-range
#: parameters runs for minutes to hours (zero-length steps: every texel seeds a furrow of N_limit
#: steps; a width far above the density: every furrow paints a huge area).
MIN_STEP = 0.5
FEW_STEPS = 8
MAX_WIDTH_RATIO = 16.0


def _check_work(p: FurrowParams, len_scale: float, width_scale: float, w0: float, w1: float) -> None:
    """Refuse parameters whose work would explode, naming the limit (functions are linear in |d|,
    so their extremes over |d| in [0, 2] are at the ends)."""
    for x in (0.0, 2.0):
        length = len_scale * (p.length0 + p.length1 * x)
        steps = min(p.max_segments, max(0.0, math.floor(p.limit0 + p.limit1 * x)) + 1)
        if length < MIN_STEP and steps > FEW_STEPS:
            raise ParameterError(
                f"f_length(|d| = {x:g}) = {length:.3g} texels with up to {steps:.0f} steps per furrow (N_limit): a"
                f" step must advance at least {MIN_STEP} texel (or N_limit allow at most {FEW_STEPS} steps), else"
                " the generate runs for minutes; raise length0/length1 (or scale), or lower limit0/limit1")
        width = max(p.min_width, width_scale * (w0 + w1 * x))
        density = max(1.0, width_scale * (p.density0 + p.density1 * x))
        if width > MAX_WIDTH_RATIO * density:
            raise ParameterError(
                f"f_width(|d| = {x:g}) = {width:.3g} texels is more than {MAX_WIDTH_RATIO:g} times the exclusion"
                f" width f_density = {density:.3g}: every furrow would paint over the next ones and the generate"
                " would run for minutes; lower width0/width1 (min_width) or raise density0/density1")


_MASK64 = (1 << 64) - 1


def field_seed(seed: int, field_index: int) -> int:
    """Seed of field ``field_index`` (1 or 2)'s random stream (the core hashes it further)."""
    return (int(seed) * 0x9E3779B97F4A7C15 + field_index * 0xBF58476D1CE4E5B9) & _MASK64


def noise_seed(seed: int) -> int:
    """Seed of the step-9 noise."""
    return (int(seed) * 0x94D049BB133111EB + 0x2545F4914F6CDD1D) & _MASK64


# ----------------------------------------------------------------------------- results ------

@dataclass(frozen=True, eq=False)
class FurrowResult:
    """Output of :func:`rasterize_furrows`.

    Attributes
    ----------
    height0 : (H, W) float32
        Noise-free height field (step 8), 1 = skin surface, lower = furrow.
    faceid : (H, W) int32
        Painter's-order face containing each texel centre, -1 outside the mesh's projection.
    fields : tuple of 2 (H, W) float32 or None
        The per-field images (steps 4 and 8's operands) when ``keep_fields``.
    ids : tuple of 2 (H, W) int32 or None
        Per-field furrow id of the centre line through each pixel (0: none), when ``keep_fields``.
    marks : tuple of 2 (H, W) bool or None
        Per-field buffer B at the end, when ``keep_fields``.
    seeds : tuple of 2 (k, 2) float64 or None
        Per-field seed point (s, t) of furrow id k+1, when ``record_seeds``.
    segments : tuple of 2 (k, 6) float64 or None
        Per-field segments in drawing order, rows ``(Ps, Pt, Qs, Qt, +-id, end)``: ``+id`` for the
        half along F, ``-id`` along -F; ``end`` 0 continues, 1 ended on another furrow, 2 on the
        border, 3 by N_limit. At most ``record_segments`` rows.
    stats : dict
        Per-field counters (furrows, segments, how halves ended), furrow count, coverage (fraction
        of mesh texels lowered by a furrow) and timings in seconds.
    """

    height0: np.ndarray
    faceid: np.ndarray
    fields: tuple[np.ndarray | None, np.ndarray | None]
    ids: tuple[np.ndarray | None, np.ndarray | None]
    marks: tuple[np.ndarray | None, np.ndarray | None]
    seeds: tuple[np.ndarray | None, np.ndarray | None]
    segments: tuple[np.ndarray | None, np.ndarray | None]
    stats: dict


def face_id_image(tex: TextureMesh | PreparedMesh) -> np.ndarray:
    """(H, W) int32 painter's-order face id of each texel centre (-1: outside every triangle)."""
    prep = tex if isinstance(tex, PreparedMesh) else prepare_mesh(tex)
    return prep.faceid().copy()


def rasterize_furrows(
    tex: TextureMesh | PreparedMesh,
    params: FurrowParams,
    *,
    fields: tuple[int, ...] = (1, 2),
    keep_fields: bool = False,
    record_seeds: bool = False,
    record_segments: int = 0,
    faceid: np.ndarray | None = None,
    out: np.ndarray | None = None,
    work: dict | None = None,
    threads: int | None = None,
    cancel: CancelToken | None = None,
) -> FurrowResult:
    """Generate the noise-free wrinkle height field (thesis sec. 3.3, steps 1-8).

    Parameters
    ----------
    tex : TextureMesh
        The projected mesh and fields (texel units); see :mod:`skinviz.geometry.texture`.
    params : FurrowParams
        Functions 5.1-5.6 and their options.
    fields : tuple of int
        Which fields to draw (1, 2 or both).
    keep_fields, record_seeds : bool
        Also return the per-field images, id images and B buffers / the seed of every furrow.
    record_segments : int
        Also return up to this many segments per field (for tests and figures).
    out : (H, W) float32, optional
        Where to write the height field (else a new array).
    work : dict, optional
        Scratch buffers kept between calls (filled on first use): fresh large arrays cost page
        faults on every call, which at 4096 texels is a good part of a generate.
    threads : int, optional
        1 or 2 (default :func:`default_threads`): with 2 the fields are drawn in parallel, on
        separate buffers; the result is the same bit for bit.
    faceid : (H, W) int32, optional
        A face-id image to use instead of the mesh's own (the default, computed once per prepared
        mesh and cached with the point-location grid).
    cancel : CancelToken, optional
        Stops the rasterizer (raising :class:`GenerateCancelled`) when set from another thread;
        Ctrl-C on the main thread does the same.

    Returns
    -------
    FurrowResult
    """
    if not isinstance(params, FurrowParams):
        raise TypeError(f"params must be a FurrowParams, got {type(params).__name__}")
    bad = [f for f in fields if f not in (1, 2)]
    if bad or not fields:
        raise ValueError(f"fields = {fields!r}; expected a non-empty subset of (1, 2)")
    prep = tex if isinstance(tex, PreparedMesh) else prepare_mesh(tex)
    H, W = prep.height, prep.width
    check_memory(W, H, normal_maps=0, keep_fields=keep_fields, record_seeds=record_seeds)
    record_segments = int(record_segments)
    if record_segments < 0:
        raise ValueError(f"record_segments = {record_segments}; expected >= 0")
    cp = core_params(params, prep.texel_size)
    t0 = time.perf_counter()
    compute = False
    if faceid is None:
        fid = prep.faceid()
    else:
        fid = np.ascontiguousarray(faceid, dtype=np.int32)
        if fid.shape != (H, W):
            raise ValueError(f"faceid has shape {fid.shape}; expected {(H, W)}")
    if out is not None:
        if out.shape != (H, W) or out.dtype != np.float32 or not out.flags.c_contiguous or not out.flags.writeable:
            raise ValueError(f"out has shape {out.shape} and dtype {out.dtype}; expected writable {(H, W)} float32")
        h0 = out
    else:
        h0 = np.empty((H, W), dtype=np.float32)
    order = sorted(set(fields))
    work = {} if work is None else work

    def scratch_buf(name: str, dtype) -> np.ndarray:
        a = work.get(name)
        if a is None or a.shape != (H, W) or a.dtype != dtype:
            a = work[name] = np.empty((H, W), dtype=dtype)
        return a

    kept_f: list[np.ndarray | None] = [None, None]
    kept_i: list[np.ndarray | None] = [None, None]
    kept_b: list[np.ndarray | None] = [None, None]
    kept_s: list[np.ndarray | None] = [None, None]
    kept_g: list[np.ndarray | None] = [None, None]
    nthreads = default_threads(W, H) if threads is None else int(threads)
    if nthreads not in (1, 2):
        raise ValueError(f"threads = {threads!r}; expected 1 or 2")
    if not keep_fields:
        ids = scratch_buf("ids", np.int32)
        mark = scratch_buf("mark", np.uint8)
        # one thread: the second field is min-drawn straight into h0 (img None), the same h0 as
        # drawing it into its own image and merging, without that image's fill and merge passes
        scratch = scratch_buf("img", np.float32) if len(order) > 1 and nthreads > 1 else None
        if nthreads > 1 and len(order) > 1:
            ids2, mark2 = scratch_buf("ids2", np.int32), scratch_buf("mark2", np.uint8)
    args = []
    for n_, k in enumerate(order):
        if keep_fields:
            img = np.empty((H, W), dtype=np.float32)
            fids = np.empty((H, W), dtype=np.int32)
            fmark = np.empty((H, W), dtype=np.uint8)
            kept_f[k - 1], kept_i[k - 1], kept_b[k - 1] = img, fids, fmark
        else:
            img = h0 if n_ == 0 else scratch
            fids, fmark = (ids2, mark2) if (n_ == 1 and nthreads > 1) else (ids, mark)
        seeds = np.full((_seed_cap(H * W), 2), np.nan) if record_seeds else None
        segs = np.full((record_segments, 6), np.nan) if record_segments else None
        kept_s[k - 1] = seeds
        kept_g[k - 1] = segs
        args.append((
            prep.d[k - 1], prep.m[k - 1] if params.compensate else None,
            prep.face_scale if params.compensate else None, field_seed(params.seed, k), img, fids, fmark, seeds, segs,
        ))
    token = cancel if cancel is not None else CancelToken()
    loc = prep.locator()
    st_list = run_cancellable(lambda: _furrows.rasterize(loc, fid, compute, cp, h0, tuple(args), nthreads,
                                                          token.flag), token)
    covered, n_inside = st_list[0].pop("covered"), st_list[0].pop("inside")
    for st in st_list[1:]:
        st.pop("covered"), st.pop("inside")
    per_field = {k: st for k, st in zip(order, st_list)}
    for k in order:
        if kept_b[k - 1] is not None:
            kept_b[k - 1] = kept_b[k - 1].view(bool)
        if kept_s[k - 1] is not None:
            kept_s[k - 1] = kept_s[k - 1][: min(per_field[k]["furrows"], len(kept_s[k - 1]))]
        if kept_g[k - 1] is not None:
            kept_g[k - 1] = kept_g[k - 1][: min(per_field[k]["segments"], len(kept_g[k - 1]))]
    t2 = time.perf_counter()
    stats = {
        "fields": {str(k): v for k, v in per_field.items()},
        "furrows": int(sum(v["furrows"] for v in per_field.values())),
        "segments": int(sum(v["segments"] for v in per_field.values())),
        "mesh_texels": n_inside,
        "coverage": covered / n_inside if n_inside else 0.0,
        "timings": {"furrows": t2 - t0},
    }
    return FurrowResult(h0, fid, tuple(kept_f), tuple(kept_i), tuple(kept_b), tuple(kept_s), tuple(kept_g),  # type: ignore[arg-type]
                        stats)


def apply_noise(h0: np.ndarray, noise: float, seed: int, faceid: np.ndarray | None = None, *,
                out: np.ndarray | None = None, threads: int | None = None) -> np.ndarray:
    """Step 9: ``h = clamp(h0 - r k_noise, 0, 1)`` with ``r`` uniform in [0, 1) per texel.

    ``r`` is a hash of (``seed``, texel index), independent of ``noise``. With ``faceid`` the
    noise goes only inside the mesh's projection (``faceid >= 0``); without it, everywhere.
    Returns a new (H, W) float32 array (or ``out``, written in place); ``h0`` is not modified
    unless it is ``out``.
    """
    h0 = np.asarray(h0)
    if h0.ndim != 2:
        raise ValueError(f"h0 has shape {h0.shape}; expected (H, W)")
    _check_noise(noise)
    h0c = np.ascontiguousarray(h0, dtype=np.float32)
    if faceid is None:
        fid = np.zeros(h0c.shape, dtype=np.int32)
    else:
        fid = np.ascontiguousarray(faceid, dtype=np.int32)
        if fid.shape != h0c.shape:
            raise ValueError(f"faceid has shape {fid.shape}; expected {h0c.shape}")
    out = _height_buffer(out, h0c.shape, "out")
    nthreads = default_threads(h0c.shape[1], h0c.shape[0]) if threads is None else int(threads)
    _furrows.apply_noise(h0c, out, fid, float(noise), noise_seed(seed), nthreads)
    return out


def _check_noise(noise: float) -> None:
    if not (0.0 <= float(noise) <= 1.0):
        raise ParameterError(f"noise = {noise!r} is out of range [0.0, 1.0]")


def _height_buffer(a: np.ndarray | None, shape: tuple, name: str) -> np.ndarray:
    """``a`` checked as a C-contiguous float32 height of ``shape`` (a new one when None)."""
    if a is None:
        return np.empty(shape, dtype=np.float32)
    if a.shape != shape or a.dtype != np.float32 or not a.flags.c_contiguous:
        raise ValueError(f"{name} has shape {a.shape} and dtype {a.dtype}; expected {shape} float32")
    return a


def min_and_noise(ha: np.ndarray, hb: np.ndarray, noise: float, seed: int, faceid: np.ndarray, *,
                  out0: np.ndarray | None = None, out: np.ndarray | None = None,
                  threads: int | None = None) -> tuple[np.ndarray, np.ndarray, int]:
    """``h0 = np.minimum(ha, hb)`` and ``h = apply_noise(h0, noise, seed, faceid)`` in one pass over
    the texels (both fields' heights joined and noised: an edit reads and writes each texel once).
    Returns ``(h0, h, np.count_nonzero(h0 < 1))``; ``h0`` and ``h`` are written into ``out0`` and
    ``out`` when given (float32 (H, W) arrays, distinct from each other and from ``ha`` and ``hb``)."""
    _check_noise(noise)
    shape = np.shape(ha)
    if len(shape) != 2 or np.shape(hb) != shape or np.shape(faceid) != shape:
        raise ValueError(f"ha {np.shape(ha)}, hb {np.shape(hb)} and faceid {np.shape(faceid)} must be one (H, W) shape")
    out0, out = _height_buffer(out0, shape, "out0"), _height_buffer(out, shape, "out")
    a, b = (np.ascontiguousarray(x, dtype=np.float32) for x in (ha, hb))
    fid = np.ascontiguousarray(faceid, dtype=np.int32)
    nthreads = default_threads(shape[1], shape[0]) if threads is None else int(threads)
    below = int(_furrows.min_noise(a, b, out0, out, fid, float(noise), noise_seed(seed), nthreads))
    return out0, out, below


# ----------------------------------------------------------------------------- generator ----

@dataclass(eq=False)
class WrinkleMaps:
    """Everything one generate produces: heights, normal maps, statistics.

    The tangent-space normal map is for export to other renderers: it is computed on first access
    of :attr:`tangent_normal` (a quarter of a 512 generate's time otherwise), from this result's
    height field. With buffer reuse, read it before the generator's next generate or remake.
    """

    height: np.ndarray           # (H, W) float32, with noise (step 9)
    height0: np.ndarray          # (H, W) float32, noise-free (cached for remakes)
    normal: np.ndarray           # (H, W, 3) float32, perturbed normals in the texture frame (eq. 4.10)
    _tangent: Any                # (H, W, 3) float32 tangent-space normal map, or a function making it
    faceid: np.ndarray           # (H, W) int32
    stats: dict
    params: FurrowParams
    timings: dict = field(default_factory=dict)
    #: The rasterizer's full output (per-field images, ids, B, segment records) when the generate
    #: was asked to keep it (``keep_fields`` / ``record_segments``: what the pattern metrics read).
    furrows: FurrowResult | None = None

    @property
    def tangent_normal(self) -> np.ndarray:
        """(H, W, 3) float32 tangent-space normal map (see :mod:`skinviz.wrinkles.normalmap`)."""
        if callable(self._tangent):
            self._tangent = self._tangent()
        return self._tangent


def precompute(prep: PreparedMesh, cancel: CancelToken | None = None) -> None:
    """``prep``'s mesh precompute (locator, face ids, base normals, gutters), stopped by ``cancel``
    (:class:`GenerateCancelled`; what was not finished is not kept)."""
    token = cancel if cancel is not None else CancelToken()
    if token.cancelled:
        raise GenerateCancelled("the generate was cancelled; nothing was written")
    run_cancellable(lambda: prep.precompute(token.flag), token)


def keep_precompute(new: PreparedMesh, old: PreparedMesh) -> tuple[PreparedMesh, bool]:
    """``new`` with ``old``'s precompute (locator, face ids, unperturbed normals, gutters) when the two
    have the same texel geometry (:func:`~skinviz.wrinkles.prepared.same_texels`: only the fields
    changed, as when the user drags a vector), and whether they have."""
    same = same_texels(new, old)
    return (dataclasses.replace(new, _cache=old._cache) if same else new), same


class WrinkleGenerator:
    """Generate / remake for one texture mesh (thesis sec. 5.1 (7)).

    :meth:`update` generates when a parameter of the furrows changed and otherwise *remakes*: a
    change of only ``noise`` or ``bump`` reapplies step 9 and the normal map to the cached
    noise-free height field, far cheaper than a generate.

    The mesh's precompute (point-location grid, face ids, unperturbed normals) is done on the first
    generate and kept. With ``reuse_buffers`` (the default) the output arrays are also kept and
    overwritten by the next generate or remake (as an interactive session wants: no page faults
    on hundreds of MiB at every edit); copy a :class:`WrinkleMaps`'s arrays to keep them, or pass
    ``reuse_buffers=False`` to get fresh arrays every time. The noise-free height alternates
    between two buffers, so ``new.height0 is old.height0`` holds exactly after a remake.
    """

    @blas_limited
    def __init__(self, tex: TextureMesh, *, reuse_buffers: bool = True, threads: int | None = None) -> None:
        self.tex = tex
        self.threads = default_threads(tex.width, tex.height) if threads is None else int(threads)
        self._prep = prepare_mesh(tex)
        self.maps: WrinkleMaps | None = None
        self.reuse_buffers = reuse_buffers
        self._work: dict = {}
        self._bufs: dict = {}

    def retarget(self, tex: TextureMesh) -> bool:
        """Switch to ``tex`` (new fields after an edit); the next call must be :meth:`generate`.

        When ``tex`` has the same texel geometry as the current mesh (the same uv, faces, normals
        and grid: only the fields changed, as when the user drags a vector), the mesh's precompute
        is kept, which is most of a cold generate's cost. Returns whether it was kept.
        """
        new, same = keep_precompute(prepare_mesh(tex), self._prep)
        self.tex, self._prep, self.maps = tex, new, None
        return same

    def _buf(self, name: str, shape: tuple, dtype=np.float32) -> np.ndarray | None:
        if not self.reuse_buffers:
            return None
        a = self._bufs.get(name)
        if a is None or a.shape != shape:
            a = self._bufs[name] = np.empty(shape, dtype=dtype)
        return a

    @property
    def prepared(self) -> PreparedMesh:
        return self._prep

    @blas_limited
    def generate(self, params: FurrowParams, *, fields: tuple[int, ...] = (1, 2), keep_fields: bool = False,
                 record_segments: int = 0, cancel: CancelToken | None = None) -> WrinkleMaps:
        """Steps 1-9 and the normal maps.

        ``keep_fields`` and ``record_segments`` (see :func:`rasterize_furrows`) keep the rasterizer's
        per-field data in :attr:`WrinkleMaps.furrows`; the height field is the same bit for bit.
        """
        prep = self._prep
        check_memory(prep.width, prep.height, normal_maps=2)
        t0 = time.perf_counter()
        precompute(prep, cancel)
        tp = time.perf_counter()
        H, W = prep.height, prep.width
        work = self._work if self.reuse_buffers else None
        # two noise-free buffers used in turn, so that a generate never returns the previous
        # result's ``height0`` object (``maps.height0 is before.height0`` means "remade")
        prev = self.maps.height0 if self.maps is not None else None
        name = "h0b" if prev is not None and prev is self._bufs.get("h0a") else "h0a"
        th = self.threads
        res = rasterize_furrows(prep, params, fields=fields, out=self._buf(name, (H, W)), work=work, threads=th,
                                keep_fields=keep_fields, record_segments=record_segments, cancel=cancel)
        t1 = time.perf_counter()
        h = apply_noise(res.height0, params.noise, params.seed, res.faceid, out=self._buf("h", (H, W)), threads=th)
        t2 = time.perf_counter()
        nw = self._normals(h, params, cancel)
        nt = self._tangent_maker(h, params)
        t3 = time.perf_counter()
        timings = {"precompute": tp - t0, **res.stats["timings"], "noise": t2 - t1, "normal_map": t3 - t2,
                   "generate": t3 - t0}
        stats = dict(res.stats)
        stats["timings"] = timings
        self.maps = WrinkleMaps(h, res.height0, nw, nt, res.faceid, stats, params, timings,
                                res if (keep_fields or record_segments) else None)
        self._fields = fields
        return self.maps

    @blas_limited
    def remake(self, params: FurrowParams, *, cancel: CancelToken | None = None) -> WrinkleMaps:
        """Step 9 and the normal maps again on the cached noise-free height (only noise/bump changed;
        ``cancel`` stops the normal map)."""
        if self.maps is None:
            raise RuntimeError("remake needs a generate first")
        changed = _changed(self.maps.params, params)
        if changed - REMAKE_PARAMS:
            raise ValueError(
                f"remake reuses the height field, but {', '.join(sorted(changed - REMAKE_PARAMS))} changed; generate"
            )
        prep = self._prep
        t0 = time.perf_counter()
        H, W = prep.height, prep.width
        th = self.threads
        h = apply_noise(self.maps.height0, params.noise, params.seed, self.maps.faceid, out=self._buf("h", (H, W)),
                        threads=th)
        t1 = time.perf_counter()
        nw = self._normals(h, params, cancel)
        nt = self._tangent_maker(h, params)
        t2 = time.perf_counter()
        timings = {"noise": t1 - t0, "normal_map": t2 - t1, "remake": t2 - t0}
        stats = dict(self.maps.stats)
        stats["timings"] = {**self.maps.stats["timings"], "remake": timings}
        self.maps = WrinkleMaps(h, self.maps.height0, nw, nt, self.maps.faceid, stats, params, timings,
                                self.maps.furrows)
        return self.maps

    def _normals(self, h: np.ndarray, params: FurrowParams, cancel: CancelToken | None = None) -> np.ndarray:
        """The gutters of ``h`` filled (so that the border texels' differences read their chart's
        continuation, not the background), then the normal map in the texture frame, gutters filled
        (``cancel`` stops it)."""
        prep = self._prep
        H, W = prep.height, prep.width
        fill_gutters(prep, h)
        nw, _ = normal_maps(prep, h, self._bump(params), tangent=False, out=(self._buf("nw", (H, W, 3)), None),
                            threads=self.threads, cancel=cancel)
        return fill_gutters(prep, nw)

    def _bump(self, params: FurrowParams) -> FurrowParams | float:
        """What :func:`~skinviz.wrinkles.normalmap.normal_maps` takes for k_bump (the surface method's
        generator turns it into a slope factor)."""
        return params

    def _tangent_maker(self, h: np.ndarray, params: FurrowParams):
        prep, th = self._prep, self.threads
        H, W = prep.height, prep.width
        bump = self._bump(params)

        def make() -> np.ndarray:
            nt = normal_maps(prep, h, bump, world=False, out=(None, self._buf("nt", (H, W, 3))), threads=th)[1]
            return fill_gutters(prep, nt)

        return make

    def update(self, params: FurrowParams, *, cancel: CancelToken | None = None) -> WrinkleMaps:
        """Remake when only ``noise``/``bump`` changed since the last generate, else generate
        (``cancel`` stops it, as :meth:`generate`'s)."""
        if self.maps is not None and not (_changed(self.maps.params, params) - REMAKE_PARAMS):
            return self.remake(params, cancel=cancel)
        return self.generate(params, cancel=cancel)


def _changed(a: FurrowParams, b: FurrowParams) -> set[str]:
    return {f.name for f in dataclasses.fields(a) if getattr(a, f.name) != getattr(b, f.name)}
