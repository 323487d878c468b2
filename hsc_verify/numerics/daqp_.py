"""The one DAQP backend: box QPs, one-shot or with an updatable linear term.

Every use of DAQP in hsc_verify goes through this module (the trailing
underscore keeps the package name free, as for :mod:`.clarabel_`). DAQP
(Arnström, Bemporad & Axehill, 2022; PyPI ``daqp``) is a dual active-set
method: it solves the QP's dual as a least-distance problem over the
Cholesky factor of the Hessian, adding and dropping one constraint per
iteration, and ends on an exact working set — the same kind of answer as the
project's primal active-set method (:mod:`.boxqp`), reached independently.
``daqp`` is imported on first use only, so ``import hsc_verify`` does not load it.

Conventions
-----------
Box QP: min 1/2 x'Hx - b'x subject to |x_i| <= theta_max, H symmetric
positive definite. DAQP minimises 1/2 x'Hx + f'x, so f = -b. The box is
passed as DAQP's *simple bounds* (``bupper``/``blower`` of length n with a
constraint matrix of no rows: when the bounds are longer than the rows of A,
DAQP reads the first entries as bounds on x). ``theta_max = None`` is the
unconstrained problem: no constraints at all (m = 0), for which DAQP returns
the minimiser from its factor in one iteration. (Bounds of ±inf, or ±1e30,
DAQP's infinity, are accepted too and give the same answer; the empty
constraint set is the plainer statement of the problem.)

An inactive agent of the horizon game (q_i = 0) appears as identity rows of
H with zero entries of b; nothing special is needed, the solution there is 0.

Outcomes
--------
DAQP's exit flag is mapped once, in :func:`status_of`, to a status string of
:data:`EXIT_FLAGS`; only ``"optimal"`` counts as solved (:func:`solved`; there
are no soft constraints here, so ``"soft optimal"`` would mean a bound was
given up). DAQP itself does not check its data: with a NaN in f it returns
exit flag 1 and a NaN solution. Non-finite data are therefore refused before
DAQP is called (status ``"non-finite data"``), and a non-finite solution is
reported as ``"non-finite solution"`` whatever the flag.

Tolerance
---------
DAQP's ``primal_tol`` (default 1e-6) is the bound violation it leaves
without adding the bound to its working set; here it is :data:`PRIMAL_TOL`
= 1e-12 (relative to ``max(1, theta_max)``), so that the working set is the
exact one whenever the solution is more than rounding away from degenerate,
and the returned x is clipped to the box (components at a bound are then
exactly ±theta_max, as the project's active-set method returns them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = [
    "EXIT_FLAGS",
    "NONFINITE_DATA",
    "NONFINITE_SOLUTION",
    "PRIMAL_TOL",
    "SETUP_FAILED",
    "BoxQPDAQP",
    "DAQPBoxResult",
    "solve_box_qp",
    "solved",
    "status_of",
]

#: DAQP's exit flags (its documentation, "Parameters: Exit flags") by value.
EXIT_FLAGS: dict[int, str] = {
    2: "soft optimal",
    1: "optimal",
    -1: "infeasible",
    -2: "cycling detected",
    -3: "unbounded",
    -4: "iteration limit",
    -5: "nonconvex",
    -6: "initial working set overdetermined",
    -7: "time limit",
    -8: "unsupported problem",
}
#: Status of a call refused before DAQP: a NaN or inf in H or b.
NONFINITE_DATA = "non-finite data"
#: Status of a solution with a NaN or inf entry (whatever DAQP's flag).
NONFINITE_SOLUTION = "non-finite solution"
#: Status prefix of a workspace whose setup DAQP refused (e.g. H not positive definite).
SETUP_FAILED = "setup failed"
#: DAQP's primal feasibility tolerance used here, relative to max(1, theta_max).
PRIMAL_TOL = 1e-12


def status_of(exitflag: int) -> str:
    """The status string of DAQP's exit flag (``"unknown exit flag k"`` otherwise)."""
    return EXIT_FLAGS.get(int(exitflag), f"unknown exit flag {int(exitflag)}")


def solved(status: str) -> bool:
    """True when a status reports the QP's optimum (DAQP's exit flag 1, finite x)."""
    return status == EXIT_FLAGS[1]


@dataclass(frozen=True)
class DAQPBoxResult:
    """One DAQP solve of a box QP.

    Attributes
    ----------
    x
        The solution (n,), clipped to the box; NaN when DAQP was not called.
    exitflag
        DAQP's exit flag, or None when the data were refused before DAQP.
    status
        :func:`status_of` the flag, or one of :data:`NONFINITE_DATA`,
        :data:`NONFINITE_SOLUTION`, :data:`SETUP_FAILED` (see :func:`solved`).
    iterations
        DAQP's iteration count (1 when its starting working set is optimal).
    solve_time
        DAQP's own solve time, s (0 when DAQP was built without profiling).
    lam
        DAQP's multipliers of the bounds (n,), or empty when unconstrained.
    """

    x: np.ndarray
    exitflag: int | None
    status: str
    iterations: int
    solve_time: float
    lam: np.ndarray = field(default_factory=lambda: np.zeros(0))


def _daqp() -> Any:
    import daqp  # deferred: a dependency, loaded on first use only

    return daqp


