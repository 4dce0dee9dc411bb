"""The main window of the desktop application (thesis sec. 5.1) and ``skinviz app``.

One class, :class:`MainWindow`: the menus, the status bar with its progress and cancel, and the
wiring of the session, panel, view and worker, which share its state; its file side (open, save,
export, recovery, the unsaved-changes prompt) is the mixin :class:`~skinviz.widgets.files.FileActions`.

Layout: the 3D view (a pyvistaqt ``QtInteractor``) on the left, the :class:`ControlPanel` on the
right; menus File (Open, Open recent, Save, Save as, Export maps, Export 3D asset, Recover, Screenshot, Quit), Edit
(Undo and Redo, named after the edit), View (the display modes on keys 1-4, wrinkles under the
vectors, reset view and light) and Help (mouse and keys, About). The status bar keeps its message
until the next one; a job running longer than :data:`BUSY_DELAY_MS` shows a progress bar with a
Cancel button and the busy cursor.

Settings (:func:`make_settings`, ``QSettings`` of organisation and application "skinviz", or the
INI file named by ``$SKINVIZ_SETTINGS``): window geometry, the panel's tab, recent files, and per
project file its view state (display mode, camera, light), which is not part of the project format.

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
import gc
import os
import threading
import sys
import time
from pathlib import Path
from typing import Any, Sequence

from PySide6.QtCore import QSettings, Qt, QTimer, Signal
from PySide6.QtGui import QAction, QActionGroup, QCloseEvent, QKeySequence
from PySide6.QtWidgets import (QApplication, QHBoxLayout, QLabel, QMainWindow, QMessageBox,
                               QProgressBar, QPushButton, QScrollArea, QWidget)

from skinviz import params as P

from skinviz.session import Session, SessionEvent

from skinviz.widgets.files import MAX_RECENT, FileActions
from skinviz.widgets.panel import ControlPanel
from skinviz.widgets.worker import GenerateWorker, JobResult, LazyProcessPool

__all__ = ["MainWindow", "main", "add_app_parser", "cmd_app", "make_settings", "FULL_DELAY_MS", "AUTOSAVE_MS",
           "BUSY_DELAY_MS", "MAX_RECENT", "HELP_TEXT"]

#: Quiet time after the last edit before the full resolution is generated.
FULL_DELAY_MS = 400
#: Autosave period.
AUTOSAVE_MS = 20_000
#: A job running longer than this shows the progress bar and the busy cursor.
BUSY_DELAY_MS = 300
#: Default window size.
DEFAULT_SIZE = (1280, 720)

HELP_TEXT = """<h3>Mouse</h3>
<table>
<tr><td>Left drag</td><td>rotate the mesh</td></tr>
<tr><td>Right drag</td><td>move the light (towards the mouse on a hemisphere over the view)</td></tr>
<tr><td>Wheel</td><td>zoom about the point under the cursor</td></tr>
<tr><td>Middle drag</td><td>pan</td></tr>
<tr><td>Left click (Edit vectors)</td><td>select the vertex under the mouse</td></tr>
<tr><td>Left drag on a tip (Edit vectors)</td><td>move that vector's tip on the tangent plane (magnitude 0 to 2)</td></tr>
</table>
<h3>Keys (in the 3D view, Edit vectors mode, a vertex selected)</h3>
<table>
<tr><td>Up / Down</td><td>nudge d1 (red) / d2 (green)</td></tr>
<tr><td>Left / Right</td><td>rotate it in the tangent plane by 5 degrees (Shift: 1 degree)</td></tr>
<tr><td>+ / -</td><td>its magnitude by 0.05 (0 to 2)</td></tr>
</table>
<p>One held key is one undo step. VTK's own keys (w, s, e, ...) are off.</p>
<h3>Window</h3>
<table>
<tr><td>1 2 3 4</td><td>Overview, Edit vectors, Height field, Wrinkles</td></tr>
<tr><td>O</td><td>wrinkles under the vectors in Edit vectors mode</td></tr>
<tr><td>T</td><td>the texture laid out flat (the layout's charts as a 2D image)</td></tr>
<tr><td>Ctrl+Z / Ctrl+Shift+Z</td><td>undo / redo</td></tr>
<tr><td>Ctrl+O, Ctrl+S, Ctrl+Shift+S</td><td>open, save, save as</td></tr>
</table>"""


def make_settings() -> QSettings:
    """The application's settings: the INI file ``$SKINVIZ_SETTINGS`` when set (tests), else the
    user's ``QSettings("skinviz", "skinviz")``."""
    path = os.environ.get("SKINVIZ_SETTINGS")
    if path:
        return QSettings(path, QSettings.Format.IniFormat)
    return QSettings("skinviz", "skinviz")

_REGEN = frozenset({"constraints", "interpolation", "furrows", "projection", "mesh"})
#: Session actions that arrive many times during one drag of a vector or a slider.
_CONTINUOUS = frozenset({"set_vectors", "set_weight", "set_furrows"})


class MainWindow(FileActions, QMainWindow):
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
    exportDone = Signal(object, str)  # (report dict or None, error message)

    def __init__(self, session: Session | None = None, *, autosave_ms: int = AUTOSAVE_MS,
                 size: tuple[int, int] | None = None, settings: QSettings | None = None,
                 parent: QWidget | None = None) -> None:
        super().__init__(parent)
        import pyvista  # noqa: F401  (first import on the GUI thread: it is not thread-safe)
        from pyvistaqt import QtInteractor

        from skinviz.widgets.view import SkinView

        self.session = session if session is not None else Session()
        self.live = True
        self.error_box: QMessageBox | None = None
        self.latencies: list[float] = []
        self._closing = False
        self.settings = settings if settings is not None else make_settings()
        self._busy_cursor = False
        self._exporting: threading.Thread | None = None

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
        self.scroll = scroll
        self.setCentralWidget(central)
        self.plotter.interactor.setMinimumSize(320, 240)
        geometry = self.settings.value("window/geometry")
        if size is not None:
            self.resize(*size)
        elif geometry is None or not self.restoreGeometry(geometry):
            self.resize(*DEFAULT_SIZE)
        try:
            self.panel.tabs.setCurrentIndex(int(self.settings.value("panel/tab", 0)))
        except (TypeError, ValueError):
            pass

        # status bar: message, then (while a long job runs) progress and Cancel
        sb = self.statusBar()
        self.progress_label = QLabel("")
        self.progress_bar = QProgressBar()
        self.progress_bar.setRange(0, 100)
        self.progress_bar.setMaximumWidth(180)
        self.cancel_button = QPushButton("Cancel")
        self.cancel_button.setToolTip("Stop the running interpolation or generate (its result is dropped)")
        self.cancel_button.clicked.connect(self.cancel)
        for w in (self.progress_label, self.progress_bar, self.cancel_button):
            sb.addPermanentWidget(w)
            w.hide()
        self._busy_timer = QTimer(self)
        self._busy_timer.setSingleShot(True)
        self._busy_timer.setInterval(BUSY_DELAY_MS)
        self._busy_timer.timeout.connect(self._show_busy)

        self.view = SkinView(self.plotter, self.session, on_drag_end=self.request_full)
        self.panel.fields_provider = lambda: self.view.fields
        self.solve_pool = LazyProcessPool()
        self.session.solve_executor = self.solve_pool  # exact geodesics in other processes (GIL)
        self.worker = GenerateWorker(self.session.mesh, self.session.solve_fields, parent=self)
        self.worker.resultReady.connect(self._on_result)
        self.worker.failed.connect(self._on_failed)
        self.worker.busyChanged.connect(self._on_busy)
        self.worker.progress.connect(self._on_progress)
        self.worker.cancelled.connect(self._on_cancelled)
        self.exportDone.connect(self._on_exported)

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
        p.overlayChanged.connect(self.set_overlay)
        self._build_menus()
        self._unsubscribe = self.session.subscribe(self.on_event)
        self._update_title()
        self._restore_view()
        self._heap_frozen = False
        freeze_heap()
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
        self.recent_menu = m.addMenu("Open &recent")
        self.save_action = action(m, "&Save", self.save, QKeySequence.StandardKey.Save)
        self.save_as_action = action(m, "Save &as...", self.save_as_dialog, QKeySequence.StandardKey.SaveAs)
        self.recover_action = action(m, "Recover auto&save...", self.recover_dialog)
        m.addSeparator()
        self.export_action = action(m, "&Export height and normal maps...", self.export_dialog)
        self.export_asset_action = action(m, "Export 3D &asset (glTF, OBJ)...", self.export_asset_dialog)
        self.screenshot_action = action(m, "Save screens&hot...", self.screenshot_dialog)
        m.addSeparator()
        action(m, "&Quit", self.close, QKeySequence.StandardKey.Quit)
        m = self.menuBar().addMenu("&Edit")
        self.undo_action = action(m, "&Undo", self.undo, QKeySequence.StandardKey.Undo)
        self.redo_action = action(m, "&Redo", self.redo, QKeySequence.StandardKey.Redo)
        m = self.menuBar().addMenu("&View")
        self.mode_actions: dict[str, QAction] = {}
        group = QActionGroup(self)
        for k, mode in enumerate(P.DISPLAY_MODES):
            a = action(m, P.DISPLAY_MODE_LABELS[mode], lambda _=False, mode=mode: self.session.set_mode(mode),
                       str(k + 1))
            a.setCheckable(True)
            group.addAction(a)
            self.mode_actions[mode] = a
        m.addSeparator()
        self.overlay_action = action(m, "&Wrinkles under the vectors", lambda on: self.set_overlay(on), "O")
        self.overlay_action.setCheckable(True)
        m.addSeparator()
        self.flat_action = action(m, "&Texture, flat (2D)...", self.show_flat_texture, "T")
        m.addSeparator()
        action(m, "Reset &view", self.reset_view)
        action(m, "Reset &light", self.reset_light)
        m = self.menuBar().addMenu("&Help")
        action(m, "&Mouse and keys", self.show_help, QKeySequence.StandardKey.HelpContents)
        action(m, "&About skinviz", self.show_about)
        self.help_box: QMessageBox | None = None
        self._update_recent_menu()
        self._update_actions()

    def _update_actions(self) -> None:
        s = self.session
        self.undo_action.setEnabled(s.can_undo)
        self.redo_action.setEnabled(s.can_redo)
        self.undo_action.setText(f"&Undo {s.undo_name}" if s.can_undo else "&Undo")
        self.redo_action.setText(f"&Redo {s.redo_name}" if s.can_redo else "&Redo")
        a = self.mode_actions.get(s.mode)
        if a is not None and not a.isChecked():
            a.setChecked(True)

    def set_overlay(self, on: bool) -> None:
        """Wrinkles under the vectors in Edit vectors mode (View menu, panel, key O)."""
        on = bool(on)
        self.view.set_overlay(on)
        for w in (self.overlay_action, self.panel.overlay):
            w.blockSignals(True)
            w.setChecked(on)
            w.blockSignals(False)

    def show_help(self) -> QMessageBox:
        box = QMessageBox(QMessageBox.Icon.Information, "Mouse and keys", HELP_TEXT, QMessageBox.StandardButton.Ok,
                          self)
        box.setTextFormat(Qt.TextFormat.RichText)
        box.setWindowModality(Qt.WindowModality.NonModal)
        box.open()
        self.help_box = box
        return box

    def show_about(self) -> QMessageBox:
        from skinviz import __version__ as version

        box = QMessageBox(QMessageBox.Icon.Information, "About skinviz",
                          f"<b>skinviz</b> {version}<br>Wrinkles of human skin synthesized along direction fields "
                          "edited on a 3D body part, after Bando, Kuratate and Nishita (2002)."
                          "<br>Python, C, VTK and Qt.", QMessageBox.StandardButton.Ok, self)
        box.setWindowModality(Qt.WindowModality.NonModal)
        box.open()
        self.help_box = box
        return box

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
        if ev.action == "initialize":
            self.show_status(f"Initialized: every edit removed ({self.session.undo_name}; Edit > Undo brings"
                             " them back)")
        if not ev.sections & _REGEN:
            return
        if "mesh" in ev or "projection" in ev:
            self.generate()
        elif self.live:
            if ev.action in _CONTINUOUS:  # maybe one step of a drag: preview now, full when it ends
                # the moved glyph drawn first when the worker is idle: llvmpipe's threads and the
                # preview's two would share the two cores (during a continuous drag the worker is
                # busy and the frame waits, as before, so that moves are not held up)
                if not self.worker.busy:
                    self.view.flush()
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

    def show_status(self, message: str) -> None:
        """A status bar message that stays until the next one."""
        self.statusBar().showMessage(message)

    def cancel(self) -> None:
        """Cancel the running job: a generate in progress stops within milliseconds, its result is
        dropped and its remaining stages are skipped."""
        self._full_timer.stop()
        if self.worker.cancel() is not None:
            self.show_status("Cancelled: the view shows the last finished result")
        self._hide_busy()

    def _on_busy(self, busy: bool) -> None:
        if busy:
            if not self._busy_timer.isActive() and not self.progress_bar.isVisible():
                self._busy_timer.start()
        else:
            self._hide_busy()

    def _show_busy(self) -> None:
        if not self.worker.busy:
            return
        for w in (self.progress_label, self.progress_bar, self.cancel_button):
            w.show()
        if not self._busy_cursor:
            QApplication.setOverrideCursor(Qt.CursorShape.BusyCursor)
            self._busy_cursor = True

    def _hide_busy(self) -> None:
        self._busy_timer.stop()
        for w in (self.progress_label, self.progress_bar, self.cancel_button):
            w.hide()
        if self._busy_cursor:
            QApplication.restoreOverrideCursor()
            self._busy_cursor = False

    def _on_progress(self, request: Any, text: str, fraction: float) -> None:
        if request.generation != self.worker.generation:
            return
        self.progress_label.setText(text)
        self.progress_bar.setValue(int(round(100 * fraction)))

    def _on_cancelled(self, request: Any) -> None:
        if not self.worker.busy:
            self._hide_busy()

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
        if not self._heap_frozen and r.stage == "full":  # the modules the first generate imported
            self._heap_frozen = True
            freeze_heap()
        self.latencies.append(time.perf_counter() - r.request.submitted)
        if r.stage == "full" and r.width:
            self.panel.set_grid(r.request.project.projection.resolution, r.width, r.height)
        what = {"fields": "Interpolated", "preview": "Preview", "full": "Remade" if r.remade else "Generated"}[r.stage]
        size = f" {r.width} x {r.height}" if r.width else ""
        self.show_status(f"{what}{size} in {r.timings.get('total', 0.0):.2f} s")
        self.resultApplied.emit(r)

    def _on_failed(self, request: Any, message: str) -> None:
        if not self.worker.busy:
            self._hide_busy()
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

    def closeEvent(self, event: QCloseEvent) -> None:  # noqa: N802
        if not self._closing and not self.maybe_save():
            event.ignore()
            return
        self._closing = True
        self.settings.setValue("window/geometry", self.saveGeometry())
        self.settings.setValue("panel/tab", self.panel.tabs.currentIndex())
        self._store_view()
        self.settings.sync()
        self._hide_busy()
        self._full_timer.stop()
        self._autosave_timer.stop()
        self.solve_pool.shutdown()
        self.worker.stop()
        self.session.solve_executor = None
        self._unsubscribe()
        self.panel.close_session()
        self.view.close()
        self.plotter.close()
        self.session.release_caches()
        gc.unfreeze()  # the heap is collectable again: what the window held is freed, at exit too
        event.accept()
        super().closeEvent(event)


# --- entry points ----------------------------------------------------------------------------


def freeze_heap() -> None:
    """Move every object alive now out of the garbage collector's reach (``gc.freeze``).

    The app's long-lived heap (Qt, VTK and PyVista classes, modules) is large: one full collection
    of it took 150 to 400 ms, with the GIL held, and the worker thread's allocations trigger those
    collections at any time, which froze the GUI thread that long (during an exact-geodesic solve,
    say). Objects made later are collected as usual; a freeze is a list splice, no collection.
    Closing the window unfreezes the heap.
    """
    gc.freeze()


def main(argv: Sequence[str] | None = None) -> int:
    """``skinviz app [PART_OR_PROJECT]``: open the window and run the Qt event loop."""
    from skinviz.blas import single_blas

    args = _parser().parse_args(["app", *(list(argv) if argv is not None else sys.argv[1:])])
    with single_blas():  # the application's process: BLAS on one thread while it runs (skinviz.blas)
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

    size, shot = _check_app_options(args)
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY") or os.environ.get("QT_QPA_PLATFORM")):
        # Qt would abort the process with a message that blames missing libraries
        raise SystemExit("skinviz app: no display. Run it on a desktop, over `ssh -X`, or on a virtual screen:"
                         " `xvfb-run -a skinviz app ...`. For pictures without a display use `skinviz render`.")
    project = open_target(args.target)  # errors before any window: the CLI reports them
    t = Path(str(args.target))
    path = t.resolve() if t.suffix.lower() == ".json" and t.exists() else None
    session = Session(project, path=path, autosave_dir=args.autosave_dir)
    app = QApplication.instance() or QApplication(sys.argv[:1])
    app.setOrganizationName("skinviz")
    app.setApplicationName("skinviz")
    win = MainWindow(session, size=size)
    win.show()
    failed: list[str] = []
    if shot is not None:

        def take() -> None:
            try:
                win.screenshot(shot)
            except OSError as exc:  # never leave the window open: the command would not end
                failed.append(f"--screenshot {shot}: {exc}")
            win.close()

        def done(r: JobResult) -> None:
            if r.stage == "full":
                QTimer.singleShot(200, take)

        win.resultApplied.connect(done)
    else:
        QTimer.singleShot(0, win.offer_recovery)
    code = int(app.exec())
    if failed:
        raise OSError(failed[0])
    return code


#: Picture types ``--screenshot`` writes (Qt's image writers).
SCREENSHOT_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".ppm", ".tif", ".tiff", ".webp")


