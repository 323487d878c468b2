"""The estimation report: the automation's observer and intent filter, checked.

estimation.md, "Report" and "What must be verified". ``hsc-verify estimation
--out DIR`` writes ``estimation.md``, ``estimation.json`` and the figures. The
JSON holds, per mode under ``modes.<mode>``, ``process_noise`` (Q_d, 9 × 9),
``measurement_noise`` (R, 6 × 6) and ``steady_state_gain`` (K, 9 × 6), then
the measured figures of every check; the checks themselves are in
``sections`` as in every report of the package.

The runs are in :mod:`hsc_verify.studies.estimation` (one task each, on
the sweep engine's backend), the figures in
:mod:`hsc_verify.reports.estimation_figures`, the numerical helpers in
:mod:`hsc_verify.estimate.consistency`.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..config import Config
from ..estimate.consistency import average_test, coverage
from ..estimate.sensors import SENSORS
from ..estimate.state import AUG_STATES, NA
from ..studies.estimation import (
    CalibrationRun,
    ConsistencyRun,
    EstimationSettings,
    FilterModel,
    MatchedRuns,
    execute_tasks,
)
from ..util.atomic import atomic_write_text
from ..util.jsonable import jsonable
from ._report import (
    Check,
    Section,
    Table,
    begin_report,
    executor_options,
    finish_report,
    report_exit,
)
from .estimation_figures import fig_belief, fig_consistency, fig_traces

if TYPE_CHECKING:
    import argparse

__all__ = ["EstimationSettings", "estimation_command", "estimation_report"]

#: Title of ``estimation.md``.
TITLE = "State and intent estimation: the automation's observer, checked"

#: filterpy's iterated gain against the DARE gain (estimation.md: 1e-6 relative).
GAIN_RTOL = 1e-6
#: Two DARE solvers (scipy's Schur method, doubling; or python-control on scipy).
DARE_RTOL = 1e-9
#: UKF against KF, scaled by the KF's standard deviations: the first 100 steps
#: (the torque sensor shrinks the twist's variance ~1e6-fold and the UKF's
#: P - K S K' loses those digits; the KF uses Joseph's form), then the rest.
UKF_EARLY_TOL, UKF_LATE_TOL = 1e-6, 1e-8
#: The observer's NEES against e' P^-1 e with the replayed covariance recursion, in
#: units of the form's rounding scale |e|'|P^-1||e| (measured ~2e-16).
REPLAY_RTOL = 1e-12
#: The observer's batched estimates against filterpy's filter step by step.
REFILTER_RTOL = 1e-9
#: Calibration: the final 95 % interval must hold the truth this often.
COVERAGE_TARGET = 0.90
#: Fraction of decisions whose best-hypothesis NIS must lie in its 95 % band
#: (95 % expected when the likelihood is consistent; our margin for 0.95).
NIS_IN_BAND_MIN = 0.90
#: Window replay of the true hypothesis against the engine's tau_T, N m.
WINDOW_ATOL = 1e-10

INTRO_MODEL = (
    "The automation's Kalman filter runs at the plant step mpc.sim_dt = {dt:g} s on the "
    "plant's exact ZOH model augmented with the human's applied intent angle θ_H: "
    "z = [{states}] (9 states). Readings, in this order: [{sensors}] with "
    "R = diag(σ²). Process noise: white noise of density q_column = {qc:g} rad²/s³ on "
    "ω̇_SW and ω̇_S, discretised exactly by Van Loan's matrix exponential (Q_d), and "
    "θ_H's model estimation.theta_H_model = {model}: {model_text} Initial covariance: "
    "p0 = {p0:g} on the plant state (the filter starts at the true initial state), "
    "p0_theta_H = {p0h} rad² on θ_H. `estimation.json` holds, per mode, `process_noise` "
    "(Q_d), `process_noise_jump` (the jump's covariance, or null), `measurement_noise` "
    "(R) and `steady_state_gain` (the converged gain K of x̂⁺ = x̂⁻ + K (m − H x̂⁻), the "
    "DARE's (at a jump step with jumps), which filterpy's recursion reaches to rounding "
    "below).")

#: theta_H's process model in the filter-model intro, per estimation.theta_H_model.
MODEL_TEXT = {
    "jump": (
        "θ_H is the human's MPC move, held between game updates; at the first plant step of "
        "each update (every {p} steps) it jumps by a zero-mean jump of variance "
        "q_θH·mpc.dt = {qh:g} rad²/s × {T:g} s, added before that step as the new move is "
        "(Q_k = Q_d + s² F e e' F' there, Q_d elsewhere). The defaults come from the "
        "model of what θ_H is, measured (the closed-loop section's table): q_column is the "
        "column model's error, 0 here (the filter's model is the linear plant's exact "
        "ZOH; 1e-12 is the key's floor), q_θH = E[Δθ_H²]/mpc.dt the mean squared jump "
        "per update over the update period, and p0_theta_H = θ_max²/3 the variance of a "
        "first move anywhere in [−θ_max, θ_max]. The spec's q_column = 1e-2 and "
        "q_θH = 1 rad²/s made the filter pessimistic (NEES 5.1–7.2 below the band)."),
    "random_walk": (
        "white noise of intensity q_θH = {qh:g} rad²/s on θ̇_H at every plant step "
        "(estimation.md's random walk)."),
}

INTRO_GAIN = (
    "Four routes to the steady-state gain. (1) filterpy's KalmanFilter — the one in the "
    "loop — stepped from P₀ = diag(p0, …, p0, p0_theta_H) (estimation.p0 = {p0:g}, "
    "estimation.p0_theta_H = {p0h}) until its gain changes by "
    "< 1e-13 relative per 1000 steps; its slowest pole is ≈ 0.9995 per step, so this "
    "takes ~25 000 steps. (2) scipy's `solve_discrete_are` (Schur method) on the dual "
    "pair (F', H'), K = P H'(H P H' + R)⁻¹: the reference, `AugmentedModel.steady_state`. "
    "(3) A structure-preserving doubling (SDA) solver of the same DARE "
    "(hsc_verify.estimate.consistency.dare_doubling): independent of scipy and of the "
    "recursion. (4) python-control `dlqe`: it is NOT independent — without slycot "
    "(not installed here) python-control's `dare` calls the same scipy "
    "`solve_discrete_are`; it checks the dual-problem bookkeeping only (its L is the "
    "predictor gain F K). Relative differences are max|ΔK| / max|K|.{jump}")

#: The steady state with theta_H's jumps: a periodic gain, the lifted model's DARE.
GAIN_JUMP = (
    " With θ_H's jumps the gain is periodic (period {p} plant steps): the steady state "
    "is that of the model lifted over one period (AugmentedModel.lifted: from a jump "
    "step's prior to the next's, the {p} readings stacked; its process and reading "
    "noises are correlated), solved by scipy's DARE with the cross-covariance (2); the "
    "doubling (3) and dlqe (4) solve the same DARE decorrelated (A = F_L − S R_L⁻¹ H_L, "
    "W = Q_L − S R_L⁻¹ S', python-control's dlqe takes no cross term); K and P are "
    "those of a jump step, filterpy's recursion (1) is read at its jump steps, and dlqe's "
    "L is the lifted predictor gain A P C'(C P C' + V)⁻¹; the filter model's ρ is the "
    "per-step spectral radius of the period's error map.")

INTRO_UKF = (
    "A filterpy UnscentedKalmanFilter on the same linear model (sigma points of Van der "
    "Merwe with α = 1, β = 0, κ = 0: the 2n points z ± columns of √(nP), weights "
    "1/(2n); the unscented transform is exact for a linear map) runs beside the KF on "
    "{n} steps of data drawn from the model, from the same P₀. Differences are scaled "
    "by the KF's standard deviations: |Δx̂_i| / √P_ii and |ΔP_ij| / √(P_ii P_jj).")

INTRO_MATCHED = (
    "Reference: the filter on data drawn from its own model (the truth driven by Q_d, "
    "readings with R, θ_A = 0.2 sin(0.005 k) rad), {runs} runs of {steps} plant steps per "
    "mode, the truth starting from N(0, P₀) with P₀ = 1e-12·I (filter and truth agree "
    "on the start). NEES: the closed loop's statistic and band below (per-run time "
    "averages, averaged over the M runs, band χ²(9M)/M). NIS: the average over runs and "
    "time against the tight white-innovation band χ²(6MK)/(MK). Here the tests must hold "
    "(each is a 95 % test, so a failure 1 time in 20 is expected by design; the seeds "
    "are fixed, so the outcome is reproducible): they check the test machinery and the "
    "filter algebra together.")

#: Detail of a NEES outside its band: what each side means.
PESSIMISTIC = ("the filter is pessimistic (NEES below the band: P larger than the errors, "
               "see the per-state table). ")
OVERCONFIDENT = "the filter is overconfident (NEES above the band). "

INTRO_CONSISTENCY = (
    "The closed loop with the observer: the Fig. 10 case (w_HR = {w_hr:g}, w_AR = "
    "{w_ar:g}, fixed policy, exact solver, linear plant), sensors' noise on, "
    "estimation.automation_game = {game}, the automation's MPC using x̂ (certainty "
    "equivalence); {M} seeds per mode (sensors.seed = 0..{last}). The truth of θ_H is "
    "the human's applied (held) intent. Statistic: for each run m the time average "
    "ε̄_m = (1/K) Σ_k ε_mk over all K = {K} plant steps; the test statistic is "
    "ε̄ = (1/M) Σ_m ε̄_m. Bounds: Bar-Shalom's two-sided 95 % band of the average of M "
    "independent χ²(n) values, [χ²_0.025(Mn), χ²_0.975(Mn)] / M (n = 9 for the NEES of "
    "[x, θ_H], n = 6 for the NIS). Why M and not M·K: the errors of one run are "
    "strongly correlated in time (filter poles ≈ 0.9995 per step), and the average over "
    "correlated times has at most the variance of one time's ensemble average, so the "
    "M-run band is the valid (conservative) one; for the NIS, whose innovations are "
    "white if the filter is consistent, the tight band χ²(6MK)/(MK) is given too, as a "
    "finding. The observer's NEES is also recomputed here as e'P⁻¹e with the filter's "
    "covariance recursion replayed alone (it does not depend on the readings), compared "
    "in units of the form's rounding scale |e|'|P⁻¹||e| (P⁻¹ has entries ~1e10 of both "
    "signs where the torque sensor pins the twist, so the form cancels and two summation "
    "orders differ by ~1e-6 of the NEES itself). The last table gives the human's moves "
    "measured on these runs as a random walk, Σ Δθ_H² / duration (the jumps at the game "
    "updates: E[Δθ_H²]/mpc.dt), the derivation of estimation.q_theta_H's default: the "
    "mean over the three modes.")

INTRO_INTENT = (
    "Calibration of the intent filter: {n} closed-loop runs per mode with the infer "
    "policy (estimation.point = {point}; {ngrid} hypotheses), noise on, a true w_HR drawn "
    "uniformly on [0, 1] (numpy default_rng([{seed}, mode index])), sensors.seed = 1000 + "
    "run; the automation starts at w_AR = {w_ar0:g}. Coverage: the fraction of runs whose "
    "FINAL 95 % credible interval contains the true w_HR (target ≥ {target:.0%}; the "
    "Clopper–Pearson 95 % interval of the rate is given). NIS of the best hypothesis of "
    "each decision: Σ residual² / σ_τ² / n over the window's n = {nw} τ_T samples, scored "
    "at the window's best w_HR refined between grid points (IntentFilter.refined_best: "
    "the window replayed at the best grid hypothesis and its two neighbours, a parabola's "
    "vertex, replayed there; the residuals are piecewise quadratic in w_HR); consistent "
    "means n·NIS ~ χ²(n) (χ²(n − 1) at a fitted w_HR: the band moves by < 0.5 %, not "
    "used), so the band of one decision is [χ²_0.025(n), χ²_0.975(n)] / n, and 95 % of "
    "the decisions should lie inside. The last row, the "
    "belief-figure run of each mode (true w_HR = {bw:g}, a grid point), is not part of "
    "the calibration.")

NOTE_GRID = (
    "Note on the grid. The likelihood of a window is far narrower than the grid step "
    "1/(n − 1) of the {ngrid} hypotheses: a truth a fraction of a step away from the "
    "nearest hypothesis inflates that hypothesis' NIS (the previous report, with the "
    "spec's process noise and scored at the best grid point: median 1.25 within 0.1 step "
    "of a grid point, 4.72 beyond 0.3 step, "
    "37 % of the decisions in band), which the scoring at the refined best removes "
    "(median NIS per run {near:.3g} for the {n_near} runs whose truth lies within 0.1 "
    "step of a grid point, {far:.3g} for the {n_far} runs beyond 0.3 step; mean over all "
    "decisions {nis:.3g}), and {collapsed:.0%} of the final "
    "posteriors hold ≥ 99 % of their mass on one grid point. The credible interval of "
    "such a posterior is that point's cell shrunk to 95 % of its width "
    "(hsc_verify.estimate.intent.credible_interval), so the coverage measured here is "
    "mostly geometric: the truth lies in the central 95 % of its nearest point's cell "
    "with probability 0.95, less the runs where a truth near a cell edge went to the "
    "neighbour. The on-grid row is the same NIS with the truth on a grid point.")

INTRO_SWITCH = (
    "With estimation.enabled = false nothing changes (estimation.md): the default run "
    "and a run whose sensors' settings differ (noise on, another seed, other σ) but "
    "estimation stays off must be equal bit for bit, and carry no estimates. The window "
    "model is exact: with noise off, the true hypothesis replays an engine window's τ_T "
    "to rounding.")

READ_SOUND = (
    "The gains, the UKF twin, the observer's wiring and the model-matched reference all "
    "agree, so the filter algebra and the test machinery are sound. ")
READ_NEES = (
    "The closed-loop NEES lies below its band: the filter is pessimistic, the truth does "
    "not follow its noise model (the per-state table shows θ_H's squared error at "
    "{th_lo:.2f}–{th_hi:.2f} of its variance; with the spec's process noise, "
    "theta_H_model = random_walk, q_column = 1e-2, q_theta_H = 1, this is expected). ")
READ_GRID = (
    "The NIS of the intent filter's refined best hypothesis lies in its band in fewer "
    "decisions than required (the posterior collapses onto one grid point in "
    "{collapsed:.0%} of the runs; see the note in the calibration section).")

CAPTION_TRACES = (
    "One closed-loop run per mode (seed {seed}, w_HR = {w_hr:g}, w_AR = {w_ar:g}): the "
    "observer's estimate (colour, with its ±2σ band) against the truth (black dashed), "
    "and below each the estimation error with ±2σ, for the "
    "wheel angle θ_SW, the shaft angle θ_S, the lateral position y and the human's "
    "intent angle θ_H (which is not measured).")

CAPTION_BELIEF = (
    "The intent filter's belief over w_HR per decision (infer policy, true w_HR = {w:g}, "
    "seed {seed}): log posterior relative to each decision's best hypothesis (nats, "
    "clipped at −20; each column is the belief in force until the next decision, the "
    "first the uniform prior); blue dashed: the truth; orange: the automation's w_AR (set "
    "from the estimate at each decision); thin white: the 95 % credible interval. Bottom: "
    "zoom on the truth ± 0.06, where the grid's cells (step 0.01) show.")

CAPTION_CONSISTENCY = (
    "Per seed: the time-averaged NEES (9 dof) and NIS (6 dof) of the closed-loop runs "
    "(dots), their average over seeds (line) and the 95 % band of that average "
    "(shaded; Bar-Shalom, M runs); dotted: the dof.")


# ---------------------------------------------------------------- sections
def _section_model(cfg: Config, models: dict[str, FilterModel]) -> Section:
    """The filter model: Q_d and R per mode, and the filter's stability."""
    model = cfg["estimation.theta_H_model"]
    p = cfg["mpc.dt"] / cfg["mpc.sim_dt"]
    p0h = cfg["estimation.p0_theta_H"]
    s = Section("The filter model", intro=INTRO_MODEL.format(
        dt=cfg["mpc.sim_dt"], states=", ".join(AUG_STATES), sensors=", ".join(SENSORS),
        qc=cfg["estimation.q_column"], model=model, p0=cfg["estimation.p0"],
        p0h="p0" if p0h is None else f"{p0h:g}",
        model_text=MODEL_TEXT[model].format(p=round(p), qh=cfg["estimation.q_theta_H"],
                                            T=cfg["mpc.dt"])))
    table = Table(["mode", "diag Q_d", "diag of the jump's Q", "diag R", "ρ per step"])
    for mode, r in models.items():
        Q, R = np.asarray(r.Q), np.asarray(r.R)
        lam = float(np.linalg.eigvalsh(Q).min())
        s.checks.append(Check(f"{mode}: Q_d symmetric positive semi-definite", lam,
                              f"≥ −1e-15·{np.abs(Q).max():.2g}",
                              bool(np.allclose(Q, Q.T, rtol=0, atol=0)
                                   and lam >= -1e-15 * np.abs(Q).max()),
                              "min eigenvalue of Q_d"))
        if r.Q_jump is not None:
            Qk = Q + np.asarray(r.Q_jump)
            lam = float(np.linalg.eigvalsh(Qk).min())
            s.checks.append(Check(
                f"{mode}: a jump step's Q_d + s² F e e' F' symmetric positive semi-definite",
                lam, f"≥ −1e-15·{np.abs(Qk).max():.2g}",
                bool(np.array_equal(Qk, Qk.T) and lam >= -1e-15 * np.abs(Qk).max()),
                "min eigenvalue"))
        s.checks.append(Check(f"{mode}: the steady-state filter is stable",
                              r.filter_spectral_radius, "< 1", r.filter_spectral_radius < 1,
                              ("spectral radius of F − F K H" if r.Q_jump is None else
                               "spectral radius of the period's error map")
                              + f" per plant step: {r.filter_spectral_radius:.6f}"))
        Qj = "—" if r.Q_jump is None else ", ".join(f"{v:.2g}" for v in np.diag(r.Q_jump))
        table.rows.append([mode, ", ".join(f"{v:.2g}" for v in np.diag(Q)), Qj,
                           ", ".join(f"{v:.2g}" for v in np.diag(R)),
                           f"{r.filter_spectral_radius:.6f}"])
    s.tables.append(table)
    return s


