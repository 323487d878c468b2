"""The exact reference: the weighted-potential QP solved by Clarabel."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..game.potential import WeightedGame
from ..numerics.clarabel_ import solve_box_qp, solved
from .base import AbstractQPSolver
from .status import NashResult, SolverStats, Status

__all__ = ["ClarabelSolver", "ClarabelStats", "solve_box_qp_clarabel"]

#: The one-shot Clarabel box QP (kept under its old name for the cross-check).
solve_box_qp_clarabel = solve_box_qp


@dataclass(frozen=True)
class ClarabelStats(SolverStats):
    """One Clarabel solve.

    Attributes
    ----------
    clarabel_status
        Clarabel's status string.
    clarabel_solve_time
        Clarabel's own solve time, s.
    """

    clarabel_status: str
    clarabel_solve_time: float


class ClarabelSolver(AbstractQPSolver):
    """Fresh Clarabel solve of the potential QP at every update.

    Parameters
    ----------
    tol
        Clarabel's gap and feasibility tolerances.
    """

    name = "clarabel"
    exact = True
    warm_start = False

    def __init__(self, tol: float = 1e-12) -> None:
        self.tol = tol

    def solve_rhs(self, wg: WeightedGame, b: np.ndarray) -> NashResult:
        """One fresh interior-point solve of the potential QP for right-hand side b."""
        t0 = time.perf_counter()
        x, status, inner = solve_box_qp(wg.M, b, wg.game.theta_max, self.tol)
        el = time.perf_counter() - t0
        ok = solved(status) and bool(np.all(np.isfinite(x)))
        return NashResult(x, Status.SOLVED if ok else Status.QP_FAILED, 1, el,
                          stats=ClarabelStats(str(status), inner))
