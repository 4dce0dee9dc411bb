"""`skinviz export`: glTF 2.0 binary and OBJ + MTL + maps, checked with the real client, Blender (bpy)."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import ndimage

from skinviz.cli import main
from skinviz.export import check_export_path, export_tangents, height_relief_mm
from skinviz.geometry.mesh import load_mesh
from skinviz.imageio import read_image
from skinviz.pipeline import Pipeline
from skinviz.project import load_preset

#: bpy (Blender as a Python module) is installed by .ci/setup into its own folder (it pins numpy 1.x).
BLENDER_PATH = Path(sys.prefix) / "blender"
HERE = Path(__file__).parent


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("SKINVIZ_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "atlas-cache"))


def atlas_pipeline(resolution=512, bump=None):
    p = load_preset("hand")
    p = p.replace(projection=p.projection.replace(kind="atlas", resolution=resolution))
    if bump is not None:
        p = p.replace(furrows=p.furrows.replace(bump=bump))
    return Pipeline(p)


@pytest.fixture(scope="module")
def glb(tmp_path_factory):
    os.environ["SKINVIZ_CACHE_DIR"] = str(tmp_path_factory.getbasetemp() / "atlas-cache")
    path = tmp_path_factory.mktemp("export") / "hand.glb"
    assert main(["export", "hand", "-o", str(path), "--resolution", "1024"]) == 0
    return path


def blender(args):
    """Run tests/blender_check.py in Blender's Python (bpy) in a subprocess; its npz report."""
    if sys.version_info[:2] != (3, 11):
        pytest.skip("bpy (Blender as a Python module) is published for CPython 3.11 only")
    assert (BLENDER_PATH / "bpy").is_dir(), "bpy is missing: run bash .ci/setup (installs it into .venv/blender)"
    env = dict(os.environ, PYTHONPATH=str(BLENDER_PATH), PYTHONNOUSERSITE="1")
    out = Path(args[1])
    r = subprocess.run([sys.executable, "-s", str(HERE / "blender_check.py"), *map(str, args)], env=env,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and out.exists(), r.stdout[-3000:] + r.stderr[-3000:]
    z = np.load(out)
    return json.loads(str(z["summary"])), z


def test_glb_holds_mesh_uvs_normals_tangents_material_and_both_maps(glb):
    import pygltflib

    pipe = atlas_pipeline(1024)
    tex = pipe.texture()
    g = pygltflib.GLTF2().load(str(glb))
    prim = g.meshes[0].primitives[0]
    acc = g.accessors
    assert acc[prim.attributes.POSITION].count == tex.uv.shape[0] == acc[prim.attributes.TANGENT].count
    assert acc[prim.attributes.TEXCOORD_0].count == acc[prim.attributes.NORMAL].count == tex.uv.shape[0]
    assert acc[prim.indices].count == 3 * tex.faces.shape[0]
    assert acc[prim.attributes.TANGENT].type == "VEC4"
    # metres: the hand is about 0.2 m long
    ext = np.array(acc[prim.attributes.POSITION].max) - np.array(acc[prim.attributes.POSITION].min)
    assert 0.1 < ext.max() < 0.3
    mat = g.materials[prim.material]
    assert mat.normalTexture.index == 0 and g.textures[0].source == 0
    assert mat.pbrMetallicRoughness.metallicFactor == 0
    from skinviz.render.shading import skin_diffuse_color

    assert np.allclose(mat.pbrMetallicRoughness.baseColorFactor[:3], skin_diffuse_color(0.2, 0.5), atol=1e-6)
    h_tex = mat.extras["skinviz_height_texture"]
    assert g.images[g.textures[h_tex].source].name == "height"
    # the images decode: the normal map 8-bit RGB, the height 16-bit grey, both the layout's size
    blob = g.binary_blob()
    for img, channels, dtype in ((g.images[0], 3, np.uint8), (g.images[g.textures[h_tex].source], 1, np.uint16)):
        view = g.bufferViews[img.bufferView]
        p = glb.with_name(f"{img.name}.png")
        p.write_bytes(blob[view.byteOffset: view.byteOffset + view.byteLength])
        px = read_image(p)
        assert px.shape[:2] == (1024, 1024) and (px.ndim == 2 or px.shape[2] == channels)
        assert px.dtype == dtype, (img.name, px.dtype)
    h = read_image(glb.with_name("height.png"), "float").reshape(1024, 1024)
    assert np.allclose(h, pipe.maps().height, atol=1 / 65535 + 1e-6)


def test_tangent_space_map_is_flat_at_bump_0_and_decodes_to_the_renderers_normals(tmp_path):
    """At bump 0 every chart texel of the tangent-space map is (0, 0, 1): the frame of each texel
    (interpolated T, N and the chart's sign) is the one the object-space normal map was built in."""
    from skinviz.export import tangent_space_normals

    pipe = atlas_pipeline(512, bump=0.0)
    source, faces, T = export_tangents(pipe)
    assert np.allclose(np.linalg.norm(T[:, :3], axis=1), 1) and set(np.unique(T[:, 3])) == {1.0}
    flat = tangent_space_normals(pipe, source, faces, T)
    inside = pipe.prepared().faceid() >= 0
    ang = np.degrees(np.arccos(np.clip(flat[inside][:, 2], -1, 1)))
    assert np.quantile(ang, 0.99) < 0.5
    bumped = atlas_pipeline(512)
    tn = tangent_space_normals(bumped, source, faces, T)
    ang = np.degrees(np.arccos(np.clip(tn[inside][:, 2], -1, 1)))
    assert np.quantile(ang, 0.9) > 2  # the wrinkles tilt it (flat: p99 under 0.5)


def glb_height(glb, pipe=None):
    """The height PNG, its metres per unit and midlevel, as the .glb's material records them."""
    import pygltflib

    g = pygltflib.GLTF2().load(str(glb))
    ex = g.materials[0].extras
    img = g.images[g.textures[ex["skinviz_height_texture"]].source]
    view = g.bufferViews[img.bufferView]
    p = glb.with_name("height_from_glb.png")
    p.write_bytes(g.binary_blob()[view.byteOffset: view.byteOffset + view.byteLength])
    return p, float(ex["skinviz_height_metres_per_unit"]), float(ex["skinviz_height_midlevel"])


def grooves(z):
    """How the normal-map render's change (against no map) matches the Bump-from-height render's:
    +1 the same shading (furrows inward), -1 mirrored (ridges)."""
    g = {k: z[k].mean(axis=2) for k in ("with_map", "with_bump", "without_map")}
    a, b = (g["with_map"] - g["without_map"]).ravel(), (g["with_bump"] - g["without_map"]).ravel()
    return float(np.corrcoef(a, b)[0, 1])


def test_blender_imports_the_glb_with_uvs_a_tangent_space_normal_map_and_our_tangents(glb, tmp_path):
    height, scale, mid = glb_height(glb)
    summary, z = blender([glb, tmp_path / "report.npz", "render", height, scale, mid])
    pipe = atlas_pipeline(1024)
    tex = pipe.texture()
    source, faces, ours = export_tangents(pipe)
    assert summary["vertices"] == source.size and summary["faces"] == tex.faces.shape[0]
    assert summary["triangles"] and summary["uv_layers"]
    assert summary["normal_linked"] and summary["normal_node"] == "NORMAL_MAP"
    assert summary["normal_space"] == "TANGENT" and summary["normal_uv_map"] == summary["uv_layers"][0]
    assert summary["normal_image_size"] == [1024, 1024] and summary["normal_image_colorspace"] == "Non-Color"
    # the height's scale reaches Blender too, as the material's custom properties (glTF extras)
    assert summary["custom_properties"]["skinviz_height_metres_per_unit"] == pytest.approx(scale)
    # Blender's own MikkTSpace tangents agree with ours (glTF +Y up is Blender's +Z: (x, y, z) -> (x, -z, y))
    conv = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], float)
    pts = pipe.mesh.V[tex.vertex_map[source]] * 1e-3
    assert np.allclose(z["co"], pts @ conv.T, atol=1e-6)  # same vertices, same order
    v = z["loop_vertex"]
    t_ours = ours[v, :3] @ conv.T
    t_bl = z["loop_tangent"]
    cos = np.einsum("ij,ij->i", t_ours, t_bl) / np.linalg.norm(t_bl, axis=1)
    angle = np.degrees(np.arccos(np.clip(cos, -1, 1)))
    print(f"tangent angle to Blender mean {angle.mean():.4f} max {angle.max():.3f} deg")
    assert (angle < 1.0).mean() >= 0.9999, np.sort(angle)[-10:]
    assert np.all(z["loop_sign"] == 1) and np.all(ours[:, 3] == 1)  # no mirrored frames
    # Cycles renders of the palm: the normal map shows the wrinkles, and shades them as a Bump
    # node fed by the height map at its recorded scale does (grooves, not ridges)
    a, b = z["with_map"], z["without_map"]

    def contrast(img):
        g = img.mean(axis=2)
        return float(np.abs(g - ndimage.uniform_filter(g, 5)).mean())

    assert a.mean() > 0.1  # lit, not black
    print(f"Cycles local contrast with map {contrast(a):.4f} without {contrast(b):.4f}; grooves {grooves(z):.3f}")
    assert contrast(a) > 2 * contrast(b), (contrast(a), contrast(b))
    assert grooves(z) > 0.5


