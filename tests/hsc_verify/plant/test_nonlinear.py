"""Tests of :mod:`hsc_verify.plant.nonlinear` (the CasADi simulator and its NumPy twin).

Oracles: the hand-built linear model (plant.py) for the Jacobian identity of
model.md; the independent NumPy transcription and SciPy's Radau for the
CasADi model and CVODES; the Fiala formula's own properties (value mu F_z and
zero slope at alpha_sl, slope C at 0); the a^2 law of model.md, for intent
steps and for the road disturbances of conflicts.md (torque and crosswind);
conflicts.md's crosswind terms (F_w / m, lever F_w / I_z), typed in.
"""

from __future__ import annotations

import dataclasses
import math

import casadi as ca
import control
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hsc_verify.params import Impedances, PlantParams
from hsc_verify.plant import nonlinear as nl
from hsc_verify.plant.discrete import zoh
from hsc_verify.plant.linear import INPUTS, IY, NU, OUTPUTS, STATES, linear_plant
from hsc_verify.scenario.disturbance import Disturbance
from hsc_verify.testing import impedances, plant_params, states
from tests import tolerances as tol


def _rowrel(ref: np.ndarray, other: np.ndarray) -> float:
    """Max over rows of max|ref - other| / max|ref row|; zero rows scaled by max|ref|."""
    full = float(np.max(np.abs(ref)))
    worst = 0.0
    for i in range(ref.shape[0]):
        s = float(np.max(np.abs(ref[i]))) or full
        worst = max(worst, float(np.max(np.abs(ref[i] - other[i]))) / s)
    return worst


def _steps(a: float, n: int) -> np.ndarray:
    return np.tile([a, a, 0.0, 0.0], (n, 1))


# ----------------------------------------------------------------------------- Jacobians
@given(plant_params(road_torque=True), impedances())
def test_jacobian_identity(p: PlantParams, z: Impedances) -> None:
    """Hand-built model = CasADi Jacobian = control.linearize at straight driving."""
    lp = linear_plant(p, z)
    x0, u0 = np.zeros(9), np.zeros(NU)
    A9, B9 = nl.casadi_jacobian(p, z, x0, u0)
    C9, D9 = nl.casadi_output_jacobian(p, z, x0, u0)
    lin = control.linearize(nl.nonlinear_iosys(p, z), x0, u0, copy_names=True,
                            eps=tol.LINEARIZE_EPS)
    for ref, other in ((lp.A, A9[:8, :8]), (lp.B, B9[:8]), (lp.C, C9[:, :8]),
                       (lp.A, np.asarray(lin.A)[:8, :8]), (lp.B, np.asarray(lin.B)[:8]),
                       (lp.C, np.asarray(lin.C)[:, :8])):
        assert _rowrel(ref, other) <= tol.JACOBIAN_RTOL
    # X neither feeds back nor moves to first order at straight driving
    assert np.all(A9[:, 8] == 0) and np.all(C9[:, 8] == 0)
    assert np.all(A9[8] == 0) and np.all(B9[8] == 0)
    assert np.all(D9 == 0)
    assert np.max(np.abs(np.asarray(lin.A)[8])) <= 1e-6


def test_linearize_keeps_names() -> None:
    p, z = PlantParams(), Impedances()
    lin = control.linearize(nl.nonlinear_iosys(p, z), np.zeros(9), np.zeros(NU),
                            copy_names=True)
    assert lin.state_labels == [*STATES, "X"]
    assert lin.input_labels == list(INPUTS) == ["theta_H", "theta_A", "tau_V", "F_w"]
    assert lin.output_labels == list(OUTPUTS)


def test_x_row_at_a_heading() -> None:
    """Away from straight driving X' = v_x cos psi - v_y sin psi has its exact partials."""
    p, z = PlantParams(), Impedances()
    x = np.zeros(9)
    x[4], x[6] = 0.3, 0.2
    A9, _ = nl.casadi_jacobian(p, z, x, np.zeros(NU))
    assert A9[8, 6] == pytest.approx(-p.v_x * math.sin(0.2) - 0.3 * math.cos(0.2), rel=1e-14)
    assert A9[8, 4] == pytest.approx(-math.sin(0.2), rel=1e-14)
    assert A9[7, 6] == pytest.approx(p.v_x * math.cos(0.2) - 0.3 * math.sin(0.2), rel=1e-14)


