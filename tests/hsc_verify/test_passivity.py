"""Passivity (issue 6): Clarabel's vectorisation, known answers, tightness, certificate
re-checks, the ports' construction, and LMI-vs-sweep agreement over random parameters."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import event, given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from hsc_verify.analysis.passivity import (
    DELTA,
    PassivitySettings,
    PortSystem,
    _solve_sdp,
    energy_certificate,
    frequency_sweep,
    ifp_index,
    kyp_matrix,
    margin_lmi,
    passivity_report,
    passivity_verdict,
    port_system,
    reduce_structural,
    smat,
    svec,
)
from hsc_verify.params import Impedances, PlantParams
from hsc_verify.plant.linear import STATES, linear_plant
from hsc_verify.testing import impedances, plant_params

# An exact (closed-form) storage is checked to rounding: |PB - C'| relative to |C| and
# lambda_max(A'P + PA) relative to |P| |A| are a few eps.
EXACT_CERT_TOL = 1e-12


def _sys(A, B, C, D=0.0, name="test") -> PortSystem:
    A = np.atleast_2d(np.asarray(A, float))
    n = A.shape[0]
    return PortSystem(name, A, np.asarray(B, float).reshape(n, 1),
                      np.asarray(C, float).reshape(1, n), np.array([[float(D)]]),
                      tuple(f"x{i}" for i in range(n)))


def msd(m: float, b: float, k: float, output: str, D: float = 0.0) -> PortSystem:
    """Mass-spring-damper, force input (N), velocity (m/s) or position (m) output."""
    A = [[0.0, 1.0], [-k / m, -b / m]]
    B = [0.0, 1.0 / m]
    C = [0.0, 1.0] if output == "velocity" else [1.0, 0.0]
    return _sys(A, B, C, D, f"msd-{output}")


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
    status, x, _ = _solve_sdp(np.array([-1.0]), [], [(-S, [np.eye(4)])])
    assert status == "Solved"
    assert x[0] == pytest.approx(np.linalg.eigvalsh(S)[0], abs=1e-8)


# ------------------------------------------------------------ known answers
def test_msd_velocity_output_is_passive_with_exact_energy_certificate() -> None:
    m, b, k = 2.0, 0.7, 5.0
    G = msd(m, b, k, "velocity")
    r = passivity_verdict(G, energy_P=np.diag([k, m]))
    assert r.verdict == "passive"
    assert r.index == 0.0 and r.sweep.nu == pytest.approx(0.0, abs=1e-12)
    assert r.agree and r.tight
    assert r.energy[0] <= EXACT_CERT_TOL and r.energy[1] <= EXACT_CERT_TOL
    # the energy matrix itself: L(P, 0) = diag(0, -2b, 0) exactly
    L = kyp_matrix(G.A, G.B, G.C, G.D, np.diag([k, m]))
    np.testing.assert_allclose(L, np.diag([0.0, -2 * b, 0.0]), atol=1e-14)


def test_msd_position_output_is_not_passive_with_witness() -> None:
    m, b, k = 1.0, 0.5, 1.0
    G = msd(m, b, k, "position")
    r = passivity_verdict(G)
    assert r.verdict == "not passive"
    w, re = r.witness
    assert w > math.sqrt(k / m)  # Re G < 0 exactly above the natural frequency
    den = (k - m * w * w) ** 2 + (b * w) ** 2
    assert re == pytest.approx((k - m * w * w) / den, rel=1e-12) and re < 0
    # index = min over omega of (k - m w^2)/((k - m w^2)^2 + b^2 w^2), found by a fine grid
    wg = np.linspace(1.0, 3.0, 200001)
    ref = np.min((k - m * wg**2) / ((k - m * wg**2) ** 2 + (b * wg) ** 2))
    assert r.index == pytest.approx(ref, abs=1e-7)
    assert r.agree and r.tight


def test_double_lag_known_index() -> None:
    """G = 1/(s+1)^2: Re G = (1 - w^2)/(1 + w^2)^2, minimum -1/8 at w = sqrt(3)."""
    G = _sys([[-1.0, 1.0], [0.0, -1.0]], [0.0, 1.0], [1.0, 0.0])
    r = passivity_verdict(G)
    assert r.verdict == "not passive"
    assert r.index == pytest.approx(-0.125, abs=1e-7)
    assert r.sweep.w_min_finite == pytest.approx(math.sqrt(3.0), rel=1e-5)
    assert r.tight


def test_feedthrough_index_equals_D() -> None:
    """Velocity-output MSD plus feedthrough d: IFP index exactly d."""
    d = 0.3
    G = msd(1.0, 0.4, 2.0, "velocity", D=d)
    nu, _, _ = ifp_index(G)
    assert nu == pytest.approx(d, abs=1e-7)
    r = passivity_verdict(G)
    assert r.verdict == "passive" and r.tight and r.agree


# --------------------------------------------------------------- tightness
def test_tightness_statement_on_a_known_index() -> None:
    """G - (ν* - δ) has a strict certificate; G - (ν* + δ) has a witness (and fails the LMI)."""
    G = _sys([[-1.0, 1.0], [0.0, -1.0]], [0.0, 1.0], [1.0, 0.0])
    r = passivity_verdict(G)
    assert r.below.strict
    assert r.above_witness is not None and r.above_witness[1] < 0
    assert r.above.value < 0  # the margin LMI cannot reach L ⪯ 0 above the index
    # one step further the strict certificate is lost
    far = margin_lmi(G, r.index + 10 * DELTA)
    assert not far.strict


def test_recheck_catches_a_tampered_certificate() -> None:
    G = msd(1.0, 0.5, 1.0, "velocity")
    r = passivity_verdict(G)
    P = r.below.P.copy()
    assert np.max(np.linalg.eigvalsh(kyp_matrix(G.A, G.B, G.C, G.D, P, r.below.nu))) < 0
    bad = P + 0.5 * np.max(np.abs(P)) * np.array([[0.0, 1.0], [1.0, 0.0]])
    assert np.max(np.linalg.eigvalsh(kyp_matrix(G.A, G.B, G.C, G.D, bad, r.below.nu))) > 0


# ------------------------------------------------------------------- ports
def test_ports_drop_the_unobservable_vehicle_states() -> None:
    p = PlantParams()
    z = Impedances.from_ratio(3.0, 0.5, 1.0)
    h = port_system(p, z, "hand")
    assert h.states == STATES[:4] and set(h.dropped) == {"v_y", "r", "psi", "y"}
    ht = port_system(replace(p, road_torque="trail"), z, "hand")
    assert ht.states == STATES[:6] and set(ht.dropped) == {"psi", "y"}


def test_structural_reduction_keeps_the_transfer_function() -> None:
    p = PlantParams(road_torque="trail")
    z = Impedances.from_ratio(3.0, 0.5, 0.1)
    ps = port_system(p, z, "hand")
    A, B, C = ps.full
    full = PortSystem("full", A, B, C, np.zeros((1, 1)), STATES)
    w = np.geomspace(0.01, 1e4, 50)
    np.testing.assert_allclose(ps.response(w), full.response(w), rtol=1e-9, atol=1e-14)
    *_, drop = reduce_structural(A, B, C)
    assert list(drop) == [STATES.index("psi"), STATES.index("y")]


def test_hand_port_with_the_human_reattached_is_the_plant() -> None:
    """Closing τ_hand = −k_H θ_SW − b_H ω_SW around the hand port gives the plant's A."""
    p = PlantParams(road_torque="trail")
    z = Impedances.from_ratio(3.0, 0.5, 10.0)
    A, B, _ = port_system(p, z, "hand").full
    F = np.zeros((1, 8))
    F[0, 0], F[0, 1] = -z.k_H, -z.b_H
    np.testing.assert_allclose(A + B @ F, linear_plant(p, z).A, rtol=1e-13, atol=1e-9)


