"""Benchmark of the surface furrows beside the thesis method, on the same mesh and texels.

``python -m skinviz.bench.surface [part ...]`` prints, per part and texel count, the surface
method's trace (both fields, once per field edit, independent of the texel count), rasterise
(height map, the layout's index already built) and normal map (:func:`~skinviz.wrinkles.normalmap.normal_maps`
on that height) times and their total, which is what a field edit costs; the layout index (built
once per layout: a new resolution or projection) on its own; and the thesis method's height map
(``rasterize_furrows``, both fields, its mesh precompute cached) with the same normal map, its
total, and the ratio of the two totals (surface / thesis). Then the case the targets are for, "after a
field edit": :class:`~skinviz.wrinkles.surface_maps.SurfaceGenerator` ``generate`` after one field's
vectors changed (field 1 alternately as interpolated and 2 % shorter, each with its texture): field 1
traced again and drawn while it is traced, the minimum with field 2's kept raster, noise, gutters
and the normal map, with the project's own furrow parameters; and the same ``generate`` after both
fields changed (a whole generate: both traced, then drawn). Median wall / CPU ms of repeats; CPU
time is this process's, so on a shared machine it shows what the code costs, the wall time what a
user waits. ``skinviz bench --only surface`` prints the same as a table beside the thesis method and VTK's
evenly spaced streamlines (the furrow benchmark's peer) on the same texels, and the peak memory of a
first generate at 4096 against 3x its outputs (:func:`peak_row`, in a fresh process:
``python -m skinviz.bench.surface --peak 4096``).
"""
from __future__ import annotations

import dataclasses
import sys

import numpy as np

from skinviz.bench.furrows import median_cpu_ms

#: (part, texel counts) measured by default: the targets' cases, and the app's live preview (256).
CASES = (("hand", (256, 512, 1024, 4096)), ("head", (2048,)))
#: The targets, ms: both fields' height and normal maps after a field edit. Printed beside
#: the edit (one field traced and drawn again) and beside a whole generate (both fields again).
TARGETS = {("hand", 1024): 40.0, ("hand", 4096): 800.0, ("head", 2048): 400.0}
#: Field 1's vectors are scaled by this for the edit rows (a one-field edit that changes its trace).
EDIT_SCALE = 0.98


def edit_runner(pipe, pr, fields, surf, tex, threads: int = 2, both: bool = False):
    """A call that generates the surface method's maps after an edit of field 1 (alternately its
    vectors as given and ``EDIT_SCALE`` times them, each with its own texture), as the app does
    after a drag: the generator keeps field 2's trace and raster and the texel precompute. With
    ``both``, both fields' vectors change: a whole generate (both traced and drawn)."""
    from skinviz.geometry.fields import DirectionFields
    from skinviz.wrinkles.surface_maps import SurfaceGenerator

    edited = DirectionFields(np.asarray(fields.d1) * EDIT_SCALE,
                             np.asarray(fields.d2) * EDIT_SCALE if both else fields.d2)
    states = [(tex, fields), (pipe.texture(edited), edited)]
    gen = SurfaceGenerator(surf, tex, fields, threads=threads)
    gen.generate(pr.furrows)
    turn = [0]

    def run():
        turn[0] ^= 1
        gen.retarget(*states[turn[0]])
        return gen.generate(pr.furrows)

    return run


