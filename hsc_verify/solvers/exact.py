"""Fast exact equilibrium: the potential QP by a warm-started active-set method.

Equal to the Clarabel reference to solver precision (tests check 1e-8
relative); each weight set's reduced factorisations are cached on its
:class:`~hsc_verify.numerics.boxqp.BoxQP`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..game.potential import UpdateData, WeightedGame
from ..numerics.boxqp import QPStatus
from .base import AbstractQPSolver
from .status import NashResult, SolverStats, Status

__all__ = ["ExactSolver", "ExactStats", "StackedSolver"]


@dataclass(frozen=True)
class ExactStats(SolverStats):
    """One active-set solve.

    Attributes
    ----------
    qp_status
        The box QP's outcome (:class:`~hsc_verify.numerics.boxqp.QPStatus` value).
    warm_hit
        True when the previous update's working set was verified optimal as it
        stood (no active-set iteration).
    """

    qp_status: str
    warm_hit: bool = False


_WARM_HIT = ExactStats(QPStatus.SOLVED.value, True)
_SOLVED = ExactStats(QPStatus.SOLVED.value, False)


class ExactSolver(AbstractQPSolver):
    """Active-set solve of the potential QP, warm-started from the last update's working set."""

    name = "exact"
    exact = True
    warm_start = True

    def __init__(self) -> None:
        self._working: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the working set (the next update solves from scratch)."""
        self._working = None

    def solve(self, wg: WeightedGame, d: UpdateData) -> NashResult:
        """One update for the update data d; ``solve_time`` is the QP solve's only."""
        return self.solve_rhs(wg, wg.rhs(d))

    def solve_rhs(self, wg: WeightedGame, b: np.ndarray) -> NashResult:
        """Solve the potential QP for right-hand side b (warm working set)."""
        t0 = time.perf_counter()
        qp = wg.qp
        if self._working is not None and qp.theta_max is not None:
            x = qp.try_working_set(b, self._working)
            if x is not None:
                # |x| <= theta_max (1 + 1e-12) is verified; bound components are exact
                return NashResult(x, Status.SOLVED, 1, time.perf_counter() - t0,
                                  stats=_WARM_HIT)
        r = qp.solve(b, working=self._working)
        el = time.perf_counter() - t0
        if r.status is not QPStatus.SOLVED:
            st = Status.NONFINITE if r.status is QPStatus.NONFINITE else Status.MAX_ITER
            return NashResult(r.x, st, r.iterations, el, stats=ExactStats(r.status.value))
        self._working = r.working
        return NashResult(r.x, Status.SOLVED, r.iterations, el, stats=_SOLVED)


class StackedSolver(AbstractQPSolver):
    """The unbounded game: one linear solve of the stacked stationarity system."""

    name = "stacked"
    exact = True
    warm_start = False
    bounds = False

    def solve_rhs(self, wg: WeightedGame, b: np.ndarray) -> NashResult:
        """Solve M U = b (refused when the game is bounded)."""
        if wg.game.theta_max is not None:
            raise ValueError("mpc.theta_max is set: the stacked solve is the unbounded game only")
        t0 = time.perf_counter()
        x = np.linalg.solve(wg.M, b)
        st = Status.SOLVED if np.all(np.isfinite(x)) else Status.NONFINITE
        return NashResult(x, st, 1, time.perf_counter() - t0)
