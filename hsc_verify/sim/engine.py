"""The closed-loop engine: the game solved every ``mpc.dt``, the plant stepped at ``mpc.sim_dt``.

:class:`SteppedRun` is the one closed loop, advanced a window of plant steps
at a time; :func:`run` drives it (fixed weights or an adaptation policy) and
certifies every update after the run; :func:`simulate` builds the mode's
model and runs once. The model is :class:`~hsc_verify.sim.setup.Setup`, the
plants are :mod:`hsc_verify.sim.steppers`, the outcome is
:class:`~hsc_verify.sim.result.RunResult`.

Every update's solve goes through the solver contract
(:meth:`~hsc_verify.solvers.base.AbstractNashSolver.solve_rhs` with the right-hand
side formed here); its status must be one the run accepts (``accept``,
default :data:`~hsc_verify.solvers.status.ACCEPT_DEFAULT`: solved, or the exact
fallback's), else the run stops with a :class:`SolverError` naming the update.

Time-major arrays throughout: samples k = 1..N after each plant step; updates
j = 0..N/steps_per_update - 1 at plant steps k = j * steps_per_update.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Callable
from typing import Any

import numpy as np

from ..config import Config
from ..game.potential import UpdateData, WeightedGame
from ..params import Weights
from ..plant.linear import NX
from ..scenario.obstacle import path_shape
from ..solvers import make_solver
from ..solvers.base import AbstractNashSolver
from ..solvers.exact import ExactSolver
from ..solvers.status import ACCEPT_DEFAULT, NashResult, SolverError, Status
from .result import RunResult, Window, metrics
from .setup import Setup

__all__ = ["SteppedRun", "run", "run_update_data", "simulate"]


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
        each update calls its ``solve_rhs(wg, b)``.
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
    accept
        The solver statuses an update may end with (default
        :data:`~hsc_verify.solvers.status.ACCEPT_DEFAULT`: solved, or the exact
        fallback's); pass :data:`~hsc_verify.solvers.status.ACCEPT_ITERATION_LIMIT`
        to run a fixed-iteration procedure such as the paper's 5 IBR sweeps.

    Raises
    ------
    TypeError
        When ``solver`` is not an :class:`~hsc_verify.solvers.base.AbstractNashSolver`.
    """

    def __init__(self, setup: Setup, solver: AbstractNashSolver | None = None,
                 plant: str = "linear",
                 weighted: Callable[[Weights, Weights], WeightedGame] | None = None,
                 cache_size: int = 64, accept: frozenset[Status] | None = None) -> None:
        if solver is None:
            solver = ExactSolver()
        if not isinstance(solver, AbstractNashSolver):
            raise TypeError(f"solver = {solver!r}: must be an AbstractNashSolver")
        self.setup = setup
        self.solver = solver
        self.accept = ACCEPT_DEFAULT if accept is None else frozenset(accept)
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
        linear, solver, accept = self._linear, self.solver, self.accept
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
            res = solver.solve_rhs(wg, b)
            U = res.U
            if res.status not in accept or not np.isfinite(U).all():
                raise self._refusal(res, j)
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

    def _refusal(self, res: NashResult, j: int) -> SolverError:
        """The error of update j's refused result: its status, or NONFINITE when accepted."""
        detail = res.stats.describe() if res.stats is not None else ""
        st = res.status if res.status not in self.accept else Status.NONFINITE
        return SolverError(self.solver.name, j, st, detail)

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


def run(setup: Setup, w_hr: float | Weights, w_ar: float, solver: AbstractNashSolver,
        plant: str = "linear", certify: bool = True, policy: Any = None,
        progress: Callable[[int, int], None] | None = None,
        x0: np.ndarray | None = None, accept: frozenset[Status] | None = None) -> RunResult:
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
        An equilibrium solver (:class:`~hsc_verify.solvers.base.AbstractNashSolver`).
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
    accept
        The solver statuses an update may end with (see :class:`SteppedRun`);
        the paper's 5-sweep IBR needs
        :data:`~hsc_verify.solvers.status.ACCEPT_ITERATION_LIMIT`.

    Raises
    ------
    SolverError
        When an update's solve fails or ends with a status not accepted (names
        the update and the cause).
    """
    sr = SteppedRun(setup, solver, plant, weighted=setup.weighted, accept=accept)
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


def simulate(cfg: Config, mode: str, w_hr: float, w_ar: float, solver: str = "exact",
             plant: str = "linear", certify: bool = True, policy: Any = None,
             accept: frozenset[Status] | None = None) -> RunResult:
    """Build the mode's model and run once (convenience for scripts).

    ``solver`` is a name of :data:`hsc_verify.solvers.SOLVERS`; the other
    arguments are those of :func:`run` (``accept=paper_accept("ibr")`` runs
    the paper's IBR procedure).
    """
    setup = Setup.build(cfg, mode)
    return run(setup, w_hr, w_ar, make_solver(solver, cfg), plant, certify, policy,
               accept=accept)
