"""How a training stops on a signal: finish the episode, save, then raise.

The first SIGINT, SIGTERM or SIGHUP (SIGHUP unless inherited as ignored,
``nohup``) only sets a flag (:class:`StopFlag`), which the training loop of
:mod:`hsc_verify.adapt.train` reads after each episode; once the checkpoint
and the state are saved it raises :class:`KeyboardInterrupt` (SIGINT) or
:class:`~hsc_verify.util.signals.Terminated` (the others; the command line
exits 130, 143 or 129). A second signal interrupts at once. SIGINT is handled
even when the process inherited it as ignored.
"""

from __future__ import annotations

import signal
import threading
from typing import Any

from ..util.signals import Terminated

__all__ = ["StopFlag", "stop_exception", "stop_signals"]


def stop_signals() -> tuple[int, ...]:
    """SIGINT and SIGTERM; SIGHUP too unless it is ignored (inherited so from ``nohup``)."""
    sigs = [signal.SIGINT, signal.SIGTERM]
    hup = getattr(signal, "SIGHUP", None)
    if hup is not None and signal.getsignal(hup) is not signal.SIG_IGN:
        sigs.append(hup)
    return tuple(sigs)


def stop_exception(signum: int) -> KeyboardInterrupt:
    """What a stop by ``signum`` raises: KeyboardInterrupt (SIGINT) or Terminated."""
    return KeyboardInterrupt() if signum == signal.SIGINT else Terminated(signum)


class StopFlag:
    """First stop signal: finish the episode, checkpoint, stop. Second: interrupt at once.

    The signals are those of :func:`stop_signals`; the handlers are installed
    whatever the process inherited (SIGINT ignored included) and the previous
    ones restored on exit. Outside the main thread nothing is installed.

    Attributes
    ----------
    signum
        The first stop signal received, or None.
    """

    def __init__(self) -> None:
        self.signum: int | None = None
        self._old: dict[int, Any] = {}

    @property
    def stop(self) -> bool:
        """Whether a stop signal arrived."""
        return self.signum is not None

    def __enter__(self) -> StopFlag:
        if threading.current_thread() is threading.main_thread():
            for s in stop_signals():
                self._old[s] = signal.signal(s, self._handle)
        return self

    def _handle(self, signum: int, frame: Any) -> None:
        if self.signum is not None:
            raise stop_exception(signum)
        self.signum = signum

    def raise_if_stopped(self) -> None:
        """Raise the exception of the stop signal received (:func:`stop_exception`), if any."""
        if self.signum is not None:
            raise stop_exception(self.signum)

    def __exit__(self, *exc: Any) -> None:
        for s, old in self._old.items():
            signal.signal(s, old if old is not None else signal.SIG_DFL)
        self._old = {}
