"""Tests of :mod:`hsc_verify.scenario.perception`: one agent's picture of the obstacle.

Oracles: the definitions of conflicts.md typed in here (A_i = offset_scale *
scenario.offset; sigma_i(X) = sigma(X - x_shift); detection at the first
update j with obstacle_x - X_j <= detect_distance; d = round(delay / dt),
refused unless within 1e-9 of a whole number), the scenario's own path shape
on a scenario whose ramps are shifted by hand, and brute-force loops over the
update positions.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hsc_verify.config import ConfigError, load_config
from hsc_verify.scenario.obstacle import Scenario, path_shape
from hsc_verify.scenario.perception import AGENTS, Perception, perceptions
from tests.tolerances import SHAPE_SHIFT_ATOL

SC = Scenario()
DT = 0.02

scales = st.floats(0.0, 3.0, allow_nan=False)
shifts = st.floats(-200.0, 200.0, allow_nan=False)
distances = st.one_of(st.none(), st.floats(0.0, 200.0, allow_nan=False))
positions = st.floats(-50.0, 400.0, allow_nan=False)


# ------------------------------------------------------------------- defaults
def test_default_is_the_truth() -> None:
    p = Perception()
    assert (p.offset_scale, p.x_shift, p.detect_distance, p.delay) == (1.0, 0.0, None, 0.0)
    assert p.is_true
    assert p.amplitude(SC) == SC.offset
    X = np.linspace(-10.0, 250.0, 2001)
    assert np.array_equal(p.shape(SC, X), path_shape(SC, X))
    assert p.sees(SC, -1e9)
    assert p.detection_update(SC, np.arange(5) * 0.4) == 0
    assert p.delay_updates(DT) == 0


@pytest.mark.parametrize(("field", "value"), [("offset_scale", 0.5), ("x_shift", -3.0),
                                              ("detect_distance", 1e9)])
def test_is_true_only_for_the_scenario_paths(field: str, value: float) -> None:
    """Any change of the paths (even a detection distance beyond the road) is not the truth;
    a delay is not a change of the paths."""
    assert not Perception(**{field: value}).is_true
    assert Perception(delay=0.4).is_true


def test_perception_is_frozen() -> None:
    import dataclasses

    with pytest.raises(dataclasses.FrozenInstanceError):
        Perception().offset_scale = 2.0  # type: ignore[misc]


# ------------------------------------------------------------------ amplitude
@given(scales, st.floats(0.1, 10.0))
def test_amplitude_is_scale_times_offset(scale: float, offset: float) -> None:
    sc = Scenario(offset=offset)
    assert Perception(offset_scale=scale).amplitude(sc) == scale * offset


def test_amplitude_zero_is_the_centre_line() -> None:
    p = Perception(offset_scale=0.0)
    assert p.amplitude(SC) == 0.0
    assert np.all(p.amplitude(SC) * p.shape(SC, np.linspace(0, 200, 101)) == 0.0)


# -------------------------------------------------------------------- shape shift
@given(shifts, st.lists(positions, min_size=1, max_size=20))
def test_shape_is_the_scenario_shape_shifted(shift: float, X: list[float]) -> None:
    """sigma_i(X) = sigma(X - x_shift), compared with a scenario whose ramps are moved by
    hand: (X - s) - a vs X - (a + s) differ by rounding only."""
    Xa = np.array(X)
    p = Perception(x_shift=shift)
    moved = Scenario(ramp_up=(SC.ramp_up[0] + shift, SC.ramp_up[1] + shift),
                     ramp_down=(SC.ramp_down[0] + shift, SC.ramp_down[1] + shift))
    got = p.shape(SC, Xa)
    np.testing.assert_allclose(got, path_shape(moved, Xa), rtol=0, atol=SHAPE_SHIFT_ATOL)
    np.testing.assert_allclose(got, path_shape(SC, Xa - shift), rtol=0, atol=0)
    assert np.all((got >= 0.0) & (got <= 1.0))


@pytest.mark.parametrize("shift", [-30.0, 12.5, 40.0])
def test_shape_landmarks_move_with_the_shift(shift: float) -> None:
    """The ramps start, reach the plateau and return at their shifted positions."""
    p = Perception(x_shift=shift)
    (a0, a1), (b0, b1) = SC.ramp_up, SC.ramp_down
    assert p.shape(SC, a0 + shift - 1.0) == 0.0
    assert p.shape(SC, (a0 + a1) / 2 + shift) == pytest.approx(0.5, abs=1e-12)
    assert p.shape(SC, (a1 + b0) / 2 + shift) == 1.0
    assert p.shape(SC, (b0 + b1) / 2 + shift) == pytest.approx(0.5, abs=1e-12)
    assert p.shape(SC, b1 + shift + 1.0) == 0.0


def test_shape_accepts_a_scalar() -> None:
    v = Perception(x_shift=5.0).shape(SC, 50.0)
    assert np.ndim(v) == 0
    assert float(v) == pytest.approx(float(path_shape(SC, 45.0)), abs=0)


# --------------------------------------------------------------------- detection
@given(distances, positions)
def test_sees_follows_the_rule(D: float | None, X: float) -> None:
    p = Perception(detect_distance=D)
    assert p.sees(SC, X) is (D is None or SC.obstacle_x - X <= D)


@given(distances, st.floats(1.0, 30.0), st.integers(1, 600))
def test_detection_update_is_the_first_update_that_sees(D: float | None, v_x: float,
                                                       M: int) -> None:
    """Positions X_j = v_x j dt (conflicts.md, linear plant): the first j with
    obstacle_x - X_j <= D, by a brute-force loop; None when none does."""
    X = v_x * np.arange(M) * DT
    want: int | None = None
    for j in range(M):
        if D is None or SC.obstacle_x - v_x * j * DT <= D:
            want = j
            break
    assert Perception(detect_distance=D).detection_update(SC, X) == want


def test_detection_update_examples() -> None:
    X = 20.0 * np.arange(450) * DT  # the default run: 0.4 m per update
    # obstacle_x - X_j <= 40  <=>  X_j >= 50 m  <=>  j >= 125
    assert Perception(detect_distance=40.0).detection_update(SC, X) == 125
    assert Perception(detect_distance=0.0).detection_update(SC, X) == 225   # X = 90 m
    assert Perception(detect_distance=90.0).detection_update(SC, X) == 0
    assert Perception(detect_distance=1e6).detection_update(SC, X) == 0
    short = X[:200]  # a 4 s run never reaches the obstacle: X_max = 79.6 m
    assert Perception(detect_distance=0.0).detection_update(SC, short) is None
    assert Perception(detect_distance=10.0).detection_update(SC, short) is None  # 10.4 m short
    # 90 - 0.4 j <= 11  <=>  j >= 197.5
    assert Perception(detect_distance=11.0).detection_update(SC, short) == 198
    assert Perception(detect_distance=None).detection_update(SC, short) == 0


def test_detection_update_of_an_empty_run() -> None:
    assert Perception(detect_distance=5.0).detection_update(SC, np.array([])) is None


def test_detection_uses_the_true_obstacle() -> None:
    """The obstacle position is the scenario's: a shifted picture does not move detection."""
    X = 20.0 * np.arange(450) * DT
    a = Perception(detect_distance=30.0)
    b = Perception(detect_distance=30.0, x_shift=25.0, offset_scale=0.3)
    assert a.detection_update(SC, X) == b.detection_update(SC, X) == 150
    far = Scenario(obstacle_x=120.0)
    assert a.detection_update(far, X) == 225


