"""The ``robust`` policy (adaptation.md): infer while the model explains the driver, a
model-free fallback when it does not.

At each decision the intent filter with model confidence
(:mod:`hsc_verify.estimate.confidence`) assimilates the window. While the
model confidence c = P(beta = 1 | data) is at least ``adapt.robust_threshold``
the policy does what ``infer`` does: w_AR = the point estimate of w_HR given
that the model explains the driver (beta = 1;
:attr:`~hsc_verify.estimate.intent.IntentEstimate.given_model`, which in the
matched case is the plain filter's to a few 1e-3: robust is within 0.3 % of
infer on the standard case set), kept out of the middle band
(0.5 - ``adapt.robust_margin``, 0.5 + margin) where a weight steers at the
obstacle (a driver who has not seen the obstacle yet drives straight, which
the model explains as w_HR = 0.5 with full confidence). Below it, the
filter's w_HR is not to be trusted and the fallback (``adapt.robust_fallback``,
a :class:`Fallback`) decides:

- ``mirror`` (the default): yield to the driver's side once. A decision
  *pulls across* when the mean tau_T over the last 50 plant steps exceeds the
  bisection's 0.05 N m and points across w = 0.5 (tau_T > 0 with
  w_AR > 0.5, or tau_T < 0 with w_AR < 0.5: the driver wants the other side
  of the obstacle). When ``adapt.robust_persist`` consecutive decisions pull
  across, none weaker than the one before by more than :data:`DECAY` (a
  decaying pull is a timing conflict: a driver who wants the same side later,
  whose own swerve is coming), w_AR becomes its mirror 1 - w_AR moved
  ``adapt.robust_beyond`` further from 0.5 (the same commitment to a side, on
  the driver's, with a margin: where the collision band ends depends on the
  driver) and stays there for the rest of the run, whatever the filter says
  later; otherwise the weight in force is held. Why: the collisions of the
  population are in the middle of [0, 1] (a weight near 0.5 steers at the
  obstacle), and both ``infer`` against a driver it cannot explain and the
  stepping fallbacks (``bisection``, ``yield``) spend decisions there; one
  jump across the middle and no return avoids them. Note that where
  w_AR0 = 1 - w_HR (the standard cases, the default population) the mirror is
  the driver's own weight;
- ``hold``: keep the weight in force (do not act on a model that does not
  explain the driver);
- ``bisection``: the model-free torque-sign step of the bisection policy,
  whose interval is kept up to date at every decision;
- ``yield``: move w_AR by ``YIELD_STEP`` toward the side the driver's torque
  pulls (tau_T > 0: the driver wants a smaller w_AR), when that torque
  exceeds the bisection's threshold.

Deployable: it reads only what the automation measures and did. Which
fallback is the default is decided by the population study's validation
split: :data:`hsc_verify.reports.population.FALLBACK_DESIGNS`, which ``reproduce``
runs into ``population/fallbacks/``.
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

__all__ = ["DECAY", "ROBUST_FIELDS", "YIELD_STEP", "Fallback", "RobustPolicy", "across"]

#: The w_AR step of the ``yield`` fallback per decision.
YIELD_STEP = 0.2
#: N m: a pull across weaker than the decision before's by more than this is decaying.
DECAY = 0.1
#: The policy's parameters beside the filter's settings, each read from ``adapt.robust_<name>``
#: (:meth:`RobustPolicy.from_config`) and kept by name in a format-3 DDPG checkpoint.
ROBUST_FIELDS: tuple[str, ...] = ("fallback", "threshold", "margin", "persist", "beyond")


def across(est: IntentEstimate, w: float) -> float:
    """The belief's probability that w_HR lies on the other side of 0.5 from ``w``."""
    h, p = est.hypotheses, est.posterior
    return float(p[h > 0.5].sum() if w < 0.5 else p[h < 0.5].sum())


