"""The exact reference: the weighted-potential QP solved by Clarabel."""

from __future__ import annotations

import time

import clarabel
import numpy as np
from scipy import sparse

from ..game.potential import UpdateData, WeightedGame
from .status import NashResult, Status

__all__ = ["ClarabelSolver", "solve_box_qp_clarabel"]


def _settings(tol: float) -> clarabel.DefaultSettings:
    s = clarabel.DefaultSettings()
    s.verbose = False
    s.tol_gap_abs = tol
    s.tol_gap_rel = tol
    s.tol_feas = tol
    s.tol_ktratio = 1e-10
    s.max_threads = 1
    return s


def solve_box_qp_clarabel(M: np.ndarray, b: np.ndarray, theta_max: float | None,
                          tol: float = 1e-12) -> tuple[np.ndarray, str, float]:
    """min 1/2 x'Mx - b'x, |x| <= theta_max (box as a nonnegative cone).

    Returns
    -------
    x, status name, Clarabel's solve time (s)
    """
    n = M.shape[0]
    P = sparse.triu(sparse.csc_matrix(M), format="csc")
    if theta_max is None:
        A = sparse.csc_matrix((0, n))
        h = np.zeros(0)
        cones = []
    else:
        A = sparse.vstack([sparse.eye(n), -sparse.eye(n)], format="csc")
        h = np.full(2 * n, float(theta_max))
        cones = [clarabel.NonnegativeConeT(2 * n)]
    solver = clarabel.DefaultSolver(P, -np.asarray(b, float), A, h, cones, _settings(tol))
    sol = solver.solve()
    return np.asarray(sol.x), str(sol.status), float(sol.solve_time)


class ClarabelSolver:
    """Fresh Clarabel solve of the potential QP at every update."""

    name = "clarabel"

    def __init__(self, tol: float = 1e-12) -> None:
        self.tol = tol

    def reset(self) -> None:
        pass

    def solve(self, wg: WeightedGame, d: UpdateData) -> NashResult:
        t0 = time.perf_counter()
        x, status, inner = solve_box_qp_clarabel(wg.M, wg.rhs(d), wg.game.theta_max, self.tol)
        el = time.perf_counter() - t0
        ok = status in ("Solved", "AlmostSolved") and np.all(np.isfinite(x))
        return NashResult(x, Status.SOLVED if ok else Status.QP_FAILED, 1, el,
                          info={"clarabel_status": status, "clarabel_solve_time": inner})
