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
from ..studies.population import PopulationSettings, run_population
from ._report import executor_options, names, study_command, study_report, study_wrote

if TYPE_CHECKING:
    import xarray as xr

__all__ = ["policy_rows", "population_command", "population_study", "settings_from_args"]

#: The policies whose row is labelled "not deployable".
NOT_DEPLOYABLE = {"clairvoyant": "reads the driver's w_HR"}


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
        rows.append({
            "policy": str(name), "drivers": int(sel.sum()),
            "ranked": int(np.isfinite(r).sum()),
            "geomean_ratio": _geomean(r),
            "max_ratio": float(np.nanmax(r)) if np.isfinite(r).any() else None,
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
           "collisions | avoidable collisions | failed runs |",
           "|---|---|---|---|---|---|---|"]
    for r in rows:
        name = r["policy"] if r["deployable"] else (
            f"{r['policy']} (reference, not deployable: {NOT_DEPLOYABLE[r['policy']]})")
        out.append(f"| {name} | {r['ranked']} / {r['drivers']} | {_num(r['geomean_ratio'])} | "
                   f"{_num(r['max_ratio'])} | {r['collisions']} | {r['avoidable_collisions']} "
                   f"| {r['failed']} |")
    return out


def payload(ds: xr.Dataset, figures: list[str]) -> dict[str, Any]:
    """The JSON report: settings, overall and per-family tables, drivers not ranked."""
    families = sorted(set(ds["family"].values.tolist()))
    return {
        "meta": dict(ds.attrs), "policies": ds["policy"].values.tolist(),
        "overall": policy_rows(ds),
        "by_family": {f: policy_rows(ds, f) for f in families},
        "not_ranked": [str(d) for d, ok in zip(ds["driver"].values,
                                               ds["hindsight_ranked"].values, strict=True)
                       if not ok],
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
             "not ranked; an *avoidable* collision is one on a ranked driver.", "",
             "## All drivers", "", *_table(p["overall"]), ""]
    for fam, rows in p["by_family"].items():
        lines += [f"## Family `{fam}`", "", *_table(rows), ""]
    lines += ["## Drivers not ranked", "",
              (", ".join(p["not_ranked"]) or "none") + "", ""]
    for f in p["figures"]:
        lines += [f"![{f}]({f})", ""]
    return "\n".join(lines)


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
    ax.set(yscale="log", xticks=range(len(pols)), xticklabels=pols,
           ylabel="∫|τ_T| dt / hindsight switch", title="Ratio to the hindsight switch "
           "(× = collision)")
    ax.legend(title="family", fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path)


def population_study(cfg: Config, out: str | Path, settings: PopulationSettings | None = None,
                     *, progress: bool = False) -> dict[str, Any]:
    """Run the study and write its data set, figure and report into ``out``; the payload."""
    def render(ds: Any, out: Path) -> tuple[dict[str, Any], str]:
        figs = [plot_ratios(ds, out / "population_ratios.png").name]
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
