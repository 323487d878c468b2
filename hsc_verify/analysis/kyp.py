"""The KYP LMI of any square LTI system on Clarabel's PSD cone, re-checked with numpy.

One builder for continuous and discrete time (:func:`kyp_lmi`): the KYP
matrix of a realization (A, B, C, D) at a storage P, with the feedforward
shift ν and the output-feedback weight ρ,

    continuous:  [[A'P + PA, PB − C'], [B'P − C, −(D + D')]]
    discrete:    [[A'PA − P, A'PB − C'], [B'PA − C, B'PB − (D + D')]]
                 + 2ν diag(0, I) + 2ρ [C D]'[C D].

L ⪯ 0 with P ⪰ 0 certifies that V = x'Px/2 is a storage for the supply
u'y − ν|u|² − ρ|y|² (ν = ρ = 0: passivity; ν alone: G − νI is passive, IFP(ν)).
Like python-control's ``ispassive`` (one LMI for both time domains), every
problem of the analyses is this LMI, affine in (P, ν, ρ, t)
(:func:`kyp_terms`), solved by :func:`solve_kyp` for one of the
:class:`Problem`\\ s.

The LMIs are solved in scaled coordinates (:func:`scale_system`, one
:class:`ScaledLTI`): time by ω0 (the geometric mean of the extreme non-zero
eigenvalue magnitudes, continuous time only), the states by a diagonal
balancing (:class:`Scaling`), and for :attr:`Scaling.SYSTEM` G by 1/g
(g = max(|D|, |C||B|) after balancing). Then L(P) = Sᵀ L_s(P_s) S with
S = diag(T⁻¹, √g I) and P = T⁻ᵀ P_s T⁻¹ / ω0 — a congruence, so a scaled
certificate proves the original one; ν = g ν_s and ρ = ρ_s / g.

Every solution is re-checked by one function (:func:`recheck`) into one
:class:`KYPCertificate`: eigenvalues of L and P in both coordinates, the
non-strict test :attr:`~KYPCertificate.ok` and the strict test
:attr:`~KYPCertificate.strict` (the Schur complement beyond rounding).
:func:`riccati_certificate` polishes a strict certificate through the
Riccati equation of the same inequality when the interior-point margin is
below the solver's accuracy.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from enum import Enum, StrEnum

import numpy as np
from scipy.linalg import matrix_balance

from ..numerics.clarabel_ import smat, solve_sdp, svec
from .lti import LTIArrays

__all__ = [
    "INDEX_BOUND",
    "NONSTRICT_RTOL",
    "P_TRACE_MAX",
    "SOLVER_TOL",
    "TRACE_WEIGHT",
    "KYPCertificate",
    "Problem",
    "ScaledLTI",
    "Scaling",
    "Source",
    "kyp_lmi",
    "kyp_terms",
    "recheck",
    "riccati_certificate",
    "scale_system",
    "solve_kyp",
    "solve_sdp_timed",
    "svec_basis",
]

#: Largest eigenvalue of L(P) admitted for a non-strict certificate, relative to the
#: size of the LMI's terms: the interior-point solution of a non-strictly feasible LMI
#: is feasible to about its tolerance times the data's size.
NONSTRICT_RTOL = 1e-7
#: Clarabel tolerances (gap and feasibility).
SOLVER_TOL = 1e-10
#: Trace bound on the scaled storage P_s of the bounded index problems (keeps them
#: bounded; balanced coordinates put the solutions at O(1); a bound of 1e6 made Clarabel
#: stall on well-posed problems). The margin problem needs none: its objective prices tr P.
P_TRACE_MAX = 1e4
#: Weight of tr P_s in the margin problem (min t + w tr P): without it the interior
#: point drifts along free directions of P towards the trace bound; small enough
#: not to move t (their trade-off is O(1) per unit of trace).
TRACE_WEIGHT = 1e-7
#: Bound on the scaled indices of the bounded index problems (the output-feedback index
#: of G = 0 is unbounded).
INDEX_BOUND = 1e6


class Problem(Enum):
    """The KYP SDPs of :func:`solve_kyp` (values: the problem solved, scaled coordinates)."""

    MARGIN = "min t + w tr P s.t. L(P) ⪯ tI, P ⪰ 0"
    STRICT_MARGIN = "max t s.t. L(P) + tI ⪯ 0, P ⪰ tI, t ≤ 1"
    IFP = "max ν s.t. L(P) + 2ν diag(0, I) ⪯ 0, P ⪰ 0"
    OFP = "max ρ s.t. L(P) + 2ρ [C D]'[C D] ⪯ 0, P ⪰ 0"


class Scaling(Enum):
    """What :func:`scale_system` balances (values: the description)."""

    SYSTEM = "[[A, B], [C, 0]] balanced, G scaled by 1/g"
    STATE = "A balanced, G unscaled"


# ------------------------------------------------------------------ scaling
@dataclass(frozen=True)
class ScaledLTI:
    """The scaled realization (see the module docstring) and its scalings.

    Attributes
    ----------
    A, B, C, D
        The scaled matrices.
    t
        The state scaling T = diag(t).
    w0
        The time scale ω0, rad/s (1 in discrete time).
    g
        The magnitude of G (1 for :attr:`Scaling.STATE`).
    discrete
        Discrete time.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    t: np.ndarray
    w0: float
    g: float
    discrete: bool

    def unscale(self, P_s: np.ndarray) -> np.ndarray:
        """P = T⁻ᵀ P_s T⁻¹ / ω0."""
        ti = 1.0 / self.t
        return (ti[:, None] * P_s * ti[None, :]) / self.w0

    def scale(self, P: np.ndarray) -> np.ndarray:
        """P_s = Tᵀ P T ω0 (the inverse of :meth:`unscale`)."""
        return self.t[:, None] * P * self.t[None, :] * self.w0


