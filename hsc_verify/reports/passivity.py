"""The passivity report: the column ports' verdicts as Markdown, JSON and figures.

The numbers come from :mod:`hsc_verify.analysis.ports`,
:mod:`hsc_verify.analysis.kyp` and :mod:`hsc_verify.analysis.passivity`;
this module turns them into the four sections of ``passivity.md`` (one
``_section_<topic>`` function each, their introductions as module-level
constants), runs the optional ``control.ispassive`` cross-check, draws the
figures and provides ``hsc-verify passivity``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..analysis.kyp import NONSTRICT_RTOL
from ..analysis.passivity import (
    DELTA,
    PassivityResult,
    hand_energy_run,
    ifp_index,
    passivity_verdict,
    port_sweep,
    saturated_storage,
)
from ..analysis.ports import PORTS, PortSystem, energy_certificate, port_system, scaled
from ..analysis.verdicts import PassivityVerdict
from ..config import Config
from ..params import MODES, Impedances, PlantParams
from ._report import Check, Section, Table, begin_report, finish_report, report_exit
from .passivity_figures import fig_energy, fig_ratio, fig_sweeps

if TYPE_CHECKING:
    import argparse

__all__ = ["RATIO_SWEEP_TOL", "PassivitySettings", "passivity_command", "passivity_report"]

#: LMI vs sweep on the index-vs-ratio figure: at the weakest automation impedances
#: (no road torque) the strict certificate for G + 1e-6 is below double precision,
#: so the certified index there is only a lower bound within ~2e-6 of 0.
RATIO_SWEEP_TOL = 1e-5
#: Title of ``passivity.md``.
TITLE = "Passivity of the steering-column ports"

#: (port, mode, road torque) -> the port's verdict; mode "-" for the mode-free motor port.
Results = dict[tuple[str, str, str], PassivityResult]

INTRO_REALIZATIONS = (
    "hand: the human impedance (k_H, b_H) is replaced by the torque input τ_hand at the "
    "wheel (the hand is a torque source; the arm inertia J_H stays lumped in J1 = J_SW + "
    "J_H), the mode's automation impedance and the vehicle are attached; output ω_SW. "
    "motor: the automation impedance is replaced by the motor torque τ_M (acting as n τ_M "
    "on the shaft), the human impedance attached; output ω_M = n ω_S (the same in every "
    "mode, shown once as '-'). motor_added: a torque added to the automation's impedance "
    "law, both impedances attached. Units: input N·m, output rad/s, G in rad/s per N·m. "
    "ψ and y never feed back into the column and are unobservable from the port output; "
    "without the trail torque v_y and r are unobservable too. They are dropped "
    "structurally (exact: the kept states evolve without them), and the reduced "
    "realization is checked minimal by the PBH test in the scaled coordinates "
    "(control.minreal needs slycot, which is not installed here). The LMIs are solved "
    "after a diagonal balancing (scipy matrix_balance) and a time scaling by the fastest "
    "pole ω0 (the stiff torsion mode).")

INTRO_VERDICTS = (
    "ν* is the input-feedforward index (max ν with L(P, ν) ⪯ 0, P ⪰ 0; G − ν* is "
    "passive). No ν > λ_min(D + D')/2 = 0 is feasible, and at that limit the LMI is "
    "degenerate (the zero (2,2) entry forces PB = C'), so Clarabel's maximisation stops "
    "~1e-7 short (column 'LMI max ν (raw)', status AlmostSolved); the margin LMI is then "
    "solved at ν = 0 itself and, when its solution passes the re-check, ν* = 0. The "
    "sweep is Re G(jω) on a 20 000-point log grid around the poles, its "
    "minimum refined by a bounded Brent search; its infimum includes the ω → ∞ limit "
    "Re D = 0. Certificates are re-checked with numpy eigvalsh after the solve: "
    "λ_max L(P,0) for the verdict's LMI at ν = 0 (non-strict because D = 0: its (2,2) "
    "entry is 0), and the strict certificate of G − (ν* − δ): P ≻ 0 and, since its (2,2) "
    "block R = −2(ν* − δ) > 0, the Schur complement A'P + PA + (PB − C')R⁻¹(B'P − C) ≺ 0 "
    "beyond its rounding scale (equivalent to L ≺ 0 and robust where λ_max L itself is "
    "~1e-12; λ_max L is listed too). The certificate comes from Clarabel's margin LMI, "
    "or, when that margin is below the solver's tolerance, from the Riccati equation of "
    "the same inequality or from the exact energy storage plus a Lyapunov term (column "
    "'source'). The verdict 'passive' rests on the LMI at ν = 0, not on tightness. "
    "Tightness, δ = {delta:g} "
    "rad/s per N·m: G − (ν* − δ) has the strict certificate, and G − (ν* + δ) has a "
    "witness frequency where Re G(jω) − (ν* + δ) < 0, so no certificate can exist for it "
    "(the margin LMI at ν* + δ is also reported: t* < 0). For road torque none the "
    "column's mechanical energy is an exact storage: PB = C' and A'P + PA ⪯ 0 (the "
    "damping), checked as well.")

INTRO_RATIO = (
    "The hand port's IFP index for z_A = ρ_z z_H, ρ_z ∈ [0.05, 20] (log, "
    "{n} points), from the LMI and from the sweep. With the trail road "
    "torque the self-aligning torque, which lags the steering through the vehicle's "
    "yaw and lateral dynamics, makes the column active at the hand when the automation's "
    "impedance is weak; the critical ratio is found by bisection on the sweep's index "
    "(a witness frequency below it, a certificate above).")

INTRO_TORQUE_LIMIT = (
    "The nonlinear simulator clips the automation's impedance torque, τ_M = sat_L(k_A(θ_A − "
    "nθ_S) − n b_A ω_S). Proven (no road torque): a saturated spring-damper is passive "
    "with storage V(φ) = ∫₀^φ sat(k_A σ) dσ ≥ 0 (φ = nθ_S − θ_A): φ̇ τ_into = "
    "φ̇ sat(k_Aφ + b_Aφ̇) ≥ φ̇ sat(k_Aφ) = dV/dt because sat is nondecreasing. The column's "
    "energy E = ½J1ω_SW² + ½J2ω_S² + ½K_T(θ_SW − θ_S)² + V(φ) then satisfies "
    "dE/dt = τ_hand ω_SW − φ̇[sat(k_Aφ + b_Aφ̇) − sat(k_Aφ)] ≤ τ_hand ω_SW: the hand port stays "
    "passive with any limit (and the motor port's environment does not contain the "
    "limited element at all). Linear LMI results (above) are proofs for the linear "
    "model; everything with the limit beyond this argument is simulated only: below the "
    "limit the simulator is the linear model, so a linear witness (the trail + assistive "
    "hand port) persists for small amplitudes — a torque limit cannot restore passivity — "
    "and a saturated impedance acts, at large amplitude, like a weaker one (the effective "
    "k_A shrinks), which with the trail torque is below ρ_z,crit. The runs use the "
    "nonlinear simulator (plant.nonlinear.casadi_rhs; tyre = linear, limit L = {L:g} "
    "N·m), a sinusoidal hand torque from rest, CVODES BDF (rtol 1e-10, atol 1e-12), and "
    "report the supplied energy W(T) = ∫τ ω_SW dt: passivity from rest requires W(T) ≥ 0 "
    "for all T, so a run with W(T) < 0 beyond the integration error is a (numerical) "
    "counterexample, while W ≥ 0 on a run is no proof.")

CAPTION_SWEEPS = (
    "Re G(jω) of each port (symlog; rows: hand, motor; columns: road "
    "torque none, trail). Every curve stays ≥ 0 except the hand port in "
    "the assistive mode with the trail road torque (witness marked).")

CAPTION_RATIO = (
    "Hand port's IFP index against the impedance ratio: sweep (line) and "
    "LMI (circles). Without road torque the index is 0 (passive) for every "
    "ratio; with the trail torque it turns negative below ρ_z,crit.")

CAPTION_ENERGY = (
    "Supplied energy at the hand port in the nonlinear simulator, from "
    "rest. Passivity from rest requires W(t) ≥ 0 at all t.")


@dataclass
class PassivitySettings:
    """Sizes of the passivity report.

    Attributes
    ----------
    ratio_points
        Impedance ratios of the index-vs-ratio figure (0.05–20, log).
    torque_limit
        Motor torque limit of the energy-balance runs, N·m.
    energy_periods
        Periods of the sinusoidal hand torque per energy run.
    """

    ratio_points: int = 25
    torque_limit: float = 0.3
    energy_periods: float = 8.0


# ------------------------------------------------------------ helpers
def _fmt(v: float | None, f: str = ".3g") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—" if v is None else ("∞" if v == math.inf else str(v))
    return format(v, f)


def _cvxopt_check(res: Results) -> tuple[str, list[Check]]:
    """``control.ispassive`` on every port when cvxopt is installed: (note, checks)."""
    try:
        import cvxopt  # noqa: F401
    except ImportError:
        return ("control.ispassive cross-check **skipped**: cvxopt (GPL, optional extra "
                "`hsc_verify[cvxopt]`) is not installed in this environment.", [])
    import control

    checks = []
    for (p, m, rt), r in res.items():
        s = control.ss(r.port.A, r.port.B, r.port.C, r.port.D)
        try:
            ok = bool(control.ispassive(s))
        except Exception as exc:  # report, do not hide
            checks.append(Check(f"control.ispassive {p}/{m}/{rt}", 0.0, "runs", False,
                                f"raised {type(exc).__name__}: {exc}"))
            continue
        checks.append(Check(f"control.ispassive {p}/{m}/{rt} agrees", float(ok),
                            "= verdict", ok == (r.verdict is PassivityVerdict.PASSIVE),
                            f"ispassive = {ok}, verdict {r.verdict}"))
    return "control.ispassive (cvxopt) cross-check ran.", checks


def _params(cfg: Config, road_torque: str) -> PlantParams:
    """The plant with the given road torque and no motor torque limit (the linear ports)."""
    return PlantParams.from_config(cfg.with_values({"plant.road_torque": road_torque,
                                                    "plant.motor_torque_limit": "none"}))


def _hand_port(p: PlantParams, cfg: Config, ratio: float) -> PortSystem:
    """The hand port for the automation impedance z_A = ratio · z_H."""
    return port_system(p, Impedances.from_ratio(cfg["human.k"], cfg["human.b"], ratio), "hand")


def port_results(cfg: Config) -> Results:
    """The verdict of every port × mode × road torque (no torque limit).

    Parameters
    ----------
    cfg
        The configuration (impedances per mode, plant parameters).

    Returns
    -------
    dict
        (port, mode, road torque) -> :class:`~hsc_verify.analysis.passivity.PassivityResult`;
        the motor port does not depend on the mode and appears once, as mode ``"-"``.
    """
    results: Results = {}
    for rt in ("none", "trail"):
        c = cfg.with_values({"plant.road_torque": rt, "plant.motor_torque_limit": "none"})
        p = PlantParams.from_config(c)
        for port in PORTS:
            for mode in (MODES if port != "motor" else ("-",)):
                z = Impedances.for_mode(c, mode if mode != "-" else "neutral")
                ps = port_system(p, z, port)
                results[(port, mode, rt)] = passivity_verdict(
                    ps, energy_P=energy_certificate(p, z, port))
    return results


# ---------------------------------------------------------------- sections
def _section_realizations(results: Results) -> Section:
    """Section 1: the ports' kept states and PBH minimality."""
    s_r = Section("Ports and their minimal realizations", intro=INTRO_REALIZATIONS)
    table = Table(["port", "mode", "road torque", "kept states", "dropped", "PBH ctrb",
                   "PBH obsv", "ω0 [rad/s]", "max Re λ [1/s]"])
    for (port, mode, rt), r in results.items():
        ps = r.port
        table.rows.append([port, mode, rt, ", ".join(ps.states), ", ".join(ps.dropped),
                           f"{r.pbh[0]:.2g}", f"{r.pbh[1]:.2g}", f"{scaled(ps).w0:.4g}",
                           f"{float(np.max(np.linalg.eigvals(ps.A).real)):.3g}"])
        s_r.checks.append(Check(
            f"{port}/{mode}/{rt}: reduced realization minimal (PBH, normalised σ_min)",
            min(r.pbh), 1e-10, min(r.pbh) > 1e-10,
            f"{ps.n} states kept; stable: {r.stable}"))
    s_r.tables.append(table)
    return s_r


