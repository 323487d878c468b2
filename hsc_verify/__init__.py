"""hsc_verify: haptic shared control, the agents' Nash equilibrium, and proofs of its numbers.

The names below are the public API and stay stable. The data flow is
``config`` → ``plant`` (continuous model, :class:`DiscretePlant`) → ``game``
(horizon game, potential QP, certificates) → ``solvers`` (one contract,
:class:`AbstractNashSolver`) → ``sim`` (:class:`Setup`, :func:`run`) →
``maps`` · ``estimate`` · ``adapt`` · ``analysis`` → ``reports``.

Examples
--------
>>> import hsc_verify as hv
>>> cfg = hv.load_config()
>>> r = hv.simulate(cfg, "neutral", w_hr=0.2, w_ar=0.2)
>>> r.metrics["collision"]
False

Every name is imported on first use, so ``import hsc_verify`` stays light.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from ._version import __version__ as __version__

#: Every public name and the module it comes from, imported on first use (PEP 562),
#: so that ``import hsc_verify`` (and the command line's refusals, ``--help``) stays
#: light: the models, solvers and filters load only when a name is used.
_LAZY: dict[str, str] = {
    "make_policy": "adapt.policies", "simulate": "api", "Config": "config",
    "ConfigError": "config", "load_config": "config", "HorizonGame": "game.horizon",
    "Certificate": "game.potential", "UpdateData": "game.potential",
    "WeightedGame": "game.potential", "compute_map": "maps.sweep", "MODES": "params",
    "Impedances": "params", "MPCSettings": "params", "PlantParams": "params",
    "Weights": "params", "DiscretePlant": "plant.discrete", "zoh": "plant.discrete",
    "LinearPlant": "plant.linear", "linear_plant": "plant.linear",
    "Scenario": "scenario.obstacle", "RunResult": "sim", "Setup": "sim",
    "SteppedRun": "sim", "run": "sim", "SOLVERS": "solvers",
    "AbstractNashSolver": "solvers", "make_solver": "solvers",
    "NashResult": "solvers.status", "SolverError": "solvers.status",
    "Status": "solvers.status",
    **{name: "analysis" for name in (
        "StabilityVerdict", "PassivityVerdict", "closed_loop", "lyapunov_certificate",
        "simulate_decay", "plant_poles", "port_system", "frequency_sweep", "ifp_index",
        "passivity_verdict", "check_stability", "check_passivity")},
}

if TYPE_CHECKING:  # the same names, for type checkers and editors
    from .adapt.policies import make_policy as make_policy
    from .analysis import PassivityVerdict as PassivityVerdict
    from .analysis import StabilityVerdict as StabilityVerdict
    from .analysis import check_passivity as check_passivity
    from .analysis import check_stability as check_stability
    from .analysis import closed_loop as closed_loop
    from .analysis import frequency_sweep as frequency_sweep
    from .analysis import ifp_index as ifp_index
    from .analysis import lyapunov_certificate as lyapunov_certificate
    from .analysis import passivity_verdict as passivity_verdict
    from .analysis import plant_poles as plant_poles
    from .analysis import port_system as port_system
    from .analysis import simulate_decay as simulate_decay
    from .api import simulate as simulate
    from .config import Config as Config
    from .config import ConfigError as ConfigError
    from .config import load_config as load_config
    from .game.horizon import HorizonGame as HorizonGame
    from .game.potential import Certificate as Certificate
    from .game.potential import UpdateData as UpdateData
    from .game.potential import WeightedGame as WeightedGame
    from .maps.sweep import compute_map as compute_map
    from .params import MODES as MODES
    from .params import Impedances as Impedances
    from .params import MPCSettings as MPCSettings
    from .params import PlantParams as PlantParams
    from .params import Weights as Weights
    from .plant.discrete import DiscretePlant as DiscretePlant
    from .plant.discrete import zoh as zoh
    from .plant.linear import LinearPlant as LinearPlant
    from .plant.linear import linear_plant as linear_plant
    from .scenario.obstacle import Scenario as Scenario
    from .sim import RunResult as RunResult
    from .sim import Setup as Setup
    from .sim import SteppedRun as SteppedRun
    from .sim import run as run
    from .solvers import SOLVERS as SOLVERS
    from .solvers import AbstractNashSolver as AbstractNashSolver
    from .solvers import make_solver as make_solver
    from .solvers.status import NashResult as NashResult
    from .solvers.status import SolverError as SolverError
    from .solvers.status import Status as Status

__all__ = [
    "MODES",
    "SOLVERS",
    "AbstractNashSolver",
    "Certificate",
    "Config",
    "ConfigError",
    "DiscretePlant",
    "HorizonGame",
    "Impedances",
    "LinearPlant",
    "MPCSettings",
    "NashResult",
    "PassivityVerdict",
    "PlantParams",
    "RunResult",
    "Scenario",
    "Setup",
    "SolverError",
    "StabilityVerdict",
    "Status",
    "SteppedRun",
    "UpdateData",
    "WeightedGame",
    "Weights",
    "__version__",
    "check_passivity",
    "check_stability",
    "closed_loop",
    "compute_map",
    "frequency_sweep",
    "ifp_index",
    "linear_plant",
    "load_config",
    "lyapunov_certificate",
    "make_policy",
    "make_solver",
    "passivity_verdict",
    "plant_poles",
    "port_system",
    "run",
    "simulate",
    "simulate_decay",
    "zoh",
]


def __getattr__(name: str) -> Any:
    """Import a public name on first use (PEP 562)."""
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
