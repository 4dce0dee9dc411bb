"""Tiny synthetic meshes shared by the tests."""
import numpy as np


def grid_mesh(n=5, size=1.0, z=None):
    """A flat (n x n)-vertex grid in the xy plane, two triangles per cell, counter-clockwise."""
    xs = np.linspace(0.0, size, n)
    X, Y = np.meshgrid(xs, xs)
    V = np.column_stack([X.ravel(), Y.ravel(), np.zeros(n * n) if z is None else z(X.ravel(), Y.ravel())])
    F = []
    for i in range(n - 1):
        for j in range(n - 1):
            a, b, c, d = i * n + j, i * n + j + 1, (i + 1) * n + j + 1, (i + 1) * n + j
            F += [(a, b, c), (a, c, d)]
    return V, np.array(F)
