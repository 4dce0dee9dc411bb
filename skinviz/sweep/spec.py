"""The sweep file: TOML loading and validation into a :class:`Sweep` (the format is in
:mod:`skinviz.sweep`'s docstring)."""
from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from skinviz.errors import SkinvizError
from skinviz.files import read_input_file
from skinviz.numbers import MAX_DIGITS, HugeInteger, check_number, is_number
from skinviz.params import DISPLAY_MODES, PROJECT_SECTIONS, RENDER_SIZE_RANGE, RENDER_ZOOM_RANGE

OUTPUT_KINDS = ("height", "height0", "normal", "metrics")
RENDER_MODES = DISPLAY_MODES
_SECTIONS = PROJECT_SECTIONS
#: Most values one axis may have (the whole grid's limit is ``max_points`` of the run).
AXIS_LIMIT = 1_000_000
#: Largest magnitude of a range's or a distribution's bounds and step (no parameter's range is wider).
AXIS_BOUND = 1e15


class SweepError(SkinvizError, ValueError):
    """A malformed sweep file or sweep folder (the message says what and where)."""


# ------------------------------------------------------------------------------ sweep file ---

@dataclass(frozen=True)
class Sweep:
    """A parsed sweep file.

    Attributes
    ----------
    base : str
        Target of :func:`skinviz.project.open_target` (relative paths resolved against ``base_dir``).
    settings : tuple of str
        Fixed ``name=value`` overrides.
    axes : dict of str to tuple
        Axis name -> its values (grid) or a sampler spec ``{"low":, "high":, ...}`` (random).
    outputs : tuple of str
    sampling : 'grid' or 'random'
    samples, seed : int
        Random sampling only.
    render, metrics : dict
        Options of the render and metric outputs.
    base_dir : str
        Folder of the sweep file.
    source : str
        The sweep file's name, for messages.
    """

    base: str = "hand"
    settings: tuple[str, ...] = ()
    axes: dict[str, Any] = field(default_factory=dict)
    outputs: tuple[str, ...] = ("height", "metrics")
    sampling: str = "grid"
    samples: int = 0
    seed: int = 0
    render: dict[str, Any] = field(default_factory=dict)
    metrics: dict[str, Any] = field(default_factory=dict)
    base_dir: str = "."
    source: str = "sweep"


#: Largest sweep file read (a sweep file is a few lines; a device or an endless pipe is refused).
MAX_SWEEP_BYTES = 4 * 2**20


def load_sweep(path: str | os.PathLike[str]) -> Sweep:
    """Read and validate a sweep file (TOML); FIFOs, devices and folders are refused unopened."""
    import tomllib

    path = Path(path)
    data = read_input_file(path, what="sweep file", error=SweepError, limit=MAX_SWEEP_BYTES)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise SweepError(f"{path}:{line}: not a sweep file: byte {exc.start} is not UTF-8 text") from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(f"{path}: not valid TOML ({exc})") from exc
    except (ValueError, OverflowError, RecursionError):  # an integer past Python's digit limit, nesting
        raise SweepError(f"{path}: {_huge_literal(text)}") from None
    return parse_sweep(doc, base_dir=str(path.resolve().parent), source=str(path))


def _huge_literal(text: str) -> str:
    """Where ``text`` has an integer too long to read, for the message."""
    for lineno, line in enumerate(text.splitlines(), 1):
        m = re.search(r"[0-9][0-9_]{%d,}" % MAX_DIGITS, line)
        if m:
            key = re.match(r"\s*([^=\s]+)\s*=", line)
            name = f" {key.group(1)!r}:" if key else ""
            return (f"line {lineno}:{name} an integer of {len(m.group(0).replace('_', ''))} digits; no parameter"
                    " takes such a number")
    return "not readable as TOML (a value is too long or nested too deeply)"


def _finite(v: Any) -> bool:
    """Whether ``v`` is a number and finite (an int of any size is; a huge one is refused by range)."""
    return is_number(v) and not isinstance(v, HugeInteger) and (not isinstance(v, float) or math.isfinite(v))


