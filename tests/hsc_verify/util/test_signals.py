"""Tests of :mod:`hsc_verify.util.signals`.

Oracles: the module docstring's table, checked with real signals in child
Python processes (each started through :mod:`tests.processes`, the
dispositions it inherits set by ``preexec_fn`` as a background shell or
``nohup`` would): SIGINT raises :class:`KeyboardInterrupt` even when inherited
ignored, SIGTERM and SIGHUP raise :class:`Terminated` (a ``finally`` block
runs) and give the shell's statuses 130, 143 and 129 (128 + the signal
number); an ignored SIGHUP stays ignored. A child without the handlers is
the control (SIGTERM ends it at once, no ``finally``). In this process, on
the main thread and with every handler saved and restored by a fixture:
:func:`signal.getsignal` before, inside and after :func:`stop_signals_handled`,
and nothing changed from a worker thread.
"""

from __future__ import annotations

import os
import signal
import subprocess
import threading

import pytest

from hsc_verify.util.signals import (
    Terminated,
    exit_status,
    handle_stop_signals,
    stop_signals_handled,
)
from tests.hsc_verify.util.children import python_argv
from tests.processes import REAP_S, run_process, spawned

STOPS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)

#: Child: report the inherited disposition, install (unless told not to), signal itself.
CHILD = """
import os, signal, sys, time
from hsc_verify.util.signals import exit_status, handle_stop_signals

def label(h):
    return {signal.SIG_IGN: "SIG_IGN", signal.SIG_DFL: "SIG_DFL"}.get(h, "handler")

sig = signal.Signals[sys.argv[1]]
print("before", label(signal.getsignal(sig)), flush=True)
if sys.argv[2] == "install":
    print("installed", handle_stop_signals(), label(signal.getsignal(sig)), flush=True)
try:
    try:
        os.kill(os.getpid(), sig)
        time.sleep(0.2)  # the handler runs at once; this only leaves it time
    finally:
        print("cleanup", flush=True)
except KeyboardInterrupt as exc:
    print("raised", type(exc).__name__, getattr(exc, "signum", None), flush=True)
    sys.exit(exit_status(exc))
print("not raised", flush=True)
"""


def run_child(signame: str, *, ignored: bool, install: bool = True):
    """Run :data:`CHILD` with ``signame`` inherited as SIG_IGN (``ignored``) or SIG_DFL."""
    sig = signal.Signals[signame]
    inherited = signal.SIG_IGN if ignored else signal.SIG_DFL

    def preexec() -> None:
        signal.signal(sig, inherited)

    r = run_process(python_argv(CHILD, signame, "install" if install else "no"),
                    timeout=30, preexec_fn=preexec)
    assert "Traceback" not in r.stderr, r.stderr
    return r.returncode, r.stdout.splitlines()


# ------------------------------------------------------ real signals ------

@pytest.mark.parametrize(("signame", "ignored", "status", "raised"), [
    ("SIGTERM", False, 143, "raised Terminated 15"),
    ("SIGTERM", True, 143, "raised Terminated 15"),
    ("SIGHUP", False, 129, "raised Terminated 1"),
    ("SIGINT", False, 130, "raised KeyboardInterrupt None"),
    ("SIGINT", True, 130, "raised KeyboardInterrupt None"),
], ids=["TERM", "TERM-inherited-ignored", "HUP", "INT", "INT-inherited-ignored"])
def test_stop_signal_raises_and_gives_the_shell_status(signame, ignored, status, raised):
    code, lines = run_child(signame, ignored=ignored)
    before = "SIG_IGN" if ignored else ("handler" if signame == "SIGINT" else "SIG_DFL")
    assert lines == [f"before {before}", "installed True handler", "cleanup", raised], lines
    assert code == status


def test_sighup_inherited_ignored_stays_ignored():
    """``nohup``: the ignored SIGHUP is respected; the process goes on."""
    code, lines = run_child("SIGHUP", ignored=True)
    assert lines == ["before SIG_IGN", "installed True SIG_IGN", "cleanup", "not raised"]
    assert code == 0


def test_control_without_handlers_sigterm_skips_the_clean_up():
    """Without the handlers SIGTERM's default action ends the process: no ``finally``."""
    code, lines = run_child("SIGTERM", ignored=False, install=False)
    assert code == -signal.SIGTERM
    assert lines == ["before SIG_DFL"]


def test_control_without_handlers_inherited_ignored_sigint_is_lost():
    code, lines = run_child("SIGINT", ignored=True, install=False)
    assert code == 0
    assert lines == ["before SIG_IGN", "cleanup", "not raised"]


@pytest.mark.timeout(30)
def test_sigterm_from_another_process_ends_with_143():
    """The signal sent by the test (not by the child itself) while the child waits."""
    code = """
import sys
from hsc_verify.util.signals import exit_status, handle_stop_signals
handle_stop_signals()
try:
    print("ready", flush=True)
    sys.stdin.readline()
    print("not interrupted", flush=True)
except KeyboardInterrupt as exc:
    print("stopped by", exc, flush=True)
    sys.exit(exit_status(exc))
"""
    with spawned(python_argv(code), stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                 stderr=subprocess.PIPE) as proc:
        assert proc.stdout.readline() == "ready\n", proc.stderr.read()
        os.kill(proc.pid, signal.SIGTERM)
        status = proc.wait(REAP_S)
        rest = proc.stdout.read()
    assert (status, rest) == (143, "stopped by SIGTERM\n")


