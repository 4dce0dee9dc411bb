"""The desktop application with its real widgets (pytest-qt under Xvfb via pytest-xvfb).

pyvistaqt's QtInteractor needs a real X server: these tests do not force QT_QPA_PLATFORM=offscreen.
"""
import os
import time

import numpy as np
import pytest

pytest.importorskip("pytestqt")
pytest.importorskip("pyvistaqt")
if not os.environ.get("DISPLAY"):
    pytest.skip("needs an X server (pytest-xvfb starts Xvfb)", allow_module_level=True)

from skinviz.project import load_project, open_target, save_project  # noqa: E402
from skinviz.session import Session  # noqa: E402

RES = 256


@pytest.fixture
def window(qtbot, tmp_path, monkeypatch):
    from skinviz.widgets.app import MainWindow

    monkeypatch.setenv("SKINVIZ_SETTINGS", str(tmp_path / "settings.ini"))  # never the user's settings

    p = open_target("hand")
    p = p.replace(projection=p.projection.replace(resolution=RES))
    session = Session(p, autosave_dir=tmp_path / "autosave")
    w = MainWindow(session, autosave_ms=0, size=(960, 720))
    monkeypatch.setattr(w, "ask_unsaved", lambda: "discard")
    qtbot.addWidget(w)
    w.show()
    qtbot.waitExposed(w)
    qtbot.waitUntil(lambda: w.view.maps_shape is not None, timeout=20000)
    yield w
    if w.isVisible():
        w.close()


def wait_current(qtbot, w, stage="full", timeout=20000):
    """Until the view shows a result of the session's current project at ``stage``."""
    def ok():
        r = w.view.last_result
        return r is not None and r.stage == stage and r.request.project == w.session.project
    qtbot.waitUntil(ok, timeout=timeout)
    return w.view.last_result


