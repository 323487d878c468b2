"""Per-agent perception of the obstacle (conflicts.md, forms i–iii).

Each agent plans with its own picture of the obstacle: its paths' amplitude
(``offset_scale``), its ramps shifted along the road (``x_shift``), the
distance at which it first sees the obstacle (``detect_distance``) and an
actuation delay (``delay``) that neither game models. The true obstacle, the
collision test and the clearance stay the scenario's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import Config, ConfigError
from .obstacle import Scenario, path_shape

__all__ = ["AGENTS", "Perception", "perceptions"]

#: The two agents, in the order of the game's stacked moves.
AGENTS: tuple[str, str] = ("human", "automation")


@dataclass(frozen=True)
class Perception:
    """One agent's picture of the obstacle (lengths m, delay s).

    Attributes
    ----------
    offset_scale
        Its paths' amplitude A_i = offset_scale * scenario.offset, -.
    x_shift
        Its ramps are sigma(X - x_shift), m (< 0: early, > 0: late).
    detect_distance
        It sees the obstacle once obstacle_x - X_j <= detect_distance at an
        update j (latched), m; None: always.
    delay
        Actuation delay, s (a whole number of game updates).
    """

    offset_scale: float = 1.0
    x_shift: float = 0.0
    detect_distance: float | None = None
    delay: float = 0.0

    @classmethod
    def from_config(cls, cfg: Config, agent: str) -> Perception:
        """The configured perception of ``agent`` (``"human"`` or ``"automation"``)."""
        if agent not in AGENTS:
            raise ValueError(f"agent = {agent!r}: must be 'human' or 'automation'")
        p = f"perception.{agent}."
        return cls(cfg[p + "offset_scale"], cfg[p + "x_shift"], cfg[p + "detect_distance"],
                   cfg[p + "delay"])

    @property
    def is_true(self) -> bool:
        """True when the agent sees the scenario's own paths (scale 1, no shift, always)."""
        return self.offset_scale == 1.0 and self.x_shift == 0.0 and self.detect_distance is None

    def delay_updates(self, dt: float) -> int:
        """d = round(delay / dt) game updates.

        Raises
        ------
        ConfigError
            When the delay is not within 1e-9 of a whole number of ``dt``.
        """
        d = self.delay / dt
        if abs(d - round(d)) > 1e-9 * max(1.0, d):
            raise ConfigError("perception.delay", self.delay,
                              f"must be a whole number of mpc.dt = {dt:g}")
        return round(d)

    def amplitude(self, sc: Scenario) -> float:
        """A_i = offset_scale * scenario.offset, m."""
        return self.offset_scale * sc.offset

    def shape(self, sc: Scenario, X: np.ndarray | float) -> np.ndarray:
        """Its path shape sigma(X - x_shift) in [0, 1] (X in m; before detection too)."""
        X = np.asarray(X, dtype=float)
        return path_shape(sc, X if self.x_shift == 0.0 else X - self.x_shift)

    def sees(self, sc: Scenario, X_j: float) -> bool:
        """Whether an update at position X_j (m) is within the detection distance."""
        return self.detect_distance is None or sc.obstacle_x - X_j <= self.detect_distance

    def detection_update(self, sc: Scenario, X_updates: np.ndarray) -> int | None:
        """The first update index j that sees the obstacle (positions X_j, m); None if none."""
        if self.detect_distance is None:
            return 0
        hit = np.flatnonzero(sc.obstacle_x - np.asarray(X_updates, float) <= self.detect_distance)
        return int(hit[0]) if hit.size else None


def perceptions(cfg: Config) -> tuple[Perception, Perception]:
    """(human, automation) perceptions of ``cfg``."""
    return Perception.from_config(cfg, "human"), Perception.from_config(cfg, "automation")
