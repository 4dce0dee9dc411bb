"""Export of the wrinkled part for other programs: glTF 2.0 binary (``.glb``) or OBJ + MTL + maps.

What is written (``skinviz export PART_OR_PROJECT -o hand.glb``):

* the mesh: in glTF as the layout's texture vertices (a vertex on a chart seam once per chart, as
  glTF needs), positions in metres (the mesh's millimetres / 1000, glTF's unit), with normals, UVs
  and tangents; in OBJ the mesh's own vertices and normals in millimetres and the layout's UVs as
  ``vt`` (so the surface stays one piece);
* a PBR material: base colour the skin albedo of the project's melanin and blood (eq. 5.7, linear),
  metallic 0, roughness :data:`ROUGHNESS`, and the **tangent-space normal map** (8-bit PNG);
* the **height map** as an image of its own (16-bit grey PNG, 1 = skin surface); glTF has no slot
  for it, so it is ``images[1]`` / ``textures[1]``, named in the material's ``extras``
  (``skinviz_height_texture``); the MTL names it as ``disp``.

Tangent space follows the MikkTSpace convention that Blender, Unreal and glTF viewers use:
per vertex the tangent ``T`` is the angle-weighted average of its faces' ``dP/du`` projected on the
vertex's tangent plane, ``w = +1`` where the chart maps the surface without mirroring and ``-1``
where it is mirrored, the bitangent ``B = w N x T`` points where ``v`` grows in Blender's UVs (up
the image), and a texel stores ``(n.T, n.B, n.N)`` of the perturbed normal ``n`` with the texel's
interpolated ``T``, ``N`` (green up: the OpenGL / Blender / glTF "Y+" convention; flip green for
DirectX engines). glTF's UV origin is the image's top-left corner, so its ``v`` is ``1 - t / H``;
OBJ's ``vt`` is ``(s / W, t / H)``.

Files are written under temporary names in the target folder and renamed at the end: an error
leaves nothing half-written.
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

from skinviz.errors import SkinvizError

__all__ = ["EXPORT_SUFFIXES", "ExportError", "check_export_path", "export_pipeline", "vertex_tangents"]

EXPORT_SUFFIXES = (".glb", ".obj")
#: Roughness of the skin material (glTF's metallic-roughness model; skin is a fairly rough dielectric).
ROUGHNESS = 0.45
#: glTF lengths are metres; the meshes are in millimetres.
METRES_PER_UNIT = 1e-3


class ExportError(SkinvizError, ValueError):
    """An export that cannot be written where or as it was asked."""


def check_export_path(path: str | os.PathLike) -> Path:
    """Refuse an unknown suffix, a folder, or a folder that does not exist or cannot be written."""
    path = Path(path)
    if path.suffix.lower() not in EXPORT_SUFFIXES:
        raise ExportError(f"-o {path}: unknown export type {path.suffix or '(none)'!r}; use .glb (glTF 2.0 binary)"
                          " or .obj (OBJ + MTL + maps)")
    if path.is_dir():
        raise ExportError(f"-o {path} is a folder; give a file name such as hand.glb")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise ExportError(f"-o {path}: the folder {parent} does not exist; create it first")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ExportError(f"-o {path}: the folder {parent} is not writable; choose another folder")
    return path


# --- tangents and the tangent-space normal map ----------------------------------------------------

def vertex_tangents(points: np.ndarray, normals: np.ndarray, uv: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(V, 4) float64 MikkTSpace-style tangents ``(T, w)`` of a mesh with per-vertex ``uv`` (t up).

    ``T``: the corner-angle-weighted sum of each face's ``dP/du`` projected on the vertex's tangent
    plane, normalised; ``w``: +1 or -1, the orientation of the vertex's faces in ``uv`` (area-weighted
    sign), so that ``w N x T`` points along ``dP/dv``.
    """
    P = points[faces]
    E1, E2 = P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]
    e1, e2 = uv[faces[:, 1]] - uv[faces[:, 0]], uv[faces[:, 2]] - uv[faces[:, 0]]
    det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        Tf = (E1 * e2[:, 1:2] - E2 * e1[:, 1:2]) / det[:, None]
    Tf = np.nan_to_num(Tf, nan=0.0, posinf=0.0, neginf=0.0)
    T = np.zeros_like(points, dtype=np.float64)
    sgn = np.zeros(points.shape[0])
    area = 0.5 * np.linalg.norm(np.cross(E1, E2), axis=1)
    for k in range(3):
        v = faces[:, k]
        n = normals[v]
        a = P[:, (k + 1) % 3] - P[:, k]
        b = P[:, (k + 2) % 3] - P[:, k]
        a = a - np.einsum("fi,fi->f", a, n)[:, None] * n
        b = b - np.einsum("fi,fi->f", b, n)[:, None] * n
        cosang = np.einsum("fi,fi->f", a, b) / np.maximum(np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1), 1e-300)
        ang = np.arccos(np.clip(cosang, -1.0, 1.0))
        t = Tf - np.einsum("fi,fi->f", Tf, n)[:, None] * n
        t /= np.maximum(np.linalg.norm(t, axis=1), 1e-300)[:, None]
        np.add.at(T, v, t * ang[:, None])
        np.add.at(sgn, v, np.sign(det) * area)
    T -= np.einsum("vi,vi->v", T, normals)[:, None] * normals
    n = np.linalg.norm(T, axis=1)
    fallback = np.cross(normals, np.where(np.abs(normals[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]]))
    T = np.where((n > 1e-12)[:, None], T / np.maximum(n, 1e-300)[:, None], fallback)
    return np.column_stack([T, np.where(sgn < 0, -1.0, 1.0)])


