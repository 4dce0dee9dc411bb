"""The ``.vtk`` / ``.vtp`` reader: VTK run in a child process.

VTK's readers allocate what a file's header and data claim and abort the whole process when that
fails (``std::bad_alloc``), or read past their buffers on inconsistent cell lists. The counts a
header declares are checked first (:func:`skinviz.geometry.mesh_limits.check_vtk_header`); what
is left runs in a child process (``python -m skinviz.geometry.vtk_reader FILE``) whose address
space is limited to the memory available, so that a crash, an abort or a hang of VTK on a hostile
file becomes a :class:`VtkError` naming the file, never the end of the caller. The child
triangulates with ``vtkTriangleFilter`` after checking every cell array against the points, and
sends the arrays back as ``.npz`` bytes.
"""
from __future__ import annotations

import io
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np

from skinviz.errors import SkinvizError
from skinviz.files import memory_available

__all__ = ["VTK_TIMEOUT_S", "VtkError", "read_vtk"]

#: Seconds VTK may take to read one file.
VTK_TIMEOUT_S = 300


class VtkError(SkinvizError, ValueError):
    """A ``.vtk`` / ``.vtp`` file VTK cannot read (the mesh readers raise it as their ``MeshError``)."""


def read_vtk(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """``(V, F)`` of a VTK PolyData file, read by VTK in a child process; :class:`VtkError` if not."""
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "PYTHONDONTWRITEBYTECODE": "1"}
    try:
        r = subprocess.run([sys.executable, "-m", "skinviz.geometry.vtk_reader", os.fspath(path)], env=env,
                           stdin=subprocess.DEVNULL, capture_output=True, timeout=VTK_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        raise VtkError(f"{path}: VTK did not finish reading this file in {VTK_TIMEOUT_S} s; the file is corrupt or"
                       " far too large") from None
    err = r.stderr.decode("utf-8", "replace").strip()
    if r.returncode == 0:
        try:
            with np.load(io.BytesIO(r.stdout), allow_pickle=False) as z:
                return z["V"], z["F"]
        except (ValueError, KeyError, OSError, EOFError):
            raise VtkError(f"{path}: VTK's reader gave no usable result ({err[-300:] or 'no message'})") from None
    if r.returncode == 2 and err.startswith("error: "):
        raise VtkError(err.splitlines()[-1][len("error: "):] if "\n" in err else err[len("error: "):])
    if r.returncode < 0:
        try:
            how = signal.Signals(-r.returncode).name
        except ValueError:
            how = f"signal {-r.returncode}"
        what = "ran out of memory" if "bad_alloc" in err else f"crashed ({how})"
        raise VtkError(f"{path}: VTK's reader {what} on this file; the file is corrupt or declares more data than"
                       " it holds")
    raise VtkError(f"{path}: VTK's reader failed on this file (exit {r.returncode}; {err[-300:] or 'no message'})")


def _read_in_this_process(path: Path):
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkCommonCore import vtkLogger
    from vtkmodules.vtkFiltersCore import vtkTriangleFilter
    from vtkmodules.vtkIOLegacy import vtkPolyDataReader
    from vtkmodules.vtkIOXML import vtkXMLPolyDataReader

    vtkLogger.SetStderrVerbosity(vtkLogger.VERBOSITY_OFF)
    reader = vtkXMLPolyDataReader() if path.suffix.lower() == ".vtp" else vtkPolyDataReader()
    reader.SetFileName(str(path))
    reader.Update()
    poly = reader.GetOutput()
    if poly is None or poly.GetPoints() is None or poly.GetNumberOfPolys() == 0:
        raise VtkError(f"{path}: VTK could not read any polygons from this file; is it a complete VTK"
                        " PolyData file?")
    n_points = poly.GetNumberOfPoints()
    for kind, cells in (("vertices", poly.GetVerts()), ("lines", poly.GetLines()), ("polygons", poly.GetPolys()),
                        ("triangle strips", poly.GetStrips())):
        _check_vtk_cells(path, kind, cells, n_points, vtk_to_numpy)
    tri = vtkTriangleFilter()
    tri.SetInputData(poly)
    tri.PassVertsOff()
    tri.PassLinesOff()
    tri.Update()
    out = tri.GetOutput()
    V = vtk_to_numpy(out.GetPoints().GetData()).astype(np.float64)
    conn = vtk_to_numpy(out.GetPolys().GetConnectivityArray()).astype(np.int64)
    return V, conn.reshape(-1, 3)


def _check_vtk_cells(path: Path, kind: str, cells, n_points: int, vtk_to_numpy) -> None:
    """Refuse a cell array whose offsets or indices do not fit its connectivity and points (VTK's
    filters would read past them)."""
    if cells is None or cells.GetNumberOfCells() == 0:
        return
    offsets = vtk_to_numpy(cells.GetOffsetsArray()).astype(np.int64)
    conn = vtk_to_numpy(cells.GetConnectivityArray()).astype(np.int64)
    if offsets.size == 0 or offsets[0] != 0 or offsets[-1] != conn.size or np.any(np.diff(offsets) < 0):
        raise VtkError(f"{path}: the VTK {kind} do not match their point counts and indices (a cell's size"
                        " reaches past the list); the file is corrupt")
    if conn.size and (conn.min() < 0 or conn.max() >= n_points):
        pos = int(np.flatnonzero((conn < 0) | (conn >= n_points))[0])
        k = int(np.searchsorted(offsets, pos, side="right")) - 1
        cell = conn[offsets[k]: offsets[k + 1]]
        what = "face" if kind == "polygons" else f"VTK {kind[:-1]}"
        shown = cell.tolist() if cell.size <= 12 else f"{cell[:12].tolist()[:-1]}..."
        raise VtkError(f"{path}: {what} {k} = {shown} indexes past the {n_points} vertices")


def _main(argv: list[str]) -> int:
    """Child process: read ``argv[0]``, write ``.npz`` bytes of ``V`` and ``F`` to stdout (exit 0), or
    ``error: MESSAGE`` to stderr (exit 2)."""
    import resource

    avail = memory_available()
    if avail is not None:
        with open("/proc/self/status") as fh:
            used = next((int(ln.split()[1]) * 1024 for ln in fh if ln.startswith("VmSize:")), 0)
        soft, hard = resource.getrlimit(resource.RLIMIT_AS)
        want = used + avail + 256 * 2**20  # VTK's libraries are mapped when imported
        if soft == resource.RLIM_INFINITY or want < soft:
            resource.setrlimit(resource.RLIMIT_AS, (want, hard))
    try:
        V, F = _read_in_this_process(Path(argv[0]))
    except VtkError as exc:
        sys.stderr.write(f"error: {exc}\n")
        return 2
    except MemoryError:
        sys.stderr.write(f"error: {argv[0]}: reading this file with VTK needs more memory than is available\n")
        return 2
    buf = io.BytesIO()
    np.savez(buf, V=V, F=F)
    sys.stdout.buffer.write(buf.getvalue())
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
