"""Wrinkle furrows traced on the mesh surface in millimetres: public API.

Three layers (DESIGN.md): the C core (``_furrows/surface.c``, ``surface_raster.c``) knows nothing of
Python; the shim (``module.c``) checks buffers and drops the GIL; this module validates, converts
once, and raises errors that name the bad parameter or shape.

The trace sees only the surface: furrow records are points (face, barycentrics, 3D position) with
a width and depth, the same for every texture layout and resolution. :func:`rasterize_surface_furrows`
then draws them into any layout's raster (:func:`layout_raster` builds one from a
:class:`~skinviz.geometry.texture.TextureMesh`: planar, cylindrical, LSCM, atlas);
:func:`trace_and_rasterize` does both for one field at once, drawing each furrow on a second thread
while the next is traced (a field edit), with the same records and height.

The thesis's functions 5.1-5.6 keep their shape in ``x = |d|`` (0 to 2), scaled to millimetres::

    f_length(x)  = length_mm (4 + x) / 5             f_width(x) = width_mm x
    f_density(x) = band_mm (1 + 6x) / 7              f_depth(x) = depth x^2
    f_angle(x)   = angle (1 - 0.4x) / 0.6            f_limit(x) = floor(limit (30 - 10x) / 20)

where ``band_mm = spacing_mm / SPACING_PER_BAND``: the B band is wider than the spacing it gives
(ALGORITHM-NOTES: neighbours end up between half a band and a band apart); ``SPACING_PER_BAND`` is
the measured ratio of the mean perpendicular distance between neighbouring furrows of one field to
the band at ``|d| = 1`` (tests/test_surface.py measures it on a flat square). Defaults reproduce the
thesis's look on the bundled hand at 512 texels (one thesis texel is 0.379 mm of skin there).

Height convention: 1 = skin surface, a furrow lowers it to ``1 - depth`` (minimum over furrows and
fields, step 8). Noise (step 9) is :func:`skinviz.wrinkles.furrows.apply_noise` on the result.
"""
from __future__ import annotations

import functools
import math
import weakref
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from skinviz.geometry.fields import DirectionFields
from skinviz.geometry.mesh import Mesh
from skinviz.geometry.texture import TextureMesh
from skinviz.params import ANGLE_DISTRIBUTIONS, PROFILES, FurrowParams, ParameterError, check_choice, check_range
from skinviz.wrinkles import _furrows
from skinviz.wrinkles.furrows import CancelToken, PreparedMesh, field_seed, prepare_mesh, run_cancellable

#: Mean spacing of neighbouring furrows over the width of the B band (flat square, straight furrows).
SPACING_PER_BAND = 0.52
#: Measured spacing of a pattern of two crossing fields over SPACING_PER_BAND's straight-furrow
#: spacing: neighbours that end in T-junctions leave wider gaps. ``skinviz metrics`` (median
#: perpendicular distance to the next furrow of the same field) on the arm preset at 4096 texels
#: gives 1.09 mm for a band whose straight furrows lie 1.00 mm apart; ``FurrowParams.spacing_mm``
#: (``units='mm'``) is the pattern's measured spacing, so its band is this much narrower.
PATTERN_SPACING = 1.09
#: Thesis texel of the bundled hand at 512 texels, in mm (ALGORITHM-NOTES).
THESIS_TEXEL_MM = 0.379
#: One ``skv_surf_params`` record (surface.h) as NumPy lays it out (a test checks the offsets).
SURF_PARAMS_DTYPE = np.dtype([(n, np.float64) for n in (
    "angle0", "angle1", "length0", "length1", "density0", "density1", "width0", "width1", "depth0", "depth1",
    "depth2", "limit0", "limit1", "seed_density", "max_turn")]
    + [(n, np.int32) for n in ("angle_dist", "substeps", "centroids", "max_steps")], align=True)
#: The constants of functions 5.1-5.6 in the order of the core's record (lengths in mm).
FUNCTION_NAMES = ("angle0", "angle1", "length0", "length1", "density0", "density1", "width0", "width1",
                  "depth0", "depth1", "depth2", "limit0", "limit1")
