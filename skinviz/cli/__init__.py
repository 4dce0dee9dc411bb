"""The ``skinviz`` command line."""
from __future__ import annotations

import os
import sys

if sys.argv[1:2] == ["bench"]:  # before NumPy loads: OpenBLAS's spinning threads skew timings on 2 cores
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import dataclasses
import json
import time
import warnings
from pathlib import Path

from skinviz import __version__
from skinviz.cli.options import INT_ARG, SEED_ARG, number_arg, path_arg
from skinviz.errors import SkinvizError
from skinviz.geometry.mesh import PARTS
from skinviz.params import (
    DISPLAY_MODES,
    LIGHTING_MODELS,
    MESH_UNITS,
    PROJECT_SECTIONS,
    RENDER_SIZE_RANGE,
    RENDER_ZOOM_RANGE,
    ParameterError,
)
from skinviz.project import PRESETS, Project, open_target
from skinviz.settings import apply_settings, key_in, parse_value, with_units  # noqa: F401  (public here too)

SECTIONS = PROJECT_SECTIONS

TARGET_HELP = (f"a bundled part ({', '.join(PARTS)}; {', '.join(p for p in PRESETS if p in PARTS)} open their"
               f" preset projects), a preset ({', '.join(p for p in PRESETS if p not in PARTS)}),"
               " a project file (.json) or a mesh file (.obj .off .ply .stl .vtk .vtp)")


def _load(args) -> Project:
    project = open_target(args.target)
    if getattr(args, "units", None) is not None:
        project = with_units(project, args.units)
    if getattr(args, "resolution", None) is not None:
        project = dataclasses.replace(project, projection=project.projection.replace(resolution=args.resolution))
    if getattr(args, "seed", None) is not None:
        project = dataclasses.replace(project, furrows=project.furrows.replace(seed=args.seed))
    return apply_settings(project, getattr(args, "set", None) or [])


# --- subcommands ------------------------------------------------------------------------------


def cmd_info(args) -> int:
    import numpy as np

    from skinviz.geometry.projection import distortion_summary
    from skinviz.pipeline import Pipeline

    project = _load(args)
    pipe = Pipeline(project)
    m = pipe.mesh
    t0 = time.perf_counter()
    f = pipe.fields()
    t1 = time.perf_counter()
    tex = pipe.texture(f)
    t2 = time.perf_counter()
    lo, hi = m.V.min(axis=0), m.V.max(axis=0)
    from skinviz.geometry.mesh import count_nonmanifold_edges

    info = {
        "mesh": project.mesh_label,
        "mesh_units": project.mesh.units if project.mesh.units != "unitless" else
        f"unitless ({project.mesh.unit_mm:g} mm per unit)",
        "vertices": m.n_vertices,
        "triangles": m.n_faces,
        "bounding_box": {"min": lo.round(3).tolist(), "max": hi.round(3).tolist()},
        "surface_area": round(float(m.face_areas().sum()), 3),
        "mean_edge_length": round(m.mean_edge_length(), 4),
        "non_manifold_edges": count_nonmanifold_edges(m.F),
        "edited_vertices": len(project.constraints),
        "interpolation": project.interpolation.method,
        "field_1_magnitude": _stats(f.m1),
        "field_2_magnitude": _stats(f.m2),
        "angle_between_fields_deg": _stats(np.degrees(np.arccos(np.clip(
            np.einsum("ij,ij->i", f.d1, f.d2) / np.maximum(f.m1 * f.m2, 1e-300), -1, 1)))),
        "projection": project.projection.kind,
        "texel_grid": [tex.width, tex.height],
        "texel_size_mm": round(tex.texel_size, 5),
        "periodic": tex.periodic,
        "seam_duplicated_vertices": int(tex.uv.shape[0] - m.n_vertices),
        "distortion": {k: round(v, 4) for k, v in distortion_summary(tex, m.face_areas()).items()},
        "furrows": _furrow_summary(project.furrows, tex.texel_size),
        "timing_ms": {"interpolate": round(1e3 * (t1 - t0), 2), "project": round(1e3 * (t2 - t1), 2)},
    }
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        for k, v in info.items():
            print(f"{k:28s} {v}")
    return 0


