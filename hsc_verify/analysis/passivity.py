"""Passivity of the steering column's ports: KYP LMIs on Clarabel, frequency sweeps, witnesses.

Ports (one input, one output, power-conjugate: input × output is the power
delivered to the column, W):

``hand``
    The human's hand. The human impedance (k_H, b_H) is **replaced by the
    torque input** τ_hand (N·m) applied at the wheel — the hand is a torque
    source and the human's own impedance is out of the loop; the arm inertia
    J_H stays lumped with the wheel (model.md's J1 = J_SW + J_H); the
    automation's impedance (of the mode) and the vehicle stay attached.
    Output: wheel rate ω_SW (rad/s).
``motor``
    The automation's motor. The automation impedance (k_A, b_A) is replaced
    by the motor torque τ_M (N·m, acting as n τ_M on the shaft); the human's
    impedance and the vehicle stay attached. Output: motor rate
    ω_M = n ω_S (rad/s). It does not depend on the mode (the human's
    impedance is the same in every mode).
``motor_added``
    An extra motor torque τ_M on top of the automation's impedance law (both
    impedances attached; e.g. a feed-forward or ripple torque). Output ω_M.

The vehicle's ψ and y never feed back into the column, and without the
``trail`` road torque neither do v_y and r: those states are unobservable
from the port's output. They are dropped structurally (exactly: the kept
states evolve without them) and the reduced realization is checked minimal
by the PBH test (``control.minreal`` needs slycot, which is not installed).

A port G is passive iff (KYP) some P ⪰ 0 makes
L(P, 0) = [[A'P + PA, PB − C'], [B'P − C, −(D + D')]] ⪯ 0; it is input-
feedforward passive with index ν (IFP(ν): ∫u y ≥ ν ∫u²) iff G − ν is
passive, i.e. L(P, ν) = L(P, 0) + diag(0, 2ν) ⪯ 0. The index is the largest
such ν (an LMI in P, ν), solved on Clarabel's PSD cone after a diagonal
balancing and a time scaling by the fastest pole (the torsion mode), and
cross-checked by a dense sweep: for a stable G the index equals
inf_ω Re G(jω), the ω → ∞ limit (= D = 0 here) included. Because D = 0 the
index of a passive port is exactly 0 and the LMI at ν = 0 is only
non-strictly feasible; the strict certificates are for ν = index − δ.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.linalg import matrix_balance
from scipy.optimize import minimize_scalar

from ..config import Config
from ..numerics.clarabel_ import smat, solve_sdp, svec
from ..params import MODES, Impedances, PlantParams
from ..plant.linear import STATES, linear_plant
from ..reports._report import Check, Section, write_report

__all__ = [
    "PORTS",
    "LMIResult",
    "PassivityResult",
    "PortSystem",
    "Sweep",
    "energy_certificate",
    "energy_strict_certificate",
    "frequency_sweep",
    "ifp_index",
    "ifp_index_lmi",
    "kyp_matrix",
    "margin_lmi",
    "passivity_command",
    "passivity_report",
    "passivity_verdict",
    "port_system",
    "reduce_structural",
    "riccati_certificate",
    "scaled",
    "smat",
    "strict_certificate",
    "svec",
]

#: The port names, see the module docstring.
PORTS: tuple[str, ...] = ("hand", "motor", "motor_added")
#: Tightness step of the IFP index (units of G: rad/s per N m), the brief's 1e-6.
DELTA = 1e-6
#: Largest eigenvalue of L(P, 0) admitted for the non-strict certificate at
#: nu = 0, relative to the size of the LMI's terms (LMIResult.L_scale): the
#: interior-point solution of a non-strictly feasible LMI is feasible to about
#: its tolerance times the data's size.
NONSTRICT_RTOL = 1e-7
#: LMI vs sweep on the index-vs-ratio figure: at the weakest automation impedances
#: (no road torque) the strict certificate for G + 1e-6 is below double precision,
#: so the certified index there is only a lower bound within ~2e-6 of 0.
RATIO_SWEEP_TOL = 1e-5
#: Clarabel tolerances (gap and feasibility).
SOLVER_TOL = 1e-10


def _basis(n: int) -> list[np.ndarray]:
    """smat(e_k): the symmetric matrices of the svec coordinates."""
    m = n * (n + 1) // 2
    return [smat(np.eye(m)[k], n) for k in range(m)]


# ------------------------------------------------------------------- ports
@dataclass(frozen=True)
class PortSystem:
    """A one-port LTI system (SISO), in the plant's units.

    Attributes
    ----------
    name
        ``hand``, ``motor`` or ``motor_added`` (plus the mode, road torque).
    A, B, C, D
        The (reduced) realization: u N·m → y rad/s.
    states
        Names of the kept states.
    dropped
        Names of the dropped (unobservable) states.
    full
        The 8-state (A, B, C) before the reduction.
    """

    name: str
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    states: tuple[str, ...]
    dropped: tuple[str, ...] = ()
    full: tuple[np.ndarray, np.ndarray, np.ndarray] | None = field(default=None, repr=False)

    @property
    def n(self) -> int:
        return self.A.shape[0]

    def response(self, w: np.ndarray) -> np.ndarray:
        """G(jω) at the frequencies w (rad/s), complex (len(w),)."""
        w = np.atleast_1d(np.asarray(w, float))
        n = self.n
        M = 1j * w[:, None, None] * np.eye(n)[None] - self.A[None]
        X = np.linalg.solve(M, np.broadcast_to(self.B.astype(complex), (w.size, n, 1)))
        return (self.C @ X)[:, 0, 0] + self.D[0, 0]


def reduce_structural(A: np.ndarray, B: np.ndarray, C: np.ndarray,
                      names: tuple[str, ...] = STATES) -> tuple[np.ndarray, ...]:
    """Keep the states that can influence the output (exact, structural).

    Starting from the states in C, add every state j with A[i, j] ≠ 0 for a
    kept i until nothing changes; the kept states then evolve without the
    dropped ones, so the transfer function is unchanged exactly.

    Returns
    -------
    (A_r, B_r, C_r, kept indices, dropped indices)
    """
    keep = set(np.flatnonzero(np.any(C != 0, axis=0)).tolist())
    while True:
        new = set(keep)
        for i in keep:
            new.update(np.flatnonzero(A[i] != 0).tolist())
        if new == keep:
            break
        keep = new
    k = np.array(sorted(keep))
    d = np.array(sorted(set(range(A.shape[0])) - keep), dtype=int)
    return A[np.ix_(k, k)], B[k], C[:, k], k, d


def port_system(params: PlantParams, z: Impedances, port: str) -> PortSystem:
    """The linear model of one port with the vehicle attached (see the module docstring).

    Parameters
    ----------
    params
        Plant parameters; ``road_torque = trail`` couples the vehicle back.
    z
        The impedances (the mode's automation impedance z_A, the human's z_H).
    port
        ``hand``, ``motor`` or ``motor_added``.
    """
    if port not in PORTS:
        raise ValueError(f"port = {port!r}: must be one of {', '.join(PORTS)}")
    pl = linear_plant(params, z)
    A = pl.A.copy()
    n, J1, J2 = params.belt_ratio, params.J1, params.J2
    iw, iS, ws = STATES.index("theta_SW"), STATES.index("theta_S"), STATES.index("omega_S")
    wsw = STATES.index("omega_SW")
    B = np.zeros((8, 1))
    C = np.zeros((1, 8))
    if port == "hand":
        # remove k_H (theta_H - theta_SW) - b_H omega_SW from the wheel row (theta_H = 0)
        A[wsw, iw] += z.k_H / J1
        A[wsw, wsw] += z.b_H / J1
        B[wsw, 0] = 1.0 / J1
        C[0, wsw] = 1.0
    else:
        if port == "motor":
            # remove n k_A (theta_A - n theta_S) - n^2 b_A omega_S from the shaft row
            A[ws, iS] += n * n * z.k_A / J2
            A[ws, ws] += n * n * z.b_A / J2
        B[ws, 0] = n / J2  # J2 omega_S' = ... + n tau_M
        C[0, ws] = n  # omega_M = n omega_S
    Ar, Br, Cr, k, d = reduce_structural(A, B, C)
    return PortSystem(port, Ar, Br, Cr, np.zeros((1, 1)), tuple(STATES[i] for i in k),
                      tuple(STATES[i] for i in d), (A, B, C))


def energy_certificate(params: PlantParams, z: Impedances, port: str) -> np.ndarray | None:
    """The column's mechanical energy as a KYP matrix (road torque ``none`` only).

    x'Px = J1 ω_SW² + J2 ω_S² + K_T (θ_SW − θ_S)² + k_H,att θ_SW² + n² k_A,att θ_S²
    (twice the energy), on the states (θ_SW, ω_SW, θ_S, ω_S), with the
    springs of the impedances attached at the port. It satisfies PB = C'
    and A'P + PA = −2 diag(0, b_H,att, 0, n² b_A,att) exactly: d/dt(x'Px)/2 =
    u y − dissipation. None with the trail road torque (not conservative).
    """
    if params.road_torque != "none":
        return None
    n = params.belt_ratio
    kH = 0.0 if port == "hand" else z.k_H
    kA = 0.0 if port == "motor" else z.k_A
    P = np.zeros((4, 4))
    e = np.array([1.0, 0.0, -1.0, 0.0])
    P += params.K_T * np.outer(e, e)
    P[0, 0] += kH
    P[2, 2] += n * n * kA
    P[1, 1] += params.J1
    P[3, 3] += params.J2
    return P


def _pbh_margin(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> tuple[float, float]:
    """min over eigenvalues of σ_min([λI − A, B]) and σ_min([λI − A; C]), normalised.

    Each is divided by the largest singular value of its matrix: 0 means an
    uncontrollable / unobservable mode; well above rounding (1e-12) means minimal.
    """
    n = A.shape[0]
    ctr = obs = np.inf
    for lam in np.linalg.eigvals(A):
        Mc = np.hstack([lam * np.eye(n) - A, B])
        Mo = np.vstack([lam * np.eye(n) - A, C])
        sc = np.linalg.svd(Mc, compute_uv=False)
        so = np.linalg.svd(Mo, compute_uv=False)
        ctr = min(ctr, sc[-1] / sc[0])
        obs = min(obs, so[-1] / so[0])
    return float(ctr), float(obs)


@dataclass(frozen=True)
class Scaled:
    """A port in scaled coordinates z = T⁻¹x and time s' = s/ω0.

    A_s = T⁻¹AT/ω0, B_s = T⁻¹B/ω0, C_s = CT, same D: G_s(s) = G(ω0 s), so the
    set of values Re G(jω) (and every passivity index) is unchanged, and an
    LMI solution P_s maps back to P = T⁻ᵀ P_s T⁻¹ / ω0 (a congruence of the LMI).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    T: np.ndarray
    omega0: float

    def unscale(self, P_s: np.ndarray) -> np.ndarray:
        Ti = np.diag(1.0 / np.diag(self.T))
        return Ti.T @ P_s @ Ti / self.omega0


