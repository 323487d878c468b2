"""Tests of :mod:`hsc_verify.estimate.window` and :mod:`hsc_verify.estimate.batch`.

Oracles:
- the real closed-loop engine (``SteppedRun``): with exact data the true
  hypothesis must reproduce its tau_T window to rounding (estimation.md:
  1e-10 N m);
- a straightforward per-hypothesis loop built from the game's own objects
  (``HorizonGame.weighted`` -> ``WeightedGame.rhs_sigma`` -> ``BoxQP.solve``,
  the plant stepped one ZOH step at a time with ``DiscretePlant``), which
  shares no code with the batched replay but the game's matrices;
- the exact active-set :class:`~hsc_verify.numerics.boxqp.BoxQP` for the
  batched QP solves;
- the mirror symmetry of the game (y -> -y maps w_HR to 1 - w_HR).
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from hsc_verify.estimate.batch import BatchBoxQP
from hsc_verify.estimate.window import WindowModel, start_state
from hsc_verify.numerics.boxqp import BoxQP
from hsc_verify.params import Weights
from hsc_verify.plant.linear import NX

from .conftest import W_AR, W_HR, EngineWindow

# Tolerances (the reasons):
# true hypothesis vs the engine, N m: estimation.md's 1e-10 (measured 3e-15:
# the same products, a few roundings of tau ~ 3 N m).
ENGINE_ATOL = 1e-10
# batched replay vs the per-hypothesis loop, N m: the brief's 1e-12 (both
# exact; they differ only by the order of the products).
LOOP_ATOL = 1e-12
# batched box QP vs BoxQP.solve, rad: both exact on the same working set.
BATCH_QP_ATOL = 1e-12
# mirror symmetry of the log-likelihood, relative to max(1, |log p|): the
# grid h and 1 - h differ by an ulp, amplified through 20 updates.
MIRROR_RTOL = 1e-8

GRID = np.linspace(0.0, 1.0, 101)


def _loop_replay(ew: EngineWindow, h: float, w_A: Weights, x0: np.ndarray,
                 u_A: np.ndarray | None = None) -> np.ndarray:
    """tau_T of one hypothesis, one update and one plant step at a time."""
    s, m = ew.setup, ew.model
    wg = s.game.weighted(Weights.convention(h, s.cfg["human.w_theta"]), w_A)
    dp = s.plant.discrete(s.mpc.sim_dt)
    nc, spu = s.mpc.n_control, s.mpc.steps_per_update
    x, out = x0.copy(), []
    for j in range(ew.SG.shape[0]):
        U = wg.qp.solve(wg.rhs_sigma(ew.SG[j], x, s.scenario.offset)).x
        u = np.array([U[0], U[nc] if u_A is None else u_A[j], 0.0, 0.0])  # tau_V = F_w = 0
        for _ in range(spu):
            x = dp.Ad @ x + dp.Bd @ u
            out.append(m.K_T * (x[0] - x[2]))
    return np.array(out)


# ------------------------------------------------------------------ the engine
def test_true_hypothesis_reproduces_the_engine_window(engine_window: EngineWindow) -> None:
    ew = engine_window
    w_A = ew.setup.automation(W_AR)
    x0 = start_state(ew.x0, ew.tau0, ew.model.K_T)
    rep = ew.model.replay(x0, ew.SG, w_A, np.array([W_HR]))
    assert rep.tau_T.shape == (1, ew.tau.size)
    assert np.max(np.abs(rep.tau_T[0] - ew.tau)) <= ENGINE_ATOL
    assert np.max(np.abs(ew.tau)) > 0.5  # a window with torque in it
    np.testing.assert_allclose(rep.moves[0, :, 0], ew.u_H, rtol=0, atol=1e-12)
    np.testing.assert_allclose(rep.moves[0, :, 1], ew.u_A, rtol=0, atol=1e-12)
    np.testing.assert_allclose(rep.x_end[0], ew.x[-1], rtol=0, atol=1e-12)


def test_belief_mode_with_the_applied_moves_reproduces_the_engine(
        engine_window: EngineWindow) -> None:
    ew = engine_window
    x0 = start_state(ew.x0, ew.tau0, ew.model.K_T)
    rep = ew.model.replay(x0, ew.SG, ew.setup.automation(W_AR), np.array([W_HR]), u_A=ew.u_A)
    assert np.max(np.abs(rep.tau_T[0] - ew.tau)) <= ENGINE_ATOL


def test_wrong_hypotheses_are_worse(engine_window: EngineWindow) -> None:
    """The true grid point is a best one; hypotheses beyond the plateau are worse.

    In this window the human's intent sits at its bound for every w_HR <= 0.55,
    so those hypotheses predict the same trace as the truth (the plateau of
    estimation.md, where the likelihood is flat); beyond it the fit degrades
    monotonically and fast.
    """
    ew = engine_window
    x0 = start_state(ew.x0, ew.tau0, ew.model.K_T)
    ll, ssr = ew.model.loglik(x0, ew.SG, ew.tau, ew.setup.automation(W_AR), GRID, 0.02)
    i = int(np.flatnonzero(GRID == W_HR)[0])
    assert ll[i] == pytest.approx(0.0, abs=1e-12)
    assert ll[i] >= ll.max() - 1e-12
    plateau = GRID <= 0.55
    np.testing.assert_allclose(ll[plateau], 0.0, rtol=0, atol=1e-12)
    assert np.all(np.diff(ll[GRID >= 0.55]) < 0)
    assert np.all(ll[GRID >= 0.6] < -1e3)
    np.testing.assert_allclose(ssr, -2 * 0.02**2 * ll, rtol=1e-15)


def test_start_state_takes_the_twist_from_the_torque_sensor() -> None:
    x = np.arange(1.0, NX + 1)
    z = start_state(x, 0.5, 1000.0)
    assert z[0] == pytest.approx(x[2] + 0.5e-3, rel=1e-15)
    np.testing.assert_array_equal(np.delete(z, 0), np.delete(x, 0))
    assert x[0] == 1.0  # not modified in place


# --------------------------------------------------------- the per-hypothesis loop
@pytest.mark.parametrize("belief", [False, True], ids=["true_game", "belief"])
def test_batched_replay_equals_the_per_hypothesis_loop(engine_window: EngineWindow,
                                                       belief: bool) -> None:
    ew = engine_window
    rng = np.random.default_rng(3)
    h = np.concatenate([[0.0, 1.0, W_HR], rng.uniform(0, 1, 9)])
    w_A = ew.setup.automation(0.35)
    x0 = start_state(ew.x0, ew.tau0, ew.model.K_T)
    u_A = ew.u_A if belief else None
    rep = ew.model.replay(x0, ew.SG, w_A, h, u_A=u_A)
    for k, hk in enumerate(h):
        ref = _loop_replay(ew, float(hk), w_A, x0, u_A)
        assert np.max(np.abs(rep.tau_T[k] - ref)) <= LOOP_ATOL, hk


def test_replay_from_a_state_far_from_rest(engine_window: EngineWindow) -> None:
    """Many bounds active and changing: the batched solves stay exact."""
    ew = engine_window
    x0 = start_state(ew.x[-1] * 3.0, 4.0, ew.model.K_T)
    h = GRID[::7]
    w_A = ew.setup.automation(0.9)
    rep = ew.model.replay(x0, ew.SG, w_A, h)
    assert np.abs(rep.moves).max() == pytest.approx(1.0)
    for k in (0, 5, len(h) - 1):
        assert np.max(np.abs(rep.tau_T[k] - _loop_replay(ew, float(h[k]), w_A, x0))) <= LOOP_ATOL


# ------------------------------------------------------------------------ symmetry
@pytest.mark.parametrize("what", ["state", "path"])
def test_mirror_symmetry_of_the_likelihood(engine_window: EngineWindow, what: str) -> None:
    """y -> -y: the human with w_HR is the human with 1 - w_HR of the mirror world.

    ``state``: mirrored state, torque trace and automation weight, same path;
    ``path``: mirrored path shape and automation weight, same state and trace.
    """
    ew = engine_window
    m = ew.model
    x0 = start_state(ew.x0, ew.tau0, m.K_T)
    w_ar = 0.65
    ll, _ = m.loglik(x0, ew.SG, ew.tau, ew.setup.automation(w_ar), GRID, 0.02)
    if what == "state":
        llm, _ = m.loglik(-x0, ew.SG, -ew.tau, ew.setup.automation(1 - w_ar), GRID, 0.02)
    else:
        llm, _ = m.loglik(x0, -ew.SG, ew.tau, ew.setup.automation(1 - w_ar), GRID, 0.02)
    np.testing.assert_allclose(llm[::-1], ll, rtol=MIRROR_RTOL, atol=MIRROR_RTOL)


# ------------------------------------------------------------------------- checks
def test_coefficients_refuse_other_automation_weights(model: WindowModel) -> None:
    with pytest.raises(ValueError, match="w_R \\+ w_L = 1"):
        model.coefficients(GRID, Weights(0.5, 0.7))
    with pytest.raises(ValueError, match="in \\[0, 1\\]"):
        model.coefficients(np.array([1.5]), Weights(0.5, 0.5))


def test_loglik_refuses_a_trace_of_the_wrong_length(engine_window: EngineWindow) -> None:
    ew = engine_window
    with pytest.raises(ValueError, match="samples"):
        ew.model.loglik(ew.x0, ew.SG, ew.tau[:-1], ew.setup.automation(W_AR), GRID, 0.02)


# ------------------------------------------------------------------ batched box QP
def test_batch_boxqp_equals_boxqp_whatever_the_guess(model: WindowModel) -> None:
    qp = BoxQP(model.qp.M, model.qp.theta_max)
    bq = BatchBoxQP(qp, max_rounds=2)
    rng = np.random.default_rng(0)
    n = qp.n
    B = rng.standard_normal((60, n)) * np.array([1e-2, 1.0, 30.0, 300.0]).repeat(15)[:, None]
    for guess in (None, np.zeros((60, n), np.int8),
                  rng.integers(-1, 2, size=(60, n)).astype(np.int8)):
        X, W = bq.solve(B, guess)
        for k in range(B.shape[0]):
            ref = qp.solve(B[k])
            np.testing.assert_allclose(X[k], ref.x, rtol=0, atol=BATCH_QP_ATOL)
            assert qp.natural_residual(X[k], B[k]) <= 1e-10 * max(1.0, np.abs(B[k]).max())
        # the returned working sets are optimal: a second solve needs no fallback
        before = bq.n_fallback
        X2, _ = bq.solve(B, W)
        assert bq.n_fallback == before
        np.testing.assert_allclose(X2, X, rtol=0, atol=BATCH_QP_ATOL)


def test_batch_boxqp_unbounded() -> None:
    rng = np.random.default_rng(1)
    A = rng.standard_normal((6, 6))
    M = A @ A.T + 6 * np.eye(6)
    B = rng.standard_normal((4, 6))
    X, W = BatchBoxQP(BoxQP(M, None)).solve(B)
    np.testing.assert_allclose(X, np.linalg.solve(M, B.T).T, rtol=1e-12)
    assert not W.any()


# --------------------------------------------------------------------- performance
def test_window_replay_cost(engine_window: EngineWindow) -> None:
    """101 hypotheses, 20 updates: measured ~3-7 ms (machine load); a loose bound here."""
    ew = engine_window
    x0 = start_state(ew.x0, ew.tau0, ew.model.K_T)
    w_A = ew.setup.automation(W_AR)
    ew.model.replay(x0, ew.SG, w_A, GRID)
    best = np.inf
    for _ in range(5):
        t = time.perf_counter()
        ew.model.replay(x0, ew.SG, w_A, GRID)
        best = min(best, time.perf_counter() - t)
    assert best < 0.1


# ------------------------------------------------------------- retired hypotheses
def test_sums_with_caps_retire_rows_only_beyond_their_cap(engine_window: EngineWindow) -> None:
    """Oracle: the same replay without caps. A retired row's partial sum exceeds
    its cap and is at most its whole sum; a row within its cap is replayed to
    the end and its sum is the uncapped one (to the rounding of the batch)."""
    ew = engine_window
    x0 = start_state(ew.x0, ew.tau0, ew.model.K_T)
    w_A = ew.setup.automation(W_AR)
    full, done_all = ew.model.sums(x0, ew.SG, ew.tau, w_A, GRID)
    assert done_all.all()
    _, ssr_ll = ew.model.loglik(x0, ew.SG, ew.tau, w_A, GRID, 0.02)
    np.testing.assert_array_equal(full, ssr_ll)
    cap = np.full(GRID.size, float(np.median(full)))
    part, done = ew.model.sums(x0, ew.SG, ew.tau, w_A, GRID, cap=cap)
    assert 0 < done.sum() < GRID.size
    np.testing.assert_allclose(part[done], full[done], rtol=1e-12, atol=1e-20)
    gone = ~done
    assert np.all(part[gone] > cap[gone]) and np.all(part[gone] <= full[gone] * (1 + 1e-12))
    assert np.all(full[gone] > cap[gone]) and np.all(done[full <= cap])
