"""Direction fields by parallel transport (the vector heat method, Sharp, Soliman and Crane 2019).

An edited vector is written in its vertex's tangent frame as a complex number and spread by one
short heat flow of the connection Laplacian (potpourri3d's, on the intrinsic Delaunay
triangulation): wherever it arrives, it keeps its angle to the surface's frame, as if carried
along the surface without turning. Around a cylinder a vector 30 degrees off the circumference
stays 30 degrees off the circumference, where an average of 3D vectors would cancel its
circumferential part.

Per mesh, :class:`TransportSolver` factorises ``M + t L_conn`` (vectors) and ``M + t L`` (their
weights and magnitudes) once; per newly edited vertex it solves once for that vertex's Green's
function (cached); per edit of a vector or a weight it only sums the cached columns, weighted by
the edit's ``lambda``.

Reach
    The heat time ``t = (reach / 3)^2`` and a background of the default field (below) with the
    density of one edit's Green's function at distance ``reach``: an edit's influence falls to
    half at ``reach`` mm along the surface and fades beyond, so one edit turns only its
    neighbourhood, never the whole mesh.
Default field
    Along the circumference of the mesh's long axis (its first principal axis), ``a x n`` at each
    vertex, smoothed by the same transport where ``a x n`` is short (the ends, where the normal
    runs along the axis), of magnitude 1 everywhere; the second field is the first turned by 90
    degrees. It is the field of a mesh with no edits and the background beyond the edits' reach.
Magnitudes
    Spread separately with the scalar weights (an average of directions that disagree would
    shorten the vectors); the transported direction is normalised.
Crossing angle
    Where the two fields' lines cross at less than ``min_crossing_deg`` (default 30 degrees), both
    are turned apart symmetrically about their bisector to that angle, so no region gets two
    nearly parallel families unless an edit sets them so (an edited vertex keeps its vectors).

The tangent frames are potpourri3d's, whose angles at a vertex are scaled so that its corners sum
to 360 degrees (180 on the boundary): on smooth meshes a few degrees at most, but at a sharp corner
of the boundary (a grid's corner, a cut's kink) transported directions turn by that scaling. A
mesh that is not manifold (an edge of three triangles) cannot carry transport: a clear error
names another method.
"""
from __future__ import annotations

import math

import numpy as np

from skinviz.geometry.mesh import Mesh, MeshError

_EPS = 1e-300
#: Reach over the Green's function's length scale sqrt(t).
_KAPPA = 3.0


def _bessel_k0(x: float) -> float:
    from scipy.special import k0

    return float(k0(x))


