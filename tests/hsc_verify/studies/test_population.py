"""Tests of :mod:`hsc_verify.studies.population` and :mod:`hsc_verify.reports.population`.

Oracles: the hindsight switch contains the clairvoyant run (c = w_HR), so a
collision-free clairvoyant run has a ratio of at least 1; a ratio is the
policy's integral over the yardstick's, recomputed here from the data set; an
avoidable collision is one on a ranked driver; the report's tables recount
the data set.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from hsc_verify.config import load_config
from hsc_verify.reports.population import policy_rows, population_study
from hsc_verify.studies.population import PopulationSettings, run_population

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
        assert r["deployable"] == (r["policy"] != "clairvoyant")
    out = tmp_path / "pop"
    pl = population_study(load_config(), out, PopulationSettings(
        n=2, policies=("fixed", "clairvoyant"), backend="sequential"))
    for name in ("population.nc", "population.md", "population.json",
                 "population_ratios.png"):
        assert (out / name).is_file()
    assert json.loads((out / "population.json").read_text())["overall"] == json.loads(
        json.dumps(pl["overall"]))
    assert "not deployable" in (out / "population.md").read_text()
