"""argparse types of the command line's options: paths and numbers checked as they are parsed.

A bad value ends the command with argparse's one error line (``skinviz CMD: error: argument
--spacing: ...``) and exit code 2, before any work.
"""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import Callable

from skinviz.errors import SkinvizError
from skinviz.numbers import parse_number

__all__ = ["INT_ARG", "SEED_ARG", "number_arg", "path_arg", "threshold_arg"]


def path_arg(text: str) -> Path:
    """A path option: not empty (``""`` would be the current folder), no NUL byte."""
    if not text.strip():
        raise argparse.ArgumentTypeError("the path is empty; give a file or folder name")
    if "\0" in text:
        raise argparse.ArgumentTypeError(f"{text!r}: a path cannot contain a NUL byte")
    return Path(text)


def number_arg(lo: float | None = None, hi: float | None = None, *, integer: bool = False,
               lo_open: bool = False) -> Callable[[str], int | float]:
    """An argparse type: a finite number (an integer if asked) in ``[lo, hi]`` (``lo`` excluded with
    ``lo_open``); huge integers are refused before conversion (:func:`skinviz.numbers.parse_number`)."""
    def parse(text: str) -> int | float:
        try:
            return parse_number(text, "value", lo, hi, integer=integer, lo_open=lo_open)
        except SkinvizError as exc:
            if " is not a" in str(exc) and not _numeric(text):
                raise ValueError(text) from None  # argparse: "invalid int value: 'big'"
            raise argparse.ArgumentTypeError(str(exc).replace("value = ", "", 1)) from None
    parse.__name__ = "int" if integer else "float"
    return parse


def _numeric(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def threshold_arg(text: str) -> float | str:
    """``otsu`` or a height in (0, 1]: furrow texels are below it."""
    if text.strip().lower() == "otsu":
        return "otsu"
    try:
        return parse_number(text, "value", 0.0, 1.0, lo_open=True)
    except SkinvizError as exc:
        raise argparse.ArgumentTypeError(f"{str(exc).replace('value = ', '', 1)}; give a height in (0, 1] or"
                                         " 'otsu'") from None


#: An integer option (its range is the parameter's, checked by the parameter).
INT_ARG = number_arg(integer=True)
#: A random seed.
SEED_ARG = number_arg(0, 2**63 - 1, integer=True)
