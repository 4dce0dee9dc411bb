"""The ``skinviz sweep`` and ``skinviz metrics`` subcommands (registered by :mod:`skinviz.cli`).

Standalone: ``python -m skinviz.cli.sweep sweep FILE -o DIR`` / ``... metrics IMAGE|PART``.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from skinviz.cli.options import INT_ARG, SEED_ARG, number_arg, path_arg, threshold_arg


def add_sweep_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``sweep SWEEP_FILE -o DIR`` to an argparse subparsers object."""
    help_ = "run a parameter sweep (TOML file) on local worker processes or a Dask cluster"
    sp = subparsers.add_parser("sweep", help=help_, description=help_ + "; see skinviz.sweep for the file format")
    sp.add_argument("sweep_file", type=path_arg, metavar="SWEEP_FILE", help="the sweep file (.toml)")
    sp.add_argument("-o", "--output", required=True, type=path_arg, metavar="DIR",
                    help="results folder (a re-run into it skips finished points)")
    sp.add_argument("--workers", type=INT_ARG, help="local worker processes (default: the number of CPUs)")
    sp.add_argument("--scheduler", metavar="ADDRESS", help="run on this dask.distributed scheduler instead")
    sp.add_argument("--no-progress", action="store_true", help="no progress bar")
    again = sp.add_mutually_exclusive_group()
    again.add_argument("--no-retry-failed", action="store_true",
                       help="do not re-run points that failed before (they still count as failed)")
    again.add_argument("--rerun-failed", action="store_true", help="run only the points that failed before")
    sp.add_argument("--only", action="append", metavar="FILTER",
                    help="run only the points with these values, e.g. --only scale=1.5 or"
                         " --only furrows.scale=1.5,seed=2 (repeatable: any of them)")
    sp.add_argument("--timeout", type=number_arg(), metavar="SECONDS",
                    help="a point that takes longer fails ('timeout after N s') and the run goes on")
    sp.add_argument("--max-points", type=INT_ARG, metavar="N", default=None,
                    help="run sweeps of up to N points (default 10000; larger ones are refused before any work)")
    sp.add_argument("--list", action="store_true", help="print the points (and invalid ones) and exit")
    sp.add_argument("--report-only", action="store_true",
                    help="only rewrite the reports from the points in DIR: results.csv/.parquet, columns.json,"
                         " the contact sheets, the plots and report.html")
    sp.set_defaults(func=cmd_sweep)
    return sp


