"""Running the points of a sweep: :func:`run_sweep` (skip what is done, run the rest through one
``concurrent.futures.Executor``, record each result as it arrives, write the reports) and
:func:`run_point` (one point in this process).

The executor is a local ``ProcessPoolExecutor`` with the *spawn* start method, or with
``scheduler=ADDRESS`` the executor of a ``distributed.Client`` (``Client.get_executor``); both run
:func:`~skinviz.sweep.compute.compute_point` through the same loop (:func:`run_points`).

Stopping: SIGINT (Ctrl-C) and SIGTERM stop a run cleanly: the local workers are killed (they hold
no state: a point is written by this process, atomically, or not at all), the run's events are
closed and :class:`SweepInterrupted` says how many points are finished. Local workers also die
with this process when it is killed outright (:func:`~skinviz.sweep.compute.worker_init`).
"""
from __future__ import annotations

import contextlib
import dataclasses
import itertools
import json
import math
import os
import shutil
import signal
import sys
import threading
import time
import traceback
import uuid
from collections import deque
from concurrent.futures import FIRST_COMPLETED, Executor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator

from skinviz.errors import error_message
from skinviz.project import Project, atomic_write_bytes
from skinviz.sweep.compute import compute_point, worker_init
from skinviz.sweep.points import MAX_POINTS, Point, _project_doc, expand_points, select_points
from skinviz.sweep.reports import write_reports
from skinviz.sweep.spec import Sweep, SweepError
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

#: Seconds to wait for a Dask scheduler to answer.
CONNECT_TIMEOUT_S = 5


def local_executors(workers: int) -> ExecutorFactory:
    """Local worker processes: a ``ProcessPoolExecutor`` (spawn) of up to ``workers`` processes,
    two points in flight per worker; one process and one point at a time when ``isolate``. Each
    worker dies with this process (:func:`~skinviz.sweep.compute.worker_init`)."""
    workers = max(1, int(workers))

    def open_executor(pending: int, isolate: bool) -> tuple[Executor, int]:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        n = 1 if isolate else min(workers, pending)
        ex = ProcessPoolExecutor(max_workers=n, mp_context=mp.get_context("spawn"), initializer=worker_init,
                                 initargs=(os.getpid(),))
        return ex, (1 if isolate else 2 * n)

    return open_executor


@contextlib.contextmanager
def dask_executors(address: str) -> Iterator[ExecutorFactory]:
    """A ``distributed.Client`` on the scheduler at ``address``, its ``get_executor(pure=False)``;
    every point is submitted at once (the scheduler does the queueing). :class:`SweepError` if
    ``distributed`` is missing or no scheduler answers within :data:`CONNECT_TIMEOUT_S`."""
    try:
        from distributed import Client
    except ImportError:
        raise SweepError(f"--scheduler {address}: running on a cluster needs dask.distributed; install"
                         " skinviz's 'sweep' extra, or leave out --scheduler to run locally") from None
    try:
        client = Client(address, set_as_default=False, timeout=CONNECT_TIMEOUT_S)
    except (OSError, TimeoutError, ValueError, TypeError) as exc:
        raise SweepError(f"--scheduler {address}: no Dask scheduler answered within {CONNECT_TIMEOUT_S} s"
                         f" ({error_message(exc)}); check the address or start one with `dask scheduler`") from None
    with client:
        yield lambda pending, isolate: (client.get_executor(pure=False), max(1, pending))


def _abandon(ex: Executor) -> None:
    """Stop ``ex`` now: cancel what has not started and kill the local worker processes (a point is
    written by the coordinator, so a killed worker loses only its unfinished point)."""
    procs = list((getattr(ex, "_processes", None) or {}).values())  # ProcessPoolExecutor's, by pid
    try:
        ex.shutdown(wait=False, cancel_futures=True)
    except TypeError:  # distributed's ClientExecutor: cancels what is pending
        with contextlib.suppress(Exception):
            ex.shutdown(wait=False)
    except Exception:  # noqa: BLE001 - stopping anyway
        pass
    for p in procs:
        with contextlib.suppress(Exception):
            p.kill()
    for p in procs:
        with contextlib.suppress(Exception):
            p.join(5)
    # The pool's manager thread closes its wake-up pipe when it sees the workers gone; left running,
    # it races the interpreter's exit hook, which writes to that pipe ("Bad file descriptor" on
    # stderr after a clean SIGTERM). Wait for it here.
    manager = getattr(ex, "_executor_manager_thread", None)
    if manager is not None:
        with contextlib.suppress(Exception):
            manager.join(5)


