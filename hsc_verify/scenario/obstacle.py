"""The obstacle scenario: its parameters, the two mirror paths and the collision geometry."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import ConfigError
from ..settings import Settings

__all__ = ["Scenario", "clearance_metrics", "path_shape", "paths", "preferred_path"]


@dataclass(frozen=True)
class Scenario(Settings, prefix="scenario."):
    """The obstacle scenario of game.md (lengths m, duration s)."""

    offset: float = 3.5
    ramp_up: tuple[float, float] = (20.0, 70.0)
    ramp_down: tuple[float, float] = (110.0, 160.0)
    obstacle_x: float = 90.0
    obstacle_length: float = 4.5
    obstacle_width: float = 1.8
    ego_length: float = 4.5
    ego_width: float = 1.8
    duration: float = 9.0
    name: str = "obstacle"

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.ramp_up[1] > self.ramp_down[0]:
            raise ConfigError("scenario.ramp_down", list(self.ramp_down),
                              "must start at or after the end of scenario.ramp_up")


def _ramp(z: np.ndarray) -> np.ndarray:
    z = np.clip(z, 0.0, 1.0)
    return 0.5 * (1.0 - np.cos(np.pi * z))


def path_shape(sc: Scenario, X: np.ndarray | float) -> np.ndarray:
    """sigma(X) in [0, 1]: cosine ramp up, plateau, cosine ramp down (X in m)."""
    X = np.asarray(X, dtype=float)
    (a0, a1), (b0, b1) = sc.ramp_up, sc.ramp_down
    return _ramp((X - a0) / (a1 - a0)) - _ramp((X - b0) / (b1 - b0))


def paths(sc: Scenario, X: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """(r_R, r_L) at longitudinal positions X, m; r_L = +A sigma (left positive)."""
    s = sc.offset * path_shape(sc, X)
    return -s, s


def preferred_path(sc: Scenario, X: np.ndarray | float, w_R: float, w_L: float) -> np.ndarray:
    """Weighted-mean path (w_R r_R + w_L r_L)/(w_R + w_L), m (0 when both are 0)."""
    q = w_R + w_L
    if q <= 0:
        return np.zeros_like(np.asarray(X, dtype=float))
    return (w_L - w_R) / q * sc.offset * path_shape(sc, X)


def clearance_metrics(sc: Scenario, X: np.ndarray, y: np.ndarray) -> dict[str, float | bool | None]:
    """Collision, clearance and y at the obstacle from sampled X, y (m).

    A collision is a sample with |X - x_obs| <= (L_obs + L_ego)/2 and
    |y| < (W_obs + W_ego)/2; clearance is min |y| - (W_obs + W_ego)/2 over the
    samples alongside the obstacle (``inf`` if none is).

    A run whose samples do not cover the whole obstacle (it starts alongside or
    beyond it, or ends before its far end: a short ``scenario.duration``, an
    obstacle beyond the road) cannot say whether the vehicle would have
    collided: ``passed_obstacle`` is False, ``y_at_obstacle`` is None, and
    ``collision`` is None unless a collision was already seen (True). The
    command line says so in one stderr line.
    """
    half_len = 0.5 * (sc.obstacle_length + sc.ego_length)
    half_w = 0.5 * (sc.obstacle_width + sc.ego_width)
    along = np.abs(X - sc.obstacle_x) <= half_len
    passed = bool(X.size and X[0] < sc.obstacle_x - half_len and X[-1] > sc.obstacle_x + half_len)
    i = int(np.argmin(np.abs(X - sc.obstacle_x)))
    collision: bool | None
    if np.any(along):
        ay = np.abs(y[along])
        clearance = float(np.min(ay) - half_w)
        collision = bool(np.any(ay < half_w))
    else:
        clearance, collision = float("inf"), False
    if not passed and not collision:
        collision = None
    return {"y_at_obstacle": float(y[i]) if passed else None, "min_clearance": clearance,
            "collision": collision, "passed_obstacle": passed}
