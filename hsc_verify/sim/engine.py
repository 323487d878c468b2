"""Closed-loop runs: the game solved every ``mpc.dt``, the plant stepped at ``mpc.sim_dt``.

Time-major arrays throughout: samples k = 1..N after each plant step; updates
j = 0..N/steps_per_update - 1 at plant steps k = j * steps_per_update.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from ..config import Config
from ..game.horizon import HorizonGame
from ..game.potential import UpdateData, WeightedGame
from ..params import Impedances, MPCSettings, PlantParams, Scenario, Weights
from ..plant.linear import IY, NU, NX, LinearPlant, linear_plant
from ..scenario.obstacle import clearance_metrics, path_shape, preferred_path
from ..solvers.status import NashResult, SolverError, Status

__all__ = ["LinearStepper", "RunResult", "Setup", "SteppedRun", "Window", "run",
           "run_update_data", "simulate"]


class Stepper(Protocol):
    """A plant the closed loop can step with inputs held over a block of steps."""

    def reset(self, x0: np.ndarray | None = None) -> tuple[np.ndarray, float]: ...

    def advance(self, u: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]: ...


class LinearStepper:
    """Exact ZOH steps of the linear plant; a block of n steps is one product."""

    def __init__(self, plant: LinearPlant, sim_dt: float, n_block: int) -> None:
        self.v_x, self.sim_dt, self.n_block = plant.params.v_x, sim_dt, n_block
        P, Q = plant.discrete(sim_dt).held(n_block)
        self._P = P.reshape(n_block * NX, NX)
        self._Q = Q.reshape(n_block * NX, NU)
        self.x = np.zeros(NX)
        self.X = 0.0

    def reset(self, x0: np.ndarray | None = None) -> tuple[np.ndarray, float]:
        """Restart at X = 0 from rest, or from the lateral state ``x0`` (NX,)."""
        self.x = np.zeros(NX) if x0 is None else np.array(x0, dtype=float).reshape(NX)
        self.X = 0.0
        return self.x, self.X

    def block_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """(P, Q) with the block's stacked states = P x + Q [theta_H, theta_A] (tau_V = 0)."""
        return self._P, self._Q[:, :2]

    def advance(self, u: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Hold u = [theta_H, theta_A, tau_V] for n plant steps; return samples."""
        if n != self.n_block:
            raise ValueError(f"n = {n}: this stepper advances blocks of {self.n_block}")
        xs = (self._P @ self.x + self._Q @ u).reshape(n, NX)
        Xs = self.X + self.v_x * self.sim_dt * np.arange(1, n + 1)
        self.x, self.X = xs[-1], float(Xs[-1])
        return xs, Xs


@dataclass(frozen=True, eq=False)
class Setup:
    """Everything a run of one mode needs, built once (the mode's model)."""

    cfg: Config
    mode: str
    params: PlantParams
    impedances: Impedances
    plant: LinearPlant
    mpc: MPCSettings
    scenario: Scenario
    game: HorizonGame
    _games: dict = field(default_factory=dict, repr=False, compare=False)

    @classmethod
    def build(cls, cfg: Config, mode: str) -> Setup:
        params = PlantParams.from_config(cfg)
        z = Impedances.for_mode(cfg, mode)
        plant = linear_plant(params, z)
        mpc = MPCSettings.from_config(cfg)
        return cls(cfg, mode, params, z, plant, mpc, Scenario.from_config(cfg),
                   HorizonGame.build(plant, mpc))

    def weighted(self, w_H: Weights, w_A: Weights) -> WeightedGame:
        """The weighted game of a weight pair, cached (with its factorisations)."""
        key = (w_H, w_A)
        wg = self._games.get(key)
        if wg is None:
            wg = self._games[key] = self.game.weighted(w_H, w_A)
        return wg

    @property
    def prediction_X(self) -> np.ndarray:
        """Offsets v_x k dt (k = 1..N_p) of the prediction points from X0, m."""
        return np.arange(1, self.mpc.n_predict + 1) * self.mpc.dt * self.params.v_x

    def update_data(self, x0: np.ndarray, X0: float) -> UpdateData:
        """The game data of an update at lateral state x0 and position X0 (m)."""
        r_L = self.scenario.offset * path_shape(self.scenario, X0 + self.prediction_X)
        return UpdateData(self.game.Phi @ x0, -r_L, r_L)

    @property
    def n_steps(self) -> int:
        return round(self.scenario.duration / self.mpc.sim_dt)

    def human(self, w_hr: float) -> Weights:
        return Weights.convention(w_hr, self.cfg["human.w_theta"])

    def automation(self, w_ar: float) -> Weights:
        return Weights.convention(w_ar, self.cfg["automation.w_theta"])

    def make_stepper(self, kind: str) -> Stepper:
        if kind == "linear":
            return LinearStepper(self.plant, self.mpc.sim_dt, self.mpc.steps_per_update)
        if kind == "nonlinear":
            from ..plant.nonlinear import NonlinearStepper

            return NonlinearStepper(self.params, self.impedances, self.mpc.sim_dt,
                                    self.mpc.steps_per_update,
                                    rtol=self.cfg["sim.rtol"], atol=self.cfg["sim.atol"])
        raise ValueError(f"plant = {kind!r}: must be 'linear' or 'nonlinear'")


@dataclass
class RunResult:
    """Time histories and metrics of one closed-loop run (time-major)."""

    t: np.ndarray          # (N,) s
    x: np.ndarray          # (N, NX) lateral states
    X: np.ndarray          # (N,) m
    tau_T: np.ndarray      # (N,) N m
    intents: np.ndarray    # (N, 2) rad, held intents theta_H, theta_A
    t_update: np.ndarray   # (M,) s
    J: np.ndarray          # (M, 2) equilibrium costs J_H*, J_A*
    kkt: np.ndarray        # (M,)
    gap: np.ndarray        # (M,)
    residual: np.ndarray   # (M,) solver's own residual
    solve_time: np.ndarray  # (M,) s
    U: np.ndarray          # (M, 2 N_c) the solutions
    w_AR: np.ndarray       # (M,) automation weight in force at each update
    metrics: dict[str, Any] = field(default_factory=dict)

    @property
    def y(self) -> np.ndarray:
        return self.x[:, IY]


@dataclass(frozen=True)
class Window:
    """The samples and updates of one window of plant steps [k0, k1).

    Attributes
    ----------
    k0, k1
        First plant step of the window and the step after its last.
    x
        (k1 - k0, NX) states after plant steps k0 + 1..k1.
    tau_T
        (k1 - k0,) torque-sensor readings K_T (theta_SW - theta_S), N m.
    J
        (n_updates, 2) equilibrium costs J_H*, J_A* of the window's updates.
    w_AR
        The automation's weight in force during the window.
    """

    k0: int
    k1: int
    x: np.ndarray
    tau_T: np.ndarray
    J: np.ndarray
    w_AR: float


class SteppedRun:
    """The closed loop of one mode, advanced a window of plant steps at a time.

    This is the one closed-loop engine: :func:`run` drives it (with an optional
    adaptation policy between windows), and the reinforcement-learning
    environment drives it decision by decision.

    Parameters
    ----------
    setup
        The mode's built model.
    solver
        Equilibrium solver (default: a new :class:`~hsc_verify.solvers.exact.ExactSolver`);
        ``solve_rhs(wg, b)`` is used when it has one, else ``solve(wg, d)``.
    plant
        ``"linear"`` (exact ZOH; the path windows are known in advance) or
        ``"nonlinear"`` (the simulator of :mod:`hsc_verify.plant.nonlinear`).
    weighted
        Provider of the weighted game of a weight pair. Default: a private
        cache of ``cache_size`` entries, least recently used evicted (a
        continuous policy makes a new weight at every decision); :func:`run`
        passes the Setup's cache, which keeps factorisations across runs.
    cache_size
        Size of the default cache.
    """

    def __init__(self, setup: Setup, solver: Any = None, plant: str = "linear",
                 weighted: Callable[[Weights, Weights], WeightedGame] | None = None,
                 cache_size: int = 64) -> None:
        if solver is None:
            from ..solvers.exact import ExactSolver

            solver = ExactSolver()
        self.setup = setup
        self.solver = solver
        self.plant = plant
        self.cache_size = int(cache_size)
        self._provider = weighted
        mpc, sc, game = setup.mpc, setup.scenario, setup.game
        self.spu = mpc.steps_per_update
        self.n_steps = setup.n_steps
        self.n_updates = self.n_steps // self.spu
        M = self.n_updates
        self._kpred = setup.prediction_X
        self._stepper = setup.make_stepper(plant)
        self._linear = plant == "linear"
        if self._linear:  # X is known in advance: every path window at once
            Xu = setup.params.v_x * mpc.sim_dt * self.spu * np.arange(M)
            self._Sig0 = path_shape(sc, Xu[:, None] + self._kpred[None, :])
            self._SG0 = self._Sig0 @ game.G
            self._Xs0 = setup.params.v_x * mpc.sim_dt * np.arange(1, self.n_steps + 1)
            self._P, self._Q = self._stepper.block_matrices()
        self._games: OrderedDict[tuple[Weights, Weights], WeightedGame] = OrderedDict()
        self._fast = hasattr(solver, "solve_rhs")
        self.w_H: Weights | None = None

    # ------------------------------------------------------------------ state
    def reset(self, w_hr: float | Weights, w_ar: float, x0: np.ndarray | None = None) -> None:
        """Start a run at X = 0: human weights ``w_hr``, automation ``w_ar``.

        The lateral state starts at rest, or at ``x0`` (NX,) when given.
        """
        s = self.setup
        self.w_H = w_hr if isinstance(w_hr, Weights) else s.human(float(w_hr))
        self.solver.reset()
        M, N, nc, Np = self.n_updates, self.n_steps, s.mpc.n_control, s.mpc.n_predict
        self.k = 0
        if x0 is None:
            self.x, X0 = self._stepper.reset()
        elif self._linear:
            self.x, X0 = self._stepper.reset(x0)
        else:
            self.x, X0 = self._stepper.reset(np.append(np.asarray(x0, float).reshape(NX), 0.0))
        self._X = float(X0)
        self._xs = np.empty((N, NX))
        if self._linear:
            self._Xs, self._Sig, self._SG = self._Xs0, self._Sig0, self._SG0
        else:
            self._Xs = np.empty(N)
            self._Sig = np.empty((M, Np))
            self._SG = np.empty((M, 2 * nc))
        self._X0s = np.empty((M, NX))
        self._Bs = np.empty((M, 2 * nc))
        self._Us = np.empty((M, 2 * nc))
        self._resid = np.full(M, np.nan)
        self._stime = np.empty(M)
        self._wars = np.empty(M)
        self._J = np.empty((M, 2))
        self._ui = np.empty((M, 2))
        self.w_AR = float(w_ar)

    @property
    def done(self) -> bool:
        """True when all N plant steps have been taken."""
        return self.k >= self.n_steps

    @property
    def X(self) -> float:
        """Longitudinal position after plant step k, m (0 at the start)."""
        if self._linear:
            return float(self._Xs[self.k - 1]) if self.k > 0 else 0.0
        return self._X

    def _weighted(self, w_ar: float) -> WeightedGame:
        assert self.w_H is not None
        w_A = self.setup.automation(w_ar)
        if self._provider is not None:
            return self._provider(self.w_H, w_A)
        key = (self.w_H, w_A)
        wg = self._games.get(key)
        if wg is None:
            wg = self.setup.game.weighted(*key)
            self._games[key] = wg
            if len(self._games) > self.cache_size:
                self._games.popitem(last=False)
        else:
            self._games.move_to_end(key)
        return wg

    # ---------------------------------------------------------------- advance
    def advance(self, n_steps: int, w_ar: float | None = None,
                progress: Callable[[int, int], None] | None = None) -> Window:
        """Take ``n_steps`` plant steps (a whole number of updates; fewer at the end).

        Parameters
        ----------
        n_steps
            Plant steps to take; fewer are taken when the run ends first.
        w_ar
            The automation's weight from the first update of this window on
            (None keeps the current one).
        progress
            Called as ``progress(updates done, total)`` after each update.

        Raises
        ------
        SolverError
            When an update's solve fails or the plant state becomes non-finite.
        """
        if self.w_H is None:
            raise RuntimeError("call reset() before advance()")
        if self.done:
            raise RuntimeError("the run has ended; call reset()")
        spu = self.spu
        if n_steps <= 0 or n_steps % spu:
            raise ValueError(f"n_steps = {n_steps}: must be a positive multiple of {spu}")
        if w_ar is not None:
            self.w_AR = float(w_ar)
        wg = self._weighted(self.w_AR)
        s = self.setup
        nc, M = s.mpc.n_control, self.n_updates
        A_off = s.scenario.offset
        game = s.game
        Phi = game.Phi
        coefA, GtPhi = wg.coef * A_off, wg.GtPhi
        linear, fast, solver = self._linear, self._fast, self.solver
        xs, Sig, SG, ui = self._xs, self._Sig, self._SG, self._ui
        X0s, Bs, Us = self._X0s, self._Bs, self._Us
        if linear:
            P, Q = self._P, self._Q
        k0 = self.k
        j0 = k0 // spu
        j1 = min(M, (k0 + n_steps) // spu)
        x, X = self.x, self._X
        for j in range(j0, j1):
            if not linear:
                Sig[j] = path_shape(s.scenario, X + self._kpred)
                SG[j] = Sig[j] @ game.G
            b = coefA * SG[j] - GtPhi @ x  # = wg.rhs_sigma(SG[j], x, A_off)
            if fast:
                res: NashResult = solver.solve_rhs(wg, b)
            else:
                r_L = A_off * Sig[j]
                res = solver.solve(wg, UpdateData(Phi @ x, -r_L, r_L))
            U = res.U
            if (res.status is not Status.SOLVED and res.status is not Status.FALLBACK) \
                    or not np.isfinite(U).all():
                detail = ", ".join(f"{k}={v}" for k, v in res.info.items())
                st = res.status if res.status not in (Status.SOLVED, Status.FALLBACK) \
                    else Status.NONFINITE
                raise SolverError(getattr(solver, "name", "solver"), j, st, detail)
            X0s[j] = x
            Bs[j] = b
            Us[j] = U
            self._wars[j] = self.w_AR
            self._stime[j] = res.solve_time
            self._resid[j] = res.residual_norm
            uj = ui[j]
            uj[0], uj[1] = U[0], U[nc]
            kj = j * spu
            if linear:  # the whole block of ZOH steps is one product
                bx = (P @ x + Q @ uj).reshape(spu, NX)
            else:
                bx, bX = self._stepper.advance(np.array([uj[0], uj[1], 0.0]), spu)
                self._Xs[kj:kj + spu] = bX
                X = float(bX[-1])
            xs[kj:kj + spu] = bx
            x = bx[-1]
            if not math.isfinite(x @ x):  # non-finite (or |x| > 1e154): the plant blew up
                raise SolverError("plant", j, Status.NONFINITE,
                                  "state after the update's plant steps")
            if progress is not None:
                progress(j + 1, M)
        self.x, self._X = x, X
        k1 = j1 * spu
        self.k = k1
        rows = slice(j0, j1)
        self._J[rows] = wg.costs_batch(Us[rows], X0s[rows] @ Phi.T, A_off * Sig[rows])
        win = xs[k0:k1]
        return Window(k0, k1, win, s.params.K_T * (win[:, 0] - win[:, 2]), self._J[rows],
                      self.w_AR)

    # ----------------------------------------------------------------- result
    def result(self, certify: bool = False) -> RunResult:
        """The finished run as a :class:`RunResult` with its metrics.

        Parameters
        ----------
        certify
            Compute every update's KKT residual and Nash gap (batched per
            weight set, exact per-agent best responses); otherwise NaN.
        """
        if not self.done:
            raise RuntimeError(f"the run is at plant step {self.k} of {self.n_steps}")
        s = self.setup
        N, M = self.n_steps, self.n_updates
        assert self.w_H is not None
        J = self._J.copy()
        kkt = np.full(M, np.nan)
        gap = np.full(M, np.nan)
        if certify:
            S = self._X0s @ s.game.Phi.T
            R = s.scenario.offset * self._Sig
            for w in np.unique(self._wars):
                rows = np.flatnonzero(self._wars == w)
                g = self._weighted(float(w))
                J[rows], kkt[rows], gap[rows] = g.certify_batch(
                    self._Us[rows], S[rows], R[rows], self._Bs[rows])
        xs = self._xs.copy()
        tau = s.params.K_T * (xs[:, 0] - xs[:, 2])
        t = np.arange(1, N + 1) * s.mpc.sim_dt
        out = RunResult(t, xs, self._Xs.copy(), tau, np.repeat(self._ui, self.spu, axis=0),
                        np.arange(M) * s.mpc.dt, J, kkt, gap, self._resid.copy(),
                        self._stime.copy(), self._Us.copy(), self._wars.copy())
        out.metrics = metrics(s, out, self.w_H)
        return out


def run(setup: Setup, w_hr: float | Weights, w_ar: float, solver: Any, plant: str = "linear",
        certify: bool = True, policy: Any = None,
        progress: Callable[[int, int], None] | None = None,
        x0: np.ndarray | None = None) -> RunResult:
    """One closed-loop run of the obstacle scenario.

    Parameters
    ----------
    setup
        The mode's built model (:meth:`Setup.build`); its weighted games and
        their factorisations are cached on it across runs.
    w_hr
        Human's weight on the right path (w_HL = 1 - w_HR), or full Weights.
    w_ar
        Automation's (initial) weight on the right path.
    solver
        An equilibrium solver: ``solve(wg, d) -> NashResult``; solvers with
        ``solve_rhs(wg, b)`` (the exact one) skip building the update data.
    plant
        ``"linear"`` (exact ZOH) or ``"nonlinear"``.
    certify
        Compute every update's KKT residual and Nash gap (batched after the run).
    policy
        None (fixed weights) or an object with ``decide(k, info) -> w_AR``,
        called every ``adapt.hold_steps`` plant steps; ``info`` holds the
        state ``x``, position ``X``, the window's ``tau_T``, the current
        ``w_AR``, the human's ``w_hr`` and the ``setup``.
    progress
        Called as ``progress(done, total)`` after each update.
    x0
        Initial lateral state (NX,), default at rest.

    Raises
    ------
    SolverError
        When an update's solve fails (names the update and the cause).
    """
    sr = SteppedRun(setup, solver, plant, weighted=setup.weighted)
    sr.reset(w_hr, w_ar, x0)
    if policy is None:
        sr.advance(sr.n_steps, progress=progress)
    else:
        hold = setup.cfg["adapt.hold_steps"]
        win = sr.advance(hold, progress=progress)
        while not sr.done:
            assert sr.w_H is not None
            w = float(policy.decide(sr.k, {"x": sr.x, "X": sr.X, "tau_T": win.tau_T,
                                           "w_AR": sr.w_AR, "w_hr": sr.w_H.w_R,
                                           "setup": setup}))
            win = sr.advance(hold, w, progress)
    return sr.result(certify)


def run_update_data(setup: Setup, r: RunResult, every: int = 1) -> list[UpdateData]:
    """The game data (state, paths) of every ``every``-th update of a finished run."""
    out = []
    for j in range(0, len(r.t_update), every):
        k = j * setup.mpc.steps_per_update
        if k == 0:
            out.append(setup.update_data(np.zeros(NX), 0.0))
        else:
            out.append(setup.update_data(r.x[k - 1], float(r.X[k - 1])))
    return out


def metrics(setup: Setup, r: RunResult, w_H: Weights) -> dict[str, Any]:
    """The metrics of game.md and adaptation.md for a finished run."""
    sc = setup.scenario
    m: dict[str, Any] = dict(clearance_metrics(sc, r.X, r.y))
    tau = r.tau_T
    m["max_abs_tau_t"] = float(np.max(np.abs(tau)))
    m["rms_tau_t"] = float(np.sqrt(np.mean(tau**2)))
    mj = r.J.mean(axis=0)
    m["mean_J_H"], m["mean_J_A"] = float(mj[0]), float(mj[1])
    m["mean_J_coop"] = float((mj[0] + mj[1]) / 2)
    m["mean_J_comp"] = float((mj[0] - mj[1]) / 2)
    m["max_kkt_residual"] = _nanmax(r.kkt)
    m["max_nash_gap"] = _nanmax(r.gap)
    m["final_w_AR"] = float(r.w_AR[-1])
    m["int_abs_tau_t"] = float(np.sum(np.abs(tau)) * setup.mpc.sim_dt)
    rbar = preferred_path(sc, r.X, w_H.w_R, w_H.w_L)
    m["rms_lat_err_human"] = float(np.sqrt(np.mean((r.y - rbar) ** 2)))
    return m


def _nanmax(a: np.ndarray) -> float | None:
    if a.size == 0 or np.all(np.isnan(a)):
        return None
    return float(np.nanmax(a))


def make_solver(name: str, cfg: Config) -> Any:
    """Solver object by CLI name: exact, clarabel, ibr, cgmres, stacked."""
    from ..solvers.clarabel_qp import ClarabelSolver
    from ..solvers.exact import ExactSolver, StackedSolver

    if name == "exact":
        return ExactSolver()
    if name == "clarabel":
        return ClarabelSolver()
    if name == "stacked":
        return StackedSolver()
    if name == "ibr":
        from ..solvers.ibr import IBRSettings, IBRSolver

        return IBRSolver(IBRSettings.from_config(cfg))
    if name == "cgmres":
        from ..solvers.cgmres import CGMRESSettings, CGMRESSolver

        return CGMRESSolver(CGMRESSettings.from_config(cfg))
    raise ValueError(f"solver = {name!r}: must be exact, clarabel, ibr, cgmres or stacked")


def simulate(cfg: Config, mode: str, w_hr: float, w_ar: float, solver: str = "exact",
             plant: str = "linear", certify: bool = True, policy: Any = None) -> RunResult:
    """Build the mode's model and run once (convenience for the CLI and scripts)."""
    setup = Setup.build(cfg, mode)
    return run(setup, w_hr, w_ar, make_solver(solver, cfg), plant, certify, policy)


def finite_or_none(v: Any) -> Any:
    """JSON-safe number: non-finite floats become None (never a silent NaN)."""
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v

