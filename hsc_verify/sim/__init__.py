"""The closed loop: the mode's model, the plant steppers, the engine and its results.

:class:`Setup` (:mod:`.setup`) is a mode's model, built once;
:class:`LinearStepper` and :class:`NonlinearStepper` (:mod:`.steppers`) step
the plant; :class:`SteppedRun`, :func:`run` and :func:`simulate`
(:mod:`.engine`) run the closed loop; :class:`RunResult`, :class:`Window` and
:func:`metrics` (:mod:`.result`) are what a run gives; :class:`Observer`,
:class:`Policy`, :class:`DecisionContext` and :class:`Decision` (:mod:`.observer`)
are the seams through which estimation and adaptation plug in; the agents' games
are sides (:mod:`.sides`); :class:`PlantKind` and :class:`AutomationGame`
(:mod:`.kinds`) are the loop's choices.
"""

from .engine import SteppedRun as SteppedRun
from .engine import run as run
from .engine import simulate as simulate
from .kinds import AutomationGame as AutomationGame
from .kinds import PlantKind as PlantKind
from .observer import PRIOR_W_HR as PRIOR_W_HR
from .observer import Decision as Decision
from .observer import DecisionContext as DecisionContext
from .observer import Observer as Observer
from .observer import ObserverTrace as ObserverTrace
from .observer import Policy as Policy
from .result import RunResult as RunResult
from .result import Window as Window
from .result import finite_or_none as finite_or_none
from .result import metrics as metrics
from .result import run_update_data as run_update_data
from .setup import Setup as Setup
from .steppers import LinearStepper as LinearStepper
from .steppers import NonlinearStepper as NonlinearStepper
from .steppers import Stepper as Stepper

__all__ = [
    "PRIOR_W_HR",
    "AutomationGame",
    "Decision",
    "DecisionContext",
    "LinearStepper",
    "NonlinearStepper",
    "Observer",
    "ObserverTrace",
    "PlantKind",
    "Policy",
    "RunResult",
    "Setup",
    "SteppedRun",
    "Stepper",
    "Window",
    "finite_or_none",
    "metrics",
    "run",
    "run_update_data",
    "simulate",
]
