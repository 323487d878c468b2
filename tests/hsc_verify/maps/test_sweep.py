"""Tests of :mod:`hsc_verify.maps.sweep`: conventions.md properties 1-3 and 8, the backends.

Oracles:

- the definitions J_coop = (J_H + J_A)/2, J_comp = (J_H - J_A)/2 (property 1);
- the y -> -y symmetry of scenario and plant, checked on maps that run every
  point (``mirror=False``) with random parameters and symmetric random grids,
  and on whole trajectories (property 2);
- every update's exact best responses (the Nash gap, property 3);
- the statements of conventions.md property 8 on the default parameters;
- the same sweep on the sequential and Dask backends (loky: through the CLI
  in ``tests/hsc_verify/reports/test_maps.py``).

Properties 4-7 are in ``test_properties.py``, the data set and its file in
``test_dataset.py``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from hypothesis import given, settings

from hsc_verify import cli as cli_module
from hsc_verify import solvers
from hsc_verify.config import ConfigError, load_config
from hsc_verify.maps import MAP_VARIABLES, MIRRORED_SIGN, compute_map, weight_grid
from hsc_verify.params import MODES
from hsc_verify.scenario.obstacle import preferred_path
from hsc_verify.sim import Setup, run
from hsc_verify.solvers.base import AbstractQPSolver
from hsc_verify.solvers.exact import ExactSolver
from hsc_verify.solvers.status import NashResult, SolverError, Status
from hsc_verify.testing import (
    conventions,
    map_overrides,
    modes,
    symmetric_weight_axes,
    weight_axes,
)
from tests.tolerances import (
    MIRROR_RTOL,
    NASH_GAP_RTOL,
    PATH_FOLLOW_ATOL,
    SEVERAL_TIMES,
)

COSTS = ("J_H", "J_A", "J_coop", "J_comp")


def _cfg(overrides: dict | None = None):
    return load_config(overrides=overrides or {})


def _sweep(cfg, mds, w_hr=None, w_ar=None, grid=None, mirror=False) -> xr.Dataset:
    return compute_map(cfg, mds, grid, w_hr=w_hr, w_ar=w_ar, backend="sequential",
                       mirror=mirror)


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


@pytest.mark.parametrize("sets", [
    ["disturbance.kind=torque", "disturbance.amplitude=0.5", "disturbance.start=1",
     "disturbance.duration=1"],
    ["driver.intent_noise=0.05"],
])
def test_what_breaks_the_mirror_is_never_mirrored(sets: list[str]) -> None:
    """A road disturbance or a driver's intent noise is the same at both points of a
    pair, not mirrored with them: a pair's runs are not each other's mirror, and the map
    runs every point (its values are those of a map without the mirror)."""
    from hsc_verify.api import simulate_json
    from hsc_verify.maps.sweep import mirror_breaker

    cfg = load_config(sets=sets)
    assert mirror_breaker(cfg) is not None and mirror_breaker(load_config()) is None
    r, _ = simulate_json(cfg, "neutral", 0.3, 0.6)
    m, _ = simulate_json(cfg, "neutral", 0.7, 0.4)
    assert abs(r["y_at_obstacle"] + m["y_at_obstacle"]) > 1e-3  # not each other's mirror
    ds = compute_map(cfg, ("neutral",), 3, backend="sequential")
    assert ds.attrs["mirror_symmetry_used"] == 0 and ds.attrs["n_runs"] == 9
    # every point is the run hsc-verify simulate makes there (its driver, its observer)
    w = ds["w_HR"].values
    got = ds["y_at_obstacle"].sel(mode="neutral").values
    for i, j in ((0, 2), (2, 0), (1, 1)):
        ref, _ = simulate_json(cfg, "neutral", float(w[i]), float(w[j]))
        assert got[i, j] == ref["y_at_obstacle"]


def test_a_map_with_the_sensors_and_filters_is_refused() -> None:
    """A map runs no observer: with estimation on it would not be simulate's runs."""
    with pytest.raises(ConfigError, match=r"^estimation\.enabled = true: maps run without"):
        compute_map(load_config(sets=["estimation.enabled=true"]), ("neutral",), 3,
                    backend="sequential")


