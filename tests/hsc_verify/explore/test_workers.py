"""The explorer's runs with a picked driver (:mod:`hsc_verify.explore.workers`).

Oracle: :func:`hsc_verify.api.simulate_json` with the configuration the
command line builds from ``--set driver.*`` keys (:func:`load_config`), not
the explorer's code path (its query, its overrides, its caches).
"""

from __future__ import annotations

import json

import pytest

from hsc_verify.api import simulate_json
from hsc_verify.config import ConfigError, load_config
from hsc_verify.explore.queries import SimulateQuery, parse_simulate
from hsc_verify.explore.workers import (
    config_items,
    driver_label,
    run_items,
    simulate_object,
    simulate_task,
)

#: The keys the explorer adds to the object of ``simulate --json``.
EXTRA_KEYS = ("series", "scene")


def test_no_driver_parameter_is_the_server_s_configuration_itself() -> None:
    items = config_items(load_config())
    assert run_items(items, parse_simulate("mode=neutral&w_hr=0.2&w_ar=0.8")) is items
    # an explicit default is the same configuration, so the same cached model and run
    assert run_items(items, parse_simulate("driver=game&delay=0")) == items
    assert run_items(items, SimulateQuery(driver="two_point")) != items


@pytest.mark.parametrize(("qs", "sets"), [
    ("driver=two_point", ["driver.model=two_point"]),
    ("driver=two_point&lag=0.2&delay=0.06&driver_k=2",
     ["driver.model=two_point", "driver.lag=0.2", "perception.human.delay=0.06", "driver.k=2"]),
    ("delay=0.1&driver_k=4.5", ["perception.human.delay=0.1", "driver.k=4.5"]),
])
def test_a_picked_driver_is_simulate_json_with_its_keys(qs: str, sets: list[str]) -> None:
    q = parse_simulate("mode=neutral&w_hr=0.2&w_ar=0.8&" + qs)
    got = simulate_object(config_items(load_config()), q)
    ref, _ = simulate_json(load_config(sets=sets), "neutral", 0.2, 0.8)
    assert {k: v for k, v in got.items() if k not in EXTRA_KEYS} == json.loads(json.dumps(ref))
    default = simulate_object(config_items(load_config()), parse_simulate(
        "mode=neutral&w_hr=0.2&w_ar=0.8"))
    assert got["max_abs_tau_t"] != default["max_abs_tau_t"]  # the driver did change the run


def test_the_driver_label() -> None:
    assert driver_label(load_config()) == "game driver"
    cfg = load_config(sets=["driver.model=two_point", "driver.lag=0.05",
                            "perception.human.delay=0.04", "driver.k=2.5"])
    assert driver_label(cfg) == "two-point driver, lag 0.05 s, delay 0.04 s, k 2.5 N m/rad"
    q = parse_simulate("mode=neutral&w_hr=0.2&w_ar=0.8&driver=two_point")
    obj = simulate_object(config_items(load_config()), q)
    assert obj["driver"] == "two_point" and obj["scene"]["driver_label"] == (
        "two-point driver, lag 0.1 s")


def test_a_value_the_configuration_refuses_is_one_config_line() -> None:
    items = config_items(load_config(sets=["mpc.dt=0.04", "mpc.sim_dt=0.002"]))
    q = SimulateQuery(delay=0.06)  # a whole number of 0.02 s, not of this mpc.dt
    with pytest.raises(ConfigError):
        run_items(items, q)
    kind, line = simulate_task(items, q)
    assert kind == "config" and "perception.human.delay" in line and "\n" not in line
