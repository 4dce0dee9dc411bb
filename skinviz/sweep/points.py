"""The points of a sweep: expansion of the axes (grid or seeded random draws) into resolved
projects, and their stable content-addressed ids and folder names."""
from __future__ import annotations

import hashlib
import itertools
import json
import math
import random
import re
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Iterator

from skinviz.errors import SkinvizError, error_message
from skinviz.params import ParameterError
from skinviz.project import Project, ProjectError, open_target
from skinviz.settings import apply_settings, key_in, parameter_key, parse_value
from skinviz.sweep.spec import Sweep, SweepError, _round

#: Most points a sweep runs unless told more (``max_points``, ``skinviz sweep --max-points``).
MAX_POINTS = 10_000

_NAME_OK = re.compile(r"[^A-Za-z0-9.=+,_-]+")


@dataclass(frozen=True)
class Point:
    """One point of a sweep.

    ``values`` are the axis values; ``project`` the resolved project document (``None`` when the
    values do not make a valid project, then ``error`` says why); ``id`` and ``name`` (the folder
    name, ``<label>--<id>``) are stable functions of the parameters.
    """

    values: dict[str, Any]
    id: str
    name: str
    project: dict[str, Any] | None
    base_dir: str | None
    error: str | None = None


def _canonical(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=True, default=str)


def point_id(project_doc: dict[str, Any], extra: dict[str, Any] | None = None) -> str:
    """First 16 hex digits of the SHA-256 of the canonical JSON of the project (and ``extra``)."""
    return hashlib.sha256(_canonical({"project": project_doc, "extra": extra or {}}).encode()).hexdigest()[:16]


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, (tuple, list)):
        return ",".join(_fmt(x) for x in v)
    return str(v)


def _label(values: dict[str, Any]) -> str:
    parts = [f"{k.split('.')[-1]}={_fmt(v)}" for k, v in values.items()]
    text = _NAME_OK.sub("_", "_".join(parts)).strip("._") or "point"
    return text[:80]


def _value_text(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (tuple, list)):
        return ",".join(_value_text(x) for x in v)
    if isinstance(v, float):
        return repr(v)
    return str(v)


def _open_base(sweep: Sweep, base: str, cache: dict[str, Project]) -> Project:
    if base not in cache:
        target = base
        p = Path(base)
        if not p.is_absolute() and (Path(sweep.base_dir) / p).exists():
            target = str(Path(sweep.base_dir) / p)
        project = open_target(target)
        if project.mesh_path is not None and not project.resolved_mesh_path().is_file():
            raise ProjectError(f"{project.mesh_path}: no such mesh file")
        cache[base] = project
    return cache[base]


def _resolve(sweep: Sweep, values: dict[str, Any], cache: dict[str, Project]) -> Project:
    base = _open_base(sweep, str(values.get("base", sweep.base)), cache)
    items = list(sweep.settings) + [f"{k}={_value_text(v)}" for k, v in values.items() if k != "base"]
    project = apply_settings(base, items)
    if project.furrows.method == "surface":  # the surface method's parameters (mesh limits are checked per point)
        from skinviz.wrinkles.surface import SurfaceFurrowParams

        SurfaceFurrowParams.from_furrows(project.furrows)
    elif project.furrows.units == "px":  # work limits of the generate (in mm they need the texture's texel size)
        from skinviz.wrinkles.furrows import core_params

        core_params(project.furrows)
    return project


def _typed_values(project: Project, values: dict[str, Any]) -> dict[str, Any]:
    """The axis values as the project holds them, i.e. through each parameter's type (``1`` of a
    float parameter is ``1.0``), so that equal parameters have equal values, labels and ids."""
    out = {}
    for k, v in values.items():
        if k != "base":
            section, key = parameter_key(project, k)
            v = getattr(getattr(project, section), key)
        out[k] = v
    return out


