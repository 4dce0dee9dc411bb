"""The NumPy reference of the skin colour models (skinviz.render.shading) against hand-computed values,
Table 5.1 / eq. 5.7, and the sanity figures of data/brdf/README.md."""
from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from skinviz.params import ParameterError, ShadingParams
from skinviz.render import shading as sh

Z = np.array([0.0, 0.0, 1.0])


def _dir(theta_deg: float, phi_deg: float = 0.0) -> np.ndarray:
    t, p = math.radians(theta_deg), math.radians(phi_deg)
    return np.array([math.sin(t) * math.cos(p), math.sin(t) * math.sin(p), math.cos(t)])


# --- eq. 5.7, Table 5.1 ---------------------------------------------------------------------------


def test_skin_diffuse_color_table_5_1():
    np.testing.assert_allclose(sh.skin_diffuse_color(0, 0), [0.97, 0.87, 0.67])
    np.testing.assert_allclose(sh.skin_diffuse_color(1, 0), [0.28, 0.16, 0.0], atol=1e-12)  # blue -0.23 clipped
    np.testing.assert_allclose(sh.skin_diffuse_color(0, 1), [0.97, 0.63, 0.43])
    # The thesis's default material (Table 6.2): melanin 0.2, blood 0.5.
    np.testing.assert_allclose(sh.skin_diffuse_color(0.2, 0.5), [0.832, 0.608, 0.370])
    # Outside the colour cube the plane is clipped (green would be -0.08).
    np.testing.assert_allclose(sh.skin_diffuse_color(1, 1), [0.28, 0.0, 0.0], atol=1e-12)


def test_skin_diffuse_color_vectorised():
    m = np.array([[0.0, 0.2], [0.5, 1.0]])
    b = np.array([[0.5, 0.5], [0.0, 0.3]])
    out = sh.skin_diffuse_color(m, b)
    assert out.shape == (2, 2, 3)
    np.testing.assert_allclose(out[0, 1], sh.skin_diffuse_color(0.2, 0.5))


# --- Blinn (eq. 4.12-4.14) -------------------------------------------------------------------------


def test_blinn_normal_incidence():
    p = ShadingParams(melanin=0.2, blood=0.5, specular=0.2, shininess=100)
    r = np.array([0.832, 0.608, 0.370])
    np.testing.assert_allclose(sh.shade_blinn(Z, Z, Z, p), 0.3 * r + 0.7 * r + 0.7 * 0.2)


def test_blinn_oblique_light_hand_computed():
    p = ShadingParams(melanin=0.0, blood=0.0, specular=0.5, shininess=10)
    r = np.array([0.97, 0.87, 0.67])
    L = _dir(60.0)  # cos(theta) = 0.5; H is 30 degrees off the normal
    expected = 0.3 * r + 0.7 * r * 0.5 + 0.7 * 0.5 * math.cos(math.radians(30)) ** 10
    np.testing.assert_allclose(sh.shade_blinn(Z, L, Z, p), expected)


def test_blinn_light_behind_is_ambient_only():
    p = ShadingParams(specular=1.0, shininess=1.0)
    r = sh.skin_diffuse_color(p.melanin, p.blood)
    L = _dir(100.0)
    V = _dir(-80.0)  # H is near the normal, but the light is below the surface: no highlight
    np.testing.assert_allclose(sh.shade_blinn(Z, L, V, p), 0.3 * r)


def test_blinn_shininess_zero_is_constant_highlight():
    p = ShadingParams(melanin=0.0, blood=0.0, specular=0.4, shininess=0.0)
    r = np.array([0.97, 0.87, 0.67])
    L = _dir(45.0)
    np.testing.assert_allclose(sh.shade_blinn(Z, L, Z, p), 0.3 * r + 0.7 * r * math.cos(math.pi / 4) + 0.7 * 0.4)


def test_blinn_broadcasts():
    rng = np.random.default_rng(1)
    N = rng.normal(size=(4, 5, 3))
    N /= np.linalg.norm(N, axis=-1, keepdims=True)
    out = sh.shade_blinn(N, Z, Z)
    assert out.shape == (4, 5, 3)
    np.testing.assert_allclose(out[2, 3], sh.shade_blinn(N[2, 3], Z, Z))


# --- Lafortune (eq. 4.15, 4.16) and the data/brdf sanity figures ----------------------------------------


