"""Smoke tests of the estimation report (:mod:`hsc_verify.reports.estimation`) and its command.

Oracles: the JSON contract of estimation.md ("Report": per mode, Q_d 9 × 9, R
6 × 6 and the steady-state gain 9 × 6), the model's own DARE gain
(:meth:`AugmentedModel.steady_state_gain`) and noise matrices, and the
report's structure (every check with a measured figure and a tolerance).
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

from hsc_verify.estimate.state import AugmentedModel
from hsc_verify.params import MODES
from hsc_verify.reports.estimation import EstimationSettings
from hsc_verify.sim import Setup
from hsc_verify.studies.estimation import plan_tasks
from tests.processes import run_process

FIGURES = ("estimation_traces.png", "estimation_belief.png", "estimation_consistency.png")


@pytest.fixture(scope="module")
def cli_report(cli: Path, tmp_path_factory: pytest.TempPathFactory
               ) -> tuple[Path, subprocess.CompletedProcess]:
    out = tmp_path_factory.mktemp("estimation")
    r = run_process([str(cli), "estimation", "--out", str(out), "--seeds", "2",
                        "--calibration-runs", "1", "--quiet"],
                       capture_output=True, text=True, timeout=120)
    return out, r


def test_cli_writes_the_report(cli_report: tuple[Path, subprocess.CompletedProcess]) -> None:
    out, r = cli_report
    # a 2-seed budget may fail a 95 % test: exit status 1, never a crash
    assert r.returncode in (0, 1) and "Traceback" not in r.stderr, r.stderr
    for f in ("estimation.md", "estimation.json", *FIGURES):
        assert (out / f).stat().st_size > 0, f
    md = (out / "estimation.md").read_text(encoding="utf-8")
    for f in FIGURES:
        assert f"]({f})" in md
    data = json.loads((out / "estimation.json").read_text(encoding="utf-8"))
    assert data["passed"] == (r.returncode == 0)
    assert data["meta"]["seeds"] == 2 and data["meta"]["calibration_runs"] == 1
    for sec in data["sections"]:
        for c in sec["checks"]:
            assert c["name"] and c["tolerance"] not in (None, "")
            assert isinstance(c["measured"], (int, float))


def test_json_contract_per_mode(cfg, cli_report: tuple[Path, subprocess.CompletedProcess]
                                ) -> None:
    out, _ = cli_report
    data = json.loads((out / "estimation.json").read_text(encoding="utf-8"))
    assert set(data["modes"]) == set(MODES)
    for mode in MODES:
        m = data["modes"][mode]
        Q, R, K = (np.array(m[k]) for k in ("process_noise", "measurement_noise",
                                            "steady_state_gain"))
        assert Q.shape == (9, 9) and R.shape == (6, 6) and K.shape == (9, 6)
        ref = AugmentedModel.from_setup(Setup.build(cfg, mode))
        # JSON floats round-trip exactly: the stored gain is the model's DARE gain
        np.testing.assert_array_equal(K, ref.steady_state_gain())
        np.testing.assert_array_equal(Q, ref.Q)
        np.testing.assert_array_equal(R, ref.R)
        # the defaults' theta_H jumps: their covariance and period
        np.testing.assert_array_equal(np.array(m["process_noise_jump"]), ref.Q_jump)
        assert m["jump_period"] == ref.period == 10
        # and filterpy's converged gain agrees with it to the spec's 1e-6
        Kf = np.array(m["filter_gain_converged"])
        assert np.abs(Kf - K).max() <= 1e-6 * np.abs(K).max()
        assert m["consistency"]["nees"]["dof"] == 9 and m["consistency"]["nis"]["dof"] == 6


def test_settings_plan_the_budget(cfg) -> None:
    st = EstimationSettings.tiny(seeds=3, calibration_runs=2, chunk=2)
    tasks = plan_tasks(cfg, st)
    kinds = [t[0] for t in tasks]
    assert kinds.count("model") == kinds.count("matched") == len(MODES)
    runs = [s for k, _, _, a in tasks if k == "consistency" for s in a[0]]
    assert sorted(runs) == sorted(list(range(3)) * len(MODES))
    calib = [r for k, _, _, a in tasks if k == "calibration" for r in a[0]]
    assert len(calib) == len(MODES) * (2 + 1)  # + the belief-figure run per mode
    truths = [r[1] for r in calib if r[0] >= 0]
    assert all(0.0 <= w <= 1.0 for w in truths) and len(set(truths)) == len(truths)
    assert EstimationSettings().seeds >= 50  # the spec's Monte Carlo size


def test_cli_table_points_at_the_report() -> None:
    import importlib

    from hsc_verify.cli import COMMANDS
    from hsc_verify.reports.estimation import estimation_command

    module, func = COMMANDS["estimation"].split(":")
    assert getattr(importlib.import_module(f"hsc_verify.{module}"), func) is estimation_command


def test_reproduce_joins_the_estimation_report(cfg, tmp_path: Path, monkeypatch) -> None:
    """``reproduce`` writes the estimation report into <out>/estimation/ and links it
    (the heavy reports are replaced by stubs: only the joining is tested here)."""
    from hsc_verify.reports import (
        conflicts,
        crosscheck,
        estimation,
        evaluate,
        passivity,
        population,
        reproduce,
        stability,
    )
    from hsc_verify.reports._report import Check, Section

    calls: dict[str, Path] = {}

    def report(name: str, ok: bool):
        def fn(cfg_, out, quiet=True):
            calls[name] = Path(out)
            return ok, [Section("s", checks=[Check("c", 1.0, 2.0, ok)])], {"elapsed_s": 0.1}
        return fn

    monkeypatch.setattr(crosscheck, "run_crosscheck", lambda c, out, quiet=True: 0)
    monkeypatch.setattr(evaluate, "evaluate", lambda *a, **k: {"claims": []})
    monkeypatch.setattr(conflicts, "conflict_study", lambda *a, **k: {
        "claims": [], "safety": [], "meta": {"n_runs": 0, "wall_seconds": 0.0}})
    monkeypatch.setattr(population, "population_study", lambda *a, **k: {
        "overall": [{"policy": "fixed", "deployable": True, "avoidable_collisions": 0,
                     "geomean_ratio": 1.5}], "meta": {"n_drivers": 0}, "acceptance": []})
    monkeypatch.setattr(stability, "stability_report", report("stability", True))
    monkeypatch.setattr(passivity, "passivity_report", report("passivity", True))
    monkeypatch.setattr(estimation, "estimation_report", report("estimation", False))
    (tmp_path / "reproduce.md").write_text("# reproduce\n", encoding="utf-8")
    payload: dict = {}
    ok = reproduce._analyses(cfg, tmp_path, payload, quiet=True)
    assert calls["estimation"] == tmp_path / "estimation"
    assert payload["reports"]["estimation"] == {
        "passed": False, "checks": 1, "failed": 1, "report": "estimation/estimation.md",
        "elapsed_s": 0.1, "summary": "0 of 1 checks passed, 1 FAILED"}
    assert [st["step"] for st in payload["steps"]] == [
        "crosscheck", "evaluation", "conflicts", "stability", "passivity", "estimation",
        "population"]  # each step's wall time
    assert not ok  # a failing estimation check fails reproduce, like stability/passivity
    md = (tmp_path / "reproduce.md").read_text(encoding="utf-8")
    assert "[estimation/estimation.md](estimation/estimation.md)" in md
