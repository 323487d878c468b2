"""Tests of ``hsc-verify friction`` (reports/friction/): settings, claims, the command.

Oracles: the claims of a hand-made data set whose outcomes are known (which
friction values are unsafe for which prediction), the files the command
writes read back, one-line refusals with exit status 2. The full study (84
runs, about 4.5 minutes on 2 cores) is not run here; a tiny subset goes through
the real console script.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from hsc_verify.config import load_config
from hsc_verify.reports.friction import METRICS, FrictionSettings
from hsc_verify.reports.friction.markdown import derive_claims, markdown
from hsc_verify.studies.friction import build_dataset
from tests.processes import run_process

NAMES = list(METRICS)


def _dataset():
    """mu (1, 0.5, 0.2) x 20 m/s x neutral x (linear, nonlinear) with known outcomes."""
    st = FrictionSettings(mus=(1.0, 0.5, 0.2), speeds=(20.0,), modes=("neutral",))
    v = np.zeros((3, 1, 1, 2, len(NAMES)))
    v[..., NAMES.index("min_clearance")] = 0.3
    v[..., NAMES.index("max_abs_beta")] = 0.01
    v[..., NAMES.index("int_abs_tau_t")] = 1.0
    for k in ("check_collision", "check_min_clearance", "check_max_abs_beta", "check_failed"):
        v[..., NAMES.index(k)] = np.nan
    v[1, 0, 0, 0, NAMES.index("max_abs_beta")] = 0.5  # linear loses control at 0.5
    v[2, 0, 0, 0, NAMES.index("collision")] = 1.0  # and collides at 0.2
    v[2, 0, 0, 0, NAMES.index("min_clearance")] = -0.4
    v[2, 0, 0, 1, NAMES.index("poor_updates")] = 3.0  # nonlinear at 0.2: re-checked
    for k, x in (("check_collision", 0.0), ("check_min_clearance", 0.3),
                 ("check_max_abs_beta", 0.02), ("check_failed", 0.0)):
        v[2, 0, 0, 1, NAMES.index(k)] = x
    # nonlinear at 0.5: the C/GMRES run failed (metrics NaN), Newton's re-run is safe
    v[1, 0, 0, 1, :] = np.nan
    v[1, 0, 0, 1, NAMES.index("failed")] = 1.0
    for k, x in (("check_collision", 0.0), ("check_min_clearance", 0.31),
                 ("check_max_abs_beta", 0.03), ("check_failed", 0.0)):
        v[1, 0, 0, 1, NAMES.index(k)] = x
    traces = np.zeros((3, 1, 1, 2, 3, 5))
    return build_dataset(load_config(), st, v, traces, {"n_runs": 6, "wall_seconds": 1.0,
                                                         "task_seconds": 1.0,
                                                         "backend": "sequential",
                                                         "n_jobs": 1})


def test_claims_are_read_from_the_data_set() -> None:
    ds = _dataset()
    c = derive_claims(ds, beta_max=0.1)
    lin = next(p.record for p in c["per_case"] if p.record["prediction"] == "linear")
    nl = next(p.record for p in c["per_case"] if p.record["prediction"] == "nonlinear")
    assert [p.passed for p in c["per_case"]] == [False, False]  # findings: unsafe somewhere
    assert lin["first_unsafe_mu"] == 0.5 and lin["safe_down_to_mu"] == 1.0
    assert lin["collisions_mu"] == [0.2] and lin["loss_of_control_mu"] == [0.5]
    # a failed run counts as unsafe (the claims rest on the C/GMRES runs) ...
    assert nl["first_unsafe_mu"] == 0.5 and nl["safe_down_to_mu"] == 1.0
    assert nl["failed_mu"] == [0.5]
    assert [x["mu"] for x in c["kept"]] == [0.2] and c["lost"] == []
    assert c["linear_first_unsafe"] == {20.0: 0.5}
    # ... with Newton's verdict beside it
    assert [v.as_json() for v in c["newton_checked"]] == [
        {"mu": 0.5, "v_x": 20.0, "mode": "neutral", "poor_updates": None, "failed": True,
         "safe_cgmres": False, "safe_newton": True, "beta_cgmres": None,
         "beta_newton": 0.03, "agree": False},
        {"mu": 0.2, "v_x": 20.0, "mode": "neutral", "poor_updates": 3, "failed": False,
         "safe_cgmres": True, "safe_newton": True, "beta_cgmres": 0.01,
         "beta_newton": 0.02, "agree": True}]
    md = markdown(ds, c, ["friction_outcomes.png"])
    assert "stops being safe at μ = 0.5" in md and "keeps safe 1 cell(s)" in md
    assert "**✗ -0.40 m" in md and "same verdict" in md
    assert "0.5 / 20 m/s / neutral: the run failed vs Newton 0.03 rad (VERDICTS DIFFER)" in md


def test_friction_through_the_console_script(cli: Path, tmp_path: Path) -> None:
    out = tmp_path / "fr"
    p = run_process([str(cli), "friction", "--out", str(out), "--mus", "0.3", "--speeds",
                        "20", "--modes", "neutral", "--jobs", "1", "--gap-every", "15",
                        "--set", "scenario.duration=0.6"],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    assert p.stdout.startswith("friction study: 2 runs (1 friction values")
    import xarray as xr

    with xr.open_dataset(out / "friction.nc") as ds:
        assert dict(ds.sizes)["prediction"] == 2 and float(ds["failed"].sum()) == 0.0
        assert np.isfinite(ds["median_solve_ms"].values).all()
    rep = json.loads((out / "friction.json").read_text())
    assert len(rep["runs"]) == 2 and rep["meta"]["n_runs"] == 2
    assert {r["prediction"] for r in rep["runs"]} == {"linear", "nonlinear"}
    for f in rep["figures"]:
        assert (out / f).stat().st_size > 0
    assert (out / "friction.md").read_text().startswith("# hsc_verify friction study")


def test_friction_refuses_bad_options_in_one_line(cli: Path, tmp_path: Path) -> None:
    p = run_process([str(cli), "friction", "--out", str(tmp_path / "x"), "--mus", "abc"],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "--mus" in p.stderr
    assert not (tmp_path / "x").exists()
