"""Tests of the engine's estimation seams (:mod:`hsc_verify.sim.observer`, two games per update).

Oracles:
- the single-game loop of game.md written out here from the game's own
  objects (b = coef A sigma'G - G'Phi x, the solver's ``solve_rhs``, the ZOH
  block product): with no observer the engine must be that loop bit for bit,
  for several cases and every solver;
- an observer that reports the true state exactly: the two-game path must then
  collapse to the single-game run bit for bit (same solves, same plant);
- the equilibria of each agent's own game recomputed here with the exact box
  QP (estimation.md: each applied move is the first move of its own agent's
  equilibrium), and their certificates.
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest

from hsc_verify.api import simulate as api_simulate
from hsc_verify.config import load_config
from hsc_verify.plant.linear import NX
from hsc_verify.sim import (
    PRIOR_W_HR,
    Decision,
    ObserverTrace,
    RunResult,
    Setup,
    SteppedRun,
    run,
)
from hsc_verify.sim.observer import DecisionContext
from hsc_verify.solvers import make_solver, paper_accept
from tests.tolerances import NASH_GAP_RTOL

#: Cases of the bit-for-bit checks: (mode, w_HR, w_AR).
CASES = [("neutral", 0.2, 0.8), ("assistive", 1.0, 0.0), ("active_safety", 0.7, 0.4)]
#: (case, solver, extra settings): every case with the exact solver, and each
#: iterative solver on one case over the first 3 s (they are ~20x slower).
COMBOS = [(c, "exact", ()) for c in CASES] + [
    (CASES[0], "ibr", ("scenario.duration=3.0",)),
    (CASES[1], "cgmres", ("scenario.duration=3.0",)),
    (CASES[2], "clarabel", ("scenario.duration=3.0",)),
]
COMBO_IDS = [f"{m}-{h}-{a}-{sol}" for (m, h, a), sol, _ in COMBOS]
FIELDS = ("x", "X", "tau_T", "intents", "U", "J", "kkt", "gap", "w_AR", "residual")


@cache
def setup(mode: str, *sets: str) -> Setup:
    return Setup.build(load_config(sets=list(sets)), mode)


def game_md_loop(s: Setup, w_hr: float, w_ar: float, solver_name: str) -> np.ndarray:
    """The closed loop of game.md, one update at a time: the states (N, NX)."""
    cfg = s.cfg
    solver = make_solver(solver_name, cfg)
    solver.reset()
    wg = s.game.weighted(s.human(w_hr), s.automation(w_ar))
    stepper = s.make_stepper("linear")
    P, Q = stepper.block_matrices()
    spu, nc = s.mpc.steps_per_update, s.mpc.n_control
    M = s.n_steps // spu
    sr = SteppedRun(s)  # only for its path terms, known in advance on the linear plant
    SG = sr.paths.SG
    x = np.zeros(NX)
    out = np.empty((s.n_steps, NX))
    for j in range(M):
        U = solver.solve_rhs(wg, wg.coef * s.scenario.offset * SG[j] - wg.GtPhi @ x).U
        u = np.empty(2)
        u[0], u[1] = U[0], U[nc]
        bx = (P @ x + Q @ u).reshape(spu, NX)
        out[j * spu:(j + 1) * spu] = bx
        x = bx[-1]
    return out


@pytest.mark.parametrize(("case", "solver", "sets"), COMBOS, ids=COMBO_IDS)
def test_no_observer_is_the_loop_of_game_md_bit_for_bit(case: tuple, solver: str,
                                                        sets: tuple) -> None:
    mode, w_hr, w_ar = case
    s = setup(mode, *sets)
    r = run(s, w_hr, w_ar, make_solver(solver, s.cfg), accept=paper_accept(solver),
            certify=False)
    np.testing.assert_array_equal(r.x, game_md_loop(s, w_hr, w_ar, solver))
    assert r.x_hat is None and r.U_automation is None and r.w_HR_belief is None
    assert r.games_gap is None and r.decisions == []


class ExactObserver:
    """An observer that knows the true state exactly (x-hat = x after every block)."""

    def __init__(self, K_T: float) -> None:
        self.K_T = K_T

    def reset(self, x0: np.ndarray, n_steps: int) -> None:
        self.z = np.array(x0, float)
        self.n = n_steps
        self.k = 0
        self.xs = np.full((n_steps, NX), np.nan)

    @property
    def x_hat(self) -> np.ndarray:
        return self.z.copy()

    def observe(self, xs: np.ndarray, u: np.ndarray) -> None:
        self.xs[self.k:self.k + len(xs)] = xs
        self.k += len(xs)
        self.z = xs[-1].copy()

    def trace(self) -> ObserverTrace:
        z = np.zeros(self.n)
        return ObserverTrace(self.xs, z, z, z, self.K_T * (self.xs[:, 0] - self.xs[:, 2]))


@pytest.mark.parametrize(("case", "solver", "sets"), COMBOS, ids=COMBO_IDS)
def test_exact_observer_collapses_to_the_single_game_run(case: tuple, solver: str,
                                                         sets: tuple) -> None:
    """x-hat = x and complete information: one solve per update, the same run bit for bit."""
    mode, w_hr, w_ar = case
    s = setup(mode, *sets)
    acc = paper_accept(solver)
    a = run(s, w_hr, w_ar, make_solver(solver, s.cfg), accept=acc)
    b = run(s, w_hr, w_ar, make_solver(solver, s.cfg), accept=acc,
            observer=ExactObserver(s.params.K_T), automation_game="true")
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
    np.testing.assert_array_equal(b.U_automation, a.U)
    np.testing.assert_array_equal(b.games_gap[:, 0], b.games_gap[:, 1])


@pytest.mark.parametrize("case", CASES, ids=[f"{m}-{h}-{a}" for m, h, a in CASES])
def test_estimation_disabled_is_bit_identical(case: tuple, cfg) -> None:
    mode, w_hr, w_ar = case
    off = load_config(sets=["estimation.enabled=false", "estimation.automation_game=belief"])
    a = run(setup(mode), w_hr, w_ar, make_solver("exact", cfg))
    b = api_simulate(off, mode, w_hr, w_ar)
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
    assert a.metrics == b.metrics and b.x_hat is None


# --------------------------------------------------------------- two games per update
def _own_equilibria(s: Setup, r: RunResult, j: int, w_bel: float | None) -> tuple:
    """Update j's equilibria of the human's game (at x) and the automation's (at x-hat)."""
    spu = s.mpc.steps_per_update
    k = j * spu
    x = r.x[k - 1] if k else np.zeros(NX)
    xh = r.x_hat[k - 1] if k else np.zeros(NX)
    X = float(r.X[k - 1]) if k else 0.0
    d, dh = s.update_data(x, X), s.update_data(xh, X)
    w_A = s.automation(float(r.w_AR[j]))
    gh = s.game.weighted(s.human(0.2), w_A)
    ga = s.game.weighted(s.human(0.2 if w_bel is None else w_bel), w_A)
    return gh.qp.solve(gh.rhs(d)).x, ga.qp.solve(ga.rhs(dh)).x


