"""The figures of ``hsc-verify evaluate`` (matplotlib, Agg, PNG).

- the paper part (Figs 9/10 of the paper): ``fig9_neutral.png`` (y, τ_T,
  w_AR and J_comp of the Fig. 9 case), ``fig10.png`` and
  ``fig10_mirrored.png`` (y, τ_T and w_AR per mode), ``held_out.png`` (bars
  of ∫|τ_T| dt and the RMS lateral error of the held-out humans);
- the standard set: ``ratio_heatmap.png`` and ``ratio_heatmap_noise.png``
  (column × case, colour log10 of the ratio to the clairvoyant reference,
  diverging about 1, the value written in each cell, collisions hatched) and
  ``w_AR_traces.png`` (the Fig. 10-style w_AR of every column overlaid per
  mode, the human's true w_HR drawn, noise-on infer seeds as thin lines).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import TwoSlopeNorm
from matplotlib.patches import Rectangle

from ..config import Config
from ..params import MODES
from ..sim import Setup
from ..studies.evaluation import EvalRow
from .evaluate_tables import column_key
from .plots import save_figure

__all__ = ["make_figures", "plot_heatmap", "plot_traces"]

#: Colour, line style and width of each column (policy|game) in every figure.
STYLE: dict[str, tuple[str, str, float]] = {
    "fixed|true": ("tab:gray", "-", 1.4), "rule|true": ("tab:orange", "-", 1.4),
    "ddpg|true": ("tab:green", "-", 2.0), "ddpg_previous|true": ("tab:olive", "--", 1.2),
    "bisection|true": ("tab:brown", "-", 1.4),
    "infer|true": ("tab:blue", "-", 2.4), "robust|true": ("tab:purple", "--", 1.8),
    "clairvoyant|true": ("tab:red", "--", 1.6),
    "agreement|true": ("k", ":", 1.6), "infer|belief": ("tab:cyan", "-.", 1.8),
    "clairvoyant|belief": ("tab:pink", (0, (1, 2)), 1.8),
}
#: Short names of the columns on the heat maps' axes.
SHORT: dict[str, str] = {
    "fixed|true": "fixed", "rule|true": "rule", "ddpg|true": "ddpg",
    "ddpg_previous|true": "ddpg (previous)",
    "bisection|true": "bisection", "infer|true": "infer", "robust|true": "robust",
    "clairvoyant|true": "clairvoyant ref.*", "agreement|true": "agreement",
    "infer|belief": "infer (belief game)", "clairvoyant|belief": "clairvoyant ref.* (belief)",
}
#: Lowest ratio of the heat maps' colour scale (smaller ones are clipped to it).
HEAT_MIN = 0.25
_PAPER = {"fixed": ("tab:gray", "-"), "rule": ("tab:orange", "-"), "ddpg": ("tab:green", "-"),
          "agreement": ("k", ":")}


def make_figures(cfg: Config, traces: Mapping[tuple[str, str], Mapping[str, Any]],
                 result: Mapping[str, Any], out: Path) -> dict[str, str]:
    """Every figure of the evaluation; returns {name: file name}."""
    figs: dict[str, str] = {}
    if result.get("rows"):
        figs.update(paper_figures(cfg, traces, result["rows"], out))
    std = result["standard"]
    clab = std["clairvoyant_label"]
    figs["ratio_heatmap"] = plot_heatmap(
        std, out / "ratio_heatmap.png", "Standard set, sensor noise off: ∫|τ_T| dt over the "
        f"clairvoyant run of the same case and game\n* {clab}", noise=False).name
    if result["noise"].get("table"):
        nz = result["noise"]
        figs["ratio_heatmap_noise"] = plot_heatmap(
            nz, out / "ratio_heatmap_noise.png", f"Standard set, sensor noise on: mean over "
            f"{nz['n_seeds']} seeds of each run's ratio to the clairvoyant run with the same "
            f"seed and game\n* {clab}", noise=True).name
    if any(math.isclose(c[1], w) for c in std["cases"] for w in (0.2, 0.8)):
        figs["w_AR_traces"] = plot_traces(cfg, std, result["noise"], out / "w_AR_traces.png",
                                          clab).name
    return figs


# ------------------------------------------------------------ standard set
def _cell_text(v: float) -> str:
    if not math.isfinite(v):
        return str(v)
    if v >= 9.95:
        return f"{v:.0f}"
    return f"{v:.2f}" if v >= 0.095 else f"{v:.1g}"


def plot_heatmap(part: Mapping[str, Any], path: Path, title: str, noise: bool) -> Path:
    """Column × case heat map of the ratio (log colour about 1, collisions hatched).

    The colour is log10 of the ratio on a diverging map centred on 1 (white),
    clipped below at :data:`HEAT_MIN`; the value is written in every cell.
    """
    table = part["table"]
    keys = list(table[0]["cells"]) if table else []
    n, m = len(keys), len(table)
    R = np.full((n, m), np.nan)
    hatch = np.zeros((n, m), dtype=int)
    for j, c in enumerate(table):
        for i, k in enumerate(keys):
            cell = c["cells"][k]
            R[i, j] = cell["ratio"]["mean"] if noise else cell["ratio"]
            hatch[i, j] = cell["collisions"] if noise else int(cell["collision"])
    L = np.log10(np.clip(R, HEAT_MIN, None))
    lo, hi = math.log10(HEAT_MIN), max(0.3, float(np.nanmax(L)))
    fig, ax = plt.subplots(figsize=(max(9.0, 0.78 * m + 3.8), 0.55 * n + 2.8),
                           constrained_layout=True)
    im = ax.imshow(L, cmap="RdBu_r", norm=TwoSlopeNorm(0.0, lo, hi), aspect="auto")
    for i in range(n):
        for j in range(m):
            txt = _cell_text(R[i, j])
            if noise and hatch[i, j]:
                txt += f"\n{hatch[i, j]}/{table[j]['cells'][keys[i]]['n']}"
            dark = abs(L[i, j]) > 0.55 * (hi if L[i, j] > 0 else -lo)
            box = None
            if hatch[i, j]:
                ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, hatch="///",
                                       edgecolor="0.2", lw=0))
                box = {"boxstyle": "round,pad=0.15", "fc": "w", "ec": "none", "alpha": 0.85}
                dark = False
            ax.text(j, i, txt, ha="center", va="center", fontsize=7, bbox=box,
                    color="w" if dark else "k")
    ax.set_yticks(range(n), [SHORT.get(k, k) for k in keys], fontsize=8)
    ax.set_xticks(range(m), [f"{c['w_hr']:g}" + ("" if c["ranked"] else "\n(not ranked)")
                             for c in table], fontsize=7.5)
    for j, c in enumerate(table):
        if not c["ranked"]:
            ax.get_xticklabels()[j].set_color("0.45")
    # the mode of each block of cases above it, a line between the blocks
    modes = [c["mode"] for c in table]
    for mode in dict.fromkeys(modes):
        js = [j for j, md in enumerate(modes) if md == mode]
        ax.text(float(np.mean(js)), -0.62, mode, ha="center", va="bottom", fontsize=9.5,
                fontweight="bold", clip_on=False)
        if js[0] > 0:
            ax.axvline(js[0] - 0.5, color="k", lw=1.5)
    ax.set_xlabel("human $w_{HR}$ (the automation starting at $w_{AR0}$ = 1 − $w_{HR}$)")
    ticks = [t for t in (HEAT_MIN, 0.5, 1.0, 1.5, 2, 3, 5, 10, 20, 50)
             if lo <= math.log10(t) <= hi]
    cb = fig.colorbar(im, ax=ax, ticks=[math.log10(t) for t in ticks], shrink=0.9, pad=0.01)
    cb.ax.set_yticklabels([f"{t:g}" for t in ticks])
    cb.set_label("ratio to the clairvoyant reference (log scale)")
    ax.set_title(title + "\nhatched: collision" + (" (k/n: seeds that collide)" if noise
                                                    else ""), fontsize=9, pad=18)
    save_figure(fig, path)
    return path


def _steps(w: Sequence[float], dt: float, t_end: float) -> tuple[np.ndarray, np.ndarray]:
    t = dt * np.arange(len(w))
    return np.append(t, t_end), np.append(np.asarray(w, dtype=float), w[-1])


def _matching(rows: Sequence[EvalRow], mode: str, w_hr: float
              ) -> list[EvalRow]:
    return [r for r in rows if r.mode == mode and math.isclose(r.w_hr, w_hr)]


def plot_traces(cfg: Config, std: Mapping[str, Any], noise: Mapping[str, Any], path: Path,
                clairvoyant_label: str) -> Path:
    """The Fig. 10-style w_AR of every column per mode, with the human's true w_HR.

    One row per case w_HR in (0.2, 0.8) present (noise off, every column,
    plus the noise-on infer runs as thin lines), and a last row with the
    error w_AR - w_HR of ddpg, infer, infer in the belief game and bisection in the
    first case (symmetric log scale: the traces above hide errors of 1e-3).
    """
    rows, nrows = std["rows"], noise.get("rows", [])
    dt = cfg["adapt.hold_steps"] * cfg["mpc.sim_dt"]
    t_end = cfg["scenario.duration"]
    modes = [m for m in MODES if any(r.mode == m for r in rows)]
    cases = [w for w in (0.2, 0.8) if any(math.isclose(r.w_hr, w) for r in rows)]
    fig, axs = plt.subplots(len(cases) + 1, len(modes), squeeze=False, sharex=True,
                            figsize=(5.3 * len(modes), 3.3 * len(cases) + 3.9),
                            constrained_layout=True)
    handles: dict[str, Any] = {}
    for i, w_hr in enumerate(cases):
        for j, mode in enumerate(modes):
            ax = axs[i, j]
            for r in _matching(nrows, mode, w_hr):
                if r.policy == "infer" and r.game == "true":
                    handles["noise"], = ax.step(*_steps(r.w_AR_decisions, dt, t_end),
                                                where="post", color="tab:blue", lw=0.7,
                                                alpha=0.4)
            for r in _matching(rows, mode, w_hr):
                k = column_key(r.policy, r.game)
                c, ls, lw = STYLE.get(k, ("0.5", "-", 1.0))
                h, = ax.step(*_steps(r.w_AR_decisions, dt, t_end), where="post", color=c,
                             ls=ls, lw=lw)
                handles.setdefault(k, h)
            handles["truth"] = ax.axhline(w_hr, color="tab:purple", lw=5, alpha=0.25)
            ax.set_title(f"{mode}: human $w_{{HR}}$ = {w_hr:g}, start $w_{{AR}}$ = "
                         f"{1 - w_hr:g}", fontsize=10)
            ax.set_ylim(-0.04, 1.04)
            ax.grid(alpha=0.3)
            if j == 0:
                ax.set_ylabel("$w_{AR}$")
    w0 = cases[0]
    for j, mode in enumerate(modes):
        ax = axs[-1, j]
        for r in _matching(nrows, mode, w0):
            if r.policy == "infer" and r.game == "true":
                ax.step(*_steps(np.subtract(r.w_AR_decisions, w0), dt, t_end),
                        where="post", color="tab:blue", lw=0.7, alpha=0.4)
        for r in _matching(rows, mode, w0):
            k = column_key(r.policy, r.game)
            if k in ("infer|true", "infer|belief", "bisection|true", "ddpg|true"):
                c, ls, lw = STYLE[k]
                ax.step(*_steps(np.subtract(r.w_AR_decisions, w0), dt, t_end),
                        where="post", color=c, ls=ls, lw=lw)
        ax.axhline(0.0, color="tab:purple", lw=5, alpha=0.25)
        ax.set_yscale("symlog", linthresh=1e-3)
        ax.set_ylim(-1, 1)
        ax.grid(alpha=0.3)
        ax.set_title(f"{mode}, $w_{{HR}}$ = {w0:g}: the error $w_{{AR}}$ − $w_{{HR}}$ "
                     "(symmetric log)", fontsize=10)
        ax.set_xlabel("t [s]")
        if j == 0:
            ax.set_ylabel("$w_{AR}$ − $w_{HR}$")
    names = {"truth": "the human's true $w_{HR}$",
             "noise": "infer, sensor noise on (one line per seed)"}
    labels = dict(std["labels"])
    order = [k for k in (*STYLE, "truth", "noise") if k in handles]
    fig.legend([handles[k] for k in order], [names.get(k, labels.get(k, k)) for k in order],
               loc="outside lower center", ncol=3 if len(modes) > 1 else 1, fontsize=8.5)
    fig.suptitle("Automation weight $w_{AR}$ at the decisions (every 0.4 s), noise off unless "
                 f"stated\nthe clairvoyant is the {clairvoyant_label}", fontsize=10)
    save_figure(fig, path, 100)
    return path


# ------------------------------------------------------------------ paper
def _panel_row(axs: Sequence[Any], setup: Setup, runs: Mapping[str, Any], w_hr: float,
               legend: bool) -> None:
    from .plots import draw_scene

    X_max = max(float(r.X[-1]) for r in runs.values())
    draw_scene(axs[0], setup, X_max)
    for pol, r in runs.items():
        c, ls = _PAPER[pol]
        m = r.metrics
        lab = f"{pol}" + (" (COLLISION)" if m["collision"] else "")
        axs[0].plot(r.X, r.y, color=c, ls=ls, lw=1.4, label=lab)
        axs[1].plot(r.t, r.tau_T, color=c, ls=ls, lw=1.1,
                    label=f"{pol}: ∫|τ_T|dt = {m['int_abs_tau_t']:.2f} N·m·s")
        axs[2].step(r.t_update, r.w_AR, where="post", color=c, ls=ls, lw=1.3,
                    label=f"{pol}: final {m['final_w_AR']:.2f}")
    axs[2].axhline(w_hr, color="tab:purple", lw=0.8, ls="--", label=f"human $w_{{HR}}$ = {w_hr}")
    axs[1].set(ylabel="τ_T [N·m]", xlabel="t [s]")
    axs[2].set(ylabel="$w_{AR}$", xlabel="t [s]")
    axs[2].set_ylim(-0.05, 1.05)
    for ax in axs:
        ax.grid(alpha=0.3)
    axs[0].set_ylim(-4.2, 6.3)  # room above the paths for the legend
    if legend:
        axs[0].legend(fontsize=6, loc="upper center", ncol=4)
        for ax in axs[1:]:
            ax.legend(fontsize=6.5, loc="best")


def paper_figures(cfg: Config, traces: Mapping[tuple[str, str], Mapping[str, Any]],
                  rows: Sequence[EvalRow], out: Path) -> dict[str, str]:
    """The paper-like figures of the Figs 9/10 part; returns {name: file name}."""
    figs: dict[str, str] = {}
    setups = {m: Setup.build(cfg, m) for m in MODES}
    # Fig. 9: neutral, w_HR = 0.2, w_AR0 = 0.8 (plus J_comp over time)
    runs = traces[("fig10", "neutral")]
    fig, axs = plt.subplots(4, 1, figsize=(8.5, 11), constrained_layout=True)
    _panel_row(axs[:3], setups["neutral"], runs, 0.2, legend=True)
    for pol, r in runs.items():
        c, ls = _PAPER[pol]
        axs[3].plot(r.t_update, 0.5 * (r.J[:, 0] - r.J[:, 1]), color=c, ls=ls, lw=1.2,
                    label=pol)
    axs[3].axhline(0, color="0.6", lw=0.6)
    axs[3].set(ylabel="$J_{comp}$ = ($J_H$ - $J_A$)/2", xlabel="t [s]")
    axs[3].grid(alpha=0.3)
    axs[3].legend(fontsize=7)
    axs[0].set_title("lateral position y and the two paths")
    axs[1].set_title("differential torque τ_T")
    axs[2].set_title("automation weight $w_{AR}$ (decisions every 0.4 s)")
    axs[3].set_title("competitive cost of each update's equilibrium")
    fig.suptitle("Fig. 9 case: neutral mode, human $w_{HR}$ = 0.2, automation starting at "
                 "$w_{AR}$ = 0.8")
    save_figure(fig, out / "fig9_neutral.png", 100)
    figs["fig9"] = "fig9_neutral.png"
    for group, fname, title in (
            ("fig10", "fig10.png", "Fig. 10 cases: human $w_{HR}$ = 0.2, automation starting "
             "at $w_{AR}$ = 0.8"),
            ("mirrored", "fig10_mirrored.png", "Mirrored cases: human $w_{HR}$ = 0.8, "
             "automation starting at $w_{AR}$ = 0.2")):
        fig, axs = plt.subplots(3, 3, figsize=(16, 10.5), constrained_layout=True)
        w = 0.2 if group == "fig10" else 0.8
        for i, mode in enumerate(("active_safety", "neutral", "assistive")):
            _panel_row(axs[i], setups[mode], traces[(group, mode)], w, legend=True)
            axs[i, 0].set_title(f"{mode}: y")
            axs[i, 1].set_title(f"{mode}: τ_T")
            axs[i, 2].set_title(f"{mode}: $w_{{AR}}$")
        fig.suptitle(title)
        save_figure(fig, out / fname, 90)
        figs[group] = fname
    figs["held_out"] = _held_out_figure(rows, out)
    return figs


def _held_out_figure(rows: Sequence[EvalRow], out: Path) -> str:
    """Bars of ∫|τ_T| dt and the RMS lateral error of the held-out humans."""
    ho = {(r.mode, r.w_hr, r.policy): r for r in rows if r.group == "held_out"}
    cases = sorted({(m, w) for m, w, _ in ho}, key=lambda c: (MODES.index(c[0]), c[1]))
    fig, axs = plt.subplots(2, 1, figsize=(13, 8), constrained_layout=True)
    xs = np.arange(len(cases))
    width = 0.2
    for j, pol in enumerate(_PAPER):
        c, _ = _PAPER[pol]
        for ax, key in zip(axs, ("int_abs_tau_t", "rms_lat_err_human"), strict=True):
            vals = [getattr(ho[(m, w, pol)], key) for m, w in cases]
            ax.bar(xs + (j - 1.5) * width, vals, width, color=c if pol != "agreement" else "0.2",
                   label=pol)
            for x, (m, w) in zip(xs, cases, strict=True):
                if ho[(m, w, pol)].collision:
                    ax.text(x + (j - 1.5) * width, 0, "×", ha="center", va="bottom",
                            color="red", fontsize=11, fontweight="bold")
    for ax, lab in zip(axs, ("∫|τ_T| dt [N·m·s]", "RMS lateral error to $\\bar r_H$ [m]"),
                       strict=True):
        ax.set_xticks(xs, [f"{m}\n$w_{{HR}}$={w:g}" for m, w in cases], fontsize=7)
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3, axis="y")
        ax.legend(fontsize=8)
    axs[0].set_title("Held-out humans (outside the training support), automation starting at "
                     "1 - $w_{HR}$; red × = collision")
    save_figure(fig, out / "held_out.png", 90)
    return "held_out.png"