def scaled(sys: PortSystem) -> Scaled:
    """Balance A by a diagonal similarity (powers of 2) and rescale time.

    The torsion-bar mode (~426 rad/s) makes the angle and rate states differ
    by that factor; balancing equalises them. Time is then scaled by
    ω0 = sqrt(max|λ| · min|λ|), the geometric mean of the torsion mode and the
    slowest pole, which puts the pole magnitudes symmetrically around 1
    (scaling by the torsion mode alone left the slow modes at ~1e-3 and the
    interior-point solver failing on some parameter sets).
    """
    _, (s, _perm) = matrix_balance(sys.A, permute=False, separate=True)
    T = np.diag(s)
    Ti = np.diag(1.0 / s)
    mags = np.abs(np.linalg.eigvals(sys.A))
    mags = mags[mags > 0]
    w0 = float(math.sqrt(np.max(mags) * np.min(mags))) if mags.size else 1.0
    return Scaled(Ti @ sys.A @ T / w0, Ti @ sys.B / w0, sys.C @ T, sys.D, T, w0)


# -------------------------------------------------------------------- LMIs
def kyp_matrix(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, P: np.ndarray,
               nu: float = 0.0) -> np.ndarray:
    """L(P, ν) = [[A'P + PA, PB − C'], [B'P − C, −(D + D') + 2ν I]].

    L(P, ν) ⪯ 0 with P ⪰ 0 certifies that G − ν I is passive (IFP(ν)).
    """
    m = B.shape[1]
    top = np.hstack([A.T @ P + P @ A, P @ B - C.T])
    bot = np.hstack([B.T @ P - C, -(D + D.T) + 2.0 * nu * np.eye(m)])
    L = np.vstack([top, bot])
    return 0.5 * (L + L.T)


@dataclass(frozen=True)
class LMIResult:
    """One solved LMI, with its re-checked certificate (numpy ``eigvalsh``).

    Attributes
    ----------
    status
        Clarabel's status string.
    value
        The optimum (ν for the index problem, t for the margin problem).
    nu
        The ν at which L was evaluated.
    P_s, P
        The solution in scaled and in original coordinates.
    lam_max_L, lam_min_P
        Largest eigenvalue of L(P_s, ν) and smallest of P_s (scaled coordinates).
    lam_max_L_orig, lam_min_P_orig
        The same in the original coordinates (signs must agree: congruence).
    round_tol
        Rounding scale of the eigenvalues: 100 (n + 1) eps max(|L|_2, |P|_2).
    L_scale
        Size of the LMI's terms, max(|A'P + PA|, |PB|, |C|, |D + D'|) (2-norms): the
        non-strict certificate is accepted when λ_max L ≤ NONSTRICT_RTOL · L_scale.
    schur_max, schur_tol
        λ_max of the Schur complement A'P + PA + (PB − C') R⁻¹ (PB − C')' with
        R = D + D' − 2ν (scaled coordinates) and its rounding scale. With R ≻ 0,
        L ≺ 0 ⇔ this complement ≺ 0; it is the rounding-robust form of the
        test, because λ_max(L) itself shrinks like |R|² when R is small.
    iterations, solve_time
        Clarabel's iterations and time, s.
    source
        ``clarabel``, ``riccati`` (a strict certificate polished by the Riccati
        equation of the same inequality, :func:`riccati_certificate`) or
        ``energy+lyapunov`` (:func:`energy_strict_certificate`).
    """

    status: str
    value: float
    nu: float
    P_s: np.ndarray
    P: np.ndarray
    lam_max_L: float
    lam_min_P: float
    lam_max_L_orig: float
    lam_min_P_orig: float
    round_tol: float
    schur_max: float
    schur_tol: float
    L_scale: float
    iterations: int
    solve_time: float
    source: str = "clarabel"

    @property
    def strict(self) -> bool:
        """L(P, ν) ≺ 0 and P ≻ 0 beyond rounding (Schur-complement form, scaled coordinates).

        Also requires P ≻ 0 in the original coordinates (a congruence keeps the sign).
        """
        return (math.isfinite(self.schur_max) and self.schur_max < -self.schur_tol
                and self.lam_min_P > self.round_tol and self.lam_min_P_orig > 0)


def _solve_sdp(q: np.ndarray, lin: list[tuple[np.ndarray, float]],
               psd: list[tuple[np.ndarray, list[np.ndarray]]]) -> tuple[str, np.ndarray, Any]:
    """The KYP SDPs on Clarabel's PSD cone at :data:`SOLVER_TOL` (numerics.clarabel_)."""
    return solve_sdp(q, lin, psd, tol=SOLVER_TOL, max_iter=300)


