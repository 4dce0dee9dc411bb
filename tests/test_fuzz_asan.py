"""The C core fuzzed with random meshes under AddressSanitizer + UBSan (tests/fuzz/run_asan.sh)."""
from __future__ import annotations

import os
import shutil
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
    r = subprocess.run(["bash", str(SCRIPT), secs, "12345"], capture_output=True, text=True, timeout=180,
                       env={**os.environ, "CC": _compiler_with_asan()})
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-8000:]
    assert "no finding" in r.stdout
