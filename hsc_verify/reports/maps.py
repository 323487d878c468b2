"""Figures of convention maps and of the paper's marked cases (Figs 4-7), and ``hsc-verify map``.

PNG via Agg.

- :func:`plot_map_heatmaps`: J_coop and J_comp per mode as heat maps, the
  collision region hatched and outlined, the three marked points of Figs 5-7
  (w_HR = 1; w_AR = 0, 0.5, 1) labelled with their interaction class.
- :func:`plot_map_values`: the paper-style surfaces of the values V = -J.
- :func:`plot_marked_cases`: one mode's three marked runs as time histories
  (y with both paths and the obstacle, tau_T), beside the mode's maps.
- :func:`map_command`: ``hsc-verify map`` (sweep, NetCDF data set, figures).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import LogNorm, SymLogNorm
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from ..config import Config, ConfigError
from ..maps.conventions import interaction_class, thresholds
from ..maps.dataset import write_netcdf
from ..maps.sweep import compute_map, estimate_map, map_run_count
from ..params import MODES
from ..scenario.obstacle import preferred_path
from .plots import draw_scene, save_figure

if TYPE_CHECKING:
    import xarray as xr

    from ..sim import RunResult, Setup

__all__ = [
    "MARKED_COLORS",
    "MARKED_W_AR",
    "MARKED_W_HR",
    "MODE_TITLES",
    "map_command",
    "plot_map_heatmaps",
    "plot_map_values",
    "plot_marked_cases",
]

#: The marked points of the paper's Figs 5-7: w_HR = 1 and these w_AR.
MARKED_W_HR: float = 1.0
MARKED_W_AR: tuple[float, float, float] = (0.0, 0.5, 1.0)
#: Their colours, as in the paper (uncooperative blue, undecided orange, cooperative red).
MARKED_COLORS: tuple[str, str, str] = ("tab:blue", "tab:orange", "tab:red")
MODE_TITLES: Mapping[str, str] = MappingProxyType(
    {"assistive": "assistive", "neutral": "neutral", "active_safety": "active safety"})

_LABEL_HR = "$w_{HR}$ (human weight on right path)"
_LABEL_AR = "$w_{AR}$ (automation weight on right path)"


def _edges(c: np.ndarray) -> np.ndarray:
    """Cell edges around the centres c (midpoints; the ends extended by half a cell)."""
    c = np.asarray(c, float)
    if c.size == 1:
        return np.array([c[0] - 0.5, c[0] + 0.5])
    mid = 0.5 * (c[1:] + c[:-1])
    return np.concatenate([[c[0] - (mid[0] - c[0])], mid, [c[-1] + (c[-1] - mid[-1])]])


def _class_label(ds: xr.Dataset, w_hr: float, w_ar: float) -> str:
    a = ds["interaction_class"].attrs
    return interaction_class(w_hr, w_ar, float(a["eps_undecided"]), float(a["eps_comp"]),
                             float(a["eps_coop"]))


def _heat(ax: plt.Axes, ds: xr.Dataset, mode: str, var: str, fig: plt.Figure,
          marked: bool = True, colorbar: bool = True, compact: bool = False) -> None:
    """One heat map of ``var`` (w_HR on x, w_AR on y) with collisions and marked points."""
    d = ds.sel(mode=mode)
    x, y = ds["w_HR"].values, ds["w_AR"].values
    Z = d[var].values.T  # rows: w_AR, columns: w_HR
    if var == "J_coop":
        pos = Z[np.isfinite(Z) & (Z > 0)]
        norm = LogNorm(vmin=pos.min(), vmax=pos.max()) if pos.size and pos.min() > 0 \
            and pos.max() > pos.min() else None
        cmap, lab = "viridis", "$J_{coop}$ (log scale)"
    else:
        m = float(np.nanmax(np.abs(Z))) or 1.0
        lin = max(1.0, 1e-3 * m)
        norm = SymLogNorm(linthresh=lin, vmin=-m, vmax=m, base=10)
        cmap, lab = "RdBu_r", f"$J_{{comp}}$ (symlog, linear within ±{lin:.3g})"
    ex, ey = _edges(x), _edges(y)
    pc = ax.pcolormesh(ex, ey, Z, shading="flat", cmap=cmap, norm=norm)
    coll = d["collision"].values.T.astype(float)
    if coll.any():
        # the collision cells, hatched and outlined along the cell edges
        xf = np.linspace(ex[0], ex[-1], 10 * len(x) + 1)
        yf = np.linspace(ey[0], ey[-1], 10 * len(y) + 1)
        ix = np.clip(np.searchsorted(ex, xf) - 1, 0, len(x) - 1)
        iy = np.clip(np.searchsorted(ey, yf) - 1, 0, len(y) - 1)
        cf = coll[np.ix_(iy, ix)]
        if cf.min() < 0.5:
            ax.contourf(xf, yf, cf, levels=[0.5, 1.5], colors="none", hatches=["////"])
            ax.contour(xf, yf, cf, levels=[0.5], colors="k", linewidths=1.4)
        else:
            ax.text(0.5, 0.5, "collision everywhere", transform=ax.transAxes, ha="center")
    if "certified" in d:  # certified or say so: uncertified points are marked
        unc = d["certified"].values.T == 0
        if unc.any():
            iy, ix = np.nonzero(unc)
            ax.plot(x[ix], y[iy], "x", color="crimson", ms=5 if not compact else 4, mew=1.2,
                    zorder=4)
    if marked:
        for w_ar, c in zip(MARKED_W_AR, MARKED_COLORS, strict=True):
            ax.plot([MARKED_W_HR], [w_ar], "o", ms=9 if not compact else 7, mfc=c, mec="k",
                    mew=1.2, clip_on=False, zorder=5)
            if not compact:
                ax.annotate(_class_label(ds, MARKED_W_HR, w_ar), (MARKED_W_HR, w_ar),
                            xytext=(-6, 0), textcoords="offset points", ha="right",
                            va="center", fontsize=7,
                            bbox={"boxstyle": "round,pad=0.15", "fc": "white", "alpha": 0.8,
                                  "lw": 0})
    ax.set_xlim(ex[0], ex[-1])
    ax.set_ylim(ey[0], ey[-1])
    ax.set_aspect("equal")
    if colorbar:
        cb = fig.colorbar(pc, ax=ax, fraction=0.046, pad=0.04)
        cb.set_label(lab, fontsize=8)
        cb.ax.tick_params(labelsize=7)


def _map_legend(fig: plt.Figure, ds: xr.Dataset) -> None:
    handles = [Line2D([], [], ls="", marker="o", mfc=c, mec="k", ms=8,
                      label=f"$w_{{HR}}$ = 1, $w_{{AR}}$ = {w:g} "
                            f"({_class_label(ds, MARKED_W_HR, w)})")
               for w, c in zip(MARKED_W_AR, MARKED_COLORS, strict=True)]
    handles.append(Patch(fc="white", ec="k", hatch="////", label="collision"))
    if "certified" in ds and bool((ds["certified"] == 0).any()):
        handles.append(Line2D([], [], ls="", marker="x", color="crimson", mew=1.2,
                              label="uncertified run"))
    ncol = len(handles) if ds.sizes["mode"] >= 3 else 2
    fig.legend(handles=handles, loc="lower center", ncol=ncol, fontsize=8,
               frameon=False, bbox_to_anchor=(0.5, 0.005))


def plot_map_heatmaps(ds: xr.Dataset, path: str | Path, title: str | None = None) -> Path:
    """Heat maps of J_coop (top row) and J_comp (bottom row), one column per mode.

    Parameters
    ----------
    ds
        A map data set (:func:`hsc_verify.maps.sweep.compute_map`).
    path
        PNG file to write.
    title
        Figure title (default names the grid and the run).

    Returns
    -------
    pathlib.Path
        The file written.
    """
    modes = [str(m) for m in ds["mode"].values]
    n = len(modes)
    # a fixed layout: constrained layout costs more than the drawing itself here
    width = max(4.6 * n, 7.0)
    fig, axs = plt.subplots(2, n, figsize=(width, 9.0 + (0.4 if n < 3 else 0.0)),
                            squeeze=False)
    fig.subplots_adjust(left=0.78 / width, right=1 - 0.92 / width,
                        bottom=0.09 if n >= 3 else 0.12, top=0.91, wspace=0.5, hspace=0.28)
    for k, mode in enumerate(modes):
        rho = float(ds["rho"].sel(mode=mode))
        for r, (var, what) in enumerate((("J_coop", "cooperative cost $J_{coop}$"),
                                        ("J_comp", "competitive cost $J_{comp}$"))):
            ax = axs[r, k]
            _heat(ax, ds, mode, var, fig)
            ax.set_title(f"{MODE_TITLES.get(mode, mode)} ($z_A$ = {rho:g} $z_H$): {what}",
                         fontsize=9)
            ax.set_xlabel(_LABEL_HR, fontsize=8)
            ax.set_ylabel(_LABEL_AR, fontsize=8)
    _map_legend(fig, ds)
    g = ds.sizes
    sep = ": " if n >= 3 else "\n"
    fig.suptitle(title or (f"Convention maps (costs J; low $J_{{coop}}$ = good){sep}"
                           f"{g['w_HR']} × {g['w_AR']} grid, exact equilibrium, linear plant"),
                 fontsize=11)
    return save_figure(fig, path)


def plot_map_values(ds: xr.Dataset, path: str | Path, title: str | None = None) -> Path:
    """The paper's Fig. 4 view: surfaces of the values V = -J (coop top, comp bottom).

    Parameters
    ----------
    ds
        A map data set.
    path
        PNG file to write.
    title
        Figure title.
    """
    modes = [str(m) for m in ds["mode"].values]
    n = len(modes)
    fig = plt.figure(figsize=(4.8 * n, 9.0), constrained_layout=True)
    x, y = ds["w_HR"].values, ds["w_AR"].values
    Xg, Yg = np.meshgrid(x, y, indexing="ij")
    for k, mode in enumerate(modes):
        d = ds.sel(mode=mode)
        rho = float(ds["rho"].sel(mode=mode))
        for r, (var, lab) in enumerate((("J_coop", "$V_{coop} = -J_{coop}$"),
                                       ("J_comp", "$V_{comp} = -J_{comp}$"))):
            ax = fig.add_subplot(2, n, r * n + k + 1, projection="3d")
            V = -d[var].values
            lim = (float(np.nanmin(V)), float(np.nanmax(V)))
            if r == 1:  # diverging about V = 0
                m = max(abs(lim[0]), abs(lim[1])) or 1.0
                lim = (-m, m)
            surf = ax.plot_surface(Xg, Yg, V, cmap="viridis" if r == 0 else "RdBu_r",
                                   vmin=lim[0], vmax=lim[1], linewidth=0.2, edgecolor="0.3",
                                   antialiased=True)
            for w_ar, c in zip(MARKED_W_AR, MARKED_COLORS, strict=True):
                j = int(np.argmin(np.abs(y - w_ar)))
                if abs(y[j] - w_ar) < 1e-9 and abs(x[-1] - MARKED_W_HR) < 1e-9:
                    ax.scatter([x[-1]], [y[j]], [V[-1, j]], s=50, c=c, edgecolors="k",
                               depthshade=False, zorder=10)
            ax.set_xlabel("$w_{HR}$", fontsize=8)
            ax.set_ylabel("$w_{AR}$", fontsize=8)
            ax.set_title(f"{MODE_TITLES.get(mode, mode)} ($z_A$ = {rho:g} $z_H$): {lab}",
                         fontsize=9)
            ax.tick_params(labelsize=7)
            ax.view_init(elev=28, azim=-125)
            cb = fig.colorbar(surf, ax=ax, shrink=0.6, pad=0.08)
            cb.set_label(lab, fontsize=8)
            cb.ax.tick_params(labelsize=7)
    fig.suptitle(title or "Convention maps as in the paper's Fig. 4: values V = −J "
                 "(maxima of $V_{coop}$ = minima of $J_{coop}$); dots: Figs 5–7 points",
                 fontsize=11)
    return save_figure(fig, path)


def plot_marked_cases(setup: Setup, runs: Sequence[tuple[float, float, RunResult]],
                      path: str | Path, ds: xr.Dataset | None = None,
                      title: str | None = None, eps: dict[str, float] | None = None,
                      prefix: str = "") -> Path:
    """One mode's marked cases (the paper's Figs 5-7): y and tau_T for each w_AR.

    Parameters
    ----------
    setup
        The mode's model (scenario geometry for the paths and obstacle).
    runs
        (w_HR, w_AR, run) triples, one row each (the marked cases: w_HR = 1,
        w_AR in :data:`MARKED_W_AR`).
    path
        PNG file to write.
    ds
        The map data set; when given, the mode's J_coop and J_comp maps with
        the marked points are drawn in a first column.
    title
        Figure title.
    eps
        Interaction-class thresholds (default: from ``setup.cfg``).
    prefix
        Put before the default title (e.g. ``"Fig. 5: "``).

    Returns
    -------
    pathlib.Path
        The file written.
    """
    eps = eps or thresholds(setup.cfg)
    nrow = len(runs)
    with_map = ds is not None
    fig = plt.figure(figsize=(15.5 if with_map else 12.0, 3.0 * nrow + 1.0),
                     constrained_layout=True)
    gs = fig.add_gridspec(2 * nrow, 3 if with_map else 2,
                          width_ratios=[1.0, 1.6, 1.3] if with_map else [1.6, 1.3])
    c0 = 1 if with_map else 0
    if with_map:
        half = nrow  # J_coop on the upper half rows, J_comp on the lower
        for r, var in enumerate(("J_coop", "J_comp")):
            ax = fig.add_subplot(gs[r * half:(r + 1) * half, 0])
            _heat(ax, ds, setup.mode, var, fig, compact=True)
            ax.set_title(("cooperative cost $J_{coop}$", "competitive cost $J_{comp}$")[r],
                         fontsize=9)
            ax.set_xlabel("$w_{HR}$", fontsize=8)
            ax.set_ylabel("$w_{AR}$", fontsize=8)
            ax.tick_params(labelsize=7)
    tau_lim = max(float(np.max(np.abs(r.tau_T))) for _, _, r in runs) * 1.1 or 1.0
    sc = setup.scenario
    first_y = None
    first_t = None
    handles: list = []
    labels: list[str] = []
    for k, (w_hr, w_ar, r) in enumerate(runs):
        c = MARKED_COLORS[k % 3] if len(runs) == 3 else f"C{k}"
        m = r.metrics
        cls = interaction_class(w_hr, w_ar, **eps)
        ay = fig.add_subplot(gs[2 * k:2 * k + 2, c0], sharex=first_y)
        at = fig.add_subplot(gs[2 * k:2 * k + 2, c0 + 1], sharex=first_t)
        first_y, first_t = first_y or ay, first_t or at
        draw_scene(ay, setup, float(r.X[-1]))
        ay.plot(r.X, preferred_path(sc, r.X, w_hr, 1.0 - w_hr), "-", color="0.55", lw=3,
                alpha=0.35, label="human's path $\\bar r_H$")
        ay.plot(r.X, preferred_path(sc, r.X, w_ar, 1.0 - w_ar), ":", color="k", lw=1.2,
                label="automation's path $\\bar r_A$")
        ay.plot(r.X, r.y, color=c, lw=2.0, label="vehicle $y$")
        verdict = "COLLISION" if m["collision"] else f"clearance {m['min_clearance']:.2f} m"
        ay.set_title(f"$w_{{HR}}$ = {w_hr:g}, $w_{{AR}}$ = {w_ar:g} ({cls}): "
                     f"y at obstacle {m['y_at_obstacle']:+.2f} m, {verdict}", fontsize=9)
        ay.set_ylim(-1.45 * sc.offset, 1.45 * sc.offset)
        ay.grid(alpha=0.3)
        if k == 0:
            handles, labels = ay.get_legend_handles_labels()
        at.plot(r.t, r.tau_T, color=c, lw=1.4)
        at.axhline(0, color="0.7", lw=0.6)
        at.set_ylim(-tau_lim, tau_lim)
        at.set_ylabel("$\\tau_T$ [N·m]")
        at.set_title(f"torque-sensor torque: max |τ_T| = {m['max_abs_tau_t']:.2f} N·m, "
                     f"RMS {m['rms_tau_t']:.2f} N·m", fontsize=9)
        at.grid(alpha=0.3)
        if k == nrow - 1:
            at.set_xlabel("t [s]")
        else:
            ay.set_xlabel("")
    vehicle = [Line2D([], [], color=MARKED_COLORS[k % 3] if len(runs) == 3 else f"C{k}",
                      lw=2.0, label=f"vehicle y, $w_{{AR}}$ = {w_ar:g}")
               for k, (_, w_ar, _) in enumerate(runs)]
    keep = [(h, lab) for h, lab in zip(handles, labels, strict=True)
            if not lab.startswith("vehicle")]
    fig.legend([h for h, _ in keep] + vehicle, [lab for _, lab in keep]
               + [v.get_label() for v in vehicle], loc="outside lower center",
               ncol=min(9, len(keep) + len(vehicle)), fontsize=8, frameon=False)
    rho = setup.impedances.ratio
    fig.suptitle(title or (f"{prefix}{MODE_TITLES.get(setup.mode, setup.mode)} mode "
                           f"($z_A$ = {rho:g} $z_H$): human prefers the right path "
                           "($w_{HR}$ = 1, $r_R$ below the obstacle)"), fontsize=11)
    return save_figure(fig, path)


# --------------------------------------------------------------- command
#: A map of at least this many runs is timed first (one run) ...
ESTIMATE_FROM_RUNS = 2000
#: ... and announced on stderr when it would take at least this long, s.
ANNOUNCE_SECONDS = 60.0


def _duration(seconds: float) -> str:
    """A duration for a person: ms, s, min, h or days."""
    for unit, size in (("days", 86400.0), ("h", 3600.0), ("min", 60.0), ("s", 1.0)):
        if seconds >= size:
            return f"{seconds / size:.3g} {unit}"
    return f"{seconds * 1e3:.3g} ms"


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
    mirror = not getattr(args, "no_mirror", False)
    if map_run_count(len(modes), cfg["map.grid"], mirror) >= ESTIMATE_FROM_RUNS:
        est = estimate_map(cfg, modes, n_jobs=args.jobs if args.backend != "sequential" else 1,
                           mirror=mirror)
        if est.seconds >= ANNOUNCE_SECONDS:
            sys.stderr.write(
                f"hsc-verify map: {est.n_runs:,} runs of about {_duration(est.seconds_per_run)} "
                f"each (timed) on {est.workers} worker"
                f"{'s' if est.workers != 1 else ''}: about {_duration(est.seconds)}; "
                "Ctrl-C stops it (a smaller --grid or scenario.duration is faster)\n")
            sys.stderr.flush()
    ds = compute_map(cfg, modes, backend=args.backend, n_jobs=args.jobs,
                     scheduler=args.scheduler, mirror=mirror, progress=progress)
    write_netcdf(ds, out)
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
    if "certified" in ds:
        unc = ds["certified"] == 0
        n_unc, n_pts = int(unc.sum()), int(ds["certified"].size)
        print(f"{n_unc} of {n_pts} map points uncertified (marked x in the figure)"
              + ("" if not n_unc else ": " + ", ".join(
                  f"{m} w_HR={h:g} w_AR={a:g}" for m, h, a in _where_true(unc)[:5])
                 + (" ..." if n_unc > 5 else "")))
    return 0


def _where_true(mask: xr.DataArray) -> list[tuple[str, float, float]]:
    """(mode, w_HR, w_AR) of the True cells of a (mode, w_HR, w_AR) mask."""
    m = mask.transpose("mode", "w_HR", "w_AR")
    idx = np.argwhere(m.values)
    return [(str(m["mode"].values[i]), float(m["w_HR"].values[j]), float(m["w_AR"].values[k]))
            for i, j, k in idx]
