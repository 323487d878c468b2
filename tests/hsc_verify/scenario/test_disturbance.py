"""Tests of :mod:`hsc_verify.scenario.disturbance` (conflicts.md, road disturbances).

Oracles: conflicts.md's step window round(start/sim_dt) <= k <
round((start + duration)/sim_dt) and its input columns (torque -> tau_V,
crosswind -> F_w), worked out by hand here for each case.
"""

from __future__ import annotations

import numpy as np
import pytest

from hsc_verify.config import ConfigError, load_config
from hsc_verify.scenario.disturbance import DISTURBANCE_INPUTS, Disturbance


def test_inputs_are_the_plant_inputs_in_order() -> None:
    assert DISTURBANCE_INPUTS == ("tau_V", "F_w")


@pytest.mark.parametrize(("kind", "col"), [("torque", 0), ("crosswind", 1)])
def test_steps_and_inputs_by_hand(kind: str, col: int) -> None:
    d = Disturbance(kind, 2.5, start=0.1, duration=0.05)
    assert d.steps(0.002) == (50, 75)  # 0.1 / 0.002 and 0.15 / 0.002
    assert d.active(0.002)
    u = d.inputs(100, 0.002)
    assert u.shape == (100, 2)
    want = np.zeros((100, 2))
    want[50:75, col] = 2.5
    np.testing.assert_array_equal(u, want)
    # the other column stays zero
    assert np.all(u[:, 1 - col] == 0)


def test_window_rounds_to_plant_steps_and_is_cut_at_the_run() -> None:
    # start 0.0031 s = 1.55 steps -> step 2; end 0.0131 s = 6.55 steps -> step 7 (exclusive)
    d = Disturbance("torque", -1.0, start=0.0031, duration=0.01)
    assert d.steps(0.002) == (2, 7)
    np.testing.assert_array_equal(d.inputs(10, 0.002)[:, 0],
                                  [0, 0, -1, -1, -1, -1, -1, 0, 0, 0])
    # a window running past the last step is cut there; one after it gives nothing
    np.testing.assert_array_equal(d.inputs(4, 0.002)[:, 0], [0, 0, -1, -1])
    late = Disturbance("crosswind", 300.0, start=1.0, duration=0.5)
    assert late.active(0.002)
    assert not late.inputs(100, 0.002).any()
    # an other step length moves the window with it
    assert Disturbance("crosswind", 1.0, start=0.1, duration=0.05).steps(0.01) == (10, 15)


@pytest.mark.parametrize("d", [
    Disturbance(),
    Disturbance("none", 5.0, start=0.0, duration=1.0),
    Disturbance("torque", 0.0, start=0.0, duration=1.0),
    Disturbance("crosswind", 100.0, start=0.5, duration=0.0),
    Disturbance("crosswind", 100.0, start=0.5, duration=0.0009),  # under half a step
])
def test_inactive_disturbances_give_zero_inputs(d: Disturbance) -> None:
    assert not d.active(0.002)
    u = d.inputs(1000, 0.002)
    assert u.shape == (1000, 2) and not u.any()


def test_mirrored_negates_the_amplitude_only() -> None:
    for kind in ("torque", "crosswind"):
        d = Disturbance(kind, 0.8, start=0.02, duration=0.1, lever=0.45)
        m = d.mirrored()
        assert (m.kind, m.amplitude, m.start, m.duration, m.lever) == (kind, -0.8, 0.02, 0.1, 0.45)
        np.testing.assert_array_equal(m.inputs(200, 0.002), -d.inputs(200, 0.002))
        assert m.mirrored() == d


def test_rejects_an_unknown_kind() -> None:
    with pytest.raises(ValueError, match="kind"):
        Disturbance("pothole", 1.0)


def test_from_config_reads_the_disturbance_section() -> None:
    cfg = load_config()
    assert Disturbance.from_config(cfg) == Disturbance()
    c = cfg.with_values({"disturbance.kind": "crosswind", "disturbance.amplitude": -400.0,
                         "disturbance.start": 1.5, "disturbance.duration": 0.5,
                         "disturbance.lever": 0.6})
    assert Disturbance.from_config(c) == Disturbance("crosswind", -400.0, 1.5, 0.5, 0.6)
    with pytest.raises(ConfigError):
        cfg.with_values({"disturbance.kind": "gust"})
    with pytest.raises(ConfigError):
        cfg.with_values({"disturbance.duration": -1.0})