def _section_gain(cfg: Config, models: dict[str, FilterModel]) -> Section:
    """The steady-state gain four ways."""
    s = Section("Steady-state gain: filterpy's recursion, scipy DARE, doubling, dlqe",
                intro=INTRO_GAIN.format(
                    p0=cfg["estimation.p0"],
                    p0h=("none (p0)" if cfg["estimation.p0_theta_H"] is None
                         else f"{cfg['estimation.p0_theta_H']:g}"),
                    jump="" if cfg["estimation.theta_H_model"] != "jump" else GAIN_JUMP.format(
                        p=round(cfg["mpc.dt"] / cfg["mpc.sim_dt"]))))
    for mode, r in models.items():
        s.checks += [
            Check(f"{mode}: filterpy KF gain after {r.filter_steps} steps vs scipy DARE",
                  r.rel_filter_dare, GAIN_RTOL, r.rel_filter_dare <= GAIN_RTOL,
                  "max abs ΔK / max abs K; last change per 1000 steps "
                  f"{r.filter_last_change:.1e}; "
                  f"prior covariance vs DARE P {r.rel_filter_P:.1e}"),
            Check(f"{mode}: doubling (SDA) DARE vs scipy DARE (independent solver)",
                  r.rel_sda_dare, DARE_RTOL, r.rel_sda_dare <= DARE_RTOL,
                  f"gain; P differs by {r.rel_sda_P:.1e}; {r.sda_iterations} doublings"),
            Check(f"{mode}: python-control dlqe vs scipy DARE (NOT independent)",
                  max(r.rel_dlqe_gain, r.rel_dlqe_P), DARE_RTOL,
                  max(r.rel_dlqe_gain, r.rel_dlqe_P) <= DARE_RTOL,
                  ("dlqe's L = F K and P" if r.Q_jump is None else
                   "dlqe's L and P on the decorrelated lifted DARE")
                  + "; same scipy solver underneath (no slycot), so this "
                  "checks the dual-problem bookkeeping, not the numbers"),
        ]
    return s


