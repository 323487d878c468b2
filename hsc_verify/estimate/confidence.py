"""Model confidence in the intent filter (estimation.md, "Model confidence").

The likelihood of the intent filter assumes the driver is the automation's
model; against a driver who is not, the posterior over w_HR collapses onto a
wrong value with full confidence. :class:`ConfidencePosterior` also infers how
well the model explains the driver, after Fisac, Bajcsy et al. (RSS 2018):
its hypotheses are pairs (h, beta), beta in ``estimation.confidence_levels`` a
likelihood temperature, each window's residuals scored as Gaussian with
variance sigma_tau^2 / beta,

    log p(window | h, beta) = -beta SSR(h) / (2 sigma_tau^2) + (n / 2) log beta,

a proper density, so the levels compete on evidence. The residuals are those
of the one batched replay per window for all h (the levels reuse them: no
solve per beta). After each window the posterior is mixed with a fraction
``estimation.stubborn`` of the uniform prior, so no hypothesis dies (pruning
is refused with it). Reported: the marginal over w_HR (as the grid filter
reports it) and the model confidence c = P(beta = 1 | data).
"""

from __future__ import annotations

import numpy as np

from .intent import IntentEstimate, credible_interval, refined_map, reflecting_kernel

__all__ = ["RETIRE_NATS", "ConfidencePosterior"]

#: Nats below the best beyond which a hypothesis' probability underflows to 0
#: exactly (float64 exp underflows below -745.1; the rest is margin).
RETIRE_NATS = 800.0


