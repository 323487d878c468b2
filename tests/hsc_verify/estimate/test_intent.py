"""Tests of :mod:`hsc_verify.estimate.intent`: the grid Bayes filter over w_HR.

Oracles: Bayes' rule by hand (products of likelihoods, normalised), filterpy's
``discrete_bayes.normalize``, closed forms (the vertex of a sampled Gaussian
log density, its 95 % interval +-1.96 sigma), exchangeability (relabelling
hypotheses of equal likelihood changes nothing), conservation of mass and
reflection at the ends for the drift, and the real closed loop for a whole
run of decisions.
"""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.discrete_bayes import normalize
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from hsc_verify.estimate.intent import (
    GridPosterior,
    IntentEstimate,
    IntentFilter,
    credible_interval,
    refined_map,
    reflecting_kernel,
)
from hsc_verify.estimate.settings import IntentSettings
from hsc_verify.sim import SteppedRun

from .conftest import W_AR, W_HR, EngineWindow, window_path_terms

_LOGLIK = arrays(np.float64, st.integers(3, 40),
                 elements=st.floats(-1e5, 0.0, allow_nan=False, allow_infinity=False))


# ------------------------------------------------------------------- Bayes' rule
def test_update_is_bayes_rule_in_the_log_domain() -> None:
    rng = np.random.default_rng(0)
    g = GridPosterior(11)
    lls = [rng.uniform(-5, 0, 11) for _ in range(3)]
    for ll in lls:
        g.update(ll)
    ref = np.exp(np.sum(lls, axis=0))
    np.testing.assert_allclose(g.posterior, ref / ref.sum(), rtol=1e-13)
    assert g.posterior.sum() == pytest.approx(1.0, abs=1e-15)
    # filterpy's normaliser on the shifted exponentiated log posterior
    lp = np.sum(lls, axis=0)
    np.testing.assert_allclose(g.posterior, normalize(np.exp(lp - lp.max())), rtol=1e-13)
    # the linear posterior and the normalised log posterior agree
    np.testing.assert_allclose(g.posterior, np.exp(g.logpost), rtol=1e-14)


def test_huge_gaps_do_not_underflow() -> None:
    """Gaps of 1e3-1e5 nats between hypotheses (estimation.md) keep a finite posterior."""
    g = GridPosterior(5)
    g.update(np.array([-1e5, -3e4, -2e4 - 1.0, -2e4, -9e4]))
    p = g.posterior
    assert np.isfinite(g.logpost).all()
    assert p[3] == pytest.approx(1 / (1 + np.exp(-1.0)), rel=1e-14)
    assert p[2] == pytest.approx(np.exp(-1.0) / (1 + np.exp(-1.0)), rel=1e-14)
    # kept exactly in the log domain: -1e5 - (-2e4 + log(1 + e^-1))
    assert g.logpost[0] == pytest.approx(-8e4 - np.log1p(np.exp(-1.0)), rel=1e-15)


@given(_LOGLIK, st.randoms(use_true_random=False))
def test_posterior_is_equivariant_under_relabelling(ll: np.ndarray, rnd) -> None:
    perm = np.arange(ll.size)
    rnd.shuffle(perm)
    a, b = GridPosterior(ll.size), GridPosterior(ll.size)
    a.update(ll)
    b.update(ll[perm])
    np.testing.assert_allclose(b.posterior, a.posterior[perm], rtol=1e-12, atol=1e-300)


@given(_LOGLIK, st.integers(0, 2**32 - 1))
def test_equal_likelihoods_get_equal_posteriors(ll: np.ndarray, seed: int) -> None:
    """Hypotheses of equal likelihood are exchangeable: their order changes nothing."""
    rng = np.random.default_rng(seed)
    ll = ll.copy()
    idx = rng.choice(ll.size, size=min(3, ll.size), replace=False)
    ll[idx] = ll[idx[0]]
    g = GridPosterior(ll.size)
    g.update(ll)
    p = g.posterior
    assert np.all(p[idx] == p[idx[0]])
    swapped = ll.copy()
    swapped[idx] = swapped[idx[::-1]]
    g2 = GridPosterior(ll.size)
    g2.update(swapped)
    np.testing.assert_array_equal(g2.posterior, p)


