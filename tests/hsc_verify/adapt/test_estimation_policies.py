"""Tests of the bisection, infer and clairvoyant policies (adaptation.md, estimation.md).

Oracles:
- the spec's bisection rule typed from adaptation.md (interval [0, 1], the
  mean tau_T over the last 50 plant steps, threshold 0.05 N m, the sign);
- the intent filter run by hand on the engine's own windows (the policy in the
  loop must take the same decisions);
- deployability: a deployable policy's run does not change when the human's
  weight handed to it is replaced by garbage;
- the y -> -y mirror symmetry (conventions.md, property 2): the mirrored
  human and initial weight give the mirrored run and the mirrored estimate;
- estimation.md: clairvoyant sets w_AR = w_HR at the first decision; the
  JSON of ``simulate --json --policy infer`` holds finite numbers or null.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hsc_verify import cli
from hsc_verify.adapt.policies import (
    CLAIRVOYANT_LABEL,
    POLICY_LABELS,
    POLICY_NAMES,
    BisectionPolicy,
    ClairvoyantPolicy,
    InferPolicy,
    make_policy,
    window_model,
)
from hsc_verify.config import SCHEMA, load_config
from hsc_verify.estimate import IntentFilter, IntentSettings, make_observer
from hsc_verify.sim import PRIOR_W_HR, Decision, Setup, SteppedRun, run
from hsc_verify.sim.observer import DecisionContext
from hsc_verify.solvers.exact import ExactSolver

MIRROR_ATOL = 1e-9  # states, m and rad: the grid's h and 1 - h differ by an ulp


@pytest.fixture(scope="module")
def setups(cfg) -> dict[str, Setup]:
    return {m: Setup.build(cfg, m) for m in ("neutral", "assistive", "active_safety")}


# ---------------------------------------------------------------------- bisection
def test_bisection_rule_from_the_spec() -> None:
    pol = BisectionPolicy()
    tail = np.zeros(200)
    tail[-50:] = 0.2  # the last 50 steps' mean decides (0.2 > 0.05: the human wants less)
    tail[:150] = -9.0  # ... not the earlier ones
    assert pol.decide(200, DecisionContext(tau_T=tail, w_AR=0.8)) == pytest.approx(0.4)  # hi = 0.8
    assert (pol.lo, pol.hi) == (0.0, 0.8)
    assert pol.decide(400, DecisionContext(tau_T=-tail, w_AR=0.4)) == pytest.approx(0.6)  # lo = 0.4
    small = np.full(200, 0.05)  # |mean| <= 0.05 N m: stay
    assert pol.decide(600, DecisionContext(tau_T=small, w_AR=0.6)) == 0.6
    assert pol.decide(800, DecisionContext(tau_T=-small, w_AR=0.6)) == 0.6
    pol.reset()
    assert (pol.lo, pol.hi) == (0.0, 1.0)


def test_bisection_in_the_loop_halves_toward_the_human(setups) -> None:
    r = run(setups["neutral"], 0.2, 0.8, ExactSolver(), policy=BisectionPolicy())
    w = [d.w_AR for _, d in r.decisions]
    assert w[:2] == [0.4, 0.2]  # tau_T > 0 twice: the human wants a smaller w_AR
    assert not r.metrics["collision"]


# --------------------------------------------------------------------- clairvoyant
def test_clairvoyant_reads_the_human_at_the_first_decision(setups) -> None:
    pol = make_policy("clairvoyant", load_config())
    assert isinstance(pol, ClairvoyantPolicy) and pol.label == CLAIRVOYANT_LABEL
    assert POLICY_LABELS["clairvoyant"] == "clairvoyant reference (reads w_HR; not deployable)"
    r = run(setups["assistive"], 0.13, 0.87, ExactSolver(), policy=pol,
            automation_game="belief")
    np.testing.assert_array_equal(r.w_AR[:20], 0.87)
    np.testing.assert_array_equal(r.w_AR[20:], 0.13)
    np.testing.assert_array_equal(r.w_HR_belief[:20], PRIOR_W_HR)
    np.testing.assert_array_equal(r.w_HR_belief[20:], 0.13)


# --------------------------------------------------------------------------- infer
def test_infer_takes_the_filters_decisions(setups) -> None:
    """The policy in the loop = the intent filter run by hand on the engine's windows."""
    s = setups["active_safety"]
    pol = InferPolicy()
    r = run(s, 0.2, 0.8, ExactSolver(), policy=pol)
    assert len(pol.estimates) == 22 and pol.estimate is pol.estimates[-1]
    assert [d.estimate for _, d in r.decisions] == pol.estimates
    sr = SteppedRun(s)
    sr.reset(0.2, 0.8)
    filt = IntentFilter(window_model(s), IntentSettings())
    win = sr.advance(200)
    for (k, dec), est in zip(r.decisions, pol.estimates, strict=True):
        assert k == sr.k
        e = filt.update(win.x_start, win.tau_start, win.SG, win.tau_T, s.automation(win.w_AR))
        assert e.point("hybrid") == dec.w_AR == dec.w_HR_belief
        np.testing.assert_array_equal(e.posterior, est.posterior)
        win = sr.advance(200, dec.w_AR)
    last = pol.estimate
    assert last.interval[0] <= 0.2 <= last.interval[1]
    assert r.w_AR[-1] == pytest.approx(0.2, abs=1e-12)


