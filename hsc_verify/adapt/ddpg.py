"""DDPG for the automation's intent adaptation (adaptation.md; the paper's §3.2, Table 1).

Written for this toolkit in torch. Four networks: actor pi(S; rho), critic
Q(S, A; varrho) and their targets, each a multilayer perceptron with
``adapt.layers`` = 3 hidden layers of ``adapt.hidden`` = 100 ReLU units (the
actor ends in a sigmoid, so w_AR = pi(S) lies in [0, 1]; the critic takes
[S, A] and ends linearly). The output layers start uniform in +-3e-3
(Lillicrap et al. 2016), the others with torch's default initialisation.

One decision of the environment (:class:`~hsc_verify.adapt.env.AdaptationEnv`, 200
plant steps) is one time step of the paper's Algorithm 1. At every time step,
once ``adapt.learning_starts`` = 300 transitions are stored, the agent does
``adapt.updates_per_step`` (default 1) gradient steps, each:

1. a minibatch of ``adapt.batch`` = 128 transitions drawn uniformly (with
   replacement) from the circular replay buffer of ``adapt.buffer`` = 1e5;
2. critic target y = r + gamma (1 - d) Q_trg(S', pi_trg(S')) from the target
   networks (gamma = 0.9; d = 1 at the end of the scenario);
3. critic step: Adam (lr 1e-3) on the mean of (Q(S, A) - y)^2;
4. actor step: Adam (lr 1e-3) on -mean Q(S, pi(S)), whose gradient is the
   deterministic policy gradient grad_A Q(S, A)|_{A = pi(S)} . grad_rho pi(S)
   (the paper's eq. 7 prints a sum where the chain rule has a product);
5. soft target updates theta' <- tau theta + (1 - tau) theta', tau = 0.01.

Exploration: an Ornstein-Uhlenbeck process per episode (started at 0),
n_{k+1} = n_k - theta n_k + sigma N(0, 1) per decision (``adapt.ou_theta``,
``adapt.ou_sigma``), added to pi(S) and clipped to [0, 1].

Reproducibility: ``torch.manual_seed(seed)`` before the networks are built;
every later random draw (episode cases, noise, minibatches) comes from numpy
Generators seeded from the same seed; one thread, deterministic algorithms.
Training resumes exactly: a checkpoint holds the networks, the optimizers'
moments, the replay buffer, both generators' states and the log, so an
interrupted and resumed training equals an uninterrupted one bit for bit.

Directory written by :func:`train` (``--out DIR``):

- ``actor.safetensors`` + ``policy.json``: the policy checkpoint (see
  :mod:`hsc_verify.adapt.checkpoint`);
- ``training.json``: the log (per episode and per evaluation);
- ``learning_curve.png``;
- ``train_state/``: what resuming needs (``networks.safetensors``,
  ``replay.npz``, ``state.json``); ``train`` on a directory holding it resumes.
"""

from __future__ import annotations

import copy
import math
import shutil
import signal
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np
import torch
from torch import nn

from ..config import Config, ConfigError
from ..params import MODES
from .checkpoint import (
    FORMAT,
    SIDECAR,
    WEIGHTS,
    CheckpointError,
    load_tensors,
    read_json,
    save_tensors,
    sha256_file,
    versions,
    write_json,
)
from .env import (
    FEATURES,
    AdaptationEnv,
    EpisodeDistribution,
    ObservationScaling,
    mirror_observation,
)

__all__ = [
    "VALIDATION_CASES",
    "Actor",
    "Critic",
    "DDPGAgent",
    "DDPGSettings",
    "OUNoise",
    "ReplayBuffer",
    "TrainSummary",
    "load_actor",
    "save_policy",
    "soft_update",
    "train",
]

#: Greedy-policy validation cases of the learning curve: (mode, w_HR, w_AR0),
#: humans from the training support whose own path clears the obstacle, the
#: automation starting on the opposite side; none is an evaluation case (those
#: use w_HR = 0.2, 0.8 and held-out humans).
VALIDATION_CASES: tuple[tuple[str, float, float], ...] = tuple(
    (m, w, round(1.0 - w, 10)) for m in MODES for w in (0.1, 0.15, 0.85, 0.9))

STATE_DIR = "train_state"