def test_update_refuses_bad_input() -> None:
    g = GridPosterior(5)
    with pytest.raises(ValueError, match="active"):
        g.update(np.zeros(4))
    with pytest.raises(ValueError, match="NaN"):
        g.update(np.array([0, 0, np.nan, 0, 0]))
    with pytest.raises(ValueError, match="zero likelihood"):
        g.update(np.full(5, -np.inf))
    with pytest.raises(ValueError, match="drift"):
        GridPosterior(5, prune_nats=30.0, drift=0.1)


# ------------------------------------------------------------------------ pruning
def test_pruned_hypotheses_never_return() -> None:
    g = GridPosterior(7, prune_nats=30.0)
    g.update(np.array([-100.0, -40.0, -20.0, 0.0, -10.0, -31.0, -29.0]))
    np.testing.assert_array_equal(g.active, [False, False, True, True, True, False, True])
    assert g.posterior[~g.active].max() == 0.0
    # the next window favours a pruned one: it is not replayed, it stays out
    g.update(np.array([0.0, -51.0, -51.0, -51.0]))
    np.testing.assert_array_equal(g.active, [False, False, True, False, False, False, False])
    assert g.posterior[2] == 1.0
    g.reset()
    assert g.active.all() and g.posterior == pytest.approx(np.full(7, 1 / 7))


# -------------------------------------------------------------------------- drift
@pytest.mark.parametrize("n", [3, 11, 101])
@pytest.mark.parametrize("drift", [1e-4, 0.01, 0.05, 0.3, 2.0])
def test_drift_kernel_conserves_mass_and_is_doubly_stochastic(n: int, drift: float) -> None:
    T = reflecting_kernel(n, drift)
    assert np.all(T >= 0)
    np.testing.assert_allclose(T.sum(axis=0), 1.0, rtol=0, atol=1e-14)
    np.testing.assert_allclose(T, T.T, rtol=0, atol=1e-15)
    p = np.random.default_rng(n).dirichlet(np.ones(n))
    assert (T @ p).sum() == pytest.approx(1.0, abs=1e-14)


def test_drift_reflects_at_the_ends_and_does_not_wrap() -> None:
    n, drift = 101, 0.03  # 3 grid steps
    T = reflecting_kernel(n, drift)
    for end, other in ((0, n - 1), (n - 1, 0)):
        p = np.zeros(n)
        p[end] = 1.0
        q = T @ p
        assert q.sum() == pytest.approx(1.0, abs=1e-15)
        assert q[other] < 1e-100  # nothing wrapped round
        near = slice(0, 30) if end == 0 else slice(n - 30, n)
        assert q[near].sum() == pytest.approx(1.0, abs=1e-12)
        # mass that would leave [0, 1] is folded back: more than half stays at the end
        assert q[end] == max(q) and q[end] > 0.1
    # in the interior it is the discretised Gaussian, symmetric about its start
    p = np.zeros(n)
    p[50] = 1.0
    q = T @ p
    np.testing.assert_allclose(q[50 - 10:50], q[51:61][::-1], rtol=1e-14)
    m = np.arange(n) - 50
    assert np.sqrt(q @ m**2) == pytest.approx(3.0, rel=1e-6)
    # the uniform prior is stationary
    np.testing.assert_allclose(T @ np.full(n, 1 / n), 1 / n, rtol=1e-13)


def test_zero_drift_is_the_identity() -> None:
    np.testing.assert_array_equal(reflecting_kernel(9, 0.0), np.eye(9))
    g = GridPosterior(9)
    g.update(np.linspace(-3, 0, 9))
    p = g.posterior.copy()
    g.predict()
    np.testing.assert_array_equal(g.posterior, p)


