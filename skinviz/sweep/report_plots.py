"""The metric plots of a sweep report: each plotted metric against one swept parameter, the
other parameters as lines, written as ``plots/<parameter>.png`` (matplotlib, off-screen)."""
from __future__ import annotations

import dataclasses
import math
import textwrap
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from skinviz.sweep.points import _NAME_OK, _fmt
from skinviz.sweep.report_flags import FLAG_RULES, FlagRule, constant_metrics
from skinviz.sweep.report_sheets import _figure, _save_fig
from skinviz.sweep.results import (
    PLOT_LINES,
    _is_seed,
    _label,
    _metric_columns,
    _sorted_values,
    _varying,
    is_categorical,
)

#: Markers of the lines, one per line in a panel (so lines on top of each other stay apart).
LINE_MARKERS = ("o", "s", "D", "^", "v", "<", ">", "p", "h", "*")
#: Lines whose means agree within this fraction of the panel's value range (or 1e-9 of the values)
#: at every common position are drawn side by side, and named in a note.
COINCIDE_TOLERANCE = 1e-3


@dataclasses.dataclass
class AxisPlot:
    """A figure of the metrics against one swept parameter and what it leaves out or merges.

    Attributes
    ----------
    figure : matplotlib.figure.Figure
    axis : str
    metrics : list of str
        The metrics drawn (one panel each).
    constant : dict of str to float
        The metrics constant over every point: a note instead of a panel.
    coincide : dict of str to list of list of str
        Per metric, the groups of lines (legend labels) that lie on top of each other.
    notes : list of str
        The notes, as under the figure.
    """

    figure: Any
    axis: str
    metrics: list[str]
    constant: dict[str, float]
    coincide: dict[str, list[list[str]]]
    notes: list[str]


def _coinciding(series: list[tuple[str, list[float], list[float]]], span: float) -> list[list[int]]:
    """Groups (indices into ``series``, two or more) of lines with the same positions and means
    within :data:`COINCIDE_TOLERANCE` of ``span``."""
    groups: list[list[int]] = []
    seen: set[int] = set()
    for i, (_, xi, yi) in enumerate(series):
        if i in seen:
            continue
        g = [i]
        for j in range(i + 1, len(series)):
            _, xj, yj = series[j]
            if j in seen or xi != xj:
                continue
            a, b = np.asarray(yi), np.asarray(yj)
            tol = max(COINCIDE_TOLERANCE * span, 1e-9 * float(np.abs(a).max(initial=0.0)))
            if np.all(np.abs(a - b) <= tol):
                g.append(j)
        if len(g) > 1:
            seen.update(g)
            groups.append(g)
    return groups


