"""The contact sheets of a sweep report: the points' height maps and renders as tiles in a grid
of two swept axes, drawn with matplotlib (off-screen) and written as ``sheets/*.png``."""
from __future__ import annotations

import dataclasses
import io
import itertools
import json
import math
import os
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from skinviz.project import atomic_write_bytes
from skinviz.sweep.points import _NAME_OK, _fmt
from skinviz.sweep.regions import best_window
from skinviz.sweep.results import SHEET_LIMIT, SHEET_PAIRS, _sorted_values, _varying

# ------------------------------------------------------------------------------ images ---

def _read_image(path: Path) -> np.ndarray | None:
    """An image as float32 (H, W, C) in [0, 1], or ``None`` when it cannot be read."""
    try:
        import OpenImageIO as oiio

        inp = oiio.ImageInput.open(str(path))
        if inp is None:
            return None
        try:
            img = inp.read_image(format="float")
        finally:
            inp.close()
    except Exception:
        return None
    if img is None:  # read_image returns None on a truncated or corrupt file
        return None
    arr = np.asarray(img, dtype=np.float32)
    return arr if arr.ndim >= 2 and arr.size else None


def _grey(img: np.ndarray) -> np.ndarray:
    return img[:, :, 0] if img.ndim == 3 and img.shape[2] == 1 else img


