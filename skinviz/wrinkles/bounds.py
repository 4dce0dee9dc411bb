"""Bounded, stoppable work for the furrow methods: the cancel flag, Ctrl-C, the memory estimate.

A :class:`CancelToken` is a one-element int32 buffer that the C core polls (the thesis rasterizer
before every seed and segment, the surface tracer every step); :func:`run_cancellable` runs a C
call so that Ctrl-C on the main thread sets it. :func:`estimate_bytes` counts every buffer a
generate holds (with ``write_formats``, also the writing of the maps: :func:`write_bytes`) and
:func:`check_memory` compares it with what the machine, the rlimits and the cgroup allow.
"""
from __future__ import annotations

import os
import threading
from typing import Any

import numpy as np

from skinviz.errors import SkinvizError
from skinviz.wrinkles import _furrows
from skinviz.wrinkles.prepared import MAX_SIDE

__all__ = ["CancelToken", "GenerateCancelled", "MemoryLimitError", "check_memory", "estimate_bytes",
           "run_cancellable", "write_bytes"]

#: Address space the writing of the maps takes whatever the grid: OpenImageIO's format plugins
#: (PNG, OpenEXR, TIFF), its thread pool and their buffers (measured: about 130 MiB).
WRITE_OVERHEAD_BYTES = 150 << 20


class MemoryLimitError(SkinvizError, MemoryError):
    """A grid that needs more memory than is available (the message states how much)."""


class GenerateCancelled(SkinvizError, InterruptedError):
    """A generate or a surface trace was stopped by its :class:`CancelToken` (or Ctrl-C); its
    outputs are discarded."""


class CancelToken:
    """A flag that stops a running generate from another thread (the app's Cancel, a sweep's
    timeout): the C core polls it before every seed and every segment, so a set token stops the
    rasterizer within about a millisecond. One token may serve many generates; :meth:`reset` it
    before reuse."""

    def __init__(self) -> None:
        #: The (1,) int32 buffer handed to the C core, which polls it.
        self.flag = np.zeros(1, dtype=np.int32)

    def cancel(self) -> None:
        self.flag[0] = 1

    def reset(self) -> None:
        self.flag[0] = 0

    @property
    def cancelled(self) -> bool:
        return bool(self.flag[0])


def run_cancellable(call, token: CancelToken):
    """Run ``call`` (a C call that polls ``token``); on the main thread it runs in a helper thread
    so that Ctrl-C (KeyboardInterrupt, which Python delivers only to the main thread, and only
    between bytecodes) sets the token and the call stops at once instead of at its end."""
    try:
        if threading.current_thread() is not threading.main_thread():
            return call()
        box: dict[str, Any] = {}

        def run() -> None:
            try:
                box["value"] = call()
            except BaseException as exc:  # noqa: BLE001 - handed to the caller below
                box["error"] = exc

        t = threading.Thread(target=run, name="skinviz-furrows", daemon=True)
        t.start()
        try:
            while t.is_alive():
                t.join(0.05)
        except KeyboardInterrupt:
            token.cancel()
            t.join()
            raise
        if "error" in box:
            raise box["error"]
        return box["value"]
    except _furrows.Cancelled as exc:
        raise GenerateCancelled("the generate was cancelled; nothing was written") from exc



def write_bytes(width: int, height: int, formats=("png", "exr")) -> int:
    """Bytes that writing a generate's maps (:func:`skinviz.imageio.write_maps`) adds to what the
    generate holds, for the height-field ``formats`` (normal maps are always written as PNG).

    Per texel: the tangent-space normal map, made when it is written (3 float32), the 16-bit
    image of one map being encoded (3 uint16; the float to integer conversion goes a block of rows
    at a time), 2 bytes for the encoders' row buffers, and with EXR or TIFF 6 more (the float
    writers' buffers); plus :data:`WRITE_OVERHEAD_BYTES`. Measured by ``tests/test_atomic.py``
    (the address space a 4096 x 4096 write adds: 384 MiB for PNG, 464 MiB with EXR; this gives
    470 and 566 MiB).
    """
    n = int(width) * int(height)
    fmts = {str(f).lower().lstrip(".") for f in formats}
    per = 12 + 6 + 2 + (6 if fmts & {"exr", "tif", "tiff"} else 0)
    return n * per + WRITE_OVERHEAD_BYTES


def estimate_bytes(width: int, height: int, *, normal_maps: int = 2, keep_fields: bool = False,
                   record_seeds: bool = False, threads: int = 2, generates: int = 2,
                   write_formats=None) -> int:
    """Peak bytes a generate needs on a ``height x width`` grid (what :class:`WrinkleGenerator`
    holds after ``generates`` generates; measured within 10 % by ``tests/test_furrows.py``).

    Per texel: the noise-free height (float32; a generator alternates two such buffers, so that a
    remake can tell its result from a generate's), the noisy height (float32), ``normal_maps``
    normal maps and the cached unperturbed normal map (3 float32 each), the face ids (int32), one
    field image (float32), the furrow ids (int32), B and the outside mask (uint8 each); with two
    threads a second set of ids and B. Optional: per-field images, ids and B (``keep_fields``) and
    the seed records. The point-location grid and the mesh are not counted (a few MiB).
    ``write_formats`` (the height-field formats of a generate that writes its maps, such as
    ``("png", "exr")``): the whole command, the writing included (:func:`write_bytes`).
    """
    n = int(width) * int(height)
    per = 4 * (2 if generates > 1 else 1) + 4 + 12 * int(normal_maps) + 12 + 4 + 4 + 4 + 1 + 1
    if threads > 1:
        per += 4 + 1
    if keep_fields:
        per += (4 + 4 + 1) * 2
    total = n * per
    if record_seeds:
        total += 2 * _seed_cap(n) * 16
    if write_formats is not None:
        total += write_bytes(width, height, write_formats)
    return total


