"""The mesh readers fuzzed briefly (tests/fuzz/fuzz_readers.py): every mutated file of every format
reads or is refused with a SkinvizError; no traceback, crash, hang or MemoryError."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

DRIVER = Path(__file__).parent / "fuzz" / "fuzz_readers.py"


def _run(args: list[str], seconds: float) -> subprocess.CompletedProcess:
    p = subprocess.Popen([sys.executable, str(DRIVER), "--seconds", str(seconds), *args], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        out, err = p.communicate(timeout=seconds + 240)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        p.communicate()
        pytest.fail("the reader fuzz run did not finish in time")
    return subprocess.CompletedProcess(p.args, p.returncode, out, err)


def test_fuzz_mesh_readers(tmp_path):
    secs = float(os.environ.get("SKINVIZ_FUZZ_SECONDS", "20"))
    r = _run(["--seed", "20250", "--out", str(tmp_path / "findings")], secs)
    assert r.returncode == 0 and r.stdout.rstrip().endswith("no finding"), r.stdout[-6000:] + r.stderr[-4000:]
    # every format was exercised, and each both read and refused some inputs (the mutations reach the parsers)
    for name in ("obj", "off", "ply-ascii", "ply-le", "stl-ascii", "stl-binary", "vtk", "vtp", "gltf", "glb"):
        line = next(ln for ln in r.stdout.splitlines() if ln.split()[:1] == [name])
        assert "mesh" in line and "refused" in line, line


def test_the_fuzzer_reports_a_reader_that_breaks(tmp_path, monkeypatch):
    """A finding is reported and kept: a reader that raises a plain exception is caught."""
    env_file = tmp_path / "sitecustomize.py"
    env_file.write_text("import skinviz.geometry.mesh_formats as m\n"
                        "def bad(data, path):\n    raise KeyError('boom')\n"
                        "m._read_off = bad\n")
    monkeypatch.setenv("PYTHONPATH", f"{tmp_path}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
    r = _run(["--seed", "1", "--out", str(tmp_path / "findings")], 3)
    assert r.returncode == 1, r.stdout[-3000:] + r.stderr[-3000:]
    assert "KeyError: 'boom'" in r.stdout and "findings" in r.stdout.splitlines()[-1]
    assert any((tmp_path / "findings").glob("*-off/m.off"))
