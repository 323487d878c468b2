"""The figures of ``hsc-verify conflicts`` (matplotlib, Agg, PNG), drawn from the data set.

Per form ``<form>_grid.png``: one panel per policy, each a severity × mode heat
map of ∫|τ_T| dt (log colour scale shared by the panels, the value written in
each cell, collision cells hatched); and ``<form>_worst.png``: the time
histories of the form's worst case beside the no-conflict run of the same
mode and policy (y against X with the true obstacle and the paths, τ_T
against t).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import LogNorm, Normalize
from matplotlib.patches import Patch, Rectangle

from ...config import Config
from ...scenario.obstacle import Scenario, path_shape
from ...scenario.perception import Perception
from ...studies.conflicts import Form, form_by_name
from ..plots import save_figure

if TYPE_CHECKING:
    import xarray as xr

__all__ = ["make_figures", "plot_form_grid", "plot_worst_case"]

#: Smallest ∫|τ_T| dt of the colour scale, N m s (smaller values are clipped to it).
HEAT_FLOOR = 1e-3


def _cell_text(v: float) -> str:
    if not math.isfinite(v):
        return ""
    if v >= 9.95:
        return f"{v:.0f}"
    return f"{v:.2f}" if v >= 0.095 else f"{v:.1g}"


def plot_form_grid(ds: xr.Dataset, form: str, path: Path) -> Path:
    """The severity × mode heat maps of ∫|τ_T| dt of one form, one panel per policy.

    Parameters
    ----------
    ds
        The study's data set (:func:`~hsc_verify.studies.conflicts.run_study`).
    form
        A ``conflict`` label of ``ds``.
    path
        PNG to write.
    """
    d = ds.sel(conflict=form)
    valid = ~np.isnan(d["severity_value"].values)  # (inf: detect_distance none)
    labels = [str(s) for s, ok in zip(d["severity_label"].values, valid, strict=True) if ok]
    tau = d["int_abs_tau_t"].values[valid]  # (severity, mode, policy)
    coll = d["collision"].values[valid] > 0.5
    modes, pols = [str(m) for m in ds["mode"].values], [str(p) for p in ds["policy"].values]
    pos = tau[np.isfinite(tau)]
    vmax = float(pos.max()) if pos.size else 1.0
    vmin = max(HEAT_FLOOR, float(pos.min()) if pos.size else HEAT_FLOOR)
    norm = (LogNorm(vmin, max(vmax, 10 * vmin)) if vmax > 10 * vmin
            else Normalize(0.0, max(vmax, 1e-12)))
    fig, axs = plt.subplots(1, len(pols), squeeze=False, constrained_layout=True,
                            figsize=(max(7.5, 2.4 + 1.4 * len(modes) * len(pols)),
                                     2.6 + 0.6 * len(labels)))
    cmap = plt.get_cmap("viridis")
    im = None
    for p, ax in enumerate(axs[0]):
        Z = np.clip(tau[:, :, p], vmin, None) if isinstance(norm, LogNorm) else tau[:, :, p]
        im = ax.imshow(Z, cmap=cmap, norm=norm, aspect="auto")
        for i in range(len(labels)):
            for j in range(len(modes)):
                v = tau[i, j, p]
                dark = math.isfinite(v) and norm(max(v, vmin)) < 0.55
                box = None
                if coll[i, j, p]:
                    ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, hatch="xxx",
                                           edgecolor="tab:red", lw=1.5))
                    box = {"boxstyle": "round,pad=0.15", "fc": "w", "ec": "none", "alpha": 0.85}
                    dark = False
                ax.text(j, i, _cell_text(v), ha="center", va="center", fontsize=7.5, bbox=box,
                        color="w" if dark else "k")
        ax.set_xticks(range(len(modes)), [m.replace("_", " ") for m in modes], fontsize=8)
        ax.set_yticks(range(len(labels)), labels if p == 0 else [""] * len(labels))
        ax.set_xlabel("mode")
        ax.set_title(f"policy: {pols[p]}", fontsize=10)
    unit = str(d["severity_unit"].values)
    axs[0, 0].set_ylabel(f"severity ({str(d['key'].values).split('.')[-1]}"
                         + (f" [{unit}])" if unit != "1" else ")"))
    cb = fig.colorbar(im, ax=axs[0].tolist(), shrink=0.9, pad=0.01)
    cb.set_label("∫|τ_T| dt [N·m·s]" + (" (log scale)" if isinstance(norm, LogNorm) else ""))
    fig.legend(handles=[Patch(fill=False, hatch="xxx", edgecolor="tab:red",
                              label="collision with the true obstacle")],
               loc="outside lower center", fontsize=8, frameon=False)
    fig.suptitle(f"{d['title'].values}, {d['agent'].values}: ∫|τ_T| dt per severity and mode\n"
                 f"key {d['key'].values}; human w_HR = automation w_AR0 = "
                 f"{ds.attrs['w_HR']:g}", fontsize=10)
    save_figure(fig, path)
    return path


def _perceived(sc: Scenario, f: Form, i: int, w_r: float, X: np.ndarray) -> np.ndarray | None:
    """The conflicted agent's preferred path as it perceives it (perception forms), m."""
    if not f.key.startswith("perception.") or f.key.endswith(".delay") or i == 0:
        return None
    field = f.key.rsplit(".", 1)[1]
    p = Perception(**{field: f.severities[i]})
    r = (1.0 - 2.0 * w_r) * p.amplitude(sc) * p.shape(sc, X)
    if p.detect_distance is not None:
        r = np.where(sc.obstacle_x - X <= p.detect_distance, r, 0.0)
    return r