def test_motor_added_input_is_the_road_torque_channel() -> None:
    p = PlantParams(belt_ratio=2.0)
    z = Impedances.from_ratio(3.0, 0.5, 1.0)
    _, B, _ = port_system(p, z, "motor_added").full
    np.testing.assert_allclose(B[:, 0], 2.0 * linear_plant(p, z).B[:, 2], rtol=1e-14)


@given(plant_params(), impedances(), st.sampled_from(["hand", "motor", "motor_added"]))
def test_energy_is_an_exact_certificate(p, z, port) -> None:
    ps = port_system(p, z, port)
    P = energy_certificate(p, z, port)
    assert np.max(np.abs(P @ ps.B - ps.C.T)) <= EXACT_CERT_TOL * np.max(np.abs(ps.C))
    Q = ps.A.T @ P + P @ ps.A
    # rounding scale of A'P + PA is |P| |A| (the damping may be much smaller)
    scale = np.linalg.norm(P, 2) * np.linalg.norm(ps.A, 2)
    assert np.max(np.linalg.eigvalsh(Q)) <= EXACT_CERT_TOL * scale
    assert np.min(np.linalg.eigvalsh(P)) > 0


# --------------------------------------------------------------- properties
@given(plant_params(road_torque=True), impedances(),
       st.sampled_from(["hand", "motor", "motor_added"]))
