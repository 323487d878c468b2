"""The runs behind the estimation report (:mod:`hsc_verify.reports.estimation`).

Every unit of work is a picklable task run through the sweep engine's backend
(:func:`hsc_verify.util.parallel.execute`: joblib ``loky`` by default, Dask by
the same switch, or sequential), each with one BLAS thread:

- ``model``: one mode's filter model (Q_d, R), its gain from filterpy's
  iterated filter, from scipy's DARE, from a doubling DARE solver and from
  python-control ``dlqe``, and the UKF/KF agreement;
- ``matched``: the filter on data drawn from its own model (the reference for
  the consistency tests: here they must hold);
- ``consistency``: one closed-loop run of the fixed-policy case with the
  sensors' noise on and the automation's observer in the loop; per-run time
  averages of the NEES and NIS (and, for the trace seed, the histories);
- ``calibration``: one closed-loop run with the ``infer`` policy and a random
  true w_HR: its final credible interval and the NIS of each decision's best
  hypothesis (and, for the belief runs, every decision's posterior).

Results are plain dicts of numbers and arrays (they cross process boundaries).
"""

from __future__ import annotations

import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..config import Config, validate
from ..params import MODES

__all__ = ["CalibrationRun", "ConsistencyRun", "EstimationSettings", "FilterModel",
           "MatchedRuns", "execute_tasks", "jump_intensity", "plan_tasks", "run_task"]


@dataclass(frozen=True)
class FilterModel:
    """A mode's filter model (Q, R: process and measurement noise) and its steady-state gain
    K and prior covariance P by four routes: filterpy's recursion (``K_filter``, its
    ``filter_steps``, last change per 1000 steps and time in s), doubling (SDA) and
    python-control's dlqe, each as a relative difference to scipy's DARE; the
    spectral radius of F - F K H per plant step and the UKF's agreement with the KF."""

    Q: np.ndarray
    R: np.ndarray
    K: np.ndarray
    P: np.ndarray
    K_filter: np.ndarray
    filter_steps: int
    filter_last_change: float
    filter_seconds: float
    rel_filter_dare: float
    rel_filter_P: float
    rel_sda_dare: float
    rel_sda_P: float
    sda_iterations: int
    rel_dlqe_gain: float
    rel_dlqe_P: float
    filter_spectral_radius: float
    ukf: dict[str, Any]
    Q_jump: np.ndarray | None = None
    period: int = 1


@dataclass(frozen=True)
class MatchedRuns:
    """The filter on data from its own model: per-run time averages of NEES and NIS over
    ``steps`` steps."""

    nees: np.ndarray
    nis: np.ndarray
    steps: int


@dataclass(frozen=True)
class ConsistencyRun:
    """One closed-loop run with the observer: its time-averaged NEES and NIS over its
    ``n`` steps, the mean e_i² / P_ii per state, the NEES re-measured with the replayed
    covariance (max relative difference), collision and time (s); the trace seed's run
    also has its time histories (``trace``) and its re-filtered estimates' difference.
    ``nees_replay_rel`` is max_k |NEES_k - e_k'P_k^-1 e_k| / (|e_k|'|P_k^-1||e_k|), the
    difference in units of the quadratic form's rounding scale."""

    seed: int
    nees: float
    nis: float
    n: int
    per_state: np.ndarray
    nees_replay_rel: float
    collision: bool
    seconds: float
    trace: dict[str, np.ndarray] | None = None
    refilter_rel: float | None = None
    #: The human's moves as a random walk: sum of squared jumps of the applied theta_H
    #: at the game updates / the run's duration after the first move, rad^2/s (the
    #: derivation of estimation.q_theta_H: E[jump^2] / mpc.dt).
    jump_intensity: float = float("nan")


@dataclass(frozen=True)
class CalibrationRun:
    """One closed-loop run of the infer policy: the intent filter's final belief (95 %
    interval, mean, std, MAP, largest posterior, grid step) about the true ``w_hr``,
    its best hypothesis' NIS per decision (``n_samples`` each), the final w_AR,
    collision and time (s); ``index`` -1: the belief-figure run, with its ``belief``."""

    index: int
    seed: int
    w_hr: float
    interval: tuple[float, float]
    mean: float
    std: float
    map: float
    p_max: float
    grid_step: float
    nis: np.ndarray
    n_samples: int
    final_w_AR: float
    collision: bool
    seconds: float
    belief: dict[str, Any] | None = None


