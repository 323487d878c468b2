"""Tests of :mod:`hsc_verify.adapt.ddpg`, :mod:`~hsc_verify.adapt.train`,
:mod:`~hsc_verify.adapt.checkpoint` and :mod:`hsc_verify.reports.evaluate`.

Oracles: the DDPG update written out by hand on toy networks (critic target
y = r + gamma (1 - d) Q_trg(S', pi_trg(S')) from the *target* networks, the
soft update theta' <- tau theta + (1 - tau) theta', the chain rule of the
deterministic policy gradient and its ascent direction); the safetensors
format (a pickle, a torch.save archive, a truncated or altered file are
refused and never unpickled); the real console script (a tiny training,
its evaluation, its resumption, which must equal an uninterrupted training bit
for bit); the committed default checkpoint and its committed evaluation table.
"""

from __future__ import annotations

import json
import pickle
import subprocess
from pathlib import Path

import numpy as np
import pytest
import torch

from hsc_verify.adapt.action import ActionMap, NonFiniteAction, action_map
from hsc_verify.adapt.checkpoint import (
    FORMAT,
    FORMAT_V1,
    CheckpointError,
    dtype_name,
    load_tensors,
)
from hsc_verify.adapt.ddpg import (
    Actor,
    Critic,
    DDPGAgent,
    DDPGSettings,
    OUNoise,
    ReplayBuffer,
    actor_specs,
    load_actor,
    save_policy,
    soft_update,
)
from hsc_verify.adapt.env import FEATURES, FEATURES_V1, EpisodeDistribution, ObservationScaling
from hsc_verify.adapt.policies import default_checkpoint, previous_checkpoint
from hsc_verify.adapt.train import train
from hsc_verify.config import load_config
from hsc_verify.solvers.status import SolverError
from tests.processes import run_process, spawned

REPO = Path(__file__).resolve().parents[3]
COMMITTED_EVAL = REPO / "validation" / "reports" / "evaluate" / "evaluation.json"
TINY = ["--set", "adapt.learning_starts=20", "--set", "adapt.eval_every=2",
        "--set", "adapt.checkpoint_every=1", "--set", "adapt.batch=16"]


def _np_mlp(net: torch.nn.Sequential, x: np.ndarray) -> np.ndarray:
    """Forward pass of a Linear/ReLU stack by hand in float64 numpy."""
    h = x.astype(np.float64)
    for m in net:
        if isinstance(m, torch.nn.Linear):
            h = h @ m.weight.detach().double().numpy().T + m.bias.detach().double().numpy()
        elif isinstance(m, torch.nn.ReLU):
            h = np.maximum(h, 0.0)
    return h


def _perturb(net: torch.nn.Module, seed: int) -> None:
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in net.parameters():
            p.add_(0.3 * torch.randn(p.shape, generator=g))


@pytest.fixture
def toy() -> DDPGAgent:
    s = DDPGSettings(hidden=5, layers=2, gamma=0.9, tau=0.01, seed=3, lr_actor=1e-3,
                     action="absolute", equivariant=False)  # a plain sigmoid actor on 4 inputs
    ag = DDPGAgent(4, s)
    # make targets differ from the online networks, and outputs non-trivial
    for net, seed in ((ag.actor, 1), (ag.critic, 2), (ag.actor_target, 3),
                      (ag.critic_target, 4)):
        _perturb(net, seed)
    return ag


