"""Tests of :mod:`hsc_verify.adapt.robust`: infer while the model explains the driver.

Oracles: with a threshold the confidence never reaches (its ceiling is
1 - stubborn (levels - 1) / levels) and the ``hold`` fallback the policy never
moves w_AR, so the run is the fixed run bit for bit; with threshold 0 it
always trusts the model and w_AR is its filter's point estimate at every
decision (its belief given beta = 1); the ``mirror`` fallback, never trusting,
moves once to 1 - w_AR0 (hand computation) when the driver pulls across 0.5 and
stays there; with ``persist = 2`` and ``beyond = 0.05`` a steady pull (the
standard Fig. 10 disagreement: tau_T = +3 N m at every decision) yields at the
second decision to 1 - 0.8 - 0.05 = 0.15, and a decaying pull (the automation
swerving 10 m early, the driver resisting less and less: tau_T -2.87, -2.68,
-2.44 N m ...) never yields; a trusted estimate of 0.5 (a driver who has not
seen the obstacle drives straight) is moved to the middle band's near edge
0.5 - margin; deployable (it never reads the true w_HR: the context's field is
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
    pts = [e.given_model.point(pol.settings.point) for e in pol.belief.estimates]
    assert [w for _, w, _ in pol.decisions] == pytest.approx(pts)
    assert all(t for _, _, t in pol.decisions)
    assert r.w_AR[-1] == pytest.approx(pts[-1])
    assert all(e.confidence is not None for e in pol.belief.estimates)


@pytest.mark.parametrize("w_hr", [0.2, 0.87])
def test_mirror_yields_once_and_stays(w_hr: float) -> None:
    s = _setup()
    pol = RobustPolicy(fallback=Fallback.MIRROR, threshold=1.0)  # never trusts the model
    r = run(s, w_hr, 1.0 - w_hr, ExactSolver(), certify=False, policy=pol)
    ws = [w for _, w, _ in pol.decisions]
    assert ws == [pytest.approx(w_hr, abs=1e-12)] * len(ws)  # 1 - w_AR0, at once, for good
    assert pol.yielded and not r.metrics["collision"]


def test_mirror_holds_without_a_pull_across_the_middle() -> None:
    """In agreement the driver's torque does not pull across 0.5: the weight is held."""
    s = _setup()
    pol = RobustPolicy(fallback=Fallback.MIRROR, threshold=1.0)
    run(s, 0.2, 0.2, ExactSolver(), certify=False, policy=pol)
    assert [w for _, w, _ in pol.decisions] == [0.2] * len(pol.decisions)
    assert not pol.yielded


def test_a_steady_pull_yields_after_persist_decisions_beyond_the_mirror() -> None:
    s = _setup()
    pol = RobustPolicy(fallback=Fallback.MIRROR, threshold=1.0, persist=2, beyond=0.05)
    run(s, 0.2, 0.8, ExactSolver(), certify=False, policy=pol)
    ws = [w for _, w, _ in pol.decisions]
    assert ws[0] == 0.8 and ws[1:] == [pytest.approx(0.15, abs=1e-12)] * (len(ws) - 1)


def test_a_decaying_pull_never_yields() -> None:
    cfg = load_config(sets=["perception.automation.x_shift=-10"])
    s = Setup.build(cfg, "neutral")
    pol = RobustPolicy(fallback=Fallback.MIRROR, threshold=1.0, persist=2)
    r = run(s, 0.2, 0.2, ExactSolver(), certify=False, policy=pol)
    tau = [float(np.mean(r.tau_T[k - 50:k])) for k in (200, 400, 600)]
    assert tau[0] < tau[1] < tau[2] < -2.0  # pulls across (w_AR < 0.5, tau < 0), weaker
    assert not pol.yielded and {w for _, w, _ in pol.decisions} == {0.2}
    assert not r.metrics["collision"]


def test_a_trusted_straight_estimate_goes_to_the_near_edge_of_the_middle() -> None:
    cfg = load_config(sets=["perception.human.detect_distance=40"])
    s = Setup.build(cfg, "neutral")
    pol = RobustPolicy(threshold=0.5, margin=0.25)
    run(s, 0.2, 0.2, ExactSolver(), certify=False, policy=pol)
    _, w, trusted = pol.decisions[0]
    est = pol.belief.estimates[0].given_model
    assert trusted and abs(est.point(pol.settings.point) - 0.5) < 0.01
    assert w == 0.25


def test_bad_margin_persist_beyond_are_refused() -> None:
    for kw in ({"margin": 0.5}, {"persist": 0}, {"beyond": 0.6}):
        with pytest.raises(ValueError):
            RobustPolicy(**kw)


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
