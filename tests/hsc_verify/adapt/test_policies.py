"""Tests of :mod:`hsc_verify.adapt.policies`: the fixed, rule and ddpg policies.

Oracles: adaptation.md (eq. 11 typed from the spec: six bands of 1/3 N m on
[0, 2), 0 from 2 N m on; decisions at k = 200, 400, ... with the previous
window's tau_T; the fixed policy never changes w_AR), the closed loop's own
time histories (the position handed to the policy), and the environment
(the ddpg policy inside ``run`` takes the actions the actor takes in the
environment).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch

from hsc_verify.adapt.checkpoint import FORMAT, FORMAT_V3
from hsc_verify.adapt.policies import (
    DDPGPolicy,
    FixedPolicy,
    RulePolicy,
    default_checkpoint,
    make_policy,
    previous_checkpoint,
    rule_weight,
)
from hsc_verify.config import ConfigError
from hsc_verify.sim import Setup, SteppedRun, run
from hsc_verify.sim.observer import DecisionContext
from hsc_verify.solvers.exact import ExactSolver

EPS = 1e-9


# ------------------------------------------------------------------ eq. 11
@pytest.mark.parametrize(("tau_bar", "want"), [
    (0.0, 1.0),
    (1 / 3 - EPS, 1.0),
    (1 / 3, 5 / 6),
    (2 / 3 - EPS, 5 / 6),
    (2 / 3, 4 / 6),
    (1.0 - EPS, 4 / 6),
    (1.0, 3 / 6),
    (4 / 3, 2 / 6),
    (5 / 3 - EPS, 2 / 6),
    (5 / 3, 1 / 6),
    (2.0 - EPS, 1 / 6),
    (2.0, 0.0),
    (2.0 + EPS, 0.0),
    (50.0, 0.0),
    (1e300, 0.0),
    (math.inf, 0.0),
])
def test_rule_bands_at_their_edges(tau_bar: float, want: float) -> None:
    """w_AR = 1 - floor(3 tau)/6 for tau < 2 N m, else 0 (adaptation.md)."""
    assert rule_weight(tau_bar) == pytest.approx(want, abs=1e-15)


def test_rule_takes_six_values_on_zero_to_two() -> None:
    taus = np.linspace(0, 2, 6001)[:-1]
    vals = sorted({rule_weight(float(t)) for t in taus})
    assert vals == pytest.approx([1 / 6, 2 / 6, 3 / 6, 4 / 6, 5 / 6, 1.0])


@pytest.mark.parametrize("bad", [-1e-12, -1.0, math.nan])
def test_rule_refuses_negative_or_nan(bad: float) -> None:
    with pytest.raises(ValueError, match="tau_bar"):
        rule_weight(bad)


def test_rule_policy_uses_mean_abs_of_the_window() -> None:
    """tau-bar is the mean of |tau_T|: a window of +-0.5 N m is in band [1/3, 2/3)."""
    pol = RulePolicy()
    win = np.array([0.5, -0.5] * 100)
    assert pol.decide(200, DecisionContext(tau_T=win, w_AR=0.8)) == pytest.approx(5 / 6)
    assert pol.decide(200, DecisionContext(tau_T=-win * 5, w_AR=0.8)) == 0.0  # 2.5 N m


# ------------------------------------------------------------------ in the loop
@pytest.fixture(scope="module")
def neutral(cfg) -> Setup:
    return Setup.build(cfg, "neutral")


def test_fixed_policy_is_the_run_without_policy(neutral: Setup) -> None:
    a = run(neutral, 0.2, 0.8, ExactSolver(), certify=False)
    b = run(neutral, 0.2, 0.8, ExactSolver(), certify=False, policy=FixedPolicy())
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(b.w_AR, 0.8)
    assert a.metrics == b.metrics


class Recorder:
    """Records the context of each decision (its arrays copied); returns the rule's weight."""

    def __init__(self) -> None:
        self.infos: list[tuple[int, DecisionContext]] = []

    def decide(self, k: int, ctx: DecisionContext) -> float:
        self.infos.append((k, dataclasses.replace(ctx, tau_T=np.copy(ctx.tau_T),
                                                  x=np.copy(ctx.x))))
        return rule_weight(float(np.mean(np.abs(ctx.tau_T))))


