"""Honest metrics through the real command line (issue 19, item 6).

A run whose vehicle never passes the whole obstacle (a short duration, an
obstacle beyond the road) cannot say whether it collided: ``simulate``
reports ``y_at_obstacle`` and ``collision`` as null with ``passed_obstacle:
false`` and one warning line on stderr (the choice documented in the
README), and still exits 0. A run that passes it reports both, and no
warning. A solver object shared by two threads is a library matter (the
command line never shares one): ``tests/hsc_verify/solvers/test_claim.py``.
"""

from __future__ import annotations

import json

import pytest

from tests.hsc_verify.faults.conftest import hsc

pytestmark = pytest.mark.timeout(120)

WARNING = "hsc-verify: warning: the vehicle does not pass the whole obstacle in this run"


@pytest.mark.parametrize("setting", ["scenario.duration=1.0", "scenario.obstacle_x=1e4"],
                         ids=["short-run", "obstacle-beyond-the-road"])
def test_a_run_that_does_not_pass_the_obstacle_reports_null(setting: str) -> None:
    o = hsc("simulate", "--set", setting, "--json")
    assert o.status == 0, o.lines
    obj = json.loads(o.stdout)
    assert obj["passed_obstacle"] is False
    assert obj["collision"] is None and obj["y_at_obstacle"] is None
    assert obj["min_clearance"] is None
    assert len(o.lines) == 1 and o.first.startswith(WARNING), o.lines
    assert "y_at_obstacle is null and collision is null (unknown)" in o.first


def test_a_run_that_passes_the_obstacle_reports_both() -> None:
    o = hsc("simulate", "--json")
    assert o.status == 0, o.lines
    obj = json.loads(o.stdout)
    assert obj["passed_obstacle"] is True
    assert isinstance(obj["collision"], bool) and isinstance(obj["y_at_obstacle"], float)
    assert not any(WARNING in ln for ln in o.lines), o.lines
