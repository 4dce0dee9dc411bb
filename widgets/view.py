"""The 3D view: the renderer's :class:`~skinviz.render.actors.SkinActors` inside a pyvistaqt
``QtInteractor``, the selected vertex's vectors with their tip handles, and the mouse.

A little over 500 lines because it is one class, :class:`SkinView`, whose handles, picking and
camera share the actors' state.

The view reads the :class:`~skinviz.session.Session` and writes to it only through its methods
(select, set_vector, set_light, seal); the main window routes the session's events to
:meth:`SkinView.on_event`.

Editing at any zoom: the selected vertex's vectors are drawn at least :data:`HANDLE_PX` screen
pixels long per unit of magnitude (longer than the glyphs when zoomed out), their tips are
:data:`TIP_PX`-pixel dots in the vectors' colours, grabbed within
:data:`~skinviz.widgets.interaction.TIP_RADIUS_PX` pixels. The keyboard nudges the selected vertex's
*active* vector (the one last grabbed; Up: d1, Down: d2): Left/Right rotate it in the tangent plane
by :data:`NUDGE_DEG` degrees (Shift: 1 degree), +/- change its magnitude by :data:`NUDGE_MAG`
(clamped 0..2); one held key (a key-repeat burst) is one undo step. With :attr:`SkinView.overlay`
Edit vectors mode draws the glyphs over the wrinkles instead of the white mesh.
"""
from __future__ import annotations

from typing import Any, Callable

import numpy as np
import pyvista as pv
from PySide6.QtCore import QEvent, QObject, Qt, QTimer
from vtkmodules.vtkRenderingCore import vtkActor, vtkCellPicker, vtkPolyDataMapper

from skinviz.geometry.fields import DirectionFields, initial_fields
from skinviz.params import MAGNITUDE_RANGE
from skinviz.render.actors import EDIT_D1_COLOR, EDIT_D2_COLOR, SkinActors
from skinviz.session import Session, SessionEvent

from skinviz.widgets.interaction import (TIP_RADIUS_PX, SkinInteractorStyle, display_ray, light_from_display, pick_vertex,
                          ray_plane, tip_vector, world_to_display)
from skinviz.widgets.worker import JobResult

__all__ = ["SkinView", "SELECTED_COLOR", "TIP_COLORS", "HANDLE_PX", "TIP_PX", "NUDGE_DEG", "NUDGE_MAG"]

#: The selected vertex's marker (blue: visible on the white mesh and on skin).
SELECTED_COLOR = (0.1, 0.35, 1.0)
#: The tip handles of d1 and d2: saturated, darker than the vectors, visible on white.
TIP_COLORS = ((0.85, 0.0, 0.55), (0.0, 0.55, 0.15))
#: Least on-screen length of a unit vector of the selected vertex, in pixels.
HANDLE_PX = 70.0
#: Diameter of a tip handle in pixels.
TIP_PX = 14.0
#: Keyboard nudges: degrees per arrow key press, magnitude per +/- press.
NUDGE_DEG = 5.0
NUDGE_MAG = 0.05
#: A nudge burst (auto-repeat of one key) ends this long after the last press.
NUDGE_SEAL_MS = 600


def _actor(pd: pv.PolyData, color: tuple[float, float, float], *, line_width: float = 1.0,
           point_size: float = 1.0, lighting: bool = False) -> vtkActor:
    mapper = vtkPolyDataMapper()
    mapper.SetInputData(pd)
    mapper.ScalarVisibilityOff()
    a = vtkActor()
    a.SetMapper(mapper)
    p = a.GetProperty()
    p.SetColor(*color)
    p.SetLineWidth(line_width)
    p.SetPointSize(point_size)
    if not lighting:
        p.LightingOff()
    a.PickableOff()
    return a


