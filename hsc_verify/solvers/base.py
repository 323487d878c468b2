"""The one contract of the equilibrium solvers (layout §4.2).

Every solver is an :class:`AbstractNashSolver`: it solves one update of a
weighted game from the update's data (:meth:`~AbstractNashSolver.solve`),
declares what it is, and may keep a warm start between updates, forgotten by
:meth:`~AbstractNashSolver.reset`. The declarations are what the registry,
the closed loop, tests and reports read instead of solver names, in the
manner of lineax's ``AbstractLinearSolver`` and diffrax's declared ``order``.

The two kinds add their entry point. An :class:`AbstractQPSolver` (linear
prediction, game.md) solves from the potential QP's right-hand side ``b``
(the update's data enter the game only there), which the closed loop forms
itself; an :class:`AbstractNonlinearNashSolver` (nonlinear_game.md) solves
from the state and paths and, when asked, certifies its candidate.
"""

from __future__ import annotations

import abc
import dataclasses
import time
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from ..params import Prediction
from .claim import ThreadClaim
from .status import ACCEPT_DEFAULT, NashResult, Status

if TYPE_CHECKING:
    from typing import Self

    from ..config import Config
    from ..game.nl_game import NLUpdateData, NonlinearWeightedGame
    from ..game.potential import UpdateData, WeightedGame

__all__ = ["DECLARATIONS", "AbstractNashSolver", "AbstractNonlinearNashSolver",
           "AbstractQPSolver", "WarmMoves"]

#: The declared capabilities of a solver (class attributes; a wrapper forwards them).
DECLARATIONS: tuple[str, ...] = ("name", "prediction", "exact", "warm_start", "bounds", "accept")


class AbstractNashSolver(ThreadClaim, abc.ABC):
    """An equilibrium solver of a weighted game, one update at a time.

    Parameters
    ----------
    settings
        The numerics, a ``settings_type`` (default: its defaults).

    Attributes
    ----------
    name
        The solver's name (the registry's and ``--solver``'s, unique per
        prediction); it names the solver in a
        :class:`~hsc_verify.solvers.status.SolverError`.
    prediction
        The prediction model of the game it solves; the closed loop refuses a
        solver of the other one.
    exact
        True when a solved result is the equilibrium to solver precision (its
        Nash gap at rounding level, or a local equilibrium to a tight
        tolerance); False for approximate procedures (IBR's fixed sweeps,
        C/GMRES's barrier and one step per update).
    warm_start
        True when an update starts from state kept from the previous one
        (forgotten by :meth:`reset`); False: the same data, the same answer.
    bounds
        True when the box ``|U| <= theta_max`` is handled; False for solvers
        of the unbounded game only, which refuse a bounded one.
    accept
        The statuses a closed loop accepts to run it as the paper does
        (:func:`~hsc_verify.solvers.registry.paper_accept`).
    settings_type
        The class of its numerics, built by :meth:`from_config` with that
        class's ``from_config`` (None: it has none).
    """

    name: ClassVar[str]
    prediction: ClassVar[Prediction]
    exact: ClassVar[bool]
    warm_start: ClassVar[bool]
    bounds: ClassVar[bool] = True
    accept: ClassVar[frozenset[Status]] = ACCEPT_DEFAULT
    settings_type: ClassVar[Any] = None

    def __init__(self, settings: Any = None) -> None:
        if self.settings_type is not None:
            self.settings = settings or self.settings_type()

    @classmethod
    def from_config(cls, cfg: Config) -> Self:
        """The solver with its settings taken from the validated configuration ``cfg``."""
        if cls.settings_type is None:
            return cls()
        return cls(cls.settings_type.from_config(cfg))  # type: ignore[call-arg]

    @abc.abstractmethod
    def solve(self, wg: Any, d: Any) -> NashResult:
        """One update of the weighted game ``wg`` for the update data ``d``: the candidate
        U = [U_H; U_A] (rad) with its status and statistics."""

    def reset(self) -> None:
        """Forget any warm start: the next update starts afresh (called at every run's start)."""


class AbstractQPSolver(AbstractNashSolver):
    """A solver of the potential QP of the linear prediction (game.md)."""

    prediction = Prediction.LINEAR

    @abc.abstractmethod
    def solve_rhs(self, wg: WeightedGame, b: np.ndarray) -> NashResult:
        """One update for the right-hand side ``b`` (2 N_c,) of min 1/2 U'MU - b'U
        (``wg.rhs(d)``); ``solve_time`` is the time of this call."""

    def solve(self, wg: WeightedGame, d: UpdateData) -> NashResult:
        """:meth:`solve_rhs` with ``b = wg.rhs(d)``; ``solve_time`` includes forming ``b``."""
        t0 = time.perf_counter()
        b = wg.rhs(d)
        t_b = time.perf_counter() - t0
        res = self.solve_rhs(wg, b)
        res.solve_time += t_b
        return res


class AbstractNonlinearNashSolver(AbstractNashSolver):
    """A solver of the nonlinear prediction's game (nonlinear_game.md); its results'
    ``stats`` are :class:`~hsc_verify.solvers.status.NLSolverStats`."""

    prediction = Prediction.NONLINEAR

    @abc.abstractmethod
    def _solve(self, wg: NonlinearWeightedGame, d: NLUpdateData) -> NashResult:
        """One update (the solver's own work; :meth:`solve` times it)."""

    def solve(self, wg: NonlinearWeightedGame, d: NLUpdateData,
              certify: bool = False) -> NashResult:
        """One update of ``wg`` for the state and paths ``d`` (``solve_time``: of ``_solve``).

        With ``certify`` the candidate's certificate is also computed
        (``stats.certificate``, timed in ``stats.certify_time``).
        """
        t0 = time.perf_counter()
        res = self._solve(wg, d)
        res.solve_time = time.perf_counter() - t0
        if certify and res.stats is not None:
            t0 = time.perf_counter()
            cert = wg.certificate(res.U, d)
            res.stats = dataclasses.replace(res.stats, certificate=cert,
                                            certify_time=time.perf_counter() - t0)
        return res


class WarmMoves:
    """Mixin of the solvers whose next update starts from the previous update's moves."""

    warm_start = True
    #: The moves the next update starts from (None: U = 0).
    _U: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the warm start: the next update starts from U = 0."""
        self._U = None

    def _start(self, wg: Any) -> np.ndarray:
        """The moves an update of ``wg`` starts from: the warm start in the box, or 0."""
        return np.zeros(2 * wg.n_control) if self._U is None else wg.project(self._U)

    def warm(self, U: np.ndarray | None) -> None:
        """Start the next update from U (None: from 0), e.g. another solver's last solution."""
        self._U = None if U is None or not np.isfinite(U).all() else np.array(U, float)