# ------------------------------------------------------------------ settings
@dataclass(frozen=True)
class DDPGSettings:
    """The DDPG settings (``adapt.*`` keys, the paper's Table 1 where it has a value)."""

    episodes: int = 3000
    seed: int = 0
    hidden: int = 100
    layers: int = 3
    lr_actor: float = 1e-3
    lr_critic: float = 1e-3
    gamma: float = 0.9
    batch: int = 128
    buffer: int = 100_000
    learning_starts: int = 300
    tau: float = 0.01
    ou_theta: float = 0.15
    ou_sigma: float = 0.1
    updates_per_step: int = 1
    mirror: bool = True
    eval_every: int = 100
    checkpoint_every: int = 100
    reward_scale: float = 1e-5
    hold_steps: int = 200

    @classmethod
    def from_config(cls, cfg: Config) -> DDPGSettings:
        return cls(**{f: cfg[f"adapt.{f}"] for f in cls.__dataclass_fields__})

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def learning_keys(self) -> dict[str, Any]:
        """The settings that change what is learned (not the schedule of logs)."""
        d = self.to_dict()
        for k in ("episodes", "eval_every", "checkpoint_every"):
            d.pop(k)
        return d


# ------------------------------------------------------------------ networks
def mlp(n_in: int, hidden: int, layers: int, n_out: int) -> nn.Sequential:
    """``layers`` hidden Linear+ReLU layers of ``hidden`` units, then a linear output."""
    mods: list[nn.Module] = []
    d = n_in
    for _ in range(layers):
        mods += [nn.Linear(d, hidden), nn.ReLU()]
        d = hidden
    out = nn.Linear(d, n_out)
    nn.init.uniform_(out.weight, -3e-3, 3e-3)
    nn.init.uniform_(out.bias, -3e-3, 3e-3)
    mods.append(out)
    return nn.Sequential(*mods)


class Actor(nn.Module):
    """pi(S): observation -> w_AR in [0, 1] (sigmoid output)."""

    def __init__(self, obs_dim: int, hidden: int = 100, layers: int = 3) -> None:
        super().__init__()
        self.obs_dim, self.hidden, self.layers = obs_dim, hidden, layers
        self.net = mlp(obs_dim, hidden, layers, 1)

    def forward(self, s: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.net(s))


class Critic(nn.Module):
    """Q(S, A): observation and action -> expected discounted return."""

    def __init__(self, obs_dim: int, hidden: int = 100, layers: int = 3) -> None:
        super().__init__()
        self.net = mlp(obs_dim + 1, hidden, layers, 1)

    def forward(self, s: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([s, a], dim=-1))


def soft_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    """theta' <- tau theta + (1 - tau) theta' for every parameter (the paper's eq. 8)."""
    with torch.no_grad():
        for tp, sp in zip(target.parameters(), source.parameters(), strict=True):
            tp.mul_(1.0 - tau).add_(sp, alpha=tau)


# ------------------------------------------------------------ noise, buffer
@dataclass
class OUNoise:
    """Ornstein-Uhlenbeck exploration noise, one sample per decision (dt = 1).

    n_{k+1} = n_k + theta (mu - n_k) + sigma N(0, 1); :meth:`reset` at each episode.
    """

    theta: float
    sigma: float
    mu: float = 0.0
    x: float = 0.0

    def reset(self) -> None:
        self.x = self.mu

    def sample(self, rng: np.random.Generator) -> float:
        self.x = self.x + self.theta * (self.mu - self.x) + self.sigma * float(
            rng.standard_normal())
        return self.x


class ReplayBuffer:
    """Circular buffer of transitions (S, A, R, S', done), float32 arrays."""

    def __init__(self, capacity: int, obs_dim: int) -> None:
        self.capacity, self.obs_dim = int(capacity), int(obs_dim)
        self.obs = np.zeros((self.capacity, obs_dim), np.float32)
        self.act = np.zeros((self.capacity, 1), np.float32)
        self.rew = np.zeros((self.capacity, 1), np.float32)
        self.next_obs = np.zeros((self.capacity, obs_dim), np.float32)
        self.done = np.zeros((self.capacity, 1), np.float32)
        self.ptr = 0
        self.size = 0

    def __len__(self) -> int:
        return self.size

    def add(self, o: np.ndarray, a: float, r: float, o2: np.ndarray, d: bool) -> None:
        i = self.ptr
        self.obs[i], self.act[i, 0], self.rew[i, 0] = o, a, r
        self.next_obs[i], self.done[i, 0] = o2, float(d)
        self.ptr = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, rng: np.random.Generator, n: int) -> tuple[torch.Tensor, ...]:
        """n transitions drawn uniformly with replacement, as torch tensors."""
        idx = rng.integers(0, self.size, size=n)
        return tuple(torch.from_numpy(a[idx]) for a in
                     (self.obs, self.act, self.rew, self.next_obs, self.done))

    def arrays(self) -> dict[str, np.ndarray]:
        """The stored part, oldest first is not kept: raw arrays plus ptr and size."""
        n = self.size
        return {"obs": self.obs[:n], "act": self.act[:n], "rew": self.rew[:n],
                "next_obs": self.next_obs[:n], "done": self.done[:n],
                "ptr": np.array(self.ptr), "size": np.array(n), "capacity": np.array(self.capacity)}

    @classmethod
    def from_arrays(cls, d: dict[str, np.ndarray]) -> ReplayBuffer:
        n, cap = int(d["size"]), int(d["capacity"])
        buf = cls(cap, d["obs"].shape[1])
        for k in ("obs", "act", "rew", "next_obs", "done"):
            getattr(buf, k)[:n] = d[k]
        buf.ptr, buf.size = int(d["ptr"]), n
        return buf


