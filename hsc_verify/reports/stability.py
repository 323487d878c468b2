"""The stability report: the closed loop's certificates as Markdown, JSON and figures.

The numbers come from :mod:`hsc_verify.analysis.stability` (the loop, its
Lyapunov certificates, the simulated decay runs and the plant's poles);
this module turns them into the five sections of ``stability.md`` (one
``_section_<topic>`` function each, their introductions as module-level
constants), draws the figures and provides ``hsc-verify stability``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..analysis.stability import (
    GRID_FLAT_ATOL,
    LYAP_BACKWARD_TOL,
    PROPAGATION_RTOL,
    ClosedLoop,
    DecayRun,
    LyapunovCertificate,
    block_matrices,
    closed_loop,
    plant_poles,
    rate_tolerance,
    simulate_decay,
)
from ..analysis.verdicts import StabilityVerdict
from ..config import Config
from ..params import MODES, Weights
from ..plant.linear import STATES
from ..sim import Setup
from ._report import Check, Section, Table, begin_report, finish_report, report_exit
from .stability_figures import fig_decay, fig_poles, fig_speed_ratio, fig_weight_maps

if TYPE_CHECKING:
    import argparse

__all__ = ["StabilitySettings", "stability_command", "stability_report"]

#: Title of ``stability.md``.
TITLE = "Closed-loop stability of the unbounded Nash MPC"

INTRO_CONSTRUCTION = (
    "Without bounds the Nash law is U* = M⁻¹(coef ⊙ A σG) + K_full x0 with "
    "K_full = −M⁻¹ G'Φ; the first moves θ_H = U*[0], θ_A = U*[N_c] are held for one "
    "update (mpc.dt) while the ZOH plant steps at mpc.sim_dt. Sampled at the updates: "
    "x⁺ = (A_blk + B_blk K) x + reference terms, A_blk = Ad_sim^spu, "
    "B_blk = Σ_{{i<spu}} Ad_sim^i Bd_sim[:, θ_H, θ_A]. The weights used in the tables are "
    "the configuration's (w_HR = {w_hr:g}, w_AR = {w_ar:g}, convention w_L = 1 − w_R). "
    "The analysis removes the intent bounds (mpc.theta_max = none); with bounds the law "
    "equals this one wherever no bound is active, so the verdicts are also the bounded "
    "loop's local verdicts around the straight-ahead equilibrium.")

INTRO_VERDICTS = (
    "Each row: ρ(A_cl) per update; the Stein solution P of A'PA − P = −I (identity in the "
    "state's units), re-checked with numpy (P ≻ 0 and λ_max(A'PA − P) < 0 prove "
    "stability; an indefinite P with λ_max(A'PA − P) < 0 proves instability, and the "
    "count of its negative eigenvalues must equal the count of |λ| > 1); the residual "
    "|A'PA − P + Q|/|Q| and the backward error |A'PA − P + Q|/(|A'PA| + |P| + |Q|) (the "
    "first grows with |P| ~ 1/(1 − ρ²) near the unit circle; the second is the solver's "
    "accuracy); and a run of the real closed-loop code "
    "(hsc_verify.sim.engine.run, exact solver, linear ZOH plant, mpc.theta_max = none, "
    "paths moved out of reach so the references are 0) from x0 = "
    "{x0} (units of the states; y0 = {y0} m). The run's states at the "
    "updates must equal A_cl^k x0 (same law, rounding only), and its growth rate (a "
    "least-squares fit of log|x_k|² with the dominant pair's ripple harmonics, after the "
    "transient) must match ρ. `rate bound` is the certified bound sqrt(1 − λ_min(Q,P)) "
    "on the P-norm's decay per update (loose with Q = I).")

INTRO_WEIGHTS = (
    "Top row: the convention grid (w_HR, w_AR) ∈ [0, 1]² "
    "({n}×{n}) per mode. Under the convention q_i = w_iR + "
    "w_iL = 1, so the potential Hessian M = G'G + diag(N_p/N_c · w_iθ/q_i I) and G'Φ do "
    "not depend on (w_HR, w_AR): the weights enter only the reference term coef ⊙ AσG, "
    "and the spectral radius is the same at every grid point (checked below). Bottom row: "
    "what does move it — the effort weights w_Hθ, w_Aθ (0.01…100, "
    "{m}×{m} log grid, the configuration's w_HR, w_AR): the "
    "larger both efforts, the weaker the feedback and the closer ρ to 1 (the open-loop "
    "plant's integrators). Every grid point also has its Lyapunov "
    "certificate computed and checked against its eigenvalues.")

INTRO_SPEED_RATIO = (
    "v_x ∈ [{speeds[0]:g}, {speeds[1]:g}] m/s ({speeds[2]} points) × "
    "ρ_z = k_A/k_H ∈ [{ratios[0]:g}, {ratios[1]:g}] ({ratios[2]} points, "
    "log), both road-torque models, the configuration's weights. Each point rebuilds "
    "the plant, the prediction and the gain; each has its Lyapunov certificate.")

INTRO_POLES = (
    "Continuous poles of the linear plant (8 states) for z_A = ρ_z z_H, ρ_z ∈ "
    "[{ratios[0]:g}, {ratios[1]:g}], with and without the trail road torque. Two "
    "poles sit at s = 0 for every ρ_z: the yaw angle ψ and the lateral position y are "
    "pure integrators, which is why the open-loop plant is only marginally stable and the "
    "controller's y feedback is needed.")

CAPTION_DECAY = (
    "Simulated runs of the real closed loop (hsc_verify.sim.engine.run, "
    "exact solver, no bounds, zero references) from x0: |x_k| at the "
    "updates against the predicted rate ρ^k. Left: the stable default "
    "and trail loops; right: paper_literal (0.2 s preview), whose "
    "dominant pair lies just outside the unit circle.")

CAPTION_WEIGHTS = (
    "Spectral radius of the unbounded Nash closed loop per mode. Top: "
    "over the convention weights (w_HR, w_AR) — constant, because the "
    "feedback gain does not depend on them; bottom: over the effort "
    "weights (w_Hθ, w_Aθ).")

CAPTION_SPEED_RATIO = (
    "Spectral radius per update over speed and impedance ratio (left: no "
    "road torque; middle: trail road torque; right: cuts at fixed speed). "
    "Slower driving (less lateral authority per intent) and the trail's "
    "aligning torque both push ρ towards 1; every point stays stable.")

CAPTION_POLES = (
    "Plant poles against the impedance ratio (colour log10 ρ_z; circles: "
    "no road torque, crosses: trail). Left: all, with the torsion-bar "
    "pair near ±426j; middle: zoom; right: each pole's decay rate −Re s "
    "vs ρ_z (symlog).")


@dataclass
class StabilitySettings:
    """Grid sizes and run lengths of the stability report.

    Attributes
    ----------
    weight_grid, effort_grid
        Points per axis of the (w_HR, w_AR) and the (w_Hθ, w_Aθ) maps.
    speeds
        (start, end, points) of the speed sweep, m/s.
    ratios
        (start, end, points) of the impedance-ratio sweep (log-spaced).
    decay_duration, literal_duration
        Simulated time of the decay runs (default timing, paper_literal), s.
    x0
        Initial state of the decay runs (units of the plant states).
    pole_points
        Impedance ratios of the pole-locus figure.
    """

    weight_grid: int = 11
    effort_grid: int = 15
    speeds: tuple[float, float, int] = (5.0, 40.0, 15)
    ratios: tuple[float, float, int] = (0.05, 20.0, 17)
    decay_duration: float = 30.0
    literal_duration: float = 60.0
    x0: tuple[float, ...] = (0.1, 0.0, 0.1, 0.0, 0.0, 0.0, 0.02, 1.0)
    pole_points: int = 200


# ---------------------------------------------------------------- sections
def _section_construction(cfg0: Config, w_hr0: float, w_ar0: float) -> Section:
    """Section 1: the held-input blocks against one ZOH step, and the y feedback."""
    s_con = Section("Construction of the exact closed loop",
                    intro=INTRO_CONSTRUCTION.format(w_hr=w_hr0, w_ar=w_ar0))
    base = Setup.build(cfg0, "neutral")
    A_blk, B_blk = block_matrices(base.plant, base.mpc.sim_dt, base.mpc.steps_per_update)
    one = base.plant.discrete(base.mpc.dt)
    Ad_u, Bd_u = one.Ad, one.Bd
    e_blk = max(float(np.max(np.abs(A_blk - Ad_u)) / np.max(np.abs(Ad_u))),
                float(np.max(np.abs(B_blk - Bd_u[:, :2])) / np.max(np.abs(Bd_u[:, :2]))))
    s_con.checks.append(Check("A_blk, B_blk vs one ZOH step at mpc.dt (relative)", e_blk,
                              1e-10, e_blk <= 1e-10,
                              "10 products at sim_dt = one expm at dt: rounding only"))
    ol = np.sort(np.abs(np.linalg.eigvals(A_blk)))[::-1]
    cl0 = closed_loop(base, base.human(w_hr0), base.automation(w_ar0))
    iy, ipsi = STATES.index("y"), STATES.index("psi")
    ky = float(np.max(np.abs(cl0.K[:, iy])))
    s_con.checks.append(Check(
        "y feeds back: max |K[:, y]| (neutral)", ky, "> 0", ky > 0,
        f"K[:, y] = {cl0.K[:, iy].round(4).tolist()} rad/m, K[:, ψ] = "
        f"{cl0.K[:, ipsi].round(3).tolist()} rad/rad; open-loop |λ(A_blk)| has "
        f"{int(np.sum(np.isclose(ol, 1.0, atol=1e-12)))} eigenvalues at 1 (ψ, y integrators), "
        f"the closed loop's largest is {cl0.spectral_radius:.5f}", unit="rad/m"))
    s_con.data["K_neutral"] = cl0.K
    s_con.data["state_order"] = list(STATES)
    s_con.data["open_loop_moduli"] = ol
    s_con.tables.append(Table(["state", *STATES], [
        [f"K row {name} (neutral)", *(f"{v:.3g}" for v in row)]
        for name, row in zip(("θ_H", "θ_A"), cl0.K, strict=True)]))
    return s_con


def _decay_cases(cfg0: Config, st: StabilitySettings) -> list[tuple[str, Config, str, float]]:
    """(label, configuration, mode, duration) of the verdict table's rows."""
    from ..config import load_config

    cases: list[tuple[str, Config, str, float]] = []
    for mode in MODES:
        cases.append((f"default / {mode}", cfg0, mode, st.decay_duration))
    cfg_trail = cfg0.with_values({"plant.road_torque": "trail"})
    for mode in MODES:
        cases.append((f"trail / {mode}", cfg_trail, mode, st.decay_duration))
    pl = load_config("paper_literal")
    lit = cfg0.with_values({"mpc.dt": pl["mpc.dt"], "mpc.sim_dt": pl["mpc.sim_dt"]})
    for mode in MODES:
        cases.append((f"paper_literal / {mode}", lit, mode, st.literal_duration))
    return cases


