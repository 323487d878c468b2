"""The paths each agent plans with at every update of a run: the run's path schedule.

At update j each agent's game needs the paths it perceives (conflicts.md):
its path shapes over the prediction points X_j + v_x k dt, zero before it has
detected the obstacle, and from them the path terms of the potential QP's
right-hand side. A :class:`PathSchedule` holds these for one run, per agent
(its :class:`~hsc_verify.scenario.perception.Perception`, its detection
update and position), filled in one of two ways:

- on the linear plant X_j = v_x j dt is known in advance, so every update's
  paths are formed once, when the schedule is built, and shared by every run
  (:meth:`PathSchedule.reset` only restores the detection record);
- on the nonlinear plant X_j is the integrated position, so each update's
  paths are formed when the loop reaches it (:meth:`PathSchedule.at_update`).

When both agents perceive the scenario as it is (the default) the schedule
keeps one shared path shape per update, the single-game loop of game.md.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..scenario.obstacle import path_shape

if TYPE_CHECKING:
    from collections.abc import Callable

    from .setup import Setup

__all__ = ["PathSchedule", "PathView"]


@dataclass(frozen=True, slots=True)
class PathView:
    """The paths one game of a window is played with (see :meth:`PathSchedule.view`).

    Attributes
    ----------
    b_amplitude
        The amplitude multiplying each entry of b's path term, m (scalar or (2 N_c,)).
    SG
        The path terms of b of every update (M, 2 N_c).
    left_paths
        ``left_paths(rows)``: the left paths r_L of updates ``rows`` for the costs, m.
    """

    b_amplitude: float | np.ndarray
    SG: np.ndarray
    left_paths: Callable[[slice], np.ndarray]

    def left_paths_at(self, j: int) -> np.ndarray:
        """Update j's left paths r_L, m."""
        return self.left_paths(slice(j, j + 1))[0]


