"""Tests of :mod:`hsc_verify.estimate.confidence`: model confidence in the intent filter.

Oracles: with the one level beta = 1 and no stubbornness the posterior is the
grid filter's (two implementations of Bayes' rule); the closed-form evidence
of a level, -beta chi / 2 + (n / 2) log beta, is largest at beta = n / chi,
so residuals at the nominal noise (chi = n) favour beta = 1 and residuals 30x
the nominal variance favour beta = 0.03; the stubborn mixing bounds every
hypothesis' probability from below; the belief given beta = 1 is Bayes' rule
on the beta = 1 row before the mixing (computed here by hand from the
log-likelihoods: two windows from the uniform prior); off by default, and
pruning refused with it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from hsc_verify.api import simulate_json
from hsc_verify.config import ConfigError, load_config
from hsc_verify.estimate.confidence import ConfidencePosterior
from hsc_verify.estimate.intent import GridPosterior

LEVELS = (1.0, 0.3, 0.1, 0.03)


def test_one_level_without_stubbornness_is_the_grid_filter() -> None:
    rng = np.random.default_rng(1)
    g, c = GridPosterior(11), ConfidencePosterior(11, (1.0,), 0.0)
    for _ in range(4):
        ll = -rng.uniform(0.0, 50.0, 11)
        g.update(ll, 100)
        c.update(ll, 100)
    np.testing.assert_allclose(c.posterior, g.posterior, rtol=1e-12, atol=1e-300)
    assert c.confidence == pytest.approx(1.0)
    assert c.estimate().mean == pytest.approx(g.estimate().mean, rel=1e-12)


@pytest.mark.parametrize("scale, best", [(1.0, 1.0), (30.0, 0.03), (10.0, 0.1)])
def test_the_levels_compete_on_evidence(scale: float, best: float) -> None:
    n = 200
    c = ConfidencePosterior(5, LEVELS, 0.0)
    chi = np.full(5, scale * n)  # SSR / sigma^2: the residuals' variance is scale x nominal
    c.update(-chi / 2, n, chi)
    p_beta = c.level_posterior
    assert LEVELS[int(np.argmax(p_beta))] == best
    ev = [-b * scale * n / 2 + n / 2 * math.log(b) for b in LEVELS]  # closed form
    expect = np.exp(np.array(ev) - max(ev))
    np.testing.assert_allclose(p_beta, expect / expect.sum(), rtol=1e-9, atol=1e-300)


def test_stubborn_mixing_keeps_every_hypothesis() -> None:
    c = ConfidencePosterior(7, LEVELS, 0.02)
    for _ in range(5):
        c.update(np.array([-1e6, -1e5, 0.0, -1e5, -1e6, -1e6, -1e6]), 100)
    assert c.joint.min() >= 0.02 / c.joint.size * (1 - 1e-12)
    assert c.estimate().confidence == c.confidence and 0.0 < c.confidence < 1.0


def test_the_belief_given_the_model_is_the_unmixed_beta_one_row() -> None:
    rng = np.random.default_rng(4)
    c = ConfidencePosterior(9, LEVELS, 0.05)
    lls = [-rng.uniform(0.0, 40.0, 9) for _ in range(2)]
    n = 50
    # by hand: the joint after window 1 (uniform prior, levels' evidence), mixed, then
    # window 2; the beta = 1 row of window 2's posterior before mixing, normalised
    b = np.asarray(LEVELS)[:, None]
    lp = np.log(np.full((4, 9), 1 / 36)) + b * lls[0] + n / 2 * np.log(b)
    p = np.exp(lp - lp.max())
    p = 0.95 * p / p.sum() + 0.05 / 36
    lp = np.log(p) + b * lls[1] + n / 2 * np.log(b)
    p = np.exp(lp - lp.max())
    row = p[0] / p[0].sum()
    for ll in lls:
        c.update(ll, n)
    est = c.estimate()
    np.testing.assert_allclose(est.given_model.posterior, row, rtol=1e-10, atol=1e-300)
    assert est.given_model.confidence is None and est.given_model.given_model is None
    mixed = c.joint[0] / c.joint[0].sum()  # the mixed row differs: the floor is in it
    assert not np.allclose(mixed, row, rtol=1e-6)


def test_bad_levels_and_stubbornness_are_refused() -> None:
    for lv in ((0.3, 0.1), (1.0, 1.0), (1.0, 0.0), (1.0, 1.5)):
        with pytest.raises(ValueError, match="confidence levels"):
            ConfidencePosterior(5, lv, 0.02)
    with pytest.raises(ValueError, match="stubborn"):
        ConfidencePosterior(5, LEVELS, 1.0)
    with pytest.raises(ConfigError, match=r"must be 'none' when estimation\.confidence"):
        load_config(sets=["estimation.confidence=true"])
    with pytest.raises(ConfigError, match="one of them 1"):
        load_config(sets=["estimation.confidence_levels=[0.5, 0.2]"])


def test_off_by_default_and_the_confidence_tells_a_driver_apart() -> None:
    cfg = load_config()
    out, _ = simulate_json(cfg, "neutral", 0.2, 0.8, policy="infer")
    assert "model_confidence" not in out
    on = load_config(sets=["estimation.confidence=true", "estimation.prune_nats=none"])
    model, _ = simulate_json(on, "neutral", 0.2, 0.8, policy="infer")
    other, _ = simulate_json(on.with_values({"driver.model": "two_point"}), "neutral", 0.2,
                             0.8, policy="infer")
    assert model["model_confidence"] > 0.9 > 0.1 > other["model_confidence"]
