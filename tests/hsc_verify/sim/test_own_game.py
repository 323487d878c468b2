"""Tests of :mod:`hsc_verify.sim.own_game`: a game driver with its own model.

Oracles: with no deviation the driver's own game is the model's game, so the
two-game run equals the single-game run exactly (drivers.md: the deviations
default to ``human.*``); every equilibrium of the driver is certified in its
own game (exact solver: Nash gap at rounding level); the y -> -y mirror
symmetry of drivers.md; the OU noise's closed-form stationary variance and
one-step correlation e^{-dt/tau}, and its seed.
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pytest

from hsc_verify.config import ConfigError, load_config
from hsc_verify.sim import PlantKind, RunResult, Setup, SteppedRun, run
from hsc_verify.sim.own_game import DriverDeviations, OwnGameDriver
from hsc_verify.solvers import ExactSolver

DEVIANT = DriverDeviations(k=4.5, b=0.3, w_theta=2.0, n_predict=60)


@cache
def setup(mode: str = "neutral") -> Setup:
    return Setup.build(load_config(), mode)


def own_run(s: Setup, w_hr: float, w_ar: float, dev: DriverDeviations) -> RunResult:
    drv = OwnGameDriver(s, dev, ExactSolver(), PlantKind.LINEAR,
                        s.perceptions[0].delay_updates(s.mpc.dt))
    sr = SteppedRun(s, ExactSolver(), weighted=s.weighted, driver=drv)
    sr.reset(w_hr, w_ar)
    sr.advance(sr.n_steps)
    return sr.result(certify=True)


def test_no_deviation_is_the_single_game_run() -> None:
    s = setup()
    assert DriverDeviations(k=3.0, b=0.5).none_for(s)
    ref = run(s, 0.2, 0.8, ExactSolver())
    r = own_run(s, 0.2, 0.8, DriverDeviations())
    np.testing.assert_array_equal(r.x, ref.x)
    np.testing.assert_array_equal(r.U, ref.U)


def test_the_drivers_equilibria_are_certified_in_its_own_game() -> None:
    r = own_run(setup("assistive"), 0.2, 0.2, DEVIANT)
    assert r.games_gap is not None and r.games_kkt is not None
    assert np.nanmax(r.games_gap[:, 0]) < 1e-8 and np.nanmax(r.games_kkt[:, 0]) < 1e-9
    assert r.metrics["certified"]
    assert not DEVIANT.none_for(setup("assistive"))


def test_the_drivers_arm_is_the_plants() -> None:
    s = setup()
    drv = OwnGameDriver(s, DEVIANT, ExactSolver(), PlantKind.LINEAR, 0)
    assert (drv.impedances.k_H, drv.impedances.b_H) == (4.5, 0.3)
    assert (drv.impedances.k_A, drv.impedances.b_A) == (s.impedances.k_A, s.impedances.b_A)
    assert drv.own.mpc.n_predict == 60 and drv.own.mpc.n_control == 12


def test_mirror_symmetry() -> None:
    s = setup()
    a, b = own_run(s, 0.2, 0.7, DEVIANT), own_run(s, 0.8, 0.3, DEVIANT)
    np.testing.assert_allclose(b.y, -a.y, rtol=1e-9, atol=1e-9)


def test_intent_noise_is_the_stationary_ou_process() -> None:
    s = setup()
    dev = DriverDeviations(intent_noise=0.05, noise_tau=0.5, seed=7)
    drv = OwnGameDriver(s, dev, ExactSolver(), PlantKind.LINEAR, 0)
    n_upd = 20000
    drv.reset(n_upd, s.human(0.2))
    n = drv.noise
    a = math.exp(-s.mpc.dt / 0.5)
    assert n.std() == pytest.approx(0.05, rel=0.1)  # 20,000 samples, correlation time 25
    assert np.corrcoef(n[:-1], n[1:])[0, 1] == pytest.approx(a, abs=0.01)
    drv.reset(n_upd, s.human(0.2))
    np.testing.assert_array_equal(drv.noise, n)  # seeded


def test_a_preview_that_is_not_whole_moves_is_refused() -> None:
    with pytest.raises(ConfigError, match=r"mpc\.n_"):
        DriverDeviations(n_predict=62).setup(setup())
