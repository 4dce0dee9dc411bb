"""Export of the wrinkled part for other programs: glTF 2.0 binary (``.glb``) or OBJ + MTL + maps.

What is written (``skinviz export PART_OR_PROJECT -o hand.glb``, or ``-o hand.obj [--obj-units mm]``):

* the mesh: in glTF as the layout's texture vertices (a vertex on a chart seam once per chart, as
  glTF needs), positions in metres (the mesh's millimetres / 1000, glTF's unit), with normals, UVs
  and tangents; in OBJ the mesh's own vertices (metres, or millimetres with ``units="mm"``) and
  normals, and the layout's UVs as ``vt`` (so the surface stays one piece);
* a PBR material: base colour the skin albedo of the project's melanin and blood (eq. 5.7, linear),
  metallic 0, roughness :data:`ROUGHNESS`, and the **tangent-space normal map** (8-bit PNG, linear
  data: no sRGB / gAMA / cHRM chunks);
* the **height map** (16-bit grey PNG, 1 = skin surface, lower = furrow, linear data) with its
  physical scale: ``(h - midlevel) * metres_per_unit`` is the displacement along the normal that
  the normal map's slopes stand for (midlevel :data:`HEIGHT_MIDLEVEL`, metres per unit from
  :func:`height_relief_mm`), and beside it ``NAME_height_m.exr``, the same displacement in metres
  (float, 0 = skin surface, negative = into the skin). glTF has no slot for a height map: it is
  ``images[1]`` / ``textures[1]``, named with its scale in the material's ``extras``
  (``skinviz_height_texture``, ``skinviz_height_metres_per_unit``, ``skinviz_height_midlevel``);
  beside either asset ``NAME_maps.json`` records them too (with ``height_units_per_unit``, the same
  scale in the asset's length unit). The MTL names the normal map as ``map_Bump -bm 1`` (the key
  Blender's importer wires to a Normal Map node) and ``norm``, the height as ``disp``.

Tangent space is MikkTSpace (:mod:`skinviz.geometry.tangents`, the reference algorithm that
Blender, Unreal and glTF viewers use): the bitangent ``B = w N x T`` points where ``v`` grows in
Blender's UVs (up the image), and a texel stores ``(n.T, n.B, n.N)`` of the perturbed normal ``n``
with the texel's interpolated ``T``, ``N`` (green up: the OpenGL / Blender / glTF "Y+" convention;
flip green for DirectX engines). The atlas layout has no mirrored charts, so ``w = +1`` everywhere
and readers that drop ``w`` (VTK, ParaView) shade the furrows as grooves too; a mesh's own UVs or a
cylindrical projection can have mirrored parts (``w = -1``), which :func:`mirrored_note` reports.
glTF's UV origin is the image's top-left corner, so its ``v`` is ``1 - t / H``; OBJ's ``vt`` is
``(s / W, t / H)``.

Files are written under temporary names in the target folder and renamed at the end: an error
leaves nothing half-written. They get the mode of any new file (``0666`` less the umask).
"""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from skinviz.errors import SkinvizError

__all__ = ["EXPORT_SUFFIXES", "EXPORT_UNITS", "ExportError", "check_export_path", "export_pipeline", "export_tangents",
           "height_relief_mm",
           "mirrored_note"]

EXPORT_SUFFIXES = (".glb", ".obj")
#: Roughness of the skin material (glTF's metallic-roughness model; skin is a fairly rough dielectric).
ROUGHNESS = 0.45
#: glTF lengths are metres; the meshes are in millimetres.
METRES_PER_UNIT = 1e-3
#: Length units of the OBJ export: metres (what Blender, three.js and glTF assume) or the mesh's millimetres.
EXPORT_UNITS = ("m", "mm")
#: Height-map value of the skin surface (furrows are lower).
HEIGHT_MIDLEVEL = 1.0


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

