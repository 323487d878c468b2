"""Tests of :mod:`hsc_verify.game.horizon`: the condensed prediction with move blocking.

Oracles: the ZOH model stepped one prediction step at a time with
move-blocked inputs, discretised independently (``scipy.signal.cont2discrete``);
the held-input powers of :class:`~hsc_verify.plant.discrete.DiscretePlant`;
model.md's steady state for the intents' influence ratio.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.signal import cont2discrete

from hsc_verify.config import load_config
from hsc_verify.game.horizon import HorizonGame
from hsc_verify.game.potential import UpdateData
from hsc_verify.params import MODES, MPCSettings, Weights
from hsc_verify.plant.linear import IY, NU, NX, linear_plant
from hsc_verify.testing import impedances, plant_params, states
from tests.hsc_verify.game.cases import default_game, rel
from tests.tolerances import DISCRETISATION_RTOL, PREDICTION_ATOL


# ------------------------------------------------------------------ prediction matrices
@given(plant_params(), impedances(), states(), st.sampled_from([1, 2, 4, 5, 10]),
       st.sampled_from([1, 2, 5]), st.sampled_from([0.002, 0.01, 0.02, 0.05]),
       st.integers(0, 2**32 - 1))
def test_prediction_equals_direct_zoh_simulation(p, z, x0, nc, blk, dt, seed) -> None:
    plant = linear_plant(p, z)
    mpc = MPCSettings(dt=dt, sim_dt=dt, n_predict=nc * blk, n_control=nc)
    g = HorizonGame.build(plant, mpc)
    Ad, Bd, *_ = cont2discrete((plant.A, plant.B, np.eye(NX), np.zeros((NX, NU))), dt, "zoh")
    Ad_p, Bd_p = plant.discretize(dt)
    assert rel(Ad_p, Ad) <= DISCRETISATION_RTOL
    assert rel(Bd_p, Bd) <= DISCRETISATION_RTOL
    rng = np.random.default_rng(seed)
    U_H, U_A = rng.uniform(-1, 1, nc), rng.uniform(-1, 1, nc)
    x = x0.copy()
    y = np.empty(mpc.n_predict)
    for k in range(mpc.n_predict):
        u = np.array([U_H[k // blk], U_A[k // blk], 0.0, 0.0])  # tau_V = F_w = 0
        x = Ad @ x + Bd @ u
        y[k] = x[IY]
    pred = g.Phi @ x0 + g.G_H @ U_H + g.G_A @ U_A
    assert np.max(np.abs(pred - y)) <= PREDICTION_ATOL * max(1.0, float(np.max(np.abs(y))))
    wg = g.weighted(Weights(0.5, 0.5), Weights(0.5, 0.5))
    d = UpdateData(g.Phi @ x0, np.zeros_like(y), np.zeros_like(y))
    np.testing.assert_allclose(wg.predict(np.concatenate([U_H, U_A]), d), pred, rtol=0,
                               atol=1e-12 * max(1.0, float(np.max(np.abs(y)))))


def test_prediction_shapes_and_block() -> None:
    g = default_game("neutral")
    assert g.Phi.shape == (100, NX)
    assert g.G_H.shape == g.G_A.shape == (100, 20)
    assert g.G.shape == (100, 40)
    assert g.block == 5 and g.n_control == 20 and g.n_predict == 100
    assert g.dt == 0.02 and g.theta_max == 1.0
    # causality: y_k depends only on moves started before step k
    for k in range(100):
        assert np.all(g.G_H[k, (k // 5) + 1:] == 0.0)
        assert np.all(g.G_A[k, (k // 5) + 1:] == 0.0)
    # the intents act through the column and the vehicle (high relative degree):
    # one step after a move y has barely moved compared to its effect at the end
    assert abs(g.G_H[0, 0]) < 1e-4 * abs(g.G_H[-1].sum())
    assert abs(g.G_A[0, 0]) < 1e-4 * abs(g.G_A[-1].sum())


@pytest.mark.parametrize("mode", MODES)
def test_intent_influence_ratio_is_impedance_ratio(mode: str) -> None:
    """model.md: steady theta_S = (k_H th_H + k_A th_A)/(k_H + k_A), so an intent held
    over the whole horizon moves y in the ratio k_H : k_A = 1 : rho (the 2 s horizon
    is near steady state; the column's flexibility and transients leave < 2 %)."""
    rho = load_config()[f"modes.{mode}"]
    g = default_game(mode)
    gh, ga = g.G_H[-1].sum(), g.G_A[-1].sum()
    assert gh > 0 and ga > 0  # a positive intent steers left (ISO 8855)
    assert ga / gh == pytest.approx(rho, rel=0.02)


@given(plant_params(), impedances(), st.sampled_from([0.002, 0.02, 0.05]))
def test_free_response_is_the_discrete_plants_held_powers(p, z, dt) -> None:
    """Phi[k] = c Ad^(k+1) with Ad from the plant's DiscretePlant at mpc.dt (one zoh)."""
    plant = linear_plant(p, z)
    mpc = MPCSettings(dt=dt, sim_dt=dt, n_predict=20, n_control=4)
    g = HorizonGame.build(plant, mpc)
    dp = plant.discrete(dt)
    np.testing.assert_array_equal(dp.Ad, plant.discretize(dt)[0])
    P, _ = dp.held(mpc.n_predict)
    scale = max(1.0, float(np.max(np.abs(P[:, IY, :]))))
    assert np.max(np.abs(g.Phi - P[:, IY, :])) <= 1e-12 * scale
    assert g.Phi.shape == (mpc.n_predict, NX) and g.GtPhi.shape == (2 * mpc.n_control, NX)
    assert dp.Bd.shape == (NX, NU)
