"""Road disturbances on the plant (conflicts.md, form iv).

A :class:`Disturbance` is a torque kick-back tau_V on the steering shaft or a
crosswind gust F_w at a lever ahead of the centre of gravity, constant over
each plant step it acts on (so the ZOH linear plant stays exact). It acts on
the plant only; no agent predicts it.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..settings import Settings

__all__ = ["DISTURBANCE_INPUTS", "Disturbance"]

#: The plant inputs a disturbance drives, in this order: N m, N.
DISTURBANCE_INPUTS: tuple[str, str] = ("tau_V", "F_w")


@dataclass(frozen=True)
class Disturbance(Settings, prefix="disturbance."):
    """A road disturbance (conflicts.md).

    Attributes
    ----------
    kind
        ``"none"``, ``"torque"`` (tau_V, N m) or ``"crosswind"`` (F_w, N).
    amplitude
        N m or N.
    start, duration
        Its window, s: plant steps round(start/sim_dt) <= k < round((start + duration)/sim_dt).
    lever
        Crosswind point of action ahead of the CG, m (the plant's F_w input uses it).
    """

    kind: str = "none"
    amplitude: float = 0.0
    start: float = 0.0
    duration: float = 0.0
    lever: float = 0.3

    def steps(self, sim_dt: float) -> tuple[int, int]:
        """The plant steps [k0, k1) it acts on."""
        return round(self.start / sim_dt), round((self.start + self.duration) / sim_dt)

    def active(self, sim_dt: float) -> bool:
        """True when it changes any plant step (kind set, amplitude non-zero, window non-empty)."""
        k0, k1 = self.steps(sim_dt)
        return self.kind != "none" and self.amplitude != 0.0 and k1 > k0

    def inputs(self, n_steps: int, sim_dt: float) -> np.ndarray:
        """(n_steps, 2) the per-step inputs [tau_V (N m), F_w (N)] on steps k = 0..n_steps-1."""
        d = np.zeros((n_steps, 2))
        if self.active(sim_dt):
            k0, k1 = self.steps(sim_dt)
            d[max(k0, 0):max(min(k1, n_steps), 0), 0 if self.kind == "torque" else 1] = \
                self.amplitude
        return d

    def mirrored(self) -> Disturbance:
        """The mirror image under y -> -y: the amplitude negated."""
        return replace(self, amplitude=-self.amplitude)
