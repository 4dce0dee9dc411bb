"""The 3D view: the renderer's :class:`~skinviz.render.actors.SkinActors` inside a pyvistaqt
``QtInteractor``, the selected vertex's vectors with their tip handles, and the mouse.

The view reads the :class:`~skinviz.session.Session` and writes to it only through its methods
(select, set_vector, set_light, seal); the main window routes the session's events to
:meth:`SkinView.on_event`.
"""
from __future__ import annotations

from typing import Any, Callable

import numpy as np
import pyvista as pv
from PySide6.QtCore import QTimer
from vtkmodules.vtkRenderingCore import vtkActor, vtkCellPicker, vtkPolyDataMapper

from skinviz.geometry.fields import DirectionFields
from skinviz.render.actors import EDIT_D1_COLOR, EDIT_D2_COLOR, SkinActors
from skinviz.session import Session, SessionEvent

from skinviz.widgets.interaction import (TIP_RADIUS_PX, SkinInteractorStyle, display_ray, light_from_display, pick_vertex,
                          ray_plane, tip_vector, world_to_display)
from skinviz.widgets.worker import JobResult

__all__ = ["SkinView", "SELECTED_COLOR"]

#: The selected vertex's marker.
SELECTED_COLOR = (1.0, 0.85, 0.0)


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
        self._sel_pd = {k: pv.PolyData() for k in ("d1", "d2", "tips", "vertex")}
        self._sel_actors = {
            "d1": _actor(self._sel_pd["d1"], EDIT_D1_COLOR, line_width=4.0),
            "d2": _actor(self._sel_pd["d2"], EDIT_D2_COLOR, line_width=4.0),
            "tips": _actor(self._sel_pd["tips"], (1.0, 1.0, 1.0), point_size=11.0),
            "vertex": _actor(self._sel_pd["vertex"], SELECTED_COLOR, point_size=9.0),
        }
        self._sel_actors["tips"].GetProperty().SetRenderPointsAsSpheres(True)
        self._sel_actors["vertex"].GetProperty().SetRenderPointsAsSpheres(True)
        for name, a in self._sel_actors.items():
            plotter.add_actor(a, reset_camera=False, name=f"skinviz-selected-{name}", render=False)
        self.style = SkinInteractorStyle(
            grab_tip=self.grab_tip, drag_tip=self.drag_tip, end_drag=self._end_drag, click=self.click,
            set_light=self.light_at, end_light=self.session.seal, edit_mode=lambda: self.session.mode == "edit",
        )
        iren = getattr(plotter, "iren", None)
        if iren is not None:
            iren.interactor.SetInteractorStyle(self.style)
        self.rebuild()
        self.reset_camera()

    # -- building -----------------------------------------------------------------------------
    def rebuild(self) -> None:
        """New actors for the session's mesh and projection (textures empty until a result)."""
        s = self.session
        if self.actors is not None:
            self.actors.remove()
            self.actors = None
        fields = s.fields()
        scene = s.scene()
        self.vertex_map = np.asarray(s.pipeline.texture().vertex_map)
        self.actors = SkinActors(self.plotter, scene, mode=s.mode, shading=s.project.shading, light=s.light,
                                 only_edited=s.only_edited)
        self.fields = fields
        self.maps_shape = None
        self.last_result = None
        self.update_selection()

    def reset_camera(self) -> None:
        """The thesis's initial view: orthographic, looking along -z with +y up, the mesh framed."""
        cam = self.plotter.renderer.GetActiveCamera()
        pts = self.session.mesh.V
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        c = 0.5 * (lo + hi)
        size = hi - lo
        w, h = self.plotter.render_window.GetSize()
        aspect = (w / h) if h else 1.0
        half = max(0.5 * size[1], 0.5 * size[0] / aspect, 1e-9) * 1.05
        cam.SetParallelProjection(True)
        cam.SetFocalPoint(*c)
        cam.SetPosition(*(c + np.array([0.0, 0.0, float(size[2]) + 2 * half + 1.0])))
        cam.SetViewUp(0.0, 1.0, 0.0)
        cam.SetParallelScale(half)
        self.plotter.renderer.ResetCameraClippingRange()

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
                self.actors.set_mode(s.mode)
                self.actors.set_only_edited(s.only_edited)
                self.actors.set_light(s.light)
        if ev.sections & {"constraints", "selection", "view", "mesh", "projection"}:
            self.update_selection()
        self.render()

    def render(self) -> None:
        """Render soon: the changes of one pass of the event loop (a mouse move and a worker
        result, say) share one frame, which on llvmpipe costs tens of milliseconds."""
        if not self._render_pending:
            self._render_pending = True
            QTimer.singleShot(0, self.render_now)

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

    # -- the selected vertex ------------------------------------------------------------------
    @property
    def glyph_scale(self) -> float:
        sc = self.actors.scene.glyph_scale if self.actors is not None else None
        return float(sc) if sc else 1.5 * self.session.mesh.mean_edge_length()

    def tips(self) -> tuple[np.ndarray, np.ndarray] | None:
        """World positions of the selected vertex's two tip handles (``None``: no selection)."""
        s = self.session
        if s.selected is None:
            return None
        p = s.mesh.V[s.selected]
        d1, d2 = s.vectors()
        return p + self.glyph_scale * d1, p + self.glyph_scale * d2

    def update_selection(self) -> None:
        s = self.session
        show = s.mode == "edit" and s.selected is not None
        if show:
            p = s.mesh.V[s.selected]
            t1, t2 = self.tips()  # type: ignore[misc]
            for key, t in (("d1", t1), ("d2", t2)):
                line = pv.Line(p, t)
                self._sel_pd[key].ShallowCopy(line)
            self._sel_pd["tips"].ShallowCopy(pv.PolyData(np.array([t1, t2])))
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
        return k + 1 if dist[k] <= TIP_RADIUS_PX else None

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
        s.set_vector(v, which, tip_vector(hit, origin, normal, self.glyph_scale), group=("drag", v, which))

    def click(self, x: int, y: int) -> None:
        if self.actors is None:
            return
        sc = self.actors.scene
        v = pick_vertex(self.plotter.renderer, self.actors.actors["edit_mesh"], x, y, sc.faces, sc.points,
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

    def close(self) -> None:
        if self.actors is not None:
            self.actors.remove()
            self.actors = None
