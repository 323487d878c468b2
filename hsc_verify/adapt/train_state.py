"""A training's resumable state ``train_state/``: written atomically, loaded once checked.

Three files: ``networks.safetensors`` (the networks, the optimizers' moments
and torch's generator), ``replay.npz`` (the replay buffer) and ``state.json``
(episode, settings, configuration, the numpy generators, the exploration
noise, the log, the two files' SHA-256). :func:`save_state` writes them into
a temporary directory beside ``train_state/`` and renames it into place; an
error or signal at any point removes the temporary directory and the
previous state stays. :func:`load_state` refuses, in one line naming the
file, a state of another training or one whose parts are malformed
(:mod:`hsc_verify.adapt.resume`), before anything is restored.
"""

from __future__ import annotations

import os
import secrets
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..config import Config, ConfigError
from ..util.jsonable import jsonable
from .checkpoint import (
    CheckpointError,
    check_specs,
    load_tensors,
    read_header,
    read_json,
    save_tensors,
    sha256_file,
    write_json,
)
from .ddpg import DDPGAgent, DDPGSettings, OUNoise, ReplayBuffer
from .env import AdaptationEnv
from .resume import (
    check_episode,
    check_log,
    check_number,
    check_opt_groups,
    check_replay,
    check_replay_specs,
    check_rng_state,
    npz_specs,
)

__all__ = ["STATE_DIR", "STATE_FORMAT", "Loaded", "load_state", "save_state"]

#: The resumable state's directory inside ``--out`` and its format tag.
STATE_DIR = "train_state"
STATE_FORMAT = "hsc_verify.ddpg.train_state/2"


def _rng_state(g: np.random.Generator) -> dict[str, Any]:
    return g.bit_generator.state


def _write_state(d: Path, agent: DDPGAgent, buf: ReplayBuffer, env: AdaptationEnv,
                 rng: np.random.Generator, noise: OUNoise, episode: int, log: dict[str, Any],
                 settings: DDPGSettings, cfg: Config, elapsed: float) -> None:
    """Write the three files of the resumable state into the directory ``d``."""
    t = agent.tensors()
    t["torch_rng"] = torch.get_rng_state()
    save_tensors(t, d / "networks.safetensors")
    np.savez(d / "replay.npz", **buf.arrays())
    write_json(d / "state.json", {
        "format": STATE_FORMAT,
        "episode": episode,
        "settings": settings.to_dict(),
        "config": {k: jsonable(v) for k, v in sorted(cfg.values.items())},
        "env_rng": _rng_state(env.np_random),
        "agent_rng": _rng_state(rng),
        "ou": {"x": noise.x},
        "opt_groups": agent.opt_groups(),
        "elapsed_s": elapsed,
        "networks_sha256": sha256_file(d / "networks.safetensors"),
        "replay_sha256": sha256_file(d / "replay.npz"),
        "log": log,
    })


def _swap_in(new: Path, cur: Path, old: Path) -> None:
    """Make ``new`` the state directory ``cur``; the previous one goes via ``old``.

    Interrupted between the two renames, the previous state is renamed back
    (and :func:`load_state` reads ``old`` if it is all there is).
    """
    shutil.rmtree(old, ignore_errors=True)
    if cur.exists():
        cur.rename(old)
    try:
        new.rename(cur)
    except BaseException:
        if old.is_dir() and not cur.exists():
            old.rename(cur)
        raise
    shutil.rmtree(old, ignore_errors=True)


def _remove_stale(out: Path) -> None:
    """Remove temporary state directories a killed process (SIGKILL) left in ``out``."""
    for d in (*out.glob(f".{STATE_DIR}.*.tmp"), out / f".{STATE_DIR}.new"):
        shutil.rmtree(d, ignore_errors=True)


def save_state(out: Path, agent: DDPGAgent, buf: ReplayBuffer, env: AdaptationEnv,
                rng: np.random.Generator, noise: OUNoise, episode: int, log: dict[str, Any],
                settings: DDPGSettings, cfg: Config, elapsed: float) -> None:
    """Write ``train_state/`` atomically: into a temporary directory, then renamed.

    On any error or signal (BaseException) the temporary directory is removed
    and the previous state stays.
    """
    cur, old = out / STATE_DIR, out / f".{STATE_DIR}.old"
    _remove_stale(out)
    new = out / f".{STATE_DIR}.{os.getpid()}.{secrets.token_hex(4)}.tmp"
    new.mkdir()  # the umask's permissions (mkdtemp's would be 0o700)
    try:
        _write_state(new, agent, buf, env, rng, noise, episode, log, settings, cfg, elapsed)
        _swap_in(new, cur, old)
    except OSError as exc:
        shutil.rmtree(new, ignore_errors=True)
        if exc.filename is None:  # e.g. a full disk while writing: name what was meant
            raise type(exc)(exc.errno, exc.strerror or str(exc), str(cur)) from exc
        raise
    except BaseException:
        shutil.rmtree(new, ignore_errors=True)
        raise


