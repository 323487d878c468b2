"""The automation's intent-adaptation policies (adaptation.md, estimation.md).

``fixed``, ``rule`` (the paper's eq. 11), ``ddpg`` (the learned actor; a
format-2 checkpoint runs its own intent filter and observes its belief),
``bisection`` (a model-free baseline), ``infer`` (the intent filter's point
estimate of w_HR) and ``clairvoyant`` (the reference that reads the human's
true w_HR: not deployable, labelled so everywhere, :data:`POLICY_LABELS`).

A policy is an object with ``decide(k, ctx)`` and ``reset()``
(:class:`hsc_verify.sim.observer.Policy`); :func:`hsc_verify.sim.engine.run`
calls ``reset`` at the start of a run and ``decide`` every
``adapt.hold_steps`` plant steps (k = 200, 400, ...) with a
:class:`~hsc_verify.sim.observer.DecisionContext` (what the automation knows
of the state after step k, the position, the torque readings of the previous
window, the weight in force, that window, the belief in force, the Setup;
and the human's true w_HR, which only ``clairvoyant`` reads). The new weight
is used from the game update at that same step.
"""

from __future__ import annotations

import copy
import math
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..config import Config, ConfigError, models_dir
from ..estimate.intent import IntentEstimate
from ..estimate.settings import IntentSettings
from ..sim.observer import Decision, DecisionContext
from .action import action_map, finite_action
from .belief import WindowBelief, window_model
from .switch import FirstDecision, SwitchPolicy

if TYPE_CHECKING:
    from .robust import RobustPolicy

__all__ = [
    "CLAIRVOYANT_LABEL",
    "DEFAULT_CHECKPOINT",
    "POLICY_LABELS",
    "POLICY_NAMES",
    "PREVIOUS_CHECKPOINT",
    "BeliefTracker",
    "BisectionPolicy",
    "ClairvoyantPolicy",
    "DDPGPolicy",
    "FixedPolicy",
    "InferPolicy",
    "RulePolicy",
    "default_checkpoint",
    "make_policy",
    "previous_checkpoint",
    "rule_weight",
    "window_model",
    "with_belief",
]

#: The policy names of ``make_policy``, ``--policy`` and ``adapt.policy``.
POLICY_NAMES: tuple[str, ...] = ("fixed", "rule", "ddpg", "bisection", "infer", "clairvoyant",
                                 "switch", "robust")
#: How every table and figure names the clairvoyant reference.
CLAIRVOYANT_LABEL = "clairvoyant reference (reads w_HR; not deployable)"
#: The label of each policy in reports.
POLICY_LABELS: dict[str, str] = {
    "fixed": "fixed", "rule": "rule (eq. 11)", "ddpg": "ddpg", "ddpg_previous": "ddpg (previous)",
    "bisection": "bisection",
    "infer": "infer (intent filter)", "clairvoyant": CLAIRVOYANT_LABEL,
    "switch": "switch (a reference: w_AR = adapt.switch_to at the first decision)",
    "robust": "robust (infer while the model explains the driver)",
}

#: Directory name of the committed default checkpoint, under ``models/``.
DEFAULT_CHECKPOINT = "ddpg_default"
#: Directory name of the previous default checkpoint (format 2: the belief residual trained
#: against the model driver), under ``models/``.
PREVIOUS_CHECKPOINT = "ddpg_v2"


def default_checkpoint() -> Path:
    """``models/ddpg_default``: the best validation actor of ``hsc-verify train --population
    default`` (format 3, the robust residual; issue 23), seed 0."""
    return models_dir() / DEFAULT_CHECKPOINT


def previous_checkpoint() -> Path:
    """``models/ddpg_v2``: the previous default checkpoint (format 2: infer's belief, the
    belief residual, trained against the model driver), kept so that evaluations rank it
    beside the new one (``models/ddpg_v1``, format 1, still loads)."""
    return models_dir() / PREVIOUS_CHECKPOINT


class FixedPolicy:
    """The paper's non-adaptive case: w_AR never changes."""

    name = "fixed"

    def reset(self) -> None:
        """Nothing to reset."""

    def decide(self, k: int, ctx: DecisionContext) -> float:
        """Keep the weight in force."""
        return float(ctx.w_AR)


