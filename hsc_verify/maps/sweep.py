"""Convention maps (conventions.md): the sweep, its data set, and ``hsc-verify map``.

A map is, for each interaction mode and every weight pair (w_HR, w_AR) of a
grid on [0, 1]^2 (w_iL = 1 - w_iR, w_itheta from the configuration), one exact
closed-loop run of the obstacle scenario and its metrics. The result is an
:class:`xarray.Dataset` with dims ``mode``, ``w_HR``, ``w_AR`` written to
NetCDF with the whole configuration in its attributes.

Scaling
-------
The work is chunked as one task per (mode, w_HR row): a task builds the mode's
:class:`~hsc_verify.sim.engine.Setup` once (about 1 ms) and runs the row's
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

import argparse
import math
import os
import sys
import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

import numpy as np

from ..config import Config, ConfigError, validate
from ..params import MODES
from ..solvers.status import SolverError
from ..util.atomic import atomic_path
from ..util.blas import blas_threads
from .conventions import CLASSES, interaction_classes, thresholds

if TYPE_CHECKING:  # xarray is imported lazily: sweep workers do not need it
    import xarray as xr

__all__ = [
    "MAP_VARIABLES",
    "MIRRORED_SIGN",
    "build_dataset",
    "compute_map",
    "config_attrs",
    "config_toml",
    "corner_values",
    "duality_size",
    "map_command",
    "open_map",
    "role_swap_asymmetry",
    "run_row",
    "weight_grid",
    "write_netcdf",
]

#: Data-set variable -> (run metric, units, long name).
MAP_VARIABLES: Mapping[str, tuple[str, str, str]] = MappingProxyType({
    "J_H": ("mean_J_H", "1",
            "human's equilibrium horizon cost J_H*, mean over the updates (m^2 and rad^2 "
            "terms with dimensionless weights)"),
    "J_A": ("mean_J_A", "1", "automation's equilibrium horizon cost J_A*, mean over the updates"),
    "J_coop": ("mean_J_coop", "1", "cooperative cost (J_H + J_A)/2, mean over the updates"),
    "J_comp": ("mean_J_comp", "1", "competitive cost (J_H - J_A)/2, mean over the updates"),
    "min_clearance": ("min_clearance", "m",
                      "min |y| - (W_obs + W_ego)/2 alongside the obstacle (negative: collision)"),
    "collision": ("collision", "1", "a plant step overlaps the obstacle"),
    "max_abs_tau_t": ("max_abs_tau_t", "N m", "max |tau_T|, torque-sensor torque"),
    "rms_tau_t": ("rms_tau_t", "N m", "RMS of tau_T over the run"),
    "max_nash_gap": ("max_nash_gap", "1",
                     "max over the updates of the Nash gap max_i [J_i(U) - min_V J_i(V, U_-i)]"),
    "y_at_obstacle": ("y_at_obstacle", "m", "lateral position y at the plant step nearest X_obs"),
})

#: Sign a variable takes at the mirror point (1 - w_HR, 1 - w_AR).
MIRRORED_SIGN: Mapping[str, float] = MappingProxyType(
    {k: (-1.0 if k == "y_at_obstacle" else 1.0) for k in MAP_VARIABLES})

_NAMES = tuple(MAP_VARIABLES)
_SYM_ATOL = 1e-12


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
    return bool(np.allclose(w + w[::-1], 1.0, rtol=0.0, atol=_SYM_ATOL))


def run_row(cfg_values: Mapping[str, Any], mode: str, w_hr: float, w_ars: Sequence[float],
            solver: str = "exact") -> tuple[np.ndarray, float]:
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
        Equilibrium solver name (:func:`hsc_verify.sim.engine.make_solver`).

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
    from ..sim.engine import Setup, make_solver, run

    t0 = time.perf_counter()
    cfg = validate(cfg_values)
    out = np.full((len(w_ars), len(_NAMES)), np.nan)
    with blas_threads(1):
        setup = Setup.build(cfg, mode)
        sol = make_solver(solver, cfg)
        for j, w_ar in enumerate(w_ars):
            try:
                m = run(setup, float(w_hr), float(w_ar), sol, "linear", certify=True).metrics
            except SolverError as exc:
                err = SolverError(exc.solver, exc.update, exc.status, _where(mode, w_hr, w_ar))
                err.point = (mode, float(w_hr), float(w_ar))
                raise err from exc
            for k, name in enumerate(_NAMES):
                v = m[MAP_VARIABLES[name][0]]
                out[j, k] = np.nan if v is None else float(v)
    return out, time.perf_counter() - t0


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
        Use mirror symmetry when both axes are symmetric about 1/2 (module
        docstring); False runs every point.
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
    if backend not in ("loky", "dask", "sequential"):
        raise ConfigError("--backend", backend, "must be 'loky', 'dask' or 'sequential'")
    n = cfg["map.grid"] if grid is None else grid
    a = weight_grid(n) if w_hr is None else _axis("w_HR", w_hr)
    b = weight_grid(n) if w_ar is None else _axis("w_AR", w_ar)
    use_mirror = bool(mirror and _symmetric(a) and _symmetric(b))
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
        for mi, i, cols, vals, secs in _execute(calls(), backend, n_jobs, scheduler, client,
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


def _execute(calls: Iterable[Any], backend: str, n_jobs: int, scheduler: str | None,
             client: Any, n_tasks: int) -> Iterator[Any]:
    """Run joblib calls on the chosen backend, yielding results as they finish."""
    import joblib

    if backend == "sequential":
        yield from joblib.Parallel(n_jobs=1, backend="sequential",
                                   return_as="generator_unordered")(calls)
        return
    if backend == "loky":
        jobs = joblib.cpu_count() if n_jobs == -1 else max(1, int(n_jobs))
        jobs = min(jobs, n_tasks)
        if jobs == 1:
            yield from _execute(calls, "sequential", 1, None, None, n_tasks)
            return
        with joblib.parallel_config(backend="loky", inner_max_num_threads=1):
            yield from joblib.Parallel(n_jobs=jobs, return_as="generator_unordered",
                                       batch_size=1)(calls)
        return
    # dask: the same joblib calls through joblib's Dask backend
    from distributed import Client, LocalCluster

    own: list[Any] = []
    try:
        if client is None:
            if scheduler:
                client = Client(scheduler, set_as_default=False)
            else:
                workers = joblib.cpu_count() if n_jobs == -1 else max(1, int(n_jobs))
                cluster = LocalCluster(n_workers=workers, threads_per_worker=1,
                                       processes=True, dashboard_address=None)
                own.append(cluster)
                client = Client(cluster, set_as_default=False)
            own.insert(0, client)
        with joblib.parallel_config(backend="dask", client=client):
            yield from joblib.Parallel(return_as="generator_unordered", batch_size=1)(calls)
    finally:
        for obj in own:
            obj.close()


def _axis(name: str, w: Sequence[float]) -> np.ndarray:
    arr = np.asarray(w, dtype=float)
    if arr.ndim != 1 or arr.size < 1 or not np.all(np.isfinite(arr)) \
            or np.any(arr < 0) or np.any(arr > 1):
        raise ConfigError(name, list(np.atleast_1d(arr)), "must be weights in [0, 1]")
    if np.any(np.diff(arr) <= 0):
        raise ConfigError(name, list(arr), "must be strictly increasing")
    return arr


# --------------------------------------------------------------- data set
def config_toml(cfg: Config) -> str:
    """The whole configuration as a TOML document (``None`` written as ``"none"``)."""
    lines: list[str] = []
    for sec, table in cfg.to_toml_dict().items():
        lines.append(f"[{sec}]")
        for k, v in table.items():
            lines.append(f"{k} = {_toml_value(v)}")
        lines.append("")
    return "\n".join(lines)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("inf" if v > 0 else "-inf") if v == v else "nan"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {v!r} as TOML")


def config_attrs(cfg: Config) -> dict[str, Any]:
    """Flattened ``config.<key>`` attributes (NetCDF-safe: no None, no bool)."""
    out: dict[str, Any] = {}
    for k, v in cfg.values.items():
        if v is None:
            v = "none"
        elif isinstance(v, bool):
            v = "true" if v else "false"
        elif isinstance(v, tuple):
            v = np.asarray(v, dtype=float)
        out[f"config.{k}"] = v
    return out


def build_dataset(cfg: Config, modes: Sequence[str], w_hr: np.ndarray, w_ar: np.ndarray,
                  values: np.ndarray, meta: Mapping[str, Any] | None = None) -> xr.Dataset:
    """Assemble the map data set.

    Parameters
    ----------
    cfg
        The configuration of the runs (stored as ``config_toml`` and
        ``config.<key>`` attributes).
    modes, w_hr, w_ar
        Coordinates.
    values
        (mode, w_HR, w_AR, variable) in the order of :data:`MAP_VARIABLES`.
    meta
        Extra attributes (timing, backend, mirror use).

    Returns
    -------
    xarray.Dataset
        Variables of :data:`MAP_VARIABLES` on (``mode``, ``w_HR``, ``w_AR``)
        (``collision`` boolean), ``interaction_class`` on (``w_HR``, ``w_AR``)
        as int8 codes with CF ``flag_values``/``flag_meanings``.
    """
    import xarray as xr

    from .._version import __version__

    dims = ("mode", "w_HR", "w_AR")
    data_vars: dict[str, Any] = {}
    for k, name in enumerate(_NAMES):
        metric, units, long_name = MAP_VARIABLES[name]
        v = values[..., k]
        if name == "collision":
            v = v > 0.5
        data_vars[name] = xr.Variable(dims, v, {"units": units, "long_name": long_name,
                                                "metric": metric})
    eps = thresholds(cfg)
    codes = interaction_classes(w_hr, w_ar, **eps)
    data_vars["interaction_class"] = xr.Variable(
        ("w_HR", "w_AR"), codes,
        {"long_name": "interaction class of the paper's §3.1 (hsc_verify.maps.conventions)",
         "flag_values": np.arange(len(CLASSES), dtype=np.int8),
         "flag_meanings": " ".join(c.replace(" ", "_") for c in CLASSES),
         **{k: v for k, v in eps.items()}})
    coords = {
        "mode": ("mode", np.array(list(modes), dtype=object),
                 {"long_name": "interaction mode (automation impedance z_A = rho z_H)"}),
        "w_HR": ("w_HR", np.asarray(w_hr, float),
                 {"units": "1", "long_name": "human weight on the right path (w_HL = 1 - w_HR)"}),
        "w_AR": ("w_AR", np.asarray(w_ar, float),
                 {"units": "1",
                  "long_name": "automation weight on the right path (w_AL = 1 - w_AR)"}),
        "rho": ("mode", np.array([cfg[f"modes.{m}"] for m in modes], float),
                {"units": "1", "long_name": "impedance ratio k_A/k_H = b_A/b_H"}),
    }
    attrs: dict[str, Any] = {
        "title": "hsc_verify convention map",
        "Conventions": "CF-1.8",
        "hsc_verify_version": __version__,
        "description": ("One exact closed-loop run of the obstacle scenario per (mode, w_HR, "
                        "w_AR); w_iL = 1 - w_iR, w_itheta from the configuration. Costs, not "
                        "values: the paper's Fig. 4 plots V = -J."),
        "plant": "linear",
        "config_toml": config_toml(cfg),
    }
    attrs.update({k: v for k, v in (meta or {}).items()})
    attrs.update(config_attrs(cfg))
    return xr.Dataset(data_vars, coords, attrs)


def write_netcdf(ds: xr.Dataset, path: str | os.PathLike[str], engine: str | None = None
                 ) -> Path:
    """Write ``ds`` to ``path`` atomically (temporary file in the same directory, then rename).

    An interrupt or error leaves any previous file at ``path`` untouched and no
    temporary file behind. ``engine`` defaults to ``h5netcdf`` (else ``netcdf4``).
    """
    if engine is None:
        engine = _default_engine()
    with atomic_path(path) as tmp:
        ds.to_netcdf(tmp, engine=engine)
    return Path(path)


def _default_engine() -> str:
    """``h5netcdf`` when it and h5py import, else ``netcdf4``."""
    try:
        import h5netcdf  # noqa: F401
        import h5py  # noqa: F401
    except ImportError:
        return "netcdf4"
    return "h5netcdf"


def open_map(path: str | os.PathLike[str]) -> xr.Dataset:
    """Load a map written by :func:`write_netcdf` into memory (file closed on return)."""
    import xarray as xr

    with xr.open_dataset(path) as ds:
        return ds.load()


# --------------------------------------------------------------- command
def map_command(cfg: Config, args: argparse.Namespace) -> int:
    """``hsc-verify map``: sweep, write the NetCDF data set and the PNG figures beside it.

    Files: ``OUT`` (the data set), ``<stem>_J.png`` (J_coop and J_comp heat
    maps per mode) and, with ``--values``, ``<stem>_V.png`` (the paper-style
    value surfaces V = -J). Prints one line per file on stdout.
    """
    if args.grid is not None:
        cfg = cfg.with_values({"map.grid": args.grid})
    if args.jobs is not None and args.jobs != -1 and args.jobs < 1:
        raise ConfigError("--jobs", args.jobs, "must be -1 (all cores) or >= 1")
    if args.scheduler and args.backend != "dask":
        raise ConfigError("--scheduler", args.scheduler, "needs --backend dask")
    out = Path(args.out)
    if out.exists() and out.is_dir():
        raise ConfigError("--out", str(out), "is a directory; give a file name such as maps.nc")
    modes = MODES if args.mode == "all" else (args.mode,)
    progress = not getattr(args, "quiet", False) and sys.stderr.isatty()
    ds = compute_map(cfg, modes, backend=args.backend, n_jobs=args.jobs,
                     scheduler=args.scheduler, mirror=not getattr(args, "no_mirror", False),
                     progress=progress)
    write_netcdf(ds, out)
    from ..reports.maps import plot_map_heatmaps, plot_map_values

    stem = out.with_suffix("")
    figs = [plot_map_heatmaps(ds, f"{stem}_J.png")]
    if getattr(args, "values", False):
        figs.append(plot_map_values(ds, f"{stem}_V.png"))
    nm = ds.sizes["mode"]
    print(f"wrote {out} ({nm} mode{'s' if nm != 1 else ''} x {ds.sizes['w_HR']} x "
          f"{ds.sizes['w_AR']}, {ds.attrs['n_runs']} runs in {ds.attrs['wall_seconds']:.1f} s, "
          f"{1e3 * ds.attrs['seconds_per_run']:.1f} ms per run)")
    for f in figs:
        print(f"wrote {f}")
    return 0


# --------------------------------------------------------------- analysis
def _square(ds: xr.Dataset) -> None:
    a, b = ds["w_HR"].values, ds["w_AR"].values
    if a.shape != b.shape or not np.allclose(a, b, rtol=0.0, atol=_SYM_ATOL):
        raise ValueError("role swaps need the same w_HR and w_AR axes")


def corner_values(ds: xr.Dataset, mode: str, var: str) -> dict[str, float]:
    """``var`` at the four corners, keyed ``"00"``, ``"11"`` (matched), ``"01"``, ``"10"``.

    The key is w_HR then w_AR; the axes must contain 0 and 1.
    """
    d = ds[var].sel(mode=mode)
    return {f"{a}{b}": float(d.sel(w_HR=float(a), w_AR=float(b), method="nearest"))
            for a, b in ((0, 0), (1, 1), (0, 1), (1, 0))}


def role_swap_asymmetry(ds: xr.Dataset, mode: str = "neutral") -> dict[str, float]:
    """Size of the role-swap asymmetry of one mode's map (conventions.md property 6).

    Returns
    -------
    dict
        ``coop`` = max |J_coop(a, b) - J_coop(b, a)| and ``comp`` =
        max |J_comp(a, b) + J_comp(b, a)|, both divided by max |J_coop| of the
        map (the cost scale; J_comp itself passes through zero), and ``scale``.
    """
    _square(ds)
    d = ds.sel(mode=mode)
    c, p = d["J_coop"].values, d["J_comp"].values
    s = float(np.nanmax(np.abs(c))) or 1.0
    return {"coop": float(np.nanmax(np.abs(c - c.T))) / s,
            "comp": float(np.nanmax(np.abs(p + p.T))) / s, "scale": s}


def duality_size(ds: xr.Dataset, first: str = "assistive", second: str = "active_safety"
                 ) -> dict[str, float]:
    """Size of the duality of two modes' maps with roles swapped (property 7).

    ``coop`` = max |J_coop(a, b) - J_coop'(b, a)|, ``comp`` =
    max |J_comp(a, b) + J_comp'(b, a)|, both divided by max |J_coop| of ``first``.
    """
    _square(ds)
    a, b = ds.sel(mode=first), ds.sel(mode=second)
    s = float(np.nanmax(np.abs(a["J_coop"].values))) or 1.0
    return {"coop": float(np.nanmax(np.abs(a["J_coop"].values - b["J_coop"].values.T))) / s,
            "comp": float(np.nanmax(np.abs(a["J_comp"].values + b["J_comp"].values.T))) / s,
            "scale": s}