def _section_ukf(st: EstimationSettings, models: dict[str, FilterModel]) -> Section:
    """UKF against KF on the same linear model."""
    s = Section("A second implementation: filterpy UKF against the KF",
                intro=INTRO_UKF.format(n=st.ukf_steps))
    for mode, r in models.items():
        u = r.ukf
        early, late = max(u["mean_early"], u["cov_early"]), max(u["mean_late"], u["cov_late"])
        s.checks += [
            Check(f"{mode}: UKF vs KF, first {u['early']} steps", early, UKF_EARLY_TOL,
                  early <= UKF_EARLY_TOL,
                  f"mean {u['mean_early']:.1e}, covariance {u['cov_early']:.1e} (in σ units)"),
            Check(f"{mode}: UKF vs KF, steps {u['early']}–{u['steps']}", late, UKF_LATE_TOL,
                  late <= UKF_LATE_TOL,
                  f"mean {u['mean_late']:.1e}, covariance {u['cov_late']:.1e} (in σ units)"),
        ]
    return s


def _section_matched(st: EstimationSettings, matched: dict[str, MatchedRuns]) -> Section:
    """The consistency tests on data from the filter's own model (must hold)."""
    s = Section("Consistency on data from the filter's own model (reference)",
                intro=INTRO_MATCHED.format(runs=st.seeds if st.matched_runs is None
                                           else st.matched_runs, steps=st.matched_steps))
    for mode, r in matched.items():
        nees, nis = np.asarray(r.nees), np.asarray(r.nis)
        t_nees = average_test(nees, NA)
        t_nis = average_test(nis, 6, n=nis.size * r.steps)
        s.checks.append(Check(
            f"{mode}: time-averaged NEES over {nees.size} runs", t_nees.average,
            f"[{t_nees.lower:.3g}, {t_nees.upper:.3g}]", t_nees.inside,
            f"9 dof, the closed loop's statistic and band (M runs); per-run range "
            f"[{nees.min():.3g}, {nees.max():.3g}]"))
        s.checks.append(Check(
            f"{mode}: NIS over runs and time (white-innovation band)", t_nis.average,
            f"[{t_nis.lower:.4g}, {t_nis.upper:.4g}]", t_nis.inside,
            f"χ²({6 * t_nis.n}) / {t_nis.n} (6 dof)"))
        s.data[mode] = {"nees": t_nees.__dict__, "nis": t_nis.__dict__}
    return s