def _furrow_summary(fp, texel_size: float) -> dict:
    """The furrow method and its sizes at |d| = 1 in mm (with k_scale folded in: nothing silent)."""
    if fp.method == "surface":
        from skinviz.wrinkles.surface import PATTERN_SPACING, SurfaceFurrowParams

        sp = SurfaceFurrowParams.from_furrows(fp)
        return {"method": "surface", "spacing_mm": round(sp.spacing_mm * PATTERN_SPACING, 4),
                "width_mm": round(sp.width_mm, 4), "step_mm": round(sp.length_mm, 4), "depth": round(sp.depth, 4)}
    from skinviz.wrinkles.furrows import core_params

    c = core_params(fp, texel_size)
    px = float(texel_size)
    band = float(c["width_scale"] * (fp.density0 + fp.density1)) * px
    return {"method": "thesis", "exclusion_width_mm": round(band, 4),
            "width_mm": round(float(c["width_scale"] * (c["width0"] + c["width1"])) * px, 4),
            "step_mm": round(float(c["len_scale"] * (fp.length0 + fp.length1)) * px, 4)}


def _stats(x) -> dict[str, float]:
    import numpy as np

    return {"min": round(float(np.min(x)), 4), "mean": round(float(np.mean(x)), 4), "max": round(float(np.max(x)), 4)}


#: What ``skinviz fields -o`` writes (matplotlib's formats).
FIELD_PICTURE_SUFFIXES = (".png", ".pdf", ".svg", ".jpg", ".jpeg", ".tif", ".tiff", ".webp", ".eps")


def cmd_fields(args) -> int:
    from skinviz.analysis.plots import plot_fields
    from skinviz.pipeline import Pipeline

    suffix = args.output.suffix.lower()
    if suffix not in FIELD_PICTURE_SUFFIXES:
        raise ParameterError(f"-o {args.output}: unknown picture type {suffix or '(none)'!r}; use one of"
                             f" {', '.join(FIELD_PICTURE_SUFFIXES)}")
    if args.output.is_dir():
        raise ParameterError(f"-o {args.output} is a folder; give a picture file name such as fields.png")
    project = _load(args)
    pipe = Pipeline(project)
    tex = pipe.texture()
    out = plot_fields(tex, args.output, edited_vertices=[c.vertex for c in project.constraints],
                      overlapping=project.projection.kind == "planar",
                      spacing=args.spacing,
                      title=f"{project.mesh_label}: {project.projection.kind}, {project.interpolation.method},"
                            f" {len(project.constraints)} edited")
    print(f"wrote {out} ({tex.width}x{tex.height}; field 1 red, field 2 green, edited vertices blue)")
    return 0


def cmd_params(args) -> int:
    from skinviz import params as P

    for section, cls in (("mesh", P.MeshParams), ("projection", P.ProjectionParams),
                         ("interpolation", P.InterpolationParams),
                         ("furrows", P.FurrowParams), ("shading", P.ShadingParams)):
        print(f"[{section}]")
        inst = cls()
        for f in dataclasses.fields(cls):
            rng = cls._ranges.get(f.name) or cls._choices.get(f.name)
            extra = f"  range {list(rng)}" if rng else ""
            print(f"  {f.name:22s} = {getattr(inst, f.name)!r}{extra}")
    return 0


def cmd_save(args) -> int:
    from skinviz.project import save_project

    project = _load(args)
    save_project(project, args.output)
    print(f"wrote {args.output}")
    return 0


def _pair(text: str, what: str, kind=float, n: int = 2):
    parts = text.replace("x", ",").split(",")
    try:
        vals = tuple(kind(v) for v in parts)
    except ValueError:
        vals = ()
    if len(vals) != n:
        raise ParameterError(f"{what} = {text!r}: expected {n} numbers")
    return vals


IMAGE_OUTPUT_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".exr", ".bmp")