#: The core's limits (surface.h), mirrored here so that refusals name them.
MAX_SEEDS = 20_000_000
MAX_WIDTH_RATIO = 1.0
MIN_LENGTH_RATIO = 1e-4
MAX_FACE_WORK = 2e8
MAX_SEARCH_WORK = 4e9
#: Default largest turn of a furrow's heading per sub-step, degrees (``SurfaceFurrowParams.max_turn_deg``):
#: the turns of a step on the bundled parts have a median of about 9.5 degrees and reach 30, so with 4
#: sub-steps at most a furrow kinks by at most the larger of 5 degrees and a quarter of its step's
#: turn (4 sub-steps always: a quarter, 2.4 degrees at the median), with a quarter fewer points.
MAX_TURN_DEG = 5.0
#: Footprints are capped at this many nominal texels (faces seen edge-on in a projection).
MAX_FOOTPRINT_TEXELS = 4.0

@dataclass(frozen=True, kw_only=True)
class SurfaceFurrowParams:
    """Parameters of the surface furrows, lengths in millimetres (values at ``|d| = 1``).

    spacing_mm : mean perpendicular distance to the next furrow of the same field.
    length_mm : step length f_length(1).   width_mm : furrow width f_width(1).
    depth : f_depth(1) in height units (0 to 1).   angle : f_angle(1), radians (size of the turn).
    limit : f_limit(1) (N_limit).   seed : random seed.   profile : flat, v or round.
    angle_dist : how the turn of size ``a`` is drawn (uniform in [-a/2, a/2], ...; furrows.py).
    substeps : the most sub-steps per step (the heading turns gradually: smooth curves).
    max_turn_deg : the largest turn of the heading per sub-step, degrees: a step takes the fewest
    sub-steps (at most ``substeps``) that turn by at most this each, so a straight step is one piece
    and a sharp one ``substeps``; 0: always ``substeps``.
    seeds_per_cell : random seeds per band_mm^2 of area, after the face centroids.
    centroids : seed at face centroids first (thesis steps 2/6).   max_steps : cap per furrow half.
    """

    spacing_mm: float = round(SPACING_PER_BAND * 7 * THESIS_TEXEL_MM, 3)
    length_mm: float = round(5 * THESIS_TEXEL_MM, 3)
    width_mm: float = THESIS_TEXEL_MM
    depth: float = 0.25
    angle: float = 0.6
    limit: int = 20
    seed: int = 0
    profile: str = "flat"
    angle_dist: str = "uniform"
    substeps: int = 4
    max_turn_deg: float = MAX_TURN_DEG
    seeds_per_cell: float = 4.0
    centroids: bool = True
    max_steps: int = 100_000
    functions: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        owner = type(self).__name__
        for name, lo, hi in (("spacing_mm", 1e-9, 1e9), ("length_mm", 1e-9, 1e9), ("width_mm", 0.0, 1e9),
                             ("depth", 0.0, 1.0), ("angle", 0.0, math.pi), ("seeds_per_cell", 1e-3, 64.0),
                             ("max_turn_deg", 0.0, 180.0)):
            check_range(owner, name, getattr(self, name), lo, hi)
        for name, lo, hi in (("limit", 1, 100_000), ("seed", 0, 2**63 - 1), ("substeps", 1, 64),
                             ("max_steps", 1, 1_000_000)):
            check_range(owner, name, getattr(self, name), lo, hi, integer=True)
        check_choice(owner, "profile", self.profile, PROFILES)
        check_choice(owner, "angle_dist", self.angle_dist, ANGLE_DISTRIBUTIONS)
        if not isinstance(self.centroids, bool):
            raise ParameterError(f"{owner}.centroids = {self.centroids!r} must be true or false")
        if self.functions is not None:
            self._check_functions(owner)
            return
        wmax = MAX_WIDTH_RATIO * self.band_mm * 13 / 14
        if self.width_mm > wmax:
            raise ParameterError(
                f"{owner}.width_mm = {self.width_mm!r} is far above the spacing: the limit is f_width(2) <= "
                f"f_density(2), i.e. width_mm <= {wmax:.4g} for spacing_mm = {self.spacing_mm!r}")

    def _check_functions(self, owner: str) -> None:
        f = self.functions
        if not isinstance(f, tuple) or len(f) != len(FUNCTION_NAMES):
            raise ParameterError(f"{owner}.functions must be a tuple of {len(FUNCTION_NAMES)} numbers"
                                 f" ({', '.join(FUNCTION_NAMES)})")
        for name, v in zip(FUNCTION_NAMES, f):
            check_range(owner, f"functions.{name}", v, -1e9, 1e9)
        c = dict(zip(FUNCTION_NAMES, f))
        for x in (0.0, 2.0):
            density = c["density0"] + c["density1"] * x
            width = c["width0"] + c["width1"] * x
            if density <= 0:
                raise ParameterError(f"{owner}: f_density(|d| = {x:g}) = {density:.4g} mm must be > 0 (the band of B;"
                                     " raise density0/density1)")
            if width > MAX_WIDTH_RATIO * density:
                raise ParameterError(
                    f"{owner}: f_width(|d| = {x:g}) = {width:.4g} mm is above f_density = {density:.4g} mm: a furrow"
                    " may be at most as wide as its band; lower width0/width1 (width_mm) or raise the spacing")

    @property
    def band_mm(self) -> float:
        """f_density(1): width of the band marked in B."""
        if self.functions is not None:
            return float(self.functions[4] + self.functions[5])
        return self.spacing_mm / SPACING_PER_BAND

    @property
    def min_length_mm(self) -> float:
        """The shortest step, min f_length over |d| in [0, 2] (the functions are linear)."""
        if self.functions is not None:
            l0, l1 = self.functions[2], self.functions[3]
            return float(min(l0, l0 + 2 * l1))
        return self.length_mm * 4 / 5

    def core_params(self) -> np.ndarray:
        """The C core's ``skv_surf_params`` record (surface.h): a 0-d array of :data:`SURF_PARAMS_DTYPE`."""
        L, D, W = self.length_mm, self.band_mm, self.width_mm
        a, lim = self.angle / 0.6, self.limit / 20.0
        funcs = self.functions if self.functions is not None else (
            a * 1.0, a * -0.4, L * 4 / 5, L / 5, D / 7, D * 6 / 7, 0.0, W, 0.0, 0.0, self.depth, lim * 30.0,
            lim * -10.0)
        values = (*funcs, self.seeds_per_cell / D**2, math.radians(self.max_turn_deg),
                  ANGLE_DISTRIBUTIONS.index(self.angle_dist),
                  int(self.substeps), int(self.centroids), int(self.max_steps))
        return np.array(values, dtype=SURF_PARAMS_DTYPE)

    def scaled(self, factor: float) -> "SurfaceFurrowParams":
        """The same parameters for a mesh whose lengths are multiplied by ``factor`` (units change)."""
        import dataclasses

        funcs = None if self.functions is None else tuple(
            v * factor if n.startswith(("length", "density", "width")) else v
            for n, v in zip(FUNCTION_NAMES, self.functions))
        return dataclasses.replace(self, spacing_mm=self.spacing_mm * factor, length_mm=self.length_mm * factor,
                                   width_mm=self.width_mm * factor, functions=funcs)

    @classmethod
    def from_furrows(cls, fp: FurrowParams) -> "SurfaceFurrowParams":
        """The surface method's parameters for a project's :class:`~skinviz.params.FurrowParams`.

        Functions 5.1-5.6 keep their constants; their lengths are in units of ``u`` mm: in
        ``units='px'`` ``u = k_scale x THESIS_TEXEL_MM`` (the thesis's look on the bundled hand at
        512, the same in mm at every resolution); in ``units='mm'`` ``u`` makes the mean spacing of
        one field's furrows, as ``skinviz metrics`` measures it on a pattern of two crossing
        fields (:data:`PATTERN_SPACING`), is ``k_scale x spacing_mm`` (and f_width(1) ``k_scale x width_mm`` when that
        is set, f_depth(1) ``depth_um / relief_um``). ``order``, ``pixels``, ``min_width`` and
        ``compensate`` are the thesis rasterizer's and do not apply.
        """
        c = {n: float(getattr(fp, n)) for n in FUNCTION_NAMES}
        dref = c["density0"] + c["density1"]
        if fp.units == "px":
            u = fp.scale * THESIS_TEXEL_MM
        else:
            u = fp.scale * fp.spacing_mm / (SPACING_PER_BAND * PATTERN_SPACING * dref)
        for n in ("length0", "length1", "density0", "density1", "width0", "width1"):
            c[n] *= u
        if fp.units == "mm":
            if fp.width_mm > 0:
                wref = c["width0"] + c["width1"]
                if wref <= 0:
                    raise ParameterError(f"FurrowParams.width0 + width1 = {wref!r} must be > 0 to set width_mm")
                r = fp.width_mm * fp.scale / wref
                c["width0"], c["width1"] = c["width0"] * r, c["width1"] * r
            depth_ref = c["depth0"] + c["depth1"] + c["depth2"]
            if depth_ref <= 0:
                raise ParameterError(f"FurrowParams.depth0 + depth1 + depth2 = {depth_ref!r} must be > 0 in units='mm'")
            k = (fp.depth_um / fp.relief_um) / depth_ref
            for n in ("depth0", "depth1", "depth2"):
                c[n] *= k
        band = c["density0"] + c["density1"]
        return cls(spacing_mm=SPACING_PER_BAND * band if band > 0 else 1.0,
                   length_mm=max(c["length0"] + c["length1"], 1e-9),
                   width_mm=max(c["width0"] + c["width1"], 0.0),
                   depth=min(max(c["depth0"] + c["depth1"] + c["depth2"], 0.0), 1.0),
                   seed=int(fp.seed), profile=fp.profile, angle_dist=fp.angle_dist, centroids=bool(fp.centroids),
                   functions=tuple(c[n] for n in FUNCTION_NAMES))


