"""The one exception base of skinviz, how the command line words an error, and user warnings.

Every exception class that skinviz raises for something the *user* caused (a bad file, a parameter
out of range, a project that cannot be read ...) subclasses :class:`SkinvizError`, so that a front
end catches it once: the command line prints ``skinviz: error: <message>`` and exits with 2; any
other exception is a bug and keeps its traceback. The classes keep their older bases too
(``ValueError``, ``OSError``, ``MemoryError`` ...), so ``except ValueError`` still catches them.

This module imports nothing of skinviz, so that every module can import it.
"""
from __future__ import annotations

import errno
import os
import sys
import warnings

__all__ = ["SkinvizError", "error_message", "warn_user"]

_PACKAGE_DIR = os.path.dirname(os.path.abspath(__file__))


class SkinvizError(Exception):
    """An error the user caused: the message says what is wrong and what to do."""


_ERRNO_WORDS = {
    errno.ENOENT: "no such file or folder",
    errno.EACCES: "permission denied: check the file's permissions",
    errno.EPERM: "operation not permitted: check the file's permissions",
    errno.EISDIR: "is a folder, not a file: give a file name",
    errno.ENOTDIR: "a part of the path is not a folder",
    errno.ELOOP: "symbolic link loop: fix or remove the link",
    errno.ENOSPC: "no space left on the device: free some space and try again",
    errno.EROFS: "read-only file system: write somewhere else",
    errno.EEXIST: "already exists",
    errno.ENAMETOOLONG: "the file name is too long",
    errno.EXDEV: "cannot move a file across file systems",
}


def error_message(exc: BaseException) -> str:
    """One or two lines for ``exc``; never empty.

    An :class:`OSError` with a file name reads ``<file>: <what>`` (in words, not ``[Errno 13]``);
    an exception whose text is empty reads as its type and ``repr``.
    """
    if isinstance(exc, OSError) and not isinstance(exc, SkinvizError) and exc.errno is not None:
        what = _ERRNO_WORDS.get(exc.errno) or (exc.strerror or "").lower() or type(exc).__name__
        if exc.filename is not None:
            where = os.fsdecode(exc.filename)
            if exc.filename2 is not None:
                where += f" -> {os.fsdecode(exc.filename2)}"
            return f"{where}: {what}"
        return what
    text = str(exc).strip()
    if not text:
        if isinstance(exc, MemoryError):
            return "out of memory: lower the resolution or close other programs"
        args = [a for a in exc.args if a not in ("", None)]
        text = type(exc).__name__ + (f" {args!r}" if args else "")
    return text


def _in_skinviz(frame) -> bool:
    """Whether ``frame`` runs skinviz code: its module (also for code that dataclasses generate,
    whose file is ``<string>``) is ``skinviz`` or below, or its file lies in the package."""
    module = frame.f_globals.get("__name__") or ""
    if module == "skinviz" or module.startswith("skinviz."):
        return True
    return os.path.abspath(frame.f_code.co_filename).startswith(_PACKAGE_DIR + os.sep)


def _outside_frame_level() -> int:
    """``stacklevel`` of the first frame outside skinviz, for a ``warnings.warn`` called in
    :func:`warn_user` (level 2 is the function that called :func:`warn_user`)."""
    frame = sys._getframe(2)
    level = 2
    while frame is not None:
        if not _in_skinviz(frame):
            return level
        frame = frame.f_back
        level += 1
    return 2


def warn_user(message: str, category: type[Warning]) -> None:
    """Warn about ``message`` so that the warning points at the first line outside skinviz (the
    user's script or test), not at skinviz's own source lines (Python 3.12's
    ``skip_file_prefixes``, for 3.11 as well)."""
    warnings.warn(message, category, stacklevel=_outside_frame_level())