# ------------------------------------------------------------ in process --

def test_terminated_is_a_keyboard_interrupt():
    assert issubclass(Terminated, KeyboardInterrupt)
    assert not issubclass(Terminated, Exception)
    with pytest.raises(KeyboardInterrupt):
        raise Terminated()


def test_terminated_names_its_signal():
    assert Terminated().signum == signal.SIGTERM == 15
    assert str(Terminated()) == "SIGTERM"
    hup = Terminated(signal.SIGHUP)
    assert hup.signum == 1 and type(hup.signum) is int
    assert str(hup) == "SIGHUP"


def test_exit_status():
    assert exit_status(KeyboardInterrupt()) == 130
    assert exit_status(Terminated()) == 143
    assert exit_status(Terminated(signal.SIGTERM)) == 143
    assert exit_status(Terminated(signal.SIGHUP)) == 129


@pytest.fixture
def saved_handlers():
    """Every stop signal's handler saved before the test and restored after it."""
    if threading.current_thread() is not threading.main_thread():
        pytest.skip("handlers can be set only from the main thread")
    old = {s: signal.getsignal(s) for s in STOPS}
    yield old
    for s, h in old.items():
        signal.signal(s, h if h is not None else signal.SIG_DFL)


def _sentinels() -> dict[signal.Signals, object]:
    """Distinct Python handlers, installed for every stop signal; returned by signal."""
    handlers = {}
    for s in STOPS:
        def handler(signum, frame, s=s):  # never called: only its identity matters
            raise AssertionError(f"sentinel handler of {s!r} called")
        signal.signal(s, handler)
        handlers[s] = handler
    return handlers


def _assert_stop_handlers(sighup_ignored: bool = False) -> None:
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    term = signal.getsignal(signal.SIGTERM)
    assert callable(term)
    with pytest.raises(Terminated) as info:
        term(signal.SIGTERM, None)
    assert info.value.signum == 15
    hup = signal.getsignal(signal.SIGHUP)
    if sighup_ignored:
        assert hup is signal.SIG_IGN
    else:
        assert hup is term
        with pytest.raises(Terminated) as info:
            hup(signal.SIGHUP, None)
        assert info.value.signum == 1


def test_handle_stop_signals_installs_on_the_main_thread(saved_handlers):
    sentinels = _sentinels()
    assert handle_stop_signals() is True
    _assert_stop_handlers()
    for s in STOPS:
        assert signal.getsignal(s) is not sentinels[s]


def test_handle_stop_signals_keeps_an_ignored_sighup(saved_handlers):
    _sentinels()
    signal.signal(signal.SIGHUP, signal.SIG_IGN)
    assert handle_stop_signals() is True
    _assert_stop_handlers(sighup_ignored=True)


def test_stop_signals_handled_restores_the_previous_handlers(saved_handlers):
    sentinels = _sentinels()
    with stop_signals_handled() as installed:
        assert installed is True
        _assert_stop_handlers()
    assert {s: signal.getsignal(s) for s in STOPS} == sentinels


def test_stop_signals_handled_restores_after_an_error(saved_handlers):
    sentinels = _sentinels()
    with pytest.raises(Terminated), stop_signals_handled():
        _assert_stop_handlers()
        raise Terminated()
    assert {s: signal.getsignal(s) for s in STOPS} == sentinels


def test_stop_signals_handled_restores_ignored_and_default(saved_handlers):
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGHUP, signal.SIG_IGN)
    with stop_signals_handled():
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
        assert signal.getsignal(signal.SIGTERM) not in (signal.SIG_DFL, signal.SIG_IGN)
        assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
    assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL
    assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN


def _in_thread(func):
    """``func()`` run in a worker thread: its result, or the exception it raised."""
    out: list[object] = []

    def target() -> None:
        try:
            out.append(("ok", func()))
        except BaseException as exc:  # reported to the test
            out.append(("error", exc))

    t = threading.Thread(target=target)
    t.start()
    t.join(10)
    assert not t.is_alive()
    return out[0]


def test_handle_stop_signals_does_nothing_in_a_worker_thread(saved_handlers):
    sentinels = _sentinels()
    assert _in_thread(handle_stop_signals) == ("ok", False)
    assert {s: signal.getsignal(s) for s in STOPS} == sentinels


def test_stop_signals_handled_does_nothing_in_a_worker_thread(saved_handlers):
    sentinels = _sentinels()

    def block():
        with stop_signals_handled() as installed:
            inside = {s: signal.getsignal(s) for s in STOPS}
        return installed, inside

    result = _in_thread(block)
    assert result[0] == "ok", result
    installed, inside = result[1]
    assert installed is False
    assert inside == sentinels
    assert {s: signal.getsignal(s) for s in STOPS} == sentinels
