"""Tests of :mod:`hsc_verify.solvers.cgmres`: the continuation, the barrier, guards.

(The GMRES kernel itself is tested in ``tests/hsc_verify/numerics/test_gmres.py``.)

Oracles:

- the continuation's defining property on the linear (unbounded) residual:
  with exact GMRES, F(U_k; d_k) = (1 - zeta dt) F(U_{k-1}; d_{k-1}) as vectors,
  F evaluated by WeightedGame.residual;
- the stacked linear solve (unbounded game) and an independent dense Newton
  method on the same barrier problem (bounded game), with the exact
  active-set equilibrium for the closed-loop acceptance.
"""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hsc_verify.config import ConfigError, load_config
from hsc_verify.game.potential import UpdateData, WeightedGame
from hsc_verify.sim import Setup, run
from hsc_verify.solvers import make_solver
from hsc_verify.solvers.cgmres import CGMRESSettings, CGMRESSolver, CGMRESStats
from hsc_verify.solvers.exact import ExactSolver
from hsc_verify.solvers.status import SolverError, Status
from hsc_verify.testing import modes, states, weights
from tests.tolerances import (
    CGMRES_BARRIER_ATOL,
    CGMRES_COST_RTOL,
    CGMRES_JVP_ATOL,
    CGMRES_RATE_RTOL,
    CGMRES_UNBOUNDED_RTOL,
    CGMRES_Y_ATOL,
)

CASES = Path(__file__).resolve().parents[3].parent / "shared" / "reference" / "cases.json"


@cache
def _setup(mode: str, bounded: bool) -> Setup:
    over = {} if bounded else {"mpc.theta_max": None}
    return Setup.build(load_config(overrides=over), mode)


def _data(setup: Setup, x: np.ndarray, X0: float) -> UpdateData:
    return setup.update_data(x, X0)


def _exact_gmres_settings(**kw) -> CGMRESSettings:
    """k_max = the number of unknowns (40): GMRES solves each update's system exactly."""
    return CGMRESSettings(**{"k_max": 40, "gmres_rtol": 1e-15, **kw})


# ------------------------------------------------------------------ settings
def test_settings_from_config_are_the_toml_values(cfg):
    s = CGMRESSettings.from_config(cfg)
    for key in ("k_max", "zeta_dt", "barrier", "fd_step", "newton_iters", "newton_k_max",
                "residual_bound", "fallback"):
        assert getattr(s, key) == cfg[f"cgmres.{key}"]
    assert s.k_max == 10 and s.zeta_dt == 1.0


@pytest.mark.parametrize(("field", "value", "rule"), [
    ("zeta_dt", 2.5, "must be < 2"),
    ("zeta_dt", 2.0, "must be < 2"),
    ("zeta_dt", 0.0, "must be > 0"),
    ("k_max", 0, "must be an integer >= 1"),
    ("barrier", 0.0, "must be > 0"),
    ("fd_step", -1e-6, "must be > 0"),
    ("newton_iters", 1.5, "must be an integer"),
    ("residual_bound", 0.0, "must be > 0"),
    ("boundary_fraction", 1.0, "must lie in"),
    ("jvp", "exact", "must be"),
])
def test_settings_refused_naming_field_and_rule(field, value, rule):
    with pytest.raises(ConfigError) as exc:
        CGMRESSettings(**{field: value})
    msg = str(exc.value)
    assert f"cgmres.{field}" in msg and rule in msg


def test_make_solver_builds_cgmres(cfg):
    s = make_solver("cgmres", cfg)
    assert isinstance(s, CGMRESSolver) and s.settings == CGMRESSettings.from_config(cfg)


# ----------------------------------------------------- continuation rate
@settings(deadline=None)
@given(x=states(), X0=st.floats(0.0, 140.0), w_H=weights(convention=True),
       w_A=weights(convention=True), mode=modes(), zdt=st.floats(0.1, 1.9))