@dataclass(frozen=True, eq=False)
class SurfaceMesh:
    """A mesh's C precompute for the surface method (adjacency, face frames): build once, trace often."""

    V: np.ndarray     # (nV, 3) float64
    F: np.ndarray     # (nF, 3) int32
    capsule: Any = field(repr=False)

    @functools.cached_property
    def diagonal(self) -> float:
        """Length of the bounding box's diagonal (mesh units)."""
        return float(np.linalg.norm(self.V.max(axis=0) - self.V.min(axis=0))) if self.V.size else 0.0

    @functools.cached_property
    def face_areas(self) -> np.ndarray:
        """(nF,) float64 area of each face (0 for a degenerate one)."""
        V, F = self.V, self.F
        if not F.size:
            return np.zeros(0)
        a = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
        a = np.where(np.isfinite(a), a, 0.0)
        a.setflags(write=False)
        return a

    @functools.cached_property
    def area(self) -> float:
        """Total area of the faces (mesh units squared)."""
        V, F = self.V, self.F
        return float(np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1).sum() / 2
                     ) if F.size else 0.0

    def adjacency(self) -> np.ndarray:
        """(nF, 3) int32: the face across edge k (opposite corner k), -1 for border or non-manifold."""
        out = np.empty(self.F.shape, dtype=np.int32)
        _furrows.surface_adjacency(self.capsule, out)
        return out


