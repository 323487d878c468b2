"""Stability of a general python-control system (:mod:`hsc_verify.analysis.lti_stability`):
the verdicts with their re-checked certificates or modes, closed forms, the column's Stein
certificate through the general solve, and random stable matrices by construction."""

from __future__ import annotations

import control as ct
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hsc_verify.analysis import StabilityVerdict, check_stability, lyapunov_certificate
from hsc_verify.analysis.lti import lti_arrays
from hsc_verify.analysis.lti_stability import lyapunov_solution
from tests.hsc_verify.analysis.systems import SIZES, random_matrices
from tests.tolerances import EIGENPAIR_RTOL, MARGINAL_DECREASE_RTOL

EPS = np.finfo(float).eps


# ---------------------------------------------------------------- stability
def _check_lyapunov(A: np.ndarray, P: np.ndarray, discrete: bool) -> None:
    """P ≻ 0 and A'P + PA ≺ 0 (discrete A'PA − P ≺ 0), re-checked by the test."""
    R = A.T @ P @ A - P if discrete else A.T @ P + P @ A
    n = A.shape[0]
    assert np.min(np.linalg.eigvalsh(P)) > 100 * n * EPS * np.linalg.norm(P, 2)
    size = np.linalg.norm(A, 2) * np.linalg.norm(P, 2) * (np.linalg.norm(A, 2) if discrete
                                                          else 2.0)
    assert np.max(np.linalg.eigvalsh(0.5 * (R + R.T))) < -100 * n * EPS * size


@pytest.mark.parametrize(("sys", "verdict"), [
    (ct.tf([1], [1, 3, 2]), "stable"),                 # Hurwitz
    (ct.tf([1], [1, -0.5], 0.1), "stable"),            # Schur
    (ct.tf([1], [1, 0]), "marginally stable"),         # integrator
    (ct.tf([1], [1, 0, 1]), "marginally stable"),      # oscillator ±j
    (ct.tf([1], np.polymul([1, 0, 4], [1, 3, 2])), "marginally stable"),  # ±2j and stable
    (ct.tf([1, 0], [1, -1], 0.1), "marginally stable"),  # discrete integrator z = 1
    (ct.ss([[0.0, -1.0], [1.0, 0.0]], [[1.0], [0.0]], [[1.0, 0.0]], 0, True),
     "marginally stable"),                             # discrete rotation e^{±jπ/2}
    (ct.tf([1], [1, 0, 0]), "unstable"),               # double integrator: Jordan block
    (ct.tf([1], [1, 0, 2, 0, 1]), "unstable"),         # (s² + 1)²: Jordan blocks at ±j
    (ct.tf([1], [1, -2, 1], 0.1), "unstable"),         # discrete double integrator
    (ct.tf([1], [1, -1]), "unstable"),                 # pole at 1
    (ct.tf([1], [1, 1.5], 1.0), "unstable"),           # discrete pole at −1.5
    (ct.ss([], [], [], [[1.5]]), "stable"),            # a static gain
])
def test_stability_verdicts_with_certificates(sys, verdict: str) -> None:
    r = check_stability(sys)
    assert r.verdict == verdict, r.reason
    S = lti_arrays(sys)
    if verdict == "stable" and S.n:
        _check_lyapunov(S.A, r.certificate.P, S.discrete)
    elif verdict == "marginally stable":
        P = r.marginal.P
        R = S.A.T @ P @ S.A - P if S.discrete else S.A.T @ P + P @ S.A
        nA = np.linalg.norm(S.A, 2)
        assert np.min(np.linalg.eigvalsh(P)) > 0
        assert np.max(np.linalg.eigvalsh(R)) <= MARGINAL_DECREASE_RTOL * (nA * nA + 1.0)
        assert all(bp.semisimple for bp in r.boundary_poles)
        assert np.all(np.abs(S.distance(np.array([bp.value for bp in r.boundary_poles])))
                      <= EPS)  # the cluster means are projected onto the boundary
    elif verdict == "unstable":
        m = r.unstable_mode
        N = S.A - m.eigenvalue * np.eye(S.n)
        scale = max(1.0, float(np.linalg.norm(S.A, 2)))
        assert np.linalg.norm(N @ m.vector) <= EIGENPAIR_RTOL * scale
        if m.generalized is not None:  # a Jordan chain on the boundary: (A − μI)w = v
            assert abs(S.distance(np.array([m.eigenvalue]))[0]) <= EPS  # projected onto it
            np.testing.assert_allclose(N @ m.generalized, m.vector, atol=EIGENPAIR_RTOL * scale)
        else:
            assert S.distance(np.array([m.eigenvalue]))[0] > 0


def test_oscillator_boundary_poles_are_plus_minus_j() -> None:
    r = check_stability(ct.tf([1], [1, 0, 1]))
    assert sorted(bp.value.imag for bp in r.boundary_poles) == pytest.approx([-1.0, 1.0])


def test_lyapunov_certificate_delegates_to_the_general_solve() -> None:
    """The column's Stein certificate carries the general solve's numbers, bit for bit."""
    rng = np.random.default_rng(7)
    A = rng.normal(size=(5, 5)) * 0.3
    c, sol = lyapunov_certificate(A), lyapunov_solution(A, discrete=True)
    np.testing.assert_array_equal(c.P, sol.P)
    assert (c.residual, c.backward_error, c.decrease_max_eig) == (
        sol.residual, sol.backward_error, sol.decrease_max_eig)
    assert c.verdict == check_stability(ct.ss(A, np.zeros((5, 1)), np.zeros((1, 5)), 0,
                                              1.0)).verdict




@given(SIZES.flatmap(lambda nm: random_matrices(*nm)), st.booleans())
def test_random_stable_matrices_are_certified(mats, discrete: bool) -> None:
    """A = −(MM' + εI) + (K − K'): A + A' ≺ 0, so Hurwitz (discrete: A/(1.01|A|), Schur)."""
    M, K, _, _, _ = mats
    n = M.shape[0]
    A = -(M @ M.T + 0.05 * np.eye(n)) + (K - K.T)
    if discrete:
        A = A / (1.01 * np.linalg.norm(A, 2))
    sys = ct.ss(A, np.zeros((n, 1)), np.zeros((1, n)), 0, 1.0 if discrete else 0)
    r = check_stability(sys)
    assert r.verdict is StabilityVerdict.STABLE, r.reason
    _check_lyapunov(A, r.certificate.P, discrete)
