"""The Python API: open a part, generate its wrinkles, look at them, render and export them.

::

    import skinviz

    s = skinviz.open("hand", scale=1.2, resolution=512)   # a part, preset, project or mesh file
    s.generate()                                          # the wrinkle maps (cached)
    s.maps.height                                         # (H, W) float32 NumPy array
    img = s.render(view=(30, 10), zoom=2)                 # shows itself in a notebook
    np.asarray(img)                                       # (768, 1024, 3) uint8
    s.export("hand.glb")                                  # glTF binary (or .obj)
    s.plot()                                              # interactive 3D view (skinviz[jupyter])

:func:`open` takes what the command line takes: a target as ``skinviz render`` does, ``units=`` as
``--units``, and parameters as keywords under the names ``--set`` uses, a field name unique to one
section (``scale``, ``resolution``, ``seed``, ``bump``, ``lighting`` ...) or, through
``set={"furrows.method": "surface"}``, a dotted ``section.field``. They go through the same
validation as ``--set``, so a bad name or value raises the same
:class:`~skinviz.params.ParameterError`. ``skinviz params`` lists every parameter.

Importing this module loads neither VTK nor Qt: :meth:`Skin.render`, :meth:`Skin.plot` and
:meth:`Skin.export` import the renderer when called. Every computation runs with BLAS on one
thread (:mod:`skinviz.blas`), and the process's thread pools are as they were afterwards.
"""
from __future__ import annotations

import html
import math
import os
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from skinviz.blas import single_blas
from skinviz.errors import SkinvizError
from skinviz.params import DISPLAY_MODES, LIGHTING_MODELS, RENDER_SIZE_RANGE, RENDER_ZOOM_RANGE, ParameterError
from skinviz.pipeline import Pipeline
from skinviz.project import Project, open_target, save_project
from skinviz.settings import apply_values, with_units

__all__ = ["open", "Skin", "Maps", "Image"]

JUPYTER_EXTRA = "pip install 'skinviz[jupyter]'"


def _value(v: Any) -> Any:
    """A Python value as the parameter classes keep it: lists become tuples."""
    if isinstance(v, (list, tuple)):
        return tuple(_value(x) for x in v)
    if isinstance(v, np.generic):
        return v.item()
    return v


def _apply(project: Project, params: Mapping[str, Any], what: str) -> Project:
    return apply_values(project, ((k, _value(v), k) for k, v in params.items()), what)


def open(source: str | os.PathLike[str] | Project, *, units: str | None = None,
         set: Mapping[str, Any] | None = None, **params: Any) -> "Skin":
    """Open a body part, preset, project file or mesh file, with parameter overrides.

    Parameters
    ----------
    source : str, path or Project
        A bundled part (``hand``, ``foot``, ``arm``: their preset projects), a preset
        (``forearm-adult``, ``forearm-child``), a project file (``.json``), a mesh file (``.obj``
        ``.off`` ``.ply`` ``.stl`` ``.vtk`` ``.vtp``) or a :class:`~skinviz.project.Project`.
    units : str, optional
        Length units of a mesh file (``mm``, ``cm``, ``m``, ``in``, ``unitless``), as ``--units``.
    set : mapping, optional
        Parameters by full dotted name, ``{"furrows.scale": 1.2, "projection.kind": "atlas"}``.
    **params
        Parameters by a name unique to one section, ``scale=1.2, resolution=512, seed=3``.

    Returns
    -------
    Skin

    Raises
    ------
    ProjectError, MeshError, ParameterError
        A source that cannot be read, or a parameter name or value that ``--set`` would refuse.
    """
    project = source if isinstance(source, Project) else open_target(source)
    if units is not None:
        project = with_units(project, units, "units")
    project = _apply(project, {**(set or {}), **params}, "skinviz.open")
    return Skin(project, source=str(source) if not isinstance(source, Project) else project.mesh_label)


