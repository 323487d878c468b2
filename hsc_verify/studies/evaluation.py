"""The runs of ``hsc-verify evaluate``: one spec per closed-loop run, tasks on the sweep engine.

A :class:`Spec` names one run (case, policy, automation game, noise seed);
:func:`run_task` runs the specs of one case and noise setting in one process
(one BLAS thread, one built model per noise setting) and returns one table
row per run (:class:`EvalRow`: :data:`METRICS`, the w_AR at the decisions,
infer's final estimate) and, when asked, the run's time histories (:class:`RunTrace`);
:func:`execute` sends the tasks to the backends of
:mod:`hsc_verify.maps.sweep` (``loky``, ``dask``, ``sequential``) and puts the
results back in the order of the specs, so the output does not depend on
the backend or on the completion order.
"""

from __future__ import annotations

import sys
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..adapt.env import window_reward
from ..config import Config, validate
from ..sim import RunResult, Setup, Window, run
from ..util.blas import blas_threads

__all__ = ["METRICS", "NOISE_METRICS", "EvalRow", "RunTrace", "Spec", "case_config",
           "episode_return", "execute", "run_task"]

#: Metrics of each row (besides the case), in table order.
METRICS: tuple[str, ...] = ("collision", "min_clearance", "int_abs_tau_t", "max_abs_tau_t",
                            "rms_lat_err_human", "final_w_AR", "w_AR_at_obstacle", "return",
                            "mean_J_coop", "mean_J_comp", "max_nash_gap")
#: The metrics of a noise-on row (fewer: there are n_seeds of them per case and column).
NOISE_METRICS: tuple[str, ...] = ("collision", "min_clearance", "int_abs_tau_t", "max_abs_tau_t",
                                  "rms_lat_err_human", "final_w_AR", "max_nash_gap")


@dataclass(frozen=True)
class Spec:
    """One closed-loop run of the evaluation.

    Attributes
    ----------
    mode, w_hr, w_ar0
        The case (``agreement`` starts, and stays, at w_AR = w_HR).
    policy
        A policy name of :func:`hsc_verify.adapt.policies.make_policy`, ``agreement``,
        or ``ddpg_previous`` (the previous default checkpoint, ``models/ddpg_v2``).
    game
        ``estimation.automation_game`` of the run: ``true`` or ``belief``.
    seed
        Sensor-noise seed (``estimation.enabled = true``), or None (noise off).
    trace
        Return the run's time histories (for the paper's figures).
    """

    mode: str
    w_hr: float
    w_ar0: float
    policy: str
    game: str = "true"
    seed: int | None = None
    trace: bool = False

    @property
    def key(self) -> tuple[Any, ...]:
        """What makes two specs the same run."""
        return (self.mode, self.w_hr, self.w_ar0, self.policy, self.game, self.seed)


@dataclass(frozen=True)
class EvalRow:
    """The table row of one evaluation run: its case, its metrics, its decisions.

    The metrics are :data:`METRICS` (``episode_return`` is ``return``; the last
    four are None on a noise-on row, which has :data:`NOISE_METRICS`), the
    angles in rad, torques in N·m, ∫|τ_T| dt in N·m·s. ``w_AR_decisions``: the
    automation's weight at each decision (noise-off runs and infer's);
    ``w_hr_estimate`` and ``w_hr_interval``: infer's last estimate of w_HR
    (None for the other policies, or when it made none). ``group``: the
    paper part's group of the run (None in the standard and noise-on sets).
    """

    mode: str
    w_hr: float
    w_ar0: float
    policy: str
    game: str
    noise: bool
    seed: int | None
    collision: bool
    min_clearance: float | None
    int_abs_tau_t: float | None
    max_abs_tau_t: float | None
    rms_lat_err_human: float | None
    final_w_AR: float | None
    max_nash_gap: float | None
    w_AR_at_obstacle: float | None = None
    episode_return: float | None = None
    mean_J_coop: float | None = None
    mean_J_comp: float | None = None
    w_AR_decisions: tuple[float, ...] | None = None
    w_hr_estimate: float | None = None
    w_hr_interval: tuple[float, float] | None = None
    group: str | None = None

    def metric(self, name: str) -> Any:
        """The field ``name``, or a metric of :data:`METRICS` (``return``: the episode's)."""
        return getattr(self, "episode_return" if name == "return" else name)

    def as_json(self) -> dict[str, Any]:
        """The row in ``evaluation.json``: the case, its set's metrics, then what it has."""
        head = {} if self.group is None else {"group": self.group}
        keys = ("mode", "w_hr", "w_ar0", "policy", "game", "noise", "seed")
        row = {**head, **{k: getattr(self, k) for k in keys}}
        row.update((k, self.metric(k)) for k in (METRICS if self.seed is None
                                                  else NOISE_METRICS))
        if self.seed is None or self.policy == "infer":
            row["w_AR_decisions"] = list(self.w_AR_decisions)
        if self.policy == "infer":
            row["w_hr_estimate"] = self.w_hr_estimate
            row["w_hr_interval"] = (None if self.w_hr_interval is None
                                    else list(self.w_hr_interval))
        return row


