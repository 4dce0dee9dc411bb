"""The Qt desktop layer, installed as ``skinviz.widgets``. It imports skinviz, never the reverse.

Importing this package imports neither Qt nor VTK: :func:`add_app_parser` registers
``skinviz app`` on the command line, and :func:`cmd_app` imports the Qt modules only when the
command runs. The modules: ``app`` (the main window), ``panel`` (the control panel of thesis
sec. 5.1), ``view`` (the 3D view), ``interaction`` (mouse: rotate, light, pick, drag) and ``worker``
(background generation).
"""
from __future__ import annotations

import argparse
from typing import Any

__all__ = ["add_app_parser", "cmd_app"]


def add_app_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``app`` subcommand to ``subparsers`` (``argparse`` sub-parsers action)."""
    help_ = "open the desktop application: edit vectors, generate and inspect (thesis sec. 5.1)"
    sp = subparsers.add_parser("app", help=help_, description=help_)
    sp.add_argument("target", nargs="?", default="hand", metavar="PART_OR_PROJECT",
                    help="a bundled part or preset (default hand), a project file (.json) or a mesh file")
    sp.add_argument("--autosave-dir", default=None,
                    help="folder of the recovery files (default $SKINVIZ_AUTOSAVE_DIR or ~/.cache/skinviz)")
    sp.add_argument("--size", default=None, help="window size WxH (default: the last run's, else 1280x720)")
    sp.add_argument("--screenshot", default=None,
                    help="write a screenshot of the window once the wrinkles are shown, then quit")
    sp.set_defaults(func=cmd_app)
    return sp


def cmd_app(args: argparse.Namespace) -> int:
    """Run ``skinviz app`` (imports Qt now)."""
    from skinviz.blas import single_blas
    from skinviz.widgets.app import cmd_app as run

    with single_blas():  # the application's process: BLAS on one thread while it runs (skinviz.blas)
        return run(args)