def test_infer_in_the_belief_game_uses_the_applied_moves(setups) -> None:
    s = Setup.build(load_config(sets=["estimation.enabled=true",
                                      "estimation.automation_game=belief",
                                      "sensors.noise=false"]), "assistive")
    pol = make_policy("infer", s.cfg)
    r = run(s, 0.8, 0.2, ExactSolver(), policy=pol, observer=make_observer(s))
    filt = pol.belief._filter
    assert filt is not None and filt.settings.automation_game == "belief"
    ws = [d.w_HR_belief for _, d in r.decisions]
    np.testing.assert_array_equal(r.w_HR_belief[20:40], ws[0])
    assert abs(ws[-1] - 0.8) < 0.02
    assert r.metrics["max_nash_gap"] < 1e-6 * max(1.0, float(np.abs(r.J).max()))


class Garbled:
    """Hands the wrapped policy a garbage human weight."""

    def __init__(self, inner, value: float) -> None:
        self.inner, self.value = inner, value

    def reset(self) -> None:
        self.inner.reset()

    def decide(self, k: int, ctx: DecisionContext) -> float | Decision:
        return self.inner.decide(k, dataclasses.replace(ctx, true_w_hr=self.value))


@pytest.mark.parametrize("name", ["bisection", "infer", "rule"])
def test_deployable_policies_do_not_read_the_human_weight(name: str, setups, cfg) -> None:
    s = setups["neutral"]
    a = run(s, 0.87, 0.13, ExactSolver(), certify=False, policy=make_policy(name, cfg))
    for garbage in (math.nan, -1e9):
        b = run(s, 0.87, 0.13, ExactSolver(), certify=False,
                policy=Garbled(make_policy(name, cfg), garbage))
        np.testing.assert_array_equal(a.x, b.x)
        np.testing.assert_array_equal(a.w_AR, b.w_AR)


@settings(max_examples=6)
@given(w_hr=st.sampled_from([0.0, 0.13, 0.2, 0.3, 0.45]),
       w_ar0=st.sampled_from([0.5, 0.7, 0.87, 1.0]),
       mode=st.sampled_from(["neutral", "assistive", "active_safety"]))
