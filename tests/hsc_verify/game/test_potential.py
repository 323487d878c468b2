"""Tests of :mod:`hsc_verify.game.potential`: costs, the potential QP, certificates.

Oracles, strongest first:

- the cost of game.md eq. 3 written out here, its decomposition
  J_i = q_i |y - rbar_i|^2 + w_itheta (N_p/N_c) |U_i|^2 + const, central finite
  differences (exact for quadratics up to rounding) for the gradients, and the
  exact-potential identity J_i(U) - J_i(V) = 2 q_i (P(U) - P(V)) for unilateral
  deviations V;
- the stacked first-order conditions built here from G_H, G_A and the weights
  (unbounded game), Clarabel (bounded), and the definition of a Nash
  equilibrium (each move sequence is its agent's best response).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hsc_verify.game.potential import Certificate, UpdateData, WeightedGame
from hsc_verify.params import MODES, Weights
from hsc_verify.scenario.obstacle import Scenario
from hsc_verify.solvers.clarabel_qp import ClarabelSolver, solve_box_qp_clarabel
from hsc_verify.solvers.exact import ExactSolver, StackedSolver
from hsc_verify.solvers.status import Status
from hsc_verify.testing import states, weights
from tests.hsc_verify.game.cases import (
    agrees_with_clarabel,
    cost_eq3,
    default_game,
    game_cases,
    rel,
    update_data,
    with_bound,
)
from tests.tolerances import (
    BEST_RESPONSE_RTOL,
    FD_GRADIENT_RTOL,
    KKT_ATOL,
    NASH_GAP_RTOL,
    QP_VS_CLARABEL_RTOL,
    STACKED_RTOL,
)


# ------------------------------------------------------------------------ cost identities
@given(game_cases(), st.integers(0, 2**32 - 1))
def test_costs_equal_eq3_and_its_decomposition(case, seed) -> None:
    wg, d = case
    g, nc = wg.game, wg.game.n_control
    U = np.random.default_rng(seed).uniform(-1.5, 1.5, 2 * nc)
    J = wg.costs(U, d)
    y = wg.predict(U, d)
    rbar = wg.rbar(d)
    for i, w in enumerate((wg.w_H, wg.w_A)):
        ref = cost_eq3(g, w, i, U, d)
        assert J[i] == pytest.approx(ref, rel=1e-12, abs=1e-12)
        Ui = U[i * nc:(i + 1) * nc]
        const = w.w_R * w.w_L / w.q * float(np.sum((d.r_R - d.r_L) ** 2))
        dec = w.q * float(np.sum((y - rbar[i]) ** 2)) + w.w_theta * g.block * Ui @ Ui + const
        assert J[i] == pytest.approx(dec, rel=1e-10, abs=1e-10)


@given(game_cases(), st.integers(0, 2**32 - 1))
def test_gradients_are_rows_of_MU_minus_b(case, seed) -> None:
    """(1/(2 q_i)) dJ_i/dU_i = (M U - b)_i, by central differences of costs()."""
    wg, d = case
    nc = wg.game.n_control
    U = np.random.default_rng(seed).uniform(-1.0, 1.0, 2 * nc)
    F = wg.residual(U, d)
    np.testing.assert_array_equal(F, wg.M @ U - wg.rhs(d))
    h = 0.1
    for i, w in enumerate((wg.w_H, wg.w_A)):
        grad = np.empty(nc)
        for k in range(nc):
            e = np.zeros(2 * nc)
            e[i * nc + k] = h
            grad[k] = (wg.costs(U + e, d)[i] - wg.costs(U - e, d)[i]) / (2 * h)
        Fi = F[i * nc:(i + 1) * nc]
        scale = max(1.0, float(np.max(np.abs(grad))), abs(wg.costs(U, d)[i]))
        assert np.max(np.abs(grad / (2 * w.q) - Fi)) <= FD_GRADIENT_RTOL * scale / w.q


@given(game_cases(), st.integers(0, 2**32 - 1))
def test_exact_potential_for_unilateral_deviations(case, seed) -> None:
    """J_i(U) - J_i(V) = 2 q_i (P(U) - P(V)) when U, V differ only in agent i's moves,
    P(U) = 1/2 U'MU - b'U: the game is a weighted potential game."""
    wg, d = case
    nc = wg.game.n_control
    rng = np.random.default_rng(seed)
    U = rng.uniform(-1, 1, 2 * nc)
    b = wg.rhs(d)

    def P(x: np.ndarray) -> float:
        return 0.5 * x @ wg.M @ x - b @ x

    for i, w in enumerate((wg.w_H, wg.w_A)):
        V = U.copy()
        V[i * nc:(i + 1) * nc] = rng.uniform(-1, 1, nc)
        lhs = wg.costs(U, d)[i] - wg.costs(V, d)[i]
        rhs = 2 * w.q * (P(U) - P(V))
        scale = max(1.0, abs(wg.costs(U, d)[i]), abs(wg.costs(V, d)[i]))
        assert abs(lhs - rhs) <= 1e-9 * scale


@given(game_cases())
def test_potential_hessian_structure(case) -> None:
    """M = G'G + diag(eps_H I, eps_A I), eps_i = (N_p/N_c) w_itheta / q_i; symmetric, SPD."""
    wg, _ = case
    g, nc = wg.game, wg.game.n_control
    eps = [g.block * w.w_theta / w.q for w in (wg.w_H, wg.w_A)]
    ref = g.G.T @ g.G + np.diag(np.repeat(eps, nc))
    np.testing.assert_allclose(wg.M, ref, rtol=1e-14, atol=1e-14 * np.max(np.abs(ref)))
    np.testing.assert_array_equal(wg.M, wg.M.T)
    assert np.linalg.eigvalsh(wg.M)[0] > 0


