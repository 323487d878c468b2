"""Tests of :mod:`hsc_verify.adapt.robust`: infer while the model explains the driver.

Oracles: with a threshold the confidence never reaches (its ceiling is
1 - stubborn (levels - 1) / levels) and the ``hold`` fallback the policy never
moves w_AR, so the run is the fixed run bit for bit; with threshold 0 it
always trusts the model and w_AR is its filter's point estimate at every
decision; the confidence it reports tells the model driver from a two-point
driver; deployable (it never reads the true w_HR: the context's field is
poisoned in a run and nothing changes).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from hsc_verify.adapt.robust import Fallback, RobustPolicy
from hsc_verify.config import load_config
from hsc_verify.sim import Decision, DecisionContext, Setup, run
from hsc_verify.solvers import ExactSolver


def _setup() -> Setup:
    return Setup.build(load_config(), "neutral")


def test_never_trusting_and_holding_is_the_fixed_run() -> None:
    s = _setup()
    fixed = run(s, 0.2, 0.8, ExactSolver(), certify=False)
    pol = RobustPolicy(fallback=Fallback.HOLD, threshold=1.0)
    r = run(s, 0.2, 0.8, ExactSolver(), certify=False, policy=pol)
    np.testing.assert_array_equal(r.x, fixed.x)
    assert not any(t for _, _, t in pol.decisions)


def test_always_trusting_follows_its_point_estimate() -> None:
    s = _setup()
    pol = RobustPolicy(threshold=0.0)
    r = run(s, 0.2, 0.8, ExactSolver(), certify=False, policy=pol)
    pts = [e.point(pol.settings.point) for e in pol.belief.estimates]
    assert [w for _, w, _ in pol.decisions] == pytest.approx(pts)
    assert all(t for _, _, t in pol.decisions)
    assert r.w_AR[-1] == pytest.approx(pts[-1])
    assert all(e.confidence is not None for e in pol.belief.estimates)


def test_it_does_not_read_the_true_weight() -> None:
    """Deployable: the decision context's true_w_hr is replaced by nonsense; the run
    is unchanged."""
    s = _setup()

    class Poisoned(RobustPolicy):
        def decide(self, k: int, ctx: DecisionContext) -> Decision:
            return super().decide(k, dataclasses.replace(ctx, true_w_hr=float("nan")))

    a = run(s, 0.2, 0.8, ExactSolver(), certify=False, policy=RobustPolicy())
    b = run(s, 0.2, 0.8, ExactSolver(), certify=False, policy=Poisoned())
    np.testing.assert_array_equal(a.x, b.x)


def test_unknown_fallback_is_refused() -> None:
    with pytest.raises(ValueError):
        RobustPolicy(fallback="panic")
