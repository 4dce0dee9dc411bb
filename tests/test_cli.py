import json
import subprocess
import sys

from skinviz.cli import apply_settings, main
from skinviz.project import load_preset


def run(*args):
    return subprocess.run([sys.executable, "-m", "skinviz", *args], capture_output=True, text=True, timeout=300)


def test_help_lists_the_subcommands():
    r = run("--help")
    assert r.returncode == 0
    for cmd in ("info", "fields", "params", "bench"):
        assert cmd in r.stdout


def test_info_reports_the_mesh_and_fields(capsys):
    assert main(["info", "hand", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["vertices"] == 6517 and info["triangles"] == 12989 and info["edited_vertices"] == 21
    assert info["texel_grid"] == [512, 512] and info["projection"] == "atlas"
    assert 0.7 <= info["field_1_magnitude"]["min"] <= info["field_1_magnitude"]["max"] <= 1.3


def test_fields_picture_has_red_and_green_vectors(tmp_path):
    import OpenImageIO as oiio

    out = tmp_path / "f.png"
    assert main(["fields", "arm", "-o", str(out), "--resolution", "256"]) == 0
    img = oiio.ImageBuf(str(out)).get_pixels(oiio.FLOAT)[..., :3]
    assert max(img.shape[:2]) == 256
    red = (img[..., 0] > 0.7) & (img[..., 1] < 0.3) & (img[..., 2] < 0.3)
    green = (img[..., 1] > 0.5) & (img[..., 0] < 0.3) & (img[..., 2] < 0.3)
    white = img.min(axis=2) > 0.95
    assert red.sum() > 100 and green.sum() > 100 and white.sum() > 1000


def test_set_overrides_and_errors():
    p = apply_settings(load_preset("hand"), ["scale=1.5", "projection.resolution=1024", "interpolation.method=harmonic",
                                             "axis=0,1,0"])
    assert p.furrows.scale == 1.5 and p.projection.resolution == 1024
    assert p.interpolation.method == "harmonic" and p.projection.axis == (0.0, 1.0, 0.0)
    r = run("info", "hand", "--set", "scale=7")
    assert r.returncode == 2 and "FurrowParams.scale = 7 is out of range [0.5, 2.0]" in r.stderr
    r = run("info", "hand", "--set", "bogus=1")
    assert r.returncode == 2 and "no parameter named 'bogus'" in r.stderr
    r = run("fields", "no-such-part", "-o", "x.png")
    assert r.returncode == 2 and "neither a bundled part" in r.stderr
    assert "Traceback" not in r.stderr


def test_bad_mesh_file_is_a_clean_error(tmp_path):
    bad = tmp_path / "bad.obj"
    bad.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n")
    r = run("info", str(bad))
    assert r.returncode == 2 and "indexes past the 3 vertices" in r.stderr and "Traceback" not in r.stderr


def test_render_writes_the_wrinkled_hand_off_screen(tmp_path):
    import OpenImageIO as oiio

    out = tmp_path / "hand.png"
    r = run("render", "hand", "-o", str(out), "--size", "320x240", "--resolution", "256")
    assert r.returncode == 0, r.stderr
    img = oiio.ImageBuf(str(out)).get_pixels(oiio.FLOAT)[..., :3]
    assert img.shape == (240, 320, 3)
    skin = (img[..., 0] > img[..., 2] + 0.1) & (img[..., 0] > 0.3)  # skin tones: red over blue
    assert 0.1 < skin.mean() < 0.8
    r = run("render", "hand", "-o", str(out), "--size", "5x5")
    assert r.returncode == 2 and "16 to 8192" in r.stderr


def test_generate_writes_maps_that_read_back_and_a_report(tmp_path):
    import OpenImageIO as oiio

    r = run("generate", "arm", "-o", str(tmp_path), "--resolution", "128", "--seed", "3", "--save-project")
    assert r.returncode == 0, r.stderr
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["furrows"] > 0 and 0 < report["coverage"] <= 1 and report["parameters"]["seed"] == 3
    exr = oiio.ImageBuf(str(tmp_path / "height.exr")).get_pixels(oiio.FLOAT)
    png = oiio.ImageBuf(str(tmp_path / "height.png"))
    assert png.spec().format == oiio.UINT16 and exr.shape[:2] == (png.spec().height, png.spec().width)
    assert max(exr.shape[:2]) == 128 and exr.min() < 1.0 <= exr.max()
    assert (tmp_path / "project.json").exists()
    r = run("generate", "hand", "-o", str(tmp_path), "--resolution", "20000")
    assert r.returncode == 2 and "[64, 8192]" in r.stderr
