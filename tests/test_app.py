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

from skinviz.project import load_project, open_target  # noqa: E402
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
                                          (window.panel.shininess, "shading", "shininess", 32.0),
                                          (window.panel.reach, "interpolation", "reach_mm", 25.0),
                                          (window.panel.min_crossing, "interpolation", "min_crossing_deg", 45.0)):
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
    assert not window.panel.reach.isEnabled() and not window.panel.min_crossing.isEnabled()  # transport's only
    window.panel.method.setCurrentIndex(window.panel.method.findData("transport"))
    assert window.panel.reach.isEnabled() and window.panel.reach.value() == pytest.approx(25.0)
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


def test_a_drag_step_is_drawn_before_its_preview_is_computed(window, qtbot, monkeypatch):
    """With the worker idle, a step of a drag draws the moved glyph first and then asks for the
    preview, so that llvmpipe's threads do not share the two cores with the preview's (the step took
    139-150 ms, now 123-133); while the worker is busy (a continuous drag) the frame waits for the
    event loop as before, so that the moves are not held up by drawing."""
    from skinviz.widgets.interaction import world_to_display

    s, view = window.session, window.view
    s.set_mode("edit")
    iren = window.plotter.iren
    v = front_vertex(s)
    x, y, _ = world_to_display(window.plotter.renderer, s.mesh.V[v])
    iren._mouse_left_button_click(int(round(x)), int(round(y)))
    qtbot.waitUntil(lambda: not window.worker.busy and not view._render_pending, timeout=20000)
    order: list[str] = []
    real_render, real_submit = window.plotter.render, window.worker.submit

    def render(*a, **k):
        order.append("render")
        return real_render(*a, **k)

    def submit(*a, **k):
        order.append("submit")
        return real_submit(*a, **k)
    monkeypatch.setattr(window.plotter, "render", render)
    monkeypatch.setattr(window.worker, "submit", submit)
    t1, _ = view.tips()
    tx, ty, _ = world_to_display(window.plotter.renderer, t1)
    iren._mouse_left_button_press(int(round(tx)), int(round(ty)))
    iren._mouse_move(int(round(tx + 12)), int(round(ty)))
    assert order == ["render", "submit"]
    busy = window.worker.busy  # the preview just asked for is being computed
    iren._mouse_move(int(round(tx + 24)), int(round(ty)))
    assert busy and order == ["render", "submit", "submit"]   # no frame drawn in between
    qtbot.waitUntil(lambda: order.count("render") >= 2, timeout=5000)  # drawn on the next pass
    iren._mouse_left_button_release()
    wait_current(qtbot, window)


@pytest.mark.serial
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


# --- editing at the default zoom, feedback, files, layout, consistency ----------------


def activate(qtbot, window):
    """Window shortcuts need the active window (Xvfb has no window manager to give it)."""
    window.activateWindow()
    window.raise_()
    qtbot.waitUntil(window.isActiveWindow, timeout=5000)


def select_front(window):
    from skinviz.widgets.interaction import world_to_display

    s = window.session
    s.set_mode("edit")
    v = front_vertex(s)
    x, y, _ = world_to_display(window.plotter.renderer, s.mesh.V[v])
    window.plotter.iren._mouse_left_button_click(int(round(x)), int(round(y)))
    assert s.selected == v
    return v


