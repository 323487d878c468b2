"""The closed loop with nonlinear prediction (nonlinear_game.md), driven by :class:`SteppedRun`.

With ``mpc.prediction = nonlinear`` a :class:`~hsc_verify.sim.engine.SteppedRun`
hands its updates to a :class:`NonlinearLoop`. Per update j the loop forms the
update's :class:`~hsc_verify.game.nl_game.NLUpdateData` (the lateral state and
each agent's paths at X_j + v_x k dt: the same path windows the linear loop
uses, each agent's own when its perception differs, conflicts.md), calls the
nonlinear solver's ``solve(wg, d)``, records the moves, the costs J_i on the
nonlinear prediction, the solver's residual and time, and then reuses the
engine's own seams: ``_apply`` (actuation delays) and ``_plant_block`` (the
plant, linear or nonlinear, with the road disturbance). What the linear loop
needs and this one does not (the potential QP's right-hand side b) is left
NaN.

Not modelled: two games per update (an observer or the automation's belief
game); :class:`NonlinearLoop` refuses them in one line (the configuration
already refuses ``estimation.enabled`` with nonlinear prediction).

Certification (:meth:`NonlinearLoop.certify`, ``result(certify=True)``):
every update's joint natural residual |U - proj(U - F(U))|_inf (one residual
evaluation each, about 0.5 ms), and the local Nash gap by two IPOPT best
responses from U at every ``nlgame.gap_every``-th update (default every
update: about 40-100 ms per update, i.e. 20-45 s for a 450-update run; the
friction study samples every 10th). Updates whose gap was not computed are
NaN and are left out of the run's certification
(:attr:`~hsc_verify.sim.result.RunResult.certified_rows`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from ..config import ConfigError
from ..game.nl_game import NLUpdateData, NonlinearWeightedGame
from ..scenario.obstacle import path_shape
from ..solvers.nl_base import AbstractNonlinearNashSolver
from ..solvers.nl_newton import NLNewtonSolver

if TYPE_CHECKING:
    from .engine import SteppedRun
    from .result import Window
    from .setup import Setup

__all__ = ["NonlinearLoop"]


class NonlinearLoop:
    """The nonlinear-prediction updates of one :class:`~hsc_verify.sim.engine.SteppedRun`.

    Parameters
    ----------
    setup
        The mode's model (``setup.nonlinear_prediction`` is true).
    solver
        An :class:`~hsc_verify.solvers.nl_base.AbstractNonlinearNashSolver`
        (default: semismooth Newton with the configured settings).
    observer, automation_game
        The engine's arguments: an observer, or ``"belief"``, is refused.

    Raises
    ------
    TypeError
        When ``solver`` is not a nonlinear-game solver.
    ConfigError
        For two games per update (observer or belief game).
    """

    def __init__(self, setup: Setup, solver: Any, observer: Any = None,
                 automation_game: str | None = None) -> None:
        if observer is not None or automation_game == "belief":
            raise ConfigError("mpc.prediction", "nonlinear", "is not combined with an observer"
                              " or the belief game (two games per update predict linearly)")
        if solver is None:
            solver = NLNewtonSolver.from_config(setup.cfg)
        if not isinstance(solver, AbstractNonlinearNashSolver):
            raise TypeError(f"solver = {solver!r}: with mpc.prediction = nonlinear it must be "
                            "an AbstractNonlinearNashSolver (ibr, newton or cgmres)")
        self.setup = setup
        self.solver = solver

    def weighted(self, sr: SteppedRun, w_ar: float) -> NonlinearWeightedGame:
        """The nonlinear game of the run's human and the automation's weight ``w_ar``."""
        assert sr.w_H is not None
        return self.setup.nl_weighted(sr.w_H, self.setup.automation(w_ar))

    def data(self, sr: SteppedRun, j: int, x: np.ndarray) -> NLUpdateData:
        """Update j's data at lateral state x: its paths as the engine holds them."""
        return NLUpdateData.from_paths(x, sr._R(slice(j, j + 1))[0])

    def advance(self, sr: SteppedRun, j0: int, j1: int,
                progress: Callable[[int, int], None] | None) -> Window:
        """Updates j0..j1-1 of ``sr`` (see the module docstring)."""
        s = self.setup
        wg = self.weighted(sr, sr.w_AR)
        nc, M, G = s.mpc.n_control, sr.n_updates, s.game.G
        solver, accept = self.solver, sr.accept
        P, Q = (sr._P, sr._Q) if sr._linear else (None, None)
        x, X = sr.x, sr._X
        for j in range(j0, j1):
            if not sr._linear:  # the paths at the integrated X
                if sr.perceived:
                    sr._paths_at(j, X)
                else:
                    sr._Sig[j] = path_shape(s.scenario, X + sr._kpred)
                    sr._SG[j] = sr._Sig[j] @ G
            d = self.data(sr, j, x)
            res = solver.solve(wg, d)
            U = res.U
            if res.status not in accept or not np.isfinite(U).all():
                raise sr._refusal(res, j)
            sr._X0s[j], sr._Us[j], sr._Bs[j] = x, U, np.nan
            sr._wars[j] = sr.w_AR
            sr._stime[j] = res.solve_time
            sr._resid[j] = res.residual_norm
            sr._J[j] = wg.costs(U, d)
            sr._apply(j, U[0], U[nc])
            x, X = sr._plant_block(j, x, X, P, Q)
            if progress is not None:
                progress(j + 1, M)
        sr.x, sr._X = x, X
        return sr._window(j0, j1)

    def certify(self, sr: SteppedRun) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(kkt (M,), gap (M,), rows): every update's natural residual, the gaps of ``rows``.

        ``rows`` are the updates 0, n, 2n, ... (n = ``nlgame.gap_every``) whose local
        Nash gap was computed by IPOPT best responses; the other gaps are NaN.
        """
        M = sr.n_updates
        every = int(self.setup.cfg["nlgame.gap_every"])
        rows = np.arange(0, M, every)
        kkt, gap = np.full(M, np.nan), np.full(M, np.nan)
        sampled = np.zeros(M, bool)
        sampled[rows] = True
        for j in range(M):
            wg = self.weighted(sr, float(sr._wars[j]))
            d = self.data(sr, j, sr._X0s[j])
            if sampled[j]:
                c = wg.certificate(sr._Us[j], d)
                kkt[j], gap[j] = c.kkt_residual, c.nash_gap
            else:
                kkt[j] = wg.natural_residual(sr._Us[j], d)
        return kkt, gap, rows