def _verdict_row(port: str, mode: str, rt: str, r: PassivityResult) -> list[str]:
    """One row of the verdict table (its cells)."""
    wit = ("—" if r.witness is None
           else f"{r.witness[0]:.6g} ({r.witness[1]:.4g})")
    aw = ("none found" if r.above_witness is None
          else f"{r.above_witness[0]:.4g}, {r.above_witness[1]:.2g}")
    en = ("—" if r.energy is None else f"{r.energy[0]:.1g}, {r.energy[1]:.1g}")
    return [port, mode, rt, f"**{r.verdict}**", f"{r.index:.7g}", f"{r.index_lmi.value:.3g}",
            f"{r.sweep.nu:.7g}", _fmt(r.sweep.w_nu, ".5g"), wit, f"{r.at_zero.lam_max_L:.2g}",
            f"{r.at_zero.lam_min_P:.3g}", f"{r.below.source}, {r.below.schur_max:.2g} "
            f"({r.below.schur_tol:.1g}), {r.below.lam_max_L:.2g}", f"{r.above.value:.2g}, {aw}",
            en, f"{r.index_lmi.status}, {r.index_lmi.iterations} it"]


def _verdict_checks(name: str, r: PassivityResult) -> list[Check]:
    """The checks of one port: decided, LMI vs sweep, tightness, re-checks, energy."""
    aw = ("none found" if r.above_witness is None
          else f"{r.above_witness[0]:.4g}, {r.above_witness[1]:.2g}")
    decided = r.verdict is not PassivityVerdict.INCONCLUSIVE
    checks = [
        Check(f"{name}: verdict '{r.verdict}' decided (not inconclusive)",
              float(decided), "1", decided, r.reason),
        Check(f"{name}: LMI index vs sweep |ν* − ν_sweep|", abs(r.index - r.sweep.nu), DELTA,
              r.agree, f"ν* = {r.index:.9g}, sweep {r.sweep.nu:.9g}; same verdict: "
              f"{(r.index >= -DELTA) == (r.sweep.nu >= -DELTA)}", unit="rad/(s N m)"),
        Check(f"{name}: tight to δ (strict certificate at ν*−δ, witness at ν*+δ)",
              r.below.lam_max_L, "< 0", r.tight,
              f"ν*−δ ({r.below.source}): Schur complement λ_max = {r.below.schur_max:.3g} "
              f"(rounding {r.below.schur_tol:.1g}), λ_max L = {r.below.lam_max_L:.3g} (orig. "
              f"coords {r.below.lam_max_L_orig:.3g}), λ_min P = {r.below.lam_min_P:.3g}; ν*+δ: "
              f"witness (ω, Re G − ν* − δ) = {aw}, margin LMI t* = {r.above.value:.3g} "
              f"({r.above.status})"),
    ]
    if r.verdict is PassivityVerdict.PASSIVE:
        rel = r.at_zero.lam_max_L / r.at_zero.L_scale
        checks.append(Check(
            f"{name}: certificate at ν = 0 re-checked (λ_max L(P,0) / |L|)",
            rel, NONSTRICT_RTOL, rel <= NONSTRICT_RTOL and r.at_zero.lam_min_P >= 0,
            f"λ_max L(P,0) = {r.at_zero.lam_max_L:.2g}, |L| = {r.at_zero.L_scale:.3g}, "
            f"λ_min P = {r.at_zero.lam_min_P:.3g} (scaled coordinates); original "
            f"coordinates λ_max L = {r.at_zero.lam_max_L_orig:.2g}"))
    if r.energy is not None:
        checks.append(Check(
            f"{name}: mechanical energy is an exact KYP certificate",
            max(r.energy[0], r.energy[1]), 1e-12,
            r.energy[0] <= 1e-12 and r.energy[1] <= 1e-12,
            f"|PB − C'| = {r.energy[0]:.1g}, λ_max(A'P + PA)/(‖P‖‖A‖) = {r.energy[1]:.1g} "
            "(≤ 0 up to rounding)"))
    return checks


