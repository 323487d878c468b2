"""Tests of :mod:`hsc_verify.solvers.daqp_qp` and :mod:`hsc_verify.numerics.daqp_`.

Oracles: the project's active-set method (:class:`~hsc_verify.numerics.boxqp.BoxQP`,
:class:`~hsc_verify.solvers.exact.ExactSolver`), an independent method that
ends on an exact working set too, so agreement is to rounding
(``DAQP_VS_EXACT_RTOL``); the KKT natural residual and the Nash gap of the
solver-independent certificate (game.md); the stacked linear solve for the
unbounded game; U_i = 0 for an agent with q_i = 0.
"""

from __future__ import annotations

import sys
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hsc_verify.config import load_config
from hsc_verify.numerics import daqp_
from hsc_verify.numerics.boxqp import BoxQP
from hsc_verify.params import Weights
from hsc_verify.plant.linear import NX
from hsc_verify.sim import Setup, run
from hsc_verify.solvers import DAQPSolver, DAQPStats, ExactSolver, StackedSolver, make_solver
from hsc_verify.solvers.status import Status
from tests.hsc_verify.game.cases import default_game, game_cases, rel, update_data
from tests.processes import run_process
from tests.tolerances import (
    DAQP_CLOSED_LOOP_RTOL,
    DAQP_VS_EXACT_RTOL,
    KKT_ATOL,
    NASH_GAP_RTOL,
    QP_NATURAL_RESIDUAL_RTOL,
)


# --------------------------------------------------------------------------- problems
def _spd(rng: np.random.Generator, n: int, cond: float) -> np.ndarray:
    """Random SPD matrix with eigenvalues log-uniform in [1/sqrt(cond), sqrt(cond)]."""
    Q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    lam = np.exp(rng.uniform(-0.5, 0.5, n) * np.log(cond))
    M = (Q * lam) @ Q.T
    return (M + M.T) / 2


@st.composite
def box_qps(draw: st.DrawFn, n_max: int = 30) -> tuple[np.ndarray, np.ndarray, float | None]:
    """(M, B, theta_max): an SPD M (cond <= 1e4), 4 right-hand sides, a bound or None."""
    n = draw(st.integers(1, n_max))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    cond = 10.0 ** draw(st.floats(0.0, 4.0))
    tm = draw(st.one_of(st.none(), st.floats(0.05, 3.0)))
    scale = draw(st.sampled_from([0.1, 1.0, 10.0, 100.0]))
    return _spd(rng, n, cond), rng.normal(size=(4, n)) * scale, tm


# ------------------------------------------------------------------ the box-QP backend
@settings(max_examples=40)
@given(box_qps())
def test_daqp_equals_the_active_set_method_on_random_box_qps(problem) -> None:
    """Fresh and warm-started DAQP solves equal BoxQP's to rounding, each KKT-certified."""
    M, B, tm = problem
    exact = BoxQP(M, tm)
    warm = daqp_.BoxQPDAQP(M, tm)
    for b in B:  # the workspace carries its working set from one b to the next
        xa = exact.solve(b).x
        scale = max(1.0, float(np.max(np.abs(b))))
        for r in (daqp_.solve_box_qp(M, b, tm), warm.solve(b)):
            assert daqp_.solved(r.status) and r.exitflag == 1, r.status
            assert rel(r.x, xa) <= DAQP_VS_EXACT_RTOL
            assert exact.natural_residual(r.x, b) <= QP_NATURAL_RESIDUAL_RTOL * scale
            if tm is not None:
                assert np.max(np.abs(r.x)) <= tm  # clipped: bound components are exact
                assert r.lam.shape == (M.shape[0],)
            else:
                assert r.lam.size == 0  # no constraints at all


def test_unbounded_problem_has_no_constraints_and_one_iteration() -> None:
    rng = np.random.default_rng(3)
    M, b = _spd(rng, 12, 1e3), rng.normal(size=12) * 50.0
    r = daqp_.solve_box_qp(M, b, None)
    assert daqp_.solved(r.status) and r.iterations == 1
    assert rel(r.x, np.linalg.solve(M, b)) <= DAQP_VS_EXACT_RTOL