def _bounds(n: int, theta_max: float | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(bupper, blower, sense) of the box as DAQP's simple bounds (empty if unbounded)."""
    m = 0 if theta_max is None else n
    tm = 0.0 if theta_max is None else float(theta_max)
    return np.full(m, tm), np.full(m, -tm), np.zeros(m, dtype=np.intc)


def _settings(theta_max: float | None, primal_tol: float) -> dict[str, float]:
    scale = 1.0 if theta_max is None else max(1.0, float(theta_max))
    return {"primal_tol": primal_tol * scale}


def _refused(n: int, status: str, exitflag: int | None = None) -> DAQPBoxResult:
    return DAQPBoxResult(np.full(n, np.nan), exitflag, status, 0, 0.0)


def _finite(v: np.ndarray) -> bool:
    """All entries finite (one reduction: a finite sum has no NaN or inf terms)."""
    return math.isfinite(float(v.sum())) or bool(np.all(np.isfinite(v)))


def _result(x: Any, exitflag: int, info: dict, theta_max: float | None) -> DAQPBoxResult:
    x = np.asarray(x, dtype=float)
    status = status_of(exitflag)
    if not _finite(x):
        status = NONFINITE_SOLUTION
    elif theta_max is not None:  # DAQP meets the bounds to primal_tol; make them exact
        np.minimum(x, theta_max, out=x)
        np.maximum(x, -theta_max, out=x)
    return DAQPBoxResult(x, int(exitflag), status, int(info.get("iterations", 0)),
                         float(info.get("solve_time", 0.0)),
                         np.asarray(info.get("lam", np.zeros(0)), dtype=float))


def _check_H(H: np.ndarray) -> np.ndarray:
    H = np.ascontiguousarray(H, dtype=float)
    if H.ndim != 2 or H.shape[0] != H.shape[1]:
        raise ValueError(f"H has shape {H.shape}: must be square")
    return H


def solve_box_qp(H: np.ndarray, b: np.ndarray, theta_max: float | None,
                 primal_tol: float = PRIMAL_TOL) -> DAQPBoxResult:
    """One fresh DAQP solve of min 1/2 x'Hx - b'x, |x| <= theta_max (None: unbounded).

    Parameters
    ----------
    H
        Symmetric positive definite Hessian (n x n).
    b
        Linear term (n,).
    theta_max
        Bound on |x_i|, or None.
    primal_tol
        DAQP's primal feasibility tolerance, relative to max(1, theta_max).

    Returns
    -------
    DAQPBoxResult
        Never raises for a solver outcome: failures are in ``status``.
    """
    H = _check_H(H)
    n = H.shape[0]
    b = np.asarray(b, dtype=float).reshape(-1)
    if b.size != n:
        raise ValueError(f"b has {b.size} entries: H is {n} x {n}")
    if not (_finite(H) and _finite(b)):
        return _refused(n, NONFINITE_DATA)
    bu, bl, sense = _bounds(n, theta_max)
    x, _fval, flag, info = _daqp().solve(H, -b, np.zeros((0, n)), bu, bl, sense,
                                         **_settings(theta_max, primal_tol))
    return _result(x, flag, info, theta_max)


class BoxQPDAQP:
    """A DAQP workspace (``daqp.Model``) for one Hessian and box, solved per right-hand side.

    The factorisation is done once, at construction; :meth:`solve` updates the
    linear term only, and DAQP starts from the working set its previous solve
    ended with (the warm start of a closed loop). A fresh object starts cold.

    Parameters
    ----------
    H
        Symmetric positive definite Hessian (n x n); a non-finite or
        non-convex H makes every :meth:`solve` report the failure.
    theta_max
        Bound on |x_i|, or None for the unbounded problem.
    primal_tol
        As in :func:`solve_box_qp`.
    """

    def __init__(self, H: np.ndarray, theta_max: float | None,
                 primal_tol: float = PRIMAL_TOL) -> None:
        H = _check_H(H)
        self.n = H.shape[0]
        self.theta_max = theta_max
        self.setup_status: str | None = None
        self.setup_flag: int | None = None
        self.model: Any = None
        if not _finite(H):
            self.setup_status = NONFINITE_DATA
            return
        bu, bl, sense = _bounds(self.n, theta_max)
        model = _daqp().Model()
        flag, _t = model.setup(H, np.zeros(self.n), np.zeros((0, self.n)), bu, bl, sense)
        self.setup_flag = int(flag)
        if flag < 0:
            self.setup_status = f"{SETUP_FAILED}: {status_of(flag)}"
            return
        # after setup: DAQP's setup owns the settings it solves with
        model.settings = _settings(theta_max, primal_tol)
        self.model = model

    def solve(self, b: np.ndarray) -> DAQPBoxResult:
        """argmin 1/2 x'Hx - b'x over the box, warm-started from the last working set."""
        b = np.asarray(b, dtype=float).reshape(-1)
        if b.size != self.n:  # DAQP's update ignores a wrongly sized array silently
            raise ValueError(f"b has {b.size} entries: H is {self.n} x {self.n}")
        if self.model is None:
            return _refused(self.n, self.setup_status or SETUP_FAILED, self.setup_flag)
        if not _finite(b):
            return _refused(self.n, NONFINITE_DATA)
        self.model.update(f=-b)
        x, _fval, flag, info = self.model.solve()
        return _result(x, flag, info, self.theta_max)

