"""Tests of :mod:`hsc_verify.sim.driver` and the run's game cache (:mod:`hsc_verify.sim.sides`).

Oracles: the game driver's move is by definition the first move of the
equilibrium of its own game (checked against a direct solve of that game);
the least-recently-used rule of the cache, counted by the builds it makes.
"""

from __future__ import annotations

import numpy as np
import pytest

from hsc_verify.config import load_config
from hsc_verify.params import Weights
from hsc_verify.sim import Setup, SteppedRun
from hsc_verify.sim.driver import DriverMove, GameDriver
from hsc_verify.sim.sides import GameCache
from hsc_verify.solvers import ExactSolver


def test_game_driver_moves_with_the_first_move_of_its_equilibrium() -> None:
    s = Setup.build(load_config(), "neutral")
    sr = SteppedRun(s, ExactSolver(), weighted=s.weighted)  # the Setup's cache
    sr.reset(0.3, 0.7)
    sr.advance(200)  # a window: the driver's state is mid-run
    x = sr.x.copy()
    drv = sr.driver
    drv.begin_window(0.7)
    j = sr.k // s.mpc.steps_per_update
    mv = drv.move(j, x, sr.X)
    assert isinstance(mv, DriverMove) and mv.equilibrium is not None
    wg = s.weighted(s.human(0.3), s.automation(0.7))
    b = wg.coef * s.scenario.offset * sr.paths.SG[j] - wg.GtPhi @ x
    direct = ExactSolver().solve_rhs(wg, b)
    np.testing.assert_allclose(mv.equilibrium.U, direct.U, rtol=1e-12, atol=1e-12)
    assert mv.theta == pytest.approx(float(direct.U[0]), abs=1e-12)
    assert mv.game is wg


def test_game_driver_refuses_a_move_outside_a_window() -> None:
    drv = GameDriver(lambda w_ar: pytest.fail("no window is begun"))
    with pytest.raises(RuntimeError, match="begin_window"):
        drv.move(0, np.zeros(8), 0.0)


def test_game_cache_evicts_the_least_recently_used_pair() -> None:
    built: list[tuple[float, float]] = []

    def build(wh: Weights, wa: Weights) -> tuple[float, float]:
        built.append((wh.w_R, wa.w_R))
        return (wh.w_R, wa.w_R)

    cache = GameCache(build, 2)  # type: ignore[arg-type]
    w = [Weights.convention(v, 1.0) for v in (0.1, 0.2, 0.3)]
    cache.get(w[0], w[0])
    cache.get(w[1], w[1])
    cache.get(w[0], w[0])  # used again: (0.2, 0.2) is now the oldest
    cache.get(w[2], w[2])  # evicts (0.2, 0.2)
    cache.get(w[0], w[0])
    assert len(built) == 3
    cache.get(w[1], w[1])
    assert built[-1] == (0.2, 0.2) and len(built) == 4
