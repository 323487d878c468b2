"""The one contract of the equilibrium solvers (layout §4.2).

Every solver of the horizon game is an :class:`AbstractNashSolver`: it solves
one update from the potential QP's right-hand side ``b`` (the update's data
enter the game only there, game.md), declares what kind of answer it gives,
and may keep a warm start between updates, forgotten by :meth:`reset`. The
closed-loop engine calls :meth:`~AbstractNashSolver.solve_rhs` with the ``b``
it forms itself; :meth:`~AbstractNashSolver.solve` is the same update from the
update's data.

The declarations are what tests and reports read instead of solver names, in
the manner of lineax's ``AbstractLinearSolver`` and diffrax's declared
``order``: ``exact`` picks a certificate tolerance, ``warm_start`` says
whether :meth:`~AbstractNashSolver.reset` changes the next answer, ``bounds``
whether the box ``|U| <= theta_max`` is handled.
"""

from __future__ import annotations

import abc
import time
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from .claim import ThreadClaim
from .status import NashResult

if TYPE_CHECKING:
    from typing import Self

    from ..config import Config
    from ..game.potential import UpdateData, WeightedGame

__all__ = ["AbstractNashSolver"]


class AbstractNashSolver(ThreadClaim, abc.ABC):
    """An equilibrium solver of the weighted potential game, one update at a time.

    Attributes
    ----------
    name
        The solver's name (the registry key and the ``--solver`` choice);
        it names the solver in a :class:`~hsc_verify.solvers.status.SolverError`.
    exact
        True when a solved result is the equilibrium to solver precision (its
        Nash gap is at rounding level); False for approximate procedures
        (IBR's fixed sweeps, C/GMRES's barrier).
    warm_start
        True when an update starts from state kept from the previous one
        (forgotten by :meth:`reset`).
    bounds
        True when the box ``|U| <= theta_max`` is handled; False for solvers
        of the unbounded game only, which refuse a bounded one.
    """

    name: ClassVar[str]
    exact: ClassVar[bool]
    warm_start: ClassVar[bool]
    bounds: ClassVar[bool] = True

    @classmethod
    def from_config(cls, cfg: Config) -> Self:
        """The solver with its settings taken from ``cfg`` (default: it has none).

        Parameters
        ----------
        cfg
            A validated configuration.
        """
        return cls()

    @abc.abstractmethod
    def solve_rhs(self, wg: WeightedGame, b: np.ndarray) -> NashResult:
        """One update for the potential QP's right-hand side.

        Parameters
        ----------
        wg
            The weighted game of the update's weight pair.
        b
            The right-hand side (2 N_c,) of min 1/2 U'MU - b'U (``wg.rhs(d)``).

        Returns
        -------
        NashResult
            The candidate U = [U_H; U_A] (rad) with its status; ``solve_time``
            is the time of this call.
        """

    def solve(self, wg: WeightedGame, d: UpdateData) -> NashResult:
        """One update for the update data ``d``: :meth:`solve_rhs` with ``b = wg.rhs(d)``.

        Parameters
        ----------
        wg
            The weighted game of the update's weight pair.
        d
            The update's free response and paths.

        Returns
        -------
        NashResult
            As :meth:`solve_rhs`; ``solve_time`` includes forming ``b``.
        """
        t0 = time.perf_counter()
        b = wg.rhs(d)
        t_b = time.perf_counter() - t0
        res = self.solve_rhs(wg, b)
        res.solve_time += t_b
        return res

    def reset(self) -> None:
        """Forget any warm start: the next update starts afresh (called at every run's start)."""