def _section_consistency(cfg: Config, st: EstimationSettings,
                         cons: dict[str, list[ConsistencyRun]], out: Path
                         ) -> tuple[Section, dict[str, Any]]:
    """Closed-loop NEES and NIS over the Monte Carlo seeds; figures (a) and (c)."""
    any_run = next(iter(cons.values()))[0]
    s = Section("Consistency of the state filter in the closed loop (Monte Carlo)",
                intro=INTRO_CONSISTENCY.format(
                    w_hr=st.w_hr, w_ar=st.w_ar, game=cfg["estimation.automation_game"],
                    M=st.seeds, last=st.seeds - 1, K=any_run.n))
    summary: dict[str, Any] = {}
    table = Table(["mode", *(f"e²/P ({n})" for n in AUG_STATES)], caption=(
        "Mean normalised squared error per state, e_i² / P_ii (1 when consistent; < 1: the "
        "filter is pessimistic about that state):"))
    for mode, runs in cons.items():
        nees = np.array([r.nees for r in runs])
        nis = np.array([r.nis for r in runs])
        K = runs[0].n
        t_nees, t_nis = average_test(nees, NA), average_test(nis, 6)
        t_white = average_test(nis, 6, n=len(runs) * K)
        rep = max(r.nees_replay_rel for r in runs)
        s.checks += [
            Check(f"{mode}: time-averaged NEES over {len(runs)} seeds", t_nees.average,
                  f"[{t_nees.lower:.3g}, {t_nees.upper:.3g}]", t_nees.inside,
                  (PESSIMISTIC if t_nees.average < t_nees.lower else
                   OVERCONFIDENT if t_nees.average > t_nees.upper else "")
                  + f"9 dof; per-seed range [{nees.min():.3g}, {nees.max():.3g}]; "
                  f"ratio to dof {t_nees.ratio:.3f}"),
            Check(f"{mode}: time-averaged NIS over {len(runs)} seeds", t_nis.average,
                  f"[{t_nis.lower:.3g}, {t_nis.upper:.3g}]", t_nis.inside,
                  f"6 dof; per-seed range [{nis.min():.3g}, {nis.max():.3g}]"),
            Check(f"{mode}: NIS against the white-innovation band χ²(6MK)/(MK)",
                  t_white.average, f"[{t_white.lower:.4g}, {t_white.upper:.4g}]",
                  t_white.inside, f"M K = {t_white.n} innovations", finding=True),
            Check(f"{mode}: observer NEES = e'P⁻¹e with the replayed covariance", rep,
                  REPLAY_RTOL, rep <= REPLAY_RTOL,
                  "max over the runs and steps of |ΔNEES| / (|e|'|P⁻¹||e|)"),
        ]
        refil = next(r.refilter_rel for r in runs if r.refilter_rel is not None)
        s.checks.append(Check(
            f"{mode}: observer's estimates = filterpy StateFilter on the same readings",
            refil, REFILTER_RTOL, refil <= REFILTER_RTOL,
            f"seed {st.trace_seed}: readings re-drawn from the seeded sensors, filtered step by "
            "step; max abs Δz / max abs z (the observer applies a precomputed gain schedule)"))
        per = np.mean([r.per_state for r in runs], axis=0)
        table.rows.append([mode, *(f"{v:.3g}" for v in per)])
        summary[mode] = {"nees": t_nees.__dict__ | {"inside": t_nees.inside},
                         "nis": t_nis.__dict__ | {"inside": t_nis.inside},
                         "nis_white_band": [t_white.lower, t_white.upper],
                         "per_seed_nees": nees, "per_seed_nis": nis,
                         "per_state_normalised_error": per,
                         "seconds_per_run": float(np.mean([r.seconds for r in runs]))}
    s.tables.append(table)
    q = {m: float(np.mean([r.jump_intensity for r in runs])) for m, runs in cons.items()}
    qt = Table(["mode", "Σ Δθ_H² / duration (rad²/s)", "per-seed range"], caption=(
        "The human's moves as a random walk (the jumps of the applied θ_H at the game "
        "updates, E[Δθ_H²]/mpc.dt; the first move from rest is p0_theta_H's):"))
    for m, runs in cons.items():
        v = np.array([r.jump_intensity for r in runs])
        qt.rows.append([m, f"{q[m]:.3g}", f"[{v.min():.3g}, {v.max():.3g}]"])
    pooled = float(np.mean(list(q.values())))
    qt.rows.append(["mean over the modes", f"{pooled:.3g}",
                    f"configured estimation.q_theta_H = {cfg['estimation.q_theta_H']:g}"])
    s.tables.append(qt)
    s.data["jump_intensity"] = q | {"mean": pooled}
    traces = {m: next(r.trace for r in runs if r.trace is not None) for m, runs in cons.items()}
    s.figures.append((fig_traces(out, traces), CAPTION_TRACES.format(
        seed=st.trace_seed, w_hr=st.w_hr, w_ar=st.w_ar)))
    s.figures.append((fig_consistency(out, summary), CAPTION_CONSISTENCY))
    s.data["summary"] = summary
    return s, summary


