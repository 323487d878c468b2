"""What a closed-loop run gives: time histories, windows and the metrics of game.md.

Time-major arrays throughout: samples k = 1..N after each plant step; updates
j = 0..M - 1 at plant steps k = j * steps_per_update.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

import numpy as np

from ..params import Weights
from ..plant.linear import IY, NX
from ..scenario.obstacle import clearance_metrics, preferred_path

if TYPE_CHECKING:
    from collections.abc import Callable

    from ..game.potential import UpdateData, WeightedGame
    from .observer import Decision
    from .setup import Setup

__all__ = ["CERTIFY_TOLERANCE", "RunResult", "Window", "certification", "certify_grouped",
           "finite_or_none", "metrics", "run_update_data"]

#: A run is *certified* when at every update the Nash gap is at most
#: ``nash_gap_rtol * max(1, |J|)`` (J the larger equilibrium cost of that
#: update) and the KKT natural residual at most ``kkt_atol`` rad; the exact
#: solvers reach ~1e-12, IBR's 5 sweeps and C/GMRES's barrier stop short of it.
CERTIFY_TOLERANCE: Mapping[str, float] = MappingProxyType(
    {"nash_gap_rtol": 1e-6, "kkt_atol": 1e-6})


@dataclass(kw_only=True)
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
    x_hat, theta_H_hat, nees, nis_state, tau_meas
        With an observer (estimation.md; else None): (N, NX) the automation's
        state estimates, (N,) its estimates of the human's intent angle (rad),
        (N,) the NEES of [x, theta_H] against the truth with the filter's
        covariance (9 dof), (N,) the NIS of the 6 measurements, and (N,) the
        torque-sensor readings (N m), after each plant step.
    U_automation
        (M, 2 N_c) the equilibrium of the automation's own game (at x-hat,
        with its belief about the human) whose automation part it applied,
        when it differs from the human's game (an observer or the ``belief``
        game); else None and both moves come from ``U``. ``U`` is then the
        equilibrium of the human's game (true state, true weights), whose
        human part the human applied.
    w_HR_belief
        (M,) the human's w_HR assumed in the automation's game at each update
        (``automation_game = "belief"``; else None).
    games_kkt, games_gap
        (M, 2) the certificates of the two games [human's game, automation's
        game] when there are two (else None); ``kkt`` and ``gap`` are then
        their maxima, so ``gap`` <= tolerance says that each applied move is
        the first move of an equilibrium of its own agent's game. ``J`` then
        holds each agent's equilibrium cost in its own game: J_H* of the
        human's game and J_A* of the automation's game.
    decisions
        (k, Decision) of every policy decision, in order.
    detected_at_X, detect_update
        (human, automation): the position X_j (m) and the index j of the
        update at which each agent first saw the obstacle (conflicts.md), None
        when it never did; (0.0, 0) for an agent that always sees it.
    certified_rows
        The updates whose Nash gap was computed when only some were (the
        nonlinear game's ``nlgame.gap_every``); None: every update. The run's
        certification reads only these rows.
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
    x_hat: np.ndarray | None = None
    theta_H_hat: np.ndarray | None = None
    nees: np.ndarray | None = None
    nis_state: np.ndarray | None = None
    tau_meas: np.ndarray | None = None
    U_automation: np.ndarray | None = None
    w_HR_belief: np.ndarray | None = None
    games_kkt: np.ndarray | None = None
    games_gap: np.ndarray | None = None
    decisions: list[tuple[int, Decision]] = field(default_factory=list)
    detected_at_X: tuple[float | None, float | None] = (0.0, 0.0)
    detect_update: tuple[int | None, int | None] = (0, 0)
    certified_rows: np.ndarray | None = None

    @property
    def y(self) -> np.ndarray:
        """(N,) lateral position, m."""
        return self.x[:, IY]


@dataclass(frozen=True, kw_only=True)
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
    tau_meas
        (k1 - k0,) the automation's torque readings (``tau_T`` itself without
        an observer), N m.
    x_start
        (NX,) what the automation knows of the state at plant step k0: its
        estimate x-hat (the true state without an observer).
    tau_start
        The torque reading at plant step k0 (exact without an observer; at
        k0 = 0 that of ``x_start``), N m.
    SG
        (n, 2 N_c) path terms sigma_j' G of the window's n updates: the
        automation's picture of both agents' paths, s_A sigma_A,j' G, when the
        agents' perceptions differ from the scenario (conflicts.md).
    moves
        (n, 2) applied intents [theta_H, theta_A] of the window's updates, rad.
    w_HR_belief
        The human's w_HR in the automation's game during the window (None:
        complete information).
    """

    k0: int
    k1: int
    x: np.ndarray
    tau_T: np.ndarray
    J: np.ndarray
    w_AR: float
    tau_meas: np.ndarray | None = None
    x_start: np.ndarray | None = None
    tau_start: float = math.nan
    SG: np.ndarray | None = None
    moves: np.ndarray | None = None
    w_HR_belief: float | None = None


