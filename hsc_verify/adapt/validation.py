"""Greedy validation of a training's actor on fixed cases, and the actor's decision.

:func:`evaluate_greedy` runs the learning curve's validation cases
(:data:`VALIDATION_CASES`) with the actor's noiseless output, or the
clairvoyant reference (w_AR = w_HR) they are compared with; :func:`decide`
turns the actor's output into the weight w_AR, in validation as in training
(:mod:`hsc_verify.adapt.train`). Over a population (``train --population``),
:func:`evaluate_population` runs the greedy actor on drivers of the
population's validation split and compares each with its hindsight switch
(drivers.md), computed once by :func:`hindsight_values`; its score
(:func:`validation_score`) is avoidable collisions first, then the
geometric mean of the ratios.
"""

from __future__ import annotations

from functools import partial
from typing import Any

import numpy as np

from ..config import Config
from ..params import MODES
from ..scenario.population import DriverDraw
from .ddpg import DDPGAgent
from .env import AdaptationEnv

__all__ = ["VALIDATION_CASES", "decide", "evaluate_greedy", "evaluate_population",
           "hindsight_values", "validation_score"]

#: Greedy-policy validation cases of the learning curve: (mode, w_HR, w_AR0),
#: humans from the training support whose own path clears the obstacle, the
#: automation starting on the opposite side; none is an evaluation case (those
#: use w_HR = 0.2, 0.8 and held-out humans).
VALIDATION_CASES: tuple[tuple[str, float, float], ...] = tuple(
    (m, w, round(1.0 - w, 10)) for m in MODES for w in (0.1, 0.15, 0.85, 0.9))


def decide(env: AdaptationEnv, agent: DDPGAgent, obs: np.ndarray,
            noise: float = 0.0) -> tuple[float, float]:
    """(a, w_AR): the actor's output (plus exploration noise, clipped) and its weight.

    The ``belief_residual`` map reads the belief the observation summarises
    (:attr:`AdaptationEnv.estimate`, in float64); ``robust_residual`` reads
    robust's weight and the model confidence (:attr:`AdaptationEnv.robust_w`).
    """
    amap = agent.s.action_map
    a = amap.clip(agent.act(obs) + noise)
    est = env.estimate
    if not amap.residual or est is None:
        return a, a
    return a, amap.w_AR(a, est.mean, est.std, env.robust_w, est.confidence)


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
            w = decide(env, agent, obs)[1] if agent is not None else w_hr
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


def hindsight_values(cfg: Config, draws: tuple[DriverDraw, ...]) -> list[float | None]:
    """The hindsight switch's ∫|τ_T| dt of each drawn driver (None: not ranked, no
    collision-free candidate); 22 runs per driver (drivers.md)."""
    from ..sim.families import drawn_driver
    from .switch import hindsight_switch

    out: list[float | None] = []
    for d in draws:
        _, setup, solver, driver = drawn_driver(cfg.values, d.keys, d.mode)
        run_with = partial(_switch_run, setup, d, solver, driver)
        out.append(hindsight_switch(run_with, d.w_HR).value)
    return out


def _switch_run(setup: Any, d: DriverDraw, solver: Any, driver: Any, policy: Any) -> Any:
    """One switch run of :func:`hindsight_values` against a drawn driver."""
    from ..sim import run

    return run(setup, d.w_HR, d.w_AR0, solver, "linear", certify=False, policy=policy,
               driver=driver)


def evaluate_population(env: AdaptationEnv, agent: DDPGAgent | None,
                        draws: tuple[DriverDraw, ...], hindsight: list[float | None]
                        ) -> dict[str, Any]:
    """The greedy actor (None: the ``robust`` policy alone, a = 0; ``env`` must then
    observe robust, format 3) against
    drawn drivers: mean return, collisions, avoidable collisions (a collision on a ranked
    driver), and each ranked driver's ∫|τ_T| dt over its hindsight switch's, with the
    geometric mean and the maximum (under the keys the model-driver validation uses)."""
    if agent is None and env.robust is None:
        raise ValueError("the robust reference needs an environment that runs robust "
                         "(adapt.observation = 'robust')")
    rets, cols, avoid, taus, ratios, errs = [], 0, 0, [], [], []
    for d, h in zip(draws, hindsight, strict=True):
        obs, _ = env.reset(options={"driver": d})
        ret, done, info, ws = 0.0, False, {}, []
        while not done:
            w = decide(env, agent, obs)[1] if agent is not None else env.robust_w
            obs, r, done, _, info = env.step(np.array([w]))
            ws.append(info["w_AR"])
            ret += r
        m = info["metrics"]
        rets.append(ret)
        cols += int(m["collision"])
        avoid += int(bool(m["collision"]) and h is not None)
        tau = float(m["int_abs_tau_t"])
        taus.append(tau)
        errs.append(float(np.mean(np.abs(np.array(ws[:11]) - d.w_HR))))
        if h is not None:
            ratios.append(tau / h)
    r = np.asarray(ratios, dtype=float)
    return {"mean_return": float(np.mean(rets)), "collisions": cols,
            "avoidable_collisions": avoid, "mean_abs_w_err": float(np.mean(errs)),
            "returns": [float(v) for v in rets], "int_abs_tau_t": taus,
            "ratio_to_hindsight": [float(v) for v in r],
            "geomean_ratio": float(np.exp(np.mean(np.log(r)))) if r.size else float("nan"),
            "max_ratio": float(r.max()) if r.size else float("nan")}


def validation_score(ev: dict[str, Any]) -> tuple[int, float]:
    """(avoidable collisions, geometric-mean ratio): smaller is better, in that order (no
    ranked driver, a NaN ratio, counts as the worst ratio)."""
    r = float(ev["geomean_ratio"])
    return int(ev.get("avoidable_collisions", ev["collisions"])), r if np.isfinite(r) else np.inf
