"""Shared fixtures of the estimation tests: the default neutral mode and one engine window.

The engine window is the oracle of the window replay (estimation.md: "with
noise off, the true hypothesis reproduces the measured tau_T window to
rounding"): the real closed loop, human w_HR = 0.2, automation w_AR = 0.8,
the window of plant steps [200, 400) (the state is not at rest there).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from hsc_verify.estimate.window import WindowModel
from hsc_verify.scenario.obstacle import path_shape
from hsc_verify.sim import Setup, SteppedRun

K0, K1 = 200, 400
W_HR, W_AR = 0.2, 0.8


@dataclass(frozen=True)
class EngineWindow:
    """One closed-loop window and everything a replay of it needs."""

    setup: Setup
    model: WindowModel
    x0: np.ndarray        # (8,) state after plant step K0
    tau0: float           # tau_T after plant step K0, N m
    SG: np.ndarray        # (n, 2 N_c) path terms of the window's updates
    tau: np.ndarray       # (K1 - K0,) measured tau_T, N m
    u_A: np.ndarray       # (n,) the automation's applied moves, rad
    u_H: np.ndarray       # (n,) the human's applied moves, rad
    x: np.ndarray         # (K1 - K0, 8) states after each plant step


def window_path_terms(setup: Setup, model: WindowModel, j0: int, n: int) -> np.ndarray:
    """The engine's SG rows for updates j0..j0+n-1 (linear plant: X known in advance)."""
    mpc = setup.mpc
    Xu = setup.params.v_x * mpc.sim_dt * mpc.steps_per_update * np.arange(j0, j0 + n)
    return model.path_terms(path_shape(setup.scenario, Xu[:, None] + setup.prediction_X[None, :]))


@pytest.fixture(scope="session")
def setup(cfg) -> Setup:
    return Setup.build(cfg, "neutral")


@pytest.fixture(scope="session")
def model(setup: Setup) -> WindowModel:
    return WindowModel.from_setup(setup)


@pytest.fixture(scope="session")
def engine_window(setup: Setup, model: WindowModel) -> EngineWindow:
    sr = SteppedRun(setup)
    sr.reset(W_HR, W_AR)
    first = sr.advance(K0)
    win = sr.advance(K1 - K0)
    while not sr.done:
        sr.advance(sr.n_steps - sr.k)
    res = sr.result()
    spu = setup.mpc.steps_per_update
    j0, n = K0 // spu, (K1 - K0) // spu
    held = res.intents[K0:K1:spu]
    return EngineWindow(setup, model, first.x[-1].copy(), float(first.tau_T[-1]),
                        window_path_terms(setup, model, j0, n), win.tau_T.copy(),
                        held[:, 1].copy(), held[:, 0].copy(), win.x.copy())