# --------------------------------------------------------------------- agent
class DDPGAgent:
    """Actor, critic, their targets and Adam optimizers; :meth:`update` is one step.

    Parameters
    ----------
    obs_dim
        Observation length.
    s
        Settings (sizes, learning rates, gamma, tau, seed).
    """

    def __init__(self, obs_dim: int, s: DDPGSettings) -> None:
        self.s = s
        torch.manual_seed(s.seed)
        self.actor = Actor(obs_dim, s.hidden, s.layers)
        self.critic = Critic(obs_dim, s.hidden, s.layers)
        self.actor_target = copy.deepcopy(self.actor)
        self.critic_target = copy.deepcopy(self.critic)
        for p in (*self.actor_target.parameters(), *self.critic_target.parameters()):
            p.requires_grad_(False)
        # fused: one kernel per step on CPU (same Adam update, ~25 % faster here)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=s.lr_actor, fused=True)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=s.lr_critic,
                                           fused=True)

    def act(self, obs: np.ndarray) -> float:
        """The greedy action pi(S) as a Python float (float32 network)."""
        with torch.no_grad():
            return float(self.actor(torch.from_numpy(np.asarray(obs, np.float32)[None]))[0, 0])

    def critic_target_values(self, r: torch.Tensor, s2: torch.Tensor, d: torch.Tensor
                             ) -> torch.Tensor:
        """y = r + gamma (1 - d) Q_trg(S', pi_trg(S')) (Algorithm 1, step 6)."""
        with torch.no_grad():
            return r + self.s.gamma * (1.0 - d) * self.critic_target(s2, self.actor_target(s2))

    def update(self, batch: tuple[torch.Tensor, ...]) -> tuple[float, float]:
        """One critic step, one actor step and the soft target updates; the two losses."""
        s, a, r, s2, d = batch
        y = self.critic_target_values(r, s2, d)
        q = self.critic(s, a)
        lc = torch.mean((q - y) ** 2)
        self.critic_opt.zero_grad()
        lc.backward()
        self.critic_opt.step()
        la = -torch.mean(self.critic(s, self.actor(s)))
        # the gradient w.r.t. the actor's parameters only (the critic's are not touched):
        # grad_rho = -mean grad_A Q(S, A)|_{A = pi(S)} . grad_rho pi(S)
        params = list(self.actor.parameters())
        for p, g in zip(params, torch.autograd.grad(la, params), strict=True):
            p.grad = g
        self.actor_opt.step()
        soft_update(self.actor_target, self.actor, self.s.tau)
        soft_update(self.critic_target, self.critic, self.s.tau)
        return float(lc.detach()), float(la.detach())

    # ---------------------------------------------------------- state I/O
    def tensors(self) -> dict[str, torch.Tensor]:
        """Every tensor of the agent (networks and optimizer moments), flat names."""
        out: dict[str, torch.Tensor] = {}
        for name in ("actor", "critic", "actor_target", "critic_target"):
            for k, v in getattr(self, name).state_dict().items():
                out[f"{name}.{k}"] = v
        for name in ("actor_opt", "critic_opt"):
            for i, st in getattr(self, name).state_dict()["state"].items():
                for k, v in st.items():
                    out[f"{name}.{i}.{k}"] = v if torch.is_tensor(v) else torch.tensor(v)
        return out

    def opt_groups(self) -> dict[str, Any]:
        """The optimizers' parameter groups (JSON-able)."""
        out = {}
        for name in ("actor_opt", "critic_opt"):
            groups = copy.deepcopy(getattr(self, name).state_dict()["param_groups"])
            for g in groups:
                g["betas"] = list(g["betas"])
            out[name] = groups
        return out

    def load(self, t: dict[str, torch.Tensor], groups: dict[str, Any]) -> None:
        """Restore :meth:`tensors` and :meth:`opt_groups`."""
        for name in ("actor", "critic", "actor_target", "critic_target"):
            net = getattr(self, name)
            pre = f"{name}."
            sd = {k[len(pre):]: v for k, v in t.items() if k.startswith(pre)}
            net.load_state_dict(sd, strict=True)
        for name in ("actor_opt", "critic_opt"):
            opt = getattr(self, name)
            state: dict[int, dict[str, torch.Tensor]] = {}
            pre = f"{name}."
            for k, v in t.items():
                if k.startswith(pre):
                    i, key = k[len(pre):].split(".", 1)
                    state.setdefault(int(i), {})[key] = v
            gs = copy.deepcopy(groups[name])
            for g in gs:
                g["betas"] = tuple(g["betas"])
            opt.load_state_dict({"state": state, "param_groups": gs})