@pytest.mark.parametrize(
    ("theta", "expected_red"), [(0.0, 0.165), (60.0, 0.331), (85.0, 3.11)]
)
def test_lafortune_mirror_direction_matches_readme(theta, expected_red):
    L = _dir(theta, 0.0)
    V = _dir(theta, 180.0)
    f = sh.lafortune_brdf(Z, L, V)
    assert f[0] == pytest.approx(expected_red, rel=4e-3)


def _directional_albedo(theta_deg: float, brdf: sh.LafortuneBRDF, *, lobes_only: bool = False, n: int = 700):
    th = (np.arange(n) + 0.5) / n * (np.pi / 2)
    ph = (np.arange(2 * n) + 0.5) / (2 * n) * (2 * np.pi)
    T, P = np.meshgrid(th, ph, indexing="ij")
    V = np.stack([np.sin(T) * np.cos(P), np.sin(T) * np.sin(P), np.cos(T)], axis=-1)
    f = sh.lafortune_brdf(Z, _dir(theta_deg), V, brdf)
    if lobes_only:
        f = f - brdf.diffuse_albedo / np.pi
    w = (np.cos(T) * np.sin(T))[..., None] * (np.pi / 2 / n) * (2 * np.pi / (2 * n))
    return (f * w).sum(axis=(0, 1))


@pytest.mark.parametrize(
    ("theta", "expected"),
    [(0.0, (0.460, 0.324, 0.354)), (60.0, (0.492, 0.369, 0.396)), (85.0, (0.645, 0.523, 0.542))],
)
def test_lafortune_directional_albedo_matches_readme(theta, expected):
    a = _directional_albedo(theta, sh.default_lafortune())
    np.testing.assert_allclose(a, expected, atol=3e-3)


def test_lafortune_lobes_alone_match_readme():
    a = _directional_albedo(0.0, sh.default_lafortune(), lobes_only=True)
    np.testing.assert_allclose(a, (0.031, 0.022, 0.022), atol=1.5e-3)


def test_lafortune_colour_eq_4_16():
    b = sh.default_lafortune()
    L = _dir(40.0)
    V = _dir(20.0, 90.0)
    f = sh.lafortune_brdf(Z, L, V, b)
    cos_t = math.cos(math.radians(40.0))
    np.testing.assert_allclose(sh.shade_lafortune(Z, L, V, b), 0.3 * b.diffuse_albedo + 0.7 * math.pi * f * cos_t)
    np.testing.assert_allclose(
        sh.shade_lafortune(Z, L, V, b, light_scale=1.0), 0.3 * b.diffuse_albedo + 0.7 * f * cos_t
    )
    # Light below the surface: ambient only (r_ambient = D, sec. 5.3).
    np.testing.assert_allclose(sh.shade_lafortune(Z, _dir(120.0), V, b), 0.3 * b.diffuse_albedo)


def test_lafortune_is_isotropic_and_reciprocal():
    b = sh.default_lafortune()
    L, V = _dir(30.0, 10.0), _dir(50.0, 200.0)
    f = sh.lafortune_brdf(Z, L, V, b)
    np.testing.assert_allclose(sh.lafortune_brdf(Z, V, L, b), f)
    rot = _dir(30.0, 70.0), _dir(50.0, 260.0)  # both turned 60 degrees about the normal
    np.testing.assert_allclose(sh.lafortune_brdf(Z, *rot, b), f, rtol=1e-12)


def test_lafortune_lobe_hand_computed():
    b = sh.LafortuneBRDF(diffuse_albedo=[0.0, 0.0, 0.0], cxy=[[-1.0, -1.0, -1.0]], cz=[[1.0, 0.5, 2.0]],
                         n=[[2.0, 1.0, 3.0]])
    L, V = _dir(60.0), _dir(60.0, 180.0)  # u.v - uz vz = -0.75, uz vz = 0.25
    base = np.array([0.75 + 0.25, 0.75 + 0.125, 0.75 + 0.5])
    np.testing.assert_allclose(sh.lafortune_brdf(Z, L, V, b), base ** np.array([2.0, 1.0, 3.0]))
    # a negative lobe contributes nothing
    b2 = sh.LafortuneBRDF(diffuse_albedo=[0.3] * 3, cxy=[[1.0] * 3], cz=[[-1.0] * 3], n=[[2.0] * 3])
    np.testing.assert_allclose(sh.lafortune_brdf(Z, Z, Z, b2), [0.3 / math.pi] * 3)


