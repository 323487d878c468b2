"""Tests of :mod:`hsc_verify.numerics.boxqp`: the active-set box QP  min 1/2 x'Mx - b'x, |x| <= t.

Oracles, strongest first:

1. problems built from a chosen solution (strictly complementary by
   construction: free components strictly inside, multipliers bounded away
   from zero), so the answer is known exactly;
2. brute-force enumeration of all 3^n working sets for small n (the unique
   set whose equality solution is feasible and has multipliers of the right
   sign);
3. the KKT conditions and the natural residual, with the error bound for
   strongly monotone affine variational inequalities,
   |x - x*|_2 <= (1 + L)/mu |r(x)|_2  (L = |M|_2, mu = lambda_min(M));
4. Clarabel (an interior-point method). Interior-point solutions lose accuracy
   near degenerate bounds (error ~ sqrt(duality gap) ~ 1e-6), so the 1e-8
   agreement is asserted on the strictly complementary problems of (1); on
   arbitrary problems any larger difference must lie within Clarabel's own
   certified error bound from (3).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hsc_verify.numerics.boxqp import BoxQP, BoxQPResult, QPStatus
from hsc_verify.solvers.clarabel_qp import solve_box_qp_clarabel
from tests.tolerances import (
    QP_ENUM_RTOL,
    QP_KKT_RTOL,
    QP_NATURAL_RESIDUAL_RTOL,
    QP_UNBOUNDED_RTOL,
    QP_VS_CLARABEL_RTOL,
)


# --------------------------------------------------------------------------- problems
def spd(rng: np.random.Generator, n: int, cond: float) -> np.ndarray:
    """Random symmetric positive definite matrix with eigenvalues log-uniform in
    [1/sqrt(cond), sqrt(cond)]."""
    Q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    lam = np.exp(rng.uniform(-0.5, 0.5, n) * np.log(cond))
    M = (Q * lam) @ Q.T
    return (M + M.T) / 2


@st.composite
def problems(draw: st.DrawFn, n_max: int = 30, cond: float = 1e4
             ) -> tuple[np.ndarray, np.ndarray, float]:
    """(M, b, theta_max) with a mix of free and active components."""
    n = draw(st.integers(1, n_max))
    seed = draw(st.integers(0, 2**32 - 1))
    tm = draw(st.floats(0.05, 3.0))
    scale = draw(st.sampled_from([0.1, 1.0, 10.0, 100.0]))
    rng = np.random.default_rng(seed)
    M = spd(rng, n, cond)
    b = rng.normal(size=n) * scale
    return M, b, tm


@st.composite
def constructed(draw: st.DrawFn, n_max: int = 40, cond: float = 1e3
                ) -> tuple[np.ndarray, np.ndarray, float, np.ndarray, np.ndarray]:
    """(M, b, theta_max, x*, W*) with known strictly complementary solution x*.

    Free components lie in |x_i| <= 0.9 t, bound components have multipliers
    in [0.1, 10] (relative to the scale of M); b = M x* - g with g_i = 0 on
    free, g_i = -mu_i at the upper and +mu_i at the lower bound.
    """
    n = draw(st.integers(1, n_max))
    seed = draw(st.integers(0, 2**32 - 1))
    tm = draw(st.floats(0.05, 3.0))
    rng = np.random.default_rng(seed)
    M = spd(rng, n, cond)
    W = rng.integers(-1, 2, size=n).astype(np.int8)
    x = np.where(W == 0, rng.uniform(-0.9, 0.9, n) * tm, W * tm)
    mu = rng.uniform(0.1, 10.0, n) * np.linalg.norm(M, 2)
    g = np.where(W == 0, 0.0, -W * mu)
    return M, M @ x - g, tm, x, W


def enumerate_solution(M: np.ndarray, b: np.ndarray, tm: float) -> np.ndarray:
    """The unique KKT point by trying every working set (n <= 7)."""
    n = M.shape[0]
    best = None
    for W in itertools.product((-1, 0, 1), repeat=n):
        W = np.array(W)
        free = W == 0
        x = W * tm * 1.0
        if free.any():
            rhs = b[free] - M[np.ix_(free, ~free)] @ x[~free]
            x[free] = np.linalg.solve(M[np.ix_(free, free)], rhs)
        g = M @ x - b
        sc = 1e-9 * max(1.0, np.max(np.abs(b)), np.max(np.abs(M)) * tm)
        if np.all(np.abs(x[free]) <= tm * (1 + 1e-12)) and np.all(W[~free] * g[~free] <= sc):
            assert best is None or np.allclose(best, x, atol=1e-8), "two KKT points"
            best = x
    assert best is not None
    return best


def error_bound(M: np.ndarray, r_vec: np.ndarray) -> float:
    """(1 + L)/mu |r|_2: how far a point with natural-residual vector r can be from x*."""
    ev = np.linalg.eigvalsh(M)
    return (1 + ev[-1]) / ev[0] * float(np.linalg.norm(r_vec))


def natural_vec(M: np.ndarray, b: np.ndarray, x: np.ndarray, tm: float | None) -> np.ndarray:
    z = x - (M @ x - b)
    if tm is not None:
        z = np.clip(z, -tm, tm)
    return x - z


def rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / max(1.0, float(np.max(np.abs(b)))))


# ------------------------------------------------------------------------ exact oracles
@given(constructed())
def test_constructed_solution_found(p) -> None:
    M, b, tm, x_star, W_star = p
    r = BoxQP(M, tm).solve(b)
    assert r.status is QPStatus.SOLVED
    assert rel(r.x, x_star) <= QP_ENUM_RTOL
    np.testing.assert_array_equal(r.working, W_star)
    assert np.all(np.abs(r.x) <= tm)


def agrees_with_clarabel(M: np.ndarray, b: np.ndarray, x: np.ndarray, xc: np.ndarray,
                         tm: float | None) -> bool:
    """|x - xc|_2 <= 1e-8 max(1, |x|_2), or within Clarabel's certified error bound."""
    if tm is not None:
        xc = np.clip(xc, -tm, tm)
    err = float(np.linalg.norm(x - xc))
    allowed = max(QP_VS_CLARABEL_RTOL * max(1.0, float(np.linalg.norm(x))),
                  error_bound(M, natural_vec(M, b, xc, tm)))
    return err <= allowed