# ----------------------------------------------------------------------------- transcriptions
@given(plant_params(road_torque=True), impedances(), states(2.0),
       st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(-2.0, 2.0),
       st.floats(-3000.0, 3000.0), st.floats(-1.0, 1.0),
       st.sampled_from(["fiala", "linear"]), st.sampled_from([None, 0.5, 3.0]))
def test_numpy_and_casadi_rhs_agree(p: PlantParams, z: Impedances, x8: np.ndarray,
                                    th_H: float, th_A: float, tau_V: float, F_w: float,
                                    lever: float, tyre: str, limit: float | None) -> None:
    """The two independent transcriptions give the same right-hand side and outputs."""
    p = dataclasses.replace(p, tyre=tyre, motor_torque_limit=limit, wind_lever=lever)
    x = np.append(x8, 12.0)
    u = np.array([th_H, th_A, tau_V, F_w])
    f_np = nl.rhs_numpy(p, z, x, u)
    f_ca = np.array(nl.casadi_rhs(p, z)(x, u)).ravel()
    np.testing.assert_allclose(f_np, f_ca, rtol=tol.RHS_TRANSCRIPTION_RTOL,
                               atol=tol.RHS_TRANSCRIPTION_ATOL)
    y_np = nl.outputs_numpy(p, x)
    y_ca = np.array(nl.casadi_outputs(p, z)(x, u)).ravel()
    np.testing.assert_allclose(y_np, y_ca, rtol=tol.RHS_TRANSCRIPTION_RTOL,
                               atol=tol.RHS_TRANSCRIPTION_ATOL)


@pytest.mark.parametrize("tyre", ["fiala", "linear"])
def test_disturbances_enter_both_right_hand_sides_as_specified(tyre: str) -> None:
    """tau_V adds tau_V / J2 to omega_S'; F_w adds F_w / m to v_y' and lever F_w / I_z to r'."""
    p = dataclasses.replace(PlantParams(road_torque="trail", tyre=tyre), wind_lever=0.45)
    z = Impedances.from_ratio(3.0, 0.5, 10.0)
    x = np.array([0.05, 0.3, 0.04, -0.2, 0.3, 0.1, 0.2, 1.0, 7.0])  # away from straight driving
    u0 = np.array([0.1, -0.05, 0.0, 0.0])
    tau_V, F_w = 0.7, -850.0
    want = np.zeros(9)
    want[3] = tau_V / p.J2
    want[4], want[5] = F_w / p.m, p.wind_lever * F_w / p.I_z
    f_ca = nl.casadi_rhs(p, z)
    u = u0 + np.array([0.0, 0.0, tau_V, F_w])
    np.testing.assert_allclose(nl.rhs_numpy(p, z, x, u), np.array(f_ca(x, u)).ravel(),
                               rtol=tol.RHS_TRANSCRIPTION_RTOL, atol=tol.RHS_TRANSCRIPTION_ATOL)
    for rhs in (lambda x, u: nl.rhs_numpy(p, z, x, u),
                lambda x, u: np.array(f_ca(x, u)).ravel()):
        base = rhs(x, u0)
        got = rhs(x, u) - base
        np.testing.assert_allclose(got, want, rtol=0.0, atol=tol.DISTURBANCE_RHS_RTOL
                                   * max(1.0, float(np.max(np.abs(base)))))
    # the CasADi Jacobian's tau_V and F_w columns are the same constants
    _, B9 = nl.casadi_jacobian(p, z, x, u0)
    np.testing.assert_allclose(B9[:, 2], np.eye(9)[3] / p.J2, rtol=1e-14, atol=0.0)
    np.testing.assert_allclose(B9[:, 3], np.r_[0, 0, 0, 0, 1 / p.m, p.wind_lever / p.I_z, 0, 0, 0],
                               rtol=1e-14, atol=0.0)


def _front_force(p: PlantParams, alpha: float) -> float:
    """F_yf from the model at a state whose front slip is alpha (v_y = r = 0)."""
    x = np.zeros(9)
    x[2] = alpha * p.steering_ratio
    _, F_f, _ = nl._forces_np(p, x)
    return F_f


