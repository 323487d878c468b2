"""Tests of :mod:`hsc_verify.estimate.state`: the augmented model and the state filter.

Oracles:
- the plant's own ZOH (``DiscretePlant``) with theta_H as a held input: the
  augmented model must step the plant state identically;
- numerical quadrature of the Van Loan integral (scipy ``quad_vec``);
- the steady-state gain from the discrete algebraic Riccati equation, solved
  independently by scipy (``solve_discrete_are``) and by python-control's
  ``dlqe`` (which needs no slycot: it falls back to scipy's DARE);
- a filterpy ``UnscentedKalmanFilter`` on the same linear model: a second
  implementation of the filter algebra (estimation.md);
- chi-square statistics of the innovations (NIS) of a filter run on data
  drawn from its own model.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad_vec
from scipy.linalg import expm

from hsc_verify.estimate.settings import FilterSettings, SensorSettings
from hsc_verify.estimate.state import (
    AUG_STATES,
    NA,
    AugmentedModel,
    StateFilter,
    augmented_continuous,
    chi2_band,
    noise_input,
    unscented_twin,
    van_loan,
)
from hsc_verify.params import MODES, Impedances, PlantParams
from hsc_verify.plant.linear import NX, linear_plant

# Tolerances (the reasons):
# filterpy's converged gain vs the DARE gain, relative to max |K|: the spec's 1e-6.
GAIN_RTOL = 1e-6
# UKF vs KF, relative to each state's standard deviation sqrt(P_ii) (and
# sqrt(P_ii P_jj) for P): measured 6e-8 at the first updates, where the torque
# sensor shrinks the twist's variance by ~1e6 and the UKF's P - K S K' loses
# those digits (the KF uses Joseph's form); below 1e-9 after 100 steps.
UKF_EARLY_RTOL = 1e-6
UKF_LATE_RTOL = 1e-8
# Van Loan vs adaptive quadrature (quad_vec at epsrel 1e-13).
VAN_LOAN_RTOL = 1e-9


#: estimation.md's random walk with its process noise: the constant-Q model whose
#: algebra the oracles below check (the defaults' jump model has its own tests).
RANDOM_WALK = FilterSettings(q_column=1e-2, q_theta_H=1.0, theta_H_model="random_walk",
                             p0_theta_H=None)


def _plant(cfg, mode: str = "neutral"):
    return linear_plant(PlantParams.from_config(cfg), Impedances.for_mode(cfg, mode))


def _model(cfg, mode: str = "neutral", noise: FilterSettings = RANDOM_WALK) -> AugmentedModel:
    return AugmentedModel.build(_plant(cfg, mode), cfg["mpc.sim_dt"],
                                SensorSettings.from_config(cfg), noise,
                                round(cfg["mpc.dt"] / cfg["mpc.sim_dt"]))


@pytest.fixture(scope="module")
def model(cfg) -> AugmentedModel:
    return _model(cfg)


@pytest.fixture(scope="module")
def jump_model(cfg) -> AugmentedModel:
    """The defaults' model: theta_H jumps every mpc.dt / mpc.sim_dt = 10 plant steps."""
    return _model(cfg, noise=FilterSettings.from_config(cfg))


def _sampler(Q: np.ndarray) -> np.ndarray:
    """L with L L' = Q for a positive semidefinite Q (Q_d is numerically rank-deficient)."""
    w, V = np.linalg.eigh(Q)
    return V * np.sqrt(np.clip(w, 0.0, None))


# -------------------------------------------------------------------- the model
def test_augmented_model_steps_the_plant_like_its_zoh(cfg, model: AugmentedModel) -> None:
    plant = _plant(cfg)
    dp = plant.discrete(cfg["mpc.sim_dt"])
    rng = np.random.default_rng(0)
    x, th_H, th_A, tau_V = rng.standard_normal(NX), 0.3, -0.2, 0.1
    z = np.append(x, th_H)
    z1 = model.F @ z + model.B @ np.array([th_A, tau_V])
    x1 = dp.Ad @ x + dp.Bd @ np.array([th_H, th_A, tau_V, 0.0])  # F_w = 0
    np.testing.assert_allclose(z1[:NX], x1, rtol=1e-12, atol=1e-14)
    assert z1[NX] == th_H  # the random walk's mean stays
    assert AUG_STATES[-1] == "theta_H" and NA == NX + 1


