"""Rendering benchmark: frames per second of Wrinkles mode for each lighting model, against
Overview mode in VTK's own lighting (the baseline), in the same run, window and mesh.

Run it with ``python -m skinviz.render.bench [--size 1024x768] [--frames 60] [--mesh PATH]``.

The mesh is ``data/meshes/hand.ply`` with planar texture coordinates along z
(``u = (x - xmin) / ext``, ``v = (y - ymin) / ext``, ``ext`` the larger of the x and y extents) and
a synthetic normal map: the nearest +z-facing vertex normal, bumped by a sinusoidal height field
(the frame time does not depend on the map's content). Each frame turns the camera by a degree
and is timed from ``Render()`` to ``glFinish`` (no read-back); the cases are interleaved frame by
frame so that drift in the machine's speed affects them alike. The result is the median.
"""
from __future__ import annotations

import argparse
import importlib.resources
import statistics
import time
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from skinviz.params import ShadingParams

__all__ = ["RenderBenchRow", "hand_scene", "bench_render", "format_table", "main"]


@dataclass(frozen=True)
class RenderBenchRow:
    """One benchmark case: ``fps = 1000 / ms``; ``ratio`` is its frame time over the baseline's."""

    case: str
    mode: str
    lighting: str
    ms: float
    fps: float
    ratio: float
    frames: int
    size: tuple[int, int]
    faces: int


def hand_scene(mesh_path: str | None = None, *, texture_size: int = 1024, bump: float = 0.6):
    """The benchmark's :class:`~skinviz.render.scene.SkinScene` (see the module docs)."""
    import pyvista as pv
    from scipy.spatial import cKDTree

    from skinviz.render.scene import SkinScene

    if mesh_path is None:
        res = importlib.resources.files("skinviz.data") / "meshes" / "hand.ply"
        with importlib.resources.as_file(res) as p:
            mesh = pv.read(str(p))
    else:
        mesh = pv.read(mesh_path)
    mesh = mesh.triangulate().clean()
    mesh = mesh.compute_normals(point_normals=True, cell_normals=False, auto_orient_normals=True, split_vertices=False)
    pts = np.asarray(mesh.points, dtype=np.float64)
    faces = np.asarray(mesh.faces).reshape(-1, 4)[:, 1:]
    normals = np.asarray(mesh.point_data["Normals"], dtype=np.float64)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    ext = float(max(hi[0] - lo[0], hi[1] - lo[1]))
    uv = np.column_stack([(pts[:, 0] - lo[0]) / ext, (pts[:, 1] - lo[1]) / ext])

    n = int(texture_size)
    front = normals[:, 2] > 0
    tree = cKDTree(uv[front])
    cu = (np.arange(n) + 0.5) / n
    cv = (n - np.arange(n) - 0.5) / n  # row 0 = top = largest v
    U, V = np.meshgrid(cu, cv)
    _, idx = tree.query(np.column_stack([U.ravel(), V.ravel()]))
    base = normals[front][idx].reshape(n, n, 3)
    k = 2 * np.pi * 40
    dhdu = bump * np.cos(k * U) * np.cos(0.7 * k * V)
    dhdv = -0.7 * bump * np.sin(k * U) * np.sin(0.7 * k * V)
    nm = base - np.stack([dhdu, dhdv, np.zeros_like(dhdu)], axis=-1) * np.abs(base[..., 2:3])
    nm /= np.linalg.norm(nm, axis=-1, keepdims=True)
    height = (0.5 + 0.5 * np.sin(k * U) * np.cos(0.7 * k * V)).astype(np.float32)
    return SkinScene(points=pts, faces=faces, normals=normals, tcoords=uv, normal_map=nm.astype(np.float32), height=height)


CASES = (
    ("overview (plain VTK)", "overview", "vtk"),
    ("overview (skin GLSL)", "overview", "blinn"),
    ("wrinkles blinn", "wrinkles", "blinn"),
    ("wrinkles brdf1", "wrinkles", "brdf1"),
    ("wrinkles brdf2", "wrinkles", "brdf2"),
)


def bench_render(
    mesh_path: str | None = None,
    *,
    size: tuple[int, int] = (1024, 768),
    frames: int = 60,
    warmup: int = 5,
    texture_size: int = 1024,
    verbose: bool = True,
) -> list[RenderBenchRow]:
    """Time every case of :data:`CASES`; print the table if ``verbose``; return the rows."""
    from skinviz.render.scene import SkinRenderer

    scene = hand_scene(mesh_path, texture_size=texture_size)
    times: dict[str, list[float]] = {c[0]: [] for c in CASES}
    with SkinRenderer(scene, size=size) as r:

        def setup(mode: str, lighting: str) -> None:
            if lighting == "vtk":
                r.actors.set_overview_shading("vtk")
            else:
                r.actors.set_overview_shading("skin")
                r.set_shading(ShadingParams(lighting=lighting))
            r.set_mode(mode)

        for case, mode, lighting in CASES:  # compile every shader, warm the caches
            setup(mode, lighting)
            for _ in range(warmup):
                r.draw()
        for i in range(frames):
            r.set_view((float(i % 30) - 15.0, 0.0))
            for case, mode, lighting in CASES:
                setup(mode, lighting)
                t0 = time.perf_counter()
                r.draw()
                times[case].append(time.perf_counter() - t0)
        r.actors.set_overview_shading("skin")
    base_ms = statistics.median(times[CASES[0][0]]) * 1000
    rows = []
    for case, mode, lighting in CASES:
        ms = statistics.median(times[case]) * 1000
        rows.append(
            RenderBenchRow(case, mode, lighting, ms, 1000.0 / ms, ms / base_ms, frames, tuple(size), len(scene.faces))
        )
    if verbose:
        print(format_table(rows))
    return rows


def format_table(rows: Sequence[RenderBenchRow]) -> str:
    if not rows:
        return ""
    w, h = rows[0].size
    lines = [
        f"rendering {rows[0].faces} triangles at {w}x{h}, median of {rows[0].frames} frames",
        f"{'case':24s} {'ms/frame':>9s} {'fps':>7s} {'x baseline':>11s}",
    ]
    for r in rows:
        lines.append(f"{r.case:24s} {r.ms:9.2f} {r.fps:7.1f} {r.ratio:11.2f}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m skinviz.render.bench", description=__doc__.splitlines()[0])
    ap.add_argument("--mesh", default=None, help="mesh file (default: the bundled hand)")
    ap.add_argument("--size", default="1024x768", help="WIDTHxHEIGHT (default 1024x768)")
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--texture", type=int, default=1024, help="normal map resolution (default 1024)")
    a = ap.parse_args(argv)
    w, h = (int(x) for x in a.size.lower().split("x"))
    bench_render(a.mesh, size=(w, h), frames=a.frames, texture_size=a.texture)
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
