"""Tests of :mod:`hsc_verify.sim.paths`: each agent's paths at every update.

Oracles: conflicts.md's definitions recomputed here (the path shape of the
scenario at the prediction points, zero before the agent detects the
obstacle at obstacle_x - X_j <= detect_distance, the amplitude A_i =
offset_scale A); the two ways of filling a schedule (in advance from
X_j = v_x j dt, and update by update at given X_j) agree row by row.
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest

from hsc_verify.config import load_config
from hsc_verify.scenario.obstacle import path_shape
from hsc_verify.sim import Setup
from hsc_verify.sim.paths import PathSchedule

PERCEIVED = ("perception.human.offset_scale=1.4", "perception.human.x_shift=-15",
             "perception.automation.detect_distance=50")


@cache
def setup(*sets: str) -> Setup:
    return Setup.build(load_config(sets=list(sets)), "neutral")


def _update_X(s: Setup) -> np.ndarray:
    M = s.n_steps // s.mpc.steps_per_update
    return s.params.v_x * s.mpc.sim_dt * s.mpc.steps_per_update * np.arange(M)


def test_shared_paths_are_the_scenarios_path_shape() -> None:
    s = setup()
    p = PathSchedule(s, in_advance=True)
    assert not p.perceived
    Xu = _update_X(s)
    for j in (0, 100, 300):
        np.testing.assert_array_equal(p.shapes[j], path_shape(s.scenario, Xu[j] + s.prediction_X))
    np.testing.assert_allclose(p.SG, p.shapes @ s.game.G, rtol=1e-14, atol=1e-14)
    np.testing.assert_array_equal(p.left_paths_at(7), s.scenario.offset * p.shapes[7])
    assert p.detect_update == [0, 0] and p.detect_X == [0.0, 0.0]


def test_perceived_paths_follow_each_agents_picture_and_detection() -> None:
    s = setup(*PERCEIVED)
    p = PathSchedule(s, in_advance=True)
    assert p.perceived
    sc = s.scenario
    np.testing.assert_allclose(p.amplitudes, [1.4 * sc.offset, sc.offset])
    X_upd = s.params.v_x * np.arange(p.n_updates) * s.mpc.dt
    first = int(np.flatnonzero(sc.obstacle_x - X_upd <= 50.0)[0])
    assert p.detect_update == [0, first]
    assert p.detect_X[1] == pytest.approx(X_upd[first])
    assert not p.shapes[:first, 1].any() and p.shapes[first:, 1].any()  # automation: 0 before
    Xu = _update_X(s)
    j = first + 5
    np.testing.assert_allclose(p.shapes[j, 0], s.perceptions[0].shape(sc, Xu[j] + s.prediction_X))
    np.testing.assert_allclose(p.left_paths_at(j), p.shapes[j] * p.amplitudes[:, None])
    nc = s.mpc.n_control
    np.testing.assert_allclose(p.SG[j, :nc], (p.shapes[j, 0] @ s.game.G)[:nc], rtol=1e-13)
    np.testing.assert_allclose(p.SG[j, nc:], (p.shapes[j, 1] @ s.game.G)[nc:], rtol=1e-13)


@pytest.mark.parametrize("sets", [(), PERCEIVED])
def test_filling_update_by_update_equals_filling_in_advance(sets: tuple[str, ...]) -> None:
    s = setup(*sets)
    ahead, stepwise = PathSchedule(s, in_advance=True), PathSchedule(s, in_advance=False)
    Xu = _update_X(s)
    X_upd = s.params.v_x * np.arange(ahead.n_updates) * s.mpc.dt
    for j in range(ahead.n_updates):
        stepwise.at_update(j, float(X_upd[j] if ahead.perceived else Xu[j]))
    np.testing.assert_allclose(stepwise.shapes, ahead.shapes, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(stepwise.SG_automation, ahead.SG_automation, rtol=1e-12,
                               atol=1e-12)
    assert stepwise.detect_update == ahead.detect_update


def test_reset_forgets_the_detection_of_a_run_filled_update_by_update() -> None:
    p = PathSchedule(setup(*PERCEIVED), in_advance=False)
    p.at_update(0, 80.0)  # 10 m before the obstacle: the automation sees it
    assert p.detect_update == [0, 0]
    p.reset()
    assert p.detect_update == [None, None] and p.detect_X == [None, None]
