"""Result type and status enum shared by the equilibrium solvers."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

import numpy as np

__all__ = ["NashResult", "SolverError", "Status"]


class Status(Enum):
    """Outcome of one equilibrium solve; the value is the message."""

    SOLVED = "solved"
    MAX_ITER = "iteration limit reached before the tolerance"
    NONFINITE = "a non-finite value (NaN or inf) appeared"
    QP_FAILED = "the QP solver did not report a solution"
    RESIDUAL_GROWTH = "the stationarity residual grew past its bound"
    FALLBACK = "solved by the exact fallback after a guard failure"


class SolverError(RuntimeError):
    """A solver failed at a given update; the message names the update and cause."""

    def __init__(self, solver: str, update: int | None, status: Status, detail: str = "") -> None:
        self.solver = solver
        self.update = update
        self.status = status
        self.detail = detail
        where = f" at update {update}" if update is not None else ""
        extra = f" ({detail})" if detail else ""
        super().__init__(f"{solver} failed{where}: {status.value}{extra}")

    def __reduce__(self) -> tuple:
        """Picklable (it crosses process boundaries in parallel sweeps)."""
        return (SolverError, (self.solver, self.update, self.status, self.detail))


@dataclass
class NashResult:
    """A candidate equilibrium U = [U_H; U_A] (rad) with its solve record.

    ``residual_norm`` is the solver's own stationarity measure (|F| for
    C/GMRES, the step for IBR); the independent certificate is computed by
    :meth:`hsc_verify.game.potential.WeightedGame.certificate`.
    """

    U: np.ndarray
    status: Status
    iterations: int = 0
    solve_time: float = 0.0
    residual_norm: float = float("nan")
    info: dict = field(default_factory=dict)
