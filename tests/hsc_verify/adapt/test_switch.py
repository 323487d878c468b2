"""Tests of :mod:`hsc_verify.adapt.switch`: the switch reference and the hindsight switch.

Oracles: the switch to c = w_HR is by definition the clairvoyant reference
(same run, bit for bit, in the complete-information game); the hindsight
switch's choice checked on hand-made outcomes (smallest integral among the
collision-free, not ranked when none is); with real runs it can be no worse
than the clairvoyant candidate it contains.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np
import pytest

from hsc_verify.adapt.policies import ClairvoyantPolicy
from hsc_verify.adapt.switch import HINDSIGHT_GRID, SwitchPolicy, hindsight_switch
from hsc_verify.config import load_config
from hsc_verify.sim import Setup, run
from hsc_verify.solvers import ExactSolver


@cache
def setup(mode: str) -> Setup:
    return Setup.build(load_config(), mode)


def test_switch_to_w_hr_is_the_clairvoyant_run() -> None:
    s = setup("neutral")
    a = run(s, 0.2, 0.8, ExactSolver(), certify=False, policy=SwitchPolicy(0.2))
    b = run(s, 0.2, 0.8, ExactSolver(), certify=False, policy=ClairvoyantPolicy())
    np.testing.assert_array_equal(a.x, b.x)
    assert a.w_AR[0] == 0.8 and a.w_AR[-1] == 0.2 and set(np.unique(a.w_AR)) == {0.2, 0.8}


def test_switch_refuses_a_target_outside_the_unit_interval() -> None:
    for c in (-0.1, 1.5, float("nan")):
        with pytest.raises(ValueError, match="switch_to"):
            SwitchPolicy(c)


@dataclass
class _Fake:
    metrics: dict


def test_hindsight_choice_on_hand_made_outcomes() -> None:
    # integral = |c - 0.3| + 1, collision for c < 0.2: the best is c = 0.3 (the grid's)
    def run_with(p: SwitchPolicy) -> _Fake:
        return _Fake({"int_abs_tau_t": abs(p.c - 0.3) + 1.0, "collision": p.c < 0.2})

    h = hindsight_switch(run_with, 0.33)
    assert h.targets.size == 22 and tuple(h.targets[1:]) == HINDSIGHT_GRID
    assert h.ranked and h.c == pytest.approx(0.3) and h.value == pytest.approx(1.0)
    assert h.ratio(2.0) == pytest.approx(2.0)
    assert h.avoidable(True) and not h.avoidable(False)
    never = hindsight_switch(lambda p: _Fake({"int_abs_tau_t": 1.0, "collision": True}), 0.5)
    assert not never.ranked and never.c is None and never.ratio(3.0) is None
    assert not never.avoidable(True)


def test_hindsight_is_no_worse_than_the_clairvoyant_candidate() -> None:
    s = setup("assistive")
    h = hindsight_switch(lambda p: run(s, 0.2, 0.8, ExactSolver(), certify=False, policy=p),
                         0.2)
    clair = run(s, 0.2, 0.8, ExactSolver(), certify=False, policy=ClairvoyantPolicy()).metrics
    assert h.int_abs_tau[0] == clair["int_abs_tau_t"]
    if not clair["collision"]:
        assert h.value is not None and h.value <= clair["int_abs_tau_t"]