def test_grab_a_handle_at_the_default_zoom(window, qtbot):
    """At the initial camera the tips stand HANDLE_PX pixels off the vertex, in colour, and a press
    a few pixels off a tip grabs it."""
    from skinviz.widgets.interaction import TIP_RADIUS_PX, world_to_display
    from skinviz.widgets.view import HANDLE_PX, TIP_COLORS

    s, view = window.session, window.view
    v = select_front(window)
    ren = window.plotter.renderer
    px, py, _ = world_to_display(ren, s.mesh.V[v])
    t1, t2 = view.tips()
    (x1, y1, _), (x2, y2, _) = world_to_display(ren, t1), world_to_display(ren, t2)
    assert np.hypot(x2 - px, y2 - py) > 20  # both handles are long enough to grab
    m1 = np.linalg.norm(view.selected_vectors()[0])
    # the glyphs alone would be a few pixels long here; the handle is HANDLE_PX per unit
    assert np.hypot(x1 - px, y1 - py) >= 0.9 * HANDLE_PX * m1 > 20
    # the tip is drawn in its colour (not white on the white mesh)
    view.render_now()
    img = window.plotter.screenshot(return_img=True)
    h = img.shape[0]
    patch = img[h - 1 - int(round(y1)) - 2: h - int(round(y1)) + 2, int(round(x1)) - 2: int(round(x1)) + 3, :3]
    want = 255 * np.array(TIP_COLORS[0])
    assert np.min(np.abs(patch.reshape(-1, 3).astype(float) - want).sum(axis=1)) < 90
    # grab 5 pixels off the tip (within TIP_RADIUS_PX) and drag it 30 pixels sideways
    assert TIP_RADIUS_PX > 5
    before = np.array(view.selected_vectors()[0])
    iren = window.plotter.iren
    iren._mouse_left_button_press(int(round(x1 + 4)), int(round(y1 + 3)))
    assert view.style.dragging == 1
    iren._mouse_move(int(round(x1 + 30)), int(round(y1)))
    iren._mouse_left_button_release()
    after = np.array(s.constraint(v).d1)
    assert np.linalg.norm(after - before) > 0.2
    x1b, y1b, _ = world_to_display(ren, view.tips()[0])
    assert abs(x1b - (x1 + 30)) < 2.0  # the tip followed the mouse
    assert window.undo_action.text() == f"&Undo move vector at vertex {v}"


def test_wheel_zooms_to_the_cursor(window, qtbot):
    from skinviz.widgets.interaction import display_ray

    ren = window.plotter.renderer
    cam = ren.GetActiveCamera()
    w, h = window.plotter.render_window.GetSize()
    x, y = w // 4, h // 3
    before = display_ray(ren, x, y)[0][:2]
    scale = cam.GetParallelScale()
    iren = window.plotter.iren.interactor
    iren.SetEventInformation(x, y)
    iren.MouseWheelForwardEvent()
    assert cam.GetParallelScale() < scale
    np.testing.assert_allclose(display_ray(ren, x, y)[0][:2], before, atol=1e-6 * scale)


def test_the_selected_handles_follow_undo_and_redo(window, qtbot):
    """After an Undo (or Redo) of the selected vertex's edit, its large handles show the vectors
    of the fields that the new result brings, not the removed edit."""
    from PySide6.QtCore import Qt

    s, view = window.session, window.view
    v = select_front(window)
    wait_current(qtbot, window)
    widget = window.plotter.interactor
    n_undo = len(s._undo)
    for _ in range(6):  # 30 degrees: far from the interpolated vector
        qtbot.keyClick(widget, Qt.Key.Key_Left)
    view._end_nudge()
    wait_current(qtbot, window)
    steps = len(s._undo) - n_undo  # one, or more when the machine is slow between the keys

    def drawn():
        return np.array(view._sel_pd["tip1"].GetPoints().GetPoint(0))

    def check():
        wait_current(qtbot, window)
        assert view.fields is view.last_result.fields
        np.testing.assert_allclose(drawn(), view.tips()[0], atol=1e-9)

    edited_tip = drawn()
    for _ in range(steps):
        s.undo()
    check()
    assert s.constraint(v) is None
    assert np.linalg.norm(drawn() - edited_tip) > 1e-3 * view.handle_scale  # the removed edit is gone
    for _ in range(steps):
        s.redo()
    check()
    np.testing.assert_allclose(drawn(), edited_tip, atol=1e-9)


