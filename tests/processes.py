"""Processes started by tests: each in its own session, its whole group reaped.

A test that starts a process must not leave it (or its children: pool
workers, a browser) running, and must not hang on it. The rules, used by
every test that starts one:

- :func:`run_process` replaces :func:`subprocess.run`: the process starts in
  a new session (so that a signal sent to it, or to the test run's terminal,
  reaches only what it is meant for), a ``timeout`` is required, and when the
  process has ended -- or timed out -- every process left in its group is
  killed (SIGKILL) before the result is returned or the timeout raised.
- :func:`spawned` replaces :class:`subprocess.Popen` for a process the test
  talks to while it runs: a context manager whose exit kills the group and
  waits for the process (at most :data:`REAP_S`).

:func:`tmpfs` mounts a small file system for a test (a full or a read-only
disk) and unmounts it afterwards, or skips the test where it cannot;
:func:`listen_backlog` reads a listening socket's backlog with ss(8).
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

__all__ = ["REAP_S", "kill_group", "listen_backlog", "run_process", "spawned", "tmpfs"]

#: Longest wait for a killed process to be reaped, s.
REAP_S = 10.0


def kill_group(proc: subprocess.Popen[Any]) -> None:
    """SIGKILL every process left in ``proc``'s group and reap ``proc``."""
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(proc.pid, signal.SIGKILL)
    with contextlib.suppress(subprocess.TimeoutExpired):
        proc.wait(REAP_S)


def run_process(argv: Sequence[Any], *, timeout: float, capture_output: bool = True,
                text: bool = True, input: str | None = None, **kw: Any
                ) -> subprocess.CompletedProcess[Any]:
    """:func:`subprocess.run` in a new session, the group reaped (module docstring).

    Raises
    ------
    subprocess.TimeoutExpired
        The process did not end within ``timeout`` s (its group is killed first).
    """
    if capture_output:
        kw.setdefault("stdout", subprocess.PIPE)
        kw.setdefault("stderr", subprocess.PIPE)
    if input is not None:
        kw["stdin"] = subprocess.PIPE
    proc = subprocess.Popen([str(a) for a in argv], text=text, start_new_session=True, **kw)
    try:
        out, err = proc.communicate(input, timeout=timeout)
    except subprocess.TimeoutExpired:
        kill_group(proc)
        # a pipe may still be held by a grandchild that left the group: never wait forever
        with contextlib.suppress(subprocess.TimeoutExpired, ValueError, OSError):
            proc.communicate(timeout=REAP_S)
        raise
    finally:
        kill_group(proc)
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


@contextlib.contextmanager
def spawned(argv: Sequence[Any], **kw: Any) -> Iterator[subprocess.Popen[Any]]:
    """A :class:`subprocess.Popen` in a new session whose group is killed on exit."""
    kw.setdefault("text", True)
    proc = subprocess.Popen([str(a) for a in argv], start_new_session=True, **kw)
    try:
        yield proc
    finally:
        kill_group(proc)
        for stream in (proc.stdin, proc.stdout, proc.stderr):
            if stream is not None:
                with contextlib.suppress(OSError):
                    stream.close()


@contextlib.contextmanager
def tmpfs(where: Path, *options: str) -> Iterator[Path]:
    """A tmpfs mounted at ``where`` with ``options`` (e.g. ``size=16k``, ``ro``), unmounted
    on exit; the test is skipped where it cannot be mounted (no mount(8), no privilege)."""
    import pytest

    where.mkdir(parents=True, exist_ok=True)
    opts = ",".join(options) or "defaults"
    try:
        r = run_process(["mount", "-t", "tmpfs", "-o", opts, "tmpfs", where], timeout=20)
    except OSError as exc:  # no mount(8)
        pytest.skip(f"cannot mount a tmpfs here: {exc}")
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs ({opts}) here: {r.stderr.strip() or r.returncode}")
    try:
        yield where
    finally:
        run_process(["umount", "-l", where], timeout=20)


def listen_backlog(port: int) -> int:
    """The backlog of the TCP socket listening on ``port`` (the Send-Q that ``ss -ltn``
    shows for it); the test is skipped where ss(8) cannot tell."""
    import pytest

    try:
        out = run_process(["ss", "-ltnH", f"sport = :{port}"], timeout=10).stdout
    except (OSError, subprocess.TimeoutExpired):
        pytest.skip("ss(8) is not available to read the listening socket's backlog")
    fields = out.split()
    if len(fields) < 3:
        pytest.skip(f"ss(8) shows no listening socket on port {port}: {out!r}")
    return int(fields[2])