def tangent_space_normals(pipe, tangents: np.ndarray) -> np.ndarray:
    """(H, W, 3) float32 tangent-space normal map of ``pipe``'s maps in the frames of ``tangents``
    (see the module docs); ``(0, 0, 1)`` outside the charts, gutters filled."""
    from skinviz.wrinkles.furrows import fill_gutters, interpolate_vertex_values

    tex, prep = pipe.texture(), pipe.prepared()
    obj = pipe.object_normals()
    N = pipe.mesh.N[tex.vertex_map]
    Ni = interpolate_vertex_values(prep, N, unit=True)
    Ti = interpolate_vertex_values(prep, np.ascontiguousarray(tangents[:, :3]), unit=True)
    fid = prep.faceid()
    inside = fid >= 0
    w = np.zeros(fid.shape, dtype=np.float32)
    w[inside] = tangents[tex.faces[fid[inside], 0], 3]
    Ti = Ti - np.sum(Ti * Ni, axis=2, keepdims=True) * Ni
    Ti /= np.maximum(np.linalg.norm(Ti, axis=2, keepdims=True), 1e-12)
    Bi = w[..., None] * np.cross(Ni, Ti)
    out = np.stack([np.sum(obj * Ti, axis=2), np.sum(obj * Bi, axis=2), np.sum(obj * Ni, axis=2)], axis=2)
    out = out / np.maximum(np.linalg.norm(out, axis=2, keepdims=True), 1e-12)
    out[~inside] = (0.0, 0.0, 1.0)
    return fill_gutters(prep, np.ascontiguousarray(out, dtype=np.float32))


# --- writing ----------------------------------------------------------------------------------------

def exportable(project):
    """``project`` on a layout that maps the surface one to one, and a note saying why when it was
    changed: a planar projection gives both sides of the part the same texels (no use to another
    program), so it is exported on the atlas."""
    if project.projection.kind == "planar":
        project = project.replace(projection=project.projection.replace(kind="atlas"))
        return project, "the planar projection maps both sides to the same texels, so this export uses the atlas layout"
    return project, ""


