"""The user-facing conveniences re-exported by :mod:`hsc_verify`.

:func:`simulate` builds a mode's model and runs once, with the solver, plant
and policy given by name (as on the command line) or as objects, and the
automation's observer built when ``estimation.enabled``. It sits above
``adapt/`` and ``estimate/`` so that a policy can be named and the observer
built; the engine's own :func:`hsc_verify.sim.simulate` takes objects only.
"""

from __future__ import annotations

from typing import Any

from .adapt.policies import make_policy, with_belief
from .config import Config
from .estimate.observer import make_observer
from .sim import RunResult, Setup, run
from .solvers import AbstractNashSolver, make_solver, paper_accept

__all__ = ["simulate"]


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
        A name of :data:`hsc_verify.solvers.SOLVERS` or a solver object. By
        name, ``ibr`` runs the paper's fixed-sweep procedure (its iteration
        limit accepted, as on the command line).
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
        accept = paper_accept(solver)
        solver = make_solver(solver, cfg)
    if isinstance(policy, str):
        policy = None if policy == "fixed" else make_policy(policy, cfg, checkpoint)
    setup = Setup.build(cfg, mode)
    return run(setup, w_hr, w_ar, solver, plant, certify, with_belief(policy, cfg),
               accept=accept, observer=make_observer(setup, cfg, seed))