# ----------------------------------------------------------- policy files
def save_policy(out: str | Path, actor: Actor, scaling: ObservationScaling,
                settings: DDPGSettings, distribution: EpisodeDistribution, episodes_done: int,
                cfg: Config, extra: dict[str, Any] | None = None) -> Path:
    """Write ``actor.safetensors`` and its ``policy.json`` sidecar into ``out``."""
    out = Path(out)
    w = out / WEIGHTS
    save_tensors(actor.state_dict(), w, metadata={"format": FORMAT})
    side = {
        "format": FORMAT,
        "weights": WEIGHTS,
        "sha256": sha256_file(w),
        "architecture": {"obs_dim": actor.obs_dim, "hidden": actor.hidden,
                         "layers": actor.layers, "activation": "relu", "output": "sigmoid",
                         "dtype": "float32"},
        "observation": scaling.to_dict(),
        "action": "w_AR in [0, 1] (automation weight on the right path; w_AL = 1 - w_AR)",
        "settings": settings.to_dict(),
        "episode_distribution": distribution.to_dict(),
        "episodes_done": episodes_done,
        "config": {k: _jsonable(v) for k, v in sorted(cfg.values.items())},
        "versions": versions(),
    }
    if extra:
        side.update(extra)
    write_json(out / SIDECAR, side)
    return out


def _jsonable(v: Any) -> Any:
    if isinstance(v, tuple):
        return list(v)
    return v


def load_actor(checkpoint: str | Path) -> tuple[Actor, ObservationScaling, dict[str, Any]]:
    """The actor, its observation scaling and its sidecar, from a checkpoint.

    Parameters
    ----------
    checkpoint
        The checkpoint directory (or its ``actor.safetensors`` / ``policy.json``).

    Raises
    ------
    CheckpointError
        For anything but an intact safetensors file with its sidecar; nothing
        is ever unpickled.
    """
    from .checkpoint import check_safetensors_file, policy_paths

    wpath, spath = policy_paths(checkpoint)
    check_safetensors_file(wpath)  # a pickle given directly is refused before anything else
    side = read_json(spath)
    if side.get("format") != FORMAT:
        raise CheckpointError(spath, f"format {side.get('format')!r} is not {FORMAT!r}")
    try:
        arch = side["architecture"]
        scaling = ObservationScaling.from_dict(side["observation"])
        obs_dim, hidden, layers = int(arch["obs_dim"]), int(arch["hidden"]), int(arch["layers"])
        sha = str(side["sha256"])
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(spath, f"malformed sidecar ({exc})") from None
    if obs_dim != len(FEATURES):
        raise CheckpointError(spath, f"obs_dim = {obs_dim}, this toolkit observes "
                                     f"{len(FEATURES)} features")
    tensors = load_tensors(wpath, sha256=sha)
    actor = Actor(obs_dim, hidden, layers)
    try:
        actor.load_state_dict(tensors, strict=True)
    except RuntimeError as exc:
        first = str(exc).strip().splitlines()[0]
        raise CheckpointError(wpath, f"tensors do not fit the sidecar's architecture ({first})"
                              ) from None
    actor.eval()
    return actor, scaling, side


