"""The thesis's three claims (Bando 2001, sec. 6) stated with numbers from the metrics."""
from __future__ import annotations

import math
from typing import Any

# --------------------------------------------------------------------------------- claims ---

def _num(metrics: dict, key: str) -> float:
    v = metrics.get(key)
    if v is None:
        return math.nan
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def thesis_claims(metrics: dict, *, max_orientation_p90_deg: float = 15.0, min_diamond_fraction: float = 0.5,
                  min_t_per_crossing: float = 10.0) -> dict[str, Any]:
    """Whether the thesis's three claims (sec. 2 / 6) hold, from :func:`pattern_metrics`'s output.

    1. ``orientation``: furrows run along the local directions: the 90th percentile of the
       orientation error is at most ``max_orientation_p90_deg`` (per field, against its own field,
       the worse of the two, when per-field values are there; else the merged image's).
    2. ``diamonds``: most closed cells are roughly diamond-shaped: ``diamond_fraction`` is
       above ``min_diamond_fraction``.
    3. ``t_junctions``: an intersection of two furrows of the same field is the endpoint of one of
       them: summed over the fields, T-junctions are more than zero and at least
       ``min_t_per_crossing`` times the crossings. Needs the per-field counts (``_1`` / ``_2``);
       ``exact`` says whether they are the rasterizer's topology (``topology_exact``) or come
       from skeletons of the per-field masks. Crossings include a furrow crossing itself (it can
       loop around a singular point of its field); ``self_crossings`` and ``touches`` are given
       when known.

    Returns
    -------
    dict
        One entry per claim: ``holds`` (True, False, or None when the numbers are missing), the
        numbers it rests on, the ``threshold`` and a one-line ``text``; and ``all`` (True only
        when all three hold). JSON-safe (no NaN or infinity: None).
    """
    def clean(v: float) -> float | None:
        return None if not math.isfinite(v) else v

    # 1. orientation
    per = [_num(metrics, f"orientation_error_p90_deg_{k}") for k in (1, 2)]
    per_mean = [_num(metrics, f"orientation_error_mean_deg_{k}") for k in (1, 2)]
    if all(math.isfinite(v) for v in per):
        p90, mean, source = max(per), max(per_mean), "per field"
    else:
        p90, mean, source = (_num(metrics, "orientation_error_p90_deg"), _num(metrics, "orientation_error_mean_deg"),
                             "merged image")
    ok1 = None if not math.isfinite(p90) else bool(p90 <= max_orientation_p90_deg)
    text1 = ("orientation error unknown (no direction fields)" if ok1 is None else
             f"orientation error p90 {p90:.1f} deg (mean {mean:.1f}, {source}) "
             f"{'<=' if ok1 else '>'} {max_orientation_p90_deg:g} deg")
    c1 = {"holds": ok1, "p90_deg": clean(p90), "mean_deg": clean(mean), "source": source,
          "threshold": max_orientation_p90_deg, "text": text1}
    # 2. diamonds
    frac, cells = _num(metrics, "diamond_fraction"), _num(metrics, "cells_count")
    ok2 = None if not math.isfinite(frac) else bool(frac > min_diamond_fraction)
    text2 = ("no closed cells" if ok2 is None else
             f"diamond fraction {frac:.2f} of {int(cells) if math.isfinite(cells) else '?'} closed cells "
             f"{'>' if ok2 else '<='} {min_diamond_fraction:g}")
    c2 = {"holds": ok2, "diamond_fraction": clean(frac), "cells": None if not math.isfinite(cells) else int(cells),
          "threshold": min_diamond_fraction, "text": text2}
    # 3. T-junctions within a field, not crossings
    tj = [_num(metrics, f"t_junctions_{k}") for k in (1, 2)]
    cr = [_num(metrics, f"crossings_{k}") for k in (1, 2)]
    exact = bool(_num(metrics, "topology_exact") == 1)
    if all(math.isfinite(v) for v in tj + cr):
        T, X = int(sum(tj)), int(sum(cr))
        ok3: bool | None = bool(T > 0 and T >= min_t_per_crossing * X)
        ratio = T / X if X else None
        text3 = (f"per field {T} T-junctions vs {X} crossings "
                 f"({'no crossings' if X == 0 else f'{ratio:.1f} per crossing'}; "
                 f"{'exact topology' if exact else 'skeletons'}) "
                 f"{'>=' if ok3 else '<'} {min_t_per_crossing:g} per crossing")
        selfx = [_num(metrics, f"self_crossings_{k}") for k in (1, 2)]
        if X and all(math.isfinite(v) for v in selfx):
            text3 += f"; {int(sum(selfx))} of the crossings are a furrow crossing itself"
        touches = [_num(metrics, f"touches_{k}") for k in (1, 2)]
        if all(math.isfinite(v) for v in touches):
            text3 += f"; {int(sum(touches))} touches (furrows of a field side by side, not meeting)"
    else:
        T = X = None  # type: ignore[assignment]
        ok3, ratio, text3 = None, None, "per-field junction counts unknown (needs the per-field data)"
    c3 = {"holds": ok3, "t_junctions": T, "crossings": X, "t_per_crossing": ratio, "exact": exact,
          "threshold": min_t_per_crossing, "text": text3}
    for key in ("self_crossings", "touches"):
        if all(f"{key}_{k}" in metrics for k in (1, 2)):
            c3[key] = int(metrics[f"{key}_1"]) + int(metrics[f"{key}_2"])
    claims = {"orientation": c1, "diamonds": c2, "t_junctions": c3}
    claims["all"] = all(c["holds"] is True for c in claims.values())  # type: ignore[index]
    return claims


_CLAIM_TITLES = {
    "orientation": "(1) furrows run along the local directions",
    "diamonds": "(2) most closed cells are roughly diamond-shaped",
    "t_junctions": "(3) same-field intersections are T-junctions",
}


def format_claims(claims: dict[str, Any]) -> str:
    """The claims of :func:`thesis_claims` as text, one line each."""
    lines = []
    for key, title in _CLAIM_TITLES.items():
        c = claims[key]
        verdict = {True: "HOLDS", False: "FAILS", None: "UNKNOWN"}[c["holds"]]
        lines.append(f"{title}: {verdict}: {c['text']}")
    return "\n".join(lines)
