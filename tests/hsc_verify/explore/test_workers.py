"""The explorer's runs with panel keys, and their cancellation (:mod:`hsc_verify.explore.workers`).

Oracle: :func:`hsc_verify.api.simulate_json` with the configuration the
command line builds from ``--set`` keys (:func:`load_config`), not the
explorer's code path (its query, its overrides, its caches); for a
cancelled run, the run's own update count (it stops at an update, long
before the last).
"""

from __future__ import annotations

import json
import threading
import time

import pytest

from hsc_verify.api import simulate_json
from hsc_verify.config import ConfigError, load_config
from hsc_verify.explore.queries import SimulateQuery, parse_simulate
from hsc_verify.explore.workers import (
    RunCancelled,
    WorkerPool,
    _CancelFlags,
    config_items,
    driver_label,
    run_items,
    simulate_object,
    simulate_task,
)

#: The keys the explorer adds to the object of ``simulate --json``.
EXTRA_KEYS = ("series", "scene")


def test_no_panel_key_is_the_server_s_configuration_itself() -> None:
    cfg = load_config()
    items = config_items(cfg)
    assert run_items(items, parse_simulate("mode=neutral&w_hr=0.2&w_ar=0.8", cfg).sets) is items
    # an explicit default is the same configuration, so the same cached model and run
    assert run_items(items, parse_simulate("driver.model=game&perception.human.delay=0",
                                           cfg).sets) == items
    assert run_items(items, (("driver.model", "two_point"),)) != items


@pytest.mark.parametrize("sets", [
    ["driver.model=two_point"],
    ["driver.model=two_point", "driver.lag=0.2", "perception.human.delay=0.06", "driver.k=2"],
    ["perception.human.delay=0.1", "driver.k=4.5"],
    ["plant.v_x=15", "scenario.duration=6"],
    ["disturbance.kind=torque", "disturbance.amplitude=0.5", "disturbance.start=1",
     "disturbance.duration=1"],
    ["perception.automation.detect_distance=30", "perception.human.x_shift=-10"],
    ["estimation.enabled=true", "sensors.seed=3", "sensors.sigma_tau=0.04"],
])
def test_panel_keys_are_simulate_json_with_those_sets(sets: list[str]) -> None:
    cfg = load_config()
    q = parse_simulate("mode=neutral&w_hr=0.2&w_ar=0.8&" + "&".join(sets), cfg)
    got = simulate_object(config_items(cfg), q)
    ref, _ = simulate_json(load_config(sets=sets), "neutral", 0.2, 0.8)
    assert {k: v for k, v in got.items() if k not in EXTRA_KEYS} == json.loads(json.dumps(ref))
    default = simulate_object(config_items(cfg), parse_simulate(
        "mode=neutral&w_hr=0.2&w_ar=0.8", cfg))
    assert got["series"]["tau_T"] != default["series"]["tau_T"]  # the keys did change the run


def test_the_driver_label() -> None:
    assert driver_label(load_config()) == "game driver"
    cfg = load_config(sets=["driver.model=two_point", "driver.lag=0.05",
                            "perception.human.delay=0.04", "driver.k=2.5"])
    assert driver_label(cfg) == "two-point driver, lag 0.05 s, delay 0.04 s, k 2.5 N m/rad"
    q = parse_simulate("mode=neutral&w_hr=0.2&w_ar=0.8&driver.model=two_point")
    obj = simulate_object(config_items(load_config()), q)
    assert obj["driver"] == "two_point" and obj["scene"]["driver_label"] == (
        "two-point driver, lag 0.1 s")


def test_a_value_the_configuration_refuses_is_one_config_line() -> None:
    items = config_items(load_config(sets=["mpc.dt=0.04", "mpc.sim_dt=0.002"]))
    sets = (("perception.human.delay", 0.06),)  # a whole number of 0.02 s, not of this mpc.dt
    with pytest.raises(ConfigError):
        run_items(items, sets)
    kind, line = simulate_task(items, _query(sets))
    assert kind == "config" and "perception.human.delay" in line and "\n" not in line


def _query(sets: tuple) -> SimulateQuery:
    from dataclasses import replace

    return replace(parse_simulate("mode=neutral&w_hr=0.2&w_ar=0.8"), sets=sets)


def test_a_set_slot_stops_the_run_at_an_update() -> None:
    """The slot's byte set before the first update: the run stops after it, as
    ``("cancelled", "")``; clear, the same task runs to its end."""
    items = config_items(load_config())
    q = parse_simulate("mode=neutral&w_hr=0.2&w_ar=0.8")
    flags = bytearray(2)
    flags[1] = 1
    assert simulate_task(items, q, False, 1, flags) == ("cancelled", "")
    with pytest.raises(RunCancelled, match="after update 1 of 450"):
        _CancelFlags.check(1, flags)(1, 450)
    kind, _ = simulate_task(items, q, False, 0, flags)
    assert kind == "ok"


def test_a_running_run_whose_client_left_is_stopped() -> None:
    """In the pool: a run (nonlinear plant, IBR: about a second) whose client goes away
    while it runs ends as gone within a fraction of its own time, and the next run starts
    at once on the freed worker (the slot is handed back)."""
    pool = WorkerPool(load_config(), jobs=0)
    try:
        q = parse_simulate("mode=neutral&w_hr=0.2&w_ar=0.8&solver=ibr&plant=nonlinear")
        assert pool.simulate(q)[0] == "ok"  # warm, then timed alone
        t0 = time.perf_counter()
        assert pool.simulate(q)[0] == "ok"
        alone = time.perf_counter() - t0
        gone = threading.Event()
        threading.Timer(0.3, gone.set).start()
        t0 = time.perf_counter()
        assert pool.simulate(q, client_gone=gone.is_set) == ("gone", "")
        stopped = time.perf_counter() - t0
        assert stopped < 0.3 + 0.25 + 0.5 * alone, (stopped, alone)
        assert pool.simulate(parse_simulate("mode=neutral&w_hr=0.2&w_ar=0.8"))[0] == "ok"
    finally:
        pool.shutdown()
