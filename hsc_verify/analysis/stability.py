"""Closed-loop stability of the unbounded receding-horizon Nash law, with certificates.

Without intent bounds the potential QP of game.md has the closed-form
solution U* = M^{-1} b with b = coef ⊙ (A σ-window · G) − G'Φ x0, so the
equilibrium is linear in the state and affine in the references:

    U* = M^{-1} (coef ⊙ A σG) + K_full x0,      K_full = −M^{-1} G'Φ   (2 N_c × 8).

Each agent applies its first move, θ_H = U*[0] and θ_A = U*[N_c], held for
one update period ``mpc.dt`` while the plant steps ``spu = mpc.dt / mpc.sim_dt``
times with its exact ZOH model at ``mpc.sim_dt``. Sampled at the updates,
the loop is the discrete system (units: state as in :mod:`hsc_verify.plant.linear`)

    x⁺ = (A_blk + B_blk K) x + (reference terms),
    A_blk = Ad_sim^spu,   B_blk = Σ_{i<spu} Ad_sim^i Bd_sim[:, :2],   K = K_full[[0, N_c]],

whose spectral radius decides stability (the reference terms do not). The
lateral position y and yaw angle ψ are pure integrators of the plant (a
double eigenvalue 1 of A_blk); y feeds back through Φ (the predicted y_k
carries y0 with coefficient 1 and ψ0 with v_x k dt), so K has non-zero y
and ψ columns and moves those eigenvalues inside the unit circle.

Every verdict carries a certificate: the discrete Lyapunov (Stein) solution
P of A'PA − P = −Q, re-checked with numpy (P ≻ 0 and A'PA − P ≺ 0 prove
stability; an indefinite P with A'PA − P ≺ 0 proves instability, and by the
inertia theorem its negative eigenvalues count the unstable modes), and a
simulated run with the real closed-loop code (:func:`hsc_verify.sim.engine.run`,
exact active-set solver, ``mpc.theta_max = none``, references moved out of
reach) whose decay or growth is compared with the predicted rate ρ^k.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
from scipy.linalg import solve_discrete_lyapunov

from ..config import Config
from ..game.potential import WeightedGame
from ..params import MODES, Impedances, Weights
from ..plant.discrete import zoh
from ..plant.linear import STATES, LinearPlant, linear_plant
from ..reports._report import Check, Section, write_report
from ..sim.engine import LinearStepper, Setup, make_solver, run

__all__ = [
    "ClosedLoop",
    "DecayRun",
    "LyapunovCertificate",
    "block_matrices",
    "closed_loop",
    "empirical_rate",
    "lyapunov_certificate",
    "nash_feedback",
    "plant_poles",
    "simulate_decay",
    "stability_command",
    "stability_report",
    "zero_reference",
]

#: Keys that move the obstacle ramps beyond any run's reach: references 0.
_FAR = 1e7
#: Tolerance of the Stein solution's backward error (a few eps when solved well).
LYAP_BACKWARD_TOL = 1e-13
#: A simulated run must match the closed-loop matrix's own propagation to this
#: relative error (same arithmetic, different association: rounding only).
PROPAGATION_RTOL = 1e-8
#: The spectral radius must not vary over the convention grid by more than this.
GRID_FLAT_ATOL = 1e-12


# ----------------------------------------------------------------- the loop
def nash_feedback(wg: WeightedGame) -> tuple[np.ndarray, np.ndarray]:
    """State feedback of the unbounded Nash equilibrium.

    Parameters
    ----------
    wg
        The weighted potential game (Hessian ``M``, free-response map ``GtPhi``).

    Returns
    -------
    K_full : ndarray (2 N_c, 8)
        U* = K_full x0 + (reference terms), rad per state unit.
    K : ndarray (2, 8)
        The first moves [θ_H, θ_A] = K x0 + ..., rows 0 and N_c of K_full.
    """
    K_full = -np.linalg.solve(wg.M, wg.GtPhi)
    nc = wg.game.n_control
    return K_full, K_full[[0, nc]]


def block_matrices(plant: LinearPlant, sim_dt: float, spu: int) -> tuple[np.ndarray, np.ndarray]:
    """One update period of the ZOH plant with the intents held.

    Parameters
    ----------
    plant
        The linear plant.
    sim_dt
        Plant step, s.
    spu
        Plant steps per update (``mpc.dt / mpc.sim_dt``).

    Returns
    -------
    A_blk : ndarray (8, 8)
        Ad_sim^spu.
    B_blk : ndarray (8, 2)
        Σ_{i<spu} Ad_sim^i Bd_sim for the inputs θ_H, θ_A (rad → state).
    """
    Ad, Bd = zoh(plant.A, plant.B, sim_dt)
    A_blk = np.eye(8)
    B_blk = np.zeros((8, 2))
    for _ in range(spu):  # x_{i+1} = Ad x_i + Bd u:  B_blk = sum Ad^i Bd
        B_blk = Ad @ B_blk + Bd[:, :2]
        A_blk = Ad @ A_blk
    return A_blk, B_blk


@dataclass(frozen=True)
class ClosedLoop:
    """The exact update-rate closed loop x⁺ = A_cl x of one weight pair.

    Attributes
    ----------
    A_cl
        A_blk + B_blk K (8 × 8), per update period ``dt``.
    A_blk, B_blk
        The held-input plant over one period (8 × 8, 8 × 2).
    K, K_full
        First-move gain (2 × 8) and the whole horizon's gain (2 N_c × 8), rad per state unit.
    dt
        Update period, s.
    """

    A_cl: np.ndarray
    A_blk: np.ndarray
    B_blk: np.ndarray
    K: np.ndarray
    K_full: np.ndarray
    dt: float

    @property
    def eigenvalues(self) -> np.ndarray:
        """Closed-loop eigenvalues, sorted by decreasing modulus."""
        ev = np.linalg.eigvals(self.A_cl)
        return ev[np.argsort(-np.abs(ev), kind="stable")]

    @property
    def spectral_radius(self) -> float:
        """max |λ(A_cl)| (per update; < 1 is asymptotically stable)."""
        return float(np.max(np.abs(np.linalg.eigvals(self.A_cl))))


def closed_loop(setup: Setup, w_H: Weights, w_A: Weights,
                blocks: tuple[np.ndarray, np.ndarray] | None = None) -> ClosedLoop:
    """Build the exact closed loop of one weight pair at the update period ``mpc.dt``.

    Parameters
    ----------
    setup
        The mode's model.
    w_H, w_A
        The agents' weights.
    blocks
        (A_blk, B_blk) of this setup if already computed (:func:`block_matrices`).
    """
    mpc = setup.mpc
    K_full, K = nash_feedback(setup.weighted(w_H, w_A))
    if blocks is None:
        blocks = block_matrices(setup.plant, mpc.sim_dt, mpc.steps_per_update)
    A_blk, B_blk = blocks
    return ClosedLoop(A_blk + B_blk @ K, A_blk, B_blk, K, K_full, mpc.dt)


# ------------------------------------------------------------ certificates
@dataclass(frozen=True)
class LyapunovCertificate:
    """A discrete Lyapunov (Stein) certificate, re-checked with numpy.

    Attributes
    ----------
    spectral_radius
        max |λ(A)|, from the eigenvalues (the quantity being certified).
    verdict
        ``"stable"`` (P ≻ 0 and A'PA − P ≺ 0), ``"unstable"`` (P has a
        negative eigenvalue and A'PA − P ≺ 0) or ``"inconclusive"``.
    P
        Solution of A'PA − P + Q = 0 (symmetrised).
    P_eigs
        Eigenvalues of P, ascending.
    residual
        |A'PA − P + Q|_F / |Q|_F (as asked; grows with |P| near the unit circle).
    backward_error
        |A'PA − P + Q|_F / (|A'PA|_F + |P|_F + |Q|_F): the residual relative to
        the terms that are summed, i.e. the rounding scale (a few eps when solved well).
    decrease_max_eig
        λ_max(A'PA − P): must be < 0 for either certified verdict.
    n_negative, n_unstable
        Negative eigenvalues of P and eigenvalues of A with |λ| > 1 (the
        inertia theorem says they are equal when the Stein equation is solved).
    rate_bound
        Certified bound on the per-step decay of the P-norm,
        sqrt(1 − λ_min(Q, P)) (stable verdict only, else NaN).
    """

    spectral_radius: float
    verdict: str
    P: np.ndarray
    P_eigs: np.ndarray
    residual: float
    backward_error: float
    decrease_max_eig: float
    n_negative: int
    n_unstable: int
    rate_bound: float

    @property
    def agrees(self) -> bool:
        """The certified verdict matches the eigenvalues, inertia included."""
        if self.verdict == "stable":
            return self.spectral_radius < 1.0 and self.n_negative == 0
        if self.verdict == "unstable":
            return self.spectral_radius > 1.0 and self.n_negative == self.n_unstable
        return False

    def summary(self) -> str:
        """One line: verdict, P's extreme eigenvalues, residual."""
        if self.verdict == "stable":
            pe = f"λ_min(P) = {self.P_eigs[0]:.3g} > 0"
        else:
            neg = ", ".join(f"{v:.3g}" for v in self.P_eigs[self.P_eigs < 0])
            pe = f"P indefinite, negative eigenvalues [{neg}]"
        return (f"{self.verdict}: {pe}, λ_max(A'PA−P) = {self.decrease_max_eig:.3g}, "
                f"residual {self.residual:.2g}")


def lyapunov_certificate(A: np.ndarray, Q: np.ndarray | None = None) -> LyapunovCertificate:
    """Solve A'PA − P = −Q and re-check the certificate with numpy.

    Parameters
    ----------
    A
        Discrete-time system matrix (n × n), per step.
    Q
        Positive-definite right-hand side (default: identity, in the state's units).

    Returns
    -------
    LyapunovCertificate
        ``stable`` when P ≻ 0 and A'PA − P ≺ 0 (both by ``eigvalsh``); ``unstable``
        when P has a negative eigenvalue while A'PA − P ≺ 0 — then V = x'Px
        strictly decreases along every trajectory, so from a state with
        V < 0 the state cannot tend to zero; otherwise ``inconclusive``.
    """
    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    Q = np.eye(n) if Q is None else np.asarray(Q, dtype=float)
    rho = float(np.max(np.abs(np.linalg.eigvals(A))))
    n_unst = int(np.sum(np.abs(np.linalg.eigvals(A)) > 1.0))
    try:
        P = solve_discrete_lyapunov(A.T, Q)  # solves A' P A - P + Q = 0
    except (np.linalg.LinAlgError, ValueError):
        nan = float("nan")
        return LyapunovCertificate(rho, "inconclusive", np.full((n, n), np.nan),
                                   np.full(n, np.nan), nan, nan, nan, 0, n_unst, nan)
    P = 0.5 * (P + P.T)
    if not np.all(np.isfinite(P)):
        nan = float("nan")
        return LyapunovCertificate(rho, "inconclusive", P, np.full(n, np.nan), nan, nan, nan,
                                   0, n_unst, nan)
    R = A.T @ P @ A - P
    resid = float(np.linalg.norm(R + Q) / np.linalg.norm(Q))
    nP = float(np.linalg.norm(P))
    berr = float(np.linalg.norm(R + Q)
                 / (np.linalg.norm(A.T @ P @ A) + nP + np.linalg.norm(Q)))
    dec = float(np.max(np.linalg.eigvalsh(0.5 * (R + R.T))))
    pe = np.linalg.eigvalsh(P)
    # eigvalsh is backward stable: eigenvalues within ~n eps |P| of the exact ones
    tolP = 10 * n * np.finfo(float).eps * float(np.max(np.abs(pe)))
    n_neg = int(np.sum(pe < -tolP))
    # The verdict rests on the re-checked inequalities alone: any P with P > 0 and
    # A'PA - P < 0 proves stability, whether or not it solves the equation exactly.
    if dec < 0 and pe[0] > tolP:
        from scipy.linalg import eigvalsh

        g = float(np.min(eigvalsh(Q, P)))  # V(Ax) <= (1 - g) V(x)
        verdict, bound = "stable", math.sqrt(max(0.0, 1.0 - g))
    elif dec < 0 and n_neg > 0:
        verdict, bound = "unstable", float("nan")
    else:
        verdict, bound = "inconclusive", float("nan")
    return LyapunovCertificate(rho, verdict, P, pe, resid, berr, dec, n_neg, n_unst, bound)


# ------------------------------------------------------------- simulation
class _StartStepper(LinearStepper):
    """The closed loop's ZOH stepper, reset to a given initial state instead of 0."""

    def __init__(self, x0: np.ndarray, plant: LinearPlant, sim_dt: float, n_block: int) -> None:
        super().__init__(plant, sim_dt, n_block)
        self._x0 = np.array(x0, dtype=float)

    def reset(self) -> tuple[np.ndarray, float]:
        self.x = self._x0.copy()
        self.X = 0.0
        return self.x, self.X


@dataclass(frozen=True, eq=False)
class _StartSetup(Setup):
    """A :class:`Setup` whose linear runs start from ``x0`` (everything else unchanged)."""

    x0: np.ndarray | None = None

    def make_stepper(self, kind: str) -> Any:
        if kind != "linear":
            raise ValueError("the decay runs use the linear ZOH plant")
        return _StartStepper(self.x0, self.plant, self.mpc.sim_dt, self.mpc.steps_per_update)


def zero_reference(cfg: Config, duration: float | None = None) -> Config:
    """The configuration without intent bounds and with both paths 0 for the whole run.

    The ramps and the obstacle are moved to X = 1e7 m, beyond any preview, so
    σ ≡ 0 and the references vanish for every weight set.
    """
    vals: dict[str, Any] = {"mpc.theta_max": "none",
                            "scenario.ramp_up": [_FAR, _FAR + 1.0],
                            "scenario.ramp_down": [_FAR + 2.0, _FAR + 3.0],
                            "scenario.obstacle_x": _FAR}
    if duration is not None:
        dt = cfg["mpc.dt"]
        vals["scenario.duration"] = round(duration / dt) * dt
    return cfg.with_values(vals)


@dataclass(frozen=True)
class DecayRun:
    """A simulated run from an initial state, against the closed-loop matrix.

    Attributes
    ----------
    t
        Update instants after each update period, s (k = 1..K).
    norms
        |x_k|_2 of the simulated state at the update instants (mixed units, as the state).
    predicted
        |A_cl^k x0|_2, the closed-loop matrix's own propagation.
    propagation_error
        max_k |x_k − A_cl^k x0| / max_k |A_cl^k x0|.
    rate
        Per-update rate estimated from the simulated run (:func:`empirical_rate`).
    max_kkt
        Largest KKT residual of the run's updates (rad): the solver's certificate.
    """

    t: np.ndarray
    norms: np.ndarray
    predicted: np.ndarray
    propagation_error: float
    rate: float
    max_kkt: float


def simulate_decay(cfg: Config, mode: str, x0: np.ndarray, w_hr: float, w_ar: float,
                   duration: float, cl: ClosedLoop | None = None) -> DecayRun:
    """Run :func:`hsc_verify.sim.engine.run` from ``x0`` with zero references and no bounds.

    Parameters
    ----------
    cfg
        Configuration (bounds and references are removed here).
    mode
        Interaction mode.
    x0
        Initial state (8,), units of :data:`hsc_verify.plant.linear.STATES`.
    w_hr, w_ar
        Convention weights on the right path.
    duration
        Simulated time, s (rounded to whole updates).
    cl
        The closed loop to compare with (built from the same configuration if None).
    """
    c = zero_reference(cfg, duration)
    base = Setup.build(c, mode)
    setup = _StartSetup(**{f.name: getattr(base, f.name) for f in fields(Setup)},
                        x0=np.asarray(x0, float))
    r = run(setup, w_hr, w_ar, make_solver("exact", c), "linear", certify=True)
    spu = setup.mpc.steps_per_update
    xs = r.x[spu - 1::spu]
    if cl is None:
        cl = closed_loop(base, base.human(w_hr), base.automation(w_ar))
    pred = np.empty_like(xs)
    x = np.asarray(x0, float)
    for k in range(xs.shape[0]):
        x = cl.A_cl @ x
        pred[k] = x
    err = float(np.max(np.linalg.norm(xs - pred, axis=1)) / np.max(np.linalg.norm(pred, axis=1)))
    norms = np.linalg.norm(xs, axis=1)
    ev = cl.eigenvalues
    rate = empirical_rate(norms, ev)
    kkt = float(np.nanmax(r.kkt)) if np.any(np.isfinite(r.kkt)) else float("nan")
    return DecayRun(np.arange(1, xs.shape[0] + 1) * setup.mpc.dt, norms,
                    np.linalg.norm(pred, axis=1), err, rate, kkt)


def empirical_rate(norms: np.ndarray, eigenvalues: np.ndarray) -> float:
    """Per-step growth rate of a simulated sequence |x_k|, k = 1..K.

    Once the subdominant modes have died out, |x_k|² = ρ^{2k} (a + b cos(2kθ + φ))
    for a dominant pair ρ e^{±iθ}; log |x_k|² is fitted by least squares with
    a constant, a slope 2 log ρ and the ripple harmonics cos/sin(2jkθ), j = 1..3.
    Only the dominant argument θ and the modulus gap (to skip the transient,
    until the subdominant modes are down by 1e-6) are taken from the
    eigenvalues; the rate itself comes from the simulated data.

    Parameters
    ----------
    norms
        |x_k| (K,), positive.
    eigenvalues
        The loop's eigenvalues sorted by decreasing modulus.

    Returns
    -------
    float
        exp(slope / 2), per step (NaN when the run is too short).
    """
    K = norms.size
    mods = np.abs(eigenvalues)
    nxt = mods[mods < mods[0] * (1 - 1e-9)]
    k0 = 0
    if nxt.size and nxt[0] > 0:
        k0 = min(K // 3, math.ceil(math.log(1e-6) / math.log(nxt[0] / mods[0])))
    k = np.arange(k0, K, dtype=float)
    if k.size < 10:
        return float("nan")
    y = np.log(norms[k0:] ** 2)
    cols = [np.ones_like(k), k - k[0]]
    th = abs(float(np.angle(eigenvalues[0])))
    if th * k.size > 1e-3:  # a resolvable oscillation
        for j in (1, 2, 3):
            cols += [np.cos(2 * j * th * k), np.sin(2 * j * th * k)]
    coef = np.linalg.lstsq(np.column_stack(cols), y, rcond=None)[0]
    return float(math.exp(coef[1] / 2))


def rate_tolerance(rho: float, n_updates: int) -> float:
    """Admissible |log r_sim − log ρ|: 2 % of the exponent plus 0.03 / K.

    A run of K updates resolves a per-update exponent to about its ripple
    divided by K; the 2 % covers the ripple fit's bias.
    """
    return 0.02 * abs(math.log(rho)) + 0.03 / max(1, n_updates)


# ------------------------------------------------------------------ sweeps
def _rho_and_cert(setup: Setup, w_H: Weights, w_A: Weights,
                  blocks: tuple[np.ndarray, np.ndarray] | None = None
                  ) -> tuple[ClosedLoop, LyapunovCertificate]:
    cl = closed_loop(setup, w_H, w_A, blocks)
    return cl, lyapunov_certificate(cl.A_cl)


def plant_poles(cfg: Config, ratios: np.ndarray) -> dict[str, np.ndarray]:
    """Continuous poles of the linear plant (rad/s) against the impedance ratio.

    Returns
    -------
    dict
        ``{"none": (R, 8) complex, "trail": (R, 8) complex}`` for z_A = ρ z_H.
    """
    from ..params import PlantParams

    out = {}
    for rt in ("none", "trail"):
        p = PlantParams.from_config(cfg.with_values({"plant.road_torque": rt}))
        P = np.empty((ratios.size, 8), complex)
        for i, rho in enumerate(ratios):
            z = Impedances.from_ratio(cfg["human.k"], cfg["human.b"], float(rho))
            ev = np.linalg.eigvals(linear_plant(p, z).A)
            P[i] = ev[np.lexsort((ev.imag, ev.real))]
        out[rt] = P
    return out


# ----------------------------------------------------------------- figures
def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _fig_weight_maps(out: Path, grids: dict[str, Any]) -> str:
    plt = _plt()
    fig, axs = plt.subplots(2, 3, figsize=(13, 8), constrained_layout=True)
    w = grids["w"]
    th = grids["w_theta"]
    allv = np.concatenate([np.ravel(grids["conv"][m]) for m in MODES]
                          + [np.ravel(grids["effort"][m]) for m in MODES])
    vmin, vmax = float(np.min(allv)), float(np.max(allv))
    for j, m in enumerate(MODES):
        R = grids["conv"][m]
        ax = axs[0, j]
        im = ax.pcolormesh(w, w, R.T, shading="nearest", vmin=vmin, vmax=vmax, cmap="viridis")
        spread = float(np.max(R) - np.min(R))
        ax.set_title(f"{m}: ρ(A_cl) = {np.mean(R):.5f}\n(spread over grid {spread:.1e})",
                     fontsize=10)
        ax.set_xlabel("w_HR (human weight on right path)")
        ax.set_ylabel("w_AR (automation weight on right path)")
        R2 = grids["effort"][m]
        ax = axs[1, j]
        ax.pcolormesh(th, th, R2.T, shading="gouraud", vmin=vmin, vmax=vmax, cmap="viridis")
        cs = ax.contour(th, th, R2.T, levels=[0.96, 0.97, 0.98, 0.99, 0.995, 0.999],
                        colors="w", linewidths=0.8)
        ax.clabel(cs, fontsize=7, fmt="%.3f")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_title(f"{m}: vs effort weights w_Hθ, w_Aθ", fontsize=10)
        ax.set_xlabel("w_Hθ (human effort weight)")
        ax.set_ylabel("w_Aθ (automation effort weight)")
    fig.colorbar(im, ax=axs, shrink=0.8, label="spectral radius ρ(A_cl) per update (dt = 0.02 s)")
    fig.suptitle("Unbounded Nash closed loop: spectral radius over the weights "
                 "(top: convention grid, flat; bottom: effort weights)")
    fig.savefig(out / "stability_weight_maps.png", dpi=110)
    plt.close(fig)
    return "stability_weight_maps.png"


def _fig_speed_ratio(out: Path, sw: dict[str, Any]) -> str:
    plt = _plt()
    fig, axs = plt.subplots(1, 3, figsize=(15, 4.6), constrained_layout=True)
    v, r = sw["v"], sw["ratio"]
    vmin = min(float(np.min(sw[k])) for k in ("none", "trail"))
    vmax = max(float(np.max(sw[k])) for k in ("none", "trail"))
    for ax, rt in zip(axs[:2], ("none", "trail"), strict=True):
        im = ax.pcolormesh(r, v, sw[rt], shading="nearest", vmin=vmin, vmax=vmax, cmap="viridis")
        cs = ax.contour(r, v, sw[rt], levels=[0.96, 0.97, 0.98, 0.99, 0.995], colors="w",
                        linewidths=0.8)
        ax.clabel(cs, fontsize=7, fmt="%.3f")
        ax.set_xscale("log")
        ax.set_xlabel("impedance ratio ρ_z = k_A/k_H")
        ax.set_ylabel("speed v_x [m/s]")
        ax.set_title(f"road torque = {rt}: max ρ(A_cl) = {np.max(sw[rt]):.4f}")
        for rr in (0.1, 1.0, 10.0):
            ax.axvline(rr, color="w", ls=":", lw=0.7)
    fig.colorbar(im, ax=axs[:2], label="spectral radius per update")
    ax = axs[2]
    for rt, ls in (("none", "-"), ("trail", "--")):
        for i in range(0, v.size, max(1, v.size // 5)):
            ax.semilogx(r, sw[rt][i], ls, lw=1.2, label=f"{rt}, v_x={v[i]:.0f} m/s")
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xlabel("impedance ratio ρ_z")
    ax.set_ylabel("spectral radius per update")
    ax.set_title("cuts at fixed speed (1 = stability limit)")
    ax.legend(fontsize=7, ncol=2)
    fig.savefig(out / "stability_speed_ratio.png", dpi=110)
    plt.close(fig)
    return "stability_speed_ratio.png"


def _envelope(norms: np.ndarray, rho: float) -> np.ndarray:
    """c ρ^k with c = max over the last third of |x_k| / ρ^k: the predicted envelope."""
    k = np.arange(1, norms.size + 1)
    tail = slice(2 * norms.size // 3, None)
    logc = float(np.max(np.log(norms[tail]) - k[tail] * math.log(rho)))
    return np.exp(logc + k * math.log(rho))


def _fig_decay(out: Path, runs: list[dict[str, Any]]) -> str:
    plt = _plt()
    stable = [r for r in runs if r["cert"].verdict == "stable"]
    other = [r for r in runs if r["cert"].verdict != "stable"]
    fig, axs = plt.subplots(1, 2, figsize=(13, 4.8), constrained_layout=True)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, r in enumerate(stable):
        d: DecayRun = r["decay"]
        c = colors[i % len(colors)]
        rho = r["cert"].spectral_radius
        axs[0].semilogy(d.t, d.norms, color=c, lw=1.3,
                        label=f"{r['label']}: sim rate {d.rate:.5f}, ρ={rho:.5f}")
        axs[0].semilogy(d.t, _envelope(d.norms, rho), color=c, ls=":", lw=1)
    axs[0].set_xlabel("t [s]")
    axs[0].set_ylabel("|x_k| (simulated, at updates)")
    axs[0].set_title("stable loops: simulated |x_k| (solid), envelope c·ρ^k (dotted)",
                     fontsize=10)
    axs[0].legend(fontsize=7)
    for i, r in enumerate(other):
        d = r["decay"]
        c = colors[(i + 6) % len(colors)]
        rho = r["cert"].spectral_radius
        axs[1].plot(d.t, d.norms, color=c, lw=1.0,
                    label=f"{r['label']}: sim rate−1 = {d.rate - 1:.3g}, ρ−1 = {rho - 1:.3g}")
        axs[1].plot(d.t, _envelope(d.norms, rho), color=c, ls="--", lw=1.2)
    axs[1].set_xlabel("t [s]")
    axs[1].set_ylabel("|x_k| (simulated, at updates)")
    axs[1].set_title("unstable (paper_literal, dt = 2 ms): |x_k| (solid), c·ρ^k (dashed)",
                     fontsize=10)
    axs[1].legend(fontsize=7, loc="upper left")
    fig.savefig(out / "stability_decay.png", dpi=110)
    plt.close(fig)
    return "stability_decay.png"


def _fig_poles(out: Path, ratios: np.ndarray, poles: dict[str, np.ndarray]) -> str:
    plt = _plt()
    fig, axs = plt.subplots(2, 3, figsize=(15, 8.6), constrained_layout=True)
    lr = np.log10(ratios)
    for row, rt in enumerate(("none", "trail")):
        P = poles[rt]
        c = np.repeat(lr, P.shape[1])
        for ax in axs[row, :2]:
            sc = ax.scatter(P.real.ravel(), P.imag.ravel(), c=c, s=5, cmap="plasma",
                            vmin=lr[0], vmax=lr[-1])
            for rr, mk in ((0.1, "s"), (1.0, "o"), (10.0, "^")):
                i = int(np.argmin(np.abs(ratios - rr)))
                ax.plot(P[i].real, P[i].imag, mk, mfc="none", mec="k", ms=7,
                        label=f"mode ρ_z = {rr:g}")
            ax.axvline(0, color="k", lw=0.6)
            ax.set_xlabel("Re s [1/s]")
            ax.set_ylabel("Im s [rad/s]")
            ax.legend(fontsize=7, loc="lower left")
        axs[row, 0].set_title(f"road torque {rt}: all poles (torsion pair ≈ ±426j)",
                              fontsize=10)
        axs[row, 1].set_xlim(-45, 3)
        axs[row, 1].set_ylim(-26, 26)
        axs[row, 1].set_title(f"road torque {rt}: zoom (slow column, vehicle; ψ, y at 0)",
                              fontsize=10)
        ax = axs[row, 2]
        for j in range(P.shape[1]):
            ax.semilogx(ratios, P[:, j].real, ".", ms=2.5, color="tab:blue")
        ax.set_yscale("symlog", linthresh=1.0)
        ax.set_xlabel("impedance ratio ρ_z = k_A/k_H")
        ax.set_ylabel("Re s [1/s] (symlog)")
        ax.set_title(f"road torque {rt}: Re s vs ρ_z (ψ, y at 0)", fontsize=10)
        for rr in (0.1, 1.0, 10.0):
            ax.axvline(rr, color="0.6", ls=":", lw=0.8)
        ax.axhline(0, color="k", lw=0.6)
    fig.colorbar(sc, ax=axs[:, :2], shrink=0.6, label="log10 ρ_z (k_A/k_H)")
    fig.savefig(out / "stability_plant_poles.png", dpi=110)
    plt.close(fig)
    return "stability_plant_poles.png"


# ------------------------------------------------------------------ report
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


def stability_report(cfg: Config, out: str | Path, settings: StabilitySettings | None = None,
                     quiet: bool = True) -> tuple[bool, list[Section], dict[str, Any]]:
    """Compute every stability result, write ``stability.md``/``.json`` and figures.

    Returns
    -------
    (all checks passed, sections, meta)
    """
    st = settings or StabilitySettings()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()

    def log(msg: str) -> None:
        if not quiet:
            sys.stderr.write(f"stability: {msg}\n")

    cfg0 = cfg.with_values({"mpc.theta_max": "none"})
    w_hr0, w_ar0 = cfg["human.w_R"], cfg["automation.w_R"]
    secs: list[Section] = []

    # ---- 1. the loop's construction and the y feedback
    log("closed-loop matrices...")
    s_con = Section("Construction of the exact closed loop", intro=(
        "Without bounds the Nash law is U* = M⁻¹(coef ⊙ A σG) + K_full x0 with "
        "K_full = −M⁻¹ G'Φ; the first moves θ_H = U*[0], θ_A = U*[N_c] are held for one "
        "update (mpc.dt) while the ZOH plant steps at mpc.sim_dt. Sampled at the updates: "
        "x⁺ = (A_blk + B_blk K) x + reference terms, A_blk = Ad_sim^spu, "
        "B_blk = Σ_{i<spu} Ad_sim^i Bd_sim[:, θ_H, θ_A]. The weights used in the tables are "
        f"the configuration's (w_HR = {w_hr0:g}, w_AR = {w_ar0:g}, convention w_L = 1 − w_R). "
        "The analysis removes the intent bounds (mpc.theta_max = none); with bounds the law "
        "equals this one wherever no bound is active, so the verdicts are also the bounded "
        "loop's local verdicts around the straight-ahead equilibrium."))
    base = Setup.build(cfg0, "neutral")
    A_blk, B_blk = block_matrices(base.plant, base.mpc.sim_dt, base.mpc.steps_per_update)
    Ad_u, Bd_u = zoh(base.plant.A, base.plant.B, base.mpc.dt)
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
    kt = ["| state | " + " | ".join(STATES) + " |", "|---|" + "---|" * 8]
    for name, row in zip(("θ_H", "θ_A"), cl0.K, strict=True):
        kt.append(f"| K row {name} (neutral) | " + " | ".join(f"{v:.3g}" for v in row) + " |")
    s_con.tables.append("\n".join(kt))
    secs.append(s_con)

    # ---- 2. the verdict table with certificates and simulated runs
    log("verdicts, Lyapunov certificates and simulated runs...")
    s_ver = Section("Verdicts: spectral radius, Lyapunov certificate, simulated run", intro=(
        "Each row: ρ(A_cl) per update; the Stein solution P of A'PA − P = −I (identity in the "
        "state's units), re-checked with numpy (P ≻ 0 and λ_max(A'PA − P) < 0 prove "
        "stability; an indefinite P with λ_max(A'PA − P) < 0 proves instability, and the "
        "count of its negative eigenvalues must equal the count of |λ| > 1); the residual "
        "|A'PA − P + Q|/|Q| and the backward error |A'PA − P + Q|/(|A'PA| + |P| + |Q|) (the "
        "first grows with |P| ~ 1/(1 − ρ²) near the unit circle; the second is the solver's "
        "accuracy); and a run of the real closed-loop code "
        "(hsc_verify.sim.engine.run, exact solver, linear ZOH plant, mpc.theta_max = none, "
        "paths moved out of reach so the references are 0) from x0 = "
        f"{list(st.x0)} (units of the states; y0 = {st.x0[iy]} m). The run's states at the "
        "updates must equal A_cl^k x0 (same law, rounding only), and its growth rate (a "
        "least-squares fit of log|x_k|² with the dominant pair's ripple harmonics, after the "
        "transient) must match ρ. `rate bound` is the certified bound sqrt(1 − λ_min(Q,P)) "
        "on the P-norm's decay per update (loose with Q = I)."))
    x0 = np.asarray(st.x0, float)
    cases: list[tuple[str, Config, str, float]] = []
    for mode in MODES:
        cases.append((f"default / {mode}", cfg0, mode, st.decay_duration))
    cfg_trail = cfg0.with_values({"plant.road_torque": "trail"})
    for mode in MODES:
        cases.append((f"trail / {mode}", cfg_trail, mode, st.decay_duration))
    from ..config import load_config

    pl = load_config("paper_literal")
    lit = cfg0.with_values({"mpc.dt": pl["mpc.dt"], "mpc.sim_dt": pl["mpc.sim_dt"]})
    for mode in MODES:
        cases.append((f"paper_literal / {mode}", lit, mode, st.literal_duration))
    rows = ["| case | dt [s] | ρ(A_cl) | dominant λ | verdict | P eigenvalues | "
            "λ_max(A'PA−P) | ‖A'PA−P+Q‖/‖Q‖ | backward error | simulated rate | "
            "log-rate error / tol | sim vs A_cl^k | rate bound |", "|---" * 13 + "|"]
    runs: list[dict[str, Any]] = []
    for label, c, mode, dur in cases:
        su = Setup.build(c, mode)
        cl = closed_loop(su, su.human(w_hr0), su.automation(w_ar0))
        cert = lyapunov_certificate(cl.A_cl)
        dec = simulate_decay(c, mode, x0, w_hr0, w_ar0, dur, cl)
        runs.append({"label": label, "cert": cert, "decay": dec, "cl": cl})
        lam = cl.eigenvalues[0]
        pe = (f"min {cert.P_eigs[0]:.3g}, max {cert.P_eigs[-1]:.3g}" if cert.verdict == "stable"
              else "negative: " + ", ".join(f"{v:.3g}" for v in cert.P_eigs[cert.P_eigs < 0])
              + f"; max {cert.P_eigs[-1]:.3g}")
        lerr = abs(math.log(dec.rate) - math.log(cert.spectral_radius))
        ltol = rate_tolerance(cert.spectral_radius, dec.norms.size)
        same_side = (dec.rate < 1) == (cert.spectral_radius < 1)
        rows.append(
            f"| {label} | {su.mpc.dt:g} | {cert.spectral_radius:.7f} | "
            f"{abs(lam):.7f}∠{np.angle(lam):.4g} rad | **{cert.verdict}** | {pe} | "
            f"{cert.decrease_max_eig:.3g} | {cert.residual:.2g} | {cert.backward_error:.2g} | "
            f"{dec.rate:.7f} | {lerr:.2g} / {ltol:.2g} | {dec.propagation_error:.2g} | "
            + (f"{cert.rate_bound:.6f}" if cert.verdict == "stable" else "—") + " |")
        s_ver.checks.append(Check(
            f"{label}: Lyapunov verdict agrees with ρ = {cert.spectral_radius:.6f}",
            cert.backward_error, LYAP_BACKWARD_TOL,
            cert.agrees and cert.backward_error <= LYAP_BACKWARD_TOL,
            cert.summary() + f" (relative to |Q|); n_neg(P) = {cert.n_negative}, "
            f"#|λ|>1 = {cert.n_unstable}; measured: backward error"))
        s_ver.checks.append(Check(
            f"{label}: simulated run = A_cl^k x0 (relative)", dec.propagation_error,
            PROPAGATION_RTOL, dec.propagation_error <= PROPAGATION_RTOL,
            f"{dec.norms.size} updates; the run's max KKT residual {dec.max_kkt:.1e} rad"))
        s_ver.checks.append(Check(
            f"{label}: simulated rate vs ρ (|log r_sim − log ρ|)", lerr, ltol,
            lerr <= ltol and same_side,
            f"simulated {dec.rate:.8f} per update, predicted {cert.spectral_radius:.8f}; "
            f"{'both' if same_side else 'NOT both'} on the same side of 1"))
        s_ver.data[label] = {
            "spectral_radius": cert.spectral_radius, "verdict": cert.verdict,
            "eigenvalues_re": cl.eigenvalues.real, "eigenvalues_im": cl.eigenvalues.imag,
            "P_eigs": cert.P_eigs, "stein_residual": cert.residual,
            "stein_backward_error": cert.backward_error,
            "decrease_max_eig": cert.decrease_max_eig, "simulated_rate": dec.rate,
            "propagation_error": dec.propagation_error, "rate_bound": cert.rate_bound,
            "K": cl.K, "dt": su.mpc.dt}
    s_ver.tables.append("\n".join(rows))
    s_ver.figures.append((_fig_decay(out, runs),
                          "Simulated runs of the real closed loop (hsc_verify.sim.engine.run, "
                          "exact solver, no bounds, zero references) from x0: |x_k| at the "
                          "updates against the predicted rate ρ^k. Left: the stable default "
                          "and trail loops; right: paper_literal (0.2 s preview), whose "
                          "dominant pair lies just outside the unit circle."))
    secs.append(s_ver)

    # ---- 3. the weight maps
    log("weight maps...")
    s_w = Section("Spectral radius over the weights", intro=(
        "Top row: the convention grid (w_HR, w_AR) ∈ [0, 1]² "
        f"({st.weight_grid}×{st.weight_grid}) per mode. Under the convention q_i = w_iR + "
        "w_iL = 1, so the potential Hessian M = G'G + diag(N_p/N_c · w_iθ/q_i I) and G'Φ do "
        "not depend on (w_HR, w_AR): the weights enter only the reference term coef ⊙ AσG, "
        "and the spectral radius is the same at every grid point (checked below). Bottom row: "
        "what does move it — the effort weights w_Hθ, w_Aθ (0.01…100, "
        f"{st.effort_grid}×{st.effort_grid} log grid, the configuration's w_HR, w_AR): the "
        "larger both efforts, the weaker the feedback and the closer ρ to 1 (the open-loop "
        "plant's integrators). Every grid point also has its Lyapunov "
        "certificate computed and checked against its eigenvalues."))
    wgrid = np.linspace(0.0, 1.0, st.weight_grid)
    thgrid = np.geomspace(0.01, 100.0, st.effort_grid)
    grids: dict[str, Any] = {"w": wgrid, "w_theta": thgrid, "conv": {}, "effort": {}}
    n_ok = n_all = 0
    worst_res = 0.0
    for mode in MODES:
        su = Setup.build(cfg0, mode)
        blk = block_matrices(su.plant, su.mpc.sim_dt, su.mpc.steps_per_update)
        R = np.empty((wgrid.size, wgrid.size))
        for i, a in enumerate(wgrid):
            for j, b in enumerate(wgrid):
                _, ce = _rho_and_cert(su, su.human(float(a)), su.automation(float(b)), blk)
                R[i, j] = ce.spectral_radius
                n_all += 1
                n_ok += ce.agrees and ce.backward_error <= LYAP_BACKWARD_TOL
                worst_res = max(worst_res, ce.backward_error)
        R2 = np.empty((thgrid.size, thgrid.size))
        for i, a in enumerate(thgrid):
            for j, b in enumerate(thgrid):
                _, ce = _rho_and_cert(su, Weights.convention(w_hr0, float(a)),
                                      Weights.convention(w_ar0, float(b)), blk)
                R2[i, j] = ce.spectral_radius
                n_all += 1
                n_ok += ce.agrees and ce.backward_error <= LYAP_BACKWARD_TOL
                worst_res = max(worst_res, ce.backward_error)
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
    s_w.figures.append((_fig_weight_maps(out, grids),
                        "Spectral radius of the unbounded Nash closed loop per mode. Top: "
                        "over the convention weights (w_HR, w_AR) — constant, because the "
                        "feedback gain does not depend on them; bottom: over the effort "
                        "weights (w_Hθ, w_Aθ)."))
    secs.append(s_w)

    # ---- 4. speed and impedance ratio
    log("speed x impedance-ratio sweep...")
    s_s = Section("Spectral radius over speed and impedance ratio", intro=(
        f"v_x ∈ [{st.speeds[0]:g}, {st.speeds[1]:g}] m/s ({st.speeds[2]} points) × "
        f"ρ_z = k_A/k_H ∈ [{st.ratios[0]:g}, {st.ratios[1]:g}] ({st.ratios[2]} points, "
        "log), both road-torque models, the configuration's weights. Each point rebuilds "
        "the plant, the prediction and the gain; each has its Lyapunov certificate."))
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
                _, ce = _rho_and_cert(su, su.human(w_hr0), su.automation(w_ar0))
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
    s_s.figures.append((_fig_speed_ratio(out, sw),
                        "Spectral radius per update over speed and impedance ratio (left: no "
                        "road torque; middle: trail road torque; right: cuts at fixed speed). "
                        "Slower driving (less lateral authority per intent) and the trail's "
                        "aligning torque both push ρ towards 1; every point stays stable."))
    secs.append(s_s)

    # ---- 5. plant poles
    log("plant poles...")
    s_p = Section("The plant's own poles against the impedance ratio", intro=(
        "Continuous poles of the linear plant (8 states) for z_A = ρ_z z_H, ρ_z ∈ "
        f"[{st.ratios[0]:g}, {st.ratios[1]:g}], with and without the trail road torque. Two "
        "poles sit at s = 0 for every ρ_z: the yaw angle ψ and the lateral position y are "
        "pure integrators, which is why the open-loop plant is only marginally stable and the "
        "controller's y feedback is needed."))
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
    s_p.figures.append((_fig_poles(out, ratios, poles),
                        "Plant poles against the impedance ratio (colour log10 ρ_z; circles: "
                        "no road torque, crosses: trail). Left: all, with the torsion-bar "
                        "pair near ±426j; middle: zoom; right: each pole's decay rate −Re s "
                        "vs ρ_z (symlog)."))
    secs.append(s_p)

    from .._version import __version__

    meta = {"version": __version__, "elapsed_s": round(time.perf_counter() - t0, 1),
            "w_HR": w_hr0, "w_AR": w_ar0}
    ok = write_report(out, "Closed-loop stability of the unbounded Nash MPC", secs, meta,
                      stem="stability")
    return ok, secs, meta


def stability_command(cfg: Config, args: argparse.Namespace) -> int:
    """``hsc-verify stability --out DIR``: 0 when every check passes, else 1."""
    quiet = bool(getattr(args, "quiet", False))
    ok, secs, meta = stability_report(cfg, args.out, quiet=quiet)
    if not quiet:
        nfail = sum(1 for s in secs for c in s.checks if not (c.passed or c.finding))
        sys.stderr.write(f"stability: {'all checks passed' if ok else f'{nfail} FAILED'} in "
                         f"{meta['elapsed_s']} s; report in {Path(args.out) / 'stability.md'}\n")
    return 0 if ok else 1