def test_fiala_tyre_shape() -> None:
    p = PlantParams()
    Fz = p.m * nl.G * p.l_r / (p.l_f + p.l_r)
    a_sl = math.atan(3 * p.mu * Fz / p.C_f)
    # value mu F_z and zero slope at the sliding limit (continuous, C^1)
    assert _front_force(p, a_sl * (1 - 1e-9)) == pytest.approx(p.mu * Fz, rel=1e-6)
    h = 1e-5
    slope = (_front_force(p, a_sl - h) - _front_force(p, a_sl - 2 * h)) / h
    assert abs(slope) < 1e-3 * p.C_f
    assert _front_force(p, 2 * a_sl) == p.mu * Fz
    assert _front_force(p, -2 * a_sl) == -p.mu * Fz
    # slope C at zero, odd
    assert _front_force(p, 1e-7) / 1e-7 == pytest.approx(p.C_f, rel=1e-5)
    assert _front_force(p, -0.05) == -_front_force(p, 0.05)
    # brush model is below the linear force
    assert 0 < _front_force(p, 0.05) < p.C_f * 0.05
    # linear tyre option
    q = dataclasses.replace(p, tyre="linear")
    assert _front_force(q, 0.4) == pytest.approx(p.C_f * 0.4, rel=1e-14)


def test_motor_torque_limit_clips_automation_torque() -> None:
    p = PlantParams(motor_torque_limit=0.5)
    z = Impedances(3.0, 0.5, 30.0, 5.0)
    x = np.zeros(9)
    u = np.array([0.0, 0.8, 0.0, 0.0])  # unclipped tau_M = 24 N m
    J2 = p.J_S + p.belt_ratio**2 * p.J_M
    f = nl.rhs_numpy(p, z, x, u)
    assert f[3] == pytest.approx(p.belt_ratio * 0.5 / J2, rel=1e-14)
    fc = np.array(nl.casadi_rhs(p, z)(x, u)).ravel()
    assert fc[3] == pytest.approx(f[3], rel=1e-14)
    f_neg = nl.rhs_numpy(p, z, x, -u)
    assert f_neg[3] == pytest.approx(-f[3], rel=1e-14)
    # below the limit it has no effect
    free = nl.rhs_numpy(dataclasses.replace(p, motor_torque_limit=None), z, x, u * 1e-3)
    assert nl.rhs_numpy(p, z, x, u * 1e-3)[3] == pytest.approx(free[3], rel=1e-14)


def test_trail_torque_opposes_front_force() -> None:
    p = PlantParams(road_torque="trail")
    z = Impedances()
    x = np.zeros(9)
    x[2] = 0.3  # steer left: positive front force
    _, F_f, _ = nl._forces_np(p, x)
    f0 = nl.rhs_numpy(dataclasses.replace(p, road_torque="none"), z, x, np.zeros(NU))
    f1 = nl.rhs_numpy(p, z, x, np.zeros(NU))
    assert f1[3] - f0[3] == pytest.approx(-p.assist * p.trail * F_f / p.steering_ratio / p.J2,
                                          rel=1e-12)


# ----------------------------------------------------------------------------- integration
def test_cvodes_and_scipy_agree() -> None:
    p = PlantParams(road_torque="trail")
    z = Impedances.from_ratio(3.0, 0.5, 10.0)
    dt, T = 0.002, 1.5
    n = round(T / dt)
    t = np.arange(n + 1) * dt
    tk = t[:-1]
    U = np.zeros((n, NU))
    U[:, 0] = np.where(tk < 0.5, 0.2, -0.1)
    U[:, 1] = np.where(tk < 1.0, 0.1, 0.3)
    U[:, 2] = np.where((tk >= 0.3) & (tk < 0.8), 0.5, 0.0)   # torque kick, N m
    U[:, 3] = np.where((tk >= 0.6) & (tk < 1.1), -900.0, 0.0)  # crosswind gust, N
    xc = nl.simulate_cvodes(p, z, t, U)
    xs = nl.simulate_scipy(p, z, t, U, method="Radau")
    assert xc.shape == xs.shape == (n + 1, 9)
    assert np.max(np.abs(xc[:, IY] - xs[:, IY])) <= tol.INTEGRATOR_Y_ATOL
    tau = lambda x: p.K_T * (x[:, 0] - x[:, 2])  # noqa: E731
    assert np.max(np.abs(tau(xc) - tau(xs))) <= tol.INTEGRATOR_TAU_ATOL
    assert np.max(np.abs(tau(xc))) > 0.1  # the run does load the torsion bar