def export_pipeline(pipe, path: str | os.PathLike) -> list[Path]:
    """Write ``pipe``'s mesh, layout and maps to ``path`` (``.glb`` or ``.obj``); returns the files.

    The layout must map the surface one to one (``atlas``, ``mesh_uv``, ``lscm``, ``cylindrical``):
    a planar projection gives the palm the back of the hand's texels.
    """
    from skinviz.render.shading import skin_diffuse_color
    from skinviz.wrinkles.normalmap import encode_normals

    path = check_export_path(path)
    kind = pipe.project.projection.kind
    if kind == "planar":
        raise ExportError("a planar projection maps both sides of the part to the same texels; export with"
                          " --set projection.kind=atlas (or mesh_uv, lscm)")
    tex = pipe.texture()
    maps = pipe.maps()
    pts = pipe.mesh.V[tex.vertex_map]
    nrm = pipe.mesh.N[tex.vertex_map]
    st = tex.uv / np.array([tex.width, tex.height], dtype=np.float64)
    tangents = vertex_tangents(pts, nrm, st, tex.faces.astype(np.int64))
    normal_png = _png(encode_normals(tangent_space_normals(pipe, tangents)), "uint8")
    height_png = _png(np.clip(maps.height, 0.0, 1.0), "uint16")
    sh = pipe.project.shading
    albedo = [float(c) for c in skin_diffuse_color(sh.melanin, sh.blood)]
    faces = np.asarray(tex.faces, dtype=np.int64)
    if path.suffix.lower() == ".glb":
        files = {path: _glb_bytes(pts * METRES_PER_UNIT, nrm, st, tangents, faces, normal_png, height_png, albedo,
                                  name=pipe.mesh.name)}
    else:
        stem = path.stem
        files = {
            path.with_name(f"{stem}_normal.png"): normal_png,
            path.with_name(f"{stem}_height.png"): height_png,
            path.with_suffix(".mtl"): _mtl(stem, albedo).encode(),
            path: _obj(pipe.mesh, st, faces, tex.vertex_map, stem).encode(),
        }
    _write_all(files)
    return list(files)


def _png(pixels: np.ndarray, dtype: str) -> bytes:
    from skinviz.imageio import encode_image

    return encode_image(pixels, "png", dtype)


def _write_all(files: dict[Path, bytes]) -> None:
    """Write every file under a temporary name, then rename them all; on error remove the temporaries."""
    temps: list[tuple[str, Path]] = []
    placed: list[Path] = []  # new files (no file of that name before) already renamed into place
    try:
        for target, data in files.items():
            if target.is_dir():
                raise ExportError(f"{target} is a folder; cannot write the export's file there")
            fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
            temps.append((tmp, target))
            with os.fdopen(fd, "wb") as fh:
                fh.write(data)
        for tmp, target in temps:
            existed = target.exists()
            os.replace(tmp, target)
            if not existed:
                placed.append(target)
    except BaseException:
        for p in [Path(t) for t, _ in temps] + placed:
            try:
                p.unlink()
            except OSError:
                pass
        raise