def run_points(open_executor: ExecutorFactory, tasks: list[tuple[Point, tuple]],
               on_result: Callable[[Point, dict], None]) -> None:
    """Compute ``tasks`` (``(point, compute_point arguments)``) through executors from
    ``open_executor`` and call ``on_result`` for each as it finishes.

    A point whose future raises (e.g. Dask's ``KilledWorker``: the point took its workers down) is
    recorded as failed. A local worker that dies (a crash in C, the OOM killer) breaks the whole
    pool (``BrokenProcessPool``): its unfinished points are queued again on a fresh pool. After a
    second break the rest run one at a time, so that the next break blames exactly the point that
    caused it (recorded as failed). An exception out of the loop (SIGINT, SIGTERM) kills the
    workers at once instead of waiting for their points.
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
                    try:
                        inflight[ex.submit(compute_point, *task[1])] = task
                    except BrokenProcessPool:  # a worker died since the last result
                        queue.appendleft(task)
                        broken = True
                        break
                if broken:
                    break
                done, _ = wait(list(inflight), return_when=FIRST_COMPLETED)
                for f in done:
                    settle(f, inflight.pop(f))
            if broken:
                wait(list(inflight))
                for f, task in list(inflight.items()):
                    settle(f, task)
                inflight.clear()
        except BaseException:
            _abandon(ex)
            raise
        ex.shutdown(wait=True)
        if broken:
            crashes += 1


# ------------------------------------------------------------------------------ signals -----

class _Stop(BaseException):
    """Raised in the main thread by SIGINT or SIGTERM during a run."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


class _Signals:
    """SIGINT and SIGTERM as :class:`_Stop` in the main thread, raised once (a second signal while
    the run stops is ignored, so that the clean-up is not cut short) and never inside :meth:`held`
    (recording a finished point): there it is raised when the block ends, so that what is counted
    is what is on disk."""

    def __init__(self) -> None:
        self.seen: list[int] = []
        self.holding = 0
        self.pending: int | None = None

    def handler(self, signum, frame) -> None:
        if self.seen:
            return
        self.seen.append(signum)
        if self.holding:
            self.pending = signum
        else:
            raise _Stop(signum)

    @contextlib.contextmanager
    def held(self) -> Iterator[None]:
        self.holding += 1
        try:
            yield
        finally:
            self.holding -= 1
        if not self.holding and self.pending is not None:
            signum, self.pending = self.pending, None
            raise _Stop(signum)


