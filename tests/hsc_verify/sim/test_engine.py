"""Tests of :mod:`hsc_verify.sim.engine`: whole runs of the obstacle scenario.

Oracles: the reference cases computed by an independent implementation
(../shared/reference/cases.json, within their stated tolerances); the
definitions of the metrics in game.md recomputed here from the time histories;
the y -> -y mirror symmetry of scenario and plant (conventions.md, property 2);
statements of game.md checked as numbers (agreement clears the obstacle, the
paper's literal horizon collides, unbounded intents escalate to ~16 rad and
~48 N m); injected solver results for the failure paths and the statuses a
run accepts.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hsc_verify.config import load_config
from hsc_verify.plant.linear import IY, NX
from hsc_verify.sim import RunResult, Setup, SteppedRun, run, simulate
from hsc_verify.sim.observer import DecisionContext
from hsc_verify.solvers import (
    ACCEPT_DEFAULT,
    ACCEPT_ITERATION_LIMIT,
    AbstractQPSolver,
    ExactSolver,
    IBRSolver,
    make_solver,
    paper_accept,
)
from hsc_verify.solvers.status import NashResult, SolverError, SolverStats, Status
from hsc_verify.testing import conventions, modes
from tests import reference
from tests.tolerances import (
    CLOSED_LOOP_SOLVER_RTOL,
    KKT_ATOL,
    MIRROR_RTOL,
    NASH_GAP_RTOL,
)

CASES = reference.cases()
needs_reference = pytest.mark.skipif(not CASES, reason=reference.SKIP_REASON)


@cache
def setup(mode: str, *sets: str) -> Setup:
    return Setup.build(load_config(sets=list(sets)), mode)


@cache
def reference_run(mode: str, w_hr: float, w_ar: float) -> RunResult:
    return run(setup(mode), w_hr, w_ar, ExactSolver())


# ------------------------------------------------------------------- reference cases
@needs_reference
@pytest.mark.parametrize("case", CASES, ids=[reference.case_id(c) for c in CASES])
def test_reference_case(case: dict) -> None:
    r = reference_run(*reference.parse_args(case))
    bad = reference.mismatches(r.metrics, case["expected"], reference.tolerance())
    assert not bad, "; ".join(bad)


@needs_reference
def test_reference_cases_cover_figs_5_to_7_and_fig_10() -> None:
    """reference/README.md: w_HR = 1 with w_AR = 0, 0.5, 1 and (0.2, 0.8), all modes."""
    got = {reference.parse_args(c) for c in CASES}
    for mode in ("assistive", "neutral", "active_safety"):
        for w_ar in (0.0, 0.5, 1.0):
            assert (mode, 1.0, w_ar) in got
        assert (mode, 0.2, 0.8) in got


@needs_reference
@pytest.mark.parametrize("case", CASES, ids=[reference.case_id(c) for c in CASES])
def test_every_update_is_a_nash_equilibrium(case: dict) -> None:
    """conventions.md property 3: gap <= 1e-6 max(1, |J|) at every update."""
    r = reference_run(*reference.parse_args(case))
    scale = np.maximum(1.0, np.max(np.abs(r.J), axis=1))
    assert np.all(r.gap <= NASH_GAP_RTOL * scale)
    assert np.all(r.gap >= 0.0)
    m = r.metrics
    assert m["max_nash_gap"] <= NASH_GAP_RTOL * max(1.0, float(np.max(np.abs(r.J))))
    assert m["max_nash_gap"] == float(np.max(r.gap))
    assert m["max_kkt_residual"] <= KKT_ATOL
    assert m["max_kkt_residual"] == float(np.max(r.kkt))


# ---------------------------------------------------------- metrics from definitions
def _metrics_from_definitions(s: Setup, r: RunResult) -> dict:
    sc = s.scenario
    y, X = r.x[:, IY], r.X
    along = np.abs(X - sc.obstacle_x) <= (sc.obstacle_length + sc.ego_length) / 2
    half_w = (sc.obstacle_width + sc.ego_width) / 2
    tau = s.params.K_T * (r.x[:, 0] - r.x[:, 2])
    J_H, J_A = r.J[:, 0].mean(), r.J[:, 1].mean()
    return {
        "y_at_obstacle": y[np.argmin(np.abs(X - sc.obstacle_x))],
        "min_clearance": np.min(np.abs(y[along])) - half_w,
        "collision": bool(np.any(np.abs(y[along]) < half_w)),
        "max_abs_tau_t": np.max(np.abs(tau)),
        "rms_tau_t": np.sqrt(np.mean(tau**2)),
        "mean_J_H": J_H, "mean_J_A": J_A,
        "mean_J_coop": (J_H + J_A) / 2, "mean_J_comp": (J_H - J_A) / 2,
        "int_abs_tau_t": np.sum(np.abs(tau)) * s.mpc.sim_dt,
    }


@pytest.mark.parametrize(("mode", "w_hr", "w_ar"),
                         [("neutral", 1.0, 0.0), ("assistive", 0.2, 0.8),
                          ("active_safety", 0.7, 0.4)])
def test_metrics_match_their_definitions(mode: str, w_hr: float, w_ar: float) -> None:
    s = setup(mode)
    r = reference_run(mode, w_hr, w_ar)
    ref = _metrics_from_definitions(s, r)
    for k, v in ref.items():
        if isinstance(v, bool):
            assert r.metrics[k] is v, k
        else:
            assert r.metrics[k] == pytest.approx(float(v), rel=1e-12, abs=1e-12), k
    # conventions.md property 1
    m = r.metrics
    assert m["mean_J_H"] == pytest.approx(m["mean_J_coop"] + m["mean_J_comp"], rel=1e-12)
    assert m["mean_J_A"] == pytest.approx(m["mean_J_coop"] - m["mean_J_comp"], rel=1e-12)
    np.testing.assert_array_equal(r.tau_T, s.params.K_T * (r.x[:, 0] - r.x[:, 2]))


def test_time_grid_and_held_intents() -> None:
    """game.md: samples after each plant step; 450 updates at k = 0, 10, 20, ...;
    each agent's first move held until the next update."""
    s = setup("neutral")
    r = reference_run("neutral", 1.0, 0.0)
    N, M, nc = 4500, 450, 20
    assert r.t.shape == (N,) and r.x.shape == (N, NX) and r.J.shape == (M, 2)
    np.testing.assert_allclose(r.t, np.arange(1, N + 1) * 0.002, rtol=1e-15)
    np.testing.assert_allclose(r.t_update, np.arange(M) * 0.02, rtol=1e-15)
    np.testing.assert_allclose(r.X, 20.0 * r.t, rtol=1e-12)
    held = r.intents.reshape(M, 10, 2)
    assert np.all(held == held[:, :1, :])
    np.testing.assert_array_equal(held[:, 0, 0], r.U[:, 0])
    np.testing.assert_array_equal(held[:, 0, 1], r.U[:, nc])
    assert np.all(np.abs(r.U) <= s.mpc.theta_max)
    np.testing.assert_array_equal(r.w_AR, 0.0)
    np.testing.assert_array_equal(r.y, r.x[:, IY])