def _verdict_data(r: PassivityResult) -> dict[str, Any]:
    """The JSON record of one port's verdict."""
    return {"verdict": r.verdict, "reason": r.reason, "ifp_index": r.index,
            "sweep_nu": r.sweep.nu, "sweep_w_min": r.sweep.w_nu,
            "sweep_min_finite": r.sweep.h_min,
            "sweep_w_min_finite": r.sweep.w_min,
            "witness": r.witness, "above_witness": r.above_witness,
            "lam_max_L0": r.at_zero.lam_max_L, "lam_min_P0": r.at_zero.lam_min_P,
            "below_t": r.below.value, "below_lam_max_L": r.below.lam_max_L,
            "above_t": r.above.value, "P_certificate": r.at_zero.P,
            "P_certificate_scaled": r.at_zero.P_s,
            "states": list(r.port.states), "energy": r.energy,
            "clarabel_status": r.index_lmi.status}


def _section_verdicts(results: Results, out: Path) -> Section:
    """Section 2: verdicts with certificates and witnesses, and the cvxopt cross-check."""
    s_v = Section("Passivity verdicts with certificates and witnesses",
                  intro=INTRO_VERDICTS.format(delta=DELTA))
    table = Table(["port", "mode", "road torque", "**verdict**", "IFP index ν*",
                   "LMI max ν (raw)", "sweep inf Re G", "at ω [rad/s]", "witness ω (Re G < 0)",
                   "λ_max L(P,0)", "λ_min P", "ν*−δ: source, Schur λ_max (tol), λ_max L",
                   "ν*+δ: t*, witness ω, Re G−ν*−δ",
                   "energy cert. |PB−C'|, λ_max(A'P+PA)/(‖P‖‖A‖)", "Clarabel"])
    for (port, mode, rt), r in results.items():
        table.rows.append(_verdict_row(port, mode, rt, r))
        s_v.checks += _verdict_checks(f"{port}/{mode}/{rt}", r)
    s_v.tables.append(table)
    s_v.data["results"] = {f"{p}/{m}/{rt}": _verdict_data(r)
                           for (p, m, rt), r in results.items()}
    s_v.figures.append((fig_sweeps(out, results), CAPTION_SWEEPS))
    note, cchecks = _cvxopt_check(results)
    s_v.checks += cchecks
    s_v.intro += " " + note
    return s_v


