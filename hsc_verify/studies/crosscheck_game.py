"""The cross-check's game numerics (game.md): exact vs Clarabel vs DAQP vs stacked solve,
the DAQP closed loops, IBR's distance to the equilibrium, C/GMRES against the exact runs,
the ``paper_literal`` horizon and the nonlinear plant (their checks, tables and figures:
:mod:`hsc_verify.reports.crosscheck.game`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import Config, load_config
from ..game.potential import UpdateData, WeightedGame
from ..numerics.daqp_ import solve_box_qp as solve_box_qp_daqp
from ..numerics.daqp_ import solved as daqp_solved
from ..params import MODES
from ..sim import RunResult, Setup, run_update_data
from ..sim import run as closed_run
from ..solvers import ACCEPT_ITERATION_LIMIT, SolverError, make_solver
from ..solvers.clarabel_qp import solve_box_qp_clarabel
from ..solvers.exact import ExactSolver

__all__ = ["REFERENCE_POINTS", "CgmresCase", "DaqpLoops", "IBRCase", "QPComparison",
           "cgmres_cases", "compare_qp_solvers", "daqp_loops", "ibr_cases", "ibr_closed_loops",
           "nonlinear_runs", "paper_literal_runs", "reference_runs", "rel", "sample_updates"]

#: The paper's Figs 5-7 points and the Fig. 10 conflict, in every mode.
REFERENCE_POINTS: tuple[tuple[float, float], ...] = ((1.0, 0.0), (1.0, 0.5), (1.0, 1.0),
                                                     (0.2, 0.8))

Runs = dict[tuple[str, float, float], RunResult]


def sample_updates(setup: Setup, r: RunResult, every: int = 10) -> list[UpdateData]:
    """Update data (state, paths) at every ``every``-th update of a run."""
    return run_update_data(setup, r, every)


def rel(a: np.ndarray, b: np.ndarray) -> float:
    """max |a - b| / max |b| (the denominator at least 1e-12)."""
    return float(np.max(np.abs(a - b)) / max(1e-12, np.max(np.abs(b))))


def reference_runs(cfg: Config) -> tuple[dict[str, Setup], Runs]:
    """Each mode's setup and its exact closed-loop run at every :data:`REFERENCE_POINTS`."""
    setups = {m: Setup.build(cfg, m) for m in MODES}
    runs: Runs = {}
    for mode in MODES:
        for whr, war in REFERENCE_POINTS:
            runs[(mode, whr, war)] = closed_run(setups[mode], whr, war, ExactSolver())
    return setups, runs


@dataclass(frozen=True)
class QPComparison:
    """The same weighted-potential QPs by the active set, Clarabel, DAQP and (unbounded)
    the stacked linear solve, over ``n`` sampled updates.

    ``agreement`` per candidate (``clarabel``, ``clarabel_polished``, ``daqp``): max
    |ΔU| vs the active set (rad), its relative value, the max KKT natural residual
    (rad) and the max Nash gap / max(1, |J|). ``raw``, ``polished``: max relative
    |ΔU| of raw and polished Clarabel; ``clarabel_residual``: raw Clarabel's worst
    natural residual (rad); ``unbounded``: active set and Clarabel vs the stacked
    solve; ``daqp_unbounded``: DAQP vs the active set and the stacked solve.
    """

    n: int
    n_unpolished: int
    raw: float
    polished: float
    clarabel_residual: float
    unbounded: float
    daqp_unbounded: float
    n_daqp_failed: int
    daqp_statuses: tuple[str, ...]
    agreement: dict[str, np.ndarray]


def _agreement(wg: WeightedGame, d: UpdateData, xa: np.ndarray, x: np.ndarray) -> np.ndarray:
    """[max |x - xa|, relative, KKT natural residual, Nash gap / max(1, |J|)] of x."""
    if not np.all(np.isfinite(x)):
        return np.full(4, np.inf)
    cert = wg.certificate(x, d)
    return np.array([float(np.max(np.abs(x - xa))), rel(x, xa), cert.kkt_residual,
                     cert.nash_gap / max(1.0, *map(abs, cert.costs))])


