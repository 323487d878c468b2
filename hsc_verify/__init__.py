"""hsc_verify: haptic shared control, the agents' Nash equilibrium, and proofs of its numbers.

Public entry points: :func:`load_config`, :class:`PlantParams`,
:func:`linear_plant`, :class:`HorizonGame`, :class:`Setup`, :func:`run`.
"""

from __future__ import annotations

__version__ = "0.1.0"

from .config import Config, ConfigError, load_config
from .game.horizon import HorizonGame
from .game.potential import Certificate, UpdateData, WeightedGame
from .params import MODES, Impedances, MPCSettings, PlantParams, Scenario, Weights
from .plant.discrete import zoh
from .plant.linear import LinearPlant, linear_plant
from .sim.engine import RunResult, Setup, run, simulate

__all__ = [
    "MODES",
    "Certificate",
    "Config",
    "ConfigError",
    "HorizonGame",
    "Impedances",
    "LinearPlant",
    "MPCSettings",
    "PlantParams",
    "RunResult",
    "Scenario",
    "Setup",
    "UpdateData",
    "WeightedGame",
    "Weights",
    "linear_plant",
    "load_config",
    "run",
    "simulate",
    "zoh",
]
