"""The surface method wired in: the default furrow method of the pipeline, mesh units,
bump in true slopes, the same furrows at every resolution, and the thesis method kept beside it."""
from __future__ import annotations

import dataclasses
import subprocess
import sys
import warnings

import numpy as np
import pytest

from skinviz.geometry.mesh import MeshWarning, check_mesh_size, load_mesh, load_part
from skinviz.params import FurrowParams, InterpolationParams, MeshParams, ParameterError
from skinviz.pipeline import Pipeline
from skinviz.project import Project, ProjectError, load_preset, load_project, save_project
from skinviz.wrinkles.furrows import prepare_mesh, rasterize_furrows
from skinviz.wrinkles.surface import PATTERN_SPACING, SurfaceFurrowParams
from skinviz.wrinkles.surface_maps import SurfaceGenerator, field_subset

RECORDS = ("field", "start", "ends", "seed_point", "face", "bary", "pos", "width", "depth")


def with_res(p: Project, n: int) -> Project:
    """``p`` at ``n`` texels, its margin scaled with it (so the grids of 512, 1024, ... nest)."""
    return dataclasses.replace(p, projection=p.projection.replace(resolution=n, margin=max(1, n // 128)))


def with_furrows(p: Project, **kw) -> Project:
    return dataclasses.replace(p, furrows=p.furrows.replace(**kw))


def write_obj(path, V, F) -> None:
    with open(path, "w") as f:
        f.writelines("v %.17g %.17g %.17g\n" % tuple(v) for v in V)
        f.writelines("f %d %d %d\n" % tuple(t) for t in F + 1)


def test_surface_is_the_default_method_and_thesis_stays_bit_identical():
    assert FurrowParams().method == "surface"
    hand = load_preset("hand")
    assert hand.furrows.method == "surface"
    pipe = Pipeline(hand)
    assert isinstance(pipe.generator(), SurfaceGenerator)
    assert pipe.maps().stats["method"] == "surface"
    thesis = with_furrows(hand, method="thesis")
    pipe.update(thesis)
    h = pipe.maps().height0.copy()
    ref = rasterize_furrows(prepare_mesh(Pipeline(thesis).texture()), thesis.furrows).height0
    assert np.array_equal(h, ref)


def test_the_trace_is_the_same_at_every_resolution_and_is_reused():
    hand = load_preset("hand")
    pipe = Pipeline(hand)
    pipe.maps()
    gen = pipe.generator()
    fur512 = gen.trace(hand.furrows)
    pipe.update(with_res(hand, 1024))
    m1024 = pipe.maps()
    assert m1024.height.shape == (1024, 1024)
    assert pipe.generator() is gen and gen.trace(hand.furrows) is fur512   # not traced again
    fresh = Pipeline(with_res(hand, 2048)).generator().trace(hand.furrows)
    assert all(np.array_equal(getattr(fur512, k), getattr(fresh, k)) for k in RECORDS)


def test_a_4096_map_downsampled_matches_the_1024_map():
    hand = load_preset("hand")
    pipe = Pipeline(with_res(hand, 1024))
    h1 = pipe.maps().height0.copy()
    pipe.update(with_res(hand, 4096))
    h4 = pipe.maps().height0
    down = h4.reshape(1024, 4, 1024, 4).mean(axis=(1, 3))
    inside = pipe.generator().layout().face.reshape(1024, 4, 1024, 4).min(axis=(1, 3)) >= 0
    r = np.corrcoef(down[inside], h1[inside])[0, 1]
    assert r >= 0.95, r


def test_bump_is_a_true_slope_the_same_at_every_resolution():
    """The normal maps' tilt (mean |n - n_bump0| inside the mesh) converges with the resolution
    (1024 against 2048) instead of following the texel size: k_bump multiplies slopes in mm."""
    hand = load_preset("hand")

    def tilt(p, n, depth=None, relief=200.0):
        if depth is not None:
            p = with_furrows(p, units="mm", depth_um=depth, relief_um=relief, spacing_mm=1.4)
        pipe = Pipeline(with_res(p, n), reuse_buffers=False)
        maps = pipe.maps()
        inside = maps.faceid >= 0
        pipe.update(with_res(with_furrows(pipe.project, bump=0.0), n))
        n0 = pipe.maps().normal
        return float(np.mean(np.linalg.norm(maps.normal[inside] - n0[inside], axis=1)))

    s1024, s2048 = tilt(hand, 1024), tilt(hand, 2048)
    assert 0.8 < s2048 / s1024 < 1.25, (s1024, s2048)
    # in units='mm' the depth in micrometres sets the slopes (twice as deep, about twice the tilt);
    # relief_um only scales the stored height
    r1, r2 = tilt(hand, 1024, depth=20.0), tilt(hand, 1024, depth=40.0)
    assert 1.6 < r2 / r1 < 2.05, (r1, r2)
    assert tilt(hand, 1024, depth=20.0, relief=400.0) == pytest.approx(r1, rel=0.02)


def test_metrics_inputs_from_the_surface_method():
    hand = load_preset("hand")
    pipe = Pipeline(hand)
    maps = pipe.maps(keep_fields=True, record_segments=200_000)
    res = maps.furrows
    H, W = maps.height.shape
    for k in (0, 1):
        f = res.fields[k]
        assert f.shape == (H, W) and f.min() < 1.0
        assert np.all(maps.height0 <= f + 1e-6)          # the height is the minimum over the fields
        seg = res.segments[k]
        assert seg.shape[1] == 6 and seg.shape[0] > 100
        assert np.all((seg[:, [0, 2]] >= -1) & (seg[:, [0, 2]] <= W + 1))
        assert np.all((seg[:, [1, 3]] >= -1) & (seg[:, [1, 3]] <= H + 1))
        assert set(np.unique(seg[:, 5])) <= {0.0, 1.0, 2.0, 3.0}
        assert (seg[:, 4] > 0).any() and (seg[:, 4] < 0).any()
    sub = field_subset(pipe.generator().trace(hand.furrows), 1)
    assert np.all(sub.field == 1) and sub.start[-1] == sub.pos.shape[0]


def test_cli_generate_and_metrics_with_the_surface_method(tmp_path):
    out = tmp_path / "g"
    r = subprocess.run([sys.executable, "-m", "skinviz", "generate", "hand", "-o", str(out), "--resolution", "256"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    import json

    rep = json.loads((out / "report.json").read_text())
    assert rep["parameters"]["method"] == "surface" and rep["furrows"] > 100
    r = subprocess.run([sys.executable, "-m", "skinviz", "metrics", "hand", "--resolution", "256"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


# -- mesh units -------------------------------------------------------------------------------

def test_a_hand_in_metres_gives_the_same_pattern_once_its_units_are_declared(tmp_path):
    m = load_part("hand")
    path = tmp_path / "hand_m.obj"
    write_obj(path, m.V / 1000.0, m.F)
    with pytest.warns(MeshWarning, match=r"--units m\b.*185 mm long"):
        load_mesh(path)
    p = Project(part=None, mesh_path=str(path), mesh=MeshParams(units="m"))
    with warnings.catch_warnings():
        warnings.simplefilter("error", MeshWarning)
        mm = p.load_mesh()
    assert np.allclose(mm.V, m.V, rtol=0, atol=1e-9)
    base = Project(part="hand")
    h_mm = Pipeline(base).maps().height0
    h_m = Pipeline(p).maps().height0
    assert np.mean(h_m == h_mm) > 0.95


def test_implausible_sizes_warn_with_the_units_to_pass():
    m = load_part("hand")
    assert check_mesh_size(m) is None
    from skinviz.geometry.mesh import make_mesh

    tiny = make_mesh(m.V / m.V.max(), m.F, name="unit.obj")
    with pytest.warns(MeshWarning, match="implausible for a body part"):
        msg = check_mesh_size(tiny)
    assert "--units" in msg
    huge = make_mesh(m.V * 100, m.F, name="huge.obj")
    with pytest.warns(MeshWarning, match=r"18503 mm long|1\.85e\+04 mm long"):
        check_mesh_size(huge)


def test_mesh_units_in_project_files_and_settings(tmp_path):
    m = load_part("hand")
    path = tmp_path / "hand_cm.obj"
    write_obj(path, m.V / 10.0, m.F)
    p = Project(part=None, mesh_path=str(path), mesh=MeshParams(units="cm"))
    save_project(p, tmp_path / "p.json")
    q = load_project(tmp_path / "p.json")
    assert q.mesh == MeshParams(units="cm")
    assert np.allclose(q.load_mesh().V, m.V, atol=1e-9)
    u = Project(part=None, mesh_path=str(path), mesh=MeshParams(units="unitless", unit_mm=10.0))
    assert np.allclose(u.load_mesh().V, m.V, atol=1e-9)
    with pytest.raises(ParameterError, match="unit_mm.*applies only to units = 'unitless'"):
        MeshParams(units="m", unit_mm=3.0)
    with pytest.raises(ParameterError, match="units"):
        MeshParams(units="furlong")
    with pytest.raises(ProjectError, match="millimetres"):
        Project(part="hand", mesh=MeshParams(units="m"))
    r = subprocess.run([sys.executable, "-m", "skinviz", "info", str(path), "--units", "cm", "--json"],
                       capture_output=True, text=True)
    assert r.returncode == 0 and "implausible" not in r.stderr, r.stderr
    import json

    info = json.loads(r.stdout)
    assert info["mesh_units"] == "cm"
    assert abs(info["bounding_box"]["max"][1] - float(m.V[:, 1].max())) < 1e-2
    write_obj(tmp_path / "hand_m.obj", m.V / 1000.0, m.F)
    r = subprocess.run([sys.executable, "-m", "skinviz", "info", str(tmp_path / "hand_m.obj")], capture_output=True,
                       text=True)
    assert r.returncode == 0 and "warning" in r.stderr and "--units m " in r.stderr, r.stderr


def test_surface_params_from_the_project():
    sp = SurfaceFurrowParams.from_furrows(FurrowParams())
    ref = SurfaceFurrowParams()
    assert sp.band_mm == pytest.approx(ref.band_mm, rel=1e-3)
    assert sp.length_mm == pytest.approx(ref.length_mm, rel=1e-3)
    # the band's straight-furrow spacing is the pattern's measured spacing over PATTERN_SPACING
    mm = SurfaceFurrowParams.from_furrows(FurrowParams(units="mm", spacing_mm=0.8, scale=1.0))
    assert mm.spacing_mm == pytest.approx(0.8 / PATTERN_SPACING)
    assert SurfaceFurrowParams.from_furrows(FurrowParams(units="mm", spacing_mm=0.8, scale=1.5)).spacing_mm == \
        pytest.approx(1.2 / PATTERN_SPACING)
    w = SurfaceFurrowParams.from_furrows(FurrowParams(units="mm", spacing_mm=1.0, width_mm=0.1))
    assert w.width_mm == pytest.approx(0.1)
    with pytest.raises(ParameterError, match="f_width"):
        SurfaceFurrowParams.from_furrows(FurrowParams(width0=20.0))


def test_an_edit_of_one_field_retraces_that_field_only():
    """After an edit that changes field 1 only, field 2's records are kept (the same objects'
    values) and the joined records equal a fresh trace of both fields."""
    from skinviz.geometry.fields import Constraint

    # inverse distance: its fields are independent (parallel transport keeps a minimum crossing
    # angle, so there an edit of field 1 may turn field 2 where the two meet)
    hand = load_preset("hand")
    hand = dataclasses.replace(hand, interpolation=InterpolationParams(method="inverse_distance"))
    pipe = Pipeline(hand)
    gen = pipe.generator()
    before = gen.trace(hand.furrows)
    c = hand.constraints[0]
    edited = dataclasses.replace(hand, constraints=(Constraint(vertex=c.vertex, d1=tuple(-x for x in c.d1), d2=c.d2,
                                                                weight=c.weight), *hand.constraints[1:]))
    pipe.maps()
    raster2 = gen._rasters[2][2]
    faceid, base = gen.prepared.faceid(), gen.prepared.base_normals()
    loc, frames = gen.prepared.locator(), pipe.texture().frames
    pipe.update(edited)
    gen = pipe.generator()
    per2 = gen._per_field[2][2]
    after = gen.trace(edited.furrows, layout=gen.layout())   # as generate does: field 1 drawn while traced
    assert gen._per_field[2][2] is per2            # field 2 not traced again
    assert gen._rasters[1][0] is gen._per_field[1][2] and gen._rasters[1][1] is gen.layout()
    maps = pipe.maps()
    h0 = maps.height0
    assert gen._rasters[2][2] is raster2           # nor drawn again
    # the texel precompute (locator, face ids, unperturbed normals) and the atlas's frames are kept
    assert gen.prepared.faceid() is faceid and gen.prepared.base_normals() is base
    assert gen.prepared.locator() is loc and pipe.texture().frames is frames
    fresh_maps = Pipeline(edited).maps()
    assert all(np.array_equal(getattr(maps, k), getattr(fresh_maps, k)) for k in ("height", "normal", "faceid"))
    # the edit's counts (from each field's records, not joined) are a fresh generate's
    assert maps.stats["fields"]["1"]["furrows"] > 0 and maps.stats["fields"]["2"]["segments"] > 0
    assert all(maps.stats[k] == fresh_maps.stats[k] for k in ("fields", "furrows", "segments", "coverage"))
    assert np.array_equal(pipe.texture().d1, Pipeline(edited).texture().d1)
    from skinviz.wrinkles.surface import rasterize_surface_furrows

    assert np.array_equal(h0, rasterize_surface_furrows(after, gen.layout()))   # = the joint raster
    fresh = Pipeline(edited).generator().trace(edited.furrows)
    assert all(np.array_equal(getattr(after, k), getattr(fresh, k)) for k in RECORDS)
    assert not np.array_equal(after.pos, before.pos)


def test_info_states_the_furrow_sizes_in_mm():
    import json

    r = subprocess.run([sys.executable, "-m", "skinviz", "info", "forearm-adult", "--json"], capture_output=True,
                       text=True)
    assert r.returncode == 0, r.stderr
    fur = json.loads(r.stdout)["furrows"]
    from skinviz.presets import SPACING_ADULT

    assert fur["method"] == "surface" and fur["spacing_mm"] == pytest.approx(SPACING_ADULT)
    r = subprocess.run([sys.executable, "-m", "skinviz", "info", "hand", "--json", "--set", "scale=2",
                        "--set", "furrows.method=thesis"], capture_output=True, text=True)
    a = json.loads(r.stdout)
    r = subprocess.run([sys.executable, "-m", "skinviz", "info", "hand", "--json", "--set", "scale=1",
                        "--set", "furrows.method=thesis"], capture_output=True, text=True)
    b = json.loads(r.stdout)
    assert a["furrows"]["exclusion_width_mm"] == pytest.approx(2 * b["furrows"]["exclusion_width_mm"], rel=1e-3)



def test_the_peak_memory_row_measures_a_first_generate_in_a_fresh_process():
    """`skinviz bench`'s memory row (the target "peak memory at most 3x the outputs", at 4096 there)
    runs a real first generate in a fresh process; at 256 its outputs are 2 MiB."""
    from skinviz.bench.surface import peak_row

    row = peak_row(256)
    assert "3x the 2 MiB of outputs" in row.task and row.target_ms == pytest.approx(6.0)
    assert 2.0 < row.ours_ms < 2000.0   # the generate's own buffers at least; nothing absurd