SHARP = sh.LafortuneBRDF(
    diffuse_albedo=(0.3, 0.2, 0.1), cxy=[[-1.0] * 3, [-0.5] * 3], cz=[[1.0] * 3, [0.4] * 3], n=[[64.0] * 3, [4.0] * 3]
)


def _lit_normals(L, count=40000, seed=0):
    rng = np.random.default_rng(seed)
    N = rng.normal(size=(count, 3))
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    return N[N @ L > 0]


def test_lafortune_depends_on_the_normal_only_through_the_products():
    rng = np.random.default_rng(1)
    N, L, V = (v / np.linalg.norm(v, axis=1, keepdims=True) for v in rng.normal(size=(3, 500, 3)))
    want = sh.lafortune_brdf(N, L, V)
    got = sh.lafortune_brdf_products(np.sum(L * V, axis=1), np.sum(N * L, axis=1) * np.sum(N * V, axis=1))
    np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("l_dot_v", [-1.0, -0.6, 0.0, 0.35, 0.81, 1.0])
def test_lafortune_table_covers_the_range_and_is_exact_at_the_nodes(l_dot_v):
    t = sh.lafortune_table(l_dot_v)
    assert t.size == sh.LAFORTUNE_TABLE_SIZE and t.p0 == pytest.approx((l_dot_v - 1) / 2)
    # (N.L)(N.V) of unit vectors lies in [p0, p0 + 1]
    c = l_dot_v
    L = np.array([math.sqrt(1 - c * c), 0.0, c])
    N = _lit_normals(L)
    p = (N @ L) * N[:, 2]
    assert p.min() >= t.p0 - 1e-12 and p.max() <= t.p0 + 1 + 1e-12
    nodes = t.p0 + np.arange(t.size) / (t.size - 1)
    np.testing.assert_allclose(t.lookup(nodes), sh.lafortune_brdf_products(c, nodes), rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("brdf", [None, SHARP], ids=["skin", "sharp n=64"])
def test_lafortune_table_interpolation_error_is_far_below_a_grey_level(brdf):
    """The table of the renderer's orthographic path against the analytic model, in the final colour
    c = 0.3 D + 0.7 pi f_r max(0, N.L), over random lit normals and the whole range of L.V."""
    b = sh.default_lafortune() if brdf is None else brdf
    worst = 0.0
    for c in np.linspace(-1.0, 1.0, 41):
        t = sh.lafortune_table(c, b)
        L = np.array([math.sqrt(max(0.0, 1 - c * c)), 0.0, c])
        N = _lit_normals(L, count=20000, seed=int(100 * (c + 1)))
        uz = N @ L
        ref = sh.shade_lafortune(N, L, Z, b)
        got = sh.I_AMBIENT * b.diffuse_albedo + sh.I_LIGHT * sh.LIGHT_SCALE * t.lookup(uz * N[:, 2]) * uz[:, None]
        worst = max(worst, float(np.abs(np.clip(got, 0, 1) - np.clip(ref, 0, 1)).max()))
    # measured: 0.05/255 (skin), 0.11/255 (sharp)
    assert worst < 0.25 / 255, f"{worst * 255:.3f}/255"


def test_lafortune_table_rejects_a_single_node():
    with pytest.raises(ValueError, match="size"):
        sh.lafortune_table(1.0, size=1)


def test_load_lafortune_bundled_file_and_round_trip(tmp_path):
    b = sh.default_lafortune()
    assert b.lobe_count == 3
    np.testing.assert_allclose(b.diffuse_albedo, [0.428425, 0.301341, 0.331054])
    np.testing.assert_allclose(b.n[2], [64.208486, 63.919687, 43.809866])
    p = tmp_path / "copy.json"
    p.write_text(json.dumps(b.to_dict()))
    c = sh.load_lafortune(p)
    for key in ("diffuse_albedo", "cxy", "cz", "n"):
        np.testing.assert_array_equal(getattr(c, key), getattr(b, key))


def test_load_lafortune_grey_scalars_and_equal_cx_cy(tmp_path):
    p = tmp_path / "grey.json"
    p.write_text(json.dumps({"diffuse_albedo": 0.5, "lobes": [{"Cx": -1.0, "Cy": -1.0, "Cz": 0.9, "n": 10}]}))
    b = sh.load_lafortune(p)
    np.testing.assert_array_equal(b.diffuse_albedo, [0.5] * 3)
    np.testing.assert_array_equal(b.cxy, [[-1.0] * 3])


@pytest.mark.parametrize(
    ("doc", "message"),
    [
        ({"lobes": []}, "missing"),
        ({"diffuse_albedo": [0.1, 0.2], "lobes": []}, "diffuse_albedo"),
        ({"diffuse_albedo": 0.5, "lobes": [{"Cx": -1, "Cy": -0.5, "Cz": 1, "n": 2}]}, "anisotropic"),
        ({"diffuse_albedo": 0.5, "lobes": [{"Cxy": -1, "Cz": 1, "n": 0}]}, "> 0"),
        ({"diffuse_albedo": 0.5, "lobes": [{"Cxy": -1, "n": 2}]}, "Cz"),
        ({"diffuse_albedo": 0.5, "channels": ["B", "G", "R"], "lobes": []}, "channels"),
        ({"diffuse_albedo": 0.5, "lobes": [{"Cxy": -1, "Cz": 1, "n": 2}] * 9}, "at most"),
        ({"diffuse_albedo": -0.1, "lobes": []}, ">= 0"),
    ],
)
def test_load_lafortune_rejects_bad_files(tmp_path, doc, message):
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(doc))
    with pytest.raises(ParameterError, match=message):
        sh.load_lafortune(p)