def compare_qp_solvers(cfg: Config, setups: dict[str, Setup], runs: Runs, fast: bool
                       ) -> QPComparison:
    """Every 10th update (45th when ``fast``) of the reference runs by every QP solver."""
    worst_b, worst_p, worst_u, worst_res = 0.0, 0.0, 0.0, 0.0
    n = n_unpolished = 0
    agg = {k: np.zeros(4) for k in ("clarabel", "clarabel_polished", "daqp")}
    worst_du, n_daqp_failed, daqp_flags = 0.0, 0, set()
    ucfg = cfg.with_values({"mpc.theta_max": "none"})
    for (mode, whr, war), r in runs.items():
        st = setups[mode]
        wg = st.weighted(st.human(whr), st.automation(war))
        su = Setup.build(ucfg, mode)
        wgu = su.weighted(su.human(whr), su.automation(war))
        tm = wg.game.theta_max
        for d in sample_updates(st, r, 10 if not fast else 45):
            b = wg.rhs(d)
            xa = wg.qp.solve(b).x
            xc, _, _ = solve_box_qp_clarabel(wg.M, b, tm)
            worst_b = max(worst_b, rel(xa, xc))
            worst_res = max(worst_res, wg.qp.natural_residual(xc, b))
            # polish: Clarabel's own active set, re-solved exactly and KKT-verified
            Wc = (np.sign(xc) * (np.abs(xc) >= tm * (1 - 1e-6))).astype(np.int8)
            xp = wg.qp.try_working_set(b, Wc)
            if xp is None:
                n_unpolished += 1
                xp = xc
            worst_p = max(worst_p, rel(xa, xp))
            rd = solve_box_qp_daqp(wg.M, b, tm)
            daqp_flags.add(rd.status)
            n_daqp_failed += not daqp_solved(rd.status)
            for key, x in (("clarabel", xc), ("clarabel_polished", xp), ("daqp", rd.x)):
                agg[key] = np.maximum(agg[key], _agreement(wg, d, xa, x))
            bu = wgu.rhs(d)
            xau = wgu.qp.solve(bu).x
            xcu, _, _ = solve_box_qp_clarabel(wgu.M, bu, None)
            rdu = solve_box_qp_daqp(wgu.M, bu, None)
            n_daqp_failed += not daqp_solved(rdu.status)
            xs = np.linalg.solve(wgu.M, bu)
            worst_u = max(worst_u, rel(xau, xs), rel(xcu, xs))
            worst_du = max(worst_du, rel(xau, rdu.x), rel(rdu.x, xs))
            n += 1
    return QPComparison(n, n_unpolished, worst_b, worst_p, worst_res, worst_u, worst_du,
                        n_daqp_failed, tuple(sorted(daqp_flags)), agg)


@dataclass(frozen=True)
class DaqpLoops:
    """The reference closed loops again with ``make_solver("daqp")``: max relative |ΔU|
    over every update and max |Δy at obstacle| (m) against the exact runs; ``error``:
    the solver's refusal (the numbers then inf / 0)."""

    worst: float
    worst_y: float
    n_runs: int
    n_updates: int
    error: str | None = None


def daqp_loops(cfg: Config, setups: dict[str, Setup], runs: Runs, fast: bool) -> DaqpLoops:
    """:class:`DaqpLoops` of every reference point (``fast``: the conflict point of each
    mode, where the bounds are active)."""
    worst, worst_y, n_upd = 0.0, 0.0, 0
    pts = list(runs.items()) if not fast else list(runs.items())[3::4]
    try:
        for (mode, whr, war), r in pts:
            rd = closed_run(setups[mode], whr, war, make_solver("daqp", cfg), certify=False)
            worst = max(worst, rel(rd.U, r.U))
            worst_y = max(worst_y, abs(rd.metrics["y_at_obstacle"]
                                       - r.metrics["y_at_obstacle"]))
            n_upd += len(rd.U)
    except SolverError as exc:
        return DaqpLoops(float("inf"), 0.0, len(pts), n_upd, str(exc))
    return DaqpLoops(worst, worst_y, len(pts), n_upd)


@dataclass(frozen=True)
class IBRCase:
    """IBR from U = 0 at sampled updates of one reference run: the distances to U*
    after 5 sweeps (rad), the sweeps to 1e-8 (extrapolated) and the contraction
    factors; ``shown``: (update, distance per sweep) of the figure's update."""

    mode: str
    w_hr: float
    w_ar: float
    d5: list[float]
    sweeps: list[float]
    contraction: list[float]
    shown: tuple[int, np.ndarray] | None


