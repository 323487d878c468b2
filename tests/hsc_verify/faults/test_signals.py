"""Signals through the real command line (issue 19, items 1, 2 and 5).

A long command stopped by SIGTERM (a service manager, ``kill``) ends as it
does on Ctrl-C: its clean-up runs, it says so in one line, and it exits with
the shell's status for the signal (143; SIGHUP 129; SIGINT 130, also when
SIGINT was inherited as ignored, as from a background shell). It leaves no
temporary file, and no process of its session behind. After SIGKILL, which
no process can handle, its pool workers still do not outlive it
(:func:`hsc_verify.util.orphans.die_with_parent`).

``map``, ``conflicts`` and ``evaluate`` are not resumable: on a stop they keep
no partial result (nothing is written, as on Ctrl-C). ``train`` saves a
checkpoint (``test_checkpoints.py``).
"""

from __future__ import annotations

import signal
import subprocess
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import pytest

from tests.hsc_verify.faults.conftest import CLI
from tests.processes import spawned

pytestmark = pytest.mark.timeout(180)

#: Longest a stopped command may take to end, s.
STOP_S = 30.0
#: Longest the workers of a killed command may outlive it, s (their watchdog
#: polls every 0.5 s; the kernel's parent-death signal is immediate).
ORPHAN_S = 5.0


