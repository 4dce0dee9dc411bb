"""BLAS (OpenBLAS) on one thread inside skinviz's own computations, and only there.

The C core runs its own threads on the cores (a field's trace beside its drawing, two fields,
bands of rows). OpenBLAS keeps its threads spinning for about 0.1 s after every call that used
them (the field solve before a generate), on the very core the second C thread needs: on two cores
a preview of the hand after a drag took 105 ms instead of 62. skinviz's own BLAS calls are small
(systems of a few hundred unknowns) and gain nothing from threads; the thread count also changes
their rounding (1e-14), so one count for every skinviz computation keeps its results the same
whatever the rest of the process does.

``import skinviz`` changes nothing: neither the environment nor any library's thread pool. The
computations that call BLAS (the field interpolation, the projection, the wrinkle generators,
every stage of :class:`~skinviz.pipeline.Pipeline`) run inside :func:`single_blas`, which limits
the BLAS libraries to :func:`blas_threads` threads (threadpoolctl) and puts the previous limits
back when the outermost such call returns. A user's ``OPENBLAS_NUM_THREADS``
is respected (it is the count used inside). While a skinviz computation runs on one thread, BLAS
calls of other threads of the process see the same limit (a thread pool's size is per process).
"""
from __future__ import annotations

import functools
import os
import threading
from contextlib import contextmanager
from typing import Any, Callable, Iterator, TypeVar

ENV = "OPENBLAS_NUM_THREADS"

_F = TypeVar("_F", bound=Callable[..., Any])
_lock = threading.Lock()
_depth = 0
_state: Any = None


def blas_threads() -> int:
    """The thread count skinviz gives BLAS: ``OPENBLAS_NUM_THREADS`` when it is a positive integer, else 1."""
    try:
        n = int(os.environ.get(ENV, "1"))
    except ValueError:
        return 1
    return n if n >= 1 else 1


@contextmanager
def single_blas() -> Iterator[None]:
    """Run the body with every BLAS library on :func:`blas_threads` threads.

    Re-entrant and thread-safe: the outermost of nested or concurrent uses sets the limit, the last
    to leave restores what was there before. A BLAS library first loaded inside (SciPy's, by a
    solve that imports it) starts on the same count (``OPENBLAS_NUM_THREADS`` is set while inside
    when the user has not set it) and gets the count the libraries loaded before had once all
    have left.

    Examples
    --------
    >>> from skinviz.blas import single_blas
    >>> with single_blas():          # doctest: +SKIP
    ...     fields = interpolator.solve(constraints)
    """
    global _depth, _state
    with _lock:
        if _depth == 0:
            _state = _limit()
        _depth += 1
    try:
        yield
    finally:
        with _lock:
            _depth -= 1
            if _depth == 0:
                state, _state = _state, None
                _restore(state)


def _limit() -> tuple[Any, dict[str, int], str | None]:
    from threadpoolctl import ThreadpoolController

    n = blas_threads()
    controller = ThreadpoolController().select(user_api="blas")
    original = {lib.filepath: lib.num_threads for lib in controller.lib_controllers}
    env = os.environ.get(ENV)
    if env is None:
        os.environ[ENV] = str(n)
    return controller.limit(limits=n), original, env


def _restore(state: tuple[Any, dict[str, int], str | None]) -> None:
    from threadpoolctl import ThreadpoolController

    limiter, original, env = state
    if env is None:
        os.environ.pop(ENV, None)
    limiter.restore_original_limits()
    if original:
        count = max(original.values())
        for lib in ThreadpoolController().select(user_api="blas").lib_controllers:
            if lib.filepath not in original and lib.num_threads != count:
                lib.set_num_threads(count)


def blas_limited(func: _F) -> _F:
    """Decorator: ``func`` runs inside :func:`single_blas`."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        with single_blas():
            return func(*args, **kwargs)

    return wrapper  # type: ignore[return-value]
