"""Layouts that cover the whole surface one to one: the chart atlas and the mesh's own UVs."""
import time

import numpy as np
import pytest
from _meshes import grid_mesh

from skinviz.geometry import atlas as A
from skinviz.geometry.fields import initial_fields
from skinviz.geometry.mesh import MeshError, load_mesh, load_part, make_mesh
from skinviz.geometry.projection import distortion_summary, face_jacobians, project_mesh
from skinviz.params import FurrowParams, ProjectionParams
from skinviz.wrinkles import _furrows
from skinviz.wrinkles.furrows import WrinkleGenerator


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory, monkeypatch):
    """Every test of this module shares one cache folder of its own (not the user's)."""
    monkeypatch.setenv("SKINVIZ_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "atlas-cache"))


@pytest.fixture(scope="module")
def hand():
    return load_part("hand")


def atlas_tex(mesh, resolution=512, **kw):
    return project_mesh(mesh, initial_fields(mesh), ProjectionParams(kind="atlas", resolution=resolution, **kw))


def test_atlas_covers_the_hand_one_to_one_with_one_texel_size(hand):
    tex = atlas_tex(hand, 1024)
    # every mesh face once, same corners (a texture face's barycentrics are its mesh face's)
    assert np.array_equal(np.sort(tex.face_map), np.arange(hand.n_faces))
    assert np.array_equal(tex.vertex_map[tex.faces], hand.F[tex.face_map])
    # inside the grid, and no texel centre inside two faces
    assert tex.uv.min() >= 0 and tex.uv[:, 0].max() <= tex.width and tex.uv[:, 1].max() <= tex.height
    count, _ = A.coverage(tex.uv, tex.faces, tex.width, tex.height)
    assert count.max() == 1
    # the texels cover the surface: texel area x texel count = surface area (within rasterising error)
    assert (count > 0).sum() * tex.texel_size**2 == pytest.approx(hand.face_areas().sum(), rel=0.03)
    # several charts, each at the same texel size (mm per texel)
    s = distortion_summary(tex, hand.face_areas())
    assert s["charts"] >= 5
    assert s["chart_texel_spread"] < 1e-9
    assert s["chart_texel_size_min"] == pytest.approx(tex.texel_size, rel=1e-9)
    assert s["texel_size_p5"] <= tex.texel_size * 1.02 <= s["texel_size_p95"] * 1.02
    assert tex.gutter >= 2
    assert np.isfinite(tex.d1).all() and np.isfinite(tex.frames).all()


@pytest.mark.parametrize("part", ["hand", "foot", "arm"])
def test_no_atlas_chart_is_mirrored(part):
    """xatlas flattens and packs some charts mirrored; the atlas reflects them back: every face
    runs counter-clockwise in (s, t) as on the surface (MikkTSpace's w = +1 everywhere), and the
    charts still cover the surface one to one."""
    mesh = load_part(part)
    tex = atlas_tex(mesh, 512)
    assert (A._signed_areas(tex.uv, tex.faces) > 0).all()
    count, _ = A.coverage(tex.uv, tex.faces, tex.width, tex.height)
    assert count.max() == 1
    n = mesh.N[tex.vertex_map]
    assert (np.einsum("vi,vi->v", tex.frames[:, 2], n) > 0).all()


def test_atlas_frames_follow_the_layout(hand):
    tex = atlas_tex(hand)
    n = hand.N[tex.vertex_map]
    fr = tex.frames
    # e_n is the normal (no chart is mirrored); frames orthonormal and right-handed
    assert np.allclose(np.einsum("vi,vi->v", fr[:, 2], n), 1, atol=1e-9)
    assert np.allclose(np.cross(fr[:, 0], fr[:, 1]), fr[:, 2], atol=1e-9)
    # e_s and e_t point where s and t grow on the surface (face Jacobians' rows, corner by corner)
    Fm = hand.F[tex.face_map]
    E1, E2 = hand.V[Fm[:, 1]] - hand.V[Fm[:, 0]], hand.V[Fm[:, 2]] - hand.V[Fm[:, 0]]
    e1, e2 = tex.uv[tex.faces[:, 1]] - tex.uv[tex.faces[:, 0]], tex.uv[tex.faces[:, 2]] - tex.uv[tex.faces[:, 0]]
    det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    dPds = (E1 * e2[:, 1:2] - E2 * e1[:, 1:2]) / det[:, None]
    dPdt = (E2 * e1[:, 0:1] - E1 * e2[:, 0:1]) / det[:, None]
    v0 = tex.faces[:, 0]
    assert (np.einsum("fi,fi->f", dPds, fr[v0, 0]) > 0).mean() > 0.99
    assert (np.einsum("fi,fi->f", dPdt, fr[v0, 1]) > 0).mean() > 0.99
    # the vectors are the face Jacobians applied to the fields: d1 of a texture vertex is J d
    J = face_jacobians(hand.V[tex.vertex_map], tex.faces, tex.uv)
    f = initial_fields(hand)
    d = np.einsum("fij,fj->fi", J, f.d1[tex.vertex_map[v0]])
    cos = np.einsum("fi,fi->f", d, tex.d1[v0]) / np.linalg.norm(d, axis=1) / np.linalg.norm(tex.d1[v0], axis=1)
    assert np.median(cos) > 0.99


@pytest.mark.serial
def test_atlas_is_deterministic_cached_and_the_same_at_every_resolution(tmp_path, monkeypatch):
    monkeypatch.setenv("SKINVIZ_CACHE_DIR", str(tmp_path))
    arm = load_part("arm")
    A._MEMORY.clear()
    first = A.chart_atlas(arm)
    assert first.source == "built" and first.seconds > 0
    files = list(tmp_path.glob("atlas-*.npz"))
    assert len(files) == 1 and A.atlas_key(arm) in files[0].name
    assert A.chart_atlas(arm).source == "memory"
    A._MEMORY.clear()
    t0 = time.perf_counter()
    disk = A.chart_atlas(arm)
    assert disk.source == "disk" and time.perf_counter() - t0 < 0.2
    for name in ("vmap", "faces", "uv", "chart"):
        assert np.array_equal(getattr(disk, name), getattr(first, name))
    # built again from scratch: the same atlas bit for bit
    A._MEMORY.clear()
    files[0].unlink()
    again = A.chart_atlas(arm)
    assert again.source == "built"
    assert np.array_equal(again.uv, first.uv) and np.array_equal(again.faces, first.faces)
    # a corrupt cache file is rebuilt, not trusted
    A._MEMORY.clear()
    files[0].write_bytes(b"not an npz")
    assert A.chart_atlas(arm).source == "built"
    # a different mesh has a different key
    moved = make_mesh(arm.V + [1.0, 0, 0], arm.F, name="moved")
    assert A.atlas_key(moved) != A.atlas_key(arm)
    # every resolution draws the same layout, scaled
    f = initial_fields(arm)
    lo = project_mesh(arm, f, ProjectionParams(kind="atlas", resolution=256))
    hi = project_mesh(arm, f, ProjectionParams(kind="atlas", resolution=1024))
    k = lo.texel_size / hi.texel_size
    assert k == pytest.approx((1024 - 8) / (256 - 8), rel=0.02)
    c_lo, c_hi = lo.uv - lo.uv.mean(0), hi.uv - hi.uv.mean(0)
    assert np.allclose(c_hi, c_lo * k, atol=1e-6 * hi.width)
    assert hi.gutter > lo.gutter >= 1


def test_atlas_unwritable_cache_folder_only_costs_the_cache(tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    monkeypatch.setenv("SKINVIZ_CACHE_DIR", str(blocker / "sub"))
    m = make_mesh(*grid_mesh(6), name="grid")
    A._MEMORY.clear()
    a = A.chart_atlas(m)
    assert a.source == "built" and a.n_charts >= 1


def test_atlas_refuses_non_manifold_meshes():
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]], float)
    bowtie = make_mesh(V, [[0, 1, 2], [0, 3, 4]], name="bow")
    with pytest.raises(MeshError, match=r"bow: the atlas mapping needs a manifold mesh.*bowtie"):
        atlas_tex(bowtie)


