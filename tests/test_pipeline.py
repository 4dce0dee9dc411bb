import dataclasses

import numpy as np

from skinviz.pipeline import Pipeline
from skinviz.project import load_preset
from skinviz.render.arrays import object_space_normals
from skinviz.wrinkles import _furrows
from skinviz.wrinkles.furrows import prepare_mesh
from skinviz.wrinkles.normalmap import base_normals


def smooth_object_normals(tex, prep, mesh):
    """The mesh's own vertex normals (object space) interpolated over the texels, normalised."""
    out = np.empty((tex.height, tex.width, 3), dtype=np.float32)
    _furrows.base_normals(*prep.mesh_args(), prep.faceid(), np.ascontiguousarray(mesh.N[tex.vertex_map]), out)
    return out


def check_object_space(name, resolution, max_deg, **projection):
    p = load_preset(name)
    p = dataclasses.replace(p, projection=p.projection.replace(resolution=resolution, **projection))
    pipe = Pipeline(p)
    tex = pipe.texture()
    prep = prepare_mesh(tex)
    n_tex = base_normals(tex)  # unperturbed normal map in the texture frame (sec. 4.1)
    obj = object_space_normals(tex, n_tex, prep)
    inside = prep.faceid() >= 0
    dst, _ = prep.gutter_index()
    outside = ~inside
    outside.ravel()[dst] = False  # an atlas's gutters hold the nearest chart texel's normal
    assert np.all(obj[outside] == 0)  # "no normal": the renderer falls back to the vertex normal
    ref = smooth_object_normals(tex, prep, pipe.mesh)
    cos = np.clip(np.einsum("ijk,ijk->ij", obj.astype(np.float64), ref.astype(np.float64))[inside], -1, 1)
    ang = np.degrees(np.arccos(cos))
    assert np.quantile(ang, 0.99) < max_deg, np.quantile(ang, 0.99)
    return ang


def test_planar_texture_frame_normals_map_back_to_the_mesh_normals_exactly():
    # an oblique axis: a frame that is neither the identity nor symmetric
    ang = check_object_space("hand", 256, 0.1, kind="planar", axis=(0.3, -0.2, 1.0))
    assert ang.max() < 0.2


def test_cylindrical_frames_rotate_the_normals_back_about_the_axis():
    # frames vary with s: interpolating frames and normals separately differs only at second order
    check_object_space("arm", 256, 1.0, kind="cylindrical")


def test_atlas_frames_map_the_normals_back_also_in_mirrored_charts():
    # frames per texture vertex, left-handed on mirrored charts: the same second-order difference
    check_object_space("hand", 256, 1.0, kind="atlas")


def test_render_scene_from_the_pipeline():
    p = load_preset("arm")
    p = dataclasses.replace(p, projection=p.projection.replace(kind="cylindrical", resolution=128))
    pipe = Pipeline(p)
    sc, tex = pipe.scene(), pipe.texture()
    assert sc.points.shape == (tex.uv.shape[0], 3) and sc.faces.shape == tex.faces.shape
    assert sc.tcoords[:, 0].max() > 1.0  # seam triangles wrap past u = 1 (textures REPEAT)
    assert sc.normal_map.shape == (tex.height, tex.width, 3) and sc.height.shape == (tex.height, tex.width)
    assert sc.edited.sum() == len(p.constraints) and sc.glyph_d1.shape == (pipe.mesh.n_vertices, 3)


def test_object_space_normals_equal_a_numpy_reference_of_the_interpolated_frames():
    """The C core's one-pass rotation against NumPy in float64: each frame row interpolated with
    the texel's barycentrics, normalised; the texel's (a, b, c) becomes a e_s + b e_t + c e_n."""
    import pytest

    from skinviz.wrinkles.furrows import interpolate_vertex_values

    p = load_preset("hand")
    p = dataclasses.replace(p, projection=p.projection.replace(kind="atlas", resolution=128))
    pipe = Pipeline(p)
    tex, maps = pipe.texture(), pipe.maps()
    prep = prepare_mesh(tex)
    n = maps.normal.astype(np.float64)
    rows = [interpolate_vertex_values(prep, tex.frames[:, k, :]) for k in range(3)]  # float64, not normalised
    ref = sum(n[..., k:k + 1] * rows[k] / np.linalg.norm(rows[k], axis=2, keepdims=True).clip(1e-300)
              for k in range(3))
    ref /= np.linalg.norm(ref, axis=2, keepdims=True).clip(1e-12)
    inside = prep.faceid() >= 0
    obj = object_space_normals(tex, maps.normal, prep)
    assert np.abs(obj[inside] - ref[inside]).max() < 1e-5
    dst, _ = prep.gutter_index()
    outside = ~inside
    outside.ravel()[dst] = False
    assert np.all(obj[outside] == 0)
    # a non-finite input gives the zero vector ("use the vertex normal"), not NaN
    bad = maps.normal.copy()
    i, j = np.argwhere(inside)[0]
    bad[i, j] = np.nan
    assert np.all(object_space_normals(tex, bad, prep)[i, j] == 0)
    with pytest.raises(ValueError, match="expected"):
        object_space_normals(tex, maps.normal[:-1], prep)
    # a set cancel token stops the rotation, and the mesh precompute (nothing of it is kept)
    from skinviz.wrinkles.furrows import CancelToken, GenerateCancelled, precompute

    token = CancelToken()
    token.cancel()
    with pytest.raises(GenerateCancelled):
        object_space_normals(tex, maps.normal, prep, cancel=token)
    fresh = prepare_mesh(tex)
    with pytest.raises(GenerateCancelled):
        precompute(fresh, token)
    with pytest.raises(_furrows.Cancelled):  # the C core polls the flag
        fresh.base_normals(token.flag)
    assert "base" not in fresh._cache and "gutter" not in fresh._cache
    out = np.empty_like(maps.normal)
    fr = np.ascontiguousarray(tex.frames.reshape(-1, 9))
    with pytest.raises(ValueError, match="distinct"):
        _furrows.frame_normals(*prep.mesh_args(), prep.faceid(), fr, out, out)
    with pytest.raises(ValueError):
        _furrows.frame_normals(*prep.mesh_args(), prep.faceid(), fr[:-1], maps.normal, out)