def _verdict_row(label: str, dt: float, cl: ClosedLoop, cert: LyapunovCertificate,
                 dec: DecayRun, lerr: float, ltol: float) -> list[str]:
    """One row of the verdict table (its cells)."""
    lam = cl.eigenvalues[0]
    stable = cert.verdict is StabilityVerdict.STABLE
    pe = (f"min {cert.P_eigs[0]:.3g}, max {cert.P_eigs[-1]:.3g}" if stable
          else "negative: " + ", ".join(f"{v:.3g}" for v in cert.P_eigs[cert.P_eigs < 0])
          + f"; max {cert.P_eigs[-1]:.3g}")
    return [label, f"{dt:g}", f"{cert.spectral_radius:.7f}",
            f"{abs(lam):.7f}∠{np.angle(lam):.4g} rad", f"**{cert.verdict}**", pe,
            f"{cert.decrease_max_eig:.3g}", f"{cert.residual:.2g}", f"{cert.backward_error:.2g}",
            f"{dec.rate:.7f}", f"{lerr:.2g} / {ltol:.2g}", f"{dec.propagation_error:.2g}",
            f"{cert.rate_bound:.6f}" if stable else "—"]


def _verdict_checks(label: str, cert: LyapunovCertificate, dec: DecayRun, lerr: float,
                    ltol: float) -> list[Check]:
    """The three checks of one verdict row: certificate, propagation, rate."""
    same_side = (dec.rate < 1) == (cert.spectral_radius < 1)
    return [
        Check(f"{label}: Lyapunov verdict agrees with ρ = {cert.spectral_radius:.6f}",
              cert.backward_error, LYAP_BACKWARD_TOL,
              cert.agrees and cert.backward_error <= LYAP_BACKWARD_TOL,
              cert.summary() + f" (relative to |Q|); n_neg(P) = {cert.n_negative}, "
              f"#|λ|>1 = {cert.n_unstable}; measured: backward error"),
        Check(f"{label}: simulated run = A_cl^k x0 (relative)", dec.propagation_error,
              PROPAGATION_RTOL, dec.propagation_error <= PROPAGATION_RTOL,
              f"{dec.norms.size} updates; the run's max KKT residual {dec.max_kkt:.1e} rad"),
        Check(f"{label}: simulated rate vs ρ (|log r_sim − log ρ|)", lerr, ltol,
              lerr <= ltol and same_side,
              f"simulated {dec.rate:.8f} per update, predicted {cert.spectral_radius:.8f}; "
              f"{'both' if same_side else 'NOT both'} on the same side of 1"),
    ]


