"""The game an agent solves at each update: one *side* of the closed loop.

At every update each agent's MPC solves a Nash game and applies the first
move of its own equilibrium. A :class:`GameSide` is that game for one window
of updates: its weighted game (the agents' weights as this agent sees them),
the solver object that owns its warm start, and the two things the loop asks
of it:

- :meth:`GameSide.solve`: the equilibrium at update j from the lateral state
  the agent knows, with the paths the loop holds for that update (the side
  reads them from the run's arrays, filled before the update on the
  nonlinear plant);
- :meth:`GameSide.costs`: the agents' costs J_i of a block of equilibria
  (for the window just taken, batched).

Two kinds (:func:`game_side` picks by the prediction model):

- :class:`QPSide`: linear prediction (game.md), the potential QP's right-hand
  side b formed here and solved by
  :meth:`~hsc_verify.solvers.base.AbstractQPSolver.solve_rhs`;
- :class:`NLSide`: nonlinear prediction (nonlinear_game.md), the update's
  :class:`~hsc_verify.game.nl_game.NLUpdateData` solved by
  :meth:`~hsc_verify.solvers.base.AbstractNonlinearNashSolver.solve`
  (there is no b: NaN is recorded).

The loop itself (:class:`~hsc_verify.sim.engine.SteppedRun`) does not know
which kind it holds.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections import OrderedDict
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from ..config import ConfigError
from ..game.potential import WeightedGame
from ..params import Prediction, Weights
from ..solvers.base import AbstractNashSolver, AbstractNonlinearNashSolver, AbstractQPSolver
from ..solvers.registry import make_solver, solver_names
from ..solvers.status import NashResult

if TYPE_CHECKING:
    from .setup import Setup

__all__ = ["GameCache", "GameSide", "NLSide", "QPSide", "game_side", "nonlinear_certificates",
           "refuse_two_games", "side_solver"]


class GameSide(ABC):
    """One agent's game over a window of updates (module docstring).

    Attributes
    ----------
    game
        The weighted game (its identity tells two sides playing the same game).
    solver
        The solver object (its warm start is this side's).
    """

    game: Any
    solver: AbstractNashSolver

    @abstractmethod
    def solve(self, j: int, x: np.ndarray) -> tuple[NashResult, np.ndarray | float]:
        """The equilibrium at update ``j``: (the solver's result, the right-hand side b).

        Parameters
        ----------
        j
            Update index.
        x
            The lateral state the agent plans from (NX,).
        """

    @abstractmethod
    def costs(self, U: np.ndarray, X0: np.ndarray, R: np.ndarray) -> np.ndarray:
        """The agents' costs (K, 2) of equilibria ``U`` (K, 2 N_c) from states ``X0`` (K, NX)
        with left paths ``R`` (K, ...)."""


class QPSide(GameSide):
    """The potential QP of the linear prediction (game.md).

    Parameters
    ----------
    game
        The weighted game.
    solver
        A QP solver (:class:`~hsc_verify.solvers.base.AbstractQPSolver`).
    amplitude
        The amplitude multiplying the path terms of b, m: a scalar (shared paths)
        or (2 N_c,) (each agent's own, conflicts.md).
    Phi
        The prediction's free-response matrix (the game's ``Phi``).
    SG
        The run's path terms of b per update (M, 2 N_c), read at each solve.
    """

    def __init__(self, game: WeightedGame, solver: AbstractQPSolver,
                 amplitude: float | np.ndarray, Phi: np.ndarray, SG: np.ndarray) -> None:
        self.game, self.solver, self.Phi, self._SG = game, solver, Phi, SG
        self._coefA, self._GtPhi = game.coef * amplitude, game.GtPhi

    def solve(self, j: int, x: np.ndarray) -> tuple[NashResult, np.ndarray]:
        b = self._coefA * self._SG[j] - self._GtPhi @ x  # = game.rhs_sigma(SG[j], x, A)
        return self.solver.solve_rhs(self.game, b), b

    def costs(self, U: np.ndarray, X0: np.ndarray, R: np.ndarray) -> np.ndarray:
        return self.game.costs_batch(U, X0 @ self.Phi.T, R)


class NLSide(GameSide):
    """The nonlinear-prediction game (nonlinear_game.md).

    Parameters
    ----------
    game
        The :class:`~hsc_verify.game.nl_game.NonlinearWeightedGame`.
    solver
        A nonlinear-game solver
        (:class:`~hsc_verify.solvers.base.AbstractNonlinearNashSolver`).
    paths
        The run's left paths r_L of update j, m: (N_p,) shared or (2, N_p) per
        agent, read at each solve.
    """

    def __init__(self, game: Any, solver: AbstractNonlinearNashSolver,
                 paths: Callable[[int], np.ndarray]) -> None:
        from ..game.nl_game import NLUpdateData

        self.game, self.solver, self._paths = game, solver, paths
        self._data = NLUpdateData.from_paths

    def solve(self, j: int, x: np.ndarray) -> tuple[NashResult, float]:
        return self.solver.solve(self.game, self._data(x, self._paths(j))), np.nan

    def costs(self, U: np.ndarray, X0: np.ndarray, R: np.ndarray) -> np.ndarray:
        return np.array([self.game.costs(u, self._data(x, r)) for u, x, r in zip(U, X0, R,
                                                                                  strict=True)])


class GameCache:
    """The weighted games of a run's weight pairs, the least recently used evicted.

    A continuous policy makes a new weight at every decision, so a run keeps
    at most ``size`` weighted games (with their factorisations).

    Parameters
    ----------
    build
        The weighted game of a pair (``HorizonGame.weighted``).
    size
        Games kept.
    """

    def __init__(self, build: Callable[[Weights, Weights], WeightedGame], size: int) -> None:
        self._build, self.size = build, int(size)
        self._games: OrderedDict[tuple[Weights, Weights], WeightedGame] = OrderedDict()

    def get(self, w_H: Weights, w_A: Weights) -> WeightedGame:
        """The weighted game of (``w_H``, ``w_A``), built on first use."""
        key = (w_H, w_A)
        wg = self._games.get(key)
        if wg is None:
            wg = self._games[key] = self._build(w_H, w_A)
            if len(self._games) > self.size:
                self._games.popitem(last=False)
        else:
            self._games.move_to_end(key)
        return wg


def side_solver(setup: Setup, solver: AbstractNashSolver | None) -> AbstractNashSolver:
    """The run's solver object for the setup's prediction model (default when None).

    The default is ``exact`` (linear prediction) or ``newton`` (nonlinear).

    Raises
    ------
    TypeError
        When ``solver`` is not an :class:`~hsc_verify.solvers.base.AbstractNashSolver`
        or declares the other prediction model.
    """
    prediction = Prediction.NONLINEAR if setup.nonlinear_prediction else Prediction.LINEAR
    if solver is None:
        return make_solver("newton" if setup.nonlinear_prediction else "exact", setup.cfg)
    if not isinstance(solver, AbstractNashSolver):
        raise TypeError(f"solver = {solver!r}: must be an AbstractNashSolver")
    if solver.prediction is not prediction:
        raise TypeError(f"solver = {solver!r}: it solves the {solver.prediction} game; with "
                        f"mpc.prediction = {prediction} it must be an AbstractNashSolver of "
                        f"prediction {prediction} ({', '.join(solver_names(prediction))})")
    return solver


def refuse_two_games(setup: Setup, two_games: bool) -> None:
    """Nonlinear prediction is not combined with two games per update (one line).

    Raises
    ------
    ConfigError
        For an observer or the belief game with ``mpc.prediction = nonlinear``.
    """
    if setup.nonlinear_prediction and two_games:
        raise ConfigError("mpc.prediction", "nonlinear", "is not combined with an observer"
                          " or the belief game (two games per update predict linearly)")


def game_side(setup: Setup, w_H: Weights, w_A: Weights, solver: AbstractNashSolver,
              qp_game: WeightedGame | None, amplitude: float | np.ndarray,
              SG: np.ndarray, paths: Callable[[int], np.ndarray]) -> GameSide:
    """The side of weights (``w_H``, ``w_A``) for the setup's prediction model.

    Parameters
    ----------
    setup
        The mode's model.
    w_H, w_A
        The weights of the game as this agent sees them.
    solver
        The side's solver object.
    qp_game
        The weighted QP game of these weights (from the run's cache; linear
        prediction only, else None).
    amplitude, SG
        See :class:`QPSide`.
    paths
        See :class:`NLSide`.
    """
    if setup.nonlinear_prediction:
        return NLSide(setup.nl_weighted(w_H, w_A), solver, paths)
    assert qp_game is not None
    return QPSide(qp_game, solver, amplitude, setup.game.Phi, SG)


def nonlinear_certificates(setup: Setup, w_H: Weights, w_ars: np.ndarray, U: np.ndarray,
                           X0: np.ndarray, R: np.ndarray
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(kkt (M,), gap (M,), rows) of a nonlinear-prediction run's equilibria.

    Every update's joint natural residual |U - proj(U - F(U))|_inf, and the
    local Nash gap by two IPOPT best responses at the updates ``rows`` = 0, n,
    2n, ... (n = ``nlgame.gap_every``); the other gaps are NaN and are left out
    of the run's certification
    (:attr:`~hsc_verify.sim.result.RunResult.certified_rows`).

    Parameters
    ----------
    setup
        The mode's model.
    w_H
        The human's weights.
    w_ars
        The automation's weight at each update (M,).
    U, X0, R
        Each update's equilibrium (M, 2 N_c), state (M, NX) and left paths (M, ...).
    """
    from ..game.nl_game import NLUpdateData

    M = U.shape[0]
    every = int(setup.cfg["nlgame.gap_every"])
    rows = np.arange(0, M, every)
    kkt, gap = np.full(M, np.nan), np.full(M, np.nan)
    sampled = np.zeros(M, bool)
    sampled[rows] = True
    for j in range(M):
        wg = setup.nl_weighted(w_H, setup.automation(float(w_ars[j])))
        d = NLUpdateData.from_paths(X0[j], R[j])
        if sampled[j]:
            c = wg.certificate(U[j], d)
            kkt[j], gap[j] = c.kkt_residual, c.nash_gap
        else:
            kkt[j] = wg.natural_residual(U[j], d)
    return kkt, gap, rows