def test_critic_target_uses_the_target_networks(toy: DDPGAgent) -> None:
    g = torch.Generator().manual_seed(0)
    s2 = torch.randn(6, 4, generator=g)
    r = torch.randn(6, 1, generator=g)
    d = torch.tensor([[0.0], [1.0], [0.0], [0.0], [1.0], [0.0]])
    y = toy.critic_target_values(r, s2, d).double().numpy()
    # by hand: a' = sigmoid(actor_target(s2)), y = r + gamma (1 - d) Q_trg(s2, a')
    S2 = s2.numpy()
    a2 = 1.0 / (1.0 + np.exp(-_np_mlp(toy.actor_target.net, S2)))
    q2 = _np_mlp(toy.critic_target.net, np.hstack([S2, a2]))
    want = r.numpy() + 0.9 * (1.0 - d.numpy()) * q2
    np.testing.assert_allclose(y, want, rtol=1e-5, atol=1e-6)
    # and not from the online networks
    a2o = 1.0 / (1.0 + np.exp(-_np_mlp(toy.actor.net, S2)))
    q2o = _np_mlp(toy.critic.net, np.hstack([S2, a2o]))
    assert not np.allclose(y, r.numpy() + 0.9 * (1.0 - d.numpy()) * q2o, atol=1e-3)
    # terminal rows are the reward alone
    np.testing.assert_allclose(y[[1, 4]], r.numpy()[[1, 4]], rtol=1e-6)


def test_soft_update_by_hand() -> None:
    src, tgt = Critic(3, 4, 1), Critic(3, 4, 1)
    _perturb(src, 5)
    before = [p.detach().clone() for p in tgt.parameters()]
    soft_update(tgt, src, 0.01)
    for p_t, p_s, p0 in zip(tgt.parameters(), src.parameters(), before, strict=True):
        want = 0.01 * p_s.detach().double() + 0.99 * p0.double()
        np.testing.assert_allclose(p_t.detach().double().numpy(), want.numpy(), rtol=1e-6,
                                   atol=1e-7)


def test_actor_gradient_is_the_chain_rule_and_increases_q(toy: DDPGAgent) -> None:
    g = torch.Generator().manual_seed(1)
    S = torch.randn(32, 4, generator=g)
    # the gradient of -mean Q(S, pi(S)) w.r.t. rho equals -mean dQ/dA . dpi/drho
    params = list(toy.actor.parameters())
    loss = -toy.critic(S, toy.actor(S)).mean()
    g_auto = torch.autograd.grad(loss, params)
    A = toy.actor(S).detach().requires_grad_(True)
    dQdA = torch.autograd.grad(toy.critic(S, A).sum(), A)[0]  # (32, 1)
    g_chain = [torch.zeros_like(p) for p in params]
    for i in range(S.shape[0]):
        gi = torch.autograd.grad(toy.actor(S[i:i + 1])[0, 0], params)
        for acc, gp in zip(g_chain, gi, strict=True):
            acc -= dQdA[i, 0] * gp / S.shape[0]
    for a, b in zip(g_auto, g_chain, strict=True):
        np.testing.assert_allclose(a.numpy(), b.numpy(), rtol=1e-4, atol=1e-7)
    # one small actor step on that loss increases Q(S, pi(S))
    with torch.no_grad():
        q0 = float(toy.critic(S, toy.actor(S)).mean())
    opt = torch.optim.SGD(toy.actor.parameters(), lr=1e-2)
    opt.zero_grad()
    (-toy.critic(S, toy.actor(S)).mean()).backward()
    opt.step()
    with torch.no_grad():
        assert float(toy.critic(S, toy.actor(S)).mean()) > q0


def test_update_moves_actor_and_critic_and_targets_softly(toy: DDPGAgent) -> None:
    g = torch.Generator().manual_seed(2)
    batch = (torch.randn(16, 4, generator=g), torch.rand(16, 1, generator=g),
             torch.randn(16, 1, generator=g), torch.randn(16, 4, generator=g),
             torch.zeros(16, 1))
    a0 = [p.detach().clone() for p in toy.actor.parameters()]
    t0 = [p.detach().clone() for p in toy.critic_target.parameters()]
    lc, la = toy.update(batch)
    assert np.isfinite(lc) and np.isfinite(la)
    assert any(not torch.equal(p, q) for p, q in zip(toy.actor.parameters(), a0, strict=True))
    for p_t, p_s, p0 in zip(toy.critic_target.parameters(), toy.critic.parameters(), t0,
                            strict=True):
        torch.testing.assert_close(p_t, 0.01 * p_s + 0.99 * p0, rtol=1e-5, atol=1e-6)