def test_keyboard_nudge_and_undo(window, qtbot):
    from PySide6.QtCore import QEvent, Qt
    from PySide6.QtGui import QKeyEvent
    from PySide6.QtWidgets import QApplication

    from skinviz.widgets.view import NUDGE_DEG, NUDGE_MAG

    s, view = window.session, window.view
    v = select_front(window)
    widget = window.plotter.interactor
    d0 = np.array(view.selected_vectors()[0])
    n_undo = len(s._undo)
    # one held key: a press, three auto-repeats, a release: one undo step
    for auto in (False, True, True, True):
        QApplication.sendEvent(widget, QKeyEvent(QEvent.Type.KeyPress, Qt.Key.Key_Left, Qt.KeyboardModifier.NoModifier,
                                                 "", auto))
    QApplication.sendEvent(widget, QKeyEvent(QEvent.Type.KeyRelease, Qt.Key.Key_Left, Qt.KeyboardModifier.NoModifier))
    d1 = np.array(s.constraint(v).d1)
    cosang = d0 @ d1 / (np.linalg.norm(d0) * np.linalg.norm(d1))
    assert np.degrees(np.arccos(np.clip(cosang, -1, 1))) == pytest.approx(4 * NUDGE_DEG, abs=0.5)
    assert np.linalg.norm(d1) == pytest.approx(np.linalg.norm(d0), rel=1e-3)
    assert len(s._undo) == n_undo + 1
    assert s.undo_name == f"rotate vector d1 at vertex {v}"
    # d2 magnitude with +; clamped to 2
    qtbot.keyClick(widget, Qt.Key.Key_Down)
    m2 = np.linalg.norm(view.selected_vectors()[1])
    qtbot.keyClick(widget, Qt.Key.Key_Plus)
    assert np.linalg.norm(s.constraint(v).d2) == pytest.approx(min(2.0, m2 + NUDGE_MAG), abs=1e-6)
    for _ in range(50):
        qtbot.keyClick(widget, Qt.Key.Key_Plus)
    assert np.linalg.norm(s.constraint(v).d2) <= 2.0
    # VTK's own keys do nothing (w would switch to wireframe)
    qtbot.keyClick(widget, Qt.Key.Key_W)
    assert view.actors.actors["edit_mesh"].GetProperty().GetRepresentation() == 2  # surface
    # Delete removes the selected vertex's edit, as one undo step that Undo brings back
    edited = s.constraint(v)
    qtbot.keyClick(widget, Qt.Key.Key_Delete)
    assert s.constraint(v) is None and s.undo_name == f"remove the edit at vertex {v}"
    qtbot.keyClick(widget, Qt.Key.Key_Delete)  # nothing left to remove: no new undo step
    assert s.undo_name == f"remove the edit at vertex {v}"
    s.undo()
    assert s.constraint(v) == edited
    # undo back to before the nudges
    while len(s._undo) > n_undo:
        s.undo()
    assert s.constraint(v) is None
    np.testing.assert_allclose(view.selected_vectors()[0], d0)


def test_long_job_shows_progress_and_cancels(window, qtbot):
    from PySide6.QtCore import Qt
    from PySide6.QtWidgets import QApplication

    s = window.session
    wait_current(qtbot, window)
    before = window.view.last_result
    window.panel.live.setChecked(False)
    s.set_projection(resolution=2048)
    s.set_furrows(seed=7)
    window.generate()
    qtbot.waitUntil(lambda: window.progress_bar.isVisible(), timeout=5000)
    assert window.cancel_button.isVisible() and window.progress_label.text()
    assert QApplication.overrideCursor() is not None
    assert QApplication.overrideCursor().shape() == Qt.CursorShape.BusyCursor
    qtbot.waitUntil(lambda: "full" in window.progress_label.text(), timeout=20000)
    qtbot.mouseClick(window.cancel_button, Qt.MouseButton.LeftButton)
    assert not window.progress_bar.isVisible() and QApplication.overrideCursor() is None
    assert window.statusBar().currentMessage().startswith("Cancelled")
    assert window.worker.wait_idle(120)
    qtbot.wait(200)
    r = window.view.last_result
    assert r is before or r.stage != "full" or r.request.project != s.project  # no full result of the cancelled job
    # the message stays (no timeout)
    qtbot.wait(300)
    assert window.statusBar().currentMessage().startswith("Cancelled")