def export_tangents(pipe):
    """MikkTSpace frames of ``pipe``'s layout, per vertex of the exported mesh.

    Returns
    -------
    source : (V',) int64
        Texture vertex of each exported vertex (a texture vertex whose corners fall in different
        MikkTSpace groups is exported once per group; usually none).
    faces : (nF, 3) int64
        Triangles indexing the exported vertices.
    tangents : (V', 4) float64
        ``(T, w)`` of each exported vertex.
    """
    from skinviz.geometry.tangents import corner_tangents, split_by_frame

    tex = pipe.texture()
    st = tex.uv / np.array([tex.width, tex.height], dtype=np.float64)
    tf = tex.faces.astype(np.int64)
    per_corner, group = corner_tangents(pipe.mesh.V[tex.vertex_map], pipe.mesh.N[tex.vertex_map], st, tf)
    source, faces = split_by_frame(tf, group)
    tangents = np.zeros((source.size, 4))
    tangents[faces.reshape(-1)] = per_corner.reshape(-1, 4)
    return source, faces, tangents


def _split_texture(tex, source: np.ndarray, faces: np.ndarray):
    """``tex`` with its vertices repeated as ``source`` says and ``faces`` re-indexed (same texels)."""
    from dataclasses import replace

    if source.size == tex.uv.shape[0]:
        return tex
    per_vertex = {k: getattr(tex, k)[source] for k in ("uv", "vertex_map", "d1", "d2", "m1", "m2", "normals",
                                                         "frames")}
    if tex.vector_map is not None:
        per_vertex["vector_map"] = tex.vector_map[source]
    return replace(tex, faces=faces.astype(tex.faces.dtype), **per_vertex)


def tangent_space_normals(pipe, source: np.ndarray, faces: np.ndarray, tangents: np.ndarray) -> np.ndarray:
    """(H, W, 3) float32 tangent-space normal map of ``pipe``'s maps in the MikkTSpace frames of
    :func:`export_tangents` (see the module docs); ``(0, 0, 1)`` outside the charts, gutters filled."""
    from skinviz.wrinkles.furrows import fill_gutters, interpolate_vertex_values
    from skinviz.wrinkles.prepared import prepare_mesh

    tex = pipe.texture()
    split = _split_texture(tex, source, faces)
    prep = pipe.prepared() if split is tex else prepare_mesh(split)
    obj = pipe.object_normals()
    N = pipe.mesh.N[split.vertex_map]
    Ni = interpolate_vertex_values(prep, N, unit=True)
    Ti = interpolate_vertex_values(prep, np.ascontiguousarray(tangents[:, :3]), unit=True)
    fid = prep.faceid()
    inside = fid >= 0
    w = np.zeros(fid.shape, dtype=np.float32)
    w[inside] = tangents[faces[fid[inside], 0], 3]
    Ti = Ti - np.sum(Ti * Ni, axis=2, keepdims=True) * Ni
    Ti /= np.maximum(np.linalg.norm(Ti, axis=2, keepdims=True), 1e-12)
    Bi = w[..., None] * np.cross(Ni, Ti)
    out = np.stack([np.sum(obj * Ti, axis=2), np.sum(obj * Bi, axis=2), np.sum(obj * Ni, axis=2)], axis=2)
    out = out / np.maximum(np.linalg.norm(out, axis=2, keepdims=True), 1e-12)
    out[~inside] = (0.0, 0.0, 1.0)
    return fill_gutters(prep, np.ascontiguousarray(out, dtype=np.float32))


def mirrored_note(pipe) -> str:
    """A note when some exported frames are mirrored (``w = -1``; the ``atlas`` layout has none, a
    mesh's own UVs or a cylindrical projection can): readers that drop ``w`` shade those furrows
    as ridges there. Empty when there are none."""
    _, faces, tangents = export_tangents(pipe)
    frac = float((tangents[faces.reshape(-1), 3] < 0).mean())
    if frac == 0:
        return ""
    return (f"{100 * frac:.3g} % of the face corners have mirrored tangent frames (w = -1: mirrored UV charts or"
            " flipped triangles);"
            " readers that ignore w (VTK, ParaView) shade their furrows as ridges: export with"
            " --set projection.kind=atlas for frames without mirroring")


def height_relief_mm(pipe) -> float:
    """Millimetres of relief per unit of the height map: the depth that the normal map's slopes
    stand for (``k_bump`` times the relief of one unit of height, see
    :mod:`skinviz.wrinkles.normalmap`), so a displacement by ``(h - 1)`` times this matches the
    normal map."""
    from skinviz.wrinkles.normalmap import bump_factors
    from skinviz.wrinkles.surface_maps import surface_bump

    fp = pipe.project.furrows
    texel = float(pipe.texture().texel_size)
    k = surface_bump(fp, texel) if fp.method == "surface" else bump_factors(fp, texel)[0]
    return float(k) * texel