def _seed_cap(n: int) -> int:
    return max(16, n // 2)


def _cgroup_bytes_left() -> int | None:
    """Memory the process's cgroup (v2, else v1) may still allocate, or None if unlimited/unknown."""
    try:
        rel = ""
        with open("/proc/self/cgroup") as fh:
            for line in fh:
                parts = line.strip().split(":", 2)
                if len(parts) == 3 and parts[0] == "0":
                    rel = parts[2]
        for base in (f"/sys/fs/cgroup{rel}", "/sys/fs/cgroup"):
            try:
                with open(f"{base}/memory.max") as fh:
                    lim = fh.read().strip()
                with open(f"{base}/memory.current") as fh:
                    cur = int(fh.read().strip())
            except OSError:
                continue
            if lim != "max":
                return max(0, int(lim) - cur)
            return None
        with open("/sys/fs/cgroup/memory/memory.limit_in_bytes") as fh:
            lim1 = int(fh.read().strip())
        with open("/sys/fs/cgroup/memory/memory.usage_in_bytes") as fh:
            cur1 = int(fh.read().strip())
        return max(0, lim1 - cur1) if lim1 < (1 << 60) else None
    except (OSError, ValueError):
        return None


def _rlimit_bytes_left() -> int | None:
    """Address space the process's RLIMIT_AS / RLIMIT_DATA still allow, or None if unlimited."""
    try:
        import resource

        left = None
        for which in (resource.RLIMIT_AS, resource.RLIMIT_DATA):
            soft, _ = resource.getrlimit(which)
            if soft != resource.RLIM_INFINITY:
                with open("/proc/self/statm") as fh:
                    vm = int(fh.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
                left = max(0, soft - vm) if left is None else min(left, max(0, soft - vm))
        return left
    except (OSError, ValueError, ImportError, AttributeError):
        return None


def _available_bytes() -> int | None:
    """Bytes a generate may allocate: free memory, within the rlimits and the cgroup's limit."""
    try:
        import psutil

        avail: int | None = int(psutil.virtual_memory().available)
    except Exception:  # pragma: no cover - psutil is a declared dependency
        try:
            avail = int(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
        except (ValueError, OSError, AttributeError):
            avail = None
    for left in (_rlimit_bytes_left(), _cgroup_bytes_left()):
        if left is not None:
            avail = left if avail is None else min(avail, left)
    return avail


def check_memory(width: int, height: int, *, only_write: bool = False, **kw: Any) -> int:
    """Raise :class:`MemoryLimitError` unless a ``height x width`` generate fits; return bytes.

    ``write_formats`` (see :func:`estimate_bytes`) counts the writing of the maps too; with
    ``only_write`` just that (the maps are already made) is checked."""
    if only_write:
        need = write_bytes(width, height, kw.get("write_formats") or ("png",))
        avail = _available_bytes() if need >= (256 << 20) else None
        if avail is not None and need > avail:
            raise MemoryLimitError(
                f"writing the maps of grid {height} x {width} needs {need / 2**20:.0f} MiB ({need} bytes) more"
                f" but only {avail / 2**20:.0f} MiB are available; nothing was written; close other programs"
                " or choose a lower resolution")
        return need
    if width > MAX_SIDE or height > MAX_SIDE:
        need = estimate_bytes(width, height, **kw)
        raise MemoryLimitError(
            f"grid {height} x {width} exceeds the largest supported side {MAX_SIDE} "
            f"(it would need {need / 2**20:.0f} MiB = {need} bytes)"
        )
    need = estimate_bytes(width, height, **kw)
    if need < (256 << 20):  # small grids: skip the (slow) query of the system's free memory
        return need
    avail = _available_bytes()
    if avail is not None and need > avail:
        raise MemoryLimitError(
            f"grid {height} x {width} needs {need / 2**20:.0f} MiB ({need} bytes) but only "
            f"{avail / 2**20:.0f} MiB are available; choose a lower resolution"
        )
    if kw.get("write_formats") is not None:  # the whole command: its address space too
        space = need + address_space_overhead(int(kw.get("threads", 2)))
        left = _rlimit_bytes_left()
        if left is not None and space > left:
            raise MemoryLimitError(
                f"grid {height} x {width} needs {space / 2**20:.0f} MiB of address space ({need / 2**20:.0f} MiB"
                f" of buffers, the rest the threads' stacks and heaps) but the address-space limit (ulimit -v) leaves"
                f" {left / 2**20:.0f} MiB; choose a lower resolution or raise the limit")
    return need


def address_space_overhead(threads: int) -> int:
    """Address space a generate takes beyond its buffers: the stacks and malloc heaps of the
    rasterizer's and OpenImageIO's threads and the libraries loaded on first use (measured: about
    430 MiB with 2 threads, whatever the grid). It counts against an address-space limit
    (``RLIMIT_AS``, ``ulimit -v``) but hardly in memory actually used."""
    return (256 << 20) + max(1, threads) * (96 << 20)
