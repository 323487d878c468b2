"""Tests of :mod:`hsc_verify.sim.families`: the driver of a configuration's ``driver.*`` keys.

Oracles: drivers.md's rules -- the defaults give the model itself (no driver
object: today's run bit for bit), and so does a game driver whose every
deviation equals ``human.*`` written out (one game, not two); each family's
keys reach its driver; the refused combinations are one line naming a key.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from hsc_verify.api import simulate
from hsc_verify.config import ConfigError, load_config
from hsc_verify.estimate.observer import make_observer
from hsc_verify.sim import Setup, SteppedRun
from hsc_verify.sim.driver import Driver
from hsc_verify.sim.families import DriverFamily, make_driver
from hsc_verify.sim.own_game import OwnGameDriver
from hsc_verify.sim.replay import ReplayDriver
from hsc_verify.sim.two_point import TwoPointDriver
from hsc_verify.solvers import ExactSolver


def _driver(*sets: str) -> tuple[Setup, Driver | None]:
    s = Setup.build(load_config(sets=list(sets)), "neutral")
    return s, make_driver(s, ExactSolver(), "linear")


def test_the_defaults_are_the_model_itself() -> None:
    assert _driver()[1] is None
    assert [f.value for f in DriverFamily] == ["game", "two_point", "replay"]


def test_deviations_written_as_the_model_are_the_default_run() -> None:
    s, drv = _driver("driver.k=3.0", "driver.b=0.5", "driver.w_theta=1.0", "driver.n_predict=100")
    assert drv is None
    a = simulate(load_config(), "neutral", 0.2, 0.8)
    b = simulate(s.cfg, "neutral", 0.2, 0.8)
    np.testing.assert_array_equal(a.x, b.x)


def test_each_family_gets_its_keys(tmp_path: Path) -> None:
    _, g = _driver("driver.k=4.0", "driver.n_predict=60", "driver.intent_noise=0.01")
    assert isinstance(g, OwnGameDriver) and g.impedances is not None
    assert g.impedances.k_H == 4.0 and g.own.mpc.n_predict == 60
    _, t = _driver("driver.model=two_point", "driver.k_far=6.0", "driver.lag=0.2")
    assert isinstance(t, TwoPointDriver)
    assert (t.settings.k_far, t.settings.lag, t.settings.k_near) == (6.0, 0.2, 2.4)
    f = tmp_path / "r.csv"
    f.write_text("t,theta_H\n0,0\n10,0.1\n", encoding="utf-8")
    _, r = _driver("driver.model=replay", f"driver.file={f}")
    assert isinstance(r, ReplayDriver)


def test_refusals_are_one_line() -> None:
    with pytest.raises(ConfigError, match=re.escape("driver.model = 'replay': needs driver.file")):
        _driver("driver.model=replay")
    with pytest.raises(ConfigError, match=re.escape("driver.n_predict = 62: must be a multiple")):
        load_config(sets=["driver.n_predict=62"])
    with pytest.raises(ConfigError, match=re.escape("driver.model = 'human'")):
        load_config(sets=["driver.model=human"])
    s, drv = _driver("driver.model=two_point", "estimation.enabled=true")
    with pytest.raises(ConfigError, match=re.escape("'TwoPointDriver': is not combined")):
        SteppedRun(s, ExactSolver(), observer=make_observer(s, s.cfg, None), driver=drv)


#: (family keys, solver, plant, prediction): the combinations drivers.md's families run in
#: (a short run each: 3 s of the scenario). ibr and cgmres are approximate procedures: the
#: run is not certified at their precision, but it runs.
MATRIX = [
    *[(("driver.model=two_point",), s, "linear", "linear")
      for s in ("exact", "clarabel", "daqp", "ibr", "cgmres")],
    (("driver.model=two_point",), "exact", "nonlinear", "linear"),
    # 10 s (the nonlinear game's CasADi functions are built): slow, the default suite's
    # budget; the nonlinear-prediction loop itself is in tests/hsc_verify/sim/test_nl_loop.py
    pytest.param(("driver.model=two_point",), "newton", "nonlinear", "nonlinear",
                 marks=pytest.mark.slow),
    (("driver.k=4.0", "driver.n_predict=60"), "daqp", "linear", "linear"),
    (("driver.k=4.0",), "exact", "nonlinear", "linear"),
]


def _id(case: object) -> str:
    k, s, p, q = case.values if hasattr(case, "values") else case  # type: ignore[attr-defined]
    return f"{k[0]}-{s}-{p}-{q}"


@pytest.mark.parametrize("keys, solver, plant, prediction", MATRIX,
                         ids=[_id(c) for c in MATRIX])
def test_families_run_with_every_solver_that_fits(keys: tuple[str, ...], solver: str,
                                                  plant: str, prediction: str) -> None:
    cfg = load_config(sets=[*keys, "scenario.duration=3", f"mpc.prediction={prediction}",
                            "nlgame.gap_every=50"])
    r = simulate(cfg, "neutral", 0.2, 0.2, solver=solver, plant=plant)
    assert np.isfinite(r.x).all() and r.t[-1] == pytest.approx(3.0)
    if solver in ("exact", "clarabel", "daqp", "newton"):
        assert r.metrics["certified"]


def test_a_deviating_game_driver_is_refused_with_nonlinear_prediction() -> None:
    cfg = load_config(sets=["driver.k=4.0", "mpc.prediction=nonlinear"])
    with pytest.raises(ConfigError, match=re.escape("with mpc.prediction = nonlinear")):
        simulate(cfg, "neutral", 0.2, 0.2, solver="newton", plant="nonlinear")
