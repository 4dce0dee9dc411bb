"""Writing output files so that a file is either the old one or the new, complete one.

Every file skinviz writes (rendered images, generated maps and their report, field pictures,
exports, sweep folders, the app's exports and screenshots, projects) goes through this module:

* :func:`atomic_path` gives a temporary name in the final file's folder; the caller writes the
  file there; on success the temporary is flushed to disk (``fsync``), renamed over the final
  name (``os.replace``, atomic on POSIX) and the folder is synced. On any failure (a full disk, a
  write error, Ctrl-C) the temporary is removed and the previous file stays as it was; nothing
  ever appears under the final name until it is complete. :func:`atomic_write_bytes` is the
  same for bytes in memory.
* :func:`replace_set` replaces a *set* of files together (a generate's maps and ``report.json``),
  so that a folder never mixes the files of two runs:

  1. every new file is written as a temporary (and synced);
  2. a small *switch record* ``.<name>.skinviz-switch`` (JSON: the renames to make and the
     previous run's files to remove) is written atomically; from now on the switch can always be
     completed, since every new file is complete;
  3. the renames are made, the previous run's files that the new set does not have are removed,
     the index file (``report.json``) is renamed last, and the switch record is removed.

  A run killed in step 1 leaves the previous files intact (and temporaries, see below); one killed
  in step 3 leaves the switch record, and :func:`recover_folder` (called by the next write into
  the folder, and by readers that want a consistent folder) completes the switch.

Temporaries are named ``.<final name>.skinviz-tmp-<pid>-<random><suffix>`` (the final suffix is
kept, so that writers that choose the format by extension, OpenImageIO and matplotlib, see the
right one). :func:`remove_stale_temporaries` removes those of processes that no longer run (or
older than a day, against re-used process ids); every write calls it for its folder. New files get
the mode a new file gets (``0666`` less the umask), not ``mkstemp``'s ``0600``.

A full disk (``ENOSPC``, ``EDQUOT``, ``EFBIG``, or a writer's short write while the file system
has no room left) raises :class:`OutputError` with a message that says so; the command line
turns it into exit code 2.
"""
from __future__ import annotations

import contextlib
import errno
import json
import os
import secrets
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Iterator

from skinviz.errors import SkinvizError

__all__ = ["OutputError", "TMP_MARK", "SWITCH_SUFFIX", "atomic_path", "atomic_write_bytes", "replace_set",
           "recover_folder", "remove_stale_temporaries", "is_temporary", "fsync_dir"]

TMP_MARK = ".skinviz-tmp-"
SWITCH_SUFFIX = ".skinviz-switch"
_STALE_AGE_S = 24 * 3600.0
_FULL_ERRNOS = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)
_LOW_SPACE = 256 << 10  # below this, a writer's unexplained failure is taken for a full disk


class OutputError(SkinvizError, OSError):
    """An output file could not be written (the previous file, if any, is unchanged)."""


def _umask_mode() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def fsync_dir(folder: str | os.PathLike[str]) -> None:
    """Flush a folder's entries (the renames in it) to disk; a file system without that is skipped."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _fsync_file(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def is_temporary(name: str) -> bool:
    """Whether a file name is one of this module's temporaries."""
    return name.startswith(".") and TMP_MARK in name


def _temp_path(final: Path) -> Path:
    return final.with_name(f".{final.name}{TMP_MARK}{os.getpid()}-{secrets.token_hex(4)}{final.suffix}")


def _new_temp(final: Path, mode: int | None) -> Path:
    """Create an empty temporary for ``final`` (exclusively) with ``mode`` (default: from the umask)."""
    while True:
        tmp = _temp_path(final)
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0), 0o666)
        except FileExistsError:
            continue
        except OSError as exc:
            raise _output_error(final, exc) from None
        try:
            if mode is not None:
                os.fchmod(fd, mode)
        finally:
            os.close(fd)
        return tmp


def _space_left(folder: Path) -> int | None:
    try:
        st = os.statvfs(folder)
    except OSError:
        return None
    return st.f_bavail * st.f_frsize


def _error(text: str, code: int | None) -> OutputError:
    exc = OutputError(text)  # one argument: the message reads without "[Errno N]"
    exc.errno = code
    return exc