def _calibration_row(rr: list[CalibrationRun], band: tuple[float, float]) -> dict[str, Any]:
    """The calibration figures of a set of runs."""
    truth = np.array([r.w_hr for r in rr])
    iv = np.array([r.interval for r in rr])
    cov = coverage(truth, iv[:, 0], iv[:, 1])
    nis = np.concatenate([np.asarray(r.nis, float) for r in rr])
    nis = nis[np.isfinite(nis)]
    step = rr[0].grid_step
    d = np.abs(truth / step - np.round(truth / step))  # distance to the grid, in steps
    per_run = np.array([np.nanmedian(np.asarray(r.nis, float)) for r in rr])
    near, far = per_run[d < 0.1], per_run[d > 0.3]
    offgrid = {"near": float(np.median(near)) if near.size else float("nan"),
               "n_near": int(near.size), "n_far": int(far.size),
               "far": float(np.median(far)) if far.size else float("nan")}
    return {"runs": len(rr), "coverage": cov.__dict__,
            "mean_abs_error": float(np.mean(np.abs([r.mean - r.w_hr for r in rr]))),
            "collapsed": float(np.mean([r.p_max >= 0.99 for r in rr])),
            "width_median": float(np.median(iv[:, 1] - iv[:, 0])),
            "offgrid": offgrid,
            "nis_median": float(np.median(nis)), "nis_mean": float(nis.mean()),
            "nis_in_band": float(np.mean((nis >= band[0]) & (nis <= band[1]))),
            "nis_band": list(band), "truth": truth, "intervals": iv}


