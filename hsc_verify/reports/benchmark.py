"""``hsc-verify benchmark``: timings measured in one process, printed as JSON.

Per update: the fast exact solver, a fresh Clarabel solve of the potential QP,
one IBR sweep, one C/GMRES update; per whole default run (linear plant, 450
bounded updates, 4,500 plant steps, the mode's model already built) with each
solver. Medians over repeats, with ratios. Machines here are noisy: compare
figures from one run only.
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
    }
    text = json.dumps(res, indent=1)
    sys.stdout.write(text + "\n")
    if out:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        Path(out).write_text(text)
    return 0