def _glb_bytes(pts, nrm, st, tangents, faces, normal_png: bytes, height_png: bytes, albedo, *, name: str) -> bytes:
    import pygltflib as g

    blob = bytearray()
    views: list = []

    def add(data: bytes, target: int | None = None) -> int:
        while len(blob) % 4:
            blob.append(0)
        views.append(g.BufferView(buffer=0, byteOffset=len(blob), byteLength=len(data), target=target))
        blob.extend(data)
        return len(views) - 1

    accessors: list = []

    def accessor(arr: np.ndarray, kind: str, ctype: int, target: int, minmax: bool = False) -> int:
        view = add(arr.tobytes(), target)
        acc = g.Accessor(bufferView=view, componentType=ctype, count=int(arr.shape[0]), type=kind)
        if minmax:
            acc.min = arr.min(axis=0).tolist()
            acc.max = arr.max(axis=0).tolist()
        accessors.append(acc)
        return len(accessors) - 1

    f32 = np.float32
    pos = accessor(np.ascontiguousarray(pts, dtype=f32), g.VEC3, g.FLOAT, g.ARRAY_BUFFER, minmax=True)
    nor = accessor(np.ascontiguousarray(nrm / np.linalg.norm(nrm, axis=1, keepdims=True), dtype=f32), g.VEC3,
                   g.FLOAT, g.ARRAY_BUFFER)
    uv = accessor(np.ascontiguousarray(np.column_stack([st[:, 0], 1.0 - st[:, 1]]), dtype=f32), g.VEC2, g.FLOAT,
                  g.ARRAY_BUFFER)
    tan = accessor(np.ascontiguousarray(tangents, dtype=f32), g.VEC4, g.FLOAT, g.ARRAY_BUFFER)
    idx = accessor(np.ascontiguousarray(faces.reshape(-1), dtype=np.uint32), g.SCALAR, g.UNSIGNED_INT,
                   g.ELEMENT_ARRAY_BUFFER)
    img_n = add(normal_png)
    img_h = add(height_png)
    gltf = g.GLTF2(
        asset=g.Asset(generator="skinviz", version="2.0"),
        scene=0,
        scenes=[g.Scene(nodes=[0])],
        nodes=[g.Node(mesh=0, name=name)],
        meshes=[g.Mesh(name=name, primitives=[g.Primitive(
            attributes=g.Attributes(POSITION=pos, NORMAL=nor, TEXCOORD_0=uv, TANGENT=tan), indices=idx, material=0)])],
        materials=[g.Material(
            name="skin",
            pbrMetallicRoughness=g.PbrMetallicRoughness(baseColorFactor=[*albedo, 1.0], metallicFactor=0.0,
                                                         roughnessFactor=ROUGHNESS),
            normalTexture=g.NormalMaterialTexture(index=0, scale=1.0),
            extras={"skinviz_height_texture": 1, "skinviz_height_convention": "1 = skin surface, lower = furrow"},
        )],
        samplers=[g.Sampler(magFilter=g.LINEAR, minFilter=g.LINEAR_MIPMAP_LINEAR, wrapS=g.REPEAT, wrapT=g.REPEAT)],
        images=[g.Image(bufferView=img_n, mimeType="image/png", name="normal_tangent_space"),
                g.Image(bufferView=img_h, mimeType="image/png", name="height")],
        textures=[g.Texture(sampler=0, source=0, name="normal"), g.Texture(sampler=0, source=1, name="height")],
        accessors=accessors,
        bufferViews=views,
        buffers=[g.Buffer(byteLength=len(blob))],
    )
    gltf.set_binary_blob(bytes(blob))
    return b"".join(gltf.save_to_bytes())


def _mtl(stem: str, albedo) -> str:
    r, gr, b = albedo
    return (f"# skinviz: skin material, tangent-space normal map (OpenGL Y+), height map (1 = skin surface)\n"
            f"newmtl skin\nKa {r:.6f} {gr:.6f} {b:.6f}\nKd {r:.6f} {gr:.6f} {b:.6f}\nKs 0.2 0.2 0.2\nNs 50\n"
            f"Pr {ROUGHNESS}\nPm 0\nillum 2\nmap_Bump -bm 1 {stem}_normal.png\nnorm {stem}_normal.png\n"
            f"disp {stem}_height.png\n")


def _obj(mesh, st, faces, vmap, stem: str) -> str:
    """OBJ text: the mesh's own vertices and normals (one connected surface), the layout's texture
    vertices as ``vt``, and each face corner as ``v/vt/vn``."""
    def block(prefix: str, a: np.ndarray) -> str:
        return "".join(prefix + " ".join(repr(float(x)) for x in row) + "\n" for row in a)

    v = vmap[faces] + 1
    t = faces + 1
    lines = "".join(f"f {a}/{ta}/{a} {b}/{tb}/{b} {c}/{tc}/{c}\n" for (a, b, c), (ta, tb, tc) in zip(v, t))
    return (f"# skinviz export: millimetres\nmtllib {stem}.mtl\no {stem}\n" + block("v ", mesh.V)
            + block("vt ", st) + block("vn ", mesh.N) + "usemtl skin\n" + lines)

