"""DDPG for the automation's intent adaptation (adaptation.md; the paper's §3.2, Table 1).

Written for this toolkit in torch. Four networks: actor pi(S; rho), critic
Q(S, A; varrho) and their targets, each a multilayer perceptron with
``adapt.layers`` = 3 hidden layers of ``adapt.hidden`` = 100 ReLU units (the
actor ends in a tanh, a = pi(S) in [-1, 1], mapped to w_AR by the
``belief_residual`` parameterisation of :mod:`hsc_verify.adapt.action`; with
``adapt.action = "absolute"``, and in format-1 checkpoints, it ends in a
sigmoid and w_AR = pi(S); the critic takes [S, A] and ends linearly). The
output layers start uniform in +-3e-3 (Lillicrap et al. 2016), so the untrained
residual actor is the belief's mean; the others use torch's default
initialisation.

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
   (the paper's eq. 7 prints a sum where the chain rule has a product); with
   ``adapt.action_l2`` = lambda > 0 (residual actions only) plus lambda mean
   pi(S)^2, which keeps the residual near 0, the policy it is a residual on,
   where the critic sees no clear gain (the behaviour-cloning term of
   Fujimoto & Gu's TD3+BC, 2021; a departure from the paper, 0 by default);
5. soft target updates theta' <- tau theta + (1 - tau) theta', tau = 0.01.

Exploration: an Ornstein-Uhlenbeck process per episode (started at 0),
n_{k+1} = n_k - theta n_k + sigma N(0, 1) per decision (``adapt.ou_theta``,
``adapt.ou_sigma``), added to pi(S) and clipped to the actor's range ([-1, 1]
or [0, 1]); the replay buffer stores that action a, not w_AR.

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
from ..settings import Settings
from ..util.jsonable import jsonable
from .action import ActionMap, action_map
from .checkpoint import (
    FORMAT,
    FORMAT_V1,
    FORMAT_V3,
    MAX_HIDDEN,
    MAX_LAYERS,
    MAX_OBS_DIM,
    SIDECAR,
    WEIGHTS,
    CheckpointError,
    TensorSpec,
    bounded_int,
    check_specs,
    dtype_name,
    load_tensors,
    read_header,
    read_json,
    save_tensors,
    sha256_file,
    versions,
    write_json,
)
from .env import (
    FEATURES,
    FEATURES_V1,
    FEATURES_V3,
    EpisodeDistribution,
    ObservationScaling,
    mirror_affine,
)
from .population_episodes import PopulationEpisodes
from .robust import ROBUST_FIELDS

__all__ = [
    "Actor",
    "Critic",
    "DDPGAgent",
    "DDPGSettings",
    "OUNoise",
    "ReplayBuffer",
    "action_map",
    "actor_specs",
    "load_actor",
    "mlp",
    "module_specs",
    "save_policy",
    "soft_update",
]


# ------------------------------------------------------------------ settings
@dataclass(frozen=True)
class DDPGSettings(Settings, prefix="adapt."):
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
    action: str = "belief_residual"
    action_kappa: float = 2.0
    action_floor: float = 0.0
    equivariant: bool = True
    observation: str = "belief"
    collision_penalty: float = 0.0
    action_l2: float = 0.0
    population_validation: int = 20

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def learning_keys(self) -> dict[str, Any]:
        """The settings that change what is learned (not the schedule of logs)."""
        d = self.to_dict()
        for k in ("episodes", "eval_every", "checkpoint_every"):
            d.pop(k)
        return d

    @property
    def action_map(self) -> ActionMap:
        """The actor's output -> w_AR map of these settings."""
        if self.action == "absolute":
            return ActionMap("absolute", 0.0, 0.0)
        return ActionMap(self.action, self.action_kappa, self.action_floor)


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
    """pi(S): observation -> a, in [0, 1] (``output="sigmoid"``) or [-1, 1] (``"tanh"``).

    With ``equivariant`` the actor is mirror-equivariant by construction: with
    f the network and M the observation's mirror (y -> -y,
    :func:`~hsc_verify.adapt.env.mirror_affine`), the output activation acts
    on the antisymmetric part of f, pi(S) = g((f(S) - f(M S)) / 2) with g =
    tanh or sigmoid. Since g(-x) = -g(x) (tanh: the mirrored belief residual
    is -a) and g(-x) = 1 - g(x) (sigmoid: w -> 1 - w), pi(M S) is exactly the
    mirror of pi(S): the MDP is symmetric under y -> -y (conventions.md,
    property 2) and the policy cannot treat a human and their mirror image
    differently. (Symmetrising after the activation instead, (g(f(S)) -
    g(f(M S))) / 2, was measured to fail: f drifted to +45 on both sides,
    saturating g, so the action stayed 0 with no gradient.) The mirror is a
    fixed buffer, not a parameter.
    """

    def __init__(self, obs_dim: int, hidden: int = 100, layers: int = 3,
                 output: str = "sigmoid", equivariant: bool = False) -> None:
        super().__init__()
        if output not in ("sigmoid", "tanh"):
            raise ValueError(f"output = {output!r}: must be 'sigmoid' or 'tanh'")
        self.obs_dim, self.hidden, self.layers, self.output = obs_dim, hidden, layers, output
        self.equivariant = bool(equivariant)
        self.net = mlp(obs_dim, hidden, layers, 1)
        if self.equivariant:
            P, c = mirror_affine(obs_dim)
            self.register_buffer("mirror_P", torch.from_numpy(P), persistent=False)
            self.register_buffer("mirror_c", torch.from_numpy(c), persistent=False)

    def forward(self, s: torch.Tensor) -> torch.Tensor:
        z = self.net(s)
        if self.equivariant:
            z = 0.5 * (z - self.net(s @ self.mirror_P.T + self.mirror_c))
        return torch.tanh(z) if self.output == "tanh" else torch.sigmoid(z)


