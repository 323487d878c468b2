"""Smoke tests of the stability report (:mod:`hsc_verify.reports.stability`) and its command."""

from __future__ import annotations

import json

import pytest

from hsc_verify.analysis.verdicts import StabilityVerdict
from hsc_verify.reports.stability import StabilitySettings, stability_report
from tests.processes import run_process


def test_small_report_is_complete(cfg, tmp_path) -> None:
    st_ = StabilitySettings(weight_grid=3, effort_grid=3, speeds=(5.0, 40.0, 3),
                            ratios=(0.05, 20.0, 3), decay_duration=10.0,
                            literal_duration=30.0, pole_points=10)
    ok, secs, _ = stability_report(cfg, tmp_path, st_)
    for f in ("stability.md", "stability.json", "stability_decay.png", "stability_weight_maps.png",
              "stability_speed_ratio.png", "stability_plant_poles.png"):
        assert (tmp_path / f).stat().st_size > 0
    data = json.loads((tmp_path / "stability.json").read_text())
    assert data["passed"] == ok
    ver = next(s for s in data["sections"] if s["title"].startswith("Verdicts"))
    assert {v["verdict"] for v in ver["data"].values()} == {"stable", "unstable"}
    # in memory the verdicts are typed; in the JSON they are the same text
    mem = next(s for s in secs if s.title.startswith("Verdicts"))
    assert all(isinstance(v["verdict"], StabilityVerdict) for v in mem.data.values())
    assert ok, [c.name for s in secs for c in s.checks if not (c.passed or c.finding)]


@pytest.mark.slow
def test_cli_stability(cli, tmp_path) -> None:

    r = run_process([str(cli), "stability", "--out", str(tmp_path), "--quiet"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "stability.md").exists()


def test_cli_table_points_at_the_report() -> None:
    import importlib

    from hsc_verify.cli import COMMANDS
    from hsc_verify.reports.stability import stability_command

    module, func = COMMANDS["stability"].split(":")
    assert getattr(importlib.import_module(f"hsc_verify.{module}"), func) is stability_command
