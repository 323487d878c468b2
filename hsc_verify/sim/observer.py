"""The seams of the closed loop for estimation and adaptation (estimation.md).

``sim/`` may not import ``estimate/`` or ``adapt/`` (design/layout.md), so the
engine defines what it needs of them here:

- :class:`Observer`: what the automation measures and estimates. With an
  observer, the engine hands it the true lateral states after every plant step
  and the intents held over them; the observer measures them with its own
  sensors and keeps the estimate x-hat, from which the automation's MPC plays
  (certainty equivalence). :class:`ObserverTrace` is what it recorded.
  The implementation is :class:`hsc_verify.estimate.observer.KalmanObserver`.
- :class:`Policy` and :class:`Decision`: an adaptation policy decides the
  automation's w_AR every ``adapt.hold_steps`` plant steps; a policy that
  also estimates the human's path weight returns a :class:`Decision` whose
  ``w_HR_belief`` the engine uses as the human's weight in the automation's
  game when ``estimation.automation_game = "belief"``.

Units: angles rad, tau_T N m; arrays time-major (sample k after plant step k).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

__all__ = ["PRIOR_W_HR", "Decision", "Observer", "ObserverTrace", "Policy"]

#: The automation's belief about w_HR before any decision: the mean of the
#: uniform prior over [0, 1] (estimation.md, "belief").
PRIOR_W_HR = 0.5


@dataclass(frozen=True)
class ObserverTrace:
    """What an observer recorded, after plant steps 1..N (time-major).

    Attributes
    ----------
    x_hat
        (N, NX) plant-state estimates after each step's measurement update.
    theta_H_hat
        (N,) estimates of the human's applied intent angle, rad.
    nees
        (N,) normalised estimation error squared of the estimate of
        [x, theta_H] against the truth with the filter's covariance (chi^2
        with as many degrees of freedom as estimated states).
    nis
        (N,) normalised innovation squared of the measurements (chi^2 with
        as many degrees of freedom as measurements).
    tau_meas
        (N,) the torque-sensor readings, N m.
    """

    x_hat: np.ndarray
    theta_H_hat: np.ndarray
    nees: np.ndarray
    nis: np.ndarray
    tau_meas: np.ndarray


class Observer(Protocol):
    """The automation's sensors and state estimator, stepped by the engine.

    The engine calls :meth:`reset` when a run starts, reads :attr:`x_hat` at
    every game update (the automation's MPC plays from it), and after each
    update's block of plant steps calls :meth:`observe` with the true states
    and the held intents. :meth:`trace` is read for each window and at the end.
    """

    def reset(self, x0: np.ndarray, n_steps: int) -> None:
        """Start a run of ``n_steps`` plant steps from the true initial state x0 (NX,)."""
        ...

    @property
    def x_hat(self) -> np.ndarray:
        """The current plant-state estimate (NX,)."""
        ...

    def observe(self, xs: np.ndarray, u: np.ndarray) -> None:
        """Measure and filter a block: true states xs (n, NX) after each step, held
        intents u = [theta_H, theta_A] (rad; theta_H only for the NEES truth)."""
        ...

    def trace(self) -> ObserverTrace:
        """The records of the steps observed so far (full-length arrays; the
        entries of later steps are undefined until observed)."""
        ...


@dataclass(frozen=True)
class Decision:
    """A policy's decision: the new w_AR and, optionally, its belief about the human.

    Attributes
    ----------
    w_AR
        The automation's weight on the right path from this decision on.
    w_HR_belief
        The policy's point estimate of the human's w_HR, used as the human's
        weight in the automation's game when ``automation_game = "belief"``
        (None: keep the current belief, initially :data:`PRIOR_W_HR`).
    estimate
        The policy's own record of the decision (e.g. an
        :class:`~hsc_verify.estimate.intent.IntentEstimate`), kept in
        :attr:`~hsc_verify.sim.result.RunResult.decisions`; not read by the engine.
    """

    w_AR: float
    w_HR_belief: float | None = None
    estimate: Any = None


@dataclass(frozen=True)
class DecisionContext:
    """What a policy is given at a decision (adaptation.md), after the window just taken.

    Attributes
    ----------
    tau_T
        The column torque over the window as the automation measures it, N m
        (the true torque without an observer).
    w_AR
        The automation's weight in force.
    x
        What the automation knows of the lateral state (NX,): x-hat with an
        observer, else x.
    X
        Longitudinal position, m.
    window
        The :class:`~hsc_verify.sim.result.Window` just taken (what an intent
        filter replays).
    setup
        The mode's model.
    w_HR_belief
        The automation's belief about w_HR in force (``belief`` game), or None.
    true_w_hr
        The human's true w_HR. Read only by the clairvoyant reference
        (estimation.md), which no vehicle can run; a deployable policy never
        reads it.
    """

    tau_T: np.ndarray
    w_AR: float
    x: np.ndarray | None = None
    X: float = 0.0
    window: Any = None
    setup: Any = None
    w_HR_belief: float | None = None
    true_w_hr: float | None = None


class Policy(Protocol):
    """An adaptation policy (adaptation.md).

    :func:`hsc_verify.sim.engine.run` calls :meth:`reset` when a run starts
    (when the policy has one) and :meth:`decide` every ``adapt.hold_steps``
    plant steps; ``decide`` returns the new w_AR or a :class:`Decision`.
    """

    def decide(self, k: int, ctx: DecisionContext) -> float | Decision:
        """The decision at plant step k, from what :class:`DecisionContext` holds."""
        ...
