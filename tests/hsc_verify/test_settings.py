"""The settings base (:mod:`hsc_verify.settings`): every settings dataclass obeys the schema.

Properties over the whole schema, not examples: each settings dataclass's
keyed fields name schema keys, its unkeyed fields are exactly the ones
listed here (a misspelt key would silently go unchecked), ``from_config``
reads every keyed field from its key, and for every key a value its rule
refuses is refused by the dataclass with the rule's own one-line message.
"""

from __future__ import annotations

import math
from dataclasses import MISSING, dataclass, fields, is_dataclass
from typing import Any

import pytest

from hsc_verify.adapt.ddpg import DDPGSettings
from hsc_verify.config import SCHEMA, ConfigError, load_config
from hsc_verify.estimate.settings import FilterSettings, IntentSettings, SensorSettings
from hsc_verify.game.nl_game import NLGameSettings
from hsc_verify.params import Impedances, MPCSettings, PlantParams, Weights
from hsc_verify.scenario.disturbance import Disturbance
from hsc_verify.scenario.obstacle import Scenario
from hsc_verify.settings import Checked, Settings
from hsc_verify.sim.own_game import DriverDeviations
from hsc_verify.sim.two_point import TwoPointSettings
from hsc_verify.solvers.cgmres import CGMRESSettings
from hsc_verify.solvers.ibr import IBRSettings
from hsc_verify.solvers.nl_cgmres import NLCGMRESSettings
from hsc_verify.solvers.nl_ibr import NLIBRSettings
from hsc_verify.solvers.nl_newton import NLNewtonSettings

#: Every checked dataclass and its fields that are not configuration keys.
UNKEYED: dict[type[Checked], set[str]] = {
    PlantParams: set(), Impedances: set(), Weights: set(), MPCSettings: set(),
    Scenario: set(), Disturbance: set(),
    SensorSettings: set(), FilterSettings: set(), IntentSettings: set(),
    NLGameSettings: set(), DDPGSettings: set(),
    IBRSettings: {"qp_tol"},
    CGMRESSettings: {"scaling", "boundary_fraction", "jvp", "gmres_rtol", "newton_tol"},
    NLCGMRESSettings: {"boundary_fraction", "gmres_rtol", "newton_tol", "preconditioner"},
    NLIBRSettings: set(), NLNewtonSettings: set(),
    DriverDeviations: set(), TwoPointSettings: set(),
}
#: The keys of those sections that no settings dataclass reads (the closed loop does).
ELSEWHERE = {"adapt.policy", "adapt.switch_to", "adapt.robust_fallback",
             "adapt.robust_threshold", "adapt.robust_margin", "adapt.robust_persist",
             "adapt.robust_beyond", "estimation.enabled", "nlgame.gap_every",
             "driver.model", "driver.file"}
#: Candidate values, the first that a key's rule refuses is tried on the dataclass.
_BAD: tuple[Any, ...] = (-1e300, 1e300, "bogus", math.nan, True, [1.0], 1.5, -1, 0)


def _subclasses(cls: type) -> set[type]:
    return {c for s in cls.__subclasses__() for c in (s, *_subclasses(s))}


def _refused(key: str) -> Any:
    """A value the rule of ``key`` refuses."""
    for v in _BAD:
        try:
            SCHEMA[key][0](key, v)
        except ConfigError:
            return v
    raise AssertionError(f"{key}: every candidate accepted")


def _message(key: str, shown: str, v: Any) -> str:
    with pytest.raises(ConfigError) as ei:
        SCHEMA[key][0](shown, v)
    return str(ei.value)


CASES = [(cls, name, key) for cls in UNKEYED for name, key in cls.config_keys().items()]


def test_every_checked_dataclass_is_listed() -> None:
    assert {c for c in _subclasses(Checked)
            if is_dataclass(c) and c.__module__.startswith("hsc_verify.")} \
        == set(UNKEYED)


@pytest.mark.parametrize("cls", list(UNKEYED), ids=lambda c: c.__name__)
def test_fields_are_schema_keys(cls: type[Checked]) -> None:
    keyed = cls.config_keys()
    assert set(keyed.values()) <= set(SCHEMA)
    assert {f.name for f in fields(cls)} - set(keyed) == UNKEYED[cls]


@pytest.mark.parametrize("cls", [c for c in UNKEYED if issubclass(c, Settings)],
                         ids=lambda c: c.__name__)
def test_from_config_reads_every_keyed_field(cls: type[Settings]) -> None:
    cfg = load_config(sets=["plant.road_torque=trail", "disturbance.lever=1.25"])
    s = cls.from_config(cfg)
    assert {name: getattr(s, name) for name in cls.config_keys()} == {
        name: cfg[key] for name, key in cls.config_keys().items()}


@pytest.mark.parametrize(("cls", "name", "key"), CASES,
                         ids=[f"{c.__name__}.{n}" for c, n, _ in CASES])
def test_refused_value_has_the_schemas_message(cls: type[Checked], name: str, key: str) -> None:
    bad = _refused(key)
    with pytest.raises(ConfigError) as ei:
        cls(**{**_required(cls), name: bad})
    shown = key if cls._label is None else cls._label.format(field=name)
    assert str(ei.value) == _message(key, shown, bad)


def test_every_schema_section_of_a_settings_class_is_covered() -> None:
    """Every key whose section a settings class reads is read by some class, or named here."""
    read = {key for _, _, key in CASES}
    sections = {k.split(".")[0] for k in read}
    unread = {k for k in SCHEMA if k.split(".")[0] in sections} - read
    assert unread == ELSEWHERE


def _required(cls: type[Checked]) -> dict[str, Any]:
    """Values for the fields without a default (Weights' w_R, w_L)."""
    return {f.name: 0.5 for f in fields(cls)
            if f.default is MISSING and f.default_factory is MISSING}


def test_a_subclass_gets_the_rules_and_the_reader() -> None:
    """The base works for a new class: rule, label, renamed key, unkeyed field."""

    @dataclass(frozen=True)
    class Probe(Settings, prefix="ibr.", keys={"steps": "ibr.max_iter"}):
        steps: int = 3
        tol: float = 1e-9
        other: str = "free"

    assert Probe.config_keys() == {"steps": "ibr.max_iter", "tol": "ibr.tol"}
    with pytest.raises(ConfigError, match=r"^ibr\.max_iter = 0: must be an integer >= 1$"):
        Probe(steps=0)
    assert Probe(other=object()).other is not None  # not a key: not checked
    cfg = load_config(sets=["ibr.max_iter=7"])
    assert Probe.from_config(cfg) == Probe(steps=7, tol=cfg["ibr.tol"])
