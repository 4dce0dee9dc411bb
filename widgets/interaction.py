"""The mouse of thesis sec. 5.1: rotate, light, pick a vertex, drag a vector tip.

* Left drag rotates (VTK's trackball camera: the mesh turns under a fixed view and light).
* Right drag moves the light: the direction towards the light points at the mouse on a virtual
  hemisphere over the view (the centre of the view is ``(0, 0, 1)``, towards the viewer).
* In Edit vectors mode a left *click* (press and release within :data:`CLICK_SLOP` pixels) picks the
  mesh (``vtkCellPicker`` on the edit mesh actor) and selects the nearest vertex of the picked
  triangle; a left press on the tip handle of one of the selected vertex's vectors drags it: the
  mouse ray is intersected with the vertex's tangent plane and the vector runs from the vertex to
  that point, its magnitude clamped to 0..2.
* The wheel zooms about the point under the cursor (:func:`zoom_at`), not the view's centre.

The geometry helpers are plain functions of arrays, testable without a window. The style is a
``vtkInteractorStyleTrackballCamera`` whose press/move/release events are observed *on the style*:
VTK then skips the style's own handlers, and ours call them only when the event is a rotation.
"""
from __future__ import annotations

import math
from typing import Any, Callable, Sequence

import numpy as np
from vtkmodules.vtkInteractionStyle import vtkInteractorStyleTrackballCamera
from vtkmodules.vtkRenderingCore import vtkCellPicker

from skinviz.params import MAGNITUDE_RANGE

__all__ = [
    "CLICK_SLOP",
    "TIP_RADIUS_PX",
    "world_to_display",
    "display_ray",
    "ray_plane",
    "tip_vector",
    "light_from_display",
    "pick_vertex",
    "zoom_at",
    "WHEEL_ZOOM",
    "SkinInteractorStyle",
]

#: A press and release closer than this (pixels) is a click, not a rotation.
CLICK_SLOP = 3
#: A press within this many pixels of a tip handle grabs it.
TIP_RADIUS_PX = 12.0
#: Zoom factor of one wheel click.
WHEEL_ZOOM = 1.2


def world_to_display(renderer: Any, point: Sequence[float]) -> tuple[float, float, float]:
    """Display coordinates ``(x, y, z)`` of a world point (VTK's: ``y`` up from the bottom)."""
    renderer.SetWorldPoint(float(point[0]), float(point[1]), float(point[2]), 1.0)
    renderer.WorldToDisplay()
    x, y, z = renderer.GetDisplayPoint()
    return float(x), float(y), float(z)


def display_ray(renderer: Any, x: float, y: float) -> tuple[np.ndarray, np.ndarray]:
    """The world points under display ``(x, y)`` on the near and far clipping planes."""
    out = []
    for z in (0.0, 1.0):
        renderer.SetDisplayPoint(float(x), float(y), z)
        renderer.DisplayToWorld()
        w = np.array(renderer.GetWorldPoint(), dtype=np.float64)
        out.append(w[:3] / (w[3] if abs(w[3]) > 1e-300 else 1.0))
    return out[0], out[1]


def ray_plane(p0: np.ndarray, p1: np.ndarray, origin: np.ndarray, normal: np.ndarray) -> np.ndarray | None:
    """Where the line ``p0 -> p1`` meets the plane through ``origin`` with ``normal`` (``None`` when
    the line is (nearly) parallel to the plane)."""
    d = np.asarray(p1, float) - np.asarray(p0, float)
    n = np.asarray(normal, float)
    den = float(d @ n)
    if abs(den) < 1e-9 * (np.linalg.norm(d) * np.linalg.norm(n) + 1e-300):
        return None
    t = float((np.asarray(origin, float) - p0) @ n) / den
    return np.asarray(p0, float) + t * d


def tip_vector(hit: np.ndarray, origin: np.ndarray, normal: np.ndarray, scale: float) -> np.ndarray:
    """The vector whose glyph tip is at ``hit``: ``(hit - origin) / scale`` on the tangent plane,
    magnitude clamped to 0..2."""
    n = np.asarray(normal, float)
    n = n / (np.linalg.norm(n) or 1.0)
    d = (np.asarray(hit, float) - np.asarray(origin, float)) / float(scale)
    d = d - (d @ n) * n
    m = float(np.linalg.norm(d))
    hi = MAGNITUDE_RANGE[1]
    if m > hi:
        d *= hi / m * (1.0 - 1e-12)
    return d


def light_from_display(x: float, y: float, width: int, height: int) -> tuple[float, float, float]:
    """The direction towards the light (view space) for the mouse at display ``(x, y)``: a point
    on the unit hemisphere over the view, ``(0, 0, 1)`` at the centre, horizontal at the rim."""
    r = 0.5 * min(width, height) or 1.0
    u = (float(x) - 0.5 * width) / r
    v = (float(y) - 0.5 * height) / r
    q = u * u + v * v
    if q >= 1.0:
        s = math.sqrt(q)
        return (u / s * 0.999, v / s * 0.999, math.sqrt(1.0 - 0.999**2))
    return (u, v, math.sqrt(1.0 - q))


