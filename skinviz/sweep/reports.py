"""Reports of a sweep folder: the results table (CSV / Parquet, through pandas) with its data
dictionary ``columns.json`` (:mod:`skinviz.sweep.results`), the contact sheets
(:mod:`skinviz.sweep.report_sheets`), the metric plots (:mod:`skinviz.sweep.report_plots`, matplotlib
off-screen), the flags of degenerate points (:mod:`skinviz.sweep.report_flags`) and the static
``report.html``, drawn from the Jinja2 template ``templates/report.html.j2`` (autoescaped).

The table covers every finished or failed point in the folder (not only the latest grid): its
``grid`` column names the sweep definition each point last ran under (``grids.json`` keeps the
definitions, keyed by a hash of the definition). Parameters are columns of full dotted names
(``furrows.scale``), metrics keep :func:`~skinviz.analysis.metrics.pattern_metrics`'s names,
``stat.*`` the rasterizer's statistics, ``time.*`` timings (s) and ``image.*`` the points' image
files (relative to the folder). ``columns.json`` gives each column's kind, unit and description,
and says which are swept, empty (all NaN) or constant: such columns are kept, not dropped. The
Parquet file carries the same dictionary itself (:func:`~skinviz.sweep.results.parquet_bytes`), so
that a reader with pyarrow alone finds the units.
"""
from __future__ import annotations

import dataclasses
import functools
import itertools
import json
import math
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from skinviz.project import atomic_write_bytes
from skinviz.sweep.points import Point, _fmt
from skinviz.sweep.report_flags import FLAG_RULES, constant_metrics, point_flags
from skinviz.sweep.report_plots import AxisPlot, _plots, axis_plot, plot_axis
from skinviz.sweep.report_sheets import Sheet, _read_image, choose_crop, contact_sheets
from skinviz.sweep.results import (
    IMAGE_FILES,
    PARQUET_COLUMNS_KEY,
    PLOT_LINES,
    PLOT_METRICS,
    SHEET_LIMIT,
    SHEET_PAIRS,
    _grid_key,
    _is_seed,
    _iso,
    _label,
    _metric_columns,
    _read_json,
    _register_grid,
    _sorted_values,
    _varying,
    collect_results,
    column_info,
    full_name,
    is_categorical,
    load,
    parquet_bytes,
    swept_columns,
)
from skinviz.sweep.spec import Sweep, SweepError

__all__ = ["write_reports", "write_report_html", "collect_results", "column_info", "swept_columns", "load",
           "contact_sheets", "choose_crop", "plot_axis", "axis_plot", "AxisPlot", "Sheet", "full_name",
           "is_categorical", "PLOT_METRICS", "PLOT_LINES", "SHEET_LIMIT", "SHEET_PAIRS", "IMAGE_FILES",
           "FLAG_RULES", "point_flags", "_read_image", "_metric_columns", "parquet_bytes", "PARQUET_COLUMNS_KEY"]


@functools.lru_cache(maxsize=1)
def _template():
    import jinja2

    env = jinja2.Environment(loader=jinja2.FileSystemLoader(Path(__file__).parent / "templates"),
                             autoescape=True, undefined=jinja2.StrictUndefined, trim_blocks=True,
                             lstrip_blocks=True, keep_trailing_newline=True)
    return env.get_template("report.html.j2")


def _num(v: Any) -> str:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return "" if v is None else str(v)
    return "" if math.isnan(f) else f"{f:.4g}"


def _cell(v: Any) -> dict[str, Any]:
    """A table cell: ``v`` (the sort key of a number, else ``None``) and its ``text``."""
    try:
        f = float(v)
        ok = not isinstance(v, (bool, str)) and math.isfinite(f)
    except (TypeError, ValueError):
        ok = False
    if ok:
        return {"v": repr(f), "text": _num(v)}
    return {"v": None, "text": "" if v is None else str(_fmt(v))}


def _colour(t: float) -> tuple[str, str]:
    from matplotlib import colormaps

    r, g, b, _ = colormaps["viridis"](float(t))
    text = "#000" if 0.299 * r + 0.587 * g + 0.114 * b > 0.5 else "#fff"
    return f"#{int(r * 255):02x}{int(g * 255):02x}{int(b * 255):02x}", text


def _summary(done, axis: str, metrics: list[str], info) -> dict[str, Any]:
    rows = []
    for v in _sorted_values(done[axis]):
        sel = done[done[axis].astype(str) == str(v)]
        cells = []
        for m in metrics:
            y = sel[m].astype(float).to_numpy()
            y = y[np.isfinite(y)]
            sd = float(y.std(ddof=1)) if y.size > 1 else 0.0
            cells.append({"v": repr(float(y.mean())), "text": f"{y.mean():.4g} \u00b1 {sd:.2g}"} if y.size else None)
        rows.append({"value": _fmt(v), "count": len(sel), "cells": cells})
    return {"label": _label(axis, info), "axis": axis, "metrics": [_label(m, info) for m in metrics], "rows": rows}


