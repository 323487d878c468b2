"""The automation's observer in the closed loop (estimation.md): sensors + Kalman filter.

:class:`KalmanObserver` implements :class:`hsc_verify.sim.observer.Observer`:
at every plant step it measures the true state with the seeded
:class:`~hsc_verify.estimate.sensors.Sensors` and runs the Kalman filter of
:class:`~hsc_verify.estimate.state.StateFilter` on the augmented model
(x, theta_H), its own theta_A a known input.

The fast path. The filter's covariance and gain sequence P_k, K_k do not
depend on the readings, so :class:`GainSchedule` computes them once per model
with filterpy's ``KalmanFilter`` (fed zeros) and the run applies only the
estimate's recursion, per plant step

    z_k = (I - K_k H) (F z_{k-1} + B u_k) + K_k m_k  =  A_k z_{k-1} + C_k u_k + K_k m_k,

with the products C_k u and K_k m of a whole block of held intents done as
one batched product and only A_k z_{k-1} sequential; the innovations, NIS and
NEES are computed in one batch over the steps observed since the last
:meth:`KalmanObserver.trace`. It equals the filterpy filter to rounding (the
tests check 1e-12). The schedule is built once per Setup and settings (about
0.15 s and 13 MB for a 9 s run) and shared by every observer built from it.

Freezing. P_k converges slowly here (the filter's slowest error mode has
|lambda| ~ 0.9995 per 2 ms step: measured with the defaults, the threshold
below is reached after 19 223, 19 165 and 22 259 plant steps, 38-45 s, in the
neutral, assistive and active-safety modes); the
schedule is computed for the steps a run needs, and a run longer than the
convergence reuses the last gain: the schedule stops (is *frozen*) at the
first step where both K_k and the prior covariance P_k^- equal the steady
state of the DARE (:meth:`~hsc_verify.estimate.state.AugmentedModel.steady_state`)
to :data:`FREEZE_RTOL` relative (max norm; the DARE itself is accurate to
~1e-12). A 9 s run (4500 steps) never freezes. With theta_H's jumps
(``estimation.theta_H_model = "jump"``) the gain is periodic: the test is made
at the jump steps against the lifted model's steady state, the schedule keeps
one more period, and later steps repeat that last period.

Units: those of the augmented state (rad, rad/s, m/s, m) and of the sensors.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..config import Config
from ..plant.linear import NX, STATES
from ..sim.observer import ObserverTrace
from .sensors import NZ, Sensors
from .settings import FilterSettings, SensorSettings
from .state import NA, AugmentedModel, initial_covariance

__all__ = ["FREEZE_RTOL", "GainSchedule", "KalmanObserver", "make_observer", "scaled_inverse"]

#: Relative distance (max norm) of K_k and P_k^- to the DARE steady state at
#: which the gain schedule is frozen.
FREEZE_RTOL = 1e-11


@dataclass(frozen=True, eq=False)
class GainSchedule:
    """The data-independent gains and covariances of the filter, steps 1..n.

    Attributes
    ----------
    A, C, K
        (n, 9, 9) (I - K_k H) F, (n, 9, 2) (I - K_k H) B and (n, 9, 6) K_k.
    P
        (n, 9, 9) posterior covariances P_k.
    P_inv, S_inv
        (n, 9, 9) inverses of P_k and (n, 6, 6) of the innovation covariances S_k.
    frozen
        True when the schedule stopped at convergence: a step k > n uses step
        n - period + (k - n + period) mod period (step n when period = 1).
    period
        The period of the gains (the model's jump period; 1 without jumps).
    """

    A: np.ndarray
    C: np.ndarray
    K: np.ndarray
    P: np.ndarray
    P_inv: np.ndarray
    S_inv: np.ndarray
    frozen: bool
    period: int = 1

    @property
    def n(self) -> int:
        """Steps stored."""
        return self.K.shape[0]

    @classmethod
    def compute(cls, model: AugmentedModel, p0: float | np.ndarray, n_steps: int,
                rtol: float = FREEZE_RTOL) -> GainSchedule:
        """Run filterpy's ``KalmanFilter`` on zeros for ``n_steps`` steps (or to convergence).

        Parameters
        ----------
        model
            The discrete augmented model (its ``Q_at(k)`` at step k).
        p0
            Initial covariance P0 = p0 I, or its (9,) diagonal.
        n_steps
            Steps a run needs (>= 1).
        rtol
            Freeze once K_k and P_k^- are this close to the DARE steady state.
        """
        from filterpy.kalman import KalmanFilter  # here: it imports scipy.stats (issue 25)

        kf = KalmanFilter(dim_x=NA, dim_z=NZ, dim_u=2)
        kf.F, kf.B, kf.H = model.F.copy(), model.B.copy(), model.H.copy()
        kf.Q, kf.R = model.Q.copy(), model.R.copy()
        kf.x, kf.P = np.zeros(NA), initial_covariance(p0)
        K_ss, P_ss = model.steady_state()
        kscale, pscale = np.abs(K_ss).max(), np.abs(P_ss).max()
        n, per = int(n_steps), model.period
        K, P, S = np.empty((n, NA, NZ)), np.empty((n, NA, NA)), np.empty((n, NZ, NZ))
        z, u = np.zeros(NZ), np.zeros(2)
        frozen = False
        stop = -1  # the last step to keep once converged (a whole period after it)
        for k in range(n):
            if model.jumps:
                kf.Q = model.Q_at(k)
            kf.predict(u=u)
            prior = kf.P.copy()
            kf.update(z)
            K[k], P[k], S[k] = kf.K, kf.P, kf.S
            if (stop < 0 and k % per == 0 and np.abs(K[k] - K_ss).max() <= rtol * kscale
                    and np.abs(prior - P_ss).max() <= rtol * pscale):
                stop = k + per - 1
            if k == stop:
                K, P, S, frozen = K[:k + 1], P[:k + 1], S[:k + 1], True
                break
        IKH = np.eye(NA)[None] - K @ model.H
        return cls(IKH @ model.F, IKH @ model.B, K, P, scaled_inverse(P), np.linalg.inv(S),
                   frozen, per)

    def rows(self, k0: int, k1: int) -> slice | np.ndarray:
        """Index of the schedule for plant steps k0+1..k1: a slice, or (once the
        steps pass a frozen schedule's end) indices repeating its last period."""
        if k1 <= self.n:
            return slice(k0, k1)
        if not self.frozen:
            raise ValueError(f"the schedule holds {self.n} steps, step {k1} was asked")
        k, base = np.arange(k0, k1), self.n - self.period
        return np.where(k < self.n, k, base + (k - base) % self.period)


def scaled_inverse(P: np.ndarray) -> np.ndarray:
    """Inverses of symmetric positive definite matrices P (..., n, n), computed on their
    correlation matrices: P^-1 = D^-1 C^-1 D^-1, D = diag(sqrt(P_ii)), C = D^-1 P D^-1.

    The augmented state's variances span ~12 decades (theta_H's first move against the
    twist the torque sensor measures), which inverting C instead of P takes out of the
    condition number (measured: 2.5e11 -> 2.7e7 with the defaults).
    """
    d = np.sqrt(np.diagonal(P, axis1=-2, axis2=-1))
    outer = d[..., :, None] * d[..., None, :]
    return np.linalg.inv(P / outer) / outer


def gain_schedule(model: AugmentedModel, p0: float | np.ndarray, n_steps: int
                  ) -> GainSchedule:
    """The :class:`GainSchedule` of (model, P0) for n_steps, computed once and kept on the
    model (P0 = p0 I, or diag(p0) for a (9,) diagonal)."""
    per = model.schedules
    key = tuple(float(v) for v in np.diag(initial_covariance(p0)))
    for (p, n), sched in per.items():
        if p == key and (n >= n_steps or sched.frozen):
            return sched
    sched = GainSchedule.compute(model, p0, n_steps)
    per[(key, int(n_steps))] = sched
    return sched


class KalmanObserver:
    """The automation's sensors and Kalman filter, stepped block by block by the engine.

    Implements :class:`hsc_verify.sim.observer.Observer`.

    Parameters
    ----------
    model
        The discrete augmented model (:meth:`AugmentedModel.from_setup`).
    sensors
        Noise levels, on/off and seed of the sensors.
    p0
        Initial covariance P0 = p0 I, or its (9,) diagonal (``estimation.p0``,
        ``estimation.p0_theta_H``: :attr:`FilterSettings.P0`).
    seed
        Seed of the sensor noise (default ``sensors.seed``); every
        :meth:`reset` restarts the stream, so a reused observer repeats a run.

    Notes
    -----
    The initial estimate is the true initial state (estimation.md: the run
    starts at rest) and theta_H-hat = 0.
    """

    def __init__(self, model: AugmentedModel, sensors: SensorSettings,
                 p0: float | np.ndarray = 1e-4, seed: int | None = None) -> None:
        self.model = model
        self.p0 = np.diag(initial_covariance(p0))
        self.sensors = Sensors(sensors, float(model.H[0, STATES.index("theta_SW")]))
        self.seed = sensors.seed if seed is None else int(seed)
        self._FT, self._BT, self._HT = model.F.T.copy(), model.B.T.copy(), model.H.T.copy()
        self._schedule: GainSchedule | None = None
        self._z = np.zeros(NA)
        self._k = 0

    @classmethod
    def from_setup(cls, setup: Any, cfg: Config | None = None,
                   seed: int | None = None) -> KalmanObserver:
        """The observer of a closed-loop ``Setup`` (its ``cfg`` unless ``cfg`` is given)."""
        cfg = setup.cfg if cfg is None else cfg
        sensors, noise = SensorSettings.from_config(cfg), FilterSettings.from_config(cfg)
        # the model and its gain schedule are built once per Setup and settings
        key = ("augmented_model", dataclasses.replace(sensors, seed=0, noise=True), noise)
        model = setup.derived(key, lambda: AugmentedModel.build(
            setup.plant, setup.mpc.sim_dt, sensors, noise, setup.mpc.steps_per_update))
        return cls(model, sensors, noise.P0, seed)

    # --------------------------------------------------------------- protocol
    def reset(self, x0: np.ndarray, n_steps: int) -> None:
        """Start a run of n_steps plant steps at the true initial state x0 (NX,)."""
        n = int(n_steps)
        self._schedule = gain_schedule(self.model, self.p0, n)
        self.sensors.reset(self.seed)
        self._z = np.zeros(NA)
        self._z[:NX] = np.asarray(x0, dtype=float).reshape(NX)
        self._k = self._done = 0
        self._Z = np.full((n, NA), np.nan)
        self._zprev = np.full((n, NA), np.nan)
        self._truth = np.full((n, NA), np.nan)
        self._u = np.full((n, 2), np.nan)
        self._meas = np.full((n, NZ), np.nan)
        self._nees = np.full(n, np.nan)
        self._nis = np.full(n, np.nan)

    @property
    def x_hat(self) -> np.ndarray:
        """The current plant-state estimate (NX,) (a copy)."""
        return self._z[:NX].copy()

    @property
    def z_hat(self) -> np.ndarray:
        """The current augmented estimate [x-hat, theta_H-hat] (9,) (a copy)."""
        return self._z.copy()

    @property
    def k(self) -> int:
        """Plant steps observed so far."""
        return self._k

    def observe(self, xs: np.ndarray, u: np.ndarray) -> None:
        """Measure and filter n plant steps with intents u = [theta_H, theta_A] held.

        Parameters
        ----------
        xs
            (n, NX) true states after each step.
        u
            [theta_H, theta_A], rad: theta_A is the filter's known input,
            theta_H the truth of the NEES only.
        """
        sched = self._schedule
        if sched is None:
            raise RuntimeError("call reset() before observe()")
        xs = np.asarray(xs, dtype=float).reshape(-1, NX)
        n, k0 = xs.shape[0], self._k
        k1 = k0 + n
        idx = sched.rows(k0, k1)
        m = self.sensors.measure(xs)                          # (n, 6)
        uk = np.array([u[1], 0.0])                            # [theta_A, tau_V]
        Z = self._Z[k0:k1]
        # C_k u + K_k m_k of the whole block at once; only A_k z_{k-1} is sequential
        np.matmul(sched.K[idx], m[:, :, None], out=Z[:, :, None])
        Z += sched.C[idx] @ uk
        A = sched.A[idx]
        z = self._z
        for i in range(n):
            z = Z[i] = A[i] @ z + Z[i]
        self._zprev[k0:k1] = np.concatenate([self._z[None], Z[:-1]])
        self._truth[k0:k1, :NX] = xs
        self._truth[k0:k1, NX] = float(u[0])
        self._u[k0:k1] = uk
        self._meas[k0:k1] = m
        self._z = Z[-1].copy()
        self._k = k1

    def _statistics(self) -> None:
        """NIS and NEES of the steps observed since the last call, batched."""
        a, b = self._done, self._k
        if b <= a:
            return
        sched = self._schedule
        assert sched is not None
        idx = sched.rows(a, b)
        # innovations of the prior predictions F z_{k-1} + B u
        nu = self._meas[a:b] - (self._zprev[a:b] @ self._FT + self._u[a:b] @ self._BT) @ self._HT
        self._nis[a:b] = (nu[:, None, :] @ (sched.S_inv[idx] @ nu[:, :, None]))[:, 0, 0]
        e = self._Z[a:b] - self._truth[a:b]
        self._nees[a:b] = (e[:, None, :] @ (sched.P_inv[idx] @ e[:, :, None]))[:, 0, 0]
        self._done = b

    def trace(self) -> ObserverTrace:
        """The records (views of full-length arrays; NaN where not yet observed)."""
        self._statistics()
        return ObserverTrace(self._Z[:, :NX], self._Z[:, NX], self._nees, self._nis,
                             self._meas[:, 0])


def make_observer(setup: Any, cfg: Config | None = None,
                  seed: int | None = None) -> KalmanObserver | None:
    """The automation's observer when ``estimation.enabled``, else None.

    Parameters
    ----------
    setup
        The mode's :class:`~hsc_verify.sim.setup.Setup`.
    cfg
        Configuration (default ``setup.cfg``): ``estimation.enabled``, the
        sensors and the filter's noise.
    seed
        Sensor-noise seed overriding ``sensors.seed`` (a run-level seed).
    """
    cfg = setup.cfg if cfg is None else cfg
    if not cfg["estimation.enabled"]:
        return None
    return KalmanObserver.from_setup(setup, cfg, seed)
