"""Cross-checks of the game with nonlinear prediction (nonlinear_game.md).

Four sections, computed by :mod:`hsc_verify.analysis.nl_game`:

1. the ETD2RK prediction against CVODES at rtol 1e-12 on the scenario's
   closed-loop trajectories (and its order in the step);
2. the a^2 convergence of the nonlinear game to the linear one as
   ``scenario.offset`` is scaled by a -> 0 (fitted log-log orders);
3. C/GMRES against the IBR-IPOPT reference (and Newton) per update and over
   closed loops on the default cases (the configured weights in every mode);
4. every solver's time per update and the ratio of C/GMRES's to one IPOPT
   best response, measured in this process.

``fast`` keeps it to a few seconds of work per section: fewer samples, three
amplitudes without closed loops, one mode over 0.5 s.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ...analysis.nl_game import (
    AmplitudeRequest,
    AmplitudeStudy,
    DiscretisationStudy,
    SolverStudy,
    discretisation_study,
    nl_studies,
)
from ...config import Config
from ...params import MODES
from .._report import Check, Section, Table
from ..plots import save_figure

__all__ = ["CLEARANCE_TOL", "ORDER_TOL", "PREDICTION_TOL", "run"]

#: Largest admissible error of the predicted y against CVODES over the 2 s horizon, m.
PREDICTION_TOL = 1e-4
#: Admissible deviation of a fitted order from its expected value (issue 15: 2 +- 0.2).
ORDER_TOL = 0.2
#: C/GMRES vs the IBR-IPOPT reference: closed-loop clearance (issue 15), m.
CLEARANCE_TOL = 0.02
#: Newton vs the IBR-IPOPT reference per update: both converge to the same
#: local equilibrium (IBR stops at a 1e-9 rad step; its distance to the
#: fixed point is at most step * rho / (1 - rho), rho <= 0.8 here), rad.
NEWTON_TOL = 1e-6


def _save(fig: Any, out: Path, name: str) -> str:

    fig.tight_layout()
    save_figure(fig, out / name)
    return name


# ---------------------------------------------------------------- 1. discretisation
def _discretisation_section(cfg: Config, out: Path, fast: bool) -> Section:
    # (case, whether its order in the step is checked): the third (full offset,
    # large intent steps) is pre-asymptotic at one step per dt, see the intro
    cases = ([("neutral", 0.2, 0.2, 0.3)] if fast else
             [("neutral", 0.2, 0.2, 1.0), ("neutral", 0.2, 0.2, 0.3),
              ("active_safety", 1.0, 1.0, 0.45)])
    checked = [True, True, False]
    ds = discretisation_study(cfg, cases, every=75 if fast else 25, substeps=(1, 2))
    sec = Section(
        "Nonlinear prediction: ETD2RK against CVODES",
        "The agents' nonlinear prediction is one step per `mpc.dt` of ETD2RK, the "
        "exponential Runge–Kutta method of order 2 (Cox & Matthews 2002) on x' = A x + B u + "
        "N(x, u): the linear part (A, B) — the hand-built linear model — is integrated "
        "exactly (the game's own ZOH matrices, so the scheme is A-stable, its stability "
        "function e^z, and the stiff torsion mode is exact at any step), the remainder N = "
        "f − (A x + B u) of the simulator's own CasADi right-hand side explicitly to second "
        "order (it is not stiff). Reference: CVODES at rtol "
        f"{ds.rtol:g} from the states of the linear game's closed loops on the nonlinear "
        "plant (cases in the table), every sampled update's held equilibrium moves over the "
        f"2 s horizon. Tolerance on y: {PREDICTION_TOL:g} m; the order in the step is read "
        "from one and two substeps per `mpc.dt` (expected 2: the error divides by 4) on the "
        "agreement cases; with the full offset and large intent steps (the third case) it "
        "is reported only: the remainder N depends on δ = θ_S / r_sw, which carries the "
        "torsion mode (≈ 426 rad/s, ω·dt ≈ 8.5) that every move's step excites; the "
        "exponential part integrates it exactly, but ETD2RK interpolates N linearly across "
        "the step and does not resolve that oscillation, so the error is pre-asymptotic "
        "(its ratio from 1 to 2 to 4 to 8 substeps is ≈ 3, 10, 5) while it stays at 3e-5 m.")
    table = Table(["case (mode, w_HR, w_AR, μ)", "updates", "max abs Δy ETD2RK [m]",
                   "2 substeps [m]", "order", "max tyre use", "max state error (scaled)",
                   "linear ZOH model [m]", "peak abs y [m]"])
    worst1, worst_lin = ds.worst(1)
    for c, (mode, whr, war, mu) in enumerate(ds.cases):
        e1, e2 = ds.errors[(c, 1)], ds.errors[(c, 2)]
        table.rows.append([f"{mode}, {whr:g}, {war:g}, {mu:g}", str(e1.y_error.size),
                           f"{e1.y_error.max():.2e}", f"{e2.y_error.max():.2e}",
                           f"{ds.order(c):.2f}", f"{ds.tyre_use[c]:.3f}",
                           f"{e1.state_error.max():.2e}", f"{e1.y_error_linear.max():.2e}",
                           f"{e1.y_peak.max():.2f}"])
    sec.tables.append(table)
    sec.checks.append(Check("ETD2RK prediction vs CVODES: max abs Δy over the horizon",
                            worst1, PREDICTION_TOL, worst1 <= PREDICTION_TOL,
                            f"the linear ZOH model's own error on the same cases: "
                            f"{worst_lin:.3g} m", "m"))
    for c, case in enumerate(ds.cases):
        order = ds.order(c)
        lab = f"{case[0]} ({case[1]:g}, {case[2]:g}), μ = {case[3]:g}"
        ok = checked[c]
        sec.checks.append(Check(f"ETD2RK order in the step (log2 of the 1- vs 2-substep "
                                f"errors), {lab}", order, "2 ± 0.3" if ok else "reported",
                                abs(order - 2.0) <= 0.3 if ok else True,
                                f"max tyre use {ds.tyre_use[c]:.3f}"
                                + ("" if ok else "; large intent steps: pre-asymptotic"),
                                finding=not ok))
    sec.data["discretisation"] = {
        "cases": [list(c) for c in ds.cases],
        "y_error": {f"{c}_{s}": e.y_error.tolist() for (c, s), e in ds.errors.items()},
        "y_error_linear": {str(c): ds.errors[(c, 1)].y_error_linear.tolist()
                           for c in range(len(ds.cases))}}
    sec.figures.append((_discretisation_figure(ds, out), "Error of the predicted y against "
                        "CVODES (rtol 1e-12) at sampled updates: ETD2RK (1 and 2 substeps) and "
                        "the linear ZOH model."))
    return sec


def _discretisation_figure(ds: DiscretisationStudy, out: Path) -> str:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    for c, (mode, whr, war, mu) in enumerate(ds.cases):
        lab = f"{mode} ({whr:g},{war:g}) μ={mu:g}"
        e1, e2 = ds.errors[(c, 1)], ds.errors[(c, 2)]
        k = np.arange(e1.y_error.size)
        line = ax.semilogy(k, e1.y_error, "o-", label=f"ETD2RK, {lab}")[0]
        ax.semilogy(k, e2.y_error, "x:", color=line.get_color(), alpha=0.7)
        ax.semilogy(k, e1.y_error_linear, "s--", color=line.get_color(), alpha=0.4)
    ax.axhline(PREDICTION_TOL, color="k", ls=":", lw=1)
    ax.set(xlabel="sampled update", ylabel="max |y − y_CVODES| over 2 s [m]",
           title="prediction error (o: ETD2RK, x: 2 substeps, s: linear ZOH)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return _save(fig, out, "nl_prediction_error.png")


# ---------------------------------------------------------------- 2. amplitude
def _amplitude_requests(fast: bool) -> list[AmplitudeRequest]:
    """The amplitude studies of the section: Fiala (closed loops unless ``fast``), linear tyre."""
    amps = (0.25, 0.125, 0.0625) if fast else (0.5, 0.25, 0.125, 0.0625, 0.03125)
    every = 225 if fast else 25
    fia = AmplitudeRequest("neutral", 0.2, 0.2, amps, every, closed_loop=not fast,
                           tyre="fiala", duration=None if fast else 5.0)
    # fast: the Fiala check only (each tyre costs a Newton Jacobian build of ~2 s)
    lin = AmplitudeRequest("neutral", 0.2, 0.2, amps, every, closed_loop=False, tyre="linear")
    return [fia] if fast else [fia, lin]


def _amplitude_section(cfg: Config, out: Path, studies: list[AmplitudeStudy]) -> Section:
    fia, lin = studies[0], (studies[1] if len(studies) > 1 else None)
    mode, whr, war = fia.mode, fia.w_hr, fia.w_ar
    amps = fia.amplitudes
    sec = Section(
        "Nonlinear game → linear game as the path offset shrinks (a²)",
        f"`scenario.offset` is scaled by a; case {mode}, (w_HR, w_AR) = ({whr:g}, {war:g}) "
        "(agreement: the bounds stay inactive, so the linear game is exactly linear in a). "
        "At the states of the linear game's closed loop (linear plant; they scale with a) "
        "both games are solved to tight tolerance — the linear one by the exact box QP, "
        "the nonlinear one by semismooth Newton to 1e-13 rad. Which quantity scales as a²: "
        "the Fiala tyre's first nonlinear term, −C²/(3μF_z)|tan α| tan α, is of second "
        "order in the slip, while the kinematics (sin ψ, cos ψ), the atan2 slips, cos δ "
        "and tan α − α are of third order. So with the default Fiala tyre the *absolute* "
        "difference of the equilibrium moves, max |U_nl − U_lin| (rad), and of the closed "
        "loops' lateral positions, max_t |y_nl − y_lin| (m; both closed loops on the "
        "nonlinear plant, 5 s), shrink like a² (the same quantity as model.md's open-loop "
        "check); divided by a (relative to the signal) they shrink like a. With "
        "`plant.tyre = linear` only the kinematic terms remain: the relative difference "
        "max |U_nl − U_lin| / a shrinks like a² (absolute: a³). Orders are least-squares "
        "slopes in log-log over all amplitudes.")
    checks = [("Fiala: order of max abs(U_nl − U_lin) in a", fia.order("du"), 2.0)]
    if lin is not None:
        checks += [("tyre = linear: order of max abs(U_nl − U_lin) / a (kinematics)",
                    lin.order("du", relative=True), 2.0),
                   ("Fiala: order of the closed loops' max abs(y_nl − y_lin) in a",
                    fia.order("dy"), 2.0)]
    studies = [fia] if lin is None else [fia, lin]
    peak = float(max(s.u_peak.max() for s in studies))
    for name, (p, _), want in checks:
        sec.checks.append(Check(name, p, f"{want:g} ± {ORDER_TOL:g}", abs(p - want) <= ORDER_TOL,
                                f"a = {min(amps):g}..{max(amps):g} × {cfg['scenario.offset']:g}"
                                " m"))
    sec.checks.append(Check("Fiala: order of the relative difference max abs(U_nl − U_lin) / a",
                            fia.order("du", relative=True)[0], "1 expected", True,
                            "the quadratic tyre term, relative to the signal", finding=True))
    tm = cfg["mpc.theta_max"]
    sec.checks.append(Check("bounds inactive at every amplitude: max abs(U_lin)", peak,
                            f"< {tm}", tm is None or peak < tm, "", "rad"))
    ldu = np.full(fia.amplitudes.size, np.nan) if lin is None else lin.du
    sec.tables.append(Table(
        ["a", "offset [m]", "Fiala max abs ΔU [rad]", "Fiala ΔU / a",
         "Fiala closed loop max abs Δy [m]", "linear tyre max abs ΔU [rad]",
         "linear tyre ΔU / a"],
        [[f"{a:g}", f"{a * cfg['scenario.offset']:.4g}", f"{fia.du[k]:.3e}",
          f"{fia.du[k] / a:.3e}", f"{fia.dy[k]:.3e}", f"{ldu[k]:.3e}", f"{ldu[k] / a:.3e}"]
         for k, a in enumerate(fia.amplitudes)]))
    sec.data["amplitude"] = {s.tyre: {"a": s.amplitudes.tolist(), "du": s.du.tolist(),
                                      "dy": s.dy.tolist(), "u_peak": s.u_peak.tolist(),
                                      "order_du": s.order("du")[0],
                                      "order_du_relative": s.order("du", relative=True)[0],
                                      "order_dy": (s.order("dy")[0] if np.isfinite(s.dy).all()
                                                   else None),
                                      "n_updates": s.n_updates, "seconds": s.seconds}
                             for s in studies}
    sec.figures.append((_amplitude_figure(fia, lin, out), "Difference between the nonlinear "
                        "and the linear game vs the offset scale a (log-log), with their fits."))
    return sec


def _amplitude_figure(fia: AmplitudeStudy, lin: AmplitudeStudy | None, out: Path) -> str:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4.4))
    a = fia.amplitudes
    series = [(fia.du, f"Fiala: max |ΔU| [rad], order {fia.order('du')[0]:.2f}", "o-")]
    if lin is not None:
        series.append((lin.du / a, "linear tyre: max |ΔU| / a, order "
                       f"{lin.order('du', relative=True)[0]:.2f}", "s-"))
    if np.isfinite(fia.dy).all():
        series.append((fia.dy, f"Fiala: closed loop max |Δy| [m], order "
                       f"{fia.order('dy')[0]:.2f}", "^-"))
    for e, lab, sty in series:
        ax.loglog(a, e, sty, label=lab)
        p, c = np.polyfit(np.log(a), np.log(e), 1)
        ax.loglog(a, np.exp(c) * a**p, "k:", lw=0.8)
    ax.set(xlabel="offset scale a", ylabel="difference nonlinear − linear game")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    return _save(fig, out, "nl_amplitude_order.png")


# ---------------------------------------------------------------- 3., 4. solvers
def _studies(cfg: Config, fast: bool) -> tuple[list[AmplitudeStudy], SolverStudy]:
    """The amplitude studies and the solver study, their tasks side by side on the cores."""
    whr = cfg["human.w_R"] / (cfg["human.w_R"] + cfg["human.w_L"])
    war = cfg["automation.w_R"] / (cfg["automation.w_R"] + cfg["automation.w_L"])
    modes = ("assistive",) if fast else MODES
    duration = 0.5 if fast else 5.0
    # fast: no IBR closed loop (the closed loops are compared with Newton's, which the
    # per-update samples compare with IBR-IPOPT)
    solvers = ("cgmres", "newton") if fast else ("cgmres", "newton", "ibr")
    # every mode's closed loop of every solver and each amplitude study is one task
    # (about 3 min of the cross-check when run one after the other)
    return nl_studies(cfg, _amplitude_requests(fast), [(m, whr, war) for m in modes], solvers,
                      duration=duration, every=12 if fast else 25,
                      backend="sequential" if fast else "loky")


def _agreement_section(ss: SolverStudy, out: Path, fast: bool) -> Section:
    sec = Section(
        "Nonlinear game: C/GMRES and Newton against the IBR-IPOPT reference",
        "Default cases: the configured weights (w_HR, w_AR) in every mode, nonlinear plant, "
        f"{ss.duration:g} s (the obstacle is passed at 4.5 s; clearance is measured there). "
        "Closed loops with each solver: C/GMRES (k_max = `cgmres.k_max`, ζ·dt = "
        "`cgmres.zeta_dt`, log barrier `nlgame.barrier`, exact CasADi Jacobian-vector "
        "products), semismooth Newton, and IBR with IPOPT best responses to convergence "
        "(the reference). Per update: at every "
        f"{ss.every}-th update of the C/GMRES run, IBR-IPOPT and Newton are solved afresh "
        "(from U = 0) at its state and compared with its moves and costs; its certificate "
        "(natural residual, local Nash gap by IPOPT best responses) is reported. C/GMRES "
        "is approximate by design (its barrier sits about μ/λ inside an active bound, and "
        "it takes one Newton step per update), so its per-update distances are findings; "
        f"the closed-loop clearance must agree within {CLEARANCE_TOL:g} m.")
    table = Table(["mode", "w_HR", "w_AR", "clearance (reference) [m]", "Δ C/GMRES [m]",
                   "Δ Newton [m]", "max abs Δy(t) C/GMRES [m]", "max abs ΔU C/GMRES [rad]",
                   "median", "max abs ΔU Newton [rad]", "max ΔJ C/GMRES (rel)",
                   "C/GMRES max gap / J"])
    fig = _agreement_figure(ss, out)
    for c in ss.cases:
        rn = c.reference
        ref = c.runs[rn]
        refl = "IBR-IPOPT" if rn == "ibr" else "Newton"
        lab = f"{c.mode} ({c.w_hr:g}, {c.w_ar:g})"
        clr = ref.metrics["min_clearance"]
        d_clr = {k: abs(c.runs[k].metrics["min_clearance"] - clr) for k in ("cgmres", "newton")}
        dy = float(np.max(np.abs(c.runs["cgmres"].y - ref.y)))
        if np.isfinite(clr):
            sec.checks.append(Check(f"closed-loop clearance C/GMRES vs {refl}, {lab}",
                                    d_clr["cgmres"], CLEARANCE_TOL,
                                    d_clr["cgmres"] <= CLEARANCE_TOL,
                                    f"{refl} clearance {clr:+.4f} m; Newton's differs by "
                                    f"{d_clr['newton']:.2g} m; max abs Δy(t) {dy:.2g} m", "m"))
        else:  # fast: the run ends before the obstacle
            sec.checks.append(Check(f"closed-loop y(t) C/GMRES vs {refl}, {lab}", dy,
                                    CLEARANCE_TOL, dy <= CLEARANCE_TOL,
                                    f"{ss.duration:g} s, before the obstacle", "m"))
        dn = float(c.du["newton"].max())
        sec.checks.append(Check(f"per update Newton vs IBR-IPOPT, {lab}: max abs ΔU", dn,
                                NEWTON_TOL, dn <= NEWTON_TOL,
                                f"{c.du['newton'].size} updates; IBR sweeps from U = 0: "
                                f"median {np.median(c.ibr_sweeps):.0f}", "rad"))
        sec.checks.append(Check(f"per update C/GMRES vs IBR-IPOPT, {lab}: max abs ΔU",
                                float(c.du["cgmres"].max()), "reported", True,
                                f"median {np.median(c.du['cgmres']):.2g} rad; max rel. cost "
                                f"difference {c.dJ['cgmres'].max():.2g}; max natural residual "
                                f"{c.kkt.max():.2g} rad", "rad", finding=True))
        table.rows.append([c.mode, f"{c.w_hr:g}", f"{c.w_ar:g}", f"{clr:+.4f}",
                           f"{d_clr['cgmres']:.2e}", f"{d_clr['newton']:.2e}", f"{dy:.2e}",
                           f"{c.du['cgmres'].max():.2e}", f"{np.median(c.du['cgmres']):.2e}",
                           f"{dn:.2e}", f"{c.dJ['cgmres'].max():.2e}", f"{c.gap_rel.max():.2e}"])
    sec.tables.append(table)
    sec.figures.append((fig, "C/GMRES (solid) against the reference (dashed; IBR-IPOPT, or "
                        "Newton with --fast) in closed loop, and C/GMRES's per-update distance "
                        "to IBR-IPOPT."))
    sec.data["agreement"] = [{
        "mode": c.mode, "w_hr": c.w_hr, "w_ar": c.w_ar,
        "clearance": {k: r.metrics["min_clearance"] for k, r in c.runs.items()},
        "y_at_obstacle": {k: r.metrics["y_at_obstacle"] for k, r in c.runs.items()},
        "mean_J": {k: [r.metrics["mean_J_H"], r.metrics["mean_J_A"]] for k, r in c.runs.items()},
        "du": {k: v.tolist() for k, v in c.du.items()},
        "dJ": {k: v.tolist() for k, v in c.dJ.items()},
        "cgmres_kkt": c.kkt.tolist(), "cgmres_gap_rel": c.gap_rel.tolist(),
        "ibr_sweeps": c.ibr_sweeps.tolist()} for c in ss.cases]
    return sec


def _agreement_figure(ss: SolverStudy, out: Path) -> str:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 1, figsize=(8, 6.5))
    for c in ss.cases:
        ref, cg = c.runs[c.reference], c.runs["cgmres"]
        line = ax[0].plot(ref.t, ref.y, "--", lw=1.2, label=f"{c.mode} {c.reference}")[0]
        ax[0].plot(cg.t, cg.y, "-", lw=0.8, color=line.get_color(), label=f"{c.mode} C/GMRES")
        if c.du["cgmres"].size:
            j = np.arange(1, c.du["cgmres"].size + 1) * ss.every
            ax[1].semilogy(j * (ref.t_update[1] - ref.t_update[0]),
                           np.maximum(c.du["cgmres"], 1e-16), "o-", color=line.get_color(),
                           label=c.mode)
    ax[0].set_ylabel("y [m]")
    ax[0].legend(fontsize=7, ncol=2)
    ax[1].set(ylabel="max |U_cgmres − U_ibr| [rad]", xlabel="t [s]")
    for a in ax:
        a.grid(alpha=0.3)
    ax[1].legend(fontsize=7)
    return _save(fig, out, "nl_cgmres_vs_ibr.png")


def _timing_section(ss: SolverStudy) -> Section:
    med = {k: float(np.median(ss.update_seconds(k))) if ss.update_seconds(k).size
           else float("nan") for k in ("cgmres", "newton", "ibr")}
    br_first = float(np.median(ss.br_seconds("warm")))
    br_cold = float(np.median(ss.br_seconds("cold")))
    br_ibr = (float(np.median(ss.br_seconds("first"))) if ss.br_seconds("first").size
              else float("nan"))
    sec = Section(
        "Nonlinear game: time per update (one process)",
        "Median wall time per closed-loop update (the first update, which builds the "
        "CasADi functions, is left out) of each solver on the cases above, and the time of "
        "ONE IPOPT best response (exact Hessian): the human's best response at each sampled "
        "update started from the previous update's moves, with IPOPT's warm start and "
        "multiplier estimates (as IBR and the certificates call it), and with IPOPT's cold "
        "start; also the first best response of each update inside the IBR closed loop. "
        "All measured in this process, one after the other (load on the machine inflates "
        "all of them alike).")
    times = [(lab, med[k]) for k, lab in (("cgmres", "C/GMRES (k_max GMRES, exact JVPs)"),
                                          ("newton", "semismooth Newton"),
                                          ("ibr", "IBR-IPOPT to convergence"))]
    times += [("one IPOPT best response, warm", br_first),
              ("one IPOPT best response, cold", br_cold),
              ("first best response of an IBR update", br_ibr)]
    sec.tables.append(Table(
        ["solver", "median per update [ms]", "ratio to one IPOPT best response (warm)"],
        [[lab, f"{t * 1e3:.2f}", "1" if lab.endswith("warm") else f"{t / br_first:.3g}"]
         for lab, t in times]))
    ratio = med["cgmres"] / br_first
    sec.checks.append(Check("C/GMRES per update / one IPOPT best response (warm), median",
                            ratio, "reported", True,
                            f"C/GMRES {med['cgmres'] * 1e3:.2f} ms, one best response "
                            f"{br_first * 1e3:.2f} ms (cold {br_cold * 1e3:.2f} ms), IBR "
                            f"{med['ibr'] * 1e3:.1f} ms, Newton {med['newton'] * 1e3:.1f} ms",
                            finding=True))
    sec.checks.append(Check("C/GMRES per update / IBR-IPOPT per update, median",
                            med["cgmres"] / med["ibr"], "reported", True, "", finding=True))
    sec.data["timing_s"] = {"median_update": med, "br_warm": br_first, "br_cold": br_cold,
                            "br_first_in_ibr": br_ibr,
                            "ratio_cgmres_over_br": ratio}
    return sec


def run(cfg: Config, out: Path, fast: bool = False) -> list[Section]:
    """All cross-check sections of the nonlinear game."""
    disc = _discretisation_section(cfg, out, fast)
    amplitude, ss = _studies(cfg, fast)
    return [disc, _amplitude_section(cfg, out, amplitude), _agreement_section(ss, out, fast),
            _timing_section(ss)]
