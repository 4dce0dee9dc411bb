"""The worker side: :func:`compute_point` computes one point (in a worker process) and returns the
encoded files as bytes, so the coordinating process writes them and a cluster needs no shared file
system. :func:`worker_init` makes a local worker process die with the process that started it."""
from __future__ import annotations

import os
import signal
import sys
import threading
import time
import traceback
from typing import Any, Iterable

import numpy as np

from skinviz.imageio import encode_image
from skinviz.project import Project

_WORKER_CACHE: dict[str, Any] = {}
_PR_SET_PDEATHSIG = 1


def worker_init(parent: int) -> None:
    """Initializer of a local worker process (``parent``: the coordinator's pid).

    The worker ignores Ctrl-C (the terminal sends it to the whole process group; the coordinator
    stops its workers itself) and dies with its coordinator, whatever killed that: on Linux the
    kernel sends it SIGKILL when the parent exits (``prctl(PR_SET_PDEATHSIG)``), and everywhere a
    thread checks twice a second that the parent is still the one that started it. A worker
    that outlived its parent would otherwise wait on its task pipe for ever (it holds that pipe's
    write end too), and keep the resource tracker alive with it.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):  # pragma: no cover - no prctl: the thread below does it
            pass
    if os.getppid() != parent:  # the parent died before the line above
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(parent,), name="skinviz-parent-watch", daemon=True).start()


def _watch_parent(parent: int) -> None:
    while True:
        time.sleep(0.5)
        if os.getppid() != parent:
            os._exit(1)


class PointTimeout(Exception):
    """The point ran past its ``timeout`` (the message is the point's error)."""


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


def _renders(scene: Any, modes: list[str], project: Project, opts: dict[str, Any]):
    """Render ``scene`` in each of ``modes`` (one off-screen window): yields ``(mode, image,
    camera)``, ``camera`` for the first mode only: its world-to-device matrix (4, 4) and depth
    buffer (H, W), row 0 at the top, for :func:`~skinviz.sweep.regions.view_region`."""
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkCommonCore import vtkFloatArray

    from skinviz.render import SkinRenderer

    kw = _render_options(modes[0], project, opts)
    view = {k: kw.pop(k) for k in ("view", "parallel", "zoom") if k in kw}
    with SkinRenderer(scene, **kw) as r:
        r.set_view(view.get("view", (0.0, 0.0)), parallel=view.get("parallel", True), zoom=view.get("zoom", 1.0))
        for k, mode in enumerate(modes):
            r.set_mode(mode)
            img = r.render()
            camera = None
            if k == 0:
                w, h = r.size
                cam = r.renderer.GetActiveCamera()
                m = cam.GetCompositeProjectionTransformMatrix(w / h, -1, 1)
                matrix = np.array([[m.GetElement(i, j) for j in range(4)] for i in range(4)])
                buf = vtkFloatArray()
                r.render_window.GetZbufferData(0, 0, w - 1, h - 1, buf)
                depth = vtk_to_numpy(buf).reshape(h, w)[::-1].astype(np.float64)
                camera = (matrix, depth)
            yield mode, img, camera


def compute_point(project_doc: dict[str, Any], base_dir: str | None, outputs: Iterable[str],
                  render: dict[str, Any] | None = None, metrics: dict[str, Any] | None = None,
                  timeout: float | None = None) -> dict[str, Any]:
    """The work of one point, in a worker: fields, texture, furrows, noise, normal maps, outputs.

    ``timeout`` (seconds) bounds the point: the furrow generate is cancelled at once when it runs
    out (through its :class:`~skinviz.wrinkles.bounds.CancelToken`), the other stages are checked
    between them; the point then fails with the error ``timeout after N s``.

    Returns
    -------
    dict
        ``files`` (file name -> encoded bytes), ``metrics`` (flat dict), ``stats`` (rasterizer
        counters), ``timings`` (seconds), ``worker`` (process id); or ``error`` and ``traceback``
        if the point failed (this function does not raise for a bad point).
    """
    t0 = time.perf_counter()
    from skinviz.wrinkles.bounds import CancelToken, GenerateCancelled

    token = CancelToken()
    timer = None
    if timeout is not None:
        timer = threading.Timer(timeout, token.cancel)
        timer.daemon = True
        timer.start()

    def check_time() -> None:
        if timeout is not None and (token.cancelled or time.perf_counter() - t0 > timeout):
            raise PointTimeout(f"timeout after {timeout:g} s")

    try:
        from skinviz.wrinkles.normalmap import encode_normals

        outputs = tuple(outputs)
        project = Project.from_dict(project_doc, source="point", base_dir=base_dir)
        pipe = _pipeline(project)
        tex = pipe.texture()
        check_time()
        t1 = time.perf_counter()
        want_metrics = "metrics" in outputs
        if want_metrics:
            from skinviz.analysis.metrics import segment_capacity

            maps = pipe.maps(keep_fields=True, record_segments=segment_capacity(tex.width, tex.height),
                             cancel=token)
        else:
            maps = pipe.maps(cancel=token)
        check_time()
        res, h = maps.furrows, maps.height
        t2 = time.perf_counter()
        renders = [o.split(":", 1)[1] for o in outputs if o.startswith("render:")]
        files: dict[str, bytes] = {}
        if "height" in outputs:
            files["height.png"] = encode_image(h, "png", "uint16", data=True)
        if "height0" in outputs:
            files["height0.png"] = encode_image(maps.height0, "png", "uint16", data=True)
        if "normal" in outputs:
            files["normal.png"] = encode_image(encode_normals(maps.tangent_normal), "png", "uint16", data=True)
        t3 = time.perf_counter()
        met: dict[str, Any] = {}
        if want_metrics:
            from skinviz.analysis.metrics import field_texel_images, measure_furrows

            # per-field masks for orientation and spacing; the exact per-field topology from the
            # rasterizer's segment records and centre-line ids
            met = measure_furrows(tex, res, field_images=field_texel_images(tex, pipe.prepared()),
                                  texel_size_mm=tex.texel_size, **(metrics or {}))
            # and on the maps that noise and bump change (the furrows' metrics do not see them)
            from skinviz.analysis.metrics import relief_metrics
            from skinviz.wrinkles.normalmap import normal_maps

            flat, _ = normal_maps(pipe.prepared(), maps.height, 0.0, tangent=False)
            met.update(relief_metrics(maps.height, maps.normal, flat, maps.faceid >= 0))
        check_time()
        t4 = time.perf_counter()
        region = None
        if renders:
            scene = pipe.scene()
            for mode, img, camera in _renders(scene, renders, project, render or {}):
                files[f"render_{mode}.png"] = encode_image(img, "png", "uint8")
                if camera is not None:
                    from skinviz.sweep.regions import view_region

                    region = view_region(tex, maps.faceid, scene.points, *camera)
                check_time()
        t5 = time.perf_counter()
        stats = {"furrows": maps.stats["furrows"], "segments": maps.stats["segments"],
                 "raster_coverage": maps.stats["coverage"], "width": tex.width, "height": tex.height,
                 "texel_size": tex.texel_size}
        timings = {"texture": t1 - t0, "furrows": t2 - t1, "images": t3 - t2, "metrics": t4 - t3,
                   "render": t5 - t4, "total": t5 - t0}
        return {"files": files, "metrics": met, "stats": stats, "timings": timings, "worker": os.getpid(),
                "region": region}
    except Exception as exc:  # recorded, never raised: one bad point must not stop a sweep
        _WORKER_CACHE.pop("pipeline", None)  # a stage may have stopped half-way: start afresh
        if isinstance(exc, PointTimeout) or (isinstance(exc, GenerateCancelled) and timeout is not None):
            error, tb = f"timeout after {timeout:g} s", ""
        else:
            error, tb = f"{type(exc).__name__}: {exc}", traceback.format_exc()
        return {"error": error, "traceback": tb, "timings": {"total": time.perf_counter() - t0},
                "worker": os.getpid()}
    finally:
        if timer is not None:
            timer.cancel()
