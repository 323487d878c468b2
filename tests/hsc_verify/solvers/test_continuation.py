"""Tests of :mod:`hsc_verify.solvers.continuation` (the two C/GMRES solvers' shared pieces).

Oracles: the definition of the fraction-to-the-boundary rule (each component
moves at most the fraction tau of its distance to the bound, and stays
strictly inside), checked on random steps; the guard's statuses.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hsc_verify.solvers.continuation import INNER, fraction_to_boundary, guard_residual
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