def _kyp_terms(S: Scaled) -> tuple[np.ndarray, list[np.ndarray], np.ndarray]:
    """L(P, ν) = L0 + Σ p_k L_k + ν Lν for P = Σ p_k smat(e_k)."""
    n, m = S.B.shape
    L0 = np.zeros((n + m, n + m))
    L0[:n, n:] = -S.C.T
    L0[n:, :n] = -S.C
    L0[n:, n:] = -(S.D + S.D.T)
    Ls = []
    for E in _basis(n):
        Lk = np.zeros((n + m, n + m))
        Lk[:n, :n] = S.A.T @ E + E @ S.A
        Lk[:n, n:] = E @ S.B
        Lk[n:, :n] = S.B.T @ E
        Ls.append(Lk)
    Lnu = np.zeros((n + m, n + m))
    Lnu[n:, n:] = 2.0 * np.eye(m)
    return L0, Ls, Lnu


def _recheck(S: Scaled, status: str, value: float, nu: float, P_s: np.ndarray, it: int,
             el: float, source: str = "clarabel") -> LMIResult:
    P_s = 0.5 * (P_s + P_s.T)
    L = kyp_matrix(S.A, S.B, S.C, S.D, P_s, nu)
    P = S.unscale(P_s)
    A = S.T @ S.A @ np.diag(1.0 / np.diag(S.T)) * S.omega0
    B = S.T @ S.B * S.omega0
    C = S.C @ np.diag(1.0 / np.diag(S.T))
    Lo = kyp_matrix(A, B, C, S.D, P, nu)
    n = L.shape[0]
    eps = np.finfo(float).eps
    r = 100 * n * eps * max(float(np.linalg.norm(L, 2)), float(np.linalg.norm(P_s, 2)), 1.0)
    R = S.D + S.D.T - 2.0 * nu * np.eye(S.D.shape[0])
    if np.all(np.linalg.eigvalsh(R) > 0):
        Y = P_s @ S.B - S.C.T
        X = S.A.T @ P_s + P_s @ S.A
        Q = Y @ np.linalg.solve(R, Y.T)
        Sc = X + Q
        smax = float(np.max(np.linalg.eigvalsh(0.5 * (Sc + Sc.T))))
        stol = 100 * n * eps * (float(np.linalg.norm(X, 2)) + float(np.linalg.norm(Q, 2)) + 1.0)
    else:
        smax, stol = float("nan"), float("nan")
    scale = max(float(np.linalg.norm(S.A.T @ P_s + P_s @ S.A, 2)),
                float(np.linalg.norm(P_s @ S.B, 2)), float(np.linalg.norm(S.C, 2)),
                float(np.linalg.norm(S.D + S.D.T, 2)))
    return LMIResult(status, value, nu, P_s, P, float(np.max(np.linalg.eigvalsh(L))),
                     float(np.min(np.linalg.eigvalsh(P_s))),
                     float(np.max(np.linalg.eigvalsh(Lo))), float(np.min(np.linalg.eigvalsh(P))),
                     r, smax, stol, scale, it, el, source)


def energy_strict_certificate(S: Scaled, P_energy: np.ndarray, nu: float
                              ) -> LMIResult | None:
    """Strict certificate for G − ν (ν < D) from an exact storage P_E plus a Lyapunov term.

    With P_E B = C' and A'P_E + P_E A ⪯ 0 exactly (the mechanical energy) and
    A'X + XA = −I, P = P_E + εX with ε = (D − ν)/|XB|² makes the Schur
    complement ⪯ −ε/2 I (scaled coordinates): the quadratic term is at most ε/2.
    """
    from scipy.linalg import solve_continuous_lyapunov

    R = S.D + S.D.T - 2.0 * nu * np.eye(S.D.shape[0])
    if not np.all(np.linalg.eigvalsh(R) > 0):
        return None
    T = S.T
    P0 = S.omega0 * T.T @ P_energy @ T  # inverse of Scaled.unscale
    X = solve_continuous_lyapunov(S.A.T, -np.eye(S.A.shape[0]))
    XB = X @ S.B
    eps = float(np.min(np.linalg.eigvalsh(R))) / max(float(np.linalg.norm(XB, 2)) ** 2, 1e-300)
    res = _recheck(S, "energy", eps, nu, P0 + eps * X, 0, 0.0, "energy+lyapunov")
    return res if res.strict else None


def riccati_certificate(sys: PortSystem, nu: float, S: Scaled | None = None,
                        eps_list: tuple[float, ...] = (1e-8, 1e-9, 1e-10, 1e-11, 1e-12)
                        ) -> LMIResult | None:
    """A strict KYP certificate for G − ν from the Riccati equation of the inequality.

    With R = D + D' − 2ν ≻ 0 the LMI L(P, ν) ≺ 0 is equivalent to the Riccati
    inequality A'P + PA + (PB − C')R⁻¹(B'P − C) ≺ 0. Its equation with
    right-hand side −εI is solved by ``scipy.linalg.solve_continuous_are``
    (X = −P, s = C'); the first ε whose solution passes the re-check
    (P ≻ 0, complement ≺ 0 beyond rounding) is returned. Used when the
    interior-point margin is below Clarabel's tolerance (strictly proper
    passive ports: the margin of G + δ is ~δ² small).
    """
    from scipy.linalg import solve_continuous_are

    S = S or scaled(sys)
    R = S.D + S.D.T - 2.0 * nu * np.eye(S.D.shape[0])
    if not np.all(np.linalg.eigvalsh(R) > 0):
        return None
    n = S.A.shape[0]
    t0 = time.perf_counter()
    for eps in eps_list:
        try:
            X = solve_continuous_are(S.A, S.B, -eps * np.eye(n), R, s=S.C.T)
        except (ValueError, np.linalg.LinAlgError):
            continue
        res = _recheck(S, "riccati", eps, nu, -X, 0, time.perf_counter() - t0, "riccati")
        if res.strict:
            return res
    return None


def ifp_index_lmi(sys: PortSystem, S: Scaled | None = None) -> LMIResult:
    """Maximise ν subject to L(P, ν) ⪯ 0, P ⪰ 0: the input-feedforward passivity index.

    Solved in the scaled coordinates of :func:`scaled` (or ``S``); ``value`` is ν*.
    """
    S = S or scaled(sys)
    n = S.A.shape[0]
    L0, Ls, Lnu = _kyp_terms(S)
    m = len(Ls)
    q = np.zeros(m + 1)
    q[-1] = -1.0
    negP = [np.zeros((n, n))] + [-E for E in _basis(n)]
    psd = [(L0, [*Ls, Lnu]), (np.zeros((n, n)), [*negP[1:], np.zeros((n, n))])]
    t0 = time.perf_counter()
    status, x, sol = _solve_sdp(q, [], psd)
    el = time.perf_counter() - t0
    P_s = smat(x[:m], n)
    nu = float(x[-1])
    return _recheck(S, status, nu, nu, P_s, int(sol.iterations), el)


def margin_lmi(sys: PortSystem, nu: float, S: Scaled | None = None, t_max: float = 1.0
               ) -> LMIResult:
    """Maximise t subject to L(P, ν) + t I ⪯ 0, P ⪰ t I, t ≤ t_max, at a fixed ν.

    t* > 0 gives a strict certificate that G − ν is passive (re-checked in
    :attr:`LMIResult.strict`); t* ≈ 0 a non-strict one; t* < 0 means no P ⪰ 0
    with L ⪯ 0 was found (the LMI is infeasible by the margin −t*).
    """
    S = S or scaled(sys)
    n = S.A.shape[0]
    L0, Ls, Lnu = _kyp_terms(S)
    m = len(Ls)
    nm = L0.shape[0]
    q = np.zeros(m + 1)
    q[-1] = -1.0
    g = np.zeros(m + 1)
    g[-1] = 1.0
    psd = [(L0 + nu * Lnu, [*Ls, np.eye(nm)]),
           (np.zeros((n, n)), [*(-E for E in _basis(n)), np.eye(n)])]
    t0 = time.perf_counter()
    status, x, sol = _solve_sdp(q, [(g, t_max)], psd)
    el = time.perf_counter() - t0
    return _recheck(S, status, float(x[-1]), nu, smat(x[:m], n), int(sol.iterations), el)


