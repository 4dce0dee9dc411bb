"""Run inside Blender's Python (bpy) by tests/test_export.py: import a .glb as Blender does, and report.

Usage: python blender_check.py FILE.glb|FILE.obj OUT.npz [render HEIGHT.png METRES_PER_UNIT MIDLEVEL]

Writes OUT.npz with what the test checks: a JSON summary (vertex and face counts, UV layers, how the
material's nodes are linked, the colour space of every image the importer loaded), the mesh's
vertex positions, and per loop (face corner) its vertex, Blender's own MikkTSpace tangent and
bitangent sign, and its normal; with ``render``, three small Cycles CPU renders looking at the palm:
with the normal map (its image set to Non-Color first, as the docs tell users to), with a Bump node
fed by the height map at its recorded scale (an independent route from the height to the shading:
furrows inward), and with neither. Imports nothing of skinviz (this interpreter has Blender's numpy
1.x).
"""
import json
import sys

import bpy
import numpy as np


def main(src: str, out: str, render: list | None) -> None:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    if src.lower().endswith(".obj"):
        bpy.ops.wm.obj_import(filepath=src)
    else:
        bpy.ops.import_scene.gltf(filepath=src)
    obj = next(o for o in bpy.data.objects if o.type == "MESH")
    me = obj.data
    mat = me.materials[0]
    nodes = mat.node_tree.nodes
    bsdf = next(n for n in nodes if n.type == "BSDF_PRINCIPLED")
    summary = {"vertices": len(me.vertices), "faces": len(me.polygons),
               "triangles": all(len(p.vertices) == 3 for p in me.polygons),
               "uv_layers": [u.name for u in me.uv_layers], "normal_linked": bsdf.inputs["Normal"].is_linked}
    if summary["normal_linked"]:
        nm = bsdf.inputs["Normal"].links[0].from_node
        summary["normal_node"] = nm.type
        summary["normal_space"] = getattr(nm, "space", None)
        summary["normal_uv_map"] = getattr(nm, "uv_map", None)
        img_node = nm.inputs["Color"].links[0].from_node if nm.inputs["Color"].is_linked else None
        if img_node is not None and img_node.image is not None:
            summary["normal_image_size"] = list(img_node.image.size)
            summary["normal_image_colorspace"] = img_node.image.colorspace_settings.name
            summary["normal_image_file"] = bpy.path.basename(img_node.image.filepath)
    summary["image_colorspaces"] = {bpy.path.basename(i.filepath) or i.name: i.colorspace_settings.name
                                    for i in bpy.data.images}
    summary["custom_properties"] = {k: (v if isinstance(v, (int, float, str)) else str(v)) for k, v in mat.items()}
    summary["base_color"] = list(bsdf.inputs["Base Color"].default_value)
    me.calc_tangents(uvmap=me.uv_layers[0].name)
    n = len(me.loops)
    vidx = np.zeros(n, dtype=np.int64)
    me.loops.foreach_get("vertex_index", vidx)
    tan = np.zeros(n * 3)
    me.loops.foreach_get("tangent", tan)
    sign = np.zeros(n)
    me.loops.foreach_get("bitangent_sign", sign)
    nor = np.zeros(n * 3)
    me.loops.foreach_get("normal", nor)
    co = np.zeros(len(me.vertices) * 3)
    me.vertices.foreach_get("co", co)
    arrays = {"co": co.reshape(-1, 3), "loop_vertex": vidx, "loop_tangent": tan.reshape(-1, 3),
              "loop_sign": sign, "loop_normal": nor.reshape(-1, 3)}
    if render:
        arrays["with_map"], arrays["with_bump"], arrays["without_map"] = renders(obj, mat, bsdf, *render)
    np.savez(out, summary=json.dumps(summary), **arrays)


def renders(obj, mat, bsdf, height_png, metres_per_unit, midlevel):
    """Three 96 x 96 Cycles CPU renders of the palm side under a grazing sun: with the normal map
    linked (its image Non-Color), with a Bump node on the height map (Non-Color, height
    ``(h - midlevel) * metres_per_unit``), and with nothing on the Normal input."""
    scene = bpy.context.scene
    from mathutils import Vector

    box = [obj.matrix_world @ Vector(v) for v in obj.bound_box]  # the OBJ importer turns Y up in the object's matrix
    lo = np.array([min(v[i] for v in box) for i in range(3)])
    hi = np.array([max(v[i] for v in box) for i in range(3)])
    c, size = (lo + hi) / 2, float((hi - lo).max())
    cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
    cam.data.type = "ORTHO"
    cam.data.ortho_scale = size * 0.12  # about 0.25 mm a pixel: the furrows are a few pixels wide
    scene.collection.objects.link(cam)
    # glTF's -Z (the palm) is Blender's +Y: look at the middle of the palm from +Y
    cam.location = (c[0], c[1] + 2 * size, c[2] - 0.12 * size)
    cam.rotation_euler = (np.pi / 2, 0.0, np.pi)
    scene.camera = cam
    sun = bpy.data.objects.new("sun", bpy.data.lights.new("sun", type="SUN"))
    sun.data.energy = 2.0
    sun.rotation_euler = (np.radians(30), 0.0, np.pi)  # travels to -Y and down: 60 degrees off the palm
    scene.collection.objects.link(sun)
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = 8
    scene.cycles.seed = 1
    scene.render.resolution_x = scene.render.resolution_y = 96
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"
    tree = mat.node_tree
    normal_link = bsdf.inputs["Normal"].links[0]
    normal_map = normal_link.from_node
    normal_map.inputs["Color"].links[0].from_node.image.colorspace_settings.name = "Non-Color"
    himg = bpy.data.images.load(height_png)
    himg.colorspace_settings.name = "Non-Color"
    htex = tree.nodes.new("ShaderNodeTexImage")
    htex.image = himg
    uvn = tree.nodes.new("ShaderNodeUVMap")
    uvn.uv_map = obj.data.uv_layers[0].name
    tree.links.new(uvn.outputs["UV"], htex.inputs["Vector"])
    sub = tree.nodes.new("ShaderNodeMath")
    sub.operation = "SUBTRACT"
    tree.links.new(htex.outputs["Color"], sub.inputs[0])
    sub.inputs[1].default_value = float(midlevel)
    bump = tree.nodes.new("ShaderNodeBump")
    bump.inputs["Strength"].default_value = 1.0
    bump.inputs["Distance"].default_value = float(metres_per_unit)
    tree.links.new(sub.outputs["Value"], bump.inputs["Height"])
    out = []
    for mode in ("map", "bump", "none"):
        for link in list(bsdf.inputs["Normal"].links):
            tree.links.remove(link)
        if mode == "map":
            tree.links.new(normal_map.outputs["Normal"], bsdf.inputs["Normal"])
        elif mode == "bump":
            tree.links.new(bump.outputs["Normal"], bsdf.inputs["Normal"])
        path = bpy.app.tempdir + f"render_{mode}.png"
        scene.render.filepath = path
        bpy.ops.render.render(write_still=True)
        img = bpy.data.images.load(path)
        px = np.array(img.pixels[:], dtype=np.float32).reshape(img.size[1], img.size[0], -1)[..., :3]
        out.append(px)
    return out


if __name__ == "__main__":
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    main(argv[0], argv[1], argv[3:6] if len(argv) > 2 and argv[2] == "render" else None)
