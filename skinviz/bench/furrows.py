"""Benchmark of the furrow rasterizer, for ``skinviz bench``.

Rows (median of repeated runs, all in one process so that the peer is measured moments apart):

* the hand preset at 512 and 4096 texels square: a *generate* (both fields, noise, both normal
  maps) once the mesh's precompute (point-location grid, face ids, unperturbed normals: what
  depends on the mesh only, done once per projection) is cached, and the first, cold generate;
* a *remake* (only k_noise / k_bump changed);
* the peer: VTK's ``vtkEvenlySpacedStreamlines2D`` (Jobard-Lefer) placing one field's lines on the
  same 512 grid at the same spacing (f_density(1) = k_scale (1 + 6) texels), seeded at the mesh's
  centre; the thesis's own figure (8 s at 512 on an Athlon 1 GHz) beside it;
* the peak memory of a 4096 generate (tracemalloc: NumPy buffers) against its output buffers.
"""
from __future__ import annotations

import dataclasses
import time
import tracemalloc
from typing import Callable

import numpy as np

from skinviz.bench import Row, print_table

THESIS_512_MS = 8000.0


def median_cpu_ms(fn: Callable[[], object], repeat: int, warmup: int = 1) -> tuple[float, float]:
    """(median wall ms, median CPU ms of this process) of ``fn``: on a loaded machine the CPU time
    shows what the code costs, the wall time what a user waits."""
    import statistics

    for _ in range(warmup):
        fn()
    wall, cpu = [], []
    for _ in range(repeat):
        c, t = time.process_time(), time.perf_counter()
        fn()
        wall.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    return 1e3 * statistics.median(wall), 1e3 * statistics.median(cpu)


def hand_texture(resolution: int, kind: str = "planar"):
    """The hand preset's TextureMesh and FurrowParams at ``resolution`` texels (square grid), in the
    thesis's planar layout along +Z (the thesis's own setting) or ``kind``."""
    from skinviz.pipeline import Pipeline
    from skinviz.project import load_preset

    pr = load_preset("hand")
    pr = dataclasses.replace(pr, projection=pr.projection.replace(kind=kind, resolution=int(resolution)))
    return Pipeline(pr).texture(), pr.furrows


def field_on_grid(tex, which: int = 1) -> np.ndarray:
    """(H, W, 2) the field interpolated at texel centres (0 outside the mesh), row 0 at the top."""
    from skinviz.wrinkles.furrows import prepare_mesh

    prep = prepare_mesh(tex)
    fid = prep.faceid()
    H, W = fid.shape
    out = np.zeros((H, W, 2))
    i, j = np.nonzero(fid >= 0)
    f = fid[i, j]
    s, t = j + 0.5, H - i - 0.5
    tri = prep.faces[f]
    A, B, C = prep.uv[tri[:, 0]], prep.uv[tri[:, 1]], prep.uv[tri[:, 2]]
    if prep.periodic:
        s = s + W * np.round((A[:, 0] - s) / W)
    det = (B[:, 0] - A[:, 0]) * (C[:, 1] - A[:, 1]) - (C[:, 0] - A[:, 0]) * (B[:, 1] - A[:, 1])
    b1 = ((s - A[:, 0]) * (C[:, 1] - A[:, 1]) - (C[:, 0] - A[:, 0]) * (t - A[:, 1])) / det
    b2 = ((B[:, 0] - A[:, 0]) * (t - A[:, 1]) - (s - A[:, 0]) * (B[:, 1] - A[:, 1])) / det
    d = prep.d[which - 1]
    out[i, j] = (1 - b1 - b2)[:, None] * d[tri[:, 0]] + b1[:, None] * d[tri[:, 1]] + b2[:, None] * d[tri[:, 2]]
    return out


