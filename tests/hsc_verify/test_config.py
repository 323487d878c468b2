"""Tests of :mod:`hsc_verify.config` (and the config side of :mod:`hsc_verify.params`).

Oracles: the numbers of the specification (model.md, game.md, adaptation.md,
conventions.md) typed in here by hand; the rules of interface.md for refusals
("one message naming the key, the value and the rule. No traceback").

Refusals are checked twice: through :func:`load_config` (a :class:`ConfigError`
with key, value and rule in its one-line message) and through the command line
(in-process ``hsc_verify.cli.main`` for every case, the real console script in
a subprocess for a handful): one line on stderr, exit status 2, no traceback,
nothing on stdout.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hsc_verify import cli as cli_module
from hsc_verify.config import SCHEMA, Config, ConfigError, load_config, models_dir, parse_set
from hsc_verify.params import MODES, Impedances, MPCSettings, PlantParams, Weights
from hsc_verify.scenario.obstacle import Scenario
from tests.processes import spawned

# ----------------------------------------------------------------------------- spec values
#: Every number the specification fixes, with its config key (model.md Table 1,
#: game.md, adaptation.md, conventions.md). Typed from the spec, not from the code.
SPEC_VALUES: dict[str, Any] = {
    # model.md, "Parameters (the paper's Table 1)"
    "plant.J_H": 1e-3, "plant.J_SW": 1e-2, "plant.J_S": 1e-2, "plant.J_M": 1e-3,
    "plant.K_T": 1000.0, "plant.belt_ratio": 1.0,
    "plant.m": 1385.0, "plant.I_z": 2065.0, "plant.l_f": 1.114, "plant.l_r": 1.436,
    "plant.steering_ratio": 15.0, "plant.C_f": 85000.0, "plant.C_r": 123000.0,
    "plant.v_x": 20.0, "plant.road_torque": "none", "plant.trail": 0.03, "plant.assist": 1.0,
    "plant.motor_torque_limit": None, "plant.tyre": "fiala", "plant.mu": 1.0,
    "human.k": 3.0, "human.b": 0.5,
    # model.md, "Interaction modes"
    "modes.assistive": 0.1, "modes.neutral": 1.0, "modes.active_safety": 10.0,
    # game.md, scenario `obstacle`
    "scenario.name": "obstacle", "scenario.offset": 3.5,
    "scenario.ramp_up": (20.0, 70.0), "scenario.ramp_down": (110.0, 160.0),
    "scenario.obstacle_x": 90.0, "scenario.obstacle_length": 4.5,
    "scenario.obstacle_width": 1.8, "scenario.ego_length": 4.5, "scenario.ego_width": 1.8,
    "scenario.duration": 9.0,
    # game.md, each agent's MPC and the closed loop
    "mpc.dt": 0.02, "mpc.sim_dt": 0.002, "mpc.n_predict": 100, "mpc.n_control": 20,
    "mpc.theta_max": 1.0, "human.w_theta": 1.0, "automation.w_theta": 1.0,
    # the paper's human weights [0.2, 0.8] (game.md, scenario)
    "human.w_R": 0.2, "human.w_L": 0.8,
    # game.md, C/GMRES: k_max = 10, zeta = 1/dt; IBR: the paper's 5 iterations
    "cgmres.k_max": 10, "cgmres.zeta_dt": 1.0, "ibr.max_iter": 5,
    # conventions.md: default grid 21 x 21
    "map.grid": 21,
    # adaptation.md: M_sub = 200 plant steps; the non-adaptive case is the default
    "adapt.hold_steps": 200, "adapt.policy": "fixed",
}

SECTIONS = ("plant", "human", "automation", "modes", "scenario", "mpc", "adapt")


def test_every_schema_key_has_a_rule_and_a_description() -> None:
    for key, (rule, desc) in SCHEMA.items():
        assert callable(rule), key
        assert isinstance(desc, str) and desc.strip(), key
        # section.name, or perception.<agent>.name (conflicts.md)
        assert key.count(".") == 1 or (key.startswith("perception.") and key.count(".") == 2), key


def test_interface_sections_present_in_schema() -> None:
    """interface.md: the keys live in plant.*, human.*, modes.*, scenario.*, mpc.*, ..."""
    present = {k.split(".")[0] for k in SCHEMA}
    assert set(SECTIONS) <= present


def test_default_file_sets_every_key(cfg: Config) -> None:
    import tomllib

    with open(models_dir() / "default.toml", "rb") as fh:
        raw = tomllib.load(fh)
    def keys(table: dict, prefix: str = "") -> set[str]:  # perception.<agent>.* nests
        out: set[str] = set()
        for k, v in table.items():
            out |= keys(v, f"{prefix}{k}.") if isinstance(v, dict) else {prefix + k}
        return out

    assert keys(raw) == set(SCHEMA)
    assert set(cfg.values) == set(SCHEMA)


@pytest.mark.parametrize("key", sorted(SPEC_VALUES))
def test_defaults_equal_spec(cfg: Config, key: str) -> None:
    want, got = SPEC_VALUES[key], cfg[key]
    if want is None or isinstance(want, str):
        assert got == want
    elif isinstance(want, tuple):
        assert tuple(got) == pytest.approx(want, rel=0, abs=0)
    else:
        assert got == pytest.approx(want, rel=1e-15, abs=0)
        assert type(got) is type(want), f"{key}: {type(got).__name__}"


def test_derived_timing_of_defaults(cfg: Config) -> None:
    """game.md: 5 prediction steps per move, 10 plant steps per update, 450 updates."""
    mpc = MPCSettings.from_config(cfg)
    assert mpc.block == 5
    assert mpc.steps_per_update == 10
    assert round(cfg["scenario.duration"] / cfg["mpc.dt"]) == 450
    assert cfg["adapt.hold_steps"] % mpc.steps_per_update == 0


def test_parameter_dataclass_defaults_match_config(cfg: Config) -> None:
    """The dataclasses' own defaults are the defaults file's values."""
    assert PlantParams() == PlantParams.from_config(cfg)
    assert MPCSettings() == MPCSettings.from_config(cfg)
    assert Scenario() == Scenario.from_config(cfg)
    z = Impedances.for_mode(cfg, "neutral")
    assert z == Impedances(3.0, 0.5, 3.0, 0.5)
    assert Impedances.for_mode(cfg, "assistive").ratio == pytest.approx(0.1)
    assert Impedances.for_mode(cfg, "active_safety").ratio == pytest.approx(10.0)


def test_plant_params_derived(cfg: Config) -> None:
    p = PlantParams.from_config(cfg)
    assert p.J1 == pytest.approx(1.1e-2)
    assert p.J2 == pytest.approx(1.1e-2)
    assert p.trail_gain == 0.0
    pt = PlantParams(road_torque="trail")
    assert pt.trail_gain == pytest.approx(-0.03 / 15.0)


# --------------------------------------------------------------- config files and presets
def test_preset_paper_literal(cfg: Config) -> None:
    lit = load_config("paper_literal")
    assert lit["mpc.dt"] == 0.002
    assert lit["mpc.sim_dt"] == 0.002
    assert MPCSettings.from_config(lit).steps_per_update == 1
    changed = {k for k in SCHEMA if lit[k] != cfg[k]}
    assert changed == {"mpc.dt"}


def test_preset_file_exists_beside_defaults() -> None:
    assert (models_dir() / "paper_literal.toml").is_file()


def test_config_file_over_defaults(tmp_path: Path, cfg: Config) -> None:
    f = tmp_path / "fast.toml"
    f.write_text('[plant]\nv_x = 15\ntyre = "linear"\n[mpc]\ntheta_max = "none"\n'
                 "[scenario]\nramp_up = [10, 60]\n")
    c = load_config(f)
    assert c["plant.v_x"] == 15.0 and isinstance(c["plant.v_x"], float)
    assert c["plant.tyre"] == "linear"
    assert c["mpc.theta_max"] is None
    assert c["scenario.ramp_up"] == (10.0, 60.0)
    for k in SCHEMA:
        if k not in ("plant.v_x", "plant.tyre", "mpc.theta_max", "scenario.ramp_up"):
            assert c[k] == cfg[k], k


def test_set_applies_after_config_file_and_in_order(tmp_path: Path) -> None:
    f = tmp_path / "c.toml"
    f.write_text("[plant]\nv_x = 15\n")
    c = load_config(f, ["plant.v_x=25", "plant.v_x=30"])
    assert c["plant.v_x"] == 30.0
    c = load_config(f, ["plant.v_x=25"], overrides={"plant.v_x": 12.5})
    assert c["plant.v_x"] == 12.5


def test_models_dir_env_override(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    text = (models_dir() / "default.toml").read_text().replace("v_x = 20.0", "v_x = 17.0")
    (tmp_path / "default.toml").write_text(text)
    monkeypatch.setenv("HSC_VERIFY_MODELS", str(tmp_path))
    assert load_config()["plant.v_x"] == 17.0


# ------------------------------------------------------------------------- --set parsing
@pytest.mark.parametrize(
    ("item", "key", "value"),
    [
        ("plant.v_x=15", "plant.v_x", 15),
        ("plant.v_x=15.5", "plant.v_x", 15.5),
        ("plant.K_T=1e4", "plant.K_T", 1e4),
        ("plant.J_H=-1e-3", "plant.J_H", -1e-3),
        ("mpc.theta_max=none", "mpc.theta_max", "none"),
        ('mpc.theta_max="none"', "mpc.theta_max", "none"),
        ("plant.road_torque=trail", "plant.road_torque", "trail"),
        ('plant.road_torque="trail"', "plant.road_torque", "trail"),
        ("scenario.ramp_up=[10, 60]", "scenario.ramp_up", [10, 60]),
        ("scenario.ramp_up=[10.5,60.25]", "scenario.ramp_up", [10.5, 60.25]),
        ("cgmres.fallback=true", "cgmres.fallback", True),
        ("  plant.m = 1400  ", "plant.m", 1400),
        ("a.b=c=d", "a.b", "c=d"),
        ("plant.tyre=linear", "plant.tyre", "linear"),
    ],
)
def test_parse_set(item: str, key: str, value: Any) -> None:
    k, v = parse_set(item)
    assert k == key
    assert v == value and type(v) is type(value)


def test_parse_set_nonfinite_numbers_are_numbers() -> None:
    assert math.isnan(parse_set("plant.m=nan")[1])
    assert parse_set("plant.m=inf")[1] == math.inf
    assert parse_set("plant.m=-inf")[1] == -math.inf


@pytest.mark.parametrize(
    ("sets", "key", "value"),
    [
        (["plant.v_x=15"], "plant.v_x", 15.0),
        (["mpc.theta_max=none"], "mpc.theta_max", None),
        (["mpc.theta_max=2.5"], "mpc.theta_max", 2.5),
        (["plant.motor_torque_limit=5"], "plant.motor_torque_limit", 5.0),
        (["plant.road_torque=trail"], "plant.road_torque", "trail"),
        (["scenario.ramp_up=[10, 60]"], "scenario.ramp_up", (10.0, 60.0)),
        (["cgmres.fallback=true"], "cgmres.fallback", True),
        (["mpc.n_predict=50", "mpc.n_control=10"], "mpc.n_control", 10),
        (["map.grid=2"], "map.grid", 2),
        (["scenario.obstacle_x=-5"], "scenario.obstacle_x", -5.0),
        (["plant.J_H=0"], "plant.J_H", 0.0),
        (["human.b=0"], "human.b", 0.0),
        (["adapt.policy=rule"], "adapt.policy", "rule"),
    ],
)
def test_set_accepted_and_normalised(sets: list[str], key: str, value: Any) -> None:
    c = load_config(sets=sets)
    assert c[key] == value and type(c[key]) is type(value)


def _toml_literal(v: Any) -> str:
    if v is None:
        return "none"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, tuple | list):
        return "[" + ", ".join(_toml_literal(e) for e in v) + "]"
    return repr(v)


def test_every_default_roundtrips_through_set(cfg: Config) -> None:
    """Each key given back its own default through --set is accepted unchanged."""
    sets = [f"{k}={_toml_literal(v)}" for k, v in cfg.values.items()]
    assert load_config(sets=sets).values == cfg.values


def test_to_toml_dict_roundtrips_through_a_file(cfg: Config, tmp_path: Path) -> None:
    c = cfg.with_values({"plant.v_x": 12.0, "mpc.theta_max": None})
    lines = []
    for sec, table in c.to_toml_dict().items():
        lines.append(f"[{sec}]")
        lines += [f"{k} = {_toml_literal(v)}" for k, v in table.items()]
    f = tmp_path / "round.toml"
    f.write_text("\n".join(lines) + "\n")
    assert load_config(f).values == c.values


# ---------------------------------------------------------------------------- immutability
def test_config_is_immutable(cfg: Config) -> None:
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.values = {}  # type: ignore[misc]
    with pytest.raises(TypeError):
        cfg.values["plant.m"] = 1.0  # type: ignore[index]
    c2 = cfg.replace(plant__m=1500.0)
    assert c2["plant.m"] == 1500.0
    assert cfg["plant.m"] == 1385.0
    assert load_config()["plant.m"] == 1385.0


def test_config_replace_is_validated(cfg: Config) -> None:
    with pytest.raises(ConfigError, match=r"plant\.m"):
        cfg.replace(plant__m=-1.0)
    with pytest.raises(ConfigError, match="unknown key"):
        cfg.with_values({"plant.mass": 1.0})


@pytest.mark.parametrize(
    ("obj", "attr"),
    [
        (PlantParams(), "m"),
        (Impedances(), "k_H"),
        (Weights(0.2, 0.8), "w_R"),
        (Scenario(), "offset"),
        (MPCSettings(), "dt"),
    ],
    ids=lambda o: type(o).__name__ if not isinstance(o, str) else o,
)
def test_parameter_dataclasses_are_frozen(obj: Any, attr: str) -> None:
    assert dataclasses.is_dataclass(obj)
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(obj, attr, 1.0)


def test_section_view(cfg: Config) -> None:
    s = cfg.section("mpc")
    assert s == {"dt": 0.02, "sim_dt": 0.002, "n_predict": 100, "n_control": 20,
                 "theta_max": 1.0, "prediction": "linear"}
    s["dt"] = 5.0  # a copy: the configuration does not change
    assert cfg["mpc.dt"] == 0.02


# ------------------------------------------------------------------------------ refusals
@dataclass(frozen=True)
class Bad:
    """One refused input: ``sets`` and/or a config ``file`` (text or a special)."""

    kind: str
    key: str
    value: str  # a fragment of how the value is shown in the message
    rule: str   # a fragment of the rule
    sets: tuple[str, ...] = ()
    file: str | None = None  # TOML text; "<missing>" or "<directory>" for specials
    extra: tuple[str, ...] = field(default=())

    @property
    def id(self) -> str:
        return f"{self.kind}:{self.key}"


def _b(kind: str, set_: str | None, key: str, value: str, rule: str, **kw: Any) -> Bad:
    return Bad(kind, key, value, rule, sets=(set_,) if set_ else (), **kw)


NUM = "must be a number"
FIN = "must be finite"
GT0 = "must be > 0"
GE0 = "must be >= 0"
UNK = "unknown key"

BAD: list[Bad] = [
    # unknown keys
    _b("unknown_key", "plant.foo=1", "plant.foo", "1", UNK),
    _b("unknown_section", "tyres.mu=1", "tyres.mu", "1", UNK),
    _b("key_without_section", "v_x=20", "v_x", "20", UNK),
    _b("key_wrong_case", "plant.k_t=1000", "plant.k_t", "1000", UNK),
    _b("key_too_deep", "plant.tyre.mu=1", "plant.tyre.mu", "1", UNK),
    _b("empty_key", "=5", "--set", "'=5'", "a key is required"),
    # wrong types
    _b("string_for_number", "plant.m=heavy", "plant.m", "'heavy'", NUM),
    _b("quoted_number_for_number", 'plant.m="1385"', "plant.m", "'1385'", NUM),
    _b("bool_for_number", "plant.K_T=true", "plant.K_T", "true", NUM),
    _b("list_for_number", "plant.v_x=[20, 30]", "plant.v_x", "[20, 30]", NUM),
    _b("table_for_number", "plant.m={a = 1}", "plant.m", "{'a': 1}", NUM),
    _b("date_for_number", "scenario.duration=1979-05-27", "scenario.duration", "1979-05-27",
       NUM),
    _b("number_for_choice", "plant.tyre=1", "plant.tyre", "1", "must be one of"),
    _b("bool_for_choice", "plant.road_torque=true", "plant.road_torque", "true",
       "must be one of"),
    _b("float_for_int", "mpc.n_predict=100.0", "mpc.n_predict", "100.0", "must be an integer"),
    _b("string_for_int", "mpc.n_control=twenty", "mpc.n_control", "'twenty'",
       "must be an integer"),
    _b("bool_for_int", "map.grid=true", "map.grid", "true", "must be an integer"),
    _b("number_for_bool", "cgmres.fallback=1", "cgmres.fallback", "1", "must be true or false"),
    _b("string_for_bool", "cgmres.fallback=yes", "cgmres.fallback", "'yes'",
       "must be true or false"),
    _b("bad_string_for_none_or_number", "mpc.theta_max=None", "mpc.theta_max", "'None'",
       "must be a number or 'none'"),
    _b("string_for_interval", "scenario.ramp_up=early", "scenario.ramp_up", "'early'",
       "list of two numbers"),
    _b("number_for_interval", "scenario.ramp_up=20", "scenario.ramp_up", "20",
       "list of two numbers"),
    # non-finite numbers
    _b("nan", "plant.v_x=nan", "plant.v_x", "nan", FIN),
    _b("inf", "plant.m=inf", "plant.m", "inf", FIN),
    _b("minus_inf", "plant.C_f=-inf", "plant.C_f", "-inf", FIN),
    _b("overflow_to_inf", "plant.I_z=1e400", "plant.I_z", "inf", FIN),
    _b("nan_for_none_or_number", "mpc.theta_max=nan", "mpc.theta_max", "nan", FIN),
    _b("nan_in_interval", "scenario.ramp_up=[20, nan]", "scenario.ramp_up", "nan", FIN),
    _b("nan_without_lower_bound", "scenario.obstacle_x=nan", "scenario.obstacle_x", "nan", FIN),
    # physical ranges
    *[_b("negative_inertia", f"plant.{j}=-1e-3", f"plant.{j}", "-0.001", "must be >")
      for j in ("J_H", "J_SW", "J_S", "J_M")],
    _b("zero_wheel_inertia", "plant.J_SW=0", "plant.J_SW", "0", GT0),
    _b("zero_shaft_inertia", "plant.J_S=0", "plant.J_S", "0", GT0),
    _b("zero_stiffness", "plant.K_T=0", "plant.K_T", "0", GT0),
    _b("negative_stiffness", "plant.K_T=-1000", "plant.K_T", "-1000", GT0),
    _b("negative_mass", "plant.m=-1385", "plant.m", "-1385", GT0),
    _b("zero_mass", "plant.m=0", "plant.m", "0", GT0),
    _b("negative_yaw_inertia", "plant.I_z=-2065", "plant.I_z", "-2065", GT0),
    _b("zero_speed", "plant.v_x=0", "plant.v_x", "0", GT0),
    _b("negative_speed", "plant.v_x=-20", "plant.v_x", "-20", GT0),
    _b("negative_axle_distance", "plant.l_f=-1.114", "plant.l_f", "-1.114", GT0),
    _b("zero_cornering_stiffness", "plant.C_r=0", "plant.C_r", "0", GT0),
    _b("zero_belt_ratio", "plant.belt_ratio=0", "plant.belt_ratio", "0", GT0),
    _b("negative_steering_ratio", "plant.steering_ratio=-15", "plant.steering_ratio", "-15",
       GT0),
    _b("negative_trail", "plant.trail=-0.03", "plant.trail", "-0.03", GE0),
    _b("zero_friction", "plant.mu=0", "plant.mu", "0", GT0),
    _b("nonpositive_torque_limit", "plant.motor_torque_limit=-5", "plant.motor_torque_limit",
       "-5", GT0),
    _b("negative_damping", "human.b=-0.5", "human.b", "-0.5", GE0),
    _b("zero_human_stiffness", "human.k=0", "human.k", "0", GT0),
    _b("negative_path_weight", "human.w_R=-0.2", "human.w_R", "-0.2", GE0),
    _b("zero_effort_weight", "automation.w_theta=0", "automation.w_theta", "0", GT0),
    _b("zero_mode_ratio", "modes.neutral=0", "modes.neutral", "0", GT0),
    _b("negative_mode_ratio", "modes.assistive=-0.1", "modes.assistive", "-0.1", GT0),
    _b("zero_offset", "scenario.offset=0", "scenario.offset", "0", GT0),
    _b("negative_obstacle_width", "scenario.obstacle_width=-1.8", "scenario.obstacle_width",
       "-1.8", GT0),
    _b("zero_duration", "scenario.duration=0", "scenario.duration", "0", GT0),
    _b("negative_threshold", "map.eps_comp=-0.1", "map.eps_comp", "-0.1", GE0),
    _b("zero_reward_scale", "adapt.reward_scale=0", "adapt.reward_scale", "0", GT0),
    # horizon and timing
    _b("n_c_not_dividing_n_p", "mpc.n_control=30", "mpc.n_control", "30", "must divide"),
    _b("n_c_not_dividing_n_p", "mpc.n_predict=101", "mpc.n_control", "20",
       "must divide mpc.n_predict = 101"),
    _b("int_below_minimum", "mpc.n_control=0", "mpc.n_control", "0", ">= 1"),
    _b("int_below_minimum", "mpc.n_predict=-100", "mpc.n_predict", "-100", ">= 1"),
    _b("int_below_minimum", "ibr.max_iter=0", "ibr.max_iter", "0", ">= 1"),
    _b("int_below_minimum", "cgmres.k_max=0", "cgmres.k_max", "0", ">= 1"),
    _b("grid_below_two", "map.grid=1", "map.grid", "1", ">= 2"),
    _b("grid_below_two", "map.grid=0", "map.grid", "0", ">= 2"),
    _b("sim_dt_not_dividing_dt", "mpc.sim_dt=0.003", "mpc.sim_dt", "0.003", "must divide mpc.dt"),
    _b("sim_dt_longer_than_dt", "mpc.sim_dt=0.04", "mpc.sim_dt", "0.04", "must divide mpc.dt"),
    _b("duration_not_whole_updates", "scenario.duration=9.005", "scenario.duration", "9.005",
       "whole number of mpc.dt"),
    _b("theta_max_zero", "mpc.theta_max=0", "mpc.theta_max", "0", GT0),
    _b("theta_max_negative", "mpc.theta_max=-1", "mpc.theta_max", "-1", GT0),
    _b("zeta_dt_outside_0_2", "cgmres.zeta_dt=0", "cgmres.zeta_dt", "0", GT0),
    _b("zeta_dt_outside_0_2", "cgmres.zeta_dt=2", "cgmres.zeta_dt", "2", "must be < 2"),
    _b("zeta_dt_outside_0_2", "cgmres.zeta_dt=-1", "cgmres.zeta_dt", "-1", GT0),
    _b("zeta_dt_outside_0_2", "cgmres.zeta_dt=2.5", "cgmres.zeta_dt", "2.5", "must be < 2"),
    _b("hold_steps_not_whole_updates", "adapt.hold_steps=205", "adapt.hold_steps", "205",
       "whole number of game updates"),
    _b("int_below_minimum", "adapt.hold_steps=0", "adapt.hold_steps", "0", ">= 1"),
    _b("rtol_outside_0_1", "sim.rtol=1", "sim.rtol", "1", "must be < 1"),
    _b("rtol_outside_0_1", "sim.rtol=1.5", "sim.rtol", "1.5", "must be < 1"),
    _b("rtol_outside_0_1", "sim.rtol=0", "sim.rtol", "0", GT0),
    _b("zero_atol", "sim.atol=0", "sim.atol", "0", GT0),
    _b("zero_step", "cgmres.fd_step=0", "cgmres.fd_step", "0", GT0),
    # interval lists
    _b("interval_wrong_length", "scenario.ramp_up=[20]", "scenario.ramp_up", "[20]",
       "list of two numbers"),
    _b("interval_wrong_length", "scenario.ramp_down=[110, 130, 160]", "scenario.ramp_down",
       "[110, 130, 160]", "list of two numbers"),
    _b("interval_wrong_length", "scenario.ramp_up=[]", "scenario.ramp_up", "[]",
       "list of two numbers"),
    _b("interval_decreasing", "scenario.ramp_up=[70, 20]", "scenario.ramp_up", "[70, 20]",
       "end must be greater than start"),
    _b("interval_empty", "scenario.ramp_down=[120, 120]", "scenario.ramp_down", "[120, 120]",
       "end must be greater than start"),
    _b("interval_non_numeric", 'scenario.ramp_up=["a", "b"]', "scenario.ramp_up",
       "['a', 'b']", "list of two numbers"),
    _b("interval_bool_entries", "scenario.ramp_up=[true, false]", "scenario.ramp_up",
       "[True, False]", "list of two numbers"),
    _b("ramp_down_before_ramp_up", "scenario.ramp_down=[60, 160]", "scenario.ramp_down",
       "[60", "must start at or after the end of scenario.ramp_up"),
    # bad choices
    _b("bad_choice", "plant.tyre=pacejka", "plant.tyre", "'pacejka'",
       "must be one of 'fiala', 'linear'"),
    _b("bad_choice", "plant.road_torque=aligning", "plant.road_torque", "'aligning'",
       "must be one of 'none', 'trail'"),
    _b("bad_choice", "adapt.policy=ppo", "adapt.policy", "'ppo'", "must be one of"),
    _b("bad_choice", "scenario.name=highway", "scenario.name", "'highway'", "must be one of"),
    _b("bad_choice_case", "plant.tyre=Fiala", "plant.tyre", "'Fiala'", "must be one of"),
    # conflicts.md: perception and road disturbance
    _b("delay_not_whole_updates", "perception.human.delay=0.013", "perception.human.delay",
       "0.013", "must be a whole number of mpc.dt = 0.02"),
    _b("delay_not_whole_updates", "perception.automation.delay=0.25",
       "perception.automation.delay", "0.25", "must be a whole number of mpc.dt"),
    _b("negative_delay", "perception.human.delay=-0.02", "perception.human.delay", "-0.02",
       GE0),
    _b("negative_offset_scale", "perception.automation.offset_scale=-0.5",
       "perception.automation.offset_scale", "-0.5", GE0),
    _b("nan_offset_scale", "perception.human.offset_scale=nan",
       "perception.human.offset_scale", "nan", FIN),
    _b("string_for_x_shift", "perception.automation.x_shift=early",
       "perception.automation.x_shift", "'early'", NUM),
    _b("string_for_detect_distance", "perception.human.detect_distance=far",
       "perception.human.detect_distance", "'far'", "must be a number or 'none'"),
    _b("negative_detect_distance", "perception.automation.detect_distance=-5",
       "perception.automation.detect_distance", "-5", GE0),
    _b("unknown_agent", "perception.driver.delay=0", "perception.driver.delay", "0", UNK),
    _b("bad_choice", "disturbance.kind=gust", "disturbance.kind", "'gust'",
       "must be one of 'none', 'torque', 'crosswind'"),
    _b("negative_disturbance_duration", "disturbance.duration=-1", "disturbance.duration",
       "-1", GE0),
    _b("negative_disturbance_start", "disturbance.start=-0.5", "disturbance.start", "-0.5",
       GE0),
    _b("string_for_amplitude", "disturbance.amplitude=strong", "disturbance.amplitude",
       "'strong'", NUM),
    _b("inf_lever", "disturbance.lever=inf", "disturbance.lever", "inf", FIN),
    Bad("delay_not_whole_updates_in_file", "perception.human.delay", "0.05",
        "whole number of mpc.dt", file="[perception.human]\ndelay = 0.05\n"),
    # malformed --set
    _b("set_without_equals", "plant.m", "--set", "'plant.m'", "KEY=VALUE"),
    _b("set_empty_value", "plant.m=", "plant.m", "''", "a value is required"),
    _b("set_blank_value", "plant.m=   ", "plant.m", "''", "a value is required"),
    # config files
    Bad("missing_config_file", "--config", "does-not-exist.toml", "file not found",
        file="<missing>"),
    Bad("config_is_directory", "--config", "configs", "is a directory", file="<directory>"),
    Bad("invalid_toml", "--config", "invalid_toml-", "not valid TOML", file="[plant\nm = 1\n"),
    Bad("invalid_toml", "--config", "invalid_toml-", "not valid TOML", file="[plant]\nm = \n"),
    Bad("invalid_toml", "--config", "invalid_toml-", "not valid TOML",
        file="[plant]\nm = 1\nm = 2\n"),
    Bad("unknown_key_in_file", "plant.foo", "1", "unknown key (in", file="[plant]\nfoo = 1\n"),
    Bad("unknown_section_in_file", "tyres.mu", "1", "unknown key (in", file="[tyres]\nmu = 1\n"),
    Bad("unknown_top_level_key_in_file", "v_x", "20", "unknown key (in", file="v_x = 20\n"),
    Bad("bad_value_in_file", "plant.m", "-1", GT0, file="[plant]\nm = -1\n"),
    Bad("bad_value_in_file", "mpc.n_control", "7", "must divide",
        file="[mpc]\nn_control = 7\n"),
    Bad("bad_set_over_good_file", "plant.K_T", "nan", FIN, file="[plant]\nK_T = 900\n",
        sets=("plant.K_T=nan",)),
]


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("configs")


def _args(b: Bad, where: Path) -> tuple[str | None, list[str]]:
    """(config path or None, sets) for one bad input; writes its file under ``where``."""
    cfg_path: str | None = None
    if b.file == "<missing>":
        cfg_path = str(where / "does-not-exist.toml")
    elif b.file == "<directory>":
        cfg_path = str(where)
    elif b.file is not None:
        p = where / f"{b.kind}-{BAD.index(b)}.toml"
        p.write_text(b.file)
        cfg_path = str(p)
    return cfg_path, list(b.sets)


def _check_message(msg: str, b: Bad) -> None:
    assert "\n" not in msg
    assert msg.startswith(f"{b.key} = "), msg
    assert b.value in msg, msg
    assert b.rule in msg, msg


def test_at_least_thirty_refusal_kinds() -> None:
    kinds = {b.kind for b in BAD} | {c[0] for c in CLI_ONLY}
    assert len(kinds) >= 30, sorted(kinds)


@pytest.mark.parametrize("b", BAD, ids=[b.id for b in BAD])
def test_refused_by_load_config(b: Bad, files: Path) -> None:
    path, sets = _args(b, files)
    with pytest.raises(ConfigError) as ei:
        load_config(path, sets)
    e = ei.value
    assert e.key == b.key
    _check_message(str(e), b)


def _main(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    """Run the CLI in-process; (exit status, stdout, stderr)."""
    try:
        status = cli_module.main(argv)
    except SystemExit as exc:  # argparse errors
        status = exc.code if isinstance(exc.code, int) else 1
    out, err = capsys.readouterr()
    return status, out, err


def _check_cli_refusal(status: int, out: str, err: str) -> str:
    assert status == 2, err
    assert out == ""
    assert "Traceback" not in err
    assert err.endswith("\n") and err.count("\n") == 1, repr(err)
    assert err.startswith("hsc-verify"), err
    return err


@pytest.mark.parametrize("b", BAD, ids=[b.id for b in BAD])
def test_refused_by_cli_in_process(b: Bad, files: Path, capsys: pytest.CaptureFixture[str]
                                   ) -> None:
    path, sets = _args(b, files)
    argv = ["simulate", "--mode", "neutral", "--json"]
    if path is not None:
        argv += ["--config", path]
    for s in sets:
        argv += ["--set", s]
    err = _check_cli_refusal(*_main(argv, capsys))
    assert "error: " in err
    _check_message(err.split("error: ", 1)[1].rstrip("\n"), b)


#: Refusals of the command line itself (argparse): kind, argv, fragments of the message.
CLI_ONLY: list[tuple[str, list[str], tuple[str, ...]]] = [
    ("bad_mode_name", ["simulate", "--mode", "sport"], ("--mode", "'sport'")),
    ("w_hr_above_one", ["simulate", "--w-hr", "1.5"], ("--w-hr", "1.5", "[0, 1]")),
    ("w_hr_negative", ["simulate", "--w-hr", "-0.1"], ("--w-hr", "-0.1", "[0, 1]")),
    ("w_hr_non_numeric", ["simulate", "--w-hr", "abc"], ("--w-hr", "'abc'", "must be a number")),
    ("w_hr_nan", ["simulate", "--w-hr", "nan"], ("--w-hr", "nan", "[0, 1]")),
    ("w_ar_above_one", ["simulate", "--w-ar", "2"], ("--w-ar", "2", "[0, 1]")),
    ("w_hr_missing_value", ["simulate", "--w-hr"], ("--w-hr",)),
    ("bad_solver", ["simulate", "--solver", "newton"], ("--solver", "'newton'")),
    ("bad_plant", ["simulate", "--plant", "rigid"], ("--plant", "'rigid'")),
    ("bad_policy_option", ["simulate", "--policy", "ppo"], ("--policy", "'ppo'")),
    ("unknown_option", ["simulate", "--speed", "3"], ("--speed",)),
    ("unknown_command", ["fly"], ("'fly'",)),
    ("missing_command", [], ("command",)),
]


@pytest.mark.parametrize(("kind", "argv", "frags"), CLI_ONLY, ids=[c[0] for c in CLI_ONLY])
def test_cli_argument_refusals(kind: str, argv: list[str], frags: tuple[str, ...],
                               capsys: pytest.CaptureFixture[str]) -> None:
    err = _check_cli_refusal(*_main([*argv, "--json"] if argv else argv, capsys))
    for f in frags:
        assert f in err, err


def test_bad_mode_refused_by_the_library(cfg: Config) -> None:
    with pytest.raises(ConfigError) as ei:
        Impedances.for_mode(cfg, "sport")
    assert ei.value.key == "--mode"
    assert "'sport'" in str(ei.value) and all(m in str(ei.value) for m in MODES)
    from hsc_verify.sim import Setup

    with pytest.raises(ConfigError):
        Setup.build(cfg, "sport")


@pytest.mark.parametrize("w", [-0.1, 1.5, math.nan, math.inf])
def test_convention_weight_outside_unit_interval_refused(w: float) -> None:
    with pytest.raises(ConfigError) as ei:
        Weights.convention(w)
    assert ei.value.key == "w_R" and "[0, 1]" in str(ei.value)


@pytest.mark.parametrize(
    ("ctor", "key"),
    [
        (lambda: PlantParams(K_T=-1.0), "plant.K_T"),
        (lambda: PlantParams(J_S=math.nan), "plant.J_S"),
        (lambda: Impedances(k_A=-3.0), "impedance k_A"),
        (lambda: Weights(-0.1, 0.5), "weight w_R"),
        (lambda: Scenario(ramp_up=(70.0, 20.0)), "scenario.ramp_up"),
        (lambda: MPCSettings(n_control=30), "mpc.n_control"),
        (lambda: MPCSettings(sim_dt=0.003), "mpc.sim_dt"),
    ],
)
def test_parameter_dataclasses_validate_at_construction(ctor: Any, key: str) -> None:
    with pytest.raises(ConfigError) as ei:
        ctor()
    assert ei.value.key == key


#: A handful of refusals through the real console script (separate processes).
SUBPROCESS_CASES: list[tuple[list[str], str]] = [
    (["--set", "plant.foo=1"], "plant.foo"),
    (["--set", "plant.J_M=-1e-3", "--set", "plant.m=nan"], "plant.J_M"),
    (["--config", "/nonexistent/hsc.toml"], "--config"),
    (["--w-hr", "1.5"], "--w-hr"),
    # conflicts.md: refused when the model is built, not by the key's own rule
    (["--set", "perception.automation.delay=9.5"], "perception.automation.delay"),
]


def test_refusals_through_console_script(cli: Path) -> None:
    with contextlib.ExitStack() as stack:
        procs = [(stack.enter_context(spawned([cli, "simulate", *args, "--json"],
                                              stdout=subprocess.PIPE, stderr=subprocess.PIPE)),
                  key) for args, key in SUBPROCESS_CASES]
        results = [(p.communicate(timeout=120), p.returncode, key) for p, key in procs]
    for (out, err), returncode, key in results:
        assert returncode == 2, err
        assert out == ""
        assert "Traceback" not in err
        assert err.count("\n") == 1 and err.endswith("\n"), repr(err)
        assert key in err


# ------------------------------------------------------- property: random bad values
#: The choice keys and their options (interface.md / model.md / adaptation.md).
CHOICES: dict[str, tuple[str, ...]] = {
    "plant.road_torque": ("none", "trail"),
    "plant.tyre": ("fiala", "linear"),
    "scenario.name": ("obstacle",),
    "adapt.policy": ("fixed", "rule", "ddpg", "bisection", "infer", "clairvoyant"),
    "estimation.automation_game": ("true", "belief"),  # estimation.md (TOML's bare true too)
    "estimation.point": ("hybrid", "mean", "map"),
    "estimation.theta_H_model": ("jump", "random_walk"),  # estimate/state.py
    "adapt.action": ("belief_residual", "absolute"),  # adapt/action.py
    "disturbance.kind": ("none", "torque", "crosswind"),  # conflicts.md
    "mpc.prediction": ("linear", "nonlinear"),  # nonlinear_game.md
    "nlgame.ipopt_hessian": ("limited-memory", "exact"),  # game/nl_game.py
    "driver.model": ("game", "two_point", "replay"),  # drivers.md
    "adapt.robust_fallback": ("hold", "bisection", "yield"),  # adapt/robust.py
    # "robust" and action "robust_residual" only go together (a cross-key rule, tested in
    # tests/hsc_verify/adapt/test_population_training.py): alone each is refused
    "adapt.observation": ("belief",),
}
#: Numeric keys with an open upper bound (game.md: 0 < zeta dt < 2; a relative
#: tolerance below 1).
UPPER_OPEN: dict[str, float] = {"cgmres.zeta_dt": 2.0, "sim.rtol": 1.0}
#: Numeric keys with a closed upper bound (adaptation.md: a discount factor and
#: a soft-update factor in (0, 1]; the OU mean attraction per decision in [0, 1]).
UPPER_CLOSED: dict[str, float] = {"adapt.gamma": 1.0, "adapt.tau": 1.0, "adapt.ou_theta": 1.0}


def _accepts(key: str, v: Any) -> bool:
    try:
        SCHEMA[key][0](key, v)
    except ConfigError:
        return False
    return True


#: Keys of their own shapes: a file name, likelihood temperatures (estimation.md).
OWN_KINDS: dict[str, str] = {"driver.file": "path", "estimation.confidence_levels": "levels"}


def _kind(key: str, default: Any) -> str:
    if key in OWN_KINDS:
        return OWN_KINDS[key]
    if isinstance(default, bool):
        return "bool"
    if isinstance(default, str):
        return "choice"
    if isinstance(default, int):
        return "int"
    if isinstance(default, tuple):
        return "interval"
    return "number"  # float or None


def test_schema_kinds_are_covered(cfg: Config) -> None:
    """The property below knows every rule's shape: its tables match the schema."""
    kinds = {k: _kind(k, cfg[k]) for k in SCHEMA}
    assert {k for k, v in kinds.items() if v == "choice"} == set(CHOICES)
    for k, opts in CHOICES.items():
        assert all(_accepts(k, o) for o in opts), k
    big = {k for k, v in kinds.items() if v == "number" and not _accepts(k, 1e6)}
    assert set(UPPER_OPEN) | set(UPPER_CLOSED) <= big
    # issue 13: every number has a physical range, so nothing near the top of
    # the float range reaches the derived model
    assert all(not _accepts(k, 1e300) for k, v in kinds.items() if v == "number")
    for k, hi in UPPER_OPEN.items():
        assert _accepts(k, hi * (1 - 1e-9)) and not _accepts(k, hi)
    for k, hi in UPPER_CLOSED.items():
        assert _accepts(k, hi) and not _accepts(k, hi * (1 + 1e-9))


