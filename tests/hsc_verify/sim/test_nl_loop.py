"""Tests of the closed loop with nonlinear prediction (sim/engine.py with sim/sides.py's NLSide).

Oracles:
- ``mpc.prediction = linear`` (the default) is the run of game.md bit for bit,
  whatever the ``nlgame.*`` keys say;
- the loop's records recomputed from the game's own objects: every update's
  data (state, each agent's paths), costs J_i on the nonlinear prediction,
  applied moves (with actuation delays), certificates at the sampled rows;
- one-line refusals (wrong solver kind, two games per update, ``--solver``
  names of the other prediction model through the CLI, exit 2).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hsc_verify import cli as cli_module
from hsc_verify.config import ConfigError, load_config
from hsc_verify.sim import Setup, SteppedRun, run
from hsc_verify.sim.result import certification
from hsc_verify.solvers import NLCGMRESSolver, SolverError, Status, make_solver
from hsc_verify.solvers.exact import ExactSolver
from hsc_verify.solvers.nl_ibr import NLIBRSettings, NLIBRSolver
from tests.hsc_verify.game.nl_cases import nl_setup
from tests.processes import run_process

FIELDS = ("x", "X", "tau_T", "intents", "U", "J", "kkt", "gap", "residual")
#: A short run: 0.6 s = 30 updates (the obstacle is not reached); the Nash gap every 10th.
SHORT = ("scenario.duration=0.6", "nlgame.gap_every=10")


@pytest.mark.parametrize(("solver", "plant"), [("exact", "linear"), ("cgmres", "linear"),
                                               ("exact", "nonlinear")])
def test_linear_prediction_is_unchanged_bit_for_bit(solver: str, plant: str) -> None:
    """Explicit prediction = linear and odd nlgame.* values change nothing of a run."""
    base = Setup.build(load_config(sets=["scenario.duration=2.0"]), "neutral")
    other = Setup.build(load_config(sets=[
        "scenario.duration=2.0", "mpc.prediction=linear", "nlgame.substeps=3",
        "nlgame.barrier=1.0", "nlgame.gap_every=7", "nlgame.ipopt_hessian=limited-memory"]),
        "neutral")
    a = run(base, 0.2, 0.8, make_solver(solver, base.cfg), plant)
    b = run(other, 0.2, 0.8, make_solver(solver, other.cfg), plant)
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
    assert a.certified_rows is None and a.metrics == b.metrics


@pytest.mark.parametrize("plant", ["linear", "nonlinear"])
def test_nonlinear_closed_loop_records_and_certificates(plant: str) -> None:
    s = nl_setup("neutral", *SHORT)
    r = run(s, 0.2, 0.8, make_solver("cgmres", s.cfg), plant, certify=True)
    M = len(r.t_update)
    assert M == 30 and np.isfinite(r.U).all() and np.abs(r.U).max() < 1.0
    wg = s.nl_weighted(s.human(0.2), s.automation(0.8))
    for j in (0, 7, 29):  # costs on the nonlinear prediction at the recorded state
        k = j * s.mpc.steps_per_update
        x, X = (np.zeros(8), 0.0) if k == 0 else (r.x[k - 1], float(r.X[k - 1]))
        d = s.nl_update_data(x, X)
        np.testing.assert_allclose(r.J[j], wg.costs(r.U[j], d), rtol=1e-12)
        assert r.intents[k, 0] == r.U[j, 0] and r.intents[k, 1] == r.U[j, 20]
    np.testing.assert_array_equal(r.certified_rows, np.arange(0, M, 10))
    assert np.isfinite(r.kkt).all()  # the natural residual of every update
    assert np.isfinite(r.gap[::10]).all() and np.isnan(r.gap[1:10]).all()
    cert = certification(r)
    assert cert["certified"] is not None and cert["worst_update"] % 10 == 0
    assert r.metrics["max_nash_gap"] == pytest.approx(np.nanmax(r.gap))


def test_perception_and_delay_work_with_nonlinear_prediction() -> None:
    """Each agent's own paths enter its game; the human's delay shifts its applied moves."""
    s = nl_setup("neutral", *SHORT, "perception.automation.offset_scale=0.5",
                 "perception.human.delay=0.1")
    sr = SteppedRun(s, make_solver("cgmres", s.cfg), "nonlinear")
    sr.reset(0.2, 0.8)
    sr.advance(sr.n_steps)
    r = sr.result(certify=False)
    r_L = sr.paths.left_paths_at(12)  # update 12's left paths, as the nonlinear side reads them
    np.testing.assert_allclose(r_L[1], 0.5 * r_L[0])  # the automation's narrow picture
    dH = round(0.1 / s.mpc.dt)
    for j in (0, 3, 10, 20):
        k = j * s.mpc.steps_per_update
        assert r.intents[k, 0] == (r.U[j - dH, 0] if j >= dH else 0.0)
        assert r.intents[k, 1] == r.U[j, 20]


def test_the_loop_refuses_what_it_does_not_model() -> None:
    s = nl_setup("neutral", *SHORT)
    with pytest.raises(TypeError, match="solves the linear game; with mpc"):
        SteppedRun(s, ExactSolver())
    with pytest.raises(ConfigError, match="observer"):
        SteppedRun(s, NLCGMRESSolver(), observer=object())  # type: ignore[arg-type]
    with pytest.raises(TypeError, match=r"AbstractNashSolver of prediction linear \(exact, "):
        SteppedRun(Setup.build(load_config(), "neutral"), NLCGMRESSolver())
    assert isinstance(SteppedRun(s).solver, type(make_solver("newton", s.cfg)))  # default


def test_a_solver_failure_names_the_update() -> None:
    s = nl_setup("neutral", *SHORT)
    with pytest.raises(SolverError) as ei:
        run(s, 0.2, 0.2, NLIBRSolver(NLIBRSettings(max_sweeps=1)), "linear", certify=False)
    assert ei.value.status is Status.MAX_ITER and ei.value.update == 0
    assert "ibr failed at update 0" in str(ei.value)


def test_simulate_with_nonlinear_prediction_in_process(capsys: pytest.CaptureFixture) -> None:
    rc = cli_module.main(["simulate", "--set", "mpc.prediction=nonlinear", "--set",
                          "scenario.duration=0.4", "--set", "nlgame.gap_every=100", "--solver",
                          "cgmres", "--plant", "nonlinear", "--json"])
    out, _ = capsys.readouterr()
    assert rc in (0, 4)
    obj = json.loads(out)
    assert obj["solver"] == "cgmres" and obj["plant"] == "nonlinear"
    assert obj["max_kkt_residual"] is not None and obj["max_nash_gap"] is not None


@pytest.mark.parametrize(("argv", "needle"), [
    (["simulate", "--solver", "newton"], "--solver = 'newton'"),
    (["simulate", "--set", "mpc.prediction=nonlinear", "--solver", "exact"],
     "--solver = 'exact'"),
])
def test_cli_refuses_the_other_models_solvers_in_one_line(cli: Path, argv: list[str],
                                                         needle: str) -> None:
    p = run_process([str(cli), *argv], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and p.stdout == ""
    assert p.stderr.count("\n") == 1 and needle in p.stderr, p.stderr


def test_the_road_disturbance_reaches_the_plant_not_the_prediction() -> None:
    """conflicts.md's disturbance acts on the plant only: the same run until it starts."""
    base = nl_setup("neutral", *SHORT)
    dist = nl_setup("neutral", *SHORT, "disturbance.kind=torque", "disturbance.amplitude=2.0",
                    "disturbance.start=0.3", "disturbance.duration=0.2")
    a = run(base, 0.2, 0.8, make_solver("cgmres", base.cfg), "linear", certify=False)
    b = run(dist, 0.2, 0.8, make_solver("cgmres", dist.cfg), "linear", certify=False)
    k0 = round(0.3 / base.mpc.sim_dt)
    np.testing.assert_array_equal(a.x[:k0], b.x[:k0])
    assert np.abs(a.x[k0:] - b.x[k0:]).max() > 1e-6