@dataclass
class EstimationSettings:
    """Budgets of the estimation report.

    Attributes
    ----------
    seeds
        Monte Carlo runs per mode of the consistency case (``sensors.seed`` =
        0..seeds - 1); the spec asks for at least 50.
    w_hr, w_ar
        The consistency case (the Fig. 10 case: the defaults' weights, the fixed
        policy).
    calibration_runs
        Runs per mode of the intent filter's calibration (infer policy).
    calibration_seed
        Seed of the random true w_HR of the calibration runs (uniform on [0, 1]).
    belief_w_hr
        True w_HR of the run whose belief is drawn per mode.
    matched_runs, matched_steps
        Runs (default: ``seeds``, the closed loop's M) and plant steps of the
        model-matched reference per mode.
    ukf_steps
        Steps of the UKF/KF comparison.
    trace_seed
        Seed of the run whose estimates are drawn against the truth.
    chunk
        Runs per task (one Setup, so one gain schedule, per task).
    backend, n_jobs, scheduler
        As in :func:`hsc_verify.maps.sweep.compute_map`.
    modes
        The interaction modes.
    """

    seeds: int = 50
    w_hr: float = 0.2
    w_ar: float = 0.8
    calibration_runs: int = 30
    calibration_seed: int = 20_251_215
    belief_w_hr: float = 0.2
    matched_runs: int | None = None
    matched_steps: int = 600
    ukf_steps: int = 400
    trace_seed: int = 0
    chunk: int = 5
    backend: str = "loky"
    n_jobs: int = -1
    scheduler: str | None = None
    modes: tuple[str, ...] = MODES

    @classmethod
    def tiny(cls, **kw: Any) -> EstimationSettings:
        """A budget for smoke tests: a few runs of each kind."""
        base = {"seeds": 2, "calibration_runs": 1, "matched_steps": 200, "ukf_steps": 120}
        base.update(kw)
        return cls(**base)


# ------------------------------------------------------------------ tasks
def _run_cfg(cfg: Config, seed: int) -> Config:
    """The configuration of a run with the sensors' noise on (seed ``seed``) and the intent
    NIS scored at the refined best w_HR (``estimation.refine_nis``)."""
    return cfg.with_values({"estimation.enabled": True, "sensors.noise": True,
                            "sensors.seed": int(seed), "estimation.refine_nis": True})


def _model_task(cfg: Config, mode: str, ukf_steps: int) -> FilterModel:
    """The filter model of one mode and its gain by four routes; UKF against KF."""
    import control

    from ..estimate.consistency import (
        converged_gain,
        dare_doubling,
        relative_difference,
        ukf_kf_agreement,
    )
    from ..estimate.settings import FilterSettings
    from ..estimate.state import AugmentedModel
    from ..sim import Setup

    m = AugmentedModel.from_setup(Setup.build(cfg, mode))
    P0 = FilterSettings.from_config(cfg).P0
    K, P = m.steady_state()
    t0 = time.perf_counter()
    conv = converged_gain(m, P0)
    t_conv = time.perf_counter() - t0
    # the DARE without cross-covariance (the lifted, decorrelated one with jumps)
    A, C, W, V = m.dare_problem()
    _, Ps, it = dare_doubling(A, C, W, V)
    Ks = np.linalg.solve(m.H @ Ps @ m.H.T + m.R, m.H @ Ps).T
    L, Pc, _ = control.dlqe(A, np.eye(A.shape[0]), C, W, V)
    L_ref = A @ P @ C.T @ np.linalg.inv(C @ P @ C.T + V)  # its predictor gain
    ukf = ukf_kf_agreement(m, P0, ukf_steps)
    return FilterModel(m.Q, m.R, K, P, conv.K, conv.steps, conv.last_change, t_conv,
                       relative_difference(conv.K, K), relative_difference(conv.P, P),
                       relative_difference(Ks, K), relative_difference(Ps, P), it,
                       relative_difference(L, L_ref), relative_difference(Pc, P),
                       m.spectral_radius(), ukf.__dict__, m.Q_jump, m.period)


def _matched_task(cfg: Config, mode: str, runs: int, steps: int, stream: int
                  ) -> MatchedRuns:
    """The filter on data from its own model: per-run time averages of NEES and NIS."""
    from ..estimate.consistency import batch_nees, sampler
    from ..estimate.state import NA, AugmentedModel, StateFilter
    from ..sim import Setup

    m = AugmentedModel.from_setup(Setup.build(cfg, mode))
    p0 = 1e-12  # the truth starts from N(0, p0 I): with 0 exactly, a slow direction of P
    L = sampler(m.Q)  # still remembers P0 and the NEES is too small (test_state.py)
    Lj = sampler(m.Q_at(m.period)) if m.jumps else L  # theta_H's jumps, every period
    sd = np.sqrt(np.diag(m.R))
    th_A = 0.2 * np.sin(0.005 * np.arange(steps))
    nees, nis = np.empty(runs), np.empty(runs)
    for r in range(runs):
        rng = np.random.default_rng([17, stream, r])
        z = np.sqrt(p0) * rng.standard_normal(NA)
        truth, Z = np.empty((steps, NA)), np.empty((steps, sd.size))
        for k in range(steps):
            Lk = Lj if m.Q_at(k) is not m.Q else L
            z = m.F @ z + m.B @ np.array([th_A[k], 0.0]) + Lk @ rng.standard_normal(NA)
            truth[k] = z
            Z[k] = m.H @ z + sd * rng.standard_normal(sd.size)
        est, P, ni = StateFilter(m, p0=p0).run(Z, th_A)
        nees[r] = batch_nees(truth - est, P).mean()
        nis[r] = ni.mean()
    return MatchedRuns(nees, nis, steps)


