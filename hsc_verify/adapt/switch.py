"""The ``switch`` reference and the hindsight switch made of it (adaptation.md, drivers.md).

:class:`SwitchPolicy` sets w_AR = c at the first decision and holds it: "what
if the automation had moved to c at once". It is a reference, not an
adapter (c is chosen from outside).

:func:`hindsight_switch` is the yardstick of drivers.md for any driver: the
best of the 22 switch runs from the same w_AR0 with c in {w_HR} and the grid
{0, 0.05, ..., 1} (w_HR the driver's path weight, so c = w_HR is the
clairvoyant reference), best meaning the smallest integral of |tau_T| among
the collision-free runs. It reads the driver only through runs, so it exists
for every family; a driver for which no candidate is collision-free is not
ranked. It is not deployable (it knows every run's outcome).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..sim.observer import Decision, DecisionContext
from ..sim.result import RunResult

__all__ = ["HINDSIGHT_GRID", "FirstDecision", "HindsightSwitch", "SwitchPolicy",
           "hindsight_switch"]

#: The grid of switch targets beside w_HR: 0, 0.05, ..., 1 (21 values).
HINDSIGHT_GRID: tuple[float, ...] = tuple(round(0.05 * i, 2) for i in range(21))


class FirstDecision:
    """A policy that acts once, at the first decision of a run, then holds w_AR.

    Subclasses give :meth:`first` (the decision); a window starting at plant
    step 0 starts a new run.
    """

    def reset(self) -> None:
        """Before the first decision."""
        self._decided = False

    def first(self, ctx: DecisionContext) -> Decision:
        """The first decision of a run."""
        raise NotImplementedError

    def decide(self, k: int, ctx: DecisionContext) -> Decision:
        """:meth:`first` at the first decision of a run, then the weight in force."""
        win = ctx.window
        if win is not None and win.k0 == 0:
            self.reset()
        if self._decided:
            return Decision(float(ctx.w_AR))
        self._decided = True
        return self.first(ctx)


class SwitchPolicy(FirstDecision):
    """w_AR = ``c`` at the first decision, then unchanged (``adapt.switch_to``).

    Parameters
    ----------
    c
        The weight switched to, in [0, 1].

    Raises
    ------
    ValueError
        When ``c`` is not in [0, 1].
    """

    name = "switch"

    def __init__(self, c: float) -> None:
        if not 0.0 <= c <= 1.0:  # NaN fails too
            raise ValueError(f"switch_to = {c}: must lie in [0, 1]")
        self.c = float(c)
        self.reset()

    def first(self, ctx: DecisionContext) -> Decision:
        """w_AR = c."""
        return Decision(self.c)


@dataclass(frozen=True)
class HindsightSwitch:
    """The hindsight switch of one driver (module docstring).

    Attributes
    ----------
    w_HR
        The driver's path weight.
    targets
        The 22 candidates c: w_HR first, then :data:`HINDSIGHT_GRID`.
    int_abs_tau
        Each candidate run's integral of |tau_T| dt, N m s.
    collision
        Each candidate run's collision flag.
    """

    w_HR: float
    targets: np.ndarray
    int_abs_tau: np.ndarray
    collision: np.ndarray

    @property
    def ranked(self) -> bool:
        """True when some candidate is collision-free (the driver can be ranked)."""
        return bool((~self.collision).any())

    @property
    def best(self) -> int | None:
        """Index of the best candidate (smallest integral among the collision-free; the
        first of equals), or None when not ranked."""
        if not self.ranked:
            return None
        cost = np.where(self.collision, np.inf, self.int_abs_tau)
        return int(np.argmin(cost))

    @property
    def c(self) -> float | None:
        """The best switch target, or None."""
        b = self.best
        return None if b is None else float(self.targets[b])

    @property
    def value(self) -> float | None:
        """The best candidate's integral of |tau_T| dt, N m s (the yardstick), or None."""
        b = self.best
        return None if b is None else float(self.int_abs_tau[b])

    def ratio(self, int_abs_tau: float) -> float | None:
        """A policy's integral as a ratio to the yardstick (None when not ranked)."""
        v = self.value
        return None if v is None else float(int_abs_tau) / v

    def avoidable(self, collision: bool) -> bool:
        """Whether a policy's collision is avoidable: the hindsight switch avoids it."""
        return bool(collision) and self.ranked


def hindsight_switch(run_with: Callable[[SwitchPolicy], RunResult], w_hr: float
                     ) -> HindsightSwitch:
    """The hindsight switch of a driver: 22 switch runs (module docstring).

    Parameters
    ----------
    run_with
        One closed-loop run of the driver from its w_AR0 with the given policy
        (the same driver, mode and start for every call).
    w_hr
        The driver's path weight (the first candidate, the clairvoyant one).
    """
    targets = np.array([float(w_hr), *HINDSIGHT_GRID])
    tau, coll = np.empty(targets.size), np.empty(targets.size, bool)
    for i, c in enumerate(targets):
        m = run_with(SwitchPolicy(float(c))).metrics
        tau[i], coll[i] = m["int_abs_tau_t"], m["collision"]
    return HindsightSwitch(float(w_hr), targets, tau, coll)