class Critic(nn.Module):
    """Q(S, A): observation and action -> expected discounted return."""

    def __init__(self, obs_dim: int, hidden: int = 100, layers: int = 3) -> None:
        super().__init__()
        self.net = mlp(obs_dim + 1, hidden, layers, 1)

    def forward(self, s: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([s, a], dim=-1))


def module_specs(module: nn.Module, prefix: str = "") -> dict[str, TensorSpec]:
    """The (safetensors dtype, shape) of every tensor of a module's state dict."""
    return {f"{prefix}{k}": (dtype_name(v.dtype), tuple(v.shape))
            for k, v in module.state_dict().items()}


def actor_specs(obs_dim: int, hidden: int, layers: int, output: str = "sigmoid",
                equivariant: bool = False) -> dict[str, TensorSpec]:
    """The stored tensors of such an :class:`Actor`, computed without allocating any.

    The actor is built on torch's ``meta`` device (shapes only), so the
    shapes are exactly the module's; give sizes within the sidecar bounds
    (:data:`~hsc_verify.adapt.checkpoint.MAX_HIDDEN`...) all the same.
    """
    with torch.device("meta"):
        actor = Actor(obs_dim, hidden, layers, output, equivariant)
    return module_specs(actor)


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
        self.actor = Actor(obs_dim, s.hidden, s.layers, s.action_map.output, s.equivariant)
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
        pi = self.actor(s)
        la = -torch.mean(self.critic(s, pi))
        if self.s.action_l2:  # the residual kept near 0, the base policy (TD3+BC's idea)
            la = la + self.s.action_l2 * torch.mean(pi ** 2)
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
    def tensor_specs(self) -> tuple[dict[str, TensorSpec], dict[str, TensorSpec]]:
        """The (dtype, shape) of :meth:`tensors`: (always present, optimizer moments).

        The optimizers' moments and step counts exist only after the first
        update, so they are optional in a saved state; every name and shape
        is this agent's own.
        """
        nets: dict[str, TensorSpec] = {}
        for name in ("actor", "critic", "actor_target", "critic_target"):
            nets.update(module_specs(getattr(self, name), f"{name}."))
        moments: dict[str, TensorSpec] = {}
        for name in ("actor_opt", "critic_opt"):
            params = getattr(self, name).param_groups[0]["params"]
            for i, p in enumerate(params):
                moments[f"{name}.{i}.step"] = ("F32", ())
                for k in ("exp_avg", "exp_avg_sq"):
                    moments[f"{name}.{i}.{k}"] = (dtype_name(p.dtype), tuple(p.shape))
        return nets, moments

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
                settings: DDPGSettings, distribution: EpisodeDistribution | PopulationEpisodes,
                episodes_done: int, cfg: Config, extra: dict[str, Any] | None = None) -> Path:
    """Write ``actor.safetensors`` and its ``policy.json`` sidecar into ``out`` (format 3
    also records the robust policy's settings it runs beside the actor)."""
    out = Path(out)
    w = out / WEIGHTS
    fmt = FORMAT_V3 if scaling.with_robust else FORMAT
    save_tensors(actor.state_dict(), w, metadata={"format": fmt})
    side = {
        "format": fmt,
        "weights": WEIGHTS,
        "sha256": sha256_file(w),
        "architecture": {"obs_dim": actor.obs_dim, "hidden": actor.hidden,
                         "layers": actor.layers, "activation": "relu", "output": actor.output,
                         "equivariant": actor.equivariant, "dtype": "float32"},
        "observation": scaling.to_dict(),
        "action": settings.action_map.to_dict(),
        "settings": settings.to_dict(),
        "episode_distribution": distribution.to_dict(),
        "episodes_done": episodes_done,
        "config": {k: jsonable(v) for k, v in sorted(cfg.values.items())},
        "versions": versions(),
    }
    if scaling.with_robust:
        side["robust"] = {f: jsonable(cfg[f"adapt.robust_{f}"]) for f in ROBUST_FIELDS}
    if extra:
        side.update(extra)
    write_json(out / SIDECAR, side)
    return out