@pytest.mark.parametrize("units", ["m", "mm"])
def test_obj_export_writes_obj_mtl_and_maps_that_read_back_as_the_same_layout(tmp_path, units):
    path = tmp_path / "hand.obj"
    assert main(["export", "hand", "-o", str(path), "--resolution", "256", "--obj-units", units]) == 0
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["hand.mtl", "hand.obj", "hand_height.png", "hand_height_m.exr", "hand_maps.json",
                     "hand_normal.png"]
    mtl = (tmp_path / "hand.mtl").read_text()
    assert "norm hand_normal.png" in mtl and "map_Bump -bm 1 hand_normal.png" in mtl and "disp hand_height.png" in mtl
    assert "mtllib hand.mtl" in path.read_text()[:200]
    m = load_mesh(path, 1000.0 if units == "m" else 1.0)  # back to millimetres
    pipe = atlas_pipeline(256)
    tex = pipe.texture()
    # one surface: the mesh's own vertices (the UVs carry the seams), in metres or millimetres
    assert m.n_vertices == pipe.mesh.n_vertices and m.n_faces == tex.faces.shape[0]
    assert np.allclose(m.V, pipe.mesh.V)
    assert np.array_equal(np.sort(m.F, axis=1), np.sort(pipe.mesh.F, axis=1))
    info = json.loads((tmp_path / "hand_maps.json").read_text())
    assert info["units"] == units and info["height_midlevel"] == 1.0
    assert info["height_units_per_unit"] == pytest.approx(info["height_metres_per_unit"] * (1 if units == "m" else 1e3))
    # the file's own UVs are the atlas: projection.kind = mesh_uv on the exported OBJ gives it back
    from skinviz.params import MeshParams

    p = load_preset("hand").replace(mesh_path=str(path), part=None, mesh=MeshParams(units=units))
    p = p.replace(projection=p.projection.replace(kind="mesh_uv", resolution=256), constraints=())
    own = Pipeline(p).texture()
    o = np.argsort(own.face_map)
    a = np.argsort(tex.face_map)
    assert np.allclose(own.uv[own.faces[o]], tex.uv[tex.faces[a]], atol=1e-4)
    assert read_image(tmp_path / "hand_normal.png").shape[:2] == (256, 256)


