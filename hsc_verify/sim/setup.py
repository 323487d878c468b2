"""The model of one interaction mode, built once for any number of closed-loop runs.

A :class:`Setup` holds the mode's plant, MPC settings, scenario and horizon
game, caches the weighted games (with their factorisations) of the weight
pairs it has seen, forms an update's game data, and builds the plant
steppers of :mod:`hsc_verify.sim.steppers`.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, TypeVar

import numpy as np

from ..config import Config, ConfigError
from ..game.horizon import HorizonGame
from ..game.potential import UpdateData, WeightedGame
from ..params import Impedances, MPCSettings, PlantParams, Weights
from ..plant.linear import LinearPlant, linear_plant
from ..scenario.disturbance import Disturbance
from ..scenario.obstacle import Scenario, path_shape
from ..scenario.perception import Perception
from .kinds import PlantKind
from .steppers import LinearStepper, NonlinearStepper, Stepper

if TYPE_CHECKING:
    from ..game.nl_game import NLUpdateData, NonlinearGame, NonlinearWeightedGame

T = TypeVar("T")

__all__ = ["MAX_WEIGHTED_GAMES", "Setup"]


#: Weighted games a :class:`Setup` keeps (:meth:`Setup.weighted`), the most recently used.
MAX_WEIGHTED_GAMES = 256


@dataclass(frozen=True, eq=False)
class Setup:
    """Everything a run of one mode needs, built once (the mode's model).

    Attributes
    ----------
    cfg
        The validated configuration.
    mode
        The interaction mode.
    params, impedances, plant
        Plant parameters, the mode's impedances and the linear plant.
    mpc
        Horizon and timing.
    scenario
        The obstacle scenario.
    game
        The horizon game (prediction model at ``mpc.dt``).
    perceptions
        (human, automation) pictures of the obstacle (conflicts.md).
    disturbance
        The road disturbance on the plant (conflicts.md).
    """

    cfg: Config
    mode: str
    params: PlantParams
    impedances: Impedances
    plant: LinearPlant
    mpc: MPCSettings
    scenario: Scenario
    game: HorizonGame
    perceptions: tuple[Perception, Perception] = field(
        default_factory=lambda: (Perception(), Perception()))
    disturbance: Disturbance = field(default_factory=Disturbance)
    _games: dict = field(default_factory=dict, repr=False, compare=False)
    _derived: dict = field(default_factory=dict, repr=False, compare=False)

    @classmethod
    def build(cls, cfg: Config, mode: str, impedances: Impedances | None = None) -> Setup:
        """The model of ``mode`` under ``cfg``.

        ``impedances`` replaces the mode's (z_H from ``human.*``, z_A = rho z_H):
        a driver's own model, whose arm is not the automation's model of it
        (drivers.md).
        """
        params = PlantParams.from_config(cfg)
        z = Impedances.for_mode(cfg, mode) if impedances is None else impedances
        plant = linear_plant(params, z)
        mpc = MPCSettings.from_config(cfg)
        _check_finite(f"modes.{mode}", cfg[f"modes.{mode}"], "the linear model",
                      plant.A, plant.B)
        pH, pA = (Perception.from_config(cfg, a) for a in ("human", "automation"))
        for key, p in (("perception.human.delay", pH), ("perception.automation.delay", pA)):
            if p.delay_updates(mpc.dt) * mpc.steps_per_update >= round(
                    cfg["scenario.duration"] / mpc.sim_dt):
                raise ConfigError(key, p.delay, "must be shorter than scenario.duration")
        game = HorizonGame.build(plant, mpc)
        _check_finite("mpc.n_predict", mpc.n_predict, "the horizon game's prediction",
                      game.Phi, game.G)
        return cls(cfg, mode, params, z, plant, mpc, Scenario.from_config(cfg), game,
                   (pH, pA), Disturbance.from_config(cfg))

    def weighted(self, w_H: Weights, w_A: Weights) -> WeightedGame:
        """The weighted game of a weight pair, cached (with its factorisations).

        The :data:`MAX_WEIGHTED_GAMES` most recently used are kept: an adaptive
        policy visits a new w_AR at every decision, and a long-lived worker (a
        study's, the explorer's) otherwise grew by about 0.6 MB per game without
        end (loky restarted evaluation workers for it). A game built again is the
        same to the last digit: its construction and factorisations are deterministic.
        """
        key = (w_H, w_A)
        wg = self._games.pop(key, None)  # re-inserted: the most recent
        if wg is None:
            wg = self.game.weighted(w_H, w_A)
        self._games[key] = wg
        if len(self._games) > MAX_WEIGHTED_GAMES:
            del self._games[next(iter(self._games))]  # the least recently used
        return wg

    def derived(self, key: Hashable, build: Callable[[], T]) -> T:
        """A value derived from this model, built once by ``build()`` and kept under ``key``.

        The one per-Setup memo of the layers above ``sim/`` (the estimator's
        augmented model, the intent filter's window model), so that they keep
        no module-level caches; it lives and dies with the Setup.
        """
        if key not in self._derived:
            self._derived[key] = build()
        return self._derived[key]

    @property
    def nonlinear_prediction(self) -> bool:
        """True when the agents predict with the nonlinear model (``mpc.prediction``)."""
        return self.mpc.prediction == "nonlinear"

    @property
    def nl_game(self) -> NonlinearGame:
        """The mode's nonlinear-prediction game (nonlinear_game.md), built on first use."""
        from ..game.nl_game import NLGameSettings, NonlinearGame

        return self.derived("nl_game", lambda: NonlinearGame.build(
            self.plant, self.mpc, self.game, NLGameSettings.from_config(self.cfg)))

    def nl_weighted(self, w_H: Weights, w_A: Weights) -> NonlinearWeightedGame:
        """The nonlinear game of a weight pair, cached (its CasADi functions are the mode's)."""
        return self.derived(("nl_weighted", w_H, w_A), lambda: self.nl_game.weighted(w_H, w_A))

    def nl_update_data(self, x0: np.ndarray, X0: float) -> NLUpdateData:
        """The nonlinear game's data at lateral state x0 and position X0 (m): the true paths."""
        from ..game.nl_game import NLUpdateData

        r_L = self.scenario.offset * path_shape(self.scenario, X0 + self.prediction_X)
        return NLUpdateData.from_paths(x0, r_L)

    @property
    def prediction_X(self) -> np.ndarray:
        """Offsets v_x k dt (k = 1..N_p) of the prediction points from X0, m."""
        return np.arange(1, self.mpc.n_predict + 1) * self.mpc.dt * self.params.v_x

    def update_data(self, x0: np.ndarray, X0: float) -> UpdateData:
        """The game data of an update at lateral state x0 and position X0 (m).

        The scenario's true paths (both agents' when their perception is the
        truth, conflicts.md).
        """
        r_L = self.scenario.offset * path_shape(self.scenario, X0 + self.prediction_X)
        return UpdateData(self.game.Phi @ x0, -r_L, r_L)

    @property
    def n_steps(self) -> int:
        """Plant steps of a run (scenario duration / ``mpc.sim_dt``)."""
        return round(self.scenario.duration / self.mpc.sim_dt)

    def human(self, w_hr: float) -> Weights:
        """The human's weights for w_HR (w_HL = 1 - w_HR, the configured effort weight)."""
        return Weights.convention(w_hr, self.cfg["human.w_theta"])

    def automation(self, w_ar: float) -> Weights:
        """The automation's weights for w_AR (w_AL = 1 - w_AR, the configured effort weight)."""
        return Weights.convention(w_ar, self.cfg["automation.w_theta"])

    def make_stepper(self, kind: PlantKind | str, impedances: Impedances | None = None
                     ) -> Stepper:
        """A plant stepper: :attr:`PlantKind.LINEAR` (exact ZOH) or ``NONLINEAR`` (CVODES).

        ``impedances`` replaces the mode's in the plant (a driver's true arm,
        drivers.md); the models of the game keep the mode's.

        Raises
        ------
        ValueError
            An unknown plant name.
        """
        kind = PlantKind.of(kind)
        z = self.impedances if impedances is None else impedances
        if kind is PlantKind.LINEAR:
            dt = self.mpc.sim_dt
            plant = self.plant if z == self.impedances else linear_plant(self.params, z)
            return LinearStepper(plant, dt, self.mpc.steps_per_update,
                                 self.derived(("zoh", dt, z), lambda: plant.discrete(dt)))
        return NonlinearStepper(self.params, z, self.mpc.sim_dt,
                                self.mpc.steps_per_update,
                                rtol=self.cfg["sim.rtol"], atol=self.cfg["sim.atol"])


def _check_finite(key: str, value: object, what: str, *arrays: np.ndarray) -> None:
    """Refuse a derived model whose matrices overflow (one line naming a key).

    The keys' physical ranges keep the models finite; this is the guard
    behind them (a combination of extreme values can still overflow).
    """
    for a in arrays:
        if not np.isfinite(a).all():
            raise ConfigError(key, value, f"{what} has non-finite entries: the plant, human"
                              " and mode values together exceed what double precision can model")

