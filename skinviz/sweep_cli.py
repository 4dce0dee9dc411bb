"""The ``skinviz sweep`` and ``skinviz metrics`` subcommands (registered by :mod:`skinviz.cli`).

Standalone: ``python -m skinviz.sweep_cli sweep FILE -o DIR`` / ``... metrics IMAGE``.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path


def add_sweep_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``sweep SWEEP_FILE -o DIR`` to an argparse subparsers object."""
    help_ = "run a parameter sweep (TOML file) on local worker processes or a Dask cluster"
    sp = subparsers.add_parser("sweep", help=help_, description=help_ + "; see skinviz.sweep for the file format")
    sp.add_argument("sweep_file", type=Path, metavar="SWEEP_FILE", help="the sweep file (.toml)")
    sp.add_argument("-o", "--output", required=True, type=Path, metavar="DIR",
                    help="results folder (a re-run into it skips finished points)")
    sp.add_argument("--workers", type=int, help="local worker processes (default: the number of CPUs)")
    sp.add_argument("--scheduler", metavar="ADDRESS", help="run on this dask.distributed scheduler instead")
    sp.add_argument("--no-progress", action="store_true", help="no progress bar")
    sp.add_argument("--no-retry-failed", action="store_true", help="do not re-run points that failed before")
    sp.add_argument("--list", action="store_true", help="print the points (and invalid ones) and exit")
    sp.add_argument("--report-only", action="store_true",
                    help="only rewrite the table, contact sheet and plots from the finished points")
    sp.set_defaults(func=cmd_sweep)
    return sp


def add_metrics_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``metrics HEIGHT_IMAGE`` to an argparse subparsers object."""
    help_ = "pattern metrics of a height image (coverage, orientation, spacing, junctions, cells)"
    sp = subparsers.add_parser("metrics", help=help_, description=help_)
    sp.add_argument("image", type=Path, metavar="HEIGHT_IMAGE", help="height field image (1 = skin, furrows darker)")
    sp.add_argument("--threshold", default="0.999", help="furrow texels are below this (or 'otsu'; default 0.999)")
    sp.add_argument("--texel-size-mm", type=float, help="mm per texel: adds densities per mm^2 and mm spacings")
    sp.add_argument("--json", action="store_true", help="print JSON")
    sp.set_defaults(func=cmd_metrics)
    return sp


def cmd_sweep(args) -> int:
    from .sweep import SweepError, expand_points, load_sweep, run_sweep, write_reports

    try:
        sweep = load_sweep(args.sweep_file)
        if args.list:
            for p in expand_points(sweep):
                print(f"{p.name}  {json.dumps(p.values)}" + (f"  INVALID: {p.error}" if p.error else ""))
            return 0
        if args.report_only:
            files = write_reports(args.output, None, sweep)
            for k, v in files.items():
                print(f"wrote {v}")
            return 0
        rep = run_sweep(sweep, args.output, workers=args.workers, scheduler=args.scheduler,
                        progress=not args.no_progress, retry_failed=not args.no_retry_failed)
    except SweepError as exc:
        print(f"skinviz: error: {exc}", file=sys.stderr)
        return 2
    print(f"{rep.points} points: {rep.done} done now, {rep.skipped} already done/skipped, {rep.failed} failed"
          f" ({rep.elapsed_s:.1f} s) -> {rep.out_dir}")
    if "csv" in rep.files:
        print(f"table: {rep.files['csv']}")
    return 1 if rep.failed else 0


def cmd_metrics(args) -> int:
    from .metrics import pattern_metrics, read_height_image

    try:
        h = read_height_image(args.image)
    except OSError as exc:
        print(f"skinviz: error: {exc}", file=sys.stderr)
        return 2
    thr: float | str = args.threshold
    try:
        thr = float(thr)
    except ValueError:
        pass
    res = pattern_metrics(h, threshold=thr, texel_size_mm=args.texel_size_mm)
    if args.json:
        print(json.dumps({k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in res.items()}, indent=2))
    else:
        for k, v in res.items():
            print(f"{k:30s} {v:.6g}" if isinstance(v, float) else f"{k:30s} {v}")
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
