"""The ``robust`` policy (adaptation.md): infer while the model explains the driver, a
model-free fallback when it does not.

At each decision the intent filter with model confidence
(:mod:`hsc_verify.estimate.confidence`) assimilates the window. While the
model confidence c = P(beta = 1 | data) is at least ``adapt.robust_threshold``
the policy does what ``infer`` does (w_AR = the point estimate of w_HR); below
it, the filter's w_HR is not to be trusted and the fallback
(``adapt.robust_fallback``, a :class:`Fallback`) decides:

- ``hold``: keep the weight in force (do not act on a model that does not
  explain the driver);
- ``bisection``: the model-free torque-sign step of the bisection policy,
  whose interval is kept up to date at every decision;
- ``yield``: move w_AR by ``YIELD_STEP`` toward the side the driver's torque
  pulls (tau_T > 0: the driver wants a smaller w_AR), when that torque
  exceeds the bisection's threshold.

Deployable: it reads only what the automation measures and did. Which
fallback is the default is decided by the population study's validation
split (the closing note of issue 22's first stop gives the comparison).
"""

from __future__ import annotations

from dataclasses import replace
from enum import StrEnum

import numpy as np

from ..config import Config
from ..estimate.intent import IntentEstimate
from ..estimate.settings import IntentSettings
from ..sim.observer import Decision, DecisionContext
from .belief import WindowBelief
from .policies import BisectionPolicy

__all__ = ["YIELD_STEP", "Fallback", "RobustPolicy"]

#: The w_AR step of the ``yield`` fallback per decision.
YIELD_STEP = 0.2


class Fallback(StrEnum):
    """``adapt.robust_fallback``: what ``robust`` does when the model does not explain
    the driver (its value is the key's)."""

    HOLD = "hold"
    BISECTION = "bisection"
    YIELD = "yield"


class RobustPolicy:
    """The ``robust`` policy (module docstring).

    Parameters
    ----------
    settings
        The intent filter's settings; model confidence is switched on (and
        pruning off: the stubborn mixing keeps every hypothesis).
    fallback
        What to do below the threshold.
    threshold
        The model confidence below which the fallback decides, in [0, 1].
    """

    name = "robust"

    def __init__(self, settings: IntentSettings | None = None,
                 fallback: Fallback | str = Fallback.HOLD, threshold: float = 0.5) -> None:
        s = IntentSettings() if settings is None else settings
        self.belief = WindowBelief(replace(s, confidence=True, prune_nats=None))
        self.fallback = Fallback(fallback)
        self.threshold = float(threshold)
        self._bisect = BisectionPolicy()
        self.decisions: list[tuple[int, float, bool]] = []

    @classmethod
    def from_config(cls, cfg: Config) -> RobustPolicy:
        """The policy of ``estimation.*``, ``adapt.robust_fallback``, ``adapt.robust_threshold``."""
        return cls(IntentSettings.from_config(cfg), cfg["adapt.robust_fallback"],
                   cfg["adapt.robust_threshold"])

    @property
    def settings(self) -> IntentSettings:
        """The intent filter's settings (confidence on)."""
        return self.belief.settings

    @property
    def estimate(self) -> IntentEstimate | None:
        """The last decision's estimate, with its model confidence (None before the first)."""
        return self.belief.estimate

    def reset(self) -> None:
        """Back to the uniform prior and the bisection's [0, 1]."""
        self.belief.reset()
        self._bisect.reset()
        self.decisions = []

    def decide(self, k: int, ctx: DecisionContext) -> Decision:
        """Infer while the model is trusted, else the fallback (module docstring)."""
        win = ctx.window
        if win.k0 == 0:
            self.decisions = []
        est = self.belief.update(win, ctx.setup)
        stepped = self._bisect.decide(k, ctx)  # the model-free step, every decision
        point = est.point(self.settings.point)
        trusted = est.confidence is not None and est.confidence >= self.threshold
        if trusted:
            w = point
        elif self.fallback is Fallback.HOLD:
            w = float(ctx.w_AR)
        elif self.fallback is Fallback.BISECTION:
            w = stepped
        else:
            tau = float(np.mean(np.asarray(ctx.tau_T, dtype=float)[-self._bisect.n_last:]))
            w = float(ctx.w_AR)
            if abs(tau) > self._bisect.threshold:
                w = float(np.clip(w - np.sign(tau) * YIELD_STEP, 0.0, 1.0))
        self.decisions.append((k, w, trusted))
        return Decision(w, w_HR_belief=point, estimate=est)
