"""The VTK actors of the four display modes of Bando (2001) sec. 5.1 (3), with custom GLSL shading.

Over 500 lines because it is one class, :class:`SkinActors`, the state machine of every display
mode's actors, textures, uniforms and shader variants, plus the small VTK helpers it alone uses.

Three layers, so that the desktop application can reuse the middle one inside a pyvistaqt
``QtInteractor``:

* :class:`SkinScene`: plain arrays (mesh, texture coordinates, normal map, height field, glyphs).
* :class:`SkinActors`: builds the VTK actors of every display mode for a scene and adds them to any
  ``pyvista.Plotter``-like object (``add_actor`` / ``remove_actor`` / ``renderer``); switching mode,
  lighting model, material, light direction, normal map or height field updates textures, uniforms
  and visibility without rebuilding the actors or recompiling shaders.
* :class:`SkinRenderer`: one off-screen plotter with its render window, camera placement from
  ``(azimuth, elevation)``, and :meth:`SkinRenderer.render` returning the image as an array;
  :func:`render_image` and :func:`save_screenshot` are one-call wrappers.

Shading
-------
Each lighting model is a GLSL function ``vec3 skinShade(vec3 N, vec3 L, vec3 V)`` in a file of its
own (``blinn.glsl``, ``lafortune.glsl``, ``kelemen.glsl``), inserted after ``//VTK::TCoord::Dec``
(after VTK's sampler declarations, so that a model may read a texture); the display mode's body
(``wrinkles.glsl``, ``overview.glsl``, ``height.glsl``) replaces ``//VTK::Light::Impl``. The maths
is that of :mod:`skinviz.render.shading`, whose functions are the reference the tests compare pixels with.
Material and light are uniforms. The shading is linear; the mode's body writes it through
``skinDisplay`` (``srgb.glsl``), which clamps and sRGB-encodes it for the display
(:mod:`skinviz.render.colour`; ``output='linear'`` leaves it unencoded).

BRDF1 (Lafortune) has two paths in the one shader. With the default orthographic camera the light
and view vectors are the same for every fragment (``L`` = the light uniform, ``V = (0, 0, 1)``, both
in view space), so ``L.V`` is constant and ``f_r(L, V)`` depends on the normal only through
``p = (N.L)(N.V)``, each lobe's argument ``Cxy (L.V - p) + Cz p`` being affine in ``p``.
:class:`SkinActors` tabulates ``f_r`` as a function of ``p`` over its whole range
``[(L.V - 1)/2, (L.V + 1)/2]`` (:func:`skinviz.render.shading.lafortune_table`, the NumPy reference
maths, :data:`~skinviz.render.shading.LAFORTUNE_TABLE_SIZE` nodes uniform in ``p``, i.e. in every lobe's
argument) into a float texture whenever the light or the BRDF changes, and the shader replaces
the lobes' 9 scalar ``pow`` by one linearly filtered texel lookup: exact up to the interpolation
between nodes. With a perspective camera ``V`` varies per fragment and the shader evaluates the
lobes analytically. Both paths are in ``lafortune.glsl``, chosen by a ``#define``: before each frame
(the renderer's ``StartEvent``) :class:`SkinActors` looks at the active camera, so a projection
set on the camera directly (the desktop app does) is followed too; each variant compiles once
(VTK caches programs by source). A branch on a uniform would keep one program, but llvmpipe
(Mesa 22) executes both sides of such a branch, which costs more than the ``pow`` it would save.
``lafortune_lut=False`` (or :meth:`SkinActors.set_lafortune_lut`) forces the analytic path.

Wrinkles mode samples the normal map per fragment (REPEAT wrap, so texture coordinates of
cylindrical seam triangles may exceed 1; prefiltered on request: mipmapped and trilinear, the
spread of the normals under a sample widening the specular lobe, see ``mipmap``), rotates it
with the model (VTK's ``normalMatrix``, the thesis's ``M n`` of sec. 5.3), and shades it with a
parallel light whose direction is given in view space (default ``(0, 0, 1)``, towards the
viewer). The view vector is ``(0, 0, 1)`` in view space for the default orthographic projection,
the direction to the eye otherwise.

Overview mode is the same shading (Blinn with the skin material, as in the thesis: the BRDFs are
for Wrinkles mode only) with the interpolated vertex normals. ``overview_shading='vtk'`` draws it
with VTK's own lighting instead (the benchmark's baseline).
"""
from __future__ import annotations

