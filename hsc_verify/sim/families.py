"""The driver families of drivers.md by name (``driver.model``), built from the configuration.

``human.*`` is the automation's model of the human and the default driver;
``driver.*`` is the simulated driver. :func:`make_driver` returns the driver
of a configuration for a run, or None for the default game driver (the
model itself: the single-game loop, bit for bit today's run). A ``game``
driver whose every deviation equals ``human.*`` is that default too (one
game, not two).

Which loops a family runs in:

- ``game`` with deviations, ``two_point`` and ``replay`` play no game of the
  automation's model, so the automation solves its own game at every update
  (any QP solver, either plant). They are not combined with an observer or
  the belief game yet (two games per update there already need the driver's
  game to be the model's), and a ``game`` driver with deviations is refused
  with nonlinear prediction (its own nonlinear game is not certified yet).
"""

from __future__ import annotations

from enum import StrEnum

from ..config import Config, ConfigError
from ..solvers.base import AbstractNashSolver
from .driver import Driver
from .kinds import PlantKind
from .own_game import DriverDeviations, OwnGameDriver
from .replay import ReplayDriver
from .setup import Setup
from .two_point import TwoPointDriver, TwoPointSettings

__all__ = ["DriverFamily", "make_driver"]


class DriverFamily(StrEnum):
    """``driver.model``: the families of drivers.md (the value is the key's)."""

    GAME = "game"
    TWO_POINT = "two_point"
    REPLAY = "replay"


def deviations(cfg: Config) -> DriverDeviations:
    """The game driver's deviations of ``driver.*`` (None: as ``human.*``)."""
    return DriverDeviations(k=cfg["driver.k"], b=cfg["driver.b"], w_theta=cfg["driver.w_theta"],
                            n_predict=cfg["driver.n_predict"],
                            intent_noise=cfg["driver.intent_noise"],
                            noise_tau=cfg["driver.noise_tau"], seed=cfg["driver.seed"])


def two_point_settings(cfg: Config) -> TwoPointSettings:
    """The two-point driver's parameters of ``driver.*``."""
    return TwoPointSettings(k_far=cfg["driver.k_far"], k_near=cfg["driver.k_near"],
                            k_integral=cfg["driver.k_integral"],
                            near_distance=cfg["driver.near_distance"],
                            far_time=cfg["driver.far_time"],
                            near_saturation=cfg["driver.near_saturation"], lag=cfg["driver.lag"])


def make_driver(setup: Setup, solver: AbstractNashSolver, plant: PlantKind | str
                ) -> Driver | None:
    """The simulated driver of ``setup.cfg`` (module docstring), or None for the model.

    Parameters
    ----------
    setup
        The automation's model of the run.
    solver
        The run's solver (a game driver with deviations solves its own game
        with a copy of it).
    plant
        The run's plant.

    Raises
    ------
    ConfigError
        For a combination that is refused (module docstring) or a replay file
        that is refused.
    """
    cfg = setup.cfg
    family = DriverFamily(cfg["driver.model"])
    pH = setup.perceptions[0]
    delay = pH.delay_updates(setup.mpc.dt)
    if family is DriverFamily.GAME:
        dev = deviations(cfg)
        if dev.none_for(setup):
            return None
        if setup.nonlinear_prediction:
            raise ConfigError("driver.model", "game", "with deviations from human.* is not "
                              "combined with mpc.prediction = nonlinear yet")
        return OwnGameDriver(setup, dev, solver, PlantKind.of(plant), delay)
    if family is DriverFamily.TWO_POINT:
        return TwoPointDriver(setup.scenario, pH, setup.mpc.dt, setup.params.v_x,
                              setup.mpc.theta_max, delay, two_point_settings(cfg))
    if cfg["driver.file"] is None:
        raise ConfigError("driver.file", None, "is required with driver.model = replay")
    n_updates = setup.n_steps // setup.mpc.steps_per_update
    return ReplayDriver.from_file(cfg["driver.file"], setup.mpc.dt, n_updates)