def _consistency_task(cfg: Config, mode: str, seeds: list[int], w_hr: float, w_ar: float,
                      trace_seed: int) -> list[ConsistencyRun]:
    """Closed-loop runs with the observer (one per seed): time-averaged NEES and NIS."""
    from ..estimate import make_observer
    from ..estimate.observer import scaled_inverse
    from ..estimate.settings import FilterSettings
    from ..estimate.state import AugmentedModel, StateFilter
    from ..sim import Setup, run
    from ..solvers.exact import ExactSolver

    c = _run_cfg(cfg, seeds[0])
    setup = Setup.build(c, mode)  # one Setup: the observer's gain schedule is built once
    m = AugmentedModel.from_setup(setup)
    n = setup.n_steps
    P0 = FilterSettings.from_config(c).P0
    # the covariance recursion does not depend on the readings: run it alone, once
    _, P, _ = StateFilter(m, p0=P0).run(np.zeros((n, m.H.shape[0])), np.zeros(n))
    sig = np.sqrt(np.diagonal(P, axis1=1, axis2=2))
    P_inv = scaled_inverse(P)
    out = []
    for seed in seeds:
        obs = make_observer(setup, _run_cfg(cfg, seed), seed=seed)
        t0 = time.perf_counter()
        r = run(setup, w_hr, w_ar, ExactSolver(), "linear", certify=False, observer=obs)
        secs = time.perf_counter() - t0
        truth = np.column_stack([r.x, r.intents[:, 0]])
        est = np.column_stack([r.x_hat, r.theta_H_hat])
        err = truth - est
        # e'P^-1e with the replayed covariance; its rounding scale is |e|'|P^-1||e| (the
        # form cancels: P^-1 has entries ~1e10 of both signs where the torque sensor
        # pins the twist, so two summation orders differ by ~1e-6 of the NEES)
        nees_re = np.einsum("ki,kij,kj->k", err, P_inv, err)
        scale = np.einsum("ki,kij,kj->k", np.abs(err), np.abs(P_inv), np.abs(err))
        traced = seed == trace_seed
        out.append(ConsistencyRun(
            seed, float(np.mean(r.nees)), float(np.mean(r.nis_state)), n,
            np.mean(((truth - est) / sig) ** 2, axis=0),
            float(np.max(np.abs(nees_re - r.nees) / scale)),
            bool(r.metrics["collision"]), secs,
            {"t": r.t, "truth": truth, "est": est, "sigma": sig, "nees": r.nees,
             "nis": r.nis_state} if traced else None,
            _refilter(setup, m, c, seed, r, est) if traced else None,
            jump_intensity(r.intents[:, 0], c["mpc.sim_dt"])))
    return out


def jump_intensity(theta_H: np.ndarray, sim_dt: float) -> float:
    """The equivalent random-walk intensity of a held, jumping move, rad^2/s.

    ``theta_H`` (K,) the applied move after each plant step (rad); returns
    sum_k (theta_H,k - theta_H,k-1)^2 / ((K - 1) sim_dt): the jumps' mean square
    per game update over the update period when the jumps fall at the updates
    (E[jump^2] / mpc.dt). The first move (from rest) is not a jump here: it is
    ``estimation.p0_theta_H``'s.
    """
    th = np.asarray(theta_H, dtype=float).reshape(-1)
    return float(np.sum(np.diff(th) ** 2) / ((th.size - 1) * float(sim_dt)))


def _refilter(setup: Any, m: Any, cfg: Config, seed: int, r: Any, est: np.ndarray) -> float:
    """The run's estimates against filterpy's filter on the same readings, re-measured.

    The readings are drawn again from the seeded sensors (one draw for the whole
    run equals the observer's block-by-block draws) and filtered by
    :class:`~hsc_verify.estimate.state.StateFilter` step by step; returns
    max |z_refilter - z_observer| / max |z_observer|.
    """
    from ..estimate.sensors import Sensors
    from ..estimate.settings import FilterSettings, SensorSettings
    from ..estimate.state import StateFilter

    sens = Sensors(SensorSettings.from_config(_run_cfg(cfg, seed)), setup.params.K_T)
    Z = sens.measure(r.x)
    ref, _, _ = StateFilter(m, p0=FilterSettings.from_config(cfg).P0).run(Z, r.intents[:, 1])
    return float(np.abs(ref - est).max() / np.abs(est).max())


