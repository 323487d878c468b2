"""Shared, cached models of the nonlinear-game tests (building one costs seconds).

Not a test module (no ``test_`` prefix); imported by the game, solver, engine
and report tests so that one process builds each model's CasADi functions and
IPOPT problems once.
"""

from __future__ import annotations

from functools import cache

import numpy as np

from hsc_verify.config import load_config
from hsc_verify.game.nl_game import NLUpdateData, NonlinearWeightedGame
from hsc_verify.sim import RunResult, Setup, run
from hsc_verify.solvers.exact import ExactSolver

__all__ = ["linear_run", "nl_setup", "nl_weighted", "update_at"]


@cache
def nl_setup(mode: str = "neutral", *sets: str) -> Setup:
    """The mode's model with ``mpc.prediction = nonlinear`` and the extra ``--set`` items."""
    return Setup.build(load_config(sets=["mpc.prediction=nonlinear", *sets]), mode)


@cache
def nl_weighted(w_hr: float, w_ar: float, mode: str = "neutral",
                *sets: str) -> NonlinearWeightedGame:
    s = nl_setup(mode, *sets)
    return s.nl_weighted(s.human(w_hr), s.automation(w_ar))


@cache
def linear_run(mode: str, w_hr: float, w_ar: float, *sets: str) -> RunResult:
    """The linear game's exact closed loop on the nonlinear plant (scenario states)."""
    s = Setup.build(load_config(sets=list(sets)), mode)
    return run(s, w_hr, w_ar, ExactSolver(), "nonlinear", certify=False)


def update_at(setup: Setup, r: RunResult, j: int) -> NLUpdateData:
    """The nonlinear game's data at update j of a finished run."""
    k = j * setup.mpc.steps_per_update
    if k == 0:
        return setup.nl_update_data(np.zeros(8), 0.0)
    return setup.nl_update_data(r.x[k - 1], float(r.X[k - 1]))
