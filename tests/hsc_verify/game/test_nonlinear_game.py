"""Tests of the nonlinear prediction and the nonlinear game (game/nl_prediction.py, nl_game.py).

Oracles:
- the linear game's own ZOH matrices (the prediction's linear part is them,
  bit for bit) and its residual M U - b (the small-amplitude limit);
- CVODES at rtol 1e-12 (plant/nonlinear.py) for the ETD2RK prediction, and the
  scheme's own order in the step (1 vs 2 substeps);
- scaling laws: with the Fiala tyre the first nonlinear term is quadratic in the
  slip, so the relative prediction difference shrinks like a; with
  ``plant.tyre = linear`` only the kinematics (sin, cos, atan2) remain, of
  third order: the relative difference shrinks like a^2; the game's
  equilibrium difference shrinks like a^2 (Fiala);
- central differences of the costs J_i for the residual F, CasADi's dense
  Jacobian for its Jacobian-vector products;
- mirror symmetry: the model is odd in (x, u), so (x0, w) -> (-x0, 1 - w)
  mirrors the equilibrium U -> -U;
- the certificate: tight at Newton's solution, positive off the equilibrium.
"""

from __future__ import annotations

import numpy as np
import pytest

from hsc_verify.analysis.nl_game import amplitude_study, fit_order
from hsc_verify.config import ConfigError, load_config
from hsc_verify.game.nl_game import NLGameSettings, NLUpdateData
from hsc_verify.game.nl_prediction import NonlinearPrediction, phi_functions, prediction_error
from hsc_verify.params import Weights
from hsc_verify.sim import Setup
from hsc_verify.solvers.nl_newton import NLNewtonSettings, NLNewtonSolver
from tests.hsc_verify.game.nl_cases import linear_run, nl_setup, nl_weighted, update_at
from tests.tolerances import (
    NASH_GAP_RTOL,
    NL_FD_RTOL,
    NL_JVP_RTOL,
    NL_KKT_ATOL,
    NL_MIRROR_ATOL,
    NL_ORDER_ATOL,
    NL_PREDICTION_ATOL,
)

AMPLITUDES = np.array([0.4, 0.2, 0.1, 0.05])


def _newton(tol: float = 1e-11) -> NLNewtonSolver:
    return NLNewtonSolver(NLNewtonSettings(max_iter=50, tol=tol))


# ------------------------------------------------------------------ the prediction
def test_linear_part_is_the_horizon_games_zoh_bit_for_bit() -> None:
    s = nl_setup()
    pred = s.nl_game.prediction
    dp = s.plant.discrete(s.mpc.dt)
    np.testing.assert_array_equal(pred.Ad, dp.Ad)
    np.testing.assert_array_equal(pred.Bd, dp.Bd[:, :2])
    assert pred.rows == (4, 5, 7)  # v_y, r, y: the column and psi rows are linear
    trail = Setup.build(load_config(sets=["mpc.prediction=nonlinear", "plant.road_torque=trail"]),
                        "neutral")
    assert NonlinearPrediction.build(trail.plant, trail.mpc).rows == (3, 4, 5, 7)


def test_phi_functions_against_their_series() -> None:
    A = np.array([[-2.0, 1.0], [0.0, -0.5]])
    h = 0.1
    P1, P2 = phi_functions(A, h)
    S1, S2, term = np.zeros((2, 2)), np.zeros((2, 2)), np.eye(2)
    fact = 1.0
    for k in range(30):  # h phi1 = sum h^(k+1) A^k/(k+1)!, h phi2 = sum h^(k+1) A^k/(k+2)!
        S1 += h * term / (fact * (k + 1))
        S2 += h * term / (fact * (k + 1) * (k + 2))
        term = term @ (A * h)
        fact *= k + 1
    np.testing.assert_allclose(P1, S1, rtol=1e-13)
    np.testing.assert_allclose(P2, S2, rtol=1e-13)
    with pytest.raises(ValueError, match="h = 0"):
        phi_functions(A, 0.0)


def _prediction_difference(tyre: str) -> np.ndarray:
    """Relative max |y_nl - y_lin| of the prediction from a x0 with moves a U, per amplitude."""
    s = Setup.build(load_config(sets=[f"plant.tyre={tyre}"]), "neutral")
    pred = NonlinearPrediction.build(s.plant, s.mpc)
    rng = np.random.default_rng(3)
    x0, U = 0.02 * rng.standard_normal(8), 0.3 * rng.standard_normal(40)
    x0[7] = 0.5
    out = []
    for a in AMPLITUDES:
        y_lin = s.game.Phi @ (a * x0) + s.game.G @ (a * U)
        y_nl = pred.trajectory(a * x0, a * U)[:, 7]
        out.append(np.max(np.abs(y_nl - y_lin)) / np.max(np.abs(y_lin)))
    return np.array(out)


def test_prediction_tends_to_the_linear_one_fiala_like_a() -> None:
    """Fiala: the |tan a| tan a term is quadratic, relative to the signal O(a)."""
    p, _ = fit_order(AMPLITUDES, _prediction_difference("fiala"))
    assert abs(p - 1.0) <= NL_ORDER_ATOL