def _section_intent(cfg: Config, st: EstimationSettings,
                    calib: dict[str, list[CalibrationRun]], out: Path
                    ) -> tuple[Section, dict[str, Any]]:
    """Calibration of the intent filter's credible interval; figure (b)."""
    from ..estimate.state import chi2_band

    nw = cfg["adapt.hold_steps"]
    s = Section("Calibration of the intent filter (infer policy)", intro=INTRO_INTENT.format(
        n=st.calibration_runs, point=cfg["estimation.point"], seed=st.calibration_seed,
        w_ar0=cfg["automation.w_R"], target=COVERAGE_TARGET, nw=nw,
        ngrid=cfg["estimation.n_hypotheses"], bw=st.belief_w_hr))
    band = chi2_band(1, nw)
    table = Table(["runs", "n", "coverage [Clopper–Pearson 95 %]", "mean abs(ŵ − w)",
                   "collapsed on one grid point", "median interval width", "median NIS",
                   "NIS in band"])
    summary: dict[str, Any] = {}
    groups = [(m, [r for r in runs if r.index >= 0]) for m, runs in calib.items()]
    groups.append(("all modes", [r for _, g in groups for r in g]))
    groups.append((f"on-grid reference (w_HR = {st.belief_w_hr:g})",
                   [r for runs in calib.values() for r in runs if r.index < 0]))
    for name, rr in groups:
        if not rr:
            continue
        sm = summary[name] = _calibration_row(rr, band)
        cv = sm["coverage"]
        table.rows.append([name, str(sm["runs"]), f"{cv['hits']}/{cv['n']} = "
                           f"{cv['fraction']:.2f} [{cv['lower']:.2f}, {cv['upper']:.2f}]",
                           f"{sm['mean_abs_error']:.2g}", f"{sm['collapsed']:.0%}",
                           f"{sm['width_median']:.4f}", f"{sm['nis_median']:.3g}",
                           f"{sm['nis_in_band']:.0%}"])
    a = summary["all modes"]
    cv = a["coverage"]
    s.checks.append(Check(
        f"final 95 % interval holds the true w_HR ({cv['n']} runs)", cv["fraction"],
        COVERAGE_TARGET, cv["fraction"] >= COVERAGE_TARGET,
        f"{cv['hits']} of {cv['n']}; Clopper–Pearson 95 % [{cv['lower']:.2f}, "
        f"{cv['upper']:.2f}]; {a['collapsed']:.0%} of the final posteriors sit on one grid "
        "point (see the note below)"))
    s.checks.append(Check(
        "best hypothesis' NIS inside its per-decision χ² band (random w_HR)", a["nis_in_band"],
        NIS_IN_BAND_MIN, a["nis_in_band"] >= NIS_IN_BAND_MIN,
        "scored at the window's best w_HR refined between grid points; "
        f"band [{band[0]:.3f}, {band[1]:.3f}] (n = {nw}); median {a['nis_median']:.3g}, "
        f"mean {a['nis_mean']:.3g}; 95 % of decisions expected inside when consistent"))
    ref = summary.get(f"on-grid reference (w_HR = {st.belief_w_hr:g})")
    if ref is not None:
        s.checks.append(Check(
            f"the same NIS with the truth on the grid (w_HR = {st.belief_w_hr:g}, "
            f"{ref['runs']} runs)", ref["nis_in_band"], NIS_IN_BAND_MIN,
            ref["nis_in_band"] >= NIS_IN_BAND_MIN,
            f"median {ref['nis_median']:.3g}, mean {ref['nis_mean']:.3g}: a reference (3 runs "
            "of one truth), not a requirement", finding=True))
    s.tables.append(table)
    s.notes.append(NOTE_GRID.format(ngrid=cfg["estimation.n_hypotheses"],
                                     collapsed=a["collapsed"], nis=a["nis_mean"],
                                     **a["offgrid"]))
    beliefs = {m: next(r.belief for r in runs if r.belief is not None) | {"w_hr": st.belief_w_hr}
               for m, runs in calib.items()}
    s.figures.append((fig_belief(out, beliefs), CAPTION_BELIEF.format(
        w=st.belief_w_hr, seed=st.trace_seed)))
    s.data["summary"] = summary
    return s, summary