def bench_part(part: str, resolutions: tuple[int, ...], repeat: int = 5) -> list[dict]:
    """Rows of timings (ms) for ``part`` (a preset name, or a bundled part with the default project)."""
    from skinviz.pipeline import Pipeline
    from skinviz.project import PRESETS, Project, load_preset
    from skinviz.wrinkles import _furrows
    from skinviz.wrinkles.furrows import prepare_mesh, rasterize_furrows
    from skinviz.wrinkles.normalmap import normal_maps
    from skinviz.wrinkles.surface import (
        SurfaceFurrowParams,
        layout_raster,
        prepare_surface,
        rasterize_surface_furrows,
        trace_surface_furrows,
    )

    pr = load_preset(part) if part in PRESETS else Project(part=part)
    rows = []
    pipe = Pipeline(pr)
    fields = pipe.fields()
    surf = prepare_surface(pipe.mesh)
    sp = SurfaceFurrowParams()
    tw, tc = median_cpu_ms(lambda: trace_surface_furrows(surf, fields, sp), repeat)
    fur = trace_surface_furrows(surf, fields, sp)
    for n in resolutions:
        proj = dataclasses.replace(pr.projection, resolution=int(n))
        pipe.update(dataclasses.replace(pr, projection=proj))
        tex = pipe.texture()
        lay = layout_raster(tex)
        H, W = lay.shape
        rep = repeat if n <= 2048 else max(3, repeat // 2)
        iw, _ = median_cpu_ms(lambda lay=lay, W=W: _furrows.surface_layout_index(
            surf.capsule, lay.face, lay.bary, lay.footprint, 0.0, W), 1, warmup=0)
        h = np.empty((H, W), dtype=np.float32)
        rw, rc = median_cpu_ms(lambda lay=lay, h=h: rasterize_surface_furrows(fur, lay, out=h), rep)
        prep = prepare_mesh(tex)
        prep.precompute()
        nbuf = np.empty((H, W, 3), dtype=np.float32)

        def normals(height, prep=prep, nbuf=nbuf):
            return normal_maps(prep, height, pr.furrows, tangent=False, out=(nbuf, None))

        nw, nc = median_cpu_ms(lambda h=h: normals(h), rep)
        thw, thc = median_cpu_ms(lambda prep=prep: rasterize_furrows(prep, pr.furrows), rep)
        th_h = np.ascontiguousarray(rasterize_furrows(prep, pr.furrows).height0, dtype=np.float32)
        tnw, tnc = median_cpu_ms(lambda th_h=th_h: normals(th_h), rep)
        total, th_total = tw + rw + nw, thw + tnw
        ew, ec = median_cpu_ms(edit_runner(pipe, pr, fields, surf, tex), rep)
        gw, gc = median_cpu_ms(edit_runner(pipe, pr, fields, surf, tex, both=True), rep)
        rows.append({"part": part, "texels": f"{W}x{H}", "faces": pipe.mesh.n_faces, "furrows": fur.n_furrows,
                     "index_ms": iw, "trace_ms": tw, "raster_ms": rw, "normal_ms": nw, "surface_ms": total,
                     "surface_cpu_ms": tc + rc + nc, "target_ms": TARGETS.get((part, int(n)), float("nan")),
                     "thesis_ms": th_total, "thesis_cpu_ms": thc + tnc, "ratio": total / th_total,
                     "edit_ms": ew, "edit_cpu_ms": ec, "generate_ms": gw, "generate_cpu_ms": gc})
    return rows


def peak_memory(resolution: int) -> dict:
    """In this process (run it fresh): how much a first generate of the hand preset at ``resolution``
    raises the peak resident memory above the resident memory before it (the layout, its index, the
    texel precompute, the trace, the rasters, the maps and the tangent-space map; C allocations
    included), and the outputs' size, MiB. Linux: the peak is reset to the current use before the
    generate (``/proc/self/clear_refs``) and read back as ``VmHWM``; elsewhere ``ru_maxrss`` (which
    may also hold the peak of the process that started this one)."""
    import resource

    import psutil

    from skinviz.pipeline import Pipeline
    from skinviz.project import load_preset

    pr = load_preset("hand")
    pipe = Pipeline(pr.replace(projection=pr.projection.replace(resolution=int(resolution))))
    pipe.texture()
    pipe.generator()
    before = psutil.Process().memory_info().rss
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")   # the high-water mark := the current resident memory
        linux = True
    except OSError:
        linux = False
    maps = pipe.maps()
    tangent = maps.tangent_normal
    if linux:
        with open("/proc/self/status") as fh:
            peak = next(int(line.split()[1]) * 1024 for line in fh if line.startswith("VmHWM:"))
    else:
        scale = 1 if sys.platform == "darwin" else 1024   # ru_maxrss: bytes on macOS, KiB elsewhere
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * scale
    out = maps.height.nbytes + maps.height0.nbytes + maps.normal.nbytes + tangent.nbytes
    return {"peak_mib": (peak - before) / 2**20, "outputs_mib": out / 2**20}


def peak_row(resolution: int = 4096):
    """:func:`peak_memory` measured in a fresh process, as a benchmark row against 3x the outputs."""
    import json
    import subprocess

    from skinviz.bench import Row

    out = subprocess.run([sys.executable, "-m", "skinviz.bench.surface", "--peak", str(int(resolution))],
                         capture_output=True, text=True, check=True).stdout
    d = json.loads(out.strip().splitlines()[-1])
    return Row(f"hand {resolution} surface: peak memory of a first generate over the memory before it, MiB (target: "
               f"3x the {d['outputs_mib']:.0f} MiB of outputs)", d["peak_mib"], 3 * d["outputs_mib"])


def bench_rows(quick: bool = False) -> list:
    """``skinviz bench``'s rows: the surface method's parts (trace + rasterise + normal map, both
    fields) beside the thesis method's height + normal map on the same mesh and texels; a whole
    generate (both fields again) and a generate after a field edit, each against the target
    (its targets are for after a field edit: the whole generate shows the other reading); VTK's
    ``vtkEvenlySpacedStreamlines2D`` (one field) on the hand's 1024 texels, all in this run."""
    from skinviz.bench import Row
    from skinviz.bench.furrows import vtk_streamlines_runner
    from skinviz.pipeline import Pipeline
    from skinviz.project import load_preset

    cases = (("hand", (1024,)),) if quick else CASES
    out = []
    for part, res in cases:
        for r in bench_part(part, res, repeat=3 if quick else 5):
            target = None if r["target_ms"] != r["target_ms"] else r["target_ms"]
            out.append(Row(f"{r['part']} {r['texels']} surface: trace {r['trace_ms']:.0f} + rasterise "
                           f"{r['raster_ms']:.0f} + normal map {r['normal_ms']:.0f} ms ({r['furrows']} furrows; "
                           f"cpu {r['surface_cpu_ms']:.0f} ms)", r["surface_ms"], None,
                           "thesis method, height + normal map", r["thesis_ms"]))
            # beside the thesis method's maps in this run (the 40 ms target is about 1.3x its time on the hand
            # at 1024): on a busy machine the ratio says more than the time
            thesis = ("thesis method, height + normal map", r["thesis_ms"])
            out.append(Row(f"{r['part']} {r['texels']} surface generate, both fields traced and drawn again, "
                           f"noise + normal map (cpu {r['generate_cpu_ms']:.0f} ms)", r["generate_ms"], target,
                           *thesis))
            out.append(Row(f"{r['part']} {r['texels']} surface after a field edit: field 1 traced and drawn again, "
                           f"field 2 kept, noise + normal map (cpu {r['edit_cpu_ms']:.0f} ms)", r["edit_ms"], target,
                           *thesis))
    pr = load_preset("hand")
    tex = Pipeline(pr.replace(projection=pr.projection.replace(resolution=1024))).texture()
    run, nlines = vtk_streamlines_runner(tex, 7.0)
    vtk_ms, _ = median_cpu_ms(run, 3)
    out.append(Row(f"VTK EvenlySpacedStreamlines2D on the hand's 1024 texels (1 field, {nlines} lines)", vtk_ms))
    if not quick and sys.platform != "win32":
        out.append(peak_row(4096))
    return out


def print_rows(rows: list[dict]) -> None:
    """One line per row, in columns."""
    cols = ("part", "texels", "faces", "furrows", "index_ms", "trace_ms", "raster_ms", "normal_ms", "surface_ms",
            "surface_cpu_ms", "target_ms", "thesis_ms", "thesis_cpu_ms", "ratio", "edit_ms", "edit_cpu_ms",
            "generate_ms", "generate_cpu_ms")
    print("  ".join(f"{c:>14}" for c in cols))
    for r in rows:
        print("  ".join(f"{r[c]:>14.2f}" if c == "ratio" else (f"{r[c]:>14.1f}" if isinstance(r[c], float)
                                                               else f"{r[c]!s:>14}") for c in cols))


def main(argv: list[str] | None = None) -> None:
    args = sys.argv[1:] if argv is None else argv
    if args[:1] == ["--peak"]:   # (a fresh process: see peak_row)
        import json

        print(json.dumps(peak_memory(int(args[1]) if len(args) > 1 else 4096)))
        return
    cases = [(a, dict(CASES).get(a, (1024,))) for a in args] if args else list(CASES)
    rows = []
    for part, res in cases:
        rows += bench_part(part, res)
    print_rows(rows)


if __name__ == "__main__":
    main()
