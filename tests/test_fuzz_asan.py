"""The C core fuzzed with random meshes under AddressSanitizer + UBSan (tests/fuzz/run_asan.sh)."""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
from pathlib import Path

import pytest

SCRIPT = Path(__file__).parent / "fuzz" / "run_asan.sh"


def _compiler_with_asan() -> str | None:
    cc = os.environ.get("CC") or shutil.which("gcc") or shutil.which("clang")
    if not cc or not shutil.which("bash"):
        return None
    probe = subprocess.run([cc, "-fsanitize=address,undefined", "-x", "c", "-", "-o", os.devnull],
                           input=b"int main(void){return 0;}", capture_output=True)
    return cc if probe.returncode == 0 else None


@pytest.mark.skipif(_compiler_with_asan() is None, reason="no C compiler with the ASan/UBSan runtime")
def test_fuzz_core_under_asan():
    secs = os.environ.get("SKINVIZ_FUZZ_SECONDS", "20")
    # own process group, so that a timeout also ends the fuzz binary, never leaving it behind
    p = subprocess.Popen(["bash", str(SCRIPT), secs, "12345"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, env={**os.environ, "CC": _compiler_with_asan()}, start_new_session=True)
    try:
        out, err = p.communicate(timeout=int(secs) + 150)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        p.communicate()
        pytest.fail("the fuzz run did not finish in time")
    assert p.returncode == 0, out[-4000:] + err[-8000:]
    assert "no finding" in out