class SkinView:
    """The skin actors and the editing overlays in ``plotter`` for ``session``.

    Parameters
    ----------
    plotter : pyvistaqt.QtInteractor (or any pyvista plotter)
    session : Session
    on_drag_end : callable
        Called when a vector drag or light drag ends (the window then asks for full resolution).
    """

    def __init__(self, plotter: Any, session: Session, *, on_drag_end: Callable[[], None] | None = None) -> None:
        self.plotter = plotter
        self.session = session
        self.on_drag_end = on_drag_end
        self.actors: SkinActors | None = None
        self.fields: DirectionFields | None = None
        self.vertex_map: np.ndarray | None = None
        self.maps_shape: tuple[int, int] | None = None  # (H, W) of the maps on display
        self.last_result: JobResult | None = None
        self._picker = vtkCellPicker()
        self._picker.SetTolerance(1e-4)
        self._render_pending = False
        plotter.renderer.SetBackground(0.0, 0.0, 0.0)
        # overlays: the selected vertex's vectors (red, green), tip handles, the vertex itself
        self.overlay = False  # Edit vectors mode over the wrinkles
        self.active = 1  # the vector the keyboard nudges
        self._handle_scale = 0.0
        self._sel_pd = {k: pv.PolyData() for k in ("d1", "d2", "tip1", "tip2", "vertex")}
        self._sel_actors = {
            "d1": _actor(self._sel_pd["d1"], EDIT_D1_COLOR, line_width=4.0),
            "d2": _actor(self._sel_pd["d2"], EDIT_D2_COLOR, line_width=4.0),
            "tip1": _actor(self._sel_pd["tip1"], TIP_COLORS[0], point_size=TIP_PX),
            "tip2": _actor(self._sel_pd["tip2"], TIP_COLORS[1], point_size=TIP_PX),
            "vertex": _actor(self._sel_pd["vertex"], SELECTED_COLOR, point_size=10.0),
        }
        for a in self._sel_actors.values():
            # drawn over the surface they stand on (no z-fighting with the mesh)
            a.GetMapper().SetResolveCoincidentTopologyToPolygonOffset()
            a.GetMapper().SetRelativeCoincidentTopologyLineOffsetParameters(0, -66000)
            a.GetMapper().SetRelativeCoincidentTopologyPointOffsetParameter(-66000)
        for k in ("tip1", "tip2", "vertex"):
            self._sel_actors[k].GetProperty().SetRenderPointsAsSpheres(True)
        for name, a in self._sel_actors.items():
            plotter.add_actor(a, reset_camera=False, name=f"skinviz-selected-{name}", render=False)
        self.style = SkinInteractorStyle(
            grab_tip=self.grab_tip, drag_tip=self.drag_tip, end_drag=self._end_drag, click=self.click,
            set_light=self.light_at, end_light=self.session.seal, edit_mode=lambda: self.session.mode == "edit",
        )
        iren = getattr(plotter, "iren", None)
        if iren is not None:
            iren.interactor.SetInteractorStyle(self.style)
        self._nudge_timer = QTimer()
        self._nudge_timer.setSingleShot(True)
        self._nudge_timer.setInterval(NUDGE_SEAL_MS)
        self._nudge_timer.timeout.connect(self._end_nudge)
        self._keys = _KeyFilter(self)
        widget = getattr(plotter, "interactor", None)
        if widget is not None and hasattr(widget, "installEventFilter"):
            widget.installEventFilter(self._keys)
        self._camera_observer: tuple[Any, int] | None = None
        self.rebuild()
        self.reset_camera()
        self._watch_camera()

    # -- building -----------------------------------------------------------------------------
    def rebuild(self) -> None:
        """New actors for the session's mesh and projection (textures empty until a result)."""
        s = self.session
        if self.actors is not None:
            self.actors.remove()
            self.actors = None
        # never solve on the GUI thread (the exact geodesic method takes seconds): until the
        # worker's result arrives the glyphs show the initial fields
        fields = s.cached_fields()
        if fields is None:
            fields = initial_fields(s.mesh)
        scene = s.scene(fields)
        self.vertex_map = np.asarray(s.pipeline.texture().vertex_map)
        self.actors = SkinActors(self.plotter, scene, mode=s.mode, shading=s.project.shading, light=s.light,
                                 only_edited=s.only_edited)
        self._apply_mode()
        self.fields = fields
        self.maps_shape = None
        self.last_result = None
        self.update_selection()

    def view_axes(self) -> tuple[np.ndarray, np.ndarray]:
        """``(towards the viewer, up)`` of the initial view: the thesis's +z and +y, or for a
        planar projection along another axis (the foot's +y) that axis, with up along the mesh's
        longest extent across it."""
        p = self.session.project.projection
        z = np.array([0.0, 0.0, 1.0])
        if p.kind != "planar":
            return z, np.array([0.0, 1.0, 0.0])
        a = np.asarray(p.axis, float)
        a = a / np.linalg.norm(a)
        if abs(a @ z) > 0.999:
            return a, np.array([0.0, 1.0, 0.0])
        pts = self.session.mesh.V - self.session.mesh.V.mean(axis=0)
        flat = pts - np.outer(pts @ a, a)  # across the axis
        _, _, vt = np.linalg.svd(flat[:: max(1, len(flat) // 4000)], full_matrices=False)
        up = vt[0] - (vt[0] @ a) * a
        up /= np.linalg.norm(up)
        return a, up

    def reset_camera(self) -> None:
        """The initial view: orthographic, looking along the projection's axis (the thesis's -z
        with +y up for the hand; see :meth:`view_axes`), the mesh framed."""
        cam = self.plotter.renderer.GetActiveCamera()
        toward, up = self.view_axes()
        right = np.cross(up, toward)
        pts = self.session.mesh.V
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        c = 0.5 * (lo + hi)
        q = pts - c
        ext = [float(np.ptp(q @ e)) for e in (right, up, toward)]
        c = c + right * 0.5 * (max(q @ right) + min(q @ right)) + up * 0.5 * (max(q @ up) + min(q @ up))
        w, h = self.plotter.render_window.GetSize()
        aspect = (w / h) if h else 1.0
        half = max(0.5 * ext[1], 0.5 * ext[0] / aspect, 1e-9) * 1.05
        cam.SetParallelProjection(True)
        cam.SetFocalPoint(*c)
        cam.SetPosition(*(c + toward * (ext[2] + 2 * half + 1.0)))
        cam.SetViewUp(*up)
        cam.SetParallelScale(half)
        self.plotter.renderer.ResetCameraClippingRange()
        self._watch_camera()

    def _watch_camera(self) -> None:
        """Resize the selected vertex's handles when the camera zooms."""
        cam = self.plotter.renderer.GetActiveCamera()
        if self._camera_observer is not None and self._camera_observer[0] is cam:
            return
        if self._camera_observer is not None:
            self._camera_observer[0].RemoveObserver(self._camera_observer[1])
        self._camera_observer = (cam, cam.AddObserver("ModifiedEvent", self._camera_moved))

    def _camera_moved(self, *_: Any) -> None:
        if self.session.selected is None or self.session.mode != "edit":
            return
        hs = self.handle_scale
        if abs(hs - self._handle_scale) > 0.01 * max(hs, 1e-12):
            self.update_selection()

    def view_state(self) -> dict:
        """Camera and display state (saved with the project's settings; see :meth:`set_view_state`)."""
        cam = self.plotter.renderer.GetActiveCamera()
        s = self.session
        return {"mode": s.mode, "light": list(s.light), "only_edited": s.only_edited, "overlay": self.overlay,
                "camera": {"position": list(cam.GetPosition()), "focal_point": list(cam.GetFocalPoint()),
                           "view_up": list(cam.GetViewUp()), "parallel_scale": cam.GetParallelScale(),
                           "parallel": bool(cam.GetParallelProjection()), "view_angle": cam.GetViewAngle()}}

    def set_view_state(self, state: dict) -> None:
        """Restore :meth:`view_state` (unknown or bad entries are ignored)."""
        s = self.session
        try:
            if state.get("mode") in ("overview", "edit", "height", "wrinkles"):
                s.set_mode(state["mode"])
            if "light" in state:
                s.set_light(tuple(float(v) for v in state["light"]))
            if "only_edited" in state:
                s.set_only_edited(bool(state["only_edited"]))
            if "overlay" in state:
                self.set_overlay(bool(state["overlay"]))
            c = state.get("camera")
            if isinstance(c, dict):
                cam = self.plotter.renderer.GetActiveCamera()
                cam.SetParallelProjection(bool(c.get("parallel", True)))
                cam.SetPosition(*map(float, c["position"]))
                cam.SetFocalPoint(*map(float, c["focal_point"]))
                cam.SetViewUp(*map(float, c["view_up"]))
                cam.SetParallelScale(float(c["parallel_scale"]))
                cam.SetViewAngle(float(c.get("view_angle", 30.0)))
                self.plotter.renderer.ResetCameraClippingRange()
        except (KeyError, TypeError, ValueError):
            pass
        self.update_selection()
        self.render()

    def set_overlay(self, on: bool) -> None:
        """Edit vectors mode over the wrinkles (``True``) or over the white mesh."""
        self.overlay = bool(on)
        self._apply_mode()
        self.render()

    def _apply_mode(self) -> None:
        a = self.actors
        if a is None:
            return
        a.set_mode(self.session.mode)
        if self.session.mode == "edit" and self.overlay:
            a.actors["edit_mesh"].SetVisibility(False)
            a.actors[f"wrinkles_{a.shading.lighting}"].SetVisibility(True)

    def _pick_actor(self) -> Any:
        a = self.actors
        if self.overlay and self.session.mode == "edit":
            return a.actors[f"wrinkles_{a.shading.lighting}"]
        return a.actors["edit_mesh"]

    # -- session events -----------------------------------------------------------------------
    def on_event(self, ev: SessionEvent) -> None:
        s = self.session
        if "mesh" in ev or "projection" in ev:
            self.rebuild()
            if "mesh" in ev:
                self.reset_camera()
        elif self.actors is not None:
            if "shading" in ev:
                self.actors.set_shading(s.project.shading)
            if "view" in ev:
                self.actors.set_only_edited(s.only_edited)
                self.actors.set_light(s.light)
            if "view" in ev or "shading" in ev:
                self._apply_mode()
        if "mesh" in ev or "projection" in ev:
            self._apply_mode()
        if ev.sections & {"constraints", "selection", "view", "mesh", "projection"}:
            self.update_selection()
        self.render()

    def render(self) -> None:
        """Render soon: the changes of one pass of the event loop (a mouse move and a worker
        result, say) share one frame, which on llvmpipe costs tens of milliseconds."""
        if not self._render_pending:
            self._render_pending = True
            QTimer.singleShot(0, self.flush)

    def flush(self) -> None:
        """Render now if a render is pending (then the pending one is done)."""
        if self._render_pending:
            self.render_now()

    def render_now(self) -> None:
        """Render at once."""
        self._render_pending = False
        if self.actors is None:
            return
        self.plotter.renderer.ResetCameraClippingRange()
        self.plotter.render()

    # -- results ------------------------------------------------------------------------------
    def apply_result(self, r: JobResult) -> None:
        """Show a worker result: the fields as glyphs; the normal map and height field."""
        a = self.actors
        if a is None:
            return
        self.set_fields(r.fields)
        if r.normal_map is not None:
            if r.normal_image is not None:
                a.scene.normal_map = r.normal_map
                a.normal_texture.SetInputData(r.normal_image)
                a.normal_texture.Modified()
                a.scene.height = r.height_map
                a.height_texture.SetInputData(r.height_image)
                a.height_texture.Modified()
            else:
                a.set_normal_map(r.normal_map)
                a.set_height(r.height_map)
            self.maps_shape = r.normal_map.shape[:2]
        self.last_result = r
        self.render()

    def set_fields(self, fields: DirectionFields) -> None:
        """Show ``fields`` as the glyphs of Edit vectors mode."""
        if self.actors is None:
            return
        s = self.session
        edited = np.zeros(s.mesh.n_vertices, dtype=bool)
        edited[[c.vertex for c in s.project.constraints]] = True
        self.fields = fields
        self.actors.set_glyphs(s.mesh.V, fields.d1, fields.d2, edited)
        # the selected vertex's handles follow the new fields (after an undo, say, an unedited
        # vertex's vectors are the interpolated ones, which the new result brings)
        self.update_selection()

    # -- the selected vertex ------------------------------------------------------------------
    @property
    def glyph_scale(self) -> float:
        sc = self.actors.scene.glyph_scale if self.actors is not None else None
        return float(sc) if sc else 1.5 * self.session.mesh.mean_edge_length()

    @property
    def handle_scale(self) -> float:
        """World length of a unit vector of the selected vertex: the glyphs' scale, or
        :data:`HANDLE_PX` screen pixels at the vertex when that is longer."""
        g = self.glyph_scale
        ren = self.plotter.renderer
        h = ren.GetSize()[1] or 1
        cam = ren.GetActiveCamera()
        if cam.GetParallelProjection():
            per_px = 2.0 * cam.GetParallelScale() / h
        else:
            p = self.session.mesh.V[self.session.selected] if self.session.selected is not None else cam.GetFocalPoint()
            dist = float(np.linalg.norm(np.asarray(cam.GetPosition()) - np.asarray(p)))
            per_px = 2.0 * dist * np.tan(np.radians(cam.GetViewAngle()) / 2.0) / h
        return max(g, HANDLE_PX * per_px)

    def selected_vectors(self) -> tuple[np.ndarray, np.ndarray]:
        """The selected vertex's vectors, from the fields on screen for an unedited vertex (never
        waits for an interpolation on the GUI thread)."""
        return self.session.vectors(fields=self.fields)

    def tips(self) -> tuple[np.ndarray, np.ndarray] | None:
        """World positions of the selected vertex's two tip handles (``None``: no selection)."""
        s = self.session
        if s.selected is None:
            return None
        p = s.mesh.V[s.selected]
        d1, d2 = self.selected_vectors()
        k = self.handle_scale
        return p + k * d1, p + k * d2

    def update_selection(self) -> None:
        s = self.session
        show = s.mode == "edit" and s.selected is not None
        if show:
            p = s.mesh.V[s.selected]
            t1, t2 = self.tips()  # type: ignore[misc]
            for key, t in (("d1", t1), ("d2", t2)):
                line = pv.Line(p, t)
                self._sel_pd[key].ShallowCopy(line)
            self._sel_pd["tip1"].ShallowCopy(pv.PolyData(np.array([t1])))
            self._sel_pd["tip2"].ShallowCopy(pv.PolyData(np.array([t2])))
            self._handle_scale = self.handle_scale
            self._sel_pd["vertex"].ShallowCopy(pv.PolyData(p[None, :]))
            for pd in self._sel_pd.values():
                pd.Modified()
        for a in self._sel_actors.values():
            a.SetVisibility(show)

    # -- mouse --------------------------------------------------------------------------------
    def display_of(self, point: np.ndarray) -> tuple[float, float]:
        x, y, _ = world_to_display(self.plotter.renderer, point)
        return x, y

    def grab_tip(self, x: int, y: int) -> int | None:
        t = self.tips()
        if t is None:
            return None
        dist = [np.hypot(*(np.array(self.display_of(p)) - (x, y))) for p in t]
        k = int(np.argmin(dist))
        if dist[k] > TIP_RADIUS_PX:
            return None
        self.active = k + 1
        return k + 1

    def drag_tip(self, which: int, x: int, y: int) -> None:
        s = self.session
        v = s.selected
        if v is None:
            return
        p0, p1 = display_ray(self.plotter.renderer, x, y)
        origin, normal = s.mesh.V[v], s.mesh.N[v]
        hit = ray_plane(p0, p1, origin, normal)
        if hit is None:
            return
        s.set_vector(v, which, tip_vector(hit, origin, normal, self.handle_scale), group=("drag", v, which),
                     fields=self.fields)

    def click(self, x: int, y: int) -> None:
        if self.actors is None:
            return
        sc = self.actors.scene
        v = pick_vertex(self.plotter.renderer, self._pick_actor(), x, y, sc.faces, sc.points,
                        self.vertex_map, self._picker)
        if v is not None:
            self.session.select(v)

    def light_at(self, x: int, y: int) -> None:
        w, h = self.plotter.render_window.GetSize()
        self.session.set_light(light_from_display(x, y, w, h))

    def _end_drag(self) -> None:
        self.session.seal()
        if self.on_drag_end is not None:
            self.on_drag_end()

    # -- keyboard -----------------------------------------------------------------------------
    def nudge(self, *, degrees: float = 0.0, magnitude: float = 0.0) -> bool:
        """Rotate the active vector of the selected vertex about its normal by ``degrees`` and/or
        change its magnitude by ``magnitude`` (clamped 0..2); one undo step per burst (see the
        module docs). ``False`` when no vertex is selected."""
        s = self.session
        v = s.selected
        if v is None or s.mode != "edit":
            return False
        which = self.active
        d = np.asarray(self.selected_vectors()[which - 1], float)
        n = s.mesh.N[v] / (np.linalg.norm(s.mesh.N[v]) or 1.0)
        m = float(np.linalg.norm(d))
        if m < 1e-9:  # no direction yet: start along a tangent
            e = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
            d, m = 1e-6 * e / np.linalg.norm(e), 1e-6
        if degrees:
            t = np.radians(degrees)
            d = d * np.cos(t) + np.cross(n, d) * np.sin(t) + n * (n @ d) * (1.0 - np.cos(t))
        if magnitude:
            new = min(max(m + magnitude, MAGNITUDE_RANGE[0]), MAGNITUDE_RANGE[1])
            d = d * (new / m)
        kind = "rotate" if degrees else "magnitude"
        what = "rotate" if degrees else "resize"
        s.set_vector(v, which, d, group=("nudge", v, which, kind), fields=self.fields,
                     name=f"{what} vector d{which} at vertex {v}")
        self._nudge_timer.start()
        return True

    def _end_nudge(self) -> None:
        self._nudge_timer.stop()
        self.session.seal()
        if self.on_drag_end is not None:
            self.on_drag_end()

    def key(self, key: int, modifiers: Any, auto_repeat: bool) -> bool:
        """A key press in the 3D view; ``True`` when it was ours."""
        fine = bool(modifiers & Qt.KeyboardModifier.ShiftModifier)
        step = 1.0 if fine else NUDGE_DEG
        K = Qt.Key
        if key in (K.Key_Up, K.Key_Down):
            self.active = 1 if key == K.Key_Up else 2
            return True
        if key in (K.Key_Left, K.Key_Right):
            return self.nudge(degrees=step if key == K.Key_Left else -step) or True
        if key in (K.Key_Plus, K.Key_Equal):
            return self.nudge(magnitude=NUDGE_MAG) or True
        if key in (K.Key_Minus, K.Key_Underscore):
            return self.nudge(magnitude=-NUDGE_MAG) or True
        if key in (K.Key_Delete, K.Key_Backspace):  # the selected vertex's edit, as one undo step
            if self.session.selected is not None and self.session.constraint() is not None:
                self.session.remove_constraint()
            return True
        return False

    def close(self) -> None:
        self._nudge_timer.stop()
        if self._camera_observer is not None:
            self._camera_observer[0].RemoveObserver(self._camera_observer[1])
            self._camera_observer = None
        if self.actors is not None:
            self.actors.remove()
            self.actors = None


class _KeyFilter(QObject):
    """Keys of the 3D view: the nudges of :meth:`SkinView.key`; every other key is kept from VTK
    (its own bindings, such as ``w`` for wireframe, would change the view behind the panel's back).
    Window shortcuts (1-4, Ctrl+Z ...) still work: Qt handles them before the key press."""

    def __init__(self, view: SkinView) -> None:
        super().__init__()
        self.view = view

    def eventFilter(self, obj: QObject, event: QEvent) -> bool:  # noqa: N802
        t = event.type()
        if t == QEvent.Type.KeyPress:
            self.view.key(event.key(), event.modifiers(), event.isAutoRepeat())
            return True
        if t == QEvent.Type.KeyRelease:
            if not event.isAutoRepeat() and self.view._nudge_timer.isActive():
                self.view._end_nudge()
            return True
        return False