def _critical_ratio_check(cfg: Config, ratios: np.ndarray, sweep_trail: np.ndarray
                          ) -> tuple[float | None, Check | None]:
    """Bisect the trail hand port's critical ratio on the sweep index; check its bracket."""
    p_tr = _params(cfg, "trail")
    neg = ratios[sweep_trail < -DELTA]
    pos = ratios[sweep_trail >= -DELTA]
    if not (neg.size and pos.size and neg.max() < pos.min()):
        return None, None
    a, b = float(neg.max()), float(pos.min())
    for _ in range(40):
        mid = math.sqrt(a * b)
        a, b = (mid, b) if port_sweep(_hand_port(p_tr, cfg, mid), 5000).nu < -DELTA \
            else (a, mid)
    rc = math.sqrt(a * b)
    lo, hi = rc * 0.99, rc * 1.01
    ra = passivity_verdict(_hand_port(p_tr, cfg, lo))
    rb = passivity_verdict(_hand_port(p_tr, cfg, hi))
    bracketed = (ra.verdict is PassivityVerdict.NOT_PASSIVE
                 and rb.verdict is PassivityVerdict.PASSIVE)
    return rc, Check(
        "trail: critical ratio bracketed by a witness (−1 %) and a certificate (+1 %)",
        rc, "finding", bracketed,
        f"ρ_z,crit ≈ {rc:.6g} (k_A ≈ {rc * cfg['human.k']:.4g} N·m/rad, b_A ≈ "
        f"{rc * cfg['human.b']:.4g} N·m·s/rad); at {lo:.5g}: {ra.verdict} ({ra.reason}); "
        f"at {hi:.5g}: {rb.verdict}", finding=bracketed)


