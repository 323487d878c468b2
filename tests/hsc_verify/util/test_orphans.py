"""Tests of :func:`hsc_verify.util.orphans.die_with_parent`.

Oracle: the kernel's view of the processes, ``/proc/<pid>/status`` (state and
parent pid; a zombie has ended). A test starts a *middle* process (through
:func:`tests.processes.spawned`: own session, its group killed at the end),
which starts a *grandchild* that arms (or, for the control, does not arm)
:func:`die_with_parent` and writes its pid to a file; the test then SIGKILLs
the middle process only -- no clean-up can run in it -- and watches the
grandchild, re-parented to init or a sub-reaper: armed, it must be gone within
``interval`` + 1 s (with ``pdeathsig`` and a watchdog too slow to matter, at
once); not armed, it must still run then (the control that lets the first
test fail). The grandchild stays in the middle process's group, so the group
kill at the end of every test reaps a survivor.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from hsc_verify.util.orphans import _GUARD_NAME
from tests.hsc_verify.util.children import proc_state, python_argv
from tests.processes import REAP_S, run_process, spawned

pytestmark = pytest.mark.skipif(not Path("/proc/self/status").exists(),
                                reason="needs /proc to watch the processes")

#: Longest wait for a process to start and write its pid, s.
START_S = 15.0

#: The middle process: start the grandchild (argv[2:]; stderr to argv[1]), then wait.
MIDDLE = """
import subprocess, sys, time
with open(sys.argv[1], "w") as err:
    subprocess.Popen(sys.argv[2:], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                     stderr=err)
time.sleep(60)
"""

#: The grandchild: arm die_with_parent as told, publish "pid ppid", then wait.
GRANDCHILD = """
import os, sys, time
from hsc_verify.util.orphans import die_with_parent
pidfile, mode, interval = sys.argv[1], sys.argv[2], float(sys.argv[3])
if mode == "armed":
    die_with_parent(interval=interval)
elif mode == "pdeathsig":
    die_with_parent(interval=interval, pdeathsig=True)
with open(pidfile + ".part", "w") as f:
    f.write(f"{os.getpid()} {os.getppid()}\\n")
os.replace(pidfile + ".part", pidfile)
time.sleep(60)
"""


def alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie, or a process gone, has ended)."""
    state = proc_state(pid)
    return state is not None and state[0] not in ("Z", "X")


def wait_until(predicate, limit: float, step: float = 0.01) -> float | None:
    """Seconds until ``predicate()`` held (polled every ``step``), None if not within ``limit``."""
    t0 = time.monotonic()
    while True:
        if predicate():
            return time.monotonic() - t0
        if time.monotonic() - t0 > limit:
            return None
        time.sleep(step)


@contextlib.contextmanager
def family(tmp_path: Path, mode: str, interval: float) -> Iterator[tuple[int, int]]:
    """A middle process and its grandchild (``mode``: armed, pdeathsig, none), both
    running; yields (middle pid, grandchild pid). The middle's group is killed after."""
    pidfile = tmp_path / "grandchild.pid"
    errfile = tmp_path / "grandchild.err"
    grandchild = python_argv(GRANDCHILD, pidfile, mode, interval)
    with spawned(python_argv(MIDDLE, errfile, *grandchild),
                 stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                 stderr=subprocess.DEVNULL) as middle:
        started = wait_until(pidfile.exists, START_S)
        assert started is not None, errfile.read_text() if errfile.exists() else "no grandchild"
        pid, ppid = map(int, pidfile.read_text().split())
        assert ppid == middle.pid
        assert alive(pid) and proc_state(pid)[1] == middle.pid
        try:
            yield middle.pid, pid
        finally:
            with contextlib.suppress(ProcessLookupError):
                os.kill(middle.pid, signal.SIGKILL)
            middle.wait(REAP_S)
    # the group kill reached the grandchild too
    assert wait_until(lambda: not alive(pid), REAP_S) is not None, f"{pid} left running"


def kill_middle(middle: int) -> None:
    """SIGKILL the middle process (no clean-up can run) and wait until it has ended."""
    os.kill(middle, signal.SIGKILL)
    assert wait_until(lambda: not alive(middle), REAP_S) is not None


@pytest.mark.timeout(60)
def test_armed_grandchild_dies_with_its_killed_parent(tmp_path):
    interval = 0.2
    with family(tmp_path, "armed", interval) as (middle, grandchild):
        kill_middle(middle)
        took = wait_until(lambda: not alive(grandchild), interval + 1.0)
        assert took is not None, f"grandchild {grandchild} still runs: {proc_state(grandchild)}"


@pytest.mark.timeout(60)
def test_unarmed_grandchild_survives_its_killed_parent(tmp_path):
    """The control: without :func:`die_with_parent` the orphan goes on (re-parented)."""
    interval = 0.2
    with family(tmp_path, "none", interval) as (middle, grandchild):
        kill_middle(middle)
        time.sleep(interval + 1.0)
        assert alive(grandchild)
        assert proc_state(grandchild)[1] != middle  # an orphan now


@pytest.mark.timeout(60)
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_pdeathsig_kills_at_once(tmp_path):
    """With ``pdeathsig`` the kernel's SIGKILL ends it, long before a 30 s watchdog would."""
    with family(tmp_path, "pdeathsig", 30.0) as (middle, grandchild):
        kill_middle(middle)
        took = wait_until(lambda: not alive(grandchild), 1.0)
        assert took is not None, f"grandchild {grandchild} still runs: {proc_state(grandchild)}"


def _finished_pid() -> int:
    """The pid of a process that has ended (a parent already gone)."""
    with spawned([sys.executable, "-c", "pass"]) as p:
        assert p.wait(REAP_S) == 0
    return p.pid


ARMED_LATE = """
import sys, time
from hsc_verify.util.orphans import die_with_parent
die_with_parent(parent=int(sys.argv[1]), interval=float(sys.argv[2]), pdeathsig=sys.argv[3] == "1")
print("armed", flush=True)
time.sleep(20)
print("survived", flush=True)
"""


@pytest.mark.parametrize(("pdeathsig", "stdout"), [(False, "armed\n"), (True, "")],
                         ids=["watchdog", "pdeathsig"])
def test_parent_gone_before_the_call_ends_the_process(pdeathsig, stdout):
    """Named a parent that has already ended, the worker ends: after one poll (status 1
    from ``os._exit``), or in the call itself with ``pdeathsig``."""
    interval = 0.1
    t0 = time.monotonic()
    r = run_process(python_argv(ARMED_LATE, _finished_pid(), interval, int(pdeathsig)),
                    timeout=30)
    took = time.monotonic() - t0
    assert (r.returncode, r.stdout) == (1, stdout), r.stderr
    assert took < 10, took


IDEMPOTENT = """
import sys, threading, time
from hsc_verify.util.orphans import die_with_parent
die_with_parent(interval=0.05)
# armed again, naming a parent already gone: would end the process at once if not a no-op
die_with_parent(parent=int(sys.argv[1]), interval=0.05, pdeathsig=True)
time.sleep(0.3)  # several polls while the real parent (the test) lives
print([t.name for t in threading.enumerate() if t is not threading.main_thread()])
"""


def test_second_call_starts_no_second_watchdog():
    r = run_process(python_argv(IDEMPOTENT, _finished_pid()), timeout=30)
    assert r.returncode == 0, (r.returncode, r.stderr)
    assert r.stdout == f"[{_GUARD_NAME!r}]\n"
    assert _GUARD_NAME == "hsc-verify-parent-watchdog"
