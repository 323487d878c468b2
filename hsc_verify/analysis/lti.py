"""Shared pieces of the LTI checks: python-control systems as arrays, timings, the sweep.

:func:`lti_arrays` turns a :class:`control.StateSpace` (as given) or a
:class:`control.TransferFunction` (a controllable realization, column by
column) into an :class:`LTIArrays`: A, B, C, D and the sampling period, with
the stability boundary's geometry (distance to the imaginary axis or the unit
circle) and the frequency response. :func:`frequency_sweep` sweeps the
Hermitian parts of G and G⁻¹ over the boundary (the passivity witnesses and
the indices' confirmation), leaving out points where G's rounding error
(estimated by a second evaluation through the Schur form) is not small. Used
by :mod:`.lti_stability`, :mod:`.kyp` and :mod:`.lti_passivity`, and (on
the column's grid) by :mod:`.passivity`.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "BOUNDARY_RTOL",
    "SWEEP_RTOL",
    "FrequencySweep",
    "LTIArrays",
    "Timings",
    "frequency_sweep",
    "hermitian_min",
    "lti_arrays",
]

#: An eigenvalue this close to the boundary (relative to |A|₂; discrete: to
#: max(1, |A|₂)) counts as on it. A double (Jordan) eigenvalue is split by
#: rounding into √eps ≈ 1.5e-8 relative; 1e-7 keeps such pairs on the boundary.
BOUNDARY_RTOL = 1e-7
#: Sweep points whose rounding estimate (:meth:`LTIArrays.response_pair`) exceeds this
#: × the sweep's median |G| are dropped (next to a pole G's error grows like 1/Δω²);
#: ten times below the indices' tolerance (INDEX_ATOL = 1e-6 of |G|).
SWEEP_RTOL = 1e-7


@dataclass(frozen=True)
class LTIArrays:
    """A realization as float arrays; ``dt`` = 0 for continuous time.

    Attributes
    ----------
    A, B, C, D
        n × n, n × m, p × n, p × m.
    dt
        Sampling period, s (0: continuous; python-control's ``dt=True`` becomes 1).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    dt: float

    @property
    def discrete(self) -> bool:
        """True for a discrete-time system."""
        return self.dt > 0

    @property
    def n(self) -> int:
        """Number of states."""
        return self.A.shape[0]

    def distance(self, lam: np.ndarray) -> np.ndarray:
        """Signed distance to the boundary: Re λ (rad/s) or |λ| − 1; > 0 is unstable."""
        lam = np.asarray(lam)
        return np.abs(lam) - 1.0 if self.discrete else lam.real

    def boundary_tol(self) -> float:
        """|distance| at most this counts as on the boundary (:data:`BOUNDARY_RTOL`)."""
        a = float(np.linalg.norm(self.A, 2)) if self.n else 0.0
        return BOUNDARY_RTOL * (max(1.0, a) if self.discrete else a)

    def stable_split(self) -> tuple[np.ndarray, np.ndarray, int]:
        """The ordered real Schur form, block-diagonalised: V⁻¹AV = diag(T₁₁, T₂₂).

        A = U T U' with the ns eigenvalues that lie inside the boundary by more
        than :meth:`boundary_tol` (Re λ < −tol, or |λ| < 1 − tol) leading T; the
        Sylvester equation T₁₁X − XT₂₂ = −T₁₂ gives V = U [[I, X], [0, I]].

        Returns
        -------
        (T, V, ns)
            T's diagonal blocks are those of V⁻¹AV.
        """
        from scipy.linalg import schur, solve_sylvester

        tol = self.boundary_tol()
        if self.discrete:
            def sel(re: float, im: float) -> bool:
                return math.hypot(re, im) - 1.0 < -tol
        else:
            def sel(re: float, im: float) -> bool:
                return re < -tol
        T, U, ns = schur(self.A, output="real", sort=sel)
        n = self.n
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            X = (solve_sylvester(T[:ns, :ns], -T[ns:, ns:], -T[:ns, ns:]) if 0 < ns < n
                 else np.zeros((ns, n - ns)))
        Vb = np.eye(n)
        Vb[:ns, ns:] = X
        return T, U @ Vb, ns

    def point(self, w: np.ndarray) -> np.ndarray:
        """The boundary point of the frequency w (rad/s): jω, or e^{jω dt}."""
        w = np.asarray(w, dtype=float)
        return np.exp(1j * w * self.dt) if self.discrete else 1j * w

    def response(self, s: np.ndarray) -> np.ndarray:
        """G(s) = C (sI − A)⁻¹ B + D at the complex points s, shape (N, p, m).

        NaN at a point where sI − A is exactly singular (s an eigenvalue).
        """
        s = np.atleast_1d(np.asarray(s, dtype=complex))
        G = np.broadcast_to(self.D.astype(complex), (s.size, *self.D.shape)).copy()
        if self.n:
            M = s[:, None, None] * np.eye(self.n)[None] - self.A[None]
            Bc = self.B.astype(complex)
            try:
                X = np.linalg.solve(M, np.broadcast_to(Bc, (s.size, *self.B.shape)))
            except np.linalg.LinAlgError:  # one of them singular: point by point
                X = np.full((s.size, *self.B.shape), np.nan, dtype=complex)
                for i in range(s.size):
                    try:
                        X[i] = np.linalg.solve(M[i], Bc)
                    except np.linalg.LinAlgError:
                        pass
            G += self.C @ X
        return G

    def balanced(self) -> LTIArrays:
        """The same system after a diagonal similarity by powers of 2 (exact in floating point).

        ``scipy.linalg.matrix_balance`` of [[A, B], [C, 0]] without permutation; the
        input and output coordinates keep one common scale, so G is unchanged.
        """
        from scipy.linalg import matrix_balance

        n, m, p = self.n, self.B.shape[1], self.C.shape[0]
        if not n:
            return self
        k = max(m, p)
        M = np.zeros((n + k, n + k))
        M[:n, :n], M[:n, n:n + m], M[n:n + p, :n] = self.A, self.B, self.C
        _, (sc, _) = matrix_balance(M, permute=False, separate=True)
        t = sc[:n] / 2.0 ** round(float(np.mean(np.log2(sc[n:]))))
        return LTIArrays(self.A * (1.0 / t)[:, None] * t[None, :], self.B / t[:, None],
                         self.C * t[None, :], self.D, self.dt)

    def response_pair(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """G(s) and an empirical rounding estimate: |G − G_schur|_max.

        G from the solve with A itself, G_schur through the complex Schur form
        A = U T Uᴴ, C U (sI − T)⁻¹ Uᴴ B + D: the same function by another
        arithmetic path; their difference is of the size of the rounding error
        (which grows like 1/Δ² next to a pole on the boundary).
        """
        from scipy.linalg import schur

        G = self.response(s)
        if not self.n:
            return G, np.zeros(G.shape[0])
        T, U = schur(self.A.astype(complex), output="complex")
        other = LTIArrays(T, U.conj().T @ self.B, self.C @ U, self.D, self.dt)
        with np.errstate(all="ignore"):
            err = np.abs(G - other.response(s)).max(axis=(1, 2))
        return G, np.where(np.isfinite(err), err, np.inf)


def _realize_tf(tf: Any) -> tuple[np.ndarray, ...]:
    """A controllable realization of a (MIMO) transfer function, column by column.

    Each input column j gets the product of its distinct denominators as common
    denominator and the controllable canonical form (x₁' = −a₁x₁ − … + u_j,
    x_{k+1}' = x_k); the columns are stacked block-diagonally. For a SISO
    system this is scipy's ``tf2ss`` form (python-control's own MIMO conversion
    needs slycot).
    """
    p, m = tf.noutputs, tf.ninputs
    blocks: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    D = np.zeros((p, m))
    for j in range(m):
        nums, dens = [], []
        for i in range(p):
            num = np.trim_zeros(np.atleast_1d(np.asarray(tf.num_array[i, j], float)), "f")
            den = np.trim_zeros(np.atleast_1d(np.asarray(tf.den_array[i, j], float)), "f")
            if den.size == 0:
                raise ValueError(f"transfer function entry ({i}, {j}) has a zero denominator")
            if num.size > den.size:
                raise ValueError(f"transfer function entry ({i}, {j}) is improper "
                                 f"(numerator degree {num.size - 1} > {den.size - 1})")
            nums.append(num / den[0] if num.size else np.zeros(1))
            dens.append(den / den[0])
        uniq: list[np.ndarray] = []
        for i, den in enumerate(dens):
            if np.all(nums[i] == 0) or den.size == 1:
                continue
            if not any(u.size == den.size and np.allclose(u, den, rtol=1e-13, atol=0)
                       for u in uniq):
                uniq.append(den)
        common = np.ones(1)
        for u in uniq:
            common = np.polymul(common, u)
        N = common.size - 1
        Cj = np.zeros((p, N))
        for i in range(p):
            num = nums[i]
            for u in uniq:  # num_i * (common / den_i)
                if not (u.size == dens[i].size and np.allclose(u, dens[i], rtol=1e-13, atol=0)):
                    num = np.polymul(num, u)
            num = np.concatenate([np.zeros(N + 1 - num.size), num])
            D[i, j] = num[0]
            Cj[i] = (num - num[0] * common)[1:]
        Aj = np.zeros((N, N))
        if N:
            Aj[0] = -common[1:]
            Aj[1:, :-1] = np.eye(N - 1)
        Bj = np.zeros((N, 1))
        if N:
            Bj[0, 0] = 1.0
        blocks.append((Aj, Bj, Cj))
    n = sum(b[0].shape[0] for b in blocks)
    A, B, C = np.zeros((n, n)), np.zeros((n, m)), np.zeros((p, n))
    k = 0
    for j, (Aj, Bj, Cj) in enumerate(blocks):
        N = Aj.shape[0]
        A[k:k + N, k:k + N] = Aj
        B[k:k + N, j:j + 1] = Bj
        C[:, k:k + N] = Cj
        k += N
    return A, B, C, D


def lti_arrays(sys: Any) -> LTIArrays:
    """The realization of a python-control system as float arrays.

    Parameters
    ----------
    sys
        :class:`control.StateSpace` (used as given) or :class:`control.TransferFunction`
        (realized column by column in controllable canonical form).

    Returns
    -------
    LTIArrays

    Raises
    ------
    TypeError
        For any other object.
    ValueError
        For non-finite entries or an improper transfer function (one line).
    """
    import control as ct

    if isinstance(sys, ct.TransferFunction):
        A, B, C, D = _realize_tf(sys)
    elif isinstance(sys, ct.StateSpace):
        A, B, C, D = (np.array(x, dtype=float) for x in (sys.A, sys.B, sys.C, sys.D))
    else:
        raise TypeError(f"expected a control.StateSpace or control.TransferFunction, "
                        f"got {type(sys).__name__}")
    n, m, p = A.shape[0], D.shape[1], D.shape[0]
    A, B, C = A.reshape(n, n), B.reshape(n, m), C.reshape(p, n)
    for name, X in (("A", A), ("B", B), ("C", C), ("D", D)):
        if not np.all(np.isfinite(X)):
            raise ValueError(f"system matrix {name} has non-finite entries")
    if sys.isdtime(strict=True):
        dt = 1.0 if sys.dt is True else float(sys.dt)
    else:
        dt = 0.0
    return LTIArrays(A, B, C, D, dt)


# ------------------------------------------------------------ certificates
@dataclass(frozen=True)
class Timings:
    """Wall times of one check, s (``parts``: name and time of each stage)."""

    total: float
    parts: tuple[tuple[str, float], ...] = ()

    def __getitem__(self, name: str) -> float:
        """The time of one stage, s."""
        return dict(self.parts)[name]


# ------------------------------------------------------------------ sweep
def hermitian_min(G: np.ndarray) -> np.ndarray:
    """λ_min of the Hermitian part (G + Gᴴ)/2 of each matrix in a stack (= Re G for SISO)."""
    G = np.asarray(G, dtype=complex)
    return np.linalg.eigvalsh(0.5 * (G + np.conj(np.swapaxes(G, -1, -2))))[..., 0]


def _inverse_hermitian_min(G: np.ndarray) -> np.ndarray:
    """λ_min of the Hermitian part of G⁻¹ for each matrix (NaN where G is near-singular)."""
    out = np.full(G.shape[0], np.nan)
    cond = np.linalg.cond(G)
    ok = np.isfinite(cond) & (cond < 1e12)
    if np.any(ok):
        out[ok] = hermitian_min(np.linalg.inv(G[ok]))
    return out


@dataclass(frozen=True)
class FrequencySweep:
    """The Hermitian part of G and of G⁻¹ over the boundary (ω ≥ 0, or 0 ≤ ωdt ≤ π).

    Attributes
    ----------
    w
        The grid, rad/s (discrete: θ/dt with θ ∈ [0, π]).
    h
        λ_min((G + Gᴴ)/2) on the grid (Re G for SISO), units of G.
    w_min, h_min
        The smallest value at a finite frequency (refined by a bounded Brent search)
        and where.
    h_inf
        Continuous time: the ω → ∞ limit λ_min((D + Dᴴ)/2); NaN for discrete time.
    r, w_r_min, r_min
        λ_min of the Hermitian part of G⁻¹ on the grid (NaN where G is singular), its
        refined minimum and where (units of 1/G): the output-feedback index of a stable G.
    """

    w: np.ndarray
    h: np.ndarray
    w_min: float
    h_min: float
    h_inf: float
    r: np.ndarray
    w_r_min: float
    r_min: float

    @property
    def nu(self) -> float:
        """inf over the boundary of λ_min((G + Gᴴ)/2), the ω → ∞ limit included."""
        return self.h_min if not np.isfinite(self.h_inf) else min(self.h_min, self.h_inf)

    @property
    def w_nu(self) -> float:
        """Where :attr:`nu` is attained, rad/s (inf for the ω → ∞ limit)."""
        return math.inf if np.isfinite(self.h_inf) and self.h_inf <= self.h_min else self.w_min


def _refine(f: Any, x: np.ndarray, y: np.ndarray, log: bool) -> tuple[float, float]:
    """The minimum of f near the grid's argmin (bounded Brent between the neighbours)."""
    from scipy.optimize import minimize_scalar

    good = np.flatnonzero(np.isfinite(y))
    if good.size == 0:
        return float("nan"), float("nan")
    penalty = 10.0 * float(np.max(np.abs(y[good]))) + 1.0  # for points left out

    def fv(v: float) -> float:
        r = f(v)
        return r if math.isfinite(r) else penalty

    i = int(good[np.argmin(y[good])])
    xb, yb = float(x[i]), float(y[i])
    if (0 < i < x.size - 1 and (not log or x[i - 1] > 0) and np.isfinite(y[i - 1])
            and np.isfinite(y[i + 1])):
        lo, hi = x[i - 1], x[i + 1]
        if log:
            res = minimize_scalar(lambda t: fv(math.exp(t)), bounds=(math.log(lo), math.log(hi)),
                                  method="bounded", options={"xatol": 1e-12})
            xr = math.exp(res.x)
        else:
            res = minimize_scalar(fv, bounds=(lo, hi), method="bounded",
                                  options={"xatol": 1e-12})
            xr = float(res.x)
        if np.isfinite(res.fun) and res.fun < yb:
            xb, yb = float(xr), float(res.fun)
    return xb, yb


def frequency_sweep(S: Any, n_points: int = 2000, decades: float = 4.0, balance: bool = True
                    ) -> FrequencySweep:
    """Sweep the Hermitian parts of G and G⁻¹ over the boundary, minima refined.

    Continuous time: a log grid from 10^−d × the slowest to 10^d × the fastest
    eigenvalue magnitude (10^−d … 10^d rad/s without non-zero eigenvalues; d = ``decades``),
    plus ω = 0 and every |λ| and |Im λ|. Discrete: θ = ωdt on a linear grid of
    [0, π], a log grid towards 0 and every |arg λ|. Points near an eigenvalue
    on the boundary are left out — within 1e-4 max(|A|₂, lowest grid point)
    rad/s, or 1e-3 rad of θ — where G's rounding error (~eps|A|/Δω², or
    eps/Δθ² from storing e^{jθ}) would reach 1e-8 of its size; for a lossless
    pole the Hermitian part is continuous across the gap.

    Parameters
    ----------
    S
        The system (square): an :class:`LTIArrays`, or an object with one as ``lti``
        (a column port, :class:`~hsc_verify.analysis.ports.PortSystem`).
    n_points
        Points of the main grid.
    decades
        Continuous time: decades of the grid beyond the extreme eigenvalue magnitudes.
    balance
        Evaluate G on :meth:`LTIArrays.balanced` (the same G, other rounding).

    Returns
    -------
    FrequencySweep
    """
    S = getattr(S, "lti", S)
    lam = np.linalg.eigvals(S.A) if S.n else np.zeros(0, complex)
    on = lam[np.abs(S.distance(lam)) <= S.boundary_tol()]
    if S.discrete:
        ang = np.abs(np.angle(lam))
        th = np.unique(np.concatenate([np.linspace(0.0, math.pi, n_points),
                                       np.geomspace(1e-6, 0.1, n_points // 4), ang]))
        for b in on:  # z = e^{jθ} is stored to eps: G's error near a pole is ~eps/Δθ²
            th = th[np.abs(th - abs(np.angle(b))) > 1e-3]
        x, log, w = th, False, th / S.dt
    else:
        mags = np.abs(lam)
        mags = mags[mags > 1e-8 * np.max(mags)] if mags.size else mags  # rounding zeros
        lo, hi = 10.0**-decades, 10.0**decades
        if mags.size:
            lo, hi = lo * float(np.min(mags)), hi * float(np.max(mags))
        w = np.unique(np.concatenate([[0.0], np.geomspace(lo, hi, n_points), mags,
                                      np.abs(lam.imag[lam.imag != 0])]))
        gap = 1e-4 * max(float(np.linalg.norm(S.A, 2)), lo)
        for b in on:  # G's rounding near a pole jω0 is ~eps |A| / Δω²
            w = w[np.abs(w - abs(b.imag)) > gap]
        x, log = w, True

    S = S.balanced() if balance else S
    G, err = S.response_pair(S.point(w))
    with np.errstate(all="ignore"):
        mag = np.abs(G).max(axis=(1, 2))
    ref = max(float(np.median(mag[np.isfinite(mag)])) if np.any(np.isfinite(mag)) else 0.0,
              float(np.linalg.norm(S.D, 2)))
    lim = SWEEP_RTOL * ref

    def parts(Gv: np.ndarray, ev: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        bad = ~(ev <= lim)
        Gv = np.where(bad[:, None, None], 0.0, Gv)
        h, r = hermitian_min(Gv), _inverse_hermitian_min(Gv)
        h[bad], r[bad] = np.nan, np.nan
        return h, r

    def at(xv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return parts(*S.response_pair(S.point(xv / S.dt if S.discrete else xv)))

    h, r = parts(G, err)
    xh, hm = _refine(lambda v: float(at(np.array([v]))[0][0]), x, h, log)
    xr, rm = _refine(lambda v: float(at(np.array([v]))[1][0]), x, r, log)
    scale = 1.0 / S.dt if S.discrete else 1.0
    h_inf = float("nan") if S.discrete else float(hermitian_min(S.D[None])[0])
    return FrequencySweep(w, h, xh * scale, hm, h_inf, r, xr * scale, rm)