class TransportSolver:
    """Precomputed transport on one mesh; :meth:`solve` gives both fields for a set of edits.

    Parameters
    ----------
    mesh : Mesh
        The mesh (coordinates in mm).
    reach_mm : float
        Distance along the surface at which an edit's influence has fallen to half.
    min_crossing_deg : float
        Smallest angle between the two fields' lines away from edited vertices.
    """

    def __init__(self, mesh: Mesh, reach_mm: float = 40.0, min_crossing_deg: float = 30.0):
        import igl
        import potpourri3d as pp3d
        import scipy.sparse.linalg as sla

        self.mesh = mesh
        self.min_crossing = math.radians(min_crossing_deg)
        V = np.ascontiguousarray(mesh.V, dtype=np.float64)
        F = np.ascontiguousarray(mesh.F, dtype=np.int64)
        try:
            solver = pp3d.MeshVectorHeatSolver(V, F)
            self._X, self._Y, _ = (np.ascontiguousarray(b) for b in solver.get_tangent_frames())
            Lc = solver.get_connection_laplacian().tocsc()
        except (RuntimeError, ValueError) as exc:
            raise MeshError(
                f"{mesh.name}: parallel transport cannot be set up on this mesh ({exc}): repair the mesh"
                " or choose another interpolation method (--set interpolation.method=inverse_distance)"
            ) from exc
        M = igl.massmatrix(V, F, igl.MASSMATRIX_TYPE_VORONOI).tocsc()
        L = (-igl.cotmatrix(V, F)).tocsc()
        self.t = (reach_mm / _KAPPA) ** 2
        self._vec = sla.splu((M + self.t * Lc).tocsc())
        self._sca = sla.splu((M + self.t * L).tocsc())
        #: Density of the default field's background: one unit edit's planar Green's function
        #: ``K0(r / sqrt t) / (2 pi t)`` at ``r = reach``.
        self.beta = _bessel_k0(_KAPPA) / (2.0 * math.pi * self.t)
        self._green: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._stack_key = None
        self._stack = None
        self._default = self._default_field(M)
        self._default_rows = (np.ascontiguousarray(self._default.real), np.ascontiguousarray(self._default.imag))

    # -- frames -------------------------------------------------------------------------------
    def to_complex(self, d: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
        """(n, 3) tangent vectors at vertices ``rows`` (all when None) as (n,) complex numbers."""
        X = self._X if rows is None else self._X[rows]
        Y = self._Y if rows is None else self._Y[rows]
        return np.einsum("ij,ij->i", d, X) + 1j * np.einsum("ij,ij->i", d, Y)

    def to_3d(self, z: np.ndarray) -> np.ndarray:
        """(nV,) complex numbers in the vertex frames as (nV, 3) tangent vectors."""
        return z.real[:, None] * self._X + z.imag[:, None] * self._Y

    # -- default field ------------------------------------------------------------------------
    def _default_field(self, M) -> np.ndarray:
        """(nV,) unit complex d1 of the default field: along the long axis's circumference."""
        m = self.mesh
        P = m.V - m.V.mean(axis=0)
        _, _, vt = np.linalg.svd(P, full_matrices=False)
        a = vt[0] * (1.0 if vt[0][np.argmax(np.abs(vt[0]))] > 0 else -1.0)
        c = np.cross(np.broadcast_to(a, m.N.shape), m.N)
        z = self.to_complex(c)  # |z| = sin of the angle between the normal and the axis
        w = np.abs(z) ** 2
        s = self._vec.solve(M @ (z * w))  # weighted transport fills the ends
        k = self._sca.solve(M @ w)
        z = s / np.maximum(k, _EPS)
        n = np.abs(z)
        return np.where(n > 1e-9, z / np.maximum(n, 1e-300), 1.0 + 0j)

    def default_fields(self) -> tuple[np.ndarray, np.ndarray]:
        """(nV, 3) d1 and d2 of the default field, magnitude 1."""
        z = self._default
        return self.to_3d(z), self.to_3d(z * 1j)

    # -- solve --------------------------------------------------------------------------------
    def _columns(self, idx: np.ndarray) -> np.ndarray:
        """(3k, nV) rows: the real and imaginary parts of the edited vertices' vector Green's
        functions, then their scalar Green's functions."""
        key = tuple(idx.tolist())
        if key == self._stack_key:
            return self._stack
        missing = [v for v in dict.fromkeys(key) if v not in self._green]
        if missing:
            n = self.mesh.n_vertices
            E = np.zeros((n, len(missing)))
            E[missing, np.arange(len(missing))] = 1.0
            G = self._vec.solve(E.astype(np.complex128))
            S = self._sca.solve(E)
            for j, v in enumerate(missing):
                self._green[v] = (G[:, j], S[:, j])
        if len(self._green) > 4096:
            self._green = {v: self._green[v] for v in key}
        H = np.empty((3 * len(key), self.mesh.n_vertices))
        for j, v in enumerate(key):
            g, sc = self._green[v]
            H[j], H[len(key) + j], H[2 * len(key) + j] = g.real, g.imag, sc
        self._stack_key, self._stack = key, H
        return H

    def solve(self, idx: np.ndarray, D1: np.ndarray, D2: np.ndarray, lam: np.ndarray,
              covered: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Both fields for edits at vertices ``idx`` (k,) with vectors ``D1``, ``D2`` (k, 3) and
        weights ``lam`` (k,); ``covered`` (nV,) marks the vertices that the edits reach (their
        connected components); elsewhere the default field. Returns (nV, 3) ``d1``, ``d2``."""
        H = self._columns(idx)
        k = idx.size
        z = np.column_stack([self.to_complex(D1, idx), self.to_complex(D2, idx)])  # (k, 2)
        mag = np.abs(z)
        c = lam[:, None] * z / np.where(mag > 0, mag, 1.0)  # lambda times the unit vectors
        zb = self._default[idx]
        # the background is a line field: its sign follows the edits'
        sgn = np.where(np.sum((c * np.conj(np.column_stack([zb, zb * 1j]))).real * mag, axis=0) >= 0, 1.0, -1.0)
        r = z[:, 1] * np.conj(z[:, 0])  # each edit's own crossing: an edit crossing at less keeps it nearby
        own = np.where(np.abs(r) > 0, np.abs(np.angle(r * np.where(r.real < 0, -1.0, 1.0))), self.min_crossing)
        own = np.minimum(own, self.min_crossing)
        lower = bool((own < self.min_crossing).any())  # else the minimum is the same everywhere
        C = np.zeros((8 if lower else 7, 3 * k))
        for f in range(2):  # Re and Im of sum_j G_j c_j from the real and imaginary rows
            C[2 * f, :k], C[2 * f, k:2 * k] = c[:, f].real, -c[:, f].imag
            C[2 * f + 1, :k], C[2 * f + 1, k:2 * k] = c[:, f].imag, c[:, f].real
        C[4, 2 * k:], C[5, 2 * k:], C[6, 2 * k:] = lam, lam * mag[:, 0], lam * mag[:, 1]
        if lower:
            C[7, 2 * k:] = lam * own
        R = C @ H  # (7 or 8, nV)
        b = self.beta
        wsum = R[4] + b
        br, bi = self._default_rows
        # d1's background is the default d1, d2's the default turned by 90 degrees
        x1, y1 = R[0] + b * sgn[0] * br, R[1] + b * sgn[0] * bi
        x2, y2 = R[2] - b * sgn[1] * bi, R[3] + b * sgn[1] * br
        for x, y, fx, fy in ((x1, y1, sgn[0] * br, sgn[0] * bi), (x2, y2, -sgn[1] * bi, sgn[1] * br)):
            n = np.hypot(x, y)
            gone = n <= 1e-12 * wsum  # contributions cancel: the background's direction
            if gone.any():
                x[gone], y[gone] = fx[gone], fy[gone]
                n[gone] = 1.0
            x /= n
            y /= n
        if self.min_crossing > 0:
            phi = (R[7] + b * self.min_crossing) / wsum if lower else self.min_crossing
            self._keep_crossing(x1, y1, x2, y2, phi)
        X, Y = self._X, self._Y
        out = []
        for x, y, row in ((x1, y1, R[5]), (x2, y2, R[6])):
            m = (row + b) / wsum
            d = X * (x * m)[:, None]
            d += Y * (y * m)[:, None]
            out.append(d)
        d1, d2 = out
        if not covered.all():
            b1, b2 = self.default_fields()
            d1 = np.where(covered[:, None], d1, b1)
            d2 = np.where(covered[:, None], d2, b2)
        return d1, d2

    @staticmethod
    def _keep_crossing(x1, y1, x2, y2, phi) -> None:
        """Turn the unit vectors ``(x1, y1)``, ``(x2, y2)`` (nV,) apart about their bisector, in
        place, where their lines cross at less than ``phi`` (nV,) or (scalar) radians."""
        low = np.abs(x1 * y2 - y1 * x2) < np.sin(phi) - 1e-12
        if not low.any():
            return
        u1 = x1[low] + 1j * y1[low]
        u2 = x2[low] + 1j * y2[low]
        ph = phi[low] if np.ndim(phi) else phi
        r = u2 * np.conj(u1)
        s = np.where(r.real < 0, -1.0, 1.0)  # d2 as the line nearer d1
        delta = np.angle(r * s)  # signed angle from d1 to that line, in (-pi/2, pi/2]
        sig = np.where(delta >= 0, 1.0, -1.0)
        mid = u1 * np.exp(0.5j * delta)
        u1 = mid * np.exp(-0.5j * ph * sig)
        u2 = s * mid * np.exp(0.5j * ph * sig)
        x1[low], y1[low], x2[low], y2[low] = u1.real, u1.imag, u2.real, u2.imag
