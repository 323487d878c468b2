"""The plants the closed loop steps: intents held over a block of plant steps.

A :class:`Stepper` advances the plant by ``n`` steps of ``sim_dt`` with the
intents u = [theta_H, theta_A] (rad) held throughout, optionally with a
per-step road disturbance d (n, 2) = [tau_V (N m), F_w (N)] on each step
(:class:`hsc_verify.scenario.disturbance.Disturbance`, constant over a step),
and returns the lateral states (n, NX) and the longitudinal positions (n,)
after each step. :class:`LinearStepper` is the exact ZOH of the linear model;
:class:`NonlinearStepper` integrates the nonlinear model of model.md with
CVODES (:mod:`hsc_verify.plant.nonlinear`; CasADi is imported only when one
is built).
"""

from __future__ import annotations

import itertools
import math
from typing import TYPE_CHECKING, Protocol

import numpy as np

from ..params import Impedances, PlantParams
from ..plant.linear import NU, NX, LinearPlant

if TYPE_CHECKING:
    import casadi as ca

    from ..plant.discrete import DiscretePlant

__all__ = ["LinearStepper", "NonlinearStepper", "Stepper"]

#: States of the nonlinear model: the NX lateral ones and the position X.
_NX9 = NX + 1
#: Number of intents (theta_H, theta_A) and of disturbance inputs (tau_V, F_w).
_NI = 2
_ND = NU - _NI


def _check_input(u: np.ndarray) -> np.ndarray:
    """u flattened to floats: the intents (2,) or all NU inputs; anything else raises."""
    u = np.asarray(u, float).ravel()
    if u.size not in (_NI, NU):
        raise ValueError(f"u: {u.size} values, must be the {_NI} intents [theta_H, theta_A] "
                         f"or all {NU} inputs [theta_H, theta_A, tau_V, F_w]")
    return u


def _full_input(u: np.ndarray) -> np.ndarray:
    """The NU-vector [theta_H, theta_A, tau_V, F_w] from the intents (2,) or a full (NU,)."""
    u = _check_input(u)
    return np.concatenate([u, np.zeros(_ND)]) if u.size == _NI else u


def _check_disturbance(d: np.ndarray, n: int) -> np.ndarray:
    """d as an (n, 2) float array of per-step [tau_V (N m), F_w (N)]."""
    d = np.asarray(d, float)
    if d.shape != (n, _ND):
        raise ValueError(f"d: shape {d.shape}, must be (n, {_ND}) = ({n}, {_ND}) "
                         "per-step [tau_V, F_w]")
    return d


def _runs(d: np.ndarray) -> list[tuple[int, int]]:
    """Maximal runs [k, j) of equal rows of d (n, m)."""
    cuts = np.flatnonzero(np.any(d[1:] != d[:-1], axis=1)) + 1
    edges = [0, *cuts.tolist(), d.shape[0]]
    return list(itertools.pairwise(edges))


