"""Tests of :mod:`hsc_verify.numerics.gmres`: the matrix-free GMRES kernel.

Oracles: a dense solve (k = n) and, for k < n, the minimal residual over the
Krylov space computed independently (QR of the Krylov matrix, least squares);
the orthonormality of the Arnoldi basis on ill-conditioned systems.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hsc_verify.numerics.gmres import GMRESWorkspace, gmres


@settings(deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 30), k=st.integers(1, 30))
def test_gmres_is_the_minimal_residual_over_the_krylov_space(seed, n, k):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n)) + n * np.eye(n)  # nonsymmetric, nonsingular
    r0 = rng.standard_normal(n)
    k = min(k, n)
    ws = GMRESWorkspace(n, k)
    x, res, m = gmres(lambda v, out: np.matmul(A, v, out=out), r0, k, ws)
    x = x.copy()
    assert m <= k
    true_res = np.linalg.norm(r0 - A @ x)
    assert res == pytest.approx(true_res, rel=1e-6, abs=1e-12 * np.linalg.norm(r0))
    # independent oracle: min |r0 - A Q y| over the Krylov basis Q
    K = np.empty((n, m))
    v = r0 / np.linalg.norm(r0)
    for j in range(m):
        K[:, j] = v
        v = A @ v
        v /= np.linalg.norm(v)
    Q, _ = np.linalg.qr(K)
    y = np.linalg.lstsq(A @ Q, r0, rcond=None)[0]
    best = np.linalg.norm(r0 - A @ Q @ y)
    assert true_res <= best * (1 + 1e-6) + 1e-10 * np.linalg.norm(r0)
    if m == n or k == n:
        np.testing.assert_allclose(x, np.linalg.solve(A, r0), rtol=1e-8, atol=1e-10)


@settings(deadline=None)
@given(seed=st.integers(0, 2**32 - 1), decades=st.floats(0.0, 6.0), shift=st.sampled_from([0, 1]))
def test_gmres_basis_stays_orthonormal_on_ill_conditioned_systems(seed, decades, shift):
    """The selective second Gram-Schmidt pass keeps the basis orthonormal (40 iterations)."""
    rng = np.random.default_rng(seed)
    n = 40
    Q = np.linalg.qr(rng.standard_normal((n, n)))[0]
    A = Q @ np.diag(np.logspace(0, decades, n)) @ Q.T + 0.1 * rng.standard_normal((n, n))
    r0 = rng.standard_normal(n)
    ws = GMRESWorkspace(n, n)
    x, _, m = gmres(lambda v, out: np.matmul(A - shift * np.eye(n), v, out=out), r0, n, ws,
                    rtol=1e-14, shift=float(shift))
    V = ws.V[:m]
    assert np.max(np.abs(V @ V.T - np.eye(m))) <= 1e-9
    cond = np.linalg.cond(A)
    np.testing.assert_allclose(A @ x, r0, rtol=0, atol=1e-12 * cond * np.linalg.norm(r0))


def test_gmres_zero_and_nonfinite_right_hand_side():
    ws = GMRESWorkspace(3, 3)
    A = np.eye(3)

    def mv(v, out):
        np.matmul(A, v, out=out)

    x, res, m = gmres(mv, np.zeros(3), 3, ws)
    assert m == 0 and res == 0.0 and np.all(x == 0.0)
    x, res, m = gmres(mv, np.array([1.0, np.nan, 0.0]), 3, ws)
    assert m == 0 and np.isnan(x).all()