def test_export_refuses_bad_targets_before_any_work(tmp_path):
    (tmp_path / "dir.glb").mkdir()
    with pytest.raises(Exception, match=r"is a folder; give a file name such as hand.glb"):
        check_export_path(tmp_path / "dir.glb")
    with pytest.raises(Exception, match=r"unknown export type '.fbx'"):
        check_export_path(tmp_path / "hand.fbx")
    with pytest.raises(Exception, match=r"the folder .* does not exist"):
        check_export_path(tmp_path / "no" / "hand.glb")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dir.glb"]


def test_export_api_refuses_a_planar_layout(tmp_path):
    from skinviz.export import ExportError, export_pipeline

    p = load_preset("hand")
    p = p.replace(projection=p.projection.replace(kind="planar"))
    with pytest.raises(ExportError, match=r"planar projection maps both sides.*projection.kind=atlas"):
        export_pipeline(Pipeline(p), tmp_path / "hand.glb")
    assert not list(tmp_path.iterdir())


def test_the_exported_glb_reads_back_as_the_same_surface_and_its_uvs_as_the_atlas(glb):
    """glTF in: positions from metres to millimetres, seam vertices welded, TEXCOORD_0 for mesh_uv."""
    from skinviz.geometry.fields import initial_fields
    from skinviz.geometry.mesh import load_part
    from skinviz.geometry.projection import project_mesh
    from skinviz.params import ProjectionParams

    hand = load_part("hand")
    m = load_mesh(glb)
    assert m.n_vertices == hand.n_vertices and m.n_faces == hand.n_faces  # one surface again
    assert np.allclose(np.sort(m.V, axis=0), np.sort(hand.V, axis=0), atol=1e-3)  # float32 metres
    own = project_mesh(m, initial_fields(m), ProjectionParams(kind="mesh_uv", resolution=1024))
    tex = atlas_pipeline(1024).texture()
    a, b = np.sort(own.uv[own.faces].reshape(-1, 6), axis=0), np.sort(tex.uv[tex.faces].reshape(-1, 6), axis=0)
    assert np.allclose(a, b, atol=1e-3)


