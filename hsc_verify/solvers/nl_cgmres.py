"""C/GMRES on the joint residual of the nonlinear game (nonlinear_game.md, solver 3).

The same method as the linear C/GMRES (:mod:`hsc_verify.solvers.cgmres`,
Ohtsuka 2004), on the nonlinear residual of :mod:`hsc_verify.game.nl_game`:

- residual F(U; d) = 1/2 [grad_{U_H} J_H / q_H ; grad_{U_A} J_A / q_A] on the
  ETD2RK prediction, evaluated by CasADi (reverse-mode AD);
- bounds by the same documented log barrier, mu = ``nlgame.barrier``::

      F_bar(U; d) = F(U; d) + 2 mu U / (theta^2 - U^2)      (elementwise);

- continuation, discrete time, warm-started from the previous update: with
  the previous solution U_{k-1} and residual F_{k-1}, solve

      J_bar(U_{k-1}; d_k) dU = (1 - zeta dt) F_{k-1} - F_bar(U_{k-1}; d_k)

  by matrix-free GMRES (:func:`hsc_verify.numerics.gmres.gmres`, at most
  ``cgmres.k_max`` = 10 iterations, no restart) and set U_k = U_{k-1} + dU,
  cut componentwise to the fraction 0.995 of the distance to the bound
  (``cgmres.zeta_dt`` = 1: one inexact Newton step per update);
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
  iterations get, not dU's equation;
- the initial solve (first update, after :meth:`NLCGMRESSolver.reset` or a
  fallback) is Newton-GMRES from U = 0 (``cgmres.newton_iters`` steps of at most
  ``cgmres.newton_k_max`` GMRES iterations, backtracking until |F_bar| decreases).

Cost per update: 2 evaluations of F and at most k_max products (about 0.2 ms
and 0.4 ms each with CasADi's SX virtual machine at N_p = 100, on a quiet
machine), one 40 x 40 LU.

Reported: ``residual_norm`` = |F_bar|_2; :class:`NLCGMRESStats` adds the plain
natural residual |U - proj(U - F)|_inf (at a barrier solution about mu over
the bound multiplier), GMRES's iterations and residual estimate, the cut
components. Guards: a non-finite value or |F_bar|_2 > ``cgmres.residual_bound``
raises :class:`~hsc_verify.solvers.status.SolverError` (naming the update),
unless ``cgmres.fallback``: then the semismooth Newton solver, warm-started at
C/GMRES's previous solution, answers with :attr:`Status.FALLBACK`, and the
continuation resumes from Newton's answer moved inside the box by
``1 - boundary_fraction`` of theta_max (the barrier is infinite on the bound).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from ..config import Config, ConfigError
from ..game.nl_game import NLUpdateData, NonlinearWeightedGame
from ..numerics.gmres import GMRESWorkspace, gmres
from ..settings import Settings
from .continuation import fraction_to_boundary, guard_residual
from .nl_base import AbstractNonlinearNashSolver, NLSolverStats
from .nl_newton import NLNewtonSolver
from .status import NashResult, SolverError, Status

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


class NLCGMRESSolver(AbstractNonlinearNashSolver):
    """C/GMRES with exact CasADi Jacobian-vector products and a log barrier (module docstring).

    Parameters
    ----------
    settings
        The numerics (default :class:`NLCGMRESSettings`).
    """

    name = "cgmres"
    exact = False
    warm_start = True

    def __init__(self, settings: NLCGMRESSettings | None = None) -> None:
        self.settings = settings or NLCGMRESSettings()
        self._mu2 = 2.0 * self.settings.barrier
        self._newton = NLNewtonSolver()
        self._ws: GMRESWorkspace | None = None
        self._ws_newton: GMRESWorkspace | None = None
        self.update_index = 0
        self._U: np.ndarray | None = None
        self._F: np.ndarray | None = None

    @classmethod
    def from_config(cls, cfg: Config) -> NLCGMRESSolver:
        """The solver with the ``cgmres.*`` keys and ``nlgame.barrier`` of ``cfg``."""
        return cls(NLCGMRESSettings.from_config(cfg))

    def reset(self) -> None:
        """Forget the previous solution: the next update starts by Newton-GMRES from U = 0."""
        self.update_index = 0
        self._U = self._F = None
        self._newton.reset()

    # ------------------------------------------------------------ pieces
    def _barrier(self, wg: NonlinearWeightedGame, U: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
        """(2 mu phi(U), 2 mu phi'(U)): the barrier's gradient and curvature (zeros unbounded)."""
        tm = wg.theta_max
        if tm is None:
            z = np.zeros_like(U)
            return z, z
        den = tm * tm - U * U
        return self._mu2 * U / den, self._mu2 * (tm * tm + U * U) / (den * den)

    def _F_bar(self, wg: NonlinearWeightedGame, U: np.ndarray, args: tuple
               ) -> tuple[np.ndarray, np.ndarray]:
        """(F_bar(U), F(U))."""
        F = np.asarray(wg.game.F_fn(U, *args)).ravel()
        return F + self._barrier(wg, U)[0], F

    def _system(self, wg: NonlinearWeightedGame, U: np.ndarray, args: tuple
                ) -> tuple[Callable[[np.ndarray, np.ndarray], None],
                           Callable[[np.ndarray], np.ndarray], float]:
        """At U: the product v -> P^-1 J_bar v - shift v, the map r -> P^-1 r and the shift."""
        jvp_fn = wg.game.jvp_fn
        curv = self._barrier(wg, U)[1]
        kind = self.settings.preconditioner
        if kind == "none":
            def matvec_plain(v: np.ndarray, out: np.ndarray) -> None:
                out[:] = np.asarray(jvp_fn(U, *args, v)).ravel() + curv * v

            return matvec_plain, lambda r: r, 0.0
        if kind == "jacobi":
            Dinv = 1.0 / (wg.Mdiag + curv)

            def apply(r: np.ndarray) -> np.ndarray:
                return Dinv * r
        else:
            lu = scipy.linalg.lu_factor(wg.M + np.diag(curv), check_finite=False)

            def apply(r: np.ndarray) -> np.ndarray:
                return scipy.linalg.lu_solve(lu, r, check_finite=False)

        def matvec(v: np.ndarray, out: np.ndarray) -> None:
            Jv = np.asarray(jvp_fn(U, *args, v)).ravel()
            out[:] = apply(Jv + curv * v) - v

        return matvec, apply, 1.0

    def _cut(self, wg: NonlinearWeightedGame, U_prev: np.ndarray, U_raw: np.ndarray
             ) -> tuple[np.ndarray, int]:
        """Fraction-to-the-boundary cut of U_raw from U_prev; returns U and the cut count."""
        return fraction_to_boundary(U_prev, U_raw, wg.theta_max, self.settings.boundary_fraction)

    def _workspace(self, n: int) -> tuple[GMRESWorkspace, GMRESWorkspace]:
        s = self.settings
        if self._ws is None or self._ws.n != n:
            self._ws = GMRESWorkspace(n, s.k_max)
            self._ws_newton = GMRESWorkspace(n, s.newton_k_max)
        assert self._ws_newton is not None
        return self._ws, self._ws_newton

    # ------------------------------------------------------------- solve
    def _solve(self, wg: NonlinearWeightedGame, d: NLUpdateData) -> NashResult:
        """One update.

        Raises
        ------
        SolverError
            On a guard failure (non-finite values, |F_bar| past
            ``residual_bound``) unless ``fallback`` is set.
        """
        t0 = time.perf_counter()
        k = self.update_index
        self.update_index = k + 1
        args = wg.args(d)
        try:
            if self._U is None:
                U, Fb, F, rec = self._initial(wg, args)
            else:
                U, Fb, F, rec = self._continue(wg, args)
            rn = self._check(U, Fb, k)
        except SolverError as err:
            if not self.settings.fallback:
                raise
            return self._fall_back(wg, d, t0, k, err)
        self._U, self._F = U, Fb
        nat = float(np.max(np.abs(U - wg.project(U - F))))
        stats = NLCGMRESStats(natural_residual=nat, update=k, residual_barrier=rn, **rec)
        return NashResult(U.copy(), Status.SOLVED, stats.gmres_iterations,
                          time.perf_counter() - t0, rn, stats)

    def _check(self, U: np.ndarray, Fb: np.ndarray, k: int) -> float:
        return guard_residual(self.name, k, U, Fb, self.settings.residual_bound)

    def _fall_back(self, wg: NonlinearWeightedGame, d: NLUpdateData, t0: float, k: int,
                   err: SolverError) -> NashResult:
        self._newton.warm(self._U)
        r = self._newton.solve(wg, d)
        status = Status.FALLBACK if r.status is Status.SOLVED else r.status
        self._U = self._F = None  # without an answer the next update re-initialises
        if status is Status.FALLBACK:  # resume the continuation from Newton's answer
            tm = wg.theta_max
            inner = tm * self.settings.boundary_fraction if tm is not None else None
            U = r.U if inner is None else np.clip(r.U, -inner, inner)
            self._U, self._F = U, self._F_bar(wg, U, wg.args(d))[0]
        stats = NLCGMRESStats(natural_residual=r.residual_norm, update=k,
                              fallback_reason=str(err))
        return NashResult(r.U, status, r.iterations, time.perf_counter() - t0,
                          r.residual_norm, stats)

    def _continue(self, wg: NonlinearWeightedGame, args: tuple
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
        s = self.settings
        U_prev, F_prev = self._U, self._F
        assert U_prev is not None and F_prev is not None
        Fb0, _ = self._F_bar(wg, U_prev, args)
        rhs = -Fb0 if s.zeta_dt == 1.0 else (1.0 - s.zeta_dt) * F_prev - Fb0
        matvec, precond, shift = self._system(wg, U_prev, args)
        rhs = precond(rhs)
        ws, _ = self._workspace(U_prev.size)
        dU, gres, it = gmres(matvec, rhs, s.k_max, ws, s.gmres_rtol, shift)
        U, ncut = self._cut(wg, U_prev, U_prev + dU)
        Fb, F = self._F_bar(wg, U, args)
        return U, Fb, F, {"gmres_iterations": it, "gmres_residual": gres, "step_cut": ncut}

    def _initial(self, wg: NonlinearWeightedGame, args: tuple
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
        s = self.settings
        U = np.zeros(2 * wg.n_control)
        Fb, F = self._F_bar(wg, U, args)
        fn = math.sqrt(float(Fb @ Fb))
        tol = s.newton_tol * max(1.0, fn)
        _, ws = self._workspace(U.size)
        it_total = n_newton = 0
        while n_newton < s.newton_iters and math.isfinite(fn) and fn > tol:
            n_newton += 1
            matvec, precond, shift = self._system(wg, U, args)
            r0 = precond(-Fb)
            dU, _, gi = gmres(matvec, r0, s.newton_k_max, ws, s.gmres_rtol, shift)
            it_total += gi
            dU = dU.copy()
            alpha = 1.0
            for _ in range(40):  # fraction-to-the-boundary cut, then halving
                Ut, _ = self._cut(wg, U, U + alpha * dU)
                Fbt, Ft = self._F_bar(wg, Ut, args)
                ft = math.sqrt(float(Fbt @ Fbt))
                if not math.isfinite(ft) or ft <= (1.0 - 1e-4 * alpha) * fn:
                    break
                alpha *= 0.5
            U, Fb, F, fn = Ut, Fbt, Ft, ft
        return U, Fb, F, {"gmres_iterations": it_total, "newton": True,
                          "newton_iterations": n_newton}