def _section_ratio(cfg: Config, st: PassivitySettings, out: Path) -> Section:
    """Section 3: the hand port's index against the impedance ratio."""
    s_q = Section("Hand port: index against the impedance ratio",
                  intro=INTRO_RATIO.format(n=st.ratio_points))
    ratios = np.geomspace(0.05, 20.0, st.ratio_points)
    qd: dict[str, Any] = {"ratios": ratios}
    diffs: list[tuple[str, float, float]] = []
    for rt in ("none", "trail"):
        p = _params(cfg, rt)
        sv, lv = [], []
        for rr in ratios:
            zr = Impedances.from_ratio(cfg["human.k"], cfg["human.b"], float(rr))
            ps = port_system(p, zr, "hand")
            sw = port_sweep(ps, 5000)
            nu = ifp_index(ps, energy_P=energy_certificate(p, zr, "hand"))[0]
            sv.append(sw.nu)
            lv.append(nu)
            diffs.append((rt, float(rr), abs(sw.nu - nu)))
        qd[f"sweep_{rt}"], qd[f"lmi_{rt}"] = np.array(sv), np.array(lv)
    worst = max(d for _, _, d in diffs)
    above = [f"{rt} ρ_z={rr:.3g}: {d:.2g}" for rt, rr, d in diffs if d > DELTA]
    s_q.checks.append(Check(
        "LMI index vs sweep index on every ratio (both road torques), max |ν* − ν_sweep|",
        worst, RATIO_SWEEP_TOL, worst <= RATIO_SWEEP_TOL,
        f"{len(diffs) - len(above)} of {len(diffs)} within δ = {DELTA:g}; above δ: "
        + ("; ".join(above) if above else "none")
        + ". Where the LMI stays below the sweep's 0, the strict certificate for G + δ "
        "has a margin below double precision (weak, slow automation impedance); the LMI "
        "index reported there is the certified lower bound", unit="rad/(s N m)"))
    rc, check = _critical_ratio_check(cfg, ratios, qd["sweep_trail"])
    if check is not None:
        s_q.checks.append(check)
    qd["rho_crit"] = rc
    s_q.data.update(qd)
    s_q.figures.append((fig_ratio(out, qd), CAPTION_RATIO))
    return s_q


