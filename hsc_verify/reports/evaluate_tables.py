"""The tables and claims of ``hsc-verify evaluate`` (adaptation.md, "Evaluation").

From the rows of :mod:`hsc_verify.reports.evaluate` (one per run) this module
builds, with no simulation of its own:

- the standard set's noise-off table (:func:`standard_table`): per case and
  column (policy, automation_game) the collision, the clearance, ∫|τ_T| dt
  and its ratio to the clairvoyant reference of the same case and game; per
  column the geometric mean and the maximum of the ratio over the ranked
  cases;
- the noise-on table (:func:`noise_table`): the same as means over the seeds
  with 95 % t-intervals; the ratio of a run is taken to the clairvoyant run
  with the *same seed* (paired), then averaged; per column the geometric
  mean over the ranked cases is computed per seed index j (the j-th seed of
  every case: G_j = geomean over cases of ratio(case, seed j)) and reported
  as the mean of G_j with its t-interval; the maximum is the largest
  case-mean ratio;
- the paper's claims about the learned policy (:func:`paper_claims`), each
  with its verdict and its numbers (the claims with bounds are in
  :mod:`hsc_verify.reports.evaluate_claims`).

The helpers :func:`ratio`, :func:`geomean` and :func:`t_interval` are the only
arithmetic; the tests check them against hand-computed values.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..params import MODES
from ..studies.evaluation import EvalRow

__all__ = [
    "column_key",
    "column_label",
    "geomean",
    "noise_table",
    "paper_claims",
    "ratio",
    "standard_table",
    "t_interval",
]

#: Confidence level of the intervals over seeds.
LEVEL = 0.95


# ------------------------------------------------------------------ helpers
def ratio(value: float, reference: float) -> float:
    """value / reference (inf for a zero reference and a positive value, NaN for 0/0)."""
    if reference == 0.0:
        return math.nan if value == 0.0 else math.inf
    return float(value) / float(reference)


def geomean(values: Sequence[float]) -> float:
    """Geometric mean of positive numbers, exp(mean(log v)) (NaN for none)."""
    v = np.asarray(values, dtype=float)
    if v.size == 0:
        return math.nan
    with np.errstate(divide="ignore"):
        return float(np.exp(np.mean(np.log(v))))


def t_interval(values: Sequence[float], level: float = LEVEL) -> tuple[float, float, float]:
    """Mean and two-sided Student-t confidence interval of the mean.

    mean ± t_{(1+level)/2, n-1} s / sqrt(n), s the sample standard deviation
    (ddof = 1). With one value the interval is (NaN, NaN).

    Returns
    -------
    (mean, lo, hi)
    """
    from scipy import stats

    v = np.asarray(values, dtype=float)
    n = v.size
    if n == 0:
        return math.nan, math.nan, math.nan
    m = float(np.mean(v))
    if n < 2:
        return m, math.nan, math.nan
    half = float(stats.t.ppf(0.5 + level / 2, n - 1) * np.std(v, ddof=1) / math.sqrt(n))
    return m, m - half, m + half


def column_key(policy: str, game: str) -> str:
    """The key of a column in the JSON: ``policy|game``."""
    return f"{policy}|{game}"


def column_label(policy: str, game: str, labels: Mapping[str, str]) -> str:
    """A column's name in tables and figures (the clairvoyant's full label)."""
    name = "agreement (w_AR = w_HR from the start)" if policy == "agreement" \
        else labels.get(policy, policy)
    return name + (", belief game" if game == "belief" else "")


def _reference(policy: str, game: str, columns: Sequence[tuple[str, str]]) -> str:
    """The clairvoyant column a column is compared with (same game when it is run)."""
    return column_key("clairvoyant", game if ("clairvoyant", game) in columns else "true")


def _ranked(w_hr: float, unranked: Sequence[float]) -> bool:
    return not any(math.isclose(w_hr, u, abs_tol=1e-12) for u in unranked)


def _cases(rows: Sequence[EvalRow]) -> list[tuple[str, float, float]]:
    seen: dict[tuple[str, float, float], None] = {}
    for r in rows:
        if r.policy != "agreement":
            seen[(r.mode, r.w_hr, r.w_ar0)] = None
    return list(seen)


def _index(rows: Sequence[EvalRow]) -> dict[tuple[Any, ...], EvalRow]:
    """(mode, w_HR, column key, seed) -> row (the agreement row under its case's w_AR0)."""
    return {(r.mode, r.w_hr, column_key(r.policy, r.game), r.seed): r
            for r in rows}


# ------------------------------------------------------------------- tables
def standard_table(rows: Sequence[EvalRow], columns: Sequence[tuple[str, str]],
                   unranked: Sequence[float]) -> dict[str, Any]:
    """The noise-off table of the standard set and its per-column summary.

    Parameters
    ----------
    rows
        One row per run (keys ``mode, w_hr, w_ar0, policy, game, collision,
        min_clearance, int_abs_tau_t``), every column of every case.
    columns
        (policy, game) of the columns; the clairvoyant ones are the references.
    unranked
        w_HR of the cases reported but not ranked.

    Returns
    -------
    dict
        ``table``: per case {mode, w_hr, w_ar0, ranked, cells: {column key:
        {collision, min_clearance, int_abs_tau_t, ratio}}}; ``summary``: per
        column {geomean_ratio, max_ratio, max_case, n_ranked, collisions,
        collisions_where_agreement_does_not}.
    """
    idx = _index(rows)
    table = []
    for mode, w_hr, w_ar0 in _cases(rows):
        cells: dict[str, Any] = {}
        for p, g in columns:
            r = idx[(mode, w_hr, column_key(p, g), None)]
            ref = idx[(mode, w_hr, _reference(p, g, columns), None)]
            cells[column_key(p, g)] = {
                "collision": bool(r.collision), "min_clearance": r.min_clearance,
                "int_abs_tau_t": r.int_abs_tau_t,
                "ratio": ratio(r.int_abs_tau_t, ref.int_abs_tau_t)}
        table.append({"mode": mode, "w_hr": w_hr, "w_ar0": w_ar0,
                      "ranked": _ranked(w_hr, unranked), "cells": cells})
    summary = {}
    for p, g in columns:
        ck = column_key(p, g)
        ranked = [c for c in table if c["ranked"]]
        rs = [c["cells"][ck]["ratio"] for c in ranked]
        worst = max(ranked, key=lambda c: c["cells"][ck]["ratio"]) if ranked else None
        agree = column_key("agreement", "true")
        extra = [[c["mode"], c["w_hr"]] for c in table if c["cells"][ck]["collision"]
                 and agree in c["cells"] and not c["cells"][agree]["collision"]]
        summary[ck] = {"geomean_ratio": geomean(rs), "max_ratio": max(rs) if rs else math.nan,
                       "max_case": None if worst is None else [worst["mode"], worst["w_hr"]],
                       "n_ranked": len(rs),
                       "collisions": sum(c["cells"][ck]["collision"] for c in table),
                       "collisions_where_agreement_does_not": extra}
    return {"table": table, "summary": summary}


def _stats(v: Sequence[float]) -> dict[str, float]:
    m, lo, hi = t_interval(v)
    return {"mean": m, "lo": lo, "hi": hi}


def noise_table(rows: Sequence[EvalRow], columns: Sequence[tuple[str, str]],
                unranked: Sequence[float]) -> dict[str, Any]:
    """The noise-on table: means over seeds with 95 % t-intervals, paired ratios.

    Parameters
    ----------
    rows
        One row per run with its ``seed``; every column of every case has
        the same seeds.
    columns, unranked
        As in :func:`standard_table`.

    Returns
    -------
    dict
        ``table``: per case {mode, w_hr, w_ar0, ranked, seeds, cells: {column
        key: {int_abs_tau_t, ratio, min_clearance: {mean, lo, hi}, ratios
        (per seed), collisions (count), n}}}; ``summary``: per column
        {geomean_ratio: {mean, lo, hi} of the per-seed-index geometric means
        G_j, geomean_per_seed: [G_j], max_ratio (the largest case-mean
        ratio), max_case, collisions, collisions_where_agreement_does_not
        ([mode, w_HR, seed] of each)}.
    """
    idx = _index(rows)
    table = []
    for mode, w_hr, w_ar0 in _cases(rows):
        seeds = list(dict.fromkeys(r.seed for r in rows
                                   if r.mode == mode and r.w_hr == w_hr))
        cells: dict[str, Any] = {}
        for p, g in columns:
            ck = column_key(p, g)
            rr = [idx[(mode, w_hr, ck, s)] for s in seeds]
            ref = [idx[(mode, w_hr, _reference(p, g, columns), s)] for s in seeds]
            rat = [ratio(a.int_abs_tau_t, b.int_abs_tau_t) for a, b in
                   zip(rr, ref, strict=True)]
            cells[ck] = {"int_abs_tau_t": _stats([r.int_abs_tau_t for r in rr]),
                         "ratio": _stats(rat), "ratios": rat,
                         "min_clearance": _stats([r.min_clearance for r in rr]),
                         "collisions": sum(bool(r.collision) for r in rr),
                         "collided_seeds": [s for s, r in zip(seeds, rr, strict=True)
                                            if r.collision], "n": len(rr)}
        table.append({"mode": mode, "w_hr": w_hr, "w_ar0": w_ar0, "seeds": seeds,
                      "ranked": _ranked(w_hr, unranked), "cells": cells})
    summary = {}
    agree = column_key("agreement", "true")
    for p, g in columns:
        ck = column_key(p, g)
        ranked = [c for c in table if c["ranked"]]
        n = min((len(c["seeds"]) for c in ranked), default=0)
        per_seed = [geomean([c["cells"][ck]["ratios"][j] for c in ranked]) for j in range(n)]
        worst = max(ranked, key=lambda c: c["cells"][ck]["ratio"]["mean"]) if ranked else None
        extra = []
        for c in table:
            if agree in c["cells"]:
                ag = set(c["cells"][agree]["collided_seeds"])
                extra += [[c["mode"], c["w_hr"], s] for s in c["cells"][ck]["collided_seeds"]
                          if s not in ag]
        summary[ck] = {"geomean_ratio": _stats(per_seed), "geomean_per_seed": per_seed,
                       "max_ratio": (worst["cells"][ck]["ratio"]["mean"] if worst
                                     else math.nan),
                       "max_case": None if worst is None else [worst["mode"], worst["w_hr"]],
                       "n_ranked": len(ranked), "n_seeds": n,
                       "collisions": sum(c["cells"][ck]["collisions"] for c in table),
                       "collisions_where_agreement_does_not": extra}
    return {"table": table, "summary": summary}


# ------------------------------------------------------------------- claims
def _get(rows: Sequence[EvalRow], group: str, mode: str, policy: str,
         w_hr: float | None = None) -> EvalRow:
    for r in rows:
        if r.group == group and r.mode == mode and r.policy == policy and (
                w_hr is None or r.w_hr == w_hr):
            return r
    raise KeyError((group, mode, policy, w_hr))


def paper_claims(rows: Sequence[EvalRow]) -> list[dict[str, Any]]:
    """The paper's claims about the learned policy, each with a verdict and its numbers."""
    claims: list[dict[str, Any]] = []
    pols = ("fixed", "rule", "ddpg", "agreement")

    def add(cid: str, text: str, ok: bool, numbers: dict[str, Any]) -> None:
        claims.append({"id": cid, "claim": text, "holds": bool(ok), "numbers": numbers})

    for group, label in (("fig10", "Fig. 10 cases (w_HR = 0.2, w_AR0 = 0.8)"),
                         ("mirrored", "mirrored cases (w_HR = 0.8, w_AR0 = 0.2)")):
        cols = {m: _get(rows, group, m, "ddpg").collision for m in MODES}
        clr = {m: _get(rows, group, m, "ddpg").min_clearance for m in MODES}
        add(f"{group}.no_collision", f"{label}: the learned policy never collides",
            not any(cols.values()), {"collision": cols, "min_clearance": clr})
        for mode in ("neutral", "active_safety"):
            v = {p: _get(rows, group, mode, p).int_abs_tau_t for p in pols}
            add(f"{group}.{mode}.int_abs_tau", f"{label}, {mode}: the learned policy has a "
                "lower integral of abs(tau_T) dt than fixed and rule",
                v["ddpg"] < v["fixed"] and v["ddpg"] < v["rule"],
                {"int_abs_tau_t": v, "ddpg / min(fixed, rule)": v["ddpg"] / min(v["fixed"],
                                                                              v["rule"])})
        v = {p: _get(rows, group, "assistive", p).rms_lat_err_human for p in pols}
        nums: dict[str, Any] = {"rms_lat_err_human": v, "ddpg - rule [m]": v["ddpg"] - v["rule"]}
        if abs(v["ddpg"] - v["rule"]) < 1e-3:
            nums["note"] = "margin below 1 mm: a tie in practice"
        add(f"{group}.assistive.rms_lat_err", f"{label}, assistive: the learned policy has a "
            "lower RMS lateral error to the human's path than rule", v["ddpg"] < v["rule"], nums)
    mir = [c for c in claims if c["id"].startswith("mirrored.")]
    add("mirrored.all", "the learned policy handles the mirrored cases (every claim above "
        "holds for them too)", all(c["holds"] for c in mir), {c["id"]: c["holds"] for c in mir})
    ho = [r for r in rows if r.group == "held_out"]
    ddpg_cols = [(r.mode, r.w_hr) for r in ho if r.policy == "ddpg" and r.collision]
    agree_cols = [(r.mode, r.w_hr) for r in ho
                  if r.policy == "agreement" and r.collision]
    add("held_out.no_collision_beyond_agreement", "held-out humans: the learned policy "
        "collides only where agreement collides too (the human's own path hits the obstacle)",
        set(ddpg_cols) <= set(agree_cols),
        {"ddpg_collisions": [list(c) for c in ddpg_cols],
         "agreement_collisions": [list(c) for c in agree_cols]})
    tau_cases = [(r.mode, r.w_hr) for r in ho if r.policy == "ddpg"
                 and r.mode in ("neutral", "active_safety")]
    worse = []
    for mode, w in tau_cases:
        v = {p: _get(rows, "held_out", mode, p, w).int_abs_tau_t for p in pols[:3]}
        if not (v["ddpg"] < v["fixed"] and v["ddpg"] < v["rule"]):
            worse.append([mode, w, v])
    add("held_out.int_abs_tau", "held-out humans, neutral and active_safety: the learned "
        "policy has a lower integral of abs(tau_T) dt than fixed and rule in every case",
        not worse, {"cases": len(tau_cases), "failing": worse})
    return claims
