"""``skinviz sweep`` as a user runs it, in real processes: killed by each signal (the coordinator by
SIGKILL, SIGTERM and SIGINT, a worker by SIGKILL) no process of the sweep survives and the re-run
gives the same files as a clean run; exit codes and counts of failed points; ``--timeout``,
``--rerun-failed``, ``--only``; an unreachable scheduler; a point's write error."""
from __future__ import annotations

import json
import os
import re
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

SWEEP = """
base = "hand"
set = ["resolution=128"]
outputs = ["height", "normal", "metrics"]
[axes]
seed = {start = 0, stop = 15}
"""
N_POINTS = 16
ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "PYTHONDONTWRITEBYTECODE": "1"}


def skinviz(*args: str) -> list[str]:
    return [sys.executable, "-m", "skinviz", *args]


def run(args: list[str], cwd: Path, timeout: float = 180, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(args, cwd=cwd, env=ENV, capture_output=True, text=True, timeout=timeout,
                          stdin=subprocess.DEVNULL, **kw)


def finished(out: Path) -> dict[str, dict]:
    """Point folder -> its files' bytes (images) and result (metrics, statistics)."""
    res = {}
    pts = out / "points"
    for p in sorted(pts.iterdir()) if pts.exists() else ():
        if p.name.startswith("."):
            continue
        rec = json.loads((p / "result.json").read_text())
        res[p.name] = {"height": (p / "height.png").read_bytes(), "normal": (p / "normal.png").read_bytes(),
                       "metrics": rec["metrics"], "stats": rec["stats"]}
    return res


@pytest.fixture(scope="module")
def clean_run(tmp_path_factory) -> dict[str, dict]:
    """The sweep run once, undisturbed: what every killed-and-resumed run must reproduce."""
    d = tmp_path_factory.mktemp("clean")
    (d / "sweep.toml").write_text(SWEEP)
    r = run(skinviz("sweep", "sweep.toml", "-o", "out", "--workers", "2", "--no-progress"), d)
    assert r.returncode == 0, r.stderr
    res = finished(d / "out")
    assert len(res) == N_POINTS
    return res


def alive(procs: list[psutil.Process]) -> list[psutil.Process]:
    out = []
    for p in procs:
        try:
            if p.is_running() and p.status() != psutil.STATUS_ZOMBIE:
                out.append(p)
        except psutil.NoSuchProcess:
            pass
    return out


def start(tmp_path: Path) -> tuple[subprocess.Popen, list[psutil.Process]]:
    """Start the sweep (its own process group, like a shell job); return it once it has finished
    two points, with every process it started (resource tracker, workers)."""
    (tmp_path / "sweep.toml").write_text(SWEEP)
    proc = subprocess.Popen(skinviz("sweep", "sweep.toml", "-o", "out", "--workers", "2", "--no-progress"),
                            cwd=tmp_path, env=ENV, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    main = psutil.Process(proc.pid)
    deadline = time.monotonic() + 90
    pts = tmp_path / "out" / "points"
    while time.monotonic() < deadline:
        n = len([p for p in pts.iterdir() if not p.name.startswith(".")]) if pts.exists() else 0
        if n >= 2:
            break
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.01)
    else:
        proc.kill()
        pytest.fail("no point finished in 90 s")
    children = main.children(recursive=True)
    workers = [c for c in children if "spawn_main" in " ".join(c.cmdline())]
    tracker = [c for c in children if "resource_tracker" in " ".join(c.cmdline())]
    assert len(workers) == 2 and len(tracker) == 1, [c.cmdline() for c in children]
    assert proc.poll() is None, "the sweep ended before it could be killed"
    return proc, children


def assert_all_gone(procs: list[psutil.Process], within: float = 5.0) -> float:
    t0 = time.monotonic()
    while alive(procs) and time.monotonic() - t0 < within:
        time.sleep(0.05)
    left = alive(procs)
    assert not left, f"still running after {within} s: {[p.cmdline() for p in left]}"
    return time.monotonic() - t0


def assert_resumes_identically(tmp_path: Path, clean: dict, resume: list[str] | None = None) -> None:
    before = finished(tmp_path / "out")
    assert 2 <= len(before) <= N_POINTS
    r = run(resume or skinviz("sweep", "sweep.toml", "-o", "out", "--workers", "2", "--no-progress"), tmp_path)
    assert r.returncode == 0, r.stderr
    m = re.search(r"(\d+) done now, (\d+) done before, 0 failed", r.stdout)
    assert m and int(m[1]) + int(m[2]) == N_POINTS and int(m[2]) >= len(before), r.stdout
    after = finished(tmp_path / "out")
    assert after == clean  # the same points, the same image bytes, metrics and statistics
    assert not [p for p in (tmp_path / "out" / "points").iterdir() if p.name.startswith(".")]


def test_sigkill_of_the_main_process_takes_the_workers_along(tmp_path, clean_run):
    proc, procs = start(tmp_path)
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate()
    assert proc.returncode == -signal.SIGKILL
    assert_all_gone(procs)
    assert_resumes_identically(tmp_path, clean_run)


@pytest.mark.parametrize("sig,code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_sigterm_and_ctrl_c_stop_cleanly(tmp_path, clean_run, sig, code):
    proc, procs = start(tmp_path)
    if sig == signal.SIGINT:
        os.killpg(proc.pid, sig)  # Ctrl-C: the terminal signals the whole process group
    else:
        os.kill(proc.pid, sig)
    stdout, stderr = proc.communicate(timeout=30)
    assert proc.returncode == code, stderr
    assert_all_gone(procs)
    assert "Traceback" not in stderr and "Error" not in stderr
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, stderr
    name = signal.Signals(sig).name
    m = re.fullmatch(rf"skinviz: interrupted by {name}: (\d+) of {N_POINTS} points are finished \((\d+) in this run\),"
                     r" 0 failed; resume with: (skinviz sweep .*)", lines[0])
    assert m, lines[0]
    assert int(m[1]) == int(m[2]) == len(finished(tmp_path / "out")) >= 2
    events = [json.loads(ln) for ln in (tmp_path / "out" / "events.jsonl").read_text().splitlines()]
    assert events[-1]["event"] == "interrupted" and events[-1]["done"] == int(m[1])
    # the command it prints is the one that resumes
    assert_resumes_identically(tmp_path, clean_run, resume=[sys.executable, "-m", *shlex.split(m[3])])


def test_sigkill_of_a_worker_fails_nothing(tmp_path, clean_run):
    proc, procs = start(tmp_path)
    worker = next(p for p in procs if "spawn_main" in " ".join(p.cmdline()))
    worker.send_signal(signal.SIGKILL)
    main, seen = psutil.Process(proc.pid), {p.pid: p for p in procs}
    deadline = time.monotonic() + 120
    while proc.poll() is None and time.monotonic() < deadline:  # the fresh pool's workers too
        try:
            seen.update({c.pid: c for c in main.children(recursive=True)})
        except psutil.NoSuchProcess:
            break
        time.sleep(0.05)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 0, stderr
    assert f"{N_POINTS} points: " in stdout and " 0 failed" in stdout, stdout
    assert len(seen) > len(procs)  # the broken pool was replaced
    assert_all_gone(list(seen.values()))
    assert finished(tmp_path / "out") == clean_run
    assert_resumes_identically(tmp_path, clean_run)  # and a re-run has nothing to do


# --- exit codes, counts and the run's flags ------------------------------------------------------

TWO = """
base = "hand"
set = ["resolution=64"]
outputs = ["height"]
[axes]
scale = [1, 1.0, 1.5]
"""


def test_failed_points_exit_3_and_are_counted_as_failed(tmp_path):
    (tmp_path / "s.toml").write_text(TWO)
    r = run(skinviz("sweep", "s.toml", "-o", "out", "--workers", "1", "--no-progress", "--timeout", "0.001"), tmp_path)
    assert r.returncode == 3, r.stderr
    assert "2 points: 0 done now, 0 done before, 2 failed" in r.stdout  # scale 1 and 1.0 are one point
    assert r.stderr.count("timeout after 0.001 s") == 2 and "Traceback" not in r.stderr
    fails = [json.loads(p.read_text()) for p in (tmp_path / "out" / "failed").iterdir()]
    assert sorted(f["error"] for f in fails) == ["timeout after 0.001 s"] * 2
    r = run(skinviz("sweep", "s.toml", "-o", "out", "--no-retry-failed", "--no-progress"), tmp_path)
    assert r.returncode == 3 and "0 failed, 2 failed before and not retried" in r.stdout, r.stdout
    r = run(skinviz("sweep", "s.toml", "-o", "out", "--rerun-failed", "--only", "scale=1", "--no-progress"),
            tmp_path)
    assert r.returncode == 0 and "1 of 2 points: 1 done now, 0 done before, 0 failed (" in r.stdout, r.stdout
    r = run(skinviz("sweep", "s.toml", "-o", "out", "--rerun-failed", "--no-progress"), tmp_path)
    assert r.returncode == 0 and "2 points: 1 done now, 1 done before, 0 failed" in r.stdout, r.stdout
    assert not list((tmp_path / "out" / "failed").iterdir())


def test_timeout_cancels_the_generate():
    from skinviz.project import Project
    from skinviz.settings import apply_settings
    from skinviz.sweep.compute import compute_point
    from skinviz.sweep.points import _project_doc

    doc = _project_doc(apply_settings(Project(part="hand"), ["resolution=2048"]))
    t0 = time.perf_counter()
    full = compute_point(doc, None, ["height"])
    t_full = time.perf_counter() - t0
    assert "error" not in full
    doc["furrows"]["seed"] = 5  # the texture is cached in this process, the pattern is not
    t0 = time.perf_counter()
    cut = compute_point(doc, None, ["height"], timeout=0.05)
    t_cut = time.perf_counter() - t0
    assert cut["error"] == "timeout after 0.05 s" and "files" not in cut
    assert t_cut < max(0.5, 0.6 * full["timings"]["furrows"] + full["timings"]["texture"]), (t_cut, full["timings"])
    assert t_full > t_cut


@pytest.mark.serial
def test_unreachable_scheduler_fails_within_10_s(tmp_path):
    (tmp_path / "s.toml").write_text(TWO)
    t0 = time.monotonic()
    r = run(skinviz("sweep", "s.toml", "-o", "out", "--scheduler", "tcp://127.0.0.1:1"), tmp_path, timeout=60)
    assert time.monotonic() - t0 < 10
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [r.stderr.strip()]
    assert re.match(r"skinviz: error: --scheduler tcp://127\.0\.0\.1:1: no Dask scheduler answered within 5 s",
                    r.stderr)
    assert not (tmp_path / "out").exists()


def test_a_points_write_error_fails_that_point_only(tmp_path):
    # once the worker runs, the coordinator (which writes every point) gets a file-size limit, as a
    # full disk or a quota would be, that the 512-texel height map exceeds and the 64-texel one not
    (tmp_path / "s.toml").write_text(TWO.replace("scale = [1, 1.0, 1.5]", "resolution = [64, 512]")
                                     .replace('set = ["resolution=64"]\n', ""))
    proc = subprocess.Popen(skinviz("sweep", "s.toml", "-o", "out", "--workers", "1", "--no-progress"),
                            cwd=tmp_path, env=ENV, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    main = psutil.Process(proc.pid)
    deadline = time.monotonic() + 60
    while not [c for c in main.children() if "spawn_main" in " ".join(c.cmdline())]:
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.01)
    main.rlimit(psutil.RLIMIT_FSIZE, (60_000, 60_000))
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 3, stderr
    assert "2 points: 1 done now, 0 done before, 1 failed" in stdout, stdout
    assert re.search(r"failed: resolution=512--\w+: writing the point's folder failed: file too large",
                     stderr), stderr
    assert "Traceback" not in stderr
    done = [p.name for p in (tmp_path / "out" / "points").iterdir()]
    assert len(done) == 1 and done[0].startswith("resolution=64--")
    # no limit: the re-run writes it
    r = run(skinviz("sweep", "s.toml", "-o", "out", "--no-progress"), tmp_path)
    assert r.returncode == 0 and "1 done now, 1 done before, 0 failed" in r.stdout, r.stdout + r.stderr


def test_a_short_image_write_is_an_error(tmp_path):
    """OpenImageIO reports a short write only through its error text: a point computed with a full
    disk (here a file-size limit) in the worker's temporary folder must fail, not be done with a
    truncated map."""
    code = ("import resource, numpy as np\n"
            "from skinviz.imageio import ImageIOError, encode_image\n"
            "resource.setrlimit(resource.RLIMIT_FSIZE, (60000, 60000))\n"
            "try:\n    encode_image(np.random.default_rng(0).random((512, 512)), 'png', 'uint16')\n"
            "except ImageIOError as exc:\n    print('refused:', exc)\n")
    r = run([sys.executable, "-c", code], tmp_path)
    assert r.returncode == 0 and re.search(r"refused: OpenImageIO failed writing .*\.png: Write error", r.stdout), \
        r.stdout + r.stderr