def test_exit_flags_map_to_statuses() -> None:
    assert daqp_.status_of(1) == "optimal" and daqp_.solved("optimal")
    assert daqp_.status_of(-4) == "iteration limit" and not daqp_.solved("iteration limit")
    assert daqp_.status_of(-5) == "nonconvex"
    assert daqp_.status_of(99) == "unknown exit flag 99"
    assert not daqp_.solved(daqp_.status_of(2))  # soft optimal: a bound given up
    assert not daqp_.solved(daqp_.NONFINITE_DATA)


def test_backend_refuses_bad_data_with_a_status_not_an_exception() -> None:
    rng = np.random.default_rng(0)
    M, b = _spd(rng, 5, 10.0), rng.normal(size=5)
    for bad in (np.nan, np.inf):
        bb = b.copy()
        bb[2] = bad
        for r in (daqp_.solve_box_qp(M, bb, 1.0), daqp_.BoxQPDAQP(M, 1.0).solve(bb)):
            assert r.status == daqp_.NONFINITE_DATA and r.exitflag is None
            assert np.isnan(r.x).all()
    Mn = M.copy()
    Mn[0, 0] = np.nan
    assert daqp_.BoxQPDAQP(Mn, 1.0).solve(b).status == daqp_.NONFINITE_DATA
    # not convex: DAQP's own refusal, at setup of a workspace or in a one-shot solve
    Mi = M - 2.0 * np.linalg.eigvalsh(M)[-1] * np.eye(5)
    assert daqp_.solve_box_qp(Mi, b, 1.0).status == "nonconvex"
    r = daqp_.BoxQPDAQP(Mi, 1.0).solve(b)
    assert r.status == f"{daqp_.SETUP_FAILED}: nonconvex" and r.exitflag == -5
    # a workspace recovers after refused data
    w = daqp_.BoxQPDAQP(M, 1.0)
    w.solve(np.full(5, np.nan))
    assert rel(w.solve(b).x, BoxQP(M, 1.0).solve(b).x) <= DAQP_VS_EXACT_RTOL
    with pytest.raises(ValueError, match="entries"):  # a programming error, not data
        w.solve(np.zeros(4))


