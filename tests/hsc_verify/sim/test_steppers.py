"""Tests of :mod:`hsc_verify.sim.steppers`: the plants the closed loop steps.

Oracles: repeated single ZOH steps and the ZOH semigroup property for the
linear block stepper; the plant's exact steady state; one CVODES run of the
nonlinear model over the same grid (:func:`hsc_verify.plant.nonlinear.simulate_cvodes`)
for the nonlinear stepper. Road disturbances (conflicts.md): the one-step ZOH
recursion and a DOP853 integration of the continuous model for the linear
stepper's disturbance matrix; integrators built directly from the CasADi model
for the nonlinear stepper's runs; the a^2 law between the two.
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from hsc_verify.config import load_config
from hsc_verify.params import Impedances, PlantParams
from hsc_verify.plant import nonlinear as nl
from hsc_verify.plant.discrete import DiscretePlant, zoh
from hsc_verify.plant.linear import IY, NX, linear_plant
from hsc_verify.scenario.disturbance import Disturbance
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
       st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-2, 2), st.floats(-2e3, 2e3)))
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
        stp.advance(np.zeros(2), 5)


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
        xs, _ = stp.advance(np.array([th_H, th_A]), 10)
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
    xs, Xs = st_.advance(np.zeros(2), 10)
    assert xs.shape == (10, NX) and Xs.shape == (10,)
    assert np.all(xs == 0)
    np.testing.assert_allclose(Xs, p.v_x * 0.002 * np.arange(1, 11), rtol=1e-9)


def test_stepper_matches_grid_simulation() -> None:
    p, z = PlantParams(), Impedances()
    dt, nb, nblocks = 0.002, 10, 100
    rng = np.random.default_rng(3)
    ub = rng.uniform(-0.2, 0.2, (nblocks, 3))
    ub = np.column_stack([ub, rng.uniform(-500.0, 500.0, nblocks)])  # F_w, N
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
    xs, _ = st_.advance(np.zeros(2), 3)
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
        st_.advance(np.zeros(2), 0)
    lin = LinearStepper(linear_plant(p, z), 0.002, 10)
    for stp in (st_, lin):
        with pytest.raises(ValueError, match="u: 3 values"):  # the old three-input form
            stp.advance(np.zeros(3), 10)
        with pytest.raises(ValueError, match="d: shape"):
            stp.advance(np.zeros(2), 10, np.zeros((9, 2)))


def test_both_steppers_follow_the_protocol() -> None:
    """Setup.make_stepper builds either plant behind the one Stepper protocol."""
    s = setup("neutral")
    for kind, cls in (("linear", LinearStepper), ("nonlinear", NonlinearStepper)):
        stp = s.make_stepper(kind)
        assert isinstance(stp, cls)
        x, X = stp.reset()
        assert x.shape == (NX,) and X == 0.0
        xs, Xs = stp.advance(np.array([0.01, -0.01]), s.mpc.steps_per_update)
        assert xs.shape == (s.mpc.steps_per_update, NX) and Xs.shape == (s.mpc.steps_per_update,)
        d = np.tile([0.2, 100.0], (s.mpc.steps_per_update, 1))
        xs, Xs = stp.advance(np.array([0.01, -0.01]), s.mpc.steps_per_update, d)
        assert xs.shape == (s.mpc.steps_per_update, NX) and Xs.shape == (s.mpc.steps_per_update,)


# ------------------------------------------------------------------ road disturbances
def _mid_block_disturbance(n: int, dt: float) -> np.ndarray:
    """(n, 2) [tau_V, F_w]: a torque kick on steps 3..6 and a gust from step 5 on."""
    return (Disturbance("torque", 0.6, start=3 * dt, duration=4 * dt).inputs(n, dt)
            + Disturbance("crosswind", -700.0, start=5 * dt, duration=1.0).inputs(n, dt))


def test_linear_disturbance_matrix_is_the_exact_zoh() -> None:
    """W against the one-step ZOH recursion and a continuous integration, mid-block start."""
    s = setup("neutral")
    dt, n = s.mpc.sim_dt, s.mpc.steps_per_update
    stp = LinearStepper(s.plant, dt, n)
    rng = np.random.default_rng(11)
    x0 = rng.standard_normal(NX) * [1e-2, 1e-1, 1e-2, 1e-1, 1e-1, 1e-2, 1e-2, 0.5]
    u = np.array([0.05, -0.02])
    d = _mid_block_disturbance(n, dt)
    assert np.all(d[:3] == 0) and np.all(d[3:, 0][:4] == 0.6) and np.all(d[5:, 1] == -700.0)
    stp.reset(x0)
    xs, Xs = stp.advance(u, n, d)
    # the engine's form P x + Q u + W d, evaluated the same way: bit for bit
    P, Q = stp.block_matrices()
    W = stp.disturbance_matrix()
    assert W.shape == (n * NX, 2 * n)
    np.testing.assert_array_equal(xs, (P @ x0 + Q @ u + W @ d.ravel()).reshape(n, NX))
    np.testing.assert_allclose(Xs, s.params.v_x * dt * np.arange(1, n + 1), rtol=1e-13)
    # causal: step k's disturbance moves the states after steps k+1.. only
    Wb = W.reshape(n, NX, n, 2)
    for k in range(n):
        assert np.all(Wb[k, :, k + 1:] == 0)
    np.testing.assert_array_equal(xs[:3], (P @ x0 + Q @ u).reshape(n, NX)[:3])
    # (1) one step at a time with the 4-input ZOH of a single block exponential
    Ad, Bd = zoh(s.plant.A, s.plant.B, dt)
    x, ref = x0.copy(), []
    for k in range(n):
        x = Ad @ x + Bd @ np.concatenate([u, d[k]])
        ref.append(x)
    ref = np.array(ref)
    assert np.max(np.abs(xs - ref)) <= ZOH_STEPPER_RTOL * max(1.0, float(np.max(np.abs(ref))))
    # (2) the continuous model, integrated step by step with the input held
    A, B = s.plant.A, s.plant.B
    x, cont = x0.copy(), []
    for k in range(n):
        uk = np.concatenate([u, d[k]])
        sol = solve_ivp(lambda _t, v, uk=uk: A @ v + B @ uk, (0.0, dt), x, method="DOP853",
                        rtol=1e-12, atol=1e-15)
        x = sol.y[:, -1]
        cont.append(x)
    cont = np.array(cont)
    scale = np.maximum(np.max(np.abs(cont), axis=0), 1.0)
    assert np.max(np.abs(xs - cont) / scale) <= tol.DISTURBANCE_ZOH_RTOL
    # the disturbance does matter: v_y and r move well beyond that tolerance
    assert np.max(np.abs(W @ d.ravel())) > 1e-4


def test_linear_stepper_without_disturbance_is_unchanged() -> None:
    """block_matrices is the three-input ZOH's power stack bit for bit; u may be 2 or NU long."""
    s = setup("active_safety")
    dt, n = s.mpc.sim_dt, s.mpc.steps_per_update
    stp = LinearStepper(s.plant, dt, n)
    Ad3, Bd3 = zoh(s.plant.A, s.plant.B[:, :3], dt)  # what the plant was before F_w
    P3, Q3 = DiscretePlant(Ad3, Bd3, dt).held(n)
    P, Q = stp.block_matrices()
    np.testing.assert_array_equal(P, P3.reshape(n * NX, NX))
    np.testing.assert_array_equal(Q, Q3.reshape(n * NX, 3)[:, :2])
    x0 = np.linspace(-0.1, 0.1, NX)
    u = np.array([0.1, -0.3])
    stp.reset(x0)
    xs, _ = stp.advance(u, n)
    np.testing.assert_array_equal(xs, (P @ x0 + Q @ u).reshape(n, NX))
    # a constant disturbance given as d equals the same one given in the full input
    stp.reset(x0)
    xs_d, _ = stp.advance(u, n, np.tile([0.4, 250.0], (n, 1)))
    stp.reset(x0)
    xs_u, _ = stp.advance(np.array([0.1, -0.3, 0.4, 250.0]), n)
    assert np.max(np.abs(xs_d - xs_u)) <= ZOH_STEPPER_RTOL * max(1.0, float(np.max(np.abs(xs_u))))
    stp.reset(x0)
    np.testing.assert_array_equal(stp.advance(u, n, np.zeros((n, 2)))[0], xs)


