"""The user-facing conveniences re-exported by :mod:`hsc_verify`.

:func:`simulate` builds a mode's model and runs once, with the solver, plant
and policy given by name (as on the command line) or as objects, and the
automation's observer built when ``estimation.enabled``. It sits above
``adapt/`` and ``estimate/`` so that a policy can be named and the observer
built; the engine's own :func:`hsc_verify.sim.simulate` takes objects only.

:func:`simulate_json` is the one place that builds the object of
``hsc-verify simulate --json`` (interface.md); the command line and the
explorer's ``/api/simulate`` (:mod:`hsc_verify.explore`) both call it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from .adapt.policies import make_policy, with_belief
from .config import Config
from .estimate.observer import make_observer
from .params import Weights
from .sim import PlantKind, RunResult, Setup, finite_or_none, run
from .sim.families import make_driver
from .solvers.base import AbstractNashSolver
from .solvers.registry import make_solver, paper_accept

__all__ = ["PLANTS", "simulate", "simulate_json"]

#: The plants of ``simulate --plant``.
PLANTS: tuple[str, ...] = tuple(p.value for p in PlantKind)


def simulate(cfg: Config, mode: str, w_hr: float, w_ar: float,
             solver: str | AbstractNashSolver = "exact", plant: str = "linear",
             policy: str | Any | None = None, certify: bool = True,
             checkpoint: str | None = None, seed: int | None = None) -> RunResult:
    """One closed-loop run of the obstacle scenario.

    Parameters
    ----------
    cfg
        A validated configuration (:func:`hsc_verify.load_config`).
    mode
        ``assistive``, ``neutral`` or ``active_safety``.
    w_hr, w_ar
        The human's weight on the right path and the automation's (initial)
        one, in [0, 1] (w_L = 1 - w_R).
    solver
        A name of :func:`hsc_verify.solvers.registry.solver_names` for
        ``cfg``'s prediction model, or a solver object. By name, ``ibr``
        runs the paper's fixed-sweep procedure (its iteration limit
        accepted, as on the command line).
    plant
        ``linear`` (exact ZOH) or ``nonlinear`` (CasADi/CVODES simulator).
    policy
        None or ``fixed`` (no adaptation), another policy name of
        :func:`hsc_verify.make_policy`, or a policy object. In the ``belief``
        game a policy without an intent filter of its own runs with one
        beside it (:func:`~hsc_verify.adapt.policies.with_belief`).
    certify
        Compute every update's KKT residual and Nash gap.
    checkpoint
        DDPG checkpoint directory for ``policy="ddpg"`` (default: the committed one).
    seed
        Sensor-noise seed overriding ``sensors.seed`` (``estimation.enabled`` only).

    Returns
    -------
    RunResult
        Time histories (time-major) and the metrics of game.md and adaptation.md;
        with ``estimation.enabled`` also the observer's estimates, NEES and NIS.
        A policy's decisions (for ``infer`` each one's
        :class:`~hsc_verify.estimate.intent.IntentEstimate` as
        ``decision.estimate``) are in ``RunResult.decisions``.
    """
    accept = None
    if isinstance(solver, str):
        accept = paper_accept(solver, cfg)
        solver = make_solver(solver, cfg)
    if isinstance(policy, str):
        policy = None if policy == "fixed" else make_policy(policy, cfg, checkpoint)
    setup = Setup.build(cfg, mode)
    return run(setup, w_hr, w_ar, solver, plant, certify, with_belief(policy, cfg),
               accept=accept, observer=make_observer(setup, cfg, seed),
               driver=make_driver(setup, solver, plant))


def simulate_json(cfg: Config, mode: str, w_hr: float | None = None, w_ar: float | None = None,
                  solver: str = "exact", plant: str = "linear", policy: str | None = None,
                  checkpoint: str | None = None, seed: int | None = None, *,
                  setup: Setup | None = None, policy_object: Any = None,
                  progress: Callable[[int, int], None] | None = None
                  ) -> tuple[dict[str, Any], RunResult]:
    """One run as ``hsc-verify simulate`` makes it, and the object of its ``--json``.

    Parameters
    ----------
    cfg
        A validated configuration.
    mode
        The interaction mode.
    w_hr, w_ar
        The human's weight on the right path and the automation's (initial)
        one, in [0, 1]; None takes ``human.w_R``/``human.w_L`` and
        ``automation.w_R`` from ``cfg`` (as without ``--w-hr``/``--w-ar``).
    solver
        A name of :func:`~hsc_verify.solvers.registry.solver_names` (``ibr``
        runs the paper's fixed-sweep procedure).
    plant
        ``linear`` or ``nonlinear``.
    policy
        A policy name (None: ``adapt.policy``).
    checkpoint
        DDPG checkpoint directory for ``policy="ddpg"`` (default: the committed one).
    seed
        Sensor-noise seed overriding ``sensors.seed`` (``estimation.enabled`` only).
    setup
        The mode's model built from ``cfg`` (:meth:`Setup.build`), to reuse
        its cached weighted games across runs; default built here.
    policy_object
        The policy of name ``policy`` already built by
        :func:`~hsc_verify.adapt.policies.make_policy` with ``cfg`` and
        ``checkpoint`` (a cache's; it is reset at the start of the run);
        default built here.
    progress
        Called as ``progress(done, total)`` after each update.

    Returns
    -------
    out : dict
        The object of ``simulate --json``: the run's names and weights, the
        metrics of :func:`hsc_verify.sim.result.metrics` (with the
        certificate: ``certified``, ``max_nash_gap``, ``max_kkt_residual``),
        the estimation settings and, for policies with an intent filter, its
        estimate; non-finite numbers are None.
    result : RunResult
        The run.

    Raises
    ------
    ConfigError
        A bad name (solver, plant, policy) or checkpoint.
    SolverError
        An update's solve failed.
    """
    policy_name = policy or cfg["adapt.policy"]
    pol = None
    if policy_name != "fixed":
        pol = (make_policy(policy_name, cfg, checkpoint) if policy_object is None
               else policy_object)
    setup = Setup.build(cfg, mode) if setup is None else setup
    observer = None
    if cfg["estimation.enabled"]:
        observer = make_observer(setup, cfg, seed)
        pol = with_belief(pol, cfg)  # the belief game needs the intent filter
    w_H = (Weights(cfg["human.w_R"], cfg["human.w_L"], cfg["human.w_theta"])
           if w_hr is None else setup.human(w_hr))
    w_ar = cfg["automation.w_R"] if w_ar is None else w_ar
    solver_obj = make_solver(solver, cfg)
    r = run(setup, w_H, w_ar, solver_obj, plant, policy=pol, progress=progress,
            accept=paper_accept(solver, cfg), observer=observer,
            driver=make_driver(setup, solver_obj, plant))
    out: dict[str, Any] = {"mode": mode, "w_hr": w_H.w_R, "w_ar": float(w_ar),
                           "solver": solver, "plant": plant, "policy": policy_name,
                           "driver": cfg["driver.model"]}
    label = getattr(pol, "label", None)
    if label:
        out["policy_label"] = label
    enabled = bool(cfg["estimation.enabled"])
    out["estimation"] = enabled
    if enabled:
        out["automation_game"] = cfg["estimation.automation_game"]
        out["sensor_noise"] = bool(cfg["sensors.noise"])
        out["sensor_seed"] = cfg["sensors.seed"] if seed is None else seed
    out.update({k: finite_or_none(v) for k, v in r.metrics.items()})
    est = getattr(pol, "estimate", None)  # the intent filter's (infer, belief tracker)
    if policy_name == "infer" or est is not None:
        point = None if est is None else est.point(pol.settings.point)
        out["w_hr_estimate"] = finite_or_none(None if point is None else float(point))
        out["w_hr_interval"] = (None if est is None else
                                [finite_or_none(float(v)) for v in est.interval])
        out["nis"] = None if est is None else finite_or_none(float(est.nis))
        if est is not None and est.confidence is not None:  # estimation.confidence
            out["model_confidence"] = finite_or_none(float(est.confidence))
    return out, r