def test_load_lafortune_rejects_invalid_json(tmp_path):
    p = tmp_path / "bad.json"
    p.write_text("{not json")
    with pytest.raises(ParameterError, match="JSON"):
        sh.load_lafortune(p)


# --- BRDF2: Kelemen / Szirmay-Kalos with d'Eon & Luebke's skin parameters ---------------------------------


def test_kelemen_defaults_are_the_published_skin_values():
    k = sh.KelemenSkinBRDF()
    assert (k.f0, k.roughness, k.rho_s) == (0.028, 0.3, 0.18)
    np.testing.assert_allclose(k.albedo, sh.default_lafortune().diffuse_albedo)


def test_kelemen_normal_incidence_hand_computed():
    k = sh.KelemenSkinBRDF()
    spec = 0.18 * (1.0 / 0.09) * 0.028 / 4.0  # P_H(1) = 1/m^2, F(1) = F0, |L+V|^2 = 4
    assert sh.kelemen_specular(Z, Z, Z, k) == pytest.approx(spec)
    a = np.array(k.albedo)
    np.testing.assert_allclose(sh.shade_kelemen(Z, Z, Z, k), 0.3 * a + 0.7 * (a + spec))


def test_beckmann_ph_is_pi_times_a_normalised_distribution():
    m = 0.3
    n = 20000
    th = (np.arange(n) + 0.5) / n * (np.pi / 2)
    integral = np.sum(sh.beckmann_ph(np.cos(th), m) / np.pi * np.cos(th) * np.sin(th)) * (np.pi / 2 / n) * 2 * np.pi
    assert integral == pytest.approx(1.0, abs=1e-4)
    assert sh.beckmann_ph(-0.5, m) == 0.0


def test_schlick_fresnel_limits():
    assert sh.schlick_fresnel(1.0, 0.028) == pytest.approx(0.028)
    assert sh.schlick_fresnel(0.0, 0.028) == pytest.approx(1.0)


def test_kelemen_no_light_below_surface():
    k = sh.KelemenSkinBRDF()
    assert sh.kelemen_specular(Z, _dir(95.0), _dir(-60.0), k) == 0.0
    np.testing.assert_allclose(sh.shade_kelemen(Z, _dir(95.0), Z, k), 0.3 * np.array(k.albedo))


def test_kelemen_rejects_bad_parameters():
    with pytest.raises(ParameterError, match="roughness"):
        sh.KelemenSkinBRDF(roughness=0.0)
    with pytest.raises(ParameterError, match="albedo"):
        sh.KelemenSkinBRDF(albedo=(1.5, 0.2, 0.2))


def test_shade_dispatches_on_lighting():
    L, V = _dir(30.0), _dir(10.0, 45.0)
    for lighting, fn in (("blinn", None), ("brdf1", sh.shade_lafortune), ("brdf2", sh.shade_kelemen)):
        p = ShadingParams(lighting=lighting)
        want = sh.shade_blinn(Z, L, V, p) if fn is None else fn(Z, L, V)
        np.testing.assert_allclose(sh.shade(Z, L, V, p), want)


def test_importing_skinviz_and_shading_does_not_import_vtk():
    code = (
        "import sys, skinviz, skinviz.params, skinviz.render.shading, skinviz.render;"
        "bad = [m for m in sys.modules if m.startswith(('vtk', 'pyvista'))];"
        "assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
