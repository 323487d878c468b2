"""Settings of the sensors, the state filter and the intent filter (estimation.md).

Each is a frozen dataclass validated with the rules of
:data:`hsc_verify.config.SCHEMA` (the keys ``sensors.*`` and
``estimation.*``), so a value refused in a configuration file is refused here
with the same one-line :class:`~hsc_verify.config.ConfigError`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import ConfigError
from ..settings import Settings

__all__ = ["FilterSettings", "IntentSettings", "SensorSettings"]


@dataclass(frozen=True)
class SensorSettings(Settings, prefix="sensors."):
    """Noise of the automation's sensors (estimation.md, "Sensors").

    Attributes
    ----------
    sigma_tau, sigma_theta, sigma_omega, sigma_r, sigma_psi, sigma_y
        Standard deviations of tau_T (N m), theta_S (rad), omega_S (rad/s),
        r (rad/s), psi (rad) and y (m); all > 0 (they form the filter's R).
    noise
        Add the noise (``False``: exact readings, the sigmas still form R).
    seed
        Seed of the noise generator.
    """

    sigma_tau: float = 0.02
    sigma_theta: float = 1e-3
    sigma_omega: float = 0.02
    sigma_r: float = 2e-3
    sigma_psi: float = 2e-3
    sigma_y: float = 0.05
    noise: bool = True
    seed: int = 0

    @property
    def sigmas(self) -> np.ndarray:
        """(6,) standard deviations in the sensor order [tau_T, theta_S, omega_S, r, psi, y]."""
        return np.array([self.sigma_tau, self.sigma_theta, self.sigma_omega,
                         self.sigma_r, self.sigma_psi, self.sigma_y])


@dataclass(frozen=True)
class FilterSettings(Settings, prefix="estimation."):
    """The state filter's process noise and initial covariance (estimation.md).

    Attributes
    ----------
    q_column
        White-noise spectral density on omega_SW' and on omega_S', rad^2/s^3:
        the column model's error (0 on the linear plant, whose exact ZOH is
        the filter's model; the default 1e-12 is the rule's floor).
    q_theta_H
        The human's intent angle as a random walk of this intensity, rad^2/s.
        With ``theta_H_model = "jump"`` it is the equivalent intensity of the
        jumps at the game updates: each jump has variance q_theta_H * mpc.dt
        (the default: the measured mean squared jump over the update period).
    theta_H_model
        ``"jump"``: theta_H is held between game updates and jumps at each
        update's first plant step; ``"random_walk"``: white noise on theta_H'
        at every plant step (estimation.md's model).
    p0
        Initial covariance P0 = p0 I (9 x 9), mixed units (rad^2, (rad/s)^2, ...).
    p0_theta_H
        Initial variance of theta_H, rad^2 (the human's first move, a jump from
        rest), or None: ``p0``.
    """

    q_column: float = 1e-12
    q_theta_H: float = 2.65e-3
    theta_H_model: str = "jump"
    p0: float = 1e-4
    p0_theta_H: float | None = 0.333

    @property
    def P0(self) -> np.ndarray:
        """(9,) the diagonal of the initial covariance: p0 for the plant state, then
        p0_theta_H (p0 when None) for theta_H."""
        d = np.full(9, self.p0)
        if self.p0_theta_H is not None:
            d[-1] = self.p0_theta_H
        return d


@dataclass(frozen=True)
class IntentSettings(Settings, prefix="estimation.",
                     keys={"sigma_tau": "sensors.sigma_tau"}):
    """The grid Bayes filter over w_HR (estimation.md, "Intent inference").

    Attributes
    ----------
    n_hypotheses
        Grid points on [0, 1], both ends included (>= 3).
    prune_nats
        Drop hypotheses whose log posterior is this far below the best (they
        never return), or ``None``; only with ``drift = 0``.
    drift
        Standard deviation of the change of w_HR per decision (reflecting
        random walk between decisions), dimensionless; 0 for a fixed human.
    automation_game
        ``"true"``: the automation's moves are those of each hypothesis'
        complete-information equilibrium; ``"belief"``: they are the moves it
        applied (known), only the human's move comes from the hypothesis.
    point
        The point estimate: ``"hybrid"``, ``"mean"`` or ``"map"``.
    sigma_tau
        Nominal torque-sensor noise of the likelihood, N m (``sensors.sigma_tau``).
    confidence
        Also infer the model confidence (hypotheses over (w_HR, beta),
        :mod:`hsc_verify.estimate.confidence`); False: the grid filter alone.
    confidence_levels
        The likelihood temperatures beta, in (0, 1], one of them 1.
    stubborn
        Fraction of the uniform prior mixed in after each window (confidence only).
    refine_nis
        Score the NIS of the best hypothesis at the window's best w_HR refined
        between grid points (:meth:`~hsc_verify.estimate.intent.IntentFilter.refined_best`:
        one more replay per decision; the estimation report turns it on), else at
        the best grid point. A diagnostic: the posterior and the decisions do not
        depend on it.
    """

    n_hypotheses: int = 101
    prune_nats: float | None = 30.0
    drift: float = 0.0
    automation_game: str = "true"
    point: str = "hybrid"
    sigma_tau: float = 0.02
    confidence: bool = False
    confidence_levels: tuple[float, ...] = (1.0, 0.3, 0.1, 0.03)
    stubborn: float = 0.02
    refine_nis: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.prune_nats is not None and self.drift > 0:
            raise ConfigError("estimation.prune_nats", self.prune_nats,
                              f"must be 'none' when estimation.drift = {self.drift:g} > 0"
                              " (pruned hypotheses never return)")
        if self.prune_nats is not None and self.confidence:
            raise ConfigError("estimation.prune_nats", self.prune_nats,
                              "must be 'none' when estimation.confidence = true (the stubborn "
                              "mixing keeps every hypothesis)")