def scale_system(S: LTIArrays, scaling: Scaling = Scaling.SYSTEM) -> ScaledLTI:
    """Time, state and (for :attr:`Scaling.SYSTEM`) magnitude scaling of a realization.

    Parameters
    ----------
    S
        The system.
    scaling
        ``SYSTEM``: balance [[A, B], [C, 0]] (the input/output part keeping one
        common scale) and divide G by g; ``STATE``: balance A alone, G unchanged
        (the column's one-ports: the torsion-bar mode makes the angle and rate
        states differ by its frequency, balancing A equalises them).

    Returns
    -------
    ScaledLTI
    """
    n, m = S.B.shape
    w0 = 1.0
    if not S.discrete and n:
        mags = np.abs(np.linalg.eigvals(S.A))
        mags = mags[mags > 1e-8 * np.max(mags)]  # zero eigenvalues carry rounding only
        if mags.size:
            w0 = float(math.sqrt(np.max(mags) * np.min(mags)))
    A, B, C = S.A / w0, S.B / w0, S.C
    t = np.ones(n)
    if n:
        if scaling is Scaling.STATE:
            _, (t, _) = matrix_balance(A, permute=False, separate=True)
        else:
            M = np.block([[A, B], [C, np.zeros((m, m))]])
            _, (s, _) = matrix_balance(M, permute=False, separate=True)
            t = s[:n] / math.exp(float(np.mean(np.log(s[n:]))))
        A = A * (1.0 / t)[:, None] * t[None, :]
        B = B / t[:, None]
        C = C * t[None, :]
    if scaling is Scaling.STATE:
        return ScaledLTI(A, B, C, S.D, t, w0, 1.0, S.discrete)
    g = max(_norm(S.D), _norm(C) * _norm(B) if n else 0.0)
    g = g if g > 0 else 1.0
    r = math.sqrt(g)
    return ScaledLTI(A, B / r, C / r, S.D / g, t, w0, g, S.discrete)


# ------------------------------------------------------------------ the LMI
def _norm(M: np.ndarray) -> float:
    return float(np.linalg.norm(M, 2)) if M.size else 0.0


