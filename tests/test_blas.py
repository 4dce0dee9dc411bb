"""BLAS threads (skinviz.blas): ``import skinviz`` leaves the environment and every thread pool as
they were; skinviz's own computations run BLAS on one thread (OpenBLAS's idle threads spin on the
cores the C core's threads need, and the thread count changes the field solve's rounding) and give
the pools back as they found them. Each check runs in a fresh interpreter."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

ENV = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}


def run(code: str, env_threads: str | None = None) -> dict:
    env = dict(ENV)
    if env_threads is not None:
        env["OPENBLAS_NUM_THREADS"] = env_threads
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout
    return json.loads(out.strip().splitlines()[-1])


POOLS = """
def pools():
    from threadpoolctl import threadpool_info
    return sorted((i["filepath"], i["num_threads"]) for i in threadpool_info() if i["user_api"] == "blas")
"""


@pytest.mark.parametrize("numpy_first", [True, False])
def test_import_skinviz_changes_neither_the_environment_nor_the_thread_pools(numpy_first):
    code = POOLS + f"""
import json, os
if {numpy_first}:
    import numpy, scipy.sparse.linalg
    before = pools()
env = dict(os.environ)  # (after threadpoolctl's first look, which sets a variable of its own)
import skinviz, skinviz.pipeline, skinviz.api
env_same = env == dict(os.environ)
if not {numpy_first}:
    import numpy, scipy.sparse.linalg
    before = None
print(json.dumps({{"env_same": env_same, "before": before, "after": pools()}}))
"""
    # what the same libraries get in a process that never imports skinviz
    plain = run(POOLS + "import json, numpy, scipy.sparse.linalg\nprint(json.dumps(pools()))")
    r = run(code)
    assert r["env_same"]
    assert r["after"] == [list(p) for p in plain] and r["after"], (r, plain)
    if numpy_first:
        assert r["before"] == r["after"]


PIPELINE = POOLS + """
import json
import numpy as np
from threadpoolctl import threadpool_limits
from skinviz.blas import single_blas
from skinviz.pipeline import Pipeline
from skinviz.project import load_preset

inside = []
p = load_preset("hand")
p = p.replace(projection=p.projection.replace(resolution=256))
runs = []
for n in (2, 1):
    with threadpool_limits(n, user_api="blas"):
        before = pools()
        with single_blas():
            inside.append(pools())
        pipe = Pipeline(p)
        f, t, h = pipe.fields(), pipe.texture(), pipe.maps().height
        runs.append((f.d1, f.d2, t.uv, h))
        after = pools()
        # as the user set them, SciPy's too if the computation loaded it
        assert dict(before).items() <= dict(after).items() and all(k == n for _, k in after), (before, after)
same = [bool(np.array_equal(a, b)) for a, b in zip(*runs)]
print(json.dumps({"same": same, "inside": inside, "outside": before}))
"""


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="one core: BLAS has one thread anyway")
def test_skinviz_results_do_not_depend_on_the_users_blas_threads():
    """The user's NumPy on 2 threads or 1: the fields, layout and heights are the same bit for bit
    (the 2-thread field solve rounds differently, by about 1e-16, outside skinviz's limit), and
    the user's pools are as they set them after each call (a library that the computation loaded
    too: the chart atlas, built afresh in the test's own cache folder, loads SciPy's)."""
    r = run(PIPELINE)
    assert r["same"] == [True, True, True, True], r
    assert all(n == 1 for pools in r["inside"] for _, n in pools), r


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="one core: BLAS has one thread anyway")
def test_a_users_own_openblas_setting_is_the_count_inside():
    code = POOLS + """
import json
from skinviz.blas import single_blas
from threadpoolctl import threadpool_limits
import numpy
with threadpool_limits(1, user_api="blas"):
    with single_blas():
        inside = pools()
print(json.dumps(inside))
"""
    inside = run(code, env_threads="2")
    assert inside and all(n == 2 for _, n in inside), inside


def test_nested_and_concurrent_uses_restore_the_pools_once_all_have_left():
    code = POOLS + """
import json, threading
import numpy
from skinviz.blas import single_blas
start = pools()
entered, release, seen = threading.Event(), threading.Event(), {}
def worker():
    with single_blas():
        entered.set()
        release.wait()
t = threading.Thread(target=worker)
t.start(); entered.wait()
with single_blas():
    with single_blas():
        seen["nested"] = pools()
seen["worker_still_inside"] = pools()  # the main thread left; the worker has not
release.set(); t.join()
seen["end"] = pools()
seen["start"] = start
print(json.dumps(seen))
"""
    r = run(code)
    assert all(n == 1 for _, n in r["nested"] + r["worker_still_inside"]), r
    assert r["end"] == r["start"], r
    if (os.cpu_count() or 1) >= 2:
        assert any(n > 1 for _, n in r["start"]), r  # else nothing was limited and restored
