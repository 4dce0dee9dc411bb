import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from skinviz.geometry.fields import Constraint
from skinviz.params import FurrowParams, InterpolationParams, ProjectionParams, ShadingParams
from skinviz.project import Project, ProjectError, dumps_project, load_preset, load_project, open_target, save_project


def sample_project():
    return Project(
        part="arm",
        projection=ProjectionParams(kind="cylindrical", axis=(0.0, 1.0, 0.0), resolution=1024, margin=3),
        interpolation=InterpolationParams(method="geodesic_heat", power=1.5),
        furrows=FurrowParams(scale=0.8, noise=0.1, bump=0.7, seed=12345),
        shading=ShadingParams(lighting="brdf1", melanin=0.1, blood=0.3, specular=0.25, shininess=64.5),
        constraints=(Constraint(vertex=5, d1=(0.1, 0.2, 1 / 3), d2=(0.7, -0.1, 1e-17), weight=2.5),
                     Constraint(vertex=1000, d1=(0.0, 0.0, 0.0), d2=(1.0, 0.0, 0.0), weight=0.0)),
    )


def test_round_trip_is_exact(tmp_path):
    p = sample_project()
    path = save_project(p, tmp_path / "a.json")
    q = load_project(path)
    assert q == p
    assert q.constraints[0].d1[2] == 1 / 3  # bit-exact floats
    assert dumps_project(q) == path.read_text()  # and the text re-saves identically


def test_mesh_path_relative_to_the_project(tmp_path):
    import shutil

    from skinviz.geometry.mesh import part_path

    (tmp_path / "meshes").mkdir()
    shutil.copy(part_path("arm"), tmp_path / "meshes" / "mine.ply")
    p = Project(part=None, mesh_path="meshes/mine.ply")
    save_project(p, tmp_path / "p.json")
    q = load_project(tmp_path / "p.json")
    assert q.load_mesh().n_vertices == 2595


def test_presets_have_the_thesis_counts_of_edited_vertices():
    # the atlas is the default layout; each preset keeps the thesis's projection axis, so
    # --set projection.kind=planar (hand, foot) or cylindrical (arm) gives the thesis's layout back
    for name, n, axis in (("hand", 21, (0.0, 0.0, 1.0)), ("foot", 29, (0.0, 1.0, 0.0)), ("arm", 9, (0.0, 1.0, 0.0))):
        p = load_preset(name)
        assert len(p.constraints) == n and p.projection.kind == "atlas" and p.part == name
        assert p.projection.axis == axis
        m = p.load_mesh()
        assert max(c.vertex for c in p.constraints) < m.n_vertices
    assert load_preset("foot").projection.axis == (0.0, 1.0, 0.0)


def test_preset_files_are_what_their_generator_writes():
    # `python -m skinviz.presets` remakes data/presets/*.json; the bundled files must be its output
    # (after a change to the meshes, rerun it: the vertex indices follow the mesh)
    from skinviz.presets import make_preset
    from skinviz.project import PRESETS

    for name in PRESETS:
        assert make_preset(name) == load_preset(name), name


@pytest.mark.parametrize("text,match", [
    ('{"format": "skinviz-project", "version": 1, "mesh": {"part": "hand"}', "corrupt project file, not valid JSON"),
    ("", "corrupt"),
    ("[1, 2]", "not a JSON object"),
    ('{"format": "other", "version": 1}', "not a skinviz project"),
    ('{"format": "skinviz-project", "version": 7, "mesh": {"part": "hand"}}', "newer skinviz.*version 7.*Upgrade"),
    ('{"format": "skinviz-project", "version": "1"}', "no valid version"),
    ('{"format": "skinviz-project", "version": 1, "mesh": {"part": "elbow"}}', "unknown body part 'elbow'"),
    ('{"format": "skinviz-project", "version": 1, "mesh": {"part": "hand"}, "furrows": {"scael": 1}}',
     "unknown furrows parameters scael"),
    ('{"format": "skinviz-project", "version": 1, "mesh": {"part": "hand"}, "furrows": {"scale": 9}}',
     r"FurrowParams.scale = 9 is out of range"),
    ('{"format": "skinviz-project", "version": 1, "mesh": {"part": "hand"}, "constraints": [{"vertex": 1}]}',
     "constraint 0 must have"),
    ('{"format": "skinviz-project", "version": 1, "mesh": {"part": "hand"}, "extra": 1}', "unknown sections extra"),
])
def test_bad_project_files_say_what_is_wrong(tmp_path, text, match):
    p = tmp_path / "bad.json"
    p.write_text(text)
    with pytest.raises(ProjectError, match=match):
        load_project(p)