def prepare_surface(mesh: Mesh | SurfaceMesh) -> SurfaceMesh:
    """Validate ``mesh``'s arrays and build the C precompute (a :class:`SurfaceMesh` is returned as is)."""
    if isinstance(mesh, SurfaceMesh):
        return mesh
    V = np.ascontiguousarray(mesh.V, dtype=np.float64)
    F = np.asarray(mesh.F)
    if V.ndim != 2 or V.shape[1] != 3 or F.ndim != 2 or F.shape[1] != 3:
        raise ValueError(f"mesh.V has shape {V.shape} and mesh.F {F.shape}; expected (nV, 3) and (nF, 3)")
    if F.size and (F.min() < -2**31 or F.max() >= 2**31):
        raise ValueError("mesh.F has indices outside int32")
    F = np.ascontiguousarray(F, dtype=np.int32)
    return SurfaceMesh(V, F, _furrows.surface_mesh(V, F))


@dataclass(frozen=True, eq=False)
class SurfaceFurrows:
    """Furrow records of one trace (both fields), independent of any layout.

    field : (n,) int8, 1 or 2.   start : (n + 1,) int64 offsets: furrow k is points start[k]:start[k+1],
    from its -F end through the seed to its +F end.   ends : (n, 2) int32, why each end ended
    (0 N_limit, 1 another furrow, 2 border, 3 no direction).   seed_point : (n,) int64, the seed's
    index within the furrow.   face : (P,) int32.   bary : (P, 3) float64.   pos : (P, 3) float64.
    width, depth : (P,) float64, of the segment that starts at each point (mm, height units).
    """

    field: np.ndarray
    start: np.ndarray
    ends: np.ndarray
    seed_point: np.ndarray
    face: np.ndarray
    bary: np.ndarray
    pos: np.ndarray
    width: np.ndarray
    depth: np.ndarray
    stats: dict
    params: SurfaceFurrowParams
    surface: SurfaceMesh = field(repr=False)

    @property
    def n_furrows(self) -> int:
        return int(self.field.shape[0])

    def points(self, k: int) -> np.ndarray:
        """(m, 3) float64 positions of furrow ``k``."""
        return self.pos[self.start[k]:self.start[k + 1]]


