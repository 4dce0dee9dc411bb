"""The GLSL skin shading and the display modes (skinviz.render) against the NumPy reference.

How the reference is built: for every pixel centre, a ray from the camera that VTK used (position,
focal point, view-up and parallel scale read back from it) hits the *analytic* surface (a plane or
a cylinder); the hit point gives the texture coordinates, the normal map is sampled there the way
OpenGL samples it (bilinear, REPEAT), rotated to view space with VTK's view matrix, and shaded by
skinviz.render.shading. So the tests check the GLSL's maths, the texture layout (row 0 = top, t up), the
REPEAT wrap at a cylindrical seam, the normal matrix and the camera placement all at once.

Tolerance (stated here and in the report): over the pixels at least 2 pixels inside the
silhouette, the mean absolute error is at most 1/255 and the 99th percentile at most 2.5/255 per
channel. (The remaining differences are the 8-bit sub-texel weights of llvmpipe's bilinear
filter, float32 versus float64 arithmetic and rounding to 8 bits.)
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys

os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
os.environ.setdefault("PYVISTA_OFF_SCREEN", "true")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from scipy import ndimage  # noqa: E402

from skinviz.params import ShadingParams  # noqa: E402
from skinviz.render import shading as sh  # noqa: E402
from skinviz.render.colour import display_colour  # noqa: E402
from skinviz.render.shading import HEIGHT_DEEP, HEIGHT_SKIN, height_colors, height_low  # noqa: E402

pytest.importorskip("vtk")
pytest.importorskip("pyvista")

from skinviz import render as rs  # noqa: E402

MEAN_TOL = 1.0 / 255
P99_TOL = 2.5 / 255
SIZE = (160, 120)

LIGHTINGS = ("blinn", "brdf1", "brdf2")


# --- test meshes and maps ------------------------------------------------------------------------------


def quad_scene(normal_map: np.ndarray, height: np.ndarray | None = None, n: int = 8) -> rs.SkinScene:
    """The plane z = 0, x in [-1, 1], y in [-0.75, 0.75], with u in [0.3, 1.7] (REPEAT) and v in
    [0.1, 0.9]."""
    xs = np.linspace(-1.0, 1.0, n + 1)
    ys = np.linspace(-0.75, 0.75, n + 1)
    X, Y = np.meshgrid(xs, ys)
    pts = np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)])
    faces = []
    for i in range(n):
        for j in range(n):
            a = i * (n + 1) + j
            faces += [(a, a + 1, a + n + 2), (a, a + n + 2, a + n + 1)]
    u, v = quad_uv(pts[:, 0], pts[:, 1])
    return rs.SkinScene(
        points=pts,
        faces=np.array(faces),
        normals=np.tile([0.0, 0.0, 1.0], (len(pts), 1)),
        tcoords=np.column_stack([u, v]),
        normal_map=normal_map,
        height=height,
    )


def quad_uv(x, y):
    return 0.3 + 1.4 * (x + 1.0) / 2.0, 0.1 + 0.8 * (y + 0.75) / 1.5


def texel_uv(h: int, w: int):
    """Texture coordinates of texel centres: row 0 is the top (v near 1)."""
    u = (np.arange(w) + 0.5) / w
    v = (h - np.arange(h) - 0.5) / h
    return np.meshgrid(u, v)


def quad_normal_map(h: int = 96, w: int = 128, amp: float = 0.6) -> np.ndarray:
    """Object-space unit normals, smooth and periodic in u and v, asymmetric in both."""
    U, V = texel_uv(h, w)
    nx = amp * np.sin(2 * np.pi * 2 * U + 0.3) * (1.0 + 0.3 * np.cos(2 * np.pi * V))
    ny = amp * np.cos(2 * np.pi * 3 * V + 0.2) + 0.2 * np.sin(2 * np.pi * U)
    n = np.stack([nx, ny, np.ones_like(nx)], axis=-1)
    return (n / np.linalg.norm(n, axis=-1, keepdims=True)).astype(np.float32)


CYL_SEGMENTS = 256
CYL_U0 = 0.6


def cylinder_scene(normal_map: np.ndarray, rings: int = 8) -> rs.SkinScene:
    """Unit cylinder about y, y in [-1, 1]; angle phi = atan2(x, z) and u = 0.6 + phi / 2 pi, so
    the seam (phi = 0, where the last column repeats the first with u + 1) faces the viewer and u
    runs from 0.6 to 1.6 (REPEAT). v = 0.1 + 0.8 (y + 1) / 2."""
    n = CYL_SEGMENTS
    phi = 2 * np.pi * np.arange(n + 1) / n
    ys = np.linspace(-1.0, 1.0, rings + 1)
    P, Y = np.meshgrid(phi, ys)
    pts = np.column_stack([np.sin(P).ravel(), Y.ravel(), np.cos(P).ravel()])
    nrm = np.column_stack([np.sin(P).ravel(), np.zeros(P.size), np.cos(P).ravel()])
    U = CYL_U0 + P / (2 * np.pi)
    Vv = 0.1 + 0.8 * (Y + 1.0) / 2.0
    faces = []
    for i in range(rings):
        for j in range(n):
            a = i * (n + 1) + j
            faces += [(a, a + 1, a + n + 2), (a, a + n + 2, a + n + 1)]
    return rs.SkinScene(
        points=pts, faces=np.array(faces), normals=nrm,
        tcoords=np.column_stack([U.ravel(), Vv.ravel()]), normal_map=normal_map,
    )


def cylinder_normal_map(h: int = 64, w: int = 256, amp: float = 0.35) -> np.ndarray:
    """The cylinder's own normal, perturbed along the angle and the axis (periodic in u)."""
    U, V = texel_uv(h, w)
    phi = 2 * np.pi * (U - CYL_U0)
    n0 = np.stack([np.sin(phi), np.zeros_like(phi), np.cos(phi)], axis=-1)
    tphi = np.stack([np.cos(phi), np.zeros_like(phi), -np.sin(phi)], axis=-1)
    a = amp * np.sin(2 * np.pi * 6 * U + 0.5)[..., None]
    b = amp * np.sin(2 * np.pi * 2 * V + 0.1)[..., None]
    n = n0 + a * tphi + b * np.array([0.0, 1.0, 0.0])
    return (n / np.linalg.norm(n, axis=-1, keepdims=True)).astype(np.float32)


