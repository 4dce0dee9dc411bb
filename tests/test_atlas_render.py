"""Rendering an atlas layout from every side: no face gets another face's normals."""
import numpy as np
import pytest
from scipy import ndimage

from skinviz.pipeline import Pipeline
from skinviz.project import open_target

rs = pytest.importorskip("skinviz.render.renderer")

#: The six axis views, as (azimuth, elevation): the eye on +Z, -Z, +X, -X, +Y, -Y.
VIEWS = {"+Z": (0, 0), "-Z": (180, 0), "+X": (90, 0), "-X": (-90, 0), "+Y": (0, 90), "-Y": (0, -90)}
SIZE = (256, 256)


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("SKINVIZ_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "atlas-cache"))


def local_contrast(img, mask):
    """Mean |I - box5(I)| of the grey image over ``mask`` (in 1/255): how much fine detail it shows."""
    g = img.astype(float).mean(axis=2)
    return float(np.abs(g - ndimage.uniform_filter(g, 5))[mask].mean())


def renders(kind, resolution, part="hand"):
    """{(bump, view): (overview, wrinkles)} of ``part`` (its preset, or the part on its own) in layout
    ``kind``, bump 0 and the default bump."""
    p = open_target(part)
    p = p.replace(projection=p.projection.replace(kind=kind, resolution=resolution))
    bump = p.furrows.bump
    pipe = Pipeline(p)
    out = {}
    for b in (0.0, bump):
        pipe.update(p.replace(furrows=p.furrows.replace(bump=b)))
        # which texels each face gets: one bilinear texel per point (no prefilter), in linear light
        with rs.SkinRenderer(pipe.scene(), size=SIZE, output="linear", mipmap=False) as r:
            for name, view in VIEWS.items():
                r.set_view(view)
                r.set_mode("overview")
                over = r.render()
                r.set_mode("wrinkles")
                out[(b, name)] = (over, r.render())
    return out, bump


@pytest.fixture(scope="module")
def atlas_renders(tmp_path_factory):
    return renders("atlas", 1024)


@pytest.mark.parametrize("view", list(VIEWS))
def test_bump_0_wrinkles_equal_overview_from_every_side(atlas_renders, view):
    out, _ = atlas_renders
    over, wr = out[(0.0, view)]
    mask = (over.sum(axis=2) > 0) | (wr.sum(axis=2) > 0)
    assert mask.sum() > 5000  # the hand fills the view
    d = np.abs(over.astype(int) - wr.astype(int)).max(axis=2)[mask]
    # within 1/255 but for rounding: 98.5 % of the pixels, and on average far below; the rest are
    # silhouette and fingernail-crease pixels where a texel-sampled normal differs from the
    # per-fragment one (measured: at most 1.02 % of the pixels, from +Y; 0.09 to 0.62 % elsewhere)
    assert np.quantile(d, 0.985) <= 1, view
    assert d.mean() <= 0.25, view
    assert (d > 1).mean() < 0.0125, view


@pytest.mark.parametrize("view, ratio", [("-Z", 2.0), ("+Z", 2.0), ("+X", 1.25), ("-X", 1.2), ("+Y", 1.2),
                                          ("-Y", 1.2)])
def test_default_bump_shows_wrinkles_from_every_side_and_on_the_palm(atlas_renders, view, ratio):
    """Local contrast of Wrinkles (default bump) against Wrinkles with bump 0, inside the silhouette;
    -Z looks at the palm (only the palm is left after eroding the fingers away)."""
    out, bump = atlas_renders
    flat = out[(0.0, view)][1]
    wr = out[(bump, view)][1]
    mask = ndimage.binary_erosion(flat.sum(axis=2) > 0, iterations=20 if view == "-Z" else 6)
    assert mask.sum() > 300
    c0, c1 = local_contrast(flat, mask), local_contrast(wr, mask)
    assert c1 >= ratio * c0 and c1 - c0 >= 0.5, (view, c0, c1)


def test_the_thesis_planar_preset_shows_no_wrinkles_on_the_palm():
    """The control: the planar layout gives the palm the texels of the back of the hand, so Wrinkles
    falls back to the smooth normals there (and differs from Overview at the sides) - what the
    atlas fixes."""
    out, bump = renders("planar", 512)
    flat, wr = out[(0.0, "-Z")][1], out[(bump, "-Z")][1]
    palm = ndimage.binary_erosion(flat.sum(axis=2) > 0, iterations=20)
    assert local_contrast(wr, palm) < 1.1 * local_contrast(flat, palm)
    over, wr0 = out[(0.0, "-Y")]
    assert np.abs(over.astype(int) - wr0.astype(int)).max(axis=2).mean() > 2


@pytest.fixture(scope="module", params=["foot", "arm", "leg", "head"])
def part_renders(request):
    return request.param, renders("atlas", 1024, request.param)


#: Views that must show the wrinkles, and the least local contrast against the bump-0 render: the
#: sole, the back of the head, the front and side of the arm and leg (their +-Y views look into the
#: open cuts, whose inside is the back face). The leg's texels at 1024 (0.66 mm) are wider than
#: its furrows, which therefore show only as a fainter texture (measured 1.3x and 1.5x).
SHOW = {"foot": (("-Y", "-X"), 2.0), "head": (("-Z",), 2.0), "arm": (("+Z", "-X"), 2.0),
        "leg": (("+Z", "-X"), 1.25)}


def test_every_part_on_the_atlas_renders_right_from_every_side(part_renders):
    part, (out, bump) = part_renders
    for view in VIEWS:
        over, wr = out[(0.0, view)]
        mask = (over.sum(axis=2) > 0) | (wr.sum(axis=2) > 0)
        assert mask.sum() > 3000, (part, view)
        d = np.abs(over.astype(int) - wr.astype(int)).max(axis=2)[mask]
        # the head's eyelids and lips are sharp creases: up to 1.5 % of its pixels differ by more
        assert d.mean() <= 0.25 and (d > 1).mean() < 0.02, (part, view, d.mean(), (d > 1).mean())
    views, ratio = SHOW[part]
    for view in views:
        flat, wr = out[(0.0, view)][1], out[(bump, view)][1]
        mask = ndimage.binary_erosion(flat.sum(axis=2) > 0, iterations=6)
        c0, c1 = local_contrast(flat, mask), local_contrast(wr, mask)
        assert c1 >= ratio * c0 and c1 - c0 >= 0.2, (part, view, c0, c1)