# --------------------------------------------------------- frequency sweep
@dataclass(frozen=True)
class Sweep:
    """Dense sweep of Re G(jω).

    Attributes
    ----------
    w, re
        Grid (rad/s) and Re G(jω) (rad/s per N·m) on it.
    nu
        inf over ω ≥ 0 of Re G(jω), the ω → ∞ limit (Re D) included.
    w_min
        Where the infimum is attained (inf for the limit at infinity).
    re_min_finite
        The smallest value at finite ω (refined by a bounded scalar search).
    """

    w: np.ndarray
    re: np.ndarray
    nu: float
    w_min: float
    re_min_finite: float
    w_min_finite: float


def frequency_sweep(sys: PortSystem, n_points: int = 20000) -> Sweep:
    """Re G(jω) on a log grid around the poles, with the minimum refined.

    The grid spans 1e-3 × the slowest to 1e3 × the fastest pole magnitude,
    plus ω = 0 and every pole's |λ| and |Im λ|; the minimum is refined by a
    bounded Brent search in log ω between the grid neighbours of the argmin.
    """
    ev = np.linalg.eigvals(sys.A)
    mags = np.abs(ev[np.abs(ev) > 0])
    lo = float(np.min(mags)) * 1e-3 if mags.size else 1e-3
    hi = float(np.max(mags)) * 1e3 if mags.size else 1e3
    w = np.unique(np.concatenate([[0.0], np.geomspace(lo, hi, n_points), mags,
                                  np.abs(ev.imag[np.abs(ev.imag) > 0])]))
    re = sys.response(w).real
    i = int(np.argmin(re))
    w_best, r_best = float(w[i]), float(re[i])
    if 0 < i < w.size - 1 and w[i - 1] > 0:
        res = minimize_scalar(lambda lw: float(sys.response(np.array([math.exp(lw)])).real[0]),
                              bounds=(math.log(w[i - 1]), math.log(w[i + 1])),
                              method="bounded", options={"xatol": 1e-12})
        if res.fun < r_best:
            w_best, r_best = float(math.exp(res.x)), float(res.fun)
    d = float(sys.D[0, 0])
    if d <= r_best:
        return Sweep(w, re, d, math.inf, r_best, w_best)
    return Sweep(w, re, r_best, w_best, r_best, w_best)


def _witness_below(sys: PortSystem, sw: Sweep, level: float) -> tuple[float, float] | None:
    """A frequency ω with Re G(jω) < level (recomputed), or None."""
    cands = [sw.w_min_finite, *sw.w[np.argsort(sw.re)[:5]]]
    hi = float(sw.w[-1])
    cands += [hi * 10**k for k in range(1, 4)]  # towards the omega -> inf limit
    for w in cands:
        r = float(sys.response(np.array([w])).real[0])
        if r < level:
            return float(w), r
    return None


# ------------------------------------------------------------------ verdict
@dataclass(frozen=True)
class PassivityResult:
    """The three-valued verdict of one port and everything that backs it.

    Attributes
    ----------
    verdict
        ``passive``, ``not passive`` or ``inconclusive``.
    reason
        One sentence: what proves the verdict.
    index
        The IFP index ν* from the LMI (rad/s per N·m).
    index_lmi, at_zero, below, above
        The index LMI, the margin LMI at ν = 0, at ν* − δ and at ν* + δ.
    sweep
        The frequency sweep.
    witness
        (ω, Re G(jω)) with Re G < −δ, for ``not passive``.
    above_witness
        (ω, Re G(jω) − (ν* + δ)) < 0: G − (ν* + δ) is not passive.
    stable
        max Re λ(A) < 0.
    energy
        For road torque none: (|PB − C'|_max / |C|_max, λ_max(A'P + PA) / (|P| |A|))
        of the physical energy certificate (both ≤ rounding), else None.
    pbh
        PBH minimality margins (controllable, observable).
    """

    port: PortSystem
    verdict: str
    reason: str
    index: float
    index_lmi: LMIResult
    at_zero: LMIResult
    below: LMIResult
    above: LMIResult
    sweep: Sweep
    witness: tuple[float, float] | None
    above_witness: tuple[float, float] | None
    stable: bool
    energy: tuple[float, float] | None
    pbh: tuple[float, float]
    delta: float

    @property
    def agree(self) -> bool:
        """LMI and sweep agree: same verdict and |ν* − ν_sweep| ≤ δ."""
        sweep_passive = self.sweep.nu >= -self.delta
        lmi_passive = self.index >= -self.delta
        return sweep_passive == lmi_passive and abs(self.index - self.sweep.nu) <= self.delta

    @property
    def tight(self) -> bool:
        """G − (ν* − δ) has a strict certificate and G − (ν* + δ) a witness frequency."""
        return self.below.strict and self.above_witness is not None


def _cap_ok(r: LMIResult) -> bool:
    """The (non-strict) LMI solution r passes the re-check to :data:`NONSTRICT_RTOL`."""
    tol = NONSTRICT_RTOL * r.L_scale
    return bool(np.all(np.isfinite(r.P_s)) and r.lam_max_L <= tol
                and r.lam_min_P >= -NONSTRICT_RTOL * float(np.linalg.norm(r.P_s, 2)))


def _index_bisection(sys: PortSystem, S: Scaled, cap: float, guess: float | None = None,
                     energy_P: np.ndarray | None = None, tol: float = 1e-8) -> float:
    """The largest ν ≤ cap with a re-checked strict certificate for G − ν, by bisection.

    Below the index G − ν is strictly passive and the certificate exists;
    the predicate is the re-check itself (:func:`strict_certificate`, Schur
    complement beyond rounding), which resolves ν far better than the sign of
    the solver's margin t*. The bracket starts at ``guess`` ± 1e-5 (or just
    below the cap) and is widened by doubling. The result is a certified
    lower bound on the index (to ``tol``, rad/s per N·m).
    """
    def ok(nu: float) -> bool:
        return strict_certificate(sys, nu, S, energy_P).strict

    step = 1e-5
    hi = cap if guess is None else min(cap, guess + step)
    lo = (cap - step) if guess is None else min(guess, cap) - step
    for _ in range(80):
        if ok(lo):
            break
        hi, lo, step = lo, lo - 2 * step, 2 * step
    while hi < cap and ok(hi):
        lo, hi = hi, min(cap, hi + step)
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


def strict_certificate(sys: PortSystem, nu: float, S: Scaled | None = None,
                       energy_P: np.ndarray | None = None) -> LMIResult:
    """The best attempt at a strict certificate for G − ν (check ``.strict``).

    Clarabel's margin LMI first; when its margin is below the solver's
    accuracy, the Riccati equation of the same inequality
    (:func:`riccati_certificate`), then an exact storage plus a Lyapunov term
    (:func:`energy_strict_certificate`, when ``energy_P`` is given).
    """
    S = S or scaled(sys)
    res = margin_lmi(sys, nu, S)
    if res.strict:
        return res
    alt = riccati_certificate(sys, nu, S)
    if alt is not None:
        return alt
    if energy_P is not None:
        alt = energy_strict_certificate(S, energy_P, nu)
        if alt is not None:
            return alt
    return res


