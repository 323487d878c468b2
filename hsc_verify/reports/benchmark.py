"""``hsc-verify benchmark``: timings measured in one process, printed as JSON.

Per update: the fast exact solver, a fresh Clarabel solve of the potential QP,
one IBR sweep, one C/GMRES update; per whole default run (linear plant, 450
bounded updates, 4,500 plant steps, the mode's model already built) with each
solver. Per whole run with an adaptation policy (exact solver, no
certificates, decisions every ``adapt.hold_steps``): ``fixed`` against
``infer`` (the intent filter's replay of every window for all hypotheses, its
window model already built), with their ratio (target <= 10). Medians over
repeats, with ratios. Machines here are noisy: compare figures from one run
only.
"""

from __future__ import annotations

import json
import platform
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..config import Config
from ..sim import Setup, run, run_update_data
from ..solvers import ClarabelSolver, ExactSolver, IBRSolver, make_solver, paper_accept
from ..solvers.clarabel_qp import ClarabelStats
from ..solvers.ibr import IBRSettings

__all__ = ["run_benchmark"]


def _median_time(fn, repeat: int) -> tuple[float, list[float]]:
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts)), ts


def policy_runs(cfg: Config, setup: Setup, w_hr: float, w_ar: float, repeat: int
                ) -> tuple[dict[str, float], dict[str, float]]:
    """Median seconds of a whole run with the ``fixed`` and with the ``infer`` policy.

    Exact solver, no certificates, estimation off (infer then filters the
    exact tau_T). *warm*: on the same built model, each policy built once and
    run once untimed first (its window model and the weighted games of the
    weights it chooses are then cached, as the solver's factorisations are
    for the other runs); *cold*: a fresh model and policy for every timed run
    (every cache empty: model, weighted games, window model).

    Returns
    -------
    (warm, cold)
        {policy name: median seconds}.
    """
    from ..adapt.policies import make_policy

    warm: dict[str, float] = {}
    cold: dict[str, float] = {}
    for name in ("fixed", "infer"):
        pol = make_policy(name, cfg)
        run(setup, w_hr, w_ar, make_solver("exact", cfg), certify=False, policy=pol)
        warm[name], _ = _median_time(
            lambda p=pol: run(setup, w_hr, w_ar, make_solver("exact", cfg), certify=False,
                              policy=p), repeat)
        cold[name], _ = _median_time(
            lambda n=name: run(Setup.build(cfg, setup.mode), w_hr, w_ar,
                               make_solver("exact", cfg), certify=False,
                               policy=make_policy(n, cfg)), repeat)
    return warm, cold


def run_benchmark(cfg: Config, repeat: int = 7, out: str | None = None,
                  mode: str = "neutral", w_hr: float = 0.2, w_ar: float = 0.8) -> int:
    """Measure and print the JSON; return 0."""
    setup = Setup.build(cfg, mode)
    res: dict[str, Any] = {"case": {"mode": mode, "w_hr": w_hr, "w_ar": w_ar},
                           "repeat": repeat, "python": platform.python_version(),
                           "numpy": np.__version__}
    # warm the mode's caches (weighted game, factorisations) once, as a built model
    ref = run(setup, w_hr, w_ar, make_solver("exact", cfg))
    runs: dict[str, float] = {}
    for name, certify in (("exact", False), ("exact_certified", True)):
        runs[name], _ = _median_time(
            lambda c=certify: run(setup, w_hr, w_ar, make_solver("exact", cfg), certify=c),
            repeat)
    for name in ("clarabel", "cgmres", "ibr"):
        rr = max(1, repeat // 3) if name != "cgmres" else repeat
        runs[name], _ = _median_time(
            lambda n=name: run(setup, w_hr, w_ar, make_solver(n, cfg), certify=False,
                               accept=paper_accept(n)), rr)
    res["run_s"] = runs
    res["run_ratio_clarabel_over_exact"] = runs["clarabel"] / runs["exact"]
    warm, cold = policy_runs(cfg, setup, w_hr, w_ar, repeat)
    res["policy_run_s"] = warm
    res["run_ratio_infer_over_fixed"] = warm["infer"] / warm["fixed"]
    res["policy_run_cold_s"] = cold
    res["run_ratio_infer_over_fixed_cold"] = cold["infer"] / cold["fixed"]
    # per-update timings along the reference trajectory's updates
    wg = setup.weighted(setup.human(w_hr), setup.automation(w_ar))
    upd = run_update_data(setup, ref, 5)
    per: dict[str, float] = {}

    inner: list[float] = []

    def per_update(solver, warm: bool) -> float:
        ts = []
        solver.reset()
        for d in upd:
            if not warm:
                solver.reset()
            t0 = time.perf_counter()
            r = solver.solve(wg, d)
            ts.append(time.perf_counter() - t0)
            if isinstance(r.stats, ClarabelStats):
                inner.append(r.stats.clarabel_solve_time)
        return float(np.median(ts))

    per["exact_warm"] = per_update(ExactSolver(), True)
    per["exact_cold"] = per_update(ExactSolver(), False)
    per["clarabel"] = per_update(ClarabelSolver(), False)
    per["clarabel_internal_solve_time"] = float(np.median(inner))
    ibr1 = IBRSolver(IBRSettings(max_iter=1, tol=cfg["ibr.tol"]))
    per["ibr_one_sweep"] = per_update(ibr1, True)
    # C/GMRES along its own closed loop (its warm start is its previous update)
    cg = run(setup, w_hr, w_ar, make_solver("cgmres", cfg), certify=False)
    per["cgmres"] = float(np.median(cg.solve_time[1:]))
    res["update_s"] = per
    res["update_ratio_cgmres_over_clarabel"] = per["cgmres"] / per["clarabel"]
    res["update_ratio_cgmres_over_clarabel_internal"] = (
        per["cgmres"] / per["clarabel_internal_solve_time"])
    res["update_ratio_clarabel_over_exact"] = per["clarabel"] / per["exact_warm"]
    res["targets"] = {
        "exact_run_le_20ms": runs["exact"] <= 0.020,
        "exact_run_15x_faster_than_clarabel": runs["clarabel"] / runs["exact"] >= 15,
        "cgmres_update_le_200us": per["cgmres"] <= 200e-6,
        "cgmres_le_0.3_clarabel": per["cgmres"] <= 0.3 * per["clarabel"],
        "cgmres_le_0.3_clarabel_internal":
            per["cgmres"] <= 0.3 * per["clarabel_internal_solve_time"],
        "infer_run_le_10x_fixed": res["run_ratio_infer_over_fixed"] <= 10.0,
        "infer_run_le_10x_fixed_cold": res["run_ratio_infer_over_fixed_cold"] <= 10.0,
    }
    text = json.dumps(res, indent=1)
    sys.stdout.write(text + "\n")
    if out:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        Path(out).write_text(text)
    return 0