@pytest.mark.serial
def test_cancel_stops_a_running_generate_at_once(window, qtbot):
    import time

    s = window.session
    wait_current(qtbot, window)
    window.panel.live.setChecked(False)
    s.set_projection(resolution=4096, kind="planar")   # the thesis's layout and rasterizer, whose C loop
    s.set_furrows(method="thesis", seed=9, scale=2.0, min_width=16.0, density1=0.0)  # legal but slow: ~3 s at 4096
    window.generate()
    qtbot.waitUntil(lambda: "full" in window.progress_label.text() and "wrinkles" in window.progress_label.text(),
                    timeout=30000)
    qtbot.wait(1000)  # past the layout and the mesh precompute (about 0.5 s at 4096), inside the C core's loop
    t0 = time.perf_counter()
    window.cancel()
    assert window.worker.wait_idle(30)
    assert time.perf_counter() - t0 < 0.5  # the C core polled the flag (the generate alone takes ~3 s)


def test_scale_change_is_a_generate_not_a_remake(window, qtbot):
    window.panel.scale.spin.setValue(1.4)
    wait_current(qtbot, window)
    assert window.statusBar().currentMessage().startswith("Generated")
    window.panel.noise.spin.setValue(0.7)
    wait_current(qtbot, window)
    assert window.statusBar().currentMessage().startswith("Remade")


def test_save_as_adds_json_and_ctrl_s_saves(window, qtbot, tmp_path, monkeypatch):
    monkeypatch.setattr(window, "ask_save_path", lambda: str(tmp_path / "name"))
    window.save_as_action.trigger()
    assert (tmp_path / "name.json").exists() and not (tmp_path / "name").exists()
    assert window.windowTitle().startswith("name.json")
    assert load_project(tmp_path / "name.json") == window.session.project

    def no_dialog():
        raise AssertionError("Save asked for a name")

    monkeypatch.setattr(window, "ask_save_path", no_dialog)
    window.session.set_furrows(noise=0.25)
    activate(qtbot, window)
    ctrl = pytest.importorskip("PySide6.QtCore").Qt.KeyboardModifier.ControlModifier
    qtbot.keyClick(window.plotter.interactor, "s", ctrl)
    assert not window.session.dirty
    assert load_project(tmp_path / "name.json").furrows.noise == pytest.approx(0.25)
    assert str((tmp_path / "name.json").resolve()) in window.recent_files()


def test_reopen_restores_the_view(window, qtbot, tmp_path):
    from skinviz.widgets.app import MainWindow
    from skinviz.widgets.interaction import zoom_at

    s = window.session
    window.resize(700, 500)  # within Xvfb's 800 x 600 screen: restoreGeometry keeps windows on screen
    s.set_mode("height")
    s.set_light((0.3, 0.2, 0.9))
    zoom_at(window.plotter.renderer, 100, 120, 2.0)
    cam = window.plotter.renderer.GetActiveCamera()
    state = (cam.GetParallelScale(), cam.GetFocalPoint())
    assert window.save_as_path(tmp_path / "viewed.json")
    window.close()
    s2 = Session(open_target("arm"), autosave_dir=tmp_path / "autosave2")
    w2 = MainWindow(s2, autosave_ms=0)  # the size of the last run
    qtbot.addWidget(w2)
    w2.show()
    qtbot.waitExposed(w2)
    assert w2.recent_menu.actions() and "viewed.json" in w2.recent_menu.actions()[0].text()
    w2.recent_menu.actions()[0].trigger()
    assert w2.session.path == (tmp_path / "viewed.json").resolve()
    assert w2.session.mode == "height" and w2.mode_actions["height"].isChecked()
    np.testing.assert_allclose(w2.session.light, np.array((0.3, 0.2, 0.9)) / np.linalg.norm((0.3, 0.2, 0.9)))
    cam2 = w2.plotter.renderer.GetActiveCamera()
    assert cam2.GetParallelScale() == pytest.approx(state[0])
    np.testing.assert_allclose(cam2.GetFocalPoint(), state[1])
    assert (w2.width(), w2.height()) == (700, 500)  # the window's size remembered
    w2.close()