def ifp_index(sys: PortSystem, S: Scaled | None = None, delta: float = DELTA,
              energy_P: np.ndarray | None = None) -> tuple[float, LMIResult, LMIResult]:
    """The IFP index ν*, to within δ, with the strict certificate of G − (ν* − δ).

    No ν above ν_cap = λ_min(D + D')/2 can satisfy the LMI (its (2,2) block
    would be positive). For D = 0 the optimum of a passive port sits exactly
    at that limit, where the LMI is degenerate (its zero (2,2) entry forces
    PB = C') and Clarabel's maximisation stops short (or fails). So: when
    G − (ν_cap − δ) has a strict certificate (:func:`strict_certificate`),
    ν* = ν_cap; otherwise ν* is the largest ν with a re-checked strict
    certificate (a certified lower bound), found by bisection from the
    maximisation's optimum (:func:`_index_bisection`); tightness then asks for
    a certificate at ν* − δ and a witness at ν* + δ.

    Returns
    -------
    (ν*, the maximisation's result, the certificate attempt at ν* − δ)
    """
    S = S or scaled(sys)
    idx = ifp_index_lmi(sys, S)
    cap = float(np.min(np.linalg.eigvalsh(0.5 * (S.D + S.D.T))))
    below = strict_certificate(sys, cap - delta, S, energy_P)
    if below.strict:
        return cap, idx, below
    ok = idx.status in ("Solved", "AlmostSolved") and math.isfinite(idx.value)
    nu = _index_bisection(sys, S, cap, idx.value if ok else None, energy_P)
    return nu, idx, strict_certificate(sys, nu - delta, S, energy_P)


def passivity_verdict(sys: PortSystem, delta: float = DELTA,
                      energy_P: np.ndarray | None = None) -> PassivityResult:
    """Decide passivity of one port; every verdict carries its certificate or witness.

    ``passive``: ν* ≥ −δ with the strict certificate of G − (ν* − δ), the KYP
    LMI at ν = 0 feasible to :data:`NONSTRICT_RTOL` (re-checked λ_max L(P, 0)
    and λ_min P with numpy), and no ω in the sweep with Re G(jω) < −δ.
    ``not passive``: a witness ω with Re G(jω) < −δ (recomputed), and the LMI
    index < −δ. Otherwise ``inconclusive`` (also for an unstable A).

    Parameters
    ----------
    sys
        The port.
    delta
        Tightness step and decision margin, rad/s per N·m.
    energy_P
        An exact storage matrix (:func:`energy_certificate`): re-checked, and
        used to build a strict certificate when the solver's margin is too small.
    """
    S = scaled(sys)
    stable = bool(np.max(np.linalg.eigvals(sys.A).real) < 0)
    sw = frequency_sweep(sys)
    nu, idx, below = ifp_index(sys, S, delta, energy_P)
    at0 = margin_lmi(sys, 0.0, S)
    above = margin_lmi(sys, nu + delta, S)
    wit = _witness_below(sys, sw, -delta)
    above_w = _witness_below(sys, sw, nu + delta)
    above_wit = None if above_w is None else (above_w[0], above_w[1] - (nu + delta))
    energy = None
    if energy_P is not None:
        Pm = energy_P
        e1 = float(np.max(np.abs(Pm @ sys.B - sys.C.T)) / np.max(np.abs(sys.C)))
        Q = sys.A.T @ Pm + Pm @ sys.A
        # rounding scale of A'P + PA: |P| |A| (the damping itself may be far smaller)
        e2 = float(np.max(np.linalg.eigvalsh(0.5 * (Q + Q.T)))) / (
            float(np.linalg.norm(Pm, 2)) * float(np.linalg.norm(sys.A, 2)))
        energy = (e1, e2)
    pbh = _pbh_margin(S.A, S.B, S.C)
    if not stable:
        verdict, reason = "inconclusive", "A is not Hurwitz: the sweep's index theory needs a " \
            "stable realization"
    elif wit is not None and nu < -delta:
        verdict = "not passive"
        reason = (f"witness ω = {wit[0]:.6g} rad/s with Re G(jω) = {wit[1]:.6g} < 0; "
                  f"LMI index ν* = {nu:.6g}")
    elif nu >= -delta and below.strict and _cap_ok(at0) and wit is None:
        verdict = "passive"
        reason = (f"KYP LMI at ν = 0 feasible to {NONSTRICT_RTOL:g}·|L| (λ_max L(P,0) = "
                  f"{at0.lam_max_L:.2g}, λ_min P = {at0.lam_min_P:.3g}); strict certificate "
                  f"for G − ({nu - delta:.3g}) ({below.source}, Schur complement λ_max = "
                  f"{below.schur_max:.3g}); min Re G(jω) = {sw.re_min_finite:.3g}")
    else:
        verdict = "inconclusive"
        reason = (f"ν* = {nu:.3g} (maximisation: {idx.status}), sweep ν = {sw.nu:.3g}, "
                  f"witness {'found' if wit else 'none'}, strict certificate at ν* − δ: "
                  f"{below.strict}, LMI at 0 within tolerance: {_cap_ok(at0)}")
    return PassivityResult(sys, verdict, reason, nu, idx, at0, below, above, sw, wit, above_wit,
                           stable, energy, pbh, delta)


# ------------------------------------------------------- torque-limit runs
def hand_energy_run(params: PlantParams, z: Impedances, amplitude: float, omega: float,
                    duration: float, rtol: float = 1e-10, atol: float = 1e-12
                    ) -> dict[str, np.ndarray]:
    """Supplied energy at the hand port in the nonlinear simulator, from rest.

    The hand torque τ(t) = amplitude · sin(ω t) (N·m, rad/s) is applied through
    the simulator's own human channel with b_H = 0 and θ_H = θ_SW + τ/k_H, so
    that k_H (θ_H − θ_SW) − b_H ω_SW = τ exactly. The right-hand side is the
    production model :func:`hsc_verify.plant.nonlinear.casadi_rhs` (which applies
    ``plant.motor_torque_limit`` and the trail torque), integrated by CVODES
    (BDF) with W(t) = ∫ τ ω_SW dt (J) and t as two more states.

    Returns
    -------
    dict
        ``t`` (s), ``W`` (J), ``tau_M`` (N·m, the automation's impedance torque
        after the limit), ``x`` (N, 9).
    """
    import casadi as ca

    from ..plant.nonlinear import _cvodes_opts, casadi_rhs

    zh = Impedances(z.k_H, 0.0, z.k_A, z.b_A)
    f = casadi_rhs(params, zh)
    s = ca.SX.sym("s", 11)  # 9 states, W, t
    tau = amplitude * ca.sin(omega * s[10])
    xd = f(s[:9], ca.vertcat(s[0] + tau / zh.k_H, 0.0, 0.0))
    ode = {"x": s, "ode": ca.vertcat(xd, tau * s[1], 1.0)}
    n_out = max(200, int(duration * omega / (2 * math.pi) * 80))
    t = np.linspace(0.0, duration, n_out + 1)
    integ = ca.integrator("hand_energy", "cvodes", ode, 0.0, list(t[1:]),
                          _cvodes_opts(rtol, atol))
    traj = np.array(integ(x0=np.zeros(11))["xf"]).T
    traj = np.vstack([np.zeros((1, 11)), traj])
    x = traj[:, :9]
    n = params.belt_ratio
    tm = zh.k_A * (-n * x[:, 2]) - n * zh.b_A * x[:, 3]
    if params.motor_torque_limit is not None:
        tm = np.clip(tm, -params.motor_torque_limit, params.motor_torque_limit)
    return {"t": t, "W": traj[:, 9], "tau_M": tm, "x": x}


def _storage_saturated(params: PlantParams, z: Impedances, x: np.ndarray) -> np.ndarray:
    """Column energy with the saturated spring's storage V(φ) = ∫₀^φ sat(k_A σ) dσ, J.

    For road torque none: E = ½J1ω_SW² + ½J2ω_S² + ½K_T(θ_SW − θ_S)² + V(nθ_S).
    """
    n, kA = params.belt_ratio, z.k_A
    L = params.motor_torque_limit
    phi = n * x[:, 2]
    if L is None:
        V = 0.5 * kA * phi**2
    else:
        a = np.abs(phi)
        V = np.where(kA * a <= L, 0.5 * kA * phi**2, L * a - L * L / (2 * kA))
    return (0.5 * params.J1 * x[:, 1] ** 2 + 0.5 * params.J2 * x[:, 3] ** 2
            + 0.5 * params.K_T * (x[:, 0] - x[:, 2]) ** 2 + V)