def _check_fields(surf: SurfaceMesh, fields: DirectionFields) -> tuple[np.ndarray, np.ndarray]:
    out = []
    for name in ("d1", "d2"):
        d = np.asarray(getattr(fields, name))
        if d.shape != surf.V.shape:
            raise ValueError(f"fields.{name} has shape {d.shape}; expected {surf.V.shape} (one vector per vertex)")
        out.append(np.ascontiguousarray(d, dtype=np.float64))
    return out[0], out[1]


def check_surface_params(surf: SurfaceMesh, params: SurfaceFurrowParams) -> None:
    """Refuse parameters that would make a trace run for minutes on this mesh, naming the limit."""
    diag = surf.diagonal
    lmin = params.min_length_mm
    if lmin < MIN_LENGTH_RATIO * diag:
        raise ParameterError(
            f"SurfaceFurrowParams.length_mm = {params.length_mm!r} is too short for this mesh: f_length(0) must be at "
            f"least {MIN_LENGTH_RATIO:g} x the mesh's diagonal ({diag:.4g}), i.e. length_mm >= "
            f"{MIN_LENGTH_RATIO * diag * 5 / 4:.4g} (mesh in other units? scale the lengths)")
    seeds = params.seeds_per_cell / params.band_mm**2 * surf.area
    if not seeds <= MAX_SEEDS:
        raise ParameterError(
            f"SurfaceFurrowParams.spacing_mm = {params.spacing_mm!r} is too fine for this mesh: it needs {seeds:.3g} "
            f"seeds per field, above the limit of {MAX_SEEDS:g} (mesh in other units? scale the lengths)")
    work, biggest = face_work(surf, params)
    if not work <= MAX_FACE_WORK:
        raise ParameterError(
            f"SurfaceFurrowParams.spacing_mm = {params.spacing_mm!r} is too fine for this mesh's faces: its largest "
            f"face ({biggest:.4g} mm^2) would hold about {face_work(surf, params, biggest)[0] ** 0.5:.3g} furrow "
            f"segments, and the search for furrows nearby, face by face, would need about {work:.3g} tests (limit "
            f"{MAX_FACE_WORK:g}); subdivide the mesh (smaller faces) or raise spacing_mm")
    cp = params.core_params()
    dmin = float(min(cp["density0"], cp["density0"] + 2 * cp["density1"]))
    if dmin < MIN_LENGTH_RATIO * diag:
        raise ParameterError(
            f"SurfaceFurrowParams: the band f_density falls to {dmin:.4g} at |d| = 0 or 2, below "
            f"{MIN_LENGTH_RATIO:g} x the mesh's diagonal ({diag:.4g}): a band that thin blocks no seed and every "
            "seed would become a furrow; raise density0 (spacing_mm), or scale the lengths if the mesh is in other "
            "units")
    reads = _furrows.surface_search_work(surf.capsule, cp)
    if not reads <= MAX_SEARCH_WORK:
        dmax = float(max(cp["density0"], cp["density0"] + 2 * cp["density1"]))
        raise ParameterError(
            f"SurfaceFurrowParams.spacing_mm = {params.spacing_mm:.4g}: the band f_density, up to {dmax:.4g} wide, "
            f"spans much of this mesh ({diag:.4g} across, {surf.F.shape[0]} faces), so each seed's test and each "
            f"step's search would read a large part of it: about {reads:.3g} face reads (limit {MAX_SEARCH_WORK:g}). "
            "The mesh is probably in other units: declare them (--units m, or --set mesh.units=m), or lower "
            "spacing_mm, or use a mesh with fewer faces")
    rc = _furrows.surface_check(surf.capsule, params.core_params())
    if rc != 0:
        raise ParameterError(f"SurfaceFurrowParams {params!r} refused by the core (code {rc})")


