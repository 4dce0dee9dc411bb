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
