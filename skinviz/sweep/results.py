"""The results table of a sweep folder (a pandas DataFrame, written as CSV / Parquet by
:mod:`skinviz.sweep.reports`) with its data dictionary ``columns.json``, and :func:`load`.

The table covers every finished or failed point in the folder (not only the latest grid): its
``grid`` column names the sweep definition each point last ran under (``grids.json`` keeps the
definitions, keyed by a hash of the definition). Parameters are columns of full dotted names
(``furrows.scale``), metrics keep :func:`~skinviz.analysis.metrics.pattern_metrics`'s names,
``stat.*`` the rasterizer's statistics, ``time.*`` timings (s) and ``image.*`` the points' image
files (relative to the folder). ``columns.json`` gives each column's kind, unit and description,
and says which are swept, empty (all NaN) or constant: such columns are kept, not dropped.
"""
from __future__ import annotations

import functools
import hashlib
import json
import math
import os
import re
import time
from pathlib import Path
from typing import Any, Iterable

from skinviz.project import atomic_write_bytes
from skinviz.sweep.points import Point, _fmt
from skinviz.sweep.spec import SweepError

SHEET_LIMIT = 400
#: Most lines one plot panel draws (the other axes' combinations beyond it are named in the title).
PLOT_LINES = 10
#: Most contact sheets (pairs of swept axes) a report writes.
SHEET_PAIRS = 10
#: The images of a point, in the order the contact sheet and the report prefer them.
IMAGE_FILES = ("height.png", "height0.png", "normal.png")

_META = {
    "point": "the point's folder name under points/ (label--id)",
    "id": "the point's id: SHA-256 (16 hex digits) of its resolved project and options",
    "status": "done, failed or pending (in the latest grid, not run)",
    "error": "why the point failed (failed/<point>.json has the traceback)",
    "grid": "the sweep definition the point last ran under (file name@hash; grids.json has it); "
            "run:<id> when that definition was not recorded",
    "run": "the id of the run that computed (or failed) the point",
    "finished": "when the point was finished or failed (UTC, ISO 8601)",
    "in_latest_grid": "the point belongs to the latest sweep definition run or reported on this folder",
}


def _flatten_project(doc: dict[str, Any] | None) -> dict[str, Any]:
    out: dict[str, Any] = {}
    if not doc:
        return out
    mesh = doc.get("mesh", {})
    out["mesh"] = mesh.get("part") or mesh.get("path")
    for section in ("projection", "interpolation", "furrows", "shading"):
        for k, v in doc.get(section, {}).items():
            out[f"{section}.{k}"] = _fmt(v) if isinstance(v, (list, tuple)) else v
    out["constraints"] = len(doc.get("constraints", []))
    return out


@functools.lru_cache(maxsize=256)
def full_name(axis: str) -> str:
    """The full dotted parameter name of a sweep axis (``scale`` -> ``furrows.scale``; ``base`` stays)."""
    if axis == "base":
        return axis
    from skinviz.project import Project
    from skinviz.settings import parameter_key

    try:
        section, key = parameter_key(Project(), axis)
    except Exception:  # an axis of an old sweep that is no parameter now: keep its name
        return axis
    return f"{section}.{key}"


# ------------------------------------------------------------------------------- grids ---

def _grid_key(definition: dict[str, Any]) -> str:
    doc = {k: v for k, v in definition.items() if k not in ("base_dir", "source")}
    text = json.dumps(doc, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:8]


def _read_json(path: Path, default: Any = None) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return default


def _register_grid(out: Path, definition: dict[str, Any], names: Iterable[str]) -> str:
    """Record a sweep definition and its points in ``out/grids.json``; its key."""
    grids = _read_json(out / "grids.json", {}) or {}
    key = _grid_key(definition)
    now = time.time()
    g = grids.get(key) or {"label": f"{Path(str(definition.get('source', 'sweep'))).name}@{key}",
                          "definition": definition, "first": now, "points": []}
    g["points"] = sorted(set(g["points"]) | set(names))
    g["last"] = now
    grids[key] = g
    atomic_write_bytes(out / "grids.json", (json.dumps(grids, indent=1, default=str) + "\n").encode())
    return key


