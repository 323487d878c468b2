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
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
import time

__all__ = ["die_with_parent"]

_PR_SET_PDEATHSIG = 1
_GUARD_NAME = "hsc-verify-parent-watchdog"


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
        Process id to outlive no longer; default :func:`os.getppid`.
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
