"""What the closed loop records at every update of a run: one value, allocated per run.

:class:`UpdateRecords` holds, for the M updates of a run, the data of the
run's game (the state it was solved from, its right-hand side b, its
equilibrium, the automation's weight in force), the loop's bookkeeping (the
solve time and residual, the agents' costs, the applied intents, the
automation's first moves for its delay) and, with two games per update
(an observer or the belief game), the automation's own game. The engine
(:class:`~hsc_verify.sim.engine.SteppedRun`) fills it; the result is built
from it whole.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..plant.linear import NX
from .result import certify_grouped

if TYPE_CHECKING:
    from ..game.potential import WeightedGame

__all__ = ["UpdateRecords"]


@dataclass(eq=False)
class UpdateRecords:
    """The per-update records of one run (module docstring); arrays of M rows.

    Attributes
    ----------
    X0, B, U, w_AR
        The run's game: state (M, NX), right-hand side (M, 2 N_c), equilibrium
        (M, 2 N_c) rad, the automation's weight.
    residual, solve_time
        Per update (M,): the solvers' residual norm (NaN when not solved) and
        time, s.
    J
        The agents' costs (M, 2).
    intents
        The applied intents (M, 2) [theta_H, theta_A], rad.
    first_A
        The automation's first moves (M,), rad, delayed by its latency.
    X0_auto, B_auto, U_auto, belief
        Two games per update: the automation's game (state it knew, b,
        equilibrium) and its belief about w_HR (NaN when none); else None.
    """

    X0: np.ndarray
    B: np.ndarray
    U: np.ndarray
    w_AR: np.ndarray
    residual: np.ndarray
    solve_time: np.ndarray
    J: np.ndarray
    intents: np.ndarray
    first_A: np.ndarray
    X0_auto: np.ndarray | None = None
    B_auto: np.ndarray | None = None
    U_auto: np.ndarray | None = None
    belief: np.ndarray | None = None

    @classmethod
    def allocate(cls, n_updates: int, n_control: int, two_games: bool) -> UpdateRecords:
        """Empty records of ``n_updates`` updates (residuals NaN, first moves 0)."""
        M, nu = n_updates, 2 * n_control
        rec = cls(X0=np.empty((M, NX)), B=np.empty((M, nu)), U=np.empty((M, nu)),
                  w_AR=np.empty(M), residual=np.full(M, np.nan), solve_time=np.empty(M),
                  J=np.empty((M, 2)), intents=np.empty((M, 2)), first_A=np.zeros(M))
        if two_games:
            rec.X0_auto, rec.B_auto = np.empty((M, NX)), np.empty((M, nu))
            rec.U_auto, rec.belief = np.empty((M, nu)), np.full(M, np.nan)
        return rec

    def certify(self, game_of: Callable[[float], WeightedGame], Phi: np.ndarray,
                R: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(J, kkt, gap) of the run's game's equilibria, batched per automation weight.

        Parameters
        ----------
        game_of
            The weighted game of an automation weight w_AR.
        Phi
            The prediction's free-response matrix.
        R
            The left paths of every update (M, ...), m.
        """
        return certify_grouped(lambda key: game_of(key[0]), self.w_AR, self.U, self.X0 @ Phi.T,
                               R, self.B)

    def certify_automation(self, game_of: Callable[[float, float | None], WeightedGame],
                           Phi: np.ndarray, R: np.ndarray, belief: bool
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(J, kkt, gap) of the automation's own equilibria (two games per update), each in
        its game: ``game_of(w_AR, its belief about w_HR or None)``."""
        assert self.U_auto is not None and self.X0_auto is not None and self.B_auto is not None
        M = self.w_AR.shape[0]
        bel = self.belief if belief and self.belief is not None else np.zeros(M)
        return certify_grouped(lambda key: game_of(key[0], key[1] if belief else None),
                               np.column_stack([self.w_AR, bel]), self.U_auto,
                               self.X0_auto @ Phi.T, R, self.B_auto)
