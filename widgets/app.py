"""The main window of the desktop application (thesis sec. 5.1) and ``skinviz app``.

Layout: the 3D view (a pyvistaqt ``QtInteractor``) on the left, the :class:`ControlPanel` on the
right, a File menu (Open, Save, Save as, Recover, Quit) and an Edit menu (Undo, Redo).

Flow: the panel and the mouse change the :class:`~skinviz.session.Session`; its events reach the
panel, the view and :meth:`MainWindow.on_event`, which asks the :class:`GenerateWorker` for new
fields and wrinkles. While a vector or a slider is being dragged only the preview resolution is
asked for; when the drag ends (or after :data:`FULL_DELAY_MS` of quiet) the full resolution.
Results come back by a Qt signal and only swap textures on the GUI thread.

Errors of reading (a bad mesh file, a corrupt project) are shown in a dialog and change nothing.
Unsaved changes are autosaved every :data:`AUTOSAVE_MS` to a recovery file, offered back on the
next start, and quitting with unsaved changes asks whether to save.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any, Sequence

from PySide6.QtCore import Qt, QTimer, Signal
from PySide6.QtGui import QAction, QCloseEvent, QKeySequence
from PySide6.QtWidgets import (QApplication, QFileDialog, QHBoxLayout, QMainWindow, QMessageBox, QScrollArea,
                               QWidget)

from skinviz.session import LOAD_ERRORS, RecoveryInfo, Session, SessionEvent, find_recovery

from skinviz.widgets.panel import ControlPanel
from skinviz.widgets.worker import GenerateWorker, JobResult

__all__ = ["MainWindow", "main", "add_app_parser", "cmd_app", "FULL_DELAY_MS", "AUTOSAVE_MS"]

#: Quiet time after the last edit before the full resolution is generated.
FULL_DELAY_MS = 400
#: Autosave period.
AUTOSAVE_MS = 20_000

_REGEN = frozenset({"constraints", "interpolation", "furrows", "projection", "mesh"})
#: Session actions that arrive many times during one drag of a vector or a slider.
_CONTINUOUS = frozenset({"set_vectors", "set_weight", "set_furrows"})


class MainWindow(QMainWindow):
    """The application window for one :class:`Session`.

    Parameters
    ----------
    session : Session, optional
        Default: a new session of the hand preset.
    autosave_ms : int
        Autosave period in milliseconds (0: no timer; :meth:`Session.autosave` still works).
    size : (width, height)
        Initial window size.
    """

    resultApplied = Signal(object)  # JobResult, after it is on screen
    errorShown = Signal(str)

    def __init__(self, session: Session | None = None, *, autosave_ms: int = AUTOSAVE_MS,
                 size: tuple[int, int] = (1280, 860), parent: QWidget | None = None) -> None:
        super().__init__(parent)
        import pyvista  # noqa: F401  (first import on the GUI thread: it is not thread-safe)
        from pyvistaqt import QtInteractor

        from skinviz.widgets.view import SkinView

        self.session = session if session is not None else Session()
        self.live = True
        self.error_box: QMessageBox | None = None
        self.latencies: list[float] = []
        self._closing = False

        central = QWidget()
        lay = QHBoxLayout(central)
        lay.setContentsMargins(0, 0, 0, 0)
        # off_screen=False: the test suite's conftest sets PYVISTA_OFF_SCREEN for the off-screen
        # renderer, but an interactor needs its on-screen window (Xvfb under pytest-xvfb).
        self.plotter = QtInteractor(central, off_screen=False, auto_update=False, multi_samples=0)
        lay.addWidget(self.plotter.interactor, 1)
        self.panel = ControlPanel(self.session)
        scroll = QScrollArea()
        scroll.setWidget(self.panel)
        scroll.setWidgetResizable(True)
        scroll.setMinimumWidth(self.panel.sizeHint().width() + 24)
        scroll.setHorizontalScrollBarPolicy(Qt.ScrollBarPolicy.ScrollBarAlwaysOff)
        lay.addWidget(scroll)
        self.setCentralWidget(central)
        self.resize(*size)

        self.view = SkinView(self.plotter, self.session, on_drag_end=self.request_full)
        self.worker = GenerateWorker(self.session.mesh, self.session.solve_fields, parent=self)
        self.worker.resultReady.connect(self._on_result)
        self.worker.failed.connect(self._on_failed)

        self._full_timer = QTimer(self)
        self._full_timer.setSingleShot(True)
        self._full_timer.setInterval(FULL_DELAY_MS)
        self._full_timer.timeout.connect(self.request_full)
        self._autosave_timer = QTimer(self)
        if autosave_ms > 0:
            self._autosave_timer.timeout.connect(self.autosave)
            self._autosave_timer.start(int(autosave_ms))

        p = self.panel
        p.readRequested.connect(self.read_part)
        p.resetViewRequested.connect(self.reset_view)
        p.resetLightRequested.connect(self.reset_light)
        p.interpolateRequested.connect(self.interpolate)
        p.generateRequested.connect(self.generate)
        p.remakeRequested.connect(self.generate)
        p.quitRequested.connect(self.close)
        p.editFinished.connect(self.request_full)
        p.liveChanged.connect(self._set_live)
        self._build_menus()
        self._unsubscribe = self.session.subscribe(self.on_event)
        self._update_title()
        self.generate()

    # -- menus --------------------------------------------------------------------------------
    def _build_menus(self) -> None:
        def action(menu: Any, text: str, slot: Any, shortcut: Any = None) -> QAction:
            a = QAction(text, self)
            if shortcut is not None:
                a.setShortcut(QKeySequence(shortcut))
            a.triggered.connect(slot)
            menu.addAction(a)
            return a

        m = self.menuBar().addMenu("&File")
        self.open_action = action(m, "&Open...", self.open_dialog, QKeySequence.StandardKey.Open)
        self.save_action = action(m, "&Save", self.save, QKeySequence.StandardKey.Save)
        self.save_as_action = action(m, "Save &as...", self.save_as_dialog, QKeySequence.StandardKey.SaveAs)
        self.recover_action = action(m, "&Recover autosave...", self.recover_dialog)
        m.addSeparator()
        self.screenshot_action = action(m, "Save screens&hot...", self.screenshot_dialog)
        m.addSeparator()
        action(m, "&Quit", self.close, QKeySequence.StandardKey.Quit)
        m = self.menuBar().addMenu("&Edit")
        self.undo_action = action(m, "&Undo", self.undo, QKeySequence.StandardKey.Undo)
        self.redo_action = action(m, "&Redo", self.redo, QKeySequence.StandardKey.Redo)
        self._update_actions()

    def _update_actions(self) -> None:
        self.undo_action.setEnabled(self.session.can_undo)
        self.redo_action.setEnabled(self.session.can_redo)

    def _update_title(self) -> None:
        self.setWindowTitle(f"{self.session.title} - skinviz")

    # -- session events -----------------------------------------------------------------------
    def on_event(self, ev: SessionEvent) -> None:
        if "mesh" in ev:
            self.worker.reset(self.session.mesh, self.session.solve_fields)
        self.view.on_event(ev)
        self._update_actions()
        if ev.sections & {"file", "mesh"} or ev.action in ("undo", "redo"):
            self._update_title()
        if not ev.sections & _REGEN:
            return
        if "mesh" in ev or "projection" in ev:
            self.generate()
        elif self.live:
            if ev.action in _CONTINUOUS:  # maybe one step of a drag: preview now, full when it ends
                self.worker.submit(self.session.project, ("preview",))
                self._full_timer.start()
            else:
                self.generate()

    def _set_live(self, live: bool) -> None:
        self.live = bool(live)
        if self.live:
            self.generate()

    # -- work ---------------------------------------------------------------------------------
    def request_full(self) -> None:
        """The user stopped: generate at the project's resolution (when live)."""
        self._full_timer.stop()
        if self.live:
            self.worker.submit(self.session.project, ("full",))

    def generate(self) -> None:
        """GENERATE (and REMAKE: the worker remakes when only noise/bump changed)."""
        self._full_timer.stop()
        self.worker.submit(self.session.project, ("preview", "full"))

    def interpolate(self) -> None:
        """INTERPOLATE: show the interpolated fields (wrinkles too, when live)."""
        if self.live:
            self.generate()
        else:
            self.worker.submit(self.session.project, ("fields",))

    def _on_result(self, r: JobResult) -> None:
        if self._closing or r.request.generation != self.worker.generation:
            return
        if self.worker.is_stale(r.request) and r.stage == "full":
            return  # a newer edit is on its way; do not flash an older full-resolution state
        self.view.apply_result(r)
        self.latencies.append(time.perf_counter() - r.request.submitted)
        self.statusBar().showMessage(
            f"{r.stage}: {r.width} x {r.height} in {1000 * r.timings.get('total', 0.0):.0f} ms"
            + (" (remake)" if r.remade else ""), 5000)
        self.resultApplied.emit(r)

    def _on_failed(self, request: Any, message: str) -> None:
        if not self._closing:
            self.show_error("Generation failed", message)

    # -- actions ------------------------------------------------------------------------------
    def reset_view(self) -> None:
        self.view.reset_camera()
        self.view.render_now()

    def reset_light(self) -> None:
        self.session.set_light((0.0, 0.0, 1.0))

    def undo(self) -> None:
        self.session.undo()

    def redo(self) -> None:
        self.session.redo()

    def show_error(self, title: str, message: str) -> QMessageBox:
        """A non-blocking error dialog (kept in :attr:`error_box`)."""
        if self.error_box is not None:
            self.error_box.close()
        box = QMessageBox(QMessageBox.Icon.Critical, title, message, QMessageBox.StandardButton.Ok, self)
        box.setWindowModality(Qt.WindowModality.WindowModal)
        box.open()
        self.error_box = box
        self.errorShown.emit(message)
        return box

    def _load(self, title: str, fn: Any, *args: Any) -> bool:
        try:
            fn(*args)
        except LOAD_ERRORS as exc:
            self.show_error(title, str(exc))
            return False
        return True

    def read_part(self, part: str) -> bool:
        """READ: the selected body part (asks about unsaved changes first)."""
        if not self.maybe_save():
            return False
        return self._load("Cannot read the body part", self.session.read_part, part)

    def open_path(self, path: str | os.PathLike[str]) -> bool:
        """Open a project or mesh file (a dialog on errors; nothing changes)."""
        if not self.maybe_save():
            return False
        return self._load("Cannot open", self.session.open, path)

    def open_dialog(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Open project or mesh", "",
                                              "Projects and meshes (*.json *.obj *.off *.ply *.stl *.vtk *.vtp);;"
                                              "All files (*)")
        if path:
            self.open_path(path)

    def save(self) -> bool:
        if self.session.path is None:
            return self.save_as_dialog()
        return self.save_as_path(self.session.path)

    def save_as_path(self, path: str | os.PathLike[str]) -> bool:
        try:
            self.session.save_as(path)
        except (OSError, ValueError) as exc:
            self.show_error("Cannot save", str(exc))
            return False
        self.statusBar().showMessage(f"Saved {path}", 5000)
        return True

    def save_as_dialog(self) -> bool:
        path, _ = QFileDialog.getSaveFileName(self, "Save project", str(self.session.path or "project.json"),
                                              "skinviz projects (*.json)")
        return self.save_as_path(path) if path else False

    def recover_dialog(self) -> None:
        info = find_recovery(self.session.path, self.session.autosave_dir)
        if info is None:
            path, _ = QFileDialog.getOpenFileName(self, "Recover autosave", str(self.session.autosave_dir),
                                                  "Autosave files (autosave-*.json)")
            if not path:
                return
            info = RecoveryInfo(Path(path), None, 0.0)
        self._load("Cannot recover", self.session.recover, info)

    def offer_recovery(self) -> bool:
        """At start: if an autosave newer than the project exists, offer it; ``True`` if taken."""
        info = find_recovery(self.session.path, self.session.autosave_dir)
        if info is None or not self.ask_recover(info):
            return False
        return self._load("Cannot recover", self.session.recover, info)

    def ask_recover(self, info: RecoveryInfo) -> bool:  # pragma: no cover - interactive
        when = time.strftime("%Y-%m-%d %H:%M", time.localtime(info.saved_at))
        name = info.project_path.name if info.project_path else "an untitled project"
        r = QMessageBox.question(self, "Recover", f"skinviz did not quit cleanly. Recover the changes to {name}"
                                 f" autosaved at {when}?")
        return r == QMessageBox.StandardButton.Yes

    def autosave(self) -> Path | None:
        try:
            return self.session.autosave()
        except OSError as exc:
            self.statusBar().showMessage(f"Autosave failed: {exc}", 10000)
            return None

    def screenshot(self, path: str | os.PathLike[str]) -> Path:
        """Write a picture of the whole window (panel included) to ``path``."""
        QApplication.processEvents()
        self.view.render_now()
        img = self.grab()
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        if not img.save(str(path)):
            raise OSError(f"cannot write {path}")
        return path

    def screenshot_dialog(self) -> None:
        path, _ = QFileDialog.getSaveFileName(self, "Save screenshot", "skinviz.png", "PNG images (*.png)")
        if path:
            try:
                self.screenshot(path)
            except OSError as exc:
                self.show_error("Cannot save the screenshot", str(exc))

    # -- quitting -----------------------------------------------------------------------------
    def ask_unsaved(self) -> str:  # pragma: no cover - interactive
        """'save', 'discard' or 'cancel' (tests replace this)."""
        b = QMessageBox.StandardButton
        r = QMessageBox.warning(self, "Unsaved changes", f"Save the changes to {self.session.title.rstrip('*')}?",
                                b.Save | b.Discard | b.Cancel, b.Save)
        return {b.Save: "save", b.Discard: "discard"}.get(r, "cancel")

    def maybe_save(self) -> bool:
        """Ask about unsaved changes; ``False`` when the user cancels."""
        if not self.session.dirty:
            return True
        choice = self.ask_unsaved()
        if choice == "save":
            return self.save()
        if choice == "discard":
            self.session.discard_autosave()
            return True
        return False

    def closeEvent(self, event: QCloseEvent) -> None:  # noqa: N802
        if not self._closing and not self.maybe_save():
            event.ignore()
            return
        self._closing = True
        self._full_timer.stop()
        self._autosave_timer.stop()
        self.worker.stop()
        self._unsubscribe()
        self.panel.close_session()
        self.view.close()
        self.plotter.close()
        self.session.release_caches()
        event.accept()
        super().closeEvent(event)