# ------------------------------------------------------------------ report
def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _fig_sweeps(out: Path, results: dict[tuple[str, str, str], PassivityResult]) -> str:
    plt = _plt()
    fig, axs = plt.subplots(2, 2, figsize=(13, 8.5), constrained_layout=True)
    colors = {"assistive": "tab:blue", "neutral": "tab:green", "active_safety": "tab:red",
              "-": "k"}
    for j, rt in enumerate(("none", "trail")):
        for i, port in enumerate(("hand", "motor")):
            ax = axs[i, j]
            for (p, m, r), res in results.items():
                if p != port and not (port == "motor" and p == "motor_added"):
                    continue
                if r != rt:
                    continue
                sw = res.sweep
                ls = "--" if p == "motor_added" else "-"
                lab = f"{p} / {m}: {res.verdict}, ν* = {res.index:.3g}"
                msk = sw.w > 0
                ax.semilogx(sw.w[msk], sw.re[msk], ls, color=colors[m], lw=1.2, label=lab)
                if res.witness is not None:
                    ax.plot(res.witness[0], res.witness[1], "kv", ms=8)
                    ax.annotate(f"witness ω = {res.witness[0]:.3g} rad/s\n"
                                f"Re G = {res.witness[1]:.3g}", res.witness,
                                textcoords="offset points", xytext=(10, -25), fontsize=8)
            ax.axhline(0, color="k", lw=0.7)
            ax.set_yscale("symlog", linthresh=1e-3)
            ax.set_xlabel("ω [rad/s]")
            ax.set_ylabel("Re G(jω) [rad/s per N·m] (symlog)")
            ax.set_title(f"{port} port{' (+ motor_added, dashed)' if port == 'motor' else ''}, "
                         f"road torque {rt}", fontsize=10)
            ax.legend(fontsize=7, loc="upper right")
    fig.savefig(out / "passivity_sweeps.png", dpi=110)
    plt.close(fig)
    return "passivity_sweeps.png"


def _fig_ratio(out: Path, data: dict[str, Any]) -> str:
    plt = _plt()
    fig, ax = plt.subplots(1, 1, figsize=(8, 4.8), constrained_layout=True)
    r = data["ratios"]
    for rt, c in (("none", "tab:blue"), ("trail", "tab:red")):
        ax.semilogx(r, data[f"sweep_{rt}"], "-", color=c, lw=1.5,
                    label=f"road torque {rt}: sweep inf Re G")
        ax.semilogx(r, data[f"lmi_{rt}"], "o", color=c, mfc="none", ms=5,
                    label=f"road torque {rt}: LMI index ν*")
    rc = data.get("rho_crit")
    if rc is not None:
        ax.axvline(rc, color="tab:red", ls=":", lw=1)
        ax.annotate(f"ρ_z,crit ≈ {rc:.3g}", (rc, min(data["sweep_trail"]) / 2),
                    textcoords="offset points", xytext=(6, 0), fontsize=9, color="tab:red")
    for rr in (0.1, 1.0, 10.0):
        ax.axvline(rr, color="0.7", ls="--", lw=0.7)
    ax.axhline(0, color="k", lw=0.7)
    ax.set_xlabel("impedance ratio ρ_z = k_A/k_H (automation impedance at the hand port)")
    ax.set_ylabel("IFP index ν [rad/s per N·m]")
    ax.set_title("hand port: input-feedforward passivity index vs ρ_z (ν = 0: passive)")
    ax.legend(fontsize=8)
    fig.savefig(out / "passivity_vs_ratio.png", dpi=110)
    plt.close(fig)
    return "passivity_vs_ratio.png"


def _fig_energy(out: Path, runs: list[dict[str, Any]]) -> str:
    plt = _plt()
    import textwrap

    ncol = 2
    nrow = math.ceil(len(runs) / ncol)
    fig, axs = plt.subplots(nrow, ncol, figsize=(12, 4.2 * nrow), constrained_layout=True)
    axs = np.atleast_1d(axs).ravel()
    for ax in axs[len(runs):]:
        ax.set_visible(False)
    for ax, r in zip(axs, runs, strict=False):
        ax.plot(r["t"], r["W"] * 1e3, color="k", lw=1.3, label="supplied W(t) = ∫τ ω_SW dt")
        if "E" in r:
            ax.plot(r["t"], r["E"] * 1e3, color="tab:green", lw=1.0, ls="--",
                    label="stored E(t) (saturated-spring storage)")
        ax.axhline(0, color="0.5", lw=0.7)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("energy [mJ]")
        ax.set_title("\n".join(textwrap.wrap(r["title"], 70)), fontsize=9)
        ax.legend(fontsize=7, loc="best")
    fig.savefig(out / "passivity_energy.png", dpi=110)
    plt.close(fig)
    return "passivity_energy.png"


def _fmt(v: float | None, f: str = ".3g") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—" if v is None else ("∞" if v == math.inf else str(v))
    return format(v, f)


def _cvxopt_check(res: dict[tuple[str, str, str], PassivityResult]) -> tuple[str, list[Check]]:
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
                            "= verdict", ok == (r.verdict == "passive"),
                            f"ispassive = {ok}, verdict {r.verdict}"))
    return "control.ispassive (cvxopt) cross-check ran.", checks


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


