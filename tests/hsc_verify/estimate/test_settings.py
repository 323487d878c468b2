"""The ``sensors.*`` and ``estimation.*`` configuration keys (estimation.md).

Oracles: the defaults of estimation.md typed in here, and interface.md's rule
for refusals: one :class:`ConfigError` whose one-line message names the key,
the value and the rule.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from hsc_verify.config import ConfigError, load_config
from hsc_verify.estimate.settings import FilterSettings, IntentSettings, SensorSettings

SPEC: dict[str, Any] = {
    "sensors.sigma_tau": 0.02, "sensors.sigma_theta": 1e-3, "sensors.sigma_omega": 0.02,
    "sensors.sigma_r": 2e-3, "sensors.sigma_psi": 2e-3, "sensors.sigma_y": 0.05,
    "estimation.enabled": False, "estimation.p0": 1e-4, "estimation.n_hypotheses": 101,
    "estimation.prune_nats": 30.0,
    "estimation.drift": 0.0, "estimation.automation_game": "true",
    "estimation.point": "hybrid",
}


#: The process-noise defaults chosen from the keys' documented meaning instead of the
#: spec's values (q_column 1e-2, q_theta_H 1.0 and a random walk: a pessimistic filter):
#: see models/default.toml and the estimation report; test_consistency.py reproduces
#: q_theta_H from its formula.
DERIVED: dict[str, Any] = {
    "estimation.q_column": 1e-12, "estimation.q_theta_H": 2.65e-3,
    "estimation.theta_H_model": "jump", "estimation.p0_theta_H": 0.333,
}


@pytest.mark.parametrize("key", sorted(SPEC))
def test_defaults_equal_the_spec(cfg, key: str) -> None:
    assert cfg[key] == SPEC[key] and type(cfg[key]) is type(SPEC[key])


@pytest.mark.parametrize("key", sorted(DERIVED))
def test_derived_defaults(cfg, key: str) -> None:
    assert cfg[key] == DERIVED[key] and type(cfg[key]) is type(DERIVED[key])


def test_p0_theta_H_none_is_p0_and_the_spec_model_is_available(cfg) -> None:
    """"none" gives estimation.md's P0 = p0 I; "random_walk" its theta_H model."""
    spec = load_config(sets=["estimation.p0_theta_H=none",
                                  "estimation.theta_H_model=random_walk"])
    f = FilterSettings.from_config(spec)
    assert f.p0_theta_H is None and f.theta_H_model == "random_walk"
    np.testing.assert_array_equal(f.P0, np.full(9, spec["estimation.p0"]))
    d = FilterSettings.from_config(cfg).P0
    assert d[-1] == 0.333 and np.all(d[:-1] == cfg["estimation.p0"])


def test_other_defaults(cfg) -> None:
    assert cfg["sensors.noise"] is True  # matters only when estimation is enabled
    assert cfg["sensors.seed"] == 0


def test_settings_from_config_equal_their_own_defaults(cfg) -> None:
    assert SensorSettings.from_config(cfg) == SensorSettings()
    assert FilterSettings.from_config(cfg) == FilterSettings()
    assert IntentSettings.from_config(cfg) == IntentSettings()
    c = load_config(sets=["sensors.sigma_tau=0.05", "estimation.point=map"])
    s = IntentSettings.from_config(c)
    assert s.sigma_tau == 0.05 and s.point == "map"


@pytest.mark.parametrize(("sets", "key", "value"), [
    (["estimation.automation_game=true"], "estimation.automation_game", "true"),
    (['estimation.automation_game="true"'], "estimation.automation_game", "true"),
    (["estimation.automation_game=belief"], "estimation.automation_game", "belief"),
    (["estimation.prune_nats=none"], "estimation.prune_nats", None),
    (["estimation.prune_nats=5"], "estimation.prune_nats", 5.0),
    (["estimation.drift=0.02", "estimation.prune_nats=none"], "estimation.drift", 0.02),
    (["estimation.n_hypotheses=3"], "estimation.n_hypotheses", 3),
    (["estimation.point=mean"], "estimation.point", "mean"),
    (["sensors.noise=false"], "sensors.noise", False),
    (["estimation.enabled=true"], "estimation.enabled", True),
    (["estimation.theta_H_model=random_walk"], "estimation.theta_H_model", "random_walk"),
    (["estimation.p0_theta_H=none"], "estimation.p0_theta_H", None),
])
def test_accepted_and_normalised(sets: list[str], key: str, value: Any) -> None:
    c = load_config(sets=sets)
    assert c[key] == value and type(c[key]) is type(value)


