"""The explorer's query rules (:mod:`hsc_verify.explore.queries`).

Oracle: the command line. A value ``hsc-verify simulate``/``map`` refuses is
refused here with the same rule text, in one line that names the parameter.
"""

from __future__ import annotations

import pytest

from hsc_verify import cli
from hsc_verify.adapt.policies import POLICY_NAMES
from hsc_verify.api import PLANTS
from hsc_verify.config import MAX_GRID
from hsc_verify.explore.queries import (
    DRIVER_KEYS,
    DRIVERS,
    MapQuery,
    QueryError,
    SimulateQuery,
    parse_map,
    parse_simulate,
)
from hsc_verify.solvers.registry import solver_names


def _choices(command: str, option: str) -> tuple[str, ...]:
    sub = next(a for a in cli.build_parser()._actions if a.dest == "command")
    action = next(a for a in sub.choices[command]._actions if option in a.option_strings)
    return tuple(action.choices)


def test_names_are_those_of_the_command_line() -> None:
    assert solver_names() == _choices("simulate", "--solver")
    assert PLANTS == _choices("simulate", "--plant")
    assert POLICY_NAMES == _choices("simulate", "--policy")


def test_a_full_query_and_the_defaults() -> None:
    q = parse_simulate("mode=assistive&w_hr=0.25&w_ar=1&solver=ibr&plant=nonlinear"
                       "&policy=rule&seed=7")
    assert q == SimulateQuery("assistive", 0.25, 1.0, "ibr", "nonlinear", "rule", 7)
    assert parse_simulate("") == SimulateQuery()  # the command line's defaults
    assert parse_map("mode=neutral&grid=11") == MapQuery("neutral", 11)
    assert parse_map(f"grid={MAX_GRID}&mode=neutral").grid == MAX_GRID


@pytest.mark.parametrize(("qs", "line"), [
    ("w_hr=2", "w_hr = 2: must lie in [0, 1]"),
    ("w_ar=-0.1", "w_ar = -0.1: must lie in [0, 1]"),
    ("w_hr=nan", "w_hr = nan: must lie in [0, 1]"),
    ("w_hr=abc", "w_hr = 'abc': must be a number"),
    ("w_hr=", "w_hr = '': must be a number"),
    ("mode=sport", "mode = 'sport': must be one of 'assistive', 'neutral', 'active_safety'"),
    ("solver=stacked", "solver = 'stacked': must be one of 'exact', 'ibr', 'cgmres', "
     "'clarabel', 'daqp'"),  # stacked is a solver, but not one of simulate --solver
    ("plant=bicycle", "plant = 'bicycle': must be one of 'linear', 'nonlinear'"),
    ("policy=oracle", "policy = 'oracle': must be one of "),
    ("seed=-1", "seed = -1: must lie in [0, 2^32)"),
    ("w_hr=0.1&w_hr=0.2", "w_hr: given more than once"),
    ("checkpoint=/etc", "'checkpoint': unknown parameter"),
    ("driver=replay", "driver = 'replay': needs a recording file, which the explorer does not "
     "take"),
    ("driver=human", "driver = 'human': must be one of 'game', 'two_point'"),
    ("driver=", "driver = '': must be one of 'game', 'two_point'"),
    ("delay=0.03", "delay = 0.03: must be a whole number of mpc.dt = 0.02"),
    ("delay=0.32", "delay = 0.32: must lie in [0, 0.3]"),
    ("delay=-0.02", "delay = -0.02: must lie in [0, 0.3]"),
    ("delay=inf", "delay = inf: must lie in [0, 0.3]"),
    ("delay=soon", "delay = 'soon': must be a number"),
    ("driver_k=1.4", "driver_k = 1.4: must lie in [1.5, 4.5]"),
    ("driver_k=nan", "driver_k = nan: must lie in [1.5, 4.5]"),
    ("driver_k=%EF%BC%93", "driver_k = '３': must be a number (ASCII digits only)"),
    ("lag=0.1", "lag = '0.1': only with driver=two_point"),
    ("driver=game&lag=0.1", "lag = '0.1': only with driver=two_point"),
    ("driver=two_point&lag=0.31", "lag = 0.31: must lie in [0, 0.3]"),
    ("driver=two_point&driver=game", "driver: given more than once"),
])
def test_refusals_are_one_line_naming_the_parameter(qs: str, line: str) -> None:
    with pytest.raises(QueryError) as info:
        parse_simulate(qs)
    msg = str(info.value)
    assert msg.startswith(line) and "\n" not in msg


@pytest.mark.parametrize(("qs", "line"), [
    ("mode=neutral&grid=1", f"grid = 1: must lie in [2, {MAX_GRID}]"),
    ("mode=neutral&grid=402", f"grid = 402: must lie in [2, {MAX_GRID}]"),
    ("mode=neutral&grid=1.5", "grid = '1.5': must be an integer"),
    ("mode=neutral", "grid: missing"),
    ("mode=x&grid=3", "mode = 'x': must be one of"),
])
def test_map_refusals(qs: str, line: str) -> None:
    with pytest.raises(QueryError, match="^" + line.replace("[", r"\[").replace("(", r"\(")):
        parse_map(qs)


def test_the_rule_text_is_the_command_line_s(capsys: pytest.CaptureFixture[str]) -> None:
    """The same value refused by ``simulate --w-hr`` and by ``w_hr=``: the same rule."""
    with pytest.raises(SystemExit) as exc:
        cli.main(["simulate", "--w-hr", "2"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    with pytest.raises(QueryError) as info:
        parse_simulate("w_hr=2")
    assert err.strip().endswith(str(info.value).replace("w_hr", "--w-hr"))


def test_the_driver_parameters_default_to_absent() -> None:
    """No driver parameter: the configuration's driver, no override (today's run)."""
    q = parse_simulate("mode=neutral&w_hr=0.2&w_ar=0.8")
    assert (q.driver, q.delay, q.driver_k, q.lag) == (None, None, None, None)
    assert q.overrides() == {}
    assert DRIVERS == ("game", "two_point")  # replay needs a file: not offered


@pytest.mark.parametrize(("qs", "overrides"), [
    ("driver=game", {"driver.model": "game"}),
    ("driver=two_point", {"driver.model": "two_point"}),
    ("delay=0", {"perception.human.delay": 0.0}),
    ("delay=0.06", {"perception.human.delay": 0.06}),
    ("delay=0.3", {"perception.human.delay": 0.3}),
    ("driver_k=1.5", {"driver.k": 1.5}),
    ("driver_k=4.5", {"driver.k": 4.5}),
    ("driver=two_point&lag=0", {"driver.model": "two_point", "driver.lag": 0.0}),
    ("driver=two_point&lag=0.3&delay=0.1&driver_k=2",
     {"driver.model": "two_point", "driver.lag": 0.3, "perception.human.delay": 0.1,
      "driver.k": 2.0}),
])
def test_the_driver_parameters_are_configuration_keys(qs: str, overrides: dict) -> None:
    q = parse_simulate("mode=neutral&" + qs)
    assert q.overrides() == overrides
    assert set(overrides) <= set(DRIVER_KEYS.values())


def test_the_delay_is_a_whole_number_of_the_configuration_s_step() -> None:
    assert parse_simulate("delay=0.05", dt=0.01).delay == 0.05
    with pytest.raises(QueryError, match=r"^delay = 0\.06: must be a whole number of mpc\.dt"
                       r" = 0\.04$"):
        parse_simulate("delay=0.06", dt=0.04)