# ----------------------------------------------------------------- training
@dataclass
class TrainSummary:
    """What a (possibly resumed) training did."""

    out: Path
    episodes_done: int
    resumed_from: int
    elapsed_s: float
    session_s: float
    final_eval: dict[str, Any] | None
    log: dict[str, Any] = field(repr=False, default_factory=dict)


@contextmanager
def _torch_determinism() -> Iterator[None]:
    """One thread and deterministic algorithms, restored afterwards."""
    n = torch.get_num_threads()
    det = torch.are_deterministic_algorithms_enabled()
    torch.set_num_threads(1)
    torch.use_deterministic_algorithms(True)
    try:
        yield
    finally:
        torch.set_num_threads(n)
        torch.use_deterministic_algorithms(det)


class _StopFlag:
    """First SIGINT: finish the episode, checkpoint, stop. Second: interrupt at once."""

    def __init__(self) -> None:
        self.stop = False
        self._old: Any = None

    def __enter__(self) -> _StopFlag:
        import threading

        if threading.current_thread() is threading.main_thread():
            self._old = signal.signal(signal.SIGINT, self._handle)
        return self

    def _handle(self, signum: int, frame: Any) -> None:
        if self.stop:
            raise KeyboardInterrupt
        self.stop = True

    def __exit__(self, *exc: Any) -> None:
        if self._old is not None:
            signal.signal(signal.SIGINT, self._old)


def evaluate_greedy(env: AdaptationEnv, agent: DDPGAgent | None,
                    cases: tuple[tuple[str, float, float], ...] = VALIDATION_CASES
                    ) -> dict[str, Any]:
    """Run the greedy actor on fixed cases; mean return, collisions, weight error.

    ``agent=None`` runs the agree bound (w_AR = w_HR at every decision; the
    first window still runs with the case's w_AR0). The weight error is the
    mean of abs(w_AR - w_HR) over the decisions before the obstacle.
    """
    rets, cols, errs = [], 0, []
    for mode, w_hr, w_ar0 in cases:
        obs, _ = env.reset(options={"mode": mode, "w_hr": w_hr, "w_ar0": w_ar0})
        ret, done, info = 0.0, False, {}
        ws = []
        while not done:
            a = agent.act(obs) if agent is not None else w_hr
            obs, r, done, _, info = env.step(np.array([a], np.float32))
            ws.append(info["w_AR"])
            ret += r
        rets.append(ret)
        cols += int(info["metrics"]["collision"])
        # weights of the decisions up to the obstacle (k = 200 .. 2200, X <= 88 m)
        errs.append(float(np.mean(np.abs(np.array(ws[:11]) - w_hr))))
    return {"mean_return": float(np.mean(rets)), "collisions": cols,
            "mean_abs_w_err": float(np.mean(errs)), "returns": [float(r) for r in rets]}


def _new_log() -> dict[str, Any]:
    return {"episode": {k: [] for k in ("return", "mode", "w_hr", "w_ar0", "collision",
                                        "final_w_AR", "critic_loss", "actor_loss", "wall_s")},
            "eval": [], "sessions": []}


def _rng_state(g: np.random.Generator) -> dict[str, Any]:
    return g.bit_generator.state


def _rng_from(state: dict[str, Any]) -> np.random.Generator:
    if state.get("bit_generator") != "PCG64":
        raise ValueError(f"bit generator {state.get('bit_generator')!r} is not PCG64")
    bg = np.random.PCG64()
    bg.state = state
    return np.random.Generator(bg)


def _save_state(out: Path, agent: DDPGAgent, buf: ReplayBuffer, env: AdaptationEnv,
                rng: np.random.Generator, noise: OUNoise, episode: int, log: dict[str, Any],
                settings: DDPGSettings, cfg: Config, elapsed: float) -> None:
    """Write ``train_state/`` atomically (a new directory swapped in)."""
    new, cur, old = out / f".{STATE_DIR}.new", out / STATE_DIR, out / f".{STATE_DIR}.old"
    shutil.rmtree(new, ignore_errors=True)
    new.mkdir(parents=True)
    t = agent.tensors()
    t["torch_rng"] = torch.get_rng_state()
    save_tensors(t, new / "networks.safetensors")
    np.savez(new / "replay.npz", **buf.arrays())
    write_json(new / "state.json", {
        "format": "hsc_verify.ddpg.train_state/1",
        "episode": episode,
        "settings": settings.to_dict(),
        "config": {k: _jsonable(v) for k, v in sorted(cfg.values.items())},
        "env_rng": _rng_state(env.np_random),
        "agent_rng": _rng_state(rng),
        "ou": {"x": noise.x},
        "opt_groups": agent.opt_groups(),
        "elapsed_s": elapsed,
        "networks_sha256": sha256_file(new / "networks.safetensors"),
        "replay_sha256": sha256_file(new / "replay.npz"),
        "log": log,
    })
    shutil.rmtree(old, ignore_errors=True)
    if cur.exists():
        cur.rename(old)
    new.rename(cur)
    shutil.rmtree(old, ignore_errors=True)


