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


class ParameterError(ValueError):
    """A parameter outside its documented range, or of the wrong kind."""


def check_range(owner: str, name: str, value: Any, lo: float, hi: float, *, integer: bool = False) -> None:
    """Raise :class:`ParameterError` unless ``lo <= value <= hi`` (and finite; integral if asked)."""
    kind = "an integer" if integer else "a number"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(f"{owner}.{name} = {value!r} is not {kind}; expected {kind} in [{lo}, {hi}]")
    if integer and not float(value).is_integer():
        raise ParameterError(f"{owner}.{name} = {value!r} is not an integer; expected an integer in [{lo}, {hi}]")
    if not math.isfinite(value) or not (lo <= value <= hi):
        raise ParameterError(f"{owner}.{name} = {value!r} is out of range [{lo}, {hi}]")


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
        for name, (lo, hi) in self._ranges.items():
            check_range(owner, name, getattr(self, name), lo, hi, integer=name in self._integers)
        for name, choices in self._choices.items():
            check_choice(owner, name, getattr(self, name), choices)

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


# --- Direction fields (sec. 3.1) -------------------------------------------------------------

WEIGHT_RANGE = (0.0, 10.0)
MAGNITUDE_RANGE = (0.0, 2.0)

INTERPOLATION_METHODS = ("inverse_distance", "geodesic_heat", "geodesic_exact", "harmonic")


@dataclass(frozen=True, kw_only=True)
class InterpolationParams(_Validated):
    """How the edited vectors are spread over the mesh.

    method
        ``inverse_distance`` (eq. 3.1 on Euclidean distance, the thesis), ``geodesic_heat``
        (eq. 3.1's weights on heat-method geodesic distance), ``geodesic_exact`` (on exact
        geodesics), ``harmonic`` (cotangent-Laplacian harmonic interpolation).
    power
        Exponent of the distance in the inverse-distance weights; the thesis uses 1.
    heat_time
        Heat-method time step as a multiple of the squared mean edge length (libigl's default 1).
    """

    method: str = "inverse_distance"
    power: float = 1.0
    heat_time: float = 1.0

    _ranges = {"power": (0.25, 8.0), "heat_time": (0.01, 100.0)}
    _choices = {"method": INTERPOLATION_METHODS}


# --- Texture space (sec. 3.2) -----------------------------------------------------------------

PROJECTIONS = ("planar", "cylindrical", "lscm")


@dataclass(frozen=True, kw_only=True)
class ProjectionParams(_Validated):
    """Mapping of the mesh to the texel grid.

    kind
        ``planar`` (along ``axis``), ``cylindrical`` (about ``axis`` through ``center``), or
        ``lscm`` (libigl least-squares conformal map: no planar-projection distortion at the sides).
    axis
        Projection direction (planar: towards the viewer) or cylinder axis, in model coordinates.
    center
        A point on the cylinder axis (cylindrical only).
    resolution
        Texels along the longer side of the grid (64 to 8192).
    margin
        Empty texels kept around the mesh on each side (not across a periodic seam).
    """

    kind: str = "planar"
    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    center: tuple[float, float, float] = (0.0, 0.0, 0.0)
    resolution: int = 512
    margin: int = 4

    _ranges = {"resolution": (64, 8192), "margin": (0, 256)}
    _integers = frozenset({"resolution", "margin"})
    _choices = {"kind": PROJECTIONS}

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("axis", "center"):
            v = getattr(self, name)
            if len(v) != 3 or not all(isinstance(c, (int, float)) and math.isfinite(c) for c in v):
                raise ParameterError(f"ProjectionParams.{name} = {v!r} must be three finite numbers")
            object.__setattr__(self, name, tuple(float(c) for c in v))
        if math.hypot(*self.axis) < 1e-12:
            raise ParameterError(f"ProjectionParams.axis = {self.axis!r} is the zero vector; give a direction")
        if 2 * self.margin >= self.resolution // 2:
            raise ParameterError(
                f"ProjectionParams.margin = {self.margin} leaves no room at resolution {self.resolution};"
                f" expected margin < {self.resolution // 4}"
            )


# --- Furrows (sec. 3.3, functions 5.1-5.6) -----------------------------------------------------
# Owned by the rasterizer stage (skinviz.furrows); extended there.


@dataclass(frozen=True, kw_only=True)
class FurrowParams(_Validated):
    """Parameters of the furrow rasterizer (thesis sec. 3.3 and 5.2).

    scale : k_scale, 0.5 to 2 (eq. 5.2-5.4).  noise : k_noise, 0 to 1 (step 9).
    bump : k_bump, 0 to 1 (eq. 4.10).  seed : random seed of the pattern.
    """

    scale: float = 1.0
    noise: float = 0.0
    bump: float = 0.5
    seed: int = 0

    _ranges = {"scale": (0.5, 2.0), "noise": (0.0, 1.0), "bump": (0.0, 1.0), "seed": (0, 2**63 - 1)}
    _integers = frozenset({"seed"})


# --- Shading (sec. 4.2, 5.3) ------------------------------------------------------------------

LIGHTING_MODELS = ("blinn", "brdf1", "brdf2")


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