def rule_weight(tau_bar: float) -> float:
    """The paper's eq. 11: w_AR = 1 - floor(3 tau_bar)/6 for tau_bar < 2 N m, else 0.

    Six equal bands of width 1/3 N m on [0, 2): [0, 1/3) -> 1, [1/3, 2/3) ->
    5/6, ..., [5/3, 2) -> 1/6; tau_bar >= 2 N m -> 0.

    Parameters
    ----------
    tau_bar
        Mean of abs(tau_T) over the previous window, N m (>= 0).
    """
    if not tau_bar >= 0.0:  # NaN fails too
        raise ValueError(f"tau_bar = {tau_bar}: must be a non-negative number")
    if tau_bar >= 2.0:
        return 0.0
    return 1.0 - math.floor(3.0 * tau_bar) / 6.0


class RulePolicy:
    """The paper's rule (eq. 11) on the mean abs(tau_T) of the previous window.

    It can only move the automation toward the left path as the torque grows;
    adaptation.md keeps it as the paper defines it.
    """

    name = "rule"

    def reset(self) -> None:
        """Nothing to reset."""

    def decide(self, k: int, ctx: DecisionContext) -> float:
        tau = np.asarray(ctx.tau_T, dtype=float)
        return rule_weight(float(np.mean(np.abs(tau))))


