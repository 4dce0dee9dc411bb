"""Background interpolation and wrinkle generation, off the GUI thread, latest request wins.

:class:`GenerateWorker` owns one daemon thread. :meth:`GenerateWorker.submit` replaces the one
pending request (an older one not yet started is dropped: *coalescing*), so while the user drags a
vector only the newest state is computed. A request runs a list of stages:

``fields``   interpolate the fields only (INTERPOLATE with live preview off);
``preview``  fields, texture space and wrinkles at :func:`preview_resolution`;
``full``     the same at the project's resolution (GENERATE; REMAKE when only noise/bump changed).

Between stages (and between the steps of a full stage: interpolation, wrinkles, normals) the
thread checks for a newer request or a :meth:`GenerateWorker.cancel` and abandons the rest of the
old one. A preview stage, once started, runs to its end and is shown even when a newer request came
meanwhile (only a cancel stops it): while the user drags a vector, requests come every frame, faster
than a preview is made, and dropping each preview at its next step would show nothing until the drag
stops; this way the view follows the drag at the preview's own rate.
It reports each step by :attr:`GenerateWorker.progress` so that the window can show a progress bar.

Cancel: a wrinkle generate in progress stops within milliseconds (the C core polls the worker's
:class:`~skinviz.wrinkles.furrows.CancelToken`); an interpolation solve runs to its end; either way
cancel drops the result and skips the remaining steps and stages, and the GUI is free at once. Each
finished stage is sent to the GUI thread through the Qt signal :attr:`GenerateWorker.resultReady`
(a queued connection, since the receiver lives on the GUI thread) as a :class:`JobResult` whose
normal map and height field are already converted to ``vtkImageData`` here, so that the GUI
thread only swaps texture inputs.

A plain ``threading.Thread`` with a condition variable is used rather than a ``QThreadPool``:
a single slot of pending work makes "latest wins" trivial, and the heavy calls (the C furrow core
releases the GIL, NumPy and BLAS mostly do) leave the GUI thread free.

The preview keeps the same texture coordinates as the full resolution: its margin is scaled with
the resolution (exact when ``margin * preview / resolution`` is an integer), so the GUI can show a
preview map on the actors built for the full one.
"""
from __future__ import annotations

import threading
import time
import traceback
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
from PySide6.QtCore import QObject, Signal

from skinviz.geometry.fields import DirectionFields
from skinviz.geometry.mesh import Mesh
from skinviz.params import ProjectionParams
from skinviz.pipeline import Pipeline
from skinviz.wrinkles.furrows import CancelToken, GenerateCancelled
from skinviz.project import Project

__all__ = ["STAGES", "STEPS", "Cancelled", "LazyProcessPool", "display_height", "JobRequest", "JobResult", "GenerateWorker", "preview_resolution", "preview_projection"]

STAGES = ("fields", "preview", "full")
#: Largest and smallest preview resolution. The hand's wrinkles take about 0.05 s at 256 and
#: 0.08 s at 512 on an idle 2-core machine; a frame of the 3D view about as long again.
PREVIEW_MAX = 512
PREVIEW_MIN = 256