def test_blender_imports_the_obj_in_metres_with_the_normal_map_and_renders_grooves(tmp_path):
    """Blender's OBJ importer wires ``map_Bump`` to a tangent-space Normal Map node but loads every
    image as sRGB (an MTL cannot say Non-Color): the docs tell users to set the normal map's image
    to Non-Color, which the render step does; then Cycles shades the furrows as the height map at its
    recorded scale does (grooves). The hand is about 0.2 m long: metres."""
    path = tmp_path / "hand.obj"
    assert main(["export", "hand", "-o", str(path), "--resolution", "1024"]) == 0
    info = json.loads((tmp_path / "hand_maps.json").read_text())
    summary, z = blender([path, tmp_path / "report.npz", "render", tmp_path / info["height_texture"],
                          info["height_units_per_unit"], info["height_midlevel"]])
    pipe = atlas_pipeline(1024)
    assert summary["vertices"] == pipe.mesh.n_vertices and summary["faces"] == pipe.mesh.n_faces
    assert summary["uv_layers"] and summary["normal_linked"] and summary["normal_node"] == "NORMAL_MAP"
    assert summary["normal_space"] == "TANGENT" and summary["normal_image_size"] == [1024, 1024]
    assert summary["normal_image_file"] == "hand_normal.png"
    # what the importer does with colour spaces (the step the docs describe fixes it)
    assert summary["image_colorspaces"] == {"hand_normal.png": "sRGB"}
    ext = z["co"].max(axis=0) - z["co"].min(axis=0)
    assert 0.1 < ext.max() < 0.3  # metres
    assert z["with_map"].mean() > 0.1  # lit, not black
    print(f"OBJ in Blender: grooves {grooves(z):.3f}")
    assert grooves(z) > 0.5


def test_vtk_reads_the_glb_frames_so_that_furrows_shade_as_grooves(glb):
    """VTK's glTF importer keeps three tangent components and drops w; its shader takes the
    bitangent as N x T. That frame must be the MikkTSpace one (B along the image's up, where t
    grows) at every face corner, as it is when no chart is mirrored."""
    import vtk
    from vtk.util.numpy_support import vtk_to_numpy

    imp = vtk.vtkGLTFImporter()
    imp.SetFileName(str(glb))
    win = vtk.vtkRenderWindow()
    win.SetOffScreenRendering(1)
    imp.SetRenderWindow(win)
    imp.Update()
    actors = imp.GetRenderer().GetActors()
    actors.InitTraversal()
    pd = actors.GetNextActor().GetMapper().GetInput()
    P = vtk_to_numpy(pd.GetPoints().GetData()).astype(np.float64)
    N = vtk_to_numpy(pd.GetPointData().GetArray("NORMAL")).astype(np.float64)
    T = vtk_to_numpy(pd.GetPointData().GetArray("TANGENT")).astype(np.float64)
    uv = vtk_to_numpy(pd.GetPointData().GetArray("TEXCOORD_0")).astype(np.float64)
    assert T.shape[1] == 3  # w is gone
    F = vtk_to_numpy(pd.GetPolys().GetConnectivityArray()).reshape(-1, 3)
    s, t = uv[:, 0], 1.0 - uv[:, 1]  # glTF's v runs down the image; t up
    # per face dP/ds and dP/dt from the reader's own positions and UVs
    e1, e2 = P[F[:, 1]] - P[F[:, 0]], P[F[:, 2]] - P[F[:, 0]]
    ds1, ds2 = s[F[:, 1]] - s[F[:, 0]], s[F[:, 2]] - s[F[:, 0]]
    dt1, dt2 = t[F[:, 1]] - t[F[:, 0]], t[F[:, 2]] - t[F[:, 0]]
    det = ds1 * dt2 - ds2 * dt1
    dPds = (e1 * dt2[:, None] - e2 * dt1[:, None]) / det[:, None]
    dPdt = (e2 * ds1[:, None] - e1 * ds2[:, None]) / det[:, None]
    B = np.cross(N, T)  # what a reader without w takes
    along_t = np.einsum("fkc,fc->fk", B[F], dPdt)
    along_s = np.einsum("fkc,fc->fk", T[F], dPds)
    assert (along_s > 0).all() and (along_t > 0).all(), ((along_s <= 0).mean(), (along_t <= 0).mean())


