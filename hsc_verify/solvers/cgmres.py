"""C/GMRES (Ohtsuka 2004) on the joint stationarity residual of the horizon game.

The residual
------------
The unknown is the stacked move sequence U = [U_H; U_A] (rad). Its joint
stationarity residual is (game.md)

    F(U; d) = [grad_{U_H} J_H / q_H ; grad_{U_A} J_A / q_A] / 2 = M U - b(d),

:meth:`~hsc_verify.game.WeightedGame.residual`, one matrix-vector product with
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
and is what the cross-check measures against the exact solver. With
theta_max = None (the unbounded game) there is no barrier and F_bar = F.

The continuation (discrete time, the ZOH prediction model of the game)
---------------------------------------------------------------------
Update k receives new data d_k. With the previous solution U_{k-1} and the
previous update's residual F_{k-1} = F_bar(U_{k-1}; d_{k-1}), C/GMRES solves

    J(U_{k-1}; d_k) dU = (1 - zeta dt) F_{k-1} - F_bar(U_{k-1}; d_k)

for dU and sets U_k = U_{k-1} + dU (then the step cut below). To first order
this gives F_bar(U_k; d_k) = (1 - zeta dt) F_{k-1}: the residual decays at the
rate (1 - zeta dt) per update, hence 0 < zeta dt < 2. zeta dt = 1 makes each
update one (inexact) Newton step on the new data.

The linear system is solved by matrix-free GMRES (Arnoldi with classical
Gram-Schmidt and one re-orthogonalisation, Givens rotations, x0 = 0,
``k_max`` iterations, no restart; it stops earlier only when the Krylov space
is exhausted or the residual estimate is below ``gmres_rtol`` relative).
Jacobian-vector products are the forward difference of F_bar with step
h = ``fd_step`` along the unit Arnoldi vector v:

    J v  ~  (F_bar(U + h v) - F_bar(U)) / h
          =  M v + 2 mu (phi(U + h v) - phi(U)) / h,     phi(x) = x / (theta^2 - x^2),

the second line being the same quotient evaluated without the cancellation of
the linear part (exactly equal in exact arithmetic; ``jvp="fd"`` evaluates the
first line literally and is kept for the cross-check). Near a bound the step
is reduced to h = min(fd_step, distance to the nearest bound / 2) so that
U + h v stays inside the box (|v_i| <= 1).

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
iterations get changes. ``scaling=False`` is plain Ohtsuka.

Step cut (fraction to the boundary, componentwise)
--------------------------------------------------
With tau = ``boundary_fraction`` (0.995), each component may close at most
the fraction tau of its distance to the bound it moves towards:

    -theta + (1 - tau)(theta + U_prev,i) <= U_i <= theta - (1 - tau)(theta - U_prev,i),

and additionally |U_i| <= theta (1 - 1e-12). So U stays strictly inside and
the barrier finite. The initial Newton-GMRES solve (first update, or after
:meth:`CGMRESSolver.reset` or a fallback) starts at U = 0 and uses the same
cut followed by backtracking (halving) until |F_bar| decreases.

Guards
------
A non-finite value in U or F_bar, or |F_bar|_2 > ``residual_bound`` after an
update, raises :class:`~hsc_verify.solvers.status.SolverError` naming the
cause (:attr:`Status.NONFINITE` / :attr:`Status.RESIDUAL_GROWTH`) and the
update index (counted from the last reset), unless ``fallback`` is true: then
the exact active-set solution is returned with :attr:`Status.FALLBACK` and
``info['fallback_reason']``, and the next update re-initialises by Newton-GMRES.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, fields

import numpy as np

from ..config import SCHEMA, Config, ConfigError
from ..game import UpdateData, WeightedGame
from .exact import ExactSolver
from .status import NashResult, SolverError, Status

__all__ = ["CGMRESSettings", "CGMRESSolver", "GMRESWorkspace", "gmres"]

#: Largest admissible |U_i| / theta_max (keeps the barrier finite).
_INNER = 1.0 - 1e-12


@dataclass(frozen=True)
class CGMRESSettings:
    """Numerics of :class:`CGMRESSolver`; the first eight fields are the ``cgmres.*`` keys.

    Attributes
    ----------
    k_max
        GMRES iterations per update (the paper's inner limit 10).
    zeta_dt
        Continuation rate zeta * dt, 0 < zeta_dt < 2 (1 = one Newton step per update).
    barrier
        Log-barrier weight mu for the bounds (rad^2-scaled residual units).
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
        for f in fields(self):
            key = f"cgmres.{f.name}"
            if key in SCHEMA:
                object.__setattr__(self, f.name, SCHEMA[key][0](key, getattr(self, f.name)))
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

    @classmethod
    def from_config(cls, cfg: Config) -> CGMRESSettings:
        sec = cfg.section("cgmres")
        return cls(**{f.name: sec[f.name] for f in fields(cls) if f.name in sec})


# ------------------------------------------------------------------ GMRES
class GMRESWorkspace:
    """Preallocated Arnoldi basis and buffers for systems of size n, up to k iterations."""

    def __init__(self, n: int, k: int) -> None:
        self.n, self.k = n, k
        self.V = np.zeros((k + 1, n))
        self.w = np.empty(n)
        self.x = np.empty(n)


def gmres(matvec, r0: np.ndarray, k_max: int, ws: GMRESWorkspace, rtol: float = 0.0
          ) -> tuple[np.ndarray, float, int]:
    """Matrix-free GMRES from x0 = 0 for A x = r0, at most ``k_max`` iterations, no restart.

    Parameters
    ----------
    matvec
        ``matvec(v, out)`` writes A v into ``out`` (v has unit norm).
    r0
        Right-hand side (the initial residual).
    k_max
        Iteration limit (<= the workspace's k).
    ws
        Preallocated workspace.
    rtol
        Stop when the residual estimate is <= rtol * |r0|.

    Returns
    -------
    x (a view of the workspace buffer; copy it to keep it), the residual
    estimate |r0 - A x|_2 from the Givens recurrence, the iterations used.
    """
    V, w = ws.V, ws.w
    beta = math.sqrt(float(r0 @ r0))
    x = ws.x
    if beta == 0.0 or not math.isfinite(beta):
        x[:] = 0.0 if beta == 0.0 else np.nan
        return x, beta, 0
    np.multiply(r0, 1.0 / beta, out=V[0])
    cs: list[float] = []
    sn: list[float] = []
    R: list[list[float]] = []  # columns of the triangular factor
    g = [beta]
    tol = rtol * beta
    m = 0
    for j in range(k_max):
        matvec(V[j], w)
        Vj = V[: j + 1]
        h = Vj @ w
        w -= h @ Vj
        h2 = Vj @ w  # re-orthogonalisation (CGS2)
        w -= h2 @ Vj
        h += h2
        hn = math.sqrt(float(w @ w))
        col = h.tolist()
        for i in range(j):
            a, b = col[i], col[i + 1]
            col[i] = cs[i] * a + sn[i] * b
            col[i + 1] = -sn[i] * a + cs[i] * b
        a = col[j]
        r = math.hypot(a, hn)
        if r == 0.0 or not math.isfinite(r):
            if not math.isfinite(r):
                x[:] = np.nan
                return x, float("nan"), j + 1
            break  # A v = 0: nothing more to gain
        c, s = a / r, hn / r
        cs.append(c)
        sn.append(s)
        col[j] = r
        R.append(col)
        gj = g[j]
        g[j] = c * gj
        g.append(-s * gj)
        m = j + 1
        if abs(g[j + 1]) <= tol or hn <= 1e-14 * r:
            break
        if j + 1 < k_max:
            np.multiply(w, 1.0 / hn, out=V[j + 1])
    # back substitution R y = g
    y = [0.0] * m
    for i in range(m - 1, -1, -1):
        acc = g[i]
        for l in range(i + 1, m):
            acc -= R[l][i] * y[l]
        y[i] = acc / R[i][i]
    if m:
        np.matmul(np.asarray(y), V[:m], out=x)
    else:
        x[:] = 0.0
    return x, abs(g[m]) if m < len(g) else abs(g[-1]), m


# ----------------------------------------------------------------- solver
class _GameData:
    """Per-weighted-game constants of the solver."""

    def __init__(self, wg: WeightedGame) -> None:
        self.wg = wg
        self.M = np.ascontiguousarray(wg.M)
        self.Mdiag = self.M.diagonal().copy()
        self.Dinv_plain = 1.0 / self.Mdiag


class CGMRESSolver:
    """Ohtsuka's C/GMRES with a log barrier for the bounds (see the module docstring)."""

    name = "cgmres"

    def __init__(self, settings: CGMRESSettings | None = None) -> None:
        self.settings = settings or CGMRESSettings()
        self._exact = ExactSolver()
        self._gd: _GameData | None = None
        self._ws: GMRESWorkspace | None = None
        self._ws_newton: GMRESWorkspace | None = None
        self.reset()

    # -------------------------------------------------------------- state
    def reset(self) -> None:
        """Forget the previous solution: the next update starts by Newton-GMRES from U = 0."""
        self.update_index = 0
        self._U: np.ndarray | None = None
        self._F: np.ndarray | None = None
        self._exact.reset()

    def _game(self, wg: WeightedGame) -> _GameData:
        gd = self._gd
        if gd is None or gd.wg is not wg:
            gd = self._gd = _GameData(wg)
            n = gd.M.shape[0]
            s = self.settings
            if self._ws is None or self._ws.n != n:
                self._ws = GMRESWorkspace(n, s.k_max)
                self._ws_newton = GMRESWorkspace(n, s.newton_k_max)
                self._buf = [np.empty(n) for _ in range(6)]
        return gd

    # ----------------------------------------------------- residual pieces
    def residual(self, wg: WeightedGame, U: np.ndarray, d: UpdateData) -> np.ndarray:
        """F_bar(U; d), the barrier-augmented residual (= F without bounds)."""
        F = wg.M @ U - wg.rhs(d)
        tm = wg.game.theta_max
        if tm is not None:
            F += 2.0 * self.settings.barrier * U / (tm * tm - U * U)
        return F

    def _resid(self, M: np.ndarray, U: np.ndarray, b: np.ndarray, th2: float | None,
           out: np.ndarray) -> np.ndarray:
        np.matmul(M, U, out=out)
        out -= b
        if th2 is not None:
            out += (2.0 * self.settings.barrier) * U / (th2 - U * U)
        return out

    def _make_jvp(self, gd: _GameData, U: np.ndarray, FU: np.ndarray, b: np.ndarray,
                  th2: float | None, Dinv: np.ndarray | None, tm: float | None):
        """The (scaled) forward-difference Jacobian-vector product at U, and the step h."""
        s = self.settings
        M = gd.M
        h = s.fd_step
        if tm is not None:
            dist = tm - float(np.max(np.abs(U)))
            h = min(h, 0.5 * dist)
        bw, bs, bp = self._buf[0], self._buf[1], self._buf[2]
        if th2 is None:
            if s.jvp == "split":
                def jvp(v: np.ndarray, out: np.ndarray) -> None:
                    np.matmul(M, v, out=out)
                    if Dinv is not None:
                        out *= Dinv
            else:
                FUb = FU + b
                inv_h = 1.0 / h

                def jvp(v: np.ndarray, out: np.ndarray) -> None:
                    np.multiply(v, h, out=bw)
                    np.add(bw, U, out=bw)
                    np.matmul(M, bw, out=out)
                    out -= FUb
                    out *= inv_h
                    if Dinv is not None:
                        out *= Dinv
            return jvp, h
        c = 2.0 * s.barrier / h
        if s.jvp == "split":
            np.multiply(U, U, out=bp)
            np.subtract(th2, bp, out=bp)
            np.divide(U, bp, out=bp)  # phi(U)
            phiU = bp

            def jvp(v: np.ndarray, out: np.ndarray) -> None:
                np.matmul(M, v, out=out)
                np.multiply(v, h, out=bw)
                np.add(bw, U, out=bw)
                np.multiply(bw, bw, out=bs)
                np.subtract(th2, bs, out=bs)
                np.divide(bw, bs, out=bs)
                np.subtract(bs, phiU, out=bs)
                np.multiply(bs, c, out=bs)
                out += bs
                if Dinv is not None:
                    out *= Dinv
        else:
            F0 = FU.copy()
            inv_h = 1.0 / h

            def jvp(v: np.ndarray, out: np.ndarray) -> None:
                np.multiply(v, h, out=bw)
                np.add(bw, U, out=bw)
                self._resid(M, bw, b, th2, out)
                out -= F0
                out *= inv_h
                if Dinv is not None:
                    out *= Dinv
        return jvp, h

    def _scaling(self, gd: _GameData, U: np.ndarray, th2: float | None) -> np.ndarray | None:
        if not self.settings.scaling:
            return None
        if th2 is None:
            return gd.Dinv_plain
        U2 = U * U
        den = th2 - U2
        return 1.0 / (gd.Mdiag + (2.0 * self.settings.barrier) * (th2 + U2) / (den * den))

    def _cut(self, U_prev: np.ndarray, U_new: np.ndarray, tm: float | None) -> int:
        """Fraction-to-the-boundary cut of U_new in place; returns the number of cut components."""
        if tm is None:
            return 0
        f = 1.0 - self.settings.boundary_fraction
        hi = np.minimum(tm - f * (tm - U_prev), tm * _INNER)
        lo = np.maximum(-tm + f * (tm + U_prev), -tm * _INNER)
        n = int(np.count_nonzero(U_new > hi) + np.count_nonzero(U_new < lo))
        if n:
            np.clip(U_new, lo, hi, out=U_new)
        return n

    # ------------------------------------------------------------- solve
    def solve(self, wg: WeightedGame, d: UpdateData) -> NashResult:
        """One update for the update data d (b = wg.rhs(d))."""
        t0 = time.perf_counter()
        return self._solve(wg, wg.rhs(d), t0)

    def solve_rhs(self, wg: WeightedGame, b: np.ndarray) -> NashResult:
        """One update for the potential QP's right-hand side b (the data enter only there)."""
        return self._solve(wg, np.asarray(b, dtype=float), time.perf_counter())

    def _solve(self, wg: WeightedGame, b: np.ndarray, t0: float) -> NashResult:
        k = self.update_index
        self.update_index = k + 1
        try:
            if self._U is None:
                U, F, info = self._newton(wg, b)
            else:
                U, F, info = self._continue(wg, b)
            rn = self._check(U, F, k)
        except SolverError as err:
            if not self.settings.fallback:
                raise
            return self._fall_back(wg, b, t0, k, err)
        self._U, self._F = U, F
        info["update"] = k
        return NashResult(U.copy(), Status.SOLVED, info["iterations"], time.perf_counter() - t0,
                          rn, info)

    def _check(self, U: np.ndarray, F: np.ndarray, k: int) -> float:
        rn = math.sqrt(float(F @ F))
        if not math.isfinite(rn) or not np.all(np.isfinite(U)):
            what = "the moves U" if not np.all(np.isfinite(U)) else "the residual F"
            raise SolverError(self.name, k, Status.NONFINITE, f"in {what}")
        if rn > self.settings.residual_bound:
            raise SolverError(self.name, k, Status.RESIDUAL_GROWTH,
                              f"|F| = {rn:.3g} > residual_bound = "
                              f"{self.settings.residual_bound:g}")
        return rn

    def _fall_back(self, wg: WeightedGame, b: np.ndarray, t0: float, k: int,
                   err: SolverError) -> NashResult:
        r = self._exact.solve_rhs(wg, b)
        self._U = self._F = None  # re-initialise by Newton-GMRES at the next update
        info = dict(r.info)
        info.update(fallback_reason=str(err), update=k)
        status = Status.FALLBACK if r.status is Status.SOLVED else r.status
        res = np.nan
        if np.all(np.isfinite(r.U)):
            res = float(np.linalg.norm(wg.M @ r.U - b))
        return NashResult(r.U, status, r.iterations, time.perf_counter() - t0, res, info)

    def _info(self, U: np.ndarray, F: np.ndarray, M: np.ndarray, b: np.ndarray,
              th2: float | None) -> tuple[float, float]:
        rb = math.sqrt(float(F @ F))
        if th2 is None:
            return rb, rb
        Fp = M @ U - b
        return rb, math.sqrt(float(Fp @ Fp))

    def _continue(self, wg: WeightedGame, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, dict]:
        s = self.settings
        gd = self._game(wg)
        tm = wg.game.theta_max
        th2 = None if tm is None else tm * tm
        U_prev, F_prev = self._U, self._F
        assert U_prev is not None and F_prev is not None
        F0 = self._resid(gd.M, U_prev, b, th2, np.empty_like(b))
        rhs = (1.0 - s.zeta_dt) * F_prev - F0
        Dinv = self._scaling(gd, U_prev, th2)
        jvp, h = self._make_jvp(gd, U_prev, F0, b, th2, Dinv, tm)
        r0 = rhs if Dinv is None else rhs * Dinv
        dU, gres, it = gmres(jvp, r0, s.k_max, self._ws, s.gmres_rtol)
        U = U_prev + dU
        ncut = self._cut(U_prev, U, tm)
        F = self._resid(gd.M, U, b, th2, np.empty_like(b))
        rb, rp = self._info(U, F, gd.M, b, th2)
        info = {"iterations": it, "gmres_iterations": it, "gmres_residual": gres,
                "residual_barrier": rb, "residual_plain": rp, "step_cut": ncut,
                "fd_step": h, "newton": False}
        return U, F, info

    def _newton(self, wg: WeightedGame, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, dict]:
        s = self.settings
        gd = self._game(wg)
        tm = wg.game.theta_max
        th2 = None if tm is None else tm * tm
        n = b.shape[0]
        U = np.zeros(n)
        F = self._resid(gd.M, U, b, th2, np.empty(n))
        fn = math.sqrt(float(F @ F))
        tol = s.newton_tol * max(1.0, math.sqrt(float(b @ b)))
        it_total = 0
        it = 0
        for it in range(1, s.newton_iters + 1):  # noqa: B007
            if not math.isfinite(fn) or fn <= tol:
                it -= 1
                break
            Dinv = self._scaling(gd, U, th2)
            jvp, _ = self._make_jvp(gd, U, F, b, th2, Dinv, tm)
            r0 = -F if Dinv is None else -F * Dinv
            dU, _, gi = gmres(jvp, r0, s.newton_k_max, self._ws_newton, s.gmres_rtol)
            it_total += gi
            dU = dU.copy()
            alpha = 1.0
            for _ in range(40):
                Ut = U + alpha * dU
                self._cut(U, Ut, tm)
                Ft = self._resid(gd.M, Ut, b, th2, np.empty(n))
                ft = math.sqrt(float(Ft @ Ft))
                if ft <= (1.0 - 1e-4 * alpha) * fn or not math.isfinite(ft):
                    break
                alpha *= 0.5
            U, F, fn = Ut, Ft, ft
        rb, rp = self._info(U, F, gd.M, b, th2)
        info = {"iterations": it_total, "gmres_iterations": it_total, "newton": True,
                "newton_iterations": it, "residual_barrier": rb, "residual_plain": rp}
        return U, F, info
