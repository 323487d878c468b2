"""The automation's sensors (estimation.md, "Sensors").

Measured at every plant step, in this order: the torque sensor
tau_T = K_T (theta_SW - theta_S) (N m), the motor encoder theta_S (rad), the
shaft rate omega_S (rad/s), the gyro r (rad/s), the yaw angle psi (rad) and the
lane camera y (m). Gaussian, independent, seeded; exact when the noise is off.
The measurement matrix acts on the augmented state z = [x (8), theta_H] of
:mod:`hsc_verify.estimate.state` (theta_H is not measured).
"""

from __future__ import annotations

import numpy as np

from ..plant.linear import NX, STATES
from .settings import SensorSettings

__all__ = ["NZ", "SENSORS", "Sensors", "measurement_matrix", "noise_covariance"]

#: The measured signals, in the order of the measurement vector.
SENSORS: tuple[str, ...] = ("tau_T", "theta_S", "omega_S", "r", "psi", "y")
#: Number of measurements.
NZ: int = len(SENSORS)


def measurement_matrix(K_T: float, n_states: int = NX + 1) -> np.ndarray:
    """H (6, n_states): the readings of the state, z = H [x; theta_H].

    Parameters
    ----------
    K_T
        Torsion-bar stiffness, N m/rad (row tau_T = K_T (theta_SW - theta_S)).
    n_states
        Columns: 9 for the augmented state (default), 8 for the plant state.
    """
    if n_states < NX:
        raise ValueError(f"n_states = {n_states}: must be >= {NX}")
    H = np.zeros((NZ, n_states))
    H[0, STATES.index("theta_SW")] = K_T
    H[0, STATES.index("theta_S")] = -K_T
    for i, name in enumerate(SENSORS[1:], start=1):
        H[i, STATES.index(name)] = 1.0
    return H


def noise_covariance(settings: SensorSettings) -> np.ndarray:
    """R = diag(sigma^2) (6, 6) in the sensor order; positive definite."""
    return np.diag(settings.sigmas**2)


class Sensors:
    """A seeded sensor set measuring plant-state trajectories time-major.

    Parameters
    ----------
    settings
        Noise levels, on/off switch and seed.
    K_T
        Torsion-bar stiffness, N m/rad.

    Notes
    -----
    The noise is drawn from one ``numpy.random.Generator`` seeded with
    ``settings.seed``, (N, 6) standard normals per call in time-major order,
    so measuring a trajectory window by window gives the same readings as
    measuring it at once.
    """

    def __init__(self, settings: SensorSettings, K_T: float) -> None:
        self.settings = settings
        self.K_T = float(K_T)
        self.H = measurement_matrix(self.K_T, NX)
        self.R = noise_covariance(settings)
        self._sigma = settings.sigmas
        self.rng = np.random.default_rng(settings.seed)

    def reset(self, seed: int | None = None) -> None:
        """Restart the noise stream (from ``settings.seed`` or ``seed``)."""
        self.rng = np.random.default_rng(self.settings.seed if seed is None else seed)

    def exact(self, x: np.ndarray) -> np.ndarray:
        """Noise-free readings of states x (N, 8) or (8,): (N, 6) or (6,)."""
        return np.asarray(x, dtype=float) @ self.H.T

    def measure(self, x: np.ndarray) -> np.ndarray:
        """Readings of states x (N, 8) or (8,), noisy when ``settings.noise``.

        Returns
        -------
        (N, 6) or (6,) readings [tau_T (N m), theta_S (rad), omega_S (rad/s),
        r (rad/s), psi (rad), y (m)].
        """
        z = self.exact(x)
        if self.settings.noise:
            z = z + self.rng.standard_normal(z.shape) * self._sigma
        return z
