"""DDPG training of the intent-adaptation policy: the loop, its resumable state, validation.

The agent and its parts are in :mod:`hsc_verify.adapt.ddpg`; this module runs
the paper's Algorithm 1 with them (:func:`train`), one environment decision
per time step.

Reproducibility: ``torch.manual_seed(seed)`` before the networks are built;
every later random draw (episode cases, noise, minibatches) comes from numpy
Generators seeded from the same seed; one thread, deterministic algorithms.
Training resumes exactly: a checkpoint holds the networks, the optimizers'
moments, the replay buffer, both generators' states and the log, so an
interrupted and resumed training equals an uninterrupted one bit for bit.

Directory written by :func:`train` (``--out DIR``):

- ``actor.safetensors`` + ``policy.json``: the policy checkpoint (see
  :mod:`hsc_verify.adapt.checkpoint`);
- ``training.json``: the log (per 50-episode block and per greedy validation:
  mean return, collisions, mean abs(w_AR - w_HR), and each validation case's
  ∫|τ_T| dt as a ratio to the clairvoyant reference, w_AR = w_HR from the first
  decision, run on the same cases at the start: ``agree_reference``, with the
  geometric mean and the maximum);
- ``learning_curve.png``, drawn by the ``plot`` callable given to
  :func:`train` (``hsc-verify train`` passes
  :func:`hsc_verify.reports.plots.plot_learning_curve`; figures are drawn in
  ``reports/``, never here);
- ``train_state/``: what resuming needs (``networks.safetensors``,
  ``replay.npz``, ``state.json``); ``train`` on a directory holding it resumes,
  once every part is checked against the configured training
  (:mod:`hsc_verify.adapt.resume`). It is written into a temporary
  directory beside it and renamed into place; an error or signal at any
  point removes the temporary directory.

Stopping: the first SIGINT, SIGTERM or SIGHUP (SIGHUP unless inherited as
ignored, ``nohup``) finishes the episode, saves the checkpoint and the
state, then raises :class:`KeyboardInterrupt` (SIGINT) or
:class:`~hsc_verify.util.signals.Terminated` (the others; the command line
exits 130, 143 or 129); a second signal interrupts at once. SIGINT is
handled even when the process inherited it as ignored.
"""

from __future__ import annotations

import math
import os
import secrets
import shutil
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np
import torch

from ..config import Config, ConfigError
from ..params import MODES
from ..util.jsonable import jsonable
from ..util.signals import Terminated
from .checkpoint import (
    SIDECAR,
    CheckpointError,
    check_specs,
    load_tensors,
    read_header,
    read_json,
    save_tensors,
    sha256_file,
    write_json,
)
from .ddpg import DDPGAgent, DDPGSettings, OUNoise, ReplayBuffer, save_policy
from .env import AdaptationEnv, mirror_observation
from .resume import (
    check_episode,
    check_log,
    check_number,
    check_opt_groups,
    check_replay,
    check_replay_specs,
    check_rng_state,
    generator_from,
    npz_specs,
)

__all__ = [
    "STATE_DIR",
    "STATE_FORMAT",
    "VALIDATION_CASES",
    "TrainSummary",
    "evaluate_greedy",
    "train",
]

#: Greedy-policy validation cases of the learning curve: (mode, w_HR, w_AR0),
#: humans from the training support whose own path clears the obstacle, the
#: automation starting on the opposite side; none is an evaluation case (those
#: use w_HR = 0.2, 0.8 and held-out humans).
VALIDATION_CASES: tuple[tuple[str, float, float], ...] = tuple(
    (m, w, round(1.0 - w, 10)) for m in MODES for w in (0.1, 0.15, 0.85, 0.9))

#: The resumable state's directory inside ``--out`` and its format tag.
STATE_DIR = "train_state"
STATE_FORMAT = "hsc_verify.ddpg.train_state/2"

#: ``plot(log, path, settings)``: draws the learning curve (reports/plots.py).
LearningCurvePlot = Callable[[dict[str, Any], Path, DDPGSettings], Any]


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


def _stop_signals() -> tuple[int, ...]:
    """SIGINT and SIGTERM; SIGHUP too unless it is ignored (inherited so from ``nohup``)."""
    sigs = [signal.SIGINT, signal.SIGTERM]
    hup = getattr(signal, "SIGHUP", None)
    if hup is not None and signal.getsignal(hup) is not signal.SIG_IGN:
        sigs.append(hup)
    return tuple(sigs)


def _stop_exception(signum: int) -> KeyboardInterrupt:
    """What a stop by ``signum`` raises: KeyboardInterrupt (SIGINT) or Terminated."""
    return KeyboardInterrupt() if signum == signal.SIGINT else Terminated(signum)