def ibr_cases(setups: dict[str, Setup], runs: Runs, fast: bool) -> list[IBRCase]:
    """:class:`IBRCase` of every reference run, at updates 50, 150, 250 (``fast``: 150)."""
    from ..solvers.ibr import ibr_study

    n_iter = 60 if not fast else 20
    picks = (50, 150, 250) if not fast else (150,)
    out = []
    for (mode, whr, war), r in runs.items():
        st = setups[mode]
        wg = st.weighted(st.human(whr), st.automation(war))
        d5, nconv, rho, shown = [], [], [], None
        ups = sample_updates(st, r, 1)
        for j in picks:
            d = ups[j]
            Ustar = wg.qp.solve(wg.rhs(d)).x
            study = ibr_study(wg, d, Ustar, n_iter)
            dist = np.asarray(study.distances)
            d5.append(float(dist[4]))
            nconv.append(float(study.sweeps_to_tol_estimate))
            rho.append(float(study.contraction))
            if j == 150 and whr == 0.2:
                shown = (j, dist)
        out.append(IBRCase(mode, whr, war, d5, nconv, rho, shown))
    return out


@dataclass(frozen=True)
class CgmresCase:
    """C/GMRES in closed loop at one reference point against the exact run: its run,
    its distance to the exact equilibrium at its own states per update (rad), |Δy at
    the obstacle| (m) and the relative differences of the mean costs."""

    mode: str
    w_hr: float
    w_ar: float
    run: RunResult
    du: np.ndarray
    dy: float
    dJH: float
    dJA: float


def cgmres_cases(cfg: Config, setups: dict[str, Setup], runs: Runs) -> list[CgmresCase]:
    """:class:`CgmresCase` of every reference point."""
    out = []
    for (mode, whr, war), r_ex in runs.items():
        st = setups[mode]
        r_cg = closed_run(st, whr, war, make_solver("cgmres", cfg))
        wg = st.weighted(st.human(whr), st.automation(war))
        # distance to the exact equilibrium at C/GMRES's own states
        du = []
        for j, d in enumerate(sample_updates(st, r_cg, 1)):
            du.append(float(np.max(np.abs(r_cg.U[j] - wg.qp.solve(wg.rhs(d)).x))))
        me, mc = r_ex.metrics, r_cg.metrics
        out.append(CgmresCase(mode, whr, war, r_cg, np.asarray(du),
                              abs(mc["y_at_obstacle"] - me["y_at_obstacle"]),
                              abs(mc["mean_J_H"] / me["mean_J_H"] - 1),
                              abs(mc["mean_J_A"] / me["mean_J_A"] - 1)))
    return out


def nonlinear_runs(setups: dict[str, Setup], runs: Runs, fast: bool
                   ) -> list[tuple[tuple[str, float, float], RunResult, RunResult]]:
    """(point, linear run, nonlinear-plant run) of the reference points (``fast``: the
    first three), the same exact controllers on both plants."""
    pts = list(runs.items()) if not fast else list(runs.items())[:3]
    return [(key, r, closed_run(setups[key[0]], key[1], key[2], ExactSolver(),
                                plant="nonlinear")) for key, r in pts]


def ibr_closed_loops(cfg: Config, setups: dict[str, Setup]) -> dict[str, RunResult]:
    """Each mode's conflict case (0.2, 0.8) in closed loop with the paper's 5 IBR sweeps."""
    return {mode: closed_run(setups[mode], 0.2, 0.8, make_solver("ibr", cfg),
                             accept=ACCEPT_ITERATION_LIMIT) for mode in MODES}


def paper_literal_runs(cfg: Config) -> tuple[Setup, list[RunResult], Setup, RunResult]:
    """The neutral agreement runs w_HR = w_AR = 1 and 0 with the paper's literal horizon
    (preset ``paper_literal``, ``cfg``'s other keys), and the default horizon's at 1."""
    lit = load_config("paper_literal", overrides={
        k: v for k, v in cfg.values.items() if not k.startswith("mpc.")})
    st = Setup.build(lit, "neutral")
    rs = [closed_run(st, whr, whr, ExactSolver()) for whr in (1.0, 0.0)]
    dflt = Setup.build(cfg, "neutral")
    return st, rs, dflt, closed_run(dflt, 1.0, 1.0, ExactSolver())