def _section_verdicts(cfg0: Config, st: StabilitySettings, w_hr0: float, w_ar0: float,
                      out: Path) -> Section:
    """Section 2: the verdict table with certificates and simulated runs."""
    iy = STATES.index("y")
    s_ver = Section("Verdicts: spectral radius, Lyapunov certificate, simulated run",
                    intro=INTRO_VERDICTS.format(x0=list(st.x0), y0=st.x0[iy]))
    x0 = np.asarray(st.x0, float)
    table = Table(["case", "dt [s]", "ρ(A_cl)", "dominant λ", "verdict", "P eigenvalues",
                   "λ_max(A'PA−P)", "‖A'PA−P+Q‖/‖Q‖", "backward error", "simulated rate",
                   "log-rate error / tol", "sim vs A_cl^k", "rate bound"])
    runs: list[dict[str, Any]] = []
    for label, c, mode, dur in _decay_cases(cfg0, st):
        su = Setup.build(c, mode)
        cl = closed_loop(su, su.human(w_hr0), su.automation(w_ar0))
        cert = cl.certificate()
        dec = simulate_decay(c, mode, x0, w_hr0, w_ar0, dur, cl)
        runs.append({"label": label, "cert": cert, "decay": dec, "cl": cl})
        lerr = abs(math.log(dec.rate) - math.log(cert.spectral_radius))
        ltol = rate_tolerance(cert.spectral_radius, dec.norms.size)
        table.rows.append(_verdict_row(label, su.mpc.dt, cl, cert, dec, lerr, ltol))
        s_ver.checks += _verdict_checks(label, cert, dec, lerr, ltol)
        s_ver.data[label] = {
            "spectral_radius": cert.spectral_radius, "verdict": cert.verdict,
            "eigenvalues_re": cl.eigenvalues.real, "eigenvalues_im": cl.eigenvalues.imag,
            "P_eigs": cert.P_eigs, "stein_residual": cert.residual,
            "stein_backward_error": cert.backward_error,
            "decrease_max_eig": cert.decrease_max_eig, "simulated_rate": dec.rate,
            "propagation_error": dec.propagation_error, "rate_bound": cert.rate_bound,
            "K": cl.K, "dt": su.mpc.dt}
    s_ver.tables.append(table)
    s_ver.figures.append((fig_decay(out, runs), CAPTION_DECAY))
    return s_ver


