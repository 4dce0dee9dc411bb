"""Reading the files a user names (meshes, projects) with messages that say what is wrong.

One function, :func:`read_input_file`, turns every way that opening a file can fail into the
caller's :class:`~skinviz.errors.SkinvizError` subclass with a one-line message that names the
path as the user gave it: no such file, a symbolic link to a missing file, a link loop, a folder,
a FIFO or device where a regular file is needed (never blocking on a FIFO), no read permission,
a file over the size limit (checked before reading, and by reading at most ``limit + 1`` bytes
from files whose size is not known, such as ``/dev/zero`` or a pipe).
"""
from __future__ import annotations

import errno
import os
import stat
from pathlib import Path

from skinviz.errors import SkinvizError

__all__ = ["check_readable", "read_input_file", "kind_of_file", "memory_available", "read_head"]

_KINDS = ((stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a named pipe"), (stat.S_ISCHR, "a character device"),
          (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"))


def kind_of_file(mode: int) -> str:
    """``'a folder'``, ``'a named pipe'`` ... for an ``st_mode`` (``'a regular file'``)."""
    for test, words in _KINDS:
        if test(mode):
            return words
    return "a regular file"


def _stat_error(path: Path, exc: OSError, what: str, error: type[SkinvizError]) -> SkinvizError:
    if exc.errno == errno.ENOENT:
        if os.path.islink(path):
            return error(f"{path}: the symbolic link points to {os.readlink(path)!r}, which does not exist")
        return error(f"{path}: no such {what}; check the name and the folder")
    if exc.errno == errno.ELOOP:
        return error(f"{path}: symbolic link loop (the link points back to itself); fix or remove the link")
    if exc.errno in (errno.EACCES, errno.EPERM):
        return error(f"{path}: permission denied; check the permissions of the file and its folders")
    if exc.errno == errno.ENOTDIR:
        return error(f"{path}: a part of the path is a file, not a folder")
    if exc.errno == errno.ENAMETOOLONG:
        return error(f"{path}: the file name is too long")
    return error(f"{path}: cannot read the {what} ({exc.strerror or type(exc).__name__})")


def check_readable(path: str | os.PathLike[str], *, what: str, error: type[SkinvizError],
                   regular_only: bool = True) -> os.stat_result:
    """``os.stat(path)``, or ``error`` saying why ``path`` cannot be read as a ``what``.

    A folder is always refused; FIFOs, devices and sockets unless ``regular_only`` is false.
    """
    path = Path(path)
    if "\0" in str(path):
        raise error(f"{str(path)!r}: a file name cannot contain a NUL byte; give the right {what}")
    try:
        st = os.stat(path)
    except OSError as exc:
        raise _stat_error(path, exc, what, error) from None
    if stat.S_ISDIR(st.st_mode) or (regular_only and not stat.S_ISREG(st.st_mode)):
        raise error(f"{path}: not a regular file ({kind_of_file(st.st_mode)}); give a {what}")
    return st


def read_input_file(path: str | os.PathLike[str], *, what: str, error: type[SkinvizError],
                    limit: int | None = None, regular_only: bool = True) -> bytes:
    """The bytes of the file at ``path``, or ``error`` with a message saying why not.

    Parameters
    ----------
    path : path-like
        As the user gave it (messages quote it unresolved).
    what : str
        What the file should be, for messages (``"mesh file"``, ``"project file"``).
    error : type of SkinvizError
        The exception class to raise.
    limit : int, optional
        Largest size in bytes; a larger file is refused without reading it all.
    regular_only : bool
        Refuse FIFOs, devices and sockets (without opening them, so a FIFO never blocks);
        otherwise they are read up to ``limit``.
    """
    path = Path(path)
    st = check_readable(path, what=what, error=error, regular_only=regular_only)
    if limit is not None and stat.S_ISREG(st.st_mode) and st.st_size > limit:
        raise error(_too_big(path, what, limit, st.st_size))
    flags = os.O_RDONLY | getattr(os, "O_CLOEXEC", 0) | (os.O_NONBLOCK if regular_only else 0)
    try:
        fd = os.open(path, flags)
    except OSError as exc:
        raise _stat_error(path, exc, what, error) from None
    try:
        mode = os.fstat(fd).st_mode
        if stat.S_ISDIR(mode) or (regular_only and not stat.S_ISREG(mode)):  # swapped since the stat
            raise error(f"{path}: not a regular file ({kind_of_file(mode)}); give a {what}")
        return _read_all(fd, path, what, error, limit)
    finally:
        os.close(fd)


def _read_all(fd: int, path: Path, what: str, error: type[SkinvizError], limit: int | None) -> bytes:
    chunks, total = [], 0
    while True:
        want = 1 << 20 if limit is None else min(1 << 20, limit + 1 - total)
        try:
            chunk = os.read(fd, want)
        except OSError as exc:
            raise error(f"{path}: cannot read the {what} ({exc.strerror or type(exc).__name__})") from None
        if not chunk:
            return b"".join(chunks)
        chunks.append(chunk)
        total += len(chunk)
        if limit is not None and total > limit:
            raise error(_too_big(path, what, limit, None))


def _too_big(path: Path, what: str, limit: int, size: int | None) -> str:
    size_words = f"{size / 2**20:.1f} MiB, " if size is not None else ""
    return (f"{path}: {size_words}larger than the {limit / 2**20:g} MiB a {what} may have; give the right file"
            " (a device such as /dev/zero or an endless pipe is not one)")


def read_head(path: str | os.PathLike[str], nbytes: int) -> bytes:
    """The first ``nbytes`` of the regular file ``path`` (checked with :func:`check_readable` first);
    ``b""`` if it cannot be read (the full read says why)."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_CLOEXEC", 0) | os.O_NONBLOCK)
    except (OSError, ValueError):
        return b""
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            return b""
        return os.read(fd, nbytes)
    except OSError:
        return b""
    finally:
        os.close(fd)


def _read_number(path: str, key: str | None = None) -> int | None:
    try:
        with open(path, encoding="ascii") as fh:
            text = fh.read()
    except (OSError, UnicodeDecodeError):
        return None
    if key is None:
        text = text.strip()
        return int(text) if text.isdigit() else None
    for line in text.splitlines():
        parts = line.split()
        if len(parts) >= 2 and parts[0] == key and parts[1].isdigit():
            return int(parts[1]) * (1024 if parts[2:3] == ["kB"] else 1)
    return None


def memory_available() -> int | None:
    """Bytes this process may still allocate: the least of the system's available memory, the
    control group's remaining limit and the address-space and data limits (``None`` if unknown)."""
    known = []
    avail = _read_number("/proc/meminfo", "MemAvailable:")
    if avail is not None:
        known.append(avail)
    cg_max, cg_cur = _read_number("/sys/fs/cgroup/memory.max"), _read_number("/sys/fs/cgroup/memory.current")
    if cg_max is not None and cg_cur is not None:
        known.append(max(0, cg_max - cg_cur))
    try:
        import resource
    except ImportError:  # pragma: no cover - not POSIX
        return min(known) if known else None
    for limit, key in ((resource.RLIMIT_AS, "VmSize:"), (resource.RLIMIT_DATA, "VmData:")):
        soft = resource.getrlimit(limit)[0]
        if soft != resource.RLIM_INFINITY and soft > 0:
            used = _read_number("/proc/self/status", key) or 0
            known.append(max(0, soft - used))
    return min(known) if known else None
