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
        self._cache: dict[bytes, np.ndarray] = {}
        self._row = np.dtype((np.void, self.n))  # a working set as one comparable value
        self._zero_row = np.zeros((), self._row)
        self.n_fallback = 0
        self.n_rows = 0

    def _affine(self, W: np.ndarray) -> np.ndarray:
        """(n + 1, n) [T'; c] with x = [b, 1] @ [T'; c] the minimiser on working set W.

        The rows of T' of the working-set components are zero and c holds their
        bounds there, so those components come out as +-theta_max exactly.
        """
        key = W.tobytes()
        hit = self._cache.get(key)
        if hit is not None:
            return hit
        n, M = self.n, self.M
        Ta = np.zeros((n + 1, n))
        iF = np.flatnonzero(W == 0)
        iW = np.flatnonzero(W != 0)
        if iW.size:
            xW = W[iW] * self.theta_max
            Ta[n, iW] = xW
            if iF.size:
                Kinv = np.linalg.inv(M[np.ix_(iF, iF)])
                Ta[np.ix_(iF, iF)] = Kinv.T
                Ta[n, iF] = -Kinv @ (M[np.ix_(iF, iW)] @ xW)
        else:
            Ta[:n] = self._Minv.T
        if len(self._cache) < self.cache_size:
            self._cache[key] = Ta
        return Ta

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
        The guesses are checked for every row at once against the least
        tolerance (1e-11); only the rows that fail it are checked against
        their own (1e-11 max(1, |b|_inf), as :meth:`BoxQP.try_working_set`).
        Rows whose guess fails are corrected in batches for up to
        ``max_rounds`` rounds of a primal-dual active-set step (every violated
        bound joins the working set, every bound with a multiplier of the
        wrong sign leaves it); rows still unsolved then go to the exact
        active-set method of :class:`~hsc_verify.numerics.boxqp.BoxQP`.
        """
        B = np.asarray(B, dtype=float)
        K, n = B.shape
        Ba = np.empty((K, n + 1))
        Ba[:, :n] = B
        Ba[:, n] = 1.0
        return self.solve_augmented(Ba, None if W is None else np.array(W, dtype=np.int8))

    def solve_augmented(self, Ba: np.ndarray, W: np.ndarray | None = None
                        ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`solve` for right-hand sides given as rows [b, 1] of Ba (K, n + 1).

        The form in which :class:`~hsc_verify.estimate.window.WindowModel`
        builds them (no copy); W (K, n) int8, if given, is overwritten with
        the optimal working sets and returned.
        """
        K, n = Ba.shape[0], self.n
        self.n_rows += K
        if self.theta_max is None:
            return Ba[:, :n] @ self._Minv.T, np.zeros((K, n), np.int8)
        Wout = self.guess(Ba[:, :n]) if W is None else W
        tm = self.theta_max
        X = self._affine_solve(Ba, Wout)  # round 1, every row: its guess
        todo, Wn, over = self._check(X, Wout, Ba)
        Wout[todo] = Wn
        if over:  # free components beyond the bound (by at most the tolerance if solved)
            np.clip(X, -tm, tm, out=X)
        for _ in range(self.max_rounds - 1):
            if todo.size == 0:
                break
            Bt, Wt = Ba[todo], Wout[todo]
            Xt = self._affine_solve(Bt, Wt)
            bad, Wn, _ = self._check(Xt, Wt, Bt)
            X[todo] = np.clip(Xt, -tm, tm)
            todo = todo[bad]
            Wout[todo] = Wn
        for k in todo:
            res = self.qp.solve(Ba[k, :n], working=Wout[k])
            if res.status is not QPStatus.SOLVED:
                raise RuntimeError(f"box QP of row {k}: {res.status.value}")
            X[k], Wout[k] = res.x, res.working
            self.n_fallback += 1
        return X, Wout

    def _check(self, X: np.ndarray, W: np.ndarray, Ba: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, bool]:
        """The KKT check of each row's working set (BoxQP's tolerances).

        Returns the indices of the rows whose set is not optimal, their next
        sets (one primal-dual active-set step: violated bounds join the working
        set, bounds whose multiplier has the wrong sign leave it), and whether
        any component exceeds the bound at all.
        """
        tm = self.theta_max
        n = self.n
        G = X @ self._MT
        G -= Ba[:, :n]
        G *= W  # the multipliers' signs; zero off the working set
        beyond = np.abs(X) > tm  # only free components can (see _affine)
        flag = G > 1e-11
        flag |= beyond
        if not flag.any():
            return np.zeros(0, np.intp), np.zeros((0, n), np.int8), False
        rows = np.flatnonzero(flag.view(self._row)[:, 0] != self._zero_row)
        # the rows' own tolerances (at least those above: only these rows can fail them)
        tol = 1e-11 * np.maximum(1.0, np.abs(Ba[rows, :n]).max(axis=1))
        Xr = X[rows]
        over = np.abs(Xr) > tm * (1 + 1e-12)
        wrong = G[rows] > tol[:, None]
        really = over.any(axis=1) | wrong.any(axis=1)
        Wr = W[rows]
        Wn = np.where(over, np.sign(Xr), np.where(wrong, np.int8(0), Wr)).astype(np.int8)
        return rows[really], Wn[really], bool(beyond.any())

    def _affine_solve(self, Ba: np.ndarray, W: np.ndarray) -> np.ndarray:
        """Each row's minimiser on its working set: rows are taken in runs of equal
        working sets, in their order (the hypotheses come sorted by w_HR, whose
        neighbours mostly share their working set), one product per run."""
        K = Ba.shape[0]
        if K == 1:
            return Ba @ self._affine(W[0])
        v = W.view(self._row)[:, 0]
        cuts = np.flatnonzero(v[1:] != v[:-1]) + 1
        X = np.empty((K, self.n))
        a = 0
        for b in (*cuts.tolist(), K):
            np.matmul(Ba[a:b], self._affine(W[a]), out=X[a:b])
            a = b
        return X