def _rho_grid(su: Setup, pairs: Callable[[float, float], tuple[Weights, Weights]],
              grid: np.ndarray, blk: tuple[np.ndarray, np.ndarray]
              ) -> tuple[np.ndarray, int, float]:
    """ρ over grid × grid with the weights ``pairs(a, b)``; (ρ, #agreeing, worst error)."""
    R = np.empty((grid.size, grid.size))
    n_ok, worst = 0, 0.0
    for i, a in enumerate(grid):
        for j, b in enumerate(grid):
            ce = closed_loop(su, *pairs(float(a), float(b)), blk).certificate()
            R[i, j] = ce.spectral_radius
            n_ok += ce.agrees and ce.backward_error <= LYAP_BACKWARD_TOL
            worst = max(worst, ce.backward_error)
    return R, n_ok, worst


def _section_weights(cfg0: Config, st: StabilitySettings, w_hr0: float, w_ar0: float,
                     out: Path) -> Section:
    """Section 3: the spectral radius over the convention and the effort weights."""
    s_w = Section("Spectral radius over the weights",
                  intro=INTRO_WEIGHTS.format(n=st.weight_grid, m=st.effort_grid))
    wgrid = np.linspace(0.0, 1.0, st.weight_grid)
    thgrid = np.geomspace(0.01, 100.0, st.effort_grid)
    grids: dict[str, Any] = {"w": wgrid, "w_theta": thgrid, "conv": {}, "effort": {}}
    n_ok = n_all = 0
    worst_res = 0.0
    for mode in MODES:
        su = Setup.build(cfg0, mode)
        blk = block_matrices(su.plant, su.mpc.sim_dt, su.mpc.steps_per_update)
        R, ok1, w1 = _rho_grid(su, lambda a, b, su=su: (su.human(a), su.automation(b)),
                               wgrid, blk)
        R2, ok2, w2 = _rho_grid(su, lambda a, b: (Weights.convention(w_hr0, a),
                                                  Weights.convention(w_ar0, b)), thgrid, blk)
        n_all += R.size + R2.size
        n_ok += ok1 + ok2
        worst_res = max(worst_res, w1, w2)
        grids["conv"][mode], grids["effort"][mode] = R, R2
        spread = float(np.max(R) - np.min(R))
        s_w.checks.append(Check(
            f"{mode}: spread of ρ over the convention grid", spread, GRID_FLAT_ATOL,
            spread <= GRID_FLAT_ATOL, f"ρ = {np.mean(R):.7f} everywhere; effort grid: "
            f"ρ ∈ [{np.min(R2):.5f}, {np.max(R2):.5f}]"))
    s_w.checks.append(Check(
        "grid points whose Lyapunov verdict agrees with the eigenvalues",
        float(n_ok), f"{n_all}", n_ok == n_all,
        f"worst Stein backward error {worst_res:.2g} (tolerance {LYAP_BACKWARD_TOL:g})"))
    s_w.data["grids"] = {"w": wgrid, "w_theta": thgrid,
                         "conv": {m: grids["conv"][m] for m in MODES},
                         "effort": {m: grids["effort"][m] for m in MODES}}
    s_w.figures.append((fig_weight_maps(out, grids), CAPTION_WEIGHTS))
    return s_w