import math
import os
from typing import Any, Sequence

import numpy as np

from skinviz.params import DISPLAY_MODES, ShadingParams
from skinviz.render import _configure_headless
from skinviz.render import shading as _sh
from skinviz.render.arrays import SkinScene, _as
from skinviz.render.colour import OUTPUTS
from skinviz.render.glsl import _LIGHTING_GLSL, ShaderError, lafortune_glsl, load_glsl, output_glsl

_configure_headless()

import pyvista as pv  # noqa: E402
import vtkmodules.vtkRenderingOpenGL2  # noqa: E402,F401  (registers the OpenGL implementations)
from vtkmodules.util.numpy_support import numpy_to_vtk, numpy_to_vtkIdTypeArray  # noqa: E402
from vtkmodules.vtkCommonCore import vtkPoints  # noqa: E402
from vtkmodules.vtkCommonDataModel import vtkCellArray, vtkImageData, vtkPolyData  # noqa: E402
from vtkmodules.vtkRenderingCore import (  # noqa: E402
    vtkActor,
    vtkLight,
    vtkMapper,
    vtkPolyDataMapper,
    vtkTexture,
)

__all__ = ["MODES", "SkinActors", "EDIT_MESH_COLOR", "EDIT_VERTEX_COLOR", "EDIT_D1_COLOR", "EDIT_D2_COLOR",
           "ShaderError", "load_glsl"]

#: Display modes of sec. 5.1 (3).
MODES = DISPLAY_MODES

#: Colours of Edit vectors mode (sec. 5.1 (3)): mesh white, vertices blue, field 1 red, field 2 green.
EDIT_MESH_COLOR = (1.0, 1.0, 1.0)
EDIT_VERTEX_COLOR = (0.0, 0.0, 1.0)
EDIT_D1_COLOR = (1.0, 0.0, 0.0)
EDIT_D2_COLOR = (0.0, 1.0, 0.0)



# --- VTK helpers -------------------------------------------------------------------------------


def _triangles(points: np.ndarray, faces: np.ndarray) -> vtkPolyData:
    pd = vtkPolyData()
    pts = vtkPoints()
    pts.SetData(numpy_to_vtk(points, deep=True))
    pd.SetPoints(pts)
    cells = vtkCellArray()
    offsets = np.arange(0, 3 * len(faces) + 1, 3, dtype=np.int64)
    cells.SetData(numpy_to_vtkIdTypeArray(offsets, deep=True), numpy_to_vtkIdTypeArray(faces.ravel(), deep=True))
    pd.SetPolys(cells)
    return pd


def _float_image(arr: np.ndarray) -> vtkImageData:
    """A vtkImageData of a (H, W[, C]) float32 image whose row 0 is the top (largest t).

    Three channels are padded to four (RGBA32F): llvmpipe samples those faster than RGB32F.
    """
    arr = np.asarray(arr, dtype=np.float32)
    if arr.ndim == 3 and arr.shape[2] == 3:
        # alpha 1 where the texel holds a vector: a mip level's rgb / alpha is then the mean of the
        # vectors it covers, not diluted by the empty texels around the charts
        alpha = (np.abs(arr).max(axis=2, keepdims=True) > 0).astype(np.float32)
        arr = np.concatenate([arr, alpha], axis=2)
    h, w = arr.shape[:2]
    c = 1 if arr.ndim == 2 else arr.shape[2]
    img = vtkImageData()
    img.SetDimensions(w, h, 1)
    data = numpy_to_vtk(np.ascontiguousarray(arr[::-1]).reshape(h * w, c), deep=True)
    data.SetName("texels")
    img.GetPointData().SetScalars(data)
    return img


