"""Tests of :mod:`hsc_verify.estimate.sensors`.

Oracles: estimation.md's sensor table (order, signals, sigmas typed in here),
tau_T = K_T (theta_SW - theta_S) of model.md, and the sample statistics of
the noise (mean and standard deviation within their sampling error).
"""

from __future__ import annotations

import numpy as np
import pytest

from hsc_verify.estimate.sensors import NZ, SENSORS, Sensors, measurement_matrix, noise_covariance
from hsc_verify.estimate.settings import SensorSettings
from hsc_verify.plant.linear import NX, STATES

SPEC_SIGMAS = {"tau_T": 0.02, "theta_S": 1e-3, "omega_S": 0.02, "r": 2e-3, "psi": 2e-3,
               "y": 0.05}


def test_sensor_order_and_default_noise(cfg) -> None:
    assert SENSORS == ("tau_T", "theta_S", "omega_S", "r", "psi", "y") and NZ == 6
    s = SensorSettings.from_config(cfg)
    np.testing.assert_array_equal(s.sigmas, [SPEC_SIGMAS[k] for k in SENSORS])
    R = noise_covariance(s)
    np.testing.assert_array_equal(R, np.diag(s.sigmas**2))
    assert np.linalg.eigvalsh(R).min() > 0


def test_measurement_matrix_reads_the_state() -> None:
    H = measurement_matrix(1000.0)
    assert H.shape == (6, NX + 1)
    rng = np.random.default_rng(0)
    x = rng.standard_normal(NX + 1)
    z = H @ x
    assert z[0] == pytest.approx(1000.0 * (x[0] - x[2]), rel=1e-14)
    for i, name in enumerate(SENSORS[1:], start=1):
        assert z[i] == x[STATES.index(name)]
    np.testing.assert_array_equal(H[:, NX], 0.0)  # theta_H is not measured
    np.testing.assert_array_equal(measurement_matrix(1000.0, NX), H[:, :NX])
    with pytest.raises(ValueError):
        measurement_matrix(1000.0, NX - 1)


def test_exact_when_the_noise_is_off() -> None:
    sens = Sensors(SensorSettings(noise=False), 1000.0)
    x = np.random.default_rng(1).standard_normal((50, NX))
    z = sens.measure(x)
    assert z.shape == (50, 6)
    np.testing.assert_array_equal(z, x @ measurement_matrix(1000.0, NX).T)
    np.testing.assert_array_equal(sens.measure(x[3]), z[3])


def test_noise_is_seeded_and_chunking_invariant() -> None:
    x = np.zeros((400, NX))
    a = Sensors(SensorSettings(seed=5), 1000.0)
    whole = a.measure(x)
    b = Sensors(SensorSettings(seed=5), 1000.0)
    parts = np.vstack([b.measure(x[:150]), b.measure(x[150:151]), b.measure(x[151:])])
    np.testing.assert_array_equal(parts, whole)
    c = Sensors(SensorSettings(seed=6), 1000.0)
    assert not np.array_equal(c.measure(x), whole)
    a.reset()
    np.testing.assert_array_equal(a.measure(x), whole)


def test_noise_statistics() -> None:
    s = SensorSettings(seed=11)
    n = 20000
    z = Sensors(s, 1000.0).measure(np.zeros((n, NX)))
    sd = z.std(axis=0)
    # sampling error of a std: sigma / sqrt(2 n) ~ 0.5 %; of a mean: sigma / sqrt(n)
    np.testing.assert_allclose(sd, s.sigmas, rtol=0.03)
    assert np.all(np.abs(z.mean(axis=0)) < 5 * s.sigmas / np.sqrt(n))
    corr = np.corrcoef(z.T)
    assert np.abs(corr - np.eye(6)).max() < 0.04  # independent
