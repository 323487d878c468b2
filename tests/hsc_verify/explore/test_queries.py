"""The explorer's query rules (:mod:`hsc_verify.explore.queries`).

Oracle: the command line. A value ``hsc-verify simulate``/``map`` refuses is
refused here with the same rule text, in one line that names the parameter.
"""

from __future__ import annotations

import pytest

from hsc_verify import cli
from hsc_verify.adapt.policies import POLICY_NAMES
from hsc_verify.api import PLANTS
from hsc_verify.config import MAX_GRID, ConfigError, load_config
from hsc_verify.explore.panel import PANEL, PANEL_KEYS, panel_info
from hsc_verify.explore.queries import (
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
    ("driver.model=replay", "driver.model = 'replay': needs a recording file, which the "
     "explorer does not take"),
    ("driver.model=two_point&driver.model=game", "driver.model: given more than once"),
    ("plant.v_x=%EF%BC%93", "plant.v_x = '３': must be written in ASCII"),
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


def test_no_panel_key_is_no_change() -> None:
    """No panel key: the configuration's run, no override (today's run bit for bit)."""
    assert parse_simulate("mode=neutral&w_hr=0.2&w_ar=0.8", load_config()).sets == ()
    assert parse_map("mode=neutral&grid=11", load_config()).sets == ()


#: Values of panel keys: accepted and refused ones, off-grid delays, cross-key conflicts.
PANEL_VALUES = [
    "plant.v_x=15", "plant.v_x=-1", "plant.v_x=0", "plant.v_x=abc", "plant.v_x=1e3",
    "scenario.duration=4.5", "scenario.duration=0",
    "mpc.prediction=nonlinear", "mpc.prediction=quadratic",
    "perception.human.delay=0.06", "perception.human.delay=0.03",
    "perception.human.delay=-0.02", "perception.automation.delay=0.1",
    "perception.human.detect_distance=none", "perception.human.detect_distance=40",
    "perception.automation.detect_distance=-5", "perception.human.x_shift=-10",
    "disturbance.kind=torque", "disturbance.kind=wind", "disturbance.amplitude=nan",
    "disturbance.start=1", "disturbance.duration=-1",
    "estimation.enabled=true", "estimation.enabled=yes", "sensors.sigma_tau=0.05",
    "sensors.sigma_tau=0", "sensors.noise=false", "sensors.seed=7", "sensors.seed=-3",
    "sensors.seed=1.5", "driver.model=two_point", "driver.model=human", "driver.k=2",
    "driver.k=none", "driver.k=0", "driver.lag=0.2", "driver.lag=-1",
    "driver.intent_noise=0.05", "driver.intent_noise=2",
]


@pytest.mark.parametrize("item", PANEL_VALUES)
def test_a_panel_key_is_read_and_refused_as_set_does(item: str) -> None:
    """Oracle: the configuration the command line builds from ``--set KEY=VALUE``
    (:func:`load_config`): the same value accepted, or refused with the same line."""
    key, _ = item.split("=", 1)
    try:
        want = load_config(sets=[item])[key]
        refused = None
    except ConfigError as exc:
        refused = str(exc)
    if refused is None:
        q = parse_simulate(f"mode=neutral&{item}", load_config())
        assert load_config().with_values(dict(q.sets))[key] == want
    else:
        with pytest.raises(QueryError) as info:
            parse_simulate(f"mode=neutral&{item}", load_config())
        assert str(info.value) == refused
        with pytest.raises(QueryError) as info:  # a map's query: the same rule
            parse_map(f"mode=neutral&grid=5&{item}", load_config())
        assert str(info.value) == refused


def test_the_cross_key_rules_are_the_configuration_s() -> None:
    """Two keys each fine alone, refused together: as ``--set`` refuses them."""
    pair = ["mpc.prediction=nonlinear", "estimation.enabled=true"]
    with pytest.raises(ConfigError) as cli_err:
        load_config(sets=pair)
    with pytest.raises(QueryError) as info:
        parse_simulate("&".join(pair), load_config())
    assert str(info.value) == str(cli_err.value)
    # the delay's grid is the server's configuration's step
    cfg = load_config(sets=["mpc.dt=0.04", "mpc.sim_dt=0.002"])
    with pytest.raises(QueryError, match=r"whole number of mpc\.dt = 0\.04"):
        parse_simulate("perception.human.delay=0.06", cfg)
    assert dict(parse_simulate("perception.human.delay=0.08", cfg).sets) == {
        "perception.human.delay": 0.08}


def test_the_command_line_refuses_with_the_same_line(capsys: pytest.CaptureFixture[str]
                                                     ) -> None:
    """``hsc-verify simulate --set plant.v_x=-1`` itself: the query's line."""
    assert cli.main(["simulate", "--set", "plant.v_x=-1"]) == 2
    err = capsys.readouterr().err
    with pytest.raises(QueryError) as info:
        parse_simulate("plant.v_x=-1", load_config())
    assert str(info.value) in err


def test_the_panel_is_configuration_keys_with_their_rules() -> None:
    cfg = load_config()
    info = panel_info(cfg)
    assert [f["key"] for f in info] == [pk.key for pk in PANEL] and len(PANEL_KEYS) == len(PANEL)
    by = {f["key"]: f for f in info}
    assert by["disturbance.kind"]["options"] == ["none", "torque", "crosswind"]
    assert by["driver.model"]["options"] == ["game", "two_point"]  # replay needs a file
    assert by["estimation.enabled"]["options"] == ["true", "false"]
    assert by["plant.v_x"]["options"] is None and by["plant.v_x"]["value"] == "20"
    assert by["driver.k"]["value"] == "none"
    for f in info:  # every shown value is one --set reads back to the configuration's
        assert load_config(sets=[f"{f['key']}={f['value']}"])[f["key"]] == cfg[f["key"]]
        assert f["group"] and f["help"]