# ------------------------------------------------------------- the equilibrium, 3 ways
def stacked_nash_from_definition(wg: WeightedGame, d: UpdateData) -> np.ndarray:
    """Unbounded game: each agent's stationarity dJ_i/dU_i = 0 from eq. 3, stacked.

    dJ_i/dU_i = 2 G_i'(w_iR (y - r_R) + w_iL (y - r_L)) + 2 w_itheta blk U_i."""
    g, nc = wg.game, wg.game.n_control
    Gs = (g.G_H, g.G_A)
    A = np.zeros((2 * nc, 2 * nc))
    rhs = np.zeros(2 * nc)
    for i, w in enumerate((wg.w_H, wg.w_A)):
        si = slice(i * nc, (i + 1) * nc)
        A[si] = w.q * Gs[i].T @ g.G
        A[si, si] += w.w_theta * g.block * np.eye(nc)
        rhs[si] = Gs[i].T @ (w.w_R * (d.r_R - d.s) + w.w_L * (d.r_L - d.s))
    return np.linalg.solve(A, rhs)


@given(game_cases(bounded=False))
def test_unbounded_equilibrium_exact_equals_stacked(case) -> None:
    wg, d = case
    r = ExactSolver().solve(wg, d)
    assert r.status is Status.SOLVED
    ref = stacked_nash_from_definition(wg, d)
    assert rel(r.U, ref) <= STACKED_RTOL
    s = StackedSolver().solve(wg, d)
    assert s.status is Status.SOLVED
    assert rel(s.U, ref) <= STACKED_RTOL
    xc, status, _ = solve_box_qp_clarabel(wg.M, wg.rhs(d), None)
    assert status == "Solved"
    assert agrees_with_clarabel(wg.M, wg.rhs(d), r.U, xc, None, QP_VS_CLARABEL_RTOL)


@given(game_cases())
def test_exact_equals_clarabel(case) -> None:
    wg, d = case
    tm = wg.game.theta_max
    r = ExactSolver().solve(wg, d)
    c = ClarabelSolver().solve(wg, d)
    assert r.status is Status.SOLVED and c.status is Status.SOLVED
    if tm is not None:
        assert np.all(np.abs(r.U) <= tm)
    assert agrees_with_clarabel(wg.M, wg.rhs(d), r.U, c.U, tm, QP_VS_CLARABEL_RTOL)


@given(game_cases(bounded=True), st.integers(0, 2**32 - 1))
def test_exact_equals_clarabel_strictly_complementary(case, seed) -> None:
    """The game's own Hessian with a right-hand side built from a chosen solution whose
    bounds are strictly complementary: the potential QP returns that solution (1e-10),
    and Clarabel agrees to 1e-8 or within its own certified error bound (with small
    effort weights cond(M) reaches ~1e3 and Clarabel's tol 1e-12 gives ~2e-8)."""
    wg, _ = case
    tm = wg.game.theta_max
    n = wg.M.shape[0]
    rng = np.random.default_rng(seed)
    W = rng.integers(-1, 2, n)
    x = np.where(W == 0, rng.uniform(-0.9, 0.9, n) * tm, W * tm)
    mu = rng.uniform(0.1, 10.0, n) * np.linalg.norm(wg.M, 2)
    b = wg.M @ x + np.where(W == 0, 0.0, W * mu)
    r = wg.qp.solve(b)
    assert rel(r.x, x) <= 1e-10
    xc, status, _ = solve_box_qp_clarabel(wg.M, b, tm)
    assert status == "Solved"
    assert agrees_with_clarabel(wg.M, b, r.x, xc, tm, QP_VS_CLARABEL_RTOL)