class DDPGPolicy:
    """The learned deterministic actor: observation -> a -> w_AR in [0, 1].

    The observation is built exactly as in :class:`hsc_verify.adapt.env.AdaptationEnv`
    (the checkpoint's :class:`~hsc_verify.adapt.env.ObservationScaling`), from what
    the automation measures; the human's weights are never read. A format-2
    checkpoint observes the intent filter's belief: the policy runs its own
    filter (:class:`~hsc_verify.adapt.belief.WindowBelief`, the ``infer``
    policy's) on every window, and maps the actor's output a to w_AR with the
    checkpoint's :class:`~hsc_verify.adapt.action.ActionMap` (``belief_residual``:
    w_AR = clip(m + a max(kappa s, floor), 0, 1) around the posterior mean m,
    std s); its point estimate is the automation's belief in the ``belief``
    game. A format-1 checkpoint (17 features, w_AR = a) acts as before.

    Parameters
    ----------
    actor
        The actor network (trained and stored in float32). The policy acts with
        a float64 copy: float32 inference rounds differently on different CPUs
        (MKL's kernels per instruction set; measured: 1.2e-5 relative in
        max |tau_T| of the previous policy between two machines), float64
        keeps every decision reproducible to rounding.
    scaling
        The observation scaling the actor was trained with.
    sidecar
        The checkpoint's JSON sidecar (settings, versions...).
    source
        Where it was loaded from.
    settings
        The intent filter's settings (format 2; default :class:`IntentSettings`).
    """

    name = "ddpg"

    def __init__(self, actor: Any, scaling: Any, sidecar: dict[str, Any] | None = None,
                 source: str | None = None, settings: IntentSettings | None = None) -> None:
        self.actor = copy.deepcopy(actor).double().eval()
        self.scaling = scaling
        self.sidecar = sidecar or {}
        self.source = source
        self.action = action_map(self.sidecar)
        self.robust = self._robust(settings) if scaling.with_robust else None
        self.belief = (WindowBelief(settings) if scaling.with_belief and self.robust is None
                       else None)
        self.decisions: list[tuple[int, float]] = []

    def _robust(self, settings: IntentSettings | None) -> RobustPolicy:
        """Format 3: the robust policy the actor runs beside (the sidecar's settings)."""
        from .robust import RobustPolicy

        return RobustPolicy(settings, **self.sidecar["robust"])  # load_actor checked its keys

    @property
    def has_belief(self) -> bool:
        """True when the policy runs its own intent filter (formats 2 and 3)."""
        return self.belief is not None or self.robust is not None

    @property
    def estimates(self) -> list[IntentEstimate]:
        """The intent filter's estimate of every decision of the last run (format 2; format
        3: the robust filter's, with its model confidence)."""
        if self.robust is not None:
            return self.robust.belief.estimates
        return self.belief.estimates if self.belief is not None else []

    @classmethod
    def load(cls, checkpoint: str | os.PathLike[str] | None = None,
             settings: IntentSettings | None = None) -> DDPGPolicy:
        """Load a checkpoint directory (default :func:`default_checkpoint`).

        Raises
        ------
        ConfigError
            (a :class:`~hsc_verify.adapt.checkpoint.CheckpointError`) for a missing,
            pickled, truncated or corrupted checkpoint.
        """
        from .ddpg import load_actor

        path = default_checkpoint() if checkpoint is None else Path(checkpoint)
        actor, scaling, side = load_actor(path)
        return cls(actor, scaling, side, str(path), settings)

    def reset(self) -> None:
        """Forget the recorded decisions (and the belief)."""
        self.decisions = []
        if self.belief is not None:
            self.belief.reset()
        if self.robust is not None:
            self.robust.reset()

    def observation(self, ctx: DecisionContext, estimate: IntentEstimate | None = None,
                    robust_w: float | None = None) -> np.ndarray:
        """The actor's input for one decision's context (and the belief after its window;
        format 3: the robust filter's and robust's weight)."""
        s = ctx.setup
        return self.scaling.observe(ctx.x, float(ctx.X), ctx.tau_T,
                                    float(ctx.w_AR), s.impedances, s.scenario.obstacle_x,
                                    estimate, robust_w)

    def actor_output(self, obs: np.ndarray) -> float:
        """The actor's output a for one observation (float64 evaluation, see above)."""
        import torch

        with torch.no_grad():
            return float(self.actor(torch.from_numpy(
                np.asarray(obs, np.float64).reshape(1, -1)))[0, 0])

    def decide(self, k: int, ctx: DecisionContext) -> float | Decision:
        """The actor's weight (a :class:`Decision` with the belief for format 2).

        Raises
        ------
        NonFiniteAction
            (a :class:`~hsc_verify.solvers.status.SolverError`) when the actor's
            output is NaN or infinite: it is never clipped into the range.
        """
        est, base = None, None
        if ctx.window.k0 == 0 and (self.belief is not None or self.robust is not None):
            self.decisions = []
        if self.robust is not None:
            dec = self.robust.decide(k, ctx)
            est, base = dec.estimate, float(dec.w_AR)
        elif self.belief is not None:
            est = self.belief.update(ctx.window, ctx.setup)
        a = finite_action(self.actor_output(self.observation(ctx, est, base)),
                          f"decision k = {k} of the checkpoint {self.source}")
        if est is None:
            w = self.action.w_AR(a)
            self.decisions.append((k, w))
            return w
        w = self.action.w_AR(a, est.mean, est.std, base, est.confidence)
        self.decisions.append((k, w))
        point = (self.robust.settings if self.robust is not None else self.belief.settings
                 ).point  # type: ignore[union-attr]
        return Decision(w, w_HR_belief=est.point(point), estimate=est)


class BisectionPolicy:
    """A model-free baseline (adaptation.md): bisect [lo, hi] on the sign of the torque.

    At each decision, if the mean tau_T over the last ``n_last`` plant steps
    exceeds ``threshold`` in magnitude, its sign says on which side of w_AR
    the human's weight lies (tau_T > 0: hi = w_AR, else lo = w_AR) and w_AR
    moves to the midpoint of [lo, hi]; otherwise w_AR stays.

    Parameters
    ----------
    n_last
        Plant steps of the torque mean (50).
    threshold
        Torque below which w_AR stays, N m (0.05).
    """

    name = "bisection"

    def __init__(self, n_last: int = 50, threshold: float = 0.05) -> None:
        self.n_last, self.threshold = int(n_last), float(threshold)
        self.reset()

    def reset(self) -> None:
        """Back to the interval [0, 1]."""
        self.lo, self.hi = 0.0, 1.0

    def decide(self, k: int, ctx: DecisionContext) -> float:
        """The new w_AR (see the class docstring)."""
        win = ctx.window
        if win is not None and win.k0 == 0:  # the first decision of a run
            self.reset()
        w = float(ctx.w_AR)
        tau = float(np.mean(np.asarray(ctx.tau_T, dtype=float)[-self.n_last:]))
        if abs(tau) <= self.threshold:
            return w
        if tau > 0:
            self.hi = w
        else:
            self.lo = w
        return 0.5 * (self.lo + self.hi)


