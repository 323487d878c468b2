"""The two-point visual steering driver of Salvucci & Gray (drivers.md, ``two_point``).

The driver looks at a near point d_n ahead and a far point d_f = v_x t_f
ahead on its preferred path p(X) = (w_R r_R,H + w_L r_L,H) / (w_R + w_L) as
it perceives the obstacle (``perception.human.*``; the centre line before it
detects the obstacle) and steers the arm's intent angle by the change of the
two visual angles plus an integral of the (saturated) near angle. At update j,
from the vehicle's X_j, y_j, psi_j:

    theta_n,j = atan2(p(X_j + d_n) - y_j, d_n) - psi_j
    theta_f,j = atan2(p(X_j + d_f) - y_j, d_f) - psi_j
    phi_j     = phi_{j-1} + k_f (theta_f,j - theta_f,j-1) + k_n (theta_n,j - theta_n,j-1)
                + k_I sat(theta_n,j) dt

with phi_{-1} = 0 and theta_{.,-1} = theta_{.,0}; the demand d_j = clip(phi_j,
+-theta_max); the applied intent theta_H,j = a theta_H,j-1 + (1 - a) d_{j-D}
(a = exp(-dt / lag), D the reaction delay in updates, d = 0 before it). It
plays no game: the automation solves its own against its model of the human.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..params import Weights
from ..plant.linear import IY, STATES
from ..scenario.obstacle import Scenario
from ..scenario.perception import Perception
from ..settings import Settings
from .driver import Driver, DriverMove

__all__ = ["TwoPointDriver", "TwoPointSettings"]

#: Index of the yaw angle psi in the lateral state.
IPSI = STATES.index("psi")


@dataclass(frozen=True)
class TwoPointSettings(Settings, prefix="driver."):
    """The two-point driver's parameters (``driver.*``; drivers.md, Salvucci's ACT-R defaults).

    Attributes
    ----------
    k_far, k_near
        Gains on the change of the far and near visual angles, rad/rad.
    k_integral
        Gain on the saturated near angle, rad/(rad s).
    near_distance
        d_n, m.
    far_time
        t_f, s (d_f = v_x t_f).
    near_saturation
        Bound of sat(theta_n), rad.
    lag
        Neuromuscular lag time constant, s (0: none).
    """

    k_far: float = 9.6
    k_near: float = 2.4
    k_integral: float = 1.8
    near_distance: float = 8.0
    far_time: float = 0.9
    near_saturation: float = 0.07
    lag: float = 0.1


class TwoPointDriver(Driver):
    """The two-point driver of drivers.md (module docstring).

    Parameters
    ----------
    scenario
        The road.
    perception
        The driver's picture of the obstacle (paths, detection).
    dt
        Game update period ``mpc.dt``, s.
    v_x
        Longitudinal speed, m/s.
    theta_max
        Bound of the demand, rad, or None.
    delay
        Reaction delay D in updates.
    settings
        Its gains and geometry.
    """

    plays_game = False

    def __init__(self, scenario: Scenario, perception: Perception, dt: float, v_x: float,
                 theta_max: float | None, delay: int,
                 settings: TwoPointSettings | None = None) -> None:
        self.settings = st = TwoPointSettings() if settings is None else settings
        self.scenario, self.perception, self.dt = scenario, perception, float(dt)
        self.theta_max, self.delay = theta_max, int(delay)
        self._d_n, self._d_f = st.near_distance, v_x * st.far_time
        self._a = math.exp(-self.dt / st.lag) if st.lag > 0 else 0.0
        self.reset(0, Weights.convention(0.5, 1.0))

    def reset(self, n_updates: int, w_H: Weights) -> None:
        q = w_H.w_R + w_H.w_L
        #: the preferred path's amplitude (w_L - w_R)/(w_R + w_L) A_H, m
        self._gain = 0.0 if q <= 0 else (w_H.w_L - w_H.w_R) / q * self.perception.amplitude(
            self.scenario)
        self._detected = False
        self._phi = self._theta = 0.0
        self._prev: tuple[float, float] | None = None
        self._demand = np.zeros(n_updates)

    def preferred(self, X: float) -> float:
        """The driver's preferred path at X, m (0 before it detects the obstacle)."""
        if not self._detected:
            return 0.0
        return self._gain * float(self.perception.shape(self.scenario, X))

    def angles(self, x: np.ndarray, X: float) -> tuple[float, float]:
        """(theta_n, theta_f), rad: the visual angles of the near and far points."""
        y, psi = float(x[IY]), float(x[IPSI])
        d_n, d_f = self._d_n, self._d_f
        return (math.atan2(self.preferred(X + d_n) - y, d_n) - psi,
                math.atan2(self.preferred(X + d_f) - y, d_f) - psi)

    def move(self, j: int, x: np.ndarray, X: float) -> DriverMove:
        st = self.settings
        if not self._detected and self.perception.sees(self.scenario, X):
            self._detected = True
        th_n, th_f = self.angles(x, X)
        pn, pf = (th_n, th_f) if self._prev is None else self._prev
        sat = min(max(th_n, -st.near_saturation), st.near_saturation)
        self._phi += st.k_far * (th_f - pf) + st.k_near * (th_n - pn) + (
            st.k_integral * sat * self.dt)
        self._prev = (th_n, th_f)
        tm = self.theta_max
        self._demand[j] = self._phi if tm is None else min(max(self._phi, -tm), tm)
        D = self.delay
        d = self._demand[j - D] if j >= D else 0.0
        self._theta = self._a * self._theta + (1.0 - self._a) * d
        return DriverMove(self._theta)
