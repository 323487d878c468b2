"""The solver benchmark: timings measured in one process, as a JSON-ready record.

Per update: the fast exact solver, a fresh Clarabel solve of the potential QP,
DAQP's dual active-set solve (warm: its workspace and last working set kept;
cold: a fresh workspace, i.e. a factorisation, per update), one IBR sweep, one
C/GMRES update; exact against DAQP also on every reference point of the
cross-check (all modes), with their ratio; per whole default run (linear plant, 450
bounded updates, 4,500 plant steps, the mode's model already built) with each
solver. Per whole run with an adaptation policy (exact solver, no
certificates, decisions every ``adapt.hold_steps``): ``fixed`` against
``infer`` (the intent filter's replay of every window for all hypotheses, its
window model already built), with their ratio (target <= 10). Medians over
repeats, with ratios. Machines here are noisy: compare figures from one run
only. ``hsc-verify benchmark`` prints them (:mod:`hsc_verify.reports.benchmark`).
"""

from __future__ import annotations

import platform
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from ..config import Config
from ..params import MODES
from ..sim import Setup, run, run_update_data
from ..solvers import (
    ClarabelSolver,
    DAQPSolver,
    DAQPStats,
    ExactSolver,
    IBRSolver,
    make_solver,
    paper_accept,
)
from ..solvers.clarabel_qp import ClarabelStats
from ..solvers.ibr import IBRSettings
from .crosscheck_game import REFERENCE_POINTS  # (timed in every mode)

__all__ = ["benchmark"]


def _per_update(solver, wg, upd, warm: bool, inner: dict[type, list[float]] | None = None
                ) -> float:
    """Median wall time of ``solver.solve`` over the updates ``upd`` (reset each one if cold).

    ``inner`` collects the solvers' own solve times by statistics type
    (Clarabel's and DAQP's).
    """
    ts = []
    solver.reset()
    for d in upd:
        if not warm:
            solver.reset()
        t0 = time.perf_counter()
        r = solver.solve(wg, d)
        ts.append(time.perf_counter() - t0)
        if inner is not None and isinstance(r.stats, ClarabelStats):
            inner.setdefault(ClarabelStats, []).append(r.stats.clarabel_solve_time)
        if inner is not None and isinstance(r.stats, DAQPStats):
            inner.setdefault(DAQPStats, []).append(r.stats.daqp_solve_time)
    return float(np.median(ts))


def exact_vs_daqp(cfg: Config, every: int = 5) -> list[dict[str, Any]]:
    """Per-update medians (µs) of exact and DAQP, warm and cold, on each reference point.

    For each mode and point of :data:`REFERENCE_POINTS`: the updates (every
    ``every``-th) of the exact closed loop, each solved by the warm-started
    exact solver, by DAQP warm (its workspace kept) and cold (a fresh workspace
    per update); with the ratio DAQP / exact of the warm medians.
    """
    rows = []
    for mode in MODES:
        setup = Setup.build(cfg, mode)
        for whr, war in REFERENCE_POINTS:
            ref = run(setup, whr, war, make_solver("exact", cfg), certify=False)
            wg = setup.weighted(setup.human(whr), setup.automation(war))
            upd = run_update_data(setup, ref, every)
            ex = _per_update(ExactSolver(), wg, upd, True)
            dw = _per_update(DAQPSolver(), wg, upd, True)
            dc = _per_update(DAQPSolver(), wg, upd, False)
            rows.append({"mode": mode, "w_hr": whr, "w_ar": war, "updates": len(upd),
                         "exact_warm_us": ex * 1e6, "daqp_warm_us": dw * 1e6,
                         "daqp_cold_us": dc * 1e6, "ratio_daqp_warm_over_exact": dw / ex,
                         "ratio_daqp_cold_over_exact": dc / ex})
    return rows


def _median_time(fn, repeat: int) -> tuple[float, list[float]]:
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts)), ts


