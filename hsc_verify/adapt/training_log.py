"""A training's log: one entry per episode, the progress bar's numbers, ``training.json``.

The log (:func:`new_log`) holds per-episode lists (:func:`record_episode`),
the greedy validations and one entry per session; it is saved whole in the
resumable state (:mod:`hsc_verify.adapt.train_state`) and summarised in
blocks of 50 episodes, floats rounded, in ``training.json``
(:func:`compact_log`).
"""

from __future__ import annotations

import math
import os
import time
from typing import Any

import numpy as np

from .ddpg import DDPGSettings
from .validation import VALIDATION_CASES

__all__ = ["compact_log", "loadavg", "new_log", "postfix", "record_episode"]


def new_log() -> dict[str, Any]:
    return {"episode": {k: [] for k in ("return", "mode", "w_hr", "w_ar0", "collision",
                                        "final_w_AR", "critic_loss", "actor_loss", "wall_s")},
            "eval": [], "sessions": []}


def record_episode(e: dict[str, list[Any]], case: dict[str, Any], ret: float, m: dict[str, Any],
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


def postfix(e: dict[str, list[Any]], last_eval: dict[str, Any] | None) -> dict[str, Any]:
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


def loadavg() -> list[float] | None:
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except (OSError, AttributeError):
        return None


def compact_log(log: dict[str, Any], s: DDPGSettings, elapsed: float,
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
    out = {"settings": s.to_dict(), "training_s": elapsed, "episodes_done": n}
    if "validation_drivers" in log:  # over a population: drivers, their hindsight switch
        out.update({k: log.get(k) for k in ("yardstick", "validation_drivers", "hindsight",
                                             "robust_reference", "best")})
    else:
        out.update(validation_cases=[list(c) for c in VALIDATION_CASES],
                   agree_reference=log.get("agree_reference"))
    out.update(eval=log["eval"], blocks=blocks, sessions=log["sessions"])
    return rnd(out)
