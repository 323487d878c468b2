"""The steering column's ports (issue 6): structural reduction, the port models against the
plant, the mechanical-energy storage, PBH minimality (:mod:`hsc_verify.analysis.ports`)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from hsc_verify.analysis.ports import (
    PortSystem,
    energy_certificate,
    pbh_margin,
    port_system,
    reduce_structural,
    scaled,
)
from hsc_verify.params import Impedances, PlantParams
from hsc_verify.plant.linear import STATES, linear_plant
from hsc_verify.testing import impedances, plant_params
from tests.hsc_verify.analysis.systems import msd

# An exact (closed-form) storage is checked to rounding: |PB - C'| relative to |C| and
# lambda_max(A'P + PA) relative to |P| |A| are a few eps.
EXACT_CERT_TOL = 1e-12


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


def test_pbh_margin_detects_a_hidden_mode() -> None:
    G = msd(1.0, 0.5, 2.0, "velocity")
    assert min(pbh_margin(G.A, G.B, G.C)) > 1e-3
    A = np.block([[G.A, np.zeros((2, 1))], [np.zeros((1, 2)), -np.ones((1, 1))]])
    B = np.vstack([G.B, [[0.0]]])  # the third mode is neither driven nor seen
    C = np.hstack([G.C, [[0.0]]])
    ctr, obs = pbh_margin(A, B, C)
    assert ctr < 1e-12 and obs < 1e-12


def test_scaling_keeps_the_frequency_response() -> None:
    """G_s(s) = G(omega0 s): the scaled realization has the same values on the jw axis."""
    ps = port_system(PlantParams(road_torque="trail"), Impedances.from_ratio(3.0, 0.5, 0.3),
                     "hand")
    S = scaled(ps)
    Gs = PortSystem("scaled", S.A, S.B, S.C, S.D, ps.states)
    w = np.geomspace(0.01, 1e4, 40)
    np.testing.assert_allclose(Gs.response(w / S.w0), ps.response(w), rtol=1e-9,
                               atol=1e-14)