def _float_texture(arr: np.ndarray, *, mipmap: bool, anisotropy: float = 1.0) -> vtkTexture:
    tex = vtkTexture()
    tex.SetColorModeToDirectScalars()  # float texels straight to the shader, no lookup table
    tex.InterpolateOn()
    tex.RepeatOn()  # REPEAT in s (and t): seam triangles of cylindrical maps have u > 1
    tex.EdgeClampOff()
    tex.SetMipmap(mipmap)
    tex.SetMaximumAnisotropicFiltering(float(anisotropy) if mipmap else 1.0)
    tex.SetInputData(_float_image(arr))
    return tex


def _table_texture(table: np.ndarray) -> vtkTexture:
    """A W x 1 RGBA32F texture of a (W, 3) table: linear filtering, clamped to the edge."""
    tex = vtkTexture()
    tex.SetColorModeToDirectScalars()
    tex.InterpolateOn()
    tex.RepeatOff()
    tex.EdgeClampOn()
    tex.SetMipmap(False)
    tex.SetInputData(_float_image(np.asarray(table, np.float32)[None]))
    return tex


def _set_texture_image(tex: vtkTexture, arr: np.ndarray) -> None:
    tex.SetInputData(_float_image(arr))
    tex.Modified()


def _plain_actor(pd: vtkPolyData) -> vtkActor:
    mapper = vtkPolyDataMapper()
    mapper.SetInputData(pd)
    mapper.ScalarVisibilityOff()
    actor = vtkActor()
    actor.SetMapper(mapper)
    return actor


def _unit(v: Sequence[float], what: str) -> tuple[float, float, float]:
    a = np.asarray(v, dtype=np.float64).reshape(-1)
    n = float(np.linalg.norm(a)) if a.shape == (3,) else 0.0
    if a.shape != (3,) or not math.isfinite(n) or n < 1e-12:
        raise ValueError(f"{what} = {v!r} must be a non-zero 3-vector")
    return tuple(float(x) for x in a / n)  # type: ignore[return-value]


# --- The actors of the display modes -----------------------------------------------------------