def _check_names(sweep: Sweep, cache: dict[str, Project]) -> None:
    """Refuse, before any expansion, a base that does not open, a bad ``set`` and axis names that
    are no parameter (:class:`SweepError`, naming the file and the axis)."""
    src = sweep.source
    bases = sweep.axes.get("base", (sweep.base,))
    if isinstance(bases, dict):  # a distribution over bases is refused when the points are made
        bases = (sweep.base,)
    unloadable: dict[str, str] = {}
    names = list(dict.fromkeys(str(b) for b in bases))
    for b in names:
        try:
            project = _open_base(sweep, b, cache)
        except (SkinvizError, OSError) as exc:
            raise SweepError(f"{src}: base {b!r}: {error_message(exc)}") from None
        if project.mesh_path is not None:
            try:
                with warnings.catch_warnings():  # its warnings come with the points that use it
                    warnings.simplefilter("ignore")
                    project.load_mesh()
            except (SkinvizError, OSError, MemoryError) as exc:
                unloadable.setdefault(b, error_message(exc))
        try:
            apply_settings(project, list(sweep.settings))
        except (ParameterError, ProjectError, ValueError, TypeError) as exc:
            raise SweepError(f"{src}: set: {error_message(exc)}") from None
        seen: dict[tuple[str, str], str] = {}
        for name in sweep.axes:
            if name == "base":
                continue
            try:
                section, key = parameter_key(project, name, what="axis")
            except ParameterError as exc:
                raise SweepError(f"{src}: {exc}") from None
            if not key_in(getattr(project, section), key):
                raise SweepError(f"{src}: axis {name!r}: {section} has no parameter {key!r}; see `skinviz params`")
            if (section, key) in seen:
                raise SweepError(f"{src}: axes {seen[section, key]!r} and {name!r} both name {section}.{key};"
                                 " keep one axis per parameter")
            seen[section, key] = name
    if names and len(unloadable) == len(names):  # every point would fail: refuse up front (on a base
        b = names[0]                              # axis with good bases too, a bad one's points fail alone)
        raise SweepError(f"{src}: base {b!r}: its mesh cannot be loaded: {unloadable[b]}")


def count_points(sweep: Sweep) -> int:
    """How many points the sweep's axes make (before duplicates are removed), without making them."""
    if sweep.sampling == "random":
        return sweep.samples
    return math.prod(len(v) for v in sweep.axes.values())


def _project_doc(project: Project) -> dict[str, Any]:
    doc = project.to_dict()
    if project.mesh_path is not None:
        doc["mesh"] = {"path": str(project.resolved_mesh_path().resolve())}
    return doc


def _sample_values(sweep: Sweep) -> Iterator[dict[str, Any]]:
    names = list(sweep.axes)
    if sweep.sampling == "grid":
        for combo in itertools.product(*(sweep.axes[n] for n in names)):
            yield dict(zip(names, combo))
        return
    rng = random.Random(sweep.seed)
    for _ in range(sweep.samples):
        v: dict[str, Any] = {}
        for n in names:
            spec = sweep.axes[n]
            if isinstance(spec, dict):
                lo, hi = spec["low"], spec["high"]
                if spec["integer"]:
                    x: Any = rng.randint(int(math.ceil(lo)), int(math.floor(hi)))
                elif spec["log"]:
                    x = _round(math.exp(rng.uniform(math.log(lo), math.log(hi))))
                else:
                    x = _round(rng.uniform(lo, hi))
            else:
                x = spec[rng.randrange(len(spec))]
            v[n] = x
        yield v


