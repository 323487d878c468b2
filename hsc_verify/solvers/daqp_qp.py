"""A third exact solver: the weighted-potential QP by DAQP's dual active-set method.

DAQP (PyPI ``daqp``) solves the same QP as :class:`~.exact.ExactSolver` by a
different method (the dual of the QP as a least-distance problem, primal
active set there against dual active set here) and ends on an exact working
set too, so the two agree to rounding (the cross-check shows ~1e-14 rad on the
reference runs; Clarabel's interior point stops near 1e-8). One DAQP
workspace is kept per weighted game: the Hessian is factorised once and every
update starts from the working set the previous update ended with.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..game.potential import WeightedGame
from ..numerics.daqp_ import NONFINITE_DATA, NONFINITE_SOLUTION, PRIMAL_TOL, BoxQPDAQP, solved
from .base import AbstractQPSolver
from .status import NashResult, SolverStats, Status

__all__ = ["DAQPSolver", "DAQPStats"]

#: DAQP's exit flag of the iteration limit.
_ITERLIMIT = -4
#: Workspaces kept at most (one per weighted game met since the last reset).
_MAX_MODELS = 64


@dataclass(frozen=True)
class DAQPStats(SolverStats):
    """One DAQP solve.

    Attributes
    ----------
    daqp_status
        The outcome (:func:`hsc_verify.numerics.daqp_.status_of` DAQP's exit
        flag, or the refusal of non-finite data).
    exitflag
        DAQP's exit flag (1 optimal), or None when DAQP was not called.
    daqp_solve_time
        DAQP's own solve time, s.
    """

    daqp_status: str
    exitflag: int | None
    daqp_solve_time: float


class DAQPSolver(AbstractQPSolver):
    """DAQP solve of the potential QP, warm-started from the last update's working set.

    Parameters
    ----------
    primal_tol
        DAQP's primal feasibility tolerance, relative to max(1, theta_max).
    """

    name = "daqp"
    exact = True
    warm_start = True

    def __init__(self, primal_tol: float = PRIMAL_TOL) -> None:
        self.primal_tol = primal_tol
        self._models: dict[int, tuple[WeightedGame, BoxQPDAQP]] = {}

    def reset(self) -> None:
        """Forget every workspace (the next update factorises and starts cold)."""
        self._models.clear()

    def _workspace(self, wg: WeightedGame) -> BoxQPDAQP:
        hit = self._models.get(id(wg))
        if hit is not None and hit[0] is wg:
            return hit[1]
        if len(self._models) >= _MAX_MODELS:
            self._models.clear()
        qp = BoxQPDAQP(wg.M, wg.game.theta_max, self.primal_tol)
        self._models[id(wg)] = (wg, qp)
        return qp

    def solve_rhs(self, wg: WeightedGame, b: np.ndarray) -> NashResult:
        """Solve the potential QP for right-hand side b (DAQP, warm working set)."""
        t0 = time.perf_counter()
        r = self._workspace(wg).solve(b)
        el = time.perf_counter() - t0
        if solved(r.status):
            st = Status.SOLVED
        elif r.status in (NONFINITE_DATA, NONFINITE_SOLUTION):
            st = Status.NONFINITE
        elif r.exitflag == _ITERLIMIT:
            st = Status.MAX_ITER
        else:
            st = Status.QP_FAILED
        return NashResult(r.x, st, r.iterations, el,
                          stats=DAQPStats(r.status, r.exitflag, r.solve_time))
