"""C/GMRES on the joint residual of the nonlinear game (nonlinear_game.md, solver 3).

The same method as the linear C/GMRES (:mod:`hsc_verify.solvers.cgmres`,
Ohtsuka 2004), on the nonlinear residual of :mod:`hsc_verify.game.nl_game`:

- residual F(U; d) = 1/2 [grad_{U_H} J_H / q_H ; grad_{U_A} J_A / q_A] on the
  ETD2RK prediction, evaluated by CasADi (reverse-mode AD);
- bounds by the same documented log barrier, mu = ``nlgame.barrier``::

      F_bar(U; d) = F(U; d) + 2 mu U / (theta^2 - U^2)      (elementwise);

- the continuation of the linear C/GMRES, by the same driver
  (:mod:`hsc_verify.solvers.continuation`): one inexact Newton step per
  update (``cgmres.zeta_dt`` = 1) of at most ``cgmres.k_max`` = 10 GMRES
  iterations, cut to the fraction 0.995 of the distance to the bound, and
  the initial Newton-GMRES solve from U = 0;
- Jacobian-vector products are *exact*: CasADi's forward-over-reverse
  directional derivative of F (``jtimes``), plus the barrier's analytic
  curvature 2 mu (theta^2 + U^2) / (theta^2 - U^2)^2 on the diagonal; no
  finite differences;
- left preconditioning by P = M + diag(barrier curvature), M the linear
  game's joint matrix at the same weights (:attr:`NonlinearWeightedGame.M`:
  the Jacobian of F at straight driving with linear tyres), factorised (LU,
  2 N_c = 40) once per update: GMRES solves P^-1 J_bar dU = P^-1 rhs. Near
  straight driving P^-1 J_bar is close to I and GMRES reaches ``gmres_rtol``
  (1e-13 of its right-hand side) in fewer iterations (measured on the 5 s
  default runs of the three modes: 4.7-6.2 GMRES iterations per update on
  average, 2.6-3.0 ms, instead of 7.6-10 and 3.5-4.5 ms with the Jacobi
  scaling D = diag(P); clearances within 1.3e-5 m of Newton's either way).
  A looser ``gmres_rtol`` (1e-10) saves about one more iteration but made the
  continuation fail at the friction study's grip limit (mu 0.1, 30 m/s,
  active safety), so it is not the default. ``preconditioner = "jacobi"``
  keeps the diagonal only, ``"none"`` no scaling. It changes how far the
  iterations get, not dU's equation.

Cost per update: 2 evaluations of F and at most k_max products (about 0.2 ms
and 0.4 ms each with CasADi's SX virtual machine at N_p = 100, on a quiet
machine), one 40 x 40 LU.

Reported: ``residual_norm`` = |F_bar|_2; :class:`NLCGMRESStats` adds the plain
natural residual |U - proj(U - F)|_inf (at a barrier solution about mu over
the bound multiplier), GMRES's iterations and residual estimate, the cut
components. Guards as the driver's; with ``cgmres.fallback`` the semismooth
Newton solver, warm-started at C/GMRES's previous solution, answers with
:attr:`Status.FALLBACK`, and the continuation resumes from Newton's answer
moved inside the box by ``1 - boundary_fraction`` of theta_max.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from scipy.linalg.lapack import dgetrf, dgetrs

from ..config import ConfigError
from ..game.nl_game import NLUpdateData, NonlinearWeightedGame
from ..settings import Settings
from .base import AbstractNonlinearNashSolver
from .continuation import ContinuationSolver, LinearSystem, Step
from .nl_newton import NLNewtonSolver
from .status import NashResult, NLSolverStats, Status

__all__ = ["NLCGMRESSettings", "NLCGMRESSolver", "NLCGMRESStats"]

#: Admissible ``NLCGMRESSettings.preconditioner`` values.
_PRECONDITIONERS = ("linear", "jacobi", "none")


@dataclass(frozen=True)
class NLCGMRESSettings(Settings, prefix="cgmres.", keys={"barrier": "nlgame.barrier"}):
    """Numerics of :class:`NLCGMRESSolver`: the ``cgmres.*`` keys and ``nlgame.barrier``.

    Attributes
    ----------
    k_max, zeta_dt, newton_iters, newton_k_max, residual_bound, fallback
        As :class:`~hsc_verify.solvers.cgmres.CGMRESSettings` (the same keys).
    barrier
        Log-barrier weight mu (``nlgame.barrier``).
    boundary_fraction
        tau of the fraction-to-the-boundary cut, in (0, 1).
    gmres_rtol
        GMRES stops before k_max below this fraction of its right-hand side.
    newton_tol
        The initial solve stops at |F_bar|_2 <= newton_tol max(1, |F_bar(0)|_2).
    preconditioner
        ``"linear"`` (P = the linear game's M + barrier curvature, LU),
        ``"jacobi"`` (its diagonal) or ``"none"`` (module docstring).
    """

    k_max: int = 10
    zeta_dt: float = 1.0
    barrier: float = 1e-4
    newton_iters: int = 30
    newton_k_max: int = 40
    residual_bound: float = 1e3
    fallback: bool = False
    boundary_fraction: float = 0.995
    gmres_rtol: float = 1e-13
    newton_tol: float = 1e-12
    preconditioner: str = "linear"

    def __post_init__(self) -> None:
        super().__post_init__()
        tau = self.boundary_fraction
        if isinstance(tau, bool) or not isinstance(tau, (int, float)) or not 0.0 < tau < 1.0:
            raise ConfigError("boundary_fraction", tau, "must lie in (0, 1)")
        if self.preconditioner not in _PRECONDITIONERS:
            raise ConfigError("preconditioner", self.preconditioner,
                              f"must be one of {', '.join(_PRECONDITIONERS)}")
        for name in ("gmres_rtol", "newton_tol"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (
                    math.isfinite(v) and v >= 0.0):
                raise ConfigError(name, v, "must be a finite number >= 0")


@dataclass(frozen=True)
class NLCGMRESStats(NLSolverStats):
    """One nonlinear C/GMRES update.

    Attributes
    ----------
    update
        Index since the last reset.
    newton
        True on an initial Newton-GMRES solve (``newton_iterations`` steps).
    gmres_iterations
        GMRES iterations (summed over Newton steps).
    gmres_residual
        GMRES's residual estimate of the scaled system (continuation only).
    residual_barrier
        |F_bar|_2 after the update.
    step_cut
        Components cut by the fraction-to-the-boundary rule.
    newton_iterations
        Newton steps of an initial solve.
    fallback_reason
        The guard failure after which Newton answered, or None.
    """

    update: int = 0
    newton: bool = False
    gmres_iterations: int = 0
    gmres_residual: float = math.nan
    residual_barrier: float = math.nan
    step_cut: int = 0
    newton_iterations: int = 0
    fallback_reason: str | None = None


class _Point:
    """The residual at one U: F = F_bar(U) and the plain F(U) as ``Fp``."""

    __slots__ = ("F", "Fp", "U")

    def __init__(self, U: np.ndarray, F: np.ndarray, Fp: np.ndarray) -> None:
        self.U, self.F, self.Fp = U, F, Fp


class _Residual:
    """F_bar of one update (the game's CasADi functions at the update's data) for the driver."""

    def __init__(self, wg: NonlinearWeightedGame, args: tuple,
                 settings: NLCGMRESSettings) -> None:
        self.wg, self.args, self.settings = wg, args, settings
        self.mu2 = 2.0 * settings.barrier
        self.n = 2 * wg.n_control
        self.theta_max = wg.theta_max

    def barrier(self, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(2 mu phi(U), 2 mu phi'(U)): the barrier's gradient and curvature (zeros unbounded)."""
        tm = self.theta_max
        if tm is None:
            z = np.zeros_like(U)
            return z, z
        den = tm * tm - U * U
        return self.mu2 * U / den, self.mu2 * (tm * tm + U * U) / (den * den)

    def point(self, U: np.ndarray) -> _Point:
        F = self.wg.game.F_eval(U, *self.args)
        return _Point(U, F + self.barrier(U)[0], F)

    def system(self, p: _Point) -> LinearSystem:
        """At p: the product v -> P^-1 J_bar v - shift v, the map r -> P^-1 r and the shift."""
        wg, U = self.wg, p.U
        jvp = wg.game.jvp_at(U, *self.args)
        curv = self.barrier(U)[1]
        kind = self.settings.preconditioner
        if kind == "none":
            def matvec_plain(v: np.ndarray, out: np.ndarray) -> None:
                out[:] = jvp(v) + curv * v

            return LinearSystem(matvec_plain)
        if kind == "jacobi":
            Dinv = 1.0 / (wg.Mdiag + curv)

            def apply(r: np.ndarray) -> np.ndarray:
                return Dinv * r
        else:
            # LAPACK's getrf/getrs themselves: what lu_factor/lu_solve call, without
            # their wrappers' checks (about 20 us a call; the same numbers)
            lu, piv, info = dgetrf(wg.M + np.diag(curv))
            if info > 0:  # as lu_factor: warn; the guards catch what the solves give
                warnings.warn(f"preconditioner singular (getrf: diagonal {info} is 0)",
                              scipy.linalg.LinAlgWarning, stacklevel=2)

            def apply(r: np.ndarray) -> np.ndarray:
                return dgetrs(lu, piv, r)[0]

        def matvec(v: np.ndarray, out: np.ndarray) -> None:
            Jv = jvp(v)
            out[:] = apply(Jv + curv * v) - v

        return LinearSystem(matvec, 1.0, apply)


class NLCGMRESSolver(ContinuationSolver, AbstractNonlinearNashSolver):
    """C/GMRES with exact CasADi Jacobian-vector products and a log barrier (module docstring).

    Parameters
    ----------
    settings
        The numerics (default :class:`NLCGMRESSettings`).
    """

    name = "cgmres"
    settings_type = NLCGMRESSettings
    fallback_type = NLNewtonSolver
    settings: NLCGMRESSettings

    def _solve(self, wg: NonlinearWeightedGame, d: NLUpdateData) -> NashResult:
        """One update.

        Raises
        ------
        SolverError
            On a guard failure (non-finite values, |F_bar| past
            ``residual_bound``) unless ``fallback`` is set.
        """
        res = _Residual(wg, wg.args(d), self.settings)
        step = self.continuation.update(self.name, res)
        p = step.point
        if p is None:
            return self._fall_back(wg, d, step)
        nat = float(np.max(np.abs(p.U - wg.project(p.U - p.Fp))))
        stats = NLCGMRESStats(natural_residual=nat, update=step.update,
                              residual_barrier=step.residual, **step.record)
        return NashResult(p.U.copy(), Status.SOLVED, stats.gmres_iterations,
                          residual_norm=step.residual, stats=stats)

    def _fall_back(self, wg: NonlinearWeightedGame, d: NLUpdateData, step: Step
                   ) -> NashResult:
        """Newton answers from the previous moves; the continuation resumes from its answer."""
        self._fallback.warm(step.U_prev)
        r = self._fallback.solve(wg, d)
        status = Status.FALLBACK if r.status is Status.SOLVED else r.status
        if status is Status.FALLBACK:  # moved inside the box: the barrier is infinite on it
            tm = wg.theta_max
            inner = tm * self.settings.boundary_fraction if tm is not None else None
            U = r.U if inner is None else np.clip(r.U, -inner, inner)
            self.continuation.resume(U, _Residual(wg, wg.args(d), self.settings).point(U).F)
        stats = NLCGMRESStats(natural_residual=r.residual_norm, update=step.update,
                              fallback_reason=str(step.failure))
        return NashResult(r.U, status, r.iterations, residual_norm=r.residual_norm,
                          stats=stats)
