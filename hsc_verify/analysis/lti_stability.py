"""Stability of a general python-control system, every verdict with its certificate.

:func:`check_stability` takes a :class:`control.StateSpace` or a
:class:`control.TransferFunction`, continuous or discrete time, and decides
the internal stability of its realization (the eigenvalues of A) against the
stability boundary: the imaginary axis (continuous, rad/s) or the unit
circle (discrete). The verdicts (:class:`~.verdicts.StabilityVerdict`) and
what backs each:

``stable``
    A Lyapunov solution P of A'P + PA = −I (discrete: A'PA − P = −I),
    re-checked with numpy *beyond rounding*: λ_min(P) and −λ_max(A'P + PA)
    exceed the rounding scale of forming them (:class:`LyapunovSolution`).
``marginally stable``
    Every eigenvalue on the boundary is semisimple (its geometric
    multiplicity, counted from the singular values of A − μI, equals its
    algebraic one: Jordan blocks of size 1), the others are stable with a
    strict certificate for that part (the block of an ordered real Schur
    form), and the whole A has P ≻ 0 with A'P + PA ⪯ 0 to a stated
    tolerance (:class:`MarginalCertificate`), built from the block
    diagonalisation (the lossless block gets Re(W⁻ᴴW⁻¹) from its eigenvectors W).
``unstable``
    An unstable mode (:class:`Mode`): an eigenvalue beyond the boundary with
    its eigenvector, or a boundary eigenvalue with a Jordan chain v, w
    ((A − μI)w = v, so x(t) = e^{μt}(w + tv) grows).
``inconclusive``
    None of the above re-checked (e.g. a stable A whose Lyapunov solution is
    below rounding).

An eigenvalue within :data:`~.lti.BOUNDARY_RTOL` · |A|₂ of the axis
(discrete: · max(1, |A|₂) of the circle) counts as on it; eigenvalues within
:data:`CLUSTER_RTOL` of each other form one (possibly split Jordan) cluster.
The system is read by :func:`~.lti.lti_arrays`; :func:`lyapunov_solution`
is the shared Lyapunov/Stein solve and re-check, also behind
:func:`hsc_verify.analysis.stability.lyapunov_certificate`.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.linalg import solve_continuous_lyapunov, solve_discrete_lyapunov

from .lti import LTIArrays, Timings, lti_arrays
from .verdicts import StabilityVerdict

__all__ = [
    "CLUSTER_RTOL",
    "MARGINAL_RTOL",
    "RANK_RTOL",
    "BoundaryPole",
    "LyapunovSolution",
    "MarginalCertificate",
    "Mode",
    "StabilityCheck",
    "boundary_clusters",
    "check_stability",
    "lyapunov_solution",
]

#: Boundary eigenvalues closer than this (relative to max(1, |A|₂)) are one cluster
#: (a split Jordan block of size ≤ 3 spreads over eps^(1/3) ≈ 6e-6 at most ~1e-6·|A|).
CLUSTER_RTOL = 1e-6
#: Singular values of A − μI at most this (relative to max(1, |A|₂)) count as zero
#: when the geometric multiplicity of a boundary eigenvalue μ is counted.
RANK_RTOL = 1e-7
#: The marginal certificate's non-strict inequality: λ_max(A'P + PA) ≤ this ·
#: (rounding scale |A|₂|P|₂; discrete |A|₂²|P|₂ + |P|₂) — zero exactly on the boundary block.
MARGINAL_RTOL = 1e-9


# ------------------------------------------------------------ certificates
@dataclass(frozen=True)
class LyapunovSolution:
    """P of A'P + PA = −Q (discrete: A'PA − P = −Q), re-checked with numpy.

    Attributes
    ----------
    P, Q
        The solution (symmetrised) and the right-hand side.
    discrete
        Which equation.
    P_eigs
        Eigenvalues of P, ascending.
    decrease_max_eig
        λ_max of the decrease matrix A'P + PA (or A'PA − P), symmetrised.
    residual
        |decrease + Q|_F / |Q|_F.
    backward_error
        |decrease + Q|_F / (sum of the summed terms' Frobenius norms): a few eps when
        solved well.
    round_P
        10 n eps max|λ(P)|: eigenvalues of P within this are zero to rounding.
    round_decrease
        100 n eps × the size of the decrease's terms (2|A|₂|P|₂; discrete
        |A|₂²|P|₂ + |P|₂): its eigenvalues within this are zero to rounding.
    """

    P: np.ndarray
    Q: np.ndarray
    discrete: bool
    P_eigs: np.ndarray
    decrease_max_eig: float
    residual: float
    backward_error: float
    round_P: float
    round_decrease: float

    @property
    def strict(self) -> bool:
        """P ≻ 0 and decrease ≺ 0, both beyond their rounding scales."""
        return bool(self.P_eigs.size == 0 or (self.P_eigs[0] > self.round_P
                    and self.decrease_max_eig < -self.round_decrease))


def lyapunov_solution(A: np.ndarray, Q: np.ndarray | None = None, discrete: bool = False
                      ) -> LyapunovSolution | None:
    """Solve the Lyapunov (or Stein) equation and re-check it.

    Parameters
    ----------
    A
        n × n system matrix (rad/s, or per step when ``discrete``).
    Q
        Right-hand side (default: identity).
    discrete
        Solve A'PA − P + Q = 0 (``scipy.linalg.solve_discrete_lyapunov``) instead of
        A'P + PA + Q = 0 (``solve_continuous_lyapunov``).

    Returns
    -------
    LyapunovSolution or None
        None when the solver fails or returns non-finite entries.
    """
    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    Q = np.eye(n) if Q is None else np.asarray(Q, dtype=float)
    try:
        with warnings.catch_warnings():  # ill-conditioned solves are judged by the re-check
            warnings.simplefilter("ignore")
            if discrete:
                P = solve_discrete_lyapunov(A.T, Q)  # solves A' P A - P + Q = 0
            else:
                P = solve_continuous_lyapunov(A.T, -Q)  # solves A' P + P A + Q = 0
    except (np.linalg.LinAlgError, ValueError):
        return None
    P = 0.5 * (P + P.T)
    if not np.all(np.isfinite(P)):
        return None
    eps = np.finfo(float).eps
    nA, nP2 = float(np.linalg.norm(A, 2)), float(np.linalg.norm(P, 2))
    if discrete:
        R = A.T @ P @ A - P
        terms = float(np.linalg.norm(A.T @ P @ A))
        rdec = 100 * n * eps * (nA * nA * nP2 + nP2)
    else:
        R = A.T @ P + P @ A
        terms = 2.0 * float(np.linalg.norm(A.T @ P))
        rdec = 100 * n * eps * 2.0 * nA * nP2
    nQ = float(np.linalg.norm(Q))
    resid = float(np.linalg.norm(R + Q) / nQ)
    berr = float(np.linalg.norm(R + Q) / (terms + float(np.linalg.norm(P)) + nQ))
    dec = float(np.max(np.linalg.eigvalsh(0.5 * (R + R.T))))
    pe = np.linalg.eigvalsh(P)
    tolP = 10 * n * eps * float(np.max(np.abs(pe)))
    return LyapunovSolution(P, Q, discrete, pe, dec, resid, berr, tolP, rdec)


@dataclass(frozen=True)
class Mode:
    """An eigenvalue of A with its eigenvector (and Jordan chain, if defective).

    Attributes
    ----------
    eigenvalue
        λ (rad/s, or per step).
    vector
        Unit eigenvector v (complex n,).
    residual
        |Av − λv| / (|A|₂ |v|): the eigenpair's backward error.
    distance
        Re λ or |λ| − 1 (> 0: beyond the boundary).
    generalized
        For a defective boundary eigenvalue: w with (A − λI)w = v (growth
        e^{λt}(w + tv), or λᵏw + kλᵏ⁻¹v), else None.
    output_norm
        |Cv| / max(|C|₂, tiny): the mode is observable when this is clearly > 0.
    """

    eigenvalue: complex
    vector: np.ndarray
    residual: float
    distance: float
    generalized: np.ndarray | None = None
    output_norm: float = float("nan")


@dataclass(frozen=True)
class BoundaryPole:
    """A cluster of eigenvalues on the boundary.

    Attributes
    ----------
    value
        The cluster's mean projected onto the boundary (jω or e^{jθ}).
    multiplicity, geometric
        Algebraic multiplicity (cluster size) and geometric multiplicity (zero
        singular values of A − μI); semisimple when equal.
    eigenvalues
        The computed eigenvalues of the cluster.
    """

    value: complex
    multiplicity: int
    geometric: int
    eigenvalues: np.ndarray

    @property
    def semisimple(self) -> bool:
        """Jordan blocks of size 1 only."""
        return self.geometric >= self.multiplicity


@dataclass(frozen=True)
class MarginalCertificate:
    """P ≻ 0 with A'P + PA ⪯ 0 (discrete A'PA − P ⪯ 0) to :data:`MARGINAL_RTOL`.

    Attributes
    ----------
    P
        The certificate (original coordinates).
    lam_min_P, round_P
        λ_min(P) and its rounding scale (10 n eps |P|₂): P ≻ 0 needs the first above the second.
    decrease_max_eig, tol
        λ_max of the decrease matrix and the admitted tolerance (MARGINAL_RTOL × its
        terms' size).
    cond_V
        Condition number of the block-diagonalising transformation.
    """

    P: np.ndarray
    lam_min_P: float
    round_P: float
    decrease_max_eig: float
    tol: float
    cond_V: float

    @property
    def ok(self) -> bool:
        """Both inequalities re-checked."""
        return bool(self.lam_min_P > self.round_P and self.decrease_max_eig <= self.tol)


@dataclass(frozen=True)
class StabilityCheck:
    """The verdict on one system and everything that backs it.

    Attributes
    ----------
    verdict
        :class:`~.verdicts.StabilityVerdict`.
    reason
        One sentence: what proves the verdict.
    dt
        Sampling period, s (0: continuous).
    eigenvalues
        Eigenvalues of A, sorted by decreasing distance to the boundary.
    max_distance
        Spectral abscissa max Re λ (rad/s), or spectral radius − 1.
    certificate
        ``stable``: the Lyapunov solution of A; ``marginally stable``: that of the
        stable block T₁₁ of the ordered Schur form (None when there is none).
    marginal
        ``marginally stable``: the non-strict certificate of the whole A.
    boundary_poles
        The clusters on the boundary.
    unstable_mode
        ``unstable``: the mode that proves it.
    timings
        ``eig``, ``certificate`` and total wall time, s.
    """

    verdict: StabilityVerdict
    reason: str
    dt: float
    eigenvalues: np.ndarray
    max_distance: float
    certificate: LyapunovSolution | None
    marginal: MarginalCertificate | None
    boundary_poles: tuple[BoundaryPole, ...]
    unstable_mode: Mode | None
    timings: Timings


# ------------------------------------------------------------------ pieces
def _scale(S: LTIArrays) -> float:
    """max(1, |A|₂): the relative scale of the eigenvalue tolerances."""
    return max(1.0, float(np.linalg.norm(S.A, 2))) if S.n else 1.0


def _project(S: LTIArrays, lam: complex) -> complex:
    """The nearest boundary point to λ."""
    if S.discrete:
        return complex(lam / abs(lam)) if abs(lam) > 0 else 1.0 + 0j
    return complex(0.0, lam.imag)


def boundary_clusters(S: LTIArrays, lam: np.ndarray) -> list[tuple[BoundaryPole, np.ndarray]]:
    """The boundary eigenvalues of A grouped into clusters, with their multiplicities.

    Parameters
    ----------
    S
        The system.
    lam
        The eigenvalues of A.

    Returns
    -------
    list of (BoundaryPole, indices into ``lam``)
    """
    tol = S.boundary_tol()
    idx = np.flatnonzero(np.abs(S.distance(lam)) <= tol)
    rc = CLUSTER_RTOL * _scale(S)
    left = list(idx[np.lexsort((lam[idx].real, lam[idx].imag))])
    out = []
    while left:
        i = left.pop(0)
        members = [i]
        for k in list(left):
            if np.min(np.abs(lam[k] - lam[members])) <= rc:
                members.append(k)
                left.remove(k)
        mu = _project(S, complex(np.mean(lam[members])))
        sv = np.linalg.svd(S.A - mu * np.eye(S.n), compute_uv=False)
        g = int(np.sum(sv <= RANK_RTOL * _scale(S)))
        out.append((BoundaryPole(mu, len(members), g, lam[members]), np.array(members)))
    return out


def _mode(S: LTIArrays, lam: complex, v: np.ndarray) -> Mode:
    """The re-checked eigenpair (λ, v)."""
    v = v / np.linalg.norm(v)
    return _checked_mode(S, complex(lam), v, S.A @ v - lam * v)


def _checked_mode(S: LTIArrays, lam: complex, v: np.ndarray, r: np.ndarray,
                  w: np.ndarray | None = None) -> Mode:
    """The Mode of λ, v (unit) with the residual vector r, relative to |A|₂, and |Cv|/|C|₂."""
    nA = max(float(np.linalg.norm(S.A, 2)), np.finfo(float).tiny)
    nC = float(np.linalg.norm(S.C, 2))
    obs = float(np.linalg.norm(S.C @ v)) / nC if nC > 0 else 0.0
    return Mode(lam, v, float(np.linalg.norm(r)) / nA, float(S.distance(lam)), w, obs)


def _jordan_mode(S: LTIArrays, bp: BoundaryPole) -> Mode:
    """A Jordan chain v, w at a defective boundary eigenvalue μ: (A − μI)w = v, (A − μI)v ≈ 0."""
    n, mu, k = S.n, bp.value, bp.multiplicity
    N = S.A - mu * np.eye(n)
    _, _, Vh1 = np.linalg.svd(N)
    null1 = Vh1[n - bp.geometric:].conj().T  # (n, g)
    _, _, Vh2 = np.linalg.svd(N @ N)
    null2 = Vh2[n - k:].conj().T  # generalized eigenspace (n, k)
    M = null2 - null1 @ (null1.conj().T @ null2)
    _, _, Vh = np.linalg.svd(M)
    w = null2 @ Vh[0].conj()
    v = N @ w
    nv = float(np.linalg.norm(v))
    w, v = w / nv, v / nv
    return _checked_mode(S, complex(mu), v, N @ v, w)


def _marginal(S: LTIArrays) -> tuple[LyapunovSolution | None, MarginalCertificate | None]:
    """Certificates of a marginally stable A (see the module docstring).

    The real Schur form is ordered with the strictly stable eigenvalues first,
    T = [[T11, T12], [0, T22]], and block-diagonalised by V = U [[I, X], [0, I]]
    (:meth:`~.lti.LTIArrays.stable_split`). T11 gets a strict
    Lyapunov solution P11, the lossless T22 (semisimple, on the boundary)
    P22 = Re(W⁻ᴴW⁻¹) from its eigenvectors W (Λᴴ + Λ = 0, or ΛᴴΛ = I, so the
    decrease is 0 on that block), and P = V⁻ᵀ diag(P11, P22) V⁻¹ / scale.
    """
    n = S.n
    T, V, ns = S.stable_split()
    T11, T22 = T[:ns, :ns], T[ns:, ns:]
    sol = lyapunov_solution(T11, discrete=S.discrete) if ns else None
    if ns and (sol is None or not sol.strict):
        return sol, None
    blocks = np.zeros((n, n))
    if ns:
        blocks[:ns, :ns] = sol.P / float(np.linalg.norm(sol.P, 2))
    if ns < n:
        _, W = np.linalg.eig(T22)
        if not np.linalg.cond(W) < 1.0 / np.finfo(float).eps:  # (numerically) defective
            return sol, None
        Wi = np.linalg.inv(W)
        P22 = (Wi.conj().T @ Wi).real
        P22 = 0.5 * (P22 + P22.T)
        blocks[ns:, ns:] = P22 / float(np.linalg.norm(P22, 2))
    Vi = np.linalg.inv(V)
    P = Vi.T @ blocks @ Vi
    P = 0.5 * (P + P.T)
    P = P / float(np.linalg.norm(P, 2))
    A = S.A
    R = A.T @ P @ A - P if S.discrete else A.T @ P + P @ A
    nA = float(np.linalg.norm(A, 2))
    terms = nA * nA + 1.0 if S.discrete else 2.0 * nA
    eps = np.finfo(float).eps
    pe = np.linalg.eigvalsh(P)
    cert = MarginalCertificate(P, float(pe[0]), 10 * n * eps,
                               float(np.max(np.linalg.eigvalsh(0.5 * (R + R.T)))),
                               MARGINAL_RTOL * max(terms, eps), float(np.linalg.cond(V)))
    return sol, cert


# ------------------------------------------------------------------ check
def check_stability(sys: Any) -> StabilityCheck:
    """Decide the internal stability of a python-control system, with its certificate.

    Parameters
    ----------
    sys
        :class:`control.StateSpace` or :class:`control.TransferFunction`, continuous
        or discrete time, any numbers of inputs and outputs (stability is that of A);
        or an :class:`~.lti.LTIArrays`.

    Returns
    -------
    StabilityCheck
        ``stable`` / ``marginally stable`` / ``unstable`` / ``inconclusive`` with the
        certificate or the unstable mode (see the module docstring).

    Raises
    ------
    TypeError, ValueError
        For an object that is not such a system, or non-finite matrices (one line).

    Examples
    --------
    >>> import control as ct
    >>> from hsc_verify.analysis import check_stability
    >>> str(check_stability(ct.tf([1], [1, 0])).verdict)
    'marginally stable'
    """
    t0 = time.perf_counter()
    S = sys if isinstance(sys, LTIArrays) else lti_arrays(sys)
    n = S.n
    if n == 0:
        return StabilityCheck(StabilityVerdict.STABLE, "no states: a static gain",
                              S.dt, np.zeros(0, complex), -math.inf, None, None, (), None,
                              Timings(time.perf_counter() - t0))
    lam, V = np.linalg.eig(S.A)
    d = S.distance(lam)
    order = np.argsort(-d, kind="stable")
    lam, V, d = lam[order], V[:, order], d[order]
    t_eig = time.perf_counter() - t0
    tol = S.boundary_tol()
    kind = "max Re λ" if not S.discrete else "max |λ| − 1"

    def done(verdict: StabilityVerdict, reason: str, cert: LyapunovSolution | None = None,
             marg: MarginalCertificate | None = None, bps: tuple[BoundaryPole, ...] = (),
             mode: Mode | None = None) -> StabilityCheck:
        tot = time.perf_counter() - t0
        return StabilityCheck(verdict, reason, S.dt, lam, float(d[0]), cert, marg, bps, mode,
                              Timings(tot, (("eig", t_eig), ("certificate", tot - t_eig))))

    if d[0] > tol:
        mode = _mode(S, lam[0], V[:, 0])
        return done(StabilityVerdict.UNSTABLE,
                    f"unstable mode λ = {mode.eigenvalue:.6g} ({kind} = {d[0]:.3g} > "
                    f"{tol:.2g}), eigenvector residual {mode.residual:.2g}", mode=mode)
    if d[0] < 0:  # strictly inside (possibly within the tolerance): try the strict proof
        sol = lyapunov_solution(S.A, discrete=S.discrete)
        if sol is not None and sol.strict:
            return done(StabilityVerdict.STABLE,
                        f"Lyapunov P ≻ 0 (λ_min = {sol.P_eigs[0]:.3g}) with decrease "
                        f"λ_max = {sol.decrease_max_eig:.3g} < 0 beyond rounding "
                        f"({sol.round_decrease:.2g}); residual {sol.residual:.2g}", sol)
        if d[0] < -tol:
            return done(StabilityVerdict.INCONCLUSIVE,
                        f"{kind} = {d[0]:.3g} < 0 but the Lyapunov certificate does not "
                        "re-check beyond rounding", sol)
    clusters = boundary_clusters(S, lam)
    bps = tuple(bp for bp, _ in clusters)
    for bp in bps:
        if not bp.semisimple:
            mode = _jordan_mode(S, bp)
            return done(StabilityVerdict.UNSTABLE,
                        f"boundary eigenvalue {bp.value:.6g} of multiplicity "
                        f"{bp.multiplicity} has only {bp.geometric} eigenvector(s): a Jordan "
                        f"block (chain residual {mode.residual:.2g})", bps=bps, mode=mode)
    sol, marg = _marginal(S)
    poles = ", ".join(f"{bp.value:.6g}" + (f" (×{bp.multiplicity})" if bp.multiplicity > 1
                                           else "") for bp in bps)
    if marg is not None and marg.ok:
        return done(StabilityVerdict.MARGINALLY_STABLE,
                    f"semisimple boundary poles {poles}; the rest stable (strict Lyapunov "
                    f"certificate); P ≻ 0 (λ_min = {marg.lam_min_P:.3g}) with decrease "
                    f"λ_max = {marg.decrease_max_eig:.2g} ≤ {marg.tol:.2g}", sol, marg, bps)
    return done(StabilityVerdict.INCONCLUSIVE,
                f"semisimple boundary poles {poles} but the certificate does not re-check",
                sol, marg, bps)
