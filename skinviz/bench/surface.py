"""Benchmark of the surface furrows (issue 10) beside the thesis method, on the same mesh and texels.

``python -m skinviz.bench.surface [part ...]`` prints, per part and texel count, the surface
method's trace (both fields, once per field edit, independent of the texel count) and rasterise
(height map) times, and the thesis method's generate of the height map (``rasterize_furrows``, both
fields, its mesh precompute cached) on the same projected mesh. Median wall / CPU ms of repeats.
Not wired into ``skinviz bench`` yet (phase 2).
"""
from __future__ import annotations

import dataclasses
import sys

from skinviz.bench.furrows import median_cpu_ms

#: (part, texel counts) measured by default: the issue's targets.
CASES = (("hand", (512, 1024, 4096)), ("head", (2048,)))


def bench_part(part: str, resolutions: tuple[int, ...], repeat: int = 5) -> list[dict]:
    """Rows of timings (ms) for ``part`` (a preset name, or a bundled part with the default project)."""
    from skinviz.pipeline import Pipeline
    from skinviz.project import PRESETS, Project, load_preset
    from skinviz.wrinkles.furrows import prepare_mesh, rasterize_furrows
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
        rw, rc = median_cpu_ms(lambda lay=lay: rasterize_surface_furrows(fur, lay), repeat)
        prep = prepare_mesh(tex)
        prep.precompute()
        thw, thc = median_cpu_ms(lambda prep=prep: rasterize_furrows(prep, pr.furrows), repeat)
        rows.append({"part": part, "texels": f"{tex.width}x{tex.height}", "faces": pipe.mesh.n_faces,
                     "furrows": fur.n_furrows, "trace_ms": tw, "raster_ms": rw, "surface_ms": tw + rw,
                     "surface_cpu_ms": tc + rc, "thesis_ms": thw, "thesis_cpu_ms": thc})
    return rows


def print_rows(rows: list[dict]) -> None:
    """One line per row, in columns."""
    cols = ("part", "texels", "faces", "furrows", "trace_ms", "raster_ms", "surface_ms", "surface_cpu_ms",
            "thesis_ms", "thesis_cpu_ms")
    print("  ".join(f"{c:>14}" for c in cols))
    for r in rows:
        print("  ".join(f"{r[c]:>14.1f}" if isinstance(r[c], float) else f"{r[c]!s:>14}" for c in cols))


def main(argv: list[str] | None = None) -> None:
    args = sys.argv[1:] if argv is None else argv
    cases = [(a, dict(CASES).get(a, (1024,))) for a in args] if args else list(CASES)
    rows = []
    for part, res in cases:
        rows += bench_part(part, res)
    print_rows(rows)


if __name__ == "__main__":
    main()
