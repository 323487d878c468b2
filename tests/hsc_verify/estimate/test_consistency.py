"""Numerical tests of :mod:`hsc_verify.estimate.consistency`.

Oracles: scipy.stats (chi-square quantiles, exact binomial confidence
intervals), scipy's DARE, direct formulas, and synthetic Gaussian errors whose
covariance is known (consistent) or deliberately misstated (inconsistent).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are
from scipy.stats import binomtest, chi2

from hsc_verify.estimate.consistency import (
    average_test,
    batch_nees,
    converged_gain,
    coverage,
    dare_doubling,
    relative_difference,
    ukf_kf_agreement,
)
from hsc_verify.estimate.settings import FilterSettings
from hsc_verify.estimate.state import AugmentedModel

# Tolerances (the reasons):
# chi-square bands against scipy's ppf: the same function, so rounding only.
BAND_RTOL = 1e-12
# SDA against scipy's Schur DARE: two solvers of a well-conditioned random
# problem agree to ~1e-13; the gain of the real model to ~1e-12 (measured 8e-13).
SDA_RTOL = 1e-10
# filterpy's converged gain against the DARE gain: the spec's 1e-6.
GAIN_RTOL = 1e-6


@pytest.fixture(scope="module")
def aug(setup) -> AugmentedModel:
    return AugmentedModel.from_setup(setup)


def _random_spd(rng: np.random.Generator, n: int) -> np.ndarray:
    A = rng.standard_normal((n, n))
    return A @ A.T + 0.1 * np.eye(n)


@pytest.mark.parametrize(("dof", "n"), [(9, 1), (9, 50), (6, 50), (6, 50 * 4500), (1, 200)])
def test_band_is_the_chi_square_quantile(dof: int, n: int) -> None:
    t = average_test(np.full(n, float(dof)), dof)
    assert t.n == n and t.dof == dof and t.average == pytest.approx(dof)
    assert t.lower == pytest.approx(chi2.ppf(0.025, n * dof) / n, rel=BAND_RTOL)
    assert t.upper == pytest.approx(chi2.ppf(0.975, n * dof) / n, rel=BAND_RTOL)
    assert t.lower < dof < t.upper and t.inside and t.ratio == pytest.approx(1.0)


def test_band_of_fewer_independent_values_is_wider() -> None:
    v = np.full((50, 30), 9.0)
    all_ = average_test(v, 9)
    runs = average_test(v, 9, n=50)
    assert all_.n == 1500 and runs.n == 50
    assert runs.lower < all_.lower < 9 < all_.upper < runs.upper


def test_batch_nees_is_the_quadratic_form() -> None:
    rng = np.random.default_rng(0)
    P = np.stack([_random_spd(rng, 4) for _ in range(5)])
    e = rng.standard_normal((5, 4))
    ref = [float(e[k] @ np.linalg.inv(P[k]) @ e[k]) for k in range(5)]
    np.testing.assert_allclose(batch_nees(e, P), ref, rtol=1e-12)


def _gaussian_nees(rng: np.random.Generator, P_true: np.ndarray, P_claimed: np.ndarray,
                   runs: int, times: int) -> np.ndarray:
    """Per-run time averages of the NEES of errors N(0, P_true) judged with P_claimed."""
    L = np.linalg.cholesky(P_true)
    e = rng.standard_normal((runs, times, P_true.shape[0])) @ L.T
    Pc = np.broadcast_to(P_claimed, (times, *P_claimed.shape))
    return np.array([batch_nees(e[r], Pc).mean() for r in range(runs)])


def test_consistent_gaussian_errors_fall_inside_the_band() -> None:
    rng = np.random.default_rng(3)
    P = _random_spd(rng, 9)
    per_run = _gaussian_nees(rng, P, P, runs=60, times=1)
    t = average_test(per_run, 9)
    assert t.inside, (t.average, t.lower, t.upper)


def test_overconfident_errors_fall_outside_the_band() -> None:
    """A filter claiming half the true covariance: the NEES doubles."""
    rng = np.random.default_rng(3)
    P = _random_spd(rng, 9)
    t = average_test(_gaussian_nees(rng, P, 0.5 * P, runs=60, times=1), 9)
    assert not t.inside and t.average > t.upper
    t = average_test(_gaussian_nees(rng, P, 2.0 * P, runs=60, times=1), 9)
    assert not t.inside and t.average < t.lower  # pessimistic: NEES halved


def test_coverage_counts_and_its_exact_confidence_interval() -> None:
    truth = np.linspace(0, 1, 20)
    lo, hi = truth - 0.01, truth + 0.01
    hi[:3] = truth[:3] - 0.005  # three misses
    lo[5] = truth[5]            # an end counts as inside
    c = coverage(truth, lo, hi)
    assert (c.hits, c.n) == (17, 20) and c.fraction == pytest.approx(0.85)
    ci = binomtest(17, 20).proportion_ci(0.95, method="exact")
    assert c.lower == pytest.approx(ci.low, rel=1e-9)
    assert c.upper == pytest.approx(ci.high, rel=1e-9)
    full = coverage(truth, truth - 1, truth + 1)
    assert full.fraction == 1.0 and full.upper == 1.0
    assert full.lower == pytest.approx(binomtest(20, 20).proportion_ci().low, rel=1e-9)


def test_sda_solves_the_filter_dare() -> None:
    rng = np.random.default_rng(5)
    n, m = 6, 3
    F = rng.standard_normal((n, n))
    F /= 1.1 * np.abs(np.linalg.eigvals(F)).max()
    H = rng.standard_normal((m, n))
    Q, R = _random_spd(rng, n), _random_spd(rng, m)
    K, P, it = dare_doubling(F, H, Q, R)
    P_ref = solve_discrete_are(F.T, H.T, Q, R)
    assert relative_difference(P, P_ref) <= SDA_RTOL and it < 40
    res = F @ P @ F.T - F @ P @ H.T @ np.linalg.solve(H @ P @ H.T + R, H @ P @ F.T) + Q - P
    assert np.abs(res).max() <= 1e-10 * np.abs(P).max()
    np.testing.assert_allclose(K, P @ H.T @ np.linalg.inv(H @ P @ H.T + R), rtol=1e-9)


def test_sda_and_filter_gain_agree_with_the_model_gain(aug: AugmentedModel) -> None:
    """The defaults' jump model: SDA on the decorrelated lifted DARE, and filterpy's
    recursion read at its jump steps, give the jump step's gain."""
    assert aug.jumps
    K_ref, P_ref = aug.steady_state()
    _, P, _ = dare_doubling(*aug.dare_problem())
    assert relative_difference(P, P_ref) <= SDA_RTOL
    K = np.linalg.solve(aug.H @ P @ aug.H.T + aug.R, aug.H @ P).T
    assert relative_difference(K, K_ref) <= SDA_RTOL
    g = converged_gain(aug, p0=FilterSettings().P0)
    assert g.last_change <= 1e-13 and g.steps <= 60_000
    assert relative_difference(g.K, K_ref) <= GAIN_RTOL
    assert relative_difference(g.P, P_ref) <= GAIN_RTOL
    with pytest.raises(ValueError, match="multiple of the period"):
        converged_gain(aug, 1e-4, block=1005)


