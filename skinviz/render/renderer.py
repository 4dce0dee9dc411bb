"""The off-screen renderer: :class:`SkinRenderer` (one render window showing a
:class:`~skinviz.render.arrays.SkinScene` through :class:`~skinviz.render.actors.SkinActors`, camera
placement, read-back) and the one-call wrappers :func:`render_image` and :func:`save_screenshot`."""
from __future__ import annotations

import math
import os
from typing import Any, Sequence

import numpy as np
from vtkmodules.util.numpy_support import vtk_to_numpy  # noqa: E402  (after actors: headless set-up)
from vtkmodules.vtkRenderingCore import vtkWindowToImageFilter

from skinviz.imageio import write_image
from skinviz.params import ShadingParams
from skinviz.render import shading as _sh
from skinviz.render.actors import SkinActors, pv
from skinviz.render.arrays import SkinScene
from skinviz.render.glsl import ShaderError

__all__ = ["SkinRenderer", "render_image", "save_screenshot"]


# --- The off-screen renderer ---------------------------------------------------------------------


class SkinRenderer:
    """One off-screen render window showing a :class:`SkinScene` (reuse it for many frames).

    Parameters
    ----------
    scene : SkinScene
    size : (width, height)
        Image size in pixels.
    background : RGB in [0, 1]
    plotter : pyvista.Plotter, optional
        Draw into this plotter instead of a new off-screen one (it is then not closed by
        :meth:`close`).
    **actor_options
        Passed to :class:`SkinActors` (mode, shading, light, only_edited, brdf1, brdf2, mipmap,
        overview_shading, lafortune_lut, vertex_size, glyph_width, output, anisotropy).

    Examples
    --------
    >>> with SkinRenderer(scene, size=(1024, 768)) as r:       # doctest: +SKIP
    ...     r.set_view(azimuth=30, elevation=10)
    ...     img = r.render()                                    # (768, 1024, 3) uint8
    """

    def __init__(
        self,
        scene: SkinScene,
        *,
        size: tuple[int, int] = (1024, 768),
        background: Sequence[float] = (0.0, 0.0, 0.0),
        plotter: Any = None,
        **actor_options: Any,
    ) -> None:
        w, h = (int(size[0]), int(size[1]))
        if w < 1 or h < 1:
            raise ValueError(f"size = {size!r} must be two positive integers (width, height)")
        self._own_plotter = plotter is None
        if plotter is None:
            plotter = pv.Plotter(off_screen=True, window_size=[w, h], lighting="none")
        self.plotter = plotter
        self.render_window = plotter.render_window
        self.render_window.SetMultiSamples(0)  # no MSAA: exact, deterministic pixels
        self.renderer = plotter.renderer
        self.renderer.SetBackground(*background)
        self.renderer.SetUseFXAA(False)
        self.actors = SkinActors(plotter, scene, **actor_options)
        self.scene = scene
        self._view = (0.0, 0.0)
        self._parallel = True
        self._zoom = 1.0
        self.set_view()

    # delegate the state setters
    def set_mode(self, mode: str) -> None:
        self.actors.set_mode(mode)

    def set_shading(self, shading: ShadingParams) -> None:
        self.actors.set_shading(shading)

    def set_light(self, light: Sequence[float]) -> None:
        self.actors.set_light(light)

    def set_only_edited(self, only_edited: bool) -> None:
        self.actors.set_only_edited(only_edited)

    def set_normal_map(self, normal_map: np.ndarray | None) -> None:
        self.actors.set_normal_map(normal_map)

    def set_height(self, height: np.ndarray | None) -> None:
        self.actors.set_height(height)

    def set_brdf(self, brdf1: Any = None, brdf2: Any = None) -> None:
        self.actors.set_brdf(brdf1, brdf2)

    @property
    def size(self) -> tuple[int, int]:
        w, h = self.render_window.GetSize()
        return int(w), int(h)

    def set_size(self, size: tuple[int, int]) -> None:
        self.render_window.SetSize(int(size[0]), int(size[1]))
        self.set_view(self._view, parallel=self._parallel, zoom=self._zoom)

    def set_view(
        self, view: tuple[float, float] = (0.0, 0.0), *, parallel: bool = True, zoom: float = 1.0
    ) -> None:
        """Place the camera: ``view = (azimuth, elevation)`` in degrees about the scene's centre.

        ``(0, 0)`` looks along ``-z`` with ``+y`` up (the thesis's view direction ``(0, 0, 1)``).
        Azimuth turns the eye about ``+y`` towards ``+x``, elevation raises it towards ``+y``. The
        camera frames the mesh's projected extent with a 5 % margin, divided by ``zoom``.
        ``parallel``: orthographic projection (the thesis's) or a 30-degree perspective.
        """
        az, el = (math.radians(float(view[0])), math.radians(float(view[1])))
        self._view, self._parallel, self._zoom = (float(view[0]), float(view[1])), bool(parallel), float(zoom)
        d = np.array([math.cos(el) * math.sin(az), math.sin(el), math.cos(el) * math.cos(az)])
        up = np.array([-math.sin(el) * math.sin(az), math.cos(el), -math.sin(el) * math.cos(az)])
        right = np.cross(up, d)
        pts = self.scene.points
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        c = 0.5 * (lo + hi)
        rel = pts - c
        x, y, z = rel @ right, rel @ up, rel @ d
        w, h = self.size
        aspect = w / h
        half = max(0.5 * (y.max() - y.min()), 0.5 * (x.max() - x.min()) / aspect, 1e-9) * 1.05 / self._zoom
        centre = c + right * 0.5 * (x.max() + x.min()) + up * 0.5 * (y.max() + y.min())
        depth = float(z.max() - z.min()) + 1e-9
        cam = self.renderer.GetActiveCamera()
        cam.SetParallelProjection(self._parallel)
        cam.SetViewAngle(30.0)
        if self._parallel:
            dist = float(z.max()) + depth + half
        else:
            dist = half / math.tan(math.radians(15.0)) + float(z.max())
        cam.SetFocalPoint(*centre)
        cam.SetPosition(*(centre + dist * d))
        cam.SetViewUp(*up)
        cam.SetParallelScale(half)
        self.renderer.ResetCameraClippingRange()

    def render(self) -> np.ndarray:
        """Draw one frame and return it, ``(H, W, 3) uint8``, row 0 at the top.

        Raises
        ------
        ShaderError
            VTK reported an error (a GLSL compile error, for one) instead of drawing.
        """
        self._draw()
        grab = vtkWindowToImageFilter()
        grab.SetInput(self.render_window)
        grab.SetInputBufferTypeToRGB()
        grab.ReadFrontBufferOff()
        grab.ShouldRerenderOff()
        grab.Update()
        out = grab.GetOutput()
        w, h, _ = out.GetDimensions()
        img = vtk_to_numpy(out.GetPointData().GetScalars()).reshape(h, w, -1)[::-1, :, :3]
        return np.ascontiguousarray(img, dtype=np.uint8)

    def _draw(self) -> None:
        self.renderer.ResetCameraClippingRange()
        with pv.VtkErrorCatcher(raise_errors=False, send_to_logging=False) as catcher:
            self.render_window.Render()
        errors = [str(e) for e in catcher.error_events]
        if errors:
            raise ShaderError("VTK failed to render:\n" + "\n".join(errors))

    def draw(self) -> None:
        """Draw one frame and wait for it to finish, without reading it back (benchmarks)."""
        self._draw()
        self.render_window.WaitForCompletion()

    def screenshot(self, path: str | os.PathLike[str]) -> np.ndarray:
        """Render, write the image to ``path`` (format from the extension, via OpenImageIO or VTK's
        PNG writer), and return it."""
        img = self.render()
        write_image(path, img, "uint8")
        return img

    def close(self) -> None:
        """Release the window (only one this renderer opened)."""
        if self._own_plotter and self.plotter is not None:
            self.plotter.close()
            self.plotter = None

    def __enter__(self) -> "SkinRenderer":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()



