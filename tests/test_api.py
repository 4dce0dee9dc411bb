"""The Python API (skinviz.open, skinviz.api): each result checked against what the command line
writes for the same target and options (read back from its files), and its errors against
``--set``'s."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import skinviz
from skinviz.cli import main
from skinviz.imageio import read_image
from skinviz.params import ParameterError
from skinviz.project import ProjectError, load_project

RES = ["--resolution", "128"]


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("SKINVIZ_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "atlas-cache"))


@pytest.fixture(scope="module")
def hand():
    return skinviz.open("hand", resolution=128)


def test_import_skinviz_and_its_api_load_neither_qt_nor_vtk():
    code = ("import sys, skinviz; f = skinviz.open; import skinviz.api;"
            " print(f is skinviz.api.open, any(m.split('.')[0] in ('PySide6', 'vtk', 'vtkmodules', 'pyvista')"
            " for m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["True", "False"]


def test_open_takes_the_command_lines_overrides(tmp_path):
    s = skinviz.open("hand", scale=1.2, resolution=128, set={"furrows.seed": 3, "projection.margin": 4})
    out = tmp_path / "p.json"
    assert main(["save", "hand", "--set", "scale=1.2", "--set", "resolution=128", "--set", "furrows.seed=3",
                 "--set", "projection.margin=4", "-o", str(out)]) == 0
    assert s.project == load_project(out)
    assert s.project.furrows.scale == 1.2 and s.project.projection.margin == 4
    # a saved project opens to the same project again
    assert skinviz.open(s.save(tmp_path / "again.json")).project == s.project


@pytest.mark.parametrize("kwargs, cli, words", [
    ({"scale": 99}, "scale=99", "out of range"),
    ({"foo": 1}, "foo=1", "no parameter named 'foo'"),
    ({"method": "surface"}, "method=surface", "ambiguous"),
    ({"set": {"bogus.x": 1}}, "bogus.x=1", "unknown section 'bogus'"),
    ({"set": {"furrows.nope": 1}}, "furrows.nope=1", "no parameter nope"),
])
def test_bad_parameters_raise_what_set_says(kwargs, cli, words, capsys):
    with pytest.raises(ParameterError, match=words) as err:
        skinviz.open("hand", **kwargs)
    assert main(["save", "hand", "--set", cli, "-o", "unused.json"]) == 2
    cli_message = capsys.readouterr().err
    # the same check refused it: the same explanation after the name of the front end
    assert str(err.value).split(": ", 1)[-1] in cli_message, (str(err.value), cli_message)


def test_a_mesh_file_takes_units_and_a_bad_source_is_a_clear_error(tmp_path):
    obj = tmp_path / "tri.obj"
    obj.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0.2\nf 1 2 3\nf 2 4 3\n")
    s = skinviz.open(obj, units="cm")
    assert s.project.mesh.units == "cm"
    assert np.allclose(s.mesh.V.max(axis=0), [10.0, 10.0, 2.0])  # millimetres inside
    with pytest.raises(ParameterError, match="millimetres"):
        skinviz.open("hand", units="cm")
    with pytest.raises(ProjectError, match="neither a bundled part"):
        skinviz.open("no-such-part")


def test_generate_gives_the_maps_skinviz_generate_writes(hand, tmp_path):
    assert main(["generate", "hand", *RES, "--formats", "exr", "-o", str(tmp_path)]) == 0
    maps = hand.generate()
    assert isinstance(maps.height, np.ndarray) and maps.height.dtype == np.float32
    assert maps.shape == maps.height.shape == maps.faceid.shape and maps.normal.shape == (*maps.shape, 3)
    written = read_image(tmp_path / "height.exr")
    assert np.array_equal(maps.height, written.reshape(maps.shape))
    assert hand.maps.height is maps.height  # cached: no second generate
    assert maps.texel_size == pytest.approx(hand.pipeline.texture().texel_size)
    img = maps.image("height")
    assert img.shape == (*maps.shape, 3)


def test_prefiltered_render_is_the_one_skinviz_render_prefilter_writes(tmp_path):
    """``--prefilter`` and ``prefilter=True``: the maps mipmapped (a 1024 map seen over a few hundred
    pixels), which changes the picture, and the same picture from both front ends."""
    s = skinviz.open("hand", resolution=1024)
    out = tmp_path / "cli.png"
    args = ["render", "hand", "--resolution", "1024", "--size", "160x120", "-o", str(out)]
    assert main([*args, "--prefilter"]) == 0
    pre = np.asarray(s.render(size=(160, 120), prefilter=True))
    assert np.array_equal(pre, read_image(out, "uint8"))
    plain = np.asarray(s.render(size=(160, 120)))
    assert np.abs(pre.astype(int) - plain.astype(int)).mean() > 0.2  # measured 0.56


def test_render_is_the_image_skinviz_render_writes(hand, tmp_path):
    out = tmp_path / "cli.png"
    assert main(["render", "hand", *RES, "--size", "320x240", "--view", "30,10", "--zoom", "2", "-o", str(out)]) == 0
    img = hand.render(view=(30, 10), zoom=2, size=(320, 240))
    a = np.asarray(img)
    assert a.shape == (240, 320, 3) and a.dtype == np.uint8
    assert np.array_equal(a, read_image(out, "uint8"))
    # what a notebook shows is that picture, and save() writes it
    (tmp_path / "repr.png").write_bytes(img._repr_png_())
    assert np.array_equal(read_image(tmp_path / "repr.png", "uint8"), a)
    assert np.array_equal(read_image(img.save(tmp_path / "saved.png"), "uint8"), a)
    assert np.asarray(img, dtype=np.float32).dtype == np.float32
    with pytest.raises(ParameterError, match="zoom"):
        hand.render(zoom=0)
    with pytest.raises(ParameterError, match="size"):
        hand.render(size=(4, 4))


def test_export_writes_what_skinviz_export_writes(hand, tmp_path):
    assert main(["export", "hand", *RES, "-o", str(tmp_path / "cli.glb")]) == 0
    files = hand.export(tmp_path / "api.glb")
    assert tmp_path / "api.glb" in files
    cli = sorted(f.name.replace("cli", "api") for f in tmp_path.iterdir() if f.name.startswith("cli"))
    assert sorted(f.name for f in files) == cli  # the same files beside the asset
    api = (tmp_path / "api.glb").read_bytes().replace(b"api_height_m.exr", b"cli_height_m.exr")  # its sidecar
    assert api == (tmp_path / "cli.glb").read_bytes()
    import OpenImageIO as oiio

    a, c = (oiio.ImageBuf(str(tmp_path / f"{n}_height_m.exr")).get_pixels(oiio.FLOAT) for n in ("api", "cli"))
    assert a.size > 0 and np.array_equal(a, c)


def test_set_changes_parameters_in_place_and_reuses_the_stages_before():
    s = skinviz.open("hand", resolution=128)
    first = s.generate()
    tex = s.pipeline.texture()
    s.set(bump=0.9)
    second = s.generate()
    assert s.project.furrows.bump == 0.9 and s.pipeline.texture() is tex
    assert np.array_equal(second.height0, first.height0)  # bump only remakes the normal maps
    assert not np.array_equal(second.normal, first.normal)
    with pytest.raises(ParameterError, match="bump"):
        s.set(bump=-5)
    assert s.project.furrows.bump == 0.9  # a refused change changes nothing


def test_summary_names_the_mesh_units_and_parameters(hand):
    hand.generate()
    text, page = repr(hand), hand._repr_html_()
    n = hand.mesh.n_vertices
    for want in ("hand", f"{n} vertices", "atlas, 128 texels", f"scale {hand.project.furrows.scale:g}"):
        assert want in text and want in page
    assert page.startswith("<b>skinviz.Skin</b>")


def test_plot_shows_the_same_picture_as_render(hand):
    pytest.importorskip("pyvista")
    plotter = hand.plot(show=False, off_screen=True, size=(320, 240), view=(30, 10), zoom=2)
    try:
        shot = plotter.screenshot(return_img=True)[..., :3]
    finally:
        plotter.close()
    assert np.array_equal(shot, np.asarray(hand.render(size=(320, 240), view=(30, 10), zoom=2)))