def axis_plot(df, axis: str, swept: list[str], info: dict[str, dict[str, Any]],
              metrics: Iterable[str] | None = None, flags: dict[Any, list[FlagRule]] | None = None) -> AxisPlot:
    """The metrics against one swept parameter, as an :class:`AxisPlot` (one panel per metric).

    The other swept parameters are separate lines (named in the legend, each with its own marker;
    at most :data:`PLOT_LINES`, the title says how many were left out), seeds are not lines but
    the spread: each marker is the mean over the seeds with an error bar of one standard
    deviation (and the count in the legend). A categorical parameter (:func:`is_categorical`) is
    drawn at evenly spaced positions with its values as tick labels. Lines that lie on top of
    each other (:data:`COINCIDE_TOLERANCE`) are drawn side by side and named in a note; a metric
    constant over every point gets a note instead of a panel. ``flags`` (from
    :func:`~skinviz.sweep.report_flags.point_flags`) marks the positions with a flagged point with
    the flag's marker.
    """
    done = df[df["status"] == "done"] if "status" in df else df
    metrics = _metric_columns(done, metrics)
    constant = constant_metrics(done, metrics)
    metrics = [m for m in metrics if m not in constant]
    flags = flags or {}
    others = [a for a in _varying(done, swept) if a != axis]
    lines_by = [a for a in others if not _is_seed(a)]
    seeds = [a for a in others if _is_seed(a)]
    cat = is_categorical(done, axis)
    xs = _sorted_values(done[axis])
    pos = {str(v): k for k, v in enumerate(xs)}
    xnum = [] if cat else [float(v) for v in xs]
    xspan = (max(xnum) - min(xnum)) if len(xnum) > 1 else 1.0
    groups = list(done.groupby([done[a].astype(str) for a in lines_by], sort=True)) if lines_by else [((), done)]
    shown = groups[:PLOT_LINES]
    cols = min(4, max(1, len(metrics)))
    nrows = max(1, int(math.ceil(len(metrics) / cols)))
    fig = _figure(cols * 3.6 + 0.4, nrows * 3.0 + 1.6)
    coincide: dict[str, list[list[str]]] = {}
    used_flags: dict[str, FlagRule] = {}
    for k, m in enumerate(metrics):
        ax = fig.add_subplot(nrows, cols, k + 1)
        series = []
        for g, (key, sel) in enumerate(shown):
            key = key if isinstance(key, tuple) else (key,)
            label = ", ".join(f"{a.rsplit('.', 1)[-1]}={v}" for a, v in zip(lines_by, key)) or "all points"
            xv, mean, sd, cnt, marks = [], [], [], [], []
            for v in xs:
                cell = sel.loc[sel[axis].astype(str) == str(v)]
                y = cell[m].astype(float).to_numpy()
                y = y[np.isfinite(y)]
                if not y.size:
                    continue
                x = pos[str(v)] if cat else float(v)
                if cat and len(shown) > 1:  # side by side, not on top of each other
                    x += 0.3 * (g / (len(shown) - 1) - 0.5)
                xv.append(x)
                mean.append(float(y.mean()))
                sd.append(float(y.std(ddof=1)) if y.size > 1 else 0.0)
                cnt.append(y.size)
                marks.append({r.name: r for idx in cell.index for r in flags.get(idx, [])})
            if xv:
                series.append((label, xv, mean, sd, cnt, marks))
        finite = [v for s in series for v in s[2]]
        span = (max(finite) - min(finite)) if finite else 0.0
        groups_c = [] if cat else _coinciding([(s[0], s[1], s[2]) for s in series], span)
        shift = {}
        for grp in groups_c:
            coincide.setdefault(m, []).append([series[i][0] for i in grp])
            for r, i in enumerate(grp):  # small offsets along x, centred on the true position
                shift[i] = 0.025 * xspan * (r - (len(grp) - 1) / 2)
        for i, (label, xv, mean, sd, cnt, marks) in enumerate(series):
            x = [v + shift.get(i, 0.0) for v in xv]
            n = f" (n={min(cnt)}" + (f"-{max(cnt)}" if max(cnt) != min(cnt) else "") + ")" if seeds else ""
            fmt = LINE_MARKERS[i % len(LINE_MARKERS)] + ("" if cat else "-")
            ax.errorbar(x, mean, yerr=sd if seeds else None, fmt=fmt, ms=5, lw=1.2, capsize=3,
                        mfc="none" if i % 2 else None, label=label + n)
            for rule in FLAG_RULES:
                at = [(xx, yy) for xx, yy, mk in zip(x, mean, marks) if rule.name in mk]
                if at:
                    used_flags[rule.name] = rule
                    ax.plot(*zip(*at), linestyle="none", marker=rule.marker, ms=13, mfc="none", mec="#d00000",
                            mew=1.2, zorder=1)  # behind the line's own marker
        ax.set_xlabel(_label(axis, info), fontsize=9)
        ax.set_ylabel(_label(m, info), fontsize=9)
        ax.tick_params(labelsize=8)
        ax.ticklabel_format(axis="y", useOffset=False)  # values as they are, not as offsets from "+1"
        if cat:
            ax.set_xticks(range(len(xs)))
            ax.set_xticklabels([_fmt(v) for v in xs], fontsize=8)
        if k == 0:
            ax.legend(fontsize=7, title=", ".join(a.rsplit(".", 1)[-1] for a in lines_by) or None,
                      title_fontsize=7)
    if used_flags and metrics:
        from matplotlib.lines import Line2D

        proxies = [Line2D([], [], linestyle="none", marker=r.marker, ms=9, mfc="none", mec="#d00000", mew=1.6,
                          label=f"flag: {r.name}") for r in used_flags.values()]
        fig.legend(handles=proxies, loc="lower right", fontsize=8, ncol=len(proxies), frameon=False)
    title = f"metrics against {axis}"
    if seeds:
        title += f"; markers: mean over {', '.join(seeds)}, bars: one standard deviation"
    if len(groups) > len(shown):
        title += f"; {len(groups) - len(shown)} more lines of {', '.join(lines_by)} not drawn"
    fig.suptitle(title, fontsize=10)
    notes = []
    if constant:
        notes.append("constant over all points (no panel): "
                     + ", ".join(f"{c} = {v:.4g}" for c, v in constant.items()))
    by_lines: dict[tuple[str, ...], list[str]] = {}
    for m, grps in coincide.items():
        for g in grps:
            by_lines.setdefault(tuple(g), []).append(m)
    for g, ms in by_lines.items():
        notes.append(f"lines {' and '.join(g)} coincide in {', '.join(ms)} (drawn side by side, a little apart"
                     " along x, each with its own marker)")
    if not metrics:
        fig.text(0.5, 0.5, "every plotted metric is constant over all points", ha="center", fontsize=10)
    width = int(fig.get_figwidth() * 15)
    text = "\n".join(w for n in notes for w in textwrap.wrap(n, width))
    if text:
        fig.text(0.01, 0.01, text, fontsize=8, va="bottom", ha="left")
    lines_txt = text.count("\n") + 1 if text else 0
    fig.subplots_adjust(left=0.07, right=0.98, bottom=(0.6 + 0.16 * lines_txt) / fig.get_figheight(),
                        top=1 - 0.9 / fig.get_figheight(), wspace=0.35, hspace=0.5)
    return AxisPlot(fig, axis, metrics, constant, coincide, notes)


def plot_axis(df, axis: str, swept: list[str], info: dict[str, dict[str, Any]],
              metrics: Iterable[str] | None = None, flags: dict[Any, list[FlagRule]] | None = None):
    """:func:`axis_plot`'s matplotlib Figure."""
    return axis_plot(df, axis, swept, info, metrics, flags).figure


def _plots(out: Path, df, swept: list[str], info, flags=None) -> dict[str, tuple[Path, AxisPlot]]:
    done = df[df["status"] == "done"] if "status" in df else df
    if done.empty or not _metric_columns(done):
        return {}
    files = {}
    for a in swept:
        if a not in done.columns:
            continue
        plot = axis_plot(df, a, swept, info, flags=flags)
        path = out / "plots" / f"{_NAME_OK.sub('_', a)}.png"
        _save_fig(plot.figure, path)
        files[a] = (path, plot)
    return files
