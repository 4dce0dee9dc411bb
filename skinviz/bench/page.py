"""The performance page that ``skinviz bench --markdown PAGE`` keeps up to date.

The page is ordinary Markdown. Each benchmark group owns one section between two comment markers,
``<!-- bench:GROUP -->`` and ``<!-- /bench:GROUP -->``, and the machine the figures came from owns
``<!-- bench:machine -->``. A run replaces the sections of the groups it ran and the machine
section, and keeps every other line of the page (the prose that explains the tables), so the
figures are regenerated, never edited by hand. A group new to the page is appended at its end; a
page that does not exist yet is started with a title and the command that reproduces it.
"""
from __future__ import annotations

import os
import platform
import re
from pathlib import Path

from skinviz.errors import SkinvizError

__all__ = ["BenchPageError", "check_page_path", "machine_section", "write_page"]


class BenchPageError(SkinvizError, ValueError):
    """The Markdown page given to ``skinviz bench --markdown`` cannot be written."""


def _markers(key: str) -> tuple[str, str]:
    return f"<!-- bench:{key} -->", f"<!-- /bench:{key} -->"


def check_page_path(path: str | os.PathLike[str]) -> Path:
    """Refuse a page path that could not be written, before any benchmark runs."""
    p = Path(path)
    if p.suffix.lower() != ".md":
        raise BenchPageError(f"--markdown {path}: give a Markdown file name ending in .md")
    if p.is_dir():
        raise BenchPageError(f"--markdown {path}: is a folder, not a file: give a file name")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise BenchPageError(f"--markdown {path}: the folder {parent} does not exist: create it first")
    if not os.access(parent, os.W_OK):
        raise BenchPageError(f"--markdown {path}: the folder {parent} is not writable")
    return p


def machine_section() -> str:
    """What the figures were measured on: processor, cores, memory, Python and the libraries."""
    import numpy as np

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        import psutil

        mem = f"{psutil.virtual_memory().total / 2**30:.0f} GiB"
    except Exception:  # pragma: no cover - psutil is a dependency; the page still gets written
        mem = "unknown"
    libs = [f"Python {platform.python_version()}", f"NumPy {np.__version__}"]
    try:
        import vtkmodules

        libs.append(f"VTK {vtkmodules.__version__}")
    except ImportError:  # pragma: no cover - rendering extra not installed
        pass
    return (f"Measured on: {cpu}, {os.cpu_count()} logical cores, {mem} of memory, no GPU (VTK through "
            f"Mesa); {', '.join(libs)}.")


def _replace(text: str, key: str, body: str) -> str:
    start, end = _markers(key)
    block = f"{start}\n{body.strip()}\n{end}"
    pat = re.compile(re.escape(start) + r".*?" + re.escape(end), re.S)
    if pat.search(text):
        return pat.sub(lambda _m: block, text, count=1)
    return text.rstrip("\n") + "\n\n" + block + "\n"


def write_page(path: str | os.PathLike[str], sections: dict[str, str], *, quick: bool = False) -> Path:
    """Write each group's table into its section of the page at ``path`` (atomically).

    Parameters
    ----------
    path : path of the Markdown page; created when missing.
    sections : group name -> its Markdown (a heading and a table, :func:`skinviz.bench.format_table`).
    quick : the run used ``--quick`` (fewer repeats); the machine section says so.
    """
    from skinviz.project import atomic_write_bytes

    p = check_page_path(path)
    if p.exists():
        text = p.read_text(encoding="utf-8")
    else:
        text = ("# Performance\n\nRegenerate the tables with `skinviz bench --markdown "
                f"{p.name}` (or one group: `--only GROUP`).\n")
    machine = machine_section() + (" A quick run (`--quick`: fewer repeats)." if quick else "")
    text = _replace(text, "machine", machine)
    for key, body in sections.items():
        if body.strip():
            text = _replace(text, key, body)
    atomic_write_bytes(p, text.encode("utf-8"))
    return p