def click_radio(qtbot, button):
    """Click a radio button on its indicator (the centre of a wide one is outside its hit area)."""
    from PySide6.QtCore import QPoint, Qt

    qtbot.mouseClick(button, Qt.MouseButton.LeftButton, pos=QPoint(8, button.height() // 2))


def count_events(session):
    out = []
    session.subscribe(out.append)
    return out


def front_vertex(session):
    """A vertex facing the viewer, frontmost: visible in the initial view."""
    m = session.mesh
    ok = m.N[:, 2] > 0.9
    idx = np.flatnonzero(ok)
    return int(idx[np.argmax(m.V[idx, 2])])


def test_load_a_part_with_read(window, qtbot):
    ev = count_events(window.session)
    window.panel.part.setCurrentText("foot")
    qtbot.mouseClick(window.panel.read_button, pytest.importorskip("PySide6.QtCore").Qt.MouseButton.LeftButton)
    assert window.session.project.part == "foot"
    assert len(ev) == 1 and "mesh" in ev[0]
    r = wait_current(qtbot, window)
    assert r.normal_map is not None and window.view.maps_shape == r.normal_map.shape[:2]
    assert "foot" in window.windowTitle()


def test_switch_display_modes(window, qtbot):
    actors = window.view.actors.actors
    for mode, names in (("edit", ["edit_mesh", "edit_d1", "edit_d2"]), ("height", ["height"]),
                        ("overview", ["overview"]), ("wrinkles", ["wrinkles_blinn"])):
        ev = count_events(window.session)
        click_radio(qtbot, window.panel.mode_buttons[mode])
        assert window.session.mode == mode and len(ev) == 1 and ev[0].sections == {"view"}
        assert all(actors[n].GetVisibility() for n in names)
        visible = {n for n, a in actors.items() if a.GetVisibility()}
        assert visible == set(names) | ({"edit_vertices"} if mode == "edit" else set())
    ev = count_events(window.session)
    click_radio(qtbot, window.panel.lighting_buttons["brdf2"])
    assert window.session.project.shading.lighting == "brdf2" and len(ev) == 1
    assert actors["wrinkles_brdf2"].GetVisibility()


def test_panel_controls_change_the_model_once(window, qtbot):
    s = window.session
    for control, section, name, value in ((window.panel.scale, "furrows", "scale", 1.7),
                                          (window.panel.noise, "furrows", "noise", 0.3),
                                          (window.panel.bump, "furrows", "bump", 0.8),
                                          (window.panel.melanin, "shading", "melanin", 0.6),
                                          (window.panel.shininess, "shading", "shininess", 32.0)):
        ev = count_events(s)
        control.spin.setValue(value)
        assert getattr(getattr(s.project, section), name) == pytest.approx(value)
        assert len(ev) == 1 and section in ev[0]
    ev = count_events(s)
    window.panel.only_edited.setChecked(True)
    assert s.only_edited and len(ev) == 1
    ev = count_events(s)
    window.panel.method.setCurrentIndex(window.panel.method.findData("geodesic_heat"))
    assert s.project.interpolation.method == "geodesic_heat" and len(ev) == 1
    # the slider moves of one control make one undo step
    ev = count_events(s)
    for i in (100, 200, 500):
        window.panel.noise.slider.setValue(i)
    assert len(ev) == 3 and s.project.furrows.noise == pytest.approx(0.5)
    s.undo()
    assert s.project.furrows.noise == pytest.approx(0.3)  # one step back to before the slider moves


def test_pick_a_vertex_and_drag_its_vector(window, qtbot):
    from skinviz.widgets.interaction import world_to_display

    s, view = window.session, window.view
    s.set_mode("edit")
    iren = window.plotter.iren
    v = front_vertex(s)
    x, y, _ = world_to_display(window.plotter.renderer, s.mesh.V[v])  # world -> display
    iren._mouse_left_button_click(int(round(x)), int(round(y)))
    assert s.selected == v
    assert window.panel.weight.isEnabled()
    assert view._sel_actors["d1"].GetVisibility() and view._sel_actors["d2"].GetVisibility()
    assert view._sel_actors["d1"].GetProperty().GetColor() == (1.0, 0.0, 0.0)  # red
    assert view._sel_actors["d2"].GetProperty().GetColor() == (0.0, 1.0, 0.0)  # green

    # drag the tip of d1 to a point of the tangent plane: the new vector ends there
    n = s.mesh.N[v]
    t1, _ = view.tips()
    tx, ty, _ = world_to_display(window.plotter.renderer, t1)
    e = np.cross(n, [0.0, 0.0, 1.0]) if abs(n[2]) < 0.99 else np.array([1.0, 0.0, 0.0])
    e = e - (e @ n) * n
    e /= np.linalg.norm(e)
    target = 1.2 * e  # magnitude 1.2 along e, on the tangent plane
    gx, gy, _ = world_to_display(window.plotter.renderer, s.mesh.V[v] + view.handle_scale * target)
    ev = count_events(s)
    iren._mouse_left_button_press(int(round(tx)), int(round(ty)))
    assert view.style.dragging == 1
    iren._mouse_move(int(round((tx + gx) / 2)), int(round((ty + gy) / 2)))
    iren._mouse_move(int(round(gx)), int(round(gy)))
    iren._mouse_left_button_release()
    c = s.constraint(v)
    assert c is not None
    d1 = np.array(c.d1)
    assert abs(d1 @ n) < 1e-9  # on the tangent plane
    px = view.handle_scale / (window.plotter.renderer.GetActiveCamera().GetParallelScale() * 2 / 660)
    tol = 1.5 / px  # one and a half pixels, in units of the vector
    np.testing.assert_allclose(d1, target, atol=max(tol, 0.02))
    assert all("constraints" in e for e in ev)
    assert s.can_undo
    n_undo = len(s._undo)
    # the preview arrives (the field is re-interpolated in the worker)
    r = wait_current(qtbot, window)
    np.testing.assert_allclose(r.fields.d1[v], c.d1)

    # a drag far away clamps the magnitude to 2
    t1, _ = view.tips()
    tx, ty, _ = world_to_display(window.plotter.renderer, t1)
    iren._mouse_left_button_press(int(round(tx)), int(round(ty)))
    iren._mouse_move(int(round(tx + 400)), int(round(ty)))
    iren._mouse_left_button_release()
    assert np.linalg.norm(s.constraint(v).d1) == pytest.approx(2.0, abs=1e-9)
    assert len(s._undo) == n_undo + 1  # one drag, one undo step

    # undo and redo through the Edit menu
    window.undo_action.trigger()
    np.testing.assert_allclose(s.constraint(v).d1, c.d1)
    window.undo_action.trigger()
    assert s.constraint(v) is None
    window.redo_action.trigger()
    np.testing.assert_allclose(s.constraint(v).d1, c.d1)
    r = wait_current(qtbot, window)
    np.testing.assert_allclose(r.fields.d1[v], c.d1)

    # the weight of the selected vertex
    ev = count_events(s)
    window.panel.weight.spin.setValue(4.0)
    assert s.constraint(v).weight == 4.0 and len(ev) == 1


def test_rotate_and_light_with_the_mouse(window, qtbot):
    s = window.session
    iren = window.plotter.iren
    cam = window.plotter.renderer.GetActiveCamera()
    before = cam.GetPosition()
    w, h = window.plotter.render_window.GetSize()
    iren._mouse_left_button_press(w // 2, h // 2)
    iren._mouse_move(w // 2 + 60, h // 2)
    iren._mouse_left_button_release()
    assert cam.GetPosition() != before  # left drag rotated
    iren._mouse_right_button_press(w // 2, h // 2)
    assert s.light == pytest.approx((0.0, 0.0, 1.0), abs=0.01)
    iren._mouse_move(w // 2 + min(w, h) // 4, h // 2)
    iren._mouse_right_button_release()
    assert s.light[0] == pytest.approx(0.5, abs=0.02) and s.light[2] > 0.8
    assert window.view.actors.light == pytest.approx(s.light)
    assert cam.GetPosition() != before
    qtbot.mouseClick(window.panel.reset_light_button, pytest.importorskip("PySide6.QtCore").Qt.MouseButton.LeftButton)
    assert s.light == (0.0, 0.0, 1.0)
    window.reset_view()
    assert cam.GetViewUp() == pytest.approx((0.0, 1.0, 0.0))


def test_generate_remake_and_results(window, qtbot):
    from PySide6.QtCore import Qt

    s = window.session
    window.panel.live.setChecked(False)
    s.set_vectors(front_vertex(s), [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    s.set_furrows(scale=1.4)
    qtbot.mouseClick(window.panel.generate_button, Qt.MouseButton.LeftButton)
    r = wait_current(qtbot, window)
    assert r.width == RES and not r.remade
    h0 = r.height_map.copy()
    s.set_furrows(noise=0.5)
    qtbot.mouseClick(window.panel.remake_button, Qt.MouseButton.LeftButton)
    r = wait_current(qtbot, window)
    assert r.remade and not np.array_equal(r.height_map, h0)
    tex = window.view.actors.height_texture.GetInput()
    assert tex.GetDimensions()[:2] == (r.width, r.height)


def test_save_reload_and_errors(window, qtbot, tmp_path):
    s = window.session
    s.set_vectors(front_vertex(s), [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    s.set_furrows(bump=0.9)
    path = tmp_path / "proj.json"
    assert window.save_as_path(path)
    assert not s.dirty and "proj.json" in window.windowTitle() and "*" not in window.windowTitle()
    saved = s.project
    assert load_project(path) == saved
    s.initialize()
    s.set_furrows(bump=0.1)
    assert window.open_path(path)  # ask_unsaved -> discard
    assert s.project == saved and not s.dirty
    wait_current(qtbot, window)

    # errors: a dialog, nothing changes
    bad = tmp_path / "corrupt.json"
    bad.write_text('{"format": "skinviz-project", "version": 1, "mesh": {"part": "hand"}, "furrows": {"scale": 9}}')
    assert not window.open_path(bad)
    assert window.error_box is not None and window.error_box.isVisible()
    assert "scale" in window.error_box.text()
    assert s.project == saved
    window.error_box.close()
    mesh = tmp_path / "broken.obj"
    mesh.write_text("v 0 0 0\nf 1 2 3\n")
    assert not window.open_path(mesh)
    assert window.error_box.isVisible() and s.project == saved
    window.error_box.close()


def test_unsaved_changes_prompt_on_quit(window, qtbot, monkeypatch):
    s = window.session
    s.set_furrows(scale=1.9)
    asked = []
    monkeypatch.setattr(window, "ask_unsaved", lambda: asked.append(1) or "cancel")
    window.close()
    assert asked and window.isVisible()  # cancelled
    monkeypatch.setattr(window, "ask_unsaved", lambda: "discard")
    window.close()
    assert not window.isVisible()


def test_autosave_and_recovery(window, qtbot, tmp_path, monkeypatch):
    from skinviz.widgets.app import MainWindow

    s = window.session
    v = front_vertex(s)
    s.set_vectors(v, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    f = window.autosave()
    assert f is not None and f.exists()
    edited = s.project
    # a crash: the next window finds the autosave and offers it
    s2 = Session(open_target("hand").replace(projection=edited.projection), autosave_dir=tmp_path / "autosave")
    w2 = MainWindow(s2, autosave_ms=0, size=(640, 480))
    qtbot.addWidget(w2)
    monkeypatch.setattr(w2, "ask_recover", lambda info: True)
    monkeypatch.setattr(w2, "ask_unsaved", lambda: "discard")
    assert w2.offer_recovery()
    assert s2.project.constraints == edited.constraints and s2.dirty
    w2.close()


def test_screenshot_of_the_window(window, qtbot, tmp_path):
    window.session.set_mode("wrinkles")
    wait_current(qtbot, window)
    out = window.screenshot(tmp_path / "app.png")
    from PySide6.QtGui import QImage

    img = QImage(str(out))
    assert img.width() == window.width() and img.height() == window.height()
    # the 3D view is not black: the hand is drawn
    view = window.plotter.interactor.grab().toImage()
    cx, cy = view.width() // 2, view.height() // 2
    px = [view.pixelColor(cx + dx, cy + dy) for dx in (-40, 0, 40) for dy in (-40, 0, 40)]
    assert max(c.red() + c.green() + c.blue() for c in px) > 60


def test_live_preview_does_not_block_the_gui(window, qtbot):
    """A generate runs in the worker while the GUI thread keeps ticking."""
    s = window.session
    s.set_projection(resolution=1024)
    ticks = []
    from PySide6.QtCore import QTimer

    timer = QTimer()
    timer.timeout.connect(lambda: ticks.append(time.perf_counter()))
    timer.start(5)
    r = wait_current(qtbot, window, timeout=30000)
    timer.stop()
    assert r.width == 1024
    gaps = np.diff(ticks)
    assert len(gaps) > 5
    # generous bound for loaded CI machines; the measured figure is in the report
    assert gaps.max() < 1.0


def test_app_command_line_parser():
    import argparse

    from skinviz.widgets import add_app_parser

    p = argparse.ArgumentParser()
    sub = p.add_subparsers()
    add_app_parser(sub)
    args = p.parse_args(["app", "arm", "--size", "800x600"])
    assert args.target == "arm" and args.size == "800x600" and callable(args.func)
    assert p.parse_args(["app"]).target == "hand"


def test_app_without_a_display_says_what_to_do():
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "QT_QPA_PLATFORM")}
    r = subprocess.run([sys.executable, "-m", "skinviz", "app", "hand"], env=env, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 1 and "no display" in r.stderr and "xvfb-run" in r.stderr
