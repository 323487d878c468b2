"""KYP LMIs of a general square system on Clarabel's PSD cone, re-checked with numpy.

The KYP matrix of a realization (A, B, C, D) at a storage P, with the
feedforward shift ν and the output-feedback weight ρ (:func:`kyp_lmi`):

    continuous:  [[A'P + PA, PB − C'], [B'P − C, −(D + D')]]
    discrete:    [[A'PA − P, A'PB − C'], [B'PA − C, B'PB − (D + D')]]
                 + 2ν diag(0, I) + 2ρ [C D]'[C D].

L ⪯ 0 with P ⪰ 0 certifies that V = x'Px/2 is a storage for the supply
u'y − ν|u|² − ρ|y|² (ν = ρ = 0: passivity). The LMIs are solved in scaled
coordinates (:func:`scale_system`): time by ω0 (the geometric mean of the
extreme non-zero eigenvalue magnitudes, continuous time only), the states by
a diagonal balancing of [[A, B], [C, 0]], G by 1/g (g = max(|D|, |C||B|)
after balancing). Then L(P) = Sᵀ L_s(P_s) S with S = diag(T⁻¹, √g I) and
P = T⁻ᵀ P_s T⁻¹ / ω0 — a congruence, so a scaled certificate proves the
original one; ν = g ν_s and ρ = ρ_s / g.

:func:`storage_certificate` finds a passivity storage by a ladder of
formulations, each re-checked (:class:`KYPCertificate`): for a continuous
system with D + D' singular, the *reduced* LMI on the affine set
(PB − C')U₀ = 0 (U₀ spanning the null space of D + D'; the LMI's rows in
those directions are then identically zero and what is left is strictly
feasible for a strictly positive real G); then the whole LMI, with and
without a small weight on tr P; and, with poles on the boundary, the
lossless split (:func:`lossless_split`), which solves the boundary block's
equalities exactly and the LMI only for the stable block.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass

import numpy as np
from scipy.linalg import matrix_balance

from ..numerics.clarabel_ import smat, solve_sdp, solved, svec
from .general import LTIArrays
from .kyp import NONSTRICT_RTOL, SOLVER_TOL

__all__ = [
    "INDEX_BOUND",
    "P_TRACE_MAX",
    "TRACE_WEIGHT",
    "KYPCertificate",
    "ScaledLTI",
    "kyp_lmi",
    "lossless_split",
    "scale_system",
    "solve_kyp",
    "storage_certificate",
]

#: Trace bound on the scaled storage P_s of the index problems (keeps them bounded;
#: balanced coordinates put the solutions at O(1); a bound of 1e6 made Clarabel stall
#: on well-posed problems). The margin problem needs none: its objective prices tr P.
P_TRACE_MAX = 1e4
#: Weight of tr P_s in the margin problem (min t + w tr P): without it the interior
#: point drifts along free directions of P towards the trace bound; small enough
#: not to move t (their trade-off is O(1) per unit of trace).
TRACE_WEIGHT = 1e-7
#: Bound on the scaled indices (the output-feedback index of G = 0 is unbounded).
INDEX_BOUND = 1e6


@dataclass(frozen=True)
class KYPCertificate:
    """A solved KYP LMI and its numpy re-check.

    Attributes
    ----------
    status
        Clarabel's status string (and the formulation, for the storage ladder).
    value
        The optimum: the margin t (L ⪯ tI) or the index (ν, ρ; in the system's units).
    P, P_s
        The storage in original and in scaled coordinates.
    lam_max_L, lam_min_P
        λ_max L(P_s) (at the optimum, for the index problems) and λ_min P_s, scaled.
    L_scale
        Size of the LMI's constant part (2-norm, at least 1: the scaled data are O(1)).
    tol
        Admitted λ_max L: NONSTRICT_RTOL · L_scale + round_L.
    lam_max_L_orig, lam_min_P_orig
        The same in the original coordinates (a congruence: same signs up to rounding).
    round_L
        Rounding scale of λ_max L: 100 (n + m) eps max(L_scale, |L − L(0)|).
    iterations, solve_time
        Clarabel's iterations and wall time (s).
    """

    status: str
    value: float
    P: np.ndarray
    P_s: np.ndarray
    lam_max_L: float
    lam_min_P: float
    L_scale: float
    tol: float
    lam_max_L_orig: float
    lam_min_P_orig: float
    round_L: float
    iterations: int
    solve_time: float

    @property
    def ok(self) -> bool:
        """L(P) ⪯ 0 and P ⪰ 0 re-checked to NONSTRICT_RTOL."""
        psz = _norm(self.P_s)
        return bool(math.isfinite(self.lam_max_L) and self.lam_max_L <= self.tol
                    and (self.P_s.size == 0 or self.lam_min_P >= -NONSTRICT_RTOL * psz))

    @property
    def strict(self) -> bool:
        """L(P) ≺ 0 beyond rounding (a strictly passive storage)."""
        return bool(math.isfinite(self.lam_max_L) and self.lam_max_L < -self.round_L)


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
        The magnitude of G.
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


def scale_system(S: LTIArrays) -> ScaledLTI:
    """Time, state and magnitude scaling of a realization (see the module docstring)."""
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
        M = np.block([[A, B], [C, np.zeros((m, m))]])
        _, (s, _) = matrix_balance(M, permute=False, separate=True)
        t = s[:n] / math.exp(float(np.mean(np.log(s[n:]))))
        A = A * (1.0 / t)[:, None] * t[None, :]
        B = B / t[:, None]
        C = C * t[None, :]
    g = max(float(np.linalg.norm(S.D, 2)),
            float(np.linalg.norm(C, 2)) * float(np.linalg.norm(B, 2)) if n else 0.0)
    g = g if g > 0 else 1.0
    r = math.sqrt(g)
    return ScaledLTI(A, B / r, C / r, S.D / g, t, w0, g, S.discrete)


# ------------------------------------------------------------------ pieces
def _norm(M: np.ndarray) -> float:
    return float(np.linalg.norm(M, 2)) if M.size else 0.0


def _lam_max(M: np.ndarray) -> float:
    return float(np.max(np.linalg.eigvalsh(M))) if M.size else -math.inf


def _lam_min(M: np.ndarray) -> float:
    return float(np.min(np.linalg.eigvalsh(M))) if M.size else math.inf


def _basis(n: int) -> list[np.ndarray]:
    N = n * (n + 1) // 2
    return [smat(np.eye(N)[k], n) for k in range(N)]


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
    A, B, C, D = S.A, S.B, S.C, S.D
    n, m = B.shape
    if S.discrete:
        top = np.hstack([A.T @ P @ A - P, A.T @ P @ B - C.T])
        bot = np.hstack([B.T @ P @ A - C, B.T @ P @ B - (D + D.T)])
    else:
        top = np.hstack([A.T @ P + P @ A, P @ B - C.T])
        bot = np.hstack([B.T @ P - C, -(D + D.T)])
    L = np.vstack([top, bot])
    L[n:, n:] += 2.0 * nu * np.eye(m)
    CD = np.hstack([C, D])
    L += 2.0 * rho * CD.T @ CD
    return 0.5 * (L + L.T)


def _terms(Z: ScaledLTI) -> tuple[np.ndarray, list[np.ndarray], np.ndarray, np.ndarray]:
    """L(P) = L0 + Σ p_k L_k for P = Σ p_k smat(e_k); the ν and ρ terms (scaled)."""
    n, m = Z.B.shape
    zero = np.zeros((n, n))
    L0 = kyp_lmi(Z, zero)
    Ls = [kyp_lmi(Z, E) - L0 for E in _basis(n)]
    Lnu = np.zeros((n + m, n + m))
    Lnu[n:, n:] = 2.0 * np.eye(m)
    CD = np.hstack([Z.C, Z.D])
    return L0, Ls, Lnu, 2.0 * CD.T @ CD


def _recheck(S: LTIArrays, Z: ScaledLTI, P_s: np.ndarray, status: str, value: float,
             it: int, el: float, nu_s: float = 0.0, rho_s: float = 0.0) -> KYPCertificate:
    """Re-check a scaled storage P_s at the shifts (ν_s, ρ_s), scaled and original."""
    P_s = 0.5 * (P_s + P_s.T)
    L = kyp_lmi(Z, P_s, nu_s, rho_s)
    Lc = kyp_lmi(Z, np.zeros_like(P_s), nu_s, rho_s)
    # the scaled data are O(1) by construction (g): 1 is the floor of the terms' size
    scale = max(_norm(Lc), 1.0)
    rnd = 100 * L.shape[0] * np.finfo(float).eps * max(scale, _norm(L - Lc))
    P = Z.unscale(P_s)
    Lo = kyp_lmi(S, P, nu_s * Z.g, rho_s / Z.g if math.isfinite(rho_s) else 0.0)
    return KYPCertificate(status, float(value), P, P_s, _lam_max(L), _lam_min(P_s), scale,
                          NONSTRICT_RTOL * scale + rnd, _lam_max(Lo), _lam_min(P), rnd, it, el)


def _sdp(q: np.ndarray, lin: list, psd: list, tol: float) -> tuple[str, np.ndarray, int, float]:
    t0 = time.perf_counter()
    status, x, sol = solve_sdp(q, lin, psd, tol=tol, max_iter=300)
    return status, x, int(sol.iterations), time.perf_counter() - t0


# ------------------------------------------------------------------ solves
def solve_kyp(S: LTIArrays, Z: ScaledLTI, kind: str, nu: float = 0.0, rho: float = 0.0,
              weight: float = TRACE_WEIGHT, tol: float = SOLVER_TOL) -> KYPCertificate:
    """One KYP SDP in scaled coordinates, re-checked at its optimum.

    Parameters
    ----------
    S, Z
        The system and its scaled form.
    kind
        ``margin``: min t + w tr P s.t. L(P) + 2ν diag(0, I) + 2ρ[C D]'[C D] ⪯ tI
        (fixed ν, ρ in the system's units); ``ifp``: max ν s.t. L(P) + 2ν diag(0, I) ⪯ 0;
        ``ofp``: max ρ s.t. L(P) + 2ρ[C D]'[C D] ⪯ 0. Always P ⪰ 0; the index problems
        also tr P ≤ P_TRACE_MAX and the index ≤ INDEX_BOUND (scaled).
    nu, rho
        The fixed shifts of ``margin``.
    weight
        w (``margin`` only).
    tol
        Clarabel's tolerance.

    Returns
    -------
    KYPCertificate
        ``value``: t*, ν* or ρ* (inf when ρ reaches INDEX_BOUND).
    """
    n, m = Z.B.shape
    nu_s, rho_s = nu / Z.g, rho * Z.g
    L0, Ls, Lnu, Lrho = _terms(Z)
    N = len(Ls)
    extra = {"margin": -np.eye(n + m), "ifp": Lnu, "ofp": Lrho}[kind]
    q = np.zeros(N + 1)
    q[-1] = 1.0 if kind == "margin" else -1.0
    if n and kind == "margin":
        q[:N] = weight * svec(np.eye(n))
    psd = [(L0 + nu_s * Lnu + rho_s * Lrho, [*Ls, extra])]
    lin: list[tuple[np.ndarray, float]] = []
    if n:
        psd.append((np.zeros((n, n)), [*(-E for E in _basis(n)), np.zeros((n, n))]))
    if kind != "margin":  # (the margin problem is bounded by its weight on tr P)
        if n:
            lin.append((np.r_[svec(np.eye(n)), 0.0], P_TRACE_MAX))
        lin.append((np.r_[np.zeros(N), 1.0], INDEX_BOUND))
    status, x, it, el = _sdp(q, lin, psd, tol)
    v = float(x[-1])
    P_s = smat(x[:N], n) if n else np.zeros((0, 0))
    if kind == "ifp":
        nu_s = v
    elif kind == "ofp":
        rho_s = v
    value = {"margin": v, "ifp": v * Z.g, "ofp": v / Z.g}[kind]
    if kind == "ofp" and v >= INDEX_BOUND * (1 - 1e-6):
        value = math.inf
    return _recheck(S, Z, P_s, status, value, it, el, nu_s, rho_s)


def _reduced(S: LTIArrays, Z: ScaledLTI) -> KYPCertificate | None:
    """The margin LMI on the affine set (PB − C')U₀ = 0 (continuous, D + D' singular).

    U₀ spans the null space of D + D' (scaled: eigenvalues below 1e-12), U₁ its
    complement; the LMI's U₀ rows vanish on the set, so L ⪯ tI ⇔ W'LW ⪯ tI with
    W = diag(I, U₁). P = smat(p₀ + Nα) over the set's particular solution p₀
    and null-space basis N; min t + w tr P over (α, t).
    """
    n, m = Z.B.shape
    if Z.discrete or not n:
        return None
    ev, U = np.linalg.eigh(Z.D + Z.D.T)
    zero = np.abs(ev) <= 1e-12 * max(1.0, float(np.max(np.abs(ev))))
    if not np.any(zero):
        return None
    U0, U1 = U[:, zero], U[:, ~zero]
    basis = _basis(n)
    M = np.array([(E @ Z.B @ U0).ravel() for E in basis]).T
    f = (Z.C.T @ U0).ravel()
    p0, *_ = np.linalg.lstsq(M, f, rcond=None)
    if np.linalg.norm(M @ p0 - f) > 1e-10 * max(1.0, float(np.linalg.norm(f))):
        return None  # no P with PBU₀ = C'U₀
    _, sv, Vh = np.linalg.svd(M)
    Nb = Vh[int(np.sum(sv > 1e-12 * max(float(sv[0]) if sv.size else 0.0, 1.0))):].T
    W = np.zeros((n + m, n + U1.shape[1]))
    W[:n, :n] = np.eye(n)
    W[n:, n:] = U1
    L0, Ls, _, _ = _terms(Z)
    Lp = W.T @ (L0 + sum(pk * Lk for pk, Lk in zip(p0, Ls, strict=True))) @ W
    La = [W.T @ sum(c * Lk for c, Lk in zip(col, Ls, strict=True)) @ W for col in Nb.T]
    K = len(La)
    P0, Pa = smat(p0, n), [smat(col, n) for col in Nb.T]
    nr = Lp.shape[0]
    q = np.zeros(K + 1)
    q[-1] = 1.0
    q[:K] = [TRACE_WEIGHT * float(np.trace(E)) for E in Pa]
    psd = [(Lp, [*La, -np.eye(nr)]), (-P0, [*(-E for E in Pa), np.zeros((n, n))])]
    status, x, it, el = _sdp(q, [], psd, SOLVER_TOL)
    P_s = P0 + sum(a * E for a, E in zip(x[:K], Pa, strict=True)) if K else P0
    return _recheck(S, Z, np.asarray(P_s, float), f"{status} (reduced)", float(x[-1]), it, el)


def lossless_split(S: LTIArrays, Z: ScaledLTI) -> KYPCertificate | None:
    """A storage built block by block when the whole LMI is too degenerate for Clarabel.

    The ordered real Schur form, block-diagonalised (V = U [[I, X], [0, I]] as
    in :func:`~.general_stability.check_stability`), splits the realization into a
    strictly stable block (T11, B1, C1) and a boundary block (T22, B2, C2). With
    P̃ = diag(P1, P0) the KYP matrix of the boundary block vanishes when P0 solves
    T22'P0 + P0T22 = 0, P0B2 = C2' (discrete: T22'P0T22 = P0, T22'P0B2 = C2'),
    and what is left is the KYP LMI of (T11, B1, C1, D) (discrete: with D + D'
    lowered by B2'P0B2). P0 is the least-squares solution of the equalities,
    moved along their null space to P0 ⪰ 0 by a small SDP when needed; P1 comes
    from :func:`storage_certificate` on the stable block. P = V⁻ᵀ P̃ V⁻¹ is
    re-checked on the whole system; None when a step fails.

    Parameters
    ----------
    S, Z
        The system and its scaled form.

    Returns
    -------
    KYPCertificate or None
    """
    from scipy.linalg import solve_sylvester

    n = S.n
    tol = S.boundary_tol()
    t0 = time.perf_counter()
    T, U, ns = S.stable_schur()
    if ns == n or np.any(S.distance(np.linalg.eigvals(T[ns:, ns:])) > tol):
        return None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        X = (solve_sylvester(T[:ns, :ns], -T[ns:, ns:], -T[:ns, ns:]) if ns
             else np.zeros((0, n)))
    Vb = np.eye(n)
    Vb[:ns, ns:] = X
    V = U @ Vb
    Vi = np.linalg.inv(V)
    Bt, Ct = Vi @ S.B, S.C @ V
    A0, B2, C2 = T[ns:, ns:], Bt[ns:], Ct[:, ns:]
    n0 = n - ns
    rows = []
    for E in _basis(n0):
        lyap = A0.T @ E @ A0 - E if S.discrete else A0.T @ E + E @ A0
        port = A0.T @ E @ B2 if S.discrete else E @ B2
        rows.append(np.concatenate([lyap.ravel(), port.ravel()]))
    Eq = np.array(rows).T
    f = np.concatenate([np.zeros(n0 * n0), C2.T.ravel()])
    p0, *_ = np.linalg.lstsq(Eq, f, rcond=None)
    if np.linalg.norm(Eq @ p0 - f) > 1e-9 * max(1.0, float(np.linalg.norm(f))):
        return None
    P0 = smat(p0, n0)
    _, sv, Vh = np.linalg.svd(Eq)
    null = Vh[int(np.sum(sv > 1e-10 * max(float(sv[0]), 1.0))):]
    if null.shape[0] and _lam_min(P0) < 0:
        Ns = [smat(v, n0) for v in null]
        q = np.zeros(len(Ns) + 1)
        q[-1] = -1.0
        g = np.zeros(len(Ns) + 1)
        g[-1] = 1.0
        st, x, _, _ = _sdp(q, [(g, 1.0)], [(-P0, [*(-N for N in Ns), np.eye(n0)])], SOLVER_TOL)
        if solved(st):
            P0 = P0 + sum(xi * N for xi, N in zip(x[:-1], Ns, strict=True))
    P0 = 0.5 * (P0 + P0.T)
    if _lam_min(P0) < -NONSTRICT_RTOL * max(_norm(P0), 1.0):
        return None
    Pt = np.zeros((n, n))
    Pt[ns:, ns:] = P0
    status, it = "Solved", 0
    if ns:
        D1 = S.D - 0.5 * (B2.T @ P0 @ B2) if S.discrete else S.D
        S1 = LTIArrays(T[:ns, :ns], Bt[:ns], Ct[:, :ns], D1, S.dt)
        c1 = storage_certificate(S1, scale_system(S1), split=False)
        if not c1.ok:
            return None
        Pt[:ns, :ns] = c1.P
        status, it = c1.status, c1.iterations
    P = Vi.T @ Pt @ Vi
    return _recheck(S, Z, Z.scale(0.5 * (P + P.T)), f"{status} (lossless split)", float("nan"),
                    it, time.perf_counter() - t0)


def storage_certificate(S: LTIArrays, Z: ScaledLTI, split: bool = True) -> KYPCertificate:
    """A passivity storage by the ladder of formulations of the module docstring.

    Parameters
    ----------
    S, Z
        The system and its scaled form.
    split
        Try :func:`lossless_split` last when A has eigenvalues on the boundary.

    Returns
    -------
    KYPCertificate
        The first that re-checks (``ok``), else the whole LMI's first attempt.
    """
    red = _reduced(S, Z)
    if red is not None and red.ok:
        return red
    first = solve_kyp(S, Z, "margin")
    if first.ok:
        return first
    for w, tol in ((0.0, 1e-8), (1e-9, 1e-8), (0.0, SOLVER_TOL)):
        c = solve_kyp(S, Z, "margin", weight=w, tol=tol)
        if c.ok:
            return c
    if split and S.n and np.any(np.abs(S.distance(np.linalg.eigvals(S.A))) <= S.boundary_tol()):
        c = lossless_split(S, Z)
        if c is not None and c.ok:
            return c
    return first