def test_thesis_rasterizer_draws_into_the_atlas_inside_the_charts(hand):
    tex = atlas_tex(hand)
    gen = WrinkleGenerator(tex, reuse_buffers=False)
    maps = gen.generate(FurrowParams())
    inside = maps.faceid >= 0
    assert maps.stats["furrows"] > 100 and 0.1 < maps.stats["coverage"] < 0.9
    assert (maps.height0[~inside] == 1).all()  # the rasterizer draws nothing between the charts
    assert (maps.height[inside] < 1).mean() > 0.1
    n = maps.normal[inside]
    assert np.allclose(np.linalg.norm(n, axis=1), 1, atol=1e-4)
    # the maps that leave the generator have their gutters filled (the noise-free cache has not)
    dst, src = gen.prepared.gutter_index()
    assert dst.size > 0 and not inside.ravel()[dst].any() and inside.ravel()[src].all()
    assert np.array_equal(maps.height.ravel()[dst], maps.height.ravel()[src])
    assert (maps.height.ravel()[dst] < 1).any()
    nf = maps.normal.reshape(-1, 3)
    assert np.array_equal(nf[dst], nf[src])
    from skinviz.render.arrays import object_space_normals

    obj = object_space_normals(tex, maps.normal, gen.prepared).reshape(-1, 3)
    assert np.allclose(np.linalg.norm(obj[dst], axis=1), 1, atol=1e-4)
    assert np.array_equal(obj[dst], obj[src])
    assert np.array_equal(maps.tangent_normal.reshape(-1, 3)[dst], maps.tangent_normal.reshape(-1, 3)[src])


