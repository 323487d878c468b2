"""Greedy validation of a training's actor on fixed cases, and the actor's decision.

:func:`evaluate_greedy` runs the learning curve's validation cases
(:data:`VALIDATION_CASES`) with the actor's noiseless output, or the
clairvoyant reference (w_AR = w_HR) they are compared with; :func:`decide`
turns the actor's output into the weight w_AR, in validation as in training
(:mod:`hsc_verify.adapt.train`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..params import MODES
from .ddpg import DDPGAgent
from .env import AdaptationEnv

__all__ = ["VALIDATION_CASES", "decide", "evaluate_greedy"]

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
