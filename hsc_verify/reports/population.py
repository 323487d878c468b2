"""``hsc-verify population --out DIR``: the population study's data set, tables and figures.

The runs are :func:`hsc_verify.studies.population.run_population`'s; this
module turns its data set into ``population.nc``, ``population.json``,
``population.md`` and figures. Every table gives each policy's integral of
|tau_T| dt as a ratio to the hindsight switch of drivers.md (geometric mean
and maximum over the ranked drivers, overall and by family), its collisions
and its avoidable collisions (drivers on which the hindsight switch is
collision-free). The clairvoyant reference and the hindsight switch are not
deployable; the tables say so.
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..config import Config
from ..scenario.population import Split
from ..studies.population import CONFIDENCE_RUN, PopulationSettings, run_population
from ._report import (
    Verdict,
    executor_options,
    names,
    study_command,
    study_report,
    study_wrote,
)

if TYPE_CHECKING:
    import xarray as xr

__all__ = ["FALLBACK_DESIGNS", "acceptance", "fallback_settings", "policy_rows",
           "population_command", "population_study", "settings_from_args"]

#: The policies whose row is labelled "not deployable".
NOT_DEPLOYABLE = {"clairvoyant": "reads the driver's w_HR"}
#: The designs of robust compared on the validation split (issue 22): the default
#: (mirror, 2 non-decaying pulls, 0.05 beyond the mirror, middle band 0.25) and each of
#: its parts undone, the other fallbacks, and the baselines.
FALLBACK_DESIGNS: tuple[str, ...] = (
    "fixed", "bisection", "infer", "robust",
    "robust@adapt.robust_beyond=0.0", "robust@adapt.robust_persist=1",
    "robust@adapt.robust_margin=0.0",
    "robust@adapt.robust_persist=1;adapt.robust_beyond=0.0;adapt.robust_margin=0.0",
    "robust@adapt.robust_fallback=hold", "robust@adapt.robust_fallback=bisection",
    "robust@adapt.robust_fallback=yield", "clairvoyant")
#: The issue's bars for robust on the test split: no avoidable collision, geometric-mean
#: ratio to the hindsight switch at most this.
ROBUST_MAX_RATIO = 1.5
#: Drivers the test split must have for the bars to be judged.
ROBUST_MIN_DRIVERS = 60


def fallback_settings(**kw: Any) -> PopulationSettings:
    """The comparison of robust's designs: :data:`FALLBACK_DESIGNS` on 40 drivers of the
    validation split (where the default was chosen)."""
    return PopulationSettings(**{"split": Split.VALIDATION, "n": 40,
                                 "policies": FALLBACK_DESIGNS, **kw})


def acceptance(ds: xr.Dataset) -> list[Verdict]:
    """robust's bars (issue 22) when it is among the policies: no avoidable collision, and
    a geometric-mean ratio to the hindsight switch of at most :data:`ROBUST_MAX_RATIO`;
    checks on a test split of at least :data:`ROBUST_MIN_DRIVERS` drivers, findings
    otherwise."""
    rows = {r["policy"]: r for r in policy_rows(ds)}
    r = rows.get("robust")
    if r is None:
        return []
    judged = ds.attrs.get("split") == "test" and r["drivers"] >= ROBUST_MIN_DRIVERS
    where = f"{ds.attrs.get('split')} split, {r['drivers']} drivers"
    g = r["geomean_ratio"]
    return [
        Verdict("robust.avoidable", r["avoidable_collisions"], 0,
                r["avoidable_collisions"] == 0,
                f"robust: {r['avoidable_collisions']} avoidable collisions ({where})",
                finding=not judged),
        Verdict("robust.ratio", g, ROBUST_MAX_RATIO, g is not None and g <= ROBUST_MAX_RATIO,
                f"robust: ratio {_num(g)} to the hindsight switch (bound "
                f"{ROBUST_MAX_RATIO}; {where})", finding=not judged),
    ]


def _geomean(x: np.ndarray) -> float | None:
    x = x[np.isfinite(x)]
    return float(np.exp(np.mean(np.log(x)))) if x.size else None


def policy_rows(ds: xr.Dataset, family: str | None = None) -> list[dict[str, Any]]:
    """Per policy: ranked drivers, geometric-mean and maximum ratio, collisions,
    avoidable collisions and failed runs (over the drivers of ``family``, or all)."""
    sel = np.ones(ds.sizes["driver"], bool) if family is None else (
        ds["family"].values == family)
    rows = []
    for p, name in enumerate(ds["policy"].values):
        r = ds["ratio"].values[sel, p]
        free = r[~ds["collision"].values[sel, p]]
        rows.append({
            "policy": str(name), "drivers": int(sel.sum()),
            "ranked": int(np.isfinite(r).sum()),
            "geomean_ratio": _geomean(r),
            "max_ratio": float(np.nanmax(r)) if np.isfinite(r).any() else None,
            "geomean_ratio_collision_free": _geomean(free),
            "collisions": int(ds["collision"].values[sel, p].sum()),
            "avoidable_collisions": int(ds["avoidable"].values[sel, p].sum()),
            "failed": int((ds["error"].values[sel, p] != "").sum()),
            "deployable": str(name) not in NOT_DEPLOYABLE,
        })
    return rows


def _num(v: float | None, fmt: str = ".3f") -> str:
    return "—" if v is None or not math.isfinite(v) else format(v, fmt)


def _table(rows: list[dict[str, Any]]) -> list[str]:
    out = ["| policy | ranked / drivers | ratio to hindsight (geo. mean) | max ratio | "
           "geo. mean of its collision-free runs | collisions | avoidable collisions | "
           "failed runs |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        name = r["policy"] if r["deployable"] else (
            f"{r['policy']} (reference, not deployable: {NOT_DEPLOYABLE[r['policy']]})")
        out.append(f"| {name} | {r['ranked']} / {r['drivers']} | {_num(r['geomean_ratio'])} | "
                   f"{_num(r['max_ratio'])} | {_num(r['geomean_ratio_collision_free'])} | "
                   f"{r['collisions']} | {r['avoidable_collisions']} | {r['failed']} |")
    return out


def trace_rows(ds: xr.Dataset) -> list[dict[str, Any]]:
    """The traced runs: driver, policy, metrics, reversals of the driver's intent."""
    if "trace" not in ds.dims:
        return []
    cols = ["int_abs_tau_t", "collision", "min_clearance", "max_abs_tau_t", "rms_lat_err_human",
            "reversals"]
    return [{"driver": str(ds["trace_driver"].values[k]),
             "policy": str(ds["trace_policy"].values[k]),
             **{c: (bool(ds[f"trace_{c}"].values[k]) if c == "collision" else
                    float(ds[f"trace_{c}"].values[k])) for c in cols}}
            for k in range(ds.sizes["trace"])]