def test_augmented_continuous_places_theta_H_like_the_input(cfg) -> None:
    plant = _plant(cfg)
    Az, Bz = augmented_continuous(plant)
    np.testing.assert_array_equal(Az[:NX, NX], plant.B[:, 0])
    np.testing.assert_array_equal(Az[NX], 0.0)
    np.testing.assert_array_equal(Bz[:NX], plant.B[:, 1:3])  # [theta_A, tau_V]


def test_van_loan_equals_quadrature(cfg) -> None:
    Az, _ = augmented_continuous(_plant(cfg))
    G, Qc = noise_input(RANDOM_WALK)
    W = G @ Qc @ G.T
    dt = cfg["mpc.sim_dt"]
    Qd = van_loan(Az, W, dt)
    ref, _ = quad_vec(lambda s: expm(Az * s) @ W @ expm(Az.T * s), 0.0, dt, epsrel=1e-13)
    np.testing.assert_allclose(Qd, ref, rtol=VAN_LOAN_RTOL, atol=VAN_LOAN_RTOL * np.abs(ref).max())
    np.testing.assert_array_equal(Qd, Qd.T)
    assert np.linalg.eigvalsh(Qd).min() > -1e-15 * np.abs(Qd).max()
    # the random walk's own variance q_theta_H * dt, exactly
    assert Qd[NX, NX] == pytest.approx(1.0 * dt, rel=1e-12)


def test_noise_input_places_the_densities() -> None:
    G, Qc = noise_input(FilterSettings(q_column=0.5, q_theta_H=2.0))
    assert G.shape == (NA, 3) and G.sum() == 3.0
    assert [int(np.flatnonzero(G[:, i])[0]) for i in range(3)] == [1, 3, NX]
    np.testing.assert_array_equal(np.diag(Qc), [0.5, 0.5, 2.0])


# ------------------------------------------------------------------- the filter
@pytest.mark.parametrize("mode", MODES)
def test_filter_gain_converges_to_the_dare_gain(cfg, mode: str) -> None:
    m = _model(cfg, mode)
    K_ref, P_ref = m.steady_state()
    f = StateFilter(m, p0=cfg["estimation.p0"])
    for _ in range(20000):  # slowest filter pole ~0.9995 per step: ~17000 steps to 1e-9
        f.step(0.0, np.zeros(6))
    rel = np.abs(f.K - K_ref).max() / np.abs(K_ref).max()
    assert rel <= GAIN_RTOL
    # the DARE solution satisfies its equation
    F, H, Q, R = m.F, m.H, m.Q, m.R
    res = F @ P_ref @ F.T - F @ P_ref @ H.T @ np.linalg.solve(
        H @ P_ref @ H.T + R, H @ P_ref @ F.T) + Q - P_ref
    assert np.abs(res).max() <= 1e-10 * np.abs(P_ref).max()
    # and the filter is stable
    assert np.abs(np.linalg.eigvals(F - F @ K_ref @ H)).max() < 1.0


def test_steady_state_gain_agrees_with_python_control_dlqe(model: AugmentedModel) -> None:
    """python-control's dlqe works without slycot (scipy's DARE), on the dual problem."""
    control = pytest.importorskip("control")
    L, P, _ = control.dlqe(model.F, np.eye(NA), model.H, model.Q, model.R)
    K_ref, P_ref = model.steady_state()
    np.testing.assert_allclose(P, P_ref, rtol=1e-6, atol=1e-9 * np.abs(P_ref).max())
    # dlqe's L is the predictor gain F K
    np.testing.assert_allclose(L, model.F @ K_ref, rtol=1e-6, atol=1e-9 * np.abs(L).max())
    np.testing.assert_allclose(model.steady_state_gain(), K_ref, rtol=0, atol=0)


