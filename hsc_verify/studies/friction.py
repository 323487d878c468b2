"""The friction study of nonlinear_game.md: mu x speed x mode x prediction, run and assembled.

In every cell the human and the automation agree (w_HR = w_AR = 0.2, the
conflict study's agreement case) and drive the *nonlinear* plant (Fiala tyres
at ``plant.mu``, global kinematics, CVODES) at forward speed ``plant.v_x``,
each agent predicting either with the linear ZOH model (``mpc.prediction =
linear``, the exact box QP) or with the nonlinear model (``nonlinear``,
C/GMRES by default). One run per cell, 9 s, certified: every update's
natural residual and the local Nash gap (IPOPT) at every ``gap_every``-th
update of the nonlinear game; the linear game's exact certificate at every
update.

Tasks: one per (mu, speed, mode) running both predictions, on the sweep
engine of the maps (:func:`hsc_verify.util.parallel.execute`: joblib loky,
dask or sequential), one BLAS thread each. C/GMRES runs with
``cgmres.fallback = true``: when its residual guard trips, the semismooth
Newton solver answers that update (counted in ``fallback_updates``); a run
whose solve still fails is recorded as failed (``failed`` = 1, its metrics
NaN), not dropped, and re-run with semismooth Newton as below. C/GMRES
takes one Newton step per update; where the
equilibrium moves faster than that (loss of grip at mu = 0.1 and 30 m/s) its
natural residual grows: a run with any update above :data:`POOR_RESIDUAL` is
re-run with semismooth Newton (every update to 1e-10 rad) and the re-run's
outcome is stored beside it (``check_*``), so that a claim never rests on a
lagging C/GMRES alone.

The grid: the issue's example (mu 1 .. 0.3 at 20 and 25 m/s) never loads the
tyres beyond 40 % of their grip in this agreement case (peak lateral
acceleration about 1.1 m/s^2), so the default grid goes down to mu = 0.1 and
up to 30 m/s, where the tyres saturate.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ..config import SCHEMA, Config, ConfigError, validate
from ..params import MODES
from ..solvers.status import SolverError, Status
from ..util.blas import blas_threads
from ..util.parallel import BACKENDS
from .tables import variables

if TYPE_CHECKING:
    import xarray as xr

__all__ = ["METRICS", "PREDICTIONS", "FrictionSettings", "build_dataset", "run_cell",
           "run_study"]

#: The agents' prediction models compared.
PREDICTIONS: tuple[str, ...] = ("linear", "nonlinear")

#: Per-run metrics of the data set: name -> (units, long name).
METRICS: Mapping[str, tuple[str, str]] = variables("""
collision           [1]     collision with the obstacle (1) or not (0)
min_clearance       [m]     clearance alongside the obstacle (negative: collision)
y_at_obstacle       [m]     lateral position at the plant step nearest the obstacle
int_abs_tau_t       [N m s] integral of |tau_T| over the run
max_abs_tau_t       [N m]   largest |tau_T|
max_abs_a_y         [m s-2] largest |lateral acceleration| (tyre forces / m)
max_abs_alpha_f     [rad]   largest |front slip angle|
max_abs_alpha_r     [rad]   largest |rear slip angle|
max_use_f           [1]     largest |F_yf| / (mu F_zf) (1: the front tyre saturates)
max_use_r           [1]     largest |F_yr| / (mu F_zr) (1: the rear tyre saturates)
max_abs_psi         [rad]   largest |yaw angle|
max_abs_beta        [rad]   largest |vehicle side-slip angle atan2(v_y, v_x)|
max_kkt_residual    [rad]   largest natural residual of an update's equilibrium
max_nash_gap_rel    [1]     largest (sampled) Nash gap / max(1, |J|)
median_solve_ms     [ms]    median solve time per update
fallback_updates    [1]     updates answered by the Newton fallback of C/GMRES
poor_updates        [1]     updates whose natural residual exceeds POOR_RESIDUAL rad
check_collision     [1]     the semismooth-Newton re-run of a run with poor updates: collision
                            (NaN: not re-run)