def _load_state(out: Path) -> tuple[dict[str, Any], dict[str, torch.Tensor], ReplayBuffer] | None:
    cur, old = out / STATE_DIR, out / f".{STATE_DIR}.old"
    d = cur if cur.is_dir() else (old if old.is_dir() else None)
    if d is None:
        return None
    st = read_json(d / "state.json")
    t = load_tensors(d / "networks.safetensors", sha256=st.get("networks_sha256"))
    rp = d / "replay.npz"
    if sha256_file(rp) != st.get("replay_sha256"):
        raise CheckpointError(rp, "SHA-256 does not match state.json (corrupted)")
    try:
        with np.load(rp, allow_pickle=False) as z:
            buf = ReplayBuffer.from_arrays({k: z[k] for k in z.files})
    except Exception as exc:
        raise CheckpointError(rp, f"is not a valid replay file ({exc})") from None
    return st, t, buf


def train(cfg: Config, out: str | Path, episodes: int | None = None, seed: int | None = None,
          quiet: bool = False, stream: TextIO | None = None) -> TrainSummary:
    """Train (or resume training) the DDPG policy; write the checkpoint into ``out``.

    Parameters
    ----------
    cfg
        Configuration (``adapt.*`` keys give the settings).
    out
        Output directory; if it holds ``train_state/`` the training resumes
        (the learning settings and the configuration must be the same).
    episodes
        Total episodes (overrides ``adapt.episodes``).
    seed
        Seed (overrides ``adapt.seed``).
    quiet
        No progress bar.
    stream
        Where the progress bar goes (default stderr).

    Raises
    ------
    ConfigError
        When ``out`` holds a training with other settings, or a checkpoint is
        refused.
    KeyboardInterrupt
        After an interrupt, once the state is checkpointed.
    """
    from gymnasium.utils import seeding
    from tqdm import tqdm

    over: dict[str, Any] = {}
    if episodes is not None:
        over["adapt.episodes"] = episodes
    if seed is not None:
        over["adapt.seed"] = seed
    if over:
        cfg = cfg.with_values(over)
    s = DDPGSettings.from_config(cfg)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ConfigError("--out", str(out), "exists and is not a directory")
    out.mkdir(parents=True, exist_ok=True)
    env = AdaptationEnv(cfg)
    obs_dim = len(FEATURES)
    session_t0 = time.perf_counter()
    with _torch_determinism():
        agent = DDPGAgent(obs_dim, s)
        loaded = _load_state(out)
        if loaded is None:
            if (out / SIDECAR).exists():
                raise ConfigError("--out", str(out), "holds a policy checkpoint without "
                                  "train_state/: cannot resume (choose a new directory)")
            buf = ReplayBuffer(s.buffer, obs_dim)
            rng = np.random.default_rng([s.seed, 1])  # noise and minibatches
            env.np_random = seeding.np_random(s.seed)[0]  # the episode draws
            noise = OUNoise(s.ou_theta, s.ou_sigma)
            start, elapsed, log = 0, 0.0, _new_log()
            log["agree_reference"] = evaluate_greedy(env, None)
        else:
            st, tens, buf = loaded
            try:
                prev = DDPGSettings(**st["settings"])
            except TypeError as exc:
                raise CheckpointError(out / STATE_DIR / "state.json",
                                      f"malformed settings ({exc})") from None
            if prev.learning_keys() != s.learning_keys():
                diff = [k for k, v in s.learning_keys().items() if prev.learning_keys()[k] != v]
                k = diff[0]
                raise ConfigError(f"adapt.{k}", getattr(s, k),
                                  f"{out} holds a training with adapt.{k} = "
                                  f"{getattr(prev, k)}: resume with the same settings or "
                                  "choose a new --out")
            now = {k: _jsonable(v) for k, v in sorted(cfg.values.items())
                   if not k.startswith("adapt.")}
            then = {k: v for k, v in st["config"].items() if not k.startswith("adapt.")}
            if now != then:
                k = next(k for k in now if now[k] != then.get(k))
                raise ConfigError(k, now[k], f"{out} was trained with {k} = {then.get(k)}: "
                                  "resume with the same configuration or choose a new --out")
            torch.set_rng_state(tens.pop("torch_rng"))
            agent.load(tens, st["opt_groups"])
            rng = _rng_from(st["agent_rng"])
            env.np_random = _rng_from(st["env_rng"])
            noise = OUNoise(s.ou_theta, s.ou_sigma, x=float(st["ou"]["x"]))
            start, elapsed, log = int(st["episode"]), float(st["elapsed_s"]), st["log"]
        log["sessions"].append({"start_episode": start, "target_episodes": s.episodes,
                                "load_avg_start": _loadavg()})
        ep = start
        last_eval = log["eval"][-1] if log["eval"] else None
        bar = tqdm(total=s.episodes, initial=start, unit="ep", file=stream or sys.stderr,
                   disable=quiet, dynamic_ncols=True, leave=True)
        t_mark = time.perf_counter()
        with _StopFlag() as flag:
            while ep < s.episodes and not flag.stop:
                t_ep = time.perf_counter()
                obs, info = env.reset()
                case = info["case"]
                noise.reset()
                ret, done, lcs, las = 0.0, False, [], []
                while not done:
                    a = min(1.0, max(0.0, agent.act(obs) + noise.sample(rng)))
                    obs2, r, done, _, sinfo = env.step(np.array([a], np.float32))
                    a32 = float(np.float32(a))
                    buf.add(obs, a32, r, obs2, done)
                    if s.mirror:  # the exact mirror image is a transition of the same MDP
                        buf.add(mirror_observation(obs), 1.0 - a32, r, mirror_observation(obs2),
                                done)
                    if len(buf) >= s.learning_starts:
                        for _ in range(s.updates_per_step):
                            lc, la = agent.update(buf.sample(rng, s.batch))
                            lcs.append(lc)
                            las.append(la)
                    ret += r
                    obs = obs2
                ep += 1
                m = sinfo["metrics"]
                e = log["episode"]
                e["return"].append(ret)
                e["mode"].append(case["mode"])
                e["w_hr"].append(case["w_hr"])
                e["w_ar0"].append(case["w_ar0"])
                e["collision"].append(bool(m["collision"]))
                e["final_w_AR"].append(float(m["final_w_AR"]))
                e["critic_loss"].append(float(np.mean(lcs)) if lcs else None)
                e["actor_loss"].append(float(np.mean(las)) if las else None)
                e["wall_s"].append(time.perf_counter() - t_ep)
                if ep % s.eval_every == 0 or ep == s.episodes:
                    last_eval = {"episode": ep, **evaluate_greedy(env, agent)}
                    log["eval"].append(last_eval)
                now_t = time.perf_counter()
                elapsed += now_t - t_mark
                t_mark = now_t
                if (ep % s.checkpoint_every == 0 or flag.stop) and ep < s.episodes:
                    _save_state(out, agent, buf, env, rng, noise, ep, log, s, cfg, elapsed)
                bar.update(1)
                n = min(50, len(e["return"]))
                post = {"ret50": f"{np.mean(e['return'][-n:]):.3f}"}
                if last_eval:
                    post["val"] = f"{last_eval['mean_return']:.3f}"
                    post["val_coll"] = last_eval["collisions"]
                bar.set_postfix(post, refresh=False)
            stopped = flag.stop and ep < s.episodes
        bar.close()
        log["sessions"][-1].update({"end_episode": ep, "session_s": time.perf_counter()
                                    - session_t0, "load_avg_end": _loadavg()})
        save_policy(out, agent.actor, env.scaling, s, env.distribution, ep, cfg,
                    extra={"final_validation": last_eval, "training_s": elapsed})
        _save_state(out, agent, buf, env, rng, noise, ep, log, s, cfg, elapsed)
        write_json(out / "training.json", _compact_log(log, s, elapsed))
        plot_learning_curve(log, out / "learning_curve.png", s)
    if stopped:
        raise KeyboardInterrupt
    return TrainSummary(out, ep, start, elapsed, time.perf_counter() - session_t0, last_eval, log)