def test_small_amplitude_error_is_second_order() -> None:
    """max |y_nl - y_lin| ~ a^2 (model.md), on three small amplitudes of a 3 s step."""
    p, z = PlantParams(), Impedances()
    dt, T = 0.01, 3.0
    n = round(T / dt)
    t = np.arange(n + 1) * dt
    lp = linear_plant(p, z)
    Ad, Bd = zoh(lp.A, lp.B, dt)
    x = np.zeros(8)
    unit = [x]
    for _ in range(n):
        x = Ad @ x + Bd @ np.array([1.0, 1.0, 0.0, 0.0])
        unit.append(x)
    unit = np.array(unit)
    amps = np.array([0.004, 0.008, 0.016])
    err = []
    for a in amps:
        xn = nl.simulate_cvodes(p, z, t, _steps(a, n))
        err.append(np.max(np.abs(xn[:, IY] - a * unit[:, IY])))
        assert err[-1] / np.max(np.abs(a * unit[:, IY])) < 0.01
    order = np.polyfit(np.log(amps), np.log(err), 1)[0]
    assert abs(order - 2.0) <= tol.ORDER_ATOL


@pytest.mark.parametrize(("kind", "amplitude"), [("torque", 0.5), ("crosswind", 500.0)])
def test_small_disturbance_error_is_second_order(kind: str, amplitude: float) -> None:
    """Straight road, zero intents, a 1 s disturbance pulse: max |y_nl - y_lin| ~ a^2.

    The Fiala tyre's first nonlinearity is the even |tan a| tan a term, so the
    error of the nonlinear response from the (exact ZOH) linear one halves
    twice when the amplitude halves: err(a) / err(a/2) ~ 4.
    """
    p, z = PlantParams(tyre="fiala"), Impedances()
    dt, T = 0.01, 2.0
    n = round(T / dt)
    t = np.arange(n + 1) * dt
    dp = linear_plant(p, z).discrete(dt)
    err = []
    for a in (amplitude, amplitude / 2):
        U = np.zeros((n, NU))
        U[:, 2:] = Disturbance(kind, a, start=0.2, duration=1.0).inputs(n, dt)
        x, xl = np.zeros(8), [np.zeros(8)]
        for k in range(n):
            x = dp.Ad @ x + dp.Bd @ U[k]
            xl.append(x)
        yl = np.array(xl)[:, IY]
        yn = nl.simulate_cvodes(p, z, t, U)[:, IY]
        err.append(float(np.max(np.abs(yn - yl))))
        assert err[-1] < 0.02 * float(np.max(np.abs(yl)))  # small: a linear regime
        assert float(np.max(np.abs(yl))) > 0.1  # and the disturbance does move the car, m
    assert tol.DISTURBANCE_A2_RATIO_LO <= err[0] / err[1] <= tol.DISTURBANCE_A2_RATIO_HI


def test_iosys_outputs() -> None:
    p, z = PlantParams(), Impedances()
    sys = nl.nonlinear_iosys(p, z)
    assert sys.nstates == 9 and sys.ninputs == NU == 4 and sys.noutputs == 7
    assert sys.input_labels == ["theta_H", "theta_A", "tau_V", "F_w"]
    x = np.zeros(9)
    x[0], x[2], x[4], x[5] = 0.31, 0.3, 0.1, 0.05
    y = dict(zip(OUTPUTS, sys.output(0.0, x, np.zeros(NU)), strict=True))
    delta, F_f, F_r = nl._forces_np(p, x)
    assert y["tau_T"] == pytest.approx(p.K_T * 0.01, rel=1e-12)
    assert y["delta"] == pytest.approx(0.3 / p.steering_ratio, rel=1e-14)
    assert y["a_y"] == pytest.approx((F_f * math.cos(delta) + F_r) / p.m, rel=1e-14)
    f = sys.dynamics(0.0, x, np.zeros(NU))
    assert y["a_y"] == pytest.approx(f[4] + p.v_x * x[5], rel=1e-12)


def test_casadi_rhs_is_a_function() -> None:
    f = nl.casadi_rhs(PlantParams(), Impedances())
    assert isinstance(f, ca.Function)
    assert f.size_in(0) == (9, 1) and f.size_in(1) == (NU, 1) and f.size_out(0) == (9, 1)


# ----------------------------------------------------------------------------- errors
def test_simulate_rejects_bad_grids() -> None:
    p, z = PlantParams(), Impedances()
    t = np.linspace(0, 0.1, 11)
    with pytest.raises(ValueError, match="u_steps"):
        nl.simulate_cvodes(p, z, t, np.zeros((11, NU)))
    with pytest.raises(ValueError, match="u_steps"):  # the old three-input width
        nl.simulate_cvodes(p, z, t, np.zeros((10, 3)))
    with pytest.raises(ValueError, match="t_grid"):
        nl.simulate_scipy(p, z, t[::-1], np.zeros((10, NU)))
    with pytest.raises(ValueError, match="method"):
        nl.simulate_scipy(p, z, t, np.zeros((10, NU)), method="RK45")
