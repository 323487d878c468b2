"""How the DDPG actor's output becomes the automation's weight w_AR.

Two parameterisations, named in every checkpoint's sidecar (``"action"``) and
told apart by its format (:data:`~hsc_verify.adapt.checkpoint.FORMAT`):

- ``absolute`` (format 1, the paper's): the actor ends in a sigmoid and its
  output a in [0, 1] *is* w_AR.
- ``belief_residual`` (format 2, the default): the actor ends in a tanh, a in
  [-1, 1], and moves w_AR from the intent filter's posterior mean m by at
  most ``kappa`` posterior standard deviations s (with a floor):

      w_AR = clip(m + a * max(kappa * s, floor), 0, 1).

  The actor chooses where inside the belief to put w_AR: while the posterior
  is wide (the first window, when both intents sit at their bound and the
  likelihood is flat over an interval of w_HR) it may move w_AR across most of
  it; once the posterior has collapsed (s = 0 after pruning) w_AR is the
  filter's estimate to rounding, where a mismatch of 0.01 already costs about
  2.5 times the clairvoyant's ∫|τ_T| in the neutral mode. An untrained actor
  (output layer within +-3e-3) is thus the ``infer`` policy with the mean as
  its point estimate.

- ``robust_residual`` (format 3): the actor ends in a tanh and moves w_AR
  from the weight r the ``robust`` policy decides at the same decision, by a
  half-range that widens as the robust filter's model confidence c drops:

      w_AR = clip(r + a * (floor + kappa * (1 - c)), 0, 1).

  An untrained actor is thus the ``robust`` policy (the robust policy runs
  beside it, seeing the weight the actor put in force); where the model
  explains the driver (c near 1) the actor may only nudge robust's estimate,
  where it does not, it may move the weight across.

The replay buffer and the critic see a (not w_AR); the mirror image of a
transition has the action 1 - a (absolute) or -a (the residuals), because
under y -> -y the posterior mean maps to 1 - m, robust's weight r to 1 - r,
and s and c are unchanged.

An action that is NaN or infinite is never clipped into the range (NaN
compares false, so clipping would silently make it a bound, -1 or 0, and the
run would look sound): :meth:`ActionMap.clip` raises :class:`NonFiniteAction`,
a :class:`~hsc_verify.solvers.status.SolverError`, which the command line
reports in one line with exit status 3.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from ..solvers.status import SolverError, Status
from .checkpoint import FORMAT_V1

__all__ = ["ACTION_KINDS", "ActionMap", "NonFiniteAction", "action_map", "finite_action"]

#: The action parameterisations.
ACTION_KINDS: tuple[str, ...] = ("absolute", "belief_residual", "robust_residual")


class NonFiniteAction(SolverError):
    """The actor's output (or the action built from it) is NaN or infinite.

    Parameters
    ----------
    a
        The action.
    where
        Where it came from (a decision, a checkpoint), for the message.
    """

    def __init__(self, a: float, where: str = "") -> None:
        self.a, self.where = float(a), where
        super().__init__("the DDPG actor", None, Status.NONFINITE,
                         f"action a = {self.a}{f' at {where}' if where else ''}; never clipped "
                         "into the action range")

    def __reduce__(self) -> tuple:
        """Picklable with its own arguments (it may cross from a worker process)."""
        return (NonFiniteAction, (self.a, self.where))


def finite_action(a: float, where: str = "") -> float:
    """``float(a)`` when finite, else :class:`NonFiniteAction` (``where`` names its origin)."""
    a = float(a)
    if not math.isfinite(a):
        raise NonFiniteAction(a, where)
    return a


@dataclass(frozen=True)
class ActionMap:
    """The actor's output a -> w_AR (see the module docstring).

    Attributes
    ----------
    kind
        ``"absolute"``, ``"belief_residual"`` or ``"robust_residual"``.
    kappa
        ``belief_residual``: half-width of the residual's range in posterior
        standard deviations; ``robust_residual``: half-width added per unit of
        1 - c.
    floor
        Smallest half-width of the residual's range, in w_AR units.
    """

    kind: str = "belief_residual"
    kappa: float = 2.0
    floor: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in ACTION_KINDS:
            raise ValueError(f"action kind {self.kind!r}: must be one of "
                             + ", ".join(map(repr, ACTION_KINDS)))
        if not (self.kappa >= 0 and self.floor >= 0):
            raise ValueError("action kappa and floor must be >= 0")

    @property
    def residual(self) -> bool:
        """True for the residuals (a tanh output in [-1, 1])."""
        return self.kind != "absolute"

    @property
    def on_robust(self) -> bool:
        """True for ``robust_residual`` (the weight moved is robust's)."""
        return self.kind == "robust_residual"

    @property
    def low(self) -> float:
        """Lower bound of the actor's output a."""
        return -1.0 if self.residual else 0.0

    @property
    def high(self) -> float:
        """Upper bound of the actor's output a."""
        return 1.0

    @property
    def output(self) -> str:
        """The actor's output activation: ``"tanh"`` or ``"sigmoid"``."""
        return "tanh" if self.residual else "sigmoid"

    def clip(self, a: float) -> float:
        """a clipped to [low, high].

        Raises
        ------
        NonFiniteAction
            When a is NaN or infinite (never clipped to a bound).
        """
        return min(self.high, max(self.low, finite_action(a)))

    def w_AR(self, a: float, mean: float = 0.5, std: float = 0.0,
             base: float | None = None, confidence: float | None = None) -> float:
        """The weight of action a given the belief's posterior mean and std.

        Parameters
        ----------
        a
            The actor's output (clipped to [low, high]).
        mean, std
            The intent filter's posterior mean and standard deviation of
            w_HR (read by ``belief_residual`` only).
        base, confidence
            ``robust_residual``: the robust policy's weight r and its model
            confidence c (required there, ignored otherwise).

        Raises
        ------
        NonFiniteAction
            When a is NaN or infinite.
        """
        a = self.clip(a)
        if not self.residual:
            return a
        if self.on_robust:
            if base is None or confidence is None:
                raise ValueError("robust_residual needs robust's weight and its confidence")
            half = self.floor + self.kappa * (1.0 - float(confidence))
            return min(1.0, max(0.0, float(base) + a * half))
        half = max(self.kappa * float(std), self.floor)
        return min(1.0, max(0.0, float(mean) + a * half))

    def mirror(self, a: float) -> float:
        """The action of the mirrored transition (y -> -y)."""
        return 1.0 - a if not self.residual else -a

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"kind": self.kind}
        if self.on_robust:
            d.update(kappa=self.kappa, floor=self.floor,
                     definition="w_AR = clip(robust_w + a * (floor + kappa * (1 - "
                                "confidence)), 0, 1), a = tanh output in [-1, 1]; robust_w "
                                "the robust policy's weight, confidence its filter's model "
                                "confidence (observation features 22 and 21)")
        elif self.residual:
            d.update(kappa=self.kappa, floor=self.floor,
                     definition="w_AR = clip(belief_mean + a * max(kappa * belief_std_raw, "
                                "floor), 0, 1), a = tanh output in [-1, 1]; belief_std_raw "
                                "= the posterior standard deviation of w_HR")
        else:
            d["definition"] = "w_AR = a, the sigmoid output in [0, 1]"
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ActionMap:
        """Inverse of :meth:`to_dict` (raises ValueError or KeyError when malformed)."""
        kind = str(d["kind"])
        if kind == "absolute":
            return cls("absolute", 0.0, 0.0)
        return cls(kind, float(d["kappa"]), float(d["floor"]))


def action_map(side: dict[str, Any]) -> ActionMap:
    """The action parameterisation of a checkpoint's sidecar: ``absolute`` for format 1
    (and for an empty sidecar), else its ``"action"`` entry."""
    if not side or side.get("format") == FORMAT_V1:
        return ActionMap("absolute", 0.0, 0.0)
    return ActionMap.from_dict(side["action"])