def _latest_entries(out: Path, points: list[Point] | None) -> list[dict[str, Any]]:
    if points is not None:
        return [{"name": p.name, "id": p.id, "values": p.values, "project": p.project} for p in points]
    meta = _read_json(out / "sweep.json", {}) or {}
    return list(meta.get("points", []))


def _iso(t: float | None) -> str | None:
    if t is None:
        return None
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(float(t)))


# ------------------------------------------------------------------------------- table ---

def collect_results(out_dir: str | os.PathLike[str], points: list[Point] | None = None):
    """The results table (pandas DataFrame): one row per point in ``out_dir``.

    Every finished point (``points/*/result.json``) and every failed one (``failed/*.json``) of
    any grid run into the folder, plus the points of the latest grid (``points``, else
    ``sweep.json``) not run yet (status ``pending``). The columns are in the module docstring;
    :func:`column_info` documents them.
    """
    import pandas as pd

    out = Path(out_dir)
    latest = _latest_entries(out, points)
    latest_names = {e["name"] for e in latest}
    grids = _read_json(out / "grids.json", {}) or {}
    grid_of: dict[str, tuple[float, str]] = {}
    for g in grids.values():
        for n in g.get("points", []):
            if n not in grid_of or g.get("last", 0) > grid_of[n][0]:
                grid_of[n] = (g.get("last", 0), g["label"])
    entries: dict[str, dict[str, Any]] = {e["name"]: e for e in latest}
    pdir = out / "points"
    if pdir.is_dir():
        for folder in sorted(pdir.iterdir()):
            if folder.name.startswith(".") or not (folder / "result.json").exists():
                continue
            entries.setdefault(folder.name, {"name": folder.name, "id": folder.name.rsplit("--", 1)[-1]})
    fdir = out / "failed"
    if fdir.is_dir():
        for f in sorted(fdir.glob("*.json")):
            entries.setdefault(f.stem, {"name": f.stem, "id": f.stem.rsplit("--", 1)[-1]})
    rows = []
    for name, e in entries.items():
        row: dict[str, Any] = {"point": name, "id": e["id"], "status": "pending", "error": None, "grid": None,
                               "run": None, "finished": None, "in_latest_grid": name in latest_names}
        values = dict(e.get("values") or {})
        project = e.get("project")
        folder = pdir / name
        fail = fdir / f"{name}.json"
        rec = None
        if (folder / "result.json").exists():
            rec = _read_json(folder / "result.json", {}) or {}
            pdoc = _read_json(folder / "point.json", {}) or {}
            values = pdoc.get("values", values)
            project = pdoc.get("project", project)
            row["status"] = "done"
            row["finished"] = _iso(rec.get("finished"))
        elif fail.exists():
            rec = _read_json(fail, {}) or {}
            values = rec.get("values", values)
            project = rec.get("project", project)
            row["status"] = "failed"
            row["error"] = rec.get("error")
            row["finished"] = _iso(rec.get("time"))
        if rec is not None:
            row["run"] = rec.get("run")
        row["grid"] = grid_of[name][1] if name in grid_of else (f"run:{row['run']}" if row["run"] else None)
        row.update(_flatten_project(project))
        for k, v in values.items():  # the axis values under their full names (pending points have no project)
            row.setdefault(full_name(k), _fmt(v) if isinstance(v, (list, tuple)) else v)
        if row["status"] == "done" and rec is not None:
            row.update({k: (math.nan if v is None else v) for k, v in rec.get("metrics", {}).items()})
            row.update({f"stat.{k}": v for k, v in rec.get("stats", {}).items()})
            row.update({f"time.{k}": v for k, v in rec.get("timings", {}).items()})
            for f in sorted(rec.get("files", [])):
                if f.endswith(".png"):
                    row[f"image.{f[:-4]}"] = f"points/{name}/{f}"
        rows.append(row)
    df = pd.DataFrame(rows, columns=list(_META)) if not rows else pd.DataFrame(rows)
    df = df[_order_columns(list(df.columns))]
    for c in df.columns:  # Parquet wants one type per column
        if df[c].dtype == object:
            kinds = {type(v) for v in df[c] if v is not None and not (isinstance(v, float) and math.isnan(v))}
            if len(kinds) > 1 or (kinds and not kinds <= {str, bool}):
                df[c] = [None if v is None or (isinstance(v, float) and math.isnan(v)) else str(v) for v in df[c]]
    return df