def test_residual_decays_at_rate_one_minus_zeta_dt_on_moving_data(x, X0, w_H, w_A, mode, zdt):
    """Unbounded game: F(U_k; d_k) = (1 - zeta dt) F(U_{k-1}; d_{k-1}), d moving."""
    setup = _setup(mode, bounded=False)
    wg = setup.weighted(w_H, w_A)
    # a deliberately poor initial solve (one Newton step with one GMRES iteration)
    solver = CGMRESSolver(_exact_gmres_settings(zeta_dt=zdt, newton_iters=1, newton_k_max=1))
    d = _data(setup, x, X0)
    solver.solve(wg, d)
    F_prev = wg.residual(solver.continuation.U, d)
    assert np.linalg.norm(F_prev) > 1e-3
    for k in range(1, 6):
        d = _data(setup, x * (1 - 0.1 * k), X0 + 0.4 * k)  # state and position move
        F_moved = wg.residual(solver.continuation.U, d)
        res = solver.solve(wg, d)
        F = wg.residual(res.U, d)
        scale = np.linalg.norm((1 - zdt) * F_prev - F_moved)
        np.testing.assert_allclose(F, (1 - zdt) * F_prev, rtol=0, atol=CGMRES_RATE_RTOL * scale)
        assert res.residual_norm == pytest.approx(np.linalg.norm(F), rel=1e-6, abs=1e-9)
        F_prev = F


def test_residual_norm_ratio_is_half_for_fixed_data():
    """The brief's check: fixed d, zeta dt = 0.5, exact GMRES: |F_{k+1}| / |F_k| = 0.5."""
    setup = _setup("neutral", bounded=False)
    wg = setup.weighted(setup.human(0.2), setup.automation(0.8))
    d = _data(setup, np.array([0.2, 0.0, 0.2, 0.0, 0.3, 0.05, 0.02, 1.0]), 50.0)
    solver = CGMRESSolver(_exact_gmres_settings(zeta_dt=0.5, newton_iters=1, newton_k_max=2))
    norms = [solver.solve(wg, d).residual_norm for _ in range(12)]
    ratios = np.array(norms[1:]) / np.array(norms[:-1])
    np.testing.assert_allclose(ratios, 0.5, rtol=1e-6)


@pytest.mark.parametrize("h", [1e-6, 1e-8])
def test_barrier_residual_decays_at_rate_on_the_bounded_game(h):
    """With bounds F_bar is nonlinear: the rate holds asymptotically, up to the FD error.

    The forward difference of the barrier gradient errs by h phi''/2 relative
    to phi', i.e. by 1.5 h / delta on a component at distance delta from its
    bound; the rate |F_k| / |F_{k-1}| then deviates from 1 - zeta dt by at most
    zeta dt times that.
    """
    setup = _setup("neutral", bounded=True)
    wg = setup.weighted(setup.human(0.2), setup.automation(0.8))
    d = _data(setup, np.zeros(8), 70.0)
    zdt = 0.5
    solver = CGMRESSolver(_exact_gmres_settings(zeta_dt=zdt, newton_iters=3, fd_step=h))
    norms = [solver.solve(wg, d).residual_norm for _ in range(25)]
    ratios = np.array(norms[1:]) / np.array(norms[:-1])
    assert norms[0] > 1e-6
    delta = float(np.min(setup.mpc.theta_max - np.abs(solver.continuation.U)))
    np.testing.assert_allclose(ratios[-8:], 1 - zdt, rtol=0,
                               atol=zdt * 1.5 * h / delta + CGMRES_RATE_RTOL)


# --------------------------------------------------------------- accuracy
@settings(deadline=None)
@given(x=states(), X0=st.floats(0.0, 160.0), w_H=weights(convention=True),
       w_A=weights(convention=True), mode=modes())
def test_matches_the_stacked_solve_on_the_unbounded_game(x, X0, w_H, w_A, mode):
    setup = _setup(mode, bounded=False)
    wg = setup.weighted(w_H, w_A)
    d = _data(setup, x, X0)
    res = CGMRESSolver().solve(wg, d)
    assert res.status is Status.SOLVED and res.stats.newton
    ref = np.linalg.solve(wg.M, wg.rhs(d))
    np.testing.assert_allclose(res.U, ref, rtol=0,
                               atol=CGMRES_UNBOUNDED_RTOL * max(1.0, np.max(np.abs(ref))))
    # and keeps tracking with the default k_max = 10 on moving data
    solver = CGMRESSolver()
    solver.solve(wg, d)
    for k in range(1, 4):
        dk = _data(setup, x, X0 + 0.4 * k)
        r = solver.solve(wg, dk)
        assert r.stats.gmres_iterations <= 10
        Uk = np.linalg.solve(wg.M, wg.rhs(dk))
        assert np.max(np.abs(r.U - Uk)) <= 1e-3 * max(1.0, np.max(np.abs(Uk)))


