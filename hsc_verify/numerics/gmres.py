"""Matrix-free GMRES: the Krylov kernel of C/GMRES (layout §4.3).

Knows only a matrix-vector product ``matvec(v, out)`` and a right-hand side,
in the manner of autogenu's ``detail/matrixfree_gmres.hpp``, kept apart from
the continuation (:mod:`hsc_verify.solvers.cgmres`). Arnoldi with classical
Gram-Schmidt and a selective second pass, Givens rotations, x0 = 0, at most
``k_max`` iterations, no restart; all buffers live in a preallocated
:class:`GMRESWorkspace`.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

__all__ = ["GMRESWorkspace", "gmres"]


class GMRESWorkspace:
    """Preallocated Arnoldi basis and buffers for systems of size n, up to k iterations.

    Parameters
    ----------
    n
        Size of the linear system.
    k
        Largest number of iterations :func:`gmres` may run with this workspace.
    """

    def __init__(self, n: int, k: int) -> None:
        self.n, self.k = n, k
        self.V = np.zeros((k + 1, n))
        self.x = np.empty(n)


#: Rounding unit of one Gram-Schmidt pass (a few machine epsilons).
_EPS = 4.0 * np.finfo(float).eps


def gmres(matvec: Callable[[np.ndarray, np.ndarray], None], r0: np.ndarray, k_max: int,
          ws: GMRESWorkspace, rtol: float = 0.0, shift: float = 0.0,
          orth_tol: float = 1e-10) -> tuple[np.ndarray, float, int]:
    """Matrix-free GMRES from x0 = 0 for A x = r0: at most ``k_max`` iterations, no restart.

    Arnoldi with classical Gram-Schmidt: one product with the basis gives the
    projections h = V' B v and |B v|^2. A second Gram-Schmidt pass is made
    *selectively*: one classical pass leaves the new vector non-orthogonal to
    the basis by at most about (omega + eps) |B v| / |w| (w the projected
    vector, omega the basis's own loss so far); this estimate is carried
    along and the second pass is made when it would exceed ``orth_tol``
    (default 1e-10). The basis then stays orthonormal to about ``orth_tol``
    (checked in the tests up to 40 iterations, on matrices with condition
    numbers up to ~1e6), while the short, well-scaled continuation solves
    skip most second passes. The Hessenberg matrix is reduced by Givens
    rotations as it grows, which gives the residual norm at every iteration
    without forming x.

    Shifted Arnoldi: the Krylov spaces of A and B = A - shift I coincide, so
    the basis is built with B and ``shift`` is added back to the Hessenberg
    diagonal. For a Jacobi-scaled matrix (unit diagonal) ``shift = 1`` removes
    the part of A v along v, so Gram-Schmidt cancels little and the
    re-orthogonalisation is rarely needed; the iterates are those of GMRES
    on A (mathematically identical for any shift).

    Parameters
    ----------
    matvec
        ``matvec(v, out)`` writes B v = A v - shift v into ``out`` (v has unit norm).
    r0
        Right-hand side (the initial residual).
    k_max
        Iteration limit (at most the workspace's k).
    ws
        Preallocated workspace.
    rtol
        Stop early when the residual estimate is <= rtol * |r0|.
    shift
        The shift of ``matvec`` (0: matvec is A v).
    orth_tol
        Largest admissible estimated loss of orthogonality of the basis.

    Returns
    -------
    x : numpy.ndarray
        The solution, a view of the workspace buffer (copy it to keep it).
    residual : float
        The residual estimate |r0 - A x|_2.
    iterations : int
        The iterations used.
    """
    V, x = ws.V, ws.x
    beta = math.sqrt(float(r0 @ r0))
    if beta == 0.0 or not math.isfinite(beta):
        x.fill(0.0 if beta == 0.0 else np.nan)
        return x, beta, 0
    np.multiply(r0, 1.0 / beta, out=V[0])
    cs: list[float] = []
    sn: list[float] = []
    R: list[list[float]] = []  # columns of the triangular factor
    g = [beta]
    tol = rtol * beta
    omega = 0.0  # estimated loss of orthogonality of the basis
    m = 0
    for j in range(min(k_max, ws.k)):
        w = V[j + 1]
        h, hn, omega = _arnoldi_step(matvec, V, w, j, omega, orth_tol)
        if not math.isfinite(hn):
            x.fill(np.nan)
            return x, float("nan"), j + 1
        col = h.tolist()
        col[j] += shift
        r = _givens_step(col, hn, cs, sn, g)
        if r == 0.0:
            break  # A v = 0 in the Krylov space: nothing more to gain
        R.append(col)
        m = j + 1
        if abs(g[m]) <= tol or hn <= 1e-14 * r:
            break  # converged, or the Krylov space is invariant (exact solution)
        w *= 1.0 / hn
    if m == 0:
        x.fill(0.0)
        return x, beta, 0
    np.matmul(np.asarray(_back_substitute(R, g, m)), V[:m], out=x)
    return x, abs(g[m]), m


def _arnoldi_step(matvec: Callable[[np.ndarray, np.ndarray], None], V: np.ndarray,
                  w: np.ndarray, j: int, omega: float,
                  orth_tol: float) -> tuple[np.ndarray, float, float]:
    """Arnoldi step j: write B v_j, orthogonalised against ``V[:j + 1]``, into ``w = V[j + 1]``.

    One classical Gram-Schmidt pass, and a second one when the estimated loss
    of orthogonality would exceed ``orth_tol`` (see :func:`gmres`). The new
    vector is left unnormalised.

    Returns
    -------
    h : numpy.ndarray
        The projections on the basis (column j of the Hessenberg matrix without
        its subdiagonal entry), a view into a temporary.
    hn : float
        The norm of the orthogonalised vector (the subdiagonal entry); not
        finite when B v_j is not, and then ``h`` and ``omega`` are meaningless.
    omega : float
        The updated estimated loss of orthogonality of the basis.
    """
    matvec(V[j], w)
    Vj = V[: j + 1]
    # one product gives the projections h = Vj w and |w|^2
    hw = V[: j + 2] @ w
    h = hw[: j + 1]
    ww = hw[j + 1]  # a numpy float64, which is a float
    w -= h @ Vj
    hn = math.sqrt(w @ w)  # not finite when B v_j is not: then the rest is moot
    loss = (omega + _EPS) * math.sqrt(ww) / hn if hn > 0.0 else math.inf
    if loss > orth_tol:  # second pass
        h2 = Vj @ w
        w -= h2 @ Vj
        np.add(h, h2, out=h)
        hn2 = math.sqrt(w @ w)
        loss = _EPS * (1.0 + hn / hn2) if hn2 > 0.0 else 0.0
        hn = hn2
    return h, hn, max(omega, loss)


def _givens_step(col: list[float], hn: float, cs: list[float], sn: list[float],
                 g: list[float]) -> float:
    """Givens update of the QR factor with the new Hessenberg column ``col``, in place.

    Applies the earlier rotations ``cs``, ``sn`` to ``col`` (whose subdiagonal
    entry is ``hn``), forms the rotation that zeroes ``hn``, appends it to
    ``cs``, ``sn``, puts the new diagonal entry of the triangular factor in
    ``col[-1]`` and rotates the right-hand side ``g`` (one entry longer:
    its last entry is the residual estimate).

    Returns
    -------
    float
        The new diagonal entry r; 0 when the column vanishes, and then
        nothing is appended.
    """
    j = len(cs)
    for i in range(j):
        a, c = col[i], col[i + 1]
        col[i] = cs[i] * a + sn[i] * c
        col[i + 1] = cs[i] * c - sn[i] * a
    a = col[j]
    r = math.hypot(a, hn)
    if r == 0.0:
        return r
    c, sg = a / r, hn / r
    cs.append(c)
    sn.append(sg)
    col[j] = r
    gj = g[j]
    g[j] = c * gj
    g.append(-sg * gj)
    return r


def _back_substitute(R: list[list[float]], g: list[float], m: int) -> list[float]:
    """Solve R y = g[:m] by back substitution, R upper triangular given by its columns."""
    y = [0.0] * m
    for i in range(m - 1, -1, -1):
        acc = g[i]
        for l in range(i + 1, m):
            acc -= R[l][i] * y[l]
        y[i] = acc / R[i][i]
    return y
