"""``skinviz bench``: the performance targets, each timed beside a peer in the same run.

Machines here are noisy, so every figure is the median of repeated runs, and what matters is the
ratio to the peer measured in the same process moments apart.
"""
from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass
class Row:
    task: str
    ours_ms: float
    target_ms: float | None = None
    peer: str | None = None
    peer_ms: float | None = None

    @property
    def within(self) -> str:
        """"yes" / "NO" against the target, "" without one."""
        return "" if self.target_ms is None else ("yes" if self.ours_ms <= self.target_ms else "NO")

    def line(self) -> str:
        tgt = f"{self.target_ms:g}" if self.target_ms is not None else "-"
        ok = self.within
        if self.peer_ms is not None:
            peer = f"{self.peer} {self.peer_ms:.2f} ms ({self.peer_ms / max(self.ours_ms, 1e-9):.1f}x)"
        else:
            peer = "-"
        return f"| {self.task} | {self.ours_ms:.2f} | {tgt} | {ok} | {peer} |"


def median_ms(fn: Callable[[], object], repeat: int, warmup: int = 1) -> float:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return 1e3 * statistics.median(times)


def format_table(title: str, rows: list[Row]) -> str:
    """The rows as a Markdown table under a level-3 heading."""
    head = ["", f"### {title}", "", "| task | median ms | target ms | within | peer, same run (peer / ours) |",
            "|---|---|---|---|---|"]
    return "\n".join(head + [r.line() for r in rows])


def print_table(title: str, rows: list[Row]) -> None:
    print(format_table(title, rows))