def load_actor(checkpoint: str | Path) -> tuple[Actor, ObservationScaling, dict[str, Any]]:
    """The actor, its observation scaling and its sidecar, from a checkpoint.

    Format 3 (:data:`~hsc_verify.adapt.checkpoint.FORMAT_V3`), format 2
    (:data:`~hsc_verify.adapt.checkpoint.FORMAT`) and format 1
    (:data:`~hsc_verify.adapt.checkpoint.FORMAT_V1`: 17 features, a sigmoid
    actor whose output is w_AR) both load; :func:`action_map` of the sidecar
    says how the actor's output becomes w_AR.

    Parameters
    ----------
    checkpoint
        The checkpoint directory (or its ``actor.safetensors`` / ``policy.json``).

    Raises
    ------
    CheckpointError
        For anything but an intact safetensors file with its sidecar; nothing
        is ever unpickled. The sidecar's sizes are bounded and the weights
        file's header must declare exactly the tensors of that architecture
        before any is loaded or the actor built; a tensor holding NaN or
        infinity is refused.
    """
    from .checkpoint import check_safetensors_file, policy_paths

    wpath, spath = policy_paths(checkpoint)
    check_safetensors_file(wpath)  # a pickle given directly is refused before anything else
    side = read_json(spath)
    fmt = side.get("format")
    want = {FORMAT: FEATURES, FORMAT_V1: FEATURES_V1, FORMAT_V3: FEATURES_V3}.get(fmt)
    if want is None:
        raise CheckpointError(spath, f"format {fmt!r} is none of {FORMAT!r}, {FORMAT_V1!r} "
                                     f"and {FORMAT_V3!r}")
    if fmt == FORMAT_V3 and not (isinstance(side.get("robust"), dict)
                                 and set(side["robust"]) == set(ROBUST_FIELDS)):
        raise CheckpointError(spath, f"format 3 needs the robust policy's settings "
                                     f"{list(ROBUST_FIELDS)} under 'robust'")
    try:
        arch = side["architecture"]
        scaling = ObservationScaling.from_dict(side["observation"])
        amap = action_map(side)
        sizes = arch["obs_dim"], arch["hidden"], arch["layers"]
        output = str(arch.get("output", "sigmoid"))
        equivariant = bool(arch.get("equivariant", False))
        sha = str(side["sha256"])
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise CheckpointError(spath, f"malformed sidecar ({exc})") from None
    obs_dim, hidden, layers = (
        bounded_int(spath, f"architecture.{key}", v, 1, hi)
        for key, v, hi in zip(("obs_dim", "hidden", "layers"), sizes,
                              (MAX_OBS_DIM, MAX_HIDDEN, MAX_LAYERS), strict=True))
    if scaling.features != want or obs_dim != len(want):
        raise CheckpointError(spath, f"obs_dim = {obs_dim} with {len(scaling.features)} "
                                     f"features: format {fmt} observes {len(want)}")
    if output != amap.output:
        raise CheckpointError(spath, f"actor output {output!r} does not fit the action "
                                     f"{amap.kind!r}")
    # the header's shapes against the sidecar's, before anything is loaded or built
    check_specs(wpath, read_header(wpath),
                actor_specs(obs_dim, hidden, layers, output, equivariant),
                "the sidecar's architecture")
    tensors = load_tensors(wpath, sha256=sha)  # refuses NaN and infinity, naming the tensor
    actor = Actor(obs_dim, hidden, layers, output, equivariant)
    try:
        actor.load_state_dict(tensors, strict=True)
    except RuntimeError as exc:
        first = str(exc).strip().splitlines()[0]
        raise CheckpointError(wpath, f"tensors do not fit the sidecar's architecture ({first})"
                              ) from None
    actor.eval()
    return actor, scaling, side