class Image:
    """A rendered picture: NumPy reads it (``np.asarray(img)``: ``(H, W, 3)`` uint8, row 0 at the
    top), a notebook shows it (``_repr_png_``), :meth:`save` writes it."""

    def __init__(self, pixels: np.ndarray) -> None:
        a = np.ascontiguousarray(pixels)
        if a.dtype != np.uint8 or a.ndim != 3 or a.shape[2] not in (3, 4):
            raise ValueError(f"an Image holds (H, W, 3 or 4) uint8 pixels, not {a.dtype} {a.shape}")
        a.flags.writeable = False
        self.pixels = a

    @property
    def shape(self) -> tuple[int, ...]:
        return self.pixels.shape

    @property
    def size(self) -> tuple[int, int]:
        """``(width, height)`` in pixels."""
        return int(self.pixels.shape[1]), int(self.pixels.shape[0])

    def __array__(self, dtype: Any = None, copy: bool | None = None) -> np.ndarray:
        if copy is False and dtype not in (None, np.uint8):
            raise ValueError("an Image is uint8; converting it needs a copy")
        a = self.pixels if dtype is None else self.pixels.astype(dtype)
        return a.copy() if copy else a

    def _repr_png_(self) -> bytes:
        from skinviz.imageio import encode_image

        return encode_image(self.pixels, "png", "uint8")

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the image (PNG, JPEG, TIFF, EXR ... by the extension); returns the path."""
        from skinviz.imageio import write_image

        return write_image(path, self.pixels, "uint8")

    def __repr__(self) -> str:
        w, h = self.size
        return f"<skinviz.Image {w}x{h}, {self.pixels.shape[2]} channels>"


class Maps:
    """The wrinkle maps of one generate, as NumPy arrays on the texel grid (row 0 at the top).

    Attributes
    ----------
    height : (H, W) float32
        The height field in [0, 1] (1: the skin surface, lower: a furrow), with noise.
    height0 : (H, W) float32
        The same without noise.
    normal : (H, W, 3) float32
        Perturbed unit normals in the texture frame.
    faceid : (H, W) int32
        The mesh triangle under each texel, -1 outside the layout.
    stats, timings : dict
        The rasterizer's counts and the stages' times (s).
    texel_size : float
        The texel's size in mm.
    """

    def __init__(self, maps: Any, texel_size: float, object_normal: Callable[[], np.ndarray]) -> None:
        self._maps = maps
        self.height: np.ndarray = maps.height
        self.height0: np.ndarray = maps.height0
        self.normal: np.ndarray = maps.normal
        self.faceid: np.ndarray = maps.faceid
        self.stats: dict = maps.stats
        self.timings: dict = maps.timings
        self.texel_size = float(texel_size)
        self._object_normal = object_normal

    @property
    def tangent_normal(self) -> np.ndarray:
        """(H, W, 3) float32 tangent-space normal map (what ``export`` writes), made on first use."""
        return self._maps.tangent_normal

    @property
    def object_normal(self) -> np.ndarray:
        """(H, W, 3) float32 perturbed normals in object space (what the renderer samples)."""
        return self._object_normal()

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)`` texels."""
        return tuple(self.height.shape)  # type: ignore[return-value]

    def image(self, name: str = "height") -> Image:
        """A picture of one map: ``height`` / ``height0`` (grey, white = skin surface) or ``normal``."""
        if name in ("height", "height0"):
            g = (np.clip(getattr(self, name), 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
            return Image(np.repeat(g[:, :, None], 3, axis=2))
        if name == "normal":
            return Image((np.clip(self.normal * 0.5 + 0.5, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8))
        raise ParameterError(f"Maps.image({name!r}): expected height, height0 or normal")

    def _repr_png_(self) -> bytes:
        return self.image("height")._repr_png_()

    def __repr__(self) -> str:
        h, w = self.shape
        return f"<skinviz.Maps {w}x{h} texels of {self.texel_size:.4g} mm, {self.stats.get('furrows', '?')} furrows>"


def _finite(values: Sequence[float], n: int, what: str) -> tuple[float, ...]:
    try:
        out = tuple(float(v) for v in values)
    except (TypeError, ValueError):
        out = ()
    if len(out) != n or not all(math.isfinite(v) for v in out):
        raise ParameterError(f"{what} = {values!r}: expected {n} finite numbers")
    return out


class Skin:
    """One project and its computed stages (a :class:`~skinviz.pipeline.Pipeline`); see :func:`open`.

    Parameters
    ----------
    project : Project
    source : str
        What it was opened from (shown in its summary).
    """

    def __init__(self, project: Project, *, source: str = "") -> None:
        self.source = source or project.mesh_label
        with single_blas():
            self.pipeline = Pipeline(project, reuse_buffers=False)  # maps a user keeps stay as they are

    # -- the project -----------------------------------------------------------------------------
    @property
    def project(self) -> Project:
        """The :class:`~skinviz.project.Project` (every parameter, the edited vectors)."""
        return self.pipeline.project

    @property
    def mesh(self):
        """The triangle mesh (:class:`~skinviz.geometry.mesh.Mesh`: ``V`` (n, 3) mm, ``F`` (m, 3))."""
        with single_blas():
            return self.pipeline.mesh

    def set(self, set: Mapping[str, Any] | None = None, **params: Any) -> "Skin":
        """Change parameters as :func:`open` takes them (``s.set(scale=1.3)``); only the stages
        after the change run again. Returns ``self``."""
        self.pipeline.update(_apply(self.project, {**(set or {}), **params}, "Skin.set"))
        return self

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the project file (``.json``), which ``skinviz`` and :func:`open` read back."""
        return save_project(self.project, path)

    # -- results ---------------------------------------------------------------------------------
    def generate(self) -> Maps:
        """Generate the wrinkle maps (or give the cached ones when nothing changed)."""
        pipe = self.pipeline
        with single_blas():
            raw = pipe.maps()
            tex = pipe.texture()

        def object_normal() -> np.ndarray:
            with single_blas():
                return pipe.object_normals()

        return Maps(raw, tex.texel_size, object_normal)

    @property
    def maps(self) -> Maps:
        """The wrinkle maps (:meth:`generate` on first use)."""
        return self.generate()

    @property
    def fields(self):
        """Both direction fields at every vertex (``d1``, ``d2``: (n, 3) float64)."""
        with single_blas():
            return self.pipeline.fields()

    def render(self, *, view: Sequence[float] = (0.0, 0.0), zoom: float = 1.0,
               size: Sequence[int] = (1024, 768), mode: str = "wrinkles", lighting: str | None = None,
               light: Sequence[float] = (0.0, 0.0, 1.0), perspective: bool = False,
               only_edited: bool = False, prefilter: bool = False) -> Image:
        """Render one view off-screen, as ``skinviz render`` does (the same options and defaults).

        Parameters
        ----------
        view : (azimuth, elevation)
            Camera angles in degrees; ``(0, 0)`` looks along -z with +y up.
        zoom : float
            Camera zoom (1: the part fills the frame with a 5 % margin).
        size : (width, height)
            Image size in pixels.
        mode : str
            ``wrinkles``, ``height``, ``overview`` or ``edit`` (the desktop app's display modes).
        lighting : str, optional
            ``blinn``, ``brdf1`` or ``brdf2`` (default: the project's shading).
        light : (x, y, z)
            Direction towards the light in view space.
        perspective, only_edited : bool
            A perspective camera; in ``edit`` mode, only the edited vectors.
        prefilter : bool
            Prefiltered maps, as ``--prefilter``: mipmaps, and the spread of the normals under a
            pixel widening the highlight, so the look does not change with the texture resolution.

        Returns
        -------
        Image
            ``(height, width, 3)`` uint8 through ``np.asarray``.
        """
        opts = self._render_options(view, zoom, size, mode, lighting, light)
        render_image = _renderer().render_image
        with single_blas():
            scene = self.pipeline.scene(wrinkles=mode in ("wrinkles", "height"))
            return Image(render_image(scene, parallel=not perspective, only_edited=bool(only_edited),
                                      mipmap=bool(prefilter), **opts))

    def _render_options(self, view, zoom, size, mode, lighting, light) -> dict[str, Any]:
        if mode not in DISPLAY_MODES:
            raise ParameterError(f"mode = {mode!r}: expected one of {', '.join(DISPLAY_MODES)}")
        if lighting is not None and lighting not in LIGHTING_MODELS:
            raise ParameterError(f"lighting = {lighting!r}: expected one of {', '.join(LIGHTING_MODELS)}")
        w, h = _finite(size, 2, "size")
        lo, hi = RENDER_SIZE_RANGE
        if not (w == int(w) and h == int(h) and lo <= w <= hi and lo <= h <= hi):
            raise ParameterError(f"size = {size!r}: width and height must be whole numbers from {lo} to {hi}")
        zlo, zhi = RENDER_ZOOM_RANGE
        if not (isinstance(zoom, (int, float)) and math.isfinite(zoom) and zlo <= zoom <= zhi):
            raise ParameterError(f"zoom = {zoom!r}: expected a number from {zlo:g} to {zhi:g}")
        lt = _finite(light, 3, "light")
        if math.hypot(*lt) < 1e-12:
            raise ParameterError(f"light = {light!r}: expected a non-zero direction")
        shading = self.project.shading if lighting is None else self.project.shading.replace(lighting=lighting)
        return {"view": _finite(view, 2, "view"), "zoom": float(zoom), "size": (int(w), int(h)), "mode": mode,
                "shading": shading, "light": lt}

    def export(self, path: str | os.PathLike[str], *, units: str = "m") -> list[Path]:
        """Write the wrinkled part for other programs, as ``skinviz export``: ``NAME.glb`` (glTF 2.0
        binary) or ``NAME.obj`` (OBJ + MTL + maps), each with the height in metres beside it
        (``NAME_height_m.exr``, ``NAME_maps.json``). A planar layout is exported on the atlas.
        ``units`` are an OBJ's position units (``"m"`` or ``"mm"``, as ``--obj-units``; glTF is
        always in metres). Returns the files written."""
        from skinviz.export import check_export_path, export_pipeline, exportable

        check_export_path(path)
        project, _note = exportable(self.project)
        pipe = self.pipeline if project == self.project else Pipeline(project, mesh=self.mesh, reuse_buffers=False)
        with single_blas():
            return export_pipeline(pipe, path, units=units)

    def plot(self, *, mode: str = "wrinkles", view: Sequence[float] = (0.0, 0.0), zoom: float = 1.0,
             size: Sequence[int] = (800, 600), lighting: str | None = None, light: Sequence[float] = (0.0, 0.0, 1.0),
             show: bool = True, jupyter_backend: str = "trame", off_screen: bool | None = None) -> Any:
        """An interactive 3D view (PyVista) with the same shading as :meth:`render`.

        In Jupyter the view is served by trame (``pip install 'skinviz[jupyter]'``). ``show=False``
        returns the :class:`pyvista.Plotter` instead of showing it (``off_screen=True``: for
        screenshots without a window).
        """
        opts = self._render_options(view, zoom, size, mode, lighting, light)
        SkinRenderer = _renderer().SkinRenderer
        if show and jupyter_backend in ("trame", "server", "client") and _in_notebook():
            _require_trame()
        import pyvista as pv

        with single_blas():
            scene = self.pipeline.scene(wrinkles=mode in ("wrinkles", "height"))
        plotter = pv.Plotter(off_screen=bool(off_screen), window_size=list(opts["size"]), lighting="none")
        r = SkinRenderer(scene, size=opts["size"], plotter=plotter, mode=mode, shading=opts["shading"],
                         light=opts["light"])
        r.set_view(opts["view"], zoom=opts["zoom"])
        plotter.camera_set = True  # PyVista would reset the camera on the first draw
        plotter._skinviz_renderer = r  # keeps the actors' state alive with the plotter
        if not show:
            return plotter
        return plotter.show(jupyter_backend=jupyter_backend if _in_notebook() else None)

    # -- summaries -------------------------------------------------------------------------------
    def _summary(self) -> list[tuple[str, str]]:
        p = self.project
        units = p.mesh.units if p.mesh.units != "unitless" else f"unitless ({p.mesh.unit_mm:g} mm per unit)"
        rows = [("mesh", p.mesh_label), ("units", units)]
        if "mesh" in self.pipeline._cache:
            m = self.pipeline.mesh
            rows.append(("size", f"{m.n_vertices} vertices, {m.n_faces} triangles"))
        f = p.furrows
        rows += [("projection", f"{p.projection.kind}, {p.projection.resolution} texels"),
                 ("interpolation", p.interpolation.method), ("edited vertices", str(len(p.constraints))),
                 ("furrows", f"{f.method}, scale {f.scale:g}, bump {f.bump:g}, noise {f.noise:g}, seed {f.seed}"),
                 ("shading", p.shading.lighting)]
        return rows

    def __repr__(self) -> str:
        return f"<skinviz.Skin {self.source!r}: " + "; ".join(f"{k} {v}" for k, v in self._summary()[1:]) + ">"

    def _repr_html_(self) -> str:
        rows = "".join(f"<tr><th style='text-align:left'>{html.escape(k)}</th><td style='text-align:left'>"
                       f"{html.escape(v)}</td></tr>" for k, v in self._summary())
        return f"<b>skinviz.Skin</b> {html.escape(self.source)}<table>{rows}</table>"


def _renderer():
    """:mod:`skinviz.render.renderer`, imported without the progress-bar warning that PyVista's
    import of ``tqdm.auto`` gives in a notebook without ipywidgets."""
    import warnings

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="IProgress not found")
        from skinviz.render import renderer
    return renderer


def _in_notebook() -> bool:
    """Whether this runs in a Jupyter kernel (IPython's ZMQ shell)."""
    import sys

    ip = sys.modules.get("IPython")
    shell = ip.get_ipython() if ip is not None and hasattr(ip, "get_ipython") else None
    return type(shell).__name__ == "ZMQInteractiveShell"


def _require_trame() -> None:
    """Raise a clear error when PyVista's Jupyter backend (trame) is not installed."""
    import importlib.util

    import pyvista

    needed = ["trame", "trame_vtk", "trame_vuetify", "ipywidgets"]
    try:
        if tuple(int(x) for x in pyvista.__version__.split(".")[:2]) >= (0, 49):
            needed.append("trame_pyvista")  # where PyVista 0.49 and later keep their trame backend
    except ValueError:
        pass
    missing = [m for m in needed if importlib.util.find_spec(m) is None]
    if missing:
        raise SkinvizError(f"Skin.plot() in Jupyter needs {', '.join(missing)}: {JUPYTER_EXTRA}; or pass"
                           " jupyter_backend='static' for a still picture")
