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

from collections.abc import Mapping, Sequence
from enum import StrEnum
from typing import Any

from ..config import Config, ConfigError, validate
from ..solvers.base import AbstractNashSolver
from .driver import Driver
from .kinds import PlantKind
from .own_game import DriverDeviations, OwnGameDriver
from .replay import ReplayDriver
from .setup import Setup
from .two_point import TwoPointDriver, TwoPointSettings

__all__ = ["DriverFamily", "drawn_driver", "make_driver"]


class DriverFamily(StrEnum):
    """``driver.model``: the families of drivers.md (the value is the key's)."""

    GAME = "game"
    TWO_POINT = "two_point"
    REPLAY = "replay"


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
        dev = DriverDeviations.from_config(cfg)
        if dev.none_for(setup):
            return None
        if setup.nonlinear_prediction:
            raise ConfigError("driver.model", "game", "with deviations from human.* is not "
                              "combined with mpc.prediction = nonlinear yet")
        return OwnGameDriver(setup, dev, solver, PlantKind.of(plant), delay)
    if family is DriverFamily.TWO_POINT:
        return TwoPointDriver(setup.scenario, pH, setup.mpc.dt, setup.params.v_x,
                              setup.mpc.theta_max, delay, TwoPointSettings.from_config(cfg))
    if cfg["driver.file"] is None:
        raise ConfigError("driver.model", "replay", "needs driver.file (a CSV of t, theta_H)")
    n_updates = setup.n_steps // setup.mpc.steps_per_update
    return ReplayDriver.from_file(cfg["driver.file"], setup.mpc.dt, n_updates)


def drawn_driver(cfg_values: Mapping[str, Any], keys: Sequence[tuple[str, Any]], mode: str
                 ) -> tuple[Config, Setup, AbstractNashSolver, Driver | None]:
    """(cfg, setup, solver, driver) of a drawn driver (drivers.md, populations): the base
    configuration with the driver's keys, the mode's model, an exact solver and the driver
    of its ``driver.*`` on the linear plant (the one set-up of a population run, shared by
    the population study and population training).

    Raises
    ------
    ConfigError
        A drawn value the configuration refuses.
    """
    from ..solvers.exact import ExactSolver

    cfg = validate({**cfg_values, **dict(keys)})
    setup, solver = Setup.build(cfg, mode), ExactSolver()
    return cfg, setup, solver, make_driver(setup, solver, PlantKind.LINEAR)