def _check_render_options(args, light, view) -> None:
    """Refuse what would give a black image or fail after the generate, before any work."""
    import math

    lo, hi = RENDER_ZOOM_RANGE
    if not (math.isfinite(args.zoom) and lo <= args.zoom <= hi):
        raise ParameterError(f"--zoom = {args.zoom!r}: expected a number from {lo:g} to {hi:g}")
    if not all(math.isfinite(v) for v in view):
        raise ParameterError(f"--view = {args.view}: azimuth and elevation must be finite numbers (degrees)")
    if not all(math.isfinite(v) and abs(v) <= 1e15 for v in light) or math.hypot(*light) < 1e-12:
        raise ParameterError(f"--light = {args.light}: expected a non-zero direction x,y,z of finite numbers"
                             " (each within +-1e15)")
    if not all(abs(v) <= 1e15 for v in view):
        raise ParameterError(f"--view = {args.view}: azimuth and elevation must be within +-1e15 degrees")
    out = Path(args.output)
    if out.suffix.lower() not in IMAGE_OUTPUT_SUFFIXES:
        raise ParameterError(f"-o {args.output}: unknown image type {out.suffix or '(none)'!r}; use one of"
                             f" {', '.join(IMAGE_OUTPUT_SUFFIXES)}")
    if out.is_dir():
        raise ParameterError(f"-o {args.output} is a folder; give an image file name such as shot.png")
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise ParameterError(f"-o {args.output}: the folder {parent} does not exist; create it first")


def cmd_render(args) -> int:
    """Generate the wrinkles of a project and render one view of it off-screen."""
    from skinviz.render.renderer import save_screenshot

    project = _load(args)
    if args.lighting:
        project = dataclasses.replace(project, shading=project.shading.replace(lighting=args.lighting))
    size = _pair(args.size, "--size", int)
    lo, hi = RENDER_SIZE_RANGE
    if not (lo <= size[0] <= hi and lo <= size[1] <= hi):
        raise ParameterError(f"--size = {args.size}: width and height must be {lo} to {hi} pixels")
    light = _pair(args.light, "--light", float, 3)
    view = _pair(args.view, "--view", float)
    _check_render_options(args, light, view)
    t0 = time.perf_counter()
    from skinviz.pipeline import Pipeline

    scene = Pipeline(project).scene(wrinkles=args.mode in ("wrinkles", "height"))
    t1 = time.perf_counter()
    save_screenshot(args.output, scene, mode=args.mode, shading=project.shading, size=size, light=light,
                    view=view, parallel=not args.perspective, only_edited=args.only_edited, zoom=args.zoom,
                    mipmap=args.prefilter)
    t2 = time.perf_counter()
    print(f"wrote {args.output} ({size[0]}x{size[1]}, {args.mode}, {project.shading.lighting};"
          f" wrinkles {1e3 * (t1 - t0):.0f} ms, render {1e3 * (t2 - t1):.0f} ms)")
    return 0


def cmd_generate(args) -> int:
    """Generate the height field and normal maps and write them with a JSON report."""
    from skinviz.imageio import check_formats, write_maps
    from skinviz.pipeline import Pipeline
    from skinviz.wrinkles.bounds import check_memory

    project = _load(args)
    formats = check_formats([f.strip() for f in args.formats.split(",") if f.strip()], args.tiff)
    if not formats:
        raise ParameterError(f"--formats {args.formats!r} names no format; give one or more of png, exr, tif")
    out = Path(args.output)
    if out.exists() and not out.is_dir():
        raise ParameterError(f"-o {args.output} is a file, not a folder; give a folder for the maps")
    t0 = time.perf_counter()
    pipe = Pipeline(project)
    tex = pipe.texture()
    t1 = time.perf_counter()
    # the whole command, the writing of the maps included, before anything is made or written
    check_memory(tex.width, tex.height, normal_maps=2, threads=pipe.grid()["threads"], write_formats=formats)
    more = {}
    if args.save_project:  # written with the maps, so that the folder's project is this run's
        from skinviz.project import project_bytes

        more["project.json"] = project_bytes(project, out / "project.json")
    report = write_maps(pipe.maps(), pipe.grid(), args.output, formats=formats, tiff=args.tiff, files_extra=more,
                        extra={"target": str(args.target), "mesh": project.mesh_label,
                                     "projection": project.projection.to_dict(),
                                     "interpolation": project.interpolation.to_dict(),
                                     "edited_vertices": len(project.constraints),
                                     "geometry_seconds": t1 - t0})
    files = report.get("files", [])
    print(f"wrote {len(files)} files to {args.output} ({tex.width}x{tex.height};"
          f" {report.get('furrows', report.get('stats', {}).get('furrows', '?'))} furrows)")
    return 0


