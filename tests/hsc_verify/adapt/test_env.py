"""Tests of :mod:`hsc_verify.adapt.env` and :mod:`hsc_verify.sim.engine`.

Oracles: Gymnasium's own ``check_env``; :func:`hsc_verify.sim.engine.run` (the
window-by-window loop must reproduce it bit for bit with the same decisions);
adaptation.md's eq. 10 recomputed here plant step by plant step from a
finished run; the y -> -y mirror symmetry (conventions.md, property 2); the
documented observation scaling and episode distribution.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from hsc_verify.adapt.env import (
    BELIEF_FEATURES,
    FEATURES,
    FEATURES_V1,
    HELD_OUT_W_HR,
    PRIOR_STD,
    AdaptationEnv,
    EpisodeDistribution,
    ObservationScaling,
    mirror_observation,
)
from hsc_verify.adapt.policies import InferPolicy
from hsc_verify.params import MODES
from hsc_verify.sim import Setup, SteppedRun, run
from hsc_verify.solvers.exact import ExactSolver


@pytest.fixture(scope="module")
def env(cfg) -> AdaptationEnv:
    return AdaptationEnv(cfg)


def test_check_env_passes(cfg) -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(AdaptationEnv(cfg), skip_render_check=True)
    # the only advice gymnasium gives is to use a symmetric [-1, 1] action space;
    # adaptation.md fixes the action as w_AR in [0, 1]
    others = [str(w.message) for w in caught if "symmetric" not in str(w.message)]
    assert not others, others


class Sequence:
    """A policy that plays a given list of weights."""

    def __init__(self, ws: list[float]) -> None:
        self.ws, self.i = ws, 0

    def decide(self, k: int, ctx: object) -> float:
        w = self.ws[self.i]
        self.i += 1
        return w


@pytest.mark.parametrize("mode", MODES)
def test_stepped_run_reproduces_run_bit_for_bit(cfg, mode: str) -> None:
    ws = [float(w) for w in np.random.default_rng(7).uniform(0, 1, 22)]
    setup = Setup.build(cfg, mode)
    r = run(setup, 0.3, 0.9, ExactSolver(), certify=False, policy=Sequence(ws))
    sr = SteppedRun(setup)
    sr.reset(0.3, 0.9)
    sr.advance(200)
    for w in ws:
        sr.advance(200, w)
    assert sr.done
    q = sr.result()
    np.testing.assert_array_equal(q.x, r.x)
    np.testing.assert_array_equal(q.X, r.X)
    np.testing.assert_array_equal(q.U, r.U)
    np.testing.assert_array_equal(q.w_AR, r.w_AR)
    np.testing.assert_allclose(q.J, r.J, rtol=1e-12)
    for k in ("collision", "min_clearance", "int_abs_tau_t", "rms_lat_err_human",
              "final_w_AR", "max_abs_tau_t"):
        assert q.metrics[k] == r.metrics[k], k


def test_stepped_run_refuses_misuse(cfg) -> None:
    sr = SteppedRun(Setup.build(cfg, "neutral"))
    with pytest.raises(RuntimeError, match="reset"):
        sr.advance(200)
    sr.reset(0.2, 0.8)
    with pytest.raises(ValueError, match="multiple"):
        sr.advance(15)


def test_episode_structure_and_reward_of_eq10(cfg, env: AdaptationEnv) -> None:
    """22 decisions at k = 200..4400, the last window 100 steps; eq. 10 per plant step."""
    obs, info = env.reset(options={"mode": "neutral", "w_hr": 0.2, "w_ar0": 0.8})
    assert info["k"] == 200 and obs.dtype == np.float32 and obs.shape == (len(FEATURES),)
    rewards, ks, acts = [], [], np.linspace(0.8, 0.2, 22)
    done = False
    while not done:
        obs, r, done, trunc, info = env.step(np.array([acts[len(ks)]], np.float32))
        assert not trunc
        rewards.append(r)
        ks.append(info["k"])
    assert ks == [*range(400, 4500, 200), 4500]
    res = env.result()
    # eq. 10 recomputed per plant step: J of the update in force at step k is J[k // 10]
    scale = cfg["adapt.reward_scale"]
    J = res.J
    coop, comp = 0.5 * (J[:, 0] + J[:, 1]), 0.5 * (J[:, 0] - J[:, 1])
    for i, k1 in enumerate(ks):
        k0 = 200 * (i + 1)
        steps = np.arange(k0, k1)
        per = -100 * np.abs(coop[steps // 10]) - 100 * np.abs(comp[steps // 10]) \
            - np.abs(res.tau_T[steps])
        assert rewards[i] == pytest.approx(scale * per.mean(), rel=1e-12)
    assert info["metrics"]["final_w_AR"] == pytest.approx(float(np.float32(acts[-1])))
    assert info["return"] == pytest.approx(sum(rewards))


def test_observation_features_and_scaling(cfg, env: AdaptationEnv) -> None:
    obs, _ = env.reset(options={"mode": "active_safety", "w_hr": 0.2, "w_ar0": 0.8})
    sr = env.loop("active_safety")
    sc = env.scaling
    np.testing.assert_allclose(obs[:8], sr.x / np.array(sc.x_scale), rtol=1e-6)
    # p = [k_H, b_H, k_A, b_A] as log10(p / p_ref): 0, 0, log10 10, log10 10
    np.testing.assert_allclose(obs[8:12], [0, 0, 1, 1], atol=1e-6)
    assert obs[12] == pytest.approx(sr.X / 90.0)
    tau = sr.setup.params.K_T * (sr._xs[:200, 0] - sr._xs[:200, 2])
    assert obs[13] == pytest.approx(tau.mean() / 2.0, rel=1e-5)
    assert obs[14] == pytest.approx(np.abs(tau).mean() / 2.0, rel=1e-5)
    assert obs[15] == pytest.approx(0.8)
    assert np.all(np.abs(obs) < 15)
    assert "w_hr" not in FEATURES and "w_HR" not in FEATURES


def test_belief_features_are_the_infer_policys_filter(cfg, env: AdaptationEnv) -> None:
    """Features 17-20 are the mean, std / PRIOR_STD and 95 % interval of the same
    intent filter that the infer policy runs, window after window."""
    assert FEATURES == FEATURES_V1 + BELIEF_FEATURES and len(FEATURES) == 21
    assert PRIOR_STD == pytest.approx(np.std(np.linspace(0, 1, 100001)), rel=1e-4)
    pol = InferPolicy.from_config(cfg)
    r = run(Setup.build(cfg, "neutral"), 0.2, 0.8, ExactSolver(), certify=False, policy=pol)
    obs, _ = env.reset(options={"mode": "neutral", "w_hr": 0.2, "w_ar0": 0.8})
    for i, (est, (_, w)) in enumerate(zip(pol.estimates, pol.decisions, strict=True)):
        want = [est.mean, est.std / PRIOR_STD, *est.interval]
        np.testing.assert_allclose(obs[17:], want, rtol=1e-6, atol=1e-7, err_msg=str(i))
        assert env.estimate is not None and env.estimate.mean == est.mean
        obs, *_ = env.step([w])
    np.testing.assert_array_equal(env.result().x, r.x)
    # the prior is wide after the first window (a plateau), then the belief collapses
    assert pol.estimates[0].std > 0.05 and pol.estimates[-1].std == 0.0
    assert 0.0 <= obs[19] <= 0.2 <= obs[20] <= 1.0


def test_scaling_round_trip_and_the_format_1_observation(cfg) -> None:
    sc = ObservationScaling.from_config(cfg)
    assert ObservationScaling.from_dict(sc.to_dict()) == sc and sc.with_belief
    old = ObservationScaling.from_dict({**sc.to_dict(), "features": list(FEATURES_V1)})
    assert not old.with_belief and "std_scale" not in old.to_dict()
    setup = Setup.build(cfg, "neutral")
    args = (np.zeros(8), 10.0, np.full(200, 0.1), 0.3, setup.impedances, 90.0)
    assert old.observe(*args).shape == (17,)
    with pytest.raises(ValueError, match="estimate"):
        sc.observe(*args)
    with pytest.raises(ValueError, match="features"):
        ObservationScaling.from_dict({**sc.to_dict(), "features": ["x"]})


def test_mirror_of_the_belief_features() -> None:
    o = np.arange(21, dtype=np.float32) / 100.0
    o[17:] = [0.3, 0.5, 0.1, 0.6]
    m = mirror_observation(o)
    np.testing.assert_allclose(m[17:], [0.7, 0.5, 0.4, 0.9], atol=1e-7)
    assert m[15] == pytest.approx(1 - o[15])
    np.testing.assert_allclose(mirror_observation(m), o, atol=1e-7)  # an involution
    np.testing.assert_allclose(mirror_observation(o[:17]), m[:17], atol=1e-7)
    with pytest.raises(ValueError, match="features"):
        mirror_observation(o[:5])


def test_mirror_observation_is_the_mirrored_run(cfg) -> None:
    a, b = AdaptationEnv(cfg), AdaptationEnv(cfg)
    oa, _ = a.reset(options={"mode": "neutral", "w_hr": 0.25, "w_ar0": 0.875})
    ob, _ = b.reset(options={"mode": "neutral", "w_hr": 0.75, "w_ar0": 0.125})
    np.testing.assert_allclose(mirror_observation(oa), ob, atol=1e-6)
    for w in (0.25, 0.5, 0.0625):
        oa, ra, *_ = a.step([w])
        ob, rb, *_ = b.step([1 - w])
        np.testing.assert_allclose(mirror_observation(oa), ob, atol=1e-6)
        assert ra == pytest.approx(rb, rel=1e-12)


def test_episode_distribution_covers_both_conflicts() -> None:
    d = EpisodeDistribution()
    rng = np.random.default_rng(0)
    cases = [d.sample(rng) for _ in range(2000)]
    assert {c["mode"] for c in cases} == set(MODES)
    assert all(d.contains(c["w_hr"]) for c in cases)
    left = [c for c in cases if c["w_hr"] < 0.5]
    right = [c for c in cases if c["w_hr"] > 0.5]
    assert 0.4 < len(left) / len(cases) < 0.6
    for side in (left, right):  # automation right of the human and left of it
        assert any(c["w_ar0"] > c["w_hr"] for c in side)
        assert any(c["w_ar0"] < c["w_hr"] for c in side)
    assert not any(d.contains(w) for w in HELD_OUT_W_HR)


def test_seeded_reset_is_reproducible(cfg) -> None:
    a, b = AdaptationEnv(cfg), AdaptationEnv(cfg)
    oa, ia = a.reset(seed=11)
    ob, ib = b.reset(seed=11)
    assert ia["case"] == ib["case"]
    np.testing.assert_array_equal(oa, ob)


def test_step_refuses_before_reset_and_nonfinite(cfg) -> None:
    e = AdaptationEnv(cfg)
    with pytest.raises(RuntimeError, match="reset"):
        e.step([0.5])
    e.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        e.step([float("nan")])
    _, _, _, _, info = e.step([7.0])  # clipped to the action space
    assert info["w_AR"] == 1.0