def passivity_report(cfg: Config, out: str | Path, settings: PassivitySettings | None = None,
                     quiet: bool = True) -> tuple[bool, list[Section], dict[str, Any]]:
    """Compute every passivity result, write ``passivity.md``/``.json`` and figures.

    Returns
    -------
    (all checks passed, sections, meta)
    """
    st = settings or PassivitySettings()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()

    def log(msg: str) -> None:
        if not quiet:
            sys.stderr.write(f"passivity: {msg}\n")

    secs: list[Section] = []
    results: dict[tuple[str, str, str], PassivityResult] = {}
    log("ports and LMIs...")
    for rt in ("none", "trail"):
        c = cfg.with_values({"plant.road_torque": rt, "plant.motor_torque_limit": "none"})
        p = PlantParams.from_config(c)
        for port in PORTS:
            for mode in (MODES if port != "motor" else ("-",)):
                z = Impedances.for_mode(c, mode if mode != "-" else "neutral")
                ps = port_system(p, z, port)
                results[(port, mode, rt)] = passivity_verdict(
                    ps, energy_P=energy_certificate(p, z, port))

    # ---- section 1: realizations
    s_r = Section("Ports and their minimal realizations", intro=(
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
        "pole ω0 (the stiff torsion mode)."))
    rows = ["| port | mode | road torque | kept states | dropped | PBH ctrb | PBH obsv | ω0 "
            "[rad/s] | max Re λ [1/s] |", "|---" * 9 + "|"]
    for (port, mode, rt), r in results.items():
        ps = r.port
        rows.append(f"| {port} | {mode} | {rt} | {', '.join(ps.states)} | "
                    f"{', '.join(ps.dropped)} | {r.pbh[0]:.2g} | {r.pbh[1]:.2g} | "
                    f"{scaled(ps).omega0:.4g} | "
                    f"{float(np.max(np.linalg.eigvals(ps.A).real)):.3g} |")
        s_r.checks.append(Check(
            f"{port}/{mode}/{rt}: reduced realization minimal (PBH, normalised σ_min)",
            min(r.pbh), 1e-10, min(r.pbh) > 1e-10,
            f"{ps.n} states kept; stable: {r.stable}"))
    s_r.tables.append("\n".join(rows))
    secs.append(s_r)

    # ---- section 2: verdicts
    s_v = Section("Passivity verdicts with certificates and witnesses", intro=(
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
        f"Tightness, δ = {DELTA:g} "
        "rad/s per N·m: G − (ν* − δ) has the strict certificate, and G − (ν* + δ) has a "
        "witness frequency where Re G(jω) − (ν* + δ) < 0, so no certificate can exist for it "
        "(the margin LMI at ν* + δ is also reported: t* < 0). For road torque none the "
        "column's mechanical energy is an exact storage: PB = C' and A'P + PA ⪯ 0 (the "
        "damping), checked as well."))
    rows = ["| port | mode | road torque | **verdict** | IFP index ν* | LMI max ν (raw) | "
            "sweep inf Re G | at ω [rad/s] | witness ω (Re G < 0) | λ_max L(P,0) | λ_min P | "
            "ν*−δ: source, Schur λ_max (tol), λ_max L | ν*+δ: t*, witness ω, Re G−ν*−δ | "
            "energy cert. |PB−C'|, λ_max(A'P+PA)/(‖P‖‖A‖) | Clarabel |", "|---" * 15 + "|"]
    for (port, mode, rt), r in results.items():
        wit = ("—" if r.witness is None
               else f"{r.witness[0]:.6g} ({r.witness[1]:.4g})")
        aw = ("none found" if r.above_witness is None
              else f"{r.above_witness[0]:.4g}, {r.above_witness[1]:.2g}")
        en = ("—" if r.energy is None else f"{r.energy[0]:.1g}, {r.energy[1]:.1g}")
        rows.append(
            f"| {port} | {mode} | {rt} | **{r.verdict}** | {r.index:.7g} | "
            f"{r.index_lmi.value:.3g} | {r.sweep.nu:.7g} | {_fmt(r.sweep.w_min, '.5g')} | {wit} | "
            f"{r.at_zero.lam_max_L:.2g} | {r.at_zero.lam_min_P:.3g} | {r.below.source}, "
            f"{r.below.schur_max:.2g} ({r.below.schur_tol:.1g}), {r.below.lam_max_L:.2g} | "
            f"{r.above.value:.2g}, {aw} | {en} | {r.index_lmi.status}, "
            f"{r.index_lmi.iterations} it |")
        name = f"{port}/{mode}/{rt}"
        s_v.checks.append(Check(
            f"{name}: verdict '{r.verdict}' decided (not inconclusive)",
            float(r.verdict != "inconclusive"), "1", r.verdict != "inconclusive", r.reason))
        s_v.checks.append(Check(
            f"{name}: LMI index vs sweep |ν* − ν_sweep|", abs(r.index - r.sweep.nu), DELTA,
            r.agree, f"ν* = {r.index:.9g}, sweep {r.sweep.nu:.9g}; same verdict: "
            f"{(r.index >= -DELTA) == (r.sweep.nu >= -DELTA)}", unit="rad/(s N m)"))
        s_v.checks.append(Check(
            f"{name}: tight to δ (strict certificate at ν*−δ, witness at ν*+δ)",
            r.below.lam_max_L, "< 0", r.tight,
            f"ν*−δ ({r.below.source}): Schur complement λ_max = {r.below.schur_max:.3g} "
            f"(rounding {r.below.schur_tol:.1g}), λ_max L = {r.below.lam_max_L:.3g} (orig. "
            f"coords {r.below.lam_max_L_orig:.3g}), λ_min P = {r.below.lam_min_P:.3g}; ν*+δ: "
            f"witness (ω, Re G − ν* − δ) = {aw}, margin LMI t* = {r.above.value:.3g} "
            f"({r.above.status})"))
        if r.verdict == "passive":
            rel = r.at_zero.lam_max_L / r.at_zero.L_scale
            s_v.checks.append(Check(
                f"{name}: certificate at ν = 0 re-checked (λ_max L(P,0) / |L|)",
                rel, NONSTRICT_RTOL, rel <= NONSTRICT_RTOL and r.at_zero.lam_min_P >= 0,
                f"λ_max L(P,0) = {r.at_zero.lam_max_L:.2g}, |L| = {r.at_zero.L_scale:.3g}, "
                f"λ_min P = {r.at_zero.lam_min_P:.3g} (scaled coordinates); original "
                f"coordinates λ_max L = {r.at_zero.lam_max_L_orig:.2g}"))
        if r.energy is not None:
            s_v.checks.append(Check(
                f"{name}: mechanical energy is an exact KYP certificate",
                max(r.energy[0], r.energy[1]), 1e-12,
                r.energy[0] <= 1e-12 and r.energy[1] <= 1e-12,
                f"|PB − C'| = {r.energy[0]:.1g}, λ_max(A'P + PA)/(‖P‖‖A‖) = {r.energy[1]:.1g} "
                "(≤ 0 up to rounding)"))
    s_v.tables.append("\n".join(rows))
    s_v.data["results"] = {
        f"{p}/{m}/{rt}": {"verdict": r.verdict, "reason": r.reason, "ifp_index": r.index,
                          "sweep_nu": r.sweep.nu, "sweep_w_min": r.sweep.w_min,
                          "sweep_min_finite": r.sweep.re_min_finite,
                          "sweep_w_min_finite": r.sweep.w_min_finite,
                          "witness": r.witness, "above_witness": r.above_witness,
                          "lam_max_L0": r.at_zero.lam_max_L, "lam_min_P0": r.at_zero.lam_min_P,
                          "below_t": r.below.value, "below_lam_max_L": r.below.lam_max_L,
                          "above_t": r.above.value, "P_certificate": r.at_zero.P,
                          "P_certificate_scaled": r.at_zero.P_s,
                          "states": list(r.port.states), "energy": r.energy,
                          "clarabel_status": r.index_lmi.status}
        for (p, m, rt), r in results.items()}
    s_v.figures.append((_fig_sweeps(out, results),
                        "Re G(jω) of each port (symlog; rows: hand, motor; columns: road "
                        "torque none, trail). Every curve stays ≥ 0 except the hand port in "
                        "the assistive mode with the trail road torque (witness marked)."))
    note, cchecks = _cvxopt_check(results)
    s_v.checks += cchecks
    s_v.intro += " " + note
    secs.append(s_v)

    # ---- section 3: index vs impedance ratio
    log("index vs impedance ratio...")
    s_q = Section("Hand port: index against the impedance ratio", intro=(
        "The hand port's IFP index for z_A = ρ_z z_H, ρ_z ∈ [0.05, 20] (log, "
        f"{st.ratio_points} points), from the LMI and from the sweep. With the trail road "
        "torque the self-aligning torque, which lags the steering through the vehicle's "
        "yaw and lateral dynamics, makes the column active at the hand when the automation's "
        "impedance is weak; the critical ratio is found by bisection on the sweep's index "
        "(a witness frequency below it, a certificate above)."))
    ratios = np.geomspace(0.05, 20.0, st.ratio_points)
    qd: dict[str, Any] = {"ratios": ratios}
    diffs: list[tuple[str, float, float]] = []
    for rt in ("none", "trail"):
        p = PlantParams.from_config(cfg.with_values({"plant.road_torque": rt,
                                                     "plant.motor_torque_limit": "none"}))
        sv, lv = [], []
        for rr in ratios:
            zr = Impedances.from_ratio(cfg["human.k"], cfg["human.b"], float(rr))
            ps = port_system(p, zr, "hand")
            sw = frequency_sweep(ps, 5000)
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
    p_tr = PlantParams.from_config(cfg.with_values({"plant.road_torque": "trail",
                                                    "plant.motor_torque_limit": "none"}))

    def idx_tr(rr: float) -> float:
        ps = port_system(p_tr, Impedances.from_ratio(cfg["human.k"], cfg["human.b"], rr),
                         "hand")
        return frequency_sweep(ps, 5000).nu

    rc = None
    neg = ratios[qd["sweep_trail"] < -DELTA]
    pos = ratios[qd["sweep_trail"] >= -DELTA]
    if neg.size and pos.size and neg.max() < pos.min():
        a, b = float(neg.max()), float(pos.min())
        for _ in range(40):
            mid = math.sqrt(a * b)
            a, b = (mid, b) if idx_tr(mid) < -DELTA else (a, mid)
        rc = math.sqrt(a * b)
        lo, hi = rc * 0.99, rc * 1.01
        ra = passivity_verdict(port_system(
            p_tr, Impedances.from_ratio(cfg["human.k"], cfg["human.b"], lo), "hand"))
        rb = passivity_verdict(port_system(
            p_tr, Impedances.from_ratio(cfg["human.k"], cfg["human.b"], hi), "hand"))
        s_q.checks.append(Check(
            "trail: critical ratio bracketed by a witness (−1 %) and a certificate (+1 %)",
            rc, "finding", ra.verdict == "not passive" and rb.verdict == "passive",
            f"ρ_z,crit ≈ {rc:.6g} (k_A ≈ {rc * cfg['human.k']:.4g} N·m/rad, b_A ≈ "
            f"{rc * cfg['human.b']:.4g} N·m·s/rad); at {lo:.5g}: {ra.verdict} ({ra.reason}); "
            f"at {hi:.5g}: {rb.verdict}", finding=ra.verdict == "not passive"
            and rb.verdict == "passive"))
    qd["rho_crit"] = rc
    s_q.data.update(qd)
    s_q.figures.append((_fig_ratio(out, qd),
                        "Hand port's IFP index against the impedance ratio: sweep (line) and "
                        "LMI (circles). Without road torque the index is 0 (passive) for every "
                        "ratio; with the trail torque it turns negative below ρ_z,crit."))
    secs.append(s_q)

    # ---- section 4: torque limit
    log("torque limit: energy-balance runs...")
    L = st.torque_limit
    s_t = Section("The motor torque limit: what is proven and what is only simulated", intro=(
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
        f"nonlinear simulator (plant.nonlinear.casadi_rhs; tyre = linear, limit L = {L:g} "
        "N·m), a sinusoidal hand torque from rest, CVODES BDF (rtol 1e-10, atol 1e-12), and "
        "report the supplied energy W(T) = ∫τ ω_SW dt: passivity from rest requires W(T) ≥ 0 "
        "for all T, so a run with W(T) < 0 beyond the integration error is a (numerical) "
        "counterexample, while W ≥ 0 on a run is no proof."))
    runs = []
    wt = results[("hand", "assistive", "trail")]
    w_wit = wt.witness[0] if wt.witness is not None else wt.sweep.w_min_finite
    # the strongest linear witness when the automation impedance vanishes (saturated limit)
    p_tr0 = p_tr
    ps0 = port_system(p_tr0, Impedances.from_ratio(cfg["human.k"], cfg["human.b"], 1e-3), "hand")
    sw0 = frequency_sweep(ps0, 5000)
    specs = [
        ("none", "neutral", L, 3.0, 5.0, "proof",
         "road none, neutral, limit {L} N·m, τ = 3 N·m at 5 rad/s (saturating)"),
        ("trail", "assistive", L, 0.05, w_wit, "witness",
         "road trail, assistive, limit {L} N·m, τ = 0.05 N·m at the linear witness "
         "ω = {w:.3g} rad/s (below the limit)"),
        ("trail", "neutral", L, 3.0, sw0.w_min_finite, "open",
         "road trail, neutral (linearly passive), limit {L} N·m, τ = 3 N·m at "
         "ω = {w:.3g} rad/s (saturating)"),
        ("trail", "neutral", None, 3.0, sw0.w_min_finite, "lmi",
         "road trail, neutral, no limit, τ = 3 N·m at ω = {w:.3g} rad/s (linear reference)"),
    ]
    rows = ["| road torque | mode | limit [N·m] | τ amplitude [N·m] | ω [rad/s] | T [s] | "
            "min_t W(t) [mJ] | W(T) [mJ] | linear ½a²Re G(jω)·T [mJ] | integration error "
            "[mJ] | max |τ_M| [N·m] | saturated | result |", "|---" * 13 + "|"]
    for rt, mode, lim, amp, w, kind, title in specs:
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
            run["E"] = _storage_saturated(p, z, run["x"])
        runs.append(run)
        wmin = float(np.min(run["W"]))
        sat = bool(lim is not None and np.max(np.abs(run["tau_M"])) >= lim * (1 - 1e-9))
        if wmin < -10 * ierr - 1e-9:
            res = "W < 0: not passive (numerical counterexample)"
        else:
            res = {"proof": "W ≥ 0, consistent with the proof", "lmi": "W ≥ 0, consistent "
                   "with the LMI verdict"}.get(kind, "W ≥ 0 on this run (no proof)")
        rows.append(f"| {rt} | {mode} | {_fmt(lim, 'g')} | {amp:g} | {w:.4g} | {T:.3g} | "
                    f"{wmin * 1e3:.4g} | {run['W'][-1] * 1e3:.4g} | {lin * 1e3:.4g} | "
                    f"{ierr * 1e3:.1g} | {np.max(np.abs(run['tau_M'])):.3g} | {sat} | {res} |")
        name = f"{rt}/{mode}, limit {_fmt(lim, 'g')} N·m, τ = {amp:g} N·m at {w:.3g} rad/s"
        if kind == "proof":
            later = run["t"] > 0.05 * T
            gap = float(np.max(run["E"][later] - run["W"][later]))
            tol = 10 * ierr + 1e-9
            s_t.checks.append(Check(
                f"{name}: stored energy never exceeds the supplied energy",
                gap, tol, gap <= tol and wmin >= -tol,
                f"max over t > {0.05 * T:.2g} s of E − W = {gap:.3g} J (≤ 0 by the proof; "
                f"tolerance 10 × the integration error {ierr:.1g} J); dissipated by T: "
                f"{run['W'][-1] - run['E'][-1]:.4g} J; min W = {wmin:.3g} J; saturated: {sat}",
                unit="J"))
        elif kind == "witness":
            per = 2 * math.pi / w
            k = max(1, int(st.energy_periods // 2))
            dW = float(run["W"][-1] - np.interp(T - k * per, run["t"], run["W"]))
            dlin = lin * k * per / T
            rel = abs(dW - dlin) / abs(dlin)
            s_t.checks.append(Check(
                f"{name}: W(T) < 0 and the steady power matches the linear witness", rel, 0.1,
                wmin < -10 * ierr and rel <= 0.1,
                f"over the last {k} period(s) ΔW = {dW * 1e3:.4g} mJ vs ½a²Re G(jω)·{k}·2π/ω = "
                f"{dlin * 1e3:.4g} mJ; W(T) = {run['W'][-1] * 1e3:.4g} mJ (with the start-up "
                "transient); the limit is never reached, so the linear witness carries over: "
                "the limit cannot restore passivity"))
        else:
            s_t.checks.append(Check(
                f"{name}: min W(t)", wmin * 1e3, "finding", True,
                res + f"; integration error {ierr:.1g} J; saturated: {sat}", unit="mJ",
                finding=True))
    s_t.tables.append("\n".join(rows))
    s_t.data["energy_runs"] = [{"title": r["title"], "min_W": float(np.min(r["W"])),
                                "W_end": float(r["W"][-1])} for r in runs]
    s_t.figures.append((_fig_energy(out, runs),
                        "Supplied energy at the hand port in the nonlinear simulator, from "
                        "rest. Passivity from rest requires W(t) ≥ 0 at all t."))
    secs.append(s_t)

    from .._version import __version__

    meta = {"version": __version__, "elapsed_s": round(time.perf_counter() - t0, 1),
            "delta": DELTA}
    ok = write_report(out, "Passivity of the steering-column ports", secs, meta,
                      stem="passivity")
    return ok, secs, meta


def passivity_command(cfg: Config, args: argparse.Namespace) -> int:
    """``hsc-verify passivity --out DIR``: 0 when every check passes, else 1."""
    quiet = bool(getattr(args, "quiet", False))
    ok, secs, meta = passivity_report(cfg, args.out, quiet=quiet)
    if not quiet:
        nfail = sum(1 for s in secs for c in s.checks if not (c.passed or c.finding))
        sys.stderr.write(f"passivity: {'all checks passed' if ok else f'{nfail} FAILED'} in "
                         f"{meta['elapsed_s']} s; report in {Path(args.out) / 'passivity.md'}\n")
    return 0 if ok else 1
