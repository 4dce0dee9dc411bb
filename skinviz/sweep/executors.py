"""Running the points of a sweep: :func:`run_sweep` (skip what is done, run the rest through one
``concurrent.futures.Executor``, record each result as it arrives, write the reports) and
:func:`run_point` (one point in this process).

The executor is a local ``ProcessPoolExecutor`` with the *spawn* start method, or with
``scheduler=ADDRESS`` the executor of a ``distributed.Client`` (``Client.get_executor``); both run
:func:`~skinviz.sweep.compute.compute_point` through the same loop (:func:`run_points`).
"""
from __future__ import annotations

import contextlib
import dataclasses
import itertools
import json
import os
import shutil
import sys
import time
import traceback
import uuid
from collections import deque
from concurrent.futures import FIRST_COMPLETED, Executor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator

from skinviz.project import Project, atomic_write_bytes
from skinviz.sweep.compute import compute_point
from skinviz.sweep.points import Point, _project_doc, expand_points
from skinviz.sweep.reports import write_reports
from skinviz.sweep.spec import Sweep
from skinviz.sweep.store import _dump, _is_done, _jsonable, _Lock, _result_record, _write_point_dir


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


# ------------------------------------------------------------------------------ executors ---

#: ``open_executor(n_tasks, isolate) -> (executor, most tasks in flight)``
ExecutorFactory = Callable[[int, bool], "tuple[Executor, int]"]


def local_executors(workers: int) -> ExecutorFactory:
    """Local worker processes: a ``ProcessPoolExecutor`` (spawn) of up to ``workers`` processes,
    two points in flight per worker; one process and one point at a time when ``isolate``."""
    workers = max(1, int(workers))

    def open_executor(pending: int, isolate: bool) -> tuple[Executor, int]:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        n = 1 if isolate else min(workers, pending)
        return ProcessPoolExecutor(max_workers=n, mp_context=mp.get_context("spawn")), (1 if isolate else 2 * n)

    return open_executor


@contextlib.contextmanager
def dask_executors(address: str) -> Iterator[ExecutorFactory]:
    """A ``distributed.Client`` on the scheduler at ``address``, its ``get_executor(pure=False)``;
    every point is submitted at once (the scheduler does the queueing)."""
    from distributed import Client

    with Client(address, set_as_default=False) as client:
        yield lambda pending, isolate: (client.get_executor(pure=False), max(1, pending))


def run_points(open_executor: ExecutorFactory, tasks: list[tuple[Point, tuple]],
               on_result: Callable[[Point, dict], None]) -> None:
    """Compute ``tasks`` (``(point, compute_point arguments)``) through executors from
    ``open_executor`` and call ``on_result`` for each as it finishes.

    A point whose future raises (e.g. Dask's ``KilledWorker``: the point took its workers down) is
    recorded as failed. A local worker that dies (a crash in C, the OOM killer) breaks the whole
    pool (``BrokenProcessPool``): its unfinished points are queued again on a fresh pool. After a
    second break the rest run one at a time, so that the next break blames exactly the point that
    caused it (recorded as failed).
    """
    queue = deque(tasks)
    crashes = 0
    while queue:
        isolate = crashes >= 2
        ex, limit = open_executor(len(queue), isolate)
        inflight: dict[Any, tuple[Point, tuple]] = {}
        broken = False

        def settle(f, task, isolate: bool = isolate) -> None:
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
            except Exception as exc:  # e.g. KilledWorker
                res = {"error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc(), "timings": {}}
            on_result(task[0], res)

        try:
            while (queue or inflight) and not broken:
                while queue and len(inflight) < limit:
                    task = queue.popleft()
                    inflight[ex.submit(compute_point, *task[1])] = task
                done, _ = wait(list(inflight), return_when=FIRST_COMPLETED)
                for f in done:
                    settle(f, inflight.pop(f))
            if broken:
                wait(list(inflight))
                for f, task in list(inflight.items()):
                    settle(f, task)
                inflight.clear()
        finally:
            for f in inflight:  # interrupted: put back what did not finish
                if not f.done():
                    f.cancel()
            ex.shutdown(wait=True)
        if broken:
            crashes += 1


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
                with contextlib.ExitStack() as stack:
                    open_executor = (stack.enter_context(dask_executors(scheduler)) if scheduler
                                     else local_executors(workers or os.cpu_count() or 1))
                    run_points(open_executor, todo, on_result)
        finally:
            if bar is not None:
                bar.close()
            log({"event": "end", "done": done, "failed": failed, "skipped": skipped})
            events.close()
        files = write_reports(out, points, sweep) if reports else {}
    return SweepReport(out, len(points), skipped, done, failed, time.perf_counter() - t_start, run_id, work, files)

