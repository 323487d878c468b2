"""Tests of :func:`hsc_verify.scenario.obstacle.clearance_metrics`'s honesty rule.

Oracle: the definitions of the function's docstring (a collision is a sample
alongside the obstacle with |y| below the half widths' sum; a run that does
not cover the whole obstacle cannot say there was none), applied to
trajectories built by hand around the default obstacle (x = 90 m, lengths
4.5 m each: alongside for X in [85.5, 94.5] m; half widths' sum 1.8 m).
"""

from __future__ import annotations

import numpy as np
import pytest

from hsc_verify.scenario.obstacle import Scenario, clearance_metrics

SC = Scenario()
HALF_W = 0.5 * (SC.obstacle_width + SC.ego_width)


def test_scenario_assumed_by_these_tests() -> None:
    assert (SC.obstacle_x, SC.obstacle_length, SC.ego_length) == (90.0, 4.5, 4.5)


def test_full_pass_reports_everything() -> None:
    X = np.linspace(0.0, 200.0, 2001)
    y = np.full_like(X, 3.0)
    m = clearance_metrics(SC, X, y)
    assert m["passed_obstacle"] is True
    assert m["collision"] is False
    assert m["y_at_obstacle"] == pytest.approx(3.0)
    assert m["min_clearance"] == pytest.approx(3.0 - HALF_W)


@pytest.mark.parametrize("x_end", [50.0, 85.0, 90.0, 94.0])
def test_run_ending_before_the_far_end_is_unknown(x_end: float) -> None:
    X = np.linspace(0.0, x_end, 501)
    y = np.full_like(X, 3.0)  # clear of the obstacle as far as it went
    m = clearance_metrics(SC, X, y)
    assert m["passed_obstacle"] is False
    assert m["collision"] is None  # not False: it might still have hit it
    assert m["y_at_obstacle"] is None


def test_collision_seen_in_a_short_run_is_reported() -> None:
    X = np.linspace(0.0, 92.0, 921)
    y = np.zeros_like(X)  # straight into it
    m = clearance_metrics(SC, X, y)
    assert m["passed_obstacle"] is False
    assert m["collision"] is True
    assert m["y_at_obstacle"] is None


def test_run_starting_alongside_is_unknown() -> None:
    X = np.linspace(88.0, 200.0, 1001)
    m = clearance_metrics(SC, X, np.full_like(X, 3.0))
    assert m["passed_obstacle"] is False and m["collision"] is None


def test_obstacle_beyond_the_road() -> None:
    from dataclasses import replace

    far = replace(SC, obstacle_x=1.0e4)
    X = np.linspace(0.0, 200.0, 2001)
    m = clearance_metrics(far, X, np.zeros_like(X))
    assert m["passed_obstacle"] is False and m["collision"] is None
    assert m["min_clearance"] == float("inf")