def face_work(surf: SurfaceMesh, params: SurfaceFurrowParams, area: float | None = None) -> tuple[float, float]:
    """``(work, largest face area)``: the core's estimate of its contact search's cost (surface.h,
    SKV_SURF_MAX_FACE_WORK): the sum over faces of (area / (min f_density x shortest sub-step))^2,
    the expected segments of one field in each face, squared. ``area``: that of one face alone."""
    cp = params.core_params()
    den = float(cp["density0"] + cp["density1"])   # at |d| = 1
    step = float(cp["length0"] + cp["length1"]) / int(cp["substeps"])
    a = surf.face_areas if area is None else np.array([area])
    e = a / (den * step)
    return float(np.sum(e[np.isfinite(e)] ** 2)), float(a.max()) if a.size else 0.0


def trace_surface_furrows(mesh: Mesh | SurfaceMesh, fields: DirectionFields, params: SurfaceFurrowParams, *,
                          which: tuple[int, ...] = (1, 2), cancel: CancelToken | None = None,
                          threads: int = 2) -> SurfaceFurrows:
    """Trace the furrows of ``which`` fields on the surface (thesis sec. 3.3 steps 2-3 and 6-7).

    Parameters
    ----------
    mesh : Mesh or SurfaceMesh
        The surface (a :class:`SurfaceMesh` from :func:`prepare_surface` skips the precompute).
    fields : DirectionFields
        ``d1``, ``d2``: (nV, 3) float64 tangent vectors, magnitudes 0 to 2.
    params : SurfaceFurrowParams
    which : tuple of int
        Fields to trace, a non-empty subset of (1, 2).
    cancel : CancelToken, optional
        Set from another thread to stop (Ctrl-C on the main thread does the same); the call then
        raises :class:`~skinviz.wrinkles.furrows.GenerateCancelled`.
    threads : int
        1, or 2 to trace the two fields in parallel (the same records).

    Returns
    -------
    SurfaceFurrows
    """
    if not isinstance(params, SurfaceFurrowParams):
        raise TypeError(f"params must be a SurfaceFurrowParams, got {type(params).__name__}")
    if not which or any(k not in (1, 2) for k in which) or len(set(which)) != len(which):
        raise ValueError(f"which = {which!r}; expected a non-empty subset of (1, 2)")
    surf = prepare_surface(mesh)
    d = _check_fields(surf, fields)
    check_surface_params(surf, params)
    cp = params.core_params()
    token = cancel if cancel is not None else CancelToken()
    order = sorted(which)

    def run(k: int) -> dict:
        return _furrows.surface_trace(surf.capsule, d[k - 1], field_seed(params.seed, k), cp, token.flag)

    def run_all() -> list[dict]:
        if threads > 1 and len(order) > 1:
            with ThreadPoolExecutor(max_workers=2) as ex:
                return list(ex.map(run, order))
        return [run(k) for k in order]

    return _records(order, run_cancellable(run_all, token), params, surf)