def test_ukf_on_the_linear_model_equals_the_kf(model: AugmentedModel) -> None:
    rng = np.random.default_rng(1)
    kf = StateFilter(model, p0=1e-4)
    ukf = unscented_twin(model, np.zeros(NA), 1e-4 * np.eye(NA))
    L = _sampler(model.Q)
    z = np.zeros(NA)
    early = late = 0.0
    for k in range(400):
        th_A = 0.3 * np.sin(0.01 * k)
        z = model.F @ z + model.B @ np.array([th_A, 0.0]) + L @ rng.standard_normal(NA)
        m = model.H @ z + np.sqrt(np.diag(model.R)) * rng.standard_normal(6)
        kf.step(th_A, m)
        ukf.predict(u=np.array([th_A, 0.0]))
        ukf.update(m)
        s = np.sqrt(np.diag(kf.P))
        err = max(np.abs((kf.z_hat - ukf.x) / s).max(),
                  np.abs((kf.P - ukf.P) / np.outer(s, s)).max())
        if k < 100:
            early = max(early, err)
        else:
            late = max(late, err)
    assert early <= UKF_EARLY_RTOL
    assert late <= UKF_LATE_RTOL


def test_filter_exposes_estimates_and_nis(model: AugmentedModel) -> None:
    x0 = np.linspace(0.1, 0.8, NX)
    f = StateFilter(model, x0=x0, theta_H0=0.05, p0=1e-4)
    np.testing.assert_array_equal(f.x_hat, x0)
    assert f.theta_H_hat == 0.05
    np.testing.assert_array_equal(f.P, 1e-4 * np.eye(NA))
    m = model.H @ np.append(x0, 0.05) + 0.01
    f.step(0.1, m)
    nu = f.innovation
    assert f.nis == pytest.approx(float(nu @ np.linalg.solve(f.S, nu)), rel=1e-12)
    assert f.z_hat.shape == (NA,) and f.K.shape == (NA, 6)


P0 = 1e-12  # initial covariance of the consistency runs (the truth starts ~ N(0, P0 I))


