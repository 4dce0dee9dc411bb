"""Clean, planar cut ends for the bundled body-part meshes (``python -m skinviz.geometry.recut``).

The parts were cut from the MakeHuman body by keeping whole faces on one side of each joint's
plane, so each open end was a sawtooth of notches 3 to 12 mm (the foot's ankle: 20 mm) deep with
sliver triangles along it. This module re-cuts every boundary loop of a part:

1. **The cut's plane.** A plane fitted (least squares) to the loop's outer 60 % of vertices, the
   tips of the teeth, which lie on the original cut plane; its normal points out of the part.
2. **Placed inside the ragged zone.** The plane is moved inwards past the loop's deepest notch
   plus :data:`MARGIN_MM`, so that no old boundary vertex survives.
3. **Snapped.** Of each edge that crosses the plane, an end nearer the plane than
   :data:`SNAP_FRACTION` of the edge slides along that edge onto the plane (so it stays on the
   surface; a removed end is then kept), so that no crossing lands next to a vertex.
4. **Split exactly.** The triangles that cross are clipped to the part's side of the plane; a
   crossing edge gets one new vertex (shared by its two triangles), a clipped quad is split along
   the diagonal that gives the larger smallest angle. Only the surface connected to the old loop
   on the far side of the plane is removed, so nothing else the plane passes through is touched.
5. **Merged.** A new boundary edge shorter than :data:`MERGE_FRACTION` of the loop's median edge
   is collapsed to its midpoint (on the plane) where that keeps the mesh manifold, flips nothing
   and makes no angle smaller.

Each loop then lies in its plane (to the float32 precision of the PLY file), its turning angles are
those of a plane section of the smooth surface, and the triangles beside it are the crossed
triangles' pieces. Vertices not moved keep their order (the new vertices follow them), so an old
vertex index maps to a new one by :func:`recut_part`'s ``old_to_new``. The frame is then restored
by a translation only (the axes are unchanged): see :data:`FRAMES`.

Running it again on its own output changes nothing: a loop that is already planar (within
:data:`PLANAR_TOL_MM`) is left as it is, and the frame translation is then zero.
"""
from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from skinviz.geometry.mesh import PARTS, part_path, read_mesh_arrays

#: How far inside the deepest notch of the old loop the new cut is placed (mm).
MARGIN_MM = 1.0
#: An end of a crossing edge nearer the plane than this fraction of the edge is snapped onto it.
SNAP_FRACTION = 0.3
#: A new boundary edge shorter than this fraction of the loop's median edge is merged away.
MERGE_FRACTION = 0.4
#: A loop whose vertices all lie within this distance of its plane is already clean (mm).
PLANAR_TOL_MM = 0.01
#: Fraction of a loop's vertices (the outermost) that the cut plane is fitted to.
TIP_FRACTION = 0.6

#: How each part's frame is restored after the cut, by a translation only:
#: ``"centre"``: the origin at the (only) cut's centre; ``"axis"``: the origin midway between the
#: two cuts' centres (the Y axis through both, to within the recut's tilt); ``"base"``: y = 0 at the
#: lowest point of the cut; ``None``: the frame does not depend on the cut (the foot: sole at y = 0).
FRAMES = {"hand": "centre", "foot": None, "arm": "axis", "leg": "axis", "head": "base"}


@dataclass(frozen=True)
class Cut:
    """One planar cut: ``point`` on the plane and unit ``normal`` pointing out of the part (mm)."""

    point: np.ndarray
    normal: np.ndarray

    def signed(self, V: np.ndarray) -> np.ndarray:
        """(nV,) signed distances of ``V`` from the plane, positive on the removed side."""
        return (V - self.point) @ self.normal


def boundary_loops(F: np.ndarray) -> list[np.ndarray]:
    """The mesh's boundary loops, each an (n,) array of vertex indices in order."""
    import igl

    return [np.asarray(loop, dtype=np.int64) for loop in igl.boundary_loop_all(np.asarray(F, dtype=np.int64))]