def test_ou_noise_recursion() -> None:
    n = OUNoise(theta=0.15, sigma=0.1)
    rng, ref = np.random.default_rng(4), np.random.default_rng(4)
    x = 0.0
    for _ in range(50):
        x = x + 0.15 * (0.0 - x) + 0.1 * ref.standard_normal()
        assert n.sample(rng) == pytest.approx(x, abs=1e-15)
    n.reset()
    assert n.x == 0.0


def test_replay_buffer_is_circular_and_round_trips() -> None:
    b = ReplayBuffer(5, 2)
    for i in range(7):
        b.add(np.full(2, i, np.float32), i / 10, -i, np.full(2, i + 1, np.float32), i == 6)
    assert len(b) == 5 and b.ptr == 2
    assert sorted(b.obs[:, 0].tolist()) == [2, 3, 4, 5, 6]
    c = ReplayBuffer.from_arrays(b.arrays())
    for k in ("obs", "act", "rew", "next_obs", "done"):
        np.testing.assert_array_equal(getattr(c, k), getattr(b, k))
    assert (c.ptr, c.size, c.capacity) == (b.ptr, b.size, b.capacity)
    s = b.sample(np.random.default_rng(0), 64)
    assert s[0].shape == (64, 2) and s[0].dtype == torch.float32


@pytest.mark.parametrize("output", ["tanh", "sigmoid"])
def test_equivariant_actor_is_exactly_mirror_symmetric(output: str) -> None:
    """pi(M S) = -pi(S) (tanh: the belief residual) or 1 - pi(S) (sigmoid), for any
    weights; M is the affine mirror of the observation, read off mirror_observation."""
    from hsc_verify.adapt.env import mirror_affine, mirror_observation

    P, c = mirror_affine()
    x = np.random.default_rng(3).standard_normal((50, len(FEATURES))).astype(np.float32)
    np.testing.assert_allclose(x @ P.T + c, mirror_observation(x), atol=1e-6)
    torch.manual_seed(1)
    actor = Actor(len(FEATURES), 32, 2, output, equivariant=True)
    _perturb(actor, 4)
    with torch.no_grad():
        a = actor(torch.from_numpy(x))
        b = actor(torch.from_numpy(mirror_observation(x)))
    amap = ActionMap("belief_residual") if output == "tanh" else ActionMap("absolute")
    want = torch.tensor([[amap.mirror(float(v))] for v in a[:, 0]])
    torch.testing.assert_close(b, want, rtol=0, atol=2e-6)
    assert "mirror_P" not in actor.state_dict()  # a fixed buffer, not saved


def test_action_map_belief_residual() -> None:
    m = ActionMap("belief_residual", 2.0, 0.0)
    assert m.w_AR(0.0, 0.3, 0.1) == 0.3 and m.w_AR(0.5, 0.3, 0.1) == pytest.approx(0.4)
    assert m.w_AR(1.0, 0.3, 0.0) == 0.3  # a collapsed belief leaves no room
    assert m.w_AR(-1.0, 0.1, 0.2) == 0.0 and m.w_AR(3.0, 0.9, 0.2) == 1.0  # clipped
    assert ActionMap("belief_residual", 2.0, 0.01).w_AR(1.0, 0.3, 0.0) == pytest.approx(0.31)
    # the mirror: 1 - w(a, m, s) = w(-a, 1 - m, s)
    assert 1 - m.w_AR(0.3, 0.2, 0.05) == pytest.approx(m.w_AR(m.mirror(0.3), 0.8, 0.05))
    assert ActionMap("absolute").w_AR(0.7) == 0.7 and ActionMap("absolute").mirror(0.7) == \
        pytest.approx(0.3)
    assert ActionMap.from_dict(m.to_dict()) == m
    with pytest.raises(ValueError):
        ActionMap("sideways")