def test_predict_applies_the_kernel_to_the_posterior() -> None:
    g = GridPosterior(21, drift=0.1)
    g.update(-0.5 * ((g.h - 0.9) / 0.05) ** 2)
    p = g.posterior.copy()
    g.predict()
    np.testing.assert_allclose(g.posterior, reflecting_kernel(21, 0.1) @ p, rtol=1e-12)


# ------------------------------------------------------------------------ summaries
@pytest.mark.parametrize("mu", [0.3137, 0.5, 0.81])
def test_refined_map_is_exact_for_a_gaussian(mu: float) -> None:
    h = np.linspace(0, 1, 101)
    lp = -0.5 * ((h - mu) / 0.003) ** 2  # sharp: gaps of ~100 nats to the neighbours
    assert refined_map(h, lp) == pytest.approx(mu, abs=1e-12)


def test_refined_map_at_the_ends_and_on_plateaus() -> None:
    h = np.linspace(0, 1, 11)
    assert refined_map(h, -((h + 0.05) ** 2) * 100) == 0.0   # vertex below 0: clipped
    assert refined_map(h, -((h - 1.02) ** 2) * 100) == 1.0
    flat = np.where(h <= 0.4, 0.0, -50.0)
    assert refined_map(h, flat) == 0.0                       # plateau: the grid point
    pruned = np.where(np.arange(11) == 6, 0.0, -np.inf)
    assert refined_map(h, pruned) == pytest.approx(0.6)


def test_credible_interval_of_a_wide_gaussian() -> None:
    h = np.linspace(0, 1, 1001)
    p = np.exp(-0.5 * ((h - 0.5) / 0.05) ** 2)
    lo, hi = credible_interval(h, p / p.sum())
    assert lo == pytest.approx(0.5 - 1.959964 * 0.05, abs=2e-4)
    assert hi == pytest.approx(0.5 + 1.959964 * 0.05, abs=2e-4)


def test_credible_interval_of_a_point_mass_is_its_cell() -> None:
    h = np.linspace(0, 1, 101)
    for i, want in ((37, (0.37 - 0.00475, 0.37 + 0.00475)), (0, (0.0, 0.00475)),
                    (100, (1 - 0.00475, 1.0))):
        p = np.zeros(101)
        p[i] = 1.0
        lo, hi = credible_interval(h, p)
        assert lo == pytest.approx(want[0], abs=1e-12)
        assert hi == pytest.approx(want[1], abs=1e-12)
        assert lo <= h[i] <= hi


def test_uniform_prior_summaries() -> None:
    est = GridPosterior(101).estimate()
    assert isinstance(est, IntentEstimate)
    assert est.mean == pytest.approx(0.5, abs=1e-15)
    assert est.std == pytest.approx(np.sqrt((101**2 - 1) / 12) / 100, rel=1e-12)
    assert est.interval == pytest.approx((0.025 * 101 / 100 - 0.005, 1 - 0.025 * 101 / 100 + 0.005))
    assert np.isnan(est.nis) and est.n_windows == 0
    assert est.point("hybrid") == est.mean == est.point("mean")
    with pytest.raises(ValueError, match="kind"):
        est.point("median")


def test_hybrid_point_switches_to_the_map_when_sharp() -> None:
    g = GridPosterior(101)
    g.update(-0.5 * ((g.h - 0.2345) / 0.002) ** 2)
    est = g.estimate()
    assert est.std < est.grid_step
    assert est.point("hybrid") == est.map == pytest.approx(0.2345, abs=1e-9)
    assert est.point("map") == est.map


def test_nis_of_the_best_hypothesis() -> None:
    g = GridPosterior(4)
    g.update(np.array([-10.0, -3.0, -50.0, -7.0]), n_samples=6)
    assert g.nis == pytest.approx(2 * 3.0 / 6)