def test_window_fits_1280x720(window, qtbot):
    from PySide6.QtWidgets import QApplication

    hint = window.minimumSizeHint()
    assert hint.width() <= 1280 and hint.height() <= 720
    window.resize(1280, 720)
    qtbot.waitUntil(lambda: window.width() == 1280, timeout=2000)
    QApplication.processEvents()
    assert window.scroll.verticalScrollBar().maximum() == 0  # every control visible, Quit included
    for tab in range(window.panel.tabs.count()):
        window.panel.tabs.setCurrentIndex(tab)
        QApplication.processEvents()
        assert window.scroll.verticalScrollBar().maximum() == 0


def test_every_panel_control_has_a_tooltip(window):
    from PySide6.QtWidgets import QAbstractButton, QAbstractSlider, QAbstractSpinBox, QComboBox, QScrollBar, QTabBar

    from skinviz.params import FurrowParams, param_range

    controls = [w for cls in (QAbstractButton, QAbstractSlider, QAbstractSpinBox, QComboBox)
                for w in window.panel.findChildren(cls)
                if not isinstance(w.parent(), QTabBar) and not isinstance(w, QScrollBar)]  # Qt's inner parts
    assert len(controls) > 30
    missing = [f"{type(w).__name__} {getattr(w, 'text', lambda: '')()}" for w in controls if not w.toolTip()]
    assert not missing
    lo, hi = param_range(FurrowParams, "scale")
    assert f"{lo:g} to {hi:g}" in window.panel.scale.spin.toolTip() and "k_scale" in window.panel.scale.toolTip()


def test_view_menu_shortcuts_and_help(window, qtbot):
    from PySide6.QtCore import Qt

    activate(qtbot, window)
    for k, mode in enumerate(("overview", "edit", "height", "wrinkles")):
        qtbot.keyClick(window.plotter.interactor, str(k + 1))
        assert window.session.mode == mode
        assert window.mode_actions[mode].shortcut().toString() == str(k + 1)
    box = window.show_help()
    assert "Wheel" in box.text() and "Left / Right" in box.text()
    box.close()
    box = window.show_about()
    assert "skinviz" in box.text()
    box.close()
    window.overlay_action.trigger()
    window.session.set_mode("edit")
    acts = window.view.actors.actors
    assert acts["wrinkles_" + window.session.project.shading.lighting].GetVisibility()
    assert not acts["edit_mesh"].GetVisibility() and window.panel.overlay.isChecked()
    assert Qt  # noqa


def test_body_part_box_initialize_and_resolution(window, qtbot, tmp_path, monkeypatch):
    from PySide6.QtCore import Qt

    from skinviz.widgets.panel import FILE_ENTRY

    p = window.panel
    s = window.session
    # a cancelled Read leaves the box on what is loaded
    s.set_furrows(noise=0.5)
    monkeypatch.setattr(window, "ask_unsaved", lambda: "cancel")
    p.part.setCurrentText("foot")
    qtbot.mouseClick(p.read_button, Qt.MouseButton.LeftButton)
    assert s.project.part == "hand" and p.part.currentText() == "hand"
    monkeypatch.setattr(window, "ask_unsaved", lambda: "discard")
    # a mesh file: "(file)"
    mesh_file = tmp_path / "grid.obj"
    s.mesh.save(mesh_file) if hasattr(s.mesh, "save") else _write_obj(mesh_file, s.mesh)
    assert window.open_path(mesh_file)
    assert p.part.currentText() == FILE_ENTRY
    assert window.read_part("hand") and p.part.currentText() == "hand" and p.part.findText(FILE_ENTRY) < 0
    # Initialize names its undo entry
    wait_current(qtbot, window)
    n = len(s.project.constraints)
    assert n > 0
    qtbot.mouseClick(p.initialize_button, Qt.MouseButton.LeftButton)
    assert s.project.constraints == () and s.undo_name == f"initialize (removes {n} edits)"
    assert window.undo_action.text() == f"&Undo initialize (removes {n} edits)"
    assert "Undo" in window.statusBar().currentMessage()
    window.undo_action.trigger()
    assert len(s.project.constraints) == n
    # the Resolution box shows the real grid
    r = wait_current(qtbot, window)
    assert p.resolution.currentText() == f"{r.width} x {r.height}"


