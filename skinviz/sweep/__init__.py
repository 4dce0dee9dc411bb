"""Parameter sweeps: a grid (or seeded random sample) of projects, run on local worker processes or
on a Dask cluster, with per-point results written atomically, a results table, a contact sheet and
metric plots.

The sweep file (TOML)
---------------------
::

    base = "hand"                      # a preset / part, a project file or a mesh (relative to this file)
    set = ["resolution=256"]           # fixed overrides, as `--set` (optional)
    outputs = ["height", "normal", "metrics", "render:wrinkles"]
    sampling = "grid"                  # or "random" (then `samples` and `seed`)
    samples = 20
    seed = 0

    [axes]                             # names as for `--set`: `scale` or `furrows.scale`
    scale = [0.8, 1.0, 1.2]            # a list
    "furrows.seed" = {start = 0, stop = 3, step = 1}   # a range, stop INCLUDED: 0, 1, 2, 3
    bump = {linspace = [0.2, 0.8, 4]}  # or {start = 0.2, stop = 0.8, num = 4}
    noise = {low = 0.0, high = 0.5}    # random sampling only: uniform (add log = true, integer = true)
    base = ["hand", "foot"]            # the special axis `base` sweeps over projects / parts

    [render]                           # options of skinviz.render.render_image
    size = [320, 240]
    view = [0, 0]                      # azimuth, elevation (degrees)

    [metrics]                          # keyword arguments of skinviz.analysis.metrics.pattern_metrics
    threshold = 0.999

Outputs: ``height`` (16-bit PNG of the height field with noise, row 0 = top), ``height0`` (without
noise), ``normal`` (16-bit PNG, tangent-space normal map, see :mod:`skinviz.wrinkles.normalmap`), ``metrics``
(:func:`skinviz.analysis.metrics.measure_furrows`: :func:`~skinviz.analysis.metrics.pattern_metrics` of the
noise-free height, with the rasterizer's per-field images as masks, its segment records and
centre-line ids for the exact per-field junction counts, the fields interpolated over the texels,
the mesh's projection as region, and in ``units = "mm"`` the texel size), ``render:MODE``
(``overview``, ``edit``, ``height``, ``wrinkles``: a PNG rendered off-screen with VTK).

Results on disk
---------------
``DIR/points/<label>--<id>/`` per finished point: ``point.json`` (axis values and the full project),
``result.json`` (metrics, rasterizer statistics, timings, the outputs written) and the images. The
id is the first 16 hex digits of the SHA-256 of the canonical JSON of the resolved project plus the
render and metric options, so the same parameters always map to the same folder, whatever the sweep
file. A folder is written as ``points/.tmp-*`` and renamed into place when complete (the rename is
atomic), so a killed run leaves only complete points (stale ``.tmp-*`` folders are removed by the
next run). A re-run skips points whose folder holds every requested output, so it is idempotent.
Before anything runs, every point is made and checked (:func:`expand_points`): axis names that
are no parameter, values out of range, a base that does not open and sweeps of more than
``max_points`` (:data:`MAX_POINTS`, counted before any point is made) are a :class:`SweepError`.
Axis values go through their parameter's type (``1`` of a float parameter is ``1.0``), so equal
parameters are one point. A point that fails in its worker (a mesh that does not load, an
exception, a dead worker, ``timeout``, an error writing its folder) is recorded in
``DIR/failed/<label>--<id>.json`` with its error and traceback and does not stop the others; a
re-run retries it (``retry_failed=False`` does not, and counts it as ``not_retried``;
``rerun_failed=True`` runs only such points; ``only`` selects points by value,
:func:`select_points`). ``DIR/events.jsonl`` logs each run's start, every point done or failed
(with the run id) and its end (or ``interrupted``). ``DIR/.lock`` keeps two runs out of one folder.
SIGINT and SIGTERM stop a run cleanly (:class:`SweepInterrupted`); local workers die with the
coordinator, whatever kills it.

Then the reports (:mod:`skinviz.sweep.reports`; ``skinviz sweep FILE -o DIR --report-only``
writes them again): ``results.csv`` / ``results.parquet``, one row per point in the folder (every
finished or failed point of any grid run into it, and the latest grid's pending ones), with a
``grid`` column naming the sweep definition each came from (``grids.json`` keeps them), one column
per parameter under its full dotted name (``furrows.scale``), per metric, rasterizer statistic
(``stat.*``), timing (``time.*``) and image (``image.*``); ``columns.json``, the data dictionary
(kind, unit, description; swept, empty and constant columns are flagged, not dropped), which
``results.parquet`` carries too (each field's ``unit``, ``kind`` and ``description`` metadata, and
the whole dictionary under the schema's ``skinviz.columns`` key);
``sheets/*.png``, a contact sheet per pair of swept axes (height tiles cropped to one region of the
skin and on one grey range for the sweep, stated on the sheet; render tiles zoomed to the same
piece of skin, which each point's worker records in ``result.json`` as ``region``,
:mod:`skinviz.sweep.regions`; the first sheet also as ``contact_sheet.png``);
``plots/<parameter>.png`` (each metric of ``PLOT_METRICS`` against that parameter, the other axes
as lines with a marker each, means and standard deviations over the seeds, units on the axes;
lines that coincide drawn side by side and named in a note, a metric constant over all points a
note instead of a panel, flagged points marked); and ``report.html`` (static, from a Jinja2
template: definition, the flags of degenerate points (:mod:`skinviz.sweep.report_flags`),
summary per parameter, heatmaps, contact sheets whose every tile links to its full-size image,
ranking with the flags, every point's maps, failures; wide tables scroll inside their box). In a
notebook, :func:`load` gives the table of finished points as a DataFrame indexed by the swept
parameters.

Execution
---------
Points are computed by :func:`compute_point` (:mod:`skinviz.sweep.compute`) in worker processes,
which return the encoded files as bytes; the coordinating process writes them, so a Dask cluster
needs no shared file system.
Both paths are one loop over a ``concurrent.futures.Executor`` (:mod:`skinviz.sweep.executors`):
locally a ``ProcessPoolExecutor`` with the *spawn* start method (default: ``os.cpu_count()``
workers; a worker that dies fails only its point), with ``scheduler=ADDRESS`` the executor of a
``distributed.Client`` on an existing cluster. Each worker process
caches the last texture mesh (mesh, fields and projection depend only on the mesh, projection,
interpolation and constraints), so sweeping furrow or shading parameters pays for them once per
worker. Results are bit-identical either way (the rasterizer is deterministic).


Modules
-------
``spec`` (the sweep file), ``points`` (expansion, ids), ``compute`` (the worker side), ``regions``
(the piece of skin the sheets show), ``store`` (the folder on disk), ``executors`` (running the
points), ``results`` (the table), ``report_sheets``, ``report_plots``, ``report_flags`` and
``reports`` (the reports; ``templates/report.html.j2``). The benchmark is :func:`skinviz.bench.sweep.bench_sweep`.
"""
from __future__ import annotations

from skinviz.sweep.compute import compute_point
from skinviz.sweep.executors import SweepInterrupted, SweepReport, run_point, run_sweep
from skinviz.sweep.points import MAX_POINTS, Point, count_points, expand_points, point_id, select_points
from skinviz.sweep.reports import PLOT_METRICS, SHEET_LIMIT, collect_results, column_info, load, write_reports
from skinviz.sweep.spec import OUTPUT_KINDS, RENDER_MODES, Sweep, SweepError, load_sweep, parse_sweep

__all__ = [
    "SweepError",
    "Sweep",
    "Point",
    "SweepReport",
    "SweepInterrupted",
    "load_sweep",
    "parse_sweep",
    "expand_points",
    "count_points",
    "select_points",
    "MAX_POINTS",
    "point_id",
    "compute_point",
    "run_point",
    "run_sweep",
    "collect_results",
    "column_info",
    "load",
    "write_reports",
    "OUTPUT_KINDS",
    "RENDER_MODES",
    "PLOT_METRICS",
    "SHEET_LIMIT",
]
