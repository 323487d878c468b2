"""Tests of :mod:`hsc_verify.solvers.recording`: the wrapper that keeps every update's record.

Oracles: the wrapped solver (its declarations, and a closed loop run with it
bare, bit for bit); the closed loop's own count of updates.
"""

from __future__ import annotations

import numpy as np
import pytest

from hsc_verify.sim import Setup, run
from hsc_verify.solvers import (
    SOLVERS,
    RecordingSolver,
    SolverError,
    Status,
    make_solver,
    paper_accept,
)
from hsc_verify.solvers.base import DECLARATIONS


@pytest.mark.parametrize("entry", [pytest.param(e, id=f"{e.prediction}-{e.name}")
                                   for e in SOLVERS])
def test_the_wrapper_declares_what_its_solver_declares(entry) -> None:
    inner = entry.cls()
    rec = RecordingSolver(inner)
    for attr in DECLARATIONS:
        assert getattr(rec, attr) == getattr(inner, attr), attr


@pytest.mark.parametrize("name", ["exact", "ibr"])
def test_a_recorded_closed_loop_is_the_bare_one_and_keeps_every_update(cfg, name) -> None:
    s = Setup.build(cfg.with_values({"scenario.duration": 2.0}), "neutral")
    bare = run(s, 0.2, 0.8, make_solver(name, cfg), certify=False, accept=paper_accept(name))
    rec = RecordingSolver(make_solver(name, cfg))
    r = run(s, 0.2, 0.8, rec, certify=False, accept=rec.accept)
    np.testing.assert_array_equal(r.U, bare.U)
    np.testing.assert_array_equal(r.x, bare.x)
    assert len(rec.statuses) == len(rec.records) == r.U.shape[0]
    assert all(st in rec.accept for st in rec.statuses)
    assert (Status.MAX_ITER in rec.statuses) == (name == "ibr")
    rec.reset()
    assert rec.statuses == [] and rec.records == []


def test_a_failure_names_the_wrapped_solver(cfg) -> None:
    """The wrapper refused by the closed loop is named as its solver (the same error)."""
    s = Setup.build(cfg.with_values({"scenario.duration": 1.0}), "neutral")
    with pytest.raises(SolverError) as bare:
        run(s, 0.2, 0.8, make_solver("ibr", cfg), certify=False)
    with pytest.raises(SolverError) as wrapped:
        run(s, 0.2, 0.8, RecordingSolver(make_solver("ibr", cfg)), certify=False)
    assert str(wrapped.value) == str(bare.value) and "ibr failed at update" in str(bare.value)
