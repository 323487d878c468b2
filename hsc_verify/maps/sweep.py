"""Convention maps (conventions.md): the weight grid, the sweep and its backends.

A map is, for each interaction mode and every weight pair (w_HR, w_AR) of a
grid on [0, 1]^2 (w_iL = 1 - w_iR, w_itheta from the configuration), one exact
closed-loop run of the obstacle scenario and its metrics. The result is an
:class:`xarray.Dataset` with dims ``mode``, ``w_HR``, ``w_AR``
(:mod:`hsc_verify.maps.dataset`), written to NetCDF with the whole
configuration in its attributes; its figures and the ``hsc-verify map``
command are in :mod:`hsc_verify.reports.maps`.

Scaling
-------
The work is chunked as one task per (mode, w_HR row): a task builds the mode's
:class:`~hsc_verify.sim.setup.Setup` once (about 1 ms) and runs the row's
points with one solver (about 40 ms each). Tasks go through joblib: ``loky``
(processes, all cores) by default, ``dask`` on a ``distributed`` cluster via
``joblib.parallel_config(backend="dask")``, or ``sequential``. Each task runs
with one BLAS thread (:mod:`hsc_verify.util.blas`).

Mirror symmetry (conventions.md property 2: every cost at (w_HR, w_AR) equals
the one at (1 - w_HR, 1 - w_AR) and the trajectory is mirrored) halves the
work when both axes are symmetric about 1/2: only one point of each mirror
pair is run and the other is filled in (``y_at_obstacle`` with its sign
flipped). The data set says so in its ``mirror_symmetry_used`` attribute;
``mirror=False`` (``--no-mirror``) runs every point. The suite checks that both
agree to ``MIRROR_RTOL`` and that the symmetry holds on random parameters.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ..config import Config, ConfigError, validate
from ..params import MODES
from ..solvers.status import SolverError
from ..util.blas import blas_threads
from ..util.parallel import BACKENDS, execute, worker_count
from .dataset import MAP_VARIABLES, MIRRORED_SIGN, SYMMETRY_ATOL, build_dataset

if TYPE_CHECKING:  # xarray is imported lazily: sweep workers do not need it
    import xarray as xr

    from ..sim import Setup

__all__ = ["MapEstimate", "check_map_config", "compute_map", "estimate_map", "map_run_count",
           "mirror_breaker", "run_row", "weight_grid"]

_NAMES = tuple(MAP_VARIABLES)


def weight_grid(n: int) -> np.ndarray:
    """``n`` equally spaced weights on [0, 1] (both ends included), symmetric about 1/2."""
    if int(n) < 2:
        raise ConfigError("map.grid", n, "must be an integer >= 2")
    n = int(n)
    w = np.linspace(0.0, 1.0, n)
    k = (n + 1) // 2  # lower half (with the middle point when n is odd)
    w[n - k:] = 1.0 - w[:k][::-1]  # w[n-1-i] is exactly 1 - w[i]: the mirror of a grid point
    return w


def _symmetric(w: np.ndarray) -> bool:
    return bool(np.allclose(w + w[::-1], 1.0, rtol=0.0, atol=SYMMETRY_ATOL))


def mirror_breaker(cfg: Config) -> str | None:
    """What in ``cfg`` breaks the mirror symmetry of conventions.md, or None when it holds.

    The symmetry maps y to -y and every weight w to 1 - w; it holds for the
    scenario, the column, both agents' pictures of the obstacle and both
    driver families' laws, but not for what is not mirrored with them: a road
    disturbance (the same torque or force at both points of a pair), a game
    driver's intent noise (the same draws at both), a replayed recording.
    """
    if (cfg["disturbance.kind"] != "none" and cfg["disturbance.amplitude"] != 0
            and cfg["disturbance.duration"] > 0):
        return "a road disturbance (disturbance.kind) is not mirrored"
    if cfg["driver.model"] == "game" and cfg["driver.intent_noise"] > 0:
        return "the driver's intent noise (driver.intent_noise) is not mirrored"
    if cfg["driver.model"] == "replay":
        return "a replayed recording (driver.model = replay) is not mirrored"
    return None


def check_map_config(cfg: Config) -> None:
    """Refuse a configuration a map does not run as ``hsc-verify simulate`` would.

    A map's runs are fixed-weight runs with the configuration's driver
    (:func:`hsc_verify.sim.families.make_driver`) and no observer: with
    ``estimation.enabled`` the automation would play on its state estimate,
    which a map (below the estimators' layer) does not build.

    Raises
    ------
    ConfigError
        ``estimation.enabled = true``.
    """
    if cfg["estimation.enabled"]:
        raise ConfigError("estimation.enabled", True, "maps run without the sensors and "
                          "filters (set it false, or run single points with hsc-verify "
                          "simulate)")


def run_row(cfg_values: Mapping[str, Any], mode: str, w_hr: float, w_ars: Sequence[float],
            solver: str = "exact", setup: Setup | None = None) -> tuple[np.ndarray, float]:
    """Run one w_HR row of a mode's map (the unit of parallel work).

    Parameters
    ----------
    cfg_values
        ``dict(cfg.values)`` of a validated configuration (picklable).
    mode
        Interaction mode.
    w_hr
        Human's weight on the right path (w_HL = 1 - w_HR).
    w_ars
        Automation weights on the right path to run.
    solver
        Equilibrium solver name (:func:`hsc_verify.solvers.make_solver`).
    setup
        The mode's model of ``cfg_values``, already built (a long-lived worker
        keeps one: the explorer's), or None to build it here. A warm one is
        25-35 % faster per row (its discretisations and weighted games are
        built); the results are the same (each game is built deterministically).

    Returns
    -------
    values : numpy.ndarray
        (len(w_ars), len(MAP_VARIABLES)) metrics in the order of
        :data:`MAP_VARIABLES` (``collision`` as 0.0/1.0, a missing Nash gap as NaN).
    seconds : float
        Wall time of the task, s.

    Raises
    ------
    SolverError
        A run failed; the message names the map point and the update.
    """
    from ..sim import Setup, run
    from ..sim.families import make_driver
    from ..solvers import make_solver, paper_accept

    t0 = time.perf_counter()
    cfg = validate(cfg_values)
    out = np.full((len(w_ars), len(_NAMES)), np.nan)
    with blas_threads(1):
        if setup is None:
            setup = Setup.build(cfg, mode)
        elif setup.mode != mode or setup.cfg.values != cfg.values:
            raise ValueError(f"run_row: the given setup is not the model of mode {mode!r} "
                             "at these configuration values")
        sol = make_solver(solver, cfg)
        for j, w_ar in enumerate(w_ars):
            try:  # the driver of cfg, as hsc-verify simulate runs it
                m = run(setup, float(w_hr), float(w_ar), sol, "linear", certify=True,
                        accept=paper_accept(solver),
                        driver=make_driver(setup, sol, "linear")).metrics
            except SolverError as exc:
                err = SolverError(exc.solver, exc.update, exc.status, _where(mode, w_hr, w_ar))
                err.point = (mode, float(w_hr), float(w_ar))
                raise err from exc
            for k, name in enumerate(_NAMES):
                v = m[MAP_VARIABLES[name][0]]
                out[j, k] = np.nan if v is None else float(v)
    return out, time.perf_counter() - t0


def map_run_count(n_modes: int, grid: int, mirror: bool = True) -> int:
    """Closed-loop runs of a map of ``n_modes`` modes on the ``grid`` x ``grid`` weight grid.

    With ``mirror`` (the default of :func:`compute_map`) one run serves each
    mirror pair of points.
    """
    a = weight_grid(grid)
    return n_modes * sum(len(c) for _, c in _plan(a, a, bool(mirror and _symmetric(a))))


@dataclass(frozen=True)
class MapEstimate:
    """The expected cost of a map, from one timed run.

    Attributes
    ----------
    n_runs
        Closed-loop runs (:func:`map_run_count`).
    seconds_per_run
        Wall time of one run (the centre point w_HR = w_AR = 0.5 of the first
        mode, certified as in the map; its Setup built beforehand; the faster
        of two runs, the first paying one-time costs), s.
    workers
        Parallel workers assumed.
    """

    n_runs: int
    seconds_per_run: float
    workers: int

    @property
    def seconds(self) -> float:
        """Expected wall time, s (assuming a perfect parallel speed-up)."""
        return self.n_runs * self.seconds_per_run / self.workers


def estimate_map(cfg: Config, modes: Sequence[str] = MODES, grid: int | None = None,
                 n_jobs: int = -1, mirror: bool = True, solver: str = "exact") -> MapEstimate:
    """Time one run of the map :func:`compute_map` would compute and scale it (no sweep).

    ``n_jobs`` as in :func:`compute_map` (-1: every core this process may use).
    """
    from ..sim import Setup, run
    from ..solvers import make_solver, paper_accept

    n = cfg["map.grid"] if grid is None else grid
    with blas_threads(1):  # as in a worker; the mode's Setup is built once per row there
        setup, sol = Setup.build(cfg, modes[0]), make_solver(solver, cfg)
        secs = math.inf
        for _ in range(2):  # the first run in a process also pays one-time costs
            t0 = time.perf_counter()
            run(setup, 0.5, 0.5, sol, "linear", certify=True, accept=paper_accept(solver))
            secs = min(secs, time.perf_counter() - t0)
    return MapEstimate(map_run_count(len(modes), n, mirror and mirror_breaker(cfg) is None), secs,
                       worker_count(n_jobs))


def _plan(w_hr: np.ndarray, w_ar: np.ndarray, mirror: bool) -> list[tuple[int, list[int]]]:
    """(row, columns) to run; with mirror only one point of each mirror pair."""
    n, m = len(w_hr), len(w_ar)
    rows = []
    for i in range(n):
        if not mirror:
            rows.append((i, list(range(m))))
        elif i < n - 1 - i:
            rows.append((i, list(range(m))))
        elif i == n - 1 - i:
            rows.append((i, [j for j in range(m) if j <= m - 1 - j]))
    return rows


def compute_map(cfg: Config, modes: Sequence[str] = MODES, grid: int | None = None, *,
                w_hr: Sequence[float] | None = None, w_ar: Sequence[float] | None = None,
                backend: str = "loky", n_jobs: int = -1, scheduler: str | None = None,
                client: Any = None, mirror: bool = True, progress: bool = False,
                solver: str = "exact") -> xr.Dataset:
    """Sweep the weight grid for each mode; return the map data set.

    Parameters
    ----------
    cfg
        Validated configuration (the runs use it unchanged except the weights).
    modes
        Interaction modes to sweep, in order.
    grid
        Points per weight axis (default ``cfg["map.grid"]``); ignored for an
        axis given explicitly.
    w_hr, w_ar
        Explicit weight axes in [0, 1] (for property tests of random grids).
    backend
        ``"loky"`` (processes on this machine), ``"dask"`` (a ``distributed``
        cluster) or ``"sequential"``.
    n_jobs
        joblib workers (-1: all cores; loky only).
    scheduler
        Address of a Dask scheduler for ``backend="dask"``; without it and
        without ``client`` a ``LocalCluster`` of ``n_jobs`` single-threaded
        worker processes is started for the sweep.
    client
        An existing ``distributed.Client`` for ``backend="dask"``.
    mirror
        Use mirror symmetry when both axes are symmetric about 1/2 and the
        configuration keeps it (:func:`mirror_breaker`; module docstring);
        False runs every point.
    progress
        Show a tqdm bar on stderr.
    solver
        Equilibrium solver (``"exact"`` for maps).

    Returns
    -------
    xarray.Dataset
        See :func:`build_dataset`.

    Raises
    ------
    ConfigError
        A bad grid, mode or weight axis (before any run).
    """
    import joblib

    modes = tuple(modes)
    for md in modes:
        if md not in MODES:
            raise ConfigError("--mode", md, "must be one of " + ", ".join((*MODES, "all")))
    if backend not in BACKENDS:
        raise ConfigError("--backend", backend, "must be 'loky', 'dask' or 'sequential'")
    check_map_config(cfg)
    n = cfg["map.grid"] if grid is None else grid
    a = weight_grid(n) if w_hr is None else _axis("w_HR", w_hr)
    b = weight_grid(n) if w_ar is None else _axis("w_AR", w_ar)
    use_mirror = bool(mirror and _symmetric(a) and _symmetric(b) and mirror_breaker(cfg) is None)
    plan = _plan(a, b, use_mirror)
    cfg_values = dict(cfg.values)
    tasks = [(mi, i, cols) for mi in range(len(modes)) for i, cols in plan]
    tasks.sort(key=lambda t: -len(t[2]))  # long rows first: better load balance
    values = np.full((len(modes), len(a), len(b), len(_NAMES)), np.nan)
    n_runs = sum(len(c) for _, _, c in tasks)
    t0 = time.perf_counter()
    task_seconds = 0.0

    def calls() -> Iterator[Any]:
        for mi, i, cols in tasks:
            yield joblib.delayed(_indexed)(mi, i, cols, cfg_values, modes[mi], float(a[i]),
                                           [float(b[j]) for j in cols], solver)

    from tqdm import tqdm

    with tqdm(total=n_runs, unit="run", file=sys.stderr, disable=not progress,
              desc="map", leave=False) as bar:
        for mi, i, cols, vals, secs in execute(calls(), backend, n_jobs, scheduler, client,
                                                len(tasks)):
            if vals is None:
                name, update, status, point = secs
                raise SolverError(name, update, status, _where(*point))
            values[mi, i, cols] = vals
            task_seconds += secs
            bar.update(len(cols))
    wall = time.perf_counter() - t0
    if use_mirror:
        sign = np.array([MIRRORED_SIGN[k] for k in _NAMES])
        for mi in range(len(modes)):
            for i, cols in plan:
                for j in cols:
                    ii, jj = len(a) - 1 - i, len(b) - 1 - j
                    if (ii, jj) != (i, j):
                        values[mi, ii, jj] = values[mi, i, j] * sign
    meta = {"mirror_symmetry_used": int(use_mirror), "n_runs": n_runs,
            "backend": backend, "wall_seconds": wall,
            "seconds_per_run": task_seconds / max(n_runs, 1), "solver": solver}
    return build_dataset(cfg, modes, a, b, values, meta)


def _indexed(mi: int, i: int, cols: list[int], cfg_values: Mapping[str, Any], mode: str,
             w_hr: float, w_ars: list[float], solver: str) -> tuple[Any, ...]:
    """A task: run_row with its indices; a solver failure comes back as data.

    (SolverError does not survive pickling, so a worker returns its fields and
    the main process raises it again.)
    """
    try:
        vals, secs = run_row(cfg_values, mode, w_hr, w_ars, solver)
    except SolverError as exc:
        return mi, i, cols, None, (exc.solver, exc.update, exc.status, exc.point)
    return mi, i, cols, vals, secs


def _where(mode: str, w_hr: float, w_ar: float) -> str:
    return f"map point {mode}, w_HR = {w_hr:g}, w_AR = {w_ar:g}"


def _axis(name: str, w: Sequence[float]) -> np.ndarray:
    arr = np.asarray(w, dtype=float)
    if arr.ndim != 1 or arr.size < 1 or not np.all(np.isfinite(arr)) \
            or np.any(arr < 0) or np.any(arr > 1):
        raise ConfigError(name, list(np.atleast_1d(arr)), "must be weights in [0, 1]")
    if np.any(np.diff(arr) <= 0):
        raise ConfigError(name, list(arr), "must be strictly increasing")
    return arr
