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

With an :class:`~hsc_verify.sim.observer.Observer` (estimation.md) the
automation measures the plant after every plant step and keeps its estimate
x-hat; at each update the automation's move is the first move of the
equilibrium of *its* game at x-hat (certainty equivalence), the human's that
of the equilibrium of the human's game at the true x (the human sees the true
state): two solves per update. With ``automation_game = "belief"`` the
automation's game also uses its belief about the human's w_HR (the policy's
:class:`~hsc_verify.sim.observer.Decision`), while the human's game uses the
true weights on both sides. Without an observer and with the complete-
information game (the defaults) the run is the single-game loop of game.md,
bit for bit.

Time-major arrays throughout: samples k = 1..N after each plant step; updates
j = 0..N/steps_per_update - 1 at plant steps k = j * steps_per_update.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from collections import OrderedDict
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ..config import Config
from ..game.potential import UpdateData, WeightedGame
from ..params import Weights
from ..plant.linear import NX
from ..scenario.obstacle import path_shape
from ..solvers import make_solver
from ..solvers.base import AbstractNashSolver
from ..solvers.status import ACCEPT_DEFAULT, NashResult, SolverError, Status
from .kinds import AutomationGame, PlantKind
from .observer import PRIOR_W_HR, Decision, DecisionContext, Observer, Policy
from .result import RunResult, Window, certify_grouped, metrics
from .setup import Setup
from .sides import GameSide, game_side, nonlinear_certificates, refuse_two_games, side_solver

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
        each update calls its ``solve_rhs(wg, b)``. With two games per update
        the automation's game is solved by a copy of it (each agent's MPC has
        its own warm start).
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
    observer
        The automation's sensors and state estimator, or None (it sees the
        true state: the run of game.md).
    automation_game
        ``"true"`` (complete information) or ``"belief"`` (the automation's
        game uses its belief about w_HR, :attr:`w_HR_belief`). Default: the
        configured ``estimation.automation_game`` when an observer is given,
        else ``"true"``.

    Raises
    ------
    TypeError
        When ``solver`` is not an :class:`~hsc_verify.solvers.base.AbstractNashSolver`.
    """

    def __init__(self, setup: Setup, solver: AbstractNashSolver | None = None,
                 plant: PlantKind | str = PlantKind.LINEAR,
                 weighted: Callable[[Weights, Weights], WeightedGame] | None = None,
                 cache_size: int = 64, accept: frozenset[Status] | None = None,
                 observer: Observer | None = None,
                 automation_game: AutomationGame | str | None = None) -> None:
        if automation_game is None:
            automation_game = (AutomationGame.TRUE if observer is None
                               else setup.cfg["estimation.automation_game"])
        game = AutomationGame.of(automation_game)
        refuse_two_games(setup, observer is not None or game is AutomationGame.BELIEF)
        solver = side_solver(setup, solver)  # the prediction model's kind (sim/sides.py)
        self.setup = setup
        self.solver = solver
        self.accept = ACCEPT_DEFAULT if accept is None else frozenset(accept)
        self.plant = PlantKind.of(plant)
        self.cache_size = int(cache_size)
        self._provider = weighted
        self.observer = observer
        self.belief = game is AutomationGame.BELIEF
        #: two games per update (the automation's at x-hat and/or with its belief)
        self.dual = observer is not None or self.belief
        self._solver_A = copy.deepcopy(solver) if self.dual else None
        mpc, sc, game = setup.mpc, setup.scenario, setup.game
        self.spu = mpc.steps_per_update
        self.n_steps = setup.n_steps
        self.n_updates = self.n_steps // self.spu
        M = self.n_updates
        self._kpred = setup.prediction_X
        self._stepper = setup.make_stepper(self.plant)
        self._linear = self.plant is PlantKind.LINEAR
        # conflicts.md: each agent's picture of the obstacle, its delay, the road
        self._perc = setup.perceptions
        #: some agent plans with paths other than the scenario's
        self.perceived = not all(p.is_true for p in self._perc)
        self._delays = tuple(p.delay_updates(mpc.dt) for p in self._perc)
        self._A2 = np.array([p.amplitude(sc) for p in self._perc])  # (2,) path amplitudes, m
        # the amplitude multiplying each entry of b's path term (a scalar: the shared one)
        self._Avec = np.repeat(self._A2, mpc.n_control) if self.perceived else sc.offset
        dist = setup.disturbance
        self._dist = dist.inputs(self.n_steps, mpc.sim_dt) if dist.active(mpc.sim_dt) else None
        if self._linear:  # X is known in advance: every path window at once
            Xu = setup.params.v_x * mpc.sim_dt * self.spu * np.arange(M)
            if self.perceived:
                X_upd = setup.params.v_x * np.arange(M) * mpc.dt  # conflicts.md: v_x j dt
                det = tuple(p.detection_update(sc, X_upd) for p in self._perc)
                seen = np.column_stack([np.arange(M) >= (M if d is None else d) for d in det])
                self._Sig0, self._SG0, self._SGa0 = self._perceived_paths(Xu, seen)
                self._det0 = det
                self._detX0 = tuple(None if d is None else float(X_upd[d]) for d in det)
            else:
                self._Sig0 = path_shape(sc, Xu[:, None] + self._kpred[None, :])
                self._SG0 = self._Sig0 @ game.G
            self._Xs0 = setup.params.v_x * mpc.sim_dt * np.arange(1, self.n_steps + 1)
            self._P, self._Q = self._stepper.block_matrices()
            if self._dist is not None:
                self._W = self._stepper.disturbance_matrix()
        self._games: OrderedDict[tuple[Weights, Weights], WeightedGame] = OrderedDict()
        self.w_H: Weights | None = None
        self.w_HR_belief: float | None = None

    def _perceived_paths(self, X_rows: np.ndarray, seen: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Each agent's paths at updates at positions X_rows (K,), m (conflicts.md).

        ``seen`` (K, 2) says whether each agent has detected the obstacle.
        Returns the path shapes (K, 2, N_p) (zero before detection), the path
        terms of b, (K, 2 N_c) = [sigma_H' G_H, sigma_A' G_A] (times
        ``_Avec`` and the weights' coefficient in b), and the automation's
        picture of both agents' terms s_A sigma_A' G (K, 2 N_c), the one its
        intent filter replays.
        """
        s = self.setup
        sc, G, nc = s.scenario, s.game.G, s.mpc.n_control
        Sig = np.empty((X_rows.shape[0], 2, s.mpc.n_predict))
        for i, p in enumerate(self._perc):
            Sig[:, i] = p.shape(sc, X_rows[:, None] + self._kpred[None, :])
            Sig[~seen[:, i], i] = 0.0
        SG_H, SG_A = Sig[:, 0] @ G, Sig[:, 1] @ G
        SG = np.hstack([SG_H[:, :nc], SG_A[:, nc:]])
        return Sig, SG, self._perc[1].offset_scale * SG_A

    def _paths_at(self, j: int, X: float) -> None:
        """Fill update j's perceived paths at position X (the nonlinear plant), m."""
        sc = self.setup.scenario
        for i, p in enumerate(self._perc):
            if self._det[i] is None and p.sees(sc, X):
                self._det[i], self._detX[i] = j, float(X)
        seen = np.array([[d is not None for d in self._det]])
        Sig, SG, SGa = self._perceived_paths(np.array([X]), seen)
        self._Sig[j], self._SG[j], self._SGa[j] = Sig[0], SG[0], SGa[0]

    def _apply(self, j: int, u_H: float, u_A: float) -> None:
        """Update j's applied intents: the first moves computed d updates ago (0 before)."""
        uj, (dH, dA) = self._ui[j], self._delays
        if dH == 0 and dA == 0:
            uj[0], uj[1] = u_H, u_A
            return
        f = self._first
        f[j, 0], f[j, 1] = u_H, u_A
        uj[0] = f[j - dH, 0] if j >= dH else 0.0
        uj[1] = f[j - dA, 1] if j >= dA else 0.0

    def _R(self, rows: slice) -> np.ndarray:
        """The left paths r_L of updates ``rows`` for the costs: shared (K, N_p) or (K, 2, N_p)."""
        if self.perceived:
            return self._Sig[rows] * self._A2[None, :, None]
        return self.setup.scenario.offset * self._Sig[rows]

    # ------------------------------------------------------------------ state
    def reset(self, w_hr: float | Weights, w_ar: float, x0: np.ndarray | None = None) -> None:
        """Start a run at X = 0: human weights ``w_hr``, automation ``w_ar``.

        The lateral state starts at rest, or at ``x0`` (NX,) when given. The
        observer (if any) restarts from the true initial state, and the
        belief about w_HR from :data:`~hsc_verify.sim.observer.PRIOR_W_HR`.
        """
        s = self.setup
        self.w_H = w_hr if isinstance(w_hr, Weights) else s.human(float(w_hr))
        self.solver.claim()  # one run per solver object at a time (solvers/claim.py)
        if self._solver_A is not None:
            self._solver_A.claim()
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
            if self.perceived:
                self._SGa = self._SGa0
                self._det, self._detX = list(self._det0), list(self._detX0)
        else:
            self._Xs = np.empty(N)
            self._Sig = np.empty((M, 2, Np) if self.perceived else (M, Np))
            self._SG = np.empty((M, 2 * nc))
            if self.perceived:
                self._SGa = np.empty((M, 2 * nc))
                self._det, self._detX = [None, None], [None, None]
        if not self.perceived:
            self._det, self._detX = [0, 0], [0.0, 0.0]
        self._first = np.zeros((M, 2))
        self._X0s = np.empty((M, NX))
        self._Bs = np.empty((M, 2 * nc))
        self._Us = np.empty((M, 2 * nc))
        self._resid = np.full(M, np.nan)
        self._stime = np.empty(M)
        self._wars = np.empty(M)
        self._J = np.empty((M, 2))
        self._ui = np.empty((M, 2))
        self.w_AR = float(w_ar)
        if self.dual:
            assert self._solver_A is not None
            self._solver_A.reset()
            self._X0h = np.empty((M, NX))
            self._Bsa = np.empty((M, 2 * nc))
            self._Usa = np.empty((M, 2 * nc))
            self._wbel = np.full(M, np.nan)
            self.w_HR_belief = PRIOR_W_HR if self.belief else None
            if self.observer is not None:
                self.observer.reset(self.x.copy(), N)

    def release(self) -> None:
        """Release the run's solver(s) for a run in another thread (solvers/claim.py).

        :func:`run` releases them at its end; a stepped run that reaches its end
        does too, in :meth:`advance`.
        """
        self.solver.release()
        if self._solver_A is not None:
            self._solver_A.release()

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

    @property
    def x_known(self) -> np.ndarray:
        """What the automation knows of the state: x-hat with an observer, else x."""
        return self.x if self.observer is None else self.observer.x_hat

    def _weighted(self, w_ar: float, w_H: Weights | None = None) -> WeightedGame:
        if w_H is None:
            assert self.w_H is not None
            w_H = self.w_H
        w_A = self.setup.automation(w_ar)
        if self._provider is not None:
            return self._provider(w_H, w_A)
        key = (w_H, w_A)
        wg = self._games.get(key)
        if wg is None:
            wg = self.setup.game.weighted(*key)
            self._games[key] = wg
            if len(self._games) > self.cache_size:
                self._games.popitem(last=False)
        else:
            self._games.move_to_end(key)
        return wg

    def _automation_game(self, w_ar: float, w_HR_belief: float | None) -> WeightedGame:
        """The automation's game: its belief about the human (or the truth), its weights."""
        if w_HR_belief is None:
            return self._weighted(w_ar)
        return self._weighted(w_ar, self.setup.human(w_HR_belief))

    # ---------------------------------------------------------------- advance
    def advance(self, n_steps: int, w_ar: float | None = None,
                progress: Callable[[int, int], None] | None = None,
                w_hr_belief: float | None = None) -> Window:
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
        w_hr_belief
            The automation's new belief about w_HR (``belief`` game only; None
            keeps the current one).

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
        if w_hr_belief is not None and self.belief:
            self.w_HR_belief = float(w_hr_belief)
        k0 = self.k
        j0 = k0 // spu
        j1 = min(self.n_updates, (k0 + n_steps) // spu)
        win = self._advance(j0, j1, progress)
        if self.done:
            self.release()
        return win

    def _side(self, w_H: Weights, w_ar: float, solver: AbstractNashSolver) -> GameSide:
        """The game of weights (``w_H``, the automation's ``w_ar``) for this window."""
        s = self.setup
        qp = None if s.nonlinear_prediction else self._weighted(w_ar, w_H)
        return game_side(s, w_H, s.automation(w_ar), solver, qp, self._Avec, self._SG,
                         self._R_row)

    def _R_row(self, j: int) -> np.ndarray:
        """Update j's left paths r_L (see :meth:`_R`)."""
        return self._R(slice(j, j + 1))[0]

    def _paths_update(self, j: int, X: float) -> None:
        """Fill update j's paths at the integrated position X, m (the nonlinear plant)."""
        if self.perceived:
            self._paths_at(j, X)
        else:
            s = self.setup
            self._Sig[j] = path_shape(s.scenario, X + self._kpred)
            self._SG[j] = self._Sig[j] @ s.game.G

    def _advance(self, j0: int, j1: int,
                 progress: Callable[[int, int], None] | None) -> Window:
        """Updates j0..j1-1: the update skeleton, written once.

        The human's game at the true x; with two games per update (an observer,
        the belief game) the automation's at what it knows, with what it believes
        (the same equilibrium when it plays the same game at the same state).
        """
        assert self.w_H is not None
        human = self._side(self.w_H, self.w_AR, self.solver)
        auto = human
        if self.dual:
            belief = None if self.w_HR_belief is None else self.setup.human(self.w_HR_belief)
            auto = self._side(self.w_H if belief is None else belief, self.w_AR,
                              self._solver_A)
        nc, M, spu = self.setup.mpc.n_control, self.n_updates, self.spu
        accept, obs, dual, linear = self.accept, self.observer, self.dual, self._linear
        P, Q = (self._P, self._Q) if linear else (None, None)
        x, X = self.x, self._X
        wbel = math.nan if self.w_HR_belief is None else self.w_HR_belief
        for j in range(j0, j1):
            if not linear:
                self._paths_update(j, X)
            res, b = human.solve(j, x)
            if res.status not in accept or not np.isfinite(res.U).all():
                raise self._refusal(res, j)
            self._X0s[j], self._Bs[j], self._Us[j] = x, b, res.U
            self._wars[j] = self.w_AR
            Ua = res.U
            if dual:
                xh = x if obs is None else obs.x_hat
                if auto.game is human.game and np.array_equal(xh, x):  # same game, state
                    ba, t_a, r_a = b, 0.0, res.residual_norm
                else:
                    resa, ba = auto.solve(j, xh)
                    if resa.status not in accept or not np.isfinite(resa.U).all():
                        raise self._refusal(resa, j, auto.solver)
                    Ua, t_a, r_a = resa.U, resa.solve_time, resa.residual_norm
                self._X0h[j], self._Bsa[j], self._Usa[j] = xh, ba, Ua
                self._wbel[j] = wbel
                self._stime[j] = res.solve_time + t_a
                self._resid[j] = max(res.residual_norm, r_a)
            else:
                self._stime[j] = res.solve_time
                self._resid[j] = res.residual_norm
            self._apply(j, res.U[0], Ua[nc])
            x, X = self._plant_block(j, x, X, P, Q)
            if obs is not None:
                obs.observe(self._xs[j * spu:(j + 1) * spu], self._ui[j])
            if progress is not None:
                progress(j + 1, M)
        self.x, self._X = x, X
        rows = slice(j0, j1)
        R = self._R(rows)
        if dual:
            self._J[rows, 0] = human.costs(self._Us[rows], self._X0s[rows], R)[:, 0]
            self._J[rows, 1] = auto.costs(self._Usa[rows], self._X0h[rows], R)[:, 1]
        else:
            self._J[rows] = human.costs(self._Us[rows], self._X0s[rows], R)
        return self._window(j0, j1)

    def _plant_block(self, j: int, x: np.ndarray, X: float, P: np.ndarray | None,
                     Q: np.ndarray | None) -> tuple[np.ndarray, float]:
        """Hold update j's intents over its plant steps; return the state and X after them."""
        spu, uj = self.spu, self._ui[j]
        kj = j * spu
        d = None if self._dist is None else self._dist[kj:kj + spu]
        if d is not None and not d.any():
            d = None
        if P is not None and Q is not None:  # the whole block of ZOH steps is one product
            bx = P @ x + Q @ uj
            if d is not None:  # the road disturbance, exact under ZOH on the plant's steps
                bx = bx + self._W @ d.ravel()
            bx = bx.reshape(spu, NX)
        else:
            bx, bX = self._stepper.advance(np.array([uj[0], uj[1]]), spu, d)
            self._Xs[kj:kj + spu] = bX
            X = float(bX[-1])
        self._xs[kj:kj + spu] = bx
        x = bx[-1]
        if not math.isfinite(x @ x):  # non-finite (or |x| > 1e154): the plant blew up
            raise SolverError("plant", j, Status.NONFINITE,
                              "state after the update's plant steps")
        return x, X

    def _window(self, j0: int, j1: int) -> Window:
        """The Window of updates j0..j1-1 just taken (advances ``k``)."""
        s, spu = self.setup, self.spu
        k0, k1 = j0 * spu, j1 * spu
        self.k = k1
        rows = slice(j0, j1)
        win = self._xs[k0:k1]
        K_T = s.params.K_T
        tau = K_T * (win[:, 0] - win[:, 2])
        x_start = (self._X0h if self.dual else self._X0s)[j0].copy()
        tau_meas, tau_start = tau, K_T * (x_start[0] - x_start[2])
        if self.observer is not None:
            meas = self.observer.trace().tau_meas
            tau_meas = meas[k0:k1].copy()
            if k0 > 0:
                tau_start = float(meas[k0 - 1])
        elif k0 > 0:
            tau_start = K_T * (self._xs[k0 - 1, 0] - self._xs[k0 - 1, 2])
        return Window(k0=k0, k1=k1, x=win, tau_T=tau, J=self._J[rows], w_AR=self.w_AR,
                      tau_meas=tau_meas, x_start=x_start, tau_start=float(tau_start),
                      SG=(self._SGa if self.perceived else self._SG)[rows].copy(),
                      moves=self._ui[rows].copy(), w_HR_belief=self.w_HR_belief)

    def decision_context(self, win: Window) -> DecisionContext:
        """What a policy is given at the decision after window ``win`` (see :func:`run`)."""
        assert self.w_H is not None
        return DecisionContext(tau_T=win.tau_meas, w_AR=self.w_AR, x=self.x_known, X=self.X,
                               window=win, setup=self.setup, w_HR_belief=self.w_HR_belief,
                               true_w_hr=self.w_H.w_R)

    def _refusal(self, res: NashResult, j: int,
                 solver: AbstractNashSolver | None = None) -> SolverError:
        """The error of update j's refused result: its status, or NONFINITE when accepted."""
        detail = res.stats.describe() if res.stats is not None else ""
        st = res.status if res.status not in self.accept else Status.NONFINITE
        name = self.solver.name if solver is None else f"{solver.name} (automation's game)"
        return SolverError(name, j, st, detail)

    # ----------------------------------------------------------------- result
    def result(self, certify: bool = False,
               decisions: Sequence[tuple[int, Decision]] = ()) -> RunResult:
        """The finished run as a :class:`RunResult` with its metrics, built whole.

        Parameters
        ----------
        certify
            Compute every update's KKT residual and Nash gap (batched per
            weight set, exact per-agent best responses); otherwise NaN. With
            two games per update each equilibrium is certified in its own
            game (``games_kkt``, ``games_gap``) and ``kkt``, ``gap`` are the
            maxima over the two.
        decisions
            The policy's decisions (plant step, decision), kept in the result.
        """
        if not self.done:
            raise RuntimeError(f"the run is at plant step {self.k} of {self.n_steps}")
        s = self.setup
        N, M = self.n_steps, self.n_updates
        assert self.w_H is not None
        J = self._J.copy()
        kkt = np.full(M, np.nan)
        gap = np.full(M, np.nan)
        rows = None
        extra: dict[str, Any] = {}
        if certify and s.nonlinear_prediction:
            kkt, gap, rows = nonlinear_certificates(s, self.w_H, self._wars, self._Us,
                                                    self._X0s, self._R(slice(None)))
        elif certify and not self.dual:
            J, kkt, gap = certify_grouped(
                lambda key: self._weighted(key[0]), self._wars, self._Us,
                self._X0s @ s.game.Phi.T, self._R(slice(None)), self._Bs)
        elif certify:
            J, kkt, gap, extra = self._two_game_certificates(J)
        if self.dual:
            extra.update(self._two_game_records())
        xs = self._xs.copy()
        out = RunResult(
            t=np.arange(1, N + 1) * s.mpc.sim_dt, x=xs, X=self._Xs.copy(),
            tau_T=s.params.K_T * (xs[:, 0] - xs[:, 2]),
            intents=np.repeat(self._ui, self.spu, axis=0), t_update=np.arange(M) * s.mpc.dt,
            J=J, kkt=kkt, gap=gap, residual=self._resid.copy(), solve_time=self._stime.copy(),
            U=self._Us.copy(), w_AR=self._wars.copy(), decisions=list(decisions),
            detected_at_X=(self._detX[0], self._detX[1]),
            detect_update=(self._det[0], self._det[1]), certified_rows=rows, **extra)
        return dataclasses.replace(out, metrics=metrics(s, out, self.w_H))

    def _two_game_records(self) -> dict[str, Any]:
        """A two-game run's automation equilibria, belief and observer trace (RunResult fields)."""
        out: dict[str, Any] = {"U_automation": self._Usa.copy()}
        if self.belief:
            out["w_HR_belief"] = self._wbel.copy()
        if self.observer is not None:
            tr = self.observer.trace()
            out.update(x_hat=tr.x_hat.copy(), theta_H_hat=tr.theta_H_hat.copy(),
                       nees=tr.nees.copy(), nis_state=tr.nis.copy(),
                       tau_meas=tr.tau_meas.copy())
        return out

    def _two_game_certificates(self, J: np.ndarray
                               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """(J, kkt, gap, {games_kkt, games_gap}): each equilibrium certified in its own game,
        the human's at the true state with the true weights, the automation's at x-hat with
        its belief; J's columns are each agent's cost in its own game."""
        s, M = self.setup, self.n_updates
        R, Phi = self._R(slice(None)), s.game.Phi
        Jh, kh, gh = certify_grouped(lambda key: self._weighted(key[0]), self._wars,
                                      self._Us, self._X0s @ Phi.T, R, self._Bs)
        bel = self._wbel if self.belief else np.zeros(M)
        Ja, ka, ga = certify_grouped(
            lambda key: self._automation_game(key[0], key[1] if self.belief else None),
            np.column_stack([self._wars, bel]), self._Usa, self._X0h @ Phi.T, R, self._Bsa)
        J[:, 0], J[:, 1] = Jh[:, 0], Ja[:, 1]
        kk, gg = np.column_stack([kh, ka]), np.column_stack([gh, ga])
        return J, kk.max(axis=1), gg.max(axis=1), {"games_kkt": kk, "games_gap": gg}


def run(setup: Setup, w_hr: float | Weights, w_ar: float, solver: AbstractNashSolver,
        plant: PlantKind | str = PlantKind.LINEAR, certify: bool = True,
        policy: Policy | None = None,
        progress: Callable[[int, int], None] | None = None,
        x0: np.ndarray | None = None, accept: frozenset[Status] | None = None,
        observer: Observer | None = None,
        automation_game: AutomationGame | str | None = None) -> RunResult:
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
        None (fixed weights) or a :class:`~hsc_verify.sim.observer.Policy`:
        ``reset()`` (when it has one) at the start, then ``decide(k, ctx)``
        every ``adapt.hold_steps`` plant steps with a
        :class:`~hsc_verify.sim.observer.DecisionContext`, returning the new
        w_AR or a :class:`~hsc_verify.sim.observer.Decision`.
    progress
        Called as ``progress(done, total)`` after each update.
    x0
        Initial lateral state (NX,), default at rest.
    accept
        The solver statuses an update may end with (see :class:`SteppedRun`);
        the paper's 5-sweep IBR needs
        :data:`~hsc_verify.solvers.status.ACCEPT_ITERATION_LIMIT`.
    observer, automation_game
        The automation's state estimator and what its game assumes about the
        human (see :class:`SteppedRun`).

    Raises
    ------
    SolverError
        When an update's solve fails or ends with a status not accepted (names
        the update and the cause).
    """
    sr = SteppedRun(setup, solver, plant, weighted=setup.weighted, accept=accept,
                    observer=observer, automation_game=automation_game)
    try:
        sr.reset(w_hr, w_ar, x0)
        decisions: list[tuple[int, Decision]] = []
        if policy is None:
            sr.advance(sr.n_steps, progress=progress)
        else:
            reset = getattr(policy, "reset", None)  # optional: plain decide() objects are policies
            if callable(reset):
                reset()
            hold = setup.cfg["adapt.hold_steps"]
            win = sr.advance(hold, progress=progress)
            while not sr.done:
                d = policy.decide(sr.k, sr.decision_context(win))
                dec = d if isinstance(d, Decision) else Decision(float(d))
                decisions.append((sr.k, dec))
                win = sr.advance(hold, dec.w_AR, progress, dec.w_HR_belief)
        out = sr.result(certify, decisions)
    finally:
        sr.release()
    return out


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
             plant: PlantKind | str = PlantKind.LINEAR, certify: bool = True,
             policy: Policy | None = None,
             accept: frozenset[Status] | None = None,
             observer: Observer | None = None) -> RunResult:
    """Build the mode's model and run once (convenience for scripts).

    ``solver`` is a name of :data:`hsc_verify.solvers.SOLVERS`; the other
    arguments are those of :func:`run` (``accept=paper_accept("ibr")`` runs
    the paper's IBR procedure). The observer is not built here (``sim`` sits
    below ``estimate``): :func:`hsc_verify.simulate` builds it from
    ``estimation.enabled``.
    """
    setup = Setup.build(cfg, mode)
    return run(setup, w_hr, w_ar, make_solver(solver, cfg), plant, certify, policy,
               accept=accept, observer=observer)
