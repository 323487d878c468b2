"""Tests of :mod:`hsc_verify.solvers.ibr`: iterated best response by Clarabel.

Oracles: the exact equilibrium (active-set potential QP, itself checked
against Clarabel in test_game.py / test_boxqp.py), the stacked solve for the
unbounded game, the spectral radius of the Gauss-Seidel iteration matrix
M_AA^-1 M_AH M_HH^-1 M_HA (the linear rate of IBR without bounds), and each
agent's exact best response (WeightedGame.best_response).
"""

from __future__ import annotations

from functools import cache
from itertools import pairwise

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hsc_verify.config import ConfigError, load_config
from hsc_verify.game.potential import UpdateData, WeightedGame
from hsc_verify.params import Weights
from hsc_verify.plant.linear import NX
from hsc_verify.sim import Setup, run
from hsc_verify.solvers import ACCEPT_ITERATION_LIMIT, make_solver
from hsc_verify.solvers.exact import ExactSolver
from hsc_verify.solvers.ibr import IBRSettings, IBRSolver, IBRStats, IBRStudy, ibr_study
from hsc_verify.solvers.status import Status
from hsc_verify.testing import modes, states, weights
from tests.tolerances import IBR_RATE_RTOL, IBR_VS_EXACT_ATOL


@cache
def _setup(mode: str, bounded: bool) -> Setup:
    over = {} if bounded else {"mpc.theta_max": None}
    return Setup.build(load_config(overrides=over), mode)


def _data(setup: Setup, x: np.ndarray, X0: float) -> UpdateData:
    return setup.update_data(x, X0)


def _gs_rate(wg: WeightedGame) -> float:
    """Spectral radius of the Gauss-Seidel error map on U_A (unbounded game)."""
    nc = wg.game.n_control
    M = wg.M
    T = np.linalg.solve(M[nc:, nc:], M[nc:, :nc]) @ np.linalg.solve(M[:nc, :nc], M[:nc, nc:])
    return float(np.max(np.abs(np.linalg.eigvals(T))))


# ------------------------------------------------------------------ settings
def test_settings_defaults_from_config(cfg):
    s = IBRSettings.from_config(cfg)
    assert s.max_iter == cfg["ibr.max_iter"] == 5
    assert s.tol == cfg["ibr.tol"]