@given(constructed())
def test_constructed_solution_matches_clarabel(p) -> None:
    """Strictly complementary problems: BoxQP = x* to 1e-10 and = Clarabel to 1e-8.

    Clarabel at tol 1e-12 reaches ~1e-10 typically but ~1e-8 in about one problem
    in 2000 (measured); beyond 1e-8 the difference must lie within Clarabel's
    own certified error bound, and BoxQP must be the one that is exact."""
    M, b, tm, x_star, _ = p
    x = BoxQP(M, tm).solve(b).x
    xc, status, _ = solve_box_qp_clarabel(M, b, tm)
    assert status == "Solved"
    assert rel(x, x_star) <= QP_ENUM_RTOL
    assert agrees_with_clarabel(M, b, x, xc, tm)


@given(problems(n_max=6))
def test_matches_enumeration_of_working_sets(p) -> None:
    M, b, tm = p
    r = BoxQP(M, tm).solve(b)
    assert r.status is QPStatus.SOLVED
    assert rel(r.x, enumerate_solution(M, b, tm)) <= QP_ENUM_RTOL


@given(problems(cond=1e3))
def test_random_problems_against_clarabel(p) -> None:
    M, b, tm = p
    x = BoxQP(M, tm).solve(b).x
    xc, status, _ = solve_box_qp_clarabel(M, b, tm)
    assert status in ("Solved", "AlmostSolved")
    xc = np.clip(xc, -tm, tm)

    def f(z: np.ndarray) -> float:
        return 0.5 * z @ M @ z - b @ z

    # never worse than Clarabel's point
    assert f(x) <= f(xc) + 1e-12 * max(1.0, abs(f(xc)))
    # 1e-8 relative, or within the distance Clarabel's own residual allows
    assert agrees_with_clarabel(M, b, x, xc, tm)


# ------------------------------------------------------------ KKT and natural residual
@given(problems())
def test_kkt_sign_conditions(p) -> None:
    M, b, tm = p
    r = BoxQP(M, tm).solve(b)
    x, W = r.x, r.working
    g = M @ x - b
    tol = QP_KKT_RTOL * max(1.0, float(np.max(np.abs(b))), float(np.max(np.abs(M))) * tm)
    assert np.all(np.abs(x) <= tm)
    free, up, lo = W == 0, W == 1, W == -1
    assert np.all(np.abs(g[free]) <= tol), "stationarity of free components"
    np.testing.assert_array_equal(x[up], tm)
    np.testing.assert_array_equal(x[lo], -tm)
    assert np.all(g[up] <= tol), "upper bound: the gradient must push outwards (g <= 0)"
    assert np.all(g[lo] >= -tol), "lower bound: g >= 0"
    # the same read from x alone: strictly interior components are stationary
    inside = np.abs(x) < tm * (1 - 1e-9)
    assert np.all(np.abs(g[inside]) <= tol)


