"""Tests of :mod:`hsc_verify.solvers.registry`: one registry of every solver.

Oracles: each registered class's own declarations (name, prediction,
``accept``), the command line's choices (the registry is where they come
from), the refusals :func:`~hsc_verify.solvers.registry.make_solver`
documents, and the behaviour the declarations promise: a solver declaring
``bounds=False`` refuses a bounded game, one declaring ``warm_start=False``
answers the same after a reset and without one, a declared ``accept`` is what
its closed loop needs.
"""

from __future__ import annotations

import sys
from functools import cache

import numpy as np
import pytest

from hsc_verify import cli
from hsc_verify.config import ConfigError, load_config
from hsc_verify.params import Prediction
from hsc_verify.plant.linear import NX
from hsc_verify.sim import Setup, run
from hsc_verify.solvers import (
    ACCEPT_DEFAULT,
    ACCEPT_ITERATION_LIMIT,
    SOLVERS,
    AbstractNashSolver,
    SolverError,
    Status,
    make_solver,
    paper_accept,
    solver_class,
    solver_names,
)
from hsc_verify.solvers.base import DECLARATIONS
from tests.processes import run_process

ENTRIES = [pytest.param(e, id=f"{e.prediction}-{e.name}") for e in SOLVERS]


@cache
def _cfg(prediction: Prediction, bounded: bool = True):
    over = {"mpc.prediction": str(prediction)}
    if not bounded:
        over["mpc.theta_max"] = None
    return load_config(overrides=over)


def _choices(command: str, option: str) -> tuple[str, ...]:
    sub = next(a for a in cli.build_parser()._actions if a.dest == "command")
    action = next(a for a in sub.choices[command]._actions if option in a.option_strings)
    return tuple(action.choices)


# ------------------------------------------------------------------ the table
@pytest.mark.parametrize("entry", ENTRIES)
def test_each_entry_is_its_class_declarations(entry) -> None:
    cls = entry.cls
    assert issubclass(cls, AbstractNashSolver)
    assert cls.name == entry.name and cls.prediction is entry.prediction
    for attr in ("exact", "warm_start", "bounds"):
        assert isinstance(getattr(cls, attr), bool), attr
    assert set(DECLARATIONS) <= set(dir(cls))
    # offered on the command line exactly when it handles the scenario's bounded game
    assert entry.offered == cls.bounds


def test_a_name_is_unique_per_prediction() -> None:
    keys = [(e.prediction, e.name) for e in SOLVERS]
    assert len(set(keys)) == len(keys)
    assert {n for p, n in keys if p is Prediction.NONLINEAR} == {"ibr", "newton", "cgmres"}


def test_names_are_those_of_the_command_line() -> None:
    assert solver_names() == ("exact", "ibr", "cgmres", "clarabel", "daqp", "newton")
    assert solver_names() == _choices("simulate", "--solver")
    assert solver_names(Prediction.NONLINEAR) == ("cgmres", "newton", "ibr")
    assert solver_names(Prediction.NONLINEAR) == _choices("friction", "--solver")
    assert solver_names(Prediction.LINEAR) == ("exact", "ibr", "cgmres", "clarabel", "daqp")
    assert "stacked" not in solver_names()  # a solver, but of the unbounded game only


