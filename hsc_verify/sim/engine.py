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
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ..config import Config, ConfigError
from ..game.potential import WeightedGame
from ..params import Weights
from ..plant.linear import NX
from ..solvers import make_solver
from ..solvers.base import AbstractNashSolver
from ..solvers.status import ACCEPT_DEFAULT, NashResult, SolverError, Status
from .driver import Driver, GameDriver
from .kinds import AutomationGame, PlantKind
from .observer import PRIOR_W_HR, Decision, DecisionContext, Observer, Policy
from .paths import PathSchedule, PathView
from .records import UpdateRecords
from .result import RunResult, Window, metrics
from .setup import Setup
from .sides import (
    GameCache,
    GameSide,
    game_side,
    nonlinear_certificates,
    refuse_two_games,
    side_solver,
)

__all__ = ["SteppedRun", "run", "simulate"]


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
    driver
        The simulated driver (:mod:`hsc_verify.sim.driver`); default the game
        player of game.md with the model's weights (today's human).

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
                 automation_game: AutomationGame | str | None = None,
                 driver: Driver | None = None) -> None:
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
        self.observer = observer
        self.belief = game is AutomationGame.BELIEF
        #: two games per update (the automation's at x-hat and/or with its belief)
        self.dual = observer is not None or self.belief
        self._solver_A = copy.deepcopy(solver) if self.dual else None
        mpc = setup.mpc
        self.spu = mpc.steps_per_update
        self.n_steps = setup.n_steps
        self.n_updates = self.n_steps // self.spu
        self._stepper = setup.make_stepper(self.plant,
                                           None if driver is None else driver.impedances)
        self._linear = self.plant is PlantKind.LINEAR
        #: each agent's paths at every update (conflicts.md: perception, detection)
        self.paths = PathSchedule(setup, in_advance=self._linear)
        self.perceived = self.paths.perceived
        dist = setup.disturbance
        self._dist = dist.inputs(self.n_steps, mpc.sim_dt) if dist.active(mpc.sim_dt) else None
        if self._linear:  # X is known in advance
            self._Xs0 = setup.params.v_x * mpc.sim_dt * np.arange(1, self.n_steps + 1)
            self._Xu = (setup.params.v_x * mpc.sim_dt * self.spu
                        * np.arange(self.n_updates)).tolist()
            self._P, self._Q = self._stepper.block_matrices()
            if self._dist is not None:
                self._W = self._stepper.disturbance_matrix()
        self._delay_A = self.paths.delays[1]
        if driver is not None and not driver.plays_game and self.dual:
            raise ConfigError("driver.model", type(driver).__name__, "is not combined with an "
                              "observer or the belief game yet (two games per update need a "
                              "driver that plays one)")
        self.driver: Driver = driver if driver is not None else GameDriver(
            lambda w_ar: self._side(self._w_H(), w_ar, self.solver), self.paths.delays[0])
        self._weighted_game = (GameCache(setup.game.weighted, cache_size).get
                               if weighted is None else weighted)
        self.w_H: Weights | None = None
        self.w_HR_belief: float | None = None

    def _apply(self, j: int, theta_H: float, u_A: float) -> None:
        """Update j's applied intents: the driver's move, and the automation's first move
        computed d_A updates ago (0 before; its processing latency, conflicts.md)."""
        uj, dA = self.rec.intents[j], self._delay_A
        uj[0] = theta_H
        if dA == 0:
            uj[1] = u_A
            return
        f = self.rec.first_A
        f[j] = u_A
        uj[1] = f[j - dA] if j >= dA else 0.0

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
        M, N, nc = self.n_updates, self.n_steps, s.mpc.n_control
        self.k = 0
        if x0 is None:
            self.x, X0 = self._stepper.reset()
        elif self._linear:
            self.x, X0 = self._stepper.reset(x0)
        else:
            self.x, X0 = self._stepper.reset(np.append(np.asarray(x0, float).reshape(NX), 0.0))
        self._X = float(X0)
        self._xs = np.empty((N, NX))
        self._Xs = self._Xs0 if self._linear else np.empty(N)
        self.paths.reset()
        self._mixed = self.paths.view()  # each agent its own picture
        self._view = self._mixed if self.driver.plays_game else self.paths.view(True)
        self.driver.reset(M, self.w_H)
        self.rec = UpdateRecords.allocate(M, nc, self.dual)
        self.w_AR = float(w_ar)
        if self.dual:
            assert self._solver_A is not None
            self._solver_A.reset()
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
        """The weighted game of the automation's ``w_ar`` and ``w_H`` (default the truth)."""
        w_H, w_A = self._w_H() if w_H is None else w_H, self.setup.automation(w_ar)
        return self._weighted_game(w_H, w_A)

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

    def _w_H(self) -> Weights:
        """The human's true weights (set by :meth:`reset`)."""
        assert self.w_H is not None
        return self.w_H

    def _side(self, w_H: Weights, w_ar: float, solver: AbstractNashSolver,
              view: PathView | None = None) -> GameSide:
        """The game of weights (``w_H``, the automation's ``w_ar``) for this window, played
        with the paths ``view`` (default: each agent its own picture)."""
        s = self.setup
        v = self._mixed if view is None else view
        qp = None if s.nonlinear_prediction else self._weighted(w_ar, w_H)
        return game_side(s, w_H, s.automation(w_ar), solver, qp, v.b_amplitude, v.SG,
                         v.left_paths_at)

    def _advance(self, j0: int, j1: int,
                 progress: Callable[[int, int], None] | None) -> Window:
        """Updates j0..j1-1: the update skeleton, written once.

        The driver moves from the true x (a game player: the first move of its
        equilibrium); the automation's move is the first move of its own
        equilibrium at what it knows, with what it believes -- the driver's
        equilibrium itself when the automation plays the very same game at the
        same state (the single-game loop of game.md). Against a driver that
        plays no game the automation solves its own game (``own``) at every
        update, both players seeing its picture of the obstacle (drivers.md);
        that equilibrium is the run's recorded and certified one.
        """
        driver, w_H = self.driver, self._w_H()
        driver.begin_window(self.w_AR)
        own = None if driver.plays_game else self._side(w_H, self.w_AR, self.solver,
                                                         self._view)
        auto: GameSide | None = None
        if self.dual:
            assert self._solver_A is not None
            belief = None if self.w_HR_belief is None else self.setup.human(self.w_HR_belief)
            auto = self._side(w_H if belief is None else belief, self.w_AR, self._solver_A)
        nc, M, spu = self.setup.mpc.n_control, self.n_updates, self.spu
        accept, obs, linear, paths = self.accept, self.observer, self._linear, self.paths
        P, Q = (self._P, self._Q) if linear else (None, None)
        Xu = self._Xu if linear else None  # X_j of the updates on the linear plant (a list)
        x, X = self.x, self._X
        rec = self.rec
        wbel = math.nan if self.w_HR_belief is None else self.w_HR_belief
        move = driver.move
        for j in range(j0, j1):
            if not linear:
                paths.at_update(j, X)
            mv = move(j, x, X if Xu is None else Xu[j])
            if own is None:
                res, b = mv.equilibrium, mv.b
                assert res is not None  # a game player's move carries its equilibrium
            else:
                if mv.equilibrium is not None:  # a driver playing its own game
                    self._check(mv.equilibrium, j, "driver's own game")
                res, b = own.solve(j, x)
            if res.status not in accept or not np.isfinite(res.U).all():
                raise self._refusal(res, j)
            rec.X0[j], rec.B[j], rec.U[j] = x, b, res.U
            rec.w_AR[j] = self.w_AR
            Ua = res.U
            if auto is None:
                rec.solve_time[j], rec.residual[j] = res.solve_time, res.residual_norm
            else:
                xh = x if obs is None else obs.x_hat
                ba, t_a, r_a = b, 0.0, res.residual_norm
                if auto.game is not mv.game or not np.array_equal(xh, x):
                    resa, ba = auto.solve(j, xh)
                    if resa.status not in accept or not np.isfinite(resa.U).all():
                        raise self._refusal(resa, j, f"{auto.solver.name} (automation's game)")
                    Ua, t_a, r_a = resa.U, resa.solve_time, resa.residual_norm
                rec.X0_auto[j], rec.B_auto[j], rec.U_auto[j] = xh, ba, Ua
                rec.belief[j] = wbel
                rec.solve_time[j] = res.solve_time + t_a
                rec.residual[j] = max(res.residual_norm, r_a)
            self._apply(j, mv.theta, Ua[nc])
            x, X = self._plant_block(j, x, X, P, Q)
            if obs is not None:
                obs.observe(self._xs[j * spu:(j + 1) * spu], rec.intents[j])
            if progress is not None:
                progress(j + 1, M)
        self.x, self._X = x, X
        rows = slice(j0, j1)
        R = self._view.left_paths(rows)
        J = (driver if own is None else own).costs(rec.U[rows], rec.X0[rows], R)
        assert J is not None
        if auto is None:
            rec.J[rows] = J
        else:
            rec.J[rows, 0] = J[:, 0]
            rec.J[rows, 1] = auto.costs(rec.U_auto[rows], rec.X0_auto[rows], R)[:, 1]
        return self._window(j0, j1)

    def _plant_block(self, j: int, x: np.ndarray, X: float, P: np.ndarray | None,
                     Q: np.ndarray | None) -> tuple[np.ndarray, float]:
        """Hold update j's intents over its plant steps; return the state and X after them."""
        spu, uj = self.spu, self.rec.intents[j]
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
        x_start = (self.rec.X0_auto if self.dual else self.rec.X0)[j0].copy()
        tau_meas, tau_start = tau, K_T * (x_start[0] - x_start[2])
        if self.observer is not None:
            meas = self.observer.trace().tau_meas
            tau_meas = meas[k0:k1].copy()
            if k0 > 0:
                tau_start = float(meas[k0 - 1])
        elif k0 > 0:
            tau_start = K_T * (self._xs[k0 - 1, 0] - self._xs[k0 - 1, 2])
        return Window(k0=k0, k1=k1, x=win, tau_T=tau, J=self.rec.J[rows], w_AR=self.w_AR,
                      tau_meas=tau_meas, x_start=x_start, tau_start=float(tau_start),
                      SG=self.paths.SG_automation[rows].copy(),
                      moves=self.rec.intents[rows].copy(), w_HR_belief=self.w_HR_belief)

    def decision_context(self, win: Window) -> DecisionContext:
        """What a policy is given at the decision after window ``win`` (see :func:`run`)."""
        assert self.w_H is not None
        return DecisionContext(tau_T=win.tau_meas, w_AR=self.w_AR, x=self.x_known, X=self.X,
                               window=win, setup=self.setup, w_HR_belief=self.w_HR_belief,
                               true_w_hr=self.w_H.w_R)

    def _check(self, res: NashResult, j: int, whose: str) -> None:
        """Refuse update j's result of ``whose`` game unless accepted and finite."""
        if res.status not in self.accept or not np.isfinite(res.U).all():
            raise self._refusal(res, j, f"{self.solver.name} ({whose})")

    def _refusal(self, res: NashResult, j: int, name: str | None = None) -> SolverError:
        """The error of update j's refused result: its status, or NONFINITE when accepted;
        ``name`` names the solver and game (default: the run's solver)."""
        detail = res.stats.describe() if res.stats is not None else ""
        st = res.status if res.status not in self.accept else Status.NONFINITE
        return SolverError(self.solver.name if name is None else name, j, st, detail)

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
        s, rec = self.setup, self.rec
        N, M = self.n_steps, self.n_updates
        assert self.w_H is not None
        J = rec.J.copy()
        kkt = np.full(M, np.nan)
        gap = np.full(M, np.nan)
        rows = None
        extra: dict[str, Any] = {}
        if certify and s.nonlinear_prediction:
            kkt, gap, rows = nonlinear_certificates(s, self.w_H, rec.w_AR, rec.U,
                                                    rec.X0, self._view.left_paths(slice(None)))
        elif certify:
            R, Phi = self._view.left_paths(slice(None)), s.game.Phi
            J, kkt, gap = rec.certify(self._weighted, Phi, R)
            other = None  # a second game's certificates: the automation's, or the driver's own
            if self.dual:
                Ja, ka, ga = rec.certify_automation(self._automation_game, Phi, R, self.belief)
                J[:, 1] = Ja[:, 1]  # each agent's cost in its own game
                other = (kkt, gap), (ka, ga)
            elif (own := self.driver.certificates()) is not None:
                other = (own[1], own[2]), (kkt, gap)
            if other is not None:  # columns: the driver's game, the automation's
                (k0, g0), (k1, g1) = other
                kk, gg = np.column_stack([k0, k1]), np.column_stack([g0, g1])
                kkt, gap = kk.max(axis=1), gg.max(axis=1)
                extra.update(games_kkt=kk, games_gap=gg)
        if self.dual:
            extra.update(self._two_game_records())
        xs, p = self._xs.copy(), self.paths
        out = RunResult(
            t=np.arange(1, N + 1) * s.mpc.sim_dt, x=xs, X=self._Xs.copy(),
            tau_T=s.params.K_T * (xs[:, 0] - xs[:, 2]),
            intents=np.repeat(rec.intents, self.spu, axis=0), t_update=np.arange(M) * s.mpc.dt,
            J=J, kkt=kkt, gap=gap, residual=rec.residual.copy(), solve_time=rec.solve_time.copy(),
            U=rec.U.copy(), w_AR=rec.w_AR.copy(), decisions=list(decisions),
            detected_at_X=(p.detect_X[0], p.detect_X[1]),
            detect_update=(p.detect_update[0], p.detect_update[1]), certified_rows=rows, **extra)
        return dataclasses.replace(out, metrics=metrics(s, out, self.w_H))

    def _two_game_records(self) -> dict[str, Any]:
        """A two-game run's automation equilibria, belief and observer trace (RunResult fields)."""
        rec = self.rec
        assert rec.U_auto is not None and rec.belief is not None
        out: dict[str, Any] = {"U_automation": rec.U_auto.copy()}
        if self.belief:
            out["w_HR_belief"] = rec.belief.copy()
        if self.observer is not None:
            tr = self.observer.trace()
            out.update(x_hat=tr.x_hat.copy(), theta_H_hat=tr.theta_H_hat.copy(),
                       nees=tr.nees.copy(), nis_state=tr.nis.copy(),
                       tau_meas=tr.tau_meas.copy())
        return out


def run(setup: Setup, w_hr: float | Weights, w_ar: float, solver: AbstractNashSolver,
        plant: PlantKind | str = PlantKind.LINEAR, certify: bool = True,
        policy: Policy | None = None,
        progress: Callable[[int, int], None] | None = None,
        x0: np.ndarray | None = None, accept: frozenset[Status] | None = None,
        observer: Observer | None = None,
        automation_game: AutomationGame | str | None = None,
        driver: Driver | None = None) -> RunResult:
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
    driver
        The simulated driver (default: the game player of the model,
        :mod:`hsc_verify.sim.driver`; :func:`hsc_verify.sim.families.make_driver`
        builds the one of ``driver.*``).

    Raises
    ------
    SolverError
        When an update's solve fails or ends with a status not accepted (names
        the update and the cause).
    """
    sr = SteppedRun(setup, solver, plant, weighted=setup.weighted, accept=accept,
                    observer=observer, automation_game=automation_game, driver=driver)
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
