"""The progress line of a long step (:mod:`hsc_verify.util.heartbeat`)."""

from __future__ import annotations

import io
import re
import time

import pytest

from hsc_verify.util.heartbeat import Heartbeat


def test_a_line_every_period_while_the_block_runs_and_its_wall_time() -> None:
    buf = io.StringIO()
    t0 = time.perf_counter()
    with Heartbeat("evaluate", every=0.05, stream=buf) as hb:
        time.sleep(0.28)
    wall = time.perf_counter() - t0
    lines = buf.getvalue().splitlines()
    assert 3 <= len(lines) <= 6, lines  # one per 0.05 s of 0.28 s, give or take the scheduler
    assert all(re.fullmatch(r"reproduce: evaluate running, \d+ s", ln) for ln in lines)
    assert hb.seconds is not None and 0.28 <= hb.seconds <= wall
    n = len(lines)
    time.sleep(0.12)
    assert len(buf.getvalue().splitlines()) == n  # nothing after the block


def test_disabled_prints_nothing_and_still_times() -> None:
    buf = io.StringIO()
    with Heartbeat("x", every=0.01, stream=buf, enabled=False) as hb:
        time.sleep(0.05)
    assert buf.getvalue() == "" and hb.seconds >= 0.05


def test_a_closed_stream_ends_the_beat_quietly() -> None:
    buf = io.StringIO()
    buf.close()
    with Heartbeat("x", every=0.01, stream=buf) as hb:
        time.sleep(0.05)
    assert hb.seconds >= 0.05


def test_the_period_must_be_positive() -> None:
    with pytest.raises(ValueError, match="every = 0"):
        Heartbeat("x", every=0)