def _thumb(img: np.ndarray, size: int) -> np.ndarray:
    h, w = img.shape[:2]
    k = max(1, int(math.ceil(max(h, w) / size)))
    hh, ww = (h // k) * k, (w // k) * k
    img = img[:hh, :ww]
    return img.reshape(hh // k, k, ww // k, k, *img.shape[2:]).mean(axis=(1, 3))


def choose_crop(height: np.ndarray, frac: float = 1 / 3, threshold: float = 0.999) -> tuple[float, float, float]:
    """A square region of the skin for every tile of a sweep: ``(x0, y0, side)`` as fractions of
    the image's width, height and shorter side. The skin is where furrows are (texels within a few
    texels of a furrow texel: a chart atlas's background and the space between its charts are
    not); the window :func:`~skinviz.sweep.regions.best_window` picks on it. The sheets use it for
    points whose worker recorded no region."""
    from scipy import ndimage

    h = _grey(height)
    H, W = h.shape
    side = max(8, int(round(min(H, W) * frac)))
    side = min(side, H, W)
    fur = h < threshold
    reach = max(2, side // 24)
    skin = ndimage.binary_dilation(fur, iterations=reach).astype(np.float64) if fur.any() else np.ones((H, W))
    x, y, side = best_window(skin, frac)
    return x / W, y / H, side / min(H, W)


def _crop(img: np.ndarray, crop: tuple[float, float, float]) -> np.ndarray:
    H, W = img.shape[:2]
    side = max(1, int(round(crop[2] * min(H, W))))
    x0 = min(max(0, int(round(crop[0] * W))), W - side)
    y0 = min(max(0, int(round(crop[1] * H))), H - side)
    return img[y0:y0 + side, x0:x0 + side]


def _render_box(img: np.ndarray, frac: float = 0.5) -> tuple[float, float, float]:
    """The central square (``frac`` of the shorter side of the drawn object's bounding box) of a
    render, as :func:`choose_crop`'s fractions: where the object differs from the corner colour."""
    H, W = img.shape[:2]
    bg = img[0, 0]
    on = np.abs(img - bg).reshape(H, W, -1).max(axis=2) > 1e-3
    if not on.any():
        return 0.0, 0.0, 1.0
    ys, xs = np.nonzero(on)
    cx, cy = (xs.min() + xs.max()) / 2, (ys.min() + ys.max()) / 2
    side = max(8.0, frac * min(xs.max() - xs.min() + 1, ys.max() - ys.min() + 1))
    return max(0.0, cx - side / 2) / W, max(0.0, cy - side / 2) / H, side / min(H, W)


@dataclasses.dataclass
class Sheet:
    """A contact sheet: its file, the matplotlib Figure, the tiles as drawn (values in [0, 1]),
    the shared value range of the height tiles (``None`` for renders), the crop and the tiles'
    links."""

    path: Path
    figure: Any
    kind: str
    rows: str | None
    cols: str | None
    tiles: list[np.ndarray]
    value_range: tuple[float, float] | None
    crop: tuple[float, float, float]
    fixed: dict[str, Any]
    #: per drawn tile: its full-size image (relative to the sweep folder), the point's name and the
    #: tile's rectangle on the sheet ``(left, top, width, height)`` as fractions of the sheet's size
    links: list[tuple[str, str, tuple[float, float, float, float]]] = dataclasses.field(default_factory=list)


def _figure(w_in: float, h_in: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w_in, h_in), dpi=100)
    FigureCanvasAgg(fig)
    return fig


def _save_fig(fig, path: Path) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, buf.getvalue())


def _layouts(done, axes: list[str]):
    """(rows axis, cols axis, fixed values of the others, cells: list of rows of table rows or None)."""
    if len(axes) >= 2:
        for a, b in list(itertools.combinations(axes, 2))[:SHEET_PAIRS]:
            others = [c for c in axes if c not in (a, b)]
            fixed = {c: _sorted_values(done[c])[0] for c in others}
            sel = done
            for c, v in fixed.items():
                sel = sel[sel[c].astype(str) == str(v)]
            rv, cv = _sorted_values(done[a]), _sorted_values(done[b])
            cells = [[_first(sel[(sel[a].astype(str) == str(x)) & (sel[b].astype(str) == str(y))]) for y in cv]
                     for x in rv]
            yield a, b, fixed, rv, cv, cells
    elif len(axes) == 1:
        a = axes[0]
        cv = _sorted_values(done[a])
        yield None, a, {}, [None], cv, [[_first(done[done[a].astype(str) == str(y)]) for y in cv]]
    else:
        rows = done.head(SHEET_LIMIT)
        n = len(rows)
        ncol = int(math.ceil(math.sqrt(n)))
        recs = [r for _, r in rows.iterrows()]
        cells = [recs[i:i + ncol] + [None] * (ncol - len(recs[i:i + ncol])) for i in range(0, n, ncol)]
        yield None, None, {}, [None] * len(cells), [None] * ncol, cells


def _first(sel):
    return None if sel.empty else sel.iloc[0]


def _image_of(out: Path, r, names: Iterable[str]) -> tuple[np.ndarray, str] | None:
    """The first readable image of ``names`` of point ``r``, and its path relative to ``out``."""
    if r is None:
        return None
    for name in names:
        p = out / "points" / r["point"] / name
        if p.exists():
            img = _read_image(p)
            if img is not None:
                return img, p.relative_to(out).as_posix()
    return None


def _region_of(out: Path, r) -> dict[str, Any] | None:
    """The view region a point's worker recorded (``result.json``'s ``region``: ``crop`` and
    ``render_box``, see :func:`skinviz.sweep.regions.view_region`), or ``None``."""
    if r is None:
        return None
    try:
        reg = json.loads((out / "points" / r["point"] / "result.json").read_text()).get("region")
    except (OSError, ValueError, AttributeError):
        return None
    if not isinstance(reg, dict) or len(reg.get("crop") or ()) != 3:
        return None
    return reg


def contact_sheets(out_dir: str | os.PathLike[str], df, swept: list[str], outputs: Iterable[str] = (),
                   size: int = 180) -> list[Sheet]:
    """The contact sheets of a sweep (written as PNG files under ``DIR/sheets/``).

    One sheet per pair of swept axes (rows x columns; the other axes fixed at their first value,
    named on the sheet), a row for one swept axis, every point (at most :data:`SHEET_LIMIT`) for
    none. Height tiles are cropped to one square region of the skin and share one grey range,
    stated on the sheet: the median over the tiles of each tile's 1st and 99.5th percentile (so
    that a few very deep tiles, e.g. with much noise, do not leave the others pale; their deepest
    texels are clipped to black). Where the points have a render, a second sheet shows the
    renders zoomed to the same region of the skin: the region is the one each point's worker
    recorded (``result.json``'s ``region``: a square of the texture that the render's view sees,
    and the box of the render that shows it; :func:`skinviz.sweep.regions.view_region`). A
    point without a recorded region (computed by an older version) gets :func:`choose_crop` on
    the first point's height and the centre of its render. Each tile's rectangle on the sheet
    and its full-size image are in :attr:`Sheet.links`.
    """
    out = Path(out_dir)
    done = df[df["status"] == "done"] if "status" in df else df
    if done.empty:
        return []
    axes = _varying(done, list(swept))
    heights = ("height.png", "height0.png")
    renders = [f"render_{o.split(':', 1)[1]}.png" for o in outputs if str(o).startswith("render:")]
    if not renders:
        renders = sorted({c[6:] + ".png" for c in done.columns if c.startswith("image.render_")})
    rows = list(done.head(SHEET_LIMIT * 4).iterrows())
    regions = {r["point"]: _region_of(out, r) for _, r in rows}
    first = next((got for _, r in rows if (got := _image_of(out, r, heights)) is not None), None)
    sheets: list[Sheet] = []
    if first is not None:
        first_region = next((g for g in regions.values() if g is not None), None)
        crop = tuple(first_region["crop"]) if first_region else choose_crop(first[0])
        tiles = {}
        for _, r in rows:
            got = _image_of(out, r, heights)
            if got is not None:
                own = regions.get(r["point"])
                tiles[r["point"]] = (_grey(_crop(got[0], tuple(own["crop"]) if own else crop)), got[1])
        ranges = np.array([np.percentile(t, [1, 99.5]) for t, _ in tiles.values()])
        lo, hi = (float(v) for v in np.median(ranges, axis=0))
        if hi - lo < 1e-6:
            hi = lo + 1e-6
        for layout in _layouts(done, axes):
            sheets.append(_draw_sheet(out, "height", layout, lambda r: tiles.get(r["point"]), (lo, hi), crop, size))
    rfirst = next((got for _, r in rows if (got := _image_of(out, r, renders)) is not None), None) \
        if renders else None
    if rfirst is not None:
        boxed = next((g for g in regions.values() if g is not None and g.get("render_box")), None)
        rcrop = tuple(boxed["render_box"]) if boxed else _render_box(rfirst[0])

        def render_tile(r):
            got = _image_of(out, r, renders)
            if got is None:
                return None
            own = regions.get(r["point"])
            box = tuple(own["render_box"]) if own and own.get("render_box") else rcrop
            return _crop(got[0], box), got[1]

        for layout in _layouts(done, axes):
            sheets.append(_draw_sheet(out, "render", layout, render_tile, None, rcrop, size,
                                      aimed=boxed is not None))
    return sheets


def _axis_text(a: str | None, v: Any) -> str:
    return "" if a is None else f"{a} = {_fmt(v)}"


def _draw_sheet(out: Path, kind: str, layout, tile_of, vrange, crop, size: int, aimed: bool = False) -> Sheet:
    a, b, fixed, rv, cv, cells = layout
    nr, nc = len(cells), len(cells[0])
    tile_in = 1.9
    fig = _figure(max(6.5, nc * tile_in + 1.4), nr * (tile_in + 0.45) + 1.6)
    gs = fig.add_gridspec(nr, nc, left=1.1 / fig.get_figwidth() if a else 0.02, right=0.98,
                          bottom=0.02, top=1 - 1.4 / fig.get_figheight(), wspace=0.08, hspace=0.35)
    drawn = []
    links: list[tuple[Any, str, str]] = []
    for i, row in enumerate(cells):
        for j, r in enumerate(row):
            ax = fig.add_subplot(gs[i, j])
            ax.set_xticks([])
            ax.set_yticks([])
            got = None if r is None else tile_of(r)
            img = None if got is None else got[0]
            if img is not None:
                links.append((ax, got[1], str(r["point"])))
                t = np.asarray(img, dtype=np.float64)
                if t.shape[0] > size:
                    t = _thumb(t, size)
                if vrange is not None:
                    t = np.clip((t - vrange[0]) / (vrange[1] - vrange[0]), 0, 1)
                else:
                    t = np.clip(t, 0, 1)
                drawn.append(t)
                ax.imshow(t, cmap="gray" if t.ndim == 2 else None, vmin=0, vmax=1, interpolation="nearest")
            else:
                ax.set_facecolor("#d0d0d0")
                ax.text(0.5, 0.5, "no point" if r is None else "no image", ha="center", va="center",
                        transform=ax.transAxes, fontsize=10)
            if b is not None and i == 0 or a is None and b is None:
                ax.set_title(_axis_text(b, cv[j]) if b is not None else (r["point"][:24] if r is not None else ""),
                             fontsize=10)
            if a is not None and j == 0:
                ax.set_ylabel(_axis_text(a, rv[i]), fontsize=10)
    what = "height (with noise)" if kind == "height" else "render"
    lines = [f"{what}: rows {a or '-'}, columns {b or '-'}" if (a or b) else f"{what}: every point"]
    if fixed:
        lines.append("other axes fixed at: " + ", ".join(f"{k} = {_fmt(v)}" for k, v in fixed.items()))
    if vrange is not None:
        lines.append(f"one grey range for the whole sweep: height {vrange[0]:.4f} (black) to {vrange[1]:.4f}"
                     f" (white), beyond clipped; crop x {crop[0]:.2f}, y {crop[1]:.2f}, side {crop[2]:.2f} of the map")
    else:
        lines.append("zoomed to the region of the skin the height tiles show" if aimed else
                     f"zoomed to the centre of the view (side {crop[2]:.2f} of the image)")
    import textwrap

    width = int(fig.get_figwidth() * 13)  # characters of 10 pt type across the figure
    text = "\n".join(w for line in lines for w in textwrap.wrap(line, width))
    fig.suptitle(text, fontsize=10, y=1 - 0.1 / fig.get_figheight(), va="top")
    stem = "every-point" if a is None and b is None else "__".join(_NAME_OK.sub("_", x) for x in (a, b) if x)
    path = out / "sheets" / f"{stem}.{kind}.png"
    _save_fig(fig, path)  # draws: the axes' positions are final (their aspect applied)
    rects = []
    for ax, href, title in links:
        box = ax.get_position()
        rects.append((href, title, (box.x0, 1 - box.y1, box.width, box.height)))
    return Sheet(path, fig, kind, a, b, drawn, vrange, crop, fixed, rects)


