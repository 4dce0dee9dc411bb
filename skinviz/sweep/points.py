"""The points of a sweep: expansion of the axes (grid or seeded random draws) into resolved
projects, and their stable content-addressed ids and folder names."""
from __future__ import annotations

import hashlib
import itertools
import json
import math
import random
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from skinviz.params import ParameterError
from skinviz.project import Project, ProjectError, open_target
from skinviz.settings import apply_settings
from skinviz.sweep.spec import Sweep, _round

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


def _resolve(sweep: Sweep, values: dict[str, Any], cache: dict[str, Project]) -> Project:
    base = str(values.get("base", sweep.base))
    if base not in cache:
        target = base
        p = Path(base)
        if not p.is_absolute() and (Path(sweep.base_dir) / p).exists():
            target = str(Path(sweep.base_dir) / p)
        cache[base] = open_target(target)
    items = list(sweep.settings) + [f"{k}={_value_text(v)}" for k, v in values.items() if k != "base"]
    return apply_settings(cache[base], items)


def _project_doc(project: Project) -> dict[str, Any]:
    doc = project.to_dict()
    if project.mesh_path is not None:
        doc["mesh"] = {"path": str(project.resolved_mesh_path().resolve())}
    return doc


def _sample_values(sweep: Sweep) -> list[dict[str, Any]]:
    names = list(sweep.axes)
    if sweep.sampling == "grid":
        return [dict(zip(names, combo)) for combo in itertools.product(*(sweep.axes[n] for n in names))]
    rng = random.Random(sweep.seed)
    out = []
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
        out.append(v)
    return out


def expand_points(sweep: Sweep) -> list[Point]:
    """Every point of the sweep (grid order, or the seeded random draws), duplicates removed."""
    cache: dict[str, Project] = {}
    extra = {"render": sweep.render, "metrics": sweep.metrics}
    points: dict[str, Point] = {}
    for values in _sample_values(sweep):
        try:
            project = _resolve(sweep, values, cache)
        except (ParameterError, ProjectError, ValueError, TypeError) as exc:
            pid = point_id({"base": values.get("base", sweep.base), "settings": list(sweep.settings),
                            "values": {k: _value_text(v) for k, v in values.items()}}, extra)
            points.setdefault(pid, Point(values, pid, f"{_label(values)}--{pid}", None, None,
                                         f"{type(exc).__name__}: {exc}"))
            continue
        doc = _project_doc(project)
        pid = point_id(doc, extra)
        points.setdefault(pid, Point(values, pid, f"{_label(values)}--{pid}", doc, project.base_dir))
    return list(points.values())