@given(problems())
def test_natural_residual_zero_at_solution(p) -> None:
    M, b, tm = p
    qp = BoxQP(M, tm)
    x = qp.solve(b).x
    assert qp.natural_residual(x, b) <= QP_NATURAL_RESIDUAL_RTOL * max(
        1.0, float(np.max(np.abs(b))))


@given(problems(), st.integers(0, 2**32 - 1), st.floats(1e-6, 10.0))
def test_natural_residual_positive_elsewhere(p, seed: int, size: float) -> None:
    """r(x) >= mu / ((1 + L) sqrt(n)) |x - x*|_2 for any x (the error bound, read backwards)."""
    M, b, tm = p
    qp = BoxQP(M, tm)
    x_star = qp.solve(b).x
    x = x_star + size * np.random.default_rng(seed).normal(size=M.shape[0])
    ev = np.linalg.eigvalsh(M)
    lower = ev[0] / ((1 + ev[-1]) * np.sqrt(M.shape[0])) * np.linalg.norm(x - x_star)
    r = qp.natural_residual(x, b)
    assert r > 0
    assert r >= 0.999 * lower
    # inline formula agrees with the method
    assert r == pytest.approx(float(np.max(np.abs(natural_vec(M, b, x, tm)))), rel=1e-12)


# --------------------------------------------------------------------------- warm starts
@given(problems(n_max=20), st.data())
def test_warm_start_from_any_working_set(p, data: st.DataObject) -> None:
    M, b, tm = p
    n = M.shape[0]
    qp = BoxQP(M, tm)
    cold = qp.solve(b)
    W = np.array(data.draw(st.lists(st.sampled_from([-1, 0, 1]), min_size=n, max_size=n)),
                 dtype=np.int8)
    W_in = W.copy()
    warm = qp.solve(b, working=W)
    np.testing.assert_array_equal(W, W_in)  # the caller's array is not modified
    assert warm.status is QPStatus.SOLVED
    assert rel(warm.x, cold.x) <= QP_ENUM_RTOL
    # from any starting point (its components at a bound start in the working set)
    x0 = np.array(data.draw(st.lists(st.floats(-2 * tm, 2 * tm), min_size=n, max_size=n)))
    x0_in = x0.copy()
    w2 = qp.solve(b, warm=x0)
    np.testing.assert_array_equal(x0, x0_in)
    assert w2.status is QPStatus.SOLVED
    assert rel(w2.x, cold.x) <= QP_ENUM_RTOL


@given(problems())
def test_warm_start_from_optimal_set_is_one_solve(p) -> None:
    M, b, tm = p
    qp = BoxQP(M, tm)
    r = qp.solve(b)
    again = qp.solve(b, working=r.working)
    assert again.iterations == 1
    assert rel(again.x, r.x) <= QP_ENUM_RTOL
    # and with a cached factor the second solve is identical (determinism)
    assert rel(qp.solve(b).x, r.x) == 0.0


# -------------------------------------------------------------------------- no bounds
@given(problems())
def test_unbounded_equals_linear_solve(p) -> None:
    M, b, _ = p
    r = BoxQP(M, None).solve(b)
    assert r.status is QPStatus.SOLVED
    assert not r.working.any()
    assert rel(r.x, np.linalg.solve(M, b)) <= QP_UNBOUNDED_RTOL


@given(problems())
def test_inactive_bound_equals_linear_solve(p) -> None:
    M, b, _ = p
    x_unc = np.linalg.solve(M, b)
    tm = 2.0 * float(np.max(np.abs(x_unc))) + 1.0
    r = BoxQP(M, tm).solve(b)
    assert not r.working.any()
    assert rel(r.x, x_unc) <= QP_UNBOUNDED_RTOL


def test_identity_hessian_is_clipping() -> None:
    """M = I: the solution is the projection of b onto the box (closed form)."""
    b = np.array([-3.0, -1.0, -0.2, 0.0, 0.5, 1.0, 7.0])
    r = BoxQP(np.eye(7), 1.0).solve(b)
    np.testing.assert_array_equal(r.x, np.clip(b, -1, 1))
    np.testing.assert_array_equal(r.working, [-1, 0, 0, 0, 0, 0, 1])