def _loadavg() -> list[float] | None:
    try:
        import os

        return [round(v, 2) for v in os.getloadavg()]
    except (OSError, AttributeError):
        return None


def _compact_log(log: dict[str, Any], s: DDPGSettings, elapsed: float,
                 block: int = 50) -> dict[str, Any]:
    """training.json: the log in blocks of ``block`` episodes, floats rounded.

    The per-episode log is in ``train_state/state.json`` (and drawn in the
    learning curve); this summary stays small enough to commit.
    """

    def rnd(v: Any) -> Any:
        if isinstance(v, float):
            return float(f"{v:.6g}") if math.isfinite(v) else None
        if isinstance(v, list):
            return [rnd(x) for x in v]
        if isinstance(v, dict):
            return {k: rnd(x) for k, x in v.items()}
        return v

    e = log["episode"]
    n = len(e["return"])
    blocks = []
    for a in range(0, n, block):
        b = min(n, a + block)
        R = np.asarray(e["return"][a:b], dtype=float)
        lc = [v for v in e["critic_loss"][a:b] if v is not None]
        la = [v for v in e["actor_loss"][a:b] if v is not None]
        blocks.append({"episodes": [a + 1, b], "mean_return": float(R.mean()),
                       "min_return": float(R.min()), "max_return": float(R.max()),
                       "collisions": int(sum(e["collision"][a:b])),
                       "mean_critic_loss": float(np.mean(lc)) if lc else None,
                       "mean_actor_loss": float(np.mean(la)) if la else None,
                       "wall_s": float(np.sum(e["wall_s"][a:b]))})
    return rnd({"settings": s.to_dict(), "training_s": elapsed, "episodes_done": n,
                "validation_cases": [list(c) for c in VALIDATION_CASES],
                "agree_reference": log.get("agree_reference"), "eval": log["eval"],
                "blocks": blocks, "sessions": log["sessions"]})