_ANY_JUNK = st.one_of(
    st.none(),
    st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
    st.lists(st.floats(allow_nan=False), min_size=1, max_size=1),
)
_NONFINITE = st.sampled_from([math.nan, math.inf, -math.inf])


def _bad_values(key: str, default: Any) -> st.SearchStrategy[Any]:
    kind = _kind(key, default)
    if kind == "path":  # a non-empty string or 'none'
        return st.one_of(st.integers(), st.floats(), st.booleans(),
                         st.sampled_from(["", "   "]), st.lists(st.text(), max_size=2))
    if kind == "levels":  # distinct numbers in (0, 1], one of them 1
        return st.one_of(
            st.lists(st.floats(0.01, 0.99), min_size=1, max_size=4),  # no 1
            st.lists(st.floats(0.01, 0.99), max_size=3).map(lambda v: [1.0, *v, 0.0]),
            st.lists(st.floats(1.01, 1e6), min_size=1, max_size=3).map(lambda v: [1.0, *v]),
            st.just([1.0, 1.0]), st.just([]), st.floats(), st.text(max_size=4), st.none(),
        )
    if kind == "bool":
        return st.one_of(st.integers(-5, 5), st.floats(), st.text(max_size=5), _ANY_JUNK)
    if kind == "choice":
        opts = CHOICES[key]
        return st.one_of(st.text(max_size=12).filter(lambda s: s not in opts),
                         st.floats(), st.integers(-10, 10),
                         st.booleans().filter(lambda v: not _accepts(key, v)), _ANY_JUNK)
    if kind == "int":
        lo = min(n for n in range(-3, 10) if _accepts(key, n))
        return st.one_of(st.integers(max_value=lo - 1), st.floats(), st.booleans(),
                         st.text(max_size=5), _ANY_JUNK)
    if kind == "interval":
        fin = st.floats(-1e6, 1e6)
        return st.one_of(
            st.lists(fin, max_size=5).filter(lambda v: len(v) != 2),
            st.tuples(fin, fin).map(lambda ab: [max(ab), min(ab)]),  # decreasing or empty
            st.tuples(_NONFINITE, fin).map(list),
            st.tuples(fin, _NONFINITE).map(list),
            st.tuples(st.text(max_size=3), fin).map(list),
            st.tuples(fin, st.booleans()).map(list),
            fin, st.text(max_size=5), st.none(),
        )
    # number (float rule, possibly 'none' allowed)
    none_ok = _accepts(key, None)
    options: list[st.SearchStrategy[Any]] = [_NONFINITE, st.booleans(), _ANY_JUNK]
    options.append(st.text(max_size=6).filter(lambda s: not (none_ok and s == "none")))
    if not _accepts(key, 0.0):
        options += [st.just(0.0), st.floats(-1e300, -1e-300), st.integers(-10**6, 0)]
    elif not _accepts(key, -1.0):
        options += [st.floats(-1e300, -1e-300), st.integers(-10**6, -1)]
    options.append(st.floats(1e300, 1.7e308))  # every number has a physical range (issue 13)
    if key in UPPER_OPEN:
        hi = UPPER_OPEN[key]
        options += [st.floats(hi, 1e300), st.integers(math.ceil(hi), 10**6)]
    if key in UPPER_CLOSED:
        hi = UPPER_CLOSED[key]
        options += [st.floats(hi, 1e300, exclude_min=True), st.integers(math.floor(hi) + 1, 10**6)]
    if none_ok:
        options = [o.filter(lambda v: v is not None) for o in options]
    return st.one_of(options)


