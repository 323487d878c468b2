"""Fast exact equilibrium: the potential QP by a warm-started active-set method.

Equal to the Clarabel reference to solver precision (tests check 1e-8
relative); each weight set's reduced factorisations are cached on its
:class:`~hsc_verify.numerics.boxqp.BoxQP`.
"""

from __future__ import annotations

import time

import numpy as np

from ..game.potential import UpdateData, WeightedGame
from ..numerics.boxqp import QPStatus
from .status import NashResult, Status

__all__ = ["ExactSolver", "StackedSolver"]


class ExactSolver:
    """Active-set solve of the potential QP, warm-started from the last update."""

    name = "exact"

    def __init__(self) -> None:
        self._working: np.ndarray | None = None

    def reset(self) -> None:
        self._working = None

    def solve(self, wg: WeightedGame, d: UpdateData) -> NashResult:
        return self.solve_rhs(wg, wg.rhs(d))

    def solve_rhs(self, wg: WeightedGame, b: np.ndarray) -> NashResult:
        """Solve the potential QP for right-hand side b (warm working set)."""
        t0 = time.perf_counter()
        qp = wg.qp
        if self._working is not None and qp.theta_max is not None:
            x = qp.try_working_set(b, self._working)
            if x is not None:
                # |x| <= theta_max (1 + 1e-12) is verified; bound components are exact
                return NashResult(x, Status.SOLVED, 1, time.perf_counter() - t0)
        r = qp.solve(b, working=self._working)
        el = time.perf_counter() - t0
        if r.status is not QPStatus.SOLVED:
            st = Status.NONFINITE if r.status is QPStatus.NONFINITE else Status.MAX_ITER
            return NashResult(r.x, st, r.iterations, el, info={"qp_status": r.status.value})
        self._working = r.working
        return NashResult(r.x, Status.SOLVED, r.iterations, el)


class StackedSolver:
    """The unbounded game: one linear solve of the stacked stationarity system."""

    name = "stacked"

    def reset(self) -> None:
        pass

    def solve(self, wg: WeightedGame, d: UpdateData) -> NashResult:
        if wg.game.theta_max is not None:
            raise ValueError("mpc.theta_max is set: the stacked solve is the unbounded game only")
        t0 = time.perf_counter()
        x = np.linalg.solve(wg.M, wg.rhs(d))
        st = Status.SOLVED if np.all(np.isfinite(x)) else Status.NONFINITE
        return NashResult(x, st, 1, time.perf_counter() - t0)