def _simulate(model: AugmentedModel, rng: np.random.Generator, n: int, th_A: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
    """Truth (n, 9) and readings (n, 6) drawn from the filter's own model.

    The initial state is drawn from the filter's prior N(0, P0 I): a slow
    direction of P still remembers P0 after hundreds of steps, and a truth
    starting exactly at 0 would make the NEES too small there.
    """
    L = _sampler(model.Q)
    sd = np.sqrt(np.diag(model.R))
    z = np.sqrt(P0) * rng.standard_normal(NA)
    truth, Z = np.empty((n, NA)), np.empty((n, 6))
    for k in range(n):
        z = model.F @ z + model.B @ np.array([th_A[k], 0.0]) + L @ rng.standard_normal(NA)
        truth[k] = z
        Z[k] = model.H @ z + sd * rng.standard_normal(6)
    return truth, Z


def test_filter_nis_is_consistent_over_time(model: AugmentedModel) -> None:
    """One run on data from the filter's model: the innovations are white, so the
    time-averaged NIS lies in the 95 % band of chi^2(6 n) / n (Bar-Shalom)."""
    n = 3000
    th_A = 0.2 * np.sin(0.005 * np.arange(n))
    _, Z = _simulate(model, np.random.default_rng(7), n, th_A)
    est, P, nis = StateFilter(model, p0=P0).run(Z, th_A)
    assert est.shape == (n, NA) and P.shape == (n, NA, NA)
    lo, hi = chi2_band(6, n)
    assert lo <= nis.mean() <= hi


def test_filter_nees_is_consistent_over_runs(model: AugmentedModel) -> None:
    """The estimation errors are strongly correlated in time (filter poles near
    0.9995), so NEES is averaged over independent runs at fixed times."""
    runs, n = 40, 300
    th_A = 0.2 * np.sin(0.005 * np.arange(n))
    nees = np.empty((runs, 3))
    nis = np.empty((runs, 3))
    for r in range(runs):
        truth, Z = _simulate(model, np.random.default_rng(100 + r), n, th_A)
        est, P, ni = StateFilter(model, p0=P0).run(Z, th_A)
        for c, k in enumerate((99, 199, 299)):
            e = truth[k] - est[k]
            nees[r, c] = e @ np.linalg.solve(P[k], e)
            nis[r, c] = ni[k]
    lo, hi = chi2_band(NA, runs)
    assert np.all((lo <= nees.mean(axis=0)) & (nees.mean(axis=0) <= hi)), nees.mean(axis=0)
    lo, hi = chi2_band(6, runs)
    assert np.all((lo <= nis.mean(axis=0)) & (nis.mean(axis=0) <= hi)), nis.mean(axis=0)


def test_chi2_band() -> None:
    lo, hi = chi2_band(6, 1)
    assert lo == pytest.approx(1.2373, abs=1e-4) and hi == pytest.approx(14.4494, abs=1e-4)
    lo, hi = chi2_band(6, 10_000)
    assert lo < 6 < hi and hi - lo < 0.3


def test_model_from_setup_is_the_configured_model(cfg, setup, jump_model: AugmentedModel
                                                   ) -> None:
    m = AugmentedModel.from_setup(setup)
    for name in ("F", "B", "H", "Q", "R", "Q_jump"):
        np.testing.assert_array_equal(getattr(m, name), getattr(jump_model, name))
    assert m.dt == cfg["mpc.sim_dt"] and m.period == setup.mpc.steps_per_update == 10


# ------------------------------------------------------------ theta_H's jumps
def test_jump_model_adds_the_jump_at_the_update_steps(cfg, jump_model: AugmentedModel) -> None:
    """Q_k = Q_d + s^2 F e e' F' at k = 10 j (j >= 1), s^2 = q_theta_H mpc.dt; no white
    noise on theta_H' (Q_d's theta_H entries are 0)."""
    m, q = jump_model, cfg["estimation.q_theta_H"]
    assert m.jumps and m.period == 10
    assert np.all(m.Q[NX] == 0.0) and np.all(m.Q[:, NX] == 0.0)
    e = np.zeros(NA)
    e[NX] = 1.0
    ref = q * cfg["mpc.dt"] * np.outer(m.F @ e, m.F @ e)
    np.testing.assert_allclose(m.Q_jump, ref, rtol=1e-12, atol=0)
    assert m.Q_jump[NX, NX] == pytest.approx(q * cfg["mpc.dt"], rel=1e-12)  # F e = e + ...
    jumps = [k for k in range(35) if m.Q_at(k) is not m.Q]
    assert jumps == [10, 20, 30]
    np.testing.assert_array_equal(m.Q_at(20), m.Q + m.Q_jump)
    # the random walk has no jumps: Q at every step
    rw = _model(cfg)
    assert not rw.jumps and rw.period == 1 and rw.Q_at(10) is rw.Q


def test_jump_model_steady_state_is_the_lifted_dare_and_the_recursions_limit(
        jump_model: AugmentedModel) -> None:
    """The filterpy recursion's gains at the 10 phases of a period converge to the
    lifted model's DARE (with cross-covariance, scipy) and its phase gains; the
    decorrelated DARE (no cross term) has the same solution."""
    from scipy.linalg import solve_discrete_are

    m = jump_model
    K_ref, P_ref = m.steady_state()
    Ks, Ps = m.phase_gains()
    np.testing.assert_array_equal(Ks[0], K_ref)
    A, C, W, V = m.dare_problem()
    P2 = solve_discrete_are(A.T, C.T, W, V)
    assert np.abs(P2 - P_ref).max() <= 1e-9 * np.abs(P_ref).max()
    f = StateFilter(m, p0=FilterSettings().P0)
    for _ in range(30000):  # whole periods; slowest pole ~0.9995 per step
        f.step(0.0, np.zeros(6))
    assert f.k % m.period == 0
    for i in range(m.period):
        f.predict(0.0)
        prior = f.P
        f.update(np.zeros(6))
        assert np.abs(f.K - Ks[i]).max() <= GAIN_RTOL * np.abs(Ks[i]).max()
        assert np.abs(prior - Ps[i]).max() <= GAIN_RTOL * np.abs(Ps[i]).max()
    assert m.spectral_radius() < 1.0


def _simulate_jumps(model: AugmentedModel, rng: np.random.Generator, n: int, th_A: np.ndarray,
                    p0_theta_H: float) -> tuple[np.ndarray, np.ndarray]:
    """Truth and readings of the jump model: theta_H drawn from N(0, p0_theta_H), then
    held and jumping by N(0, s^2) at every period (the white Q_d is ~0 and omitted
    only where it is exactly the model's: it is sampled too)."""
    L, Lj = _sampler(model.Q), _sampler(model.Q_at(model.period))
    sd = np.sqrt(np.diag(model.R))
    z = np.sqrt(P0) * rng.standard_normal(NA)
    z[NX] = np.sqrt(p0_theta_H) * rng.standard_normal()
    truth, Z = np.empty((n, NA)), np.empty((n, 6))
    for k in range(n):
        Lk = Lj if model.Q_at(k) is not model.Q else L
        z = model.F @ z + model.B @ np.array([th_A[k], 0.0]) + Lk @ rng.standard_normal(NA)
        truth[k] = z
        Z[k] = model.H @ z + sd * rng.standard_normal(6)
    return truth, Z


def test_jump_filter_nees_is_consistent_over_runs(jump_model: AugmentedModel) -> None:
    """On data from the jump model (first move ~ N(0, p0_theta_H)), the NEES at fixed
    times, a jump step and the steps before and after it, lies in the runs' band."""
    runs, n, p0h = 40, 300, 0.333
    P0d = np.full(NA, P0)
    P0d[NX] = p0h
    th_A = 0.2 * np.sin(0.005 * np.arange(n))
    times = (199, 200, 201, 299)
    nees = np.empty((runs, len(times)))
    for r in range(runs):
        truth, Z = _simulate_jumps(jump_model, np.random.default_rng(300 + r), n, th_A, p0h)
        est, P, _ = StateFilter(jump_model, p0=P0d).run(Z, th_A)
        for c, k in enumerate(times):
            e = truth[k] - est[k]
            nees[r, c] = e @ np.linalg.solve(P[k], e)
    lo, hi = chi2_band(NA, runs)
    assert np.all((lo <= nees.mean(axis=0)) & (nees.mean(axis=0) <= hi)), nees.mean(axis=0)


def test_random_walk_filter_is_pessimistic_on_jumps(cfg, jump_model: AugmentedModel) -> None:
    """The same jump data filtered with the spec's random walk (q_theta_H = 1): the NEES
    falls below its band (the failure the jump model removes)."""
    runs, n, p0h = 40, 300, 0.333
    P0d = np.full(NA, P0)
    P0d[NX] = p0h
    th_A = 0.2 * np.sin(0.005 * np.arange(n))
    rw = _model(cfg)
    nees = np.empty(runs)
    for r in range(runs):
        truth, Z = _simulate_jumps(jump_model, np.random.default_rng(300 + r), n, th_A, p0h)
        est, P, _ = StateFilter(rw, p0=P0d).run(Z, th_A)
        e = truth[299] - est[299]
        nees[r] = e @ np.linalg.solve(P[299], e)
    assert nees.mean() < chi2_band(NA, runs)[0]
