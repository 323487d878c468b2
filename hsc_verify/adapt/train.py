"""DDPG training of the intent-adaptation policy: the loop of its episodes and sessions.

The agent and its parts are in :mod:`hsc_verify.adapt.ddpg`; this module runs
the paper's Algorithm 1 with them (:func:`train`), one environment decision
per time step. Its pieces: the resumable state
(:mod:`~hsc_verify.adapt.train_state`), the greedy validation
(:mod:`~hsc_verify.adapt.validation`), the log
(:mod:`~hsc_verify.adapt.training_log`) and the stop signals
(:mod:`~hsc_verify.adapt.stopping`).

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
  (:mod:`hsc_verify.adapt.train_state`, :mod:`hsc_verify.adapt.resume`). It
  is written into a temporary directory beside it and renamed into place; an
  error or signal at any point removes the temporary directory.

Stopping: the first SIGINT, SIGTERM or SIGHUP finishes the episode, saves the
checkpoint and the state, then raises; a second one interrupts at once
(:mod:`hsc_verify.adapt.stopping`).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np
import torch

from ..config import Config, ConfigError
from ..scenario.population import DriverDraw, Population, Split
from .checkpoint import SIDECAR, CheckpointError, write_json
from .ddpg import DDPGAgent, DDPGSettings, OUNoise, ReplayBuffer, save_policy
from .env import AdaptationEnv, mirror_observation
from .population_episodes import PopulationEpisodes
from .resume import generator_from
from .stopping import StopFlag
from .train_state import STATE_DIR, STATE_FORMAT, Loaded, load_state, save_state
from .training_log import compact_log, loadavg, new_log, postfix, record_episode
from .validation import (
    VALIDATION_CASES,
    decide,
    evaluate_greedy,
    evaluate_population,
    hindsight_values,
    validation_score,
)

__all__ = [
    "BEST_DIR",
    "POPULATION_PRESET",
    "STATE_DIR",
    "STATE_FORMAT",
    "VALIDATION_CASES",
    "TrainSummary",
    "evaluate_greedy",
    "train",
]

#: The settings ``hsc-verify train --population`` applies to the keys not given with
#: ``--set`` (issue 23): the format-3 observation (robust's filter, its model confidence
#: and weight, tau_T features), the actor as a residual on robust's weight widening as
#: the confidence drops, kept near 0 by lambda mean(a^2) in the actor's loss, and a
#: collision penalty beside eq. 10's reward. ``models/ddpg_default`` is ``DIR/best/`` of
#: ``hsc-verify train --population default`` (seed 0).
POPULATION_PRESET: dict[str, Any] = {
    "adapt.observation": "robust",
    "adapt.action": "robust_residual",
    "adapt.action_kappa": 0.3,
    "adapt.action_floor": 0.05,
    "adapt.collision_penalty": 5.0,
    "adapt.action_l2": 5.0,
    "adapt.episodes": 2000,
    "adapt.eval_every": 100,
}
#: Where a population training writes its best validation's actor (inside ``--out``).
BEST_DIR = "best"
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


def _fresh(out: Path, env: AdaptationEnv, s: DDPGSettings,
           val: tuple[DriverDraw, ...] | None = None) -> _Session:
    """A new training: empty buffer, generators from the seed, the agree reference (over a
    population: the validation drivers' hindsight switch)."""
    from gymnasium.utils import seeding

    if (out / SIDECAR).exists():
        raise ConfigError("--out", str(out), "holds a policy checkpoint without "
                          "train_state/: cannot resume (choose a new directory)")
    buf = ReplayBuffer(s.buffer, len(env.scaling.features))
    rng = np.random.default_rng([s.seed, 1])  # noise and minibatches
    env.np_random = seeding.np_random(s.seed)[0]  # the episode draws
    noise = OUNoise(s.ou_theta, s.ou_sigma)
    log = new_log()
    if val is None:
        log["agree_reference"] = evaluate_greedy(env, None)  # the clairvoyant reference
    else:
        log["yardstick"] = "hindsight"
        log["validation_drivers"] = [d.label for d in val]
        log["hindsight"] = hindsight_values(env.cfg, val)
        # the robust policy alone (a = 0 of the robust residual), whatever the observation
        ref_env = env if env.robust is not None else AdaptationEnv(env.cfg.with_values(
            {"adapt.observation": "robust", "adapt.action": "robust_residual"}))
        log["robust_reference"] = evaluate_population(ref_env, None, val, log["hindsight"])
    return _Session(buf, rng, noise, 0, 0.0, log)


def _resume(out: Path, loaded: Loaded, env: AdaptationEnv, agent: DDPGAgent,
            s: DDPGSettings) -> _Session:
    """Continue the training in ``out`` from its state, checked by :func:`load_state`."""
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
        a, w = decide(env, agent, obs, ses.noise.sample(ses.rng))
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


def train(cfg: Config, out: str | Path, episodes: int | None = None, seed: int | None = None,
          quiet: bool = False, stream: TextIO | None = None,
          plot: LearningCurvePlot | None = None,
          population: Population | None = None) -> TrainSummary:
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
    population
        Train over this population of drivers (``--population``): episodes from
        its train split (:class:`~hsc_verify.adapt.population_episodes.PopulationEpisodes`),
        greedy validation on ``adapt.population_validation`` drivers of its
        validation split against their hindsight switch; the best validation's
        actor (fewest avoidable collisions, then the smallest geometric-mean
        ratio; among the validations every ``adapt.eval_every`` episodes) is
        also written to ``out/best/``.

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
    env = AdaptationEnv(cfg, None if population is None else PopulationEpisodes(population))
    # the validation drivers of a population training
    val = None if population is None else population.draw(Split.VALIDATION,
                                                          s.population_validation)
    session_t0 = time.perf_counter()
    with _torch_determinism():
        agent = DDPGAgent(len(env.scaling.features), s)
        loaded = load_state(out, agent, s, cfg)
        ses = (_fresh(out, env, s, val) if loaded is None
               else _resume(out, loaded, env, agent, s))
        start, log = ses.start, ses.log
        log["sessions"].append({"start_episode": start, "target_episodes": s.episodes,
                                "load_avg_start": loadavg()})
        with StopFlag() as flag:  # over the saves too: a first signal never cuts them
            ep, last_eval = _run_episodes(out, env, agent, ses, s, cfg, flag, quiet, stream,
                                          val)
            log["sessions"][-1].update({"end_episode": ep, "session_s": time.perf_counter()
                                        - session_t0, "load_avg_end": loadavg()})
            save_policy(out, agent.actor, env.scaling, s, env.distribution, ep, cfg,
                        extra={"final_validation": last_eval, "training_s": ses.elapsed})
            save_state(out, agent, ses.buf, env, ses.rng, ses.noise, ep, log, s, cfg,
                        ses.elapsed)
            write_json(out / "training.json", compact_log(log, s, ses.elapsed))
            if plot is not None:
                plot(log, out / "learning_curve.png", s)
        flag.raise_if_stopped()
    return TrainSummary(out, ep, start, ses.elapsed, time.perf_counter() - session_t0,
                        last_eval, log)


def _run_episodes(out: Path, env: AdaptationEnv, agent: DDPGAgent, ses: _Session,
                  s: DDPGSettings, cfg: Config, flag: StopFlag, quiet: bool,
                  stream: TextIO | None, val: tuple[DriverDraw, ...] | None = None
                  ) -> tuple[int, dict[str, Any] | None]:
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
            record_episode(log["episode"], case, ret, m, lcs, las, t_ep)
            if ep % s.eval_every == 0 or ep == s.episodes:
                last_eval = {"episode": ep, **(evaluate_greedy(
                    env, agent, reference=log.get("agree_reference")) if val is None
                    else evaluate_population(env, agent, val, log["hindsight"]))}
                log["eval"].append(last_eval)
                if val is not None and ep % s.eval_every == 0:  # the session's own end
                    # is validated too, but only the schedule's validations choose the best:
                    # a resumed training then chooses as an uninterrupted one
                    _keep_best(out, env, agent, s, ep, cfg, log, last_eval)
            now_t = time.perf_counter()
            ses.elapsed += now_t - t_mark
            t_mark = now_t
            if (ep % s.checkpoint_every == 0 or flag.stop) and ep < s.episodes:
                save_state(out, agent, ses.buf, env, ses.rng, ses.noise, ep, log, s, cfg,
                            ses.elapsed)
            bar.update(1)
            bar.set_postfix(postfix(log["episode"], last_eval), refresh=False)
    finally:
        bar.close()
    return ep, last_eval


def _keep_best(out: Path, env: AdaptationEnv, agent: DDPGAgent, s: DDPGSettings, ep: int,
               cfg: Config, log: dict[str, Any], ev: dict[str, Any]) -> None:
    """Write the actor to ``out/best/`` when its validation is the best so far (its score
    kept in the log, so a resumed training goes on comparing with it)."""
    score = validation_score(ev)
    best = log.get("best")
    if best is not None and tuple(best["score"]) <= score:
        return
    log["best"] = {"episode": ep, "score": list(score)}
    (out / BEST_DIR).mkdir(exist_ok=True)
    save_policy(out / BEST_DIR, agent.actor, env.scaling, s, env.distribution, ep, cfg,
                extra={"validation": ev})
