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

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.linalg import eigvalsh

from ..config import Config
from ..game.potential import WeightedGame
from ..params import Impedances, PlantParams, Weights
from ..plant.linear import NX, LinearPlant, linear_plant
from ..sim import Setup, run
from ..solvers import make_solver
from .lti_stability import lyapunov_solution
from .verdicts import StabilityVerdict

__all__ = [
    "GRID_FLAT_ATOL",
    "LYAP_BACKWARD_TOL",
    "PROPAGATION_RTOL",
    "ClosedLoop",
    "DecayRun",
    "LyapunovCertificate",
    "StabilityVerdict",
    "block_matrices",
    "closed_loop",
    "empirical_rate",
    "lyapunov_certificate",
    "nash_feedback",
    "plant_poles",
    "rate_tolerance",
    "simulate_decay",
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
    K_full : ndarray (2 N_c, NX)
        U* = K_full x0 + (reference terms), rad per state unit.
    K : ndarray (2, NX)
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
    A_blk : ndarray (NX, NX)
        Ad_sim^spu.
    B_blk : ndarray (NX, 2)
        Σ_{i<spu} Ad_sim^i Bd_sim for the inputs θ_H, θ_A (rad → state).

    Notes
    -----
    The power stack is :meth:`hsc_verify.plant.discrete.DiscretePlant.block`,
    the one shared with the closed-loop engine and the horizon game (the same
    recursion as the hand loop it replaced: bit-identical results).
    """
    A_blk, B_full = plant.discrete(sim_dt).block(spu)
    return A_blk, np.ascontiguousarray(B_full[:, :2])  # tau_V (input 3) is not fed back


@dataclass(frozen=True)
class ClosedLoop:
    """The exact update-rate closed loop x⁺ = A_cl x of one weight pair.

    Attributes
    ----------
    A_cl
        A_blk + B_blk K (NX × NX), per update period ``dt``.
    A_blk, B_blk
        The held-input plant over one period (NX × NX, NX × 2).
    K, K_full
        First-move gain (2 × NX) and the whole horizon's gain (2 N_c × NX), rad per state unit.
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

    def certificate(self, Q: np.ndarray | None = None) -> LyapunovCertificate:
        """The loop's Lyapunov (Stein) certificate (:func:`lyapunov_certificate`, Q = I)."""
        return lyapunov_certificate(self.A_cl, Q)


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

    Returns
    -------
    ClosedLoop
        The loop x⁺ = (A_blk + B_blk K) x per update period.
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
        :attr:`~StabilityVerdict.STABLE` (P ≻ 0 and A'PA − P ≺ 0),
        :attr:`~StabilityVerdict.UNSTABLE` (P has a negative eigenvalue and
        A'PA − P ≺ 0) or :attr:`~StabilityVerdict.INCONCLUSIVE`.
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
    verdict: StabilityVerdict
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
        if self.verdict is StabilityVerdict.STABLE:
            return self.spectral_radius < 1.0 and self.n_negative == 0
        if self.verdict is StabilityVerdict.UNSTABLE:
            return self.spectral_radius > 1.0 and self.n_negative == self.n_unstable
        return False

    def summary(self) -> str:
        """One line: verdict, P's extreme eigenvalues, residual."""
        if self.verdict is StabilityVerdict.STABLE:
            pe = f"λ_min(P) = {self.P_eigs[0]:.3g} > 0"
        else:
            neg = ", ".join(f"{v:.3g}" for v in self.P_eigs[self.P_eigs < 0])
            pe = f"P indefinite, negative eigenvalues [{neg}]"
        return (f"{self.verdict}: {pe}, λ_max(A'PA−P) = {self.decrease_max_eig:.3g}, "
                f"residual {self.residual:.2g}")


def lyapunov_certificate(A: np.ndarray, Q: np.ndarray | None = None) -> LyapunovCertificate:
    """Solve A'PA − P = −Q and re-check the certificate with numpy.

    The solve and the re-check are the general check's
    (:func:`~hsc_verify.analysis.lti_stability.lyapunov_solution`, the one
    behind :func:`~hsc_verify.analysis.lti_stability.check_stability`);
    the verdict below adds the inertia argument for instability.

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
    sol = lyapunov_solution(A, Q, discrete=True)  # A' P A - P + Q = 0, re-checked
    if sol is None:  # the solver failed or returned non-finite entries
        nan = float("nan")
        return LyapunovCertificate(rho, StabilityVerdict.INCONCLUSIVE, np.full((n, n), np.nan),
                                   np.full(n, np.nan), nan, nan, nan, 0, n_unst, nan)
    P, pe, dec = sol.P, sol.P_eigs, sol.decrease_max_eig
    # eigvalsh is backward stable: eigenvalues within ~n eps |P| of the exact ones
    n_neg = int(np.sum(pe < -sol.round_P))
    # The verdict rests on the re-checked inequalities alone: any P with P > 0 and
    # A'PA - P < 0 proves stability, whether or not it solves the equation exactly.
    if dec < 0 and pe[0] > sol.round_P:
        g = float(np.min(eigvalsh(Q, P)))  # V(Ax) <= (1 - g) V(x)
        verdict, bound = StabilityVerdict.STABLE, math.sqrt(max(0.0, 1.0 - g))
    elif dec < 0 and n_neg > 0:
        verdict, bound = StabilityVerdict.UNSTABLE, float("nan")
    else:
        verdict, bound = StabilityVerdict.INCONCLUSIVE, float("nan")
    return LyapunovCertificate(rho, verdict, P, pe, sol.residual, sol.backward_error, dec, n_neg,
                               n_unst, bound)


def zero_reference(cfg: Config, duration: float | None = None) -> Config:
    """The configuration without intent bounds and with both paths 0 for the whole run.

    The ramps and the obstacle are moved to X = 1e7 m, beyond any preview, so
    σ ≡ 0 and the references vanish for every weight set.

    Parameters
    ----------
    cfg
        The configuration to modify.
    duration
        Simulated time, s (rounded to whole updates ``mpc.dt``); None keeps it.

    Returns
    -------
    Config
        The modified configuration.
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
        Initial state (NX,), units of :data:`hsc_verify.plant.linear.STATES`.
    w_hr, w_ar
        Convention weights on the right path.
    duration
        Simulated time, s (rounded to whole updates).
    cl
        The closed loop to compare with (built from the same configuration if None).

    Returns
    -------
    DecayRun
        The run's norms at the updates against A_cl^k x0, and its rate.
    """
    c = zero_reference(cfg, duration)
    setup = Setup.build(c, mode)
    x0 = np.asarray(x0, float).reshape(NX)
    r = run(setup, w_hr, w_ar, make_solver("exact", c), "linear", certify=True, x0=x0)
    spu = setup.mpc.steps_per_update
    xs = r.x[spu - 1::spu]
    if cl is None:
        cl = closed_loop(setup, setup.human(w_hr), setup.automation(w_ar))
    pred = np.empty_like(xs)
    x = x0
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

    Parameters
    ----------
    rho
        Predicted rate (spectral radius) per update.
    n_updates
        Length K of the simulated run, updates.

    Returns
    -------
    float
        The tolerance on the log-rate, dimensionless.
    """
    return 0.02 * abs(math.log(rho)) + 0.03 / max(1, n_updates)


# ------------------------------------------------------------------ poles
def plant_poles(cfg: Config, ratios: np.ndarray) -> dict[str, np.ndarray]:
    """Continuous poles of the linear plant (rad/s) against the impedance ratio.

    Parameters
    ----------
    cfg
        Configuration (plant parameters, the human impedance ``human.k``, ``human.b``).
    ratios
        Impedance ratios ρ = k_A/k_H = b_A/b_H (R,).

    Returns
    -------
    dict
        ``{"none": (R, NX) complex, "trail": (R, NX) complex}`` for z_A = ρ z_H,
        each row sorted by real then imaginary part.
    """
    out = {}
    for rt in ("none", "trail"):
        p = PlantParams.from_config(cfg.with_values({"plant.road_torque": rt}))
        P = np.empty((ratios.size, NX), complex)
        for i, rho in enumerate(ratios):
            z = Impedances.from_ratio(cfg["human.k"], cfg["human.b"], float(rho))
            ev = np.linalg.eigvals(linear_plant(p, z).A)
            P[i] = ev[np.lexsort((ev.imag, ev.real))]
        out[rt] = P
    return out
