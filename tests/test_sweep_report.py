"""Sweep reports a researcher can read: the tidy table and its data dictionary, load(),
contact sheets, plots and report.html, from a small real sweep (resolution 128, 8 points)."""
from __future__ import annotations

import html
import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from skinviz.sweep import load, load_sweep, run_sweep
from skinviz.sweep.reports import collect_results, column_info, contact_sheets, plot_axis, swept_columns

SWEEP = """
base = "hand"
set = ["resolution=128"]
outputs = ["height", "normal", "metrics", "render:wrinkles"]
[axes]
"furrows.seed" = [0, 1]
scale = [0.8, 1.2]
bump = [0.3, 0.8]
[render]
size = [128, 128]
"""
AXES = ["furrows.seed", "furrows.scale", "furrows.bump"]


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    pytest.importorskip("vtk")
    root = tmp_path_factory.mktemp("report")
    (root / "grid.toml").write_text(SWEEP)
    rep = run_sweep(load_sweep(root / "grid.toml"), root / "out", workers=2, progress=False)
    assert rep.done == 8 and rep.failed == 0, rep.errors
    return root


def test_table_columns_unique_and_documented(swept):
    out = swept / "out"
    df = pd.read_parquet(out / "results.parquet")
    assert len(df) == 8 and (df["status"] == "done").all()
    assert df.columns.is_unique and list(pd.read_csv(out / "results.csv").columns) == list(df.columns)
    info = json.loads((out / "columns.json").read_text())
    assert list(info) == list(df.columns)
    assert all(set(v) >= {"kind", "unit", "description", "swept", "empty", "constant"} and v["description"]
               for v in info.values())
    # one column per parameter, under its full dotted name: the axis `scale` is furrows.scale, once
    assert "scale" not in df.columns and "bump" not in df.columns
    assert {c for c, v in info.items() if v["swept"]} == set(AXES)
    assert sorted(df["furrows.scale"].unique()) == [0.8, 1.2]
    kinds = {v["kind"] for v in info.values()}
    assert kinds == {"meta", "parameter", "metric", "statistic", "timing", "image"}
    units = {c: info[c]["unit"] for c in ("orientation_error_mean_deg", "spacing_mm", "cells_per_mm2",
                                          "cell_area_median_mm2", "t_junctions_1", "time.total", "coverage")}
    assert units == {"orientation_error_mean_deg": "deg", "spacing_mm": "mm", "cells_per_mm2": "1/mm^2",
                     "cell_area_median_mm2": "mm^2", "t_junctions_1": "count", "time.total": "s",
                     "coverage": "fraction"}
    # empty and constant columns are kept and flagged, and the flags are true to the data
    for c, v in info.items():
        present = df[c].dropna()
        assert v["empty"] == present.empty
        assert v["constant"] == (not present.empty and present.astype(str).nunique() == 1)
    assert info["furrows.scale"]["constant"] is False and info["projection.resolution"]["constant"] is True


def test_parquet_file_carries_the_units_itself(swept):
    """The units travel inside results.parquet: read with pyarrow alone (no pandas, no columns.json),
    each field's metadata and the schema's data dictionary agree with columns.json."""
    import pyarrow.parquet as pq

    out = swept / "out"
    schema = pq.read_schema(out / "results.parquet")
    info = json.loads((out / "columns.json").read_text())
    assert schema.names == list(info)
    units = {f.name: f.metadata[b"unit"].decode() for f in schema}
    assert units == {c: v["unit"] for c, v in info.items()}
    assert units["spacing_mm"] == "mm" and units["time.total"] == "s" and units["cells_per_mm2"] == "1/mm^2"
    assert all(f.metadata[b"description"] and f.metadata[b"kind"].decode() == info[f.name]["kind"] for f in schema)
    assert json.loads(schema.metadata[b"skinviz.columns"]) == info
    assert b"pandas" in schema.metadata  # pandas still reads its own dtypes back


def test_table_covers_every_grid_run_into_the_folder(swept, tmp_path):
    out = tmp_path / "out"
    shutil.copytree(swept / "out", out)
    (tmp_path / "second.toml").write_text(SWEEP.replace("scale = [0.8, 1.2]", "scale = [1.6]")
                                          .replace("bump = [0.3, 0.8]", "bump = [0.3]"))
    rep = run_sweep(load_sweep(tmp_path / "second.toml"), out, workers=2, progress=False)
    assert rep.done == 2
    df = collect_results(out)
    assert len(df) == 10 and (df["status"] == "done").all() and df["id"].is_unique
    grids = df.groupby("grid")["point"].count().to_dict()
    assert sorted(grids.values()) == [2, 8] and all(re.fullmatch(r"(grid|second)\.toml@[0-9a-f]{8}", g)
                                                    for g in grids)
    assert df["in_latest_grid"].sum() == 2
    assert sorted(df["furrows.scale"].unique()) == [0.8, 1.2, 1.6]
    # the report of the latest grid shows the older points too
    rows = json.loads((out / "grids.json").read_text())
    assert sum(len(g["points"]) for g in rows.values()) == 10


