"""What a closed-loop run gives: time histories, windows and the metrics of game.md.

Time-major arrays throughout: samples k = 1..N after each plant step; updates
j = 0..M - 1 at plant steps k = j * steps_per_update.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ..params import Weights
from ..plant.linear import IY
from ..scenario.obstacle import clearance_metrics, preferred_path

if TYPE_CHECKING:
    from .setup import Setup

__all__ = ["RunResult", "Window", "finite_or_none", "metrics"]


@dataclass
class RunResult:
    """Time histories and metrics of one closed-loop run (time-major).

    Attributes
    ----------
    t
        (N,) sample times, s.
    x
        (N, NX) lateral states.
    X
        (N,) longitudinal positions, m.
    tau_T
        (N,) torque-sensor readings, N m.
    intents
        (N, 2) held intents theta_H, theta_A, rad.
    t_update
        (M,) update times, s.
    J
        (M, 2) equilibrium costs J_H*, J_A*.
    kkt, gap
        (M,) KKT natural residual (rad) and Nash gap of each update (NaN
        when the run was not certified).
    residual
        (M,) the solver's own residual.
    solve_time
        (M,) s.
    U
        (M, 2 N_c) the solutions, rad.
    w_AR
        (M,) automation weight in force at each update.
    metrics
        The metrics of :func:`metrics`.
    """

    t: np.ndarray
    x: np.ndarray
    X: np.ndarray
    tau_T: np.ndarray
    intents: np.ndarray
    t_update: np.ndarray
    J: np.ndarray
    kkt: np.ndarray
    gap: np.ndarray
    residual: np.ndarray
    solve_time: np.ndarray
    U: np.ndarray
    w_AR: np.ndarray
    metrics: dict[str, Any] = field(default_factory=dict)

    @property
    def y(self) -> np.ndarray:
        """(N,) lateral position, m."""
        return self.x[:, IY]


@dataclass(frozen=True)
class Window:
    """The samples and updates of one window of plant steps [k0, k1).

    Attributes
    ----------
    k0, k1
        First plant step of the window and the step after its last.
    x
        (k1 - k0, NX) states after plant steps k0 + 1..k1.
    tau_T
        (k1 - k0,) torque-sensor readings K_T (theta_SW - theta_S), N m.
    J
        (n_updates, 2) equilibrium costs J_H*, J_A* of the window's updates.
    w_AR
        The automation's weight in force during the window.
    """

    k0: int
    k1: int
    x: np.ndarray
    tau_T: np.ndarray
    J: np.ndarray
    w_AR: float


def metrics(setup: Setup, r: RunResult, w_H: Weights) -> dict[str, Any]:
    """The metrics of game.md and adaptation.md for a finished run.

    Parameters
    ----------
    setup
        The mode's model the run used.
    r
        The run (its ``metrics`` are not read).
    w_H
        The human's weights (for the human's preferred path).
    """
    sc = setup.scenario
    m: dict[str, Any] = dict(clearance_metrics(sc, r.X, r.y))
    tau = r.tau_T
    m["max_abs_tau_t"] = float(np.max(np.abs(tau)))
    m["rms_tau_t"] = float(np.sqrt(np.mean(tau**2)))
    mj = r.J.mean(axis=0)
    m["mean_J_H"], m["mean_J_A"] = float(mj[0]), float(mj[1])
    m["mean_J_coop"] = float((mj[0] + mj[1]) / 2)
    m["mean_J_comp"] = float((mj[0] - mj[1]) / 2)
    m["max_kkt_residual"] = _nanmax(r.kkt)
    m["max_nash_gap"] = _nanmax(r.gap)
    m["final_w_AR"] = float(r.w_AR[-1])
    m["int_abs_tau_t"] = float(np.sum(np.abs(tau)) * setup.mpc.sim_dt)
    rbar = preferred_path(sc, r.X, w_H.w_R, w_H.w_L)
    m["rms_lat_err_human"] = float(np.sqrt(np.mean((r.y - rbar) ** 2)))
    return m


def _nanmax(a: np.ndarray) -> float | None:
    if a.size == 0 or np.all(np.isnan(a)):
        return None
    return float(np.nanmax(a))


def finite_or_none(v: Any) -> Any:
    """JSON-safe number: non-finite floats become None (never a silent NaN)."""
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v
