"""Timings of the desktop app's targets: ``python -m skinviz.widgets.measure`` (needs an X server;
run under ``xvfb-run -a`` on a machine with no display).

* Preview latency: the hand at 1024, Edit vectors mode, the tip of a vector dragged by simulated
  mouse moves; the time from a mouse move to the re-interpolated fields and regenerated preview
  wrinkles being on screen (rendered). Sequential moves (each waits for its preview) and a
  continuous drag (a move every 16 ms, coalesced by the worker) are both reported.
* GUI stall: the longest gap between the ticks of a 5 ms ``QTimer`` on the GUI thread while a
  4096 x 4096 generate runs in the worker, and separately the time the GUI thread spends showing
  its result (texture swap and upload, one render).
* GUI stall during an exact-geodesic interpolation (``interpolation.method=geodesic_exact``): the
  same timer while the worker solves the hand's fields by exact geodesics (their distances in the
  window's process pool), until that result is on screen; and the time from the submit to the
  progress bar showing.
"""
from __future__ import annotations

import json
import sys
import tempfile
import time

import numpy as np


def _pump(app, until, timeout=60.0):
    end = time.perf_counter() + timeout
    while not until():
        if time.perf_counter() > end:
            raise TimeoutError("timed out")
        app.processEvents()
        time.sleep(0.0005)