#: What :func:`load_state` returns: (state.json, tensors, replay buffer).
Loaded = tuple[dict[str, Any], dict[str, torch.Tensor], ReplayBuffer]


def _state_dir(out: Path) -> Path | None:
    """The state directory to resume from: ``train_state/``, else the ``.old`` one, else None."""
    cur, old = out / STATE_DIR, out / f".{STATE_DIR}.old"
    return cur if cur.is_dir() else (old if old.is_dir() else None)


def _same_training(out: Path, path: Path, st: dict[str, Any], s: DDPGSettings,
                   cfg: Config) -> None:
    """Refuse to resume a training with other learning settings or another configuration."""
    try:
        prev = DDPGSettings(**st["settings"])
        then = {k: v for k, v in st["config"].items() if not k.startswith("adapt.")}
    except (KeyError, TypeError, AttributeError) as exc:
        raise CheckpointError(path, f"malformed settings or config ({exc})") from None
    if prev.learning_keys() != s.learning_keys():
        diff = [k for k, v in s.learning_keys().items() if prev.learning_keys()[k] != v]
        k = diff[0]
        raise ConfigError(f"adapt.{k}", getattr(s, k),
                          f"{out} holds a training with adapt.{k} = "
                          f"{getattr(prev, k)}: resume with the same settings or "
                          "choose a new --out")
    now = {k: jsonable(v) for k, v in sorted(cfg.values.items())
           if not k.startswith("adapt.")}
    if now != then:
        k = next((k for k in now if now[k] != then.get(k)), None)
        if k is None:
            raise CheckpointError(path, "config holds keys this configuration does not have")
        raise ConfigError(k, now[k], f"{out} was trained with {k} = {then.get(k)}: "
                          "resume with the same configuration or choose a new --out")


def _check_state(path: Path, st: dict[str, Any], s: DDPGSettings, agent: DDPGAgent) -> None:
    """Refuse a ``state.json`` that does not describe a state of this training."""
    episode = check_episode(path, st.get("episode"), s.episodes)
    check_rng_state(path, "env_rng", st.get("env_rng"))
    check_rng_state(path, "agent_rng", st.get("agent_rng"))
    ou = st.get("ou")
    check_number(path, "ou.x", ou.get("x") if isinstance(ou, dict) else None)
    check_number(path, "elapsed_s", st.get("elapsed_s"), lo=0.0)
    check_opt_groups(path, st.get("opt_groups"), agent.opt_groups())
    check_log(path, st.get("log"), episode)


def _load_networks(path: Path, sha256: Any, agent: DDPGAgent) -> dict[str, torch.Tensor]:
    """The saved tensors, once the header's shapes are the agent's and the hash matches."""
    nets, moments = agent.tensor_specs()
    nets["torch_rng"] = ("U8", tuple(torch.get_rng_state().shape))
    check_specs(path, read_header(path), nets, "the configured networks", optional=moments)
    return load_tensors(path, sha256=str(sha256))


def _load_replay(path: Path, sha256: Any, obs_dim: int, capacity: int) -> ReplayBuffer:
    """The saved replay buffer, once its hash matches and its shapes fit the networks."""
    if sha256_file(path) != sha256:
        raise CheckpointError(path, "SHA-256 does not match state.json (corrupted)")
    check_replay_specs(path, npz_specs(path), obs_dim, capacity)
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except Exception as exc:  # a damaged member: any failure is a refusal
        msg = " ".join(str(exc).split())
        raise CheckpointError(path, f"is not a valid replay file ({msg})") from None
    check_replay(path, arrays, capacity)
    return ReplayBuffer.from_arrays(arrays)


def load_state(out: Path, agent: DDPGAgent, s: DDPGSettings, cfg: Config) -> Loaded | None:
    """The resumable state in ``out`` (None if there is none), every part checked first.

    Raises
    ------
    ConfigError
        When the state is of a training with other settings or configuration.
    CheckpointError
        When a part of the state is malformed or does not fit the configured
        networks (:mod:`hsc_verify.adapt.resume`).
    """
    d = _state_dir(out)
    if d is None:
        return None
    path = d / "state.json"
    st = read_json(path)
    if st.get("format") != STATE_FORMAT:
        raise CheckpointError(path, f"format {st.get('format')!r} is not "
                              f"{STATE_FORMAT!r}: this training cannot be resumed "
                              "(choose a new --out)")
    _same_training(out, path, st, s, cfg)
    _check_state(path, st, s, agent)
    t = _load_networks(d / "networks.safetensors", st.get("networks_sha256"), agent)
    buf = _load_replay(d / "replay.npz", st.get("replay_sha256"), agent.actor.obs_dim,
                       s.buffer)
    return st, t, buf
