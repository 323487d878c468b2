"""A game driver that is not the automation's model of it (drivers.md, ``game`` with deviations).

The driver is an MPC player of game.md whose own parameters differ from
``human.*``: its arm (``driver.k``, ``driver.b``: the plant's arm, and the arm
its own prediction model has), its effort weight ``driver.w_theta``, its
preview ``driver.n_predict`` (move blocking of N_p/N_c steps per move kept),
and an Ornstein-Uhlenbeck noise of standard deviation ``driver.intent_noise``
(rad) and correlation time ``driver.noise_tau`` (s) on the intent it applies,
seeded by ``driver.seed``. It solves *its own* game: its true parameters, the
automation's true weights and impedance (it feels the automation through the
wheel), each agent's picture of the obstacle as it perceives it, at the true
state; it applies the first move of that equilibrium after its reaction
delay, plus the noise. The automation meanwhile solves its own game with its
model (:class:`~hsc_verify.sim.engine.SteppedRun`: a driver that does not play
the model's game).

Its equilibria are certified in its own game (:meth:`OwnGameDriver.certificates`).
The noise starts from its stationary distribution: n_0 ~ N(0, sigma^2), then
n_{j+1} = e^{-dt/tau} n_j + sigma sqrt(1 - e^{-2 dt/tau}) xi_j, exact for the
continuous process sampled at the updates.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np

from ..params import Impedances, Weights
from ..plant.linear import NX
from ..settings import Settings
from ..solvers.base import AbstractNashSolver
from .driver import Driver, DriverMove
from .kinds import PlantKind
from .paths import PathSchedule
from .result import certify_grouped
from .setup import Setup
from .sides import GameCache, GameSide, game_side

__all__ = ["DriverDeviations", "OwnGameDriver"]


@dataclass(frozen=True)
class DriverDeviations(Settings, prefix="driver."):
    """How a game driver differs from the automation's model (``driver.*``; None: as ``human.*``).

    Attributes
    ----------
    k, b
        Arm stiffness N m/rad and damping N m s/rad.
    w_theta
        Weight on its intent effort.
    n_predict
        Its own preview N_p,H (a multiple of N_p / N_c).
    intent_noise
        sigma of the OU noise on its applied intent, rad (0: none).
    noise_tau
        Correlation time of the noise, s.
    seed
        Seed of the noise.
    """

    k: float | None = None
    b: float | None = None
    w_theta: float | None = None
    n_predict: int | None = None
    intent_noise: float = 0.0
    noise_tau: float = 0.5
    seed: int = 0

    def none_for(self, model: Setup) -> bool:
        """True when every deviation equals the model's value (the default driver)."""
        cfg = model.cfg
        return ((self.k is None or self.k == cfg["human.k"])
                and (self.b is None or self.b == cfg["human.b"])
                and (self.w_theta is None or self.w_theta == cfg["human.w_theta"])
                and (self.n_predict is None or self.n_predict == cfg["mpc.n_predict"])
                and self.intent_noise == 0.0)

    def setup(self, model: Setup) -> Setup:
        """The driver's own model: its arm, its effort weight, its preview."""
        cfg, mpc = model.cfg, model.mpc
        k = cfg["human.k"] if self.k is None else self.k
        b = cfg["human.b"] if self.b is None else self.b
        updates = {"human.k": k, "human.b": b}
        if self.w_theta is not None:
            updates["human.w_theta"] = self.w_theta
        if self.n_predict is not None:
            block = mpc.n_predict // mpc.n_control
            updates["mpc.n_predict"] = self.n_predict
            updates["mpc.n_control"] = self.n_predict // block
        za = model.impedances  # the automation's true impedance
        z = Impedances(k, b, za.k_A, za.b_A)
        return Setup.build(cfg.with_values(updates), model.mode, impedances=z)


class OwnGameDriver(Driver):
    """A game driver with its own model (module docstring).

    Parameters
    ----------
    model
        The automation's model of the run (its Setup).
    deviations
        The driver's own parameters.
    solver
        The equilibrium solver of its game (copied: its warm start is its own).
    plant
        The plant of the run (its paths are formed in advance on the linear one).
    delay
        Its reaction delay in updates.
    """

    plays_game = False

    def __init__(self, model: Setup, deviations: DriverDeviations, solver: AbstractNashSolver,
                 plant: PlantKind, delay: int) -> None:
        self.deviations = dev = deviations
        self.own = own = dev.setup(model)
        self.impedances = own.impedances
        self.solver = copy.deepcopy(solver)
        self.delay = int(delay)
        self._paths = PathSchedule(own, in_advance=plant is PlantKind.LINEAR)
        self._games = GameCache(own.game.weighted, 64)
        self._side: GameSide | None = None
        self._w_H = own.human(0.5)
        self.reset(0, self._w_H)

    def reset(self, n_updates: int, w_H: Weights) -> None:
        own, dev = self.own, self.deviations
        self._w_H = Weights(w_H.w_R, w_H.w_L, own.cfg["human.w_theta"])
        self.solver.reset()
        self._paths.reset()
        nc = own.mpc.n_control
        self._first = np.zeros(n_updates)
        self._X0 = np.empty((n_updates, NX))
        self._B, self._U = np.empty((n_updates, 2 * nc)), np.empty((n_updates, 2 * nc))
        self._war = np.empty(n_updates)
        self._noise = np.zeros(n_updates)
        if dev.intent_noise > 0 and n_updates:
            rng = np.random.default_rng(dev.seed)
            a = math.exp(-own.mpc.dt / dev.noise_tau)
            xi = rng.standard_normal(n_updates)
            n = self._noise
            n[0] = dev.intent_noise * xi[0]
            c = dev.intent_noise * math.sqrt(1.0 - a * a)
            for j in range(1, n_updates):
                n[j] = a * n[j - 1] + c * xi[j]

    @property
    def noise(self) -> np.ndarray:
        """The run's intent noise at every update, rad (a copy)."""
        return self._noise.copy()

    def begin_window(self, w_ar: float) -> None:
        own, v = self.own, self._paths.view()
        self._w_ar = w_ar
        qp = None if own.nonlinear_prediction else self._games.get(self._w_H,
                                                                   own.automation(w_ar))
        self._side = game_side(own, self._w_H, own.automation(w_ar), self.solver, qp,
                               v.b_amplitude, v.SG, v.left_paths_at)

    def move(self, j: int, x: np.ndarray, X: float) -> DriverMove:
        if self._side is None:
            raise RuntimeError("begin_window() before move()")
        if not self._paths.in_advance:
            self._paths.at_update(j, X)
        res, b = self._side.solve(j, x)
        self._X0[j], self._B[j], self._U[j], self._war[j] = x, b, res.U, self._w_ar
        u = res.U[0]
        if self.delay:
            self._first[j] = u
            u = self._first[j - self.delay] if j >= self.delay else 0.0
        return DriverMove(float(u + self._noise[j]), res, b, self._side.game)

    def certificates(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(J, kkt, gap) of the driver's equilibria in its own game.

        Raises
        ------
        NotImplementedError
            With nonlinear prediction (its own nonlinear game is not certified yet).
        """
        own = self.own
        if own.nonlinear_prediction:
            raise NotImplementedError("a game driver's own nonlinear game is not certified yet")
        return certify_grouped(
            lambda key: self._games.get(self._w_H, own.automation(key[0])), self._war,
            self._U, self._X0 @ own.game.Phi.T, self._paths.left_paths(slice(None)), self._B)
