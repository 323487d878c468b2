"""Child Python processes for the tests of :mod:`hsc_verify.util`.

The modules under test import nothing of the package but each other, while
``import hsc_verify`` loads the models (more than a second per process).
:func:`python_argv` therefore runs its code after a prelude that registers a
bare ``hsc_verify`` package (its ``__path__`` only) in :data:`sys.modules`:
``import hsc_verify.util.signals`` then loads the real module from its file,
and nothing else. Every such process is started by the caller through
:mod:`tests.processes` (own session, a timeout, the group reaped).
"""

from __future__ import annotations

import sys
from pathlib import Path

import hsc_verify

__all__ = ["PACKAGE_DIR", "PRELUDE", "proc_state", "python_argv"]

#: The directory of the package under test.
PACKAGE_DIR = Path(hsc_verify.__file__).resolve().parent

#: Code run first in every child: a bare ``hsc_verify`` package, no models imported.
PRELUDE = f"""\
import sys as _sys, types as _types
_pkg = _types.ModuleType("hsc_verify")
_pkg.__path__ = [{str(PACKAGE_DIR)!r}]
_sys.modules["hsc_verify"] = _pkg
del _sys, _types, _pkg
"""


def python_argv(code: str, *args: object) -> list[str]:
    """``[python, -c, PRELUDE + code, *args]`` for this interpreter."""
    return [sys.executable, "-c", PRELUDE + code, *(str(a) for a in args)]


def proc_state(pid: int) -> tuple[str, int] | None:
    """(state letter, parent pid) of ``pid`` from ``/proc/<pid>/status``; None if gone."""
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return None
    fields = dict(line.split(":", 1) for line in text.splitlines() if ":" in line)
    return fields["State"].split()[0], int(fields["PPid"])