def _lam_max(M: np.ndarray) -> float:
    return float(np.max(np.linalg.eigvalsh(M))) if M.size else -math.inf


def _lam_min(M: np.ndarray) -> float:
    return float(np.min(np.linalg.eigvalsh(M))) if M.size else math.inf


def svec_basis(n: int) -> list[np.ndarray]:
    """smat(e_k): the symmetric n × n matrices of the svec coordinates."""
    N = n * (n + 1) // 2
    return [smat(np.eye(N)[k], n) for k in range(N)]


def _storage_part(S: LTIArrays | ScaledLTI, P: np.ndarray) -> np.ndarray:
    """The part of the KYP matrix linear in P (not symmetrised)."""
    A, B = S.A, S.B
    n, m = B.shape
    L = np.zeros((n + m, n + m))
    if S.discrete:
        L[:n, :n] = A.T @ P @ A - P
        L[:n, n:] = A.T @ P @ B
        L[n:, :n] = B.T @ P @ A
        L[n:, n:] = B.T @ P @ B
    else:
        L[:n, :n] = A.T @ P + P @ A
        L[:n, n:] = P @ B
        L[n:, :n] = B.T @ P
    return L


def kyp_lmi(S: LTIArrays | ScaledLTI, P: np.ndarray, nu: float = 0.0, rho: float = 0.0
            ) -> np.ndarray:
    """The KYP matrix of a realization at P, plus the ν and ρ terms, symmetrised.

    Parameters
    ----------
    S
        The realization (continuous or discrete; original or scaled).
    P
        The storage matrix (n × n).
    nu, rho
        Feedforward shift (units of G) and output-feedback weight (units of 1/G).

    Returns
    -------
    ndarray (n + m, n + m)
    """
    n, m = S.B.shape
    L = _storage_part(S, P)
    L[:n, n:] -= S.C.T
    L[n:, :n] -= S.C
    L[n:, n:] -= S.D + S.D.T
    L[n:, n:] += 2.0 * nu * np.eye(m)
    CD = np.hstack([S.C, S.D])
    L += 2.0 * rho * CD.T @ CD
    return 0.5 * (L + L.T)


def kyp_terms(Z: ScaledLTI) -> tuple[np.ndarray, list[np.ndarray], np.ndarray, np.ndarray]:
    """L(P, ν, ρ) = L0 + Σ p_k L_k + ν Lν + ρ Lρ for P = Σ p_k smat(e_k) (scaled).

    Returns
    -------
    (L0, [L_k], Lν, Lρ)
    """
    n, m = Z.B.shape
    L0 = kyp_lmi(Z, np.zeros((n, n)))
    Ls = [_storage_part(Z, E) for E in svec_basis(n)]
    Lnu = np.zeros((n + m, n + m))
    Lnu[n:, n:] = 2.0 * np.eye(m)
    CD = np.hstack([Z.C, Z.D])
    return L0, Ls, Lnu, 2.0 * CD.T @ CD


# ------------------------------------------------------------ the re-check
class Source(StrEnum):
    """Where a certificate's P comes from (the value is the report's text)."""

    CLARABEL = "clarabel"
    RICCATI = "riccati"
    ENERGY = "energy+lyapunov"