def _check_app_options(args: argparse.Namespace) -> tuple[tuple[int, int] | None, Path | None]:
    """``--size`` as (width, height) and ``--screenshot`` as a path, checked before any window."""
    from skinviz.errors import SkinvizError
    from skinviz.numbers import parse_number
    from skinviz.params import RENDER_SIZE_RANGE, ParameterError

    size = None
    if args.size is not None:
        parts = str(args.size).lower().split("x")
        lo, hi = RENDER_SIZE_RANGE
        if len(parts) != 2:
            raise ParameterError(f"--size {args.size!r}: expected WxH, e.g. 1280x860")
        try:
            w, h = (int(parse_number(v, "--size", lo, hi, integer=True)) for v in parts)
        except SkinvizError:
            raise ParameterError(f"--size {args.size!r}: expected WxH with whole numbers of pixels from {lo} to {hi},"
                                 " e.g. 1280x860") from None
        size = (w, h)
    shot = None
    if args.screenshot is not None:
        text = str(args.screenshot)
        if not text.strip() or "\0" in text:
            raise ParameterError(f"--screenshot {text!r}: give a picture file name such as shot.png")
        shot = Path(text)
        if shot.suffix.lower() not in SCREENSHOT_SUFFIXES:
            raise ParameterError(f"--screenshot {text}: unknown picture type {shot.suffix or '(none)'!r}; use one of"
                                 f" {', '.join(SCREENSHOT_SUFFIXES)}")
        if shot.is_dir():
            raise ParameterError(f"--screenshot {text} is a folder; give a picture file name such as shot.png")
    return size, shot


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