def _kind(name: str) -> str:
    if name in _META:
        return "meta"
    if name in ("base", "mesh", "constraints") or name.split(".", 1)[0] in ("projection", "interpolation",
                                                                             "furrows", "shading"):
        return "parameter"
    for prefix, kind in (("stat.", "statistic"), ("time.", "timing"), ("image.", "image")):
        if name.startswith(prefix):
            return kind
    return "metric"


def _order_columns(cols: list[str]) -> list[str]:
    rank = {"meta": 0, "parameter": 1, "metric": 2, "statistic": 3, "timing": 4, "image": 5}
    meta = [c for c in _META if c in cols]
    rest = [c for c in cols if c not in _META]
    return meta + sorted(rest, key=lambda c: (rank[_kind(c)], rest.index(c)))


_METRIC_TEXT = {
    "region_px": "texels of the surface (the mesh's projection) measured",
    "coverage": "fraction of the surface's texels inside a furrow",
    "endpoints": "furrow ends (skeleton end points) away from the border",
    "t_junctions": "T junctions (a furrow ending on another)",
    "crossings": "X crossings of two furrows",
    "junctions_other": "junctions of more than four branches",
    "orientation_error_mean_deg": "mean angle between the furrows and the expected field direction",
    "orientation_error_p90_deg": "90th percentile of the angle between furrows and field direction",
    "coherence_mean": "mean structure-tensor coherence on the furrows (1 = straight parallel lines)",
    "spacing_px": "median distance between neighbouring furrows",
    "spacing_mm": "median distance between neighbouring furrows",
    "width_px": "mean furrow width (furrow area / centre-line length)",
    "width_half_depth_px": "mean furrow width at half depth",
    "width_half_depth_mm": "mean furrow width at half depth",
    "skeleton_px": "centre-line (skeleton) texels",
    "self_crossings": "crossings of a field's furrows with furrows of the same field",
    "border_ends": "furrow ends on the region's border",
    "touches": "places where furrows of one field touch",
    "topology_exact": "1: junction counts are the exact centre-line topology, 0: from skeletons",
    "cells_count": "closed skin cells between furrows",
    "cells_per_mm2": "skin cells per mm^2 (cell areas with the furrow area shared out)",
    "cell_area_shared_mean_mm2": "mean cell area with the furrow area shared out",
    "diamond_fraction": "fraction of cells that pass the diamond (rhombus) test",
    "relief_std": "standard deviation of the height with its noise (what k_noise changes)",
    "normal_tilt_mean_deg": "mean angle between the normal map and the unperturbed normals (what k_bump changes)",
    "normal_tilt_p90_deg": "90th percentile angle between the normal map and the unperturbed normals",
}


def _metric_unit(name: str) -> str:
    base = re.sub(r"_[12]$", "", name)
    if base.endswith("per_mm2"):
        return "1/mm^2"
    if base.endswith("_mm2"):
        return "mm^2"
    if base.endswith("_mm"):
        return "mm"
    if base.endswith("_deg"):
        return "deg"
    if base.startswith("cell_area") and base.endswith("_px") or base in ("region_px", "skeleton_px"):
        return "texels^2" if base.startswith("cell_area") else "texels"
    if base.endswith("_px"):
        return "texels"
    if base in ("coverage", "diamond_fraction", "coherence_mean"):
        return "fraction"
    if base == "relief_std":
        return "height units"
    if base == "topology_exact":
        return "flag"
    return "count"


