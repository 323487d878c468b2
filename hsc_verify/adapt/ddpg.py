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
``adapt.updates_per_step`` (default 1) gradient steps (:meth:`DDPGAgent.update`), each:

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

This module holds the settings, the networks, the noise, the replay buffer,
the agent and the policy files (:func:`save_policy`, :func:`load_actor`); the
training loop, its resumable state and the greedy validation are in
:mod:`hsc_verify.adapt.train`.
"""

from __future__ import annotations

import copy
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from ..config import Config
from ..util.jsonable import jsonable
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
from .env import FEATURES, EpisodeDistribution, ObservationScaling

__all__ = [
    "Actor",
    "Critic",
    "DDPGAgent",
    "DDPGSettings",
    "OUNoise",
    "ReplayBuffer",
    "load_actor",
    "mlp",
    "save_policy",
    "soft_update",
]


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
        "config": {k: jsonable(v) for k, v in sorted(cfg.values.items())},
        "versions": versions(),
    }
    if extra:
        side.update(extra)
    write_json(out / SIDECAR, side)
    return out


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