def test_sda_and_filter_gain_agree_with_the_random_walk_gain(setup) -> None:
    """estimation.md's random walk (constant Q): SDA on the filter DARE itself."""
    from hsc_verify.estimate.settings import SensorSettings

    noise = FilterSettings(q_column=1e-2, q_theta_H=1.0, theta_H_model="random_walk")
    m = AugmentedModel.build(setup.plant, setup.mpc.sim_dt, SensorSettings(), noise, 10)
    assert not m.jumps and m.dare_problem()[2] is m.Q
    K_ref = m.steady_state_gain()
    K, _, _ = dare_doubling(m.F, m.H, m.Q, m.R)
    assert relative_difference(K, K_ref) <= SDA_RTOL
    g = converged_gain(m, p0=1e-4)
    assert g.last_change <= 1e-13 and g.steps <= 60_000
    assert relative_difference(g.K, K_ref) <= GAIN_RTOL


def test_ukf_agrees_with_kf(aug: AugmentedModel) -> None:
    a = ukf_kf_agreement(aug, steps=150, early=50)
    assert a.steps == 150 and a.early == 50
    assert max(a.mean_early, a.cov_early) <= 1e-6
    assert max(a.mean_late, a.cov_late) <= 1e-8


# ------------------------------------- the derivation of estimation.q_theta_H
def test_jump_intensity_of_a_held_move() -> None:
    """Jumps d_j every 10 steps of 2 ms: sum d_j^2 / ((K - 1) dt) = E[d^2] / (10 dt)."""
    from hsc_verify.studies.estimation import jump_intensity

    d = np.array([0.3, -0.1, 0.2, 0.05])
    th = np.repeat(np.concatenate([[0.7], 0.7 + np.cumsum(d)]), 10)
    assert jump_intensity(th, 0.002) == pytest.approx(np.sum(d**2) / (49 * 0.002), rel=1e-12)
    assert jump_intensity(np.full(50, 0.4), 0.002) == 0.0  # a held first move is no jump


def test_q_theta_H_default_reproduces_from_its_formula(cfg) -> None:
    """One noisy Fig. 10 run per mode (the report uses 50 seeds; the human's moves hardly
    depend on the sensors' noise: per-seed spread < 0.5 %): the mean over the modes of
    sum of squared jumps / duration is the default q_theta_H (2.65e-3) to 1 %."""
    from hsc_verify.estimate import make_observer
    from hsc_verify.sim import Setup, run
    from hsc_verify.solvers.exact import ExactSolver
    from hsc_verify.studies.estimation import jump_intensity

    c = cfg.with_values({"estimation.enabled": True, "sensors.noise": True})
    q = []
    for mode in ("assistive", "neutral", "active_safety"):
        s = Setup.build(c, mode)
        r = run(s, 0.2, 0.8, ExactSolver(), certify=False, observer=make_observer(s, seed=3))
        q.append(jump_intensity(r.intents[:, 0], c["mpc.sim_dt"]))
    assert np.mean(q) == pytest.approx(cfg["estimation.q_theta_H"], rel=0.01)
    assert min(q) < 0.3 * cfg["estimation.q_theta_H"] < max(q)  # the modes differ (5.4e-4..4.1e-3)