def _output_error(final: Path, exc: BaseException, low_space: bool = False, *, files: bool = False) -> OSError:
    """The error to raise for ``exc`` writing ``final`` (a file, or with ``files`` a folder's set)."""
    errno_ = getattr(exc, "errno", None)
    if errno_ in _FULL_ERRNOS or low_space:
        what = "a file is larger than the file system allows" if errno_ == errno.EFBIG else \
            "no space left on the device"
        kept = ("none of the new files was written (the previous files there are unchanged)" if files else
                "nothing was written there (a previous file of that name is unchanged)")
        return _error(f"{final}: {what}; {kept}; free some space or choose another folder", errno.ENOSPC)
    if isinstance(exc, SkinvizError):
        return exc  # type: ignore[return-value]  # already says what went wrong
    from skinviz.errors import error_message

    text = error_message(exc)
    return _error(text if str(final) in text else f"{final}: {text}", errno_)


def _target(final: str | os.PathLike[str]) -> Path:
    """The path a write to ``final`` replaces: a symbolic link's target (the link stays a link)."""
    path = Path(final)
    if path.is_symlink():
        path = Path(os.path.realpath(path))
    if path.is_dir():
        raise OutputError(errno.EISDIR, f"{final} is a folder; give a file name")
    return path


@contextlib.contextmanager
def atomic_path(final: str | os.PathLike[str], *, keep_mode: bool = False) -> Iterator[Path]:
    """A temporary path next to ``final``; written there, it replaces ``final`` when the block ends.

    Parameters
    ----------
    final : path-like
        The file to (re)place. Its folder is created if missing. A symbolic link stays a link
        (its target is replaced).
    keep_mode : bool
        Give the new file the old file's permission bits (default: those of a new file).

    Yields
    ------
    Path
        An empty file (created exclusively) with the final name's suffix; write it (open it for
        writing, or let a writer create it over again).

    Raises
    ------
    OutputError
        The write or the rename failed (a full disk says so); the temporary is removed and
        ``final`` is as it was. Other exceptions (also ``KeyboardInterrupt``) pass through, after
        the temporary has been removed.
    """
    target = _target(final)
    folder = target.parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise _output_error(target, exc) from None
    mode = None
    if keep_mode:
        with contextlib.suppress(OSError):
            mode = os.stat(target).st_mode & 0o7777
    tmp = _new_temp(target, mode)
    try:
        try:
            yield tmp
            _fsync_file(tmp)
            os.replace(tmp, target)
        except OSError as exc:
            space = _space_left(folder)
            raise _output_error(target, exc, space is not None and space < _LOW_SPACE) from None
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    fsync_dir(folder)
    recover_folder(folder)


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes, *, keep_mode: bool = False) -> Path:
    """Replace the file ``path`` with ``data`` (see :func:`atomic_path`); returns ``path``."""
    with atomic_path(path, keep_mode=keep_mode) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(data)
    return Path(path)


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, ValueError):
        return True
    return True


def _owner_pid(name: str) -> int | None:
    tail = name.split(TMP_MARK, 1)[1] if TMP_MARK in name else ""
    head = tail.split("-", 1)[0]
    return int(head) if head.isdigit() else None


def remove_stale_temporaries(folder: str | os.PathLike[str], *, min_age_s: float = 0.0) -> list[Path]:
    """Remove the temporaries in ``folder`` left by writes that were killed (their process no
    longer runs, or they are over a day old); those of running writes are kept. ``min_age_s``:
    keep those younger than this anyway (a folder that processes of other PID namespaces share,
    such as the system's temporary folder). Returns those removed."""
    folder = Path(folder)
    removed = []
    now = time.time()
    try:
        entries = [e for e in os.scandir(folder) if is_temporary(e.name)]
    except OSError:
        return removed
    for e in entries:
        pid = _owner_pid(e.name)
        try:
            age = now - e.stat(follow_symlinks=False).st_mtime
            if age < min_age_s:
                continue
            if pid is None or age > _STALE_AGE_S or not _pid_alive(pid):
                if e.is_dir(follow_symlinks=False):
                    import shutil

                    shutil.rmtree(e.path, ignore_errors=True)
                else:
                    os.unlink(e.path)
                removed.append(Path(e.path))
        except OSError:
            pass
    return removed


# ------------------------------------------------------------------------------ sets of files ----

@dataclass(eq=False)
class FileSet:
    """The files of one :func:`replace_set`: ask :meth:`temp` for each file's temporary path."""

    folder: Path
    index: str
    remove: set[str] = field(default_factory=set)
    _temps: dict[str, Path] = field(default_factory=dict)

    def temp(self, name: str) -> Path:
        """The temporary path to write the set's file ``name`` (a plain file name in the folder)."""
        if name in self._temps:
            return self._temps[name]
        if not name or "/" in name or name in (".", "..") or os.sep in name:
            raise ValueError(f"{name!r}: a set's file must be a plain name in its folder")
        self._temps[name] = tmp = _new_temp(self.folder / name, None)
        return tmp

    @property
    def names(self) -> list[str]:
        return list(self._temps)