def test_gutter_sources_are_nearest_chart_texels_as_scipy_measures_them(hand):
    """The C core's gutter index against SciPy's exact Euclidean distance transform: the same
    texels within the gutter, each source inside a chart at the nearest distance (ties may differ)."""
    from scipy import ndimage

    from skinviz.wrinkles.furrows import CancelToken
    from skinviz.wrinkles.prepared import prepare_mesh

    prep = prepare_mesh(atlas_tex(hand))
    assert prep.gutter >= 2
    out = prep.faceid() < 0
    dist, (iy, ix) = ndimage.distance_transform_edt(out, return_indices=True)
    want = np.flatnonzero(out & (dist <= prep.gutter))
    token = CancelToken()
    token.cancel()
    with pytest.raises(_furrows.Cancelled):  # a set flag stops it and keeps nothing
        prep.gutter_index(token.flag)
    assert "gutter" not in prep._cache
    dst, src = prep.gutter_index()
    assert np.array_equal(dst, want)
    W = prep.width
    d_src = np.hypot(dst // W - src // W, dst % W - src % W)
    assert (~out.ravel()[src]).all() and np.allclose(d_src, dist.ravel()[dst], atol=1e-9)


# --- the mesh's own UVs -----------------------------------------------------------------------

def write_obj(path, V, F, uv=None, tf=None):
    lines = [f"v {float(x)!r} {float(y)!r} {float(z)!r}" for x, y, z in V]
    if uv is not None:
        lines += [f"vt {float(u)!r} {float(v)!r}" for u, v in uv]
        lines += [f"f {a + 1}/{ta + 1} {b + 1}/{tb + 1} {c + 1}/{tc + 1}" for (a, b, c), (ta, tb, tc) in zip(F, tf)]
    else:
        lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in F]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_mesh_uv_reads_obj_vt_and_reproduces_the_layout(tmp_path, hand):
    tex = atlas_tex(hand, 512)
    order = np.argsort(tex.face_map)
    uv01 = tex.uv / [tex.width, tex.height]
    path = write_obj(tmp_path / "hand.obj", hand.V, hand.F, uv01, tex.faces[order])
    m = load_mesh(path)
    assert m.uv is not None and m.uv.shape == (hand.n_faces, 3, 2)
    own = project_mesh(m, initial_fields(m), ProjectionParams(kind="mesh_uv", resolution=512))
    assert (own.width, own.height) == (512, 512)
    o2 = np.argsort(own.face_map)
    assert np.allclose(own.uv[own.faces[o2]], tex.uv[tex.faces[order]], atol=1e-6)
    assert own.texel_size == pytest.approx(tex.texel_size, rel=0.01)
    assert own.gutter > 0 and own.charts is not None
    assert np.allclose(np.abs(own.normals[:, 2]), 1, atol=1e-6)


