"""KYP LMIs of a port on Clarabel's PSD cone, with certificates re-checked by numpy.

A port G is passive iff (KYP) some P ⪰ 0 makes
L(P, 0) = [[A'P + PA, PB − C'], [B'P − C, −(D + D')]] ⪯ 0; it is input-
feedforward passive with index ν (IFP(ν): ∫u y ≥ ν ∫u²) iff G − ν is
passive, i.e. L(P, ν) = L(P, 0) + diag(0, 2ν) ⪯ 0. The index is the largest
such ν (an LMI in P, ν: :func:`ifp_index_lmi`), solved on Clarabel's PSD cone
(:func:`hsc_verify.numerics.clarabel_.solve_sdp`) in the scaled coordinates
of :func:`hsc_verify.analysis.ports.scaled`. Because D = 0 for the column's
ports the index of a passive port is exactly 0 and the LMI at ν = 0 is only
non-strictly feasible; strict certificates (:func:`strict_certificate`: the
margin LMI, else the Riccati equation of the same inequality, else an exact
storage plus a Lyapunov term) are for ν = index − δ. Every solution is
re-checked in :class:`LMIResult` (eigenvalues and the Schur complement).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..numerics.clarabel_ import smat, solve_sdp
from .ports import PortSystem, Scaled, scaled

__all__ = [
    "NONSTRICT_RTOL",
    "SOLVER_TOL",
    "LMIResult",
    "energy_strict_certificate",
    "ifp_index_lmi",
    "kyp_matrix",
    "margin_lmi",
    "riccati_certificate",
    "strict_certificate",
]

#: Largest eigenvalue of L(P, 0) admitted for the non-strict certificate at
#: nu = 0, relative to the size of the LMI's terms (LMIResult.L_scale): the
#: interior-point solution of a non-strictly feasible LMI is feasible to about
#: its tolerance times the data's size.
NONSTRICT_RTOL = 1e-7
#: Clarabel tolerances (gap and feasibility).
SOLVER_TOL = 1e-10


def _basis(n: int) -> list[np.ndarray]:
    """smat(e_k): the symmetric matrices of the svec coordinates."""
    m = n * (n + 1) // 2
    return [smat(np.eye(m)[k], n) for k in range(m)]


def kyp_matrix(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, P: np.ndarray,
               nu: float = 0.0) -> np.ndarray:
    """L(P, ν) = [[A'P + PA, PB − C'], [B'P − C, −(D + D') + 2ν I]].

    L(P, ν) ⪯ 0 with P ⪰ 0 certifies that G − ν I is passive (IFP(ν)).

    Parameters
    ----------
    A, B, C, D
        The realization (n × n, n × m, m × n, m × m).
    P
        The storage matrix (n × n, symmetric).
    nu
        The feedforward index tested.

    Returns
    -------
    ndarray (n + m, n + m)
        L(P, ν), symmetrised.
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
    """Re-check a candidate P_s (scaled coordinates) with numpy: the :class:`LMIResult`."""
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

    Parameters
    ----------
    S
        The scaled port.
    P_energy
        The exact storage in the port's own coordinates.
    nu
        The index to certify (below D).

    Returns
    -------
    LMIResult or None
        The re-checked certificate when it is strict, else None.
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

    Parameters
    ----------
    sys
        The port.
    nu
        The index to certify.
    S
        Its scaled form (computed when None).
    eps_list
        Right-hand sides −εI tried in turn.

    Returns
    -------
    LMIResult or None
        The first strict re-checked certificate, else None.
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

    Solved in the scaled coordinates of :func:`~hsc_verify.analysis.ports.scaled`
    (or ``S``); ``value`` is ν*.

    Parameters
    ----------
    sys
        The port.
    S
        Its scaled form (computed when None).

    Returns
    -------
    LMIResult
        The maximisation's optimum and its re-check.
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

    Parameters
    ----------
    sys
        The port.
    nu
        The fixed index.
    S
        Its scaled form (computed when None).
    t_max
        Upper bound on the margin (keeps the problem bounded).

    Returns
    -------
    LMIResult
        ``value`` = t*, with the re-checked solution.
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


def strict_certificate(sys: PortSystem, nu: float, S: Scaled | None = None,
                       energy_P: np.ndarray | None = None) -> LMIResult:
    """The best attempt at a strict certificate for G − ν (check ``.strict``).

    Clarabel's margin LMI first; when its margin is below the solver's
    accuracy, the Riccati equation of the same inequality
    (:func:`riccati_certificate`), then an exact storage plus a Lyapunov term
    (:func:`energy_strict_certificate`, when ``energy_P`` is given).

    Parameters
    ----------
    sys
        The port.
    nu
        The index to certify.
    S
        Its scaled form (computed when None).
    energy_P
        An exact storage (:func:`~hsc_verify.analysis.ports.energy_certificate`) or None.

    Returns
    -------
    LMIResult
        The first strict certificate found, else the margin LMI's result.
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
