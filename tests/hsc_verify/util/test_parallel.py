"""The parallel executor: every backend returns every call's result exactly once."""

from __future__ import annotations

import os

import joblib
import pytest

from hsc_verify.util.parallel import execute, worker_count


def _square_pid(k: int) -> tuple[int, int, int]:
    return k, k * k, os.getpid()


@pytest.mark.parametrize("backend", ["sequential", "loky"])
def test_every_call_once_whatever_the_order(backend: str) -> None:
    calls = (joblib.delayed(_square_pid)(k) for k in range(7))
    out = list(execute(calls, backend, 2, None, None, 7))
    assert sorted((k, v) for k, v, _ in out) == [(k, k * k) for k in range(7)]
    pids = {p for *_, p in out}
    if backend == "sequential":
        assert pids == {os.getpid()}  # run here, in this process
    else:
        assert os.getpid() not in pids  # run in worker processes


def test_one_loky_worker_runs_here() -> None:
    """loky with a single task (or worker) runs in this process, as sequential does."""
    out = list(execute([joblib.delayed(_square_pid)(3)], "loky", -1, None, None, 1))
    assert out == [(3, 9, os.getpid())]


def test_worker_count() -> None:
    assert worker_count(-1) == joblib.cpu_count()
    assert worker_count(0) == 1
    assert worker_count(3) == 3
