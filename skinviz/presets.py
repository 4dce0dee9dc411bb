"""How the bundled preset projects (``data/presets/*.json``) were made, so they can be remade.

In the spirit of the thesis's figures 6.1 to 6.3 (21, 29 and 9 edited vertices on the hand, the
foot and the arm): the edited vertices are spread evenly over the skin that the projection sees
(farthest-point sampling), and each gets two vectors from a simple description of how skin lines
run on that part: crossing at roughly +-40 degrees about the long axis on the back of the hand and
the top of the foot, turning more transverse (and deeper) towards the wrist and the ankle, finer
on fingers and toes; on the forearm two helical directions about 30 degrees off the circumference. The presets
interpolate by parallel transport (``interpolation.method = "transport"``), so that the edited
vectors keep their angle to the surface wherever they spread: on the forearm both families stay
30 degrees off the circumference all round (``tests/test_fields.py`` measures it).

Every preset of a part uses the chart atlas (``projection.kind = "atlas"``: the whole surface one
to one, so the wrinkles are right from every side) and keeps the thesis's projection axis, so that
``--set projection.kind=planar`` (hand: along +Z; foot: along +Y, the top of the foot) or
``--set projection.kind=cylindrical`` (arm: about +Y) gives the thesis's layout back exactly.

The forearm calibrations ``forearm-adult`` and ``forearm-child`` are the arm preset with the
surface method in millimetres, its spacing chosen so that ``skinviz metrics`` measures the closed
cells per mm^2 of real volar forearm skin (Trojahn et al., skin replicas: adults 1.0 +/- 0.7, children
3.1 +/- 1.1 cells per mm^2) at the preset's resolution; :data:`CALIBRATIONS` holds the figures
and ``tests/test_calibration.py`` measures them. They stay on the cylindrical layout they were
calibrated on (one chart, no seams cutting cells).

Run ``python -m skinviz.presets`` to rewrite the files (deterministic).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from skinviz.geometry.fields import constraint_from_tangent
from skinviz.geometry.mesh import Mesh, load_part
from skinviz.params import FurrowParams, InterpolationParams, ProjectionParams, ShadingParams
from skinviz.project import PRESETS, Project, preset_path, save_project

SPACING_ADULT = 0.88
SPACING_CHILD = 0.51
#: The arm's edits' reach (mm) for the default interpolation, parallel transport.
ARM_REACH_MM = 80.0


def farthest_points(V: np.ndarray, candidates: np.ndarray, k: int) -> list[int]:
    """``k`` vertices of ``candidates`` spread evenly (greedy farthest-point sampling)."""
    P = V[candidates]
    first = int(np.argmin(np.linalg.norm(P - P.mean(axis=0), axis=1)))
    chosen = [first]
    d = np.linalg.norm(P - P[first], axis=1)
    for _ in range(k - 1):
        nxt = int(np.argmax(d))
        chosen.append(nxt)
        d = np.minimum(d, np.linalg.norm(P - P[nxt], axis=1))
    return [int(candidates[i]) for i in chosen]


def _rot(v: np.ndarray, axis: np.ndarray, deg: float) -> np.ndarray:
    a = math.radians(deg)
    axis = axis / np.linalg.norm(axis)
    return v * math.cos(a) + np.cross(axis, v) * math.sin(a) + axis * axis.dot(v) * (1 - math.cos(a))


#: The hand's 21 edited vertices: the farthest-point picks below, made on the hand as it was before
#: its wrist was re-cut (:mod:`skinviz.geometry.recut`), each mapped to the same vertex of the re-cut
#: mesh (the one cut away, at the old wrist edge, to the nearest vertex left), so that the preset
#: still edits the same places; sampling the re-cut mesh afresh would move 19 of the 21.
HAND_VERTICES = (6133, 4523, 785, 1572, 178, 4769, 2992, 3515, 6422, 93, 1435, 2418, 6228, 587, 4520, 6301,
                 5286, 6501, 2216, 4822, 4342)


def _crossing_edits(mesh: Mesh, facing: np.ndarray, threshold: float, count: int, long_axis: np.ndarray,
                    zones, vertices=None) -> list:
    """``count`` vertices spread over the skin facing ``facing`` (or the given ``vertices``); at
    each, two vectors at +-angle from ``long_axis`` about ``facing``, angle and magnitude from the
    first of ``zones`` ``(test(vertex position), angle_deg, magnitude)`` whose test holds."""
    cand = np.flatnonzero(mesh.N @ facing > threshold)
    out = []
    for v in vertices if vertices is not None else farthest_points(mesh.V, cand, count):
        ang, mag = next((a, m) for test, a, m in zones if test(mesh.V[v]))
        out.append((v, _rot(long_axis, facing, ang) * mag, _rot(long_axis, facing, -ang) * mag))
    return out


def _hand(mesh: Mesh):
    return _crossing_edits(mesh, np.array([0.0, 0.0, 1.0]), 0.6, 21, np.array([0.0, 1.0, 0.0]), [
        (lambda p: p[1] < 20, 62.0, 1.3),   # wrist (the first 20 mm from the cut): transverse, deep
        (lambda p: p[1] > 110, 70.0, 0.7),  # fingers: across the finger, fine
        (lambda p: True, 40.0, 1.0),        # back of the hand
    ], vertices=HAND_VERTICES)


def _foot(mesh: Mesh):
    return _crossing_edits(mesh, np.array([0.0, 1.0, 0.0]), 0.5, 29, np.array([0.0, 0.0, 1.0]), [
        (lambda p: p[2] < -70, 65.0, 1.2),  # front of the ankle
        (lambda p: p[2] > 40, 60.0, 0.7),   # toes
        (lambda p: True, 45.0, 1.0),
    ])


def _arm(mesh: Mesh):
    out = []
    for y in (-60.0, 0.0, 60.0):
        for s_deg in (0.0, 120.0, 240.0):
            s = math.radians(s_deg)
            target = np.array([40 * math.sin(s), y, 40 * math.cos(s)])
            d = np.linalg.norm(mesh.V - target, axis=1) - 1e3 * (mesh.N @ np.array([math.sin(s), 0, math.cos(s)]))
            v = int(np.argmin(d))
            circ = np.array([math.cos(s), 0.0, -math.sin(s)])
            ax = np.array([0.0, 1.0, 0.0])
            mag = 0.8 if y < -30 else 1.2 if y > 30 else 1.0
            a = math.radians(30.0)
            out.append((v, (circ * math.cos(a) + ax * math.sin(a)) * mag,
                        (circ * math.cos(a) - ax * math.sin(a)) * mag))
    return out


#: Forearm skin calibrations: the spacing (mm, of one field's furrows), depth (um) and resolution
#: that give the target closed-cell density (cells per mm^2, mean and tolerance) on the arm.
CALIBRATIONS = {
    "forearm-adult": {"spacing_mm": SPACING_ADULT, "depth_um": 50.0, "resolution": 2048, "cells_per_mm2": (1.0, 0.3)},
    "forearm-child": {"spacing_mm": SPACING_CHILD, "depth_um": 30.0, "resolution": 4096, "cells_per_mm2": (3.1, 0.6)},
}


def make_preset(name: str) -> Project:
    if name in CALIBRATIONS:
        c = CALIBRATIONS[name]
        arm = make_preset("arm")
        return arm.replace(projection=arm.projection.replace(kind="cylindrical", resolution=c["resolution"]),
                           furrows=arm.furrows.replace(method="surface", units="mm", scale=1.0,
                                                       spacing_mm=c["spacing_mm"], depth_um=c["depth_um"],
                                                       relief_um=200.0))
    mesh = load_part(name)
    shading = ShadingParams(lighting="blinn", melanin=0.2, blood=0.5, specular=0.2, shininess=100.0)
    interp = InterpolationParams()
    if name == "hand":
        edits, proj, scale = _hand(mesh), ProjectionParams(kind="atlas", axis=(0, 0, 1)), 1.1
    elif name == "foot":
        edits, proj, scale = _foot(mesh), ProjectionParams(kind="atlas", axis=(0, 1, 0)), 1.0
    elif name == "arm":
        edits, proj, scale = _arm(mesh), ProjectionParams(kind="atlas", axis=(0, 1, 0)), 0.8
        # its nine edits stand 60 mm apart along the arm and 70 mm around it: a reach that spans them
        interp = InterpolationParams(reach_mm=ARM_REACH_MM)
    else:
        raise ValueError(f"no preset recipe for {name!r}")
    cons = [constraint_from_tangent(mesh, v, d1, d2) for v, d1, d2 in edits]
    cons = [c.__class__(vertex=c.vertex, d1=tuple(round(x, 6) for x in c.d1), d2=tuple(round(x, 6) for x in c.d2),
                        weight=1.0) for c in cons]
    return Project(part=name, projection=proj, interpolation=interp,
                   furrows=FurrowParams(scale=scale, noise=0.0, bump=0.5), shading=shading, constraints=tuple(cons))


def write_presets() -> list[Path]:
    return [save_project(make_preset(n), preset_path(n)) for n in PRESETS]


if __name__ == "__main__":
    for p in write_presets():
        print(p)
