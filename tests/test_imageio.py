"""Export through OpenImageIO: files read back equal what was written."""
from __future__ import annotations

import json

import numpy as np
import pytest
from _synth import grid_mesh

from skinviz.imageio import (
    check_formats,
    quantize16,
    read_image,
    write_height,
    write_image,
    write_maps,
    write_normals,
)
from skinviz.params import FurrowParams


def test_height_png_is_16_bit_and_reads_back_exactly(tmp_path):
    h = np.random.default_rng(0).uniform(-0.1, 1.1, (17, 23)).astype(np.float32)
    p = write_height(tmp_path / "h.png", h)
    back = read_image(p)
    assert back.dtype == np.uint16 and back.shape == (17, 23)
    np.testing.assert_array_equal(back, quantize16(h))
    # row 0 of the array is the top row of the file
    h2 = np.zeros((4, 4), np.float32)
    h2[0] = 1.0
    back = read_image(write_height(tmp_path / "top.png", h2))
    assert (back[0] == 65535).all() and (back[1:] == 0).all()


@pytest.mark.parametrize("ext", ["exr", "tif"])
def test_height_float_formats_are_exact(tmp_path, ext):
    h = np.random.default_rng(1).normal(size=(9, 13)).astype(np.float32)
    back = read_image(write_height(tmp_path / f"h.{ext}", h))
    assert back.dtype == np.float32
    np.testing.assert_array_equal(back, h)


@pytest.mark.parametrize("ext", ["png", "tif"])
def test_normal_maps_16_bit(tmp_path, ext):
    n = np.random.default_rng(2).normal(size=(6, 5, 3))
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    back = read_image(write_normals(tmp_path / f"n.{ext}", n))
    assert back.dtype == np.uint16 and back.shape == (6, 5, 3)
    np.testing.assert_array_equal(back, quantize16((n + 1) / 2))


def test_bad_shapes_and_formats(tmp_path):
    with pytest.raises(ValueError, match=r"\(3, 4, 5\)"):
        write_image(tmp_path / "x.png", np.zeros((3, 4, 5)))
    with pytest.raises(ValueError, match="format"):
        write_height(tmp_path / "x.jpg", np.zeros((3, 4)))
    with pytest.raises(ValueError, match=r"\(3, 4\)"):
        write_normals(tmp_path / "x.png", np.zeros((3, 4)))


def test_generate_outputs_writes_files_and_report(tmp_path):
    tex = grid_mesh(64, 48, d1=(0.9, 0.2), d2=(-0.2, 0.9), n=4)
    params = FurrowParams(seed=3, noise=0.1)
    from skinviz.wrinkles.furrows import WrinkleGenerator

    gen = WrinkleGenerator(tex, reuse_buffers=False)
    grid = {"width": tex.width, "height": tex.height, "periodic": tex.periodic, "texel_size": tex.texel_size,
            "threads": gen.threads}
    report = write_maps(gen.generate(params), grid, tmp_path, formats=("png", "exr"), tiff=True)
    on_disk = json.loads((tmp_path / "report.json").read_text())
    assert on_disk["furrows"] == report["furrows"] > 0
    assert 0 < on_disk["coverage"] <= 1
    assert on_disk["parameters"]["seed"] == 3
    assert {"generate", "furrows", "normal_map", "write"} <= set(on_disk["timings_s"])
    for name in on_disk["files"].values():
        assert (tmp_path / name).is_file()
    maps = WrinkleGenerator(tex).generate(params)
    np.testing.assert_array_equal(read_image(tmp_path / "height.exr"), maps.height)
    np.testing.assert_array_equal(read_image(tmp_path / "height_noise_free.exr"), maps.height0)
    np.testing.assert_array_equal(read_image(tmp_path / "height.png"), quantize16(maps.height))
    np.testing.assert_array_equal(read_image(tmp_path / "height.tif"), maps.height)
    np.testing.assert_array_equal(read_image(tmp_path / "normal.exr"), maps.normal)
    np.testing.assert_array_equal(read_image(tmp_path / "normal_tangent.png"),
                                  quantize16((maps.tangent_normal.astype(np.float64) + 1) / 2))
    with pytest.raises(ValueError, match="jpg"):
        check_formats(("jpg",))
