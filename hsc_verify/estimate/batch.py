"""Verified batched solves of one box QP for many right-hand sides.

The intent filter solves, at each replayed update, one potential QP per
hypothesis; they share the Hessian M and differ only in b. For a guessed
working set W (-1 lower, 0 free, +1 upper per component) the solution is an
affine map of b, so consecutive rows that share a guess cost one matrix
product (the intent filter's rows are hypotheses sorted by w_HR, whose
neighbours mostly share their working sets). Each
row is then verified by the KKT conditions of the box QP (primal feasibility
of the free components, signs of the bound multipliers), with the tolerances
of :meth:`hsc_verify.numerics.boxqp.BoxQP.try_working_set`; a row whose guess
fails is solved exactly by :meth:`BoxQP.solve` from that guess. The result is
therefore the exact minimiser for every row, whatever the guesses.
"""

from __future__ import annotations

import numpy as np

from ..numerics.boxqp import BoxQP, QPStatus

__all__ = ["BatchBoxQP"]


class BatchBoxQP:
    """Many right-hand sides of ``min 1/2 x'Mx - b'x, |x_i| <= theta_max`` at once.

    Parameters
    ----------
    qp
        The box QP (its Hessian, bound and exact active-set fallback).
    cache_size
        Working sets whose affine maps are kept.
    max_rounds
        Batched primal-dual active-set rounds before the exact fallback.

    Attributes
    ----------
    n_fallback
        Rows solved by the active-set fallback so far (the guess failed).
    n_rows
        Rows solved so far.
    """

    def __init__(self, qp: BoxQP, cache_size: int = 4096, max_rounds: int = 8) -> None:
        self.qp = qp
        self.M = qp.M
        self.n = qp.n
        self.theta_max = qp.theta_max
        self.cache_size = int(cache_size)
        self.max_rounds = int(max_rounds)
        self._Minv = np.linalg.inv(self.M)
        self._MT = np.ascontiguousarray(self.M.T)
        self._cache: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}
        self.n_fallback = 0
        self.n_rows = 0

    def _affine(self, W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(T' (n, n), c (n,)) with x = b @ T' + c the minimiser on working set W."""
        key = W.tobytes()
        hit = self._cache.get(key)
        if hit is not None:
            return hit
        n, M = self.n, self.M
        T = np.zeros((n, n))
        c = np.zeros(n)
        iF = np.flatnonzero(W == 0)
        iW = np.flatnonzero(W != 0)
        if iW.size:
            xW = W[iW] * self.theta_max
            c[iW] = xW
            if iF.size:
                Kinv = np.linalg.inv(M[np.ix_(iF, iF)])
                T[np.ix_(iF, iF)] = Kinv
                c[iF] = -Kinv @ (M[np.ix_(iF, iW)] @ xW)
        else:
            T[:] = self._Minv
        hit = (np.ascontiguousarray(T.T), c)
        if len(self._cache) < self.cache_size:
            self._cache[key] = hit
        return hit

    def guess(self, B: np.ndarray) -> np.ndarray:
        """A working-set guess per row: the bounds the unbounded minimiser violates."""
        B = np.asarray(B, dtype=float)
        if self.theta_max is None:
            return np.zeros(B.shape, np.int8)
        X = B @ self._Minv.T
        return (np.sign(X) * (np.abs(X) > self.theta_max)).astype(np.int8)

    def solve(self, B: np.ndarray, W: np.ndarray | None = None
              ) -> tuple[np.ndarray, np.ndarray]:
        """Exact solutions of all rows of B (K, n).

        Parameters
        ----------
        B
            Right-hand sides (K, n).
        W
            Working-set guesses (K, n) in {-1, 0, +1}; default :meth:`guess`.

        Returns
        -------
        X, W
            Solutions (K, n) and their optimal working sets (K, n), int8 (the
            next update's natural guess).

        Raises
        ------
        RuntimeError
            When the active-set fallback of a row does not solve it.

        Notes
        -----
        Rows whose guess fails are corrected in batches for up to
        ``max_rounds`` rounds of a primal-dual active-set step (every violated
        bound joins the working set, every bound with a multiplier of the
        wrong sign leaves it); rows still unsolved then go to the exact
        active-set method of :class:`~hsc_verify.numerics.boxqp.BoxQP`.
        """
        B = np.asarray(B, dtype=float)
        K, n = B.shape
        self.n_rows += K
        if self.theta_max is None:
            return B @ self._Minv.T, np.zeros((K, n), np.int8)
        tm = self.theta_max
        tm_over = tm * (1 + 1e-12)
        Wout = self.guess(B) if W is None else np.array(W, dtype=np.int8, copy=True)
        tol = 1e-11 * np.maximum(1.0, np.abs(B).max(axis=1))
        X = np.empty((K, n))
        todo: np.ndarray | None = None  # the first round takes every row, without copies
        for _ in range(self.max_rounds):
            if todo is None:
                Bt, Wt, tolt = B, Wout, tol[:, None]
            elif todo.size == 0:
                break
            else:
                Bt, Wt, tolt = B[todo], Wout[todo], tol[todo, None]
            Xt = self._affine_solve(Bt, Wt)
            Gt = Xt @ self._MT
            Gt -= Bt
            over = np.abs(Xt) > tm_over
            over &= Wt == 0
            wrong = (Wt * Gt) > tolt
            bad = over.any(axis=1)
            bad |= wrong.any(axis=1)
            Wn = np.where(over, np.sign(Xt), np.where(wrong, np.int8(0), Wt)).astype(np.int8)
            if todo is None:
                np.clip(Xt, -tm, tm, out=X)
                Wout = Wn
                todo = np.flatnonzero(bad)
            else:
                X[todo] = np.clip(Xt, -tm, tm)
                Wout[todo] = Wn
                todo = todo[bad]
        assert todo is not None
        for k in todo:
            res = self.qp.solve(B[k], working=Wout[k])
            if res.status is not QPStatus.SOLVED:
                raise RuntimeError(f"box QP of row {k}: {res.status.value}")
            X[k], Wout[k] = res.x, res.working
            self.n_fallback += 1
        return X, Wout

    def _affine_solve(self, B: np.ndarray, W: np.ndarray) -> np.ndarray:
        """Each row's minimiser on its working set: rows are taken in runs of equal
        working sets, in their order (the hypotheses come sorted by w_HR, whose
        neighbours mostly share their working set), one product per run."""
        K = B.shape[0]
        if K == 1:
            T, c = self._affine(W[0])
            return B @ T + c
        cuts = np.flatnonzero((W[1:] != W[:-1]).any(axis=1)) + 1
        X = np.empty_like(B)
        a = 0
        for b in (*cuts.tolist(), K):
            T, c = self._affine(W[a])
            X[a:b] = B[a:b] @ T + c
            a = b
        return X
