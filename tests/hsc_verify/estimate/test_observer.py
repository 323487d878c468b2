"""Tests of :mod:`hsc_verify.estimate.observer`: the closed loop's Kalman observer.

Oracles:
- filterpy's ``KalmanFilter`` (:class:`~hsc_verify.estimate.state.StateFilter`,
  the reference filter) on the same readings: the fast path (gain schedule
  computed once, the estimate's recursion applied blockwise) must equal it to
  1e-12, with its NIS and NEES;
- the DARE steady state (scipy) for the frozen gain;
- the filter's exact error recursion with noise off,
  e_k = (I - K_k H)(F e_{k-1} - F[:, theta_H] (theta_H,k - theta_H,k-1)):
  with exact readings x-hat - x is the filter's deterministic response to the
  human's intent steps (estimation.md: theta_H is a random walk in the model,
  a step at each update in truth), and it is zero when theta_H never moves;
- the seeded sensors: same seed, same run; another seed, other noise.
"""

from __future__ import annotations

import numpy as np
import pytest

from hsc_verify.config import load_config
from hsc_verify.estimate import (
    AugmentedModel,
    GainSchedule,
    KalmanObserver,
    Sensors,
    SensorSettings,
    StateFilter,
    make_observer,
)
from hsc_verify.estimate.settings import FilterSettings
from hsc_verify.estimate.state import NA
from hsc_verify.plant.linear import NX
from hsc_verify.sim import RunResult, Setup, run
from hsc_verify.solvers.exact import ExactSolver

# Tolerances (the reasons):
# fast path vs filterpy, relative to the largest |z|: the same algebra in
# another order (measured 3e-14).
FILTERPY_RTOL = 1e-12
# NIS/NEES vs their recomputation from filterpy's states and covariances,
# relative (measured 2e-14).
STAT_RTOL = 1e-11
# noise-off error recursion, relative to the largest error (measured ~1e-13).
RECURSION_RTOL = 1e-10
# the observer's NEES vs e'P^-1e in units of |e|'|P^-1||e| (two inverses of an
# ill-conditioned P, cond ~2.5e11, and their quadratic forms; measured ~1e-13).
FORM_RTOL = 1e-11

ON = ["estimation.enabled=true"]
OFF_NOISE = [*ON, "sensors.noise=false"]


@pytest.fixture(scope="module")
def noisy() -> tuple[Setup, KalmanObserver, RunResult]:
    s = Setup.build(load_config(sets=ON), "neutral")
    obs = make_observer(s)
    assert isinstance(obs, KalmanObserver)
    return s, obs, run(s, 0.2, 0.8, ExactSolver(), observer=obs)


def test_make_observer_follows_estimation_enabled(cfg) -> None:
    assert make_observer(Setup.build(cfg, "neutral")) is None
    s = Setup.build(load_config(sets=ON), "neutral")
    obs = make_observer(s, seed=17)
    assert isinstance(obs, KalmanObserver) and obs.seed == 17
    assert make_observer(s).seed == s.cfg["sensors.seed"]
    # the model (and its gain schedule) is built once per Setup
    assert make_observer(s).model is obs.model


def test_fast_path_equals_filterpy(noisy) -> None:
    s, obs, r = noisy
    sens = Sensors(SensorSettings.from_config(s.cfg), s.params.K_T)
    m = sens.measure(r.x)  # the same seed: the same readings
    np.testing.assert_array_equal(m[:, 0], r.tau_meas)
    ref = StateFilter(obs.model, p0=FilterSettings.from_config(s.cfg).P0)
    Z, P, nis = ref.run(m, r.intents[:, 1])
    scale = np.abs(Z).max()
    assert np.abs(Z[:, :NX] - r.x_hat).max() <= FILTERPY_RTOL * scale
    assert np.abs(Z[:, NX] - r.theta_H_hat).max() <= FILTERPY_RTOL * scale
    np.testing.assert_allclose(r.nis_state, nis, rtol=STAT_RTOL)
    e = np.column_stack([r.x, r.intents[:, 0]]) - Z
    Pi = np.linalg.inv(P)
    nees = np.einsum("ki,kij,kj->k", e, Pi, e)
    # e'P^-1e cancels (P^-1 has entries ~1e10 of both signs where the torque sensor pins
    # the twist): compare in units of its rounding scale |e|'|P^-1||e|
    form = np.einsum("ki,kij,kj->k", np.abs(e), np.abs(Pi), np.abs(e))
    assert np.max(np.abs(r.nees - nees) / form) <= FORM_RTOL
    assert r.x_hat.shape == (s.n_steps, NX) and r.nees.shape == (s.n_steps,)