@given(game_cases())
def test_equilibrium_is_mutual_best_response(case) -> None:
    """The definition: each agent's moves are its exact best response to the other's."""
    wg, d = case
    U = ExactSolver().solve(wg, d).U
    nc = wg.game.n_control
    for i in range(2):
        br = wg.best_response(i, U, d)
        assert rel(br, U[i * nc:(i + 1) * nc]) <= 1e-8


@given(game_cases())
def test_certificate_at_exact_solution(case) -> None:
    wg, d = case
    U = ExactSolver().solve(wg, d).U
    cert = wg.certificate(U, d)
    assert isinstance(cert, Certificate)
    assert cert.is_nash()
    assert cert.nash_gap <= NASH_GAP_RTOL * max(1.0, *map(abs, cert.costs))
    assert cert.kkt_residual <= KKT_ATOL * max(1.0, float(np.max(np.abs(wg.rhs(d)))))
    assert cert.costs == pytest.approx(wg.costs(U, d), rel=1e-15)
    assert cert.nash_gap == max(cert.gaps) and min(cert.gaps) >= 0.0


@given(game_cases(), st.integers(0, 2**32 - 1), st.sampled_from([0, 1]),
       st.floats(0.05, 1.0))
def test_nash_gap_positive_at_perturbed_point(case, seed, i, size) -> None:
    """Agent i deviates by delta (inside the box): its gap is J_i(U* + delta) - J_i(U*)
    >= blk w_itheta |delta|^2 (optimality of U*_i plus the quadratic term)."""
    wg, d = case
    g, nc = wg.game, wg.game.n_control
    tm = g.theta_max
    U = ExactSolver().solve(wg, d).U
    si = slice(i * nc, (i + 1) * nc)
    v = np.random.default_rng(seed).normal(size=nc)
    target = U[si] + size * v / np.linalg.norm(v)
    if tm is not None:
        target = np.clip(target, -tm, tm)
    delta = target - U[si]
    V = U.copy()
    V[si] = target
    cert = wg.certificate(V, d)
    w = (wg.w_H, wg.w_A)[i]
    lower = g.block * w.w_theta * float(delta @ delta)
    J0, J1 = wg.costs(U, d)[i], wg.costs(V, d)[i]
    scale = max(1.0, abs(J0))
    assert cert.gaps[i] >= lower * (1 - 1e-9) - 1e-9 * scale
    assert cert.gaps[i] == pytest.approx(J1 - J0, rel=1e-6, abs=1e-9 * scale)
    if lower > 10 * NASH_GAP_RTOL * max(1.0, abs(J1), abs(wg.costs(V, d)[1 - i])):
        assert not cert.is_nash()
    assert cert.kkt_residual > 0 or float(delta @ delta) == 0.0


# ------------------------------------------------------------------- inactive agents
@given(game_cases(), st.sampled_from([0, 1]), st.floats(0.05, 5.0))
def test_agent_with_zero_path_weight_does_nothing(case, i, w_theta) -> None:
    """q_i = 0: agent i's best response is U_i = 0; the other plays its best response to 0."""
    wg0, d = case
    ws = [wg0.w_H, wg0.w_A]
    ws[i] = Weights(0.0, 0.0, w_theta)
    wg = wg0.game.weighted(*ws)
    assert wg.active[i] is False and wg.active[1 - i] is True
    nc = wg.game.n_control
    U = ExactSolver().solve(wg, d).U
    np.testing.assert_array_equal(U[i * nc:(i + 1) * nc], 0.0)
    j = 1 - i
    Uj_ref = own_qp_clarabel(wg, j, np.zeros(2 * nc), d)
    Hj, cj = own_qp(wg, j, np.zeros(2 * nc), d)
    assert agrees_with_clarabel(Hj, cj, U[j * nc:(j + 1) * nc], Uj_ref, wg.game.theta_max,
                                BEST_RESPONSE_RTOL)
    assert wg.certificate(U, d).is_nash()
    np.testing.assert_array_equal(wg.best_response(i, U + 0.3, d), 0.0)


def test_both_agents_inactive_gives_zero() -> None:
    g = default_game("neutral")
    wg = g.weighted(Weights(0.0, 0.0), Weights(0.0, 0.0, 2.0))
    d = update_data(g, np.ones(8) * 0.1, 60.0, True, 0)
    r = ExactSolver().solve(wg, d)
    np.testing.assert_array_equal(r.U, 0.0)
    assert wg.certificate(r.U, d).nash_gap == 0.0


