"""Checks of a training's resumable state (``train_state/``) before anything is restored.

:func:`hsc_verify.adapt.train.train` resumes from ``state.json``, the networks'
``networks.safetensors`` and the replay buffer's ``replay.npz``. Each is
checked against the training that is being continued, before a tensor is
loaded or an array allocated:

- ``state.json``: the episode is an integer within [0, ``adapt.episodes``]
  (:func:`check_episode`); both generators' states are numpy
  :data:`BIT_GENERATOR` states (:func:`check_rng_state`); the log holds one
  entry per episode done (:func:`check_log`); the exploration noise and the
  training time are finite numbers (:func:`check_number`); the optimizers'
  settings are the agent's own (:func:`check_opt_groups`);
- ``networks.safetensors``: the shapes of its header are those of the
  configured networks (:meth:`~hsc_verify.adapt.ddpg.DDPGAgent.tensor_specs`,
  checked with :func:`~hsc_verify.adapt.checkpoint.check_specs`);
- ``replay.npz``: the shapes read from each array's ``.npy`` header
  (:func:`npz_specs`) fit the observation length and the configured
  capacity (:func:`check_replay_specs`); once loaded, its counters and
  values are consistent (:func:`check_replay`).

Every refusal is one :class:`~hsc_verify.adapt.checkpoint.CheckpointError`
line naming the file (the command line: exit status 2).
"""

from __future__ import annotations

import math
import os
import zipfile
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from .checkpoint import CheckpointError

__all__ = [
    "BIT_GENERATOR",
    "LOG_VALUES",
    "OPT_KEYS",
    "REPLAY_ARRAYS",
    "REPLAY_COUNTERS",
    "check_episode",
    "check_log",
    "check_number",
    "check_opt_groups",
    "check_replay",
    "check_replay_specs",
    "check_rng_state",
    "generator_from",
    "npz_specs",
]

#: The numpy bit generator of both training generators (episode draws; noise
#: and minibatches).
BIT_GENERATOR = "PCG64"
#: The optimizer settings a saved state must share with the agent it resumes.
OPT_KEYS: tuple[str, ...] = ("lr", "betas", "eps", "weight_decay", "amsgrad", "maximize")
#: The replay buffer's arrays: name -> columns (None: the observation length).
REPLAY_ARRAYS: dict[str, int | None] = {"obs": None, "act": 1, "rew": 1, "next_obs": None,
                                        "done": 1}
#: The replay buffer's integer counters (0-d arrays).
REPLAY_COUNTERS: tuple[str, ...] = ("ptr", "size", "capacity")



def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _is_loss(v: Any) -> bool:
    return v is None or _is_number(v)


def _is_str(v: Any) -> bool:
    return isinstance(v, str)


def _is_bool(v: Any) -> bool:
    return isinstance(v, bool)


#: What each per-episode log entry must be: name -> (test, description).
LOG_VALUES: dict[str, tuple[Callable[[Any], bool], str]] = {
    "return": (_is_number, "a number"), "w_hr": (_is_number, "a number"),
    "w_ar0": (_is_number, "a number"), "final_w_AR": (_is_number, "a number"),
    "wall_s": (_is_number, "a number"), "mode": (_is_str, "a string"),
    "collision": (_is_bool, "true or false"),
    "critic_loss": (_is_loss, "a number or null"), "actor_loss": (_is_loss, "a number or null"),
}


def check_episode(path: str | os.PathLike[str], episode: Any, episodes: int) -> int:
    """The episodes done of a saved state: an integer within [0, ``episodes``].

    Parameters
    ----------
    path
        ``state.json`` (named in the refusal).
    episode
        Its ``"episode"`` value.
    episodes
        The configured total (``adapt.episodes``, or ``--episodes``).

    Raises
    ------
    CheckpointError
        For anything else (a negative episode, a float, more than configured).
    """
    if not _is_int(episode) or not 0 <= episode <= episodes:
        hint = (f"; give --episodes >= {episode} to continue it"
                if _is_int(episode) and episode > episodes else "")
        raise CheckpointError(path, f"episode = {episode!r} is not an integer within "
                                    f"[0, {episodes}] (the configured adapt.episodes){hint}")
    return episode