@pytest.mark.parametrize("part", ["hand", "foot"])
def test_mikktspace_tangents_agree_with_blenders_on_the_bundled_parts(part, tmp_path):
    """Blender computes its own MikkTSpace frames from the imported UVs and normals: ours (those the
    normal map was baked in and the .glb carries) agree on at least 99.99 % of face corners within
    1 degree, with the same bitangent signs."""
    path = tmp_path / f"{part}.glb"
    assert main(["export", part, "-o", str(path), "--resolution", "128"]) == 0
    _, z = blender([path, tmp_path / "report.npz"])
    p = load_preset(part)
    pipe = Pipeline(p.replace(projection=p.projection.replace(kind="atlas", resolution=128)))
    source, faces, ours = export_tangents(pipe)
    conv = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], float)
    assert z["co"].shape[0] == source.size
    v = z["loop_vertex"]
    t_bl = z["loop_tangent"]
    cos = np.einsum("ij,ij->i", ours[v, :3] @ conv.T, t_bl) / np.linalg.norm(t_bl, axis=1)
    angle = np.degrees(np.arccos(np.clip(cos, -1, 1)))
    print(f"{part}: {angle.size} corners, within 1 deg {100 * (angle < 1).mean():.4f} %, max {angle.max():.3f} deg")
    assert (angle < 1.0).mean() >= 0.9999
    assert (z["loop_sign"] == ours[v, 3]).all()


def png_chunks(path) -> list[str]:
    """The chunk types of a PNG file, in order."""
    import struct

    b = Path(path).read_bytes()
    assert b[:8] == b"\x89PNG\r\n\x1a\n"
    out, i = [], 8
    while i < len(b):
        (n,) = struct.unpack(">I", b[i:i + 4])
        out.append(b[i + 4:i + 8].decode("ascii"))
        i += 12 + n
    return out


def test_data_pngs_carry_no_colour_space_tags_in_exports_generate_and_sweeps(tmp_path, glb):
    """Normal and height maps are data: no sRGB, gAMA or cHRM chunk (nor iCCP), so no program
    decodes them as sRGB colour; a rendered image keeps its sRGB tag."""
    from skinviz.imageio import write_image

    colour = {"sRGB", "gAMA", "cHRM", "iCCP"}
    assert main(["export", "hand", "-o", str(tmp_path / "hand.obj"), "--resolution", "128"]) == 0
    assert main(["generate", "hand", "-o", str(tmp_path / "gen"), "--resolution", "128"]) == 0
    from skinviz.project import Project
    from skinviz.sweep import run_point

    proj = Project(part="hand")
    run_point(proj.replace(projection=proj.projection.replace(resolution=64)), ["height", "height0", "normal"],
              tmp_path / "pt")
    pngs = sorted(tmp_path.glob("*.png")) + sorted((tmp_path / "gen").glob("*.png")) + sorted(
        (tmp_path / "pt").glob("*.png"))
    assert {p.name for p in pngs} >= {"hand_normal.png", "hand_height.png", "height.png", "height0.png",
                                     "normal.png", "normal_tangent.png"}
    assert len(pngs) >= 8
    glb_png, _, _ = glb_height(glb)
    for p in [*pngs, glb_png]:
        chunks = png_chunks(p)
        assert "IDAT" in chunks and not colour & set(chunks), (p.name, chunks)
    write_image(tmp_path / "render.png", np.zeros((4, 4, 3)), "uint8")
    assert "sRGB" in png_chunks(tmp_path / "render.png")


@pytest.mark.parametrize("umask", [0o022, 0o027])
def test_exported_files_get_the_mode_of_a_new_file(tmp_path, umask):
    old = os.umask(umask)
    try:
        assert main(["export", "hand", "-o", str(tmp_path / "hand.obj"), "--resolution", "64"]) == 0
    finally:
        os.umask(old)
    modes = {p.name: p.stat().st_mode & 0o777 for p in tmp_path.iterdir()}
    assert len(modes) == 6 and set(modes.values()) == {0o666 & ~umask}, modes


