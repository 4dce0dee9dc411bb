"""Reports of a sweep folder: the results table (CSV / Parquet, through pandas) with its data
dictionary ``columns.json``, the contact sheets, the metric plots (matplotlib, off-screen) and the
static ``report.html``.

The table covers every finished or failed point in the folder (not only the latest grid): its
``grid`` column names the sweep definition each point last ran under (``grids.json`` keeps the
definitions, keyed by a hash of the definition). Parameters are columns of full dotted names
(``furrows.scale``), metrics keep :func:`~skinviz.analysis.metrics.pattern_metrics`'s names,
``stat.*`` the rasterizer's statistics, ``time.*`` timings (s) and ``image.*`` the points' image
files (relative to the folder). ``columns.json`` gives each column's kind, unit and description,
and says which are swept, empty (all NaN) or constant: such columns are kept, not dropped. The
Parquet file carries the same dictionary itself (:func:`parquet_bytes`), so that a reader with
pyarrow alone finds the units.
"""
from __future__ import annotations

import dataclasses
import functools
import hashlib
import html
import io
import itertools
import json
import math
import os
import re
import time
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from skinviz.project import atomic_write_bytes
from skinviz.sweep.points import _NAME_OK, Point, _fmt
from skinviz.sweep.spec import Sweep, SweepError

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


# ------------------------------------------------------------------------------ images ---

def _read_image(path: Path) -> np.ndarray | None:
    """An image as float32 (H, W, C) in [0, 1], or ``None`` when it cannot be read."""
    try:
        import OpenImageIO as oiio

        inp = oiio.ImageInput.open(str(path))
        if inp is None:
            return None
        try:
            img = inp.read_image(format="float")
        finally:
            inp.close()
    except Exception:
        return None
    if img is None:  # read_image returns None on a truncated or corrupt file
        return None
    arr = np.asarray(img, dtype=np.float32)
    return arr if arr.ndim >= 2 and arr.size else None


def _grey(img: np.ndarray) -> np.ndarray:
    return img[:, :, 0] if img.ndim == 3 and img.shape[2] == 1 else img