def cmd_export(args) -> int:
    """Generate the wrinkles and write the part for other programs (glTF binary or OBJ + MTL + maps)."""
    from skinviz.export import check_export_path, export_pipeline, exportable, mirrored_note
    from skinviz.pipeline import Pipeline

    check_export_path(args.output)
    project, note = exportable(_load(args))
    note = f"; {note}" if note else ""
    t0 = time.perf_counter()
    pipe = Pipeline(project)
    files = export_pipeline(pipe, args.output, units=args.obj_units)
    tex = pipe.texture()
    mirrored = mirrored_note(pipe)
    note += f"; {mirrored}" if mirrored else ""
    print(f"wrote {', '.join(str(f) for f in files)} ({project.projection.kind} {tex.width}x{tex.height},"
          f" {tex.uv.shape[0]} vertices, {tex.faces.shape[0]} triangles; {time.perf_counter() - t0:.1f} s{note})")
    return 0


def cmd_bench(args) -> int:
    from skinviz.bench import run_bench

    run_bench(quick=args.quick, only=args.only, markdown=args.markdown)
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="skinviz",
        description="Skin wrinkles generated along direction fields on body-part meshes (after Bando 2001).",
        epilog="Examples:\n  skinviz info hand\n  skinviz fields hand -o hand-fields.png\n"
               "  skinviz fields arm --set interpolation.method=geodesic_heat -o arm.png",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--version", action="version", version=f"skinviz {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    def add(name, func, help_):
        sp = sub.add_parser(name, help=help_, description=help_)
        sp.set_defaults(func=func)
        return sp

    def target(sp):
        sp.add_argument("target", metavar="PART_OR_PROJECT", help=TARGET_HELP)
        sp.add_argument("--set", action="append", metavar="NAME=VALUE",
                        help="override a parameter, e.g. scale=1.2 or projection.resolution=1024 (repeatable;"
                             " `skinviz params` lists them)")
        sp.add_argument("--units", choices=tuple(MESH_UNITS),
                        help="length units of the mesh file (default mm; unitless takes --set mesh.unit_mm=N);"
                             " every length skinviz reports is in mm")

    sp = add("info", cmd_info, "print mesh, field and texture-space statistics")
    target(sp)
    sp.add_argument("--json", action="store_true", help="print JSON instead of a table")

    sp = add("fields", cmd_fields, "write a picture of the fields in texture space (field 1 red, field 2 green)")
    target(sp)
    sp.add_argument("-o", "--output", required=True, type=path_arg, help="output PNG")
    sp.add_argument("--resolution", type=INT_ARG, help="texels along the longer side (64 to 8192)")
    sp.add_argument("--spacing", type=number_arg(0.0, 10000.0, lo_open=True), default=10.0,
                    help="texels between drawn vectors (default 10)")

    add("params", cmd_params, "list every parameter with its default and range")

    sp = add("save", cmd_save, "write a project file for a part, preset or project with --set overrides")
    target(sp)
    sp.add_argument("-o", "--output", required=True, type=path_arg, help="project file to write (.json)")

    sp = add("generate", cmd_generate, "generate the height field and normal maps and export them with a JSON report")
    target(sp)
    sp.add_argument("-o", "--output", required=True, type=path_arg, metavar="DIR", help="output folder")
    sp.add_argument("--resolution", type=INT_ARG, help="texels along the longer side (64 to 8192)")
    sp.add_argument("--seed", type=SEED_ARG, help="random seed of the wrinkle pattern")
    sp.add_argument("--formats", default="png,exr",
                    help="height formats: png (16-bit), exr (float), tif (default png,exr)")
    sp.add_argument("--tiff", action="store_true", help="also write TIFFs")
    sp.add_argument("--save-project", action="store_true", help="also write the project used, as project.json")

    sp = add("render", cmd_render, "generate the wrinkles and render an image off-screen (no display needed)")
    target(sp)
    sp.add_argument("-o", "--output", required=True, type=path_arg, help="image to write (.png, .tif, .exr, .jpg)")
    sp.add_argument("--mode", default="wrinkles", choices=DISPLAY_MODES,
                    help="display mode of thesis sec. 5.1 (default wrinkles)")
    sp.add_argument("--lighting", choices=LIGHTING_MODELS, help="skin material (default: the project's)")
    sp.add_argument("--size", default="1024x768", help="image size WxH (default 1024x768)")
    sp.add_argument("--light", default="0,0,1", help="direction towards the light, view space (default 0,0,1)")
    sp.add_argument("--view", default="0,0", help="azimuth,elevation of the camera in degrees (default 0,0)")
    sp.add_argument("--zoom", type=float, default=1.0, help="camera zoom (default 1)")
    sp.add_argument("--perspective", action="store_true", help="perspective instead of orthographic projection")
    sp.add_argument("--only-edited", action="store_true", help="edit mode: show only the edited vectors")
    sp.add_argument("--prefilter", action="store_true",
                    help="prefiltered maps (mipmaps; the spread of normals under a pixel widens the highlight):"
                         " the same look at every texture resolution, no shimmer of fine maps")
    sp.add_argument("--resolution", type=INT_ARG, help="texels along the longer side of the texture (64 to 8192)")
    sp.add_argument("--seed", type=SEED_ARG, help="random seed of the wrinkle pattern")

    sp = add("export", cmd_export, "write the wrinkled part for other programs: .glb (glTF 2.0 binary: mesh, UVs,"
                                   " normals, tangents, PBR material with the tangent-space normal map, height"
                                   " map) or .obj (OBJ + MTL + maps)")
    target(sp)
    sp.add_argument("-o", "--output", required=True, type=path_arg, help="file to write: NAME.glb or NAME.obj")
    sp.add_argument("--obj-units", choices=("m", "mm"), default="m",
                    help="length unit of an OBJ export: m (default, what Blender and three.js assume) or mm"
                         " (the mesh's own); glTF is always in metres")
    sp.add_argument("--resolution", type=INT_ARG, help="texels along the longer side of the maps (64 to 8192)")
    sp.add_argument("--seed", type=SEED_ARG, help="random seed of the wrinkle pattern")

    from skinviz.cli.sweep import add_metrics_parser, add_sweep_parser

    add_sweep_parser(sub)
    add_metrics_parser(sub)

    from skinviz.widgets import add_app_parser  # imports Qt only when the command runs

    add_app_parser(sub)

    sp = add("bench", cmd_bench, "run the benchmarks (each beside its peers, in the same run)")
    sp.add_argument("--quick", action="store_true", help="fewer repeats (for a smoke test)")
    sp.add_argument("--only", choices=("geometry", "furrows", "render", "sweep", "surface", "metrics"),
                    help="run one group only")
    sp.add_argument("--markdown", metavar="PAGE.md",
                    help="also write the tables into this Markdown page (each group's section replaced, the rest kept;"
                         " docs/performance.md is such a page)")
    return p


def main(argv: list[str] | None = None) -> int:
    """Run one command; the exit code is 0 on success, 2 for an error the user caused (a bad file,
    option or parameter: one line on stderr, ``skinviz: error: ...``), 1 for a bug (traceback)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    with warnings.catch_warnings():
        if argv is None:  # the real command line (tests calling main(argv) keep their warning filters)
            warnings.showwarning = _show_warning
        return _run(args)


def _run(args) -> int:
    from skinviz.blas import single_blas

    try:
        with single_blas():  # the command's process: BLAS on one thread throughout (skinviz.blas)
            return int(args.func(args) or 0)
    except BrokenPipeError:  # `skinviz params | head`: the reader left; nothing to say to anyone
        return _quiet_broken_pipe()
    except (SkinvizError, OSError, MemoryError) as exc:  # OSError: the user's paths; MemoryError: their sizes
        return _user_error(exc)
    except KeyboardInterrupt:
        print("skinviz: interrupted", file=sys.stderr)
        return 130


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """skinviz's own warnings as ``skinviz: warning: <message>`` (they name their input); others as
    Python shows them."""
    stream = file if file is not None else sys.stderr
    if (category.__module__ or "").startswith("skinviz"):
        text = f"skinviz: warning: {message}\n"
    else:
        text = warnings.formatwarning(message, category, filename, lineno, line)
    try:
        stream.write(text)
    except (OSError, ValueError):
        pass


def _user_error(exc: BaseException) -> int:
    """Print ``skinviz: error: <message>`` (never an empty message) and give exit code 2."""
    from skinviz.errors import error_message

    try:
        sys.stdout.flush()
    except (OSError, ValueError):
        pass
    print(f"skinviz: error: {error_message(exc)}", file=sys.stderr)
    return 2


def _quiet_broken_pipe() -> int:
    """Exit quietly when stdout's reader has gone: point stdout at /dev/null so that the
    interpreter's final flush does not raise again, and give 141 (128 + SIGPIPE, as a C tool
    killed by the signal would)."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):
        pass
    return 141


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