def _num(v: Any, what: str) -> float:
    """``v`` as a finite float of moderate size (axis bounds, steps), or :class:`SweepError`."""
    if not is_number(v) or isinstance(v, HugeInteger):
        raise SweepError(f"{what}: expected a number, got {v!r}")
    try:
        x = float(v)
    except OverflowError:
        x = math.inf
    if not math.isfinite(x) or abs(x) > AXIS_BOUND:
        raise SweepError(f"{what}: {v!r} is not a finite number within +-{AXIS_BOUND:g}")
    return x


def _round(x: float) -> float:
    return float(f"{x:.12g}")


def _axis_values(name: str, spec: Any, source: str, sampling: str) -> Any:
    where = f"{source}: axis {name!r}"
    if isinstance(spec, list):
        if not spec:
            raise SweepError(f"{where} has no values")
        return tuple(tuple(v) if isinstance(v, list) else v for v in spec)
    if not isinstance(spec, dict):
        if isinstance(spec, (int, float, str, bool)):
            return (spec,)
        raise SweepError(f"{where}: expected a list, a range {{start, stop, step}}, {{linspace = [a, b, n]}} or"
                         f" {{low, high}}; got {spec!r}")
    keys = set(spec)
    if "linspace" in keys or keys == {"start", "stop", "num"}:
        if "linspace" in keys:
            if keys != {"linspace"} or not isinstance(spec["linspace"], list) or len(spec["linspace"]) != 3:
                raise SweepError(f"{where}: linspace must be [start, stop, count]")
            a, b, n = spec["linspace"]
        else:
            a, b, n = spec["start"], spec["stop"], spec["num"]
        if not isinstance(n, int) or isinstance(n, bool) or n < 1:
            raise SweepError(f"{where}: linspace count must be a positive integer, got {n!r}")
        if n > AXIS_LIMIT:
            raise SweepError(f"{where}: linspace has {n} values, more than the {AXIS_LIMIT} an axis may have")
        if not all(_finite(v) for v in (a, b)):
            raise SweepError(f"{where}: linspace needs finite numbers start and stop, got {a!r}, {b!r}")
        return tuple(_round(v) for v in np.linspace(_num(a, f"{where}: linspace"), _num(b, f"{where}: linspace"), n))
    if keys <= {"start", "stop", "step"} and {"start", "stop"} <= keys:
        a, b, st = spec["start"], spec["stop"], spec.get("step", 1)
        if not all(is_number(v) for v in (a, b, st)) or st == 0:
            raise SweepError(f"{where}: range needs numeric start, stop and a non-zero step; got {spec!r}")
        if not all(_finite(v) for v in (a, b, st)):
            raise SweepError(f"{where}: range needs finite numbers; got {spec!r}")
        fa, fb, fs = (_num(v, f"{where}: range") for v in (a, b, st))
        count = (fb - fa) / fs
        if count < 0:
            raise SweepError(f"{where}: range from {a} to {b} by {st} is empty")
        if not math.isfinite(count) or count + 1 > AXIS_LIMIT:
            shown = f"{math.floor(count) + 1}" if math.isfinite(count) else "too many"
            raise SweepError(f"{where}: range has {shown} values, more than the {AXIS_LIMIT} an axis may have;"
                             f" use a larger step")
        n = int(math.floor(count + 1e-9)) + 1
        if all(isinstance(v, int) for v in (a, b, st)):
            return tuple(a + k * st for k in range(n))
        return tuple(_round(fa + k * fs) for k in range(n))
    if {"low", "high"} <= keys <= {"low", "high", "log", "integer"}:
        if sampling != "random":
            raise SweepError(f"{where}: {{low, high}} is a distribution; it needs sampling = \"random\"")
        lo, hi = spec["low"], spec["high"]
        if not (is_number(lo) and is_number(hi)) or _num(lo, f"{where}: low") > _num(hi, f"{where}: high"):
            raise SweepError(f"{where}: needs numbers low <= high, got {spec!r}")
        if spec.get("log") and lo <= 0:
            raise SweepError(f"{where}: log sampling needs low > 0")
        return {"low": lo, "high": hi, "log": bool(spec.get("log", False)), "integer": bool(spec.get("integer", False))}
    raise SweepError(f"{where}: unknown form {spec!r}; expected a list, {{start, stop, step}}, {{linspace = [a, b, n]}}"
                     f" or {{low, high}}")