def _raw_block(p: PlantParams, z: Impedances, dt: float, n: int, x9: np.ndarray,
               u4: np.ndarray) -> np.ndarray:
    """One CVODES call over n steps, built directly from the model (the pre-disturbance path)."""
    import casadi as ca

    integ = ca.integrator("raw", "cvodes", nl.casadi_ode(p, z), 0.0,
                          [dt * k for k in range(1, n + 1)], nl.cvodes_options(1e-8, 1e-10))
    return np.array(integ(x0=x9, p=u4)["xf"]).T


def test_nonlinear_stepper_without_disturbance_is_one_integration() -> None:
    """d None (or all zero) is bit for bit one CVODES call with tau_V = F_w = 0."""
    p, z = PlantParams(road_torque="trail"), Impedances.from_ratio(3.0, 0.5, 10.0)
    dt, n = 0.002, 10
    stp = NonlinearStepper(p, z, dt, n)
    x9 = np.zeros(9)
    for j, u in enumerate(([0.1, 0.05], [-0.02, 0.2], [0.0, -0.1])):
        ref = _raw_block(p, z, dt, n, x9, np.array([*u, 0.0, 0.0]))
        for d in (None, np.zeros((n, 2))):
            stp.reset(x9)
            xs, Xs = stp.advance(np.array(u), n, d)
            np.testing.assert_array_equal(np.column_stack([xs, Xs]), ref)
        stp.reset(x9)
        np.testing.assert_array_equal(stp.advance(np.array([*u, 0.0, 0.0]), n)[0], ref[:, :NX])
        x9 = ref[-1] if j else ref[-1] * 1.5  # a state away from rest for the next block