def _metric_text(name: str) -> str:
    m = re.fullmatch(r"(.*)_([12])", name)
    base, field = (m.group(1), f" (field {m.group(2)} only)") if m else (name, "")
    if base in _METRIC_TEXT:
        return _METRIC_TEXT[base] + field
    if base.startswith("cell_area_"):
        stat = base[len("cell_area_"):].rsplit("_", 1)[0]
        return f"cell area, {stat.replace('p', 'percentile ') if stat.startswith('p') else stat} over the cells"
    return f"pattern metric {name} (skinviz.analysis.metrics.pattern_metrics)"


def _param_info(name: str) -> tuple[str, str]:
    if name == "base":
        return "", "the swept base: a preset / part, project file or mesh"
    if name == "mesh":
        return "", "the mesh: a bundled part's name or the mesh file's path"
    if name == "constraints":
        return "count", "edited vectors (constraints) of the project"
    from skinviz import params as P

    section, _, key = name.partition(".")
    cls = {"projection": P.ProjectionParams, "interpolation": P.InterpolationParams, "furrows": P.FurrowParams,
           "shading": P.ShadingParams}.get(section)
    text = f"project parameter [{section}] {key}"
    unit = ""
    if cls is not None:
        rng = cls._ranges.get(key) or cls._choices.get(key)
        try:
            text += f" (default {getattr(cls(), key)!r}" + (f", range {list(rng)}" if rng else "") + ")"
        except Exception:
            pass
    if name == "projection.resolution":
        unit = "texels"
    elif key.endswith("seed"):
        unit = "seed"
    return unit, text + "; see `skinviz params`"


def column_info(df, swept: Iterable[str] = ()) -> dict[str, dict[str, Any]]:
    """The data dictionary of a results table: column -> ``kind`` (meta, parameter, metric,
    statistic, timing, image), ``unit`` ("" when none), ``description``, and ``swept`` (a swept
    parameter), ``empty`` (all NaN / missing) and ``constant`` (one value in every point) flags."""
    swept = set(swept)
    info: dict[str, dict[str, Any]] = {}
    for c in df.columns:
        kind = _kind(c)
        if kind == "meta":
            unit, text = "", _META[c]
        elif kind == "parameter":
            unit, text = _param_info(c)
        elif kind == "metric":
            unit, text = _metric_unit(c), _metric_text(c)
        elif kind == "statistic":
            unit, text = "count", f"rasterizer statistic {c[5:]}"
        elif kind == "timing":
            unit, text = "s", f"time spent on {c[5:]}"
        else:
            unit, text = "path", f"the point's {c[6:]} image, relative to the sweep folder"
        col = df[c]
        present = col.dropna()
        info[c] = {"kind": kind, "unit": unit, "description": text, "swept": c in swept,
                   "empty": bool(present.empty),
                   "constant": bool(not present.empty and present.astype(str).nunique() == 1)}
    return info


#: The key of the Parquet file's schema metadata that holds the data dictionary (``columns.json``).
PARQUET_COLUMNS_KEY = b"skinviz.columns"


def parquet_bytes(df, info: dict[str, dict[str, Any]]) -> bytes:
    """The results table as a Parquet file that carries its own data dictionary: each field's
    metadata has ``unit``, ``kind`` and ``description`` (bytes, UTF-8), and the schema metadata
    has ``skinviz.columns``, the whole of ``columns.json`` (JSON), beside pandas' own key."""
    import io

    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.Table.from_pandas(df, preserve_index=False)
    fields = []
    for f in table.schema:
        d = info.get(f.name, {})
        meta = {k: str(d.get(k, "")) for k in ("unit", "kind", "description")}
        fields.append(f.with_metadata(meta))
    schema = pa.schema(fields, metadata={**(table.schema.metadata or {}),
                                         PARQUET_COLUMNS_KEY: json.dumps(info).encode()})
    buf = io.BytesIO()
    pq.write_table(pa.Table.from_arrays(table.columns, schema=schema), buf)
    return buf.getvalue()


