"""The conflict study of conflicts.md: forms × severities × modes × policies, run and assembled.

The forms × severities table of conflicts.md is data
(:data:`~hsc_verify.studies.conflict_forms.FORMS`, re-exported here). A study
(:func:`run_study`) runs, in every mode, the human and the automation in
weight agreement (w_HR = w_AR = 0.2 at the start, the Fig. 9 human) under
every selected form and severity with every selected policy, on the sweep
engine of the maps (:func:`hsc_verify.util.parallel.execute`), and returns the
labelled :class:`xarray.Dataset` (:func:`build_dataset`).

Deduplication: severity 0 of every form means "no conflict" and, by
conflicts.md property 1, is the run of game.md bit for bit, so it is one run
of the base configuration per (mode, policy), shared by all forms (the
``variant`` coordinate says which distinct run each cell is; 0 is the shared
one).

Tasks: one per (mode, group of runs), a group being the base run or one
form's conflict severities, each with every policy; a task builds each
configuration's :class:`~hsc_verify.sim.setup.Setup` once and runs its
policies on it (one BLAS thread). After the sweep the worst case of each form
(a collision first, then the lowest clearance) and the base run of the same
mode and policy are run again to keep their time histories.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ..config import Config, shown_path, validate
from ..solvers.status import SolverError
from ..util.blas import blas_threads
from .conflict_forms import FORMS, METRICS, STUDY_POLICIES, Form, StudySettings, form_by_name

if TYPE_CHECKING:
    import xarray as xr

__all__ = ["FORMS", "METRICS", "STUDY_POLICIES", "Form", "StudySettings", "TraceRun",
           "build_dataset", "form_by_name", "plan_variants", "run_group", "run_study"]

_NAMES = tuple(METRICS)


@dataclass
class TraceRun:
    """The time histories of one run (picklable): time s, X m, y m, tau_T N m."""

    t: np.ndarray
    X: np.ndarray
    y: np.ndarray
    tau_T: np.ndarray
    metrics: dict[str, Any] = field(default_factory=dict)


def _overrides_key(ov: Mapping[str, Any]) -> tuple[tuple[str, Any], ...]:
    return tuple(sorted(ov.items()))


def run_group(cfg_values: Mapping[str, Any], mode: str,
              overrides: Sequence[tuple[tuple[str, Any], ...]], policies: Sequence[str],
              w_hr: float, checkpoint: str | None, trace: bool = False) -> tuple[Any, ...]:
    """Run every configuration of a group with every policy in one mode (one task).

    Parameters
    ----------
    cfg_values, mode
        The base configuration and the mode, as in :func:`hsc_verify.maps.sweep.run_row`.
    overrides
        The configurations to run, each as sorted (key, value) pairs over the base.
    policies
        Policy names.
    w_hr
        The human's weight on the right path, and the automation's initial one.
    checkpoint
        DDPG checkpoint directory (None: the default one).
    trace
        Also return each run's :class:`TraceRun`.

    Returns
    -------
    tuple
        ``("ok", values, traces, seconds)``: values (len(overrides), len(policies),
        len(METRICS)) (collision 0/1, a missing number NaN), traces a list of
        :class:`TraceRun` (or None) in the same order (row-major); or
        ``("error", solver, update, status, where)`` when a run failed (a
        SolverError is sent back as data and raised again by the caller).
    """
    from ..adapt.policies import make_policy
    from ..sim import Setup, run
    from ..sim.families import make_driver
    from ..solvers import make_solver

    t0 = time.perf_counter()
    values = np.full((len(overrides), len(policies), len(_NAMES)), np.nan)
    traces: list[TraceRun | None] = []
    with blas_threads(1):
        for i, ov in enumerate(overrides):
            cfg = validate({**cfg_values, **dict(ov)})
            setup = Setup.build(cfg, mode)  # one model per (configuration, mode)
            solver = make_solver("exact", cfg)
            driver = make_driver(setup, solver, "linear")  # driver.* of the base (drivers.md)
            for j, name in enumerate(policies):
                policy = None if name == "fixed" else make_policy(name, cfg, checkpoint)
                try:
                    r = run(setup, w_hr, w_hr, solver, "linear", certify=True, policy=policy,
                            driver=driver)
                except SolverError as exc:
                    where = f"conflict run {mode}, {name}, " + (
                        ", ".join(f"{k} = {v}" for k, v in ov) or "no conflict")
                    return ("error", exc.solver, exc.update, exc.status, where)
                m = r.metrics
                for k, key in enumerate(_NAMES):
                    v = m.get(key)
                    values[i, j, k] = math.nan if v is None else float(v)
                traces.append(TraceRun(r.t, r.X, r.y.copy(), r.tau_T, dict(m)) if trace
                              else None)
    return ("ok", values, traces, time.perf_counter() - t0)


def _raise(res: tuple[Any, ...]) -> None:
    if res[0] == "error":
        _, solver, update, status, where = res
        raise SolverError(solver, update, status, where)


def plan_variants(st: StudySettings
                  ) -> tuple[list[tuple[tuple[str, Any], ...]], list[str], np.ndarray]:
    """The distinct configurations of a study.

    Returns
    -------
    variants
        Each distinct configuration as sorted (key, value) overrides of the base
        (``()``: the base run, shared by the no-conflict severity of every form).
    groups
        The task group of each: ``"base"`` or the form's name.
    cell
        (conflict, severity) index into ``variants`` (-1: the form has no such severity).
    """
    variants: list[tuple[tuple[str, Any], ...]] = []
    groups: list[str] = []
    index: dict[tuple[tuple[str, Any], ...], int] = {}
    cell = np.full((len(st.forms), len(st.severities)), -1, dtype=np.int64)
    for c, form in enumerate(st.form_objects):
        for s, i in enumerate(st.severities):
            if i >= len(form.severities):
                continue
            key = _overrides_key(form.overrides(i))
            if key not in index:
                index[key] = len(variants)
                variants.append(key)
                groups.append("base" if i == 0 else form.name)
            cell[c, s] = index[key]
    return variants, groups, cell


def run_study(cfg: Config, st: StudySettings,
              progress: Callable[[int, int], None] | None = None) -> xr.Dataset:
    """Run the study; return its data set (:func:`build_dataset`).

    Parameters
    ----------
    cfg
        The base configuration (every key of its perception and disturbance
        sections should be the default "no conflict").
    st
        What to run and where.
    progress
        Called as ``progress(runs done, runs in all)`` as tasks finish.

    Raises
    ------
    ConfigError
        A configuration of the study is refused (before any run).
    SolverError
        A run failed (the message names it).
    """
    import joblib

    from ..util.parallel import execute

    t0 = time.perf_counter()
    variants, groups, cell = plan_variants(st)
    for ov in variants:  # refuse a bad configuration before any run, in one line
        cfg.with_values(dict(ov))
    provenance = _provenance(cfg, st)
    cfg_values = dict(cfg.values)
    pols = list(st.policies)
    tasks = [(mi, [v for v in range(len(variants)) if groups[v] == g])
             for mi in range(len(st.modes)) for g in dict.fromkeys(groups)]
    n_runs = len(variants) * len(st.modes) * len(pols)
    values = np.full((len(variants), len(st.modes), len(pols), len(_NAMES)), np.nan)
    calls = (joblib.delayed(_indexed)(mi, vs, cfg_values, st.modes[mi],
                                      [variants[v] for v in vs], pols, st.w_hr, st.checkpoint)
             for mi, vs in tasks)
    done, task_seconds = 0, 0.0
    for mi, vs, res in execute(calls, st.backend, st.n_jobs, st.scheduler, None, len(tasks)):
        _raise(res)
        values[vs, mi] = res[1]
        task_seconds += res[3]
        done += len(vs) * len(pols)
        if progress is not None:
            progress(done, n_runs)
    # (conflict, severity, mode, policy, metric), NaN where a form has no such severity
    table = np.where((cell >= 0)[..., None, None, None], values[np.maximum(cell, 0)], np.nan)
    worst = _worst(st, table)
    trace_keys = list(dict.fromkeys(
        [(variants[cell[c, s]], m, p) for c, (s, m, p) in enumerate(worst)]
        + [((), m, p) for _, m, p in worst]))
    tcalls = (joblib.delayed(_indexed)(k, [], cfg_values, st.modes[m], [ov], [pols[p]],
                                       st.w_hr, st.checkpoint, True)
              for k, (ov, m, p) in enumerate(trace_keys))
    runs: dict[int, TraceRun] = {}
    for k, _, res in execute(tcalls, st.backend, st.n_jobs, st.scheduler, None,
                             len(trace_keys)):
        _raise(res)
        runs[k] = res[2][0]
    pos = {key: k for k, key in enumerate(trace_keys)}
    worst_runs = [runs[pos[(variants[cell[c, s]], m, p)]] for c, (s, m, p) in enumerate(worst)]
    ref_runs = [runs[pos[((), m, p)]] for _, m, p in worst]
    wall = time.perf_counter() - t0
    meta = {"n_runs": n_runs, "n_trace_runs": len(trace_keys),
            "n_distinct_configurations": len(variants), "wall_seconds": wall,
            "seconds_per_run": task_seconds / max(n_runs, 1), "backend": st.backend,
            "n_jobs": st.n_jobs, **provenance}
    return build_dataset(cfg, st, table, cell, worst, worst_runs, ref_runs, meta)


def _indexed(tag: Any, vs: list[int], cfg_values: Mapping[str, Any], mode: str,
             overrides: list[tuple[tuple[str, Any], ...]], policies: list[str], w_hr: float,
             checkpoint: str | None, trace: bool = False) -> tuple[Any, list[int], Any]:
    """A task: :func:`run_group` with the indices of its results."""
    return tag, vs, run_group(cfg_values, mode, overrides, policies, w_hr, checkpoint, trace)


def _worst(st: StudySettings, table: np.ndarray) -> list[tuple[int, int, int]]:
    """(severity, mode, policy) positions of each form's worst case: a collision first,
    then the lowest clearance, among its conflict severities (severity 0 only when no
    other is selected)."""
    ic, iclr = _NAMES.index("collision"), _NAMES.index("min_clearance")
    out = []
    for c, form in enumerate(st.form_objects):
        sev = [s for s, i in enumerate(st.severities) if 0 < i < len(form.severities)]
        sev = sev or [s for s, i in enumerate(st.severities) if i < len(form.severities)]
        cand = [(-table[c, s, m, p, ic], table[c, s, m, p, iclr], s, m, p)
                for s in sev for m in range(len(st.modes)) for p in range(len(st.policies))]
        out.append(min(cand, key=lambda t: (np.nan_to_num(t[0]), np.nan_to_num(t[1])))[2:])
    return out


def _provenance(cfg: Config, st: StudySettings) -> dict[str, Any]:
    """The policies' provenance (the DDPG checkpoint, loaded once here: a refused one
    stops the study before any run)."""
    out: dict[str, Any] = {"policies": " ".join(st.policies)}
    if cfg["driver.model"] != "game":  # the study against another driver family (drivers.md)
        out["driver"] = cfg["driver.model"]
    if "ddpg" in st.policies:
        from ..adapt.policies import make_policy

        pol = make_policy("ddpg", cfg, st.checkpoint)
        out["ddpg_checkpoint"] = shown_path(str(pol.source))  # no machine path
        out["ddpg_checkpoint_sha256"] = str(pol.sidecar.get("sha256", "unknown"))
        out["ddpg_checkpoint_format"] = str(pol.sidecar.get("format", "unknown"))
    return out


SHARED_NOTE = ("the no-conflict runs are shared by all forms: severity 0 of every form is "
               "the base configuration (conflicts.md property 1: bit for bit the run of "
               "game.md), run once per (mode, policy); the variant coordinate names the "
               "distinct run of each cell (0: the shared one)")


def build_dataset(cfg: Config, st: StudySettings, table: np.ndarray, cell: np.ndarray,
                  worst: Sequence[tuple[int, int, int]], worst_runs: Sequence[TraceRun],
                  ref_runs: Sequence[TraceRun], meta: Mapping[str, Any]) -> xr.Dataset:
    """Assemble the study's data set.

    Parameters
    ----------
    cfg, st
        The base configuration and the settings of the study.
    table
        (conflict, severity, mode, policy, metric) in the order of :data:`METRICS`.
    cell
        (conflict, severity) distinct-run index of each cell (-1: no such severity).
    worst
        Per form the (severity, mode, policy) positions of its worst case.
    worst_runs, ref_runs
        Per form the worst case's time histories and those of the base run of the
        same mode and policy.
    meta
        Extra global attributes (counts, timing, provenance).

    Returns
    -------
    xarray.Dataset
        Dims ``conflict``, ``severity``, ``mode``, ``policy`` (and ``time`` for the
        histories); one variable per metric of :data:`METRICS` with its units.
    """
    import xarray as xr

    data = _variables(st, table, worst, worst_runs, ref_runs)
    coords = _coords(cfg, st, cell, worst_runs[0].t)
    return xr.Dataset(data, coords, _attrs(cfg, st, meta))


def _variables(st: StudySettings, table: np.ndarray, worst: Sequence[tuple[int, int, int]],
               worst_runs: Sequence[TraceRun], ref_runs: Sequence[TraceRun]
               ) -> dict[str, Any]:
    """The data set's variables: the metrics, the worst cases' and references' histories,
    the worst cases' positions (arguments as in :func:`build_dataset`)."""
    import xarray as xr

    dims = ("conflict", "severity", "mode", "policy")
    data: dict[str, Any] = {}
    for k, name in enumerate(_NAMES):
        units, long_name = METRICS[name]
        data[name] = xr.Variable(dims, table[..., k], {"units": units, "long_name": long_name})
    for prefix, runs, what in (("worst", worst_runs, "the form's worst case"),
                               ("reference", ref_runs, "the no-conflict run of the same "
                                "mode and policy as the worst case")):
        for var, units, desc in (("X", "m", "longitudinal position"),
                                 ("y", "m", "lateral position"),
                                 ("tau_T", "N m", "torque-sensor torque")):
            data[f"{prefix}_{var}"] = xr.Variable(
                ("conflict", "time"), np.stack([getattr(r, var) for r in runs]),
                {"units": units, "long_name": f"{desc} of {what}"})
    data["worst_severity"] = xr.Variable("conflict", [st.severities[s] for s, _, _ in worst],
                                         {"long_name": "severity index of the worst case"})
    data["worst_mode"] = xr.Variable("conflict", np.array([st.modes[m] for _, m, _ in worst],
                                                          dtype=object))
    data["worst_policy"] = xr.Variable("conflict",
                                       np.array([st.policies[p] for _, _, p in worst],
                                                dtype=object))
    return data