def test_load_gives_a_multiindex_and_image_paths(swept):
    df = load(swept / "out")
    assert list(df.index.names) == AXES and len(df) == 8 and df.index.is_unique
    assert df.loc[(1, 1.2, 0.8)]["status"] == "done"
    for c in ("image.height", "image.normal", "image.render_wrinkles"):
        assert all(Path(p).is_absolute() and Path(p).is_file() for p in df[c])
    assert df.attrs["columns"]["furrows.scale"]["swept"]


def test_load_refuses_a_folder_that_is_no_sweep(tmp_path):
    from skinviz.sweep import SweepError

    with pytest.raises(SweepError, match="not a sweep folder"):
        load(tmp_path)


def test_contact_sheets_show_the_effect(swept):
    out = swept / "out"
    df = collect_results(out)
    sheets = contact_sheets(out, df, swept_columns(out, df), ["render:wrinkles"])
    heights = [s for s in sheets if s.kind == "height"]
    renders = [s for s in sheets if s.kind == "render"]
    # one sheet per pair of swept axes, as a 2 x 2 grid each (the third axis fixed)
    assert [(s.rows, s.cols) for s in heights] == [("furrows.seed", "furrows.scale"),
                                                   ("furrows.seed", "furrows.bump"),
                                                   ("furrows.scale", "furrows.bump")]
    assert len(renders) == 3 and all(len(s.tiles) == 4 for s in sheets)
    assert all(s.path.is_file() and s.path.stat().st_size > 5000 for s in sheets)
    lo, hi = heights[0].value_range
    assert 0 < lo < hi <= 1 and hi - lo < 0.9  # the heights' own band, not the fixed 0-1 that left tiles pale
    for s in heights:
        assert s.value_range == (lo, hi)  # one range for the whole sweep
        pix = np.concatenate([t.ravel() for t in s.tiles])
        p1, p99 = np.percentile(pix, [1, 99])
        assert p99 - p1 > 0.5, (s.path.name, p1, p99)
        raw = pix * (hi - lo) + lo  # the heights the tiles show: stretched, not clipped away
        assert p99 - p1 > np.percentile(raw, 99) - np.percentile(raw, 1)
        assert all(t.shape[0] == t.shape[1] for t in s.tiles)  # 1:1 crops
        texts = [t for t in s.figure.findobj(lambda o: hasattr(o, "get_fontsize") and hasattr(o, "get_text"))
                 if t.get_text()]
        assert texts and min(t.get_fontsize() for t in texts) >= 10
        assert any(f"{lo:.4f}" in t.get_text() and f"{hi:.4f}" in t.get_text() for t in texts)
    # the render tiles are zoomed: a crop, not the whole 128 px view
    assert all(t.shape[0] < 100 for t in renders[0].tiles)


def test_unreadable_image_is_a_gap_not_a_crash(swept, tmp_path):
    from skinviz.sweep.reports import _read_image

    out = tmp_path / "out"
    shutil.copytree(swept / "out", out)
    victim = sorted((out / "points").iterdir())[1] / "height.png"
    victim.write_bytes(victim.read_bytes()[:200])  # truncated
    assert _read_image(victim) is None
    df = collect_results(out)
    sheets = contact_sheets(out, df, swept_columns(out, df))
    assert sum(len(s.tiles) for s in sheets if s.kind == "height") < 12


def test_plots_have_labelled_axes_categories_and_error_bars(swept):
    out = swept / "out"
    df = collect_results(out)
    axes = swept_columns(out, df)
    info = column_info(df, axes)
    for a in axes:
        fig = plot_axis(df, a, axes, info)
        panels = [ax for ax in fig.axes if ax.has_data()]
        assert panels
        for ax in panels:
            assert ax.get_xlabel().startswith(a) and ax.get_ylabel()
            metric = ax.get_ylabel().split(" ")[0]
            unit = info[metric]["unit"]
            assert unit in ax.get_ylabel()
        lines = panels[0].get_legend().get_texts()
        others = [o for o in axes if o != a and not o.endswith("seed")]
        assert len(lines) == (2 ** len(others))  # one line per combination of the other (non-seed) axes
        bars = [c for c in panels[0].containers if c.has_yerr]
        if a == "furrows.seed":  # categories, and nothing to average over
            assert [t.get_text() for t in panels[0].get_xticklabels()] == ["0", "1"] and not bars
        else:  # mean over the seeds, with error bars and the count
            assert len(bars) == len(lines) and all("n=2" in t.get_text() for t in lines)
    assert {p.name for p in (out / "plots").iterdir()} == {f"{a}.png" for a in axes}
    assert "[deg]" in plot_axis(df, "furrows.scale", axes, info).axes[1].get_ylabel()


