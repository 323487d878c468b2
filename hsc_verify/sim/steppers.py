"""The plants the closed loop steps: inputs held over a block of plant steps.

A :class:`Stepper` advances the plant by ``n`` steps of ``sim_dt`` with one
input u = [theta_H, theta_A, tau_V] (rad, rad, N m) held throughout and
returns the lateral states (n, NX) and the longitudinal positions (n,) after
each step. :class:`LinearStepper` is the exact ZOH of the linear model;
:class:`NonlinearStepper` integrates the nonlinear model of model.md with
CVODES (:mod:`hsc_verify.plant.nonlinear`; CasADi is imported only when one
is built).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Protocol

import numpy as np

from ..params import Impedances, PlantParams
from ..plant.linear import NU, NX, LinearPlant

if TYPE_CHECKING:
    import casadi as ca

__all__ = ["LinearStepper", "NonlinearStepper", "Stepper"]

#: States of the nonlinear model: the NX lateral ones and the position X.
_NX9 = NX + 1


class Stepper(Protocol):
    """A plant the closed loop can step with inputs held over a block of steps."""

    def reset(self, x0: np.ndarray | None = None) -> tuple[np.ndarray, float]:
        """Restart; return the lateral state (NX,) and the position X, m."""
        ...

    def advance(self, u: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Hold u for n steps; return the states (n, NX) and positions (n,) after each."""
        ...


class LinearStepper:
    """Exact ZOH steps of the linear plant; a block of n steps is one product.

    Parameters
    ----------
    plant
        The linear plant.
    sim_dt
        Plant step, s.
    n_block
        Steps per block (the only block length :meth:`advance` takes).
    """

    def __init__(self, plant: LinearPlant, sim_dt: float, n_block: int) -> None:
        self.v_x, self.sim_dt, self.n_block = plant.params.v_x, sim_dt, n_block
        P, Q = plant.discrete(sim_dt).held(n_block)
        self._P = P.reshape(n_block * NX, NX)
        self._Q = Q.reshape(n_block * NX, NU)
        self.x = np.zeros(NX)
        self.X = 0.0

    def reset(self, x0: np.ndarray | None = None) -> tuple[np.ndarray, float]:
        """Restart at X = 0 from rest, or from the lateral state ``x0`` (NX,)."""
        self.x = np.zeros(NX) if x0 is None else np.array(x0, dtype=float).reshape(NX)
        self.X = 0.0
        return self.x, self.X

    def block_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """(P, Q) with the block's stacked states = P x + Q [theta_H, theta_A] (tau_V = 0)."""
        return self._P, self._Q[:, :2]

    def advance(self, u: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Hold u = [theta_H, theta_A, tau_V] for n plant steps; return samples."""
        if n != self.n_block:
            raise ValueError(f"n = {n}: this stepper advances blocks of {self.n_block}")
        xs = (self._P @ self.x + self._Q @ u).reshape(n, NX)
        Xs = self.X + self.v_x * self.sim_dt * np.arange(1, n + 1)
        self.x, self.X = xs[-1], float(Xs[-1])
        return xs, Xs


class NonlinearStepper:
    """Steps the nonlinear plant with CVODES, inputs held over a block of steps.

    Implements :class:`Stepper`: :meth:`reset` and :meth:`advance` return the
    NX lateral states and the longitudinal position X separately.

    Parameters
    ----------
    params, impedances
        Plant parameters and impedances.
    sim_dt
        Output step, s (> 0).
    n_block
        Steps per block (>= 1); the integrator for this block is built once.
    rtol, atol
        CVODES relative and absolute tolerances.
    """

    def __init__(self, params: PlantParams, impedances: Impedances, sim_dt: float,
                 n_block: int, rtol: float = 1e-8, atol: float = 1e-10) -> None:
        from ..plant.nonlinear import casadi_ode, cvodes_options

        if not (math.isfinite(sim_dt) and sim_dt > 0):
            raise ValueError(f"sim_dt = {sim_dt}: must be a positive finite step (s)")
        if int(n_block) != n_block or n_block < 1:
            raise ValueError(f"n_block = {n_block}: must be a positive integer")
        self.params, self.impedances = params, impedances
        self.sim_dt, self.n_block = float(sim_dt), int(n_block)
        self._opts = cvodes_options(rtol, atol)
        self._dae = casadi_ode(params, impedances)
        self._integrators: dict[int, ca.Function] = {}
        self._integrator(self.n_block)
        self._x9 = np.zeros(_NX9)

    def _integrator(self, n: int) -> ca.Function:
        if n not in self._integrators:
            import casadi as ca

            tout = [self.sim_dt * k for k in range(1, n + 1)]
            self._integrators[n] = ca.integrator(f"hsc_block{n}", "cvodes", self._dae, 0.0,
                                                 tout, self._opts)
        return self._integrators[n]

    @property
    def state(self) -> np.ndarray:
        """The full nine-state vector (a copy)."""
        return self._x9.copy()

    def reset(self, x9: np.ndarray | None = None) -> tuple[np.ndarray, float]:
        """Restart at rest (or at ``x9``); return (lateral states (NX,), X in m)."""
        self._x9 = np.zeros(_NX9) if x9 is None else np.asarray(x9, float).reshape(_NX9).copy()
        return self._x9[:NX].copy(), float(self._x9[NX])

    def advance(self, u: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Hold u = [theta_H, theta_A, tau_V] (rad, rad, N m) for n steps of ``sim_dt``.

        Returns
        -------
        xs : ndarray (n, NX)
            Lateral states after each step.
        Xs : ndarray (n,)
            Longitudinal position after each step, m.
        """
        if int(n) != n or n < 1:
            raise ValueError(f"n = {n}: must be a positive integer number of steps")
        u = np.asarray(u, float).reshape(NU)
        res = self._integrator(int(n))(x0=self._x9, p=u)
        traj = np.array(res["xf"]).T  # (n, NX + 1)
        self._x9 = traj[-1].copy()
        return traj[:, :NX], traj[:, NX].copy()
