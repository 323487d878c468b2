"""Tests of :mod:`hsc_verify.scenario.population`: populations of drivers.

Oracles: drivers.md's rules -- same seed and split give the same drivers
(whatever N), different splits share no draw, every drawn key is a
configuration key whose value the configuration accepts; each distribution's
range and the families' shares (a binomial bound on a large draw); every
malformed file refused in one line naming the entry.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from hsc_verify.config import ConfigError, load_config
from hsc_verify.scenario.population import Choice, LogUniform, Population, Split, Uniform


@pytest.fixture(scope="module")
def pop() -> Population:
    return Population.load("default")


def test_same_seed_and_split_give_the_same_drivers_whatever_n(pop: Population) -> None:
    a, b = pop.draw("test", 5), pop.draw(Split.TEST, 12)
    assert a == b[:5]
    assert pop.driver("test", 3) == a[3]


def test_splits_share_no_draw(pop: Population) -> None:
    draws = {s: pop.draw(s, 200) for s in Split}
    keys = {s: {(d.w_HR, d.keys) for d in draws[s]} for s in Split}
    for s in Split:
        for t in Split:
            if s is not t:
                assert not keys[s] & keys[t]


def test_every_draw_is_a_valid_configuration(pop: Population) -> None:
    base = load_config()
    for d in pop.draw("train", 40):
        cfg = d.config(base)
        assert cfg["driver.model"] == d.family
        assert 0.0 <= d.w_HR <= 1.0 and d.w_AR0 == pytest.approx(1.0 - d.w_HR)
        assert d.mode in ("assistive", "neutral", "active_safety")


def test_distributions_stay_in_range_and_families_share_as_weighted(pop: Population) -> None:
    rng = np.random.default_rng(0)
    u, lu, c = Uniform(-2.0, 3.0), LogUniform(0.5, 8.0), Choice((1, "none"))
    xs = np.array([u.draw(rng) for _ in range(2000)])
    ls = np.array([lu.draw(rng) for _ in range(2000)])
    assert xs.min() >= -2.0 and xs.max() <= 3.0
    assert ls.min() >= 0.5 and ls.max() <= 8.0
    assert abs(np.mean(np.log(ls)) - (math.log(0.5) + math.log(8.0)) / 2) < 0.1  # log-uniform
    assert {c.draw(rng) for _ in range(50)} == {1, "none"}
    fam = [d.family for d in pop.draw("validation", 400)]
    n_game = fam.count("game")  # weights 0.5/0.5: 400 draws, 4 sigma = 40
    assert abs(n_game - 200) < 40


@pytest.mark.parametrize("text, match", [
    ('colour = 1\n[family.game]\n', "'colour': unknown entry"),
    ('[family.horse]\n', "family.horse"),
    ('', "needs at least one"),
    ('[family.game]\n"plant.nope" = [1]\n', "is not a configuration key"),
    ('[family.game]\n"driver.k" = { uniform = [2, 1] }\n', "lo <= hi"),
    ('[family.game]\n"driver.k" = { log_uniform = [0, 1] }\n', "0 < lo"),
    ('[family.game]\n"driver.k" = { normal = [0, 1] }\n', "must be a list"),
    ('[family.game]\n"driver.model" = ["game"]\n', "set by the family"),
    ('w_HR = { uniform = [0, 2] }\n[family.game]\n', "w_HR"),
    ('modes = ["sport"]\n[family.game]\n', "modes"),
    ('[family.game]\nweight = 0\n', "must be > 0"),
    ('[family.game\n', "cannot be read"),
])
def test_malformed_populations_are_refused_in_one_line(tmp_path: Path, text: str,
                                                        match: str) -> None:
    f = tmp_path / "p.toml"
    f.write_text(text, encoding="utf-8")
    with pytest.raises(ConfigError, match=match) as exc:
        Population.load(f)
    assert "\n" not in str(exc.value)


def test_an_unknown_population_is_refused() -> None:
    with pytest.raises(ConfigError, match="no such population"):
        Population.load("nobody")
