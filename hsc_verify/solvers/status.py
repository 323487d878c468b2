"""Result type, status enum and statistics base shared by the equilibrium solvers.

A :class:`NashResult` carries the candidate moves, a :class:`Status` whose
value is the message, and the solver's own record of the update as a frozen
:class:`SolverStats` subclass (one per solver, layout §4.5, in the manner of
lineax's ``Solution(value, result, stats)``); those of the nonlinear game's
solvers derive from :class:`NLSolverStats`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from enum import Enum
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from ..game.nl_game import NLCertificate

__all__ = ["ACCEPT_DEFAULT", "ACCEPT_ITERATION_LIMIT", "NLSolverStats", "NashResult",
           "SolverError", "SolverStats", "Status"]


class Status(Enum):
    """Outcome of one equilibrium solve; the value is the message."""

    SOLVED = "solved"
    MAX_ITER = "iteration limit reached before the tolerance"
    NONFINITE = "a non-finite value (NaN or inf) appeared"
    QP_FAILED = "the QP solver did not report a solution"
    RESIDUAL_GROWTH = "the stationarity residual grew past its bound"
    FALLBACK = "solved by the exact fallback after a guard failure"
    NLP_FAILED = "the NLP solver (IPOPT) did not report a solution"


#: The statuses a closed loop accepts by default: a solution, or the exact
#: fallback's after a guard failure.
ACCEPT_DEFAULT: frozenset[Status] = frozenset({Status.SOLVED, Status.FALLBACK})

#: The default plus :attr:`Status.MAX_ITER`: for procedures that stop after a
#: fixed number of iterations by specification (the paper's 5 IBR sweeps).
ACCEPT_ITERATION_LIMIT: frozenset[Status] = ACCEPT_DEFAULT | {Status.MAX_ITER}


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


@dataclass(frozen=True)
class SolverStats:
    """Base of the per-solver statistics of one update (each solver adds its fields)."""

    def describe(self) -> str:
        """The fields as ``name=value, ...`` (the detail of a :class:`SolverError`).

        Fields without a value (None, NaN) are left out; floats are shown to 3
        significant digits.
        """
        parts = []
        for f in fields(self):
            v = getattr(self, f.name)
            if v is None or (isinstance(v, float) and math.isnan(v)):
                continue
            parts.append(f"{f.name}={v:.3g}" if isinstance(v, float) else f"{f.name}={v}")
        return ", ".join(parts)


@dataclass(frozen=True)
class NLSolverStats(SolverStats):
    """Base of the statistics of one update of the nonlinear game (nonlinear_game.md).

    Attributes
    ----------
    natural_residual
        |U - proj(U - F(U))|_inf after the update, rad (NaN if not computed).
    certificate
        The candidate's certificate when the solve was asked to certify, else None.
    certify_time
        Wall time of the certificate (two IPOPT best responses), s; not in ``solve_time``.
    """

    natural_residual: float = math.nan
    certificate: NLCertificate | None = None
    certify_time: float = 0.0


@dataclass
class NashResult:
    """A candidate equilibrium U = [U_H; U_A] (rad) with its solve record.

    Attributes
    ----------
    U
        The candidate moves (2 N_c,), rad.
    status
        The outcome.
    iterations
        The solver's iterations (active-set steps, sweeps, GMRES iterations).
    solve_time
        Wall time of the solve, s.
    residual_norm
        The solver's own stationarity measure (|F| for C/GMRES, the last step
        for IBR); the independent certificate is computed by
        :meth:`hsc_verify.game.potential.WeightedGame.certificate`.
    stats
        The solver's statistics of the update (its :class:`SolverStats`
        subclass), or None when it has none to report.
    """

    U: np.ndarray
    status: Status
    iterations: int = 0
    solve_time: float = 0.0
    residual_norm: float = float("nan")
    stats: SolverStats | None = None