def test_lmi_verdict_agrees_with_the_sweep(p, z, port) -> None:
    """Random valid parameters: the LMI and the frequency sweep give the same answer.

    A decided verdict must agree with the sweep (same side of −δ, indices within δ).
    'inconclusive' is allowed only where a strict certificate for G + δ is below
    double precision (its margin ~1e-15 on some stiff, lightly damped parameter
    sets): then there must be no witness either, and the certified index must
    still be within 1e-4 of the sweep's.
    """
    ps = port_system(p, z, port)
    r = passivity_verdict(ps, energy_P=energy_certificate(p, z, port))
    assert r.stable
    if r.verdict == "inconclusive":
        event("inconclusive")
        assert r.witness is None and abs(r.index - r.sweep.nu) <= 1e-4, r.reason
        return
    event(r.verdict)
    assert r.agree, (r.index, r.sweep.nu)
    if r.verdict == "not passive":
        assert r.witness[1] < -DELTA
    else:
        assert r.below.strict and r.below.lam_min_P > 0
        assert r.below.schur_max < -r.below.schur_tol


def test_sweep_is_dense_enough_for_a_sharp_dip() -> None:
    """A lightly damped resonance: the refined minimum matches the closed form."""
    m, b, k = 1.0, 0.01, 100.0
    sw = frequency_sweep(msd(m, b, k, "position"))
    ref = -1.0 / (2 * b * math.sqrt(k / m))  # u/(u^2 + (b w)^2) is smallest at u = -b w
    assert sw.nu == pytest.approx(ref, rel=2e-2)
    assert sw.nu < 0


# ------------------------------------------------------------------ report
def test_small_report_is_complete(cfg, tmp_path) -> None:
    ok, secs, _ = passivity_report(cfg, tmp_path, PassivitySettings(ratio_points=5,
                                                                     energy_periods=3.0))
    for f in ("passivity.md", "passivity.json", "passivity_sweeps.png", "passivity_vs_ratio.png",
              "passivity_energy.png"):
        assert (tmp_path / f).stat().st_size > 0
    data = json.loads((tmp_path / "passivity.json").read_text())
    res = next(s for s in data["sections"] if s["title"].startswith("Passivity verdicts"))
    verdicts = {k: v["verdict"] for k, v in res["data"]["results"].items()}
    assert verdicts["hand/assistive/trail"] == "not passive"
    assert all(v == "passive" for k, v in verdicts.items() if k != "hand/assistive/trail")
    assert ok, [c.name for s in secs for c in s.checks if not (c.passed or c.finding)]


@pytest.mark.slow
def test_cli_passivity(cli, tmp_path) -> None:
    import subprocess

    r = subprocess.run([str(cli), "passivity", "--out", str(tmp_path), "--quiet"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "passivity.md").exists()
