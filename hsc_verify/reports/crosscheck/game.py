"""Solver cross-checks of the game: exact vs Clarabel vs DAQP vs stacked, IBR, C/GMRES,
the ``paper_literal`` horizon finding, linear vs nonlinear plant in closed loop."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np

from ...config import Config
from ...sim import RunResult, Setup
from ...studies import crosscheck_game as cg
from .._report import Check, Section, Table
from ..plots import save_figure

__all__ = ["run"]

#: Exact vs DAQP, relative to max |U| (issue 13): two active-set answers on
#: the same working set differ by rounding only (measured ~1e-14 here), where
#: Clarabel's interior point stops near 1e-8.
DAQP_RTOL = 1e-10


def _exact_section(cfg: Config, setups: dict[str, Setup], runs: dict[Any, RunResult],
                   fast: bool) -> Section:
    sec = Section("Exact equilibrium: active set vs Clarabel vs DAQP vs stacked solve",
                  "The fast active-set solver, Clarabel (interior point) and DAQP (dual active "
                  "set, a fresh solve per QP) solve the same weighted-potential QP "
                  "independently; without bounds all three are compared with one linear solve "
                  "of the stacked stationarity system. Every candidate is certified with the "
                  "project's certificate (exact best responses for the Nash gap, the natural "
                  "residual for KKT). Samples: every 10th update of the exact closed-loop runs "
                  "of the reference points in all modes. Then the whole closed loops are run "
                  "again with the DAQP solver (`--solver daqp`, warm-started).")
    q = cg.compare_qp_solvers(cfg, setups, runs, fast)
    n, agg = q.n, q.agreement
    sec.checks.append(Check("bounded: active set vs Clarabel's active set re-solved exactly "
                            "(polished), max rel |ΔU|", q.polished, 1e-8, q.polished <= 1e-8,
                            f"{n} updates; {q.n_unpolished} not polishable"))
    sec.checks.append(Check("bounded: active set vs raw Clarabel (tol 1e-12), max rel |ΔU|",
                            q.raw, "reported", True,
                            f"bounded by Clarabel's own accuracy: its worst natural residual "
                            f"is {q.clarabel_residual:.2g} rad (the active set's is ~1e-13)",
                            finding=True))
    dq = agg["daqp"]
    ok_d = q.n_daqp_failed == 0
    sec.checks.append(Check("bounded: active set vs DAQP (dual active set), max rel |ΔU|",
                            float(dq[1]), DAQP_RTOL, bool(ok_d and dq[1] <= DAQP_RTOL),
                            f"{n} updates; max |ΔU| {dq[0]:.2g} rad (raw Clarabel: "
                            f"{agg['clarabel'][0]:.2g} rad, rel {q.raw:.2g}); DAQP status "
                            f"{', '.join(q.daqp_statuses)}"))
    ok_cert = bool(ok_d and dq[2] <= DAQP_RTOL and dq[3] <= 1e-6)
    sec.checks.append(Check("bounded: DAQP's solutions certified, max KKT natural residual",
                            float(dq[2]), DAQP_RTOL, ok_cert,
                            f"max Nash gap {dq[3]:.2g}·max(1, J) (required ≤ 1e-6); raw "
                            f"Clarabel's KKT {agg['clarabel'][2]:.2g} rad, Nash gap "
                            f"{agg['clarabel'][3]:.2g}", "rad"))
    sec.checks.append(Check("unbounded: active set and Clarabel vs stacked solve, max rel |ΔU|",
                            q.unbounded, 1e-8, q.unbounded <= 1e-8, f"{n} updates"))
    sec.checks.append(Check("unbounded: DAQP vs active set and vs stacked solve, max rel |ΔU|",
                            q.daqp_unbounded, DAQP_RTOL,
                            bool(ok_d and q.daqp_unbounded <= DAQP_RTOL),
                            f"{n} updates"))
    sec.tables.append(Table(
        ["candidate (same QPs)", "max ‖ΔU‖∞ vs active set [rad]", "max rel ‖ΔU‖∞",
         "max KKT residual [rad]", "max Nash gap / max(1, J)"],
        [[label, *(f"{v:.2e}" for v in agg[key][:4])] for key, label in (
            ("clarabel", "Clarabel, interior point (tol 1e-12)"),
            ("clarabel_polished", "Clarabel, polished (its active set re-solved)"),
            ("daqp", "DAQP, dual active set (fresh solve)"))]))
    sec.checks.append(_daqp_closed_loop_check(cfg, setups, runs, fast))
    return sec


def _daqp_closed_loop_check(cfg: Config, setups: dict[str, Setup], runs: dict[Any, RunResult],
                            fast: bool) -> Check:
    """The reference closed loops with ``make_solver("daqp")``: every update vs the exact run."""
    d = cg.daqp_loops(cfg, setups, runs, fast)
    name = "closed loop: DAQP solver vs active set, every update, max rel |ΔU|"
    if d.error is not None:
        return Check(name, d.worst, DAQP_RTOL, False, d.error)
    return Check(name, d.worst, DAQP_RTOL, d.worst <= DAQP_RTOL,
                 f"{d.n_runs} runs, {d.n_updates} updates; max |Δy at obstacle| "
                 f"{d.worst_y:.2g} m")


def _certificate_section(runs: dict[Any, RunResult]) -> Section:
    sec = Section("Certificates of the exact closed-loop runs (reference points)",
                  "Every update's candidate is certified by exact best responses of each agent "
                  "(Nash gap) and by the natural residual of the stationarity system. Tolerance "
                  "1e-6·max(1, |J|).")
    table = Table(["mode", "w_HR", "w_AR", "max Nash gap", "max KKT residual", "mean J_H",
                   "mean J_A", "y at obstacle [m]", "collision"])
    for (mode, whr, war), r in runs.items():
        m = r.metrics
        tol = 1e-6 * max(1.0, float(np.max(np.abs(r.J))))
        sec.checks.append(Check(f"Nash gap {mode} ({whr:g}, {war:g})", m["max_nash_gap"], tol,
                                m["max_nash_gap"] <= tol))
        table.rows.append([mode, f"{whr:g}", f"{war:g}", f"{m['max_nash_gap']:.2e}",
                           f"{m['max_kkt_residual']:.2e}", f"{m['mean_J_H']:.4g}",
                           f"{m['mean_J_A']:.4g}", f"{m['y_at_obstacle']:.3f}",
                           str(m["collision"])])
    sec.tables.append(table)
    return sec


def _ibr_section(cfg: Config, setups: dict[str, Setup], runs: dict[Any, RunResult], out: Path,
                 fast: bool) -> Section:
    sec = Section("Iterated best response (the paper's procedure)",
                  "IBR alternates each agent's own QP (Clarabel) from a cold start (U = 0), at "
                  "updates 50, 150 and 250 of each exact reference run, and the paper's 5 sweeps "
                  "are compared with the exact equilibrium: a finding, shown, not hidden. game.md "
                  "expects contraction factors often above 0.99; the factors measured here are "
                  "in the table (the Gauss–Seidel sweep of this potential game contracts faster "
                  "than that in most cases; the slowest are the agreeing neutral cases).")
    fig, ax = plt.subplots(figsize=(7, 4.2), constrained_layout=True)
    table = Table(["mode", "w_HR", "w_AR", "median dist. after 5 sweeps [rad]",
                   "max dist. after 5 [rad]",
                   "median sweeps to 1e-8 (extrapolated if not reached)", "median contraction"])
    all_d5: list[float] = []
    for c in cg.ibr_cases(setups, runs, fast):
        if c.shown is not None:
            j, dist = c.shown
            ax.semilogy(np.arange(1, dist.size + 1), np.maximum(dist, 1e-16),
                        label=f"{c.mode} ({c.w_hr:g},{c.w_ar:g}) update {j}")
        all_d5 += c.d5
        table.rows.append([c.mode, f"{c.w_hr:g}", f"{c.w_ar:g}", f"{np.median(c.d5):.3g}",
                           f"{np.max(c.d5):.3g}", f"{np.median(c.sweeps):.0f}",
                           f"{np.nanmedian(c.contraction):.4f}"])
    ax.axvline(5, color="k", ls=":", label="paper: 5 sweeps")
    ax.set(xlabel="IBR sweep", ylabel="max |U_k − U*| [rad]",
           title="IBR distance to the exact equilibrium")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    save_figure(fig, out / "ibr_convergence.png")
    sec.figures.append(("ibr_convergence.png", "IBR distance to the exact equilibrium per sweep"))
    sec.tables.append(table)
    sec.checks.append(Check("IBR after the paper's 5 sweeps: worst distance to U*",
                            float(np.max(all_d5)), "reported", True,
                            "a finding: the paper's procedure is not at the equilibrium",
                            "rad", finding=True))
    # closed-loop IBR vs exact on the conflict case of each mode
    for mode, r_ibr in cg.ibr_closed_loops(cfg, setups).items():  # the paper's 5 sweeps
        r_ex = runs[(mode, 0.2, 0.8)]
        dy = abs(r_ibr.metrics["y_at_obstacle"] - r_ex.metrics["y_at_obstacle"])
        sec.checks.append(Check(f"closed loop IBR(5) vs exact, {mode} (0.2, 0.8): |Δy_obs|",
                                dy, "reported", True,
                                f"max Nash gap of IBR run {r_ibr.metrics['max_nash_gap']:.3g}",
                                "m", finding=True))
    return sec


def _cgmres_section(cfg: Config, setups: dict[str, Setup], runs: dict[Any, RunResult],
                    out: Path) -> Section:
    sec = Section("C/GMRES vs the exact equilibrium",
                  "C/GMRES (matrix-free GMRES, continuation, log barrier for the bounds) is run "
                  "in closed loop for every reference point; per update its residual ‖F‖ and "
                  "its distance to the exact equilibrium at the same state are recorded, and the "
                  "whole runs are compared with the exact runs (|Δy at obstacle| ≤ 0.05 m, mean "
                  "costs within 2 %).")
    table = Table(["mode", "w_HR", "w_AR", "Δy_obs [m]", "ΔJ_H rel", "ΔJ_A rel", "max ‖F‖",
                   "max |U−U*| [rad]", "median |U−U*|"])
    fig, axs = plt.subplots(2, 1, figsize=(8, 6), constrained_layout=True, sharex=True)
    for c in cg.cgmres_cases(cfg, setups, runs):
        mode, whr, war, r_cg, du = c.mode, c.w_hr, c.w_ar, c.run, c.du
        dy, dJH, dJA = c.dy, c.dJH, c.dJA
        ok = dy <= 0.05 and dJH <= 0.02 and dJA <= 0.02
        sec.checks.append(Check(f"C/GMRES closed loop {mode} ({whr:g}, {war:g})",
                                max(dy, dJH, dJA), "Δy ≤ 0.05 m, ΔJ ≤ 2 %", ok,
                                f"Δy {dy:.3g} m, ΔJ_H {dJH:.2%}, ΔJ_A {dJA:.2%}"))
        table.rows.append([mode, f"{whr:g}", f"{war:g}", f"{dy:.3g}", f"{dJH:.2e}", f"{dJA:.2e}",
                           f"{np.nanmax(r_cg.residual):.2e}", f"{du.max():.2e}",
                           f"{np.median(du):.2e}"])
        if whr == 0.2:
            axs[0].semilogy(r_cg.t_update, r_cg.residual, label=mode)
            axs[1].semilogy(r_cg.t_update, np.maximum(du, 1e-16), label=mode)
    axs[0].set_ylabel("‖F‖ after the update")
    axs[0].set_title("C/GMRES per update, conflict case (w_HR, w_AR) = (0.2, 0.8)")
    axs[1].set(ylabel="max |U − U*| [rad]", xlabel="t [s]")
    for ax in axs:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    save_figure(fig, out / "cgmres_per_update.png")
    sec.figures.append(("cgmres_per_update.png", "C/GMRES residual and distance to the exact "
                        "equilibrium per update"))
    sec.tables.append(table)
    return sec


def _paper_literal_section(cfg: Config, out: Path) -> Section:
    sec = Section("The paper's literal horizon (preset `paper_literal`)",
                  "N_p = 100 steps at 2 ms is 0.2 s (4 m) of preview. game.md states that with "
                  "it, even when both agents agree, the vehicle is less than 0.5 m off the "
                  "centre line at the obstacle and collides.")
    st, lit_runs, dflt, r_d = cg.paper_literal_runs(cfg)
    runs = []
    for whr, r in zip((1.0, 0.0), lit_runs, strict=True):
        m = r.metrics
        ok = abs(m["y_at_obstacle"]) < 0.5 and m["collision"]
        sec.checks.append(Check(f"paper_literal, agreement w_HR = w_AR = {whr:g}: |y at obstacle|",
                                abs(m["y_at_obstacle"]), "< 0.5 and collision", ok,
                                f"collision={m['collision']}, clearance "
                                f"{m['min_clearance']:.2f} m", "m"))
        runs.append((f"paper_literal agree ({whr:g},{whr:g})", r, st))
    from ..plots import plot_runs

    plot_runs(dflt, [("default horizon (2 s)", r_d), (runs[0][0], runs[0][1])],
              out / "paper_literal.png", "Agreement (w_HR = w_AR = 1), neutral mode: "
              "default vs the paper's literal horizon")
    sec.figures.append(("paper_literal.png", "default horizon vs paper_literal"))
    return sec


def _nonlinear_section(cfg: Config, setups: dict[str, Setup], runs: dict[Any, RunResult],
                       fast: bool) -> Section:
    sec = Section("Linear vs nonlinear plant in closed loop",
                  "The same exact-equilibrium controllers (linear prediction model) drive the "
                  "nonlinear simulator (Fiala tyres, global kinematics, CVODES). The difference "
                  "is a property of the model, reported, not a tolerance on a solver.")
    table = Table(["mode", "w_HR", "w_AR", "y_obs linear", "y_obs nonlinear", "Δ [m]",
                   "max|τ_T| lin", "nonlin", "collision lin/nonlin"])
    for (mode, whr, war), r, rn in cg.nonlinear_runs(setups, runs, fast):
        a, b = r.metrics, rn.metrics
        table.rows.append([mode, f"{whr:g}", f"{war:g}", f"{a['y_at_obstacle']:.3f}",
                           f"{b['y_at_obstacle']:.3f}",
                           f"{abs(a['y_at_obstacle'] - b['y_at_obstacle']):.3f}",
                           f"{a['max_abs_tau_t']:.3f}", f"{b['max_abs_tau_t']:.3f}",
                           f"{a['collision']}/{b['collision']}"])
        sec.checks.append(Check(f"nonlinear closed loop {mode} ({whr:g}, {war:g}) certified",
                                b["max_nash_gap"], 1e-6 * max(1.0, b["mean_J_H"], b["mean_J_A"]),
                                b["max_nash_gap"] <= 1e-6 * max(1.0, float(np.max(rn.J)))))
        sec.checks.append(Check(f"linear vs nonlinear |Δy_obs| {mode} ({whr:g}, {war:g})",
                                abs(a["y_at_obstacle"] - b["y_at_obstacle"]), "reported", True,
                                "", "m", finding=True))
    sec.tables.append(table)
    return sec


def run(cfg: Config, out: Path, fast: bool = False) -> list[Section]:
    """All game cross-check sections."""
    setups, runs = cg.reference_runs(cfg)
    secs = [_exact_section(cfg, setups, runs, fast), _certificate_section(runs)]
    secs.append(_ibr_section(cfg, setups, runs, out, fast))
    secs.append(_cgmres_section(cfg, setups, runs, out))
    secs.append(_paper_literal_section(cfg, out))
    secs.append(_nonlinear_section(cfg, setups, runs, fast))
    return secs
