"""Cross-checks of the plant models (model.md): linear vs nonlinear, ZOH, poles, steady states.

Each check compares two independent computations of the same quantity and
records the measured difference against a stated tolerance. Figures are PNG
files written beside the report.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any

import control
import numpy as np

from ...config import Config
from ...params import MODES, Impedances, MPCSettings, PlantParams
from ...plant import nonlinear as nl
from ...plant.discrete import zoh
from ...plant.linear import IY, NU, OUTPUTS, linear_plant
from ...sim.steppers import NonlinearStepper
from ...studies.plant_model import (
    LINEARIZE_EPS,
    amplitude_study,
    crossing,
    dc_column,
    fit_order,
    linear_run,
    linearisation_differences,
    nonlinear_outputs,
    state_rel,
    zoh_reference,
    zoh_run,
)
from .._report import Check, Section, Table
from ..plots import save_figure

__all__ = ["run"]

#: model.md's quoted poles (neutral mode, 20 m/s) and their rounding half-units.
SPEC_TORSION = complex(-23.0, 426.0)
SPEC_TORSION_HALF_UNIT = 0.5
SPEC_VEHICLE = complex(-8.10, 5.78)
SPEC_VEHICLE_HALF_UNIT = 0.005
def _save(fig: Any, out_dir: Path, name: str) -> str:
    out_dir.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    save_figure(fig, out_dir / name)
    return name


# ---------------------------------------------------------------- linearisation
def _linearisation_section(cfg: Config) -> Section:
    sec = Section(
        "Plant model: linearisation",
        "The hand-built linear model (plant.py) against two linearisations of the "
        "independent nonlinear simulator (nonlinear.py) at straight driving (x = 0, "
        "u = 0): `control.linearize(..., copy_names=True)` of the NumPy right-hand side "
        f"(forward differences, eps = {LINEARIZE_EPS:g}) and CasADi's algorithmic Jacobian "
        "of the symbolic model. Measured: the largest row-scaled relative difference "
        "max_i max_j |M1_ij - M2_ij| / max_j |M1_ij| over A, B, C and over the three "
        "pairs; the nonlinear model's ninth state X must neither feed back (zero column) "
        "nor move to first order (zero row, zero B row). Tolerance 1e-6 (model.md).",
    )
    cases = [(m, "none") for m in MODES] + [(m, "trail") for m in MODES]
    table = Table(["mode", "road torque", "hand vs linearize", "hand vs CasADi",
                   "CasADi vs linearize", "max abs X row/col"])
    for mode, road in cases:
        c = cfg if road == cfg["plant.road_torque"] else cfg.with_values(
            {"plant.road_torque": road})
        p = PlantParams.from_config(c)
        z = Impedances.for_mode(c, mode)
        d = linearisation_differences(p, z)
        worst = max(d["hand_vs_linearize"], d["hand_vs_casadi"], d["casadi_vs_linearize"])
        ok = worst <= 1e-6 and d["x_row_col"] <= 1e-12
        sec.checks.append(Check(
            f"linearisation, {mode}, road torque {road}", worst, 1e-6, ok,
            f"hand vs linearize {d['hand_vs_linearize']:.1e}, hand vs CasADi "
            f"{d['hand_vs_casadi']:.1e}, CasADi vs linearize {d['casadi_vs_linearize']:.1e}; "
            f"X row/column max {d['x_row_col']:.1e}", "rel"))
        table.rows.append([mode, road, f"{d['hand_vs_linearize']:.2e}",
                           f"{d['hand_vs_casadi']:.2e}", f"{d['casadi_vs_linearize']:.2e}",
                           f"{d['x_row_col']:.1e}"])
    sec.tables.append(table)
    return sec


# ---------------------------------------------------------------- ZOH, Euler, poles
def _zoh_section(cfg: Config, out_dir: Path, fast: bool) -> Section:
    sec = Section(
        "Plant model: discretisation and poles",
        "ZOH step invariance: the exact zero-order-hold model (block matrix exponential) "
        "propagated from rest must equal the continuous response at the sample instants. "
        "References: python-control's `forced_response` of the continuous system for a "
        "constant input, and an independent DOP853 integration (rtol 1e-13, restarted at "
        "every input change) for a piecewise-constant input. Measured: max over states of "
        "max |difference| / max |state|. Explicit Euler at the plant step `mpc.sim_dt` is "
        "shown unstable (spectral radius of I + dt A above 1, model.md quotes about 1.3), "
        "and the poles are compared with model.md's figures to the rounding of those "
        "figures (half a unit in the last quoted digit, in real and imaginary part).",
    )
    p = PlantParams.from_config(cfg)
    z = Impedances.for_mode(cfg, "neutral")
    lp = linear_plant(p, z)
    mpc = MPCSettings.from_config(cfg)
    rng = np.random.default_rng(7)
    for dt, n_steps in ((mpc.dt, 150), (mpc.sim_dt, 200 if fast else 500)):
        Ad, Bd = zoh(lp.A, lp.B, dt)
        t = np.arange(n_steps + 1) * dt
        u = np.array([0.1, 0.05, 0.2, 0.0])  # F_w = 0
        Xz = zoh_run(Ad, Bd, np.tile(u, (n_steps, 1)))
        r = control.forced_response(lp.sys, T=t, U=np.tile(u[:, None], (1, t.size)),
                                    return_x=True)
        e_step = state_rel(np.asarray(r.states).T, Xz)
        sec.checks.append(Check(f"ZOH step = continuous step (forced_response), dt {dt:g} s",
                                e_step, 1e-9, e_step <= 1e-9,
                                f"{n_steps} steps, u = [0.1 rad, 0.05 rad, 0.2 N m]", "rel"))
        hold = 10
        U = np.repeat(rng.uniform(-1, 1, (n_steps // hold + 1, 3)) * [0.2, 0.2, 0.5],
                      hold, axis=0)[:n_steps]
        U = np.column_stack([U, np.zeros(n_steps)])  # F_w = 0
        Xz = zoh_run(Ad, Bd, U)
        e_pc = state_rel(zoh_reference(lp.A, lp.B, t, U), Xz)
        sec.checks.append(Check(f"ZOH = continuous (DOP853), piecewise-constant input, dt {dt:g} s",
                                e_pc, 1e-9, e_pc <= 1e-9,
                                f"{n_steps} steps, random input held {hold} steps", "rel"))
    rho = float(np.max(np.abs(np.linalg.eigvals(np.eye(8) + mpc.sim_dt * lp.A))))
    rho_zoh = float(np.max(np.abs(np.linalg.eigvals(zoh(lp.A, lp.B, mpc.sim_dt)[0]))))
    sec.checks.append(Check(f"explicit Euler at {mpc.sim_dt:g} s is unstable", rho, "> 1",
                            rho > 1.0, f"spectral radius of I + dt A (model.md: about 1.3); "
                            f"ZOH's spectral radius {rho_zoh:.6f}"))
    eig = np.linalg.eigvals(lp.A)
    tors = eig[np.argmax(eig.imag)]
    veh = np.linalg.eigvals(lp.A[4:6, 4:6])
    veh = veh[np.argmax(veh.imag)]
    tol_t = SPEC_TORSION_HALF_UNIT * np.sqrt(2)
    tol_v = SPEC_VEHICLE_HALF_UNIT * np.sqrt(2)
    dt_ = abs(tors - SPEC_TORSION)
    dv_ = abs(veh - SPEC_VEHICLE)
    others = {m: np.linalg.eigvals(linear_plant(p, Impedances.for_mode(cfg, m)).A) for m in MODES}
    tors_all = ", ".join(f"{m} {e[np.argmax(e.imag)].real:.2f}{e[np.argmax(e.imag)].imag:+.2f}j"
                         for m, e in others.items())
    sec.checks.append(Check("torsion-bar mode (neutral) vs model.md -23 ± 426j", float(dt_),
                            float(tol_t), dt_ <= tol_t,
                            f"measured {tors.real:.3f} ± {tors.imag:.3f}j rad/s; all modes: "
                            f"{tors_all}", "rad/s"))
    sec.checks.append(Check(f"vehicle poles at {p.v_x:g} m/s vs model.md -8.10 ± 5.78j",
                            float(dv_), float(tol_v), dv_ <= tol_v,
                            f"measured {veh.real:.4f} ± {veh.imag:.4f}j rad/s", "rad/s"))
    sec.data["eigenvalues_neutral"] = [[float(e.real), float(e.imag)] for e in eig]
    sec.data["euler_spectral_radius"] = rho
    sec.figures.append((_pole_figure(out_dir, eig, mpc.sim_dt, rho),
                        "Poles of the linear model (neutral mode) and explicit Euler's "
                        "stability disc at the plant step: the torsion mode lies outside it."))
    return sec


def _pole_figure(out_dir: Path, eig: np.ndarray, dt: float, rho: float) -> str:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(11, 4.6))
    ax[0].plot(eig.real, eig.imag, "x", ms=9, mew=2)
    ax[0].set(xlabel="Re λ, rad/s", ylabel="Im λ, rad/s",
              title="Poles of the linear model (neutral mode)")
    ax[0].grid(True, alpha=0.3)
    ax[0].axvline(0, color="k", lw=0.6)
    tors = eig[np.argmax(eig.imag)]
    ax[0].annotate(f"torsion-bar mode\n{tors.real:.1f} ± {tors.imag:.1f}j", (tors.real, tors.imag),
                   xytext=(-95, 330), textcoords="data", fontsize=8,
                   arrowprops={"arrowstyle": "->", "lw": 0.7})
    ax[0].set_xlim(-100, 10)
    ins = ax[0].inset_axes([0.08, 0.1, 0.48, 0.4])
    ins.plot(eig.real, eig.imag, "x", ms=7, mew=1.5)
    ins.set_xlim(-42, 3)
    ins.set_ylim(-9, 9)
    ins.grid(True, alpha=0.3)
    ins.tick_params(labelsize=7)
    ins.set_xlabel("Re λ, rad/s", fontsize=7, labelpad=1)
    ins.set_ylabel("Im λ, rad/s", fontsize=7, labelpad=1)
    ins.set_title("zoom: vehicle, column, ψ and y integrators", fontsize=7)
    th = np.linspace(0, 2 * np.pi, 400)
    mu = 1 + dt * eig
    ax[1].plot(np.cos(th), np.sin(th), "k-", lw=1, label="unit circle (stability bound)")
    ax[1].plot(mu.real, mu.imag, "rx", ms=9, mew=2,
               label=f"eigenvalues of I + dt A (radius {rho:.3f})")
    ax[1].set_aspect("equal")
    ax[1].set(xlabel="Re μ, -", ylabel="Im μ, -", title=f"Explicit Euler at dt = {dt * 1e3:g} ms")
    ax[1].grid(True, alpha=0.3)
    ax[1].legend(loc="lower left", fontsize=8)
    return _save(fig, out_dir, "model_poles.png")


# ---------------------------------------------------------------- steady states
def _steady_section(cfg: Config) -> Section:
    sec = Section(
        "Plant model: steady states",
        "Closed forms for constant intents (tau_V = 0, no trail). The exact form "
        "(`LinearPlant.steady_state`: human, torsion bar and automation as three springs "
        "in series) must equal the linear model's DC solution (the column block solved "
        "for zero rate) to rounding. model.md's forms (`steady_state_rigid`) neglect the "
        "torsion bar's compliance: their relative deviation is exactly the bar's share of "
        "the series compliance, (1/K_T) / (1/k_H + 1/K_T + 1/(n² k_A)), which is below "
        "k_eff / K_T with k_eff = k_H n² k_A / (k_H + n² k_A); that bound is the tolerance. "
        "Equal impedances with opposite intents: the rigid form gives theta_S = 0 (vehicle "
        "straight); the compliant model leaves theta_S within the same bound.",
    )
    theta_H, theta_A = 0.3, -0.1
    p = PlantParams.from_config(cfg)
    if p.road_torque != "none":
        p = dataclasses.replace(p, road_torque="none")
    for mode in MODES:
        z = Impedances.for_mode(cfg, mode)
        lp = linear_plant(p, z)
        dc = dc_column(lp, theta_H, theta_A)
        ss = lp.steady_state(theta_H, theta_A)
        tau_dc = p.K_T * (dc[0] - dc[2])
        e = max(abs(ss["theta_S"] - dc[2]) / abs(dc[2]), abs(ss["theta_SW"] - dc[0]) / abs(dc[0]),
                abs(ss["tau_T"] - tau_dc) / abs(tau_dc))
        sec.checks.append(Check(f"exact series-spring steady state = DC solution, {mode}",
                                float(e), 1e-10, e <= 1e-10,
                                f"theta_H = {theta_H} rad, theta_A = {theta_A} rad: theta_S "
                                f"{dc[2]:.6f} rad, tau_T {tau_dc:.6f} N m", "rel"))
        n = p.belt_ratio
        kA = n * n * z.k_A
        keff = z.k_H * kA / (z.k_H + kA)
        # the bar's compliance 1/K_T adds to the series compliance 1/k_eff, so the rigid
        # tau_T exceeds the compliant one by exactly k_eff/K_T (relative to the latter);
        # theta_S deviates by less. Margin 1e-6 for rounding.
        tol = keff / p.K_T * (1 + 1e-6)
        rg = lp.steady_state_rigid(theta_H, theta_A)
        d_tau = abs(rg["tau_T"] - tau_dc) / abs(tau_dc)
        d_th = abs(rg["theta_S"] - dc[2]) / abs(theta_H - theta_A / n)
        dev = max(d_tau, d_th)
        sec.checks.append(Check(
            f"model.md rigid-column forms, {mode}", float(dev), float(tol), dev <= tol,
            f"tau_T rel. dev. {d_tau:.4e}, theta_S dev. / abs(theta_H - theta_A/n) {d_th:.2e}; "
            f"tolerance k_eff/K_T = {keff:.3g}/{p.K_T:g} (the bar's share of the compliance; "
            "exact for tau_T) + 1e-6 rel. margin", "rel"))
    # equal impedances as seen by the shaft (n^2 k_A = k_H), opposite rest angles
    n = p.belt_ratio
    zh = Impedances.for_mode(cfg, "neutral")
    z = Impedances(zh.k_H, zh.b_H, zh.k_H / n**2, zh.b_H / n**2)
    lp = linear_plant(p, z)
    a = 0.3
    rg = lp.steady_state_rigid(a, -a * n)
    dc = dc_column(lp, a, -a * n)
    keff = z.k_H * n * n * z.k_A / (z.k_H + n * n * z.k_A)
    sec.checks.append(Check("equal impedances, opposite intents: rigid theta_S = 0",
                            float(abs(rg["theta_S"])), 1e-15, abs(rg["theta_S"]) <= 1e-15,
                            f"theta_H = {a} rad, theta_A = {-a * n:g} rad", "rad"))
    rel = float(abs(dc[2]) / a)
    sec.checks.append(Check("equal impedances, opposite intents: compliant theta_S / a",
                            rel, float(keff / p.K_T), rel <= keff / p.K_T,
                            f"DC theta_S = {dc[2]:.3e} rad (front wheel "
                            f"{dc[2] / p.steering_ratio:.1e} rad): the vehicle goes straight "
                            "up to the bar's compliance", "rel"))
    return sec


# ---------------------------------------------------------------- nonlinear vs linear
def _nonlinear_section(cfg: Config, out_dir: Path, fast: bool) -> Section:
    p = PlantParams.from_config(cfg)
    z = Impedances.for_mode(cfg, "neutral")
    mpc = MPCSettings.from_config(cfg)
    rtol, atol = cfg["sim.rtol"], cfg["sim.atol"]
    duration = 5.0
    n_amp = 6 if fast else 10
    amps = np.geomspace(0.8, 0.003, n_amp)
    n_fit = 4
    expected = 2.0 if p.tyre == "fiala" else 3.0
    other = "linear" if p.tyre == "fiala" else "fiala"
    sec = Section(
        "Plant model: nonlinear simulator vs linear model",
        f"Both agents step their intent to the same a at t = 0 (neutral mode, {duration:g} s, "
        f"outputs every {mpc.sim_dt:g} s); the linear model runs with the exact ZOH, the "
        f"nonlinear simulator with CVODES (rtol {rtol:g}, atol {atol:g}) on the same "
        "piecewise-constant input. With the Fiala tyre the leading discrepancy is the "
        "tyre's quadratic term C²/(3 μ F_z) |α| α, so max |y_nl - y_lin| must shrink like "
        f"a² (fitted log-log order on the {n_fit} smallest amplitudes, 2 ± 0.2); with "
        "linear tyres only the cubic kinematics remain (order 3, reported as a finding). "
        "The report states the peak lateral acceleration up to which the linear model's "
        "relative lateral error max |Δy| / max |y_lin| stays under 5 % for this manoeuvre "
        "(it grows with the run length, since the heading error accumulates). CVODES is "
        "also compared with an independent SciPy Radau integration of a separate NumPy "
        "transcription of the equations, and the closed loop's block stepper (restarted "
        "every `mpc.dt`) with a tight-tolerance reference.",
    )
    t0 = time.perf_counter()
    st = amplitude_study(p, z, amps, mpc.sim_dt, duration, rtol, atol)
    q = dataclasses.replace(p, tyre=other)
    st2 = amplitude_study(q, z, amps, mpc.sim_dt, duration, rtol, atol)
    small = np.argsort(st["a"])[:n_fit]
    order = fit_order(st["a"][small], st["err"][small])
    order2 = fit_order(st2["a"][small], st2["err"][small])
    sec.checks.append(Check(f"order of max abs(y_nl - y_lin) in a ({p.tyre} tyre)", order,
                            f"{expected:g} ± 0.2", abs(order - expected) <= 0.2,
                            f"fit on a = {st['a'][small].min():.3g}..{st['a'][small].max():.3g} "
                            f"rad; error {st['err'][small].min():.2e}.."
                            f"{st['err'][small].max():.2e} m"))
    sec.checks.append(Check(f"order with {other} tyre (comparison)", order2,
                            f"{5.0 - expected:g} expected", True,
                            "cubic kinematics (sin ψ, atan2, cos δ) only" if other == "linear"
                            else "Fiala's quadratic term", finding=True))
    ay5 = crossing(st["ay_nl"], st["rel"], 0.05)
    a5 = crossing(st["a"], st["rel"], 0.05)
    sec.checks.append(Check("peak lateral acceleration (m/s²) at 5 % linear-model lateral "
                            "error", ay5, "reported", bool(np.isfinite(ay5)),
                            f"intent a = {a5:.3g} rad ({duration:g} s step, nonlinear peak "
                            "abs(a_y), log-log interpolated); below it the linear model's lateral "
                            "error stays under 5 %", finding=True))
    sec.data["amplitude_study"] = {k: v.tolist() for k, v in st.items()}
    sec.data["amplitude_study_" + other] = {k: v.tolist() for k, v in st2.items()}
    sec.tables.append(_amp_table(st))
    sec.figures.append((_amplitude_figure(out_dir, st, st2, p.tyre, other, small, order, ay5),
                        "Left: max lateral discrepancy vs intent amplitude (log-log) with a "
                        "slope-2 guide. Right: relative lateral error vs peak lateral "
                        "acceleration with the 5 % line."))
    a_big = 0.5
    sec.figures.append((_overlay_figure(out_dir, p, z, a_big, mpc.sim_dt, duration, rtol, atol),
                        f"Linear vs nonlinear response to a large intent step (a = {a_big:.3g} "
                        "rad, both agents)."))
    sec.checks += _integrator_checks(p, z, mpc, rtol, atol, fast)
    sec.data["elapsed_s"] = time.perf_counter() - t0
    return sec


def _amp_table(st: dict[str, np.ndarray]) -> Table:
    return Table(["a, rad", "max abs Δy, m", "relative", "peak a_y nonlinear, m/s²",
                  "peak a_y linear, m/s²"],
                 [[f"{st['a'][i]:.4g}", f"{st['err'][i]:.3e}", f"{st['rel'][i]:.3e}",
                   f"{st['ay_nl'][i]:.3g}", f"{st['ay_lin'][i]:.3g}"]
                  for i in np.argsort(st["a"])])


def _amplitude_figure(out_dir: Path, st: dict[str, np.ndarray], st2: dict[str, np.ndarray],
                      tyre: str, other: str, small: np.ndarray, order: float,
                      ay5: float) -> str:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(11, 4.4))
    ax[0].loglog(st["a"], st["err"], "o-", label=f"{tyre} tyre (fitted order {order:.2f})")
    ax[0].loglog(st2["a"], st2["err"], "s--", alpha=0.7, label=f"{other} tyre")
    a0 = st["a"][small].min()
    e0 = st["err"][small][np.argmin(st["a"][small])]
    aa = np.array([st["a"].min(), st["a"].max()])
    ax[0].loglog(aa, e0 * (aa / a0) ** 2, "k:", label="slope 2 guide")
    ax[0].set(xlabel="intent amplitude a, rad", ylabel="max |y_nonlinear - y_linear|, m",
              title="Linear-model error vs amplitude")
    ax[0].grid(True, which="both", alpha=0.3)
    ax[0].legend(fontsize=8)
    ax[1].loglog(st["ay_nl"], 100 * st["rel"], "o-", label=f"{tyre} tyre")
    ax[1].loglog(st2["ay_nl"], 100 * st2["rel"], "s--", alpha=0.7, label=f"{other} tyre")
    ax[1].axhline(5.0, color="r", lw=1, label="5 %")
    if np.isfinite(ay5):
        ax[1].axvline(ay5, color="r", ls=":", lw=1, label=f"{ay5:.2f} m/s²")
    ax[1].set_xlabel("peak lateral acceleration |a_y| (nonlinear), m/s²")
    ax[1].set_ylabel("max |Δy| / max |y_linear|, %")
    ax[1].set_title("Relative lateral error vs lateral acceleration")
    ax[1].grid(True, which="both", alpha=0.3)
    ax[1].legend(fontsize=8)
    return _save(fig, out_dir, "model_amplitude.png")


def _overlay_figure(out_dir: Path, p: PlantParams, z: Impedances, a: float, dt: float,
                    duration: float, rtol: float, atol: float) -> str:
    import matplotlib.pyplot as plt

    lp = linear_plant(p, z)
    n = round(duration / dt)
    t = np.arange(n + 1) * dt
    xl = linear_run(lp, dt, n, np.array([a, a, 0.0, 0.0]))
    xn = nl.simulate_cvodes(p, z, t, np.tile([a, a, 0.0, 0.0], (n, 1)), rtol=rtol, atol=atol)
    yl = xl @ lp.C.T
    yn = nonlinear_outputs(p, xn)
    fig, ax = plt.subplots(2, 2, figsize=(11, 7))
    panels = (("y", "lateral position y, m"), ("psi", "yaw angle ψ, rad"),
              ("a_y", "lateral acceleration a_y, m/s²"))
    for axk, (name, label) in zip(ax.ravel()[:3], panels, strict=True):
        i = OUTPUTS.index(name)
        axk.plot(t, yl[:, i], "b-", label="linear (ZOH)")
        axk.plot(t, yn[:, i], "r--", label="nonlinear (CVODES)")
        axk.set(xlabel="time t, s", ylabel=label)
        axk.grid(True, alpha=0.3)
        axk.legend(fontsize=8)
    ax[0, 0].set_title("Lateral position")
    ax[0, 1].set_title("Heading")
    ax[1, 0].set_title("Lateral acceleration")
    ax[1, 1].plot(p.v_x * t, yl[:, OUTPUTS.index("y")], "b-", label="linear (X = v_x t)")
    ax[1, 1].plot(xn[:, 8], yn[:, OUTPUTS.index("y")], "r--", label="nonlinear (integrated X)")
    ax[1, 1].set(xlabel="longitudinal position X, m", ylabel="lateral position y, m",
                 title="Path in the road frame")
    ax[1, 1].grid(True, alpha=0.3)
    ax[1, 1].legend(fontsize=8)
    fig.suptitle(f"Intent step a = {a:.3g} rad (both agents), neutral mode, v_x = {p.v_x:g} m/s")
    return _save(fig, out_dir, "model_overlay.png")


def _integrator_checks(p: PlantParams, z: Impedances, mpc: MPCSettings, rtol: float,
                       atol: float, fast: bool) -> list[Check]:
    duration = 4.0 if fast else 6.0
    dt = mpc.sim_dt
    n = round(duration / dt)
    t = np.arange(n + 1) * dt
    tk = t[:-1]
    U = np.zeros((n, NU))  # F_w (column 3) stays 0
    U[:, 0] = np.where(tk < 1.0, 0.1, np.where(tk < 3.0, -0.05, 0.0))
    U[:, 1] = np.where(tk < 2.0, 0.1, np.where(tk < 4.0, 0.2, -0.1))
    U[:, 2] = np.where((tk >= 1.5) & (tk < 2.5), 0.3, 0.0)
    t0 = time.perf_counter()
    xc = nl.simulate_cvodes(p, z, t, U, rtol=rtol, atol=atol)
    tc = time.perf_counter() - t0
    t0 = time.perf_counter()
    xs = nl.simulate_scipy(p, z, t, U, rtol=rtol, atol=atol)
    ts = time.perf_counter() - t0
    ref = nl.simulate_cvodes(p, z, t, U, rtol=1e-12, atol=1e-14)
    dy = float(np.max(np.abs(xc[:, IY] - xs[:, IY])))

    def tau(x: np.ndarray) -> np.ndarray:
        return p.K_T * (x[:, 0] - x[:, 2])

    dtau = float(np.max(np.abs(tau(xc) - tau(xs))))
    # tolerances scale with rtol: 1e3 rtol m on y (1e-5 m at 1e-8, ~1e-6 of the lateral
    # range); tau_T = K_T (theta_SW - theta_S) multiplies an angle error of ~10 rtol rad
    # by K_T = 1e3 N m/rad, hence 1e4 rtol N m
    tol_y, tol_tau = 1e3 * rtol, 1e4 * rtol
    span = f"y up to {np.max(np.abs(xc[:, IY])):.2f} m, τ_T up to {np.max(np.abs(tau(xc))):.2f} N m"
    e_c = float(np.max(np.abs(tau(xc) - tau(ref))))
    e_s = float(np.max(np.abs(tau(xs) - tau(ref))))
    out = [
        Check("CVODES vs SciPy Radau: lateral position y", dy, tol_y, dy <= tol_y,
              f"rtol {rtol:g}, atol {atol:g}; {duration:g} s, intent and road-torque steps; "
              f"{span}; CVODES {tc:.2f} s, Radau {ts:.2f} s; tolerance 1e3 rtol", "m"),
        Check("CVODES vs SciPy Radau: sensor torque τ_T", dtau, tol_tau, dtau <= tol_tau,
              f"tolerance 1e4 rtol = K_T × 10 rtol rad (τ_T is a difference of two angles "
              f"times K_T); vs a CVODES rtol 1e-12 reference: CVODES {e_c:.1e}, "
              f"Radau {e_s:.1e} N m", "N m"),
    ]
    stp = NonlinearStepper(p, z, dt, mpc.steps_per_update, rtol=rtol, atol=atol)
    stp.reset()
    spu = mpc.steps_per_update
    traj = []
    t0 = time.perf_counter()
    for j in range(n // spu):
        xs8, Xs = stp.advance(U[j * spu], spu)
        traj.append(np.c_[xs8, Xs])
    tb = time.perf_counter() - t0
    traj = np.vstack(traj)
    m = traj.shape[0]
    dyb = float(np.max(np.abs(traj[:, IY] - ref[1:m + 1, IY])))
    out.append(Check("block stepper (closed-loop CVODES) vs reference: y", dyb, tol_y,
                     dyb <= tol_y, f"restarted every {mpc.dt:g} s ({n // spu} blocks, {tb:.2f} s);"
                     " reference CVODES rtol 1e-12, atol 1e-14", "m"))
    return out


def run(cfg: Config, out_dir: Path, fast: bool = False) -> list[Section]:
    """All plant-model cross-checks; figures are written in ``out_dir``.

    Parameters
    ----------
    cfg
        Validated configuration (plant, modes, mpc, sim keys are used).
    out_dir
        Folder for the PNG figures (created if missing).
    fast
        Fewer amplitudes and shorter runs.
    """
    import matplotlib

    matplotlib.use("Agg")
    out_dir = Path(out_dir)
    return [_linearisation_section(cfg), _zoh_section(cfg, out_dir, fast),
            _steady_section(cfg), _nonlinear_section(cfg, out_dir, fast)]
