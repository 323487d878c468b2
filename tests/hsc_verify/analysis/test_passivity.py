"""Passivity (issue 6): known answers, the verdict's certificates and witnesses, and
LMI-vs-sweep agreement over random parameters (:mod:`hsc_verify.analysis.passivity`).

The report's smoke tests are in ``tests/hsc_verify/reports/test_passivity.py``."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import event, given
from hypothesis import strategies as st

from hsc_verify.analysis.kyp import kyp_lmi
from hsc_verify.analysis.passivity import (
    DELTA,
    ifp_index,
    passivity_verdict,
    port_sweep,
    saturated_storage,
)
from hsc_verify.analysis.ports import energy_certificate, port_system
from hsc_verify.analysis.verdicts import PassivityVerdict
from hsc_verify.params import Impedances, PlantParams
from hsc_verify.testing import impedances, plant_params
from tests.hsc_verify.analysis.systems import double_lag, msd

# An exact (closed-form) storage is checked to rounding: |PB - C'| relative to |C| and
# lambda_max(A'P + PA) relative to |P| |A| are a few eps.
EXACT_CERT_TOL = 1e-12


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
    L = kyp_lmi(G.lti, np.diag([k, m]))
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
    G = double_lag()
    r = passivity_verdict(G)
    assert r.verdict == "not passive"
    assert r.index == pytest.approx(-0.125, abs=1e-7)
    assert r.sweep.w_min == pytest.approx(math.sqrt(3.0), rel=1e-5)
    assert r.tight


def test_feedthrough_index_equals_D() -> None:
    """Velocity-output MSD plus feedthrough d: IFP index exactly d."""
    d = 0.3
    G = msd(1.0, 0.4, 2.0, "velocity", D=d)
    nu, _, _ = ifp_index(G)
    assert nu == pytest.approx(d, abs=1e-7)
    r = passivity_verdict(G)
    assert r.verdict == "passive" and r.tight and r.agree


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
    sw = port_sweep(msd(m, b, k, "position"))
    ref = -1.0 / (2 * b * math.sqrt(k / m))  # u/(u^2 + (b w)^2) is smallest at u = -b w
    assert sw.nu == pytest.approx(ref, rel=2e-2)
    assert sw.nu < 0


# ------------------------------------------------------------ typed verdicts
def test_verdicts_are_typed_and_compare_as_text() -> None:
    r = passivity_verdict(msd(1.0, 0.5, 1.0, "position"))
    assert r.verdict is PassivityVerdict.NOT_PASSIVE and r.verdict == "not passive"
    assert f"{r.verdict}" == "not passive"
    r = passivity_verdict(msd(1.0, 0.5, 1.0, "velocity"))
    assert r.verdict is PassivityVerdict.PASSIVE


def test_unstable_minimal_port_is_not_passive_with_its_mode() -> None:
    """Issue 13: an unstable minimal system is provably not passive; the witness is its
    unstable mode (closed form: 1/(s - 0.5), pole 0.5)."""
    from tests.hsc_verify.analysis.systems import one_port

    r = passivity_verdict(one_port([[0.5]], [1.0], [1.0]))
    assert not r.stable and r.verdict is PassivityVerdict.NOT_PASSIVE
    assert r.general is not None and r.general.witness is not None
    w = r.general.witness
    assert w.kind == "unstable mode"
    assert w.mode is not None and abs(w.mode.eigenvalue - 0.5) < 1e-12


def test_saturated_storage_is_the_spring_energy_below_the_limit() -> None:
    p = PlantParams(motor_torque_limit=None)
    z = Impedances.from_ratio(3.0, 0.5, 1.0)
    x = np.array([[0.01, 0.2, 0.02, -0.1]])
    n = p.belt_ratio
    ref = (0.5 * p.J1 * 0.2**2 + 0.5 * p.J2 * 0.1**2 + 0.5 * p.K_T * 0.01**2
           + 0.5 * z.k_A * (n * 0.02) ** 2)
    assert saturated_storage(p, z, x)[0] == pytest.approx(ref, rel=1e-14)