# --- the reference ----------------------------------------------------------------------------------------


def sample_repeat(img: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """OpenGL's GL_LINEAR + GL_REPEAT sampling of an image whose row 0 is the top (t = 1)."""
    img = np.asarray(img, dtype=np.float64)
    if img.ndim == 2:
        img = img[..., None]
    h, w = img.shape[:2]
    tex = img[::-1]  # tex[y] with y = 0 at t = 0
    x = u * w - 0.5
    y = v * h - 0.5
    x0 = np.floor(x)
    y0 = np.floor(y)
    fx = (x - x0)[..., None]
    fy = (y - y0)[..., None]
    x0 = x0.astype(np.int64) % w
    y0 = y0.astype(np.int64) % h
    x1 = (x0 + 1) % w
    y1 = (y0 + 1) % h
    return (
        tex[y0, x0] * (1 - fx) * (1 - fy)
        + tex[y0, x1] * fx * (1 - fy)
        + tex[y1, x0] * (1 - fx) * fy
        + tex[y1, x1] * fx * fy
    )


class Camera:
    """The camera VTK rendered with, read back, and the pixel-centre rays it defines."""

    def __init__(self, renderer: rs.SkinRenderer):
        cam = renderer.renderer.GetActiveCamera()
        self.parallel = bool(cam.GetParallelProjection())
        m = cam.GetViewTransformMatrix()
        self.R = np.array([[m.GetElement(i, j) for j in range(3)] for i in range(3)])  # world -> view
        self.eye = np.array(cam.GetPosition())
        self.fp = np.array(cam.GetFocalPoint())
        self.scale = cam.GetParallelScale()
        self.angle = math.radians(cam.GetViewAngle())
        self.w, self.h = renderer.size
        right, up, back = self.R  # view x, y, z in world coordinates
        j = (np.arange(self.w) + 0.5) / self.w * 2 - 1
        i = 1 - (np.arange(self.h) + 0.5) / self.h * 2
        J, I = np.meshgrid(j, i)  # noqa: E741  (column and row index grids)
        aspect = self.w / self.h
        if self.parallel:
            dist = np.linalg.norm(self.eye - self.fp)
            self.origin = (
                self.fp + (J * self.scale * aspect)[..., None] * right + (I * self.scale)[..., None] * up + dist * back
            )
            self.dir = np.broadcast_to(-back, self.origin.shape)
        else:
            t = math.tan(self.angle / 2)
            d = -back + (J * t * aspect)[..., None] * right + (I * t)[..., None] * up
            self.dir = d / np.linalg.norm(d, axis=-1, keepdims=True)
            self.origin = np.broadcast_to(self.eye, self.dir.shape)

    def to_view(self, vec: np.ndarray) -> np.ndarray:
        out = vec @ self.R.T
        return out / np.linalg.norm(out, axis=-1, keepdims=True)

    def view_vector(self, points: np.ndarray) -> np.ndarray:
        if self.parallel:
            return np.broadcast_to(np.array([0.0, 0.0, 1.0]), points.shape)
        return self.to_view(self.eye - points)


def hit_plane(cam: Camera):
    """Hits of the rays with the quad: (mask, points)."""
    s = -cam.origin[..., 2] / cam.dir[..., 2]
    p = cam.origin + s[..., None] * cam.dir
    mask = (np.abs(p[..., 0]) <= 1.0) & (np.abs(p[..., 1]) <= 0.75)
    return mask, p


def hit_cylinder(cam: Camera):
    o, d = cam.origin, cam.dir
    a = d[..., 0] ** 2 + d[..., 2] ** 2
    b = 2 * (o[..., 0] * d[..., 0] + o[..., 2] * d[..., 2])
    c = o[..., 0] ** 2 + o[..., 2] ** 2 - 1.0
    disc = b * b - 4 * a * c
    ok = disc > 0
    s = np.where(ok, (-b - np.sqrt(np.where(ok, disc, 0.0))) / (2 * np.where(a > 0, a, 1.0)), 0.0)
    p = o + s[..., None] * d
    mask = ok & (np.abs(p[..., 1]) <= 1.0)
    return mask, p


def cylinder_silhouette(cam: Camera) -> np.ndarray:
    """Pixels that show the open cylinder at all: its outside, or its inside seen past the rim."""
    o, d = cam.origin, cam.dir
    a = d[..., 0] ** 2 + d[..., 2] ** 2
    b = 2 * (o[..., 0] * d[..., 0] + o[..., 2] * d[..., 2])
    c = o[..., 0] ** 2 + o[..., 2] ** 2 - 1.0
    disc = b * b - 4 * a * c
    ok = disc > 0
    far = np.where(ok, (-b + np.sqrt(np.where(ok, disc, 0.0))) / (2 * np.where(a > 0, a, 1.0)), 0.0)
    y_far = o[..., 1] + far * d[..., 1]
    return hit_cylinder(cam)[0] | (ok & (np.abs(y_far) <= 1.0))


def reference(shade_normals: np.ndarray, mask: np.ndarray, L, V, shading: ShadingParams, brdf1=None) -> np.ndarray:
    out = np.zeros(mask.shape + (3,))
    n = shade_normals[mask]
    out[mask] = display_colour(sh.shade(n, np.asarray(L, float), V[mask], shading, brdf1=brdf1))
    return out


def compare(img: np.ndarray, ref: np.ndarray, valid: np.ndarray, what: str) -> tuple[float, float]:
    assert valid.sum() > 500, f"{what}: too few pixels to compare ({valid.sum()})"
    err = np.abs(img.astype(np.float64) / 255.0 - ref)[valid]
    mean, p99 = float(err.mean()), float(np.percentile(err, 99))
    assert mean <= MEAN_TOL and p99 <= P99_TOL, (
        f"{what}: mean {mean * 255:.2f}/255 (<= {MEAN_TOL * 255:.1f}), p99 {p99 * 255:.2f}/255 (<= {P99_TOL * 255:.0f})"
    )
    return mean, p99


def inside(mask: np.ndarray, px: int = 2) -> np.ndarray:
    return ndimage.binary_erosion(mask, iterations=px)


def check_silhouette(img: np.ndarray, mask: np.ndarray) -> None:
    """Drawn pixels lie where the analytic surface is (up to 1 pixel at the edge)."""
    drawn = img.max(axis=-1) > 0  # the background is black and the shading never is
    assert drawn[inside(mask, 1)].all(), "holes inside the surface"
    assert not drawn[~ndimage.binary_dilation(mask, iterations=1)].any(), "pixels drawn outside the surface"


@pytest.fixture(scope="module")
def quad_renderer():
    r = rs.SkinRenderer(quad_scene(quad_normal_map()), size=SIZE, mipmap=False)  # the reference samples bilinearly
    yield r
    r.close()


@pytest.fixture(scope="module")
def cylinder_renderer():
    r = rs.SkinRenderer(cylinder_scene(cylinder_normal_map()), size=SIZE, mipmap=False)
    yield r
    r.close()


# --- GLSL == NumPy ------------------------------------------------------------------------------------------

VIEW_CASES = [
    ((0.0, 0.0), (0.0, 0.0, 1.0), True),
    ((25.0, -15.0), (0.3, 0.5, 0.81), True),
    ((-10.0, 20.0), (-0.4, 0.2, 0.89), False),
]


@pytest.mark.parametrize("lighting", LIGHTINGS)
@pytest.mark.parametrize(("view", "light", "parallel"), VIEW_CASES)
def test_wrinkles_flat_quad_matches_numpy(quad_renderer, lighting, view, light, parallel):
    r = quad_renderer
    shading = ShadingParams(lighting=lighting, melanin=0.3, blood=0.4, specular=0.5, shininess=40.0)
    r.set_mode("wrinkles")
    r.set_shading(shading)
    r.set_light(light)
    r.set_view(view, parallel=parallel)
    img = r.render()
    cam = Camera(r)
    mask, p = hit_plane(cam)
    u, v = quad_uv(p[..., 0], p[..., 1])
    n_obj = sample_repeat(r.scene.normal_map, u, v)
    ref = reference(cam.to_view(n_obj), mask, np.array(light) / np.linalg.norm(light), cam.view_vector(p), shading)
    check_silhouette(img, mask)
    compare(img, ref, inside(mask), f"quad {lighting} view {view} parallel {parallel}")


@pytest.mark.parametrize("lighting", LIGHTINGS)
@pytest.mark.parametrize(("view", "light"), [((0.0, 0.0), (0.0, 0.0, 1.0)), ((30.0, 10.0), (0.5, 0.3, 0.81))])
def test_wrinkles_cylinder_matches_numpy_across_the_seam(cylinder_renderer, lighting, view, light):
    r = cylinder_renderer
    shading = ShadingParams(lighting=lighting, melanin=0.1, blood=0.6, specular=0.3, shininess=20.0)
    r.set_mode("wrinkles")
    r.set_shading(shading)
    r.set_light(light)
    r.set_view(view)
    img = r.render()
    cam = Camera(r)
    mask, p = hit_cylinder(cam)
    phi = np.arctan2(p[..., 0], p[..., 2])
    u = CYL_U0 + phi / (2 * np.pi)
    v = 0.1 + 0.8 * (p[..., 1] + 1.0) / 2.0
    n_obj = sample_repeat(r.scene.normal_map, u, v)
    ref = reference(cam.to_view(n_obj), mask, np.array(light) / np.linalg.norm(light), cam.view_vector(p), shading)
    check_silhouette(img, cylinder_silhouette(cam))
    geom = cam.to_view(np.stack([p[..., 0], np.zeros_like(phi), p[..., 2]], axis=-1))
    valid = inside(mask) & (geom[..., 2] > 0.3) & (np.abs(p[..., 1]) < 0.97)  # not at grazing angles
    compare(img, ref, valid, f"cylinder {lighting} view {view}")
    # The seam (phi = 0, u = 0.6 | 1.6) shows no discontinuity: the band of pixels around it
    # matches the reference as well as the rest.
    seam = valid & (np.abs(phi) < 6 * 2 * np.pi / CYL_SEGMENTS)
    assert seam.sum() > 50
    err = np.abs(img.astype(float) / 255 - ref)[seam]
    assert err.max() <= P99_TOL, f"seam error {err.max() * 255:.1f}/255"


SHARP_LAFORTUNE = sh.LafortuneBRDF(
    diffuse_albedo=(0.3, 0.2, 0.1), cxy=[[-1.0] * 3, [-0.5] * 3], cz=[[1.0] * 3, [0.4] * 3], n=[[64.0] * 3, [4.0] * 3]
)


@pytest.mark.parametrize("brdf", [None, SHARP_LAFORTUNE], ids=["skin", "sharp n=64"])
@pytest.mark.parametrize("which", ["quad", "cylinder"])
def test_brdf1_table_path_matches_the_analytic_path(quad_renderer, cylinder_renderer, which, brdf):
    """Orthographic BRDF1 looks f_r up in a table of (N.L)(N.V); it draws what the analytic lobes
    draw (within the reference tolerance, and in fact within one grey level), for lights in front,
    to the side and behind, with the skin fit and with a sharp (n = 64) lobe; and the table path
    matches the NumPy reference on its own."""
    r = quad_renderer if which == "quad" else cylinder_renderer
    b = sh.default_lafortune() if brdf is None else brdf
    shading = ShadingParams(lighting="brdf1")
    r.set_brdf(b)
    try:
        r.set_mode("wrinkles")
        r.set_shading(shading)
        for light, view in [((0.0, 0.0, 1.0), (0.0, 0.0)), ((0.3, 0.5, 0.81), (25.0, -15.0)),
                            ((0.9, 0.0, 0.3), (0.0, 0.0)), ((-0.93, 0.1, -0.35), (25.0, -15.0))]:
            r.set_light(light)
            r.set_view(view)
            r.actors.set_lafortune_lut(True)
            table = r.render()
            assert r.actors.lafortune_table_in_use
            assert r.actors.lafortune_table.l_dot_v == pytest.approx(light[2] / np.linalg.norm(light))
            r.actors.set_lafortune_lut(False)
            analytic = r.render()
            assert not r.actors.lafortune_table_in_use
            cam = Camera(r)
            mask, p = hit_plane(cam) if which == "quad" else hit_cylinder(cam)
            valid = inside(mask)
            compare(table, analytic.astype(float) / 255, valid, f"{which} table vs analytic {light}")
            assert np.abs(table.astype(int) - analytic.astype(int)).max() <= 1
            if which == "quad":
                u, v = quad_uv(p[..., 0], p[..., 1])
                n_obj = sample_repeat(r.scene.normal_map, u, v)
                L = np.array(light) / np.linalg.norm(light)
                ref = reference(cam.to_view(n_obj), mask, L, cam.view_vector(p), shading, brdf1=b)
                compare(table, ref, valid, f"quad table vs numpy {light}")
    finally:
        r.actors.set_lafortune_lut(True)
        r.set_brdf(sh.default_lafortune())


def test_brdf1_table_follows_the_camera_projection(quad_renderer):
    """Perspective takes the analytic path (the table is exact only for V = (0, 0, 1)), also when
    the projection is set on the camera directly, as the desktop app does; switching back and
    forth reuses both compiled variants."""
    r = quad_renderer
    r.set_mode("wrinkles")
    r.set_shading(ShadingParams(lighting="brdf1"))
    r.set_light((0.3, 0.5, 0.81))
    r.set_view((10.0, 5.0), parallel=False)
    persp = r.render()
    assert not r.actors.lafortune_table_in_use
    r.actors.set_lafortune_lut(False)
    try:
        assert np.array_equal(r.render(), persp)  # the same program: the analytic one
    finally:
        r.actors.set_lafortune_lut(True)
    r.set_view((10.0, 5.0), parallel=True)
    ortho = r.render()
    assert r.actors.lafortune_table_in_use
    cam = r.renderer.GetActiveCamera()
    cam.SetParallelProjection(False)  # behind SkinRenderer's back
    try:
        direct = r.render()
        assert not r.actors.lafortune_table_in_use
        r.actors.set_lafortune_lut(False)
        assert np.array_equal(r.render(), direct)
    finally:
        r.actors.set_lafortune_lut(True)
        cam.SetParallelProjection(True)
    assert np.array_equal(r.render(), ortho)


def test_brdf1_table_is_rebuilt_for_a_new_light_or_brdf(quad_renderer):
    r = quad_renderer
    r.set_light((0.0, 0.6, 0.8))
    t = r.actors.lafortune_table
    assert t.l_dot_v == pytest.approx(0.8)
    r.set_view((30.0, 0.0))  # turning the camera keeps L.V (both are in view space)
    assert r.actors.lafortune_table is t
    r.set_brdf(SHARP_LAFORTUNE)
    try:
        assert r.actors.lafortune_table is not t
        np.testing.assert_allclose(
            r.actors.lafortune_table.values, sh.lafortune_table(0.8, SHARP_LAFORTUNE).values
        )
    finally:
        r.set_brdf(sh.default_lafortune())


def test_brdf2_fresnel_and_beckmann_at_grazing_light(quad_renderer):
    """The skin preset's highlight is faint; a strong, rough custom preset with the light behind
    and to the side makes the Fresnel and Beckmann terms visible in the comparison."""
    r = quad_renderer
    strong = sh.KelemenSkinBRDF(albedo=(0.2, 0.15, 0.1), f0=0.02, roughness=0.6, rho_s=8.0)
    light = np.array([-0.93, 0.1, -0.35])  # about 110 degrees from the viewer
    shading = ShadingParams(lighting="brdf2")
    r.set_brdf(brdf2=strong)
    try:
        r.set_mode("wrinkles")
        r.set_shading(shading)
        r.set_light(light)
        r.set_view((0.0, 0.0))
        img = r.render()
        cam = Camera(r)
        mask, p = hit_plane(cam)
        u, v = quad_uv(p[..., 0], p[..., 1])
        n_view = cam.to_view(sample_repeat(r.scene.normal_map, u, v))
        L = light / np.linalg.norm(light)
        V = cam.view_vector(p)
        ref = np.zeros(mask.shape + (3,))
        ref[mask] = display_colour(sh.shade_kelemen(n_view[mask], L, V[mask], strong))
        compare(img, ref, inside(mask), "brdf2 grazing")
        spec = sh.kelemen_specular(n_view[mask], L, V[mask], strong)
        assert spec.max() * 0.7 > 0.1  # the specular term is really exercised
    finally:
        r.set_brdf(brdf2=sh.KelemenSkinBRDF())


def test_overview_cylinder_matches_numpy_with_vertex_normals(cylinder_renderer):
    r = cylinder_renderer
    shading = ShadingParams(lighting="brdf1", melanin=0.2, blood=0.5, specular=0.4, shininess=30.0)
    light = np.array([0.4, -0.3, 0.866])
    r.set_mode("overview")
    r.set_shading(shading)
    r.set_light(light)
    r.set_view((15.0, 5.0))
    img = r.render()
    cam = Camera(r)
    mask, p = hit_cylinder(cam)
    n_view = cam.to_view(np.stack([p[..., 0], np.zeros(mask.shape), p[..., 2]], axis=-1))
    # Overview is Blinn with the skin material whatever the lighting model (sec. 5.1 (8)).
    ref = reference(n_view, mask, light / np.linalg.norm(light), cam.view_vector(p), shading.replace(lighting="blinn"))
    valid = inside(mask) & (n_view[..., 2] > 0.3) & (np.abs(p[..., 1]) < 0.97)
    compare(img, ref, valid, "overview cylinder")


def test_overview_flat_quad_is_eq_4_12(quad_renderer):
    r = quad_renderer
    shading = ShadingParams(melanin=0.2, blood=0.5, specular=0.2, shininess=100.0)
    r.set_mode("overview")
    r.set_shading(shading)
    r.set_light((0.0, 0.0, 1.0))
    r.set_view((0.0, 0.0))
    img = r.render()
    mask, _ = hit_plane(Camera(r))
    want = np.round(display_colour(sh.shade_blinn([0, 0, 1.0], [0, 0, 1.0], [0, 0, 1.0], shading)) * 255)
    got = img[inside(mask)].astype(float)
    assert np.abs(got - want).max() <= 1.0, (got.mean(axis=0), want)


def test_user_lafortune_file(tmp_path, quad_renderer):
    """A loaded coefficient file drives BRDF1: with no lobes, c = 0.3 D + 0.7 pi (D/pi) cos(theta)."""
    path = tmp_path / "matte.json"
    path.write_text(json.dumps({"name": "matte", "diffuse_albedo": [0.6, 0.4, 0.2], "lobes": []}))
    r = quad_renderer
    r.set_normal_map(np.tile(np.array([0.0, 0.0, 1.0], np.float32), (4, 4, 1)))
    try:
        r.set_brdf(path)
        r.set_mode("wrinkles")
        r.set_shading(ShadingParams(lighting="brdf1"))
        light = np.array([0.6, 0.0, 0.8])
        r.set_light(light)
        r.set_view((0.0, 0.0))
        img = r.render()
        mask, _ = hit_plane(Camera(r))
        d = np.array([0.6, 0.4, 0.2])
        want = np.round(display_colour(0.3 * d + 0.7 * d * 0.8) * 255)
        assert np.abs(img[inside(mask)].astype(float) - want).max() <= 1.0
    finally:
        r.set_brdf(sh.default_lafortune())
        r.set_normal_map(quad_normal_map())


def test_normal_map_update_reuses_the_actors(quad_renderer):
    r = quad_renderer
    actors = dict(r.actors.actors)
    r.set_mode("wrinkles")
    r.set_shading(ShadingParams())
    r.set_light((0.0, 0.0, 1.0))
    r.set_view((0.0, 0.0))
    before = r.render()
    flipped = quad_normal_map()[:, ::-1].copy()
    flipped[..., 0] *= -1
    r.set_normal_map(flipped)
    try:
        after = r.render()
        assert r.actors.actors == actors
        assert np.abs(after.astype(int) - before.astype(int)).max() > 20
    finally:
        r.set_normal_map(quad_normal_map())
    assert np.array_equal(r.render(), before)


# --- errors -------------------------------------------------------------------------------------------------


def test_glsl_compile_error_raises_instead_of_rendering_black(monkeypatch):
    real = rs.load_glsl

    def broken(name):
        text = real(name)
        return text + "\n  this is not GLSL;\n" if name == "wrinkles" else text

    from skinviz.render import actors

    monkeypatch.setattr(actors, "load_glsl", broken)  # the name SkinActors reads its shaders through
    with rs.SkinRenderer(quad_scene(quad_normal_map()), size=(32, 24)) as r:
        with pytest.raises(rs.ShaderError, match="(?i)shader|compile|error"):
            r.render()


def test_bad_inputs_are_reported():
    nm = quad_normal_map()
    with pytest.raises(ValueError, match="normal_map"):
        quad_scene(nm[..., :2])
    with pytest.raises(ValueError, match="faces"):
        rs.SkinScene(points=np.zeros((3, 3)), faces=[[0, 1, 3]], normals=np.zeros((3, 3)), tcoords=np.zeros((3, 2)))
    with rs.SkinRenderer(quad_scene(nm), size=(32, 24)) as r:
        with pytest.raises(ValueError, match="mode"):
            r.set_mode("shiny")
        with pytest.raises(ValueError, match="light"):
            r.set_light((0.0, 0.0, 0.0))


# --- the display modes -------------------------------------------------------------------------------------


def test_height_mode_shows_the_height_field():
    H, W = 48, 64
    U, V = texel_uv(H, W)
    height = (0.5 + 0.4 * np.sin(2 * np.pi * U) * np.cos(2 * np.pi * 2 * V)).astype(np.float32)
    height[: H // 4] = np.minimum(height[: H // 4], 0.2)  # a dark band at the top rows = large t
    with rs.SkinRenderer(quad_scene(quad_normal_map(), height=height), size=SIZE, mode="height",
                         mipmap=False) as r:  # the reference samples bilinearly
        img = r.render()
        cam = Camera(r)
    mask, p = hit_plane(cam)
    u, v = quad_uv(p[..., 0], p[..., 1])
    # the reference: NumPy's colour map of the bilinearly sampled height, stretched to its range
    ref = height_colors(sample_repeat(height, u, v)[..., 0], height_low(height))
    ref[~mask] = 0
    compare(img, ref, inside(mask), "height")
    # the top of the image (large y = large v = top rows of the array) is where the dark band is:
    # the deepest colour there, the skin colour where h is highest
    top = inside(mask) & (v > 0.8)
    assert img[top][:, 2].mean() < 0.6 * 255 and img[top][:, 0].mean() < 0.3 * 255


def test_height_mode_makes_shallow_furrows_readable():
    """Furrows only 0.1 deep (h = 0.9 on 1.0) use the full range of the colour map: the
    deepest colour in the furrow, the skin colour beside it."""
    H, W = 48, 64
    height = np.ones((H, W), np.float32)
    height[:, W // 2 - 6:W // 2 + 6] = 0.9
    with rs.SkinRenderer(quad_scene(quad_normal_map(), height=height), size=SIZE, mode="height",
                         mipmap=False) as r:  # the reference samples bilinearly
        img = r.render().astype(np.float64) / 255.0
        cam = Camera(r)
    mask, p = hit_plane(cam)
    u, v = quad_uv(p[..., 0], p[..., 1])
    h = sample_repeat(height, u, v)[..., 0]
    ok = inside(mask)
    compare((img * 255).round(), height_colors(h, 0.9), ok, "shallow height")
    furrow, skin = ok & (h < 0.901), ok & (h > 0.999)
    assert furrow.sum() > 100 and skin.sum() > 100
    assert np.allclose(img[furrow].mean(axis=0), HEIGHT_DEEP, atol=0.03)
    assert np.allclose(img[skin].mean(axis=0), HEIGHT_SKIN, atol=0.03)


def _edit_scene(edited):
    base = quad_scene(quad_normal_map(), n=4)
    k = len(base.points)
    d1 = np.tile([1.0, 0.0, 0.0], (k, 1))
    d2 = np.tile([0.0, 1.0, 0.0], (k, 1))
    base.glyph_points = base.points.copy()
    base.glyph_d1, base.glyph_d2 = d1, d2
    base.edited = edited(k)
    base.glyph_scale = 0.12
    return rs.SkinScene(**{f: getattr(base, f) for f in base.__dataclass_fields__})


def _colour_counts(img):
    r, g, b = (img[..., i].astype(int) for i in range(3))
    red = (r > 200) & (g < 60) & (b < 60)
    green = (g > 200) & (r < 60) & (b < 60)
    blue = (b > 200) & (r < 60) & (g < 60)
    white = (r > 150) & (np.abs(r - g) < 5) & (np.abs(g - b) < 5)
    return red.sum(), green.sum(), blue.sum(), white.sum()


def test_edit_vectors_mode_colours_and_only_edited():
    def edited(k):
        e = np.zeros(k, bool)
        e[[6, 12]] = True
        return e

    with rs.SkinRenderer(_edit_scene(edited), size=SIZE, mode="edit") as r:
        r.set_view((0.0, 0.0))
        all_img = r.render()
        red, green, blue, white = _colour_counts(all_img)
        assert red > 200 and green > 200 and blue > 25 and white > 5000, (red, green, blue, white)
        r.set_only_edited(True)
        some = _colour_counts(r.render())
        assert 10 < some[0] < red / 4 and 10 < some[1] < green / 4, (some, red, green)
        assert some[2] == blue  # the vertices are all still shown
    # no edited vectors: none shown
    with rs.SkinRenderer(_edit_scene(lambda k: np.zeros(k, bool)), size=SIZE, mode="edit", only_edited=True) as r:
        red, green, blue, _ = _colour_counts(r.render())
        assert red == 0 and green == 0 and blue > 25


def test_edit_mesh_is_flat_shaded_white():
    s = cylinder_scene(cylinder_normal_map())
    with rs.SkinRenderer(s, size=SIZE, mode="edit") as r:
        r.set_view((0.0, 0.0))
        img = r.render()
    mask, _ = hit_cylinder(Camera(r))
    px = img[inside(mask, 3)].astype(int)
    blue = (px[:, 2] > 200) & (px[:, 0] < 60) & (px[:, 1] < 60)
    grey = (np.abs(px[:, 0] - px[:, 1]) <= 1) & (np.abs(px[:, 1] - px[:, 2]) <= 1)
    assert blue.sum() > 100  # the vertices (dense rings on this cylinder)
    assert grey[~blue].mean() > 0.97  # white material under a white light
    assert px[:, 0].max() >= 250  # lit white where the surface faces the light


def test_wrinkles_differs_from_overview_and_modes_differ(quad_renderer):
    r = quad_renderer
    r.set_shading(ShadingParams())
    r.set_light((0.0, 0.0, 1.0))
    r.set_view((0.0, 0.0))
    imgs = {}
    for m in ("wrinkles", "overview", "height", "edit"):
        r.set_mode(m)
        imgs[m] = r.render()
    mask, _ = hit_plane(Camera(r))
    assert imgs["overview"][inside(mask)].std(axis=0).max() < 1.0  # flat: one colour
    assert imgs["wrinkles"][inside(mask)].std(axis=0).max() > 5.0  # the normal map shows
    keys = list(imgs)
    for i in range(len(keys)):
        for j in range(i + 1, len(keys)):
            assert not np.array_equal(imgs[keys[i]], imgs[keys[j]]), (keys[i], keys[j])


def test_plain_vtk_overview_is_close_to_the_skin_shader():
    """VTK's own lighting (the benchmark's baseline, linear output) is the skin shader's maths
    with ``output='linear'``."""
    with rs.SkinRenderer(cylinder_scene(cylinder_normal_map()), size=SIZE, output="linear") as r:
        r.set_shading(ShadingParams(specular=0.0))
        r.set_light((0.0, 0.0, 1.0))
        r.set_view((0.0, 0.0))
        r.set_mode("overview")
        ours = r.render().astype(int)
        r.actors.set_overview_shading("vtk")
        vtk_img = r.render().astype(int)
        mask, _ = hit_cylinder(Camera(r))
    assert np.abs(ours - vtk_img)[inside(mask)].max() <= 2  # same diffuse/ambient maths


@pytest.mark.parametrize("mode", ["wrinkles", "overview"])
def test_output_is_the_srgb_encoding_of_the_linear_shading(mode):
    """The default output is the IEC 61966-2-1 encoding of what ``output='linear'`` writes (up to
    the 8-bit rounding of the linear frame), so the shading itself is linear; the height field
    (display colours) is the same either way."""
    imgs = {}
    for output in ("linear", "srgb"):
        with rs.SkinRenderer(quad_scene(quad_normal_map(), height=np.full((8, 8), 0.5, np.float32)),
                             size=SIZE, output=output) as r:
            r.set_shading(ShadingParams(melanin=0.3, blood=0.4))
            r.set_light((0.3, 0.5, 0.81))
            r.set_mode(mode)
            imgs[output] = r.render().astype(float)
            r.set_mode("height")
            imgs[output + "_height"] = r.render()
            mask, _ = hit_plane(Camera(r))
    ok = inside(mask)
    lin, enc = imgs["linear"][ok] / 255, imgs["srgb"][ok] / 255
    # the slope of the curve bounds what half a grey level of linear rounding becomes
    slope = np.where(lin <= 0.0031308, 12.92, 1.055 / 2.4 * np.maximum(lin, 1e-3) ** (1 / 2.4 - 1))
    err = np.abs(enc - display_colour(lin))
    assert (err <= (0.5 * slope + 0.6) / 255).all(), err.max() * 255
    assert enc.mean() > lin.mean() + 0.1  # really encoded: brighter
    assert np.array_equal(imgs["linear_height"], imgs["srgb_height"])


def test_output_must_be_srgb_or_linear():
    with pytest.raises(ValueError, match="output"):
        rs.SkinRenderer(quad_scene(quad_normal_map()), size=(32, 24), output="gamma")


# --- off-screen output ----------------------------------------------------------------------------------------


def test_render_image_and_determinism(tmp_path):
    s = cylinder_scene(cylinder_normal_map())
    opts = dict(mode="wrinkles", shading=ShadingParams(lighting="brdf2"), size=(96, 64), view=(20.0, 5.0))
    a = rs.render_image(s, **opts)
    b = rs.render_image(s, **opts)
    assert a.shape == (64, 96, 3) and a.dtype == np.uint8
    assert np.array_equal(a, b)  # two windows, same pixels
    with rs.SkinRenderer(s, size=(96, 64), mode="wrinkles", shading=ShadingParams(lighting="brdf2")) as r:
        r.set_view((20.0, 5.0))
        first = r.render()
        assert np.array_equal(first, r.render())  # the same window twice
        assert np.array_equal(first, a)
    path = tmp_path / "shot.png"
    c = rs.save_screenshot(path, s, **opts)
    assert np.array_equal(c, a)
    import OpenImageIO as oiio

    back = oiio.ImageBuf(str(path)).get_pixels(oiio.UINT8)
    assert np.array_equal(back, a)


def test_renderer_accepts_a_plotter_like_object():
    import pyvista as pv

    pl = pv.Plotter(off_screen=True, window_size=[64, 48], lighting="none")
    try:
        actors = rs.SkinActors(pl, quad_scene(quad_normal_map()), mode="overview")
        assert sum(a.GetVisibility() for a in actors.actors.values()) == 1
        actors.set_mode("edit")
        assert sum(a.GetVisibility() for a in actors.actors.values()) == 4
        actors.remove()
        assert not any(a in pl.renderer.actors.values() for a in actors.actors.values())
    finally:
        pl.close()


def test_headless_environment_is_configured_before_vtk_is_imported():
    """No display: the renderer's import sets up EGL; importing skinviz, its pipeline or the render
    package's VTK-free modules leaves the environment alone."""
    drop = ("DISPLAY", "WAYLAND_DISPLAY", "VTK_DEFAULT_OPENGL_WINDOW", "PYVISTA_OFF_SCREEN")
    env = {k: v for k, v in os.environ.items() if k not in drop}
    code = ("import os; before = dict(os.environ)\n"
            "import skinviz, skinviz.render, skinviz.pipeline, skinviz.api\n"
            "same = before == dict(os.environ)\n"
            "import skinviz.render.renderer\n"
            "print(same, os.environ['VTK_DEFAULT_OPENGL_WINDOW'], os.environ['PYVISTA_OFF_SCREEN'])")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["True", "vtkEGLRenderWindow", "true"]


def test_render_image_takes_a_lafortune_file(tmp_path):
    path = tmp_path / "grey.json"
    path.write_text(json.dumps({"diffuse_albedo": 0.5, "lobes": [{"Cxy": -1.0, "Cz": 0.9, "n": 12.0}]}))
    s = quad_scene(np.tile(np.array([0.0, 0.0, 1.0], np.float32), (4, 4, 1)))
    img = rs.render_image(s, shading=ShadingParams(lighting="brdf1"), size=(64, 48), brdf1=path)
    b = sh.load_lafortune(path)
    want = np.round(display_colour(sh.shade_lafortune([0, 0, 1.0], [0, 0, 1.0], [0, 0, 1.0], b)) * 255)
    assert np.abs(img[24, 32].astype(float) - want).max() <= 1.0
    assert img[24, 32, 0] == img[24, 32, 1] == img[24, 32, 2]


def test_benchmark_smoke():
    from skinviz.bench import render as bench

    rows = bench.bench_render(size=(64, 48), frames=2, warmup=1, texture_size=64, verbose=False)
    assert [r.case for r in rows] == [c[0] for c in bench.CASES]
    assert rows[0].ratio == 1.0 and all(r.fps > 0 for r in rows)
    assert "wrinkles brdf1" in bench.format_table(rows)


def test_mipmapped_sampling_renders_and_stays_close():
    s = quad_scene(quad_normal_map())
    with rs.SkinRenderer(s, size=SIZE, mipmap=False) as r:
        plain = r.render()
    mip = rs.render_image(quad_scene(quad_normal_map()), size=SIZE, mipmap=True)
    # the map is magnified here (128 texels over 160 pixels), so mipmapping changes little
    assert np.abs(mip.astype(int) - plain.astype(int)).mean() < 1.0


def test_set_glyphs_replaces_the_vectors():
    s = _edit_scene(lambda k: np.zeros(k, bool))
    with rs.SkinRenderer(s, size=SIZE, mode="edit") as r:
        before = _colour_counts(r.render())
        k = len(s.glyph_points)
        r.actors.set_glyphs(s.glyph_points, 2.0 * s.glyph_d1, np.zeros((k, 3)), scale=0.12)
        after = _colour_counts(r.render())
    assert after[0] > 1.5 * before[0]  # red vectors twice as long
    assert after[1] == 0  # zero vectors are not drawn