def test_nonlinear_stepper_splits_a_block_where_the_disturbance_changes() -> None:
    """A disturbance changing mid-block = separate integrations of its constant runs."""
    p, z = PlantParams(), Impedances()
    s = setup("neutral")
    dt, n = s.mpc.sim_dt, s.mpc.steps_per_update
    d = _mid_block_disturbance(n, dt)  # runs [0, 3), [3, 5), [5, 7), [7, 10)
    u = np.array([0.03, -0.01])
    x9 = np.r_[0.01, 0.0, 0.01, 0.0, 0.05, 0.01, 0.0, 0.0, 0.0]
    stp = NonlinearStepper(p, z, dt, n)
    stp.reset(x9)
    xs, Xs = stp.advance(u, n, d)
    got = np.column_stack([xs, Xs])
    np.testing.assert_array_equal(stp.state, got[-1])
    ref, x = [], x9
    for k, j in ((0, 3), (3, 5), (5, 7), (7, 10)):
        seg = _raw_block(p, z, dt, j - k, x, np.concatenate([u, d[k]]))
        ref.append(seg)
        x = seg[-1]
    np.testing.assert_array_equal(got, np.vstack(ref))
    # and two blocks of the stepper itself give the same as the split block
    stp.reset(x9)
    a = np.column_stack(stp.advance(u, 5, d[:5]))
    b = np.column_stack(stp.advance(u, 5, d[5:]))
    np.testing.assert_array_equal(np.vstack([a, b]), got)
    # against one grid simulation of the same piecewise-constant input
    t = np.arange(n + 1) * dt
    U = np.column_stack([np.tile(u, (n, 1)), d])
    grid = nl.simulate_cvodes(p, z, t, U, x0=x9)
    assert np.max(np.abs(got[:, IY] - grid[1:, IY])) <= tol.STEPPER_Y_ATOL


@pytest.mark.parametrize(("kind", "amplitude"), [("torque", 0.5), ("crosswind", 500.0)])
def test_steppers_agree_to_second_order_under_a_disturbance(kind: str, amplitude: float) -> None:
    """Nonlinear vs linear stepper, zero intents, a 0.5 s pulse: the gap shrinks like a^2."""
    s = setup("neutral")
    dt, n = s.mpc.sim_dt, s.mpc.steps_per_update
    blocks = 60  # 1.2 s
    gaps = []
    for a in (amplitude, amplitude / 2):
        dist = Disturbance(kind, a, start=0.105, duration=0.5).inputs(blocks * n, dt)
        lin, nlin = s.make_stepper("linear"), s.make_stepper("nonlinear")
        lin.reset()
        nlin.reset()
        yl, yn = [], []
        for j in range(blocks):
            dj = dist[j * n:(j + 1) * n]
            yl.append(lin.advance(np.zeros(2), n, dj)[0][:, IY])
            yn.append(nlin.advance(np.zeros(2), n, dj)[0][:, IY])
        yl, yn = np.concatenate(yl), np.concatenate(yn)
        assert np.max(np.abs(yl)) > 0.01  # m: the pulse moves the car
        gaps.append(float(np.max(np.abs(yn - yl))))
    assert tol.DISTURBANCE_A2_RATIO_LO <= gaps[0] / gaps[1] <= tol.DISTURBANCE_A2_RATIO_HI