@st.composite
def _bad_item(draw: st.DrawFn) -> tuple[str, Any]:
    cfg = load_config()
    key = draw(st.sampled_from(sorted(SCHEMA)))
    return key, draw(_bad_values(key, cfg[key]))


@given(_bad_item())
def test_random_bad_value_refused_naming_its_key(item: tuple[str, Any]) -> None:
    key, value = item
    assert not _accepts(key, value), f"strategy produced an acceptable value for {key}"
    with pytest.raises(ConfigError) as ei:
        load_config(overrides={key: value})
    assert ei.value.key == key
    msg = str(ei.value)
    assert msg.startswith(f"{key} = ") and "\n" not in msg


@given(_bad_item())
def test_random_bad_value_refused_by_with_values(item: tuple[str, Any]) -> None:
    key, value = item
    with pytest.raises(ConfigError) as ei:
        load_config().with_values({key: value})
    assert ei.value.key == key


# ------------------------------------------- former library bugs (regression tests)
def test_huge_integer_refused_cleanly() -> None:
    with pytest.raises(ConfigError) as ei:
        load_config(sets=["plant.m=1" + "0" * 400])
    assert ei.value.key == "plant.m"


def test_non_utf8_config_file_refused_cleanly(tmp_path: Path) -> None:
    f = tmp_path / "binary.toml"
    f.write_bytes(b"\xff\xfe\x00[plant]\n")
    with pytest.raises(ConfigError) as ei:
        load_config(f)
    assert ei.value.key == "--config"