class _StopFlag:
    """First stop signal: finish the episode, checkpoint, stop. Second: interrupt at once.

    The signals are those of :func:`_stop_signals`; the handlers are installed
    whatever the process inherited (SIGINT ignored included) and the previous
    ones restored on exit. Outside the main thread nothing is installed.

    Attributes
    ----------
    signum
        The first stop signal received, or None.
    """

    def __init__(self) -> None:
        self.signum: int | None = None
        self._old: dict[int, Any] = {}

    @property
    def stop(self) -> bool:
        """Whether a stop signal arrived."""
        return self.signum is not None

    def __enter__(self) -> _StopFlag:
        if threading.current_thread() is threading.main_thread():
            for s in _stop_signals():
                self._old[s] = signal.signal(s, self._handle)
        return self

    def _handle(self, signum: int, frame: Any) -> None:
        if self.signum is not None:
            raise _stop_exception(signum)
        self.signum = signum

    def raise_if_stopped(self) -> None:
        """Raise the exception of the stop signal received (:func:`_stop_exception`), if any."""
        if self.signum is not None:
            raise _stop_exception(self.signum)

    def __exit__(self, *exc: Any) -> None:
        for s, old in self._old.items():
            signal.signal(s, old if old is not None else signal.SIG_DFL)
        self._old = {}


def _decide(env: AdaptationEnv, agent: DDPGAgent, obs: np.ndarray,
            noise: float = 0.0) -> tuple[float, float]:
    """(a, w_AR): the actor's output (plus exploration noise, clipped) and its weight.

    The ``belief_residual`` map reads the belief the observation summarises
    (:attr:`AdaptationEnv.estimate`, in float64).
    """
    amap = agent.s.action_map
    a = amap.clip(agent.act(obs) + noise)
    est = env.estimate
    w = amap.w_AR(a, est.mean, est.std) if amap.residual and est is not None else a
    return a, w


def evaluate_greedy(env: AdaptationEnv, agent: DDPGAgent | None,
                    cases: tuple[tuple[str, float, float], ...] = VALIDATION_CASES,
                    reference: dict[str, Any] | None = None) -> dict[str, Any]:
    """Run the greedy actor on fixed cases; mean return, collisions, weight error, ratios.

    ``agent=None`` runs the clairvoyant reference (w_AR = w_HR at every
    decision; the first window still runs with the case's w_AR0: the
    ``clairvoyant`` policy of estimation.md). The weight error is the mean of
    abs(w_AR - w_HR) over the decisions before the obstacle. With the
    reference's result, each case's ∫|τ_T| dt is also given as a ratio to it,
    with the geometric mean and the maximum over the cases.
    """
    rets, cols, errs, taus = [], 0, [], []
    for mode, w_hr, w_ar0 in cases:
        obs, _ = env.reset(options={"mode": mode, "w_hr": w_hr, "w_ar0": w_ar0})
        ret, done, info = 0.0, False, {}
        ws = []
        while not done:
            w = _decide(env, agent, obs)[1] if agent is not None else w_hr
            obs, r, done, _, info = env.step(np.array([w]))
            ws.append(info["w_AR"])
            ret += r
        rets.append(ret)
        cols += int(info["metrics"]["collision"])
        taus.append(float(info["metrics"]["int_abs_tau_t"]))
        # weights of the decisions up to the obstacle (k = 200 .. 2200, X <= 88 m)
        errs.append(float(np.mean(np.abs(np.array(ws[:11]) - w_hr))))
    out: dict[str, Any] = {"mean_return": float(np.mean(rets)), "collisions": cols,
                           "mean_abs_w_err": float(np.mean(errs)),
                           "returns": [float(r) for r in rets], "int_abs_tau_t": taus}
    ref = (reference or {}).get("int_abs_tau_t")
    if ref is not None and len(ref) == len(taus):
        ratio = np.asarray(taus) / np.asarray(ref)
        out.update(ratio_to_clairvoyant=[float(v) for v in ratio],
                   geomean_ratio=float(np.exp(np.mean(np.log(ratio)))),
                   max_ratio=float(ratio.max()))
    return out


def _new_log() -> dict[str, Any]:
    return {"episode": {k: [] for k in ("return", "mode", "w_hr", "w_ar0", "collision",
                                        "final_w_AR", "critic_loss", "actor_loss", "wall_s")},
            "eval": [], "sessions": []}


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
    (and :func:`_load_state` reads ``old`` if it is all there is).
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


