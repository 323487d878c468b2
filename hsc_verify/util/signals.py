"""Signals a command handles itself, whatever it inherited.

A process started from a background shell (``cmd &`` in a script, cron, many
CI runners) inherits SIGINT as *ignored*; one stopped by a service manager or
``kill`` gets SIGTERM, whose default action ends it at once, without
``finally`` blocks: no checkpoint saved, temporary files left behind. The
command line therefore installs its own handlers before any work:

- SIGINT raises :class:`KeyboardInterrupt` (Python's default, restored even
  where the signal was inherited as ignored);
- SIGTERM raises :class:`Terminated`, a subclass of :class:`KeyboardInterrupt`,
  so that every path that saves or cleans up on Ctrl-C does the same on
  SIGTERM, and the command ends with exit status 143 (128 + 15) instead of 130;
- SIGHUP (the terminal closed) the same, exit status 129, unless it was
  inherited as ignored (``nohup``), which is then respected.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType

__all__ = ["Terminated", "exit_status", "handle_stop_signals", "stop_signals_handled"]


class Terminated(KeyboardInterrupt):
    """SIGTERM (or SIGHUP) arrived: raised like Ctrl-C so that the same clean-up runs."""

    def __init__(self, signum: int = signal.SIGTERM) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = int(signum)


def _raise_terminated(signum: int, frame: FrameType | None) -> None:
    raise Terminated(signum)


def handle_stop_signals() -> bool:
    """Install the SIGINT and SIGTERM handlers of the module docstring.

    Only the main thread of the main interpreter may set handlers; elsewhere
    (a command called from a worker thread, as the tests do) nothing changes.

    Returns
    -------
    bool
        Whether the handlers were installed.
    """
    if threading.current_thread() is not threading.main_thread():
        return False
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, _raise_terminated)
    if signal.getsignal(signal.SIGHUP) is not signal.SIG_IGN:
        signal.signal(signal.SIGHUP, _raise_terminated)
    return True


@contextmanager
def stop_signals_handled() -> Iterator[bool]:
    """:func:`handle_stop_signals` for the duration of a block; the previous handlers after."""
    if threading.current_thread() is not threading.main_thread():
        yield False
        return
    signums = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
    old = [signal.getsignal(s) for s in signums]
    handle_stop_signals()
    try:
        yield True
    finally:
        for s, h in zip(signums, old, strict=True):
            signal.signal(s, h if h is not None else signal.SIG_DFL)


def exit_status(exc: KeyboardInterrupt) -> int:
    """The shell's exit status for a stop: 130 after SIGINT, 143 after SIGTERM, 129 after SIGHUP."""
    return 128 + (exc.signum if isinstance(exc, Terminated) else int(signal.SIGINT))
