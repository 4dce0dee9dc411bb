"""BLAS on one thread (skinviz.blas): OpenBLAS's idle threads spin on the cores the C core's threads
need (a preview after a drag took 105 ms instead of 62 on two cores), and the thread count changes
the field solve's rounding, so one count for the whole process, whatever was imported first."""
from __future__ import annotations

import os
import subprocess
import sys

import pytest

PROBE = """
import {first}, {second}
from threadpoolctl import threadpool_info
from skinviz.pipeline import Pipeline
from skinviz.project import load_preset
before = [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]
Pipeline(load_preset("hand")).generator()
after = [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]
print(before, after)
"""


def probe(first: str, second: str, env_threads: str | None) -> tuple[list[int], list[int]]:
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    if env_threads is not None:
        env["OPENBLAS_NUM_THREADS"] = env_threads
    out = subprocess.run([sys.executable, "-c", PROBE.format(first=first, second=second)], env=env,
                         capture_output=True, text=True, check=True).stdout
    before, after = out.strip().split("] [")
    return eval(before + "]"), eval("[" + after)  # noqa: S307 - our own probe's two lists


@pytest.mark.parametrize("first, second", [("skinviz", "numpy"), ("numpy", "skinviz")])
def test_blas_runs_on_one_thread_whatever_is_imported_first(first, second):
    before, after = probe(first, second, None)
    assert before and all(n == 1 for n in before + after), (before, after)


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="one core: BLAS has one thread anyway")
def test_a_users_own_openblas_setting_is_respected():
    before, after = probe("numpy", "skinviz", "2")
    assert before and all(n == 2 for n in before + after), (before, after)
