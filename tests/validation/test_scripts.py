"""Smoke runs of the ``validation/`` scripts with tiny budgets (as cleanrl's tests/test_mujoco.py).

Each script is run as a user runs it (``python validation/<name>.py ...``,
from the repository root, in a fresh interpreter) and its outputs are read
back. The budgets are the smallest the scripts offer: ``crosscheck --fast``
and ``benchmark --repeat 1``.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.processes import run_process

REPO = Path(__file__).resolve().parents[2]
SCRIPTS = REPO / "validation"


def _run(script: str, *args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return run_process([sys.executable, str(SCRIPTS / script), *args], cwd=REPO,
                          capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize("script", ["crosscheck.py", "benchmark.py", "profile_loop.py",
                                    "compare_benchmark.py", "count_instructions.py"])
def test_script_help_lists_its_dataclass_options(script: str) -> None:
    p = _run(script, "--help", timeout=60)
    assert p.returncode == 0, p.stderr
    assert "--out" in p.stdout and "(default:" in p.stdout


@pytest.mark.slow  # 27 s (the budget); the script runs whole in every reproduce
def test_crosscheck_script_fast(tmp_path: Path) -> None:
    out = tmp_path / "crosscheck"
    p = _run("crosscheck.py", "--fast", "--out", str(out), timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    report = json.loads((out / "crosscheck.json").read_text())
    assert report["passed"] is True and report["meta"]["fast"] is True
    assert sum(len(s["checks"]) for s in report["sections"]) > 0
    md = (out / "crosscheck.md").read_text()
    assert md.startswith("# hsc_verify cross-check report") and " 0 failed." in md
    for s in report["sections"]:
        for f in s["figures"]:
            assert (out / f).stat().st_size > 0, f
    # the third exact solver: DAQP against the active set on the same QPs (issue 13)
    daqp = [c for s in report["sections"] for c in s["checks"] if "DAQP" in c["name"]]
    assert len(daqp) >= 3 and all(c["passed"] for c in daqp), daqp


def test_benchmark_script_one_repeat(tmp_path: Path) -> None:
    out = tmp_path / "bench" / "benchmark.json"
    # without the compiled nonlinear C/GMRES: its first run compiles for about 90 s
    # (tests/hsc_verify/solvers/test_nl_solvers.py checks it at a small horizon)
    p = _run("benchmark.py", "--repeat", "1", "--no-compile", "--out", str(out), timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    res = json.loads(out.read_text())
    assert json.loads(p.stdout) == res  # the JSON is printed and written
    assert res["repeat"] == 1
    for key in ("exact", "exact_certified", "clarabel", "daqp", "cgmres", "ibr"):
        assert res["run_s"][key] > 0, key
    for key in ("exact_warm", "exact_cold", "clarabel", "daqp_warm", "daqp_cold",
                "ibr_one_sweep", "cgmres", "nl_cgmres"):
        assert res["update_s"][key] > 0, key
    assert "nl_cgmres_compiled" not in res["update_s"] and "nl_compile" not in res
    assert res["n_updates"] == 450 and res["run_ratio_exact_certified_over_warm_updates"] == (
        pytest.approx(res["run_s"]["exact_certified"] / (450 * res["update_s"]["exact_warm"])))
    assert res["update_ratio_daqp_warm_over_exact"] == pytest.approx(
        res["update_s"]["daqp_warm"] / res["update_s"]["exact_warm"])
    cases = res["update_exact_vs_daqp_us"]  # every reference point of every mode
    assert len(cases) == 12 and all(c["exact_warm_us"] > 0 and c["daqp_warm_us"] > 0
                                    for c in cases)
    for part in ("policy_run_s", "policy_run_cold_s"):  # infer against fixed, same process
        assert res[part]["fixed"] > 0 and res[part]["infer"] > 0, part
    assert res["run_ratio_infer_over_fixed"] == pytest.approx(
        res["policy_run_s"]["infer"] / res["policy_run_s"]["fixed"])
    assert set(res["targets"]) and all(isinstance(v, bool) for v in res["targets"].values())


def test_profile_script_one_repeat(tmp_path: Path) -> None:
    """``validation/profile_loop.py``: the medians of both runs and the profile's table."""
    out = tmp_path / "profile.md"
    p = _run("profile_loop.py", "--repeat", "1", "--profiled", "1", "--top", "5",
             "--out", str(out))
    assert p.returncode == 0, p.stderr
    text = out.read_text(encoding="utf-8")
    assert text.strip() == p.stdout.strip()  # printed and written
    rows = {ln.split("|")[1].strip(): float(ln.split("|")[2]) for ln in text.splitlines()
            if ln.startswith("| uncertified") or ln.startswith("| certified")}
    assert set(rows) == {"uncertified", "certified"} and all(v > 0 for v in rows.values())
    assert "450 updates" in text and text.count("(") >= 5 and "ncalls" in text


@pytest.mark.slow  # two benchmarks of about 12 s each
def test_compare_benchmark_script_one_round(tmp_path: Path) -> None:
    """``validation/compare_benchmark.py``: HEAD against itself in a worktree, one round."""
    out = tmp_path / "cmp.md"
    p = _run("compare_benchmark.py", "--base", "HEAD", "--new", "HEAD", "--rounds", "1",
             "--repeat", "1", "--out", str(out), timeout=280)
    assert p.returncode == 0, p.stderr
    rows = [ln for ln in out.read_text(encoding="utf-8").splitlines() if ln.startswith("| `")]
    assert any("run_s.exact`" in ln for ln in rows)
    assert all(float(ln.split("|")[4]) > 0 for ln in rows)
    listed = subprocess.run(["git", "worktree", "list"], cwd=REPO, capture_output=True,
                            text=True, check=True).stdout
    assert "tree0" not in listed and "tree1" not in listed  # removed afterwards


def test_population_training_script_tables_the_variants(tmp_path: Path) -> None:
    """``validation/population_training.py`` on the committed variant B's log: its best
    validation is the log's smallest (avoidable collisions, ratio)."""
    log_path = REPO / "validation/reports/population_training/training_B.json"
    if not log_path.is_file():
        pytest.skip("the committed population training log is not present")
    run_dir = tmp_path / "B"
    run_dir.mkdir()
    (run_dir / "training.json").write_bytes(log_path.read_bytes())
    p = _run("population_training.py", "--out", str(tmp_path / "out"), f"B={run_dir}")
    assert p.returncode == 0, p.stderr
    log = json.loads(log_path.read_text())
    best = min(log["eval"], key=lambda e: (e["avoidable_collisions"], e["geomean_ratio"]))
    row = next(ln for ln in (tmp_path / "out/variants.md").read_text().splitlines()
               if ln.startswith("| B |"))
    assert f"{best['episode']}: {best['avoidable_collisions']}, " \
           f"{best['geomean_ratio']:.3f}" in row
    assert (tmp_path / "out/variants.png").stat().st_size > 10_000