def test_the_height_maps_scale_puts_furrows_inward_at_the_normal_maps_depth(glb):
    """From the .glb alone: the displacement ``(h - midlevel) * metres_per_unit`` is 0 on the skin
    and negative in the furrows, the sidecar EXR holds it in metres, and its slopes are the ones the
    tangent-space normal map shows (a surface displaced by it has the normal map's normals)."""
    import pygltflib

    from skinviz.wrinkles.normalmap import decode_normals

    png, scale, mid = glb_height(glb)
    pipe = atlas_pipeline(1024)
    h = read_image(png, "float").astype(np.float64)
    d = (h - mid) * scale
    inside = pipe.prepared().faceid() >= 0
    assert mid == 1.0 and abs(d[inside].max()) < 1e-12  # the skin between the furrows: 0
    assert (d[inside] < 0).mean() > 0.05 and d[inside].min() < -1e-6  # furrows: inward, micrometres deep
    print(f"furrow depth: deepest {-d[inside].min() * 1e6:.1f} um, median of the furrows'"
          f" {-np.median(d[inside][d[inside] < 0]) * 1e6:.1f} um")
    side = json.loads(glb.with_name("hand_maps.json").read_text())
    assert side["asset"] == "hand.glb" and side["units"] == "m" and side["height_metres_exr"] == "hand_height_m.exr"
    assert side["height_texture"].startswith("hand.glb: textures[1]")
    assert side["height_metres_per_unit"] == side["height_units_per_unit"] == pytest.approx(scale, rel=1e-12)
    # the scale is the normal map's: k_bump times a relief of THESIS_TEXEL_MM per unit (surface method, px units)
    from skinviz.wrinkles.surface import THESIS_TEXEL_MM

    fp = pipe.project.furrows
    assert scale == pytest.approx(fp.bump * THESIS_TEXEL_MM * 1e-3, rel=1e-9)
    assert height_relief_mm(pipe) == pytest.approx(scale * 1e3, rel=1e-9)
    exr = read_image(glb.with_name("hand_height_m.exr"))
    assert exr.dtype == np.float32 and np.allclose(exr, (pipe.maps().height - 1.0) * scale, atol=1e-9)
    # the normal map's slopes against the displacement's: along s, tan = -n_x / n_z
    g = pygltflib.GLTF2().load(str(glb))
    view = g.bufferViews[g.images[0].bufferView]
    npng = glb.with_name("normal_for_slopes.png")
    npng.write_bytes(g.binary_blob()[view.byteOffset: view.byteOffset + view.byteLength])
    n = decode_normals(read_image(npng, "float"))
    texel_m = pipe.texture().texel_size * 1e-3
    slope_d = (d[:, 1:] - d[:, :-1]) / texel_m  # forward difference, as the normal map's eq. 4.11
    slope_n = -n[:, :-1, 0] / n[:, :-1, 2]
    ok = inside[:, 1:] & inside[:, :-1] & (np.abs(slope_d) > 0.05)
    ratio = np.median(slope_n[ok] / slope_d[ok])
    print(f"normal-map slope / height slope: median {ratio:.3f} over {ok.sum()} texels")
    assert 0.8 < ratio < 1.25


def test_a_mirrored_layout_of_the_meshs_own_uvs_is_exported_with_w_minus_1_and_a_note(tmp_path, capsys):
    """The mesh's own UVs cannot be rearranged: a mirrored layout keeps MikkTSpace's w = -1 (what
    readers that honour w, Blender and three.js, need), and the export says what readers that drop
    w will show."""
    import pygltflib

    src = tmp_path / "hand.obj"
    assert main(["export", "hand", "-o", str(src), "--resolution", "64", "--obj-units", "mm"]) == 0
    lines = src.read_text().splitlines()
    mirrored = tmp_path / "mirrored.obj"
    mirrored.write_text("\n".join(
        f"vt {1.0 - float(ln.split()[1])!r} {ln.split()[2]}" if ln.startswith("vt ") else ln for ln in lines) + "\n")
    capsys.readouterr()
    out = tmp_path / "mirrored.glb"
    assert main(["export", str(mirrored), "-o", str(out), "--resolution", "64",
                 "--set", "projection.kind=mesh_uv"]) == 0
    text = capsys.readouterr().out
    assert "100 % of the face corners have mirrored tangent frames" in text and "projection.kind=atlas" in text
    g = pygltflib.GLTF2().load(str(out))
    acc = g.accessors[g.meshes[0].primitives[0].attributes.TANGENT]
    view = g.bufferViews[acc.bufferView]
    t = np.frombuffer(g.binary_blob()[view.byteOffset: view.byteOffset + view.byteLength], np.float32).reshape(-1, 4)
    assert np.all(t[:, 3] == -1)