def expand_points(sweep: Sweep, *, max_points: int | None = MAX_POINTS, strict: bool = True) -> list[Point]:
    """Every point of the sweep (grid order, or the seeded random draws), duplicates removed.

    Parameters
    ----------
    sweep : Sweep
    max_points : int or None
        Refuse (:class:`SweepError`) a sweep of more points than this, counted before any is made.
    strict : bool
        Refuse a sweep with any invalid point (a value out of range, a base that does not open):
        the message counts them and says why the first is invalid. Else such points are returned
        with ``project = None`` and ``error`` set (``skinviz sweep --list`` shows them).
    """
    n = count_points(sweep)
    if max_points is not None and n > max_points:
        sizes = " x ".join(f"{k} {len(v)}" for k, v in sweep.axes.items()) if sweep.sampling == "grid" else \
            f"samples = {n}"
        raise SweepError(f"{sweep.source}: the sweep has {n} points ({sizes}), more than the limit of {max_points};"
                         f" narrow the axes, or raise the limit (--max-points {n}) to run them all")
    cache: dict[str, Project] = {}
    _check_names(sweep, cache)
    extra = {"render": sweep.render, "metrics": sweep.metrics}
    points: dict[str, Point] = {}
    invalid: list[Point] = []
    for values in _sample_values(sweep):
        try:
            project = _resolve(sweep, values, cache)
        except (ParameterError, ProjectError, ValueError, TypeError) as exc:
            pid = point_id({"base": values.get("base", sweep.base), "settings": list(sweep.settings),
                            "values": {k: _value_text(v) for k, v in values.items()}}, extra)
            bad = Point(values, pid, f"{_label(values)}--{pid}", None, None, error_message(exc))
            invalid.append(bad)
            points.setdefault(pid, bad)
            continue
        values = _typed_values(project, values)
        doc = _project_doc(project)
        pid = point_id(doc, extra)
        points.setdefault(pid, Point(values, pid, f"{_label(values)}--{pid}", doc, project.base_dir))
    if strict and invalid:
        first = invalid[0]
        where = ", ".join(f"{k}={_fmt(v)}" for k, v in first.values.items())
        raise SweepError(f"{sweep.source}: {len(invalid)} of {n} points are invalid, nothing was run; the first"
                         f" ({where}): {first.error}")
    return list(points.values())


def _split_filter(text: str) -> list[tuple[str, str]]:
    """``furrows.scale=1.5,seed=2`` -> ``[("furrows.scale", "1.5"), ("seed", "2")]`` (a piece without
    ``=`` continues the previous value: ``axis=0,0,1``)."""
    out: list[list[str]] = []
    for piece in text.split(","):
        if "=" in piece or not out:
            name, _, value = piece.partition("=")
            if not name.strip() or "=" not in piece:
                raise SweepError(f"--only {text!r}: expected NAME=VALUE[,NAME=VALUE...], e.g. --only scale=1.5,seed=2")
            out.append([name.strip(), value.strip()])
        else:
            out[-1][1] += "," + piece.strip()
    return [(a, b) for a, b in out]


def _same(a: Any, b: Any) -> bool:
    return _canonical(a) == _canonical(b)


def select_points(sweep: Sweep, points: list[Point], only: Iterable[str]) -> list[Point]:
    """The points that match any of the filters ``only`` (``NAME=VALUE[,NAME=VALUE...]``: every
    pair must hold; names as for ``--set`` or ``base``; values through the parameter's type, so
    ``scale=1`` matches ``scale = 1.0``). :class:`SweepError` for a filter that is no parameter,
    whose value is out of range, or that matches no point."""
    only = list(only)
    if not only:
        return points
    ref = Project()
    tests = []
    for text in only:
        pairs = []
        for name, value in _split_filter(text):
            if name == "base":
                pairs.append((None, None, value))
                continue
            try:
                section, key = parameter_key(ref, name, item=text, what="--only")
                typed = getattr(getattr(ref, section).replace(**{key: parse_value(value)}), key)
            except ParameterError as exc:
                msg = str(exc) if str(exc).startswith("--only") else f"--only {text!r}: {exc}"
                raise SweepError(msg) from None
            pairs.append((section, key, typed))
        tests.append(pairs)

    def match(p: Point, pairs) -> bool:
        if p.project is None:
            return False
        for section, key, typed in pairs:
            if section is None:
                if str(p.values.get("base", sweep.base)) != typed:
                    return False
            elif not _same(p.project[section][key], typed):
                return False
        return True

    chosen = [p for p in points if any(match(p, pairs) for pairs in tests)]
    if not chosen:
        raise SweepError(f"--only {' / '.join(only)} matches none of the {len(points)} points of {sweep.source};"
                         " `skinviz sweep FILE -o DIR --list` prints them")
    return chosen