class Fallback(StrEnum):
    """``adapt.robust_fallback``: what ``robust`` does when the model does not explain
    the driver (its value is the key's)."""

    MIRROR = "mirror"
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
    margin
        Half-width of the middle band a trusted estimate is kept out of, in [0, 0.5).
    persist
        ``mirror``: consecutive decisions that must pull across (>= 1).
    beyond
        ``mirror``: how much further from 0.5 than the mirror the yield goes, in [0, 0.5].
    """

    name = "robust"

    def __init__(self, settings: IntentSettings | None = None,
                 fallback: Fallback | str = Fallback.MIRROR, threshold: float = 0.5,
                 margin: float = 0.0, persist: int = 1, beyond: float = 0.0) -> None:
        s = IntentSettings() if settings is None else settings
        self.belief = WindowBelief(replace(s, confidence=True, prune_nats=None))
        self.fallback = Fallback(fallback)
        self.threshold = float(threshold)
        if not 0.0 <= margin < 0.5:
            raise ValueError(f"margin = {margin}: must lie in [0, 0.5)")
        self.margin = float(margin)
        if not (isinstance(persist, int) and persist >= 1):
            raise ValueError(f"persist = {persist}: must be an integer >= 1")
        if not 0.0 <= beyond <= 0.5:
            raise ValueError(f"beyond = {beyond}: must lie in [0, 0.5]")
        self.persist, self.beyond = persist, float(beyond)
        self._run, self._prev = 0, 0.0
        self._bisect = BisectionPolicy()
        self.decisions: list[tuple[int, float, bool]] = []
        self.yielded = False

    @classmethod
    def from_config(cls, cfg: Config) -> RobustPolicy:
        """The policy of ``estimation.*`` and ``adapt.robust_*``."""
        return cls(IntentSettings.from_config(cfg),
                   **{f: cfg[f"adapt.robust_{f}"] for f in ROBUST_FIELDS})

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
        self.yielded = False
        self._run, self._prev = 0, 0.0

    def _outside_middle(self, point: float, w: float, given: IntentEstimate) -> float:
        """The trusted point, kept out of (0.5 - margin, 0.5 + margin), where a weight
        steers at the obstacle: inside it, the band's far edge when the belief puts most
        of its mass across 0.5 from the weight in force, else its near edge (a belief
        balanced about 0.5 says "straight", which is no reason to cross)."""
        lo, hi = 0.5 - self.margin, 0.5 + self.margin
        if not lo < point < hi:
            return point
        near_lo = w < 0.5 or (w == 0.5 and point < 0.5)
        if across(given, w) > 0.5:
            near_lo = not near_lo
        return lo if near_lo else hi

    def _count_pulls(self, across_pull: bool, tau: float) -> None:
        """Consecutive decisions pulling across, a decaying pull starting the count anew."""
        if across_pull and self._run >= 1 and abs(tau) < abs(self._prev) - DECAY:
            self._run = 0
        self._run = self._run + 1 if across_pull else 0
        self._prev = tau

    def decide(self, k: int, ctx: DecisionContext) -> Decision:
        """Infer while the model is trusted, else the fallback (module docstring)."""
        win = ctx.window
        if win.k0 == 0:
            self.decisions, self.yielded, self._run, self._prev = [], False, 0, 0.0
        est = self.belief.update(win, ctx.setup)
        stepped = self._bisect.decide(k, ctx)  # the model-free step, every decision
        given = est.given_model if est.given_model is not None else est
        point = given.point(self.settings.point)
        trusted = est.confidence is not None and est.confidence >= self.threshold
        w = float(ctx.w_AR)
        tau = float(np.mean(np.asarray(ctx.tau_T, dtype=float)[-self._bisect.n_last:]))
        pulls = abs(tau) > self._bisect.threshold
        self._count_pulls(pulls and (tau > 0) == (w > 0.5) and w != 0.5, tau)
        if self.yielded:  # mirror: once across, never back
            pass
        elif trusted:
            w = self._outside_middle(point, w, given)
        elif self.fallback is Fallback.MIRROR:
            if self._run >= self.persist:
                m = 1.0 - w
                w, self.yielded = m + (self.beyond if m > 0.5 else -self.beyond), True
                w = float(np.clip(w, 0.0, 1.0))
        elif self.fallback is Fallback.BISECTION:
            w = stepped
        elif self.fallback is Fallback.YIELD and pulls:
            w = float(np.clip(w - np.sign(tau) * YIELD_STEP, 0.0, 1.0))
        self.decisions.append((k, w, trusted))
        return Decision(w, w_HR_belief=point, estimate=est)
