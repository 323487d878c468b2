"""A resumable closed loop: the run of :func:`hsc_verify.closedloop.run`, window by window.

:func:`~hsc_verify.closedloop.run` calls an adaptation policy from inside its
loop; a reinforcement-learning environment needs the opposite, a loop that
stops after each decision window and resumes with the next weight.
:class:`SteppedRun` is that loop for the linear (exact ZOH) plant. It performs
the same floating-point operations in the same order as ``run`` (the same
right-hand sides, the same warm-started solver, the same block propagation),
so a run driven window by window reproduces ``run`` with the same decisions;
``tests/hsc_verify/test_env.py`` checks this.

Differences from ``run``, all for speed in training:

- the weighted games of new weight pairs are built directly, kept in a small
  cache private to this object (``cache_size`` entries, least recently used
  evicted), never in the :class:`~hsc_verify.closedloop.Setup`'s unbounded
  cache (a continuous policy makes a new weight at every decision);
- the equilibrium costs J_H*, J_A* of a window's updates are computed when the
  window ends (``run`` computes them after the run), with the same
  ``costs_batch``; no certificates (KKT residual, Nash gap) are computed.

Time-major arrays: sample k (k = 1..N) is the state after plant step k; the
window [k0, k1) holds samples k0 + 1..k1 and the updates j with k0 <= j
steps_per_update < k1.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from typing import Any

import numpy as np

from .closedloop import LinearStepper, RunResult, Setup, metrics
from .game import UpdateData, WeightedGame
from .params import Weights
from .scenario import path_shape
from .solvers.status import SolverError, Status

__all__ = ["SteppedRun", "Window"]


@dataclass(frozen=True)
class Window:
    """The samples and updates of one window of plant steps [k0, k1).

    Attributes
    ----------
    k0, k1
        First plant step of the window and the step after its last.
    x
        (k1 - k0, 8) states after plant steps k0 + 1..k1.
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

    Parameters
    ----------
    setup
        The mode's built model.
    solver
        Equilibrium solver (default: a new :class:`~hsc_verify.solvers.exact.ExactSolver`);
        ``solve_rhs(wg, b)`` is used when it has one, else ``solve(wg, d)``.
    cache_size
        Weighted games kept (least recently used evicted).
    """

    def __init__(self, setup: Setup, solver: Any = None, cache_size: int = 64) -> None:
        if solver is None:
            from .solvers.exact import ExactSolver

            solver = ExactSolver()
        self.setup = setup
        self.solver = solver
        self.cache_size = int(cache_size)
        mpc, sc, game = setup.mpc, setup.scenario, setup.game
        self.spu = mpc.steps_per_update
        self.n_steps = setup.n_steps
        self.n_updates = self.n_steps // self.spu
        M, Np = self.n_updates, mpc.n_predict
        kpred = np.arange(1, Np + 1) * mpc.dt * setup.params.v_x
        Xu = setup.params.v_x * mpc.sim_dt * self.spu * np.arange(M)
        self._Sig = path_shape(sc, Xu[:, None] + kpred[None, :])
        self._SG = self._Sig @ game.G
        self._R = sc.offset * self._Sig
        self._Xs = setup.params.v_x * mpc.sim_dt * np.arange(1, self.n_steps + 1)
        stepper = LinearStepper(setup.plant, mpc.sim_dt, self.spu)
        self._P, self._Q = stepper.block_matrices()
        self._games: OrderedDict[tuple[Weights, Weights], WeightedGame] = OrderedDict()
        self._fast = hasattr(solver, "solve_rhs")
        self.w_H: Weights | None = None

    # ------------------------------------------------------------------ state
    def reset(self, w_hr: float | Weights, w_ar: float) -> None:
        """Start a run: zero state at X = 0, human weights ``w_hr``, automation ``w_ar``."""
        s = self.setup
        self.w_H = w_hr if isinstance(w_hr, Weights) else s.human(float(w_hr))
        self.solver.reset()
        M, nc = self.n_updates, s.mpc.n_control
        self.k = 0
        self.x = np.zeros(8)
        self._xs = np.empty((self.n_steps, 8))
        self._X0s = np.empty((M, 8))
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
        return float(self._Xs[self.k - 1]) if self.k > 0 else 0.0

    def _weighted(self, w_ar: float) -> WeightedGame:
        assert self.w_H is not None
        key = (self.w_H, self.setup.automation(w_ar))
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
    def advance(self, n_steps: int, w_ar: float | None = None) -> Window:
        """Take ``n_steps`` plant steps (a whole number of updates, or up to the end).

        Parameters
        ----------
        n_steps
            Plant steps to take; fewer are taken when the run ends first.
        w_ar
            The automation's weight from the first update of this window on
            (None keeps the current one).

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
        nc = s.mpc.n_control
        A_off = s.scenario.offset
        Phi = s.game.Phi
        P, Q = self._P, self._Q
        k0 = self.k
        j0 = k0 // spu
        j1 = min(self.n_updates, (k0 + n_steps) // spu)
        x = self.x
        for j in range(j0, j1):
            b = wg.rhs_sigma(self._SG[j], x, A_off)
            if self._fast:
                res = self.solver.solve_rhs(wg, b)
            else:
                r_L = A_off * self._Sig[j]
                res = self.solver.solve(wg, UpdateData(Phi @ x, -r_L, r_L))
            U = res.U
            if (res.status is not Status.SOLVED and res.status is not Status.FALLBACK) \
                    or not np.isfinite(U).all():
                detail = ", ".join(f"{k}={v}" for k, v in res.info.items())
                st = res.status if res.status not in (Status.SOLVED, Status.FALLBACK) \
                    else Status.NONFINITE
                raise SolverError(getattr(self.solver, "name", "solver"), j, st, detail)
            self._X0s[j] = x
            self._Bs[j] = b
            self._Us[j] = U
            self._wars[j] = self.w_AR
            self._stime[j] = res.solve_time
            self._resid[j] = res.residual_norm
            uj = self._ui[j]
            uj[0], uj[1] = U[0], U[nc]
            kj = j * spu
            bx = (P @ x + Q @ uj).reshape(spu, 8)
            self._xs[kj:kj + spu] = bx
            x = bx[-1]
            if not np.isfinite(x).all():
                raise SolverError("plant", j, Status.NONFINITE,
                                  "state after the update's plant steps")
        self.x = x
        k1 = j1 * spu
        self.k = k1
        rows = slice(j0, j1)
        self._J[rows] = wg.costs_batch(self._Us[rows], self._X0s[rows] @ Phi.T, self._R[rows])
        xs = self._xs[k0:k1]
        KT = s.params.K_T
        return Window(k0, k1, xs, KT * (xs[:, 0] - xs[:, 2]), self._J[rows], self.w_AR)

    # ----------------------------------------------------------------- result
    def result(self) -> RunResult:
        """The finished run as a :class:`~hsc_verify.closedloop.RunResult` with its metrics.

        Certificates (``kkt``, ``gap``) are NaN: this loop does not compute them.
        """
        if not self.done:
            raise RuntimeError(f"the run is at plant step {self.k} of {self.n_steps}")
        s = self.setup
        N, M = self.n_steps, self.n_updates
        xs = self._xs.copy()
        tau = s.params.K_T * (xs[:, 0] - xs[:, 2])
        t = np.arange(1, N + 1) * s.mpc.sim_dt
        out = RunResult(t, xs, self._Xs.copy(), tau, np.repeat(self._ui, self.spu, axis=0),
                        np.arange(M) * s.mpc.dt, self._J.copy(), np.full(M, np.nan),
                        np.full(M, np.nan), self._resid.copy(), self._stime.copy(),
                        self._Us.copy(), self._wars.copy())
        assert self.w_H is not None
        out.metrics = metrics(s, out, self.w_H)
        return out
