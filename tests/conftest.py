import os
import tempfile

import pytest
from _meshes import grid_mesh

os.environ.setdefault("PYVISTA_OFF_SCREEN", "true")
# The atlas cache (skinviz.geometry.atlas) of the test run: a folder of its own, not the user's,
# shared by the CLI subprocesses (they inherit the environment).
os.environ.setdefault("SKINVIZ_CACHE_DIR", tempfile.mkdtemp(prefix="skinviz-test-cache-"))


@pytest.fixture
def flat_grid():
    from skinviz.geometry.mesh import make_mesh

    return make_mesh(*grid_mesh(5), name="grid")


def pytest_collection_modifyitems(config, items):
    # The Qt app tests run last: once a pyvistaqt QtInteractor has made its on-screen GL context,
    # VTK's later off-screen windows in the same process draw wide lines one pixel wide (vtk 9.7,
    # Mesa under Xvfb), which the pixel counts of test_render notice. Stable sort: order kept.
    items.sort(key=lambda item: item.path.name == "test_app.py")


# --- tests that time themselves run alone ------------------------------------------------------
# The suite runs on several worker processes (pytest-xdist, `-n` in pyproject.toml). A test marked
# `serial` asserts a duration (a cancel within 100 ms, a GUI pause, a cache read): it takes an
# exclusive lock for its setup, call and teardown, every other test a shared one, so that no other
# test competes with it for the cores. Without workers the lock is not taken.
_LOCK = {"fd": None}


def pytest_configure(config):
    config.addinivalue_line("markers", "serial: asserts a duration; runs while no other test runs")
    uid = getattr(config, "workerinput", {}).get("testrunuid")
    if uid:
        path = os.path.join(tempfile.gettempdir(), f"skinviz-pytest-{uid}.lock")
        _LOCK["fd"] = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        # one atlas cache for all the workers of this run (its files are written atomically)
        cache = os.path.join(tempfile.gettempdir(), f"skinviz-test-cache-{uid}")
        os.makedirs(cache, exist_ok=True)
        os.environ["SKINVIZ_CACHE_DIR"] = cache


@pytest.hookimpl(wrapper=True)
def pytest_runtest_protocol(item, nextitem):
    fd = _LOCK["fd"]
    if fd is None:
        return (yield)
    import fcntl

    fcntl.flock(fd, fcntl.LOCK_EX if item.get_closest_marker("serial") else fcntl.LOCK_SH)
    try:
        return (yield)
    finally:
        fcntl.flock(fd, fcntl.LOCK_UN)
