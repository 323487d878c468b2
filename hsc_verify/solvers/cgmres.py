"""C/GMRES (Ohtsuka 2004) on the joint stationarity residual of the horizon game.

The residual
------------
The unknown is the stacked move sequence U = [U_H; U_A] (rad). Its joint
stationarity residual is (game.md)

    F(U; d) = [grad_{U_H} J_H / q_H ; grad_{U_A} J_A / q_A] / 2 = M U - b(d),

:meth:`~hsc_verify.game.potential.WeightedGame.residual`, one matrix-vector product with
``b = wg.rhs(d)`` computed once per update.

Bounds: a documented log barrier (not Ohtsuka's dummy inputs)
--------------------------------------------------------------
game.md allows "dummy inputs (or a documented barrier)". This module uses the
barrier: with mu = ``barrier`` and theta = theta_max, the residual that C/GMRES
drives to zero is

    F_bar(U; d) = F(U; d) + mu * grad sum_i -log(theta^2 - U_i^2)
                = M U - b(d) + 2 mu U / (theta^2 - U^2)          (elementwise)

i.e. the stationarity system of the potential plus mu times a log barrier of
each box. Its zero lies strictly inside the box: a component whose exact
equilibrium sits on a bound with multiplier lambda_i = |(M U - b)_i| ends
about mu / lambda_i inside it, and an interior component moves by
O(mu |U_i| / (theta^2 M_ii)). This displacement is the price of the barrier
and is what the cross-check measures against the exact solver; as in any
barrier method it costs each agent a Nash gap of about 2 q_i mu per component
held at a bound (the duality gap m mu). With theta_max = None (the unbounded
game) there is no barrier and F_bar = F.

Measured on the twelve reference cases (linear plant, defaults): the largest
|delta y_at_obstacle| against the exact solver is 0.015 m with mu = 1e-3 and
0.0015 m with mu = 1e-4, mean costs within 0.65 % and 0.06 %; the error is
the barrier's, not GMRES's (k_max = 5 or 20 changes it by < 1e-4 m).

The continuation
----------------
One inexact Newton step per update from the previous update's moves, by the
driver both C/GMRES share (:mod:`hsc_verify.solvers.continuation`: the
continuation equation, the initial Newton-GMRES solve, the step cut, the
guards). GMRES's buffers are preallocated; one iteration is about twenty
NumPy calls on 40-vectors.

Jacobian-vector products are the forward difference of F_bar with step
h = ``fd_step`` along the unit Arnoldi vector v:

    J v  ~  (F_bar(U + h v) - F_bar(U)) / h
          =  M v + 2 mu (phi(U + h v) - phi(U)) / h,     phi(x) = x / (theta^2 - x^2),

the second line being the same quotient evaluated without the cancellation of
the linear part (exactly equal in exact arithmetic; ``jvp="fd"`` evaluates the
first line literally and is kept for the cross-check). Near a bound the step
is reduced to h = min(fd_step, distance to the nearest bound / 2) so that
U + h v stays inside the box (|v_i| <= 1). The forward difference errs by
about 1.5 h / delta relative on the curvature of a component at distance
delta from its bound, so with bounds the residual's decay rate deviates from
1 - zeta dt by up to zeta dt * 1.5 h / delta (5e-4 at the default h = 1e-6 in
the tests); on the unbounded (linear) residual the rate is exact.

Diagonal scaling (left Jacobi preconditioning)
----------------------------------------------
The barrier's Hessian 2 mu (theta^2 + U^2) / (theta^2 - U^2)^2 reaches about
lambda_i^2 / mu on a component held near a bound, which makes J badly scaled
(entries of M are 5..130, the barrier diagonal up to 1e6 and more); ten GMRES
iterations cannot resolve a dozen such isolated eigenvalues. With
``scaling=True`` (default) GMRES solves D^{-1} J dU = D^{-1} rhs with D the
diagonal of J (M_ii plus the analytic barrier curvature at U_{k-1}). This is
a left diagonal scaling of the linear system's residual only: dU, the
continuation and the reported |F| are unchanged; only how far k_max GMRES
iterations get changes. ``scaling=False`` is plain Ohtsuka: on the reference
cases it stops with RESIDUAL_GROWTH in 5 of 12 runs (|F| > 1e3 after 2 to
61 updates), which is why scaling is on. The scaled matrix has a unit
diagonal; Arnoldi runs on it shifted by -1 (same Krylov space, see
:func:`~hsc_verify.numerics.gmres.gmres`).

Reported every update
---------------------
``residual_norm`` = |F_bar|_2 after the update; ``stats``
(:class:`CGMRESStats`) holds ``residual_barrier`` (the same), ``residual_plain`` = |M U - b|_2 (at a
bounded equilibrium this is the norm of the bound multipliers, not zero),
``gmres_iterations``, ``gmres_residual`` (GMRES's estimate for the scaled
system), ``step_cut`` (components cut), ``fd_step`` (the h used), ``newton``
(True on an initial solve, with ``newton_iterations``) and ``update``.

Guards
------
As the driver's; with ``fallback`` the exact active-set solution answers with
:attr:`Status.FALLBACK` and ``stats.fallback_reason``, and the next update
re-initialises by Newton-GMRES.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..config import ConfigError
from ..game.potential import UpdateData, WeightedGame
from ..settings import Settings
from .base import AbstractQPSolver
from .continuation import ContinuationSolver, LinearSystem
from .exact import ExactSolver
from .status import NashResult, SolverStats, Status

__all__ = ["CGMRESSettings", "CGMRESSolver", "CGMRESStats"]


@dataclass(frozen=True)
class CGMRESStats(SolverStats):
    """One C/GMRES update (module docstring, "Reported every update").

    Attributes
    ----------
    update
        The update's index since the last reset.
    newton
        True on an initial Newton-GMRES solve.
    gmres_iterations
        GMRES iterations of the update (summed over Newton steps).
    residual_barrier
        |F_bar|_2 after the update (= ``residual_norm``).
    residual_plain
        |M U - b|_2 after the update.
    gmres_residual
        GMRES's residual estimate for the scaled system (continuation only).
    step_cut
        Components cut by the fraction-to-the-boundary rule (continuation only).
    fd_step
        The forward-difference step h used (continuation only).
    newton_iterations
        Newton steps of an initial solve.
    fallback_reason
        The guard failure that made the exact solver answer, or None.
    exact
        The exact solver's statistics after a fallback, or None.
    """

    update: int
    newton: bool
    gmres_iterations: int = 0
    residual_barrier: float = math.nan
    residual_plain: float = math.nan
    gmres_residual: float = math.nan
    step_cut: int = 0
    fd_step: float = math.nan
    newton_iterations: int = 0
    fallback_reason: str | None = None
    exact: SolverStats | None = None


@dataclass(frozen=True)
class CGMRESSettings(Settings, prefix="cgmres."):
    """Numerics of :class:`CGMRESSolver`; the first eight fields are the ``cgmres.*`` keys.

    Attributes
    ----------
    k_max
        GMRES iterations per update (the paper's inner limit 10).
    zeta_dt
        Continuation rate zeta * dt, 0 < zeta_dt < 2 (1 = one Newton step per update).
    barrier
        Log-barrier weight mu for the bounds, in the units of the potential
        (the zero of F_bar sits about mu / lambda_i inside an active bound).
    fd_step
        Forward-difference step h of the Jacobian-vector product.
    newton_iters
        Newton-GMRES iterations of the initial solve.
    newton_k_max
        GMRES iterations per initial Newton step.
    residual_bound
        Largest admissible |F_bar|_2 after an update.
    fallback
        On a guard failure return the exact solution instead of raising.
    scaling
        Left Jacobi (diagonal) scaling of the GMRES system (not a config key).
    boundary_fraction
        tau of the fraction-to-the-boundary cut, 0 < tau < 1 (not a config key).
    jvp
        ``"split"`` (M v + differenced barrier) or ``"fd"`` (literal difference of F_bar).
    gmres_rtol
        GMRES stops before k_max when its residual estimate is below this
        fraction of the right-hand side (not a config key).
    newton_tol
        The initial solve stops when |F_bar|_2 <= newton_tol * max(1, |b|_2).
    """

    k_max: int = 10
    zeta_dt: float = 1.0
    barrier: float = 1e-3
    fd_step: float = 1e-6
    newton_iters: int = 30
    newton_k_max: int = 40
    residual_bound: float = 1e3
    fallback: bool = False
    scaling: bool = True
    boundary_fraction: float = 0.995
    jvp: str = "split"
    gmres_rtol: float = 1e-13
    newton_tol: float = 1e-12

    def __post_init__(self) -> None:
        super().__post_init__()
        if not isinstance(self.scaling, bool):
            raise ConfigError("cgmres.scaling", self.scaling, "must be true or false")
        tau = self.boundary_fraction
        if isinstance(tau, bool) or not isinstance(tau, (int, float)) or not 0.0 < tau < 1.0:
            raise ConfigError("cgmres.boundary_fraction", tau, "must lie in (0, 1)")
        if self.jvp not in ("split", "fd"):
            raise ConfigError("cgmres.jvp", self.jvp, "must be 'split' or 'fd'")
        for name in ("gmres_rtol", "newton_tol"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (
                    math.isfinite(v) and v >= 0.0):
                raise ConfigError(f"cgmres.{name}", v, "must be a finite number >= 0")


# ----------------------------------------------------------------- solver
class _GameData:
    """Per-weighted-game constants of the solver, and the product's buffers."""

    def __init__(self, wg: WeightedGame) -> None:
        self.wg = wg
        self.M = M = np.ascontiguousarray(wg.M)
        n = M.shape[0]
        self.Mdiag = M.diagonal().copy()
        self.Dinv_plain = 1.0 / self.Mdiag
        self.DM_shifted = self.Dinv_plain[:, None] * M - np.eye(n)
        tm = wg.game.theta_max
        self.tm = None if tm is None else float(tm)
        self.th2 = None if tm is None else float(tm) ** 2
        self.bw, self.bs, self.DM = np.empty(n), np.empty(n), np.empty((n, n))
        # writable view of the diagonal of DM
        self.DMdiag = np.lib.stride_tricks.as_strided(
            self.DM, shape=(n,), strides=((n + 1) * self.DM.itemsize,))


class _Point:
    """The residual pieces at one U: plain F = M U - b, F_bar, phi = U / (theta^2 - U^2)."""

    __slots__ = ("F", "Fp", "U", "U2", "den", "phi")

    def __init__(self, gd: _GameData, U: np.ndarray, b: np.ndarray, mu2: float) -> None:
        self.U = U
        Fp = gd.M @ U
        Fp -= b
        self.Fp = Fp
        if gd.th2 is None:
            self.F = Fp
            self.U2 = self.den = self.phi = None
        else:
            self.U2 = U2 = U * U
            self.den = den = gd.th2 - U2
            self.phi = phi = U / den
            self.F = Fp + mu2 * phi


class _Residual:
    """F_bar of one update (right-hand side b) for the continuation driver."""

    def __init__(self, gd: _GameData, b: np.ndarray, settings: CGMRESSettings) -> None:
        self.gd, self.b, self.settings = gd, b, settings
        self.mu2 = 2.0 * settings.barrier
        self.n = b.shape[0]
        self.theta_max = gd.tm

    def point(self, U: np.ndarray) -> _Point:
        return _Point(self.gd, U, self.b, self.mu2)

    def system(self, P: _Point) -> LinearSystem:
        """The shifted, scaled Jacobian-vector product at P, D^-1 r, shift and step h.

        The product is D^-1 J v - shift v with shift = 1 when scaled (the
        scaled Jacobian has a unit diagonal) and 0 otherwise; see
        :func:`~hsc_verify.numerics.gmres.gmres`.
        """
        s, gd = self.settings, self.gd
        U, mu2, M = P.U, self.mu2, gd.M
        h = s.fd_step
        bw, bs = gd.bw, gd.bs
        shift = 1.0 if s.scaling else 0.0
        if gd.th2 is None:
            Dinv = gd.Dinv_plain if s.scaling else None
            if s.jvp == "split":
                A = gd.DM_shifted if s.scaling else M

                def jvp(v: np.ndarray, out: np.ndarray) -> None:
                    np.matmul(A, v, out=out)

                return self._linear_system(jvp, Dinv, h, shift)
        else:
            th2 = gd.th2
            h = min(h, 0.5 * (gd.tm - math.sqrt(float(P.U2.max()))))
            if s.scaling:
                curv = th2 + P.U2
                curv /= P.den
                curv /= P.den
                curv *= mu2
                curv += gd.Mdiag
                Dinv = np.reciprocal(curv, out=curv)
            else:
                Dinv = None
            if s.jvp == "split":
                if Dinv is None:
                    A, cD = M, mu2 / h
                else:
                    A = np.multiply(Dinv[:, None], M, out=gd.DM)
                    gd.DMdiag -= shift
                    cD = Dinv * (mu2 / h)
                phiU = P.phi

                def jvp(v: np.ndarray, out: np.ndarray) -> None:
                    # D^-1 [M v + 2 mu (phi(U + h v) - phi(U)) / h] - shift v
                    np.matmul(A, v, out=out)
                    np.multiply(v, h, out=bw)
                    np.add(bw, U, out=bw)
                    np.multiply(bw, bw, out=bs)
                    np.subtract(th2, bs, out=bs)
                    np.divide(bw, bs, out=bs)
                    np.subtract(bs, phiU, out=bs)
                    np.multiply(bs, cD, out=bs)
                    np.add(out, bs, out=out)

                return self._linear_system(jvp, Dinv, h, shift)
        # literal forward difference (F_bar(U + h v) - F_bar(U)) / h
        F0, inv_h, b = P.F, 1.0 / h, self.b

        def jvp_fd(v: np.ndarray, out: np.ndarray) -> None:
            np.multiply(v, h, out=bw)
            np.add(bw, U, out=bw)
            out[:] = _Point(gd, bw, b, mu2).F
            np.subtract(out, F0, out=out)
            np.multiply(out, inv_h, out=out)
            if Dinv is not None:
                np.multiply(out, Dinv, out=out)
                np.subtract(out, v, out=out)

        return self._linear_system(jvp_fd, Dinv, h, shift)

    @staticmethod
    def _linear_system(jvp: Callable[[np.ndarray, np.ndarray], None], Dinv: np.ndarray | None,
                       h: float, shift: float) -> LinearSystem:
        if Dinv is None:
            return LinearSystem(jvp, shift, fd_step=h)

        def scale(r: np.ndarray) -> np.ndarray:
            return r * Dinv

        return LinearSystem(jvp, shift, scale, h)


class CGMRESSolver(ContinuationSolver, AbstractQPSolver):
    """Ohtsuka's C/GMRES with a log barrier for the bounds (see the module docstring).

    ``solve(wg, d)`` / ``solve_rhs(wg, b)`` perform one update; the first
    update after construction, :meth:`reset` or a fallback is the initial
    Newton-GMRES solve from U = 0. ``update_index`` counts the updates since
    the last reset (the index named in a :class:`SolverError`).

    Parameters
    ----------
    settings
        The numerics (default: :class:`CGMRESSettings`' defaults).
    """

    name = "cgmres"
    settings_type = CGMRESSettings
    fallback_type = ExactSolver
    settings: CGMRESSettings
    #: The constants of the last weighted game solved.
    _gd: _GameData | None = None

    def _game(self, wg: WeightedGame) -> _GameData:
        gd = self._gd
        if gd is None or gd.wg is not wg:
            gd = self._gd = _GameData(wg)
        return gd

    def residual(self, wg: WeightedGame, U: np.ndarray, d: UpdateData) -> np.ndarray:
        """F_bar(U; d), the barrier-augmented residual (F itself without bounds)."""
        return _Residual(_GameData(wg), wg.rhs(d), self.settings).point(np.asarray(U, float)).F

    def solve_rhs(self, wg: WeightedGame, b: np.ndarray) -> NashResult:
        """One update for the potential QP's right-hand side b (the data enter only there).

        Raises
        ------
        SolverError
            On a guard failure (non-finite values, |F_bar| past
            ``residual_bound``) unless ``fallback`` is set.
        """
        t0 = time.perf_counter()
        b = np.asarray(b, dtype=float)
        step = self.continuation.update(self.name, _Residual(self._game(wg), b, self.settings))
        P = step.point
        if P is None:  # the exact solution answers; the next update re-initialises
            r = self._fallback.solve_rhs(wg, b)
            stats = CGMRESStats(update=step.update, newton=False,
                                fallback_reason=str(step.failure), exact=r.stats)
            status = Status.FALLBACK if r.status is Status.SOLVED else r.status
            res = float(np.linalg.norm(wg.M @ r.U - b)) if np.isfinite(r.U).all() else np.nan
            return NashResult(r.U, status, r.iterations, time.perf_counter() - t0, res, stats)
        rn = step.residual
        plain = rn if P.F is P.Fp else math.sqrt(float(P.Fp @ P.Fp))
        stats = CGMRESStats(update=step.update, residual_barrier=rn, residual_plain=plain,
                            **step.record)
        return NashResult(P.U.copy(), Status.SOLVED, stats.gmres_iterations,
                          time.perf_counter() - t0, rn, stats)