def add_metrics_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``metrics HEIGHT_IMAGE|TARGET`` to an argparse subparsers object."""
    help_ = ("pattern metrics (coverage, orientation, spacing, junctions, cells) and the thesis's three claims, "
             "of a height image or of a part / project generated now")
    sp = subparsers.add_parser("metrics", help=help_, description=help_ + (
        ". For a part, preset, project or mesh the pattern is generated and measured with the rasterizer's "
        "per-field data (exact per-field junction counts); an image gets skeleton-based counts."))
    sp.add_argument("target", metavar="HEIGHT_IMAGE|TARGET",
                    help="height field image (1 = skin, furrows darker), or a part / preset name, project "
                         "file (.json) or mesh file to generate")
    sp.add_argument("--threshold", type=threshold_arg, default=0.999,
                    help="furrow texels are below this height in (0, 1], or 'otsu' (default 0.999)")
    sp.add_argument("--texel-size-mm", type=number_arg(0.0, 1e6, lo_open=True),
                    help="mm per texel: adds densities per mm^2 and mm spacings (a generated target in "
                         "units=mm has its own)")
    sp.add_argument("--resolution", type=INT_ARG, help="generated target: texels along the longer side")
    sp.add_argument("--seed", type=SEED_ARG, help="generated target: random seed of the wrinkle pattern")
    sp.add_argument("--set", action="append", metavar="NAME=VALUE",
                    help="generated target: set a parameter (repeatable), e.g. --set scale=2")
    sp.add_argument("--claims", action="store_true", help="print only the thesis's claims")
    sp.add_argument("--json", action="store_true", help="print JSON (the metrics and, under 'claims', the claims)")
    sp.set_defaults(func=cmd_metrics)
    return sp


#: Exit code of a sweep that ran but in which some point failed (2 is a bad input, 1 a bug).
EXIT_POINTS_FAILED = 3


def _resume_command(args) -> str:
    """The command line that resumes this run."""
    import shlex

    words = ["skinviz", "sweep", str(args.sweep_file), "-o", str(args.output)]
    for flag, value in (("--workers", args.workers), ("--scheduler", args.scheduler), ("--timeout", args.timeout),
                        ("--max-points", args.max_points)):
        if value is not None:
            words += [flag, f"{value:g}" if isinstance(value, float) else str(value)]
    for f in args.only or []:
        words += ["--only", f]
    words += [flag for flag, on in (("--rerun-failed", args.rerun_failed),
                                    ("--no-retry-failed", args.no_retry_failed)) if on]
    return shlex.join(words)


def cmd_sweep(args) -> int:
    """Exit codes: 0 every selected point is done; 3 some point failed (now, or before and not
    retried); 2 a bad sweep file, option, output folder or scheduler (nothing was run); 130 / 143
    stopped by SIGINT / SIGTERM (finished points are kept; the same command resumes)."""
    import signal

    from skinviz.sweep import (
        MAX_POINTS,
        SweepError,
        SweepInterrupted,
        expand_points,
        load_sweep,
        run_sweep,
        write_reports,
    )

    max_points = MAX_POINTS if args.max_points is None else args.max_points
    try:
        sweep = load_sweep(args.sweep_file)
        if args.list:
            pts = expand_points(sweep, max_points=max_points, strict=False)
            for p in pts:
                print(f"{p.name}  {json.dumps(p.values)}" + (f"  INVALID: {p.error}" if p.error else ""))
            return 2 if any(p.error for p in pts) else 0
        if args.report_only:
            if not args.output.is_dir():
                raise SweepError(f"-o {args.output}: no such sweep folder; --report-only rewrites the reports of"
                                 " a sweep that ran into it (run the sweep first)")
            files = write_reports(args.output, None, sweep)
            for _k, v in files.items():
                print(f"wrote {v}")
            return 0
        rep = run_sweep(sweep, args.output, workers=args.workers, scheduler=args.scheduler,
                        progress=not args.no_progress, retry_failed=not args.no_retry_failed,
                        rerun_failed=args.rerun_failed, only=args.only or (), max_points=max_points,
                        timeout=args.timeout)
    except SweepError as exc:
        print(f"skinviz: error: {exc}", file=sys.stderr)
        return 2
    except SweepInterrupted as exc:
        print(f"skinviz: {exc}; resume with: {_resume_command(args)}", file=sys.stderr)
        return 128 + int(exc.signum) if exc.signum in (signal.SIGINT, signal.SIGTERM) else 1
    parts = [f"{rep.done} done now", f"{rep.skipped} done before", f"{rep.failed} failed"]
    if rep.not_retried:
        parts.append(f"{rep.not_retried} failed before and not retried")
    if rep.pending:
        parts.append(f"{rep.pending} not run (never failed)" if args.rerun_failed else f"{rep.pending} not run")
    chosen = f"{rep.selected} of {rep.points} points" if rep.selected != rep.points else f"{rep.points} points"
    print(f"{chosen}: {', '.join(parts)} ({rep.elapsed_s:.1f} s) -> {rep.out_dir}")
    for name, error in list(rep.errors.items())[:3]:
        print(f"failed: {name}: {error.splitlines()[0] if error else '?'}", file=sys.stderr)
    if len(rep.errors) > 3:
        print(f"... and {len(rep.errors) - 3} more; see {rep.out_dir / 'failed'}", file=sys.stderr)
    if rep.report_error:
        print(f"skinviz: warning: {rep.report_error}", file=sys.stderr)
    if "csv" in rep.files:
        print(f"table: {rep.files['csv']}")
    return EXIT_POINTS_FAILED if rep.failed or rep.not_retried else 0


#: Suffixes read as height images by ``skinviz metrics`` (anything else is a part or project).
IMAGE_SUFFIXES = (".png", ".exr", ".tif", ".tiff", ".jpg", ".jpeg", ".hdr", ".bmp", ".pgm", ".pfm")


def _is_image(target: str) -> bool:
    p = Path(target)
    return p.suffix.lower() in IMAGE_SUFFIXES


def generated_metrics(project, **kwargs):
    """Generate ``project``'s noise-free pattern and measure it with the rasterizer's per-field data.

    Returns ``(metrics, stats)``: :func:`skinviz.analysis.metrics.measure_furrows`'s dict and the
    rasterizer's statistics. Keyword arguments go to :func:`~skinviz.analysis.metrics.pattern_metrics`.
    """
    from skinviz.analysis.metrics import measure_furrows, segment_capacity
    from skinviz.pipeline import Pipeline

    pipe = Pipeline(project, reuse_buffers=False)
    tex = pipe.texture()
    res = pipe.maps(keep_fields=True, record_segments=segment_capacity(tex.width, tex.height)).furrows
    if kwargs.get("texel_size_mm") is None:  # the mesh is in mm (its units converted on loading)
        kwargs["texel_size_mm"] = tex.texel_size
    return measure_furrows(tex, res, prepared=pipe.prepared(), **kwargs), res.stats


def cmd_metrics(args) -> int:
    from skinviz.analysis.metrics import format_claims, pattern_metrics, read_height_image, thesis_claims

    thr: float | str = args.threshold
    header: list[str] = []
    if _is_image(args.target):
        if args.resolution is not None or args.seed is not None or args.set:
            print("skinviz: error: --resolution, --seed and --set apply to a generated target, not to an image",
                  file=sys.stderr)
            return 2
        try:
            h = read_height_image(args.target)
        except OSError as exc:
            print(f"skinviz: error: {exc}", file=sys.stderr)
            return 2
        res = pattern_metrics(h, threshold=thr, texel_size_mm=args.texel_size_mm)
    else:
        import dataclasses

        from skinviz.geometry.mesh import MeshError
        from skinviz.params import ParameterError
        from skinviz.project import ProjectError, open_target
        from skinviz.settings import apply_settings

        try:
            project = open_target(args.target)
            if args.resolution is not None:
                projection = project.projection.replace(resolution=args.resolution)
                project = dataclasses.replace(project, projection=projection)
            if args.seed is not None:
                project = dataclasses.replace(project, furrows=project.furrows.replace(seed=args.seed))
            project = apply_settings(project, args.set or [])
            res, stats = generated_metrics(project, threshold=thr, texel_size_mm=args.texel_size_mm)
        except (MeshError, ProjectError, ParameterError) as exc:
            print(f"skinviz: error: {exc}", file=sys.stderr)
            return 2
        header.append(f"# {args.target}: {stats['furrows']} furrows, {stats['segments']} segments")
    claims = thesis_claims(res)
    if args.json:
        doc = {"claims": claims} if args.claims else \
            {**{k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in res.items()}, "claims": claims}
        print(json.dumps(doc, indent=2))
        return 0
    for line in header:
        print(line)
    if not args.claims:
        for k, v in res.items():
            print(f"{k:30s} {v:.6g}" if isinstance(v, float) else f"{k:30s} {v}")
        print()
    print("thesis claims (Bando 2001, sec. 2 / 6):")
    print(format_claims(claims))
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="skinviz")
    sub = p.add_subparsers(dest="command", required=True)
    add_sweep_parser(sub)
    add_metrics_parser(sub)
    args = p.parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