class InferPolicy:
    """w_AR = the intent filter's point estimate of w_HR (estimation.md, ``infer``).

    At each decision the filter (:class:`~hsc_verify.estimate.intent.IntentFilter`
    on the mode's :class:`~hsc_verify.estimate.window.WindowModel`) assimilates
    the window just measured: from the automation's state estimate at the
    window's start (its twist from the torque sensor), the window's path
    terms, the measured tau_T, the automation's weights in force and, in the
    ``belief`` game, its applied moves theta_A. Deployable: it reads only
    what the automation measures and did. With estimation disabled it sees
    the exact state and tau_T (its likelihood still uses the nominal sigma_tau).

    Parameters
    ----------
    settings
        The intent filter's settings (grid, pruning, drift, ``point``,
        sigma_tau); its ``automation_game`` is taken from each run (the
        window tells whether the automation played its belief).

    Attributes
    ----------
    estimates
        The :class:`~hsc_verify.estimate.intent.IntentEstimate` of every
        decision of the last run (posterior, mean, refined MAP, 95 % interval,
        NIS of the best hypothesis).
    decisions
        (k, w_AR) of every decision of the last run.
    """

    name = "infer"

    def __init__(self, settings: IntentSettings | None = None) -> None:
        self.belief = WindowBelief(settings)
        self.decisions: list[tuple[int, float]] = []

    @property
    def settings(self) -> IntentSettings:
        """The intent filter's settings."""
        return self.belief.settings

    @property
    def estimates(self) -> list[IntentEstimate]:
        """The intent filter's estimate of every decision of the last run."""
        return self.belief.estimates

    @classmethod
    def from_config(cls, cfg: Config) -> InferPolicy:
        """The policy of the keys ``estimation.*`` and ``sensors.sigma_tau``."""
        return cls(IntentSettings.from_config(cfg))

    def reset(self) -> None:
        """Back to the uniform prior; forget the estimates."""
        self.belief.reset()
        self.decisions = []

    @property
    def estimate(self) -> IntentEstimate | None:
        """The last decision's estimate (None before the first)."""
        return self.belief.estimate

    def decide(self, k: int, ctx: DecisionContext) -> Decision:
        """Assimilate the window just measured; w_AR = the point estimate."""
        win = ctx.window
        if win.k0 == 0:  # the first decision of a run
            self.decisions = []
        est = self.belief.update(win, ctx.setup)
        w = est.point(self.settings.point)
        self.decisions.append((k, w))
        return Decision(w, w_HR_belief=w, estimate=est)


class ClairvoyantPolicy(FirstDecision):
    """The clairvoyant reference (estimation.md): it reads the human's true w_HR.

    At the first decision w_AR = w_HR (and, in the ``belief`` game, the
    automation's belief jumps to the truth; before it, the prior mean); then
    it stays. No vehicle can run it: it is the yardstick of the other
    policies, labelled :data:`CLAIRVOYANT_LABEL` everywhere; not a lower bound.
    """

    name = "clairvoyant"
    label = CLAIRVOYANT_LABEL

    def __init__(self) -> None:
        self.reset()

    def first(self, ctx: DecisionContext) -> Decision:
        """w_AR = the true w_HR (and the belief: the truth)."""
        w = float(ctx.true_w_hr)  # the one policy that reads the human's weight
        return Decision(w, w_HR_belief=w)


