"""Run the bad-input corpus (``bad_inputs.py``) through the real ``skinviz`` command.

Each case runs in a fresh folder in a subprocess (``python -m skinviz ...``); the cases selected
for a test session run all at once, several at a time, the first time one is needed, and each
parametrised test then checks its own: the exit code, the message (one ``skinviz: error:`` line
that matches), no traceback, and the folder exactly as the case made it (nothing written).
"""
from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from bad_inputs import CASES, Case

IDS = [c.id for c in CASES]
BY_ID = {c.id: c for c in CASES}


def test_case_ids_are_unique():
    assert len(IDS) == len(set(IDS)), sorted(i for i in IDS if IDS.count(i) > 1)


def _skip_reason(case: Case) -> str | None:
    if "non-root" in case.needs and hasattr(os, "geteuid") and os.geteuid() == 0:
        return "permission bits do not bind root"
    if not hasattr(os, "mkfifo") and "fifo" in case.id:
        return "no FIFOs on this system"
    return None


def _listing(folder: Path) -> list[str]:
    """Every path under ``folder`` (links not followed), hidden ones included."""
    out = []
    for root, dirs, files in os.walk(folder):
        for name in dirs + files:
            out.append(os.path.relpath(os.path.join(root, name), folder))
    return sorted(out)


def _run(case: Case, folder: Path) -> dict:
    folder.mkdir(parents=True)
    for name, content in case.files.items():
        path = folder / name
        if callable(content):
            content(path)
        elif isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content)
    before = _listing(folder)
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1", "OPENBLAS_NUM_THREADS": "1"}
    r = subprocess.run([sys.executable, "-m", "skinviz", *shlex.split(case.command)], cwd=folder, env=env,
                       capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL)
    return {"code": r.returncode, "stdout": r.stdout, "stderr": r.stderr, "before": before,
            "after": _listing(folder)}


@pytest.fixture(scope="session")
def corpus_results(request, tmp_path_factory):
    """The results of every corpus case selected in this session, run in parallel once."""
    wanted = [item.callspec.params["case_id"] for item in request.session.items
              if hasattr(item, "callspec") and "case_id" in item.callspec.params]
    wanted = [i for i in dict.fromkeys(wanted) if _skip_reason(BY_ID[i]) is None]
    base = tmp_path_factory.mktemp("bad_inputs")
    with ThreadPoolExecutor(max_workers=max(2, min(8, 2 * (os.cpu_count() or 1)))) as pool:
        futures = {i: pool.submit(_run, BY_ID[i], base / i) for i in wanted}
        return {i: f.result() for i, f in futures.items()}


@pytest.mark.parametrize("case_id", IDS)
def test_bad_input(case_id, corpus_results):
    case = BY_ID[case_id]
    reason = _skip_reason(case)
    if reason:
        pytest.skip(reason)
    r = corpus_results[case_id]
    where = f"skinviz {case.command}\nstderr:\n{r['stderr']}"
    assert r["code"] == case.code, where
    assert "Traceback" not in r["stderr"], where
    errors = [ln for ln in r["stderr"].splitlines() if re.match(r"skinviz( \w+)?: error: \S", ln)]
    assert len(errors) == 1, where  # one error line (argparse's is "skinviz CMD: error: ..."), never empty
    assert re.search(case.message, r["stderr"]), f"{case.message!r} not in\n{where}"
    assert r["after"] == r["before"], f"{where}\nfiles written: {sorted(set(r['after']) - set(r['before']))}"
