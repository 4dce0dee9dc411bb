"""The two direction fields over a mesh (thesis sec. 3.1).

The user edits both vectors at a few vertices (:class:`Constraint`: direction and magnitude 0 to 2,
weight lambda 0 to 10); the rest are interpolated by one of five methods:

``transport`` (the default)
    Parallel transport by the vector heat method (:mod:`skinviz.geometry.transport`): an edited
    vector keeps its angle to the surface's frame wherever it spreads, so a vector 30 degrees off
    a limb's circumference stays so all round the limb. Each edit reaches
    ``InterpolationParams.reach_mm`` along the surface; beyond, and on a mesh with no edits, the
    default field runs along the circumference of the mesh's long axis (magnitude 1, never
    vanishing), and the two fields' lines cross at no less than ``min_crossing_deg``. Weights
    lambda scale each edit's pull. A vector edit costs a sum of cached solves; a newly edited
    vertex, two sparse back-substitutions.

``inverse_distance``  (the thesis, eq. 3.1)
    ``d(v) = sum w_i d(v_i) / sum w_i`` with ``w_i = lambda_i / |p(v) - p(v_i)|``. Predictable and
    the fastest (no precompute): the right choice on convex-ish parts (forearm, leg, the back of the
    hand) and when the user wants the thesis's behaviour. Its weakness is that Euclidean distance
    leaks across gaps: a vector edited on one finger pulls the neighbouring finger.
``geodesic_heat``
    The same weights over geodesic distance, computed with libigl's heat method (Crane et al.
    2013). The factorisation is precomputed once per mesh (:class:`FieldInterpolator`); each new
    edited vertex costs one heat solve, cached, so that re-solving after a vector edit is only the
    weighted average. The choice for parts with fingers or toes.
``geodesic_exact``
    Exact polyhedral geodesics (libigl, MMP); slower per new vertex, for reference and for small
    meshes where heat-method smoothing of the distance is unwanted.
``harmonic``
    Cotangent-Laplacian harmonic interpolation with the edited vertices as Dirichlet values: the
    smoothest field (no cusps at the edited vertices that ``1/d`` weights produce, no
    far-away influence), intrinsic to the surface like the geodesic options. Weights lambda are
    not used (a harmonic interpolant has none); lambda = 0 still keeps the vertex's own vectors.
    The choice when the field must be smooth, e.g. for rendering close-ups.

With the other four methods the fields of a mesh with no edits are the thesis's: ``d1`` is
``(0, 1, 0)`` projected onto each vertex's tangent plane and ``d2 = d1 x n`` (:func:`initial_fields`).
Beyond the thesis, by default the interpolated vector is projected back onto the vertex's tangent
plane (an average of tangent vectors at other vertices is not tangent here), and its magnitude is
interpolated separately with the same weights (averaging vectors that disagree in direction would
otherwise shorten them). ``InterpolationParams(tangent_projection=False)`` gives the thesis's raw
weighted average. A constrained vertex always keeps its vectors exactly.
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from skinviz.blas import blas_limited
from skinviz.errors import warn_user
from skinviz.geometry.mesh import Mesh, MeshError, MeshWarning
from skinviz.params import MAGNITUDE_RANGE, WEIGHT_RANGE, InterpolationParams, ParameterError, check_range

_EPS = 1e-12


@dataclass(frozen=True)
class Constraint:
    """The user's edit at one vertex: both direction vectors and the weight lambda.

    ``d1`` and ``d2`` are 3D vectors (model coordinates) of magnitude 0 to 2; ``weight`` is
    lambda of eq. 3.1, 0 to 10 (default 1).
    """

    vertex: int
    d1: tuple[float, float, float]
    d2: tuple[float, float, float]
    weight: float = 1.0

    def __post_init__(self) -> None:
        if isinstance(self.vertex, bool) or not isinstance(self.vertex, (int, np.integer)) or self.vertex < 0:
            raise ParameterError(f"Constraint.vertex = {self.vertex!r} must be a non-negative integer vertex index")
        object.__setattr__(self, "vertex", int(self.vertex))
        for name in ("d1", "d2"):
            v = getattr(self, name)
            try:
                t = tuple(float(c) for c in v)
            except (TypeError, ValueError):
                raise ParameterError(
                    f"Constraint.{name} at vertex {self.vertex} = {v!r} must be three numbers") from None
            if len(t) != 3 or not all(math.isfinite(c) for c in t):
                raise ParameterError(f"Constraint.{name} at vertex {self.vertex} = {v!r} must be three finite numbers")
            check_range(f"Constraint(vertex={self.vertex})", f"|{name}|", math.hypot(*t), *MAGNITUDE_RANGE)
            object.__setattr__(self, name, t)
        check_range(f"Constraint(vertex={self.vertex})", "weight", self.weight, *WEIGHT_RANGE)
        object.__setattr__(self, "weight", float(self.weight))


@dataclass(frozen=True, eq=False)
class DirectionFields:
    """Both fields at every vertex: ``d1``, ``d2`` are (nV, 3) float64 tangent vectors."""

    d1: np.ndarray
    d2: np.ndarray

    @property
    def m1(self) -> np.ndarray:
        return np.linalg.norm(self.d1, axis=1)

    @property
    def m2(self) -> np.ndarray:
        return np.linalg.norm(self.d2, axis=1)


def tangent_project(d: np.ndarray, N: np.ndarray) -> np.ndarray:
    """(n, 3) vectors ``d`` minus their components along the unit normals ``N``."""
    return d - np.einsum("ij,ij->i", d, N)[:, None] * N


def exact_geodesic_raw(V: np.ndarray, F: np.ndarray, v: int) -> np.ndarray:
    """libigl's exact geodesic distance from vertex ``v`` to every vertex (a plain function of
    arrays, so that a process pool can run it)."""
    import igl

    vt = np.arange(V.shape[0], dtype=np.int64)
    return np.asarray(
        igl.exact_geodesic(V, F, np.array([int(v)], dtype=np.int64), np.zeros(0, dtype=np.int64), vt,
                           np.zeros(0, dtype=np.int64)),
        dtype=np.float64,
    ).ravel()


def initial_fields(mesh: Mesh) -> DirectionFields:
    """The thesis's initial fields: ``d1 = P_n (0,1,0)``, ``d2 = d1 x n`` (Figure 3.3)."""
    y = np.broadcast_to(np.array([0.0, 1.0, 0.0]), mesh.V.shape)
    d1 = tangent_project(np.ascontiguousarray(y), mesh.N)
    d2 = np.cross(d1, mesh.N)
    return DirectionFields(d1=np.ascontiguousarray(d1), d2=np.ascontiguousarray(d2))