# --- One-call wrappers -------------------------------------------------------------------------------


def render_image(
    scene: SkinScene,
    *,
    mode: str = "wrinkles",
    shading: ShadingParams = ShadingParams(),
    size: tuple[int, int] = (1024, 768),
    light: Sequence[float] = (0.0, 0.0, 1.0),
    view: tuple[float, float] = (0.0, 0.0),
    parallel: bool = True,
    only_edited: bool = False,
    zoom: float = 1.0,
    background: Sequence[float] = (0.0, 0.0, 0.0),
    brdf1: _sh.LafortuneBRDF | str | os.PathLike[str] | None = None,
    brdf2: _sh.KelemenSkinBRDF | None = None,
    output: str = "srgb",
    mipmap: bool = False,
) -> np.ndarray:
    """Render ``scene`` off-screen once and return the image, ``(H, W, 3) uint8`` (row 0 at the top).

    ``view`` is ``(azimuth, elevation)`` in degrees, ``light`` the direction towards the parallel
    light in view space; ``brdf1`` may be a Lafortune JSON file; ``output``: ``'srgb'`` (display
    colours, the default) or ``'linear'`` (:mod:`skinviz.render.colour`); ``mipmap``: prefiltered
    sampling of the maps (see :class:`~skinviz.render.actors.SkinActors`). For many frames keep a
    :class:`SkinRenderer` instead (the first frame of a window costs about half a second).
    """
    if brdf1 is not None and not isinstance(brdf1, _sh.LafortuneBRDF):
        brdf1 = _sh.load_lafortune(brdf1)
    with SkinRenderer(
        scene, size=size, background=background, mode=mode, shading=shading, light=light,
        only_edited=only_edited, brdf1=brdf1, brdf2=brdf2, output=output, mipmap=mipmap,
    ) as r:
        r.set_view(view, parallel=parallel, zoom=zoom)
        return r.render()


def save_screenshot(path: str | os.PathLike[str], scene: SkinScene, **options: Any) -> np.ndarray:
    """:func:`render_image` and write the image to ``path`` (PNG, TIFF, EXR, ... by extension)."""
    img = render_image(scene, **options)
    write_image(path, img, "uint8")
    return img
