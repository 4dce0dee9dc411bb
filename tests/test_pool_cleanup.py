"""The app's process pool dies with the app: a killed app process leaves no worker running."""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import time

SCRIPT = textwrap.dedent("""
    import os, signal, sys, time
    from skinviz.widgets.worker import LazyProcessPool

    pool = LazyProcessPool(workers=2)
    it = pool.map(time.sleep, [60, 60])
    deadline = time.time() + 60
    while len(pool._pool._processes or {}) < 2 and time.time() < deadline:
        time.sleep(0.1)
    time.sleep(1.0)  # the workers have started their tasks
    print(" ".join(str(p) for p in pool._pool._processes), flush=True)
    os.kill(os.getpid(), signal.SIGKILL)  # a crash: no clean-up code runs
""")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie waiting for its reaper is gone too
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


def test_pool_workers_exit_when_the_app_process_is_killed():
    r = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=90)
    pids = [int(p) for p in r.stdout.split()]
    assert len(pids) == 2, r.stdout + r.stderr
    deadline = time.time() + 20
    while any(_alive(p) for p in pids) and time.time() < deadline:
        time.sleep(0.2)
    left = [p for p in pids if _alive(p)]
    for p in left:
        os.kill(p, 9)
    assert not left, f"pool workers {left} outlived the killed app process"
