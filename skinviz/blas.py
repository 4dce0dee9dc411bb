"""NumPy's and SciPy's BLAS (OpenBLAS) on one thread.

The C core runs its own threads on the cores (a field's trace beside its drawing, two fields,
bands of rows). OpenBLAS keeps its threads spinning for about 0.1 s after every call that used
them (the field solve before a generate), on the very core the second C thread needs: on two cores
a preview of the hand after a drag took 105 ms instead of 62. skinviz's own BLAS calls are small
(systems of a few hundred unknowns) and gain nothing from threads; the thread count also changes
their rounding (1e-14), so one count for the whole process keeps results the same whatever ran
first.

``import skinviz`` sets ``OPENBLAS_NUM_THREADS=1`` unless it is set already (it takes effect for
libraries loaded afterwards), and :func:`limit_blas` applies the same count to those loaded
before (``import numpy`` ahead of ``import skinviz``); the generators call it too. A user's own
``OPENBLAS_NUM_THREADS`` is respected.
"""
from __future__ import annotations

import os

ENV = "OPENBLAS_NUM_THREADS"


def blas_threads() -> int:
    """The thread count skinviz gives BLAS: ``OPENBLAS_NUM_THREADS`` when it is a positive integer, else 1."""
    try:
        n = int(os.environ.get(ENV, "1"))
    except ValueError:
        return 1
    return n if n >= 1 else 1


def limit_blas() -> None:
    """Apply :func:`blas_threads` to every BLAS library loaded in this process now."""
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=blas_threads(), user_api="blas")
