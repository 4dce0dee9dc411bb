"""The sweep folder on disk: point folders written atomically (a temporary sibling renamed into
place), result records, the done test and the folder lock."""
from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
import time
import uuid
from pathlib import Path
from typing import Any

import numpy as np
from filelock import FileLock, Timeout

from skinviz.sweep.spec import SweepError


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _write_point_dir(final: Path, files: dict[str, bytes], meta: dict[str, bytes]) -> None:
    """Write ``files`` and ``meta`` into a temporary sibling folder and rename it to ``final``."""
    parent = final.parent
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".tmp-{final.name[-16:]}-", dir=parent))
    try:
        for name, data in list(files.items()) + list(meta.items()):
            with open(tmp / name, "wb") as fh:
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())
        _fsync_dir(tmp)
        old = None
        if final.exists():
            old = parent / f".old-{final.name[-16:]}-{uuid.uuid4().hex[:8]}"
            os.rename(final, old)
        os.rename(tmp, final)
        _fsync_dir(parent)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.floating, float)):
        f = float(obj)
        return f if math.isfinite(f) else None
    return obj


def _dump(obj: Any) -> bytes:
    return (json.dumps(_jsonable(obj), indent=1, sort_keys=False) + "\n").encode()


def _result_record(values: dict[str, Any], outputs: tuple[str, ...], out: dict[str, Any], run_id: str) -> dict:
    return {"status": "done", "values": values, "outputs": list(outputs), "files": sorted(out["files"]),
            "metrics": out["metrics"], "stats": out["stats"], "timings": out["timings"], "run": run_id,
            "worker": out.get("worker"), "finished": time.time(), "region": out.get("region")}


def _is_done(folder: Path, outputs: tuple[str, ...]) -> bool:
    try:
        rec = json.loads((folder / "result.json").read_text())
    except (OSError, ValueError):
        return False
    return set(outputs) <= set(rec.get("outputs", []))


class _Lock:
    """Keeps two runs out of one sweep folder (``filelock``: an OS lock on ``path``, released when
    the process dies)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.lock = FileLock(str(path), timeout=0)

    def __enter__(self):
        try:
            self.lock.acquire()
        except Timeout:
            raise SweepError(f"another sweep is running in {self.path.parent}") from None
        return self

    def __exit__(self, *exc):
        self.lock.release()
