"""The continuation Newton-GMRES of both C/GMRES (Ohtsuka 2004), written once.

The linear game's C/GMRES (:mod:`~hsc_verify.solvers.cgmres`: M U - b, forward
differences, Jacobi scaling) and the nonlinear game's
(:mod:`~hsc_verify.solvers.nl_cgmres`: CasADi's F, exact products, the linear
game as preconditioner) differ only in their barrier-augmented residual
F_bar(U) and its products, given per update as a :class:`BarrierResidual`;
the rest is here, over the matrix-free GMRES that knows only its product
(:func:`hsc_verify.numerics.gmres.gmres`), in the manner of autogenu's
``continuation_gmres.hpp``.

The continuation (discrete time)
--------------------------------
Update k receives new data d_k. With the previous solution U_{k-1} and the
previous update's residual F_{k-1} = F_bar(U_{k-1}; d_{k-1}), C/GMRES solves

    J(U_{k-1}; d_k) dU = (1 - zeta dt) F_{k-1} - F_bar(U_{k-1}; d_k)

by at most ``k_max`` GMRES iterations (x0 = 0, no restart, earlier only at
``gmres_rtol`` relative) and sets U_k = U_{k-1} + dU, cut by
:func:`fraction_to_boundary`. To first order F_bar(U_k; d_k) = (1 - zeta dt)
F_{k-1}: the residual decays at the rate 1 - zeta dt per update, hence
0 < zeta dt < 2; zeta dt = 1 makes each update one inexact Newton step.

The initial solve (first update, after a reset or a fallback) is Newton-GMRES
from U = 0: at most ``newton_iters`` steps of at most ``newton_k_max``
iterations, each step cut and then halved until |F_bar| decreases by the
Armijo fraction 1e-4, until |F_bar|_2 <= ``newton_tol`` max(1, |F_bar(0)|_2).

Step cut and guards
-------------------
With tau = ``boundary_fraction`` each component closes at most the fraction
tau of its distance to the bound it moves towards, and |U_i| <= theta_max
(1 - 1e-12): every iterate stays strictly inside, the barrier finite. After
the update :func:`guard_residual` raises a
:class:`~hsc_verify.solvers.status.SolverError` for a non-finite value or
|F_bar|_2 > ``residual_bound`` (naming the update, counted from the last
reset), unless ``fallback``: then the solver's fallback solver answers.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, NamedTuple, Protocol

import numpy as np

from ..numerics.gmres import GMRESWorkspace, gmres
from .status import SolverError, Status

__all__ = ["INNER", "BarrierResidual", "Continuation", "ContinuationSolver", "LinearSystem",
           "Step", "fraction_to_boundary", "guard_residual"]

#: Largest admissible |U_i| / theta_max (keeps the barrier finite).
INNER = 1.0 - 1e-12


def fraction_to_boundary(U_prev: np.ndarray, U_raw: np.ndarray, theta_max: float | None,
                         tau: float) -> tuple[np.ndarray, int]:
    """Cut the step U_prev -> U_raw componentwise to the fraction tau of the distance to the bound.

    Parameters
    ----------
    U_prev
        The previous (interior) moves, rad.
    U_raw
        The moves after the full step, rad.
    theta_max
        The bound, rad (None: unbounded, nothing is cut).
    tau
        Fraction of the distance to the bound a component may move, in (0, 1).

    Returns
    -------
    U : ndarray
        The cut moves: within [tau (-theta_max) + (1 - tau) U_prev,
        tau theta_max + (1 - tau) U_prev] and strictly inside ``INNER theta_max``.
    n_cut : int
        Components that were cut.
    """
    if theta_max is None:
        return U_raw, 0
    f = 1.0 - tau
    base = U_prev * f
    hi = base + (1.0 - f) * theta_max
    np.minimum(hi, theta_max * INNER, out=hi)
    lo = np.subtract(base, (1.0 - f) * theta_max, out=base)
    np.maximum(lo, -theta_max * INNER, out=lo)
    U = np.minimum(U_raw, hi, out=hi)
    np.maximum(U, lo, out=U)
    return U, int(np.count_nonzero(U != U_raw))


def guard_residual(solver: str, update: int, U: np.ndarray, F: np.ndarray,
                   bound: float) -> float:
    """|F|_2 after a step; raise when it is not finite or above ``bound``.

    Raises
    ------
    SolverError
        NONFINITE (naming the moves or the residual) or RESIDUAL_GROWTH.
    """
    rn = math.sqrt(float(F @ F))
    if not math.isfinite(rn):
        what = "the moves U" if not np.isfinite(U).all() else "the residual F"
        raise SolverError(solver, update, Status.NONFINITE, f"in {what}")
    if rn > bound:
        raise SolverError(solver, update, Status.RESIDUAL_GROWTH,
                          f"|F| = {rn:.3g} > residual_bound = {bound:g}")
    return rn


def _identity(r: np.ndarray) -> np.ndarray:
    return r


class LinearSystem(NamedTuple):
    """The Newton system at one point as GMRES sees it: ``matvec(v, out)`` writes
    P^-1 J_bar v - shift v, ``precondition`` maps r to P^-1 r (default: no
    preconditioner), ``fd_step`` is the products' difference step (None: exact)."""

    matvec: Callable[[np.ndarray, np.ndarray], None]
    shift: float = 0.0
    precondition: Callable[[np.ndarray], np.ndarray] = _identity
    fd_step: float | None = None


class BarrierResidual(Protocol):
    """F_bar of one update: ``n`` moves, the bound ``theta_max`` (rad, None:
    unbounded), ``point(U)`` (an object with the moves ``U`` and ``F`` =
    F_bar(U)) and the Newton system at a point."""

    n: int
    theta_max: float | None

    def point(self, U: np.ndarray) -> Any:
        ...

    def system(self, p: Any) -> LinearSystem:
        ...


