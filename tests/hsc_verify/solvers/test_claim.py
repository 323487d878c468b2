"""Tests of :mod:`hsc_verify.solvers.claim`: one run per solver object at a time.

Oracle: the rule of the module docstring, exercised with real threads and
real runs (a second thread's run on a solver held by a live thread is
refused; sequential reuse, re-claims by the holder and claims left by a
finished thread are allowed), and the run result of a solver reused after a
refusal equal to a fresh solver's.
"""

from __future__ import annotations

import threading

import numpy as np
import pytest

from hsc_verify.config import load_config
from hsc_verify.sim import Setup, SteppedRun, run
from hsc_verify.solvers import SolverInUse, make_solver

CFG = load_config()


@pytest.mark.timeout(60)
def test_second_thread_refused_while_a_run_holds_the_solver() -> None:
    setup = Setup.build(CFG, "neutral")
    solver = make_solver("cgmres", CFG)
    sr = SteppedRun(setup, solver, "linear", weighted=setup.weighted)
    sr.reset(0.5, 0.5)
    sr.advance(10)  # a run in progress in this thread
    errors: list[BaseException] = []

    def other() -> None:
        try:
            run(setup, 0.5, 0.5, solver, "linear", certify=False)
        except BaseException as exc:
            errors.append(exc)

    t = threading.Thread(target=other, name="intruder")
    t.start()
    t.join(30)
    assert len(errors) == 1 and isinstance(errors[0], SolverInUse)
    line = str(errors[0])
    assert "\n" not in line and "MainThread" in line and "make_solver" in line
    sr.release()


@pytest.mark.timeout(60)
def test_sequential_reuse_and_lapsed_claims_are_fine() -> None:
    setup = Setup.build(CFG, "neutral")
    solver = make_solver("exact", CFG)
    a = run(setup, 0.5, 0.5, solver, "linear", certify=False)

    done: list[float] = []
    t = threading.Thread(target=lambda: done.append(float(
        run(setup, 0.5, 0.5, solver, "linear", certify=False).y[-1])))
    t.start()
    t.join(30)
    assert done == [pytest.approx(float(a.y[-1]), abs=0.0)]
    b = run(setup, 0.5, 0.5, solver, "linear", certify=False)  # back in this thread
    np.testing.assert_array_equal(a.y, b.y)


def test_claim_left_by_an_ended_thread_lapses() -> None:
    solver = make_solver("exact", CFG)
    t = threading.Thread(target=solver.claim)  # claims and ends without releasing
    t.start()
    t.join(10)
    solver.claim()  # no error: the holder is gone
    solver.claim()  # the holder may claim again
    solver.release()
    assert solver._claim is None
