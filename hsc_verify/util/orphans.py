"""Worker processes that die with their parent, even when the parent is SIGKILLed.

A parent killed with SIGKILL runs no clean-up, so its process pools (the
explorer's, loky's, a Dask ``LocalCluster``'s) cannot stop their workers; the
workers are re-parented (to init or a sub-reaper) and would go on computing.
:func:`die_with_parent` is called in each worker (as a pool's initializer, or
at the start of each task: it is idempotent) and arranges two guards:

- on Linux, ``prctl(PR_SET_PDEATHSIG, SIGKILL)``: the kernel kills the worker
  when the thread that created it ends (which for a pool's spawning thread
  can be earlier than the process, so it is used only where the caller says
  the spawner is the main thread);
- everywhere, a daemon thread that polls :func:`os.getppid` every
  ``interval`` seconds and ends the worker with :func:`os._exit` once the
  parent it was started under is gone.

A task that may run in a worker that is not the caller's child (a Dask
worker under its nanny) or that may start only after the caller was killed
(a loky worker still importing) names the caller instead with a
:class:`ProcessId` (boot, pid and start time, so that a later process given
the same pid is not mistaken for it) and calls :func:`die_with`: the worker
ends at once if that process is already gone, and otherwise when it goes. On
another machine (a remote Dask worker) the caller cannot be watched, and
nothing is done.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

__all__ = ["ProcessId", "die_with", "die_with_parent"]

_PR_SET_PDEATHSIG = 1
_GUARD_NAME = "hsc-verify-parent-watchdog"


def _boot_id() -> str | None:
    try:
        return Path("/proc/sys/kernel/random/boot_id").read_text().strip()
    except OSError:  # not Linux
        return None


def _start_and_state(pid: int) -> tuple[int, str] | None:
    """(start time in clock ticks since boot, state letter) of ``pid``, None if none."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text.rsplit(")", 1)[1].split()  # after the command name, which may hold spaces
    return int(fields[19]), fields[0]  # field 22 (starttime) and 3 (state) of proc(5)


@dataclass(frozen=True)
class ProcessId:
    """A process, named so that a later process with the same pid is not taken for it.

    Parameters
    ----------
    boot
        The kernel's boot id (``/proc/sys/kernel/random/boot_id``): another
        value means another machine (or a reboot).
    pid
        Process id.
    start
        Start time, clock ticks after boot (``/proc/<pid>/stat``, field 22).
    """

    boot: str
    pid: int
    start: int

    @classmethod
    def current(cls) -> ProcessId | None:
        """This process, or None where ``/proc`` cannot name it (not Linux)."""
        boot, pid = _boot_id(), os.getpid()
        info = _start_and_state(pid)
        return None if boot is None or info is None else cls(boot, pid, info[0])

    def alive(self) -> bool | None:
        """Whether the process still runs (a zombie has ended); None when it cannot
        be told from here (another machine)."""
        if _boot_id() != self.boot:
            return None
        info = _start_and_state(self.pid)
        return info is not None and info[0] == self.start and info[1] not in ("Z", "X")


def _watch_process(process: ProcessId, interval: float) -> None:
    while True:
        time.sleep(interval)
        if process.alive() is False:
            os._exit(1)  # no clean-up: the process that wanted the result is gone


def die_with(process: ProcessId | None, interval: float = 0.5) -> None:
    """End this process at once if ``process`` has ended, else when it ends (module docstring).

    Parameters
    ----------
    process
        The process to outlive no longer (None, or one on another machine:
        nothing is done).
    interval
        Poll period of the watchdog thread, s.
    """
    if process is None or process.pid == os.getpid():
        return
    alive = process.alive()
    if alive is None:
        return
    if not alive:
        os._exit(1)
    if any(t.name == _GUARD_NAME for t in threading.enumerate()):
        return
    threading.Thread(target=_watch_process, args=(process, interval), name=_GUARD_NAME,
                     daemon=True).start()


def _watch(parent: int, interval: float) -> None:
    while True:
        time.sleep(interval)
        if os.getppid() != parent:
            os._exit(1)  # no clean-up: the parent that wanted the result is gone


def die_with_parent(parent: int | None = None, interval: float = 0.5,
                    pdeathsig: bool = False) -> None:
    """End this process when ``parent`` (default: the current parent) ends.

    Parameters
    ----------
    parent
        The process id of this process's parent, as it was when the worker was
        created (default: :func:`os.getppid` now); the watchdog ends this
        process once :func:`os.getppid` differs from it. A process that is not
        the parent is watched with :func:`die_with` instead.
    interval
        Poll period of the watchdog thread, s.
    pdeathsig
        Also ask the kernel (Linux) for SIGKILL when the creating thread ends;
        only safe when the worker was created by the parent's main thread.
    """
    if any(t.name == _GUARD_NAME for t in threading.enumerate()):
        return
    ppid = os.getppid() if parent is None else int(parent)
    if pdeathsig and sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):  # pragma: no cover - no prctl: the thread suffices
            pass
        if os.getppid() != ppid:  # the parent ended before prctl took effect
            os._exit(1)
    threading.Thread(target=_watch, args=(ppid, interval), name=_GUARD_NAME,
                     daemon=True).start()