def test_certify_false_same_trajectory() -> None:
    a = reference_run("assistive", 0.2, 0.8)
    b = run(setup("assistive"), 0.2, 0.8, ExactSolver(), certify=False)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_allclose(a.J, b.J, rtol=1e-14)
    assert np.all(np.isnan(b.gap)) and np.all(np.isnan(b.kkt))
    assert b.metrics["max_nash_gap"] is None and b.metrics["max_kkt_residual"] is None


def test_clarabel_closed_loop_equals_exact() -> None:
    """The reference solver (fresh Clarabel QP each update) gives the same run."""
    a = reference_run("neutral", 0.2, 0.8)
    b = run(setup("neutral"), 0.2, 0.8, make_solver("clarabel", load_config()))
    scale = max(1.0, float(np.max(np.abs(a.x[:, IY]))))
    assert np.max(np.abs(a.x[:, IY] - b.x[:, IY])) <= CLOSED_LOOP_SOLVER_RTOL * scale
    assert np.max(np.abs(a.U - b.U)) <= 1e-5
    for k in ("mean_J_H", "mean_J_A", "max_abs_tau_t"):
        assert b.metrics[k] == pytest.approx(a.metrics[k], rel=CLOSED_LOOP_SOLVER_RTOL)


def test_unbounded_game_stacked_equals_exact_and_escalates() -> None:
    """game.md: without bounds, opposite intents at equal impedance escalate to
    intents of 16 rad and tau_T of 48 N m."""
    s = setup("neutral", "mpc.theta_max=none")
    a = run(s, 1.0, 0.0, ExactSolver())
    b = run(s, 1.0, 0.0, make_solver("stacked", s.cfg))
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-9 * np.max(np.abs(a.x)))
    assert np.max(np.abs(a.intents)) == pytest.approx(16.0, abs=0.5)
    assert a.metrics["max_abs_tau_t"] == pytest.approx(48.0, abs=1.0)
    assert a.metrics["max_nash_gap"] <= NASH_GAP_RTOL * max(1.0, float(np.max(np.abs(a.J))))


