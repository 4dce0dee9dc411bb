"""The file side of the main window: open, save, the recent files and per-file view state,
export of maps and 3D assets, the flat texture, screenshots, autosave recovery and the unsaved
changes prompt. :class:`FileActions` is a mixin of :class:`~skinviz.widgets.app.MainWindow`,
whose state (session, settings, view, panel, status bar) it uses."""
from __future__ import annotations

import json
import os
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from PySide6.QtCore import Qt
from PySide6.QtGui import QAction, QImage, QPixmap
from PySide6.QtWidgets import QApplication, QDialog, QFileDialog, QLabel, QMessageBox, QVBoxLayout

from skinviz import params as P
from skinviz.session import LOAD_ERRORS, RecoveryInfo, find_recovery

__all__ = ["FileActions", "MAX_RECENT"]

#: Entries of File > Open recent.
MAX_RECENT = 8


class FileActions:
    """Open, save, export, screenshots, recovery and the unsaved-changes prompt of the main window."""

    # -- settings -----------------------------------------------------------------------------
    def recent_files(self) -> list[str]:
        v = self.settings.value("recent", [])
        if isinstance(v, str):
            v = [v]
        return [str(x) for x in (v or []) if x]

    def _add_recent(self, path: str | os.PathLike[str]) -> None:
        p = str(Path(path).resolve())
        files = [p] + [f for f in self.recent_files() if f != p]
        self.settings.setValue("recent", files[:MAX_RECENT])
        self._update_recent_menu()

    def _update_recent_menu(self) -> None:
        m = self.recent_menu
        m.clear()
        files = self.recent_files()
        for k, f in enumerate(files):
            a = QAction(f"&{k + 1} {Path(f).name}", self)
            a.setToolTip(f)
            a.triggered.connect(lambda _=False, f=f: self.open_path(f))
            m.addAction(a)
        m.setEnabled(bool(files))

    @staticmethod
    def _view_key(path: str | os.PathLike[str]) -> str:
        return "views/" + str(Path(path).resolve()).replace("/", "|")

    def _store_view(self) -> None:
        if self.session.path is not None:
            self.settings.setValue(self._view_key(self.session.path), json.dumps(self.view.view_state()))

    def _restore_view(self) -> bool:
        if self.session.path is None:
            return False
        raw = self.settings.value(self._view_key(self.session.path))
        if not raw:
            return False
        try:
            state = json.loads(str(raw))
        except ValueError:
            return False
        if isinstance(state, dict):
            self.view.set_view_state(state)
            self.set_overlay(self.view.overlay)
            return True
        return False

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
        from skinviz.widgets.panel import FILE_ENTRY

        if part == FILE_ENTRY:
            self.panel.refresh()
            return False
        ok = self.maybe_save() and self._load("Cannot read the body part", self.session.read_part, part)
        self.panel.refresh()  # the Body part box shows what is loaded, also when the Read did not happen
        return bool(ok)

    def open_path(self, path: str | os.PathLike[str]) -> bool:
        """Open a project or mesh file (a dialog on errors; nothing changes)."""
        if not self.maybe_save():
            return False
        ok = self._load("Cannot open", self.session.open, path)
        if ok and self.session.path is not None:
            self._add_recent(self.session.path)
            self._restore_view()
        self.panel.refresh()
        return ok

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
        """Save to ``path`` (".json" added when it has no extension) and remember its view."""
        path = Path(path)
        if path.suffix.lower() != ".json":
            path = path.with_name(path.name + ".json")
        try:
            self.session.save_as(path)
        except (OSError, ValueError) as exc:
            self.show_error("Cannot save", str(exc))
            return False
        self._store_view()
        self._add_recent(path)
        self.show_status(f"Saved {path}")
        return True

    def ask_save_path(self) -> str:  # pragma: no cover - interactive (tests replace this)
        path, _ = QFileDialog.getSaveFileName(self, "Save project", str(self.session.path or "project.json"),
                                              "skinviz projects (*.json)")
        return path

    def save_as_dialog(self) -> bool:
        path = self.ask_save_path()
        return self.save_as_path(path) if path else False

    # -- export -------------------------------------------------------------------------------
    def export_maps(self, outdir: str | os.PathLike[str]) -> threading.Thread:
        """Write the height and normal maps of the current project at its resolution to
        ``outdir`` (``skinviz.imageio.write_maps``) on a background thread; :attr:`exportDone`
        tells when it is done."""
        from skinviz.imageio import write_maps
        from skinviz.pipeline import Pipeline

        project, mesh, solve = self.session.project, self.session.mesh, self.session.solve_fields

        def run() -> None:
            try:
                pipe = Pipeline(project, mesh=mesh)
                pipe.update(project, fields=solve(project))
                report = write_maps(pipe.maps(), pipe.grid(), outdir)
            except Exception as exc:  # noqa: BLE001 - shown in a dialog
                self.exportDone.emit(None, f"{type(exc).__name__}: {exc}")
                return
            self.exportDone.emit(report, str(outdir))

        t = threading.Thread(target=run, name="skinviz-export", daemon=True)
        self._exporting = t
        self.show_status(f"Exporting the maps to {outdir} ...")
        t.start()
        return t

    def _on_exported(self, report: Any, message: str) -> None:
        self._exporting = None
        if self._closing:
            return
        if report is None:
            self.show_error("Cannot export", message)
        elif "asset" in report:   # a 3D asset: the message says what was written
            self.show_status(message)
        else:
            self.show_status(f"Exported the height and normal maps to {message}")

    def export_asset(self, path: str | os.PathLike[str]) -> threading.Thread:
        """Write the current project as a 3D asset (``.glb``, or ``.obj`` + MTL + maps:
        :mod:`skinviz.export`) on a background thread; :attr:`exportDone` tells when it is done."""
        from skinviz.export import check_export_path, export_pipeline, exportable
        from skinviz.pipeline import Pipeline

        project, mesh, solve = self.session.project, self.session.mesh, self.session.solve_fields
        target = check_export_path(path)

        def run() -> None:
            try:
                proj, note = exportable(project)
                pipe = Pipeline(proj, mesh=mesh)
                pipe.update(proj, fields=solve(project))
                files = export_pipeline(pipe, target)
            except Exception as exc:  # noqa: BLE001 - shown in a dialog
                self.exportDone.emit(None, f"{type(exc).__name__}: {exc}")
                return
            self.exportDone.emit({"asset": [str(f) for f in files]},
                                 f"Exported {', '.join(Path(f).name for f in files)}" + (f" ({note})" if note else ""))

        t = threading.Thread(target=run, name="skinviz-export-asset", daemon=True)
        self._exporting = t
        self.show_status(f"Exporting {target.name} ...")
        t.start()
        return t

    def export_asset_dialog(self) -> None:
        path, _ = QFileDialog.getSaveFileName(self, "Export a 3D asset", "skin.glb",
                                              "glTF binary (*.glb);;OBJ + MTL + maps (*.obj)")
        if path:
            try:
                self.export_asset(path)
            except Exception as exc:  # noqa: BLE001 - a bad path: shown in a dialog
                self.show_error("Cannot export", str(exc))

    def flat_texture_image(self) -> np.ndarray | None:
        """(H, W, 3) uint8: the last height map in the Height field mode's colours, the layout laid
        out flat (row 0 at the top, as image files are), or None before the first result."""
        from skinviz.render.shading import height_colors, height_low

        r = self.view.last_result
        if r is None or r.height_map is None:
            return None
        h = np.asarray(r.height_map)
        return (np.clip(height_colors(h, height_low(h)), 0, 1) * 255 + 0.5).astype(np.uint8)

    def show_flat_texture(self) -> QDialog | None:
        """A window with the texture laid out flat (the atlas's charts as a 2D image)."""
        img = self.flat_texture_image()
        if img is None:
            self.show_status("No wrinkles yet: generate first")
            return None
        H, W = img.shape[:2]
        qimg = QImage(np.ascontiguousarray(img).data, W, H, 3 * W, QImage.Format.Format_RGB888).copy()
        dlg = QDialog(self)
        kind = self.session.project.projection.kind
        dlg.setWindowTitle(f"Height field, flat: {P.PROJECTION_LABELS.get(kind, kind)}, {W} x {H}")
        label = QLabel()
        label.setPixmap(QPixmap.fromImage(qimg).scaled(min(W, 900), min(H, 900), Qt.AspectRatioMode.KeepAspectRatio,
                                                       Qt.TransformationMode.SmoothTransformation))
        lay = QVBoxLayout(dlg)
        lay.addWidget(label)
        dlg.setModal(False)
        dlg.show()
        self.flat_dialog = dlg
        return dlg

    def export_dialog(self) -> None:
        outdir = QFileDialog.getExistingDirectory(self, "Export the maps to a folder")
        if outdir:
            self.export_maps(outdir)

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
        from skinviz.atomic import atomic_path

        path = Path(path)
        with atomic_path(path) as tmp:  # the previous picture stays until the new one is complete
            if not img.save(str(tmp)):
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