@pytest.mark.parametrize("game", ["true", "belief"])
def test_each_move_is_the_first_move_of_its_own_agents_equilibrium(game: str) -> None:
    from hsc_verify.estimate import make_observer

    s = setup("neutral", "estimation.enabled=true", f"estimation.automation_game={game}")
    obs = make_observer(s)
    r = run(s, 0.2, 0.8, make_solver("exact", s.cfg), observer=obs)
    nc, spu = s.mpc.n_control, s.mpc.steps_per_update
    assert not np.array_equal(r.U, r.U_automation)  # two different equilibria
    held = r.intents[::spu]
    np.testing.assert_array_equal(held[:, 0], r.U[:, 0])
    np.testing.assert_array_equal(held[:, 1], r.U_automation[:, nc])
    for j in (0, 7, 120, 300):
        w_bel = PRIOR_W_HR if game == "belief" else None
        Uh, Ua = _own_equilibria(s, r, j, w_bel)
        np.testing.assert_allclose(r.U[j], Uh, atol=1e-10)
        np.testing.assert_allclose(r.U_automation[j], Ua, atol=1e-10)
    # each equilibrium certified in its own game; gap is the larger of the two
    scale = np.maximum(1.0, np.abs(r.J).max(axis=1))
    assert np.all(r.games_gap <= NASH_GAP_RTOL * scale[:, None])
    np.testing.assert_array_equal(r.gap, r.games_gap.max(axis=1))
    np.testing.assert_array_equal(r.kkt, r.games_kkt.max(axis=1))
    assert r.metrics["max_nash_gap"] <= NASH_GAP_RTOL * max(1.0, float(np.abs(r.J).max()))
    if game == "belief":
        np.testing.assert_array_equal(r.w_HR_belief, PRIOR_W_HR)
    else:
        assert r.w_HR_belief is None


