"""Tests of :mod:`hsc_verify.solvers.exact`: the active-set and stacked solver objects.

Oracles: a cold active-set solve for the warm-started one; the bound check of
the stacked solve. The equilibrium itself is checked against Clarabel and the
stacked first-order conditions in ``tests/hsc_verify/game/test_potential.py``.
"""

from __future__ import annotations

import numpy as np
import pytest

from hsc_verify.game.potential import UpdateData
from hsc_verify.params import Weights
from hsc_verify.plant.linear import NX
from hsc_verify.solvers.exact import ExactSolver, StackedSolver
from hsc_verify.solvers.status import Status
from tests.hsc_verify.game.cases import default_game, rel, update_data


def test_stacked_solver_refuses_bounded_game() -> None:
    g = default_game("neutral")
    wg = g.weighted(Weights(0.2, 0.8), Weights(0.8, 0.2))
    d = update_data(g, np.zeros(NX), 0.0, True, 0)
    with pytest.raises(ValueError, match="theta_max"):
        StackedSolver().solve(wg, d)


def test_exact_solver_warm_start_across_updates() -> None:
    """Warm-started from the previous update's working set: same answer as a cold solve."""
    g = default_game("neutral")
    wg = g.weighted(Weights(1.0, 0.0), Weights(0.0, 1.0))
    warm, cold = ExactSolver(), ExactSolver()
    rng = np.random.default_rng(1)
    peak = 0.0
    for X0 in np.linspace(0.0, 150.0, 8):
        d = update_data(g, rng.uniform(-0.3, 0.3, NX), float(X0), True, 0)
        cold.reset()
        a, b = warm.solve(wg, d), cold.solve(wg, d)
        assert a.status is b.status is Status.SOLVED
        assert rel(a.U, b.U) <= 1e-10
        peak = max(peak, float(np.max(np.abs(a.U))))
    # opposite intents in the neutral mode saturate at the bound (game.md), so the
    # working sets really change between these updates
    assert peak == 1.0


def test_exact_solver_reports_nonfinite_data() -> None:
    g = default_game("neutral")
    wg = g.weighted(Weights(0.2, 0.8), Weights(0.8, 0.2))
    s = g.Phi @ np.zeros(NX)
    s[3] = np.nan
    r = ExactSolver().solve(wg, UpdateData(s, np.zeros(100), np.zeros(100)))
    assert r.status is Status.NONFINITE
