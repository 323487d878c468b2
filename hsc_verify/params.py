"""Frozen parameter objects, validated at construction with the config rules.

Physics (:class:`PlantParams`, :class:`Impedances`, :class:`Weights`) is kept
apart from numerics (:class:`MPCSettings` and the solver settings in their own
modules). The obstacle scenario's :class:`~hsc_verify.scenario.obstacle.Scenario`
lives with its geometry in :mod:`hsc_verify.scenario.obstacle`.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

from .config import Config, ConfigError
from .settings import Checked, Settings

__all__ = [
    "MODES",
    "Impedances",
    "MPCSettings",
    "PlantParams",
    "Prediction",
    "Weights",
]

#: The interaction modes, in the order used everywhere.
MODES: tuple[str, ...] = ("assistive", "neutral", "active_safety")


class Prediction(StrEnum):
    """The agents' prediction model (``mpc.prediction``): which game an update solves."""

    #: The exact-ZOH linear model: the potential game of game.md.
    LINEAR = "linear"
    #: The nonlinear model (ETD2RK in CasADi): the game of nonlinear_game.md.
    NONLINEAR = "nonlinear"


@dataclass(frozen=True)
class PlantParams(Settings, prefix="plant.", keys={"wind_lever": "disturbance.lever"}):
    """Steering column and single-track vehicle (model.md, Table 1).

    Attributes are in SI units: inertias kg m^2, stiffness N m/rad, mass kg,
    lengths m, cornering stiffness N/rad per axle, speed m/s. ``wind_lever``
    (m) is the point of action of the crosswind input F_w ahead of the centre
    of gravity (conflicts.md; config key ``disturbance.lever``).
    """

    J_H: float = 1e-3
    J_SW: float = 1e-2
    J_S: float = 1e-2
    J_M: float = 1e-3
    K_T: float = 1000.0
    belt_ratio: float = 1.0
    m: float = 1385.0
    I_z: float = 2065.0
    l_f: float = 1.114
    l_r: float = 1.436
    steering_ratio: float = 15.0
    C_f: float = 85000.0
    C_r: float = 123000.0
    v_x: float = 20.0
    road_torque: str = "none"
    trail: float = 0.03
    assist: float = 1.0
    motor_torque_limit: float | None = None
    tyre: str = "fiala"
    mu: float = 1.0
    wind_lever: float = 0.3

    @property
    def J1(self) -> float:
        """Wheel-side inertia J_SW + J_H, kg m^2."""
        return self.J_SW + self.J_H

    @property
    def J2(self) -> float:
        """Shaft-side inertia J_S + n^2 J_M, kg m^2."""
        return self.J_S + self.belt_ratio**2 * self.J_M

    @property
    def trail_gain(self) -> float:
        """Road torque per front lateral force, N m/N (0 without the trail model)."""
        if self.road_torque != "trail":
            return 0.0
        return -self.assist * self.trail / self.steering_ratio


@dataclass(frozen=True)
class Impedances(Checked, keys={"k_H": "human.k", "b_H": "human.b", "k_A": "human.k",
                                "b_A": "human.b"}, label="impedance {field}"):
    """Human and automation impedances: stiffness N m/rad, damping N m s/rad."""

    k_H: float = 3.0
    b_H: float = 0.5
    k_A: float = 3.0
    b_A: float = 0.5

    @property
    def ratio(self) -> float:
        """Impedance ratio rho = k_A / k_H."""
        return self.k_A / self.k_H

    def as_array(self) -> tuple[float, float, float, float]:
        return (self.k_H, self.b_H, self.k_A, self.b_A)

    @classmethod
    def from_ratio(cls, k_H: float, b_H: float, rho: float) -> Impedances:
        """z_A = rho z_H."""
        return cls(k_H, b_H, rho * k_H, rho * b_H)

    @classmethod
    def for_mode(cls, cfg: Config, mode: str) -> Impedances:
        if mode not in MODES:
            raise ConfigError("--mode", mode, "must be one of " + ", ".join(MODES))
        return cls.from_ratio(cfg["human.k"], cfg["human.b"], cfg[f"modes.{mode}"])


@dataclass(frozen=True)
class Weights(Checked, prefix="human.", label="weight {field}"):  # both agents: same rules
    """One agent's cost weights (w_R, w_L, w_theta), dimensionless."""

    w_R: float
    w_L: float
    w_theta: float = 1.0

    @property
    def q(self) -> float:
        """Total path weight q = w_R + w_L."""
        return self.w_R + self.w_L

    @classmethod
    def convention(cls, w_R: float, w_theta: float = 1.0) -> Weights:
        """The maps' convention w_L = 1 - w_R."""
        if not 0.0 <= float(w_R) <= 1.0:
            raise ConfigError("w_R", w_R, "must lie in [0, 1] (w_L = 1 - w_R)")
        return cls(float(w_R), 1.0 - float(w_R), w_theta)


@dataclass(frozen=True)
class MPCSettings(Settings, prefix="mpc."):
    """Horizon and timing of the agents' MPC (game.md)."""

    dt: float = 0.02
    sim_dt: float = 0.002
    n_predict: int = 100
    n_control: int = 20
    theta_max: float | None = 1.0
    #: The agents' prediction model: "linear" (the ZOH game of game.md) or
    #: "nonlinear" (nonlinear_game.md).
    prediction: str = "linear"

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.n_predict % self.n_control:
            raise ConfigError("mpc.n_control", self.n_control,
                              f"must divide mpc.n_predict = {self.n_predict}")
        r = self.dt / self.sim_dt
        if round(r) < 1 or abs(r - round(r)) > 1e-9 * r:
            raise ConfigError("mpc.sim_dt", self.sim_dt,
                              f"must divide mpc.dt = {self.dt:g} a whole number of times")

    @property
    def block(self) -> int:
        """Prediction steps per move, N_p / N_c."""
        return self.n_predict // self.n_control

    @property
    def steps_per_update(self) -> int:
        """Plant steps per game update, dt / sim_dt."""
        return round(self.dt / self.sim_dt)
