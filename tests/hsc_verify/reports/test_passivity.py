"""Smoke tests of the passivity report (:mod:`hsc_verify.reports.passivity`) and its command."""

from __future__ import annotations

import json

import pytest

from hsc_verify.analysis.verdicts import PassivityVerdict
from hsc_verify.reports.passivity import PassivitySettings, passivity_report
from tests.processes import run_process


def test_small_report_is_complete(cfg, tmp_path) -> None:
    ok, secs, _ = passivity_report(cfg, tmp_path, PassivitySettings(ratio_points=5,
                                                                     energy_periods=3.0))
    for f in ("passivity.md", "passivity.json", "passivity_sweeps.png", "passivity_vs_ratio.png",
              "passivity_energy.png"):
        assert (tmp_path / f).stat().st_size > 0
    data = json.loads((tmp_path / "passivity.json").read_text())
    res = next(s for s in data["sections"] if s["title"].startswith("Passivity verdicts"))
    verdicts = {k: v["verdict"] for k, v in res["data"]["results"].items()}
    assert verdicts["hand/assistive/trail"] == "not passive"
    # in memory the verdicts are typed; in the JSON they are the same text
    mem = next(s for s in secs if s.title.startswith("Passivity verdicts"))
    assert all(isinstance(v["verdict"], PassivityVerdict) for v in mem.data["results"].values())
    assert all(v == "passive" for k, v in verdicts.items() if k != "hand/assistive/trail")
    assert ok, [c.name for s in secs for c in s.checks if not (c.passed or c.finding)]


@pytest.mark.slow
def test_cli_passivity(cli, tmp_path) -> None:

    r = run_process([str(cli), "passivity", "--out", str(tmp_path), "--quiet"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "passivity.md").exists()


def test_cli_table_points_at_the_report() -> None:
    import importlib

    from hsc_verify.cli import COMMANDS
    from hsc_verify.reports.passivity import passivity_command

    module, func = COMMANDS["passivity"].split(":")
    assert getattr(importlib.import_module(f"hsc_verify.{module}"), func) is passivity_command
