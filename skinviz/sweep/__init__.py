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
the mesh's projection as region, and in ``units = "mm"`` the texel size), ``render:MODE`` (``overview``, ``edit``, ``height``, ``wrinkles``: a
PNG rendered off-screen with VTK).

Results on disk
---------------
``DIR/points/<label>--<id>/`` per finished point: ``point.json`` (axis values and the full project),
``result.json`` (metrics, rasterizer statistics, timings, the outputs written) and the images. The
id is the first 16 hex digits of the SHA-256 of the canonical JSON of the resolved project plus the
render and metric options, so the same parameters always map to the same folder, whatever the sweep
file. A folder is written as ``points/.tmp-*`` and renamed into place when complete (the rename is
atomic), so a killed run leaves only complete points (stale ``.tmp-*`` folders are removed by the
next run). A re-run skips points whose folder holds every requested output, so it is idempotent.
A point that fails (bad parameter value, exception, dead worker) is recorded in
``DIR/failed/<label>--<id>.json`` with its error and traceback and does not stop the others; a
re-run retries it (``retry_failed=False`` does not). ``DIR/events.jsonl`` logs each run's start and
every point done or failed (with the run id). ``DIR/.lock`` keeps two runs out of one folder.

Then ``results.csv`` / ``results.parquet`` (one row per point: status, the axis values, every
parameter of the project as ``section.name``, every metric and statistic), ``contact_sheet.png``
(labelled thumbnails of the first render output, else the height; at most ``SHEET_LIMIT`` points)
and ``plots/<axis>.png`` (each metric of ``PLOT_METRICS`` against that axis: every point, and the
mean per value).