@pytest.mark.parametrize("kind", ["absolute", "belief_residual"])
@pytest.mark.parametrize("a", [float("nan"), float("inf"), -float("inf")])
def test_a_non_finite_action_is_never_clipped(kind: str, a: float) -> None:
    """NaN compares false: clipping would make it a bound (-1 or 0) and the run look sound."""
    m = ActionMap(kind)
    with pytest.raises(NonFiniteAction, match="non-finite") as ei:
        m.clip(a)
    assert isinstance(ei.value, SolverError) and "\n" not in str(ei.value)
    with pytest.raises(NonFiniteAction):
        m.w_AR(a, 0.5, 0.1)
    assert m.clip(7.0) == 1.0 and m.clip(-7.0) == m.low


def test_non_finite_action_crosses_processes() -> None:
    e = pickle.loads(pickle.dumps(NonFiniteAction(float("nan"), "decision k = 200")))
    assert isinstance(e, NonFiniteAction) and "decision k = 200" in str(e)


def test_actor_specs_are_the_actors_own_without_allocating() -> None:
    for args in ((len(FEATURES), 7, 2, "tanh", True), (len(FEATURES_V1), 5, 1, "sigmoid", False)):
        real = {k: ("F32", tuple(v.shape)) for k, v in Actor(*args).state_dict().items()}
        assert actor_specs(*args) == real
    huge = actor_specs(len(FEATURES), 10**9, 3, "tanh", True)  # shapes only: no 84 GB
    assert huge["net.2.weight"] == ("F32", (10**9, 10**9))


def test_tensor_specs_describe_the_agents_tensors(toy: DDPGAgent) -> None:
    nets, moments = toy.tensor_specs()
    before = {k: (v.dtype, tuple(v.shape)) for k, v in toy.tensors().items()}
    assert set(before) == set(nets)  # no optimizer state before the first update
    g = torch.Generator().manual_seed(2)
    toy.update((torch.randn(8, 4, generator=g), torch.rand(8, 1, generator=g),
                torch.randn(8, 1, generator=g), torch.randn(8, 4, generator=g),
                torch.zeros(8, 1)))
    after = {k: (dtype_name(v.dtype), tuple(v.shape)) for k, v in toy.tensors().items()}
    assert after == {**nets, **moments}


# ---------------------------------------------------------------- checkpoints
@pytest.fixture
def ckpt(tmp_path: Path, cfg) -> Path:
    torch.manual_seed(0)
    actor = Actor(len(FEATURES), 100, 3, "tanh")
    _perturb(actor, 9)
    save_policy(tmp_path / "ck", actor, ObservationScaling.from_config(cfg),
                DDPGSettings.from_config(cfg), EpisodeDistribution(), 7, cfg)
    return tmp_path / "ck"


def test_checkpoint_round_trip(ckpt: Path) -> None:
    actor, scaling, side = load_actor(ckpt)
    assert side["format"] == FORMAT == "hsc_verify.ddpg.policy/2"
    assert side["episodes_done"] == 7
    assert set(side["versions"]) >= {"torch", "safetensors", "numpy", "hsc_verify"}
    assert side["observation"]["features"][15] == "w_AR"
    assert scaling.with_belief and side["architecture"]["output"] == "tanh"
    assert action_map(side) == ActionMap("belief_residual", 2.0, 0.0)
    assert "belief_mean" in side["action"]["definition"]
    assert (ckpt / "actor.safetensors").stat().st_size < 150_000
    torch.manual_seed(0)
    ref = Actor(len(FEATURES), 100, 3, "tanh")
    _perturb(ref, 9)
    x = torch.randn(10, len(FEATURES))
    torch.testing.assert_close(actor(x), ref(x), rtol=0, atol=0)
    assert float(actor(x).detach().abs().max()) <= 1.0


def _format_1(tmp_path: Path, cfg) -> Path:
    """A checkpoint as format 1 wrote it: 17 features, a sigmoid actor, no action entry."""
    torch.manual_seed(0)
    actor = Actor(len(FEATURES_V1), 100, 3)
    _perturb(actor, 3)
    sc = ObservationScaling.from_config(cfg)
    old = ObservationScaling(sc.x_scale, sc.p_ref, sc.tau_scale, FEATURES_V1)
    st = DDPGSettings.from_config(cfg.with_values({"adapt.action": "absolute"}))
    out = save_policy(tmp_path / "v1", actor, old, st, EpisodeDistribution(), 5, cfg)
    side = json.loads((out / "policy.json").read_text())
    side["format"] = FORMAT_V1
    side["action"] = "w_AR in [0, 1] (automation weight on the right path; w_AL = 1 - w_AR)"
    (out / "policy.json").write_text(json.dumps(side))
    return out