def _confidence_runs(ds: xr.Dataset) -> list[int]:
    if "trace" not in ds.dims or "trace_confidence" not in ds:
        return []
    return [int(k) for k in np.flatnonzero(ds["trace_policy"].values == CONFIDENCE_RUN)]


def confidence_rows(ds: xr.Dataset) -> list[dict[str, Any]]:
    """Per driver of the model-confidence figure: its family, w_HR, the robust run's
    outcome, and its model confidence (first, smallest, last) and last belief."""
    out = []
    labels = ds["driver"].values.tolist()
    for k in _confidence_runs(ds):
        drv = str(ds["trace_driver"].values[k])
        i = labels.index(drv)
        c = ds["trace_confidence"].values[k]
        c = c[np.isfinite(c)]
        m = ds["trace_belief_mean"].values[k]
        m = m[np.isfinite(m)]
        out.append({"driver": drv, "family": str(ds["family"].values[i]),
                    "w_HR": float(ds["w_HR"].values[i]),
                    "collision": bool(ds["trace_collision"].values[k]),
                    "int_abs_tau_t": float(ds["trace_int_abs_tau_t"].values[k]),
                    "confidence_first": float(c[0]) if c.size else None,
                    "confidence_min": float(c.min()) if c.size else None,
                    "confidence_last": float(c[-1]) if c.size else None,
                    "belief_mean_last": float(m[-1]) if m.size else None})
    return out


def payload(ds: xr.Dataset, figures: list[str]) -> dict[str, Any]:
    """The JSON report: settings, overall and per-family tables, drivers not ranked, the
    traced runs (the worst drivers and the two-point calibration)."""
    families = sorted(set(ds["family"].values.tolist()))
    traces = trace_rows(ds)
    return {
        "meta": dict(ds.attrs), "policies": ds["policy"].values.tolist(),
        "overall": policy_rows(ds),
        "by_family": {f: policy_rows(ds, f) for f in families},
        "not_ranked": [str(d) for d, ok in zip(ds["driver"].values,
                                               ds["hindsight_ranked"].values, strict=True)
                       if not ok],
        "traced": [t for t in traces if "calibration" not in t["driver"]
                   and t["policy"] != CONFIDENCE_RUN],
        "calibration": [t for t in traces if "calibration" in t["driver"]],
        "confidence": confidence_rows(ds),
        "acceptance": acceptance(ds),
        "figures": figures,
    }