@dataclass
class RunTrace:
    """The time histories of a run that the paper's figures draw (picklable, light)."""

    t: np.ndarray
    X: np.ndarray
    y: np.ndarray
    tau_T: np.ndarray
    t_update: np.ndarray
    w_AR: np.ndarray
    J: np.ndarray
    metrics: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def of(cls, r: RunResult) -> RunTrace:
        """The trace of a finished run."""
        return cls(r.t, r.X, r.y.copy(), r.tau_T, r.t_update, r.w_AR, r.J, dict(r.metrics))


def episode_return(setup: Setup, r: RunResult, hold: int, scale: float) -> float:
    """The run's return as the environment counts it: eq. 10 over the decision windows."""
    spu = setup.mpc.steps_per_update
    N = r.tau_T.size
    total = 0.0
    for k0 in range(hold, N, hold):
        k1 = min(N, k0 + hold)
        J = r.J[k0 // spu:k1 // spu]
        win = Window(k0=k0, k1=k1, x=r.x[k0:k1], tau_T=r.tau_T[k0:k1], J=J, w_AR=0.0)
        total += window_reward(win, spu, scale)
    return total


def case_config(cfg_values: Mapping[str, Any], noise: bool) -> Config:
    """The configuration of a noise setting: estimation (and the sensors' noise) on or off."""
    v = dict(cfg_values)
    v["estimation.enabled"] = bool(noise)
    if noise:
        v["sensors.noise"] = True
    return validate(v)


def _row(spec: Spec, setup: Setup, r: RunResult, pol: Any) -> EvalRow:
    """The table row of one run: the case, the metrics, the decisions."""
    cfg = setup.cfg
    m = r.metrics
    row: dict[str, Any] = {"mode": spec.mode, "w_hr": spec.w_hr,
                           "w_ar0": spec.w_hr if spec.policy == "agreement" else spec.w_ar0,
                           "policy": spec.policy, "game": spec.game,
                           "noise": spec.seed is not None, "seed": spec.seed}
    for k in METRICS if spec.seed is None else NOISE_METRICS:
        if k == "return":
            row["episode_return"] = episode_return(setup, r, cfg["adapt.hold_steps"],
                                                   cfg["adapt.reward_scale"])
        elif k == "w_AR_at_obstacle":  # the weight of the update nearest X = obstacle_x
            Xu = setup.params.v_x * r.t_update
            row[k] = float(r.w_AR[int(np.argmin(np.abs(Xu - setup.scenario.obstacle_x)))])
        else:
            v = m[k]
            row[k] = bool(v) if k == "collision" else (None if v is None else float(v))
    hold = cfg["adapt.hold_steps"]
    if spec.seed is None or spec.policy == "infer":  # (the noise-on traces drawn: infer's)
        row["w_AR_decisions"] = tuple(float(w)
                                      for w in r.w_AR[::hold // setup.mpc.steps_per_update])
    if spec.policy == "infer":
        ests = pol.estimates
        row["w_hr_estimate"] = float(ests[-1].point(pol.settings.point)) if ests else None
        row["w_hr_interval"] = tuple(float(v) for v in ests[-1].interval) if ests else None
    return EvalRow(**row)


def _policy(name: str, cfg: Config, checkpoint: str | None, cache: dict[str, Any]) -> Any:
    """A fresh policy (a loaded DDPG actor is reused within a task; it resets its own
    belief at each run). ``ddpg_previous`` is the previous default checkpoint
    (:func:`~hsc_verify.adapt.policies.previous_checkpoint`)."""
    from ..adapt.policies import make_policy, previous_checkpoint

    if name == "agreement":
        return None
    if name in ("ddpg", "ddpg_previous"):
        if name not in cache:
            cache[name] = make_policy("ddpg", cfg, checkpoint if name == "ddpg"
                                      else previous_checkpoint())
        return cache[name]
    return make_policy(name, cfg)


def run_task(cfg_values: Mapping[str, Any], checkpoint: str | None, specs: Sequence[Spec]
             ) -> list[tuple[EvalRow, RunTrace | None]]:
    """Run the specs of one case and noise setting (the unit of parallel work).

    Parameters
    ----------
    cfg_values
        ``dict(cfg.values)`` of the validated configuration (picklable).
    checkpoint
        DDPG checkpoint directory (None: the default one).
    specs
        Runs of one mode and one noise setting.

    Returns
    -------
    list
        (row, trace or None) of every spec, in order.
    """
    from ..estimate import make_observer
    from ..solvers.exact import ExactSolver

    out: list[tuple[EvalRow, RunTrace | None]] = []
    setups: dict[bool, Setup] = {}
    cache: dict[str, Any] = {}
    with blas_threads(1):
        for sp in specs:
            noise = sp.seed is not None
            if noise not in setups:
                setups[noise] = Setup.build(case_config(cfg_values, noise), sp.mode)
            setup = setups[noise]
            pol = _policy(sp.policy, setup.cfg, checkpoint, cache)
            obs = make_observer(setup, setup.cfg, sp.seed) if noise else None
            w_ar = sp.w_hr if sp.policy == "agreement" else sp.w_ar0
            r = run(setup, sp.w_hr, w_ar, ExactSolver(), "linear", certify=True, policy=pol,
                    observer=obs, automation_game=sp.game)
            out.append((_row(sp, setup, r, pol), RunTrace.of(r) if sp.trace else None))
    return out


def _tasks(specs: Sequence[Spec]) -> list[list[int]]:
    """Indices of the specs of each task: one per (mode, w_HR, w_AR0, noise), longest first."""
    groups: dict[tuple[Any, ...], list[int]] = {}
    for i, sp in enumerate(specs):
        groups.setdefault((sp.mode, sp.w_hr, sp.w_ar0, sp.seed is not None), []).append(i)
    return sorted(groups.values(), key=lambda ix: -len(ix))


def _indexed(ix: list[int], cfg_values: Mapping[str, Any], checkpoint: str | None,
             specs: list[Spec]) -> tuple[list[int], Any]:
    return ix, run_task(cfg_values, checkpoint, specs)


def execute(cfg: Config, checkpoint: str | None, specs: Sequence[Spec], backend: str = "loky",
            n_jobs: int = -1, scheduler: str | None = None, progress: bool = False
            ) -> list[tuple[EvalRow, RunTrace | None]]:
    """Run every spec on the sweep engine; results in the order of ``specs``.

    Parameters
    ----------
    cfg
        The validated configuration.
    checkpoint
        DDPG checkpoint directory (None: the default one).
    specs
        The runs (distinct).
    backend, n_jobs, scheduler
        The sweep engine's backend, workers and Dask scheduler
        (:func:`hsc_verify.maps.sweep.compute_map`).
    progress
        A tqdm bar on stderr.
    """
    import joblib
    from tqdm import tqdm

    from ..util import parallel

    tasks = _tasks(specs)
    cfg_values = dict(cfg.values)
    calls: Iterator[Any] = (joblib.delayed(_indexed)(ix, cfg_values, checkpoint,
                                                     [specs[i] for i in ix]) for ix in tasks)
    results: list[Any] = [None] * len(specs)
    with tqdm(total=len(specs), unit="run", file=sys.stderr, disable=not progress,
              desc="evaluate", leave=False) as bar:
        for ix, res in parallel.execute(calls, backend, n_jobs, scheduler, None, len(tasks)):
            for i, rr in zip(ix, res, strict=True):
                results[i] = rr
            bar.update(len(ix))
    return results
