"""Tests of :mod:`hsc_verify.plant.linear` (the hand-built linear model).

Oracles: model.md's quoted poles and steady-state closed forms, typed in here;
conflicts.md's crosswind input (F_w / m on v_y', lever F_w / I_z on r'), typed
in; independent computations of the same quantity (python-control's continuous
``forced_response``, quadrature of the matrix exponential, the DC solution of
the column block) for the ZOH and steady states.
"""

from __future__ import annotations

import dataclasses
import math

import control
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.integrate import quad_vec
from scipy.linalg import expm

from hsc_verify.config import load_config
from hsc_verify.params import Impedances, PlantParams
from hsc_verify.plant.discrete import zoh
from hsc_verify.plant.linear import INPUTS, OUTPUTS, STATES, linear_plant
from hsc_verify.testing import impedances, intents, plant_params
from tests import tolerances as tol


def _dc_column(A: np.ndarray, B: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Column equilibrium [theta_SW, omega_SW, theta_S, omega_S]: zero rates."""
    return np.linalg.solve(A[:4, :4], -B[:4] @ u)


# ----------------------------------------------------------------------------- poles
def test_default_poles_match_model_md() -> None:
    lp = linear_plant(PlantParams(), Impedances())  # neutral mode, 20 m/s
    eig = np.linalg.eigvals(lp.A)
    tors = eig[np.argmax(eig.imag)]
    assert abs(tors.real - (-22.7)) <= tol.TORSION_POLE_ATOL
    assert abs(tors.imag - 426.1) <= tol.TORSION_POLE_ATOL
    veh = np.linalg.eigvals(lp.A[4:6, 4:6])
    veh = veh[np.argmax(veh.imag)]
    assert abs(veh.real - (-8.10)) <= tol.VEHICLE_POLE_ATOL
    assert abs(veh.imag - 5.78) <= tol.VEHICLE_POLE_ATOL
    # the vehicle block's poles are poles of the whole (block-triangular) model
    assert np.min(np.abs(eig - veh)) < 1e-9
    # psi and y are pure integrators
    assert np.sum(np.abs(eig) < 1e-9) == 2


def test_explicit_euler_unstable_at_2ms() -> None:
    lp = linear_plant(PlantParams(), Impedances())
    rho = np.max(np.abs(np.linalg.eigvals(np.eye(8) + 0.002 * lp.A)))
    assert abs(rho - 1.28) <= tol.EULER_RADIUS_ATOL
    Ad, _ = zoh(lp.A, lp.B, 0.002)
    assert np.max(np.abs(np.linalg.eigvals(Ad))) <= 1.0 + 1e-12


# ----------------------------------------------------------------------------- structure
def test_statespace_has_named_signals() -> None:
    sys = linear_plant(PlantParams(), Impedances()).sys
    assert sys.state_labels == list(STATES)
    assert sys.input_labels == list(INPUTS) == ["theta_H", "theta_A", "tau_V", "F_w"]
    assert sys.output_labels == list(OUTPUTS)
    for name in ("y", "tau_T", "theta_SW", "delta"):
        assert name in sys.output_labels
    assert sys.isctime()


def test_outputs_are_the_defined_signals() -> None:
    p = PlantParams()
    lp = linear_plant(p, Impedances())
    x = np.arange(1.0, 9.0) / 10
    y = dict(zip(OUTPUTS, lp.C @ x, strict=True))
    assert y["y"] == x[7]
    assert y["tau_T"] == pytest.approx(p.K_T * (x[0] - x[2]), rel=1e-14)
    assert y["delta"] == pytest.approx(x[2] / p.steering_ratio, rel=1e-14)
    # a_y = v_y' + v_x r
    xdot = lp.A @ x
    assert y["a_y"] == pytest.approx(xdot[4] + p.v_x * x[5], rel=1e-12)
    assert np.all(lp.D == 0)


@pytest.mark.parametrize("lever", [0.3, 0.0, -0.5, 1.2])
def test_crosswind_column_is_the_lateral_force_at_the_lever(lever: float) -> None:
    """F_w enters m (v_y' + v_x r) with 1 and I_z r' with the lever (conflicts.md)."""
    p = dataclasses.replace(PlantParams(road_torque="trail"), wind_lever=lever)
    lp = linear_plant(p, Impedances.from_ratio(3.0, 0.5, 10.0))
    want = np.zeros(8)
    want[4], want[5] = 1.0 / p.m, lever / p.I_z
    np.testing.assert_array_equal(lp.B[:, INPUTS.index("F_w")], want)
    # the named system carries it, and tau_V's column is still 1/J2 on omega_S' only
    sys = lp.sys
    np.testing.assert_array_equal(np.asarray(sys.B)[:, sys.input_labels.index("F_w")], want)
    tau = np.zeros(8)
    tau[3] = 1.0 / p.J2
    np.testing.assert_array_equal(lp.B[:, INPUTS.index("tau_V")], tau)


def test_wind_lever_comes_from_the_disturbance_lever_key() -> None:
    cfg = load_config()
    assert PlantParams.from_config(cfg).wind_lever == cfg["disturbance.lever"] == 0.3
    assert PlantParams.from_config(cfg.with_values({"disturbance.lever": -0.7})).wind_lever == -0.7
    with pytest.raises(ValueError, match=r"disturbance\.lever"):
        PlantParams(wind_lever=math.nan)


def test_discretize_keeps_the_road_columns_of_one_expm_and_adds_f_w() -> None:
    """Ad and the theta_H, theta_A, tau_V columns are the 3-input ZOH bit for bit."""
    for rho in (0.1, 1.0, 10.0):
        lp = linear_plant(PlantParams(), Impedances.from_ratio(3.0, 0.5, rho))
        for dt in (0.002, 0.02):
            Ad3, Bd3 = zoh(lp.A, lp.B[:, :3], dt)
            dp = lp.discrete(dt)
            np.testing.assert_array_equal(dp.Ad, Ad3)
            np.testing.assert_array_equal(dp.Bd[:, :3], Bd3)
            _, Bd4 = zoh(lp.A, lp.B, dt)  # all four inputs in one block exponential
            assert np.max(np.abs(dp.Bd - Bd4)) <= tol.DISCRETISATION_RTOL * np.max(np.abs(Bd4))
            Ad, Bd = lp.discretize(dt)
            np.testing.assert_array_equal(Ad, dp.Ad)
            np.testing.assert_array_equal(Bd, dp.Bd)


def test_trail_adds_self_aligning_torque() -> None:
    p0 = PlantParams()
    p1 = PlantParams(road_torque="trail")
    z = Impedances()
    A0, A1 = linear_plant(p0, z).A, linear_plant(p1, z).A
    diff = A1 - A0
    assert np.all(diff[np.arange(8) != 3] == 0)  # only the shaft row changes
    # d(omega_S')/d(theta_S) gains -eta t C_f / r_sw^2 / J2
    want = -p1.assist * p1.trail * p1.C_f / p1.steering_ratio**2 / p1.J2
    assert diff[3, 2] == pytest.approx(want, rel=1e-12)
    assert p0.trail_gain == 0.0


# ----------------------------------------------------------------------------- ZOH
def test_zoh_matches_quadrature_of_expm() -> None:
    lp = linear_plant(PlantParams(), Impedances())
    dt = 0.02
    Ad, Bd = zoh(lp.A, lp.B, dt)
    Bq, _ = quad_vec(lambda s: expm(lp.A * s) @ lp.B, 0.0, dt, epsabs=1e-14, epsrel=1e-12)
    np.testing.assert_allclose(Ad, expm(lp.A * dt), rtol=1e-13, atol=1e-13)
    scale = np.max(np.abs(Bd))
    assert np.max(np.abs(Bd - Bq)) <= tol.ZOH_CONTINUOUS_RTOL * scale


@pytest.mark.parametrize("dt", [0.0, -0.002, math.nan, math.inf])
def test_zoh_rejects_bad_step(dt: float) -> None:
    lp = linear_plant(PlantParams(), Impedances())
    with pytest.raises(ValueError, match="dt"):
        zoh(lp.A, lp.B, dt)
    with pytest.raises(ValueError, match="dt"):
        lp.discretize(dt)


@given(plant_params(road_torque=True), impedances(), st.floats(1e-3, 0.05),
       st.tuples(st.floats(-0.5, 0.5), st.floats(-0.5, 0.5), st.floats(-1.0, 1.0),
                 st.floats(-2000.0, 2000.0)))
def test_zoh_step_invariance(p: PlantParams, z: Impedances, dt: float,
                             u: tuple[float, float, float, float]) -> None:
    """The ZOH model's step response equals the continuous one at the sample instants."""
    lp = linear_plant(p, z)
    Ad, Bd = lp.discretize(dt)
    n = 40
    u = np.asarray(u)
    x = np.zeros(8)
    xs = [x]
    for _ in range(n):
        x = Ad @ x + Bd @ u
        xs.append(x)
    xs = np.array(xs)
    t = np.arange(n + 1) * dt
    ref = control.forced_response(lp.sys, T=t, U=np.tile(u[:, None], (1, n + 1)),
                                  return_x=True)
    rx = np.asarray(ref.states).T
    scale = np.maximum(np.max(np.abs(rx), axis=0), 1e-300)
    rel = np.max(np.abs(rx - xs), axis=0) / scale
    assert np.all(rel[np.max(np.abs(rx), axis=0) > 0] <= tol.ZOH_CONTINUOUS_RTOL)


# ----------------------------------------------------------------------------- steady states
def test_steady_state_closed_forms_default() -> None:
    p = PlantParams()
    for rho in (0.1, 1.0, 10.0):
        z = Impedances.from_ratio(3.0, 0.5, rho)
        lp = linear_plant(p, z)
        th_H, th_A = 0.3, -0.1
        dc = _dc_column(lp.A, lp.B, np.array([th_H, th_A, 0.0, 0.0]))
        ss = lp.steady_state(th_H, th_A)
        assert ss["theta_S"] == pytest.approx(dc[2], rel=tol.STEADY_STATE_RTOL)
        assert ss["theta_SW"] == pytest.approx(dc[0], rel=tol.STEADY_STATE_RTOL)
        assert ss["tau_T"] == pytest.approx(p.K_T * (dc[0] - dc[2]), rel=tol.STEADY_STATE_RTOL)
        assert abs(dc[1]) < 1e-14 and abs(dc[3]) < 1e-14
        # model.md's rigid forms, typed in from the spec (n = 1)
        kH, kA = z.k_H, z.k_A
        rg = lp.steady_state_rigid(th_H, th_A)
        assert rg["theta_S"] == pytest.approx((kH * th_H + kA * th_A) / (kH + kA), rel=1e-14)
        assert rg["tau_T"] == pytest.approx(kH * kA / (kH + kA) * (th_H - th_A), rel=1e-14)
        keff = kH * kA / (kH + kA)
        assert abs(rg["tau_T"] - ss["tau_T"]) / abs(ss["tau_T"]) <= keff / p.K_T * (1 + 1e-6)


def test_equal_impedances_opposite_intents_go_straight() -> None:
    p = PlantParams()
    lp = linear_plant(p, Impedances(3.0, 0.5, 3.0, 0.5))
    assert lp.steady_state_rigid(0.4, -0.4)["theta_S"] == 0.0
    # with the compliant bar the shaft angle is within the compliance share
    th_S = lp.steady_state(0.4, -0.4)["theta_S"]
    assert abs(th_S) / 0.4 <= 1.5 / p.K_T


@given(plant_params(), impedances(), intents(0.5))
def test_steady_state_properties(p: PlantParams, z: Impedances,
                                 th: tuple[float, float]) -> None:
    th_H, th_A = th
    lp = linear_plant(p, z)
    n = p.belt_ratio
    dc = _dc_column(lp.A, lp.B, np.array([th_H, th_A, 0.0, 0.0]))
    ss = lp.steady_state(th_H, th_A)
    scale = max(abs(th_H), abs(th_A) / n, 1e-3)
    assert abs(ss["theta_S"] - dc[2]) <= tol.STEADY_STATE_RTOL * scale
    assert abs(ss["theta_SW"] - dc[0]) <= tol.STEADY_STATE_RTOL * scale
    tau_dc = p.K_T * (dc[0] - dc[2])
    # tau_T is a difference of two angles times K_T: scale the check accordingly
    assert abs(ss["tau_T"] - tau_dc) <= tol.STEADY_STATE_RTOL * p.K_T * scale * 10
    # three springs in series: tau_T (1/k_H + 1/K_T + 1/(n^2 k_A)) = theta_H - theta_A / n
    comp = 1 / z.k_H + 1 / p.K_T + 1 / (n * n * z.k_A)
    assert ss["tau_T"] * comp == pytest.approx(th_H - th_A / n, abs=1e-12)
    # rigid forms within the bar's compliance share of the series spring
    rg = lp.steady_state_rigid(th_H, th_A)
    kA = n * n * z.k_A
    keff = z.k_H * kA / (z.k_H + kA)
    d = abs(th_H - th_A / n)
    assert abs(rg["tau_T"] - ss["tau_T"]) <= keff / p.K_T * keff * d * (1 + 1e-6) + 1e-15
    assert abs(rg["theta_S"] - ss["theta_S"]) <= keff / p.K_T * d + 1e-15