def _energy_specs(cfg: Config, results: Results, L: float
                  ) -> list[tuple[str, str, float | None, float, float, str, str]]:
    """(road torque, mode, limit, amplitude, ω, kind, title) of the energy-balance runs."""
    wt = results[("hand", "assistive", "trail")]
    w_wit = wt.witness[0] if wt.witness is not None else wt.sweep.w_min
    # the strongest linear witness when the automation impedance vanishes (saturated limit)
    sw0 = port_sweep(_hand_port(_params(cfg, "trail"), cfg, 1e-3), 5000)
    return [
        ("none", "neutral", L, 3.0, 5.0, "proof",
         "road none, neutral, limit {L} N·m, τ = 3 N·m at 5 rad/s (saturating)"),
        ("trail", "assistive", L, 0.05, w_wit, "witness",
         "road trail, assistive, limit {L} N·m, τ = 0.05 N·m at the linear witness "
         "ω = {w:.3g} rad/s (below the limit)"),
        ("trail", "neutral", L, 3.0, sw0.w_min, "open",
         "road trail, neutral (linearly passive), limit {L} N·m, τ = 3 N·m at "
         "ω = {w:.3g} rad/s (saturating)"),
        ("trail", "neutral", None, 3.0, sw0.w_min, "lmi",
         "road trail, neutral, no limit, τ = 3 N·m at ω = {w:.3g} rad/s (linear reference)"),
    ]