# ------------------------------------------------------------------------- delay
@pytest.mark.parametrize("d", [0, 1, 3, 10, 20, 40, 449])
def test_delay_updates_whole_numbers(d: int) -> None:
    assert Perception(delay=d * DT).delay_updates(DT) == d


def test_delay_within_1e9_of_a_whole_number_accepted() -> None:
    assert Perception(delay=0.2 * (1 + 1e-12)).delay_updates(DT) == 10
    assert Perception(delay=0.06 + 1e-13).delay_updates(DT) == 3


@pytest.mark.parametrize("delay", [0.013, 0.03, 0.2 + 1e-6, 0.01, 1e-5])
def test_delay_not_a_whole_number_refused(delay: float) -> None:
    with pytest.raises(ConfigError) as ei:
        Perception(delay=delay).delay_updates(DT)
    msg = str(ei.value)
    assert "delay" in ei.value.key
    assert "whole number of mpc.dt" in msg and "\n" not in msg


def test_delay_refusal_depends_on_dt() -> None:
    p = Perception(delay=0.03)
    assert p.delay_updates(0.01) == 3
    with pytest.raises(ConfigError):
        p.delay_updates(0.02)


# --------------------------------------------------------------------- from_config
def test_from_config_defaults() -> None:
    cfg = load_config()
    assert perceptions(cfg) == (Perception(), Perception())
    assert AGENTS == ("human", "automation")


def test_from_config_reads_each_agents_keys() -> None:
    cfg = load_config(sets=["perception.human.offset_scale=0.5",
                            "perception.human.x_shift=-12.5",
                            "perception.human.detect_distance=60",
                            "perception.human.delay=0.4",
                            "perception.automation.offset_scale=1.25",
                            "perception.automation.detect_distance=none",
                            "perception.automation.delay=0.06"])
    h, a = perceptions(cfg)
    assert h == Perception(0.5, -12.5, 60.0, 0.4)
    assert a == Perception(1.25, 0.0, None, 0.06)
    assert Perception.from_config(cfg, "human") == h
    assert Perception.from_config(cfg, "automation") == a
    assert isinstance(h.detect_distance, float)
    assert h.delay_updates(cfg["mpc.dt"]) == 20 and a.delay_updates(cfg["mpc.dt"]) == 3


def test_from_config_unknown_agent_refused() -> None:
    with pytest.raises(ValueError, match="'driver'"):
        Perception.from_config(load_config(), "driver")


@given(scales, shifts, distances, st.integers(0, 100))
def test_from_config_roundtrip(scale: float, shift: float, D: float | None, d: int) -> None:
    cfg = load_config().with_values({"perception.automation.offset_scale": scale,
                                     "perception.automation.x_shift": shift,
                                     "perception.automation.detect_distance": D,
                                     "perception.automation.delay": d * DT})
    p = Perception.from_config(cfg, "automation")
    assert p == Perception(scale, shift, D, d * DT)
    assert p.delay_updates(DT) == d
    assert Perception.from_config(cfg, "human") == Perception()
    assert math.isfinite(p.amplitude(SC))