def swept_columns(out_dir: str | os.PathLike[str], df=None) -> list[str]:
    """The swept parameters (full names) of the grids whose points are in the table, in order."""
    out = Path(out_dir)
    names: list[str] = []
    grids = _read_json(out / "grids.json", {}) or {}
    meta = _read_json(out / "sweep.json", {}) or {}
    defs = [g.get("definition", {}) for g in sorted(grids.values(), key=lambda g: g.get("first", 0))]
    if meta.get("sweep"):
        defs.append(meta["sweep"])
    for d in defs:
        for a in d.get("axes", {}):
            n = full_name(a)
            if n not in names:
                names.append(n)
    if df is not None:
        names = [n for n in names if n in df.columns]
    return names


def load(out_dir: str | os.PathLike[str]):
    """The finished points of a sweep folder as a pandas DataFrame, for notebooks.

    The index is a MultiIndex of the swept parameters (full dotted names, e.g. ``furrows.scale``;
    the point's folder name when nothing was swept), the columns are the results table's (see
    ``columns.json``), with ``image.*`` as absolute paths of each point's images (``None`` where a
    point has no such image). The data dictionary is in ``df.attrs["columns"]``.
    """
    import pandas as pd

    out = Path(out_dir)
    if not (out / "points").is_dir() and not (out / "sweep.json").exists():
        raise SweepError(f"{out}: not a sweep folder (no points/ or sweep.json); run `skinviz sweep FILE -o {out}`")
    df = collect_results(out)
    swept = swept_columns(out, df)
    info = column_info(df, swept)
    done = df[df["status"] == "done"].copy() if "status" in df else df
    for c in done.columns:
        if c.startswith("image."):
            done[c] = [None if v is None or (isinstance(v, float) and math.isnan(v)) else str((out / v).resolve())
                       for v in done[c]]
    if swept:
        done = done.set_index(swept, drop=False)
        done.index = pd.MultiIndex.from_frame(done[swept])
        done = done.drop(columns=swept)
    else:
        done = done.set_index(pd.MultiIndex.from_arrays([done["point"]], names=["point"]), drop=False)
    done.attrs["columns"] = info
    return done


def _varying(done, swept: list[str]) -> list[str]:
    return [a for a in swept if a in done.columns and done[a].astype(str).nunique() > 1]


def _sorted_values(col) -> list[Any]:
    vals = list(dict.fromkeys(v for v in col if v is not None))
    try:
        return sorted(vals)
    except TypeError:
        return sorted(vals, key=str)


# ------------------------------------------------------------------------------- plots ---

#: The metrics drawn by default in ``plots/<axis>.png`` and summarised in the report (every
#: metric is in the table).
PLOT_METRICS = (
    "coverage", "orientation_error_mean_deg", "orientation_error_p90_deg", "spacing_px", "width_px",
    "endpoints", "t_junctions", "crossings", "t_junctions_1", "t_junctions_2", "crossings_1",
    "crossings_2", "cells_count", "cells_per_mm2", "cell_area_median_px", "diamond_fraction",
    "normal_tilt_mean_deg", "relief_std",
)
#: Parameters drawn as categories whatever their type (the last part of the dotted name).
CATEGORICAL = ("seed", "method", "lighting", "kind", "profile", "order", "angle_dist", "units")


def _metric_columns(df, names: Iterable[str] | None = None) -> list[str]:
    names = PLOT_METRICS if names is None else tuple(names)
    return [c for c in names if c in df.columns and df[c].dtype.kind in "fiu" and df[c].notna().any()]


def is_categorical(df, name: str) -> bool:
    """A parameter drawn as categories: a seed, a method or other choice, or not a number."""
    return name.rsplit(".", 1)[-1] in CATEGORICAL or name in ("base", "mesh") or df[name].dtype.kind not in "fiub"


def _is_seed(name: str) -> bool:
    return name.rsplit(".", 1)[-1] == "seed"


def _label(name: str, info: dict[str, dict[str, Any]]) -> str:
    unit = info.get(name, {}).get("unit", "")
    return f"{name} [{unit}]" if unit and unit not in ("count", "seed", "flag", "path") else \
        (f"{name} ({unit})" if unit in ("count", "flag") else name)