def policy_runs(cfg: Config, setup: Setup, w_hr: float, w_ar: float, repeat: int
                ) -> tuple[dict[str, float], dict[str, float]]:
    """Median seconds of a whole run with the ``fixed``, ``infer`` and ``robust`` policies.

    Exact solver, no certificates, estimation off (infer then filters the
    exact tau_T). *warm*: on the same built model, each policy built once and
    run once untimed first (its window model and the weighted games of the
    weights it chooses are then cached, as the solver's factorisations are
    for the other runs); *cold*: a fresh model and policy for every timed run
    (every cache empty: model, weighted games, window model). The policies'
    runs are interleaved (fixed, infer, robust, fixed, ...), so that a slow
    spell of the machine falls on all three and not on one policy's ratio.

    Returns
    -------
    (warm, cold)
        {policy name: median seconds}.
    """
    from ..adapt.policies import make_policy

    names = ("fixed", "infer", "robust")
    pols = {name: make_policy(name, cfg) for name in names}
    for pol in pols.values():
        run(setup, w_hr, w_ar, make_solver("exact", cfg), certify=False, policy=pol)
    warm = _interleaved({n: lambda p=pols[n]: run(setup, w_hr, w_ar, make_solver("exact", cfg),
                                                    certify=False, policy=p)
                         for n in names}, repeat)
    cold = _interleaved({n: lambda n=n: run(Setup.build(cfg, setup.mode), w_hr, w_ar,
                                            make_solver("exact", cfg), certify=False,
                                            policy=make_policy(n, cfg))
                         for n in names}, repeat)
    return warm, cold


def _interleaved(calls: dict[str, Callable[[], Any]], repeat: int) -> dict[str, float]:
    """Median seconds of each call, the calls taken in turn ``repeat`` times."""
    ts: dict[str, list[float]] = {name: [] for name in calls}
    for _ in range(repeat):
        for name, fn in calls.items():
            t0 = time.perf_counter()
            fn()
            ts[name].append(time.perf_counter() - t0)
    return {name: float(np.median(v)) for name, v in ts.items()}


