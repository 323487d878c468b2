"""A passivity storage for any square LTI system: a ladder of KYP formulations.

:func:`storage_certificate` finds a storage P ⪰ 0 with L(P) ⪯ 0
(:func:`~.kyp.kyp_lmi`) by a ladder of formulations, each re-checked
(:class:`~.kyp.KYPCertificate`): for a continuous system with D + D'
singular, the *reduced* LMI on the affine set (PB − C')U₀ = 0 (U₀ spanning
the null space of D + D'; the LMI's rows in those directions are then
identically zero and what is left is strictly feasible for a strictly
positive real G); then the whole LMI (:attr:`~.kyp.Problem.MARGIN`), with
and without a small weight on tr P; and, with poles on the boundary, the
lossless split (:func:`lossless_split`), which solves the boundary block's
equalities exactly and the LMI only for the stable block.
"""

from __future__ import annotations

import time

import numpy as np

from ..numerics.clarabel_ import smat, solved
from .kyp import (
    NONSTRICT_RTOL,
    SOLVER_TOL,
    TRACE_WEIGHT,
    KYPCertificate,
    Problem,
    ScaledLTI,
    kyp_terms,
    recheck,
    scale_system,
    solve_kyp,
    solve_sdp_timed,
    svec_basis,
)
from .lti import LTIArrays

__all__ = ["lossless_split", "storage_certificate"]


def _norm(M: np.ndarray) -> float:
    return float(np.linalg.norm(M, 2)) if M.size else 0.0


def _lam_min(M: np.ndarray) -> float:
    return float(np.min(np.linalg.eigvalsh(M))) if M.size else np.inf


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
    basis = svec_basis(n)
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
    L0, Ls, _, _ = kyp_terms(Z)
    Lp = W.T @ (L0 + sum(pk * Lk for pk, Lk in zip(p0, Ls, strict=True))) @ W
    La = [W.T @ sum(c * Lk for c, Lk in zip(col, Ls, strict=True)) @ W for col in Nb.T]
    K = len(La)
    P0, Pa = smat(p0, n), [smat(col, n) for col in Nb.T]
    nr = Lp.shape[0]
    q = np.zeros(K + 1)
    q[-1] = 1.0
    q[:K] = [TRACE_WEIGHT * float(np.trace(E)) for E in Pa]
    psd = [(Lp, [*La, -np.eye(nr)]), (-P0, [*(-E for E in Pa), np.zeros((n, n))])]
    status, x, it, el = solve_sdp_timed(q, [], psd, SOLVER_TOL)
    P_s = P0 + sum(a * E for a, E in zip(x[:K], Pa, strict=True)) if K else P0
    return recheck(S, Z, np.asarray(P_s, float), f"{status} (reduced)", float(x[-1]), it, el)


def lossless_split(S: LTIArrays, Z: ScaledLTI) -> KYPCertificate | None:
    """A storage built block by block when the whole LMI is too degenerate for Clarabel.

    The ordered real Schur form, block-diagonalised
    (:meth:`~.lti.LTIArrays.stable_split`, as in
    :func:`~.lti_stability.check_stability`), splits the realization into a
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
    n = S.n
    tol = S.boundary_tol()
    t0 = time.perf_counter()
    T, V, ns = S.stable_split()
    if ns == n or np.any(S.distance(np.linalg.eigvals(T[ns:, ns:])) > tol):
        return None
    Vi = np.linalg.inv(V)
    Bt, Ct = Vi @ S.B, S.C @ V
    A0, B2, C2 = T[ns:, ns:], Bt[ns:], Ct[:, ns:]
    n0 = n - ns
    rows = []
    for E in svec_basis(n0):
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
        psd = [(-P0, [*(-N for N in Ns), np.eye(n0)])]
        st, x, _, _ = solve_sdp_timed(q, [(g, 1.0)], psd, SOLVER_TOL)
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
    return recheck(S, Z, Z.scale(0.5 * (P + P.T)), f"{status} (lossless split)", float("nan"),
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
    first = solve_kyp(S, Z, Problem.MARGIN)
    if first.ok:
        return first
    for w, tol in ((0.0, 1e-8), (1e-9, 1e-8), (0.0, SOLVER_TOL)):
        c = solve_kyp(S, Z, Problem.MARGIN, weight=w, tol=tol)
        if c.ok:
            return c
    if split and S.n and np.any(np.abs(S.distance(np.linalg.eigvals(S.A))) <= S.boundary_tol()):
        c = lossless_split(S, Z)
        if c is not None and c.ok:
            return c
    return first