def test_reading_the_names_loads_no_solver() -> None:
    """The command line builds its parser from the registry: no model, no backend."""
    code = ("import sys; from hsc_verify.solvers.registry import solver_names; solver_names(); "
            "bad = sorted(m for m in sys.modules if m.startswith(('hsc_verify.solvers.', "
            "'hsc_verify.game', 'scipy', 'casadi', 'clarabel', 'daqp')) and m not in "
            "('hsc_verify.solvers.registry', 'hsc_verify.solvers.status')); "
            "assert not bad, bad")
    p = run_process([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr


def test_the_predictions_are_the_configurations() -> None:
    """Prediction's members are exactly the values mpc.prediction takes."""
    for p in Prediction:
        assert Prediction(load_config(overrides={"mpc.prediction": p.value})["mpc.prediction"]) is p
    with pytest.raises(ConfigError, match=r"mpc\.prediction"):
        load_config(overrides={"mpc.prediction": "quadratic"})
    assert {e.prediction for e in SOLVERS} == set(Prediction)


# ----------------------------------------------------------------- make_solver
@pytest.mark.parametrize("entry", ENTRIES)
def test_make_solver_builds_every_registered_solver(entry) -> None:
    s = make_solver(entry.name, _cfg(entry.prediction))
    assert type(s) is entry.cls and s.name == entry.name
    assert solver_class(entry.name, entry.prediction) is entry.cls


def test_every_offered_name_is_accepted_by_some_prediction_and_others_refused() -> None:
    for name in solver_names():
        built = []
        for p in Prediction:
            try:
                built.append(make_solver(name, _cfg(p)).prediction)
            except ConfigError as e:
                assert "\n" not in str(e) and "mpc.prediction" in str(e)
        assert built, name
    with pytest.raises(ValueError, match="solver = 'simplex'"):
        make_solver("simplex", _cfg(Prediction.LINEAR))
    with pytest.raises(ConfigError, match="linear game's QP only"):
        make_solver("exact", _cfg(Prediction.NONLINEAR))
    with pytest.raises(ConfigError) as ei:
        make_solver("newton", _cfg(Prediction.LINEAR))
    assert str(ei.value) == ("--solver = 'newton': solves the nonlinear game only: it needs "
                             "mpc.prediction = nonlinear")


def test_paper_accept_is_the_declared_accept() -> None:
    for e in SOLVERS:
        assert paper_accept(e.name, _cfg(e.prediction)) == e.cls.accept
    assert paper_accept("ibr") == ACCEPT_ITERATION_LIMIT
    assert paper_accept("ibr", _cfg(Prediction.NONLINEAR)) == ACCEPT_DEFAULT
    assert paper_accept("magic") == ACCEPT_DEFAULT
    assert {e.name for e in SOLVERS if e.cls.accept != ACCEPT_DEFAULT} == {"ibr"}


def test_the_declared_accept_is_what_the_paper_procedure_needs(cfg) -> None:
    """IBR's 5 sweeps end at MAX_ITER: refused by default, run with its declared accept."""
    s = Setup.build(cfg, "neutral")
    with pytest.raises(SolverError) as ei:
        run(s, 0.2, 0.8, make_solver("ibr", cfg), certify=False)
    assert ei.value.status is Status.MAX_ITER
    r = run(s, 0.2, 0.8, make_solver("ibr", cfg), certify=False, accept=paper_accept("ibr"))
    assert np.isfinite(r.U).all()


# ------------------------------------------- the declarations, against behaviour
@pytest.mark.parametrize("entry", [e for e in ENTRIES if e.values[0].prediction == "linear"])
def test_declared_bounds_and_warm_start_are_how_the_solver_behaves(entry) -> None:
    """bounds=False refuses a bounded game; warm_start=False: a second solve repeats the first."""
    cls = entry.cls
    cfg = _cfg(Prediction.LINEAR, bounded=True)
    s = Setup.build(cfg, "neutral")
    wg = s.weighted(s.human(0.2), s.automation(0.8))
    d = s.update_data(np.zeros(NX), 60.0)
    if not cls.bounds:
        with pytest.raises(ValueError, match="theta_max"):
            make_solver(entry.name, cfg).solve(wg, d)
        s = Setup.build(_cfg(Prediction.LINEAR, bounded=False), "neutral")
        wg = s.weighted(s.human(0.2), s.automation(0.8))
        d = s.update_data(np.zeros(NX), 60.0)
    else:
        U = make_solver(entry.name, cfg).solve(wg, d).U
        assert np.max(np.abs(U)) <= s.mpc.theta_max * (1 + 1e-9)
    solver = make_solver(entry.name, cfg)
    first = solver.solve(wg, d).U
    d2 = s.update_data(np.full(NX, 1e-3), 61.0)  # another update in between
    solver.solve(wg, d2)
    again = solver.solve(wg, d).U
    if not cls.warm_start:
        np.testing.assert_array_equal(again, first)
    solver.reset()
    np.testing.assert_array_equal(solver.solve(wg, d).U, first)
