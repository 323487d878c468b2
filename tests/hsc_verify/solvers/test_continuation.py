"""Tests of :mod:`hsc_verify.solvers.continuation` (the driver both C/GMRES solvers share).

Oracles: the definition of the fraction-to-the-boundary rule (each component
moves at most the fraction tau of its distance to the bound, and stays
strictly inside), checked on random steps; the guard's statuses; for the
driver, an affine residual, on which one Newton step is exact, so the
continuation's residual must decay exactly at the rate 1 - zeta dt.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hsc_verify.solvers.cgmres import CGMRESSettings
from hsc_verify.solvers.continuation import (
    INNER,
    Continuation,
    LinearSystem,
    fraction_to_boundary,
    guard_residual,
)
from hsc_verify.solvers.status import SolverError, Status


@given(seed=st.integers(0, 2**32 - 1), tau=st.floats(0.5, 0.999), tm=st.floats(0.01, 10.0),
       scale=st.floats(0.01, 100.0))
def test_the_cut_keeps_the_fraction_of_the_distance_and_the_interior(seed, tau, tm, scale):
    rng = np.random.default_rng(seed)
    U_prev = rng.uniform(-INNER, INNER, 40) * tm
    U_raw = U_prev + scale * tm * rng.standard_normal(40)
    U, n_cut = fraction_to_boundary(U_prev, U_raw.copy(), tm, tau)
    assert np.all(np.abs(U) < tm)  # strictly inside: the barrier stays finite
    step = U - U_prev
    room = np.where(step > 0, tm - U_prev, tm + U_prev)  # distance to the bound it moves to
    assert np.all(np.abs(step) <= tau * room * (1 + 1e-12) + 1e-15)
    kept = U == U_raw
    assert n_cut == int(np.count_nonzero(~kept))
    # an uncut component is the full step; a cut one keeps the step's direction
    assert np.all(np.sign(step[~kept]) == np.sign((U_raw - U_prev)[~kept]))


def test_a_step_inside_is_not_cut_and_no_bound_cuts_nothing() -> None:
    U_prev = np.array([0.1, -0.2, 0.0])
    U_raw = np.array([0.15, -0.25, 0.05])
    U, n = fraction_to_boundary(U_prev, U_raw.copy(), 1.0, 0.995)
    np.testing.assert_array_equal(U, U_raw)
    assert n == 0
    big = np.array([1e3, -1e3, 0.0])
    U, n = fraction_to_boundary(U_prev, big, None, 0.995)
    assert U is big and n == 0


def test_cut_value_by_hand() -> None:
    """From 0.5 towards +2 with theta_max = 1, tau = 0.9: 0.5 + 0.9 (1 - 0.5) = 0.95."""
    U, n = fraction_to_boundary(np.array([0.5]), np.array([2.0]), 1.0, 0.9)
    assert U[0] == pytest.approx(0.95, abs=1e-15) and n == 1


def test_guard_statuses_in_one_line() -> None:
    U, F = np.zeros(3), np.array([3.0, 4.0, 0.0])
    assert guard_residual("cgmres", 0, U, F, 10.0) == 5.0
    with pytest.raises(SolverError) as ei:
        guard_residual("cgmres", 7, U, F, 1.0)
    assert ei.value.status is Status.RESIDUAL_GROWTH and ei.value.update == 7
    assert "|F| = 5 > residual_bound = 1" in str(ei.value) and "\n" not in str(ei.value)
    with pytest.raises(SolverError) as ei:
        guard_residual("cgmres", 1, np.array([math.nan]), np.array([math.nan]), 1.0)
    assert ei.value.status is Status.NONFINITE and "the moves U" in str(ei.value)
    with pytest.raises(SolverError) as ei:
        guard_residual("cgmres", 1, U, np.array([math.inf, 0.0, 0.0]), 1.0)
    assert "the residual F" in str(ei.value)


# ----------------------------------------------------------------- the driver
class _Affine:
    """F(U) = A U - b, unbounded, exact products: one Newton step solves it."""

    theta_max = None

    def __init__(self, A: np.ndarray, b: np.ndarray) -> None:
        self.A, self.b, self.n = A, b, b.size

    def point(self, U: np.ndarray) -> SimpleNamespace:
        return SimpleNamespace(U=U, F=self.A @ U - self.b)

    def system(self, p: SimpleNamespace) -> LinearSystem:
        def matvec(v: np.ndarray, out: np.ndarray) -> None:
            np.matmul(self.A, v, out=out)

        return LinearSystem(matvec, fd_step=0.0)


def _affine(seed: int, n: int = 8) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    Q = rng.standard_normal((n, n))
    return Q @ Q.T + n * np.eye(n), rng.standard_normal(n)


@given(seed=st.integers(0, 2**32 - 1), zeta_dt=st.floats(0.1, 1.9))
def test_the_continuation_decays_the_residual_at_its_rate(seed, zeta_dt) -> None:
    """Initial solve to newton_tol; then F_k = (1 - zeta dt) F_{k-1} on new data (exact here)."""
    A, b = _affine(seed)
    c = Continuation(CGMRESSettings(k_max=8, newton_k_max=8, zeta_dt=zeta_dt))
    first = c.update("test", _Affine(A, b))
    assert first.U_prev is None and first.record["newton"] and first.update == 0
    assert first.residual <= 1e-12 * max(1.0, float(np.linalg.norm(b))) * 10
    F_prev = c.F.copy()
    b2 = b + 0.1
    step = c.update("test", _Affine(A, b2))
    assert step.U_prev is first.point.U and not step.record["newton"]
    assert step.record["fd_step"] == 0.0 and step.record["gmres_iterations"] <= 8
    want = (1.0 - zeta_dt) * F_prev  # exact on an affine residual, up to GMRES's precision
    np.testing.assert_allclose(step.point.F, want, atol=1e-9 * (1 + np.abs(F_prev).max()))
    assert c.update_index == 2
    c.reset()
    assert c.update_index == 0 and c.U is None and c.F is None


def test_a_guard_failure_raises_or_is_handed_to_the_fallback() -> None:
    A, b = _affine(1)
    with pytest.raises(SolverError) as ei:
        Continuation(CGMRESSettings(residual_bound=1e-30, newton_iters=1)).update(
            "test", _Affine(A, b))
    assert ei.value.status is Status.RESIDUAL_GROWTH and ei.value.update == 0
    c = Continuation(CGMRESSettings(residual_bound=1e-30, newton_iters=1, fallback=True))
    step = c.update("test", _Affine(A, b))
    assert step.point is None and step.failure is not None and math.isnan(step.residual)
    assert step.failure.status is Status.RESIDUAL_GROWTH and c.U is None
    c.resume(np.ones(b.size), np.zeros(b.size))  # another solver's answer: continue from it
    assert c.update("test", _Affine(A, b)).U_prev is not None