def bench_geometry(quick: bool = False) -> list[Row]:
    import igl

    from skinviz.geometry.fields import FieldInterpolator, constraint_from_tangent
    from skinviz.geometry.mesh import load_part, make_mesh
    from skinviz.geometry.projection import project_mesh, with_fields
    from skinviz.params import InterpolationParams, ProjectionParams
    from skinviz.project import load_preset

    rep = 5 if quick else 30
    preset = load_preset("hand")
    hand = load_part("hand")
    cons = list(preset.constraints)
    rows = []

    from scipy.interpolate import RBFInterpolator

    idx = [c.vertex for c in cons]
    vals = np.array([list(c.d1) + list(c.d2) for c in cons])
    peer = median_ms(lambda: RBFInterpolator(hand.V[idx], vals, kernel="linear")(hand.V), rep)
    idw = FieldInterpolator(hand, InterpolationParams(method="inverse_distance"))
    ours = median_ms(lambda: idw.solve(cons), rep)  # distances cached: what a vector edit costs
    rows.append(Row(f"inverse-distance fields per vector edit, hand ({hand.n_vertices} v, {len(cons)} edits)",
                    ours, 2.0, "scipy RBFInterpolator (linear)", peer))
    cold = median_ms(lambda: FieldInterpolator(hand, InterpolationParams(method="inverse_distance")).solve(cons), rep)
    rows.append(Row("inverse-distance fields from scratch (all distances), hand", cold, None,
                    "scipy RBFInterpolator (linear)", peer))

    def geodesic_rows(mesh, label, target, rep, exact_peer=True, method="geodesic_heat"):
        gi = FieldInterpolator(mesh, InterpolationParams(method=method))
        gi.solve(cons)  # distances from the edited vertices, as after the user's first edits
        k = [0]

        def edit():  # the user drags one vector: new direction, same vertex
            k[0] += 1
            c = cons[k[0] % len(cons)]
            d1 = np.array(c.d1) * (0.9 + 0.1 * (k[0] % 3))
            cons2 = list(cons)
            cons2[k[0] % len(cons)] = constraint_from_tangent(mesh, c.vertex, d1, c.d2)
            gi.solve(cons2)

        ours = median_ms(edit, rep)
        rng = np.random.default_rng(0)
        fresh = iter(rng.choice(mesh.n_vertices, 200, replace=False).tolist())

        def new_vertex():  # the user edits a vertex never edited before: one heat solve (or two)
            v = next(fresh)
            gi.solve(cons + [constraint_from_tangent(mesh, v, (0, 0.5, 0), (0.5, 0, 0))])

        ours_new = median_ms(new_vertex, max(3, rep // 3))
        if method == "transport":  # potpourri3d's own transport (prefactored), both fields: two calls
            import potpourri3d as pp3d

            solver = pp3d.MeshVectorHeatSolver(mesh.V, mesh.F)
            ids = np.array([c.vertex for c in cons], dtype=np.int64)
            vecs = np.tile([1.0, 0.0], (ids.size, 1))
            solver.transport_tangent_vectors(ids, vecs)
            peer_name, peer = "potpourri3d transport_tangent_vectors, both fields", median_ms(
                lambda: [solver.transport_tangent_vectors(ids, vecs) for _ in range(2)], max(3, rep // 3))
        elif exact_peer:
            src = np.array([cons[0].vertex], dtype=np.int64)
            vt = np.arange(mesh.n_vertices, dtype=np.int64)
            e = np.zeros(0, dtype=np.int64)
            peer_name, peer = "igl.exact_geodesic, 1 source", median_ms(
                lambda: igl.exact_geodesic(mesh.V, mesh.F, src, e, vt, e), 3, 0)
        else:  # exact geodesics take minutes here: the peer is the heat method without the split
            def heat_from_scratch():
                d = igl.HeatGeodesicsData()
                igl.heat_geodesics_precompute(mesh.V, mesh.F, mesh.mean_edge_length() ** 2, d)
                igl.heat_geodesics_solve(d, np.array([cons[0].vertex], dtype=np.int64))

            peer_name, peer = "heat geodesics without precompute, 1 source", median_ms(heat_from_scratch, 1, 0)
        what = "transported" if method == "transport" else "geodesic"
        rows.append(Row(f"{what} fields per vector edit, {label} ({mesh.n_vertices} v)", ours, target,
                        peer_name, peer))
        rows.append(Row(f"{what} fields, newly edited vertex, {label}", ours_new, None, peer_name, peer))

    geodesic_rows(hand, "hand", 20.0, rep)
    geodesic_rows(hand, "hand", 2.0, rep, method="transport")
    V2, F2 = igl.upsample(hand.V, hand.F, 2)
    big = make_mesh(V2, F2, name="hand x16")
    geodesic_rows(big, "upsampled hand", 200.0, max(3, rep // 3), exact_peer=False)
    geodesic_rows(big, "upsampled hand", 200.0, max(3, rep // 3), exact_peer=False, method="transport")
    big_idw = FieldInterpolator(big, InterpolationParams(method="inverse_distance"))
    big_cons = [constraint_from_tangent(big, c.vertex, c.d1, c.d2) for c in cons]
    big_idw.solve(big_cons)
    rows.append(Row(f"inverse-distance fields per vector edit, upsampled hand ({big.n_vertices} v)",
                    median_ms(lambda: big_idw.solve(big_cons), max(3, rep // 3)), 200.0,
                    None, None))

    f = idw.solve(cons)
    planar = preset.projection.replace(kind="planar")  # the thesis's (the preset's own layout is the atlas)
    ours = median_ms(lambda: project_mesh(hand, f, planar), rep)
    peer = _vtk_plane_map_ms(hand, rep)
    rows.append(Row("planar projection of the hand with both fields", ours, 5.0,
                    "vtkTextureMapToPlane (tcoords only)", peer))
    atlas = preset.projection.replace(kind="atlas")
    tex = project_mesh(hand, f, atlas)  # the chart atlas built (or read from the cache) once
    ours = median_ms(lambda: project_mesh(hand, f, atlas), rep)
    rows.append(Row("atlas layout of the hand with both fields (chart atlas cached)", ours, None,
                    "vtkTextureMapToPlane (tcoords only)", peer))
    ours = median_ms(lambda: with_fields(tex, hand, f), rep)
    rows.append(Row("after a vector edit: the new fields mapped onto the kept atlas layout", ours, None,
                    "vtkTextureMapToPlane (tcoords only)", peer))
    arm = load_part("arm")
    fa = FieldInterpolator(arm).solve([])
    pp = ProjectionParams(kind="cylindrical", axis=(0, 1, 0))
    ours = median_ms(lambda: project_mesh(arm, fa, pp), rep)
    peer = _vtk_cylinder_map_ms(arm, rep)
    rows.append(Row("cylindrical projection of the arm, seam split", ours, None, "vtkTextureMapToCylinder", peer))
    return rows


def _polydata(mesh):
    import pyvista as pv

    faces = np.column_stack([np.full(mesh.n_faces, 3), mesh.F]).ravel()
    return pv.PolyData(mesh.V, faces)


def _vtk_plane_map_ms(mesh, rep):
    from vtkmodules.vtkFiltersTexture import vtkTextureMapToPlane

    poly = _polydata(mesh)
    f = vtkTextureMapToPlane()
    f.SetInputData(poly)
    lo, hi = mesh.V.min(axis=0), mesh.V.max(axis=0)
    f.AutomaticPlaneGenerationOff()
    f.SetOrigin(lo[0], lo[1], 0.0)
    f.SetPoint1(hi[0], lo[1], 0.0)
    f.SetPoint2(lo[0], hi[1], 0.0)

    def run():
        f.Modified()
        f.Update()

    return median_ms(run, rep)


def _vtk_cylinder_map_ms(mesh, rep):
    from vtkmodules.vtkFiltersTexture import vtkTextureMapToCylinder

    poly = _polydata(mesh)
    f = vtkTextureMapToCylinder()
    f.SetInputData(poly)
    f.AutomaticCylinderGenerationOff()
    f.SetPoint1(0, -100, 0)
    f.SetPoint2(0, 100, 0)
    f.PreventSeamOn()

    def run():
        f.Modified()
        f.Update()

    return median_ms(run, rep)


def bench_rendering(quick: bool = False) -> list[Row]:
    """Frame times of Wrinkles mode per lighting model beside Overview in plain VTK shading."""
    from skinviz.bench.render import bench_render

    res = bench_render(frames=15 if quick else 60, verbose=False)
    base = res[0].ms
    return [Row(f"{r.case}, {r.size[0]}x{r.size[1]} ({r.fps:.0f} fps)", r.ms,
                None if r.mode == "overview" else min(1000 / 30, 1.5 * base),
                None if r is res[0] else res[0].case, None if r is res[0] else base) for r in res]


def bench_sweeps(quick: bool = False) -> list[Row]:
    """16-point sweep at 512 with 1 and 2 local workers, and the per-point overhead."""
    from skinviz.bench.sweep import bench_sweep

    res = bench_sweep(quick=quick, print_table=False)
    one = next(r for r in res if r["workers"] == 1 and r["speedup"] is not None)
    rows = []
    for r in res:
        label = (f"{r['case']}, {r['workers']} worker{'s' if r['workers'] > 1 else ''}: wall (work "
                 f"{1e3 * r['work_s']:.0f} ms, overhead {r['overhead_ms_per_point']:.1f} ms a point)")
        peer = r is not one and r["speedup"] is not None
        rows.append(Row(label, 1e3 * r["wall_s"], None, "1 worker" if peer else None,
                        1e3 * one["wall_s"] if peer else None))
    return rows


def bench_wrinkles(quick: bool = False) -> list[Row]:
    from skinviz.bench.furrows import bench_furrows

    return bench_furrows(quick=quick)


def bench_metric(quick: bool = False) -> list[Row]:
    from skinviz.bench.metrics import bench_metrics

    return bench_metrics(quick=quick)


GROUPS = {
    "geometry": ("Geometry: fields and texture space", bench_geometry),
    "furrows": ("Furrows: height field, noise and normal maps of the hand preset", bench_wrinkles),
    "render": ("Rendering: frame time; target 30 fps and 1.5x plain VTK", bench_rendering),
    "sweep": ("Sweeps: 16 points at 512, 1 vs 2 local workers", bench_sweeps),
    "surface": ("Surface furrows: per field edit, beside the thesis method and VTK", None),
    "metrics": ("Metrics: the pattern metrics of the hand beside its generation, whole commands", bench_metric),
}


def run_bench(quick: bool = False, only: str | None = None, markdown: str | None = None) -> dict[str, list[Row]]:
    """Run the benchmark groups (all, or ``only`` one) and print their tables; with ``markdown``
    (a path), also write them into that Markdown page (:func:`skinviz.bench.page.write_page`):
    each group's section is replaced, the rest of the page kept."""
    import os

    if markdown is not None:
        from skinviz.bench.page import check_page_path

        check_page_path(markdown)  # before minutes of timing
    os.environ.setdefault("PYVISTA_OFF_SCREEN", "true")
    out = {}
    groups = GROUPS
    for key, (title, fn) in groups.items():
        if only and key != only:
            continue
        if fn is None:  # bench.surface imports this module: looked up when run
            from skinviz.bench.surface import bench_rows as fn
        rows = fn(quick)
        if rows:
            print_table(title, rows)
        out[key] = rows
    if markdown is not None:
        from skinviz.bench.page import write_page

        write_page(markdown, {k: format_table(GROUPS[k][0], v) for k, v in out.items()}, quick=quick)
        print(f"\nwrote {markdown}")
    return out