def test_format_1_checkpoint_loads_and_acts_as_before(tmp_path: Path, cfg) -> None:
    """w_AR = the sigmoid actor's output on the 17 features; no intent filter is run."""
    from hsc_verify.adapt.policies import DDPGPolicy
    from hsc_verify.sim import Setup, SteppedRun

    ck = _format_1(tmp_path, cfg)
    pol = DDPGPolicy.load(ck)
    assert pol.action.kind == "absolute" and not pol.has_belief
    assert pol.scaling.features == FEATURES_V1 and pol.actor.output == "sigmoid"
    sr = SteppedRun(Setup.build(cfg, "neutral"))
    sr.reset(0.2, 0.8)
    win = sr.advance(200)
    ctx = sr.decision_context(win)
    w = pol.decide(200, ctx)
    obs = pol.scaling.observe(sr.x, sr.X, win.tau_T, 0.8, sr.setup.impedances, 90.0)
    z = _np_mlp(pol.actor.net, obs[None])[0, 0]
    assert isinstance(w, float) and w == pytest.approx(1 / (1 + np.exp(-z)), rel=1e-6)
    # a format-1 sidecar with format-2 features (or the reverse) is refused
    side = json.loads((ck / "policy.json").read_text())
    side["format"] = FORMAT
    (ck / "policy.json").write_text(json.dumps(side))
    with pytest.raises(CheckpointError):
        load_actor(ck)


class _Boom:
    """Unpickling this would create a marker file: it must never happen."""

    def __init__(self, path: str) -> None:
        self.path = path

    def __reduce__(self):
        return (Path.touch, (Path(self.path),))


def test_pickle_file_is_refused_and_never_unpickled(ckpt: Path, tmp_path: Path) -> None:
    marker = tmp_path / "UNPICKLED"
    (ckpt / "actor.safetensors").write_bytes(pickle.dumps(_Boom(str(marker))))
    with pytest.raises(CheckpointError, match="pickle") as ei:
        load_actor(ckpt)
    assert "\n" not in str(ei.value)
    assert not marker.exists()
    # a pickle given as the file itself, without a sidecar
    lone = tmp_path / "policy.pt"
    lone.write_bytes(pickle.dumps(_Boom(str(marker)), protocol=2))
    with pytest.raises(CheckpointError, match="pickle"):
        load_actor(lone)
    assert not marker.exists()


def test_torch_save_archive_is_refused(ckpt: Path) -> None:
    torch.save(Actor(len(FEATURES), 100, 3).state_dict(), ckpt / "actor.safetensors")
    with pytest.raises(CheckpointError, match="zip archive"):
        load_actor(ckpt)