def test_mesh_uv_reads_ply_texture_coordinates(tmp_path):
    V, F = grid_mesh(4)
    ply = ["ply", "format ascii 1.0", f"element vertex {len(V)}", "property float x", "property float y",
           "property float z", "property float s", "property float t", f"element face {len(F)}",
           "property list uchar int vertex_indices", "end_header"]
    ply += [f"{50 * x} {50 * y} {50 * z} {0.1 + 0.8 * x} {0.1 + 0.8 * y}" for x, y, z in V]  # 50 mm
    ply += [f"3 {a} {b} {c}" for a, b, c in F]
    p = tmp_path / "g.ply"
    p.write_text("\n".join(ply) + "\n")
    m = load_mesh(p)
    tex = project_mesh(m, initial_fields(m), ProjectionParams(kind="mesh_uv", resolution=128))
    assert np.allclose(tex.uv[tex.faces], (0.1 + 0.8 * V[F[tex.face_map]][..., :2]) * 128)
    assert tex.texel_size == pytest.approx(50 / (0.8 * 128))
    assert np.allclose(tex.area_distortion, 1)


@pytest.mark.parametrize("what, uv_of, message", [
    ("missing", None, r"has no texture coordinates"),
    ("folded", lambda V: np.column_stack([np.abs(V[:, 0] - 0.5) + 0.25, V[:, 1] * 0.9]),
     r"overlap: 100 % of the mapped area is covered by more than one face"),
    # the right half (from x = 0.625) shifted a quarter left: [0.375, 0.5] of [0, 0.75] more than once
    ("stacked", lambda V: np.column_stack([np.where(V[:, 0] > 0.5, V[:, 0] - 0.25, V[:, 0]), V[:, 1]]),
     r"overlap: 16\.[67] % of the mapped area"),
    ("outside", lambda V: V[:, :2] * 2, r"outside \[0, 1\]"),
    ("nan", lambda V: np.where(V[:, :2] > 0.7, np.nan, V[:, :2]), r"NaN/infinite"),
])
def test_mesh_uv_refuses_bad_uvs(tmp_path, what, uv_of, message):
    V, F = grid_mesh(9)
    uv = None if uv_of is None else uv_of(V)
    path = write_obj(tmp_path / f"{what}.obj", V * 50, F, uv, F)  # a 50 mm patch
    m = load_mesh(path)
    with pytest.raises(MeshError, match=message):
        project_mesh(m, initial_fields(m), ProjectionParams(kind="mesh_uv", resolution=128))


def test_obj_faces_without_vt_among_faces_with_vt_are_missing(tmp_path):
    V, F = grid_mesh(3)
    text = "".join(f"v {50 * x} {50 * y} {z}\n" for x, y, z in V) + "".join(f"vt {x} {y}\n" for x, y, _ in V)
    text += "".join(f"f {a + 1}/{a + 1} {b + 1}/{b + 1} {c + 1}/{c + 1}\n" for a, b, c in F[:-1])
    text += "f {} {} {}\n".format(*(F[-1] + 1))
    path = tmp_path / "part.obj"
    path.write_text(text)
    m = load_mesh(path)
    assert np.isnan(m.uv[-1]).all() and np.isfinite(m.uv[:-1]).all()
    with pytest.raises(MeshError, match=r"1 of 8 faces have no texture coordinates"):
        project_mesh(m, initial_fields(m), ProjectionParams(kind="mesh_uv", resolution=128))