class ConfidencePosterior:
    """The log-domain posterior over (w_HR grid) x (confidence levels).

    The same interface as :class:`~hsc_verify.estimate.intent.GridPosterior`
    (every hypothesis stays active), plus :attr:`confidence`.

    Parameters
    ----------
    n
        Grid points of w_HR on [0, 1], both ends included.
    levels
        The likelihood temperatures beta, in (0, 1], one of them 1.
    stubborn
        Fraction of the uniform prior mixed in after each window, in [0, 1).
    drift
        Standard deviation of the reflecting random walk of w_HR per decision.

    Raises
    ------
    ValueError
        For levels outside (0, 1], without 1, or repeated; a stubbornness
        outside [0, 1).
    """

    def __init__(self, n: int, levels: tuple[float, ...], stubborn: float,
                 drift: float = 0.0) -> None:
        b = np.asarray(levels, dtype=float)
        if n < 3:
            raise ValueError(f"n = {n}: must be >= 3")
        if b.size == 0 or not ((b > 0) & (b <= 1)).all() or 1.0 not in b or (
                np.unique(b).size != b.size):
            raise ValueError(f"confidence levels {list(levels)}: distinct values in (0, 1], "
                             "one of them 1")
        if not 0.0 <= stubborn < 1.0:
            raise ValueError(f"stubborn = {stubborn}: must lie in [0, 1)")
        self.h, self.beta, self.stubborn = np.linspace(0.0, 1.0, n), b, float(stubborn)
        self.drift = float(drift)
        self._T = reflecting_kernel(n, self.drift) if self.drift > 0 else None
        self._one = int(np.flatnonzero(b == 1.0)[0])
        self.reset()

    def reset(self) -> None:
        """Back to the uniform prior over every (h, beta)."""
        m, n = self.beta.size, self.h.size
        self.logpost = np.full((m, n), -np.log(m * n))
        self._p = np.full((m, n), 1.0 / (m * n))
        self.active = np.ones(n, dtype=bool)
        self.nis = float("nan")
        self.n_windows = 0
        self._given_log = self.logpost[self._one].copy()

    @property
    def posterior(self) -> np.ndarray:
        """(n,) the marginal over w_HR (a copy)."""
        return self._p.sum(axis=0)

    @property
    def joint(self) -> np.ndarray:
        """(levels, n) the joint posterior over (beta, w_HR) (a copy)."""
        return self._p.copy()

    @property
    def level_posterior(self) -> np.ndarray:
        """(levels,) the marginal over beta."""
        return self._p.sum(axis=1)

    @property
    def confidence(self) -> float:
        """c = P(beta = 1 | data), the model confidence."""
        return float(self._p[self._one].sum())

    def predict(self) -> None:
        """Diffuse w_HR by the drift kernel in every level (a no-op when drift = 0)."""
        if self._T is None:
            return
        self._set(self._p @ self._T.T)

    def update(self, loglik: np.ndarray, n_samples: int | None = None,
               ssr_over_var: np.ndarray | None = None) -> None:
        """Assimilate the window's beta = 1 log-likelihoods (n,) of every hypothesis h.

        Parameters
        ----------
        loglik
            log p(window | h, beta = 1) = -SSR(h) / (2 sigma^2), nats.
        n_samples
            Samples of the window (its n; required for the levels' normalisation).
        ssr_over_var
            SSR(h) / sigma^2; default -2 loglik.
        """
        ll = np.asarray(loglik, dtype=float).reshape(-1)
        if ll.size != self.h.size:
            raise ValueError(f"{ll.size} log-likelihoods for {self.h.size} hypotheses")
        if np.isnan(ll).any() or np.isposinf(ll).any():
            raise ValueError("log-likelihoods must not be NaN or +inf")
        if not n_samples:
            raise ValueError("n_samples is required (the levels' normalisation)")
        chi = -2.0 * ll if ssr_over_var is None else np.asarray(ssr_over_var, dtype=float)
        lp = self.logpost + (-0.5 * self.beta[:, None] * chi[None, :]
                             + 0.5 * n_samples * np.log(self.beta)[:, None])
        top = float(lp.max())
        if not np.isfinite(top):
            raise ValueError("every hypothesis has zero likelihood")
        with np.errstate(under="ignore"):
            p = np.exp(lp - top)
        p = p / p.sum()
        self._given_log = lp[self._one]  # unnormalised: normalised in the log domain below
        self._set((1.0 - self.stubborn) * p + self.stubborn / p.size)
        self.nis = float(chi[int(np.argmax(ll))] / n_samples)
        self.n_windows += 1

    def caps(self, best: int, chi_best: float, n_samples: int) -> np.ndarray:
        """(n,) the chi = SSR / sigma^2 of each hypothesis beyond which its exact
        value cannot change the next :meth:`update`.

        Given the exact chi of one hypothesis (``best``, the window fully
        replayed for it), a hypothesis h whose log posterior at every level
        ends more than ``RETIRE_NATS`` (800) below that of ``best`` at any level
        (at beta = 1: below ``best``'s at beta = 1) has ``exp(lp - top)`` = 0
        exactly in float64 (it underflows below -745.1), before and after the
        stubborn mixing; its log posterior falls as chi grows, so once its
        running sum passes the cap its remaining updates need not be replayed.
        The cap is also at least ``best``'s chi (plus one), so a retired
        hypothesis is never the best (the NIS is unchanged).

        Parameters
        ----------
        best
            Index of the fully replayed hypothesis.
        chi_best
            Its SSR / sigma^2 over the window.
        n_samples
            Samples of the window.
        """
        lb = np.log(self.beta)[:, None]
        half = 0.5 * n_samples * lb
        lp_best = self.logpost[:, best] - 0.5 * self.beta * chi_best + half[:, 0]
        thr = np.full(self.beta.size, float(lp_best.max()) - RETIRE_NATS)
        thr[self._one] = float(lp_best[self._one]) - RETIRE_NATS
        with np.errstate(invalid="ignore"):
            need = (self.logpost + half - thr[:, None]) / (0.5 * self.beta[:, None])
        cap = np.nan_to_num(need.max(axis=0), nan=np.inf, neginf=-np.inf)
        return np.maximum(cap, chi_best * (1.0 + 1e-9) + 1.0)

    def _set(self, p: np.ndarray) -> None:
        p = np.asarray(p, dtype=float)
        self._p = p / p.sum()  # (filterpy's normalize is for 1-D densities only)
        with np.errstate(divide="ignore"):
            self.logpost = np.log(self._p)

    def _summaries(self, p: np.ndarray, **extra: object) -> IntentEstimate:
        h = self.h
        with np.errstate(divide="ignore"):
            lp = np.log(p)
        mean = float(p @ h)
        std = float(np.sqrt(max(0.0, p @ (h - mean) ** 2)))
        return IntentEstimate(h.copy(), p, lp, self.active.copy(), mean, std,
                              refined_map(h, lp), credible_interval(h, p), self.nis,
                              self.n_windows, **extra)  # type: ignore[arg-type]

    def estimate(self) -> IntentEstimate:
        """The marginal's summaries, with the model confidence and the belief given
        beta = 1 (:attr:`IntentEstimate.given_model`).

        The belief given beta = 1 is that of the window just assimilated, before
        the stubborn mixing: the mixing provides for a change before the next
        window, and its uniform floor would pull every point estimate toward 0.5
        (by 0.0025 at w_HR = 0 with the defaults, which costs a matched run
        20 % of its integral torque).
        """
        with np.errstate(under="ignore"):
            one = np.exp(self._given_log - self._given_log.max())  # no underflow to 0/0
        given = self._summaries(one / one.sum())
        return self._summaries(self.posterior, confidence=self.confidence, given_model=given)