def _calibration_task(cfg: Config, mode: str, runs: list[tuple[int, float, int, bool]]
                      ) -> list[CalibrationRun]:
    """Closed-loop runs with the infer policy: final intervals and the NIS per decision.

    ``runs`` holds (index, true w_HR, sensors.seed, keep the belief) per run;
    index -1 marks the belief-figure run (not part of the calibration).
    """
    from ..adapt.policies import make_policy
    from ..estimate import make_observer
    from ..sim import Setup, run
    from ..solvers.exact import ExactSolver

    setup = Setup.build(_run_cfg(cfg, 0), mode)
    out = []
    for index, w_hr, seed, keep in runs:
        c = _run_cfg(cfg, seed)
        obs = make_observer(setup, c, seed=seed)
        pol = make_policy("infer", c)
        t0 = time.perf_counter()
        r = run(setup, w_hr, c["automation.w_R"], ExactSolver(), "linear", certify=False,
                policy=pol, observer=obs)
        secs = time.perf_counter() - t0
        ests = [d.estimate for _, d in r.decisions]
        last = ests[-1]
        belief = None
        if keep:
            belief = {"h": last.hypotheses,
                     "log_posterior": np.array([e.log_posterior for e in ests]),
                     "mean": np.array([e.mean for e in ests]),
                     "lo": np.array([e.interval[0] for e in ests]),
                     "hi": np.array([e.interval[1] for e in ests]),
                     "t_update": r.t_update, "w_AR": r.w_AR, "t_end": float(r.t[-1]),
                     "t_decision": np.array([k for k, _ in r.decisions], float)
                     * c["mpc.sim_dt"]}
        out.append(CalibrationRun(
            index, seed, float(w_hr), last.interval, last.mean, last.std, last.map,
            float(np.max(last.posterior)), last.grid_step, np.array([e.nis for e in ests]),
            int(c["adapt.hold_steps"]), float(r.w_AR[-1]), bool(r.metrics["collision"]), secs,
            belief))
    return out


def run_task(kind: str, cfg_values: Mapping[str, Any], mode: str, key: Any,
             args: tuple[Any, ...]) -> tuple[str, str, Any, Any]:
    """Run one task (the unit of parallel work): (kind, mode, key, result)."""
    from ..util.blas import blas_threads

    cfg = validate(cfg_values)
    fn = {"model": _model_task, "matched": _matched_task, "consistency": _consistency_task,
          "calibration": _calibration_task}[kind]
    with blas_threads(1):
        return kind, mode, key, fn(cfg, mode, *args)


def plan_tasks(cfg: Config, st: EstimationSettings) -> list[tuple[str, str, Any, tuple]]:
    """Every task of the report: (kind, mode, key, arguments), longest first."""
    tasks: list[tuple[str, str, Any, tuple]] = []
    n_matched = st.seeds if st.matched_runs is None else st.matched_runs
    for mi, mode in enumerate(st.modes):
        tasks.append(("model", mode, 0, (st.ukf_steps,)))
        tasks.append(("matched", mode, 0, (n_matched, st.matched_steps, mi)))
        rng = np.random.default_rng([st.calibration_seed, mi])
        truths = rng.uniform(0.0, 1.0, st.calibration_runs)
        runs = [(-1, st.belief_w_hr, st.trace_seed, True)]
        runs += [(i, float(w), 1000 + i, False) for i, w in enumerate(truths)]
        for c0 in range(0, len(runs), st.chunk):
            tasks.append(("calibration", mode, c0, (runs[c0:c0 + st.chunk],)))
        seeds = list(range(st.seeds))
        for c0 in range(0, len(seeds), st.chunk):
            tasks.append(("consistency", mode, c0, (seeds[c0:c0 + st.chunk], st.w_hr, st.w_ar,
                                                    st.trace_seed)))
    order = {"calibration": 0, "model": 1, "consistency": 2, "matched": 3}
    return sorted(tasks, key=lambda t: order[t[0]])


def execute_tasks(cfg: Config, st: EstimationSettings, progress: bool = False
                  ) -> Iterator[tuple[str, str, Any, Any]]:
    """Run :func:`plan_tasks` on the sweep engine's backend, yielding results as they end."""
    import joblib

    from ..util.parallel import execute

    tasks = plan_tasks(cfg, st)
    values = dict(cfg.values)
    calls = (joblib.delayed(run_task)(k, values, m, key, a) for k, m, key, a in tasks)
    import sys

    from tqdm import tqdm

    with tqdm(total=len(tasks), unit="run", file=sys.stderr, disable=not progress,
              desc="estimation", leave=False) as bar:
        for res in execute(calls, st.backend, st.n_jobs, st.scheduler, None, len(tasks)):
            bar.update(1)
            yield res