@dataclass(frozen=True)
class KYPCertificate:
    """A solved KYP LMI and its numpy re-check (:func:`recheck`).

    Attributes
    ----------
    status
        Clarabel's status string (and the formulation, for the storage ladder).
    value
        The optimum: the margin t or the index (ν, ρ; in the system's units).
    nu, rho
        The ν and ρ at which L was evaluated (the system's units).
    P, P_s
        The storage in original and in scaled coordinates.
    lam_max_L, lam_min_P
        λ_max L(P_s) and λ_min P_s, scaled coordinates.
    lam_max_L_orig, lam_min_P_orig
        The same in the original coordinates (a congruence: same signs up to rounding).
    L_scale
        Size of the LMI's terms at P: the largest 2-norm of the storage part's blocks
        (A'P + PA and PB; discrete A'PA − P, A'PB and B'PB), of C and of D + D' (scaled).
    data_scale, round_L, tol
        Size of the LMI's constant part (2-norm, at least 1: the scaled data are O(1)),
        the rounding scale of λ_max L, 100 (n + m) eps max(data_scale, |L − L(0)|), and
        the admitted λ_max L of :attr:`ok`, NONSTRICT_RTOL · data_scale + round_L.
    round_P
        Rounding scale of the eigenvalues: 100 (n + m) eps max(|L|₂, |P_s|₂, 1).
    schur_max, schur_tol
        λ_max of the Schur complement L₁₁ + L₁₂ R⁻¹ L₁₂' with R = −L₂₂ ≻ 0 (scaled)
        and its rounding scale (NaN when R is not positive definite). With R ≻ 0,
        L ≺ 0 ⇔ this complement ≺ 0; it is the rounding-robust form of the strict
        test, because λ_max(L) itself shrinks like |R|² when R is small.
    iterations, solve_time
        Clarabel's iterations and wall time (s).
    source
        :class:`Source`: Clarabel, the Riccati polish, or an exact storage plus a
        Lyapunov term.
    """

    status: str
    value: float
    nu: float
    rho: float
    P: np.ndarray
    P_s: np.ndarray
    lam_max_L: float
    lam_min_P: float
    lam_max_L_orig: float
    lam_min_P_orig: float
    L_scale: float
    data_scale: float
    round_L: float
    tol: float
    round_P: float
    schur_max: float
    schur_tol: float
    iterations: int
    solve_time: float
    source: Source = Source.CLARABEL

    @property
    def ok(self) -> bool:
        """L(P) ⪯ 0 and P ⪰ 0 re-checked to NONSTRICT_RTOL (of the constant part's size)."""
        psz = _norm(self.P_s)
        return bool(math.isfinite(self.lam_max_L) and self.lam_max_L <= self.tol
                    and (self.P_s.size == 0 or self.lam_min_P >= -NONSTRICT_RTOL * psz))

    @property
    def ok_terms(self) -> bool:
        """L(P) ⪯ 0 to NONSTRICT_RTOL · :attr:`L_scale` and P ⪰ 0 to NONSTRICT_RTOL |P|.

        The column's non-strict test (its report states λ_max L / L_scale): the size of
        the terms at P, where :attr:`ok` takes the constant part's (the general check's).
        """
        return bool(np.all(np.isfinite(self.P_s)) and self.lam_max_L <= NONSTRICT_RTOL
                    * self.L_scale and self.lam_min_P >= -NONSTRICT_RTOL * _norm(self.P_s))

    @property
    def strict(self) -> bool:
        """L(P) ≺ 0 and P ≻ 0 beyond rounding (Schur-complement form, scaled coordinates).

        Also requires P ≻ 0 in the original coordinates (a congruence keeps the sign).
        """
        return (math.isfinite(self.schur_max) and self.schur_max < -self.schur_tol
                and self.lam_min_P > self.round_P and self.lam_min_P_orig > 0)


def _schur(L: np.ndarray, n: int) -> tuple[float, float]:
    """λ_max of L₁₁ + L₁₂ R⁻¹ L₁₂' (R = −L₂₂) and its rounding scale; NaN unless R ≻ 0."""
    R = -L[n:, n:]
    if not np.all(np.linalg.eigvalsh(R) > 0):
        return float("nan"), float("nan")
    X, Y = L[:n, :n], L[:n, n:]
    Q = Y @ np.linalg.solve(R, Y.T)
    Sc = X + Q
    eps = np.finfo(float).eps
    return _lam_max(0.5 * (Sc + Sc.T)), 100 * L.shape[0] * eps * (_norm(X) + _norm(Q) + 1.0)