class Step(NamedTuple):
    """One update: its index, the moves it started from (None: an initial
    solve), the residual's point at the new moves with |F_bar|_2 and the
    statistics' fields, or (point None) the guard failure the fallback answers."""

    update: int
    U_prev: np.ndarray | None
    point: Any = None
    residual: float = math.nan
    record: dict[str, Any] | None = None
    failure: SolverError | None = None


class Continuation:
    """The state of one C/GMRES and its update (module docstring).

    Parameters
    ----------
    settings
        The solver's numerics (``k_max``, ``zeta_dt``, ``newton_iters``,
        ``newton_k_max``, ``newton_tol``, ``gmres_rtol``, ``boundary_fraction``,
        ``residual_bound``, ``fallback``).

    Attributes
    ----------
    update_index
        Updates since the last reset.
    U, F
        The previous update's moves and F_bar, or None (the next update is an
        initial solve).
    """

    def __init__(self, settings: Any) -> None:
        self.settings = settings
        self.update_index = 0
        self.U: np.ndarray | None = None
        self.F: np.ndarray | None = None
        self._ws: tuple[GMRESWorkspace, GMRESWorkspace] | None = None

    def reset(self) -> None:
        """Forget the previous solution: the next update is an initial solve."""
        self.update_index = 0
        self.U = self.F = None

    def resume(self, U: np.ndarray, F: np.ndarray) -> None:
        """Continue the next update from U with F_bar(U) = F (another solver's answer)."""
        self.U, self.F = U, F

    def update(self, solver: str, res: BarrierResidual) -> Step:
        """One update of ``res`` (``solver`` names it in a SolverError).

        Raises
        ------
        SolverError
            On a guard failure unless ``fallback`` is set; with it the failure
            is returned in the :class:`Step` and the next update re-initialises.
        """
        s = self.settings
        k = self.update_index
        self.update_index = k + 1
        U_prev = self.U
        try:
            p, rec = self._initial(res) if U_prev is None else self._continue(res, U_prev)
            rn = guard_residual(solver, k, p.U, p.F, s.residual_bound)
        except SolverError as err:
            if not s.fallback:
                raise
            self.U = self.F = None
            return Step(k, U_prev, failure=err)
        self.U, self.F = p.U, p.F
        return Step(k, U_prev, p, rn, rec)

    def _workspaces(self, n: int) -> tuple[GMRESWorkspace, GMRESWorkspace]:
        """(continuation, initial solve) workspaces for n moves."""
        if self._ws is None or self._ws[0].n != n:
            s = self.settings
            self._ws = GMRESWorkspace(n, s.k_max), GMRESWorkspace(n, s.newton_k_max)
        return self._ws

    def _continue(self, res: BarrierResidual, U_prev: np.ndarray) -> tuple[Any, dict[str, Any]]:
        s, F_prev = self.settings, self.F
        p0 = res.point(U_prev)
        rhs = -p0.F if s.zeta_dt == 1.0 else (1.0 - s.zeta_dt) * F_prev - p0.F
        system = res.system(p0)
        dU, gres, it = gmres(system.matvec, system.precondition(rhs), s.k_max,
                             self._workspaces(res.n)[0], s.gmres_rtol, system.shift)
        U, ncut = fraction_to_boundary(U_prev, U_prev + dU, res.theta_max, s.boundary_fraction)
        rec = {"gmres_iterations": it, "gmres_residual": gres, "step_cut": ncut, "newton": False}
        if system.fd_step is not None:
            rec["fd_step"] = system.fd_step
        return res.point(U), rec

    def _initial(self, res: BarrierResidual) -> tuple[Any, dict[str, Any]]:
        s = self.settings
        p = res.point(np.zeros(res.n))
        fn = math.sqrt(float(p.F @ p.F))
        tol = s.newton_tol * max(1.0, fn)
        ws = self._workspaces(res.n)[1]
        it_total = n_newton = 0
        while n_newton < s.newton_iters and math.isfinite(fn) and fn > tol:
            n_newton += 1
            system = res.system(p)
            dU, _, gi = gmres(system.matvec, system.precondition(-p.F), s.newton_k_max, ws,
                              s.gmres_rtol, system.shift)
            it_total += gi
            dU = dU.copy()
            alpha = 1.0
            for _ in range(40):  # fraction-to-the-boundary cut, then halving
                U, _ = fraction_to_boundary(p.U, p.U + alpha * dU, res.theta_max,
                                            s.boundary_fraction)
                pt = res.point(U)
                ft = math.sqrt(float(pt.F @ pt.F))
                if not math.isfinite(ft) or ft <= (1.0 - 1e-4 * alpha) * fn:
                    break
                alpha *= 0.5
            p, fn = pt, ft
        return p, {"gmres_iterations": it_total, "newton": True, "newton_iterations": n_newton}


class ContinuationSolver:
    """Mixin of both C/GMRES: the driver (``continuation``), ``update_index``,
    and ``fallback_type``, the solver that answers after a guard failure
    (with ``fallback``); ``settings`` default to ``settings_type``'s."""

    exact = False
    warm_start = True
    settings_type: Any
    fallback_type: Any

    def __init__(self, settings: Any = None) -> None:
        self.settings = settings or self.settings_type()
        self.continuation = Continuation(self.settings)
        self._fallback = self.fallback_type()

    @property
    def update_index(self) -> int:
        """Updates since the last reset (the index named in a SolverError)."""
        return self.continuation.update_index

    def reset(self) -> None:
        """Forget the previous solution: the next update starts by Newton-GMRES from U = 0."""
        self.continuation.reset()
        self._fallback.reset()
