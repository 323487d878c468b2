"""Tests of ``hsc-verify conflicts`` (:mod:`hsc_verify.reports.conflicts`).

Oracles (the study's own tables and runs: tests/hsc_verify/studies/test_conflicts.py):
the real console script on a tiny budget, whose
NetCDF must carry the dims, coordinates and attributes of the spec; two of
the report's claims re-derived here from the NetCDF with xarray alone (not
with the report's code) and compared with ``conflicts.json`` and
``conflicts.md``; the no-conflict runs shared by every form (identical
severity-0 entries); and the engine's reaction to a conflict (the narrow
perception and the kick-back change the run: these fail if the engine ignores
``perception.*`` or ``disturbance.*``); the "collides where fixed does not"
cells re-derived from the NetCDF (a check for robust, a finding for infer).
"""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from hsc_verify.studies.conflict_forms import METRICS
from tests.processes import run_process

FORMS_RUN = ("narrow_perception", "wide_perception", "late_detection_human", "kick_back")
MODES_RUN = ("assistive", "neutral")
POLICIES_RUN = ("fixed", "infer", "robust")


def test_unknown_form_exits_2_with_one_line(tmp_path: Path, capsys: pytest.CaptureFixture
                                            ) -> None:
    from hsc_verify.cli import main

    rc = main(["conflicts", "--out", str(tmp_path / "x"), "--forms", "narrow_perception,bogus",
               "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and "bogus" in err and "--forms" in err
    assert not (tmp_path / "x").exists()  # refused before any run or output


# ------------------------------------------------------ the real command
@pytest.fixture(scope="module")
def study(tmp_path_factory: pytest.TempPathFactory, cli: Path) -> Path:
    """A tiny study through the console script: 4 forms, severities 0 and 3, 2 modes,
    2 policies (3 distinct conflict runs + the shared base run per mode and policy)."""
    out = tmp_path_factory.mktemp("conflicts")
    p = run_process([str(cli), "conflicts", "--out", str(out), "--forms", ",".join(FORMS_RUN),
                        "--severities", "0,3", "--modes", ",".join(MODES_RUN),
                        "--policies", ",".join(POLICIES_RUN), "--backend", "sequential",
                        "--quiet"], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "4 distinct configurations" in p.stdout and " runs" in p.stdout
    return out


def _open(out: Path):
    import xarray as xr

    with xr.open_dataset(out / "conflicts.nc") as ds:
        return ds.load()


def test_netcdf_dims_coords_attrs(study: Path) -> None:
    ds = _open(study)
    assert dict(ds.sizes) == {"conflict": 4, "severity": 2, "mode": 2, "policy": 3,
                              "time": ds.sizes["time"]}
    assert list(ds["conflict"].values) == list(FORMS_RUN)
    assert list(ds["severity"].values) == [0, 3]
    assert list(ds["mode"].values) == list(MODES_RUN)
    assert list(ds["policy"].values) == list(POLICIES_RUN)
    assert list(ds["agent"].values) == ["automation", "automation", "human", "road"]
    assert ds["key"].sel(conflict="kick_back").item() == "disturbance.amplitude"
    sv = ds["severity_value"]
    assert sv.dims == ("conflict", "severity")
    assert sv.sel(conflict="narrow_perception").values.tolist() == [1.0, 0.25]
    assert math.isnan(sv.sel(conflict="wide_perception", severity=3))  # NaN padding
    assert sv.sel(conflict="late_detection_human").values.tolist() == [math.inf, 25.0]
    assert ds["severity_label"].sel(conflict="kick_back").values.tolist() == ["none", "10 N m"]
    for name, (units, _) in METRICS.items():
        assert ds[name].dims == ("conflict", "severity", "mode", "policy")
        assert ds[name].attrs["units"] == units
    wide3 = ds["int_abs_tau_t"].sel(conflict="wide_perception", severity=3)
    assert bool(np.all(np.isnan(wide3)))  # no such severity
    a = ds.attrs
    assert a["n_runs"] == 4 * 2 * 3 and a["n_distinct_configurations"] == 4
    assert a["wall_seconds"] > 0 and "shared by all forms" in a["no_conflict_shared"]
    toml = tomllib.loads(a["config_toml"])
    assert toml["perception"]["automation"]["offset_scale"] == 1.0
    assert toml["disturbance"]["kind"] == "none" and a["policies"] == "fixed infer robust"
    assert np.all(ds["max_nash_gap"].fillna(0.0) < 1e-6)  # every update an equilibrium
    for f in FORMS_RUN:
        assert (study / f"{f}_grid.png").stat().st_size > 0
        assert (study / f"{f}_worst.png").stat().st_size > 0
    assert ds["worst_y"].dims == ("conflict", "time")


def test_no_conflict_runs_are_one_run_shared_by_every_form(study: Path) -> None:
    ds = _open(study)
    assert ds["variant"].sel(severity=0).values.tolist() == [0, 0, 0, 0]
    for name in METRICS:
        v = ds[name].sel(severity=0).values  # (conflict, mode, policy)
        np.testing.assert_array_equal(v, np.broadcast_to(v[:1], v.shape), err_msg=name)


def test_the_engine_reacts_to_the_conflicts(study: Path) -> None:
    """Fails while the engine ignores perception.* or disturbance.*."""
    ds = _open(study)
    for form in ("narrow_perception", "kick_back"):
        d = ds["int_abs_tau_t"].sel(conflict=form, mode="neutral", policy="fixed")
        assert abs(float(d.sel(severity=3)) - float(d.sel(severity=0))) > 1e-3, form
    # an automation that sees a quarter of the offset: the neutral car hits the obstacle
    assert ds["collision"].sel(conflict="narrow_perception", severity=3, mode="neutral",
                               policy="fixed").item() == 1.0


def test_two_claims_rederived_from_the_netcdf(study: Path) -> None:
    """Which policies resolve each form, and its best mode, from xarray alone."""
    ds = _open(study)
    payload = json.loads((study / "conflicts.json").read_text(encoding="utf-8"))
    claims = {c["form"]: c for c in payload["claims"]}
    md = (study / "conflicts.md").read_text(encoding="utf-8")
    section = md.split("## Claims", 1)[1].split("## Per-form results", 1)[0]
    rows = {line.split(" | ")[0].lstrip("| "): line for line in section.splitlines()
            if line.startswith("| ")}
    collides = ds["collision"] > 0.5  # NaN (no such severity) is not a collision
    for form in FORMS_RUN:
        c = collides.sel(conflict=form)
        # claim 1: the policies with no collision in any mode at any severity
        pols = [str(p) for p in ds["policy"].values
                if not bool(c.sel(policy=p).any())]
        assert claims[form]["policies_resolving"] == pols
        # claim 2: among the modes where no policy collides at any severity, the one
        # with the lowest mean integral over the conflict severities and the policies
        tau = ds["int_abs_tau_t"].sel(conflict=form)
        tau = tau.where(tau["severity"] > 0) if bool(
            ~np.isnan(ds["severity_value"].sel(conflict=form, severity=3))) else tau
        score = tau.mean(dim=("severity", "policy"), skipna=True)
        ok = [str(m) for m in ds["mode"].values if not bool(c.sel(mode=m).any())]
        best = min(ok, key=lambda m: float(score.sel(mode=m))) if ok else None
        assert claims[form]["best_mode"] == best
        title = ds["title"].sel(conflict=form).item()
        row = rows[title]
        assert (best is None and "| none | none |" in row) or f"| {best} (" in row
    # every real severity is in the claims: "none" of a detection distance (inf) too
    assert claims["late_detection_human"]["severities"] == ["none", "25 m"]
    assert claims["wide_perception"]["severities"] == ["none"]
    # the narrow perception in the neutral mode collides: that mode does not resolve it
    assert "neutral" not in claims["narrow_perception"]["modes_resolving"]


def test_worse_than_fixed_rederived_from_the_netcdf(study: Path) -> None:
    ds = _open(study)
    payload = json.loads((study / "conflicts.json").read_text(encoding="utf-8"))
    safety = {v["policy"]: v for v in payload["safety"]}
    assert set(safety) == {"infer", "robust"}
    c = ds["collision"] > 0.5
    for pol in ("infer", "robust"):
        bad = c.sel(policy=pol) & ~c.sel(policy="fixed")
        assert len(safety[pol]["cells"]) == int(bad.sum())
        assert safety[pol]["passed"] == (int(bad.sum()) == 0)
    assert safety["robust"]["kind"] == "check" and safety["infer"]["kind"] == "finding"
    md = (study / "conflicts.md").read_text(encoding="utf-8")
    assert "## Collisions where the fixed automation has none" in md


def test_a_tie_within_rounding_goes_to_the_first_name() -> None:
    """Two policies that chose the same weights score the same up to the last digit:
    the best is the first listed, not whichever rounded lower."""
    from hsc_verify.reports.conflicts.markdown import _best

    assert _best(["fixed", "robust"], [True, True], [0.930521058449466, 0.9305210584494655]) \
        == "fixed"
    assert _best(["fixed", "robust"], [True, True], [0.93, 0.92]) == "robust"
    assert _best(["fixed", "robust"], [False, True], [0.90, 0.93]) == "robust"
    assert _best(["fixed", "robust"], [False, False], [0.90, 0.93]) is None