def check_constraints(mesh: Mesh, constraints: Iterable[Constraint]) -> list[Constraint]:
    """Validate vertex indices and reject two constraints on one vertex."""
    out, seen = [], set()
    for c in constraints:
        if not isinstance(c, Constraint):
            raise ParameterError(f"expected a Constraint, got {type(c).__name__}")
        if c.vertex >= mesh.n_vertices:
            raise ParameterError(
                f"Constraint.vertex = {c.vertex} is past the mesh's {mesh.n_vertices} vertices "
                f"(valid 0..{mesh.n_vertices - 1})"
            )
        if c.vertex in seen:
            raise ParameterError(f"two constraints on vertex {c.vertex}; keep one")
        seen.add(c.vertex)
        out.append(c)
    return out


class FieldInterpolator:
    """Precompute once per mesh and method, then :meth:`solve` after every edit.

    Geodesic methods keep the distance from every edited vertex seen so far, so that an edit of a
    vector (or weight) re-solves with no new distance computation, and a newly edited vertex costs
    one heat solve. ``harmonic`` keeps the factorisation for the current set of edited vertices.
    """

    @blas_limited
    def __init__(self, mesh: Mesh, params: InterpolationParams = InterpolationParams()):
        self.mesh = mesh
        self.params = params
        self._dist: dict[int, np.ndarray] = {}
        #: For ``geodesic_exact``: an executor (``concurrent.futures``, e.g. a process pool) whose
        #: ``map`` computes :func:`exact_geodesic_raw`. libigl's exact geodesic holds the GIL for
        #: over a second per source, so a GUI runs it in other processes (``None``: here).
        self.executor = None
        self._centred = None
        self._sqnorm = None
        self._inv = None
        self._heat = None
        self._components = None
        self._harmonic_key = None
        self._harmonic_solve = None
        self._harmonic_free = None
        self._initial = initial_fields(mesh)
        self._transport = None
        self._covered = None
        if params.method == "transport":
            from skinviz.geometry.transport import TransportSolver

            try:
                self._transport = TransportSolver(mesh, params.reach_mm, params.min_crossing_deg)
            except MeshError as exc:  # a mesh from elsewhere that is not manifold: still usable
                warn_user(f"{exc}; its fields are interpolated by inverse distance (eq. 3.1) instead", MeshWarning)
                params = self.params = params.replace(method="inverse_distance")
            else:
                self._initial = DirectionFields(*(np.ascontiguousarray(d) for d in self._transport.default_fields()))
        if params.method == "geodesic_heat":
            import igl

            self._heat = igl.HeatGeodesicsData()
            t = params.heat_time * mesh.mean_edge_length() ** 2
            igl.heat_geodesics_precompute(mesh.V, mesh.F, t, self._heat)
        if params.method in ("transport", "geodesic_heat", "geodesic_exact", "harmonic"):
            self._components = vertex_components(mesh)

    # -- distances ----------------------------------------------------------------------------
    @blas_limited
    def distances(self, vertices: Sequence[int]) -> np.ndarray:
        """(nV, k) distance from every vertex to each of ``vertices`` (per the method).

        Columns are cached per vertex: an edit of a vector or weight needs no new distances.
        """
        V = self.mesh.V
        vs = [int(v) for v in vertices]
        missing = [v for v in dict.fromkeys(vs) if v not in self._dist]
        if missing and self.params.method == "inverse_distance":
            # |a - b|^2 = |a|^2 + |b|^2 - 2 a.b through one BLAS product, on centred coordinates
            if self._centred is None:
                self._centred = V - V.mean(axis=0)
                self._sqnorm = np.einsum("ij,ij->i", self._centred, self._centred)
            C, sq = self._centred, self._sqnorm
            mi = np.array(missing, dtype=np.int64)
            d2 = sq[:, None] + sq[mi][None, :] - 2.0 * (C @ C[mi].T)
            np.maximum(d2, 0.0, out=d2)
            d2[mi, np.arange(mi.size)] = 0.0
            d = np.sqrt(d2, out=d2)
            for j, v in enumerate(missing):
                self._dist[v] = d[:, j]
        elif missing and self.params.method == "geodesic_exact" and self.executor is not None:
            m = self.mesh
            n = len(missing)
            raw = list(self.executor.map(exact_geodesic_raw, [m.V] * n, [m.F] * n, missing))
            for v, d in zip(missing, raw):
                self._dist[v] = self._finish_distance(d, v)
        else:
            for v in missing:
                self._dist[v] = self._geodesic_from(v)
        if len(self._dist) > 4096:  # bound the cache on long sessions: keep the vertices in use
            self._dist = {v: self._dist[v] for v in vs}
        return np.stack([self._dist[v] for v in vs], axis=1) if vs else np.zeros((V.shape[0], 0))

    def _geodesic_from(self, v: int) -> np.ndarray:
        import igl

        m = self.mesh
        if self.params.method == "geodesic_heat":
            d = np.asarray(igl.heat_geodesics_solve(self._heat, np.array([v], dtype=np.int64)), dtype=np.float64)
        else:
            d = exact_geodesic_raw(m.V, m.F, v)
        return self._finish_distance(d, v)

    def _finish_distance(self, d: np.ndarray, v: int) -> np.ndarray:
        d = np.where(np.isfinite(d), np.maximum(d, 0.0), np.inf)
        d[self._components != self._components[v]] = np.inf  # other pieces of the mesh: no influence
        d[v] = 0.0
        return d

    # -- solve --------------------------------------------------------------------------------
    @blas_limited
    def solve(self, constraints: Iterable[Constraint]) -> DirectionFields:
        """The interpolated fields for ``constraints`` (an empty list gives the initial fields)."""
        cons = check_constraints(self.mesh, constraints)
        if not cons:
            return self._initial
        idx = np.array([c.vertex for c in cons], dtype=np.int64)
        D1 = np.array([c.d1 for c in cons], dtype=np.float64)
        D2 = np.array([c.d2 for c in cons], dtype=np.float64)
        lam = np.array([c.weight for c in cons], dtype=np.float64)
        if self._transport is not None:
            return self._solve_transport(idx, D1, D2, lam)
        if self.params.method == "harmonic":
            v1, v2, mg1, mg2, covered = self._solve_harmonic(idx, D1, D2)
        else:
            v1, v2, mg1, mg2, covered = self._solve_weighted(idx, D1, D2, lam)
        out = []
        init = (self._initial.d1, self._initial.d2)
        full = covered.all()
        for k, (v, mg) in enumerate(((v1, mg1), (v2, mg2))):
            if self.params.tangent_projection:
                v = tangent_project(v, self.mesh.N)
                n = np.sqrt(np.einsum("ij,ij->i", v, v))
                v *= (np.where(n > _EPS, mg, 0.0) / np.maximum(n, _EPS))[:, None]
            if not full:
                v = np.where(covered[:, None], v, init[k])
            v[idx] = (D1, D2)[k]  # a constrained vertex keeps its vectors exactly
            out.append(np.ascontiguousarray(v))
        return DirectionFields(d1=out[0], d2=out[1])

    def _solve_transport(self, idx, D1, D2, lam):
        key = (tuple(idx.tolist()), tuple((lam > 0).tolist()))
        if self._covered is None or self._covered[0] != key:  # the pieces of the mesh that edits reach
            comps = self._components
            has = np.zeros(comps.max() + 1, dtype=bool)
            has[comps[idx[lam > 0]] if (lam > 0).any() else comps[idx]] = True
            self._covered = (key, has[comps])
        v1, v2 = self._transport.solve(idx, D1, D2, np.maximum(lam, _EPS), self._covered[1])
        v1[idx], v2[idx] = D1, D2  # a constrained vertex keeps its vectors exactly
        return DirectionFields(d1=np.ascontiguousarray(v1), d2=np.ascontiguousarray(v2))

    def _inverse_distances(self, idx):
        """``1 / d^p`` to the edited vertices, cached for the current set of edited vertices (an
        edit of a vector or a weight reuses it), with the rows at zero distance set apart."""
        key = tuple(idx.tolist())
        if self._inv is None or self._inv[0] != key:
            D = self.distances(idx)
            p = self.params.power
            exact = D <= 0.0
            with np.errstate(divide="ignore"):
                inv = 1.0 / (D if p == 1.0 else D**p)  # inf at D = 0, 0 at D = inf
            hit = np.flatnonzero(exact.any(axis=1))
            inv[hit] = 0.0
            self._inv = (key, inv, hit, exact[hit])
        return self._inv[1:]

    def _solve_weighted(self, idx, D1, D2, lam):
        inv, hit, exact_hit = self._inverse_distances(idx)
        W = inv * lam[None, :]  # eq. 3.1: w_i = lambda_i / |p(v) - p(v_i)|
        if hit.size:  # vertices at zero distance from a constraint (itself, duplicates): its vectors only
            W[hit] = exact_hit * np.maximum(lam[None, :], _EPS)
        s = W.sum(axis=1)
        covered = s > 0
        vals = np.column_stack([D1, D2, np.linalg.norm(D1, axis=1), np.linalg.norm(D2, axis=1)])
        R = (W @ vals) / np.where(covered, s, 1.0)[:, None]
        return R[:, 0:3], R[:, 3:6], R[:, 6], R[:, 7], covered

    def _solve_harmonic(self, idx, D1, D2):
        import scipy.sparse.linalg as sla

        m = self.mesh
        key = tuple(sorted(idx.tolist()))
        if key != self._harmonic_key:
            import igl

            L = -igl.cotmatrix(m.V, m.F).tocsr()  # positive semi-definite
            comps = self._components
            has = np.zeros(comps.max() + 1, dtype=bool)
            has[comps[idx]] = True
            free = np.flatnonzero(has[comps] & ~np.isin(np.arange(m.n_vertices), idx))
            self._harmonic_free = free
            self._harmonic_LUK = L[free][:, key]
            self._harmonic_order = np.array(key)
            self._harmonic_solve = sla.factorized(L[free][:, free].tocsc()) if free.size else None
            self._harmonic_covered = has[comps]
            self._harmonic_key = key
        order = np.argsort(idx)  # constraint rows in the factorisation's (sorted) vertex order
        known = np.column_stack([D1[order], D2[order], np.linalg.norm(D1[order], axis=1),
                                 np.linalg.norm(D2[order], axis=1)])
        X = np.zeros((m.n_vertices, 8))
        X[self._harmonic_order] = known
        free = self._harmonic_free
        if free.size:
            rhs = -(self._harmonic_LUK @ known)
            X[free] = np.column_stack([self._harmonic_solve(rhs[:, j]) for j in range(8)])
        return X[:, 0:3], X[:, 3:6], X[:, 6], X[:, 7], self._harmonic_covered.copy()


