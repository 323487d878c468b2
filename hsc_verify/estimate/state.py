"""The state and intent-angle filter (estimation.md, "State and intent-angle filter").

The plant of model.md augmented with the human's applied intent angle theta_H:
z = [theta_SW, omega_SW, theta_S, omega_S, v_y, r, psi, y, theta_H] (9
states; theta_H enters the column exactly as the input theta_H), the
automation's own theta_A (and the road torque tau_V, 0 by default) known
inputs. Discretised exactly (ZOH) at the plant step ``mpc.sim_dt``; the
white process noise Q_d by Van Loan's matrix exponential.

theta_H's process model (``estimation.theta_H_model``). ``"random_walk"``
(estimation.md's): white noise of intensity q_theta_H on theta_H' at every
plant step. ``"jump"`` (the default): theta_H is the human's MPC move, held
between game updates; at the first plant step of each update (step k = j p,
j >= 1, p = ``mpc.steps_per_update``) it jumps by a zero-mean jump of
variance s^2 = q_theta_H p dt (q_theta_H keeps its meaning, the equivalent
random-walk intensity E[jump^2] / mpc.dt), applied before that step as the
new move is: Q_k = Q_d + s^2 F e e' F' (e the theta_H axis) at those steps,
Q_d elsewhere. The first move (update 0) is the initial covariance's
(``estimation.p0_theta_H``). The filter's gain is then periodic with period
p; its steady state is that of the lifted model over one update period
(:meth:`AugmentedModel.lifted`), a DARE with correlated noise.

The filter is filterpy's ``KalmanFilter``; its steady-state gain is computed
independently from the discrete algebraic Riccati equation (scipy), and a
filterpy ``UnscentedKalmanFilter`` on the same model is a second
implementation of the filter algebra (:func:`unscented_twin`).

Units: angles rad, rates rad/s, v_y m/s, y m, tau_T N m.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.linalg import expm, solve_discrete_are

from ..plant.discrete import zoh
from ..plant.linear import INPUTS, NX, STATES, LinearPlant
from .sensors import NZ, measurement_matrix, noise_covariance
from .settings import FilterSettings, SensorSettings

if TYPE_CHECKING:
    from filterpy.kalman import UnscentedKalmanFilter

# filterpy and scipy.stats are imported where used: importing either imports
# scipy.stats (0.5 s of every command's start, issue 25)

__all__ = [
    "AUG_STATES",
    "NA",
    "AugmentedModel",
    "StateFilter",
    "augmented_continuous",
    "chi2_band",
    "initial_covariance",
    "noise_input",
    "unscented_twin",
    "van_loan",
]

#: The augmented state's names: the plant state, then the human's intent angle.
AUG_STATES: tuple[str, ...] = (*STATES, "theta_H")
#: Number of augmented states.
NA: int = len(AUG_STATES)
_IH, _IA, _IV = (INPUTS.index(n) for n in ("theta_H", "theta_A", "tau_V"))


def augmented_continuous(plant: LinearPlant) -> tuple[np.ndarray, np.ndarray]:
    """Continuous (A_z (9, 9), B_z (9, 2)) of the augmented model.

    theta_H' = 0 (plus the random walk's noise), and it drives the column
    through the plant's own theta_H column of B; the known inputs are
    [theta_A (rad), tau_V (N m)].
    """
    Az = np.zeros((NA, NA))
    Az[:NX, :NX] = plant.A
    Az[:NX, NX] = plant.B[:, _IH]
    Bz = np.zeros((NA, 2))
    Bz[:NX, 0] = plant.B[:, _IA]
    Bz[:NX, 1] = plant.B[:, _IV]
    return Az, Bz


def noise_input(settings: FilterSettings) -> tuple[np.ndarray, np.ndarray]:
    """(G (9, 3), Q_c (3, 3)): white noise on omega_SW', omega_S' and theta_H'.

    Q_c = diag(q_column, q_column, q_theta_H) (rad^2/s^3, rad^2/s^3, rad^2/s).
    """
    G = np.zeros((NA, 3))
    G[STATES.index("omega_SW"), 0] = 1.0
    G[STATES.index("omega_S"), 1] = 1.0
    G[NA - 1, 2] = 1.0
    Qc = np.diag([settings.q_column, settings.q_column, settings.q_theta_H])
    return G, Qc


def van_loan(A: np.ndarray, W: np.ndarray, dt: float) -> np.ndarray:
    """Q_d = int_0^dt e^{A s} W e^{A' s} ds exactly, by Van Loan's block exponential.

    Parameters
    ----------
    A
        Continuous state matrix (n, n).
    W
        Continuous noise intensity G Q_c G' (n, n), symmetric.
    dt
        Step, s.
    """
    n = A.shape[0]
    C = np.zeros((2 * n, 2 * n))
    C[:n, :n] = -A
    C[:n, n:] = W
    C[n:, n:] = A.T
    E = expm(C * dt)
    Qd = E[n:, n:].T @ E[:n, n:]
    return 0.5 * (Qd + Qd.T)


@dataclass(frozen=True, eq=False)
class AugmentedModel:
    """The discrete augmented model z_{k+1} = F z_k + B u_k + w_k, m_k = H z_k + v_k.

    Attributes
    ----------
    F
        (9, 9) ZOH state transition over one plant step.
    B
        (9, 2) ZOH response to the known inputs [theta_A (rad), tau_V (N m)].
    H
        (6, 9) measurement matrix (:func:`~hsc_verify.estimate.sensors.measurement_matrix`).
    Q
        (9, 9) white process-noise covariance Q_d of every plant step (Van Loan).
    R
        (6, 6) measurement-noise covariance diag(sigma^2).
    dt
        The plant step, s.
    Q_jump
        (9, 9) covariance s^2 F e e' F' of theta_H's jump, added at the jump
        steps (``theta_H_model = "jump"``), or None (random walk: Q every step).
    period
        Plant steps between jumps (``mpc.steps_per_update``); 1 without jumps.
    """

    F: np.ndarray
    B: np.ndarray
    H: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    dt: float
    Q_jump: np.ndarray | None = None
    period: int = 1
    #: Gain schedules computed for this model, by (p0, n_steps) (see
    #: :func:`hsc_verify.estimate.observer.gain_schedule`); not part of its value.
    schedules: dict = field(default_factory=dict, repr=False, compare=False)

    @classmethod
    def build(cls, plant: LinearPlant, dt: float, sensors: SensorSettings,
              noise: FilterSettings, period: int = 1) -> AugmentedModel:
        """The model of one mode's plant at plant step ``dt`` (s).

        ``period``: plant steps per game update (``mpc.steps_per_update``), the
        spacing of theta_H's jumps when ``noise.theta_H_model == "jump"``.
        """
        Az, Bz = augmented_continuous(plant)
        F, B = zoh(Az, Bz, dt)
        G, Qc = noise_input(noise)
        jump = noise.theta_H_model == "jump"
        if jump:
            Qc[2, 2] = 0.0  # theta_H moves only at the jumps
        Q = van_loan(Az, G @ Qc @ G.T, dt)
        Qj = None
        if jump:
            Fe = F[:, NA - 1]
            Qj = noise.q_theta_H * int(period) * float(dt) * np.outer(Fe, Fe)
        return cls(F, B, measurement_matrix(plant.params.K_T, NA), Q,
                   noise_covariance(sensors), float(dt), Qj, int(period) if jump else 1)

    @classmethod
    def from_setup(cls, setup: Any) -> AugmentedModel:
        """From a closed-loop ``Setup`` (``plant``, ``mpc.sim_dt``,
        ``mpc.steps_per_update`` and ``cfg``, like :class:`hsc_verify.sim.setup.Setup`)
        with the configured sensors and noise."""
        return cls.build(setup.plant, setup.mpc.sim_dt, SensorSettings.from_config(setup.cfg),
                         FilterSettings.from_config(setup.cfg), setup.mpc.steps_per_update)

    @property
    def jumps(self) -> bool:
        """True when theta_H jumps every ``period`` steps (Q_jump is set)."""
        return self.Q_jump is not None

    def Q_at(self, k: int) -> np.ndarray:
        """The process noise of predict step k (0-based: the step producing z_k).

        Q + Q_jump at the jump steps k = j period, j >= 1 (the first move is
        the initial covariance's), Q elsewhere.
        """
        if self.Q_jump is not None and k > 0 and k % self.period == 0:
            return self.Q + self.Q_jump
        return self.Q

    def lifted(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The model over one jump period p, from a jump step's prior to the next's.

        With z_0 the state at a jump step and w_l the noise of predict l
        (covariance Q, Q + Q_jump at l = p), the p readings m_i = H z_i + v_i
        (i = 0..p-1) and the next jump step's state are
        y = H_L z_0 + n_y, z_p = F_L z_0 + n_x, F_L = F^p, H_L = [H; H F; ...;
        H F^(p-1)], n_x = sum_l F^(p-l) w_l, n_y,i = H sum_(l<=i) F^(i-l) w_l + v_i.

        Returns
        -------
        F_L, H_L, Q_L, R_L, S
            (9, 9), (6p, 9), Cov(n_x) (9, 9), Cov(n_y) (6p, 6p) and
            Cov(n_x, n_y) (9, 6p): the Kalman predictor of this model gives
            the jump steps' priors of the step-by-step filter exactly.
        """
        p, F, H = self.period, self.F, self.H
        nz = H.shape[0]
        Fp = [np.eye(NA)]
        for _ in range(p):
            Fp.append(F @ Fp[-1])
        nw = NA * p + nz * p
        Mx, My = np.zeros((NA, nw)), np.zeros((nz * p, nw))
        cov = np.zeros((nw, nw))
        for l in range(1, p + 1):
            c = slice(NA * (l - 1), NA * l)
            Mx[:, c] = Fp[p - l]
            for i in range(l, p):
                My[nz * i:nz * (i + 1), c] = H @ Fp[i - l]
            cov[c, c] = self.Q_at(p) if l == p else self.Q
        for i in range(p):
            c = slice(NA * p + nz * i, NA * p + nz * (i + 1))
            My[nz * i:nz * (i + 1), c] = np.eye(nz)
            cov[c, c] = self.R
        H_L = np.vstack([H @ Fp[i] for i in range(p)])
        Q_L, R_L = Mx @ cov @ Mx.T, My @ cov @ My.T
        return Fp[p], H_L, 0.5 * (Q_L + Q_L.T), 0.5 * (R_L + R_L.T), Mx @ cov @ My.T

    def dare_problem(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(A, C, W, V) of the filter DARE without cross-covariance whose solution is
        the steady prior P of :meth:`steady_state`.

        Without jumps (F, H, Q, R). With jumps the lifted model (:meth:`lifted`)
        with its cross-covariance removed: A = F_L - S R_L^-1 H_L,
        W = Q_L - S R_L^-1 S' (the standard decorrelation), C = H_L, V = R_L.
        """
        if not self.jumps:
            return self.F, self.H, self.Q, self.R
        F_L, H_L, Q_L, R_L, S = self.lifted()
        G = np.linalg.solve(R_L, S.T).T  # S R_L^-1
        W = Q_L - G @ S.T
        return F_L - G @ H_L, H_L, 0.5 * (W + W.T), R_L

    def steady_state(self) -> tuple[np.ndarray, np.ndarray]:
        """(K (9, 6), P (9, 9)): the steady-state filter gain and prior covariance.

        P solves the filter DARE P = F P F' - F P H' (H P H' + R)^-1 H P F' + Q
        (scipy's ``solve_discrete_are`` on the dual pair (F', H')), and
        K = P H' (H P H' + R)^-1 is the gain of x+ = x- + K (m - H x-). With
        jumps, the gain is periodic: P is the prior at a jump step, the DARE of
        the lifted model (:meth:`lifted`, with its cross-covariance S), and K
        that step's gain (:meth:`phase_gains` gives the other steps').
        """
        if self.jumps:
            F_L, H_L, Q_L, R_L, S_L = self.lifted()
            P = solve_discrete_are(F_L.T, H_L.T, Q_L, R_L, s=S_L)
        else:
            P = solve_discrete_are(self.F.T, self.H.T, self.Q, self.R)
        P = 0.5 * (P + P.T)
        S = self.H @ P @ self.H.T + self.R
        K = np.linalg.solve(S, self.H @ P).T
        return K, P

    def phase_gains(self) -> tuple[np.ndarray, np.ndarray]:
        """(K (p, 9, 6), P (p, 9, 9)): the periodic steady state's gains and priors at
        the p steps of a period, from the jump step's (:meth:`steady_state`) on."""
        _, P = self.steady_state()
        p, H, R = self.period, self.H, self.R
        Ks, Ps = np.empty((p, NA, H.shape[0])), np.empty((p, NA, NA))
        eye = np.eye(NA)
        for i in range(p):
            Ps[i] = P
            Ks[i] = np.linalg.solve(H @ P @ H.T + R, H @ P).T
            IKH = eye - Ks[i] @ H
            P = IKH @ P @ IKH.T + Ks[i] @ R @ Ks[i].T
            P = self.F @ P @ self.F.T + self.Q_at(i + 1 if i + 1 < p else p)
        return Ks, Ps

    def spectral_radius(self) -> float:
        """Per plant step, the spectral radius of the steady-state prior-error map:
        rho(F - F K H) without jumps, rho(prod_i F (I - K_i H))^(1/p) with them."""
        Ks, _ = self.phase_gains() if self.jumps else (self.steady_state()[0][None], None)
        Phi = np.eye(NA)
        for K in Ks:
            Phi = self.F @ (np.eye(NA) - K @ self.H) @ Phi
        return float(np.abs(np.linalg.eigvals(Phi)).max() ** (1.0 / len(Ks)))

    def steady_state_gain(self) -> np.ndarray:
        """The steady-state Kalman gain K (9, 6) (see :meth:`steady_state`)."""
        return self.steady_state()[0]


class StateFilter:
    """filterpy ``KalmanFilter`` on the augmented model: x-hat (8) and theta_H-hat.

    Parameters
    ----------
    model
        The discrete augmented model.
    x0
        Initial plant-state estimate (8,), the true initial state (default 0:
        the run starts at rest).
    theta_H0
        Initial estimate of the human's intent angle, rad.
    p0
        Initial covariance P0 = p0 I, or its (9,) diagonal.

    Notes
    -----
    One plant step is :meth:`predict` with the automation's intent held over
    that step, then :meth:`update` with the readings taken after it
    (:meth:`step` does both). With jumps (:attr:`AugmentedModel.jumps`) the
    k-th predict uses ``model.Q_at(k)``.
    """

    def __init__(self, model: AugmentedModel, x0: np.ndarray | None = None,
                 theta_H0: float = 0.0, p0: float | np.ndarray = 1e-4) -> None:
        self.model = model
        self.k = 0
        from filterpy.kalman import KalmanFilter

        kf = KalmanFilter(dim_x=NA, dim_z=NZ, dim_u=2)
        kf.F, kf.B, kf.H = model.F.copy(), model.B.copy(), model.H.copy()
        kf.Q, kf.R = model.Q.copy(), model.R.copy()
        kf.x = np.zeros(NA)
        if x0 is not None:
            kf.x[:NX] = np.asarray(x0, dtype=float).reshape(NX)
        kf.x[NX] = float(theta_H0)
        kf.P = initial_covariance(p0)
        self.kf = kf

    # ------------------------------------------------------------ estimates
    @property
    def z_hat(self) -> np.ndarray:
        """The augmented estimate (9,) (a copy)."""
        return np.array(self.kf.x, dtype=float).reshape(NA)

    @property
    def x_hat(self) -> np.ndarray:
        """The plant-state estimate (8,)."""
        return self.z_hat[:NX]

    @property
    def theta_H_hat(self) -> float:
        """The estimate of the human's applied intent angle, rad."""
        return float(self.kf.x[NX])

    @property
    def P(self) -> np.ndarray:
        """The current covariance (9, 9)."""
        return np.array(self.kf.P)

    @property
    def K(self) -> np.ndarray:
        """The gain of the last update (9, 6)."""
        return np.array(self.kf.K)

    @property
    def innovation(self) -> np.ndarray:
        """The last update's innovation m - H x- (6,)."""
        return np.array(self.kf.y, dtype=float).reshape(NZ)

    @property
    def S(self) -> np.ndarray:
        """The last update's innovation covariance (6, 6)."""
        return np.array(self.kf.S)

    @property
    def nis(self) -> float:
        """Normalised innovation squared of the last update, nu' S^-1 nu (chi^2, 6 dof)."""
        return float(self.kf.mahalanobis) ** 2

    # ---------------------------------------------------------------- steps
    def predict(self, theta_A: float, tau_V: float = 0.0) -> None:
        """Propagate over one plant step with the known inputs held (rad, N m)."""
        if self.model.jumps:
            self.kf.Q = self.model.Q_at(self.k)
        self.kf.predict(u=np.array([theta_A, tau_V]))
        self.k += 1

    def update(self, m: np.ndarray) -> None:
        """Correct with the readings m (6,) [tau_T, theta_S, omega_S, r, psi, y]."""
        self.kf.update(np.asarray(m, dtype=float).reshape(NZ))

    def step(self, theta_A: float, m: np.ndarray, tau_V: float = 0.0) -> None:
        """One plant step: :meth:`predict` then :meth:`update`."""
        self.predict(theta_A, tau_V)
        self.update(m)

    def run(self, m: np.ndarray, theta_A: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Filter N plant steps: readings m (N, 6) after each step, intents theta_A (N,).

        Returns
        -------
        Z, P, nis
            Estimates (N, 9), covariances (N, 9, 9) and NIS (N,) after each update.
        """
        m = np.asarray(m, dtype=float)
        n = m.shape[0]
        Z, P, nis = np.empty((n, NA)), np.empty((n, NA, NA)), np.empty(n)
        for k in range(n):
            self.step(float(theta_A[k]), m[k])
            Z[k], P[k], nis[k] = self.kf.x, self.kf.P, self.nis
        return Z, P, nis


def unscented_twin(model: AugmentedModel, x0: np.ndarray, P0: np.ndarray
                   ) -> UnscentedKalmanFilter:
    """A filterpy ``UnscentedKalmanFilter`` on the same linear model (a check).

    Sigma points: Van der Merwe's with alpha = 1, beta = 0, kappa = 0, i.e.
    lambda = 0: the 2n symmetric points z +- columns of sqrt(n P), weights
    1/(2n), centre weight 0. The unscented transform is exact for a linear
    map with any sigma set matching the first two moments; this one avoids
    the large negative centre weight of a small alpha, so the UKF equals the
    KF to rounding. Predict with ``ukf.predict(u=u)``.
    """
    F, B, H = model.F, model.B, model.H

    def fx(z: np.ndarray, dt: float, u: np.ndarray | None = None) -> np.ndarray:
        return F @ z if u is None else F @ z + B @ u

    def hx(z: np.ndarray) -> np.ndarray:
        return H @ z

    from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

    pts = MerweScaledSigmaPoints(NA, alpha=1.0, beta=0.0, kappa=0.0)
    ukf = UnscentedKalmanFilter(dim_x=NA, dim_z=NZ, dt=model.dt, hx=hx, fx=fx, points=pts)
    ukf.x = np.asarray(x0, dtype=float).reshape(NA).copy()
    ukf.P = np.asarray(P0, dtype=float).copy()
    ukf.Q, ukf.R = model.Q.copy(), model.R.copy()
    return ukf


def initial_covariance(p0: float | np.ndarray) -> np.ndarray:
    """P0 (9, 9): p0 I for a number, diag(p0) for a (9,) diagonal."""
    return np.diag(np.broadcast_to(np.asarray(p0, dtype=float), (NA,))).copy()


def chi2_band(dof: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """Two-sided band of the average of n independent chi^2(dof) values.

    Bar-Shalom's consistency test: n * average ~ chi^2(n dof); returns the
    (lower, upper) bounds on the average at probability ``level``.
    """
    a = 0.5 * (1.0 - level)
    N = n * dof
    from scipy.stats import chi2

    return float(chi2.ppf(a, N) / n), float(chi2.ppf(1.0 - a, N) / n)