def _chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


def test_report_html_loads_in_headless_chromium(swept, tmp_path):
    browser = _chromium()
    if browser is None:
        if os.environ.get("CI"):
            pytest.fail("chromium is not installed; .ci/setup installs it")
        pytest.skip("no chromium (bash .ci/setup installs it)")
    out = swept / "out"
    # one failed point, recorded as a run records it, must be listed with its reason
    fail = out / "failed" / "seed=9_scale=1_bump=0--00000000deadbeef.json"
    fail.write_text(json.dumps({"status": "failed", "values": {"furrows.seed": 9}, "error": "made to fail: test",
                                "traceback": "", "project": None, "run": "r", "time": 0}))
    try:
        from skinviz.cli.sweep import main

        assert main(["sweep", str(swept / "grid.toml"), "-o", str(out), "--report-only"]) == 0
        page = out / "report.html"
        text = page.read_text()
        assert "http:" not in text and "https:" not in text  # self-contained: nothing from outside
        proc = subprocess.run([browser, "--headless", "--disable-gpu", "--no-sandbox", "--enable-logging=stderr",
                               "--v=0", f"--user-data-dir={tmp_path / 'profile'}", "--dump-dom", page.as_uri()],
                              capture_output=True, text=True, timeout=120)
    finally:
        fail.unlink()
    assert proc.returncode == 0, proc.stderr[-2000:]
    dom = proc.stdout
    assert 'data-ready="1"' in dom and "data-js-error=" not in dom  # the inline script ran to its end
    assert 'data-broken-images="0"' in dom  # every image (sheets, plots, maps, renders) loaded
    console = [line for line in proc.stderr.splitlines() if ":CONSOLE" in line]
    assert not console, console
    df = collect_results(out)
    ids = list(df.loc[df["status"] == "done", "id"])
    assert len(ids) == 8 and all(f'id="p-{i}"' in dom for i in ids)  # every point has its section
    assert "00000000deadbeef" in dom and "made to fail: test" in dom
    for section in ("definition", "summary", "heatmaps", "sheets", "plots", "ranking", "points", "failed"):
        assert f'id="{section}"' in dom
    done = df[df["status"] == "done"]
    varied = [m for m in _plot_metrics(df) if done[m].astype(float).nunique() > 1]
    assert 0 < len(varied) < len(_plot_metrics(df))  # this sweep has constant metrics: a note, no heatmap
    assert dom.count('<table class="heat"') == len(varied)
    note = re.search(r'id="constant-metrics">([^<]*)<', dom).group(1)
    assert all(m in note for m in _plot_metrics(df) if m not in varied)
    # every tile of the contact sheets links to its point's full-size image, inside the sheet
    links = re.findall(r'<a class="tile" href="([^"]+)"', dom)
    sheets = contact_sheets(out, df, swept_columns(out, df), ["render:wrinkles"])
    assert len(links) == sum(len(s.tiles) for s in sheets) == 24
    assert all((out / h).is_file() and re.fullmatch(r"points/[^/]+/(height|render_wrinkles)\.png", h) for h in links)
    assert re.search(r'data-tile-links="(\d+)"', dom).group(1) == "24"  # laid out over their sheet's image
    assert all(f'<a href="{r}"><img src="{r}"' in dom for r in done["image.height"])  # the points' maps too
    # the flags: explained once, and a badge on every flagged point of the ranking
    from skinviz.sweep.report_flags import FLAG_RULES, point_flags

    flags = point_flags(done, swept_columns(out, df))
    assert 'id="flags-table"' in dom and all(r.meaning in html.unescape(dom) for r in FLAG_RULES)
    ranking = dom[dom.index('id="ranking-table"'):dom.index('id="points"')]
    assert ranking.count('class="flagged"') == len(flags) > 0