def certify_grouped(game_of: Callable[[tuple[float, ...]], WeightedGame], keys: np.ndarray,
                     U: np.ndarray, S: np.ndarray, R: np.ndarray, B: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Costs (M, 2), KKT residuals (M,) and Nash gaps (M,) of M updates.

    Batched per group of updates with equal ``keys`` (M,) or (M, k) (one
    weighted game per group, ``game_of(key)``), in ascending order of the keys;
    U, S, R, B are the candidates, free responses, left paths and right-hand
    sides of :meth:`~hsc_verify.game.potential.WeightedGame.certify_batch`.
    """
    M = U.shape[0]
    J, kkt, gap = np.empty((M, 2)), np.empty(M), np.empty(M)
    uniq, inv = np.unique(np.asarray(keys, float).reshape(M, -1), axis=0, return_inverse=True)
    inv = np.asarray(inv).reshape(-1)
    for g, key in enumerate(uniq):
        rows = np.flatnonzero(inv == g)
        J[rows], kkt[rows], gap[rows] = game_of(tuple(float(v) for v in key)).certify_batch(
            U[rows], S[rows], R[rows], B[rows])
    return J, kkt, gap


def certification(r: RunResult) -> dict[str, Any]:
    """Whether every update of ``r`` is certified (:data:`CERTIFY_TOLERANCE`), and its worst update.

    Returns ``certified`` (None when the run was not certified at all),
    ``certify_tolerance``, ``uncertified_updates`` and the worst update's
    index, time (s), Nash gap and KKT residual (rad). A non-finite gap,
    residual or cost counts as uncertified.
    """
    tol = dict(CERTIFY_TOLERANCE)
    out: dict[str, Any] = {"certified": None, "certify_tolerance": tol}
    if r.gap.size == 0 or np.all(np.isnan(r.gap)):
        return out
    with np.errstate(invalid="ignore", over="ignore"):
        scale = np.maximum(1.0, np.abs(r.J).max(axis=1))
        ratio = np.maximum(r.gap / (tol["nash_gap_rtol"] * scale), r.kkt / tol["kkt_atol"])
    ratio = np.where(np.isfinite(ratio), ratio, np.inf)
    if r.certified_rows is not None:  # only some updates' gaps were computed
        skip = np.ones(ratio.size, bool)
        skip[r.certified_rows] = False
        ratio[skip] = -np.inf
    bad = ratio > 1.0
    j = int(np.argmax(ratio))
    out.update(certified=not bool(bad.any()), uncertified_updates=int(bad.sum()),
               worst_update=j, worst_update_t=float(r.t_update[j]),
               worst_nash_gap=float(r.gap[j]), worst_kkt_residual=float(r.kkt[j]))
    return out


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
    pH = setup.perceptions[0]
    if pH.is_true:
        rbar = preferred_path(sc, r.X, w_H.w_R, w_H.w_L)
    else:  # the human's preferred path as it perceives it: the centre line before detection
        q = w_H.w_R + w_H.w_L
        rbar = np.zeros_like(r.X) if q <= 0 else (
            (w_H.w_L - w_H.w_R) / q * pH.amplitude(sc) * pH.shape(sc, r.X))
        j_det = r.detect_update[0]
        k_det = len(r.X) if j_det is None else j_det * setup.mpc.steps_per_update
        rbar[:k_det] = 0.0
    m["rms_lat_err_human"] = float(np.sqrt(np.mean((r.y - rbar) ** 2)))
    m["detected_at_X_human"], m["detected_at_X_automation"] = r.detected_at_X
    m.update(certification(r))
    if r.x_hat is not None:
        assert r.nees is not None and r.nis_state is not None
        m["mean_nees"] = float(np.mean(r.nees))
        m["mean_nis_state"] = float(np.mean(r.nis_state))
        m["max_abs_y_error"] = float(np.max(np.abs(r.x_hat[:, IY] - r.y)))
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


def run_update_data(setup: Setup, r: RunResult, every: int = 1) -> list[UpdateData]:
    """The game data (state, paths) of every ``every``-th update of a finished run."""
    out = []
    for j in range(0, len(r.t_update), every):
        k = j * setup.mpc.steps_per_update
        if k == 0:
            out.append(setup.update_data(np.zeros(NX), 0.0))
        else:
            out.append(setup.update_data(r.x[k - 1], float(r.X[k - 1])))
    return out