def _energy_check(name: str, kind: str, run: dict[str, Any], T: float, w: float, lin: float,
                  ierr: float, wmin: float, sat: bool, res: str,
                  st: PassivitySettings) -> Check:
    """The check of one energy run: the proof, the witness, or a finding."""
    if kind == "proof":
        later = run["t"] > 0.05 * T
        gap = float(np.max(run["E"][later] - run["W"][later]))
        tol = 10 * ierr + 1e-9
        return Check(
            f"{name}: stored energy never exceeds the supplied energy",
            gap, tol, gap <= tol and wmin >= -tol,
            f"max over t > {0.05 * T:.2g} s of E − W = {gap:.3g} J (≤ 0 by the proof; "
            f"tolerance 10 × the integration error {ierr:.1g} J); dissipated by T: "
            f"{run['W'][-1] - run['E'][-1]:.4g} J; min W = {wmin:.3g} J; saturated: {sat}",
            unit="J")
    if kind == "witness":
        per = 2 * math.pi / w
        k = max(1, int(st.energy_periods // 2))
        dW = float(run["W"][-1] - np.interp(T - k * per, run["t"], run["W"]))
        dlin = lin * k * per / T
        rel = abs(dW - dlin) / abs(dlin)
        return Check(
            f"{name}: W(T) < 0 and the steady power matches the linear witness", rel, 0.1,
            wmin < -10 * ierr and rel <= 0.1,
            f"over the last {k} period(s) ΔW = {dW * 1e3:.4g} mJ vs ½a²Re G(jω)·{k}·2π/ω = "
            f"{dlin * 1e3:.4g} mJ; W(T) = {run['W'][-1] * 1e3:.4g} mJ (with the start-up "
            "transient); the limit is never reached, so the linear witness carries over: "
            "the limit cannot restore passivity")
    return Check(f"{name}: min W(t)", wmin * 1e3, "finding", True,
                 res + f"; integration error {ierr:.1g} J; saturated: {sat}", unit="mJ",
                 finding=True)


def _section_torque_limit(cfg: Config, st: PassivitySettings, results: Results,
                          out: Path) -> Section:
    """Section 4: the motor torque limit, energy-balance runs in the nonlinear simulator."""
    L = st.torque_limit
    s_t = Section("The motor torque limit: what is proven and what is only simulated",
                  intro=INTRO_TORQUE_LIMIT.format(L=L))
    runs = []
    table = Table(["road torque", "mode", "limit [N·m]", "τ amplitude [N·m]", "ω [rad/s]",
                   "T [s]", "min_t W(t) [mJ]", "W(T) [mJ]", "linear ½a²Re G(jω)·T [mJ]",
                   "integration error [mJ]", "max |τ_M| [N·m]", "saturated", "result"])
    for rt, mode, lim, amp, w, kind, title in _energy_specs(cfg, results, L):
        c = cfg.with_values({"plant.road_torque": rt, "plant.tyre": "linear",
                             "plant.motor_torque_limit": "none" if lim is None else lim})
        p = PlantParams.from_config(c)
        z = Impedances.for_mode(c, mode)
        T = st.energy_periods * 2 * math.pi / w
        run = hand_energy_run(p, z, amp, w, T)
        coarse = hand_energy_run(p, z, amp, w, T, rtol=1e-8, atol=1e-10)
        ierr = float(np.max(np.abs(np.interp(run["t"], coarse["t"], coarse["W"]) - run["W"])))
        lin = 0.5 * amp**2 * float(port_system(p, z, "hand").response(np.array([w])).real[0]) * T
        run["title"] = title.format(L=lim, w=w)
        if rt == "none":
            run["E"] = saturated_storage(p, z, run["x"])
        runs.append(run)
        wmin = float(np.min(run["W"]))
        sat = bool(lim is not None and np.max(np.abs(run["tau_M"])) >= lim * (1 - 1e-9))
        if wmin < -10 * ierr - 1e-9:
            res = "W < 0: not passive (numerical counterexample)"
        else:
            res = {"proof": "W ≥ 0, consistent with the proof", "lmi": "W ≥ 0, consistent "
                   "with the LMI verdict"}.get(kind, "W ≥ 0 on this run (no proof)")
        table.rows.append([rt, mode, _fmt(lim, "g"), f"{amp:g}", f"{w:.4g}", f"{T:.3g}",
                           f"{wmin * 1e3:.4g}", f"{run['W'][-1] * 1e3:.4g}", f"{lin * 1e3:.4g}",
                           f"{ierr * 1e3:.1g}", f"{np.max(np.abs(run['tau_M'])):.3g}", str(sat),
                           res])
        name = f"{rt}/{mode}, limit {_fmt(lim, 'g')} N·m, τ = {amp:g} N·m at {w:.3g} rad/s"
        s_t.checks.append(_energy_check(name, kind, run, T, w, lin, ierr, wmin, sat, res, st))
    s_t.tables.append(table)
    s_t.data["energy_runs"] = [{"title": r["title"], "min_W": float(np.min(r["W"])),
                                "W_end": float(r["W"][-1])} for r in runs]
    s_t.figures.append((fig_energy(out, runs), CAPTION_ENERGY))
    return s_t


# ------------------------------------------------------------------ report
def passivity_report(cfg: Config, out: str | Path, settings: PassivitySettings | None = None,
                     quiet: bool = True) -> tuple[bool, list[Section], dict[str, Any]]:
    """Compute every passivity result, write ``passivity.md``/``.json`` and figures.

    Parameters
    ----------
    cfg
        The configuration.
    out
        Output directory (created).
    settings
        Report sizes (default :class:`PassivitySettings`).
    quiet
        No progress lines on stderr.

    Returns
    -------
    (all checks passed, sections, meta)
    """
    st = settings or PassivitySettings()
    out, t0, log = begin_report("passivity", out, quiet)

    log("ports and LMIs...")
    results = port_results(cfg)
    secs = [_section_realizations(results), _section_verdicts(results, out)]
    log("index vs impedance ratio...")
    secs.append(_section_ratio(cfg, st, out))
    log("torque limit: energy-balance runs...")
    secs.append(_section_torque_limit(cfg, st, results, out))
    return finish_report(out, TITLE, secs, t0, "passivity", delta=DELTA)


def passivity_command(cfg: Config, args: argparse.Namespace) -> int:
    """``hsc-verify passivity --out DIR``: 0 when every check passes, else 1."""
    quiet = bool(getattr(args, "quiet", False))
    return report_exit("passivity", passivity_report(cfg, args.out, quiet=quiet), args.out, quiet)
