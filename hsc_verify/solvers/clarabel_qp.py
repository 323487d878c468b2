"""The exact reference: the weighted-potential QP solved by Clarabel."""

from __future__ import annotations

import time

import numpy as np

from ..game.potential import UpdateData, WeightedGame
from ..numerics.clarabel_ import solve_box_qp, solved
from .status import NashResult, Status

__all__ = ["ClarabelSolver", "solve_box_qp_clarabel"]

#: The one-shot Clarabel box QP (kept under its old name for the cross-check).
solve_box_qp_clarabel = solve_box_qp


class ClarabelSolver:
    """Fresh Clarabel solve of the potential QP at every update."""

    name = "clarabel"

    def __init__(self, tol: float = 1e-12) -> None:
        self.tol = tol

    def reset(self) -> None:
        pass

    def solve(self, wg: WeightedGame, d: UpdateData) -> NashResult:
        t0 = time.perf_counter()
        x, status, inner = solve_box_qp(wg.M, wg.rhs(d), wg.game.theta_max, self.tol)
        el = time.perf_counter() - t0
        ok = solved(status) and bool(np.all(np.isfinite(x)))
        return NashResult(x, Status.SOLVED if ok else Status.QP_FAILED, 1, el,
                          info={"clarabel_status": status, "clarabel_solve_time": inner})
