"""Tests of :mod:`hsc_verify.studies.population` and :mod:`hsc_verify.reports.population`.

Oracles: the hindsight switch contains the clairvoyant run (c = w_HR), so a
collision-free clairvoyant run has a ratio of at least 1; a ratio is the
policy's integral over the yardstick's, recomputed here from the data set; an
avoidable collision is one on a ranked driver; the report's tables recount
the data set; a policy variant's overrides reach its policy and no other; the
confidence figure's runs are robust's, with one model confidence per decision.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from hsc_verify.config import ConfigError, load_config
from hsc_verify.reports.population import (
    markdown,
    payload,
    plot_deviations,
    plot_ratios,
    plot_traces,
    policy_rows,
)
from hsc_verify.studies.population import (
    CONFIDENCE_RUN,
    PolicyVariant,
    PopulationSettings,
    reversals,
    run_population,
)

ST = PopulationSettings(n=3, policies=("fixed", "bisection", "clairvoyant"),
                        backend="sequential")


@pytest.fixture(scope="module")
def ds() -> xr.Dataset:
    return run_population(load_config(), ST)


def test_ratios_are_to_the_best_collision_free_candidate(ds: xr.Dataset) -> None:
    for i in range(ds.sizes["driver"]):
        tau, coll = ds["candidate_int_abs_tau_t"].values[i], ds["candidate_collision"].values[i]
        assert ds["candidate_target"].values[i, 0] == pytest.approx(float(ds["w_HR"][i]))
        if (~coll).any():
            best = tau[~coll].min()
            assert ds["hindsight_int_abs_tau_t"].values[i] == best
            np.testing.assert_allclose(ds["ratio"].values[i],
                                       ds["int_abs_tau_t"].values[i] / best)
        else:
            assert np.isnan(ds["ratio"].values[i]).all()
            assert not ds["avoidable"].values[i].any()


def test_clairvoyant_is_never_better_than_the_hindsight_switch(ds: xr.Dataset) -> None:
    p = list(ds["policy"].values).index("clairvoyant")
    ok = ~ds["collision"].values[:, p] & ds["hindsight_ranked"].values
    assert (ds["ratio"].values[ok, p] >= 1.0 - 1e-12).all()


def test_avoidable_is_a_collision_on_a_ranked_driver(ds: xr.Dataset) -> None:
    expect = ds["collision"].values & ds["hindsight_ranked"].values[:, None]
    np.testing.assert_array_equal(ds["avoidable"].values, expect)


def test_report_recounts_the_data_set(tmp_path: Path, ds: xr.Dataset) -> None:
    rows = policy_rows(ds)
    for p, r in enumerate(rows):
        assert r["collisions"] == int(ds["collision"].values[:, p].sum())
        assert r["avoidable_collisions"] == int(ds["avoidable"].values[:, p].sum())
        assert r["deployable"] == (r["policy"] != "clairvoyant")
    figs = [plot_ratios(ds, tmp_path / "r.png").name, plot_deviations(ds, tmp_path / "d.png").name,
            plot_traces(ds, tmp_path / "t.png").name]
    assert all((tmp_path / f).stat().st_size > 10_000 for f in figs)
    pl = payload(ds, figs)
    assert len(pl["calibration"]) == 3 and {t["policy"] for t in pl["calibration"]} == {"fixed"}
    text = markdown(ds, pl)
    assert "not deployable" in text and text.count("two_point calibration") == 3
    json.dumps(pl, default=str)  # the payload is JSON


def test_calibration_runs_meet_drivers_md(ds: xr.Dataset) -> None:
    """drivers.md: with the defaults, in agreement, the two-point driver tracks its path
    (RMS <= 0.1 m), clears the obstacle by more than 0.2 m and does not oscillate."""
    cal = [t for t in payload(ds, [])["calibration"]]
    for t in cal:
        assert t["rms_lat_err_human"] <= 0.1 and t["min_clearance"] > 0.2
        assert not t["collision"] and t["reversals"] <= 2


def test_reversals_count_direction_changes_after_a_swing() -> None:
    t = np.linspace(0.0, 10.0, 1000)
    assert reversals(0.1 * np.sin(t), 0.01) == 3  # extrema at pi/2, 3 pi/2, 5 pi/2
    assert reversals(0.001 * np.sin(t), 0.01) == 0
    assert reversals(np.array([0.0, 0.5, 0.5, 0.0]), 0.1) == 1


def test_policy_variants_parse_and_refuse() -> None:
    v = PolicyVariant.parse("robust@adapt.robust_fallback=hold;adapt.robust_margin=0.1")
    assert (v.label, v.name) == ("robust@adapt.robust_fallback=hold;adapt.robust_margin=0.1",
                                 "robust")
    assert dict(v.overrides) == {"adapt.robust_fallback": "hold", "adapt.robust_margin": 0.1}
    pol = v.make(load_config(), None)
    assert pol.fallback.value == "hold" and pol.margin == 0.1
    assert load_config()["adapt.robust_fallback"] == "mirror"  # the base is untouched
    with pytest.raises(ConfigError):
        PolicyVariant.parse("@adapt.robust_margin=0.1")
    with pytest.raises(ConfigError):
        PopulationSettings(policies=("fixed", "fixed"))
    with pytest.raises(ConfigError):
        run_population(load_config(), PopulationSettings(
            n=1, policies=("robust@adapt.robust_margin=0.7",), backend="sequential"))


def test_variants_and_the_confidence_figure(tmp_path: Path) -> None:
    from hsc_verify.reports.population import confidence_rows, plot_confidence

    st = PopulationSettings(n=2, policies=("robust", "robust@adapt.robust_fallback=hold"),
                            backend="sequential")
    d = run_population(load_config(), st)
    assert list(d["policy"].values) == list(st.labels)
    runs = np.flatnonzero(d["trace_policy"].values == CONFIDENCE_RUN)
    assert runs.size == 2  # both drivers (one per family here) have their robust run
    for k in runs:
        n = np.isfinite(d["trace_decision_t"].values[k]).sum()
        c = d["trace_confidence"].values[k][:n]
        assert n == 22 and np.isfinite(c).all() and ((c > 0) & (c < 1)).all()
        # the traced robust run is the study's robust run
        i = list(d["driver"].values).index(d["trace_driver"].values[k])
        assert d["trace_int_abs_tau_t"].values[k] == d["int_abs_tau_t"].values[i, 0]
    rows = confidence_rows(d)
    assert len(rows) == 2 and all(r["confidence_last"] is not None for r in rows)
    assert (tmp_path / plot_confidence(d, tmp_path / "c.png").name).stat().st_size > 10_000