class Stepper(Protocol):
    """A plant the closed loop can step with inputs held over a block of steps."""

    def reset(self, x0: np.ndarray | None = None) -> tuple[np.ndarray, float]:
        """Restart; return the lateral state (NX,) and the position X, m."""
        ...

    def advance(self, u: np.ndarray, n: int, d: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray]:
        """Hold u for n steps; return the states (n, NX) and positions (n,) after each.

        u is [theta_H, theta_A] (rad) or all NU inputs; d, if given, the (n, 2)
        per-step disturbance [tau_V (N m), F_w (N)] (added to u's tau_V, F_w).
        """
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
    discrete
        ``plant.discrete(sim_dt)`` when already computed (the Setup keeps it,
        so that a run does not repeat the matrix exponentials).
    """

    def __init__(self, plant: LinearPlant, sim_dt: float, n_block: int,
                 discrete: DiscretePlant | None = None) -> None:
        self.v_x, self.sim_dt, self.n_block = plant.params.v_x, sim_dt, n_block
        self._dp = plant.discrete(sim_dt) if discrete is None else discrete
        P, Q = self._dp.held(n_block)
        self._P = P.reshape(n_block * NX, NX)
        self._Q = Q.reshape(n_block * NX, NU)
        self._W: np.ndarray | None = None  # built on first use: (n_block NX, 2 n_block)
        self.x = np.zeros(NX)
        self.X = 0.0

    def reset(self, x0: np.ndarray | None = None) -> tuple[np.ndarray, float]:
        """Restart at X = 0 from rest, or from the lateral state ``x0`` (NX,)."""
        self.x = np.zeros(NX) if x0 is None else np.array(x0, dtype=float).reshape(NX)
        self.X = 0.0
        return self.x, self.X

    def block_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """(P, Q) with the block's stacked states = P x + Q [theta_H, theta_A] (no disturbance).

        P is (n_block NX, NX), Q (n_block NX, 2); rows k NX .. (k+1) NX - 1 are the
        state after step k + 1. Add :meth:`disturbance_matrix` @ d.ravel() for a
        per-step disturbance d.
        """
        return self._P, self._Q[:, :_NI]

    def disturbance_matrix(self) -> np.ndarray:
        """W (n_block NX, 2 n_block): the stacked states' response to a per-step disturbance.

        For d (n_block, 2) = [tau_V (N m), F_w (N)] held over step k only, the
        block's stacked states are ``P x + Q u + W @ d.ravel()`` (exact ZOH):
        the state after step k + 1 gains sum_{i <= k} Ad^(k-i) Bd_w d_i, with
        Bd_w the (tau_V, F_w) columns of the one-step ZOH input matrix.
        """
        if self._W is None:
            n, Ad = self.n_block, self._dp.Ad
            G = np.empty((n, NX, _ND))  # G[j] = Ad^j Bd_w
            G[0] = self._dp.Bd[:, _NI:]
            for j in range(1, n):
                G[j] = Ad @ G[j - 1]
            W = np.zeros((n, NX, n, _ND))
            for k in range(n):
                for i in range(k + 1):
                    W[k, :, i, :] = G[k - i]
            self._W = W.reshape(n * NX, n * _ND)
        return self._W

    def advance(self, u: np.ndarray, n: int, d: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray]:
        """Hold u for n plant steps (n = n_block) with an optional per-step disturbance.

        Parameters
        ----------
        u
            The intents [theta_H, theta_A] (rad), or all NU inputs [theta_H,
            theta_A, tau_V, F_w] (rad, rad, N m, N) held over the block.
        n
            Steps; must equal ``n_block``.
        d
            (n, 2) per-step [tau_V (N m), F_w (N)], step k's held over step k
            only (added to u's); None for none.

        Returns
        -------
        xs : ndarray (n, NX)
            Lateral states after each step.
        Xs : ndarray (n,)
            Longitudinal position after each step, m (X advances at v_x).
        """
        if n != self.n_block:
            raise ValueError(f"n = {n}: this stepper advances blocks of {self.n_block}")
        u = _check_input(u)
        xs = self._P @ self.x + (self._Q[:, :_NI] if u.size == _NI else self._Q) @ u
        if d is not None:
            xs = xs + self.disturbance_matrix() @ _check_disturbance(d, n).ravel()
        xs = xs.reshape(n, NX)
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

    def advance(self, u: np.ndarray, n: int, d: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray]:
        """Hold u for n steps of ``sim_dt`` with an optional per-step disturbance.

        Parameters
        ----------
        u
            The intents [theta_H, theta_A] (rad), or all NU inputs [theta_H,
            theta_A, tau_V, F_w] (rad, rad, N m, N) held over the n steps.
        n
            Steps (>= 1).
        d
            (n, 2) per-step [tau_V (N m), F_w (N)] added to u's, constant over
            each step; None for none. The block is integrated in runs of equal
            rows of d (CVODES restarts where the input jumps); with d None or
            constant it is one integration.

        Returns
        -------
        xs : ndarray (n, NX)
            Lateral states after each step.
        Xs : ndarray (n,)
            Longitudinal position after each step, m.
        """
        if int(n) != n or n < 1:
            raise ValueError(f"n = {n}: must be a positive integer number of steps")
        n = int(n)
        u = _full_input(u)
        if d is None:
            traj = np.array(self._integrator(n)(x0=self._x9, p=u)["xf"]).T  # (n, NX + 1)
        else:
            d = _check_disturbance(d, n)
            traj = np.empty((n, _NX9))
            x9 = self._x9
            for k, j in _runs(d):
                uk = u.copy()
                uk[_NI:] += d[k]
                traj[k:j] = np.array(self._integrator(j - k)(x0=x9, p=uk)["xf"]).T
                x9 = traj[j - 1]
        self._x9 = traj[-1].copy()
        return traj[:, :NX], traj[:, NX].copy()
