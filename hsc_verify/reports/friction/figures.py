"""The figures of ``hsc-verify friction`` (matplotlib, Agg, PNG), drawn from the data set.

- ``friction_outcomes.png``: per speed (columns), against mu (log axis,
  decreasing to the right): clearance (collisions marked), the largest
  vehicle side-slip angle (with the loss-of-control threshold; stars: the
  semismooth-Newton re-runs of lagging C/GMRES runs) and the
  integral of |tau_T|; solid lines nonlinear prediction, dashed linear, one
  colour per mode.
- ``friction_paths.png``: y against X at the lowest friction, per speed and
  mode, both predictions, with the obstacle's collision box.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Rectangle

from ...config import Config
from ...scenario.obstacle import Scenario
from ..plots import save_figure

if TYPE_CHECKING:
    import xarray as xr

__all__ = ["make_figures", "plot_outcomes", "plot_paths"]

_STYLE = {"linear": "--", "nonlinear": "-"}
_MARK = {"linear": "s", "nonlinear": "o"}


def plot_outcomes(ds: xr.Dataset, path: Path, beta_max: float) -> Path:
    """Clearance, side-slip and ∫|τ_T| against mu, one column per speed."""
    speeds = ds["v_x"].values
    fig, axs = plt.subplots(3, len(speeds), figsize=(5.2 * len(speeds), 9.5), squeeze=False,
                            sharex=True)
    mu = ds["mu"].values
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for c, v in enumerate(speeds):
        for m, mode in enumerate(ds["mode"].values):
            for pred in ds["prediction"].values:
                d = ds.sel(v_x=v, mode=mode, prediction=pred)
                kw = {"color": colours[m % len(colours)], "ls": _STYLE.get(str(pred), "-"),
                      "marker": _MARK.get(str(pred), "o"), "ms": 4,
                      "label": f"{mode}, {pred}"}
                axs[0, c].plot(mu, d["min_clearance"].values, **kw)
                coll = d["collision"].values > 0.5
                if coll.any():
                    axs[0, c].plot(mu[coll], d["min_clearance"].values[coll], "x", color="k",
                                   ms=9)
                axs[1, c].plot(mu, np.degrees(d["max_abs_beta"].values), **kw)
                ck = d["check_max_abs_beta"].values
                if np.isfinite(ck).any():  # the Newton re-runs of lagging C/GMRES runs
                    axs[1, c].plot(mu, np.degrees(ck), "*", color=kw["color"], ms=11,
                                   mec="k", ls="none")
                axs[2, c].plot(mu, d["int_abs_tau_t"].values, **kw)
        axs[0, c].axhline(0.0, color="k", lw=0.8)
        axs[1, c].axhline(np.degrees(beta_max), color="k", lw=0.8, ls=":")
        axs[0, c].set_title(f"v_x = {v:g} m/s")
        axs[2, c].set_xlabel("road friction μ")
        for a in axs[:, c]:
            a.set_xscale("log")
            a.grid(alpha=0.3, which="both")
    axs[0, 0].invert_xaxis()  # one shared x axis: inverted once, mu decreases to the right
    axs[0, 0].set_ylabel("clearance [m] (x: collision)")
    axs[1, 0].set_ylabel("max |side-slip β| [deg] (*: Newton re-run)")
    axs[2, 0].set(ylabel="∫|τ_T| dt [N m s]", yscale="log")
    for a in axs[2]:
        a.set_yscale("log")
    axs[0, -1].legend(fontsize=7)
    fig.suptitle("Friction study: linear (dashed) vs nonlinear (solid) prediction, "
                 "nonlinear plant, agents in agreement")
    fig.tight_layout()
    save_figure(fig, path)
    return path


def plot_paths(ds: xr.Dataset, cfg: Config, path: Path) -> Path:
    """y against X at the lowest mu: one panel per (speed, mode), both predictions."""
    sc = Scenario.from_config(cfg)
    mu0 = float(ds["mu"].values.min())
    speeds, modes = ds["v_x"].values, ds["mode"].values
    fig, axs = plt.subplots(len(speeds), len(modes), figsize=(4.6 * len(modes),
                                                               3.3 * len(speeds)),
                            squeeze=False, sharex=True, sharey=True)
    half_len = 0.5 * (sc.obstacle_length + sc.ego_length)
    half_w = 0.5 * (sc.obstacle_width + sc.ego_width)
    for r, v in enumerate(speeds):
        for c, mode in enumerate(modes):
            ax = axs[r, c]
            ax.add_patch(Rectangle((sc.obstacle_x - half_len, -half_w), 2 * half_len,
                                   2 * half_w, color="0.8", zorder=0))
            for pred in ds["prediction"].values:
                d = ds.sel(mu=mu0, v_x=v, mode=mode, prediction=pred)
                ax.plot(d["trace_X"].values, d["trace_y"].values, _STYLE.get(str(pred), "-"),
                        label=str(pred))
            ax.set_title(f"μ = {mu0:g}, {v:g} m/s, {mode}", fontsize=9)
            ax.set_xlim(0.0, 200.0)
            ax.grid(alpha=0.3)
    for ax in axs[-1]:
        ax.set_xlabel("X [m]")
    for ax in axs[:, 0]:
        ax.set_ylabel("y [m]")
    axs[0, 0].legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path)
    return path


def make_figures(ds: xr.Dataset, cfg: Config, out: Path, beta_max: float) -> list[str]:
    """Every figure of the study into ``out``; their file names."""
    out = Path(out)
    return [plot_outcomes(ds, out / "friction_outcomes.png", beta_max).name,
            plot_paths(ds, cfg, out / "friction_paths.png").name]