@pytest.mark.parametrize(("sets", "key", "value", "rule"), [
    (["sensors.sigma_tau=0"], "sensors.sigma_tau", "0", "must be > 0"),
    (["sensors.sigma_y=-0.05"], "sensors.sigma_y", "-0.05", "must be > 0"),
    (["sensors.sigma_theta=nan"], "sensors.sigma_theta", "nan", "must be finite"),
    (["sensors.noise=1"], "sensors.noise", "1", "must be true or false"),
    (["sensors.seed=-1"], "sensors.seed", "-1", "must be an integer >= 0"),
    (["sensors.seed=1.5"], "sensors.seed", "1.5", "must be an integer"),
    (["estimation.enabled=yes"], "estimation.enabled", "'yes'", "must be true or false"),
    (["estimation.q_column=0"], "estimation.q_column", "0", "must be > 0"),
    (["estimation.q_theta_H=-1"], "estimation.q_theta_H", "-1", "must be > 0"),
    (["estimation.p0=0"], "estimation.p0", "0", "must be > 0"),
    (["estimation.n_hypotheses=2"], "estimation.n_hypotheses", "2", "must be an integer >= 3"),
    (["estimation.n_hypotheses=101.0"], "estimation.n_hypotheses", "101.0",
     "must be an integer"),
    (["estimation.prune_nats=0"], "estimation.prune_nats", "0", "must be > 0"),
    (["estimation.prune_nats=all"], "estimation.prune_nats", "'all'",
     "must be a number or 'none'"),
    (["estimation.drift=-0.1"], "estimation.drift", "-0.1", "must be >= 0"),
    (["estimation.automation_game=false"], "estimation.automation_game", "false",
     "must be one of 'true', 'belief'"),
    (["estimation.automation_game=complete"], "estimation.automation_game", "'complete'",
     "must be one of 'true', 'belief'"),
    (["estimation.automation_game=1"], "estimation.automation_game", "1", "must be one of"),
    (["estimation.point=median"], "estimation.point", "'median'",
     "must be one of 'hybrid', 'mean', 'map'"),
    # cross-key: pruned hypotheses never return, so no pruning with drift
    (["estimation.drift=0.01"], "estimation.prune_nats", "30.0",
     "must be 'none' when estimation.drift = 0.01 > 0"),
    (["estimation.drift=0.01", "estimation.prune_nats=10"], "estimation.prune_nats", "10",
     "estimation.drift"),
])
def test_refused(sets: list[str], key: str, value: str, rule: str) -> None:
    with pytest.raises(ConfigError) as ei:
        load_config(sets=sets)
    msg = str(ei.value)
    assert ei.value.key == key
    assert "\n" not in msg and msg.startswith(f"{key} = ")
    assert value in msg and rule in msg


def test_settings_objects_refuse_like_the_config() -> None:
    with pytest.raises(ConfigError, match=r"sensors\.sigma_r = 0\.0: must be > 0"):
        SensorSettings(sigma_r=0.0)
    with pytest.raises(ConfigError, match=r"estimation\.p0"):
        FilterSettings(p0=-1.0)
    with pytest.raises(ConfigError, match=r"estimation\.prune_nats = 30.*estimation\.drift"):
        IntentSettings(drift=0.1)
    with pytest.raises(ConfigError, match=r"sensors\.sigma_tau"):
        IntentSettings(sigma_tau=0.0)
    assert IntentSettings(automation_game=True).automation_game == "true"  # type: ignore[arg-type]