# -------------------------------------------------------------------- best responses
def own_qp(wg: WeightedGame, i: int, U: np.ndarray, d: UpdateData
           ) -> tuple[np.ndarray, np.ndarray]:
    """Agent i's own QP from eq. 3 (not from WeightedGame): min 1/2 V'HV - c'V."""
    g, nc = wg.game, wg.game.n_control
    w = (wg.w_H, wg.w_A)[i]
    Gi, Gj = (g.G_H, g.G_A)[i], (g.G_H, g.G_A)[1 - i]
    Uj = U[(1 - i) * nc:(2 - i) * nc]
    base = d.s + Gj @ Uj
    H = 2 * (w.q * Gi.T @ Gi + w.w_theta * g.block * np.eye(nc))
    c = 2 * Gi.T @ (w.w_R * (d.r_R - base) + w.w_L * (d.r_L - base))
    return H, c


def own_qp_clarabel(wg: WeightedGame, i: int, U: np.ndarray, d: UpdateData) -> np.ndarray:
    H, c = own_qp(wg, i, U, d)
    x, status, _ = solve_box_qp_clarabel(H, c, wg.game.theta_max)
    assert status in ("Solved", "AlmostSolved")
    return x


@given(game_cases(), st.sampled_from([0, 1]), st.integers(0, 2**32 - 1))
def test_best_response_equals_clarabel_on_own_qp(case, i, seed) -> None:
    wg, d = case
    nc = wg.game.n_control
    rng = np.random.default_rng(seed)
    U = rng.uniform(-1.0, 1.0, 2 * nc)
    br = wg.best_response(i, U, d)
    H, c = own_qp(wg, i, U, d)
    assert agrees_with_clarabel(H, c, br, own_qp_clarabel(wg, i, U, d), wg.game.theta_max,
                                BEST_RESPONSE_RTOL)
    # and it is no worse than random feasible alternatives
    tm = wg.game.theta_max or 2.0
    V = U.copy()
    V[i * nc:(i + 1) * nc] = br
    J_br = wg.costs(V, d)[i]
    for _ in range(5):
        V[i * nc:(i + 1) * nc] = rng.uniform(-tm, tm, nc)
        assert J_br <= wg.costs(V, d)[i] + 1e-12 * max(1.0, abs(J_br))


@given(game_cases(bounded=False), st.sampled_from([0, 1]), st.integers(0, 2**32 - 1))
def test_unbounded_best_response_closed_form(case, i, seed) -> None:
    wg, d = case
    U = np.random.default_rng(seed).uniform(-1.0, 1.0, 2 * wg.game.n_control)
    H, c = own_qp(wg, i, U, d)
    assert rel(wg.best_response(i, U, d), np.linalg.solve(H, c)) <= STACKED_RTOL


# ------------------------------------------------------- batched forms used in runs
@given(st.sampled_from(MODES), weights(), weights(), states(), st.floats(0.0, 200.0),
       st.sampled_from([None, 0.5, 1.0]))
def test_rhs_from_path_shape_equals_rhs(mode, w_H, w_A, x0, X0, tm) -> None:
    """rhs_sigma (the closed loop's fast path, r_L = -r_R = A sigma) = rhs(d)."""
    g = with_bound(default_game(mode), tm)
    wg = g.weighted(w_H, w_A)
    d = update_data(g, x0, X0, True, 0)
    A = Scenario().offset
    b = wg.rhs_sigma((d.r_L / A) @ g.G, x0, A)
    ref = wg.rhs(d)
    assert np.max(np.abs(b - ref)) <= 1e-12 * max(1.0, float(np.max(np.abs(ref))))


@given(game_cases(scenario=True), st.integers(1, 6), st.integers(0, 2**32 - 1))
def test_costs_and_certificates_batched_equal_single(case, K, seed) -> None:
    wg, d = case
    g, nc = wg.game, wg.game.n_control
    rng = np.random.default_rng(seed)
    tm = g.theta_max
    U_star = ExactSolver().solve(wg, d).U
    Us = [U_star] + [np.clip(U_star + rng.normal(size=2 * nc) * rng.choice([1e-3, 0.3]),
                             -(tm or 9.0), tm or 9.0) for _ in range(K - 1)]
    U = np.array(Us)
    S = np.repeat(d.s[None], K, axis=0)
    R = np.repeat(d.r_L[None], K, axis=0)
    B = np.repeat(wg.rhs(d)[None], K, axis=0)
    Jb = wg.costs_batch(U, S, R)
    J, kkt, gap = wg.certify_batch(U, S, R, B)
    np.testing.assert_array_equal(J, Jb)
    for k in range(K):
        c = wg.certificate(U[k], d)
        scale = max(1.0, *map(abs, c.costs))
        assert J[k] == pytest.approx(c.costs, rel=1e-12, abs=1e-12)
        assert kkt[k] == pytest.approx(c.kkt_residual, rel=1e-9, abs=1e-12)
        assert abs(gap[k] - c.nash_gap) <= 1e-9 * scale
    assert gap[0] <= NASH_GAP_RTOL * max(1.0, float(np.max(np.abs(J[0]))))
