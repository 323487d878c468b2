"""Atomic file output: write to a temporary file in the target's directory, then rename.

An interrupt or error at any point leaves the previous file (if any) untouched
and no temporary file behind; readers never see a half-written file. A target
that exists and is not a regular file (a device such as ``/dev/full``, a FIFO,
a socket, a directory) is never replaced: :class:`~hsc_verify.util.outpaths.OutputPathError`. The
result gets the permissions a plain ``open(path, "w")`` would give (an existing
file's own; ``0o666`` less the umask for a new one), not the ``0o600`` of
:func:`tempfile.mkstemp`. An OS error without a file name (a full disk while
writing) is raised again naming the target, with its type and errno kept.
"""

from __future__ import annotations

import os
import stat
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from .outpaths import OutputPathError, non_regular_kind

__all__ = ["atomic_path", "atomic_savefig", "atomic_write_text"]


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _mode(path: Path) -> int:
    """The mode ``open(path, "w")`` would leave: an existing file's own, else 0o666 less
    the umask."""
    try:
        return stat.S_IMODE(os.stat(path).st_mode)
    except OSError:
        return 0o666 & ~_umask()


@contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on normal exit rename it to ``path``.

    Parameters
    ----------
    path
        The file to produce; its directory is created if needed.
    """
    path = Path(path)
    kind = non_regular_kind(path)
    if kind is not None:
        raise OutputPathError("output", path, f"is {kind}, not a regular file "
                              "(an output is never written over one)")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = ""
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        os.close(fd)
        yield Path(tmp)
        os.chmod(tmp, _mode(path))
        kind = non_regular_kind(path)  # it may have appeared while the file was written
        if kind is not None:
            raise OutputPathError("output", path, f"is {kind}, not a regular file "
                                  "(an output is never written over one)")
        os.replace(tmp, path)
    except OSError as exc:
        if tmp:
            Path(tmp).unlink(missing_ok=True)
        if exc.filename is None or str(exc.filename) == tmp:  # name the file meant
            raise type(exc)(exc.errno, exc.strerror or str(exc), str(path)) from exc
        raise
    except BaseException:
        if tmp:
            Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_text(path: str | os.PathLike[str], text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically; return the path."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def atomic_savefig(fig: Any, path: str | os.PathLike[str], **kwargs: Any) -> Path:
    """``fig.savefig`` (a matplotlib figure) to ``path`` atomically; return the path.

    The format is the path's suffix (PNG without one); ``kwargs`` go to
    ``savefig`` (e.g. ``dpi``). The figure is not closed.
    """
    kwargs.setdefault("format", Path(path).suffix.lstrip(".").lower() or "png")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, **kwargs)
    return Path(path)