def test_wide_ranking_scrolls_inside_its_box(swept, tmp_path):
    browser = _chromium()
    if browser is None:
        if os.environ.get("CI"):
            pytest.fail("chromium is not installed; .ci/setup installs it")
        pytest.skip("no chromium (bash .ci/setup installs it)")
    page = swept / "out" / "report.html"
    proc = subprocess.run([browser, "--headless", "--disable-gpu", "--no-sandbox", "--window-size=700,900",
                           f"--user-data-dir={tmp_path / 'profile'}", "--dump-dom", page.as_uri()],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    dom = proc.stdout
    page_w = int(re.search(r'data-page-width="(\d+)"', dom).group(1))
    view_w = int(re.search(r'data-viewport-width="(\d+)"', dom).group(1))
    inner, box = (int(v) for v in re.search(r'data-ranking-scroll="(\d+) (\d+)"', dom).groups())
    assert inner > view_w  # the ranking is wider than the window ...
    assert box <= view_w and page_w <= view_w  # ... and scrolls in its box: the page is no wider than the window


def _plot_metrics(df):
    from skinviz.sweep.reports import _metric_columns

    return _metric_columns(df[df["status"] == "done"])


def test_grid_of_a_point_run_without_reports_is_its_run(tmp_path):
    from skinviz.sweep import parse_sweep

    s = parse_sweep({"set": ["resolution=64"], "outputs": ["height"], "axes": {"scale": [0.9]}})
    out = tmp_path / "o"
    rep = run_sweep(s, out, workers=1, progress=False, reports=False)
    df = collect_results(out)
    assert list(df["grid"]) == [f"run:{rep.run_id}"] and not (out / "grids.json").exists()
    # a later report records the latest definition (sweep.json) and names the point's grid by it
    from skinviz.sweep import write_reports

    write_reports(out)
    df = collect_results(out)
    assert re.fullmatch(r"sweep@[0-9a-f]{8}", df["grid"][0]) and df["in_latest_grid"][0]
    info = json.loads((out / "columns.json").read_text())
    assert info["furrows.scale"]["swept"] and "image.height" in info


def _names(flags, idx):
    return {r.name for r in flags.get(idx, [])}


def test_flags_follow_their_rules(swept):
    from skinviz.sweep.report_flags import FLAG_RULES, point_flags
    from skinviz.sweep.reports import axis_plot

    out = swept / "out"
    df = collect_results(out)
    axes = swept_columns(out, df)
    done = df[df["status"] == "done"]
    flags = point_flags(done, axes)
    for idx, r in done.iterrows():
        assert ("saturated" in _names(flags, idx)) == (r["coverage"] > 0.8)
        assert ("no-furrows" in _names(flags, idx)) == (r["coverage"] < 0.002)
    for _, g in done.groupby(["furrows.seed", "furrows.bump"]):  # spacing along scale, the rest equal
        lo, hi = g.sort_values("furrows.scale").index
        drops = any(done.loc[hi, c] < 0.99 * done.loc[lo, c] for c in ("spacing_px", "spacing_mm")
                    if np.isfinite(done.loc[[lo, hi], c].astype(float)).all())
        assert ("spacing-not-monotonic" in _names(flags, hi)) == drops
        assert "spacing-not-monotonic" not in _names(flags, lo)
    # each rule turns on and off with its metric
    d = done.copy()
    i0, i1, i2 = d.index[:3]
    d.loc[i0, "coverage"], d.loc[i1, "coverage"], d.loc[i2, "spacing_px"] = 0.5, 0.001, np.nan
    f2 = point_flags(d, axes)
    assert not _names(f2, i0) & {"saturated", "no-furrows"} and "no-furrows" in _names(f2, i1)
    assert "saturated" not in _names(f2, i1) and "no-spacing" in _names(f2, i2)
    for sign in (1, -1):
        for c in ("spacing_px", "spacing_mm"):
            d[c] = 10 + sign * 5 * d["furrows.scale"].astype(float)
        f3 = point_flags(d, axes)
        got = {i for i in d.index if "spacing-not-monotonic" in _names(f3, i)}
        assert got == (set(d.index[d["furrows.scale"] == 1.2]) if sign < 0 else set())
    # the plots mark flagged points with the flag's marker
    used = {r.name for v in flags.values() for r in v}
    assert used
    fig = axis_plot(df, "furrows.scale", axes, column_info(df, axes), flags=flags).figure
    markers = {ln.get_marker() for ax in fig.axes for ln in ax.get_lines() if ln.get_markeredgecolor() == "#d00000"}
    assert markers == {r.marker for r in FLAG_RULES if r.name in used}


def test_coinciding_lines_are_drawn_apart_and_constant_metrics_are_notes(swept):
    from skinviz.sweep.reports import axis_plot

    out = swept / "out"
    df = collect_results(out)
    axes = swept_columns(out, df)
    done = df[df["status"] == "done"]
    plot = axis_plot(df, "furrows.scale", axes, column_info(df, axes))
    texts = [t.get_text() for t in plot.figure.texts]
    for m in plot.metrics:
        means = done.groupby(["furrows.bump", "furrows.scale"])[m].mean().unstack().to_numpy()
        span = means.max() - means.min()
        same = bool(np.all(np.abs(means[0] - means[1]) <= max(1e-3 * span, 1e-9 * np.abs(means).max())))
        assert (m in plot.coincide) == same, m
        ax = next(a for a in plot.figure.axes if a.get_ylabel().split(" ")[0] == m)
        data = [c.lines[0] for c in ax.containers]
        assert len(data) == 2 and data[0].get_marker() != data[1].get_marker()  # a marker per line
        x0, x1 = (np.asarray(ln.get_xdata(), dtype=float) for ln in data)
        assert (not np.allclose(x0, x1)) == same  # coinciding lines side by side, the others where they are
        if not same:
            assert np.allclose(x0, [0.8, 1.2])
    assert plot.coincide and any("bump=0.3 and bump=0.8 coincide" in t and all(m in t for m in plot.coincide)
                                 for t in texts)
    assert plot.coincide.get("coverage") == [["bump=0.3", "bump=0.8"]]  # bump does not move the furrows
    constant = [m for m in _plot_metrics(df) if done[m].astype(float).nunique() == 1]
    assert constant and sorted(plot.constant) == sorted(constant)
    ylabels = {a.get_ylabel().split(" ")[0] for a in plot.figure.axes if a.has_data()}
    assert ylabels == set(plot.metrics) and not ylabels & set(constant)
    assert any("constant over all points" in t and all(f"{m} = " in t for m in constant) for t in texts)


def test_render_tiles_show_the_height_crops_piece_of_skin(swept):
    """The crop's centre texel lies on a surface point that projects (by VTK's own camera) into the
    central half of the render tile's box, and is the surface VTK picks there (not hidden)."""
    from vtkmodules.vtkRenderingCore import vtkCellPicker

    from skinviz.pipeline import Pipeline
    from skinviz.project import Project
    from skinviz.render import SkinRenderer

    out = swept / "out"
    df = collect_results(out)
    sheets = contact_sheets(out, df, swept_columns(out, df), ["render:wrinkles"])
    for name in sorted(df["point"])[:2]:
        rec = json.loads((out / "points" / name / "result.json").read_text())
        crop, box = rec["region"]["crop"], rec["region"]["render_box"]
        doc = json.loads((out / "points" / name / "point.json").read_text())["project"]
        pipe = Pipeline(Project.from_dict(doc, source="point"))
        tex, maps, scene = pipe.texture(), pipe.maps(), pipe.scene()
        H, W = maps.faceid.shape
        side = crop[2] * min(H, W)
        row, col = rec["region"]["centre_texel"]
        assert abs(row + 0.5 - (crop[1] * H + side / 2)) <= side / 4
        assert abs(col + 0.5 - (crop[0] * W + side / 2)) <= side / 4
        f = maps.faceid[row, col]
        assert f >= 0
        tri = tex.faces[f]
        a, b, c = tex.uv[tri]
        s, t = col + 0.5, H - row - 0.5
        m = np.array([[b[0] - a[0], c[0] - a[0]], [b[1] - a[1], c[1] - a[1]]])
        l1, l2 = np.linalg.solve(m, [s - a[0], t - a[1]])
        p = (1 - l1 - l2) * scene.points[tri[0]] + l1 * scene.points[tri[1]] + l2 * scene.points[tri[2]]
        with SkinRenderer(scene, size=(128, 128)) as r:
            r.set_view((0.0, 0.0))
            r.render()
            r.renderer.SetWorldPoint(*p, 1.0)
            r.renderer.WorldToDisplay()
            x, y, _ = r.renderer.GetDisplayPoint()
            picker = vtkCellPicker()
            picker.SetTolerance(0.0005)
            assert picker.Pick(x, y, 0, r.renderer)
            hit = np.array(picker.GetPickPosition())
        row_px = 128 - y
        bx, by, bs = box[0] * 128, box[1] * 128, box[2] * 128
        assert abs(x - (bx + bs / 2)) <= bs / 4 and abs(row_px - (by + bs / 2)) <= bs / 4, (x, row_px, box)
        assert np.linalg.norm(hit - p) < 0.02 * scene.diagonal  # the surface seen there is the crop's
    boxes = {tuple(json.loads((out / "points" / n / "result.json").read_text())["region"]["render_box"])
             for n in df["point"]}
    assert all(s.crop in boxes for s in sheets if s.kind == "render")  # the sheets crop by the recorded boxes