def loop_centre(P: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Area centroid of the closed planar polygon ``P`` (n, 3) with unit ``normal``."""
    o = P.mean(axis=0)
    a, b = P - o, np.roll(P, -1, axis=0) - o
    w = np.cross(a, b) @ normal
    if abs(w.sum()) < 1e-12:
        return o
    return o + ((a + b) / 3.0 * w[:, None]).sum(axis=0) / w.sum()


def fit_cut(V: np.ndarray, loop: np.ndarray) -> tuple[Cut, float]:
    """The plane of the teeth's tips of ``loop`` (its normal out of the mesh ``V``) and how far (mm)
    the loop strays from it (its deepest notch)."""
    P = V[loop]
    use = np.ones(len(P), dtype=bool)
    for _ in range(3):
        c = P[use].mean(axis=0)
        n = np.linalg.svd(P[use] - c)[2][2]
        if (V.mean(axis=0) - c) @ n > 0:
            n = -n
        s = (P - c) @ n
        use = s >= np.quantile(s, 1.0 - TIP_FRACTION)
    c = P[use].mean(axis=0)
    s = (P - c) @ n
    return Cut(point=c, normal=n), float(max(0.0, -s.min(), s.max()))


def _removed_region(F: np.ndarray, s: np.ndarray, seeds: np.ndarray) -> np.ndarray:
    """(nV,) bool: the vertices with ``s > 0`` joined to ``seeds`` by edges between such vertices."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    E = E[(s[E[:, 0]] > 0) & (s[E[:, 1]] > 0)]
    n = len(s)
    A = sp.coo_matrix((np.ones(len(E)), (E[:, 0], E[:, 1])), shape=(n, n))
    _, label = connected_components(A, directed=False)
    out = np.isin(label, np.unique(label[seeds[s[seeds] > 0]]))
    return out & (s > 0)


def cut_mesh(V: np.ndarray, F: np.ndarray, cut: Cut, seeds: np.ndarray):
    """Remove the surface on the far side of ``cut`` that is joined to the vertices ``seeds``.

    Parameters
    ----------
    V : (nV, 3) float64
    F : (nF, 3) int64, counter-clockwise seen from outside
    cut : Cut
    seeds : (k,) int64
        Vertices on the removed side (the old boundary loop).

    Returns
    -------
    V2 : (nV2, 3) float64
        The kept vertices in their old order (snapped ones moved onto the plane), then the new
        vertices on crossing edges.
    F2 : (nF2, 3) int64
    old_to_new : (nV,) int64
        Each old vertex's index in ``V2``, -1 where it was removed.
    """
    V = np.array(V, dtype=np.float64)
    s = cut.signed(V)
    removed = _removed_region(F, s, seeds)
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    for _ in range(10):   # snap the ends of crossing edges that lie next to the plane
        cross = E[removed[E[:, 1]] & ~removed[E[:, 0]]]   # (kept, removed), each edge once per face
        a, b = cross[:, 0], cross[:, 1]
        t = s[a] / (s[a] - s[b])   # from the kept end; s[a] <= 0 < s[b]
        near_a = (t < SNAP_FRACTION) & (s[a] < 0)
        near_b = t > 1.0 - SNAP_FRACTION
        if not (near_a.any() or near_b.any()):
            break
        # each snapped vertex slides along its crossing edge whose crossing is nearest it, so that it
        # stays on the surface
        for ends, near, nearest in ((a, near_a, np.argmin), (b, near_b, np.argmax)):
            for i in np.unique(ends[near]):
                k = np.flatnonzero(ends == i)
                k = k[nearest(t[k])]
                V[i] = V[a[k]] + t[k] * (V[b[k]] - V[a[k]])
        snapped = np.unique(np.concatenate([a[near_a], b[near_b]]))
        s[snapped] = 0.0
        removed[b[near_b]] = False
    keep_v = ~removed
    old_to_new = np.full(len(V), -1, dtype=np.int64)
    old_to_new[keep_v] = np.arange(int(keep_v.sum()))
    new_pts: list[np.ndarray] = []
    on_edge: dict[tuple[int, int], int] = {}

    def crossing(i: int, j: int) -> int:   # i kept with s < 0, j removed
        key = (i, j)
        if key not in on_edge:
            t = s[i] / (s[i] - s[j])
            new_pts.append(V[i] + t * (V[j] - V[i]))
            on_edge[key] = int(keep_v.sum()) + len(new_pts) - 1
        return on_edge[key]

    faces = [old_to_new[F[~removed[F].any(axis=1)]]]
    pieces = []
    for f in F[removed[F].any(axis=1)]:
        poly = []
        for k in range(3):
            u, w = int(f[k]), int(f[(k + 1) % 3])
            if not removed[u]:
                poly.append(old_to_new[u])
                if removed[w] and s[u] < 0:
                    poly.append(crossing(u, w))
            elif not removed[w] and s[w] < 0:
                poly.append(crossing(w, u))
        if len(poly) >= 3:   # fewer: the face only touched the plane
            pieces.append(poly)
    V2 = np.concatenate([V[keep_v], np.array(new_pts).reshape(-1, 3)])
    for poly in pieces:
        if len(poly) == 3:
            faces.append(np.array([poly]))
            continue
        p0, p1, p2, p3 = poly
        split_a = np.array([[p0, p1, p2], [p0, p2, p3]])
        split_b = np.array([[p0, p1, p3], [p1, p2, p3]])
        better = _face_angles(V2, split_a).min() >= _face_angles(V2, split_b).min()
        faces.append(split_a if better else split_b)
    return V2, np.concatenate(faces).astype(np.int64), old_to_new


def _face_angles(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """(nF,) smallest interior angle (radians) of each triangle; 0 for a degenerate one."""
    T = V[F]
    out = np.full(len(F), np.pi)
    for i in range(3):
        u, w = T[:, (i + 1) % 3] - T[:, i], T[:, (i + 2) % 3] - T[:, i]
        nn = np.linalg.norm(u, axis=1) * np.linalg.norm(w, axis=1)
        c = np.where(nn > 0, np.einsum("ij,ij->i", u, w) / np.where(nn > 0, nn, 1.0), 1.0)
        out = np.minimum(out, np.arccos(np.clip(c, -1.0, 1.0)))
    return out


def merge_short_edges(V: np.ndarray, F: np.ndarray, loop: np.ndarray):
    """Merge the ends of the boundary edges of ``loop`` shorter than :data:`MERGE_FRACTION` of its
    median edge into their midpoint (on the plane), shortest first, where the merge keeps the mesh
    manifold (the two ends share only the edge's one triangle), flips no triangle and does not
    make the smallest angle round the ends any smaller.

    Returns ``(V, F, merged)``: ``F`` without the collapsed triangles, ``merged`` a dict of each
    vertex merged away to the vertex it was merged into (it is then unreferenced).
    """
    V = V.copy()
    F = F.copy()
    merged: dict[int, int] = {}
    loop = [int(i) for i in loop]
    while len(loop) > 3:
        P = V[loop]
        length = np.linalg.norm(np.roll(P, -1, axis=0) - P, axis=1)
        limit = MERGE_FRACTION * float(np.median(length))
        done = False
        for k in np.argsort(length):
            if length[k] >= limit:
                break
            u, v = loop[k], loop[(k + 1) % len(loop)]
            around = np.flatnonzero((F == u).any(axis=1) | (F == v).any(axis=1))
            both = around[(F[around] == u).any(axis=1) & (F[around] == v).any(axis=1)]
            if len(both) != 1:
                continue
            w = int(F[both[0]][(F[both[0]] != u) & (F[both[0]] != v)][0])
            nu = set(F[around[(F[around] == u).any(axis=1)]].ravel()) - {u}
            nv = set(F[around[(F[around] == v).any(axis=1)]].ravel()) - {v}
            if nu & nv != {w}:
                continue
            rest = around[around != both[0]]
            G = F[rest].copy()
            G[G == v] = u
            W = V.copy()
            W[u] = 0.5 * (V[u] + V[v])
            before = np.cross(V[F[rest, 1]] - V[F[rest, 0]], V[F[rest, 2]] - V[F[rest, 0]])
            after = np.cross(W[G[:, 1]] - W[G[:, 0]], W[G[:, 2]] - W[G[:, 0]])
            if (np.einsum("ij,ij->i", before, after) <= 0).any():
                continue
            if _face_angles(W, G).min() < _face_angles(V, F[around]).min():
                continue
            V, F = W, np.delete(F, both[0], axis=0)
            F[F == v] = u
            merged[v] = u
            loop.pop((k + 1) % len(loop))
            done = True
            break
        if not done:
            break
    return V, F, merged


@dataclass(frozen=True)
class Recut:
    """A re-cut part: the new mesh, the old-to-new vertex map, the cuts (one per boundary loop, in
    the new frame), how many of them were made (the others were clean) and the frame shift."""

    V: np.ndarray
    F: np.ndarray
    old_to_new: np.ndarray
    cuts: tuple[Cut, ...]
    n_cut: int
    shift: np.ndarray


def recut_part(V: np.ndarray, F: np.ndarray, frame: str | None) -> Recut:
    """Re-cut every ragged boundary loop of ``(V, F)`` and restore the frame (see :data:`FRAMES`).

    Returns a :class:`Recut`; ``old_to_new[i]`` is old vertex ``i``'s index in the new mesh, -1
    where it was cut away. Loops already planar within :data:`PLANAR_TOL_MM` are kept as they are;
    when no loop was cut the frame is not moved either.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    old_to_new = np.arange(len(V))
    cuts, n_cut = [], 0
    for loop in [tuple(q) for q in boundary_loops(F)]:   # the loops of the mesh as read
        loop = old_to_new[np.array(loop)]
        cut, depth = fit_cut(V, loop)
        if depth > PLANAR_TOL_MM:
            cut = Cut(point=cut.point - (depth + MARGIN_MM) * cut.normal, normal=cut.normal)
            V, F, step = cut_mesh(V, F, cut, loop)
            n_cut += 1
            old_to_new = np.where(old_to_new >= 0, step[np.maximum(old_to_new, 0)], -1)
            new_loop = min(boundary_loops(F), key=lambda q: float(np.abs(cut.signed(V[q])).max()))
            V, F, merged = merge_short_edges(V, F, new_loop)
            used = np.zeros(len(V), dtype=bool)
            used[F.ravel()] = True
            for v, u in merged.items():   # a merged vertex is now the vertex it was merged into
                while u in merged:
                    u = merged[u]
                step = np.arange(len(V))
                step[v] = u
                old_to_new = np.where(old_to_new >= 0, step[np.maximum(old_to_new, 0)], -1)
            compact = np.cumsum(used) - 1
            compact[~used] = -1
            V, F = V[used], compact[F]
            old_to_new = np.where(old_to_new >= 0, compact[np.maximum(old_to_new, 0)], -1)
        cuts.append(cut)
    centres = []
    for loop in boundary_loops(F):
        cut = min(cuts, key=lambda c: abs(c.signed(V[loop]).mean()))
        centres.append(loop_centre(V[loop], cut.normal))
    if not n_cut:   # nothing was cut: the frame stays as it is (to the bit)
        shift = np.zeros(3)
    elif frame == "centre":
        shift = -centres[0]
    elif frame == "axis":
        shift = -(centres[0] + centres[1]) / 2.0
    elif frame == "base":
        shift = np.array([0.0, -V[:, 1].min(), 0.0])
    else:
        shift = np.zeros(3)
    cuts = tuple(Cut(point=c.point + shift, normal=c.normal) for c in cuts)
    return Recut(V=V + shift, F=F, old_to_new=old_to_new, cuts=cuts, n_cut=n_cut, shift=shift)


def write_ply(path: str | Path, V: np.ndarray, F: np.ndarray, comment: str = "") -> Path:
    """Write a binary little-endian PLY of float32 vertices and triangles (the bundled files' format)."""
    path = Path(path)
    head = ["ply", "format binary_little_endian 1.0"] + ([f"comment {comment}"] if comment else []) + [
        f"element vertex {len(V)}", "property float x", "property float y", "property float z",
        f"element face {len(F)}", "property list uchar int vertex_indices", "end_header"]
    rows = np.zeros(len(F), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    rows["n"], rows["i"] = 3, F
    from skinviz.atomic import atomic_write_bytes

    atomic_write_bytes(path, ("\n".join(head) + "\n").encode("ascii") + np.asarray(V, dtype="<f4").tobytes()
                       + rows.tobytes())
    return path


def main(argv: list[str] | None = None) -> int:
    """Re-cut the bundled parts named in ``argv`` (all by default), rewriting their PLY files."""
    names = argv or list(PARTS)
    for name in names:
        if name not in PARTS:
            print(f"unknown body part {name!r}; bundled parts are: {', '.join(PARTS)}", file=sys.stderr)
            return 2
    for name in names:
        path = part_path(name)
        V, F = read_mesh_arrays(path)
        r = recut_part(V, F, FRAMES[name])
        write_ply(path, r.V, r.F, comment="skinviz recut: planar cut ends (python -m skinviz.geometry.recut)")
        print(f"{path.name}: {len(V)} -> {len(r.V)} vertices, {len(F)} -> {len(r.F)} triangles,"
              f" {r.n_cut} of {len(r.cuts)} ends re-cut, frame shifted by {np.round(r.shift, 3).tolist()} mm")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
