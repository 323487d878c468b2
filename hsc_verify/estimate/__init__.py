"""State and intent estimation (estimation.md): what the automation can know.

- :mod:`.sensors`: the automation's sensors [tau_T, theta_S, omega_S, r, psi, y],
  their measurement matrix H and noise covariance R, a seeded :class:`Sensors`.
- :mod:`.state`: the plant augmented with the human's intent angle theta_H
  (held and jumping at each game update by default, or a random walk), its
  exact ZOH and Van Loan process noise, the filterpy Kalman filter
  :class:`StateFilter` and its independent (with jumps: periodic, lifted)
  steady-state gain.
- :mod:`.window`: the window replay, the game as the likelihood model of w_HR
  (:class:`WindowModel`), all hypotheses in one batched exact solve per update
  (:mod:`.batch`).
- :mod:`.intent`: the grid Bayes filter over w_HR (:class:`IntentFilter`,
  :class:`GridPosterior`, :class:`IntentEstimate`).
- :mod:`.observer`: the closed loop's observer (:class:`KalmanObserver`, the
  engine's :class:`~hsc_verify.sim.observer.Observer`; :func:`make_observer`),
  with the data-independent gain schedule computed once (:class:`GainSchedule`).
- :mod:`.settings`: the validated ``sensors.*`` and ``estimation.*`` settings.

Placed above ``sim/`` and below ``adapt/`` (design/layout.md); it imports only
``sim/`` (the observer protocol's types), ``game/``, ``plant/``, ``numerics/``,
``config`` and ``params``.
"""

from .batch import BatchBoxQP as BatchBoxQP
from .intent import GridPosterior as GridPosterior
from .intent import IntentEstimate as IntentEstimate
from .intent import IntentFilter as IntentFilter
from .intent import credible_interval as credible_interval
from .intent import refined_map as refined_map
from .intent import reflecting_kernel as reflecting_kernel
from .observer import GainSchedule as GainSchedule
from .observer import KalmanObserver as KalmanObserver
from .observer import make_observer as make_observer
from .sensors import SENSORS as SENSORS
from .sensors import Sensors as Sensors
from .sensors import measurement_matrix as measurement_matrix
from .sensors import noise_covariance as noise_covariance
from .settings import FilterSettings as FilterSettings
from .settings import IntentSettings as IntentSettings
from .settings import SensorSettings as SensorSettings
from .state import AugmentedModel as AugmentedModel
from .state import StateFilter as StateFilter
from .state import chi2_band as chi2_band
from .state import unscented_twin as unscented_twin
from .state import van_loan as van_loan
from .window import WindowModel as WindowModel
from .window import WindowReplay as WindowReplay
from .window import start_state as start_state

__all__ = [
    "SENSORS",
    "AugmentedModel",
    "BatchBoxQP",
    "FilterSettings",
    "GainSchedule",
    "GridPosterior",
    "IntentEstimate",
    "IntentFilter",
    "IntentSettings",
    "KalmanObserver",
    "SensorSettings",
    "Sensors",
    "StateFilter",
    "WindowModel",
    "WindowReplay",
    "chi2_band",
    "credible_interval",
    "make_observer",
    "measurement_matrix",
    "noise_covariance",
    "refined_map",
    "reflecting_kernel",
    "start_state",
    "unscented_twin",
    "van_loan",
]