def test_gain_schedule_is_filterpys_and_freezes_at_the_dare(noisy) -> None:
    """The defaults' jump model: a periodic schedule, frozen a whole period after the
    jump step where it reaches the lifted DARE's gain; later steps repeat that period."""
    s, obs, _ = noisy
    P0 = FilterSettings.from_config(s.cfg).P0
    ref = StateFilter(obs.model, p0=P0)
    sched = GainSchedule.compute(obs.model, P0, 300)
    assert sched.n == 300 and not sched.frozen and sched.period == 10
    for k in range(300):
        ref.step(0.0, np.zeros(6))
        if k in (0, 1, 99, 100, 299):
            np.testing.assert_array_equal(sched.K[k], ref.K)
            np.testing.assert_array_equal(sched.P[k], ref.P)
    # freezing: with a loose tolerance it stops early, at the DARE gain of a jump step
    K_ss, _ = obs.model.steady_state()
    loose = GainSchedule.compute(obs.model, P0, 20_000, rtol=1e-3)
    assert loose.frozen and loose.n < 20_000 and loose.n % 10 == 0
    assert np.abs(loose.K[-10] - K_ss).max() <= 1e-3 * np.abs(K_ss).max()
    np.testing.assert_array_equal(loose.rows(loose.n + 5, loose.n + 8),
                                  [loose.n - 5, loose.n - 4, loose.n - 3])
    np.testing.assert_array_equal(loose.rows(loose.n - 2, loose.n + 1),
                                  [loose.n - 2, loose.n - 1, loose.n - 10])
    with pytest.raises(ValueError, match="schedule"):
        sched.rows(295, 305)


def test_random_walk_schedule_freezes_at_the_dare_and_repeats_its_last_gain() -> None:
    """estimation.md's random walk: period 1, the last gain repeated."""
    cfg = load_config(sets=[*ON, "estimation.theta_H_model=random_walk",
                            "estimation.q_theta_H=1", "estimation.q_column=1e-2"])
    m = AugmentedModel.from_setup(Setup.build(cfg, "neutral"))
    K_ss, _ = m.steady_state()
    loose = GainSchedule.compute(m, 1e-4, 20_000, rtol=1e-3)
    assert loose.frozen and loose.period == 1 and loose.n < 20_000
    assert np.abs(loose.K[-1] - K_ss).max() <= 1e-3 * np.abs(K_ss).max()
    np.testing.assert_array_equal(loose.rows(loose.n + 5, loose.n + 8), loose.n - 1)


def test_frozen_schedule_continues_with_the_last_gain(noisy) -> None:
    """Past a frozen schedule's end the recursion uses its last gain."""
    s, obs, r = noisy
    model, p0 = obs.model, FilterSettings.from_config(s.cfg).P0
    loose = GainSchedule.compute(model, p0, 20_000, rtol=1e-2)
    n = loose.n + 40
    ob = KalmanObserver(model, SensorSettings(noise=False), p0)
    ob.reset(np.zeros(NX), n)
    ob._schedule = loose
    xs, u = r.x[:n], r.intents[:n]
    for k0 in range(0, n, 10):
        ob.observe(xs[k0:k0 + 10], u[k0])
    z = np.zeros(NA)
    m = Sensors(SensorSettings(noise=False), s.params.K_T).measure(xs)
    base = loose.n - loose.period
    for k in range(n):
        i = k if k < loose.n else base + (k - base) % loose.period
        z = loose.A[i] @ z + loose.C[i] @ np.array([u[k, 1], 0.0]) + loose.K[i] @ m[k]
    np.testing.assert_allclose(ob.z_hat, z, rtol=1e-12, atol=1e-14)