def test_diagonal_hessian_closed_form() -> None:
    d = np.array([0.5, 2.0, 10.0])
    b = np.array([1.0, -5.0, 3.0])
    r = BoxQP(np.diag(d), 0.4).solve(b)
    np.testing.assert_allclose(r.x, np.clip(b / d, -0.4, 0.4), rtol=0, atol=1e-15)


# -------------------------------------------------------------------------- error paths
@pytest.mark.parametrize("M", [np.ones((2, 3)), np.ones(3), np.ones((2, 2, 2))],
                         ids=["2x3", "1-D", "3-D"])
def test_non_square_hessian_refused(M: np.ndarray) -> None:
    with pytest.raises(ValueError, match="square"):
        BoxQP(M, 1.0)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_nonfinite_hessian_refused(bad: float) -> None:
    M = np.eye(3)
    M[1, 2] = M[2, 1] = bad
    with pytest.raises(ValueError, match="non-finite"):
        BoxQP(M, 1.0)


@pytest.mark.parametrize("tm", [1.0, None])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_nonfinite_rhs_gives_nonfinite_status(tm: float | None, bad: float) -> None:
    b = np.array([1.0, bad, 0.0])
    r = BoxQP(np.eye(3) * 2, tm).solve(b)
    assert isinstance(r, BoxQPResult)
    assert r.status is QPStatus.NONFINITE
    assert np.all(np.isnan(r.x))
    assert r.status.value.startswith("a non-finite value")


def test_iteration_limit_reported() -> None:
    """Every bound active: a one-iteration limit cannot finish; the status says so."""
    b = 10.0 * np.ones(4) + np.array([0.0, 1.0, 2.0, 3.0])
    M = np.eye(4) + 0.3 * (np.ones((4, 4)) - np.eye(4))
    qp = BoxQP(M, 1.0, max_iter=1)
    r = qp.solve(b)
    assert r.status is QPStatus.MAX_ITER
    full = BoxQP(M, 1.0).solve(b)
    assert full.status is QPStatus.SOLVED
    np.testing.assert_array_equal(full.x, np.ones(4))


def test_result_is_frozen() -> None:
    r = BoxQP(np.eye(2), 1.0).solve(np.ones(2))
    with pytest.raises(AttributeError):
        r.x = np.zeros(2)  # type: ignore[misc]


@given(problems(n_max=12))
def test_scaling_invariance(p) -> None:
    """Scaling M and b by c > 0 leaves the solution unchanged."""
    M, b, tm = p
    x = BoxQP(M, tm).solve(b).x
    for c in (1e-3, 7.0, 1e3):
        assert rel(BoxQP(c * M, tm).solve(c * b).x, x) <= 10 * QP_ENUM_RTOL


# ------------------------------------------------ guessed working sets and batches
@given(problems(n_max=20), st.data())
def test_try_working_set_accepts_only_the_optimal_set(p, data: st.DataObject) -> None:
    M, b, tm = p
    n = M.shape[0]
    qp = BoxQP(M, tm)
    cold = qp.solve(b)
    x = qp.try_working_set(b, cold.working)
    assert x is not None and rel(x, cold.x) <= QP_ENUM_RTOL
    W = np.array(data.draw(st.lists(st.sampled_from([-1, 0, 1]), min_size=n, max_size=n)),
                 dtype=np.int8)
    y = qp.try_working_set(b, W)
    if y is not None:  # accepted only if it is the solution
        assert rel(y, cold.x) <= 1e-9
    bn = b.copy()
    bn[0] = np.nan
    assert qp.try_working_set(bn, cold.working) is None


@given(problems(n_max=15), st.integers(1, 12), st.integers(0, 2**32 - 1))
def test_solve_many_equals_row_by_row(p, K: int, seed: int) -> None:
    M, b, tm = p
    n = M.shape[0]
    rng = np.random.default_rng(seed)
    B = b[None, :] + rng.normal(size=(K, n)) * rng.choice([0.0, 0.1, 10.0], size=(K, 1))
    qp = BoxQP(M, tm)
    W = rng.integers(-1, 2, size=(K, n)).astype(np.int8)
    X = qp.solve_many(B, W)
    for k in range(K):
        assert rel(X[k], BoxQP(M, tm).solve(B[k]).x) <= QP_ENUM_RTOL
    Xu = BoxQP(M, None).solve_many(B, W)
    for k in range(K):
        assert rel(Xu[k], np.linalg.solve(M, B[k])) <= QP_UNBOUNDED_RTOL