def _session(sid: int) -> list[int]:
    """Live (not zombie) processes of session ``sid``."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            text = stat.read_text()
        except OSError:
            continue
        fields = text.rsplit(")", 1)[1].split()
        if int(fields[3]) == sid and fields[0] != "Z":  # state, ppid, pgrp, session
            out.append(int(stat.parent.name))
    return out


def _wait_session_gone(sid: int, seconds: float) -> list[int]:
    deadline = time.monotonic() + seconds
    while (left := _session(sid)) and time.monotonic() < deadline:
        time.sleep(0.1)
    return left


def _wait_sweep(sid: int, seconds: float = 60.0) -> None:
    """Wait until session ``sid`` has its pool workers (three or more live processes:
    the command and two workers), that is, until its sweep runs."""
    deadline = time.monotonic() + seconds
    while len(_session(sid)) < 3 and time.monotonic() < deadline:
        time.sleep(0.05)


def _cmdlines(pids: Sequence[int]) -> list[str]:
    out = []
    for p in pids:
        try:
            out.append(Path(f"/proc/{p}/cmdline").read_bytes().replace(b"\0", b" ").decode())
        except OSError:
            pass
    return out


def _leftovers(directory: Path) -> list[str]:
    """Temporary or partial files in ``directory`` (recursively)."""
    return sorted(str(p.relative_to(directory)) for p in directory.rglob("*")
                  if p.name.startswith(".") or p.name.endswith((".tmp", ".part")))


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _terminal_sighup() -> None:
    """SIGHUP as in a terminal session: the test suite may run under nohup, whose
    ignored SIGHUP the command would inherit (and rightly keep: the next test)."""
    signal.signal(signal.SIGHUP, signal.SIG_DFL)


def _stop(argv: Sequence[object], signum: int, after: float = 0.3,
          preexec: Callable[[], None] | None = None) -> tuple[int, list[str], list[int]]:
    """Run ``hsc-verify argv``, send ``signum`` ``after`` s after its sweep started (its
    pool workers are up; a fixed wait from the start cost seconds, or on a loaded machine
    reached the command before its sweep): (status, stderr lines, processes of its
    session still alive ``ORPHAN_S`` s after it ended)."""
    if not CLI.exists():
        pytest.skip(f"console script {CLI} is not installed (pip install -e .)")
    with spawned([CLI, *argv], stdout=subprocess.DEVNULL, stderr=-1,
                 preexec_fn=preexec) as proc:
        err: list[str] = []
        reader = threading.Thread(target=lambda: err.extend(proc.stderr), daemon=True)
        reader.start()  # all of stderr, while it runs and stops
        _wait_sweep(proc.pid)
        time.sleep(after)
        assert proc.poll() is None, err
        proc.send_signal(signum)
        proc.wait(STOP_S)
        reader.join(STOP_S)
        left = _wait_session_gone(proc.pid, ORPHAN_S)
        lines = [ln for ln in "".join(err).replace("\r", "\n").splitlines() if ln.strip()]
        return proc.returncode, lines, left


@pytest.mark.parametrize(("signum", "status", "line", "preexec"), [
    (signal.SIGTERM, 143, "hsc-verify: stopped by SIGTERM", None),
    (signal.SIGHUP, 129, "hsc-verify: stopped by SIGHUP", _terminal_sighup),
    (signal.SIGINT, 130, "hsc-verify: interrupted", _ignore_sigint),
], ids=["sigterm", "sighup", "sigint-inherited-ignored"])
def test_map_stops_cleanly(tmp_path: Path, signum: int, status: int, line: str,
                           preexec: Callable[[], None] | None) -> None:
    out = tmp_path / "maps"
    code, lines, left = _stop(["map", "--mode", "neutral", "--grid", "101", "--out",
                               out / "m.nc"], signum, preexec=preexec)
    assert code == status, lines
    assert lines[-1] == line, lines
    assert not any("Traceback" in ln for ln in lines), lines
    assert not left, _cmdlines(left)
    assert list(out.iterdir()) == []  # nothing written, no temporary file


def test_an_inherited_ignored_sighup_is_kept(tmp_path: Path) -> None:
    """Under nohup (SIGHUP inherited as ignored) a hangup does not stop the command; a
    SIGTERM still does, cleanly."""
    if not CLI.exists():
        pytest.skip(f"console script {CLI} is not installed (pip install -e .)")

    def nohup() -> None:
        signal.signal(signal.SIGHUP, signal.SIG_IGN)

    out = tmp_path / "maps"
    with spawned([CLI, "map", "--mode", "neutral", "--grid", "101", "--out", out / "m.nc"],
                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                 preexec_fn=nohup) as proc:
        _wait_sweep(proc.pid)
        time.sleep(0.3)
        proc.send_signal(signal.SIGHUP)
        time.sleep(1.0)
        assert proc.poll() is None  # still running
        proc.send_signal(signal.SIGTERM)
        proc.wait(STOP_S)
        assert proc.returncode == 143
    assert not _wait_session_gone(proc.pid, ORPHAN_S)
    assert list(out.iterdir()) == []


@pytest.mark.parametrize("argv", [
    ["conflicts", "--forms", "narrow_perception"],
    ["evaluate", "--seeds", "50"],
    ["population", "--n", "30"],
], ids=["conflicts", "evaluate", "population"])
def test_reports_stop_cleanly_on_sigterm(tmp_path: Path, argv: list[str]) -> None:
    out = tmp_path / "report"
    code, lines, left = _stop([*argv, "--out", out], signal.SIGTERM)
    assert code == 143, lines
    assert lines[-1] == "hsc-verify: stopped by SIGTERM", lines
    assert not any("Traceback" in ln for ln in lines), lines
    assert not left, _cmdlines(left)
    assert _leftovers(out) == []
    assert not list(out.glob("*.nc"))  # no data set, not even a half-written one


@pytest.mark.parametrize("backend", ["loky", "dask"])
def test_map_workers_die_with_a_killed_command(tmp_path: Path, backend: str) -> None:
    """SIGKILL to the command alone (not its group): its workers follow it."""
    if not CLI.exists():
        pytest.skip(f"console script {CLI} is not installed (pip install -e .)")
    if backend == "dask":
        pytest.importorskip("distributed", reason="dask.distributed is not installed")
    with spawned([CLI, "map", "--mode", "neutral", "--grid", "101", "--backend", backend,
                  "--out", tmp_path / "m.nc"], stdout=-1, stderr=-1) as proc:
        _wait_sweep(proc.pid)
        time.sleep(0.5)  # the sweep is running
        workers = [p for p in _session(proc.pid) if p != proc.pid]
        assert len(workers) >= 2, _cmdlines(_session(proc.pid))
        proc.kill()
        proc.wait(10)
        left = _wait_session_gone(proc.pid, ORPHAN_S)
        assert not left, _cmdlines(left)
