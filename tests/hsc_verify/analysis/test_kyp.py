"""KYP LMIs (issue 6): Clarabel's vectorisation, the PSD cone, tightness of the index and
the re-check of certificates (:mod:`hsc_verify.analysis.kyp`)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from hsc_verify.analysis.kyp import (
    Problem,
    Scaling,
    kyp_lmi,
    scale_system,
    solve_kyp,
    solve_sdp_timed,
)
from hsc_verify.analysis.lti import LTIArrays
from hsc_verify.analysis.passivity import DELTA, passivity_verdict, strict_certificate
from hsc_verify.analysis.ports import scaled
from hsc_verify.numerics.clarabel_ import smat, svec
from tests.hsc_verify.analysis.systems import double_lag, msd

# ---------------------------------------------------------- vectorisation
sym = arrays(np.float64, (4, 4), elements=st.floats(-10, 10)).map(lambda a: a + a.T)


@given(sym, sym)
def test_svec_roundtrip_and_inner_product(X, Y) -> None:
    np.testing.assert_allclose(smat(svec(X), 4), X, rtol=0, atol=1e-12)
    assert svec(X) @ svec(Y) == pytest.approx(np.trace(X @ Y), rel=1e-10, abs=1e-9)


def test_svec_order_is_clarabels_column_major_upper_triangle() -> None:
    S = np.array([[1.0, 2.0, 4.0], [2.0, 3.0, 5.0], [4.0, 5.0, 6.0]])
    r2 = math.sqrt(2.0)
    np.testing.assert_allclose(svec(S), [1, 2 * r2, 3, 4 * r2, 5 * r2, 6])


def test_clarabel_psd_cone_known_answer() -> None:
    """max t s.t. t I - S ⪯ 0 is λ_min(S): checks the vectorisation against the solver."""
    rng = np.random.default_rng(1)
    S = rng.normal(size=(4, 4))
    S = S + S.T
    status, x, _, _ = solve_sdp_timed(np.array([-1.0]), [], [(-S, [np.eye(4)])])
    assert status == "Solved"
    assert x[0] == pytest.approx(np.linalg.eigvalsh(S)[0], abs=1e-8)


# --------------------------------------------------------------- tightness
def test_tightness_statement_on_a_known_index() -> None:
    """G - (ν* - δ) has a strict certificate; G - (ν* + δ) has a witness (and fails the LMI)."""
    G = double_lag()
    r = passivity_verdict(G)
    assert r.below.strict
    assert r.above_witness is not None and r.above_witness[1] < 0
    assert r.above.value < 0  # the margin LMI cannot reach L ⪯ 0 above the index
    # one step further the strict certificate is lost
    far = solve_kyp(G.lti, scaled(G), Problem.STRICT_MARGIN, nu=r.index + 10 * DELTA)
    assert not far.strict


def test_recheck_catches_a_tampered_certificate() -> None:
    G = msd(1.0, 0.5, 1.0, "velocity")
    r = passivity_verdict(G)
    P = r.below.P.copy()
    assert np.max(np.linalg.eigvalsh(kyp_lmi(G.lti, P, r.below.nu))) < 0
    bad = P + 0.5 * np.max(np.abs(P)) * np.array([[0.0, 1.0], [1.0, 0.0]])
    assert np.max(np.linalg.eigvalsh(kyp_lmi(G.lti, bad, r.below.nu))) > 0


def test_index_lmi_on_a_known_index() -> None:
    """The maximisation alone finds the double lag's index -1/8, re-checked feasible."""
    G = double_lag()
    r = solve_kyp(G.lti, scaled(G), Problem.IFP, bounded=False)
    assert r.status in ("Solved", "AlmostSolved")
    assert r.value == pytest.approx(-0.125, abs=1e-6)
    assert r.lam_max_L <= 1e-7 * r.L_scale


def test_strict_certificate_below_the_index_is_strict_in_both_coordinates() -> None:
    G = msd(2.0, 0.7, 5.0, "velocity")
    r = strict_certificate(G, -1e-3)
    assert r.strict and r.nu == -1e-3
    assert r.lam_min_P_orig > 0
    assert np.max(np.linalg.eigvalsh(kyp_lmi(G.lti, r.P, r.nu))) < 0


# ------------------------------------------------------------- one builder
@pytest.mark.parametrize("scaling", list(Scaling))
@pytest.mark.parametrize("dt", [0.0, 0.1])
def test_scaled_lmi_is_a_congruence_of_the_original(dt: float, scaling: Scaling) -> None:
    """L(P, ν, ρ) = Wᵀ L_s(P_s, ν/g, ρg) W, W = diag(T⁻¹, √g I): one builder, both domains."""
    rng = np.random.default_rng(3)
    A = rng.normal(size=(4, 4))
    A = A / (1.2 * np.max(np.abs(np.linalg.eigvals(A)))) if dt else A - 3.0 * np.eye(4)
    S = LTIArrays(A * [1.0, 1e2, 1.0, 1e-2], rng.normal(size=(4, 2)) * 30.0,
                  rng.normal(size=(2, 4)), rng.normal(size=(2, 2)), dt)
    Z = scale_system(S, scaling)
    X = rng.normal(size=(4, 4))
    P_s = X @ X.T
    nu, rho = 0.3, -0.2
    W = np.diag(np.r_[1.0 / Z.t, np.full(2, math.sqrt(Z.g))])
    L = kyp_lmi(S, Z.unscale(P_s), nu, rho)
    Ls = W.T @ kyp_lmi(Z, P_s, nu / Z.g, rho * Z.g) @ W
    np.testing.assert_allclose(L, Ls, rtol=1e-10, atol=1e-10 * np.max(np.abs(L)))
    np.testing.assert_allclose(Z.scale(Z.unscale(P_s)), P_s, rtol=1e-14)


def test_strict_margin_in_discrete_time_is_tight_at_the_index() -> None:
    """G(z) = 1 + 0.5/(z − 0.5): index min Re G(e^{jθ}) = 2/3 at θ = π; strict below, not above."""
    S = LTIArrays(np.array([[0.5]]), np.array([[1.0]]), np.array([[0.5]]), np.array([[1.0]]), 1.0)
    Z = scale_system(S)
    below = solve_kyp(S, Z, Problem.STRICT_MARGIN, nu=2 / 3 - 1e-3)
    above = solve_kyp(S, Z, Problem.STRICT_MARGIN, nu=2 / 3 + 1e-3)
    assert below.strict and below.value > 0 and below.lam_max_L_orig < 0
    assert not above.strict and above.value < 0
    ifp = solve_kyp(S, Z, Problem.IFP)
    assert ifp.value == pytest.approx(2 / 3, abs=1e-7) and ifp.ok
