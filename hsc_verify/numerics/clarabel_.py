"""The one Clarabel backend: box QPs (with an updatable linear term) and SDPs.

Every use of Clarabel in hsc_verify goes through this module (the trailing
underscore keeps the package name free), in the manner of qpsolvers'
``solvers/clarabel_.py``: build the problem, solve, and read the outcome from
Clarabel's status once, in :func:`solved`.

Conventions
-----------
Box QP: min 1/2 x'Hx - b'x subject to |x_i| <= theta_max (the box as a
nonnegative cone on [I; -I] x <= theta_max), or unconstrained when
theta_max is None.

SDP: min q'x subject to g'x <= h for each (g, h) and F0 + sum_i x_i F_i <= 0
(negative semidefinite) for each (F0, [F_i]); the PSD cone is Clarabel's
``PSDTriangleConeT`` with the vectorisation :func:`svec`.
"""

from __future__ import annotations

import math
from typing import Any

import clarabel
import numpy as np
from scipy import sparse

__all__ = [
    "SOLVED_STATUSES",
    "BoxQPClarabel",
    "settings",
    "smat",
    "solve_box_qp",
    "solve_sdp",
    "solved",
    "svec",
]

#: Clarabel statuses that count as a solution (``AlmostSolved``: reduced accuracy).
SOLVED_STATUSES: tuple[str, ...] = ("Solved", "AlmostSolved")


def solved(status: str) -> bool:
    """True when Clarabel's status string reports a solution."""
    return str(status) in SOLVED_STATUSES


def settings(tol: float, ktratio: float | None = 1e-10, max_iter: int | None = None,
             threads: int | None = 1) -> clarabel.DefaultSettings:
    """Quiet Clarabel settings with gap and feasibility tolerance ``tol``."""
    s = clarabel.DefaultSettings()
    s.verbose = False
    s.tol_gap_abs = tol
    s.tol_gap_rel = tol
    s.tol_feas = tol
    if ktratio is not None:
        s.tol_ktratio = ktratio
    if max_iter is not None:
        s.max_iter = max_iter
    if threads is not None:
        s.max_threads = threads
    return s


def _box(n: int, theta_max: float | None) -> tuple[sparse.csc_matrix, np.ndarray, list]:
    if theta_max is None:
        return sparse.csc_matrix((0, n)), np.zeros(0), []
    A = sparse.vstack([sparse.eye(n), -sparse.eye(n)], format="csc")
    return A, np.full(2 * n, float(theta_max)), [clarabel.NonnegativeConeT(2 * n)]


def solve_box_qp(H: np.ndarray, b: np.ndarray, theta_max: float | None,
                 tol: float = 1e-12) -> tuple[np.ndarray, str, float]:
    """One fresh solve of min 1/2 x'Hx - b'x, |x| <= theta_max.

    Returns
    -------
    x, Clarabel's status string, Clarabel's own solve time (s)
    """
    n = H.shape[0]
    P = sparse.triu(sparse.csc_matrix(H), format="csc")
    A, h, cones = _box(n, theta_max)
    solver = clarabel.DefaultSolver(P, -np.asarray(b, float), A, h, cones, settings(tol))
    sol = solver.solve()
    return np.asarray(sol.x), str(sol.status), float(sol.solve_time)


class BoxQPClarabel:
    """A box QP with fixed Hessian whose linear term is updated between solves."""

    def __init__(self, H: np.ndarray, theta_max: float | None, tol: float) -> None:
        n = H.shape[0]
        self._P = sparse.triu(sparse.csc_matrix(H), format="csc")
        self._A, self._h, self._cones = _box(n, theta_max)
        self._tol = tol
        self.solver = clarabel.DefaultSolver(self._P, np.zeros(n), self._A, self._h,
                                             self._cones, self._settings())
        self.updatable = bool(self.solver.is_data_update_allowed())

    def _settings(self) -> clarabel.DefaultSettings:
        return settings(self._tol, ktratio=max(1e-10, self._tol))

    def solve(self, rhs: np.ndarray) -> tuple[np.ndarray, str]:
        """argmin 1/2 u'Hu - rhs'u over the box; returns (u, Clarabel's status string)."""
        q = -np.asarray(rhs, dtype=float)
        if self.updatable:
            self.solver.update(q=q)
        else:  # pragma: no cover - clarabel builds without data updates
            self.solver = clarabel.DefaultSolver(self._P, q, self._A, self._h, self._cones,
                                                 self._settings())
        sol = self.solver.solve()
        return np.asarray(sol.x, dtype=float), str(sol.status)


# ------------------------------------------------------------------ SDP
def svec(S: np.ndarray) -> np.ndarray:
    """Clarabel's vectorisation of a symmetric matrix (``PSDTriangleConeT``).

    The upper triangle, column by column — (0,0), (0,1), (1,1), (0,2), (1,2),
    (2,2), … — with the off-diagonal entries scaled by √2, so that
    svec(X)·svec(Y) = trace(XY).
    """
    S = np.asarray(S, dtype=float)
    n = S.shape[0]
    rows, cols = np.triu_indices(n)
    order = np.lexsort((rows, cols))  # column-major
    rows, cols = rows[order], cols[order]
    scale = np.where(rows == cols, 1.0, math.sqrt(2.0))
    return S[rows, cols] * scale


def smat(v: np.ndarray, n: int) -> np.ndarray:
    """Inverse of :func:`svec`: the symmetric n × n matrix of a vector of length n(n+1)/2."""
    v = np.asarray(v, dtype=float)
    if v.size != n * (n + 1) // 2:
        raise ValueError(f"vector of length {v.size} is not svec of a {n} x {n} matrix")
    rows, cols = np.triu_indices(n)
    order = np.lexsort((rows, cols))
    rows, cols = rows[order], cols[order]
    S = np.zeros((n, n))
    vals = np.where(rows == cols, v, v / math.sqrt(2.0))
    S[rows, cols] = vals
    S[cols, rows] = vals
    return S


def solve_sdp(q: np.ndarray, lin: list[tuple[np.ndarray, float]],
              psd: list[tuple[np.ndarray, list[np.ndarray]]], tol: float = 1e-10,
              max_iter: int = 300) -> tuple[str, np.ndarray, Any]:
    """min q'x s.t. g'x ≤ h for (g, h) in lin, F0 + Σ x_i F_i ⪯ 0 for (F0, [F_i]) in psd.

    Returns
    -------
    Clarabel's status string, x, and Clarabel's solution object (iterations, times).
    """
    rows_A: list[np.ndarray] = []
    b: list[np.ndarray] = []
    cones: list[Any] = []
    if lin:
        rows_A.append(np.array([g for g, _ in lin]))
        b.append(np.array([h for _, h in lin]))
        cones.append(clarabel.NonnegativeConeT(len(lin)))
    for F0, Fs in psd:
        # s = svec(-F0 - sum x_i F_i) = b - A x  in the PSD cone
        rows_A.append(np.column_stack([svec(F) for F in Fs]))
        b.append(svec(-F0))
        cones.append(clarabel.PSDTriangleConeT(F0.shape[0]))
    Amat = sparse.csc_matrix(np.vstack(rows_A))
    nv = q.size
    solver = clarabel.DefaultSolver(sparse.csc_matrix((nv, nv)), q, Amat, np.concatenate(b),
                                    cones, settings(tol, ktratio=None, max_iter=max_iter,
                                                    threads=None))
    sol = solver.solve()
    return str(sol.status), np.array(sol.x), sol
