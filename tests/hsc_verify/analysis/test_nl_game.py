"""Tests of the nonlinear game's solver study (analysis/nl_game.py: solver_study).

Oracle: the study runs one task per case and solver and merges them; one task
running all of a case's solvers in turn (``_indexed_case`` with every solver,
as the study ran before) must give the same runs and samples, number for number.
At a short horizon (N_p = 10, N_c = 2) and 0.4 s of driving, so that it is cheap.
"""

from __future__ import annotations

import numpy as np

from hsc_verify.analysis.nl_game import _indexed_case, solver_study
from hsc_verify.config import load_config

SETS = ["mpc.n_predict=10", "mpc.n_control=2"]


def test_one_task_per_solver_merges_to_one_task_per_case() -> None:
    cfg = load_config(sets=SETS)
    cases = [("neutral", 0.2, 0.8), ("assistive", 0.2, 0.8)]
    solvers = ("cgmres", "newton")
    ss = solver_study(cfg, cases, solvers, duration=0.4, every=5, backend="sequential")
    values = dict(cfg.with_values({"mpc.prediction": "nonlinear",
                                   "scenario.duration": 0.4}).values)
    assert [(c.mode, c.w_hr, c.w_ar) for c in ss.cases] == cases
    for i, (mode, whr, war) in enumerate(cases):
        _, ref = _indexed_case(i, values, mode, whr, war, solvers, "nonlinear", 5)
        got = ss.cases[i]
        assert list(got.runs) == list(solvers) and list(got.br_seconds) == list(ref.br_seconds)
        for name in solvers:
            np.testing.assert_array_equal(got.runs[name].x, ref.runs[name].x)
            np.testing.assert_array_equal(got.runs[name].U, ref.runs[name].U)
        for field in ("du", "dJ"):
            assert list(getattr(got, field)) == list(getattr(ref, field))
            for k, v in getattr(ref, field).items():
                np.testing.assert_array_equal(getattr(got, field)[k], v)
        for field in ("kkt", "gap", "gap_rel", "ibr_sweeps"):
            np.testing.assert_array_equal(getattr(got, field), getattr(ref, field))
        assert got.kkt.size > 0  # the samples were taken