def _switch_path(folder: Path, index: str) -> Path:
    return folder / f".{index}{SWITCH_SUFFIX}"


def _finish_switch(folder: Path, record: dict) -> None:
    """Make the renames and removals of a switch record (again: each step may already be done)."""
    moves = [(str(a), str(b)) for a, b in record.get("moves", [])]
    index = str(record.get("index", ""))
    safe = lambda n: bool(n) and "/" not in n and n not in (".", "..")  # noqa: E731
    last = [m for m in moves if m[1] == index]
    for tmp, name in [m for m in moves if m[1] != index] + last:
        if not (safe(tmp) and safe(name) and is_temporary(tmp)):
            continue
        if name == index:
            for old in record.get("remove", []):
                if safe(str(old)) and not is_temporary(str(old)):
                    with contextlib.suppress(FileNotFoundError, IsADirectoryError):
                        os.unlink(folder / str(old))
        with contextlib.suppress(FileNotFoundError):
            os.replace(folder / tmp, folder / name)
    fsync_dir(folder)


@contextlib.contextmanager
def replace_set(folder: str | os.PathLike[str], *, index: str, remove: Iterable[str] = ()) -> Iterator[FileSet]:
    """Replace a set of files in ``folder`` together (see the module's description).

    Parameters
    ----------
    folder : path-like
        Created if missing. An interrupted switch left there is completed first and stale
        temporaries are removed (:func:`recover_folder`).
    index : str
        The file that describes the set (``report.json``): renamed into place last.
    remove : iterable of str
        Files of the previous set to remove when the new set is in place (those the new set also
        has are replaced anyway); more can be added to ``FileSet.remove`` inside the block.

    Yields
    ------
    FileSet
        Call ``files.temp(name)`` for each file and write it there.
    """
    folder = Path(folder)
    made = not folder.exists()
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise _output_error(folder, exc, files=True) from None
    recover_folder(folder)
    files = FileSet(folder, index, set(remove))
    switch = _switch_path(folder, index)
    try:
        try:
            yield files
            if index not in files.names:
                raise ValueError(f"the set has no {index!r}")
            for tmp in files._temps.values():
                _fsync_file(tmp)
            record = {"pid": os.getpid(), "index": index,
                      "moves": [[t.name, n] for n, t in files._temps.items()],
                      "remove": sorted(n for n in files.remove if n not in files._temps)}
            atomic_write_bytes(switch, json.dumps(record, indent=1).encode("utf-8"))
        except OSError as exc:
            space = _space_left(folder)
            raise _output_error(folder, exc, space is not None and space < _LOW_SPACE, files=True) from None
    except BaseException:
        for tmp in files._temps.values():
            with contextlib.suppress(OSError):
                os.unlink(tmp)
        if made:  # a folder this write made is removed again (if nothing else was put there)
            with contextlib.suppress(OSError):
                folder.rmdir()
        raise
    try:
        _finish_switch(folder, record)
    except BaseException:
        _finish_switch(folder, record)  # an interrupt in the middle: complete the switch, then go on
        with contextlib.suppress(OSError):
            os.unlink(switch)
        raise
    with contextlib.suppress(OSError):
        os.unlink(switch)
    fsync_dir(folder)


def recover_folder(folder: str | os.PathLike[str]) -> bool:
    """Complete a set switch that a killed run left in ``folder`` and remove stale temporaries.

    Returns whether a switch was completed. A switch of a process still running is left alone.
    """
    folder = Path(folder)
    done = False
    try:
        records = [p for p in folder.iterdir() if p.name.startswith(".") and p.name.endswith(SWITCH_SUFFIX)]
    except OSError:
        return False
    for path in records:
        try:
            record = json.loads(path.read_bytes())
            pid = int(record.get("pid", 0))
        except (OSError, ValueError, TypeError, AttributeError):
            continue
        if pid and _pid_alive(pid) and time.time() - path.stat().st_mtime < _STALE_AGE_S:
            continue
        _finish_switch(folder, record)
        with contextlib.suppress(OSError):
            path.unlink()
        fsync_dir(folder)
        done = True
    remove_stale_temporaries(folder)
    return done