def plot_worst_case(ds: xr.Dataset, cfg: Config, form: str, path: Path) -> Path:
    """The time histories of a form's worst case beside the no-conflict run.

    Two panels: y against X with the true obstacle (grey box), the collision
    zone of the centre of gravity (dotted), the agents' true preferred path and,
    for the perception forms, the conflicted agent's perceived one; τ_T against t
    with the disturbance's window shaded for the road forms.
    """
    d = ds.sel(conflict=form)
    f = form_by_name(form)
    sc = Scenario.from_config(cfg)
    i = int(d["worst_severity"].values)
    mode, pol = str(d["worst_mode"].values), str(d["worst_policy"].values)
    cellm = d.sel(severity=i, mode=mode, policy=pol)
    refm = ds.sel(conflict=form, mode=mode, policy=pol)
    w_r = float(ds.attrs["w_HR"])
    fig, (a0, a1) = plt.subplots(2, 1, figsize=(9, 7.5), constrained_layout=True)
    Xw, yw = d["worst_X"].values, d["worst_y"].values
    Xr, yr = d["reference_X"].values, d["reference_y"].values
    Xg = np.linspace(0.0, float(max(Xw[-1], Xr[-1])), 800)
    a0.plot(Xg, (1.0 - 2.0 * w_r) * sc.offset * path_shape(sc, Xg), ":", color="tab:purple",
            lw=1.2, label="true preferred path of both agents (weights in agreement)")
    rp = _perceived(sc, f, i, w_r, Xg)
    if rp is not None:
        a0.plot(Xg, rp, "--", color="tab:orange", lw=1.2,
                label=f"{f.agent}'s preferred path as it perceives it (0 before it detects)")
    a0.add_patch(Rectangle((sc.obstacle_x - sc.obstacle_length / 2, -sc.obstacle_width / 2),
                           sc.obstacle_length, sc.obstacle_width, color="0.3", alpha=0.8,
                           label="obstacle (true)"))
    half = 0.5 * (sc.obstacle_width + sc.ego_width)
    a0.add_patch(Rectangle((sc.obstacle_x - 0.5 * (sc.obstacle_length + sc.ego_length), -half),
                           sc.obstacle_length + sc.ego_length, 2 * half, fill=False, ls=":",
                           color="0.3", label="collision zone (CG)"))
    lab = (f"{d['severity_label'].sel(severity=i).values}: clearance "
           f"{float(cellm['min_clearance']):.2f} m"
           + (" (COLLISION)" if float(cellm["collision"]) > 0.5 else ""))
    ref0 = refm.isel(severity=0) if 0 in ds["severity"].values else None
    rlab = "no conflict" + ("" if ref0 is None else
                            f": clearance {float(ref0['min_clearance']):.2f} m")
    a0.plot(Xr, yr, color="0.55", lw=1.4, ls="--", label=rlab)
    a0.plot(Xw, yw, color="tab:red", lw=1.8, label=lab)
    agent = f.agent if f.agent != "road" else None
    if agent is not None:
        xd = float(cellm[f"detected_at_X_{agent}"])
        if math.isfinite(xd) and "detect_distance" in f.key:
            a0.axvline(xd, color="tab:orange", lw=1, label=f"{agent} detects the obstacle")
    a0.set(xlabel="X [m]", ylabel="y [m]")
    a0.axhline(0, color="0.8", lw=0.5)
    a0.set_title("lateral position against the road (left positive)")
    t = ds["time"].values
    a1.plot(t, d["reference_tau_T"].values, color="0.55", lw=1.2, ls="--", label="no conflict")
    a1.plot(t, d["worst_tau_T"].values, color="tab:red", lw=1.4,
            label=f"{lab.split(':')[0]}: ∫|τ_T| dt {float(cellm['int_abs_tau_t']):.3g} N·m·s, "
            f"max |τ_T| {float(cellm['max_abs_tau_t']):.3g} N·m")
    if f.agent == "road":
        extra = dict(f.extra)
        t0, dur = float(extra["disturbance.start"]), float(extra["disturbance.duration"])
        a1.axvspan(t0, t0 + dur, color="tab:cyan", alpha=0.2,
                   label=f"{extra['disturbance.kind']} disturbance acts")
    a1.set(xlabel="t [s]", ylabel="τ_T [N·m]", title="torque-sensor (differential) torque")
    for ax in (a0, a1):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7.5, loc="best")
    fig.suptitle(f"{d['title'].values}: worst case of the study — severity "
                 f"{d['severity_label'].sel(severity=i).values}, {mode} mode, {pol} policy",
                 fontsize=10)
    save_figure(fig, path)
    return path


def make_figures(ds: xr.Dataset, cfg: Config, out: Path) -> list[tuple[str, str, str]]:
    """Every figure of the study; returns (form, file name, caption) in form order."""
    figs: list[tuple[str, str, str]] = []
    for form in (str(c) for c in ds["conflict"].values):
        title = str(ds["title"].sel(conflict=form).values)
        figs.append((form, plot_form_grid(ds, form, out / f"{form}_grid.png").name,
                     f"{title}: ∫|τ_T| dt per severity × mode, one panel per policy "
                     "(hatched: collision)"))
        figs.append((form, plot_worst_case(ds, cfg, form, out / f"{form}_worst.png").name,
                     f"{title}: time histories of the worst case beside the no-conflict run"))
    return figs