@pytest.mark.parametrize("mode", ["assistive", "neutral", "active_safety"])
def test_agreeing_human_with_paper_weights_clears(mode: str) -> None:
    """game.md: the human with weights [0.2, 0.8] (mean path at 2.1 m) clears the
    obstacle when nobody fights."""
    r = reference_run(mode, 0.2, 0.2)
    assert r.metrics["collision"] is False
    assert r.metrics["min_clearance"] > 0.0
    assert r.metrics["y_at_obstacle"] == pytest.approx(2.1, abs=0.1)


def test_paper_literal_horizon_collides_even_in_agreement() -> None:
    """game.md: with N_p = 100 at 2 ms, even when both agents agree the vehicle is
    less than 0.5 m off the centre line at the obstacle and collides."""
    s = Setup.build(load_config("paper_literal"), "neutral")
    assert s.mpc.steps_per_update == 1
    for w in (0.0, 1.0):
        r = run(s, w, w, ExactSolver(), certify=False)
        assert abs(r.metrics["y_at_obstacle"]) < 0.5
        assert r.metrics["collision"] is True


# ------------------------------------------------------------------- mirror symmetry
def _assert_mirrored(a: RunResult, b: RunResult) -> None:
    ys = max(1.0, float(np.max(np.abs(a.y))))
    assert np.max(np.abs(a.y + b.y)) <= MIRROR_RTOL * ys
    ts = max(1.0, float(np.max(np.abs(a.tau_T))))
    assert np.max(np.abs(a.tau_T + b.tau_T)) <= MIRROR_RTOL * ts
    assert np.max(np.abs(a.x + b.x)) <= MIRROR_RTOL * max(1.0, float(np.max(np.abs(a.x))))
    js = max(1.0, float(np.max(np.abs(a.J))))
    assert np.max(np.abs(a.J - b.J)) <= MIRROR_RTOL * js
    for k in ("mean_J_H", "mean_J_A", "mean_J_coop", "mean_J_comp", "max_abs_tau_t",
              "rms_tau_t", "min_clearance"):
        assert b.metrics[k] == pytest.approx(a.metrics[k], rel=MIRROR_RTOL, abs=MIRROR_RTOL)
    assert b.metrics["collision"] is a.metrics["collision"]
    assert b.metrics["y_at_obstacle"] == pytest.approx(-a.metrics["y_at_obstacle"],
                                                       rel=MIRROR_RTOL, abs=MIRROR_RTOL)


@given(modes(), conventions())
def test_mirror_symmetry_of_a_whole_run(mode: str, w: tuple[float, float]) -> None:
    """conventions.md property 2: (w_HR, w_AR) -> (1 - w_HR, 1 - w_AR) mirrors y, tau_T
    and the whole state and leaves every cost unchanged."""
    w_hr, w_ar = w
    s = setup(mode)
    a = run(s, w_hr, w_ar, ExactSolver(), certify=False)
    b = run(s, 1.0 - w_hr, 1.0 - w_ar, ExactSolver(), certify=False)
    _assert_mirrored(a, b)


