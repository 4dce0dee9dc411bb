"""The sweep benchmark: 16 points of the hand with 1 and 2 local workers, and the per-point
overhead of the coordination with one warm worker."""
from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path
from typing import Any

from skinviz.sweep.compute import compute_point
from skinviz.sweep.executors import local_executors, run_sweep
from skinviz.sweep.points import expand_points
from skinviz.sweep.spec import Sweep
from skinviz.sweep.store import _dump, _result_record, _write_point_dir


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
        pool, _ = local_executors(1)(1, False)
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