def test_mirror_symmetry_of_infer(w_hr: float, w_ar0: float, mode: str) -> None:
    """(w_HR, w_AR0) -> (1 - w_HR, 1 - w_AR0): y -> -y, and the estimate -> 1 - estimate."""
    s = Setup.build(load_config(), mode)
    pa, pb = InferPolicy(), InferPolicy()
    a = run(s, w_hr, w_ar0, ExactSolver(), certify=False, policy=pa)
    b = run(s, 1.0 - w_hr, 1.0 - w_ar0, ExactSolver(), certify=False, policy=pb)
    np.testing.assert_allclose(b.x, -a.x, atol=MIRROR_ATOL)
    np.testing.assert_allclose(b.w_AR, 1.0 - a.w_AR, atol=MIRROR_ATOL)
    for ea, eb in zip(pa.estimates, pb.estimates, strict=True):
        assert eb.mean == pytest.approx(1.0 - ea.mean, abs=MIRROR_ATOL)
        assert eb.point() == pytest.approx(1.0 - ea.point(), abs=MIRROR_ATOL)
        assert eb.interval[0] == pytest.approx(1.0 - ea.interval[1], abs=MIRROR_ATOL)
    assert b.metrics["int_abs_tau_t"] == pytest.approx(a.metrics["int_abs_tau_t"], rel=1e-9)


# ---------------------------------------------------------------------------- names
def test_policy_names_agree_everywhere(cfg) -> None:
    assert cli.POLICIES == POLICY_NAMES
    for name in POLICY_NAMES:
        assert SCHEMA["adapt.policy"][0]("adapt.policy", name) == name
        assert name in POLICY_LABELS
    assert isinstance(make_policy("bisection", cfg), BisectionPolicy)
    assert isinstance(make_policy("infer", cfg), InferPolicy)
    p = make_policy("infer", load_config(sets=["estimation.point=map"]))
    assert p.settings.point == "map"


def test_simulate_json_of_infer_has_the_estimate(capsys: pytest.CaptureFixture[str]) -> None:
    rc = cli.main(["simulate", "--mode", "neutral", "--w-hr", "0.2", "--w-ar", "0.8",
                   "--policy", "infer", "--json"])
    assert rc == 0
    obj = json.loads(capsys.readouterr().out)
    assert obj["policy"] == "infer" and obj["estimation"] is False
    assert obj["w_hr_estimate"] == pytest.approx(0.2, abs=1e-9)
    lo, hi = obj["w_hr_interval"]
    assert lo <= 0.2 <= hi
    assert obj["nis"] is None or math.isfinite(obj["nis"])
    assert all(v is None or isinstance(v, (bool, str, list, dict)) or math.isfinite(v)
               for v in obj.values())


def test_belief_tracker_gives_any_policy_a_belief() -> None:
    """estimation.md: in the belief game the automation's game uses the intent filter's
    estimate, whatever the policy; the policy's own decisions are unchanged."""
    from hsc_verify.adapt.policies import BeliefTracker, FixedPolicy, RulePolicy, with_belief

    on = load_config(sets=["estimation.enabled=true", "estimation.automation_game=belief",
                           "sensors.noise=false"])
    assert with_belief(None, load_config()) is None
    assert isinstance(with_belief(None, on).inner, FixedPolicy)
    inf = InferPolicy()
    assert with_belief(inf, on) is inf
    s = Setup.build(on, "neutral")
    pol = with_belief(RulePolicy(), on)
    assert isinstance(pol, BeliefTracker) and pol.name == "rule"
    r = run(s, 0.2, 0.8, ExactSolver(), policy=pol, observer=make_observer(s))
    assert len(pol.estimates) == 22
    np.testing.assert_array_equal(r.w_HR_belief[20:40], pol.estimates[0].point())
    assert abs(r.w_HR_belief[-1] - 0.2) < 0.02
    rule = RulePolicy()
    want = [rule.decide(k, DecisionContext(tau_T=r.tau_meas[k - 200:k], w_AR=0.0))
            for k, _ in r.decisions]
    assert [d.w_AR for _, d in r.decisions] == want
