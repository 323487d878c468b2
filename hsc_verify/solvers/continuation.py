"""Pieces shared by the two C/GMRES solvers (linear game and nonlinear game).

Both take one inexact Newton step per update from the previous update's
moves, keep the iterate strictly inside the box |U| < theta_max (the log
barrier is infinite on the bound) and guard the residual after the step.
"""

from __future__ import annotations

import math

import numpy as np

from .status import SolverError, Status

__all__ = ["INNER", "fraction_to_boundary", "guard_residual"]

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