def vertex_components(mesh: Mesh) -> np.ndarray:
    """(nV,) connected-component label of each vertex."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    F = mesh.F
    i = np.concatenate([F[:, 0], F[:, 1], F[:, 2]])
    j = np.concatenate([F[:, 1], F[:, 2], F[:, 0]])
    A = coo_matrix((np.ones(i.size), (i, j)), shape=(mesh.n_vertices,) * 2)
    return connected_components(A, directed=False)[1]


def interpolate_fields(mesh: Mesh, constraints: Iterable[Constraint],
                       params: InterpolationParams = InterpolationParams()) -> DirectionFields:
    """One-shot interpolation (precompute and solve); keep a :class:`FieldInterpolator` to re-solve."""
    return FieldInterpolator(mesh, params).solve(constraints)


def constraint_from_tangent(mesh: Mesh, vertex: int, d1, d2, weight: float = 1.0) -> Constraint:
    """A :class:`Constraint` whose vectors are ``d1``, ``d2`` projected onto the vertex's tangent
    plane, keeping their magnitudes (how the GUI and the presets make edits)."""
    if not 0 <= vertex < mesh.n_vertices:
        raise ParameterError(f"vertex {vertex} is past the mesh's {mesh.n_vertices} vertices")
    n = mesh.N[vertex]
    out = []
    for d in (d1, d2):
        d = np.asarray(d, dtype=np.float64)
        m = float(np.linalg.norm(d))
        t = d - d.dot(n) * n
        tn = float(np.linalg.norm(t))
        out.append(tuple((t * (m / tn)).tolist()) if tn > _EPS else (0.0, 0.0, 0.0))
    return Constraint(vertex=int(vertex), d1=out[0], d2=out[1], weight=weight)
