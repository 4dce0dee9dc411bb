"""The example notebook examples/quickstart.ipynb, executed in a real Jupyter kernel (nbclient,
ipykernel) as a user would run it, and its outputs checked: the pictures decode (OpenImageIO) to
the sizes asked for, the printed figures are those of the skin, the export wrote its file."""
from __future__ import annotations

import base64
import json
import re
import sys
import time
from pathlib import Path

import numpy as np
import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")
pytest.importorskip("vtk")

NOTEBOOK = Path(__file__).resolve().parents[1] / "examples" / "quickstart.ipynb"
#: The notebook's time budget on the test machine (it takes about 20 s on two cores).
BUDGET_S = 60.0


@pytest.fixture(scope="module")
def kernel(tmp_path_factory):
    """A kernel spec of this interpreter, first on JUPYTER_PATH: the kernel is the Python that has
    skinviz (not a ``python3`` kernel some other Jupyter installed)."""
    root = tmp_path_factory.mktemp("jupyter")
    spec = root / "kernels" / "skinviz-test"
    spec.mkdir(parents=True)
    spec.joinpath("kernel.json").write_text(json.dumps({
        "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "display_name": "skinviz test", "language": "python"}))
    mp = pytest.MonkeyPatch()
    mp.setenv("JUPYTER_PATH", str(root))
    yield "skinviz-test"
    mp.undo()


@pytest.fixture(scope="module")
def executed(tmp_path_factory, kernel):
    nb = nbformat.read(NOTEBOOK, as_version=4)
    assert not any(c.get("outputs") for c in nb.cells if c.cell_type == "code"), "commit the notebook without outputs"
    folder = tmp_path_factory.mktemp("notebook")
    t0 = time.perf_counter()
    nbclient.NotebookClient(nb, kernel_name=kernel, timeout=BUDGET_S,
                            resources={"metadata": {"path": str(folder)}}).execute()
    return nb, time.perf_counter() - t0, folder


def _outputs(nb, kind: str) -> list:
    return [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == kind]


def _text(nb) -> str:
    return "".join(o["text"] for o in _outputs(nb, "stream") if o["name"] == "stdout")


def test_notebook_runs_without_errors_or_warnings_within_its_budget(executed):
    nb, seconds, _ = executed
    assert seconds < BUDGET_S, seconds
    assert not _outputs(nb, "error")
    stderr = "".join(o["text"] for o in _outputs(nb, "stream") if o["name"] == "stderr")
    assert stderr == "", stderr


def test_notebook_pictures_decode_to_the_sizes_asked_for(executed, tmp_path):
    from skinviz.imageio import read_image

    nb, _, _ = executed
    pngs = [base64.b64decode(o["data"]["image/png"]) for o in _outputs(nb, "execute_result")
            if "image/png" in o["data"]]
    assert len(pngs) == 4  # the height map and three renders
    shapes, means = [], []
    for i, data in enumerate(pngs):
        f = tmp_path / f"out{i}.png"
        f.write_bytes(data)
        img = read_image(f, "uint8")
        shapes.append(img.shape[:2])
        means.append(float(np.mean(img)))
    assert shapes == [(512, 512), (384, 512), (384, 512), (384, 512)]
    assert all(5.0 < m < 250.0 for m in means), means  # pictures, not blank frames
    # the session's summary is rich HTML naming the mesh and its size
    html = next(o["data"]["text/html"] for o in _outputs(nb, "execute_result") if "text/html" in o["data"])
    from skinviz.geometry.mesh import load_part

    assert "hand" in html and f"{load_part('hand').n_vertices} vertices" in html


def test_notebook_prints_the_skins_figures(executed):
    nb, _, _ = executed
    text = _text(nb)
    grid = re.search(r"grid: (\d+) x (\d+) texels of ([\d.]+) mm", text)
    assert grid and grid.group(1, 2) == ("512", "512") and 0.3 < float(grid.group(3)) < 1.0, text
    hmin, hmean = map(float, re.search(r"height on the skin: min ([\d.]+), mean ([\d.]+)", text).groups())
    assert 0.0 <= hmin < hmean < 1.0, text
    share = float(re.search(r"texels in a furrow: ([\d.]+)%", text).group(1))
    assert 1.0 < share < 100.0, text
    assert "(384, 512, 3) uint8" in text
    assert "['hand.glb', 'hand_height_m.exr', 'hand_maps.json'] True" in text  # the asset and its height in metres


def test_plot_in_a_kernel_shows_the_trame_view_or_says_what_to_install(tmp_path, kernel):
    """``s.plot()`` in Jupyter: with the jupyter extra installed, a trame widget; without it, one
    error naming the extra (this checks whichever of the two this environment has)."""
    import importlib.util

    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_code_cell("import skinviz\ns = skinviz.open('hand', resolution=64)\n"
                                          "s.plot(size=(64, 48))")]
    nbclient.NotebookClient(nb, kernel_name=kernel, timeout=BUDGET_S, allow_errors=True,
                            resources={"metadata": {"path": str(tmp_path)}}).execute()
    outputs = nb.cells[0].outputs
    errors = [o for o in outputs if o.output_type == "error"]
    assert not [o for o in outputs if o.output_type == "stream" and o["name"] == "stderr"], outputs
    if any(importlib.util.find_spec(m) is None for m in ("trame_vtk", "trame_vuetify", "ipywidgets")):
        assert len(errors) == 1 and errors[0]["ename"] == "SkinvizError", outputs
        assert "pip install 'skinviz[jupyter]'" in errors[0]["evalue"]
    else:
        assert not errors, errors
        data = {k for o in outputs if o.output_type in ("display_data", "execute_result") for k in o["data"]}
        assert data & {"application/vnd.jupyter.widget-view+json", "text/html"}, outputs
