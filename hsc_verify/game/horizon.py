"""The horizon game of game.md: the condensed prediction with move blocking.

:class:`HorizonGame` is the prediction model, independent of the weights;
:meth:`HorizonGame.weighted` gives the :class:`~hsc_verify.game.potential.WeightedGame`
of one pair of weight sets.

Units: U in rad (intent moves), y in m.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from ..params import MPCSettings, Weights
from ..plant.linear import IY, NX, LinearPlant

if TYPE_CHECKING:
    from .potential import WeightedGame

__all__ = ["HorizonGame"]


@dataclass(frozen=True, eq=False)
class HorizonGame:
    """Condensed prediction with move blocking on the ZOH model at ``mpc.dt``.

    y = Phi x0 + G_H U_H + G_A U_A, y_k after k = 1..N_p prediction steps.

    Attributes
    ----------
    Phi
        (N_p, NX) free response of y to the state x0.
    G_H, G_A
        (N_p, N_c) responses of y to each agent's blocked moves, m/rad.
    block
        Prediction steps per move (N_p / N_c).
    theta_max
        Bound on |U|, rad (None: the unbounded game).
    dt
        Prediction step, s.
    """

    Phi: np.ndarray  # (N_p, NX)
    G_H: np.ndarray  # (N_p, N_c)
    G_A: np.ndarray  # (N_p, N_c)
    block: int
    theta_max: float | None
    dt: float

    @classmethod
    def build(cls, plant: LinearPlant, mpc: MPCSettings) -> HorizonGame:
        """The condensed prediction of ``plant``'s exact ZOH model at ``mpc.dt``.

        Parameters
        ----------
        plant
            The linear plant (discretised by :meth:`LinearPlant.discrete`).
        mpc
            Horizon N_p, moves N_c, step dt and the bound theta_max.
        """
        dp = plant.discrete(mpc.dt)
        Ad, Bd = dp.Ad, dp.Bd
        Np, Nc, blk = mpc.n_predict, mpc.n_control, mpc.block
        c = np.zeros(NX)
        c[IY] = 1.0
        Phi = np.empty((Np, NX))
        # impulse responses h_j = c Ad^j B for the two intents
        h = np.empty((Np, 2))
        row = c.copy()
        for k in range(Np):
            h[k] = row @ Bd[:, :2]
            row = row @ Ad
            Phi[k] = row
        # step k+1 (index k) sees moves j <= k: y_{k+1} = sum_j c Ad^{k-j} B u_j
        T = np.zeros((Np, Np, 2))
        for k in range(Np):
            T[k, : k + 1] = h[k::-1]
        S = np.zeros((Np, Nc))
        S[np.arange(Np), np.arange(Np) // blk] = 1.0
        return cls(Phi, T[:, :, 0] @ S, T[:, :, 1] @ S, blk, mpc.theta_max, mpc.dt)

    @property
    def n_control(self) -> int:
        return self.G_H.shape[1]

    @property
    def n_predict(self) -> int:
        return self.G_H.shape[0]

    @cached_property
    def G(self) -> np.ndarray:
        """[G_H, G_A], (N_p, 2 N_c)."""
        return np.hstack([self.G_H, self.G_A])

    @cached_property
    def GtPhi(self) -> np.ndarray:
        """G' Phi, (2 N_c, NX): maps the state to the free-response part of b."""
        return self.G.T @ self.Phi

    def weighted(self, w_H: Weights, w_A: Weights) -> WeightedGame:
        """The weighted potential game of one pair of weight sets."""
        from .potential import WeightedGame

        return WeightedGame(self, w_H, w_A)