def markdown(ds: xr.Dataset, p: dict[str, Any]) -> str:
    """The Markdown report of the payload ``p``."""
    m = p["meta"]
    lines = [f"# Population study: {m['population']}, split {m['split']}", "",
             f"{m['n_drivers']} drivers, {m['n_runs']} runs ({len(p['policies'])} policies and "
             f"the 22 runs of each driver's hindsight switch) in {m['wall_seconds']:.1f} s.",
             "", "The yardstick is the hindsight switch of drivers.md: the best of 22 runs that "
             "set w_AR to a constant c at the first decision (c = w_HR and 0, 0.05, ..., 1), "
             "best meaning the smallest ∫|τ_T| dt among the collision-free ones. It reads "
             "every run's outcome and is **not deployable**; neither is the clairvoyant "
             "reference (it reads w_HR). A driver for which no candidate is collision-free is "
             "not ranked; an *avoidable* collision is one on a ranked driver. The ratio is over "
             "the ranked drivers, a colliding run included (its integral can be small: it "
             "did not swerve); the next column keeps the policy's collision-free runs only.",
             "",
             "## All drivers", "", *_table(p["overall"]), ""]
    if p["acceptance"]:
        lines += ["## robust's bars (issue 22)", "",
                  "| bar | verdict | kind |", "|---|---|---|"]
        for v in p["acceptance"]:
            kind = "finding (not the test split of ≥ 60 drivers)" if v.finding else "check"
            lines.append(f"| {v.detail} | {'✓' if v.passed else '✗'} | {kind} |")
        lines.append("")
    for fam, rows in p["by_family"].items():
        lines += [f"## Family `{fam}`", "", *_table(rows), ""]
    lines += ["## Drivers not ranked", "",
              (", ".join(p["not_ranked"]) or "none") + "", ""]
    lines += ["## The two-point driver's calibration (drivers.md)", "",
              "Every mode, the automation in agreement (fixed, w_AR = w_HR = 0.2), the "
              "driver.* defaults. drivers.md: RMS lateral error ≤ 0.1 m, clearance > 0.2 m, "
              "no oscillation, measured here as at most 2 reversals of y (direction changes "
              "after a swing of at least 0.1 m; a swerve out and back is one).", "",
              "| run | RMS lateral error, m | clearance, m | collision | reversals of y | "
              "holds |", "|---|---|---|---|---|---|"]
    for t in p["calibration"]:
        ok = (t["rms_lat_err_human"] <= 0.1 and t["min_clearance"] > 0.2
              and not t["collision"] and t["reversals"] <= 2)
        lines.append(f"| {t['driver']} | {t['rms_lat_err_human']:.3f} | "
                     f"{t['min_clearance']:+.3f} | {t['collision']} | {t['reversals']:.0f} | "
                     f"{'yes' if ok else 'NO'} |")
    if p["confidence"]:
        lines += ["", "## Model confidence over time (robust)", "",
                  "The robust policy's runs against the first drivers of each family: the "
                  "intent filter's belief over w_HR (mean and 95 % interval; the driver's "
                  "w_HR dotted, read here for the figure only, never by the policy), the "
                  "automation's w_AR, and the model confidence c = P(β = 1 | data) "
                  "(estimation.md) at every decision; the policy trusts its model while "
                  "c ≥ adapt.robust_threshold.", "",
                  "| driver | family | w_HR | c first | c min | c last | belief mean last | "
                  r"∫\|τ_T\| dt, N·m·s | collision |", "|---|---|---|---|---|---|---|---|---|"]
        for t in p["confidence"]:
            lines.append(f"| {t['driver']} | {t['family']} | {t['w_HR']:g} | "
                         f"{_num(t['confidence_first'])} | {_num(t['confidence_min'])} | "
                         f"{_num(t['confidence_last'])} | {_num(t['belief_mean_last'])} | "
                         f"{t['int_abs_tau_t']:.3g} | {t['collision']} |")
    lines += ["", "## The worst drivers' runs", "",
              r"| driver | run | ∫\|τ_T\| dt, N·m·s | collision | clearance, m | "
              "reversals of y |", "|---|---|---|---|---|---|"]
    for t in p["traced"]:
        lines.append(f"| {t['driver']} | {t['policy']} | {t['int_abs_tau_t']:.3g} | "
                     f"{t['collision']} | {t['min_clearance']:+.2f} | {t['reversals']:.0f} |")
    lines.append("")
    for f in p["figures"]:
        lines += [f"![{f}]({f})", ""]
    return "\n".join(lines)