def _rng_problem(state: Any) -> str | None:
    """What is wrong with a numpy bit-generator state, or None."""
    if not isinstance(state, dict):
        return "not an object"
    if state.get("bit_generator") != BIT_GENERATOR:
        return f"bit_generator {state.get('bit_generator')!r} is not {BIT_GENERATOR!r}"
    if set(state) != {"bit_generator", "state", "has_uint32", "uinteger"}:
        return f"keys {sorted(state)}"
    inner = state["state"]
    if not (isinstance(inner, dict) and set(inner) == {"state", "inc"}):
        return "its state is not {state, inc}"
    if not all(_is_int(inner[k]) and 0 <= inner[k] < 2**128 for k in ("state", "inc")):
        return "state and inc must be integers in [0, 2^128)"
    if inner["inc"] % 2 != 1:
        return "inc must be odd"
    if state["has_uint32"] not in (0, 1) or isinstance(state["has_uint32"], bool):
        return "has_uint32 must be 0 or 1"
    if not (_is_int(state["uinteger"]) and 0 <= state["uinteger"] < 2**32):
        return "uinteger must be an integer in [0, 2^32)"
    return None


def check_rng_state(path: str | os.PathLike[str], key: str, state: Any) -> None:
    """Refuse anything but a well-formed numpy :data:`BIT_GENERATOR` state dict.

    Raises
    ------
    CheckpointError
        Naming ``key`` and the first problem.
    """
    problem = _rng_problem(state)
    if problem is not None:
        raise CheckpointError(path, f"{key} is not a numpy {BIT_GENERATOR} bit-generator "
                                    f"state ({problem})")


def generator_from(state: dict[str, Any]) -> np.random.Generator:
    """A numpy Generator in a state checked by :func:`check_rng_state`."""
    bg = np.random.PCG64()
    bg.state = state
    return np.random.Generator(bg)


def check_number(path: str | os.PathLike[str], key: str, value: Any,
                 lo: float = -math.inf) -> float:
    """``value`` as a float when it is a finite number >= ``lo``, else a refusal."""
    if not (_is_number(value) and math.isfinite(value) and value >= lo):
        bound = f" >= {lo:g}" if lo > -math.inf else ""
        raise CheckpointError(path, f"{key} = {value!r}: must be a finite number{bound}")
    return float(value)


def check_log(path: str | os.PathLike[str], log: Any, episode: int) -> None:
    """Refuse a training log that does not hold one entry per episode done.

    The log (``state.json``'s ``"log"``) has ``"episode"``: one list per
    :data:`LOG_VALUES` name, each of ``episode`` entries of its kind;
    ``"eval"``: the greedy validations (objects with a numeric
    ``"mean_return"`` and integer ``"collisions"``); ``"sessions"``: a list.

    Raises
    ------
    CheckpointError
        For the first entry that is missing or malformed.
    """
    if not (isinstance(log, dict) and isinstance(log.get("episode"), dict)):
        raise CheckpointError(path, "log is not an object with a per-episode log")
    for name, (ok, kind) in LOG_VALUES.items():
        values = log["episode"].get(name)
        if not isinstance(values, list) or len(values) != episode:
            n = len(values) if isinstance(values, list) else "no"
            raise CheckpointError(path, f"log.episode.{name} has {n} entries for "
                                        f"{episode} episodes done")
        if not all(ok(v) for v in values):
            raise CheckpointError(path, f"log.episode.{name} holds a value that is not {kind}")
    evals = log.get("eval")
    if not (isinstance(evals, list) and all(
            isinstance(e, dict) and _is_number(e.get("mean_return"))
            and _is_int(e.get("collisions")) for e in evals)):
        raise CheckpointError(path, "log.eval is not a list of validations")
    if not isinstance(log.get("sessions"), list):
        raise CheckpointError(path, "log.sessions is not a list")
    if not isinstance(log.get("agree_reference", {}), dict):
        raise CheckpointError(path, "log.agree_reference is not an object")


def check_opt_groups(path: str | os.PathLike[str], saved: Any,
                     fresh: Mapping[str, list[dict[str, Any]]]) -> None:
    """Refuse optimizer groups that are not the agent's: same parameters and :data:`OPT_KEYS`.

    Parameters
    ----------
    path
        ``state.json``.
    saved
        Its ``"opt_groups"``.
    fresh
        :meth:`~hsc_verify.adapt.ddpg.DDPGAgent.opt_groups` of the agent built
        from the configured settings.
    """
    if not (isinstance(saved, dict) and set(saved) == set(fresh)):
        raise CheckpointError(path, f"opt_groups must hold exactly {sorted(fresh)}")
    for name, groups in fresh.items():
        got = saved[name]
        if not (isinstance(got, list) and len(got) == len(groups)
                and all(isinstance(g, dict) for g in got)):
            raise CheckpointError(path, f"opt_groups.{name} must be {len(groups)} group(s)")
        for g, want in zip(got, groups, strict=True):
            for key in ("params", *OPT_KEYS):
                if g.get(key) != want[key]:
                    raise CheckpointError(path, f"opt_groups.{name}: {key} = {g.get(key)!r} "
                                                f"where the configured agent has {want[key]!r}")