def test_huge_integer_refused_by_cli(capsys: pytest.CaptureFixture[str]) -> None:
    _check_cli_refusal(*_main(["simulate", "--set", "plant.m=1" + "0" * 400], capsys))


def test_non_utf8_config_file_refused_by_cli(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "binary.toml"
    f.write_bytes(b"\xff\xfe\x00[plant]\n")
    _check_cli_refusal(*_main(["simulate", "--config", str(f)], capsys))


def test_absurd_horizon_refused_before_computation() -> None:
    with pytest.raises(ConfigError) as ei:
        load_config(sets=["mpc.n_predict=1" + "0" * 30, "mpc.n_control=1"])
    assert ei.value.key == "mpc.n_predict"


def test_numpy_scalars_in_overrides() -> None:
    """Typed overrides: numpy floats are numbers; numpy ints are refused cleanly, not crashed."""
    c = load_config(overrides={"plant.m": np.float64(1400.0)})
    assert c["plant.m"] == 1400.0 and type(c["plant.m"]) is float
    try:
        c = load_config(overrides={"map.grid": np.int64(5)})
    except ConfigError as e:
        assert e.key == "map.grid"
    else:
        assert c["map.grid"] == 5


if __name__ == "__main__":  # pragma: no cover
    sys.exit(pytest.main([__file__, "-q"]))


def test_config_errors_survive_pickling() -> None:
    """A refusal raised in a sweep worker reaches the parent intact (type and message)."""
    import pickle

    from hsc_verify.adapt.checkpoint import CheckpointError

    for err in (ConfigError("plant.m", -1, "must be > 0"),
                CheckpointError("/x/policy.json", "obs_dim = 17, expected 21")):
        back = pickle.loads(pickle.dumps(err))
        assert type(back) is type(err)
        assert str(back) == str(err) and (back.key, back.value, back.rule) == (
            err.key, err.value, err.rule)


# ------------------------------------------- conflicts.md: refusals at Setup.build
@pytest.mark.parametrize(("sets", "key"), [
    (["perception.human.delay=9.0"], "perception.human.delay"),          # = duration
    (["perception.automation.delay=9.5"], "perception.automation.delay"),  # > duration
    (["scenario.duration=2.0", "perception.human.delay=2.0"], "perception.human.delay"),
    (["scenario.duration=2.0", "perception.automation.delay=3.0"],
     "perception.automation.delay"),
])
def test_delay_not_shorter_than_the_run_refused(sets: list[str], key: str,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    """A delay >= scenario.duration passes the key's own rule (whole updates, <= 10 s) and
    is refused when the mode's model is built: a ConfigError naming the key; through the
    command line exit 2 with one line."""
    from hsc_verify.sim import Setup

    cfg = load_config(sets=sets)
    with pytest.raises(ConfigError) as ei:
        Setup.build(cfg, "neutral")
    assert ei.value.key == key
    msg = str(ei.value)
    assert msg.startswith(f"{key} = ") and "scenario.duration" in msg and "\n" not in msg
    argv = ["simulate", "--mode", "neutral", "--json"]
    for item in sets:
        argv += ["--set", item]
    err = _check_cli_refusal(*_main(argv, capsys))
    assert f"error: {key} = " in err


def test_delay_just_shorter_than_the_run_accepted() -> None:
    from hsc_verify.sim import Setup

    s = Setup.build(load_config(sets=["perception.human.delay=8.98"]), "neutral")
    assert s.perceptions[0].delay_updates(s.mpc.dt) == 449


@pytest.mark.parametrize(("sets", "key", "value"), [
    (["perception.human.detect_distance=none"], "perception.human.detect_distance", None),
    (["perception.human.detect_distance=40"], "perception.human.detect_distance", 40.0),
    (["perception.automation.offset_scale=0"], "perception.automation.offset_scale", 0.0),
    (["perception.automation.x_shift=-30"], "perception.automation.x_shift", -30.0),
    (["perception.human.delay=0.4"], "perception.human.delay", 0.4),
    (["mpc.dt=0.01", "mpc.sim_dt=0.001", "perception.human.delay=0.03"],
     "perception.human.delay", 0.03),
    (["disturbance.kind=crosswind"], "disturbance.kind", "crosswind"),
    (["disturbance.amplitude=-4000"], "disturbance.amplitude", -4000.0),
])
def test_conflict_keys_accepted_and_normalised(sets: list[str], key: str, value: Any) -> None:
    c = load_config(sets=sets)
    assert c[key] == value and type(c[key]) is type(value)


def test_delay_whole_number_of_the_configured_dt() -> None:
    """The delay rule follows mpc.dt: 0.03 s is 3 updates of 0.01 s but not of 0.02 s."""
    with pytest.raises(ConfigError) as ei:
        load_config(sets=["perception.automation.delay=0.03"])
    assert ei.value.key == "perception.automation.delay"
    assert "0.02" in str(ei.value)


def test_a_shown_path_is_repository_relative_inside_it_and_as_given_outside(tmp_path) -> None:
    from hsc_verify.config import models_dir, shown_path

    assert shown_path(models_dir() / "ddpg_default") == "models/ddpg_default"
    assert shown_path(tmp_path / "ck") == str(tmp_path / "ck")