def plot_learning_curve(log: dict[str, Any], path: str | Path, s: DDPGSettings) -> Path:
    """Training returns (raw and 50-episode mean) and the greedy validation returns."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    e = log["episode"]
    R = np.asarray(e["return"], dtype=float)
    fig, axs = plt.subplots(2, 1, figsize=(8, 6.5), constrained_layout=True, sharex=True)
    ep = np.arange(1, R.size + 1)
    axs[0].plot(ep, R, color="0.75", lw=0.5, label="training episode return (with noise)")
    if R.size:
        k = min(50, R.size)
        ma = np.convolve(R, np.ones(k) / k, mode="valid")
        axs[0].plot(ep[k - 1:], ma, color="tab:blue", lw=1.5, label=f"{k}-episode mean")
    if log["eval"]:
        ev = log["eval"]
        axs[0].plot([v["episode"] for v in ev], [v["mean_return"] for v in ev], "o-",
                    color="tab:red", ms=3, label=f"greedy, {len(VALIDATION_CASES)} "
                    "validation cases (mean)")
        axs[1].plot([v["episode"] for v in ev], [v["mean_abs_w_err"] for v in ev], "o-",
                    ms=3, color="tab:green",
                    label="validation: mean |w_AR - w_HR| of the decisions before the obstacle")
        ax2 = axs[1].twinx()
        ax2.step([v["episode"] for v in ev], [v["collisions"] for v in ev], where="post",
                 color="tab:red", label="validation collisions")
        ax2.set_ylabel(f"validation collisions (of {len(VALIDATION_CASES)})", color="tab:red")
        ax2.set_ylim(-0.2, len(VALIDATION_CASES) + 0.2)
    ref = log.get("agree_reference")
    if ref:
        axs[0].axhline(ref["mean_return"], color="k", ls=":", lw=1,
                       label="validation cases, agree bound (w_AR = w_HR from k = 200)")
    if R.size > 20:  # the first, untrained episodes would squash the axis
        lo = min([float(np.percentile(R, 1))] + [v["mean_return"] for v in log["eval"]])
        hi = float(R.max())
        axs[0].set_ylim(lo - 0.1 * (hi - lo), hi + 0.1 * (hi - lo))
    axs[0].set_ylabel(f"return (reward_scale {s.reward_scale:g})")
    wall = sum(e["wall_s"])
    axs[0].set_title(f"DDPG learning curve (seed {s.seed}, {R.size} episodes, "
                     f"{s.updates_per_step} update(s) per decision, {wall:.0f} s of episodes)")
    axs[1].set_ylabel("|w_AR - w_HR|")
    axs[1].set_xlabel("episode")
    for ax in axs:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="lower right")
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