def test_rule_in_the_loop_uses_the_previous_window(neutral: Setup) -> None:
    rec = Recorder()
    r = run(neutral, 0.2, 0.8, ExactSolver(), certify=False, policy=rec)
    ks = [k for k, _ in rec.infos]
    assert ks == list(range(200, 4500, 200))
    for j, (k, ctx) in enumerate(rec.infos):
        np.testing.assert_array_equal(ctx.tau_T, r.tau_T[k - 200:k])
        np.testing.assert_array_equal(ctx.x, r.x[k - 1])
        # the position after plant step k (the hook once passed X = 0 on the linear plant)
        assert ctx.X == r.X[k - 1]
        want = rule_weight(float(np.mean(np.abs(r.tau_T[k - 200:k]))))
        np.testing.assert_array_equal(r.w_AR[k // 10:(k + 200) // 10], want)
        if j:
            assert ctx.w_AR == r.w_AR[k // 10 - 1]
    rule = run(neutral, 0.2, 0.8, ExactSolver(), certify=False, policy=RulePolicy())
    np.testing.assert_array_equal(rule.x, r.x)


def test_make_policy_names(cfg) -> None:
    assert isinstance(make_policy("fixed", cfg), FixedPolicy)
    assert isinstance(make_policy("rule", cfg), RulePolicy)
    with pytest.raises(ConfigError, match="--policy"):
        make_policy("ppo", cfg)


def _checkpoints() -> list:
    """The committed default and previous checkpoints (each skipped when absent)."""
    from hsc_verify.config import models_dir

    out = []
    for name, path in (("default", default_checkpoint()), ("previous", previous_checkpoint()),
                       ("v1", models_dir() / "ddpg_v1")):
        mark = pytest.mark.skipif(not (path / "policy.json").exists(),
                                  reason=f"models/{path.name} is not present")
        out.append(pytest.param(path, id=name, marks=mark))
    return out


@pytest.mark.parametrize("ckpt", _checkpoints())
def test_ddpg_checkpoint_loads_and_decides(cfg, neutral: Setup, ckpt) -> None:
    pol = make_policy("ddpg", cfg, ckpt)
    assert isinstance(pol, DDPGPolicy)
    assert pol.sidecar["settings"]["hold_steps"] == cfg["adapt.hold_steps"]
    assert pol.has_belief == (pol.sidecar["format"] in (FORMAT, FORMAT_V3))
    r = run(neutral, 0.2, 0.8, ExactSolver(), certify=False, policy=pol)
    assert len(pol.decisions) == 22
    assert all(0.0 <= w <= 1.0 for _, w in pol.decisions)
    assert r.w_AR[-1] == pol.decisions[-1][1]
    if pol.action.on_robust:  # within floor + kappa (1 - c) of robust's weight
        a = pol.action
        for (_, w), (_, r_w, _), est in zip(pol.decisions, pol.robust.decisions,
                                           pol.estimates, strict=True):
            assert abs(w - r_w) <= a.floor + a.kappa * (1 - est.confidence) + 1e-12
    elif pol.has_belief:  # the belief_residual map: within kappa posterior stds of the mean
        k = pol.action.kappa
        for (_, w), est in zip(pol.decisions, pol.estimates, strict=True):
            assert abs(w - est.mean) <= k * est.std + 1e-12


@pytest.mark.parametrize("ckpt", _checkpoints())
def test_ddpg_policy_does_not_read_the_human_weights(cfg, neutral: Setup, ckpt) -> None:
    pol = make_policy("ddpg", cfg, ckpt)
    sr = SteppedRun(neutral)
    sr.reset(0.2, 0.8)
    ctx = sr.decision_context(sr.advance(200))
    a = pol.decide(200, ctx)
    pol.reset()
    b = pol.decide(200, dataclasses.replace(ctx, true_w_hr=0.9))
    if pol.has_belief:  # a Decision carrying the belief
        assert (a.w_AR, a.w_HR_belief) == (b.w_AR, b.w_HR_belief)
    else:
        assert a == b


@pytest.mark.parametrize("ckpt", _checkpoints())
def test_ddpg_in_run_takes_the_actors_environment_actions(cfg, ckpt) -> None:
    """The policy inside run() and the actor in the environment see the same observations
    and map the actor's output to the same w_AR."""
    from hsc_verify.adapt.env import AdaptationEnv

    pol = make_policy("ddpg", cfg, ckpt)
    env = AdaptationEnv(cfg, scaling=pol.scaling)
    obs, _ = env.reset(options={"mode": "active_safety", "w_hr": 0.2, "w_ar0": 0.8})
    acts, done = [], False
    while not done:
        a = pol.actor_output(obs)
        est = env.estimate
        w = pol.action.w_AR(a, est.mean, est.std, env.robust_w, est.confidence
                            ) if pol.has_belief else a
        acts.append(w)
        obs, _, done, _, info = env.step(np.array([w]))
    pol.reset()
    r = run(Setup.build(cfg, "active_safety"), 0.2, 0.8, ExactSolver(), certify=False,
            policy=pol)
    assert [w for _, w in pol.decisions] == acts
    np.testing.assert_array_equal(r.x, env.result().x)
    assert r.metrics["int_abs_tau_t"] == info["metrics"]["int_abs_tau_t"]


def test_simulate_policy_rule_through_the_cli(cli) -> None:
    import json

    from tests.processes import run_process

    p = run_process([cli, "simulate", "--mode", "neutral", "--w-hr", "0.2", "--w-ar", "0.8",
                     "--policy", "rule", "--json"], timeout=120)
    assert p.returncode == 0, p.stderr
    obj = json.loads(p.stdout)
    assert obj["policy"] == "rule"
    assert any(obj["final_w_AR"] == pytest.approx(v) for v in (0, 1 / 6, 2 / 6, 3 / 6, 4 / 6,
                                                               5 / 6, 1))


class _NaNActor(torch.nn.Module):
    """An actor whose output is NaN whatever it observes."""

    def forward(self, s: torch.Tensor) -> torch.Tensor:
        return torch.full((s.shape[0], 1), float("nan"), dtype=s.dtype)


@pytest.mark.parametrize("kind", ["belief_residual", "absolute"])
def test_ddpg_policy_raises_on_a_nan_action(cfg, neutral: Setup, kind: str) -> None:
    """Never clipped into the range (it would become w_AR at a bound, silently)."""
    from hsc_verify.adapt.action import ActionMap, NonFiniteAction
    from hsc_verify.adapt.checkpoint import FORMAT_V1
    from hsc_verify.adapt.env import FEATURES_V1, ObservationScaling

    sc = ObservationScaling.from_config(cfg)
    if kind == "absolute":
        sc = ObservationScaling(sc.x_scale, sc.p_ref, sc.tau_scale, FEATURES_V1)
        side = {"format": FORMAT_V1}
    else:
        side = {"format": FORMAT, "action": ActionMap(kind).to_dict()}
    pol = DDPGPolicy(_NaNActor(), sc, side, source="models/poisoned")
    with pytest.raises(NonFiniteAction, match=r"decision k = 200 of the checkpoint "
                                              r"models/poisoned"):
        run(neutral, 0.2, 0.8, ExactSolver(), certify=False, policy=pol)
    assert pol.decisions == []
