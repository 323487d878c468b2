"""Exact box-constrained QP by a primal active-set method with cached factors.

min 1/2 x'Mx - b'x  subject to  |x_i| <= theta_max, M symmetric positive
definite. The reduced inverse of each working set is cached on the solver, so
a closed-loop run that revisits the same few active sets pays for one
factorisation per set. Warm starts from the previous update's working set
usually finish in one reduced solve.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np

__all__ = ["BoxQP", "BoxQPResult", "QPStatus"]


class QPStatus(Enum):
    """Outcome of a box-QP solve; the value is the message."""

    SOLVED = "solved"
    MAX_ITER = "active-set iteration limit reached"
    NONFINITE = "a non-finite value appeared in the data or the iterate"


@dataclass(frozen=True)
class BoxQPResult:
    """x, the working set W (-1 lower, 0 free, +1 upper), iterations, status."""

    x: np.ndarray
    working: np.ndarray
    iterations: int
    status: QPStatus


class BoxQP:
    """Solver object for one Hessian and bound; call :meth:`solve` per right-hand side.

    Parameters
    ----------
    M
        Symmetric positive definite Hessian (n x n).
    theta_max
        Bound on |x_i| (rad), or ``None`` for the unbounded problem.
    max_iter
        Active-set iteration limit (each adds or drops one bound).
    """

    def __init__(self, M: np.ndarray, theta_max: float | None, max_iter: int = 500) -> None:
        M = np.asarray(M, dtype=float)
        if M.ndim != 2 or M.shape[0] != M.shape[1]:
            raise ValueError(f"M has shape {M.shape}: must be square")
        if not np.all(np.isfinite(M)):
            raise ValueError("M contains non-finite entries")
        self.M = M
        self.n = M.shape[0]
        self.theta_max = theta_max
        self.max_iter = max_iter
        self._Minv = np.linalg.inv(M)
        self._cache: dict[bytes, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}
        self._affine_cache: dict[bytes, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    # ----------------------------------------------------------------- helpers
    def _reduced(self, W: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        free = W == 0
        key = free.tobytes()
        hit = self._cache.get(key)
        if hit is None:
            iF = np.flatnonzero(free)
            iW = np.flatnonzero(~free)
            K = self.M[np.ix_(iF, iF)]
            hit = (iF, iW, np.linalg.inv(K) if iF.size else np.zeros((0, 0)),
                   self.M[np.ix_(iF, iW)])
            if len(self._cache) < 4096:
                self._cache[key] = hit
        return hit

    def _affine(self, W: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Working-set solution as an affine map of b: [x; g] = TS b + ce.

        x is the equality-constrained minimiser, g = Mx - b its gradient.
        """
        key = W.tobytes()
        hit = self._affine_cache.get(key)
        if hit is None:
            n = self.n
            T = np.zeros((n, n))
            c = np.zeros(n)
            if W.any():
                iF, iW, Kinv, MFW = self._reduced(W)
                xW = W[iW] * self.theta_max
                T[np.ix_(iF, iF)] = Kinv
                c[iF] = -Kinv @ (MFW @ xW)
                c[iW] = xW
            else:
                T[:] = self._Minv
            TS = np.vstack([T, self.M @ T - np.eye(n)])
            hit = (TS, np.concatenate([c, self.M @ c]), W.astype(float))
            if len(self._affine_cache) < 4096:
                self._affine_cache[key] = hit
        return hit

    def try_working_set(self, b: np.ndarray, W: np.ndarray) -> np.ndarray | None:
        """The solution if working set W is optimal for b, else None (one product)."""
        TS, ce, Wf = self._affine(W)
        z = TS @ b + ce
        n = self.n
        x = z[:n]
        tm = self.theta_max
        # written so that NaN fails every test
        if not np.abs(x).max() <= tm * (1 + 1e-12):
            return None
        if not (Wf * z[n:]).max() <= 1e-11 * max(1.0, np.abs(b).max()):
            return None
        return x

    def solve_many(self, B: np.ndarray, working: np.ndarray) -> np.ndarray:
        """Solve for each row of B (K x n), guessing each row's working set.

        Rows whose guessed working set is optimal are solved in one batched
        product per distinct set; the rest by the full active-set method.
        """
        B = np.asarray(B, dtype=float)
        X = np.empty_like(B)
        if self.theta_max is None:
            return B @ self._Minv.T
        working = np.asarray(working, dtype=np.int8)
        keys: dict[bytes, list[int]] = {}
        for k in range(B.shape[0]):
            keys.setdefault(working[k].tobytes(), []).append(k)
        n = self.n
        for rows in keys.values():
            W = working[rows[0]]
            TS, ce, Wf = self._affine(W)
            Z = B[rows] @ TS.T + ce
            Xr, Gr = Z[:, :n], Z[:, n:]
            scale = np.maximum(1.0, np.abs(B[rows]).max(axis=1))
            ok = ((np.abs(Xr).max(axis=1) <= self.theta_max * (1 + 1e-12))
                  & ((Wf * Gr).max(axis=1) <= 1e-11 * scale))
            idx = np.asarray(rows)
            # the rows whose guess holds: clipped in one call (as each alone, element by
            # element); the others by the active-set method
            X[idx[ok]] = np.clip(Xr[ok], -self.theta_max, self.theta_max)
            for r in np.flatnonzero(~ok):
                X[rows[r]] = self.solve(B[rows[r]], working=W).x
        return X

    def _eq_solve(self, W: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Minimiser with the working-set bounds as equalities."""
        if not W.any():
            return self._Minv @ b
        iF, iW, Kinv, MFW = self._reduced(W)
        x = np.empty(self.n)
        xW = W[iW] * self.theta_max
        x[iW] = xW
        x[iF] = Kinv @ (b[iF] - MFW @ xW)
        return x

    def natural_residual(self, x: np.ndarray, b: np.ndarray) -> float:
        """|x - proj(x - (Mx - b))|_inf, zero exactly at the solution."""
        g = self.M @ x - b
        z = x - g
        if self.theta_max is not None:
            z = np.clip(z, -self.theta_max, self.theta_max)
        return float(np.max(np.abs(x - z)))

    # ------------------------------------------------------------------- solve
    def solve(self, b: np.ndarray, warm: np.ndarray | None = None,
              working: np.ndarray | None = None) -> BoxQPResult:
        """Solve for right-hand side ``b``.

        Parameters
        ----------
        b
            Linear term (n,).
        warm
            A starting point (clipped to the box); its components at a bound
            start in the working set unless ``working`` is given.
        working
            A starting working set (-1, 0, +1 per component).
        """
        b = np.asarray(b, dtype=float)
        if not np.all(np.isfinite(b)):
            return BoxQPResult(np.full(self.n, np.nan), np.zeros(self.n, np.int8), 0,
                               QPStatus.NONFINITE)
        tm = self.theta_max
        if tm is None:
            return BoxQPResult(self._Minv @ b, np.zeros(self.n, np.int8), 1, QPStatus.SOLVED)
        if working is not None:
            W = np.asarray(working, dtype=np.int8).copy()
        elif warm is not None:
            W = (np.sign(warm) * (np.abs(warm) >= tm)).astype(np.int8)
        else:
            W = np.zeros(self.n, np.int8)
        # fast path: the guessed working set is optimal
        xf = self.try_working_set(b, W)
        if xf is not None:  # finite here (try_working_set fails on NaN): clip's two ufuncs
            return BoxQPResult(np.minimum(np.maximum(xf, -tm), tm), W, 1, QPStatus.SOLVED)
        ftol = 1e-12 * tm
        gtol = 1e-11 * max(1.0, float(np.max(np.abs(b))))
        # primal active set from a feasible point consistent with W
        if warm is not None:
            x = np.clip(np.asarray(warm, dtype=float), -tm, tm)
        else:
            x = np.zeros(self.n)
        x[W != 0] = W[W != 0] * tm
        for it in range(1, self.max_iter + 1):
            xe = self._eq_solve(W, b)
            p = xe - x
            over = (np.abs(xe) > tm + ftol) & (W == 0)
            if not over.any():
                x = np.clip(xe, -tm, tm)
                g = self.M @ x - b
                viol = W * g
                k = int(np.argmax(viol))
                if viol[k] <= gtol:
                    return BoxQPResult(x, W, it + 1, QPStatus.SOLVED)
                W[k] = 0
                continue
            # largest feasible step towards xe
            idx = np.flatnonzero(over)
            lim = (np.sign(p[idx]) * tm - x[idx]) / p[idx]
            j = int(np.argmin(lim))
            alpha = max(0.0, min(1.0, float(lim[j])))
            x = x + alpha * p
            k = idx[j]
            W[k] = np.int8(np.sign(p[k]))
            x[k] = W[k] * tm
            if not np.all(np.isfinite(x)):
                return BoxQPResult(x, W, it, QPStatus.NONFINITE)
        return BoxQPResult(x, W, self.max_iter, QPStatus.MAX_ITER)
