"""Reports of a sweep folder: the results table (CSV / Parquet, through pandas), the contact sheet
and the metric plots (matplotlib, off-screen)."""
from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from skinviz.project import atomic_write_bytes
from skinviz.sweep.points import _NAME_OK, Point, _fmt
from skinviz.sweep.spec import Sweep

SHEET_LIMIT = 400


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


def collect_results(out_dir: str | os.PathLike[str], points: list[Point] | None = None):
    """The results table (pandas DataFrame): one row per point of the sweep in ``out_dir``."""
    import pandas as pd

    out = Path(out_dir)
    if points is None:
        meta = json.loads((out / "sweep.json").read_text())
        entries = meta["points"]
    else:
        entries = [{"name": p.name, "id": p.id, "values": p.values} for p in points]
    rows = []
    for e in entries:
        row: dict[str, Any] = {"point": e["name"], "id": e["id"], "status": "pending", "error": None}
        row.update({k: _fmt(v) if isinstance(v, (list, tuple)) else v for k, v in e["values"].items()})
        folder = out / "points" / e["name"]
        fail = out / "failed" / f"{e['name']}.json"
        if (folder / "result.json").exists():
            rec = json.loads((folder / "result.json").read_text())
            pdoc = json.loads((folder / "point.json").read_text())
            row["status"] = "done"
            row.update(_flatten_project(pdoc.get("project")))
            row.update({k: (math.nan if v is None else v) for k, v in rec.get("metrics", {}).items()})
            row.update({f"stat.{k}": v for k, v in rec.get("stats", {}).items()})
            row.update({f"time.{k}": v for k, v in rec.get("timings", {}).items()})
        elif fail.exists():
            rec = json.loads(fail.read_text())
            row["status"] = "failed"
            row["error"] = rec.get("error")
            row.update(_flatten_project(rec.get("project")))
        rows.append(row)
    df = pd.DataFrame(rows)
    for c in df.columns:  # Parquet wants one type per column
        if df[c].dtype == object:
            kinds = {type(v) for v in df[c] if v is not None and not (isinstance(v, float) and math.isnan(v))}
            if len(kinds) > 1 or (kinds and not kinds <= {str, bool}):
                df[c] = [None if v is None else str(v) for v in df[c]]
    return df


#: The metrics drawn by default in ``plots/<axis>.png`` (every metric is in the table).
PLOT_METRICS = (
    "coverage", "orientation_error_mean_deg", "orientation_error_p90_deg", "spacing_px", "width_px",
    "endpoints", "t_junctions", "crossings", "t_junctions_1", "t_junctions_2", "crossings_1",
    "crossings_2", "cells_count", "cells_per_mm2", "cell_area_median_px", "diamond_fraction",
)


def _metric_columns(df, names: Iterable[str] | None = None) -> list[str]:
    names = PLOT_METRICS if names is None else tuple(names)
    return [c for c in names if c in df.columns and df[c].dtype.kind in "fiu" and df[c].notna().any()]


def _read_image(path: Path) -> np.ndarray | None:
    try:
        import OpenImageIO as oiio

        inp = oiio.ImageInput.open(str(path))
        if inp is None:
            return None
        try:
            img = inp.read_image(format="float")
        finally:
            inp.close()
        return np.asarray(img, dtype=np.float32)
    except Exception:
        return None