def _save_state(out: Path, agent: DDPGAgent, buf: ReplayBuffer, env: AdaptationEnv,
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


#: What :func:`_load_state` returns: (state.json, tensors, replay buffer).
_Loaded = tuple[dict[str, Any], dict[str, torch.Tensor], ReplayBuffer]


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


def _load_state(out: Path, agent: DDPGAgent, s: DDPGSettings, cfg: Config) -> _Loaded | None:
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


@dataclass
class _Session:
    """What a training carries from episode to episode besides the agent."""

    buf: ReplayBuffer
    rng: np.random.Generator  # exploration noise and minibatches
    noise: OUNoise
    start: int  # episodes done when this session started
    elapsed: float  # seconds of training so far (all sessions)
    log: dict[str, Any]


def _settings(cfg: Config, episodes: int | None, seed: int | None
              ) -> tuple[Config, DDPGSettings]:
    """The configuration with the command line's episodes and seed, and its settings."""
    over: dict[str, Any] = {}
    if episodes is not None:
        over["adapt.episodes"] = episodes
    if seed is not None:
        over["adapt.seed"] = seed
    if over:
        cfg = cfg.with_values(over)
    return cfg, DDPGSettings.from_config(cfg)


def _fresh(out: Path, env: AdaptationEnv, s: DDPGSettings) -> _Session:
    """A new training: empty buffer, generators from the seed, the agree reference."""
    from gymnasium.utils import seeding

    if (out / SIDECAR).exists():
        raise ConfigError("--out", str(out), "holds a policy checkpoint without "
                          "train_state/: cannot resume (choose a new directory)")
    buf = ReplayBuffer(s.buffer, len(env.scaling.features))
    rng = np.random.default_rng([s.seed, 1])  # noise and minibatches
    env.np_random = seeding.np_random(s.seed)[0]  # the episode draws
    noise = OUNoise(s.ou_theta, s.ou_sigma)
    log = _new_log()
    log["agree_reference"] = evaluate_greedy(env, None)  # the clairvoyant reference
    return _Session(buf, rng, noise, 0, 0.0, log)


def _resume(out: Path, loaded: _Loaded, env: AdaptationEnv, agent: DDPGAgent,
            s: DDPGSettings) -> _Session:
    """Continue the training in ``out`` from its state, checked by :func:`_load_state`."""
    st, tens, buf = loaded
    try:
        torch.set_rng_state(tens.pop("torch_rng"))
        agent.load(tens, st["opt_groups"])
    except (RuntimeError, ValueError, KeyError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise CheckpointError(out / STATE_DIR / "networks.safetensors",
                              f"cannot be restored ({first})") from None
    rng = generator_from(st["agent_rng"])
    env.np_random = generator_from(st["env_rng"])
    noise = OUNoise(s.ou_theta, s.ou_sigma, x=float(st["ou"]["x"]))
    return _Session(buf, rng, noise, int(st["episode"]), float(st["elapsed_s"]), st["log"])


def _episode(env: AdaptationEnv, agent: DDPGAgent, ses: _Session, s: DDPGSettings
             ) -> tuple[dict[str, Any], float, dict[str, Any], list[float], list[float]]:
    """One noisy episode with its gradient steps: (case, return, metrics, losses)."""
    obs, info = env.reset()
    case = info["case"]
    ses.noise.reset()
    ret, done, lcs, las = 0.0, False, [], []
    buf = ses.buf
    amap = s.action_map
    while not done:
        a, w = _decide(env, agent, obs, ses.noise.sample(ses.rng))
        obs2, r, done, _, sinfo = env.step(np.array([w]))
        a32 = float(np.float32(a))
        buf.add(obs, a32, r, obs2, done)
        if s.mirror:  # the exact mirror image is a transition of the same MDP
            buf.add(mirror_observation(obs), amap.mirror(a32), r, mirror_observation(obs2),
                    done)
        if len(buf) >= s.learning_starts:
            for _ in range(s.updates_per_step):
                lc, la = agent.update(buf.sample(ses.rng, s.batch))
                lcs.append(lc)
                las.append(la)
        ret += r
        obs = obs2
    return case, ret, sinfo["metrics"], lcs, las


def _record(e: dict[str, list[Any]], case: dict[str, Any], ret: float, m: dict[str, Any],
            lcs: list[float], las: list[float], t_ep: float) -> None:
    """Append one episode to the per-episode log (its wall time measured from ``t_ep``)."""
    e["return"].append(ret)
    e["mode"].append(case["mode"])
    e["w_hr"].append(case["w_hr"])
    e["w_ar0"].append(case["w_ar0"])
    e["collision"].append(bool(m["collision"]))
    e["final_w_AR"].append(float(m["final_w_AR"]))
    e["critic_loss"].append(float(np.mean(lcs)) if lcs else None)
    e["actor_loss"].append(float(np.mean(las)) if las else None)
    e["wall_s"].append(time.perf_counter() - t_ep)


def _postfix(e: dict[str, list[Any]], last_eval: dict[str, Any] | None) -> dict[str, Any]:
    """The progress bar's numbers: mean of the last 50 returns, the last validation
    (mean return, collisions, geometric-mean ratio to the clairvoyant reference)."""
    n = min(50, len(e["return"]))
    post = {"ret50": f"{np.mean(e['return'][-n:]):.3f}"}
    if last_eval:
        post["val"] = f"{last_eval['mean_return']:.3f}"
        post["val_coll"] = last_eval["collisions"]
        if "geomean_ratio" in last_eval:
            post["val_ratio"] = f"{last_eval['geomean_ratio']:.3f}"
    return post


def train(cfg: Config, out: str | Path, episodes: int | None = None, seed: int | None = None,
          quiet: bool = False, stream: TextIO | None = None,
          plot: LearningCurvePlot | None = None) -> TrainSummary:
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
    plot
        Called as ``plot(log, out / "learning_curve.png", settings)`` at the
        end of the session (``hsc-verify train`` passes
        :func:`hsc_verify.reports.plots.plot_learning_curve`); None draws nothing.

    Raises
    ------
    ConfigError
        When ``out`` holds a training with other settings, or a checkpoint is
        refused (a :class:`~hsc_verify.adapt.checkpoint.CheckpointError` for a
        malformed resumable state).
    KeyboardInterrupt
        After SIGINT, once the checkpoint and the state are saved
        (:class:`~hsc_verify.util.signals.Terminated` after SIGTERM or SIGHUP).
    NonFiniteAction
        When the actor's output is NaN or infinite (the training diverged).
    """
    cfg, s = _settings(cfg, episodes, seed)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ConfigError("--out", str(out), "exists and is not a directory")
    out.mkdir(parents=True, exist_ok=True)
    env = AdaptationEnv(cfg)
    session_t0 = time.perf_counter()
    with _torch_determinism():
        agent = DDPGAgent(len(env.scaling.features), s)
        loaded = _load_state(out, agent, s, cfg)
        ses = _fresh(out, env, s) if loaded is None else _resume(out, loaded, env, agent, s)
        start, log = ses.start, ses.log
        log["sessions"].append({"start_episode": start, "target_episodes": s.episodes,
                                "load_avg_start": _loadavg()})
        with _StopFlag() as flag:  # over the saves too: a first signal never cuts them
            ep, last_eval = _run_episodes(out, env, agent, ses, s, cfg, flag, quiet, stream)
            log["sessions"][-1].update({"end_episode": ep, "session_s": time.perf_counter()
                                        - session_t0, "load_avg_end": _loadavg()})
            save_policy(out, agent.actor, env.scaling, s, env.distribution, ep, cfg,
                        extra={"final_validation": last_eval, "training_s": ses.elapsed})
            _save_state(out, agent, ses.buf, env, ses.rng, ses.noise, ep, log, s, cfg,
                        ses.elapsed)
            write_json(out / "training.json", _compact_log(log, s, ses.elapsed))
            if plot is not None:
                plot(log, out / "learning_curve.png", s)
        flag.raise_if_stopped()
    return TrainSummary(out, ep, start, ses.elapsed, time.perf_counter() - session_t0,
                        last_eval, log)


def _run_episodes(out: Path, env: AdaptationEnv, agent: DDPGAgent, ses: _Session,
                  s: DDPGSettings, cfg: Config, flag: _StopFlag, quiet: bool,
                  stream: TextIO | None) -> tuple[int, dict[str, Any] | None]:
    """The session's episodes, until ``s.episodes`` or a stop signal: (episodes done,
    last validation). The state is saved every ``checkpoint_every`` episodes and
    after the episode a stop signal arrived in."""
    from tqdm import tqdm

    log = ses.log
    ep = ses.start
    last_eval = log["eval"][-1] if log["eval"] else None
    bar = tqdm(total=s.episodes, initial=ep, unit="ep", file=stream or sys.stderr,
               disable=quiet, dynamic_ncols=True, leave=True)
    t_mark = time.perf_counter()
    try:
        while ep < s.episodes and not flag.stop:
            t_ep = time.perf_counter()
            case, ret, m, lcs, las = _episode(env, agent, ses, s)
            ep += 1
            _record(log["episode"], case, ret, m, lcs, las, t_ep)
            if ep % s.eval_every == 0 or ep == s.episodes:
                last_eval = {"episode": ep, **evaluate_greedy(
                    env, agent, reference=log.get("agree_reference"))}
                log["eval"].append(last_eval)
            now_t = time.perf_counter()
            ses.elapsed += now_t - t_mark
            t_mark = now_t
            if (ep % s.checkpoint_every == 0 or flag.stop) and ep < s.episodes:
                _save_state(out, agent, ses.buf, env, ses.rng, ses.noise, ep, log, s, cfg,
                            ses.elapsed)
            bar.update(1)
            bar.set_postfix(_postfix(log["episode"], last_eval), refresh=False)
    finally:
        bar.close()
    return ep, last_eval


def _loadavg() -> list[float] | None:
    try:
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