def test_noise_off_readings_are_exact_and_the_error_is_the_filters_response() -> None:
    """With exact readings x-hat - x follows the filter's error recursion (1e-10).

    It is not zero: theta_H steps at every update in truth (up to ~1 rad at
    the start) by amounts the filter's model only knows in distribution, and
    the filter's slowest error mode decays with |lambda| ~ 0.9995 per step (~4 s).
    """
    s = Setup.build(load_config(sets=OFF_NOISE), "neutral")
    obs = make_observer(s)
    r = run(s, 0.2, 0.8, ExactSolver(), observer=obs)
    # exact readings: K_T (theta_SW - theta_S) as the sensor's H row forms it (to rounding)
    np.testing.assert_allclose(r.tau_meas, r.tau_T, rtol=0, atol=1e-13)
    model, sched = obs.model, obs._schedule
    th = r.intents[:, 0]
    dth = np.diff(np.concatenate([[0.0], th]))
    IKH = np.eye(NA)[None] - sched.K @ model.H
    e = np.zeros(NA)
    E = np.empty((s.n_steps, NA))
    for k in range(s.n_steps):
        e = IKH[k] @ (model.F @ e - model.F[:, NX] * dth[k])
        E[k] = e
    got = np.column_stack([r.x_hat - r.x, r.theta_H_hat - th])
    assert np.abs(got - E).max() <= RECURSION_RTOL * np.abs(E).max()
    # the error decays where the human's intent settles (the run's last 0.4 s; measured
    # 1.7e-5 of the largest error with the defaults' jump model)
    worst = np.abs(got[:, :NX]).max()
    assert worst > 1e-2 and np.abs(got[-200:, 7]).max() < 1e-4 * worst


def test_noise_off_and_a_constant_theta_H_tracks_exactly(noisy) -> None:
    """No intent step (theta_H = its initial estimate 0): x-hat = x to rounding."""
    s, obs, _ = noisy
    ob = KalmanObserver(obs.model, SensorSettings(noise=False),
                        FilterSettings.from_config(s.cfg).P0)
    stp = s.make_stepper("linear")
    x, _ = stp.reset()
    ob.reset(x, 2000)
    rng = np.random.default_rng(3)
    worst = 0.0
    for _ in range(200):
        u = np.array([0.0, rng.uniform(-0.5, 0.5)])
        xs, _ = stp.advance(u, 10)
        ob.observe(xs, u[:2])
        worst = max(worst, float(np.abs(ob.x_hat - xs[-1]).max()))
    assert worst < 1e-12 and abs(ob.z_hat[NX]) < 1e-12


def test_same_seed_same_run_other_seed_other_noise() -> None:
    s = Setup.build(load_config(sets=ON), "assistive")
    a = run(s, 0.2, 0.8, ExactSolver(), observer=make_observer(s, seed=5))
    b = run(s, 0.2, 0.8, ExactSolver(), observer=make_observer(s, seed=5))
    c = run(s, 0.2, 0.8, ExactSolver(), observer=make_observer(s, seed=6))
    for f in ("x", "x_hat", "tau_meas", "nees", "nis_state", "U", "U_automation"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
    assert not np.array_equal(a.tau_meas, c.tau_meas)
    assert not np.array_equal(a.x, c.x)  # the automation's moves follow its estimate
    # a reused observer restarts its noise stream at every run
    obs = make_observer(s, seed=5)
    run(s, 0.2, 0.8, ExactSolver(), observer=obs)
    d = run(s, 0.2, 0.8, ExactSolver(), observer=obs)
    np.testing.assert_array_equal(a.x_hat, d.x_hat)


def test_nees_and_nis_are_plausible(noisy) -> None:
    """One noisy run: the time averages lie near their degrees of freedom (9 and 6).

    Not the Monte Carlo test of estimation.md (the estimation report runs
    it over 50 seeds); a gross error in P or S would put them far off.
    """
    _, _, r = noisy
    assert 0.5 * 6 < float(np.mean(r.nis_state)) < 2.0 * 6
    assert 0.2 * 9 < float(np.mean(r.nees)) < 5.0 * 9
    assert r.metrics["mean_nees"] == pytest.approx(float(np.mean(r.nees)))


def test_observer_protocol_errors() -> None:
    m = AugmentedModel.from_setup(Setup.build(load_config(), "neutral"))
    ob = KalmanObserver(m, SensorSettings())
    with pytest.raises(RuntimeError, match="reset"):
        ob.observe(np.zeros((10, NX)), np.zeros(2))


def test_api_simulate_builds_the_observer_when_enabled() -> None:
    from hsc_verify.api import simulate

    cfg = load_config(sets=ON)
    a = simulate(cfg, "assistive", 0.2, 0.8, policy="infer", seed=11)
    s = Setup.build(cfg, "assistive")
    from hsc_verify.adapt.policies import make_policy

    b = run(s, 0.2, 0.8, ExactSolver(), policy=make_policy("infer", cfg),
            observer=make_observer(s, seed=11))
    for f in ("x", "x_hat", "tau_meas", "nees", "w_AR"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
    assert a.decisions[-1][1].estimate.interval == b.decisions[-1][1].estimate.interval
