"""The contract of the solvers of the nonlinear game (nonlinear_game.md).

The QP contract (:class:`~hsc_verify.solvers.base.AbstractNashSolver`: one
update from the potential QP's right-hand side b) does not fit a game whose
agents predict with the nonlinear model: there is no potential and no b, only
the state, the paths and the residual F(U) of
:mod:`hsc_verify.game.nl_game`. An :class:`AbstractNonlinearNashSolver`
therefore solves one update from its :class:`~hsc_verify.game.nl_game.NLUpdateData`
(state x0 and each agent's paths) in a
:class:`~hsc_verify.game.nl_game.NonlinearWeightedGame`, declares the same
``name``, ``exact``, ``warm_start`` and ``bounds`` as the QP solvers, and
returns a :class:`~hsc_verify.solvers.status.NashResult` whose ``stats`` is an
:class:`NLSolverStats`: the solver's record plus, when asked
(``certify=True``), the candidate's :class:`~hsc_verify.game.nl_game.NLCertificate`
(joint natural residual and local Nash gap by IPOPT best responses), timed
apart from the solve.
"""

from __future__ import annotations

import abc
import dataclasses
import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

from .claim import ThreadClaim
from .status import NashResult, SolverStats

if TYPE_CHECKING:
    from typing import Self

    from ..config import Config
    from ..game.nl_game import NLCertificate, NLUpdateData, NonlinearWeightedGame

__all__ = ["AbstractNonlinearNashSolver", "NLSolverStats", "RecordingSolver"]


@dataclass(frozen=True)
class NLSolverStats(SolverStats):
    """Base of the statistics of one nonlinear-game update.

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


class AbstractNonlinearNashSolver(ThreadClaim, abc.ABC):
    """An equilibrium solver of the nonlinear game, one update at a time.

    Attributes
    ----------
    name
        The ``--solver`` choice (with ``mpc.prediction = nonlinear``).
    exact
        True when a solved result is a local equilibrium to the solver's tight
        tolerance (IBR-IPOPT, Newton); False for C/GMRES (barrier, one
        continuation step per update).
    warm_start
        True when an update starts from the previous update's solution.
    bounds
        True when the box |U| <= theta_max is handled.
    """

    name: ClassVar[str]
    exact: ClassVar[bool]
    warm_start: ClassVar[bool]
    bounds: ClassVar[bool] = True

    @classmethod
    def from_config(cls, cfg: Config) -> Self:
        """The solver with its settings from ``cfg`` (default: none)."""
        return cls()

    @abc.abstractmethod
    def _solve(self, wg: NonlinearWeightedGame, d: NLUpdateData) -> NashResult:
        """One update (the solver's own work); ``solve_time`` is this call's."""

    def solve(self, wg: NonlinearWeightedGame, d: NLUpdateData,
              certify: bool = False) -> NashResult:
        """One update of the game ``wg`` for the data ``d``.

        Parameters
        ----------
        wg
            The nonlinear game of the update's weight pair.
        d
            The update's state and paths.
        certify
            Also compute the candidate's certificate (``stats.certificate``,
            timed in ``stats.certify_time``, not in ``solve_time``).

        Returns
        -------
        NashResult
            U = [U_H; U_A] (rad), status, iterations, ``solve_time`` (s),
            ``residual_norm`` (the solver's own |F|, 2-norm) and
            :class:`NLSolverStats`.
        """
        res = self._solve(wg, d)
        if certify and res.stats is not None:
            t0 = time.perf_counter()
            cert = wg.certificate(res.U, d)
            res.stats = dataclasses.replace(res.stats, certificate=cert,
                                            certify_time=time.perf_counter() - t0)
        return res

    def reset(self) -> None:
        """Forget any warm start (called at every run's start)."""


class RecordingSolver(AbstractNonlinearNashSolver):
    """A nonlinear-game solver that keeps every update's status and statistics.

    It answers with ``inner``'s results unchanged (same name in errors); the
    studies read :attr:`statuses` and :attr:`records` after a run (the closed
    loop keeps only moves, residuals and times).

    Parameters
    ----------
    inner
        The solver that does the work.
    """

    exact = False
    warm_start = True

    def __init__(self, inner: AbstractNonlinearNashSolver) -> None:
        self.inner = inner
        self.name = inner.name  # type: ignore[misc]
        self.exact = inner.exact  # type: ignore[misc]
        self.records: list[SolverStats | None] = []
        self.statuses: list[object] = []

    def _solve(self, wg: NonlinearWeightedGame, d: NLUpdateData) -> NashResult:
        res = self.inner.solve(wg, d)
        self.records.append(res.stats)
        self.statuses.append(res.status)
        return res

    def reset(self) -> None:
        """Reset ``inner`` and forget the records."""
        self.inner.reset()
        self.records, self.statuses = [], []
