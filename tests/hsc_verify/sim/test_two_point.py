"""Tests of :mod:`hsc_verify.sim.two_point`: the two-point visual steering driver.

Oracles: drivers.md's formulas computed by hand here (the visual angles and
the phi recursion over the first updates of a run, the first-order lag, the
reaction delay); the statement that with k_f = k_n = k_I = 0 the intent stays
0; the reference cases of ``../shared/reference/cases_drivers.json``
(an independent implementation of drivers.md, within their tolerance); the
mirror symmetry of drivers.md (y -> -y, w -> 1 - w mirrors the run).
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pytest

from hsc_verify.config import load_config
from hsc_verify.params import Weights
from hsc_verify.plant.linear import IY, NX
from hsc_verify.scenario.obstacle import path_shape
from hsc_verify.sim import RunResult, Setup, SteppedRun
from hsc_verify.sim.families import make_driver
from hsc_verify.sim.two_point import IPSI, TwoPointDriver, TwoPointSettings
from hsc_verify.solvers import ExactSolver
from tests import reference

DRIVER_CASES = reference.driver_cases()


@cache
def setup(mode: str, *sets: str) -> Setup:
    return Setup.build(load_config(sets=list(sets)), mode)


def driver(s: Setup, **kw: float) -> TwoPointDriver:
    pH = s.perceptions[0]
    return TwoPointDriver(s.scenario, pH, s.mpc.dt, s.params.v_x, s.mpc.theta_max,
                          pH.delay_updates(s.mpc.dt), TwoPointSettings(**kw))


def closed_run(s: Setup, w_hr: float, w_ar: float, drv: TwoPointDriver) -> RunResult:
    sr = SteppedRun(s, ExactSolver(), weighted=s.weighted, driver=drv)
    sr.reset(w_hr, w_ar)
    sr.advance(sr.n_steps)
    return sr.result(certify=True)


def test_visual_angles_and_recursion_by_hand() -> None:
    s = setup("neutral")
    st = TwoPointSettings(lag=0.0)
    drv = driver(s, lag=0.0)
    drv.reset(5, Weights.convention(0.2, 1.0))
    A, sc, v = s.scenario.offset, s.scenario, s.params.v_x
    d_n, d_f, dt = st.near_distance, v * st.far_time, s.mpc.dt
    rng = np.random.default_rng(3)
    phi, prev, got = 0.0, None, []
    for j, X in enumerate((30.0, 31.0, 45.0, 60.0)):
        x = np.zeros(NX)
        x[IY], x[IPSI] = rng.uniform(-0.5, 0.5), rng.uniform(-0.05, 0.05)
        p = lambda Xq: 0.6 * A * float(path_shape(sc, Xq))  # (w_L - w_R) A sigma  # noqa: E731
        th_n = math.atan2(p(X + d_n) - x[IY], d_n) - x[IPSI]
        th_f = math.atan2(p(X + d_f) - x[IY], d_f) - x[IPSI]
        pn, pf = (th_n, th_f) if prev is None else prev
        phi += (st.k_far * (th_f - pf) + st.k_near * (th_n - pn)
                + st.k_integral * float(np.clip(th_n, -0.07, 0.07)) * dt)
        prev = (th_n, th_f)
        got.append(drv.move(j, x, X).theta)
        assert drv.angles(x, X) == pytest.approx((th_n, th_f), abs=1e-15)  # detected now
        assert got[-1] == pytest.approx(float(np.clip(phi, -1.0, 1.0)), abs=1e-14)


def test_lag_and_delay_filter_the_demand() -> None:
    s = setup("neutral")
    drv = TwoPointDriver(s.scenario, s.perceptions[0], s.mpc.dt, s.params.v_x, None, 2,
                         TwoPointSettings(lag=0.1, k_far=0.0, k_near=0.0, k_integral=50.0))
    drv.reset(6, Weights.convention(0.2, 1.0))
    x = np.zeros(NX)
    x[IY] = -1.0  # the near point lies above: a constant saturated near angle
    a = math.exp(-s.mpc.dt / 0.1)
    phi, demand, theta = 0.0, [], 0.0
    for j in range(6):
        phi += 50.0 * 0.07 * s.mpc.dt
        demand.append(phi)
        theta = a * theta + (1 - a) * (demand[j - 2] if j >= 2 else 0.0)
        assert drv.move(j, x, 0.0).theta == pytest.approx(theta, abs=1e-15)
    assert theta > 0


def test_zero_gains_keep_the_intent_zero() -> None:
    s = setup("neutral")
    r = closed_run(s, 0.2, 0.8, driver(s, k_far=0.0, k_near=0.0, k_integral=0.0))
    assert not r.intents[:, 0].any()
    assert np.isfinite(r.x).all()


def test_run_is_certified_in_the_automations_game() -> None:
    s = setup("assistive")
    r = closed_run(s, 0.2, 0.2, driver(s))
    assert r.metrics["certified"]
    assert r.metrics["max_nash_gap"] < 1e-8


def test_mirror_symmetry() -> None:
    s = setup("neutral")
    a = closed_run(s, 0.2, 0.7, driver(s))
    b = closed_run(s, 0.8, 0.3, driver(s))
    np.testing.assert_allclose(b.y, -a.y, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(b.tau_T, -a.tau_T, rtol=1e-9, atol=1e-9)


@pytest.mark.skipif(not DRIVER_CASES, reason="cases_drivers.json not found (CI provides ../shared)")
@pytest.mark.parametrize("case", DRIVER_CASES, ids=reference.case_id)
def test_reference_cases(case: dict) -> None:
    """Through the configuration's driver.* keys and make_driver, as simulate runs them."""
    mode, w_hr, w_ar, sets = reference.parse_full(case)
    s = setup(mode, *sets)
    drv = make_driver(s, ExactSolver(), "linear")
    assert isinstance(drv, TwoPointDriver)
    r = closed_run(s, w_hr, w_ar, drv)
    bad = reference.mismatches(r.metrics, case["expected"], reference.driver_tolerance())
    assert not bad, bad