def test_a_map_runs_the_configuration_s_driver() -> None:
    """driver.model = two_point: every point is simulate's run with that driver (the
    family mirrors, so the mirror is used)."""
    from hsc_verify.api import simulate_json

    cfg = load_config(sets=["driver.model=two_point"])
    ds = compute_map(cfg, ("assistive",), 3, backend="sequential")
    assert ds.attrs["mirror_symmetry_used"] == 1
    w = ds["w_HR"].values
    for i, j in ((0, 2), (2, 0), (1, 1), (0, 0)):
        ref, _ = simulate_json(cfg, "assistive", float(w[i]), float(w[j]))
        assert ds["y_at_obstacle"].sel(mode="assistive").values[i, j] == pytest.approx(
            ref["y_at_obstacle"], rel=MIRROR_RTOL, abs=1e-12)  # a mirrored point: to MIRROR_RTOL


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


# ------------------------------------------------------------ grid, axes, backends, failures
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


class _NaNAtUpdate2(AbstractQPSolver):
    """A solver that returns NaN moves at its third update (after a reset)."""

    name = "fake"
    exact = True
    warm_start = True

    def __init__(self) -> None:
        self.j = 0

    def reset(self) -> None:
        self.j = 0

    def solve_rhs(self, wg, b) -> NashResult:
        self.j += 1
        fill = np.nan if self.j == 3 else 0.0
        return NashResult(np.full(2 * wg.game.n_control, fill), Status.SOLVED)


def test_solver_failure_names_the_map_point_and_exits_3(
        monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
        tmp_path: Path) -> None:
    # run_row builds its solver with hsc_verify.solvers.make_solver
    monkeypatch.setattr(solvers, "make_solver", lambda name, cfg: _NaNAtUpdate2())
    with pytest.raises(SolverError, match=r"fake failed at update 2.*map point neutral, "
                                          r"w_HR = 0, w_AR = 0\)"):
        compute_map(_cfg(), ("neutral",), 2, backend="sequential")
    out = tmp_path / "m.nc"
    status = cli_module.main(["map", "--mode", "neutral", "--grid", "2", "--backend",
                              "sequential", "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert status == 3 and err.count("\n") == 1 and "map point neutral" in err
    assert not out.exists()


def test_a_row_on_a_warm_setup_equals_a_row_on_a_fresh_one() -> None:
    """run_row(setup=...): the explorer's kept model gives the row built from scratch."""
    from hsc_verify.maps.sweep import run_row

    cfg = load_config(sets=["scenario.duration=3.0"])
    warm = Setup.build(cfg, "assistive")
    w_ars = [0.0, 0.3, 0.8]
    run(warm, 0.4, 0.3, ExactSolver())  # its caches filled by another run first
    fresh, _ = run_row(dict(cfg.values), "assistive", 0.4, w_ars)
    for _ in range(2):  # and again, on the games the first row built
        again, _ = run_row(dict(cfg.values), "assistive", 0.4, w_ars, setup=warm)
        np.testing.assert_array_equal(again, fresh)
    with pytest.raises(ValueError, match="not the model of mode 'neutral'"):
        run_row(dict(cfg.values), "neutral", 0.4, w_ars, setup=warm)
    other = dict(cfg.values) | {"scenario.duration": 2.0}
    with pytest.raises(ValueError, match="at these configuration values"):
        run_row(other, "assistive", 0.4, w_ars, setup=warm)


# ------------------------------------------------------------ slow: many random maps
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


# ------------------------------------------------------------------ the map's cost
@pytest.mark.parametrize("n", [2, 3, 4, 5, 21, 401])
def test_map_run_count_is_half_the_grid_with_the_mirror(n: int) -> None:
    """Closed form: the mirror pairs (i, j) ~ (n-1-i, n-1-j); the centre is its own pair."""
    from hsc_verify.maps.sweep import map_run_count

    assert map_run_count(3, n) == 3 * (n * n + n % 2) // 2
    assert map_run_count(2, n, mirror=False) == 2 * n * n


def test_map_run_count_is_what_compute_map_runs() -> None:
    from hsc_verify.maps.sweep import map_run_count

    cfg = load_config()
    for mirror in (True, False):
        ds = compute_map(cfg, ("neutral",), grid=4, backend="sequential", mirror=mirror)
        assert ds.attrs["n_runs"] == map_run_count(1, 4, mirror)


def test_estimate_map_scales_one_timed_run() -> None:
    from hsc_verify.maps.sweep import estimate_map, map_run_count

    est = estimate_map(load_config(), MODES, grid=41, n_jobs=3)
    assert est.n_runs == map_run_count(3, 41) and est.workers == 3
    assert 0.0 < est.seconds_per_run < 10.0
    assert est.seconds == pytest.approx(est.n_runs * est.seconds_per_run / 3, rel=1e-12)