Execution
---------
Points are computed by :func:`compute_point` in worker processes, which return the encoded files
as bytes; the coordinating process writes them, so a Dask cluster needs no shared file system.
Locally a ``ProcessPoolExecutor`` with the *spawn* start method (default: ``os.cpu_count()``
workers); with ``scheduler=ADDRESS`` an existing ``dask.distributed`` cluster. Each worker process
caches the last texture mesh (mesh, fields and projection depend only on the mesh, projection,
interpolation and constraints), so sweeping furrow or shading parameters pays for them once per
worker. Results are bit-identical either way (the rasterizer is deterministic).
"""
from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import os
import random
import re
import shutil
import sys
import tempfile
import time
import traceback
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np

from skinviz.params import DISPLAY_MODES, PROJECT_SECTIONS, ParameterError
from skinviz.project import Project, ProjectError, atomic_write_bytes, open_target
from skinviz.errors import SkinvizError

__all__ = [
    "SweepError",
    "Sweep",
    "Point",
    "load_sweep",
    "parse_sweep",
    "expand_points",
    "point_id",
    "compute_point",
    "run_point",
    "run_sweep",
    "collect_results",
    "write_reports",
    "bench_sweep",
    "OUTPUT_KINDS",
]

OUTPUT_KINDS = ("height", "height0", "normal", "metrics")
RENDER_MODES = DISPLAY_MODES
SHEET_LIMIT = 400
_SECTIONS = PROJECT_SECTIONS
_NAME_OK = re.compile(r"[^A-Za-z0-9.=+,_-]+")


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


def load_sweep(path: str | os.PathLike[str]) -> Sweep:
    """Read and validate a sweep file (TOML)."""
    import tomllib

    path = Path(path)
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise SweepError(f"{path}: no such sweep file") from None
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(f"{path}: not valid TOML ({exc})") from exc
    return parse_sweep(doc, base_dir=str(path.resolve().parent), source=str(path))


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
        if not isinstance(n, int) or n < 1:
            raise SweepError(f"{where}: linspace count must be a positive integer, got {n!r}")
        return tuple(_round(v) for v in np.linspace(float(a), float(b), n))
    if keys <= {"start", "stop", "step"} and {"start", "stop"} <= keys:
        a, b, st = spec["start"], spec["stop"], spec.get("step", 1)
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (a, b, st)) or st == 0:
            raise SweepError(f"{where}: range needs numeric start, stop and a non-zero step; got {spec!r}")
        if (b - a) / st < 0:
            raise SweepError(f"{where}: range from {a} to {b} by {st} is empty")
        n = int(math.floor((b - a) / st + 1e-9)) + 1
        if n > 1_000_000:
            raise SweepError(f"{where}: range has {n} values; too many")
        if all(isinstance(v, int) for v in (a, b, st)):
            return tuple(a + k * st for k in range(n))
        return tuple(_round(a + k * st) for k in range(n))
    if {"low", "high"} <= keys <= {"low", "high", "log", "integer"}:
        if sampling != "random":
            raise SweepError(f"{where}: {{low, high}} is a distribution; it needs sampling = \"random\"")
        lo, hi = spec["low"], spec["high"]
        if not (isinstance(lo, (int, float)) and isinstance(hi, (int, float)) and lo <= hi):
            raise SweepError(f"{where}: needs numbers low <= high, got {spec!r}")
        if spec.get("log") and lo <= 0:
            raise SweepError(f"{where}: log sampling needs low > 0")
        return {"low": lo, "high": hi, "log": bool(spec.get("log", False)), "integer": bool(spec.get("integer", False))}
    raise SweepError(f"{where}: unknown form {spec!r}; expected a list, {{start, stop, step}}, {{linspace = [a, b, n]}}"
                     f" or {{low, high}}")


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
    if sampling == "random" and (not isinstance(samples, int) or samples < 1):
        raise SweepError(f"{source}: random sampling needs samples = a positive integer")
    if not isinstance(seed, int):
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
    if metrics:
        import inspect

        from skinviz.analysis.metrics import pattern_metrics

        ok = set(inspect.signature(pattern_metrics).parameters) - {"height", "field1", "field2", "masks",
                                                                    "segments", "ids", "periodic",
                                                                    "region", "texel_size_mm"}
        bad = sorted(set(metrics) - ok)
        if bad:
            raise SweepError(f"{source}: unknown [metrics] options {', '.join(bad)}; known: {', '.join(sorted(ok))}")
    return Sweep(base=base, settings=tuple(settings), axes=axes, outputs=tuple(dict.fromkeys(outputs)),
                 sampling=sampling, samples=int(samples), seed=int(seed), render=dict(render),
                 metrics=dict(metrics), base_dir=base_dir)


# --------------------------------------------------------------------------------- points ---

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
    from skinviz.cli import apply_settings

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
            points.setdefault(pid, Point(values, pid, f"{_label(values)}--{pid}", None, None, f"{type(exc).__name__}: {exc}"))
            continue
        doc = _project_doc(project)
        pid = point_id(doc, extra)
        points.setdefault(pid, Point(values, pid, f"{_label(values)}--{pid}", doc, project.base_dir))
    return list(points.values())


# ----------------------------------------------------------------------------- the work ------

_WORKER_CACHE: dict[str, Any] = {}


def _pipeline(project: Project):
    """This worker's pipeline, switched to ``project`` (the stages a point shares with the previous
    one, such as the mesh, fields and texture of a furrow-parameter sweep, are kept)."""
    from skinviz.pipeline import Pipeline

    pipe = _WORKER_CACHE.get("pipeline")
    if pipe is None:
        pipe = _WORKER_CACHE["pipeline"] = Pipeline(project)
    else:
        pipe.update(project)
    return pipe


def _png16(img: np.ndarray) -> bytes:
    return _encode(img, "png", 16)


def _encode(img: np.ndarray, ext: str, bits: int) -> bytes:
    import OpenImageIO as oiio

    arr = np.ascontiguousarray(img)
    if arr.ndim == 2:
        arr = arr[:, :, None]
    h, w, c = arr.shape
    if bits == 16:
        data = np.clip(np.rint(np.clip(arr, 0.0, 1.0) * 65535.0), 0, 65535).astype(np.uint16)
        fmt = oiio.UINT16
    else:
        data = arr.astype(np.uint8) if arr.dtype == np.uint8 else np.clip(np.rint(arr * 255.0), 0, 255).astype(np.uint8)
        fmt = oiio.UINT8
    fd, path = tempfile.mkstemp(suffix=f".{ext}")
    os.close(fd)
    try:
        out = oiio.ImageOutput.create(path)
        if out is None:
            raise OSError(f"cannot encode .{ext}: {oiio.geterror()}")
        try:
            if not out.open(path, oiio.ImageSpec(w, h, c, fmt)) or not out.write_image(data):
                raise OSError(f"cannot encode .{ext}: {out.geterror()}")
        finally:
            out.close()
        return Path(path).read_bytes()
    finally:
        os.unlink(path)


def _render_options(mode: str, project: Project, opts: dict[str, Any]) -> dict[str, Any]:
    kw: dict[str, Any] = {"mode": mode, "shading": project.shading}
    for k in ("size", "light", "view", "background"):
        if k in opts:
            kw[k] = tuple(opts[k])
    for k in ("parallel", "only_edited", "zoom"):
        if k in opts:
            kw[k] = opts[k]
    return kw


def compute_point(project_doc: dict[str, Any], base_dir: str | None, outputs: Iterable[str],
                  render: dict[str, Any] | None = None, metrics: dict[str, Any] | None = None) -> dict[str, Any]:
    """The work of one point, in a worker: fields, texture, furrows, noise, normal maps, outputs.

    Returns
    -------
    dict
        ``files`` (file name -> encoded bytes), ``metrics`` (flat dict), ``stats`` (rasterizer
        counters), ``timings`` (seconds), ``worker`` (process id); or ``error`` and ``traceback``
        if the point failed (this function does not raise for a bad point).
    """
    t0 = time.perf_counter()
    try:
        from skinviz.wrinkles.normalmap import encode_normals

        outputs = tuple(outputs)
        project = Project.from_dict(project_doc, source="point", base_dir=base_dir)
        pipe = _pipeline(project)
        tex = pipe.texture()
        t1 = time.perf_counter()
        fp = project.furrows
        want_metrics = "metrics" in outputs
        if want_metrics:
            from skinviz.analysis.metrics import segment_capacity

            maps = pipe.maps(keep_fields=True, record_segments=segment_capacity(tex.width, tex.height))
        else:
            maps = pipe.maps()
        res, h = maps.furrows, maps.height
        t2 = time.perf_counter()
        renders = [o.split(":", 1)[1] for o in outputs if o.startswith("render:")]
        files: dict[str, bytes] = {}
        if "height" in outputs:
            files["height.png"] = _png16(h)
        if "height0" in outputs:
            files["height0.png"] = _png16(maps.height0)
        if "normal" in outputs:
            files["normal.png"] = _png16(encode_normals(maps.tangent_normal))
        t3 = time.perf_counter()
        met: dict[str, Any] = {}
        if want_metrics:
            from skinviz.analysis.metrics import field_texel_images, measure_furrows

            # per-field masks for orientation and spacing; the exact per-field topology from the
            # rasterizer's segment records and centre-line ids
            met = measure_furrows(tex, res, field_images=field_texel_images(tex, pipe.prepared()),
                                  texel_size_mm=tex.texel_size if fp.units == "mm" else None, **(metrics or {}))
        t4 = time.perf_counter()
        if renders:
            from skinviz.render import render_image

            scene = pipe.scene()
            for mode in renders:
                files[f"render_{mode}.png"] = _encode(render_image(scene, **_render_options(mode, project,
                                                                                            render or {})), "png", 8)
        t5 = time.perf_counter()
        stats = {"furrows": maps.stats["furrows"], "segments": maps.stats["segments"],
                 "raster_coverage": maps.stats["coverage"], "width": tex.width, "height": tex.height,
                 "texel_size": tex.texel_size}
        timings = {"texture": t1 - t0, "furrows": t2 - t1, "images": t3 - t2, "metrics": t4 - t3,
                   "render": t5 - t4, "total": t5 - t0}
        return {"files": files, "metrics": met, "stats": stats, "timings": timings, "worker": os.getpid()}
    except Exception as exc:  # recorded, never raised: one bad point must not stop a sweep
        return {"error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc(),
                "timings": {"total": time.perf_counter() - t0}, "worker": os.getpid()}


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _write_point_dir(final: Path, files: dict[str, bytes], meta: dict[str, bytes]) -> None:
    """Write ``files`` and ``meta`` into a temporary sibling folder and rename it to ``final``."""
    parent = final.parent
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".tmp-{final.name[-16:]}-", dir=parent))
    try:
        for name, data in list(files.items()) + list(meta.items()):
            with open(tmp / name, "wb") as fh:
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())
        _fsync_dir(tmp)
        old = None
        if final.exists():
            old = parent / f".old-{final.name[-16:]}-{uuid.uuid4().hex[:8]}"
            os.rename(final, old)
        os.rename(tmp, final)
        _fsync_dir(parent)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.floating, float)):
        f = float(obj)
        return f if math.isfinite(f) else None
    return obj


def _dump(obj: Any) -> bytes:
    return (json.dumps(_jsonable(obj), indent=1, sort_keys=False) + "\n").encode()


def run_point(project: Project, outputs: Iterable[str], point_dir: str | os.PathLike[str], *,
              render: dict[str, Any] | None = None, metrics: dict[str, Any] | None = None,
              values: dict[str, Any] | None = None) -> dict[str, Any]:
    """Compute one point in this process and write it atomically to ``point_dir``.

    Returns the result record (``result.json``'s content). Raises :class:`RuntimeError` with the
    point's error if it failed (nothing is written then).
    """
    outputs = tuple(outputs)
    doc = _project_doc(project)
    out = compute_point(doc, project.base_dir, outputs, render, metrics)
    if "error" in out:
        raise RuntimeError(f"point failed: {out['error']}\n{out['traceback']}")
    record = _result_record(values or {}, outputs, out, run_id="run_point")
    _write_point_dir(Path(point_dir), out["files"],
                     {"point.json": _dump({"values": values or {}, "project": doc}), "result.json": _dump(record)})
    return record


def _result_record(values: dict[str, Any], outputs: tuple[str, ...], out: dict[str, Any], run_id: str) -> dict:
    return {"status": "done", "values": values, "outputs": list(outputs), "files": sorted(out["files"]),
            "metrics": out["metrics"], "stats": out["stats"], "timings": out["timings"], "run": run_id,
            "worker": out.get("worker"), "finished": time.time()}


# ------------------------------------------------------------------------------ executors ---

class _Local:
    """ProcessPoolExecutor (spawn) with recovery from a dead worker."""

    def __init__(self, workers: int) -> None:
        self.workers = max(1, int(workers))

    def _pool(self, n: int):
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        return ProcessPoolExecutor(max_workers=n, mp_context=mp.get_context("spawn"))

    def run(self, tasks: list[tuple[Point, tuple]], on_result: Callable[[Point, dict], None]) -> None:
        """Compute ``tasks`` and call ``on_result`` for each as it finishes.

        A worker that dies (a crash in C, the OOM killer) breaks the whole pool: its unfinished
        points are queued again on a fresh pool. After a second break the rest run one at a time,
        so that the next break blames exactly the point that caused it (recorded as failed).
        """
        from collections import deque
        from concurrent.futures import FIRST_COMPLETED, wait
        from concurrent.futures.process import BrokenProcessPool

        queue = deque(tasks)
        crashes = 0
        while queue:
            isolate = crashes >= 2
            n = 1 if isolate else min(self.workers, len(queue))
            limit = 1 if isolate else 2 * n
            pool = self._pool(n)
            inflight: dict[Any, tuple[Point, tuple]] = {}
            broken = False

            def settle(f, task) -> None:
                nonlocal broken
                try:
                    res = f.result()
                except BrokenProcessPool:
                    broken = True
                    if isolate:
                        on_result(task[0], {"error": "worker process died while computing this point",
                                            "traceback": "", "timings": {}})
                    else:
                        queue.appendleft(task)
                    return
                on_result(task[0], res)

            try:
                while (queue or inflight) and not broken:
                    while queue and len(inflight) < limit:
                        task = queue.popleft()
                        inflight[pool.submit(compute_point, *task[1])] = task
                    done, _ = wait(list(inflight), return_when=FIRST_COMPLETED)
                    for f in done:
                        settle(f, inflight.pop(f))
                if broken:
                    wait(list(inflight))
                    for f, task in list(inflight.items()):
                        settle(f, task)
                    inflight.clear()
            finally:
                for f, task in inflight.items():  # interrupted: put back what did not finish
                    if not f.done():
                        f.cancel()
                pool.shutdown(wait=True, cancel_futures=True)
            if broken:
                crashes += 1


class _Dask:
    def __init__(self, address: str) -> None:
        self.address = address

    def run(self, tasks: list[tuple[Point, tuple]], on_result: Callable[[Point, dict], None]) -> None:
        from distributed import Client, as_completed

        with Client(self.address, set_as_default=False) as client:
            futs = {}
            for p, args in tasks:
                futs[client.submit(compute_point, *args, key=f"skinviz-point-{p.id}-{uuid.uuid4().hex[:8]}",
                                   pure=False)] = p
            for f in as_completed(list(futs), loop=client.loop):
                p = futs[f]
                try:
                    res = f.result()
                except Exception as exc:  # e.g. KilledWorker: the point took its workers down
                    res = {"error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc(), "timings": {}}
                on_result(p, res)
                f.release()


# ------------------------------------------------------------------------------ the run -----

@dataclass
class SweepReport:
    """What one :func:`run_sweep` did."""

    out_dir: Path
    points: int
    skipped: int
    done: int
    failed: int
    elapsed_s: float
    run_id: str
    work_s: float = 0.0
    files: dict[str, Path] = field(default_factory=dict)


def _is_done(folder: Path, outputs: tuple[str, ...]) -> bool:
    try:
        rec = json.loads((folder / "result.json").read_text())
    except (OSError, ValueError):
        return False
    return set(outputs) <= set(rec.get("outputs", []))


class _Lock:
    def __init__(self, path: Path) -> None:
        self.path = path
        self.fh = None

    def __enter__(self):
        import fcntl

        self.fh = open(self.path, "a+")
        try:
            fcntl.flock(self.fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self.fh.close()
            raise SweepError(f"another sweep is running in {self.path.parent}") from None
        return self

    def __exit__(self, *exc):
        import fcntl

        fcntl.flock(self.fh, fcntl.LOCK_UN)
        self.fh.close()


def run_sweep(sweep: Sweep, out_dir: str | os.PathLike[str], *, workers: int | None = None,
              scheduler: str | None = None, progress: bool = True, retry_failed: bool = True,
              reports: bool = True) -> SweepReport:
    """Run every unfinished point of ``sweep`` and write the results under ``out_dir``.

    Parameters
    ----------
    sweep : Sweep
    out_dir : path
        Created if missing; re-running into the same folder skips finished points.
    workers : int, optional
        Local worker processes (default ``os.cpu_count()``); ignored with ``scheduler``.
    scheduler : str, optional
        Address of a running ``dask.distributed`` scheduler (``tcp://host:8786``).
    progress : bool
        Show a tqdm progress bar (on stderr).
    retry_failed : bool
        Run again the points recorded as failed by an earlier run.
    reports : bool
        Write the table, contact sheet and plots at the end.
    """
    out = Path(out_dir)
    (out / "points").mkdir(parents=True, exist_ok=True)
    (out / "failed").mkdir(exist_ok=True)
    t_start = time.perf_counter()
    run_id = f"{time.strftime('%Y%m%dT%H%M%S')}-{uuid.uuid4().hex[:8]}"
    with _Lock(out / ".lock"):
        for stale in itertools.chain((out / "points").glob(".tmp-*"), (out / "points").glob(".old-*")):
            shutil.rmtree(stale, ignore_errors=True)
        points = expand_points(sweep)
        atomic_write_bytes(out / "sweep.json", _dump({
            "sweep": dataclasses.asdict(sweep),
            "points": [{"name": p.name, "id": p.id, "values": p.values} for p in points],
        }))
        events = open(out / "events.jsonl", "a", encoding="utf-8")

        def log(event: dict) -> None:
            events.write(json.dumps(_jsonable({"run": run_id, "time": time.time(), **event})) + "\n")
            events.flush()

        log({"event": "start", "points": len(points), "scheduler": scheduler, "workers": workers})
        todo: list[tuple[Point, tuple]] = []
        skipped = failed = done = 0
        work = 0.0

        def record_failure(p: Point, error: str, tb: str = "") -> None:
            nonlocal failed
            failed += 1
            atomic_write_bytes(out / "failed" / f"{p.name}.json", _dump({
                "status": "failed", "values": p.values, "error": error, "traceback": tb,
                "project": p.project, "run": run_id, "time": time.time()}))
            log({"event": "failed", "point": p.name, "error": error})

        for p in points:
            if _is_done(out / "points" / p.name, sweep.outputs):
                skipped += 1
                continue
            fail = out / "failed" / f"{p.name}.json"
            if fail.exists() and not retry_failed:
                skipped += 1
                continue
            if p.error is not None:
                record_failure(p, p.error)
                continue
            todo.append((p, (p.project, p.base_dir, sweep.outputs, sweep.render, sweep.metrics)))

        bar = None
        if progress and todo:
            from tqdm import tqdm

            bar = tqdm(total=len(todo), desc="sweep", unit="pt", file=sys.stderr, dynamic_ncols=True)

        def on_result(p: Point, res: dict) -> None:
            nonlocal done, work
            work += float(res.get("timings", {}).get("total", 0.0) or 0.0)
            if "error" in res:
                record_failure(p, res["error"], res.get("traceback", ""))
            else:
                rec = _result_record(p.values, sweep.outputs, res, run_id)
                _write_point_dir(out / "points" / p.name, res["files"],
                                 {"point.json": _dump({"values": p.values, "project": p.project}),
                                  "result.json": _dump(rec)})
                try:
                    (out / "failed" / f"{p.name}.json").unlink()
                except FileNotFoundError:
                    pass
                done += 1
                log({"event": "done", "point": p.name})
            if bar is not None:
                bar.update(1)
                bar.set_postfix(failed=failed, refresh=False)

        try:
            if todo:
                ex = _Dask(scheduler) if scheduler else _Local(workers or os.cpu_count() or 1)
                ex.run(todo, on_result)
        finally:
            if bar is not None:
                bar.close()
            log({"event": "end", "done": done, "failed": failed, "skipped": skipped})
            events.close()
        files = write_reports(out, points, sweep) if reports else {}
    return SweepReport(out, len(points), skipped, done, failed, time.perf_counter() - t_start, run_id, work, files)


# ------------------------------------------------------------------------------- reports -----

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
    axes = list(sweep.axes) if sweep is not None else list(json.loads((out / "sweep.json").read_text())["sweep"]["axes"])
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


# ------------------------------------------------------------------------------ benchmark ----

def _bench_sweep_file(resolution: int, n_points: int) -> Sweep:
    seeds = tuple(range(n_points // 4)) if n_points >= 4 else (0,)
    scales = (0.8, 1.0, 1.2, 1.4)[: max(1, n_points // len(seeds))]
    return Sweep(base="hand", settings=(f"resolution={resolution}",),
                 axes={"furrows.seed": seeds, "furrows.scale": scales},
                 outputs=("height", "normal", "metrics"))


def _warm(seconds: float) -> int:
    from skinviz import pipeline  # noqa: F401  (imports paid once per worker)
    from skinviz.analysis import metrics  # noqa: F401
    from skinviz.wrinkles import furrows  # noqa: F401

    time.sleep(seconds)
    return os.getpid()


def bench_sweep(quick: bool = False, *, resolution: int | None = None, n_points: int | None = None,
                print_table: bool = True) -> list[dict[str, Any]]:
    """Time a sweep of 16 points at 512 (quick: 8 at 256) with 1 and 2 local workers.

    Rows: ``case``, ``workers``, ``points``, ``wall_s`` (including the pool's start-up), ``work_s``
    (sum of the points' own compute time in the workers), ``overhead_ms_per_point`` (wall time x
    workers minus the work, per point: start-up excluded via a warm run), ``speedup`` vs 1 worker.
    """
    res = resolution or (256 if quick else 512)
    n = n_points or (8 if quick else 16)
    sweep = _bench_sweep_file(res, n)
    rows: list[dict[str, Any]] = []
    walls: dict[int, float] = {}
    with tempfile.TemporaryDirectory(prefix="skinviz-bench-") as tmp:
        for w in (1, 2):
            d = Path(tmp) / f"w{w}"
            t0 = time.perf_counter()
            rep = run_sweep(sweep, d, workers=w, progress=False, reports=False)
            wall = time.perf_counter() - t0
            walls[w] = wall
            assert rep.done == rep.points, f"bench sweep: {rep.failed} points failed"
            overhead = (wall * w - rep.work_s) / rep.points
            rows.append({"case": f"sweep {rep.points} pts @ {res}", "workers": w, "points": rep.points,
                         "wall_s": round(wall, 3), "work_s": round(rep.work_s, 3),
                         "overhead_ms_per_point": round(1e3 * overhead, 1),
                         "speedup": round(walls[1] / wall, 2)})
        # per-point overhead of the coordination alone: one warm worker, the pool started beforehand
        d = Path(tmp) / "overhead"
        pts = [p for p in expand_points(sweep)]
        ex = _Local(1)
        pool = ex._pool(1)
        try:
            pool.submit(_warm, 0.0).result()
            args = [(p.project, p.base_dir, sweep.outputs, sweep.render, sweep.metrics) for p in pts]
            pool.submit(compute_point, *args[0]).result()  # texture cached in the worker
            t0 = time.perf_counter()
            work = 0.0
            futs = [pool.submit(compute_point, *a) for a in args]
            for p, f in zip(pts, futs):
                r = f.result()
                work += r["timings"]["total"]
                rec = _result_record(p.values, sweep.outputs, r, "bench")
                _write_point_dir(d / "points" / p.name, r["files"],
                                 {"point.json": _dump({"values": p.values, "project": p.project}),
                                  "result.json": _dump(rec)})
            wall = time.perf_counter() - t0
        finally:
            pool.shutdown()
        rows.append({"case": f"warm worker, {len(pts)} pts @ {res}", "workers": 1, "points": len(pts),
                     "wall_s": round(wall, 3), "work_s": round(work, 3),
                     "overhead_ms_per_point": round(1e3 * (wall - work) / len(pts), 1), "speedup": None})
    if print_table:
        print(f"{'case':32s} {'workers':>7s} {'wall s':>8s} {'work s':>8s} {'overhead ms/pt':>15s} {'speedup':>8s}")
        for r in rows:
            print(f"{r['case']:32s} {r['workers']:7d} {r['wall_s']:8.3f} {r['work_s']:8.3f}"
                  f" {r['overhead_ms_per_point']:15.1f} {'' if r['speedup'] is None else r['speedup']:>8}")
    return rows