def test_missing_file_and_targets(tmp_path):
    with pytest.raises(ProjectError, match="no such project file"):
        load_project(tmp_path / "nope.json")
    assert open_target("hand").constraints  # the preset
    assert open_target("leg").constraints == ()
    with pytest.raises(ProjectError, match="neither a bundled part"):
        open_target("elbow")


def test_save_keeps_the_file_mode_and_leaves_no_temporaries(tmp_path):
    path = tmp_path / "p.json"
    save_project(sample_project(), path)
    os.chmod(path, 0o640)
    save_project(sample_project().replace(part="hand", projection=ProjectionParams()), path)
    assert (os.stat(path).st_mode & 0o777) == 0o640
    assert sorted(x.name for x in tmp_path.iterdir()) == ["p.json"]


def test_a_process_killed_while_saving_never_corrupts_the_previous_file(tmp_path):
    """A child saves big projects in a loop; we SIGKILL it at random moments and check the file."""
    path = tmp_path / "p.json"
    script = textwrap.dedent(f"""
        import sys
        from skinviz.geometry.fields import Constraint
        from skinviz.project import Project, save_project
        i = 0
        while True:
            cons = tuple(Constraint(vertex=v, d1=(0.5, 0.0, i % 7 / 10), d2=(0.0, 0.5, 0.0)) for v in range(3000))
            save_project(Project(part="hand", constraints=cons), {str(path)!r})
            i += 1
            print(i, flush=True)
    """)
    kills = 0
    rng = __import__("random").Random(7)
    for _ in range(6):
        proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
        proc.stdout.readline()  # at least one complete save
        time.sleep(rng.uniform(0.0, 0.3))
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        proc.stdout.close()
        kills += 1
        p = load_project(path)  # never torn: always a complete, valid document
        assert len(p.constraints) == 3000
        json.loads(path.read_text())
    assert kills == 6
    # temporaries of killed saves are cleaned up by a later save once they are old
    stale = tmp_path / ".p.json.dead.tmp"
    stale.write_text("half a document")
    os.utime(stale, (time.time() - 3600, time.time() - 3600))
    fresh = tmp_path / ".p.json.busy.tmp"
    fresh.write_text("another process is writing this one")
    save_project(load_project(path), path)
    assert not stale.exists() and fresh.exists()


# --- bad inputs: each test is a bug that was fixed -----------------------------------

def _doc(**sections):
    return json.dumps({"format": "skinviz-project", "version": 1, "mesh": {"part": "hand"}, **sections})


@pytest.mark.parametrize("sections,match", [
    ({"mesh": {"path": 5}}, r"mesh.path must be a non-empty string \(a file name\), got 5"),
    ({"mesh": {"path": ""}}, r"mesh.path must be a non-empty string"),
    ({"mesh": {"part": None}}, r"mesh.part must be a non-empty string \(a part name\), got None"),
    ({"projection": {"axis": 5}}, r"projection.axis must be a list of 3 numbers, got 5"),
    ({"projection": {"resolution": "512"}}, r"projection.resolution must be a number, got '512'"),
    ({"interpolation": {"method": ["harmonic"]}}, r"interpolation.method must be a string"),
    ({"constraints": [{"vertex": 1, "d1": "up", "d2": [0, 1, 0]}]}, r"constraint 0: 'd1' must be a list"),
])
def test_wrong_types_name_the_field(tmp_path, sections, match):
    p = tmp_path / "p.json"
    p.write_text(_doc(**sections))
    with pytest.raises(ProjectError, match=match):
        load_project(p)


