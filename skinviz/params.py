"""Parameters of every stage, as frozen keyword-only dataclasses with the thesis's ranges.

Each class validates itself in ``__post_init__``; an out-of-range value raises
:class:`ParameterError`, whose message names the parameter, its value and its range. A GUI edit or a
``--set name=value`` on the command line is ``dataclasses.replace(params, name=value)``, which
validates again.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from skinviz.errors import SkinvizError
from skinviz.numbers import check_number


class ParameterError(SkinvizError, ValueError):
    """A parameter outside its documented range, or of the wrong kind."""


# --- Enumerations shared by every front end ----------------------------------------------------
# Each enumeration and range is defined once, here or beside its parameter class below: the CLI's
# choices, the desktop panel's widgets and the sweep validation read them.

#: Display modes of sec. 5.1 (3), with the panel's labels.
DISPLAY_MODES = ("overview", "edit", "height", "wrinkles")
DISPLAY_MODE_LABELS = {"overview": "Overview", "edit": "Edit vectors", "height": "Height field",
                       "wrinkles": "Wrinkles"}
#: The parameter sections of a project (``--set section.name=value``, sweep axes, the panel).
PROJECT_SECTIONS = ("mesh", "projection", "interpolation", "furrows", "shading")
#: Grid resolutions offered by the desktop panel (any 64..8192 is valid elsewhere).
RESOLUTIONS = (256, 512, 1024, 2048, 4096)
#: Off-screen renders (``skinviz render``, a sweep's ``[render]``): image sides in pixels, camera zoom.
RENDER_SIZE_RANGE = (16, 8192)
RENDER_ZOOM_RANGE = (0.01, 100.0)


def param_range(cls: type, name: str) -> tuple[float, float]:
    """The documented range ``(lo, hi)`` of parameter ``name`` of ``cls`` (what sliders show)."""
    return cls._ranges[name]  # type: ignore[attr-defined]


def check_range(owner: str, name: str, value: Any, lo: float, hi: float, *, integer: bool = False) -> None:
    """Raise :class:`ParameterError` unless ``lo <= value <= hi`` (and finite; integral if asked).

    Integers of any size are compared exactly (:func:`skinviz.numbers.check_number`).
    """
    check_number(value, f"{owner}.{name}", lo, hi, integer=integer, error=ParameterError)


def check_choice(owner: str, name: str, value: Any, choices: tuple[str, ...]) -> None:
    """Raise :class:`ParameterError` unless ``value`` is one of ``choices``."""
    if value not in choices:
        raise ParameterError(f"{owner}.{name} = {value!r} is not one of {', '.join(choices)}")


class _Validated:
    """Mixin: range table ``_ranges = {name: (lo, hi)}`` and choice table ``_choices``."""

    _ranges: dict[str, tuple[float, float]] = {}
    _integers: frozenset[str] = frozenset()
    _choices: dict[str, tuple[str, ...]] = {}

    def __post_init__(self) -> None:
        owner = type(self).__name__
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            if f.type in ("bool", bool) and not isinstance(getattr(self, f.name), bool):
                raise ParameterError(f"{owner}.{f.name} = {getattr(self, f.name)!r} must be true or false")
        for name, (lo, hi) in self._ranges.items():
            check_range(owner, name, getattr(self, name), lo, hi, integer=name in self._integers)
        for name, choices in self._choices.items():
            check_choice(owner, name, getattr(self, name), choices)
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            v = getattr(self, f.name)  # through the parameter's type: scale = 1 is scale = 1.0
            if f.type in ("float", float) and isinstance(v, int) and not isinstance(v, bool):
                object.__setattr__(self, f.name, float(v))

    def replace(self, **changes: Any):
        """A copy with ``changes`` applied (validated); unknown names raise :class:`ParameterError`."""
        known = {f.name for f in dataclasses.fields(self)}  # type: ignore[arg-type]
        unknown = sorted(set(changes) - known)
        if unknown:
            raise ParameterError(
                f"{type(self).__name__} has no parameter {', '.join(unknown)}; known: {', '.join(sorted(known))}"
            )
        return dataclasses.replace(self, **changes)  # type: ignore[type-var]

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)  # type: ignore[call-overload]


#: Largest coordinate of a mesh vertex or a point in model space (products stay far from float64's
#: overflow); :mod:`skinviz.geometry.mesh` refuses meshes beyond it.
COORDINATE_LIMIT = 1e30


# --- Mesh units -------------------------------------------------------------------------------

#: Length units of a mesh file and their size in millimetres (``unitless``: ``MeshParams.unit_mm``).
MESH_UNITS = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "in": 25.4, "unitless": None}


@dataclass(frozen=True, kw_only=True)
class MeshParams(_Validated):
    """The mesh file's length units: every length skinviz reports or takes is in millimetres.

    units
        ``mm`` (the bundled parts), ``cm``, ``m``, ``in``, or ``unitless`` with ``unit_mm``.
    unit_mm
        Millimetres per model unit for ``unitless`` meshes (e.g. 180 for a hand normalised to
        length 1 that is really 180 mm long); must stay 1 for the named units.
    """

    units: str = "mm"
    unit_mm: float = 1.0

    _ranges = {"unit_mm": (1e-6, 1e6)}
    _choices = {"units": tuple(MESH_UNITS)}

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.units != "unitless" and self.unit_mm != 1.0:
            raise ParameterError(f"MeshParams.unit_mm = {self.unit_mm!r} applies only to units = 'unitless' (units is"
                                 f" {self.units!r}, whose size is {MESH_UNITS[self.units]} mm)")

    @property
    def mm_per_unit(self) -> float:
        """Millimetres per model unit."""
        size = MESH_UNITS[self.units]
        return float(self.unit_mm if size is None else size)


# --- Direction fields (sec. 3.1) -------------------------------------------------------------

WEIGHT_RANGE = (0.0, 10.0)
MAGNITUDE_RANGE = (0.0, 2.0)

INTERPOLATION_METHODS = ("transport", "inverse_distance", "geodesic_heat", "geodesic_exact", "harmonic")
INTERPOLATION_LABELS = {"transport": "Parallel transport", "inverse_distance": "Inverse distance (thesis)",
                        "geodesic_heat": "Geodesic (heat)",
                        "geodesic_exact": "Geodesic (exact)", "harmonic": "Harmonic"}


@dataclass(frozen=True, kw_only=True)
class InterpolationParams(_Validated):
    """How the edited vectors are spread over the mesh.

    method
        ``transport`` (the default: edited vectors carried along the surface by the vector heat
        method, each keeping its angle to the surface's frame; local, with a default field beyond
        the edits' reach), ``inverse_distance`` (eq. 3.1 on Euclidean distance, the thesis), ``geodesic_heat``
        (eq. 3.1's weights on heat-method geodesic distance), ``geodesic_exact`` (on exact
        geodesics), ``harmonic`` (cotangent-Laplacian harmonic interpolation).
    power
        Exponent of the distance in the inverse-distance weights; the thesis uses 1.
    heat_time
        Heat-method time step as a multiple of the squared mean edge length (libigl's default 1).
    tangent_projection
        Project interpolated vectors back onto the tangent plane and interpolate magnitudes
        separately (beyond the thesis; ``False`` is the thesis's raw weighted average).
    reach_mm
        ``transport``: distance along the surface (mm) at which an edit's influence has fallen to
        half; beyond it the default field (along the long axis's circumference) takes over.
    min_crossing_deg
        ``transport``: the smallest angle between the two fields' lines that the solver keeps
        (both turned apart about their bisector), except near edits that cross at less.
    """

    method: str = "transport"
    power: float = 1.0
    heat_time: float = 1.0
    tangent_projection: bool = True
    reach_mm: float = 40.0
    min_crossing_deg: float = 30.0

    _ranges = {"power": (0.25, 8.0), "heat_time": (0.01, 100.0), "reach_mm": (1.0, 10000.0),
               "min_crossing_deg": (0.0, 90.0)}
    _choices = {"method": INTERPOLATION_METHODS}


# --- Texture space (sec. 3.2) -----------------------------------------------------------------

PROJECTIONS = ("planar", "cylindrical", "lscm", "atlas", "mesh_uv")
#: The panel's labels of the layouts (the order the panel lists them in).
PROJECTION_LABELS = {"atlas": "Chart atlas (whole surface)", "planar": "Planar (thesis)",
                     "cylindrical": "Cylindrical (thesis)", "lscm": "Conformal (LSCM)", "mesh_uv": "The mesh's own UVs"}


@dataclass(frozen=True, kw_only=True)
class ProjectionParams(_Validated):
    """Mapping of the mesh to the texel grid.

    kind
        ``planar`` (along ``axis``), ``cylindrical`` (about ``axis`` through ``center``),
        ``lscm`` (libigl least-squares conformal map: no planar-projection distortion at the sides),
        ``atlas`` (an automatic chart atlas covering the whole surface one to one, one texel size
        in every chart; computed once per mesh and cached) or ``mesh_uv`` (the UVs that came with
        the mesh file).
    axis
        Projection direction (planar: towards the viewer) or cylinder axis, in model coordinates.
    center
        A point on the cylinder axis (cylindrical only).
    resolution
        Texels along the longer side of the grid (64 to 8192).
    margin
        Empty texels kept around the mesh on each side (not across a periodic seam).
    square
        Planar and lscm grids are ``resolution`` x ``resolution`` (the thesis's 512 x 512) with the
        mesh centred; ``False`` crops the shorter side to the mesh. Periodic (cylindrical) grids are
        always cropped, since their width must be exactly one turn.
    """

    kind: str = "planar"
    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    center: tuple[float, float, float] = (0.0, 0.0, 0.0)
    resolution: int = 512
    margin: int = 4
    square: bool = True

    _ranges = {"resolution": (64, 8192), "margin": (0, 256)}
    _integers = frozenset({"resolution", "margin"})
    _choices = {"kind": PROJECTIONS}

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("axis", "center"):
            v = getattr(self, name)
            if (not isinstance(v, (tuple, list)) or len(v) != 3
                    or not all(isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c)
                               for c in v)):
                raise ParameterError(f"ProjectionParams.{name} = {v!r} must be three finite numbers")
            if any(abs(c) > COORDINATE_LIMIT for c in v):
                raise ParameterError(f"ProjectionParams.{name} = {v!r} is out of range: coordinates must be within"
                                     f" +-{COORDINATE_LIMIT:g}, as a mesh's are")
            object.__setattr__(self, name, tuple(float(c) for c in v))
        if math.hypot(*self.axis) < 1e-12:
            raise ParameterError(f"ProjectionParams.axis = {self.axis!r} is the zero vector; give a direction")
        if 2 * self.margin >= self.resolution // 2:
            raise ParameterError(
                f"ProjectionParams.margin = {self.margin} leaves no room at resolution {self.resolution};"
                f" expected margin < {self.resolution // 4}"
            )


# --- Furrows (sec. 3.3, functions 5.1-5.6) -----------------------------------------------------
# Owned by the rasterizer stage (skinviz.wrinkles.furrows); extended there.


ANGLE_DISTRIBUTIONS = ("uniform", "uniform_full", "normal", "sign")
SEED_ORDERS = ("raster", "shuffled")
PROFILES = ("flat", "v", "round")
UNITS = ("px", "mm")
#: Furrow methods: ``surface`` traces on the mesh in millimetres (the default); ``thesis`` is the
#: thesis's 2D rasterizer in texture space (sec. 3.3 as written, bit-identical to earlier releases).
FURROW_METHODS = ("surface", "thesis")
FURROW_METHOD_LABELS = {"surface": "On the surface (mm)", "thesis": "In texture space (thesis)"}


@dataclass(frozen=True, kw_only=True)
class FurrowParams(_Validated):
    """Parameters of the furrow rasterizer (thesis sec. 3.3 and 5.2); defaults are the thesis's.

    scale : k_scale, 0.5 to 2 (eq. 5.2-5.4).  noise : k_noise, 0 to 1 (step 9).
    bump : k_bump, 0 to 1 (eq. 4.10).  seed : random seed of the pattern.

    The functions of sec. 5.2, with ``x = |d|`` (0 to 2) and their constants exposed::

        f_angle(x)   = angle0 + angle1 x                  (1 - 0.4x radians, eq. 5.1)
        f_length(x)  = k_scale (length0 + length1 x)      (k_scale (4 + x) px, eq. 5.2)
        f_density(x) = k_scale (density0 + density1 x)    (k_scale (1 + 6x) px, eq. 5.3)
        f_width(x)   = k_scale (width0 + width1 x)        (k_scale x px, eq. 5.4)
        f_depth(x)   = depth0 + depth1 x + depth2 x^2     (0.25 x^2, eq. 5.5)
        f_limit(x)   = floor(limit0 + limit1 x)           (floor(30 - 10x), eq. 5.6)

    angle_dist
        How the per-step rotation of size ``a = f_angle`` is drawn (the thesis does not say):
        ``uniform`` in [-a/2, a/2] (default: ``a`` is the spread), ``uniform_full`` in [-a, a],
        ``normal`` with standard deviation a/2, ``sign``: exactly +a or -a.
    order
        Order of the seeds of steps 2-3 / 6-7: ``raster`` (faces by index, then pixels row by row
        from the top, the literal reading) or ``shuffled`` (a seeded permutation of both).
    profile
        Furrow cross-section: ``flat`` (the thesis: a line of constant colour f_depth), ``v``
        (depth falls linearly to 0 at the edges) or ``round`` (parabolic, 1 - u^2).
    min_width
        Smallest drawn width in pixels: the thesis drew with OpenGL lines, which are never thinner
        than one pixel (default 1). 0 draws f_width exactly (anti-aliased, so thin furrows fade).
    compensate
        Compensate the mapping's distortion: the functions take the surface magnitude ``m`` instead
        of ``|d|``, segment lengths are multiplied by the mapping's length factor ``|d| / m`` along
        the furrow and widths/density by the face's mean scale, so furrows keep their size on the
        surface instead of shrinking where the projection is oblique.
    centroids, pixels
        Seed stages: triangle centroids first (steps 2/6), then every pixel centre (steps 3/7).
    max_segments
        Safety cap on the segments of one half-furrow (N_limit already bounds it by f_limit + 1).
    method
        ``surface`` (default): the same functions traced on the mesh surface, lengths in
        millimetres, independent of the texture layout and resolution
        (:mod:`skinviz.wrinkles.surface`): in ``units='px'`` one "pixel" of the functions is
        ``k_scale x 0.379 mm`` (a thesis texel on the bundled hand at 512), in ``units='mm'`` the
        lengths are scaled so that the mean spacing of one field's furrows is
        ``k_scale x spacing_mm``; ``order``, ``pixels`` and ``min_width`` do not apply (seeds are
        face centroids, then area-uniform points; furrows thinner than a texel blur instead).
        ``thesis``: the 2D rasterizer in texels, as the thesis wrote it.
    units
        ``px``: the thesis's pixel units (k_scale adapts them to the resolution). ``mm``: physical:
        the length functions are rescaled so that f_density(1) = ``spacing_mm`` on the surface
        (through the texture's ``texel_size``, mm per texel), f_width(1) = ``width_mm`` (0 keeps the
        thesis's width/density ratio of 1/7), f_depth(1) = ``depth_um`` with ``relief_um`` the depth
        that h = 1 -> 0 stands for; k_scale still multiplies the lengths, and k_bump multiplies true
        slopes (relief over texel size) instead of height steps per texel. Real skin: about 1 closed
        cell per mm^2 on an adult forearm (spacing about 1 mm), 3 on a child's (about 0.6 mm);
        furrows 20 to 200 um deep.
    """

    scale: float = 1.0
    noise: float = 0.0
    bump: float = 0.5
    seed: int = 0
    angle0: float = 1.0
    angle1: float = -0.4
    length0: float = 4.0
    length1: float = 1.0
    density0: float = 1.0
    density1: float = 6.0
    width0: float = 0.0
    width1: float = 1.0
    depth0: float = 0.0
    depth1: float = 0.0
    depth2: float = 0.25
    limit0: float = 30.0
    limit1: float = -10.0
    angle_dist: str = "uniform"
    order: str = "raster"
    profile: str = "flat"
    min_width: float = 1.0
    compensate: bool = False
    centroids: bool = True
    pixels: bool = True
    max_segments: int = 10000
    method: str = "surface"
    units: str = "px"
    spacing_mm: float = 1.0
    width_mm: float = 0.0
    depth_um: float = 50.0
    relief_um: float = 200.0

    _ranges = {
        "scale": (0.5, 2.0), "noise": (0.0, 1.0), "bump": (0.0, 1.0), "seed": (0, 2**63 - 1),
        "angle0": (-10.0, 10.0), "angle1": (-10.0, 10.0),
        "length0": (-100.0, 100.0), "length1": (-100.0, 100.0),
        "density0": (-100.0, 100.0), "density1": (-100.0, 100.0),
        "width0": (-100.0, 100.0), "width1": (-100.0, 100.0),
        "depth0": (-10.0, 10.0), "depth1": (-10.0, 10.0), "depth2": (-10.0, 10.0),
        "limit0": (-1000.0, 1000.0), "limit1": (-1000.0, 1000.0),
        "min_width": (0.0, 16.0), "max_segments": (1, 1_000_000),
        "spacing_mm": (0.01, 50.0), "width_mm": (0.0, 10.0), "depth_um": (0.0, 10000.0),
        "relief_um": (1.0, 100000.0),
    }
    _integers = frozenset({"seed", "max_segments"})
    _choices = {"angle_dist": ANGLE_DISTRIBUTIONS, "order": SEED_ORDERS, "profile": PROFILES, "units": UNITS,
                "method": FURROW_METHODS}
    _booleans = ("compensate", "centroids", "pixels")

    def __post_init__(self) -> None:
        for name in self._booleans:
            value = getattr(self, name)
            if isinstance(value, str) and value.lower() in ("true", "false", "1", "0", "yes", "no", "on", "off"):
                object.__setattr__(self, name, value.lower() in ("true", "1", "yes", "on"))
            elif not isinstance(value, bool):
                raise ParameterError(f"FurrowParams.{name} = {value!r} is not a boolean; expected true or false")
        super().__post_init__()
        if self.units == "mm" and self.density0 + self.density1 <= 0:
            raise ParameterError(
                f"FurrowParams.density0 + density1 = {self.density0 + self.density1!r} must be > 0 in units='mm'"
                " (f_density(1) sets the scale)"
            )


# --- Shading (sec. 4.2, 5.3) ------------------------------------------------------------------

LIGHTING_MODELS = ("blinn", "brdf1", "brdf2")
#: The panel's labels of the lighting models, in the thesis's order (sec. 5.1 (8)).
LIGHTING_LABELS = {"brdf1": "BRDF1", "brdf2": "BRDF2", "blinn": "Use parameters below (Blinn)"}


@dataclass(frozen=True, kw_only=True)
class ShadingParams(_Validated):
    """Skin material: Blinn with the melanin/blood colour model (eq. 4.12, 5.7) or a measured BRDF."""

    lighting: str = "blinn"
    melanin: float = 0.2
    blood: float = 0.5
    specular: float = 0.2
    shininess: float = 100.0

    _ranges = {"melanin": (0.0, 1.0), "blood": (0.0, 1.0), "specular": (0.0, 1.0), "shininess": (0.0, 128.0)}
    _choices = {"lighting": LIGHTING_MODELS}
