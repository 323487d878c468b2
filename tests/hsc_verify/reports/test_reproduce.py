"""Tests of :mod:`hsc_verify.reports.reproduce`: the Figs 4-7 report is complete and consistent.

Oracles: the list of §4 claims (Figs 4-7) and of conventions.md properties the
report must decide; the marked runs recomputed here; the Markdown table has a
row per claim with a verdict.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hsc_verify.config import load_config
from hsc_verify.reports.reproduce import reproduce
from hsc_verify.sim import Setup, run
from hsc_verify.solvers.exact import ExactSolver
from hsc_verify.util.blas import blas_threads
from tests.tolerances import MAP_VS_SIMULATE_RTOL

#: Every claim the report must decide (Fig. 4 per mode, Figs 5-7, properties).
REQUIRED = {
    *(f"4.{k}.{m}" for k in ("coop-best", "coop-worst", "comp-extreme")
      for m in ("assistive", "neutral", "active_safety")),
    "4.comp-sign.assistive", "4.comp-sign.active_safety",
    "5.conflict-collides", "5.agree-small-torque", "5.undecided", "5.comp-similar",
    "6.follows-human", "6.small-torque", "7.follows-automation", "7.conflict-torque",
    "P1.identity", "P2.mirror", "P3.nash", "P6.role-swap", "P7.duality",
}


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("reproduce")
    with blas_threads(1):
        payload = reproduce(load_config(), out, grid=5, backend="sequential")
    return out, payload


def test_every_claim_is_decided_as_the_spec_expects(report: tuple[Path, dict]) -> None:
    out, p = report
    ids = {c["id"] for c in p["claims"]}
    assert ids == REQUIRED
    for c in p["claims"]:
        assert c["measured"] and c["criterion"] and c["source"], c["id"]
        assert c["as_expected"], c
    assert p["all_as_expected"]
    assert json.loads((out / "reproduce.json").read_text())["n_claims"] == len(REQUIRED)


def test_markdown_has_one_row_per_claim_and_the_class_table(report: tuple[Path, dict]) -> None:
    out, p = report
    md = (out / "reproduce.md").read_text()
    rows = [line for line in md.splitlines() if line.startswith("| ") and " | " in line]
    for cid in REQUIRED:
        row = next(r for r in rows if r.startswith(f"| {cid} |"))
        assert row.rstrip().endswith("|") and ("✓" in row or "✗" in row)
        assert row.count(" | ") == 5  # six cells: no stray '|' inside a cell
    for cls in ("uncooperative", "undecided", "cooperative"):
        assert f"| {cls} |" in md
    for f in p["figures"]:
        assert (out / f).stat().st_size > 10_000
        assert f"]({f})" in md
    assert {"fig4_maps.png", "fig4_values.png", "fig5_neutral.png", "fig6_assistive.png",
            "fig7_active_safety.png"} == set(p["figures"])
    assert (out / "maps.nc").exists()


def test_marked_points_table_matches_direct_runs(report: tuple[Path, dict]) -> None:
    _, p = report
    cfg = load_config()
    rows = [t for t in p["marked_points"] if t["mode"] == "active_safety" and t["w_AR"] == 0.0]
    assert len(rows) == 1 and rows[0]["class"] == "uncooperative" and rows[0]["figure"] == 7
    with blas_threads(1):
        m = run(Setup.build(cfg, "active_safety"), 1.0, 0.0, ExactSolver()).metrics
    for key, name in (("max_abs_tau_t", "max_abs_tau_t"), ("J_comp", "mean_J_comp"),
                      ("y_at_obstacle", "y_at_obstacle")):
        assert abs(rows[0][key] - m[name]) <= MAP_VS_SIMULATE_RTOL * max(1.0, abs(m[name]))
