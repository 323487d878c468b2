"""Tests of :mod:`hsc_verify.adapt.stopping`: the stop signals of a training.

Oracle: real signals sent to this process (the handlers under test are the
ones installed; nothing is called by hand).
"""

from __future__ import annotations

import os
import signal

import pytest

from hsc_verify.adapt.stopping import StopFlag
from hsc_verify.util.signals import Terminated

pytestmark = [pytest.mark.timeout(120), pytest.mark.usefixtures("handlers_restored")]


# ------------------------------------------------------------------ signals
@pytest.mark.parametrize(("signum", "exc"), [(signal.SIGINT, KeyboardInterrupt),
                                             (signal.SIGTERM, Terminated),
                                             (signal.SIGHUP, Terminated)])
def test_first_signal_flags_second_interrupts(signum: int, exc: type) -> None:
    with StopFlag() as flag:
        os.kill(os.getpid(), signum)
        assert flag.stop and flag.signum == signum
        with pytest.raises(exc) as ei:
            os.kill(os.getpid(), signum)
    assert isinstance(ei.value, Terminated) == (signum != signal.SIGINT)
    if signum != signal.SIGINT:
        assert ei.value.signum == signum


@pytest.mark.parametrize(("signum", "status"), [(signal.SIGINT, None),
                                                (signal.SIGTERM, signal.SIGTERM),
                                                (signal.SIGHUP, signal.SIGHUP)])
def test_raise_if_stopped_raises_the_signals_exception(signum: int, status: int | None) -> None:
    with StopFlag() as flag:
        flag.raise_if_stopped()  # nothing yet
        os.kill(os.getpid(), signum)
    with pytest.raises(KeyboardInterrupt) as ei:
        flag.raise_if_stopped()
    assert getattr(ei.value, "signum", None) == status


def test_sigint_is_handled_when_inherited_as_ignored() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    with StopFlag() as flag:
        os.kill(os.getpid(), signal.SIGINT)
        assert flag.signum == signal.SIGINT
    assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN  # restored


def test_sighup_inherited_as_ignored_stays_ignored() -> None:
    signal.signal(signal.SIGHUP, signal.SIG_IGN)
    with StopFlag() as flag:
        assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
        os.kill(os.getpid(), signal.SIGHUP)
        assert not flag.stop
        assert signal.getsignal(signal.SIGTERM) == flag._handle
