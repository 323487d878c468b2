"""DDPG over a population (issue 23): the format-3 observation, the robust residual, the
collision penalty, population episodes and the population validation."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
import torch

from hsc_verify.adapt.action import ActionMap
from hsc_verify.adapt.ddpg import Actor, DDPGSettings, load_actor, save_policy
from hsc_verify.adapt.env import (
    FEATURES_V3,
    AdaptationEnv,
    ObservationScaling,
    mirror_affine,
    mirror_observation,
)
from hsc_verify.adapt.policies import DDPGPolicy
from hsc_verify.adapt.population_episodes import PopulationEpisodes
from hsc_verify.adapt.robust import RobustPolicy
from hsc_verify.adapt.train import BEST_DIR, POPULATION_PRESET, train
from hsc_verify.adapt.validation import evaluate_population, validation_score
from hsc_verify.config import ConfigError, load_config
from hsc_verify.scenario.population import Population, Split
from hsc_verify.sim import run
from hsc_verify.sim.families import drawn_driver

from .conftest import SETS

pytestmark = pytest.mark.timeout(240)


@pytest.fixture(scope="module")
def pop() -> Population:
    return Population.load("default")


@pytest.fixture(scope="module")
def robust_cfg():
    return load_config(sets=[f"{k}={v}" for k, v in POPULATION_PRESET.items()])


def test_the_format_3_mirror_is_an_involution_and_affine() -> None:
    rng = np.random.default_rng(0)
    o = rng.normal(size=(5, len(FEATURES_V3))).astype(np.float32)
    o[:, 21] = rng.uniform(size=5)  # a confidence
    o[:, 22] = rng.uniform(size=5)  # robust's weight
    m = mirror_observation(o)
    # w -> 1 - w twice is exact only to float32 rounding (one ulp of 1)
    np.testing.assert_allclose(mirror_observation(m), o, rtol=0, atol=2.4e-7)
    np.testing.assert_array_equal(m[:, 21], o[:, 21])  # the confidence is symmetric
    np.testing.assert_allclose(m[:, 22], 1.0 - o[:, 22], atol=1e-7)
    np.testing.assert_array_equal(m[:, 24], -o[:, 24])  # the recent torque changes sign
    P, c = mirror_affine(len(FEATURES_V3))
    np.testing.assert_allclose(o @ P.T + c, m, atol=1e-6)


def test_the_robust_residual_is_robust_at_zero_and_widens_as_confidence_drops() -> None:
    amap = ActionMap("robust_residual", 0.3, 0.05)
    assert amap.w_AR(0.0, base=0.37, confidence=0.2) == 0.37
    assert amap.w_AR(1.0, base=0.5, confidence=1.0) == pytest.approx(0.55)
    assert amap.w_AR(1.0, base=0.5, confidence=0.0) == pytest.approx(0.85)
    assert amap.w_AR(-1.0, base=0.1, confidence=0.0) == 0.0  # clipped to the range
    assert amap.mirror(0.4) == -0.4
    with pytest.raises(ValueError, match="robust's weight"):
        amap.w_AR(0.5)


def test_the_robust_residual_needs_the_robust_observation() -> None:
    with pytest.raises(ConfigError, match="robust_residual"):
        load_config(sets=["adapt.action=robust_residual"])
    with pytest.raises(ConfigError, match="robust_residual"):
        load_config(sets=["adapt.observation=robust"])


def test_the_format_3_observation_needs_robust_and_confidence(robust_cfg) -> None:
    sc = replace(ObservationScaling.from_config(robust_cfg), features=FEATURES_V3)
    assert sc.with_belief and sc.with_robust
    env = AdaptationEnv(robust_cfg)
    assert env.scaling.features == FEATURES_V3
    obs, _ = env.reset(options={"mode": "neutral", "w_hr": 0.2, "w_ar0": 0.8})
    assert obs.shape == (len(FEATURES_V3),) and np.isfinite(obs).all()
    assert obs[21] == pytest.approx(env.estimate.confidence, abs=1e-6)
    assert obs[22] == pytest.approx(env.robust_w, abs=1e-6)
    with pytest.raises(ValueError, match="format-3"):
        sc.observe(np.zeros(8), 10.0, np.zeros(200), 0.5, env.loop("neutral").setup.impedances,
                   90.0, env.estimate)


def test_population_episodes_draw_train_drivers_reproducibly(robust_cfg, pop) -> None:
    from gymnasium.utils import seeding

    cases = []
    for _ in range(2):
        env = AdaptationEnv(robust_cfg, PopulationEpisodes(pop))
        env.np_random = seeding.np_random(3)[0]
        cases.append([env.reset()[1]["case"] for _ in range(3)])
    assert cases[0] == cases[1]
    assert all(c["driver"].startswith("train-") for c in cases[0])
    draw = pop.driver(Split.TRAIN, int(cases[0][0]["driver"].split("-")[1]))
    assert (cases[0][0]["w_hr"], cases[0][0]["w_ar0"], cases[0][0]["mode"]) == (
        draw.w_HR, draw.w_AR0, draw.mode)


def _episode(env: AdaptationEnv, options: dict, w: float) -> tuple[float, dict]:
    env.reset(options=options)
    done, ret, info = False, 0.0, {}
    while not done:
        _, r, done, _, info = env.step(np.array([w]))
        ret += r
    return ret, info


def test_the_collision_penalty_lowers_a_collided_episode_by_exactly_itself() -> None:
    # w_HR = w_AR = 0.5: both steer at the obstacle, the run collides
    case = {"mode": "neutral", "w_hr": 0.5, "w_ar0": 0.5}
    r0, i0 = _episode(AdaptationEnv(load_config()), case, 0.5)
    r5, i5 = _episode(AdaptationEnv(load_config(sets=["adapt.collision_penalty=5"])), case, 0.5)
    assert i0["metrics"]["collision"] and i5["metrics"]["collision"]
    assert r5 == pytest.approx(r0 - 5.0, abs=1e-12)
    # no collision: the same return
    ok = {"mode": "neutral", "w_hr": 0.2, "w_ar0": 0.2}
    q0, _ = _episode(AdaptationEnv(load_config()), ok, 0.2)
    q5, _ = _episode(AdaptationEnv(load_config(sets=["adapt.collision_penalty=5"])), ok, 0.2)
    assert q0 == q5


def _zero_actor(n: int) -> Actor:
    actor = Actor(n, 8, 1, "tanh", True)
    with torch.no_grad():
        for p in actor.parameters():
            p.zero_()
    return actor


def test_an_actor_that_outputs_zero_is_the_robust_policy_bit_for_bit(tmp_path, robust_cfg,
                                                                     pop) -> None:
    s = DDPGSettings.from_config(robust_cfg)
    env = AdaptationEnv(robust_cfg)
    save_policy(tmp_path, _zero_actor(len(FEATURES_V3)), env.scaling, s,
                PopulationEpisodes(pop), 0, robust_cfg)
    side = json.loads((tmp_path / "policy.json").read_text())
    assert side["format"] == "hsc_verify.ddpg.policy/3"
    assert set(side["robust"]) == {"fallback", "threshold", "margin", "persist", "beyond"}
    load_actor(tmp_path)  # the checkpoint loads as format 3
    for i in range(3):
        d = pop.driver(Split.TEST, i)
        _, setup, solver, driver = drawn_driver(robust_cfg.values, d.keys, d.mode)
        runs = [run(setup, d.w_HR, d.w_AR0, solver, "linear", certify=False, policy=p,
                    driver=driver)
                for p in (DDPGPolicy.load(tmp_path), RobustPolicy.from_config(robust_cfg))]
        np.testing.assert_array_equal(runs[0].tau_T, runs[1].tau_T)


def test_population_validation_scores_the_robust_reference(robust_cfg, pop) -> None:
    env = AdaptationEnv(robust_cfg)
    draws = pop.draw(Split.VALIDATION, 2)
    ev = evaluate_population(env, None, draws, [1.0, None])
    assert len(ev["ratio_to_hindsight"]) == 1  # only the ranked driver has a ratio
    assert ev["ratio_to_hindsight"][0] == pytest.approx(ev["int_abs_tau_t"][0])
    assert validation_score(ev) == (ev["avoidable_collisions"], ev["geomean_ratio"])
    assert ev["avoidable_collisions"] <= 1  # the unranked driver's collision is not avoidable


def test_train_over_a_population_writes_the_best_validation(tmp_path, pop) -> None:
    sets = [*(f"{k}={v}" for k, v in POPULATION_PRESET.items()), *SETS,  # SETS win
            "adapt.population_validation=2"]
    cfg = load_config(sets=sets)
    from hsc_verify.reports.plots import plot_learning_curve

    r = train(cfg, tmp_path, episodes=4, quiet=True, population=pop, plot=plot_learning_curve)
    assert r.episodes_done == 4
    assert (tmp_path / "learning_curve.png").stat().st_size > 10_000
    log = json.loads((tmp_path / "training.json").read_text())
    assert log["yardstick"] == "hindsight" and len(log["validation_drivers"]) == 2
    assert log["robust_reference"]["geomean_ratio"] > 0
    assert all(v.startswith("validation-") for v in log["validation_drivers"])
    best = json.loads((tmp_path / BEST_DIR / "policy.json").read_text())
    assert best["format"] == "hsc_verify.ddpg.policy/3"
    # training.json rounds to 6 significant digits; the sidecar keeps full precision
    score = validation_score(best["validation"])
    assert log["best"]["score"] == pytest.approx(list(score), rel=1e-5)
    assert list(score) == pytest.approx(list(min(validation_score(e) for e in log["eval"])),
                                        rel=1e-5)


def test_same_seed_same_population_actor(tmp_path, pop) -> None:
    sets = [*(f"{k}={v}" for k, v in POPULATION_PRESET.items()), *SETS,  # SETS win
            "adapt.population_validation=1"]
    cfg = load_config(sets=sets)
    shas = []
    for name in ("a", "b"):
        train(cfg, tmp_path / name, episodes=3, quiet=True, population=pop)
        shas.append(json.loads((tmp_path / name / "policy.json").read_text())["sha256"])
    assert shas[0] == shas[1]


def test_the_train_command_applies_the_preset_under_the_given_keys(tmp_path, capsys) -> None:
    """``train --population``: the preset's keys unless --set gives them; its line names the
    hindsight switch and the avoidable collisions."""
    from hsc_verify.cli import main

    sets = [a for kv in [*SETS, "adapt.population_validation=1", "adapt.action_kappa=0.7"]
            for a in ("--set", kv)]
    assert main(["train", "--population", "default", "--out", str(tmp_path), "--episodes",
                 "2", "--quiet", *sets]) == 0
    out = capsys.readouterr().out
    assert "hindsight switch's" in out and "avoidable" in out
    side = json.loads((tmp_path / "policy.json").read_text())
    st = side["settings"]
    assert st["action_kappa"] == 0.7  # given with --set
    for key in ("observation", "action", "action_floor", "collision_penalty"):
        assert st[key] == POPULATION_PRESET[f"adapt.{key}"], key  # from the preset
    assert side["episode_distribution"]["population"] == "default"
    assert side["format"] == "hsc_verify.ddpg.policy/3"


def test_an_unknown_population_is_one_line(tmp_path, capsys) -> None:
    from hsc_verify.cli import main

    status = main(["train", "--population", "nowhere", "--out", str(tmp_path / "t"),
                   "--episodes", "1"])
    err = capsys.readouterr().err.strip()
    assert status == 2 and "no such population" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "t").exists()  # refused before anything is written


def test_the_action_l2_term_adds_lambda_mean_a_squared_to_the_actor_loss() -> None:
    from hsc_verify.adapt.ddpg import DDPGAgent, ReplayBuffer

    rng = np.random.default_rng(1)
    buf = ReplayBuffer(64, len(FEATURES_V3))
    for _ in range(64):
        o = rng.normal(size=len(FEATURES_V3)).astype(np.float32)
        buf.add(o, float(rng.uniform(-1, 1)), -1.0, o, False)
    batch = buf.sample(np.random.default_rng(2), 32)
    base = DDPGSettings(hidden=8, layers=1, action="robust_residual", observation="robust")
    # the losses are float32: a large lambda makes the term large beside their rounding
    agents = [DDPGAgent(len(FEATURES_V3), replace(base, action_l2=lam)) for lam in (0.0, 1e3)]
    with torch.no_grad():
        pi2 = float(torch.mean(agents[0].actor(batch[0]) ** 2))
    (_, la0), (_, la1) = (ag.update(batch) for ag in agents)
    assert la1 - la0 == pytest.approx(1e3 * pi2, rel=1e-4)
    with pytest.raises(ConfigError, match="residual"):
        load_config(sets=["adapt.action=absolute", "adapt.action_l2=1"])


def test_a_population_training_resumes_exactly(tmp_path, pop) -> None:
    """3 episodes, then 2 more from the saved state, equal 5 at once: the actor, the best
    validation's actor and the log's hindsight switch and best score."""
    from hsc_verify.adapt.checkpoint import load_tensors

    sets = [*(f"{k}={v}" for k, v in POPULATION_PRESET.items()), *SETS,  # SETS win
            "adapt.population_validation=2"]
    cfg = load_config(sets=sets)
    train(cfg, tmp_path / "r", episodes=3, quiet=True, population=pop)
    resumed = train(cfg, tmp_path / "r", episodes=5, quiet=True, population=pop)
    assert resumed.resumed_from == 3
    train(cfg, tmp_path / "s", episodes=5, quiet=True, population=pop)
    for part in ("actor.safetensors", f"{BEST_DIR}/actor.safetensors"):
        ta, tb = (load_tensors(tmp_path / d / part) for d in ("r", "s"))
        assert all(torch.equal(ta[k], tb[k]) for k in ta), part
    la, lb = (json.loads((tmp_path / d / "training.json").read_text()) for d in ("r", "s"))
    assert la["hindsight"] == lb["hindsight"] and la["best"] == lb["best"]
    # a session also validates its last episode (episode 3 here); the schedule's are alike
    sched = [{k: v for k, v in e.items() if "wall" not in k} for e in lb["eval"]
             if e["episode"] % 2 == 0]
    assert [{k: v for k, v in e.items() if "wall" not in k} for e in la["eval"]
            if e["episode"] % 2 == 0] == sched