class SkinActors:
    """The VTK actors of the four display modes for one :class:`SkinScene`.

    Parameters
    ----------
    plotter : pyvista.Plotter-like
        Anything with ``add_actor(actor, reset_camera=..., name=...)``, ``remove_actor(actor)`` and
        ``renderer`` (a pyvista ``Plotter``, or a pyvistaqt ``QtInteractor``).
    scene : SkinScene
    mode, shading, light, only_edited, brdf1, brdf2
        Initial state; see the ``set_*`` methods.
    own_light : bool
        Replace the plotter's lights by one parallel camera light along ``light`` (used by Edit
        vectors mode and ``overview_shading='vtk'``; the GLSL modes take the light from a uniform).
        The custom shaders need at least one VTK light in the renderer either way.
    mipmap : bool
        Prefiltered sampling of the normal map and height field: mipmaps, trilinear
        (and, with ``anisotropy``, anisotropic) filtering, and the spread of the normals a pixel
        covers moved into the specular lobe (Toksvig: a mip texel's mean normal is shorter than 1
        by as much as the normals under it disagree, ``sigma^2 = (1 - |n|) / |n|``, which widens
        Blinn's exponent to ``n / (1 + n sigma^2)`` at the same reflected energy and BRDF2's
        Beckmann roughness to ``sqrt(m^2 + sigma^2)``; BRDF1's lobes are not widened; every
        model's diffuse term is that of the mean normal, ``1 / (1 + sigma^2)`` of its
        direction's). So a furrow narrower than a pixel shows as a duller, broader highlight
        instead of shimmering texels. ``False`` (the default): bilinear sampling of the full-resolution
        maps (the thesis's one texel per point). Prefiltering costs about a third more frame time
        on Mesa's llvmpipe (trilinear fetches), little on a GPU.
    lafortune_lut : bool
        BRDF1 with an orthographic camera: look ``f_r`` up in a table of ``(N.L)(N.V)``, recomputed
        when the light or the BRDF changes, instead of evaluating the lobes' ``pow`` per fragment
        (the same values up to the table's linear interpolation, below 0.1/255 for the skin fit;
        see the module docs). A perspective camera always takes the analytic path.
    overview_shading : 'skin' or 'vtk'
        Overview mode in the skin shader (the thesis's Blinn with eq. 5.7) or in VTK's own lighting
        with the same material (ambient 0.3 r, diffuse 0.7 r, specular 0.7 r_specular, power n).
    vertex_size, glyph_width : float
        Edit vectors mode: size of the vertex dots and width of the vector lines, in pixels.
    anisotropy : float
        Most mip samples averaged along the longer axis of a pixel's footprint (1 to 16; 1:
        trilinear only, the default). 8 or 16 keeps grazing views sharp on a GPU, where it costs
        little; Mesa's llvmpipe takes about twice the frame time with any value above 1.
    output : 'srgb' or 'linear'
        Encoding of the shaded modes' colour (Wrinkles, and Overview in the skin shader): shaded in
        linear light, then sRGB-encoded for the display (the default, as Blender and glTF viewers
        show the same material), or written linear (the thesis's figures). Height field and Edit
        vectors modes draw display colours and are not affected. See :mod:`skinviz.render.colour`.
    """

    def __init__(
        self,
        plotter: Any,
        scene: SkinScene,
        *,
        mode: str = "wrinkles",
        shading: ShadingParams = ShadingParams(),
        light: Sequence[float] = (0.0, 0.0, 1.0),
        only_edited: bool = False,
        brdf1: _sh.LafortuneBRDF | None = None,
        brdf2: _sh.KelemenSkinBRDF | None = None,
        own_light: bool = True,
        mipmap: bool = False,
        overview_shading: str = "skin",
        lafortune_lut: bool = True,
        vertex_size: float = 3.0,
        glyph_width: float = 2.0,
        output: str = "srgb",
        anisotropy: float = 1.0,
    ) -> None:
        if overview_shading not in ("skin", "vtk"):
            raise ValueError(f"overview_shading = {overview_shading!r} is not one of skin, vtk")
        if output not in OUTPUTS:
            raise ValueError(f"output = {output!r} is not one of {', '.join(OUTPUTS)}")
        self.output = output
        if not (isinstance(anisotropy, (int, float)) and 1.0 <= anisotropy <= 16.0):
            raise ValueError(f"anisotropy = {anisotropy!r} must be a number from 1 to 16")
        self._anisotropy = float(anisotropy)
        self.plotter = plotter
        self.scene = scene
        self._mipmap = bool(mipmap)
        self.overview_shading = overview_shading
        self.shading = shading
        self.brdf1 = _sh.default_lafortune() if brdf1 is None else brdf1
        self.brdf2 = _sh.KelemenSkinBRDF() if brdf2 is None else brdf2
        self.light = _unit(light, "light")
        self.only_edited = bool(only_edited)
        self.mode = "wrinkles"
        self._lafortune_lobes = -1
        self.lafortune_lut = bool(lafortune_lut)
        self.lafortune_table: _sh.LafortuneTable | None = None
        self._table_brdf: _sh.LafortuneBRDF | None = None
        self._lafortune_variant: tuple[int, bool] | None = None  # (lobes, table) in the shader
        self._start_tag: int | None = None
        self._vertex_size = float(vertex_size)
        self._glyph_width = float(glyph_width)

        vtkMapper.SetResolveCoincidentTopologyToPolygonOffset()  # vertices and vectors over the mesh

        self._vtk_light: vtkLight | None = None
        if own_light:
            plotter.renderer.RemoveAllLights()
            self._vtk_light = vtkLight()
            self._vtk_light.SetLightTypeToCameraLight()
            self._vtk_light.SetPositional(False)
            self._vtk_light.SetFocalPoint(0.0, 0.0, 0.0)
            self._vtk_light.SetIntensity(1.0)
            plotter.renderer.AddLight(self._vtk_light)

        self._build(scene)
        self.set_light(self.light)
        self.set_shading(shading)
        self.set_mode(mode)
        # The BRDF1 variant follows the camera's projection, checked before every frame.
        self._start_tag = plotter.renderer.AddObserver("StartEvent", self._on_render_start)

    # -- construction -------------------------------------------------------------------------

    def _build(self, scene: SkinScene) -> None:
        pd = _triangles(scene.points, scene.faces)
        normals = numpy_to_vtk(scene.normals, deep=True)
        normals.SetName("Normals")
        pd.GetPointData().SetNormals(normals)
        tc = numpy_to_vtk(scene.tcoords.astype(np.float32), deep=True)
        tc.SetName("TCoords")
        pd.GetPointData().SetTCoords(tc)
        self._pd = pd

        nm = scene.normal_map if scene.normal_map is not None else np.zeros((1, 1, 3), np.float32)
        hf = scene.height if scene.height is not None else np.ones((1, 1), np.float32)
        self.normal_texture = _float_texture(nm, mipmap=self._mipmap, anisotropy=self._anisotropy)
        self.height_texture = _float_texture(hf, mipmap=self._mipmap, anisotropy=self._anisotropy)

        self.actors: dict[str, vtkActor] = {}
        self.lafortune_texture = _table_texture(np.zeros((2, 3), np.float32))
        for lighting, glsl in _LIGHTING_GLSL.items():
            a = self._shader_actor(pd, glsl, "wrinkles")
            a.GetProperty().SetTexture("normalmap", self.normal_texture)
            if glsl == "lafortune":
                a.GetProperty().SetTexture("lafTable", self.lafortune_texture)
            self.actors[f"wrinkles_{lighting}"] = a
        self.actors["overview"] = self._shader_actor(pd, "blinn", "overview")
        a = self._shader_actor(pd, None, "height")
        a.GetProperty().SetTexture("heightmap", self.height_texture)
        self.actors["height"] = a
        self._set_height_uniforms()

        a = _plain_actor(pd)
        a.GetProperty().SetInterpolationToPhong()
        self.actors["overview_vtk"] = a

        # Edit vectors: flat white mesh (no normals: VTK derives face normals), blue vertices.
        flat = _triangles(scene.points, scene.faces)
        a = _plain_actor(flat)
        p = a.GetProperty()
        p.SetInterpolationToFlat()
        p.SetColor(*EDIT_MESH_COLOR)
        p.SetAmbient(_sh.I_AMBIENT)
        p.SetDiffuse(_sh.I_LIGHT)
        p.SetSpecular(0.0)
        self.actors["edit_mesh"] = a
        verts = pv.PolyData(scene.points)
        a = _plain_actor(verts)
        p = a.GetProperty()
        p.SetColor(*EDIT_VERTEX_COLOR)
        p.SetPointSize(self._vertex_size)
        p.LightingOff()
        self.actors["edit_vertices"] = a
        self._glyph_pd = {"d1": vtkPolyData(), "d2": vtkPolyData()}
        for key, color in (("d1", EDIT_D1_COLOR), ("d2", EDIT_D2_COLOR)):
            a = _plain_actor(self._glyph_pd[key])
            p = a.GetProperty()
            p.SetColor(*color)
            p.SetLineWidth(self._glyph_width)
            p.LightingOff()
            self.actors[f"edit_{key}"] = a
        self._update_glyphs()

        for name, actor in self.actors.items():
            actor.SetVisibility(False)
            self.plotter.add_actor(actor, reset_camera=False, name=f"skinviz-{name}", render=False)

    def _shader_actor(self, pd: vtkPolyData, model: str | None, body: str) -> vtkActor:
        a = _plain_actor(pd)
        a.GetProperty().SetInterpolationToPhong()
        if model == "lafortune":
            self._lafortune_variant = (self.brdf1.lobe_count, self._want_table())
            code: str | None = lafortune_glsl(*self._lafortune_variant)
            self._lafortune_lobes = self.brdf1.lobe_count
        else:
            code = None if model is None else load_glsl(model)
        self._add_replacements(a.GetShaderProperty(), code, body)
        return a

    def _add_replacements(self, sp: Any, model_code: str | None, body: str) -> None:
        if model_code is not None:
            # After the sampler declarations (TCoord::Dec), so that the model may read textures.
            prefilter = "#define SKIN_PREFILTER\n" if self._mipmap else ""
            code = "//VTK::TCoord::Dec\n" + prefilter + output_glsl(self.output) + "\n" + model_code
            sp.AddFragmentShaderReplacement("//VTK::TCoord::Dec", True, code, False)
        sp.AddFragmentShaderReplacement("//VTK::Light::Impl", True, load_glsl(body), False)
        # Without this VTK multiplies the colour by the texture a second time.
        sp.AddFragmentShaderReplacement("//VTK::TCoord::Impl", True, "", False)

    def _update_glyphs(self) -> None:
        s = self.scene
        for key in ("d1", "d2"):
            pd = self._glyph_pd[key]
            vecs = getattr(s, f"glyph_{key}")
            if s.glyph_points is None or vecs is None:
                pd.Initialize()
                pd.Modified()
                continue
            keep = np.ones(len(s.glyph_points), bool)
            if self.only_edited:
                keep = s.edited.copy() if s.edited is not None else np.zeros(len(s.glyph_points), bool)
            keep &= np.linalg.norm(vecs, axis=1) > 0
            p0 = s.glyph_points[keep]
            scale = s.glyph_scale if s.glyph_scale is not None else 0.03 * s.diagonal
            p1 = p0 + scale * vecs[keep]
            k = len(p0)
            new = pv.PolyData(np.vstack([p0, p1]).reshape(-1, 3)) if k else pv.PolyData()
            if k:
                new.lines = np.column_stack([np.full(k, 2), np.arange(k), np.arange(k) + k]).ravel()
                new.verts = np.empty(0, dtype=np.int64)
            pd.ShallowCopy(new)
            pd.Modified()

    # -- state -----------------------------------------------------------------------------------

    def set_mode(self, mode: str) -> None:
        """Show one display mode: 'overview', 'edit', 'height' or 'wrinkles' (sec. 5.1 (3))."""
        if mode not in MODES:
            raise ValueError(f"mode = {mode!r} is not one of {', '.join(MODES)}")
        self.mode = mode
        visible: set[str] = set()
        if mode == "wrinkles":
            visible = {f"wrinkles_{self.shading.lighting}"}
        elif mode == "overview":
            visible = {"overview" if self.overview_shading == "skin" else "overview_vtk"}
        elif mode == "height":
            visible = {"height"}
        else:
            visible = {"edit_mesh", "edit_vertices", "edit_d1", "edit_d2"}
        for name, actor in self.actors.items():
            actor.SetVisibility(name in visible)

    def set_overview_shading(self, overview_shading: str) -> None:
        """'skin' (the GLSL Blinn with the skin material) or 'vtk' (VTK's lighting)."""
        if overview_shading not in ("skin", "vtk"):
            raise ValueError(f"overview_shading = {overview_shading!r} is not one of skin, vtk")
        self.overview_shading = overview_shading
        self.set_mode(self.mode)

    def set_shading(self, shading: ShadingParams) -> None:
        """Lighting model and skin material (:class:`~skinviz.params.ShadingParams`)."""
        self.shading = shading
        r = tuple(float(x) for x in _sh.skin_diffuse_color(shading.melanin, shading.blood))
        blinn = {
            "skinAmbient": r,
            "skinDiffuse": r,
            "skinSpecular": float(shading.specular),
            "skinShininess": float(shading.shininess),
        }
        for name in ("wrinkles_blinn", "overview"):
            self._set_uniforms(self.actors[name], blinn)
        self._set_brdf_uniforms()
        p = self.actors["overview_vtk"].GetProperty()
        p.SetColor(*r)
        p.SetAmbientColor(*r)
        p.SetDiffuseColor(*r)
        p.SetAmbient(_sh.I_AMBIENT)
        p.SetDiffuse(_sh.I_LIGHT)
        p.SetSpecularColor(1.0, 1.0, 1.0)
        p.SetSpecular(_sh.I_LIGHT * float(shading.specular))
        p.SetSpecularPower(float(shading.shininess))
        self.set_mode(self.mode)

    def set_brdf(
        self, brdf1: _sh.LafortuneBRDF | str | os.PathLike[str] | None = None, brdf2: _sh.KelemenSkinBRDF | None = None
    ) -> None:
        """Replace the BRDF1 coefficients (a :class:`LafortuneBRDF` or a path to its JSON file) and/or
        the BRDF2 parameters."""
        if brdf1 is not None:
            self.brdf1 = brdf1 if isinstance(brdf1, _sh.LafortuneBRDF) else _sh.load_lafortune(brdf1)
        if brdf2 is not None:
            self.brdf2 = brdf2
        self._set_brdf_uniforms()

    def _set_brdf_uniforms(self) -> None:
        b = self.brdf1
        actor = self.actors["wrinkles_brdf1"]
        sp = actor.GetShaderProperty()
        if b.lobe_count != self._lafortune_lobes:
            # The lobes are unrolled in the GLSL: a file with another number of lobes recompiles.
            sp.GetFragmentCustomUniforms().RemoveAllUniforms()
            self._set_uniforms(actor, {"skinLightDir": self.light})
            self._lafortune_lobes = b.lobe_count
            self._sync_lafortune_variant()
        d = tuple(float(x) for x in b.diffuse_albedo)
        values: dict[str, Any] = {"skinAmbient": d, "skinDiffuse": d, "skinLightScale": float(_sh.LIGHT_SCALE)}
        for i in range(b.lobe_count):
            values[f"lafCxy{i}"] = tuple(float(x) for x in b.cxy[i])
            values[f"lafCz{i}"] = tuple(float(x) for x in b.cz[i])
            values[f"lafN{i}"] = tuple(float(x) for x in b.n[i])
        self._set_uniforms(actor, values)
        self._update_lafortune_table(force=True)
        k = self.brdf2
        a = tuple(float(x) for x in k.albedo)
        self._set_uniforms(
            self.actors["wrinkles_brdf2"],
            {
                "skinAmbient": a,
                "skinDiffuse": a,
                "ksF0": float(k.f0),
                "ksRoughness": float(k.roughness),
                "ksRhoS": float(k.rho_s),
            },
        )

    def set_light(self, light: Sequence[float]) -> None:
        """Direction towards the parallel light, in view space ((0, 0, 1): from the viewer)."""
        self.light = _unit(light, "light")
        for name in ("wrinkles_blinn", "wrinkles_brdf1", "wrinkles_brdf2", "overview"):
            self._set_uniforms(self.actors[name], {"skinLightDir": self.light})
        self._update_lafortune_table()
        if self._vtk_light is not None:
            self._vtk_light.SetPosition(*self.light)

    def set_lafortune_lut(self, enabled: bool) -> None:
        """BRDF1 under an orthographic camera: table lookup (True, the default) or the analytic
        lobes (False). A perspective camera always takes the analytic path."""
        self.lafortune_lut = bool(enabled)
        self._update_lafortune_table()
        self._sync_lafortune_variant()

    @property
    def lafortune_table_in_use(self) -> bool:
        """Whether BRDF1's shader is (or, at the next frame, will be) the table variant."""
        return bool(self._lafortune_variant and self._lafortune_variant[1])

    def _want_table(self) -> bool:
        if not self.lafortune_lut or self.brdf1.lobe_count == 0:  # no lobes: nothing to save
            return False
        return bool(self.plotter.renderer.GetActiveCamera().GetParallelProjection())

    def _sync_lafortune_variant(self) -> None:
        """Put the BRDF1 shader variant for the current camera, lobes and setting in place (a
        change of replacements only; VTK's shader cache holds each compiled variant)."""
        want = (self.brdf1.lobe_count, self._want_table())
        if want == self._lafortune_variant:
            return
        sp = self.actors["wrinkles_brdf1"].GetShaderProperty()
        sp.ClearAllFragmentShaderReplacements()
        self._add_replacements(sp, lafortune_glsl(*want), "wrinkles")
        self._lafortune_variant = want

    def _on_render_start(self, *_: Any) -> None:
        self._sync_lafortune_variant()

    def _update_lafortune_table(self, force: bool = False) -> None:
        """Re-tabulate ``f_r`` of BRDF1 for the current light and BRDF if either changed
        (``L.V = light_z``: the light is in view space and the orthographic view vector is
        ``(0, 0, 1)``, so turning the camera changes nothing), and set the table's uniforms."""
        if not self.lafortune_lut or self.brdf1.lobe_count == 0:
            return
        t = self.lafortune_table
        if force or t is None or t.l_dot_v != self.light[2] or self._table_brdf is not self.brdf1:
            t = _sh.lafortune_table(self.light[2], self.brdf1)
            _set_texture_image(self.lafortune_texture, t.values.astype(np.float32)[None])
            self.lafortune_table, self._table_brdf = t, self.brdf1
        w = float(t.size)
        self._set_uniforms(
            self.actors["wrinkles_brdf1"],
            {"lafTableP0": float(t.p0), "lafTableScale": (w - 1.0) / w, "lafTableOffset": 0.5 / w},
        )

    def set_only_edited(self, only_edited: bool) -> None:
        """Edit vectors mode: show only the edited direction vectors (sec. 5.1 (4))."""
        self.only_edited = bool(only_edited)
        self._update_glyphs()

    def set_normal_map(self, normal_map: np.ndarray | None) -> None:
        """New normal map ((H, W, 3) float32, object space, row 0 at the top); same actors."""
        self.scene.normal_map = (None if normal_map is None
                                 else _as(normal_map, np.float32, (None, None, 3), "normal_map"))
        nm = self.scene.normal_map if self.scene.normal_map is not None else np.zeros((1, 1, 3), np.float32)
        _set_texture_image(self.normal_texture, nm)

    def set_height(self, height: np.ndarray | None) -> None:
        """New height field ((H, W) float32 in [0, 1], row 0 at the top)."""
        self.scene.height = None if height is None else _as(height, np.float32, (None, None), "height")
        hf = self.scene.height if self.scene.height is not None else np.ones((1, 1), np.float32)
        _set_texture_image(self.height_texture, hf)
        self._set_height_uniforms()

    def set_glyphs(
        self,
        points: np.ndarray | None,
        d1: np.ndarray | None,
        d2: np.ndarray | None,
        edited: np.ndarray | None = None,
        scale: float | None = None,
    ) -> None:
        """New direction vectors for Edit vectors mode (see :class:`SkinScene`)."""
        s = self.scene
        new = SkinScene(
            points=s.points[:0], faces=s.faces[:0], normals=s.normals[:0], tcoords=s.tcoords[:0],
            glyph_points=points, glyph_d1=d1, glyph_d2=d2, edited=edited,
            glyph_scale=scale if scale is not None else s.glyph_scale,
        )
        s.glyph_points, s.glyph_d1, s.glyph_d2, s.edited = new.glyph_points, new.glyph_d1, new.glyph_d2, new.edited
        s.glyph_scale = new.glyph_scale
        self._update_glyphs()

    def remove(self) -> None:
        """Take the actors (and the light, if owned) out of the plotter."""
        for actor in self.actors.values():
            self.plotter.remove_actor(actor, reset_camera=False, render=False)
        if self._start_tag is not None:
            self.plotter.renderer.RemoveObserver(self._start_tag)
            self._start_tag = None
        if self._vtk_light is not None:
            self.plotter.renderer.RemoveLight(self._vtk_light)
            self._vtk_light = None

    def _set_height_uniforms(self) -> None:
        self._set_uniforms(self.actors["height"], {"skinHeightLow": _sh.height_low(self.scene.height),
                                                   "skinHeightSkin": _sh.HEIGHT_SKIN,
                                                   "skinHeightDeep": _sh.HEIGHT_DEEP})

    @staticmethod
    def _set_uniforms(actor: vtkActor, values: dict[str, Any]) -> None:
        u = actor.GetShaderProperty().GetFragmentCustomUniforms()
        values = {"skinIAmbient": _sh.I_AMBIENT, "skinILight": _sh.I_LIGHT, **values}
        for name, v in values.items():
            if isinstance(v, (bool, int)):
                u.SetUniformi(name, int(v))
            elif isinstance(v, float):
                u.SetUniformf(name, v)
            elif isinstance(v, tuple) and len(v) == 3:
                u.SetUniform3f(name, v)
            else:
                u.SetUniform1fv(name, len(v), list(v))

