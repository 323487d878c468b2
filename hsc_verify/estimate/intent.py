"""The intent filter: a grid Bayes filter over the human's path weight w_HR.

estimation.md, "Intent inference: a Bayes filter over w_HR (an inverse game)".
Hypotheses h on ``linspace(0, 1, n_hypotheses)`` (w_HL = 1 - h), a uniform
prior, and at each decision the likelihood of the window just measured
(:class:`~hsc_verify.estimate.window.WindowModel`: the game replayed for every
hypothesis). The posterior is kept in the log domain (gaps of 1e3-1e5 nats
are normal) and normalised with filterpy's ``discrete_bayes.normalize`` on the
exponentiated, shifted log posterior. Optional pruning (hypotheses more than
``prune_nats`` below the best are dropped and never return, so only with
``drift = 0``) and an optional reflecting drift between decisions.

Summaries (:class:`IntentEstimate`): posterior mean and standard deviation,
the MAP refined by a parabola through the log posterior at the best grid
point and its two neighbours, the equal-tailed 95 % credible interval, and the
NIS of the best hypothesis of the last window.

Why a grid: while both intents sit at their bound the likelihood is flat over
an interval of w_HR; a grid keeps the plateau (its mean is the sensible
estimate), a Gaussian filter would collapse onto one value.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..params import Weights
from .settings import IntentSettings
from .window import WindowModel, start_state

if TYPE_CHECKING:
    from .confidence import ConfidencePosterior

__all__ = [
    "POINT_KINDS",
    "GridPosterior",
    "IntentEstimate",
    "IntentFilter",
    "credible_interval",
    "refined_map",
    "reflecting_kernel",
]

#: The point estimates of w_HR (``estimation.point``).
POINT_KINDS: tuple[str, ...] = ("hybrid", "mean", "map")


def reflecting_kernel(n: int, drift: float) -> np.ndarray:
    """Transition matrix T (n, n) of a reflecting Gaussian random walk on the grid.

    Parameters
    ----------
    n
        Grid points on [0, 1] (spacing 1 / (n - 1)).
    drift
        Standard deviation of the step per decision, in w_HR units.

    Returns
    -------
    T with p_next = T @ p. Each grid point is a cell of one grid step; the
    walk reflects at the cells' outer edges (half a step beyond 0 and 1), by
    folding the Gaussian kernel back at both ends as often as needed. T is
    symmetric with unit column sums (doubly stochastic): mass is conserved, the
    uniform prior is stationary, and nothing wraps from one end to the other.
    """
    if n < 2:
        raise ValueError(f"n = {n}: must be >= 2")
    if not (np.isfinite(drift) and drift >= 0):
        raise ValueError(f"drift = {drift}: must be finite and >= 0")
    s = drift * (n - 1)  # in grid steps
    if s == 0:
        return np.eye(n)
    half = int(min(np.ceil(8.0 * s), 50 * n))
    m = np.arange(-half, half + 1)
    k = np.exp(-0.5 * (m / s) ** 2)
    k /= k.sum()
    J = np.arange(n)[:, None] + m[None, :]
    r = np.mod(J, 2 * n)
    Idx = np.where(r >= n, 2 * n - 1 - r, r)  # fold: -1 -> 0, n -> n - 1
    T = np.zeros((n, n))
    np.add.at(T, (Idx, np.broadcast_to(np.arange(n)[:, None], Idx.shape)),
              np.broadcast_to(k, Idx.shape))
    return T


def refined_map(h: np.ndarray, logpost: np.ndarray) -> float:
    """The MAP refined by a parabola through the log posterior at the three best points.

    The best grid point and its two neighbours (at an end, the three end
    points); the parabola's vertex, clipped to [0, 1]. The grid value is kept
    when a neighbour has no mass (-inf, pruned) or the three are not concave
    (a plateau).
    """
    n = h.size
    i = int(np.argmax(logpost))
    c = min(max(i, 1), n - 2)
    a, b, d = logpost[c - 1], logpost[c], logpost[c + 1]
    if not (np.isfinite(a) and np.isfinite(b) and np.isfinite(d)):
        return float(h[i])
    curv = a - 2.0 * b + d
    if not curv < 0:
        return float(h[i])
    step = (h[c + 1] - h[c - 1]) / 2.0
    return float(np.clip(h[c] + 0.5 * (a - d) / curv * step, 0.0, 1.0))


def credible_interval(h: np.ndarray, p: np.ndarray, level: float = 0.95
                      ) -> tuple[float, float]:
    """Equal-tailed credible interval of a grid posterior, interpolated.

    Each hypothesis' mass is spread uniformly over its cell of one grid step
    [h_i - step/2, h_i + step/2] (the cells of :func:`reflecting_kernel`, the
    end cells reaching half a step beyond 0 and 1), so the CDF is piecewise
    linear through (cell edges, cumulative sums); the bounds are its
    (1 - level)/2 and (1 + level)/2 quantiles, clipped to [0, 1]. A posterior
    on one grid point gives that point's cell shrunk to ``level`` (clipped at
    an end, so it still contains the end).
    """
    h = np.asarray(h, dtype=float)
    edges = np.concatenate([[1.5 * h[0] - 0.5 * h[1]], 0.5 * (h[1:] + h[:-1]),
                            [1.5 * h[-1] - 0.5 * h[-2]]])
    F = np.concatenate([[0.0], np.cumsum(p)])
    F /= F[-1]

    def quantile(q: float) -> float:
        k = int(np.searchsorted(F, q, side="left"))
        k = min(max(k, 1), F.size - 1)
        t = (q - F[k - 1]) / (F[k] - F[k - 1])
        return float(np.clip(edges[k - 1] + t * (edges[k] - edges[k - 1]), 0.0, 1.0))

    a = 0.5 * (1.0 - level)
    return quantile(a), quantile(1.0 - a)


@dataclass(frozen=True)
class IntentEstimate:
    """The belief about w_HR after a decision.

    Attributes
    ----------
    hypotheses
        (n,) grid of w_HR.
    posterior
        (n,) probabilities (0 for pruned hypotheses).
    log_posterior
        (n,) normalised log posterior, nats (-inf for pruned ones).
    active
        (n,) hypotheses still replayed (not pruned).
    mean, std
        Posterior mean and standard deviation of w_HR.
    map
        The refined MAP (:func:`refined_map`), in [0, 1].
    interval
        The equal-tailed 95 % credible interval (:func:`credible_interval`).
    nis
        Sum of squared residuals / sigma_tau^2 / samples of the last window's
        best hypothesis (about 1 when the model is consistent); NaN before
        the first window. Scored at the best grid hypothesis, or with
        ``estimation.refine_nis`` (and without ``estimation.confidence``) at
        the best w_HR refined between grid points (:meth:`IntentFilter.refined_best`).
    n_windows
        Windows assimilated so far.
    confidence
        The model confidence P(beta = 1 | data) (:mod:`hsc_verify.estimate.confidence`),
        or None without ``estimation.confidence``.
    given_model
        With ``estimation.confidence``: the belief over w_HR conditional on beta = 1
        (the model explains the driver), else None.
    """

    hypotheses: np.ndarray
    posterior: np.ndarray
    log_posterior: np.ndarray
    active: np.ndarray
    mean: float
    std: float
    map: float
    interval: tuple[float, float]
    nis: float
    n_windows: int
    #: The model confidence c = P(beta = 1 | data) with ``estimation.confidence``, else None.
    confidence: float | None = None
    #: The belief over w_HR given beta = 1 with ``estimation.confidence``, else None.
    given_model: IntentEstimate | None = None

    @property
    def grid_step(self) -> float:
        """Spacing of the hypotheses, 1 / (n - 1)."""
        return 1.0 / (self.hypotheses.size - 1)

    def point(self, kind: str = "hybrid") -> float:
        """The point estimate of ``estimation.point``.

        ``"mean"``; ``"map"`` (refined); ``"hybrid"``: the mean while the
        posterior's standard deviation exceeds the grid step, else the MAP.
        """
        if kind == "mean":
            return self.mean
        if kind == "map":
            return self.map
        if kind == "hybrid":
            return self.mean if self.std > self.grid_step else self.map
        raise ValueError(f"kind = {kind!r}: must be one of " + ", ".join(POINT_KINDS))


class GridPosterior:
    """The log-domain posterior over a grid of w_HR (the Bayes part alone).

    Parameters
    ----------
    n
        Grid points on [0, 1], both ends included.
    prune_nats
        Prune hypotheses this far below the best after each update, or None.
    drift
        Standard deviation of the reflecting random walk applied by
        :meth:`predict` (w_HR units per decision); pruning needs drift = 0.
    """

    def __init__(self, n: int, prune_nats: float | None = None, drift: float = 0.0) -> None:
        if n < 3:
            raise ValueError(f"n = {n}: must be >= 3")
        if prune_nats is not None and drift > 0:
            raise ValueError("pruning needs drift = 0 (pruned hypotheses never return)")
        self.h = np.linspace(0.0, 1.0, n)
        self.prune_nats = prune_nats
        self.drift = float(drift)
        self._T = reflecting_kernel(n, self.drift) if self.drift > 0 else None
        self.reset()

    def reset(self) -> None:
        """Back to the uniform prior, every hypothesis active."""
        n = self.h.size
        self.logpost = np.full(n, -np.log(n))
        self._p = np.full(n, 1.0 / n)
        self.active = np.ones(n, dtype=bool)
        self.nis = float("nan")
        self.n_windows = 0

    @property
    def posterior(self) -> np.ndarray:
        """(n,) normalised probabilities (a copy; equal to exp(logpost) to rounding)."""
        return self._p.copy()

    def predict(self) -> None:
        """Diffuse the belief by the drift kernel (a no-op when drift = 0)."""
        if self._T is None:
            return
        top = float(self.logpost.max())
        with np.errstate(under="ignore", divide="ignore"):
            p = self._T @ np.exp(self.logpost - top)
            self.logpost = np.log(p) + top
        self._normalise()

    def update(self, loglik: np.ndarray, n_samples: int | None = None,
               ssr_over_var: np.ndarray | None = None) -> None:
        """Assimilate the log-likelihoods (n_active,) of the active hypotheses.

        Parameters
        ----------
        loglik
            log p(window | h) of each active hypothesis (in grid order), nats.
        n_samples
            Samples of the window (for the NIS of the best hypothesis).
        ssr_over_var
            Sum of squared residuals / sigma^2 per active hypothesis; default
            -2 loglik.
        """
        loglik = np.asarray(loglik, dtype=float).reshape(-1)
        rows = np.flatnonzero(self.active)
        if loglik.size != rows.size:
            raise ValueError(f"{loglik.size} log-likelihoods for {rows.size} active hypotheses")
        if np.isnan(loglik).any() or np.isposinf(loglik).any():
            raise ValueError("log-likelihoods must not be NaN or +inf")
        self.logpost[rows] += loglik
        self._normalise()
        if n_samples:
            chi = -2.0 * loglik if ssr_over_var is None else np.asarray(ssr_over_var)
            self.nis = float(chi[int(np.argmax(loglik))] / n_samples)
        self.n_windows += 1
        if self.prune_nats is not None:
            keep = self.logpost >= self.logpost.max() - self.prune_nats
            self.active &= keep
            self.logpost[~self.active] = -np.inf
            self._normalise()

    def _normalise(self) -> None:
        top = float(self.logpost.max())
        if not np.isfinite(top):
            raise ValueError("every hypothesis has zero likelihood")
        with np.errstate(under="ignore"):
            p = np.exp(self.logpost - top)
        total = float(p.sum())
        # imported on first use: importing filterpy imports scipy.stats (0.5 s of a
        # command's start, issue 25)
        from filterpy.discrete_bayes import normalize

        self._p = normalize(p)  # filterpy discrete_bayes (in place)
        self.logpost = self.logpost - (top + np.log(total))

    def estimate(self) -> IntentEstimate:
        """The summaries of the current belief."""
        h, lp, p = self.h, self.logpost, self.posterior
        mean = float(p @ h)
        std = float(np.sqrt(max(0.0, p @ (h - mean) ** 2)))
        return IntentEstimate(h.copy(), p, lp.copy(), self.active.copy(), mean, std,
                              refined_map(h, lp), credible_interval(h, p), self.nis,
                              self.n_windows)


class IntentFilter:
    """The intent filter of estimation.md: window replay + grid posterior.

    Parameters
    ----------
    model
        The window model of the mode.
    settings
        Grid size, pruning, drift, the automation-game setting, the point
        estimate and sigma_tau.
    retire
        With model confidence, stop replaying a hypothesis within a window
        once its exact likelihood can no longer matter (:meth:`_retired_sums`;
        the posterior is the same to rounding). False replays every
        hypothesis to the end (the reference of the tests).

    Notes
    -----
    At each decision call :meth:`update` with the window just measured; the
    drift (if any) is applied before every window but the first.
    """

    def __init__(self, model: WindowModel, settings: IntentSettings,
                 retire: bool = True) -> None:
        self.model = model
        self.settings = settings
        self.retire = bool(retire)
        self._best_rate = 0.0
        self.n_recaps = 0  # windows whose guessed caps failed (a diagnostic)
        self.grid: GridPosterior | ConfidencePosterior
        if settings.confidence:  # hypotheses (w_HR, beta): estimation.md, model confidence
            from .confidence import ConfidencePosterior

            self.grid = ConfidencePosterior(settings.n_hypotheses, settings.confidence_levels,
                                            settings.stubborn, settings.drift)
        else:
            self.grid = GridPosterior(settings.n_hypotheses, settings.prune_nats,
                                      settings.drift)

    @property
    def hypotheses(self) -> np.ndarray:
        """(n,) the grid of w_HR."""
        return self.grid.h

    def reset(self) -> None:
        """Back to the uniform prior."""
        self.grid.reset()
        self._best_rate = 0.0

    def estimate(self) -> IntentEstimate:
        """The summaries of the current belief (the prior before any window)."""
        return self.grid.estimate()

    def point(self) -> float:
        """The current point estimate of ``settings.point`` (prior mean 0.5 at first)."""
        return self.estimate().point(self.settings.point)

    def update(self, x_hat: np.ndarray, tau0: float, SG: np.ndarray, tau_meas: np.ndarray,
               w_A: Weights, u_A: np.ndarray | None = None) -> IntentEstimate:
        """Assimilate one window.

        Parameters
        ----------
        x_hat
            (8,) state estimate at the window's start (its twist is replaced
            by ``tau0 / K_T``).
        tau0
            Torque-sensor reading at the window's start, N m.
        SG
            (n, 2 N_c) path terms of the window's n updates.
        tau_meas
            (n * steps_per_update,) tau_T readings after each plant step, N m.
        w_A
            The automation's weights during the window.
        u_A
            The automation's applied moves (n,), rad; used (and required) when
            ``settings.automation_game == "belief"``, ignored otherwise.
        """
        belief = self.settings.automation_game == "belief"
        if belief and u_A is None:
            raise ValueError("automation_game = 'belief' needs the applied moves u_A")
        if self.grid.n_windows > 0:
            self.grid.predict()
        rows = np.flatnonzero(self.grid.active)
        x0 = start_state(x_hat, tau0, self.model.K_T)
        sig = self.settings.sigma_tau
        u = u_A if belief else None
        if self.retire and self.settings.confidence:
            ssr = self._retired_sums(x0, SG, tau_meas, w_A, u)
        else:
            ssr, _ = self.model.sums(x0, SG, tau_meas, w_A, self.grid.h[rows], u)
        ll = -ssr / (2.0 * sig**2)
        n = np.asarray(tau_meas).size
        self.grid.update(ll, n, ssr / sig**2)
        if self.settings.refine_nis and not self.settings.confidence:
            best = float(self.grid.h[rows[int(np.argmin(ssr))]])
            _, ssr_ref = self.refined_best(x0, SG, tau_meas, w_A, best, u_A if belief else None)
            self.grid.nis = ssr_ref / sig**2 / n
        return self.grid.estimate()

    def _retired_sums(self, x0: np.ndarray, SG: np.ndarray, tau_meas: np.ndarray,
                      w_A: Weights, u_A: np.ndarray | None) -> np.ndarray:
        """The confidence filter's sums of squares, hypotheses retired where their
        exact value cannot matter (:meth:`ConfidencePosterior.caps`), N^2 m^2.

        The caps need the exact sum of one hypothesis: that most probable
        given beta = 1 before the window, whose sum is guessed (at most
        ``max(4, 2 r) n`` for a window of n samples, r the last window's best
        sum per sample over sigma^2) and checked after the replay. When it
        holds, the caps were at least the exact caps (they fall as that sum
        falls); when not (counted in :attr:`n_recaps`), the caps are
        recomputed from the best row replayed to the end (the candidate,
        replayed alone, if every row was retired), and the retired rows whose
        partial sums do not reach them are replayed again. Either way the
        posterior is that of every hypothesis replayed to the end, up to the
        rounding of the batched products (whose groups of rows change).
        """
        grid, model = self.grid, self.model
        sig2 = self.settings.sigma_tau ** 2
        n = np.asarray(tau_meas).size
        one = grid.logpost[grid.beta == 1.0][0]
        c = int(np.argmax(one))
        guess = max(4.0, 2.0 * self._best_rate) * n
        cap = grid.caps(c, guess, n) * sig2
        ssr, done = model.sums(x0, SG, tau_meas, w_A, grid.h, u_A, cap)
        chi = ssr / sig2
        if not (done[c] and chi[c] <= guess):
            self.n_recaps += 1
            full = np.flatnonzero(done)
            if full.size:
                r = int(full[np.argmax(one[full] - 0.5 * chi[full])])
            else:  # every row retired: replay the candidate to the end
                r = c
                ssr[c:c + 1], done[c:c + 1] = model.sums(x0, SG, tau_meas, w_A,
                                                         grid.h[c:c + 1], u_A)
                chi[c] = ssr[c] / sig2
            cap = grid.caps(r, float(chi[r]), n) * sig2
            again = np.flatnonzero(~done & (ssr <= cap))
            if again.size:
                ssr[again], done[again] = model.sums(x0, SG, tau_meas, w_A, grid.h[again],
                                                     u_A, cap[again])
        self._best_rate = float(np.min(ssr[done])) / sig2 / n
        return ssr

    def refined_best(self, x0: np.ndarray, SG: np.ndarray, tau_meas: np.ndarray, w_A: Weights,
                     best: float, u_A: np.ndarray | None = None) -> tuple[float, float]:
        """The window's best w_HR refined between grid points, and its squared residuals.

        The window is replayed at the best grid hypothesis and its two grid
        neighbours (at an end, the three end points; pruned ones too: these
        replays do not touch the posterior), and a parabola through their
        -sum of squared residuals gives the vertex (:func:`refined_map`). The
        predicted trace is piecewise affine in w_HR (the equilibria are affine
        in it while the active sets hold), so the residuals are piecewise
        quadratic and the vertex is the window's least-squares w_HR when the
        three share their active sets. Its trace is then interpolated from
        the two grid points around it when it lies between the three and
        their replays' moves and traces are affine in w_HR to rounding (1e-11
        of their largest value), and replayed at the vertex otherwise. Returns
        the point with the smallest sum (the vertex, or a grid point when the
        vertex did worse): w_HR and N^2 m^2. Cost: one replay of three rows per
        decision, rarely two (measured: a 9 s infer run 0.04 -> 0.07 s).

        Parameters
        ----------
        x0
            (8,) the window's start state (:func:`~hsc_verify.estimate.window.start_state`).
        SG, tau_meas, w_A, u_A
            As for :meth:`update` (``u_A`` only with ``automation_game = "belief"``).
        best
            The window's best grid hypothesis.
        """
        h = self.grid.h
        i = int(np.clip(np.searchsorted(h, best), 1, h.size - 2))
        pts = h[i - 1:i + 2]
        meas = np.asarray(tau_meas, dtype=float).reshape(-1)
        rep = self.model.replay(x0, SG, w_A, pts, u_A)
        tau, mv = rep.tau_T, rep.moves
        ssr = np.einsum("ij,ij->i", tau - meas, tau - meas)
        w = refined_map(pts, -ssr / (2.0 * self.settings.sigma_tau**2))
        if w not in pts:
            def affine(a: np.ndarray) -> bool:
                return bool(np.abs(a[1] - 0.5 * (a[0] + a[2])).max()
                            <= 1e-11 * max(1.0, float(np.abs(a).max())))

            if pts[0] <= w <= pts[2] and affine(tau) and affine(mv):
                k = 0 if w < pts[1] else 1
                t = (w - pts[k]) / (pts[k + 1] - pts[k])
                r_w = (1.0 - t) * tau[k] + t * tau[k + 1] - meas
                s_w = float(r_w @ r_w)
            else:
                s_w = float(self.model.loglik(x0, SG, meas, w_A, np.array([w]),
                                              self.settings.sigma_tau, u_A)[1][0])
            pts, ssr = np.append(pts, w), np.append(ssr, s_w)
        j = int(np.argmin(ssr))
        return float(pts[j]), float(ssr[j])