def test_deep_nesting_huge_files_and_dev_zero_are_refused(tmp_path, monkeypatch):
    import skinviz.project

    p = tmp_path / "deep.json"
    p.write_text("[" * 200_000 + "]" * 200_000)
    with pytest.raises(ProjectError, match="nested too deeply"):
        load_project(p)
    monkeypatch.setattr(skinviz.project, "MAX_PROJECT_BYTES", 1000)
    big = tmp_path / "big.json"
    big.write_text(_doc(constraints=[]) + " " * 2000)
    with pytest.raises(ProjectError, match=r"big.json: 0.0 MiB, larger than the 0.000953674 MiB a project file"):
        load_project(big)
    os.symlink("/dev/zero", tmp_path / "zero.json")  # no size known: read no more than the limit
    with pytest.raises(ProjectError, match=r"zero.json: larger than the .* MiB a project file may have") as info:
        load_project(tmp_path / "zero.json")
    assert str(info.value).strip()


def test_a_pipe_is_still_read_as_a_project(tmp_path):
    import threading

    fifo = tmp_path / "p"
    os.mkfifo(fifo)
    writer = threading.Thread(target=lambda: fifo.write_text(_doc()))
    writer.start()
    assert open_target(fifo).part == "hand"  # as from a shell's <(...)
    writer.join()


def test_unknown_suffix_is_not_parsed_as_a_project(tmp_path):
    m = tmp_path / "m.xyz"
    m.write_text("1 2 3\n")
    with pytest.raises(ProjectError, match=r"unsupported file type '.xyz': give a project file \(.json\) or a mesh"):
        open_target(m)
    q = tmp_path / "q.project"
    q.write_text(_doc())
    assert open_target(q).part == "hand"  # a project under another name still opens


def test_saving_onto_a_symlink_writes_its_target_and_keeps_the_link(tmp_path):
    real, links = tmp_path / "real", tmp_path / "links"
    real.mkdir()
    links.mkdir()
    save_project(sample_project(), real / "p.json")
    os.chmod(real / "p.json", 0o640)
    os.symlink(real / "p.json", links / "p.json")
    save_project(sample_project().replace(part="hand", projection=ProjectionParams()), links / "p.json")
    assert (links / "p.json").is_symlink() and os.readlink(links / "p.json") == str(real / "p.json")
    assert load_project(real / "p.json").part == "hand" and (os.stat(real / "p.json").st_mode & 0o777) == 0o640
    assert sorted(x.name for x in links.iterdir()) == ["p.json"]  # the temporary was made beside the target
    assert sorted(x.name for x in real.iterdir()) == ["p.json"]


def test_saving_onto_a_folder_or_a_project_that_would_not_open_writes_nothing(tmp_path):
    with pytest.raises(ProjectError, match=r"cannot save a project onto a folder; give a file name"):
        save_project(sample_project(), tmp_path)
    out = tmp_path / "p.json"
    with pytest.raises(ProjectError, match=r"mesh cannot be loaded: .*no-such.ply: no such mesh file"):
        save_project(Project(part=None, mesh_path=str(tmp_path / "no-such.ply")), out)
    far = Project(part="arm", constraints=(Constraint(vertex=2595, d1=(1.0, 0, 0), d2=(0, 1.0, 0)),))
    with pytest.raises(ProjectError, match=r"Constraint.vertex = 2595 is past the mesh's 2595 vertices"):
        save_project(far, out)
    assert list(tmp_path.iterdir()) == []
    save_project(far, out, check=False)  # the caller's choice
    assert out.exists()


def test_saving_into_another_folder_keeps_the_relative_mesh_reachable(tmp_path):
    import shutil

    from skinviz.geometry.mesh import part_path

    (tmp_path / "a" / "meshes").mkdir(parents=True)
    shutil.copy(part_path("arm"), tmp_path / "a" / "meshes" / "mine.ply")
    save_project(Project(part=None, mesh_path="meshes/mine.ply"), tmp_path / "a" / "p.json")
    p = load_project(tmp_path / "a" / "p.json")
    save_project(p, tmp_path / "b" / "q.json")
    q = load_project(tmp_path / "b" / "q.json")
    assert q.mesh_path == os.path.join("..", "a", "meshes", "mine.ply")
    assert q.load_mesh().n_vertices == 2595
    save_project(q, tmp_path / "b" / "q.json")  # same folder: unchanged
    assert load_project(tmp_path / "b" / "q.json").mesh_path == q.mesh_path
