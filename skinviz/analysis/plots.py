"""Pictures of the geometry stages (matplotlib, off-screen): the fields in texture space."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from skinviz.geometry.texture import TextureMesh


def plot_fields(tex: TextureMesh, path: str | Path, *, edited_vertices=(), spacing: float = 10.0,
                title: str | None = None, overlapping: bool = True) -> Path:
    """Write a PNG of the texture-space mesh with field 1 in red and field 2 in green.

    As in the thesis's "Edit vectors" mode: the projected mesh in white with its edges in light
    grey, one short line per field at vertices spread about ``spacing`` texels apart (every vertex
    would be an unreadable carpet at 6k vertices), and the edited vertices in blue with their
    vectors drawn thicker. Line length is proportional to the mapped vector (``|d| = 1`` is
    ``spacing`` texels). ``overlapping``: the layout may map two faces to the same texels (a planar
    projection): only the faces that face the viewer get vectors; ``False`` (a chart atlas, whose
    mirrored charts face away) draws them on every face.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection, PolyCollection

    W, H = tex.width, tex.height
    dpi = 100
    fig = plt.figure(figsize=(W / dpi, H / dpi), dpi=dpi)
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_xlim(0, W)
    ax.set_ylim(0, H)
    ax.set_aspect("equal")
    ax.axis("off")
    fig.patch.set_facecolor("#202020")
    tri = tex.uv[tex.faces]
    visible = tex.normals[:, 2] > 0 if overlapping else np.ones(tex.uv.shape[0], dtype=bool)
    ax.add_collection(PolyCollection(tri, facecolors="white", edgecolors="#c8c8c8", linewidths=0.2))
    # one vertex per cell of a spacing-sized grid, among those facing the viewer
    cell = np.floor(tex.uv / spacing).astype(np.int64)
    cand = np.flatnonzero(visible)
    _, first = np.unique(cell[cand], axis=0, return_index=True)
    pick = cand[first]
    half = 0.5 * spacing
    for d, colour in ((tex.d1, "#e00000"), (tex.d2, "#00a000")):
        p = tex.uv[pick]
        seg = np.stack([p - d[pick] * half, p + d[pick] * half], axis=1)
        ax.add_collection(LineCollection(seg, colors=colour, linewidths=0.9))
    edited = np.asarray(list(edited_vertices), dtype=np.int64)
    if edited.size:
        tv = np.flatnonzero(np.isin(tex.vertex_map, edited))
        for d, colour in ((tex.d1, "#ff2020"), (tex.d2, "#10c010")):
            p = tex.uv[tv]
            seg = np.stack([p, p + d[tv] * spacing * 2], axis=1)
            ax.add_collection(LineCollection(seg, colors=colour, linewidths=2.2))
        ax.scatter(tex.uv[tv, 0], tex.uv[tv, 1], s=18, c="#2040ff", zorder=5)
    if title:
        ax.text(6, H - 6, title, color="white", fontsize=9, va="top", ha="left",
                bbox=dict(facecolor="#000000a0", edgecolor="none"))
    from skinviz.atomic import atomic_path

    path = Path(path)
    try:
        with atomic_path(path) as tmp:  # the previous picture stays until the new one is complete
            fig.savefig(tmp, dpi=dpi, facecolor=fig.get_facecolor())
    finally:
        plt.close(fig)
    return path