def _section_speed_ratio(cfg0: Config, st: StabilitySettings, w_hr0: float, w_ar0: float,
                         out: Path) -> Section:
    """Section 4: the spectral radius over speed and impedance ratio."""
    s_s = Section("Spectral radius over speed and impedance ratio",
                  intro=INTRO_SPEED_RATIO.format(speeds=st.speeds, ratios=st.ratios))
    vs = np.linspace(*st.speeds[:2], int(st.speeds[2]))
    rs = np.geomspace(*st.ratios[:2], int(st.ratios[2]))
    sw: dict[str, Any] = {"v": vs, "ratio": rs}
    for rt in ("none", "trail"):
        R = np.empty((vs.size, rs.size))
        ok = 0
        wr = 0.0
        for i, v in enumerate(vs):
            for j, r in enumerate(rs):
                c = cfg0.with_values({"plant.v_x": float(v), "modes.neutral": float(r),
                                      "plant.road_torque": rt})
                su = Setup.build(c, "neutral")
                ce = closed_loop(su, su.human(w_hr0), su.automation(w_ar0)).certificate()
                R[i, j] = ce.spectral_radius
                ok += ce.agrees and ce.backward_error <= LYAP_BACKWARD_TOL
                wr = max(wr, ce.backward_error)
        sw[rt] = R
        ib = np.unravel_index(np.argmax(R), R.shape)
        s_s.checks.append(Check(
            f"road torque {rt}: Lyapunov verdicts agree with ρ on every point", float(ok),
            f"{R.size}", ok == R.size,
            f"max ρ = {np.max(R):.5f} at v_x = {vs[ib[0]]:.1f} m/s, ρ_z = {rs[ib[1]]:.3g}; "
            f"min ρ = {np.min(R):.5f}; all stable: {bool(np.all(R < 1))}; worst backward error "
            f"{wr:.2g}"))
    s_s.data.update({"v_x": vs, "ratio": rs, "rho_none": sw["none"], "rho_trail": sw["trail"]})
    s_s.figures.append((fig_speed_ratio(out, sw), CAPTION_SPEED_RATIO))
    return s_s