@pytest.mark.slow
@given(modes(), conventions(), st.sampled_from(["exact", "clarabel"]))
def test_mirror_symmetry_with_certificates(mode: str, w: tuple[float, float], solver: str
                                          ) -> None:
    s = setup(mode)
    a = run(s, w[0], w[1], make_solver(solver, s.cfg))
    b = run(s, 1.0 - w[0], 1.0 - w[1], make_solver(solver, s.cfg))
    _assert_mirrored(a, b)
    assert a.metrics["max_nash_gap"] <= NASH_GAP_RTOL * max(1.0, float(np.max(np.abs(a.J))))


# ------------------------------------------------------------------ failure paths
@dataclass(frozen=True)
class InjectedStats(SolverStats):
    why: str = "injected"


class FakeSolver(AbstractQPSolver):
    """Returns the exact solution, except at update ``fail_at`` where it returns ``bad``."""

    name = "fake"
    exact = True
    warm_start = True

    def __init__(self, fail_at: int, U_bad: float | None, status: Status) -> None:
        self.fail_at, self.U_bad, self.status = fail_at, U_bad, status
        self.calls = 0
        self.exact = ExactSolver()

    def reset(self) -> None:
        self.calls = 0
        self.exact.reset()

    def solve_rhs(self, wg, b) -> NashResult:
        j = self.calls
        self.calls += 1
        r = self.exact.solve_rhs(wg, b)
        if j != self.fail_at:
            return r
        U = r.U if self.U_bad is None else np.full_like(r.U, self.U_bad)
        return NashResult(U, self.status, 7, 0.0, stats=InjectedStats())


@pytest.mark.parametrize(
    ("fail_at", "U_bad", "status", "want"),
    [
        (0, np.nan, Status.SOLVED, Status.NONFINITE),
        (3, np.nan, Status.SOLVED, Status.NONFINITE),
        (5, np.inf, Status.SOLVED, Status.NONFINITE),
        (17, None, Status.MAX_ITER, Status.MAX_ITER),
        (449, None, Status.QP_FAILED, Status.QP_FAILED),
        (2, None, Status.RESIDUAL_GROWTH, Status.RESIDUAL_GROWTH),
    ],
)
def test_solver_failure_names_the_update(fail_at, U_bad, status, want) -> None:
    s = setup("neutral")
    with pytest.raises(SolverError) as ei:
        run(s, 1.0, 0.0, FakeSolver(fail_at, U_bad, status))
    e = ei.value
    assert e.update == fail_at
    assert e.status is want
    assert e.solver == "fake"
    msg = str(e)
    assert f"at update {fail_at}" in msg and want.value in msg and "why=injected" in msg
    assert "\n" not in msg


def test_fallback_status_is_accepted() -> None:
    s = setup("neutral")
    r = run(s, 1.0, 0.0, FakeSolver(4, None, Status.FALLBACK), certify=False)
    assert r.metrics["collision"] is True


def test_iteration_limit_refused_by_default_and_accepted_when_told() -> None:
    """A MAX_ITER update stops the run (SolverError) unless the caller accepts it."""
    s = setup("neutral")
    assert ACCEPT_DEFAULT == {Status.SOLVED, Status.FALLBACK}
    with pytest.raises(SolverError) as ei:
        run(s, 1.0, 0.0, FakeSolver(17, None, Status.MAX_ITER), certify=False)
    assert ei.value.status is Status.MAX_ITER and ei.value.update == 17
    r = run(s, 1.0, 0.0, FakeSolver(17, None, Status.MAX_ITER), certify=False,
            accept=ACCEPT_ITERATION_LIMIT)
    ref = run(s, 1.0, 0.0, ExactSolver(), certify=False)
    np.testing.assert_array_equal(r.x, ref.x)
    # accepting a status never accepts non-finite moves
    with pytest.raises(SolverError) as ei:
        run(s, 1.0, 0.0, FakeSolver(3, np.nan, Status.MAX_ITER), certify=False,
            accept=ACCEPT_ITERATION_LIMIT)
    assert ei.value.status is Status.NONFINITE and ei.value.update == 3