def _log_if_positive(ax: Any) -> None:
    """A log y axis when the axis shows some positive finite value (else linear)."""
    xy = [np.asarray(c.get_offsets(), float).reshape(-1, 2) for c in ax.collections]
    p = np.concatenate(xy) if xy else np.zeros((0, 2))
    if (np.isfinite(p).all(axis=1) & (p[:, 1] > 0)).any():
        ax.set_yscale("log")


def plot_ratios(ds: xr.Dataset, path: Path) -> Path:
    """Each policy's ratio to the hindsight switch per driver (log scale), by family;
    collisions marked with a cross."""
    import matplotlib.pyplot as plt

    from .plots import save_figure

    fig, ax = plt.subplots(figsize=(8.0, 4.2))
    fams = sorted(set(ds["family"].values.tolist()))
    pols = ds["policy"].values.tolist()
    for k, fam in enumerate(fams):
        sel = ds["family"].values == fam
        for p in range(len(pols)):
            r = ds["ratio"].values[sel, p]
            c = ds["collision"].values[sel, p]
            x = p + (k - (len(fams) - 1) / 2) * 0.25 + np.linspace(-0.05, 0.05, r.size)
            ax.scatter(x[~c], r[~c], s=14, color=f"C{k}", label=fam if p == 0 else None)
            ax.scatter(x[c], r[c], s=30, marker="x", color=f"C{k}")
    ax.axhline(1.0, color="k", lw=0.8)
    _log_if_positive(ax)
    ax.set(xticks=range(len(pols)), xticklabels=pols,
           ylabel="∫|τ_T| dt / hindsight switch", title="Ratio to the hindsight switch "
           "(× = collision)")
    ax.legend(title="family", fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_deviations(ds: xr.Dataset, path: Path) -> Path:
    """Each deployable policy's ratio against each drawn deviation (one panel per key);
    avoidable collisions in red."""
    import matplotlib.pyplot as plt

    from .plots import save_figure

    keys = [k for k in ds.coords if k.startswith(("driver.", "perception."))]
    pols = [str(p) for p in ds["policy"].values if str(p) not in NOT_DEPLOYABLE]
    ncol = 3
    nrow = max(1, math.ceil(len(keys) / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(11.0, 2.6 * nrow), squeeze=False)
    for ax, key in zip(axes.ravel(), keys, strict=False):
        x = ds[key].values.astype(float)
        x = np.where(np.isinf(x), np.nan, x)
        for p, name in enumerate(pols):
            j = list(ds["policy"].values).index(name)
            r, av = ds["ratio"].values[:, j], ds["avoidable"].values[:, j]
            ax.scatter(x[~av], r[~av], s=8, color=f"C{p}", label=name)
            ax.scatter(x[av], np.where(np.isfinite(r[av]), r[av], 1.0), s=26, marker="x",
                       color="red")
        ax.set(xlabel=key, ylabel="ratio")
        _log_if_positive(ax)
    for ax in axes.ravel()[len(keys):]:
        ax.axis("off")
    axes.ravel()[0].legend(fontsize=7)
    fig.suptitle("Ratio to the hindsight switch against each deviation "
                 "(red ×: avoidable collision)")
    fig.tight_layout()
    return save_figure(fig, path)


def plot_traces(ds: xr.Dataset, path: Path) -> Path:
    """The traced runs: y(X) and tau_T(t), one row per driver (worst first, then the
    two-point calibration)."""
    import matplotlib.pyplot as plt

    from .plots import save_figure

    conf = set(_confidence_runs(ds))
    keep = [k for k in range(ds.sizes["trace"]) if k not in conf]
    drivers = list(dict.fromkeys(ds["trace_driver"].values[keep].tolist()))
    fig, axes = plt.subplots(len(drivers), 2, figsize=(11.0, 2.4 * len(drivers)),
                             squeeze=False)
    for row, drv in zip(axes, drivers, strict=True):
        for k in (k for k in keep if ds["trace_driver"].values[k] == drv):
            lab = str(ds["trace_policy"].values[k])
            row[0].plot(ds["trace_X"].values[k], ds["trace_y"].values[k], lw=1, label=lab)
            row[1].plot(ds["trace_t"].values[k], ds["trace_tau_T"].values[k], lw=1, label=lab)
        row[0].set(title=drv, xlabel="X, m", ylabel="y, m")
        row[1].set(xlabel="t, s", ylabel="τ_T, N·m")
        row[0].legend(fontsize=7)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_confidence(ds: xr.Dataset, path: Path) -> Path:
    """The robust runs of the confidence figure: per driver, the belief over w_HR (mean,
    95 % interval), w_AR and the driver's w_HR (dotted); beside it the model confidence."""
    import matplotlib.pyplot as plt

    from .plots import save_figure

    runs = _confidence_runs(ds)
    labels = ds["driver"].values.tolist()
    fig, axes = plt.subplots(len(runs), 2, figsize=(11.0, 2.2 * len(runs)), squeeze=False)
    for row, k in zip(axes, runs, strict=True):
        drv = str(ds["trace_driver"].values[k])
        i = labels.index(drv)
        t = ds["trace_decision_t"].values[k]
        ok = np.isfinite(t)
        row[0].fill_between(t[ok], ds["trace_belief_lo"].values[k][ok],
                            ds["trace_belief_hi"].values[k][ok], color="C0", alpha=0.25,
                            step="post", label="95 % interval")
        row[0].step(t[ok], ds["trace_belief_mean"].values[k][ok], where="post", color="C0",
                    label="belief mean")
        row[0].plot(ds["trace_t"].values[k], ds["trace_w_AR"].values[k], color="C3", lw=1,
                    label="w_AR")
        row[0].axhline(float(ds["w_HR"].values[i]), color="k", ls=":", lw=1,
                       label="driver's w_HR")
        row[0].set(ylim=(-0.05, 1.05), ylabel="w", xlabel="t, s",
                   title=f"{drv} ({ds['mode'].values[i]})")
        row[1].step(t[ok], ds["trace_confidence"].values[k][ok], where="post", color="C2")
        row[1].set(ylim=(-0.05, 1.05), ylabel="c = P(β = 1 | data)", xlabel="t, s",
                   title="model confidence")
    if runs:
        axes[0][0].legend(fontsize=7, loc="best")
    fig.tight_layout()
    return save_figure(fig, path)


def population_study(cfg: Config, out: str | Path, settings: PopulationSettings | None = None,
                     *, progress: bool = False) -> dict[str, Any]:
    """Run the study and write its data set, figure and report into ``out``; the payload."""
    def render(ds: Any, out: Path) -> tuple[dict[str, Any], str]:
        figs = [plot_ratios(ds, out / "population_ratios.png").name,
                plot_deviations(ds, out / "population_deviations.png").name]
        if "trace" in ds.dims:
            figs.append(plot_traces(ds, out / "population_runs.png").name)
        if _confidence_runs(ds):
            figs.append(plot_confidence(ds, out / "population_confidence.png").name)
        p = payload(ds, figs)
        return p, markdown(ds, p)

    st = settings or PopulationSettings()
    return study_report("population", run_population, render, cfg, out, st,
                        st.n * (len(st.policies) + 22), progress)


def settings_from_args(args: argparse.Namespace) -> PopulationSettings:
    """The :class:`PopulationSettings` of the ``population`` options (absent: defaults)."""
    kw: dict[str, Any] = {}
    for opt in ("population", "split", "n", "checkpoint"):
        if getattr(args, opt, None) is not None:
            kw[opt] = getattr(args, opt)
    pol = names(getattr(args, "policies", None))
    if pol is not None:
        kw["policies"] = pol
    return replace(PopulationSettings(), **kw, **executor_options(args))


def population_command(cfg: Config, args: argparse.Namespace) -> int:
    """``hsc-verify population --out DIR ...``: exit 0 (findings, not checks)."""
    p, t0 = study_command(population_study, cfg, args, settings_from_args(args))
    m = p["meta"]
    lines = [f"population study: {m['n_drivers']} drivers of {m['population']}/{m['split']}, "
             f"{m['n_runs']} runs in {m['wall_seconds']:.1f} s "
             f"({time.perf_counter() - t0:.1f} s with figures and report)"]
    for r in p["overall"]:
        ref = "" if r["deployable"] else " (reference, not deployable)"
        lines.append(f"  {r['policy']}{ref}: ratio {_num(r['geomean_ratio'])} geo. mean, "
                     f"max {_num(r['max_ratio'])}; {r['collisions']} collisions, "
                     f"{r['avoidable_collisions']} avoidable")
    lines += study_wrote(Path(args.out), "population", p)
    print("\n".join(lines))
    return 0