def test_with_linear_tyres_only_the_kinematics_differ_and_vanish_like_a2() -> None:
    """plant.tyre = linear: sin psi, cos psi, atan2, cos delta are cubic: relative O(a^2)."""
    rel = _prediction_difference("linear")
    p, _ = fit_order(AMPLITUDES, rel)
    assert abs(p - 2.0) <= NL_ORDER_ATOL
    assert rel[-1] < 1e-3


def test_etd2rk_against_cvodes_on_scenario_states() -> None:
    s = nl_setup()
    r = linear_run("neutral", 0.2, 0.2)
    rows = [0, 150, 220]
    x9 = np.array([np.append(r.x[j * 10 - 1], r.X[j * 10 - 1]) if j else np.zeros(9)
                   for j in rows])
    e1 = prediction_error(s.nl_game.prediction, x9, r.U[rows])
    assert e1.y_error.max() <= NL_PREDICTION_ATOL
    assert e1.y_error.max() < 0.01 * e1.y_error_linear.max()  # far better than the ZOH model
    pred2 = NonlinearPrediction.build(s.plant, s.mpc, substeps=2)
    e2 = prediction_error(pred2, x9, r.U[rows])
    order = np.log2(e1.y_error.max() / e2.y_error.max())
    assert abs(order - 2.0) <= 0.3
    with pytest.raises(ValueError, match="must match"):
        prediction_error(pred2, x9, r.U[rows[:2]])


# -------------------------------------------------------------------- the residual
def test_residual_is_the_halved_normalised_cost_gradient() -> None:
    s = nl_setup()
    wg = nl_weighted(0.2, 0.8)
    d = update_at(s, linear_run("neutral", 0.2, 0.8), 200)
    U = 0.4 * np.random.default_rng(0).standard_normal(40)
    F = wg.residual(U, d)
    h = 1e-5
    for i, w in enumerate((wg.w_H, wg.w_A)):
        for c in range(i * 20, i * 20 + 20, 7):
            Up, Um = U.copy(), U.copy()
            Up[c] += h
            Um[c] -= h
            g = (wg.costs(Up, d)[i] - wg.costs(Um, d)[i]) / (2 * h)
            assert g / (2 * w.q) == pytest.approx(F[c], rel=NL_FD_RTOL,
                                                  abs=NL_FD_RTOL * max(1.0, abs(F[c])))


def test_jvp_is_the_jacobian_times_v() -> None:
    s = nl_setup()
    wg = nl_weighted(0.2, 0.8)
    d = update_at(s, linear_run("neutral", 0.2, 0.8), 200)
    rng = np.random.default_rng(1)
    U, v = 0.3 * rng.standard_normal(40), rng.standard_normal(40)
    J = wg.jacobian(U, d)
    np.testing.assert_allclose(wg.jvp(U, d, v), J @ v, rtol=NL_JVP_RTOL,
                               atol=NL_JVP_RTOL * np.abs(J).max())
    assert np.abs(J - J.T).max() > 1e-6 * np.abs(J).max()  # no potential: not symmetric


def test_small_amplitude_residual_is_the_linear_games() -> None:
    s = nl_setup()
    wg, lw = nl_weighted(0.2, 0.8), s.weighted(s.human(0.2), s.automation(0.8))
    a = 1e-4
    d = s.update_data(np.zeros(8), 40.0)
    from hsc_verify.game.potential import UpdateData

    dl = UpdateData(a * d.s, a * d.r_R, a * d.r_L)
    dn = NLUpdateData.from_paths(np.zeros(8), a * d.r_L)
    U = a * np.random.default_rng(2).standard_normal(40)
    Fl = lw.residual(U, dl)
    assert np.abs(wg.residual(U, dn) - Fl).max() <= 1e-3 * np.abs(Fl).max()
    np.testing.assert_allclose(wg.Mdiag, np.diag(lw.M), rtol=1e-12)


def test_an_inactive_agent_has_identity_rows_and_no_gap() -> None:
    s = nl_setup()
    wg = s.nl_weighted(Weights(0.0, 0.0, 1.0), s.automation(0.8))
    d = update_at(s, linear_run("neutral", 0.2, 0.8), 100)
    U = 0.1 * np.random.default_rng(4).standard_normal(40)
    np.testing.assert_array_equal(wg.residual(U, d)[:20], U[:20])
    assert wg.best_response(0, U, d).U.tolist() == [0.0] * 20
    assert wg.rbar(d)[:, 0].tolist() == [0.0] * s.mpc.n_predict


# ---------------------------------------------------------- equilibrium properties
@pytest.mark.parametrize(("w_hr", "w_ar", "j"), [(0.2, 0.8, 150), (0.3, 0.3, 200)])
def test_mirror_symmetry_of_the_equilibrium(w_hr: float, w_ar: float, j: int) -> None:
    """(x0, w) -> (-x0, 1 - w) with the same (mirror-image) paths: U -> -U."""
    s = nl_setup()
    d = update_at(s, linear_run("neutral", w_hr, w_ar), j)
    dm = NLUpdateData(-d.x0, d.r_R, d.r_L)
    U = _newton().solve(nl_weighted(w_hr, w_ar), d).U
    Um = _newton().solve(nl_weighted(1.0 - w_hr, 1.0 - w_ar), dm).U
    np.testing.assert_allclose(Um, -U, rtol=0, atol=NL_MIRROR_ATOL)