# --- writing ----------------------------------------------------------------------------------------

def exportable(project):
    """``project`` on a layout that maps the surface one to one, and a note saying why when it was
    changed: a planar projection gives both sides of the part the same texels (no use to another
    program), so it is exported on the atlas."""
    if project.projection.kind == "planar":
        project = project.replace(projection=project.projection.replace(kind="atlas"))
        return project, "the planar projection maps both sides to the same texels, so this export uses the atlas layout"
    return project, ""


def export_pipeline(pipe, path: str | os.PathLike, *, units: str = "m") -> list[Path]:
    """Write ``pipe``'s mesh, layout and maps to ``path`` (``.glb`` or ``.obj``); returns the files.

    The layout must map the surface one to one (``atlas``, ``mesh_uv``, ``lscm``, ``cylindrical``):
    a planar projection gives the palm the back of the hand's texels. ``units``: the OBJ's length
    unit, ``m`` (default) or ``mm`` (the mesh's own); glTF is always in metres.
    """
    from skinviz.render.shading import skin_diffuse_color
    from skinviz.wrinkles.normalmap import encode_normals

    path = check_export_path(path)
    if units not in EXPORT_UNITS:
        raise ExportError(f"units = {units!r}: choose {' or '.join(EXPORT_UNITS)} (the OBJ's length unit)")
    kind = pipe.project.projection.kind
    if kind == "planar":
        raise ExportError("a planar projection maps both sides of the part to the same texels; export with"
                          " --set projection.kind=atlas (or mesh_uv, lscm)")
    tex = pipe.texture()
    maps = pipe.maps()
    source, faces, tangents = export_tangents(pipe)
    vmap = tex.vertex_map[source]
    pts = pipe.mesh.V[vmap]
    nrm = pipe.mesh.N[vmap]
    st = tex.uv[source] / np.array([tex.width, tex.height], dtype=np.float64)
    normal_png = _png(encode_normals(tangent_space_normals(pipe, source, faces, tangents)), "uint8")
    height_png = _png(np.clip(maps.height, 0.0, 1.0), "uint16")
    relief_m = height_relief_mm(pipe) * METRES_PER_UNIT
    height_exr = _encode(((np.asarray(maps.height, dtype=np.float64) - HEIGHT_MIDLEVEL) * relief_m), "exr", "float")
    sh = pipe.project.shading
    albedo = [float(c) for c in skin_diffuse_color(sh.melanin, sh.blood)]
    stem = path.stem
    names = {"normal": f"{stem}_normal.png", "height": f"{stem}_height.png", "height_m": f"{stem}_height_m.exr"}
    height = height_info(relief_m, names)
    glb = path.suffix.lower() == ".glb"
    if glb:  # the maps are inside the .glb
        units = "m"
        height = {**height, "height_texture": f"{path.name}: textures[1] (images[1])",
                  "normal_texture": f"{path.name}: the material's normalTexture (textures[0])"}
    scale = METRES_PER_UNIT if units == "m" else 1.0
    info = {"format": "skinviz-export-maps", "version": 1, "asset": path.name, "units": units, **height,
            "height_units_per_unit": relief_m / METRES_PER_UNIT * scale}
    files = {path.with_name(names["height_m"]): height_exr,
             path.with_name(f"{stem}_maps.json"): (json.dumps(info, indent=2) + "\n").encode()}
    if glb:
        files[path] = _glb_bytes(pts * METRES_PER_UNIT, nrm, st, tangents, faces, normal_png, height_png, albedo,
                                 name=pipe.mesh.name, height=height)
    else:
        files.update({
            path.with_name(names["normal"]): normal_png,
            path.with_name(names["height"]): height_png,
            path.with_suffix(".mtl"): _mtl(stem, albedo, names).encode(),
            path: _obj(pipe.mesh, tex.uv / np.array([tex.width, tex.height], dtype=np.float64),
                       tex.faces.astype(np.int64), tex.vertex_map, stem, scale, units).encode(),
        })
    _write_all(files, path)
    return list(files)


