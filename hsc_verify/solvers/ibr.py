"""Iterated best response (IBR): the paper's procedure, each agent's own QP by Clarabel.

One *sweep* is a Gauss-Seidel pass: the human's best response to the
automation's current moves, then the automation's best response to the
human's new moves. Agent i's own problem, J_i / q_i in the potential-game
form of game.md, is the box QP

    min_{U_i}  1/2 U_i' (G_i'G_i + eps_i I) U_i - (b_i - G_i'G_j U_j)' U_i,
    eps_i = block * w_itheta / q_i,   |U_i| <= theta_max,

i.e. the diagonal block M_ii of the potential QP and the right-hand side
b_i - M_ij U_j (b = wg.rhs(d)); the box is a nonnegative cone
[I; -I] U_i <= theta_max. An agent with q_i = 0 has the best response U_i = 0.
One Clarabel problem is built per agent and weight set and only its linear
term is updated (``DefaultSolver.update(q=...)``) at every best response.

Each update is warm-started from the previous update's solution and runs at
most ``max_iter`` sweeps (the paper: 5), stopping earlier when a sweep moves U
by less than ``tol`` (inf-norm, rad). Gauss-Seidel on this game converges
linearly, often with a contraction factor above 0.99 (game.md), so 5 sweeps
are generally *not* the equilibrium. The status says so: :attr:`Status.SOLVED`
only when a sweep met the step tolerance, :attr:`Status.MAX_ITER` when the
sweeps ran out first (``stats.converged`` is the same fact). The paper's
fixed 5-sweep procedure therefore ends at ``MAX_ITER`` by design, and who
runs it accepts that explicitly (``accept=ACCEPT_ITERATION_LIMIT`` on
:func:`hsc_verify.sim.engine.run`); the certificate's Nash gap says how far
the result is from the equilibrium. :func:`ibr_study` measures the distance
to the exact equilibrium sweep by sweep.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from itertools import pairwise

import numpy as np

from ..config import ConfigError
from ..game.potential import UpdateData, WeightedGame
from ..numerics.clarabel_ import BoxQPClarabel
from ..settings import Settings
from .base import AbstractQPSolver, WarmMoves
from .status import ACCEPT_ITERATION_LIMIT, NashResult, SolverStats, Status

__all__ = ["IBRSettings", "IBRSolver", "IBRStats", "IBRStudy", "ibr_study"]


@dataclass(frozen=True)
class IBRSettings(Settings, prefix="ibr."):
    """Numerics of :class:`IBRSolver`.

    Attributes
    ----------
    max_iter
        Best-response sweeps per update (``ibr.max_iter``, the paper's 5).
    tol
        Stop early when a sweep moves U by less than this, rad (``ibr.tol``).
    qp_tol
        Clarabel's gap and feasibility tolerances for each agent's QP (not a
        config key); 1e-12 gives best responses to about 1e-10 rad.
    """

    max_iter: int = 5
    tol: float = 1e-10
    qp_tol: float = 1e-12

    def __post_init__(self) -> None:
        super().__post_init__()
        v = self.qp_tol
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (
                math.isfinite(v) and v > 0.0):
            raise ConfigError("ibr.qp_tol", v, "must be a finite number > 0")


@dataclass(frozen=True)
class IBRStats(SolverStats):
    """The sweeps of one IBR update.

    Attributes
    ----------
    converged
        True when a sweep moved U by less than ``tol`` (the status is then SOLVED).
    step_norms
        |U_k - U_{k-1}|_inf after each sweep, rad.
    contraction_last, contraction_median
        Last and median ratio of successive step norms (nan with fewer than two).
    qp_status
        The failed best response (agent and Clarabel status), or None.
    """

    converged: bool
    step_norms: tuple[float, ...]
    contraction_last: float
    contraction_median: float
    qp_status: str | None = None


#: One agent's best-response QP (Clarabel, updatable linear term).
_AgentQP = BoxQPClarabel


class _Sweeper:
    """The two agents' QPs of one weighted game and the Gauss-Seidel sweep."""

    def __init__(self, wg: WeightedGame, tol: float) -> None:
        self.wg = wg
        nc = wg.game.n_control
        self.nc = nc
        M = wg.M
        self.sl = (slice(0, nc), slice(nc, 2 * nc))
        self.Mii = [M[s, s] for s in self.sl]
        self.Mij = (M[:nc, nc:], M[nc:, :nc])
        self.qps = tuple(_AgentQP(self.Mii[i], wg.game.theta_max, tol) if wg.active[i]
                         else None for i in range(2))

    def sweep(self, U: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, str | None]:
        """One Gauss-Seidel sweep from U (H first, then A); returns (U_new, failure status)."""
        U = U.copy()
        for i in range(2):
            si, sj = self.sl[i], self.sl[1 - i]
            qp = self.qps[i]
            if qp is None:
                U[si] = 0.0
                continue
            rhs = b[si] - self.Mij[i] @ U[sj]
            u, st = qp.solve(rhs)
            if st not in ("Solved", "AlmostSolved") or not np.isfinite(u).all():
                return U, f"agent {'HA'[i]}: {st}"
            U[si] = u
        return U, None


def _contraction(steps: list[float]) -> tuple[float, float]:
    """(last, median) ratio of successive step norms (nan with fewer than two)."""
    r = [b / a for a, b in pairwise(steps) if a > 0.0]
    if not r:
        return float("nan"), float("nan")
    return r[-1], float(np.median(r))


class IBRSolver(WarmMoves, AbstractQPSolver):
    """Iterated best response, warm-started from the previous update (module docstring).

    Parameters
    ----------
    settings
        Sweeps, step tolerance and inner QP tolerance (default: the paper's 5 sweeps).
    """

    name = "ibr"
    exact = False
    accept = ACCEPT_ITERATION_LIMIT  # the paper's fixed sweeps end at MAX_ITER by design
    settings_type = IBRSettings
    settings: IBRSettings

    def __init__(self, settings: IBRSettings | None = None) -> None:
        super().__init__(settings)
        self._sweepers: dict[int, _Sweeper] = {}

    def _sweeper(self, wg: WeightedGame) -> _Sweeper:
        sw = self._sweepers.get(id(wg))
        if sw is None or sw.wg is not wg:
            if len(self._sweepers) >= 64:
                self._sweepers.clear()
            sw = self._sweepers[id(wg)] = _Sweeper(wg, self.settings.qp_tol)
        return sw

    def solve_rhs(self, wg: WeightedGame, b: np.ndarray) -> NashResult:
        """One update for the potential QP's right-hand side b.

        Returns
        -------
        NashResult
            ``SOLVED`` when a sweep moved U by less than ``tol``, ``MAX_ITER``
            after ``max_iter`` sweeps without (the paper's procedure),
            ``QP_FAILED`` / ``NONFINITE`` on a failed best response.
        """
        t0 = time.perf_counter()
        b = np.asarray(b, dtype=float)
        s = self.settings
        sw = self._sweeper(wg)
        n = 2 * sw.nc
        U = self._U if self._U is not None and self._U.shape == (n,) else np.zeros(n)
        steps: list[float] = []
        failure = None
        converged = False
        for _ in range(s.max_iter):
            U_new, failure = sw.sweep(U, b)
            if failure is not None:
                break
            step = float(np.max(np.abs(U_new - U)))
            steps.append(step)
            U = U_new
            if step < s.tol:
                converged = True
                break
        last, med = _contraction(steps)
        stats = IBRStats(converged, tuple(steps), last, med, failure)
        el = time.perf_counter() - t0
        if failure is not None:
            return NashResult(U, Status.QP_FAILED, len(steps), el,
                              steps[-1] if steps else float("nan"), stats)
        if not np.isfinite(U).all():
            return NashResult(U, Status.NONFINITE, len(steps), el, float("nan"), stats)
        self._U = U
        return NashResult(U.copy(), Status.SOLVED if converged else Status.MAX_ITER,
                          len(steps), el, steps[-1] if steps else 0.0, stats)


@dataclass(frozen=True)
class IBRStudy:
    """Convergence of IBR from a cold start towards the exact equilibrium.

    Attributes
    ----------
    distances
        |U_k - U*|_inf after sweep k = 1..n_iter, rad.
    contraction
        Contraction factor fitted to the tail of the distances: geometric
        least squares over the second half of the sweeps whose distance is
        above both ``floor`` and 10 x the smallest distance seen (which
        leaves out the plateau at the inner QP's precision, ~2e-9 rad); 0 if
        IBR reached U* exactly, nan with fewer than two such sweeps.
    tol
        The convergence threshold, rad.
    sweeps_to_tol
        The first k with distance <= tol, or None within n_iter sweeps.
    sweeps_to_tol_estimate
        sweeps_to_tol when reached, else the extrapolation
        n_iter + log(tol / d_n) / log(contraction) (inf if contraction >= 1).
    """

    distances: np.ndarray
    contraction: float
    tol: float
    sweeps_to_tol: int | None
    sweeps_to_tol_estimate: float

    def at(self, k: int) -> float:
        """Distance after sweep k (1-based)."""
        return float(self.distances[k - 1])


def ibr_study(wg: WeightedGame, d: UpdateData | None, U_exact: np.ndarray, n_iter: int,
              tol: float = 1e-8, b: np.ndarray | None = None,
              settings: IBRSettings | None = None, floor: float = 1e-9) -> IBRStudy:
    """Distance |U_k - U*|_inf after each IBR sweep from U = 0, and the fitted contraction.

    Parameters
    ----------
    wg, d
        The game and one update's data (or ``d=None`` with ``b`` given).
    U_exact
        The exact equilibrium U* (e.g. from the exact solver).
    n_iter
        Sweeps to run.
    tol
        Convergence threshold for ``sweeps_to_tol``.
    b
        The right-hand side instead of d.
    settings
        For the inner QP tolerance.
    floor
        Distances below this are at the inner solver's precision and are left
        out of the fit.
    """
    if n_iter < 1:
        raise ValueError(f"n_iter = {n_iter}: must be >= 1")
    settings = settings or IBRSettings()
    if b is None:
        if d is None:
            raise ValueError("give the update data d or the right-hand side b")
        b = wg.rhs(d)
    sw = _Sweeper(wg, settings.qp_tol)
    U_exact = np.asarray(U_exact, dtype=float)
    U = np.zeros_like(U_exact)
    dist = np.empty(n_iter)
    for k in range(n_iter):
        U, failure = sw.sweep(U, b)
        if failure is not None:
            raise RuntimeError(f"IBR study: Clarabel failed at sweep {k + 1} ({failure})")
        dist[k] = np.max(np.abs(U - U_exact))
    hit = np.flatnonzero(dist <= tol)
    reached = int(hit[0]) + 1 if hit.size else None
    rho = _fit_rate(dist, floor)
    if reached is not None:
        est = float(reached)
    elif rho > 0.0 and rho < 1.0 and dist[-1] > 0.0:
        est = n_iter + math.log(tol / dist[-1]) / math.log(rho)
    else:
        est = math.inf
    return IBRStudy(dist, rho, tol, reached, est)


def _fit_rate(dist: np.ndarray, floor: float) -> float:
    if dist[-1] == 0.0:
        return 0.0
    k = np.flatnonzero(dist > max(floor, 10.0 * float(dist.min())))
    if k.size < 2:
        return float("nan")
    k = k[k.size // 2:] if k.size >= 4 else k
    slope = np.polyfit(k.astype(float), np.log(dist[k]), 1)[0]
    return float(np.exp(slope))