# --- entry points ----------------------------------------------------------------------------


def main(argv: Sequence[str] | None = None) -> int:
    """``skinviz app [PART_OR_PROJECT]``: open the window and run the Qt event loop."""
    args = _parser().parse_args(["app", *(list(argv) if argv is not None else sys.argv[1:])])
    return cmd_app(args)


def _parser() -> argparse.ArgumentParser:
    from skinviz.widgets import add_app_parser as _add

    p = argparse.ArgumentParser(prog="skinviz")
    sub = p.add_subparsers(dest="command")
    _add(sub)
    return p


def add_app_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``app`` on the ``skinviz`` command's subparsers (the same as
    :func:`skinviz.widgets.add_app_parser`, which does not import Qt)."""
    from skinviz.widgets import add_app_parser as _add

    return _add(subparsers)


def cmd_app(args: argparse.Namespace) -> int:
    """Run the application for parsed arguments."""
    from skinviz.project import open_target

    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY") or os.environ.get("QT_QPA_PLATFORM")):
        # Qt would abort the process with a message that blames missing libraries
        raise SystemExit("skinviz app: no display. Run it on a desktop, over `ssh -X`, or on a virtual screen:"
                         " `xvfb-run -a skinviz app ...`. For pictures without a display use `skinviz render`.")
    project = open_target(args.target)  # errors before any window: the CLI reports them
    t = Path(str(args.target))
    path = t.resolve() if t.suffix.lower() == ".json" and t.exists() else None
    session = Session(project, path=path, autosave_dir=args.autosave_dir)
    shot = Path(args.screenshot) if args.screenshot else None
    try:
        w, h = (int(v) for v in str(args.size).lower().split("x"))
    except ValueError:
        raise SystemExit(f"skinviz app: --size {args.size!r}: expected WxH, e.g. 1280x860") from None
    app = QApplication.instance() or QApplication(sys.argv[:1])
    win = MainWindow(session, size=(w, h))
    win.show()
    if shot is not None:

        def done(r: JobResult) -> None:
            if r.stage == "full":
                QTimer.singleShot(200, lambda: (win.screenshot(shot), win.close()))

        win.resultApplied.connect(done)
    else:
        QTimer.singleShot(0, win.offer_recovery)
    return int(app.exec())


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
