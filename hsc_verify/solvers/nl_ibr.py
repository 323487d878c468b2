"""Iterated best response with IPOPT best responses: the reference of the nonlinear game.

One *sweep* is a Gauss-Seidel pass, as in the linear IBR
(:mod:`hsc_verify.solvers.ibr`): the human's best response to the
automation's current moves, then the automation's to the human's new ones.
Each best response is an IPOPT solve of J_i / q_i over U_i with the box as
variable bounds, to IPOPT's tolerance ``nlgame.ipopt_tol``
(:meth:`~hsc_verify.game.nl_game.NonlinearWeightedGame.best_response`,
warm-started at the current U_i). Unlike the paper's 5 sweeps, the sweeps run
*to convergence*: until one moves U by less than ``nlgame.ibr_tol`` (rad,
inf-norm), at most ``nlgame.ibr_max_sweeps``; :attr:`Status.SOLVED` only
then, :attr:`Status.MAX_ITER` when the sweeps ran out, :attr:`Status.NLP_FAILED`
when IPOPT did not converge. At the fixed point each U_i is an IPOPT
(local) minimiser of J_i given the other's moves: a local Nash equilibrium
(nonlinear_game.md, solver 1, the reference).

Each update is warm-started from the previous update's solution (U = 0 after
:meth:`NLIBRSolver.reset`). The Gauss-Seidel contraction factor is the
linear game's near straight driving: measured 0.01-0.05 per sweep in the
conflict cases (many bounds active), 0.19 (assistive, active safety) and
0.78 (neutral) with the agents in agreement, so a converged update takes
about 3 to 60 sweeps. ``residual_norm`` is the natural residual
|U - proj(U - F(U))|_inf (rad) at the result.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..game.nl_game import NLUpdateData, NonlinearWeightedGame
from ..settings import Settings
from .base import AbstractNonlinearNashSolver, WarmMoves
from .status import NashResult, NLSolverStats, Status

__all__ = ["NLIBRSettings", "NLIBRSolver", "NLIBRStats"]


@dataclass(frozen=True)
class NLIBRSettings(Settings, prefix="nlgame.ibr_"):
    """Numerics of :class:`NLIBRSolver` (``nlgame.ibr_max_sweeps``, ``nlgame.ibr_tol``).

    Attributes
    ----------
    max_sweeps
        Sweeps per update.
    tol
        Convergence: a sweep moves U by less than this, rad.
    """

    max_sweeps: int = 200
    tol: float = 1e-9


@dataclass(frozen=True)
class NLIBRStats(NLSolverStats):
    """One IBR-IPOPT update.

    Attributes
    ----------
    sweeps
        Sweeps run.
    converged
        True when a sweep met the step tolerance.
    last_step
        |U change| of the last sweep, rad.
    best_responses
        IPOPT solves run.
    ipopt_iterations
        IPOPT iterations, summed.
    ipopt_seconds
        Wall time inside IPOPT, summed, s.
    ipopt_status
        IPOPT's return status of the last best response.
    first_br_seconds
        Wall time of the update's first best response (the human's, started
        from the previous update's solution: what one IPOPT best response per
        update costs), s.
    """

    sweeps: int = 0
    converged: bool = False
    last_step: float = math.nan
    best_responses: int = 0
    ipopt_iterations: int = 0
    ipopt_seconds: float = 0.0
    ipopt_status: str = ""
    first_br_seconds: float = math.nan


class NLIBRSolver(WarmMoves, AbstractNonlinearNashSolver):
    """Gauss-Seidel IBR, IPOPT best responses, to convergence (the module docstring)."""

    name = "ibr"
    exact = True
    settings_type = NLIBRSettings

    def _solve(self, wg: NonlinearWeightedGame, d: NLUpdateData) -> NashResult:
        U = self._start(wg)
        nc, s, rb = wg.n_control, self.settings, wg.rbar(d)
        n_br = its = 0
        t_ipopt, step, last, first = 0.0, math.inf, "", math.nan
        status = Status.MAX_ITER
        sweeps = 0
        while sweeps < s.max_sweeps:
            sweeps += 1
            step = 0.0
            for i in range(2):
                br = wg.best_response(i, U, d, rb)
                if wg.active[i]:
                    if n_br == 0:
                        first = br.seconds
                    n_br += 1
                    its += br.iterations
                    t_ipopt += br.seconds
                    last = br.status
                if not br.success:
                    status = Status.NLP_FAILED
                    break
                si = slice(i * nc, (i + 1) * nc)
                step = max(step, float(np.max(np.abs(br.U - U[si]))))
                U[si] = br.U
            if status is Status.NLP_FAILED:
                break
            if step < s.tol:
                status = Status.SOLVED
                break
        nat = wg.natural_residual(U, d) if np.isfinite(U).all() else math.nan
        if status is not Status.NLP_FAILED:
            self._U = U.copy()
        stats = NLIBRStats(natural_residual=nat, sweeps=sweeps,
                           converged=status is Status.SOLVED, last_step=step,
                           best_responses=n_br, ipopt_iterations=its, ipopt_seconds=t_ipopt,
                           ipopt_status=last, first_br_seconds=first)
        return NashResult(U, status, sweeps, residual_norm=nat, stats=stats)
