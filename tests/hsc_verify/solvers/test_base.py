"""Tests of :mod:`hsc_verify.solvers.base` on the QP solvers of :data:`hsc_verify.solvers.SOLVERS`.

Oracles: the solver-independent certificate of game.md (exact best responses
for the Nash gap, the KKT natural residual), with the tolerance read from
each solver's declared ``exact``; ``wg.rhs(d)`` for the data path of
``solve``; the declared ``bounds`` for the games a solver refuses.
"""

from __future__ import annotations

import dataclasses
import math
from functools import cache

import numpy as np
import pytest

from hsc_verify.config import load_config
from hsc_verify.params import Prediction
from hsc_verify.plant.linear import NX
from hsc_verify.sim import Setup
from hsc_verify.solvers import (
    SOLVERS,
    AbstractNashSolver,
    AbstractNonlinearNashSolver,
    AbstractQPSolver,
    CGMRESSolver,
    CGMRESStats,
    ClarabelSolver,
    ClarabelStats,
    DAQPSolver,
    DAQPStats,
    ExactSolver,
    ExactStats,
    IBRSolver,
    IBRStats,
    StackedSolver,
    make_solver,
)
from hsc_verify.solvers.status import NashResult, SolverStats, Status
from tests.tolerances import APPROX_NASH_GAP_RTOL, KKT_ATOL, NASH_GAP_RTOL

#: The QP solvers (linear prediction) by name.
QP = {e.name: e.cls for e in SOLVERS if e.prediction is Prediction.LINEAR}
NAMES = sorted(QP)
#: The statistics type of each solver's results (the stacked solve has none).
STATS = {"exact": ExactStats, "clarabel": ClarabelStats, "daqp": DAQPStats, "ibr": IBRStats,
         "cgmres": CGMRESStats, "stacked": type(None)}


@cache
def _setup(bounded: bool) -> Setup:
    over = {} if bounded else {"mpc.theta_max": None}
    return Setup.build(load_config(overrides=over), "neutral")


def _case(cls: type[AbstractQPSolver]):
    """One update of the neutral conflict (0.2, 0.8): bounded unless the solver can't."""
    s = _setup(cls.bounds)
    wg = s.weighted(s.human(0.2), s.automation(0.8))
    return wg, s.update_data(np.zeros(NX), 60.0)


# ---------------------------------------------------------------- the registry
def test_registry_holds_every_solver_under_its_name():
    assert QP == {"exact": ExactSolver, "clarabel": ClarabelSolver, "daqp": DAQPSolver,
                       "ibr": IBRSolver, "cgmres": CGMRESSolver, "stacked": StackedSolver}
    for name, cls in QP.items():
        assert cls.name == name and cls.prediction is Prediction.LINEAR


@pytest.mark.parametrize("name", NAMES)
def test_each_solver_declares_the_contract(name):
    cls = QP[name]
    assert issubclass(cls, AbstractQPSolver) and issubclass(cls, AbstractNashSolver)
    for attr in ("exact", "warm_start", "bounds"):
        assert isinstance(getattr(cls, attr), bool), attr
    assert not getattr(cls.solve_rhs, "__isabstractmethod__", False)


def test_declarations_say_what_each_solver_is():
    exact = {(e.prediction, e.name) for e in SOLVERS if e.cls.exact}
    warm = {e.name for e in SOLVERS if e.cls.warm_start and e.prediction is Prediction.LINEAR}
    L, N = Prediction.LINEAR, Prediction.NONLINEAR
    assert exact == {(L, "exact"), (L, "clarabel"), (L, "daqp"), (L, "stacked"), (N, "ibr"),
                     (N, "newton")}
    assert warm == {"exact", "daqp", "ibr", "cgmres"}
    assert {e.name for e in SOLVERS if not e.cls.bounds} == {"stacked"}
    for e in SOLVERS:  # every nonlinear-game solver warm-starts and handles the box
        kind = AbstractQPSolver if e.prediction is L else AbstractNonlinearNashSolver
        assert issubclass(e.cls, kind)
        assert e.prediction is L or (e.cls.warm_start and e.cls.bounds)


def test_make_solver_builds_each_and_refuses_unknown_names(cfg):
    for name, cls in QP.items():
        s = make_solver(name, cfg)
        assert type(s) is cls
    with pytest.raises(ValueError, match="solver = 'newton'"):
        make_solver("newton", cfg)


