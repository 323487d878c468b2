"""Closed-loop stability (issue 6): certificates on known systems, the loop's construction,
agreement with the real closed-loop code, and property tests over random parameters.

The numbers of :mod:`hsc_verify.analysis.stability`; the report's smoke tests are in
``tests/hsc_verify/reports/test_stability.py``."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hsc_verify.analysis.stability import (
    block_matrices,
    closed_loop,
    empirical_rate,
    lyapunov_certificate,
    nash_feedback,
    rate_tolerance,
    simulate_decay,
    zero_reference,
)
from hsc_verify.analysis.verdicts import StabilityVerdict
from hsc_verify.game.horizon import HorizonGame
from hsc_verify.params import MPCSettings, Weights
from hsc_verify.plant.discrete import zoh
from hsc_verify.plant.linear import STATES, linear_plant
from hsc_verify.scenario.obstacle import Scenario
from hsc_verify.sim import Setup
from hsc_verify.testing import conventions, impedances, plant_params

# Stein solution of an 8x8 loop: backward error a few eps (see stability.LYAP_BACKWARD_TOL).
BACKWARD_TOL = 1e-13
# The closed-loop matrix vs hsc_verify.sim.engine.run: same law, rounding only.
PROPAGATION_RTOL = 1e-8


def _rot(r: float, th: float) -> np.ndarray:
    return r * np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])


# ------------------------------------------------------------ known answers
@pytest.mark.parametrize("A", [np.array([[0.5]]), np.array([[0.5, 1.0], [0.0, 0.3]]),
                               _rot(0.95, 0.3), np.array([[-0.9, 0.0], [2.0, 0.2]])])
def test_stable_known_systems_are_certified(A: np.ndarray) -> None:
    c = lyapunov_certificate(A)
    assert c.verdict == "stable" and c.agrees
    assert c.P_eigs[0] > 0 and c.decrease_max_eig < 0
    assert c.residual < 1e-12 and c.backward_error < BACKWARD_TOL
    # the certified P-norm rate can never beat the spectral radius
    assert c.spectral_radius <= c.rate_bound + 1e-12 < 1.0


def test_scalar_lyapunov_closed_form() -> None:
    a = 0.6
    c = lyapunov_certificate(np.array([[a]]))
    assert c.P[0, 0] == pytest.approx(1.0 / (1.0 - a * a), rel=1e-14)
    assert c.rate_bound == pytest.approx(a, rel=1e-12)  # tight for a scalar


@pytest.mark.parametrize(("A", "n_unst"), [(np.diag([1.2, 0.5]), 1),
                                           (_rot(1.01, 0.2), 2),
                                           (np.diag([1.5, -1.1, 0.3]), 2)])
def test_unstable_known_systems_have_indefinite_P(A: np.ndarray, n_unst: int) -> None:
    c = lyapunov_certificate(A)
    assert c.verdict == "unstable" and c.agrees
    assert c.n_negative == c.n_unstable == n_unst  # inertia theorem
    assert c.decrease_max_eig < 0
    assert math.isnan(c.rate_bound)
    # V = x'Px < 0 on the unstable eigenvector and V strictly decreases: it cannot vanish
    w, V = np.linalg.eigh(c.P)
    x = V[:, 0]
    for _ in range(20):
        x = A @ x
    assert x @ c.P @ x < w[0] * 0.999


@pytest.mark.parametrize("A", [np.array([[1.0]]), np.array([[1.0, 0.02], [0.0, 1.0]])])
def test_marginal_systems_get_no_certificate(A: np.ndarray) -> None:
    """|λ| = 1 (an integrator): neither stable nor unstable can be certified."""
    c = lyapunov_certificate(A)
    assert c.verdict == "inconclusive" and not c.agrees


def test_open_loop_plant_gets_no_certificate(setups) -> None:
    s = setups["neutral"]
    A_blk, _ = block_matrices(s.plant, s.mpc.sim_dt, s.mpc.steps_per_update)
    assert lyapunov_certificate(A_blk).verdict == "inconclusive"  # psi, y integrators


def test_empirical_rate_recovers_a_known_rate() -> None:
    A = np.block([[_rot(0.97, 0.05), np.zeros((2, 1))], [np.zeros((1, 2)), np.array([[0.5]])]])
    x = np.array([1.0, 0.3, 2.0])
    norms = []
    for _ in range(800):
        x = A @ x
        norms.append(np.linalg.norm(x))
    ev = np.linalg.eigvals(A)
    ev = ev[np.argsort(-np.abs(ev))]
    assert empirical_rate(np.array(norms), ev) == pytest.approx(0.97, abs=1e-8)


# ------------------------------------------------------------- the loop
@pytest.fixture(scope="module")
def setups(cfg):
    c = cfg.with_values({"mpc.theta_max": "none"})
    return {m: Setup.build(c, m) for m in ("assistive", "neutral", "active_safety")}


def test_block_matrices_equal_one_zoh_step(setups) -> None:
    s = setups["neutral"]
    A_blk, B_blk = block_matrices(s.plant, s.mpc.sim_dt, s.mpc.steps_per_update)
    Ad, Bd = zoh(s.plant.A, s.plant.B, s.mpc.dt)
    np.testing.assert_allclose(A_blk, Ad, rtol=1e-10, atol=1e-12 * np.abs(Ad).max())
    np.testing.assert_allclose(B_blk, Bd[:, :2], rtol=1e-10, atol=1e-12 * np.abs(Bd).max())


def test_feedback_is_the_unbounded_equilibrium(setups) -> None:
    """K_full x0 equals M^{-1} b for zero references, and y feeds back."""
    s = setups["neutral"]
    wg = s.weighted(s.human(0.2), s.automation(0.8))
    K_full, K = nash_feedback(wg)
    x0 = np.array([0.1, -0.5, 0.05, 0.2, 0.3, 0.02, 0.01, 1.0])
    b = wg.rhs_sigma(np.zeros(2 * s.mpc.n_control), x0, s.scenario.offset)
    np.testing.assert_allclose(K_full @ x0, np.linalg.solve(wg.M, b), rtol=1e-10, atol=1e-12)
    assert np.all(np.abs(K[:, STATES.index("y")]) > 1e-3)
    assert np.all(np.abs(K[:, STATES.index("psi")]) > 1e-2)


def test_default_loops_stable_and_weight_independent(setups) -> None:
    for s in setups.values():
        rho = [closed_loop(s, s.human(a), s.automation(b)).spectral_radius
               for a, b in ((0.0, 0.0), (0.2, 0.8), (1.0, 0.3))]
        assert max(rho) < 1.0
        assert max(rho) - min(rho) <= 1e-12


@given(conventions())
def test_spectral_radius_independent_of_convention_weights(setups, wp) -> None:
    s = setups["assistive"]
    ref = closed_loop(s, s.human(0.2), s.automation(0.8)).spectral_radius
    got = closed_loop(s, s.human(wp[0]), s.automation(wp[1])).spectral_radius
    assert abs(got - ref) <= 1e-12


def test_paper_literal_loop_is_certified_unstable(cfg) -> None:
    c = cfg.with_values({"mpc.theta_max": "none", "mpc.dt": 0.002, "mpc.sim_dt": 0.002})
    s = Setup.build(c, "neutral")
    cert = lyapunov_certificate(closed_loop(s, s.human(0.2), s.automation(0.8)).A_cl)
    assert cert.spectral_radius > 1.0
    assert cert.verdict == "unstable" and cert.n_negative == 2 and cert.agrees


def test_simulated_run_equals_closed_loop_matrix(cfg) -> None:
    x0 = np.array([0.1, 0.0, 0.1, 0.0, 0.0, 0.0, 0.02, 1.0])
    d = simulate_decay(cfg, "neutral", x0, 0.2, 0.8, duration=2.0)
    assert d.propagation_error <= PROPAGATION_RTOL
    assert d.norms.size == 100 and d.norms[-1] < d.norms[0]


def test_zero_reference_config_has_no_path(cfg) -> None:
    from hsc_verify.scenario.obstacle import path_shape

    c = zero_reference(cfg, 30.0)
    sc = Scenario.from_config(c)
    assert np.all(path_shape(sc, np.linspace(0.0, 2000.0, 200)) == 0.0)
    assert c["mpc.theta_max"] is None and c["scenario.duration"] == pytest.approx(30.0)


# --------------------------------------------------------- properties
@given(plant_params(), impedances(), st.booleans())
def test_lyapunov_verdict_agrees_with_eigenvalues(cfg, p, z, trail) -> None:
    """Random valid plants and impedances: the certificate always matches the eigenvalues."""
    from dataclasses import replace

    if trail:
        p = replace(p, road_torque="trail")
    mpc = MPCSettings(theta_max=None)
    plant = linear_plant(p, z)
    s = Setup(cfg, "neutral", p, z, plant, mpc, Scenario(), HorizonGame.build(plant, mpc))
    cl = closed_loop(s, Weights.convention(0.2), Weights.convention(0.8))
    c = lyapunov_certificate(cl.A_cl)
    assert c.verdict in ("stable", "unstable")
    assert c.agrees
    assert c.backward_error < BACKWARD_TOL


# ------------------------------------------------------------ after the split
def test_block_matrices_equal_the_hand_recursion(setups) -> None:
    """DiscretePlant.block reproduces the former hand loop bit for bit."""
    s = setups["neutral"]
    A_blk, B_blk = block_matrices(s.plant, s.mpc.sim_dt, s.mpc.steps_per_update)
    Ad, Bd = zoh(s.plant.A, s.plant.B, s.mpc.sim_dt)
    A_ref, B_ref = np.eye(len(STATES)), np.zeros((len(STATES), 2))
    for _ in range(s.mpc.steps_per_update):
        B_ref = Ad @ B_ref + Bd[:, :2]
        A_ref = Ad @ A_ref
    assert np.array_equal(A_blk, A_ref) and np.array_equal(B_blk, B_ref)
    assert B_blk.flags.c_contiguous


def test_verdicts_are_typed_and_compare_as_text() -> None:
    c = lyapunov_certificate(np.array([[0.5]]))
    assert c.verdict is StabilityVerdict.STABLE and c.verdict == "stable"
    assert f"{c.verdict}" == "stable" and c.summary().startswith("stable: ")
    assert lyapunov_certificate(np.array([[1.5]])).verdict is StabilityVerdict.UNSTABLE
    assert lyapunov_certificate(np.array([[1.0]])).verdict is StabilityVerdict.INCONCLUSIVE


def test_closed_loop_certificate_is_the_loops_lyapunov_certificate(setups) -> None:
    s = setups["active_safety"]
    cl = closed_loop(s, s.human(0.2), s.automation(0.8))
    cert, ref = cl.certificate(), lyapunov_certificate(cl.A_cl)
    assert np.array_equal(cert.P, ref.P) and cert.verdict is ref.verdict
    assert cert.spectral_radius == cl.spectral_radius and cert.agrees


def test_decay_run_starts_from_x0(cfg) -> None:
    """The engine's x0 start: the first update's state is A_cl x0 (no private stepper)."""
    x0 = np.array([0.0, 0.2, 0.0, 0.0, 0.1, 0.0, 0.0, -0.5])
    d = simulate_decay(cfg, "assistive", x0, 0.5, 0.5, duration=0.4)
    s = Setup.build(zero_reference(cfg, 0.4), "assistive")
    cl = closed_loop(s, s.human(0.5), s.automation(0.5))
    assert d.norms.size == 20
    assert d.norms[0] == pytest.approx(np.linalg.norm(cl.A_cl @ x0), rel=1e-10)
    assert d.propagation_error <= PROPAGATION_RTOL


def test_rate_tolerance_shrinks_with_the_run_length() -> None:
    assert rate_tolerance(0.99, 1000) < rate_tolerance(0.99, 100)
    assert rate_tolerance(0.99, 10**9) == pytest.approx(0.02 * abs(math.log(0.99)))