class BeliefTracker:
    """A policy without an intent filter, with the filter run beside it for the belief game.

    In the ``belief`` game (estimation.md) the automation's game uses its
    current point estimate of w_HR, which only the intent filter gives; this
    wrapper runs :class:`InferPolicy`'s filter on every window and returns
    the wrapped policy's w_AR with the filter's estimate as the belief.

    Parameters
    ----------
    inner
        The wrapped policy (its decisions are unchanged).
    settings
        The intent filter's settings.
    """

    def __init__(self, inner: Any, settings: IntentSettings | None = None) -> None:
        self.inner = inner
        self.name = getattr(inner, "name", "policy")
        self.tracker = InferPolicy(settings)

    @property
    def settings(self) -> IntentSettings:
        """The intent filter's settings."""
        return self.tracker.settings

    @property
    def estimates(self) -> list[IntentEstimate]:
        """The intent filter's estimate of every decision of the last run."""
        return self.tracker.estimates

    @property
    def estimate(self) -> IntentEstimate | None:
        """The last decision's estimate (None before the first)."""
        return self.tracker.estimate

    def reset(self) -> None:
        """Reset the wrapped policy and the filter."""
        reset = getattr(self.inner, "reset", None)
        if callable(reset):
            reset()
        self.tracker.reset()

    def decide(self, k: int, ctx: DecisionContext) -> Decision:
        """The wrapped policy's w_AR, the filter's point estimate as the belief."""
        est = self.tracker.decide(k, ctx)
        d = self.inner.decide(k, ctx)
        w = d.w_AR if isinstance(d, Decision) else float(d)
        return Decision(w, w_HR_belief=est.w_HR_belief, estimate=est.estimate)


def with_belief(policy: Any, cfg: Config) -> Any:
    """The policy to run under ``cfg``: wrapped in a :class:`BeliefTracker` when the
    automation plays its belief (``estimation.enabled`` and ``automation_game =
    "belief"``) and the policy has no estimate of its own (not infer or
    clairvoyant); ``None`` (fixed weights) then becomes a tracked :class:`FixedPolicy`."""
    if not (cfg["estimation.enabled"] and cfg["estimation.automation_game"] == "belief"):
        return policy
    if isinstance(policy, InferPolicy | ClairvoyantPolicy | BeliefTracker):
        return policy
    if getattr(policy, "has_belief", False):  # a DDPG policy with its own filter
        return policy
    return BeliefTracker(FixedPolicy() if policy is None else policy,
                         IntentSettings.from_config(cfg))


def make_policy(name: str, cfg: Config, checkpoint: str | os.PathLike[str] | None = None
                ) -> (FixedPolicy | RulePolicy | DDPGPolicy | BisectionPolicy | InferPolicy
                      | ClairvoyantPolicy | SwitchPolicy | RobustPolicy):
    """The policy of a name of :data:`POLICY_NAMES`.

    Parameters
    ----------
    name
        Policy name (``adapt.policy`` values).
    cfg
        Configuration (``adapt.hold_steps`` must be the checkpoint's for
        ddpg; ``estimation.*`` for infer).
    checkpoint
        DDPG checkpoint directory; default ``models/ddpg_default``.

    Raises
    ------
    ConfigError
        For an unknown name, a refused checkpoint, or a checkpoint trained
        with another decision period.
    """
    if name == "fixed":
        return FixedPolicy()
    if name == "rule":
        return RulePolicy()
    if name == "bisection":
        return BisectionPolicy()
    if name == "infer":
        return InferPolicy.from_config(cfg)
    if name == "clairvoyant":
        return ClairvoyantPolicy()
    if name == "switch":
        return SwitchPolicy(cfg["adapt.switch_to"])
    if name == "robust":
        from .robust import RobustPolicy  # it builds on BisectionPolicy: imported when named

        return RobustPolicy.from_config(cfg)
    if name == "ddpg":
        pol = DDPGPolicy.load(checkpoint, IntentSettings.from_config(cfg))
        hold = pol.sidecar.get("settings", {}).get("hold_steps")
        if hold is not None and hold != cfg["adapt.hold_steps"]:
            raise ConfigError("adapt.hold_steps", cfg["adapt.hold_steps"],
                              f"the checkpoint {pol.source} decides every {hold} plant steps")
        return pol
    raise ConfigError("--policy", name, "must be one of " + ", ".join(map(repr, POLICY_NAMES)))
