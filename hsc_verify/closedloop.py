"""Closed-loop runs: the game solved every ``mpc.dt``, the plant stepped at ``mpc.sim_dt``.

Time-major arrays throughout: samples k = 1..N after each plant step; updates
j = 0..N/steps_per_update - 1 at plant steps k = j * steps_per_update.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from .config import Config
from .game import HorizonGame, UpdateData, WeightedGame
from .params import Impedances, MPCSettings, PlantParams, Scenario, Weights
from .plant import IY, LinearPlant, linear_plant, zoh
from .scenario import clearance_metrics, path_shape, preferred_path
from .solvers.status import NashResult, SolverError, Status

__all__ = ["LinearStepper", "RunResult", "Setup", "run", "simulate"]


class Stepper(Protocol):
    """A plant the closed loop can step with inputs held over a block of steps."""

    def reset(self) -> tuple[np.ndarray, float]: ...

    def advance(self, u: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]: ...


class LinearStepper:
    """Exact ZOH steps of the linear plant; a block of n steps is one product."""

    def __init__(self, plant: LinearPlant, sim_dt: float, n_block: int) -> None:
        Ad, Bd = zoh(plant.A, plant.B, sim_dt)
        self.v_x, self.sim_dt, self.n_block = plant.params.v_x, sim_dt, n_block
        P = np.empty((n_block, 8, 8))
        Q = np.empty((n_block, 8, 3))
        Pk, Qk = np.eye(8), np.zeros((8, 3))
        for k in range(n_block):
            Qk = Ad @ Qk + Bd
            Pk = Ad @ Pk
            P[k], Q[k] = Pk, Qk
        self._P = P.reshape(n_block * 8, 8)
        self._Q = Q.reshape(n_block * 8, 3)
        self.x = np.zeros(8)
        self.X = 0.0

    def reset(self) -> tuple[np.ndarray, float]:
        self.x = np.zeros(8)
        self.X = 0.0
        return self.x, self.X

    def block_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """(P, Q) with the block's stacked states = P x + Q [theta_H, theta_A] (tau_V = 0)."""
        return self._P, self._Q[:, :2]

    def advance(self, u: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Hold u = [theta_H, theta_A, tau_V] for n plant steps; return samples."""
        if n != self.n_block:
            raise ValueError(f"n = {n}: this stepper advances blocks of {self.n_block}")
        xs = (self._P @ self.x + self._Q @ u).reshape(n, 8)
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
            from .nonlinear import NonlinearStepper

            return NonlinearStepper(self.params, self.impedances, self.mpc.sim_dt,
                                    self.mpc.steps_per_update,
                                    rtol=self.cfg["sim.rtol"], atol=self.cfg["sim.atol"])
        raise ValueError(f"plant = {kind!r}: must be 'linear' or 'nonlinear'")


@dataclass
class RunResult:
    """Time histories and metrics of one closed-loop run (time-major)."""

    t: np.ndarray          # (N,) s
    x: np.ndarray          # (N, 8) lateral states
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


def run(setup: Setup, w_hr: float | Weights, w_ar: float, solver: Any, plant: str = "linear",
        certify: bool = True, policy: Any = None, progress: Callable[[int, int], None] | None = None
        ) -> RunResult:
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
        called every ``adapt.hold_steps`` plant steps.
    progress
        Called as ``progress(done, total)`` after each update.

    Raises
    ------
    SolverError
        When an update's solve fails (names the update and the cause).
    """
    mpc, sc, game = setup.mpc, setup.scenario, setup.game
    spu = mpc.steps_per_update
    N = setup.n_steps
    M = N // spu
    Np, nc = mpc.n_predict, mpc.n_control
    w_H = w_hr if isinstance(w_hr, Weights) else setup.human(w_hr)
    stepper = setup.make_stepper(plant)
    x, X = stepper.reset()
    solver.reset()
    fast = hasattr(solver, "solve_rhs")
    A_off = sc.offset
    xs = np.empty((N, 8))
    Xs = np.empty(N)
    X0s = np.empty((M, 8))
    Sig = np.empty((M, Np))
    SG = np.empty((M, 2 * nc))
    Bs = np.empty((M, 2 * nc))
    resid = np.full(M, np.nan)
    stime = np.empty(M)
    Us = np.empty((M, 2 * nc))
    wars = np.empty(M)
    kpred = np.arange(1, Np + 1) * mpc.dt * setup.params.v_x
    if plant == "linear":  # X is known in advance: all path windows at once
        Xu = setup.params.v_x * mpc.sim_dt * spu * np.arange(M)
        Sig[:] = path_shape(sc, Xu[:, None] + kpred[None, :])
        SG[:] = Sig @ game.G
    hold = setup.cfg["adapt.hold_steps"]
    cur_w = float(w_ar)
    wg = setup.weighted(w_H, setup.automation(cur_w))
    coefA, GtPhi = wg.coef * A_off, wg.GtPhi
    KT = setup.params.K_T
    Phi = game.Phi
    ui = np.empty((M, 2))
    linear = plant == "linear"
    if linear:
        P_blk, Q_blk = stepper.block_matrices()
    for j in range(M):
        k0 = j * spu
        if policy is not None and k0 > 0 and k0 % hold == 0:
            win = xs[k0 - hold:k0]
            X_k0 = setup.params.v_x * mpc.sim_dt * k0 if linear else X  # X after step k0
            cur_w = float(policy.decide(k0, {"x": x, "X": X_k0,
                                             "tau_T": KT * (win[:, 0] - win[:, 2]),
                                             "w_AR": cur_w, "w_hr": w_H.w_R, "setup": setup}))
            wg = setup.weighted(w_H, setup.automation(cur_w))
            coefA, GtPhi = wg.coef * A_off, wg.GtPhi
        if not linear:
            Sig[j] = path_shape(sc, X + kpred)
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
        wars[j] = cur_w
        stime[j] = res.solve_time
        resid[j] = res.residual_norm
        uj = ui[j]
        uj[0], uj[1] = U[0], U[nc]
        if linear:  # the whole block of ZOH steps is one product (LinearStepper.advance)
            bx = (P_blk @ x + Q_blk @ uj).reshape(spu, 8)
        else:
            bx, bX = stepper.advance(np.array([uj[0], uj[1], 0.0]), spu)
            Xs[k0:k0 + spu] = bX
            X = bX[-1]
        xs[k0:k0 + spu] = bx
        x = bx[-1]
        if not math.isfinite(x @ x):  # non-finite (or |x| > 1e154): the plant blew up
            raise SolverError("plant", j, Status.NONFINITE, "state after the update's plant steps")
        if progress is not None:
            progress(j + 1, M)
    if linear:
        Xs[:] = setup.params.v_x * mpc.sim_dt * np.arange(1, N + 1)
    X = float(X)
    tau = KT * (xs[:, 0] - xs[:, 2])
    intents = np.repeat(ui, spu, axis=0)
    J = np.empty((M, 2))
    kkt = np.full(M, np.nan)
    gap = np.full(M, np.nan)
    S = X0s @ Phi.T
    R = A_off * Sig
    for w in np.unique(wars):
        rows = np.flatnonzero(wars == w)
        g = setup.weighted(w_H, setup.automation(float(w)))
        if certify:
            J[rows], kkt[rows], gap[rows] = g.certify_batch(Us[rows], S[rows], R[rows], Bs[rows])
        else:
            J[rows] = g.costs_batch(Us[rows], S[rows], R[rows])
    t = np.arange(1, N + 1) * mpc.sim_dt
    out = RunResult(t, xs, Xs, tau, intents, np.arange(M) * mpc.dt, J, kkt, gap, resid,
                    stime, Us, wars)
    out.metrics = metrics(setup, out, w_H)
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
    from .solvers.clarabel_qp import ClarabelSolver
    from .solvers.exact import ExactSolver, StackedSolver

    if name == "exact":
        return ExactSolver()
    if name == "clarabel":
        return ClarabelSolver()
    if name == "stacked":
        return StackedSolver()
    if name == "ibr":
        from .solvers.ibr import IBRSettings, IBRSolver

        return IBRSolver(IBRSettings.from_config(cfg))
    if name == "cgmres":
        from .solvers.cgmres import CGMRESSettings, CGMRESSolver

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

