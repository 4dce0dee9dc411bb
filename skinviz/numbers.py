"""The one checker of every number that comes in: project JSON, ``--set``, sweep files, options.

A number from outside is finite, in its parameter's range and of the right kind, and an integer is
never an absurd one: JSON and ``--set`` integers longer than :data:`MAX_DIGITS` digits are kept as
a :class:`HugeInteger` (never converted, so a million digits cost nothing), which every check
refuses with the parameter's name. Integers of any size that reach :func:`check_number` are
compared exactly, never converted to float (which overflows).

This module imports nothing of skinviz but :mod:`skinviz.errors`.
"""
from __future__ import annotations

import json
import math
from typing import Any

from skinviz.errors import SkinvizError

__all__ = ["MAX_DIGITS", "HugeInteger", "NumberError", "bounded_int", "check_number", "is_number", "loads_json",
           "parse_number"]

#: Longest integer literal read as a number (2**63 has 19 digits; no parameter needs more).
MAX_DIGITS = 40


class NumberError(SkinvizError, ValueError):
    """A number that is not finite, out of range, of the wrong kind or absurdly long."""


class HugeInteger:
    """An integer literal of more than :data:`MAX_DIGITS` digits, kept unconverted."""

    __slots__ = ("digits", "negative")

    def __init__(self, text: str) -> None:
        text = text.strip().replace("_", "")
        self.negative = text.startswith("-")
        self.digits = len(text.lstrip("+-"))

    def __repr__(self) -> str:
        return f"{'-' if self.negative else ''}<an integer of {self.digits} digits>"

    __str__ = __repr__


def bounded_int(text: str) -> int | HugeInteger:
    """``int(text)``, or a :class:`HugeInteger` when ``text`` has more than :data:`MAX_DIGITS` digits
    (the ``parse_int`` of :func:`json.loads`)."""
    digits = len(text.strip().lstrip("+-").replace("_", ""))
    return HugeInteger(text) if digits > MAX_DIGITS else int(text)


def loads_json(text: str | bytes) -> Any:
    """:func:`json.loads` whose integers go through :func:`bounded_int`."""
    return json.loads(text, parse_int=bounded_int)


def is_number(value: Any) -> bool:
    """Whether ``value`` is a number as JSON, TOML or an option gives it (an int, float or
    :class:`HugeInteger`; never a bool)."""
    return isinstance(value, (int, float, HugeInteger)) and not isinstance(value, bool)


def _fmt(x: float) -> str:
    return f"{x:g}" if isinstance(x, float) else str(x)


def check_number(value: Any, name: str, lo: float | None = None, hi: float | None = None, *,
                 integer: bool = False, lo_open: bool = False,
                 error: type[SkinvizError] = NumberError) -> int | float:
    """``value`` after checking it; ``error`` naming ``name`` if it is not a finite number in range.

    Parameters
    ----------
    value : int, float or HugeInteger
        Ints of any size are compared exactly, never converted to float.
    name : str
        How the message names the value (``"--spacing"``, ``"FurrowParams.seed"``).
    lo, hi : float, optional
        The inclusive range (``lo`` exclusive with ``lo_open``).
    integer : bool
        Require an integral value.
    error : type of SkinvizError
        The exception class raised.
    """
    kind = "an integer" if integer else "a number"
    rng = _range_words(lo, hi, lo_open)
    if isinstance(value, HugeInteger):
        raise error(f"{name} = {value!r} is out of range{rng}")
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise error(f"{name} = {_short(value)} is not {kind}; expected {kind}{rng}")
    if integer and isinstance(value, float) and math.isfinite(value) and not value.is_integer():
        raise error(f"{name} = {value!r} is not an integer; expected an integer{rng}")
    if isinstance(value, float) and not math.isfinite(value):
        raise error(f"{name} = {value!r} is out of range{rng or ' (expected a finite number)'}")
    below = lo is not None and (value <= lo if lo_open else value < lo)
    if below or (hi is not None and value > hi):
        shown = repr(value) if not isinstance(value, int) or abs(value) < 10**MAX_DIGITS else \
            f"{'-' if value < 0 else ''}<an integer of about {int(abs(value).bit_length() * 0.30103) + 1} digits>"
        raise error(f"{name} = {shown} is out of range{rng}")
    return value


def _short(value: Any, limit: int = 60) -> str:
    try:
        text = repr(value)
    except (RecursionError, ValueError):
        text = f"a {type(value).__name__}"
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _range_words(lo: float | None, hi: float | None, lo_open: bool) -> str:
    if lo is None and hi is None:
        return ""
    if hi is None:
        return f" (expected {'>' if lo_open else '>='} {_fmt(lo)})"
    if lo is None:
        return f" (expected <= {_fmt(hi)})"
    return f" {'(' if lo_open else '['}{lo}, {hi}]"


def parse_number(text: str, name: str, lo: float | None = None, hi: float | None = None, *,
                 integer: bool = False, lo_open: bool = False) -> int | float:
    """The number in the option text ``text``, checked by :func:`check_number`.

    Integers longer than :data:`MAX_DIGITS` digits are refused before any conversion; ``nan`` and
    ``inf`` are refused as not finite.
    """
    t = text.strip()
    if len(t.lstrip("+-").replace("_", "")) > MAX_DIGITS and t.lstrip("+-").replace("_", "").isdigit():
        return check_number(HugeInteger(t), name, lo, hi, integer=integer, lo_open=lo_open)
    try:
        value: int | float = int(t) if integer else float(t)
    except ValueError:
        try:
            value = float(t)
        except ValueError:
            kind = "an integer" if integer else "a number"
            raise NumberError(f"{name} = {_short(text)} is not {kind}") from None
    value = check_number(value, name, lo, hi, integer=integer, lo_open=lo_open)
    return int(value) if integer else value