@pytest.mark.parametrize(("field", "value", "key"), [
    ("max_iter", 0, "ibr.max_iter"),
    ("max_iter", 2.5, "ibr.max_iter"),
    ("tol", -1.0, "ibr.tol"),
    ("tol", 0.0, "ibr.tol"),
    ("qp_tol", float("nan"), "ibr.qp_tol"),
])
def test_settings_refused_naming_the_field(field, value, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        IBRSettings(**{field: value})


def test_make_solver_builds_ibr(cfg):
    s = make_solver("ibr", cfg)
    assert isinstance(s, IBRSolver) and s.settings == IBRSettings.from_config(cfg)
    assert IBRSolver.from_config(cfg).settings == s.settings


# --------------------------------------------------------------- convergence
@settings(deadline=None)
@given(x=states(), X0=st.floats(0.0, 160.0), w_H=weights(convention=True),
       w_A=weights(convention=True), mode=modes(), bounded=st.booleans())
def test_ibr_converges_to_the_exact_equilibrium(x, X0, w_H, w_A, mode, bounded):
    setup = _setup(mode, bounded)
    wg = setup.weighted(w_H, w_A)
    d = _data(setup, x, X0)
    ref = ExactSolver().solve(wg, d)
    assert ref.status is Status.SOLVED
    solver = IBRSolver(IBRSettings(max_iter=500, tol=1e-11))
    res = solver.solve(wg, d)
    assert res.status is Status.SOLVED
    np.testing.assert_allclose(res.U, ref.U, rtol=0, atol=IBR_VS_EXACT_ATOL)
    stats = res.stats
    assert isinstance(stats, IBRStats) and stats.converged
    assert res.iterations == len(stats.step_norms) <= 500
    # the step norms contract: the median ratio of successive steps is < 1
    if res.iterations >= 3:
        assert stats.contraction_median < 1.0
    if bounded:
        assert np.max(np.abs(res.U)) <= setup.mpc.theta_max * (1 + 1e-9)


@settings(deadline=None)
@given(x=states(), X0=st.floats(0.0, 160.0), w_H=weights(convention=True),
       w_A=weights(convention=True), mode=modes())
def test_study_rate_is_the_gauss_seidel_spectral_radius(x, X0, w_H, w_A, mode):
    setup = _setup(mode, bounded=False)
    wg = setup.weighted(w_H, w_A)
    d = _data(setup, x, X0)
    Ustar = np.linalg.solve(wg.M, wg.rhs(d))
    rho = _gs_rate(wg)
    assert rho < 1.0
    n = int(min(200, max(8, np.ceil(np.log(1e-6) / np.log(rho)))))
    study = ibr_study(wg, d, Ustar, n)
    assert isinstance(study, IBRStudy) and study.distances.shape == (n,)
    assert 0.0 <= study.contraction < 1.0
    assert study.contraction == pytest.approx(rho, rel=IBR_RATE_RTOL)
    # monotone down to the inner solver's floor
    d_ = study.distances
    above = d_ > 1e-8
    assert np.all(np.diff(d_[above]) < 0)


def test_study_reports_distance_after_five_sweeps_and_sweeps_to_converge():
    setup = _setup("neutral", bounded=True)
    wg = setup.weighted(setup.human(1.0), setup.automation(1.0))
    d = _data(setup, np.zeros(8), 60.0)
    Ustar = ExactSolver().solve(wg, d).U
    study = ibr_study(wg, d, Ustar, 120)
    # same as running the solver itself from a cold start for 5 sweeps
    five = IBRSolver(IBRSettings(max_iter=5, tol=1e-300)).solve(wg, d)
    assert study.at(5) == pytest.approx(np.max(np.abs(five.U - Ustar)), rel=1e-6, abs=1e-9)
    assert study.at(5) > 1e-3  # the paper's 5 sweeps are far from the equilibrium here
    assert study.sweeps_to_tol is not None and study.sweeps_to_tol > 5
    assert study.distances[study.sweeps_to_tol - 1] <= study.tol
    assert study.distances[study.sweeps_to_tol - 2] > study.tol
    assert study.sweeps_to_tol_estimate == study.sweeps_to_tol
    assert 0.0 < study.contraction < 1.0
    # an extrapolation when n_iter is too short
    short = ibr_study(wg, d, Ustar, 20)
    assert short.sweeps_to_tol is None
    assert short.sweeps_to_tol_estimate == pytest.approx(study.sweeps_to_tol, rel=0.1)


def test_study_refuses_bad_arguments():
    setup = _setup("neutral", bounded=True)
    wg = setup.weighted(setup.human(0.2), setup.automation(0.8))
    with pytest.raises(ValueError, match="n_iter"):
        ibr_study(wg, None, np.zeros(40), 0, b=np.zeros(40))
    with pytest.raises(ValueError, match="right-hand side"):
        ibr_study(wg, None, np.zeros(40), 3)


# ----------------------------------------------------------- the procedure
def test_paper_procedure_five_sweeps_and_stats():
    setup = _setup("neutral", bounded=True)
    wg = setup.weighted(setup.human(0.2), setup.automation(0.8))
    d = _data(setup, np.zeros(8), 60.0)
    res = IBRSolver().solve(wg, d)
    stats = res.stats
    assert isinstance(stats, IBRStats)
    # SOLVED only when a sweep met the step tolerance; the paper's 5 sweeps end at MAX_ITER
    assert res.status is (Status.SOLVED if stats.converged else Status.MAX_ITER)
    assert 1 <= res.iterations <= 5 == IBRSettings().max_iter
    steps = stats.step_norms
    assert len(steps) == res.iterations
    assert res.residual_norm == steps[-1]
    if len(steps) >= 2:
        assert stats.contraction_last == pytest.approx(steps[-1] / steps[-2])
        ratios = [b / a for a, b in pairwise(steps)]
        assert stats.contraction_median == pytest.approx(float(np.median(ratios)))
    assert stats.converged == (steps[-1] < IBRSettings().tol)
    assert stats.qp_status is None


def test_too_few_sweeps_report_the_iteration_limit():
    """Sweeps that stop before the step tolerance give MAX_ITER, with the moves kept."""
    setup = _setup("neutral", bounded=True)
    wg = setup.weighted(setup.human(1.0), setup.automation(1.0))
    d = _data(setup, np.zeros(NX), 60.0)
    few = IBRSolver(IBRSettings(max_iter=2)).solve(wg, d)
    assert few.status is Status.MAX_ITER and few.iterations == 2
    assert few.stats.converged is False and np.isfinite(few.U).all()
    assert few.residual_norm == few.stats.step_norms[-1] >= IBRSettings().tol
    # the same game run to the tolerance is SOLVED
    many = IBRSolver(IBRSettings(max_iter=1000, tol=1e-9)).solve(wg, d)
    assert many.status is Status.SOLVED and many.stats.converged is True
    assert many.iterations > 2


def test_gauss_seidel_order_h_first_then_a():
    """One sweep = H's best response to A's moves, then A's to H's new moves."""
    setup = _setup("active_safety", bounded=True)
    wg = setup.weighted(setup.human(0.2), setup.automation(0.8))
    d = _data(setup, np.array([0.1, 0, 0.1, 0, 0.2, 0, 0, 0.5]), 50.0)
    res = IBRSolver(IBRSettings(max_iter=1)).solve(wg, d)
    nc = wg.game.n_control
    UH = wg.best_response(0, np.zeros(2 * nc), d)
    V = np.concatenate([UH, np.zeros(nc)])
    UA = wg.best_response(1, V, d)
    np.testing.assert_allclose(res.U, np.concatenate([UH, UA]), atol=1e-8)


def test_warm_start_from_previous_update():
    setup = _setup("neutral", bounded=True)
    wg = setup.weighted(setup.human(1.0), setup.automation(1.0))
    d = _data(setup, np.zeros(8), 60.0)
    solver = IBRSolver(IBRSettings(max_iter=300, tol=1e-11))
    first = solver.solve(wg, d)
    second = solver.solve(wg, d)
    assert first.iterations > 10
    assert second.stats.step_norms[0] < 1e-8  # starts at the previous solution
    solver.reset()
    again = solver.solve(wg, d)
    assert again.iterations == first.iterations  # reset: cold start again


def test_agent_without_path_weight_plays_zero():
    setup = _setup("neutral", bounded=True)
    wg = setup.weighted(setup.human(0.3), Weights(0.0, 0.0, 1.0))
    d = _data(setup, np.zeros(8), 80.0)
    res = IBRSolver().solve(wg, d)
    nc = wg.game.n_control
    np.testing.assert_array_equal(res.U[nc:], 0.0)
    np.testing.assert_allclose(res.U, ExactSolver().solve(wg, d).U, atol=IBR_VS_EXACT_ATOL)


def test_solve_rhs_equals_solve():
    setup = _setup("assistive", bounded=True)
    wg = setup.weighted(setup.human(0.2), setup.automation(0.8))
    d = _data(setup, np.zeros(8), 70.0)
    a = IBRSolver().solve(wg, d)
    b = IBRSolver().solve_rhs(wg, wg.rhs(d))
    np.testing.assert_array_equal(a.U, b.U)


def test_nonfinite_data_is_reported_not_hidden():
    setup = _setup("neutral", bounded=True)
    wg = setup.weighted(setup.human(0.2), setup.automation(0.8))
    b = np.full(2 * wg.game.n_control, np.nan)
    res = IBRSolver().solve_rhs(wg, b)
    assert res.status in (Status.QP_FAILED, Status.NONFINITE)


def test_closed_loop_ibr_reference_case(cfg):
    setup = Setup.build(cfg, "assistive")
    ref = run(setup, 0.2, 0.8, ExactSolver())
    res = run(setup, 0.2, 0.8, IBRSolver(IBRSettings.from_config(cfg)),
              accept=ACCEPT_ITERATION_LIMIT)  # the paper's 5 sweeps, as specified
    assert abs(res.metrics["y_at_obstacle"] - ref.metrics["y_at_obstacle"]) <= 1e-3
    assert res.metrics["mean_J_H"] == pytest.approx(ref.metrics["mean_J_H"], rel=1e-3)