def recheck(S: LTIArrays, Z: ScaledLTI, P_s: np.ndarray, status: str, value: float,
            it: int = 0, el: float = 0.0, nu_s: float = 0.0, rho_s: float = 0.0,
            source: Source = Source.CLARABEL) -> KYPCertificate:
    """Re-check a scaled storage P_s at the scaled shifts (ν_s, ρ_s), scaled and original.

    Parameters
    ----------
    S, Z
        The system and its scaled form.
    P_s
        The candidate storage (scaled coordinates; symmetrised here).
    status, value, it, el, source
        The solve's status, optimum, iterations, wall time (s) and source, carried along.
    nu_s, rho_s
        The shifts in scaled units (ν = g ν_s, ρ = ρ_s / g).

    Returns
    -------
    KYPCertificate
    """
    P_s = 0.5 * (P_s + P_s.T)
    n = P_s.shape[0]
    L = kyp_lmi(Z, P_s, nu_s, rho_s)
    Lc = kyp_lmi(Z, np.zeros_like(P_s), nu_s, rho_s)
    eps = np.finfo(float).eps
    data = max(_norm(Lc), 1.0)  # the scaled data are O(1) by construction: 1 is the floor
    rnd = 100 * L.shape[0] * eps * max(data, _norm(L - Lc))
    lin = _storage_part(Z, P_s)
    terms = max(_norm(lin[:n, :n]), _norm(lin[:n, n:]), _norm(Z.C), _norm(Z.D + Z.D.T),
                _norm(lin[n:, n:]))
    round_P = 100 * L.shape[0] * eps * max(_norm(L), _norm(P_s), 1.0)
    smax, stol = _schur(L, n)
    P = Z.unscale(P_s)
    rho = rho_s / Z.g if math.isfinite(rho_s) else 0.0
    Lo = kyp_lmi(S, P, nu_s * Z.g, rho)
    return KYPCertificate(status, float(value), nu_s * Z.g, rho, P, P_s, _lam_max(L),
                          _lam_min(P_s), _lam_max(Lo), _lam_min(P), terms, data, rnd,
                          NONSTRICT_RTOL * data + rnd, round_P, smax, stol, it, el, source)


# ------------------------------------------------------------------ solves
def solve_sdp_timed(q: np.ndarray, lin: list, psd: list, tol: float = SOLVER_TOL
                    ) -> tuple[str, np.ndarray, int, float]:
    """:func:`~hsc_verify.numerics.clarabel_.solve_sdp` (300 iterations at most).

    Returns
    -------
    (status, x, iterations, wall time s)
    """
    t0 = time.perf_counter()
    status, x, sol = solve_sdp(q, lin, psd, tol=tol, max_iter=300)
    return status, x, int(sol.iterations), time.perf_counter() - t0


