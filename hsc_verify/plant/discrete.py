"""The discrete model as a value: exact zero-order hold and held-input powers.

A :class:`DiscretePlant` is (Ad, Bd) at a step dt with inputs held between
steps; :meth:`DiscretePlant.held` gives the stacked responses of n held steps,
the one place the power stack Ad^k, sum_i Ad^i Bd is built (used by the
closed-loop engine, the horizon game and the stability analysis).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

__all__ = ["DiscretePlant", "zoh"]


def zoh(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation via the block matrix exponential.

    Parameters
    ----------
    A, B
        Continuous matrices (n x n, n x m).
    dt
        Step, s; must be positive and finite.
    """
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt = {dt}: must be a positive finite step (s)")
    n, m = B.shape
    blk = np.zeros((n + m, n + m))
    blk[:n, :n] = A
    blk[:n, n:] = B
    E = expm(blk * dt)
    return E[:n, :n], E[:n, n:]


@dataclass(frozen=True, eq=False)
class DiscretePlant:
    """x_{k+1} = Ad x_k + Bd u_k at step ``dt`` (s), inputs held over each step.

    Attributes
    ----------
    Ad
        (n, n) state transition over one step.
    Bd
        (n, m) held-input response over one step.
    dt
        The step, s.
    """

    Ad: np.ndarray
    Bd: np.ndarray
    dt: float

    @classmethod
    def from_continuous(cls, A: np.ndarray, B: np.ndarray, dt: float) -> DiscretePlant:
        """The exact ZOH model of the continuous (A, B) at step ``dt``."""
        Ad, Bd = zoh(A, B, dt)
        return cls(Ad, Bd, float(dt))

    @property
    def nx(self) -> int:
        return self.Ad.shape[0]

    @property
    def nu(self) -> int:
        return self.Bd.shape[1]

    def held(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Responses of n steps with one input held throughout.

        Returns
        -------
        P, Q
            (n, nx, nx) and (n, nx, nu): the state after step k = 1..n is
            ``P[k-1] @ x0 + Q[k-1] @ u`` (P[k-1] = Ad^k, Q[k-1] = sum_{i<k} Ad^i Bd).
        """
        if n < 1:
            raise ValueError(f"n = {n}: must be >= 1")
        P = np.empty((n, self.nx, self.nx))
        Q = np.empty((n, self.nx, self.nu))
        Pk, Qk = np.eye(self.nx), np.zeros((self.nx, self.nu))
        for k in range(n):
            Qk = self.Ad @ Qk + self.Bd
            Pk = self.Ad @ Pk
            P[k], Q[k] = Pk, Qk
        return P, Q

    def block(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """The n-step map x_{k+n} = A_n x_k + B_n u (u held): (Ad^n, sum Ad^i Bd)."""
        P, Q = self.held(n)
        return P[-1], Q[-1]
