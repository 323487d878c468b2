"""Shared pieces of the fault-injection tests: the real console script, devices
stood in by files of the same kind in a temporary directory (small tmpfs mounts:
:func:`tests.processes.tmpfs`).

Every command is run through :func:`tests.processes.run_process` (own session,
group reaped, a timeout) and checked the same way: its exit status, exactly
one stderr line, no traceback.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from hsc_verify.cli import MAX_ERROR_LINE
from tests.processes import run_process

#: The console script of this interpreter.
CLI = Path(sys.executable).parent / "hsc-verify"


@dataclass(frozen=True)
class Outcome:
    """What a command did: exit status, stdout, stderr lines, wall time (s)."""

    status: int
    stdout: str
    lines: list[str]
    seconds: float

    @property
    def first(self) -> str:
        """The first stderr line ('' if none)."""
        return self.lines[0] if self.lines else ""


def hsc(*args: object, timeout: float = 60, env: dict[str, str] | None = None) -> Outcome:
    """Run ``hsc-verify *args``; fail the test on a traceback."""
    import time

    if not CLI.exists():
        pytest.skip(f"console script {CLI} is not installed (pip install -e .)")
    t0 = time.perf_counter()
    p = run_process([CLI, *args], timeout=timeout, env=None if env is None else
                    {**os.environ, **env})
    seconds = time.perf_counter() - t0
    assert "Traceback" not in p.stderr, p.stderr
    return Outcome(p.returncode, p.stdout, p.stderr.splitlines(), seconds)


def refused(o: Outcome, *needles: str, status: int = 2) -> None:
    """``o`` is a one-line refusal with ``status`` naming every needle."""
    assert o.status == status, (o.status, o.lines)
    assert len(o.lines) == 1, o.lines
    assert len(o.first) <= MAX_ERROR_LINE, len(o.first)
    for n in needles:
        assert n in o.first, (n, o.first)


def mknod_or_skip(path: Path, major: int, minor: int) -> Path:
    """A character device node ``major:minor`` at ``path`` (root only), or skip."""
    import stat

    try:
        os.mknod(path, 0o666 | stat.S_IFCHR, os.makedev(major, minor))
    except (PermissionError, OSError) as exc:
        pytest.skip(f"cannot make a device node here ({exc.strerror or exc})")
    return path