def solve_kyp(S: LTIArrays, Z: ScaledLTI, problem: Problem, nu: float = 0.0, rho: float = 0.0,
              weight: float = TRACE_WEIGHT, tol: float = SOLVER_TOL, bounded: bool = True
              ) -> KYPCertificate:
    """One KYP SDP in scaled coordinates (see :class:`Problem`), re-checked at its optimum.

    Parameters
    ----------
    S, Z
        The system and its scaled form.
    problem
        ``MARGIN``: min t + w tr P s.t. L(P) + 2ν diag(0, I) + 2ρ[C D]'[C D] ⪯ tI, P ⪰ 0
        (fixed ν, ρ in the system's units); ``STRICT_MARGIN``: max t s.t. that L + tI ⪯ 0,
        P ⪰ tI, t ≤ 1 (t* > 0: a strict certificate); ``IFP``: max ν s.t.
        L(P) + 2ν diag(0, I) ⪯ 0; ``OFP``: max ρ s.t. L(P) + 2ρ[C D]'[C D] ⪯ 0.
    nu, rho
        The fixed shifts of the margin problems.
    weight
        w (``MARGIN`` only).
    tol
        Clarabel's tolerance.
    bounded
        The index problems also ask tr P ≤ P_TRACE_MAX and the index ≤ INDEX_BOUND
        (scaled).

    Returns
    -------
    KYPCertificate
        ``value``: t*, ν* or ρ* (inf when ρ reaches INDEX_BOUND).
    """
    n, m = Z.B.shape
    nu_s, rho_s = nu / Z.g, rho * Z.g
    L0, Ls, Lnu, Lrho = kyp_terms(Z)
    N = len(Ls)
    index = problem in (Problem.IFP, Problem.OFP)
    extra = {Problem.MARGIN: -np.eye(n + m), Problem.STRICT_MARGIN: np.eye(n + m),
             Problem.IFP: Lnu, Problem.OFP: Lrho}[problem]
    q = np.zeros(N + 1)
    q[-1] = 1.0 if problem is Problem.MARGIN else -1.0
    if n and problem is Problem.MARGIN:
        q[:N] = weight * svec(np.eye(n))
    psd: list[tuple[np.ndarray, list[np.ndarray]]] = [(L0 + nu_s * Lnu + rho_s * Lrho,
                                                        [*Ls, extra])]
    lin: list[tuple[np.ndarray, float]] = []
    if n:
        tP = np.eye(n) if problem is Problem.STRICT_MARGIN else np.zeros((n, n))
        psd.append((np.zeros((n, n)), [*(-E for E in svec_basis(n)), tP]))
    if problem is Problem.STRICT_MARGIN:
        lin.append((np.r_[np.zeros(N), 1.0], 1.0))
    elif index and bounded:
        if n:
            lin.append((np.r_[svec(np.eye(n)), 0.0], P_TRACE_MAX))
        lin.append((np.r_[np.zeros(N), 1.0], INDEX_BOUND))
    status, x, it, el = solve_sdp_timed(q, lin, psd, tol)
    v = float(x[-1])
    P_s = smat(x[:N], n) if n else np.zeros((0, 0))
    value = v
    if problem is Problem.IFP:
        nu_s, value = v, v * Z.g
    elif problem is Problem.OFP:
        rho_s, value = v, v / Z.g
        if bounded and v >= INDEX_BOUND * (1 - 1e-6):
            value = math.inf
    return recheck(S, Z, P_s, status, value, it, el, nu_s, rho_s)


def riccati_certificate(S: LTIArrays, Z: ScaledLTI, nu: float,
                        eps_list: tuple[float, ...] = (1e-8, 1e-9, 1e-10, 1e-11, 1e-12)
                        ) -> KYPCertificate | None:
    """A strict KYP certificate for G − ν (continuous time) from the Riccati equation.

    With R = D + D' − 2ν ≻ 0 the LMI L(P, ν) ≺ 0 is equivalent to the Riccati
    inequality A'P + PA + (PB − C')R⁻¹(B'P − C) ≺ 0. Its equation with
    right-hand side −εI is solved by ``scipy.linalg.solve_continuous_are``
    (X = −P, s = C'; scaled coordinates); the first ε whose solution passes the
    re-check (:attr:`KYPCertificate.strict`) is returned. Used when the
    interior-point margin is below Clarabel's tolerance (strictly proper
    passive systems: the margin of G + δ is ~δ² small).

    Parameters
    ----------
    S, Z
        The system and its scaled form.
    nu
        The index to certify (the system's units).
    eps_list
        Right-hand sides −εI tried in turn.

    Returns
    -------
    KYPCertificate or None
        The first strict re-checked certificate, else None.
    """
    from scipy.linalg import solve_continuous_are

    nu_s = nu / Z.g
    R = Z.D + Z.D.T - 2.0 * nu_s * np.eye(Z.D.shape[0])
    if Z.discrete or not np.all(np.linalg.eigvalsh(R) > 0):
        return None
    n = Z.A.shape[0]
    t0 = time.perf_counter()
    for eps in eps_list:
        try:
            X = solve_continuous_are(Z.A, Z.B, -eps * np.eye(n), R, s=Z.C.T)
        except (ValueError, np.linalg.LinAlgError):
            continue
        res = recheck(S, Z, -X, "riccati", eps, 0, time.perf_counter() - t0, nu_s,
                      source=Source.RICCATI)
        if res.strict:
            return res
    return None