def test_paper_ibr_needs_the_explicit_acceptance(cfg) -> None:
    """The paper's 5 sweeps end at MAX_ITER: refused by default, run with paper_accept."""
    s = setup("neutral")
    with pytest.raises(SolverError) as ei:
        run(s, 0.2, 0.8, make_solver("ibr", cfg), certify=False)
    assert ei.value.solver == "ibr" and ei.value.status is Status.MAX_ITER
    assert "converged=False" in str(ei.value)
    assert paper_accept("ibr") == ACCEPT_ITERATION_LIMIT
    assert paper_accept("exact") == paper_accept("cgmres") == ACCEPT_DEFAULT
    r = run(s, 0.2, 0.8, IBRSolver.from_config(cfg), certify=False, accept=paper_accept("ibr"))
    assert np.isfinite(r.x).all() and r.U.shape == (450, 2 * s.mpc.n_control)
    sr = SteppedRun(s, make_solver("ibr", cfg), accept=ACCEPT_ITERATION_LIMIT)
    assert sr.accept == ACCEPT_ITERATION_LIMIT
    assert SteppedRun(s).accept == ACCEPT_DEFAULT


def test_engine_refuses_objects_outside_the_solver_contract() -> None:
    class DuckSolver:
        name = "duck"

        def reset(self) -> None:
            pass

        def solve(self, wg, d):  # pragma: no cover - never called
            raise AssertionError

    with pytest.raises(TypeError, match="AbstractNashSolver"):
        run(setup("neutral"), 1.0, 0.0, DuckSolver())


def test_plant_blow_up_is_reported() -> None:
    """A finite but absurd intent overflows the plant state: a SolverError naming the plant."""
    s = setup("neutral")
    with pytest.raises(SolverError) as ei:
        with np.errstate(over="ignore", invalid="ignore"):
            run(s, 1.0, 0.0, FakeSolver(0, 1e308, Status.SOLVED), certify=False)
    assert ei.value.solver == "plant" and ei.value.update == 0


# ------------------------------------------------------------------- policy hook
class ConstantPolicy:
    """Records its calls; switches the automation to w_AR = 0.3 at the first decision."""

    def __init__(self) -> None:
        self.calls: list[tuple[int, int, float]] = []

    def decide(self, k: int, ctx: DecisionContext) -> float:
        self.calls.append((k, len(ctx.tau_T), ctx.w_AR))
        return 0.3


def test_policy_decides_every_hold_steps() -> None:
    """adaptation.md: decisions at plant steps k = 200, 400, ...; the new weight is used
    from the game update at that same step, with the previous window's |tau_T|."""
    s = setup("neutral")
    pol = ConstantPolicy()
    r = run(s, 0.2, 0.8, ExactSolver(), policy=pol)
    ks = [c[0] for c in pol.calls]
    assert ks == list(range(200, 4500, 200))  # N = 9 s / 2 ms = 4500 plant steps
    assert all(c[1] == 200 for c in pol.calls)
    assert pol.calls[0][2] == 0.8 and pol.calls[1][2] == 0.3
    np.testing.assert_array_equal(r.w_AR[:20], 0.8)
    np.testing.assert_array_equal(r.w_AR[20:], 0.3)
    assert r.metrics["final_w_AR"] == 0.3
    # after the switch the run is the fixed run's continuation with w_AR = 0.3
    fixed = run(s, 0.2, 0.8, ExactSolver())
    np.testing.assert_array_equal(r.x[:200], fixed.x[:200])
    assert not np.array_equal(r.x[200:], fixed.x[200:])


def test_simulate_convenience_equals_run(cfg) -> None:
    a = simulate(cfg, "active_safety", 1.0, 0.5)
    b = reference_run("active_safety", 1.0, 0.5)
    np.testing.assert_array_equal(a.x, b.x)
    assert a.metrics == b.metrics