def zoom_at(renderer: Any, x: float, y: float, factor: float) -> None:
    """Zoom by ``factor`` (> 1: closer) keeping the point under display ``(x, y)`` (on the focal
    plane) where it is on screen."""
    cam = renderer.GetActiveCamera()

    def under_cursor() -> np.ndarray:
        _, _, z = world_to_display(renderer, cam.GetFocalPoint())
        renderer.SetDisplayPoint(float(x), float(y), z)
        renderer.DisplayToWorld()
        w = np.array(renderer.GetWorldPoint(), dtype=np.float64)
        return w[:3] / (w[3] if abs(w[3]) > 1e-300 else 1.0)

    before = under_cursor()
    if cam.GetParallelProjection():
        cam.SetParallelScale(cam.GetParallelScale() / float(factor))
    else:
        cam.Dolly(float(factor))
    shift = before - under_cursor()
    cam.SetFocalPoint(*(np.asarray(cam.GetFocalPoint()) + shift))
    cam.SetPosition(*(np.asarray(cam.GetPosition()) + shift))
    renderer.ResetCameraClippingRange()


def pick_vertex(renderer: Any, actor: Any, x: float, y: float, faces: np.ndarray, points: np.ndarray,
                vertex_map: np.ndarray | None = None, picker: vtkCellPicker | None = None) -> int | None:
    """The mesh vertex under display ``(x, y)``: pick a triangle of ``actor``, then take its corner
    nearest the picked point. ``faces``/``points`` are the actor's; ``vertex_map`` maps them to the
    mesh's vertices (texture-space seam duplicates). ``None`` when nothing is hit."""
    if picker is None:
        picker = vtkCellPicker()
        picker.SetTolerance(1e-4)
    picker.PickFromListOn()
    picker.InitializePickList()
    picker.AddPickList(actor)
    if not picker.Pick(float(x), float(y), 0.0, renderer):
        return None
    cell = picker.GetCellId()
    if cell < 0 or cell >= len(faces):
        return None
    pos = np.array(picker.GetPickPosition())
    corners = faces[cell]
    k = int(corners[np.argmin(np.linalg.norm(points[corners] - pos, axis=1))])
    return int(vertex_map[k]) if vertex_map is not None else k


class SkinInteractorStyle(vtkInteractorStyleTrackballCamera):
    """Trackball rotation plus the handlers of the module docs.

    The callbacks are supplied by the view: ``grab_tip(x, y) -> which | None`` (1, 2 or ``None``),
    ``drag_tip(which, x, y)``, ``end_drag()``, ``click(x, y)``, ``set_light(x, y)``,
    ``end_light()`` and ``edit_mode() -> bool``.
    """

    def __init__(self, *, grab_tip: Callable[[int, int], int | None], drag_tip: Callable[[int, int, int], None],
                 end_drag: Callable[[], None], click: Callable[[int, int], None],
                 set_light: Callable[[int, int], None], end_light: Callable[[], None],
                 edit_mode: Callable[[], bool]) -> None:
        super().__init__()
        self._cb = dict(grab_tip=grab_tip, drag_tip=drag_tip, end_drag=end_drag, click=click,
                        set_light=set_light, end_light=end_light, edit_mode=edit_mode)
        self.dragging: int | None = None
        self.lighting = False
        self._press: tuple[int, int] | None = None
        self._moved = False
        for event, handler in (("LeftButtonPressEvent", self._left_press),
                               ("LeftButtonReleaseEvent", self._left_release),
                               ("RightButtonPressEvent", self._right_press),
                               ("RightButtonReleaseEvent", self._right_release),
                               ("MouseMoveEvent", self._move),
                               ("MouseWheelForwardEvent", lambda *_: self._wheel(WHEEL_ZOOM)),
                               ("MouseWheelBackwardEvent", lambda *_: self._wheel(1.0 / WHEEL_ZOOM))):
            self.AddObserver(event, handler)

    def _pos(self) -> tuple[int, int]:
        x, y = self.GetInteractor().GetEventPosition()
        return int(x), int(y)

    def _wheel(self, factor: float) -> None:
        iren = self.GetInteractor()
        x, y = self._pos()
        self.FindPokedRenderer(x, y)
        ren = self.GetCurrentRenderer()
        if ren is None:
            return
        zoom_at(ren, x, y, factor)
        iren.Render()

    def _left_press(self, *_: Any) -> None:
        x, y = self._pos()
        if self._cb["edit_mode"]():
            which = self._cb["grab_tip"](x, y)
            if which is not None:
                self.dragging = which
                return
        self._press = (x, y)
        self._moved = False
        self.OnLeftButtonDown()

    def _left_release(self, *_: Any) -> None:
        if self.dragging is not None:
            self.dragging = None
            self._cb["end_drag"]()
            return
        self.OnLeftButtonUp()
        press, self._press = self._press, None
        if press is not None and not self._moved and self._cb["edit_mode"]():
            self._cb["click"](*press)

    def _right_press(self, *_: Any) -> None:
        self.lighting = True
        self._cb["set_light"](*self._pos())

    def _right_release(self, *_: Any) -> None:
        if self.lighting:
            self.lighting = False
            self._cb["end_light"]()

    def _move(self, *_: Any) -> None:
        x, y = self._pos()
        if self.dragging is not None:
            self._cb["drag_tip"](self.dragging, x, y)
            return
        if self.lighting:
            self._cb["set_light"](x, y)
            return
        if self._press is not None and max(abs(x - self._press[0]), abs(y - self._press[1])) > CLICK_SLOP:
            self._moved = True
        self.OnMouseMove()
