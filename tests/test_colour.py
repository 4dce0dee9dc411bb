"""Colour management: linear shading, sRGB output, checked against Blender Cycles on the exported asset."""
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from skinviz.cli import main
from skinviz.imageio import read_image
from skinviz.pipeline import Pipeline
from skinviz.project import load_preset
from skinviz.render.colour import display_colour, srgb_decode, srgb_encode

BLENDER_PATH = Path(sys.prefix) / "blender"
HERE = Path(__file__).parent
SIZE = 160


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("SKINVIZ_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "atlas-cache"))


def test_srgb_curve_is_iec_61966_2_1():
    # published values of the curve, and its two pieces meeting at 0.0031308
    np.testing.assert_allclose(srgb_encode([0.0, 0.0031308, 0.18, 0.5, 1.0]),
                               [0.0, 0.040450, 0.461356, 0.735357, 1.0], atol=2e-6)
    x = np.linspace(0, 1, 1001)
    np.testing.assert_allclose(srgb_decode(srgb_encode(x)), x, atol=1e-12)
    assert np.all(np.diff(srgb_encode(x)) > 0)
    np.testing.assert_allclose(display_colour([[-0.5, 0.5, 2.0]]), [[0.0, srgb_encode(0.5), 1.0]])
    np.testing.assert_allclose(display_colour([0.2, 0.4, 0.6], "linear"), [0.2, 0.4, 0.6])
    with pytest.raises(ValueError, match="output"):
        display_colour([0.1, 0.2, 0.3], "gamma")


def cycles(glb: Path, out: Path, light: str) -> np.ndarray:
    """tests/blender_colour.py in Blender's Python (bpy): the RGBA render, uint8."""
    if sys.version_info[:2] != (3, 11):
        pytest.skip("bpy (Blender as a Python module) is published for CPython 3.11 only")
    assert (BLENDER_PATH / "bpy").is_dir(), "bpy is missing: run bash .ci/setup (installs it into .venv/blender)"
    env = dict(os.environ, PYTHONPATH=str(BLENDER_PATH), PYTHONNOUSERSITE="1")
    r = subprocess.run([sys.executable, "-s", str(HERE / "blender_colour.py"), str(glb), str(out), str(SIZE), light],
                       env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and out.exists(), r.stdout[-3000:] + r.stderr[-3000:]
    return read_image(out)


@pytest.mark.parametrize("light", ["0,0,1", "0.3,0.5,0.81"])
def test_skin_colour_matches_cycles_on_the_exported_hand(tmp_path, light):
    """The exported hand rendered by Cycles (Standard view transform, skinviz's light as a world
    and a sun) and by skinviz from the same side: mean skin colour within 10 % per channel; the
    linear (unencoded) output is not."""
    rs = pytest.importorskip("skinviz.render.renderer")
    glb = tmp_path / "hand.glb"
    assert main(["export", "hand", "-o", str(glb), "--resolution", "512"]) == 0
    ref = cycles(glb, tmp_path / "cycles.png", light)
    ref_mean = ref[..., :3][ref[..., 3] == 255].astype(float).mean(axis=0)

    p = load_preset("hand")
    p = p.replace(projection=p.projection.replace(kind="atlas", resolution=512))
    scene = Pipeline(p).scene()
    means = {}
    for output in ("srgb", "linear"):
        with rs.SkinRenderer(scene, size=(SIZE, SIZE), light=[float(x) for x in light.split(",")],
                             output=output) as r:
            img = r.render()
        skin = img.max(axis=2) > 0
        assert 0.5 < skin.sum() / (ref[..., 3] == 255).sum() < 2.0  # the same view of the same part
        means[output] = img[skin].astype(float).mean(axis=0)
    rel = np.abs(means["srgb"] - ref_mean) / ref_mean
    assert rel.max() <= 0.10, (means["srgb"], ref_mean)
    assert (np.abs(means["linear"] - ref_mean) / ref_mean).max() > 0.10, (means["linear"], ref_mean)
