"""The continuation Newton-GMRES driver of both C/GMRES (linear game and nonlinear game).

Both solvers drive a barrier-augmented residual F_bar(U) of the update's data
to zero, one inexact Newton step per update from the previous update's moves
(Ohtsuka 2004). What differs between them is only the residual and its
Jacobian-vector product, which a :class:`BarrierResidual` gives for one
update: the linear game's is M U - b plus the barrier, with forward-difference
products and Jacobi scaling (:mod:`hsc_verify.solvers.cgmres`); the
nonlinear game's is CasADi's F(U) plus the barrier, with exact products and
the linear game as preconditioner (:mod:`hsc_verify.solvers.nl_cgmres`). The
rest is written once here, in the manner of autogenu's
``continuation_gmres.hpp`` over its matrix-free GMRES
(:func:`hsc_verify.numerics.gmres.gmres`, which knows only its product):

- :class:`Continuation` keeps the previous update's moves and residual and
  the update count, and performs one update: the initial Newton-GMRES solve
  from U = 0 (first update, after a reset or a fallback: ``newton_iters``
  steps of at most ``newton_k_max`` GMRES iterations, the step cut and then
  halved until |F_bar| decreases by the Armijo fraction 1e-4, until
  |F_bar|_2 <= ``newton_tol`` max(1, |F_bar(0)|_2)), or one continuation step
  J dU = (1 - zeta dt) F_{k-1} - F_bar(U_{k-1}) of at most ``k_max``
  iterations, cut by :func:`fraction_to_boundary`;
- :func:`guard_residual` checks |F_bar| after the update; a failure raises
  :class:`~hsc_verify.solvers.status.SolverError`, or with ``fallback`` is
  handed to the solver (:attr:`Step.failure`), whose own fallback answers.

Every iterate is kept strictly inside the box |U| < theta_max (the log
barrier is infinite on the bound).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Generic, NamedTuple, Protocol, TypeVar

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


class _Point(Protocol):
    """The residual at one U: at least the moves U and F_bar(U)."""

    U: np.ndarray
    F: np.ndarray


P = TypeVar("P", bound=_Point)


class LinearSystem(NamedTuple):
    """The (preconditioned) Newton system at one point, as GMRES sees it.

    Attributes
    ----------
    matvec
        ``matvec(v, out)``: ``out = P^-1 J_bar v - shift v``.
    precondition
        r -> P^-1 r (the identity without preconditioning).
    shift
        The shift of ``matvec`` (:func:`~hsc_verify.numerics.gmres.gmres`).
    record
        Fields of the update's statistics the system sets (the linear
        game's forward-difference step).
    """

    matvec: Callable[[np.ndarray, np.ndarray], None]
    precondition: Callable[[np.ndarray], np.ndarray]
    shift: float
    record: dict[str, Any]


class BarrierResidual(Protocol[P]):
    """F_bar of one update, as the driver uses it.

    Attributes
    ----------
    n
        The number of moves 2 N_c.
    theta_max
        The bound, rad (None: unbounded).
    """

    n: int
    theta_max: float | None

    def point(self, U: np.ndarray) -> P:
        """The residual at U."""
        ...

    def system(self, p: P) -> LinearSystem:
        """The Newton system at ``p``."""
        ...


class ContinuationSettings(Protocol):
    """The numerics the driver reads (both C/GMRES settings have them)."""

    k_max: int
    zeta_dt: float
    newton_iters: int
    newton_k_max: int
    residual_bound: float
    fallback: bool
    boundary_fraction: float
    gmres_rtol: float
    newton_tol: float


@dataclass
class Step(Generic[P]):
    """One update of the driver.

    Attributes
    ----------
    update
        Its index since the last reset.
    U_prev
        The previous update's moves it started from (None: an initial solve).
    point
        The residual at the new moves (None after a failure).
    residual
        |F_bar|_2 at the new moves (NaN after a failure).
    record
        The statistics' fields (GMRES iterations and estimate, cut components,
        ``newton`` and its steps).
    failure
        The guard failure handed to the solver's fallback, or None.
    """

    update: int
    U_prev: np.ndarray | None
    point: P | None = None
    residual: float = math.nan
    record: dict[str, Any] = field(default_factory=dict)
    failure: SolverError | None = None


class Continuation(Generic[P]):
    """The state of one C/GMRES and its Newton-GMRES update (module docstring).

    Parameters
    ----------
    settings
        The solver's numerics.

    Attributes
    ----------
    update_index
        Updates since the last reset (the index named in a SolverError).
    U, F
        The previous update's moves and F_bar, or None (the next update is
        an initial solve).
    """

    def __init__(self, settings: ContinuationSettings) -> None:
        self.settings = settings
        self.update_index = 0
        self.U: np.ndarray | None = None
        self.F: np.ndarray | None = None
        self._ws: tuple[GMRESWorkspace, GMRESWorkspace] | None = None

    def reset(self) -> None:
        """Forget the previous solution: the next update is an initial solve from U = 0."""
        self.update_index = 0
        self.U = self.F = None

    def resume(self, U: np.ndarray, F: np.ndarray) -> None:
        """Continue the next update from U with F_bar(U) = F (another solver's answer)."""
        self.U, self.F = U, F

    def update(self, solver: str, res: BarrierResidual[P]) -> Step[P]:
        """One update of the residual ``res`` (initial solve or continuation step).

        Parameters
        ----------
        solver
            The solver's name (in a SolverError).
        res
            The update's residual.

        Raises
        ------
        SolverError
            On a guard failure (non-finite values, |F_bar| past
            ``residual_bound``) unless ``fallback`` is set; with it the failure
            is returned in :attr:`Step.failure` and the next update re-initialises.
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

    def _continue(self, res: BarrierResidual[P], U_prev: np.ndarray
                  ) -> tuple[P, dict[str, Any]]:
        s = self.settings
        F_prev = self.F
        assert F_prev is not None
        p0 = res.point(U_prev)
        rhs = -p0.F if s.zeta_dt == 1.0 else (1.0 - s.zeta_dt) * F_prev - p0.F
        system = res.system(p0)
        dU, gres, it = gmres(system.matvec, system.precondition(rhs), s.k_max,
                             self._workspaces(res.n)[0], s.gmres_rtol, system.shift)
        U, ncut = fraction_to_boundary(U_prev, U_prev + dU, res.theta_max, s.boundary_fraction)
        return res.point(U), {"gmres_iterations": it, "gmres_residual": gres, "step_cut": ncut,
                              "newton": False, **system.record}

    def _initial(self, res: BarrierResidual[P]) -> tuple[P, dict[str, Any]]:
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
    """Mixin of both C/GMRES: the driver, and the solver that answers after a guard failure.

    Parameters
    ----------
    settings
        The numerics (default: ``settings_type``'s defaults).

    Attributes
    ----------
    continuation
        The driver (its state is the warm start).
    """

    exact = False
    warm_start = True
    settings_type: Any
    #: The solver that answers with ``fallback`` after a guard failure.
    fallback_type: Any

    def __init__(self, settings: Any = None) -> None:
        self.settings = settings or self.settings_type()
        self.continuation: Continuation[Any] = Continuation(self.settings)
        self._fallback = self.fallback_type()

    @property
    def update_index(self) -> int:
        """Updates since the last reset (the index named in a SolverError)."""
        return self.continuation.update_index

    def reset(self) -> None:
        """Forget the previous solution: the next update starts by Newton-GMRES from U = 0."""
        self.continuation.reset()
        self._fallback.reset()
