"""The driver's seat of the closed loop: what produces the human's intent θ_H.

The loop asks the driver one thing per update: its move, the intent it
applies over update j, from the true lateral state x and position X (its
reaction delay of conflicts.md, ``perception.human.delay``, is the driver's
own: each family applies it where drivers.md says). A driver is one of the
families of drivers.md; the automation never reads it (its game is game.md's
with its model of the human).

:class:`GameDriver` is the human of game.md: an MPC player that solves its
own Nash game (a :class:`~hsc_verify.sim.sides.GameSide`: its true weights,
the automation's true weights, felt through the wheel) and commands the first
move of that equilibrium. Its equilibrium is part of its move, so that the
loop records and certifies it, and so that an automation playing the very
same game at the same state uses it instead of solving again (the
single-game loop of game.md).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Any, ClassVar, NamedTuple

import numpy as np

from ..params import Impedances, Weights
from ..solvers.status import NashResult
from .sides import GameSide

__all__ = ["Driver", "DriverMove", "GameDriver"]


class DriverMove(NamedTuple):
    """A driver's move at one update (a named tuple: made at every update, it must be cheap).

    Attributes
    ----------
    theta
        The intent the driver applies over the update, rad (after its reaction
        delay).
    equilibrium
        A game player's equilibrium of its own game, or None.
    b
        That equilibrium's right-hand side b (NaN when there is none).
    game
        The weighted game of that equilibrium (its identity tells whether the
        automation plays the same game), or None.
    """

    theta: float
    equilibrium: NashResult | None = None
    b: np.ndarray | float = np.nan
    game: Any = None


class Driver(ABC):
    """The simulated driver (module docstring).

    Attributes
    ----------
    plays_game
        True when the driver plays the automation's model game itself (its move
        carries that game's equilibrium, the single-game loop of game.md);
        otherwise the automation solves its own game at every update.
    impedances
        The arm in the plant when it is not the automation's model of it
        (``driver.k``, ``driver.b``); None: the model's.
    """

    plays_game: ClassVar[bool]
    impedances: Impedances | None = None

    @abstractmethod
    def reset(self, n_updates: int, w_H: Weights) -> None:
        """Start a run of ``n_updates`` updates with the driver's path weights ``w_H``."""

    def begin_window(self, w_ar: float) -> None:
        """Start a window of updates in which the automation's weight is ``w_ar``
        (default: nothing, for a driver that does not feel it)."""
        return

    @abstractmethod
    def move(self, j: int, x: np.ndarray, X: float) -> DriverMove:
        """The driver's move at update ``j`` from the true state ``x`` (NX,) at X (m)."""

    def costs(self, U: np.ndarray, X0: np.ndarray, R: np.ndarray) -> np.ndarray | None:
        """The agents' costs (K, 2) of the driver's equilibria in the model's game, or None
        (default) when it plays none (arguments as :meth:`GameSide.costs`)."""
        return None


    def certificates(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(J, kkt, gap) per update of the driver's own equilibria in its own game, when it
        plays a game other than the model's; None otherwise (default)."""
        return None


class GameDriver(Driver):
    """The human of game.md: the first move of the equilibrium of its own game.

    Parameters
    ----------
    side_for
        The driver's game for a window in which the automation's weight is
        w_AR: ``side_for(w_ar)`` is a :class:`~hsc_verify.sim.sides.GameSide`
        (with the solver object that owns the driver's warm start).
    delay
        The reaction delay in updates: the move applied over update j is the
        first move computed at update j - delay (0 before, conflicts.md).
    """

    plays_game = True

    def __init__(self, side_for: Callable[[float], GameSide], delay: int = 0) -> None:
        self._side_for, self.delay = side_for, int(delay)
        self._side: GameSide | None = None
        self._first = np.zeros(0)

    def reset(self, n_updates: int, w_H: Weights) -> None:
        self._first = np.zeros(n_updates) if self.delay else self._first

    def begin_window(self, w_ar: float) -> None:
        self._side = self._side_for(w_ar)

    def _current(self) -> GameSide:
        if self._side is None:
            raise RuntimeError("begin_window() before move()")
        return self._side

    def move(self, j: int, x: np.ndarray, X: float) -> DriverMove:
        side = self._side
        if side is None:
            raise RuntimeError("begin_window() before move()")
        res, b = side.solve(j, x)
        u = res.U[0]  # a numpy float64: a float
        if self.delay:
            d, f = self.delay, self._first
            f[j] = u
            u = f[j - d] if j >= d else 0.0
        return DriverMove(u, res, b, side.game)

    def costs(self, U: np.ndarray, X0: np.ndarray, R: np.ndarray) -> np.ndarray:
        return self._current().costs(U, X0, R)