class PathSchedule:
    """Each agent's paths at every update of a run (module docstring).

    Parameters
    ----------
    setup
        The mode's model (its scenario, perceptions, game and timing).
    in_advance
        True on the linear plant: every update's paths are formed now, from
        X_j = v_x j dt.

    Attributes
    ----------
    perceived
        Some agent plans with paths other than the scenario's (conflicts.md).
    delays
        (human, automation) actuation delays in updates.
    amplitudes
        (2,) each agent's path amplitude A_i, m.
    b_amplitude
        The amplitude multiplying each entry of b's path term, m: the shared
        offset (a scalar), or (2 N_c,) each agent's own.
    shapes
        Path shapes of every update: (M, N_p) shared, or (M, 2, N_p) per agent.
    SG
        The path terms of b of every update (M, 2 N_c) (times ``b_amplitude``
        and the weights' coefficient): [sigma_H' G_H, sigma_A' G_A].
    SG_automation
        The automation's picture of both agents' path terms (M, 2 N_c), the
        one its intent filter replays (``SG`` when nothing is perceived apart).
    detect_update, detect_X
        Per agent, the update and position (m) at which it detected the
        obstacle, None before (0 and 0.0 when nothing is perceived apart).
    """

    def __init__(self, setup: Setup, in_advance: bool) -> None:
        mpc, sc = setup.mpc, setup.scenario
        self._setup = setup
        self._kpred = setup.prediction_X
        self._perc = setup.perceptions
        self.n_updates = setup.n_steps // mpc.steps_per_update
        self.perceived = not all(p.is_true for p in self._perc)
        self.delays = tuple(p.delay_updates(mpc.dt) for p in self._perc)
        self.amplitudes = np.array([p.amplitude(sc) for p in self._perc])
        self.b_amplitude: float | np.ndarray = (
            np.repeat(self.amplitudes, mpc.n_control) if self.perceived else sc.offset)
        self._in_advance = in_advance
        if in_advance:
            self._advance_paths(setup)
        self.reset()

    @property
    def in_advance(self) -> bool:
        """True when every update's paths were formed when the schedule was built."""
        return self._in_advance

    def _advance_paths(self, setup: Setup) -> None:
        """Every update's paths from X_j known in advance (the linear plant)."""
        mpc, M = setup.mpc, self.n_updates
        Xu = setup.params.v_x * mpc.sim_dt * mpc.steps_per_update * np.arange(M)
        if self.perceived:
            X_upd = setup.params.v_x * np.arange(M) * mpc.dt  # conflicts.md: v_x j dt
            det = tuple(p.detection_update(setup.scenario, X_upd) for p in self._perc)
            seen = np.column_stack([np.arange(M) >= (M if d is None else d) for d in det])
            self._known = self._perceived_paths(Xu, seen)
            self._det0 = det
            self._detX0 = tuple(None if d is None else float(X_upd[d]) for d in det)
        else:
            Sig = path_shape(setup.scenario, Xu[:, None] + self._kpred[None, :])
            self._known = (Sig, Sig @ setup.game.G, None)

    def reset(self) -> None:
        """Start a run: the paths known in advance, or empty rows to be filled."""
        M, s = self.n_updates, self._setup
        if self._in_advance:
            self.shapes, self.SG, SGa = self._known
            self.SG_automation = self.SG if SGa is None else SGa
            if self.perceived:
                self.detect_update, self.detect_X = list(self._det0), list(self._detX0)
        else:
            nc, Np = s.mpc.n_control, s.mpc.n_predict
            self.shapes = np.empty((M, 2, Np) if self.perceived else (M, Np))
            self.SG = np.empty((M, 2 * nc))
            self.SG_automation = np.empty((M, 2 * nc)) if self.perceived else self.SG
            if self.perceived:
                self.detect_update, self.detect_X = [None, None], [None, None]
        if not self.perceived:
            self.detect_update, self.detect_X = [0, 0], [0.0, 0.0]

    def _perceived_paths(self, X_rows: np.ndarray, seen: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Each agent's paths at updates at positions X_rows (K,), m (conflicts.md).

        ``seen`` (K, 2) says whether each agent has detected the obstacle.
        Returns the path shapes (K, 2, N_p) (zero before detection), the path
        terms of b (K, 2 N_c) and the automation's picture of both agents'
        terms s_A sigma_A' G (K, 2 N_c).
        """
        s = self._setup
        sc, G, nc = s.scenario, s.game.G, s.mpc.n_control
        Sig = np.empty((X_rows.shape[0], 2, s.mpc.n_predict))
        for i, p in enumerate(self._perc):
            Sig[:, i] = p.shape(sc, X_rows[:, None] + self._kpred[None, :])
            Sig[~seen[:, i], i] = 0.0
        SG_H, SG_A = Sig[:, 0] @ G, Sig[:, 1] @ G
        SG = np.hstack([SG_H[:, :nc], SG_A[:, nc:]])
        return Sig, SG, self._perc[1].offset_scale * SG_A

    def at_update(self, j: int, X: float) -> None:
        """Form update j's paths at the integrated position X, m (the nonlinear plant)."""
        s = self._setup
        if not self.perceived:
            self.shapes[j] = path_shape(s.scenario, X + self._kpred)
            self.SG[j] = self.shapes[j] @ s.game.G
            return
        det, detX = self.detect_update, self.detect_X
        for i, p in enumerate(self._perc):
            if det[i] is None and p.sees(s.scenario, X):
                det[i], detX[i] = j, float(X)
        seen = np.array([[d is not None for d in det]])
        Sig, SG, SGa = self._perceived_paths(np.array([X]), seen)
        self.shapes[j], self.SG[j], self.SG_automation[j] = Sig[0], SG[0], SGa[0]

    def left_paths(self, rows: slice) -> np.ndarray:
        """The left paths r_L of updates ``rows`` for the costs, m: (K, N_p) or (K, 2, N_p)."""
        if self.perceived:
            return self.shapes[rows] * self.amplitudes[None, :, None]
        return self._setup.scenario.offset * self.shapes[rows]

    def left_paths_at(self, j: int) -> np.ndarray:
        """Update j's left paths r_L, m (see :meth:`left_paths`)."""
        return self.left_paths(slice(j, j + 1))[0]

    def view(self, automation_only: bool = False) -> PathView:
        """The paths of a game: each agent its own picture (the driver's game, and the
        automation's game against a game driver), or -- ``automation_only`` -- both
        players of the game seeing the automation's picture (its game against a
        driver that plays none, drivers.md). Take it after :meth:`reset`."""
        if not automation_only or not self.perceived:
            return PathView(self.b_amplitude, self.SG, self.left_paths)
        A = float(self.amplitudes[1])
        return PathView(self._setup.scenario.offset, self.SG_automation,
                        lambda rows: A * self.shapes[rows, 1])
