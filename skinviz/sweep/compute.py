"""The worker side: :func:`compute_point` computes one point (in a worker process) and returns the
encoded files as bytes, so the coordinating process writes them and a cluster needs no shared file
system."""
from __future__ import annotations

import os
import time
import traceback
from typing import Any, Iterable

from skinviz.imageio import encode_image
from skinviz.project import Project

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
            files["height.png"] = encode_image(h, "png", "uint16")
        if "height0" in outputs:
            files["height0.png"] = encode_image(maps.height0, "png", "uint16")
        if "normal" in outputs:
            files["normal.png"] = encode_image(encode_normals(maps.tangent_normal), "png", "uint16")
        t3 = time.perf_counter()
        met: dict[str, Any] = {}
        if want_metrics:
            from skinviz.analysis.metrics import field_texel_images, measure_furrows

            # per-field masks for orientation and spacing; the exact per-field topology from the
            # rasterizer's segment records and centre-line ids
            met = measure_furrows(tex, res, field_images=field_texel_images(tex, pipe.prepared()),
                                  texel_size_mm=tex.texel_size, **(metrics or {}))
        t4 = time.perf_counter()
        if renders:
            from skinviz.render import render_image

            scene = pipe.scene()
            for mode in renders:
                img = render_image(scene, **_render_options(mode, project, render or {}))
                files[f"render_{mode}.png"] = encode_image(img, "png", "uint8")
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
