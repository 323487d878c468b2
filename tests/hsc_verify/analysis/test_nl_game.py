"""Tests of the nonlinear game's studies run as tasks (analysis/nl_game.py).

Oracles: solver_study runs one task per case and solver and merges them; one task
running all of a case's solvers in turn (``_indexed_case`` with every solver,
as the study ran before) must give the same runs and samples, number for number;
an amplitude study run as a task of nl_studies must be amplitude_study's own.
At a short horizon (N_p = 10, N_c = 2) and 0.4 s of driving, so that it is cheap.
"""

from __future__ import annotations

import numpy as np

from hsc_verify.analysis.nl_game import (
    AmplitudeRequest,
    _indexed_case,
    amplitude_study,
    nl_studies,
    solver_study,
)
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


def test_amplitude_tasks_alongside_give_the_amplitude_study() -> None:
    """nl_studies runs amplitude studies as tasks beside the solver loops: the same study."""
    cfg = load_config(sets=SETS)
    req = AmplitudeRequest("neutral", 0.2, 0.2, (0.25, 0.125), every=10, closed_loop=False,
                           tyre="linear", duration=0.4)
    studies, ss = nl_studies(cfg, [req], [("neutral", 0.2, 0.8)], ("newton",), duration=0.4,
                             every=5, backend="sequential")
    ref = amplitude_study(cfg, "neutral", 0.2, 0.2, [0.25, 0.125], every=10, closed_loop=False,
                          tyre="linear", duration=0.4)
    assert len(studies) == 1 and list(ss.cases[0].runs) == ["newton"]
    got = studies[0]
    assert (got.mode, got.tyre, got.n_updates) == (ref.mode, ref.tyre, ref.n_updates)
    for field in ("amplitudes", "du", "dy", "u_peak"):
        np.testing.assert_array_equal(getattr(got, field), getattr(ref, field))
