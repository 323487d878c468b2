"""A solver that keeps the record of every update of the solver it wraps.

The closed loop keeps only each update's moves, residual and time; studies
that need the solver's statuses and statistics run it wrapped in a
:class:`RecordingSolver`. The wrapper answers with the wrapped solver's
results unchanged and declares what the wrapped solver declares (its name in
errors, its prediction model for the closed loop's check, ``exact``,
``warm_start``, ``bounds``, ``accept``), in the manner of diffrax's wrapped
solvers that forward their markers.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from .base import DECLARATIONS, AbstractNashSolver

if TYPE_CHECKING:
    import numpy as np

    from .status import NashResult, SolverStats, Status

__all__ = ["RecordingSolver"]


class RecordingSolver(AbstractNashSolver):
    """Keeps each update's statistics (``records``) and status (``statuses``) of
    ``inner``, the solver that does the work, since the last reset."""

    def __init__(self, inner: AbstractNashSolver) -> None:
        self.inner = inner
        for attr in DECLARATIONS:
            setattr(self, attr, getattr(inner, attr))
        self.records: list[SolverStats | None] = []
        self.statuses: list[Status] = []

    def _record(self, res: NashResult) -> NashResult:
        self.records.append(res.stats)
        self.statuses.append(res.status)
        return res

    def solve(self, wg: Any, d: Any, **options: Any) -> NashResult:
        """``inner.solve(wg, d, **options)``, recorded."""
        return self._record(self.inner.solve(wg, d, **options))

    def solve_rhs(self, wg: Any, b: np.ndarray) -> NashResult:
        """``inner.solve_rhs(wg, b)`` (a QP solver's), recorded."""
        return self._record(self.inner.solve_rhs(wg, b))  # type: ignore[attr-defined]

    def reset(self) -> None:
        """Reset ``inner`` and forget the records."""
        self.inner.reset()
        self.records, self.statuses = [], []