def _coords(cfg: Config, st: StudySettings, cell: np.ndarray, t: np.ndarray
            ) -> dict[str, Any]:
    """The data set's coordinates: the forms and their severities, modes, policies and the
    time ``t`` of the histories, s (``cell`` as in :func:`build_dataset`)."""
    forms = st.form_objects
    sev = st.severities
    return {
        "conflict": ("conflict", np.array([f.name for f in forms], dtype=object),
                     {"long_name": "conflict form (conflicts.md)"}),
        "title": ("conflict", np.array([f.title for f in forms], dtype=object)),
        "agent": ("conflict", np.array([f.agent for f in forms], dtype=object),
                  {"long_name": "who is in conflict: human, automation or road"}),
        "key": ("conflict", np.array([f.key for f in forms], dtype=object),
                {"long_name": "configuration key the severity sets"}),
        "fixed_keys": ("conflict", np.array(
            [", ".join(f"{k} = {v}" for k, v in f.extra) for f in forms], dtype=object),
            {"long_name": "keys also set at every severity but 0"}),
        "severity_unit": ("conflict", np.array([f.unit or "1" for f in forms], dtype=object)),
        "severity": ("severity", np.asarray(sev, dtype=np.int64),
                     {"long_name": "severity index (0: no conflict)"}),
        "severity_value": (("conflict", "severity"),
                           np.array([[f.value(i) for i in sev] for f in forms]),
                           {"long_name": "value of the key (inf: detect_distance none; NaN: "
                            "the form has no such severity)"}),
        "severity_label": (("conflict", "severity"),
                           np.array([[f.label(i) for i in sev] for f in forms], dtype=object)),
        "variant": (("conflict", "severity"), cell,
                    {"long_name": "index of the distinct run (0: the shared no-conflict run "
                     "when severity 0 is selected; -1: no such severity)"}),
        "mode": ("mode", np.array(list(st.modes), dtype=object),
                 {"long_name": "interaction mode (automation impedance z_A = rho z_H)"}),
        "rho": ("mode", np.array([cfg[f"modes.{m}"] for m in st.modes], float),
                {"units": "1"}),
        "policy": ("policy", np.array(list(st.policies), dtype=object),
                   {"long_name": "intent-adaptation policy (adaptation.md)"}),
        "time": ("time", np.asarray(t, float), {"units": "s"}),
    }


def _attrs(cfg: Config, st: StudySettings, meta: Mapping[str, Any]) -> dict[str, Any]:
    """The data set's global attributes: what was run, ``meta``, the configuration."""
    from .._version import __version__
    from ..maps.dataset import config_attrs, config_toml

    attrs: dict[str, Any] = {
        "title": "hsc_verify conflict study (conflicts.md)",
        "Conventions": "CF-1.8",
        "hsc_verify_version": __version__,
        "description": (f"One exact, certified closed-loop run (linear plant) per conflict, "
                        f"severity, mode and policy; human w_HR = {st.w_hr:g}, automation "
                        f"starting at w_AR = {st.w_hr:g} (weight agreement)."),
        "w_HR": st.w_hr, "w_AR0": st.w_hr, "plant": "linear", "solver": "exact",
        "no_conflict_shared": SHARED_NOTE,
        "config_toml": config_toml(cfg),
    }
    attrs.update(meta)
    attrs.update(config_attrs(cfg))
    return attrs