check_min_clearance [m]     the Newton re-run's clearance
check_max_abs_beta  [rad]   the Newton re-run's largest |side-slip angle|
check_failed        [1]     the Newton re-run stopped on a solver failure
failed              [1]     the run stopped on a solver failure (1) or ran to the end (0)
run_seconds         [s]     wall time of the run (with its certificate)
""")
_NAMES = tuple(METRICS)
#: An update is *poor* when its natural residual |U - proj(U - F(U))|_inf exceeds
#: this, rad (5 % of theta_max; C/GMRES's barrier alone leaves ~1e-3): C/GMRES
#: was far from the equilibrium there, and the run is re-run with Newton.
POOR_RESIDUAL = 0.05
#: Time-history variables kept per run (decimated), with units.
_TRACES: tuple[tuple[str, str, str], ...] = (("X", "m", "longitudinal position"),
                                              ("y", "m", "lateral position"),
                                              ("tau_T", "N m", "torque-sensor torque"))


def _tuple(key: str, v: Sequence[Any], rule: Callable[[str, Any], Any]) -> tuple[Any, ...]:
    if isinstance(v, (str, bytes)) or not isinstance(v, Sequence) or not v:
        raise ConfigError(key, v, "must be a non-empty list")
    out = tuple(rule(key, x) for x in v)
    if len(set(out)) != len(out):
        raise ConfigError(key, list(v), "must not repeat a value")
    return out


@dataclass(frozen=True)
class FrictionSettings:
    """What the friction study runs and where.

    Attributes
    ----------
    mus
        Road friction values (``plant.mu``), in the order of the data set.
    speeds
        Forward speeds (``plant.v_x``), m/s.
    modes
        Interaction modes.
    predictions
        Prediction models (``mpc.prediction``).
    w_hr
        The human's and the automation's weight on the right path (agreement).
    solver
        Solver of the nonlinear game: ``cgmres`` (default), ``newton`` or ``ibr``.
    gap_every
        The nonlinear game's local Nash gap is certified every this many updates.
    trace_every
        Plant steps between the stored time-history samples.
    backend, n_jobs, scheduler
        The sweep engine's backend (``loky``, ``dask``, ``sequential``), workers
        (-1: all cores) and Dask scheduler address.
    """

    mus: tuple[float, ...] = (1.0, 0.6, 0.4, 0.3, 0.2, 0.15, 0.1)
    speeds: tuple[float, ...] = (20.0, 30.0)
    modes: tuple[str, ...] = MODES
    predictions: tuple[str, ...] = PREDICTIONS
    w_hr: float = 0.2
    solver: str = "cgmres"
    gap_every: int = 10
    trace_every: int = 10
    backend: str = "loky"
    n_jobs: int = -1
    scheduler: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "mus", _tuple("--mus", self.mus, SCHEMA["plant.mu"][0]))
        object.__setattr__(self, "speeds", _tuple("--speeds", self.speeds,
                                                  SCHEMA["plant.v_x"][0]))

        def choice(options: Sequence[str]) -> Callable[[str, Any], str]:
            def rule(key: str, v: Any) -> str:
                if v not in options:
                    raise ConfigError(key, v, "must be one of " + ", ".join(options))
                return str(v)
            return rule

        object.__setattr__(self, "modes", _tuple("--modes", self.modes, choice(MODES)))
        object.__setattr__(self, "predictions",
                           _tuple("--predictions", self.predictions, choice(PREDICTIONS)))
        if self.solver not in ("cgmres", "newton", "ibr"):
            raise ConfigError("--solver", self.solver, "must be one of cgmres, newton, ibr")
        if not 0.0 <= float(self.w_hr) <= 1.0:
            raise ConfigError("w_hr", self.w_hr, "must lie in [0, 1]")
        object.__setattr__(self, "gap_every", SCHEMA["nlgame.gap_every"][0](
            "nlgame.gap_every", self.gap_every))
        if isinstance(self.trace_every, bool) or int(self.trace_every) < 1:
            raise ConfigError("trace_every", self.trace_every, "must be an integer >= 1")
        if self.backend not in BACKENDS:
            raise ConfigError("--backend", self.backend,
                              "must be one of loky, dask, sequential")

    @property
    def n_runs(self) -> int:
        """Closed-loop runs of the study."""
        return len(self.mus) * len(self.speeds) * len(self.modes) * len(self.predictions)


def _cell_config(cfg_values: Mapping[str, Any], mu: float, v_x: float, prediction: str,
                 st: FrictionSettings) -> Config:
    over: dict[str, Any] = {"plant.mu": mu, "plant.v_x": v_x, "mpc.prediction": prediction}
    if prediction == "nonlinear":
        over |= {"nlgame.gap_every": st.gap_every, "cgmres.fallback": True}
    return validate({**cfg_values, **over})


def run_cell(cfg_values: Mapping[str, Any], mode: str, mu: float, v_x: float,
             st: FrictionSettings) -> tuple[np.ndarray, np.ndarray, float]:
    """Run every prediction of one (mu, speed, mode) cell (one task).

    Returns
    -------
    values : ndarray (len(predictions), len(METRICS))
        The metrics (NaN where missing, all NaN but ``failed`` after a failure).
    traces : ndarray (len(predictions), 3, n_samples)
        X, y, tau_T every ``trace_every`` plant steps (NaN after a failure).
    seconds : float
        Wall time of the task, s.
    """
    from ..plant.nonlinear import tyre_states
    from ..sim import Setup, run
    from ..solvers import make_solver
    from ..solvers.recording import RecordingSolver

    t0 = time.perf_counter()
    values = np.full((len(st.predictions), len(_NAMES)), np.nan)
    traces: np.ndarray | None = None
    with blas_threads(1):
        for p, pred in enumerate(st.predictions):
            cfg = _cell_config(cfg_values, mu, v_x, pred, st)
            setup = Setup.build(cfg, mode)
            solver: Any = make_solver("exact" if pred == "linear" else st.solver, cfg)
            if pred == "nonlinear":
                solver = RecordingSolver(solver)
            n_samples = len(range(0, setup.n_steps, st.trace_every))
            if traces is None:
                traces = np.full((len(st.predictions), len(_TRACES), n_samples), np.nan)
            t1 = time.perf_counter()
            try:
                r = run(setup, st.w_hr, st.w_hr, solver, "nonlinear", certify=True)
            except SolverError:
                values[p, _NAMES.index("failed")] = 1.0
                if pred == "nonlinear" and st.solver != "newton":  # Newton's verdict beside
                    for key, v in _newton_check(setup, cfg, st).items():
                        values[p, _NAMES.index(key)] = v
                continue
            m = dict(r.metrics)
            ts = tyre_states(setup.params, r.x)
            scale = np.maximum(1.0, np.abs(r.J).max(axis=1))
            with np.errstate(invalid="ignore"):
                gap_rel = r.gap / scale
            m.update({
                "collision": float(bool(m["collision"])),
                "max_abs_a_y": float(np.max(np.abs(ts[:, 2] + ts[:, 3])) / setup.params.m),
                "max_abs_alpha_f": float(np.max(np.abs(ts[:, 0]))),
                "max_abs_alpha_r": float(np.max(np.abs(ts[:, 1]))),
                "max_use_f": float(np.max(ts[:, 4])), "max_use_r": float(np.max(ts[:, 5])),
                "max_abs_psi": float(np.max(np.abs(r.x[:, 6]))),
                "max_abs_beta": float(np.max(np.abs(np.arctan2(r.x[:, 4], setup.params.v_x)))),
                "max_nash_gap_rel": float(np.nanmax(gap_rel)) if np.isfinite(gap_rel).any()
                else math.nan,
                "median_solve_ms": float(np.median(r.solve_time) * 1e3),
                "fallback_updates": float(sum(s is Status.FALLBACK for s in solver.statuses))
                if pred == "nonlinear" else 0.0,
                "failed": 0.0, "run_seconds": time.perf_counter() - t1})
            m["poor_updates"] = float(np.sum(r.kkt > POOR_RESIDUAL))
            if pred == "nonlinear" and st.solver != "newton" and m["poor_updates"] > 0:
                m.update(_newton_check(setup, cfg, st))
            for k, key in enumerate(_NAMES):
                v = m.get(key)
                values[p, k] = math.nan if v is None else float(v)
            assert traces is not None
            idx = np.arange(0, setup.n_steps, st.trace_every)
            for i, (var, _, _) in enumerate(_TRACES):
                traces[p, i] = np.asarray(getattr(r, var), float)[idx]
    assert traces is not None
    return values, traces, time.perf_counter() - t0


def _newton_check(setup: Any, cfg: Config, st: FrictionSettings) -> dict[str, float]:
    """Re-run a nonlinear-prediction cell with semismooth Newton (each update to 1e-10 rad)."""
    from ..sim import run
    from ..solvers import make_solver

    try:
        r = run(setup, st.w_hr, st.w_hr, make_solver("newton", cfg), "nonlinear", certify=False)
    except SolverError:
        return {"check_failed": 1.0}
    beta = float(np.max(np.abs(np.arctan2(r.x[:, 4], setup.params.v_x))))
    return {"check_collision": float(bool(r.metrics["collision"])),
            "check_min_clearance": float(r.metrics["min_clearance"]),
            "check_max_abs_beta": beta, "check_failed": 0.0}


def _task(index: tuple[int, int, int], cfg_values: Mapping[str, Any], mode: str, mu: float,
          v_x: float, st: FrictionSettings) -> tuple[tuple[int, int, int], Any]:
    return index, run_cell(cfg_values, mode, mu, v_x, st)


def run_study(cfg: Config, st: FrictionSettings,
              progress: Callable[[int, int], None] | None = None) -> xr.Dataset:
    """Run the study; return its data set (:func:`build_dataset`).

    Raises
    ------
    ConfigError
        A cell's configuration is refused (before any run).
    """
    import joblib

    from ..util.parallel import execute

    t0 = time.perf_counter()
    cfg_values = dict(cfg.values)
    for mu in st.mus:  # refuse a bad configuration before any run, in one line
        for v in st.speeds:
            for pred in st.predictions:
                _cell_config(cfg_values, mu, v, pred, st)
    cells = [(a, b, c) for a in range(len(st.mus)) for b in range(len(st.speeds))
             for c in range(len(st.modes))]
    calls = (joblib.delayed(_task)((a, b, c), cfg_values, st.modes[c], st.mus[a],
                                   st.speeds[b], st)
             for a, b, c in cells)
    shape = (len(st.mus), len(st.speeds), len(st.modes), len(st.predictions))
    values = np.full((*shape, len(_NAMES)), np.nan)
    traces: np.ndarray | None = None
    task_seconds, done = 0.0, 0
    for (a, b, c), (vals, tr, sec) in execute(calls, st.backend, st.n_jobs, st.scheduler, None,
                                              len(cells)):
        values[a, b, c] = vals
        if traces is None:
            traces = np.full((*shape, *tr.shape[1:]), np.nan)
        traces[a, b, c] = tr
        task_seconds += sec
        done += len(st.predictions)
        if progress is not None:
            progress(done, st.n_runs)
    assert traces is not None
    meta = {"n_runs": st.n_runs, "wall_seconds": time.perf_counter() - t0,
            "task_seconds": task_seconds, "backend": st.backend, "n_jobs": st.n_jobs}
    return build_dataset(cfg, st, values, traces, meta)


def build_dataset(cfg: Config, st: FrictionSettings, values: np.ndarray, traces: np.ndarray,
                  meta: Mapping[str, Any]) -> xr.Dataset:
    """The study's data set: dims ``mu``, ``v_x``, ``mode``, ``prediction`` (and ``time``).

    Parameters
    ----------
    cfg, st
        The base configuration and the study's settings.
    values
        (mu, v_x, mode, prediction, metric) in the order of :data:`METRICS`.
    traces
        (mu, v_x, mode, prediction, 3, time): X, y, tau_T every ``trace_every`` steps.
    meta
        Extra global attributes (counts, timing).
    """
    import xarray as xr

    from .._version import __version__
    from ..maps.dataset import config_attrs, config_toml

    dims = ("mu", "v_x", "mode", "prediction")
    data: dict[str, Any] = {}
    for k, name in enumerate(_NAMES):
        units, long_name = METRICS[name]
        data[name] = xr.Variable(dims, values[..., k], {"units": units, "long_name": long_name})
    for i, (var, units, desc) in enumerate(_TRACES):
        data[f"trace_{var}"] = xr.Variable((*dims, "time"), traces[..., i, :],
                                           {"units": units, "long_name": desc})
    sim_dt = cfg["mpc.sim_dt"]
    t = np.arange(traces.shape[-1]) * st.trace_every * sim_dt + sim_dt
    coords = {
        "mu": ("mu", np.asarray(st.mus, float), {"long_name": "road friction plant.mu",
                                                 "units": "1"}),
        "v_x": ("v_x", np.asarray(st.speeds, float), {"long_name": "forward speed plant.v_x",
                                                      "units": "m s-1"}),
        "mode": ("mode", np.array(list(st.modes), dtype=object),
                 {"long_name": "interaction mode (automation impedance z_A = rho z_H)"}),
        "rho": ("mode", np.array([cfg[f"modes.{m}"] for m in st.modes], float), {"units": "1"}),
        "prediction": ("prediction", np.array(list(st.predictions), dtype=object),
                       {"long_name": "the agents' prediction model (mpc.prediction)"}),
        "solver": ("prediction", np.array(["exact" if p == "linear" else st.solver
                                           for p in st.predictions], dtype=object)),
        "time": ("time", t, {"units": "s"}),
    }
    attrs: dict[str, Any] = {
        "title": "hsc_verify friction study (nonlinear_game.md)",
        "Conventions": "CF-1.8",
        "hsc_verify_version": __version__,
        "description": (f"One certified closed-loop run on the nonlinear plant per friction, "
                        f"speed, mode and prediction model; human and automation in agreement "
                        f"(w_HR = w_AR = {st.w_hr:g}); nonlinear prediction solved by "
                        f"{st.solver} (Nash gap certified every {st.gap_every}-th update)."),
        "w_HR": st.w_hr, "w_AR": st.w_hr, "plant": "nonlinear",
        "nonlinear_solver": st.solver, "gap_every": st.gap_every,
        "trace_every": st.trace_every, "config_toml": config_toml(cfg),
    }
    attrs.update(meta)
    attrs.update(config_attrs(cfg))
    return xr.Dataset(data, coords, attrs)
