"""Benchmark of the pattern metrics, for ``skinviz bench``: ``skinviz metrics hand`` beside
``skinviz generate hand``, both whole commands (interpreter, imports, texture, furrows; the
metrics' measurement against the writing of the maps), alternated in the same run.

The metrics are fast enough for sweeps when measuring a pattern costs about as much as writing
it: the target is ``metrics`` at most 1.2 times ``generate``.
"""
from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time

from skinviz.bench import Row

#: ``skinviz metrics hand`` may take at most this many times ``skinviz generate hand``.
TARGET_RATIO = 1.2


def _command_s(args: list[str]) -> float:
    """Wall seconds of ``skinviz ARGS`` in a fresh interpreter (output discarded)."""
    env = dict(os.environ, OPENBLAS_NUM_THREADS=os.environ.get("OPENBLAS_NUM_THREADS", "1"))
    t = time.perf_counter()
    subprocess.run([sys.executable, "-m", "skinviz", *args], check=True, env=env,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t


def bench_metrics(quick: bool = False) -> list[Row]:
    """Median wall time of ``skinviz metrics hand`` and ``skinviz generate hand`` (alternated:
    3 runs each, quick 1, after one warm-up run of each), and their ratio."""
    repeat = 1 if quick else 3
    with tempfile.TemporaryDirectory(prefix="skinviz-bench-") as tmp:
        gen_args = ["generate", "hand", "-o", os.path.join(tmp, "maps")]
        met_args = ["metrics", "hand"]
        _command_s(gen_args)
        _command_s(met_args)
        gen, met = [], []
        for _ in range(repeat):
            gen.append(_command_s(gen_args))
            met.append(_command_s(met_args))
    g, m = 1e3 * statistics.median(gen), 1e3 * statistics.median(met)
    return [Row(f"skinviz metrics hand (metrics / generate = {m / g:.2f}x; target <= {TARGET_RATIO:g}x)", m,
                TARGET_RATIO * g, "skinviz generate hand", g)]