def npz_specs(path: str | os.PathLike[str]) -> dict[str, tuple[str, tuple[int, ...]]]:
    """The dtype name and shape of every array of an ``.npz`` file, from the headers alone.

    Raises
    ------
    CheckpointError
        When the file is not a zip of ``.npy`` arrays with readable headers.
    """
    from numpy.lib import format as npy

    readers = {(1, 0): npy.read_array_header_1_0, (2, 0): npy.read_array_header_2_0}
    out: dict[str, tuple[str, tuple[int, ...]]] = {}
    try:
        with zipfile.ZipFile(path) as zf:
            for info in zf.infolist():
                if not info.filename.endswith(".npy"):
                    raise ValueError(f"member {info.filename!r} is not a .npy array")
                with zf.open(info) as fh:
                    version = npy.read_magic(fh)
                    if version not in readers:
                        raise ValueError(f"unknown .npy version {version}")
                    shape, _, dtype = readers[version](fh)
                out[info.filename.removesuffix(".npy")] = (dtype.name, tuple(shape))
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as exc:
        msg = " ".join(str(exc).split())
        raise CheckpointError(path, f"is not a valid replay file ({msg})") from None
    return out


def check_replay_specs(path: str | os.PathLike[str],
                       got: Mapping[str, tuple[str, tuple[int, ...]]], obs_dim: int,
                       capacity: int) -> int:
    """Refuse replay arrays whose declared shapes do not fit the networks and capacity.

    Parameters
    ----------
    path
        ``replay.npz``.
    got
        Its arrays' (dtype name, shape), from :func:`npz_specs`.
    obs_dim
        The networks' observation length.
    capacity
        The configured capacity (``adapt.buffer``).

    Returns
    -------
    int
        The number of transitions stored.

    Raises
    ------
    CheckpointError
        For a missing or unexpected array, a dtype other than float32 (the
        transitions) or integer (the counters), or a shape that does not fit.
    """
    names = {*REPLAY_ARRAYS, *REPLAY_COUNTERS}
    if set(got) != names:
        raise CheckpointError(path, f"holds the arrays {sorted(got)}, not {sorted(names)}")
    n = got["obs"][1][0] if len(got["obs"][1]) == 2 else -1
    if not 0 <= n <= capacity:
        raise CheckpointError(path, f"obs has the shape {list(got['obs'][1])}: not (n, "
                                    f"{obs_dim}) with n <= {capacity} (adapt.buffer)")
    for name, cols in REPLAY_ARRAYS.items():
        want = ("float32", (n, obs_dim if cols is None else cols))
        if tuple(got[name]) != want:
            raise CheckpointError(path, f"{name} is {got[name][0]} {list(got[name][1])} where "
                                        f"the networks need float32 {list(want[1])}")
    for name in REPLAY_COUNTERS:
        dtype, shape = got[name]
        if shape != () or not np.issubdtype(np.dtype(dtype), np.integer):
            raise CheckpointError(path, f"{name} is {dtype} {list(shape)}, not an integer")
    return n


def check_replay(path: str | os.PathLike[str], arrays: Mapping[str, np.ndarray],
                 capacity: int) -> None:
    """Refuse loaded replay arrays whose counters or values are inconsistent.

    ``size`` is the number of transitions stored, ``capacity`` the configured
    one, ``ptr`` the next slot (``size`` until the buffer is full); every
    value is finite and ``done`` is 0 or 1.

    Raises
    ------
    CheckpointError
        For the first inconsistency.
    """
    n = len(arrays["obs"])
    size, cap, ptr = (int(arrays[k]) for k in ("size", "capacity", "ptr"))
    if cap != capacity:
        raise CheckpointError(path, f"capacity = {cap} where adapt.buffer = {capacity}")
    if size != n:
        raise CheckpointError(path, f"size = {size} for {n} stored transitions")
    if not (0 <= ptr < cap and (n == cap or ptr == n)):
        raise CheckpointError(path, f"ptr = {ptr} does not fit {n} transitions in {cap}")
    for name in REPLAY_ARRAYS:
        if not np.isfinite(arrays[name]).all():
            raise CheckpointError(path, f"{name} holds NaN or infinity")
    if not np.isin(arrays["done"], (0.0, 1.0)).all():
        raise CheckpointError(path, "done holds values other than 0 and 1")
