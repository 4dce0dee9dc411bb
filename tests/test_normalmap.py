"""Normal maps (thesis sec. 4.1): eq. 4.10 / 4.11 against analytic height fields."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from _synth import grid_mesh

from skinviz.params import FurrowParams
from skinviz.wrinkles.furrows import prepare_mesh
from skinviz.wrinkles.normalmap import (
    base_normals,
    bump_factors,
    decode_normals,
    encode_normals,
    normal_maps,
    perturb_normals,
)


def _st(H, W):
    j, i = np.meshgrid(np.arange(W), np.arange(H))
    return j + 0.5, H - i - 0.5


def test_ramp_in_s_tilts_the_normal_against_the_slope():
    H, W = 12, 16
    tex = grid_mesh(W, H, n=2)
    s, t = _st(H, W)
    a, k = 0.01, 0.5
    h = (0.5 + a * s).astype(np.float32)
    world, tangent = normal_maps(tex, h, k)
    # forward difference h(s + 1) - h(s) = a: N'' = (-k a, 0, 1) / |.|, except the last column (0)
    expect = np.array([-k * a, 0.0, 1.0]) / np.linalg.norm([-k * a, 0.0, 1.0])
    inner = world[:, :-1]
    np.testing.assert_allclose(inner.reshape(-1, 3), np.tile(expect, (H * (W - 1), 1)), atol=2e-6)
    np.testing.assert_allclose(world[:, -1], np.tile([0.0, 0.0, 1.0], (H, 1)), atol=1e-7)
    np.testing.assert_allclose(tangent, world, atol=1e-6)  # flat base: tangent frame = texture frame


def test_ramp_in_t_uses_the_row_above():
    # t is up and image row 0 is the top: dh/dt = h[i-1] - h[i]
    H, W = 10, 8
    tex = grid_mesh(W, H, n=2)
    s, t = _st(H, W)
    b, k = 0.02, 1.0
    h = (0.3 + b * t).astype(np.float32)
    world, _ = normal_maps(tex, h, k)
    expect = np.array([0.0, -k * b, 1.0]) / np.linalg.norm([0.0, -k * b, 1.0])
    np.testing.assert_allclose(world[1:].reshape(-1, 3), np.tile(expect, ((H - 1) * W, 1)), atol=2e-6)
    np.testing.assert_allclose(world[0], np.tile([0.0, 0.0, 1.0], (W, 1)), atol=1e-7)  # top row: 0


@pytest.mark.parametrize("periodic", [False, True])
def test_matches_the_numpy_reference_on_a_tilted_surface(periodic):
    H, W = 20, 24
    n = np.array([0.3, -0.2, 0.9])
    tex = grid_mesh(W, H, n=3, normal=tuple(n), periodic=periodic)
    rng = np.random.default_rng(0)
    h = rng.uniform(0.0, 1.0, (H, W)).astype(np.float32)
    world, _ = normal_maps(tex, h, 0.7)
    base = np.tile(n / np.linalg.norm(n), (H, W, 1))
    ref = perturb_normals(base, h, 0.7, periodic=periodic)
    np.testing.assert_allclose(world, ref, atol=2e-6)


@pytest.mark.parametrize("periodic", [False, True])
@pytest.mark.parametrize("W", [23, 24, 5])
def test_world_map_alone_is_the_world_map_drawn_with_the_tangent_map(periodic, W):
    # the world map alone takes a four-texel loop; with the tangent map, the texel-by-texel one:
    # the same values bit for bit, inside and outside the mesh, at the seam and the last column
    H = 17
    x0, x1 = (0.0, float(W)) if periodic else (1.0, W - 0.5)   # (periodic: inside on both sides of the seam)
    tex = grid_mesh(W, H, n=3, x0=x0, y0=2, x1=x1, y1=H - 1, normal=(0.3, -0.2, 0.9), periodic=periodic)
    rng = np.random.default_rng(W)
    h = rng.uniform(0.0, 1.0, (H, W)).astype(np.float32)
    h[4, 2], h[6, 3], h[8, W - 1], h[0, 1] = np.nan, np.inf, -np.inf, np.nan
    fid = prepare_mesh(tex).faceid()
    assert (fid < 0).any() and (fid >= 0).any()
    for k, threads in ((0.7, 1), (0.7, 2), (1e6, 1)):
        alone, none = normal_maps(tex, h, k, tangent=False, threads=threads)
        both, _ = normal_maps(tex, h, k, threads=threads)
        assert none is None
        np.testing.assert_array_equal(alone, both)
    clean = rng.uniform(0.0, 1.0, (H, W)).astype(np.float32)
    alone, _ = normal_maps(tex, clean, 0.7, tangent=False)
    inside = fid >= 0
    ref = perturb_normals(base_normals(tex), clean, 0.7, periodic=periodic)
    np.testing.assert_allclose(alone[inside], ref[inside], atol=2e-6)


def test_sinusoid_height_matches_analytic_slopes():
    # h = A sin(w s): eq. 4.11's forward difference of the exact function, through eq. 4.10
    H, W = 8, 64
    tex = grid_mesh(W, H, n=2)
    s, t = _st(H, W)
    A, w, k = 0.3, 2 * np.pi / 32, 0.8
    h = (0.5 + A * np.sin(w * s)).astype(np.float32)
    world, _ = normal_maps(tex, h, k)
    hs = (0.5 + A * np.sin(w * (s + 1))).astype(np.float32).astype(np.float64) - h
    N = np.stack([-k * hs, np.zeros_like(hs), np.ones_like(hs)], -1)
    N /= np.linalg.norm(N, axis=-1, keepdims=True)
    np.testing.assert_allclose(world[:, :-1], N[:, :-1], atol=2e-6)


def test_tangent_space_reconstructs_the_world_normal():
    H, W = 16, 16
    n = np.array([0.5, 0.3, 0.8]) / np.linalg.norm([0.5, 0.3, 0.8])
    tex = grid_mesh(W, H, n=2, normal=tuple(n))
    h = np.random.default_rng(1).uniform(0.2, 0.8, (H, W)).astype(np.float32)
    world, tangent = normal_maps(tex, h, 1.0)
    T = np.array([n[2], 0.0, -n[0]]) / np.hypot(n[2], n[0])
    B = np.cross(n, T)
    np.testing.assert_allclose(T @ n, 0.0, atol=1e-15)
    recon = tangent[..., :1] * T + tangent[..., 1:2] * B + tangent[..., 2:3] * n
    np.testing.assert_allclose(recon, world, atol=2e-6)
    # T points along increasing s on the surface (positive e_s component), B along increasing t
    assert T[0] > 0 and B[1] > 0
    # unperturbed: (0, 0, 1)
    _, flat = normal_maps(tex, np.ones((H, W), np.float32), 1.0)
    np.testing.assert_allclose(flat, np.tile([0, 0, 1.0], (H, W, 1)), atol=1e-6)


def test_base_normals_interpolate_linearly_over_the_projected_triangle():
    H, W = 12, 12
    tex = grid_mesh(W, H, n=1)  # two triangles over the whole grid
    nz = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [0.0, 1.0, 1.0], [1.0, 1.0, 1.0]])
    nz /= np.linalg.norm(nz, axis=1, keepdims=True)
    tex = dataclasses.replace(tex, normals=nz)
    got = base_normals(tex)
    s, t = _st(H, W)
    u, v = s / W, t / H
    # vertex order of grid_mesh(n=1): (0,0), (W,0), (0,H), (W,H); faces (0,1,3) and (0,3,2)
    lower = u >= v
    b = np.where(lower[..., None],
                 np.stack([1 - u, u - v, np.zeros_like(u), v], -1),
                 np.stack([1 - v, np.zeros_like(u), v - u, u], -1))
    ref = b @ nz
    ref /= np.linalg.norm(ref, axis=-1, keepdims=True)
    np.testing.assert_allclose(got, ref, atol=1e-6)


def test_outside_the_mesh_is_flat_and_untouched_by_h():
    tex = grid_mesh(20, 20, n=2, x0=5, y0=5, x1=15, y1=15, normal=(0.2, 0.1, 1.0))
    fid = prepare_mesh(tex).faceid()
    h = np.random.default_rng(2).uniform(0, 1, (20, 20)).astype(np.float32)
    world, tangent = normal_maps(tex, h, 1.0)
    out = fid < 0
    np.testing.assert_array_equal(world[out], np.tile([0, 0, 1.0], (out.sum(), 1)))
    np.testing.assert_array_equal(tangent[out], np.tile([0, 0, 1.0], (out.sum(), 1)))
    assert (np.abs(world[~out] - [0, 0, 1.0]).max(axis=1) > 1e-3).all()


def test_bump_factor_units():
    assert bump_factors(FurrowParams(bump=0.4)) == (0.4, 0.4)
    ks, kt = bump_factors(FurrowParams(bump=0.5, units="mm", relief_um=200.0), texel_size=0.1)
    assert np.isclose(ks, 0.5 * 0.2 / 0.1) and ks == kt


def test_encode_decode_round_trip():
    v = np.random.default_rng(3).normal(size=(5, 7, 3))
    v /= np.linalg.norm(v, axis=-1, keepdims=True)
    np.testing.assert_allclose(decode_normals(encode_normals(v)), v, atol=1e-6)
    np.testing.assert_array_equal(encode_normals(np.array([0.0, 0.0, 1.0])), [0.5, 0.5, 1.0])


def test_shape_errors_are_quoted():
    tex = grid_mesh(8, 8)
    with pytest.raises(ValueError, match=r"h has shape \(8, 9\)"):
        normal_maps(tex, np.ones((8, 9)), 0.5)