def _dense_barrier_newton(wg: WeightedGame, b: np.ndarray, mu: float) -> np.ndarray:
    """Independent oracle: damped Newton with the analytic Hessian on the barrier problem."""
    tm = wg.game.theta_max
    U = np.zeros_like(b)
    for _ in range(200):
        den = tm * tm - U * U
        F = wg.M @ U - b + 2 * mu * U / den
        if np.linalg.norm(F) <= 1e-13 * max(1.0, np.linalg.norm(b)):
            break
        H = wg.M + np.diag(2 * mu * (tm * tm + U * U) / den**2)
        dU = np.linalg.solve(H, -F)
        # largest step keeping 1 % of the distance to the bounds
        with np.errstate(divide="ignore"):
            lim = np.where(dU > 0, (tm - U) / dU, np.where(dU < 0, (-tm - U) / dU, np.inf))
        U = U + min(1.0, 0.99 * float(lim.min())) * dU
    return U


@settings(deadline=None)
@given(x=states(), X0=st.floats(0.0, 160.0), w_H=weights(convention=True),
       w_A=weights(convention=True), mode=modes())
def test_newton_init_solves_the_barrier_problem(x, X0, w_H, w_A, mode):
    setup = _setup(mode, bounded=True)
    wg = setup.weighted(w_H, w_A)
    d = _data(setup, x, X0)
    st_ = CGMRESSettings()
    res = CGMRESSolver(st_).solve(wg, d)
    tm = setup.mpc.theta_max
    assert np.max(np.abs(res.U)) < tm  # strictly inside: the barrier is finite
    oracle = _dense_barrier_newton(wg, wg.rhs(d), st_.barrier)
    np.testing.assert_allclose(res.U, oracle, rtol=0, atol=CGMRES_BARRIER_ATOL)
    # the barrier's price: Nash gap ~ 2 q_i mu per component held at a bound
    ex = ExactSolver().solve(wg, d).U
    n_active = int(np.sum(np.abs(ex) >= tm * (1 - 1e-12)))
    cert = wg.certificate(res.U, d)
    assert cert.nash_gap <= 4 * st_.barrier * max(1, n_active) + 1e-6 * max(1.0, *cert.costs)


def test_literal_forward_difference_agrees_with_split_jvp():
    setup = _setup("neutral", bounded=True)
    wg = setup.weighted(setup.human(0.2), setup.automation(0.8))
    a = CGMRESSolver(CGMRESSettings(jvp="split"))
    b = CGMRESSolver(CGMRESSettings(jvp="fd"))
    for k in range(6):
        d = _data(setup, np.zeros(8), 60.0 + 0.4 * k)
        ua, ub = a.solve(wg, d).U, b.solve(wg, d).U
        np.testing.assert_allclose(ua, ub, rtol=0, atol=CGMRES_JVP_ATOL)


def test_solve_rhs_equals_solve():
    setup = _setup("assistive", bounded=True)
    wg = setup.weighted(setup.human(0.2), setup.automation(0.8))
    a, b = CGMRESSolver(), CGMRESSolver()
    for k in range(3):
        d = _data(setup, np.zeros(8), 70.0 + k)
        np.testing.assert_array_equal(a.solve(wg, d).U, b.solve_rhs(wg, wg.rhs(d)).U)


def test_stats_report_both_residuals_every_update():
    setup = _setup("neutral", bounded=True)
    wg = setup.weighted(setup.human(0.2), setup.automation(0.8))
    solver = CGMRESSolver()
    for k in range(3):
        d = _data(setup, np.zeros(8), 80.0 + 0.4 * k)
        r = solver.solve(wg, d)
        assert isinstance(r.stats, CGMRESStats)
        assert r.stats.update == k
        assert r.stats.newton == (k == 0)
        Fbar = solver.residual(wg, r.U, d)
        assert r.residual_norm == pytest.approx(np.linalg.norm(Fbar), rel=1e-9, abs=1e-12)
        assert r.stats.residual_barrier == r.residual_norm
        assert r.stats.residual_plain == pytest.approx(
            np.linalg.norm(wg.residual(r.U, d)), rel=1e-9, abs=1e-12)


# ----------------------------------------------------------------- guards
def _case():
    setup = _setup("neutral", bounded=True)
    wg = setup.weighted(setup.human(0.2), setup.automation(0.8))
    return setup, wg, _data(setup, np.zeros(8), 60.0)


