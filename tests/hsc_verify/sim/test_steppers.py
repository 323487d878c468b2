"""Tests of :mod:`hsc_verify.sim.steppers`: the plants the closed loop steps.

Oracles: repeated single ZOH steps and the ZOH semigroup property for the
linear block stepper; the plant's exact steady state; one CVODES run of the
nonlinear model over the same grid (:func:`hsc_verify.plant.nonlinear.simulate_cvodes`)
for the nonlinear stepper.
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hsc_verify.config import load_config
from hsc_verify.params import Impedances, PlantParams
from hsc_verify.plant import nonlinear as nl
from hsc_verify.plant.discrete import zoh
from hsc_verify.plant.linear import IY, NX, linear_plant
from hsc_verify.sim import LinearStepper, NonlinearStepper, Setup
from hsc_verify.testing import impedances, plant_params, states
from tests import tolerances as tol
from tests.tolerances import ZOH_STEPPER_RTOL


@cache
def setup(mode: str) -> Setup:
    return Setup.build(load_config(), mode)


# ---------------------------------------------------------------------- ZOH stepper
@given(plant_params(), impedances(), states(), st.sampled_from([1, 2, 5, 10]),
       st.sampled_from([0.001, 0.002, 0.005]),
       st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-2, 2)))
def test_block_stepper_equals_repeated_single_steps(p, z, x0, n, h, u) -> None:
    plant = linear_plant(p, z)
    stp = LinearStepper(plant, h, n)
    assert stp.reset()[1] == 0.0
    stp.x, stp.X = x0.copy(), 5.0
    u = np.asarray(u)
    Ad, Bd = zoh(plant.A, plant.B, h)
    xs_ref = np.empty((2 * n, NX))
    x = x0.copy()
    for k in range(2 * n):
        x = Ad @ x + Bd @ u
        xs_ref[k] = x
    xs1, Xs1 = stp.advance(u, n)
    xs2, Xs2 = stp.advance(u, n)
    got = np.vstack([xs1, xs2])
    scale = max(1.0, float(np.max(np.abs(xs_ref))))
    assert np.max(np.abs(got - xs_ref)) <= ZOH_STEPPER_RTOL * scale
    np.testing.assert_allclose(np.concatenate([Xs1, Xs2]),
                               5.0 + p.v_x * h * np.arange(1, 2 * n + 1), rtol=1e-13)
    # the semigroup property: n steps of h are one ZOH step of n h
    Adn, Bdn = zoh(plant.A, plant.B, n * h)
    one = Adn @ x0 + Bdn @ u
    assert np.max(np.abs(xs1[-1] - one)) <= 1e-10 * max(1.0, float(np.max(np.abs(one))))
    np.testing.assert_array_equal(stp.x, xs2[-1])


def test_stepper_refuses_other_block_lengths() -> None:
    s = setup("neutral")
    stp = LinearStepper(s.plant, 0.002, 10)
    with pytest.raises(ValueError, match="blocks of 10"):
        stp.advance(np.zeros(3), 5)


def test_stepper_reset_and_steady_state() -> None:
    """Holding intents long enough reaches the plant's exact steady column state."""
    s = setup("neutral")
    stp = s.make_stepper("linear")
    x, X = stp.reset()
    np.testing.assert_array_equal(x, 0.0)
    assert X == 0.0
    plant = linear_plant(s.params, Impedances(3.0, 0.5, 3.0, 0.5))
    th_H, th_A = 0.05, -0.05
    for _ in range(300):  # 6 s; the column settles in well under a second
        xs, _ = stp.advance(np.array([th_H, th_A, 0.0]), 10)
    ss = plant.steady_state(th_H, th_A)
    assert xs[-1, 2] == pytest.approx(ss["theta_S"], abs=1e-9)
    assert s.params.K_T * (xs[-1, 0] - xs[-1, 2]) == pytest.approx(ss["tau_T"], rel=1e-6)
    # equal impedances, opposite intents: the shaft stays centred (model.md's rigid
    # limit theta_S = 0), up to the torsion bar's compliance k_H / K_T = 3e-3
    assert plant.steady_state_rigid(th_H, th_A)["theta_S"] == 0.0
    assert abs(xs[-1, 2]) <= 3e-3 * abs(th_H)
    with pytest.raises(ValueError):
        s.make_stepper("rigid")


# ------------------------------------------------------------------ nonlinear stepper
def test_rest_stays_at_rest_and_x_advances() -> None:
    p, z = PlantParams(), Impedances()
    st_ = NonlinearStepper(p, z, 0.002, 10)
    x, X = st_.reset()
    assert np.all(x == 0) and x.shape == (NX,) and X == 0.0
    xs, Xs = st_.advance(np.zeros(3), 10)
    assert xs.shape == (10, NX) and Xs.shape == (10,)
    assert np.all(xs == 0)
    np.testing.assert_allclose(Xs, p.v_x * 0.002 * np.arange(1, 11), rtol=1e-9)


def test_stepper_matches_grid_simulation() -> None:
    p, z = PlantParams(), Impedances()
    dt, nb, nblocks = 0.002, 10, 100
    rng = np.random.default_rng(3)
    ub = rng.uniform(-0.2, 0.2, (nblocks, 3))
    U = np.repeat(ub, nb, axis=0)
    t = np.arange(nb * nblocks + 1) * dt
    ref = nl.simulate_cvodes(p, z, t, U, rtol=1e-12, atol=1e-14)
    st_ = NonlinearStepper(p, z, dt, nb)
    st_.reset()
    out = np.vstack([np.column_stack(st_.advance(ub[j], nb)) for j in range(nblocks)])
    assert np.max(np.abs(out[:, IY] - ref[1:, IY])) <= tol.STEPPER_Y_ATOL
    assert np.max(np.abs(out[:, NX] - ref[1:, NX])) <= tol.STEPPER_Y_ATOL
    np.testing.assert_allclose(st_.state, ref[-1], atol=1e-5)
    # a block of another length works too
    xs, _ = st_.advance(np.zeros(3), 3)
    assert xs.shape == (3, NX)


def test_stepper_rejects_bad_arguments() -> None:
    p, z = PlantParams(), Impedances()
    with pytest.raises(ValueError, match="sim_dt"):
        NonlinearStepper(p, z, 0.0, 10)
    with pytest.raises(ValueError, match="n_block"):
        NonlinearStepper(p, z, 0.002, 0)
    with pytest.raises(ValueError, match="rtol"):
        NonlinearStepper(p, z, 0.002, 10, rtol=0.0)
    st_ = NonlinearStepper(p, z, 0.002, 10)
    with pytest.raises(ValueError, match="n = 0"):
        st_.advance(np.zeros(3), 0)


def test_both_steppers_follow_the_protocol() -> None:
    """Setup.make_stepper builds either plant behind the one Stepper protocol."""
    s = setup("neutral")
    for kind, cls in (("linear", LinearStepper), ("nonlinear", NonlinearStepper)):
        stp = s.make_stepper(kind)
        assert isinstance(stp, cls)
        x, X = stp.reset()
        assert x.shape == (NX,) and X == 0.0
        xs, Xs = stp.advance(np.array([0.01, -0.01, 0.0]), s.mpc.steps_per_update)
        assert xs.shape == (s.mpc.steps_per_update, NX) and Xs.shape == (s.mpc.steps_per_update,)
