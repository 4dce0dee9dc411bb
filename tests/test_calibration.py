"""The forearm calibrations: the presets reach real skin's closed-cell density, the mean
spacing they ask for and furrows 20-100 um deep, measured by the pattern metrics the CLI reports
(on a central 1024 x 1024 window of the map, 55 to 110 mm of skin: thousands of cells)."""
from __future__ import annotations

import numpy as np
import pytest

from skinviz.analysis.metrics import pattern_metrics
from skinviz.pipeline import Pipeline
from skinviz.presets import CALIBRATIONS
from skinviz.project import load_preset
from skinviz.wrinkles.surface import LayoutRaster, rasterize_surface_furrows
from skinviz.wrinkles.surface_maps import field_subset

WINDOW = 1024


@pytest.mark.parametrize("name", sorted(CALIBRATIONS))
def test_forearm_presets_reach_real_skin(name):
    cal = CALIBRATIONS[name]
    p = load_preset(name)
    assert p.part == "arm" and p.furrows.method == "surface" and p.furrows.units == "mm"
    assert p.projection.resolution == cal["resolution"]
    pipe = Pipeline(p, reuse_buffers=False)
    gen = pipe.generator()
    fur = gen.trace(p.furrows)
    lay = gen.layout()
    H, W = lay.shape
    r0, c0 = (H - WINDOW) // 2, (W - WINDOW) // 2
    win = (slice(r0, r0 + WINDOW), slice(c0, c0 + WINDOW))
    part = LayoutRaster(np.ascontiguousarray(lay.face[win]), np.ascontiguousarray(lay.bary[win]),
                        np.ascontiguousarray(lay.footprint[win]))   # the window of the map, rasterised alone
    region = part.face >= 0
    assert region.all()   # the middle of the forearm: all skin
    height = rasterize_surface_furrows(fur, part)
    masks = tuple(rasterize_surface_furrows(field_subset(fur, k), part) < 1.0 for k in (1, 2))
    m = pattern_metrics(height, masks=masks, region=region, texel_size_mm=pipe.texture().texel_size)
    target, tol = cal["cells_per_mm2"]
    assert abs(m["cells_per_mm2"] - target) <= tol, m["cells_per_mm2"]
    for k in (1, 2):   # the mean spacing of each field's furrows is the preset's spacing_mm
        assert abs(m[f"spacing_mm_{k}"] - p.furrows.spacing_mm) <= 0.1 * p.furrows.spacing_mm, m[f"spacing_mm_{k}"]
    # furrows 20 to 100 um deep: the traced depths (height units) times the relief of one unit
    lo, hi = np.percentile(fur.depth * p.furrows.relief_um, [5, 95])
    assert 20.0 <= lo and hi <= 100.0, (lo, hi)
