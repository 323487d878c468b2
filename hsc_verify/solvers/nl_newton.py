"""Semismooth Newton on the joint stationarity of the nonlinear game (nonlinear_game.md, solver 2).

The equilibrium conditions with the box are the zero of the natural residual

    Phi(U) = U - proj(U - F(U)),   proj the clip to |U_i| <= theta_max,

F the halved joint residual of :mod:`hsc_verify.game.nl_game`. Phi is
piecewise smooth; its generalized Jacobian has the row e_i where the
projection binds (U_i - F_i beyond a bound: the component is *active*, held at
that bound) and the row of dF/dU elsewhere (*free*). One Newton step (an
active-set step) therefore sets every active component onto its bound and
solves the free block of the Jacobian for the rest::

    dU_a = proj(U - F)_a - U_a,    J_ff dU_f = -F_f - J_fa dU_a,

with J = dF/dU from CasADi (its sparse AD Jacobian, not symmetric: the game
has no potential). The step is damped by backtracking (halving) until
|Phi|_2 decreases by the Armijo fraction 1e-4, the new iterate clipped to the
box. F is only piecewise smooth (the Fiala force's |tan alpha| term puts a
kink in dy/dU wherever a predicted slip crosses zero), so Newton's direction
can fail to decrease |Phi|; the step then falls back to the Levenberg-Marquardt
direction -(J_Phi'J_Phi + lambda I)^-1 J_Phi' Phi of the same merit (a descent
direction wherever Phi is differentiable; lambda = |Phi|_2, times 10 per
failed try); if that fails too (Newton is stuck at a kink, as at mu = 0.1 and
30 m/s when the manoeuvre starts), 20 projection steps U <- proj(U - tau F(U)),
tau = 1 / |J|_2 (convergent for a strongly monotone game, which this one is
near straight driving: J is close to the potential game's positive definite
M), move the iterate before Newton resumes, and if they do not decrease |Phi|
either (the equilibrium jumped far from the warm start), one Gauss-Seidel
sweep of IPOPT best responses does. Converged when |Phi|_inf <=
``nlgame.newton_tol`` (rad), else :attr:`Status.MAX_ITER` after
``nlgame.newton_iters`` steps. Near a strict local equilibrium (strict
complementarity, nonsingular J_ff) the iteration is locally quadratic; it is
warm-started from the previous update's solution
(U = 0 after :meth:`NLNewtonSolver.reset`). ``residual_norm`` is |Phi|_inf.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..game.nl_game import NLUpdateData, NonlinearWeightedGame
from ..settings import Settings
from .base import AbstractNonlinearNashSolver, WarmMoves
from .status import NashResult, NLSolverStats, Status

__all__ = ["NLNewtonSettings", "NLNewtonSolver", "NLNewtonStats"]

#: Armijo fraction of the backtracking line search.
_ARMIJO = 1e-4
#: Halvings of the step before giving up on a decrease.
_HALVINGS = 30
#: Levenberg-Marquardt damping tries (lambda = |Phi|, x10 each) when Newton's step fails.
_LM_TRIES = 6
#: Projection steps when neither direction decreases |Phi| (then Newton resumes).
_PROJECTION_STEPS = 20


@dataclass(frozen=True)
class NLNewtonStats(NLSolverStats):
    """One Newton update; ``natural_residual`` is |Phi|_inf at its end.

    Attributes
    ----------
    iterations
        Newton steps (each damped by its line search).
    active
        Components held at a bound in the last step.
    min_step
        The smallest damping factor of the line search used, 1 for full steps.
    lm_steps
        Steps taken along the Levenberg-Marquardt direction instead.
    projection_rounds
        Rounds of projection steps taken when neither direction decreased |Phi|.
    br_sweeps
        Sweeps of IPOPT best responses taken when the projection steps did not
        decrease |Phi| either.
    """

    iterations: int = 0
    active: int = 0
    min_step: float = 1.0
    lm_steps: int = 0
    projection_rounds: int = 0
    br_sweeps: int = 0


@dataclass(frozen=True)
class NLNewtonSettings(Settings, keys={"max_iter": "nlgame.newton_iters",
                                       "tol": "nlgame.newton_tol"}):
    """Numerics of :class:`NLNewtonSolver` (``nlgame.newton_iters``, ``nlgame.newton_tol``)."""

    max_iter: int = 30
    tol: float = 1e-10


class NLNewtonSolver(WarmMoves, AbstractNonlinearNashSolver):
    """Active-set (semismooth) Newton on the natural residual (see the module docstring).

    Its settings (iterations and tolerance) are an :class:`NLNewtonSettings`.
    """

    name = "newton"
    exact = True
    settings_type = NLNewtonSettings

    def _solve(self, wg: NonlinearWeightedGame, d: NLUpdateData) -> NashResult:
        s, tm, args = self.settings, wg.theta_max, wg.args(d)
        U = self._start(wg)
        F = wg.residual(U, d, args)
        phi = U - wg.project(U - F)
        r = float(np.max(np.abs(phi)))
        it, n_act, min_step, n_lm, n_proj, n_sweeps = 0, 0, 1.0, 0, 0, 0
        status = Status.SOLVED
        while r > s.tol:
            if it >= s.max_iter:
                status = Status.MAX_ITER
                break
            if not math.isfinite(r):
                status = Status.NONFINITE
                break
            it += 1
            J = wg.jacobian(U, d, args)
            act = np.zeros(U.size, bool) if tm is None else np.abs(U - F) >= tm
            free = ~act
            dU = np.zeros_like(U)
            dU[act] = -phi[act]
            rhs = -F[free] - J[np.ix_(free, act)] @ dU[act]
            Jff = J[np.ix_(free, free)]
            try:
                dU[free] = np.linalg.solve(Jff, rhs)
            except np.linalg.LinAlgError:
                dU[free] = np.linalg.lstsq(Jff, rhs, rcond=None)[0]
            n_act = int(act.sum())
            m0 = float(phi @ phi)
            Ut, Ft, pt, alpha, ok = self._search(wg, d, args, U, dU, m0)
            if not ok:  # no decrease along Newton's direction (a kink of F): Levenberg-Marquardt
                Jphi = J.copy()
                Jphi[act] = np.eye(U.size)[act]
                g = Jphi.T @ phi
                lam = math.sqrt(m0)
                for _ in range(_LM_TRIES):
                    dU = -np.linalg.solve(Jphi.T @ Jphi + lam * np.eye(U.size), g)
                    Ut, Ft, pt, alpha, ok = self._search(wg, d, args, U, dU, m0)
                    if ok:
                        break
                    lam *= 10.0
                n_lm += 1
            if not ok:  # stuck: projection steps U <- proj(U - tau F), tau = 1/|J|_2
                tau = 1.0 / max(float(np.linalg.norm(J, 2)), 1e-300)
                Ut, Ft = U, F
                for _ in range(_PROJECTION_STEPS):
                    Ut = wg.project(Ut - tau * Ft)
                    Ft = wg.residual(Ut, d, args)
                pt, alpha = Ut - wg.project(Ut - Ft), 0.0
                n_proj += 1
                if float(pt @ pt) >= m0:  # still stuck: one sweep of IPOPT best responses
                    Ut = self._sweep(wg, d, U)
                    Ft = wg.residual(Ut, d, args)
                    pt = Ut - wg.project(Ut - Ft)
                    n_sweeps += 1
            min_step = min(min_step, alpha)
            U, F, phi = Ut, Ft, pt
            r = float(np.max(np.abs(phi)))
        if np.isfinite(U).all():
            self._U = U.copy()
        stats = NLNewtonStats(natural_residual=r, iterations=it, active=n_act,
                              min_step=min_step, lm_steps=n_lm,
                              projection_rounds=n_proj, br_sweeps=n_sweeps)
        return NashResult(U, status, it, residual_norm=r, stats=stats)

    @staticmethod
    def _sweep(wg: NonlinearWeightedGame, d: NLUpdateData, U: np.ndarray) -> np.ndarray:
        """One Gauss-Seidel sweep of IPOPT best responses from U (the last globalization)."""
        U = U.copy()
        nc = wg.n_control
        rb = wg.rbar(d)
        for i in range(2):
            br = wg.best_response(i, U, d, rb)
            if br.success:
                U[i * nc:(i + 1) * nc] = br.U
        return U

    @staticmethod
    def _search(wg: NonlinearWeightedGame, d: NLUpdateData, args: tuple, U: np.ndarray,
                dU: np.ndarray, m0: float
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, bool]:
        """Backtracking along dU (clipped to the box) until |Phi|^2 decreases (Armijo)."""
        alpha = 1.0
        for _ in range(_HALVINGS):
            Ut = wg.project(U + alpha * dU)
            Ft = wg.residual(Ut, d, args)
            pt = Ut - wg.project(Ut - Ft)
            if float(pt @ pt) <= (1.0 - _ARMIJO * alpha) * m0:
                return Ut, Ft, pt, alpha, True
            alpha *= 0.5
        return Ut, Ft, pt, alpha, False