def _thumb(img: np.ndarray, size: int) -> np.ndarray:
    h, w = img.shape[:2]
    k = max(1, int(math.ceil(max(h, w) / size)))
    hh, ww = (h // k) * k, (w // k) * k
    img = img[:hh, :ww]
    return img.reshape(hh // k, k, ww // k, k, *img.shape[2:]).mean(axis=(1, 3))


def choose_crop(height: np.ndarray, frac: float = 1 / 3, threshold: float = 0.999) -> tuple[float, float, float]:
    """A square region of the skin for every tile of a sweep: ``(x0, y0, side)`` as fractions of
    the image's width, height and shorter side. The skin is where furrows are (texels within a few
    texels of a furrow texel: a chart atlas's background and the space between its charts are
    not); of the windows (side ``frac`` of the shorter side) whose least-covered quarter is the
    most covered by skin (those within 2 % of the best), the one nearest the image's centre."""
    from scipy import ndimage

    h = _grey(height)
    H, W = h.shape
    side = max(8, int(round(min(H, W) * frac)))
    side = min(side, H, W)
    fur = h < threshold
    reach = max(2, side // 24)
    skin = ndimage.binary_dilation(fur, iterations=reach).astype(np.float64) if fur.any() else np.ones((H, W))
    ii = np.pad(skin.cumsum(0).cumsum(1), ((1, 0), (1, 0)))
    step = max(1, side // 8)
    q = side // 2
    best: list[tuple[float, float, int, int]] = []
    for y in range(0, H - side + 1, step):
        for x in range(0, W - side + 1, step):
            s = min((ii[y0 + q, x0 + q] - ii[y0, x0 + q] - ii[y0 + q, x0] + ii[y0, x0]) / (q * q)
                    for y0 in (y, y + q) for x0 in (x, x + q))
            d = math.hypot(x + side / 2 - W / 2, y + side / 2 - H / 2)
            best.append((s, d, x, y))
    top = max(b[0] for b in best)
    s, d, x, y = min((b for b in best if b[0] >= 0.98 * top), key=lambda b: b[1])
    return x / W, y / H, side / min(H, W)


def _crop(img: np.ndarray, crop: tuple[float, float, float]) -> np.ndarray:
    H, W = img.shape[:2]
    side = max(1, int(round(crop[2] * min(H, W))))
    x0 = min(max(0, int(round(crop[0] * W))), W - side)
    y0 = min(max(0, int(round(crop[1] * H))), H - side)
    return img[y0:y0 + side, x0:x0 + side]


def _render_box(img: np.ndarray, frac: float = 0.5) -> tuple[float, float, float]:
    """The central square (``frac`` of the shorter side of the drawn object's bounding box) of a
    render, as :func:`choose_crop`'s fractions: where the object differs from the corner colour."""
    H, W = img.shape[:2]
    bg = img[0, 0]
    on = np.abs(img - bg).reshape(H, W, -1).max(axis=2) > 1e-3
    if not on.any():
        return 0.0, 0.0, 1.0
    ys, xs = np.nonzero(on)
    cx, cy = (xs.min() + xs.max()) / 2, (ys.min() + ys.max()) / 2
    side = max(8.0, frac * min(xs.max() - xs.min() + 1, ys.max() - ys.min() + 1))
    return max(0.0, cx - side / 2) / W, max(0.0, cy - side / 2) / H, side / min(H, W)


@dataclasses.dataclass
class Sheet:
    """A contact sheet: its file, the matplotlib Figure, the tiles as drawn (values in [0, 1]),
    the shared value range of the height tiles (``None`` for renders) and the crop."""

    path: Path
    figure: Any
    kind: str
    rows: str | None
    cols: str | None
    tiles: list[np.ndarray]
    value_range: tuple[float, float] | None
    crop: tuple[float, float, float]
    fixed: dict[str, Any]


def _figure(w_in: float, h_in: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w_in, h_in), dpi=100)
    FigureCanvasAgg(fig)
    return fig


def _save_fig(fig, path: Path) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, buf.getvalue())


def _varying(done, swept: list[str]) -> list[str]:
    return [a for a in swept if a in done.columns and done[a].astype(str).nunique() > 1]


def _sorted_values(col) -> list[Any]:
    vals = list(dict.fromkeys(v for v in col if v is not None))
    try:
        return sorted(vals)
    except TypeError:
        return sorted(vals, key=str)


def _layouts(done, axes: list[str]):
    """(rows axis, cols axis, fixed values of the others, cells: list of rows of table rows or None)."""
    if len(axes) >= 2:
        for a, b in list(itertools.combinations(axes, 2))[:SHEET_PAIRS]:
            others = [c for c in axes if c not in (a, b)]
            fixed = {c: _sorted_values(done[c])[0] for c in others}
            sel = done
            for c, v in fixed.items():
                sel = sel[sel[c].astype(str) == str(v)]
            rv, cv = _sorted_values(done[a]), _sorted_values(done[b])
            cells = [[_first(sel[(sel[a].astype(str) == str(x)) & (sel[b].astype(str) == str(y))]) for y in cv]
                     for x in rv]
            yield a, b, fixed, rv, cv, cells
    elif len(axes) == 1:
        a = axes[0]
        cv = _sorted_values(done[a])
        yield None, a, {}, [None], cv, [[_first(done[done[a].astype(str) == str(y)]) for y in cv]]
    else:
        rows = done.head(SHEET_LIMIT)
        n = len(rows)
        ncol = int(math.ceil(math.sqrt(n)))
        recs = [r for _, r in rows.iterrows()]
        cells = [recs[i:i + ncol] + [None] * (ncol - len(recs[i:i + ncol])) for i in range(0, n, ncol)]
        yield None, None, {}, [None] * len(cells), [None] * ncol, cells


def _first(sel):
    return None if sel.empty else sel.iloc[0]


def _image_of(out: Path, r, names: Iterable[str]) -> np.ndarray | None:
    if r is None:
        return None
    for name in names:
        p = out / "points" / r["point"] / name
        if p.exists():
            img = _read_image(p)
            if img is not None:
                return img
    return None


def contact_sheets(out_dir: str | os.PathLike[str], df, swept: list[str], outputs: Iterable[str] = (),
                   size: int = 180) -> list[Sheet]:
    """The contact sheets of a sweep (written as PNG files under ``DIR/sheets/``).

    One sheet per pair of swept axes (rows x columns; the other axes fixed at their first value,
    named on the sheet), a row for one swept axis, every point (at most :data:`SHEET_LIMIT`) for
    none. Height tiles are cropped to one square region of the skin chosen for the whole sweep
    (:func:`choose_crop` on the first point's height) and share one grey range, stated on the
    sheet: the median over the tiles of each tile's 1st and 99.5th percentile (so that a few
    very deep tiles, e.g. with much noise, do not leave the others pale; their deepest texels
    are clipped to black). Where the points have a render,
    a second sheet shows the renders zoomed to their central region (the same box in every tile:
    the render is a view of the mesh, so it is the centre of the view, not the height's crop).
    """
    out = Path(out_dir)
    done = df[df["status"] == "done"] if "status" in df else df
    if done.empty:
        return []
    axes = _varying(done, list(swept))
    heights = ("height.png", "height0.png")
    renders = [f"render_{o.split(':', 1)[1]}.png" for o in outputs if str(o).startswith("render:")]
    if not renders:
        renders = sorted({c[6:] + ".png" for c in done.columns if c.startswith("image.render_")})
    first = next((img for _, r in done.iterrows() if (img := _image_of(out, r, heights)) is not None), None)
    sheets: list[Sheet] = []
    if first is not None:
        crop = choose_crop(first)
        tiles = {r["point"]: _grey(_crop(img, crop)) for _, r in done.head(SHEET_LIMIT * 4).iterrows()
                 if (img := _image_of(out, r, heights)) is not None}
        ranges = np.array([np.percentile(t, [1, 99.5]) for t in tiles.values()])
        lo, hi = (float(v) for v in np.median(ranges, axis=0))
        if hi - lo < 1e-6:
            hi = lo + 1e-6
        for layout in _layouts(done, axes):
            sheets.append(_draw_sheet(out, "height", layout, lambda r: tiles.get(r["point"]), (lo, hi), crop, size))
    rfirst = next((img for _, r in done.iterrows() if (img := _image_of(out, r, renders)) is not None), None) \
        if renders else None
    if rfirst is not None:
        rcrop = _render_box(rfirst)
        for layout in _layouts(done, axes):
            sheets.append(_draw_sheet(out, "render", layout,
                                      lambda r: None if (i := _image_of(out, r, renders)) is None else _crop(i, rcrop),
                                      None, rcrop, size))
    return sheets


def _axis_text(a: str | None, v: Any) -> str:
    return "" if a is None else f"{a} = {_fmt(v)}"


def _draw_sheet(out: Path, kind: str, layout, tile_of, vrange, crop, size: int) -> Sheet:
    a, b, fixed, rv, cv, cells = layout
    nr, nc = len(cells), len(cells[0])
    tile_in = 1.9
    fig = _figure(max(6.5, nc * tile_in + 1.4), nr * (tile_in + 0.45) + 1.6)
    gs = fig.add_gridspec(nr, nc, left=1.1 / fig.get_figwidth() if a else 0.02, right=0.98,
                          bottom=0.02, top=1 - 1.4 / fig.get_figheight(), wspace=0.08, hspace=0.35)
    drawn = []
    for i, row in enumerate(cells):
        for j, r in enumerate(row):
            ax = fig.add_subplot(gs[i, j])
            ax.set_xticks([])
            ax.set_yticks([])
            img = None if r is None else tile_of(r)
            if img is not None:
                t = np.asarray(img, dtype=np.float64)
                if t.shape[0] > size:
                    t = _thumb(t, size)
                if vrange is not None:
                    t = np.clip((t - vrange[0]) / (vrange[1] - vrange[0]), 0, 1)
                else:
                    t = np.clip(t, 0, 1)
                drawn.append(t)
                ax.imshow(t, cmap="gray" if t.ndim == 2 else None, vmin=0, vmax=1, interpolation="nearest")
            else:
                ax.set_facecolor("#d0d0d0")
                ax.text(0.5, 0.5, "no point" if r is None else "no image", ha="center", va="center",
                        transform=ax.transAxes, fontsize=10)
            if b is not None and i == 0 or a is None and b is None:
                ax.set_title(_axis_text(b, cv[j]) if b is not None else (r["point"][:24] if r is not None else ""),
                             fontsize=10)
            if a is not None and j == 0:
                ax.set_ylabel(_axis_text(a, rv[i]), fontsize=10)
    what = "height (with noise)" if kind == "height" else "render"
    lines = [f"{what}: rows {a or '-'}, columns {b or '-'}" if (a or b) else f"{what}: every point"]
    if fixed:
        lines.append("other axes fixed at: " + ", ".join(f"{k} = {_fmt(v)}" for k, v in fixed.items()))
    if vrange is not None:
        lines.append(f"one grey range for the whole sweep: height {vrange[0]:.4f} (black) to {vrange[1]:.4f}"
                     f" (white), beyond clipped; crop x {crop[0]:.2f}, y {crop[1]:.2f}, side {crop[2]:.2f} of the map")
    else:
        lines.append(f"zoomed to the centre of the view (side {crop[2]:.2f} of the image)")
    import textwrap

    width = int(fig.get_figwidth() * 13)  # characters of 10 pt type across the figure
    text = "\n".join(w for line in lines for w in textwrap.wrap(line, width))
    fig.suptitle(text, fontsize=10, y=1 - 0.1 / fig.get_figheight(), va="top")
    stem = "every-point" if a is None and b is None else "__".join(_NAME_OK.sub("_", x) for x in (a, b) if x)
    path = out / "sheets" / f"{stem}.{kind}.png"
    _save_fig(fig, path)
    return Sheet(path, fig, kind, a, b, drawn, vrange, crop, fixed)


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


def plot_axis(df, axis: str, swept: list[str], info: dict[str, dict[str, Any]],
              metrics: Iterable[str] | None = None):
    """The metrics against one swept parameter, as a matplotlib Figure (one panel per metric).

    The other swept parameters are separate lines (named in the legend; at most
    :data:`PLOT_LINES`, the title says how many were left out), seeds are not lines but the
    spread: each marker is the mean over the seeds with an error bar of one standard deviation
    (and the count in the legend). A categorical parameter (:func:`is_categorical`) is drawn at
    evenly spaced positions with its values as tick labels.
    """
    done = df[df["status"] == "done"] if "status" in df else df
    metrics = _metric_columns(done, metrics)
    others = [a for a in _varying(done, swept) if a != axis]
    lines_by = [a for a in others if not _is_seed(a)]
    seeds = [a for a in others if _is_seed(a)]
    cat = is_categorical(done, axis)
    xs = _sorted_values(done[axis])
    pos = {str(v): k for k, v in enumerate(xs)}
    groups = list(done.groupby([done[a].astype(str) for a in lines_by], sort=True)) if lines_by else [((), done)]
    shown = groups[:PLOT_LINES]
    cols = min(4, max(1, len(metrics)))
    nrows = max(1, int(math.ceil(len(metrics) / cols)))
    fig = _figure(cols * 3.6 + 0.4, nrows * 3.0 + 1.2)
    for k, m in enumerate(metrics):
        ax = fig.add_subplot(nrows, cols, k + 1)
        for g, (key, sel) in enumerate(shown):
            key = key if isinstance(key, tuple) else (key,)
            label = ", ".join(f"{a.rsplit('.', 1)[-1]}={v}" for a, v in zip(lines_by, key)) or "all points"
            xv, mean, sd, cnt = [], [], [], []
            for v in xs:
                y = sel.loc[sel[axis].astype(str) == str(v), m].astype(float).to_numpy()
                y = y[np.isfinite(y)]
                if not y.size:
                    continue
                x = pos[str(v)] if cat else float(v)
                if cat and len(shown) > 1:  # side by side, not on top of each other
                    x += 0.3 * (g / (len(shown) - 1) - 0.5)
                xv.append(x)
                mean.append(float(y.mean()))
                sd.append(float(y.std(ddof=1)) if y.size > 1 else 0.0)
                cnt.append(y.size)
            if not xv:
                continue
            n = f" (n={min(cnt)}" + (f"-{max(cnt)}" if max(cnt) != min(cnt) else "") + ")" if seeds else ""
            ax.errorbar(xv, mean, yerr=sd if seeds else None, fmt="o" if cat else "o-", ms=4, lw=1.2,
                        capsize=3, label=label + n)
        ax.set_xlabel(_label(axis, info), fontsize=9)
        ax.set_ylabel(_label(m, info), fontsize=9)
        ax.tick_params(labelsize=8)
        ax.ticklabel_format(axis="y", useOffset=False)  # values as they are, not as offsets from "+1"
        if cat:
            ax.set_xticks(range(len(xs)))
            ax.set_xticklabels([_fmt(v) for v in xs], fontsize=8)
        if k == 0:
            ax.legend(fontsize=7, title=", ".join(a.rsplit(".", 1)[-1] for a in lines_by) or None,
                      title_fontsize=7)
    title = f"metrics against {axis}"
    if seeds:
        title += f"; markers: mean over {', '.join(seeds)}, bars: one standard deviation"
    if len(groups) > len(shown):
        title += f"; {len(groups) - len(shown)} more lines of {', '.join(lines_by)} not drawn"
    fig.suptitle(title, fontsize=10)
    fig.subplots_adjust(left=0.07, right=0.98, bottom=0.08, top=1 - 0.9 / fig.get_figheight(), wspace=0.35,
                        hspace=0.5)
    return fig


def _plots(out: Path, df, swept: list[str], info) -> dict[str, tuple[Path, Any]]:
    done = df[df["status"] == "done"] if "status" in df else df
    if done.empty or not _metric_columns(done):
        return {}
    files = {}
    for a in swept:
        if a not in done.columns:
            continue
        fig = plot_axis(df, a, swept, info)
        path = out / "plots" / f"{_NAME_OK.sub('_', a)}.png"
        _save_fig(fig, path)
        files[a] = (path, fig)
    return files


# ------------------------------------------------------------------------------ report ---

_SCRIPT = """
window.addEventListener('error', function (e) { document.body.setAttribute('data-js-error', String(e.message)); });
function sortTable(th) {
  var table = th.closest('table'), body = table.tBodies[0], k = th.cellIndex;
  var asc = th.getAttribute('data-dir') !== 'asc';
  Array.prototype.forEach.call(table.tHead.rows[0].cells, function (c) { c.removeAttribute('data-dir'); });
  th.setAttribute('data-dir', asc ? 'asc' : 'desc');
  var rows = Array.prototype.slice.call(body.rows);
  function key(r) { var c = r.cells[k], v = c.getAttribute('data-v'); return v === null ? c.textContent : v; }
  rows.sort(function (a, b) {
    var x = key(a), y = key(b), nx = parseFloat(x), ny = parseFloat(y);
    var d = (isNaN(nx) || isNaN(ny)) ? String(x).localeCompare(String(y)) : nx - ny;
    if (isNaN(nx) !== isNaN(ny)) { d = isNaN(nx) ? 1 : -1; return d; }
    return asc ? d : -d;
  });
  rows.forEach(function (r) { body.appendChild(r); });
}
document.querySelectorAll('table.sortable th').forEach(function (th) {
  th.addEventListener('click', function () { sortTable(th); });
});
document.body.setAttribute('data-ready', '1');
window.addEventListener('load', function () {
  var bad = Array.prototype.filter.call(document.images, function (i) { return !i.complete || !i.naturalWidth; });
  document.body.setAttribute('data-broken-images', String(bad.length));
});
"""

_STYLE = """
body { font: 14px/1.4 sans-serif; margin: 1.5em; color: #222; }
table { border-collapse: collapse; margin: 0.5em 0 1.5em; }
th, td { border: 1px solid #ccc; padding: 2px 6px; text-align: right; }
th { background: #f0f0f0; cursor: pointer; } td.t, th.t { text-align: left; }
th[data-dir=asc]::after { content: ' \\25B2'; } th[data-dir=desc]::after { content: ' \\25BC'; }
img { max-width: 100%; image-rendering: pixelated; } .maps img { height: 200px; margin-right: 6px; }
pre { background: #f7f7f7; padding: 0.6em; overflow-x: auto; } .err { color: #a00; }
table.heat { display: inline-table; margin-right: 1.5em; vertical-align: top; }
section.point { border-top: 1px solid #ddd; padding-top: 0.4em; }
"""


def _e(x: Any) -> str:
    return html.escape("" if x is None else str(x))


def _num(v: Any) -> str:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return _e(v)
    return "" if math.isnan(f) else f"{f:.4g}"


def _cell(v: Any) -> str:
    try:
        f = float(v)
        ok = not isinstance(v, (bool, str)) and math.isfinite(f)
    except (TypeError, ValueError):
        ok = False
    return f'<td data-v="{f!r}">{_num(v)}</td>' if ok else f'<td class="t">{_e(_fmt(v) if v is not None else "")}</td>'


def _colour(t: float) -> tuple[str, str]:
    from matplotlib import colormaps

    r, g, b, _ = colormaps["viridis"](float(t))
    text = "#000" if 0.299 * r + 0.587 * g + 0.114 * b > 0.5 else "#fff"
    return f"#{int(r * 255):02x}{int(g * 255):02x}{int(b * 255):02x}", text


def _summary_html(done, axis: str, metrics: list[str], info) -> str:
    head = "".join(f"<th>{_e(_label(m, info))}<br>mean &plusmn; sd</th>" for m in metrics)
    rows = []
    for v in _sorted_values(done[axis]):
        sel = done[done[axis].astype(str) == str(v)]
        cells = []
        for m in metrics:
            y = sel[m].astype(float).to_numpy()
            y = y[np.isfinite(y)]
            sd = float(y.std(ddof=1)) if y.size > 1 else 0.0
            cells.append(f'<td data-v="{float(y.mean())!r}">{y.mean():.4g} &plusmn; {sd:.2g}</td>' if y.size else
                         "<td></td>")
        rows.append(f'<tr><td class="t">{_e(_fmt(v))}</td><td>{len(sel)}</td>{"".join(cells)}</tr>')
    return (f'<h3>{_e(_label(axis, info))}</h3><table class="sortable"><thead><tr><th class="t">{_e(axis)}</th>'
            f'<th>points</th>{head}</tr></thead><tbody>{"".join(rows)}</tbody></table>')


def _heatmap_html(done, a: str, b: str, m: str, info) -> str:
    rv, cv = _sorted_values(done[a]), _sorted_values(done[b])
    grid = np.full((len(rv), len(cv)), np.nan)
    cnt = np.zeros((len(rv), len(cv)), dtype=int)
    for i, x in enumerate(rv):
        for j, y in enumerate(cv):
            sel = done[(done[a].astype(str) == str(x)) & (done[b].astype(str) == str(y))][m].astype(float).to_numpy()
            sel = sel[np.isfinite(sel)]
            cnt[i, j] = sel.size
            if sel.size:
                grid[i, j] = sel.mean()
    if not np.isfinite(grid).any():
        return ""
    lo, hi = np.nanmin(grid), np.nanmax(grid)
    out = [f'<table class="heat"><caption>{_e(_label(m, info))}: mean over the other axes (count)</caption>'
           f'<tr><th class="t">{_e(a)} \\ {_e(b)}</th>' + "".join(f"<th>{_e(_fmt(y))}</th>" for y in cv) + "</tr>"]
    for i, x in enumerate(rv):
        tds = []
        for j in range(len(cv)):
            if not np.isfinite(grid[i, j]):
                tds.append("<td></td>")
                continue
            bg, fg = _colour(0.5 if hi == lo else (grid[i, j] - lo) / (hi - lo))
            tds.append(f'<td style="background:{bg};color:{fg}">{grid[i, j]:.4g} ({cnt[i, j]})</td>')
        out.append(f'<tr><th class="t">{_e(_fmt(x))}</th>{"".join(tds)}</tr>')
    return "".join(out) + "</table>"


def write_report_html(out_dir: str | os.PathLike[str], df, swept: list[str], info, sheets: list[Sheet],
                      plots: dict[str, Path]) -> Path:
    """Write ``DIR/report.html``: static, no server; its images are files inside ``DIR`` (relative links)."""
    out = Path(out_dir)
    done = df[df["status"] == "done"]
    failed = df[df["status"] == "failed"]
    metrics = _metric_columns(done)
    axes = _varying(done, swept)
    meta = _read_json(out / "sweep.json", {}) or {}
    grids = _read_json(out / "grids.json", {}) or {}
    rel = lambda p: _e(Path(p).relative_to(out).as_posix())  # noqa: E731
    parts = [f"<h1>Sweep report: {_e(out.name)}</h1>",
             f"<p>{len(done)} points done, {len(failed)} failed, {int((df['status'] == 'pending').sum())} pending;"
             f" written {_e(_iso(time.time()))}. Table: <a href=\"results.csv\">results.csv</a>,"
             f" <a href=\"results.parquet\">results.parquet</a>, data dictionary"
             f" <a href=\"columns.json\">columns.json</a>.</p>",
             "<h2 id=\"definition\">Sweep definition</h2>"]
    if meta.get("sweep"):
        parts.append("<p>Latest:</p><table>" + "".join(
            f'<tr><th class="t">{_e(k)}</th><td class="t"><code>{_e(json.dumps(v, default=str))}</code></td></tr>'
            for k, v in meta["sweep"].items()) + "</table>")
    if grids:
        parts.append('<table><tr><th class="t">grid</th><th class="t">axes</th><th>points</th>'
                     '<th class="t">first</th><th class="t">last</th></tr>' + "".join(
                         f'<tr><td class="t">{_e(g["label"])}</td>'
                         f'<td class="t">{_e(", ".join(g.get("definition", {}).get("axes", {})))}</td>'
                         f'<td>{len(g.get("points", []))}</td><td class="t">{_e(_iso(g.get("first")))}</td>'
                         f'<td class="t">{_e(_iso(g.get("last")))}</td></tr>' for g in grids.values()) + "</table>")
    parts.append("<h2 id=\"summary\">Summary per swept parameter</h2>"
                 "<p>Each row: the points with that value, over the seeds and every other axis.</p>")
    for a in axes:
        parts.append(_summary_html(done, a, metrics, info))
    non_seed = [a for a in axes if not _is_seed(a)]
    pairs = list(itertools.combinations(non_seed if len(non_seed) >= 2 else axes, 2))[:3]
    if pairs:
        parts.append("<h2 id=\"heatmaps\">Heatmaps</h2>")
        for a, b in pairs:
            parts.append(f"<h3>{_e(a)} &times; {_e(b)}</h3>" + "".join(_heatmap_html(done, a, b, m, info)
                                                                        for m in metrics))
    if sheets:
        parts.append("<h2 id=\"sheets\">Contact sheets</h2>" + "".join(
            f'<p><img src="{rel(s.path)}" alt="{_e(s.kind)} sheet"></p>' for s in sheets))
    if plots:
        parts.append("<h2 id=\"plots\">Plots</h2>" + "".join(
            f'<p><img src="{rel(p)}" alt="metrics against {_e(a)}"></p>' for a, p in plots.items()))
    shown = axes + [m for m in metrics]
    parts.append("<h2 id=\"ranking\">Ranking</h2><p>Click a column's heading to sort by it.</p>"
                 '<table class="sortable" id="ranking-table"><thead><tr><th class="t">point</th>'
                 + "".join(f"<th>{_e(_label(c, info))}</th>" for c in shown) + "</tr></thead><tbody>")
    for _, r in done.iterrows():
        parts.append(f'<tr><td class="t"><a href="#p-{_e(r["id"])}">{_e(r["id"])}</a></td>'
                     + "".join(_cell(r[c]) for c in shown) + "</tr>")
    parts.append("</tbody></table><h2 id=\"points\">Points</h2>")
    for _, r in done.iterrows():
        imgs = [c for c in done.columns if c.startswith("image.") and isinstance(r[c], str)]
        vals = ", ".join(f"{a} = {_fmt(r[a])}" for a in swept if a in r.index)
        parts.append(f'<section class="point" id="p-{_e(r["id"])}"><h3>{_e(r["point"])}</h3>'
                     f'<p>{_e(vals)}; grid {_e(r["grid"])}</p><div class="maps">'
                     + "".join(f'<img src="{_e(r[c])}" alt="{_e(c[6:])}" title="{_e(c[6:])}">' for c in imgs)
                     + "</div></section>")
    parts.append("<h2 id=\"failed\">Failed points</h2>")
    if failed.empty:
        parts.append("<p>None.</p>")
    else:
        parts.append('<table><tr><th class="t">point</th><th class="t">error</th></tr>' + "".join(
            f'<tr id="p-{_e(r["id"])}"><td class="t">{_e(r["point"])}</td><td class="t err">{_e(r["error"])}</td>'
            f"</tr>" for _, r in failed.iterrows()) + "</table><p>Tracebacks: failed/&lt;point&gt;.json.</p>")
    doc = ("<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\"><title>Sweep report</title>"
           f"<style>{_STYLE}</style></head><body>" + "\n".join(parts) + f"<script>{_SCRIPT}</script></body></html>\n")
    path = out / "report.html"
    atomic_write_bytes(path, doc.encode("utf-8"))
    return path


def write_reports(out_dir: str | os.PathLike[str], points: list[Point] | None = None,
                  sweep: Sweep | None = None) -> dict[str, Path]:
    """Write ``results.csv``, ``results.parquet``, ``columns.json``, the contact sheets
    (``sheets/*.png``, the first also as ``contact_sheet.png``), ``plots/*.png`` and ``report.html``,
    and record the sweep definition in ``grids.json``."""
    out = Path(out_dir)
    meta = _read_json(out / "sweep.json", {}) or {}
    definition = dataclasses.asdict(sweep) if sweep is not None else meta.get("sweep")
    if sweep is not None and points is None and meta.get("sweep") and \
            _grid_key(definition) != _grid_key(meta["sweep"]):  # --report-only with another sweep file
        from skinviz.sweep.points import expand_points

        try:
            points = expand_points(sweep, strict=False)
        except SweepError:
            points = None
    if definition:
        names = [p.name for p in points] if points is not None else [e["name"] for e in meta.get("points", [])]
        _register_grid(out, definition, names)
    df = collect_results(out, points)
    swept = swept_columns(out, df)
    info = column_info(df, swept)
    files: dict[str, Path] = {}
    atomic_write_bytes(out / "results.csv", df.to_csv(index=False).encode())
    files["csv"] = out / "results.csv"
    atomic_write_bytes(out / "results.parquet", parquet_bytes(df, info))
    files["parquet"] = out / "results.parquet"
    atomic_write_bytes(out / "columns.json", (json.dumps(info, indent=1) + "\n").encode())
    files["columns"] = out / "columns.json"
    outputs = list(sweep.outputs) if sweep is not None else list((definition or {}).get("outputs", []))
    sheets = contact_sheets(out, df, swept, outputs)
    if sheets:
        atomic_write_bytes(out / "contact_sheet.png", sheets[0].path.read_bytes())
        files["contact_sheet"] = out / "contact_sheet.png"
        files.update({f"sheet:{s.path.stem}": s.path for s in sheets})
    plots = {a: p for a, (p, _fig) in _plots(out, df, swept, info).items()}
    files.update({f"plot:{k}": v for k, v in plots.items()})
    files["report"] = write_report_html(out, df, swept, info, sheets, plots)
    return files