def _records(order: list[int], raw: list[dict], params: SurfaceFurrowParams, surf: SurfaceMesh) -> SurfaceFurrows:
    """The core's record buffers of the fields ``order`` as one :class:`SurfaceFurrows`."""
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("start", "ends", "seed_point", "face", "bary", "pos",
                                                          "width", "depth", "field")}
    offset = 0
    for k, r in zip(order, raw):
        start = np.frombuffer(r["start"], dtype=np.int64)
        parts["start"].append(start[:-1] + offset)
        parts["field"].append(np.full(start.size - 1, k, dtype=np.int8))
        parts["ends"].append(np.frombuffer(r["ends"], dtype=np.int32).reshape(-1, 2))
        parts["seed_point"].append(np.frombuffer(r["seed_point"], dtype=np.int64))
        parts["face"].append(np.frombuffer(r["face"], dtype=np.int32))
        parts["bary"].append(np.frombuffer(r["bary"], dtype=np.float64).reshape(-1, 3))
        parts["pos"].append(np.frombuffer(r["pos"], dtype=np.float64).reshape(-1, 3))
        parts["width"].append(np.frombuffer(r["width"], dtype=np.float64))
        parts["depth"].append(np.frombuffer(r["depth"], dtype=np.float64))
        offset += int(start[-1])
    # (one field: its buffers as they came, not copied)
    cat = {k: np.ascontiguousarray(v[0] if len(v) == 1 else np.concatenate(v)) for k, v in parts.items()}
    cat["start"] = np.concatenate([cat["start"], np.array([offset], dtype=np.int64)])
    stats = {str(k): r["stats"] for k, r in zip(order, raw)}
    return SurfaceFurrows(stats=stats, params=params, surface=surf, **cat)


@dataclass(frozen=True, eq=False)
class LayoutRaster:
    """Where each texel lies on the surface: face (H, W) int32 mesh face (-1 outside), bary (H, W, 3)
    float32 barycentrics of the texel centre, footprint (H, W) float32 texel side on the surface (mm)."""

    face: np.ndarray
    bary: np.ndarray
    footprint: np.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.face.shape[0]), int(self.face.shape[1]))