def run(resolution: int = 1024, big: int = 4096, moves: int = 12) -> dict:
    from PySide6.QtCore import QTimer
    from PySide6.QtWidgets import QApplication

    app = QApplication.instance() or QApplication(sys.argv[:1])
    import pyvista  # noqa: F401

    from skinviz.project import open_target
    from skinviz.session import Session

    from skinviz.widgets.app import MainWindow
    from skinviz.widgets.interaction import world_to_display
    from skinviz.widgets.worker import preview_resolution

    p = open_target("hand")
    p = p.replace(projection=p.projection.replace(resolution=resolution))
    s = Session(p, autosave_dir=tempfile.mkdtemp(prefix="skinviz-measure-"))
    w = MainWindow(s, autosave_ms=0, size=(1100, 800))
    w.show()
    applied: list = []
    w.resultApplied.connect(lambda r: applied.append((time.perf_counter(), r)))
    _pump(app, lambda: any(r.stage == "full" for _, r in applied))
    s.set_mode("edit")
    m = s.mesh
    idx = np.flatnonzero(m.N[:, 2] > 0.9)
    v = int(idx[np.argmax(m.V[idx, 2])])
    iren = w.plotter.iren
    ren = w.plotter.renderer
    x, y, _ = world_to_display(ren, m.V[v])
    iren._mouse_left_button_click(int(x), int(y))
    assert s.selected == v
    _pump(app, lambda: not w.worker.busy)
    t1, _ = w.view.tips()
    tx, ty, _ = world_to_display(ren, t1)
    iren._mouse_left_button_press(int(tx), int(ty))
    assert w.view.style.dragging == 1
    seq: list[float] = []
    worker: list[float] = []
    for k in range(moves):
        applied.clear()
        ang = 0.25 * (k + 1)
        gx, gy = tx + 25 * np.sin(ang), ty + 25 * (np.cos(ang) - 1)
        t0 = time.perf_counter()
        iren._mouse_move(int(gx), int(gy))
        _pump(app, lambda: any(r.stage == "preview" and r.request.project == s.project for _, r in applied))
        t_app, r_app = next((t, r) for t, r in applied if r.request.project == s.project)
        w.view.render_now()
        seq.append(time.perf_counter() - t0)
        worker.append(r_app.timings["total"])
    # continuous drag: a move every 16 ms for 2 s
    applied.clear()
    moves_t = []
    t_end = time.perf_counter() + 2.0
    k = 0
    while time.perf_counter() < t_end:
        k += 1
        ang = 0.05 * k
        moves_t.append((time.perf_counter(), s.project if False else None))
        iren._mouse_move(int(tx + 30 * np.sin(ang)), int(ty + 30 * (np.cos(ang) - 1)))
        moves_t[-1] = (moves_t[-1][0], s.project)
        t_next = time.perf_counter() + 0.016
        while time.perf_counter() < t_next:
            app.processEvents()
            time.sleep(0.001)
    _pump(app, lambda: not w.worker.busy and not w.worker._pending)
    app.processEvents()
    cont = []
    for t_app, r in applied:
        if r.stage != "preview":
            continue
        t_move = next((t for t, pr in moves_t if pr == r.request.project), None)
        if t_move is not None:
            cont.append(t_app - t_move)
    iren._mouse_left_button_release()
    _pump(app, lambda: any(r.stage == "full" and r.request.project == s.project for _, r in applied))

    # GUI-thread timer gaps with nothing running (the machine's own scheduling noise)
    idle_ticks: list[float] = []
    timer0 = QTimer()
    timer0.timeout.connect(lambda: idle_ticks.append(time.perf_counter()))
    timer0.start(5)
    t_idle = time.perf_counter() + 2.0
    while time.perf_counter() < t_idle:
        app.processEvents()
        time.sleep(0.001)
    timer0.stop()

    # GUI stall during a big generate: switch to the big resolution first (the actors are rebuilt
    # and their shaders compiled on the GUI thread, measured apart), then GENERATE
    s.set_mode("wrinkles")
    w.panel.live.setChecked(False)
    t = time.perf_counter()
    s.set_projection(resolution=big)
    w.view.render_now()
    rebuild_ms = 1000 * (time.perf_counter() - t)
    _pump(app, lambda: not w.worker.busy, timeout=300)
    t_drain = time.perf_counter() + 1.5  # deliver and show the results of the switch first
    while time.perf_counter() < t_drain:
        app.processEvents()
        time.sleep(0.001)
    w.view.render_now()
    ticks: list[float] = []
    timer = QTimer()
    timer.timeout.connect(lambda: ticks.append(time.perf_counter()))
    applied.clear()
    apply_time = {}
    orig = w.view.apply_result

    def timed_apply(r):
        t = time.perf_counter()
        orig(r)
        w.view.render_now()  # include the texture upload and the frame
        apply_time[r.stage] = time.perf_counter() - t
        apply_time[r.stage + "_start"] = t

    w.view.apply_result = timed_apply  # type: ignore[method-assign]
    s.set_furrows(seed=1)  # a new pattern: a real generate, not a remake
    app.processEvents()
    w.view.render_now()
    timer.start(5)
    t0 = time.perf_counter()
    w.worker.submit(s.project, ("full",))  # what GENERATE does
    _pump(app, lambda: any(r.stage == "full" for _, r in applied), timeout=300)
    timer.stop()
    gen_time = next(r for _, r in applied if r.stage == "full").timings["total"]
    during = [t for t in ticks if t < apply_time["full_start"]]
    gaps = np.diff([t0, *during])

    # GUI stall during an exact-geodesic solve (back at the first resolution: the stall of the
    # generate that follows is measured above)
    w.view.apply_result = orig  # type: ignore[method-assign]
    s.set_projection(resolution=resolution)
    _pump(app, lambda: not w.worker.busy, timeout=300)
    applied.clear()
    ticks2: list[float] = []
    timer2 = QTimer()
    timer2.timeout.connect(lambda: ticks2.append(time.perf_counter()))
    shown: list[float] = []
    s.set_interpolation(method="geodesic_exact")  # the GUI's own frame for the change, not timed
    w.view.render_now()
    t_drain = time.perf_counter() + 0.5
    while time.perf_counter() < t_drain:
        app.processEvents()
        time.sleep(0.001)
    timer2.start(5)
    t0 = time.perf_counter()
    w.worker.submit(s.project, ("fields",))  # what INTERPOLATE does (live preview off)
    def exact_done():
        if not shown and w.progress_bar.isVisible():
            shown.append(time.perf_counter())
        return any(r.request.project == s.project for _, r in applied)
    _pump(app, exact_done, timeout=600)
    t_exact = time.perf_counter() - t0
    timer2.stop()
    t_applied = next(t for t, r in applied if r.request.project == s.project)
    tk = np.array([t0, *[t for t in ticks2 if t < t_applied]])
    gaps2 = np.diff(tk)
    worst = int(np.argmax(gaps2))
    s.dirty = False
    w.close()
    return {
        "resolution": resolution,
        "preview_resolution": preview_resolution(resolution),
        "sequential_preview_latency_ms": {"median": 1000 * float(np.median(seq)), "max": 1000 * float(np.max(seq)),
                                          "all": [round(1000 * t) for t in seq]},
        "worker_preview_ms": {"median": 1000 * float(np.median(worker)), "max": 1000 * float(np.max(worker))},
        "gui_max_gap_idle_ms": 1000 * float(np.diff(idle_ticks).max()),
        "continuous_drag_preview_latency_ms": ({"median": 1000 * float(np.median(cont)),
                                                "max": 1000 * float(np.max(cont)), "n": len(cont)} if cont else None),
        "big_resolution": big,
        "big_generate_s": gen_time,
        "gui_max_gap_during_generate_ms": 1000 * float(gaps.max()),
        "gui_rebuild_actors_for_new_resolution_ms": rebuild_ms,
        "gui_apply_full_result_ms": 1000 * apply_time["full"],
        "exact_geodesic_solve_s": t_exact,
        "gui_max_gap_during_exact_geodesic_ms": 1000 * float(gaps2.max()),
        "exact_geodesic_worst_gap_at_s": float(tk[worst] - t0),
        "exact_geodesic_gaps_over_30ms": int((gaps2 > 0.03).sum()),
        "progress_shown_after_ms": 1000 * (shown[0] - t0) if shown else None,
    }


if __name__ == "__main__":  # pragma: no cover
    print(json.dumps(run(), indent=2))