def _heatmap(done, a: str, b: str, m: str, info) -> dict[str, Any] | None:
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
        return None
    lo, hi = np.nanmin(grid), np.nanmax(grid)
    rows = []
    for i, x in enumerate(rv):
        cells = []
        for j in range(len(cv)):
            if not np.isfinite(grid[i, j]):
                cells.append(None)
                continue
            bg, fg = _colour(0.5 if hi == lo else (grid[i, j] - lo) / (hi - lo))
            cells.append({"bg": bg, "fg": fg, "text": f"{grid[i, j]:.4g} ({cnt[i, j]})"})
        rows.append({"label": _fmt(x), "cells": cells})
    return {"caption": _label(m, info), "cols": [_fmt(y) for y in cv], "rows": rows}


def _sheet_context(out: Path, s: Sheet) -> dict[str, Any]:
    return {"src": s.path.relative_to(out).as_posix(), "kind": s.kind,
            "tiles": [{"href": href, "title": title, "left": f"{left * 100:.3f}", "top": f"{top * 100:.3f}",
                       "width": f"{w * 100:.3f}", "height": f"{h * 100:.3f}"}
                      for href, title, (left, top, w, h) in s.links]}


def write_report_html(out_dir: str | os.PathLike[str], df, swept: list[str], info, sheets: list[Sheet],
                      plots: dict[str, Path], plot_notes: dict[str, list[str]] | None = None) -> Path:
    """Write ``DIR/report.html``: static, no server; its images are files inside ``DIR`` (relative links).

    ``plot_notes``: per plotted axis, the notes of its figure (:attr:`AxisPlot.notes`), shown
    under it.
    """
    out = Path(out_dir)
    done = df[df["status"] == "done"]
    failed = df[df["status"] == "failed"]
    metrics = _metric_columns(done)
    constant = constant_metrics(done, metrics)
    varied = [m for m in metrics if m not in constant]
    axes = _varying(done, swept)
    flags = point_flags(done, swept)
    meta = _read_json(out / "sweep.json", {}) or {}
    grids = _read_json(out / "grids.json", {}) or {}
    non_seed = [a for a in axes if not _is_seed(a)]
    pairs = list(itertools.combinations(non_seed if len(non_seed) >= 2 else axes, 2))[:3]
    heatmaps = []
    for a, b in pairs:
        tables = [t for m in varied if (t := _heatmap(done, a, b, m, info)) is not None]
        heatmaps.append({"a": a, "b": b, "tables": tables})
    shown = axes + metrics
    flag_ctx = lambda idx: [{"name": r.name, "meaning": r.meaning} for r in flags.get(idx, [])]  # noqa: E731
    ctx = {
        "name": out.name,
        "counts": {"done": len(done), "failed": len(failed), "pending": int((df["status"] == "pending").sum())},
        "written": _iso(time.time()),
        "definition": [(k, json.dumps(v, default=str)) for k, v in (meta.get("sweep") or {}).items()],
        "grids": [{"label": g["label"], "axes": ", ".join(g.get("definition", {}).get("axes", {})),
                   "points": len(g.get("points", [])), "first": _iso(g.get("first")), "last": _iso(g.get("last"))}
                  for g in grids.values()],
        "flags": [{"name": r.name, "marker": f"{r.marker_name} ({r.marker})", "meaning": r.meaning,
                   "count": sum(r in v for v in flags.values())} for r in FLAG_RULES],
        "constant": ", ".join(f"{m} = {v:.4g}" for m, v in constant.items()),
        "summaries": [_summary(done, a, varied, info) for a in axes],
        "heatmaps": heatmaps,
        "sheets": [_sheet_context(out, s) for s in sheets],
        "plots": [{"src": Path(p).relative_to(out).as_posix(), "axis": a, "notes": (plot_notes or {}).get(a, [])}
                  for a, p in plots.items()],
        "ranking": {"head": [_label(c, info) for c in shown],
                    "rows": [{"id": r["id"], "flags": flag_ctx(idx), "cells": [_cell(r[c]) for c in shown]}
                             for idx, r in done.iterrows()]},
        "points": [{"id": r["id"], "name": r["point"], "grid": r["grid"], "flags": flag_ctx(idx),
                    "values": ", ".join(f"{a} = {_fmt(r[a])}" for a in swept if a in r.index),
                    "images": [{"src": r[c], "name": c[6:]} for c in done.columns
                               if c.startswith("image.") and isinstance(r[c], str)]}
                   for idx, r in done.iterrows()],
        "failed": [{"id": r["id"], "point": r["point"], "error": r["error"]} for _, r in failed.iterrows()],
    }
    path = out / "report.html"
    atomic_write_bytes(path, _template().render(**ctx).encode("utf-8"))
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
    done = df[df["status"] == "done"]
    drawn = _plots(out, df, swept, info, flags=point_flags(done, swept))
    plots = {a: p for a, (p, _plot) in drawn.items()}
    files.update({f"plot:{k}": v for k, v in plots.items()})
    files["report"] = write_report_html(out, df, swept, info, sheets, plots,
                                        {a: plot.notes for a, (_p, plot) in drawn.items()})
    return files