#: The ``[render]`` options: name -> (count of numbers or None for a bool, what it is).
RENDER_OPTIONS = {"size": (2, "width and height in pixels"), "view": (2, "azimuth and elevation in degrees"),
                  "light": (3, "direction towards the light x, y, z"), "background": (3, "colour r, g, b"),
                  "zoom": (1, "camera zoom"), "parallel": (None, "orthographic camera"),
                  "only_edited": (None, "edit mode: only the edited vectors")}


def _check_render(render: dict[str, Any], source: str) -> None:
    """Refuse unknown ``[render]`` keys and values that would fail (or give a black image) in every point."""
    bad = sorted(set(render) - set(RENDER_OPTIONS))
    if bad:
        raise SweepError(f"{source}: unknown [render] options {', '.join(bad)}; known: "
                         + ", ".join(f"{k} ({w})" for k, (_n, w) in RENDER_OPTIONS.items()))
    for k, v in render.items():
        n, what = RENDER_OPTIONS[k]
        where = f"{source}: [render] {k} = {v!r}"
        if n is None:
            if not isinstance(v, bool):
                raise SweepError(f"{where}: expected true or false ({what})")
            continue
        vals = [v] if n == 1 else v
        if (not isinstance(vals, list) or len(vals) != n
                or not all(_finite(x) for x in vals)):
            raise SweepError(f"{where}: expected {'a number' if n == 1 else f'{n} finite numbers'} ({what})")
        if k == "size":
            lo, hi = RENDER_SIZE_RANGE
            if not all(isinstance(x, int) and lo <= x <= hi for x in vals):
                raise SweepError(f"{where}: width and height must be integers from {lo} to {hi}")
        elif k == "zoom" and not RENDER_ZOOM_RANGE[0] <= v <= RENDER_ZOOM_RANGE[1]:
            raise SweepError(f"{where}: expected a number from {RENDER_ZOOM_RANGE[0]:g} to {RENDER_ZOOM_RANGE[1]:g}")
        elif k in ("view", "light", "background", "zoom") and not all(abs(x) <= AXIS_BOUND for x in vals):
            raise SweepError(f"{where}: expected numbers within +-{AXIS_BOUND:g} ({what})")
        elif k == "light" and math.hypot(*vals) < 1e-12:
            raise SweepError(f"{where}: expected a non-zero direction")


#: The ``[metrics]`` options' ranges: name -> (low, high, integer, low excluded).
METRICS_RANGES = {"threshold": (0.0, 1.0, False, True), "sigma": (0.0, 100.0, False, True),
                  "rho": (0.0, 100.0, False, True), "merge_px": (0.0, 1000.0, False, False),
                  "prune_px": (0.0, 1000.0, False, False), "border_px": (0, 1000, True, False),
                  "min_cell_px": (0, 10**6, True, False), "max_spacing": (0.0, 1e6, False, True),
                  "max_samples": (1, 10**7, True, False), "solidity_min": (0.0, 1.0, False, False),
                  "quad_min": (0.0, 1.0, False, False), "tri_max": (0.0, 1.0, False, False)}


def _check_metrics(metrics: dict[str, Any], source: str) -> None:
    """Refuse ``[metrics]`` values that are not finite numbers in their range (``threshold`` may be
    ``"otsu"``)."""
    for k, v in metrics.items():
        if k == "threshold" and v == "otsu":
            continue
        if k in METRICS_RANGES:
            lo, hi, integer, lo_open = METRICS_RANGES[k]
            check_number(v, f"{source}: [metrics] {k}", lo, hi, integer=integer, lo_open=lo_open, error=SweepError)


