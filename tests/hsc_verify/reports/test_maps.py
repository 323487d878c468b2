"""Smoke tests of ``hsc-verify map`` (:mod:`hsc_verify.reports.maps`), the real command line.

Oracles: the NetCDF file opened in a fresh interpreter; ``hsc-verify simulate
--json`` at sampled points of the map (one run by the map, two filled in by
mirror symmetry); the independent reference implementation at the marked
points; a bad grid refused in one line.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hsc_verify._version import __version__
from hsc_verify.maps import MAP_VARIABLES, open_map
from hsc_verify.params import MODES
from tests import reference
from tests.processes import run_process, spawned
from tests.tolerances import MAP_VS_SIMULATE_RTOL, NASH_GAP_RTOL


@pytest.fixture(scope="module")
def cli_map(tmp_path_factory: pytest.TempPathFactory, cli: Path) -> Path:
    out = tmp_path_factory.mktemp("map") / "tmp.nc"
    p = run_process([str(cli), "map", "--mode", "all", "--grid", "3", "--out", str(out),
                        "--jobs", "2", "--quiet"], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert p.stderr == ""
    assert f"wrote {out}" in p.stdout
    return out


def test_cli_map_opens_in_a_fresh_interpreter(cli_map: Path) -> None:
    code = (
        "import json, sys, xarray as xr\n"
        f"ds = xr.open_dataset({str(cli_map)!r})\n"
        "print(json.dumps({'dims': dict(ds.sizes), 'vars': sorted(ds.data_vars),"
        " 'modes': [str(m) for m in ds['mode'].values],"
        " 'version': ds.attrs['hsc_verify_version'], 'backend': ds.attrs['backend'],"
        " 'J': ds['J_coop'].values.tolist()}))\n")
    p = run_process([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 0, p.stderr
    got = json.loads(p.stdout)
    assert got["dims"] == {"mode": 3, "w_HR": 3, "w_AR": 3}
    assert set(MAP_VARIABLES) <= set(got["vars"])
    assert got["modes"] == list(MODES) and got["version"] == __version__
    assert got["backend"] == "loky"
    assert np.all(np.isfinite(got["J"]))
    assert cli_map.with_name("tmp_J.png").stat().st_size > 10_000


SAMPLED = [("active_safety", 0.0, 0.5), ("assistive", 1.0, 0.0), ("neutral", 0.5, 1.0)]


@pytest.mark.parametrize(("mode", "w_hr", "w_ar"), SAMPLED)
def test_cli_map_agrees_with_simulate_json(cli_map: Path, cli: Path, mode: str, w_hr: float,
                                           w_ar: float) -> None:
    ds = open_map(cli_map).sel(mode=mode, w_HR=w_hr, w_AR=w_ar)
    p = run_process([str(cli), "simulate", "--mode", mode, "--w-hr", str(w_hr), "--w-ar",
                        str(w_ar), "--json"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    sim = json.loads(p.stdout)
    for name, (metric, _, _) in MAP_VARIABLES.items():
        if name == "collision":
            assert bool(ds[name]) == sim[metric]
        elif name == "max_nash_gap":
            assert abs(float(ds[name]) - sim[metric]) <= NASH_GAP_RTOL * max(1, sim["mean_J_H"])
        else:
            ref = sim[metric]
            assert abs(float(ds[name]) - ref) <= MAP_VS_SIMULATE_RTOL * max(1.0, abs(ref)), name


REF_CASES = [c for c in reference.cases() if reference.parse_args(c)[1] == 1.0]


@pytest.mark.skipif(not REF_CASES, reason=reference.SKIP_REASON)
def test_cli_map_matches_the_independent_reference_at_the_marked_points(cli_map: Path) -> None:
    """The shared cases at w_HR = 1 (an independent implementation of the spec)."""
    ds = open_map(cli_map)
    tol = reference.tolerance()
    for case in REF_CASES:
        mode, w_hr, w_ar = reference.parse_args(case)
        d = ds.sel(mode=mode, w_HR=w_hr, w_AR=w_ar)
        got = {metric: (bool(d[name]) if name == "collision" else float(d[name]))
               for name, (metric, _, _) in MAP_VARIABLES.items()}
        bad = reference.mismatches(got, case["expected"], tol)
        assert not bad, (reference.case_id(case), bad)


def test_cli_map_refuses_a_bad_grid_in_one_line(tmp_path: Path, cli: Path) -> None:
    out = tmp_path / "m.nc"
    p = run_process([str(cli), "map", "--grid", "1", "--out", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    assert p.stderr.count("\n") == 1 and "--grid = 1: must lie in [2, 401]" in p.stderr
    assert not out.exists() and p.stdout == ""


def test_a_long_map_says_how_long_first_and_stops_on_ctrl_c(tmp_path: Path, cli: Path) -> None:
    """A 401 x 401 map of one mode (80,401 runs): one line with the estimate, then Ctrl-C."""
    import signal

    out = tmp_path / "big.nc"
    # SIGINT inherited as ignored (a background shell): the command handles it all the same
    with spawned([cli, "map", "--mode", "neutral", "--grid", "401", "--out", out],
                 stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                 preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN)) as p:
        line = p.stderr.readline()
        p.send_signal(signal.SIGINT)
        _, rest = p.communicate(timeout=120)
    assert line.startswith("hsc-verify map: 80,401 runs of about ") and "Ctrl-C stops it" in line
    assert p.returncode == 130 and rest.strip() == "hsc-verify: interrupted"
    assert not out.exists()


def test_uncertified_points_are_counted_and_marked(tmp_path: Path) -> None:
    """Issue 13: a map of the paper's 5-sweep IBR carries ``certified`` = 0 where a Nash gap
    is above the tolerance, and the heat map marks those cells (independent check: the
    gap itself against the stated tolerance)."""
    from hsc_verify.config import load_config
    from hsc_verify.maps.sweep import compute_map
    from hsc_verify.reports.maps import plot_map_heatmaps
    from hsc_verify.sim.result import CERTIFY_TOLERANCE

    cfg = load_config(sets=["scenario.duration=2.0"])
    ds = compute_map(cfg, ("neutral",), w_hr=[0.0, 1.0], w_ar=[0.0, 1.0],
                     backend="sequential", solver="ibr")
    gap_bad = ds["max_nash_gap"] > CERTIFY_TOLERANCE["nash_gap_rtol"] * np.maximum(
        1.0, np.maximum(abs(ds["J_H"]), abs(ds["J_A"])))
    assert bool(gap_bad.any())
    # a point with a gap above the tolerance is never reported certified
    assert bool(((ds["certified"] == 0) | ~gap_bad).all())
    png = plot_map_heatmaps(ds, tmp_path / "unc.png")
    assert png.stat().st_size > 10_000