# -------------------------------------------------------------- the whole filter
def test_filter_on_engine_windows_finds_the_human(setup, model) -> None:
    """Exact data, default settings (pruning at 30 nats): a run of decisions.

    Until the conflict leaves the bound the likelihood is flat for
    w_HR in [0, 0.3] (the plateau); later windows single out the truth.
    """
    sr = SteppedRun(setup)
    sr.reset(W_HR, W_AR)
    filt = IntentFilter(model, IntentSettings())
    spu, x, tau0 = setup.mpc.steps_per_update, np.zeros(8), 0.0
    history = []
    while not sr.done:
        win = sr.advance(min(200, sr.n_steps - sr.k))
        n = (win.k1 - win.k0) // spu
        SG = window_path_terms(setup, model, win.k0 // spu, n)
        est = filt.update(x, tau0, SG, win.tau_T, setup.automation(W_AR))
        history.append(est)
        assert est.interval[0] <= W_HR <= est.interval[1]
        assert est.posterior.sum() == pytest.approx(1.0, abs=1e-12)
        x, tau0 = win.x[-1], float(win.tau_T[-1])
    first, last = history[0], history[-1]
    assert first.interval[1] < 0.35 and first.std > first.grid_step
    assert last.active.sum() == 1 and last.point("hybrid") == pytest.approx(W_HR, abs=1e-12)
    assert last.nis < 1e-20  # exact data: the true hypothesis fits to rounding
    assert filt.point() == last.point("hybrid")


def test_filter_belief_mode_needs_the_applied_moves(engine_window: EngineWindow) -> None:
    ew = engine_window
    filt = IntentFilter(ew.model, IntentSettings(automation_game="belief", prune_nats=None))
    with pytest.raises(ValueError, match="u_A"):
        filt.update(ew.x0, ew.tau0, ew.SG, ew.tau, ew.setup.automation(W_AR))
    est = filt.update(ew.x0, ew.tau0, ew.SG, ew.tau, ew.setup.automation(W_AR), u_A=ew.u_A)
    assert est.active.all()
    i = int(np.flatnonzero(est.hypotheses == W_HR)[0])
    assert est.log_posterior[i] == pytest.approx(est.log_posterior.max(), abs=1e-9)


def test_filter_with_drift_diffuses_between_windows(engine_window: EngineWindow) -> None:
    ew = engine_window
    filt = IntentFilter(ew.model, IntentSettings(prune_nats=None, drift=0.02))
    a = filt.update(ew.x0, ew.tau0, ew.SG, ew.tau, ew.setup.automation(W_AR))
    b = filt.update(ew.x0, ew.tau0, ew.SG, ew.tau, ew.setup.automation(W_AR))
    assert b.n_windows == 2 and a.active.all() and b.active.all()
    # the diffused mass leaks past the plateau's edge, and the second window
    # removes most of it again
    assert b.posterior[a.hypotheses > 0.6].sum() < 1e-6
    assert b.posterior.sum() == pytest.approx(1.0, abs=1e-12)


# ------------------------------------------- the NIS at the refined best hypothesis
OFF_GRID = 0.2037  # a truth 0.37 grid steps from the nearest hypothesis (0.20)


def test_nis_is_scored_at_the_refined_best_and_equals_a_direct_replay(setup, model) -> None:
    """Exact data from a truth between grid points (a window past the plateau): the
    NIS is that of a direct replay at the refined best w_HR, which lands near the truth
    (the residuals are quadratic in w_HR while the active sets hold; here they change
    within the three points' span, so the vertex is 0.03 grid steps off), so it is far
    below the best grid point's."""
    from hsc_verify.estimate.window import start_state

    sr = SteppedRun(setup)
    sr.reset(OFF_GRID, W_AR)
    first = sr.advance(3000)  # steps 3000-3200: past the plateau (before ~2 s and after)
    win = sr.advance(200)
    spu = setup.mpc.steps_per_update
    SG = window_path_terms(setup, model, 3000 // spu, 200 // spu)
    w_A = setup.automation(W_AR)
    x, tau0 = first.x[-1], float(first.tau_T[-1])
    filt = IntentFilter(model, IntentSettings(prune_nats=None, refine_nis=True))
    est = filt.update(x, tau0, SG, win.tau_T, w_A)
    sig, n = filt.settings.sigma_tau, win.tau_T.size
    plain = IntentFilter(model, IntentSettings(prune_nats=None)).update(x, tau0, SG,
                                                                          win.tau_T, w_A)
    np.testing.assert_array_equal(plain.posterior, est.posterior)  # a diagnostic only
    x0 = start_state(x, tau0, model.K_T)
    w, ssr = filt.refined_best(x0, SG, win.tau_T, w_A, 0.20)
    assert w == pytest.approx(OFF_GRID, abs=0.05 * 0.01)
    _, direct = model.loglik(x0, SG, win.tau_T, w_A, np.array([w]), sig)
    assert est.nis == filt.grid.nis == ssr / sig**2 / n
    # the vertex's sum, interpolated or replayed, is a direct replay's (to rounding)
    assert ssr == pytest.approx(direct[0], rel=1e-9)
    _, grid = model.loglik(x0, SG, win.tau_T, w_A, np.array([0.20]), sig)
    assert est.nis < 0.05 * grid[0] / sig**2 / n
    assert plain.nis == pytest.approx(grid[0] / sig**2 / n, rel=1e-9)  # off: the grid's
    # the posterior is untouched by the scoring: the grid's best is still 0.20
    assert est.hypotheses[np.argmax(est.posterior)] == pytest.approx(0.20)


def test_refined_best_on_a_plateau_is_a_direct_replay(engine_window: EngineWindow) -> None:
    """The first windows' plateau (the intents at the bound, every w_HR near 0 fits to
    rounding): the refined point stays between the end points and its sum is a replay's."""
    ew = engine_window
    filt = IntentFilter(ew.model, IntentSettings(prune_nats=None))
    from hsc_verify.estimate.window import start_state

    x0 = start_state(ew.x0, ew.tau0, ew.model.K_T)
    w_A = ew.setup.automation(W_AR)
    w, ssr = filt.refined_best(x0, ew.SG, ew.tau, w_A, 0.0)
    _, direct = ew.model.loglik(x0, ew.SG, ew.tau, w_A, np.array([w]), 0.02)
    assert ssr == pytest.approx(direct[0], rel=1e-6, abs=1e-24)
    assert 0.0 <= w <= 0.02 and ssr < 1e-20


def test_refined_best_interpolates_only_affine_replays(setup, model, monkeypatch) -> None:
    """Where the three replays are affine in w_HR the vertex's trace is interpolated
    (no fourth replay) and equals a replay there; elsewhere it is replayed."""
    from hsc_verify.estimate.window import start_state

    sr = SteppedRun(setup)
    sr.reset(OFF_GRID, W_AR)
    first = sr.advance(3000)
    win = sr.advance(200)
    SG = window_path_terms(setup, model, 300, 20)
    w_A = setup.automation(W_AR)
    x0 = start_state(first.x[-1], float(first.tau_T[-1]), model.K_T)
    filt = IntentFilter(model, IntentSettings(prune_nats=None))
    calls: list[int] = []
    orig = type(model).loglik

    def counted(self, *a, **k):
        calls.append(1)
        return orig(self, *a, **k)

    monkeypatch.setattr(type(model), "loglik", counted)
    # a span inside one active-set region (a grid step of 1e-5 around the truth): affine
    fine = IntentFilter(model, IntentSettings(n_hypotheses=100_000, prune_nats=None))
    near = float(fine.hypotheses[np.argmin(np.abs(fine.hypotheses - OFF_GRID))])
    w, ssr = fine.refined_best(x0, SG, win.tau_T, w_A, near)
    assert not calls  # interpolated
    _, direct = orig(model, x0, SG, win.tau_T, w_A, np.array([w]), 0.02)
    assert ssr == pytest.approx(direct[0], rel=1e-9, abs=1e-18)
    assert w == pytest.approx(OFF_GRID, abs=1e-9) and ssr < 1e-20  # exact data: the truth
    # the 0.01 grid's span holds an active-set change: the vertex is replayed
    w, ssr = filt.refined_best(x0, SG, win.tau_T, w_A, 0.20)
    assert calls