def parse_sweep(doc: dict[str, Any], *, base_dir: str = ".", source: str = "sweep") -> Sweep:
    """A :class:`Sweep` from the TOML document ``doc`` (see the module docstring)."""
    known = {"base", "set", "outputs", "sampling", "samples", "seed", "axes", "render", "metrics"}
    extra = sorted(set(doc) - known)
    if extra:
        raise SweepError(f"{source}: unknown keys {', '.join(extra)}; known: {', '.join(sorted(known))}")
    base = doc.get("base", "hand")
    if not isinstance(base, str):
        raise SweepError(f"{source}: base must be a string (part, preset, project or mesh file)")
    settings = doc.get("set", [])
    if isinstance(settings, str):
        settings = [settings]
    if not isinstance(settings, list) or not all(isinstance(s, str) and "=" in s for s in settings):
        raise SweepError(f"{source}: set must be a list of \"name=value\" strings")
    outputs = doc.get("outputs", ["height", "metrics"])
    if isinstance(outputs, str):
        outputs = [outputs]
    if not isinstance(outputs, list) or not outputs:
        raise SweepError(f"{source}: outputs must be a non-empty list, e.g. outputs = [\"height\", \"metrics\"]")
    for o in outputs:
        if o in OUTPUT_KINDS:
            continue
        if isinstance(o, str) and o.startswith("render:") and o.split(":", 1)[1] in RENDER_MODES:
            continue
        raise SweepError(f"{source}: unknown output {o!r}; outputs are {', '.join(OUTPUT_KINDS)} and"
                         f" render:MODE with MODE one of {', '.join(RENDER_MODES)}")
    sampling = doc.get("sampling", "grid")
    if sampling not in ("grid", "random"):
        raise SweepError(f"{source}: sampling = {sampling!r}; expected \"grid\" or \"random\"")
    samples = doc.get("samples", 0)
    seed = doc.get("seed", 0)
    if sampling == "grid" and ({"samples", "seed"} & set(doc)):
        given = " and ".join(k for k in ("samples", "seed") if k in doc)
        raise SweepError(f"{source}: {given} apply to sampling = \"random\" only; remove them or set"
                         f" sampling = \"random\" (a grid runs every combination; seed a pattern with the"
                         f" furrows.seed axis or set)")
    if sampling == "random" and (not isinstance(samples, int) or isinstance(samples, bool) or samples < 1):
        raise SweepError(f"{source}: random sampling needs samples = a positive integer")
    if not isinstance(seed, int) or isinstance(seed, bool):
        raise SweepError(f"{source}: seed must be an integer")
    axes_doc = doc.get("axes", {})
    if not isinstance(axes_doc, dict):
        raise SweepError(f"{source}: [axes] must be a table")
    flat: dict[str, Any] = {}
    for k, v in axes_doc.items():  # `furrows.scale = [...]` unquoted is a TOML sub-table
        if k in _SECTIONS and isinstance(v, dict):
            flat.update({f"{k}.{kk}": vv for kk, vv in v.items()})
        else:
            flat[str(k)] = v
    axes = {k: _axis_values(k, v, source, sampling) for k, v in flat.items()}
    render = doc.get("render", {})
    metrics = doc.get("metrics", {})
    if not isinstance(render, dict) or not isinstance(metrics, dict):
        raise SweepError(f"{source}: [render] and [metrics] must be tables")
    _check_render(render, source)
    if metrics:
        import inspect

        from skinviz.analysis.metrics import pattern_metrics

        ok = set(inspect.signature(pattern_metrics).parameters) - {"height", "field1", "field2", "masks",
                                                                    "segments", "ids", "periodic",
                                                                    "region", "texel_size_mm"}
        bad = sorted(set(metrics) - ok)
        if bad:
            raise SweepError(f"{source}: unknown [metrics] options {', '.join(bad)}; known: {', '.join(sorted(ok))}")
        _check_metrics(metrics, source)
    return Sweep(base=base, settings=tuple(settings), axes=axes, outputs=tuple(dict.fromkeys(outputs)),
                 sampling=sampling, samples=int(samples), seed=int(seed), render=dict(render),
                 metrics=dict(metrics), base_dir=base_dir, source=source)