# --- gutters: padding round every chart, seams sampled from both sides --------------------------

def bilinear(img, st):
    """Bilinear sample of an image (row 0 = top) at texel coordinates (s, t), t up (the GPU's way)."""
    H, W = img.shape
    x, y = st[:, 0] - 0.5, H - st[:, 1] - 0.5
    x0 = np.clip(np.floor(x).astype(int), 0, W - 2)
    y0 = np.clip(np.floor(y).astype(int), 0, H - 2)
    fx, fy = x - x0, y - y0
    return (img[y0, x0] * (1 - fx) * (1 - fy) + img[y0, x0 + 1] * fx * (1 - fy)
            + img[y0 + 1, x0] * (1 - fx) * fy + img[y0 + 1, x0 + 1] * fx * fy)


def mip(img, level):
    """Mip level of an image, each level the 2 x 2 box average of the one before (as glGenerateMipmap)."""
    for _ in range(level):
        H, W = img.shape
        img = img[: H // 2 * 2, : W // 2 * 2].reshape(H // 2, 2, W // 2, 2).mean(axis=(1, 3))
    return img


def test_gutters_hold_the_nearest_chart_texel_and_nothing_beyond(hand):
    from scipy import ndimage

    from skinviz.wrinkles.prepared import fill_gutters, prepare_mesh

    tex = atlas_tex(hand, 512)
    prep = prepare_mesh(tex)
    inside = prep.faceid() >= 0
    rng = np.random.default_rng(1)
    img = np.where(inside, rng.random(inside.shape), -1.0)
    out = fill_gutters(prep, img.copy())
    dist = ndimage.distance_transform_edt(~inside)
    assert np.array_equal(out[inside], img[inside])
    ring = ~inside & (dist <= tex.gutter)
    assert ring.any() and (out[ring] >= 0).all()  # every gutter texel got a chart texel's value
    assert (out[~inside & (dist > tex.gutter)] == -1).all()  # beyond the gutter: the background
    ys, xs = np.nonzero(ring)
    for y, x in list(zip(ys, xs))[:: max(1, len(ys) // 200)]:  # the value is that of a nearest chart texel
        yy, xx = np.nonzero(inside[max(0, y - 40): y + 41, max(0, x - 40): x + 41])
        d = np.hypot(yy + max(0, y - 40) - y, xx + max(0, x - 40) - x)
        near = d <= d.min() + 1e-9
        assert out[y, x] in img[yy[near] + max(0, y - 40), xx[near] + max(0, x - 40)]
    # projections have no gutter: the maps are left as they are
    planar = project_mesh(hand, initial_fields(hand), ProjectionParams(resolution=128))
    p = prepare_mesh(planar)
    assert planar.gutter == 0 and np.array_equal(fill_gutters(p, np.zeros((128, 128)) - 1), np.zeros((128, 128)) - 1)


def test_float32_maps_are_filled_by_the_c_gather_as_numpy_fills_them(hand):
    """The maps (float32, 1 or 3 channels) are filled in one C pass: the same values as NumPy's
    gather; the core skips index pairs outside the image and refuses a bad texel size."""
    from skinviz.wrinkles import _furrows
    from skinviz.wrinkles.prepared import fill_gutters, prepare_mesh

    prep = prepare_mesh(atlas_tex(hand, 512))
    dst, src = prep.gutter_index()
    rng = np.random.default_rng(2)
    for shape in ((prep.height, prep.width), (prep.height, prep.width, 3)):
        img = rng.random(shape, dtype=np.float32)
        ref = img.copy()
        flat = ref.reshape(prep.height * prep.width, -1)
        flat[dst] = flat[src]
        out = fill_gutters(prep, img.copy())
        assert np.array_equal(out, ref) and not np.array_equal(out, img)
    a = np.arange(6, dtype=np.float32)
    _furrows.gather_texels(a, 1, np.array([0, 7, -1, 5]), np.array([5, 0, 0, 99]))
    assert a.tolist() == [5, 1, 2, 3, 4, 5]
    for k in (0, 4):
        with pytest.raises(ValueError):
            _furrows.gather_texels(a, k, np.array([0]), np.array([1]))


def test_seams_sample_the_same_surface_value_from_both_sides_at_every_mip_level_the_gutter_serves(hand):
    """A texel's value is a function of its surface point; a seam point sampled bilinearly in either
    chart, at mip levels up to log2(gutter + 1) - 1, reads that function, not the background (bilinear
    sampling at level L reads level-L texels up to two 2^L-texel blocks beyond a chart's edge)."""
    from skinviz.wrinkles.prepared import fill_gutters, prepare_mesh
    from skinviz.wrinkles.surface import layout_raster

    tex = atlas_tex(hand, 1024)
    lay = layout_raster(tex)

    def fn(P):
        return 0.5 + 0.4 * np.sin(P[..., 0] / 15.0) * np.cos(P[..., 1] / 11.0 + P[..., 2] / 13.0)

    inside = lay.face >= 0
    P = np.einsum("nk,nkj->nj", lay.bary[inside].astype(float), hand.V[hand.F[lay.face[inside]]])
    raw = np.zeros(lay.face.shape)
    raw[inside] = fn(P)
    filled = fill_gutters(prepare_mesh(tex), raw.copy())
    # points along every seam edge (a mesh edge whose two faces lie in different places of the atlas)
    edges: dict = {}
    Fm = hand.F[tex.face_map]
    for k in range(3):
        a, b = Fm[:, k], Fm[:, (k + 1) % 3]
        ta, tb = tex.faces[:, k], tex.faces[:, (k + 1) % 3]
        for i in range(len(a)):
            key = (a[i], b[i]) if a[i] < b[i] else (b[i], a[i])
            edges.setdefault(key, []).append({a[i]: ta[i], b[i]: tb[i]})
    st, pts = [], []
    for (a, b), sides in edges.items():
        if len(sides) == 2 and sides[0] != sides[1]:
            for w in (0.1, 0.3, 0.5, 0.7, 0.9):
                for side in sides:
                    st.append((1 - w) * tex.uv[side[a]] + w * tex.uv[side[b]])
                    pts.append((1 - w) * hand.V[a] + w * hand.V[b])
    st, true = np.array(st), fn(np.array(pts))
    assert len(st) > 1000
    levels = int(np.floor(np.log2(tex.gutter + 1))) - 1
    assert levels >= 2  # 1024 texels: bilinear and two mip levels
    for level in range(levels + 1):
        err = np.abs(bilinear(mip(filled, level), st / 2**level) - true)
        err_raw = np.abs(bilinear(mip(raw, level), st / 2**level) - true)
        assert np.quantile(err, 0.99) < 0.03 and err.max() < 0.06, level
        assert err_raw.mean() > 0.1  # without the gutter the background bleeds in: a seam line


def test_the_surface_method_maps_on_the_atlas_have_their_gutters_filled():
    """The default furrow method (traced on the surface) on the default layout: one height per
    surface point, and the same padding round every chart as the thesis rasterizer's maps."""
    from skinviz.pipeline import Pipeline
    from skinviz.project import load_preset

    p = load_preset("hand")
    assert p.projection.kind == "atlas" and p.furrows.method == "surface"
    pipe = Pipeline(p)
    maps = pipe.maps()
    dst, src = pipe.prepared().gutter_index()
    assert dst.size > 0
    h = maps.height.ravel()
    assert np.array_equal(h[dst], h[src]) and (h[dst] < 1).any()
    nf = maps.normal.reshape(-1, 3)
    assert np.array_equal(nf[dst], nf[src])
    obj = pipe.object_normals().reshape(-1, 3)
    assert np.allclose(np.linalg.norm(obj[dst], axis=1), 1, atol=1e-4)