def _write_obj(path, mesh):
    with open(path, "w") as f:
        for v in mesh.V:
            f.write(f"v {v[0]} {v[1]} {v[2]}\n")
        for t in mesh.F:
            f.write(f"f {t[0] + 1} {t[1] + 1} {t[2] + 1}\n")


def test_export_maps(window, qtbot, tmp_path):
    done = []
    window.exportDone.connect(lambda report, msg: done.append((report, msg)))
    window.export_maps(tmp_path / "maps")
    qtbot.waitUntil(lambda: bool(done), timeout=60000)
    report, msg = done[0]
    assert report is not None, msg
    files = {p.name for p in (tmp_path / "maps").iterdir()}
    assert any("height" in f for f in files) and any("normal" in f for f in files)
    assert window.statusBar().currentMessage().startswith("Exported")


@pytest.mark.serial
def test_exact_geodesic_never_blocks_the_gui(window, qtbot):
    """The exact geodesic method's slow solve runs in the window's process pool: while it runs the
    GUI thread's timer keeps ticking and a keyboard nudge (which needs the selected vertex's
    vectors) answers at once."""
    from PySide6.QtCore import Qt, QTimer

    s = window.session
    v = select_front(window)
    wait_current(qtbot, window)
    p = window.panel
    p.method.setCurrentIndex(p.method.findData("geodesic_exact"))
    assert s.project.interpolation.method == "geodesic_exact"
    qtbot.waitUntil(lambda: window.progress_bar.isVisible(), timeout=5000)
    ticks = []
    timer = QTimer()
    timer.timeout.connect(lambda: ticks.append(time.perf_counter()))
    timer.start(5)
    t0 = time.perf_counter()
    qtbot.keyClick(window.plotter.interactor, Qt.Key.Key_Left)
    assert s.constraint(v) is not None and time.perf_counter() - t0 < 0.5
    qtbot.wait(1500)
    timer.stop()
    assert window.worker.busy  # still solving
    gaps = np.diff([t0, *ticks])
    assert gaps.max() < 0.25, gaps.max()  # loose for a loaded CI machine; measure.py reports ~35 ms
    window.cancel()


def test_furrow_method_control_and_the_preview_shows_the_final_furrows(qtbot, window):
    """The panel switches the furrow method; with the surface method the worker's preview and its
    full-resolution pipeline trace the very same furrows (the preview is only a coarser raster)."""
    wait_current(qtbot, window)
    s = window.session
    assert s.project.furrows.method == "surface"
    combo = window.panel.furrow_method
    combo.setCurrentIndex(combo.findData("thesis"))
    assert s.project.furrows.method == "thesis"
    combo.setCurrentIndex(combo.findData("surface"))
    assert s.project.furrows.method == "surface" and combo.toolTip()
    s.set_projection(resolution=1024)   # its preview is at 256
    wait_current(qtbot, window, timeout=60000)
    gens = window.worker._generators
    assert {"preview", "full"} <= set(gens)
    prev, full = gens["preview"].generator(), gens["full"].generator()
    assert prev.tex.width < full.tex.width
    a, b = prev.trace(s.project.furrows), full.trace(s.project.furrows)
    for k in ("field", "start", "face", "bary", "pos", "width", "depth"):
        assert np.array_equal(getattr(a, k), getattr(b, k)), k
    # traced once: the two pipelines share the per-field traces
    assert prev._per_field is full._per_field and prev._per_field[1][2] is full._per_field[1][2]


