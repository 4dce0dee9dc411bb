"""Flags of a sweep report: points whose metrics are degenerate, by a small table of rules
(:data:`FLAG_RULES`) over the results table's metric columns.

A rule is a threshold on one metric (``coverage > 0.8``: the furrows merge), a metric that is
missing where it should be measured, or a monotonic trend along a scale parameter that the
measurement breaks (the spacing between furrows must grow with ``furrows.scale`` and
``furrows.spacing_mm``). The report shows the flags as badges in the ranking and the points'
sections, as markers in the plots, and explains each one.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from skinviz.sweep.results import _varying

__all__ = ["FlagRule", "FLAG_RULES", "SCALE_AXES", "point_flags"]

#: Parameters that scale the pattern: the spacing between furrows grows with each of them.
SCALE_AXES = ("furrows.scale", "furrows.spacing_mm")
#: Relative drop of the spacing, from one scale value to the next larger one, that counts as a decrease.
MONOTONIC_TOLERANCE = 0.01


@dataclasses.dataclass(frozen=True, kw_only=True)
class FlagRule:
    """One way a point's metrics can be degenerate.

    Attributes
    ----------
    name : str
        The flag's short name (the badge).
    kind : str
        ``above`` (``metric > threshold``), ``below`` (``metric < threshold``), ``missing``
        (``metric`` is NaN while the point has furrows) or ``decreasing`` (``metric`` drops by more
        than :data:`MONOTONIC_TOLERANCE` from one value of a :data:`SCALE_AXES` axis to the next
        larger one, every other swept parameter equal).
    metrics : tuple of str
        The metric columns it reads (the first present one for ``above``, ``below``, ``missing``;
        each present one for ``decreasing``).
    threshold : float
        For ``above`` and ``below``.
    marker : str
        The matplotlib marker the plots draw over a flagged point.
    meaning : str
        What the flag says, in the report.
    """

    name: str
    kind: str
    metrics: tuple[str, ...]
    threshold: float = math.nan
    marker: str
    marker_name: str
    meaning: str


FLAG_RULES: tuple[FlagRule, ...] = (
    FlagRule(name="saturated", kind="above", metrics=("coverage",), threshold=0.8, marker="X",
             marker_name="red cross",
             meaning="furrows cover more than 80 % of the surface's texels: they merge into one another, so the "
                     "spacing, width, junction and cell metrics no longer describe separate furrows"),
    FlagRule(name="no-furrows", kind="below", metrics=("coverage",), threshold=0.002, marker="s",
             marker_name="red square",
             meaning="furrows cover less than 0.2 % of the surface's texels: too few for the other metrics to "
                     "mean anything"),
    FlagRule(name="no-spacing", kind="missing", metrics=("spacing_px", "spacing_mm"), marker="P",
             marker_name="red plus",
             meaning="no spacing was measured (NaN) although the point has furrows: no two neighbouring "
                     "furrows were found"),
    FlagRule(name="spacing-not-monotonic", kind="decreasing", metrics=("spacing_px", "spacing_mm"), marker="v",
             marker_name="red triangle down",
             meaning="the spacing is smaller than at the next smaller value of a scale parameter ("
                     + ", ".join(SCALE_AXES) + ") with every other swept parameter equal (seed included), "
                     "though it grows with scale: the spacing measurement failed at one of the two points"),
)


def _values(df, name: str) -> np.ndarray:
    return df[name].astype(float).to_numpy() if name in df.columns else np.full(len(df), np.nan)


def _decreasing(done, swept: list[str], metric: str) -> np.ndarray:
    """Rows of ``done`` whose ``metric`` is below the value at the next smaller scale value."""
    out = np.zeros(len(done), dtype=bool)
    if metric not in done.columns:
        return out
    axes = _varying(done, swept)
    pos = {idx: k for k, idx in enumerate(done.index)}
    for axis in (a for a in axes if a in SCALE_AXES and done[a].dtype.kind in "fiu"):
        others = [a for a in axes if a != axis]
        groups = done.groupby([done[a].astype(str) for a in others], sort=False) if others else [((), done)]
        for _, sel in groups:
            sel = sel.sort_values(axis)
            x = sel[axis].astype(float).to_numpy()
            y = sel[metric].astype(float).to_numpy()
            for k in range(1, len(sel)):
                if x[k] > x[k - 1] and np.isfinite(y[k]) and np.isfinite(y[k - 1]) \
                        and y[k] < y[k - 1] * (1 - MONOTONIC_TOLERANCE):
                    out[pos[sel.index[k]]] = True
    return out


def rule_mask(rule: FlagRule, done, swept: list[str]) -> np.ndarray:
    """``(len(done),) bool``: the points of ``done`` (finished points) that ``rule`` flags."""
    n = len(done)
    present = [m for m in rule.metrics if m in done.columns]
    if not present or not n:
        return np.zeros(n, dtype=bool)
    if rule.kind == "decreasing":
        return np.logical_or.reduce([_decreasing(done, swept, m) for m in present])
    y = _values(done, present[0])
    if rule.kind == "above":
        return np.isfinite(y) & (y > rule.threshold)
    if rule.kind == "below":
        return np.isfinite(y) & (y < rule.threshold)
    if rule.kind == "missing":
        cov = _values(done, "coverage")
        return ~np.isfinite(y) & np.isfinite(cov) & (cov > 0)
    raise ValueError(f"flag rule {rule.name}: unknown kind {rule.kind!r} (above, below, missing, decreasing)")


def point_flags(done, swept: list[str], rules: tuple[FlagRule, ...] = FLAG_RULES) -> dict[Any, list[FlagRule]]:
    """The flags of each finished point: table index -> the rules that flag it (points with none
    are left out)."""
    flags: dict[Any, list[FlagRule]] = {}
    for rule in rules:
        for idx, on in zip(done.index, rule_mask(rule, done, swept)):
            if on:
                flags.setdefault(idx, []).append(rule)
    return flags


def constant_metrics(done, metrics: list[str]) -> dict[str, float]:
    """The metrics of ``metrics`` with one value (within 1e-12 relative) at every finished point
    that has one: name -> that value."""
    out = {}
    for m in metrics:
        y = done[m].astype(float).to_numpy()
        y = y[np.isfinite(y)]
        if y.size and float(y.max() - y.min()) <= 1e-12 * max(1.0, float(np.abs(y).max())):
            out[m] = float(y[0])
    return out
