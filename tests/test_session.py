"""The desktop app's editing model, without Qt: edits, events, undo/redo, files, autosave."""
import json
import sys

import numpy as np
import pytest

from skinviz.geometry.mesh import MeshError
from skinviz.params import ParameterError
from skinviz.project import Project, ProjectError, load_project, open_target
from skinviz.session import Session, find_recovery, list_recoveries


@pytest.fixture
def session(tmp_path):
    p = open_target("hand")
    p = p.replace(projection=p.projection.replace(resolution=256))
    return Session(p, autosave_dir=tmp_path / "autosave")


@pytest.fixture
def events(session):
    out = []
    session.subscribe(out.append)
    return out


def test_importing_the_session_pulls_in_neither_qt_nor_vtk():
    import subprocess

    code = ("import skinviz.session, sys;"
            " print(any(m.split('.')[0] in ('PySide6', 'vtk', 'vtkmodules', 'pyvista') for m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"


def test_set_vectors_projects_clamps_and_emits_once(session, events):
    v = 10
    n = session.mesh.N[v]
    c = session.set_vectors(v, 5.0 * n + np.array([3.0, 0, 0]), [0.0, 0.5, 0.0])
    assert len(events) == 1 and events[0].sections >= {"constraints", "selection", "file"}
    assert session.selected == v and session.dirty
    d1 = np.array(c.d1)
    assert abs(d1 @ n) < 1e-9  # on the tangent plane
    assert np.linalg.norm(d1) <= 2.0 and np.linalg.norm(d1) == pytest.approx(2.0)  # clamped
    assert session.constraint(v) == c
    np.testing.assert_allclose(session.fields().d1[v], c.d1)


def test_weight_range_and_new_constraint(session, events):
    session.select(20)
    assert [e.sections for e in events] == [frozenset({"selection"})]
    session.set_weight(7.5)
    assert session.constraint(20).weight == 7.5
    with pytest.raises(ParameterError):
        session.set_weight(11.0)
    assert len(events) == 2 and session.constraint(20).weight == 7.5


def test_undo_redo_and_groups(session, events):
    p0 = session.project
    session.set_vectors(5, [0, 1, 0], [1, 0, 0])
    p1 = session.project
    for k in range(5):  # one drag: one undo step
        session.set_vector(5, 1, [0.1 * k, 1.0, 0.0], group=("drag", 5, 1))
    session.seal()
    p2 = session.project
    session.set_furrows(scale=1.5)
    assert session.undo() and session.project.furrows == p2.furrows
    assert session.undo() and session.project == p1
    assert session.undo() and session.project == p0
    assert not session.undo()
    assert session.redo() and session.project == p1
    assert events[-1].action == "redo" and "constraints" in events[-1]
    session.set_shading(melanin=0.9)
    assert not session.can_redo  # a new edit clears redo


def test_initialize_and_parameters(session, events):
    session.set_vectors(5, [0, 1, 0], [1, 0, 0])
    session.initialize()
    assert session.project.constraints == ()
    assert events[-1].sections == frozenset({"constraints"})
    session.set_interpolation(method="geodesic_heat")
    assert "interpolation" in events[-1]
    session.set_vectors(7, [0, 1, 0], [1, 0, 0])
    f = session.interpolate()
    assert f.d1.shape == session.mesh.V.shape
    with pytest.raises(ParameterError):
        session.set_furrows(noise=2.0)
    n = len(events)
    session.set_furrows(noise=session.project.furrows.noise)  # no change: no event
    assert len(events) == n


def test_view_state_is_not_an_edit(session, events):
    session.set_mode("edit")
    session.set_only_edited(True)
    session.set_light((0, 1, 1))
    assert [e.sections for e in events] == [frozenset({"view"})] * 3
    assert not session.dirty and not session.can_undo
    assert session.light == pytest.approx((0, 2**-0.5, 2**-0.5))
    with pytest.raises(ParameterError):
        session.set_mode("nope")


def test_save_reload_and_title(session, tmp_path, events):
    session.set_vectors(5, [0, 1, 0], [1, 0, 0])
    assert session.title.endswith("*")
    path = session.save_as(tmp_path / "p.json")
    assert not session.dirty and events[-1].sections == frozenset({"file"})
    assert load_project(path) == session.project
    other = Session(load_project(path), path=path, autosave_dir=tmp_path / "a2")
    assert other.project.constraints == session.project.constraints
    session.set_furrows(bump=0.9)
    session.save()
    assert load_project(path).furrows.bump == 0.9


def test_open_errors_change_nothing(session, tmp_path, events):
    bad = tmp_path / "bad.json"
    bad.write_text("{ not json")
    before = session.project
    with pytest.raises(ProjectError):
        session.open(bad)
    mesh = tmp_path / "broken.ply"
    mesh.write_text("ply\nformat ascii 1.0\nelement vertex 3\nend_header\n1 2\n")
    with pytest.raises((MeshError, ProjectError, ValueError)):
        session.open(mesh)
    assert session.project is before and events == []


def test_open_a_part(session, events):
    session.read_part("arm")
    assert session.project.part == "arm" and session.mesh.n_vertices > 0
    assert "mesh" in events[-1] and len(events) == 1
    assert not session.dirty and not session.can_undo


def test_autosave_and_recover(session, tmp_path):
    assert session.autosave() is None  # clean: nothing to save
    session.set_vectors(5, [0, 1, 0], [1, 0, 0])
    f = session.autosave()
    assert f is not None and f.exists() and f.parent == tmp_path / "autosave"
    assert json.loads(f.read_text())["format"] == "skinviz-autosave"
    # a crash: a new session finds the file
    info = find_recovery(None, tmp_path / "autosave")
    assert info is not None and info.file == f
    assert [r.file for r in list_recoveries(tmp_path / "autosave")] == [f]
    fresh = Session(open_target("hand"), autosave_dir=tmp_path / "autosave")
    fresh.recover(info)
    assert fresh.project.constraints == session.project.constraints and fresh.dirty
    # saving removes the recovery file
    fresh.save_as(tmp_path / "saved.json")
    assert not f.exists() and find_recovery(None, tmp_path / "autosave") is None


def test_stale_autosave_is_ignored(session, tmp_path):
    path = session.save_as(tmp_path / "p.json")
    session.set_furrows(scale=1.3)
    session.autosave()
    assert find_recovery(path, tmp_path / "autosave") is not None
    session.save()  # newer than the autosave and removes it
    assert find_recovery(path, tmp_path / "autosave") is None


def test_solve_fields_is_thread_safe(session):
    import threading

    session.set_vectors(5, [0, 1, 0], [1, 0, 0])
    p = session.project
    out = []
    ts = [threading.Thread(target=lambda: out.append(session.solve_fields(p))) for _ in range(4)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    assert len(out) == 4 and all(np.array_equal(o.d1, out[0].d1) for o in out)


def test_project_of_a_mesh_path(tmp_path):
    import shutil

    from skinviz.geometry.mesh import part_path

    mesh = tmp_path / "m" / "hand.ply"
    mesh.parent.mkdir()
    shutil.copy(part_path("hand"), mesh)
    s = Session(Project(part=None, mesh_path=str(mesh)), autosave_dir=tmp_path / "a")
    out = s.save_as(tmp_path / "proj" / "x.json")
    assert load_project(out).resolved_mesh_path().resolve() == mesh.resolve()