def test_layout_choice_flat_texture_and_asset_export(qtbot, window, tmp_path):
    """The panel picks the layout; View > Texture, flat shows the last height map as a 2D image in
    the Height field mode's colours; File > Export 3D asset writes a .glb that reads back."""
    from skinviz.render.shading import HEIGHT_DEEP, HEIGHT_SKIN

    wait_current(qtbot, window)
    s = window.session
    combo = window.panel.layout_kind
    assert s.project.projection.kind == "atlas" and combo.currentData() == "atlas" and combo.toolTip()
    combo.setCurrentIndex(combo.findData("planar"))
    assert s.project.projection.kind == "planar"
    combo.setCurrentIndex(combo.findData("atlas"))
    r = wait_current(qtbot, window)
    img = window.flat_texture_image()
    assert img.shape == (r.height, r.width, 3) and img.dtype == np.uint8
    near = lambda c: np.all(np.abs(img.astype(float) / 255 - np.asarray(c)) < 0.05, axis=-1).mean()  # noqa: E731
    assert near(HEIGHT_SKIN) > 0.05 and near(HEIGHT_DEEP) > 0.005      # skin and deep furrows are drawn
    dlg = window.show_flat_texture()
    assert dlg is not None and dlg.isVisible() and "flat" in dlg.windowTitle()
    dlg.close()
    done = []
    window.exportDone.connect(lambda rep, msg: done.append((rep, msg)))
    window.export_asset(tmp_path / "hand.glb")
    qtbot.waitUntil(lambda: bool(done), timeout=60000)
    rep, msg = done[0]
    assert rep is not None and "hand.glb" in msg, msg
    from skinviz.geometry.mesh import load_mesh

    back = load_mesh(tmp_path / "hand.glb")
    assert back.n_faces == s.mesh.n_faces


def test_a_started_preview_is_shown_when_a_newer_request_comes(qtbot):
    """While a vector is dragged, requests come faster than previews are made: a preview that has
    started runs to its end and is sent (the view follows the drag), while the full stage of a
    superseded request is skipped and the newest request is computed next."""
    from PySide6.QtCore import Qt

    from skinviz.geometry.fields import Constraint, FieldInterpolator
    from skinviz.geometry.mesh import load_part
    from skinviz.widgets.worker import GenerateWorker

    mesh = load_part("hand")
    p = open_target("hand")
    p = p.replace(projection=p.projection.replace(resolution=1024))  # preview at 256
    interp = FieldInterpolator(mesh, p.interpolation)
    worker = GenerateWorker(mesh, lambda pr: interp.solve(pr.constraints), make_images=False)
    results, newer = [], []
    c = p.constraints[0]
    moved = Constraint(c.vertex, tuple(1.2 * np.asarray(c.d1)), c.d2, c.weight)
    q = p.replace(constraints=(moved, *p.constraints[1:]))

    def on_progress(req, text, fraction):  # runs on the worker thread: the newer request is
        if req.project is p and "wrinkles" in text and not newer:  # pending before the wrinkles
            newer.append(worker.submit(q, ("preview", "full")))

    worker.progress.connect(on_progress, Qt.ConnectionType.DirectConnection)
    worker.resultReady.connect(results.append, Qt.ConnectionType.DirectConnection)
    try:
        first = worker.submit(p, ("preview", "full"))
        assert worker.wait_idle(120)
    finally:
        worker.stop()
    got = [(r.request.token, r.stage) for r in results]
    assert newer and got == [(first.token, "preview"), (newer[0].token, "preview"), (newer[0].token, "full")], got
    assert results[0].height_map.shape == (256, 256) and results[2].height_map.shape == (1024, 1024)
    # the first preview is of its own project's fields, not the newer one's
    assert not np.allclose(results[0].fields.d1, results[1].fields.d1)


def test_the_heap_is_frozen_while_the_window_is_open(window, qtbot):
    """The long-lived heap is out of the collector's reach while the window is open (a full
    collection of it held the GIL for 150-400 ms, freezing the GUI), and collectable once it closes."""
    import gc

    wait_current(qtbot, window)
    frozen = gc.get_freeze_count()
    assert frozen > sum(gc.get_count()) and frozen > len(gc.get_objects(generation=2))
    window.close()
    assert gc.get_freeze_count() == 0
