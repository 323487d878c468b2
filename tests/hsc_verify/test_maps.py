"""Tests of :mod:`hsc_verify.maps.sweep` (and the map figures): conventions.md properties 1-8.

Oracles:

- the definitions J_coop = (J_H + J_A)/2, J_comp = (J_H - J_A)/2 (property 1);
- the y -> -y symmetry of scenario and plant, checked on maps that run every
  point (``mirror=False``) with random parameters and symmetric random grids,
  and on whole trajectories (property 2);
- every update's exact best responses (the Nash gap, property 3);
- the statements of conventions.md properties 4-8 on the default parameters
  (small grids containing the corners here; the full 21 x 21 map under
  ``-m slow``);
- ``hsc-verify simulate --json`` at sampled points of a map written by the real
  ``hsc-verify map`` and opened in a fresh interpreter;
- the same sweep on the sequential, loky (through the CLI) and Dask backends.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from hypothesis import given, settings

from hsc_verify import cli as cli_module
from hsc_verify._version import __version__
from hsc_verify.config import ConfigError, load_config, validate
from hsc_verify.maps.conventions import CLASSES, interaction_class
from hsc_verify.maps.sweep import (
    MAP_VARIABLES,
    MIRRORED_SIGN,
    compute_map,
    corner_values,
    duality_size,
    open_map,
    role_swap_asymmetry,
    weight_grid,
    write_netcdf,
)
from hsc_verify.params import MODES
from hsc_verify.scenario.obstacle import preferred_path
from hsc_verify.sim import engine as closedloop
from hsc_verify.sim.engine import Setup, run
from hsc_verify.solvers.exact import ExactSolver
from hsc_verify.solvers.status import NashResult, SolverError, Status
from hsc_verify.testing import (
    conventions,
    map_overrides,
    modes,
    symmetric_weight_axes,
    weight_axes,
)
from hsc_verify.util.blas import blas_threads
from tests import reference
from tests.tolerances import (
    DUALITY_RTOL,
    MAP_EXTREMUM_RTOL,
    MAP_VS_SIMULATE_RTOL,
    MIRROR_RTOL,
    NASH_GAP_RTOL,
    NEUTRAL_FLAT_FRACTION,
    PATH_FOLLOW_ATOL,
    ROLE_SWAP_DECADE_FACTOR,
    SEVERAL_TIMES,
)

COSTS = ("J_H", "J_A", "J_coop", "J_comp")


@pytest.fixture(autouse=True, scope="module")
def _one_blas_thread():
    """Runs in this process with one BLAS thread (4x faster on 2 loaded cores)."""
    with blas_threads(1):
        yield


def _cfg(overrides: dict | None = None):
    return load_config(overrides=overrides or {})


def _sweep(cfg, mds, w_hr=None, w_ar=None, grid=None, mirror=False) -> xr.Dataset:
    return compute_map(cfg, mds, grid, w_hr=w_hr, w_ar=w_ar, backend="sequential",
                       mirror=mirror)


@pytest.fixture(scope="module")
def default_map5() -> xr.Dataset:
    """All modes, default parameters, 5 x 5 grid (0, 1/4, 1/2, 3/4, 1); mirror used."""
    return _sweep(_cfg(), MODES, grid=5, mirror=True)


# ------------------------------------------------------------ property 1
@settings(max_examples=6)
@given(map_overrides(), weight_axes(1, 3), weight_axes(1, 3), modes())
def test_p1_identity_on_random_grids_and_parameters(ov: dict, a: np.ndarray, b: np.ndarray,
                                                    mode: str) -> None:
    ds = _sweep(_cfg(ov), (mode,), a, b)
    for v in COSTS:
        assert np.all(np.isfinite(ds[v].values))
    scale = np.maximum(1.0, np.abs(ds["J_H"].values) + np.abs(ds["J_A"].values))
    np.testing.assert_array_less(np.abs(ds["J_H"] - ds["J_coop"] - ds["J_comp"]), 1e-12 * scale)
    np.testing.assert_array_less(np.abs(ds["J_A"] - ds["J_coop"] + ds["J_comp"]), 1e-12 * scale)


# ------------------------------------------------------------ property 2
@settings(max_examples=5)
@given(map_overrides(), symmetric_weight_axes(2, 3), symmetric_weight_axes(2, 4), modes())
def test_p2_mirror_symmetry_of_every_map_variable(ov: dict, a: np.ndarray, b: np.ndarray,
                                                  mode: str) -> None:
    """Every point run (mirror=False): values at (w_HR, w_AR) and (1 - w_HR, 1 - w_AR) agree."""
    ds = _sweep(_cfg(ov), (mode,), a, b, mirror=False).isel(mode=0)
    for name in MAP_VARIABLES:
        v = ds[name].values.astype(float)
        mirrored = MIRRORED_SIGN[name] * v[::-1, ::-1]
        if name == "collision":
            assert np.array_equal(v, mirrored)
            continue
        if name == "max_nash_gap":  # zero up to rounding: compare on the cost scale
            tol = MIRROR_RTOL * np.maximum(1.0, np.abs(ds["J_H"].values))
        else:
            tol = MIRROR_RTOL * np.maximum(1.0, np.abs(v))
        assert np.all(np.abs(v - mirrored) <= tol), name


@settings(max_examples=4)
@given(map_overrides(), conventions(), modes())
def test_p2_lateral_trajectory_is_mirrored(ov: dict, w: tuple[float, float], mode: str) -> None:
    setup = Setup.build(_cfg(ov), mode)
    r = run(setup, w[0], w[1], ExactSolver())
    m = run(setup, 1.0 - w[0], 1.0 - w[1], ExactSolver())
    scale = max(1.0, float(np.max(np.abs(r.y))))
    assert np.max(np.abs(r.y + m.y)) <= MIRROR_RTOL * scale
    assert np.max(np.abs(r.tau_T + m.tau_T)) <= MIRROR_RTOL * max(1.0, np.max(np.abs(r.tau_T)))


def test_p2_mirror_filled_map_equals_the_full_map(capsys: pytest.CaptureFixture[str]) -> None:
    cfg = _cfg()
    half = compute_map(cfg, ("active_safety",), 5, backend="sequential", progress=True)
    assert "/13 [" in capsys.readouterr().err  # the tqdm bar (13 runs), on stderr
    full = _sweep(cfg, ("active_safety",), grid=5, mirror=False)
    assert half.attrs["mirror_symmetry_used"] == 1 and full.attrs["mirror_symmetry_used"] == 0
    assert half.attrs["n_runs"] == 13 and full.attrs["n_runs"] == 25
    for name in MAP_VARIABLES:
        x, y = half[name].values.astype(float), full[name].values.astype(float)
        assert np.all(np.abs(x - y) <= MIRROR_RTOL * np.maximum(1.0, np.abs(y))), name


# ------------------------------------------------------------ property 3
@settings(max_examples=6)
@given(map_overrides(), weight_axes(1, 3), weight_axes(1, 3), modes())
def test_p3_every_point_is_a_nash_equilibrium(ov: dict, a: np.ndarray, b: np.ndarray,
                                              mode: str) -> None:
    ds = _sweep(_cfg(ov), (mode,), a, b)
    scale = np.maximum(1.0, np.maximum(np.abs(ds["J_H"]), np.abs(ds["J_A"])))
    assert np.all(np.isfinite(ds["max_nash_gap"].values))
    assert np.all(ds["max_nash_gap"].values <= NASH_GAP_RTOL * scale.values)


@settings(max_examples=4)
@given(map_overrides(), conventions(), modes())
def test_p3_nash_gap_below_tolerance_at_every_update(ov: dict, w: tuple[float, float],
                                                     mode: str) -> None:
    r = run(Setup.build(_cfg(ov), mode), w[0], w[1], ExactSolver())
    tol = NASH_GAP_RTOL * np.maximum(1.0, np.abs(r.J).max(axis=1))
    assert np.all(r.gap <= tol)


# ------------------------------------------------------------ properties 4, 5
def _check_p4(ds: xr.Dataset) -> None:
    for mode in MODES:
        J = ds["J_coop"].sel(mode=mode).values
        c = corner_values(ds, mode, "J_coop")
        lo, hi = J.min(), J.max()
        assert max(c["00"], c["11"]) <= lo * (1 + MAP_EXTREMUM_RTOL), mode
        if mode == "neutral":
            assert min(c["01"], c["10"]) >= (1 - NEUTRAL_FLAT_FRACTION) * hi
        else:
            assert min(c["01"], c["10"]) >= hi * (1 - MAP_EXTREMUM_RTOL), mode


def _check_p5(ds: xr.Dataset) -> None:
    for mode, sign in (("assistive", -1.0), ("active_safety", 1.0)):
        c = corner_values(ds, mode, "J_comp")
        amax = float(np.abs(ds["J_comp"].sel(mode=mode)).max())
        for k in ("01", "10"):
            assert sign * c[k] > 0, (mode, k, c[k])
            assert abs(c[k]) >= amax * (1 - MAP_EXTREMUM_RTOL), (mode, k)


def test_p4_coop_extremes_on_the_default_map(default_map5: xr.Dataset) -> None:
    _check_p4(default_map5)


def test_p5_comp_sign_and_extremes_on_the_default_map(default_map5: xr.Dataset) -> None:
    _check_p5(default_map5)


# ------------------------------------------------------------ property 6
def test_p6_role_swap_asymmetry_vanishes_as_the_column_stiffens(
        default_map5: xr.Dataset, record_property: pytest.RecordProperty) -> None:
    sizes = {1e3: role_swap_asymmetry(default_map5, "neutral")}
    for kt in (1e4, 1e5):
        sizes[kt] = role_swap_asymmetry(_sweep(_cfg({"plant.K_T": kt}), ("neutral",), grid=5,
                                               mirror=True), "neutral")
    for kt, s in sizes.items():
        record_property(f"role_swap_K_T_{kt:g}", {"coop": s["coop"], "comp": s["comp"]})
        print(f"K_T = {kt:g}: role-swap asymmetry coop {s['coop']:.3g}, comp {s['comp']:.3g}")
    # approximately symmetric at the default K_T (sizes reported above) ...
    assert sizes[1e3]["coop"] < 0.1 and sizes[1e3]["comp"] < 0.3
    # ... and decreasing monotonically, like 1/K_T
    for part in ("coop", "comp"):
        seq = [sizes[k][part] for k in (1e3, 1e4, 1e5)]
        assert seq[1] <= ROLE_SWAP_DECADE_FACTOR * seq[0], (part, seq)
        assert seq[2] <= ROLE_SWAP_DECADE_FACTOR * seq[1], (part, seq)


# ------------------------------------------------------------ property 7
def test_p7_assistive_is_active_safety_with_roles_swapped(
        default_map5: xr.Dataset, record_property: pytest.RecordProperty) -> None:
    d = duality_size(default_map5)
    record_property("duality", {"coop": d["coop"], "comp": d["comp"]})
    print(f"duality size: coop {d['coop']:.3g}, comp {d['comp']:.3g}")
    assert d["coop"] <= DUALITY_RTOL and d["comp"] <= DUALITY_RTOL


# ------------------------------------------------------------ property 8
@pytest.fixture(scope="module")
def marked_runs() -> dict:
    cfg = _cfg()
    out = {}
    for mode in MODES:
        setup = Setup.build(cfg, mode)
        out[mode] = {w: run(setup, 1.0, w, ExactSolver()).metrics for w in (0.0, 0.5, 1.0)}
    return out


def test_p8_neutral_opposite_intents_collide(marked_runs: dict) -> None:
    m = marked_runs["neutral"][0.0]
    assert m["collision"] and abs(m["y_at_obstacle"]) < 0.5  # the commands cancel near y = 0


def test_p8_assistive_follows_the_human_in_all_three_cases(marked_runs: dict) -> None:
    cfg = _cfg()
    sc = Setup.build(cfg, "assistive").scenario
    r_H = float(preferred_path(sc, sc.obstacle_x, 1.0, 0.0))
    for w, m in marked_runs["assistive"].items():
        assert not m["collision"], w
        assert abs(m["y_at_obstacle"] - r_H) <= PATH_FOLLOW_ATOL, w


def test_p8_active_safety_follows_the_automation_and_fights_hard(marked_runs: dict) -> None:
    sc = Setup.build(_cfg(), "active_safety").scenario
    for w, m in marked_runs["active_safety"].items():
        r_A = float(preferred_path(sc, sc.obstacle_x, w, 1.0 - w))
        assert abs(m["y_at_obstacle"] - r_A) <= PATH_FOLLOW_ATOL, w
    ms = marked_runs["active_safety"]
    assert ms[0.0]["max_abs_tau_t"] >= SEVERAL_TIMES * ms[1.0]["max_abs_tau_t"]


# ------------------------------------------------------------ data set, files, backends
def test_dataset_layout_and_attributes(default_map5: xr.Dataset) -> None:
    ds = default_map5
    assert tuple(ds["J_coop"].dims) == ("mode", "w_HR", "w_AR")
    assert list(ds["mode"].values) == list(MODES)
    np.testing.assert_array_equal(ds["w_HR"].values, weight_grid(5))
    for name in (*MAP_VARIABLES, "interaction_class"):
        assert name in ds
    assert ds["collision"].dtype == bool
    assert ds.attrs["hsc_verify_version"] == __version__
    assert ds.attrs["config.plant.K_T"] == 1000.0
    assert ds.attrs["config.mpc.theta_max"] == 1.0
    codes = ds["interaction_class"].values
    a = ds["interaction_class"].attrs
    for i, wh in enumerate(ds["w_HR"].values):
        for j, wa in enumerate(ds["w_AR"].values):
            assert CLASSES[codes[i, j]] == interaction_class(
                wh, wa, a["eps_undecided"], a["eps_comp"], a["eps_coop"])


def test_config_toml_attribute_round_trips(default_map5: xr.Dataset) -> None:
    cfg = _cfg()
    doc = tomllib.loads(default_map5.attrs["config_toml"])
    flat = {f"{s}.{k}": v for s, t in doc.items() for k, v in t.items()}
    assert dict(validate(flat).values) == dict(cfg.values)


def test_weight_grid_is_exactly_symmetric() -> None:
    for n in (2, 3, 5, 21, 40):
        w = weight_grid(n)
        assert w[0] == 0.0 and w[-1] == 1.0 and np.all(np.diff(w) > 0)
        k = (n + 1) // 2  # the mirror of a lower-half point is exactly the grid point
        assert all(w[n - 1 - i] == 1.0 - w[i] for i in range(k))
        np.testing.assert_allclose(w, np.arange(n) / (n - 1), rtol=0, atol=1e-15)
    with pytest.raises(ConfigError, match=r"map\.grid"):
        weight_grid(1)


def test_bad_axes_and_modes_are_refused() -> None:
    cfg = _cfg()
    with pytest.raises(ConfigError, match="w_AR"):
        compute_map(cfg, ("neutral",), w_hr=[0.0, 1.0], w_ar=[0.5, 1.5], backend="sequential")
    with pytest.raises(ConfigError, match="strictly increasing"):
        compute_map(cfg, ("neutral",), w_hr=[0.5, 0.2], w_ar=[0.0], backend="sequential")
    with pytest.raises(ConfigError, match="--mode"):
        compute_map(cfg, ("sporty",), 3, backend="sequential")


def test_write_is_atomic_under_interrupt(tmp_path: Path, default_map5: xr.Dataset,
                                         monkeypatch: pytest.MonkeyPatch) -> None:
    target = tmp_path / "maps.nc"
    write_netcdf(default_map5, target)
    before = target.read_bytes()
    umask = os.umask(0o022)
    os.umask(umask)
    assert target.stat().st_mode & 0o777 == 0o666 & ~umask  # not mkstemp's 0o600

    def half_written(self, path, *args, **kwargs):
        Path(path).write_bytes(b"CDF\x01 partial")
        raise KeyboardInterrupt

    monkeypatch.setattr(xr.Dataset, "to_netcdf", half_written)
    with pytest.raises(KeyboardInterrupt):
        write_netcdf(default_map5, target)
    assert target.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["maps.nc"]
    monkeypatch.undo()
    again = open_map(target)
    np.testing.assert_array_equal(again["J_coop"].values, default_map5["J_coop"].values)


def test_dask_local_cluster_gives_the_sequential_map() -> None:
    distributed = pytest.importorskip("distributed")
    cfg = _cfg()
    ref = _sweep(cfg, ("neutral", "assistive"), grid=3, mirror=True)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster, set_as_default=False) as client:
        ds = compute_map(cfg, ("neutral", "assistive"), 3, backend="dask", client=client)
        by_address = compute_map(cfg, ("neutral", "assistive"), 3, backend="dask",
                                 scheduler=cluster.scheduler_address)
    assert ds.attrs["backend"] == "dask"
    for name in MAP_VARIABLES:
        np.testing.assert_array_equal(ds[name].values, ref[name].values, err_msg=name)
        np.testing.assert_array_equal(by_address[name].values, ref[name].values, err_msg=name)


class _NaNAtUpdate2:
    """A solver that returns NaN moves at its third update (after a reset)."""

    name = "fake"

    def __init__(self) -> None:
        self.j = 0

    def reset(self) -> None:
        self.j = 0

    def solve(self, wg, d) -> NashResult:
        self.j += 1
        fill = np.nan if self.j == 3 else 0.0
        return NashResult(np.full(2 * wg.game.n_control, fill), Status.SOLVED)


def test_solver_failure_names_the_map_point_and_exits_3(
        monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
        tmp_path: Path) -> None:
    monkeypatch.setattr(closedloop, "make_solver", lambda name, cfg: _NaNAtUpdate2())
    with pytest.raises(SolverError, match=r"fake failed at update 2.*map point neutral, "
                                          r"w_HR = 0, w_AR = 0\)"):
        compute_map(_cfg(), ("neutral",), 2, backend="sequential")
    out = tmp_path / "m.nc"
    status = cli_module.main(["map", "--mode", "neutral", "--grid", "2", "--backend",
                              "sequential", "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert status == 3 and err.count("\n") == 1 and "map point neutral" in err
    assert not out.exists()


# ------------------------------------------------------------ the real command line
@pytest.fixture(scope="module")
def cli_map(tmp_path_factory: pytest.TempPathFactory, cli: Path) -> Path:
    out = tmp_path_factory.mktemp("map") / "tmp.nc"
    p = subprocess.run([str(cli), "map", "--mode", "all", "--grid", "3", "--out", str(out),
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
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 0, p.stderr
    got = json.loads(p.stdout)
    assert got["dims"] == {"mode": 3, "w_HR": 3, "w_AR": 3}
    assert set(MAP_VARIABLES) <= set(got["vars"])
    assert got["modes"] == list(MODES) and got["version"] == __version__
    assert got["backend"] == "loky"
    assert np.all(np.isfinite(got["J"]))
    assert cli_map.with_name("tmp_J.png").stat().st_size > 10_000


# (mode, w_HR, w_AR): one point run by the map, two filled in by mirror symmetry
SAMPLED = [("active_safety", 0.0, 0.5), ("assistive", 1.0, 0.0), ("neutral", 0.5, 1.0)]


@pytest.mark.parametrize(("mode", "w_hr", "w_ar"), SAMPLED)
def test_cli_map_agrees_with_simulate_json(cli_map: Path, cli: Path, mode: str, w_hr: float,
                                           w_ar: float) -> None:
    ds = open_map(cli_map).sel(mode=mode, w_HR=w_hr, w_AR=w_ar)
    p = subprocess.run([str(cli), "simulate", "--mode", mode, "--w-hr", str(w_hr), "--w-ar",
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
    p = subprocess.run([str(cli), "map", "--grid", "1", "--out", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    assert p.stderr.count("\n") == 1 and "map.grid = 1" in p.stderr
    assert not out.exists() and p.stdout == ""


# ------------------------------------------------------------ slow: the full default map
@pytest.mark.slow
def test_full_default_map_properties_1_to_7() -> None:
    ds = compute_map(_cfg(), MODES, 21, backend="loky")
    ident = np.abs(ds["J_H"] - ds["J_coop"] - ds["J_comp"]).max()
    assert float(ident) <= 1e-12 * float(ds["J_H"].max())
    assert float(ds["max_nash_gap"].max()) <= NASH_GAP_RTOL * max(1.0, float(ds["J_H"].max()))
    _check_p4(ds)
    _check_p5(ds)
    assert role_swap_asymmetry(ds, "neutral")["coop"] < 0.1
    d = duality_size(ds)
    assert d["coop"] <= DUALITY_RTOL and d["comp"] <= DUALITY_RTOL


@pytest.mark.slow
@settings(max_examples=40)
@given(map_overrides(), symmetric_weight_axes(2, 5), symmetric_weight_axes(2, 5), modes())
def test_slow_mirror_and_nash_on_many_random_maps(ov: dict, a: np.ndarray, b: np.ndarray,
                                                  mode: str) -> None:
    ds = _sweep(_cfg(ov), (mode,), a, b, mirror=False).isel(mode=0)
    for name in COSTS:
        v = ds[name].values
        assert np.all(np.abs(v - v[::-1, ::-1]) <= MIRROR_RTOL * np.maximum(1.0, np.abs(v)))
    scale = np.maximum(1.0, np.abs(ds["J_H"].values))
    assert np.all(ds["max_nash_gap"].values <= NASH_GAP_RTOL * scale)