def nl_cgmres_updates(cfg: Config, mode: str, w_hr: float, w_ar: float, repeat: int,
                      compiled: bool) -> tuple[dict[str, float], dict[str, Any]]:
    """Median seconds per update of the nonlinear C/GMRES along its own closed loop.

    On CasADi's virtual machine (``nl_cgmres``) and, with ``compiled``, with
    ``nlgame.compiled`` (``nl_cgmres_compiled``): the runs interleaved
    ``max(1, repeat // 3)`` times, the median over every update of every run
    but the first of each (its Newton solve).

    Returns
    -------
    (per_update, extra)
        The medians, and (``compiled``) ``nl_compile`` (whether the libraries
        were compiled or found in the cache, in how many seconds) and
        ``nl_compiled_same_run`` (the two runs equal bit for bit);
        ``nl_update_per_run_s``, each run's own median.
    """
    per: dict[str, float] = {}
    res: dict[str, Any] = {}
    nl_cfg = cfg.with_values({"mpc.prediction": "nonlinear"})
    nl_cases = {"nl_cgmres": (Setup.build(nl_cfg, mode), nl_cfg)}
    if compiled:  # the first benchmark on a machine pays the compilation: reported
        nlc_cfg = nl_cfg.with_values({"nlgame.compiled": True})
        nl_cases["nl_cgmres_compiled"] = (Setup.build(nlc_cfg, mode), nlc_cfg)
        t0 = time.perf_counter()
        records = nl_cases["nl_cgmres_compiled"][0].nl_game.compile_functions()
        res["nl_compile"] = {"seconds": time.perf_counter() - t0,
                             "functions": {r.name: {"cached": r.cached, "seconds": r.seconds,
                                                    "c_bytes": r.c_bytes} for r in records}}
    nl_times: dict[str, list[np.ndarray]] = {k: [] for k in nl_cases}
    nl_last: dict[str, Any] = {}
    for _ in range(max(1, repeat // 3)):
        for key, (nl_setup, c) in nl_cases.items():
            r = run(nl_setup, w_hr, w_ar, make_solver("cgmres", c), certify=False,
                    accept=paper_accept("cgmres"))
            nl_times[key].append(np.asarray(r.solve_time[1:]))
            nl_last[key] = r
    for key, ts in nl_times.items():
        per[key] = float(np.median(np.concatenate(ts)))
    # each run's own median: how much this machine's speed moved between the runs
    res["nl_update_per_run_s"] = {k: [float(np.median(t)) for t in ts]
                                  for k, ts in nl_times.items()}
    if compiled:
        a, b = nl_last["nl_cgmres"], nl_last["nl_cgmres_compiled"]
        res["nl_compiled_same_run"] = bool(np.array_equal(a.x, b.x)
                                           and np.array_equal(a.U, b.U))
    return per, res


def benchmark(cfg: Config, repeat: int = 7, mode: str = "neutral", w_hr: float = 0.2,
              w_ar: float = 0.8, compiled: bool = True) -> dict[str, Any]:
    """Measure the timings (medians over ``repeat``, s) of the case ``mode`` (w_hr, w_ar).

    ``compiled``: also the nonlinear C/GMRES with ``nlgame.compiled`` (the key
    ``nl_compile`` says whether its libraries were compiled or found in the cache,
    and in how many seconds).
    """
    setup = Setup.build(cfg, mode)
    res: dict[str, Any] = {"case": {"mode": mode, "w_hr": w_hr, "w_ar": w_ar},
                           "repeat": repeat, "python": platform.python_version(),
                           "numpy": np.__version__}
    # warm the mode's caches (weighted game, factorisations) once, as a built model
    ref = run(setup, w_hr, w_ar, make_solver("exact", cfg))
    # the run with and without its certificate interleaved: their ratio in one spell of
    # this machine's speed (it drifts by tens of percent between blocks of runs)
    runs: dict[str, float] = _interleaved(
        {name: (lambda c=certify: run(setup, w_hr, w_ar, make_solver("exact", cfg), certify=c))
         for name, certify in (("exact", False), ("exact_certified", True))}, repeat)
    for name in ("clarabel", "daqp", "cgmres", "ibr"):
        rr = max(1, repeat // 3) if name not in ("cgmres", "daqp") else repeat
        runs[name], _ = _median_time(
            lambda n=name: run(setup, w_hr, w_ar, make_solver(n, cfg), certify=False,
                               accept=paper_accept(n)), rr)
    res["run_s"] = runs
    res["run_ratio_clarabel_over_exact"] = runs["clarabel"] / runs["exact"]
    res["run_ratio_daqp_over_exact"] = runs["daqp"] / runs["exact"]
    warm, cold = policy_runs(cfg, setup, w_hr, w_ar, repeat)
    res["policy_run_s"] = warm
    res["run_ratio_infer_over_fixed"] = warm["infer"] / warm["fixed"]
    res["policy_run_cold_s"] = cold
    res["run_ratio_infer_over_fixed_cold"] = cold["infer"] / cold["fixed"]
    res["run_ratio_robust_over_fixed"] = warm["robust"] / warm["fixed"]
    res["run_ratio_robust_over_fixed_cold"] = cold["robust"] / cold["fixed"]
    # per-update timings along the reference trajectory's updates
    wg = setup.weighted(setup.human(w_hr), setup.automation(w_ar))
    upd = run_update_data(setup, ref, 5)
    per: dict[str, float] = {}
    inner: dict[type, list[float]] = {}
    per["exact_warm"] = _per_update(ExactSolver(), wg, upd, True)
    per["exact_cold"] = _per_update(ExactSolver(), wg, upd, False)
    per["clarabel"] = _per_update(ClarabelSolver(), wg, upd, False, inner)
    per["clarabel_internal_solve_time"] = float(np.median(inner[ClarabelStats]))
    per["daqp_warm"] = _per_update(DAQPSolver(), wg, upd, True, inner)
    per["daqp_warm_internal_solve_time"] = float(np.median(inner[DAQPStats]))
    per["daqp_cold"] = _per_update(DAQPSolver(), wg, upd, False)
    ibr1 = IBRSolver(IBRSettings(max_iter=1, tol=cfg["ibr.tol"]))
    per["ibr_one_sweep"] = _per_update(ibr1, wg, upd, True)
    # C/GMRES along its own closed loop (its warm start is its previous update)
    cg = run(setup, w_hr, w_ar, make_solver("cgmres", cfg), certify=False)
    per["cgmres"] = float(np.median(cg.solve_time[1:]))
    nl_per, nl_res = nl_cgmres_updates(cfg, mode, w_hr, w_ar, repeat, compiled)
    per.update(nl_per)
    res.update(nl_res)
    res["update_s"] = per
    if compiled:
        res["update_ratio_nl_cgmres_compiled_over_vm"] = (per["nl_cgmres_compiled"]
                                                          / per["nl_cgmres"])
    # issue 25: a run against its solves alone (the rest is the loop's own work)
    n_upd = len(ref.kkt)
    res["n_updates"] = n_upd
    res["run_ratio_exact_over_warm_updates"] = runs["exact"] / (per["exact_warm"] * n_upd)
    res["run_ratio_exact_certified_over_warm_updates"] = (
        runs["exact_certified"] / (per["exact_warm"] * n_upd))
    res["update_ratio_cgmres_over_clarabel"] = per["cgmres"] / per["clarabel"]
    res["update_ratio_cgmres_over_clarabel_internal"] = (
        per["cgmres"] / per["clarabel_internal_solve_time"])
    res["update_ratio_clarabel_over_exact"] = per["clarabel"] / per["exact_warm"]
    res["update_ratio_daqp_warm_over_exact"] = per["daqp_warm"] / per["exact_warm"]
    res["update_ratio_daqp_cold_over_exact"] = per["daqp_cold"] / per["exact_warm"]
    cases = exact_vs_daqp(cfg)
    res["update_exact_vs_daqp_us"] = cases
    res["update_exact_vs_daqp_range"] = {
        key: [min(c[key] for c in cases), max(c[key] for c in cases)]
        for key in ("exact_warm_us", "daqp_warm_us", "daqp_cold_us",
                    "ratio_daqp_warm_over_exact", "ratio_daqp_cold_over_exact")}
    res["targets"] = {
        "exact_run_le_20ms": runs["exact"] <= 0.020,
        "exact_run_15x_faster_than_clarabel": runs["clarabel"] / runs["exact"] >= 15,
        "cgmres_update_le_200us": per["cgmres"] <= 200e-6,
        "cgmres_le_0.3_clarabel": per["cgmres"] <= 0.3 * per["clarabel"],
        "cgmres_le_0.3_clarabel_internal":
            per["cgmres"] <= 0.3 * per["clarabel_internal_solve_time"],
        "infer_run_le_10x_fixed": res["run_ratio_infer_over_fixed"] <= 10.0,
        "infer_run_le_10x_fixed_cold": res["run_ratio_infer_over_fixed_cold"] <= 10.0,
        # issue 22: an infer or robust run costs at most 4x a fixed run
        "infer_run_le_4x_fixed": res["run_ratio_infer_over_fixed"] <= 4.0,
        "robust_run_le_4x_fixed": res["run_ratio_robust_over_fixed"] <= 4.0,
        # issue 25: the certified run in 10 ms, the nonlinear C/GMRES update in 1.5 ms
        "exact_certified_run_le_10ms": runs["exact_certified"] <= 0.010,
        "nl_cgmres_update_le_1.5ms": per["nl_cgmres"] <= 1.5e-3,
    }
    if compiled:
        res["targets"]["nl_cgmres_compiled_update_le_1.5ms"] = per["nl_cgmres_compiled"] <= 1.5e-3
    return res
