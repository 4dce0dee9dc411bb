import os

import pytest

from _meshes import grid_mesh

os.environ.setdefault("PYVISTA_OFF_SCREEN", "true")


@pytest.fixture
def flat_grid():
    from skinviz.mesh import make_mesh

    return make_mesh(*grid_mesh(5), name="grid")