def _thumb(img: np.ndarray, size: int) -> np.ndarray:
    h, w = img.shape[:2]
    k = max(1, int(math.ceil(max(h, w) / size)))
    hh, ww = (h // k) * k, (w // k) * k
    img = img[:hh, :ww]
    return img.reshape(hh // k, k, ww // k, k, *img.shape[2:]).mean(axis=(1, 3))


def write_reports(out_dir: str | os.PathLike[str], points: list[Point] | None = None,
                  sweep: Sweep | None = None) -> dict[str, Path]:
    """Write ``results.csv``, ``results.parquet``, ``contact_sheet.png`` and ``plots/*.png``."""
    out = Path(out_dir)
    df = collect_results(out, points)
    files: dict[str, Path] = {}
    atomic_write_bytes(out / "results.csv", df.to_csv(index=False).encode())
    files["csv"] = out / "results.csv"
    import io

    buf = io.BytesIO()
    df.to_parquet(buf, index=False)
    atomic_write_bytes(out / "results.parquet", buf.getvalue())
    files["parquet"] = out / "results.parquet"
    if sweep is not None:
        axes = list(sweep.axes)
    else:
        axes = list(json.loads((out / "sweep.json").read_text())["sweep"]["axes"])
    outputs = list(sweep.outputs) if sweep is not None else []
    sheet = _contact_sheet(out, df, axes, outputs)
    if sheet is not None:
        files["contact_sheet"] = sheet
    files.update({f"plot:{k}": v for k, v in _plots(out, df, axes).items()})
    return files


def _figure(w_in: float, h_in: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w_in, h_in), dpi=100)
    FigureCanvasAgg(fig)
    return fig


def _save_fig(fig, path: Path) -> None:
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    atomic_write_bytes(path, buf.getvalue())


def _contact_sheet(out: Path, df, axes: list[str], outputs: list[str], size: int = 160) -> Path | None:
    if df.empty:
        return None
    renders = [o.split(":", 1)[1] for o in outputs if o.startswith("render:")]
    prefer = [f"render_{m}.png" for m in renders] + ["height.png", "height0.png", "normal.png"]
    rows = df.head(SHEET_LIMIT)
    n = len(rows)
    cols = int(math.ceil(math.sqrt(n)))
    nrows = int(math.ceil(n / cols))
    fig = _figure(cols * 1.9, nrows * 2.15)
    for k, (_, r) in enumerate(rows.iterrows()):
        ax = fig.add_subplot(nrows, cols, k + 1)
        ax.set_xticks([])
        ax.set_yticks([])
        img = None
        if r["status"] == "done":
            folder = out / "points" / r["point"]
            for name in prefer:
                if (folder / name).exists():
                    img = _read_image(folder / name)
                    if img is not None:
                        break
        if img is not None:
            t = _thumb(img, size)
            if t.ndim == 3 and t.shape[2] == 1:
                t = t[:, :, 0]
            ax.imshow(np.clip(t, 0, 1), cmap="gray" if t.ndim == 2 else None, vmin=0, vmax=1,
                      interpolation="nearest")
        else:
            ax.set_facecolor("#d0d0d0" if r["status"] != "failed" else "#f0c0c0")
            ax.text(0.5, 0.5, r["status"], ha="center", va="center", transform=ax.transAxes, fontsize=8)
        label = "\n".join(f"{a.split('.')[-1]}={_fmt(r[a])}" for a in axes if a in r.index)
        ax.set_title(label or r["point"][:20], fontsize=6)
    fig.subplots_adjust(left=0.01, right=0.99, bottom=0.01, top=0.93, wspace=0.05, hspace=0.35)
    path = out / "contact_sheet.png"
    _save_fig(fig, path)
    return path


def _plots(out: Path, df, axes: list[str]) -> dict[str, Path]:
    done = df[df["status"] == "done"] if "status" in df else df
    metrics = _metric_columns(done)
    if done.empty or not metrics:
        return {}
    (out / "plots").mkdir(exist_ok=True)
    files = {}
    for a in axes:
        if a not in done.columns:
            continue
        x = done[a]
        numeric = x.dtype.kind in "fiu"
        if numeric:
            xv = x.astype(float).to_numpy()
            ticks = None
        else:
            cats = sorted({str(v) for v in x})
            xv = np.array([cats.index(str(v)) for v in x], dtype=float)
            ticks = cats
        cols = min(4, len(metrics))
        nrows = int(math.ceil(len(metrics) / cols))
        fig = _figure(cols * 3.2, nrows * 2.4)
        for k, m in enumerate(metrics):
            ax = fig.add_subplot(nrows, cols, k + 1)
            y = done[m].astype(float).to_numpy()
            ax.plot(xv, y, "o", ms=3, alpha=0.6)
            ux = np.unique(xv[np.isfinite(xv)])
            means = [np.nanmean(y[xv == u]) if np.isfinite(y[xv == u]).any() else np.nan for u in ux]
            ax.plot(ux, means, "-", lw=1.2)
            ax.set_title(m, fontsize=7)
            ax.tick_params(labelsize=6)
            if ticks is not None:
                ax.set_xticks(range(len(ticks)))
                ax.set_xticklabels(ticks, fontsize=6)
        fig.suptitle(f"metrics against {a}", fontsize=9)
        fig.subplots_adjust(left=0.06, right=0.98, bottom=0.06, top=0.9, wspace=0.3, hspace=0.55)
        name = _NAME_OK.sub("_", a)
        path = out / "plots" / f"{name}.png"
        _save_fig(fig, path)
        files[a] = path
    return files
