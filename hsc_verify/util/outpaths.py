"""Output paths checked before any computation (a sweep of an hour must not end in a traceback).

A command that will write a file or fill a directory checks, before its first
run, that it can: the directory exists or can be created, a probe file can be
created in it, and the target is not something a rename would destroy (a
device such as ``/dev/full``, a FIFO, a socket, a directory where a file is
meant). :mod:`hsc_verify.util.atomic` keeps the same rule at write time, so a
path that changed in between is still never replaced.

The refusals are :class:`OutputPathError` (one line: the option, the path and
the reason; the command line exits 2). Errors while writing later are plain
:class:`OSError` (exit 3, one line from :func:`describe_os_error`).
"""

from __future__ import annotations

import errno
import os
import stat
import tempfile
from pathlib import Path

__all__ = ["OutputPathError", "check_output_dir", "check_output_file", "describe_os_error",
           "non_regular_kind"]


class OutputPathError(ValueError):
    """An output path that cannot or must not be written; the message is one line."""

    def __init__(self, option: str, path: str | os.PathLike[str], reason: str) -> None:
        self.option, self.path, self.reason = option, str(path), reason
        super().__init__(f"{option} {_short(str(path))}: {reason}")

    def __reduce__(self) -> tuple:
        return (type(self), (self.option, self.path, self.reason))


def _short(text: str, limit: int = 200) -> str:
    return text if len(text) <= limit else f"{text[:limit - 40]}… ({len(text)} characters)"


_KINDS = ((stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
          (stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket"), (stat.S_ISDIR, "a directory"))


def non_regular_kind(path: str | os.PathLike[str]) -> str | None:
    """What ``path`` is when it exists and is not a regular file (symlinks followed), else None."""
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        return None
    except OSError:
        return None  # a dangling link, a loop: left to the write to report
    if stat.S_ISREG(mode):
        return None
    for test, name in _KINDS:
        if test(mode):
            return name
    return "not a regular file"


def describe_os_error(exc: OSError) -> str:
    """One line for an OS error while writing (no traceback)."""
    reason = exc.strerror or (errno.errorcode.get(exc.errno or 0, "") if exc.errno else "")
    reason = reason or type(exc).__name__
    name = exc.filename if exc.filename is not None else ""
    return f"cannot write {_short(str(name))}: {reason}" if name else f"I/O error: {reason}"


def _name_limit(directory: Path) -> int:
    try:
        return os.pathconf(directory, "PC_NAME_MAX")
    except (OSError, ValueError):
        return 255


def _exists(path: Path) -> bool:
    """Whether ``path`` exists; False for any path the system cannot look up (a name
    too long raises ENAMETOOLONG in :meth:`Path.exists`)."""
    return os.path.lexists(path)


def _check_names(option: str, path: Path, shown: str | os.PathLike[str]) -> None:
    """Every component of ``path`` within the file system's name limit (before any lookup)."""
    for part in (path, *path.parents):
        if part.name and not _exists(part):
            limit = _name_limit(_existing_ancestor(part.parent))
            if len(os.fsencode(part.name)) > limit:
                raise OutputPathError(option, shown, f"the name {_short(part.name, 60)!s} is "
                                      f"longer than the file system's {limit} bytes")


def _existing_ancestor(path: Path) -> Path:
    p = path
    while not _exists(p):
        if p.parent == p:
            break
        p = p.parent
    return p


def _probe(option: str, directory: Path, shown: str | os.PathLike[str]) -> None:
    """Create and remove a file in ``directory`` (the honest test: root ignores modes)."""
    try:
        fd, tmp = tempfile.mkstemp(dir=directory, prefix=".hsc-verify-probe.")
    except OSError as exc:
        raise OutputPathError(option, shown, f"cannot create files in {_short(str(directory))}: "
                              f"{exc.strerror or exc}") from None
    os.close(fd)
    os.unlink(tmp)


def _make_dir(option: str, directory: Path, shown: str | os.PathLike[str]) -> None:
    _check_names(option, directory, shown)
    for part in (*reversed(directory.parents), directory):
        if _exists(part) and not part.is_dir():
            raise OutputPathError(option, shown, f"{_short(str(part))} is not a directory")
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputPathError(option, shown, f"cannot create the directory: "
                              f"{exc.strerror or exc}") from None


def check_output_dir(path: str | os.PathLike[str], option: str = "--out") -> Path:
    """Check (and create) an output directory; return it.

    Raises
    ------
    OutputPathError
        The path is a file or another non-directory, cannot be created, or no
        file can be created in it.
    """
    p = Path(path)
    if str(path) == "":
        raise OutputPathError(option, path, "an empty path")
    _check_names(option, p, path)
    kind = non_regular_kind(p)
    if _exists(p) and kind != "a directory":
        raise OutputPathError(option, path, f"is {kind or 'a regular file'}, not a directory")
    _make_dir(option, p, path)
    _probe(option, p, path)
    return p


def check_output_file(path: str | os.PathLike[str], option: str = "--out") -> Path:
    """Check an output file path (its directory is created); return it.

    The file itself is not created: it is written atomically later.

    Raises
    ------
    OutputPathError
        The path exists and is not a regular file (a device, FIFO, socket or
        directory), its name is too long, its directory cannot be created, or
        no file can be created there.
    """
    p = Path(path)
    if str(path) == "" or p.name in ("", ".", ".."):
        raise OutputPathError(option, path, "is not a file name")
    kind = non_regular_kind(p)
    if kind is not None:
        raise OutputPathError(option, path, f"is {kind}, not a regular file "
                              "(an output is never written over one)")
    _make_dir(option, p.parent, path)
    limit = _name_limit(p.parent)
    # the atomic write's temporary name is '.<name>.<8 random>.tmp'
    if len(os.fsencode(p.name)) + 14 > limit:
        raise OutputPathError(option, path, f"the name is longer than the file system allows "
                              f"({len(os.fsencode(p.name))} bytes; at most {limit - 14} here)")
    _probe(option, p.parent, path)
    return p