def height_info(relief_m: float, names: dict[str, str]) -> dict:
    """What a displacement set up from the exported files needs: the height map's metres per unit
    and midlevel, the sign convention, and the files (recorded in the glTF material's ``extras``
    and the OBJ's ``*_maps.json``)."""
    return {
        "height_texture": names["height"],
        "height_metres_per_unit": relief_m,
        "height_midlevel": HEIGHT_MIDLEVEL,
        "height_convention": "displacement along the normal = (h - midlevel) * metres_per_unit; h = 1 is the skin"
                             " surface, lower values are furrows (inward)",
        "height_metres_exr": names["height_m"],
        "height_metres_convention": "metres along the normal, 0 = skin surface, negative = into the skin",
        "normal_texture": names["normal"],
        "normal_convention": "tangent space, MikkTSpace frames, OpenGL Y+ (green up), linear data",
    }


def _png(pixels: np.ndarray, dtype: str) -> bytes:
    return _encode(pixels, "png", dtype)


def _encode(pixels: np.ndarray, ext: str, dtype: str) -> bytes:
    from skinviz.imageio import encode_image

    return encode_image(pixels, ext, dtype, data=True)


def _write_all(files: dict[Path, bytes], index: Path) -> None:
    """Replace the export's files together (:func:`skinviz.atomic.replace_set`: temporaries in the
    folder, renamed into place when all are complete, ``index`` last; on error the temporaries are
    removed and the previous files are unchanged). The files get the mode a new file gets (``0666``
    less the umask)."""
    from skinviz.atomic import replace_set

    for target in files:
        if target.is_dir():
            raise ExportError(f"{target} is a folder; cannot write the export's file there")
    with replace_set(index.parent, index=index.name) as fileset:
        for target, data in files.items():
            with open(fileset.temp(target.name), "wb") as fh:
                fh.write(data)


def _glb_bytes(pts, nrm, st, tangents, faces, normal_png: bytes, height_png: bytes, albedo, *, name: str,
               height: dict) -> bytes:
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
            extras={"skinviz_height_texture": 1, "skinviz_height_metres_per_unit": height["height_metres_per_unit"],
                    "skinviz_height_midlevel": height["height_midlevel"],
                    "skinviz_height_convention": height["height_convention"],
                    "skinviz_height_metres_exr": height["height_metres_exr"]},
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


def _mtl(stem: str, albedo, names: dict[str, str]) -> str:
    """The MTL: ``map_Bump`` is the tangent-space normal map (Blender's importer wires it to a
    Normal Map node), ``norm`` the same map for readers that know that key, ``disp`` the height."""
    r, gr, b = albedo
    return (f"# skinviz: skin material; {names['normal']}: tangent-space normal map (MikkTSpace, OpenGL Y+),"
            f" linear data (Non-Color); {names['height']}: height, 1 = skin surface (see {stem}_maps.json)\n"
            f"newmtl skin\nKa {r:.6f} {gr:.6f} {b:.6f}\nKd {r:.6f} {gr:.6f} {b:.6f}\nKs 0.2 0.2 0.2\nNs 50\n"
            f"Pr {ROUGHNESS}\nPm 0\nillum 2\nmap_Bump -bm 1 {names['normal']}\nnorm {names['normal']}\n"
            f"disp {names['height']}\n")


def _obj(mesh, st, faces, vmap, stem: str, scale: float, units: str) -> str:
    """OBJ text: the mesh's own vertices (times ``scale``) and normals (one connected surface), the
    layout's texture vertices as ``vt``, and each face corner as ``v/vt/vn``."""
    def block(prefix: str, a: np.ndarray) -> str:
        return "".join(prefix + " ".join(repr(float(x)) for x in row) + "\n" for row in a)

    v = vmap[faces] + 1
    t = faces + 1
    lines = "".join(f"f {a}/{ta}/{a} {b}/{tb}/{b} {c}/{tc}/{c}\n" for (a, b, c), (ta, tb, tc) in zip(v, t))
    unit = "metres" if units == "m" else "millimetres"
    return (f"# skinviz export: {unit}\nmtllib {stem}.mtl\no {stem}\n" + block("v ", mesh.V * scale)
            + block("vt ", st) + block("vn ", mesh.N) + "usemtl skin\n" + lines)