def _section_switch(cfg: Config) -> Section:
    """estimation.enabled = false changes nothing; the window model is exact."""
    from ..estimate.window import WindowModel, start_state
    from ..scenario.obstacle import path_shape
    from ..sim import Setup, SteppedRun, run
    from ..solvers.exact import ExactSolver

    s = Section("Estimation off changes nothing; the window model is exact",
                intro=INTRO_SWITCH)
    off = cfg.with_values({"estimation.enabled": False})
    other = off.with_values({"sensors.noise": True, "sensors.seed": 12345,
                             "sensors.sigma_tau": 0.5})
    w_hr, w_ar = cfg["human.w_R"], cfg["automation.w_R"]
    ra = run(Setup.build(off, "neutral"), w_hr, w_ar, ExactSolver(), certify=False)
    rb = run(Setup.build(other, "neutral"), w_hr, w_ar, ExactSolver(), certify=False)
    same = all(np.array_equal(getattr(ra, f), getattr(rb, f))
               for f in ("x", "X", "tau_T", "intents", "U", "w_AR"))
    none = all(getattr(r, f, None) is None for r in (ra, rb)
               for f in ("x_hat", "theta_H_hat", "nees", "nis_state"))
    ndiff = int(np.sum(ra.x != rb.x))
    s.checks.append(Check("estimation off: runs equal bit for bit whatever the sensors",
                          float(ndiff), "0", same and none,
                          "x, X, τ_T, intents, U, w_AR compared with ==; the estimates are "
                          f"{'None' if none else 'NOT None'}; measured: differing state entries"))
    su = Setup.build(off, "neutral")
    wm = WindowModel.from_setup(su)
    sr = SteppedRun(su)
    sr.reset(w_hr, w_ar)
    spu = su.mpc.steps_per_update
    k0, k1 = 200, 400
    first = sr.advance(k0)
    win = sr.advance(k1 - k0)
    Xu = su.params.v_x * su.mpc.sim_dt * spu * np.arange(k0 // spu, k1 // spu)
    SG = wm.path_terms(path_shape(su.scenario, Xu[:, None] + su.prediction_X[None, :]))
    x0 = start_state(first.x[-1], float(first.tau_T[-1]), wm.K_T)
    rep = wm.replay(x0, SG, su.automation(w_ar), np.array([w_hr]))
    err = float(np.max(np.abs(rep.tau_T[0] - win.tau_T)))
    s.checks.append(Check(
        f"window replay of the true w_HR vs the engine's τ_T (steps {k0}–{k1}, neutral)",
        err, WINDOW_ATOL, err <= WINDOW_ATOL, "noise off; max abs Δτ_T", unit="N·m"))
    return s


def _section_summary(st: EstimationSettings, cons: dict[str, Any], intent: dict[str, Any],
                     secs: list[Section], elapsed: float) -> Section:
    """At a glance: the closed-loop NEES/NIS, the coverage, and what failed."""
    table = Table(["mode", "NEES (9 dof)", "its band", "NIS (6 dof)", "its band", "coverage",
                   "best-hypothesis NIS in band"])
    for mode, c in cons.items():
        e, n = c["nees"], c["nis"]
        cv = intent.get(mode, {}).get("coverage", {})
        table.rows.append([mode, f"{e['average']:.3f}", f"[{e['lower']:.3f}, {e['upper']:.3f}]",
                           f"{n['average']:.3f}", f"[{n['lower']:.3f}, {n['upper']:.3f}]",
                           f"{cv.get('hits', 0)}/{cv.get('n', 0)}",
                           f"{intent.get(mode, {}).get('nis_in_band', float('nan')):.0%}"])
    failed = [c.name for x in secs for c in x.checks if not (c.passed or c.finding)]
    text = (f"{st.seeds} Monte Carlo seeds and {st.calibration_runs} calibration runs per "
            f"mode, {elapsed:.0f} s on the {st.backend} backend. "
            + (f"{len(failed)} check{'s fail' if len(failed) > 1 else ' fails'}: "
               + "; ".join(failed) + ". "
               if failed else "Every check passes. "))
    if failed:
        text += "How to read the failures. "
        base = [c for x in secs if not x.title.startswith(("Consistency of", "Calibration"))
                for c in x.checks]
        if all(c.passed or c.finding for c in base):
            text += READ_SOUND
        if any(c["nees"]["average"] < c["nees"]["lower"] for c in cons.values()):
            th = [float(c["per_state_normalised_error"][-1]) for c in cons.values()]
            text += READ_NEES.format(th_lo=min(th), th_hi=max(th))
        allm = intent.get("all modes", {})
        if allm.get("nis_in_band", 1.0) < NIS_IN_BAND_MIN:
            text += READ_GRID.format(collapsed=allm.get("collapsed", float("nan")))
    return Section("Summary", intro=text, tables=[table])


# ------------------------------------------------------------------ report
def _mode_payload(models: dict[str, FilterModel], cons: dict[str, Any],
                  intent: dict[str, Any]) -> dict[str, Any]:
    """``modes.<mode>`` of estimation.json: the contract's keys, then the figures."""
    out: dict[str, Any] = {}
    for mode, r in models.items():
        out[mode] = {"process_noise": r.Q, "process_noise_jump": r.Q_jump,
                     "jump_period": r.period, "measurement_noise": r.R,
                     "steady_state_gain": r.K, "steady_state_covariance": r.P,
                     "filter_gain_converged": r.K_filter,
                     "gain_checks": {k: getattr(r, k) for k in (
                         "rel_filter_dare", "rel_sda_dare", "rel_dlqe_gain", "rel_dlqe_P",
                         "filter_steps", "filter_spectral_radius")},
                     "ukf_vs_kf": r.ukf}
        if mode in cons:
            out[mode]["consistency"] = {k: v for k, v in cons[mode].items()
                                        if not k.startswith("per_seed")}
        if mode in intent:
            out[mode]["calibration"] = {k: v for k, v in intent[mode].items()
                                        if k not in ("truth", "intervals")}
    return out


def estimation_report(cfg: Config, out: str | Path, settings: EstimationSettings | None = None,
                      quiet: bool = True) -> tuple[bool, list[Section], dict[str, Any]]:
    """Run every estimation check in ``out`` (created): ``estimation.md``/``.json``, figures.

    Each run switches estimation and the sensors' noise on; ``settings`` sets the
    budgets and backend (default :class:`EstimationSettings`: 50 seeds per mode);
    ``quiet``: no progress on stderr. Returns what :func:`._report.finish_report`
    returns.
    """
    st = settings or EstimationSettings()
    out, t0, log = begin_report("estimation", out, quiet)
    log(f"{st.seeds} seeds and {st.calibration_runs} calibration runs per mode on "
        f"{st.backend}...")
    res: dict[str, dict[str, list[Any]]] = {
        k: {m: [] for m in st.modes} for k in ("model", "matched", "consistency", "calibration")}
    for kind, mode, _key, r in execute_tasks(cfg, st, progress=not quiet and sys.stderr.isatty()):
        res[kind][mode].extend(r if isinstance(r, list) else [r])
    t_runs = time.perf_counter() - t0
    models = {m: res["model"][m][0] for m in st.modes}
    matched = {m: res["matched"][m][0] for m in st.modes}
    cons = {m: sorted(res["consistency"][m], key=lambda r: r.seed) for m in st.modes}
    calib = {m: sorted(res["calibration"][m], key=lambda r: r.index) for m in st.modes}
    secs = [_section_model(cfg, models), _section_gain(cfg, models), _section_ukf(st, models),
            _section_matched(st, matched)]
    s_c, sum_c = _section_consistency(cfg, st, cons, out)
    s_i, sum_i = _section_intent(cfg, st, calib, out)
    secs += [s_c, s_i, _section_switch(cfg)]
    secs.insert(0, _section_summary(st, sum_c, sum_i, secs, time.perf_counter() - t0))
    ok, secs, meta = finish_report(out, TITLE, secs, t0, "estimation", runs_s=round(t_runs, 1),
                                   backend=st.backend, seeds=st.seeds,
                                   calibration_runs=st.calibration_runs)
    payload = json.loads((out / "estimation.json").read_text(encoding="utf-8"))
    payload["modes"] = jsonable(_mode_payload(models, sum_c, sum_i))
    payload["state_order"] = list(AUG_STATES)
    payload["measurement_order"] = list(SENSORS)
    atomic_write_text(out / "estimation.json", json.dumps(jsonable(payload), indent=1))
    return ok, secs, meta


def estimation_command(cfg: Config, args: argparse.Namespace) -> int:
    """``hsc-verify estimation --out DIR``: 0 when every check passes, else 1."""
    quiet = bool(getattr(args, "quiet", False))
    kw = {n: getattr(args, n) for n in ("seeds", "calibration_runs")
          if getattr(args, n, None) is not None} | executor_options(args)
    st = EstimationSettings(**kw)
    return report_exit("estimation", estimation_report(cfg, args.out, st, quiet=quiet),
                       args.out, quiet, findings=True)