def test_the_contract_is_abstract():
    for base in (AbstractNashSolver, AbstractQPSolver, AbstractNonlinearNashSolver):
        with pytest.raises(TypeError):
            base()  # type: ignore[abstract]

    class NoSolve(AbstractQPSolver):
        name, exact, warm_start = "none", True, False

    with pytest.raises(TypeError, match="solve_rhs"):
        NoSolve()  # type: ignore[abstract]

    class NoNLSolve(AbstractNonlinearNashSolver):
        name, exact, warm_start = "none", True, False

    with pytest.raises(TypeError, match="_solve"):
        NoNLSolve()  # type: ignore[abstract]
    assert NoSolve.prediction is Prediction.LINEAR
    assert NoNLSolve.prediction is Prediction.NONLINEAR


# ------------------------------------------------------------ the certificate
@pytest.mark.parametrize("name", NAMES)
def test_each_solver_solves_one_game_to_its_declared_accuracy(cfg, name):
    """Nash gap within NASH_GAP_RTOL for exact solvers, APPROX_NASH_GAP_RTOL otherwise."""
    cls = QP[name]
    wg, d = _case(cls)
    solver = make_solver(name, cfg)
    res = solver.solve(wg, d)
    assert isinstance(res, NashResult)
    # the paper's fixed sweeps may stop at the iteration limit; everything else solves
    ok = {Status.SOLVED, Status.MAX_ITER} if name == "ibr" else {Status.SOLVED}
    assert res.status in ok
    assert res.U.shape == (2 * wg.game.n_control,) and np.isfinite(res.U).all()
    if wg.game.theta_max is not None:
        assert np.max(np.abs(res.U)) <= wg.game.theta_max * (1 + 1e-9)
    cert = wg.certificate(res.U, d)
    rtol = NASH_GAP_RTOL if cls.exact else APPROX_NASH_GAP_RTOL
    assert cert.is_nash(rtol), (cert.nash_gap, cert.costs)
    if cls.exact:
        assert cert.kkt_residual <= KKT_ATOL * 10  # Clarabel's tol 1e-12 leaves ~1e-9


@pytest.mark.parametrize("name", NAMES)
def test_solve_is_solve_rhs_of_the_updates_rhs(cfg, name):
    """The concrete solve(wg, d) is solve_rhs(wg, wg.rhs(d)): the same moves, bit for bit."""
    wg, d = _case(QP[name])
    a = make_solver(name, cfg).solve(wg, d)
    b = make_solver(name, cfg).solve_rhs(wg, wg.rhs(d))
    np.testing.assert_array_equal(a.U, b.U)
    assert a.status is b.status and a.solve_time >= 0.0 and b.solve_time >= 0.0


@pytest.mark.parametrize("name", NAMES)
def test_reset_restarts_and_cold_solvers_repeat_themselves(cfg, name):
    wg, d = _case(QP[name])
    solver = make_solver(name, cfg)
    first = solver.solve(wg, d)
    second = solver.solve(wg, d)
    if not QP[name].warm_start:
        np.testing.assert_array_equal(first.U, second.U)
    solver.reset()
    np.testing.assert_array_equal(solver.solve(wg, d).U, first.U)


def test_a_solver_without_bounds_refuses_a_bounded_game(cfg):
    s = _setup(True)
    wg = s.weighted(s.human(0.2), s.automation(0.8))
    d = s.update_data(np.zeros(NX), 60.0)
    for name, cls in QP.items():
        if not cls.bounds:
            with pytest.raises(ValueError, match="theta_max"):
                make_solver(name, cfg).solve(wg, d)


@pytest.mark.parametrize("name", NAMES)
def test_each_solver_reports_its_own_frozen_stats(cfg, name):
    wg, d = _case(QP[name])
    res = make_solver(name, cfg).solve(wg, d)
    assert type(res.stats) is STATS[name]
    if res.stats is not None:
        assert isinstance(res.stats, SolverStats) and dataclasses.is_dataclass(res.stats)
        with pytest.raises(dataclasses.FrozenInstanceError):
            res.stats.converged = True  # type: ignore[misc]
        text = res.stats.describe()
        for f in dataclasses.fields(res.stats):  # every field with a value, none without
            v = getattr(res.stats, f.name)
            has = v is not None and not (isinstance(v, float) and math.isnan(v))
            assert (f"{f.name}=" in text) == has, f.name