def test_certificate_tight_at_the_equilibrium_and_positive_off_it() -> None:
    s = nl_setup()
    wg = nl_weighted(0.2, 0.8)
    d = update_at(s, linear_run("neutral", 0.2, 0.8), 150)
    res = _newton().solve(wg, d)
    c = wg.certificate(res.U, d)
    assert c.kkt_residual <= NL_KKT_ATOL and c.is_nash(NASH_GAP_RTOL) and c.local
    assert c.br_status == ("Solve_Succeeded", "Solve_Succeeded")
    off = wg.certificate(np.clip(res.U + 0.05, -1.0, 1.0), d)
    assert off.kkt_residual > 1e-3 and off.nash_gap > 1e-3 and not off.is_nash()


def test_the_game_difference_shrinks_like_a2() -> None:
    """issue 15 acceptance: max |U_nl - U_lin| (Fiala) of order 2 +- 0.2 (four amplitudes).

    At scenario states and paths both scaled by a, both games solved tightly
    (exact box QP, Newton to 1e-13 rad); the quantity of
    analysis.nl_game.amplitude_study, on the cached model.
    """
    s = nl_setup()
    lw = s.weighted(s.human(0.2), s.automation(0.2))
    wg = nl_weighted(0.2, 0.2)
    r = linear_run("neutral", 0.2, 0.2)
    du = []
    for a in AMPLITUDES:
        e = 0.0
        for j in (100, 200):
            x, X = a * r.x[j * 10 - 1], float(r.X[j * 10 - 1])
            d = s.update_data(x, X)
            from hsc_verify.game.potential import UpdateData

            U_lin = lw.qp.solve(lw.rhs(UpdateData(d.s, a * d.r_R, a * d.r_L))).x
            U_nl = _newton(1e-13).solve(wg, NLUpdateData.from_paths(x, a * d.r_L)).U
            assert np.abs(U_lin).max() < 1.0  # bounds inactive: the linear game is linear
            e = max(e, float(np.abs(U_nl - U_lin).max()))
        du.append(e)
    p, _ = fit_order(AMPLITUDES, np.array(du))
    assert abs(p - 2.0) <= NL_ORDER_ATOL


@pytest.mark.slow
def test_the_closed_loop_and_kinematic_orders_slow() -> None:
    cfg = load_config()
    fia = amplitude_study(cfg, "neutral", 0.2, 0.2, [0.4, 0.2, 0.1, 0.05], every=50,
                          closed_loop=True, duration=5.0)
    lin = amplitude_study(cfg, "neutral", 0.2, 0.2, [0.4, 0.2, 0.1, 0.05], every=50,
                          closed_loop=False, tyre="linear")
    assert abs(fia.order("du")[0] - 2.0) <= NL_ORDER_ATOL
    assert abs(fia.order("dy")[0] - 2.0) <= NL_ORDER_ATOL
    assert abs(lin.order("du", relative=True)[0] - 2.0) <= NL_ORDER_ATOL


# ---------------------------------------------------------------------- refusals
@pytest.mark.parametrize(("kw", "key"), [({"substeps": 0}, "nlgame.substeps"),
                                         ({"ipopt_hessian": "bfgs"}, "nlgame.ipopt_hessian"),
                                         ({"ipopt_tol": 0.0}, "nlgame.ipopt_tol")])
def test_settings_refuse_bad_values_in_one_line(kw: dict, key: str) -> None:
    with pytest.raises(ConfigError) as ei:
        NLGameSettings(**kw)
    assert ei.value.key == key and "\n" not in str(ei.value)


@pytest.mark.parametrize(("sets", "needle"), [
    (["mpc.prediction=quadratic"], "mpc.prediction = 'quadratic'"),
    (["mpc.prediction=nonlinear", "estimation.enabled=true"], "estimation.enabled"),
    (["mpc.prediction=nonlinear", "plant.motor_torque_limit=5"], "motor_torque_limit"),
])
def test_config_refuses_unmodelled_combinations(sets: list[str], needle: str) -> None:
    with pytest.raises(ConfigError) as ei:
        load_config(sets=sets)
    assert needle in str(ei.value) and "\n" not in str(ei.value)


def test_build_and_data_refusals() -> None:
    s = nl_setup()
    with pytest.raises(ValueError, match="substeps"):
        NonlinearPrediction.build(s.plant, s.mpc, substeps=0)
    d = NLUpdateData.from_paths(np.zeros(8), np.ones(100))
    assert d.r_L.shape == (2, 100) and np.array_equal(d.r_R, -d.r_L)
    with pytest.raises(ValueError):
        NLUpdateData.from_paths(np.zeros(8), np.ones((3, 100)))