def test_nan_state_raises_naming_the_update():
    setup, wg, d = _case()
    solver = CGMRESSolver()
    solver.solve(wg, d)
    bad = _data(setup, np.array([np.nan, 0, 0, 0, 0, 0, 0, 0]), 60.4)
    with pytest.raises(SolverError, match="at update 1") as exc:
        solver.solve(wg, bad)
    assert exc.value.status is Status.NONFINITE and exc.value.update == 1
    assert "cgmres" in str(exc.value)
    # also on the very first (Newton) update
    with pytest.raises(SolverError, match="at update 0"):
        CGMRESSolver().solve(wg, bad)


def test_residual_bound_guard_and_reset_zeroes_the_counter():
    _, wg, d = _case()
    solver = CGMRESSolver(CGMRESSettings(residual_bound=1e-30))
    with pytest.raises(SolverError) as exc:
        solver.solve(wg, d)
    assert exc.value.status is Status.RESIDUAL_GROWTH and exc.value.update == 0
    assert "residual_bound" in str(exc.value)
    with pytest.raises(SolverError, match="at update 1"):
        solver.solve(wg, d)
    solver.reset()
    with pytest.raises(SolverError, match="at update 0"):
        solver.solve(wg, d)


def test_residual_growth_in_continuation_is_caught():
    """A sudden jump of the data after a good update: |F| grows past the bound at update 1."""
    setup, wg, d = _case()
    solver = CGMRESSolver(CGMRESSettings(residual_bound=1e-3, k_max=1))
    solver.solve(wg, d)
    jump = _data(setup, np.array([0.5, 0, 0.5, 0, 1.0, 0.3, 0.1, 3.0]), 90.0)
    with pytest.raises(SolverError, match="at update 1") as exc:
        solver.solve(wg, jump)
    assert exc.value.status is Status.RESIDUAL_GROWTH


def test_fallback_returns_the_exact_solution():
    setup, wg, d = _case()
    solver = CGMRESSolver(CGMRESSettings(residual_bound=1e-30, fallback=True))
    res = solver.solve(wg, d)
    assert res.status is Status.FALLBACK
    assert "residual" in res.stats.fallback_reason and "update 0" in res.stats.fallback_reason
    np.testing.assert_array_equal(res.U, ExactSolver().solve(wg, d).U)
    # a NaN update falls back too, and the exact solver reports the failure
    bad = _data(setup, np.full(8, np.nan), 60.4)
    r2 = solver.solve(wg, bad)
    assert r2.status is Status.NONFINITE and "update 1" in r2.stats.fallback_reason


def test_fallback_then_reinitialises():
    setup, wg, d = _case()
    solver = CGMRESSolver(CGMRESSettings(fallback=True))
    solver.solve(wg, d)
    bad = _data(setup, np.full(8, np.nan), 60.4)
    assert solver.solve(wg, bad).status is Status.NONFINITE
    good = solver.solve(wg, _data(setup, np.zeros(8), 60.8))
    assert good.status is Status.SOLVED and good.stats.newton


# ------------------------------------------------------------- closed loop
def _reference_cases():
    cases = json.loads(CASES.read_text())["cases"]
    out = []
    for c in cases:
        a = c["args"]
        out.append((a[a.index("--mode") + 1], float(a[a.index("--w-hr") + 1]),
                    float(a[a.index("--w-ar") + 1])))
    return out


@pytest.mark.skipif(not CASES.exists(), reason=f"{CASES} not found")
@pytest.mark.parametrize(("mode", "w_hr", "w_ar"),
                         _reference_cases() if CASES.exists() else [])
def test_closed_loop_reference_cases_within_acceptance(cfg, mode, w_hr, w_ar):
    setup = Setup.build(cfg, mode)
    ref = run(setup, w_hr, w_ar, ExactSolver(), certify=False).metrics
    res = run(setup, w_hr, w_ar, CGMRESSolver(CGMRESSettings.from_config(cfg)),
              certify=False).metrics
    assert abs(res["y_at_obstacle"] - ref["y_at_obstacle"]) <= CGMRES_Y_ATOL
    assert res["mean_J_H"] == pytest.approx(ref["mean_J_H"], rel=CGMRES_COST_RTOL)
    assert res["mean_J_A"] == pytest.approx(ref["mean_J_A"], rel=CGMRES_COST_RTOL)
    assert res["collision"] == ref["collision"]