def test_importing_hsc_verify_does_not_import_daqp() -> None:
    code = ("import sys, hsc_verify; from hsc_verify.solvers import DAQPSolver; DAQPSolver(); "
            "assert 'daqp' not in sys.modules, 'daqp imported'")
    p = run_process([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr


# ------------------------------------------------------------------------ the solver
def test_solver_declares_the_contract(cfg) -> None:
    s = make_solver("daqp", cfg)
    assert type(s) is DAQPSolver and s.name == "daqp"
    assert DAQPSolver.exact and DAQPSolver.warm_start and DAQPSolver.bounds


@settings(max_examples=30)
@given(game_cases())
def test_daqp_solver_equals_the_exact_solver_on_random_games(case) -> None:
    """Random modes/impedances, weights, states, bounds or none: same U, both certified."""
    wg, d = case
    a, r = ExactSolver().solve(wg, d), DAQPSolver().solve(wg, d)
    assert a.status is Status.SOLVED and r.status is Status.SOLVED, r.stats
    assert rel(r.U, a.U) <= DAQP_VS_EXACT_RTOL
    cert = wg.certificate(r.U, d)
    assert cert.is_nash(NASH_GAP_RTOL), (cert.nash_gap, cert.costs)
    assert cert.kkt_residual <= KKT_ATOL
    assert isinstance(r.stats, DAQPStats) and r.stats.exitflag == 1
    assert r.stats.daqp_status == "optimal" and r.iterations >= 1


@pytest.mark.parametrize("mode", ["neutral", "assistive"])
def test_unbounded_game(mode) -> None:
    """theta_max none: DAQP with no constraints equals the stacked stationarity solve."""
    g = default_game(mode, None)
    wg = g.weighted(Weights(0.2, 0.8), Weights(0.8, 0.2))
    d = update_data(g, np.full(NX, 0.05), 60.0, True, 0)
    r, s = DAQPSolver().solve(wg, d), StackedSolver().solve(wg, d)
    assert r.status is Status.SOLVED and r.iterations == 1
    assert rel(r.U, s.U) <= DAQP_VS_EXACT_RTOL
    assert wg.certificate(r.U, d).is_nash(NASH_GAP_RTOL)


@pytest.mark.parametrize("i", [0, 1])
def test_inactive_agent_plays_zero(i) -> None:
    """q_i = 0 (identity rows of M, zero b): U_i = 0 and the other agent's best response."""
    g = default_game("neutral")
    ws = [Weights(0.2, 0.8), Weights(0.8, 0.2)]
    ws[i] = Weights(0.0, 0.0, 2.0)
    wg = g.weighted(*ws)
    assert wg.active[i] is False
    d = update_data(g, np.full(NX, 0.1), 60.0, True, 0)
    r, a = DAQPSolver().solve(wg, d), ExactSolver().solve(wg, d)
    nc = g.n_control
    assert r.status is Status.SOLVED
    assert np.max(np.abs(r.U[i * nc:(i + 1) * nc])) <= 1e-14  # 0 up to one rounding
    assert rel(r.U, a.U) <= DAQP_VS_EXACT_RTOL
    assert wg.certificate(r.U, d).is_nash(NASH_GAP_RTOL)
    both = g.weighted(Weights(0.0, 0.0), Weights(0.0, 0.0, 2.0))
    assert np.max(np.abs(DAQPSolver().solve(both, d).U)) <= 1e-14


def test_warm_start_is_the_last_working_set_and_reset_forgets_it() -> None:
    """Along a sequence of updates the warm solver needs fewer iterations, same answers."""
    g = default_game("neutral")
    wg = g.weighted(Weights(1.0, 0.0), Weights(0.0, 1.0))  # opposite intents: at the bounds
    warm, cold = DAQPSolver(), DAQPSolver()
    its_warm, its_cold, peak = [], [], 0.0
    for X0 in np.linspace(40.0, 80.0, 9):
        d = update_data(g, np.zeros(NX), float(X0), True, 0)
        cold.reset()
        a, b = warm.solve(wg, d), cold.solve(wg, d)
        assert a.status is b.status is Status.SOLVED
        assert rel(a.U, b.U) <= DAQP_VS_EXACT_RTOL
        its_warm.append(a.iterations)
        its_cold.append(b.iterations)
        peak = max(peak, float(np.max(np.abs(a.U))))
    assert peak == 1.0  # bounds active, so the working sets are not empty
    assert sum(its_warm[1:]) < sum(its_cold[1:])
    warm.reset()
    d = update_data(g, np.zeros(NX), 40.0, True, 0)
    np.testing.assert_array_equal(warm.solve(wg, d).U, DAQPSolver().solve(wg, d).U)


def test_nonfinite_data_is_a_status_not_an_exception() -> None:
    g = default_game("neutral")
    wg = g.weighted(Weights(0.2, 0.8), Weights(0.8, 0.2))
    b = wg.rhs(update_data(g, np.zeros(NX), 60.0, True, 0))
    b[3] = np.nan
    r = DAQPSolver().solve_rhs(wg, b)
    assert r.status is Status.NONFINITE
    assert r.stats.daqp_status == daqp_.NONFINITE_DATA and r.stats.exitflag is None
    # a non-convex Hessian (not a WeightedGame the project builds): DAQP's refusal
    fake = SimpleNamespace(M=-np.eye(4), game=SimpleNamespace(theta_max=1.0))
    r = DAQPSolver().solve_rhs(fake, np.ones(4))  # type: ignore[arg-type]
    assert r.status is Status.QP_FAILED and r.stats.exitflag == -5


def test_closed_loop_with_daqp_equals_the_exact_run() -> None:
    """A whole bounded run (neutral conflict, 450 updates): same moves, same metrics."""
    cfg = load_config()
    setup = Setup.build(cfg, "neutral")
    rd = run(setup, 0.2, 0.8, make_solver("daqp", cfg))
    re = run(setup, 0.2, 0.8, make_solver("exact", cfg))
    assert rd.U.shape == re.U.shape
    assert rel(rd.U, re.U) <= DAQP_CLOSED_LOOP_RTOL
    assert np.max(np.abs(rd.U)) == 1.0  # the bounds are active in this run
    assert np.nanmax(rd.gap) <= NASH_GAP_RTOL * max(1.0, float(np.max(np.abs(rd.J))))
    assert np.nanmax(rd.kkt) <= KKT_ATOL
    for key in ("y_at_obstacle", "mean_J_H", "mean_J_A", "max_abs_tau_t"):
        assert rd.metrics[key] == pytest.approx(re.metrics[key], rel=1e-9, abs=1e-12), key
    assert rd.metrics["collision"] == re.metrics["collision"]