def vtk_streamlines_runner(tex, spacing: float) -> tuple[Callable[[], int], int]:
    """A callable that places evenly spaced lines of field 1 with VTK on the texel grid."""
    import vtk
    from vtk.util.numpy_support import numpy_to_vtk

    d = field_on_grid(tex, 1)
    H, W = d.shape[:2]
    img = vtk.vtkImageData()
    img.SetDimensions(W, H, 1)
    img.SetOrigin(0.5, 0.5, 0.0)
    img.SetSpacing(1.0, 1.0, 1.0)
    v = np.zeros((H * W, 3))
    v[:, :2] = d[::-1].reshape(-1, 2)  # VTK's point order is x fastest, y up from the bottom
    arr = numpy_to_vtk(v, deep=True)
    arr.SetName("d1")
    img.GetPointData().SetVectors(arr)
    inside = np.argwhere(np.linalg.norm(d, axis=2) > 0)
    ci, cj = inside[len(inside) // 2]
    f = vtk.vtkEvenlySpacedStreamlines2D()
    f.SetInputData(img)
    f.SetInputArrayToProcess(0, 0, 0, vtk.vtkDataObject.FIELD_ASSOCIATION_POINTS, "d1")
    f.SetStartPosition(cj + 0.5, H - ci - 0.5, 0.0)
    f.SetSeparatingDistance(spacing)
    f.SetSeparatingDistanceRatio(0.5)
    f.SetIntegratorTypeToRungeKutta2()
    f.SetInitialIntegrationStep(0.5)
    f.SetMaximumNumberOfSteps(4000)
    f.SetComputeVorticity(False)

    def run() -> int:
        f.Modified()
        f.Update()
        return f.GetOutput().GetNumberOfCells()

    return run, run()


def bench_furrows(quick: bool = False, resolutions: tuple[int, ...] = (512, 4096),
                  tex_factory: Callable[[int], tuple] = hand_texture) -> list[Row]:
    """Time generate / remake at each resolution and the VTK peer at 512; return the table rows."""
    from skinviz.wrinkles.furrows import WrinkleGenerator

    rows: list[Row] = []
    rep_small, rep_big = (5, 1) if quick else (21, 5)
    for res in resolutions:
        tex, params = tex_factory(res)
        rep = rep_small if res <= 1024 else rep_big
        t = time.perf_counter()
        gen = WrinkleGenerator(tex, threads=1 if res <= 1024 else None)  # the 512 target is on one core
        gen.generate(params)
        cold = 1e3 * (time.perf_counter() - t)
        seeds = iter(range(1, 10**6))
        gen_ms, gen_cpu = median_cpu_ms(lambda: gen.generate(params.replace(seed=next(seeds))), rep)  # noqa: B023 (called now)
        maps = gen.generate(params)
        remake_ms, remake_cpu = median_cpu_ms(
            lambda: gen.remake(params.replace(noise=0.1 + 0.01 * (next(seeds) % 50))), rep)  # noqa: B023
        gen.remake(params)
        label = (f"hand {res}x{res}: generate (2 fields + noise + normal map), {maps.stats['furrows']} furrows,"
                 f" {gen.threads} thread(s), cpu {gen_cpu:.1f} ms")
        if res == 512:
            spacing = params.scale * (params.density0 + params.density1)
            vtk_run, nlines = vtk_streamlines_runner(tex, spacing)
            vtk_ms, vtk_cpu = median_cpu_ms(vtk_run, rep)
            rows.append(Row(label, gen_ms, 10.0,
                            f"VTK EvenlySpacedStreamlines2D, 1 field, {nlines} lines, cpu {vtk_cpu:.1f} ms", vtk_ms))
            rows.append(Row("hand 512: generate vs VTK target (>= 9x faster)", gen_ms, vtk_ms / 9.0,
                            "thesis (Athlon 1 GHz, OpenGL)", THESIS_512_MS))
            if tex_factory is hand_texture:  # the same texel count in the chart atlas (target: within 1.2x)
                atex, _ = hand_texture(res, "atlas")
                ga = WrinkleGenerator(atex, threads=1)
                ga.generate(params)
                atlas_ms, atlas_cpu = median_cpu_ms(lambda: ga.generate(params.replace(seed=next(seeds))), rep)  # noqa: B023
                rows.append(Row(f"hand 512 on the atlas: generate, {ga.maps.stats['furrows']} furrows, 1 thread, cpu"
                                f" {atlas_cpu:.1f} ms (target: 1.2x the planar layout's)", atlas_ms, 1.2 * gen_ms,
                                f"planar layout, same texels, same run, cpu {gen_cpu:.1f} ms", gen_ms))
            g2 = WrinkleGenerator(tex)  # the default: both fields in parallel on 2 cores
            if g2.threads > 1:
                g2.generate(params)
                two_ms, two_cpu = median_cpu_ms(lambda: g2.generate(params.replace(seed=next(seeds))), rep)  # noqa: B023
                rows.append(Row(f"hand 512: generate, default {g2.threads} threads, cpu {two_cpu:.1f} ms", two_ms, None,
                                "VTK EvenlySpacedStreamlines2D, 1 field", vtk_ms))
        else:
            rows.append(Row(label, gen_ms, 600.0 if res == 4096 else None))
        rows.append(Row(f"hand {res}: first generate, with the mesh precompute", cold))
        rows.append(Row(f"hand {res}: remake (k_noise/k_bump only), cpu {remake_cpu:.1f} ms", remake_ms, gen_ms / 4.0))
        if res == max(resolutions):
            H, W = maps.height.shape
            out_bytes = maps.height.nbytes + maps.height0.nbytes + maps.normal.nbytes + maps.tangent_normal.nbytes
            del maps
            g2 = WrinkleGenerator(tex)
            tracemalloc.start()
            g2.generate(params)
            _, peak = tracemalloc.get_traced_memory()
            tracemalloc.stop()
            rows.append(Row(f"hand {res}: peak MiB of a first generate (target: 3x the {out_bytes / 2**20:.0f} MiB"
                            " of outputs)", peak / 2**20, 3 * out_bytes / 2**20))
            del g2
    return rows


def main(quick: bool = False) -> list[Row]:  # pragma: no cover - manual entry point
    rows = bench_furrows(quick)
    print_table("Furrows: height field, normal maps", rows)
    return rows


if __name__ == "__main__":  # pragma: no cover
    main()