@contextlib.contextmanager
def _stop_on_signals() -> Iterator[_Signals]:
    """Install :class:`_Signals`' handler for SIGINT and SIGTERM (main thread only); the old
    handlers come back after."""
    sig = _Signals()
    if threading.current_thread() is not threading.main_thread():
        yield sig
        return
    old = {s: signal.signal(s, sig.handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield sig
    finally:
        for s, h in old.items():
            signal.signal(s, h)


# ------------------------------------------------------------------------------ the run -----

@dataclass
class SweepReport:
    """What one :func:`run_sweep` did.

    ``points``: every point of the sweep; ``selected``: those ``only`` / ``rerun_failed`` chose;
    of these ``skipped`` were done before, ``done`` were computed now, ``failed`` failed now,
    ``not_retried`` had failed before and were not run (``retry_failed=False``), ``pending`` were
    not run (``rerun_failed`` leaves out the points that never failed; an interrupted run leaves
    the rest). ``errors``: point name -> error of the failures of this run. ``report_error``: why
    the table, sheet and plots could not be written (the points are kept).
    """

    out_dir: Path
    points: int
    skipped: int
    done: int
    failed: int
    elapsed_s: float
    run_id: str
    work_s: float = 0.0
    files: dict[str, Path] = field(default_factory=dict)
    selected: int = 0
    not_retried: int = 0
    errors: dict[str, str] = field(default_factory=dict)
    interrupted: str | None = None
    report_error: str | None = None

    @property
    def pending(self) -> int:
        return self.selected - self.skipped - self.done - self.failed - self.not_retried

    @property
    def finished(self) -> int:
        """Points of the selection with a complete folder now."""
        return self.skipped + self.done


class SweepInterrupted(Exception):
    """A run stopped by SIGINT or SIGTERM; ``report`` says what was finished, ``signum`` by what."""

    def __init__(self, report: SweepReport, signum: int) -> None:
        self.report, self.signum = report, signum
        name = signal.Signals(signum).name
        super().__init__(f"interrupted by {name}: {report.finished} of {report.selected} points are finished"
                         f" ({report.done} in this run), {report.failed} failed")


def _check_out_dir(out: Path) -> None:
    """Refuse a results folder that is a file, lies under a file, or cannot be written, before any work."""
    if out.exists() and not out.is_dir():
        raise SweepError(f"-o {out}: is a file, not a folder; give a folder for the results")
    anc = out
    while not anc.exists() and anc != anc.parent:
        anc = anc.parent
    if not anc.is_dir():
        raise SweepError(f"-o {out}: {anc} is a file, not a folder; give a folder for the results")
    if not os.access(anc, os.W_OK | os.X_OK):
        raise SweepError(f"-o {out}: {anc} is not writable; choose another folder or fix its permissions")


def run_sweep(sweep: Sweep, out_dir: str | os.PathLike[str], *, workers: int | None = None,
              scheduler: str | None = None, progress: bool = True, retry_failed: bool = True,
              reports: bool = True, only: Iterable[str] = (), rerun_failed: bool = False,
              max_points: int | None = MAX_POINTS, timeout: float | None = None) -> SweepReport:
    """Run every unfinished point of ``sweep`` and write the results under ``out_dir``.

    Every point is made and validated first (:func:`~skinviz.sweep.points.expand_points`) and the
    output folder and scheduler checked: any :class:`SweepError` comes before anything is written.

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
        Run again the points recorded as failed by an earlier run (else they count as
        ``not_retried``).
    reports : bool
        Write the table, contact sheet and plots at the end.
    only : list of str
        Run only the points that match one of these filters (``scale=1.5``, ``furrows.scale=1.5,seed=2``;
        :func:`~skinviz.sweep.points.select_points`).
    rerun_failed : bool
        Run only the points recorded as failed.
    max_points : int or None
        Refuse a sweep of more points (counted before they are made).
    timeout : float, optional
        Seconds one point may take; a point past it fails with ``timeout after N s`` and the
        run goes on.

    Raises
    ------
    SweepError
        A bad sweep, filter, option, output folder or scheduler (nothing was run).
    SweepInterrupted
        SIGINT or SIGTERM stopped the run (the workers are gone, finished points kept).
    """
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise SweepError(f"--workers {workers!r}: expected a positive number of worker processes")
    if timeout is not None and not (isinstance(timeout, (int, float)) and math.isfinite(timeout) and timeout > 0):
        raise SweepError(f"--timeout {timeout!r}: expected a positive number of seconds")
    if max_points is not None and max_points < 1:
        raise SweepError(f"--max-points {max_points!r}: expected a positive number")
    out = Path(out_dir)
    t_start = time.perf_counter()
    run_id = f"{time.strftime('%Y%m%dT%H%M%S')}-{uuid.uuid4().hex[:8]}"
    rep = SweepReport(out, 0, 0, 0, 0, 0.0, run_id)
    with _stop_on_signals() as signals:
        try:
            _run(sweep, out, rep, signals, workers=workers, scheduler=scheduler, progress=progress,
                 retry_failed=retry_failed, reports=reports, only=only, rerun_failed=rerun_failed,
                 max_points=max_points, timeout=timeout)
        except _Stop as stop:
            rep.interrupted = signal.Signals(stop.signum).name
            rep.elapsed_s = time.perf_counter() - t_start
            raise SweepInterrupted(rep, stop.signum) from None
    rep.elapsed_s = time.perf_counter() - t_start
    return rep


def _run(sweep: Sweep, out: Path, rep: SweepReport, signals: _Signals, *, workers, scheduler, progress,
         retry_failed, reports, only, rerun_failed, max_points, timeout) -> None:
    points = expand_points(sweep, max_points=max_points)
    chosen = select_points(sweep, points, only)
    rep.points, rep.selected = len(points), len(chosen)
    _check_out_dir(out)
    with contextlib.ExitStack() as stack:
        open_executor = (stack.enter_context(dask_executors(scheduler)) if scheduler
                         else local_executors(workers or os.cpu_count() or 1))
        try:
            (out / "points").mkdir(parents=True, exist_ok=True)
            (out / "failed").mkdir(exist_ok=True)
        except OSError as exc:
            raise SweepError(f"-o {out}: cannot make the results folder: {error_message(exc)}") from None
        with _Lock(out / ".lock"):
            _run_locked(sweep, out, rep, points, chosen, open_executor, signals, scheduler=scheduler, workers=workers,
                        progress=progress, retry_failed=retry_failed, reports=reports, rerun_failed=rerun_failed,
                        timeout=timeout)


def _run_locked(sweep: Sweep, out: Path, rep: SweepReport, points: list[Point], chosen: list[Point],
                open_executor: ExecutorFactory, signals: _Signals, *, scheduler, workers, progress,
                retry_failed, reports, rerun_failed, timeout) -> None:
    run_id = rep.run_id
    for stale in itertools.chain((out / "points").glob(".tmp-*"), (out / "points").glob(".old-*")):
        shutil.rmtree(stale, ignore_errors=True)
    atomic_write_bytes(out / "sweep.json", _dump({
        "sweep": dataclasses.asdict(sweep),
        "points": [{"name": p.name, "id": p.id, "values": p.values} for p in points],
    }))
    events = open(out / "events.jsonl", "a", encoding="utf-8")

    def log(event: dict) -> None:
        try:
            events.write(json.dumps(_jsonable({"run": run_id, "time": time.time(), **event})) + "\n")
            events.flush()
        except OSError:  # a full disk must not take the run down; the point folders are the record
            pass

    log({"event": "start", "points": len(points), "selected": len(chosen), "scheduler": scheduler,
         "workers": workers})

    def record_failure(p: Point, error: str, tb: str = "") -> None:
        rep.failed += 1
        rep.errors[p.name] = error
        try:
            atomic_write_bytes(out / "failed" / f"{p.name}.json", _dump({
                "status": "failed", "values": p.values, "error": error, "traceback": tb,
                "project": p.project, "run": run_id, "time": time.time()}))
        except OSError:
            pass
        log({"event": "failed", "point": p.name, "error": error})

    todo: list[tuple[Point, tuple]] = []
    for p in chosen:
        if _is_done(out / "points" / p.name, sweep.outputs):
            rep.skipped += 1
            continue
        had_failed = (out / "failed" / f"{p.name}.json").exists()
        if rerun_failed and not had_failed:
            continue
        if had_failed and not retry_failed:
            rep.not_retried += 1
            continue
        todo.append((p, (p.project, p.base_dir, sweep.outputs, sweep.render, sweep.metrics, timeout)))

    bar = None
    if progress and todo:
        from tqdm import tqdm

        bar = tqdm(total=len(todo), desc="sweep", unit="pt", file=sys.stderr, dynamic_ncols=True)

    def on_result(p: Point, res: dict) -> None:
        with signals.held():  # the point's folder and its count, or neither
            record(p, res)

    def record(p: Point, res: dict) -> None:
        rep.work_s += float(res.get("timings", {}).get("total", 0.0) or 0.0)
        if "error" in res:
            record_failure(p, res["error"], res.get("traceback", ""))
        else:
            rec = _result_record(p.values, sweep.outputs, res, run_id)
            try:
                _write_point_dir(out / "points" / p.name, res["files"],
                                 {"point.json": _dump({"values": p.values, "project": p.project}),
                                  "result.json": _dump(rec)})
            except OSError as exc:  # this point's failure, not the run's
                record_failure(p, f"writing the point's folder failed: {error_message(exc)}")
            else:
                with contextlib.suppress(FileNotFoundError):
                    (out / "failed" / f"{p.name}.json").unlink()
                rep.done += 1
                log({"event": "done", "point": p.name})
        if bar is not None:
            bar.update(1)
            bar.set_postfix(failed=rep.failed, refresh=False)

    end = "end"
    try:
        if todo:
            run_points(open_executor, todo, on_result)
    except _Stop:
        end = "interrupted"
        raise
    finally:
        if bar is not None:
            bar.close()
        log({"event": end, "done": rep.done, "failed": rep.failed, "skipped": rep.skipped,
             "not_retried": rep.not_retried})
        events.close()
    if reports:
        try:
            rep.files = write_reports(out, points, sweep)
        except OSError as exc:  # the points are written; the reports can be made again
            rep.report_error = f"the reports could not be written ({error_message(exc)}); --report-only writes them"