def test_truncated_or_corrupted_safetensors_are_refused(ckpt: Path) -> None:
    w = ckpt / "actor.safetensors"
    good = w.read_bytes()
    w.write_bytes(good[: len(good) // 2])  # truncated
    with pytest.raises(CheckpointError, match=r"truncated|corrupted"):
        load_actor(ckpt)
    with pytest.raises(CheckpointError):
        load_tensors(w)  # without the sidecar's hash: the header does not fit
    bad = bytearray(good)
    bad[-5] ^= 0xFF  # one flipped data byte: only the hash sees it
    w.write_bytes(bytes(bad))
    with pytest.raises(CheckpointError, match="SHA-256"):
        load_actor(ckpt)
    hdr = bytearray(good)
    hdr[8:10] = b"[x"  # broken JSON header, sizes intact
    w.write_bytes(bytes(hdr))
    with pytest.raises(CheckpointError):
        load_tensors(w)
    w.write_bytes(b"")
    with pytest.raises(CheckpointError, match="too short"):
        load_tensors(w)


def test_malformed_sidecar_is_refused(ckpt: Path) -> None:
    side = ckpt / "policy.json"
    d = json.loads(side.read_text())
    d["format"] = "something/else"
    side.write_text(json.dumps(d))
    with pytest.raises(CheckpointError, match="format"):
        load_actor(ckpt)
    side.write_text("{not json")
    with pytest.raises(CheckpointError, match="JSON"):
        load_actor(ckpt)
    side.unlink()
    with pytest.raises(CheckpointError, match="not found"):
        load_actor(ckpt)


def test_cli_refuses_a_pickled_checkpoint_in_one_line(cli: Path, ckpt: Path) -> None:
    (ckpt / "actor.safetensors").write_bytes(pickle.dumps({"a": 1}))
    p = run_process([cli, "simulate", "--policy", "ddpg", "--checkpoint", ckpt, "--json"],
                    timeout=120)
    assert p.returncode == 2
    assert p.stdout == ""
    assert p.stderr.count("\n") == 1 and "pickle" in p.stderr, p.stderr


# ------------------------------------------------------------------ training
def test_same_seed_same_policy_other_seed_other(tmp_path: Path) -> None:
    cfg = load_config(sets=TINY[1::2])
    a = train(cfg, tmp_path / "a", episodes=2, seed=5, quiet=True)
    b = train(cfg, tmp_path / "b", episodes=2, seed=5, quiet=True)
    c = train(cfg, tmp_path / "c", episodes=2, seed=6, quiet=True)
    ta, tb, tc = (load_tensors(d.out / "actor.safetensors") for d in (a, b, c))
    assert all(torch.equal(ta[k], tb[k]) for k in ta)
    assert not all(torch.equal(ta[k], tc[k]) for k in ta)
    assert a.log["episode"]["return"] == b.log["episode"]["return"]


# 35-50 s: train, a full evaluation and a resume running side by side. In the default run
# each part has its own faster test: a CLI training and its resume
# (faults/test_checkpoints.py), a bit-exact resume (test_interrupted_training_...), an
# evaluation through the CLI (reports/test_evaluate.py); this one adds their concurrency.
@pytest.mark.slow
def test_train_evaluate_resume_through_the_cli(cli: Path, tmp_path: Path) -> None:
    """3 episodes, evaluate them, resume to 5: equal to 5 episodes in one go."""
    out = tmp_path / "ck"
    p = run_process([cli, "train", "--out", out, "--episodes", "3", "--seed", "2", *TINY],
                    timeout=300)
    assert p.returncode == 0, p.stderr
    assert "it" in p.stderr or "ep" in p.stderr  # the tqdm bar is on stderr
    for f in ("actor.safetensors", "policy.json", "training.json", "learning_curve.png",
              "train_state/networks.safetensors", "train_state/replay.npz",
              "train_state/state.json"):
        assert (out / f).is_file(), f
    side = json.loads((out / "policy.json").read_text())
    assert side["episodes_done"] == 3 and side["settings"]["seed"] == 2
    assert side["format"] == "hsc_verify.ddpg.policy/2"
    assert side["action"]["kind"] == "belief_residual"
    log = json.loads((out / "training.json").read_text())
    last = log["eval"][-1]  # the greedy validation reports the ratio to the clairvoyant
    assert len(last["ratio_to_clairvoyant"]) == len(log["validation_cases"])
    assert last["geomean_ratio"] >= 0.9 and last["max_ratio"] >= last["geomean_ratio"]
    ev = tmp_path / "ev"
    with spawned([cli, "evaluate", "--checkpoint", out, "--out", ev, "--seeds", "0",
                  "--humans", "0.2"],  # the full paper part
                 stdout=subprocess.PIPE, stderr=subprocess.PIPE) as e:
        _resume_while_evaluating(cli, out, tmp_path)
        _, se = e.communicate(timeout=300)
    assert e.returncode == 0, se
    _check_evaluation(ev)


def _resume_while_evaluating(cli: Path, out: Path, tmp_path: Path) -> None:
    """Resume the 3-episode training in ``out`` to 5: equal to 5 episodes in one go; other
    learning settings on the same directory are refused."""
    p = run_process([cli, "train", "--out", out, "--episodes", "5", "--seed", "2", "--quiet",
                     *TINY], timeout=300)
    assert p.returncode == 0, p.stderr
    assert "resumed at episode 3" in p.stdout
    cfg = load_config(sets=TINY[1::2])
    straight = train(cfg, tmp_path / "straight", episodes=5, seed=2, quiet=True)
    ta = load_tensors(out / "actor.safetensors")
    tb = load_tensors(straight.out / "actor.safetensors")
    assert all(torch.equal(ta[k], tb[k]) for k in ta)
    la = json.loads((out / "train_state" / "state.json").read_text())["log"]["episode"]
    # the weights are bit-equal (above); the episode returns to 1e-12: MKL's float32
    # kernels of the acting actor are not reproducible across memory alignments
    # (seen on an AVX-512 machine: one return 1 ulp apart, 2e-15 of 8.9)
    assert la["return"] == pytest.approx(straight.log["episode"]["return"], rel=1e-12)
    # other learning settings on the same directory are refused (exit 2, one line)
    p = run_process([cli, "train", "--out", out, "--episodes", "6", "--seed", "3", "--quiet",
                     *TINY], timeout=300)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "adapt.seed" in p.stderr


def _check_evaluation(ev: Path) -> None:
    """The files and rows of the evaluation of the 3-episode checkpoint."""
    for f in ("evaluation.json", "evaluation.md", "fig9_neutral.png", "fig10.png",
              "fig10_mirrored.png", "held_out.png", "ratio_heatmap.png", "w_AR_traces.png"):
        assert (ev / f).is_file(), f
    res = json.loads((ev / "evaluation.json").read_text())
    assert {r["policy"] for r in res["rows"]} == {"fixed", "rule", "ddpg", "agreement"}
    prev = {"ddpg_previous"} if (previous_checkpoint() / "policy.json").exists() else set()
    assert {r["policy"] for r in res["standard"]["rows"]} == {
        "fixed", "rule", "ddpg", "bisection", "infer", "robust", "clairvoyant", "agreement"} | prev
    assert res["checkpoint"]["episodes_done"] == 3
    assert {c.name for c in res["project_claims"]} >= {"ddpg.vs_bisection",
                                                        "ddpg.off.geomean"}


# -------------------------------------------------- the committed default checkpoint
needs_default = pytest.mark.skipif(
    not ((default_checkpoint() / "policy.json").exists() and COMMITTED_EVAL.exists()),
    reason="models/ddpg_default or its committed evaluation is not present")


def _close(a, b, rtol: float = 1e-6, atol: float = 1e-9) -> bool:
    if isinstance(a, bool) or a is None or isinstance(a, str):
        return a == b
    if isinstance(a, list):
        return len(a) == len(b) and all(_close(x, y, rtol, atol) for x, y in zip(a, b,
                                                                               strict=True))
    return abs(a - b) <= atol + rtol * abs(b)


def _same_rows(new: list, old: list[dict]) -> None:
    assert len(new) == len(old)
    for a, b in zip((r.as_json() for r in new), old, strict=True):
        for k, v in b.items():
            assert _close(a[k], v), (b.get("group"), b["mode"], b["w_hr"], b["policy"],
                                     b.get("game"), b.get("seed"), k, a[k], v)


@pytest.mark.slow  # 28 s, a tenth of the default run: every committed evaluation row re-run.
# The default run keeps the committed default policy's row through the console script
# (test_simulate_policy_ddpg_uses_the_default_checkpoint); reproduce regenerates them all.
@needs_default
def test_committed_evaluation_is_reproduced(cfg, tmp_path: Path) -> None:
    """Re-run the committed evaluation: the paper part and the noise-off standard set in
    full, the noise-on set for the first committed seed of the Fig. 10 cases."""
    from hsc_verify.reports.evaluate import (
        COLUMNS,
        EvaluateSettings,
        Spec,
        case_seeds,
        evaluate,
        run_task,
    )

    committed = json.loads(COMMITTED_EVAL.read_text())
    st = EvaluateSettings(n_seeds=0)
    res = evaluate(cfg, default_checkpoint(), tmp_path / "ev", settings=st)
    assert res["checkpoint"]["sha256"] == committed["checkpoint"]["sha256"]
    _same_rows(res["rows"], committed["rows"])
    assert [c["holds"] for c in res["claims"]] == [c["holds"] for c in committed["claims"]]
    _same_rows(res["standard"]["rows"], committed["standard"]["rows"])
    for key, s in committed["standard"]["summary"].items():
        for k in ("geomean_ratio", "max_ratio", "collisions"):
            assert _close(res["standard"]["summary"][key][k], s[k]), (key, k)
    old = {c["id"]: c for c in committed["acceptance"]}
    for c in (v.as_json() for v in res["acceptance"]):
        if ".noise." not in c["id"]:  # the noise-on claims need the committed seeds
            assert _close(c["measured"], old[c["id"]]["measured"]), c["id"]
            assert c["holds"] == old[c["id"]]["holds"], c["id"]
    # noise on: the committed seeds are the documented generator's; re-run the first
    nz = committed["noise"]
    for mode in ("assistive", "neutral", "active_safety"):
        seeds = case_seeds(nz["base_seed"], mode, 0.2, nz["n_seeds"])
        rows = [r for r in nz["rows"] if r["mode"] == mode and r["w_hr"] == 0.2]
        assert list(dict.fromkeys(r["seed"] for r in rows)) == seeds
        specs = [Spec(mode, 0.2, 0.8, p, g, seeds[0]) for p, g in COLUMNS]
        again = [row for row, _ in run_task(dict(cfg.values), None, specs)]
        _same_rows(again, [r for r in rows if r["seed"] == seeds[0]])


@needs_default
def test_simulate_policy_ddpg_uses_the_default_checkpoint(cli: Path) -> None:
    committed = json.loads(COMMITTED_EVAL.read_text())
    row = next(r for r in committed["rows"] if r["group"] == "fig10"
               and r["mode"] == "neutral" and r["policy"] == "ddpg")
    p = run_process([cli, "simulate", "--mode", "neutral", "--w-hr", "0.2", "--w-ar", "0.8",
                     "--policy", "ddpg", "--json"], timeout=120)
    assert p.returncode == 0, p.stderr
    obj = json.loads(p.stdout)
    assert obj["policy"] == "ddpg"
    for k in ("int_abs_tau_t", "rms_lat_err_human", "final_w_AR", "min_clearance"):
        assert _close(obj[k], row[k]), k


def test_interrupted_training_checkpoints_and_resumes_exactly(cli: Path, tmp_path: Path) -> None:
    """SIGINT: the episode is finished, the state saved, exit 130; resuming equals no interrupt."""
    import signal
    import time

    out = tmp_path / "ck"
    state = out / "train_state" / "state.json"
    with spawned([cli, "train", "--out", out, "--episodes", "2000", "--seed", "4", "--quiet",
                  *TINY], stdout=subprocess.PIPE, stderr=subprocess.PIPE) as p:
        t0 = time.monotonic()
        while not state.exists() and time.monotonic() - t0 < 120 and p.poll() is None:
            time.sleep(0.05)
        time.sleep(0.3)
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    assert err.strip().splitlines()[-1] == "hsc-verify: interrupted"
    done = json.loads(state.read_text())["episode"]
    assert 1 <= done < 2000
    assert json.loads((out / "policy.json").read_text())["episodes_done"] == done
    cfg = load_config(sets=TINY[1::2])
    resumed = train(cfg, out, episodes=done + 2, seed=4, quiet=True)
    assert resumed.resumed_from == done
    straight = train(cfg, tmp_path / "straight", episodes=done + 2, seed=4, quiet=True)
    ta = load_tensors(out / "actor.safetensors")
    tb = load_tensors(straight.out / "actor.safetensors")
    assert all(torch.equal(ta[k], tb[k]) for k in ta)
