"""Run inside Blender's Python (bpy) by tests/test_colour.py: a Cycles render of an exported .glb
under skinviz's light, in display colours.

Usage: python blender_colour.py FILE.glb OUT.png SIZE LX,LY,LZ

The camera is orthographic and looks along glTF's -Z (skinviz's view (0, 0); glTF +Y is up), framing
the part. skinviz's light is matched: its ambient term ``0.3 r`` is a uniform white world of
radiance 0.3 (a Lambertian surface of albedo r under it has radiance 0.3 r where nothing occludes
it), its parallel light ``0.7 r cos(theta)`` a sun of strength ``0.7 pi`` (Cycles' sun strength is
irradiance: radiance ``r E cos(theta) / pi``), travelling against the direction L towards the light
(given in glTF coordinates, which are skinviz's view space at view (0, 0)). The "Standard" view
transform (no Filmic or AgX tone curve) writes sRGB-encoded 8-bit RGBA; alpha marks the part
(transparent film). Imports nothing of skinviz.
"""
import math
import sys

import bpy
from mathutils import Vector


def main(src: str, out: str, size: int, light: tuple[float, float, float]) -> None:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=src)
    obj = next(o for o in bpy.data.objects if o.type == "MESH")
    scene = bpy.context.scene
    corners = [obj.matrix_world @ Vector(c) for c in obj.bound_box]
    lo = Vector([min(c[i] for c in corners) for i in range(3)])
    hi = Vector([max(c[i] for c in corners) for i in range(3)])
    c = (lo + hi) / 2
    ext = hi - lo
    cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
    cam.data.type = "ORTHO"
    cam.data.ortho_scale = 1.05 * max(ext.x, ext.z)  # glTF x and y are Blender's x and z
    cam.data.clip_end = 10.0 * max(ext)
    scene.collection.objects.link(cam)
    # glTF +Z (towards skinviz's viewer) is Blender's -Y: look along +Y with +Z up
    cam.location = (c.x, lo.y - 2.0 * max(ext), c.z)
    cam.rotation_euler = (math.pi / 2, 0.0, 0.0)
    scene.camera = cam
    sun = bpy.data.objects.new("sun", bpy.data.lights.new("sun", type="SUN"))
    sun.data.energy = 0.7 * math.pi
    sun.data.angle = 0.0
    towards = Vector((light[0], -light[2], light[1])).normalized()  # glTF (x, y, z) -> Blender (x, -z, y)
    sun.rotation_mode = "QUATERNION"
    sun.rotation_quaternion = Vector((0.0, 0.0, 1.0)).rotation_difference(towards)  # the sun shines along -Z
    scene.collection.objects.link(sun)
    world = bpy.data.worlds.new("ambient")
    world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.3, 0.3, 0.3, 1.0)
    world.node_tree.nodes["Background"].inputs["Strength"].default_value = 1.0
    scene.world = world
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = 16
    scene.cycles.seed = 1
    scene.cycles.max_bounces = 0  # direct light only, as skinviz
    scene.render.film_transparent = True
    scene.render.resolution_x = scene.render.resolution_y = size
    scene.render.resolution_percentage = 100
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    scene.view_settings.exposure = 0.0
    scene.view_settings.gamma = 1.0
    scene.display_settings.display_device = "sRGB"
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGBA"
    scene.render.image_settings.color_depth = "8"
    scene.render.filepath = out
    bpy.ops.render.render(write_still=True)


if __name__ == "__main__":
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    main(argv[0], argv[1], int(argv[2]), tuple(float(x) for x in argv[3].split(",")))
