"""Checks of the estimators (estimation.md, "What must be verified"): numbers only.

- :func:`converged_gain`: run filterpy's ``KalmanFilter`` (the one inside
  :class:`~hsc_verify.estimate.state.StateFilter`) until its gain stops
  changing; the gain does not depend on the readings, so zeros are fed.
- :func:`dare_doubling`: the filter DARE by the structure-preserving doubling
  algorithm, a solver independent of scipy's Schur method (and of the
  filter's own recursion).
- :func:`ukf_kf_agreement`: filterpy's ``UnscentedKalmanFilter`` on the same
  linear model against the KF, on data drawn from that model.
- :func:`batch_nees`, :class:`ChiSquareTest`, :func:`average_test`:
  Bar-Shalom's NEES/NIS consistency tests on averages of chi-square values.
- :func:`coverage`: the fraction of credible intervals holding the truth, with
  its Clopper-Pearson 95 % confidence interval.

Units: those of the augmented state z = [x (8), theta_H] (rad, rad/s, m/s, m).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.stats import beta

from .sensors import NZ
from .state import (
    NA,
    AugmentedModel,
    StateFilter,
    chi2_band,
    initial_covariance,
    unscented_twin,
)

__all__ = [
    "ChiSquareTest",
    "CoverageResult",
    "GainConvergence",
    "UKFAgreement",
    "average_test",
    "batch_nees",
    "converged_gain",
    "coverage",
    "dare_doubling",
    "relative_difference",
    "sampler",
    "ukf_kf_agreement",
]


@dataclass(frozen=True)
class GainConvergence:
    """The filterpy filter's gain after its covariance recursion has converged.

    Attributes
    ----------
    K
        (9, 6) the gain of the last update.
    P
        (9, 9) the prior covariance of the last update (P⁻).
    steps
        Plant steps (predict + update) taken.
    last_change
        max |K_k - K_{k-block}| / max |K| over the last block of steps.
    """

    K: np.ndarray
    P: np.ndarray
    steps: int
    last_change: float


def converged_gain(model: AugmentedModel, p0: float | np.ndarray, block: int = 1000,
                   change_tol: float = 1e-13, max_steps: int = 60_000) -> GainConvergence:
    """Step a :class:`StateFilter` until its gain changes by less than ``change_tol``.

    With theta_H's jumps the gain is periodic: K and P are those of the last
    jump step (the phase of :meth:`AugmentedModel.steady_state`).

    Parameters
    ----------
    model
        The augmented model.
    p0
        Initial covariance P0 = p0 I, or its (9,) diagonal (the configured
        :attr:`~hsc_verify.estimate.settings.FilterSettings.P0`).
    block
        Steps between two comparisons of the gain (a multiple of the jump period).
    change_tol
        Stop when the relative change over one block is at most this.
    max_steps
        Stop here in any case (the slowest filter pole is about 0.9995 per step:
        about 17 000 steps to 1e-9, 30 000 to rounding).
    """
    if block % model.period:
        raise ValueError(f"block = {block}: must be a multiple of the period {model.period}")
    f = StateFilter(model, p0=p0)
    zero_m = np.zeros(NZ)
    kf = f.kf
    prev = None
    change = float("inf")
    steps = 0
    P_prior = np.array(kf.P)
    K = np.array(kf.K)
    while steps < max_steps:
        for _ in range(block):
            phase = f.k % model.period == 0
            f.predict(0.0)
            if phase:
                P_prior = kf.P.copy()
            kf.update(zero_m)
            if phase:
                K = np.array(kf.K)
        steps += block
        if prev is not None:
            change = float(np.abs(K - prev).max() / np.abs(K).max())
            if change <= change_tol:
                break
        prev = K
    return GainConvergence(K, P_prior, steps, change)


def dare_doubling(F: np.ndarray, H: np.ndarray, Q: np.ndarray, R: np.ndarray,
                  tol: float = 1e-15, max_iter: int = 80) -> tuple[np.ndarray, np.ndarray, int]:
    """The filter DARE's stabilising solution by structure-preserving doubling (SDA).

    P = F P F' - F P H' (H P H' + R)^-1 H P F' + Q is the control DARE of the
    dual pair (A, B) = (F', H'). With A_0 = A, G_0 = B R^-1 B', H_0 = Q, SDA
    iterates W = I + G_k H_k, A_{k+1} = A_k W^-1 A_k,
    G_{k+1} = G_k + A_k W^-1 G_k A_k', H_{k+1} = H_k + A_k' H_k W^-1 A_k; H_k
    converges quadratically to P (Chu, Fan, Lin and Wang 2004). Independent of
    scipy's ``solve_discrete_are`` (a Schur method) and of the filter's
    step-by-step recursion.

    Returns
    -------
    K, P, iterations
        Gain (n, m) of x+ = x- + K (z - H x-), the prior covariance P (n, n),
        and the doubling steps taken.
    """
    n = F.shape[0]
    A = np.array(F, dtype=float).T.copy()
    G = H.T @ np.linalg.solve(R, H)
    Hk = np.array(Q, dtype=float).copy()
    eye = np.eye(n)
    it = 0
    while it < max_iter:
        it += 1
        W = eye + G @ Hk
        WA = np.linalg.solve(W, A)
        WG = np.linalg.solve(W, G)
        A, G, Hn = A @ WA, G + A @ WG @ A.T, Hk + A.T @ Hk @ WA
        G, Hn = 0.5 * (G + G.T), 0.5 * (Hn + Hn.T)
        done = np.abs(Hn - Hk).max() <= tol * np.abs(Hn).max()
        Hk = Hn
        if done:
            break
    S = H @ Hk @ H.T + R
    return np.linalg.solve(S, H @ Hk).T, Hk, it


def relative_difference(a: np.ndarray, b: np.ndarray) -> float:
    """max |a - b| / max |b|: one number for a matrix's agreement with a reference."""
    return float(np.abs(np.asarray(a) - np.asarray(b)).max() / np.abs(np.asarray(b)).max())


@dataclass(frozen=True)
class UKFAgreement:
    """UKF against KF on one run: the largest differences, scaled by the KF's spread.

    Attributes
    ----------
    mean_early, cov_early
        Over the first ``early`` updates: max |x_UKF - x_KF|_i / sqrt(P_ii) and
        max |P_UKF - P_KF|_ij / sqrt(P_ii P_jj).
    mean_late, cov_late
        The same over the remaining updates.
    steps, early
        Updates compared, and how many count as early.
    """

    mean_early: float
    cov_early: float
    mean_late: float
    cov_late: float
    steps: int
    early: int


def sampler(C: np.ndarray) -> np.ndarray:
    """A matrix L with L L' = C for a positive semi-definite C."""
    w, V = np.linalg.eigh(C)
    return V * np.sqrt(np.clip(w, 0.0, None))


def ukf_kf_agreement(model: AugmentedModel, p0: float | np.ndarray = 1e-4, steps: int = 400,
                     early: int = 100, seed: int = 1) -> UKFAgreement:
    """Run :func:`~hsc_verify.estimate.state.unscented_twin` beside a :class:`StateFilter`.

    Data drawn from the model itself (process noise ``model.Q_at(k)``, readings
    noise R, the automation's intent 0.3 sin(0.01 k) rad), both filters from
    z = 0, P0 = p0 I (or diag(p0)); the UKF's Q is set to the same Q_at(k).
    """
    rng = np.random.default_rng(seed)
    kf = StateFilter(model, p0=p0)
    ukf = unscented_twin(model, np.zeros(NA), initial_covariance(p0))
    L = sampler(model.Q)
    Lj = sampler(model.Q_at(model.period)) if model.jumps else L
    sd = np.sqrt(np.diag(model.R))
    z = np.zeros(NA)
    worst = np.zeros((2, 2))  # [early, late] x [mean, cov]
    for k in range(steps):
        u = np.array([0.3 * np.sin(0.01 * k), 0.0])
        Qk = model.Q_at(k)
        z = (model.F @ z + model.B @ u
             + (Lj if Qk is not model.Q else L) @ rng.standard_normal(NA))
        m = model.H @ z + sd * rng.standard_normal(NZ)
        kf.step(float(u[0]), m)
        ukf.Q = Qk
        ukf.predict(u=u)
        ukf.update(m)
        s = np.sqrt(np.diag(kf.P))
        row = 0 if k < early else 1
        worst[row, 0] = max(worst[row, 0], float(np.abs((kf.z_hat - ukf.x) / s).max()))
        worst[row, 1] = max(worst[row, 1], float(np.abs((kf.P - ukf.P) / np.outer(s, s)).max()))
    return UKFAgreement(float(worst[0, 0]), float(worst[0, 1]), float(worst[1, 0]),
                        float(worst[1, 1]), steps, early)


def batch_nees(err: np.ndarray, P: np.ndarray) -> np.ndarray:
    """e_k' P_k^-1 e_k for errors (N, n) and covariances (N, n, n): (N,).

    Solved on the correlation matrices (e/d)' C^-1 (e/d), d = sqrt(diag P), which
    takes the states' spread of scales out of the condition number.
    """
    err = np.asarray(err, dtype=float)
    P = np.asarray(P, dtype=float)
    d = np.sqrt(np.diagonal(P, axis1=-2, axis2=-1))
    u = err / d
    sol = np.linalg.solve(P / (d[..., :, None] * d[..., None, :]), u[..., None])[..., 0]
    return np.einsum("ki,ki->k", u, sol)


@dataclass(frozen=True)
class ChiSquareTest:
    """A two-sided chi-square test of an average of chi-square values (Bar-Shalom).

    If the n averaged values are independent chi^2(dof), n times their average
    is chi^2(n dof); the band holds the average with probability ``level``.

    Attributes
    ----------
    average
        The averaged statistic.
    dof
        Degrees of freedom of one value (9 for the NEES of z, 6 for the NIS).
    n
        Independent values the band assumes.
    lower, upper
        The band chi2.ppf((1 -+ level)/2, n dof) / n.
    level
        The band's probability.
    """

    average: float
    dof: int
    n: int
    lower: float
    upper: float
    level: float = 0.95

    @property
    def inside(self) -> bool:
        """lower <= average <= upper."""
        return bool(self.lower <= self.average <= self.upper)

    @property
    def ratio(self) -> float:
        """average / dof (1 for a consistent filter)."""
        return self.average / self.dof


def average_test(values: np.ndarray, dof: int, n: int | None = None,
                 level: float = 0.95) -> ChiSquareTest:
    """The chi-square test of the mean of ``values``.

    Parameters
    ----------
    values
        Chi-square values, or per-run time averages of them (any shape; all are
        averaged).
    dof
        Degrees of freedom of one underlying value.
    n
        Independent values the band assumes (default: ``values.size``). For
        time averages of NEES, pass the number of runs: the errors are
        correlated in time, and an average over correlated times never has a
        larger variance than a single time's ensemble average, so the runs'
        band is the valid (conservative) one.
    level
        Probability of the band.
    """
    v = np.asarray(values, dtype=float)
    n = int(v.size if n is None else n)
    lo, hi = chi2_band(int(dof), n, level)
    return ChiSquareTest(float(v.mean()), int(dof), n, lo, hi, level)


@dataclass(frozen=True)
class CoverageResult:
    """How often an interval held the truth.

    Attributes
    ----------
    hits, n
        Intervals holding the truth, and intervals.
    fraction
        hits / n.
    lower, upper
        Clopper-Pearson (exact binomial) 95 % confidence interval of the rate.
    """

    hits: int
    n: int
    fraction: float
    lower: float
    upper: float


def coverage(truth: np.ndarray, lo: np.ndarray, hi: np.ndarray,
             level: float = 0.95) -> CoverageResult:
    """Fraction of intervals [lo_i, hi_i] that contain truth_i (both ends included)."""
    t, a, b = (np.asarray(v, dtype=float).reshape(-1) for v in (truth, lo, hi))
    inside = (a <= t) & (t <= b)
    k, n = int(inside.sum()), int(inside.size)
    al = 0.5 * (1.0 - level)
    low = float(beta.ppf(al, k, n - k + 1)) if k > 0 else 0.0
    up = float(beta.ppf(1.0 - al, k + 1, n - k)) if k < n else 1.0
    return CoverageResult(k, n, k / n if n else float("nan"), low, up)
