"""Tiny-budget smoke runs of the CleanRL-style scripts ``analysis/stability.py`` and
``analysis/passivity.py`` (as in ``cleanrl:tests/test_mujoco.py``): each runs as a
subprocess with its ``Args`` flags, exits 0 and writes its report."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from tests.processes import run_process

REPO = Path(__file__).resolve().parents[3]

SCRIPTS = {
    "stability": ["--weight-grid", "3", "--effort-grid", "3", "--speed-points", "3",
                  "--ratio-points", "3", "--decay-duration", "10", "--literal-duration", "30"],
    "passivity": ["--ratio-points", "5", "--energy-periods", "3"],
}


# 6-7 s each: the analyses themselves are run by tests/hsc_verify/reports/test_stability.py
# and test_passivity.py (test_small_report_is_complete) in the default suite; the scripts'
# own flags are checked below
@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(SCRIPTS))
def test_analysis_script_runs_with_a_tiny_budget(name: str, tmp_path: Path) -> None:
    script = REPO / "analysis" / f"{name}.py"
    r = run_process([sys.executable, str(script), "--out", str(tmp_path), "--quiet",
                        *SCRIPTS[name]], capture_output=True, text=True, timeout=300, cwd=REPO)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "all checks passed" in r.stdout
    data = json.loads((tmp_path / f"{name}.json").read_text())
    assert data["passed"] is True
    assert (tmp_path / f"{name}.md").stat().st_size > 0
    assert sorted(p.name for p in tmp_path.glob("*.png")) == sorted(data_figures(data))


def data_figures(data: dict) -> list[str]:
    """The figure files the report's JSON lists."""
    return [f for s in data["sections"] for f in s["figures"]]


@pytest.mark.parametrize("name", sorted(SCRIPTS))
def test_analysis_script_flags_are_the_args_fields(name: str) -> None:
    r = run_process([sys.executable, str(REPO / "analysis" / f"{name}.py"), "--help"],
                       capture_output=True, text=True, timeout=120, cwd=REPO)
    assert r.returncode == 0, r.stderr
    for flag in ("--out", "--config", "--sets", "--quiet", *SCRIPTS[name][::2]):
        assert flag in r.stdout
