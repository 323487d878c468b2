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
from hypothesis import assume, given
from hypothesis import strategies as st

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


# ------------------------------------------------------- hypotheses retired early
@given(seed=st.integers(0, 2**32 - 1), best=st.integers(0, 20),
       spread=st.floats(2.0, 7.0), stubborn=st.sampled_from([0.0, 0.02, 0.2]))
def test_a_sum_beyond_its_cap_cannot_change_the_update(seed: int, best: int, spread: float,
                                                       stubborn: float) -> None:
    """The certificate of :meth:`ConfidencePosterior.caps`: replace every chi
    beyond its cap by any value beyond it (what a retired row reports) and the
    update is the same bit for bit: joint, confidence, NIS and the belief
    given beta = 1."""
    rng = np.random.default_rng(seed)
    n, ns = 21, 200
    a, b = ConfidencePosterior(n, LEVELS, stubborn), ConfidencePosterior(n, LEVELS, stubborn)
    for _ in range(2):  # a prior that is not uniform
        ll = -rng.uniform(0.0, 400.0, n)
        a.update(ll, ns)
        b.update(ll, ns)
    chi = 10.0 ** rng.uniform(0.0, spread, n)
    cap = a.caps(best, float(chi[best]), ns)
    beyond = chi > cap
    assume(beyond.any())
    chi_b = chi.copy()
    chi_b[beyond] = cap[beyond] + (chi[beyond] - cap[beyond]) * rng.uniform(1e-6, 1.0,
                                                                              beyond.sum())
    assert np.all(chi_b[beyond] > cap[beyond])
    a.update(-chi / 2, ns, chi)
    b.update(-chi_b / 2, ns, chi_b)
    np.testing.assert_array_equal(a.joint, b.joint)
    assert a.confidence == b.confidence and a.nis == b.nis
    ea, eb = a.estimate(), b.estimate()
    np.testing.assert_array_equal(ea.given_model.posterior, eb.given_model.posterior)
    assert ea.mean == eb.mean and ea.map == eb.map


class _Recorder:
    """A policy that keeps the windows it is shown and lets another decide."""

    def __init__(self, policy) -> None:
        self.policy, self.windows = policy, []

    def reset(self) -> None:
        self.policy.reset()

    def decide(self, k, ctx):
        self.windows.append(ctx.window)
        return self.policy.decide(k, ctx)


def test_retiring_hypotheses_leaves_the_filter_unchanged() -> None:
    """Two implementations: the confidence filter replaying every hypothesis to the
    end (``retire=False``) and retiring them (the default), over whole runs of the
    model driver and of a driver who is not the model, with sensor noise."""
    from hsc_verify.adapt.belief import window_model
    from hsc_verify.adapt.policies import make_policy
    from hsc_verify.estimate.intent import IntentFilter
    from hsc_verify.estimate.observer import make_observer
    from hsc_verify.estimate.settings import IntentSettings
    from hsc_verify.sim import Setup, run
    from hsc_verify.sim.families import make_driver
    from hsc_verify.solvers.registry import make_solver

    st_ = IntentSettings(prune_nats=None, confidence=True)
    recaps = 0
    for sets in ([], ["driver.model=two_point"], ["perception.human.delay=0.1"],
                 ["estimation.enabled=true", "sensors.noise=true", "sensors.seed=3"]):
        cfg = load_config(sets=sets)
        setup = Setup.build(cfg, "neutral")
        wins, solver = _Recorder(make_policy("fixed", cfg)), make_solver("exact", cfg)
        run(setup, 0.2, 0.8, solver, certify=False, policy=wins,
            observer=make_observer(setup, cfg, None), driver=make_driver(setup, solver, "linear"))
        model = window_model(setup)
        on, off = IntentFilter(model, st_), IntentFilter(model, st_, retire=False)
        rows_on = rows_off = 0
        assert len(wins.windows) > 10
        for win in wins.windows:
            meas = win.tau_meas if win.tau_meas is not None else win.tau_T
            r0 = model.batch.n_rows
            e_on = on.update(win.x_start, win.tau_start, win.SG, meas, setup.automation(0.8))
            r1 = model.batch.n_rows
            e_off = off.update(win.x_start, win.tau_start, win.SG, meas, setup.automation(0.8))
            rows_on, rows_off = rows_on + r1 - r0, rows_off + model.batch.n_rows - r1
            np.testing.assert_allclose(e_on.posterior, e_off.posterior, rtol=1e-9, atol=1e-300)
            np.testing.assert_allclose(e_on.given_model.posterior, e_off.given_model.posterior,
                                       rtol=1e-9, atol=1e-300)
            assert e_on.confidence == pytest.approx(e_off.confidence, rel=1e-9, abs=1e-300)
            assert e_on.nis == pytest.approx(e_off.nis, rel=1e-9)
        assert rows_on < rows_off  # something was retired
        recaps += on.n_recaps
    assert recaps > 0  # the guessed caps failed at least once and were recomputed