def _section_poles(cfg0: Config, st: StabilitySettings, out: Path) -> Section:
    """Section 5: the plant's own poles against the impedance ratio."""
    s_p = Section("The plant's own poles against the impedance ratio",
                  intro=INTRO_POLES.format(ratios=st.ratios))
    ratios = np.geomspace(*st.ratios[:2], st.pole_points)
    poles = plant_poles(cfg0, ratios)
    for rt in ("none", "trail"):
        P = poles[rt]
        nz = int(np.sum(np.abs(P) < 1e-9, axis=1).min())
        mx = float(np.max(np.sort(P.real, axis=1)[:, :-2]))  # without the 2 integrators
        s_p.checks.append(Check(
            f"road torque {rt}: two integrator poles at 0 for every ρ_z, the rest in Re s < 0",
            mx, "< 0", nz >= 2 and mx < 0,
            f"max Re over the non-integrator poles {mx:.3g} 1/s; poles at 0 per point: ≥ {nz}",
            unit="1/s"))
    s_p.data.update({"ratios": ratios, "poles_none_re": poles["none"].real,
                     "poles_none_im": poles["none"].imag, "poles_trail_re": poles["trail"].real,
                     "poles_trail_im": poles["trail"].imag})
    s_p.figures.append((fig_poles(out, ratios, poles), CAPTION_POLES))
    return s_p


# ------------------------------------------------------------------ report
def stability_report(cfg: Config, out: str | Path, settings: StabilitySettings | None = None,
                     quiet: bool = True) -> tuple[bool, list[Section], dict[str, Any]]:
    """Compute every stability result, write ``stability.md``/``.json`` and figures.

    Parameters
    ----------
    cfg
        The configuration (the intent bounds are removed for the analysis).
    out
        Output directory (created).
    settings
        Grid sizes and run lengths (default :class:`StabilitySettings`).
    quiet
        No progress lines on stderr.

    Returns
    -------
    (all checks passed, sections, meta)
    """
    st = settings or StabilitySettings()
    out, t0, log = begin_report("stability", out, quiet)

    cfg0 = cfg.with_values({"mpc.theta_max": "none"})
    w_hr0, w_ar0 = cfg["human.w_R"], cfg["automation.w_R"]
    log("closed-loop matrices...")
    secs = [_section_construction(cfg0, w_hr0, w_ar0)]
    log("verdicts, Lyapunov certificates and simulated runs...")
    secs.append(_section_verdicts(cfg0, st, w_hr0, w_ar0, out))
    log("weight maps...")
    secs.append(_section_weights(cfg0, st, w_hr0, w_ar0, out))
    log("speed x impedance-ratio sweep...")
    secs.append(_section_speed_ratio(cfg0, st, w_hr0, w_ar0, out))
    log("plant poles...")
    secs.append(_section_poles(cfg0, st, out))
    return finish_report(out, TITLE, secs, t0, "stability", w_HR=w_hr0, w_AR=w_ar0)


def stability_command(cfg: Config, args: argparse.Namespace) -> int:
    """``hsc-verify stability --out DIR``: 0 when every check passes, else 1."""
    quiet = bool(getattr(args, "quiet", False))
    return report_exit("stability", stability_report(cfg, args.out, quiet=quiet), args.out, quiet)