def layout_raster(tex: TextureMesh, prep: PreparedMesh | None = None, *,
                  cancel: CancelToken | None = None) -> LayoutRaster:
    """The raster of a projected layout (planar, cylindrical, LSCM) for :func:`rasterize_surface_furrows`.

    Texture face ``k`` is mesh face ``tex.face_map[k]`` with the same corner order (the projections
    reorder faces and duplicate seam vertices, but never permute corners), so its barycentrics are the
    mesh face's. The footprint is ``texel_size / face_scale``: the texel's side on the surface, by the
    mapping's mean length scale, capped at ``MAX_FOOTPRINT_TEXELS`` nominal texels (edge-on faces).
    ``prep``: ``tex``'s :class:`~skinviz.wrinkles.prepared.PreparedMesh` (its face ids are shared).
    ``cancel`` stops it (:class:`~skinviz.wrinkles.furrows.GenerateCancelled`).
    """
    prep = prepare_mesh(tex) if prep is None else prep
    fid = prep.faceid()
    H, W = fid.shape
    bary = np.empty((H, W, 3), dtype=np.float32)
    token = cancel if cancel is not None else CancelToken()
    run_cancellable(lambda: _furrows.surface_layout_bary(prep.uv, prep.faces, W, H, prep.periodic, fid, bary,
                                                         token.flag), token)
    # per texel by one gather from each face's value, with one more entry for the outside (face id -1)
    face_map = np.append(np.asarray(tex.face_map, dtype=np.int32), np.int32(-1))
    mesh_face = face_map[fid]
    scale = np.asarray(tex.face_scale, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        fp_face = np.where(scale > 0, tex.texel_size / scale, np.inf)
    fp_face = np.minimum(np.nan_to_num(fp_face, nan=np.inf), MAX_FOOTPRINT_TEXELS * tex.texel_size)
    fp = np.append(fp_face.astype(np.float32), np.float32(0.0))[fid]
    return LayoutRaster(mesh_face, bary, fp)


def rasterize_surface_furrows(furrows: SurfaceFurrows, layout: LayoutRaster, *, profile: str | None = None,
                              threads: int = 2, cancel: CancelToken | None = None,
                              out: np.ndarray | None = None) -> np.ndarray:
    """Height field (H, W) float32 of ``furrows`` in ``layout``: 1 - (profile averaged over each texel's
    footprint), minimum over all furrows (both fields); 1 outside the mesh.

    ``profile`` overrides ``furrows.params.profile``. ``threads``: 1 or 2 (bands of texels, same result).
    """
    prof = furrows.params.profile if profile is None else profile
    check_choice("rasterize_surface_furrows", "profile", prof, PROFILES)
    W = layout.shape[1]
    face, bary, fp = _layout_arrays(layout)
    out = _height_out(layout, out)
    f = furrows
    token = cancel if cancel is not None else CancelToken()
    index = _layout_index(f.surface, layout, face, bary, fp, token)
    run_cancellable(lambda: _furrows.surface_rasterize(f.surface.capsule, f.start, f.face, f.pos, f.width, f.depth,
                                                       face, bary, fp, 0.0, W, index, PROFILES.index(prof),
                                                       int(threads), token.flag, out), token)
    return out


def trace_and_rasterize(mesh: Mesh | SurfaceMesh, fields: DirectionFields, params: SurfaceFurrowParams, k: int,
                        layout: LayoutRaster, *, profile: str | None = None, threads: int = 2,
                        cancel: CancelToken | None = None, out: np.ndarray | None = None
                        ) -> tuple[SurfaceFurrows, np.ndarray]:
    """Field ``k``'s furrows and their height in ``layout``: :func:`trace_surface_furrows` (``which=(k,)``)
    and :func:`rasterize_surface_furrows` of its result, the same records and height bit for bit, in
    one call. With ``threads`` 2 the core draws each furrow on a second thread as soon as it is
    traced, so that a field edit costs about the trace alone (or the drawing, the longer of the two)."""
    if not isinstance(params, SurfaceFurrowParams):
        raise TypeError(f"params must be a SurfaceFurrowParams, got {type(params).__name__}")
    if k not in (1, 2):
        raise ValueError(f"k = {k!r}; expected field 1 or 2")
    prof = params.profile if profile is None else profile
    check_choice("trace_and_rasterize", "profile", prof, PROFILES)
    surf = prepare_surface(mesh)
    d = _check_fields(surf, fields)[k - 1]
    check_surface_params(surf, params)
    face, bary, fp = _layout_arrays(layout)
    out = _height_out(layout, out)
    token = cancel if cancel is not None else CancelToken()
    index = _layout_index(surf, layout, face, bary, fp, token)
    raw = run_cancellable(lambda: _furrows.surface_trace_draw(
        surf.capsule, d, field_seed(params.seed, k), params.core_params(), face, bary, fp, 0.0, layout.shape[1],
        index, PROFILES.index(prof), int(threads), token.flag, out), token)
    return _records([k], [raw], params, surf), out


def _layout_arrays(layout: LayoutRaster) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``layout``'s face, bary and footprint as the core reads them (checked against each other)."""
    H, W = layout.shape
    face = np.ascontiguousarray(layout.face, dtype=np.int32)
    bary = np.ascontiguousarray(layout.bary, dtype=np.float32)
    fp = np.ascontiguousarray(layout.footprint, dtype=np.float32)
    if bary.shape != (H, W, 3) or fp.shape != (H, W):
        raise ValueError(f"layout bary {bary.shape} / footprint {fp.shape} do not match face {(H, W)}")
    return face, bary, fp


def _height_out(layout: LayoutRaster, out: np.ndarray | None) -> np.ndarray:
    """``out`` checked as a height buffer for ``layout`` (a new one when None)."""
    H, W = layout.shape
    if out is None:
        return np.empty((H, W), dtype=np.float32)
    if out.shape != (H, W) or out.dtype != np.float32 or not out.flags.c_contiguous:
        raise ValueError(f"out has shape {out.shape} and dtype {out.dtype}; expected C-contiguous {(H, W)} float32")
    return out


#: The C core's index of each layout's texels per face, kept while the layout lives (per mesh).
_LAYOUT_INDEX: "weakref.WeakKeyDictionary[LayoutRaster, tuple[SurfaceMesh, Any]]" = weakref.WeakKeyDictionary()


def _layout_index(surf: SurfaceMesh, layout: LayoutRaster, face: np.ndarray, bary: np.ndarray, fp: np.ndarray,
                  cancel: CancelToken) -> Any:
    """The core's index of ``layout`` on ``surf`` (built on first use, then reused: a layout's arrays
    are not changed after :func:`layout_raster`); ``cancel`` stops the build (once per row of texels)."""
    hit = _LAYOUT_INDEX.get(layout)
    if hit is not None and hit[0] is surf:
        return hit[1]
    index = run_cancellable(lambda: _furrows.surface_layout_index(surf.capsule, face, bary, fp, 0.0, layout.shape[1],
                                                                  cancel.flag), cancel)
    _LAYOUT_INDEX[layout] = (surf, index)
    return index