def preview_resolution(resolution: int) -> int:
    """The preview's texels along the longer side: a quarter of ``resolution``, within 256..512
    (never more than ``resolution``): 1024 -> 256, 2048 and 4096 -> 512."""
    r = int(resolution)
    return min(r, max(PREVIEW_MIN, min(PREVIEW_MAX, r // 4)))


def preview_projection(p: ProjectionParams) -> ProjectionParams:
    """``p`` at the preview resolution, with the margin scaled so that texture coordinates match."""
    r = preview_resolution(p.resolution)
    if r == p.resolution:
        return p
    margin = int(round(p.margin * r / p.resolution))
    margin = min(margin, max(0, (r // 2 - 1) // 2))
    return p.replace(resolution=r, margin=margin)


@dataclass(frozen=True)
class JobRequest:
    """One unit of work: the project state to compute and the stages to run."""

    token: int
    generation: int
    project: Project
    stages: tuple[str, ...]
    submitted: float = field(default_factory=time.perf_counter)


@dataclass(eq=False)
class JobResult:
    """One finished stage (built on the worker thread, applied on the GUI thread)."""

    request: JobRequest
    stage: str
    fields: DirectionFields
    width: int = 0
    height: int = 0
    normal_map: np.ndarray | None = None      # (H, W, 3) float32, object space, row 0 top
    height_map: np.ndarray | None = None      # (H, W) float32, row 0 top
    normal_image: Any = None                  # vtkImageData of normal_map (texture layout)
    height_image: Any = None                  # vtkImageData of height_map
    remade: bool = False
    timings: dict[str, float] = field(default_factory=dict)
    finished: float = 0.0

    @property
    def latency(self) -> float:
        """Seconds from :meth:`GenerateWorker.submit` to the end of this stage."""
        return self.finished - self.request.submitted


def _image(arr: np.ndarray) -> Any:
    """A ``vtkImageData`` in the texture layout of :mod:`skinviz.render.actors` (rows flipped so
    that row 0 is the top; three channels padded to RGBA32F; scalars named ``texels``).

    Built without a VTK deep copy: VTK's Python wrappers hold the GIL while they copy, which
    froze the GUI thread for about half a second per 4096 x 4096 map; NumPy's copies release it.
    The VTK array shares the NumPy buffer (``numpy_to_vtk(deep=False)`` keeps a reference).
    """
    from vtkmodules.util.numpy_support import numpy_to_vtk
    from vtkmodules.vtkCommonDataModel import vtkImageData

    a = np.asarray(arr, dtype=np.float32)
    h, w = a.shape[:2]
    c = 1 if a.ndim == 2 else a.shape[2]
    if c == 3:
        out = np.zeros((h, w, 4), np.float32)
        out[:, :, :3] = a[::-1]
        c = 4
    else:
        out = np.ascontiguousarray(a[::-1])
    img = vtkImageData()
    img.SetDimensions(w, h, 1)
    data = numpy_to_vtk(out.reshape(h * w, c), deep=False)
    data.SetName("texels")
    img.GetPointData().SetScalars(data)
    return img


def display_height(height: np.ndarray) -> np.ndarray:
    """The height field as the Height field mode shows it: stretched so that the deepest furrows
    (the 0.5th percentile) are black and the skin surface white. The raw field is often within
    0.8..1, which shows as pale grey lines on white."""
    h = np.asarray(height, dtype=np.float32)
    if h.size == 0:
        return h
    lo = float(np.percentile(h[::4, ::4], 0.5))
    hi = float(h.max())
    if not hi - lo > 1e-6:
        return h
    return np.clip((h - lo) / (hi - lo), 0.0, 1.0)


def _exit_with_parent(parent: int) -> None:
    """In a pool process: end this process as soon as the app's process is gone (killed, crashed),
    so that no worker outlives it computing for nobody."""
    import os
    import threading
    import time

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(0)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


class LazyProcessPool:
    """A process pool (``spawn``: no fork of a process with Qt and VTK threads) started on the
    first :meth:`map`; the session's ``solve_executor`` for the exact geodesic distances, which
    hold the GIL for over a second each and would freeze the GUI thread if run in this process."""

    def __init__(self, workers: int | None = None) -> None:
        import os

        self.workers = int(workers or max(1, min(2, os.cpu_count() or 1)))
        self._pool: Any = None
        self._lock = threading.Lock()

    def map(self, fn: Callable, *iterables: Any) -> Any:
        import multiprocessing
        import os
        from concurrent.futures import ProcessPoolExecutor

        with self._lock:
            if self._pool is None:
                self._pool = ProcessPoolExecutor(self.workers, mp_context=multiprocessing.get_context("spawn"),
                                                 initializer=_exit_with_parent, initargs=(os.getpid(),))
            pool = self._pool
        return pool.map(fn, *iterables)

    def shutdown(self) -> None:
        """Stop the processes now (a distance in progress is abandoned)."""
        with self._lock:
            pool, self._pool = self._pool, None
        if pool is None:
            return
        procs = list((getattr(pool, "_processes", None) or {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for p in procs:
            if p.is_alive():
                p.terminate()
        for p in procs:
            p.join(5)


class Cancelled(Exception):
    """The running request was cancelled or replaced (raised between steps, never escapes)."""


#: Steps of the stages, as reported by :attr:`GenerateWorker.progress`.
STEPS = {"fields": ("interpolating",), "preview": ("interpolating", "wrinkles", "normals"),
         "full": ("interpolating", "wrinkles", "normals")}


class GenerateWorker(QObject):
    """The background thread of the desktop app (see the module docs).

    Parameters
    ----------
    mesh : Mesh
        The session's mesh (read only here).
    solve_fields : callable
        ``solve_fields(project) -> DirectionFields``, thread-safe (:meth:`Session.solve_fields`).
    make_images : bool
        Convert the maps to ``vtkImageData`` on the worker thread (the GUI thread then only swaps
        texture inputs).
    """

    resultReady = Signal(object)  # JobResult
    failed = Signal(object, str)  # JobRequest, message
    busyChanged = Signal(bool)
    #: (request, text such as "full 1/3: wrinkles", fraction done 0..1) at the start of each step
    progress = Signal(object, str, float)
    cancelled = Signal(object)  # JobRequest

    def __init__(self, mesh: Mesh, solve_fields: Callable[[Project], DirectionFields], *,
                 make_images: bool = True, parent: QObject | None = None) -> None:
        super().__init__(parent)
        self._cond = threading.Condition()
        self._pending: JobRequest | None = None
        self._running: JobRequest | None = None
        self._cancel_token = -1
        self._cancel_flag = CancelToken()  # set by cancel(), cleared when the next request starts
        self._stop = False
        self._token = 0
        self.generation = 0
        self.make_images = make_images
        self._mesh = mesh
        self._solve = solve_fields
        self._generators: dict[str, Pipeline] = {}  # one pipeline per stage ("preview", "full")
        self._trace_cache: dict = {}  # the surface method's traces, shared by the two pipelines
        self._thread = threading.Thread(target=self._run, name="skinviz-generate", daemon=True)
        self._thread.start()

    # -- GUI-thread API -------------------------------------------------------------------------
    def reset(self, mesh: Mesh, solve_fields: Callable[[Project], DirectionFields]) -> None:
        """A new mesh: drop pending work and caches; results of older requests are stale."""
        with self._cond:
            self.generation += 1
            self._pending = None
            self._mesh = mesh
            self._solve = solve_fields
            self._generators = {}
            self._trace_cache = {}

    def submit(self, project: Project, stages: tuple[str, ...] = ("preview", "full")) -> JobRequest:
        """Queue ``project`` (replacing any request not started yet); returns the request."""
        bad = [s for s in stages if s not in STAGES]
        if bad or not stages:
            raise ValueError(f"stages = {stages!r}: each must be one of {', '.join(STAGES)}")
        if "preview" in stages and preview_resolution(project.projection.resolution) == project.projection.resolution:
            stages = tuple(s for s in stages if s != "preview") or ("full",)
        with self._cond:
            self._token += 1
            req = JobRequest(self._token, self.generation, project, tuple(stages))
            self._pending = req
            self._cond.notify()
        return req

    def cancel(self) -> JobRequest | None:
        """Drop the pending request and stop the running one at its next step (its result is
        never sent); returns the request cancelled, if any. See the module docs."""
        with self._cond:
            self._pending = None
            req = self._running
            if req is not None:
                self._cancel_token = req.token
                self._cancel_flag.cancel()
            self._cond.notify_all()
        return req

    def _check(self, req: JobRequest, superseded: bool = True) -> None:
        """Raise :class:`Cancelled` if ``req`` was cancelled or its mesh replaced (or the thread is
        stopping), and, with ``superseded``, if a newer request is pending."""
        with self._cond:
            if (self._stop or (superseded and self._pending is not None) or req.generation != self.generation
                    or self._cancel_token == req.token):
                raise Cancelled

    def is_stale(self, request: JobRequest) -> bool:
        """Whether a newer request was submitted after ``request`` (or the mesh changed)."""
        return request.token != self._token or request.generation != self.generation

    @property
    def busy(self) -> bool:
        with self._cond:
            return self._pending is not None or self._running is not None

    def wait_idle(self, timeout: float = 30.0) -> bool:
        """Block until no work is pending or running (tests and the command line only)."""
        end = time.monotonic() + timeout
        with self._cond:
            while self._pending is not None or self._running is not None:
                left = end - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(left)
        return True

    def stop(self, timeout: float = 10.0) -> None:
        """Finish the running stage, drop the rest and end the thread."""
        with self._cond:
            self._stop = True
            self._pending = None
            self._cancel_flag.cancel()
            self._cond.notify_all()
        self._thread.join(timeout)
        self._generators = {}

    # -- worker thread --------------------------------------------------------------------------
    def _run(self) -> None:
        while True:
            with self._cond:
                while self._pending is None and not self._stop:
                    self._cond.wait()
                if self._stop:
                    return
                req, self._pending = self._pending, None
                self._running = req
                self._cancel_flag.reset()
                mesh, solve, gens, traces = self._mesh, self._solve, self._generators, self._trace_cache
            self.busyChanged.emit(True)
            try:
                n = sum(len(STEPS[st]) for st in req.stages)
                self._step_of = [req, 0, n]
                for stage in req.stages:
                    self._check(req)
                    result = self._compute(req, stage, mesh, solve, gens, traces)
                    self._check(req, superseded=stage != "preview")
                    self.resultReady.emit(result)
            except Cancelled:
                with self._cond:
                    was_cancelled = self._cancel_token == req.token
                if was_cancelled and not self._stop:
                    self.cancelled.emit(req)
            except Exception as exc:  # noqa: BLE001 - reported to the GUI, never lost
                msg = f"{type(exc).__name__}: {exc}"
                if not isinstance(exc, (ValueError, MemoryError)):
                    msg += "\n\n" + traceback.format_exc()
                self.failed.emit(req, msg)
            finally:
                with self._cond:
                    self._running = None
                    self._cond.notify_all()
                    idle = self._pending is None
                if idle and not self._stop:
                    self.busyChanged.emit(False)

    def _report(self, req: JobRequest, stage: str, step: str) -> None:
        self._check(req, superseded=stage != "preview")
        st = self._step_of
        k = st[1] = st[1] + 1
        self.progress.emit(req, f"{stage} {k}/{st[2]}: {step}", (k - 1) / max(1, st[2]))

    def _compute(self, req: JobRequest, stage: str, mesh: Mesh, solve: Callable, pipes: dict,
                 traces: dict | None = None) -> JobResult:
        t0 = time.perf_counter()
        project = req.project
        self._report(req, stage, "interpolating the fields")
        fields = solve(project)
        t1 = time.perf_counter()
        if stage == "fields":
            return JobResult(req, stage, fields, timings={"fields": t1 - t0}, finished=time.perf_counter())
        if stage == "preview":
            project = project.replace(projection=preview_projection(project.projection))
        pipe = pipes.get(stage)
        if pipe is None:
            pipe = pipes[stage] = Pipeline(project, mesh=mesh, trace_cache=traces)
        self._report(req, stage, "wrinkles")
        pipe.update(project, fields=fields)
        # the pipeline keeps the texture and the rasterizer's mesh precompute when only the fields
        # changed, and remakes (noise and normal map only) when only noise or bump did; the maps'
        # timings say which of the two made them. A cancel sets the C core's flag: it stops at once
        try:
            maps = pipe.maps(cancel=self._cancel_flag)
        except GenerateCancelled:
            raise Cancelled from None
        remade = "remake" in maps.timings
        t3 = time.perf_counter()
        self._report(req, stage, "normals")
        tex = pipe.texture()
        try:
            normal = pipe.object_normals(cancel=self._cancel_flag)
        except GenerateCancelled:
            raise Cancelled from None
        height = np.array(maps.height, dtype=np.float32)  # a copy: the generator reuses its buffers
        t4 = time.perf_counter()
        nimg = himg = None
        if self.make_images:
            nimg, himg = _image(normal), _image(display_height(height))
        t5 = time.perf_counter()
        return JobResult(
            req, stage, fields, width=tex.width, height=tex.height, normal_map=normal, height_map=height,
            normal_image=nimg, height_image=himg, remade=remade,
            timings={"fields": t1 - t0, "wrinkles": t3 - t1, "normals": t4 - t3,
                     "images": t5 - t4, "total": t5 - t0},
            finished=time.perf_counter(),
        )