class Believer:
    """Sets w_AR = 0.3 and the belief to 0.35 at the first decision, then keeps them."""

    def __init__(self) -> None:
        self.infos: list[DecisionContext] = []

    def decide(self, k: int, info: DecisionContext) -> Decision:
        self.infos.append(info)
        return Decision(0.3, w_HR_belief=0.35 if k == 200 else None, estimate=("k", k))


def test_the_belief_comes_from_the_policys_decision() -> None:
    s = setup("assistive")
    pol = Believer()
    r = run(s, 0.2, 0.8, make_solver("exact", s.cfg), policy=pol, automation_game="belief")
    np.testing.assert_array_equal(r.w_HR_belief[:20], PRIOR_W_HR)
    np.testing.assert_array_equal(r.w_HR_belief[20:], 0.35)
    assert [k for k, _ in r.decisions] == list(range(200, 4500, 200))
    assert r.decisions[0][1].estimate == ("k", 200)
    assert pol.infos[0].w_HR_belief == PRIOR_W_HR and pol.infos[1].w_HR_belief == 0.35
    # the human's game keeps the true weights: its equilibrium at update 30
    Uh, Ua = _own_equilibria(s, _with_x_hat(r), 30, 0.35)
    np.testing.assert_allclose(r.U[30], Uh, atol=1e-10)
    np.testing.assert_allclose(r.U_automation[30], Ua, atol=1e-10)
    assert np.all(r.gap <= NASH_GAP_RTOL * np.maximum(1.0, np.abs(r.J).max(axis=1)))


def _with_x_hat(r: RunResult) -> RunResult:
    """Without an observer the automation's state is the true one."""
    r.x_hat = r.x
    return r


def test_windows_carry_what_the_automation_knows() -> None:
    from hsc_verify.estimate import make_observer

    s = setup("neutral", "estimation.enabled=true")
    obs = make_observer(s)
    sr = SteppedRun(s, observer=obs)
    sr.reset(0.2, 0.8)
    w0 = sr.advance(200)
    w1 = sr.advance(200)
    tr = obs.trace()
    np.testing.assert_array_equal(w0.x_start, np.zeros(NX))
    assert w0.tau_start == 0.0
    np.testing.assert_array_equal(w1.x_start, tr.x_hat[199])
    assert w1.tau_start == tr.tau_meas[199]
    np.testing.assert_array_equal(w1.tau_meas, tr.tau_meas[200:400])
    assert not np.array_equal(w1.tau_meas, w1.tau_T)  # the sensor's noise
    np.testing.assert_array_equal(w1.SG, sr.paths.SG[20:40])
    np.testing.assert_array_equal(w1.moves, sr.rec.intents[20:40])
    ctx = sr.decision_context(w1)
    np.testing.assert_array_equal(ctx.x, tr.x_hat[399])
    assert ctx.tau_T is w1.tau_meas


def test_nonlinear_plant_with_an_observer_runs() -> None:
    from hsc_verify.estimate import make_observer

    s = setup("active_safety", "estimation.enabled=true", "scenario.duration=1.0")
    r = run(s, 0.2, 0.8, make_solver("exact", s.cfg), plant="nonlinear",
            observer=make_observer(s))
    assert np.isfinite(r.x_hat).all() and np.isfinite(r.nees).all()
    assert np.abs(r.x_hat[:, 7] - r.x[:, 7]).max() < 0.05  # y within the camera's noise


def test_automation_game_is_validated() -> None:
    with pytest.raises(ValueError, match="automation_game"):
        SteppedRun(setup("neutral"), automation_game="maybe")
